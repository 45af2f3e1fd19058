//! The client against real pipelines: a spawned synthetic pipeline's poses
//! and skeletons; frames injected into a pipeline whose own source is idle.

use std::time::Duration;

use skelstream_client::{Graph, PipelineBuilder, skelstream_protocol::pose_status};

const T: Duration = Duration::from_secs(60);

#[test]
fn poses_and_skeletons_of_a_spawned_pipeline() {
    let p = PipelineBuilder::new(skelstream_tests::bin("skelstream"))
        .args(["--fps", "100", "--model", "arm2"])
        .spawn()
        .unwrap();
    p.wait_ready(T).unwrap();
    let client = p.client().unwrap();
    let mut skeletons = client.skeletons().unwrap();
    let poses = p.wait_for_poses(50, T).unwrap();
    assert!(
        poses.windows(2).all(|w| w[0].head.seq < w[1].head.seq),
        "in order"
    );
    assert!(poses.iter().all(|p| p.dof == 2 && p.effector_count == 1));
    let tracked = poses
        .iter()
        .filter(|p| p.status != pose_status::LOST)
        .count();
    assert!(tracked >= 45, "{tracked} of 50 tracked");
    // The latency trace is complete: every stage stamped it, in order
    // (each received after the one before published). Seen failing with
    // the distance-map stage's received stamp left at 0.
    for p in &poses {
        let t = &p.head.trace;
        let mut last = t.capture_ns;
        for (i, s) in t.stages.iter().enumerate() {
            assert!(
                s.received_ns >= last && s.published_ns >= s.received_ns,
                "stage {i} of frame {}: {t:?}",
                p.head.seq
            );
            last = s.published_ns;
        }
    }
    let s = skeletons.next(T).unwrap().expect("a skeleton");
    let mut g = Graph::default();
    s.graph(&mut g).unwrap();
    assert!(g.nodes.len() >= 2, "{g:?}");
    drop(s);
    let report = p.stop().unwrap();
    assert!(report["frames"]["published"].as_u64().unwrap() >= 50);
}

#[test]
fn injected_frames_are_tracked() {
    let p = PipelineBuilder::new(skelstream_tests::bin("skelstream"))
        .idle_source()
        .args(["--model", "arm2"])
        .spawn()
        .unwrap();
    p.wait_ready(T).unwrap();
    let client = p.client().unwrap();
    let mut poses = client.poses().unwrap();
    let mut injector = client.injector(640 * 480).unwrap();
    // The arm2 preset at rest: links of 100 and 80 px from the base (320, 240) to the right.
    let (w, h) = (640, 480);
    for seq in 0..20u64 {
        injector
            .send_with(seq, w, h, |m| {
                m.fill(0);
                for y in 232..=248 {
                    for x in 312..=500 {
                        m[y * w + x] = 1;
                    }
                }
            })
            .unwrap();
        let pose = poses
            .next(T)
            .unwrap()
            .expect("a pose for every injected frame");
        assert_eq!(pose.head.seq, seq);
    }
    let report = p.stop().unwrap();
    assert_eq!(report["stages"]["distmap"]["processed"], 20, "{report}");
}
