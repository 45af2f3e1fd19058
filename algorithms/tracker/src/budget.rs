//! The time kept from a per-frame budget for what follows a fit stopped
//! at its deadline (the fit's last step, writing and sending the pose):
//! [`Margin`], learned from the frames cut: widened by each one's
//! overshoot past the budget, narrowed by a 64th of how far inside it one
//! ended. The asymmetry keeps the frames cut inside the budget nearly
//! always, not half the time: what a p99 over all frames needs when a
//! fifth of them are cut (the stick figure's searches after its gaps,
//! with the budget alone). A quarter and a sixteenth kept about 80 % of
//! them inside: the p99 at 3.01–3.10 ms over a 3 ms budget; a half and a
//! 32nd 3.01 ms; with these 2.96 ms (three runs each, `tracking --only
//! gaps`, and 2.96 ms on the crossing sequence). The tracker stage and
//! the tracking bench set their deadlines with it, so that the bench's
//! compute times are the stage's.

/// A frame cut past its budget widens the margin by its whole overshoot;
/// one inside it narrows the margin by how far inside over this.
const NARROW: i64 = 64;

/// The margin, in nanoseconds, for a budget.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Margin {
    ns: i64,
    budget_ns: i64,
}

impl Margin {
    /// The margin never goes below this, nor above half the budget (half
    /// wins for a budget under twice this).
    pub const MIN_NS: i64 = 50_000;
    /// The first frames' margin.
    pub const FIRST_NS: i64 = 200_000;

    pub fn new(budget_ns: u64) -> Margin {
        let budget_ns = budget_ns.min(i64::MAX as u64) as i64;
        Margin {
            ns: Self::FIRST_NS.min(budget_ns / 2),
            budget_ns,
        }
    }

    /// The margin now.
    pub fn ns(&self) -> i64 {
        self.ns
    }

    /// Time left for the fit of a frame `spent_ns` into its budget.
    pub fn left_ns(&self, spent_ns: u64) -> u64 {
        (self.budget_ns as u64).saturating_sub(spent_ns + self.ns as u64)
    }

    /// A frame cut at its deadline ended `over_ns` past its budget
    /// (negative: that much inside it).
    pub fn cut(&mut self, over_ns: i64) {
        let step = if over_ns > 0 {
            over_ns
        } else {
            over_ns / NARROW
        };
        self.ns = (self.ns + step).max(Self::MIN_NS).min(self.budget_ns / 2);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Frames cut that overshoot their budget widen the margin until the
    /// overshoot is gone; frames that end well inside narrow it again, to
    /// its floor, at a 64th of the pace; it never exceeds half the
    /// budget. Seen failing with the overshoot taken away instead of added
    /// (the margin shrank to its floor while every frame ran 450 µs over)
    /// and with both steps a 64th (40 frames later still 160 µs over).
    #[test]
    fn the_margin_follows_the_overshoot_of_the_frames_cut() {
        let budget = 3_000_000;
        let mut m = Margin::new(budget);
        assert_eq!(m.left_ns(0), 2_800_000);
        // A fit that runs 500 µs past its deadline, every frame.
        for _ in 0..40 {
            let end = m.left_ns(0) as i64 + 500_000;
            m.cut(end - budget as i64);
        }
        let end = m.left_ns(0) as i64 + 500_000;
        assert!(
            (end - budget as i64).abs() < 10_000,
            "still {} ns over",
            end - budget as i64
        );
        // Fits that stop 100 µs after their deadline: the margin narrows,
        // more slowly than it widened.
        let mut shrink = m;
        shrink.cut(-100_000);
        assert_eq!(shrink.ns(), m.ns() - 1_562);
        for _ in 0..400 {
            let end = m.left_ns(0) as i64 + 100_000;
            m.cut(end - budget as i64);
        }
        assert!((m.ns() - 100_000).abs() < 10_000, "{}", m.ns());
        for _ in 0..40 {
            m.cut(-1_000_000);
        }
        assert_eq!(m.ns(), Margin::MIN_NS);
        for _ in 0..40 {
            m.cut(10_000_000);
        }
        assert_eq!(m.ns(), 1_500_000);
    }
}
