//! `skelstream viewer`: a web page, served locally, showing a running
//! pipeline live: the annotated frame (silhouette, skeleton, fitted model,
//! as `record` draws it) and the latency histograms (end to end from the
//! poses, per stage and per hop from the metrics), updating in the browser.
//!
//! Served by [`skelstream_launcher::http`] (axum, one thread, any number
//! of clients). Routes: `/` the page; `/events` a server-sent event per
//! drawn frame (at the pipeline's rate, at most `--max-fps`), carrying the
//! PNG and the numbers, so the page never polls; `/frame.png` the newest
//! annotated frame (its sequence in the `X-Frame-Seq` header) and
//! `/stats.json` the newest numbers, for scripts.

use std::convert::Infallible;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use axum::http::{StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use base64::Engine;
use image::ImageEncoder;
use tokio::sync::watch;

use anyhow::Result;
use skelstream_client::Graph;
use skelstream_model::Model;
use skelstream_protocol::{STAGES, StageId, StageMetrics, model_name};

use crate::record_cmd::annotate;
use skelstream_launcher::report::Latency;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    target: crate::PipelineArgs,
    /// Where to serve the page (loopback unless told otherwise).
    #[arg(long, default_value = "127.0.0.1:8080")]
    addr: String,
    /// At most this many annotated frames per second are drawn and
    /// streamed (fewer when the pipeline is slower).
    #[arg(long, default_value_t = 15.0)]
    max_fps: f64,
}

/// At most this many pages stream at once (each costs the encoding of
/// nothing, the frames are encoded once, but its share of the bandwidth).
const MAX_STREAMS: usize = 16;

/// Histogram of end-to-end latency: bins of 250 µs up to 20 ms, and above.
const BIN_US: f64 = 250.0;
const BINS: usize = 81;

/// One drawn frame and the numbers at that moment, encoded once for
/// every client.
struct Snapshot {
    seq: u64,
    png: Vec<u8>,
    /// `/stats.json`'s body.
    stats: String,
    /// The `frame` event's data: `{"image": base64 PNG, "stats": …}`.
    event: String,
}

