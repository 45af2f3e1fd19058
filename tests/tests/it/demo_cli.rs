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

/// Harder sequences of the same ground truth: `--speed 3` shows every
/// third step of the trajectory, `--gaps 20:25` leaves 25 steps out after
/// every 20 frames, `--drop` leaves steps out at random, `--boundary-noise`
/// flips outline pixels; the summary says
/// how many steps the frames covered, and gives each joint's RMSE, whose
/// mean square is the overall one. Seen failing with the speed ignored
/// (60 steps, not 178); with every joint's error summed into the first,
/// only the test that each joint has an error of its own fails (the mean
/// square holds by construction).
#[test]
fn demo_plays_faster_sequences_with_gaps_and_drops_and_scores_each_joint() {
    let run = |extra: &[&str]| {
        let mut args = vec!["demo", "--model", "arm3", "--frames", "60", "--json"];
        args.extend_from_slice(extra);
        let out = skelstream(&args);
        assert!(out.status.success(), "{extra:?}: {}", stderr(&out));
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    };
    let plain = run(&[]);
    assert_eq!(plain["sequence_steps"], 60);
    let fast = run(&["--speed", "3"]);
    assert_eq!(fast["sequence_steps"], 1 + 59 * 3);
    // Frames 20 and 40 come after a gap of 25 steps each.
    let gaps = run(&["--gaps", "20:25"]);
    assert_eq!(gaps["sequence_steps"], 60 + 2 * 25);
    let dropped = run(&["--drop", "0.2"]);
    let steps = dropped["sequence_steps"].as_u64().unwrap();
    assert!(
        (65..=100).contains(&steps),
        "{steps} steps for 60 frames at 20 % dropped"
    );
    assert_eq!(run(&["--drop", "0.2"])["sequence_steps"], steps, "seeded");
    for v in [&plain, &fast, &gaps] {
        let a = &v["accuracy"];
        let all = a["joint_rmse_deg"].as_f64().unwrap();
        let each: Vec<f64> = a["per_joint_rmse"]
            .as_object()
            .unwrap()
            .values()
            .map(|e| e.as_f64().unwrap())
            .collect();
        assert_eq!(each.len(), 3, "{a}");
        // Every joint is fitted with some error of its own.
        assert!(each.iter().all(|&e| e > 0.0), "{a}");
        let mean_square = each.iter().map(|e| e * e).sum::<f64>() / each.len() as f64;
        assert!((mean_square.sqrt() - all).abs() < 1e-9, "{a}");
    }
    // A faster figure is harder to follow, not easier.
    let (p, f) = (
        plain["accuracy"]["joint_rmse_deg"].as_f64().unwrap(),
        fast["accuracy"]["joint_rmse_deg"].as_f64().unwrap(),
    );
    assert!(f >= p, "speed 3: {f}°, speed 1: {p}°");
    // A ragged outline reaches the tracker (its error differs from the
    // clean figure's), the same twice for one seed.
    let ragged = run(&["--boundary-noise", "0.1"]);
    assert_eq!(ragged["boundary_noise"], 0.1);
    let r = ragged["accuracy"]["joint_rmse_deg"].as_f64().unwrap();
    assert!((r - p).abs() > 1e-6, "boundary noise 0.1: {r}°, clean {p}°");
    assert_eq!(
        run(&["--boundary-noise", "0.1"])["accuracy"]["joint_rmse_deg"],
        ragged["accuracy"]["joint_rmse_deg"],
        "seeded"
    );
    for bad in [
        ["--boundary-noise", "1.5"],
        ["--gaps", "0:5"],
        ["--gaps", "20"],
        ["--drop", "0.9"],
        ["--speed", "0"],
    ] {
        let out = skelstream(&[&["demo", "--frames", "5"][..], &bad[..]].concat());
        assert_eq!(out.status.code(), Some(2), "{bad:?}: {}", stderr(&out));
    }
}

/// The background method's clean-up smooths the outline with a median
/// (`[source.cleanup] median_radius`, 2 by default): the camera's view
/// of each arm (the cloth over the texture, noise σ 8, calibrated)
/// tracks at least 15 % better with it than without. Measured: arm2
/// 0.295° against 0.414°, arm3 0.532° against 0.789°, arm6 1.198°
/// against 1.528°. Seen failing with the median skipped in the clean-up
/// (arm2 0.414° both ways). The median's own exactness is the source
/// crate's property test (a majority taken as at least half the window
/// fails there; here it moves arm2 by 0.03° only).
#[test]
fn a_camera_silhouette_is_smoothed_before_its_skeleton() {
    let run = |model: &str, extra: &[&str]| -> serde_json::Value {
        let mut args = vec![
            "demo",
            "--model",
            model,
            "--frames",
            "600",
            "--appearance",
            "gray",
            "--noise-sigma",
            "8",
            "--calibrate",
            "--json",
        ];
        args.extend_from_slice(extra);
        let out = skelstream(&args);
        assert!(out.status.success(), "{}", stderr(&out));
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let rmse = |v: &serde_json::Value| v["accuracy"]["joint_rmse_deg"].as_f64().unwrap();
    for model in ["arm2", "arm3", "arm6"] {
        let smoothed = run(model, &[]);
        let ragged = run(model, &["--median-radius", "0"]);
        assert_eq!(ragged["cleanup"]["median_radius"], 0);
        let (s, r) = (rmse(&smoothed), rmse(&ragged));
        eprintln!("{model}: {s:.3}° with the median, {r:.3}° without");
        assert!(s <= 0.85 * r, "{model}: {s}° with the median, {r}° without");
        assert!(smoothed["accuracy"]["tracked_fraction"].as_f64().unwrap() >= 0.99);
    }
    let bad = skelstream(&["demo", "--appearance", "gray", "--median-radius", "8"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(
        stderr(&bad).contains("cleanup.median_radius"),
        "{}",
        stderr(&bad)
    );
}
