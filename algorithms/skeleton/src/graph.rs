//! The skeleton as a graph: nodes at end points, junctions and isolated
//! points; edges along the pixel chains between them, each with its length
//! and a polyline simplified by Ramer–Douglas–Peucker. A multigraph:
//! self-loops, parallel edges and isolated cycles survive (a ring is one
//! node of kind `Cycle` with a self-loop).
//!
//! Also spur pruning ([`prune`]), which works on the pixels through the
//! graph: an edge from an end point to a junction shorter than the rule is
//! erased, the junction's leftovers are thinned, and the graph is rebuilt,
//! until no spur is left; a junction left with two branches joins them.

use std::ops::Range;

use crate::Scratch;
use crate::thinning::{Divisor, FG, clean_up, code, offsets, radius, unpad};
use crate::topology::OFFSETS;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum NodeKind {
    /// One neighbour on the skeleton.
    End,
    /// Three or more (a cluster of adjacent junction pixels is one node).
    Junction,
    /// No neighbour: a skeleton of one pixel.
    Isolated,
    /// The anchor of a cycle without junction or end (a ring): it carries the
    /// cycle as a self-loop.
    Cycle,
}

impl NodeKind {
    pub fn name(self) -> &'static str {
        match self {
            NodeKind::End => "end",
            NodeKind::Junction => "junction",
            NodeKind::Isolated => "isolated",
            NodeKind::Cycle => "cycle",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Node {
    /// Column and row of the pixel centre (mean over a junction's cluster).
    pub x: f32,
    pub y: f32,
    /// Distance-map radius (largest over a junction's cluster).
    pub radius: f32,
    /// Edge ends at this node (a self-loop counts twice).
    pub degree: u32,
    pub kind: NodeKind,
}

/// A polyline vertex: column, row, radius.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    pub x: f32,
    pub y: f32,
    pub radius: f32,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Edge {
    pub a: u32,
    pub b: u32,
    /// Length of the pixel chain from node to node (steps of 1 and √2).
    pub length: f32,
    /// Its simplified polyline, in [`Graph::points`], from a to b.
    pub points: Range<u32>,
    /// Its interior pixels (image indices), in [`Graph::pixels`], from a to b.
    pub pixels: Range<u32>,
}

/// A skeleton graph. Its vectors are reused from frame to frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Graph {
    pub width: usize,
    pub height: usize,
    pub nodes: Vec<Node>,
    pub edges: Vec<Edge>,
    pub points: Vec<Point>,
    pub pixels: Vec<u32>,
}

impl Graph {
    pub fn edge_points(&self, e: &Edge) -> &[Point] {
        &self.points[e.points.start as usize..e.points.end as usize]
    }
    pub fn edge_pixels(&self, e: &Edge) -> &[u32] {
        &self.pixels[e.pixels.start as usize..e.pixels.end as usize]
    }
    /// The graph of a grid `factor` times coarser, taken to the full
    /// `w × h` grid: coordinates, radii and lengths times `factor`, pixel
    /// indices mapped to the full grid's (coarse pixel (x, y) is full
    /// pixel (x·factor, y·factor)).
    pub fn scale_up(&mut self, factor: usize, w: usize, h: usize) {
        let (f, cw) = (factor as f32, self.width.max(1));
        for n in &mut self.nodes {
            (n.x, n.y, n.radius) = (n.x * f, n.y * f, n.radius * f);
        }
        for p in &mut self.points {
            (p.x, p.y, p.radius) = (p.x * f, p.y * f, p.radius * f);
        }
        for e in &mut self.edges {
            e.length *= f;
        }
        for i in &mut self.pixels {
            let (x, y) = (*i as usize % cw, *i as usize / cw);
            *i = (y * factor * w + x * factor) as u32;
        }
        (self.width, self.height) = (w, h);
    }

