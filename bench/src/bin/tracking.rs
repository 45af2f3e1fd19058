//! The tracker on every model and every hard sequence, through the real
//! distance map, skeleton and graph: accuracy against the ground truth and
//! the tracker's compute time per frame, with and without its time budget.
//!
//! `tracking [--frames N] [--budget-us B] [--only SEQUENCE] [--model NAME] [--runs N] [--fps F]` prints one
//! markdown table (`--only gaps`: the sequences whose name has it): per
//! model, sequence and budget (none, and B, 3000 by default), the
//! joint-angle RMSE over the revolute joints, the worst joint, the share
//! of frames tracked, how many of those are more than 5° off (joint RMS:
//! confident wrong poses), the RMSE from the fifth frame after each gap (the
//! recovery), and the tracker's compute p50 / p99 / max. With a budget the
//! fit stops at the deadline as the tracker stage sets it (the budget less
//! a margin learned from the frames cut: `skelstream_tracker::budget`). With `--runs N`, each budgeted row
//! is run N times (timing decides where a search is cut, so they differ)
//! and shows the median and the range of each figure, the worst joint of
//! the worst run, and the compute percentiles over every run's frames;
//! the rows without a budget are deterministic and run once. The third
//! row of each sequence gives the tracker a search thread
//! (`skelstream_tracker::search_thread`, as the tracker stage does with a
//! budget) and paces the frames at `--fps F` (60 by default), so that the
//! thread searches while the next frames are awaited; its last column
//! counts the poses taken from it. Otherwise single thread; the frames
//! are rendered before the clock starts.

use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use skelstream_model::{JointKind, Model};
use skelstream_runtime::process;
use skelstream_source::Motion;
use skelstream_source::cleanup::Cleanup;
use skelstream_source::synthetic::{Style, Trajectory, radii};
use skelstream_tracker::budget::Margin;
use skelstream_tracker::rendered::Rendered;
use skelstream_tracker::search_thread::SearchThread;
use skelstream_tracker::track::{TrackConfig, Tracker};
use skelstream_tracker::{Config, Solver};

/// A frame reported tracked further than this from the truth (joint RMS,
/// degrees) is a confident wrong pose.
const WRONG_DEG: f64 = 5.0;

#[derive(Clone, Copy)]
enum Sequence {
    AsDrawn,
    Fast,
    Gaps {
        every: usize,
        skip: usize,
    },
    Dropped {
        p: f64,
    },
    /// The stick figure's limbs crossing on purpose
    /// (`Trajectory::crossing`: arms crossed, a clap, a step across).
    Crossing,
    /// As drawn, each outline pixel flipped with probability `p`
    /// (`[source] boundary_noise`: a ragged silhouette), and with `holes`
    /// its holes of up to that many pixels filled (`[source.cleanup]
    /// max_hole_area`).
    Ragged {
        p: f64,
        holes: u32,
    },
}

impl Sequence {
    fn name(self) -> String {
        match self {
            Sequence::AsDrawn => "as drawn".into(),
            Sequence::Fast => "3× speed".into(),
            Sequence::Gaps { every, skip } => format!("gaps {every}:{skip}"),
            Sequence::Dropped { p } => format!("{:.0} % dropped", p * 100.0),
            Sequence::Crossing => "crossing".into(),
            Sequence::Ragged { p, holes: 0 } => format!("ragged outline {:.0} %", p * 100.0),
            Sequence::Ragged { p, holes } => {
                format!(
                    "ragged outline {:.0} %, holes ≤ {holes} px filled",
                    p * 100.0
                )
            }
        }
    }

    /// How the figure moves.
    fn motion(self) -> Motion {
        match self {
            Sequence::Crossing => Motion::Crossing,
            _ => Motion::Sines,
        }
    }

