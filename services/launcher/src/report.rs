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

/// What became of the frames, over the whole pipeline.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Frames {
    /// Frames the source published.
    pub published: u64,
    /// Poses the tracker published.
    pub processed: u64,
    /// Inputs dropped by any stage (and those in flight at the end).
    pub dropped: u64,
    /// Inputs refused by any stage.
    pub errors: u64,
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
    /// Inputs that reached it (None for the source).
    pub received: Option<u64>,
    pub processed: u64,
    pub published: u64,
    /// Overwritten before the stage could read them (seen by the stage as
    /// gaps), plus those lost in flight when a stage restarted or the run
    /// ended.
    pub dropped: u64,
    /// The part of `dropped` the stage saw itself.
    pub dropped_seen: u64,
    pub errors: u64,
    pub overflows: u64,
    pub late: u64,
    pub steady_state: SteadyState,
    pub cpu_percent: f64,
    pub pid: u32,
}

/// Tracking against the ground truth of a synthetic source.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Accuracy {
    pub joint_rmse_deg: Option<f64>,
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
        let mut o = format!(
            "skelstream run `{}`: {} frames published, {} poses, {} dropped, {} errors\n",
            self.pipeline, f.published, f.processed, f.dropped, f.errors
        );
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
        if let Some(a) = &self.accuracy {
            let _ = writeln!(
                o,
                "accuracy: joint RMSE {:.3}°, effector error median {:.3} px (p95 {:.3}), tracked {:.1} % of poses",
                a.joint_rmse_deg.unwrap_or(f64::NAN),
                a.effector_error_px.median,
                a.effector_error_px.p95,
                100.0 * a.tracked_fraction
            );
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
        let text = serde_json::to_string(&r).unwrap();
        let back: Report = serde_json::from_str(&text).unwrap();
        assert_eq!(back, r);
        assert_eq!(back.stage(StageId::Distmap).received, Some(3));
    }
}
