//! A client of a running skelstream pipeline, for consumers and for
//! multi-process integration tests.
//!
//! - [`Client::connect`] joins a pipeline by name (and resource prefix);
//!   [`Client::poses`], [`Client::skeletons`], [`Client::distmaps`] and
//!   [`Client::metrics`] subscribe to its topics. Reading is event-driven
//!   (`next(timeout)` blocks on the topic's event listener) and zero-copy:
//!   a sample borrows the shared memory it was published in, and is
//!   released when dropped.
//! - [`Client::injector`] publishes frames into the pipeline, written
//!   straight into loaned shared memory.
//! - [`Pipeline`] spawns a whole pipeline (`skelstream run`) under a unique
//!   name and prefix, for a test: wait for N poses with a timeout, stop it,
//!   read its report.
//!
//! ```no_run
//! use std::time::Duration;
//! let client = skelstream_client::Client::connect("skelstream", "iox2_")?;
//! let mut poses = client.poses()?;
//! while let Some(pose) = poses.next(Duration::from_secs(1))? {
//!     println!("frame {}: {:?}", pose.head.seq, &pose.params[..pose.dof as usize]);
//! }
//! # Ok::<(), skelstream_client::ClientError>(())
//! ```

use std::ops::Deref;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use skelstream_protocol::{
    DistHeader, FrameHeader, GroundTruth, Head, Pose, Skeleton, StageId, StageMetrics, Topic,
    Trace, pixel,
};
use skelstream_runtime::Ipc;
use skelstream_runtime::iceoryx2::port::listener::Listener;
use skelstream_runtime::iceoryx2::port::subscriber::Subscriber;
use skelstream_runtime::iceoryx2::sample::Sample;
use skelstream_runtime::ipc::{Sv, drain};
use skelstream_runtime::port::{Frames, Output};
use skelstream_runtime::process::now_ns;

pub use skelstream_protocol;
pub use skelstream_skeleton::Graph;

