//! Skeleton graphs to and from their shared-memory message, with every
//! count and index of a received message checked: a message comes from
//! another process (perhaps a rogue one) and is never trusted.

use skelstream_protocol::{
    Head, MAX_EDGES, MAX_NODES, MAX_POINTS, SkelEdge, SkelNode, SkelPoint, Skeleton, node_kind,
    overflow,
};
use skelstream_skeleton::{Edge, Graph, Node, NodeKind, Point};

/// Writes `graph` into `msg` (already loaned): what fits in the
/// capacities, the totals, and the overflow bits. Edges that refer to a
/// node or to points beyond the capacities are left out (and counted in
/// the overflow). Returns whether anything overflowed.
pub fn write_skeleton(graph: &Graph, head: Head, msg: &mut Skeleton) -> bool {
    msg.head = head;
    msg.width = graph.width as u32;
    msg.height = graph.height as u32;
    msg.node_total = graph.nodes.len() as u32;
    msg.edge_total = graph.edges.len() as u32;
    msg.point_total = graph.points.len() as u32;
    let mut bits = 0;
    let nn = graph.nodes.len().min(MAX_NODES);
    if nn < graph.nodes.len() {
        bits |= overflow::NODES;
    }
    for (o, n) in msg.nodes.iter_mut().zip(&graph.nodes[..nn]) {
        *o = SkelNode {
            x: n.x,
            y: n.y,
            radius: n.radius,
            degree: n.degree,
            kind: match n.kind {
                NodeKind::End => node_kind::END,
                NodeKind::Junction => node_kind::JUNCTION,
                NodeKind::Isolated => node_kind::ISOLATED,
                NodeKind::Cycle => node_kind::CYCLE,
            },
        };
    }
    let (mut ne, mut np) = (0usize, 0usize);
    for e in &graph.edges {
        let pts = graph.edge_points(e);
        let fits = (e.a as usize) < nn && (e.b as usize) < nn;
        if !fits {
            bits |= overflow::NODES;
            continue;
        }
        if ne == MAX_EDGES {
            bits |= overflow::EDGES;
            break;
        }
        if np + pts.len() > MAX_POINTS {
            bits |= overflow::POINTS;
            break;
        }
        for (o, p) in msg.points[np..np + pts.len()].iter_mut().zip(pts) {
            *o = SkelPoint {
                x: p.x,
                y: p.y,
                radius: p.radius,
            };
        }
        msg.edges[ne] = SkelEdge {
            a: e.a,
            b: e.b,
            length: e.length,
            points_start: np as u32,
            points_end: (np + pts.len()) as u32,
        };
        ne += 1;
        np += pts.len();
    }
    msg.node_count = nn as u32;
    msg.edge_count = ne as u32;
    msg.point_count = np as u32;
    msg.overflow = bits;
    msg._reserved = 0;
    bits != 0
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum SkeletonMessageError {
    #[error("skeleton {seq}: {what} count {count} exceeds its capacity {cap}")]
    Count {
        seq: u64,
        what: &'static str,
        count: u32,
        cap: usize,
    },
    #[error("skeleton {seq}: edge {edge} joins node {node}, beyond the {nodes} nodes")]
    EdgeNode {
        seq: u64,
        edge: usize,
        node: u32,
        nodes: u32,
    },
    #[error("skeleton {seq}: edge {edge} has points {start}..{end}, outside 0..{points}")]
    EdgePoints {
        seq: u64,
        edge: usize,
        start: u32,
        end: u32,
        points: u32,
    },
    #[error("skeleton {seq}: node {node} has unknown kind {kind}")]
    Kind { seq: u64, node: usize, kind: u32 },
    #[error("skeleton {seq}: a coordinate or radius is not finite")]
    NotFinite { seq: u64 },
}

/// Reads a received skeleton message into `graph` (its vectors reused),
/// refusing any count, index or value that is out of range.
pub fn read_skeleton(msg: &Skeleton, graph: &mut Graph) -> Result<(), SkeletonMessageError> {
    let seq = msg.head.seq;
    for (what, count, cap) in [
        ("node", msg.node_count, MAX_NODES),
        ("edge", msg.edge_count, MAX_EDGES),
        ("point", msg.point_count, MAX_POINTS),
    ] {
        if count as usize > cap {
            return Err(SkeletonMessageError::Count {
                seq,
                what,
                count,
                cap,
            });
        }
    }
    let (nn, ne, np) = (
        msg.node_count as usize,
        msg.edge_count as usize,
        msg.point_count as usize,
    );
    graph.width = msg.width as usize;
    graph.height = msg.height as usize;
    graph.nodes.clear();
    graph.edges.clear();
    graph.points.clear();
    graph.pixels.clear();
    let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
    for (i, n) in msg.nodes[..nn].iter().enumerate() {
        let kind = match n.kind {
            node_kind::END => NodeKind::End,
            node_kind::JUNCTION => NodeKind::Junction,
            node_kind::ISOLATED => NodeKind::Isolated,
            node_kind::CYCLE => NodeKind::Cycle,
            kind => return Err(SkeletonMessageError::Kind { seq, node: i, kind }),
        };
        // A radius may be +inf (a shape without background).
        if !finite(&[n.x, n.y]) || n.radius.is_nan() {
            return Err(SkeletonMessageError::NotFinite { seq });
        }
        graph.nodes.push(Node {
            x: n.x,
            y: n.y,
            radius: n.radius,
            degree: n.degree,
            kind,
        });
    }
    for p in &msg.points[..np] {
        if !finite(&[p.x, p.y]) || p.radius.is_nan() {
            return Err(SkeletonMessageError::NotFinite { seq });
        }
        graph.points.push(Point {
            x: p.x,
            y: p.y,
            radius: p.radius,
        });
    }
    for (i, e) in msg.edges[..ne].iter().enumerate() {
        for node in [e.a, e.b] {
            if node as usize >= nn {
                return Err(SkeletonMessageError::EdgeNode {
                    seq,
                    edge: i,
                    node,
                    nodes: msg.node_count,
                });
            }
        }
        if e.points_start > e.points_end || e.points_end as usize > np {
            return Err(SkeletonMessageError::EdgePoints {
                seq,
                edge: i,
                start: e.points_start,
                end: e.points_end,
                points: msg.point_count,
            });
        }
        if !e.length.is_finite() {
            return Err(SkeletonMessageError::NotFinite { seq });
        }
        graph.edges.push(Edge {
            a: e.a,
            b: e.b,
            length: e.length,
            points: e.points_start..e.points_end,
            pixels: 0..0,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boxed() -> Box<Skeleton> {
        // SAFETY: Skeleton is plain numbers; all-zero is a valid value.
        unsafe { Box::new_zeroed().assume_init() }
    }

    fn sample_graph() -> Graph {
        let mut g = Graph {
            width: 64,
            height: 32,
            ..Graph::default()
        };
        for (x, kind) in [
            (2.0, NodeKind::End),
            (30.0, NodeKind::Junction),
            (60.0, NodeKind::End),
        ] {
            g.nodes.push(Node {
                x,
                y: 5.0,
                radius: 3.0,
                degree: 1,
                kind,
            });
        }
        for (a, b) in [(0u32, 1u32), (1, 2)] {
            let s = g.points.len() as u32;
            g.points.push(Point {
                x: g.nodes[a as usize].x,
                y: 5.0,
                radius: 3.0,
            });
            g.points.push(Point {
                x: g.nodes[b as usize].x,
                y: 5.0,
                radius: 2.0,
            });
            g.edges.push(Edge {
                a,
                b,
                length: 28.0,
                points: s..s + 2,
                pixels: 0..0,
            });
        }
        g
    }

    #[test]
    fn round_trip() {
        let g = sample_graph();
        let mut msg = boxed();
        assert!(!write_skeleton(&g, Head::default(), &mut msg));
        let mut back = Graph::default();
        read_skeleton(&msg, &mut back).unwrap();
        assert_eq!(back, g);
    }

    #[test]
    fn overflow_is_reported_not_silent() {
        let mut g = sample_graph();
        let p = g.points[0];
        let extra = MAX_POINTS;
        let s = g.points.len() as u32;
        g.points.extend(std::iter::repeat_n(p, extra));
        g.edges.push(Edge {
            a: 0,
            b: 2,
            length: 1.0,
            points: s..s + extra as u32,
            pixels: 0..0,
        });
        let mut msg = boxed();
        assert!(write_skeleton(&g, Head::default(), &mut msg));
        assert_eq!(msg.overflow, overflow::POINTS);
        assert_eq!(msg.edge_count, 2);
        assert_eq!(msg.edge_total, 3);
        assert_eq!(msg.point_total as usize, 4 + extra);
    }

    #[test]
    fn rogue_messages_are_refused() {
        let g = sample_graph();
        let mut msg = boxed();
        write_skeleton(&g, Head::default(), &mut msg);
        let mut out = Graph::default();
        let mut bad = msg.clone();
        bad.edges[1].b = 7;
        assert!(matches!(
            read_skeleton(&bad, &mut out),
            Err(SkeletonMessageError::EdgeNode { .. })
        ));
        let mut bad = msg.clone();
        bad.edges[0].points_end = 99;
        assert!(matches!(
            read_skeleton(&bad, &mut out),
            Err(SkeletonMessageError::EdgePoints { .. })
        ));
        let mut bad = msg.clone();
        bad.node_count = u32::MAX;
        assert!(matches!(
            read_skeleton(&bad, &mut out),
            Err(SkeletonMessageError::Count { .. })
        ));
        let mut bad = msg.clone();
        bad.nodes[0].kind = 9;
        assert!(matches!(
            read_skeleton(&bad, &mut out),
            Err(SkeletonMessageError::Kind { .. })
        ));
        let mut bad = msg;
        bad.points[0].x = f32::NAN;
        assert!(matches!(
            read_skeleton(&bad, &mut out),
            Err(SkeletonMessageError::NotFinite { .. })
        ));
    }
}
