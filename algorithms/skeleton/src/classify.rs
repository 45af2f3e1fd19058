//! Shape categories from Reeb graphs: a descriptor, a distance between two
//! descriptors, and a nearest-neighbour classifier.
//!
//! The descriptor of a shape is taken from its Reeb graph simplified at a
//! scale relative to the shape (leaf arcs under 5 % of its height or 1 % of
//! its area collapsed), so that it describes structure, not noise:
//! - the counts of births, deaths, merges, splits, holes and components;
//! - the largest arcs' shares of the area and of the height, in decreasing
//!   order of area (`ARCS` of them, zero-padded);
//! - the heights of the merge and split nodes relative to the shape's
//!   (first `EVENTS` of each, top to bottom, padded with −1);
//! - the slice profile: the shape's mean width in `BANDS` horizontal bands
//!   of equal height, relative to the widest (a T and an L have the same
//!   graph, one arc from birth to death, but not the same profile).
//!
//! The distance is the L1 distance of the counts plus `SHAPE_WEIGHT` times
//! the L1 distance of the rest: a different structure costs at least 1, a
//! different proportion less.

use crate::SkeletonError;
use crate::reeb::{ReebGraph, ReebKind, reeb_graph};

/// Arcs described by their shares.
pub const ARCS: usize = 6;
/// Merge and split heights described, each.
pub const EVENTS: usize = 4;
/// Horizontal bands of the slice profile.
pub const BANDS: usize = 8;
/// Weight of the proportions against the counts.
pub const SHAPE_WEIGHT: f64 = 2.0;

#[derive(Clone, Debug, PartialEq)]
pub struct Descriptor {
    /// births, deaths, merges, splits, holes, components
    pub counts: [f64; 6],
    /// area share and height share of the largest arcs, then the relative
    /// heights of merges and of splits
    pub shape: Vec<f64>,
}

/// The descriptor of the shape `px` (nonzero = foreground).
pub fn describe(px: &[u8], width: usize, height: usize) -> Result<Descriptor, SkeletonError> {
    let mut g = reeb_graph(px, width, height)?;
    let (top, bottom) = match (
        g.nodes.iter().map(|n| n.row).min(),
        g.nodes.iter().map(|n| n.row).max(),
    ) {
        (Some(t), Some(b)) => (t, b),
        _ => (0, 0),
    };
    let span = (bottom - top + 1) as f64;
    let area = px.iter().filter(|&&p| p != 0).count().max(1) as f64;
    g.simplify((0.05 * span).ceil() as usize, (0.01 * area).ceil() as usize);
    let mut d = descriptor_of(&g, top, span, area);
    // Slice profile: mean width per band, relative to the widest band.
    let mut bands = [0f64; BANDS];
    let mut rows = [0f64; BANDS];
    for y in top..=bottom.min(height.saturating_sub(1)) {
        let b = (((y - top) as f64 / span) * BANDS as f64) as usize;
        bands[b.min(BANDS - 1)] += px[y * width..(y + 1) * width]
            .iter()
            .filter(|&&p| p != 0)
            .count() as f64;
        rows[b.min(BANDS - 1)] += 1.0;
    }
    let widths: Vec<f64> = bands
        .iter()
        .zip(&rows)
        .map(|(s, n)| if *n > 0.0 { s / n } else { 0.0 })
        .collect();
    let widest = widths.iter().copied().fold(0.0, f64::max);
    d.shape.extend(
        widths
            .iter()
            .map(|v| if widest > 0.0 { v / widest } else { 0.0 }),
    );
    Ok(d)
}

fn descriptor_of(g: &ReebGraph, top: usize, span: f64, area: f64) -> Descriptor {
    let count = |k| g.nodes.iter().filter(|n| n.kind == k).count() as f64;
    let counts = [
        count(ReebKind::Birth),
        count(ReebKind::Death),
        count(ReebKind::Merge),
        count(ReebKind::Split),
        g.holes as f64,
        g.components as f64,
    ];
    let mut arcs: Vec<(f64, f64)> = g
        .arcs
        .iter()
        .map(|a| (a.area as f64 / area, a.rows as f64 / span))
        .collect();
    arcs.sort_by(|a, b| b.0.total_cmp(&a.0).then(b.1.total_cmp(&a.1)));
    let mut shape = Vec::with_capacity(2 * ARCS + 2 * EVENTS + BANDS);
    for k in 0..ARCS {
        let (a, r) = arcs.get(k).copied().unwrap_or((0.0, 0.0));
        shape.push(a);
        shape.push(r);
    }
    for kind in [ReebKind::Merge, ReebKind::Split] {
        let mut rows: Vec<f64> = g
            .nodes
            .iter()
            .filter(|n| n.kind == kind)
            .map(|n| (n.row - top) as f64 / span)
            .collect();
        rows.sort_by(f64::total_cmp);
        for k in 0..EVENTS {
            shape.push(rows.get(k).copied().unwrap_or(-1.0));
        }
    }
    Descriptor { counts, shape }
}

/// The distance between two descriptors.
pub fn distance(a: &Descriptor, b: &Descriptor) -> f64 {
    let counts: f64 = a
        .counts
        .iter()
        .zip(&b.counts)
        .map(|(x, y)| (x - y).abs())
        .sum();
    let shape: f64 = a
        .shape
        .iter()
        .zip(&b.shape)
        .map(|(x, y)| (x - y).abs())
        .sum();
    counts + SHAPE_WEIGHT * shape
}

/// A nearest-neighbour classifier over labelled descriptors.
#[derive(Clone, Debug, Default)]
pub struct NearestNeighbour {
    examples: Vec<(usize, Descriptor)>,
}

impl NearestNeighbour {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn add(&mut self, label: usize, d: Descriptor) {
        self.examples.push((label, d));
    }
    pub fn len(&self) -> usize {
        self.examples.len()
    }
    pub fn is_empty(&self) -> bool {
        self.examples.is_empty()
    }
    /// The label of the nearest example (the first on ties), and its distance.
    pub fn classify(&self, d: &Descriptor) -> Option<(usize, f64)> {
        self.examples
            .iter()
            .map(|(l, e)| (*l, distance(d, e)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }
}