#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error(transparent)]
    Ipc(#[from] skelstream_runtime::IpcError),
    #[error("{0}")]
    Receive(String),
    #[error("frame of {width}x{height}: {why}")]
    Frame {
        width: usize,
        height: usize,
        why: String,
    },
    #[error(transparent)]
    Skeleton(#[from] skelstream_runtime::skeleton_message::SkeletonMessageError),
    #[error("pipeline: {0}")]
    Pipeline(String),
    #[error("timed out after {0:?}: {1}")]
    Timeout(Duration, String),
}

pub type Result<T> = std::result::Result<T, ClientError>;

/// A connection to one pipeline. It opens the pipeline's services and
/// never creates them: connect to a running pipeline, or call
/// [`Client::wait_ready`] first.
pub struct Client {
    ipc: Ipc,
    prefix: String,
}

impl Drop for Client {
    /// The last node of a private resource prefix to go removes
    /// iceoryx2's node counter of the prefix: nothing is left in /dev/shm.
    fn drop(&mut self) {
        if self.prefix != skelstream_runtime::ipc::DEFAULT_PREFIX {
            let _ = skelstream_runtime::ipc::remove_counter_if_unused(
                &self.prefix,
                Some(&self.ipc.node),
            );
        }
    }
}

impl Client {
    /// Joins the pipeline `name` of resource prefix `prefix` (`iox2_` by
    /// default in `skelstream run`).
    pub fn connect(name: &str, prefix: &str) -> Result<Client> {
        let role = format!("client{}x{}", std::process::id(), now_ns() % 1_000_000);
        let mut ipc = Ipc::new(name, &role, prefix)?;
        // A client never creates a service: it would fix its settings
        // (subscriber slots, buffers) for the pipeline that comes later.
        ipc.create = false;
        Ok(Client {
            ipc,
            prefix: prefix.to_string(),
        })
    }

    pub fn poses(&self) -> Result<Stream<Pose, ()>> {
        Ok(Stream {
            subscriber: self.ipc.subscriber(&self.ipc.pose()?)?,
            listener: self.ipc.listener(Topic::Pose)?,
        })
    }

    pub fn skeletons(&self) -> Result<Stream<Skeleton, ()>> {
        Ok(Stream {
            subscriber: self.ipc.subscriber(&self.ipc.skeleton()?)?,
            listener: self.ipc.listener(Topic::Skeleton)?,
        })
    }

    pub fn truths(&self) -> Result<Stream<GroundTruth, ()>> {
        Ok(Stream {
            subscriber: self.ipc.subscriber(&self.ipc.truth()?)?,
            listener: self.ipc.listener(Topic::Truth)?,
        })
    }

    /// Whether the pipeline's source publishes ground truth (the
    /// synthetic source does).
    pub fn has_truth(&self) -> Result<bool> {
        use skelstream_runtime::iceoryx2::service::port_factory::PortFactory;
        Ok(self.ipc.truth()?.dynamic_config().number_of_publishers() > 0)
    }

    pub fn metrics(&self) -> Result<Stream<StageMetrics, ()>> {
        Ok(Stream {
            subscriber: self.ipc.subscriber(&self.ipc.metrics()?)?,
            listener: self.ipc.listener(Topic::Metrics)?,
        })
    }

    pub fn distmaps(&self) -> Result<SliceStream<f32, DistHeader>> {
        Ok(SliceStream {
            subscriber: self.ipc.slice_subscriber(&self.ipc.distmap()?)?,
            listener: self.ipc.listener(Topic::Distmap)?,
        })
    }

    pub fn frames(&self) -> Result<SliceStream<u8, FrameHeader>> {
        Ok(SliceStream {
            subscriber: self.ipc.slice_subscriber(&self.ipc.frames()?)?,
            listener: self.ipc.listener(Topic::Frames)?,
        })
    }

    /// The gray frames the silhouettes were segmented from, when the
    /// pipeline publishes them (`source.publish_gray`; an error when it
    /// does not: the service does not exist).
    pub fn camera(&self) -> Result<SliceStream<u8, FrameHeader>> {
        Ok(SliceStream {
            subscriber: self.ipc.slice_subscriber(&self.ipc.camera()?)?,
            listener: self.ipc.listener(Topic::Camera)?,
        })
    }

    /// Joins the pipeline once it is up: [`Client::connect`] then
    /// [`Client::wait_ready`].
    pub fn connect_when_ready(name: &str, prefix: &str, timeout: Duration) -> Result<Client> {
        let c = Client::connect(name, prefix)?;
        c.wait_ready(timeout).map_err(|e| {
            ClientError::Pipeline(format!("`{name}` (prefix {prefix}) is not running: {e}"))
        })?;
        Ok(c)
    }

    /// Waits until every stage of the pipeline has reported its metrics
    /// (its ports are up), or fails after `timeout`.
    pub fn wait_ready(&self, timeout: Duration) -> Result<()> {
        let deadline = Instant::now() + timeout;
        // The services exist once the pipeline's first stage is up.
        let mut metrics = loop {
            match self.metrics() {
                Ok(m) => break m,
                Err(e) if Instant::now() >= deadline => {
                    return Err(ClientError::Timeout(timeout, format!("no pipeline: {e}")));
                }
                Err(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        };
        let mut seen = [false; skelstream_protocol::STAGES];
        while !seen.iter().all(|&s| s) {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(ClientError::Timeout(
                    timeout,
                    format!("stages up: {seen:?}"),
                ));
            }
            if let Some(m) = metrics.next(left)?
                && let Some(s) = seen.get_mut(m.stage as usize)
            {
                *s = true;
            }
        }
        Ok(())
    }

    /// A publisher of frames of up to `max_pixels` into the pipeline (a
    /// second source beside its own: the pipeline's QoS allows two).
    pub fn injector(&self, max_pixels: usize) -> Result<Injector> {
        Ok(Injector {
            output: Output::open_slice(&self.ipc, StageId::Source, max_pixels)?,
            max_pixels,
        })
    }
}

/// A borrowed message in shared memory: derefs to the payload; released
/// to the publisher when dropped.
pub struct Message<
    T: std::fmt::Debug + skelstream_runtime::iceoryx2::prelude::ZeroCopySend + 'static,
> {
    sample: Sample<Sv, T, ()>,
}

impl<T: std::fmt::Debug + skelstream_runtime::iceoryx2::prelude::ZeroCopySend> Deref
    for Message<T>
{
    type Target = T;
    fn deref(&self) -> &T {
        self.sample.payload()
    }
}

impl Message<Skeleton> {
    /// The skeleton as a graph, checked (counts and indices in range).
    pub fn graph(&self, into: &mut Graph) -> Result<()> {
        Ok(skelstream_runtime::skeleton_message::read_skeleton(
            self, into,
        )?)
    }
}

/// Blocks until the listener has an event or the deadline passes.
fn wait_on(listener: &Listener<Sv>, deadline: Instant) {
    let left = deadline.saturating_duration_since(Instant::now());
    skelstream_runtime::stage::wait(&[listener], left);
    drain(listener);
}

/// A topic of fixed-size messages.
pub struct Stream<
    T: std::fmt::Debug + skelstream_runtime::iceoryx2::prelude::ZeroCopySend + 'static,
    H: std::fmt::Debug + skelstream_runtime::iceoryx2::prelude::ZeroCopySend,
> {
    subscriber: Subscriber<Sv, T, H>,
    listener: Listener<Sv>,
}

impl<T: std::fmt::Debug + skelstream_runtime::iceoryx2::prelude::ZeroCopySend> Stream<T, ()> {
    /// The next message, waiting up to `timeout` for it (None then).
    pub fn next(&mut self, timeout: Duration) -> Result<Option<Message<T>>> {
        let deadline = Instant::now() + timeout;
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => return Ok(Some(Message { sample })),
                Ok(None) => {}
                Err(e) => return Err(ClientError::Receive(format!("{e:?}"))),
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
            wait_on(&self.listener, deadline);
        }
    }
}

/// A borrowed slice message: `header()` and `data()`.
pub struct SliceMessage<
    T: std::fmt::Debug + skelstream_runtime::iceoryx2::prelude::ZeroCopySend + 'static,
    H: std::fmt::Debug + skelstream_runtime::iceoryx2::prelude::ZeroCopySend,
> {
    sample: Sample<Sv, [T], H>,
}

impl<
    T: std::fmt::Debug + skelstream_runtime::iceoryx2::prelude::ZeroCopySend,
    H: std::fmt::Debug + skelstream_runtime::iceoryx2::prelude::ZeroCopySend,
> SliceMessage<T, H>
{
    pub fn header(&self) -> &H {
        self.sample.user_header()
    }
    pub fn data(&self) -> &[T] {
        self.sample.payload()
    }
}

/// A topic of slices (frames, distance maps). Latest frame wins: the
/// buffer holds one, so a slow reader sees the newest.
pub struct SliceStream<
    T: std::fmt::Debug + skelstream_runtime::iceoryx2::prelude::ZeroCopySend + 'static,
    H: std::fmt::Debug + skelstream_runtime::iceoryx2::prelude::ZeroCopySend,
> {
    subscriber: Subscriber<Sv, [T], H>,
    listener: Listener<Sv>,
}

impl<
    T: std::fmt::Debug + skelstream_runtime::iceoryx2::prelude::ZeroCopySend,
    H: std::fmt::Debug + skelstream_runtime::iceoryx2::prelude::ZeroCopySend,
> SliceStream<T, H>
{
    pub fn next(&mut self, timeout: Duration) -> Result<Option<SliceMessage<T, H>>> {
        let deadline = Instant::now() + timeout;
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => return Ok(Some(SliceMessage { sample })),
                Ok(None) => {}
                Err(e) => return Err(ClientError::Receive(format!("{e:?}"))),
            }
            if Instant::now() >= deadline {
                return Ok(None);
            }
            wait_on(&self.listener, deadline);
        }
    }
}