    /// Connected components of the graph.
    pub fn components(&self) -> usize {
        let mut parent: Vec<usize> = (0..self.nodes.len()).collect();
        fn find(p: &mut [usize], mut i: usize) -> usize {
            while p[i] != i {
                p[i] = p[p[i]];
                i = p[i];
            }
            i
        }
        let mut n = self.nodes.len();
        for e in &self.edges {
            let (a, b) = (
                find(&mut parent, e.a as usize),
                find(&mut parent, e.b as usize),
            );
            if a != b {
                parent[a] = b;
                n -= 1;
            }
        }
        n
    }
    /// Independent cycles: edges − nodes + components.
    pub fn cycles(&self) -> usize {
        self.edges.len() + self.components() - self.nodes.len()
    }
}

/// Spur pruning rule: an end-to-junction edge is a spur when it is shorter
/// than `min_length` pixels or than `relative` × the radius at its junction.
/// Spurs go in order of reach (length plus the radius at the end), shortest
/// first, and a junction always keeps two branches: where a limb's end and
/// a spur of noise leave the same junction, the spur, which runs out to the
/// outline (end radius about 1), goes first, and the limb, whose end is the
/// centre of its end cap, then joins the branch it continues.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prune {
    pub min_length: f32,
    pub relative: f32,
    /// Ends retracted down their strand out to the outline, so long
    /// as the old end lies within this many px of the new end's disk (0:
    /// none); see `retract_ends`.
    pub end_tolerance: f32,
}

impl Prune {
    pub const NONE: Prune = Prune {
        min_length: 0.0,
        relative: 0.0,
        end_tolerance: 0.0,
    };
    fn is_spur(&self, length: f32, junction_radius: f32) -> bool {
        length < self.min_length.max(self.relative * junction_radius)
    }
}

const NO_NODE: u32 = u32::MAX;
/// `node_of` of a pixel [`build_topology`] has walked, of an edge's chain.
/// (Kept there, not as a bit of `pad`: a word load of a pixel's rows over
/// a byte just stored waits for the store to land, and a chain's next
/// pixel's rows hold the pixel just walked.)
const CHAIN: u32 = u32::MAX - 1;
/// The length of the step to neighbour k: the even bits are N, E, S, W.
const STEP: [f32; 8] = {
    let mut s = [std::f32::consts::SQRT_2; 8];
    let mut k = 0;
    while k < 8 {
        s[k] = 1.0;
        k += 2;
    }
    s
};

/// The rim of a shape: its pixels nearer the background than this (px),
/// as in thinning's ridge test.
const RIM: f32 = 1.5;

