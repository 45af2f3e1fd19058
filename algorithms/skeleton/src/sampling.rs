//! A skeleton within a time budget: the stage's own cost per foreground
//! pixel, measured frame by frame, decides whether a frame is thinned at
//! full resolution or on its distance map sampled every 2 or 4 pixels
//! ([`crate::skeletonize_distmap_sampled`]), so that a frame too large or
//! too dense for the budget costs a quarter or a sixteenth of the work
//! instead of overrunning it. The skeleton's time is close to linear in
//! the foreground it thins (the bench's scaling plot), which is what the
//! estimate assumes.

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

/// Chooses each frame's sampling factor from its foreground pixel count
/// and the running cost per thinned pixel of each factor.
#[derive(Clone, Debug)]
pub struct Sampler {
    budget_ns: f64,
    ns_per_px: [f64; FACTORS.len()],
    measured: [bool; FACTORS.len()],
}

impl Sampler {
    /// `budget_us` 0: no budget, every frame at full resolution.
    pub fn new(budget_us: u64) -> Self {
        Sampler {
            budget_ns: budget_us as f64 * 1000.0,
            ns_per_px: [PRIOR_NS_PER_PX; FACTORS.len()],
            measured: [false; FACTORS.len()],
        }
    }

    /// Whether there is a budget (without one, every frame is at full
    /// resolution and its foreground need not be counted).
    pub fn has_budget(&self) -> bool {
        self.budget_ns > 0.0
    }

    /// The factor for a frame of `foreground` pixels: the finest whose
    /// predicted time fits the planned share of the budget (the coarsest
    /// when none does).
    pub fn factor(&self, foreground: usize) -> usize {
        if self.budget_ns <= 0.0 {
            return 1;
        }
        let plan = PLAN * self.budget_ns;
        FACTORS
            .iter()
            .zip(&self.ns_per_px)
            .find(|&(&f, &c)| c * (foreground / (f * f)) as f64 <= plan)
            .map_or(FACTORS[FACTORS.len() - 1], |(&f, _)| f)
    }

    /// Learns from a frame of `foreground` pixels thinned at `factor` in
    /// `elapsed_ns`.
    pub fn observe(&mut self, factor: usize, foreground: usize, elapsed_ns: u64) {
        let Some(i) = FACTORS.iter().position(|&f| f == factor) else {
            return;
        };
        let px = (foreground / (factor * factor)).max(1) as f64;
        let cost = elapsed_ns as f64 / px;
        self.ns_per_px[i] = if self.measured[i] {
            (1.0 - ALPHA) * self.ns_per_px[i] + ALPHA * cost
        } else {
            cost
        };
        self.measured[i] = true;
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
}
