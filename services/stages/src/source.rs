//! `skelstream-source`: the frame-source process. It renders (synthetic),
//! reads (images, y4m on stdin) and thresholds each frame straight into a
//! loaned `frames` sample, publishes the ground truth of synthetic frames,
//! and keeps to the configured rate by sleeping until each frame's time.
//! Bad input is reported, counted and skipped.

use std::process::ExitCode;

use anyhow::Result;
use skelstream_model::Model;
use skelstream_model::kinematics::{Frame, Point, forward, point};
use skelstream_protocol::{
    FrameHeader, GroundTruth, Head, MAX_DOF, MAX_EFFECTORS, StageId, Topic, Trace, pixel,
};
use skelstream_runtime::Stage;
use skelstream_runtime::ipc::notify;
use skelstream_runtime::port::{Camera, Frames, Output};
use skelstream_runtime::process::now_ns;
use skelstream_runtime::stage::stop_requested;
use skelstream_source::appearance::Scene;
use skelstream_source::cleanup::Cleaned;
use skelstream_source::segment::{Segmented, Segmenter, mask_cleaner};
use skelstream_source::synthetic::{Trajectory, boundary_noise, radii, render};
use skelstream_source::{Appearance, SourceKind};

/// The process: `skelstream-source`'s `main` (its binary in `clients/cli`
/// declares the counting allocator and calls this).
pub fn main() -> ExitCode {
    skelstream_runtime::stage::main(StageId::Source, run)
}

/// The frame output, the gray frames' output (`source.publish_gray`),
/// and their limit.
struct Out {
    frames: Output<Frames>,
    camera: Option<Output<Camera>>,
    max_pixels: usize,
    /// The current run of silhouettes with no foreground or no
    /// background: whether full, its first `seq` and its length.
    degenerate: Option<(bool, u64, u64)>,
}

impl Out {
    /// The next frame's `seq`: frames published so far.
    fn seq(&self) -> u64 {
        self.frames.sent()
    }

    /// Loans a `w × h` mask sample, lets `fill` write it and publishes
    /// it with its trace, unless `fill` made no mask (a frame the
    /// background model learned, counted; or refused, counted). `fill`
    /// also gives the gray frame it segmented, if any: published first,
    /// under the same `seq`, when asked (one copy of `w × h` bytes: the
    /// gray frame is decoded or drawn outside shared memory).
    fn publish<'g>(
        &mut self,
        stage: &mut Stage,
        (w, h): (usize, usize),
        capture_ns: u64,
        fill: impl FnOnce(&mut [u8]) -> (Segmented, Option<&'g [u8]>),
    ) -> Result<()> {
        if w == 0 || h == 0 || w * h > self.max_pixels {
            stage.refuse(format_args!(
                "frame {w}x{h} is empty or larger than the configured maximum of {} pixels",
                self.max_pixels
            ));
            return Ok(());
        }
        let received_ns = now_ns();
        let mut sample = self.frames.loan_slice(w * h)?;
        let (segmented, gray) = fill(sample.payload_mut());
        match segmented {
            Segmented::Mask(c) if gray.is_some() => {
                self.watch_silhouette(stage, c.foreground, w * h)
            }
            Segmented::Mask(_) => {}
            Segmented::Learning { left } => {
                stage.stats.learned_frame();
                if left == 0 {
                    tracing::info!(
                        frames = stage.config.source.background.bootstrap_frames,
                        "the background model is made; segmenting"
                    );
                }
                return Ok(());
            }
            Segmented::Relearn { foreground, pixels } => {
                let (learn, max) = (
                    stage.config.source.background.bootstrap_frames,
                    stage.config.source.background.max_foreground,
                );
                stage.refuse(format_args!(
                    "frame of {w}x{h}: {:.0} % foreground, above background.max_foreground = {max}: the scene changed (lights, camera moved, lens covered); the background model learns again from the next {learn} frames",
                    100.0 * foreground as f64 / pixels as f64,
                ));
                return Ok(());
            }
        }
        let head = Head {
            seq: self.seq(),
            trace: Trace {
                capture_ns,
                ..Trace::default()
            },
            ..Head::default()
        };
        let header = |format| FrameHeader {
            head,
            width: w as u32,
            height: h as u32,
            stride: w as u32,
            format,
        };
        if let (Some(camera), Some(gray)) = (self.camera.as_mut(), gray) {
            let mut g = camera.loan_slice(w * h)?;
            g.payload_mut().copy_from_slice(&gray[..w * h]);
            *g.user_header_mut() = header(pixel::GRAY8);
            camera.send(g, head, received_ns)?;
        }
        *sample.user_header_mut() = header(pixel::MASK8);
        self.frames
            .send_counted(sample, head, received_ns, &mut stage.stats)?;
        Ok(())
    }
}

