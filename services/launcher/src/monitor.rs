//! What the launcher and `skelstream top` watch of a running pipeline: the
//! processes' metrics, and the poses against the ground truth. It turns
//! them into the status line, the [`Report`] and the Prometheus text.

use std::collections::{BTreeMap, VecDeque};

use hdrhistogram::Histogram;
use skelstream_protocol::{GroundTruth, Pose, StageId, StageMetrics, origin, pose_status};
use skelstream_protocol::{STAGES, Trace};
use skelstream_runtime::ledger::{self, LedgerMap};
use skelstream_runtime::metrics::quantiles;

use crate::report::{
    Accuracy, BridgeReport, EffectorError, Frames, PublisherFrames, Report, StageReport,
    SteadyState, Tracking,
};

const PROCESSES: usize = StageId::ALL.len();

#[derive(Default)]
struct Errors {
    /// Squared errors of the revolute parameters (degrees²).
    sq: f64,
    count: u64,
    /// Per parameter: the sum of its squared errors, over `scored` poses.
    per_joint: Vec<f64>,
    scored: u64,
    tracked: u64,
    poses: u64,
    /// Effector errors in thousandths of a pixel.
    effector: Option<Histogram<u64>>,
}

/// The latencies of every frame that became a pose, from the pose's trace:
/// each stage's compute, each hop, and capture to pose. Measured by the
/// launcher, they cover the whole run, across every restart of every stage
/// (a stage's own histograms start again with each of its processes).
struct Latencies {
    compute: [Histogram<u64>; STAGES],
    hop: [Histogram<u64>; STAGES],
    end_to_end: Histogram<u64>,
    /// Exact sums (ns) of the same, for Prometheus's `_sum`.
    compute_sum: [u64; STAGES],
    hop_sum: [u64; STAGES],
    end_to_end_sum: u64,
}

impl Latencies {
    fn new() -> Self {
        let h = || Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("valid bounds");
        Latencies {
            compute: std::array::from_fn(|_| h()),
            hop: std::array::from_fn(|_| h()),
            end_to_end: h(),
            compute_sum: [0; STAGES],
            hop_sum: [0; STAGES],
            end_to_end_sum: 0,
        }
    }

    fn record(&mut self, t: &Trace) {
        let ns = |a: u64, b: u64| b.saturating_sub(a).max(1);
        for s in StageId::STAGES {
            let st = t.stages[s.index()];
            let c = ns(st.received_ns, st.published_ns);
            let _ = self.compute[s.index()].record(c);
            self.compute_sum[s.index()] += c;
            if let Some(up) = s.upstream() {
                let up = t.stages[up.index()].published_ns;
                let h = ns(up, st.received_ns);
                let _ = self.hop[s.index()].record(h);
                self.hop_sum[s.index()] += h;
            }
        }
        let last = t.stages[StageId::Tracker.index()].published_ns;
        let e = ns(t.capture_ns, last);
        let _ = self.end_to_end.record(e);
        self.end_to_end_sum += e;
    }
}

/// Whether the pose of `t` came later than `period_ns` after its capture.
pub fn late(t: &Trace, period_ns: u64) -> bool {
    let pose = t.stages[StageId::Tracker.index()].published_ns;
    pose.saturating_sub(t.capture_ns) > period_ns
}

/// Counters of a process over its incarnations.
#[derive(Clone, Copy, Default, Debug, PartialEq)]
pub struct Counts {
    pub published: u64,
    pub processed: u64,
    pub dropped: u64,
    pub errors: u64,
    pub overflows: u64,
}

impl Counts {
    fn of(m: &StageMetrics) -> Self {
        Counts {
            published: m.published,
            processed: m.processed,
            dropped: m.dropped,
            errors: m.errors,
            overflows: m.overflows,
        }
    }

    /// Inputs the process accounted for.
    pub fn seen(&self) -> u64 {
        self.processed + self.errors + self.dropped
    }
}

