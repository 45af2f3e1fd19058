//! `skelstream record`: the poses of a running pipeline as JSON Lines, and
//! an annotated video (GIF) or PNG frames: the silhouette, the skeleton
//! graph, the fitted model (bones, joints, effectors), the frame number
//! and the latency. A person sees at a glance whether tracking holds.

use std::collections::VecDeque;
use std::io::{BufWriter, IsTerminal, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use image::{Rgb, RgbImage};
use skelstream_client::Graph;
use skelstream_model::Model;
use skelstream_model::kinematics::{Frame, Point, forward, point, rotate};
use skelstream_protocol::{GroundTruth, Pose, StageId, model_name, pose_status};

use crate::draw::{line, marker};

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    target: crate::PipelineArgs,
    /// Stop after this many poses (default: until Ctrl-C).
    #[arg(long)]
    frames: Option<u64>,
    /// The poses, one JSON object per line.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// An annotated GIF.
    #[arg(long)]
    video: Option<PathBuf>,
    /// Annotated frames as PNG files (frame-000000.png, ...).
    #[arg(long)]
    frames_dir: Option<PathBuf>,
    /// The silhouettes themselves as PNG (0/255), for `skelstream replay
    /// --frames`.
    #[arg(long)]
    silhouettes: Option<PathBuf>,
    /// Every recorded pose's frame as a trace for Perfetto
    /// (ui.perfetto.dev) or chrome://tracing: a track per stage, a slice
    /// per frame per stage, flows across the processes, hops, drops and
    /// late frames.
    #[arg(long, value_name = "FILE")]
    trace: Option<PathBuf>,
    /// With --trace: a pose later than this after its capture is marked
    /// late (default: the frame period, from the poses' capture times).
    #[arg(long, value_name = "MS")]
    late_ms: Option<f64>,
    /// The model, to draw it (default: the preset named in the poses).
    #[arg(long)]
    model: Option<String>,
    /// Give up after this many seconds without a pose.
    #[arg(long, default_value_t = 10)]
    timeout: u64,
}

/// A few recent items by frame sequence, to pair a pose with its frame,
/// skeleton and truth (they arrive on separate topics).
struct Recent<T> {
    items: VecDeque<(u64, T)>,
    capacity: usize,
}

impl<T> Recent<T> {
    fn new(capacity: usize) -> Self {
        Recent {
            items: VecDeque::with_capacity(capacity),
            capacity,
        }
    }
    fn push(&mut self, seq: u64, t: T) {
        if self.items.len() == self.capacity {
            self.items.pop_front();
        }
        self.items.push_back((seq, t));
    }
    fn get(&self, seq: u64) -> Option<&T> {
        self.items
            .iter()
            .rev()
            .find(|(s, _)| *s == seq)
            .map(|(_, t)| t)
    }
    /// The item of `seq`, or the newest one: with its `seq`.
    fn get_or_newest(&self, seq: u64) -> Option<(u64, &T)> {
        self.items
            .iter()
            .rev()
            .find(|(s, _)| *s == seq)
            .or(self.items.back())
            .map(|(s, t)| (*s, t))
    }
}

/// A pixel of the camera's gray frame under the overlay: background
/// dimmed to 3/4, silhouette tinted blue, so that the segmentation shows.
pub fn over_gray(g: u8, foreground: bool) -> [u8; 3] {
    let g = g as u16;
    if foreground {
        [g / 2, (g / 2 + 50).min(255), (g / 2 + 110).min(255)].map(|v| v as u8)
    } else {
        [(g * 3 / 4) as u8; 3]
    }
}

/// A frame topic and its recent frames, by `seq`.
struct Images {
    stream: Option<skelstream_client::SliceStream<u8, skelstream_protocol::FrameHeader>>,
    recent: Recent<FrameCopy>,
}

impl Images {
    fn take(&mut self) -> Result<()> {
        if let Some(f) = self.stream.as_mut() {
            while let Some(m) = f.next(Duration::ZERO)? {
                let h = *m.header();
                self.recent.push(
                    h.head.seq,
                    (
                        h.width as usize,
                        h.height as usize,
                        h.stride as usize,
                        m.data().to_vec(),
                    ),
                );
            }
        }
        Ok(())
    }
}

