//! A serial chain laid along its skeleton: a pose read from the frame
//! alone, for a search after a gap or a loss.
//!
//! For a chain fixed at its base (every joint the child of the one
//! before, the first one revolute), the skeleton of its silhouette is one
//! path from the base to the chain's end. [`ChainWalk::seed`] finds that
//! path in the graph (the node nearest the base, then, of the end nodes
//! reachable from it, the one whose distance along the skeleton is
//! nearest the chain's length), and walks it: each revolute joint turned
//! so that the next revolute pivot (or the end) falls where the path
//! first leaves the circle of that link's length about the joint's pivot.
//! Prismatic joints keep a given extension. The pose is a seed for a fit,
//! not a fit: its joints are within a few degrees of the truth where the
//! skeleton shows the chain, whatever the last pose was (a fit from a
//! pose 25 frames old, or from spread seeds, took arm6 45-150 ms to find).
//!
//! Its buffers grow to the largest graph seen and are reused: nothing is
//! allocated per frame once they have.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use glam::DVec2;
use skelstream_model::kinematics::turn;
use skelstream_model::{JointKind, Model};
use skelstream_skeleton::{Graph, NodeKind};

pub struct ChainWalk {
    /// Per node, the edges at it (CSR: `start[n]..start[n + 1]` into `adjacent`).
    start: Vec<u32>,
    adjacent: Vec<u32>,
    /// Shortest distance along the skeleton from the base's node, and the
    /// edge it came by.
    dist: Vec<f32>,
    via: Vec<u32>,
    heap: BinaryHeap<Reverse<(u32, u32)>>,
    /// Nodes of the components walked.
    seen: Vec<bool>,
    path_edges: Vec<u32>,
    path: Vec<DVec2>,
}

impl Default for ChainWalk {
    fn default() -> Self {
        Self::new()
    }
}

const NONE: u32 = u32::MAX;
/// What is left of the chain past a component's end below which the walk
/// does not look for another component (px).
const MIN_GAP_PX: f64 = 10.0;

impl ChainWalk {
    pub fn new() -> Self {
        // Room for the graphs of a figure (tens of nodes); a larger one
        // grows them once.
        ChainWalk {
            start: Vec::with_capacity(257),
            adjacent: Vec::with_capacity(512),
            dist: Vec::with_capacity(256),
            via: Vec::with_capacity(256),
            heap: BinaryHeap::with_capacity(512),
            seen: Vec::with_capacity(256),
            path_edges: Vec::with_capacity(256),
            path: Vec::with_capacity(2048),
        }
    }

    /// Whether `model` is a chain [`Self::seed`] can walk: joint 0 on the
    /// base and revolute, every other joint the child of the one before.
    pub fn walks(model: &Model) -> bool {
        model
            .joints
            .first()
            .is_some_and(|j| j.parent.is_none() && j.kind == JointKind::Revolute)
            && model
                .joints
                .iter()
                .enumerate()
                .skip(1)
                .all(|(i, j)| j.parent == Some(i - 1))
    }

    /// The pose that lays `model` along `graph` from its base, into
    /// `out`; prismatic joints at their value in `out` (clamped to their
    /// limits). False (and `out` unchanged but for that clamp) when the
    /// model does not walk ([`Self::walks`]) or the graph has no path from
    /// a node within `reach` px of the base to an end.
    pub fn seed(&mut self, model: &Model, graph: &Graph, reach: f64, out: &mut [f64]) -> bool {
        if !Self::walks(model) || out.len() != model.joints.len() {
            return false;
        }
        model.clamp(out);
        let base = model.base_position;
        let Some(first) = self.start_node(graph, base, reach) else {
            return false;
        };
        // The chain's length to its end: every revolute joint's offset to
        // the next revolute pivot (or the end).
        let length: f64 = (0..model.joints.len())
            .filter(|&i| model.joints[i].kind == JointKind::Revolute)
            .map(|i| offset(model, out, i).length())
            .sum();
        // The path through the base's component, and on through the next
        // nearest one while the chain is longer (a slide's extension is
        // not drawn: arm6's silhouette is two pieces), each to the end
        // whose distance along it is nearest what is left of the chain.
        self.path.clear();
        self.seen.clear();
        self.seen.resize(graph.nodes.len(), false);
        self.adjacency(graph);
        let (mut at, mut left) = (first, length);
        loop {
            self.distances(graph, at);
            for (seen, d) in self.seen.iter_mut().zip(&self.dist) {
                *seen |= d.is_finite();
            }
            let end = graph
                .nodes
                .iter()
                .enumerate()
                .filter(|&(n, node)| {
                    n != at as usize && node.kind == NodeKind::End && self.dist[n].is_finite()
                })
                .min_by(|a, b| {
                    let d = |n: usize| (self.dist[n] as f64 - left).abs();
                    d(a.0).total_cmp(&d(b.0))
                })
                .map(|(n, _)| n as u32);
            let Some(end) = end else {
                break;
            };
            self.trace(graph, at, end);
            left -= self.dist[end as usize] as f64;
            if left < MIN_GAP_PX {
                break;
            }
            // The nearest node of a component not walked yet, within
            // what is left of the chain.
            let from = *self.path.last().expect("a traced path");
            let next = graph
                .nodes
                .iter()
                .enumerate()
                .filter(|&(n, _)| !self.seen[n])
                .map(|(n, node)| (n, position(node).distance(from)))
                .filter(|&(_, d)| d <= left)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let Some((next, jump)) = next else {
                break;
            };
            left -= jump;
            at = next as u32;
        }
        if self.path.len() < 2 {
            return false;
        }
        self.lay(model, base, out);
        true
    }

