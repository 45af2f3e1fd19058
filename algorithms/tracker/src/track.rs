//! Tracking: the model fitted to each frame's skeleton graph, starting from
//! the previous frame's pose.
//!
//! Per frame:
//! 1. Features from the graph: end points, junctions, and the bends of the
//!    polylines (vertices turning by more than `bend_deg`; a run of close
//!    ones, as at a rounded elbow, is one bend where the straight pieces on
//!    either side meet).
//! 2. Slots of the model: every effector (matched with end points) and the
//!    visible pivots: the pivot of every revolute joint, siblings sharing
//!    one, matched with junctions where three or more limbs meet, with bends
//!    or ends elsewhere. The pivots of prismatic
//!    joints are not drawn and have no slot.
//! 3. Association: slots and features matched by the distance between a
//!    feature and the slot's position predicted from the previous pose, with
//!    an optimal assignment (Hungarian) in which leaving a slot unmatched
//!    costs `gate_px`: nothing further than the gate is matched, and a
//!    feature without a match gives no target.
//! 4. Points along every bone, and the pivots left unmatched, are pulled
//!    onto the skeleton's polylines as line targets: the residual is the
//!    distance to the nearest curve point, along the direction from it (the
//!    gradient of the distance to the curves), so a bone point keeps to its
//!    limb's axis and stays free to slide along it. This is chamfer matching
//!    against the skeleton's curves, computed exactly from the polylines
//!    rather than sampled from a distance map. The pose is solved twice,
//!    re-projecting in between; feature targets left more than `outlier_px`
//!    away are then dropped and the pose solved once more.
//! 5. Solve from the previous pose; a fit whose residual exceeds
//!    `suspect_px` (a local minimum, as a limb left bent the wrong way after
//!    it touched another) is fitted again from the initial pose, and that
//!    fit kept if it matches as many effectors and is good. Report the pose,
//!    the residual (largest target distance), which slots were matched and
//!    tracked / lost. A frame
//!    is lost when fewer than half the slots are matched or the residual
//!    exceeds `lost_px`. After a loss, the next frame is associated
//!    without a gate from several seeds (the last pose, the initial pose,
//!    poses spread inside the limits) and the best fit is kept. Jumps
//!    beyond `jump_deg` are flagged. Nothing is allocated per frame.
//! 6. With the frame's distance map: the silhouette term holds the
//!    capsules on the outline ([`crate::silhouette`]), and a fit whose
//!    axes leave the silhouette (a limb bent the wrong way, a shin sent to
//!    the other foot: what a gap or a contact leaves and the ends and
//!    bends do not show) is fitted again from the model's ambiguities
//!    ([`crate::ambiguity`]: each two-link limb flipped, two limbs of the
//!    same shape swapped, the link furthest off turned), keeping the fit
//!    the silhouette explains best, for up to three rounds
//!    (`ambiguity_search`).
//!
//! The weights: an end point 1, a bend 0.3, a curve target 0.5, a junction
//! 0 (junctions only associate: where thick limbs meet, the skeleton's
//! junction lies off the pivot, 9 to 15 px below the hips of the stick figure, and
//! pulling the pivot there biased the torso and the neck; bends, placed on
//! the vectorised polyline, are off their pivot by about 2 px, while the
//! curves lie within half a pixel of the bones away from the junctions).

use glam::DVec2;
use skelstream_skeleton::{Graph, NodeKind};

use crate::ambiguity::{self, Move};
use crate::assign::Hungarian;
use crate::curves::CurveIndex;
use crate::search_thread::SearchThread;
use crate::silhouette::{self, Map, Outline, Widths};
use crate::walk::ChainWalk;
use crate::{Solution, Solver, Status, Target};
use skelstream_model::JointKind;
use skelstream_model::Model;
use skelstream_model::kinematics::{Frame, Point, forward, point};

/// The largest step per frame the motion prior carries on, in each
/// parameter's unit (degrees, pixels): three times the fastest joint of
/// the synthetic trajectories at their own speed.
const MAX_VELOCITY: f64 = 5.0;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FeatureKind {
    End,
    Junction,
    Bend,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Feature {
    pub kind: FeatureKind,
    pub position: DVec2,
}

/// The tracker's parameters: `[tracker]` of the pipeline config, every
/// field optional (the default below).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackConfig {
    /// Association gate (px) from frame to frame.
    pub gate_px: f64,
    /// A fit whose residual exceeds this (px) is lost.
    pub lost_px: f64,
    /// A joint that moves more than this (degrees) from one frame to the
    /// next is a jump: the fit is suspect.
    pub jump_deg: f64,
    /// A polyline vertex is a bend when the path turns there by more than this.
    pub bend_deg: f64,
    /// Weights of the targets by feature kind (a weight of 0: the feature is
    /// matched, and counts as matched, but does not pull the pose).
    pub end_weight: f64,
    pub junction_weight: f64,
    pub bend_weight: f64,
    /// Weight of a pivot pulled onto the nearest skeleton curve when no
    /// feature matches it (a limb nearly straight has no bend).
    pub curve_weight: f64,
    /// A feature target further than this from its point after the fit is
    /// taken for a wrong match and dropped.
    pub outlier_px: f64,
    /// A bone point or pivot is pulled onto a curve only within this
    /// distance (so not onto a neighbouring limb).
    pub curve_gate_px: f64,
    /// A frame-to-frame fit whose residual exceeds this is fitted again
    /// from the initial pose; the new fit is taken if it matches as many
    /// effectors and its residual is below this.
    pub suspect_px: f64,
    /// The stage's time per frame, µs (received → published): a frame
    /// over it counts in the stage's `over_budget` (0: no budget).
    pub budget_us: u64,
    /// Estimate the model's scale from the first frames' skeletons and
    /// refine it while tracking ([`crate::calibrate`]); the poses of the
    /// first frames are `lost` meanwhile.
    pub calibrate: bool,
    /// The motion prior: the share of the last frame's change of pose (over
    /// two frames tracked in a row) added to the last pose to start the
    /// next frame's fit from (1: constant velocity; 0: from the last pose).
    /// A limb the skeleton stops showing (over the torso, against the
    /// other) then goes on along its motion instead of staying behind.
    pub velocity: f64,
    /// Weight of each outline sample of the silhouette term
    /// ([`crate::silhouette`]; 0: the skeleton alone). Used on the frames
    /// that come with their distance map.
    pub silhouette_weight: f64,
    /// Outline samples per frame, at most.
    pub silhouette_samples: usize,
    /// An outline sample further than this (px) from every capsule's
    /// surface pulls none.
    pub silhouette_gate_px: f64,
    /// A fit whose outline is explained worse than this (px RMS of the
    /// samples' distances to the capsules, each at most the gate) is lost.
    pub lost_outline_px: f64,
    /// A fit whose model leaves the silhouette (its axes' deficit over
    /// 0.8 px RMS) is fitted again from each of the model's ambiguities
    /// (a limb flipped, two limbs swapped, the worst link turned: see
    /// [`crate::ambiguity`]) and the one the silhouette explains best is
    /// kept; inside `budget_us`'s deadline when there is one.
    pub ambiguity_search: bool,
    /// With a budget, the tracker stage also runs the recovery search of
    /// the frames not reported tracked whole, without a deadline, on a
    /// thread of its own ([`crate::search_thread`]) on the CPU beside its
    /// own when no stage runs there, at idle priority; the frame after it
    /// has found the figure starts from its pose.
    pub search_thread: bool,
}

impl Default for TrackConfig {
    fn default() -> Self {
        TrackConfig {
            gate_px: 40.0,
            lost_px: 12.0,
            jump_deg: 25.0,
            bend_deg: 12.0,
            end_weight: 1.0,
            junction_weight: 0.0,
            bend_weight: 0.3,
            curve_weight: 0.5,
            outlier_px: 8.0,
            curve_gate_px: 12.0,
            suspect_px: 4.0,
            budget_us: 0,
            calibrate: false,
            velocity: 1.0,
            silhouette_weight: 0.5,
            silhouette_samples: 100,
            silhouette_gate_px: 6.0,
            lost_outline_px: 3.0,
            ambiguity_search: true,
            search_thread: true,
        }
    }
}

/// A parameter out of its range: the field, as written in the config, and why.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("`{field}`: {why}")]
pub struct InvalidParam {
    pub field: &'static str,
    pub why: String,
}