/// A frame's rows without their padding.
fn packed((w, h, stride, data): &FrameCopy) -> Vec<u8> {
    data.chunks(*stride)
        .take(*h)
        .flat_map(|r| r[..*w].iter().copied())
        .collect()
}

fn us(a: u64, b: u64) -> f64 {
    b.saturating_sub(a) as f64 / 1e3
}

pub fn pose_json(p: &Pose, truth: Option<&GroundTruth>) -> serde_json::Value {
    let t = &p.head.trace;
    let (dof, ne) = (p.dof as usize, p.effector_count as usize);
    let mut v = serde_json::json!({
        "seq": p.head.seq,
        "capture_ns": t.capture_ns,
        "model": model_name(p),
        "status": match p.status { pose_status::TRACKED => "tracked", pose_status::REACQUIRED => "reacquired", pose_status::SEARCHING => "searching", _ => "lost" },
        "confidence": p.confidence,
        "scale": p.scale,
        "capture_realtime_ns": p.capture_realtime_ns,
        "cut": p.flags & skelstream_protocol::pose_flags::CUT != 0,
        "calibrating": p.flags & skelstream_protocol::pose_flags::CALIBRATING != 0,
        "params": &p.params[..dof.min(skelstream_protocol::MAX_DOF)],
        "effectors": &p.effectors[..ne.min(skelstream_protocol::MAX_EFFECTORS)],
        "matched": p.matched[..ne.min(skelstream_protocol::MAX_EFFECTORS)].iter().map(|&m| m != 0).collect::<Vec<_>>(),
        "residual_px": p.residual,
        "latency_us": {
            "end_to_end": us(t.capture_ns, t.stages[StageId::Tracker.index()].published_ns),
            "source": us(t.stages[0].received_ns, t.stages[0].published_ns),
            "distmap": us(t.stages[1].received_ns, t.stages[1].published_ns),
            "skeleton": us(t.stages[2].received_ns, t.stages[2].published_ns),
            "tracker": us(t.stages[3].received_ns, t.stages[3].published_ns),
        },
    });
    if let Some(g) = truth {
        v["truth"] = serde_json::json!({
            "params": &g.params[..(g.dof as usize).min(skelstream_protocol::MAX_DOF)],
            "effectors": &g.effectors[..(g.effector_count as usize).min(skelstream_protocol::MAX_EFFECTORS)],
        });
    }
    v
}

/// 3×5 digits, for the frame number and the latency.
const DIGITS: [[u8; 5]; 10] = [
    [7, 5, 5, 5, 7],
    [2, 6, 2, 2, 7],
    [7, 1, 7, 4, 7],
    [7, 1, 7, 1, 7],
    [5, 5, 7, 1, 1],
    [7, 4, 7, 1, 7],
    [7, 4, 7, 5, 7],
    [7, 1, 1, 1, 1],
    [7, 5, 7, 5, 7],
    [7, 5, 7, 1, 7],
];

fn text(img: &mut RgbImage, x0: u32, y0: u32, s: &str, c: Rgb<u8>) {
    let mut x = x0;
    for ch in s.chars() {
        if let Some(d) = ch.to_digit(10) {
            for (row, bits) in DIGITS[d as usize].iter().enumerate() {
                for col in 0..3 {
                    if bits & (4 >> col) != 0 {
                        for k in 0..4 {
                            let (px, py) = (x + col * 2 + k % 2, y0 + row as u32 * 2 + k / 2);
                            if px < img.width() && py < img.height() {
                                img.put_pixel(px, py, c);
                            }
                        }
                    }
                }
            }
        }
        x += 8;
    }
}

