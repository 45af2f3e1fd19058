//! A stage's counters and HDR histograms, and their snapshot into the
//! `metrics` message. Recording allocates nothing.

use hdrhistogram::Histogram;
use skelstream_protocol::{Quantiles, StageId, StageMetrics, Trace};

use crate::process::{allocations, cpu_ns, now_ns};

/// Frames processed before the allocation count starts: the first frames
/// grow the reused buffers to their working size.
pub const WARM_UP_FRAMES: u64 = 30;

fn histogram() -> Histogram<u64> {
    // 1 ns to 100 s, 3 significant digits: ~30 kB, allocated once.
    Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("valid bounds")
}

pub fn quantiles(h: &Histogram<u64>) -> Quantiles {
    if h.is_empty() {
        return Quantiles::default();
    }
    Quantiles {
        count: h.len(),
        p50: h.value_at_quantile(0.5),
        p90: h.value_at_quantile(0.9),
        p99: h.value_at_quantile(0.99),
        p999: h.value_at_quantile(0.999),
        max: h.max(),
    }
}

/// How many publishers of its input a stage tells apart: two per topic,
/// and the dead ports of restarted ones until iceoryx2 cleans them up.
const PUBLISHERS: usize = 4;

/// The newest input of one publisher.
#[derive(Clone, Copy, Debug)]
struct Seen {
    publisher: u128,
    index: u64,
    /// When it was last seen, in inputs taken (to forget the oldest).
    at: u64,
}

pub struct StageStats {
    pub stage: StageId,
    pub restarts: u32,
    pub done: bool,
    pub published: u64,
    pub processed: u64,
    pub dropped: u64,
    pub errors: u64,
    pub overflows: u64,
    pub late: u64,
    /// The newest input's index of each recent publisher (a topic may
    /// have a second publisher: an injector, a replay, the bridge).
    publishers: [Option<Seen>; PUBLISHERS],
    /// Inputs taken, and inputs skipped (gaps of a publisher's index).
    taken: u64,
    compute: Histogram<u64>,
    hop: Histogram<u64>,
    end_to_end: Histogram<u64>,
    started_ns: u64,
    allocations_at_warm_up: u64,
    allocations_at_last: u64,
    snapshot: u64,
    /// Whether anything changed since the last snapshot.
    pub dirty: bool,
}

impl StageStats {
    pub fn new(stage: StageId, restarts: u32) -> Self {
        StageStats {
            stage,
            restarts,
            done: false,
            published: 0,
            processed: 0,
            dropped: 0,
            errors: 0,
            overflows: 0,
            late: 0,
            publishers: [None; PUBLISHERS],
            taken: 0,
            compute: histogram(),
            hop: histogram(),
            end_to_end: histogram(),
            started_ns: now_ns(),
            allocations_at_warm_up: 0,
            allocations_at_last: 0,
            snapshot: 0,
            dirty: true,
        }
    }

    /// Accounts for an input with index `index` from the publisher
    /// `publisher` (iceoryx2's unique id of the port): a jump of its index
    /// counts the skipped inputs as dropped. A new publisher (an upstream
    /// restarted, an injector) starts its own count: the inputs it sent
    /// before this one were overwritten before this stage woke up, except
    /// for the first publisher a restarted stage meets, which the earlier
    /// incarnation may have seen (the launcher, which sees every
    /// incarnation, settles those).
    pub fn input(&mut self, publisher: u128, index: u64) {
        self.taken += 1;
        self.dirty = true;
        let known = self
            .publishers
            .iter_mut()
            .flatten()
            .find(|s| s.publisher == publisher);
        if let Some(s) = known {
            self.dropped += index.saturating_sub(s.index + 1);
            s.index = s.index.max(index);
            s.at = self.taken;
            return;
        }
        let first = self.publishers.iter().all(Option::is_none);
        if !first || self.restarts == 0 {
            self.dropped += index;
        }
        let seen = Seen {
            publisher,
            index,
            at: self.taken,
        };
        // A free slot, else the one seen longest ago (a dead port).
        let slot = self
            .publishers
            .iter_mut()
            .min_by_key(|s| s.map_or(0, |s| s.at))
            .expect("PUBLISHERS > 0");
        *slot = Some(seen);
    }

    /// Inputs accounted for: taken, or skipped in a publisher's index.
    pub fn inputs_seen(&self) -> u64 {
        self.taken + self.dropped
    }

    pub fn error(&mut self) {
        self.errors += 1;
        self.dirty = true;
    }

