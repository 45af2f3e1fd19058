//! A stage's counters and HDR histograms, and their snapshot into the
//! `metrics` message. Recording allocates nothing.

use hdrhistogram::Histogram;
use skelstream_protocol::{Head, Quantiles, StageId, StageMetrics, Trace, origin};

use crate::ledger::{self, Ledger, LedgerMap};
use crate::process::{allocations, cpu_ns, now_ns};

/// Frames processed before the allocation count starts: the first frames
/// grow the reused buffers to their working size.
pub const WARM_UP_FRAMES: u64 = 30;

/// The place in [`Ledger::origins`] of the input held (in range even
/// on a ledger file written by something else).
fn busy_row(l: &Ledger) -> usize {
    (Ledger::get(&l.busy_row) as usize).min(origin::CODES - 1)
}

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

/// A stage's counters and histograms. The frame counts live in its
/// [`Ledger`] (they outlive the process and carry on across restarts);
/// the rest is this incarnation's.
pub struct StageStats {
    pub stage: StageId,
    pub restarts: u32,
    pub done: bool,
    pub overflows: u64,
    pub late: u64,
    ledger: LedgerMap,
    /// The upstream stage's ledger: its output publisher's id tells the
    /// pipeline's frames from another publisher's on the same topic.
    upstream: Option<LedgerMap>,
    /// Without an upstream ledger: the first publisher seen is taken for
    /// the upstream stage.
    first_publisher: Option<u128>,
    /// Outputs of this incarnation (for the warm-up).
    outputs: u64,
    compute: Histogram<u64>,
    hop: Histogram<u64>,
    end_to_end: Histogram<u64>,
    started_ns: u64,
    allocations_at_warm_up: u64,
    allocations_at_last: u64,
    snapshot: u64,
    /// The working thread's page faults when the stage was ready (None
    /// before), and as last added to the ledger.
    faults_counted: Option<u64>,
    /// Whether anything changed since the last snapshot.
    pub dirty: bool,
    /// The stage's budget per output, ns (0: none).
    pub budget_ns: u64,
}

impl StageStats {
    /// A stage with a private ledger (started without a launcher; tests).
    pub fn new(stage: StageId, restarts: u32) -> Self {
        Self::with_ledger(stage, restarts, LedgerMap::private(), None)
    }

    /// A stage on its ledger (and its upstream's, when it has one): a
    /// frame the previous incarnation held when it died is counted as
    /// crashed, and the counts go on from where it left them.
    pub fn with_ledger(
        stage: StageId,
        restarts: u32,
        ledger: LedgerMap,
        upstream: Option<LedgerMap>,
    ) -> Self {
        let busy = Ledger::get(&ledger.busy);
        Ledger::add(&ledger.crashed, busy);
        Ledger::add(&ledger.origins[busy_row(&ledger)].crashed, busy);
        Ledger::set(&ledger.busy, 0);
        Ledger::add(&ledger.incarnations, 1);
        StageStats {
            stage,
            restarts,
            done: false,
            overflows: 0,
            late: 0,
            ledger,
            upstream,
            first_publisher: None,
            outputs: 0,
            compute: histogram(),
            hop: histogram(),
            end_to_end: histogram(),
            started_ns: now_ns(),
            allocations_at_warm_up: 0,
            allocations_at_last: 0,
            snapshot: 0,
            faults_counted: None,
            dirty: true,
            budget_ns: 0,
        }
    }

    pub fn ledger(&self) -> &Ledger {
        &self.ledger
    }

    /// Outputs published, over every incarnation: the next output's
    /// `index` (and the source's next `seq`).
    pub fn published(&self) -> u64 {
        Ledger::get(&self.ledger.published)
    }

    pub fn errors(&self) -> u64 {
        Ledger::get(&self.ledger.errors)
    }

    /// Inputs of the upstream stage lost here: skipped (never taken) or
    /// held by an incarnation that died.
    pub fn dropped(&self) -> u64 {
        Ledger::get(&self.ledger.skipped) + Ledger::get(&self.ledger.crashed)
    }

    /// Whether `publisher` is the upstream stage's output port.
    pub fn is_upstream(&mut self, publisher: u128) -> bool {
        match &self.upstream {
            Some(up) => up.publisher() == publisher,
            None => *self.first_publisher.get_or_insert(publisher) == publisher,
        }
    }