/// The annotated frame: silhouette in gray (or, over the camera's gray
/// frame when given, the background dimmed and the silhouette tinted
/// blue: see [`over_gray`]), skeleton in cyan, the model's bones in
/// yellow, its joints in green, effectors in red (matched) or magenta
/// (unmatched); the frame number and end-to-end latency (µs) on top.
#[allow(clippy::too_many_arguments)]
pub fn annotate(
    mask: &[u8],
    gray: Option<&[u8]>,
    w: usize,
    h: usize,
    graph: Option<&Graph>,
    model: Option<&Model>,
    pose: &Pose,
    frames: &mut Vec<Frame>,
) -> RgbImage {
    let mut img = RgbImage::from_fn(w as u32, h as u32, |x, y| {
        let i = y as usize * w + x as usize;
        let fg = mask[i] != 0;
        match gray {
            Some(g) => Rgb(over_gray(g[i], fg)),
            None => {
                let v = if fg { 90 } else { 20 };
                Rgb([v, v, v])
            }
        }
    });
    if let Some(g) = graph {
        for e in &g.edges {
            for p in g.edge_points(e).windows(2) {
                line(
                    &mut img,
                    (p[0].x as f64, p[0].y as f64),
                    (p[1].x as f64, p[1].y as f64),
                    Rgb([0, 200, 220]),
                );
            }
        }
    }
    if let Some(m) = model.filter(|m| m.dof() == pose.dof as usize) {
        frames.resize(m.dof(), Frame::default());
        forward(m, &pose.params[..m.dof()], frames);
        for (i, f) in frames.iter().enumerate() {
            let start = f.origin - rotate(m.joints[i].link, f.angle);
            line(
                &mut img,
                (start.x, start.y),
                (f.origin.x, f.origin.y),
                Rgb([240, 220, 0]),
            );
            marker(&mut img, (start.x, start.y), Rgb([0, 220, 0]));
        }
        for e in 0..m.effectors.len() {
            let (p, _) = point(m, frames, Point::Effector(e));
            let j = m.effectors[e].joint;
            line(
                &mut img,
                (frames[j].origin.x, frames[j].origin.y),
                (p.x, p.y),
                Rgb([240, 220, 0]),
            );
        }
    }
    for e in 0..(pose.effector_count as usize).min(skelstream_protocol::MAX_EFFECTORS) {
        let c = if pose.matched[e] != 0 {
            Rgb([255, 0, 0])
        } else {
            Rgb([255, 0, 255])
        };
        marker(&mut img, (pose.effectors[e][0], pose.effectors[e][1]), c);
    }
    let t = &pose.head.trace;
    let white = Rgb([255, 255, 255]);
    text(&mut img, 4, 4, &pose.head.seq.to_string(), white);
    let latency = t.stages[StageId::Tracker.index()]
        .published_ns
        .saturating_sub(t.capture_ns)
        / 1000;
    text(&mut img, 4, 16, &latency.to_string(), Rgb([255, 200, 120]));
    img
}

type FrameCopy = (usize, usize, usize, Vec<u8>);

/// Takes everything the side topics hold now (frames, skeletons, truth),
/// keyed by frame.
fn take_side_topics(
    truths: &mut skelstream_client::Stream<GroundTruth, ()>,
    frames: &mut Images,
    camera: &mut Images,
    skeletons_in: &mut Option<skelstream_client::Stream<skelstream_protocol::Skeleton, ()>>,
    recent_truth: &mut Recent<GroundTruth>,
    recent_graphs: &mut Recent<Graph>,
) -> Result<()> {
    while let Some(t) = truths.next(Duration::ZERO)? {
        recent_truth.push(t.seq, *t);
    }
    // The gray frame is published before its silhouette.
    camera.take()?;
    frames.take()?;
    if let Some(s) = skeletons_in.as_mut() {
        while let Some(m) = s.next(Duration::ZERO)? {
            let mut g = Graph::default();
            if m.graph(&mut g).is_ok() {
                recent_graphs.push(m.head.seq, g);
            }
        }
    }
    Ok(())
}

pub fn run(args: Args) -> Result<()> {
    if args.output.is_none()
        && args.video.is_none()
        && args.frames_dir.is_none()
        && args.silhouettes.is_none()
        && args.trace.is_none()
    {
        bail!(
            "nothing to record: give -o poses.jsonl, --video out.gif, --frames-dir DIR, --silhouettes DIR or --trace trace.json"
        );
    }
    if let Some(v) = &args.video
        && v.extension().and_then(|e| e.to_str()) != Some("gif")
    {
        bail!("--video {}: only .gif is written", v.display());
    }
    if let Some(ms) = args.late_ms
        && !(ms.is_finite() && ms > 0.0)
    {
        bail!("--late-ms {ms}: a positive number of milliseconds");
    }
    use crate::AfterStart;
    record(args).after_start()
}

