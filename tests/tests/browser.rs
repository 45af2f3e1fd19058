//! The viewer in a real browser: headless Chromium (Debian's `chromium`)
//! loads the page of a viewer following a running pipeline; frames advance
//! and latencies show in the DOM it leaves.
//!
//! Its own test binary, so that it runs alone (cargo runs test binaries
//! one after the other): in the process-level suite, beside another test,
//! headless Chromium crashed at start (SIGTRAP, four tries over 12 s), in
//! CI and here, two runs in three; a plain page loaded in a loop beside
//! the whole suite never failed (182 starts), so the cause is not known.

use std::process::Command;
use std::time::{Duration, Instant};

use skelstream_tests::*;

fn get(port: u16, path: &str) -> Option<String> {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    write!(s, "GET {path} HTTP/1.1\r\nHost: x\r\n\r\n").ok()?;
    let mut v = Vec::new();
    s.read_to_end(&mut v).ok()?;
    Some(String::from_utf8_lossy(&v).into_owned())
}

fn number_after(dom: &str, marker: &str) -> Option<f64> {
    let i = dom.find(marker)? + marker.len();
    let digits: String = dom[i..]
        .chars()
        .take_while(|c| c.is_ascii_digit() || *c == '.')
        .collect();
    digits.parse().ok()
}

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
    let profile = dir.join("chromium-profile");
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
        "--virtual-time-budget=6000",
        "--dump-dom",
    ])
    .arg(format!("--user-data-dir={}", profile.display()))
    .arg(format!("http://127.0.0.1:{port}/"));
    // Headless Chromium now and then exits non-zero on a loaded machine
    // before it loads anything (a crash of the browser, not of the page;
    // seen twice in a row in CI, 0.2 s apart, while the real-time tests
    // ran): up to four tries, further apart each time, a fresh profile
    // each; the page's content is what the test checks.
    let mut tries = 0;
    let out = loop {
        tries += 1;
        let _ = std::fs::remove_dir_all(&profile);
        let out = run_with_timeout(&mut cmd, Duration::from_secs(120));
        if out.status.success() || tries == 4 {
            break out;
        }
        let tail: Vec<&str> = std::str::from_utf8(&out.stderr)
            .unwrap_or("")
            .lines()
            .rev()
            .take(30)
            .collect();
        eprintln!(
            "chromium exited {} (try {tries} of 4): {}",
            out.status,
            tail.into_iter().rev().collect::<Vec<_>>().join("\n")
        );
        std::thread::sleep(Duration::from_secs(2 * tries));
    };
    assert!(out.status.success(), "chromium: {}", stderr(&out));
    let dom = String::from_utf8_lossy(&out.stdout);
    let shown = number_after(&dom, "id=\"shown\">").unwrap_or(0.0);
    let seq = number_after(&dom, "id=\"seq\">").unwrap_or(0.0);
    assert!(shown >= 2.0, "frames shown: {shown}\n{dom}");
    assert!(seq > 0.0, "frame sequence: {seq}");
    let e2e = number_after(&dom, "<th>end to end</th><td>").unwrap_or(0.0);
    assert!(e2e > 0.0, "end-to-end p50 in the page: {e2e}\n{dom}");
    for row in ["distmap", "skeleton_to_tracker", "tracker"] {
        assert!(dom.contains(&format!("<th>{row}</th>")), "{row} row\n{dom}");
    }
    assert!(dom.contains("<rect"), "the histogram is drawn");
    // The viewer first, then the pipeline: the last one out of the prefix
    // removes its node counter.
    signal(viewer.id(), libc::SIGTERM);
    let viewer = wait_with_timeout(viewer, TIMEOUT);
    assert!(viewer.status.success(), "{}", stderr(&viewer));
    signal(pipeline.id(), libc::SIGTERM);
    let out = wait_with_timeout(pipeline, TIMEOUT);
    assert!(out.status.success(), "{}", stderr(&out));
}