    /// Records this stage's output port, for the next stage.
    pub fn set_publisher(&self, id: u128) {
        self.ledger.set_publisher(id);
    }

    /// Accounts for an input with index `index` from the publisher
    /// `publisher` (iceoryx2's unique id of the port). From the upstream
    /// stage, a jump of its index (which carries on across that stage's
    /// restarts, and is compared across this one's) counts the inputs in
    /// between as skipped; an index already passed is a message seen
    /// before (a topic's history, replayed to a restarted consumer) and
    /// is not taken: false. From another publisher it is a frame entering
    /// the pipeline here (`foreign`).
    ///
    /// Each input is counted again under its origin (see
    /// [`Ledger::origins`]): from the upstream stage, the `origin` of its
    /// head, whose `origin_index` jumps count as skipped for that origin
    /// alone; from another publisher, the code of the slot this stage
    /// gives that publisher.
    pub fn input(&mut self, publisher: u128, head: &Head) -> bool {
        if !self.is_upstream(publisher) {
            let row = origin::row(origin::foreign(self.stage, self.foreign_slot(publisher)))
                .expect("a worker's slot has a code");
            let l = &self.ledger;
            Ledger::add(&l.foreign, 1);
            Ledger::add(&l.origins[row].taken, 1);
            Ledger::set(&l.busy_row, row as u64);
            Ledger::set(&l.busy, 1);
            self.dirty = true;
            return true;
        }
        let l = &self.ledger;
        let last = Ledger::get(&l.last_index);
        let index = head.index;
        let gap = match last {
            // The first input: the inputs before it were never taken.
            ledger::NONE => index,
            last if index > last => index - last - 1,
            _ => return false,
        };
        Ledger::add(&l.skipped, gap);
        Ledger::set(&l.last_index, index);
        Ledger::add(&l.taken, 1);
        // The upstream is a stage of this pipeline: its codes are valid.
        let row = origin::row(head.origin).unwrap_or(0);
        let o = &l.origins[row];
        let next = Ledger::get(&o.next_index);
        Ledger::add(&o.skipped, head.origin_index.saturating_sub(next));
        Ledger::set(&o.next_index, head.origin_index.max(next) + 1);
        Ledger::add(&o.taken, 1);
        Ledger::set(&l.busy_row, row as u64);
        Ledger::set(&l.busy, 1);
        self.dirty = true;
        true
    }

    /// The slot of foreign publisher `publisher`: the one it took before,
    /// else the first free one, else the last (then shared).
    fn foreign_slot(&self, publisher: u128) -> u32 {
        let ids = &self.ledger.foreign_ids;
        let id = |k: usize| Ledger::get_id(&ids[k][0], &ids[k][1]);
        let k = (0..ids.len())
            .find(|&k| id(k) == publisher || id(k) == 0)
            .unwrap_or(ids.len() - 1);
        match id(k) {
            0 => Ledger::set_id(&ids[k][0], &ids[k][1], publisher),
            now if now != publisher => Ledger::set_id(&ids[k][0], &ids[k][1], ledger::SHARED),
            _ => {}
        }
        k as u32
    }

    /// An input left in the buffer at a stop (it stays in flight).
    pub fn pending(&mut self, publisher: u128, head: &Head) {
        if self.is_upstream(publisher) {
            Ledger::add(&self.ledger.pending, 1);
            let row = origin::row(head.origin).unwrap_or(0);
            Ledger::add(&self.ledger.origins[row].pending, 1);
        }
    }

    /// Inputs accounted for: taken, or skipped in the upstream's index.
    pub fn inputs_seen(&self) -> u64 {
        Ledger::get(&self.ledger.taken) + Ledger::get(&self.ledger.skipped)
    }

    /// An input refused (or, for the source, a frame it could not make).
    pub fn error(&mut self) {
        // An error without an input held (a receive error, the source's)
        // is the pipeline's own.
        let row = if Ledger::get(&self.ledger.busy) == 1 {
            busy_row(&self.ledger)
        } else {
            0
        };
        Ledger::add(&self.ledger.errors, 1);
        Ledger::add(&self.ledger.origins[row].errors, 1);
        Ledger::set(&self.ledger.busy, 0);
        self.dirty = true;
    }

