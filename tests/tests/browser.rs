//! The viewer in a real browser: headless Chromium (Debian's `chromium`)
//! loads the page of a viewer following a running pipeline, and the test
//! reads the live page twice: the streamed image changes, the numbers
//! move, the latencies show.
//!
//! Its own test binary, so that it runs alone (cargo runs test binaries
//! one after the other): in the process-level suite, beside another test,
//! headless Chromium crashed at start (SIGTRAP, four tries over 12 s), in
//! CI and here, two runs in three; a plain page loaded in a loop beside
//! the whole suite never failed (182 starts), so the cause is not known.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use serde_json::Value;

use skelstream_tests::*;

fn get(port: u16, path: &str) -> Option<String> {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"
    )
    .ok()?;
    let mut v = Vec::new();
    s.read_to_end(&mut v).ok()?;
    Some(String::from_utf8_lossy(&v).into_owned())
}

/// The first bytes of a streaming response (it never ends).
fn get_start(port: u16, path: &str, bytes: usize) -> String {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(s, "GET {path} HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
    let mut v = vec![0u8; bytes];
    let mut n = 0;
    while n < bytes {
        match s.read(&mut v[n..]) {
            Ok(0) | Err(_) => break,
            Ok(k) => n += k,
        }
    }
    String::from_utf8_lossy(&v[..n]).into_owned()
}

/// Headless Chromium driven over the DevTools protocol on a pipe
/// (`--remote-debugging-pipe`: it reads commands on fd 3 and answers on
/// fd 4, one JSON message per NUL), so that the test reads the live page
/// at moments of its choosing; `--dump-dom` cannot, since a page that
/// streams never finishes loading in virtual time.
struct Browser {
    _child: Spawned,
    commands: std::fs::File,
    answers: std::sync::mpsc::Receiver<Value>,
    next: u64,
    session: Option<String>,
}

impl Browser {
    fn start(chromium: &str, profile: &Path, log: &Path) -> Browser {
        use std::os::fd::FromRawFd;
        use std::os::unix::process::CommandExt;
        let pipe = || {
            let mut fds = [0; 2];
            assert_eq!(unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC) }, 0);
            // Above 4, so that moving them to 3 and 4 in the child cannot
            // overwrite one with the other.
            fds.map(|fd| {
                let high = unsafe { libc::fcntl(fd, libc::F_DUPFD_CLOEXEC, 10) };
                unsafe { libc::close(fd) };
                high
            })
        };
        let [chrome_reads, commands] = pipe();
        let [answers, chrome_writes] = pipe();
        let mut cmd = Command::new(chromium);
        cmd.args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            // Fewer moving parts at start: no zygote (the browser forks its
            // renderers itself), no crash reporter, no /dev/shm (the tests'
            // iceoryx2 segments live there), and its own log on stderr, so
            // that a crash says why.
            "--no-zygote",
            "--disable-breakpad",
            "--disable-dev-shm-usage",
            "--enable-logging=stderr",
            "--remote-debugging-pipe",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg("about:blank")
        .stdin(std::process::Stdio::null())
        .stdout(std::fs::File::create(log).unwrap())
        .stderr(std::fs::File::create(log.with_extension("stderr")).unwrap());
        unsafe {
            cmd.pre_exec(move || {
                if libc::dup2(chrome_reads, 3) < 0 || libc::dup2(chrome_writes, 4) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let child = Spawned::new(cmd.spawn().expect("starting chromium"));
        unsafe {
            libc::close(chrome_reads);
            libc::close(chrome_writes);
        }
        let (tx, rx) = std::sync::mpsc::channel();
        let mut from = unsafe { std::fs::File::from_raw_fd(answers) };
        std::thread::spawn(move || {
            use std::io::Read;
            let (mut buf, mut chunk) = (Vec::new(), [0u8; 65536]);
            while let Ok(n @ 1..) = from.read(&mut chunk) {
                buf.extend_from_slice(&chunk[..n]);
                while let Some(end) = buf.iter().position(|&b| b == 0) {
                    let msg: Vec<u8> = buf.drain(..=end).collect();
                    if let Ok(v) = serde_json::from_slice(&msg[..end])
                        && tx.send(v).is_err()
                    {
                        return;
                    }
                }
            }
        });
        Browser {
            _child: child,
            commands: unsafe { std::fs::File::from_raw_fd(commands) },
            answers: rx,
            next: 0,
            session: None,
        }
    }

    /// One command and its answer, within 30 s.
    fn call(&mut self, method: &str, params: Value) -> Result<Value, String> {
        use std::io::Write;
        self.next += 1;
        let mut msg = serde_json::json!({"id": self.next, "method": method, "params": params});
        if let Some(s) = &self.session {
            msg["sessionId"] = s.clone().into();
        }
        let mut bytes = serde_json::to_vec(&msg).unwrap();
        bytes.push(0);
        self.commands
            .write_all(&bytes)
            .map_err(|e| format!("{method}: {e}"))?;
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let v = self
                .answers
                .recv_timeout(left)
                .map_err(|e| format!("{method}: no answer ({e})"))?;
            if v["id"] == self.next {
                return match v.get("error") {
                    Some(e) => Err(format!("{method}: {e}")),
                    None => Ok(v["result"].clone()),
                };
            }
        }
    }

    /// Opens `url` in a new tab and talks to that tab from now on.
    fn open(&mut self, url: &str) -> Result<(), String> {
        let target = self.call("Target.createTarget", serde_json::json!({"url": url}))?;
        let attached = self.call(
            "Target.attachToTarget",
            serde_json::json!({"targetId": target["targetId"], "flatten": true}),
        )?;
        self.session = attached["sessionId"].as_str().map(String::from);
        Ok(())
    }

    /// The value of a JavaScript expression in the page.
    fn eval(&mut self, expression: &str) -> Value {
        let r = self
            .call(
                "Runtime.evaluate",
                serde_json::json!({"expression": expression, "returnByValue": true}),
            )
            .expect("evaluating in the page");
        r["result"]["value"].clone()
    }
}

/// What the page shows now, read from its DOM.
const SAMPLE: &str = r#"(() => {
  const t = id => document.getElementById(id).textContent;
  const img = document.getElementById('frame');
  let hash = 0;
  for (let i = 0; i < img.src.length; i++) hash = (hash * 31 + img.src.charCodeAt(i)) | 0;
  return {
    state: t('state'), seq: Number(t('seq')), shown: Number(t('shown')),
    changed: Number(t('changed')), poses: Number(t('poses')), moved: Number(t('moved')),
    image: hash, width: img.naturalWidth, height: img.naturalHeight,
    rows: [...document.querySelectorAll('#lat tbody tr')].map(tr => [...tr.children].map(c => c.textContent)),
    bars: document.querySelectorAll('#hist rect').length,
  };
})()"#;

