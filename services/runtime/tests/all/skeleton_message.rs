//! Skeleton messages from shared memory are read defensively: whatever the
//! bytes (a rogue or broken publisher), reading never panics, and a message
//! it accepts gives a graph whose every index is in range.

use proptest::prelude::*;
use skelstream_protocol::{MAX_EDGES, MAX_NODES, MAX_POINTS, Skeleton};
use skelstream_runtime::skeleton_message::read_skeleton;
use skelstream_skeleton::Graph;

fn zeroed() -> Box<Skeleton> {
    // SAFETY: Skeleton is plain numbers; all-zero is a valid value.
    unsafe { Box::new_zeroed().assume_init() }
}

/// Overwrites words of the message at random places with random values.
fn scrambled(words: &[(usize, u32)]) -> Box<Skeleton> {
    let mut m = zeroed();
    let n = std::mem::size_of::<Skeleton>() / 4;
    // SAFETY: Skeleton is repr(C) plain numbers, any bit pattern is valid.
    let raw = unsafe { std::slice::from_raw_parts_mut(&mut *m as *mut Skeleton as *mut u32, n) };
    for &(i, v) in words {
        raw[i % n] = v;
    }
    m
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn any_message_is_read_or_refused_never_a_panic(
        counts in (0u32..=300, 0u32..=300, 0u32..=5000),
        words in proptest::collection::vec((0usize..20000, any::<u32>()), 0..200),
        small in proptest::collection::vec((0u32..8, 0u32..8, 0u32..60, 0u32..60), 0..40),
    ) {
        let mut m = scrambled(&words);
        (m.node_count, m.edge_count, m.point_count) = counts;
        // Some plausible edges too, so that acceptance is exercised.
        for (i, &(a, b, s, e)) in small.iter().enumerate().take(MAX_EDGES) {
            m.edges[i].a = a;
            m.edges[i].b = b;
            m.edges[i].points_start = s;
            m.edges[i].points_end = e;
        }
        let mut g = Graph::default();
        if read_skeleton(&m, &mut g).is_ok() {
            prop_assert!(g.nodes.len() <= MAX_NODES && g.edges.len() <= MAX_EDGES);
            prop_assert!(g.points.len() <= MAX_POINTS);
            for e in &g.edges {
                prop_assert!((e.a as usize) < g.nodes.len() && (e.b as usize) < g.nodes.len());
                prop_assert!(e.points.start <= e.points.end && e.points.end as usize <= g.points.len());
                let _ = g.edge_points(e);
            }
        }
    }
}