pub struct Monitor {
    /// Each process's newest snapshot (by `StageId::index`). Its counts
    /// cover every incarnation (a restarted stage goes on from its ledger).
    latest: [Option<StageMetrics>; PROCESSES],
    /// Each process's ledger, when the monitor is its launcher's: exact
    /// counts, also of a process killed since its last snapshot.
    ledgers: [Option<LedgerMap>; PROCESSES],
    /// Which parameters are angles (the others are lengths).
    revolute: Vec<bool>,
    /// The model's joint names, for the per-joint accuracy.
    joint_names: Vec<String>,
    truths: VecDeque<GroundTruth>,
    errors: Errors,
    latencies: Latencies,
    /// Each frame's deadline (its period), ns; 0 for none.
    period_ns: u64,
    late_poses: u64,
    /// Each stage's budget per frame, µs (0: none), for the report.
    budgets_us: [u64; PROCESSES],
}

/// How many ground truths are kept to pair with poses: a slow consumer
/// drains up to a buffer of poses ahead.
const TRUTHS: usize = 256;

impl Monitor {
    /// The joints' names, in the model's order: the report's per-joint
    /// accuracy.
    pub fn with_joint_names(mut self, names: Vec<String>) -> Self {
        self.joint_names = names;
        self
    }

    pub fn new(revolute: Vec<bool>) -> Self {
        Monitor {
            latest: [None; PROCESSES],
            ledgers: Default::default(),
            revolute,
            joint_names: Vec::new(),
            truths: VecDeque::with_capacity(TRUTHS),
            errors: Errors::default(),
            latencies: Latencies::new(),
            period_ns: 0,
            late_poses: 0,
            budgets_us: [0; PROCESSES],
        }
    }

    /// The stages' budgets per frame (µs by `StageId::index`), reported
    /// beside their `over_budget` counts.
    pub fn with_budgets(mut self, budgets_us: [u64; PROCESSES]) -> Self {
        self.budgets_us = budgets_us;
        self
    }

    /// Counts the poses later than `period_ns` after their capture.
    pub fn with_deadline(mut self, period_ns: u64) -> Self {
        self.period_ns = period_ns;
        self
    }

    /// Reads the processes' ledgers in `dir` (the launcher's, which
    /// creates them before it starts the processes).
    pub fn with_ledgers(mut self, dir: &std::path::Path) -> std::io::Result<Self> {
        for s in StageId::ALL {
            self.ledgers[s.index()] = Some(LedgerMap::open(&ledger::path(dir, s))?);
        }
        Ok(self)
    }

    /// A process's ledger counts, if the monitor has its ledger.
    pub fn ledger(&self, s: StageId) -> Option<ledger::Counts> {
        self.ledgers[s.index()].as_ref().map(|l| l.counts())
    }

    pub fn latest(&self, s: StageId) -> Option<StageMetrics> {
        self.latest[s.index()]
    }

    pub fn on_metrics(&mut self, m: &StageMetrics) {
        let Some(id) = StageId::from_index(m.stage as usize) else {
            return;
        };
        let s = id.index();
        // The newest snapshot of the newest process: a snapshot of a dead
        // incarnation that arrives late is ignored.
        if let Some(old) = &self.latest[s] {
            if old.pid == m.pid && old.snapshot >= m.snapshot {
                return;
            }
            if old.pid != m.pid && m.restarts < old.restarts {
                return;
            }
        }
        self.latest[s] = Some(*m);
    }

    pub fn on_truth(&mut self, t: &GroundTruth) {
        if self.truths.len() == TRUTHS {
            self.truths.pop_front();
        }
        self.truths.push_back(*t);
    }