    /// The trajectory's steps shown, `frames` of them.
    fn steps(self, frames: usize) -> Vec<usize> {
        match self {
            Sequence::AsDrawn | Sequence::Fast | Sequence::Crossing | Sequence::Ragged { .. } => {
                (0..frames).collect()
            }
            Sequence::Gaps { every, skip } => (0..frames).map(|k| k + skip * (k / every)).collect(),
            Sequence::Dropped { p } => {
                // A fixed LCG: the same frames dropped on every run.
                let mut state = 42u64;
                let mut out = Vec::with_capacity(frames);
                let mut t = 0;
                while out.len() < frames {
                    state = state
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    if (state >> 11) as f64 / (1u64 << 53) as f64 >= p {
                        out.push(t);
                    }
                    t += 1;
                }
                out
            }
        }
    }
}

struct Row {
    rmse: f64,
    worst: (String, f64),
    tracked: f64,
    /// Frames reported tracked whose joints are off by more than
    /// [`WRONG_DEG`] RMS: confident wrong poses.
    wrong: usize,
    recovery: Option<f64>,
    times_us: Vec<u64>,
    cut: usize,
    /// Poses taken from the search thread.
    taken: u64,
}

/// How a run is timed: no budget, frames back to back; the budget, the
/// frames paced at `fps` as a camera's are (an idle gap before a frame
/// slows its computation: bench/README.md); the same with the recovery
/// search on a second thread (which searches while the next frames are
/// awaited).
#[derive(Clone, Copy, PartialEq)]
enum Timing {
    Unbudgeted,
    Budget(Duration, f64),
    Threaded(Duration, f64),
}

fn run(model: &Model, seq: Sequence, frames: usize, timing: Timing) -> Row {
    let budget = match timing {
        Timing::Unbudgeted => None,
        Timing::Budget(b, _) | Timing::Threaded(b, _) => Some(b),
    };
    let n = model.dof();
    let style = match seq {
        Sequence::Fast => Style {
            period: Style::default().period / 3.0,
            ..Style::default()
        },
        Sequence::Ragged { p, .. } => Style {
            boundary_noise: p,
            ..Style::default()
        },
        _ => Style::default(),
    };
    let tr = Trajectory::of(seq.motion(), model, &style, 42).expect("a motion of the model");
    let new_tracker = || {
        Tracker::new(
            Solver::new(model.clone(), Config::default()),
            TrackConfig::default(),
        )
    };
    let mut tracker = new_tracker();
    let period = match timing {
        Timing::Unbudgeted => None,
        Timing::Budget(_, fps) => Some(Duration::from_secs_f64(1.0 / fps)),
        Timing::Threaded(_, fps) => {
            // As the tracker stage runs it: on the first CPU (the stages
            // are on the last), at idle priority.
            let search = SearchThread::spawn(new_tracker(), || {
                let _ = process::pin_to_cpu(0);
                let _ = process::set_idle_priority();
            })
            .expect("the search thread starts");
            tracker.set_search(Some(search));
            Some(Duration::from_secs_f64(1.0 / fps))
        }
    };
    let t0 = Instant::now();
    // The deadline as the tracker stage sets it: the budget less a margin
    // learned from the frames cut.
    let mut margin = budget.map(|b| Margin::new(b.as_nanos() as u64));
    let holes = match seq {
        Sequence::Ragged { holes, .. } => holes,
        _ => 0,
    };
    let mut rendered = Rendered::new(640, 480)
        .with_boundary_noise(style.boundary_noise, 42)
        .with_cleanup(Cleanup {
            max_hole_area: holes,
            ..Cleanup::default()
        });
    let (mut truth, mut r) = (vec![0.0; n], vec![0.0; n]);
    let mut sq = vec![0.0; n];
    let (mut tracked, mut cut, mut wrong) = (0, 0, 0);
    let (mut rec_sq, mut rec_n) = (0.0, 0usize);
    let mut times_us = Vec::with_capacity(frames);
    let revolute: Vec<bool> = model
        .joints
        .iter()
        .map(|j| j.kind == JointKind::Revolute)
        .collect();
    let revolute_n = revolute.iter().filter(|&&r| r).count();
    let steps = seq.steps(frames);
    for (k, &t) in steps.iter().enumerate() {
        // Frames skipped or dropped before this one: no motion across them.
        tracker.elapsed(k.checked_sub(1).map_or(1, |j| (t - steps[j]) as u32));
        tr.params(t, &mut truth);
        radii(model, &style, 42, t, &mut r);
        let (graph, map) = rendered.frame(model, &truth, &r);
        if let Some(p) = period {
            // The frame's arrival, as a camera would give it.
            let due = t0 + p * k as u32;
            std::thread::sleep(due.saturating_duration_since(Instant::now()));
        }
        let start = Instant::now();
        tracker.set_deadline(margin.map(|m| start + Duration::from_nanos(m.left_ns(0))));
        let res = tracker.track_with_map(graph, Some(&map));
        let took = start.elapsed();
        times_us.push(took.as_micros() as u64);
        if let (Some(m), Some(b)) = (margin.as_mut(), budget)
            && res.cut
        {
            m.cut(took.as_nanos() as i64 - b.as_nanos() as i64);
        }
        tracked += res.tracked as usize;
        cut += res.cut as usize;
        let mut frame_sq = 0.0;
        for (i, (a, b)) in res.params.iter().zip(&truth).enumerate() {
            sq[i] += (a - b).powi(2);
            if revolute[i] {
                frame_sq += (a - b).powi(2);
            }
        }
        if res.tracked && (frame_sq / revolute_n as f64).sqrt() > WRONG_DEG {
            wrong += 1;
        }
        if let Sequence::Gaps { every, .. } = seq
            && k >= every
            && k % every >= 5
        {
            rec_sq += frame_sq;
            rec_n += revolute.iter().filter(|&&r| r).count();
        }
    }
    let total: f64 = sq
        .iter()
        .zip(&revolute)
        .filter(|(_, r)| **r)
        .map(|(s, _)| s)
        .sum();
    let worst = sq
        .iter()
        .enumerate()
        .filter(|(i, _)| revolute[*i])
        .map(|(i, s)| (model.joints[i].name.clone(), (s / frames as f64).sqrt()))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap_or_default();
    times_us.sort_unstable();
    Row {
        rmse: (total / (frames * revolute_n) as f64).sqrt(),
        worst,
        tracked: tracked as f64 / frames as f64,
        wrong,
        recovery: (rec_n > 0).then(|| (rec_sq / rec_n as f64).sqrt()),
        times_us,
        cut,
        taken: tracker.search().map_or(0, |s| s.taken),
    }
}

