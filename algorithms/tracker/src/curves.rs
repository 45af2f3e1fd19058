//! The skeleton's curves for chamfer matching: the nearest point on the
//! graph's polylines to a model point, within a radius, from a grid of
//! the polylines' segments (a query looks only at the cells its radius
//! reaches, so a cluttered frame of thousands of segments costs what its
//! neighbourhood holds). [`nearest_brute`] is the reference it is tested
//! against.

use glam::DVec2;
use skelstream_skeleton::Graph;

/// Grid cell size, px: about the curve gate (12 px), so that a query
/// looks at 2×2 to 3×3 cells.
const CELL: f64 = 16.0;

/// The most cells along a side of the grid.
const MAX_SIDE: usize = 512;

/// The nearest point to `p` on a segment [a, a + d], and its squared
/// distance.
#[inline]
fn on_segment(a: DVec2, d: DVec2, p: DVec2) -> (f64, DVec2) {
    let t = if d.length_squared() > 0.0 {
        ((p - a).dot(d) / d.length_squared()).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let q = a + d * t;
    ((q - p).length_squared(), q)
}

/// The unit normal of the curve at q for a query at p: the direction from
/// q to p, or the segment's normal when p is on it (zero for a one-pixel
/// curve: a point target).
fn normal(p: DVec2, q: DVec2, dist2: f64, d: DVec2) -> DVec2 {
    if dist2 > 1e-12 {
        (p - q) / dist2.sqrt()
    } else if d.length_squared() > 0.0 {
        d.perp().normalize()
    } else {
        DVec2::ZERO
    }
}

/// The nearest point to `p` on the polylines of `g`, and the unit normal
/// of the curve there (the gradient of the distance to the curves at `p`),
/// over every segment: the slow reference of [`CurveIndex::nearest`].
pub fn nearest_brute(g: &Graph, p: DVec2) -> Option<(DVec2, DVec2)> {
    let mut best: Option<(f64, DVec2, DVec2)> = None;
    for e in &g.edges {
        for w in g.edge_points(e).windows(2) {
            let a = DVec2::new(w[0].x as f64, w[0].y as f64);
            let d = DVec2::new(w[1].x as f64, w[1].y as f64) - a;
            let (dist2, q) = on_segment(a, d, p);
            if best.is_none_or(|b| dist2 < b.0) {
                best = Some((dist2, q, d));
            }
        }
    }
    let (dist2, q, d) = best?;
    Some((q, normal(p, q, dist2, d)))
}

/// The segments of a graph's polylines in a grid, rebuilt per frame into
/// reused buffers (no allocation once grown to the largest graph seen).
#[derive(Debug, Default)]
pub struct CurveIndex {
    /// Segments in the order [`nearest_brute`] visits them: start, vector.
    seg: Vec<(DVec2, DVec2)>,
    cell: f64,
    cols: usize,
    rows: usize,
    /// Per cell, its range in `cells` (CSR: `start[c]..start[c + 1]`).
    start: Vec<u32>,
    cells: Vec<u32>,
}

impl CurveIndex {
    pub fn new() -> Self {
        Self::default()
    }

    fn cell_range(&self, lo: DVec2, hi: DVec2) -> (usize, usize, usize, usize) {
        let c = |v: f64, n: usize| ((v / self.cell).floor().max(0.0) as usize).min(n - 1);
        (
            c(lo.x, self.cols),
            c(hi.x, self.cols),
            c(lo.y, self.rows),
            c(hi.y, self.rows),
        )
    }

    /// Indexes the polylines of `g`.
    pub fn build(&mut self, g: &Graph) {
        self.seg.clear();
        for e in &g.edges {
            for w in g.edge_points(e).windows(2) {
                let a = DVec2::new(w[0].x as f64, w[0].y as f64);
                let b = DVec2::new(w[1].x as f64, w[1].y as f64);
                self.seg.push((a, b - a));
            }
        }
        // The grid covers the frame, at most MAX_SIDE cells a side (the
        // cells grow for a huge frame, whatever a message claims). A
        // point outside it falls in a border cell, and so does a query
        // near it: clamping keeps every box that meets another meeting it,
        // so the search stays exact.
        let (w, h) = (g.width.max(1) as f64, g.height.max(1) as f64);
        self.cell = CELL.max(w.max(h) / MAX_SIDE as f64);
        self.cols = ((w / self.cell).ceil() as usize).clamp(1, MAX_SIDE);
        self.rows = ((h / self.cell).ceil() as usize).clamp(1, MAX_SIDE);
        let n = self.cols * self.rows;
        self.start.clear();
        self.start.resize(n + 1, 0);
        // Counting sort of (cell, segment) pairs, each segment in every
        // cell its bounding box touches.
        for i in 0..self.seg.len() {
            let (x0, x1, y0, y1) = self.bbox_cells(i);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    self.start[y * self.cols + x + 1] += 1;
                }
            }
        }
        for c in 0..n {
            self.start[c + 1] += self.start[c];
        }
        self.cells.clear();
        self.cells.resize(self.start[n] as usize, 0);
        for i in 0..self.seg.len() {
            let (x0, x1, y0, y1) = self.bbox_cells(i);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    // `start[c]` is the cell's fill cursor meanwhile.
                    let c = y * self.cols + x;
                    self.cells[self.start[c] as usize] = i as u32;
                    self.start[c] += 1;
                }
            }
        }
        // Cursors back to starts: each advanced by its cell's count.
        for c in (1..=n).rev() {
            self.start[c] = self.start[c - 1];
        }
        self.start[0] = 0;
    }

    fn bbox_cells(&self, i: usize) -> (usize, usize, usize, usize) {
        let (a, d) = self.seg[i];
        self.cell_range(a.min(a + d), a.max(a + d))
    }

    /// [`nearest_brute`] of the indexed graph, when that nearest point is
    /// within `radius` of `p` (`None` otherwise): the same point and normal
    /// (ties go to the first segment in the graph's order, as there).
    pub fn nearest(&self, p: DVec2, radius: f64) -> Option<(DVec2, DVec2)> {
        if self.seg.is_empty() || radius.is_nan() || radius < 0.0 {
            return None;
        }
        let r = DVec2::splat(radius);
        let (x0, x1, y0, y1) = self.cell_range(p - r, p + r);
        let mut best: Option<(f64, u32, DVec2)> = None;
        for y in y0..=y1 {
            for x in x0..=x1 {
                let c = y * self.cols + x;
                for &i in &self.cells[self.start[c] as usize..self.start[c + 1] as usize] {
                    let (a, d) = self.seg[i as usize];
                    let (dist2, q) = on_segment(a, d, p);
                    if best.is_none_or(|(bd, bi, _)| dist2 < bd || (dist2 == bd && i < bi)) {
                        best = Some((dist2, i, q));
                    }
                }
            }
        }
        let (dist2, i, q) = best?;
        (dist2.sqrt() <= radius).then(|| (q, normal(p, q, dist2, self.seg[i as usize].1)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use skelstream_skeleton::{Edge, Node, NodeKind, Point};

    fn rng(s: &mut u64) -> f64 {
        *s ^= *s << 13;
        *s ^= *s >> 7;
        *s ^= *s << 17;
        (*s >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Random polylines (long and short segments, repeated points, some
    /// crossing cell borders) in a frame; every query point and radius.
    fn random_graph(s: &mut u64) -> Graph {
        let (w, h) = (
            40 + (rng(s) * 300.0) as usize,
            40 + (rng(s) * 200.0) as usize,
        );
        let mut g = Graph {
            width: w,
            height: h,
            ..Graph::default()
        };
        for _ in 0..(rng(s) * 12.0) as usize {
            let start = g.points.len() as u32;
            let mut p = (rng(s) * w as f64, rng(s) * h as f64);
            for _ in 0..1 + (rng(s) * 8.0) as usize {
                g.points.push(Point {
                    x: p.0.round() as f32,
                    y: p.1.round() as f32,
                    radius: 1.0,
                });
                let step = if rng(s) < 0.2 { 0.0 } else { 60.0 * rng(s) };
                // Some points off the frame (a hand-made graph): they fall
                // in the border cells.
                p = (
                    (p.0 + step * (rng(s) - 0.5)).clamp(-30.0, w as f64 + 30.0),
                    (p.1 + step * (rng(s) - 0.5)).clamp(-30.0, h as f64 + 30.0),
                );
            }
            let n = g.nodes.len() as u32;
            for _ in 0..2 {
                g.nodes.push(Node {
                    x: 0.0,
                    y: 0.0,
                    radius: 1.0,
                    degree: 1,
                    kind: NodeKind::End,
                });
            }
            if rng(s) < 0.05 {
                // A frame size no grid of 16 px cells could hold: the
                // cells grow.
                g.width = 1 << 20;
            }
            g.edges.push(Edge {
                a: n,
                b: n + 1,
                length: 0.0,
                points: start..g.points.len() as u32,
                pixels: 0..0,
            });
        }
        g
    }

    /// The index finds what the brute force finds, within the radius, for
    /// random graphs and queries (inside and outside the frame); reused
    /// from graph to graph. Seen failing with a query looking at its own
    /// cell only ("seed 0, query 8": a nearer segment in the next cell
    /// missed) and with the fill cursors not moved back to their starts
    /// ("seed 0, query 27": nothing found). Points off the frame, and a
    /// frame a million pixels wide, are found the same.
    #[test]
    fn the_index_finds_what_every_segment_finds() {
        let mut s = 0x9e3779b97f4a7c15u64;
        let mut index = CurveIndex::new();
        for seed in 0..300 {
            let g = random_graph(&mut s);
            index.build(&g);
            for k in 0..40 {
                let p = DVec2::new(
                    rng(&mut s) * (g.width as f64 + 40.0) - 20.0,
                    rng(&mut s) * (g.height as f64 + 40.0) - 20.0,
                );
                let radius = [0.0, 3.0, 12.0, 40.0, 500.0][k % 5];
                let want = nearest_brute(&g, p).filter(|(q, _)| (*q - p).length() <= radius);
                assert_eq!(
                    index.nearest(p, radius),
                    want,
                    "seed {seed}, query {k}: {p} r {radius}"
                );
            }
        }
    }
}