    /// Records one published output: its compute time (received →
    /// published), its hop from the input's publication, and its age since
    /// capture. Times in ns of CLOCK_MONOTONIC.
    pub fn published_output(&mut self, trace: &Trace, received_ns: u64, published_ns: u64) {
        self.count_output();
        self.record_output(trace, received_ns, published_ns);
    }

    /// Counts an output in the ledger (and the input it came from as
    /// done), just before it is sent: a process killed in the middle of a
    /// send then leaves a count the next stage agrees with (it sees the
    /// index, or its gap), not one short.
    ///
    /// Returns the output's origin (its input's; the source's own frames
    /// are [`origin::OWN`]) and its `origin_index`, for its head.
    pub fn count_output(&mut self) -> (u32, u64) {
        let row = busy_row(&self.ledger);
        let o = &self.ledger.origins[row];
        let origin_index = Ledger::get(&o.published);
        Ledger::set(&self.ledger.busy, 0);
        Ledger::add(&self.ledger.published, 1);
        Ledger::add(&o.published, 1);
        (origin::code(row), origin_index)
    }

    /// Takes back [`StageStats::count_output`] after a send that failed.
    pub fn uncount_output(&mut self) {
        let p = Ledger::get(&self.ledger.published);
        Ledger::set(&self.ledger.published, p.saturating_sub(1));
        let o = &self.ledger.origins[busy_row(&self.ledger)].published;
        Ledger::set(o, Ledger::get(o).saturating_sub(1));
    }

    /// Records an output sent (counted by [`StageStats::count_output`]):
    /// its compute time, hop and age in the histograms.
    pub fn record_output(&mut self, trace: &Trace, received_ns: u64, published_ns: u64) {
        self.outputs += 1;
        let compute = published_ns.saturating_sub(received_ns).max(1);
        let _ = self.compute.record(compute);
        if self.budget_ns > 0 && compute > self.budget_ns {
            Ledger::add(&self.ledger.over_budget, 1);
        }
        if let Some(up) = self.stage.upstream() {
            let up = trace.stages[up.index()].published_ns;
            let _ = self.hop.record(received_ns.saturating_sub(up).max(1));
        }
        let _ = self
            .end_to_end
            .record(published_ns.saturating_sub(trace.capture_ns).max(1));
        let a = allocations();
        if self.outputs == WARM_UP_FRAMES {
            self.allocations_at_warm_up = a;
        }
        self.allocations_at_last = a;
        self.dirty = true;
    }

    /// From now on, the calling (working) thread's page faults are the
    /// hot path's, counted in the ledger's `faults` at each snapshot.
    pub fn count_faults_from_here(&mut self) {
        self.faults_counted = Some(crate::process::thread_faults());
    }

    /// The working thread's page faults now, if they are being counted.
    pub fn faults_now(&self) -> Option<u64> {
        self.faults_counted.map(|_| crate::process::thread_faults())
    }

    /// Counts the faults up to `since` (a [`StageStats::faults_now`]),
    /// runs `f` (mapping and prefaulting new shared memory), and counts
    /// again from after it: those deliberate faults are not the hot
    /// path's.
    pub fn uncounted_since(&mut self, since: Option<u64>, f: impl FnOnce()) {
        let (Some(since), Some(last)) = (since, self.faults_counted) else {
            return f();
        };
        Ledger::add(&self.ledger.faults, since.saturating_sub(last));
        f();
        self.count_faults_from_here();
    }

    /// Adds the working thread's page faults since the last count to the
    /// ledger (a system call; once per snapshot, not per frame).
    fn count_faults(&mut self) {
        if let Some(last) = self.faults_counted {
            let now = crate::process::thread_faults();
            Ledger::add(&self.ledger.faults, now.saturating_sub(last));
            self.faults_counted = Some(now);
        }
    }

    /// Counts an output made simpler to stay within the budget or the
    /// message (see [`Ledger::simplified`]).
    pub fn simplified(&self) {
        Ledger::add(&self.ledger.simplified, 1);
    }

    /// A skeleton fitted without its distance map (see
    /// [`Ledger::unpaired`]).
    pub fn unpaired(&self) {
        Ledger::add(&self.ledger.unpaired, 1);
    }

