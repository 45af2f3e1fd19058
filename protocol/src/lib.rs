//! skelstream's shared-memory messages: the one place that fixes their
//! layout. Every process and client (Rust or Python) reads and writes
//! these types in iceoryx2 samples; no algorithm and no I/O lives here.
//!
//! Rules of the layout:
//! - every type is `#[repr(C)]`, made of fixed-size integers and floats
//!   only (any bit pattern is a valid value, so a reader never meets an
//!   invalid value, only out-of-range counts, which it must check);
//! - every type carries a versioned `#[type_name]`: bump its `/vN` when the
//!   layout changes, so that old and new processes refuse to connect
//!   instead of misreading each other;
//! - sizes and field offsets are asserted at compile time below, and the
//!   Python client checks its ctypes mirrors against the same numbers.
//!
//! Topics (services) of a pipeline live under its name: `<pipeline>/frames`,
//! `<pipeline>/distmap`, ... (see [`Topic`]). Beside each publish-subscribe
//! service an event service of the same name carries the wake-ups.

use core::mem::{offset_of, size_of};

use iceoryx2::prelude::ZeroCopySend;

/// Every process a pipeline's launcher supervises: the stages a frame goes
/// through, in data-flow order, then the optional processes. The one list
/// that placements, hops, reports and tests derive from: adding a stage or
/// an optional process is one entry here (and its arms below).
///
/// Its [`index`](StageId::index) is a stage's place in a [`Trace`] and in
/// [`StageMetrics::stage`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u32)]
pub enum StageId {
    Source = 0,
    Distmap = 1,
    Skeleton = 2,
    Tracker = 3,
    /// The Zenoh bridge: supervised like a stage, not a stage of the trace
    /// (its hop is from the tracker, its age taken when a pose leaves the
    /// host); started only when the config enables it.
    Bridge = 4,
}

/// How many stages a frame goes through: the stamps of a [`Trace`].
pub const STAGES: usize = 4;

impl StageId {
    /// Every supervised process, stages first.
    pub const ALL: [StageId; 5] = [
        StageId::Source,
        StageId::Distmap,
        StageId::Skeleton,
        StageId::Tracker,
        StageId::Bridge,
    ];
    /// The stages a frame goes through, in order.
    pub const STAGES: [StageId; STAGES] = [
        StageId::Source,
        StageId::Distmap,
        StageId::Skeleton,
        StageId::Tracker,
    ];
    /// The workers: the stages that wait for an input.
    pub const WORKERS: [StageId; STAGES - 1] =
        [StageId::Distmap, StageId::Skeleton, StageId::Tracker];

    pub const fn index(self) -> usize {
        self as usize
    }

    pub fn from_index(i: usize) -> Option<StageId> {
        Self::ALL.get(i).copied()
    }

    pub fn from_name(name: &str) -> Option<StageId> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    pub const fn name(self) -> &'static str {
        match self {
            StageId::Source => "source",
            StageId::Distmap => "distmap",
            StageId::Skeleton => "skeleton",
            StageId::Tracker => "tracker",
            StageId::Bridge => "bridge",
        }
    }

    /// Whether a frame goes through it (it has a stamp in the trace).
    pub const fn is_stage(self) -> bool {
        self.index() < STAGES
    }

    /// The stage before this one in the data flow.
    pub fn upstream(self) -> Option<StageId> {
        match self {
            StageId::Source => None,
            StageId::Bridge => Some(StageId::Tracker),
            s => Self::from_index(s.index() - 1),
        }
    }

    /// The topic it waits on.
    pub const fn input(self) -> Option<Topic> {
        match self {
            StageId::Source => None,
            StageId::Distmap => Some(Topic::Frames),
            StageId::Skeleton => Some(Topic::Distmap),
            StageId::Tracker => Some(Topic::Skeleton),
            // Skeletons too, but its hop is from the tracker's poses.
            StageId::Bridge => Some(Topic::Pose),
        }
    }

    /// The topic it publishes its results on.
    pub const fn output(self) -> Option<Topic> {
        match self {
            StageId::Source => Some(Topic::Frames),
            StageId::Distmap => Some(Topic::Distmap),
            StageId::Skeleton => Some(Topic::Skeleton),
            StageId::Tracker => Some(Topic::Pose),
            StageId::Bridge => None,
        }
    }

    /// The name of the hop into this stage (`source_to_distmap`, ...), for
    /// the stages with an upstream stage.
    pub const fn hop(self) -> Option<&'static str> {
        match self {
            StageId::Source => None,
            StageId::Distmap => Some("source_to_distmap"),
            StageId::Skeleton => Some("distmap_to_skeleton"),
            StageId::Tracker => Some("skeleton_to_tracker"),
            StageId::Bridge => Some("tracker_to_bridge"),
        }
    }
}