/// One value, or over several runs the median and the range.
fn spread(mut values: Vec<f64>, fmt: impl Fn(f64) -> String) -> String {
    values.sort_by(f64::total_cmp);
    match values.len() {
        0 => String::new(),
        n if values[0] == values[n - 1] => fmt(values[0]),
        n => format!(
            "{} ({}–{})",
            fmt(values[n / 2]),
            fmt(values[0]),
            fmt(values[n - 1])
        ),
    }
}

fn main() -> Result<()> {
    let (mut frames, mut budget_us, mut only, mut runs) = (600usize, 3000u64, None::<String>, 1);
    let mut fps = 60u64;
    let mut model_only = None::<String>;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = |what: &str| -> Result<u64> {
            args.next()
                .with_context(|| format!("{what} needs a value"))?
                .parse()
                .with_context(|| format!("{what}: not a number"))
        };
        match a.as_str() {
            "--frames" => frames = value("--frames")? as usize,
            "--budget-us" => budget_us = value("--budget-us")?,
            "--only" => only = Some(args.next().context("--only needs a value")?),
            "--model" => model_only = Some(args.next().context("--model needs a value")?),
            "--runs" => runs = value("--runs")? as usize,
            "--fps" => fps = value("--fps")?,
            _ => bail!(
                "unknown argument `{a}` (expected --frames N, --budget-us B, --only SEQUENCE, --model NAME, --runs N, --fps F)"
            ),
        }
    }
    if frames == 0 || budget_us == 0 || runs == 0 || fps == 0 {
        bail!("--frames, --budget-us, --runs and --fps must be > 0");
    }
    // On the last CPU, as the stages are.
    let cpus = process::cpu_count();
    if cpus > 1 {
        process::pin_to_cpu(cpus - 1).context("pinning to the last CPU")?;
    }
    let sequences = [
        Sequence::AsDrawn,
        Sequence::Fast,
        Sequence::Gaps {
            every: 20,
            skip: 25,
        },
        Sequence::Dropped { p: 0.05 },
        Sequence::Crossing,
        Sequence::Ragged { p: 0.05, holes: 0 },
        Sequence::Ragged { p: 0.05, holes: 4 },
    ];
    println!(
        "{frames} frames per run, 640×480, rendered through the EDT, the skeleton and its graph; compute: the tracker's `track_with_map`, µs\n"
    );
    println!(
        "| model | sequence | budget | joint RMSE | worst joint | tracked | tracked but > {WRONG_DEG}° off | from the 5th frame after a gap | compute p50 / p99 / max | cut | poses from the search thread |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for name in Model::PRESET_NAMES {
        if model_only.as_ref().is_some_and(|m| m != name) {
            continue;
        }
        let model = Model::preset(name)?;
        for seq in sequences {
            // The choreography is the stick figure's.
            if Trajectory::of(seq.motion(), &model, &Style::default(), 42).is_err() {
                continue;
            }
            if only
                .as_ref()
                .is_some_and(|o| !seq.name().contains(o.as_str()))
            {
                continue;
            }
            let budget = Duration::from_micros(budget_us);
            for timing in [
                Timing::Unbudgeted,
                Timing::Budget(budget, fps as f64),
                Timing::Threaded(budget, fps as f64),
            ] {
                // Without a budget a run is deterministic: once is enough.
                let n = if timing == Timing::Unbudgeted {
                    1
                } else {
                    runs
                };
                let rows: Vec<Row> = (0..n).map(|_| run(&model, seq, frames, timing)).collect();
                let mut times: Vec<u64> = rows
                    .iter()
                    .flat_map(|r| r.times_us.iter().copied())
                    .collect();
                times.sort_unstable();
                let q = |p: f64| times[((times.len() - 1) as f64 * p) as usize];
                let worst = rows
                    .iter()
                    .map(|r| &r.worst)
                    .max_by(|a, b| a.1.total_cmp(&b.1))
                    .expect("at least one run");
                let recovery: Vec<f64> = rows.iter().filter_map(|r| r.recovery).collect();
                println!(
                    "| {name} | {} | {} | {} | {} {:.2}° | {} | {} | {} | {} / {} / {} | {} | {} |",
                    seq.name(),
                    match timing {
                        Timing::Unbudgeted => "none".into(),
                        Timing::Budget(b, fps) => format!("{} µs, {fps} fps", b.as_micros()),
                        Timing::Threaded(b, fps) =>
                            format!("{} µs, search thread, {fps} fps", b.as_micros()),
                    },
                    spread(rows.iter().map(|r| r.rmse).collect(), |v| format!(
                        "{v:.2}°"
                    )),
                    worst.0,
                    worst.1,
                    spread(
                        rows.iter().map(|r| 100.0 * r.tracked).collect(),
                        |v| format!("{v:.1} %")
                    ),
                    spread(rows.iter().map(|r| r.wrong as f64).collect(), |v| format!(
                        "{v:.0}"
                    )),
                    spread(recovery, |v| format!("{v:.2}°")),
                    q(0.5),
                    q(0.99),
                    times.last().unwrap(),
                    spread(rows.iter().map(|r| r.cut as f64).collect(), |v| format!(
                        "{v:.0}"
                    )),
                    match timing {
                        Timing::Threaded(..) => spread(
                            rows.iter().map(|r| r.taken as f64).collect(),
                            |v| format!("{v:.0}")
                        ),
                        _ => String::new(),
                    },
                );
            }
        }
    }
    Ok(())
}
