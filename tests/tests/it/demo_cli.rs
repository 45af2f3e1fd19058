//! `skelstream demo`: the four stages in one process on the synthetic source.

use skelstream_tests::{skelstream, stderr};

#[test]
fn demo_reports_latency_and_accuracy() {
    let out = skelstream(&["demo", "--model", "arm2", "--frames", "60", "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["frames"], 60);
    for stage in ["source", "distmap", "skeleton", "tracker", "frame_to_pose"] {
        let s = &v["latency_us"][stage];
        let (p50, p99, max) = (
            s["p50"].as_f64().unwrap(),
            s["p99"].as_f64().unwrap(),
            s["max"].as_f64().unwrap(),
        );
        assert!(p50 > 0.0 && p50 <= p99 && p99 <= max, "{stage}: {s}");
    }
    let a = &v["accuracy"];
    assert!(a["joint_rmse_deg"].as_f64().unwrap() <= 1.0, "{a}");
    assert!(
        a["effector_error_px"]["median"].as_f64().unwrap() <= 1.0,
        "{a}"
    );
    assert!(a["tracked_fraction"].as_f64().unwrap() >= 0.99, "{a}");
    let text = skelstream(&["demo", "--frames", "5"]);
    assert!(text.status.success());
    assert!(String::from_utf8_lossy(&text.stdout).contains("accuracy: joint RMSE"));
    let bad = skelstream(&["demo", "--frames", "0"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(stderr(&bad).contains("--frames"));
}

/// `--fps` paces the frames at their slots: 20 frames at 10 fps take at
/// least 19 periods (1.9 s), and the report says the rate; without it they
/// run back to back (the whole process, start and model included, takes
/// well under a second here).
#[test]
fn demo_paces_frames_at_fps() {
    // Built first: the clock times the run alone, not a build.
    skelstream_tests::build_binaries();
    let t = std::time::Instant::now();
    let out = skelstream(&[
        "demo", "--model", "arm2", "--frames", "20", "--fps", "10", "--json",
    ]);
    let took = t.elapsed().as_secs_f64();
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["fps"], 10.0);
    assert!(took >= 19.0 / 10.0, "20 frames at 10 fps in {took} s");
    let free: serde_json::Value = serde_json::from_slice(
        &skelstream(&["demo", "--model", "arm2", "--frames", "20", "--json"]).stdout,
    )
    .unwrap();
    assert!(free["fps"].is_null(), "{free}");
    for bad in ["0", "-5", "NaN", "1e9"] {
        let out = skelstream(&["demo", "--frames", "5", &format!("--fps={bad}")]);
        assert_eq!(out.status.code(), Some(2), "--fps {bad}");
        assert!(stderr(&out).contains("--fps"), "{}", stderr(&out));
    }
}
