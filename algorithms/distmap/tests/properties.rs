//! Every fast method against its slow reference on random masks.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use proptest::prelude::*;
use skelstream_distmap::chamfer::{self, ChamferMask, ChamferStep, UNREACHABLE};
use skelstream_distmap::{
    Helper, Mask, Method, Scratch, Spacing, brute, danielsson, distance_map, distance_map_with, edt,
};

/// Masks of every shape the issue names: random noise of any density, blobs
/// touching the border or not, single pixels, checkerboards, lines, and
/// degenerate sizes (1×N, N×1, 1×1).
fn masks() -> impl Strategy<Value = (usize, usize, Vec<u8>)> {
    let sizes = prop_oneof![
        (1usize..=1, 1usize..=40),
        (1usize..=40, 1usize..=1),
        (1usize..=40, 1usize..=40),
    ];
    (sizes, 0u8..6, 0u32..=100, any::<u64>()).prop_map(|((w, h), kind, density, seed)| {
        let mut rng = seed | 1;
        let mut next = move || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            rng
        };
        let mut px = vec![0u8; w * h];
        match kind {
            // Noise: background with probability density %.
            0 | 1 => px
                .iter_mut()
                .for_each(|p| *p = (next() % 100 >= density as u64) as u8),
            // Blobs: random discs of foreground, possibly over the border.
            2 => {
                for _ in 0..1 + next() % 4 {
                    let (cy, cx) = ((next() % h as u64) as i64, (next() % w as u64) as i64);
                    let r = (next() % 12) as i64;
                    for y in 0..h as i64 {
                        for x in 0..w as i64 {
                            if (y - cy).pow(2) + (x - cx).pow(2) <= r * r {
                                px[(y as usize) * w + x as usize] = 1;
                            }
                        }
                    }
                }
            }
            // A single background pixel in a foreground field, or the reverse.
            3 => {
                let fg = density % 2 == 0;
                px.iter_mut().for_each(|p| *p = fg as u8);
                px[(next() % (w * h) as u64) as usize] = !fg as u8;
            }
            // Checkerboard, with a random cell size.
            4 => {
                let c = 1 + (next() % 3) as usize;
                for y in 0..h {
                    for x in 0..w {
                        px[y * w + x] = ((y / c + x / c) % 2) as u8;
                    }
                }
            }
            // All foreground but for a line (or nothing at all).
            _ => {
                px.iter_mut().for_each(|p| *p = 1);
                if density > 20 {
                    let y = (next() % h as u64) as usize;
                    px[y * w..(y + 1) * w].fill(0);
                }
            }
        }
        (w, h, px)
    })
}

/// Discs and rectangles on a background, up to 64×64: a silhouette's shape,
/// with a bounding box smaller than the image or touching its border, and
/// reaches (up to 32) past the EDT's windowed path onto its envelope.
fn blobs() -> impl Strategy<Value = (usize, usize, Vec<u8>)> {
    (8usize..=64, 8usize..=64, 1usize..=4, any::<u64>()).prop_map(|(w, h, n, seed)| {
        let mut px = vec![0u8; w * h];
        let mut rng = seed | 1;
        let mut next = |m: usize| {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng % m as u64) as i64
        };
        for _ in 0..n {
            let (cx, cy, r) = (next(w), next(h), 1 + next(32));
            let disc = next(2) == 0;
            let (rw, rh) = (1 + next(32), 1 + next(32));
            for y in 0..h as i64 {
                for x in 0..w as i64 {
                    let (dx, dy) = (x - cx, y - cy);
                    let inside = if disc {
                        dx * dx + dy * dy <= r * r
                    } else {
                        dx.abs() <= rw && dy.abs() <= rh
                    };
                    if inside {
                        px[(y as usize) * w + x as usize] = 1;
                    }
                }
            }
        }
        (w, h, px)
    })
}

fn spacing() -> impl Strategy<Value = Spacing> {
    prop_oneof![
        Just(Spacing::UNIT),
        (0.25f64..4.0, 0.25f64..4.0).prop_map(|(r, c)| Spacing::new(r, c).unwrap()),
        (1u32..5, 1u32..5).prop_map(|(r, c)| Spacing::new(r as f64, c as f64).unwrap()),
    ]
}

