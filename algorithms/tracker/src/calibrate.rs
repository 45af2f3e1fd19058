//! The model's scale from the stream: a real subject's size in the image
//! is unknown, a preset's link lengths are pixels.
//!
//! The skeleton of a chain whose limbs are apart is, to within a few
//! pixels at each tip, the union of its links: the total length of the
//! skeleton graph's curves over the model's [`Model::length`] estimates
//! the scale. A body is not a chain: the stick figure's shoulder links lie
//! inside its torso and its junctions shortcut the links that meet there,
//! so its skeleton is 5 % shorter than its links. A [`Figure`]
//! measures what the model's own figure gives instead (drawn through the
//! same EDT and skeleton at the initial pose, then at each pose tracked),
//! and the ratio is taken against that, on the frames whose skeleton shows
//! every limb apart (as many ends as the figure's). [`Calibrator`] takes the median of the ratio over the
//! first frames (robust to a frame with limbs together, a spur, a missing
//! limb; meanwhile each frame is fitted at the median of those so far,
//! provisional), then refines it slowly from the frames the tracker
//! tracked, a median over a window of them, a fraction of the way each
//! time.

use skelstream_distmap::{Mask, Method, Spacing, distance_map};
use skelstream_model::Model;
use skelstream_model::kinematics::{Frame, Point, forward, point};
use skelstream_skeleton::{Graph, Params};
use skelstream_source::synthetic::render;

/// The model's own figure, drawn at its nominal size and skeletonized
/// through the exact EDT and [`skelstream_skeleton::skeletonize`], in a
/// frame of its own around it (its buffers made once, for the largest
/// pose: measuring allocates nothing).
pub struct Figure {
    model: Model,
    radii: Vec<f64>,
    params: Params,
    frames: Vec<Frame>,
    mask: Vec<u8>,
    dist: Vec<f32>,
    out: Vec<u8>,
    graph: Graph,
    ds: skelstream_distmap::Scratch,
    sk: skelstream_skeleton::Scratch,
    pad: f64,
    side: usize,
}

impl Figure {
    /// The figure of `nominal` with limbs of `radius` px, skeletonized
    /// with `params`.
    pub fn new(nominal: &Model, radius: f64, params: &Params) -> Self {
        let pad = radius.max(1.0) + 8.0;
        // Any pose lies within the model's reach of its base.
        let side = ((2.0 * (nominal.length() + pad)).ceil() as usize).clamp(16, 4096);
        Figure {
            model: nominal.clone(),
            radii: vec![radius; nominal.dof()],
            params: *params,
            frames: vec![Frame::default(); nominal.dof()],
            mask: vec![0; side * side],
            dist: vec![0.0; side * side],
            out: vec![0; side * side],
            graph: Graph::default(),
            ds: skelstream_distmap::Scratch::new(),
            sk: skelstream_skeleton::Scratch::new(),
            pad,
            side,
        }
    }

    /// The total length of the figure's skeleton curves at pose `q`, and
    /// its end points; None when the figure does not fit or gives no
    /// skeleton.
    pub fn measure(&mut self, q: &[f64]) -> Option<(f64, usize)> {
        let m = &mut self.model;
        forward(m, q, &mut self.frames);
        let (mut lo, mut hi) = (m.base_position, m.base_position);
        for f in &self.frames {
            (lo, hi) = (lo.min(f.origin), hi.max(f.origin));
        }
        for e in 0..m.effectors.len() {
            let p = point(m, &self.frames, Point::Effector(e)).0;
            (lo, hi) = (lo.min(p), hi.max(p));
        }
        let size = (hi - lo) + 2.0 * self.pad;
        let (w, h) = (size.x.ceil() as usize, size.y.ceil() as usize);
        if !(size.x.is_finite() && size.y.is_finite()) || w > self.side || h > self.side {
            return None;
        }
        // The figure moved into its frame, and back.
        let shift = glam::DVec2::splat(self.pad) - lo;
        m.base_position += shift;
        render(
            m,
            q,
            &self.radii,
            &mut self.frames,
            &mut self.mask[..w * h],
            w,
            h,
        );
        m.base_position -= shift;
        let mk = Mask::packed(&self.mask[..w * h], w, h).ok()?;
        let dist = &mut self.dist[..w * h];
        distance_map(Method::Edt, &mk, Spacing::UNIT, dist, &mut self.ds).ok()?;
        let out = &mut self.out[..w * h];
        skelstream_skeleton::skeletonize(
            &mk,
            dist,
            &self.params,
            out,
            &mut self.graph,
            &mut self.sk,
        )
        .ok()?;
        let length = graph_length(&self.graph);
        (length.is_finite() && length > 0.0).then(|| (length, end_count(&self.graph)))
    }
}

