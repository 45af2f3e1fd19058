//! `skelstream run`: the launcher. It resolves the pipeline config (file,
//! then flags), starts the four stages as child processes (workers first,
//! the source once every worker's ports are up), supervises them (a crashed
//! stage is restarted with backoff), watches metrics, poses and ground
//! truth, serves Prometheus text, shows a status line, and on Ctrl-C,
//! SIGTERM or the end of a finite run stops every child and writes the
//! report.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use protocol::{Topic, stage};
use runtime::Ipc;
use runtime::config::{PipelineConfig, SourceKind};
use runtime::ipc::drain;
use runtime::process::signal;
use runtime::stage::{install_stop_handlers, stop_requested, wait};
use tracker::Model;
use tracker::model::JointKind;

use crate::monitor::Monitor;

#[derive(clap::Args, Default)]
pub struct Args {
    /// The pipeline config (TOML); flags override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The pipeline's name: the prefix of its service names.
    #[arg(long)]
    pipeline: Option<String>,
    /// synthetic, images or y4m (raw video on stdin).
    #[arg(long)]
    source: Option<String>,
    /// The images source's directory or file pattern.
    #[arg(long)]
    path: Option<String>,
    /// The model: a preset (arm2, arm3, arm6, stick-figure) or a TOML file.
    #[arg(long)]
    model: Option<String>,
    #[arg(long)]
    width: Option<u32>,
    #[arg(long)]
    height: Option<u32>,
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
    /// Serve Prometheus text on this address (e.g. 127.0.0.1:9464).
    #[arg(long)]
    metrics_addr: Option<String>,
    /// The iceoryx2 resource prefix (isolates the shared memory).
    #[arg(long)]
    ipc_prefix: Option<String>,
    /// No status line.
    #[arg(long, short)]
    quiet: bool,
}

/// The config from the file and the flags, validated (including the model
/// and the method names the stages will parse).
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
    if let Some(v) = &args.source {
        c.source.kind = v.parse().map_err(anyhow::Error::msg)?;
    }
    if let Some(v) = &args.path {
        c.source.path = v.clone();
    }
    if let Some(v) = args.seed {
        c.source.seed = v;
    }
    if let Some(v) = &args.metrics_addr {
        c.metrics.addr = v.clone();
    }
    c.validate()?;
    c.distmap
        .method
        .parse::<distmap::Method>()
        .context("config field `distmap.method`")?;
    Model::load(&c.pipeline.model).context("config field `pipeline.model`")?;
    if c.source.kind == SourceKind::Images {
        source::images::list(&c.source.path)
            .map_err(anyhow::Error::msg)
            .context("config field `source.path`")?;
    }
    Ok(c)
}

/// A supervised stage.
struct Supervised {
    /// The stage index, or `stage::BRIDGE`.
    stage: usize,
    name: &'static str,
    /// The bridge's arguments (a stage gets the config file instead).
    bridge_args: Option<Vec<String>>,
    binary: PathBuf,
    child: Option<Child>,
    restarts: u32,
    /// Crashes in a row (reset once the stage has run for a while).
    streak: u32,
    started: Instant,
    respawn_at: Option<Instant>,
}

/// The name of a supervised process.
fn process_name(stage: usize) -> &'static str {
    stage::NAMES.get(stage).copied().unwrap_or("bridge")
}

fn stage_binary(stage: usize, config: &PipelineConfig) -> Result<PathBuf> {
    let name = process_name(stage);
    if let Some(custom) = config.launcher.binaries.get(name) {
        let bin = PathBuf::from(custom);
        if !bin.is_file() {
            bail!("config field `launcher.binaries`: {name} binary {custom} does not exist");
        }
        return Ok(bin);
    }
    let exe = std::env::current_exe().context("locate the skelstream binary")?;
    let dir = exe.parent().unwrap_or(Path::new("."));
    let bin = dir.join(format!("skelstream-{name}"));
    if !bin.exists() {
        bail!(
            "the stage binary {} is missing (build the workspace: cargo build --release --workspace --bins)",
            bin.display()
        );
    }
    Ok(bin)
}

impl Supervised {
    fn spawn(&mut self, config_path: &Path) -> Result<()> {
        let mut cmd = Command::new(&self.binary);
        match &self.bridge_args {
            Some(args) => cmd.args(args),
            None => cmd.arg("--config").arg(config_path),
        };
        cmd.arg("--restarts")
            .arg(self.restarts.to_string())
            .arg("--parent")
            .arg(std::process::id().to_string())
            .stdout(Stdio::null());
        // Only the source reads stdin (the y4m source).
        if self.stage != stage::SOURCE {
            cmd.stdin(Stdio::null());
        }
        let child = cmd
            .spawn()
            .with_context(|| format!("start {}", self.binary.display()))?;
        self.child = Some(child);
        self.started = Instant::now();
        self.respawn_at = None;
        Ok(())
    }

    fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(|c| c.id())
    }
}

/// The Prometheus endpoint: a thread answering every GET with the latest
/// text (one short response per connection, no keep-alive).
fn serve_metrics(addr: &str, text: Arc<Mutex<String>>) -> Result<()> {
    let listener =
        std::net::TcpListener::bind(addr).with_context(|| format!("metrics address {addr}"))?;
    std::thread::spawn(move || {
        for stream in listener.incoming().flatten() {
            let mut stream = stream;
            let _ = stream.set_read_timeout(Some(Duration::from_secs(2)));
            let mut buf = [0u8; 1024];
            let n = std::io::Read::read(&mut stream, &mut buf).unwrap_or(0);
            let req = String::from_utf8_lossy(&buf[..n]);
            let (status, body) = if req.starts_with("GET /metrics") || req.starts_with("GET / ") {
                ("200 OK", text.lock().map(|t| t.clone()).unwrap_or_default())
            } else {
                ("404 Not Found", "not found: try /metrics\n".to_string())
            };
            let _ = write!(
                stream,
                "HTTP/1.1 {status}\r\nContent-Type: text/plain; version=0.0.4\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
                body.len()
            );
        }
    });
    Ok(())
}

fn status_line(m: &Monitor, fps: f64) -> String {
    let t = m.latest[stage::TRACKER].unwrap_or_default();
    let rmse = m
        .joint_rmse_deg()
        .map_or("-".to_string(), |r| format!("{r:.2}°"));
    format!(
        "{fps:6.1} fps | end to end p50 {:7.0} µs p99 {:7.0} µs | poses {} | dropped {} | errors {} | restarts {} | joint RMSE {rmse}",
        t.end_to_end.p50 as f64 / 1e3,
        t.end_to_end.p99 as f64 / 1e3,
        m.total(stage::TRACKER).processed,
        m.dropped(),
        m.errors(),
        m.restarts.iter().sum::<u32>(),
    )
}

