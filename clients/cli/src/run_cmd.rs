//! `skelstream run`: resolves the pipeline config (file, then flags) and
//! runs it with the launcher (`skelstream-launcher`), then writes and
//! prints its report.

use std::path::PathBuf;

use anyhow::{Context, Result};
use skelstream_launcher::input::Sized;
use skelstream_runtime::config::PipelineConfig;
use skelstream_source::{Appearance, Motion, Silhouette, SourceKind};

#[derive(clap::Args, Default)]
pub struct Args {
    /// The pipeline config (TOML); flags override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The pipeline's name: the prefix of its service names.
    #[arg(long)]
    pipeline: Option<String>,
    /// Where frames come from.
    #[arg(long, value_enum)]
    source: Option<SourceKind>,
    /// The images source's directory or file pattern.
    #[arg(long)]
    path: Option<String>,
    /// How gray frames become silhouettes (`source.silhouette`): a fixed
    /// `threshold`, Otsu's, or the fixed camera's background model.
    #[arg(long, value_enum)]
    silhouette: Option<Silhouette>,
    /// How the synthetic source's frames look (`source.appearance`): the
    /// silhouette itself, or a camera's gray view of the figure over a
    /// background, segmented by --silhouette.
    #[arg(long, value_enum)]
    appearance: Option<Appearance>,
    /// How the synthetic figure moves (`source.motion`): the seed's sines,
    /// or (the stick figure) its limbs crossing on purpose: arms crossed,
    /// a clap, a step across.
    #[arg(long, value_enum)]
    motion: Option<Motion>,
    /// Publish each gray frame on the `camera` topic beside its silhouette
    /// (`source.publish_gray`), so that `record` and `viewer` draw over
    /// the real image.
    #[arg(long)]
    publish_gray: bool,
    /// The y4m input runs at its own rate (a camera, a stream, `ffmpeg
    /// -re`): the frames it queued while the pipeline started are skipped
    /// and counted (`source.live`, `frames.skipped_at_start`).
    #[arg(long)]
    live: bool,
    /// The model: a preset (arm2, arm3, arm6, stick-figure) or a TOML file.
    #[arg(long)]
    model: Option<String>,
    /// Frame width in pixels. y4m and images sources take it from their
    /// input (the stream's header, the first image) unless this is given.
    #[arg(long)]
    width: Option<u32>,
    /// Frame height in pixels (as --width).
    #[arg(long)]
    height: Option<u32>,
    /// Frames per second of the synthetic and images sources (and of a
    /// y4m source with `source.pace`).
    #[arg(long)]
    fps: Option<f64>,
    /// Stop after N frames (default: run until Ctrl-C).
    #[arg(long)]
    frames: Option<u64>,
    /// Seed of the synthetic source.
    #[arg(long)]
    seed: Option<u64>,
    /// Write the run's report (JSON) here at exit.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Write every pose's frame as a trace for Perfetto (ui.perfetto.dev)
    /// or chrome://tracing: a track per stage, a slice per frame per
    /// stage, flows across the processes, hops, drops and late frames.
    #[arg(long, value_name = "FILE")]
    trace: Option<PathBuf>,
    /// Serve Prometheus text on this address (e.g. 127.0.0.1:9464).
    #[arg(long)]
    metrics_addr: Option<String>,
    /// The iceoryx2 resource prefix (isolates the shared memory).
    #[arg(long)]
    ipc_prefix: Option<String>,
    /// The stages' scheduling policy (`launcher.scheduling`): the fair
    /// scheduler, or real time at each stage's priority.
    #[arg(long, value_parser = ["normal", "fifo", "rr"])]
    scheduling: Option<String>,
    /// Refuse to start when the real-time policy cannot be had (instead of
    /// saying so and running at normal priority).
    #[arg(long)]
    require_realtime: bool,
    /// Lock the stages' memory (`launcher.lock_memory`): mlockall, so
    /// that nothing of theirs is paged out or faulted in on the hot path.
    #[arg(long)]
    lock_memory: bool,
    /// No status line.
    #[arg(long, short)]
    quiet: bool,
}

