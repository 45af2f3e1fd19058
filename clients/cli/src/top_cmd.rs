//! `skelstream top`: a live terminal view of a running pipeline, from its
//! `metrics` topic: per stage its rate, counters, compute and hop latency
//! and CPU use; the end-to-end latency.

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use skelstream_protocol::{STAGES, StageId, StageMetrics, Topic};
use skelstream_runtime::Ipc;
use skelstream_runtime::ipc::drain;
use skelstream_runtime::stage::{install_stop_handlers, stop_requested, wait};

use skelstream_launcher::Monitor;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    target: crate::PipelineArgs,
    /// Refresh period, ms.
    #[arg(long, default_value_t = 1000)]
    interval_ms: u64,
    /// Print one view once every stage has reported, then exit (for
    /// scripts); fails after --timeout seconds without a full view.
    #[arg(long)]
    once: bool,
    /// Give up after this many seconds without the pipeline's metrics.
    #[arg(long, default_value_t = 10)]
    timeout: u64,
}

fn ms(ns: u64) -> f64 {
    ns as f64 / 1e6
}

/// The view: one line per stage, then the end-to-end latency. `rates`
/// holds the per-stage frames per second and CPU % over the last period.
fn render(m: &Monitor, pipeline: &str, rates: &[(f64, f64); STAGES]) -> String {
    let mut o = format!("skelstream top: pipeline `{pipeline}`\n");
    o += &format!(
        "{:<9} {:>7} {:>3} {:>7} {:>9} {:>7} {:>6} {:>9} {:>9} {:>9} {:>9} {:>6}\n",
        "stage",
        "pid",
        "rst",
        "fps",
        "processed",
        "dropped",
        "errors",
        "comp p50",
        "comp p99",
        "hop p50",
        "hop p99",
        "cpu %"
    );
    for (s, rate) in StageId::STAGES.into_iter().zip(rates) {
        let Some(x) = m.latest(s) else {
            o += &format!("{s:<9} (no metrics yet)\n");
            continue;
        };
        let hop = |v: u64| match s.hop() {
            None => "-".to_string(),
            Some(_) => format!("{:.3}", ms(v)),
        };
        o += &format!(
            "{:<9} {:>7} {:>3} {:>7.1} {:>9} {:>7} {:>6} {:>9.3} {:>9.3} {:>9} {:>9} {:>6.1}\n",
            s.name(),
            x.pid,
            x.restarts,
            rate.0,
            x.processed,
            x.dropped,
            x.errors,
            ms(x.compute.p50),
            ms(x.compute.p99),
            hop(x.hop.p50),
            hop(x.hop.p99),
            rate.1,
        );
    }
    let t = m.latest(StageId::Tracker).unwrap_or_default().end_to_end;
    o += &format!(
        "end to end (capture to pose), ms: p50 {:.3}  p90 {:.3}  p99 {:.3}  p99.9 {:.3}  max {:.3}  ({} poses)\n",
        ms(t.p50),
        ms(t.p90),
        ms(t.p99),
        ms(t.p999),
        ms(t.max),
        t.count
    );
    let hops: Vec<_> = StageId::STAGES.iter().filter_map(|s| s.hop()).collect();
    o += &format!("latency in ms; hops: {}\n", hops.join(", "));
    o
}

pub fn run(args: Args) -> Result<()> {
    use crate::AfterStart;
    top(args).after_start()
}

fn top(args: Args) -> Result<()> {
    install_stop_handlers();
    let ipc = Ipc::new(
        &args.target.pipeline,
        &format!("top{}", std::process::id()),
        &args.target.ipc_prefix,
    )?;
    let result = watch(&ipc, &args);
    // The last node of a private prefix removes its node counter.
    if args.target.ipc_prefix != skelstream_runtime::ipc::DEFAULT_PREFIX {
        let _ = skelstream_runtime::ipc::remove_counter_if_unused(
            &args.target.ipc_prefix,
            Some(&ipc.node),
        );
    }
    result
}

fn watch(ipc: &Ipc, args: &Args) -> Result<()> {
    let metrics = ipc.subscriber(&ipc.metrics()?)?;
    let listener = ipc.listener(Topic::Metrics)?;
    let mut monitor = Monitor::new(Vec::new());
    let mut previous: [Option<StageMetrics>; STAGES] = [None; STAGES];
    let mut rates = [(0.0, 0.0); STAGES];
    let start = Instant::now();
    let mut last = Instant::now();
    let tty = std::io::stdout().is_terminal();
    while !stop_requested() {
        if wait(
            &[&listener],
            Duration::from_millis(args.interval_ms.min(200)),
        ) != 0
        {
            drain(&listener);
        }
        while let Ok(Some(m)) = metrics.receive() {
            monitor.on_metrics(&m);
        }
        let complete = StageId::STAGES.iter().all(|&s| monitor.latest(s).is_some());
        if args.once {
            if complete {
                print!("{}", render(&monitor, &args.target.pipeline, &rates));
                return Ok(());
            }
            if start.elapsed() > Duration::from_secs(args.timeout) {
                bail!(
                    "pipeline `{}` (prefix {}): not every stage reported within {} s",
                    args.target.pipeline,
                    args.target.ipc_prefix,
                    args.timeout
                );
            }
            continue;
        }
        if last.elapsed() >= Duration::from_millis(args.interval_ms) {
            for s in 0..STAGES {
                let latest = monitor.latest(StageId::STAGES[s]);
                if let (Some(now), Some(before)) = (latest, previous[s]) {
                    let wall = now.wall_ns.saturating_sub(before.wall_ns) as f64;
                    if now.pid == before.pid && wall > 0.0 {
                        rates[s] = (
                            (now.processed - before.processed) as f64 * 1e9 / wall,
                            100.0 * now.cpu_ns.saturating_sub(before.cpu_ns) as f64 / wall,
                        );
                    }
                }
                previous[s] = latest;
            }
            let view = render(&monitor, &args.target.pipeline, &rates);
            let mut out = std::io::stdout().lock();
            if tty {
                // Home and clear, then the view.
                let _ = write!(out, "\x1b[H\x1b[2J{view}");
            } else {
                let _ = writeln!(out, "{view}");
            }
            let _ = out.flush();
            last = Instant::now();
        }
    }
    Ok(())
}