const PAGE: &str = r##"<!doctype html>
<html><head><meta charset="utf-8"><title>skelstream viewer</title>
<style>
body { font-family: sans-serif; background: #111; color: #ddd; margin: 16px; }
#frame { border: 1px solid #444; image-rendering: pixelated; }
table { border-collapse: collapse; margin-top: 8px; }
td, th { padding: 2px 8px; text-align: right; border-bottom: 1px solid #333; }
.row { display: flex; gap: 24px; align-items: flex-start; }
</style></head>
<body>
<h2>skelstream · <span id="pipeline"></span></h2>
<div class="row">
<div><img id="frame" width="640" height="480" alt="annotated frame"><div><span id="state">connecting</span> · frame <span id="seq">-</span> · frames shown <span id="shown">0</span> (<span id="changed">0</span> changed) · poses <span id="poses">0</span> (<span id="moved">0</span> updates)</div></div>
<div><h3>end-to-end latency (capture → pose)</h3><svg id="hist" width="420" height="160"></svg>
<table id="lat"><thead><tr><th>latency (µs)</th><th>p50</th><th>p90</th><th>p99</th><th>p99.9</th><th>max</th></tr></thead><tbody></tbody></table></div>
</div>
<script>
let shown = 0, changed = 0, moved = 0, lastImage = '', lastPoses = -1;
function stats(s) {
  document.getElementById('pipeline').textContent = s.pipeline;
  document.getElementById('poses').textContent = s.poses;
  if (s.poses !== lastPoses) { moved++; lastPoses = s.poses; }
  document.getElementById('moved').textContent = moved;
  const body = document.querySelector('#lat tbody');
  body.innerHTML = '';
  for (const [name, q] of s.latency) {
    const tr = document.createElement('tr');
    tr.className = 'latency';
    tr.innerHTML = '<th>' + name + '</th>' + ['p50','p90','p99','p999','max'].map(k => '<td>' + q[k].toFixed(1) + '</td>').join('');
    body.appendChild(tr);
  }
  const svg = document.getElementById('hist'), h = s.histogram, max = Math.max(1, ...h), w = 420 / h.length;
  svg.innerHTML = h.map((c, i) => '<rect x="' + (i * w) + '" y="' + (140 - 130 * c / max) + '" width="' + (w - 1) + '" height="' + (130 * c / max) + '" fill="#4c78a8"></rect>').join('')
    + '<text x="0" y="155" fill="#aaa" font-size="10">0</text><text x="190" y="155" fill="#aaa" font-size="10">10 ms</text><text x="360" y="155" fill="#aaa" font-size="10">≥20 ms</text>';
}
const events = new EventSource('/events');
events.addEventListener('frame', e => {
  const f = JSON.parse(e.data);
  if (f.image !== lastImage) {
    document.getElementById('frame').src = 'data:image/png;base64,' + f.image;
    lastImage = f.image; changed++;
  }
  shown++;
  document.getElementById('seq').textContent = f.stats.seq;
  document.getElementById('shown').textContent = shown;
  document.getElementById('changed').textContent = changed;
  document.getElementById('state').textContent = 'live';
  stats(f.stats);
});
events.onerror = () => { document.getElementById('state').textContent = 'reconnecting'; };
</script></body></html>
"##;

/// The numbers the page shows: end-to-end latency from the poses, per
/// stage and per hop from the metrics, the end-to-end histogram.
fn stats_json(
    pipeline: &str,
    seq: u64,
    poses: u64,
    frames_drawn: u64,
    histogram: &[u64],
    metrics: &[Option<StageMetrics>; STAGES],
) -> String {
    let t = metrics[StageId::Tracker.index()].unwrap_or_default();
    let mut latency = vec![serde_json::json!([
        "end to end",
        Latency::from(&t.end_to_end)
    ])];
    for s in StageId::STAGES {
        let m = metrics[s.index()].unwrap_or_default();
        if let Some(hop) = s.hop() {
            latency.push(serde_json::json!([hop, Latency::from(&m.hop)]));
        }
        latency.push(serde_json::json!([s.name(), Latency::from(&m.compute)]));
    }
    serde_json::json!({
        "pipeline": pipeline,
        "seq": seq,
        "frames_drawn": frames_drawn,
        "poses": poses,
        "histogram_bin_us": BIN_US,
        "histogram": histogram,
        "latency": latency,
    })
    .to_string()
}

/// Follows the pipeline: poses into the histogram, and at most `max_fps`
/// times a second the newest pose drawn over its frame and skeleton, as a
/// PNG, into `newest`.
fn follow(args: &Args, newest: &watch::Sender<Option<Arc<Snapshot>>>) -> Result<()> {
    let client = args.target.client()?;
    let (mut poses, mut frames, mut skeletons, mut metrics) = (
        client.poses()?,
        client.frames()?,
        client.skeletons()?,
        client.metrics()?,
    );
    // The camera's gray frames, when the pipeline publishes them: the
    // overlay is drawn over the real image.
    let mut camera = client.camera().ok();
    let (mut gray, mut gray_seq, mut mask_seq) = (Vec::new(), None, None);
    let mut model: Option<Model> = None;
    let (mut mask, mut size, mut graph, mut fk) =
        (Vec::new(), (0usize, 0usize), Graph::default(), Vec::new());
    let period = Duration::from_secs_f64(1.0 / args.max_fps.max(0.1));
    let mut last_draw = Instant::now() - period;
    let mut histogram = vec![0u64; BINS];
    let mut latest: [Option<StageMetrics>; STAGES] = [None; STAGES];
    let (mut pose_count, mut frames_drawn) = (0u64, 0u64);
    let mut png = Vec::new();
    while !skelstream_runtime::stage::stop_requested() {
        while let Some(m) = metrics.next(Duration::ZERO)? {
            if let Some(slot) = latest.get_mut(m.stage as usize) {
                *slot = Some(*m);
            }
        }
        // The gray frame is published before its silhouette.
        if let Some(f) = camera
            .as_mut()
            .map(|c| c.next(Duration::ZERO))
            .transpose()?
            .flatten()
        {
            let h = *f.header();
            let (w, ht, stride) = (h.width as usize, h.height as usize, h.stride as usize);
            gray.clear();
            for row in f.data().chunks(stride).take(ht) {
                gray.extend_from_slice(&row[..w]);
            }
            gray_seq = Some(h.head.seq);
        }
        if let Some(f) = frames.next(Duration::ZERO)? {
            let h = *f.header();
            mask_seq = Some(h.head.seq);
            let (w, ht, stride) = (h.width as usize, h.height as usize, h.stride as usize);
            mask.clear();
            for row in f.data().chunks(stride).take(ht) {
                mask.extend_from_slice(&row[..w]);
            }
            size = (w, ht);
        }
        if let Some(s) = skeletons.next(Duration::ZERO)? {
            let _ = s.graph(&mut graph);
        }
        let Some(p) = poses.next(Duration::from_millis(50))? else {
            continue;
        };
        let pose = *p;
        drop(p);
        let t = &pose.head.trace;
        let e2e_us = t.stages[StageId::Tracker.index()]
            .published_ns
            .saturating_sub(t.capture_ns) as f64
            / 1e3;
        pose_count += 1;
        histogram[((e2e_us / BIN_US) as usize).min(BINS - 1)] += 1;
        if last_draw.elapsed() < period || size.0 == 0 {
            continue;
        }
        last_draw = Instant::now();
        if model.is_none() {
            model = Model::load(&model_name(&pose)).ok();
        }
        let over = (gray_seq == mask_seq && gray.len() == mask.len()).then_some(&gray[..]);
        let img = annotate(
            &mask,
            over,
            size.0,
            size.1,
            Some(&graph),
            model.as_ref(),
            &pose,
            &mut fk,
        );
        png.clear();
        // Lossless and cheap: the overlay is flat colours, so the `Sub`
        // filter and fast deflate give ~11 KB in ~0.5 ms at 640×480 (the
        // image crate's JPEG encoder took 16 ms for the same frame).
        image::codecs::png::PngEncoder::new_with_quality(
            &mut png,
            image::codecs::png::CompressionType::Fast,
            image::codecs::png::FilterType::Sub,
        )
        .write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::Rgb8,
        )?;
        frames_drawn += 1;
        let seq = pose.head.seq;
        let stats = stats_json(
            &args.target.pipeline,
            seq,
            pose_count,
            frames_drawn,
            &histogram,
            &latest,
        );
        let image = base64::engine::general_purpose::STANDARD.encode(&png);
        let event = format!(r#"{{"image":"{image}","stats":{stats}}}"#);
        newest.send_replace(Some(Arc::new(Snapshot {
            seq,
            png: png.clone(),
            stats,
            event,
        })));
    }
    Ok(())
}

/// A count of the pages streaming now; one is released when its stream
/// ends (the page closed).
struct StreamSlot(Arc<AtomicUsize>);

impl Drop for StreamSlot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::Relaxed);
    }
}