    pub fn on_pose(&mut self, p: &Pose) {
        self.latencies.record(&p.head.trace);
        if self.period_ns > 0 && late(&p.head.trace, self.period_ns) {
            self.late_poses += 1;
        }
        let a = &mut self.errors;
        a.poses += 1;
        if matches!(p.status, pose_status::TRACKED | pose_status::REACQUIRED) {
            a.tracked += 1;
        }
        let Some(t) = self.truths.iter().find(|t| t.seq == p.head.seq) else {
            return;
        };
        let dof = (p.dof.min(t.dof) as usize).min(self.revolute.len());
        a.per_joint.resize(self.revolute.len(), 0.0);
        a.scored += 1;
        for (i, s) in a.per_joint.iter_mut().enumerate().take(dof) {
            let d = p.params[i] - t.params[i];
            *s += d * d;
        }
        for i in 0..dof {
            if self.revolute[i] {
                let d = p.params[i] - t.params[i];
                a.sq += d * d;
                a.count += 1;
            }
        }
        let h = a.effector.get_or_insert_with(|| {
            Histogram::new_with_bounds(1, 1_000_000_000, 3).expect("valid bounds")
        });
        let ne = p.effector_count.min(t.effector_count) as usize;
        for e in 0..ne.min(skelstream_protocol::MAX_EFFECTORS) {
            let (dx, dy) = (
                p.effectors[e][0] - t.effectors[e][0],
                p.effectors[e][1] - t.effectors[e][1],
            );
            let err = (dx * dx + dy * dy).sqrt();
            if err.is_finite() {
                let _ = h.record(((err * 1000.0) as u64).max(1));
            }
        }
    }

    pub fn joint_rmse_deg(&self) -> Option<f64> {
        let a = &self.errors;
        (a.count > 0).then(|| (a.sq / a.count as f64).sqrt())
    }

    fn tracked_fraction(&self) -> f64 {
        let a = &self.errors;
        if a.poses > 0 {
            a.tracked as f64 / a.poses as f64
        } else {
            0.0
        }
    }

    pub fn accuracy(&self) -> Option<Accuracy> {
        let h = self.errors.effector.as_ref()?;
        Some(Accuracy {
            joint_rmse_deg: self.joint_rmse_deg(),
            effector_error_px: EffectorError {
                median: h.value_at_quantile(0.5) as f64 / 1000.0,
                p95: h.value_at_quantile(0.95) as f64 / 1000.0,
            },
            tracked_fraction: self.tracked_fraction(),
            poses: self.errors.poses,
            joints: self
                .joint_names
                .iter()
                .zip(&self.errors.per_joint)
                .map(|(n, s)| (n.clone(), (s / self.errors.scored.max(1) as f64).sqrt()))
                .collect(),
        })
    }

    /// A process's counters over all its incarnations: from its ledger
    /// when there is one, else from its newest snapshot.
    pub fn total(&self, s: StageId) -> Counts {
        let overflows = self.latest[s.index()].map_or(0, |m| m.overflows);
        match self.ledger(s) {
            Some(l) => Counts {
                published: l.published,
                processed: l.published,
                dropped: l.skipped + l.crashed,
                errors: l.errors,
                overflows,
            },
            None => self.latest[s.index()]
                .as_ref()
                .map(Counts::of)
                .unwrap_or_default(),
        }
    }

    /// Inputs that reached stage `s`: what its upstream published (0 for
    /// the source).
    fn received(&self, s: StageId) -> u64 {
        s.upstream().map_or(0, |up| self.total(up).published)
    }

    /// Inputs of worker `s` that it neither took nor skipped, nor held at
    /// the stop: published while it was down and never followed by an
    /// input it took (it died and did not come back), or still on the way
    /// (while the run goes on). From the ledgers; without them, from the
    /// snapshots.
    pub fn unseen(&self, s: StageId) -> u64 {
        let received = self.received(s);
        match self.ledger(s) {
            Some(l) => received.saturating_sub(l.taken + l.skipped + l.pending),
            None => received.saturating_sub(self.total(s).seen()),
        }
    }

