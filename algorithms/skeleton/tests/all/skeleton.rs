//! Invariants of the skeletons and their graphs on random and hand-made shapes.

use crate::common::{Rng, capsule, disc, edt, random_shape};
use skelstream_skeleton::thinning::radius;
use skelstream_skeleton::topology::{SIMPLE, components_and_holes, neighbourhood};
use skelstream_skeleton::{
    Graph, Mask, Method, NodeKind, Params, Prune, Scratch, skeletonize, skeletonize_distmap,
};

fn run(px: &[u8], w: usize, h: usize, method: Method, prune: Prune) -> (Vec<u8>, Graph) {
    let d = edt(px, w, h);
    let mut out = vec![0u8; w * h];
    let mut g = Graph::default();
    let params = Params {
        method,
        prune_min_length: prune.min_length,
        prune_relative: prune.relative,
        prune_end_tolerance: prune.end_tolerance,
        tolerance: 1.0,
        ..Params::default()
    };
    skeletonize(
        &Mask::packed(px, w, h).unwrap(),
        &d,
        &params,
        &mut out,
        &mut g,
        &mut Scratch::new(),
    )
    .unwrap();
    (out, g)
}

/// Union of the discs of radius D(p) around the skeleton pixels, against
/// the shape: intersection over union.
fn rebuild_iou(px: &[u8], skel: &[u8], w: usize, h: usize) -> f64 {
    let d = edt(px, w, h);
    let mut cover = vec![0u8; w * h];
    for i in 0..w * h {
        if skel[i] == 0 {
            continue;
        }
        let r = if d[i].is_finite() {
            d[i] as f64
        } else {
            (w + h) as f64
        };
        let (cy, cx) = ((i / w) as f64, (i % w) as f64);
        for y in 0..h {
            for x in 0..w {
                if (x as f64 - cx).powi(2) + (y as f64 - cy).powi(2) < r * r {
                    cover[y * w + x] = 1;
                }
            }
        }
    }
    let inter = (0..w * h).filter(|&i| cover[i] != 0 && px[i] != 0).count();
    let union = (0..w * h).filter(|&i| cover[i] != 0 || px[i] != 0).count();
    if union == 0 {
        1.0
    } else {
        inter as f64 / union as f64
    }
}

fn check_invariants(px: &[u8], w: usize, h: usize, skel: &[u8], g: &Graph, what: &str) {
    assert_eq!(
        components_and_holes(skel, w, h),
        components_and_holes(px, w, h),
        "{what}: topology"
    );
    for i in 0..w * h {
        if skel[i] == 0 {
            continue;
        }
        assert!(px[i] != 0, "{what}: skeleton pixel {i} outside the shape");
        let n = neighbourhood(skel, w, h, i / w, i % w);
        assert!(
            !(n.count_ones() >= 2 && SIMPLE[n as usize]),
            "{what}: simple point {i} left"
        );
    }
    let (_, holes) = components_and_holes(px, w, h);
    assert_eq!(g.cycles(), holes, "{what}: graph cycles vs holes");
    assert_eq!(
        g.components(),
        components_and_holes(skel, w, h).0,
        "{what}: graph components"
    );
    for e in &g.edges {
        assert!(g.edge_points(e).len() >= 2);
        assert!(
            e.length >= 0.99 || e.a == e.b,
            "{what}: edge of length {}",
            e.length
        );
    }
    for (k, n) in g.nodes.iter().enumerate() {
        let deg = g
            .edges
            .iter()
            .map(|e| (e.a as usize == k) as u32 + (e.b as usize == k) as u32)
            .sum::<u32>();
        assert_eq!(deg, n.degree, "{what}: node {k} degree");
    }
}

