//! Faults: hung and crashing stages, a killed source, a killed launcher,
//! and hostile messages from a rogue publisher on the pipeline's services.

use std::time::{Duration, Instant};

use skelstream_protocol::{
    FrameHeader, Head, MAX_EDGES, SkelEdge, SkelNode, StageId, StageMetrics, Topic, node_kind,
    pixel,
};
use skelstream_runtime::Ipc;
use skelstream_runtime::ipc::notify;
use skelstream_tests::*;

fn fixture_config(dir: &std::path::Path, name: &str, prefix: &str) -> std::path::PathBuf {
    let fixture = bin("skelstream-fixture");
    let path = dir.join("pipeline.toml");
    std::fs::write(
        &path,
        format!(
            "[pipeline]\nname = \"{name}\"\nipc_prefix = \"{prefix}\"\nfps = 100.0\nframes = 400\n\
             [launcher]\nhang_timeout_ms = 1500\nstop_timeout_ms = 500\n\
             [launcher.stage.distmap]\nbinary = \"{}\"\n",
            fixture.display()
        ),
    )
    .unwrap();
    path
}

fn run_with_fixture(test: &str, fixture: &str) -> (skelstream_launcher::report::Report, String) {
    let dir = scratch_dir(test);
    let (name, prefix) = names(test);
    let config = fixture_config(&dir, &name, &prefix);
    let report = dir.join("report.json");
    let observer = Recorder::start(&name, &prefix);
    let child = spawn_cmd(
        std::process::Command::new(bin("skelstream"))
            .args([
                "run",
                "--quiet",
                "--config",
                config.to_str().unwrap(),
                "--report",
            ])
            .arg(&report)
            .env("SKELSTREAM_FIXTURE", fixture),
    );
    let out = wait_with_timeout(child, TIMEOUT);
    // The fixture publishes no distance map, so the run makes no pose: it
    // ends by itself and exits 1, saying so.
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(stderr(&out).contains("no pose"), "{}", stderr(&out));
    let r = read_report(&report);
    // The fixture may be down (crashed, or hung) when the last frames come.
    observer.finish().assert_observed_but_unseen(&r);
    assert!(leftovers(&prefix).is_empty(), "{:?}", leftovers(&prefix));
    (r, stderr(&out))
}

#[test]
fn a_hung_stage_is_detected_by_its_deadline_killed_and_restarted() {
    let (r, err) = run_with_fixture("hung", "hang-after=50");
    assert!(
        err.contains("stage distmap") && err.contains("hung"),
        "{err}"
    );
    assert!(r.hangs["distmap"] >= 1, "{r:?}");
    assert!(r.restarts["distmap"] >= 1, "{r:?}");
    for s in ["source", "skeleton", "tracker"] {
        assert_eq!(r.restarts[s], 0, "{s} kept running: {r:?}");
        assert_eq!(r.hangs[s], 0, "{s}: {r:?}");
    }
    assert_eq!(r.frames.published, 400, "the source kept running: {r:?}");
}

#[test]
fn a_crashing_stage_is_restarted_with_backoff_and_the_others_keep_running() {
    let (r, err) = run_with_fixture("crash", "crash-after=60");
    assert!(err.contains("stage distmap exited"), "{err}");
    assert!(err.contains("restarting in 100 ms"), "{err}");
    assert!(r.restarts["distmap"] >= 2, "{r:?}");
    for s in ["source", "skeleton", "tracker"] {
        assert_eq!(r.restarts[s], 0, "{s}: {r:?}");
    }
    // Every frame the fixture took is counted (refused) across its
    // incarnations.
    let d = &r.stages["distmap"];
    assert!(d.errors >= 120, "{d:?}");
}

