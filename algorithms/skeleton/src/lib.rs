//! Skeletons of binary shapes: topology-preserving extraction, spur
//! pruning, a vectorized graph, the Reeb graph of horizontal slices, and
//! shape categories from Reeb graphs.
//!
//! | module | what |
//! |---|---|
//! | [`topology`] | simple points, components and holes (8/4 connectivity) |
//! | [`thinning`] | `medial`, `zhang-suen`, `guo-hall` |
//! | [`graph`] | the skeleton graph, Ramer–Douglas–Peucker, spur pruning |
//! | [`reeb`] | the Reeb graph of horizontal slices, and its simplification |
//! | [`classify`] | Reeb-graph descriptors, their distance, nearest neighbour |
//! | [`fit`] | a graph made to fit a message by whole components |
//! | [`sampling`] | a coarser skeleton when the full one would not fit a time budget |
//!
//! Every function takes its buffers from the caller and a reusable
//! [`Scratch`]: a stream allocates nothing per frame once the buffers have
//! grown to the frame size.

pub mod classify;
pub mod fit;
pub mod graph;
pub mod reeb;
pub mod sampling;
pub mod thinning;
pub mod topology;

pub use graph::{Edge, Graph, Node, NodeKind, Point, Prune};
pub use skelstream_distmap::Mask;
pub use thinning::Method;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SkeletonError {
    #[error("unknown skeleton method `{0}` (expected medial, zhang-suen or guo-hall)")]
    UnknownMethod(String),
    #[error("{what} holds {got} values, the {width}x{height} mask needs {needed}")]
    Size {
        what: &'static str,
        width: usize,
        height: usize,
        needed: usize,
        got: usize,
    },
    #[error("invalid parameter {name} = {value}: {why}")]
    Parameter {
        name: &'static str,
        value: f64,
        why: &'static str,
    },
}

/// `what` holds `got` values where a `width × height` grid needs its pixels.
fn size_error(what: &'static str, width: usize, height: usize, got: usize) -> SkeletonError {
    SkeletonError::Size {
        what,
        width,
        height,
        needed: width * height,
        got,
    }
}

pub(crate) fn check_len(
    what: &'static str,
    width: usize,
    height: usize,
    got: usize,
) -> Result<(), SkeletonError> {
    if got != width * height {
        return Err(size_error(what, width, height, got));
    }
    Ok(())
}

/// Working memory, reused from frame to frame.
#[derive(Default, Debug)]
pub struct Scratch {
    pub(crate) pad: Vec<u8>,
    /// The foreground of `pad` (padded indices, raster order).
    pub(crate) skel: Vec<u32>,
    /// Radii of the foreground of `pad`, padded like it (0 elsewhere).
    pub(crate) rad: Vec<f32>,
    /// `medial`'s queue: the pixels by bucket, where each bucket starts,
    /// and the pixels put back in it.
    pub(crate) order: Vec<u32>,
    pub(crate) starts: Vec<u32>,
    pub(crate) fifo: Vec<u32>,
    pub(crate) list: Vec<u32>,
    /// The pixels removed since the clean-up's last pass (see
    /// [`thinning::clean_up`]).
    pub(crate) removed: Vec<u32>,
    pub(crate) marked: Vec<u32>,
    pub(crate) node_of: Vec<u32>,
    /// The graph's neighbourhood code of each skeleton pixel (padded).
    pub(crate) codes: Vec<u8>,
    pub(crate) stack: Vec<u32>,
    pub(crate) chain: Vec<u32>,
    pub(crate) keep: Vec<bool>,
    pub(crate) spurs: Vec<(f32, u32)>,
    pub(crate) budget: Vec<i64>,
    pub(crate) cluster: Vec<u32>,
    pub(crate) loops: Vec<u32>,
    /// Three rows of radii and two of maxima, for the ridge points.
    pub(crate) ridge: Vec<f32>,
}

impl Scratch {
    pub fn new() -> Self {
        Self::default()
    }
}

/// Everything a frame's skeleton needs: `[skeleton]` of the pipeline
/// config, every field optional (the default below).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    pub method: Method,
    /// Spurs shorter than this (px) or than `prune_relative` × the radius
    /// at their junction are pruned (see [`Prune`]).
    pub prune_min_length: f32,
    pub prune_relative: f32,
    /// Ends retracted down their strand out to the outline, so
    /// long as the old end lies within this many px of the new end's disk
    /// (see [`graph::Prune::end_tolerance`]; 0: none).
    pub prune_end_tolerance: f32,
    /// Ramer–Douglas–Peucker tolerance of the polylines, in pixels.
    pub tolerance: f32,
    /// The stage's time per frame, µs (received → published): a frame
    /// over it counts in the stage's `over_budget` (0: no budget).
    pub budget_us: u64,
}

impl Default for Params {
    /// Medial thinning; spurs shorter than 3 px or than 1.5 × the radius at
    /// their junction pruned; ends retracted within 2 px; polylines within
    /// 1 px. (The retraction, `skelstream demo --model stick-figure
    /// --boundary-noise P`: joint RMSE 1.44° → 0.73° at P = 0.02, 3.02° →
    /// 1.15° at 0.05, 13.1° → 2.32° at 0.1; the clean figure's 0.64°, every
    /// other preset's and the gray source's the same to the printed digit.)
    fn default() -> Self {
        Params {
            method: Method::Medial,
            prune_min_length: 3.0,
            prune_relative: 1.5,
            prune_end_tolerance: 2.0,
            tolerance: 1.0,
            budget_us: 0,
        }
    }
}

