//! The launcher's processes and loop: it writes the resolved config for
//! its children, starts the bridge (when enabled), the workers, and the
//! source once every worker's ports are up; it feeds the [`Supervisor`]
//! what it sees (exits, signs of life) and carries out its actions; it
//! watches metrics, poses and ground truth in a [`Monitor`], serves
//! Prometheus text, shows a status line, and on a stop signal or the end
//! of a finite run stops every child and returns the [`Report`].

use crate::trace_file::TraceFile;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use skelstream_model::{JointKind, Model};
use skelstream_protocol::{StageId, Topic};
use skelstream_runtime::Ipc;
use skelstream_runtime::config::PipelineConfig;
use skelstream_runtime::ipc::drain;
use skelstream_runtime::process::signal;
use skelstream_runtime::stage::{install_stop_handlers, stop_requested, wait};

use crate::monitor::Monitor;
use crate::report::Report;
use crate::supervisor::{Action, Exit, Policy, Supervisor};

/// How `launch` reports as it runs.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// No status line.
    pub quiet: bool,
    /// Write every pose's frame as a Perfetto / Chrome trace here
    /// ([`crate::trace_file`]).
    pub trace: Option<PathBuf>,
}

/// The outcome of a run: its report, and the failure that ended it early,
/// if any (the report is written either way).
pub struct Outcome {
    pub report: Report,
    pub failure: Option<anyhow::Error>,
    /// Whether a stop signal (Ctrl-C, SIGTERM) ended the run.
    pub stopped: bool,
}

impl Outcome {
    /// Why a run that ended by itself made no pose, if it made none: the
    /// stages that refused their inputs, and what to look at.
    pub fn nothing_processed(&self) -> Option<String> {
        let r = &self.report;
        if self.stopped || r.frames.poses > 0 {
            return None;
        }
        let refused: Vec<String> = StageId::STAGES
            .iter()
            .map(|&s| (s, r.stage(s).errors))
            .filter(|&(_, n)| n > 0)
            .map(|(s, n)| format!("{s} refused {n}"))
            .collect();
        let learned = r.stage(StageId::Source).learned;
        let what = match r.frames.published {
            0 if learned > 0 => format!(
                "the source published no frame: its background model learned all {learned} (the input is shorter than `source.background.bootstrap_frames`)"
            ),
            0 => "the source published no frame".to_string(),
            n => format!("{n} frames published, none reached the tracker"),
        };
        Some(if refused.is_empty() {
            format!("no pose: {what} (is the input empty?)")
        } else {
            format!(
                "no pose: {what}; {} (their errors are above)",
                refused.join(", ")
            )
        })
    }
}

/// Each frame's deadline: its period at the configured rate, for the
/// sources that keep one (synthetic, images, a paced y4m stream).
fn deadline_ns(config: &PipelineConfig) -> u64 {
    use skelstream_source::SourceKind;
    let paced = config.source.kind != SourceKind::Y4m || config.source.pace;
    if paced {
        (1e9 / config.pipeline.fps) as u64
    } else {
        0
    }
}

/// Checks that the stages may run at the configured real-time policy, by
/// trying it on a short-lived thread of the launcher (which itself stays
/// at normal priority). When they may not: an error if
/// `launcher.require_realtime`, else the config falls back to `normal` and
/// the one line to say so is returned.
pub fn realtime_or_normal(config: &mut PipelineConfig) -> Result<Option<String>> {
    use skelstream_runtime::config::Scheduling;
    let memory = lock_or_not(config)?;
    let policy = config.launcher.scheduling;
    if policy == Scheduling::Normal {
        return Ok(memory);
    }
    scheduling_or_normal(config).map(|s| match (memory, s) {
        (Some(m), Some(s)) => Some(format!("{m}\n{s}")),
        (m, s) => m.or(s),
    })
}