/// Retracts every end of `graph` (built from `scratch.pad`) along its
/// edge, over the pixels that are on the rim (`D < 1.5`) or are not ridge
/// points (the next pixel inward climbs by half a pixel a pixel or more,
/// thinning's own test), so long as the old end lies within the new end's
/// disk grown by `tolerance` px. That stretch is a strand thinning left
/// from a limb's axis out to a bump of the outline: its tip is an end
/// point, which thinning keeps, and the distance rises along it about a
/// pixel a pixel. Without this, a ragged outline draws a limb's end out to
/// a random point of its end cap, and the tracker reads the limb as
/// turned. A limb's end on a clean outline is the centre of its end cap, a
/// ridge point off the rim: the medial skeleton of a clean shape keeps
/// every pixel. The shape the disks rebuild loses only pixels within
/// `tolerance` and 1.5 px (the old end's disk) of what it still rebuilds.
/// An edge between two ends keeps at least one pixel, and an end never
/// goes past the last pixel before a junction. Returns whether any pixel
/// went.
fn retract_ends(
    w: usize,
    h: usize,
    dist: &[f32],
    tolerance: f32,
    graph: &Graph,
    scratch: &mut Scratch,
) -> bool {
    if tolerance <= 0.0 {
        return false;
    }
    let pos = |i: u32| ((i as usize % w) as f32, (i as usize / w) as f32);
    let d = |i: u32| radius(dist, w, h, i as usize);
    let apart = |a: (f32, f32), b: (f32, f32)| (a.0 - b.0).hypot(a.1 - b.1);
    let mut any = false;
    for e in &graph.edges {
        if e.a == e.b {
            continue;
        }
        let pixels = &graph.pixels[e.pixels.start as usize..e.pixels.end as usize];
        let ends = [e.a, e.b].map(|n| graph.nodes[n as usize].kind == NodeKind::End);
        for (side, &node) in [e.a, e.b].iter().enumerate() {
            if !ends[side] {
                continue;
            }
            let n = &graph.nodes[node as usize];
            let end = n.y as u32 * w as u32 + n.x as u32;
            // The chain from the end: c0 = the end, then the interior.
            let at = |k: usize| -> u32 {
                match (k, side) {
                    (0, _) => end,
                    (k, 0) => pixels[k - 1],
                    (k, _) => pixels[pixels.len() - k],
                }
            };
            // How far the new end may go: every interior pixel before a
            // junction, half of them between two ends.
            let most = if ends[1 - side] {
                pixels.len().div_ceil(2)
            } else {
                pixels.len()
            };
            // c0..c(keep - 1) go: each on the rim or climbing to the next.
            let mut keep = 0;
            for k in 1..=most {
                let (new, last) = (at(k), at(k - 1));
                if apart(pos(new), pos(end)) > d(new) + tolerance {
                    break;
                }
                if d(last) < RIM || d(new) - d(last) >= 0.5 * apart(pos(new), pos(last)) {
                    keep = k;
                } else {
                    break;
                }
            }
            for k in 0..keep {
                let i = at(k) as usize;
                erase(&mut scratch.pad, &mut scratch.removed, w, (i % w, i / w));
                any = true;
            }
        }
    }
    any
}

/// Removes skeleton pixel (x, y) of a `w`-wide image from the padded
/// buffer, listed in `removed` (`Scratch::removed`) for the next clean-up,
/// which looks only around the pixels removed since the last (see
/// [`clean_up`]).
fn erase(pad: &mut [u8], removed: &mut Vec<u32>, w: usize, (x, y): (usize, usize)) {
    let p = (y + 1) * (w + 2) + x + 1;
    pad[p] &= !FG;
    removed.push(p as u32);
}

/// Builds the graph of the skeleton held in `scratch.pad` (padded, FG bit),
/// its polylines included.
pub(crate) fn build(
    w: usize,
    h: usize,
    dist: &[f32],
    tolerance: f32,
    graph: &mut Graph,
    scratch: &mut Scratch,
) {
    build_topology(w, h, graph, scratch);
    polylines(graph, dist, tolerance, scratch);
}

