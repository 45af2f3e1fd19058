//! The model's scale from the stream: a real subject's size in the image
//! is unknown, a preset's link lengths are pixels.
//!
//! The skeleton of a body whose limbs are apart is, to within a few
//! pixels at each tip, the union of its links: the total length of the
//! skeleton graph's curves over the model's [`Model::length`] estimates
//! the scale. [`Calibrator`] takes the median of that ratio over the first
//! frames (robust to a frame with limbs together, a spur, a missing limb),
//! then refines it slowly from the frames the tracker tracked, a median
//! over a window of them, a fraction of the way each time.

use skelstream_model::Model;
use skelstream_skeleton::Graph;

/// The total length of a graph's curves (their simplified polylines).
pub fn graph_length(graph: &Graph) -> f64 {
    graph
        .edges
        .iter()
        .map(|e| {
            graph
                .edge_points(e)
                .windows(2)
                .map(|p| (((p[1].x - p[0].x).powi(2) + (p[1].y - p[0].y).powi(2)) as f64).sqrt())
                .sum::<f64>()
        })
        .sum()
}

/// Frames the first estimate takes, tracked frames between refinements,
/// the window of a refinement, and the fraction of the way it moves.
pub const FIRST_FRAMES: usize = 10;
pub const REFINE_EVERY: usize = 30;
const WINDOW: usize = 60;
const RATE: f64 = 0.25;
/// A refinement smaller than this (relative) is not applied.
const DEADBAND: f64 = 0.01;
/// The scales the estimate is kept within.
pub const RANGE: (f64, f64) = (0.2, 5.0);

/// What a frame did to the estimate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Step {
    /// Still gathering the first frames: no scale yet.
    Gathering,
    /// The scale is this, and changed with this frame.
    Changed(f64),
    /// The scale is this, unchanged.
    Kept(f64),
}

pub struct Calibrator {
    model_length: f64,
    ratios: Vec<f64>,
    scratch: Vec<f64>,
    /// Next slot of the refinement window (a ring, once full).
    next: usize,
    since: usize,
    scale: Option<f64>,
}

impl Calibrator {
    pub fn new(nominal: &Model) -> Self {
        Calibrator {
            model_length: nominal.length(),
            ratios: Vec::with_capacity(WINDOW),
            scratch: Vec::with_capacity(WINDOW),
            next: 0,
            since: 0,
            scale: None,
        }
    }

    pub fn scale(&self) -> Option<f64> {
        self.scale
    }

    fn median(&mut self) -> f64 {
        self.scratch.clear();
        self.scratch.extend_from_slice(&self.ratios);
        let mid = self.scratch.len() / 2;
        *self.scratch.select_nth_unstable_by(mid, f64::total_cmp).1
    }

    /// One frame's skeleton; `tracked`: whether the tracker tracked the
    /// frame before (refinements learn from those only). Allocates
    /// nothing.
    pub fn observe(&mut self, graph: &Graph, tracked: bool) -> Step {
        let ratio = graph_length(graph) / self.model_length;
        let usable = ratio.is_finite() && ratio >= RANGE.0 && ratio <= RANGE.1;
        match self.scale {
            None => {
                if usable {
                    self.ratios.push(ratio);
                }
                if self.ratios.len() < FIRST_FRAMES {
                    return Step::Gathering;
                }
                let s = self.median();
                self.scale = Some(s);
                self.ratios.clear();
                Step::Changed(s)
            }
            Some(s) => {
                if !(usable && tracked) {
                    return Step::Kept(s);
                }
                if self.ratios.len() < WINDOW {
                    self.ratios.push(ratio);
                } else {
                    self.ratios[self.next] = ratio;
                    self.next = (self.next + 1) % WINDOW;
                }
                self.since += 1;
                if self.since < REFINE_EVERY {
                    return Step::Kept(s);
                }
                self.since = 0;
                let target = self.median();
                let next = (s + RATE * (target - s)).clamp(RANGE.0, RANGE.1);
                if ((next - s) / s).abs() < DEADBAND {
                    return Step::Kept(s);
                }
                self.scale = Some(next);
                Step::Changed(next)
            }
        }
    }
}