/// The chamfer distance by its definition: shortest paths over the image
/// grid from the background, the full mask's steps as edges (Dijkstra).
fn shortest_paths(mask: &Mask, cmask: &ChamferMask) -> Vec<u32> {
    let (w, h) = (mask.width() as i64, mask.height() as i64);
    let mut d = vec![UNREACHABLE; mask.len()];
    let mut heap = BinaryHeap::new();
    for y in 0..h {
        for x in 0..w {
            if !mask.is_foreground(y as usize, x as usize) {
                d[(y * w + x) as usize] = 0;
                heap.push(Reverse((0u32, y, x)));
            }
        }
    }
    let steps: Vec<ChamferStep> = cmask
        .forward()
        .iter()
        .copied()
        .chain(cmask.backward())
        .collect();
    while let Some(Reverse((dist, y, x))) = heap.pop() {
        if dist > d[(y * w + x) as usize] {
            continue;
        }
        for s in &steps {
            let (ny, nx) = (y + s.dy as i64, x + s.dx as i64);
            if ny < 0 || nx < 0 || ny >= h || nx >= w {
                continue;
            }
            let i = (ny * w + nx) as usize;
            if dist + s.weight < d[i] {
                d[i] = dist + s.weight;
                heap.push(Reverse((d[i], ny, nx)));
            }
        }
    }
    d
}

