//! The Python client (`clients/python`), from Python, against a real
//! pipeline: a virtual environment under the target directory gets the
//! package with its pinned iceoryx2, eclipse-zenoh and pytest (from PyPI
//! on the first run), then pytest runs `clients/python/tests`.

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
    let python = skelstream_tests::python_venv("python-venv");
    // (Re)install the package with its `bridge` (eclipse-zenoh at the Rust
    // side's exact version) and `test` (pytest) extras: it is small, and
    // the tests must see the working tree's version.
    let package = format!("{}[bridge,test]", root.join("clients/python").display());
    skelstream_tests::pip_install(&python, &[&package]);
    python
}

/// Runs pytest on `files` of `clients/python/tests` in the venv: it must
/// succeed, having run `tests` tests (pytest exits 5 when it collected
/// none; a count that falls says a test was lost or skipped).
fn pytest(files: &[&str], tests: usize) {
    let python = python_env();
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../clients/python");
    let out = run_with_timeout(
        Command::new(python)
            .args(["-m", "pytest", "-q", "-p", "no:cacheprovider", "-rs"])
            .args(files.iter().map(|f| format!("tests/{f}")))
            .current_dir(&dir)
            .env("SKELSTREAM_BIN", bin("skelstream")),
        Duration::from_secs(300),
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", stderr(&out));
    let summary = stdout.lines().last().unwrap_or("");
    assert!(
        summary.starts_with(&format!("{tests} passed")),
        "expected {tests} passed: {stdout}"
    );
}

#[test]
fn the_python_client_reads_a_running_pipeline() {
    pytest(
        &["test_layout.py", "test_client.py", "test_prometheus.py"],
        9,
    );
}

#[test]
fn a_python_zenoh_consumer_reads_the_bridge() {
    pytest(&["test_bridge.py"], 1);
}
