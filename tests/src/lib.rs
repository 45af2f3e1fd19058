//! Helpers for the integration tests: the real binaries, built once per
//! test run, and scratch directories.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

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
pub fn wait_with_timeout(mut child: std::process::Child, timeout: std::time::Duration) -> Output {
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