impl TrackConfig {
    /// Every distance and angle finite and > 0, every weight finite and >= 0.
    pub fn validate(&self) -> Result<(), InvalidParam> {
        let positive = [
            ("gate_px", self.gate_px),
            ("lost_px", self.lost_px),
            ("jump_deg", self.jump_deg),
            ("bend_deg", self.bend_deg),
            ("outlier_px", self.outlier_px),
            ("curve_gate_px", self.curve_gate_px),
            ("suspect_px", self.suspect_px),
            ("silhouette_gate_px", self.silhouette_gate_px),
            ("lost_outline_px", self.lost_outline_px),
        ];
        let weights = [
            ("end_weight", self.end_weight),
            ("junction_weight", self.junction_weight),
            ("bend_weight", self.bend_weight),
            ("curve_weight", self.curve_weight),
            ("silhouette_weight", self.silhouette_weight),
        ];
        let bad = positive
            .iter()
            .find(|(_, v)| !(v.is_finite() && *v > 0.0))
            .map(|&(f, v)| (f, format!("{v} must be finite and > 0")))
            .or_else(|| {
                weights
                    .iter()
                    .find(|(_, v)| !(v.is_finite() && *v >= 0.0))
                    .map(|&(f, v)| (f, format!("{v} must be finite and >= 0")))
            })
            .or_else(|| {
                let v = self.velocity;
                (!(0.0..=1.0).contains(&v)).then(|| ("velocity", format!("{v} must be in [0, 1]")))
            });
        match bad {
            Some((field, why)) => Err(InvalidParam { field, why }),
            None => Ok(()),
        }
    }
}

/// The features of a skeleton graph, into `out`.
pub fn features(graph: &Graph, bend_deg: f64, out: &mut Vec<Feature>) {
    out.clear();
    for n in &graph.nodes {
        let kind = match n.kind {
            NodeKind::End => FeatureKind::End,
            NodeKind::Junction => FeatureKind::Junction,
            NodeKind::Isolated | NodeKind::Cycle => continue,
        };
        out.push(Feature {
            kind,
            position: DVec2::new(n.x as f64, n.y as f64),
        });
    }
    let cos_max = bend_deg.to_radians().cos();
    let v = |p: &skelstream_skeleton::Point| DVec2::new(p.x as f64, p.y as f64);
    for e in &graph.edges {
        let pts = graph.edge_points(e);
        // Bends: the vertices where the polyline turns by more than
        // `bend_deg`. A joint whose medial axis rounds its corner gives
        // several close vertices: a run of bends closer than MERGE_PX is one
        // bend, placed where the straight pieces on either side meet.
        let mut k = 1;
        while k + 1 < pts.len() {
            if !turns(v(&pts[k - 1]), v(&pts[k]), v(&pts[k + 1]), cos_max) {
                k += 1;
                continue;
            }
            let first = k;
            while k + 2 < pts.len()
                && (v(&pts[k + 1]) - v(&pts[k])).length() < MERGE_PX
                && turns(v(&pts[k]), v(&pts[k + 1]), v(&pts[k + 2]), cos_max)
            {
                k += 1;
            }
            let last = k;
            let position = if first == last {
                v(&pts[first])
            } else {
                intersect(
                    v(&pts[first - 1]),
                    v(&pts[first]),
                    v(&pts[last]),
                    v(&pts[last + 1]),
                )
                .unwrap_or_else(|| (v(&pts[first]) + v(&pts[last])) * 0.5)
            };
            out.push(Feature {
                kind: FeatureKind::Bend,
                position,
            });
            k += 1;
        }
    }
}

/// Bends closer than this along a polyline are one bend.
const MERGE_PX: f64 = 12.0;

fn turns(a: DVec2, b: DVec2, c: DVec2, cos_max: f64) -> bool {
    let (u, w) = (b - a, c - b);
    let (lu, lw) = (u.length(), w.length());
    lu > 0.0 && lw > 0.0 && u.dot(w) / (lu * lw) < cos_max
}

/// Where the line through a, b meets the line through c, d.
fn intersect(a: DVec2, b: DVec2, c: DVec2, d: DVec2) -> Option<DVec2> {
    let (r, s) = (b - a, d - c);
    let den = r.perp_dot(s);
    if den.abs() < 1e-9 * r.length() * s.length() {
        return None;
    }
    let t = (c - a).perp_dot(s) / den;
    let p = a + r * t;
    // Only a meeting near the bend: not far along nearly parallel pieces.
    ((p - b).length() < 2.0 * MERGE_PX).then_some(p)
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Slot {
    Effector(usize),
    Pivot(usize),
}

/// One frame's result.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackResult {
    pub params: Vec<f64>,
    pub residual: f64,
    /// Effectors matched with an end point.
    pub matched_effectors: Vec<bool>,
    pub matched_pivots: usize,
    pub tracked: bool,
    pub jump: bool,
    pub status: Status,
    /// The fit stopped at its deadline ([`Tracker::set_deadline`]): the
    /// pose is the best found in the time, a re-initialisation's search
    /// goes on at the next frame.
    pub cut: bool,
    /// A search cut at its deadline, whose pose is its best so far and not
    /// a fit to trust (not tracked, confidence 0): the re-initialisation's
    /// after a loss, or the ambiguity search's with the axes still off the
    /// silhouette (`UNRESOLVED_PX`, after a gap). It goes on at the next
    /// frames.
    pub searching: bool,
    /// How much to trust the pose, 0 to 1: the share of slots matched
    /// times 1 − residual / `lost_px`; 0 when not tracked.
    pub confidence: f64,
}

/// The silhouette term joins a fit's first association (from the seed)
/// only when the seed explains the outline within this RMS (px); otherwise
/// (after a gap, a fast motion the prior did not foresee, a refit from the
/// initial pose) the outline's samples would be given to the wrong
/// capsules and pull the pose into a wrong minimum, so the skeleton's
/// features bring the pose near first, and the outline joins at the
/// second association. Measured at the demo's settings: 2.5 px lets it in
/// on 90 % of the stick figure's frames and keeps it out after every gap.
const SEED_OUTLINE_PX: f64 = 2.5;

/// A fit as it was: its pose, its targets and what they matched, for the
/// ambiguity search to come back to without fitting it again.
#[derive(Debug, Default)]
struct Snapshot {
    params: Vec<f64>,
    targets: Vec<Target>,
    from_feature: Vec<bool>,
    matched_effectors: Vec<bool>,
    status: Option<Status>,
    fit: (f64, usize, usize),
}

impl Snapshot {
    fn with_capacity(n: usize, targets: usize, effectors: usize) -> Self {
        Snapshot {
            params: Vec::with_capacity(n),
            targets: Vec::with_capacity(targets),
            from_feature: Vec::with_capacity(targets),
            matched_effectors: Vec::with_capacity(effectors),
            status: None,
            fit: (0.0, 0, 0),
        }
    }

    fn save(&mut self, t: &Tracker, fit: (f64, usize, usize, Status)) {
        self.params.clear();
        self.params.extend_from_slice(&t.solution.params);
        self.targets.clear();
        self.targets.extend_from_slice(&t.targets);
        self.from_feature.clear();
        self.from_feature.extend_from_slice(&t.from_feature);
        self.matched_effectors.clear();
        self.matched_effectors
            .extend_from_slice(&t.result.matched_effectors);
        self.status = Some(fit.3);
        self.fit = (fit.0, fit.1, fit.2);
    }

    fn restore(&self, t: &mut Tracker) -> (f64, usize, usize, Status) {
        t.solution.params.clear();
        t.solution.params.extend_from_slice(&self.params);
        t.targets.clear();
        t.targets.extend_from_slice(&self.targets);
        t.from_feature.clear();
        t.from_feature.extend_from_slice(&self.from_feature);
        t.result
            .matched_effectors
            .copy_from_slice(&self.matched_effectors);
        let status = self.status.unwrap_or(Status::MaxIterations);
        t.solution.status = status;
        (self.fit.0, self.fit.1, self.fit.2, status)
    }
}

/// Where a link's axis is checked against the silhouette, in thousandths
/// of the link.
const AXIS_POINTS: [u16; 5] = [0, 250, 500, 750, 1000];