    /// Counts a silhouette with no foreground (`full` false) or no
    /// background (`full` true).
    pub fn degenerate_silhouette(&self, full: bool) {
        Ledger::add(
            if full {
                &self.ledger.full
            } else {
                &self.ledger.empty
            },
            1,
        );
    }

    /// Counts a live input's frame skipped before the first (queued while
    /// the pipeline started).
    pub fn stale_frame(&self) {
        Ledger::add(&self.ledger.stale, 1);
    }

    /// Counts a gray frame the source's background model learned.
    pub fn learned_frame(&self) {
        Ledger::add(&self.ledger.learned, 1);
    }

    /// Frames learned, over every incarnation.
    pub fn learned(&self) -> u64 {
        Ledger::get(&self.ledger.learned)
    }

    /// Records that the source made a frame `ns` after its planned time.
    pub fn record_jitter(&self, ns: u64) {
        self.ledger.record_jitter(ns);
    }

    /// The cumulative state, as the `metrics` message.
    pub fn snapshot(&mut self, out: &mut StageMetrics) {
        self.count_faults();
        self.snapshot += 1;
        self.dirty = false;
        *out = StageMetrics {
            stage: self.stage as u32,
            pid: std::process::id(),
            restarts: self.restarts,
            done: self.done as u32,
            snapshot: self.snapshot,
            inputs_seen: self.inputs_seen(),
            published: self.published(),
            processed: self.published(),
            dropped: self.dropped(),
            errors: self.errors(),
            overflows: self.overflows,
            late: self.late,
            steady_allocs: if self.outputs > WARM_UP_FRAMES {
                self.allocations_at_last - self.allocations_at_warm_up
            } else {
                0
            },
            steady_frames: self.outputs.saturating_sub(WARM_UP_FRAMES),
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
    /// many per jump) and with another publisher's frames taken for the
    /// upstream's.
    /// The head of an upstream's message `index` of the source's own
    /// frames only (so its `origin_index` is its `index`).
    fn own(index: u64) -> Head {
        at(index, origin::OWN, index)
    }

    fn at(index: u64, origin: u32, origin_index: u64) -> Head {
        Head {
            index,
            origin,
            origin_index,
            ..Head::default()
        }
    }

    #[test]
    fn gaps_in_the_upstream_index_count_as_skipped() {
        let mut s = StageStats::new(StageId::Distmap, 0);
        for i in [1, 2, 5, 6, 10] {
            s.input(7, &own(i));
        }
        assert_eq!(
            s.dropped(),
            6,
            "input 0, missed before the first wake-up, and the gaps"
        );
        assert_eq!(s.inputs_seen(), 11);
        // Another publisher (an injector) beside the upstream: its frames
        // enter here, and make no gap in the upstream's.
        for (p, i) in [(9, 0), (7, 11), (9, 1), (7, 12), (9, 3)] {
            s.input(p, &own(i));
        }
        assert_eq!(s.dropped(), 6);
        assert_eq!(Ledger::get(&s.ledger().foreign), 3);
        assert_eq!(Ledger::get(&s.ledger().taken), 7);
        // A message seen before (history) is not taken again.
        assert!(!s.input(7, &own(12)));
        assert_eq!(Ledger::get(&s.ledger().taken), 7);
    }

    /// A restarted stage goes on from its ledger: the frame the dead one
    /// held is crashed, the inputs published while it was down are the
    /// gap to its first input. Seen failing with `busy` not moved to
    /// `crashed` at start.
    #[test]
    fn a_restarted_stage_counts_what_it_missed() {
        // The ledger as a first incarnation left it, dying with frame 41.
        let l = LedgerMap::private();
        Ledger::set(&l.last_index, 41);
        Ledger::set(&l.taken, 42);
        Ledger::set(&l.published, 41);
        Ledger::set(&l.busy, 1);
        let mut s = StageStats::with_ledger(StageId::Distmap, 1, l, None);
        assert_eq!(s.dropped(), 1, "frame 41, held by the dead incarnation");
        s.input(3, &own(50));
        assert_eq!(s.dropped(), 1 + 8, "frames 42..=49, sent while it was down");
        s.published_output(&Trace::default(), 1, 2);
        assert_eq!(s.published(), 42);
        assert_eq!(Ledger::get(&s.ledger().busy), 0);
    }

    /// Each origin's frames are counted apart, from what the stage saw:
    /// a jump of an origin's `origin_index` is skipped for that origin
    /// only, the sum over origins is the stage's own count (from the
    /// `index`), outputs carry their input's origin and a count of its
    /// own, errors and a crash go to the origin of the input held, and
    /// foreign publishers get a slot each, the last one shared. Seen
    /// failing with the gap taken from `index` for every origin (a double
    /// count), with the output's origin taken from the slot instead of the
    /// input, and with the crash counted under the source's frames.
    #[test]
    fn every_origin_is_accounted_for_apart() {
        let foreign = origin::foreign(StageId::Distmap, 0);
        let fr = origin::row(foreign).unwrap();
        let l = LedgerMap::private();
        let mut s = StageStats::with_ledger(StageId::Skeleton, 0, l, None);
        // The upstream sent (index, origin, origin_index): own 0, 1, 2,
        // foreign 0, own 3, foreign 1, 2, own 4; this stage saw these.
        // Its outputs are numbered per origin: own 0, 1, 2; foreign 0, 1.
        let seen = [
            (0, 0, 0, 0),
            (2, 0, 2, 1),
            (3, foreign, 0, 0),
            (6, foreign, 2, 1),
            (7, 0, 4, 2),
        ];
        for (i, o, oi, out) in seen {
            assert!(s.input(7, &at(i, o, oi)));
            assert_eq!(s.count_output(), (o, out));
            // A send that failed is taken back.
            s.uncount_output();
            assert_eq!(s.count_output(), (o, out));
        }
        let c = s.ledger().counts();
        assert_eq!(c.skipped, 3, "indices 1, 4, 5");
        assert_eq!(c.origins[0].skipped, 2, "own 1 and 3");
        assert_eq!(c.origins[fr].skipped, 1, "foreign 1");
        assert_eq!((c.origins[0].taken, c.origins[fr].taken), (3, 2));
        assert_eq!((c.origins[0].published, c.origins[fr].published), (3, 2));
        // An error and a crash fall to the origin of the input held.
        s.input(7, &at(8, foreign, 3));
        s.error();
        s.input(7, &at(9, foreign, 4));
        let l = std::mem::replace(&mut s.ledger, LedgerMap::private());
        let s = StageStats::with_ledger(StageId::Skeleton, 1, l, None);
        let c = s.ledger().counts();
        assert_eq!((c.origins[fr].errors, c.origins[fr].crashed), (1, 1));
        assert_eq!((c.origins[0].errors, c.origins[0].crashed), (0, 0));
        assert_eq!((c.errors, c.crashed), (1, 1));

        // Five foreign publishers at the distance map: four slots, the
        // last shared.
        let mut d = StageStats::new(StageId::Distmap, 0);
        d.input(1, &own(0));
        for p in [10u128, 11, 12, 13, 14, 10] {
            d.input(p << 64 | 5, &own(0));
            let (o, _) = d.count_output();
            assert_eq!(origin::entry(o), Some(StageId::Distmap));
        }
        let c = d.ledger().counts();
        let taken: Vec<u64> = (0..origin::SLOTS)
            .map(|k| c.origins[origin::row(origin::foreign(StageId::Distmap, k)).unwrap()].taken)
            .collect();
        assert_eq!(taken, [2, 1, 1, 2]);
        assert_eq!(c.foreign_ids[0], 10 << 64 | 5);
        assert_eq!(c.foreign_ids[3], u128::MAX, "shared by 13 and 14");
        assert_eq!(c.foreign, 6);
    }

    #[test]
    fn quantiles_of_recorded_latencies() {
        let mut s = StageStats::new(StageId::Distmap, 0);
        let mut t = Trace::default();
        for i in 1..=1000u64 {
            t.capture_ns = 0;
            t.stages[0].published_ns = 10;
            s.published_output(&t, 10 + i, 10 + 2 * i);
        }
        let mut m = StageMetrics::default();
        s.snapshot(&mut m);
        assert_eq!(m.published, 1000);
        assert_eq!(m.compute.count, 1000);
        let p50 = m.compute.p50 as f64;
        assert!((p50 - 500.0).abs() < 2.0, "{p50}");
        assert!((m.compute.max as f64 - 1000.0).abs() < 2.0);
        assert!((m.end_to_end.max as f64 - 2010.0).abs() < 3.0);
    }
}
