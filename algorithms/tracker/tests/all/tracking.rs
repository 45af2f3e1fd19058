//! Tracking a rendered sequence with known ground truth: the synthetic
//! source's frames through the EDT, the skeleton and its graph, into the
//! tracker.

use skelstream_model::JointKind;
use skelstream_model::Model;
use skelstream_model::kinematics::{Frame, Point, forward, point};
use skelstream_source::cleanup::Cleanup;
use skelstream_source::synthetic::{Style, Trajectory, clearance, radii};
use skelstream_tracker::ambiguity;
use skelstream_tracker::rendered::Rendered;
use skelstream_tracker::track::{Feature, FeatureKind, TrackConfig, Tracker};
use skelstream_tracker::{Config, Solver};

/// Limbs closer than this (in pixels, between their capsules) are taken
/// as touching: the silhouette may not show them apart.
const APART_PX: f64 = 2.0;

/// A tracker of `m` with the default solver and tracking settings.
fn default_tracker(m: &Model) -> Tracker {
    Tracker::new(
        Solver::new(m.clone(), Config::default()),
        TrackConfig::default(),
    )
}

/// The indices of `m`'s revolute joints.
fn revolute_joints(m: &Model) -> Vec<usize> {
    (0..m.dof())
        .filter(|&i| m.joints[i].kind == JointKind::Revolute)
        .collect()
}

/// One frame's RMSE of the joints `revolute` (degrees).
fn revolute_rmse(params: &[f64], truth: &[f64], revolute: &[usize]) -> f64 {
    let sq: f64 = revolute
        .iter()
        .map(|&i| (params[i] - truth[i]).powi(2))
        .sum();
    (sq / revolute.len() as f64).sqrt()
}

struct Run {
    /// Over the revolute joints: the joint-angle RMSE.
    rmse_deg: f64,
    /// The same over the frames whose limbs are apart (the synthetic
    /// source's `clearance` at least `APART_PX`), and their share.
    rmse_apart_deg: f64,
    apart: f64,
    /// Over the prismatic joints (the stick figure's root), in pixels.
    rmse_px: f64,
    /// Per joint, in the model's units.
    per_joint: Vec<f64>,
    median_px: f64,
    tracked: f64,
    recovered_after: Option<usize>,
    /// Per frame shown: the joint-angle RMSE over the revolute joints.
    per_frame_deg: Vec<f64>,
}

/// The revolute joint of `m` with the largest RMSE in `r`: its name and
/// RMSE.
fn worst_revolute<'m>(m: &'m Model, r: &Run) -> (&'m str, f64) {
    m.joints
        .iter()
        .zip(&r.per_joint)
        .filter(|(j, _)| j.kind == JointKind::Revolute)
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map(|(j, &e)| (j.name.as_str(), e))
        .unwrap()
}

fn run(model_name: &str, frames_n: usize, lose_at: Option<usize>, style: Style) -> Run {
    run_with_gaps(model_name, frames_n, lose_at, style, None)
}

fn run_with_gaps(
    model_name: &str,
    frames_n: usize,
    lose_at: Option<usize>,
    style: Style,
    gaps: Option<(usize, usize)>,
) -> Run {
    run_configured(
        model_name,
        frames_n,
        lose_at,
        style,
        gaps,
        TrackConfig::default(),
    )
}

/// `gaps: Some((every, skip))`: after every `every` frames, `skip` frames
/// of the sequence are never shown (a pipeline dropping frames, or a stage
/// restarting).
fn run_configured(
    model_name: &str,
    frames_n: usize,
    lose_at: Option<usize>,
    style: Style,
    gaps: Option<(usize, usize)>,
    config: TrackConfig,
) -> Run {
    let clean = Cleanup::default();
    run_cleaned(model_name, frames_n, lose_at, style, gaps, config, clean)
}