impl Params {
    pub fn prune(&self) -> Prune {
        Prune {
            min_length: self.prune_min_length,
            relative: self.prune_relative,
            end_tolerance: self.prune_end_tolerance,
        }
    }

    pub fn validate(&self) -> Result<(), SkeletonError> {
        let check = |name, v: f32| {
            if !v.is_finite() || v < 0.0 {
                return Err(SkeletonError::Parameter {
                    name,
                    value: v as f64,
                    why: "must be finite and >= 0",
                });
            }
            Ok(())
        };
        check("prune_min_length", self.prune_min_length)?;
        check("prune_relative", self.prune_relative)?;
        check("prune_end_tolerance", self.prune_end_tolerance)?;
        check("tolerance", self.tolerance)
    }
}

/// Extraction, pruning and vectorization of one frame: the skeleton pixels
/// into `out` (1 on the skeleton), the graph into `graph`. `dist` is the
/// shape's distance map (the radius of every pixel). Returns the number of
/// spurs pruned.
pub fn skeletonize(
    mask: &Mask,
    dist: &[f32],
    params: &Params,
    out: &mut [u8],
    graph: &mut Graph,
    scratch: &mut Scratch,
) -> Result<usize, SkeletonError> {
    params.validate()?;
    let (w, h) = (mask.width(), mask.height());
    check_len("distance map", w, h, dist.len())?;
    check_len("skeleton output", w, h, out.len())?;
    graph.width = w;
    graph.height = h;
    if w == 0 || h == 0 {
        graph.nodes.clear();
        graph.edges.clear();
        graph.points.clear();
        graph.pixels.clear();
        return Ok(0);
    }
    thinning::load_padded(mask, dist, scratch);
    thinning::thin_padded(params.method, w, scratch);
    let spurs = graph::prune(w, h, dist, params.prune(), params.tolerance, graph, scratch);
    thinning::store_padded(&scratch.pad, w, h, out);
    Ok(spurs)
}

/// The skeleton stage's step: the silhouette recovered from its `w × h`
/// distance map (foreground where the distance is positive) into `mask`,
/// then [`skeletonize`]. What `skelstream-skeleton` does with each
/// distance map it takes, and what `skelstream demo` and the benches call.
#[allow(clippy::too_many_arguments)]
pub fn skeletonize_distmap(
    dist: &[f32],
    (w, h): (usize, usize),
    params: &Params,
    mask: &mut [u8],
    out: &mut [u8],
    graph: &mut Graph,
    scratch: &mut Scratch,
) -> Result<usize, SkeletonError> {
    check_len("distance map", w, h, dist.len())?;
    check_len("mask", w, h, mask.len())?;
    for (o, &v) in mask.iter_mut().zip(dist) {
        *o = (v > 0.0) as u8;
    }
    let got = mask.len();
    let m = Mask::packed(mask, w, h).map_err(|_| size_error("mask", w, h, got))?;
    skeletonize(&m, dist, params, out, graph, scratch)
}

/// [`skeletonize_distmap`] of the distance map taken every `factor`
/// pixels along both axes (its values divided by `factor`, the distance
/// in the coarse grid's pixels): `factor²` times fewer pixels to thin, for
/// a frame that would not fit its time budget ([`sampling::Sampler`]).
/// The graph comes back in the full map's coordinates (coarse pixel
/// (x, y) is full pixel (x·factor, y·factor), radii and lengths scaled
/// back); `mask` and `out` need the coarse grid's pixels, at most the
/// full map's, and `out` holds the coarse skeleton. `factor` 1 is
/// [`skeletonize_distmap`] itself; `coarse` is reused from frame to frame.
#[allow(clippy::too_many_arguments)]
pub fn skeletonize_distmap_sampled(
    dist: &[f32],
    (w, h): (usize, usize),
    factor: usize,
    params: &Params,
    coarse: &mut Vec<f32>,
    mask: &mut [u8],
    out: &mut [u8],
    graph: &mut Graph,
    scratch: &mut Scratch,
) -> Result<usize, SkeletonError> {
    check_len("distance map", w, h, dist.len())?;
    // (An empty map has nothing to sample.)
    let f = if w == 0 || h == 0 { 1 } else { factor.max(1) };
    let (cw, ch) = (w.div_ceil(f), h.div_ceil(f));
    for (what, got) in [("mask", mask.len()), ("skeleton output", out.len())] {
        if got < cw * ch {
            return Err(size_error(what, cw, ch, got));
        }
    }
    let map: &[f32] = if f == 1 {
        dist
    } else {
        coarse.clear();
        let inv = 1.0 / f as f32;
        for row in dist.chunks_exact(w).step_by(f) {
            coarse.extend(row.iter().step_by(f).map(|&d| d * inv));
        }
        coarse
    };
    let spurs = skeletonize_distmap(
        map,
        (cw, ch),
        params,
        &mut mask[..cw * ch],
        &mut out[..cw * ch],
        graph,
        scratch,
    )?;
    if f > 1 {
        graph.scale_up(f, w, h);
    }
    Ok(spurs)
}

/// The graph of a skeleton image (nonzero = skeleton), with radii from `dist`.
pub fn graph_of(
    skeleton: &Mask,
    dist: &[f32],
    tolerance: f32,
    graph: &mut Graph,
    scratch: &mut Scratch,
) -> Result<(), SkeletonError> {
    let (w, h) = (skeleton.width(), skeleton.height());
    check_len("distance map", w, h, dist.len())?;
    thinning::load_padded(skeleton, dist, scratch);
    graph::build(w, h, dist, tolerance, graph, scratch);
    Ok(())
}