/// A source killed with SIGKILL: restarted, it goes on from its ledger
/// (its `seq` and frame count carry on). Seen failing with the restarted
/// source not adopting its ledger (700 frames published, seqs repeated).
#[test]
fn a_killed_source_is_restarted() {
    let dir = scratch_dir("source-kill");
    let (name, prefix) = names("srckill");
    let report = dir.join("report.json");
    let mut args = run_args(&name, &prefix, &report);
    args.extend(["--frames", "600", "--fps", "100"].map(String::from));
    let observer = Recorder::start(&name, &prefix);
    let child = spawn(&args);
    observer.wait_for_poses(100);
    let victim = child_running(child.id(), "skelstream-source").expect("a source child");
    signal(victim, libc::SIGKILL);
    let out = wait_with_timeout(child, TIMEOUT);
    assert!(out.status.success(), "{}", stderr(&out));
    let r = read_report(&report);
    assert_eq!(r.restarts["source"], 1, "{r:?}");
    for s in ["distmap", "skeleton", "tracker"] {
        assert_eq!(r.restarts[s], 0, "{s}: {r:?}");
    }
    // The new source goes on from the first one's last frame (its ledger):
    // the seqs carry on without a repeat, and the run has its 600 frames.
    assert_eq!(r.frames.published, 600, "{r:?}");
    observer.finish().assert_observed(&r);
    assert!(leftovers(&prefix).is_empty(), "{:?}", leftovers(&prefix));
}

/// A launcher killed with SIGKILL: its stages follow it, the next start
/// of the same pipeline cleans up what it left, and a run with a private
/// prefix leaves no file at all, iceoryx2's node counter included. Seen
/// failing with the launcher's removal of the counter switched off, and
/// with the stages' (the `*.global_mgmt` counter left after the kill).
#[test]
fn a_killed_launcher_takes_its_stages_with_it_and_the_next_start_cleans_up() {
    let dir = scratch_dir("launcher-kill");
    let (name, prefix) = names("lnchkill");
    let report = dir.join("report.json");
    let args = run_args(&name, &prefix, &report);
    let observer = Recorder::poses_only(&name, &prefix);
    let mut child = spawn(&args);
    observer.wait_for_poses(20);
    let stages = children(child.id());
    assert_eq!(stages.len(), 4, "{stages:?}");
    // The observer's node goes first, while the pipeline runs (so that it
    // leaves the node counter): only the pipeline's processes are left to
    // clean up after the launcher.
    drop(observer);
    child.kill().unwrap();
    child.wait().unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while stages.iter().any(|&p| alive(p)) {
        assert!(Instant::now() < deadline, "stages outlived their launcher");
        std::thread::sleep(Duration::from_millis(20));
    }
    // The launcher's own node was left behind by the SIGKILL; the stages,
    // exiting, removed it, and the last of them the node counter.
    assert!(leftovers(&prefix).is_empty(), "{:?}", leftovers(&prefix));
    // And the same pipeline starts again.
    let mut args = run_args(&name, &prefix, &report);
    args.extend(["--frames".into(), "30".into()]);
    run_ok(&args);
    assert_eq!(read_report(&report).frames.published, 30);
    assert!(leftovers(&prefix).is_empty(), "{:?}", leftovers(&prefix));
}