/// [`run_configured`], each silhouette cleaned by `cleanup` (as the source
/// does with `[source.cleanup]`) after its boundary noise.
fn run_cleaned(
    model_name: &str,
    frames_n: usize,
    lose_at: Option<usize>,
    style: Style,
    gaps: Option<(usize, usize)>,
    config: TrackConfig,
    cleanup: Cleanup,
) -> Run {
    let m = Model::preset(model_name).unwrap();
    let (w, h) = (640, 480);
    let n = m.dof();
    let tr = Trajectory::new(&m, &style, 42);
    let mut tracker = Tracker::new(Solver::new(m.clone(), Config::default()), config);
    let mut rendered = Rendered::new(w, h)
        .with_boundary_noise(style.boundary_noise, 42)
        .with_cleanup(cleanup);
    let (mut truth, mut r, mut fr) = (vec![0.0; n], vec![0.0; n], vec![Frame::default(); n]);
    let (mut sq, mut count, mut tracked) = (vec![0.0; n], 0usize, 0usize);
    let (mut sq_apart, mut count_apart) = (0.0, 0usize);
    let mut eff_err = Vec::new();
    let mut recovered_after = None;
    let mut per_frame_deg = Vec::with_capacity(frames_n);
    for k in 0..frames_n {
        let t = gaps.map_or(k, |(every, skip)| k + skip * (k / every));
        tr.params(t, &mut truth);
        radii(&m, &style, 42, t, &mut r);
        let (graph, map) = rendered.frame(&m, &truth, &r);
        if Some(k) == lose_at {
            // A forced loss: the tracker believes a wrong pose.
            let wrong: Vec<f64> = m
                .joints
                .iter()
                .map(|j| (j.initial + 70.0).clamp(j.limits.0, j.limits.1))
                .collect();
            tracker.reset(&wrong);
        }
        let skipped = gaps.map_or(
            0,
            |(every, skip)| if k > 0 && k % every == 0 { skip } else { 0 },
        );
        tracker.elapsed(skipped as u32 + 1);
        let res = tracker.track_with_map(graph, Some(&map)).clone();
        let within = |p: &[f64]| p.iter().zip(&truth).all(|(a, b)| (a - b).abs() < 2.0);
        if let Some(l) = lose_at
            && k >= l
            && recovered_after.is_none()
            && res.tracked
            && within(&res.params)
        {
            recovered_after = Some(k - l);
        }
        if res.tracked {
            tracked += 1;
        }
        let (sq_frame, revolute_n) = res
            .params
            .iter()
            .zip(&truth)
            .zip(&m.joints)
            .filter(|(_, j)| j.kind == JointKind::Revolute)
            .fold((0.0, 0usize), |(s, c), ((a, b), _)| {
                (s + (a - b).powi(2), c + 1)
            });
        per_frame_deg.push((sq_frame / revolute_n.max(1) as f64).sqrt());
        if lose_at.is_some_and(|l| k >= l && k < l + 5) {
            continue; // the recovery frames are not scored
        }
        for (i, (a, b)) in res.params.iter().zip(&truth).enumerate() {
            sq[i] += (a - b).powi(2);
        }
        count += 1;
        if clearance(&m, &truth, &r, &mut fr) >= APART_PX {
            for ((a, b), j) in res.params.iter().zip(&truth).zip(&m.joints) {
                if j.kind == JointKind::Revolute {
                    sq_apart += (a - b).powi(2);
                    count_apart += 1;
                }
            }
        }
        forward(&m, &truth, &mut fr);
        let truth_eff: Vec<_> = (0..m.effectors.len())
            .map(|e| point(&m, &fr, Point::Effector(e)).0)
            .collect();
        forward(&m, &res.params, &mut fr);
        for (e, te) in truth_eff.iter().enumerate() {
            eff_err.push((point(&m, &fr, Point::Effector(e)).0 - *te).length());
        }
    }
    eff_err.sort_by(f64::total_cmp);
    let revolute = m
        .joints
        .iter()
        .filter(|j| j.kind == JointKind::Revolute)
        .count();
    let rmse = |kind: JointKind| {
        let (s, k) = m
            .joints
            .iter()
            .zip(&sq)
            .filter(|(j, _)| j.kind == kind)
            .fold((0.0, 0), |(s, k), (_, q)| (s + q, k + 1));
        if k == 0 {
            0.0
        } else {
            (s / (k * count) as f64).sqrt()
        }
    };
    Run {
        rmse_deg: rmse(JointKind::Revolute),
        rmse_px: rmse(JointKind::Prismatic),
        rmse_apart_deg: (sq_apart / count_apart.max(1) as f64).sqrt(),
        apart: count_apart as f64 / (count * revolute).max(1) as f64,
        per_joint: sq.iter().map(|q| (q / count as f64).sqrt()).collect(),
        median_px: eff_err[eff_err.len() / 2],
        tracked: tracked as f64 / frames_n as f64,
        recovered_after,
        per_frame_deg,
    }
}

#[test]
fn tracks_rendered_arms_within_the_accuracy_bounds() {
    for name in ["arm2", "arm3"] {
        let r = run(name, 300, None, Style::default());
        println!(
            "{name}: joint RMSE {:.3}°, effector median {:.3} px, tracked {:.1} %",
            r.rmse_deg,
            r.median_px,
            100.0 * r.tracked
        );
        assert!(r.rmse_deg <= 1.0, "{name}: RMSE {}", r.rmse_deg);
        assert!(r.median_px <= 1.0, "{name}: median {}", r.median_px);
        assert!(r.tracked >= 0.99, "{name}: tracked {}", r.tracked);
    }
}

