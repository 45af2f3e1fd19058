//! The Reeb graph: hand-made shapes and the invariant on random ones.

use crate::common::{Rng, disc, random_shape};
use skelstream_skeleton::reeb::{ReebKind, reeb_graph};

fn count(g: &skelstream_skeleton::reeb::ReebGraph, k: ReebKind) -> usize {
    g.nodes.iter().filter(|n| n.kind == k).count()
}

#[test]
fn rectangle_ring_and_v() {
    let (w, h) = (60, 50);
    let mut rect = vec![0u8; w * h];
    for y in 10..40 {
        rect[y * w + 5..y * w + 50].fill(1);
    }
    let g = reeb_graph(&rect, w, h).unwrap();
    assert_eq!((g.nodes.len(), g.arcs.len()), (2, 1));
    assert_eq!(
        (g.nodes[0].kind, g.nodes[1].kind),
        (ReebKind::Birth, ReebKind::Death)
    );
    assert_eq!(
        (g.nodes[0].row, g.nodes[0].col_min, g.nodes[0].col_max),
        (10, 5, 49)
    );
    assert_eq!((g.arcs[0].rows, g.arcs[0].area), (29, 28 * 45));

    let mut ring = vec![0u8; w * h];
    disc(&mut ring, w, h, (30.0, 25.0), 20.0, 1);
    disc(&mut ring, w, h, (30.0, 25.0), 9.0, 0);
    let g = reeb_graph(&ring, w, h).unwrap();
    assert_eq!(g.holes, 1);
    assert_eq!(
        [
            count(&g, ReebKind::Birth),
            count(&g, ReebKind::Split),
            count(&g, ReebKind::Merge),
            count(&g, ReebKind::Death)
        ],
        [1, 1, 1, 1]
    );
    assert_eq!(g.arcs.len(), 4);
    assert_eq!(g.cycles(), 1);

    // A V: two births merging into one arc down to a death.
    let mut v = vec![0u8; w * h];
    for y in 5..45 {
        let half = (45 - y) / 2;
        for x in [30 - half - 2, 30 + half - 2] {
            v[y * w + x..y * w + x + 5].fill(1);
        }
    }
    let g = reeb_graph(&v, w, h).unwrap();
    assert_eq!(
        [
            count(&g, ReebKind::Birth),
            count(&g, ReebKind::Merge),
            count(&g, ReebKind::Death),
            count(&g, ReebKind::Split)
        ],
        [2, 1, 1, 0]
    );
    assert_eq!(g.arcs.len(), 3);
}

#[test]
fn invariant_holds_on_random_shapes_and_after_simplification() {
    let mut rng = Rng(0xbeef);
    for case in 0..500 {
        let (w, h, px) = random_shape(&mut rng);
        let mut g = reeb_graph(&px, w, h).unwrap();
        assert_eq!(g.cycles(), g.holes as isize, "case {case} {w}x{h}");
        let area: usize = g.arcs.iter().map(|a| a.area).sum::<usize>()
            + g.nodes
                .iter()
                .map(|n| n.col_max + 1 - n.col_min)
                .sum::<usize>()
            - g.arcs
                .iter()
                .filter(|a| a.rows == 0)
                .map(|a| g.nodes[a.a].col_max + 1 - g.nodes[a.a].col_min)
                .sum::<usize>();
        assert_eq!(
            area,
            px.iter().filter(|&&p| p != 0).count(),
            "case {case}: every pixel on one arc or node"
        );
        for a in &g.arcs {
            assert!(g.nodes[a.a].row <= g.nodes[a.b].row);
        }
        let before = g.nodes.len();
        g.simplify(4, 20);
        assert_eq!(
            g.cycles(),
            g.holes as isize,
            "case {case}: after simplification"
        );
        assert!(g.nodes.len() <= before);
    }
}

#[test]
fn simplification_removes_small_bumps() {
    let (w, h) = (60, 50);
    let mut px = vec![0u8; w * h];
    for y in 10..40 {
        px[y * w + 10..y * w + 50].fill(1);
    }
    // A bump of two rows on top: a birth and a merge more.
    px[8 * w + 20..8 * w + 23].fill(1);
    px[9 * w + 20..9 * w + 23].fill(1);
    px[8 * w + 40..8 * w + 45].fill(1);
    px[9 * w + 40..9 * w + 45].fill(1);
    let mut g = reeb_graph(&px, w, h).unwrap();
    assert!(g.nodes.len() > 2);
    g.simplify(5, 50);
    assert_eq!(g.nodes.len(), 2, "{:?}", g.nodes);
    assert_eq!(g.arcs.len(), 1);
    assert_eq!(g.cycles(), 0);
}