/// A fit whose axes leave the silhouette by more than this RMS (px) is
/// tried from the model's ambiguities. Measured on the stick figure with
/// gaps: 0.15–0.27 px for the poses within a degree of the truth, 1.6–2.3
/// px for the wrong ones its ends and bends fitted (an arm bent the wrong
/// way, shins sent to each other's foot).
const AMBIGUOUS_PX: f64 = 0.8;
/// A search cut at its deadline leaves a pose whose axes leave the
/// silhouette by more than this (px) unresolved: not tracked.
const UNRESOLVED_PX: f64 = 1.2;
/// The turns tried of the link leaving the silhouette most (and of its
/// parent, the link kept in its direction), degrees.
const TURNS_DEG: [f64; 6] = [-120.0, -60.0, -30.0, 30.0, 60.0, 120.0];
/// Frames a recovery searches from the last pose (resuming a search cut
/// at the deadline) before it re-initialises from spread seeds.
const RECOVERY_FRAMES: usize = 4;
/// With a deadline: the spread seeds do not fit in a frame's budget, and,
/// spread over frames, they found the stick figure after a gap less often
/// than the search from the last pose goes on to.
const RECOVERY_FRAMES_BUDGETED: usize = 30;
/// A candidate is screened by one association and a solve of at most
/// this many iterations; fitted in full when its silhouette cost is then
/// below this share of the best's.
const SCREEN_ITERATIONS: usize = 20;
const SCREEN_SLACK: f64 = 1.2;
/// In a continuous motion (this frame follows the last one, tracked), a
/// candidate that jumps from the last pose (a joint by more than
/// `jump_deg`) is kept only when the silhouette explains it this much
/// better than the fit from the motion: two limbs that meet and part
/// (the raised arms of a clap, whose shoulders are one point) explain it
/// alike swapped or mirrored, and the motion says which is which. After
/// a gap or a loss the motion says nothing, and any better candidate is
/// kept.
const JUMP_SHARE: f64 = 0.5;
/// Rounds of ambiguities tried, at most.
const AMBIGUITY_ROUNDS: usize = 3;

/// Where bones are sampled for the refinement, in thousandths of a link.
const BONE_SAMPLES: [u16; 3] = [250, 500, 750];

/// Seeds tried when re-initialising after a loss, and the solver's own
/// restarts from each.
const REINIT_SEEDS: usize = 8;
const REINIT_RESTARTS: usize = 2;

pub struct Tracker {
    pub config: TrackConfig,
    solver: Solver,
    slots: Vec<Slot>,
    /// Per slot: a pivot where three or more limbs meet.
    meeting: Vec<bool>,
    previous: Vec<f64>,
    /// The pose's change over the last two tracked frames in a row (zero
    /// after a loss): the constant-velocity prediction's step.
    velocity: Vec<f64>,
    seed: Vec<f64>,
    best: Vec<f64>,
    /// The frame-to-frame fit, while a suspect frame is searched again.
    first: Vec<f64>,
    kept: Vec<f64>,
    lost: bool,
    /// The next spread seed a re-initialisation tries (it resumes there
    /// when its search was cut at a deadline).
    next_seed: usize,
    frames: Vec<Frame>,
    cost: Vec<f64>,
    assignment: Vec<usize>,
    matched: Vec<bool>,
    features: Vec<Feature>,
    hungarian: Hungarian,
    /// The frame's curves, indexed once per frame for the chamfer targets.
    curves: CurveIndex,
    targets: Vec<Target>,
    /// Per target: from an end or a bend (not a junction or a curve).
    from_feature: Vec<bool>,
    solution: Solution,
    /// The silhouette term's outline samples (empty: a frame without its
    /// distance map) and the capsules' radii measured on the maps.
    outline: Outline,
    widths: Widths,
    /// The widths while a walk's pose reads them anew.
    widths_kept: Widths,
    /// The model's ambiguities, tried from a pose the silhouette does not
    /// cover, and the moved pose.
    moves: Vec<Move>,
    moved: Vec<f64>,
    /// The next candidate the search tries (it resumes there when cut).
    next_candidate: usize,
    best_fit: Snapshot,
    /// The last frame's recovery search was cut: the next resumes from
    /// its best pose.
    resume: bool,
    /// Frames the recovery search from the last pose has gone on.
    recovering: usize,
    /// The recovery search on a second thread, if given.
    search: Option<SearchThread>,
    /// A serial chain's walk along its skeleton, tried first after a loss
    /// and in the search (`None`: the model is not a chain on its base),
    /// and whether this frame has tried it.
    walk: Option<ChainWalk>,
    walked: bool,
    /// Frames from the last frame given to this one
    /// ([`Tracker::elapsed`]; 1: the next).
    elapsed: u32,
    /// The model's scale ([`Tracker::rescale`]).
    scale: f64,
    pub result: TrackResult,
}

impl Tracker {
    pub fn new(solver: Solver, config: TrackConfig) -> Self {
        let model = solver.model().clone();
        let mut slots: Vec<Slot> = (0..model.effectors.len()).map(Slot::Effector).collect();
        for (j, joint) in model.joints.iter().enumerate() {
            let sibling_first = model.joints[..j]
                .iter()
                .any(|k| k.parent == joint.parent && k.kind == JointKind::Revolute);
            if joint.kind == JointKind::Revolute && !sibling_first {
                slots.push(Slot::Pivot(j));
            }
        }
        // Limbs meeting at each pivot: the joints turning about it, and the
        // link that leads to it.
        let meeting = slots
            .iter()
            .map(|s| match *s {
                Slot::Pivot(j) => {
                    let parent = model.joints[j].parent;
                    let turning = model
                        .joints
                        .iter()
                        .filter(|k| k.parent == parent && k.kind == JointKind::Revolute)
                        .count();
                    let incoming =
                        parent.is_some_and(|p| model.joints[p].link.length() > 0.0) as usize;
                    turning + incoming >= 3
                }
                Slot::Effector(_) => false,
            })
            .collect();
        let n = model.dof();
        // The most targets a fit can have: a feature per slot, a curve
        // target per pivot and bone sample, an outline sample each.
        let most = slots.len() + n * (BONE_SAMPLES.len() + 1) + config.silhouette_samples;
        let mut solver = solver;
        solver.reserve(most);
        Tracker {
            config,
            meeting,
            slots,
            previous: model.initial(),
            velocity: vec![0.0; model.dof()],
            seed: model.initial(),
            best: model.initial(),
            first: model.initial(),
            kept: model.initial(),
            lost: false,
            next_seed: 0,
            frames: vec![Frame::default(); n],
            cost: Vec::new(),
            assignment: Vec::new(),
            matched: Vec::new(),
            features: Vec::new(),
            hungarian: Hungarian::default(),
            curves: CurveIndex::new(),
            targets: Vec::with_capacity(most),
            from_feature: Vec::with_capacity(most),
            outline: Outline::new(config.silhouette_samples),
            widths: Widths::new(&model),
            widths_kept: Widths::new(&model),
            moves: ambiguity::moves(&model),
            moved: model.initial(),
            next_candidate: 0,
            resume: false,
            recovering: 0,
            search: None,
            walk: ChainWalk::walks(&model).then(ChainWalk::new),
            walked: false,
            elapsed: 1,
            scale: 1.0,
            best_fit: Snapshot::with_capacity(n, most, model.effectors.len()),
            solution: Solution {
                params: Vec::with_capacity(n),
                error: 0.0,
                iterations: 0,
                status: Status::MaxIterations,
            },
            result: TrackResult {
                params: model.initial(),
                residual: 0.0,
                matched_effectors: vec![false; model.effectors.len()],
                matched_pivots: 0,
                tracked: false,
                jump: false,
                status: Status::MaxIterations,
                cut: false,
                searching: false,
                confidence: 0.0,
            },
            solver,
        }
    }

    pub fn model(&self) -> &Model {
        self.solver.model()
    }

    /// Tracks with `nominal` (this tracker's model at scale 1) scaled by
    /// `s` from the next frame on: the pose carries on.
    pub fn rescale(&mut self, nominal: &Model, s: f64) {
        self.solver.rescale(nominal, s);
        self.scale = s;
    }