/// Frames missing from the sequence (20 shown, 25 skipped, over and over):
/// the motion between two frames is then large, and tracking must hold.
/// The motion prior carries fast motion: the stick figure at three times
/// the demo's speed (its trajectory's period a third as long), from the
/// pose the last motion predicts, tracks with at most 0.9× the joint RMSE
/// of the same run started from the last pose (0.66° against 0.78°; 0.8×
/// before the skeleton kept the ridges two pixels wide, when the fit from
/// the last pose lost more limbs), and no worse at its own speed. Seen
/// failing with the prediction's step taken with the wrong sign (8.64°
/// against 4.13°); without the step's cap of 5 per frame,
/// `tracks_across_gaps_in_the_sequence` fails instead (arm3 2.72°: a
/// 25-frame gap carried on whole).
#[test]
fn the_motion_prior_carries_fast_motion() {
    let fast = Style {
        period: Style::default().period / 3.0,
        ..Style::default()
    };
    // Measured alone: the ambiguity search also recovers the limbs a fit
    // from the last pose loses (0.71° against 0.86° with it).
    let alone = TrackConfig {
        ambiguity_search: false,
        ..TrackConfig::default()
    };
    let still = TrackConfig {
        velocity: 0.0,
        ..alone
    };
    let with = run_configured("stick-figure", 600, None, fast, None, alone);
    let without = run_configured("stick-figure", 600, None, fast, None, still);
    assert!(
        with.rmse_deg <= 0.9 * without.rmse_deg,
        "3x speed: {:.2}° with the prior, {:.2}° without",
        with.rmse_deg,
        without.rmse_deg
    );
    let with = run_configured("stick-figure", 600, None, Style::default(), None, alone);
    let without = run_configured("stick-figure", 600, None, Style::default(), None, still);
    assert!(
        with.rmse_deg <= without.rmse_deg * 1.02,
        "own speed: {:.2}° with the prior, {:.2}° without",
        with.rmse_deg,
        without.rmse_deg
    );
}

#[test]
fn tracks_across_gaps_in_the_sequence() {
    // (The stick figure: `recovers_within_five_frames_of_every_gap`.)
    for name in ["arm2", "arm3"] {
        let r = run_with_gaps(name, 200, None, Style::default(), Some((20, 25)));
        println!(
            "{name} with gaps: RMSE {:.3}°, tracked {:.1} %",
            r.rmse_deg,
            100.0 * r.tracked
        );
        assert!(r.rmse_deg <= 2.0, "{name}: RMSE {}", r.rmse_deg);
        assert!(r.tracked >= 0.95, "{name}: tracked {}", r.tracked);
    }
}

/// After a gap, a wrong pose can match the skeleton's ends and bends
/// within the loss threshold and be carried on; with the silhouette, such
/// a pose does not explain its outline (`lost_outline_px`, 3 px RMS), is
/// lost, and the next frame re-initialises. The stick figure, 20 frames
/// shown and 25 skipped, over and over, 600 frames: at most 0.8× the RMSE
/// of the same run without the rule (5.46° against 8.60°). What it gains
/// is the stretches where a wrong pose was carried on. Measured without the
/// ambiguity search, which corrects most such poses before the rule
/// sees them (0.72° either way with it).
#[test]
fn a_pose_that_does_not_explain_its_outline_is_lost() {
    let gaps = Some((20, 25));
    let alone = TrackConfig {
        ambiguity_search: false,
        ..TrackConfig::default()
    };
    let with = run_configured("stick-figure", 600, None, Style::default(), gaps, alone);
    let carried = TrackConfig {
        lost_outline_px: 1e9,
        ..alone
    };
    let without = run_configured("stick-figure", 600, None, Style::default(), gaps, carried);
    println!(
        "stick figure with gaps: {:.2}° ({:.1} % tracked) losing poses that do not explain the outline, {:.2}° ({:.1} %) carrying them",
        with.rmse_deg,
        100.0 * with.tracked,
        without.rmse_deg,
        100.0 * without.tracked
    );
    assert!(
        with.rmse_deg <= 0.8 * without.rmse_deg,
        "{:.2}° against {:.2}°",
        with.rmse_deg,
        without.rmse_deg
    );
}

/// Runs of 25 frames skipped after every 20 shown: from the fifth frame
/// after each gap on, the joint-angle RMSE over those frames is within 1°,
/// and no gap leaves a wrong pose (its frames from the fifth on within 2°,
/// its first frame within 6°: seen failing with a jump from the last pose
/// held to `JUMP_SHARE` across a gap, as in a continuous motion: the
/// stick figure's first frames after three gaps 17–34° off).
/// The stick figure's recovery is the ambiguity search's
/// ([`skelstream_tracker::ambiguity`]): after a gap, the fit from the last
/// pose can bend a limb the wrong way or send a shin to the other's foot,
/// and still fit the skeleton's ends and bends (without it, the stick
/// figure is at 6.45° over those frames, and its worst gap at 27.7°).
/// arm6 holds it (0.89°, worst gap 1.42°; 0.96° and 1.88° before it was
/// laid along its skeleton after a loss) since the skeleton keeps a
/// diagonal last link (3.36° and 11.4° with the ridge-end rule off).
#[test]
fn recovers_within_five_frames_of_every_gap() {
    let (every, skip) = (20, 25);
    for name in ["arm2", "arm3", "arm6", "stick-figure"] {
        let r = run_with_gaps(name, 400, None, Style::default(), Some((every, skip)));
        let (mut sq, mut count, mut worst_gap) = (0.0, 0usize, 0.0f64);
        for gap in r.per_frame_deg.chunks(every).skip(1) {
            let after = &gap[5.min(gap.len())..];
            let gap_sq: f64 = after.iter().map(|e| e * e).sum();
            sq += gap_sq;
            count += after.len();
            if !after.is_empty() {
                worst_gap = worst_gap.max((gap_sq / after.len() as f64).sqrt());
            }
        }
        let rmse = (sq / count as f64).sqrt();
        let first: Vec<String> = r
            .per_frame_deg
            .chunks(every)
            .skip(1)
            .map(|g| format!("{:.1}", g[0]))
            .collect();
        println!(
            "{name}: from the fifth frame after a gap {rmse:.2}°, worst gap {worst_gap:.2}°; first frames after the gaps: {}",
            first.join(" ")
        );
        assert!(rmse <= 1.0, "{name}: {rmse:.2}°");
        assert!(worst_gap <= 2.0, "{name}: a gap at {worst_gap:.2}°");
        // The first frame after a gap comes after no continuous motion:
        // the search's best candidate is kept, however far it jumps.
        let first_worst = r
            .per_frame_deg
            .chunks(every)
            .skip(1)
            .map(|g| g[0])
            .fold(0.0, f64::max);
        assert!(
            first_worst <= 6.0,
            "{name}: a first frame after a gap {first_worst:.1}° off"
        );
    }
}