/// `launcher.lock_memory` where it may be had; else an error if real
/// time is required, or `lock_memory = false` and the line that says so.
fn lock_or_not(config: &mut PipelineConfig) -> Result<Option<String>> {
    use skelstream_runtime::process::{may_lock_memory, memlock_limit};
    if !config.launcher.lock_memory || may_lock_memory() {
        return Ok(None);
    }
    let why = format!(
        "cannot lock the stages' memory (launcher.lock_memory): no CAP_IPC_LOCK and {}",
        memlock_limit()
    );
    if config.launcher.require_realtime {
        anyhow::bail!("{why} (required by --require-realtime)");
    }
    config.launcher.lock_memory = false;
    Ok(Some(format!("{why}: running unlocked")))
}

fn scheduling_or_normal(config: &mut PipelineConfig) -> Result<Option<String>> {
    use skelstream_runtime::config::Scheduling;
    let policy = config.launcher.scheduling;
    if policy == Scheduling::Normal {
        return Ok(None);
    }
    let top = StageId::STAGES
        .iter()
        .filter_map(|&s| config.priority_of(s))
        .max()
        .unwrap_or(1);
    let probe =
        std::thread::spawn(move || skelstream_runtime::process::set_scheduling(policy, top))
            .join()
            .unwrap_or_else(|_| Err(std::io::Error::other("the probe thread panicked")));
    let Err(e) = probe else {
        return Ok(None);
    };
    let why = format!(
        "cannot run the stages at launcher.scheduling = \"{}\" (priority up to {top}): {e}; {}",
        policy.name(),
        skelstream_runtime::process::realtime_limits()
    );
    if config.launcher.require_realtime {
        anyhow::bail!("{why} (required by --require-realtime)");
    }
    config.launcher.scheduling = Scheduling::Normal;
    Ok(Some(format!("{why}: running at normal priority")))
}

/// The binary that runs `stage`: the configured one, or
/// `skelstream-<stage>` beside the running executable.
pub fn binary_of(stage: StageId, config: &PipelineConfig) -> Result<PathBuf> {
    if let Some(custom) = config.launch_of(stage).binary {
        return Ok(PathBuf::from(custom));
    }
    let exe = std::env::current_exe().context("locate the skelstream binary")?;
    let dir = exe.parent().unwrap_or(Path::new("."));
    let bin = dir.join(format!("skelstream-{stage}"));
    if !bin.exists() {
        bail!(
            "the {stage} binary {} is missing (build the workspace: cargo build --release --workspace --bins)",
            bin.display()
        );
    }
    Ok(bin)
}

/// The processes a config runs: its stages, and the bridge when enabled.
pub fn processes(config: &PipelineConfig) -> Vec<StageId> {
    StageId::ALL
        .into_iter()
        .filter(|&s| s.is_stage() || (s == StageId::Bridge && config.bridge.enabled))
        .collect()
}

/// The command line of a process (a stage reads the config file; the
/// bridge takes flags).
fn arguments(stage: StageId, config: &PipelineConfig, config_path: &Path) -> Vec<String> {
    // The ledgers are beside the config, in the launcher's run directory.
    let dir = config_path.parent().unwrap_or(Path::new("."));
    let ledgers = ["--ledgers".to_string(), dir.display().to_string()];
    if stage != StageId::Bridge {
        let mut args = vec!["--config".into(), config_path.display().to_string()];
        args.extend(ledgers);
        return args;
    }
    let (p, b) = (&config.pipeline, &config.bridge);
    let mut args = vec![
        "--pipeline".to_string(),
        p.name.clone(),
        "--ipc-prefix".into(),
        p.ipc_prefix.clone(),
        "--consumers".into(),
        p.consumers.to_string(),
        "--max-pixels".into(),
        config.max_frame_pixels().to_string(),
    ];
    for e in &b.connect {
        args.extend(["--connect".to_string(), e.clone()]);
    }
    for e in &b.listen {
        args.extend(["--listen".to_string(), e.clone()]);
    }
    if !b.zenoh_config.is_empty() {
        args.extend(["--zenoh-config".to_string(), b.zenoh_config.clone()]);
    }
    args.extend(ledgers);
    args
}