fn record(args: Args) -> Result<()> {
    skelstream_runtime::stage::install_stop_handlers();
    let client = args.target.client()?;
    // The truths first: a pose received later has its truth published
    // before it, and received too unless it was in flight when the
    // recorder connected.
    let mut truths = client.truths()?;
    let synthetic = client.has_truth()?;
    let mut poses = client.poses()?;
    // The trace, and the metrics it takes its drops and pids from.
    let mut trace = match &args.trace {
        Some(p) => Some((Traced::new(p, args.late_ms)?, client.metrics()?)),
        None => None,
    };
    let pictures = args.video.is_some() || args.frames_dir.is_some() || args.silhouettes.is_some();
    let mut frames = Images {
        stream: if pictures {
            Some(client.frames()?)
        } else {
            None
        },
        recent: Recent::new(32),
    };
    // Pictures over the camera's gray frames, when the pipeline publishes
    // them (`source.publish_gray`; the service does not exist otherwise).
    let mut camera = Images {
        stream: if pictures { client.camera().ok() } else { None },
        recent: Recent::new(32),
    };
    let mut skeletons_in = if pictures {
        Some(client.skeletons()?)
    } else {
        None
    };
    for d in [&args.frames_dir, &args.silhouettes].into_iter().flatten() {
        std::fs::create_dir_all(d).with_context(|| format!("create {}", d.display()))?;
    }
    let mut jsonl = match &args.output {
        Some(p) => Some(BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("create {}", p.display()))?,
        )),
        None => None,
    };
    let mut gif = match &args.video {
        Some(p) => {
            let f = std::fs::File::create(p).with_context(|| format!("create {}", p.display()))?;
            let mut enc = image::codecs::gif::GifEncoder::new_with_speed(BufWriter::new(f), 10);
            enc.set_repeat(image::codecs::gif::Repeat::Infinite)?;
            Some(enc)
        }
        None => None,
    };
    let mut model: Option<Model> = match &args.model {
        Some(m) => Some(Model::load(m)?),
        None => None,
    };
    let bar = match args.frames {
        Some(n) if std::io::stderr().is_terminal() => {
            let b = indicatif::ProgressBar::new(n);
            b.set_style(indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} poses, {per_sec}, eta {eta}",
            )?);
            Some(b)
        }
        _ => None,
    };
    // A recorder slower than the pipeline (pictures take time) reads a
    // pose up to a pose buffer (64) behind the newest, and drains the
    // truths up to a truth buffer (64) ahead of it: the truths are kept
    // for both. Frames and skeletons come through latest-wins topics.
    let (mut recent_graphs, mut recent_truth) = (Recent::new(32), Recent::new(256));
    let mut fk = Vec::new();
    let (mut count, mut last_pose) = (0u64, Instant::now());
    let limit = args.frames.unwrap_or(u64::MAX);
    while count < limit && !skelstream_runtime::stage::stop_requested() {
        let Some(p) = poses.next(Duration::from_millis(100))? else {
            if last_pose.elapsed() > Duration::from_secs(args.timeout) {
                bail!(
                    "no pose from pipeline `{}` (prefix {}) for {} s",
                    args.target.pipeline,
                    args.target.ipc_prefix,
                    args.timeout
                );
            }
            continue;
        };
        last_pose = Instant::now();
        let pose = *p;
        drop(p);
        // What came with the pose (its truth, frame and skeleton were
        // published before it, on other topics).
        take_side_topics(
            &mut truths,
            &mut frames,
            &mut camera,
            &mut skeletons_in,
            &mut recent_truth,
            &mut recent_graphs,
        )?;
        let seq = pose.head.seq;
        // The frame of this pose, or the newest one before it.
        let frame = frames.recent.get_or_newest(seq);
        if count == 0
            && ((pictures && frame.is_none()) || (synthetic && recent_truth.get(seq).is_none()))
        {
            // This pose was in flight when the recorder connected: the
            // recording starts with a pose it can draw and pair.
            continue;
        }
        if let Some(w) = jsonl.as_mut() {
            writeln!(w, "{}", pose_json(&pose, recent_truth.get(seq)))?;
        }
        if let Some((t, metrics)) = trace.as_mut() {
            while let Some(s) = metrics.next(Duration::ZERO)? {
                t.on_metrics(&s)?;
            }
            t.on_pose(&pose)?;
        }
        if let (true, Some((frame_seq, copy))) = (pictures, frame) {
            let (w, h) = (&copy.0, &copy.1);
            if model.is_none() {
                model = Model::load(&model_name(&pose)).ok();
            }
            let mask = packed(copy);
            let gray = camera
                .recent
                .get(frame_seq)
                .filter(|g| (g.0, g.1) == (*w, *h))
                .map(packed);
            if let Some(d) = &args.silhouettes {
                let sil: Vec<u8> = mask.iter().map(|&v| if v != 0 { 255 } else { 0 }).collect();
                image::GrayImage::from_raw(*w as u32, *h as u32, sil)
                    .context("silhouette size")?
                    .save(d.join(format!("silhouette-{count:06}.png")))?;
            }
            let img = annotate(
                &mask,
                gray.as_deref(),
                *w,
                *h,
                recent_graphs.get(seq),
                model.as_ref(),
                &pose,
                &mut fk,
            );
            if let Some(d) = &args.frames_dir {
                img.save(d.join(format!("frame-{count:06}.png")))?;
            }
            if let Some(g) = gif.as_mut() {
                let rgba = image::DynamicImage::ImageRgb8(img).into_rgba8();
                g.encode_frame(image::Frame::from_parts(
                    rgba,
                    0,
                    0,
                    image::Delay::from_numer_denom_ms(40, 1),
                ))?;
            }
        }
        count += 1;
        if let Some(b) = &bar {
            b.set_position(count);
        }
    }
    if let Some(b) = bar {
        b.finish();
    }
    if let Some(mut w) = jsonl {
        w.flush()?;
    }
    drop(gif);
    if let Some((t, _)) = trace {
        t.finish()?;
    }
    tracing::info!("recorded {count} poses");
    Ok(())
}