impl core::fmt::Display for StageId {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// Largest model the pose and ground-truth messages carry.
pub const MAX_DOF: usize = 32;
pub const MAX_EFFECTORS: usize = 16;
/// Capacities of a skeleton message.
pub const MAX_NODES: usize = 256;
pub const MAX_EDGES: usize = 256;
pub const MAX_POINTS: usize = 4096;
/// Bytes of a model name in a pose (NUL-padded UTF-8).
pub const MODEL_NAME_LEN: usize = 32;

/// When one stage got its input and when it published its output, in
/// nanoseconds of CLOCK_MONOTONIC (0: not yet).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("skelstream::Stamp/v1")]
#[repr(C)]
pub struct Stamp {
    pub received_ns: u64,
    pub published_ns: u64,
}

/// The latency trace every message carries: the capture time of its frame
/// and the stamps of each stage it went through. A stage copies its
/// input's trace into its output and fills its own stamp.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("skelstream::Trace/v1")]
#[repr(C)]
pub struct Trace {
    pub capture_ns: u64,
    pub stages: [Stamp; STAGES],
}

/// What every message starts with.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("skelstream::Head/v2")]
#[repr(C)]
pub struct Head {
    /// The frame's sequence number, given by the source (from 0).
    pub seq: u64,
    /// How many messages this publisher sent before this one: a subscriber
    /// that sees it jump by more than 1 counts the gap as dropped.
    pub index: u64,
    /// Where the frame entered the pipeline ([`origin`]): 0 for the
    /// pipeline's own source, else the stage that took it from another
    /// publisher on its topic and that publisher's slot there. Written by
    /// every stage's output port; a publisher outside the pipeline may
    /// leave it 0 (the stage of entry gives it its code).
    pub origin: u32,
    pub _reserved: u32,
    /// How many messages of this `origin` this publisher sent before this
    /// one: a jump counts the gap as dropped for that origin.
    pub origin_index: u64,
    pub trace: Trace,
}

/// The codes of [`Head::origin`]: where a frame entered the pipeline.
/// Frames of other publishers on a stage's topic (an injector, a replay,
/// the bridge's remote frames) are told apart by their iceoryx2
/// publisher id at the stage they enter, which gives each such publisher
/// one of its [`SLOTS`] (the last one shared when more come) and stamps
/// the code on its outputs, so that every stage after it can count that
/// publisher's frames apart.
pub mod origin {
    use super::StageId;

    /// The pipeline's own source.
    pub const OWN: u32 = 0;
    /// Foreign publishers told apart per stage of entry.
    pub const SLOTS: u32 = 4;
    /// Every code there is: the source's, then `SLOTS` per worker stage.
    pub const CODES: usize = 1 + SLOTS as usize * (super::STAGES - 1);

    /// The code of slot `slot` (< [`SLOTS`]) of worker `stage`.
    pub const fn foreign(stage: StageId, slot: u32) -> u32 {
        (stage as u32) << 8 | (slot + 1)
    }

    /// The place of `code` among the [`CODES`] (0 for [`OWN`]); None for
    /// a code no stage gives.
    pub fn row(code: u32) -> Option<usize> {
        if code == OWN {
            return Some(0);
        }
        let (stage, slot) = (code >> 8, (code & 0xff).checked_sub(1)?);
        if !(1..super::STAGES as u32).contains(&stage) || slot >= SLOTS {
            return None;
        }
        Some(1 + ((stage - 1) * SLOTS + slot) as usize)
    }

    /// The code at place `row` of [`CODES`] (the inverse of [`row`]).
    pub fn code(row: usize) -> u32 {
        if row == 0 {
            return OWN;
        }
        let r = (row - 1) as u32;
        foreign(StageId::ALL[1 + (r / SLOTS) as usize], r % SLOTS)
    }

