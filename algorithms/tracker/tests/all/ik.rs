//! Inverse kinematics: solve rates on random reachable poses, limits, the
//! closed forms against the iterative solver, singular and unreachable
//! targets.

use glam::{DMat3, DVec2};
use skelstream_model::JointKind;
use skelstream_model::{Model, kinematics::Point};
use skelstream_tracker::{Config, Solution, Solver, SolverKind, Status, Target};

/// Forward kinematics written independently, as the lecture's product of
/// homogeneous matrices: base · R(θ1) T1 · R(θ2) T2 · ... · offset.
fn fk_matrices(m: &Model, q: &[f64]) -> Vec<DMat3> {
    let base = DMat3::from_translation(m.base_position) * DMat3::from_angle(m.base_angle);
    let mut frames: Vec<DMat3> = Vec::new();
    for (i, j) in m.joints.iter().enumerate() {
        let parent = j.parent.map_or(base, |p| frames[p]);
        let motion = match j.kind {
            JointKind::Revolute => DMat3::from_angle(q[i].to_radians()),
            JointKind::Prismatic => DMat3::from_translation(j.axis * q[i]),
        };
        frames.push(parent * motion * DMat3::from_translation(j.link));
    }
    frames
}

fn effector(m: &Model, q: &[f64], e: usize) -> DVec2 {
    fk_matrices(m, q)[m.effectors[e].joint].transform_point2(m.effectors[e].offset)
}

