//! What the launcher and `skelstream top` watch of a running pipeline: the
//! stages' metrics, and the poses against the ground truth. It turns them
//! into the status line, the `--report` JSON and the Prometheus text.

use std::collections::VecDeque;

use hdrhistogram::Histogram;
use protocol::{GroundTruth, Pose, Quantiles, StageMetrics, pose_status, stage};
use serde_json::{Value, json};

pub const HOPS: [&str; 3] = [
    "source_to_distmap",
    "distmap_to_skeleton",
    "skeleton_to_tracker",
];

#[derive(Default)]
pub struct Accuracy {
    /// Squared errors of the revolute parameters (degrees²).
    sq: f64,
    count: u64,
    tracked: u64,
    poses: u64,
    /// Effector errors in thousandths of a pixel.
    effector: Option<Histogram<u64>>,
}

/// Counters of a stage summed over the incarnations that came before its
/// current process (a restarted stage starts its counters again).
#[derive(Clone, Copy, Default)]
pub struct Carried {
    pub published: u64,
    pub processed: u64,
    pub dropped: u64,
    pub errors: u64,
    pub overflows: u64,
}

/// The processes the launcher supervises: the stages and the bridge.
pub const SUPERVISED: usize = stage::COUNT + 1;

pub struct Monitor {
    pub latest: [Option<StageMetrics>; stage::COUNT],
    /// When each stage's (and the bridge's) newest snapshot arrived, and
    /// from which process.
    pub seen_at: [Option<(std::time::Instant, u32)>; SUPERVISED],
    /// Processes found hung and killed, per stage (and the bridge).
    pub hangs: [u32; SUPERVISED],
    /// The Zenoh bridge's newest metrics, if a bridge runs.
    pub bridge: Option<StageMetrics>,
    pub carried: [Carried; stage::COUNT],
    pub restarts: [u32; SUPERVISED],
    /// Which parameters are angles (the others are lengths).
    revolute: Vec<bool>,
    truths: VecDeque<GroundTruth>,
    pub accuracy: Accuracy,
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1000.0
}

pub fn quantiles_json(q: &Quantiles) -> Value {
    json!({
        "count": q.count,
        "p50": us(q.p50), "p90": us(q.p90), "p99": us(q.p99),
        "p999": us(q.p999), "max": us(q.max),
    })
}

impl Monitor {
    pub fn new(revolute: Vec<bool>) -> Self {
        Monitor {
            latest: [None; stage::COUNT],
            seen_at: [None; SUPERVISED],
            hangs: [0; SUPERVISED],
            bridge: None,
            carried: [Carried::default(); stage::COUNT],
            restarts: [0; SUPERVISED],
            revolute,
            truths: VecDeque::with_capacity(256),
            accuracy: Accuracy::default(),
        }
    }

    pub fn on_metrics(&mut self, m: &StageMetrics) {
        let s = m.stage as usize;
        if s == stage::BRIDGE {
            self.bridge = Some(*m);
            self.seen_at[s] = Some((std::time::Instant::now(), m.pid));
            return;
        }
        if s >= stage::COUNT {
            return;
        }
        // The newest snapshot of the newest process: a snapshot of a dead
        // incarnation that arrives late is ignored.
        if let Some(old) = &self.latest[s] {
            if old.pid == m.pid && old.snapshot >= m.snapshot {
                return;
            }
            if old.pid != m.pid {
                if m.restarts < old.restarts {
                    return;
                }
                // A new incarnation: keep what the last one counted.
                let c = &mut self.carried[s];
                c.published += old.published;
                c.processed += old.processed;
                c.dropped += old.dropped;
                c.errors += old.errors;
                c.overflows += old.overflows;
            }
        }
        self.latest[s] = Some(*m);
        self.seen_at[s] = Some((std::time::Instant::now(), m.pid));
    }

    pub fn on_truth(&mut self, t: &GroundTruth) {
        if self.truths.len() == 256 {
            self.truths.pop_front();
        }
        self.truths.push_back(*t);
    }

