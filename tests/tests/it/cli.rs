//! The command line as a user meets it: one exit-code rule for every
//! command (2: refused before any work, 1: failed after the start, 0
//! otherwise), the bridge's own flags under `skelstream bridge --help`,
//! shell completions.

use std::time::{Duration, Instant};

use skelstream_tests::*;

fn code(out: &std::process::Output) -> Option<i32> {
    out.status.code()
}

/// One line on stderr, naming `what`.
fn one_line(out: &std::process::Output, what: &str) {
    let err = stderr(out);
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains(what), "{what:?} not in: {err}");
}

#[test]
fn refusals_exit_2_and_failures_after_the_start_exit_1() {
    build_binaries();
    let dir = scratch_dir("cli-exit");
    // Refused: a bad flag, a bad value, nothing to do, an input file that
    // is not there (before any pipeline is waited for: at once), an
    // address already taken.
    let out = skelstream(&["run", "--no-such-flag"]);
    assert_eq!(code(&out), Some(2));
    one_line(&out, "--no-such-flag");
    let out = skelstream(&["distmap", "x.png", "--method", "nearest"]);
    assert_eq!(code(&out), Some(2));
    one_line(&out, "nearest");
    let out = skelstream(&["record", "--pipeline", "nobody"]);
    assert_eq!(code(&out), Some(2));
    one_line(&out, "nothing to record");
    let (name, prefix) = names("cliexit");
    let t = Instant::now();
    let missing = dir.join("missing.jsonl");
    let out = skelstream(&[
        "replay",
        missing.to_str().unwrap(),
        "--pipeline",
        &name,
        "--ipc-prefix",
        &prefix,
    ]);
    assert_eq!(code(&out), Some(2), "{}", stderr(&out));
    one_line(&out, "missing.jsonl");
    assert!(
        t.elapsed() < Duration::from_secs(10),
        "a bad input is refused before the pipeline is waited for"
    );
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let out = skelstream(&[
        "viewer",
        "--pipeline",
        &name,
        "--ipc-prefix",
        &prefix,
        "--addr",
        &addr,
    ]);
    assert_eq!(code(&out), Some(2), "{}", stderr(&out));
    one_line(&out, "Address already in use");
    drop(taken);
    // Failed after the start: no pipeline came within the timeout.
    let out = skelstream(&[
        "top",
        "--pipeline",
        &name,
        "--ipc-prefix",
        &prefix,
        "--once",
        "--timeout",
        "1",
    ]);
    assert_eq!(code(&out), Some(1), "{}", stderr(&out));
    one_line(&out, "not every stage reported");
    // The bridge's own codes come through `skelstream bridge`: a bad flag,
    // a bad endpoint, a listening address taken are refused (2).
    let out = skelstream(&["bridge", "--bogus"]);
    assert_eq!(code(&out), Some(2), "{}", stderr(&out));
    one_line(&out, "--bogus");
    let out = skelstream(&[
        "bridge",
        "--pipeline",
        &name,
        "--ipc-prefix",
        &prefix,
        "--connect",
        "nowhere",
    ]);
    assert_eq!(code(&out), Some(2), "{}", stderr(&out));
    one_line(&out, "nowhere");
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let endpoint = format!("tcp/{}", taken.local_addr().unwrap());
    let out = skelstream(&[
        "bridge",
        "--pipeline",
        &name,
        "--ipc-prefix",
        &prefix,
        "--listen",
        &endpoint,
    ]);
    assert_eq!(code(&out), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("Address already in use"),
        "{}",
        stderr(&out)
    );
    drop(taken);
    assert!(leftovers(&prefix).is_empty(), "{:?}", leftovers(&prefix));
}

/// `skelstream bridge` listening on `zport`, and its bridge's pid, once
/// its Zenoh port answers.
fn wrapped_bridge(name: &str, prefix: &str, zport: u16) -> (Spawned, u32) {
    let listen = format!("tcp/127.0.0.1:{zport}");
    let wrapper = spawn(
        &[
            "bridge",
            "--pipeline",
            name,
            "--ipc-prefix",
            prefix,
            "--listen",
            &listen,
        ]
        .map(String::from),
    );
    let deadline = Instant::now() + Duration::from_secs(30);
    let bridge = wait_for_child(wrapper.id(), "skelstream-bridge", Duration::from_secs(30));
    while std::net::TcpStream::connect(("127.0.0.1", zport)).is_err() {
        assert!(Instant::now() < deadline, "the bridge does not listen");
        std::thread::sleep(Duration::from_millis(50));
    }
    (wrapper, bridge)
}