struct Rng(u64);
impl Rng {
    fn f(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn random_pose(m: &Model, rng: &mut Rng) -> Vec<f64> {
    m.joints
        .iter()
        .map(|j| {
            let (lo, hi) = (j.limits.0.max(-180.0), j.limits.1.min(180.0));
            let (lo, hi) = if j.kind == JointKind::Prismatic {
                (
                    j.limits.0.max(j.initial - 60.0),
                    j.limits.1.min(j.initial + 60.0),
                )
            } else {
                (lo, hi)
            };
            lo + rng.f() * (hi - lo)
        })
        .collect()
}

fn targets_for(m: &Model, q: &[f64]) -> Vec<Target> {
    (0..m.effectors.len())
        .map(|e| Target::at(Point::Effector(e), effector(m, q, e), 1.0))
        .collect()
}

fn check(m: &Model, sol: &Solution, targets: &[Target], eps: f64) -> bool {
    assert!(
        sol.params.iter().all(|v| v.is_finite()),
        "NaN left the solver"
    );
    for (v, j) in sol.params.iter().zip(&m.joints) {
        assert!(
            *v >= j.limits.0 - 1e-9 && *v <= j.limits.1 + 1e-9,
            "{} = {v} outside {:?}",
            j.name,
            j.limits
        );
    }
    let ok = targets.iter().all(|t| match t.point {
        Point::Effector(e) => (effector(m, &sol.params, e) - t.position).length() < eps + 1e-9,
        Point::Joint(_) | Point::Along { .. } => true,
    });
    assert_eq!(
        ok,
        sol.status == Status::Converged,
        "status {:?} vs independent FK, error {}",
        sol.status,
        sol.error
    );
    ok
}

#[test]
fn solve_rates_on_random_reachable_poses() {
    let mut rng = Rng(0x1234_5678);
    for name in ["arm2", "arm3", "arm6", "stick-figure"] {
        let m = Model::preset(name).unwrap();
        let mut solver = Solver::new(m.clone(), Config::default());
        let mut sol = empty_solution();
        let trials = 400;
        let (mut nominal, mut near) = (0, 0);
        for _ in 0..trials {
            let truth = random_pose(&m, &mut rng);
            let targets = targets_for(&m, &truth);
            solver.solve(&targets, &m.initial(), &mut sol);
            nominal += check(&m, &sol, &targets, solver.config.eps) as usize;
            let seed: Vec<f64> = truth.iter().map(|v| v + (rng.f() - 0.5) * 20.0).collect();
            solver.solve(&targets, &seed, &mut sol);
            near += check(&m, &sol, &targets, solver.config.eps) as usize;
        }
        let (rn, rs) = (nominal as f64 / trials as f64, near as f64 / trials as f64);
        println!(
            "{name}: solved {:.2} % from the nominal seed, {:.2} % from a seed within 10°",
            100.0 * rn,
            100.0 * rs
        );
        assert!(rn >= 0.995, "{name}: {rn}");
        assert!(rs >= 0.999, "{name}: {rs}");
    }
}

#[test]
fn other_solvers_reach_easy_targets() {
    let mut rng = Rng(77);
    for kind in [SolverKind::Dls, SolverKind::Transpose, SolverKind::Ccd] {
        for name in ["arm2", "arm3"] {
            let m = Model::preset(name).unwrap();
            let config = Config {
                kind,
                eps: if kind == SolverKind::Dls { 0.5 } else { 0.1 },
                max_iterations: 2000,
                ..Config::default()
            };
            let mut solver = Solver::new(m.clone(), config);
            let mut sol = empty_solution();
            let mut ok = 0;
            for _ in 0..100 {
                let truth = random_pose(&m, &mut rng);
                let targets = targets_for(&m, &truth);
                let seed: Vec<f64> = truth.iter().map(|v| v + (rng.f() - 0.5) * 20.0).collect();
                solver.solve(&targets, &seed, &mut sol);
                ok += check(&m, &sol, &targets, config.eps) as usize;
            }
            println!("{} on {name}: {ok} of 100", kind.name());
            assert!(ok >= 95, "{} on {name}: {ok}", kind.name());
        }
    }
}

#[test]
fn closed_forms_equal_the_iterative_solution_on_the_same_branch() {
    let mut rng = Rng(5);
    for name in ["arm2", "arm3"] {
        let m = Model::preset(name).unwrap();
        let mut analytic = Solver::new(
            m.clone(),
            Config {
                kind: SolverKind::Analytic,
                ..Config::default()
            },
        );
        let mut pinv = Solver::new(
            m.clone(),
            Config {
                eps: 1e-6,
                max_iterations: 2000,
                ..Config::default()
            },
        );
        let mut a = empty_solution();
        let mut p = a.clone();
        for _ in 0..100 {
            let truth = random_pose(&m, &mut rng);
            let targets = targets_for(&m, &truth);
            let seed: Vec<f64> = truth.iter().map(|v| v + (rng.f() - 0.5) * 10.0).collect();
            analytic.solve(&targets, &seed, &mut a);
            assert_eq!(a.status, Status::Converged, "{name}: {a:?}");
            check(&m, &a, &targets, analytic.config.eps);
            // The iterative solution, and the closed form on its branch (the
            // branch nearest to it): the same pose.
            pinv.solve(&targets, &seed, &mut p);
            assert_eq!(p.status, Status::Converged);
            analytic.solve(&targets, &p.params.clone(), &mut a);
            for (x, y) in a.params.iter().zip(&p.params) {
                assert!(
                    (x - y).abs() < 1e-3,
                    "{name}: {:?} vs {:?}",
                    a.params,
                    p.params
                );
            }
            if name == "arm2" && truth[1].abs() > 15.0 {
                // Two rotations, elbow well bent: the branch nearest the
                // seed is the true one.
                analytic.solve(&targets, &seed, &mut a);
                for (x, y) in a.params.iter().zip(&truth) {
                    assert!((x - y).abs() < 1e-6, "{:?} vs truth {truth:?}", a.params);
                }
            }
        }
    }
}

#[test]
fn singular_and_unreachable_targets() {
    let m = Model::preset("arm2").unwrap();
    let base = m.base_position;
    for kind in SolverKind::ALL {
        let mut solver = Solver::new(
            m.clone(),
            Config {
                kind,
                ..Config::default()
            },
        );
        let mut sol = empty_solution();
        // Beyond reach (180 px of arm, target at 300): stretched toward it.
        let far = [Target::at(
            Point::Effector(0),
            base + DVec2::new(0.0, 300.0),
            1.0,
        )];
        solver.solve(&far, &[0.0, 0.0], &mut sol);
        assert!(sol.params.iter().all(|v| v.is_finite()));
        if kind != SolverKind::Transpose {
            assert!(
                sol.error < 120.0 + 1.0,
                "{}: error {}",
                kind.name(),
                sol.error
            );
        }
        assert_ne!(sol.status, Status::Converged);
        // Stretched seed exactly along the target line: the Jacobian has rank one.
        let line = [Target::at(
            Point::Effector(0),
            base + DVec2::new(250.0, 0.0),
            1.0,
        )];
        solver.solve(&line, &[0.0, 0.0], &mut sol);
        assert!(sol.params.iter().all(|v| v.is_finite()), "{}", kind.name());
        assert!(
            matches!(
                sol.status,
                Status::Unreachable | Status::Singular | Status::MaxIterations
            ),
            "{}: {:?}",
            kind.name(),
            sol.status
        );
        assert!(
            (sol.error - 70.0).abs() < 1.0,
            "{}: {}",
            kind.name(),
            sol.error
        );
        // Inside the inner radius (|100 − 80| = 20): folded as far as the limits let it.
        let near = [Target::at(
            Point::Effector(0),
            base + DVec2::new(5.0, 0.0),
            1.0,
        )];
        solver.solve(&near, &[0.0, 60.0], &mut sol);
        assert!(sol.params.iter().all(|v| v.is_finite()));
        assert_ne!(sol.status, Status::Converged);
    }
}

#[test]
fn several_effectors_and_joint_targets_with_weights() {
    let m = Model::preset("stick-figure").unwrap();
    let mut solver = Solver::new(m.clone(), Config::default());
    let mut rng = Rng(11);
    let truth = random_pose(&m, &mut rng);
    let mut targets = targets_for(&m, &truth);
    // The left knee's pivot, as the skeleton's bend of the leg would give it.
    let knee = m.joints.iter().position(|j| j.name == "left_knee").unwrap();
    let pivot =
        fk_matrices(&m, &truth)[m.joints[knee].parent.unwrap()].transform_point2(DVec2::ZERO);
    targets.push(Target::at(Point::Joint(knee), pivot, 0.5));
    // An effector without a target drops out: remove the head.
    targets.remove(0);
    let mut sol = empty_solution();
    solver.solve(&targets, &m.initial(), &mut sol);
    assert_eq!(sol.status, Status::Converged, "{sol:?}");
    check(&m, &sol, &targets, solver.config.eps);
}

/// A line target holds its point on the line through `position` across
/// `normal` and leaves it free along it: every solver puts the hand on the
/// line, and the pinv solution moves the hand along the line no more than
/// the step toward it needs (it does not snap to `position`).
#[test]
fn line_targets_put_the_point_on_the_line_and_leave_it_free_along_it() {
    let m = Model::preset("arm2").unwrap();
    let mut frames = vec![skelstream_model::kinematics::Frame::default(); m.dof()];
    let seed = m.initial();
    skelstream_model::kinematics::forward(&m, &seed, &mut frames);
    let start = skelstream_model::kinematics::point(&m, &frames, Point::Effector(0)).0;
    // The line y = start.y + 15, its anchor 40 px to the side.
    let target = Target {
        normal: DVec2::new(0.0, 1.0),
        ..Target::at(Point::Effector(0), start + DVec2::new(40.0, 15.0), 1.0)
    };
    for kind in [SolverKind::Pinv, SolverKind::Dls, SolverKind::Ccd] {
        let mut s = Solver::new(
            m.clone(),
            Config {
                kind,
                max_iterations: 2000,
                ..Config::default()
            },
        );
        let mut out = empty_solution();
        s.solve(&[target], &seed, &mut out);
        skelstream_model::kinematics::forward(&m, &out.params, &mut frames);
        let hand = skelstream_model::kinematics::point(&m, &frames, Point::Effector(0)).0;
        assert!(
            (hand.y - (start.y + 15.0)).abs() < 0.2,
            "{kind:?}: hand at {hand:?}, line at y = {}",
            start.y + 15.0
        );
        assert!(out.error < 0.2, "{kind:?}: error {}", out.error);
        if kind == SolverKind::Pinv {
            assert!(
                (hand.x - start.x).abs() < 20.0,
                "pinv slid along the line to {hand:?} from {start:?}"
            );
        }
    }
}

/// A solution buffer for the solvers to fill.
fn empty_solution() -> Solution {
    Solution {
        params: vec![],
        error: 0.0,
        iterations: 0,
        status: Status::MaxIterations,
    }
}

/// A deadline bounds the solve, not its answer's sanity: past it, every
/// solve makes one iteration (the best pose of that one) and says it was
/// cut; without one, the same solve runs to its end and is not cut; a
/// tracker given a past deadline flags its result `cut`, and the next
/// frame without a deadline is not.
/// A tracked result has a confidence; a lost tracker re-initialised past
/// its deadline is `searching` with none.
/// Seen failing with the deadline never checked ("a solve past its
/// deadline not flagged"), with the tracker not passing it to its
/// solver ("the tracker's result not cut"), with `searching` never set,
/// and with a re-initialisation that stops at the deadline before any
/// spread seed ("the search stalled on one pose").
#[test]
fn a_deadline_stops_the_solve_and_says_so() {
    let m = Model::preset("arm3").unwrap();
    let mut rng = Rng(11);
    let goal = random_pose(&m, &mut rng);
    let targets = targets_for(&m, &goal);
    let mut solver = Solver::new(m.clone(), Config::default());
    let mut out = Solution {
        params: Vec::new(),
        error: 0.0,
        iterations: 0,
        status: Status::MaxIterations,
    };
    let seed = m.initial();
    solver.solve(&targets, &seed, &mut out);
    let (free_iterations, free_error) = (out.iterations, out.error);
    assert!(!solver.cut());
    assert!(
        free_iterations > 1,
        "{free_iterations} iterations without a deadline"
    );
    solver.set_deadline(Some(std::time::Instant::now()));
    solver.solve(&targets, &seed, &mut out);
    assert!(solver.cut(), "a solve past its deadline not flagged");
    assert_eq!(
        out.iterations, 1,
        "1 iteration expected, {} made",
        out.iterations
    );
    assert!(out.error.is_finite() && out.error >= free_error);
    solver.set_deadline(None);
    assert!(!solver.cut(), "set_deadline clears the flag");

    use skelstream_tracker::track::{Feature, FeatureKind, TrackConfig, Tracker};
    // The goal's end points, and a feature at every pivot: an end at the
    // base of the chain, bends along it.
    let frames = fk_matrices(&m, &goal);
    let mut features: Vec<Feature> = (0..m.effectors.len())
        .map(|e| Feature {
            kind: FeatureKind::End,
            position: effector(&m, &goal, e),
        })
        .collect();
    for j in &m.joints {
        features.push(match j.parent {
            None => Feature {
                kind: FeatureKind::End,
                position: m.base_position,
            },
            Some(p) => Feature {
                kind: FeatureKind::Bend,
                position: frames[p].transform_point2(DVec2::ZERO),
            },
        });
    }
    let mut tracker = Tracker::new(
        Solver::new(m.clone(), Config::default()),
        TrackConfig::default(),
    );
    tracker.set_deadline(Some(std::time::Instant::now()));
    assert!(
        tracker.track_features(&features, None).cut,
        "the tracker's result not cut"
    );
    tracker.set_deadline(None);
    let r = tracker.track_features(&features, None);
    assert!(!r.cut && !r.searching);
    assert!(
        r.tracked && r.confidence > 0.5 && r.confidence <= 1.0,
        "{r:?}"
    );
    // Lost, then re-initialised past the deadline: still searching, not
    // a confident pose.
    let wrong: Vec<f64> = m
        .joints
        .iter()
        .map(|j| j.limits.1.min(j.initial + 120.0))
        .collect();
    tracker.reset(&wrong);
    tracker.set_deadline(Some(std::time::Instant::now()));
    let r = tracker.track_features(&features, None);
    assert!(r.tracked || (r.searching && r.confidence == 0.0), "{r:?}");
    assert!(
        !r.tracked,
        "a pose found in one iteration from a wrong seed: {r:?}"
    );
    // Every frame past its deadline still tries a new spread seed: the
    // search moves on (the poses it reports differ from frame to frame)
    // instead of solving from the failed last pose again and again.
    let mut seen: Vec<Vec<f64>> = Vec::new();
    for _ in 0..6 {
        tracker.set_deadline(Some(std::time::Instant::now()));
        let r = tracker.track_features(&features, None).clone();
        if r.tracked {
            break;
        }
        if !seen.iter().any(|p| p == &r.params) {
            seen.push(r.params);
        }
    }
    assert!(seen.len() > 1, "the search stalled on one pose: {seen:?}");
}