#[test]
fn recovers_within_five_frames_after_a_forced_loss() {
    for name in ["arm2", "arm3", "stick-figure"] {
        let r = run(name, 200, Some(100), Style::default());
        println!("{name}: recovered after {:?} frames", r.recovered_after);
        assert!(
            r.recovered_after.is_some_and(|f| f <= 5),
            "{name}: {:?}",
            r.recovered_after
        );
    }
}

/// Features made straight from the true pose, as a skeleton would show
/// them: an end at every effector and at the base of a lone chain, a
/// junction where three or more limbs meet, a bend at every other pivot;
/// with 0.7 px of noise, and each end point missing one frame in ten. The
/// tracker holds the bounds on what is left.
#[test]
fn tracks_noisy_features_with_missing_end_points() {
    for name in ["arm2", "arm3", "stick-figure"] {
        let m = Model::preset(name).unwrap();
        let n = m.dof();
        let tr = Trajectory::new(&m, &Style::default(), 9);
        let mut tracker = Tracker::new(
            Solver::new(m.clone(), Config::default()),
            // Every feature here has the same noise, so every kind weighs
            // the same (the defaults weigh what a rendered skeleton shows:
            // its junctions sit off the pivots, its bends a little).
            TrackConfig {
                junction_weight: 1.0,
                bend_weight: 1.0,
                ..TrackConfig::default()
            },
        );
        let (mut truth, mut fr) = (vec![0.0; n], vec![Frame::default(); n]);
        let mut seed = 12345u64;
        let mut noise = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 1.4
        };
        // The pivots a skeleton shows, and as what: one per group of
        // revolute siblings.
        let revolute = |j: usize| m.joints[j].kind == JointKind::Revolute;
        let pivots: Vec<(usize, FeatureKind)> = (0..n)
            .filter(|&j| revolute(j))
            .filter(|&j| !(0..j).any(|k| revolute(k) && m.joints[k].parent == m.joints[j].parent))
            .map(|j| {
                let parent = m.joints[j].parent;
                let turning = (0..n)
                    .filter(|&k| revolute(k) && m.joints[k].parent == parent)
                    .count();
                let incoming = parent.is_some_and(|p| m.joints[p].link.length() > 0.0) as usize;
                let kind = match turning + incoming {
                    1 => FeatureKind::End,
                    2 => FeatureKind::Bend,
                    _ => FeatureKind::Junction,
                };
                (j, kind)
            })
            .collect();
        let (mut sq, mut count, mut tracked, mut eff) = (0.0, 0, 0, Vec::new());
        let frames_n = 400;
        for t in 0..frames_n {
            tr.params(t, &mut truth);
            forward(&m, &truth, &mut fr);
            let mut feats = Vec::new();
            let jitter = |p: glam::DVec2, noise: &mut dyn FnMut() -> f64| {
                p + glam::DVec2::new(noise(), noise())
            };
            let mut ends = 0;
            let mut end =
                |p: glam::DVec2, feats: &mut Vec<Feature>, noise: &mut dyn FnMut() -> f64| {
                    if t % 10 != (3 + 4 * ends) % 10 {
                        feats.push(Feature {
                            kind: FeatureKind::End,
                            position: jitter(p, noise),
                        });
                    }
                    ends += 1;
                };
            for e in 0..m.effectors.len() {
                end(point(&m, &fr, Point::Effector(e)).0, &mut feats, &mut noise);
            }
            for &(j, kind) in &pivots {
                let p = point(&m, &fr, Point::Joint(j)).0;
                if kind == FeatureKind::End {
                    end(p, &mut feats, &mut noise);
                } else {
                    feats.push(Feature {
                        kind,
                        position: jitter(p, &mut noise),
                    });
                }
            }
            let res = tracker.track_features(&feats, None).clone();
            tracked += res.tracked as usize;
            for ((a, b), j) in res.params.iter().zip(&truth).zip(&m.joints) {
                if j.kind == JointKind::Revolute {
                    sq += (a - b).powi(2);
                    count += 1;
                }
            }
            let mut f2 = fr.clone();
            forward(&m, &res.params, &mut f2);
            for e in 0..m.effectors.len() {
                eff.push(
                    (point(&m, &f2, Point::Effector(e)).0 - point(&m, &fr, Point::Effector(e)).0)
                        .length(),
                );
            }
        }
        eff.sort_by(f64::total_cmp);
        let rmse = (sq / count as f64).sqrt();
        println!(
            "{name} from noisy features: joint RMSE {rmse:.3}°, effector median {:.3} px, tracked {:.1} %",
            eff[eff.len() / 2],
            100.0 * tracked as f64 / frames_n as f64
        );
        assert!(
            rmse <= 1.0 && eff[eff.len() / 2] <= 1.0 && tracked as f64 >= 0.99 * frames_n as f64,
            "{name}"
        );
    }
}