/// Waits (bounded) until the distance-map worker has accounted for one
/// more input than `before` (processed or refused).
fn next_distmap_count(
    metrics: &skelstream_runtime::iceoryx2::port::subscriber::Subscriber<
        skelstream_runtime::Sv,
        StageMetrics,
        (),
    >,
    latest: &mut [StageMetrics; 4],
    s: usize,
    before: u64,
) -> u64 {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        while let Ok(Some(m)) = metrics.receive() {
            if (m.stage as usize) < 4 {
                latest[m.stage as usize] = *m;
            }
        }
        let now = latest[s].processed + latest[s].errors;
        if now > before {
            return now;
        }
        assert!(
            Instant::now() < deadline,
            "stage {s} did not take the input"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn hostile_messages_are_refused_and_counted_and_nothing_crashes() {
    let dir = scratch_dir("hostile");
    let (name, prefix) = names("hostile");
    let report = dir.join("report.json");
    // A y4m source that never gets a byte: the only frames are ours.
    let mut args = run_args(&name, &prefix, &report);
    args.extend([
        "--source".into(),
        "y4m".into(),
        "--model".into(),
        "arm2".into(),
        // Sized here: the stream never says its size.
        "--width".into(),
        "640".into(),
        "--height".into(),
        "480".into(),
    ]);
    let mut child = spawn_cmd(
        std::process::Command::new(bin("skelstream"))
            .args(&args)
            .stdin(std::process::Stdio::piped()),
    );
    let stdin = child.stdin.take();
    let ipc = Ipc::new(&name, "rogue", &prefix).unwrap();
    let metrics = ipc.subscriber(&ipc.metrics().unwrap()).unwrap();
    let mut latest = [StageMetrics::default(); 4];
    // Up when every stage has reported.
    let deadline = Instant::now() + Duration::from_secs(60);
    while latest.iter().any(|m| m.pid == 0) {
        while let Ok(Some(m)) = metrics.receive() {
            if (m.stage as usize) < 4 {
                latest[m.stage as usize] = *m;
            }
        }
        assert!(Instant::now() < deadline, "the pipeline did not come up");
        std::thread::sleep(Duration::from_millis(20));
    }
    let frames = ipc.frames_publisher(640 * 480).unwrap();
    let notifier = ipc.notifier(Topic::Frames).unwrap();
    let (w, h) = (640usize, 480usize);
    // (header width, height, stride, format, payload length, fill)
    let cases: [(u32, u32, u32, u32, usize, u8); 6] = [
        (640, 480, 640, pixel::MASK8, 100, 1), // header disagrees with payload
        (0, 0, 0, pixel::MASK8, 16, 1),        // zero-size frame
        (10000, 10000, 10000, pixel::MASK8, 64, 1), // beyond the configured maximum
        (640, 480, 640, 77, w * h, 1),         // unknown pixel format
        (640, 480, 640, pixel::MASK8, w * h, 0), // empty mask
        (640, 480, 640, pixel::MASK8, w * h, 1), // all foreground
    ];
    let mut count = 0;
    for (i, &(fw, fh, stride, format, len, fill)) in cases.iter().enumerate() {
        let sample = frames.loan_slice_uninit(len).unwrap();
        let mut sample = sample.write_from_fn(|_| fill);
        *sample.user_header_mut() = FrameHeader {
            head: Head {
                seq: i as u64,
                index: i as u64,
                ..Head::default()
            },
            width: fw,
            height: fh,
            stride,
            format,
        };
        sample.send().unwrap();
        notify(&notifier);
        count = next_distmap_count(&metrics, &mut latest, StageId::Distmap.index(), count);
    }
    // A rogue skeleton: an edge to a node that does not exist.
    let skeletons = ipc.publisher(&ipc.skeleton().unwrap()).unwrap();
    let skel_notifier = ipc.notifier(Topic::Skeleton).unwrap();
    let tracker_before =
        latest[StageId::Tracker.index()].processed + latest[StageId::Tracker.index()].errors;
    let sample = skeletons.loan_uninit().unwrap();
    // SAFETY: shared memory is initialised and a Skeleton is plain numbers.
    let mut sample = unsafe { sample.assume_init() };
    let m = sample.payload_mut();
    (m.width, m.height, m.node_count, m.edge_count, m.point_count) = (640, 480, 2, 1, 0);
    m.edges[0].a = 0;
    m.edges[0].b = 9;
    m.edges[MAX_EDGES - 1].a = u32::MAX;
    m.head.index = 1_000_000;
    sample.send().unwrap();
    notify(&skel_notifier);
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        while let Ok(Some(m)) = metrics.receive() {
            if (m.stage as usize) < 4 {
                latest[m.stage as usize] = *m;
            }
        }
        if latest[StageId::Tracker.index()].errors >= 1
            && latest[StageId::Tracker.index()].processed + latest[StageId::Tracker.index()].errors
                > tracker_before
        {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the tracker did not take the rogue skeleton"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    drop(stdin);
    signal(child.id(), libc::SIGTERM);
    let out = wait_with_timeout(child, TIMEOUT);
    assert!(out.status.success(), "{}", stderr(&out));
    let err = stderr(&out);
    let r = read_report(&report);
    let d = &r.stages["distmap"];
    assert_eq!(d.errors, 4, "{err}\n{d:?}");
    assert_eq!(d.processed, 2, "{d:?}");
    assert!(err.contains("payload has 100 bytes"), "{err}");
    assert!(err.contains("beyond the configured maximum"), "{err}");
    assert!(err.contains("unknown pixel format 77"), "{err}");
    assert!(err.contains("edge 0 joins node 9"), "{err}");
    assert_eq!(r.stages["tracker"].errors, 1, "{r:?}");
    // The empty mask gives a lost pose, not a crash.
    assert!(r.tracking.tracked_fraction < 1.0, "{r:?}");
    for s in ["source", "distmap", "skeleton", "tracker"] {
        assert_eq!(r.restarts[s], 0, "{s}: {err}");
    }
    drop((frames, notifier, skeletons, skel_notifier, metrics, ipc));
    release_prefix(&prefix);
    assert!(leftovers(&prefix).is_empty(), "{:?}", leftovers(&prefix));
}

/// Chaos: 3000 frames at 60 fps with the Zenoh bridge; every 1–3 s a
/// random process (a stage or the bridge, never the same twice running)
/// is killed with SIGKILL, 15 times, and one stage is hung once (SIGSTOP:
/// the real stage stops answering, and the launcher's watchdog must kill
/// it; the fixture would publish nothing). Seeded. After each fault the
/// pipeline recovers: a frame captured after it becomes a pose. At the
/// end the observer's accounting matches the report exactly, no process
/// and no file of the prefix is left, and the launcher's memory and
/// descriptors did not grow. Prints frames lost per fault and the
/// recovery times (README, fault model). Seen failing with the frame a
/// killed stage held not counted (`busy` not moved to `crashed`: 3000
/// published, 2999 accounted for).
#[test]
fn chaos_kills_and_a_hang_lose_only_what_they_must() {
    let dir = scratch_dir("chaos");
    let (name, prefix) = names("chaos");
    let config = dir.join("pipeline.toml");
    std::fs::write(
        &config,
        "[launcher]\nhang_timeout_ms = 1500\nstop_timeout_ms = 1000\n[bridge]\nenabled = true\n",
    )
    .unwrap();
    let report = dir.join("report.json");
    let mut args = run_args(&name, &prefix, &report);
    args.extend(
        [
            "--config",
            config.to_str().unwrap(),
            "--frames",
            "3000",
            "--fps",
            "60",
        ]
        .map(String::from),
    );
    let observer = Recorder::start(&name, &prefix);
    let child = spawn(&args);
    observer.wait_for_poses(60);
    let launcher = child.id();
    let seed: u64 = 0x00c4_a05e_ed00_0001;
    let mut rng = seed;
    let mut next = |n: u64| {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng % n
    };
    let processes = [
        "skelstream-source",
        "skelstream-distmap",
        "skelstream-skeleton",
        "skelstream-tracker",
        "skelstream-bridge",
    ];
    let mut last = usize::MAX;
    let mut recoveries = Vec::new();
    let mut footprint_after_warm_up = None;
    for fault in 0..16 {
        std::thread::sleep(Duration::from_millis(1000 + next(2000)));
        // The sixth fault is the hang, of a stage: it stops, and the
        // watchdog (1.5 s) must find and replace it.
        let hang = fault == 5;
        let mut which = next(processes.len() as u64 - hang as u64) as usize;
        if which == last {
            which = (which + 1) % (processes.len() - hang as usize);
        }
        last = which;
        let pid = child_running(launcher, processes[which])
            .unwrap_or_else(|| panic!("fault {fault}: no {} running", processes[which]));
        let t = skelstream_runtime::process::now_ns();
        signal(pid, if hang { libc::SIGSTOP } else { libc::SIGKILL });
        let back = observer
            .wait_for_pose_captured_after(t, Duration::from_secs(30))
            .unwrap_or_else(|| {
                panic!(
                    "fault {fault} ({} {}): no pose of a later frame within 30 s",
                    if hang { "hung" } else { "killed" },
                    processes[which]
                )
            });
        recoveries.push((processes[which], hang, back.saturating_sub(t) / 1000));
        if fault == 2 {
            footprint_after_warm_up = Some(footprint(launcher));
        }
    }
    let before = footprint_after_warm_up.unwrap();
    let after = footprint(launcher);
    let out = wait_with_timeout(child, Duration::from_secs(120));
    assert!(out.status.success(), "{}", stderr(&out));
    let r = read_report(&report);
    let seen = observer.finish();
    seen.assert_observed(&r);
    assert_eq!(r.frames.published, 3000, "{r:?}");
    let restarts: u32 = r.restarts.values().sum();
    let hangs: u32 = r.hangs.values().sum();
    assert_eq!(hangs, 1, "one hang, found by the watchdog: {r:?}");
    assert!(restarts >= 16, "every fault restarted: {r:?}");
    assert!(
        after.0 <= before.0 + 2048,
        "launcher RSS {} kB then {} kB",
        before.0,
        after.0
    );
    assert_eq!(before.1, after.1, "launcher descriptors");
    assert!(children(launcher).is_empty());
    assert!(leftovers(&prefix).is_empty(), "{:?}", leftovers(&prefix));
    let mut times: Vec<u64> = recoveries.iter().map(|r| r.2).collect();
    times.sort_unstable();
    let lost = r.frames.dropped() + r.frames.errors() + r.frames.in_flight_at_stop;
    eprintln!(
        "chaos (seed {seed:#x}): {} faults, {lost} frames lost of 3000 ({:.1} per fault), \
         recovery p50 {} ms max {} ms; {recoveries:?}",
        recoveries.len(),
        lost as f64 / recoveries.len() as f64,
        times[times.len() / 2] / 1000,
        times[times.len() - 1] / 1000,
    );
}

/// Frames of other publishers beside the pipeline's own, while the
/// synthetic source plays 600 frames at 60 fps: an injector on the frames
/// topic (steady at 200 fps, with bursts of 3) and one on the skeleton
/// topic (a two-node skeleton at about 140 fps, one in four of them
/// refused: an edge to a node that does not exist). Each enters at its
/// stage (the distance map, the tracker), every stage counts each
/// origin's frames apart (by the `origin_index` of its inputs), and the
/// report's per-publisher accounting is exact for each and matches the
/// observer's poses per origin; the injected frames outrun the pipeline,
/// so some are dropped past their stage of entry, and those drops and the
/// refusals are theirs. Seen failing with the entry stage not stamping
/// its code on foreign frames (their poses counted as the source's) and
/// with a skipped origin index not counted (`unseen` at `source`).
#[test]
fn every_publishers_frames_are_accounted_for_apart() {
    use skelstream_client::Client;
    use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
    let dir = scratch_dir("publishers");
    let (name, prefix) = names("publishers");
    let report = dir.join("report.json");
    let mut args = run_args(&name, &prefix, &report);
    args.extend(["--frames", "600", "--fps", "60"].map(String::from));
    let observer = Recorder::start(&name, &prefix);
    let child = spawn(&args);
    observer.wait_for_poses(10);
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let frames = {
        let (name, prefix, stop) = (name.clone(), prefix.clone(), stop.clone());
        std::thread::spawn(move || {
            let (w, h) = (640usize, 480usize);
            let mut bar = vec![0u8; w * h];
            for y in 232..=248 {
                bar[y * w + 312..=y * w + 500].fill(1);
            }
            let client = Client::connect(&name, &prefix).unwrap();
            let mut injector = client.injector(w * h).unwrap();
            let mut sent = 0u64;
            while !stop.load(Relaxed) {
                let burst = if sent.is_multiple_of(20) { 3 } else { 1 };
                for _ in 0..burst {
                    injector.send(1_000_000 + sent, &bar, w, h).unwrap();
                    sent += 1;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            sent
        })
    };
    let skeletons = {
        let (name, prefix, stop) = (name.clone(), prefix.clone(), stop.clone());
        std::thread::spawn(move || {
            let ipc = Ipc::new(&name, "skelinj", &prefix).unwrap();
            let publisher = ipc.publisher(&ipc.skeleton().unwrap()).unwrap();
            let notifier = ipc.notifier(Topic::Skeleton).unwrap();
            let mut sent = 0u64;
            while !stop.load(Relaxed) {
                let sample = publisher.loan_uninit().unwrap();
                // SAFETY: shared memory is initialised and a Skeleton is
                // plain numbers.
                let mut sample = unsafe { sample.assume_init() };
                let m = sample.payload_mut();
                m.head.seq = 2_000_000 + sent;
                (m.width, m.height, m.node_count, m.edge_count, m.point_count) =
                    (640, 480, 2, 1, 0);
                m.nodes[0] = SkelNode {
                    x: 320.0,
                    y: 240.0,
                    radius: 8.0,
                    degree: 1,
                    kind: node_kind::END,
                };
                m.nodes[1] = SkelNode {
                    x: 500.0,
                    ..m.nodes[0]
                };
                m.edges[0] = SkelEdge {
                    a: 0,
                    b: if sent % 4 == 3 { 9 } else { 1 },
                    length: 180.0,
                    points_start: 0,
                    points_end: 0,
                };
                sample.send().unwrap();
                notify(&notifier);
                sent += 1;
                std::thread::sleep(Duration::from_millis(7));
            }
            sent
        })
    };
    std::thread::sleep(Duration::from_secs(4));
    stop.store(true, Relaxed);
    let sent = [frames.join().unwrap(), skeletons.join().unwrap()];
    let out = wait_with_timeout(child, TIMEOUT);
    assert!(out.status.success(), "{}", stderr(&out));
    let r = read_report(&report);
    observer.finish().assert_observed(&r);
    let p = &r.frames.publishers;
    let keys: Vec<&str> = p.keys().map(String::as_str).collect();
    assert_eq!(keys, ["distmap/0", "source", "tracker/0"], "{p:?}");
    assert_eq!(p["source"].frames, 600, "{p:?}");
    for (k, stage, sent) in [
        ("distmap/0", "distmap", sent[0]),
        ("tracker/0", "tracker", sent[1]),
    ] {
        let f = &p[k];
        assert_eq!(f.entered_at, stage, "{k}: {f:?}");
        assert!(
            f.publisher.as_ref().is_some_and(|id| id.len() == 32),
            "{k}: {f:?}"
        );
        assert!(f.poses > 0 && f.frames <= sent, "{k}: {sent} sent: {f:?}");
    }
    let f = &p["distmap/0"];
    assert!(
        f.dropped_at["skeleton"] + f.dropped_at["tracker"] > 0,
        "no injected frame dropped past the distance map: {f:?}"
    );
    assert!(p["tracker/0"].errors_at["tracker"] > 0, "{p:?}");
    // The injected skeletons have no distance map: each fitted on the
    // skeleton alone, and counted.
    let unpaired = r.stages["tracker"].unpaired;
    assert!(unpaired >= p["tracker/0"].poses, "{unpaired}: {p:?}");
    assert!(leftovers(&prefix).is_empty(), "{:?}", leftovers(&prefix));
}