    /// The frames of each origin (see [`Frames::publishers`]), from every
    /// stage's ledger rows of that origin: what it took and refused, the
    /// gaps of the origin's `origin_index` it skipped, what it held when
    /// it died or at the stop; with `final_run`, what its upstream sent of
    /// that origin after its last input (never seen) counts as dropped
    /// there too. Empty unless every stage has a ledger.
    fn publishers(&self, final_run: bool) -> BTreeMap<String, PublisherFrames> {
        let mut out = BTreeMap::new();
        let Some(ledgers) = StageId::STAGES
            .iter()
            .map(|&s| self.ledger(s))
            .collect::<Option<Vec<_>>>()
        else {
            return out;
        };
        for row in 0..origin::CODES {
            let code = origin::code(row);
            let entry = origin::entry(code).expect("a code of its row");
            let at_entry = &ledgers[entry.index()];
            let mut p = PublisherFrames {
                origin: code,
                entered_at: entry.name().into(),
                frames: match entry {
                    StageId::Source => at_entry.origins[row].published,
                    _ => at_entry.origins[row].taken,
                },
                poses: ledgers[StageId::Tracker.index()].origins[row].published,
                ..PublisherFrames::default()
            };
            let slot = origin::slot(code);
            if let Some(k) = slot {
                p.publisher = Some(match at_entry.foreign_ids[k as usize] {
                    ledger::SHARED => "shared".into(),
                    id => format!("{id:032x}"),
                });
            }
            for s in StageId::WORKERS.into_iter().filter(|&s| s >= entry) {
                let o = &ledgers[s.index()].origins[row];
                let up = &ledgers[s.upstream().expect("a worker").index()].origins[row];
                let unseen = if final_run && s > entry {
                    up.published.saturating_sub(o.taken + o.skipped + o.pending)
                } else {
                    0
                };
                p.unseen += unseen;
                p.dropped_at
                    .insert(s.name().into(), o.skipped + o.crashed + unseen);
                p.errors_at.insert(s.name().into(), o.errors);
                p.in_flight_at_stop += o.pending + o.busy;
            }
            if row == 0 || p.frames > 0 {
                let name = match slot {
                    None => "source".to_string(),
                    Some(k) => format!("{}/{k}", entry.name()),
                };
                out.insert(name, p);
            }
        }
        out
    }

    /// Whether a finite source is done and every frame it sent has been
    /// accounted for by every stage.
    pub fn drained(&self) -> bool {
        let Some(src) = self.latest(StageId::Source) else {
            return false;
        };
        src.done == 1
            && StageId::WORKERS.iter().all(|&s| {
                self.latest(s).is_some()
                    && self.unseen(s) == 0
                    && self.ledger(s).is_none_or(|l| l.busy == 0)
            })
    }

    /// Inputs every stage accounted for, summed: it grows while frames move.
    pub fn progress(&self) -> u64 {
        StageId::STAGES.iter().map(|&s| self.total(s).seen()).sum()
    }

    pub fn dropped(&self) -> u64 {
        StageId::STAGES.iter().map(|&s| self.total(s).dropped).sum()
    }

    pub fn errors(&self) -> u64 {
        StageId::STAGES.iter().map(|&s| self.total(s).errors).sum()
    }