impl Out {
    /// Counts a silhouette with no foreground or no background, and logs
    /// where each run of them starts and ends (not every frame: a scene
    /// without anybody in view is common).
    fn watch_silhouette(&mut self, stage: &mut Stage, foreground: usize, pixels: usize) {
        let seq = self.seq();
        let now = match foreground {
            0 => Some(false),
            f if f == pixels => Some(true),
            _ => None,
        };
        if let Some(full) = now {
            stage.stats.degenerate_silhouette(full);
        }
        match (self.degenerate, now) {
            (Some((was, since, n)), Some(full)) if was == full => {
                self.degenerate = Some((was, since, n + 1));
            }
            (previous, now) => {
                if let Some((was, since, n)) = previous {
                    tracing::info!(
                        frame = seq,
                        "{} again (frames {since} to {} had none)",
                        if was { "a background" } else { "a foreground" },
                        since + n - 1
                    );
                }
                self.degenerate = now.map(|full| (full, seq, 1));
                match now {
                    Some(false) => tracing::info!(
                        frame = seq,
                        "the silhouette is empty: nobody in view (counted in the source's `empty`)"
                    ),
                    Some(true) => tracing::warn!(
                        frame = seq,
                        "every pixel is foreground: a lighting change, a covered lens, or a threshold to check (counted in the source's `full`)"
                    ),
                    None => {}
                }
            }
        }
    }
}

/// The segmenter for `w × h` gray frames: the one in `slot`, made again
/// when the size changes (an image sequence of mixed sizes; the y4m
/// header). None (refused, counted) when its ignore mask cannot be read.
fn segmenter_for<'a>(
    slot: &'a mut Option<Segmenter>,
    stage: &mut Stage,
    (w, h): (usize, usize),
) -> Option<&'a mut Segmenter> {
    if slot.as_ref().is_none_or(|s| s.size() != (w, h)) {
        *slot = Segmenter::new(&stage.config.source, w, h)
            .map_err(|why| stage.refuse(format_args!("{why}")))
            .ok();
    }
    slot.as_mut()
}

/// Frame times at a fixed rate, like a camera's clock. A frame that
/// cannot be made on time (the process did not run: a stall of the
/// machine) is made at once and the clock re-anchored there, so that a
/// stall makes one late frame, counted, instead of a burst of frames that
/// the latest-frame-wins stages downstream would drop.
struct Pacer {
    anchor_ns: u64,
    anchor_frame: u64,
    period_ns: u64,
}

impl Pacer {
    /// A clock whose frame `first` is now.
    fn new(period_ns: u64, first: u64) -> Self {
        Pacer {
            anchor_ns: now_ns(),
            anchor_frame: first,
            period_ns,
        }
    }

    /// Sleeps until frame `t`'s time and returns it; None on a stop.
    fn wait(&mut self, t: u64, stage: &mut Stage) -> Option<u64> {
        let due = self.anchor_ns + (t - self.anchor_frame) * self.period_ns;
        if !stage.sleep_until(due) {
            return None;
        }
        let now = now_ns();
        stage.stats.record_jitter(now.saturating_sub(due));
        if now > due + self.period_ns {
            stage.stats.late += 1;
            (self.anchor_ns, self.anchor_frame) = (now, t);
            return Some(now);
        }
        Some(due)
    }
}

fn run(stage: &mut Stage) -> Result<()> {
    let cfg = stage.config.clone();
    let mut out = Out {
        frames: Output::open_slice(&stage.ipc, StageId::Source, cfg.max_frame_pixels())?,
        camera: match cfg.source.publish_gray {
            true => Some(Output::open_slice(
                &stage.ipc,
                StageId::Source,
                cfg.max_frame_pixels(),
            )?),
            false => None,
        },
        max_pixels: cfg.max_frame_pixels(),
        degenerate: None,
    };
    // A restarted source goes on from the frames the earlier ones
    // published: its seq and its frame count carry on.
    stage.adopt(&mut out.frames);
    let limit = if cfg.pipeline.frames == 0 {
        u64::MAX
    } else {
        cfg.pipeline.frames
    };
    let period_ns = (1e9 / cfg.pipeline.fps) as u64;
    // Up: the first snapshot (a y4m source may wait long for its input);
    // the synthetic source says so once its own buffers are made.
    if cfg.source.kind != SourceKind::Synthetic {
        stage.ready();
    }
    match cfg.source.kind {
        SourceKind::Synthetic => synthetic(stage, &mut out, limit, period_ns)?,
        SourceKind::Images => images(stage, &mut out, limit, period_ns)?,
        SourceKind::Y4m => y4m(stage, &mut out, limit, period_ns)?,
    }
    // A finite source is done: say so, then idle until stopped (the
    // launcher stops the pipeline once the last frame went through).
    stage.stats.done = true;
    stage.publish_metrics();
    while stage.sleep_until(now_ns() + 3_600_000_000_000) {}
    Ok(())
}

