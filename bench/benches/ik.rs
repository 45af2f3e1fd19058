//! IK solves: one effector on chains of 2 to 16 joints and up to four
//! effectors on trees of 20 joints, seeds within 10° of a pose that reaches
//! the targets (the tracking case: the previous frame's pose). Each
//! iteration of the bench is one solve, cycling through 64 problems.

use criterion::measurement::WallTime;
use criterion::{BenchmarkGroup, BenchmarkId, Criterion, criterion_group, criterion_main};
use skelstream_model::kinematics::{Frame, forward, point};
use skelstream_model::{Model, kinematics::Point};
use skelstream_tracker::{Config, Solution, Solver, SolverKind, Status, Target, chains};

fn problems(model: &Model) -> Vec<(Vec<Target>, Vec<f64>)> {
    let n = model.dof();
    let mut frames = vec![Frame::default(); n];
    (0..64)
        .map(|k| {
            let truth: Vec<f64> = (0..n)
                .map(|i| 40.0 * ((k * 7 + i * 3) as f64).sin())
                .collect();
            forward(model, &truth, &mut frames);
            let targets = (0..model.effectors.len())
                .map(|e| {
                    Target::at(
                        Point::Effector(e),
                        point(model, &frames, Point::Effector(e)).0,
                        1.0,
                    )
                })
                .collect();
            let seed = truth
                .iter()
                .enumerate()
                .map(|(i, v)| v + 9.5 * ((i * 5 + k) as f64).cos())
                .collect();
            (targets, seed)
        })
        .collect()
}

/// One solve per iteration, cycling through the model's 64 problems.
fn bench_solver(
    group: &mut BenchmarkGroup<'_, WallTime>,
    id: BenchmarkId,
    model: &Model,
    config: Config,
) {
    let probs = problems(model);
    let mut solver = Solver::new(model.clone(), config);
    let mut sol = Solution {
        params: Vec::new(),
        error: 0.0,
        iterations: 0,
        status: Status::MaxIterations,
    };
    let mut k = 0;
    group.bench_function(id, |b| {
        b.iter(|| {
            let (t, s) = &probs[k % probs.len()];
            k += 1;
            solver.solve(t, s, &mut sol);
        })
    });
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("ik");
    let cases: Vec<(String, Model)> = [2, 4, 8, 16]
        .into_iter()
        .map(|n| (format!("chain{n}-1eff"), chains::chain(n, 20.0)))
        .chain(
            [(2, 5), (4, 5)]
                .into_iter()
                .map(|(b, j)| (format!("tree{}-{b}eff", b * j), chains::tree(b, j, 20.0))),
        )
        .collect();
    for kind in [
        SolverKind::Pinv,
        SolverKind::Dls,
        SolverKind::Transpose,
        SolverKind::Ccd,
    ] {
        for (name, model) in &cases {
            if kind != SolverKind::Pinv && name.starts_with("chain2") {
                continue;
            }
            bench_solver(
                &mut group,
                BenchmarkId::new(kind.name(), name),
                model,
                Config {
                    kind,
                    ..Config::default()
                },
            );
        }
    }
    let arm2 = Model::preset("arm2").unwrap();
    let config = Config {
        kind: SolverKind::Analytic,
        ..Config::default()
    };
    bench_solver(
        &mut group,
        BenchmarkId::new("analytic", "arm2"),
        &arm2,
        config,
    );
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
