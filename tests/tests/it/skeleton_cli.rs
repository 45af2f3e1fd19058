//! `skelstream skeleton`, run as a real process on real files.

use std::path::Path;

use skelstream_tests::{scratch_dir, skelstream, stderr};

/// A T of thick capsules, 255 on foreground.
fn write_t(path: &Path) {
    let (w, h) = (100u32, 80u32);
    let img = image::GrayImage::from_fn(w, h, |x, y| {
        let (x, y) = (x as f64, y as f64);
        let bar = (20.0..=80.0).contains(&x) && (y - 15.0).abs() <= 5.0;
        let stem = (x - 50.0).abs() <= 5.0 && (15.0..=70.0).contains(&y);
        image::Luma([if bar || stem { 255 } else { 0 }])
    });
    img.save(path).unwrap();
}

#[test]
fn writes_skeleton_graph_and_overlay() {
    let dir = scratch_dir("writes_skeleton_graph_and_overlay");
    let input = dir.join("t.png");
    write_t(&input);
    let (skel, graph, overlay) = (dir.join("s.png"), dir.join("g.json"), dir.join("o.png"));
    for method in ["medial", "zhang-suen", "guo-hall"] {
        let out = skelstream(&[
            "skeleton",
            input.to_str().unwrap(),
            "-o",
            skel.to_str().unwrap(),
            "--method",
            method,
            "--graph",
            graph.to_str().unwrap(),
            "--overlay",
            overlay.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{method}: {}", stderr(&out));
        let s = image::open(&skel).unwrap().to_luma8();
        assert_eq!(s.dimensions(), (100, 80));
        assert!(s.pixels().all(|p| p[0] == 0 || p[0] == 255));
        let on = s.pixels().filter(|p| p[0] == 255).count();
        assert!((80..200).contains(&on), "{method}: {on} skeleton pixels");
        let g: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&graph).unwrap()).unwrap();
        assert_eq!(
            (g["width"].as_u64(), g["height"].as_u64()),
            (Some(100), Some(80))
        );
        let nodes = g["nodes"].as_array().unwrap();
        let count = |k: &str| nodes.iter().filter(|n| n["kind"] == k).count();
        assert_eq!(
            (count("end"), count("junction")),
            (3, 1),
            "{method}: {nodes:?}"
        );
        let edges = g["edges"].as_array().unwrap();
        assert_eq!(edges.len(), 3);
        for e in edges {
            let pts = e["points"].as_array().unwrap();
            assert!(pts.len() >= 2 && pts.iter().all(|p| p.as_array().unwrap().len() == 3));
            assert!(e["length"].as_f64().unwrap() > 10.0);
        }
        let o = image::open(&overlay).unwrap().to_rgb8();
        assert_eq!(o.dimensions(), (100, 80));
        assert!(
            o.pixels().any(|p| p.0 == [0, 255, 0]),
            "end points drawn green"
        );
        assert!(
            o.pixels().any(|p| p.0 == [255, 40, 40]),
            "junction drawn red"
        );
    }
    let out = skelstream(&["skeleton", input.to_str().unwrap(), "--repeat", "3"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (v["method"].as_str(), v["runs"].as_u64()),
        (Some("medial"), Some(3))
    );
}

#[test]
fn bad_input_is_one_line_exit_2_and_no_output() {
    let dir = scratch_dir("skeleton_bad_input");
    let input = dir.join("t.png");
    write_t(&input);
    let garbage = dir.join("garbage.png");
    std::fs::write(&garbage, b"not an image").unwrap();
    let out_path = dir.join("s.png");
    let jpg = dir.join("s.jpg");
    let (i, o) = (input.to_str().unwrap(), out_path.to_str().unwrap());
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec![garbage.to_str().unwrap(), "-o", o], "garbage.png"),
        (
            vec![i, "-o", o, "--method", "voronoi"],
            "invalid value 'voronoi' for '--method <METHOD>'",
        ),
        (vec![i, "-o", o, "--prune", "-1"], "prune_min_length"),
        (vec![i, "-o", o, "--tolerance", "nan"], "tolerance"),
        (vec![i, "-o", jpg.to_str().unwrap()], "expected .png"),
        (vec![i], "missing output"),
    ];
    for (args, needle) in cases {
        let mut full = vec!["skeleton"];
        full.extend(args.iter().copied());
        let out = skelstream(&full);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: `{err}` lacks `{needle}`");
        assert!(!out_path.exists(), "{args:?} left an output");
    }
}

#[test]
fn reeb_writes_json_and_overlay() {
    let dir = scratch_dir("reeb_writes_json_and_overlay");
    let input = dir.join("t.png");
    write_t(&input);
    let (json, overlay) = (dir.join("r.json"), dir.join("r.png"));
    let out = skelstream(&[
        "reeb",
        input.to_str().unwrap(),
        "-o",
        json.to_str().unwrap(),
        "--overlay",
        overlay.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let g: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // A T under horizontal slices: the bar is born, splits into the stem
    // (and nothing else: the bar ends), the stem dies.
    let kinds: Vec<&str> = g["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["kind"].as_str().unwrap())
        .collect();
    assert_eq!(
        kinds.iter().filter(|k| **k == "birth").count(),
        1,
        "{kinds:?}"
    );
    assert_eq!(
        kinds.iter().filter(|k| **k == "death").count(),
        1,
        "{kinds:?}"
    );
    assert_eq!(
        (g["components"].as_u64(), g["holes"].as_u64()),
        (Some(1), Some(0))
    );
    let arcs = g["arcs"].as_array().unwrap().len() as i64;
    assert_eq!(arcs - kinds.len() as i64 + 1, 0, "Reeb invariant");
    assert_eq!(
        image::open(&overlay).unwrap().to_rgb8().dimensions(),
        (100, 80)
    );
    let garbage = dir.join("g.png");
    std::fs::write(&garbage, b"nope").unwrap();
    let out = skelstream(&[
        "reeb",
        garbage.to_str().unwrap(),
        "-o",
        json.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("g.png"));
}
