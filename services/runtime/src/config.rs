//! The pipeline config: one TOML file read by the launcher and by every
//! stage (the launcher hands its resolved copy to its children), typed with
//! serde, unknown keys refused, every value validated with the field named.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use skelstream_model::Model;
use skelstream_protocol::{StageId, check_pipeline_name};

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("config {path}: {why}")]
    Read { path: String, why: String },
    #[error("config: {0}")]
    Toml(String),
    #[error("config field `{field}`: {why}")]
    Field { field: String, why: String },
}

/// The largest `budget_us`: 10 s.
pub const MAX_BUDGET_US: u64 = 10_000_000;

fn bad(field: impl Into<String>, why: impl Into<String>) -> ConfigError {
    ConfigError::Field {
        field: field.into(),
        why: why.into(),
    }
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PipelineConfig {
    pub pipeline: Pipeline,
    pub source: skelstream_source::Params,
    pub distmap: skelstream_distmap::Params,
    pub skeleton: skelstream_skeleton::Params,
    pub tracker: skelstream_tracker::track::TrackConfig,
    pub launcher: Launcher,
    pub metrics: Metrics,
    pub bridge: Bridge,
}

/// The Zenoh bridge, started by the launcher as a fifth supervised
/// process when enabled.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Bridge {
    pub enabled: bool,
    /// Zenoh endpoints to connect to and to listen on (`tcp/host:port`).
    pub connect: Vec<String>,
    pub listen: Vec<String>,
    /// A Zenoh config file (JSON5); the endpoints above are added to it.
    pub zenoh_config: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Pipeline {
    /// The prefix of every service name: `<name>/frames`, ...
    pub name: String,
    /// The articulated model: a preset or a TOML file. The synthetic
    /// source renders it and the tracker fits it.
    pub model: String,
    pub width: u32,
    pub height: u32,
    /// The largest frame the shared memory is sized for (default: the
    /// frame size). A bigger frame is refused and counted.
    pub max_width: u32,
    pub max_height: u32,
    /// Frames per second of the synthetic and image sources (the y4m source
    /// goes at the rate of its input unless `source.pace` is set).
    pub fps: f64,
    /// Stop after this many frames (0: run until stopped).
    pub frames: u64,
    /// Subscribers beside the next stage that each stage topic admits
    /// (recorders, viewers, Python clients reading frames, distance maps or
    /// skeletons). Each costs three frames of shared memory per topic; 0
    /// is the fastest at large frames.
    pub consumers: u32,
    /// The iceoryx2 resource prefix (files in /dev/shm and /tmp/iceoryx2):
    /// a test or a deployment isolates its shared memory by changing it.
    pub ipc_prefix: String,
    /// Time budgets per frame for a camera or a file (the y4m and images
    /// sources): `auto` gives the skeleton and the tracker a share of the
    /// frame period ([`PipelineConfig::auto_budgets`]) unless their
    /// `budget_us` says otherwise; `none` leaves every budget as
    /// configured (0: none). The synthetic source gets none either way.
    pub budgets: Budgets,
}

/// See [`Pipeline::budgets`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Budgets {
    #[default]
    Auto,
    None,
}

/// The skeleton's and the tracker's shares of the frame period under
/// `budgets = "auto"`: 6 and 3 ms at 60 fps, what keeps a 1280×720 real
/// clip at 0 % dropped on one core with the distance map's 3–4 ms and the
/// source's ~1 ms (README, "A time budget per frame").
pub const AUTO_SHARES: [(StageId, f64); 2] = [(StageId::Skeleton, 0.36), (StageId::Tracker, 0.18)];
const _: () = assert!(matches!(AUTO_SHARES[0].0, StageId::Skeleton));
const _: () = assert!(matches!(AUTO_SHARES[1].0, StageId::Tracker));

