//! No heap allocation per solve, once the solver's buffers have grown:
//! counted by a global allocator wrapper (this test binary only).

use glam::DVec2;
use skelstream_model::kinematics::Point;
use skelstream_model::kinematics::{Frame, forward, point};
use skelstream_runtime::process::{CountingAlloc, allocations};
use skelstream_tracker::{Config, Solution, Solver, Status, Target, chains};

#[global_allocator]
static A: CountingAlloc = CountingAlloc;

#[test]
fn solves_allocate_nothing() {
    for (model, name) in [
        (chains::chain(16, 20.0), "chain16"),
        (chains::tree(4, 5, 20.0), "tree4x5"),
    ] {
        let n = model.dof();
        let mut frames = vec![Frame::default(); n];
        let mut solver = Solver::new(model.clone(), Config::default());
        let mut sol = Solution {
            params: Vec::with_capacity(n),
            error: 0.0,
            iterations: 0,
            status: Status::MaxIterations,
        };
        let problems: Vec<(Vec<Target>, Vec<f64>)> = (0..50)
            .map(|k| {
                let truth: Vec<f64> = (0..n)
                    .map(|i| 40.0 * ((k * 7 + i * 3) as f64).sin())
                    .collect();
                forward(&model, &truth, &mut frames);
                let targets: Vec<Target> = (0..model.effectors.len())
                    .map(|e| {
                        Target::at(
                            Point::Effector(e),
                            point(&model, &frames, Point::Effector(e)).0,
                            1.0,
                        )
                    })
                    .collect();
                let seed: Vec<f64> = truth
                    .iter()
                    .enumerate()
                    .map(|(i, v)| v + 9.0 * ((i + k) as f64).cos())
                    .collect();
                (targets, seed)
            })
            .collect();
        // Warm up: the buffers grow to their size once.
        for (t, s) in &problems {
            solver.solve(t, s, &mut sol);
        }
        let before = allocations() as usize;
        for (t, s) in &problems {
            solver.solve(t, s, &mut sol);
        }
        let after = allocations() as usize;
        assert_eq!(
            after - before,
            0,
            "{name}: {} allocations in {} solves",
            after - before,
            problems.len()
        );
        let _ = DVec2::ZERO;
    }
}