#[test]
fn invariants_on_random_shapes() {
    let mut rng = Rng(0x5eed_1234_abcd_ef01);
    let mut blocks = 0;
    let mut ious = Vec::new();
    for case in 0..400 {
        let (w, h, px) = random_shape(&mut rng);
        for method in Method::ALL {
            let prune = if case % 2 == 0 {
                Prune::NONE
            } else {
                Params::default().prune()
            };
            let (skel, g) = run(&px, w, h, method, prune);
            check_invariants(
                &px,
                w,
                h,
                &skel,
                &g,
                &format!("case {case} {method} {w}x{h}"),
            );
            for y in 0..h.saturating_sub(1) {
                for x in 0..w.saturating_sub(1) {
                    let i = y * w + x;
                    if skel[i] & skel[i + 1] & skel[i + w] & skel[i + w + 1] != 0 {
                        blocks += 1;
                    }
                }
            }
            if method == Method::Medial && prune == Prune::NONE && px.contains(&0) {
                ious.push(rebuild_iou(&px, &skel, w, h));
            }
        }
    }
    ious.sort_by(f64::total_cmp);
    let mean = ious.iter().sum::<f64>() / ious.len() as f64;
    println!(
        "medial rebuild IoU: mean {mean:.3}, min {:.3}, {} shapes; 2x2 blocks: {blocks}",
        ious[0],
        ious.len()
    );
    assert_eq!(blocks, 0, "2x2 blocks of skeleton pixels");
    assert!(mean > 0.9, "mean rebuild IoU {mean}");
}

/// Fills every background region that does not reach the border.
fn fill_holes(px: &mut [u8], w: usize, h: usize) {
    let mut outside = vec![false; w * h];
    let mut stack: Vec<usize> = (0..w * h)
        .filter(|&i| (i / w == 0 || i / w == h - 1 || i % w == 0 || i % w == w - 1) && px[i] == 0)
        .collect();
    for &i in &stack {
        outside[i] = true;
    }
    while let Some(i) = stack.pop() {
        let (y, x) = (i / w, i % w);
        let mut visit = |j: usize| {
            if px[j] == 0 && !outside[j] {
                outside[j] = true;
                stack.push(j);
            }
        };
        if y > 0 {
            visit(i - w)
        }
        if y + 1 < h {
            visit(i + w)
        }
        if x > 0 {
            visit(i - 1)
        }
        if x + 1 < w {
            visit(i + 1)
        }
    }
    for i in 0..w * h {
        if px[i] == 0 && !outside[i] {
            px[i] = 1;
        }
    }
}

fn ends(g: &Graph) -> Vec<(f32, f32)> {
    g.nodes
        .iter()
        .filter(|n| n.kind == NodeKind::End)
        .map(|n| (n.x, n.y))
        .collect()
}

fn kinds(g: &Graph) -> (usize, usize, usize) {
    let count = |k| g.nodes.iter().filter(|n| n.kind == k).count();
    (
        count(NodeKind::End),
        count(NodeKind::Junction),
        g.edges.len(),
    )
}

