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
//! same EDT and skeleton at the initial pose), and the ratio is taken
//! against that, on the frames whose skeleton shows every limb apart (as
//! many ends as the figure's). [`Calibrator`] takes the median of the
//! ratio over the first frames (robust to a frame with limbs together, a
//! spur, a missing limb; meanwhile each frame is fitted at the median of
//! those so far, provisional). Then the fit refines it
//! ([`Calibrator::refine`]): where the silhouette's ends are ragged the
//! skeleton is longer than the figure (2 % over a photograph), and a
//! model 2 % too large costs the fit as much as a wrong branch.

use skelstream_distmap::{Mask, Method, Spacing, distance_map};
use skelstream_model::Model;
use skelstream_model::kinematics::{Frame, Point, forward, point};
use skelstream_skeleton::{Graph, Params};
use skelstream_source::synthetic::render;

use crate::track::Tracker;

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

/// Frames the first estimate takes; tracked frames between refinements
/// (each the median of as many probes).
pub const FIRST_FRAMES: usize = 10;
pub const REFINE_EVERY: usize = 10;
/// The probe's step: the fit's objective at the scale times 1 ± this.
const PROBE: f64 = 0.01;
/// A refinement smaller than this (relative) is not applied.
const DEADBAND: f64 = 0.001;
/// How far a refinement goes, in units of the probes' median: with the
/// pose held it says a third to a half of the way (the pose takes up the
/// rest), so twice that.
const GAIN: f64 = 2.0;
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
    /// The ends of the model's own figure, when it is the reference: only
    /// frames whose skeleton has as many are measured.
    ends: Option<usize>,
    /// The first frames' ratios, then the refinement's probes.
    ratios: Vec<f64>,
    scratch: Vec<f64>,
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
            ends: None,
            ratios: Vec::with_capacity(FIRST_FRAMES.max(REFINE_EVERY)),
            scratch: Vec::with_capacity(FIRST_FRAMES.max(REFINE_EVERY)),
            scale: None,
            settled: false,
        }
    }

    /// A calibrator against the model's own figure ([`Figure`]): the first
    /// estimate against its skeleton at the initial pose; only frames
    /// whose skeleton has the figure's ends (every limb apart) count. A chain
    /// (a figure of two ends, whose skeleton is its links: there the
    /// links' fixed total is the steadier reference, measured) and a model
    /// whose figure gives no skeleton get [`Calibrator::new`].
    pub fn with_figure(nominal: &Model, mut figure: Figure) -> Self {
        let initial = nominal.initial();
        match figure.measure(&initial) {
            Some((length, ends)) if ends > 2 => Calibrator {
                model_length: length,
                ends: Some(ends),
                ..Self::new(nominal)
            },
            _ => Self::new(nominal),
        }
    }

    /// A calibrator whose first estimate is given (a size known roughly):
    /// settled at `scale`, only the fit's refinement runs. The caller
    /// rescales the tracker to it.
    pub fn starting_at(nominal: &Model, scale: f64) -> Self {
        Calibrator {
            scale: Some(scale.clamp(RANGE.0, RANGE.1)),
            settled: true,
            ..Self::new(nominal)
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

    /// One frame's skeleton, before its fit: until [`Calibrator::settled`],
    /// the provisional estimate (the median of the ratios so far; each
    /// frame is fitted at it rather than not at all). Then the scale is
    /// kept: [`Calibrator::refine`] moves it. Allocates nothing.
    pub fn observe(&mut self, graph: &Graph) -> Step {
        if self.settled {
            return self.scale.map_or(Step::Gathering, Step::Kept);
        }
        let reference = match self.ends {
            Some(ends) if end_count(graph) != ends => None,
            _ => Some(self.model_length),
        };
        let ratio = reference.map_or(f64::NAN, |r| graph_length(graph) / r);
        if ratio.is_finite() && ratio >= RANGE.0 && ratio <= RANGE.1 {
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
        Step::Changed(s)
    }

    /// After a frame's fit, once settled: the refinement. The skeleton's
    /// length is biased where the silhouette's ends are ragged (its ends
    /// reach into them: 2 % long over a photograph), the fit is not: with
    /// the pose held, the fit's objective at the scale times 1 ± 1 %
    /// ([`Tracker::objective_at_scales`]) gives, through a parabola, the
    /// scale it would rather have. Every [`REFINE_EVERY`] tracked frames
    /// the scale moves twice as far as the median of theirs says (with the
    /// pose held, it says a third to a half of the way: the pose takes
    /// up the rest); with the pose then fitted again, a descent over pose
    /// and scale in turn, to the scale at which the fit is best (measured:
    /// from 2–3 % off, within 0.5 % in 30–90 frames; it then wanders by
    /// 0.2–0.5 % about it). A change under 0.1 % is not applied. The
    /// caller rescales the tracker on [`Step::Changed`]. Allocates
    /// nothing.
    pub fn refine(&mut self, tracker: &mut Tracker, nominal: &Model) -> Step {
        let Some(s) = self.scale else {
            return Step::Gathering;
        };
        if !self.settled || !tracker.result.tracked {
            return Step::Kept(s);
        }
        let mut o = [0.0; 3];
        tracker.objective_at_scales(nominal, &[s * (1.0 - PROBE), s, s * (1.0 + PROBE)], &mut o);
        let curvature = o[0] - 2.0 * o[1] + o[2];
        if curvature.is_nan() || curvature <= 0.0 {
            return Step::Kept(s);
        }
        // The vertex, within the probes' reach.
        let step = (PROBE * (o[0] - o[2]) / (2.0 * curvature)).clamp(-2.0 * PROBE, 2.0 * PROBE);
        self.ratios.push(1.0 + step);
        if self.ratios.len() < REFINE_EVERY {
            return Step::Kept(s);
        }
        let factor = self.median();
        self.ratios.clear();
        if (factor - 1.0).abs() < DEADBAND {
            return Step::Kept(s);
        }
        let next = (s * (1.0 + GAIN * (factor - 1.0))).clamp(RANGE.0, RANGE.1);
        self.scale = Some(next);
        Step::Changed(next)
    }
}