    pub fn on_pose(&mut self, p: &Pose) {
        let a = &mut self.accuracy;
        a.poses += 1;
        if p.status != pose_status::LOST {
            a.tracked += 1;
        }
        let Some(t) = self.truths.iter().find(|t| t.seq == p.head.seq) else {
            return;
        };
        let dof = (p.dof.min(t.dof) as usize).min(self.revolute.len());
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
        for e in 0..ne.min(protocol::MAX_EFFECTORS) {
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
        let a = &self.accuracy;
        (a.count > 0).then(|| (a.sq / a.count as f64).sqrt())
    }

    pub fn accuracy_json(&self) -> Value {
        let a = &self.accuracy;
        let Some(h) = &a.effector else {
            return Value::Null;
        };
        json!({
            "joint_rmse_deg": self.joint_rmse_deg(),
            "effector_error_px": {
                "median": h.value_at_quantile(0.5) as f64 / 1000.0,
                "p95": h.value_at_quantile(0.95) as f64 / 1000.0,
            },
            "tracked_fraction": if a.poses > 0 { a.tracked as f64 / a.poses as f64 } else { 0.0 },
            "poses": a.poses,
        })
    }

    /// A stage's counters over all its incarnations.
    pub fn total(&self, s: usize) -> Carried {
        let (c, m) = (self.carried[s], self.latest[s].unwrap_or_default());
        Carried {
            published: c.published + m.published,
            processed: c.processed + m.processed,
            dropped: c.dropped + m.dropped,
            errors: c.errors + m.errors,
            overflows: c.overflows + m.overflows,
        }
    }

    /// Frames published by the stage upstream of `s` (0 for the source).
    /// A killed upstream process may have published more after its last
    /// snapshot: what this stage saw is then the better count.
    fn upstream_published(&self, s: usize) -> u64 {
        if s == 0 {
            return 0;
        }
        let t = self.total(s);
        self.total(s - 1)
            .published
            .max(t.processed + t.errors + t.dropped)
    }

    /// Inputs of stage `s` not accounted for by the stage itself: in
    /// flight, lost while it restarted, or lost at the end of the run.
    pub fn unaccounted(&self, s: usize) -> u64 {
        let t = self.total(s);
        self.upstream_published(s)
            .saturating_sub(t.processed + t.errors + t.dropped)
    }

    /// Whether a finite source is done and every frame it sent has been
    /// accounted for by every stage.
    pub fn drained(&self) -> bool {
        let Some(src) = self.latest[stage::SOURCE] else {
            return false;
        };
        src.done == 1
            && (1..stage::COUNT).all(|s| self.latest[s].is_some() && self.unaccounted(s) == 0)
    }

    pub fn dropped(&self) -> u64 {
        (0..stage::COUNT).map(|s| self.total(s).dropped).sum()
    }

    pub fn errors(&self) -> u64 {
        (0..stage::COUNT).map(|s| self.total(s).errors).sum()
    }

    /// The `--report` JSON. `final_run`: the inputs still unaccounted for
    /// are counted as dropped (they were in flight when the run ended).
    pub fn report(&self, pipeline: &str, final_run: bool) -> Value {
        let mut stages = serde_json::Map::new();
        let mut latency = serde_json::Map::new();
        let (mut dropped, mut errors) = (0, 0);
        for s in 0..stage::COUNT {
            let name = stage::NAMES[s];
            let m = self.latest[s].unwrap_or_default();
            let t = self.total(s);
            let lost = if final_run { self.unaccounted(s) } else { 0 };
            dropped += t.dropped + lost;
            errors += t.errors;
            stages.insert(
                name.into(),
                json!({
                    "received": if s == 0 { Value::Null } else { json!(self.upstream_published(s)) },
                    "processed": t.processed,
                    "published": t.published,
                    // Overwritten before the stage could read them (seen by
                    // the stage as gaps), plus those lost in flight when a
                    // stage restarted or the run ended.
                    "dropped": t.dropped + lost,
                    "dropped_seen": t.dropped,
                    "errors": t.errors,
                    "overflows": t.overflows,
                    "late": m.late,
                    "steady_state": {
                        "frames": m.steady_frames,
                        "allocations": m.steady_allocs,
                        "allocations_per_frame": if m.steady_frames > 0 { m.steady_allocs as f64 / m.steady_frames as f64 } else { 0.0 },
                    },
                    "cpu_percent": if m.wall_ns > 0 { 100.0 * m.cpu_ns as f64 / m.wall_ns as f64 } else { 0.0 },
                    "pid": m.pid,
                }),
            );
            latency.insert(name.into(), quantiles_json(&m.compute));
            if s > 0 {
                latency.insert(HOPS[s - 1].into(), quantiles_json(&m.hop));
            }
        }
        let tracker = self.total(stage::TRACKER);
        let e2e = self.latest[stage::TRACKER].unwrap_or_default().end_to_end;
        latency.insert("end_to_end".into(), quantiles_json(&e2e));
        let bridge = self.bridge.map(|b| {
            json!({
                "poses_forwarded": b.published,
                "errors": b.errors,
                "dropped": b.dropped,
                "tracker_to_bridge": quantiles_json(&b.hop),
                "capture_to_network": quantiles_json(&b.end_to_end),
            })
        });
        let per_stage = |v: &[u32; SUPERVISED]| -> serde_json::Map<String, Value> {
            let mut m: serde_json::Map<String, Value> = (0..stage::COUNT)
                .map(|s| (stage::NAMES[s].to_string(), json!(v[s])))
                .collect();
            if self.bridge.is_some() {
                m.insert("bridge".into(), json!(v[stage::BRIDGE]));
            }
            m
        };
        let (restarts, hangs) = (per_stage(&self.restarts), per_stage(&self.hangs));
        let source = self.total(stage::SOURCE);
        json!({
            "pipeline": pipeline,
            "frames": {
                "published": source.published,
                "processed": tracker.processed,
                "dropped": dropped,
                "errors": errors,
            },
            "latency_us": latency,
            "accuracy": self.accuracy_json(),
            "tracking": {
                "poses": self.accuracy.poses,
                "tracked_fraction": if self.accuracy.poses > 0 {
                    self.accuracy.tracked as f64 / self.accuracy.poses as f64
                } else {
                    0.0
                },
            },
            "restarts": restarts,
            "hangs": hangs,
            "stages": stages,
            "bridge": bridge,
        })
    }

    /// The Prometheus text exposition of the current state.
    pub fn prometheus(&self, pipeline: &str) -> String {
        use std::fmt::Write;
        let mut o = String::new();
        let counters = [
            ("published", "frames published"),
            ("processed", "inputs processed"),
            ("dropped", "inputs dropped before processing"),
            ("errors", "inputs refused"),
            ("restarts", "restarts by the launcher"),
        ];
        for (c, help) in counters {
            let _ = writeln!(o, "# HELP skelstream_{c}_total {help}");
            let _ = writeln!(o, "# TYPE skelstream_{c}_total counter");
            for s in 0..stage::COUNT {
                let m = self.total(s);
                let v = match c {
                    "published" => m.published,
                    "processed" => m.processed,
                    "dropped" => m.dropped,
                    "errors" => m.errors,
                    _ => self.restarts[s] as u64,
                };
                let _ = writeln!(
                    o,
                    "skelstream_{c}_total{{pipeline=\"{pipeline}\",stage=\"{}\"}} {v}",
                    stage::NAMES[s]
                );
            }
        }
        let _ = writeln!(
            o,
            "# HELP skelstream_latency_seconds latency quantiles: compute per stage, hop between stages, end to end"
        );
        let _ = writeln!(o, "# TYPE skelstream_latency_seconds summary");
        let mut series = |kind: &str, name: &str, q: &Quantiles| {
            for (label, v) in [
                ("0.5", q.p50),
                ("0.9", q.p90),
                ("0.99", q.p99),
                ("0.999", q.p999),
                ("1", q.max),
            ] {
                let _ = writeln!(
                    o,
                    "skelstream_latency_seconds{{pipeline=\"{pipeline}\",kind=\"{kind}\",name=\"{name}\",quantile=\"{label}\"}} {}",
                    v as f64 * 1e-9
                );
            }
            let _ = writeln!(
                o,
                "skelstream_latency_seconds_count{{pipeline=\"{pipeline}\",kind=\"{kind}\",name=\"{name}\"}} {}",
                q.count
            );
        };
        for s in 0..stage::COUNT {
            let m = self.latest[s].unwrap_or_default();
            series("compute", stage::NAMES[s], &m.compute);
            if s > 0 {
                series("hop", HOPS[s - 1], &m.hop);
            }
        }
        let t = self.latest[stage::TRACKER].unwrap_or_default();
        series("end_to_end", "capture_to_pose", &t.end_to_end);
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