#[test]
fn hand_made_shapes_have_known_graphs() {
    let (w, h) = (100, 80);
    let p = Params::default().prune();
    // Ring: one cycle node with a self-loop.
    let mut ring = vec![0u8; w * h];
    disc(&mut ring, w, h, (50.0, 40.0), 30.0, 1);
    disc(&mut ring, w, h, (50.0, 40.0), 18.0, 0);
    for m in Method::ALL {
        let (_, g) = run(&ring, w, h, m, p);
        assert_eq!(g.nodes.len(), 1, "{m} ring: {:?}", g.nodes);
        assert_eq!(g.nodes[0].kind, NodeKind::Cycle);
        assert_eq!(g.edges.len(), 1);
        assert_eq!((g.edges[0].a, g.edges[0].b), (0, 0));
        let len = g.edges[0].length;
        assert!(
            (len - 2.0 * std::f32::consts::PI * 24.0).abs() < 15.0,
            "{m} ring length {len}"
        );
    }
    type Segment = ((f64, f64), (f64, f64));
    let shape = |segs: &[Segment], r: f64| {
        let mut px = vec![0u8; w * h];
        for &(a, b) in segs {
            capsule(&mut px, w, h, a, b, r);
        }
        px
    };
    // T, plus, H: ends, junctions, edges.
    let t = shape(
        &[((20.0, 15.0), (80.0, 15.0)), ((50.0, 15.0), (50.0, 70.0))],
        5.0,
    );
    let plus = shape(
        &[((15.0, 40.0), (85.0, 40.0)), ((50.0, 8.0), (50.0, 72.0))],
        5.0,
    );
    let hh = shape(
        &[
            ((20.0, 10.0), (20.0, 70.0)),
            ((80.0, 10.0), (80.0, 70.0)),
            ((20.0, 40.0), (80.0, 40.0)),
        ],
        5.0,
    );
    for m in Method::ALL {
        assert_eq!(kinds(&run(&t, w, h, m, p).1), (3, 1, 3), "{m} T");
        assert_eq!(kinds(&run(&plus, w, h, m, p).1), (4, 1, 4), "{m} plus");
        assert_eq!(kinds(&run(&hh, w, h, m, p).1), (4, 2, 5), "{m} H");
    }
    // A rectangle: one line; a thick capsule: ends at its cap centres.
    let mut rect = vec![0u8; w * h];
    for y in 25..55 {
        for x in 10..90 {
            rect[y * w + x] = 1;
        }
    }
    let (_, g) = run(&rect, w, h, Method::Medial, p);
    assert_eq!(kinds(&g), (2, 0, 1), "rectangle: {:?}", g.nodes);
    let cap = shape(&[((25.0, 40.0), (75.0, 40.0))], 14.0);
    let (_, g) = run(&cap, w, h, Method::Medial, p);
    assert_eq!(kinds(&g), (2, 0, 1), "capsule: {:?}", g.nodes);
    let mut e = ends(&g);
    e.sort_by(|a, b| a.0.total_cmp(&b.0));
    assert!(
        (e[0].0 - 25.0).abs() <= 2.0 && (e[0].1 - 40.0).abs() <= 1.0,
        "{e:?}"
    );
    assert!(
        (e[1].0 - 75.0).abs() <= 2.0 && (e[1].1 - 40.0).abs() <= 1.0,
        "{e:?}"
    );
}

/// The stick figure of [`pruning_removes_noise_spurs_but_keeps_every_limb`]
/// (200 × 200), its hips jittered, with boundary noise: notches (25 % of
/// the outline removed) and bumps (10 % of the pixels outside it added),
/// holes then filled (noise that makes holes changes the shape's topology,
/// which the skeleton must keep).
fn ragged_stick_figure(rng: &mut Rng, w: usize, h: usize) -> Vec<u8> {
    let mut px = stick_figure(rng, w, h);
    let orig = px.clone();
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let i = y * w + x;
            let edge = [i - 1, i + 1, i - w, i + w]
                .iter()
                .any(|&k| orig[k] != orig[i]);
            if edge && rng.below(100) < if orig[i] != 0 { 25 } else { 10 } {
                px[i] ^= 1;
            }
        }
    }
    fill_holes(&mut px, w, h);
    px
}

/// The stick figure with clean outlines, its hips jittered by `rng`.
fn stick_figure(rng: &mut Rng, w: usize, h: usize) -> Vec<u8> {
    let mut px = vec![0u8; w * h];
    let j = |rng: &mut Rng| (rng.f() - 0.5) * 6.0;
    let (neck, hip) = ((100.0, 60.0), (100.0 + j(rng), 120.0));
    capsule(&mut px, w, h, neck, hip, 14.0);
    capsule(&mut px, w, h, neck, (100.0, 30.0), 9.0);
    capsule(&mut px, w, h, neck, (65.0, 80.0), 6.0);
    capsule(&mut px, w, h, (65.0, 80.0), (50.0, 62.0), 5.0);
    capsule(&mut px, w, h, neck, (130.0, 75.0), 6.0);
    capsule(&mut px, w, h, (130.0, 75.0), (155.0, 92.0), 5.0);
    capsule(&mut px, w, h, hip, (85.0, 150.0), 7.0);
    capsule(&mut px, w, h, (85.0, 150.0), (72.0, 180.0), 6.0);
    capsule(&mut px, w, h, hip, (120.0, 150.0), 7.0);
    capsule(&mut px, w, h, (120.0, 150.0), (137.0, 175.0), 6.0);
    px
}

