//! `skelstream-tracker`: the IK tracker process. It takes the newest
//! skeleton message, checks and reads it into a reused graph, fits the
//! model from the previous pose, and writes the pose straight into a
//! loaned `pose` sample, with the end-to-end latency (capture to pose) in
//! its metrics. With `[tracker] budget_us`, the fit stops at the budget
//! (the best pose found by then; counted in `simplified`). With
//! `[tracker] silhouette_weight` (the default), it also reads the distance
//! maps (a `Companion` subscription, paired with the skeleton by frame)
//! for the silhouette term; a skeleton whose map is no longer held is
//! fitted on the skeleton alone and counted in `unpaired`. With a budget
//! and a CPU beside its own that no stage uses, a search thread there
//! (idle priority) runs the recovery search after a gap whole
//! (`[tracker] search_thread`; `skelstream_tracker::search_thread`).

use std::process::ExitCode;

use skelstream_model::Model;
use skelstream_protocol::StageId;
use skelstream_runtime::Stage;
use skelstream_runtime::port::{Companion, Distmaps, Input, Output, Poses, Skeletons};
use skelstream_runtime::pose_message::PoseWriter;
use skelstream_runtime::skeleton_message::read_skeleton;
use skelstream_skeleton::Graph;
use skelstream_tracker::budget::Margin;
use skelstream_tracker::calibrate::{Calibrator, Figure, Step};
use skelstream_tracker::search_thread::SearchThread;
use skelstream_tracker::silhouette::Map;
use skelstream_tracker::track::Tracker;
use skelstream_tracker::{Config, Solver};

/// The process: `skelstream-tracker`'s `main` (its binary in `clients/cli`
/// declares the counting allocator and calls this).
pub fn main() -> ExitCode {
    skelstream_runtime::stage::main(StageId::Tracker, run)
}

