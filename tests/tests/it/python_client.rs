//! The Python client (`clients/python`), from Python, against a real
//! pipeline: a virtual environment under the target directory gets the
//! package and its pinned iceoryx2 (from PyPI on the first run), then
//! `clients/python/tests/test_client.py` runs.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use skelstream_tests::{bin, run_with_timeout, stderr};

/// The venv, made once per test process (the tests run in parallel).
fn python_env() -> std::path::PathBuf {
    static ENV: std::sync::OnceLock<std::path::PathBuf> = std::sync::OnceLock::new();
    ENV.get_or_init(make_python_env).clone()
}

fn make_python_env() -> std::path::PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let venv = root.join("target/python-venv");
    let python = venv.join("bin/python");
    if !python.exists() {
        let out = run_with_timeout(
            Command::new("python3").args(["-m", "venv"]).arg(&venv),
            Duration::from_secs(300),
        );
        assert!(out.status.success(), "python3 -m venv: {}", stderr(&out));
    }
    // The Zenoh consumer test's package, at the Rust side's exact version.
    let out = run_with_timeout(
        Command::new(&python).args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            "eclipse-zenoh==1.10.2",
        ]),
        Duration::from_secs(600),
    );
    assert!(
        out.status.success(),
        "pip install eclipse-zenoh: {}",
        stderr(&out)
    );
    // (Re)install the package: it is small, and the test must see the
    // working tree's version.
    let out = run_with_timeout(
        Command::new(&python)
            .args([
                "-m",
                "pip",
                "install",
                "--quiet",
                "--disable-pip-version-check",
            ])
            .arg(root.join("clients/python")),
        Duration::from_secs(600),
    );
    assert!(
        out.status.success(),
        "pip install clients/python: {}",
        stderr(&out)
    );
    python
}

/// Runs a script of `clients/python/tests` in the venv with `args`; it
/// must succeed and print `marker`.
fn run_python(script: &str, args: &[String], marker: &str) {
    let python = python_env();
    let script = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../clients/python/tests")
        .join(script);
    let out = run_with_timeout(
        Command::new(python)
            .arg(script)
            .args(args)
            .env("SKELSTREAM_BIN", bin("skelstream")),
        Duration::from_secs(300),
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", stderr(&out));
    assert!(stdout.contains(marker), "{stdout}");
}

#[test]
fn the_python_client_reads_a_running_pipeline() {
    run_python("test_client.py", &[], "python client: ok");
}

#[test]
fn a_python_zenoh_consumer_reads_the_bridge() {
    let port = skelstream_tests::free_port().to_string();
    run_python("test_bridge.py", &[port], "python bridge consumer: ok");
}