/// A trace file whose deadline, unless given, is the frame period: the
/// median capture interval per frame of the first poses (kept until
/// then, at most 16).
enum Traced {
    Open(Box<skelstream_launcher::trace_file::TraceFile>),
    Waiting {
        path: PathBuf,
        poses: Vec<Pose>,
        metrics: Vec<skelstream_protocol::StageMetrics>,
    },
}

impl Traced {
    fn new(path: &std::path::Path, late_ms: Option<f64>) -> Result<Traced> {
        Ok(match late_ms {
            Some(ms) => Traced::Open(Box::new(
                skelstream_launcher::trace_file::TraceFile::create(path, (ms * 1e6) as u64)?,
            )),
            None => Traced::Waiting {
                path: path.to_path_buf(),
                poses: Vec::new(),
                metrics: Vec::new(),
            },
        })
    }

    fn on_metrics(&mut self, m: &skelstream_protocol::StageMetrics) -> Result<()> {
        match self {
            Traced::Open(t) => t.on_metrics(m),
            Traced::Waiting { metrics, .. } => {
                metrics.push(*m);
                Ok(())
            }
        }
    }

    fn on_pose(&mut self, p: &Pose) -> Result<()> {
        match self {
            Traced::Open(t) => t.on_pose(p),
            Traced::Waiting { poses, .. } => {
                poses.push(*p);
                if poses.len() >= 16 {
                    self.open()?;
                }
                Ok(())
            }
        }
    }

    /// Opens the file with the period the kept poses show, and writes them.
    fn open(&mut self) -> Result<()> {
        let Traced::Waiting {
            path,
            poses,
            metrics,
        } = self
        else {
            return Ok(());
        };
        let mut per_frame: Vec<u64> = poses
            .windows(2)
            .filter(|w| w[1].head.seq > w[0].head.seq)
            .map(|w| {
                w[1].head
                    .trace
                    .capture_ns
                    .saturating_sub(w[0].head.trace.capture_ns)
                    / (w[1].head.seq - w[0].head.seq)
            })
            .collect();
        per_frame.sort_unstable();
        let period = per_frame.get(per_frame.len() / 2).copied().unwrap_or(0);
        let mut t = skelstream_launcher::trace_file::TraceFile::create(path, period)?;
        for m in metrics.iter() {
            t.on_metrics(m)?;
        }
        for p in poses.iter() {
            t.on_pose(p)?;
        }
        *self = Traced::Open(Box::new(t));
        Ok(())
    }

    fn finish(mut self) -> Result<()> {
        self.open()?;
        match self {
            Traced::Open(t) => t.finish(),
            Traced::Waiting { .. } => Ok(()),
        }
    }
}