pub fn run(args: Args) -> Result<()> {
    let config = resolve(&args)?;
    let name = config.pipeline.name.clone();
    let model = Model::load(&config.pipeline.model)?;
    let revolute = model
        .joints
        .iter()
        .map(|j| j.kind == JointKind::Revolute)
        .collect();
    let run_dir = std::env::temp_dir().join(format!("skelstream-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&run_dir).with_context(|| format!("create {}", run_dir.display()))?;
    let config_path = run_dir.join("pipeline.toml");
    std::fs::write(&config_path, config.to_toml())
        .with_context(|| format!("write {}", config_path.display()))?;
    let result = launch(&args, &config, revolute, &config_path);
    let _ = std::fs::remove_dir_all(&run_dir);
    result
}

fn launch(
    args: &Args,
    config: &PipelineConfig,
    revolute: Vec<bool>,
    config_path: &Path,
) -> Result<()> {
    let name = &config.pipeline.name;
    install_stop_handlers();
    let ipc = Ipc::new(name, "launcher", &config.pipeline.ipc_prefix)?;
    let cleaned = ipc.node.try_cleanup_dead_nodes();
    if cleaned.cleanups > 0 {
        eprintln!(
            "skelstream: removed the stale resources of {} dead process(es)",
            cleaned.cleanups
        );
    }
    let metrics_svc = ipc.metrics()?;
    let metrics_in = ipc.subscriber(&metrics_svc)?;
    let metrics_ev = ipc.listener(Topic::Metrics)?;
    let pose_svc = ipc.pose()?;
    let pose_in = ipc.subscriber(&pose_svc)?;
    let pose_ev = ipc.listener(Topic::Pose)?;
    let truth_svc = ipc.truth()?;
    let truth_in = ipc.subscriber(&truth_svc)?;
    let truth_ev = ipc.listener(Topic::Truth)?;
    let mut monitor = Monitor::new(revolute);
    let prometheus = Arc::new(Mutex::new(String::new()));
    if !config.metrics.addr.is_empty() {
        serve_metrics(&config.metrics.addr, prometheus.clone())?;
    }
    let mut stages: Vec<Supervised> = (0..stage::COUNT)
        .map(|s| {
            Ok(Supervised {
                stage: s,
                name: process_name(s),
                bridge_args: None,
                binary: stage_binary(s, config)?,
                child: None,
                restarts: 0,
                streak: 0,
                started: Instant::now(),
                respawn_at: None,
            })
        })
        .collect::<Result<_>>()?;
    let b = &config.bridge;
    if b.enabled {
        let p = &config.pipeline;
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
        stages.push(Supervised {
            stage: stage::BRIDGE,
            name: "bridge",
            bridge_args: Some(args),
            binary: stage_binary(stage::BRIDGE, config)?,
            child: None,
            restarts: 0,
            streak: 0,
            started: Instant::now(),
            respawn_at: None,
        });
    }

    let poll = |monitor: &mut Monitor, timeout: Duration| {
        let ready = wait(&[&metrics_ev, &pose_ev, &truth_ev], timeout);
        if ready != 0 {
            for l in [&metrics_ev, &pose_ev, &truth_ev] {
                drain(l);
            }
        }
        while let Ok(Some(m)) = metrics_in.receive() {
            monitor.on_metrics(&m);
        }
        // Truth first: a pose is matched with the truth of its frame.
        while let Ok(Some(t)) = truth_in.receive() {
            monitor.on_truth(&t);
        }
        while let Ok(Some(p)) = pose_in.receive() {
            monitor.on_pose(&p);
        }
    };

    // Workers first, then the source once their ports are up.
    let result = (|| -> Result<()> {
        // The bridge first, when there is one: what the pipeline sends
        // first must find it (and its peers) there.
        if let Some(b) = stages.get_mut(stage::BRIDGE) {
            b.spawn(config_path)?;
            let deadline = Instant::now() + Duration::from_secs(30);
            while monitor.bridge.is_none() {
                if stop_requested() {
                    return Ok(());
                }
                if let Some(Ok(Some(status))) = b.child.as_mut().map(|c| c.try_wait()) {
                    bail!("the bridge exited at start ({status}); its error is above");
                }
                if Instant::now() > deadline {
                    bail!("the bridge did not come up within 30 s");
                }
                poll(&mut monitor, Duration::from_millis(50));
            }
        }
        for s in (1..stage::COUNT).rev() {
            stages[s].spawn(config_path)?;
        }
        let deadline = Instant::now() + Duration::from_secs(20);
        while !(1..stage::COUNT).all(|s| monitor.latest[s].is_some()) {
            if stop_requested() {
                return Ok(());
            }
            for st in &mut stages[1..stage::COUNT] {
                if let Some(Ok(Some(status))) = st.child.as_mut().map(|c| c.try_wait()) {
                    bail!(
                        "stage {} exited at start ({status}); its error is above",
                        st.name
                    );
                }
            }
            if Instant::now() > deadline {
                bail!("the workers did not come up within 20 s");
            }
            poll(&mut monitor, Duration::from_millis(50));
        }
        stages[stage::SOURCE].spawn(config_path)?;
        supervise(
            args,
            config,
            &mut stages,
            &mut monitor,
            &prometheus,
            &poll,
            config_path,
        )
    })();

    // Stop every child: SIGTERM, then SIGKILL after the timeout.
    for st in &stages {
        if let Some(pid) = st.pid() {
            signal(pid, libc::SIGTERM);
        }
    }
    let deadline = Instant::now() + Duration::from_millis(config.launcher.stop_timeout_ms);
    for st in &mut stages {
        if let Some(c) = st.child.as_mut() {
            loop {
                match c.try_wait() {
                    Ok(Some(_)) | Err(_) => break,
                    Ok(None) if Instant::now() > deadline => {
                        eprintln!(
                            "skelstream: {} did not stop within {} ms: killed",
                            st.name, config.launcher.stop_timeout_ms
                        );
                        let _ = c.kill();
                        let _ = c.wait();
                        break;
                    }
                    Ok(None) => std::thread::sleep(Duration::from_millis(5)),
                }
            }
        }
    }
    // The stages' last snapshots.
    poll(&mut monitor, Duration::ZERO);
    // A killed child leaves its resources: remove them now.
    ipc.node.try_cleanup_dead_nodes();
    if !args.quiet && std::io::stderr().is_terminal() {
        eprintln!();
    }
    let report = monitor.report(name, true);
    if let Some(path) = &args.report {
        let text = serde_json::to_string_pretty(&report)? + "\n";
        std::fs::write(path, text)
            .with_context(|| format!("write the report {}", path.display()))?;
    }
    if !args.quiet {
        print_summary(&report);
    }
    result
}

#[allow(clippy::too_many_arguments)]
fn supervise(
    args: &Args,
    config: &PipelineConfig,
    stages: &mut [Supervised],
    monitor: &mut Monitor,
    prometheus: &Mutex<String>,
    poll: &dyn Fn(&mut Monitor, Duration),
    config_path: &Path,
) -> Result<()> {
    let tty = std::io::stderr().is_terminal();
    let (mut last_status, mut last_poses) = (Instant::now(), 0u64);
    let mut last_progress = (Instant::now(), 0u64);
    let l = &config.launcher;
    while !stop_requested() {
        poll(monitor, Duration::from_millis(100));
        for st in stages.iter() {
            monitor.restarts[st.stage] = st.restarts;
        }
        // A live stage without a sign of life for the hang timeout is
        // hung: kill it, and supervision restarts it.
        let hang = Duration::from_millis(l.hang_timeout_ms);
        for st in stages.iter_mut() {
            let Some(pid) = st.pid() else { continue };
            let last = match monitor.seen_at[st.stage] {
                Some((t, p)) if p == pid => t.max(st.started),
                _ => st.started,
            };
            if last.elapsed() > hang {
                eprintln!(
                    "skelstream: stage {} (pid {pid}) hung: no sign of life for {} ms; killing it",
                    st.name,
                    last.elapsed().as_millis()
                );
                signal(pid, libc::SIGKILL);
                monitor.hangs[st.stage] += 1;
                // Not again before it has had the time to die.
                st.started = Instant::now();
            }
        }
        // Supervision.
        for st in stages.iter_mut() {
            if let Some(c) = st.child.as_mut()
                && let Ok(Some(status)) = c.try_wait()
            {
                st.child = None;
                if st.started.elapsed() > Duration::from_secs(10) {
                    st.streak = 0;
                }
                st.streak += 1;
                if st.streak > 8 {
                    bail!(
                        "stage {} crashed {} times in a row ({status}); giving up",
                        st.name,
                        st.streak
                    );
                }
                let backoff =
                    (l.restart_backoff_ms << (st.streak - 1).min(16)).min(l.restart_max_ms);
                eprintln!(
                    "skelstream: stage {} exited ({status}); restarting in {backoff} ms",
                    st.name
                );
                st.respawn_at = Some(Instant::now() + Duration::from_millis(backoff));
            }
            if st.child.is_none() && st.respawn_at.is_some_and(|t| Instant::now() >= t) {
                st.restarts += 1;
                st.spawn(config_path)?;
            }
        }
        if let Ok(mut t) = prometheus.lock() {
            *t = monitor.prometheus(&config.pipeline.name);
        }
        // A finite run ends when every frame is accounted for, or when
        // nothing moved for 3 s after the source finished (the frames
        // still missing were lost in flight).
        let seen: u64 = (0..stage::COUNT)
            .map(|s| {
                let t = monitor.total(s);
                t.processed + t.errors + t.dropped
            })
            .sum();
        if seen != last_progress.1 {
            last_progress = (Instant::now(), seen);
        }
        let source_done = monitor.latest[stage::SOURCE].is_some_and(|m| m.done == 1);
        if monitor.drained() || (source_done && last_progress.0.elapsed() > Duration::from_secs(3))
        {
            break;
        }
        if !args.quiet && last_status.elapsed() >= Duration::from_secs(1) {
            let poses = monitor.total(stage::TRACKER).processed;
            let fps = (poses - last_poses.min(poses)) as f64 / last_status.elapsed().as_secs_f64();
            let line = status_line(monitor, fps);
            if tty {
                eprint!("\r{line}\x1b[K");
            } else {
                eprintln!("{line}");
            }
            (last_status, last_poses) = (Instant::now(), poses);
        }
    }
    Ok(())
}

fn print_summary(r: &serde_json::Value) {
    let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    let fr = &r["frames"];
    println!(
        "skelstream run `{}`: {} frames published, {} poses, {} dropped, {} errors",
        r["pipeline"].as_str().unwrap_or(""),
        fr["published"],
        fr["processed"],
        fr["dropped"],
        fr["errors"]
    );
    println!(
        "{:<22} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "latency (µs)", "p50", "p90", "p99", "p99.9", "max"
    );
    let l = &r["latency_us"];
    let rows = [
        "source",
        "source_to_distmap",
        "distmap",
        "distmap_to_skeleton",
        "skeleton",
        "skeleton_to_tracker",
        "tracker",
        "end_to_end",
    ];
    for k in rows {
        let q = &l[k];
        println!(
            "{k:<22} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
            f(&q["p50"]),
            f(&q["p90"]),
            f(&q["p99"]),
            f(&q["p999"]),
            f(&q["max"])
        );
    }
    let a = &r["accuracy"];
    if !a.is_null() {
        println!(
            "accuracy: joint RMSE {:.3}°, effector error median {:.3} px (p95 {:.3}), tracked {:.1} % of poses",
            f(&a["joint_rmse_deg"]),
            f(&a["effector_error_px"]["median"]),
            f(&a["effector_error_px"]["p95"]),
            100.0 * f(&a["tracked_fraction"])
        );
    }
}