/// The graph's nodes and edges (their pixels and lengths), without the
/// polylines ([`polylines`]): what pruning needs of every graph but the
/// last.
fn build_topology(w: usize, h: usize, graph: &mut Graph, scratch: &mut Scratch) {
    let pw = w + 2;
    let offs = offsets(pw);
    let by_pw = Divisor::new(pw);
    // The offsets in image indices (a chain's pixels are listed so).
    let ioffs = OFFSETS.map(|(dy, dx)| dy * w as isize + dx);
    graph.width = w;
    graph.height = h;
    graph.nodes.clear();
    graph.edges.clear();
    graph.points.clear();
    graph.pixels.clear();
    let Scratch {
        pad,
        rad,
        node_of,
        stack,
        skel: list,
        chain,
        cluster,
        loops,
        codes,
        ..
    } = scratch;
    loops.clear();
    // Only skeleton pixels are ever looked up (every read is behind a test
    // of FG), so only theirs are reset, and only theirs have a code: each
    // pixel's neighbourhood code, read once here (the passes below ask for
    // most pixels' codes two or three times).
    if node_of.len() < pad.len() {
        node_of.resize(pad.len(), NO_NODE);
    }
    if codes.len() < pad.len() {
        codes.resize(pad.len(), 0);
    }
    for &p in list.iter() {
        node_of[p as usize] = NO_NODE;
        codes[p as usize] = code(pad, p as usize, &offs);
    }
    // Nodes: ends and isolated pixels alone, junction pixels by cluster.
    for &p in list.iter() {
        let p = p as usize;
        if node_of[p] != NO_NODE {
            continue;
        }
        let d = codes[p].count_ones();
        if d == 2 {
            continue;
        }
        let id = graph.nodes.len() as u32;
        let kind = match d {
            0 => NodeKind::Isolated,
            1 => NodeKind::End,
            _ => NodeKind::Junction,
        };
        if kind != NodeKind::Junction {
            // A node of one pixel (most of a noisy mask's).
            node_of[p] = id;
            let (y, x) = by_pw.div_rem(p);
            graph.nodes.push(Node {
                x: (x - 1) as f32,
                y: (y - 1) as f32,
                radius: 0f32.max(rad[p]),
                degree: 0,
                kind,
            });
            continue;
        }
        let (mut sx, mut sy, mut r, mut n) = (0f64, 0f64, 0f32, 0usize);
        stack.clear();
        stack.push(p as u32);
        node_of[p] = id;
        cluster.clear();
        while let Some(q) = stack.pop() {
            let q = q as usize;
            cluster.push(q as u32);
            let (y, x) = by_pw.div_rem(q);
            sx += (x - 1) as f64;
            sy += (y - 1) as f64;
            // (`rad` is the radius on the shape: see `load_padded`.)
            r = r.max(rad[q]);
            n += 1;
            let mut bits = codes[q];
            while bits != 0 {
                let s = q.wrapping_add_signed(offs[bits.trailing_zeros() as usize]);
                bits &= bits - 1;
                if node_of[s] == NO_NODE && codes[s].count_ones() >= 3 {
                    node_of[s] = id;
                    stack.push(s as u32);
                }
            }
        }
        graph.nodes.push(Node {
            x: (sx / n as f64) as f32,
            y: (sy / n as f64) as f32,
            radius: r,
            degree: 0,
            kind,
        });
        // A hole inside a junction cluster (possible from four pixels on) is
        // a cycle of the skeleton: a self-loop of the node.
        if cluster.len() >= 4 {
            for _ in 0..cluster_holes(cluster, id, node_of, pw) {
                chain.clear();
                let at = graph.nodes.len() - 1;
                loops.push(at as u32);
            }
        }
    }
    for &id in loops.iter() {
        chain.clear();
        push_edge(graph, id, id, 0.0, chain);
    }
    // Edges from every node pixel.
    for &p in list.iter() {
        let p = p as usize;
        let a = node_of[p];
        if a >= CHAIN {
            continue;
        }
        let mut bits = codes[p];
        while bits != 0 {
            let k = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            let q = p.wrapping_add_signed(offs[k]);
            let b = node_of[q];
            if b < CHAIN {
                // Two nodes side by side: one edge per pair, from the lower pixel.
                // No pair is met twice: neighbouring junction pixels are
                // one cluster, and an end pixel has one neighbour. (The
                // search of the edges for a duplicate that stood here made
                // the graph quadratic on noisy masks, and never found one.)
                if b != a && p < q {
                    chain.clear();
                    push_edge(graph, a, b, STEP[k], chain);
                }
                continue;
            }
            if b == CHAIN {
                continue;
            }
            // Follow the chain.
            chain.clear();
            // `came`: the step from the pixel before to `cur`.
            let (mut came, mut cur, mut length) = (k, q, STEP[k]);
            let mut at = unpad(p, pw).wrapping_add_signed(ioffs[k]);
            let b = loop {
                node_of[cur] = CHAIN;
                chain.push(at as u32);
                // The first neighbour (in bit order) not walked, unless
                // a node is met: a node ends the chain. The pixel before
                // is the neighbour the other way (bit came + 4: bits go
                // round clockwise), left out by its bit.
                let mut next = None;
                let mut around = codes[cur] & !(1 << ((came + 4) & 7));
                while around != 0 {
                    let k = around.trailing_zeros() as usize;
                    around &= around - 1;
                    let s = cur.wrapping_add_signed(offs[k]);
                    if node_of[s] == CHAIN {
                        continue;
                    }
                    next = Some((s, k));
                    if node_of[s] != NO_NODE {
                        break;
                    }
                }
                match next {
                    Some((s, k)) => {
                        length += STEP[k];
                        if node_of[s] != NO_NODE {
                            break node_of[s];
                        }
                        came = k;
                        cur = s;
                        at = at.wrapping_add_signed(ioffs[k]);
                    }
                    // Cannot happen on a thinned skeleton (a chain pixel has
                    // two neighbours); end the edge here rather than loop.
                    None => break a,
                }
            };
            push_edge(graph, a, b, length, chain);
        }
    }
    // Cycles that met no node: anchor each at its first pixel.
    for &p in list.iter() {
        let p = p as usize;
        if node_of[p] != NO_NODE {
            continue;
        }
        let id = graph.nodes.len() as u32;
        let i = unpad(p, pw);
        node_of[p] = id;
        graph.nodes.push(Node {
            x: (i % w) as f32,
            y: (i / w) as f32,
            radius: rad[p],
            degree: 0,
            kind: NodeKind::Cycle,
        });
        chain.clear();
        let (mut prev, mut cur, mut length) = (p, p, 0.0);
        loop {
            let mut next = None;
            let mut around = codes[cur];
            while around != 0 {
                let k = around.trailing_zeros() as usize;
                around &= around - 1;
                let s = cur.wrapping_add_signed(offs[k]);
                if s != prev && (s == p || node_of[s] == NO_NODE) && !(s == p && cur == p) {
                    next = Some((s, STEP[k]));
                    if s != p {
                        break;
                    }
                }
            }
            let Some((s, st)) = next else { break };
            length += st;
            if s == p {
                break;
            }
            node_of[s] = CHAIN;
            chain.push(unpad(s, pw) as u32);
            prev = cur;
            cur = s;
        }
        push_edge(graph, id, id, length, chain);
    }
    for e in 0..graph.edges.len() {
        let (a, b) = (graph.edges[e].a as usize, graph.edges[e].b as usize);
        graph.nodes[a].degree += 1;
        graph.nodes[b].degree += 1;
    }
}

