//! The run report: what `skelstream run --report FILE` writes, what it
//! prints at exit, and what tests read back, as one typed structure.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use skelstream_protocol::{Quantiles, StageId};

/// Latency quantiles in microseconds, and how many values they summarise.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Latency {
    pub count: u64,
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

impl From<&Quantiles> for Latency {
    fn from(q: &Quantiles) -> Self {
        let us = |ns: u64| ns as f64 / 1000.0;
        Latency {
            count: q.count,
            p50: us(q.p50),
            p90: us(q.p90),
            p99: us(q.p99),
            p999: us(q.p999),
            max: us(q.max),
        }
    }
}

/// What became of each frame, each counted once, from the stages'
/// ledgers (what each stage took, skipped, refused and published, by the
/// `index` of its inputs):
/// `published + Σ injected = poses + Σ dropped_at + Σ errors_at + in_flight_at_stop`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Frames {
    /// Frames the pipeline's source published.
    pub published: u64,
    /// Frames of another publisher on a stage's input topic (an injector,
    /// a replay, the bridge's remote frames), by the stage they entered.
    pub injected: BTreeMap<String, u64>,
    /// Frames whose pose was published (tracked or lost).
    pub poses: u64,
    /// Per worker: frames its upstream published that it never took
    /// (overwritten before it woke, sent while it was down), and frames it
    /// held when it died.
    pub dropped_at: BTreeMap<String, u64>,
    /// Per worker: frames it refused.
    pub errors_at: BTreeMap<String, u64>,
    /// Frames in a stage's buffer or in its hands when the run stopped.
    pub in_flight_at_stop: u64,
    /// The same accounting per publisher, by the origin code its frames
    /// carry (`source`: the pipeline's own; `<stage>/<slot>`: a publisher
    /// outside the pipeline on that stage's topic), each with
    /// `frames = poses + Σ dropped_at + Σ errors_at + in_flight_at_stop`;
    /// their sums are the figures above. Empty when a stage ran without a
    /// ledger.
    #[serde(default)]
    pub publishers: BTreeMap<String, PublisherFrames>,
    /// A live input's frames queued while the pipeline started, skipped by
    /// the source before its first (`[source] live`): never published, so
    /// outside the equation.
    #[serde(default)]
    pub skipped_at_start: u64,
}

/// What became of one publisher's frames (see [`Frames::publishers`]).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PublisherFrames {
    /// The code its frames carry (`Head::origin`).
    pub origin: u32,
    /// The stage its frames entered at (`source` for the pipeline's own).
    pub entered_at: String,
    /// Its iceoryx2 publisher id, in hex; `shared` for the last slot of a
    /// stage when more publishers came than it has slots; none for the
    /// pipeline's source.
    pub publisher: Option<String>,
    /// Frames it published (the source), or that its stage of entry took.
    pub frames: u64,
    pub poses: u64,
    pub dropped_at: BTreeMap<String, u64>,
    pub errors_at: BTreeMap<String, u64>,
    pub in_flight_at_stop: u64,
    /// Of `dropped_at`, frames a stage never saw go missing: published by
    /// its upstream after the last one of this origin it took (it was
    /// down, or it is the end of a run cut short); the rest were gaps of
    /// the origin's `origin_index`, each seen.
    pub unseen: u64,
}

impl PublisherFrames {
    /// Frames in minus frames accounted for: 0 when exact.
    pub fn balance(&self) -> i64 {
        self.frames as i64
            - (self.poses
                + self.dropped_at.values().sum::<u64>()
                + self.errors_at.values().sum::<u64>()
                + self.in_flight_at_stop) as i64
    }
}

impl Frames {
    pub fn dropped(&self) -> u64 {
        self.dropped_at.values().sum()
    }

    pub fn errors(&self) -> u64 {
        self.errors_at.values().sum()
    }

    /// Frames in minus frames accounted for: 0 when every frame is
    /// accounted for exactly once.
    pub fn balance(&self) -> i64 {
        let frames_in = self.published + self.injected.values().sum::<u64>();
        frames_in as i64
            - (self.poses + self.dropped() + self.errors() + self.in_flight_at_stop) as i64
    }
}

/// Allocations from a stage's warm-up frame to its last frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct SteadyState {
    pub frames: u64,
    pub allocations: u64,
    pub allocations_per_frame: f64,
}