/// The centres of the stick figure's end caps (head, hands, feet) and
/// their radii.
const TIPS: [(f64, f64, f64); 5] = [
    (100.0, 30.0, 9.0),
    (50.0, 62.0, 5.0),
    (155.0, 92.0, 5.0),
    (72.0, 180.0, 6.0),
    (137.0, 175.0, 6.0),
];

#[test]
fn pruning_removes_noise_spurs_but_keeps_every_limb() {
    let (w, h) = (200, 200);
    let mut rng = Rng(42);
    let (mut left, mut total_raw) = (0, 0);
    let tips = TIPS;
    for trial in 0..10 {
        let px = ragged_stick_figure(&mut rng, w, h);
        assert_eq!(components_and_holes(&px, w, h).1, 0);
        for m in Method::ALL {
            let (_, raw) = run(&px, w, h, m, Prune::NONE);

            let (_, g) = run(&px, w, h, m, Params::default().prune());
            let e = ends(&g);
            // Every limb keeps its end, inside its end cap (noise on the
            // cap can move the end from the cap's centre towards its rim).
            for t in tips {
                let near = e.iter().any(|p| {
                    ((p.0 as f64 - t.0).powi(2) + (p.1 as f64 - t.1).powi(2)).sqrt() <= t.2 + 2.0
                });
                assert!(
                    near,
                    "trial {trial} {m}: lost the limb ending at {t:?}: {e:?}"
                );
            }
            // Most spurs gone: what is left is the five limb ends, those of
            // noise specks cut off the shape (each a component of its own),
            // and at most a few forks where noise splits an end cap.
            let specks = components_and_holes(&px, w, h).0 - 1;
            let raw_ends = ends(&raw).len();
            assert!(
                e.len() <= tips.len() + 2 * specks + 3 && e.len() * 2 <= raw_ends,
                "trial {trial} {m}: {} ends left of {raw_ends}: {e:?}",
                e.len()
            );
            left += e.len();
            total_raw += raw_ends;
        }
    }
    println!(
        "pruning: {left} ends left (5 limbs x 30 runs = 150, plus noise specks) of {total_raw} before pruning"
    );
}

/// Deterministic and shift-invariant: the same shape moved by a few pixels
/// (away from the border) gives the same skeleton moved by as much, so the
/// skeleton of a moving object does not flicker from frame to frame.
#[test]
fn skeleton_moves_with_the_shape() {
    let mut rng = Rng(99);
    for case in 0..60 {
        let (w, h) = (90, 90);
        let mut a = vec![0u8; w * h];
        for _ in 0..1 + rng.below(4) {
            let p = (20.0 + rng.f() * 40.0, 20.0 + rng.f() * 40.0);
            let q = (20.0 + rng.f() * 40.0, 20.0 + rng.f() * 40.0);
            capsule(&mut a, w, h, p, q, 2.0 + rng.f() * 8.0);
        }
        let (dx, dy) = (1 + rng.below(7) as usize, 1 + rng.below(7) as usize);
        let mut b = vec![0u8; w * h];
        for y in 0..h - dy {
            for x in 0..w - dx {
                b[(y + dy) * w + x + dx] = a[y * w + x];
            }
        }
        for m in Method::ALL {
            let (sa, ga) = run(&a, w, h, m, Params::default().prune());
            let (sb, gb) = run(&b, w, h, m, Params::default().prune());
            for y in 0..h - dy {
                for x in 0..w - dx {
                    assert_eq!(
                        sa[y * w + x],
                        sb[(y + dy) * w + x + dx],
                        "case {case} {m}: ({x}, {y})"
                    );
                }
            }
            assert_eq!(ga.nodes.len(), gb.nodes.len());
            assert_eq!(ga.edges.len(), gb.edges.len());
        }
    }
}

