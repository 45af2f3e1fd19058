//! `skelstream classify` on folders of real image files.

use std::path::Path;

use skelstream_tests::{scratch_dir, skelstream, stderr};

type Segment = ((f64, f64), (f64, f64));

/// Draws capsules (segments with a radius) into a w×h PNG.
fn save_shape(path: &Path, w: u32, h: u32, segs: &[Segment], r: f64) {
    let img = image::GrayImage::from_fn(w, h, |x, y| {
        let (px, py) = (x as f64, y as f64);
        let inside = segs.iter().any(|&((ax, ay), (bx, by))| {
            let (dx, dy) = (bx - ax, by - ay);
            let t =
                (((px - ax) * dx + (py - ay) * dy) / (dx * dx + dy * dy).max(1e-9)).clamp(0.0, 1.0);
            (px - ax - t * dx).powi(2) + (py - ay - t * dy).powi(2) <= r * r
        });
        image::Luma([if inside { 255 } else { 0 }])
    });
    img.save(path).unwrap();
}

fn make(dir: &Path, n: usize, seed: u64) {
    let mut s = seed;
    let mut f = move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    for cat in ["bar", "plus", "tee"] {
        std::fs::create_dir_all(dir.join(cat)).unwrap();
        for i in 0..n {
            let (c, half, r) = (40.0 + 6.0 * (f() - 0.5), 18.0 + 10.0 * f(), 3.0 + 3.0 * f());
            let segs: Vec<_> = match cat {
                "bar" => vec![((c - half, c), (c + half, c + 4.0 * (f() - 0.5)))],
                "plus" => vec![
                    ((c - half, c), (c + half, c)),
                    ((c, c - half), (c, c + half)),
                ],
                _ => vec![
                    ((c - half, c - half), (c + half, c - half)),
                    ((c, c - half), (c, c + half)),
                ],
            };
            save_shape(&dir.join(cat).join(format!("{i:02}.png")), 80, 80, &segs, r);
        }
    }
}

#[test]
fn prints_confusion_matrix_and_accuracy_and_skips_bad_files() {
    let dir = scratch_dir("classify");
    let (train, test) = (dir.join("train"), dir.join("test"));
    make(&train, 5, 1);
    make(&test, 6, 2);
    std::fs::write(test.join("plus").join("zz-corrupt.png"), b"\x89PNG broken").unwrap();
    let out = skelstream(&[
        "classify",
        "--train",
        train.to_str().unwrap(),
        "--test",
        test.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8(out.stdout.clone()).unwrap();
    assert!(text.starts_with("confusion matrix"), "{text}");
    let header: Vec<&str> = text.lines().nth(1).unwrap().split_whitespace().collect();
    assert_eq!(header, ["bar", "plus", "tee"]);
    let acc_line = text.lines().find(|l| l.starts_with("accuracy:")).unwrap();
    let acc: f64 = acc_line.split_whitespace().nth(1).unwrap().parse().unwrap();
    assert!(acc >= 0.9, "{text}");
    assert!(
        acc_line.contains("/18)") && acc_line.contains("1 file(s) skipped"),
        "{acc_line}"
    );
    let err = stderr(&out);
    assert!(err.contains("zz-corrupt.png"), "{err}");
    // Rows add up to the test images of each category.
    for row in text.lines().skip(2).take(3) {
        let sum: usize = row
            .split_whitespace()
            .skip(1)
            .map(|v| v.parse::<usize>().unwrap())
            .sum();
        assert_eq!(sum, 6, "{row}");
    }

    let out = skelstream(&[
        "classify",
        "--train",
        dir.join("nope").to_str().unwrap(),
        "--test",
        test.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("cannot read folder"),
        "{}",
        stderr(&out)
    );
}