/// One stage over all its incarnations.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StageReport {
    /// What its upstream published (None for the source).
    pub received: Option<u64>,
    pub processed: u64,
    pub published: u64,
    /// Its `frames.dropped_at`.
    pub dropped: u64,
    /// The part of `dropped` the stage counted itself (gaps of its input's
    /// index, frames it held when it died); the rest it never saw: sent
    /// while it was down and not followed by a frame it took.
    pub dropped_seen: u64,
    pub errors: u64,
    pub overflows: u64,
    pub late: u64,
    pub steady_state: SteadyState,
    /// Page faults of its working thread once it was ready (ports open,
    /// memory prefaulted), over every incarnation: faults on the hot path.
    pub page_faults: u64,
    /// Source: gray frames its background model learned (its bootstrap,
    /// and again after a refused frame); not published.
    #[serde(default)]
    pub learned: u64,
    /// Outputs over the stage's `budget_us` (received → published), and
    /// that budget (0: none).
    #[serde(default)]
    pub over_budget: u64,
    #[serde(default)]
    pub budget_us: u64,
    /// Outputs made simpler to stay within the budget or the message (the
    /// tracker's fit stopped at its deadline; the skeleton's graph
    /// simplified).
    #[serde(default)]
    pub simplified: u64,
    /// Tracker: skeletons fitted on the skeleton alone, their frame's
    /// distance map no longer held (the silhouette term skipped).
    #[serde(default)]
    pub unpaired: u64,
    /// Source: silhouettes segmented from gray frames with no foreground
    /// (nobody in view), and with no background (every pixel foreground).
    #[serde(default)]
    pub empty: u64,
    #[serde(default)]
    pub full: u64,
    pub cpu_percent: f64,
    pub pid: u32,
}

/// Tracking against the ground truth of a synthetic source.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Accuracy {
    pub joint_rmse_deg: Option<f64>,
    /// Per joint of the model, by name: its RMSE in its unit (degrees for
    /// a revolute joint, pixels for a prismatic one), over the poses
    /// paired with their truth.
    #[serde(default)]
    pub joints: std::collections::BTreeMap<String, f64>,
    pub effector_error_px: EffectorError,
    pub tracked_fraction: f64,
    pub poses: u64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct EffectorError {
    pub median: f64,
    pub p95: f64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Tracking {
    pub poses: u64,
    pub tracked_fraction: f64,
}

/// The Zenoh bridge, when the pipeline runs one.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct BridgeReport {
    pub poses_forwarded: u64,
    pub errors: u64,
    pub dropped: u64,
    pub tracker_to_bridge: Latency,
    pub capture_to_network: Latency,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// The skelstream version that wrote it (CHANGELOG.md says what
    /// changed between versions, report keys included).
    #[serde(default)]
    pub version: String,
    pub pipeline: String,
    pub frames: Frames,
    /// Compute per stage (by name), hops (`source_to_distmap`, ...) and
    /// `end_to_end`.
    pub latency_us: BTreeMap<String, Latency>,
    /// Against the ground truth (synthetic source only).
    pub accuracy: Option<Accuracy>,
    pub tracking: Tracking,
    /// Per process, by name (the bridge only when it ran).
    pub restarts: BTreeMap<String, u32>,
    pub hangs: BTreeMap<String, u32>,
    pub stages: BTreeMap<String, StageReport>,
    pub bridge: Option<BridgeReport>,
    pub deadline: Deadline,
}

/// The frame period is each frame's deadline: a pose later than it (end
/// to end, capture to pose) is late.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Deadline {
    /// The frame period, µs (0: no deadline, as for an unpaced source).
    pub period_us: f64,
    /// Poses whose end-to-end latency exceeded the period.
    pub late_poses: u64,
    /// The source's clock: how late it made each frame after its planned
    /// time (a paced source only).
    pub clock_jitter: ClockJitter,
}

/// Actual − planned capture time of the source's frames, µs (quantiles to
/// within 9 %, the width of a histogram bucket; the largest exact).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ClockJitter {
    pub frames: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

impl Report {
    /// The report of one stage (all of them are always there).
    pub fn stage(&self, s: StageId) -> StageReport {
        self.stages.get(s.name()).copied().unwrap_or_default()
    }

    /// A latency row: a stage's name, a hop's name, or `end_to_end`.
    pub fn latency(&self, name: &str) -> Latency {
        self.latency_us.get(name).copied().unwrap_or_default()
    }