/// The skeleton stage's step (`skeletonize_distmap`, which sees only the
/// distance map) gives what `skeletonize` gives on the shape itself, on
/// random shapes: the stage, `demo` and the benches compute the same.
/// Seen failing with the silhouette recovered as `v >= 0.0` (every pixel
/// foreground).
#[test]
fn the_stage_step_from_the_distance_map_equals_the_skeleton_of_the_shape() {
    let mut rng = Rng(0x0d15_7a9c_e5ee_d001);
    for case in 0..100 {
        let (w, h, px) = random_shape(&mut rng);
        let (want, g_want) = run(&px, w, h, Method::Medial, Params::default().prune());
        let d = edt(&px, w, h);
        let (mut mask, mut out, mut g) = (vec![7u8; w * h], vec![0u8; w * h], Graph::default());
        skeletonize_distmap(
            &d,
            (w, h),
            &Params::default(),
            &mut mask,
            &mut out,
            &mut g,
            &mut Scratch::new(),
        )
        .unwrap();
        assert_eq!(out, want, "case {case} {w}x{h}: skeleton pixels");
        assert_eq!(g.nodes.len(), g_want.nodes.len(), "case {case}: nodes");
        assert_eq!(g.edges.len(), g_want.edges.len(), "case {case}: edges");
    }
}

/// A limb whose ridge is two pixels wide (a diagonal capsule whose axis
/// runs between pixel centres) keeps its branch to its end cap, after a
/// bend as arm6's last link makes one. The clean-up once ate such a band
/// pair by pair from its end down to its junction, and the limb was lost
/// whole: in 34 of these 704 placements (arm6 lost its tip so in 2 frames
/// of 600, and the fit folded the last link back by 100-150°).
#[test]
fn a_ridge_two_pixels_wide_keeps_its_branch() {
    let (w, h) = (100, 80);
    let mut lost = Vec::new();
    for (sx, sy) in (0..4).flat_map(|x| (0..4).map(move |y| (x, y))) {
        for deg in (30..=60).step_by(3) {
            for r in [8.5, 9.0, 9.2, 9.5] {
                let bend = (55.0 + sx as f64 * 0.25, 55.0 + sy as f64 * 0.25);
                let a = (deg as f64 + 180.0).to_radians();
                let tip = (bend.0 + 26.0 * a.cos(), bend.1 + 26.0 * a.sin());
                let mut px = vec![0u8; w * h];
                capsule(&mut px, w, h, (90.0, 52.0), bend, 6.5);
                capsule(&mut px, w, h, bend, tip, r);
                let (_, g) = run(&px, w, h, Method::Medial, Params::default().prune());
                let near = |e: &(f32, f32)| (e.0 as f64 - tip.0).hypot(e.1 as f64 - tip.1) <= r;
                if !ends(&g).iter().any(near) {
                    lost.push((bend, deg, r));
                }
            }
        }
    }
    assert!(
        lost.is_empty(),
        "limbs lost (bend, angle, radius): {lost:?}"
    );
}

/// The pixels of a `w × h` grid inside the disk of some skeleton pixel
/// (`|x − q| < D(q)`, as [`rebuild_iou`]).
fn covered(skel: &[u8], d: &[f32], w: usize, h: usize) -> Vec<bool> {
    let mut cover = vec![false; w * h];
    for q in (0..w * h).filter(|&q| skel[q] != 0) {
        let r = radius(d, w, h, q);
        let (qy, qx) = ((q / w) as f32, (q % w) as f32);
        for (i, c) in cover.iter_mut().enumerate() {
            *c |= ((i % w) as f32 - qx).hypot((i / w) as f32 - qy) < r;
        }
    }
    cover
}

