//! The iceoryx2 side: one node per process, and every topic's service
//! opened by one function with one QoS, so that all processes agree (the
//! creator of a service fixes its settings; an opener with other settings
//! is refused).
//!
//! QoS: the stage topics (frames, distmap, skeleton) are latest-frame-wins:
//! a subscriber buffer of one sample with safe overflow, so a slow stage
//! never builds a queue and the publisher never blocks; the dropped frames
//! are counted by the subscriber from the publisher's index. The small
//! topics (pose, truth, metrics) keep a deeper buffer, for consumers that
//! want every message. Each topic has an event service of the same name:
//! a publisher notifies after each send, and a subscriber waits on its
//! listener in a WaitSet (a subscriber itself cannot be waited on).
//!
//! Writing in place: a stage loans a slice sample and calls `assume_init`
//! on it before computing into it. That is sound here because the memory
//! is a shared-memory segment, mapped from a file and zero-filled by the
//! kernel when created and only ever written with plain numbers since,
//! and every payload type is a plain number type (any bit pattern valid).
//! It spares a clear of every frame.

use std::fmt::Debug;

use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use skelstream_protocol::{
    DistHeader, FrameHeader, GroundTruth, Pose, Skeleton, StageMetrics, Topic, service_name,
};

pub type Sv = ipc::Service;

/// An iceoryx2 call that failed, with what was being done.
#[derive(Debug, thiserror::Error)]
#[error("{what}: {why}")]
pub struct IpcError {
    pub what: String,
    pub why: String,
}

macro_rules! ctx {
    ($e:expr, $($what:tt)+) => {
        $e.map_err(|e| IpcError { what: format!($($what)+), why: format!("{e:?}") })
    };
}

/// Service settings of a topic.
#[derive(Clone, Copy, Debug)]
pub struct Qos {
    pub max_publishers: usize,
    pub max_subscribers: usize,
    pub buffer: usize,
    pub history: usize,
}

/// `consumers`: how many subscribers beside the next stage a stage topic
/// admits (the pipeline's `pipeline.consumers`; a client asks for 0, which
/// any existing service satisfies).
pub fn qos(topic: Topic, consumers: usize) -> Qos {
    match topic {
        // The stage's worker and the consumers (recorder, viewer, Python);
        // a second publisher for frame injection or a replay. Every
        // subscriber slot costs samples: (1 + consumers) × 3 + 1 per
        // publisher, each a whole frame, and more samples in rotation
        // means colder memory per frame (measured in bench/README.md).
        Topic::Frames | Topic::Skeleton => Qos {
            max_publishers: 2,
            max_subscribers: 1 + consumers,
            buffer: 1,
            history: 0,
        },
        // The skeleton worker, the tracker (its silhouette term's maps,
        // buffered two deep: a frame's map is still there when its
        // skeleton comes, see `port::Companion`) and the consumers: one
        // more sample per subscriber slot.
        Topic::Distmap => Qos {
            max_publishers: 2,
            max_subscribers: 2 + consumers,
            buffer: crate::port::COMPANION_BUFFER,
            history: 0,
        },
        // No stage reads the gray frames: the consumers only.
        Topic::Camera => Qos {
            max_publishers: 2,
            max_subscribers: consumers.max(1),
            buffer: 1,
            history: 0,
        },
        // A history as deep as the buffer: a consumer that joins a running
        // pipeline (an observer in a test, a recorder started late) gets
        // the last 64 poses and truths first, so one that joins within
        // 64 frames of the start misses nothing.
        Topic::Pose | Topic::Truth => Qos {
            max_publishers: 2,
            max_subscribers: 8,
            buffer: 64,
            history: 64,
        },
        // Every stage publishes, and a restarted stage's dead port may
        // linger until it is cleaned up.
        // A late subscriber (`skelstream top`) gets each stage's last
        // snapshot at once.
        Topic::Metrics => Qos {
            max_publishers: 12,
            max_subscribers: 8,
            buffer: 32,
            history: 1,
        },
    }
}

/// The one QoS chain of every topic (a macro: the builders of fixed and
/// slice payloads are different types).
macro_rules! apply_qos {
    ($b:expr, $q:expr) => {{
        let q: Qos = $q;
        $b.max_publishers(q.max_publishers)
            .max_subscribers(q.max_subscribers)
            .subscriber_max_buffer_size(q.buffer)
            .history_size(q.history)
            // Latest-frame-wins holds the newest while it takes the next.
            .subscriber_max_borrowed_samples(2)
            .enable_safe_overflow(true)
            .max_nodes(32)
    }};
}