    /// The slot of a foreign code at its stage of entry (None for [`OWN`]
    /// and for a code no stage gives).
    pub fn slot(code: u32) -> Option<u32> {
        row(code).filter(|&r| r > 0).map(|r| (r as u32 - 1) % SLOTS)
    }

    /// The stage a code's frames entered at (the source for [`OWN`]).
    pub fn entry(code: u32) -> Option<StageId> {
        row(code).map(|r| {
            StageId::ALL[if r == 0 {
                0
            } else {
                1 + (r - 1) / SLOTS as usize
            }]
        })
    }
}

/// Pixel formats of a frame.
pub mod pixel {
    /// A binary silhouette: 0 is background, anything else foreground.
    pub const MASK8: u32 = 1;
    /// 8-bit gray levels (not yet thresholded).
    pub const GRAY8: u32 = 2;
}

/// The user header of the `frames` topic; the payload is `[u8]` of
/// `stride * height` bytes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("skelstream::FrameHeader/v2")]
#[repr(C)]
pub struct FrameHeader {
    pub head: Head,
    pub width: u32,
    pub height: u32,
    /// Bytes from one row to the next.
    pub stride: u32,
    pub format: u32,
}

/// The user header of the `distmap` topic; the payload is `[f32]` of
/// `width * height` distances (0 on background, +inf where no background
/// exists), row-major.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("skelstream::DistHeader/v2")]
#[repr(C)]
pub struct DistHeader {
    pub head: Head,
    pub width: u32,
    pub height: u32,
    /// The distance method's index in `skelstream_distmap::Method::ALL`.
    pub method: u32,
    pub _reserved: u32,
}

/// Node kinds of a skeleton node.
pub mod node_kind {
    pub const END: u32 = 0;
    pub const JUNCTION: u32 = 1;
    pub const ISOLATED: u32 = 2;
    pub const CYCLE: u32 = 3;
}

#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("skelstream::SkelNode/v1")]
#[repr(C)]
pub struct SkelNode {
    pub x: f32,
    pub y: f32,
    pub radius: f32,
    pub degree: u32,
    pub kind: u32,
}

/// An edge between nodes `a` and `b`; its polyline is
/// `points[points_start..points_end]`, from a to b.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("skelstream::SkelEdge/v1")]
#[repr(C)]
pub struct SkelEdge {
    pub a: u32,
    pub b: u32,
    pub length: f32,
    pub points_start: u32,
    pub points_end: u32,
}

/// A polyline vertex: column, row, and the distance-map radius there.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("skelstream::SkelPoint/v1")]
#[repr(C)]
pub struct SkelPoint {
    pub x: f32,
    pub y: f32,
    pub radius: f32,
}

/// Bits of [`Skeleton::overflow`]: which capacity was exceeded.
pub mod overflow {
    pub const NODES: u32 = 1;
    pub const EDGES: u32 = 2;
    pub const POINTS: u32 = 4;
}

/// The `skeleton` topic: the vectorised skeleton graph of one frame, in
/// fixed-capacity arrays of which the first `*_count` entries are valid.
/// When a capacity is exceeded the arrays hold what fits, the `*_total`
/// fields say how much there was, and `overflow` says which overflowed:
/// a reader is never left with a silently truncated graph.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("skelstream::Skeleton/v2")]
#[repr(C)]
pub struct Skeleton {
    pub head: Head,
    pub width: u32,
    pub height: u32,
    pub node_count: u32,
    pub edge_count: u32,
    pub point_count: u32,
    pub node_total: u32,
    pub edge_total: u32,
    pub point_total: u32,
    pub overflow: u32,
    pub _reserved: u32,
    pub nodes: [SkelNode; MAX_NODES],
    pub edges: [SkelEdge; MAX_EDGES],
    pub points: [SkelPoint; MAX_POINTS],
}

/// Pose status.
pub mod pose_status {
    /// The model is fitted to this frame's skeleton.
    pub const TRACKED: u32 = 1;
    /// No acceptable fit: the parameters are the last good pose.
    pub const LOST: u32 = 2;
    /// Tracked after a re-initialisation (a jump from the previous pose).
    pub const REACQUIRED: u32 = 3;
    /// Lost, and the re-initialisation's search was cut at the tracker's
    /// budget: it goes on at the next frames. Not tracked; the parameters
    /// are the search's best so far, not to be trusted.
    pub const SEARCHING: u32 = 4;
}

/// Bits of [`Pose::flags`].
pub mod pose_flags {
    /// The fit stopped at the tracker's `budget_us` (its best pose then).
    pub const CUT: u32 = 1;
    /// The model's scale is still being estimated (`[tracker] calibrate`,
    /// its first frames): the pose, if any, is fitted at a provisional
    /// scale (the median of the frames measured so far).
    pub const CALIBRATING: u32 = 2;
}

/// The `pose` topic: the tracker's fit of one frame.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("skelstream::Pose/v3")]
#[repr(C)]
pub struct Pose {
    pub head: Head,
    /// The model's name, UTF-8, NUL-padded.
    pub model: [u8; MODEL_NAME_LEN],
    pub dof: u32,
    pub effector_count: u32,
    pub status: u32,
    pub matched_count: u32,
    /// RMS distance of the matched features from the fitted model, px.
    pub residual: f64,
    /// The model's scale: 1 at its nominal size, the estimate of
    /// `[tracker] calibrate` otherwise.
    pub scale: f64,
    /// How much to trust the pose, 0 to 1: the share of the model's slots
    /// (effectors and pivots) matched, times 1 − residual / `lost_px`;
    /// 0 when not tracked.
    pub confidence: f64,
    /// The frame's capture time on CLOCK_REALTIME (ns since the Unix
    /// epoch), for fusion with other sensors and across hosts: the trace's
    /// CLOCK_MONOTONIC capture time moved by the offset between the two
    /// clocks when the pose was written.
    pub capture_realtime_ns: u64,
    /// [`pose_flags`] bits.
    pub flags: u32,
    pub _reserved: u32,
    /// Joint parameters in the model's order: degrees or pixels.
    pub params: [f64; MAX_DOF],
    /// Effector positions (column, row) of the fitted model.
    pub effectors: [[f64; 2]; MAX_EFFECTORS],
    /// 1 where the effector was matched with a skeleton feature.
    pub matched: [u8; MAX_EFFECTORS],
}

/// The `truth` topic: the synthetic source's true pose of a frame.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("skelstream::GroundTruth/v1")]
#[repr(C)]
pub struct GroundTruth {
    pub seq: u64,
    pub capture_ns: u64,
    pub dof: u32,
    pub effector_count: u32,
    pub params: [f64; MAX_DOF],
    pub effectors: [[f64; 2]; MAX_EFFECTORS],
}

/// Latency quantiles of one histogram, in nanoseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("skelstream::Quantiles/v1")]
#[repr(C)]
pub struct Quantiles {
    pub count: u64,
    pub p50: u64,
    pub p90: u64,
    pub p99: u64,
    pub p999: u64,
    pub max: u64,
}

/// The `metrics` topic: one stage's cumulative counters and histograms,
/// published a few times a second while frames flow and once more when
/// the flow stops.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("skelstream::StageMetrics/v1")]
#[repr(C)]
pub struct StageMetrics {
    /// [`StageId::index`] of the process.
    pub stage: u32,
    pub pid: u32,
    /// How many times the launcher restarted this stage before this run.
    pub restarts: u32,
    /// 1 when a finite source has sent its last frame.
    pub done: u32,
    /// Snapshot counter of this process (from 1).
    pub snapshot: u64,
    /// Inputs this stage's subscriber has accounted for: the publisher
    /// index of its newest input + 1 (0 for the source).
    pub inputs_seen: u64,
    pub published: u64,
    pub processed: u64,
    /// Inputs lost before this stage could read them (latest-frame-wins).
    pub dropped: u64,
    /// Inputs refused (bad header, bad size, invalid content).
    pub errors: u64,
    /// Outputs that hit a capacity (reported in the message itself).
    pub overflows: u64,
    /// Source: frames made later than one period after their time (the
    /// process did not run); its clock is then re-anchored.
    pub late: u64,
    /// Heap allocations of the process from its warm-up frame to its last
    /// published frame, and how many frames that window holds. iceoryx2
    /// 0.10 allocates once per loaned sample (see ARCHITECTURE.md); the
    /// stage's own code allocates nothing more.
    pub steady_allocs: u64,
    pub steady_frames: u64,
    /// CPU time of the process and wall time since it started, ns.
    pub cpu_ns: u64,
    pub wall_ns: u64,
    /// When this snapshot was taken (CLOCK_MONOTONIC ns): its age is how
    /// long ago the stage last showed a sign of life.
    pub time_ns: u64,
    /// Compute time from input received to output published.
    pub compute: Quantiles,
    /// From the input's publication to its reception here.
    pub hop: Quantiles,
    /// From capture to publication here (the tracker's is end to end).
    pub end_to_end: Quantiles,
}

/// A pipeline's topics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    Frames,
    /// The gray image each silhouette was segmented from (`GRAY8`, the
    /// same `seq`), published on request (`source.publish_gray`), for
    /// drawing results over the real image.
    Camera,
    Distmap,
    Skeleton,
    Pose,
    Truth,
    Metrics,
}