/// The config from the file and the flags (validated once sized).
pub fn resolve(args: &Args) -> Result<PipelineConfig> {
    let mut c = match &args.config {
        Some(p) => PipelineConfig::read(&p.to_string_lossy())?,
        None => PipelineConfig::default(),
    };
    let p = &mut c.pipeline;
    if let Some(v) = &args.pipeline {
        p.name = v.clone();
    }
    if let Some(v) = &args.model {
        p.model = v.clone();
    }
    if let Some(v) = args.width {
        p.width = v;
        p.max_width = p.max_width.max(v);
    }
    if let Some(v) = args.height {
        p.height = v;
        p.max_height = p.max_height.max(v);
    }
    if let Some(v) = args.fps {
        p.fps = v;
    }
    if let Some(v) = args.frames {
        p.frames = v;
    }
    if let Some(v) = &args.ipc_prefix {
        p.ipc_prefix = v.clone();
    }
    if let Some(v) = args.source {
        c.source.kind = v;
    }
    if let Some(v) = &args.path {
        c.source.path = v.clone();
    }
    if let Some(v) = args.silhouette {
        c.source.silhouette = v;
    }
    if let Some(v) = args.appearance {
        c.source.appearance = v;
    }
    if let Some(v) = args.motion {
        c.source.motion = v;
    }
    if let Some(v) = args.seed {
        c.source.seed = v;
    }
    if args.publish_gray {
        c.source.publish_gray = true;
    }
    c.source.live |= args.live;
    if let Some(v) = &args.metrics_addr {
        c.metrics.addr = v.clone();
    }
    if let Some(v) = &args.scheduling {
        use skelstream_runtime::config::Scheduling;
        c.launcher.scheduling = match v.as_str() {
            "fifo" => Scheduling::Fifo,
            "rr" => Scheduling::Rr,
            _ => Scheduling::Normal,
        };
    }
    c.launcher.require_realtime |= args.require_realtime;
    c.launcher.lock_memory |= args.lock_memory;
    Ok(c)
}

/// The frame size of a y4m or images input, from the input itself unless
/// `--width`/`--height` say it; then the config is validated.
fn size_and_validate(args: &Args, c: &mut PipelineConfig) -> Result<Sized> {
    let sized = match (args.width, args.height) {
        (None, None) => skelstream_launcher::input::size_from_input(c)?,
        _ => Sized::Configured,
    };
    c.validate()?;
    Ok(sized)
}

use crate::Failed;

pub fn run(args: Args) -> Result<()> {
    let mut config = resolve(&args)?;
    // First of all: one live pipeline per name and prefix.
    config.check_names()?;
    let p = &config.pipeline;
    let lock = skelstream_launcher::exclusive::lock(&p.name, &p.ipc_prefix)?;
    if size_and_validate(&args, &mut config)? == Sized::Stopped {
        return Ok(());
    }
    let budgets = config.auto_budgets();
    if !budgets.is_empty() {
        let said: Vec<String> = budgets
            .iter()
            .map(|(s, us)| format!("{s} {us} µs"))
            .collect();
        tracing::info!(
            "budgets per frame from the input's frame rate: {} ([pipeline] budgets = \"none\" to run without)",
            said.join(", ")
        );
    }
    // A real-time policy this process may not have: refused here (exit 2)
    // when required, else said once and the stages run at normal priority.
    if let Some(why) = skelstream_launcher::realtime_or_normal(&mut config)? {
        tracing::warn!("{why}");
    }
    let options = skelstream_launcher::Options {
        quiet: args.quiet,
        trace: args.trace.clone(),
    };
    let outcome = skelstream_launcher::launch(&config, &options, &lock)?;
    let report = &outcome.report;
    if let Some(path) = &args.report {
        let text = serde_json::to_string_pretty(report)? + "\n";
        std::fs::write(path, text)
            .with_context(|| format!("write the report {}", path.display()))
            .map_err(Failed)?;
    }
    if !args.quiet {
        print!("{}", report.summary());
    }
    if let Some(e) = outcome.failure {
        return Err(Failed(e).into());
    }
    match outcome.nothing_processed() {
        Some(why) => Err(Failed(anyhow::anyhow!(why)).into()),
        None => Ok(()),
    }
}
