//! The copying transport of the pipeline benchmark: the same four stages
//! as `skelstream run` (synthetic source, EDT, medial skeleton, tracker),
//! each its own process, passing the same messages through Unix domain
//! sockets (every byte copied into the kernel and out again), instead of
//! iceoryx2 shared memory.
//!
//! `uds_pipeline --frames N --fps F --width W --height H [--cpu C]` prints
//! one JSON object: end-to-end and per-hop latency quantiles (µs).
//! Each stage blocks in `read`: event-driven, like the iceoryx2 stages.

use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::process::{Command, Stdio};

use anyhow::{Context, Result, bail};
use skelstream_distmap::{Mask, Method, Scratch as DistScratch, Spacing, distance_map};
use skelstream_model::Model;
use skelstream_model::kinematics::Frame;
use skelstream_protocol::{Head, Skeleton, StageId, Trace};
use skelstream_runtime::process::{now_ns, pin_to_cpu};
use skelstream_runtime::skeleton_message::{read_skeleton, write_skeleton};
use skelstream_skeleton::{Graph, Params, Scratch, skeletonize_distmap};
use skelstream_source::synthetic::{Style, Trajectory, radii, render};
use skelstream_tracker::track::{TrackConfig, Tracker};
use skelstream_tracker::{Config, Solver};

struct Args {
    role: String,
    frames: u64,
    fps: f64,
    width: usize,
    height: usize,
    cpu: i64,
}

fn args() -> Result<Args> {
    let mut a = Args {
        role: "launch".into(),
        frames: 1000,
        fps: 60.0,
        width: 640,
        height: 480,
        cpu: -1,
    };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let v = it.next().with_context(|| format!("{k} needs a value"))?;
        match k.as_str() {
            "--role" => a.role = v,
            "--frames" => a.frames = v.parse()?,
            "--fps" => a.fps = v.parse()?,
            "--width" => a.width = v.parse()?,
            "--height" => a.height = v.parse()?,
            "--cpu" => a.cpu = v.parse()?,
            _ => bail!("unknown argument {k}"),
        }
    }
    Ok(a)
}

/// A message on the wire: the head (with its trace), then `len` bytes.
fn send(out: &mut impl Write, head: &Head, payload: &[u8]) -> std::io::Result<()> {
    // SAFETY: Head is repr(C) plain numbers.
    let h =
        unsafe { std::slice::from_raw_parts(head as *const Head as *const u8, size_of::<Head>()) };
    out.write_all(h)?;
    out.write_all(&(payload.len() as u64).to_le_bytes())?;
    out.write_all(payload)
}

/// Reads a message into `payload` (grown once to the largest size);
/// false at the end of the stream.
fn recv(input: &mut impl Read, head: &mut Head, payload: &mut Vec<u8>) -> std::io::Result<bool> {
    // SAFETY: Head is repr(C) plain numbers; any bytes are a valid Head.
    let h =
        unsafe { std::slice::from_raw_parts_mut(head as *mut Head as *mut u8, size_of::<Head>()) };
    match input.read_exact(h) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(false),
        Err(e) => return Err(e),
    }
    let mut len = [0u8; 8];
    input.read_exact(&mut len)?;
    payload.resize(u64::from_le_bytes(len) as usize, 0);
    input.read_exact(payload)?;
    Ok(true)
}

fn as_bytes<T>(v: &[T]) -> &[u8] {
    // SAFETY: plain numbers viewed as bytes.
    unsafe { std::slice::from_raw_parts(v.as_ptr() as *const u8, std::mem::size_of_val(v)) }
}

