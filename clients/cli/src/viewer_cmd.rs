//! `skelstream viewer`: a web page, served locally, showing a running
//! pipeline live: the annotated frame (silhouette, skeleton, fitted model,
//! as `record` draws it) and the latency histograms (end to end from the
//! poses, per stage and per hop from the metrics), updating in the browser.
//!
//! Routes: `/` the page, `/frame.png` the newest annotated frame (its
//! sequence in the `X-Frame-Seq` header), `/stats.json` the numbers.

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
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
    /// At most this many annotated frames per second are drawn.
    #[arg(long, default_value_t = 10.0)]
    max_fps: f64,
}

/// Histogram of end-to-end latency: bins of 250 µs up to 20 ms, and above.
const BIN_US: f64 = 250.0;
const BINS: usize = 81;

#[derive(Default)]
struct Shared {
    png: Vec<u8>,
    seq: u64,
    frames_drawn: u64,
    poses: u64,
    histogram: Vec<u64>,
    metrics: [Option<StageMetrics>; STAGES],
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
<div><img id="frame" width="640" height="480" alt="annotated frame"><div>frame <span id="seq">-</span> · frames shown <span id="shown">0</span> · poses <span id="poses">0</span></div></div>
<div><h3>end-to-end latency (capture → pose)</h3><svg id="hist" width="420" height="160"></svg>
<table id="lat"><thead><tr><th>latency (µs)</th><th>p50</th><th>p90</th><th>p99</th><th>p99.9</th><th>max</th></tr></thead><tbody></tbody></table></div>
</div>
<script>
let shown = 0, lastSeq = -1;
async function frame() {
  try {
    const r = await fetch('/frame.png?' + Date.now());
    const seq = Number(r.headers.get('X-Frame-Seq'));
    if (r.ok && seq !== lastSeq) {
      const url = URL.createObjectURL(await r.blob());
      const img = document.getElementById('frame');
      img.onload = () => URL.revokeObjectURL(url);
      img.src = url;
      lastSeq = seq; shown++;
      document.getElementById('seq').textContent = seq;
      document.getElementById('shown').textContent = shown;
    }
  } catch (e) {}
  setTimeout(frame, 100);
}
async function stats() {
  try {
    const s = await (await fetch('/stats.json')).json();
    document.getElementById('pipeline').textContent = s.pipeline;
    document.getElementById('poses').textContent = s.poses;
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
  } catch (e) {}
  setTimeout(stats, 500);
}
frame(); stats();
</script></body></html>
"##;

fn respond(mut s: TcpStream, shared: &Mutex<Shared>, pipeline: &str) {
    let _ = s.set_read_timeout(Some(Duration::from_secs(2)));
    let mut buf = [0u8; 2048];
    let n = s.read(&mut buf).unwrap_or(0);
    let req = String::from_utf8_lossy(&buf[..n]);
    let path = req.split_whitespace().nth(1).unwrap_or("/");
    let path = path.split('?').next().unwrap_or("/");
    let (status, ctype, body, extra): (&str, &str, Vec<u8>, String) = match path {
        "/" => (
            "200 OK",
            "text/html; charset=utf-8",
            PAGE.as_bytes().to_vec(),
            String::new(),
        ),
        "/frame.png" => {
            let g = shared.lock().expect("viewer state");
            if g.png.is_empty() {
                (
                    "503 Service Unavailable",
                    "text/plain",
                    b"no frame yet\n".to_vec(),
                    String::new(),
                )
            } else {
                (
                    "200 OK",
                    "image/png",
                    g.png.clone(),
                    format!("X-Frame-Seq: {}\r\n", g.seq),
                )
            }
        }
        "/stats.json" => {
            let g = shared.lock().expect("viewer state");
            let mut latency = Vec::new();
            let t = g.metrics[StageId::Tracker.index()].unwrap_or_default();
            latency.push(serde_json::json!([
                "end to end",
                Latency::from(&t.end_to_end)
            ]));
            for s in StageId::STAGES {
                let m = g.metrics[s.index()].unwrap_or_default();
                if let Some(hop) = s.hop() {
                    latency.push(serde_json::json!([hop, Latency::from(&m.hop)]));
                }
                latency.push(serde_json::json!([s.name(), Latency::from(&m.compute)]));
            }
            let body = serde_json::json!({
                "pipeline": pipeline,
                "seq": g.seq,
                "frames_drawn": g.frames_drawn,
                "poses": g.poses,
                "histogram_bin_us": BIN_US,
                "histogram": g.histogram,
                "latency": latency,
            });
            (
                "200 OK",
                "application/json",
                body.to_string().into_bytes(),
                String::new(),
            )
        }
        _ => (
            "404 Not Found",
            "text/plain",
            b"not found\n".to_vec(),
            String::new(),
        ),
    };
    let head = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\nCache-Control: no-store\r\n{extra}Connection: close\r\n\r\n",
        body.len()
    );
    let _ = s
        .write_all(head.as_bytes())
        .and_then(|_| s.write_all(&body));
}

