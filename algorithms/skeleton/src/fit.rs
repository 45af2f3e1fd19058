//! A graph made to fit a message's capacities by whole components, rather
//! than cut in raster order.

use crate::Graph;

/// Message capacities: at most `nodes` nodes, `edges` edges and `points`
/// polyline points.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Capacity {
    pub nodes: usize,
    pub edges: usize,
    pub points: usize,
}

impl Capacity {
    fn holds(&self, s: &Part) -> bool {
        s.nodes as usize <= self.nodes
            && s.edges as usize <= self.edges
            && s.points as usize <= self.points
    }
}

/// Sizes of one component (or of a selection of them).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Part {
    length: f32,
    nodes: u32,
    edges: u32,
    points: u32,
}

impl Part {
    fn plus(self, o: Part) -> Part {
        Part {
            length: self.length + o.length,
            nodes: self.nodes + o.nodes,
            edges: self.edges + o.edges,
            points: self.points + o.points,
        }
    }
}

/// Buffers of [`Fitter::fit`], reused from frame to frame.
#[derive(Debug, Default)]
pub struct Fitter {
    root: Vec<u32>,
    parts: Vec<Part>,
    order: Vec<u32>,
    keep: Vec<bool>,
    remap: Vec<u32>,
}

impl Fitter {
    pub fn new() -> Self {
        Self::default()
    }

    /// Makes `graph` fit `cap`: when it does not, its connected components
    /// are taken longest first (total edge length; ties by first node),
    /// each one kept if it still fits beside those kept before, the rest
    /// dropped. A frame with clutter (specks, texture) keeps its largest
    /// shapes whole. The longest component is kept even when it alone does
    /// not fit (the message then cuts it and says so). Returns whether
    /// anything was dropped. Allocates nothing once the buffers have grown
    /// to the largest graph seen.
    pub fn fit(&mut self, graph: &mut Graph, cap: Capacity) -> bool {
        let all = Part {
            length: 0.0,
            nodes: graph.nodes.len() as u32,
            edges: graph.edges.len() as u32,
            points: graph.points.len() as u32,
        };
        if cap.holds(&all) {
            return false;
        }
        let n = graph.nodes.len();
        let root = &mut self.root;
        root.clear();
        root.extend(0..n as u32);
        fn find(p: &mut [u32], mut i: u32) -> u32 {
            while p[i as usize] != i {
                p[i as usize] = p[p[i as usize] as usize];
                i = p[i as usize];
            }
            i
        }
        for e in &graph.edges {
            let (a, b) = (find(root, e.a), find(root, e.b));
            if a != b {
                // The smaller index roots its component (deterministic).
                root[a.max(b) as usize] = a.min(b);
            }
        }
        for i in 0..n as u32 {
            root[i as usize] = find(root, i);
        }
        self.parts.clear();
        self.parts.resize(n, Part::default());
        for &r in root.iter() {
            self.parts[r as usize].nodes += 1;
        }
        for e in &graph.edges {
            let p = &mut self.parts[root[e.a as usize] as usize];
            p.edges += 1;
            p.length += e.length;
            p.points += e.points.len() as u32;
        }
        self.order.clear();
        self.order
            .extend((0..n as u32).filter(|&i| root[i as usize] == i));
        let parts = &self.parts;
        self.order.sort_unstable_by(|&a, &b| {
            parts[b as usize]
                .length
                .total_cmp(&parts[a as usize].length)
                .then(a.cmp(&b))
        });
        self.keep.clear();
        self.keep.resize(n, false);
        let mut taken = Part::default();
        for (k, &r) in self.order.iter().enumerate() {
            let with = taken.plus(parts[r as usize]);
            if k == 0 || cap.holds(&with) {
                self.keep[r as usize] = true;
                taken = with;
            }
        }
        // Compaction in place, order kept: nodes, then edges with their
        // points and pixels (every write index trails its read index).
        self.remap.clear();
        self.remap.resize(n, u32::MAX);
        let mut wn = 0;
        for (i, &r) in root.iter().enumerate() {
            if self.keep[r as usize] {
                graph.nodes[wn] = graph.nodes[i];
                self.remap[i] = wn as u32;
                wn += 1;
            }
        }
        graph.nodes.truncate(wn);
        let (mut we, mut wp, mut wx) = (0, 0, 0);
        for i in 0..graph.edges.len() {
            let mut e = graph.edges[i].clone();
            if !self.keep[root[e.a as usize] as usize] {
                continue;
            }
            let (p, x) = (e.points.clone(), e.pixels.clone());
            graph
                .points
                .copy_within(p.start as usize..p.end as usize, wp);
            graph
                .pixels
                .copy_within(x.start as usize..x.end as usize, wx);
            e.points = wp as u32..(wp + p.len()) as u32;
            e.pixels = wx as u32..(wx + x.len()) as u32;
            (wp, wx) = (wp + p.len(), wx + x.len());
            (e.a, e.b) = (self.remap[e.a as usize], self.remap[e.b as usize]);
            graph.edges[we] = e;
            we += 1;
        }
        graph.edges.truncate(we);
        graph.points.truncate(wp);
        graph.pixels.truncate(wx);
        true
    }
}