/// The stick figure (12 joints: root slides, torso, head, two arms, two
/// legs) at the demo's settings, over 600 frames. Its limbs touch in about
/// 40 % of them: a forearm across the torso, the thighs closed together,
/// the shins crossing. The silhouette then does not show where the hidden
/// part is, so the accuracy bounds are held on the frames whose limbs are
/// apart (`clearance` ≥ 2 px); the tracker must hold through the others
/// (tracked, no swap, back on the truth once the limbs part), and the RMSE
/// over every frame is bounded too.
#[test]
fn tracks_the_rendered_stick_figure_within_the_accuracy_bounds() {
    let r = run("stick-figure", 600, None, Style::default());
    println!(
        "stick-figure: joint RMSE {:.3}° where the limbs are apart ({:.1} % of the frames), {:.3}° over all, root RMSE {:.3} px, effector median {:.3} px, tracked {:.1} %",
        r.rmse_apart_deg,
        100.0 * r.apart,
        r.rmse_deg,
        r.rmse_px,
        r.median_px,
        100.0 * r.tracked
    );
    let m = Model::preset("stick-figure").unwrap();
    for (j, e) in m.joints.iter().zip(&r.per_joint) {
        println!("  {:<15} {e:.3}", j.name);
    }
    assert!(
        r.apart > 0.4,
        "the sequence has frames to score: {}",
        r.apart
    );
    assert!(r.rmse_apart_deg <= 1.0, "RMSE {}", r.rmse_apart_deg);
    assert!(r.median_px <= 1.0, "median {}", r.median_px);
    assert!(r.tracked >= 0.99, "tracked {}", r.tracked);
    assert!(r.rmse_deg <= 1.5, "RMSE over all frames {}", r.rmse_deg);
    let (worst, e) = worst_revolute(&m, &r);
    assert!(e <= 4.0, "{worst}: RMSE {e}");
    assert!(r.rmse_px <= 1.0, "root RMSE {}", r.rmse_px);
}

/// A ragged silhouette, as a threshold or a background model gives with
/// no clean-up: the stick figure with each outline pixel flipped with
/// probability 2 % and 5 % (`[source] boundary_noise`), 600 frames, held
/// to the clean figure's bounds over all frames (RMSE 1.5°, no joint worse
/// than 4°, 99 % tracked). The noise pulls the skeleton's ends out to
/// bumps of the end caps; the skeleton's end retraction takes them back
/// (`prune_end_tolerance`; without it 1.44° and 3.02° in the demo, one
/// frame 36° off reported tracked). 10 % is printed, not asserted.
#[test]
fn tracks_a_ragged_stick_figure() {
    let m = Model::preset("stick-figure").unwrap();
    let clean = run("stick-figure", 600, None, Style::default()).rmse_deg;
    for p in [0.02, 0.05, 0.1] {
        let r = run(
            "stick-figure",
            600,
            None,
            Style {
                boundary_noise: p,
                ..Style::default()
            },
        );
        let (worst, e) = worst_revolute(&m, &r);
        let frames_off = r.per_frame_deg.iter().filter(|&&d| d > 5.0).count();
        println!(
            "stick-figure, boundary noise {p}: joint RMSE {:.3}° ({:.3}° where apart), worst {worst} {e:.3}°, root {:.3} px, tracked {:.1} %, {frames_off} frames more than 5° off",
            r.rmse_deg,
            r.rmse_apart_deg,
            r.rmse_px,
            100.0 * r.tracked
        );
        for (j, e) in m.joints.iter().zip(&r.per_joint) {
            println!("  {:<15} {e:.3}", j.name);
        }
        // The noise reaches the frames, and costs accuracy.
        assert!(
            r.rmse_deg > clean + 0.05,
            "noise {p}: {}°, clean {clean}°",
            r.rmse_deg
        );
        if p > 0.05 {
            continue;
        }
        assert!(
            r.rmse_deg <= 1.5,
            "noise {p}: RMSE over all frames {}",
            r.rmse_deg
        );
        assert!(e <= 4.0, "noise {p}: {worst}: RMSE {e}");
        assert!(r.tracked >= 0.99, "noise {p}: tracked {}", r.tracked);
    }
}