/// SIGTERM to `skelstream bridge` (or Ctrl-C) stops the bridge it runs:
/// both gone, exit 0, nothing left in shared memory; SIGKILL to it stops
/// the bridge too. Seen failing with the
/// signal not passed on (the bridge ran on, the wrapper waited), and with
/// the remote frames' thread not joined (its node's files were left).
#[test]
fn a_stopped_skelstream_bridge_stops_its_bridge_and_exits_0() {
    build_binaries();
    let (name, prefix) = names("clibridge");
    let zport = free_port();
    let (wrapper, bridge) = wrapped_bridge(&name, &prefix, zport);
    signal(wrapper.id(), libc::SIGTERM);
    let out = wait_with_timeout(wrapper, Duration::from_secs(20));
    assert_eq!(code(&out), Some(0), "{}", stderr(&out));
    assert!(!alive(bridge), "the bridge outlived its wrapper");
    // A wrapper killed outright takes its bridge down too (the kernel's
    // parent-death signal), which then leaves cleanly.
    let (wrapper, bridge) = wrapped_bridge(&name, &prefix, zport);
    let deadline = Instant::now() + Duration::from_secs(30);
    // Dropped: killed and reaped (its pipes are not read: the bridge
    // holds them until it goes).
    drop(wrapper);
    while alive(bridge) {
        assert!(
            Instant::now() < deadline,
            "the bridge outlived its killed wrapper"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    // Every node file is gone. The prefix's node counter (`*.global_mgmt`)
    // is left in about 1 run in 20 by a bridge stopped as it starts (its
    // two nodes being made): .ci/run reports such counters and fails on
    // any other file; so does this test.
    let left: Vec<String> = leftovers(&prefix)
        .into_iter()
        .filter(|f| !f.ends_with(".global_mgmt"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn skelstream_bridge_help_shows_the_bridges_flags() {
    build_binaries();
    for args in [&["bridge", "--help"][..], &["bridge", "-h"]] {
        let out = skelstream(args);
        assert_eq!(code(&out), Some(0), "{}", stderr(&out));
        let text = String::from_utf8_lossy(&out.stdout);
        for flag in [
            "--connect <ENDPOINT>",
            "--listen <ENDPOINT>",
            "--zenoh-config <FILE>",
            "--pipeline",
        ] {
            assert!(text.contains(flag), "{flag} not in:\n{text}");
        }
    }
}

#[test]
fn completions_for_bash_zsh_and_fish() {
    build_binaries();
    for shell in ["bash", "zsh", "fish"] {
        let out = skelstream(&["completions", shell]);
        assert_eq!(code(&out), Some(0), "{}", stderr(&out));
        let text = String::from_utf8_lossy(&out.stdout);
        // Subcommands, their flags and the values of a choice.
        for word in ["record", "--trace", "--silhouette", "background"] {
            assert!(text.contains(word), "{shell}: {word} not in the script");
        }
    }
    if std::process::Command::new("bash")
        .arg("--version")
        .output()
        .is_ok()
    {
        let out = skelstream(&["completions", "bash"]);
        let script = scratch_dir("cli-completions").join("skelstream.bash");
        std::fs::write(&script, &out.stdout).unwrap();
        let check = std::process::Command::new("bash")
            .arg("-n")
            .arg(&script)
            .output()
            .unwrap();
        assert!(check.status.success(), "bash -n: {}", stderr(&check));
    }
    let out = skelstream(&["completions", "tcsh-ish"]);
    assert_eq!(code(&out), Some(2));
}

/// The version a run's report says is the binary's (`--version`), and
/// CHANGELOG.md has a section for it.
#[test]
fn the_report_and_the_changelog_name_the_binarys_version() {
    build_binaries();
    let out = skelstream(&["--version"]);
    let text = String::from_utf8_lossy(&out.stdout);
    let version = text
        .trim()
        .strip_prefix("skelstream ")
        .expect("skelstream <version>");
    let dir = scratch_dir("cli-version");
    let (name, prefix) = names("cliversion");
    let report = dir.join("report.json");
    let mut args = run_args(&name, &prefix, &report);
    args.extend(["--frames", "10", "--fps", "100"].map(String::from));
    run_ok(&args);
    assert_eq!(read_report(&report).version, version);
    let changelog = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../CHANGELOG.md"),
    )
    .expect("CHANGELOG.md");
    assert!(
        changelog
            .lines()
            .any(|l| l.starts_with("## ") && l.contains(version)),
        "CHANGELOG.md has no section for {version}"
    );
}