/// Holes enclosed by a junction cluster (its pixels are those with
/// `node_of == id`, padded indices): the 4-connected background components
/// it encloses. It is one 8-connected component, so holes = 1 − Euler
/// number, and the Euler number counts 2×2 quads (Gray's bit quads): (Q1 −
/// Q3 − 2·QD) / 4, with Q1 the quads holding one cluster pixel, Q3 three,
/// QD two on a diagonal. Only quads holding a cluster pixel count, each
/// once (from its first cluster pixel): the cost is the cluster's size, not
/// its bounding box's (a cluster on a noisy mask can span the frame).
fn cluster_holes(cluster: &[u32], id: u32, node_of: &[u32], pw: usize) -> usize {
    let mut euler4 = 0i64;
    for &p in cluster {
        let p = p as usize;
        // p's 3×3 neighbourhood, row by row (bit 4, p itself, always set;
        // the padding keeps every neighbour inside the buffer): the four
        // quads holding p, counted from it where it is their first pixel.
        let mut n = 1u16 << 4;
        for (k, q) in [
            p - pw - 1,
            p - pw,
            p - pw + 1,
            p - 1,
            p + 1,
            p + pw - 1,
            p + pw,
            p + pw + 1,
        ]
        .into_iter()
        .enumerate()
        {
            n |= ((node_of[q] == id) as u16) << (k + (k >= 4) as usize);
        }
        euler4 += QUADS[n as usize] as i64;
    }
    (1 - euler4 / 4).max(0) as usize
}