    /// Records one published output: its compute time (received →
    /// published), its hop from the input's publication, and its age since
    /// capture. Times in ns of CLOCK_MONOTONIC.
    pub fn published(&mut self, trace: &Trace, received_ns: u64, published_ns: u64) {
        self.processed += 1;
        self.published += 1;
        let _ = self
            .compute
            .record(published_ns.saturating_sub(received_ns).max(1));
        if let Some(up) = self.stage.upstream() {
            let up = trace.stages[up.index()].published_ns;
            let _ = self.hop.record(received_ns.saturating_sub(up).max(1));
        }
        let _ = self
            .end_to_end
            .record(published_ns.saturating_sub(trace.capture_ns).max(1));
        let a = allocations();
        if self.processed == WARM_UP_FRAMES {
            self.allocations_at_warm_up = a;
        }
        self.allocations_at_last = a;
        self.dirty = true;
    }

    /// The cumulative state, as the `metrics` message.
    pub fn snapshot(&mut self, out: &mut StageMetrics) {
        self.snapshot += 1;
        self.dirty = false;
        *out = StageMetrics {
            stage: self.stage as u32,
            pid: std::process::id(),
            restarts: self.restarts,
            done: self.done as u32,
            snapshot: self.snapshot,
            inputs_seen: self.inputs_seen(),
            published: self.published,
            processed: self.processed,
            dropped: self.dropped,
            errors: self.errors,
            overflows: self.overflows,
            late: self.late,
            steady_allocs: if self.processed > WARM_UP_FRAMES {
                self.allocations_at_last - self.allocations_at_warm_up
            } else {
                0
            },
            steady_frames: self.processed.saturating_sub(WARM_UP_FRAMES),
            cpu_ns: cpu_ns(),
            wall_ns: now_ns() - self.started_ns,
            time_ns: now_ns(),
            compute: quantiles(&self.compute),
            hop: quantiles(&self.hop),
            end_to_end: quantiles(&self.end_to_end),
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Seen failing with the gap computed as `index - last` (one too
    /// many per jump) and with every publisher sharing one index.
    #[test]
    fn gaps_in_the_input_count_as_drops() {
        let mut s = StageStats::new(StageId::Distmap, 0);
        for i in [1, 2, 5, 6, 10] {
            s.input(7, i);
        }
        assert_eq!(
            s.dropped, 6,
            "input 0, missed before the first wake-up, and the gaps"
        );
        assert_eq!(s.inputs_seen(), 11);
        // A restarted upstream is a new publisher, counting from 0.
        s.input(8, 0);
        s.input(8, 2);
        assert_eq!(s.dropped, 7);
        // A second publisher beside the first (an injector): each has
        // its own gaps, their interleaving is none.
        for (p, i) in [(9, 0), (8, 3), (9, 1), (8, 4), (9, 3)] {
            s.input(p, i);
        }
        assert_eq!(s.dropped, 8, "only injector frame 2 was skipped");
        // A restarted stage leaves what came before its first input to
        // the launcher.
        let mut s = StageStats::new(StageId::Distmap, 1);
        for i in [7, 8, 10] {
            s.input(7, i);
        }
        assert_eq!(s.dropped, 1, "only the gap after the first input");
    }

    /// More publishers than slots: the one seen longest ago is forgotten,
    /// the live ones keep their counts. Seen failing with the newest
    /// slot replaced instead.
    #[test]
    fn dead_publishers_are_forgotten_first() {
        let mut s = StageStats::new(StageId::Distmap, 0);
        s.input(1, 0);
        for p in 2..=(PUBLISHERS as u128 + 1) {
            s.input(p, 0);
            s.input(1, p as u64 - 1);
        }
        assert_eq!(s.dropped, 0);
        s.input(1, PUBLISHERS as u64 + 1);
        assert_eq!(s.dropped, 0, "publisher 1 is still known");
    }

    #[test]
    fn quantiles_of_recorded_latencies() {
        let mut s = StageStats::new(StageId::Distmap, 0);
        let mut t = Trace::default();
        for i in 1..=1000u64 {
            t.capture_ns = 0;
            t.stages[0].published_ns = 10;
            s.published(&t, 10 + i, 10 + 2 * i);
        }
        let mut m = StageMetrics::default();
        s.snapshot(&mut m);
        assert_eq!(m.processed, 1000);
        assert_eq!(m.compute.count, 1000);
        let p50 = m.compute.p50 as f64;
        assert!((p50 - 500.0).abs() < 2.0, "{p50}");
        assert!((m.compute.max as f64 - 1000.0).abs() < 2.0);
        assert!((m.end_to_end.max as f64 - 2010.0).abs() < 3.0);
    }
}