/// Every model with a ragged outline (5 % of its outline pixels flipped),
/// the silhouette's holes of up to 4 px filled (`[source.cleanup]
/// max_hole_area = 4`): within 1.6× its clean figure's joint RMSE, 99 %
/// tracked. The noise cuts 1-px holes beside the outline (an outline pixel
/// and its outer neighbour both flipped), each a loop of the skeleton,
/// which keeps the topology: an arm whose end holds a loop has no end, and
/// is lost (arm2 5.15°, arm6 12.3° without the clean-up in the demo).
#[test]
fn every_model_is_tracked_through_a_ragged_outline_with_its_pinholes_filled() {
    let holes = Cleanup {
        max_hole_area: 4,
        ..Cleanup::default()
    };
    let ragged = Style {
        boundary_noise: 0.05,
        ..Style::default()
    };
    for name in Model::PRESET_NAMES {
        let clean = run(name, 600, None, Style::default());
        let r = run_cleaned(name, 600, None, ragged, None, TrackConfig::default(), holes);
        println!(
            "{name}: boundary noise 5 %, holes <= 4 px filled: joint RMSE {:.3}° against {:.3}° clean, tracked {:.1} %",
            r.rmse_deg,
            clean.rmse_deg,
            100.0 * r.tracked
        );
        assert!(
            r.rmse_deg > clean.rmse_deg && r.rmse_deg <= 1.6 * clean.rmse_deg,
            "{name}: {}° ragged, {}° clean",
            r.rmse_deg,
            clean.rmse_deg
        );
        assert!(r.tracked >= 0.99, "{name}: tracked {}", r.tracked);
    }
}

/// The silhouette term (the outline read from the distance map) against
/// the skeleton alone, over every frame, contacts included: the stick
/// figure at its own speed and at three times it (0.87° and 0.75° against
/// 2.02° and 2.87°), and arm6, whose prismatic joint's slide the skeleton
/// shows only as a longer limb (3.4° against 30.4°: with the outline it
/// is tracked at all). Each at most 0.6× the skeleton's RMSE.
#[test]
fn the_silhouette_holds_the_limbs_the_skeleton_does_not_show() {
    let fast = Style {
        period: Style::default().period / 3.0,
        ..Style::default()
    };
    let alone = TrackConfig {
        silhouette_weight: 0.0,
        ..TrackConfig::default()
    };
    for (name, frames, style) in [
        ("stick-figure", 600, Style::default()),
        ("stick-figure", 600, fast),
        ("arm6", 600, Style::default()),
    ] {
        let with = run_configured(name, frames, None, style, None, TrackConfig::default());
        let without = run_configured(name, frames, None, style, None, alone);
        println!(
            "{name}, period {}: {:.3}° with the silhouette, {:.3}° on the skeleton alone",
            style.period, with.rmse_deg, without.rmse_deg
        );
        assert!(
            with.rmse_deg <= 0.6 * without.rmse_deg,
            "{name}, period {}: {:.3}° with the silhouette, {:.3}° without",
            style.period,
            with.rmse_deg,
            without.rmse_deg
        );
        assert!(with.tracked >= 0.99, "{name}: tracked {}", with.tracked);
    }
}

/// A search cut at its deadline before the axes are back on the
/// silhouette leaves its best pose so far: reported searching, not
/// tracked, with no confidence. After each of ten gaps of 25 frames, one
/// frame is tracked with a deadline already past (every solve makes one
/// iteration, so the search is cut at once: deterministic, not timed);
/// a pose further than 5° from the truth is reported searching (not
/// tracked, nor lost: the search goes on at the next frame).
#[test]
fn a_search_cut_at_its_deadline_reports_searching_not_a_wrong_pose() {
    let m = Model::preset("stick-figure").unwrap();
    let n = m.dof();
    let style = Style::default();
    let tr = Trajectory::new(&m, &style, 42);
    let mut tracker = default_tracker(&m);
    let mut rendered = Rendered::new(640, 480);
    let (mut truth, mut r) = (vec![0.0; n], vec![0.0; n]);
    let revolute = revolute_joints(&m);
    let (mut wrong, mut searching) = (Vec::new(), 0);
    let mut t = 0;
    for gap in 0..10 {
        // Twenty frames tracked without a deadline, then a gap.
        for k in 0..=20 {
            if k == 20 {
                t += 25;
                tracker.set_deadline(Some(std::time::Instant::now()));
            }
            tracker.elapsed(if k == 20 { 26 } else { 1 });
            tr.params(t, &mut truth);
            radii(&m, &style, 42, t, &mut r);
            let (graph, map) = rendered.frame(&m, &truth, &r);
            let res = tracker.track_with_map(graph, Some(&map));
            let err = revolute_rmse(&res.params, &truth, &revolute);
            if k == 20 && err > 5.0 {
                if res.searching {
                    assert!(!res.tracked && res.confidence == 0.0, "{res:?}");
                    searching += 1;
                } else {
                    wrong.push(format!(
                        "gap {gap}: {err:.1}° off, tracked {}, confidence {:.2}",
                        res.tracked, res.confidence
                    ));
                }
            }
            t += 1;
        }
        tracker.set_deadline(None);
    }
    println!("searching after {searching} of 10 gaps; off and not searching: {wrong:?}");
    assert!(
        wrong.is_empty(),
        "poses off and not reported searching: {wrong:?}"
    );
    assert!(searching > 0, "no pose was off after a gap");
}