/// Publishes silhouettes into a pipeline.
pub struct Injector {
    output: Output<Frames>,
    max_pixels: usize,
}

impl Injector {
    /// Loans a `width × height` frame, lets `fill` write the silhouette
    /// (nonzero = foreground) straight into shared memory, and publishes
    /// it as frame `seq`, captured now.
    pub fn send_with(
        &mut self,
        seq: u64,
        width: usize,
        height: usize,
        fill: impl FnOnce(&mut [u8]),
    ) -> Result<()> {
        let err = |why: &str| ClientError::Frame {
            width,
            height,
            why: why.into(),
        };
        if width == 0 || height == 0 || width * height > self.max_pixels {
            return Err(err("empty or beyond the injector's maximum"));
        }
        let received_ns = now_ns();
        let mut sample = self
            .output
            .loan_slice(width * height)
            .map_err(|e| err(&e.to_string()))?;
        fill(sample.payload_mut());
        let head = Head {
            seq,
            trace: Trace {
                capture_ns: received_ns,
                ..Trace::default()
            },
            // index and origin: this client's port, and the stage it
            // enters, write them.
            ..Head::default()
        };
        *sample.user_header_mut() = FrameHeader {
            head,
            width: width as u32,
            height: height as u32,
            stride: width as u32,
            format: pixel::MASK8,
        };
        self.output
            .send(sample, head, received_ns)
            .map_err(|e| err(&e.to_string()))?;
        Ok(())
    }

    /// Publishes a copy of `mask`.
    pub fn send(&mut self, seq: u64, mask: &[u8], width: usize, height: usize) -> Result<()> {
        if mask.len() != width * height {
            return Err(ClientError::Frame {
                width,
                height,
                why: format!("mask has {} bytes", mask.len()),
            });
        }
        self.send_with(seq, width, height, |out| out.copy_from_slice(mask))
    }
}

/// A pipeline spawned for a test: `skelstream run` with a unique name and
/// resource prefix. Dropping it stops it.
pub struct Pipeline {
    child: Option<Child>,
    pub name: String,
    pub prefix: String,
    report: PathBuf,
    dir: PathBuf,
}