    /// The node nearest `base` within `reach` px.
    fn start_node(&self, graph: &Graph, base: DVec2, reach: f64) -> Option<u32> {
        graph
            .nodes
            .iter()
            .enumerate()
            .map(|(n, node)| (n, position(node).distance(base)))
            .filter(|&(_, d)| d <= reach)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(n, _)| n as u32)
    }

    /// Per node, the edges at it (CSR), for [`Self::distances`].
    fn adjacency(&mut self, graph: &Graph) {
        let n = graph.nodes.len();
        self.start.clear();
        self.start.resize(n + 1, 0);
        for e in &graph.edges {
            self.start[e.a as usize + 1] += 1;
            self.start[e.b as usize + 1] += 1;
        }
        for i in 0..n {
            self.start[i + 1] += self.start[i];
        }
        self.adjacent.clear();
        self.adjacent.resize(self.start[n] as usize, 0);
        // Each node's range filled from its start (start[v] advances to
        // the next node's), then the starts shifted back.
        for (k, e) in graph.edges.iter().enumerate() {
            for v in [e.a, e.b] {
                self.adjacent[self.start[v as usize] as usize] = k as u32;
                self.start[v as usize] += 1;
            }
        }
        for i in (1..=n).rev() {
            self.start[i] = self.start[i - 1];
        }
        self.start[0] = 0;
    }

    /// Dijkstra from `first` over the graph's edges (their pixel lengths),
    /// on the adjacency [`Self::adjacency`] built.
    fn distances(&mut self, graph: &Graph, first: u32) {
        let n = graph.nodes.len();
        self.dist.clear();
        self.dist.resize(n, f32::INFINITY);
        self.via.clear();
        self.via.resize(n, NONE);
        self.heap.clear();
        self.dist[first as usize] = 0.0;
        self.heap.push(Reverse((0, first)));
        while let Some(Reverse((d, v))) = self.heap.pop() {
            let d = f32::from_bits(d);
            if d > self.dist[v as usize] {
                continue;
            }
            for &k in
                &self.adjacent[self.start[v as usize] as usize..self.start[v as usize + 1] as usize]
            {
                let e = &graph.edges[k as usize];
                let u = if e.a == v { e.b } else { e.a };
                let nd = d + e.length;
                if nd < self.dist[u as usize] {
                    self.dist[u as usize] = nd;
                    self.via[u as usize] = k;
                    // Non-negative floats order as their bits do.
                    self.heap.push(Reverse((nd.to_bits(), u)));
                }
            }
        }
    }

    /// The polyline from `first` to `end` along the shortest path,
    /// appended to `path`.
    fn trace(&mut self, graph: &Graph, first: u32, end: u32) {
        self.path_edges.clear();
        let mut v = end;
        while v != first {
            let k = self.via[v as usize];
            self.path_edges.push(k);
            let e = &graph.edges[k as usize];
            v = if e.a == v { e.b } else { e.a };
        }
        let node = |n: u32| position(&graph.nodes[n as usize]);
        self.path.push(node(first));
        let mut at = first;
        for &k in self.path_edges.iter().rev() {
            let e = &graph.edges[k as usize];
            let points = graph.edge_points(e);
            let forward = e.a == at;
            let mut push = |p: &skelstream_skeleton::Point| {
                self.path.push(DVec2::new(p.x as f64, p.y as f64));
            };
            if forward {
                points.iter().for_each(&mut push);
            } else {
                points.iter().rev().for_each(&mut push);
            }
            at = if forward { e.b } else { e.a };
            self.path.push(node(at));
        }
    }

    /// Each revolute joint turned so that its offset's end lies where the
    /// path leaves the circle of the offset's length about its pivot.
    fn lay(&self, model: &Model, base: DVec2, out: &mut [f64]) {
        let (mut pivot, mut parent_angle) = (base, model.base_angle);
        let (mut segment, mut from) = (0usize, self.path[0]);
        for i in 0..model.joints.len() {
            let j = &model.joints[i];
            if j.kind != JointKind::Revolute {
                continue;
            }
            let o = offset(model, out, i);
            let r = o.length();
            // The first point past `from` along the path at distance r
            // from the pivot (the path's end if it stops short).
            let mut aim = *self.path.last().expect("a path has its first node");
            while segment + 1 < self.path.len() {
                let (a, b) = (from, self.path[segment + 1]);
                if b.distance(pivot) >= r {
                    // |a + t (b - a) - pivot| = r, the root in [0, 1].
                    let (d, f) = (b - a, a - pivot);
                    let (qa, qb, qc) = (d.dot(d), 2.0 * f.dot(d), f.dot(f) - r * r);
                    let disc = (qb * qb - 4.0 * qa * qc).max(0.0);
                    let t = if qa > 0.0 {
                        ((-qb + disc.sqrt()) / (2.0 * qa)).clamp(0.0, 1.0)
                    } else {
                        1.0
                    };
                    aim = a + d * t;
                    from = aim;
                    break;
                }
                segment += 1;
                from = self.path[segment];
            }
            let toward = aim - pivot;
            let angle = if toward.length_squared() > 1e-12 {
                toward.y.atan2(toward.x) - o.y.atan2(o.x)
            } else {
                parent_angle + out[i].to_radians()
            };
            let deg = wrap_deg((angle - parent_angle).to_degrees());
            out[i] = deg.clamp(j.limits.0, j.limits.1);
            // On from where the joint, as limited, puts the next pivot.
            let turned = parent_angle + out[i].to_radians();
            let (s, c) = turned.sin_cos();
            pivot += turn(o, DVec2::new(c, s));
            parent_angle = turned;
        }
    }
}