fn end_count(graph: &Graph) -> usize {
    graph
        .nodes
        .iter()
        .filter(|n| n.kind == skelstream_skeleton::NodeKind::End)
        .count()
}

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
    /// No frame measured yet: no scale.
    Gathering,
    /// The scale is this, and changed with this frame (while the first
    /// frames are gathered, [`Calibrator::settled`] false, the median of
    /// those so far: provisional).
    Changed(f64),
    /// The scale is this, unchanged.
    Kept(f64),
}

pub struct Calibrator {
    model_length: f64,
    /// The model's own figure: the reference of each frame, at the pose
    /// tracked; only frames whose skeleton has its ends are measured.
    figure: Option<(Figure, usize)>,
    ratios: Vec<f64>,
    scratch: Vec<f64>,
    /// Next slot of the refinement window (a ring, once full).
    next: usize,
    since: usize,
    scale: Option<f64>,
    /// The first estimate is made (its frames gathered).
    settled: bool,
}

impl Calibrator {
    /// A calibrator against the model's own link lengths (a chain's
    /// skeleton is its links).
    pub fn new(nominal: &Model) -> Self {
        Calibrator {
            model_length: nominal.length(),
            figure: None,
            ratios: Vec::with_capacity(WINDOW),
            scratch: Vec::with_capacity(WINDOW),
            next: 0,
            since: 0,
            scale: None,
            settled: false,
        }
    }

    /// A calibrator against the model's own figure ([`Figure`]): the first
    /// estimate against its skeleton at the initial pose, each refinement
    /// against its skeleton at the pose tracked; only frames whose
    /// skeleton has the figure's ends (every limb apart) count. A chain
    /// (a figure of two ends, whose skeleton is its links: there the
    /// links' fixed total is the steadier reference, measured) and a model
    /// whose figure gives no skeleton get [`Calibrator::new`].
    pub fn with_figure(nominal: &Model, mut figure: Figure) -> Self {
        let initial = nominal.initial();
        match figure.measure(&initial) {
            Some((length, ends)) if ends > 2 => Calibrator {
                model_length: length,
                figure: Some((figure, ends)),
                ..Self::new(nominal)
            },
            _ => Self::new(nominal),
        }
    }

    /// The scale: provisional until [`Calibrator::settled`].
    pub fn scale(&self) -> Option<f64> {
        self.scale
    }

    /// Whether the first estimate is made: the first frames
    /// ([`FIRST_FRAMES`] of them measured) are gathered.
    pub fn settled(&self) -> bool {
        self.settled
    }

    fn median(&mut self) -> f64 {
        self.scratch.clear();
        self.scratch.extend_from_slice(&self.ratios);
        let mid = self.scratch.len() / 2;
        *self.scratch.select_nth_unstable_by(mid, f64::total_cmp).1
    }

    /// One frame's skeleton; `tracked`: the pose of the frame before, if
    /// the tracker tracked it (refinements learn from those only; with a
    /// [`Figure`], against the figure at that pose). Allocates nothing.
    pub fn observe(&mut self, graph: &Graph, tracked: Option<&[f64]>) -> Step {
        let mut reference = Some(self.model_length);
        if let Some((figure, ends)) = &mut self.figure {
            if end_count(graph) != *ends {
                reference = None;
            } else if let (true, Some(q)) = (self.settled, tracked) {
                reference = figure.measure(q).map(|(l, _)| l);
            }
        }
        let ratio = reference.map_or(f64::NAN, |r| graph_length(graph) / r);
        let usable = ratio.is_finite() && ratio >= RANGE.0 && ratio <= RANGE.1;
        let tracked = tracked.is_some();
        if !self.settled {
            // The median of the frames so far, provisional: the poses
            // of the first frames are fitted at it rather than not
            // at all (they were lost, and the fit after them started
            // from the initial pose, far from the subject's).
            if usable {
                self.ratios.push(ratio);
            }
            if self.ratios.is_empty() {
                return Step::Gathering;
            }
            let s = self.median();
            if self.ratios.len() >= FIRST_FRAMES {
                self.settled = true;
                self.ratios.clear();
            }
            if self.scale == Some(s) {
                return Step::Kept(s);
            }
            self.scale = Some(s);
            return Step::Changed(s);
        }
        // Settled: the scale was set with the frames gathered.
        match self.scale {
            None => Step::Gathering,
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