    /// The last fit's objective (the weighted sum of its targets' squared
    /// errors: ends, bends, curves, outline, as last associated) at its
    /// pose with the model at `s` of `nominal`'s size, for each `s` of
    /// `scales`, into `out`; the model and its frames are left at its own
    /// scale. With the pose held, how the fit would like the model's size
    /// to move ([`crate::calibrate`]'s refinement). Allocates nothing.
    pub fn objective_at_scales(&mut self, nominal: &Model, scales: &[f64], out: &mut [f64]) {
        for (s, o) in scales.iter().zip(out.iter_mut()) {
            self.solver.rescale(nominal, *s);
            let model = self.solver.model();
            forward(model, &self.result.params, &mut self.frames);
            *o = self
                .targets
                .iter()
                .filter(|t| t.weight > 0.0)
                .map(|t| {
                    t.weight
                        * t.error(point(model, &self.frames, t.point).0)
                            .length_squared()
                })
                .sum();
        }
        self.solver.rescale(nominal, self.scale);
        forward(self.solver.model(), &self.result.params, &mut self.frames);
    }

    /// Runs the recovery search of the frames not reported tracked on
    /// `search`'s thread too ([`crate::search_thread`]); the next frame
    /// after it has found the figure starts from its pose.
    pub fn set_search(&mut self, search: Option<SearchThread>) {
        self.search = search;
    }

    /// The search thread given, if any (its counts).
    pub fn search(&self) -> Option<&SearchThread> {
        self.search.as_ref()
    }

    /// The capsules' radii measured so far.
    pub fn widths(&self) -> &Widths {
        &self.widths
    }

    pub(crate) fn widths_mut(&mut self) -> &mut Widths {
        &mut self.widths
    }

    /// The next frame's fit stops at `deadline` (its time budget), keeping
    /// the best pose found by then; a re-initialisation after a loss tries
    /// as many seeds as fit and resumes with the next ones at the next
    /// frame (an anytime search spread over frames). `None`: no deadline.
    pub fn set_deadline(&mut self, deadline: Option<std::time::Instant>) {
        self.solver.set_deadline(deadline);
    }

    /// The next frame's budget counted in solver iterations instead of
    /// time ([`Solver::set_iteration_budget`]): what a budget does, the
    /// same on every machine (the tests'). `None`: none.
    pub fn set_iteration_budget(&mut self, iterations: Option<usize>) {
        self.solver.set_iteration_budget(iterations);
    }

    /// Tracks on from `pose` as from a tracked frame, without its motion:
    /// a start from a pose known otherwise (another sensor, a person
    /// asked to stand in a known pose). The search thread's find is taken
    /// the same way.
    pub fn start(&mut self, pose: &[f64]) {
        self.previous.copy_from_slice(pose);
        self.carry_on();
    }

    /// On from `self.previous` as from a tracked frame: no motion carried,
    /// no recovery under way.
    fn carry_on(&mut self) {
        self.velocity.iter_mut().for_each(|v| *v = 0.0);
        self.lost = false;
        self.resume = false;
        self.recovering = 0;
    }

    /// Forgets the pose (as after a loss): the next frame re-initialises.
    pub fn reset(&mut self, pose: &[f64]) {
        self.start(pose);
        self.lost = true;
    }

    /// Associates `features` with the slots predicted from `pose`, into
    /// `self.targets`; returns (matched effectors, matched pivots).
    fn associate(
        &mut self,
        features: &[Feature],
        curves: Option<&Graph>,
        pose: &[f64],
        gate: f64,
        outline: bool,
    ) -> (usize, usize) {
        let model = self.solver.model();
        forward(model, pose, &mut self.frames);
        let (rows, cols) = (self.slots.len(), features.len() + self.slots.len());
        self.cost.clear();
        self.cost.resize(rows * cols, 0.0);
        const NO: f64 = 1e12;
        for (r, slot) in self.slots.iter().enumerate() {
            let (pos, kinds): (DVec2, &[FeatureKind]) = match *slot {
                Slot::Effector(e) => (
                    point(model, &self.frames, Point::Effector(e)).0,
                    &[FeatureKind::End],
                ),
                // Where three or more limbs meet the skeleton has a
                // junction; along a limb (an elbow, a knee), a bend; at the
                // base of a lone limb, an end.
                Slot::Pivot(j) if self.meeting[r] => (
                    point(model, &self.frames, Point::Joint(j)).0,
                    &[FeatureKind::Junction],
                ),
                Slot::Pivot(j) => (
                    point(model, &self.frames, Point::Joint(j)).0,
                    &[FeatureKind::Bend, FeatureKind::End],
                ),
            };
            for (c, f) in features.iter().enumerate() {
                let d = (f.position - pos).length();
                self.cost[r * cols + c] = if kinds.contains(&f.kind) && d <= gate {
                    d
                } else {
                    NO
                };
            }
            // The dummy columns: leaving the slot unmatched.
            for k in 0..rows {
                self.cost[r * cols + features.len() + k] =
                    if k == r { gate.min(NO / 2.0) } else { NO };
            }
        }
        self.hungarian
            .solve(&self.cost, rows, cols, &mut self.assignment);
        self.targets.clear();
        self.from_feature.clear();
        self.matched.clear();
        self.matched.resize(rows, false);
        let (mut eff, mut piv) = (0, 0);
        self.result
            .matched_effectors
            .iter_mut()
            .for_each(|m| *m = false);
        for (r, &c) in self.assignment.iter().enumerate() {
            if c >= features.len() || self.cost[r * cols + c] >= NO {
                continue;
            }
            let f = features[c];
            let weight = match f.kind {
                FeatureKind::End => self.config.end_weight,
                FeatureKind::Junction => self.config.junction_weight,
                FeatureKind::Bend => self.config.bend_weight,
            };
            let point = match self.slots[r] {
                Slot::Effector(e) => {
                    eff += 1;
                    self.result.matched_effectors[e] = true;
                    Point::Effector(e)
                }
                Slot::Pivot(j) => {
                    piv += 1;
                    Point::Joint(j)
                }
            };
            self.targets.push(Target::at(point, f.position, weight));
            self.from_feature.push(f.kind != FeatureKind::Junction);
            self.matched[r] = true;
        }
        // An effector left without an end point while end points are left
        // over (a limb the last pose put on the wrong side, its end out of
        // the gate): the nearest leftover end, whatever its distance. If it
        // was a wrong guess, the outlier rejection after the fit drops it.
        for r in 0..rows {
            let Slot::Effector(e) = self.slots[r] else {
                continue;
            };
            if self.matched[r] {
                continue;
            }
            let pos = point(model, &self.frames, Point::Effector(e)).0;
            let taken = |c: usize| {
                self.assignment
                    .iter()
                    .enumerate()
                    .any(|(rr, &cc)| cc == c && self.matched[rr])
            };
            let nearest = features
                .iter()
                .enumerate()
                .filter(|(c, f)| f.kind == FeatureKind::End && !taken(*c))
                .min_by(|a, b| {
                    (a.1.position - pos)
                        .length()
                        .total_cmp(&(b.1.position - pos).length())
                });
            if let Some((c, f)) = nearest {
                self.targets.push(Target::at(
                    Point::Effector(e),
                    f.position,
                    self.config.end_weight,
                ));
                self.from_feature.push(true);
                self.matched[r] = true;
                self.assignment[r] = c;
                self.result.matched_effectors[e] = true;
                eff += 1;
            }
        }
        // Chamfer matching: points along every bone, and the pivots that
        // matched no feature, held on the skeleton's curves within the gate
        // by line targets (a bone lies on its limb's axis; where along it,
        // the links decide). This is what fixes a
        // limb's direction between its features, and a nearly straight
        // limb, which has no bend.
        if curves.is_some() {
            let reach = gate.min(self.config.curve_gate_px);
            for (r, slot) in self.slots.iter().enumerate() {
                let Slot::Pivot(j) = *slot else { continue };
                if self.matched[r] || model.joints[j].parent.is_none() {
                    continue;
                }
                let p = point(model, &self.frames, Point::Joint(j)).0;
                if let Some((q, normal)) = self.curves.nearest(p, reach) {
                    self.targets.push(Target {
                        normal,
                        ..Target::at(Point::Joint(j), q, self.config.curve_weight)
                    });
                    self.from_feature.push(false);
                }
            }
            for (joint, jt) in model.joints.iter().enumerate() {
                if jt.link.length() < 1.0 {
                    continue;
                }
                for permille in BONE_SAMPLES {
                    let at = Point::Along { joint, permille };
                    let p = point(model, &self.frames, at).0;
                    if let Some((q, normal)) = self.curves.nearest(p, reach) {
                        self.targets.push(Target {
                            normal,
                            ..Target::at(at, q, self.config.curve_weight)
                        });
                        self.from_feature.push(false);
                    }
                }
            }
            // The silhouette term: the outline held on the capsules. Only
            // from a pose already fitted to the skeleton (the second
            // association of a fit): from the last pose, after a fast
            // motion or a gap, the outline's samples would be explained
            // by the wrong capsules and pull them into a wrong minimum.
            if outline {
                silhouette::targets(
                    model,
                    &self.frames,
                    &self.widths.radii,
                    &self.outline,
                    (
                        self.config.silhouette_weight,
                        self.config.silhouette_gate_px,
                    ),
                    &mut self.targets,
                );
                self.from_feature.resize(self.targets.len(), false);
            }
        }
        (eff, piv)
    }