    /// The rows of the summary table, in data-flow order.
    pub fn latency_rows() -> Vec<&'static str> {
        let mut rows = Vec::new();
        for s in StageId::STAGES {
            if let Some(h) = s.hop() {
                rows.push(h);
            }
            rows.push(s.name());
        }
        rows.push("end_to_end");
        rows
    }

    /// The summary `skelstream run` prints at exit.
    pub fn summary(&self) -> String {
        use std::fmt::Write;
        let f = &self.frames;
        let injected: u64 = f.injected.values().sum();
        let mut o = format!(
            "skelstream run `{}`: {} frames published{}, {} poses, {} dropped, {} refused, {} in flight at the stop\n",
            self.pipeline,
            f.published,
            match (injected, f.skipped_at_start) {
                (0, 0) => String::new(),
                (i, 0) => format!(" (and {i} injected)"),
                (0, k) => format!(" ({k} queued before the start skipped)"),
                (i, k) => format!(" (and {i} injected; {k} queued before the start skipped)"),
            },
            f.poses,
            f.dropped(),
            f.errors(),
            f.in_flight_at_stop
        );
        if injected > 0 {
            for (name, p) in &f.publishers {
                let _ = writeln!(
                    o,
                    "  {name}{}: {} frames, {} poses, {} dropped, {} refused, {} in flight",
                    p.publisher
                        .as_ref()
                        .map_or(String::new(), |id| format!(" (publisher {id})")),
                    p.frames,
                    p.poses,
                    p.dropped_at.values().sum::<u64>(),
                    p.errors_at.values().sum::<u64>(),
                    p.in_flight_at_stop
                );
            }
        }
        let _ = writeln!(
            o,
            "{:<22} {:>9} {:>9} {:>9} {:>9} {:>9}",
            "latency (µs)", "p50", "p90", "p99", "p99.9", "max"
        );
        for k in Self::latency_rows() {
            let q = self.latency(k);
            let _ = writeln!(
                o,
                "{k:<22} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
                q.p50, q.p90, q.p99, q.p999, q.max
            );
        }
        if self.deadline.period_us > 0.0 {
            let _ = writeln!(
                o,
                "deadline: {} poses later than the frame period ({:.1} ms, capture to pose)",
                self.deadline.late_poses,
                self.deadline.period_us / 1000.0
            );
        }
        let j = &self.deadline.clock_jitter;
        if j.frames > 0 {
            let _ = writeln!(
                o,
                "source clock: frames made {:.1} µs after their time (p50), p99 {:.1} µs, max {:.1} µs",
                j.p50_us, j.p99_us, j.max_us
            );
        }
        if let Some(a) = &self.accuracy {
            let _ = writeln!(
                o,
                "accuracy: joint RMSE {:.3}°, effector error median {:.3} px (p95 {:.3}), tracked {:.1} % of poses",
                a.joint_rmse_deg.unwrap_or(f64::NAN),
                a.effector_error_px.median,
                a.effector_error_px.p95,
                100.0 * a.tracked_fraction
            );
            if let Some((name, e)) = a.joints.iter().max_by(|x, y| x.1.total_cmp(y.1)) {
                let _ = writeln!(
                    o,
                    "worst joint: {name} at {e:.3} RMSE (degrees; pixels for a slide)"
                );
            }
        }
        o
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The rows follow the data flow, each hop before the stage it enters.
    /// Seen failing with the hop pushed after its stage.
    #[test]
    fn latency_rows_follow_the_data_flow() {
        assert_eq!(
            Report::latency_rows(),
            [
                "source",
                "source_to_distmap",
                "distmap",
                "distmap_to_skeleton",
                "skeleton",
                "skeleton_to_tracker",
                "tracker",
                "end_to_end"
            ]
        );
    }

    #[test]
    fn a_report_round_trips_through_json() {
        let mut r = Report {
            pipeline: "p".into(),
            ..Report::default()
        };
        r.stages.insert(
            "distmap".into(),
            StageReport {
                received: Some(3),
                processed: 2,
                dropped: 1,
                ..StageReport::default()
            },
        );
        r.frames.published = 5;
        r.frames.poses = 2;
        r.frames.dropped_at.insert("distmap".into(), 1);
        r.frames.errors_at.insert("tracker".into(), 1);
        r.frames.in_flight_at_stop = 1;
        assert_eq!(r.frames.balance(), 0);
        r.frames.injected.insert("distmap".into(), 1);
        assert_eq!(r.frames.balance(), 1, "an injected frame not accounted");
        let text = serde_json::to_string(&r).unwrap();
        let back: Report = serde_json::from_str(&text).unwrap();
        assert_eq!(back, r);
        assert_eq!(back.stage(StageId::Distmap).received, Some(3));
    }
}
