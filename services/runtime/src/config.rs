//! The pipeline config: one TOML file read by the launcher and by every
//! stage (the launcher hands its resolved copy to its children), typed with
//! serde, unknown keys refused, every value validated with the field named.

use serde::{Deserialize, Serialize};

use protocol::check_pipeline_name;

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("config {path}: {why}")]
    Read { path: String, why: String },
    #[error("config: {0}")]
    Toml(String),
    #[error("config field `{field}`: {why}")]
    Field { field: &'static str, why: String },
}

fn bad(field: &'static str, why: impl Into<String>) -> ConfigError {
    ConfigError::Field {
        field,
        why: why.into(),
    }
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PipelineConfig {
    pub pipeline: Pipeline,
    pub source: Source,
    pub distmap: Distmap,
    pub skeleton: Skeleton,
    pub tracker: Tracker,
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
}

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
            ipc_prefix: "iox2_".into(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SourceKind {
    Synthetic,
    Images,
    Y4m,
}

impl std::str::FromStr for SourceKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "synthetic" => Ok(SourceKind::Synthetic),
            "images" => Ok(SourceKind::Images),
            "y4m" => Ok(SourceKind::Y4m),
            _ => Err(format!(
                "unknown source `{s}` (expected synthetic, images or y4m)"
            )),
        }
    }
}

/// A gray level, or "otsu".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Threshold {
    Level(u8),
    Named(String),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Source {
    pub kind: SourceKind,
    /// Seed of the synthetic trajectory and limb widths.
    pub seed: u64,
    /// Synthetic: limb radius at rest (px), relative width breathing, and
    /// the probability of flipping an outline pixel.
    pub radius: f64,
    pub width_variation: f64,
    pub boundary_noise: f64,
    /// Images: a directory, or a file pattern with `*` and `?` in its last
    /// component; read in name order.
    pub path: String,
    /// Images: start again after the last file.
    pub looped: bool,
    /// Gray frames to silhouette: foreground is brighter than the
    /// threshold (a level 0–255, or "otsu"), or darker with `invert`.
    pub threshold: Threshold,
    pub invert: bool,
    /// y4m: hold the input to `pipeline.fps` instead of its own rate.
    pub pace: bool,
}

impl Default for Source {
    fn default() -> Self {
        Source {
            kind: SourceKind::Synthetic,
            seed: 42,
            radius: 8.0,
            width_variation: 0.15,
            boundary_noise: 0.0,
            path: String::new(),
            looped: false,
            threshold: Threshold::Named("otsu".into()),
            invert: false,
            pace: false,
        }
    }
}