/// How to spawn a [`Pipeline`].
pub struct PipelineBuilder {
    binary: PathBuf,
    args: Vec<String>,
    stdin: bool,
}

impl PipelineBuilder {
    /// `binary`: the `skelstream` executable (the stage binaries beside it).
    pub fn new(binary: impl AsRef<Path>) -> Self {
        PipelineBuilder {
            binary: binary.as_ref().to_path_buf(),
            args: Vec::new(),
            stdin: false,
        }
    }
    /// Extra `skelstream run` arguments (`--model`, `--fps`, `--frames`,
    /// `--source`, `--config`, ...).
    pub fn args<I: IntoIterator<Item = S>, S: Into<String>>(mut self, args: I) -> Self {
        self.args.extend(args.into_iter().map(Into::into));
        self
    }
    /// Give the pipeline a stdin pipe that stays open (a y4m source that
    /// waits: the pipeline then only sees injected frames). Its frames are
    /// 640×480 unless `--width`/`--height` are among the `args` (the
    /// stream never says its size).
    pub fn idle_source(mut self) -> Self {
        self.args
            .extend(["--source".to_string(), "y4m".to_string()]);
        self.stdin = true;
        self
    }

    pub fn spawn(self) -> Result<Pipeline> {
        static COUNTER: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let k = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let id = format!("{}x{k}", std::process::id());
        let (name, prefix) = (format!("test-{id}"), format!("t{id}_"));
        let dir = std::env::temp_dir().join(format!("skelstream-client-{id}"));
        std::fs::create_dir_all(&dir).map_err(|e| ClientError::Pipeline(e.to_string()))?;
        let report = dir.join("report.json");
        let sized = self.args.iter().any(|a| a == "--width" || a == "--height");
        let size: &[&str] = match self.stdin && !sized {
            true => &["--width", "640", "--height", "480"],
            false => &[],
        };
        let child = Command::new(&self.binary)
            .args([
                "run",
                "--quiet",
                "--pipeline",
                &name,
                "--ipc-prefix",
                &prefix,
                "--report",
            ])
            .arg(&report)
            .args(&self.args)
            .args(size)
            .stdin(if self.stdin {
                Stdio::piped()
            } else {
                Stdio::null()
            })
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| ClientError::Pipeline(format!("start {}: {e}", self.binary.display())))?;
        Ok(Pipeline {
            child: Some(child),
            name,
            prefix,
            report,
            dir,
        })
    }
}

impl Pipeline {
    pub fn client(&self) -> Result<Client> {
        Client::connect(&self.name, &self.prefix)
    }

    /// Waits until every stage has reported its metrics (its ports are
    /// up), or fails after `timeout`.
    pub fn wait_ready(&self, timeout: Duration) -> Result<()> {
        self.client()?.wait_ready(timeout)
    }

    /// Collects the next `n` poses (copied out of shared memory), or fails
    /// after `timeout`.
    pub fn wait_for_poses(&self, n: usize, timeout: Duration) -> Result<Vec<Pose>> {
        let client = self.client()?;
        let mut poses = client.poses()?;
        let deadline = Instant::now() + timeout;
        let mut out = Vec::with_capacity(n);
        while out.len() < n {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(ClientError::Timeout(
                    timeout,
                    format!("{} of {n} poses", out.len()),
                ));
            }
            if let Some(p) = poses.next(left)? {
                out.push(*p);
            }
        }
        Ok(out)
    }

    /// Stops the pipeline (SIGTERM) and returns its report.
    pub fn stop(mut self) -> Result<serde_json::Value> {
        let mut child = self
            .child
            .take()
            .ok_or_else(|| ClientError::Pipeline("already stopped".into()))?;
        // SAFETY: kill has no memory effects.
        unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
        let deadline = Instant::now() + Duration::from_secs(30);
        let status = loop {
            if let Some(s) = child
                .try_wait()
                .map_err(|e| ClientError::Pipeline(e.to_string()))?
            {
                break s;
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                return Err(ClientError::Timeout(
                    Duration::from_secs(30),
                    "the pipeline did not stop".into(),
                ));
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        if !status.success() {
            return Err(ClientError::Pipeline(format!(
                "skelstream run exited with {status}"
            )));
        }
        let text = std::fs::read_to_string(&self.report)
            .map_err(|e| ClientError::Pipeline(format!("report: {e}")))?;
        serde_json::from_str(&text).map_err(|e| ClientError::Pipeline(format!("report: {e}")))
    }
}

impl Drop for Pipeline {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            // SAFETY: kill has no memory effects.
            unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
            let _ = c.wait();
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