/// The joint-angle RMSE from the fifth frame after each gap (25 frames
/// skipped after every 20), with a budget of `budget` solver iterations
/// per frame after the first gap (a deterministic budget: a time budget
/// depends on the machine), and the recovery search on an inline
/// `SearchThread` whose answer comes `search_delay` frames after each
/// hand-off, if any.
fn gaps_on_a_budget(name: &str, budget: usize, search_delay: Option<usize>) -> f64 {
    use skelstream_tracker::search_thread::SearchThread;
    let (every, skip, frames_n) = (20, 25, 400);
    let m = Model::preset(name).unwrap();
    let n = m.dof();
    let style = Style::default();
    let tr = Trajectory::new(&m, &style, 42);
    let new_tracker = || {
        Tracker::new(
            Solver::new(m.clone(), Config::default()),
            TrackConfig::default(),
        )
    };
    let mut tracker = new_tracker();
    tracker.set_search(search_delay.map(|d| SearchThread::inline(new_tracker(), d)));
    let mut rendered = Rendered::new(640, 480);
    let (mut truth, mut r) = (vec![0.0; n], vec![0.0; n]);
    let (mut sq, mut count) = (0.0, 0usize);
    for k in 0..frames_n {
        let t = k + skip * (k / every);
        tr.params(t, &mut truth);
        radii(&m, &style, 42, t, &mut r);
        let (graph, map) = rendered.frame(&m, &truth, &r);
        tracker.set_iteration_budget((k >= every).then_some(budget));
        tracker.elapsed(if k > 0 && k % every == 0 {
            skip as u32 + 1
        } else {
            1
        });
        let res = tracker.track_with_map(graph, Some(&map));
        if k >= every && k % every >= 5 {
            for (a, b) in res
                .params
                .iter()
                .zip(&truth)
                .zip(&m.joints)
                .filter(|(_, j)| j.kind == JointKind::Revolute)
                .map(|(p, _)| p)
            {
                sq += (a - b).powi(2);
                count += 1;
            }
        }
    }
    let taken = tracker.search().map_or(0, |s| s.taken);
    let rmse = (sq / count as f64).sqrt();
    println!(
        "{name}, {budget} iterations a frame, search answered {search_delay:?} frames late: {rmse:.2}° from the fifth frame after a gap, {taken} poses taken"
    );
    rmse
}

/// With 50 solver iterations a frame (enough for the frame-to-frame fits
/// between the gaps, not for the search after one), the tracker alone is
/// not back after the gaps; with the search run whole on
/// a search thread whose answer comes three frames after each hand-off
/// (a search of about 50 ms at 60 fps: the unbudgeted search's p99 on the
/// stick figure is 25-40 ms here), it is back within 1° of the truth from
/// the fifth frame after every gap. Seen failing with the search's pose
/// never taken (`take` returning false) and with it taken but the loss
/// state kept (`lost` left true).
///
/// arm6, a chain on its base, is laid along its skeleton after the loss
/// ([`skelstream_tracker::walk`]): one fit, inside the budget, with or
/// without the thread (0.91°). Seen failing without the walk (15.7° with
/// the thread, 49° without: its search after a gap needs frames of its
/// own) and with the walk but the limbs' widths from before the gap kept
/// (6.5° with the thread: the axes of the right pose read 1.6 px
/// shallower than them, and the walk's fit was mostly refused).
#[test]
fn a_search_thread_brings_a_budgeted_tracker_back_within_five_frames_of_every_gap() {
    let budget = 50;
    let alone = gaps_on_a_budget("stick-figure", budget, None);
    assert!(alone > 2.0, "the budget alone recovers: {alone:.2}°");
    for name in ["arm2", "arm3", "arm6", "stick-figure"] {
        let with = gaps_on_a_budget(name, budget, Some(3));
        assert!(with <= 1.0, "{name}: {with:.2}° with the search thread");
    }
    let walked = gaps_on_a_budget("arm6", budget, None);
    assert!(walked <= 1.0, "arm6: {walked:.2}° on the budget alone");
}