impl Default for Pipeline {
    fn default() -> Self {
        Pipeline {
            name: "skelstream".into(),
            model: "arm3".into(),
            width: 640,
            height: 480,
            max_width: 0,
            max_height: 0,
            fps: 60.0,
            frames: 0,
            consumers: 3,
            ipc_prefix: crate::ipc::DEFAULT_PREFIX.into(),
            budgets: Budgets::Auto,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Launcher {
    /// Per process (`[launcher.stage.tracker]`, ...; names as in
    /// `StageId`): its CPU and its binary.
    pub stage: BTreeMap<String, StageLaunch>,
    /// First restart delay after a crash, doubled on each crash in a row
    /// up to `restart_max_ms`.
    pub restart_backoff_ms: u64,
    pub restart_max_ms: u64,
    /// How long a stage gets to exit after SIGTERM before SIGKILL.
    pub stop_timeout_ms: u64,
    /// A stage that shows no sign of life (no metrics, not even its
    /// heartbeat, sent every quarter of this) for this long is hung: it is
    /// killed and restarted.
    pub hang_timeout_ms: u64,
    /// The stages' scheduling policy: `normal` (the kernel's fair
    /// scheduler), or a real-time one, `fifo` or `rr`, at each stage's
    /// `priority`. Only a stage's working thread runs at it; the launcher,
    /// its watchdog, the metrics and the y4m reader stay normal.
    pub scheduling: Scheduling,
    /// Refuse to start (exit 2) when the real-time policy cannot be had;
    /// otherwise the launcher says so in one line and runs the stages at
    /// normal priority.
    pub require_realtime: bool,
    /// CPU time a real-time stage may use without blocking before the
    /// kernel stops it (RLIMIT_RTTIME: SIGXCPU, then SIGKILL 100 ms
    /// later), so that a runaway stage cannot freeze its core; the
    /// launcher then restarts it.
    pub realtime_limit_ms: u64,
    /// Lock the stages' memory (`mlockall`, current and future pages), so
    /// that no page of theirs is paged out or faulted in on the hot path.
    /// Every stage prefaults its shared memory and stack at start anyway;
    /// this also covers what it maps later. Needs `CAP_IPC_LOCK` or a
    /// large enough `RLIMIT_MEMLOCK`; refused like the real-time policy
    /// (one line and unlocked, or an error with `require_realtime`).
    pub lock_memory: bool,
    /// Prefault at start (the default): each stage touches its shared
    /// memory, stack and scratch buffers once before the first frame.
    /// `false` only to measure what that saves (`bench/`).
    pub prefault: bool,
}

/// A scheduling policy (`sched(7)`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scheduling {
    #[default]
    Normal,
    Fifo,
    Rr,
}

impl Scheduling {
    pub fn name(self) -> &'static str {
        match self {
            Scheduling::Normal => "normal",
            Scheduling::Fifo => "fifo",
            Scheduling::Rr => "rr",
        }
    }
}

/// Frames of more pixels than this (1280×720) spread the stages over two
/// CPUs by default ([`default_cpu`]).
pub const SPREAD_ABOVE_PIXELS: usize = 1280 * 720;

/// The CPU of a stage whose `[launcher.stage.<name>] cpu` is not set, for
/// frames of `pixels` on a machine of `cores` CPUs: the last CPU, but for
/// the distance map above [`SPREAD_ABOVE_PIXELS`], which goes to the first.
/// On one core the stages take turns with each frame: at 1280×720 that
/// keeps up with a real clip at 60 fps and is quicker than two cores (the
/// hop across cores and the map's 3.7 MB read from the other core's
/// cache); at 1920×1080 it does not (Big Buck Bunny scaled up: 18.7 %
/// dropped on one core, 0.07 % with the map on a core of its own; the
/// figures in bench/README.md, "Both cores").
pub fn default_cpu(stage: StageId, pixels: usize, cores: usize) -> usize {
    let last = cores.saturating_sub(1);
    if stage == StageId::Distmap && cores >= 2 && pixels > SPREAD_ABOVE_PIXELS {
        0
    } else {
        last
    }
}

/// The CPU for a helper of a stage on CPU `own`, of `cores`: the one
/// before it (the second, for the first); None on one CPU.
pub fn helper_cpu_beside(own: usize, cores: usize) -> Option<usize> {
    match own {
        0 if cores >= 2 => Some(1),
        0 => None,
        c => Some(c - 1),
    }
}

/// The CPU beside `own` ([`helper_cpu_beside`]) when none of
/// `stage_cpus` is on it: where a stage's background thread goes.
pub fn free_cpu_beside(
    own: usize,
    cores: usize,
    mut stage_cpus: impl Iterator<Item = Option<usize>>,
) -> Option<usize> {
    let c = helper_cpu_beside(own, cores)?;
    stage_cpus.all(|s| s != Some(c)).then_some(c)
}

/// The distance map's threads when `[distmap] threads` is 0: 2 when its
/// helper has a CPU (`helper_cpu`) on which no stage runs (`stage_cpus`),
/// else 1. On two CPUs that is up to 1280×720, where the stages share the
/// last CPU and the first is free; above, the distance map has the first
/// to itself and a helper would take the last from the other stages
/// (Big Buck Bunny at 1920×1080: 12.5 % of frames dropped with it, 3 %
/// without; bench/README.md, "Both cores").
pub fn default_distmap_threads(
    helper_cpu: Option<usize>,
    mut stage_cpus: impl Iterator<Item = Option<usize>>,
) -> usize {
    match helper_cpu {
        Some(c) if stage_cpus.all(|s| s != Some(c)) => 2,
        _ => 1,
    }
}

/// How the launcher starts one process.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StageLaunch {
    /// The CPU it is pinned to; -1 leaves it unpinned. Absent: the last
    /// CPU ([`default_cpu`]). The stages work one after the other on each
    /// frame, and a wake-up on the same core is cheaper than across cores
    /// (measured in bench/README.md), which leaves the other cores to the
    /// launcher and the consumers; but above 1280×720 one core no longer
    /// holds a real frame's work at 60 fps, and the distance map goes to
    /// the first CPU.
    pub cpu: Option<i32>,
    /// Another binary (a build of your own, or a test fixture); by default
    /// `skelstream-<stage>` beside the `skelstream` binary.
    pub binary: Option<String>,
    /// Its real-time priority (1-99) under `launcher.scheduling = "fifo"`
    /// or `"rr"`. Absent: each stage above the one before it (source 10,
    /// distmap 20, skeleton 30, tracker 40), so that a frame in flight
    /// finishes before the next one starts.
    pub priority: Option<i32>,
}

