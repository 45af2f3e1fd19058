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
/// install reuses the workspace's target directory and profile, and
/// compiles nothing again: the package resolves the same dependency
/// features as the workspace build (clients/cli/Cargo.toml says how).
/// Seen failing with the tracker's `[[bin]]` taken out of the package
/// (`skelstream-tracker is not installed`), and with the cli's
/// `regex-syntax` line taken out (18 crates compiled again, from
/// regex-automata through tracing-subscriber and zenoh to the cli; the
/// first run of a difference compiles 44 and took 11 minutes here, past
/// this test's 600 s in one CI run).
#[test]
fn one_cargo_install_gives_a_skelstream_whose_run_works() {
    build_binaries();
    let workspace = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let built = bin("skelstream");
    let profile_dir = built.parent().expect("target/<profile>/skelstream");
    let target = profile_dir
        .parent()
        .expect("target/<profile>")
        .to_path_buf();
    // The profile the binaries were built in (`debug` is cargo's `dev`,
    // and `test`'s; `release` is also `bench`'s, which inherits it).
    let profile = match profile_dir.file_name().and_then(|n| n.to_str()) {
        Some("debug") | None => "dev",
        Some(other) => other,
    };
    let root = scratch_dir("cli-install");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = run_with_timeout(
        std::process::Command::new(cargo)
            .args(["install", "--path"])
            .arg(workspace.join("clients/cli"))
            .args(["--profile", profile])
            .args(["--locked", "--offline", "--no-track", "--root"])
            .arg(&root)
            .env("CARGO_TARGET_DIR", &target)
            .env("CARGO_TERM_COLOR", "never"),
        Duration::from_secs(600),
    );
    let log = stderr(&out);
    assert!(out.status.success(), "cargo install: {log}");
    // cargo said what it did (a quiet cargo would pass the check below
    // without it).
    assert!(
        log.contains("Installing"),
        "cargo install printed no `Installing` line: {log}"
    );
    let compiled: Vec<&str> = log
        .lines()
        .filter(|l| l.trim_start().starts_with("Compiling "))
        .collect();
    assert!(
        compiled.is_empty(),
        "cargo install compiled {} crate(s) again (the package's dependency features differ \
         from the workspace build's: see clients/cli/Cargo.toml): {compiled:#?}",
        compiled.len()
    );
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
            describe(&built)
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
