//! Calibration: a subject of unknown size, drawn at scales 0.6 to 1.6 of
//! the model, through the real EDT and skeleton: the scale is estimated
//! from the first frames, and tracking at that scale is as good as at the
//! nominal size.

use skelstream_model::{JointKind, Model};
use skelstream_skeleton::Params;
use skelstream_source::synthetic::{Style, Trajectory, radii};
use skelstream_tracker::calibrate::{Calibrator, FIRST_FRAMES, Figure, Step};
use skelstream_tracker::rendered::Rendered;
use skelstream_tracker::track::{TrackConfig, Tracker};
use skelstream_tracker::{Config, Solver};

/// 1280×720, the base at the centre, so that the largest figure fits.
const W: usize = 1280;
const H: usize = 720;

struct Calibrated {
    /// The first estimate, and the scale at the end.
    first: f64,
    last: f64,
    /// Joint-angle RMSE (revolute joints, degrees) over the frames after
    /// the 30th, and the tracked share of them.
    rmse_deg: f64,
    tracked: f64,
    /// The same over the first 30 frames (the first estimate's and the
    /// frames right after it).
    early_rmse_deg: f64,
    early_tracked: f64,
}

/// How the tracker learns the size.
#[derive(Clone, Copy, PartialEq)]
enum Size {
    /// It keeps the nominal model.
    Nominal,
    /// It is given the drawn scale (the bound calibration can reach).
    Known,
    Calibrated,
}

fn calibrated_run(name: &str, scale: f64, size: Size, frames: usize) -> Calibrated {
    calibrated_from(name, scale, size, frames, None)
}

/// As [`calibrated_run`]; with `start`, calibrated from that scale as a
/// first estimate ([`Calibrator::starting_at`]): the refinement alone.
fn calibrated_from(
    name: &str,
    scale: f64,
    size: Size,
    frames: usize,
    start: Option<f64>,
) -> Calibrated {
    let mut m = Model::preset(name).unwrap();
    m.base_position = glam::DVec2::new(W as f64 / 2.0, H as f64 / 2.0);
    let drawn = m.scaled(scale);
    let style = Style::default();
    let tr = Trajectory::new(&m, &style, 42);
    let mut tracker = Tracker::new(
        Solver::new(m.clone(), Config::default()),
        TrackConfig::default(),
    );
    let mut calibrator = match start {
        Some(s) => {
            tracker.rescale(&m, s);
            Calibrator::starting_at(&m, s)
        }
        None => Calibrator::with_figure(&m, Figure::new(&m, style.radius, &Params::default())),
    };
    if size == Size::Known {
        tracker.rescale(&m, scale);
    }
    let n = m.dof();
    let mut rendered = Rendered::new(W, H);
    let (mut truth, mut r) = (vec![0.0; n], vec![0.0; n]);
    let mut first = None;
    let (mut sq, mut count, mut tracked, mut scored) = (0.0, 0, 0, 0);
    let (mut early_sq, mut early_count, mut early_tracked) = (0.0, 0, 0);
    for t in 0..frames {
        tr.params(t, &mut truth);
        radii(&m, &style, 42, t, &mut r);
        r.iter_mut().for_each(|r| *r *= scale);
        let (graph, map) = rendered.frame(&drawn, &truth, &r);
        let gathering = !calibrator.settled();
        let step = if size == Size::Calibrated {
            calibrator.observe(graph)
        } else {
            Step::Kept(1.0)
        };
        if let Step::Changed(s) = step {
            tracker.rescale(&m, s);
        }
        if gathering && calibrator.settled() {
            first = calibrator.scale();
        }
        if step == Step::Gathering {
            assert!(t < FIRST_FRAMES, "frame {t}: still gathering");
            continue;
        }
        let res = tracker.track_with_map(graph, Some(&map));
        let (sq, count) = if t < 30 {
            early_tracked += res.tracked as usize;
            (&mut early_sq, &mut early_count)
        } else {
            scored += 1;
            tracked += res.tracked as usize;
            (&mut sq, &mut count)
        };
        for (j, (a, b)) in m.joints.iter().zip(res.params.iter().zip(&truth)) {
            if j.kind == JointKind::Revolute {
                *sq += (a - b).powi(2);
                *count += 1;
            }
        }
        if size == Size::Calibrated
            && let Step::Changed(s) = calibrator.refine(&mut tracker, &m)
        {
            tracker.rescale(&m, s);
        }
    }
    Calibrated {
        first: first.unwrap_or(1.0),
        last: calibrator.scale().unwrap_or(1.0),
        rmse_deg: (sq / count as f64).sqrt(),
        tracked: tracked as f64 / scored as f64,
        early_rmse_deg: (early_sq / early_count.max(1) as f64).sqrt(),
        early_tracked: early_tracked as f64 / 30.0,
    }
}

/// The estimate from the first frames is within 2 % of the drawn scale,
/// and stays within 3 % while tracking. Seen failing with the pixel-chain
/// length of the curves in place of their polylines (up to 8 % long on
/// diagonals: arm2 at 0.6 estimated 0.622).
#[test]
fn the_scale_of_a_subject_is_estimated_from_its_first_skeletons() {
    for name in ["arm2", "arm3"] {
        for scale in [0.6, 0.8, 1.0, 1.25, 1.6] {
            let c = calibrated_run(name, scale, Size::Calibrated, 120);
            assert!(
                (c.first / scale - 1.0).abs() < 0.02,
                "{name} at {scale}: first estimate {:.3}",
                c.first
            );
            assert!(
                (c.last / scale - 1.0).abs() < 0.03,
                "{name} at {scale}: estimate {:.3} after 120 frames",
                c.last
            );
        }
    }
}