/// The child processes, by `StageId::index`: each supervised one's binary
/// and arguments, and its process while it runs.
struct Children {
    commands: [Option<(PathBuf, Vec<String>)>; StageId::ALL.len()],
    running: [Option<Child>; StageId::ALL.len()],
}

impl Children {
    fn spawn(&mut self, s: StageId, restarts: u32, sup: &mut Supervisor) -> Result<()> {
        let (binary, args) = self.commands[s.index()]
            .as_ref()
            .expect("a supervised process has a binary");
        let mut cmd = Command::new(binary);
        cmd.args(args)
            .arg("--restarts")
            .arg(restarts.to_string())
            .arg("--parent")
            .arg(std::process::id().to_string())
            .stdout(Stdio::null());
        // Only the source reads stdin (the y4m source).
        if s != StageId::Source {
            cmd.stdin(Stdio::null());
        }
        let child = cmd
            .spawn()
            .with_context(|| format!("start {}", binary.display()))?;
        sup.started(s, child.id(), Instant::now());
        self.running[s.index()] = Some(child);
        Ok(())
    }

    /// The processes that exited since the last call.
    fn exited(&mut self) -> Vec<(StageId, std::process::ExitStatus)> {
        let mut out = Vec::new();
        for s in StageId::ALL {
            if let Some(c) = self.running[s.index()].as_mut()
                && let Ok(Some(status)) = c.try_wait()
            {
                self.running[s.index()] = None;
                out.push((s, status));
            }
        }
        out
    }

    /// Stops the children in data-flow order, each after the one before
    /// it has exited (SIGTERM, then SIGKILL after `timeout`): a stage
    /// stops only once its upstream can send nothing more, so what it
    /// leaves in its buffer is all that is in flight.
    fn stop(&mut self, timeout: Duration) {
        for s in StageId::ALL {
            let Some(c) = self.running[s.index()].as_mut() else {
                continue;
            };
            signal(c.id(), libc::SIGTERM);
            let deadline = Instant::now() + timeout;
            loop {
                match c.try_wait() {
                    Ok(Some(_)) | Err(_) => break,
                    Ok(None) if Instant::now() > deadline => {
                        tracing::warn!(
                            "stage {s} did not stop within {} ms: killed",
                            timeout.as_millis()
                        );
                        let _ = c.kill();
                        let _ = c.wait();
                        break;
                    }
                    Ok(None) => std::thread::sleep(Duration::from_millis(1)),
                }
            }
            self.running[s.index()] = None;
        }
    }
}

/// Serves the Prometheus text on `addr` ([`crate::http`]): `GET /metrics`
/// (or `/`), 405 for another method, 404 for another path. A scrape reads
/// the text the supervision loop last wrote; an idle or slow client holds
/// up no other, and no client costs a thread.
fn serve_metrics(addr: &str, text: Arc<Mutex<String>>) -> Result<()> {
    use axum::http::{StatusCode, header};
    use axum::routing::get;
    let scrape = move || {
        let text = text.clone();
        async move {
            let body = text.lock().map(|t| t.clone()).unwrap_or_default();
            ([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], body)
        }
    };
    let router = axum::Router::new()
        .route("/metrics", get(scrape.clone()))
        .route("/", get(scrape))
        .fallback(|| async { (StatusCode::NOT_FOUND, "not found: try /metrics\n") });
    crate::http::serve(addr, "metrics", router)?;
    Ok(())
}

fn status_line(m: &Monitor, sup: &Supervisor, fps: f64) -> String {
    let t = m.latest(StageId::Tracker).unwrap_or_default();
    let rmse = m
        .joint_rmse_deg()
        .map_or("-".to_string(), |r| format!("{r:.2}°"));
    let restarts: u32 = sup.processes().map(|s| sup.restarts(s)).sum();
    format!(
        "{fps:6.1} fps | end to end p50 {:7.0} µs p99 {:7.0} µs | poses {} | dropped {} | errors {} | restarts {restarts} | joint RMSE {rmse}",
        t.end_to_end.p50 as f64 / 1e3,
        t.end_to_end.p99 as f64 / 1e3,
        m.total(StageId::Tracker).processed,
        m.dropped(),
        m.errors(),
    )
}