/// The stick figure's limbs crossed on purpose
/// (`Trajectory::crossing`, 600 frames: arms crossed over the torso, a
/// clap above the head, a step across with the shins crossed, then arms
/// crossed and legs together at once), through the real distance map,
/// skeleton and graph: the joint-angle RMSE over each phase of the
/// choreography, and over all frames.
fn crossing_run() -> (Vec<(&'static str, usize, f64)>, usize) {
    let m = Model::preset("stick-figure").unwrap();
    let n = m.dof();
    let style = Style::default();
    let tr = Trajectory::crossing(&m).unwrap();
    let mut tracker = default_tracker(&m);
    let mut rendered = Rendered::new(640, 480);
    let (mut truth, mut r) = (vec![0.0; n], vec![0.0; n]);
    let revolute = revolute_joints(&m);
    let mut per_joint = vec![0.0; n];
    let mut phases: Vec<(&'static str, usize, f64)> = Vec::new();
    let (mut sq, mut count, mut tracked) = (0.0, 0usize, 0usize);
    let frames = 600;
    for t in 0..frames {
        tr.params(t, &mut truth);
        radii(&m, &style, 42, t, &mut r);
        let (graph, map) = rendered.frame(&m, &truth, &r);
        let res = tracker.track_with_map(graph, Some(&map));
        tracked += res.tracked as usize;
        let frame_sq: f64 = revolute
            .iter()
            .map(|&i| (res.params[i] - truth[i]).powi(2))
            .sum();
        for &i in &revolute {
            per_joint[i] += (res.params[i] - truth[i]).powi(2);
        }
        sq += frame_sq;
        count += revolute.len();
        let phase = tr.phase(t).unwrap();
        match phases.iter_mut().find(|p| p.0 == phase) {
            Some(p) => {
                p.1 += 1;
                p.2 += frame_sq;
            }
            None => phases.push((phase, 1, frame_sq)),
        }
    }
    for p in &mut phases {
        p.2 = (p.2 / (p.1 * revolute.len()) as f64).sqrt();
    }
    let worst = revolute
        .iter()
        .map(|&i| (per_joint[i] / frames as f64).sqrt())
        .fold(0.0, f64::max);
    let rmse = (sq / count as f64).sqrt();
    println!(
        "crossing: {rmse:.2}° over all frames, worst joint {worst:.2}°, {tracked} of {frames} tracked; per phase: {phases:?}"
    );
    (phases, tracked)
}

/// Limbs crossed on purpose: the clap (the raised hands meeting above
/// the head, twice), the clap's arms apart and the step across (the
/// thighs together and the shins crossed) are tracked within 1.5° over
/// their frames, the arms crossed over the torso (alone, and with the
/// legs together) within 4°, every frame tracked. Seen failing without
/// the silhouette term (`silhouette_weight = 0`: the step across at
/// 26.5°), with a jump from the motion kept as soon as the silhouette
/// explains it better (`JUMP_SHARE` 1: the clap at 28°, its arms apart
/// 23°: the raised arms swapped, which the silhouette explains as well),
/// and without the silhouette holding the limbs the skeleton stops
/// showing (the arms crossed 74° and 50°: with both forearms folded over
/// the torso fewer than half the slots match, the fit was lost and the
/// recovery's search settled on a wrong pose).
#[test]
fn the_stick_figure_is_tracked_through_a_clap_and_a_step_across() {
    let (phases, tracked) = crossing_run();
    for (phase, bound) in [
        ("clap", 1.5),
        ("clap apart", 1.5),
        ("step across", 1.5),
        ("arms crossed", 4.0),
        ("arms crossed, legs together", 4.0),
        ("rest", 1.0),
    ] {
        let (_, frames, e) = phases
            .iter()
            .find(|p| p.0 == phase)
            .unwrap_or_else(|| panic!("the choreography has a {phase}"));
        assert!(*e <= bound, "{phase} ({frames} frames): {e:.2}°");
    }
    assert_eq!(tracked, 600, "frames tracked of 600");
}

/// A wrong identity taken over a contact is given back when the limbs
/// part. Carried on from the raised arms swapped at the clap
/// (`Tracker::start` at frame 240, the hands 13 px apart, as if it had
/// guessed wrong there), the tracker follows the swapped arms while the
/// silhouette explains them as well (more than 20° off over the hands'
/// meeting, frames 241–250), and is back within 1.5° of the truth at
/// every frame once the arms come down (from frame 262, the hands 97 px
/// apart, to the rest at frame 300). Seen failing without the ambiguity
/// search (`ambiguity_search = false`: 36–43° off until frame 269, back
/// at 270 by the suspect fit's refit from the initial pose) and with
/// `JUMP_SHARE` a quarter (the truth must then explain the silhouette
/// four times better than the swapped arms: 36–38° off until frame 265).
/// The silhouette first prefers the truth at frame 257 (the swapped
/// arms' cost 2.05 against 1.48), and the search takes it at 261, when
/// the swapped arms cost more than twice as much (3.79 against 1.74).
#[test]
fn a_wrong_identity_taken_over_a_contact_is_given_back_when_the_limbs_part() {
    let m = Model::preset("stick-figure").unwrap();
    let n = m.dof();
    let style = Style::default();
    let tr = Trajectory::crossing(&m).unwrap();
    let swap = ambiguity::Move::Swap {
        a: vec![4, 5],
        b: vec![6, 7],
    };
    assert!(ambiguity::moves(&m).contains(&swap), "the arms' swap");
    let mut tracker = default_tracker(&m);
    let mut rendered = Rendered::new(640, 480);
    let (mut truth, mut r, mut wrong) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut frames = vec![Frame::default(); n];
    let revolute = revolute_joints(&m);
    let mut errors = Vec::new();
    for t in 0..=300 {
        tr.params(t, &mut truth);
        radii(&m, &style, 42, t, &mut r);
        if t == 240 {
            assert!(ambiguity::apply(&m, &swap, &truth, &mut frames, &mut wrong));
            tracker.start(&wrong);
        }
        let (graph, map) = rendered.frame(&m, &truth, &r);
        let res = tracker.track_with_map(graph, Some(&map));
        errors.push(revolute_rmse(&res.params, &truth, &revolute));
    }
    println!("wrong identity from frame 240: {:.1?}", &errors[240..300]);
    let least_wrong = errors[241..=250]
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    assert!(
        least_wrong > 20.0,
        "the swapped arms were taken: {least_wrong:.1}° at least"
    );
    let worst_back = errors[262..=300].iter().copied().fold(0.0, f64::max);
    assert!(
        worst_back <= 1.5,
        "back on the truth once the arms come down: {worst_back:.2}° at worst"
    );
}