impl Topic {
    pub const ALL: [Topic; 7] = [
        Topic::Frames,
        Topic::Camera,
        Topic::Distmap,
        Topic::Skeleton,
        Topic::Pose,
        Topic::Truth,
        Topic::Metrics,
    ];
    pub fn name(self) -> &'static str {
        match self {
            Topic::Frames => "frames",
            Topic::Camera => "camera",
            Topic::Distmap => "distmap",
            Topic::Skeleton => "skeleton",
            Topic::Pose => "pose",
            Topic::Truth => "truth",
            Topic::Metrics => "metrics",
        }
    }
}

/// Why a pipeline name is refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BadPipelineName(pub String);

impl core::fmt::Display for BadPipelineName {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "pipeline name {:?} must be 1 to {MAX_PIPELINE_NAME} characters of A-Z a-z 0-9 _ -",
            self.0
        )
    }
}

impl std::error::Error for BadPipelineName {}

pub const MAX_PIPELINE_NAME: usize = 64;

/// Checks a pipeline name: it becomes a path component of every service
/// name, so only a safe alphabet is accepted (no `/`, no spaces).
pub fn check_pipeline_name(name: &str) -> Result<(), BadPipelineName> {
    let ok = !name.is_empty()
        && name.len() <= MAX_PIPELINE_NAME
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(BadPipelineName(name.to_string()))
    }
}