/// The subscriptions the launcher watches.
struct Watch {
    metrics: skelstream_runtime::iceoryx2::port::subscriber::Subscriber<
        skelstream_runtime::Sv,
        skelstream_protocol::StageMetrics,
        (),
    >,
    poses: skelstream_runtime::iceoryx2::port::subscriber::Subscriber<
        skelstream_runtime::Sv,
        skelstream_protocol::Pose,
        (),
    >,
    truths: skelstream_runtime::iceoryx2::port::subscriber::Subscriber<
        skelstream_runtime::Sv,
        skelstream_protocol::GroundTruth,
        (),
    >,
    events: [skelstream_runtime::iceoryx2::port::listener::Listener<skelstream_runtime::Sv>; 3],
    trace: Option<TraceFile>,
}

impl Watch {
    /// Waits up to `timeout` for news, then takes it all into `monitor`
    /// and the supervisor's signs of life.
    fn poll(&mut self, monitor: &mut Monitor, sup: &mut Supervisor, timeout: Duration) {
        let [a, b, c] = &self.events;
        if wait(&[a, b, c], timeout) != 0 {
            for l in &self.events {
                drain(l);
            }
        }
        while let Ok(Some(m)) = self.metrics.receive() {
            monitor.on_metrics(&m);
            self.traced(|t| t.on_metrics(&m));
            if let Some(s) = StageId::from_index(m.stage as usize)
                && sup.processes().any(|p| p == s)
            {
                sup.alive(s, m.pid, Instant::now());
            }
        }
        // Truth first: a pose is matched with the truth of its frame.
        while let Ok(Some(t)) = self.truths.receive() {
            monitor.on_truth(&t);
        }
        while let Ok(Some(p)) = self.poses.receive() {
            monitor.on_pose(&p);
            self.traced(|t| t.on_pose(&p));
        }
    }

    /// Writes into the trace; a trace that cannot be written is said once
    /// and given up (the run goes on).
    fn traced(&mut self, f: impl FnOnce(&mut TraceFile) -> Result<()>) {
        if let Some(t) = self.trace.as_mut()
            && let Err(e) = f(t)
        {
            tracing::warn!("the trace cannot be written: {e:#}; no more trace");
            self.trace = None;
        }
    }
}