fn stage_main(a: &Args) -> Result<()> {
    if a.cpu >= 0 {
        pin_to_cpu(a.cpu as usize)?;
    }
    let (w, h) = (a.width, a.height);
    let mut input = std::io::stdin().lock();
    let mut output = std::io::BufWriter::with_capacity(1 << 16, std::io::stdout().lock());
    let mut head = Head::default();
    let mut buf = Vec::new();
    let model = Model::preset("arm3")?;
    match a.role.as_str() {
        "source" => {
            let style = Style::default();
            let tr = Trajectory::new(&model, &style, 42);
            let n = model.dof();
            let (mut q, mut r, mut fr) = (vec![0.0; n], vec![0.0; n], vec![Frame::default(); n]);
            let mut mask = vec![0u8; w * h];
            let period = (1e9 / a.fps) as u64;
            let start = now_ns();
            for t in 0..a.frames {
                let due = start + t * period;
                let now = now_ns();
                if due > now {
                    std::thread::sleep(std::time::Duration::from_nanos(due - now));
                }
                let received = now_ns();
                tr.params(t as usize, &mut q);
                radii(&model, &style, 42, t as usize, &mut r);
                render(&model, &q, &r, &mut fr, &mut mask, w, h);
                let mut trace = Trace {
                    capture_ns: due,
                    ..Trace::default()
                };
                trace.stages[StageId::Source.index()] = skelstream_protocol::Stamp {
                    received_ns: received,
                    published_ns: now_ns(),
                };
                head = Head {
                    seq: t,
                    index: t,
                    trace,
                    ..Head::default()
                };
                send(&mut output, &head, &mask)?;
                output.flush()?;
            }
        }
        "distmap" => {
            let (mut dist, mut scratch) = (vec![0f32; w * h], DistScratch::new());
            while recv(&mut input, &mut head, &mut buf)? {
                let received = now_ns();
                let m = Mask::packed(&buf, w, h)?;
                distance_map(Method::Edt, &m, Spacing::UNIT, &mut dist, &mut scratch)?;
                head.trace.stages[StageId::Distmap.index()] = skelstream_protocol::Stamp {
                    received_ns: received,
                    published_ns: now_ns(),
                };
                send(&mut output, &head, as_bytes(&dist))?;
                output.flush()?;
            }
        }
        "skeleton" => {
            let (mut mask, mut pixels, mut dist) =
                (vec![0u8; w * h], vec![0u8; w * h], vec![0f32; w * h]);
            let (mut graph, mut scratch) = (Graph::default(), Scratch::new());
            // SAFETY: Skeleton is plain numbers; all-zero is valid.
            let mut msg: Box<Skeleton> = unsafe { Box::new_zeroed().assume_init() };
            while recv(&mut input, &mut head, &mut buf)? {
                let received = now_ns();
                for (d, c) in dist.iter_mut().zip(buf.chunks_exact(4)) {
                    *d = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
                }
                skeletonize_distmap(
                    &dist,
                    (w, h),
                    &Params::default(),
                    &mut mask,
                    &mut pixels,
                    &mut graph,
                    &mut scratch,
                )?;
                write_skeleton(&graph, head, &mut msg);
                head.trace.stages[StageId::Skeleton.index()] = skelstream_protocol::Stamp {
                    received_ns: received,
                    published_ns: now_ns(),
                };
                msg.head = head;
                send(&mut output, &head, as_bytes(std::slice::from_ref(&*msg)))?;
                output.flush()?;
            }
        }
        "tracker" => {
            let mut tracker = Tracker::new(
                Solver::new(model.clone(), Config::default()),
                TrackConfig::default(),
            );
            let mut graph = Graph::default();
            // SAFETY: as above.
            let mut msg: Box<Skeleton> = unsafe { Box::new_zeroed().assume_init() };
            let mut e2e = Vec::with_capacity(a.frames as usize);
            let mut hops: [Vec<u64>; 3] = Default::default();
            while recv(&mut input, &mut head, &mut buf)? {
                let received = now_ns();
                // SAFETY: the bytes of a Skeleton, any value valid.
                unsafe {
                    std::ptr::copy_nonoverlapping(
                        buf.as_ptr(),
                        &mut *msg as *mut Skeleton as *mut u8,
                        buf.len().min(size_of::<Skeleton>()),
                    );
                }
                if read_skeleton(&msg, &mut graph).is_ok() {
                    tracker.track(&graph);
                }
                let t = &head.trace;
                e2e.push(now_ns() - t.capture_ns);
                let arrivals = [t.stages[1].received_ns, t.stages[2].received_ns, received];
                for k in 0..3 {
                    hops[k].push(arrivals[k].saturating_sub(t.stages[k].published_ns));
                }
            }
            let q = |v: &mut Vec<u64>| {
                v.sort_unstable();
                let at = |p: f64| {
                    v.get(((v.len().max(1) - 1) as f64 * p).round() as usize)
                        .copied()
                        .unwrap_or(0) as f64
                        / 1e3
                };
                serde_json::json!({"count": v.len(), "p50": at(0.5), "p90": at(0.9), "p99": at(0.99), "p999": at(0.999), "max": at(1.0)})
            };
            let [h0, h1, h2] = &mut hops;
            println!(
                "{}",
                serde_json::json!({
                    "transport": "unix domain sockets (copying)",
                    "width": w, "height": h, "fps": a.fps, "frames": a.frames,
                    "latency_us": {
                        "end_to_end": q(&mut e2e),
                        "source_to_distmap": q(h0),
                        "distmap_to_skeleton": q(h1),
                        "skeleton_to_tracker": q(h2),
                    }
                })
            );
        }
        r => bail!("unknown role {r}"),
    }
    Ok(())
}

fn launch(a: &Args) -> Result<()> {
    let exe = std::env::current_exe()?;
    let common = |role: &str| {
        let mut c = Command::new(&exe);
        c.args(["--role", role])
            .args([
                "--frames",
                &a.frames.to_string(),
                "--fps",
                &a.fps.to_string(),
            ])
            .args([
                "--width",
                &a.width.to_string(),
                "--height",
                &a.height.to_string(),
            ])
            .args(["--cpu", &a.cpu.to_string()]);
        c
    };
    let (s_out, d_in) = UnixStream::pair()?;
    let (d_out, k_in) = UnixStream::pair()?;
    let (k_out, t_in) = UnixStream::pair()?;
    let mut children = Vec::new();
    for (role, stdin, stdout) in [
        ("tracker", Some(t_in), None),
        ("skeleton", Some(k_in), Some(k_out)),
        ("distmap", Some(d_in), Some(d_out)),
        ("source", None, Some(s_out)),
    ] {
        let mut c = common(role);
        c.stdin(stdin.map_or(Stdio::null(), |s| {
            Stdio::from(std::os::fd::OwnedFd::from(s))
        }));
        match stdout {
            Some(s) => c.stdout(Stdio::from(std::os::fd::OwnedFd::from(s))),
            None => c.stdout(Stdio::inherit()),
        };
        children.push(c.spawn().with_context(|| format!("start {role}"))?);
    }
    for mut c in children {
        let s = c.wait()?;
        if !s.success() {
            bail!("a stage failed: {s}");
        }
    }
    Ok(())
}

fn main() -> Result<()> {
    let a = args()?;
    if a.role == "launch" {
        launch(&a)
    } else {
        stage_main(&a)
    }
}
