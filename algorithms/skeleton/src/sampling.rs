//! A skeleton within a time budget: the stage's own cost per foreground
//! pixel, measured frame by frame, decides whether a frame is thinned at
//! full resolution or on its distance map sampled every 2 or 4 pixels
//! ([`crate::skeletonize_distmap_sampled`]), so that a frame too large or
//! too dense for the budget costs a quarter or a sixteenth of the work
//! instead of overrunning it. The skeleton's time is close to linear in
//! the foreground it thins (the bench's scaling plot), which is what the
//! estimate assumes.
//!
//! A factor is only measured on the frames it thins. A finer factor set
//! aside on one slow measurement (a frame whose thread was preempted)
//! would otherwise stay aside for good on a stream of frames of one size.
//! So a finer factor not used for [`PROBE_AFTER`] frames is tried again on
//! a frame it is predicted to fit within the whole budget (not only the
//! planned share), and that frame's cost replaces its stale estimate. The
//! prediction takes the lower of its stale cost per pixel and the current
//! factor's fresh one: a frame ten times slower than the rest would
//! otherwise leave an estimate over the budget, never tried again.
//! Frames of fewer than [`MIN_OBSERVED`] thinned pixels teach nothing:
//! their time is the frame-wide passes, not the thinning.

/// The sampling factors tried, finest first.
pub const FACTORS: [usize; 3] = [1, 2, 4];

/// The share of the budget a frame is planned to take (the rest is the
/// estimate's error and the message's writing).
const PLAN: f64 = 0.8;

/// The cost per foreground pixel assumed before a factor was measured:
/// a textured 1280×720 mask here takes ~30 ms for ~430 000 foreground
/// pixels (release build).
const PRIOR_NS_PER_PX: f64 = 70.0;

/// Weight of the newest frame in each factor's running cost.
const ALPHA: f64 = 0.2;

/// Mean deviations of the cost per pixel added to its mean when a frame
/// is planned: frames of one factor vary (a CPU shared with the other
/// stages), and a plan on the mean alone overruns on the slower half.
const SPREAD: f64 = 2.0;

/// Frames after which a factor's estimate is stale: the next frame it
/// fits within the budget is thinned at it again (a second at 60 fps).
pub const PROBE_AFTER: u32 = 60;

/// Thinned pixels below which a frame's time does not update the cost.
pub const MIN_OBSERVED: usize = 1024;

/// Chooses each frame's sampling factor from its foreground pixel count
/// and the running cost per thinned pixel of each factor.
#[derive(Clone, Debug)]
pub struct Sampler {
    budget_ns: f64,
    ns_per_px: [f64; FACTORS.len()],
    /// The running mean deviation of each factor's cost per pixel.
    dev_per_px: [f64; FACTORS.len()],
    /// Frames measured (of [`MIN_OBSERVED`] thinned pixels or more) since
    /// each factor last measured one ([`PROBE_AFTER`] before its first:
    /// the prior is as stale as an old measurement).
    unused: [u32; FACTORS.len()],
    frames: [u64; FACTORS.len()],
}

impl Sampler {
    /// `budget_us` 0: no budget, every frame at full resolution.
    pub fn new(budget_us: u64) -> Self {
        Sampler {
            budget_ns: budget_us as f64 * 1000.0,
            ns_per_px: [PRIOR_NS_PER_PX; FACTORS.len()],
            dev_per_px: [0.0; FACTORS.len()],
            unused: [PROBE_AFTER; FACTORS.len()],
            frames: [0; FACTORS.len()],
        }
    }

    /// Whether there is a budget (without one, every frame is at full
    /// resolution and its foreground need not be counted).
    pub fn has_budget(&self) -> bool {
        self.budget_ns > 0.0
    }

    /// The frames observed at each factor of [`FACTORS`].
    pub fn frames(&self) -> [u64; FACTORS.len()] {
        self.frames
    }

    /// The factor for a frame of `foreground` pixels: the finest whose
    /// predicted time (at its mean cost per pixel plus [`SPREAD`] mean
    /// deviations) fits the planned share of the budget (the coarsest
    /// when none does); or, once its estimate is stale, the next finer
    /// one when it fits the whole budget at the lower of its cost per
    /// pixel and the chosen factor's.
    pub fn factor(&self, foreground: usize) -> usize {
        if self.budget_ns <= 0.0 {
            return 1;
        }
        let thinned = |i: usize| (foreground / (FACTORS[i] * FACTORS[i])) as f64;
        let fits = (0..FACTORS.len())
            .find(|&i| {
                (self.ns_per_px[i] + SPREAD * self.dev_per_px[i]) * thinned(i)
                    <= PLAN * self.budget_ns
            })
            .unwrap_or(FACTORS.len() - 1);
        let probe = fits.checked_sub(1).filter(|&i| {
            let cost = self.ns_per_px[i].min(self.ns_per_px[fits]);
            self.unused[i] >= PROBE_AFTER && cost * thinned(i) <= self.budget_ns
        });
        FACTORS[probe.unwrap_or(fits)]
    }

