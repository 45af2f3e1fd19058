//! `skelstream distmap`, run as a real process on real files.

use std::path::Path;

use skelstream_tests::{scratch_dir, skelstream, stderr};

/// A 5×5 foreground square with one background pixel in the middle, as
/// PNG (255 = foreground).
fn write_square(path: &Path) {
    let mut px = vec![255u8; 25];
    px[12] = 0;
    image::GrayImage::from_raw(5, 5, px)
        .unwrap()
        .save(path)
        .unwrap();
}

fn read_npy(path: &Path) -> (Vec<usize>, Vec<f32>) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[..8], b"\x93NUMPY\x01\x00");
    let hlen = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let header = std::str::from_utf8(&bytes[10..10 + hlen]).unwrap();
    assert!(
        header.contains("'descr': '<f4'") && header.contains("'fortran_order': False"),
        "{header}"
    );
    let shape = header
        .split("'shape': (")
        .nth(1)
        .unwrap()
        .split(')')
        .next()
        .unwrap();
    let shape: Vec<usize> = shape
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse().unwrap())
        .collect();
    let data = bytes[10 + hlen..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    (shape, data)
}

#[test]
fn writes_npy_tiff_and_png() {
    let dir = scratch_dir("writes_npy_tiff_and_png");
    let input = dir.join("square.png");
    write_square(&input);

    let npy = dir.join("d.npy");
    let out = skelstream(&[
        "distmap",
        input.to_str().unwrap(),
        "-o",
        npy.to_str().unwrap(),
        "--method",
        "cityblock",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let (shape, data) = read_npy(&npy);
    assert_eq!(shape, vec![5, 5]);
    for y in 0..5i32 {
        for x in 0..5i32 {
            assert_eq!(
                data[(y * 5 + x) as usize],
                ((y - 2).abs() + (x - 2).abs()) as f32
            );
        }
    }

    let tif = dir.join("d.tiff");
    let out = skelstream(&[
        "distmap",
        input.to_str().unwrap(),
        "-o",
        tif.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let mut dec = tiff::decoder::Decoder::new(std::fs::File::open(&tif).unwrap()).unwrap();
    assert_eq!(dec.dimensions().unwrap(), (5, 5));
    let tiff::decoder::DecodingResult::F32(v) = dec.read_image().unwrap() else {
        panic!("TIFF is not 32-bit float");
    };
    assert_eq!(v[0], 8f32.sqrt());
    assert_eq!(v[12], 0.0);
    assert_eq!(v[7], 1.0);

    let png = dir.join("d.png");
    let out = skelstream(&[
        "distmap",
        input.to_str().unwrap(),
        "-o",
        png.to_str().unwrap(),
        "--method",
        "chessboard",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let img = image::open(&png).unwrap().to_luma8();
    assert_eq!(img.dimensions(), (5, 5));
    assert_eq!(img.get_pixel(0, 0)[0], 255); // the maximum, 2
    assert_eq!(img.get_pixel(1, 1)[0], 128); // 1 of 2
    assert_eq!(img.get_pixel(2, 2)[0], 0);
}

#[test]
fn repeat_prints_one_json_timing_line() {
    let dir = scratch_dir("repeat_prints_one_json_timing_line");
    let input = dir.join("square.png");
    write_square(&input);
    let out = skelstream(&[
        "distmap",
        input.to_str().unwrap(),
        "--method",
        "chamfer-5-7-11",
        "--repeat",
        "7",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text.lines().count(), 1, "{text}");
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["method"], "chamfer-5-7-11");
    assert_eq!(v["width"], 5);
    assert_eq!(v["height"], 5);
    assert_eq!(v["runs"], 7);
    assert!(v["median_us"].as_f64().unwrap() >= v["min_us"].as_f64().unwrap());
    assert!(v["min_us"].as_f64().unwrap() >= 0.0);
}

#[test]
fn threshold_invert_colour_and_spacing() {
    let dir = scratch_dir("threshold_invert_colour_and_spacing");
    // An RGB gradient row: luma 0, 100, 200 (gray pixels, so luma = value).
    let input = dir.join("rgb.png");
    let mut img = image::RgbImage::new(3, 1);
    for (x, v) in [0u8, 100, 200].into_iter().enumerate() {
        img.put_pixel(x as u32, 0, image::Rgb([v, v, v]));
    }
    img.save(&input).unwrap();
    let o = dir.join("o.npy");
    let run = |extra: &[&str]| {
        let mut args = vec![
            "distmap",
            input.to_str().unwrap(),
            "-o",
            o.to_str().unwrap(),
            "--method",
            "cityblock",
        ];
        args.extend_from_slice(extra);
        let out = skelstream(&args);
        assert!(out.status.success(), "{}", stderr(&out));
        read_npy(&o).1
    };
    assert_eq!(run(&[]), vec![0.0, 1.0, 2.0]); // nonzero is foreground
    assert_eq!(run(&["--threshold", "150"]), vec![0.0, 0.0, 1.0]);
    assert_eq!(
        run(&["--threshold", "150", "--invert"]),
        vec![2.0, 1.0, 0.0]
    );
    assert_eq!(run(&["--invert"]), vec![1.0, 0.0, 0.0]);

    let out = skelstream(&[
        "distmap",
        input.to_str().unwrap(),
        "-o",
        o.to_str().unwrap(),
        "--spacing",
        "1,2.5",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(read_npy(&o).1, vec![0.0, 2.5, 5.0]);
}

/// Every bad input: exit code 2, one line naming the problem, no output.
#[test]
fn bad_input_is_one_line_exit_2_and_no_output() {
    let dir = scratch_dir("bad_input");
    let good = dir.join("square.png");
    write_square(&good);
    let garbage = dir.join("garbage.png");
    std::fs::write(&garbage, b"this is not an image at all").unwrap();
    let truncated = dir.join("truncated.png");
    let bytes = std::fs::read(&good).unwrap();
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let empty = dir.join("empty.pgm");
    std::fs::write(&empty, b"P5\n0 0\n255\n").unwrap();
    let out_path = dir.join("out.npy");
    let (g, o) = (good.to_str().unwrap(), out_path.to_str().unwrap());
    let missing = dir.join("missing.png");
    let nodir = dir.join("no/such/dir/out.npy");
    let bmp = dir.join("out.bmp");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec![missing.to_str().unwrap(), "-o", o],
            "cannot open input",
        ),
        (vec![garbage.to_str().unwrap(), "-o", o], "garbage.png"),
        (vec![truncated.to_str().unwrap(), "-o", o], "truncated.png"),
        (vec![empty.to_str().unwrap(), "-o", o], "empty.pgm"),
        (
            vec![g, "-o", o, "--method", "euclid"],
            "invalid value 'euclid' for '--method <METHOD>'",
        ),
        (vec![g, "-o", o, "--spacing", "0,1"], "invalid --spacing"),
        (vec![g, "-o", o, "--spacing", "1,-2"], "invalid --spacing"),
        (vec![g, "-o", o, "--spacing", "nan,1"], "invalid --spacing"),
        (vec![g, "-o", o, "--spacing", "1"], "expected ROW,COL"),
        (vec![g, "-o", o, "--spacing", "a,b"], "is not a number"),
        (
            vec![g, "-o", o, "--method", "chamfer-3-4", "--spacing", "1,2"],
            "not supported by method `chamfer-3-4`",
        ),
        (
            vec![g, "-o", nodir.to_str().unwrap()],
            "cannot write output",
        ),
        (
            vec![g, "-o", bmp.to_str().unwrap()],
            "unsupported extension",
        ),
        (vec![g], "missing output"),
        (vec![g, "--repeat", "0"], "--repeat must be at least 1"),
    ];
    for (args, needle) in cases {
        let mut full = vec!["distmap"];
        full.extend(args.iter().copied());
        let out = skelstream(&full);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(
            err.trim_end().lines().count(),
            1,
            "{args:?}: not one line: {err}"
        );
        assert!(err.contains(needle), "{args:?}: `{err}` lacks `{needle}`");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(out.stdout.is_empty(), "{args:?}");
        assert!(!out_path.exists(), "{args:?} left an output file");
        assert!(!nodir.exists());
    }
    // And no temporary files either.
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(leftovers.len(), 4, "{leftovers:?}");
}
