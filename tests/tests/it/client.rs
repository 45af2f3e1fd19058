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
        .filter(|p| matches!(p.status, pose_status::TRACKED | pose_status::REACQUIRED))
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

/// `--motion crossing`: the pipeline's source plays the stick figure's
/// choreography of limbs crossing on purpose, and its ground truth is
/// that choreography's, frame by frame (seen failing with the source
/// drawing the sines whatever the key: frame 1 off by 2.0).
#[test]
fn the_pipeline_source_plays_the_crossing_choreography() {
    use skelstream_source::synthetic::Trajectory;
    let p = PipelineBuilder::new(skelstream_tests::bin("skelstream"))
        .args([
            "--fps",
            "100",
            "--model",
            "stick-figure",
            "--motion",
            "crossing",
        ])
        .spawn()
        .unwrap();
    p.wait_ready(T).unwrap();
    let client = p.client().unwrap();
    let mut truths = client.truths().unwrap();
    let model = skelstream_model::Model::load("stick-figure").unwrap();
    let tr = Trajectory::crossing(&model).unwrap();
    let mut want = vec![0.0; model.dof()];
    let (mut checked, mut phases) = (0, std::collections::BTreeSet::new());
    let deadline = std::time::Instant::now() + T;
    while checked < 120 && std::time::Instant::now() < deadline {
        let Some(t) = truths.next(Duration::from_millis(100)).unwrap() else {
            continue;
        };
        tr.params(t.seq as usize, &mut want);
        let worst = want
            .iter()
            .zip(&t.params[..model.dof()])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-9,
            "frame {}: {worst} from the choreography",
            t.seq
        );
        phases.insert(tr.phase(t.seq as usize).unwrap());
        checked += 1;
    }
    p.stop().unwrap();
    assert!(checked >= 120, "{checked} ground truths");
    assert!(phases.contains("arms crossed"), "{phases:?}");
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