impl Source {
    /// The fixed threshold, or None for Otsu.
    pub fn level(&self) -> Option<u8> {
        match self.threshold {
            Threshold::Level(l) => Some(l),
            Threshold::Named(_) => None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Distmap {
    /// A method name of `skelstream distmap` (edt, chamfer-3-4, ...).
    pub method: String,
}

impl Default for Distmap {
    fn default() -> Self {
        Distmap {
            method: "edt".into(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Skeleton {
    /// medial, zhang-suen or guo-hall.
    pub method: String,
    /// Spurs shorter than this (px) or than `prune_relative` × the radius at
    /// their junction are pruned.
    pub prune_min_length: f32,
    pub prune_relative: f32,
    /// Polyline tolerance (px).
    pub tolerance: f32,
}

impl Default for Skeleton {
    fn default() -> Self {
        Skeleton {
            method: "medial".into(),
            prune_min_length: 3.0,
            prune_relative: 1.5,
            tolerance: 1.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Tracker {
    /// Association gate (px) from frame to frame.
    pub gate_px: f64,
}

impl Default for Tracker {
    fn default() -> Self {
        Tracker { gate_px: 40.0 }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Launcher {
    /// The CPU of each stage (source, distmap, skeleton, tracker); -1 leaves
    /// a stage unpinned. Absent: every stage on the last CPU. The stages
    /// work one after the other on each frame, and a wake-up on the same
    /// core is cheaper than across cores (measured in bench/README.md),
    /// which leaves the other cores to the launcher and the consumers.
    pub cpus: Option<[i32; 4]>,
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
    /// Another binary for a stage (stage name → path), e.g. a build of
    /// your own or a test fixture; by default `skelstream-<stage>` beside
    /// the `skelstream` binary.
    pub binaries: std::collections::BTreeMap<String, String>,
}

impl Default for Launcher {
    fn default() -> Self {
        Launcher {
            cpus: None,
            restart_backoff_ms: 100,
            restart_max_ms: 3000,
            stop_timeout_ms: 2000,
            hang_timeout_ms: 5000,
            binaries: Default::default(),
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
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError::Toml(e.to_string().trim().replace('\n', " ")))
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

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a config always serialises")
    }

    /// Fills the defaults that depend on other fields and checks every
    /// value; the error names the field.
    pub fn validate(&mut self) -> Result<(), ConfigError> {
        let p = &mut self.pipeline;
        check_pipeline_name(&p.name).map_err(|e| bad("pipeline.name", e.to_string()))?;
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
        let s = &self.source;
        for (field, v, lo, hi) in [
            ("source.radius", s.radius, 0.5, 1000.0),
            ("source.width_variation", s.width_variation, 0.0, 0.9),
            ("source.boundary_noise", s.boundary_noise, 0.0, 1.0),
        ] {
            if !(v.is_finite() && v >= lo && v <= hi) {
                return Err(bad(
                    field,
                    format!("{v} must be finite and in [{lo}, {hi}]"),
                ));
            }
        }
        if let Threshold::Named(n) = &s.threshold
            && n != "otsu"
        {
            return Err(bad(
                "source.threshold",
                format!("{n:?}: expected a level 0-255 or \"otsu\""),
            ));
        }
        if s.kind == SourceKind::Images && s.path.is_empty() {
            return Err(bad(
                "source.path",
                "the images source needs a directory or a file pattern",
            ));
        }
        let k = &self.skeleton;
        if !["medial", "zhang-suen", "guo-hall"].contains(&k.method.as_str()) {
            return Err(bad(
                "skeleton.method",
                format!("`{}`: expected medial, zhang-suen or guo-hall", k.method),
            ));
        }
        for (field, v) in [
            ("skeleton.prune_min_length", k.prune_min_length),
            ("skeleton.prune_relative", k.prune_relative),
            ("skeleton.tolerance", k.tolerance),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(field, format!("{v} must be finite and >= 0")));
            }
        }
        if !(self.tracker.gate_px.is_finite() && self.tracker.gate_px > 0.0) {
            return Err(bad("tracker.gate_px", "must be finite and > 0"));
        }
        let cores = crate::process::cpu_count() as i32;
        for &c in self.launcher.cpus.iter().flatten() {
            if c < -1 || c >= cores {
                return Err(bad(
                    "launcher.cpus",
                    format!("CPU {c} does not exist on this machine (0..{cores}, or -1)"),
                ));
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
        if !(1000..=3_600_000).contains(&l.hang_timeout_ms)
            || l.hang_timeout_ms < 4 * self.metrics.interval_ms
        {
            return Err(bad(
                "launcher.hang_timeout_ms",
                "must be in 1000..=3600000 and at least 4 × metrics.interval_ms",
            ));
        }
        if let Some(k) = l
            .binaries
            .keys()
            .find(|k| !protocol::stage::NAMES.contains(&k.as_str()))
        {
            return Err(bad(
                "launcher.binaries",
                format!("`{k}` is not a stage (source, distmap, skeleton, tracker)"),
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

    /// The CPU a stage is pinned to, if any.
    pub fn cpu_of(&self, stage: usize) -> Option<usize> {
        match self.launcher.cpus {
            Some(c) => usize::try_from(c[stage]).ok(),
            None => Some(crate::process::cpu_count() - 1),
        }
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
        assert!(err("[launcher]\ncpus = [0, 0, 0, 99]").contains("launcher.cpus"));
        assert!(err("[bogus]\n").contains("bogus"));
    }

    #[test]
    fn threshold_reads_a_level_or_otsu() {
        let c = PipelineConfig::from_toml("[source]\nthreshold = 100").unwrap();
        assert_eq!(c.source.level(), Some(100));
        let c = PipelineConfig::from_toml("[source]\nthreshold = \"otsu\"").unwrap();
        assert_eq!(c.source.level(), None);
    }
}