    /// Associates from `self.seed` and solves from it; with curves, once
    /// more from that solution (the pivots re-projected from where they
    /// went). The silhouette's outline joins an association only from a
    /// pose that explains it already ([`SEED_OUTLINE_PX`]); when it joins
    /// only at the second, the pose is associated and solved a third time
    /// (the outline's samples given to their capsules from where its first
    /// solve brought them).
    fn fit_from_seed(
        &mut self,
        features: &[Feature],
        curves: Option<&Graph>,
        gate: f64,
    ) -> (f64, usize, usize, Status) {
        let seed = std::mem::take(&mut self.seed);
        let first_outline = self.explains_outline(&seed);
        let (mut eff, mut piv) = self.associate(features, curves, &seed, gate, first_outline);
        self.solver.solve(&self.targets, &seed, &mut self.solution);
        self.seed = seed;
        // Past the deadline, the first fit is the answer.
        if curves.is_some() && !self.solver.past_deadline() {
            let joins = !first_outline && {
                let fitted = std::mem::take(&mut self.solution.params);
                let joins = self.explains_outline(&fitted);
                self.solution.params = fitted;
                joins
            };
            // The counts are those of the targets solved for: this
            // association's, not the first one's.
            (eff, piv) = self.solve_again(features, curves, gate, first_outline || joins);
            if joins && !self.solver.past_deadline() {
                (eff, piv) = self.solve_again(features, curves, gate, true);
            }
        }
        // One round of outlier rejection: a feature target left further
        // than `outlier_px` from its point after the fit (a wrong match: a
        // spur's end taken for a hand, a bend on the wrong limb) is dropped
        // and the pose solved again without it.
        let (eff, piv) = if self.solver.past_deadline() {
            (eff, piv)
        } else {
            self.reject_outliers(eff, piv)
        };
        (self.solution.error, eff, piv, self.solution.status)
    }

    /// Associates from the last solution and solves from it.
    fn solve_again(
        &mut self,
        features: &[Feature],
        curves: Option<&Graph>,
        gate: f64,
        outline: bool,
    ) -> (usize, usize) {
        self.best.copy_from_slice(&self.solution.params);
        let again = std::mem::take(&mut self.best);
        let counts = self.associate(features, curves, &again, gate, outline);
        self.solver.solve(&self.targets, &again, &mut self.solution);
        self.best = again;
        counts
    }

    /// Drops the feature targets further than `outlier_px` from their points
    /// at the solution and re-solves if any; returns the matches left.
    fn reject_outliers(&mut self, mut eff: usize, mut piv: usize) -> (usize, usize) {
        let model = self.solver.model();
        forward(model, &self.solution.params, &mut self.frames);
        let mut dropped = false;
        for (t, f) in self.targets.iter_mut().zip(self.from_feature.iter_mut()) {
            if *f
                && t.weight > 0.0
                && (t.position - point(model, &self.frames, t.point).0).length()
                    > self.config.outlier_px
            {
                t.weight = 0.0;
                *f = false;
                dropped = true;
                match t.point {
                    Point::Effector(e) => {
                        eff -= 1;
                        self.result.matched_effectors[e] = false;
                    }
                    _ => piv -= 1,
                }
            }
        }
        if dropped {
            self.best.copy_from_slice(&self.solution.params);
            let from = std::mem::take(&mut self.best);
            self.solver.solve(&self.targets, &from, &mut self.solution);
            self.best = from;
        }
        (eff, piv)
    }

    /// The largest distance from an end or bend target to its point.
    fn feature_residual(&mut self) -> Option<f64> {
        let model = self.solver.model();
        forward(model, &self.solution.params, &mut self.frames);
        self.targets
            .iter()
            .zip(&self.from_feature)
            .filter(|(_, f)| **f)
            .map(|(t, _)| (t.position - point(model, &self.frames, t.point).0).length())
            .reduce(f64::max)
    }

    /// Whether the pose `params` explains the outline within
    /// [`SEED_OUTLINE_PX`] (false without an outline).
    fn explains_outline(&mut self, params: &[f64]) -> bool {
        self.outline_residual(params)
            .is_some_and(|r| r <= SEED_OUTLINE_PX)
    }

    /// How well the outline is explained at `params`: the RMS of its
    /// samples' distances to the capsules' surfaces, each at most the
    /// gate (`None` without an outline, or before a radius is measured).
    fn outline_residual(&mut self, params: &[f64]) -> Option<f64> {
        if self.outline.samples.is_empty() || self.widths.radii.iter().all(|&r| r <= 0.0) {
            return None;
        }
        let model = self.solver.model();
        forward(model, params, &mut self.frames);
        let gate = self.config.silhouette_gate_px;
        let mut sum = 0.0;
        for s in &self.outline.samples {
            let d = silhouette::explain(model, &self.frames, &self.widths.radii, s)
                .map_or(gate, |e| e.3.abs().min(gate));
            sum += d * d;
        }
        Some((sum / self.outline.samples.len() as f64).sqrt())
    }

    /// How far the model's axes leave the silhouette at `params` (the
    /// deficit): the RMS
    /// over every drawn link's points (its ends, its quarters) of how much
    /// shallower than the link's radius the map is there, each at most the
    /// silhouette's gate (`None` before a radius is measured). Model to
    /// data, the other half of the outline's data to model: a limb bent
    /// the wrong way, or sent to another limb's end, lies off the
    /// silhouette however well its ends fit.
    /// Also the link that leaves the silhouette most (its joint).
    fn axis_deficits(&mut self, params: &[f64], map: &Map) -> Option<(f64, usize)> {
        let model = self.solver.model();
        forward(model, params, &mut self.frames);
        let gate = self.config.silhouette_gate_px;
        let (mut sum, mut count, mut worst) = (0.0, 0usize, (0.0, 0usize));
        for (joint, &r) in self.widths.radii.iter().enumerate() {
            if r <= 0.0 || model.joints[joint].link.length() < 1.0 {
                continue;
            }
            let mut link = 0.0;
            for permille in AXIS_POINTS {
                let p = point(model, &self.frames, Point::Along { joint, permille }).0;
                let d = (r - map.at(p)).clamp(0.0, gate);
                link += d * d;
            }
            if link > worst.0 {
                worst = (link, joint);
            }
            sum += link;
            count += AXIS_POINTS.len();
        }
        (count > 0).then(|| ((sum / count as f64).sqrt(), worst.1))
    }

    /// Candidate `k` of an ambiguity round from `self.first`, into
    /// `self.moved`: the model's ambiguities, then turns of the link that
    /// leaves the silhouette most (`worst`) by [`TURNS_DEG`], and of its
    /// parent with it kept in its direction (a limb folded, a bone
    /// rotated about its far end). False: no such candidate inside the
    /// limits.
    fn candidate(&mut self, k: usize, worst: usize) -> bool {
        let model = self.solver.model();
        if k < self.moves.len() {
            return ambiguity::apply(
                model,
                &self.moves[k],
                &self.first,
                &mut self.frames,
                &mut self.moved,
            );
        }
        let k = k - self.moves.len();
        self.moved.copy_from_slice(&self.first);
        let by = TURNS_DEG[k % TURNS_DEG.len()];
        let joint = if k < TURNS_DEG.len() {
            worst
        } else {
            match model.joints[worst].parent {
                Some(p) if model.joints[p].kind == JointKind::Revolute => {
                    self.moved[worst] -= by;
                    p
                }
                _ => return false,
            }
        };
        if model.joints[joint].kind != JointKind::Revolute {
            return false;
        }
        self.moved[joint] += by;
        // Inside the limits (a turn the limits stop is another candidate's).
        self.moved
            .iter()
            .zip(&model.joints)
            .all(|(p, j)| (j.limits.0..=j.limits.1).contains(p))
    }