/// Per 3×3 neighbourhood of a cluster pixel (bit `3 × row + column`), its
/// part of 4 × the Euler number: over the four 2×2 quads holding it whose
/// first pixel (in raster order) it is, +1 for a quad with one cluster
/// pixel, −1 with three, −2 with two on a diagonal.
static QUADS: [i8; 512] = {
    let mut t = [0i8; 512];
    let mut n = 0;
    while n < 512 {
        // Each quad's corners (raster order) in the neighbourhood, and
        // the corner p is.
        let quads = [
            ([0, 1, 3, 4], 3),
            ([1, 2, 4, 5], 2),
            ([3, 4, 6, 7], 1),
            ([4, 5, 7, 8], 0),
        ];
        let mut sum = 0i8;
        let mut j = 0;
        while j < 4 {
            let (c, at) = quads[j];
            let f = [
                n >> c[0] & 1 == 1,
                n >> c[1] & 1 == 1,
                n >> c[2] & 1 == 1,
                n >> c[3] & 1 == 1,
            ];
            let mut first = true;
            let mut i = 0;
            while i < at {
                first &= !f[i];
                i += 1;
            }
            let count = f[0] as i8 + f[1] as i8 + f[2] as i8 + f[3] as i8;
            if first && f[at] {
                sum += match count {
                    1 => 1,
                    3 => -1,
                    2 if f[0] == f[3] => -2,
                    _ => 0,
                };
            }
            j += 1;
        }
        t[n] = sum;
        n += 1;
    }
    t
};

/// An edge from `a` to `b` over `chain` (image indices), its polyline not
/// yet made.
fn push_edge(graph: &mut Graph, a: u32, b: u32, length: f32, chain: &[u32]) {
    let pix_start = graph.pixels.len() as u32;
    graph.pixels.extend_from_slice(chain);
    graph.edges.push(Edge {
        a,
        b,
        length,
        points: 0..0,
        pixels: pix_start..graph.pixels.len() as u32,
    });
}

/// Every edge's polyline: its end nodes' centres and its pixels between,
/// simplified by Ramer–Douglas–Peucker within `tolerance` px.
fn polylines(graph: &mut Graph, dist: &[f32], tolerance: f32, scratch: &mut Scratch) {
    let Scratch { keep, stack, .. } = scratch;
    let (w, h) = (graph.width, graph.height);
    let by_w = Divisor::new(w.max(1));
    graph.points.clear();
    for e in 0..graph.edges.len() {
        let Edge {
            a, b, ref pixels, ..
        } = graph.edges[e];
        let pts_start = graph.points.len();
        let (na, nb) = (graph.nodes[a as usize], graph.nodes[b as usize]);
        graph.points.push(Point {
            x: na.x,
            y: na.y,
            radius: na.radius,
        });
        for &i in &graph.pixels[pixels.start as usize..pixels.end as usize] {
            let i = i as usize;
            let (y, x) = by_w.div_rem(i);
            graph.points.push(Point {
                x: x as f32,
                y: y as f32,
                radius: radius(dist, w, h, i),
            });
        }
        graph.points.push(Point {
            x: nb.x,
            y: nb.y,
            radius: nb.radius,
        });
        let n = rdp(&mut graph.points, pts_start, tolerance, keep, stack);
        graph.edges[e].points = pts_start as u32..(pts_start + n) as u32;
    }
}

