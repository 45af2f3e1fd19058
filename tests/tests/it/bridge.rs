//! The Zenoh bridge over loopback, with Zenoh peers in separate
//! processes: a remote consumer gets every pose in order with its latency
//! trace; frames from a remote publisher are tracked by the local
//! pipeline; a killed bridge is restarted without the pipeline; a peer that
//! goes away does not stall the local stages; Python (`eclipse-zenoh`)
//! reads the same bytes.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use skelstream_bridge::{Kind, decode, encode, key, value};
use skelstream_protocol::{FrameHeader, Head, Pose, pixel};
use skelstream_tests::*;
use zenoh::Wait;

fn peer(listen: Option<u16>, connect: Option<u16>) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    if let Some(p) = listen {
        c.insert_json5("listen/endpoints", &format!("[\"tcp/127.0.0.1:{p}\"]"))
            .unwrap();
    }
    if let Some(p) = connect {
        c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{p}\"]"))
            .unwrap();
    }
    zenoh::open(c).wait().unwrap()
}

/// `skelstream run` arguments (and the report's path) for pipeline `name`
/// whose bridge connects to a remote peer listening on `zport`.
fn bridged_run(
    test: &str,
    name: &str,
    prefix: &str,
    zport: u16,
    extra: &[&str],
) -> (Vec<String>, std::path::PathBuf) {
    let dir = scratch_dir(test);
    let config = dir.join("pipeline.toml");
    std::fs::write(
        &config,
        format!("[bridge]\nenabled = true\nconnect = [\"tcp/127.0.0.1:{zport}\"]\n"),
    )
    .unwrap();
    let report = dir.join("report.json");
    let mut args = run_args(name, prefix, &report);
    args.extend(["--config", config.to_str().unwrap()].map(String::from));
    args.extend(extra.iter().map(|a| a.to_string()));
    (args, report)
}

#[test]
fn a_remote_consumer_gets_every_pose_in_order_with_its_trace() {
    let (name, prefix) = names("bridgepose");
    let zport = free_port();
    // The remote side listens; the bridge connects to it.
    let remote = peer(Some(zport), None);
    let sub = remote
        .declare_subscriber(key(&name, "pose"))
        .wait()
        .unwrap();
    let (args, report) = bridged_run(
        "bridge-poses",
        &name,
        &prefix,
        zport,
        &["--frames", "150", "--fps", "60", "--model", "arm2"],
    );
    let observer = Recorder::start(&name, &prefix);
    let out = run_ok(&args);
    // zenoh's own events reach the bridge's subscriber (default `info`:
    // its id, where it can be reached).
    let err = stderr(&out);
    assert!(
        err.lines()
            .any(|l| l.contains(" INFO skelstream-bridge[") && l.contains("] zenoh")),
        "no zenoh event in the bridge's log:\n{err}"
    );
    let mut poses: Vec<Pose> = Vec::new();
    while let Ok(Some(s)) = sub.recv_timeout(Duration::from_secs(2)) {
        let bytes = s.payload().to_bytes();
        let (k, body) = decode(&bytes).unwrap();
        assert_eq!(k, Kind::Pose);
        let (p, rest): (Pose, _) = value(k, body, true).unwrap();
        assert!(rest.is_empty());
        poses.push(p);
    }
    let r = read_report(&report);
    observer.finish().assert_observed(&r);
    let local = r.frames.poses as usize;
    assert_eq!(
        poses.len(),
        local,
        "every pose of the pipeline crossed the bridge"
    );
    assert!(
        poses.windows(2).all(|w| w[0].head.seq < w[1].head.seq),
        "in order"
    );
    for p in &poses {
        let t = &p.head.trace;
        assert!(
            t.capture_ns > 0 && t.stages[3].published_ns >= t.capture_ns,
            "trace: {t:?}"
        );
    }
    let b = r.bridge.expect("the bridge ran");
    assert_eq!(b.poses_forwarded as usize, local, "{b:?}");
    assert!(b.capture_to_network.p50 > 0.0, "{b:?}");
    assert_eq!(r.restarts["bridge"], 0);
    assert!(leftovers(&prefix).is_empty(), "{:?}", leftovers(&prefix));
}