/// Joint `i`'s offset, in its own frame, to the next revolute joint's
/// pivot (its link and the prismatic joints after it, at `params`), or,
/// for the last revolute joint, to the chain's end (its links and the
/// offset of an effector on the last joint).
fn offset(model: &Model, params: &[f64], i: usize) -> DVec2 {
    let mut o = model.joints[i].link;
    let mut last = i;
    for (k, j) in model.joints.iter().enumerate().skip(i + 1) {
        if j.kind == JointKind::Revolute {
            return o;
        }
        o += j.axis * params[k] + j.link;
        last = k;
    }
    if let Some(e) = model.effectors.iter().find(|e| e.joint == last) {
        o += e.offset;
    }
    o
}

/// A node's pixel centre.
fn position(node: &skelstream_skeleton::Node) -> DVec2 {
    DVec2::new(node.x as f64, node.y as f64)
}

/// Degrees in (-180, 180].
fn wrap_deg(d: f64) -> f64 {
    let w = d.rem_euclid(360.0);
    if w > 180.0 { w - 360.0 } else { w }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rendered::Rendered;
    use skelstream_source::synthetic::{Style, Trajectory, radii};

    /// The worst revolute joint's error of the walk's seed (degrees),
    /// over `frames` frames of `name`'s trajectory, every prismatic joint
    /// started at its initial value.
    fn worst_seed_error(name: &str, frames: usize) -> (f64, usize) {
        let m = Model::preset(name).unwrap();
        let style = Style::default();
        let tr = Trajectory::new(&m, &style, 42);
        let mut rendered = Rendered::new(640, 480);
        let (mut q, mut r) = (vec![0.0; m.dof()], vec![0.0; m.dof()]);
        let mut walk = ChainWalk::new();
        let (mut errors, mut walked) = (Vec::new(), 0);
        for t in (0..frames).map(|k| k * 7) {
            tr.params(t, &mut q);
            radii(&m, &style, 42, t, &mut r);
            let (graph, _) = rendered.frame(&m, &q, &r);
            let mut seed = m.initial();
            if walk.seed(&m, graph, 20.0, &mut seed) {
                walked += 1;
                let worst = q
                    .iter()
                    .zip(&seed)
                    .zip(&m.joints)
                    .filter(|(_, j)| j.kind == JointKind::Revolute)
                    .map(|((a, b), _)| wrap_deg(a - b).abs())
                    .fold(0.0, f64::max);
                errors.push(worst);
            }
        }
        errors.sort_by(f64::total_cmp);
        (errors[errors.len() / 2], walked)
    }

    /// Laid along the rendered skeleton, from the initial pose, every
    /// chain's seed is within a few degrees of the drawn pose on most
    /// frames (the median of each frame's worst joint): arm2 0.82°, arm3
    /// 1.18°, arm6 4.95° (its slide kept at its initial extension). Seen
    /// failing with the parent's angle added instead of taken away (arm2
    /// 71°) and with the walk started from the node furthest from the
    /// base (145°).
    #[test]
    fn the_walk_lays_each_chain_near_its_drawn_pose() {
        for (name, bound) in [("arm2", 3.0), ("arm3", 4.0), ("arm6", 8.0)] {
            let (median, walked) = worst_seed_error(name, 60);
            println!("{name}: walked {walked} of 60 frames, median worst joint {median:.2}°");
            assert_eq!(walked, 60, "{name}");
            assert!(median <= bound, "{name}: {median:.2}°");
        }
    }

    #[test]
    fn only_chains_on_their_base_walk() {
        assert!(ChainWalk::walks(&Model::preset("arm6").unwrap()));
        assert!(!ChainWalk::walks(&Model::preset("stick-figure").unwrap()));
    }
}