    /// Learns from a frame of `foreground` pixels thinned at `factor` in
    /// `elapsed_ns`: a running average, or the frame's own cost when the
    /// factor's estimate was stale (a frame of fewer than
    /// [`MIN_OBSERVED`] thinned pixels is only counted).
    pub fn observe(&mut self, factor: usize, foreground: usize, elapsed_ns: u64) {
        let Some(i) = FACTORS.iter().position(|&f| f == factor) else {
            return;
        };
        self.frames[i] += 1;
        let px = foreground / (factor * factor);
        if px < MIN_OBSERVED {
            return;
        }
        let cost = elapsed_ns as f64 / px as f64;
        if self.unused[i] >= PROBE_AFTER {
            (self.ns_per_px[i], self.dev_per_px[i]) = (cost, 0.0);
        } else {
            let dev = (cost - self.ns_per_px[i]).abs();
            self.dev_per_px[i] = (1.0 - ALPHA) * self.dev_per_px[i] + ALPHA * dev;
            self.ns_per_px[i] = (1.0 - ALPHA) * self.ns_per_px[i] + ALPHA * cost;
        }
        for (j, n) in self.unused.iter_mut().enumerate() {
            *n = if j == i { 0 } else { n.saturating_add(1) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// No budget: full resolution whatever the frame. A budget: the finest
    /// factor whose predicted time fits; learning a slower cost moves a
    /// frame to a coarser factor, a faster one back.
    /// Seen failing with the prediction on `foreground` instead of the
    /// pixels left after sampling (every dense frame at factor 4).
    #[test]
    fn the_finest_factor_that_fits_the_budget() {
        assert_eq!(Sampler::new(0).factor(10_000_000), 1);
        let mut s = Sampler::new(6000);
        // 4.8 ms planned at 70 ns per pixel: 68 571 pixels.
        assert_eq!(s.factor(60_000), 1);
        assert_eq!(s.factor(200_000), 2);
        assert_eq!(s.factor(1_000_000), 4);
        assert_eq!(s.factor(100_000_000), 4);
        // Full resolution measured at 140 ns per pixel: 60 000 no longer fits.
        s.observe(1, 60_000, 8_400_000);
        assert_eq!(s.factor(60_000), 2);
        // ...and 35 ns per pixel: it fits again after a few frames.
        for _ in 0..20 {
            s.observe(1, 60_000, 2_100_000);
        }
        assert_eq!(s.factor(60_000), 1);
    }

    /// A factor whose frames vary (50 and 90 ns per pixel in turn: a mean
    /// of 70) is planned at its mean plus two deviations: 50 000 pixels
    /// fit the plan at the mean (3.5 ms of 4.8) but not at the spread.
    /// Seen failing with the plan on the mean alone.
    #[test]
    fn a_factor_whose_cost_varies_is_planned_with_its_spread() {
        let mut s = Sampler::new(6000);
        s.observe(1, 50_000, 3_500_000);
        for k in 0..40 {
            s.observe(1, 50_000, if k % 2 == 0 { 2_500_000 } else { 4_500_000 });
        }
        assert_eq!(s.factor(50_000), 2);
        // Steady again: the spread decays, full resolution fits.
        for _ in 0..40 {
            s.observe(1, 50_000, 3_500_000);
        }
        assert_eq!(s.factor(50_000), 1);
    }

    /// One slow frame (preempted: four times the cost) sets full
    /// resolution aside; after [`PROBE_AFTER`] frames at factor 2 one frame
    /// is thinned at full resolution again, and its cost brings it back.
    /// So is it after a frame ten times slower, whose average is over the
    /// whole budget (the probe is predicted at factor 2's fresh cost per
    /// pixel). A factor that would not fit the whole budget at either cost
    /// is never tried, and near-empty frames teach nothing.
    /// Seen failing with no probe (factor 2 for good), with the probe's
    /// cost averaged into the stale estimate instead of replacing it (back
    /// to 2 after the probe), with the probe not held to the budget, with
    /// the probe predicted at the stale cost alone (the ten-times frame),
    /// and with near-empty frames observed.
    #[test]
    fn a_factor_set_aside_on_one_slow_frame_is_tried_again() {
        // 6 ms budget, 4.8 ms planned; 50 000 pixels at 70 ns: 3.5 ms.
        let mut s = Sampler::new(6000);
        s.observe(1, 50_000, 3_500_000);
        assert_eq!(s.factor(50_000), 1);
        // 0.8 × 70 + 0.2 × 280 = 112 ns: 5.6 ms, over the plan, within the budget.
        s.observe(1, 50_000, 14_000_000);
        for frame in 0..PROBE_AFTER {
            assert_eq!(s.factor(50_000), 2, "frame {frame} after the slow one");
            s.observe(2, 50_000, 875_000);
        }
        assert_eq!(s.factor(50_000), 1, "the probe");
        s.observe(1, 50_000, 3_500_000);
        for _ in 0..3 * PROBE_AFTER {
            assert_eq!(s.factor(50_000), 1);
            s.observe(1, 50_000, 3_500_000);
        }
        let n = u64::from(PROBE_AFTER);
        assert_eq!(s.frames(), [3 + 3 * n, n, 0]);

        // One frame ten times slower: 0.8 × 70 + 0.2 × 700 = 196 ns, 9.8 ms.
        let mut s = Sampler::new(6000);
        s.observe(1, 50_000, 3_500_000);
        s.observe(1, 50_000, 35_000_000);
        for _ in 0..PROBE_AFTER {
            assert_eq!(s.factor(50_000), 2);
            s.observe(2, 50_000, 875_000);
        }
        assert_eq!(s.factor(50_000), 1, "the probe after a ten-times frame");

        // Really 300 ns per pixel at every factor: 15 ms at full
        // resolution, over the whole budget.
        let mut s = Sampler::new(6000);
        s.observe(1, 50_000, 15_000_000);
        for _ in 0..3 * PROBE_AFTER {
            assert_eq!(s.factor(50_000), 2);
            s.observe(2, 50_000, 3_750_000);
        }

        // Empty frames (their time is the frame-wide passes) do not make
        // full resolution look slow.
        let mut s = Sampler::new(6000);
        s.observe(1, 50_000, 3_500_000);
        for _ in 0..10 {
            s.observe(1, 0, 1_000_000);
        }
        assert_eq!(s.factor(50_000), 1);
        assert_eq!(s.frames(), [11, 0, 0]);
    }
}