/// `--publish-gray`: every gray frame goes out on the `camera` topic under
/// its silhouette's `seq`, and the silhouette is that very frame
/// segmented (Otsu is stateless: segmented again here, equal pixel for
/// pixel); `record --frames-dir` draws over it (the background dimmed to
/// 3/4 of the gray level); asking for it from a source with no gray frame
/// is refused before the start.
#[test]
fn gray_frames_are_published_beside_their_silhouettes_and_drawn_under_the_overlay() {
    use skelstream_client::Client;
    use skelstream_client::skelstream_protocol::pixel;
    use skelstream_source::segment::Segmenter;
    use skelstream_tests::*;
    use std::collections::BTreeMap;
    use std::process::Command;

    let dir = scratch_dir("camera-topic");
    let (name, prefix) = names("camera");
    let refused = run_with_timeout(
        Command::new(bin("skelstream"))
            .args(run_args(&name, &prefix, &dir.join("no.json")))
            .args(["--frames", "5", "--publish-gray"]),
        TIMEOUT,
    );
    assert_eq!(refused.status.code(), Some(2), "{}", stderr(&refused));
    assert!(
        stderr(&refused).contains("publish_gray"),
        "{}",
        stderr(&refused)
    );

    let config = dir.join("gray.toml");
    std::fs::write(
        &config,
        "[source]\nappearance = \"gray\"\nsilhouette = \"otsu\"\n",
    )
    .unwrap();
    let mut args = run_args(&name, &prefix, &dir.join("report.json"));
    args.extend(
        [
            "--frames",
            "80",
            "--fps",
            "10",
            "--model",
            "arm2",
            "--publish-gray",
            "--config",
        ]
        .map(String::from),
    );
    args.push(config.display().to_string());
    let pipeline = spawn(&args);
    let client = Client::connect_when_ready(&name, &prefix, T).unwrap();
    let (mut camera, mut frames) = (client.camera().unwrap(), client.frames().unwrap());
    let pictures = dir.join("pictures");
    let poses = dir.join("poses.jsonl");
    let recorder = spawn_cmd(
        record_cmd(&name, &prefix, 8, &poses)
            .arg("--frames-dir")
            .arg(&pictures),
    );
    let (mut grays, mut masks) = (BTreeMap::new(), BTreeMap::new());
    let deadline = std::time::Instant::now() + T;
    while masks.len() < 40 && std::time::Instant::now() < deadline {
        while let Some(g) = camera.next(Duration::ZERO).unwrap() {
            let h = *g.header();
            assert_eq!(h.format, pixel::GRAY8);
            assert_eq!(h.stride, h.width);
            grays.insert(
                h.head.seq,
                (h.width as usize, h.height as usize, g.data().to_vec()),
            );
        }
        if let Some(m) = frames.next(Duration::from_millis(50)).unwrap() {
            let h = *m.header();
            assert_eq!(h.format, pixel::MASK8);
            masks.insert(
                h.head.seq,
                m.data().iter().map(|&v| v != 0).collect::<Vec<bool>>(),
            );
        }
    }
    let out = wait_with_timeout(recorder, T);
    assert!(out.status.success(), "{}", stderr(&out));
    let params = skelstream_source::Params {
        appearance: skelstream_source::Appearance::Gray,
        silhouette: skelstream_source::Silhouette::Otsu,
        ..Default::default()
    };
    let mut paired = 0;
    for (seq, mask) in &masks {
        let Some((w, h, gray)) = grays.get(seq) else {
            continue;
        };
        let mut again = vec![0u8; w * h];
        Segmenter::new(&params, *w, *h)
            .unwrap()
            .segment(gray, *w, &mut again);
        let differ = again
            .iter()
            .zip(mask)
            .filter(|(a, m)| (**a != 0) != **m)
            .count();
        assert_eq!(
            differ, 0,
            "frame {seq}: the silhouette is not its gray frame segmented"
        );
        paired += 1;
    }
    assert!(
        paired >= 20,
        "{paired} of {} silhouettes had their gray frame",
        masks.len()
    );
    // The pictures: background pixels are a gray frame's, dimmed: the
    // pose's own frame's, or, when the recorder did not have it, the
    // newest it had (frames run ahead of poses: just before or after).
    let seqs: Vec<u64> = std::fs::read_to_string(&poses)
        .unwrap()
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["seq"]
                .as_u64()
                .unwrap()
        })
        .collect();
    assert_eq!(seqs.len(), 8);
    let mut checked = 0;
    for (k, seq) in seqs.iter().enumerate() {
        let img = image::open(pictures.join(format!("frame-{k:06}.png")))
            .unwrap()
            .into_rgb8();
        let shown = |s: u64| {
            let ((w, _, gray), mask) = (grays.get(&s)?, masks.get(&s)?);
            let (mut same, mut background) = (0, 0);
            for (i, (&g, &fg)) in gray.iter().zip(mask).enumerate() {
                if !fg {
                    background += 1;
                    let p = img.get_pixel((i % w) as u32, (i / w) as u32).0;
                    same += (p == [(g as u16 * 3 / 4) as u8; 3]) as usize;
                }
            }
            Some((same as f64 / background.max(1) as f64, s))
        };
        let Some((best, s)) = (seq.saturating_sub(8)..=seq + 8)
            .filter_map(shown)
            .max_by(|a, b| a.0.total_cmp(&b.0))
        else {
            continue;
        };
        eprintln!(
            "picture {k} (pose {seq}): {:.1} % of the background pixels show gray frame {s}",
            best * 100.0
        );
        checked += (best >= 0.9) as usize;
    }
    // This test's own subscription may miss a frame on a loaded machine
    // (latest wins): most pictures, not all, must find theirs.
    assert!(
        checked >= 5,
        "{checked} of 8 pictures show a gray frame seen here"
    );
    drop((camera, frames, client));
    let out = wait_with_timeout(pipeline, T);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(leftovers(&prefix).is_empty(), "{:?}", leftovers(&prefix));
}
