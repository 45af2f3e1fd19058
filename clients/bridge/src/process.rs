//! The `skelstream-bridge` process (also `skelstream bridge`): a local pipeline's
//! poses, skeletons and metrics out on Zenoh, under
//! `skelstream/<pipeline>/<topic>`, and frames published by remote hosts on
//! `skelstream/<pipeline>/frames` into the local pipeline. Event-driven on
//! the iceoryx2 side (it waits on the topics' listeners); one copy from
//! shared memory onto the network, one from the network into a loaned
//! frame. Its own metrics (stage index `skelstream_protocol::StageId::Bridge.index()`) carry the
//! hop from the tracker and the age of each pose when it leaves the host.

use std::process::ExitCode;
use std::time::Duration;

use crate::{Kind, decode, key, message, value};
use anyhow::Result;
use skelstream_protocol::{FrameHeader, Pose, StageId, StageMetrics, Topic};
use skelstream_runtime::Ipc;
use skelstream_runtime::ipc::{drain, notify};
use skelstream_runtime::metrics::StageStats;
use skelstream_runtime::port::{Frames, Input, Output, Poses};
use skelstream_runtime::process::now_ns;
use skelstream_runtime::stage::{install_stop_handlers, stop_requested, wait};
use zenoh::Wait;

/// skelstream over Zenoh: a local pipeline's poses, skeletons and metrics
/// out under `skelstream/<pipeline>/<topic>`, remote frames on
/// `skelstream/<pipeline>/frames` in. The launcher starts it when
/// `[bridge] enabled = true`; run by hand, it bridges a running pipeline.
#[derive(Clone, clap::Parser)]
#[command(name = "skelstream-bridge", version)]
struct Args {
    /// The local pipeline's name.
    #[arg(long, default_value = "skelstream")]
    pipeline: String,
    /// The local pipeline's iceoryx2 resource prefix.
    #[arg(long = "ipc-prefix", default_value = "iox2_")]
    prefix: String,
    /// Subscriber slots of the pipeline's topics (`pipeline.consumers`).
    #[arg(long, default_value_t = 3)]
    consumers: usize,
    /// Largest remote frame taken in, pixels (`pipeline.max_width` ×
    /// `max_height`); larger ones are refused and counted.
    #[arg(long, default_value_t = 640 * 480)]
    max_pixels: usize,
    /// A Zenoh config file (JSON5); --connect and --listen add to it.
    #[arg(long, value_name = "FILE")]
    zenoh_config: Option<String>,
    /// A Zenoh endpoint to connect to (tcp/HOST:PORT); repeatable.
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// A Zenoh endpoint to listen on (tcp/HOST:PORT); repeatable.
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Exit when this process (the launcher) does.
    #[arg(long, value_name = "PID")]
    parent: Option<u32>,
    /// How many times the launcher restarted this bridge.
    #[arg(long, default_value_t = 0)]
    restarts: u32,
    /// The launcher's ledger directory (see `skelstream_runtime::ledger`).
    #[arg(long, value_name = "DIR")]
    ledgers: Option<std::path::PathBuf>,
}

fn args() -> Result<Args, clap::Error> {
    <Args as clap::Parser>::try_parse()
}

fn zenoh_config(a: &Args) -> Result<zenoh::Config> {
    let mut c = match &a.zenoh_config {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| anyhow::anyhow!("zenoh config {path}: {e}"))?,
        None => {
            let mut c = zenoh::Config::default();
            // Explicit endpoints only: no multicast scouting on the LAN.
            c.insert_json5("scouting/multicast/enabled", "false")
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            c
        }
    };
    let list = |v: &[String]| serde_json::to_string(v).expect("strings serialise");
    if !a.connect.is_empty() {
        c.insert_json5("connect/endpoints", &list(&a.connect))
            .map_err(|e| anyhow::anyhow!("--connect: {e}"))?;
    }
    if !a.listen.is_empty() {
        c.insert_json5("listen/endpoints", &list(&a.listen))
            .map_err(|e| anyhow::anyhow!("--listen: {e}"))?;
    }
    Ok(c)
}

fn node(a: &Args, role: &str) -> Result<Ipc> {
    let mut ipc = Ipc::new(&a.pipeline, role, &a.prefix)?;
    ipc.consumers = a.consumers;
    Ok(ipc)
}

/// Remote frames into the local pipeline (its own thread and node: the
/// iceoryx2 ports are not shared between threads).
fn frames_in(a: &Args, session: zenoh::Session) -> Result<()> {
    let ipc = node(a, "bridge-frames")?;
    // The remote frames keep their seq and trace; their index is this
    // publisher's own.
    let mut output = Output::<Frames>::open_slice(&ipc, StageId::Source, a.max_pixels)?;
    let sub = session
        .declare_subscriber(key(&a.pipeline, "frames"))
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribe to remote frames: {e}"))?;
    let mut refused = 0u64;
    while !stop_requested() {
        let Ok(Some(sample)) = sub.recv_timeout(Duration::from_millis(200)) else {
            continue;
        };
        let received_ns = now_ns();
        let bytes = sample.payload().to_bytes();
        let parsed = decode(&bytes)
            .map_err(|e| e.to_string())
            .and_then(|(k, body)| {
                if k != Kind::Frame {
                    return Err(format!("a {k:?} message on the frames key"));
                }
                let (h, pixels): (FrameHeader, &[u8]) =
                    value(k, body, false).map_err(|e| e.to_string())?;
                skelstream_runtime::validate::frame(&h, pixels.len(), a.max_pixels)?;
                Ok((h, pixels))
            });
        let (h, pixels) = match parsed {
            Ok(v) => v,
            Err(why) => {
                refused += 1;
                if refused <= 10 || refused.is_multiple_of(1000) {
                    tracing::warn!(refused, "remote frame refused: {why}");
                }
                continue;
            }
        };
        let Ok(mut s) = output.loan_slice(pixels.len()) else {
            continue;
        };
        s.payload_mut().copy_from_slice(pixels);
        *s.user_header_mut() = h;
        // The bridge is these frames' local source: its stamp (from the
        // frame's arrival to its publication) replaces the remote one,
        // whose clock is another host's.
        let _ = output.send(s, h.head, received_ns);
    }
    Ok(())
}

