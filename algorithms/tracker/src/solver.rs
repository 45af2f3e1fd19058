//! Inverse kinematics: the lecture's Jacobian pseudo-inverse (`pinv`) with
//! joint limits, and `dls`, `transpose`, `ccd` and the closed forms
//! (`analytic`) for comparison.
//!
//! `pinv`: E = target − f(Θ), J the analytic Jacobian (rows stacked per
//! target, weighted by √w), Λ = J⁺E with every singular value below
//! `sv_ratio · s₀` treated as zero (a closed form for a 2×n Jacobian, faer's
//! SVD for more rows). A joint whose θ + λ would leave its limits has its
//! column zeroed, J⁺ is recomputed and λ forced to 0, until no joint
//! would; it is released as soon as its step points back inside. The step
//! is scaled so that no angle moves more than `max_step_deg` (2°) and no
//! slide more than `max_step_px`. Stop when every target is within `eps`
//! pixels or after `max_iterations`; a stall (no progress for
//! `stall_iterations`) restarts from the best pose with the joints of the
//! missed targets drawn anew inside their limits, `restarts` times at most,
//! keeping the best. Every step is backtracked (halved until it lowers the
//! weighted squared error, the gradient step tried if it cannot), so the
//! descent is monotonic and an unreachable target settles on the
//! least-squares nearest pose without jitter.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::{ComputeEigenvectors, self_adjoint_evd, self_adjoint_evd_scratch};
use faer::linalg::svd::{ComputeSvdVectors, svd, svd_scratch};
use faer::{Mat, Par};
use glam::DVec2;

use skelstream_model::kinematics::{Frame, Point, ancestry, column, forward, point, rotate};
use skelstream_model::{JointKind, Model};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum SolverKind {
    /// Jacobian pseudo-inverse (truncated SVD), steps of at most 2°, limits
    /// by zeroing columns.
    #[default]
    Pinv,
    /// Damped least squares.
    Dls,
    /// Jacobian transpose.
    Transpose,
    /// Cyclic coordinate descent.
    Ccd,
    /// Closed forms for 2 and 3 rotations.
    Analytic,
}

impl SolverKind {
    pub const ALL: [SolverKind; 5] = [
        SolverKind::Pinv,
        SolverKind::Dls,
        SolverKind::Transpose,
        SolverKind::Ccd,
        SolverKind::Analytic,
    ];
    pub fn name(self) -> &'static str {
        match self {
            SolverKind::Pinv => "pinv",
            SolverKind::Dls => "dls",
            SolverKind::Transpose => "transpose",
            SolverKind::Ccd => "ccd",
            SolverKind::Analytic => "analytic",
        }
    }
}

impl std::str::FromStr for SolverKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        SolverKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                format!("unknown solver `{s}` (expected pinv, dls, transpose, ccd or analytic)")
            })
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    pub kind: SolverKind,
    /// Converged when every target is within this many pixels.
    pub eps: f64,
    /// Iterations per attempt.
    pub max_iterations: usize,
    /// Singular values below `sv_ratio × s₀` count as zero.
    pub sv_ratio: f64,
    pub max_step_deg: f64,
    pub max_step_px: f64,
    /// Damping of `dls`, in pixels.
    pub damping: f64,
    /// Attempts from other seeds after a stall.
    pub restarts: usize,
    /// Iterations without a gain of 1e-4 px in the error that make a stall.
    pub stall_iterations: usize,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            kind: SolverKind::Pinv,
            eps: 0.1,
            max_iterations: 200,
            sv_ratio: 0.005,
            max_step_deg: 2.0,
            max_step_px: 5.0,
            damping: 5.0,
            restarts: 32,
            stall_iterations: 12,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    Converged,
    MaxIterations,
    /// The targets cannot all be reached: the result is the least-squares
    /// nearest pose found.
    Unreachable,
    /// The Jacobian has no rank (every joint locked or without lever).
    Singular,
}

impl Status {
    pub fn name(self) -> &'static str {
        match self {
            Status::Converged => "converged",
            Status::MaxIterations => "max-iterations",
            Status::Unreachable => "unreachable",
            Status::Singular => "singular",
        }
    }
}

/// A target: a point of the model, where it should be, and its weight.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target {
    pub point: Point,
    pub position: DVec2,
    pub weight: f64,
    /// Zero for a point target. A unit vector makes it a line target: only
    /// the distance along `normal` counts, and the point is free to slide
    /// across it. This is the residual of chamfer matching: a bone point's
    /// distance to the skeleton's curve, the distance's gradient as normal.
    pub normal: DVec2,
}

impl Target {
    /// A point target.
    pub fn at(point: Point, position: DVec2, weight: f64) -> Self {
        Target {
            point,
            position,
            weight,
            normal: DVec2::ZERO,
        }
    }