/// Follows the pipeline: poses into the histogram, and every so often the
/// newest pose drawn over its frame and skeleton, as a PNG.
fn follow(args: &Args, shared: &Mutex<Shared>) -> Result<()> {
    let client = args.target.client()?;
    let (mut poses, mut frames, mut skeletons, mut metrics) = (
        client.poses()?,
        client.frames()?,
        client.skeletons()?,
        client.metrics()?,
    );
    let mut model: Option<Model> = None;
    let (mut mask, mut size, mut graph, mut fk) =
        (Vec::new(), (0usize, 0usize), Graph::default(), Vec::new());
    let period = Duration::from_secs_f64(1.0 / args.max_fps.max(0.1));
    let mut last_draw = Instant::now() - period;
    shared.lock().expect("viewer state").histogram = vec![0; BINS];
    while !skelstream_runtime::stage::stop_requested() {
        while let Some(m) = metrics.next(Duration::ZERO)? {
            if let Some(slot) = shared
                .lock()
                .expect("viewer state")
                .metrics
                .get_mut(m.stage as usize)
            {
                *slot = Some(*m);
            }
        }
        if let Some(f) = frames.next(Duration::ZERO)? {
            let h = *f.header();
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
        {
            let mut g = shared.lock().expect("viewer state");
            g.poses += 1;
            let bin = ((e2e_us / BIN_US) as usize).min(BINS - 1);
            g.histogram[bin] += 1;
        }
        if last_draw.elapsed() >= period && size.0 > 0 {
            last_draw = Instant::now();
            if model.is_none() {
                model = Model::load(&model_name(&pose)).ok();
            }
            let img = annotate(
                &mask,
                size.0,
                size.1,
                Some(&graph),
                model.as_ref(),
                &pose,
                &mut fk,
            );
            let mut png = Vec::new();
            img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)?;
            let mut g = shared.lock().expect("viewer state");
            g.png = png;
            g.seq = pose.head.seq;
            g.frames_drawn += 1;
        }
    }
    Ok(())
}

pub fn run(args: Args) -> Result<()> {
    skelstream_runtime::stage::install_stop_handlers();
    let listener =
        TcpListener::bind(&args.addr).with_context(|| format!("viewer address {}", args.addr))?;
    use crate::AfterStart;
    serve(args, listener).after_start()
}

fn serve(args: Args, listener: TcpListener) -> Result<()> {
    tracing::info!(
        "viewer at http://{}/ (pipeline `{}`)",
        listener.local_addr()?,
        args.target.pipeline
    );
    let shared = Arc::new(Mutex::new(Shared::default()));
    {
        let shared = shared.clone();
        let pipeline = args.target.pipeline.clone();
        std::thread::spawn(move || {
            for s in listener.incoming().flatten() {
                let shared = shared.clone();
                let pipeline = pipeline.clone();
                std::thread::spawn(move || respond(s, &shared, &pipeline));
            }
        });
    }
    follow(&args, &shared)
}