    /// The report. `final_run`: the inputs a stage never saw count as
    /// dropped there (while the run goes on they may be on their way).
    /// `restarts` and `hangs` per process come from the supervisor.
    pub fn report(
        &self,
        pipeline: &str,
        final_run: bool,
        restarts: impl Fn(StageId) -> u32,
        hangs: impl Fn(StageId) -> u32,
    ) -> Report {
        let mut r = Report {
            version: env!("CARGO_PKG_VERSION").into(),
            pipeline: pipeline.into(),
            ..Report::default()
        };
        let mut frames = Frames {
            published: self.total(StageId::Source).published,
            poses: self.total(StageId::Tracker).published,
            ..Frames::default()
        };
        for s in StageId::STAGES {
            let m = self.latest(s).unwrap_or_default();
            let t = self.total(s);
            let unseen = if final_run && s.upstream().is_some() {
                self.unseen(s)
            } else {
                0
            };
            if s.upstream().is_some() {
                frames
                    .dropped_at
                    .insert(s.name().into(), t.dropped + unseen);
                frames.errors_at.insert(s.name().into(), t.errors);
            }
            if let Some(l) = self.ledger(s) {
                frames.in_flight_at_stop += l.pending + l.busy;
                if l.foreign > 0 {
                    frames.injected.insert(s.name().into(), l.foreign);
                }
            }
            r.stages.insert(
                s.name().into(),
                StageReport {
                    received: s.upstream().map(|_| self.received(s)),
                    processed: t.processed,
                    published: t.published,
                    dropped: t.dropped + unseen,
                    dropped_seen: t.dropped,
                    errors: t.errors,
                    overflows: t.overflows,
                    late: m.late,
                    steady_state: SteadyState {
                        frames: m.steady_frames,
                        allocations: m.steady_allocs,
                        allocations_per_frame: if m.steady_frames > 0 {
                            m.steady_allocs as f64 / m.steady_frames as f64
                        } else {
                            0.0
                        },
                    },
                    page_faults: self.ledger(s).map_or(0, |l| l.faults),
                    learned: self.ledger(s).map_or(0, |l| l.learned),
                    over_budget: self.ledger(s).map_or(0, |l| l.over_budget),
                    simplified: self.ledger(s).map_or(0, |l| l.simplified),
                    unpaired: self.ledger(s).map_or(0, |l| l.unpaired),
                    empty: self.ledger(s).map_or(0, |l| l.empty),
                    full: self.ledger(s).map_or(0, |l| l.full),
                    budget_us: self.budgets_us[s.index()],
                    cpu_percent: if m.wall_ns > 0 {
                        100.0 * m.cpu_ns as f64 / m.wall_ns as f64
                    } else {
                        0.0
                    },
                    pid: m.pid,
                },
            );
            let l = &self.latencies;
            r.latency_us
                .insert(s.name().into(), (&quantiles(&l.compute[s.index()])).into());
            if let Some(hop) = s.hop() {
                r.latency_us
                    .insert(hop.into(), (&quantiles(&l.hop[s.index()])).into());
            }
        }
        r.latency_us.insert(
            "end_to_end".into(),
            (&quantiles(&self.latencies.end_to_end)).into(),
        );
        let bridge = self.latest(StageId::Bridge);
        r.bridge = bridge.map(|b| {
            let t = self.total(StageId::Bridge);
            BridgeReport {
                poses_forwarded: t.published,
                errors: t.errors,
                dropped: t.dropped,
                tracker_to_bridge: (&b.hop).into(),
                capture_to_network: (&b.end_to_end).into(),
            }
        });
        for s in StageId::ALL {
            if s.is_stage() || bridge.is_some() {
                r.restarts.insert(s.name().into(), restarts(s));
                r.hangs.insert(s.name().into(), hangs(s));
            }
        }
        frames.publishers = self.publishers(final_run);
        frames.skipped_at_start = self.ledger(StageId::Source).map_or(0, |l| l.stale);
        r.frames = frames;
        r.deadline = crate::report::Deadline {
            period_us: self.period_ns as f64 / 1000.0,
            late_poses: self.late_poses,
            clock_jitter: self
                .ledgers
                .get(StageId::Source.index())
                .and_then(|l| l.as_ref())
                .map(|l| {
                    let j = l.jitter();
                    crate::report::ClockJitter {
                        frames: j.frames,
                        p50_us: j.p50_ns as f64 / 1000.0,
                        p99_us: j.p99_ns as f64 / 1000.0,
                        max_us: j.max_ns as f64 / 1000.0,
                    }
                })
                .unwrap_or_default(),
        };
        r.accuracy = self.accuracy();
        r.tracking = Tracking {
            poses: self.errors.poses,
            tracked_fraction: self.tracked_fraction(),
        };
        r
    }

