//! A model drawn as the synthetic source draws it, through the real EDT
//! and skeleton, in one set of reused buffers: the frames the tracking
//! tests, the calibration tests and the no-allocation test track.

use skelstream_distmap::{Mask, Method, Scratch as DistScratch, Spacing, distance_map};
use skelstream_model::Model;
use skelstream_model::kinematics::Frame;
use skelstream_skeleton::{Graph, Params, Scratch, skeletonize};
use skelstream_source::cleanup::{Cleaner, Cleanup};
use skelstream_source::synthetic::{boundary_noise, render};

use crate::silhouette::Map;

pub struct Rendered {
    width: usize,
    height: usize,
    mask: Vec<u8>,
    dist: Vec<f32>,
    skel: Vec<u8>,
    graph: Graph,
    scratch: Scratch,
    dist_scratch: DistScratch,
    frames: Vec<Frame>,
    /// `[source] boundary_noise`: the probability and seed, the frames
    /// drawn so far, the noise's scratch.
    noise: (f64, u64),
    drawn: usize,
    noise_scratch: Vec<u8>,
    /// `[source.cleanup]`, if any.
    cleaner: Option<Cleaner>,
}

impl Rendered {
    /// Buffers for `width × height` frames.
    pub fn new(width: usize, height: usize) -> Self {
        Rendered {
            width,
            height,
            mask: vec![0; width * height],
            dist: vec![0.0; width * height],
            skel: vec![0; width * height],
            graph: Graph::default(),
            scratch: Scratch::new(),
            dist_scratch: DistScratch::new(),
            frames: Vec::new(),
            noise: (0.0, 0),
            drawn: 0,
            noise_scratch: Vec::new(),
            cleaner: None,
        }
    }

    /// Every frame's silhouette cleaned as the synthetic source cleans it
    /// with `[source.cleanup]` (after the boundary noise).
    pub fn with_cleanup(mut self, cleanup: Cleanup) -> Self {
        self.cleaner =
            (!cleanup.is_identity()).then(|| Cleaner::new(cleanup, self.width, self.height, None));
        self
    }

    /// Every frame's outline ragged as the synthetic source draws it with
    /// `[source] boundary_noise = p`: each outline pixel flipped with
    /// probability `p`, seeded by `seed` and the number of frames drawn
    /// before it.
    pub fn with_boundary_noise(mut self, p: f64, seed: u64) -> Self {
        self.noise = (p, seed);
        self.noise_scratch = Vec::with_capacity(if p > 0.0 { self.width * self.height } else { 0 });
        self
    }

    /// `model` drawn at `params` with limb radii `radii` (with the boundary
    /// noise and the clean-up, if any): its skeleton graph (default
    /// skeleton parameters) and its distance map (EDT).
    pub fn frame(&mut self, model: &Model, params: &[f64], radii: &[f64]) -> (&Graph, Map<'_>) {
        let (w, h) = (self.width, self.height);
        self.frames.resize(model.dof(), Frame::default());
        render(model, params, radii, &mut self.frames, &mut self.mask, w, h);
        let ((p, seed), t) = (self.noise, self.drawn);
        boundary_noise(&mut self.mask, w, h, p, seed, t, &mut self.noise_scratch);
        if let Some(c) = &mut self.cleaner {
            c.apply(&mut self.mask);
        }
        self.drawn += 1;
        let mask = Mask::packed(&self.mask, w, h).expect("a mask of the buffers' size");
        distance_map(
            Method::Edt,
            &mask,
            Spacing::UNIT,
            &mut self.dist,
            &mut self.dist_scratch,
        )
        .expect("an EDT of the buffers' size");
        skeletonize(
            &mask,
            &self.dist,
            &Params::default(),
            &mut self.skel,
            &mut self.graph,
            &mut self.scratch,
        )
        .expect("a skeleton of the buffers' size");
        let map = Map::new(&self.dist, w, h).expect("a map of the buffers' size");
        (&self.graph, map)
    }
}