/// Ramer–Douglas–Peucker on `points[start..]` in place: keeps the vertices
/// further than `tolerance` from the chord of their span; returns how many
/// are left (always both ends).
fn rdp(
    points: &mut Vec<Point>,
    start: usize,
    tolerance: f32,
    keep: &mut Vec<bool>,
    stack: &mut Vec<u32>,
) -> usize {
    let n = points.len() - start;
    if n <= 2 {
        return n;
    }
    let pts = &points[start..];
    keep.clear();
    keep.resize(n, false);
    keep[0] = true;
    keep[n - 1] = true;
    stack.clear();
    stack.push(0);
    stack.push((n - 1) as u32);
    while let (Some(j), Some(i)) = (stack.pop(), stack.pop()) {
        let (i, j) = (i as usize, j as usize);
        let (p, q) = (pts[i], pts[j]);
        let (dx, dy) = (q.x - p.x, q.y - p.y);
        let len = (dx * dx + dy * dy).sqrt();
        let mut best = (0.0f32, 0usize);
        for (k, r) in pts.iter().enumerate().take(j).skip(i + 1) {
            let d = if len > 0.0 {
                ((r.x - p.x) * dy - (r.y - p.y) * dx).abs() / len
            } else {
                ((r.x - p.x).powi(2) + (r.y - p.y).powi(2)).sqrt()
            };
            if d > best.0 {
                best = (d, k);
            }
        }
        if best.0 > tolerance {
            keep[best.1] = true;
            stack.extend_from_slice(&[i as u32, best.1 as u32, best.1 as u32, j as u32]);
        }
    }
    let mut out = start;
    for k in 0..n {
        if keep[k] {
            points[out] = points[start + k];
            out += 1;
        }
    }
    points.truncate(out);
    out - start
}

/// Prunes spurs from the skeleton in `scratch.pad`, rebuilding `graph`
/// until none is left. Returns the number of spurs removed.
pub(crate) fn prune(
    w: usize,
    h: usize,
    dist: &[f32],
    rule: Prune,
    tolerance: f32,
    graph: &mut Graph,
    scratch: &mut Scratch,
) -> usize {
    let removed = prune_topology(w, h, dist, rule, graph, scratch);
    // The polylines of the last graph alone.
    polylines(graph, dist, tolerance, scratch);
    removed
}