    /// The Prometheus text exposition of the current state: every
    /// process's counters (the bridge's when it runs), restarts and hangs,
    /// late poses, and the latencies of every pose of the run as summaries
    /// (quantiles, `_sum`, `_count`) from the launcher's histograms, the
    /// report's `latency_us`.
    pub fn prometheus(
        &self,
        pipeline: &str,
        restarts: impl Fn(StageId) -> u32,
        hangs: impl Fn(StageId) -> u32,
    ) -> String {
        use std::fmt::Write;
        let mut o = String::new();
        // The processes that ran: the stages, and the bridge once it
        // reported.
        let processes: Vec<StageId> = StageId::ALL
            .into_iter()
            .filter(|&s| s != StageId::Bridge || self.latest(s).is_some())
            .collect();
        type Get<'a> = Box<dyn Fn(StageId) -> u64 + 'a>;
        let counters: Vec<(&str, &str, Get)> = vec![
            (
                "published",
                "outputs published",
                Box::new(|s| self.total(s).published),
            ),
            (
                "processed",
                "inputs processed",
                Box::new(|s| self.total(s).processed),
            ),
            (
                "dropped",
                "inputs dropped before processing (overwritten, or held by a process that died)",
                Box::new(|s| self.total(s).dropped),
            ),
            (
                "errors",
                "inputs refused",
                Box::new(|s| self.total(s).errors),
            ),
            (
                "overflows",
                "outputs that hit a message capacity",
                Box::new(|s| self.total(s).overflows),
            ),
            (
                "late",
                "source: frames made later than a period after their time",
                Box::new(|s| self.latest(s).map_or(0, |m| m.late)),
            ),
            (
                "over_budget",
                "outputs over the stage's budget_us (received to published)",
                Box::new(|s| self.ledger(s).map_or(0, |l| l.over_budget)),
            ),
            (
                "simplified",
                "outputs made simpler to stay within the budget or the message",
                Box::new(|s| self.ledger(s).map_or(0, |l| l.simplified)),
            ),
            (
                "unpaired",
                "tracker: skeletons fitted without their distance map",
                Box::new(|s| self.ledger(s).map_or(0, |l| l.unpaired)),
            ),
            (
                "empty",
                "source: silhouettes with no foreground",
                Box::new(|s| self.ledger(s).map_or(0, |l| l.empty)),
            ),
            (
                "full",
                "source: silhouettes with no background (every pixel foreground)",
                Box::new(|s| self.ledger(s).map_or(0, |l| l.full)),
            ),
            (
                "page_faults",
                "page faults of the working thread once ready",
                Box::new(|s| self.ledger(s).map_or(0, |l| l.faults)),
            ),
            (
                "learned",
                "source: gray frames the background model learned (not published)",
                Box::new(|s| self.ledger(s).map_or(0, |l| l.learned)),
            ),
            (
                "stale",
                "source: a live input's frames queued while the pipeline started, skipped (not published)",
                Box::new(|s| self.ledger(s).map_or(0, |l| l.stale)),
            ),
            (
                "restarts",
                "restarts by the launcher",
                Box::new(|s| restarts(s) as u64),
            ),
            (
                "hangs",
                "hangs (no sign of life for hang_timeout_ms): killed and restarted",
                Box::new(|s| hangs(s) as u64),
            ),
        ];
        for (c, help, value) in &counters {
            let _ = writeln!(o, "# HELP skelstream_{c}_total {help}");
            let _ = writeln!(o, "# TYPE skelstream_{c}_total counter");
            for &s in &processes {
                let _ = writeln!(
                    o,
                    "skelstream_{c}_total{{pipeline=\"{pipeline}\",stage=\"{s}\"}} {}",
                    value(s)
                );
            }
        }
        let _ = writeln!(
            o,
            "# HELP skelstream_late_poses_total poses later than the frame period after their capture"
        );
        let _ = writeln!(o, "# TYPE skelstream_late_poses_total counter");
        let _ = writeln!(
            o,
            "skelstream_late_poses_total{{pipeline=\"{pipeline}\"}} {}",
            self.late_poses
        );
        let _ = writeln!(
            o,
            "# HELP skelstream_latency_seconds latency of every pose of the run: compute per stage, hop between stages, capture to pose"
        );
        let _ = writeln!(o, "# TYPE skelstream_latency_seconds summary");
        let mut series = |kind: &str, name: &str, h: &Histogram<u64>, sum_ns: u64| {
            let labels = format!("pipeline=\"{pipeline}\",kind=\"{kind}\",name=\"{name}\"");
            if !h.is_empty() {
                for q in [0.5, 0.9, 0.99, 0.999, 1.0] {
                    let _ = writeln!(
                        o,
                        "skelstream_latency_seconds{{{labels},quantile=\"{q}\"}} {}",
                        h.value_at_quantile(q) as f64 * 1e-9
                    );
                }
            }
            let _ = writeln!(
                o,
                "skelstream_latency_seconds_sum{{{labels}}} {}",
                sum_ns as f64 * 1e-9
            );
            let _ = writeln!(
                o,
                "skelstream_latency_seconds_count{{{labels}}} {}",
                h.len()
            );
        };
        let l = &self.latencies;
        for s in StageId::STAGES {
            series(
                "compute",
                s.name(),
                &l.compute[s.index()],
                l.compute_sum[s.index()],
            );
            if let Some(hop) = s.hop() {
                series("hop", hop, &l.hop[s.index()], l.hop_sum[s.index()]);
            }
        }
        series(
            "end_to_end",
            "capture_to_pose",
            &l.end_to_end,
            l.end_to_end_sum,
        );
        if let Some(r) = self.joint_rmse_deg() {
            let _ = writeln!(
                o,
                "# HELP skelstream_joint_rmse_degrees tracking error against the ground truth"
            );
            let _ = writeln!(o, "# TYPE skelstream_joint_rmse_degrees gauge");
            let _ = writeln!(
                o,
                "skelstream_joint_rmse_degrees{{pipeline=\"{pipeline}\"}} {r}"
            );
        }
        o
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn snapshot(s: StageId, pid: u32, n: u64, published: u64, processed: u64) -> StageMetrics {
        StageMetrics {
            stage: s as u32,
            pid,
            snapshot: n,
            published,
            processed,
            ..StageMetrics::default()
        }
    }

    /// A restarted stage's snapshots go on from its ledger: the newest
    /// incarnation's counts are the totals, and a late snapshot of a dead
    /// one is ignored. Seen failing with the check of `restarts` left out
    /// (the dead one's late 9 taken over the new one's 12).
    #[test]
    fn the_newest_incarnation_has_the_totals() {
        let mut m = Monitor::new(Vec::new());
        m.on_metrics(&snapshot(StageId::Distmap, 10, 1, 7, 7));
        let mut second = snapshot(StageId::Distmap, 11, 1, 12, 12);
        second.restarts = 1;
        m.on_metrics(&second);
        // The old process's last word, arriving late.
        m.on_metrics(&snapshot(StageId::Distmap, 10, 2, 9, 9));
        assert_eq!(m.total(StageId::Distmap).published, 12);
        assert_eq!(m.latest(StageId::Distmap).unwrap().pid, 11);
    }

    /// Inputs a stage never accounted for are dropped in the final report,
    /// and only there. Seen failing with `final_run` ignored.
    #[test]
    fn in_flight_inputs_count_as_dropped_at_the_end() {
        let mut m = Monitor::new(Vec::new());
        m.on_metrics(&snapshot(StageId::Source, 1, 1, 10, 0));
        m.on_metrics(&snapshot(StageId::Distmap, 2, 1, 8, 8));
        let during = m.report("p", false, |_| 0, |_| 0);
        let end = m.report("p", true, |_| 0, |_| 0);
        assert_eq!(during.stage(StageId::Distmap).dropped, 0);
        assert_eq!(end.stage(StageId::Distmap).dropped, 2);
        assert_eq!(end.stage(StageId::Distmap).received, Some(10));
        assert_eq!(end.stage(StageId::Source).received, None);
        assert!(!m.drained());
    }
}