    /// How badly the silhouette explains `params`: the outline's RMS and
    /// the axes' deficit ([`Self::axis_deficits`]) in quadrature, and the
    /// deficit (`None` without them).
    fn silhouette_cost(&mut self, params: &[f64], map: &Map) -> Option<(f64, f64)> {
        let outline = self.outline_residual(params)?;
        let axes = self.axis_deficits(params, map)?.0;
        Some((outline.hypot(axes), axes))
    }

    /// A fit whose axes leave the silhouette by more than
    /// [`AMBIGUOUS_PX`] is tried again from each of the model's
    /// ambiguities ([`crate::ambiguity`]) applied to it, and the fit the
    /// silhouette explains best is kept (matching as many effectors).
    fn resolve_ambiguity(
        &mut self,
        features: &[Feature],
        curves: Option<&Graph>,
        map: &Map,
        fit: (f64, usize, usize, Status),
    ) -> (f64, usize, usize, Status) {
        let fitted = std::mem::take(&mut self.solution.params);
        let cost = self.silhouette_cost(&fitted, map);
        self.solution.params = fitted;
        let Some((cost, deficit)) = cost else {
            return fit;
        };
        if deficit <= AMBIGUOUS_PX {
            return fit;
        }
        // Rounds: a move kept is tried from again (a wrong torso and a
        // wrong arm take two), while the axes still leave the silhouette.
        // Each candidate is screened by one association and solve; only
        // one the silhouette explains better is fitted in full. A search
        // cut at the deadline resumes at the next frame with the next
        // candidate (the pose carried on is the best so far).
        let mut best = std::mem::take(&mut self.best_fit);
        best.save(self, fit);
        self.best_fit = best;
        let candidates = self.moves.len() + 2 * TURNS_DEG.len();
        let (mut cost, mut deficit) = (cost, deficit);
        // A chain laid along this frame's skeleton first
        // ([`crate::walk`]): a pose from this frame alone, where a fit
        // from a pose long gone (after a gap) and the moves from it need
        // many candidates.
        if let Some(walked) = self.walk_fit(features, curves, map) {
            return walked;
        }
        for _ in 0..AMBIGUITY_ROUNDS {
            if deficit <= AMBIGUOUS_PX || self.solver.past_deadline() {
                break;
            }
            self.first.copy_from_slice(&self.best_fit.params);
            let first = std::mem::take(&mut self.first);
            let worst = self.axis_deficits(&first, map).map_or(0, |d| d.1);
            let outline = self.explains_outline(&first);
            self.first = first;
            let mut better = false;
            for i in 0..candidates {
                if self.solver.past_deadline() {
                    break;
                }
                let k = (self.next_candidate + i) % candidates;
                self.next_candidate = (k + 1) % candidates;
                if !self.candidate(k, worst) {
                    continue;
                }
                if let Some(found) = self.try_candidate(features, curves, map, outline, fit.1, cost)
                {
                    (cost, deficit, better) = (found.0, found.1, true);
                }
            }
            if !better {
                break;
            }
        }
        // The best fit's targets, matches and pose, as it was fitted.
        let best = std::mem::take(&mut self.best_fit);
        let fit = best.restore(self);
        self.best_fit = best;
        fit
    }

    /// Screens the pose in `self.moved` (one association from it and a
    /// short solve) and, when the silhouette then explains it nearly as
    /// well as `cost`, fits it in full: kept as the best fit (and its
    /// silhouette cost and deficit returned) when it matches at least
    /// `effectors` effectors and the silhouette explains it better than
    /// `cost`.
    fn try_candidate(
        &mut self,
        features: &[Feature],
        curves: Option<&Graph>,
        map: &Map,
        outline: bool,
        effectors: usize,
        cost: f64,
    ) -> Option<(f64, f64)> {
        let moved = std::mem::take(&mut self.moved);
        self.associate(features, curves, &moved, self.config.gate_px, outline);
        let restarts = std::mem::replace(&mut self.solver.config.restarts, 0);
        let iterations =
            std::mem::replace(&mut self.solver.config.max_iterations, SCREEN_ITERATIONS);
        self.solver.solve(&self.targets, &moved, &mut self.solution);
        self.solver.config.restarts = restarts;
        self.solver.config.max_iterations = iterations;
        self.moved = moved;
        let screened = std::mem::take(&mut self.solution.params);
        let c = self.silhouette_cost(&screened, map);
        self.solution.params = screened;
        if !c.is_some_and(|(c, _)| c < SCREEN_SLACK * cost) || self.solver.past_deadline() {
            return None;
        }
        self.seed.copy_from_slice(&self.solution.params);
        let again = self.fit_without_restarts(features, curves);
        let params = std::mem::take(&mut self.solution.params);
        let c = self.silhouette_cost(&params, map);
        self.solution.params = params;
        let model = self.solver.model();
        let jumps = self.continuous()
            && (self.solution.params.iter().zip(&self.previous))
                .zip(&model.joints)
                .any(|((a, b), j)| {
                    j.kind == JointKind::Revolute && (a - b).abs() > self.config.jump_deg
                });
        let bar = if jumps { JUMP_SHARE * cost } else { cost };
        let (c, d) = c.filter(|&(c, _)| again.1 >= effectors && c < bar)?;
        let residual = self.feature_residual().unwrap_or(again.0);
        let mut best = std::mem::take(&mut self.best_fit);
        best.save(self, (residual, again.1, again.2, again.3));
        self.best_fit = best;
        Some((c, d))
    }

    /// Whether the fit in `self.solution` tracks: half the slots matched,
    /// its ends and bends within `lost_px` (`residual`), and, with the
    /// silhouette, its outline explained within `lost_outline_px` (after
    /// a gap, a wrong pose can match the ends and bends and not the
    /// outline).
    fn fits(&mut self, residual: f64, eff: usize, piv: usize) -> bool {
        let fitted = std::mem::take(&mut self.solution.params);
        let outline = self.outline_residual(&fitted);
        self.solution.params = fitted;
        2 * (eff + piv) >= self.slots.len()
            && residual <= self.config.lost_px
            && outline.is_none_or(|o| o <= self.config.lost_outline_px)
    }