/// `/events`: a `frame` event each time a new frame is drawn; a page that
/// reads slower than frames come skips to the newest.
fn events(newest: watch::Receiver<Option<Arc<Snapshot>>>, streams: Arc<AtomicUsize>) -> Response {
    if streams.fetch_add(1, Ordering::Relaxed) >= MAX_STREAMS {
        streams.fetch_sub(1, Ordering::Relaxed);
        return (
            StatusCode::SERVICE_UNAVAILABLE,
            format!("at most {MAX_STREAMS} pages stream at once\n"),
        )
            .into_response();
    }
    let slot = StreamSlot(streams);
    let mut rx = newest;
    rx.mark_changed();
    let stream = futures_util::stream::unfold((rx, slot), |(mut rx, slot)| async move {
        loop {
            rx.changed().await.ok()?;
            let snap = rx.borrow_and_update().clone();
            if let Some(snap) = snap {
                let event = Event::default().event("frame").data(&snap.event);
                return Some((Ok::<_, Infallible>(event), (rx, slot)));
            }
        }
    });
    Sse::new(stream)
        .keep_alive(KeepAlive::default())
        .into_response()
}

fn router(newest: watch::Receiver<Option<Arc<Snapshot>>>) -> axum::Router {
    let streams = Arc::new(AtomicUsize::new(0));
    let (frame_rx, stats_rx) = (newest.clone(), newest.clone());
    let none_yet = || (StatusCode::SERVICE_UNAVAILABLE, "no frame yet\n").into_response();
    axum::Router::new()
        .route("/", get(|| async { Html(PAGE) }))
        .route(
            "/events",
            get(move || {
                let (rx, streams) = (newest.clone(), streams.clone());
                async move { events(rx, streams) }
            }),
        )
        .route(
            "/frame.png",
            get(move || {
                let snap = frame_rx.borrow().clone();
                async move {
                    match snap {
                        Some(s) => (
                            [
                                (header::CONTENT_TYPE, "image/png".to_string()),
                                (header::CACHE_CONTROL, "no-store".to_string()),
                                (
                                    header::HeaderName::from_static("x-frame-seq"),
                                    s.seq.to_string(),
                                ),
                            ],
                            s.png.clone(),
                        )
                            .into_response(),
                        None => none_yet(),
                    }
                }
            }),
        )
        .route(
            "/stats.json",
            get(move || {
                let snap = stats_rx.borrow().clone();
                async move {
                    match snap {
                        Some(s) => (
                            [(header::CONTENT_TYPE, "application/json")],
                            s.stats.clone(),
                        )
                            .into_response(),
                        None => none_yet(),
                    }
                }
            }),
        )
        .fallback(|| async { (StatusCode::NOT_FOUND, "not found\n") })
}

pub fn run(args: Args) -> Result<()> {
    skelstream_runtime::stage::install_stop_handlers();
    let (newest, rx) = watch::channel(None);
    let addr = skelstream_launcher::http::serve(&args.addr, "viewer", router(rx))?;
    tracing::info!(
        "viewer at http://{addr}/ (pipeline `{}`)",
        args.target.pipeline
    );
    use crate::AfterStart;
    follow(&args, &newest).after_start()
}