/// Runs the pipeline of `config` (validated) until a stop signal or the
/// end of a finite run. An error: refused before any process started (a
/// missing binary, a metrics address taken, shared memory that cannot be
/// opened); a failure once processes ran is in the [`Outcome`].
///
/// `lock` is the pipeline's lock ([`crate::exclusive::lock`]), taken by the
/// caller before anything else (before waiting on a y4m header, say).
pub fn launch(
    config: &PipelineConfig,
    options: &Options,
    lock: &crate::exclusive::PipelineLock,
) -> Result<Outcome> {
    anyhow::ensure!(
        lock.is_of(&config.pipeline.name, &config.pipeline.ipc_prefix),
        "the lock held is not the lock of pipeline `{}`",
        config.pipeline.name
    );
    let name = config.pipeline.name.clone();
    let model = Model::load(&config.pipeline.model)?;
    let run_dir = std::env::temp_dir().join(format!("skelstream-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&run_dir).with_context(|| format!("create {}", run_dir.display()))?;
    let config_path = run_dir.join("pipeline.toml");
    let result = std::fs::write(&config_path, config.to_toml())
        .with_context(|| format!("write {}", config_path.display()))
        .and_then(|()| run(config, options, &model, &config_path));
    let _ = std::fs::remove_dir_all(&run_dir);
    result
}

fn run(
    config: &PipelineConfig,
    options: &Options,
    model: &Model,
    config_path: &Path,
) -> Result<Outcome> {
    let revolute = model
        .joints
        .iter()
        .map(|j| j.kind == JointKind::Revolute)
        .collect();
    let joint_names = model.joints.iter().map(|j| j.name.clone()).collect();
    let name = &config.pipeline.name;
    let processes = processes(config);
    let mut commands: [Option<(PathBuf, Vec<String>)>; StageId::ALL.len()] = Default::default();
    for &s in &processes {
        commands[s.index()] = Some((binary_of(s, config)?, arguments(s, config, config_path)));
    }
    install_stop_handlers();
    let ipc = Ipc::new(name, "launcher", &config.pipeline.ipc_prefix)?;
    let cleaned = ipc.node.try_cleanup_dead_nodes();
    if cleaned.cleanups > 0 {
        tracing::info!(
            "removed the stale resources of {} dead process(es)",
            cleaned.cleanups
        );
    }
    let watch = (|| -> Result<Watch> {
        Ok(Watch {
            metrics: ipc.subscriber(&ipc.metrics()?)?,
            poses: ipc.subscriber(&ipc.pose()?)?,
            truths: ipc.subscriber(&ipc.truth()?)?,
            events: [
                ipc.listener(Topic::Metrics)?,
                ipc.listener(Topic::Pose)?,
                ipc.listener(Topic::Truth)?,
            ],
            trace: match &options.trace {
                Some(p) => Some(TraceFile::create(p, deadline_ns(config))?),
                None => None,
            },
        })
    })()?;
    let prometheus = Arc::new(Mutex::new(String::new()));
    if !config.metrics.addr.is_empty() {
        serve_metrics(&config.metrics.addr, prometheus.clone())?;
    }
    let mut r = Running {
        config,
        options,
        watch,
        monitor: Monitor::new(revolute)
            .with_joint_names(joint_names)
            .with_deadline(deadline_ns(config))
            .with_budgets(std::array::from_fn(|i| config.budget_us(StageId::ALL[i])))
            .with_ledgers(config_path.parent().unwrap_or(Path::new(".")))
            .context("create the stages' ledgers")?,
        sup: Supervisor::new(Policy::from_config(&config.launcher), &processes),
        children: Children {
            commands,
            running: Default::default(),
        },
        prometheus,
    };
    let result = r.start_and_supervise();
    let Running {
        mut watch,
        mut monitor,
        mut sup,
        mut children,
        ..
    } = r;
    children.stop(Duration::from_millis(config.launcher.stop_timeout_ms));
    // The processes' last snapshots.
    watch.poll(&mut monitor, &mut sup, Duration::ZERO);
    if let Some(t) = watch.trace.take()
        && let Err(e) = t.finish()
    {
        tracing::warn!("the trace cannot be written: {e:#}");
    }
    // A killed child leaves its resources: remove them now.
    ipc.node.try_cleanup_dead_nodes();
    // The last one out of a private prefix removes iceoryx2's node
    // counter too (no file of the pipeline's is left).
    drop(watch);
    if config.pipeline.ipc_prefix != skelstream_runtime::ipc::DEFAULT_PREFIX {
        let _ = skelstream_runtime::ipc::remove_counter_if_unused(
            &config.pipeline.ipc_prefix,
            Some(&ipc.node),
        );
    }
    if !options.quiet && std::io::stderr().is_terminal() {
        eprintln!();
    }
    let report = monitor.report(name, true, |s| sup.restarts(s), |s| sup.hangs(s));
    Ok(Outcome {
        report,
        failure: result.err(),
        stopped: stop_requested(),
    })
}

/// A running pipeline: what the launcher watches and what it supervises.
struct Running<'a> {
    config: &'a PipelineConfig,
    options: &'a Options,
    watch: Watch,
    monitor: Monitor,
    sup: Supervisor,
    children: Children,
    prometheus: Arc<Mutex<String>>,
}

impl Running<'_> {
    /// Starts the processes in order (the bridge, then the workers, then the
    /// source once every worker is up), then supervises until the end.
    fn start_and_supervise(&mut self) -> Result<()> {
        let Running {
            config,
            watch,
            monitor,
            sup,
            children,
            ..
        } = &mut *self;
        // The bridge first, when there is one: what the pipeline sends first
        // must find it (and its peers) there.
        let mut waves: Vec<(Vec<StageId>, Duration)> = Vec::new();
        if config.bridge.enabled {
            waves.push((vec![StageId::Bridge], Duration::from_secs(30)));
        }
        waves.push((
            StageId::WORKERS.iter().rev().copied().collect(),
            Duration::from_secs(20),
        ));
        for (wave, within) in waves {
            for &s in &wave {
                children.spawn(s, 0, sup)?;
            }
            let deadline = Instant::now() + within;
            while !wave.iter().all(|&s| monitor.latest(s).is_some()) {
                if stop_requested() {
                    return Ok(());
                }
                if let Some((s, status)) = children.exited().first() {
                    bail!("stage {s} exited at start ({status}); its error is above");
                }
                if Instant::now() > deadline {
                    let names: Vec<_> = wave.iter().map(|s| s.name()).collect();
                    bail!(
                        "{} did not come up within {} s",
                        names.join(", "),
                        within.as_secs()
                    );
                }
                watch.poll(monitor, sup, Duration::from_millis(50));
            }
        }
        children.spawn(StageId::Source, 0, sup)?;
        self.supervise()
    }

    /// Until a stop signal or the end of a finite run: exits and restarts,
    /// hangs, the Prometheus text, the end of the run, the status line.
    fn supervise(&mut self) -> Result<()> {
        let Running {
            config,
            options,
            watch,
            monitor,
            sup,
            children,
            prometheus,
        } = &mut *self;
        let tty = std::io::stderr().is_terminal();
        let (mut last_status, mut last_poses) = (Instant::now(), 0u64);
        let mut last_progress = (Instant::now(), 0u64);
        while !stop_requested() {
            watch.poll(monitor, sup, Duration::from_millis(100));
            let now = Instant::now();
            for (s, status) in children.exited() {
                match sup.exited(s, now) {
                    Exit::RestartIn(d) => tracing::warn!(
                        "stage {s} exited ({status}); restarting in {} ms",
                        d.as_millis()
                    ),
                    Exit::GiveUp { streak } => {
                        bail!("stage {s} crashed {streak} times in a row ({status}); giving up")
                    }
                }
            }
            for action in sup.tick(now) {
                match action {
                    Action::KillHung { stage, pid, silent } => {
                        tracing::warn!(
                            "stage {stage} (pid {pid}) hung: no sign of life for {} ms; killing it",
                            silent.as_millis()
                        );
                        signal(pid, libc::SIGKILL);
                    }
                    Action::Restart { stage, restarts } => children.spawn(stage, restarts, sup)?,
                }
            }
            if let Ok(mut t) = prometheus.lock() {
                *t = monitor.prometheus(
                    &config.pipeline.name,
                    |s| sup.restarts(s),
                    |s| sup.hangs(s),
                );
            }
            // A finite run ends when every frame is accounted for, or when
            // nothing moved for 3 s after the source finished (the frames
            // still missing were lost in flight).
            let seen = monitor.progress();
            if seen != last_progress.1 {
                last_progress = (Instant::now(), seen);
            }
            let source_done = monitor.latest(StageId::Source).is_some_and(|m| m.done == 1);
            if monitor.drained()
                || (source_done && last_progress.0.elapsed() > Duration::from_secs(3))
            {
                break;
            }
            if !options.quiet && last_status.elapsed() >= Duration::from_secs(1) {
                let poses = monitor.total(StageId::Tracker).processed;
                let fps =
                    (poses - last_poses.min(poses)) as f64 / last_status.elapsed().as_secs_f64();
                let line = status_line(monitor, sup, fps);
                if tty {
                    eprint!("\r{line}\x1b[K");
                } else {
                    tracing::info!("{line}");
                }
                (last_status, last_poses) = (Instant::now(), poses);
            }
        }
        Ok(())
    }
}