    /// After a loss: with the silhouette, first the frame-to-frame fit
    /// from the last pose and the ambiguity search from it (a search cut
    /// at the deadline resumes at the next frame); the full
    /// re-initialisation only when that does not track. After a gap, the
    /// search from the last pose finds the figure in a frame where the
    /// re-initialisation's spread seeds took 0.1–0.3 s, and it does not
    /// start over at every frame of a budget.
    fn recover(
        &mut self,
        features: &[Feature],
        curves: Option<&Graph>,
        map: Option<&Map>,
    ) -> (f64, usize, usize, Status) {
        // A search from the last pose that has not tracked in
        // RECOVERY_FRAMES frames (with a deadline, RECOVERY_FRAMES_BUDGETED)
        // gives way to the re-initialisation.
        let patience = if self.solver.budgeted() {
            RECOVERY_FRAMES_BUDGETED
        } else {
            RECOVERY_FRAMES
        };
        let searching = self.recovering < patience;
        // A chain laid along this frame's skeleton first: one fit, inside
        // a budget, where the search from the last pose needs many.
        if let Some(map) = map
            && let Some(fit) = self.walk_fit(features, curves, map)
        {
            self.resume = false;
            return fit;
        }
        if let Some(map) = map.filter(|_| {
            searching
                && self.config.ambiguity_search
                && curves.is_some()
                && !self.outline.samples.is_empty()
        }) {
            self.recovering += 1;
            // From where the last frame's search was cut, if it was: the
            // search goes on from its best pose, not from before the gap.
            // With a deadline, also from the last frame's pose if the
            // silhouette explains it better than the last tracked one: a
            // recovery spread over frames goes on from where it got, not
            // from further back every frame (stick figure after the gaps
            // at 3 ms, from the 5th frame: 5.7-8.9° in three runs before,
            // 1.6-8.6° in six after; without a deadline arm6 recovered
            // worse so, 0.93° -> 1.25°).
            let last = std::mem::take(&mut self.result.params);
            let previous = std::mem::take(&mut self.previous);
            let nearer = self.resume
                || self.solver.budgeted()
                    && self
                        .silhouette_cost(&last, map)
                        .zip(self.silhouette_cost(&previous, map))
                        .is_some_and(|((l, _), (p, _))| l < p);
            self.seed
                .copy_from_slice(if nearer { &last } else { &previous });
            (self.result.params, self.previous) = (last, previous);
            let fit = self.fit_without_restarts(features, curves);
            let residual = self.feature_residual().unwrap_or(fit.0);
            let fit = (residual, fit.1, fit.2, fit.3);
            let fit = if self.solver.past_deadline() {
                fit
            } else {
                self.resolve_ambiguity(features, curves, map, fit)
            };
            self.resume = self.solver.past_deadline();
            if self.fits(fit.0, fit.1, fit.2) || self.resume {
                return fit;
            }
        }
        self.resume = false;
        let fit = self.reinitialise(features, curves);
        // The re-initialisation's fit, searched from as a tracked one is.
        let fit = match map {
            Some(map) if self.config.ambiguity_search && !self.solver.past_deadline() => {
                let residual = self.feature_residual().unwrap_or(fit.0);
                self.resolve_ambiguity(features, curves, map, (residual, fit.1, fit.2, fit.3))
            }
            _ => fit,
        };
        if self.fits(fit.0, fit.1, fit.2) {
            self.recovering = 0;
        }
        fit
    }

    /// The fit from a serial chain laid along `curves`
    /// ([`crate::walk`]), if it tracks and its axes are on the silhouette
    /// (within [`AMBIGUOUS_PX`]) with the limbs' widths read again at it.
    fn walk_fit(
        &mut self,
        features: &[Feature],
        curves: Option<&Graph>,
        map: &Map,
    ) -> Option<(f64, usize, usize, Status)> {
        // Once a frame: after a loss the recovery tries it first and the
        // searches after it would try it again from the same pose.
        if std::mem::replace(&mut self.walked, true) {
            return None;
        }
        let (walk, graph) = (self.walk.as_mut()?, curves?);
        self.seed.copy_from_slice(&self.previous);
        if !walk.seed(
            self.solver.model(),
            graph,
            self.config.gate_px,
            &mut self.seed,
        ) {
            return None;
        }
        let fit = self.fit_without_restarts(features, curves);
        let residual = self.feature_residual().unwrap_or(fit.0);
        if !self.fits(residual, fit.1, fit.2) {
            return None;
        }
        // The limbs' widths read again at this pose: after a gap they are
        // the widths of a frame long gone (arm6's, breathing, 9.1 px kept
        // against 6.8 drawn: the axes of a pose within 2° read 1.6 px
        // shallower than them), and the deficit would refuse it.
        self.widths_kept.copy_from(&self.widths);
        let fitted = std::mem::take(&mut self.solution.params);
        let model = self.solver.model();
        forward(model, &fitted, &mut self.frames);
        self.widths.reset();
        self.widths.update(model, &self.frames, map);
        let deficit = self.axis_deficits(&fitted, map);
        self.solution.params = fitted;
        if deficit.is_some_and(|(d, _)| d <= AMBIGUOUS_PX) {
            Some((residual, fit.1, fit.2, fit.3))
        } else {
            self.widths.copy_from(&self.widths_kept);
            None
        }
    }

    /// Re-initialisation seed k: the last pose, the initial pose, then
    /// poses spread inside the limits (deterministic).
    fn reinit_seed(&mut self, k: usize) {
        let model = self.solver.model();
        match k {
            0 => self.seed.copy_from_slice(&self.previous),
            1 => {
                for (s, j) in self.seed.iter_mut().zip(&model.joints) {
                    *s = j.initial;
                }
            }
            _ => {
                for (i, (s, j)) in self.seed.iter_mut().zip(&model.joints).enumerate() {
                    let u = (((k * 2654435761 + i * 40503) % 1000) as f64 + 0.5) / 1000.0;
                    let (lo, hi) = match j.kind {
                        JointKind::Revolute => (j.limits.0.max(-180.0), j.limits.1.min(180.0)),
                        JointKind::Prismatic => (self.previous[i], self.previous[i]),
                    };
                    *s = lo + u * (hi - lo);
                }
            }
        }
    }

    /// Re-initialisation: no gate, from the last pose, the initial one and
    /// seeds spread inside the limits; the fit that matches most effectors,
    /// then the smallest residual, is refined with the curves.
    fn reinitialise(
        &mut self,
        features: &[Feature],
        curves: Option<&Graph>,
    ) -> (f64, usize, usize, Status) {
        // A bounded search: the seeds, each with few restarts of its own
        // (a re-initialisation must fit in a frame or two, not seconds).
        let restarts = std::mem::replace(&mut self.solver.config.restarts, REINIT_RESTARTS);
        let mut best: Option<(usize, f64)> = None;
        // The last pose and the initial one first, then the spread seeds
        // from where the previous frame's search stopped.
        let (spread, start) = (REINIT_SEEDS - 2, self.next_seed);
        for i in 0..REINIT_SEEDS {
            // Past the deadline, one spread seed is still tried per frame
            // (the initial pose skipped for it), so that the search moves
            // on even when the last pose alone takes the whole budget.
            if i > 0 && self.solver.past_deadline() {
                if i > 2 {
                    break;
                }
                if i == 1 {
                    continue;
                }
            }
            let k = if i < 2 {
                i
            } else {
                self.next_seed = (start + i - 1) % spread;
                2 + (start + i - 2) % spread
            };
            self.reinit_seed(k);
            // Features alone first: the curves, matched from a wrong
            // pose without a gate, would pull bones onto other limbs.
            let (residual, eff, _, _) = self.fit_from_seed(features, None, 1e6);
            if best.is_none_or(|(be, br)| (eff, -residual) > (be, -br)) {
                best = Some((eff, residual));
                self.kept.copy_from_slice(&self.solution.params);
            }
        }
        // Then the usual fit, curves included, from the best of them.
        self.seed.copy_from_slice(&self.kept);
        let fit = self.fit_from_seed(features, curves, self.config.gate_px);
        self.solver.config.restarts = restarts;
        fit
    }

    /// A fit from `self.seed` without restarts (from frame to frame, a
    /// random seed is no better guess than the last pose).
    fn fit_without_restarts(
        &mut self,
        features: &[Feature],
        curves: Option<&Graph>,
    ) -> (f64, usize, usize, Status) {
        let restarts = std::mem::replace(&mut self.solver.config.restarts, 0);
        let fit = self.fit_from_seed(features, curves, self.config.gate_px);
        self.solver.config.restarts = restarts;
        fit
    }

    /// Tracks one frame's skeleton graph; the result is in `self.result`.
    pub fn track(&mut self, graph: &Graph) -> &TrackResult {
        self.track_with_map(graph, None)
    }

    /// How many frames the next one comes after the last (1: the next
    /// frame; more after frames dropped or a camera's stall, from their
    /// capture times): a continuous motion keeps each limb's identity
    /// through a contact, a gap does not ([`JUMP_SHARE`]). Holds until
    /// set again.
    pub fn elapsed(&mut self, frames: u32) {
        self.elapsed = frames.max(1);
    }

    /// Whether this frame follows the last one, and that one tracked: a
    /// continuous motion, which keeps each limb's identity and holds the
    /// limbs the skeleton stops showing.
    fn continuous(&self) -> bool {
        self.elapsed <= 1 && !self.lost
    }