    /// The error from the model's point at `p`: all of it for a point
    /// target, its component along the normal for a line target.
    #[inline]
    pub fn error(&self, p: DVec2) -> DVec2 {
        self.project(self.position - p)
    }

    /// `v`, or its component along the normal for a line target.
    #[inline]
    fn project(&self, v: DVec2) -> DVec2 {
        if self.normal == DVec2::ZERO {
            v
        } else {
            self.normal * self.normal.dot(v)
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Solution {
    pub params: Vec<f64>,
    /// The largest distance from a target point to its target, pixels.
    pub error: f64,
    pub iterations: usize,
    pub status: Status,
}

/// A solver for one model, with every buffer it needs: a solve allocates
/// nothing once the buffers have grown to the largest target count seen.
pub struct Solver {
    model: Model,
    pub config: Config,
    ancestry: Vec<u64>,
    frames: Vec<Frame>,
    q: Vec<f64>,
    cand: Vec<f64>,
    best: Vec<f64>,
    lambda: Vec<f64>,
    /// Jacobian, row-major m×n, and the weighted error.
    jac: Vec<f64>,
    err: Vec<f64>,
    active: Vec<bool>,
    /// Whether `frames` hold the forward kinematics of `q`.
    fk_of_q: bool,
    svd: SvdBuffers,
    seed_counter: u64,
    /// Iterating stops here (the frame's time budget): see
    /// [`Solver::set_deadline`].
    deadline: Option<std::time::Instant>,
    /// [`Solver::set_iteration_budget`], and the iterations made since.
    iteration_budget: Option<usize>,
    spent: usize,
    /// Whether a solve since [`Solver::set_deadline`] stopped at it.
    cut: bool,
}

struct SvdBuffers {
    m: usize,
    n: usize,
    a: Mat<f64>,
    s: Mat<f64>,
    u: Mat<f64>,
    v: Mat<f64>,
    mem: MemBuffer,
    /// The normal equations' buffers (n×n): JᵀJ, its eigenvalues and
    /// vectors, and JᵀE.
    ata: Mat<f64>,
    eig: Mat<f64>,
    vec: Mat<f64>,
    evd_mem: MemBuffer,
    gram: Vec<f64>,
    g: Vec<f64>,
}

impl SvdBuffers {
    fn new() -> Self {
        SvdBuffers {
            m: 0,
            n: 0,
            a: Mat::zeros(0, 0),
            s: Mat::zeros(0, 0),
            u: Mat::zeros(0, 0),
            v: Mat::zeros(0, 0),
            mem: MemBuffer::new(faer::dyn_stack::StackReq::EMPTY),
            ata: Mat::zeros(0, 0),
            eig: Mat::zeros(0, 0),
            vec: Mat::zeros(0, 0),
            evd_mem: MemBuffer::new(faer::dyn_stack::StackReq::EMPTY),
            gram: Vec::new(),
            g: Vec::new(),
        }
    }
    /// Buffers for an m×n Jacobian: they only grow (to the largest row
    /// count seen, in steps of 32 rows), so that a target count changing
    /// from frame to frame allocates nothing; the solve works on the top
    /// m rows.
    fn ensure(&mut self, m: usize, n: usize) {
        if self.n == n && self.m >= m {
            return;
        }
        let m = m.max(self.m).next_multiple_of(32);
        let k = m.min(n);
        self.a = Mat::zeros(m, n);
        self.s = Mat::zeros(k, k);
        self.u = Mat::zeros(m, k);
        self.v = Mat::zeros(n, k);
        self.mem = MemBuffer::new(svd_scratch::<f64>(
            m,
            n,
            ComputeSvdVectors::Thin,
            ComputeSvdVectors::Thin,
            Par::Seq,
            Default::default(),
        ));
        if self.n != n {
            self.ata = Mat::zeros(n, n);
            self.eig = Mat::zeros(n, n);
            self.vec = Mat::zeros(n, n);
            self.evd_mem = MemBuffer::new(self_adjoint_evd_scratch::<f64>(
                n,
                ComputeEigenvectors::Yes,
                Par::Seq,
                Default::default(),
            ));
            self.gram = vec![0.0; n * n];
            self.g = vec![0.0; n];
        }
        (self.m, self.n) = (m, n);
    }
}

impl Solver {
    pub fn new(model: Model, config: Config) -> Self {
        let n = model.dof();
        assert!(n <= 64, "models of up to 64 joints");
        Solver {
            ancestry: ancestry(&model),
            frames: vec![Frame::default(); n],
            q: vec![0.0; n],
            cand: vec![0.0; n],
            best: vec![0.0; n],
            lambda: vec![0.0; n],
            jac: Vec::new(),
            err: Vec::new(),
            active: vec![true; n],
            fk_of_q: false,
            svd: SvdBuffers::new(),
            seed_counter: 0,
            deadline: None,
            iteration_budget: None,
            spent: 0,
            cut: false,
            model,
            config,
        }
    }

    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Solves with `nominal` scaled by `s` from now on (in place).
    pub fn rescale(&mut self, nominal: &Model, s: f64) {
        self.model.scale_from(nominal, s);
        self.fk_of_q = false;
    }

    /// Sizes the buffers for up to `targets` targets at once, so that no
    /// solve of as many allocates (they grow on their own otherwise).
    pub fn reserve(&mut self, targets: usize) {
        let (m, n) = (2 * targets, self.model.dof());
        self.jac.reserve(m * n);
        self.err.reserve(m);
        self.svd.ensure(m, n);
    }

    /// Every solve from now on stops iterating at `deadline` (keeping the
    /// best pose found so far: each solve makes at least one iteration);
    /// `None`: no deadline. Clears [`Solver::cut`] and the iterations
    /// counted against [`Solver::set_iteration_budget`].
    pub fn set_deadline(&mut self, deadline: Option<std::time::Instant>) {
        self.deadline = deadline;
        self.cut = false;
        self.spent = 0;
    }

    /// A budget counted in iterations instead of time: past once the
    /// solves since the last [`Solver::set_deadline`] (or this call) have
    /// made `iterations` of them, as past a deadline. Deterministic, for
    /// tests of what a budget does (a time budget depends on the machine).
    pub fn set_iteration_budget(&mut self, iterations: Option<usize>) {
        self.iteration_budget = iterations;
        self.cut = false;
        self.spent = 0;
    }

    /// A deadline or an iteration budget is set.
    pub fn budgeted(&self) -> bool {
        self.deadline.is_some() || self.iteration_budget.is_some()
    }

    /// Whether the deadline has passed (or the iteration budget is spent).
    pub fn past_deadline(&self) -> bool {
        self.iteration_budget.is_some_and(|b| self.spent >= b)
            || self
                .deadline
                .is_some_and(|d| std::time::Instant::now() >= d)
    }

    /// Whether a solve since [`Solver::set_deadline`] stopped at the
    /// deadline before it converged or stalled.
    pub fn cut(&self) -> bool {
        self.cut
    }

    /// Solves from `seed` (clamped into the limits) into `out`.
    pub fn solve(&mut self, targets: &[Target], seed: &[f64], out: &mut Solution) {
        let n = self.model.dof();
        assert_eq!(seed.len(), n, "seed length");
        out.params.clear();
        out.params.extend_from_slice(seed);
        self.model.clamp(&mut out.params);
        if out.params.iter().any(|v| !v.is_finite()) {
            out.params.clear();
            out.params
                .extend(self.model.joints.iter().map(|j| j.initial));
        }
        if targets.is_empty() {
            out.error = 0.0;
            out.iterations = 0;
            out.status = Status::Converged;
            return;
        }
        match self.config.kind {
            SolverKind::Analytic => self.analytic(targets, out),
            _ => self.iterate(targets, out),
        }
        if out.params.iter().any(|v| !v.is_finite()) {
            // Never happens by construction; never let a NaN out either.
            out.params.clear();
            out.params.extend_from_slice(seed);
            self.model.clamp(&mut out.params);
            out.status = Status::Singular;
            out.error = error_at(&self.model, &mut self.frames, targets, &out.params);
        }
    }

    /// FK, the weighted error and the Jacobian (row-major, 2 rows per target).
    fn linearise(&mut self, targets: &[Target]) -> f64 {
        let n = self.model.dof();
        if !self.fk_of_q {
            forward(&self.model, &self.q, &mut self.frames);
            self.fk_of_q = true;
        }
        let m = 2 * targets.len();
        self.jac.clear();
        self.jac.resize(m * n, 0.0);
        self.err.clear();
        self.err.resize(m, 0.0);
        let mut worst = 0f64;
        for (k, t) in targets.iter().enumerate() {
            let (p, attached) = point(&self.model, &self.frames, t.point);
            let e = t.error(p);
            worst = worst.max(e.length());
            let sw = t.weight.max(0.0).sqrt();
            self.err[2 * k] = sw * e.x;
            self.err[2 * k + 1] = sw * e.y;
            let Some(a) = attached else { continue };
            let mut bits = self.ancestry[a];
            while bits != 0 {
                let i = bits.trailing_zeros() as usize;
                bits &= bits - 1;
                if !self.active[i] {
                    continue;
                }
                // A line target's rows see only the motion along its normal.
                let c = t.project(column(&self.model, &self.frames, i, p)) * sw;
                self.jac[2 * k * n + i] = c.x;
                self.jac[(2 * k + 1) * n + i] = c.y;
            }
        }
        worst
    }

    /// λ = J⁺E (truncated) or the damped form, into `self.lambda`; returns
    /// the largest singular value.
    fn step(&mut self, m: usize, damping: f64) -> f64 {
        let n = self.model.dof();
        self.lambda.iter_mut().for_each(|l| *l = 0.0);
        let factor = inverse(self.config.sv_ratio, damping);
        if m == 2 {
            // Closed form: the eigen-decomposition of J Jᵀ (2×2) gives the
            // singular values and left vectors; v_i = Jᵀu_i / s_i.
            let (r0, r1) = self.jac.split_at(n);
            let a = r0.iter().map(|x| x * x).sum::<f64>();
            let b = r0.iter().zip(r1).map(|(x, y)| x * y).sum::<f64>();
            let c = r1.iter().map(|y| y * y).sum::<f64>();
            let half = 0.5 * (a - c);
            let root = (half * half + b * b).sqrt();
            let (l1, l2) = (0.5 * (a + c) + root, (0.5 * (a + c) - root).max(0.0));
            let u1 = if b.abs() > 1e-300 {
                DVec2::new(l1 - c, b).normalize()
            } else if a >= c {
                DVec2::X
            } else {
                DVec2::Y
            };
            let u2 = DVec2::new(-u1.y, u1.x);
            let s0 = l1.sqrt();
            let e = DVec2::new(self.err[0], self.err[1]);
            for (u, l) in [(u1, l1), (u2, l2)] {
                let s = l.sqrt();
                let f = factor(s, s0);
                if f == 0.0 || s == 0.0 {
                    continue;
                }
                // v = Jᵀu / s, λ += f (u·E) v
                let coef = f * u.dot(e) / s;
                for i in 0..n {
                    self.lambda[i] += coef * (u.x * r0[i] + u.y * r1[i]);
                }
            }
            return s0;
        }
        self.svd.ensure(m, n);
        if m >= 2 * n {
            return self.step_normal(m, factor);
        }
        self.step_svd(m, factor)
    }

    /// The truncated pseudo-inverse step from faer's SVD of J.
    fn step_svd(&mut self, m: usize, factor: impl Fn(f64, f64) -> f64) -> f64 {
        let n = self.model.dof();
        let SvdBuffers {
            a, s, u, v, mem, ..
        } = &mut self.svd;
        for r in 0..m {
            for col in 0..n {
                a[(r, col)] = self.jac[r * n + col];
            }
        }
        let k = m.min(n);
        let ok = svd(
            a.as_ref().submatrix(0, 0, m, n),
            s.as_mut().submatrix_mut(0, 0, k, k).diagonal_mut(),
            Some(u.as_mut().submatrix_mut(0, 0, m, k)),
            Some(v.as_mut().submatrix_mut(0, 0, n, k)),
            Par::Seq,
            MemStack::new(mem),
            Default::default(),
        );
        if ok.is_err() {
            return 0.0;
        }
        let s0 = (0..k).map(|i| s[(i, i)]).fold(0.0, f64::max);
        for i in 0..k {
            let si = s[(i, i)];
            let f = factor(si, s0);
            if f == 0.0 {
                continue;
            }
            let ue: f64 = (0..m).map(|r| u[(r, i)] * self.err[r]).sum();
            for col in 0..n {
                self.lambda[col] += f * ue * v[(col, i)];
            }
        }
        s0
    }

    /// The same step from the normal equations, for a tall J (m ≥ 2n, as
    /// with an outline's many targets): J = U S Vᵀ gives JᵀJ = V S² Vᵀ
    /// and Uᵀ E = S⁻¹ Vᵀ (JᵀE), so the singular values and right vectors
    /// come from the n×n eigen-decomposition of JᵀJ, m n² / 2 operations
    /// to form, instead of an m×n SVD. The truncation at `sv_ratio · s₀`
    /// is unchanged (s² against `sv_ratio² · s₀²`, well above f64's
    /// rounding for the ratio of 0.005).
    fn step_normal(&mut self, m: usize, factor: impl Fn(f64, f64) -> f64) -> f64 {
        let n = self.model.dof();
        let SvdBuffers {
            ata,
            eig,
            vec,
            evd_mem,
            gram,
            g,
            ..
        } = &mut self.svd;
        gram.iter_mut().for_each(|x| *x = 0.0);
        g.iter_mut().for_each(|x| *x = 0.0);
        for (row, &e) in self.jac[..m * n].chunks_exact(n).zip(&self.err[..m]) {
            for (i, &ji) in row.iter().enumerate() {
                if ji == 0.0 {
                    continue;
                }
                g[i] += ji * e;
                for (acc, &jj) in gram[i * n..i * n + i + 1].iter_mut().zip(row) {
                    *acc += ji * jj;
                }
            }
        }
        for i in 0..n {
            for j in 0..=i {
                ata[(i, j)] = gram[i * n + j];
                ata[(j, i)] = gram[i * n + j];
            }
        }
        let ok = self_adjoint_evd(
            ata.as_ref(),
            eig.as_mut().diagonal_mut(),
            Some(vec.as_mut()),
            Par::Seq,
            MemStack::new(evd_mem),
            Default::default(),
        );
        if ok.is_err() {
            return 0.0;
        }
        let s0 = (0..n)
            .map(|i| eig[(i, i)].max(0.0))
            .fold(0.0, f64::max)
            .sqrt();
        for i in 0..n {
            let si = eig[(i, i)].max(0.0).sqrt();
            let f = factor(si, s0);
            if f == 0.0 || si == 0.0 {
                continue;
            }
            let vg: f64 = (0..n).map(|r| vec[(r, i)] * g[r]).sum();
            let coef = f * vg / si;
            for col in 0..n {
                self.lambda[col] += coef * vec[(col, i)];
            }
        }
        s0
    }

    /// λ = α JᵀE with α = ⟨E, JJᵀE⟩ / |JJᵀE|² (Buss): the gradient of the
    /// weighted squared error, scaled to the best step along it for the
    /// linearised problem. Returns |JJᵀE|.
    fn transpose_step(&mut self, m: usize) -> f64 {
        let n = self.model.dof();
        for i in 0..n {
            self.lambda[i] = (0..m).map(|r| self.jac[r * n + i] * self.err[r]).sum();
        }
        let (mut num, mut den) = (0.0, 0.0);
        for r in 0..m {
            let v: f64 = (0..n).map(|i| self.jac[r * n + i] * self.lambda[i]).sum();
            num += self.err[r] * v;
            den += v * v;
        }
        let alpha = if den > 0.0 { num / den } else { 0.0 };
        self.lambda.iter_mut().for_each(|l| *l *= alpha);
        den.sqrt()
    }

    /// Tries `q + λ`, then half and a quarter of it ([`HALVINGS`]), until
    /// the weighted squared error drops below `current`; then takes it
    /// into `q`.
    fn backtrack(&mut self, targets: &[Target], current: f64) -> bool {
        for _ in 0..HALVINGS {
            for ((c, q), l) in self.cand.iter_mut().zip(&self.q).zip(&self.lambda) {
                *c = q + l;
            }
            self.model.clamp(&mut self.cand);
            self.fk_of_q = false;
            if sse(&self.model, &mut self.frames, targets, &self.cand) < current {
                // The frames now hold the kinematics of the pose taken.
                self.q.copy_from_slice(&self.cand);
                self.fk_of_q = true;
                return true;
            }
            self.lambda.iter_mut().for_each(|l| *l *= 0.5);
        }
        false
    }

    /// Scales λ so that no joint moves more than the step limits.
    fn clamp_step(&mut self) {
        let mut scale = 1.0f64;
        for (l, j) in self.lambda.iter().zip(&self.model.joints) {
            let max = match j.kind {
                JointKind::Revolute => self.config.max_step_deg,
                JointKind::Prismatic => self.config.max_step_px,
            };
            if l.abs() > max {
                scale = scale.min(max / l.abs());
            }
        }
        if scale < 1.0 {
            self.lambda.iter_mut().for_each(|l| *l *= scale);
        }
    }

    /// One iteration of the Jacobian methods from `self.q`: returns the
    /// error before the step and the largest singular value.
    fn jacobian_iteration(&mut self, targets: &[Target]) -> (f64, f64) {
        let n = self.model.dof();
        let m = 2 * targets.len();
        self.active.iter_mut().for_each(|a| *a = true);
        let damping = if self.config.kind == SolverKind::Dls {
            self.config.damping
        } else {
            0.0
        };
        let mut first_s0 = None;
        loop {
            let error = self.linearise(targets);
            let s0 = match self.config.kind {
                SolverKind::Transpose => self.transpose_step(m),
                _ => self.step(m, damping),
            };
            let s0 = *first_s0.get_or_insert(s0);
            // The step as it will be taken, then the joints it would take
            // out of their limits: zero their columns and solve again.
            self.clamp_step();
            let mut changed = false;
            for i in 0..n {
                let (lo, hi) = self.model.joints[i].limits;
                let next = self.q[i] + self.lambda[i];
                if self.active[i] && (next < lo || next > hi) && self.lambda[i] != 0.0 {
                    self.active[i] = false;
                    changed = true;
                }
            }
            if !changed {
                for i in 0..n {
                    if !self.active[i] {
                        self.lambda[i] = 0.0;
                    }
                }
                return (error, s0);
            }
        }
    }

    /// One CCD sweep, last joint first.
    fn ccd_sweep(&mut self, targets: &[Target]) {
        let n = self.model.dof();
        for i in (0..n).rev() {
            forward(&self.model, &self.q, &mut self.frames);
            let f = self.frames[i];
            let (mut cross, mut dot, mut slide, mut wsum) = (0.0, 0.0, 0.0, 0.0);
            let axis = rotate(self.model.joints[i].axis, f.parent_angle);
            for t in targets {
                let (p, attached) = point(&self.model, &self.frames, t.point);
                let Some(a) = attached else { continue };
                if self.ancestry[a] & (1 << i) == 0 {
                    continue;
                }
                let goal = p + t.error(p);
                let (r, g) = (p - f.pivot, goal - f.pivot);
                cross += t.weight * r.perp_dot(g);
                dot += t.weight * r.dot(g);
                slide += t.weight * (goal - p).dot(axis);
                wsum += t.weight;
            }
            if wsum == 0.0 {
                continue;
            }
            let delta = match self.model.joints[i].kind {
                JointKind::Revolute => cross.atan2(dot).to_degrees(),
                JointKind::Prismatic => slide / wsum,
            };
            let (lo, hi) = self.model.joints[i].limits;
            self.q[i] = (self.q[i] + delta).clamp(lo, hi);
        }
    }

    /// The next seed after a stall: the best pose so far, with the joints
    /// that move only the targets still missed (not those already reached)
    /// drawn anew inside their limits, so that one limb stuck on the wrong
    /// side of a limit is retried without losing the others; all the joints
    /// of the missed targets when they share every joint, and every joint
    /// when no target is reached. Deterministic.
    fn restart_seed(&mut self, targets: &[Target], attempt: usize) {
        forward(&self.model, &self.best, &mut self.frames);
        self.fk_of_q = false;
        let (mut missed, mut reached) = (0u64, 0u64);
        for t in targets {
            let (p, attached) = point(&self.model, &self.frames, t.point);
            let bits = attached.map_or(0, |a| self.ancestry[a]);
            if t.error(p).length() >= self.config.eps {
                missed |= bits;
            } else {
                reached |= bits;
            }
        }
        let mut redraw = missed & !reached;
        if redraw == 0 {
            redraw = if missed != 0 { missed } else { u64::MAX };
        }
        self.q.copy_from_slice(&self.best);
        self.seed_counter = self.seed_counter.wrapping_add(1);
        let mut x = 0x9e3779b97f4a7c15u64.wrapping_mul(attempt as u64 + 1) ^ self.seed_counter;
        for (i, (q, j)) in self.q.iter_mut().zip(&self.model.joints).enumerate() {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            if redraw & (1 << i) == 0 {
                continue;
            }
            let u = (x >> 11) as f64 / (1u64 << 53) as f64;
            let (lo, hi) = j.limits;
            let (lo, hi) = match j.kind {
                JointKind::Revolute => (lo.max(-180.0), hi.min(180.0)),
                JointKind::Prismatic => (lo.max(j.initial - 200.0), hi.min(j.initial + 200.0)),
            };
            *q = lo + u * (hi - lo);
        }
    }

    fn iterate(&mut self, targets: &[Target], out: &mut Solution) {
        let eps = self.config.eps;
        self.fk_of_q = false;
        self.q.copy_from_slice(&out.params);
        self.best.copy_from_slice(&out.params);
        let mut best_sse = f64::INFINITY;
        let mut total = 0;
        let mut status = Status::MaxIterations;
        let mut at_minimum = false;
        let mut singular = false;
        'attempts: for attempt in 0..=self.config.restarts {
            if attempt > 0 {
                self.restart_seed(targets, attempt);
            }
            let (mut last_gain_err, mut since_gain) = (f64::INFINITY, 0);
            for it in 0..self.config.max_iterations {
                if (it > 0 || attempt > 0) && self.past_deadline() {
                    self.cut = true;
                    break 'attempts;
                }
                self.spent += 1;
                let (error, s0) = if self.config.kind == SolverKind::Ccd {
                    (
                        error_at(&self.model, &mut self.frames, targets, &self.q),
                        1.0,
                    )
                } else {
                    self.jacobian_iteration(targets)
                };
                // The best pose is the least-squares one (they agree once
                // every target is reached; with targets that cannot all be,
                // the least-squares nearest pose is the answer).
                let wsse: f64 = if self.config.kind == SolverKind::Ccd {
                    sse(&self.model, &mut self.frames, targets, &self.q)
                } else {
                    self.err.iter().map(|e| e * e).sum()
                };
                if wsse < best_sse {
                    best_sse = wsse;
                    self.best.copy_from_slice(&self.q);
                }
                if error < eps {
                    status = Status::Converged;
                    break 'attempts;
                }
                total += 1;
                singular = s0 < 1e-9;
                if self.config.kind == SolverKind::Ccd {
                    self.ccd_sweep(targets);
                } else {
                    // Backtracking: a step is taken only if it lowers the
                    // weighted squared error, halved until it does; if the
                    // method's own step cannot, the gradient step (which
                    // can, unless the pose is a least-squares minimum) is
                    // tried. Near a singular pose, such as an arm stretched
                    // toward a target out of reach, the full step
                    // overshoots: this keeps the descent monotonic, so the
                    // pose settles on the nearest one instead of jittering.
                    // The weighted squared error at q, from the linearisation.
                    let current: f64 = self.err.iter().map(|e| e * e).sum();
                    let mut accepted = self.backtrack(targets, current);
                    if !accepted {
                        self.linearise(targets);
                        self.transpose_step(2 * targets.len());
                        self.clamp_step();
                        accepted = self.backtrack(targets, current);
                    }
                    // No step lowers the error: a least-squares minimum
                    // (with the limits), or no rank at all.
                    if !accepted {
                        at_minimum = !singular;
                        break;
                    }
                }
                if error < last_gain_err - 1e-4 {
                    (last_gain_err, since_gain) = (error, 0);
                } else {
                    since_gain += 1;
                    if since_gain >= self.config.stall_iterations {
                        at_minimum = true;
                        break;
                    }
                }
            }
        }
        out.params.copy_from_slice(&self.best);
        out.error = error_at(&self.model, &mut self.frames, targets, &self.best);
        out.iterations = total;
        out.status = if status == Status::Converged || out.error < eps {
            Status::Converged
        } else if singular && !at_minimum {
            Status::Singular
        } else if at_minimum {
            Status::Unreachable
        } else {
            Status::MaxIterations
        };
    }

    /// Closed forms for a serial chain of 2 or 3 revolute joints from the
    /// base with one effector on the last: both elbow solutions, the one
    /// within the limits nearest the seed. With 3 joints the end's
    /// orientation is the extra parameter: the seed's first, then further
    /// and further from it (1° steps) until a solution fits the limits.
    fn analytic(&mut self, targets: &[Target], out: &mut Solution) {
        let m = &self.model;
        let n = m.dof();
        let chain = (n == 2 || n == 3)
            && m.joints
                .iter()
                .enumerate()
                .all(|(i, j)| j.kind == JointKind::Revolute && j.parent == i.checked_sub(1))
            && targets.len() == 1
            && matches!(targets[0].point, Point::Effector(e) if m.effectors[e].joint == n - 1);
        if !chain {
            // No closed form for this model or target set: iterate.
            let kind = self.config.kind;
            self.config.kind = SolverKind::Pinv;
            self.iterate(targets, out);
            self.config.kind = kind;
            return;
        }
        let Point::Effector(e) = targets[0].point else {
            unreachable!()
        };
        let off = m.effectors[e].offset;
        let goal = rotate(targets[0].position - m.base_position, -m.base_angle);
        let seed = out.params.clone();
        let mut best: Option<(f64, Vec<f64>, bool)> = None; // (distance to seed, params, reachable)
        let consider = |q: Vec<f64>, reach: bool, best: &mut Option<(f64, Vec<f64>, bool)>| {
            let inside = q
                .iter()
                .zip(&m.joints)
                .all(|(v, j)| *v >= j.limits.0 - 1e-9 && *v <= j.limits.1 + 1e-9);
            if !inside {
                return;
            }
            let d: f64 = q.iter().zip(&seed).map(|(a, b)| (wrap(a - b)).abs()).sum();
            if best
                .as_ref()
                .is_none_or(|b| (reach && !b.2) || (reach == b.2 && d < b.0))
            {
                *best = Some((d, q, reach));
            }
        };
        if n == 2 {
            let (a1, a2) = (m.joints[0].link, m.joints[1].link + off);
            for (q, reach) in two_link(a1, a2, goal) {
                consider(q.to_vec(), reach, &mut best);
            }
        } else {
            let (a1, a2, a3) = (m.joints[0].link, m.joints[1].link, m.joints[2].link + off);
            let psi0 = seed.iter().sum::<f64>();
            for k in 0..=180 {
                for sign in [1.0, -1.0] {
                    let psi = (psi0 + sign * k as f64).to_radians();
                    let wrist = goal - rotate(a3, psi);
                    for (q2, reach) in two_link(a1, a2, wrist) {
                        let q = [q2[0], q2[1], wrap(psi.to_degrees() - q2[0] - q2[1])];
                        consider(
                            q.iter().zip(&seed).map(|(v, s)| s + wrap(v - s)).collect(),
                            reach,
                            &mut best,
                        );
                    }
                }
                if best.as_ref().is_some_and(|b| b.2) {
                    break;
                }
            }
        }
        match &best {
            Some((_, q, _)) => out.params.copy_from_slice(q),
            None => self.model.clamp(&mut out.params),
        }
        out.iterations = 1;
        out.error = error_at(&self.model, &mut self.frames, targets, &out.params);
        out.status = if out.error < self.config.eps {
            Status::Converged
        } else if best.is_some() {
            Status::Unreachable
        } else {
            Status::MaxIterations
        };
    }
}

/// The weighted sum of squared target distances for `params`.
/// What a singular value `s` becomes in the step (the largest being
/// `s0`): 1/s above `ratio · s0`, else 0 (the truncated pseudo-inverse),
/// or s / (s² + d²) with a damping `d` > 0.
fn inverse(ratio: f64, damping: f64) -> impl Fn(f64, f64) -> f64 + Copy {
    move |s: f64, s0: f64| {
        if damping > 0.0 {
            s / (s * s + damping * damping)
        } else if s > ratio * s0 && s > 1e-12 {
            1.0 / s
        } else {
            0.0
        }
    }
}

fn sse(model: &Model, frames: &mut [Frame], targets: &[Target], params: &[f64]) -> f64 {
    forward(model, params, frames);
    targets
        .iter()
        .map(|t| t.weight * t.error(point(model, frames, t.point).0).length_squared())
        .sum()
}

/// The largest target distance for `params`.
fn error_at(model: &Model, frames: &mut [Frame], targets: &[Target], params: &[f64]) -> f64 {
    forward(model, params, frames);
    targets
        .iter()
        .map(|t| t.error(point(model, frames, t.point).0).length())
        .fold(0.0, f64::max)
}

/// The steps a line search tries: λ, λ/2, λ/4. Smaller ones are the
/// end of a fit: where neither the method's step nor the gradient's
/// lowers the error by a quarter of it, the fit stops there. Twelve
/// halvings (down to λ/4096) spent 6.1 error evaluations an iteration
/// on the stick figure, most of them to prove that no step lowers it
/// (12 for the method's step and 12 for the gradient's at the end of every
/// fit); three spend 2.1. The tracker's compute p50 on the tracking
/// bench, every model and sequence without a budget: 9 % (the stick
/// figure as drawn, 849 → 776 µs) to 62 % lower (arm3 with 5 % dropped,
/// 387 → 146 µs); every accuracy figure of the bench, the demo and the
/// tracking tests is the same to the printed digit.
const HALVINGS: usize = 3;

/// An angle difference in degrees, into (−180, 180].
fn wrap(d: f64) -> f64 {
    let r = d.rem_euclid(360.0);
    if r > 180.0 { r - 360.0 } else { r }
}

/// The two elbow solutions (θ1, θ2 in degrees) placing `a1` then `a2` (each
/// in its joint's frame) at `goal` (in the base frame), and whether the goal
/// is in reach (if not, the stretched or folded pose nearest it).
fn two_link(a1: DVec2, a2: DVec2, goal: DVec2) -> [([f64; 2], bool); 2] {
    let (l1, l2) = (a1.length(), a2.length());
    let (al1, al2) = (a1.y.atan2(a1.x), a2.y.atan2(a2.x));
    let d2 = goal.length_squared();
    let c = if l1 > 0.0 && l2 > 0.0 {
        (d2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    } else {
        1.0
    };
    let reach = (-1.0 - 1e-12..=1.0 + 1e-12).contains(&c);
    let c = c.clamp(-1.0, 1.0);
    let gamma = goal.y.atan2(goal.x);
    [1.0, -1.0].map(|sign| {
        let b2 = sign * c.acos();
        let b1 = gamma - (l2 * b2.sin()).atan2(l1 + l2 * b2.cos());
        // β1 = θ1 + α1 and β2 = θ2 + α2 − α1.
        let t1 = wrap((b1 - al1).to_degrees());
        let t2 = wrap((b2 - al2 + al1).to_degrees());
        ([t1, t2], reach)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The normal equations' step is the SVD's: on random Jacobians, tall
    /// and rank-deficient (a column of zeros: a locked joint; two equal
    /// columns: no rank between them), truncated and damped.
    #[test]
    fn the_normal_equations_give_the_svds_step() {
        let model = Model::preset("stick-figure").unwrap();
        let n = model.dof();
        let mut solver = Solver::new(model, Config::default());
        let mut state = 0x9e3779b97f4a7c15u64;
        let mut rand = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for (m, damping) in [(2 * n, 0.0), (100, 0.0), (321, 0.0), (100, 5.0)] {
            solver.jac = (0..m * n).map(|_| rand() * 40.0).collect();
            for r in 0..m {
                solver.jac[r * n + 3] = 0.0;
                solver.jac[r * n + 5] = solver.jac[r * n + 4];
            }
            solver.err = (0..m).map(|_| rand() * 10.0).collect();
            solver.svd.ensure(m, n);
            let factor = inverse(solver.config.sv_ratio, damping);
            solver.lambda.iter_mut().for_each(|l| *l = 0.0);
            let s_svd = solver.step_svd(m, factor);
            let by_svd = solver.lambda.clone();
            solver.lambda.iter_mut().for_each(|l| *l = 0.0);
            let s_normal = solver.step_normal(m, factor);
            assert!(
                (s_svd - s_normal).abs() < 1e-9 * s_svd,
                "{s_svd} {s_normal}"
            );
            let scale = by_svd.iter().map(|x| x.abs()).fold(0.0, f64::max);
            for (a, b) in by_svd.iter().zip(&solver.lambda) {
                assert!(
                    (a - b).abs() < 1e-8 * scale,
                    "m {m}: {by_svd:?}\n{:?}",
                    solver.lambda
                );
            }
        }
    }
}