fn run(method: Method, mask: &Mask, spacing: Spacing) -> Vec<f32> {
    let mut out = vec![f32::NAN; mask.len()];
    distance_map(method, mask, spacing, &mut out, &mut Scratch::new()).unwrap();
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(600))]

    #[test]
    fn rosenfeld_pfaltz_equals_brute_force((w, h, px) in masks()) {
        let m = Mask::packed(&px, w, h).unwrap();
        prop_assert_eq!(run(Method::Cityblock, &m, Spacing::UNIT), run(Method::BruteForceCityblock, &m, Spacing::UNIT));
        prop_assert_eq!(run(Method::Chessboard, &m, Spacing::UNIT), run(Method::BruteForceChessboard, &m, Spacing::UNIT));
    }

    #[test]
    fn chamfer_equals_shortest_paths((w, h, px) in masks()) {
        let m = Mask::packed(&px, w, h).unwrap();
        let mut s = Scratch::new();
        // Two 3×3 masks that are not symmetric (each weight in its place)
        // and one without its up-right step, beside the presets.
        let st = |dy, dx, weight| ChamferStep { dy, dx, weight };
        let lopsided = ChamferMask::new(vec![st(-1, -1, 5), st(-1, 0, 3), st(-1, 1, 7), st(0, -1, 2)], 2).unwrap();
        let no_up_right = ChamferMask::new(vec![st(-1, -1, 4), st(-1, 0, 3), st(0, -1, 3)], 3).unwrap();
        for cm in [ChamferMask::chamfer_3_4(), ChamferMask::chamfer_5_7_11(), ChamferMask::cityblock(), ChamferMask::chessboard(), lopsided, no_up_right] {
            // Filled with what no transform writes, so that a pixel left
            // unwritten shows.
            let mut out = vec![7u32; w * h];
            chamfer::distance_raw(&m, &cm, &mut out, &mut s).unwrap();
            prop_assert_eq!(&out, &shortest_paths(&m, &cm), "mask {:?}", cm.forward());
            // And in units: the same, times the reciprocal of the unit weight.
            let mut f = vec![0.5f32; w * h];
            chamfer::distance(&m, &cm, &mut f, &mut s).unwrap();
            let inv = 1.0 / cm.unit() as f32;
            let want: Vec<f32> = out
                .iter()
                .map(|&v| if v == chamfer::UNREACHABLE { f32::INFINITY } else { v as f32 * inv })
                .collect();
            prop_assert_eq!(f, want, "mask {:?}", cm.forward());
        }
    }

    #[test]
    fn edt_squared_equals_brute_force_exactly((w, h, px) in masks()) {
        let m = Mask::packed(&px, w, h).unwrap();
        let mut out = vec![0u32; w * h];
        edt::squared(&m, &mut out, &mut Scratch::new()).unwrap();
        let want: Vec<u32> = brute::euclidean_squared(&m, Spacing::UNIT)
            .into_iter()
            .map(|d| if d.is_finite() { d as u32 } else { edt::UNREACHABLE })
            .collect();
        prop_assert_eq!(out, want);
    }

    #[test]
    fn edt_with_spacing_equals_brute_force((w, h, px) in masks(), sp in spacing()) {
        let m = Mask::packed(&px, w, h).unwrap();
        let mut out = vec![0f64; w * h];
        edt::squared_f64(&m, sp, &mut out, &mut Scratch::new()).unwrap();
        let want = brute::euclidean_squared(&m, sp);
        for (i, (a, b)) in out.iter().zip(&want).enumerate() {
            prop_assert!(a == b || (a - b).abs() <= 1e-9 * b, "pixel {}: {} vs {}", i, a, b);
        }
        prop_assert_eq!(run(Method::Edt, &m, sp), run(Method::BruteForceEuclidean, &m, sp));
    }

    #[test]
    fn edt_features_point_at_a_nearest_background_pixel((w, h, px) in masks(), sp in spacing()) {
        let m = Mask::packed(&px, w, h).unwrap();
        let mut d = vec![0f32; w * h];
        let mut feat = vec![0u32; w * h];
        edt::distance_with_features(&m, sp, &mut d, &mut feat, &mut Scratch::new()).unwrap();
        let want = brute::euclidean_squared(&m, sp);
        for i in 0..w * h {
            if !want[i].is_finite() {
                prop_assert_eq!(feat[i], edt::NO_FEATURE);
                continue;
            }
            let f = feat[i] as usize;
            prop_assert!(f < w * h && px[f] == 0, "feature {} of {} is not background", f, i);
            let dy = sp.row * ((f / w) as f64 - (i / w) as f64);
            let dx = sp.col * ((f % w) as f64 - (i % w) as f64);
            let d2 = dy * dy + dx * dx;
            prop_assert!((d2 - want[i]).abs() <= 1e-9 * want[i], "pixel {}: feature at {} vs exact {}", i, d2, want[i]);
        }
    }

    /// The row pass split over two threads (chunks of rows taken by
    /// whichever thread is free) gives the one-thread result, bit for bit.
    #[test]
    fn edt_on_two_threads_equals_one((w, h, px) in prop_oneof![masks(), blobs()], sp in spacing()) {
        let m = Mask::packed(&px, w, h).unwrap();
        let mut helper = Helper::spawn(|| {}).unwrap();
        // Every mask here is small: split them all.
        helper.set_min_pixels(0);
        let mut s = Scratch::new();
        for spacing in [Spacing::UNIT, sp] {
            let mut one = vec![0f32; w * h];
            distance_map(Method::Edt, &m, spacing, &mut one, &mut s).unwrap();
            // Twice: the second time on the helper's grown scratch.
            for _ in 0..2 {
                let mut two = vec![-1f32; w * h];
                helper.join_next();
                distance_map_with(Method::Edt, &m, spacing, &mut two, &mut s, Some(&mut helper)).unwrap();
                prop_assert_eq!(&two, &one);
            }
        }
    }

    #[test]
    fn edt_on_blobs_equals_brute_force((w, h, px) in blobs(), sp in spacing()) {
        let m = Mask::packed(&px, w, h).unwrap();
        let mut s = Scratch::new();
        let mut out = vec![0u32; w * h];
        edt::squared(&m, &mut out, &mut s).unwrap();
        let want: Vec<u32> = brute::euclidean_squared(&m, Spacing::UNIT)
            .into_iter()
            .map(|d| if d.is_finite() { d as u32 } else { edt::UNREACHABLE })
            .collect();
        prop_assert_eq!(out, want);
        let mut d2 = vec![0f64; w * h];
        edt::squared_f64(&m, sp, &mut d2, &mut s).unwrap();
        let want = brute::euclidean_squared(&m, sp);
        let mut d = vec![0f32; w * h];
        let mut feat = vec![0u32; w * h];
        edt::distance_with_features(&m, sp, &mut d, &mut feat, &mut s).unwrap();
        for i in 0..w * h {
            prop_assert!(d2[i] == want[i] || (d2[i] - want[i]).abs() <= 1e-9 * want[i], "pixel {}: {} vs {}", i, d2[i], want[i]);
            if want[i].is_finite() {
                let f = feat[i] as usize;
                prop_assert!(f < w * h && px[f] == 0, "feature {} of {} is not background", f, i);
            }
        }
    }

    #[test]
    fn danielsson_error_is_bounded((w, h, px) in masks(), sp in spacing()) {
        let m = Mask::packed(&px, w, h).unwrap();
        let approx = run(Method::Danielsson, &m, sp);
        let exact = run(Method::Edt, &m, sp);
        let unit = sp.row.min(sp.col);
        for (a, e) in approx.iter().zip(&exact) {
            if e.is_infinite() {
                prop_assert!(a.is_infinite());
                continue;
            }
            // A real background pixel: never closer than the nearest one.
            prop_assert!(*a >= *e - 1e-4 * e.max(1.0), "{} < exact {}", a, e);
            prop_assert!(((a - e) as f64) <= danielsson::MAX_ERROR_PX * unit, "{} vs exact {}", a, e);
        }
    }
}