/// A body is not a chain: the stick figure's skeleton is 5 % shorter
/// than its links (the shoulders inside the torso, the junctions). Against
/// its own figure's skeleton (at the initial pose, on the frames that
/// show every limb apart) the first estimate is within 1 % at 0.7 to 1.3,
/// and so is the fit's refinement after it; a calibrated figure of the
/// nominal size tracks within 1.2× (and 0.2°) of one of known size. Seen
/// failing with the link lengths as the reference (first estimate 0.681
/// at 0.7).
#[test]
fn a_body_is_calibrated_against_its_own_figure() {
    for scale in [0.7, 1.0, 1.3] {
        let c = calibrated_run("stick-figure", scale, Size::Calibrated, 240);
        for (what, s) in [("first estimate", c.first), ("after 240 frames", c.last)] {
            assert!(
                (s / scale - 1.0).abs() < 0.01,
                "stick figure at {scale}: {what} {s:.3}"
            );
        }
    }
    let c = calibrated_run("stick-figure", 1.0, Size::Calibrated, 300);
    let known = calibrated_run("stick-figure", 1.0, Size::Known, 300);
    let what = format!(
        "stick figure: {:.2}° ({:.1} % tracked); size known {:.2}°",
        c.rmse_deg,
        100.0 * c.tracked,
        known.rmse_deg
    );
    assert!(c.rmse_deg <= 1.2 * known.rmse_deg + 0.2, "{what}");
    assert!(c.tracked >= 0.98, "{what}");
}

/// Tracked after calibration at 0.6 to 1.6 of the model's size, from
/// frame 30 on, within 1.1× (and 0.05°) of the joint RMSE of the same
/// run with the size known, 98 % of frames tracked; at 1.6, also within
/// 1.5× the RMSE at the nominal size. (At 0.6 the links are 0.6 as long
/// in pixels and the angles as much coarser: known, the size gives
/// 1.8× the nominal RMSE, so the nominal bound cannot hold there.) Seen
/// failing without [`Tracker::rescale`] (the fit keeps the nominal
/// links: 50-70°).
#[test]
fn a_calibrated_arm_tracks_as_well_as_one_of_known_size() {
    for name in ["arm2", "arm3"] {
        let nominal = calibrated_run(name, 1.0, Size::Nominal, 300);
        for scale in [0.6, 1.6] {
            let c = calibrated_run(name, scale, Size::Calibrated, 300);
            let known = calibrated_run(name, scale, Size::Known, 300);
            let what = format!(
                "{name} at {scale}: {:.2}° ({:.1} % tracked); size known {:.2}°, nominal {:.2}°",
                c.rmse_deg,
                100.0 * c.tracked,
                known.rmse_deg,
                nominal.rmse_deg
            );
            assert!(c.rmse_deg <= 1.1 * known.rmse_deg + 0.05, "{what}");
            assert!(c.tracked >= 0.98, "{what}");
            if scale >= 1.0 {
                assert!(c.rmse_deg <= 1.5 * nominal.rmse_deg, "{what}");
            }
        }
    }
}

/// While the first estimate gathers its frames, each frame is fitted at
/// the median of the frames so far: the first 30 frames of a subject at
/// 0.7 and 1.3 of the model's size are all tracked, within 1.5× (and
/// 0.3°) of the joint RMSE of the same frames with the size known
/// (0.12–0.89° against 0.12–0.91°). Seen failing with the first frames
/// not fitted, as before 2026-12-22 (arm2 at 0.7: 70 % of them tracked),
/// and with the provisional scale not applied to the tracker (the
/// provisional changes reported `Kept`: arm2 at 0.7, 24°).
#[test]
fn the_first_frames_are_tracked_at_a_provisional_scale() {
    for name in ["arm2", "arm3", "stick-figure"] {
        for scale in [0.7, 1.3] {
            let c = calibrated_run(name, scale, Size::Calibrated, 30);
            let known = calibrated_run(name, scale, Size::Known, 30);
            let what = format!(
                "{name} at {scale}: first 30 frames {:.2}° ({:.1} % tracked); size known {:.2}° ({:.1} %)",
                c.early_rmse_deg,
                100.0 * c.early_tracked,
                known.early_rmse_deg,
                100.0 * known.early_tracked
            );
            assert!(c.early_tracked >= known.early_tracked.min(1.0), "{what}");
            assert!(
                c.early_rmse_deg <= 1.5 * known.early_rmse_deg + 0.3,
                "{what}"
            );
        }
    }
}

/// The fit refines the scale: from a first estimate 3 % off either way
/// (what a ragged silhouette's skeleton gives: 2 % long over a
/// photograph), the estimate is within 0.5 % of the drawn size after 90
/// frames, and the frames from 30 on are tracked within 1.3× (and 0.1°)
/// of the same frames with the size known. Seen failing with the
/// parabola's step turned (`o[2] - o[0]`: arm2 from 0.97 to 0.931, 3 %
/// tracked), and without the refinement (arm2 stays at 0.97: 2.08°
/// against 0.15°).
#[test]
fn the_fit_refines_a_first_estimate_that_is_off() {
    for name in ["arm2", "arm3", "stick-figure"] {
        let known = calibrated_run(name, 1.0, Size::Known, 90);
        for start in [0.97, 1.03] {
            let c = calibrated_from(name, 1.0, Size::Calibrated, 90, Some(start));
            let what = format!(
                "{name} from {start}: estimate {:.4}, {:.2}° ({:.1} % tracked); size known {:.2}°",
                c.last,
                c.rmse_deg,
                100.0 * c.tracked,
                known.rmse_deg
            );
            assert!((c.last - 1.0).abs() < 0.005, "{what}");
            assert!(c.rmse_deg <= 1.3 * known.rmse_deg + 0.1, "{what}");
            assert!(c.tracked >= 0.98, "{what}");
        }
    }
}
