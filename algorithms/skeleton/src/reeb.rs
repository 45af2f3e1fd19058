//! The Reeb graph of a shape under the height function (horizontal
//! slices).
//!
//! Each row's foreground runs are linked to the runs of the next row that
//! they touch under 8-connectivity. A run with no run above starts a
//! component (`Birth`), with two or more above joins them (`Merge`); with no
//! run below it ends one (`Death`), with two or more below it splits
//! (`Split`). A run can be both a top event and a bottom event (a one-row
//! component is a birth and a death): it then gives two nodes joined by an
//! arc of its own. Arcs run between nodes through the regular runs (one run
//! above, one below); `rows` is the row span of an arc and `area` the pixels
//! of its regular runs. Invariant: `arcs − nodes + components = holes`.

use crate::SkeletonError;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ReebKind {
    Birth,
    Death,
    Merge,
    Split,
}

impl ReebKind {
    pub fn name(self) -> &'static str {
        match self {
            ReebKind::Birth => "birth",
            ReebKind::Death => "death",
            ReebKind::Merge => "merge",
            ReebKind::Split => "split",
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReebNode {
    pub kind: ReebKind,
    pub row: usize,
    /// The run's columns, inclusive.
    pub col_min: usize,
    pub col_max: usize,
}

/// An arc from node `a` (above) to node `b` (below).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReebArc {
    pub a: usize,
    pub b: usize,
    pub rows: usize,
    pub area: usize,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReebGraph {
    pub nodes: Vec<ReebNode>,
    pub arcs: Vec<ReebArc>,
    pub components: usize,
    pub holes: usize,
}

#[derive(Clone, Copy)]
struct Run {
    row: usize,
    a: usize,
    b: usize, // exclusive
}

const NONE: usize = usize::MAX;

/// The Reeb graph of `px` (nonzero = foreground), `width × height`.
pub fn reeb_graph(px: &[u8], width: usize, height: usize) -> Result<ReebGraph, SkeletonError> {
    crate::check_len("mask", width, height, px.len())?;
    let mut runs = Vec::new();
    let mut row_start = vec![0usize; height + 1];
    for y in 0..height {
        row_start[y] = runs.len();
        let row = &px[y * width..(y + 1) * width];
        let mut x = 0;
        while x < width {
            if row[x] == 0 {
                x += 1;
                continue;
            }
            let a = x;
            while x < width && row[x] != 0 {
                x += 1;
            }
            runs.push(Run { row: y, a, b: x });
        }
    }
    row_start[height] = runs.len();
    // Links between consecutive rows (8-connectivity: [a1, b1) and [a2, b2)
    // touch when a1 <= b2 and a2 <= b1), in order.
    let n = runs.len();
    let (mut up, mut down_start, mut down) = (vec![0usize; n], vec![0usize; n + 1], Vec::new());
    for y in 0..height {
        for r in row_start[y]..row_start[y + 1] {
            down_start[r] = down.len();
            if y + 1 < height {
                for c in row_start[y + 1]..row_start[y + 2] {
                    if runs[r].a <= runs[c].b && runs[c].a <= runs[r].b {
                        down.push(c);
                        up[c] += 1;
                    }
                }
            }
        }
    }
    down_start[n] = down.len();
    let children = |r: usize| &down[down_start[r]..down_start[r + 1]];
    let mut g = ReebGraph::default();
    let (mut top, mut bottom) = (vec![NONE; n], vec![NONE; n]);
    for (r, run) in runs.iter().enumerate() {
        let node = |kind| ReebNode {
            kind,
            row: run.row,
            col_min: run.a,
            col_max: run.b - 1,
        };
        if up[r] != 1 {
            top[r] = g.nodes.len();
            g.nodes.push(node(if up[r] == 0 {
                ReebKind::Birth
            } else {
                ReebKind::Merge
            }));
        }
        let nd = children(r).len();
        if nd != 1 {
            bottom[r] = g.nodes.len();
            g.nodes.push(node(if nd == 0 {
                ReebKind::Death
            } else {
                ReebKind::Split
            }));
        }
        if top[r] != NONE && bottom[r] != NONE {
            g.arcs.push(ReebArc {
                a: top[r],
                b: bottom[r],
                rows: 0,
                area: 0,
            });
        }
    }
    for r in 0..n {
        let from = if bottom[r] != NONE { bottom[r] } else { top[r] };
        if from == NONE {
            continue;
        }
        for &c in children(r) {
            let (mut cur, mut area) = (c, 0);
            while top[cur] == NONE && bottom[cur] == NONE {
                area += runs[cur].b - runs[cur].a;
                cur = children(cur)[0];
            }
            let to = if top[cur] != NONE {
                top[cur]
            } else {
                bottom[cur]
            };
            g.arcs.push(ReebArc {
                a: from,
                b: to,
                rows: runs[cur].row - runs[r].row,
                area,
            });
        }
    }
    let (components, holes) = crate::topology::components_and_holes(px, width, height);
    g.components = components;
    g.holes = holes;
    Ok(g)
}

impl ReebGraph {
    /// Arcs − nodes + components: the number of independent cycles.
    pub fn cycles(&self) -> isize {
        self.arcs.len() as isize - self.nodes.len() as isize + self.components as isize
    }

    /// Collapses the leaf arcs (to a birth or death node of degree one) that
    /// span fewer than `min_rows` rows or hold fewer than `min_area` pixels,
    /// removing their leaf, then joins the arcs of any node left regular
    /// (one arc above, one below), until nothing changes. Cycles (holes) are
    /// never collapsed, so the invariant still holds.
    pub fn simplify(&mut self, min_rows: usize, min_area: usize) {
        loop {
            let deg =
                |g: &ReebGraph, v: usize| g.arcs.iter().filter(|e| e.a == v || e.b == v).count();
            let leaf = self.arcs.iter().position(|e| {
                let small = e.rows < min_rows || e.area < min_area;
                small
                    && ((self.nodes[e.a].kind == ReebKind::Birth
                        && deg(self, e.a) == 1
                        && deg(self, e.b) > 1)
                        || (self.nodes[e.b].kind == ReebKind::Death
                            && deg(self, e.b) == 1
                            && deg(self, e.a) > 1))
            });
            let Some(k) = leaf else { break };
            let e = self.arcs.remove(k);
            let gone = if self.nodes[e.a].kind == ReebKind::Birth && deg(self, e.a) == 0 {
                e.a
            } else {
                e.b
            };
            self.remove_node(gone);
            // Nodes left with one arc above and one below are regular now.
            while let Some(v) = (0..self.nodes.len()).find(|&v| {
                let above = self.arcs.iter().filter(|e| e.b == v).count();
                let below = self.arcs.iter().filter(|e| e.a == v).count();
                above == 1 && below == 1 && !self.arcs.iter().any(|e| e.a == v && e.b == v)
            }) {
                let i = self.arcs.iter().position(|e| e.b == v).unwrap();
                let j = self.arcs.iter().position(|e| e.a == v).unwrap();
                let (x, y) = (self.arcs[i], self.arcs[j]);
                let n = self.nodes[v];
                let joined = ReebArc {
                    a: x.a,
                    b: y.b,
                    rows: x.rows + y.rows,
                    area: x.area + y.area + (n.col_max + 1 - n.col_min),
                };
                let (hi, lo) = (i.max(j), i.min(j));
                self.arcs.remove(hi);
                self.arcs.remove(lo);
                self.arcs.push(joined);
                self.remove_node(v);
            }
        }
    }

    fn remove_node(&mut self, v: usize) {
        self.nodes.remove(v);
        for e in &mut self.arcs {
            if e.a > v {
                e.a -= 1;
            }
            if e.b > v {
                e.b -= 1;
            }
        }
    }
}