#[test]
fn the_viewer_shows_live_frames_and_latencies_in_chromium() {
    let chromium = ["chromium", "chromium-browser"]
        .into_iter()
        .find(|c| {
            Command::new(c)
                .arg("--version")
                .output()
                .is_ok_and(|o| o.status.success())
        })
        .expect("headless Chromium is needed: install Debian's `chromium` (.ci/run does)");
    let dir = scratch_dir("viewer");
    let (name, prefix) = names("viewer");
    let report = dir.join("report.json");
    let mut args = run_args(&name, &prefix, &report);
    args.extend(["--fps", "60", "--model", "arm3"].map(String::from));
    let pipeline = spawn(&args);
    let port = free_port();
    let viewer = spawn_cmd(
        Command::new(bin("skelstream"))
            .args([
                "viewer",
                "--pipeline",
                &name,
                "--ipc-prefix",
                &prefix,
                "--max-fps",
                "30",
                "--addr",
            ])
            .arg(format!("127.0.0.1:{port}")),
    );
    let deadline = Instant::now() + Duration::from_secs(60);
    while !get(port, "/frame.png").is_some_and(|r| r.starts_with("HTTP/1.1 200")) {
        assert!(
            Instant::now() < deadline,
            "the viewer drew no frame within 60 s"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let frame = get(port, "/frame.png").unwrap();
    assert!(
        frame
            .to_ascii_lowercase()
            .contains("content-type: image/png"),
        "{}",
        &frame[..frame.len().min(300)]
    );
    let stream = get_start(port, "/events", 4096);
    assert!(
        stream
            .to_ascii_lowercase()
            .contains("content-type: text/event-stream")
            && stream.contains("event: frame\ndata: {\"image\":\""),
        "{}",
        &stream[..stream.len().min(400)]
    );
    let profile = dir.join("chromium-profile");
    // Headless Chromium now and then exits at start on a loaded machine,
    // before it loads anything (a crash of the browser, not of the page;
    // seen twice in a row in CI, 0.2 s apart, while the real-time tests
    // ran): up to four tries, further apart each time, a fresh profile
    // each; the page's content is what the test checks.
    let url = format!("http://127.0.0.1:{port}/");
    let mut tries = 0;
    let mut browser = loop {
        tries += 1;
        let _ = std::fs::remove_dir_all(&profile);
        let log = dir.join(format!("chromium-{tries}.log"));
        let mut b = Browser::start(chromium, &profile, &log);
        match b.open(&url) {
            Ok(()) => break b,
            Err(e) => {
                let err = std::fs::read_to_string(log.with_extension("stderr")).unwrap_or_default();
                let tail: Vec<&str> = err.lines().rev().take(30).collect();
                assert!(tries < 4, "chromium did not open the page: {e}\n{err}");
                eprintln!(
                    "chromium did not open the page (try {tries} of 4): {e}\n{}",
                    tail.into_iter().rev().collect::<Vec<_>>().join("\n")
                );
                drop(b);
                std::thread::sleep(Duration::from_secs(2 * tries));
            }
        }
    };
    // Live: at least two frames streamed in.
    let deadline = Instant::now() + Duration::from_secs(30);
    let first = loop {
        let s = browser.eval(SAMPLE);
        if s["shown"].as_f64().unwrap_or(0.0) >= 2.0 {
            break s;
        }
        assert!(Instant::now() < deadline, "the page showed no frames: {s}");
        std::thread::sleep(Duration::from_millis(200));
    };
    std::thread::sleep(Duration::from_millis(1500));
    let then = browser.eval(SAMPLE);
    let _ = browser.call("Browser.close", serde_json::json!({}));
    assert_eq!(then["state"], "live", "{then}");
    assert_eq!(
        (then["width"].as_u64(), then["height"].as_u64()),
        (Some(640), Some(480)),
        "the image decodes at the frame's size: {then}"
    );
    for key in ["seq", "shown", "changed", "poses", "moved"] {
        assert!(
            then[key].as_f64() > first[key].as_f64(),
            "`{key}` moved in 1.5 s: {first} then {then}"
        );
    }
    assert_ne!(first["image"], then["image"], "the image changed");
    let rows = then["rows"].as_array().unwrap();
    let p50 = |name: &str| {
        rows.iter()
            .find(|r| r[0] == name)
            .and_then(|r| r[1].as_str()?.parse::<f64>().ok())
            .unwrap_or_else(|| panic!("no {name} row: {rows:?}"))
    };
    assert!(p50("end to end") > 0.0, "{rows:?}");
    for row in ["distmap", "skeleton_to_tracker", "tracker"] {
        p50(row);
    }
    assert!(then["bars"].as_u64() > Some(0), "the histogram is drawn");
    // The viewer first, then the pipeline: the last one out of the prefix
    // removes its node counter.
    signal(viewer.id(), libc::SIGTERM);
    let viewer = wait_with_timeout(viewer, TIMEOUT);
    assert!(viewer.status.success(), "{}", stderr(&viewer));
    signal(pipeline.id(), libc::SIGTERM);
    let out = wait_with_timeout(pipeline, TIMEOUT);
    assert!(out.status.success(), "{}", stderr(&out));
}