/// Danielsson's error on a large sample of sparse backgrounds (its hard
/// case: few candidates far apart, Voronoi cells that are thin wedges), for
/// unit and anisotropic spacing; printed with `-- --nocapture` for the
/// figures stated in the module docs.
#[test]
fn danielsson_error_statistics() {
    let mut rng = 0x2545f4914f6cdd1du64;
    let mut next = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    for sp in [
        Spacing::UNIT,
        Spacing::new(1.0, 2.5).unwrap(),
        Spacing::new(3.0, 1.0).unwrap(),
    ] {
        let (mut worst, mut wrong, mut total) = (0f64, 0usize, 0usize);
        for _ in 0..150 {
            let (w, h) = (16 + (next() % 112) as usize, 16 + (next() % 112) as usize);
            let per_mille = 1 + next() % 40;
            let px: Vec<u8> = (0..w * h)
                .map(|_| (next() % 1000 >= per_mille) as u8)
                .collect();
            let m = Mask::packed(&px, w, h).unwrap();
            let a = run(Method::Danielsson, &m, sp);
            let e = run(Method::Edt, &m, sp);
            for (a, e) in a.iter().zip(&e) {
                if e.is_finite() {
                    total += 1;
                    let err = (a - e) as f64 / sp.row.min(sp.col);
                    wrong += (err > 1e-6) as usize;
                    worst = worst.max(err);
                }
            }
        }
        println!("danielsson {sp:?}: max error {worst:.4} px, {wrong} of {total} pixels inexact");
        assert!(worst <= danielsson::MAX_ERROR_PX, "{sp:?}: {worst}");
        assert!(
            (wrong as f64) < 0.01 * total as f64,
            "{sp:?}: {wrong} of {total}"
        );
    }
}

#[test]
fn custom_chamfer_mask_matches_its_shortest_paths() {
    // A 7x7 mask with (1, 3) moves: any mask is data.
    let st = |dy, dx, weight| ChamferStep { dy, dx, weight };
    let cm = ChamferMask::new(
        vec![
            st(-3, -1, 16),
            st(-3, 1, 16),
            st(-1, -3, 16),
            st(-1, -1, 7),
            st(-1, 0, 5),
            st(-1, 1, 7),
            st(-1, 3, 16),
            st(0, -1, 5),
        ],
        5,
    )
    .unwrap();
    let mut rng = 77u64;
    let mut s = Scratch::new();
    for _ in 0..200 {
        rng = rng
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let (w, h) = (1 + (rng >> 33) as usize % 30, 1 + (rng >> 45) as usize % 30);
        let px: Vec<u8> = (0..w * h)
            .map(|i| {
                !(rng.rotate_left(i as u32 % 64) ^ (i as u64 * 0x9e37)).is_multiple_of(17) as u8
            })
            .collect();
        let m = Mask::packed(&px, w, h).unwrap();
        let mut out = vec![0u32; w * h];
        chamfer::distance_raw(&m, &cm, &mut out, &mut s).unwrap();
        assert_eq!(out, shortest_paths(&m, &cm), "{w}x{h}");
    }
}
