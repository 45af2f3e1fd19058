//! Shared inputs for the benchmarks: the corpus of masks every image
//! benchmark runs on, at any resolution. A stick-figure silhouette drawn as
//! capsules (the shape the synthetic source renders; sparse), the same
//! figure with thick limbs (dense), random blobs, salt-and-pepper noise,
//! and real photographs thresholded as the frame source does (Otsu).

/// A capsule: the points within `r` of the segment from `a` to `b` (x, y).
#[derive(Clone, Copy, Debug)]
pub struct Capsule {
    pub a: [f64; 2],
    pub b: [f64; 2],
    pub r: f64,
}

/// Draws the capsules into a `width × height` mask (1 = foreground),
/// touching only each capsule's bounding box.
pub fn draw_capsules(width: usize, height: usize, capsules: &[Capsule], mask: &mut [u8]) {
    for c in capsules {
        let (x0, x1) = (c.a[0].min(c.b[0]) - c.r, c.a[0].max(c.b[0]) + c.r);
        let (y0, y1) = (c.a[1].min(c.b[1]) - c.r, c.a[1].max(c.b[1]) + c.r);
        let clamp = |v: f64, n: usize| (v.max(0.0) as usize).min(n);
        let (d, len2) = {
            let d = [c.b[0] - c.a[0], c.b[1] - c.a[1]];
            (d, d[0] * d[0] + d[1] * d[1])
        };
        for y in clamp(y0.floor(), height)..clamp(y1.ceil() + 1.0, height) {
            for x in clamp(x0.floor(), width)..clamp(x1.ceil() + 1.0, width) {
                let p = [x as f64 - c.a[0], y as f64 - c.a[1]];
                let t = if len2 > 0.0 {
                    ((p[0] * d[0] + p[1] * d[1]) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (ex, ey) = (p[0] - t * d[0], p[1] - t * d[1]);
                if ex * ex + ey * ey <= c.r * c.r {
                    mask[y * width + x] = 1;
                }
            }
        }
    }
}

/// A person-like figure (torso, head, bent arms and legs) filling about
/// 80 % of the image height: a typical tracking silhouette, mostly
/// background, foreground about 10 % of the pixels.
pub fn stick_figure(width: usize, height: usize) -> Vec<u8> {
    let s = height as f64 / 480.0;
    let cx = width as f64 / 2.0;
    let p = |x: f64, y: f64| [cx + x * s, y * s];
    let limb = |a, b, r: f64| Capsule { a, b, r: r * s };
    let figure = [
        limb(p(0.0, 140.0), p(0.0, 270.0), 28.0),     // torso
        limb(p(0.0, 85.0), p(0.0, 95.0), 30.0),       // head
        limb(p(0.0, 140.0), p(-70.0, 190.0), 11.0),   // left upper arm
        limb(p(-70.0, 190.0), p(-110.0, 120.0), 9.0), // left forearm
        limb(p(0.0, 140.0), p(75.0, 175.0), 11.0),    // right upper arm
        limb(p(75.0, 175.0), p(140.0, 210.0), 9.0),   // right forearm
        limb(p(0.0, 270.0), p(-45.0, 350.0), 15.0),   // left thigh
        limb(p(-45.0, 350.0), p(-60.0, 440.0), 12.0), // left shin
        limb(p(0.0, 270.0), p(40.0, 355.0), 15.0),    // right thigh
        limb(p(40.0, 355.0), p(90.0, 430.0), 12.0),   // right shin
    ];
    let mut mask = vec![0u8; width * height];
    draw_capsules(width, height, &figure, &mut mask);
    mask
}

/// The masks of the corpus, by name: [`mask`] draws or loads each.
pub const MASKS: [&str; 7] = [
    "figure",
    "dense-figure",
    "blobs",
    "salt-pepper",
    "real-cameraman",
    "real-astronaut",
    "real-chelsea",
];

/// The figure of [`stick_figure`], spread over the frame's width, with
/// limbs thickened (by steps of a quarter, from 3 times) until at least a
/// third of the frame is foreground.
pub fn dense_figure(width: usize, height: usize) -> Vec<u8> {
    let s = height as f64 / 480.0;
    let cx = width as f64 / 2.0;
    let sx = width as f64 / 640.0 * 1.6;
    let p = |x: f64, y: f64| [cx + x * sx, y * s];
    let bones = [
        (p(0.0, 150.0), p(0.0, 270.0), 30.0),
        (p(0.0, 70.0), p(0.0, 90.0), 24.0),
        (p(0.0, 140.0), p(-70.0, 190.0), 12.0),
        (p(-70.0, 190.0), p(-110.0, 110.0), 10.0),
        (p(0.0, 140.0), p(75.0, 175.0), 12.0),
        (p(75.0, 175.0), p(140.0, 210.0), 10.0),
        (p(0.0, 270.0), p(-45.0, 350.0), 15.0),
        (p(-45.0, 350.0), p(-60.0, 440.0), 12.0),
        (p(0.0, 270.0), p(40.0, 355.0), 15.0),
        (p(40.0, 355.0), p(90.0, 430.0), 12.0),
    ];
    let mut k = 3.0;
    loop {
        let figure: Vec<Capsule> = bones
            .iter()
            .map(|&(a, b, r)| Capsule { a, b, r: r * s * k })
            .collect();
        let mut mask = vec![0u8; width * height];
        draw_capsules(width, height, &figure, &mut mask);
        if mask.iter().filter(|&&p| p != 0).count() * 3 >= mask.len() || k > 10.0 {
            return mask;
        }
        k += 0.25;
    }
}

/// A small deterministic generator (splitmix64), so that every run draws
/// the same masks.
fn random(state: &mut u64) -> f64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    (z ^ (z >> 31)) as f64 / u64::MAX as f64
}

/// Random discs (radius 1/40 to 1/8 of the height) until about 40 % of
/// the frame is foreground: many separate shapes and holes.
pub fn blobs(width: usize, height: usize) -> Vec<u8> {
    let mut mask = vec![0u8; width * height];
    let mut state = 0x5eed_b10b;
    let h = height as f64;
    let mut fg = 0;
    while fg * 10 < mask.len() * 4 {
        let c = [random(&mut state) * width as f64, random(&mut state) * h];
        let r = h / 40.0 + random(&mut state) * (h / 8.0 - h / 40.0);
        let disc = [Capsule { a: c, b: c, r }];
        draw_capsules(width, height, &disc, &mut mask);
        fg = mask.iter().filter(|&&p| p != 0).count();
    }
    mask
}

/// Every pixel foreground with probability 1/2: the worst case for
/// run-based and thinning algorithms (the most runs, the most branches).
pub fn salt_pepper(width: usize, height: usize) -> Vec<u8> {
    let mut state = 0x5a17_9e99;
    (0..width * height)
        .map(|_| (random(&mut state) < 0.5) as u8)
        .collect()
}

/// The gray photograph `bench/corpus/<name>.png`, scaled and cropped to
/// fill `width × height`, thresholded at Otsu's level as the frame source
/// does: foreground above it, or below it for the cameraman (whose subject
/// is dark against a bright sky).
pub fn real(name: &str, width: usize, height: usize) -> Result<Vec<u8>, String> {
    use skelstream_source::silhouette::{binarize, histogram, otsu};
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("corpus")
        .join(format!("{name}.png"));
    let img = image::open(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let gray = img
        .resize_to_fill(
            width as u32,
            height as u32,
            image::imageops::FilterType::Triangle,
        )
        .into_luma8();
    let level = otsu(&histogram(gray.as_raw(), width, height, width));
    let mut mask = vec![0u8; width * height];
    let invert = name == "cameraman";
    binarize(
        gray.as_raw(),
        width,
        height,
        width,
        level,
        invert,
        &mut mask,
    );
    Ok(mask)
}

/// The corpus mask `name` (one of [`MASKS`]) at `width × height`, 1 for
/// foreground.
pub fn mask(name: &str, width: usize, height: usize) -> Result<Vec<u8>, String> {
    match name {
        "figure" => Ok(stick_figure(width, height)),
        "dense-figure" => Ok(dense_figure(width, height)),
        "blobs" => Ok(blobs(width, height)),
        "salt-pepper" => Ok(salt_pepper(width, height)),
        _ => match name.strip_prefix("real-") {
            Some(photo) => real(photo, width, height),
            None => Err(format!("no mask {name} in the corpus")),
        },
    }
}

/// The options of the pipeline harnesses: `--frames N --fps F --sizes
/// WxH,... --masks NAME,... --out DIR`, with the binaries beside the
/// running one.
#[derive(Clone, Debug)]
pub struct HarnessOpts {
    pub frames: u64,
    pub fps: f64,
    pub sizes: Vec<(u32, u32)>,
    /// Corpus masks (of [`MASKS`]) to run the pipeline on, besides the
    /// synthetic source (`pipeline_harness`; `--masks none`: none).
    pub masks: Vec<String>,
    pub out: std::path::PathBuf,
    pub bin: std::path::PathBuf,
}

impl HarnessOpts {
    /// The command line's options over the defaults `frames` and `sizes`
    /// (60 fps, `bench/out`, every mask if `masks`, else none and no
    /// `--masks` option); on a bad option, a message and exit code 2.
    pub fn parse_or_exit(frames: u64, sizes: &[(u32, u32)], masks: bool) -> HarnessOpts {
        Self::parse(frames, sizes, masks).unwrap_or_else(|e| {
            eprintln!("{e}");
            std::process::exit(2)
        })
    }

    fn parse(frames: u64, sizes: &[(u32, u32)], masks: bool) -> Result<HarnessOpts, String> {
        let exe = std::env::current_exe().map_err(|e| e.to_string())?;
        let mut o = HarnessOpts {
            frames,
            fps: 60.0,
            sizes: sizes.to_vec(),
            masks: MASKS
                .iter()
                .filter(|_| masks)
                .map(|m| m.to_string())
                .collect(),
            out: "bench/out".into(),
            bin: exe.parent().ok_or("no binary directory")?.to_path_buf(),
        };
        let bad = |k: &str, v: &str| format!("{k} {v}: not a valid value");
        let mut it = std::env::args().skip(1);
        while let Some(k) = it.next() {
            let v = it.next().ok_or_else(|| format!("{k} needs a value"))?;
            match k.as_str() {
                "--frames" => o.frames = v.parse().map_err(|_| bad(&k, &v))?,
                "--fps" => o.fps = v.parse().map_err(|_| bad(&k, &v))?,
                "--out" => o.out = v.into(),
                "--masks" if masks && v == "none" => o.masks.clear(),
                "--masks" if masks => {
                    o.masks = v.split(',').map(str::to_string).collect();
                    if let Some(m) = o.masks.iter().find(|m| !MASKS.contains(&m.as_str())) {
                        return Err(format!(
                            "--masks: no mask {m} in the corpus ({})",
                            MASKS.join(", ")
                        ));
                    }
                }
                "--sizes" => {
                    o.sizes = v
                        .split(',')
                        .map(|s| {
                            let (w, h) = s.split_once('x')?;
                            Some((w.parse().ok()?, h.parse().ok()?))
                        })
                        .collect::<Option<_>>()
                        .ok_or_else(|| bad(&k, &v))?
                }
                _ => return Err(format!("unknown argument {k}")),
            }
        }
        Ok(o)
    }
}

/// The resolutions every image benchmark runs at.
pub const RESOLUTIONS: [(usize, usize); 3] = [(640, 480), (1280, 720), (1920, 1080)];

#[cfg(test)]
mod tests {
    fn foreground(m: &[u8]) -> f64 {
        m.iter().filter(|&&p| p != 0).count() as f64 / m.len() as f64
    }

    #[test]
    fn figure_is_mostly_background() {
        let fg = foreground(&super::stick_figure(640, 480));
        assert!((0.03..0.2).contains(&fg), "{fg}");
    }

    /// The corpus covers what its names say: the sparse figure under 20 %
    /// foreground, the dense one at least 30 %, every mask at every size
    /// neither empty nor full.
    #[test]
    fn the_corpus_has_sparse_and_dense_masks_at_every_size() {
        for (w, h) in super::RESOLUTIONS {
            for name in super::MASKS {
                let m = super::mask(name, w, h).unwrap();
                assert_eq!(m.len(), w * h);
                let fg = foreground(&m);
                assert!((0.02..0.98).contains(&fg), "{name} {w}x{h}: {fg}");
                if name == "dense-figure" {
                    assert!(fg >= 0.3, "{name} {w}x{h}: {fg}");
                }
            }
        }
    }
}
