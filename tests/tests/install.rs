//! `cargo install` of the command line, and a run of what it installed.
//!
//! Its own test binary, so that it runs alone (cargo runs test binaries
//! one after the other). Beside the process-level suite it did two
//! things it should not: its build (the package alone resolves other
//! dependency features than the workspace, so cargo relinks six binaries
//! into the shared target directory) swapped `target/debug/skelstream-*`
//! under the tests running beside it, and twice in clean-clone runs the
//! exec of the just-installed `skelstream` was refused with EACCES for
//! five seconds on end (cause not found: the same install here, alone or
//! beside the suite, always ran). On EACCES the test now says the file's
//! mode, size and link count, and the source's, so that a next failure
//! tells what the file was.

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::Path;
use std::time::Duration;

use skelstream_tests::*;

/// Mode, size and link count of a file, for a message.
fn describe(path: &Path) -> String {
    match std::fs::metadata(path) {
        Ok(m) => format!(
            "{}: mode {:o}, {} bytes, {} link(s)",
            path.display(),
            m.permissions().mode(),
            m.len(),
            m.nlink()
        ),
        Err(e) => format!("{}: {e}", path.display()),
    }
}

/// One `cargo install --path clients/cli` gives a `skelstream` whose `run`
/// works: the stage processes are binaries of the same package, installed
/// beside it, and the launcher starts those (not the workspace's). The
/// install reuses the workspace's target directory: only the workspace's
/// own crates are compiled again, not their dependencies.
/// Seen failing with the tracker's `[[bin]]` taken out of the package
/// (`skelstream-tracker is not installed`).
#[test]
fn one_cargo_install_gives_a_skelstream_whose_run_works() {
    build_binaries();
    let workspace = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let target = bin("skelstream")
        .parent()
        .and_then(std::path::Path::parent)
        .expect("target/<profile>/skelstream")
        .to_path_buf();
    let root = scratch_dir("cli-install");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = run_with_timeout(
        std::process::Command::new(cargo)
            .args(["install", "--path"])
            .arg(workspace.join("clients/cli"))
            .args([
                "--debug",
                "--locked",
                "--offline",
                "--no-track",
                "--quiet",
                "--root",
            ])
            .arg(&root)
            .env("CARGO_TARGET_DIR", &target),
        Duration::from_secs(600),
    );
    assert!(out.status.success(), "cargo install: {}", stderr(&out));
    let installed = root.join("bin");
    for b in [
        "skelstream",
        "skelstream-source",
        "skelstream-distmap",
        "skelstream-skeleton",
        "skelstream-tracker",
        "skelstream-bridge",
    ] {
        assert!(installed.join(b).is_file(), "{b} is not installed");
    }
    let (name, prefix) = names("cliinstall");
    let report = root.join("report.json");
    let mut args = run_args(&name, &prefix, &report);
    args.extend(["--frames", "30", "--fps", "60"].map(String::from));
    let exe = installed.join("skelstream");
    let launcher = match std::process::Command::new(&exe)
        .args(&args)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
    {
        Ok(c) => Spawned::new(c),
        Err(e) => panic!(
            "exec of the installed skelstream: {e}; installed {}; built {}",
            describe(&exe),
            describe(&bin("skelstream"))
        ),
    };
    // Its stages are the installed ones.
    let stage = wait_for_child(launcher.id(), "skelstream-tracker", Duration::from_secs(60));
    let exe = std::fs::read_link(format!("/proc/{stage}/exe")).unwrap_or_default();
    assert!(
        exe.starts_with(&installed),
        "the tracker runs {}, not the installed binary",
        exe.display()
    );
    let out = wait_with_timeout(launcher, TIMEOUT);
    assert!(out.status.success(), "{}", stderr(&out));
    let r = read_report(&report);
    assert_eq!(r.frames.published, 30, "{r:?}");
    assert!(r.frames.poses > 0, "{r:?}");
}