#[test]
fn remote_frames_are_tracked_and_a_killed_bridge_comes_back_without_the_pipeline() {
    let (name, prefix) = names("bridgeframes");
    let zport = free_port();
    let remote = peer(Some(zport), None);
    let poses_back = remote
        .declare_subscriber(key(&name, "pose"))
        .wait()
        .unwrap();
    let frames_out = remote
        .declare_publisher(key(&name, "frames"))
        .wait()
        .unwrap();
    let (args, report) = bridged_run(
        "bridge-frames",
        &name,
        &prefix,
        zport,
        &[
            "--source", "y4m", "--model", "arm2", "--width", "640", "--height", "480",
        ],
    );
    let mut child = spawn_cmd(
        Command::new(bin("skelstream"))
            .args(&args)
            .stdin(Stdio::piped()),
    );
    let stdin = child.stdin.take();
    // A remote frame: arm2 at rest (links of 100 and 80 px from (320, 240)).
    let (w, h) = (640usize, 480usize);
    let mut mask = vec![0u8; w * h];
    for y in 232..=248 {
        for x in 312..=500 {
            mask[y * w + x] = 1;
        }
    }
    let send = |seq: u64| {
        let header = FrameHeader {
            head: Head {
                seq,
                index: seq,
                ..Head::default()
            },
            width: w as u32,
            height: h as u32,
            stride: w as u32,
            format: pixel::MASK8,
        };
        let mut buf = Vec::new();
        encode(Kind::Frame, &header, &mask, &mut buf);
        frames_out.put(buf).wait().unwrap();
    };
    // Frames go until poses come back: the bridge and pipeline start in
    // their own time.
    let got = |from: u64, deadline: Duration| -> Option<Pose> {
        let end = Instant::now() + deadline;
        let mut seq = from;
        while Instant::now() < end {
            send(seq);
            seq += 1;
            // (A restarted bridge first forwards the poses it missed while
            // it was down, from the pose topic's history.)
            while let Ok(Some(s)) = poses_back.recv_timeout(Duration::from_millis(200)) {
                let bytes = s.payload().to_bytes();
                let (k, body) = decode(&bytes).unwrap();
                if let Some((p, _)) = value::<Pose>(k, body, true).ok()
                    && p.head.seq >= from
                {
                    return Some(p);
                }
            }
        }
        None
    };
    let p = got(0, Duration::from_secs(60)).expect("a pose of a remote frame");
    assert_eq!(p.dof, 2);
    assert!(
        p.head.seq < 1000,
        "the pose of one of our remote frames: {}",
        p.head.seq
    );
    // Kill the bridge: the launcher restarts it, the pipeline goes on.
    let bridge = child_running(child.id(), "skelstream-bridge").expect("a bridge child");
    let stages_before: Vec<u32> = [
        "skelstream-source",
        "skelstream-distmap",
        "skelstream-skeleton",
        "skelstream-tracker",
    ]
    .iter()
    .map(|b| child_running(child.id(), b).unwrap())
    .collect();
    signal(bridge, libc::SIGKILL);
    while poses_back.try_recv().ok().flatten().is_some() {}
    let again = got(1000, Duration::from_secs(60)).expect("poses again after the bridge restarted");
    assert!(
        again.head.seq >= 1000,
        "a frame sent after the restart: {}",
        again.head.seq
    );
    let stages_after: Vec<u32> = [
        "skelstream-source",
        "skelstream-distmap",
        "skelstream-skeleton",
        "skelstream-tracker",
    ]
    .iter()
    .map(|b| child_running(child.id(), b).unwrap())
    .collect();
    assert_eq!(stages_before, stages_after, "the stages were not restarted");
    drop(stdin);
    signal(child.id(), libc::SIGTERM);
    let out = wait_with_timeout(child, TIMEOUT);
    assert!(out.status.success(), "{}", stderr(&out));
    let r = read_report(&report);
    assert_eq!(r.restarts["bridge"], 1, "{r:?}");
    for s in ["source", "distmap", "skeleton", "tracker"] {
        assert_eq!(r.restarts[s], 0, "{s}: {r:?}");
    }
    assert!(r.stages["distmap"].processed >= 2, "{r:?}");
    // The remote frames are accounted for per publisher: each bridge
    // incarnation's publisher has its own slot at the distance map, and
    // each one's frames add up.
    let bridges: Vec<_> = r
        .frames
        .publishers
        .iter()
        .filter(|(k, _)| k.starts_with("distmap/"))
        .collect();
    assert_eq!(bridges.len(), 2, "{:?}", r.frames.publishers);
    for (k, p) in &r.frames.publishers {
        assert_eq!(p.balance(), 0, "{k}: {p:?}");
    }
    assert!(bridges.iter().all(|(_, p)| p.poses >= 1), "{bridges:?}");
}

#[test]
fn a_remote_peer_that_goes_away_does_not_stall_the_pipeline() {
    let (name, prefix) = names("bridgegone");
    let zport = free_port();
    let remote = peer(Some(zport), None);
    let sub = remote
        .declare_subscriber(key(&name, "pose"))
        .wait()
        .unwrap();
    let (args, report) = bridged_run(
        "bridge-gone",
        &name,
        &prefix,
        zport,
        &["--frames", "300", "--fps", "100", "--model", "arm2"],
    );
    let observer = Recorder::start(&name, &prefix);
    let child = spawn(&args);
    let mut n = 0;
    while n < 30 {
        if sub.recv_timeout(Duration::from_secs(60)).unwrap().is_none() {
            panic!("no pose over the bridge within 60 s");
        }
        n += 1;
    }
    drop(sub);
    remote.close().wait().unwrap();
    let out = wait_with_timeout(child, TIMEOUT);
    assert!(out.status.success(), "{}", stderr(&out));
    let r = read_report(&report);
    assert_eq!(r.frames.published, 300, "{r:?}");
    assert!(r.frames.poses >= 285, "the stages went on: {r:?}");
    observer.finish().assert_observed(&r);
}