/// Opens a service, and creates it too if this node may (a stage may; a
/// client only opens what the pipeline made, so that it never fixes a
/// service's settings for the pipeline).
macro_rules! open_service {
    ($self:expr, $builder:expr, $($what:tt)+) => {{
        let b = $builder;
        if $self.create {
            ctx!(b.open_or_create(), $($what)+)
        } else {
            ctx!(b.open(), $($what)+)
        }
    }};
}

/// The iceoryx2 config of a pipeline: iceoryx2's defaults (not a config
/// file found on the machine: the pipeline config is the one place of
/// settings) with the pipeline's resource prefix.
pub fn iceoryx2_config(prefix: &str) -> Result<Config, IpcError> {
    let mut cfg = Config::default();
    cfg.global.prefix = ctx!(FileName::new(prefix.as_bytes()), "ipc prefix {prefix:?}")?;
    Ok(cfg)
}

/// One process's node in one pipeline.
pub struct Ipc {
    pub node: Node<Sv>,
    pub pipeline: String,
    pub config: Config,
    /// Subscribers beside the next stage that the stage topics this node
    /// creates admit (0 for a client: it only asks for its own slot).
    pub consumers: usize,
    /// Whether this node may create the services it opens (the stages and
    /// the launcher); a client only opens them.
    pub create: bool,
}

pub type FramesService = publish_subscribe::PortFactory<Sv, [u8], FrameHeader>;
pub type DistmapService = publish_subscribe::PortFactory<Sv, [f32], DistHeader>;
pub type FixedService<T> = publish_subscribe::PortFactory<Sv, T, ()>;

impl Ipc {
    /// Creates the node `<pipeline>.<role>`; dead nodes' resources are
    /// cleaned up on the way (iceoryx2 does it on node creation).
    pub fn new(pipeline: &str, role: &str, prefix: &str) -> Result<Ipc, IpcError> {
        skelstream_protocol::check_pipeline_name(pipeline).map_err(|e| IpcError {
            what: "pipeline".into(),
            why: e.to_string(),
        })?;
        let config = iceoryx2_config(prefix)?;
        let name = format!("{pipeline}.{role}");
        let node_name: NodeName = ctx!(NodeName::new(&name), "node name {name}")?;
        let node = ctx!(
            NodeBuilder::new()
                .name(&node_name)
                .config(&config)
                // The stop signals are ours (see `stage`), not iceoryx2's.
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<Sv>(),
            "create node {name}"
        )?;
        Ok(Ipc {
            node,
            pipeline: pipeline.to_string(),
            config,
            consumers: 0,
            create: true,
        })
    }

    fn name(&self, topic: Topic) -> Result<ServiceName, IpcError> {
        let s = service_name(&self.pipeline, topic).map_err(|e| IpcError {
            what: "service name".into(),
            why: e.to_string(),
        })?;
        ctx!(ServiceName::new(&s), "service name {s}")
    }

    pub fn frames(&self) -> Result<FramesService, IpcError> {
        self.images(Topic::Frames)
    }

    /// The gray frames the silhouettes came from (`source.publish_gray`).
    pub fn camera(&self) -> Result<FramesService, IpcError> {
        self.images(Topic::Camera)
    }

    fn images(&self, topic: Topic) -> Result<FramesService, IpcError> {
        let b = self
            .node
            .service_builder(&self.name(topic)?)
            .publish_subscribe::<[u8]>()
            .user_header::<FrameHeader>();
        open_service!(
            self,
            apply_qos!(b, qos(topic, self.consumers)),
            "open {}/{}",
            self.pipeline,
            topic.name()
        )
    }

    pub fn distmap(&self) -> Result<DistmapService, IpcError> {
        let b = self
            .node
            .service_builder(&self.name(Topic::Distmap)?)
            .publish_subscribe::<[f32]>()
            .user_header::<DistHeader>();
        open_service!(
            self,
            apply_qos!(b, qos(Topic::Distmap, self.consumers)),
            "open {}/distmap",
            self.pipeline
        )
    }

    fn fixed<T: Debug + ZeroCopySend>(&self, topic: Topic) -> Result<FixedService<T>, IpcError> {
        let b = self
            .node
            .service_builder(&self.name(topic)?)
            .publish_subscribe::<T>();
        open_service!(
            self,
            apply_qos!(b, qos(topic, self.consumers)),
            "open {}/{}",
            self.pipeline,
            topic.name()
        )
    }