impl Default for Launcher {
    fn default() -> Self {
        Launcher {
            stage: BTreeMap::new(),
            restart_backoff_ms: 100,
            restart_max_ms: 3000,
            stop_timeout_ms: 2000,
            hang_timeout_ms: 5000,
            scheduling: Scheduling::Normal,
            require_realtime: false,
            realtime_limit_ms: 500,
            lock_memory: false,
            prefault: true,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Metrics {
    /// Prometheus text over HTTP on this address (empty: off; a bare port
    /// means 127.0.0.1).
    pub addr: String,
    /// How often a busy stage publishes its metrics.
    pub interval_ms: u64,
}

impl Default for Metrics {
    fn default() -> Self {
        Metrics {
            addr: String::new(),
            interval_ms: 250,
        }
    }
}

pub const MAX_SIDE: u32 = 8192;

impl PipelineConfig {
    /// Parses a config; an error names the field it is about (the path
    /// of keys, by serde_path_to_error).
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let flat = |e: &dyn std::fmt::Display| e.to_string().trim().replace('\n', " ");
        let de = toml::Deserializer::parse(text).map_err(|e| ConfigError::Toml(flat(&e)))?;
        serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let why = flat(e.inner());
            if path.is_empty() || path == "." {
                ConfigError::Toml(why)
            } else {
                ConfigError::Field { field: path, why }
            }
        })
    }

