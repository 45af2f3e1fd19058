//! Helpers for the integration tests: the real binaries, built once per
//! test run, and scratch directories.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::Duration;

use serde_json::Value;

/// The workspace's target directory for this profile (`target/debug`),
/// found from the test executable (`target/debug/deps/<test>`).
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    exe.parent()
        .and_then(Path::parent)
        .expect("test executable lives in target/<profile>/deps")
        .to_path_buf()
}

/// Path of the binary `name`, after making sure every binary of the
/// workspace is built and current (`cargo build --bins`, once per process:
/// a test run must never spawn a stale binary).
pub fn bin(name: &str) -> PathBuf {
    static BUILT: OnceLock<()> = OnceLock::new();
    BUILT.get_or_init(|| {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("../Cargo.toml");
        let dir = profile_dir();
        let mut cmd = Command::new(cargo);
        cmd.args([
            "build",
            "--workspace",
            "--bins",
            "--quiet",
            "--manifest-path",
        ])
        .arg(&manifest);
        if dir.file_name().is_some_and(|n| n == "release") {
            cmd.arg("--release");
        }
        let status = cmd.status().expect("running cargo build");
        assert!(status.success(), "cargo build --bins failed");
    });
    let path = profile_dir().join(name);
    assert!(path.exists(), "{} was not built", path.display());
    path
}

/// A fresh directory under the target dir for one test.
pub fn scratch_dir(test: &str) -> PathBuf {
    let dir = profile_dir()
        .join("test-scratch")
        .join(format!("{test}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("creating scratch dir");
    dir
}

/// Runs `skelstream` with `args`, with a timeout, and returns its output.
pub fn skelstream(args: &[&str]) -> Output {
    run_with_timeout(
        Command::new(bin("skelstream")).args(args),
        std::time::Duration::from_secs(120),
    )
}

/// Runs a command, killing it if it outlives `timeout`.
pub fn run_with_timeout(cmd: &mut Command, timeout: std::time::Duration) -> Output {
    use std::process::Stdio;
    let child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawning");
    wait_with_timeout(child, timeout)
}

/// Collects a child's output, killing it if it outlives `timeout`. The
/// pipes are drained by threads, so a chatty child cannot block on a full
/// pipe while we wait.
/// A spawned child that is killed (SIGKILL, then reaped) when dropped
/// before it was waited for: a test that fails half-way leaves no launcher
/// behind, and the kernel then sends its stages SIGTERM.
pub struct Spawned(Option<std::process::Child>);

impl Spawned {
    pub fn new(child: std::process::Child) -> Self {
        Spawned(Some(child))
    }
}

impl std::ops::Deref for Spawned {
    type Target = std::process::Child;
    fn deref(&self) -> &std::process::Child {
        self.0
            .as_ref()
            .expect("a Spawned holds its child until dropped")
    }
}

impl std::ops::DerefMut for Spawned {
    fn deref_mut(&mut self) -> &mut std::process::Child {
        self.0
            .as_mut()
            .expect("a Spawned holds its child until dropped")
    }
}

impl Drop for Spawned {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl From<Spawned> for std::process::Child {
    fn from(mut s: Spawned) -> Self {
        s.0.take().expect("a Spawned holds its child until dropped")
    }
}

pub fn wait_with_timeout(
    child: impl Into<std::process::Child>,
    timeout: std::time::Duration,
) -> Output {
    let mut child = child.into();
    use std::io::Read;
    let drain = |pipe: Option<Box<dyn Read + Send>>| {
        std::thread::spawn(move || {
            let mut v = Vec::new();
            if let Some(mut p) = pipe {
                let _ = p.read_to_end(&mut v);
            }
            v
        })
    };
    let out_t = drain(
        child
            .stdout
            .take()
            .map(|p| Box::new(p) as Box<dyn Read + Send>),
    );
    let err_t = drain(
        child
            .stderr
            .take()
            .map(|p| Box::new(p) as Box<dyn Read + Send>),
    );
    let deadline = std::time::Instant::now() + timeout;
    let status = loop {
        if let Some(s) = child.try_wait().expect("waiting") {
            break s;
        }
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("process timed out after {timeout:?}");
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    };
    Output {
        status,
        stdout: out_t.join().expect("stdout reader"),
        stderr: err_t.join().expect("stderr reader"),
    }
}

/// A process's stderr as text.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

// Helpers for the pipeline tests (`skelstream run` and its processes).

pub const TIMEOUT: Duration = Duration::from_secs(120);

/// A unique pipeline name and resource prefix for one test.
pub fn names(test: &str) -> (String, String) {
    let id = std::process::id();
    (format!("{test}-{id}"), format!("sk{id}{}_", &test[..3]))
}

pub fn run_args<'a>(name: &'a str, prefix: &'a str, report: &'a Path) -> Vec<String> {
    vec![
        "run".into(),
        "--quiet".into(),
        "--pipeline".into(),
        name.into(),
        "--ipc-prefix".into(),
        prefix.into(),
        "--report".into(),
        report.display().to_string(),
    ]
}

/// Starts `skelstream` with `args`, its output piped.
pub fn spawn(args: &[String]) -> Spawned {
    Spawned::new(
        Command::new(bin("skelstream"))
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawning skelstream"),
    )
}

/// Runs `skelstream` with `args` to its end (bounded), which must succeed.
pub fn run_ok(args: &[String]) -> std::process::Output {
    let out = wait_with_timeout(spawn(args), TIMEOUT);
    assert!(out.status.success(), "{}", stderr(&out));
    out
}

pub fn read_report(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).expect("the report was written");
    serde_json::from_str(&text).expect("the report is JSON")
}

/// Files of this prefix left in /dev/shm and /tmp/iceoryx2, except
/// iceoryx2's persistent node counter (`*.global_mgmt`, kept by design).
pub fn leftovers(prefix: &str) -> Vec<String> {
    let mut found = Vec::new();
    fn walk(dir: &Path, prefix: &str, found: &mut Vec<String>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, prefix, found);
            } else {
                let name = e.file_name().to_string_lossy().into_owned();
                if name.starts_with(prefix) && !name.ends_with(".global_mgmt") {
                    found.push(p.display().to_string());
                }
            }
        }
    }
    // Both roots must be there (iceoryx2 made them when the pipeline ran):
    // a scan of a folder that does not exist would find nothing and pass.
    for root in ["/dev/shm", "/tmp/iceoryx2"] {
        assert!(Path::new(root).is_dir(), "{root} does not exist");
        walk(Path::new(root), prefix, &mut found);
    }
    found
}

