//! `skelstream ik` over JSON Lines, as a real process.

use std::io::Write;
use std::process::{Command, Stdio};

use skelstream_tests::{bin, scratch_dir, skelstream, stderr};

fn ik(args: &[&str], input: &str) -> (Vec<serde_json::Value>, std::process::Output) {
    let mut child = skelstream_tests::spawn_cmd(
        Command::new(bin("skelstream"))
            .arg("ik")
            .args(args)
            .stdin(Stdio::piped()),
    );
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.as_bytes())
        .unwrap();
    let out = skelstream_tests::wait_with_timeout(child, std::time::Duration::from_secs(60));
    let lines = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    (lines, out)
}

#[test]
fn solves_each_line_and_answers_bad_lines_in_place() {
    let input = [
        r#"{"targets": {"hand": [400, 340]}}"#,
        "not json",
        r#"{"targets": {"foot": [1, 2]}}"#,
        r#"{"targets": {"hand": [400, 340]}, "seed": [1]}"#,
        r#"{"targets": {"hand": [400, 340]}, "seed": [1, 1e999]}"#,
        r#"{"targets": {"hand": [400, 340], "elbow": [320, 340]}, "seed": [80, -80]}"#,
        r#"{"targets": {"hand": [900, 240]}}"#,
    ]
    .join("\n");
    for solver in ["pinv", "dls", "transpose", "ccd", "analytic"] {
        let (lines, out) = ik(
            &["--model", "arm2", "--solver", solver, "--eps", "0.5"],
            &input,
        );
        assert!(out.status.success(), "{}", stderr(&out));
        assert_eq!(lines.len(), 7, "{solver}: {lines:?}");
        let first = &lines[0];
        assert_eq!(first["status"], "converged", "{solver}: {first}");
        let hand = first["effectors"]["hand"].as_array().unwrap();
        let (x, y) = (hand[0].as_f64().unwrap(), hand[1].as_f64().unwrap());
        assert!(
            ((x - 400.0).powi(2) + (y - 340.0).powi(2)).sqrt() <= 0.5,
            "{solver}: {first}"
        );
        assert!(first["error"].as_f64().unwrap() <= 0.5);
        assert_eq!(first["params"].as_array().unwrap().len(), 2);
        assert!(first["micros"].as_f64().unwrap() >= 0.0 && first["iterations"].as_u64().is_some());
        for (k, needle) in [
            (1, "invalid JSON"),
            (2, "unknown effector or joint `foot`"),
            (3, "seed has 1 values"),
            (4, "line 5"),
        ] {
            let msg = lines[k]["error_message"]
                .as_str()
                .unwrap_or_else(|| panic!("{solver}: line {k}: {}", lines[k]));
            assert!(msg.contains(needle), "{solver}: {msg}");
        }
        if solver != "analytic" {
            // The elbow's pivot as a target too: both reached, the elbow bent down.
            assert_eq!(lines[5]["status"], "converged", "{solver}: {}", lines[5]);
        }
        // Out of reach (180 px of arm, target 580 px away).
        assert_ne!(lines[6]["status"], "converged");
        assert!(
            lines[6]["params"]
                .as_array()
                .unwrap()
                .iter()
                .all(|v| v.as_f64().unwrap().is_finite())
        );
    }
}

#[test]
fn bad_models_and_flags_are_refused() {
    let dir = scratch_dir("ik_bad_models");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "name = \"x\"\n[[joint]]\nname = \"a\"\nkind = \"revolute\"\nlink = [10.0, 0.0]\nlimits = [5.0, 1.0]\n").unwrap();
    for (args, needle) in [
        (
            vec!["ik", "--model", bad.to_str().unwrap()],
            "joint[0] (a).limits",
        ),
        (vec!["ik", "--model", "arm9"], "not a preset"),
        (
            vec!["ik", "--model", "arm2", "--solver", "newton"],
            "invalid value 'newton' for '--solver <SOLVER>'",
        ),
        (
            vec!["ik", "--model", "arm2", "--eps", "-1"],
            "invalid --eps",
        ),
    ] {
        let out = skelstream(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(stderr(&out).contains(needle), "{args:?}: {}", stderr(&out));
        assert_eq!(stderr(&out).trim_end().lines().count(), 1);
    }
}