fn run(stage: &mut Stage) -> anyhow::Result<()> {
    let model = Model::load(&stage.config.pipeline.model)?;
    let mut writer = PoseWriter::new(&model)?;
    // The model's own figure as the synthetic source draws it (its limb
    // radius), skeletonized as the skeleton stage does: the reference a
    // frame's skeleton is measured against.
    let mut calibrator = stage.config.tracker.calibrate.then(|| {
        let radius = skelstream_source::synthetic::Style::default().radius;
        Calibrator::with_figure(&model, Figure::new(&model, radius, &stage.config.skeleton))
    });
    let nominal = model.clone();
    let mut tracker = Tracker::new(Solver::new(model, Config::default()), stage.config.tracker);
    // With a budget, the recovery search after a gap, whole, on the CPU
    // beside the stage's when no stage runs there, at idle priority.
    if let Some(cpu) = stage.config.tracker_search_cpu() {
        let own = Tracker::new(
            Solver::new(nominal.clone(), Config::default()),
            stage.config.tracker,
        );
        tracker.set_search(Some(SearchThread::spawn(own, move || {
            if let Err(e) = skelstream_runtime::process::pin_to_cpu(cpu) {
                tracing::warn!("tracker search thread: cannot pin to CPU {cpu}: {e}");
            }
            if let Err(e) = skelstream_runtime::process::set_idle_priority() {
                tracing::warn!("tracker search thread: cannot take idle priority: {e}");
            }
        })?));
    }
    let input = Input::<Skeletons>::open(&stage.ipc)?;
    // The distance maps, for the silhouette term: each skeleton is fitted
    // with its frame's map when it is still held.
    let mut maps = (stage.config.tracker.silhouette_weight > 0.0)
        .then(|| Companion::<Distmaps>::open(&stage.ipc))
        .transpose()?;
    let max_pixels = stage.config.max_frame_pixels();
    let mut output = Output::<Poses>::open(&stage.ipc, StageId::Tracker)?;
    stage.adopt(&mut output);
    let mut graph = Graph::default();
    let mut failure = None;
    let budget_ns = stage.config.tracker.budget_us * 1000;
    // Time kept from the budget for what follows a fit stopped at its
    // deadline (writing and sending the pose), learned from the frames cut.
    let mut margin = Margin::new(budget_ns);
    // The frames' period, to tell from their capture times how many
    // frames each comes after the last (dropped on the way, or a camera
    // that stalled): no motion carries a limb's identity across them.
    let period_ns = 1e9 / stage.config.frame_rate();
    let mut last_capture_ns = None;
    stage.serve(&input, |stage| {
        let Some(msg) = stage.newest(&input) else {
            return;
        };
        let head = *msg.head();
        if let Err(e) = read_skeleton(msg.sample.payload(), &mut graph) {
            return stage.refuse(format_args!("{e}"));
        }
        let received_ns = msg.received_ns;
        drop(msg);
        let capture_ns = head.trace.capture_ns;
        tracker.elapsed(frames_between(last_capture_ns, capture_ns, period_ns));
        last_capture_ns = Some(capture_ns);
        // The frame's distance map, checked as the skeleton stage checks
        // it; without it, the skeleton alone (counted).
        let map_sample = match maps.as_mut().map(|m| stage.paired(m, &head)) {
            None => None,
            Some(Some(s)) => Some(s),
            Some(None) => {
                stage.stats.unpaired();
                None
            }
        };
        let map = map_sample.as_ref().and_then(|s| {
            let h = s.user_header();
            let valid = skelstream_runtime::validate::distmap(h, s.payload().len(), max_pixels);
            if let Err(why) = &valid {
                stage.stats.unpaired();
                tracing::warn!("{why}: frame {} fitted on its skeleton alone", head.seq);
            }
            valid
                .ok()
                .and_then(|()| Map::new(s.payload(), h.width as usize, h.height as usize))
        });
        let gathering = calibrator.as_ref().is_some_and(|c| !c.settled());
        let step = calibrator.as_mut().map(|c| c.observe(&graph));
        if let Some(Step::Changed(s)) = step {
            tracker.rescale(&nominal, s);
            writer.rescale(&nominal, s);
        }
        // Logged when the first estimate is made.
        let settled = calibrator.as_ref().is_some_and(|c| c.settled());
        if let (Some(Step::Changed(s) | Step::Kept(s)), true, true) = (step, settled, gathering) {
            tracing::info!(
                scale = s,
                frame = head.seq,
                "calibrated: the model at {s:.3} of its size"
            );
        }
        // The fit's deadline: the budget from the frame's reception, less
        // a margin for writing and sending the pose.
        tracker.set_deadline((budget_ns > 0).then(|| {
            let spent = skelstream_runtime::process::now_ns().saturating_sub(received_ns);
            let left = margin.left_ns(spent);
            std::time::Instant::now() + std::time::Duration::from_nanos(left)
        }));
        // Until the first estimate is made, poses are fitted at the
        // provisional scale and flagged; before any frame is measured, no
        // scale: no pose.
        writer.calibrating = calibrator.is_some() && !settled;
        let r = if step == Some(Step::Gathering) {
            tracker.result.tracked = false;
            &tracker.result
        } else {
            tracker.track_with_map(&graph, map.as_ref())
        };
        if r.cut {
            stage.stats.simplified();
        }
        let mut sample = match output.loan() {
            Ok(s) => s,
            Err(e) => {
                failure = Some(e.to_string());
                return skelstream_runtime::stage::request_stop();
            }
        };
        writer.write(r, head, sample.payload_mut());
        let cut = r.cut;
        if let Err(e) = output.send_counted(sample, head, received_ns, &mut stage.stats) {
            stage.refuse(format_args!("{e}"));
        }
        if cut {
            let end = skelstream_runtime::process::now_ns() as i64;
            let over = end - (received_ns + budget_ns) as i64;
            margin.cut(over);
        }
        // The fit refines the scale, for the next frames (after the pose
        // is sent: no latency added). Every 10 tracked frames at most: a
        // debug line, the first estimate's is the info one.
        if let Some(Step::Changed(s)) = calibrator
            .as_mut()
            .map(|c| c.refine(&mut tracker, &nominal))
        {
            tracker.rescale(&nominal, s);
            writer.rescale(&nominal, s);
            tracing::debug!(
                scale = s,
                frame = head.seq,
                "calibration refined: the model at {s:.4} of its size"
            );
        }
    });
    if let Some(s) = tracker.search() {
        tracing::info!(
            handed = s.handed,
            taken = s.taken,
            "tracker search thread: {} frames searched, {} poses taken",
            s.handed,
            s.taken
        );
    }
    match failure {
        Some(f) => anyhow::bail!(f),
        None => Ok(()),
    }
}

/// How many frame periods `capture_ns` comes after `last_ns` (1 for the
/// first frame, or a clock that went back).
fn frames_between(last_ns: Option<u64>, capture_ns: u64, period_ns: f64) -> u32 {
    last_ns.map_or(1, |l| {
        let periods = capture_ns.saturating_sub(l) as f64 / period_ns;
        periods.round().clamp(1.0, u32::MAX as f64) as u32
    })
}

#[cfg(test)]
mod tests {
    use super::frames_between;

    /// Capture times to frames: the next frame is 1 (a camera's jitter of
    /// up to half a period included), a stall or frames dropped on the
    /// way are as many periods as passed, a clock gone back is 1.
    #[test]
    fn capture_times_count_the_frames_between() {
        let p = 16_666_667.0;
        assert_eq!(frames_between(None, 5, p), 1);
        assert_eq!(frames_between(Some(0), 16_666_667, p), 1);
        assert_eq!(frames_between(Some(0), 23_000_000, p), 1, "jitter");
        assert_eq!(frames_between(Some(0), 43_000_000, p), 3, "two dropped");
        assert_eq!(frames_between(Some(0), 26 * 16_666_667, p), 26, "a stall");
        assert_eq!(frames_between(Some(9), 3, p), 1, "a clock gone back");
    }
}