/// The pids of a process's children.
pub fn children(pid: u32) -> Vec<u32> {
    let path = format!("/proc/{pid}/task/{pid}/children");
    std::fs::read_to_string(path)
        .unwrap_or_default()
        .split_whitespace()
        .filter_map(|p| p.parse().ok())
        .collect()
}

pub fn alive(pid: u32) -> bool {
    // A zombie is not alive: it has exited and waits for its parent.
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| {
            !s.rsplit(')')
                .next()
                .unwrap_or("")
                .trim_start()
                .starts_with('Z')
        })
        .unwrap_or(false)
}

pub fn http_get(port: u16) -> Option<String> {
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    s.write_all(b"GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n")
        .ok()?;
    let mut text = String::new();
    s.read_to_string(&mut text).ok()?;
    Some(text)
}

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The pid of the launcher's child running `binary`.
pub fn child_running(launcher: u32, binary: &str) -> Option<u32> {
    children(launcher).into_iter().find(|c| {
        std::fs::read_to_string(format!("/proc/{c}/cmdline"))
            .unwrap_or_default()
            .split('\0')
            .next()
            .is_some_and(|exe| exe.ends_with(binary))
    })
}

/// Poses published so far, from the Prometheus endpoint.
pub fn poses(port: u16) -> u64 {
    http_get(port)
        .and_then(|text| {
            text.lines()
                .find(|l| {
                    l.starts_with("skelstream_published_total") && l.contains("stage=\"tracker\"")
                })
                .and_then(|l| l.rsplit(' ').next())
                .and_then(|v| v.parse().ok())
        })
        .unwrap_or(0)
}

/// Every frame is accounted for at every stage: what the stage upstream
/// published was processed, dropped or refused.
pub fn assert_accounted(r: &Value) {
    let stages = &r["stages"];
    for s in ["distmap", "skeleton", "tracker"] {
        let st = &stages[s];
        let got = st["processed"].as_u64().unwrap()
            + st["dropped"].as_u64().unwrap()
            + st["errors"].as_u64().unwrap();
        assert_eq!(st["received"].as_u64().unwrap(), got, "{s}: {st}");
    }
}

/// Without a restart, every drop was seen by the stage itself (as a gap
/// in its input): none was lost in flight.
pub fn assert_every_drop_seen(r: &Value) {
    for s in ["distmap", "skeleton", "tracker"] {
        let st = &r["stages"][s];
        assert_eq!(st["dropped"], st["dropped_seen"], "{s}: {st}");
    }
}

/// Waits (at most 60 s) until the pipeline behind metrics port `port` has
/// published `n` poses.
pub fn wait_for_poses(port: u16, n: u64) {
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while poses(port) < n {
        assert!(
            std::time::Instant::now() < deadline,
            "no {n} poses within 60 s"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A child dropped unwaited is killed and reaped; one waited for is
    /// not touched. Seen failing with `Drop` doing nothing (the child slept
    /// on).
    #[test]
    fn a_spawned_child_is_killed_when_dropped() {
        let child = Command::new("sleep").arg("30").spawn().unwrap();
        let pid = child.id();
        drop(Spawned::new(child));
        assert!(
            !Path::new(&format!("/proc/{pid}")).exists(),
            "pid {pid} outlived its guard"
        );
        let done = Command::new("true").spawn().unwrap();
        let out = wait_with_timeout(Spawned::new(done), Duration::from_secs(10));
        assert!(out.status.success());
    }
}