    /// Tracks one frame's skeleton graph and, when given, the distance map
    /// it came from: the silhouette term then holds the model's capsules
    /// on the silhouette's outline ([`crate::silhouette`]).
    pub fn track_with_map(&mut self, graph: &Graph, map: Option<&Map>) -> &TrackResult {
        if let Some(search) = &mut self.search
            && search.take(&mut self.previous, &mut self.widths)
        {
            // The search thread found the figure in an earlier frame: on
            // from its pose, as from a tracked frame (no motion carried).
            self.carry_on();
        }
        let mut feats = std::mem::take(&mut self.features);
        features(graph, self.config.bend_deg, &mut feats);
        self.outline.samples.clear();
        if let Some(map) = map.filter(|_| self.config.silhouette_weight > 0.0) {
            // The silhouette's box: the skeleton's discs.
            let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
            for p in &graph.points {
                let (c, r) = (DVec2::new(p.x as f64, p.y as f64), p.radius as f64 + 2.0);
                lo = lo.min(c - r);
                hi = hi.max(c + r);
            }
            if lo.x <= hi.x {
                let lo = lo.max(DVec2::ZERO);
                self.outline.extract(
                    map,
                    (lo.x as usize, lo.y as usize),
                    (hi.x.max(0.0) as usize + 1, hi.y.max(0.0) as usize + 1),
                );
            }
        }
        self.track_inner(&feats, Some(graph), map);
        self.features = feats;
        if let Some(map) = map
            && self.result.tracked
        {
            let model = self.solver.model();
            forward(model, &self.result.params, &mut self.frames);
            self.widths.update(model, &self.frames, map);
        }
        if let Some(search) = &mut self.search {
            if self.result.tracked {
                search.tracked(&self.result.params);
            } else {
                search.offer(graph, map, &self.widths, self.scale);
            }
        }
        &self.result
    }

    /// Tracks one frame's features (and the curves they came from, if any,
    /// for the pivots that match no feature).
    pub fn track_features(&mut self, features: &[Feature], curves: Option<&Graph>) -> &TrackResult {
        self.track_inner(features, curves, None)
    }

    fn track_inner(
        &mut self,
        features: &[Feature],
        curves: Option<&Graph>,
        map: Option<&Map>,
    ) -> &TrackResult {
        self.walked = false;
        if let Some(g) = curves {
            self.curves.build(g);
        }
        let (residual, eff, piv, status) = if !self.lost {
            // The motion prior: from where the last frame's motion, carried
            // on, puts the pose (constant velocity), inside the limits.
            let k = self.config.velocity;
            for ((s, p), v) in self.seed.iter_mut().zip(&self.previous).zip(&self.velocity) {
                *s = p + k * v;
            }
            self.solver.model().clamp(&mut self.seed);
            let fit = self.fit_without_restarts(features, curves);
            let first = self.feature_residual().unwrap_or(fit.0);
            // With the silhouette, the ambiguity search looks for the
            // other minimum instead (where the axes leave the silhouette,
            // and from the moves that lead to it, not from the initial
            // pose): the same accuracy, at a third of the p99 time.
            let searched =
                self.config.ambiguity_search && map.is_some() && !self.outline.samples.is_empty();
            if first <= self.config.suspect_px || searched || self.solver.past_deadline() {
                fit
            } else {
                // A poor fit from the last pose may be a local minimum (a
                // limb left bent the wrong way after it touched another):
                // fit again from the initial pose, and take that fit only
                // if it matches as many effectors and is a good one. (The
                // full search of a re-initialisation, on every such frame,
                // costs ~10× a frame: not in the real-time budget.)
                self.first.copy_from_slice(&self.solution.params);
                self.reinit_seed(1); // the initial pose
                let again = self.fit_without_restarts(features, curves);
                let second = self.feature_residual().unwrap_or(again.0);
                // With the silhouette, the second fit must explain the
                // outline about as well as the first, within 0.5 px RMS (a
                // folded limb's other branch can match its ends and bends
                // better, and not its outline: arm3's was 4.2 px against
                // 0.6; two legs swapped explain it alike, and the refit
                // must still be free to swap them back).
                let (second_fit, first_fit) = (
                    std::mem::take(&mut self.solution.params),
                    std::mem::take(&mut self.first),
                );
                let outlines = self
                    .outline_residual(&second_fit)
                    .zip(self.outline_residual(&first_fit));
                (self.solution.params, self.first) = (second_fit, first_fit);
                let outline_ok = outlines.is_none_or(|(again, first)| again <= first + 0.5);
                if again.1 >= fit.1 && second < first.min(self.config.suspect_px) && outline_ok {
                    again
                } else {
                    self.seed.copy_from_slice(&self.first);
                    self.fit_without_restarts(features, curves)
                }
            }
        } else {
            self.recover(features, curves, map)
        };
        let (residual, eff, piv, status) = match map {
            Some(map)
                if self.config.ambiguity_search && !self.lost && !self.solver.past_deadline() =>
            {
                self.resolve_ambiguity(features, curves, map, (residual, eff, piv, status))
            }
            _ => (residual, eff, piv, status),
        };
        // The residual that decides a loss: over the ends and bends (the
        // junctions of a thick body sit off its pivots by design, and the
        // curve targets only hold bones onto the axes).
        let residual = self.feature_residual().unwrap_or(residual);
        // With the silhouette, a pose that does not explain its outline
        // is lost too, however well its ends and bends fit (after a gap,
        // a wrong pose can match them and not the outline): the next
        // frame re-initialises instead of carrying the wrong pose on.
        // With a deadline, a search cut before the axes are back on the
        // silhouette has not decided anything: the pose is its best so
        // far, reported searching, not tracked (after a gap such poses were
        // 20-50° off and reported tracked). The tracker itself goes on from
        // it as from a fit that tracks, so that the next frame's search
        // resumes where this one was cut (taking the loss path instead,
        // which starts each frame with a full fit, recovered worse: stick
        // figure after the gaps at 3 ms, 10-13° against 6°).
        let unresolved = match map {
            Some(map) if self.config.ambiguity_search && self.solver.past_deadline() => {
                let fitted = std::mem::take(&mut self.solution.params);
                let deficit = self.axis_deficits(&fitted, map);
                self.solution.params = fitted;
                deficit.is_some_and(|(d, _)| d > UNRESOLVED_PX)
            }
            _ => false,
        };
        let mut tracked = self.fits(residual, eff, piv);
        // Limbs the skeleton stops showing in a continuous motion (both
        // forearms folded over the torso and across each other: no end,
        // no bend, fewer than half the slots matched) are held by the
        // silhouette: the fit tracks when its outline is explained and
        // its axes lie on it, however few slots it matches. (Lost, the
        // recovery's search from the frame alone settled on a wrong pose,
        // 70–110° off.) After a gap the slots decide, as before.
        if !tracked
            && let Some(map) = map
            && self.continuous()
            && residual <= self.config.lost_px
        {
            let fitted = std::mem::take(&mut self.solution.params);
            let outline = self.outline_residual(&fitted);
            let deficit = self.axis_deficits(&fitted, map);
            self.solution.params = fitted;
            tracked = outline.is_some_and(|o| o <= self.config.lost_outline_px)
                && deficit.is_some_and(|(d, _)| d <= UNRESOLVED_PX);
        }
        let reported = tracked && !unresolved;
        let jump = self
            .solution
            .params
            .iter()
            .zip(&self.previous)
            .any(|(a, b)| (a - b).abs() > self.config.jump_deg);
        self.result.params.copy_from_slice(&self.solution.params);
        self.result.residual = residual;
        self.result.matched_pivots = piv;
        self.result.tracked = reported;
        self.result.jump = jump && !self.lost;
        self.result.status = status;
        self.result.cut = self.solver.cut();
        self.result.searching = !reported && (unresolved || self.lost && self.result.cut);
        self.result.confidence = if reported {
            (eff + piv) as f64 / self.slots.len().max(1) as f64
                * (1.0 - residual / self.config.lost_px).max(0.0)
        } else {
            0.0
        };
        // A jump (a gap in the frames, a limb that flipped) is no motion to
        // carry on, and no step carried on exceeds MAX_VELOCITY (a gap
        // shorter than a jump would be carried on whole).
        let steady = tracked && !self.lost && !jump;
        for ((v, new), old) in self
            .velocity
            .iter_mut()
            .zip(&self.solution.params)
            .zip(&self.previous)
        {
            *v = if steady {
                (new - old).clamp(-MAX_VELOCITY, MAX_VELOCITY)
            } else {
                0.0
            };
        }
        self.lost = !tracked;
        self.resume &= !tracked;
        if tracked {
            self.recovering = 0;
            self.previous.copy_from_slice(&self.solution.params);
        }
        &self.result
    }
}