/// The service name of a topic: `<pipeline>/<topic>`.
pub fn service_name(pipeline: &str, topic: Topic) -> Result<String, BadPipelineName> {
    check_pipeline_name(pipeline)?;
    Ok(format!("{pipeline}/{}", topic.name()))
}

/// The model name of a pose, up to its first NUL (lossy on bad UTF-8).
pub fn model_name(pose: &Pose) -> std::borrow::Cow<'_, str> {
    let end = pose
        .model
        .iter()
        .position(|&b| b == 0)
        .unwrap_or(MODEL_NAME_LEN);
    String::from_utf8_lossy(&pose.model[..end])
}

/// The layout, fixed: these numbers are what other languages mirror.
pub mod layout {
    use super::*;
    pub const HEAD: usize = 104;
    pub const FRAME_HEADER: usize = HEAD + 16;
    pub const DIST_HEADER: usize = HEAD + 16;
    pub const SKELETON: usize = HEAD + 40 + 20 * MAX_NODES + 20 * MAX_EDGES + 12 * MAX_POINTS;
    pub const POSE: usize =
        HEAD + 32 + 16 + 8 + 32 + 8 * MAX_DOF + 16 * MAX_EFFECTORS + MAX_EFFECTORS;
    pub const GROUND_TRUTH: usize = 24 + 8 * MAX_DOF + 16 * MAX_EFFECTORS;
    pub const STAGE_METRICS: usize = 16 + 8 * 13 + 3 * 48;

