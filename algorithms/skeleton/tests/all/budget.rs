//! The skeleton within a message and a time budget: a graph fitted to the
//! message's capacities by whole components, and the skeleton of a
//! distance map sampled every 2 or 4 pixels.

use crate::common::{Rng, capsule, disc, edt};
use skelstream_skeleton::fit::{Capacity, Fitter};
use skelstream_skeleton::{
    Graph, NodeKind, Params, Scratch, skeletonize_distmap, skeletonize_distmap_sampled,
};

fn graph_of(d: &[f32], w: usize, h: usize, factor: usize) -> Graph {
    let (mut mask, mut out) = (vec![0u8; w * h], vec![0u8; w * h]);
    let mut g = Graph::default();
    skeletonize_distmap_sampled(
        d,
        (w, h),
        factor,
        &Params::default(),
        &mut Vec::new(),
        &mut mask,
        &mut out,
        &mut g,
        &mut Scratch::new(),
    )
    .unwrap();
    g
}

/// A stick figure's worth of limbs (a T with a bent leg) and `specks`
/// small blobs scattered around it.
fn cluttered(w: usize, h: usize, specks: usize, seed: u64) -> Vec<u8> {
    let mut px = vec![0u8; w * h];
    capsule(&mut px, w, h, (150.0, 60.0), (150.0, 200.0), 9.0);
    capsule(&mut px, w, h, (80.0, 80.0), (220.0, 80.0), 7.0);
    capsule(&mut px, w, h, (150.0, 200.0), (200.0, 260.0), 8.0);
    let mut rng = Rng(seed);
    for _ in 0..specks {
        let (x, y) = (rng.below(w as u64) as f64, rng.below(h as u64) as f64);
        if (x - 150.0).abs() > 90.0 || y > 290.0 {
            disc(&mut px, w, h, (x, y), 2.0 + rng.below(5) as f64, 1);
        }
    }
    px
}

fn check_well_formed(g: &Graph, what: &str) {
    for e in &g.edges {
        assert!(
            (e.a as usize) < g.nodes.len() && (e.b as usize) < g.nodes.len(),
            "{what}: edge to a missing node"
        );
        let pts = g.edge_points(e);
        assert!(pts.len() >= 2, "{what}: an edge without its polyline");
        let (a, b) = (&g.nodes[e.a as usize], &g.nodes[e.b as usize]);
        let near = |p: &skelstream_skeleton::Point, n: &skelstream_skeleton::Node| {
            (p.x - n.x).hypot(p.y - n.y) < 3.0
        };
        assert!(
            near(&pts[0], a) && near(&pts[pts.len() - 1], b),
            "{what}: an edge's polyline does not join its nodes"
        );
    }
}

/// Over capacity, the longest component stays whole (its nodes, edges and
/// polylines those of the figure's graph alone), the result fits and is
/// well formed; under capacity nothing changes.
/// Seen failing with the components taken shortest first ("the figure
/// lost"), and with the points compacted but the edges' ranges not moved
/// ("polyline does not join its nodes").
#[test]
fn a_graph_over_capacity_keeps_its_longest_components_whole() {
    let (w, h) = (320, 320);
    let figure = graph_of(&edt(&cluttered(w, h, 0, 1), w, h), w, h, 1);
    let mut fitter = Fitter::new();
    for seed in 1..6 {
        let px = cluttered(w, h, 120, seed);
        let full = graph_of(&edt(&px, w, h), w, h, 1);
        assert!(
            full.nodes.len() > 60,
            "seed {seed}: {} nodes",
            full.nodes.len()
        );
        let cap = Capacity {
            nodes: 24,
            edges: 24,
            points: 4096,
        };
        let mut g = full.clone();
        assert!(fitter.fit(&mut g, cap), "seed {seed}: nothing dropped");
        assert!(g.nodes.len() <= cap.nodes && g.edges.len() <= cap.edges);
        check_well_formed(&g, &format!("seed {seed}"));
        // The figure's graph is in it, node for node, with its polylines.
        let fig_len: f32 = figure.edges.iter().map(|e| e.length).sum();
        let kept_len: f32 = g.edges.iter().map(|e| e.length).sum();
        assert!(
            kept_len >= fig_len - 1e-3,
            "seed {seed}: the figure lost ({kept_len} < {fig_len})"
        );
        for n in &figure.nodes {
            assert!(
                g.nodes.iter().any(|m| m == n),
                "seed {seed}: the figure lost its node at ({}, {})",
                n.x,
                n.y
            );
        }
        for e in &figure.edges {
            let pts = figure.edge_points(e);
            assert!(
                g.edges.iter().any(|f| g.edge_points(f) == pts),
                "seed {seed}: the figure lost an edge's polyline"
            );
        }
        // Under capacity: untouched.
        let mut same = full.clone();
        let roomy = Capacity {
            nodes: full.nodes.len(),
            edges: full.edges.len(),
            points: full.points.len(),
        };
        assert!(!fitter.fit(&mut same, roomy));
        assert_eq!(same, full);
    }
}

/// The skeleton of the distance map sampled every 2 or 4 pixels, in the
/// full map's coordinates: the same ends and junctions as at full
/// resolution (each within a few pixels, the factor's scale), radii and
/// total length alike; factor 1 is the full-resolution skeleton itself.
/// Seen failing with the coordinates left in the coarse grid ("End at
/// (80, 80) has none near it").
#[test]
fn a_sampled_skeleton_is_the_full_one_at_coarser_grain() {
    let (w, h) = (320, 320);
    let px = cluttered(w, h, 0, 1);
    let d = edt(&px, w, h);
    let full = graph_of(&d, w, h, 1);
    let mut direct = Graph::default();
    skeletonize_distmap(
        &d,
        (w, h),
        &Params::default(),
        &mut vec![0; w * h],
        &mut vec![0; w * h],
        &mut direct,
        &mut Scratch::new(),
    )
    .unwrap();
    assert_eq!(full, direct, "factor 1 is the skeleton itself");
    let kinds = |g: &Graph, k: NodeKind| {
        g.nodes
            .iter()
            .filter(|n| n.kind == k)
            .cloned()
            .collect::<Vec<_>>()
    };
    let total = |g: &Graph| g.edges.iter().map(|e| e.length).sum::<f32>();
    for factor in [2usize, 4] {
        let g = graph_of(&d, w, h, factor);
        assert_eq!((g.width, g.height), (w, h));
        check_well_formed(&g, &format!("factor {factor}"));
        for k in [NodeKind::End, NodeKind::Junction] {
            let (a, b) = (kinds(&full, k), kinds(&g, k));
            assert_eq!(a.len(), b.len(), "factor {factor}: {k:?} count");
            for n in &a {
                let m = b
                    .iter()
                    .min_by(|p, q| {
                        (p.x - n.x)
                            .hypot(p.y - n.y)
                            .total_cmp(&(q.x - n.x).hypot(q.y - n.y))
                    })
                    .unwrap();
                let tol = 2.5 * factor as f32;
                assert!(
                    (m.x - n.x).hypot(m.y - n.y) <= tol,
                    "factor {factor}: {k:?} at ({}, {}) has none near it",
                    n.x,
                    n.y
                );
                assert!(
                    (m.radius - n.radius).abs() <= factor as f32 + 1.0,
                    "factor {factor}: radius"
                );
            }
        }
        let (tf, tg) = (total(&full), total(&g));
        assert!(
            (tg - tf).abs() <= 0.1 * tf,
            "factor {factor}: length {tg} against {tf}"
        );
    }
}