fn synthetic(stage: &mut Stage, out: &mut Out, limit: u64, period_ns: u64) -> Result<()> {
    let cfg = stage.config.clone();
    // The subject at its own size: the model scaled (the truth's angles
    // are the same; its effectors are where the drawn figure's are).
    let model = Model::load(&cfg.pipeline.model)?.scaled(cfg.source.scale);
    let (dof, ne) = (model.dof(), model.effectors.len());
    anyhow::ensure!(
        dof <= MAX_DOF && ne <= MAX_EFFECTORS,
        "model {}: {dof} parameters and {ne} effectors exceed the messages' {MAX_DOF} and {MAX_EFFECTORS}",
        model.name
    );
    let style = cfg.source.style();
    let seed = cfg.source.seed;
    let trajectory =
        Trajectory::of(cfg.source.motion, &model, &style, seed).map_err(anyhow::Error::msg)?;
    let truth_service = stage.ipc.truth()?;
    let truth = stage.ipc.publisher(&truth_service)?;
    let truth_notifier = stage.ipc.notifier(Topic::Truth)?;
    let (w, h) = (cfg.pipeline.width as usize, cfg.pipeline.height as usize);
    let (mut q, mut r) = (vec![0.0; dof], vec![0.0; dof]);
    let mut frames = vec![Frame::default(); dof];
    // Written once, so that its pages are there before the first frame.
    let mut scratch = if cfg.launcher.prefault {
        vec![1u8; w * h]
    } else {
        Vec::with_capacity(w * h)
    };
    scratch.clear();
    // The drawn silhouette's clean-up, as a segmented one's.
    let mut drawn_cleaner = match cfg.source.appearance {
        Appearance::Mask => mask_cleaner(&cfg.source, w, h).map_err(anyhow::Error::msg)?,
        Appearance::Gray => None,
    };
    // A camera's view: the figure drawn into `figure`, seen in `gray`,
    // segmented into the sample.
    let mut camera = match cfg.source.appearance {
        Appearance::Mask => None,
        Appearance::Gray => {
            let scene = Scene::from_params(&cfg.source, w, h).map_err(anyhow::Error::msg)?;
            let segmenter = Segmenter::new(&cfg.source, w, h).map_err(anyhow::Error::msg)?;
            Some((scene, segmenter, vec![0u8; w * h], vec![0u8; w * h]))
        }
    };
    let empty = match camera {
        Some(_) => cfg.source.empty_frames as u64,
        None => 0,
    };
    stage.ready();
    // Frames made so far (a restarted source goes on from there; its
    // background model learns again).
    let first = out.seq() + stage.stats.errors() + stage.stats.learned();
    let mut pacer = Pacer::new(period_ns, first);
    for t in first..limit {
        let Some(capture_ns) = pacer.wait(t, stage) else {
            break;
        };
        // The figure's frame; None: the empty scene.
        let pose = t.checked_sub(empty).map(|p| p as usize);
        if let Some(p) = pose {
            trajectory.params(p, &mut q);
            radii(&model, &style, seed, p, &mut r);
            r.iter_mut().for_each(|r| *r *= cfg.source.scale);
        }
        let seq = out.seq();
        // The truth goes first: a consumer pairing poses with their truth
        // must have it when the pose comes (on one core, the frame's
        // notification may run the whole pipeline before the source
        // goes on). None is sent for a frame without the figure or
        // without a mask.
        let send_truth = |frames: &mut [Frame]| {
            let Some(_) = pose else { return };
            let mut gt = GroundTruth {
                seq,
                capture_ns,
                dof: dof as u32,
                effector_count: ne as u32,
                params: [0.0; MAX_DOF],
                effectors: [[0.0; 2]; MAX_EFFECTORS],
            };
            gt.params[..dof].copy_from_slice(&q);
            forward(&model, &q, frames);
            for e in 0..ne {
                let p = point(&model, frames, Point::Effector(e)).0;
                gt.effectors[e] = [p.x, p.y];
            }
            if truth.send_copy(gt).is_ok() {
                notify(&truth_notifier);
            }
        };
        let draw = |mask: &mut [u8], frames: &mut [Frame], scratch: &mut Vec<u8>| {
            render(&model, &q, &r, frames, mask, w, h);
            boundary_noise(mask, w, h, style.boundary_noise, seed, t as usize, scratch);
        };
        let (cam, fr, sc, cl) = (
            camera.as_mut(),
            &mut frames,
            &mut scratch,
            drawn_cleaner.as_mut(),
        );
        out.publish(stage, (w, h), capture_ns, move |mask| match cam {
            None => {
                send_truth(fr);
                draw(mask, fr, sc);
                let cleaned = cl.map_or_else(Cleaned::default, |c| c.apply(mask));
                (Segmented::Mask(cleaned), None)
            }
            Some((scene, segmenter, figure, gray)) => {
                if pose.is_some() {
                    draw(figure, fr, sc);
                    scene.draw(Some(figure), t as usize, gray);
                } else {
                    scene.draw(None, t as usize, gray);
                }
                let outcome = segmenter.segment(gray, w, mask);
                if let Segmented::Mask(_) = outcome {
                    send_truth(fr);
                }
                (outcome, Some(&gray[..]))
            }
        })?;
        stage.tick();
    }
    Ok(())
}