/// Ends retracted down strands to the outline: the retracted skeleton is
/// the unretracted one less some pixels, it keeps the invariants, and the
/// shape its disks rebuild loses only pixels near what it still rebuilds:
/// every pixel the unretracted disks cover and the retracted ones do not
/// lies within the tolerance plus 1.5 px (the old end's disk, on the rim)
/// of a retracted skeleton pixel's disk.
/// Spur pruning off in both, so that only the retraction differs.
#[test]
fn retracted_ends_lose_only_the_rim_of_the_shape() {
    let mut rng = Rng(0x7e7a_c7ed_0e4d_5eed);
    let tolerance = Params::default().prune_end_tolerance;
    let retract = Prune {
        end_tolerance: tolerance,
        ..Prune::NONE
    };
    let (mut dropped, mut shapes, mut deepest) = (0usize, 0usize, 0f32);
    for case in 0..300 {
        let (w, h, px) = random_shape(&mut rng);
        let d = edt(&px, w, h);
        for method in Method::ALL {
            let (full, _) = run(&px, w, h, method, Prune::NONE);
            let (kept, g) = run(&px, w, h, method, retract);
            let what = format!("case {case} {method} {w}x{h}");
            check_invariants(&px, w, h, &kept, &g, &what);
            let mut lost = 0;
            for p in 0..w * h {
                assert!(kept[p] == 0 || full[p] != 0, "{what}: pixel {p} added");
                lost += (full[p] != 0 && kept[p] == 0) as usize;
            }
            if lost == 0 {
                continue;
            }
            (dropped, shapes) = (dropped + lost, shapes + 1);
            let (before, after) = (covered(&full, &d, w, h), covered(&kept, &d, w, h));
            let keepers: Vec<usize> = (0..w * h).filter(|&q| kept[q] != 0).collect();
            for x in (0..w * h).filter(|&x| before[x] && !after[x]) {
                let (xy, xx) = ((x / w) as f32, (x % w) as f32);
                let off = keepers
                    .iter()
                    .map(|&q| {
                        ((q % w) as f32 - xx).hypot((q / w) as f32 - xy) - radius(&d, w, h, q)
                    })
                    .fold(f32::INFINITY, f32::min);
                deepest = deepest.max(off);
                assert!(
                    off <= tolerance + 1.5,
                    "{what}: pixel {x} no longer rebuilt, {off} px from what is"
                );
            }
        }
    }
    println!(
        "retraction: {dropped} skeleton pixels dropped over {shapes} skeletons; a pixel lost at most {deepest} px from the rebuilt shape"
    );
    assert!(
        shapes > 20,
        "the retraction dropped pixels on {shapes} skeletons only"
    );
}

/// On a ragged outline, every limb's end of the medial skeleton stays
/// inside its end cap and
/// nearer its centre (where the medial axis of the clean cap ends) than
/// without the retraction, whose strands to the bumps of the rim draw ends
/// out to the rim; on the clean outline, the medial skeleton's ends are
/// not on the rim and the retraction changes nothing.
#[test]
fn a_ragged_end_cap_keeps_its_end_near_the_cap_centre() {
    let (w, h) = (200, 200);
    let mut rng = Rng(43);
    let retracted = Params::default().prune();
    let not = Prune {
        end_tolerance: 0.0,
        ..retracted
    };
    let mut off_sum = [0f64; 2];
    for trial in 0..10 {
        let clean = stick_figure(&mut Rng(trial), w, h);
        let px = ragged_stick_figure(&mut rng, w, h);
        // The default method (the parallel thinnings' ends reach out to the
        // rim of a clean cap too).
        let m = Method::Medial;
        {
            assert_eq!(
                run(&clean, w, h, m, retracted),
                run(&clean, w, h, m, not),
                "trial {trial}: the clean figure's skeleton retracted"
            );
            for (k, prune) in [retracted, not].into_iter().enumerate() {
                let (_, g) = run(&px, w, h, m, prune);
                let e = ends(&g);
                for t in TIPS {
                    let off = e
                        .iter()
                        .map(|p| (p.0 as f64 - t.0).hypot(p.1 as f64 - t.1))
                        .fold(f64::INFINITY, f64::min);
                    assert!(
                        k == 1 || off <= t.2,
                        "trial {trial}: the end nearest the cap at {t:?} is {off:.2} px off: {e:?}"
                    );
                    off_sum[k] += off;
                }
            }
        }
    }
    let n = (10 * TIPS.len()) as f64;
    let mean = off_sum.map(|s| s / n);
    println!(
        "ends off their cap centre, mean: {:.2} px retracted, {:.2} px not",
        mean[0], mean[1]
    );
    assert!(
        mean[0] <= 0.6 * mean[1],
        "retracted ends {:.2} px off their cap centre on average, not {:.2}",
        mean[0],
        mean[1]
    );
}