fn run(a: Args, session: zenoh::Session) -> Result<()> {
    // With peers to connect to, wait (a while) until one is there, so that
    // what the pipeline sends first is not lost.
    if !a.connect.is_empty() {
        let t0 = std::time::Instant::now();
        while session.info().peers_zid().wait().next().is_none()
            && t0.elapsed() < Duration::from_secs(10)
        {
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    let (a2, s2) = (a.clone(), session.clone());
    let remote = std::thread::spawn(move || {
        if let Err(e) = frames_in(&a2, s2) {
            tracing::error!("remote frames: {e:#}");
        }
    });
    let result = forward(&a, session);
    // The remote frames' thread sees the stop within its 200 ms receive
    // timeout; joined, its iceoryx2 node is dropped, not left behind.
    if result.is_err() {
        skelstream_runtime::stage::request_stop();
    }
    let _ = remote.join();
    result
}

fn forward(a: &Args, session: zenoh::Session) -> Result<()> {
    let ipc = node(a, "bridge")?;
    let pose_in = Input::<Poses>::open(&ipc)?;
    let skel_in = ipc.subscriber(&ipc.skeleton()?)?;
    let metrics_svc = ipc.metrics()?;
    let metrics_in = ipc.subscriber(&metrics_svc)?;
    let metrics_out = ipc.publisher(&metrics_svc)?;
    let metrics_note = ipc.notifier(Topic::Metrics)?;
    let (skel_listener, metrics_listener) = (
        ipc.listener(Topic::Skeleton)?,
        ipc.listener(Topic::Metrics)?,
    );
    let listeners = [&pose_in.listener, &skel_listener, &metrics_listener];
    let put = |topic: &str| {
        session
            .declare_publisher(key(&a.pipeline, topic))
            .wait()
            .map_err(|e| anyhow::anyhow!("zenoh publisher {topic}: {e}"))
    };
    let (pose_out, skel_out, metrics_z) = (put("pose")?, put("skeleton")?, put("metrics")?);
    let mut stats =
        skelstream_runtime::stage::open_stats(StageId::Bridge, a.restarts, a.ledgers.as_deref())?;
    let publish_own = |stats: &mut StageStats| {
        let mut m = StageMetrics::default();
        stats.snapshot(&mut m);
        if metrics_out.send_copy(m).is_ok() {
            notify(&metrics_note);
        }
    };
    publish_own(&mut stats);
    let mut last = now_ns();
    while !stop_requested() {
        if wait(&listeners, Duration::from_millis(250)) != 0 {
            for l in listeners {
                drain(l);
            }
        }
        while let Ok(Some(p)) = pose_in.next(&mut stats) {
            let received = p.received_ns;
            let pose: Pose = *p.sample;
            drop(p);
            // Zenoh owns what it sends: the message is written once, into
            // its own buffer.
            match pose_out.put(message(Kind::Pose, &pose, &[])).wait() {
                Ok(()) => stats.published_output(&pose.head.trace, received, now_ns()),
                Err(_) => stats.error(),
            }
        }
        while let Ok(Some(s)) = skel_in.receive() {
            let bytes = message(Kind::Skeleton, &*s, &[]);
            drop(s);
            let _ = skel_out.put(bytes).wait();
        }
        while let Ok(Some(m)) = metrics_in.receive() {
            if m.stage as usize != StageId::Bridge.index() {
                let _ = metrics_z.put(message(Kind::Metrics, &*m, &[])).wait();
            }
        }
        let now = now_ns();
        if now > last + 250_000_000 {
            publish_own(&mut stats);
            last = now;
        }
    }
    publish_own(&mut stats);
    Ok(())
}

/// The process: `skelstream-bridge`'s `main` (its binary is in
/// `clients/cli`, beside the other processes `skelstream run` starts).
pub fn main() -> ExitCode {
    skelstream_runtime::logging::init("skelstream-bridge");
    install_stop_handlers();
    let a = match args() {
        Ok(a) => a,
        // --help and --version.
        Err(e) if !e.use_stderr() => {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            let line = skelstream_runtime::logging::one_line(&e.to_string());
            tracing::error!("{line}");
            return ExitCode::from(2);
        }
    };
    if let Some(p) = a.parent
        && !skelstream_runtime::process::terminate_with_parent(p)
    {
        return ExitCode::from(2);
    }
    // A config or endpoint that cannot be read, or a listening address
    // already taken, is refused before any work (exit 2), like a bad flag.
    let session = match zenoh_config(&a).and_then(|c| {
        zenoh::open(c)
            .wait()
            .map_err(|e| anyhow::anyhow!("open the zenoh session: {e}"))
    }) {
        Ok(s) => s,
        Err(e) => {
            tracing::error!("{e:#}");
            return ExitCode::from(2);
        }
    };
    let prefix = a.prefix.clone();
    let result = run(a, session);
    // Its nodes are gone: the last one out of a private prefix removes
    // iceoryx2's node counter (as the launcher and clients do).
    if prefix != skelstream_runtime::ipc::DEFAULT_PREFIX {
        let _ = skelstream_runtime::ipc::remove_counter_if_unused(&prefix, None);
    }
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::from(1)
        }
    }
}