fn images(stage: &mut Stage, out: &mut Out, limit: u64, period_ns: u64) -> Result<()> {
    let files =
        skelstream_source::images::list(&stage.config.source.path).map_err(anyhow::Error::msg)?;
    // A restarted source goes on with the file after the last one an
    // earlier incarnation tried (published, refused or learned).
    let first = stage.stats.published() + stage.stats.errors() + stage.stats.learned();
    let n = files.len() as u64;
    let end = if stage.config.source.looped {
        limit
    } else {
        limit.min(n)
    };
    let mut pacer = Pacer::new(period_ns, first);
    let mut segmenter = None;
    for t in first..end {
        if pacer.wait(t, stage).is_none() {
            break;
        }
        let f = &files[(t % n) as usize];
        // Decoding allocates (the image crate owns its buffers); the
        // silhouette is then written straight into the sample.
        let gray = match image::open(f) {
            Ok(img) => img.into_luma8(),
            Err(e) => {
                stage.refuse(format_args!("{}: {e}", f.display()));
                continue;
            }
        };
        let (w, h) = (gray.width() as usize, gray.height() as usize);
        let Some(seg) = segmenter_for(&mut segmenter, stage, (w, h)) else {
            continue;
        };
        out.publish(stage, (w, h), now_ns(), |mask| {
            (seg.segment(gray.as_raw(), w, mask), Some(gray.as_raw()))
        })?;
        stage.tick();
    }
    Ok(())
}

/// What the stdin reader thread hands over.
enum Y4mEvent {
    /// The frame size, and the stream's rate if its header says.
    Header(usize, usize, Option<f64>),
    Frame(Vec<u8>),
    Failed(skelstream_source::y4m::Y4mError),
    End,
}

/// Reads y4m frames from stdin on a thread of its own, so that the
/// process keeps publishing its metrics and sees a stop while stdin is
/// silent. Frame buffers go round between the two threads: none is
/// allocated per frame.
fn y4m_reader(
    header: String,
    events: std::sync::mpsc::SyncSender<Y4mEvent>,
    buffers: std::sync::mpsc::Receiver<Vec<u8>>,
) {
    use skelstream_source::y4m::{Reader, parse_header};
    // The reader blocks on a pipe: it stays at normal priority whatever
    // the stage's working thread runs at.
    let _ = skelstream_runtime::process::set_scheduling(
        skelstream_runtime::config::Scheduling::Normal,
        0,
    );
    let stdin = std::io::stdin().lock();
    // The launcher may have read the header already (to size the pipeline).
    let reader = match header.as_str() {
        "" => Reader::new(stdin),
        line => parse_header(line.as_bytes()).map(|h| Reader::after_header(stdin, h)),
    };
    let mut reader = match reader {
        Ok(r) => r,
        Err(e) => return drop(events.send(Y4mEvent::Failed(e))),
    };
    let (w, h) = (reader.header.width, reader.header.height);
    if events
        .send(Y4mEvent::Header(w, h, reader.header.fps))
        .is_err()
    {
        return;
    }
    while let Ok(mut buf) = buffers.recv() {
        buf.resize(w * h, 0);
        let event = match reader.next_frame(&mut buf) {
            Ok(true) => Y4mEvent::Frame(buf),
            Ok(false) => Y4mEvent::End,
            Err(e) => Y4mEvent::Failed(e),
        };
        let last = !matches!(event, Y4mEvent::Frame(_));
        if events.send(event).is_err() || last {
            return;
        }
    }
}