/// [`prune`] without the polylines.
fn prune_topology(
    w: usize,
    h: usize,
    dist: &[f32],
    rule: Prune,
    graph: &mut Graph,
    scratch: &mut Scratch,
) -> usize {
    let pw = w + 2;
    let offs = offsets(pw);
    let mut removed = 0;
    // Once, from the thinned skeleton's ends: retracted again from the new
    // ends, a cone's axis would go by `end_tolerance` a round.
    // The graph is built again only after pixels went.
    build_topology(w, h, graph, scratch);
    if retract_ends(w, h, dist, rule.end_tolerance, graph, scratch) {
        let pad = &scratch.pad;
        scratch.skel.retain(|&p| pad[p as usize] & FG != 0);
        build_topology(w, h, graph, scratch);
    }
    loop {
        if rule.min_length <= 0.0 && rule.relative <= 0.0 {
            return removed;
        }
        // Spurs, shortest reach first; a junction always keeps two branches.
        scratch.spurs.clear();
        for (k, e) in graph.edges.iter().enumerate() {
            let (na, nb) = (&graph.nodes[e.a as usize], &graph.nodes[e.b as usize]);
            let (end, junction) = match (na.kind, nb.kind) {
                (NodeKind::End, NodeKind::Junction) => (na, nb),
                (NodeKind::Junction, NodeKind::End) => (nb, na),
                _ => continue,
            };
            if rule.is_spur(e.length, junction.radius) {
                scratch.spurs.push((e.length + end.radius, k as u32));
            }
        }
        if scratch.spurs.is_empty() {
            return removed;
        }
        scratch
            .spurs
            .sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let budget = &mut scratch.budget;
        budget.clear();
        budget.extend(graph.nodes.iter().map(|n| n.degree as i64 - 2));
        let mut any = false;
        for &(_, k) in scratch.spurs.iter() {
            let e = &graph.edges[k as usize];
            let (end, junction) = if graph.nodes[e.a as usize].kind == NodeKind::End {
                (e.a, e.b)
            } else {
                (e.b, e.a)
            };
            if budget[junction as usize] <= 0 {
                continue;
            }
            budget[junction as usize] -= 1;
            any = true;
            removed += 1;
            for &i in &graph.pixels[e.pixels.start as usize..e.pixels.end as usize] {
                let i = i as usize;
                erase(&mut scratch.pad, &mut scratch.removed, w, (i % w, i / w));
            }
            let n = graph.nodes[end as usize];
            erase(
                &mut scratch.pad,
                &mut scratch.removed,
                w,
                (n.x as usize, n.y as usize),
            );
        }
        if !any {
            return removed;
        }
        // Only around the pixels removed since the last clean-up.
        clean_up(&offs, scratch, false);
        build_topology(w, h, graph, scratch);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The holes of the 8-connected set `inside` (`w × h`, a frame of
    /// outside pixels around it): its 4-connected components of outside
    /// pixels that do not reach the frame, by flood fill.
    fn holes_by_flood_fill(inside: &[bool], w: usize, h: usize) -> usize {
        let mut seen = inside.to_vec();
        let fill = |start: usize, seen: &mut [bool]| {
            let mut stack = vec![start];
            seen[start] = true;
            while let Some(p) = stack.pop() {
                let (x, y) = (p % w, p / w);
                for (nx, ny) in [
                    (x.wrapping_sub(1), y),
                    (x + 1, y),
                    (x, y.wrapping_sub(1)),
                    (x, y + 1),
                ] {
                    if nx < w && ny < h && !seen[ny * w + nx] {
                        seen[ny * w + nx] = true;
                        stack.push(ny * w + nx);
                    }
                }
            }
        };
        fill(0, &mut seen);
        let mut holes = 0;
        for p in 0..w * h {
            if !seen[p] {
                holes += 1;
                fill(p, &mut seen);
            }
        }
        holes
    }

    proptest! {
        /// `cluster_holes` on random 8-connected clusters (the component
        /// of a random pixel set that holds its first pixel), against a
        /// flood fill. Seen failing with a quad of two diagonal pixels
        /// counted −1 instead of −2, which none of the crate's other
        /// tests saw.
        #[test]
        fn cluster_holes_are_the_enclosed_background(
            w in 3usize..12,
            h in 3usize..12,
            density in 30u32..90,
            cells in proptest::collection::vec(0u32..100, 11 * 11),
        ) {
            // A frame of one pixel around the w × h box.
            let (pw, ph) = (w + 2, h + 2);
            let mut set = vec![false; pw * ph];
            for y in 1..=h {
                for x in 1..=w {
                    set[y * pw + x] = cells[(y - 1) * 11 + x - 1] < density;
                }
            }
            let Some(start) = set.iter().position(|&s| s) else { return Ok(()) };
            // Its 8-connected component from `start`, as `node_of` holds it.
            let id = 7;
            let mut node_of = vec![NO_NODE; pw * ph];
            let mut cluster = vec![start as u32];
            node_of[start] = id;
            let mut i = 0;
            while i < cluster.len() {
                let p = cluster[i] as usize;
                for (dy, dx) in OFFSETS {
                    let q = p.wrapping_add_signed(dy * pw as isize + dx);
                    if set[q] && node_of[q] == NO_NODE {
                        node_of[q] = id;
                        cluster.push(q as u32);
                    }
                }
                i += 1;
            }
            let inside: Vec<bool> = node_of.iter().map(|&n| n == id).collect();
            prop_assert_eq!(
                cluster_holes(&cluster, id, &node_of, pw),
                holes_by_flood_fill(&inside, pw, ph)
            );
        }
    }
}