    const _: () = assert!(size_of::<Stamp>() == 16);
    const _: () = assert!(size_of::<Trace>() == 8 + 16 * STAGES);
    const _: () = assert!(size_of::<Head>() == HEAD);
    const _: () = assert!(offset_of!(Head, origin) == 16);
    const _: () = assert!(offset_of!(Head, origin_index) == 24);
    const _: () = assert!(offset_of!(Head, trace) == 32);
    const _: () = assert!(size_of::<FrameHeader>() == FRAME_HEADER);
    const _: () = assert!(offset_of!(FrameHeader, width) == HEAD);
    const _: () = assert!(offset_of!(FrameHeader, format) == HEAD + 12);
    const _: () = assert!(size_of::<DistHeader>() == DIST_HEADER);
    const _: () = assert!(offset_of!(DistHeader, method) == HEAD + 8);
    const _: () = assert!(size_of::<SkelNode>() == 20);
    const _: () = assert!(size_of::<SkelEdge>() == 20);
    const _: () = assert!(size_of::<SkelPoint>() == 12);
    const _: () = assert!(offset_of!(Skeleton, nodes) == HEAD + 40);
    const _: () = assert!(offset_of!(Skeleton, edges) == HEAD + 40 + 20 * MAX_NODES);
    const _: () = assert!(size_of::<Skeleton>() == SKELETON);
    const _: () = assert!(offset_of!(Pose, model) == HEAD);
    const _: () = assert!(offset_of!(Pose, residual) == HEAD + 48);
    const _: () = assert!(offset_of!(Pose, scale) == HEAD + 56);
    const _: () = assert!(offset_of!(Pose, capture_realtime_ns) == HEAD + 72);
    const _: () = assert!(offset_of!(Pose, params) == HEAD + 88);
    const _: () = assert!(size_of::<Pose>() == POSE);
    const _: () = assert!(offset_of!(GroundTruth, params) == 24);
    const _: () = assert!(size_of::<GroundTruth>() == GROUND_TRUTH);
    const _: () = assert!(size_of::<Quantiles>() == 48);
    const _: () = assert!(offset_of!(StageMetrics, compute) == 16 + 104);
    const _: () = assert!(size_of::<StageMetrics>() == STAGE_METRICS);
}

/// A message type's layout: its type name, size, and each field's name,
/// offset and type, for other languages' mirrors to be checked against
/// (the Python client's test compares its ctypes structures with this).
pub struct TypeLayout {
    pub type_name: &'static str,
    pub size: usize,
    pub fields: Vec<FieldLayout>,
}

/// One field: its offset and its Rust type, written `u64`, `f64`,
/// `[f64; 32]`, `[[f64; 2]; 16]`, or a message type's name (`Stamp`,
/// `[Stamp; 4]`).
pub struct FieldLayout {
    pub name: &'static str,
    pub offset: usize,
    pub ty: String,
}

/// The type of the field `f` picks out, as [`FieldLayout::ty`] writes it.
fn type_of<S, T>(_f: fn(&S) -> &T) -> String {
    std::any::type_name::<T>().replace("skelstream_protocol::", "")
}

macro_rules! describe {
    ($t:ty, $name:literal, [$($f:ident),*]) => {
        TypeLayout {
            type_name: $name,
            size: size_of::<$t>(),
            fields: vec![$(FieldLayout {
                name: stringify!($f),
                offset: offset_of!($t, $f),
                ty: type_of(|s: &$t| &s.$f),
            }),*],
        }
    };
}

/// The capacities the messages are sized by, by name, for mirrors.
pub fn capacities() -> Vec<(&'static str, usize)> {
    vec![
        ("MAX_DOF", MAX_DOF),
        ("MAX_EFFECTORS", MAX_EFFECTORS),
        ("MAX_NODES", MAX_NODES),
        ("MAX_EDGES", MAX_EDGES),
        ("MAX_POINTS", MAX_POINTS),
        ("MODEL_NAME_LEN", MODEL_NAME_LEN),
        ("STAGES", STAGES),
    ]
}