    pub fn skeleton(&self) -> Result<FixedService<Skeleton>, IpcError> {
        self.fixed(Topic::Skeleton)
    }
    pub fn pose(&self) -> Result<FixedService<Pose>, IpcError> {
        self.fixed(Topic::Pose)
    }
    pub fn truth(&self) -> Result<FixedService<GroundTruth>, IpcError> {
        self.fixed(Topic::Truth)
    }
    pub fn metrics(&self) -> Result<FixedService<StageMetrics>, IpcError> {
        self.fixed(Topic::Metrics)
    }

    /// The event service beside a topic.
    pub fn events(&self, topic: Topic) -> Result<event::PortFactory<Sv>, IpcError> {
        open_service!(
            self,
            self.node
                .service_builder(&self.name(topic)?)
                .event()
                .max_notifiers(16)
                .max_listeners(16)
                .max_nodes(32),
            "open events of {}/{}",
            self.pipeline,
            topic.name()
        )
    }

    pub fn notifier(&self, topic: Topic) -> Result<Notifier<Sv>, IpcError> {
        ctx!(
            self.events(topic)?.notifier_builder().create(),
            "notifier of {}",
            topic.name()
        )
    }

    pub fn listener(&self, topic: Topic) -> Result<Listener<Sv>, IpcError> {
        ctx!(
            self.events(topic)?.listener_builder().create(),
            "listener of {}",
            topic.name()
        )
    }

    /// A publisher of frames of up to `max_len` bytes (one sample loaned
    /// at a time; the segment is sized for the largest frame, not grown).
    pub fn frames_publisher(
        &self,
        max_len: usize,
    ) -> Result<Publisher<Sv, [u8], FrameHeader>, IpcError> {
        ctx!(
            self.frames()?
                .publisher_builder()
                .initial_max_slice_len(max_len)
                .allocation_strategy(AllocationStrategy::Static)
                .max_loaned_samples(1)
                .create(),
            "frames publisher"
        )
    }

    pub fn publisher<T: Debug + ZeroCopySend>(
        &self,
        service: &FixedService<T>,
    ) -> Result<Publisher<Sv, T, ()>, IpcError> {
        ctx!(
            service.publisher_builder().max_loaned_samples(1).create(),
            "publisher"
        )
    }

    pub fn subscriber<T: Debug + ZeroCopySend, H: Debug + ZeroCopySend>(
        &self,
        service: &publish_subscribe::PortFactory<Sv, T, H>,
    ) -> Result<Subscriber<Sv, T, H>, IpcError> {
        ctx!(service.subscriber_builder().create(), "subscriber")
    }

    pub fn slice_subscriber<T: Debug + ZeroCopySend, H: Debug + ZeroCopySend>(
        &self,
        service: &publish_subscribe::PortFactory<Sv, [T], H>,
    ) -> Result<Subscriber<Sv, [T], H>, IpcError> {
        ctx!(service.subscriber_builder().create(), "subscriber")
    }
}

/// Wakes the listeners of a topic after a send. A failed notification is
/// not fatal (the subscriber still gets the sample on its next wake-up).
pub fn notify(notifier: &Notifier<Sv>) {
    let _ = notifier.notify();
}

/// Empties a listener, so that its WaitSet does not wake again at once.
pub fn drain(listener: &Listener<Sv>) {
    let _ = listener.try_wait(|_| {});
}

/// iceoryx2's own default resource prefix (and `pipeline.ipc_prefix`'s):
/// shared with any other iceoryx2 application of the machine, so its node
/// counter is never removed.
pub const DEFAULT_PREFIX: &str = "iox2_";