fn y4m(stage: &mut Stage, out: &mut Out, limit: u64, period_ns: u64) -> Result<()> {
    use std::sync::mpsc::{RecvTimeoutError, sync_channel};
    let (events_tx, events) = sync_channel(2);
    let (buffers, buffers_rx) = sync_channel(3);
    for _ in 0..3 {
        buffers.send(Vec::with_capacity(out.max_pixels))?;
    }
    let header = stage.config.source.stream_header.clone();
    std::thread::spawn(move || y4m_reader(header, events_tx, buffers_rx));
    let tick = std::time::Duration::from_millis(stage.config.metrics.interval_ms);
    let mut segmenter = None;
    // (A restarted y4m source reads on from where stdin is.)
    let (mut size, mut t) = (None, out.seq());
    let mut pacer = Pacer::new(period_ns, t);
    // A live input: until the first frame is published, a frame followed
    // within `backlog` by the next is one it queued while the pipeline
    // started (skipped and counted); the newest is held until `backlog`
    // passes without another, then published. A restarted source reads on.
    let mut starting = stage.config.source.live && !stage.config.source.pace && t == 0;
    let mut backlog = std::time::Duration::from_nanos(period_ns / 4);
    let mut held: Option<(Vec<u8>, std::time::Instant)> = None;
    let mut pending_event = None;
    while t < limit && !stop_requested() {
        let wait = match &held {
            Some((_, at)) => (*at + backlog).saturating_duration_since(std::time::Instant::now()),
            None => tick,
        };
        let received = match pending_event.take() {
            Some(e) => Ok(e),
            None => events.recv_timeout(wait),
        };
        let event = match received {
            Ok(Y4mEvent::Frame(gray)) if starting => {
                if let Some((stale, _)) = held.replace((gray, std::time::Instant::now())) {
                    stage.stats.stale_frame();
                    let _ = buffers.send(stale);
                }
                // (Metrics and the heartbeat go on through a long backlog.)
                stage.tick();
                continue;
            }
            Ok(e) => e,
            Err(RecvTimeoutError::Timeout) => match held.take() {
                // Nothing came after it: it is live.
                Some((gray, _)) => {
                    starting = false;
                    Y4mEvent::Frame(gray)
                }
                None => {
                    stage.tick();
                    continue;
                }
            },
            Err(RecvTimeoutError::Disconnected) => break,
        };
        // The stream ended or failed while a frame was held: the frame
        // first.
        let event = match (held.take(), event) {
            (Some((gray, _)), e @ (Y4mEvent::End | Y4mEvent::Failed(_))) => {
                starting = false;
                pending_event = Some(e);
                Y4mEvent::Frame(gray)
            }
            (_, e) => e,
        };
        match event {
            Y4mEvent::Header(w, h, _) if w * h > out.max_pixels => {
                let (mw, mh) = (
                    stage.config.pipeline.max_width,
                    stage.config.pipeline.max_height,
                );
                stage.refuse(format_args!(
                    "stdin: y4m frames of {w}x{h} exceed the configured maximum {mw}x{mh}"
                ));
                break;
            }
            Y4mEvent::Header(w, h, fps) => {
                size = Some((w, h));
                if let Some(f) = fps.filter(|f| f.is_finite() && *f > 0.0) {
                    backlog = std::time::Duration::from_secs_f64(0.25 / f);
                }
            }
            Y4mEvent::Frame(gray) => {
                let Some((w, h)) = size else { break };
                if stage.config.source.pace && pacer.wait(t, stage).is_none() {
                    break;
                }
                t += 1;
                if let Some(seg) = segmenter_for(&mut segmenter, stage, (w, h)) {
                    out.publish(stage, (w, h), now_ns(), |mask| {
                        (seg.segment(&gray, w, mask), Some(&gray[..]))
                    })?;
                }
                let _ = buffers.send(gray);
                stage.tick();
            }
            // A stream cut or garbled in mid-frame cannot be resynchronised.
            Y4mEvent::Failed(e) => {
                stage.refuse(format_args!("stdin: {e}"));
                break;
            }
            Y4mEvent::End => break,
        }
    }
    // A frame still held at a stop was not published either.
    if held.is_some() {
        stage.stats.stale_frame();
    }
    Ok(())
}