/// Every message type's layout.
pub fn layouts() -> Vec<TypeLayout> {
    vec![
        describe!(Stamp, "skelstream::Stamp/v1", [received_ns, published_ns]),
        describe!(Trace, "skelstream::Trace/v1", [capture_ns, stages]),
        describe!(
            Head,
            "skelstream::Head/v2",
            [seq, index, origin, _reserved, origin_index, trace]
        ),
        describe!(
            FrameHeader,
            "skelstream::FrameHeader/v2",
            [head, width, height, stride, format]
        ),
        describe!(
            DistHeader,
            "skelstream::DistHeader/v2",
            [head, width, height, method, _reserved]
        ),
        describe!(
            SkelNode,
            "skelstream::SkelNode/v1",
            [x, y, radius, degree, kind]
        ),
        describe!(
            SkelEdge,
            "skelstream::SkelEdge/v1",
            [a, b, length, points_start, points_end]
        ),
        describe!(SkelPoint, "skelstream::SkelPoint/v1", [x, y, radius]),
        describe!(
            Skeleton,
            "skelstream::Skeleton/v2",
            [
                head,
                width,
                height,
                node_count,
                edge_count,
                point_count,
                node_total,
                edge_total,
                point_total,
                overflow,
                _reserved,
                nodes,
                edges,
                points
            ]
        ),
        describe!(
            Pose,
            "skelstream::Pose/v3",
            [
                head,
                model,
                dof,
                effector_count,
                status,
                matched_count,
                residual,
                scale,
                confidence,
                capture_realtime_ns,
                flags,
                _reserved,
                params,
                effectors,
                matched
            ]
        ),
        describe!(
            GroundTruth,
            "skelstream::GroundTruth/v1",
            [seq, capture_ns, dof, effector_count, params, effectors]
        ),
        describe!(
            Quantiles,
            "skelstream::Quantiles/v1",
            [count, p50, p90, p99, p999, max]
        ),
        describe!(
            StageMetrics,
            "skelstream::StageMetrics/v1",
            [
                stage,
                pid,
                restarts,
                done,
                snapshot,
                inputs_seen,
                published,
                processed,
                dropped,
                errors,
                overflows,
                late,
                steady_allocs,
                steady_frames,
                cpu_ns,
                wall_ns,
                time_ns,
                compute,
                hop,
                end_to_end
            ]
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The data flow is one chain: each process waits on what the one
    /// before it publishes, indices are positions, names round-trip.
    /// Seen failing with the bridge's input set to the skeleton topic.
    #[test]
    fn stages_form_one_chain() {
        for (i, s) in StageId::ALL.into_iter().enumerate() {
            assert_eq!(s.index(), i);
            assert_eq!(StageId::from_name(s.name()), Some(s));
            assert_eq!(s.is_stage(), StageId::STAGES.contains(&s));
            match s.upstream() {
                None => assert_eq!(s.input(), None, "{s}"),
                Some(u) => {
                    assert_eq!(u.output(), s.input(), "{u} -> {s}");
                    assert!(s.hop().unwrap().starts_with(u.name()), "{s}");
                }
            }
        }
        assert_eq!(StageId::WORKERS.len(), STAGES - 1);
        assert!(StageId::WORKERS.iter().all(|w| w.upstream().is_some()));
    }

    /// Every origin code has its own place and its stage of entry, and
    /// codes no stage gives have none. Seen failing with the slot taken
    /// from the stage's byte (two stages' codes on one place).
    #[test]
    fn origin_codes_have_one_place_each() {
        let mut codes = std::collections::BTreeSet::new();
        for r in 0..origin::CODES {
            let c = origin::code(r);
            assert_eq!(origin::row(c), Some(r), "code {c:#x}");
            assert!(codes.insert(c), "code {c:#x} twice");
        }
        assert_eq!(origin::entry(origin::OWN), Some(StageId::Source));
        assert_eq!(origin::slot(origin::OWN), None);
        for w in StageId::WORKERS {
            for slot in 0..origin::SLOTS {
                assert_eq!(origin::entry(origin::foreign(w, slot)), Some(w));
                assert_eq!(origin::slot(origin::foreign(w, slot)), Some(slot));
            }
        }
        for bad in [1, 0x100, 0x105, 0x401, 0x501, u32::MAX] {
            assert_eq!(origin::row(bad), None, "{bad:#x}");
        }
    }

    #[test]
    fn pipeline_names_are_checked() {
        assert_eq!(
            service_name("cam-0_a", Topic::Pose).unwrap(),
            "cam-0_a/pose"
        );
        for bad in ["", "a/b", "a b", "é", &"x".repeat(65)] {
            assert!(check_pipeline_name(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn model_name_stops_at_nul() {
        let mut p = Pose {
            head: Head::default(),
            model: [0; MODEL_NAME_LEN],
            dof: 0,
            effector_count: 0,
            status: 0,
            matched_count: 0,
            residual: 0.0,
            scale: 1.0,
            confidence: 0.0,
            capture_realtime_ns: 0,
            flags: 0,
            _reserved: 0,
            params: [0.0; MAX_DOF],
            effectors: [[0.0; 2]; MAX_EFFECTORS],
            matched: [0; MAX_EFFECTORS],
        };
        p.model[..4].copy_from_slice(b"arm3");
        assert_eq!(model_name(&p), "arm3");
    }
}