/// Removes iceoryx2's node counter of the resource prefix `prefix` (the
/// `<prefix>…_node.<version>.global_mgmt` file in /dev/shm, which iceoryx2
/// keeps after the last node of a prefix is gone) when no node of the
/// prefix is left, alive or of unknown state. Returns whether it removed
/// one. For private prefixes (a test's, a `--ipc-prefix` of one
/// deployment): a node of the prefix that is being created at this very
/// moment would find its counter gone and make a new one.
/// `me`: a node of the caller's that is about to go (not counted).
/// Removes the node files of `prefix` that iceoryx2 no longer sees as a
/// node: a `.node_monitor_context` or `.node_monitor_owner_lock` whose
/// `.node_monitor` is gone, older than a second. A process killed while
/// it cleaned up a dead node (iceoryx2 does that whenever a node is
/// created) or while it created its own leaves them: seen in the chaos
/// test, where restarted stages are killed at random moments. Only called
/// when no other node of the prefix is alive.
fn remove_half_removed_nodes(config: &Config, prefix: &str) {
    let dir = std::path::PathBuf::from(config.global.node_dir().to_string());
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return;
    };
    let monitor = ".node_monitor";
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(stem) = [
            format!("{monitor}_context"),
            format!("{monitor}_owner_lock"),
        ]
        .iter()
        .find_map(|suffix| name.strip_prefix(prefix)?.strip_suffix(suffix.as_str()))
        .map(|id| format!("{prefix}{id}")) else {
            continue;
        };
        let old = e
            .metadata()
            .and_then(|m| m.modified())
            .is_ok_and(|t| t.elapsed().is_ok_and(|a| a.as_secs() >= 1));
        if old && !dir.join(format!("{stem}{monitor}")).exists() {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

pub fn remove_counter_if_unused(prefix: &str, me: Option<&Node<Sv>>) -> Result<bool, IpcError> {
    let config = iceoryx2_config(prefix)?;
    let mine = me.map(|n| n.id().value());
    let mut others = 0;
    ctx!(
        Node::<Sv>::list(&config, |n| {
            let id = match &n {
                NodeState::Alive(v) => Some(v.id().value()),
                NodeState::Dead(_) => return CallbackProgression::Continue,
                _ => None,
            };
            if id.is_none() || id != mine {
                others += 1;
            }
            CallbackProgression::Continue
        }),
        "list the nodes of prefix {prefix}"
    )?;
    if others > 0 {
        return Ok(false);
    }
    remove_half_removed_nodes(&config, prefix);
    // SAFETY: no process of this prefix is running (just checked; see the
    // caveat above): the segment is iceoryx2's counter of node ids.
    ctx!(
        unsafe { iceoryx2::testing::remove_global_mgmt_segment::<Sv>(&config) },
        "remove the node counter of prefix {prefix}"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_removed_nodes_go_and_whole_ones_stay() {
        let prefix = format!("halfrm{}_", std::process::id());
        let config = iceoryx2_config(&prefix).unwrap();
        let dir = std::path::PathBuf::from(config.global.node_dir().to_string());
        std::fs::create_dir_all(&dir).unwrap();
        // The test's files go, whatever it finds.
        struct Cleanup(std::path::PathBuf, String);
        impl Drop for Cleanup {
            fn drop(&mut self) {
                for e in std::fs::read_dir(&self.0).into_iter().flatten().flatten() {
                    if e.file_name().to_string_lossy().contains(&self.1) {
                        let _ = std::fs::remove_file(e.path());
                    }
                }
            }
        }
        let _cleanup = Cleanup(dir.clone(), prefix.clone());
        let old = std::time::SystemTime::now() - std::time::Duration::from_secs(5);
        let touch = |name: &str, when: std::time::SystemTime| {
            let f = std::fs::File::create(dir.join(name)).unwrap();
            f.set_modified(when).unwrap();
        };
        // Half removed: no `.node_monitor`.
        touch(&format!("{prefix}11.node_monitor_context"), old);
        touch(&format!("{prefix}11.node_monitor_owner_lock"), old);
        // Whole: all three.
        for s in ["", "_context", "_owner_lock"] {
            touch(&format!("{prefix}22.node_monitor{s}"), old);
        }
        // Being made right now: too young to touch.
        touch(
            &format!("{prefix}33.node_monitor_context"),
            std::time::SystemTime::now(),
        );
        // Another prefix's.
        touch(&format!("other{prefix}44.node_monitor_context"), old);
        remove_half_removed_nodes(&config, &prefix);
        let left = |name: String| dir.join(name).exists();
        assert!(!left(format!("{prefix}11.node_monitor_context")));
        assert!(!left(format!("{prefix}11.node_monitor_owner_lock")));
        assert!(left(format!("{prefix}22.node_monitor_context")));
        assert!(left(format!("{prefix}22.node_monitor_owner_lock")));
        assert!(left(format!("{prefix}33.node_monitor_context")));
        assert!(left(format!("other{prefix}44.node_monitor_context")));
    }
}