    pub fn read(path: &str) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
            path: path.into(),
            why: e.to_string(),
        })?;
        Self::from_toml(&text).map_err(|e| ConfigError::Read {
            path: path.into(),
            why: e.to_string(),
        })
    }

    /// Under `budgets = "auto"`, with a y4m or images source: gives each
    /// stage of [`AUTO_SHARES`] whose `budget_us` is 0 its share of the
    /// frame period, the period of the y4m stream's own rate (its header's
    /// `F`, unless `source.pace` holds it to `pipeline.fps`) or else of
    /// `pipeline.fps`. Returns the budgets it set, µs, for the log.
    pub fn auto_budgets(&mut self) -> Vec<(StageId, u64)> {
        use skelstream_source::SourceKind;
        if self.pipeline.budgets == Budgets::None || self.source.kind == SourceKind::Synthetic {
            return Vec::new();
        }
        let period_us = 1e6 / self.frame_rate();
        let mut set = Vec::new();
        let budgets = [&mut self.skeleton.budget_us, &mut self.tracker.budget_us];
        for ((s, share), b) in AUTO_SHARES.into_iter().zip(budgets) {
            if *b == 0 {
                *b = ((period_us * share).round() as u64).clamp(1, MAX_BUDGET_US);
                set.push((s, *b));
            }
        }
        set
    }

    /// The frames' rate: a y4m stream's own (its header's, unless held to
    /// `pipeline.fps` by `pace`), else `pipeline.fps`.
    pub fn frame_rate(&self) -> f64 {
        use skelstream_source::SourceKind;
        let stream_fps = match self.source.kind {
            SourceKind::Y4m if !self.source.pace => {
                skelstream_source::y4m::parse_header(self.source.stream_header.as_bytes())
                    .ok()
                    .and_then(|h| h.fps)
            }
            _ => None,
        };
        stream_fps
            .filter(|f| f.is_finite() && *f > 0.0)
            .unwrap_or(self.pipeline.fps)
    }

    /// Stage `s`'s time budget per frame, µs (`[<stage>] budget_us`; 0:
    /// none).
    pub fn budget_us(&self, s: StageId) -> u64 {
        match s {
            StageId::Source => self.source.budget_us,
            StageId::Distmap => self.distmap.budget_us,
            StageId::Skeleton => self.skeleton.budget_us,
            StageId::Tracker => self.tracker.budget_us,
            _ => 0,
        }
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a config always serialises")
    }

    /// Checks the pipeline's name and resource prefix alone (they name
    /// files: the launcher checks them before it takes its lock).
    pub fn check_names(&self) -> Result<(), ConfigError> {
        let p = &self.pipeline;
        check_pipeline_name(&p.name).map_err(|e| bad("pipeline.name", e.to_string()))?;
        let prefix_ok = !p.ipc_prefix.is_empty()
            && p.ipc_prefix.len() <= 32
            && p.ipc_prefix
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if !prefix_ok {
            return Err(bad(
                "pipeline.ipc_prefix",
                format!(
                    "{:?} must be 1 to 32 characters of A-Z a-z 0-9 _ -",
                    p.ipc_prefix
                ),
            ));
        }
        Ok(())
    }

    /// Fills the defaults that depend on other fields and checks every
    /// value; the error names the field.
    pub fn validate(&mut self) -> Result<(), ConfigError> {
        self.check_names()?;
        let p = &mut self.pipeline;
        if p.model.is_empty() {
            return Err(bad("pipeline.model", "must name a preset or a file"));
        }
        for (field, v) in [("pipeline.width", p.width), ("pipeline.height", p.height)] {
            if !(16..=MAX_SIDE).contains(&v) {
                return Err(bad(field, format!("{v} is outside 16..={MAX_SIDE}")));
            }
        }
        if p.max_width == 0 {
            p.max_width = p.width;
        }
        if p.max_height == 0 {
            p.max_height = p.height;
        }
        for (field, v, min) in [
            ("pipeline.max_width", p.max_width, p.width),
            ("pipeline.max_height", p.max_height, p.height),
        ] {
            if v < min || v > MAX_SIDE {
                return Err(bad(
                    field,
                    format!("{v} must be within the frame size {min}..={MAX_SIDE}"),
                ));
            }
        }
        if !(p.fps.is_finite() && p.fps > 0.0 && p.fps <= 10_000.0) {
            return Err(bad(
                "pipeline.fps",
                format!("{} must be finite and in (0, 10000]", p.fps),
            ));
        }
        if p.consumers > 16 {
            return Err(bad(
                "pipeline.consumers",
                format!("{} is more than 16", p.consumers),
            ));
        }
        let model = Model::load(&p.model).map_err(|e| bad("pipeline.model", e.to_string()))?;
        self.source
            .validate()
            .map_err(|e| bad(format!("source.{}", e.field), e.why))?;
        if self.source.kind == skelstream_source::SourceKind::Synthetic {
            skelstream_source::synthetic::Trajectory::of(
                self.source.motion,
                &model,
                &self.source.style(),
                self.source.seed,
            )
            .map_err(|e| bad("source.motion", e))?;
        }
        self.distmap
            .validate()
            .map_err(|e| bad(format!("distmap.{}", e.field), e.why))?;
        self.skeleton.validate().map_err(|e| match e {
            skelstream_skeleton::SkeletonError::Parameter { name, value, why } => {
                bad(format!("skeleton.{name}"), format!("{value} {why}"))
            }
            e => bad("skeleton", e.to_string()),
        })?;
        self.tracker
            .validate()
            .map_err(|e| bad(format!("tracker.{}", e.field), e.why))?;
        for s in StageId::STAGES {
            let b = self.budget_us(s);
            if b > MAX_BUDGET_US {
                return Err(bad(
                    format!("{}.budget_us", s.name()),
                    format!("{b} µs is more than {MAX_BUDGET_US} (10 s): 0 for no budget"),
                ));
            }
        }
        let cores = crate::process::cpu_count() as i32;
        for (name, launch) in &self.launcher.stage {
            let field = |f| format!("launcher.stage.{name}.{f}");
            if StageId::from_name(name).is_none() {
                let names: Vec<_> = StageId::ALL.iter().map(|s| s.name()).collect();
                return Err(bad(
                    format!("launcher.stage.{name}"),
                    format!("not a process of the pipeline ({})", names.join(", ")),
                ));
            }
            if let Some(c) = launch.cpu
                && (c < -1 || c >= cores)
            {
                return Err(bad(
                    field("cpu"),
                    format!("CPU {c} does not exist on this machine (0..{cores}, or -1)"),
                ));
            }
            if let Some(b) = &launch.binary
                && !std::path::Path::new(b).is_file()
            {
                return Err(bad(field("binary"), format!("{b} is not a file")));
            }
            if let Some(p) = launch.priority
                && !(1..=99).contains(&p)
            {
                return Err(bad(field("priority"), format!("{p} is not in 1..=99")));
            }
        }
        let l = &self.launcher;
        if l.restart_backoff_ms == 0 || l.restart_max_ms < l.restart_backoff_ms {
            return Err(bad(
                "launcher.restart_backoff_ms",
                "must be > 0 and <= launcher.restart_max_ms",
            ));
        }
        if l.stop_timeout_ms == 0 {
            return Err(bad("launcher.stop_timeout_ms", "must be > 0"));
        }
        if !(10..=60_000).contains(&l.realtime_limit_ms) {
            return Err(bad("launcher.realtime_limit_ms", "must be in 10..=60000"));
        }
        if !(1000..=3_600_000).contains(&l.hang_timeout_ms)
            || l.hang_timeout_ms < 4 * self.metrics.interval_ms
        {
            return Err(bad(
                "launcher.hang_timeout_ms",
                "must be in 1000..=3600000 and at least 4 × metrics.interval_ms",
            ));
        }
        for e in self.bridge.connect.iter().chain(&self.bridge.listen) {
            let ok = e.strip_prefix("tcp/").is_some_and(|a| {
                a.rsplit_once(':')
                    .is_some_and(|(_, p)| p.parse::<u16>().is_ok())
            });
            if !ok {
                return Err(bad(
                    "bridge.connect",
                    format!("endpoint {e:?}: expected tcp/HOST:PORT (this build speaks TCP)"),
                ));
            }
        }
        if !self.bridge.zenoh_config.is_empty()
            && !std::path::Path::new(&self.bridge.zenoh_config).is_file()
        {
            return Err(bad(
                "bridge.zenoh_config",
                format!("{} is not a file", self.bridge.zenoh_config),
            ));
        }
        if !(10..=60_000).contains(&self.metrics.interval_ms) {
            return Err(bad("metrics.interval_ms", "must be in 10..=60000"));
        }
        // A bare port means loopback: nothing listens beyond the host
        // unless an address says so.
        if let Ok(port) = self.metrics.addr.parse::<u16>() {
            self.metrics.addr = format!("127.0.0.1:{port}");
        }
        if !self.metrics.addr.is_empty()
            && self.metrics.addr.parse::<std::net::SocketAddr>().is_err()
        {
            return Err(bad(
                "metrics.addr",
                format!(
                    "{:?} is not an address like 127.0.0.1:9464",
                    self.metrics.addr
                ),
            ));
        }
        Ok(())
    }

    /// How often an idle stage publishes its metrics, as a sign of life.
    pub fn heartbeat_ns(&self) -> u64 {
        self.launcher.hang_timeout_ms * 1_000_000 / 4
    }

    /// How the launcher starts `stage`.
    pub fn launch_of(&self, stage: StageId) -> StageLaunch {
        self.launcher
            .stage
            .get(stage.name())
            .cloned()
            .unwrap_or_default()
    }

    /// A stage's real-time priority (see [`StageLaunch::priority`]); None
    /// for a process that is not a stage (the bridge).
    pub fn priority_of(&self, stage: StageId) -> Option<i32> {
        if !stage.is_stage() {
            return None;
        }
        Some(
            self.launch_of(stage)
                .priority
                .unwrap_or(10 * (stage.index() as i32 + 1)),
        )
    }

    /// The CPU a stage is pinned to, if any.
    pub fn cpu_of(&self, stage: StageId) -> Option<usize> {
        match self.launch_of(stage).cpu {
            Some(c) => usize::try_from(c).ok(),
            None => Some(default_cpu(
                stage,
                self.max_frame_pixels(),
                crate::process::cpu_count(),
            )),
        }
    }

    /// The distance map's threads: `[distmap] threads`, or when it is 0,
    /// [`default_distmap_threads`].
    pub fn distmap_threads(&self) -> usize {
        match self.distmap.threads {
            0 => default_distmap_threads(
                self.distmap_helper_cpu(),
                StageId::STAGES.iter().map(|&s| self.cpu_of(s)),
            ),
            n => n as usize,
        }
    }

    /// The CPU of the distance map's helper thread: the one before the
    /// stage's own (the second, when the stage is on the first); None
    /// when the stage is not pinned, or on one CPU.
    pub fn distmap_helper_cpu(&self) -> Option<usize> {
        helper_cpu_beside(self.cpu_of(StageId::Distmap)?, crate::process::cpu_count())
    }

    /// The CPU of the tracker's search thread: with `[tracker]
    /// search_thread` and a budget, the one beside the tracker's
    /// ([`helper_cpu_beside`]) when no stage runs on it (there, at idle
    /// priority, it takes only what the stages and the distance map's
    /// helper leave; on a stage's CPU, the kernel would still give it a
    /// slice of a few ms now and then, in the middle of a frame). None:
    /// no search thread.
    pub fn tracker_search_cpu(&self) -> Option<usize> {
        if !self.tracker.search_thread || self.tracker.budget_us == 0 {
            return None;
        }
        free_cpu_beside(
            self.cpu_of(StageId::Tracker)?,
            crate::process::cpu_count(),
            StageId::STAGES.iter().map(|&s| self.cpu_of(s)),
        )
    }

    /// Bytes of the largest frame.
    pub fn max_frame_pixels(&self) -> usize {
        self.pipeline.max_width as usize * self.pipeline.max_height as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        match PipelineConfig::from_toml(text) {
            Err(e) => e.to_string(),
            Ok(mut c) => c.validate().unwrap_err().to_string(),
        }
    }

    #[test]
    fn defaults_validate_and_round_trip() {
        let mut c = PipelineConfig::default();
        c.validate().unwrap();
        assert_eq!(c.pipeline.max_width, 640);
        let back = PipelineConfig::from_toml(&c.to_toml()).unwrap();
        assert_eq!(back, c);
    }

    /// A camera or a file gets budgets from its frame period (the y4m
    /// header's rate first), an explicit budget stays, `budgets = "none"`
    /// and the synthetic source get none. Seen failing with the shares of
    /// the two stages swapped and with the header's rate ignored.
    #[test]
    fn a_camera_or_a_file_gets_budgets_from_its_frame_period() {
        let budgets = |toml: &str, header: &str| {
            let mut c = PipelineConfig::from_toml(toml).unwrap();
            c.source.stream_header = header.into();
            c.auto_budgets();
            (
                c.budget_us(StageId::Skeleton),
                c.budget_us(StageId::Tracker),
                c.budget_us(StageId::Distmap),
            )
        };
        let y4m = "[source]\nkind = \"y4m\"\n";
        assert_eq!(budgets(y4m, ""), (6000, 3000, 0), "60 fps");
        assert_eq!(budgets(y4m, "YUV4MPEG2 W64 H48 F30:1"), (12000, 6000, 0));
        assert_eq!(budgets(y4m, "YUV4MPEG2 W64 H48 F25:1"), (14400, 7200, 0));
        let paced = format!("{y4m}pace = true\n[pipeline]\nfps = 30.0\n");
        assert_eq!(budgets(&paced, "YUV4MPEG2 W64 H48 F60:1"), (12000, 6000, 0));
        let explicit = format!("{y4m}[tracker]\nbudget_us = 4000\n");
        assert_eq!(budgets(&explicit, ""), (6000, 4000, 0));
        let none = format!("{y4m}[pipeline]\nbudgets = \"none\"\n");
        assert_eq!(budgets(&none, ""), (0, 0, 0));
        let images = "[source]\nkind = \"images\"\n[pipeline]\nfps = 120.0\n";
        assert_eq!(budgets(images, ""), (3000, 1500, 0));
        assert_eq!(budgets("", ""), (0, 0, 0), "the synthetic source");
        assert!(err("[pipeline]\nbudgets = \"some\"").contains("budgets"));
    }

    #[test]
    fn errors_name_the_field() {
        assert!(err("[pipeline]\nfsp = 3").contains("fsp"));
        assert!(err("[pipeline]\nfps = -1.0").contains("pipeline.fps"));
        assert!(err("[pipeline]\nfps = nan").contains("pipeline.fps"));
        assert!(err("[pipeline]\nname = \"a/b\"").contains("pipeline.name"));
        assert!(err("[pipeline]\nwidth = 4").contains("pipeline.width"));
        assert!(err("[source]\nthreshold = \"mean\"").contains("source.threshold"));
        assert!(err("[source]\nkind = \"webcam\"").contains("webcam"));
        assert!(err("[skeleton]\nmethod = \"x\"").contains("skeleton.method"));
        assert!(err("[distmap]\nmethod = \"x\"").contains("distmap.method"));
        assert!(err("[distmap]\nthreads = 3").contains("`distmap.threads`: 3 is not 0"));
        assert!(err("[skeleton]\ntolerance = -1.0").contains("skeleton.tolerance"));
        assert!(err("[tracker]\ngate_px = 0.0").contains("tracker.gate_px"));
        assert!(err("[tracker]\ngate = 3.0").contains("gate"));
        assert!(err("[source]\nradius = 0.1").contains("source.radius"));
        assert!(err("[pipeline]\nmodel = \"arm9\"").contains("pipeline.model"));
        assert!(err("[launcher.stage.tracker]\ncpu = 4096").contains("launcher.stage.tracker.cpu"));
        assert!(err("[launcher.stage.tracer]\ncpu = 0").contains("launcher.stage.tracer"));
        assert!(err("[source]\nmotion = \"dance\"").contains("dance"));
        // The choreography moves the stick figure's joints: refused for a
        // model without them, before any stage starts.
        let arm3 = err("[source]\nmotion = \"crossing\"");
        assert!(
            arm3.contains("source.motion") && arm3.contains("arm3"),
            "{arm3}"
        );
        let mut stick = PipelineConfig::from_toml(
            "[pipeline]\nmodel = \"stick-figure\"\n[source]\nmotion = \"crossing\"",
        )
        .unwrap();
        stick.validate().unwrap();
        // A camera draws no figure: its motion is not the source's to check.
        PipelineConfig::from_toml("[source]\nkind = \"y4m\"\nmotion = \"crossing\"")
            .unwrap()
            .validate()
            .unwrap();
    }

    /// Above 1280×720 the distance map goes to the first CPU, every other
    /// process stays on the last; at 1280×720 and below, and on one core,
    /// all stay together. Seen failing with `>=` for `>` (1280×720 spread)
    /// and with the tracker moved instead of the map.
    #[test]
    fn the_distance_map_takes_a_helper_on_a_cpu_no_stage_uses() {
        let on = |pixels: usize, cores: usize| {
            let cpus: Vec<usize> = StageId::STAGES
                .iter()
                .map(|&s| default_cpu(s, pixels, cores))
                .collect();
            let helper = helper_cpu_beside(default_cpu(StageId::Distmap, pixels, cores), cores);
            default_distmap_threads(helper, cpus.into_iter().map(Some))
        };
        let (small, hd, big) = (640 * 480, 1280 * 720, 1920 * 1080);
        assert_eq!(on(small, 2), 2, "640x480 on two CPUs: the first is free");
        assert_eq!(on(hd, 2), 2, "1280x720 on two CPUs");
        assert_eq!(
            on(big, 2),
            1,
            "1920x1080 on two: the helper would share the others' CPU"
        );
        assert_eq!(on(big, 4), 2, "1920x1080 on four: CPU 1 is free");
        assert_eq!(on(small, 1), 1, "one CPU");
        // A stage placed on the helper's CPU keeps the map on one thread.
        assert_eq!(
            default_distmap_threads(Some(0), [Some(1), Some(0)].into_iter()),
            1
        );
        assert_eq!(default_distmap_threads(None, [Some(1)].into_iter()), 1);
    }

    /// The tracker's search thread: on the CPU beside the tracker's when
    /// no stage uses it, with a budget and `search_thread` (mutation seen
    /// failing: the stages' CPUs not checked, 1920x1080 on two CPUs then
    /// putting it beside the distance map).
    #[test]
    fn the_search_thread_takes_a_cpu_no_stage_uses() {
        let on = |pixels: usize, cores: usize| {
            let cpus: Vec<usize> = StageId::STAGES
                .iter()
                .map(|&s| default_cpu(s, pixels, cores))
                .collect();
            let own = default_cpu(StageId::Tracker, pixels, cores);
            free_cpu_beside(own, cores, cpus.into_iter().map(Some))
        };
        assert_eq!(on(640 * 480, 2), Some(0), "640x480 on two CPUs");
        assert_eq!(on(1280 * 720, 2), Some(0), "1280x720 on two CPUs");
        assert_eq!(on(1920 * 1080, 2), None, "1920x1080: the map is on CPU 0");
        assert_eq!(on(1920 * 1080, 4), Some(2), "1920x1080 on four");
        assert_eq!(on(640 * 480, 1), None, "one CPU");
        let mut c = PipelineConfig::default();
        c.tracker.budget_us = 0;
        assert_eq!(c.tracker_search_cpu(), None, "no budget: no search thread");
        c.tracker.budget_us = 3000;
        c.tracker.search_thread = false;
        assert_eq!(c.tracker_search_cpu(), None, "search_thread = false");
    }

    #[test]
    fn large_frames_put_the_distance_map_on_a_cpu_of_its_own() {
        let big = 1920 * 1080;
        for s in StageId::ALL {
            let want = if s == StageId::Distmap { 0 } else { 1 };
            assert_eq!(default_cpu(s, big, 2), want, "{s:?} at 1920x1080");
            assert_eq!(default_cpu(s, 1280 * 720, 2), 1, "{s:?} at 1280x720");
            assert_eq!(default_cpu(s, 640 * 480, 4), 3, "{s:?} at 640x480");
            assert_eq!(default_cpu(s, big, 1), 0, "{s:?} on one core");
        }
        let mut c = PipelineConfig::default();
        (c.pipeline.max_width, c.pipeline.max_height) = (1920, 1080);
        c.launcher.stage.insert(
            "distmap".into(),
            StageLaunch {
                cpu: Some(-1),
                ..Default::default()
            },
        );
        assert_eq!(c.cpu_of(StageId::Distmap), None, "an explicit -1 is kept");
        assert!(err("[bogus]\n").contains("bogus"));
        assert!(err("[skeleton]\nbudget_us = 20000000").contains("skeleton.budget_us"));
        let c =
            PipelineConfig::from_toml("[distmap]\nbudget_us = 3000\n[tracker]\nbudget_us = 4000")
                .unwrap();
        assert_eq!(c.budget_us(StageId::Distmap), 3000);
        assert_eq!(c.budget_us(StageId::Tracker), 4000);
        assert_eq!(c.budget_us(StageId::Source), 0);
    }

    #[test]
    fn threshold_is_a_level_and_otsu_a_silhouette_method() {
        let c = PipelineConfig::from_toml("[source]\nthreshold = 100").unwrap();
        // The method names are the algorithms' own.
        let c2 = PipelineConfig::from_toml("[distmap]\nmethod = \"chamfer-5-7-11\"").unwrap();
        assert_eq!(c2.distmap.method, skelstream_distmap::Method::Chamfer5711);
        assert_eq!(c.source.level(), 100);
        // The older spelling is refused, pointing to the new one.
        let e = err("[source]\nthreshold = \"otsu\"");
        assert!(
            e.contains("source.threshold") && e.contains("silhouette = \"otsu\""),
            "{e}"
        );
        let c = PipelineConfig::from_toml(
            "[source]\nsilhouette = \"background\"\n[source.background]\nbootstrap_frames = 12\n[source.cleanup]\nmin_area = 50\n",
        )
        .unwrap();
        assert_eq!(
            c.source.silhouette,
            skelstream_source::Silhouette::Background
        );
        assert_eq!(c.source.background.bootstrap_frames, 12);
        // Given keys win, absent ones take the method's defaults.
        let clean = c.source.cleanup();
        assert_eq!(clean.min_area, 50);
        assert_eq!(
            clean.close_radius,
            skelstream_source::CleanupParams::BACKGROUND.close_radius
        );
        assert!(
            err("[source.background]\nlearning_rate = 0")
                .contains("source.background.learning_rate")
        );
        assert!(err("[source.background]\nbogus = 1").contains("bogus"));
        assert!(err("[source]\nsilhouette = \"mog\"").contains("mog"));
    }
}
