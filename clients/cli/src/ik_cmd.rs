//! `skelstream ik`: inverse kinematics over JSON Lines, one solve a line.

use std::collections::BTreeMap;
use std::io::{BufRead, Write};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use glam::DVec2;
use serde::Deserialize;
use skelstream_model::kinematics::{Frame, forward, point};
use skelstream_model::{Model, kinematics::Point};
use skelstream_tracker::{Config, Solution, Solver, SolverKind, Status, Target};

#[derive(clap::Args)]
pub struct Args {
    /// The model: a TOML file, or a preset name (arm2, arm3, arm6, stick-figure).
    #[arg(long, value_name = "MODEL.toml")]
    model: String,
    /// The inverse-kinematics solver.
    #[arg(long, value_enum, default_value_t)]
    solver: SolverKind,
    /// Converged when every target is within PX pixels.
    #[arg(
        long,
        value_name = "PX",
        default_value_t = 0.1,
        allow_negative_numbers = true
    )]
    eps: f64,
    /// Iterations per attempt.
    #[arg(long, value_name = "K", default_value_t = 200)]
    max_iterations: usize,
}

/// One input line.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Request {
    /// Effector or joint name -> [x, y]; a joint's target is its pivot.
    targets: BTreeMap<String, [f64; 2]>,
    seed: Option<Vec<f64>>,
    /// Optional weight per target name (default 1).
    #[serde(default)]
    weights: BTreeMap<String, f64>,
}

pub fn load_model(spec: &str) -> Result<Model> {
    Ok(Model::load(spec)?)
}

pub fn run(args: Args) -> Result<()> {
    let kind = args.solver;
    if !(args.eps.is_finite() && args.eps > 0.0) {
        bail!("invalid --eps {}: must be finite and > 0", args.eps);
    }
    if args.max_iterations == 0 {
        bail!("--max-iterations must be at least 1");
    }
    let model = load_model(&args.model)?;
    let config = Config {
        kind,
        eps: args.eps,
        max_iterations: args.max_iterations,
        ..Config::default()
    };
    let mut solver = Solver::new(model.clone(), config);
    let mut frames = vec![Frame::default(); model.dof()];
    let mut solution = Solution {
        params: Vec::new(),
        error: 0.0,
        iterations: 0,
        status: Status::MaxIterations,
    };
    let stdin = std::io::stdin();
    let mut out = std::io::stdout().lock();
    let mut targets = Vec::new();
    for (n, line) in stdin.lock().lines().enumerate() {
        let line = line.context("reading standard input")?;
        if line.trim().is_empty() {
            continue;
        }
        let reply = match parse(&model, &line, &mut targets) {
            Err(e) => serde_json::json!({ "error_message": format!("line {}: {e:#}", n + 1) }),
            Ok(seed) => {
                let t = Instant::now();
                solver.solve(&targets, &seed, &mut solution);
                let micros = t.elapsed().as_secs_f64() * 1e6;
                forward(&model, &solution.params, &mut frames);
                let effectors: serde_json::Map<String, serde_json::Value> =
                    (0..model.effectors.len())
                        .map(|e| {
                            let p = point(&model, &frames, Point::Effector(e)).0;
                            (
                                model.effectors[e].name.clone(),
                                serde_json::json!([p.x, p.y]),
                            )
                        })
                        .collect();
                serde_json::json!({
                    "params": solution.params,
                    "effectors": effectors,
                    "error": solution.error,
                    "iterations": solution.iterations,
                    "status": solution.status.name(),
                    "micros": micros,
                })
            }
        };
        writeln!(out, "{reply}").context("writing standard output")?;
        out.flush().context("writing standard output")?;
    }
    Ok(())
}

/// Parses one request into `targets`; returns the seed.
fn parse(model: &Model, line: &str, targets: &mut Vec<Target>) -> Result<Vec<f64>> {
    let req: Request = serde_json::from_str(line).context("invalid JSON request")?;
    targets.clear();
    for (name, [x, y]) in &req.targets {
        if !(x.is_finite() && y.is_finite()) {
            bail!("target `{name}` is not finite");
        }
        let p = if let Some(e) = model.effectors.iter().position(|e| &e.name == name) {
            Point::Effector(e)
        } else if let Some(j) = model.joints.iter().position(|j| &j.name == name) {
            Point::Joint(j)
        } else {
            bail!("unknown effector or joint `{name}`");
        };
        let weight = req.weights.get(name).copied().unwrap_or(1.0);
        if !(weight.is_finite() && weight >= 0.0) {
            bail!("weight of `{name}` must be finite and >= 0");
        }
        targets.push(Target::at(p, DVec2::new(*x, *y), weight));
    }
    if let Some(name) = req.weights.keys().find(|k| !req.targets.contains_key(*k)) {
        bail!("weight for `{name}`, which has no target");
    }
    match req.seed {
        None => Ok(model.initial()),
        Some(seed) => {
            if seed.len() != model.dof() {
                bail!(
                    "seed has {} values, the model has {} joints",
                    seed.len(),
                    model.dof()
                );
            }
            if seed.iter().any(|v| !v.is_finite()) {
                bail!("seed is not finite");
            }
            Ok(seed)
        }
    }
}
