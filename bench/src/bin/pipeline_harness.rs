//! The pipeline latency harness: the real four-process pipeline over
//! iceoryx2 at several resolutions, measured in the same run against the
//! in-process lower bound (`skelstream demo`: the same stages in one
//! thread), a copying transport (`uds_pipeline`: the same processes over
//! Unix domain sockets) and the floor of a cross-process wake-up
//! (`wakeup`); then the highest sustainable frame rate per resolution and
//! latency under overload. The in-process bound is measured twice: back to
//! back, and paced at the pipeline's rate (`demo --fps`, the same idle
//! gaps between frames: the fair bound). The pipeline is run on the CPUs
//! its defaults choose (at 1280×720 the distance map's helper thread on
//! the first CPU, above it the distance map itself there) and on one CPU
//! (every stage on the last, one distance-map thread), side by side.
//! Then, per resolution, the pipeline on each mask of the benchmark
//! corpus (`skelstream_bench::MASKS`: sparse and dense figures, blobs,
//! noise, thresholded photographs), fed as a y4m stream at the same rate,
//! as a file or a camera would be (the default budgets, the stick figure):
//! its drops and per-stage times on the masks that are not the synthetic
//! figure. Writes `pipeline.json`, `pipeline.md` and `pipeline.svg` into
//! the output directory.
//!
//! `cargo build --release --workspace --bins && target/release/pipeline_harness [--frames N] [--fps F] [--sizes 640x480,1280x720] [--masks dense-figure,real-cameraman | none] [--out bench/out]`

use std::io::Write;
use std::process::{Command, Stdio};

use anyhow::{Context, Result, bail};
use serde_json::{Value, json};

type Opts = skelstream_bench::HarnessOpts;

fn opts() -> Opts {
    Opts::parse_or_exit(
        2000,
        &[(640, 480), (1280, 720), (1920, 1080), (3840, 2160)],
        true,
    )
}

fn run_json(cmd: &mut Command) -> Result<Value> {
    let out = cmd.output().with_context(|| format!("{cmd:?}"))?;
    if !out.status.success() {
        bail!("{cmd:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .context("no JSON output")?;
    Ok(serde_json::from_str(line)?)
}

/// Frames dropped anywhere, from a report's `frames` section.
fn dropped(frames: &Value) -> f64 {
    frames["dropped_at"]
        .as_object()
        .map_or(0.0, |m| m.values().filter_map(Value::as_f64).sum())
}

/// `skelstream demo` (the in-process bound) on `frames` frames, paced at
/// `fps` when given, else back to back; its JSON.
fn demo(o: &Opts, (w, h): (u32, u32), frames: u64, fps: Option<f64>) -> Result<Value> {
    let mut cmd = Command::new(o.bin.join("skelstream"));
    cmd.args(["demo", "--json", "--frames", &frames.to_string()])
        .args(["--width", &w.to_string(), "--height", &h.to_string()]);
    if let Some(fps) = fps {
        cmd.args(["--fps", &fps.to_string()]);
    }
    run_json(&mut cmd)
}

/// The configuration of the one-CPU rows: every stage on the last CPU,
/// the distance map on one thread.
fn one_cpu_config() -> String {
    let last = skelstream_runtime::process::cpu_count() - 1;
    format!("[distmap]\nthreads = 1\n[launcher.stage.distmap]\ncpu = {last}\n")
}

/// One run of the real pipeline (with `config`, a TOML text, when given);
/// its report.
fn pipeline(
    o: &Opts,
    (w, h): (u32, u32),
    fps: f64,
    frames: u64,
    tag: &str,
    config: Option<&str>,
) -> Result<Value> {
    let tmp = |ext: &str| {
        std::env::temp_dir().join(format!("skel-harness-{}-{tag}.{ext}", std::process::id()))
    };
    let report = tmp("json");
    let mut cmd = Command::new(o.bin.join("skelstream"));
    cmd.args([
        "run",
        "--quiet",
        "--pipeline",
        &format!("harness-{tag}"),
        "--ipc-prefix",
        "harness_",
    ])
    .args(["--width", &w.to_string(), "--height", &h.to_string()])
    .args([
        "--fps",
        &fps.to_string(),
        "--frames",
        &frames.to_string(),
        "--report",
    ])
    .arg(&report);
    if let Some(text) = config {
        std::fs::write(tmp("toml"), text)?;
        cmd.arg("--config").arg(tmp("toml"));
    }
    let status = cmd.status();
    let text = std::fs::read_to_string(&report);
    let _ = std::fs::remove_file(&report);
    let _ = std::fs::remove_file(tmp("toml"));
    if !status?.success() {
        bail!("skelstream run failed at {w}x{h}");
    }
    Ok(serde_json::from_str(&text?)?)
}

/// Distinct frames of a corpus run: the mask shifted right by 0 to
/// `SHIFTS - 1` pixels (wrapping), so that no two frames in a row are the
/// same.
const SHIFTS: usize = 16;

/// The pipeline on `mask`, the corpus mask `name` at `w × h`: `frames`
/// gray frames (255 on the mask's foreground, shifted right by t mod
/// [`SHIFTS`] px) written as y4m into `skelstream run --source y4m
/// --silhouette threshold`, held to `fps` (`[source] pace`), with the
/// stick figure and the budgets a file gets by default; its report.
fn corpus(
    o: &Opts,
    (w, h): (u32, u32),
    name: &str,
    mask: &[u8],
    fps: f64,
    frames: u64,
) -> Result<Value> {
    let (wu, hu) = (w as usize, h as usize);
    let shifted: Vec<Vec<u8>> = (0..SHIFTS)
        .map(|s| {
            let mut f = vec![0u8; wu * hu];
            for (src, dst) in mask.chunks_exact(wu).zip(f.chunks_exact_mut(wu)) {
                for (x, &m) in src.iter().enumerate() {
                    dst[(x + s) % wu] = if m != 0 { 255 } else { 0 };
                }
            }
            f
        })
        .collect();
    let tmp = |ext: &str| {
        std::env::temp_dir().join(format!(
            "skel-harness-{}-{name}-{w}.{ext}",
            std::process::id()
        ))
    };
    let (report, config) = (tmp("json"), tmp("toml"));
    std::fs::write(&config, "[source]\npace = true\nthreshold = 128\n")?;
    let mut child = Command::new(o.bin.join("skelstream"))
        .args([
            "run",
            "--quiet",
            "--pipeline",
            &format!("harness-{name}-{w}"),
        ])
        .args(["--ipc-prefix", "harness_", "--source", "y4m"])
        .args(["--silhouette", "threshold", "--model", "stick-figure"])
        .args(["--fps", &fps.to_string(), "--config"])
        .arg(&config)
        .arg("--report")
        .arg(&report)
        .stdin(Stdio::piped())
        .spawn()
        .context("skelstream run")?;
    let stdin = child.stdin.take().context("no stdin")?;
    let writer = std::thread::spawn(move || -> std::io::Result<()> {
        let mut out = std::io::BufWriter::new(stdin);
        writeln!(
            out,
            "YUV4MPEG2 W{w} H{h} F{}:1000 Ip A1:1 Cmono",
            (fps * 1000.0).round()
        )?;
        for t in 0..frames as usize {
            out.write_all(b"FRAME\n")?;
            out.write_all(&shifted[t % SHIFTS])?;
        }
        out.flush()
    });
    let status = child.wait();
    let written = writer.join();
    let text = std::fs::read_to_string(&report);
    let _ = std::fs::remove_file(&report);
    let _ = std::fs::remove_file(&config);
    if !status?.success() {
        bail!("skelstream run failed on {name} at {w}x{h}");
    }
    match written {
        Ok(Ok(())) => {}
        Ok(Err(e)) => bail!("writing {name} at {w}x{h} into the pipeline: {e}"),
        Err(_) => bail!("the writer of {name} panicked"),
    }
    Ok(serde_json::from_str(&text?)?)
}

/// The performance issue's allowance per hop between two stages, µs.
const HOP_US: f64 = 25.0;

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// The three hops' p50s of a report's `latency_us`, µs.
fn hops(l: &Value) -> String {
    [
        "source_to_distmap",
        "distmap_to_skeleton",
        "skeleton_to_tracker",
    ]
    .iter()
    .map(|k| format!("{:.0}", f(&l[k]["p50"])))
    .collect::<Vec<_>>()
    .join(", ")
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .unwrap_or_default()
        .lines()
        .find_map(|l| {
            l.strip_prefix("model name")
                .map(|v| v.trim_start_matches([' ', '\t', ':']).to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    format!("{cpu}, {} cores", skelstream_runtime::process::cpu_count())
}

/// The highest rate (of a doubling then bisecting search) at which a short
/// run drops under 0.5 % of its frames and makes under 1 % late.
fn sustainable(o: &Opts, size: (u32, u32), start: f64) -> Result<(f64, Value)> {
    let ok = |r: &Value| {
        let published = f(&r["frames"]["published"]).max(1.0);
        dropped(&r["frames"]) / published < 0.005
            && f(&r["stages"]["source"]["late"]) / published < 0.01
    };
    let frames_for = |fps: f64| ((fps * 3.0) as u64).clamp(200, 3000);
    let (mut good, mut bad) = (0.0f64, None::<f64>);
    let mut fps = start;
    let mut last_good = Value::Null;
    for _ in 0..7 {
        let r = pipeline(
            o,
            size,
            fps,
            frames_for(fps),
            &format!("max{}", size.0),
            None,
        )?;
        if ok(&r) {
            good = fps;
            last_good = r;
        } else {
            bad = Some(fps);
        }
        fps = match bad {
            None => fps * 2.0,
            Some(b) => (good + b) / 2.0,
        };
        if bad.is_some_and(|b| b - good < 0.1 * b) {
            break;
        }
    }
    Ok((good, last_good))
}

fn svg(rows: &[(String, [f64; 6])]) -> String {
    // Grouped bars: end-to-end p50 and p99 (µs, log scale) per resolution,
    // for in-process, iceoryx2 and sockets.
    let (w, h, left, bottom) = (760.0, 360.0, 70.0, 40.0);
    let max = rows
        .iter()
        .flat_map(|r| r.1)
        .filter(|v| v.is_finite())
        .fold(10.0f64, f64::max);
    let y = |v: f64| h - bottom - (v.max(1.0).log10() / max.log10()) * (h - bottom - 20.0);
    let colors = [
        "#4c78a8", "#9ecae9", "#f58518", "#ffbf79", "#54a24b", "#88d27a",
    ];
    let labels = [
        "in-process p50",
        "in-process p99",
        "iceoryx2 p50",
        "iceoryx2 p99",
        "sockets p50",
        "sockets p99",
    ];
    let mut s = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="11">"#
    );
    s += &format!(r#"<text x="{left}" y="14">end-to-end latency, µs (log scale)</text>"#);
    let group = (w - left - 10.0) / rows.len().max(1) as f64;
    for (i, (name, vals)) in rows.iter().enumerate() {
        let x0 = left + i as f64 * group + 8.0;
        let bw = (group - 16.0) / 6.0;
        for (k, v) in vals.iter().enumerate() {
            if v.is_finite() {
                let top = y(*v);
                s += &format!(
                    r#"<rect x="{:.1}" y="{top:.1}" width="{:.1}" height="{:.1}" fill="{}"><title>{} {v:.0}</title></rect>"#,
                    x0 + k as f64 * bw,
                    bw - 1.0,
                    h - bottom - top,
                    colors[k],
                    labels[k]
                );
            }
        }
        s += &format!(
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{name}</text>"#,
            x0 + 3.0 * bw,
            h - bottom + 14.0
        );
    }
    for d in 0..=(max.log10().ceil() as i32) {
        let v = 10f64.powi(d);
        s += &format!(
            r#"<text x="{:.1}" y="{:.1}" text-anchor="end">{v}</text>"#,
            left - 4.0,
            y(v) + 4.0
        );
    }
    for (k, l) in labels.iter().enumerate() {
        s += &format!(
            r#"<rect x="{}" y="{}" width="10" height="10" fill="{}"/><text x="{}" y="{}">{l}</text>"#,
            left + k as f64 * 112.0,
            h - 14.0,
            colors[k],
            left + k as f64 * 112.0 + 13.0,
            h - 5.0
        );
    }
    s + "</svg>\n"
}

fn main() -> Result<()> {
    let o = opts();
    std::fs::create_dir_all(&o.out)?;
    let bin = |n: &str| o.bin.join(n);
    for n in ["skelstream", "skelstream-source", "uds_pipeline", "wakeup"] {
        if !bin(n).exists() {
            bail!(
                "{} is missing: cargo build --release --workspace --bins",
                bin(n).display()
            );
        }
    }
    eprintln!("wake-up floor ...");
    let wake =
        run_json(Command::new(bin("wakeup")).args(["--rounds", "2000", "--gap-us", "10000"]))?;
    let mut results = Vec::new();
    let mut rows = Vec::new();
    let last_cpu = (skelstream_runtime::process::cpu_count() - 1).to_string();
    for &(w, h) in &o.sizes {
        eprintln!("{w}x{h}: in process ...");
        let (ws, hs) = (w.to_string(), h.to_string());
        let inproc = demo(&o, (w, h), o.frames.min(300), None)?;
        // At most half the machine's time per frame: the rate the
        // transports are compared at.
        let per_frame_s = f(&inproc["latency_us"]["frame_to_pose"]["p50"]) / 1e6;
        let fps = o.fps.min((0.5 / per_frame_s).floor()).max(1.0);
        // At most 15 s of frames per run.
        let frames = o.frames.min((fps * 15.0) as u64).max(100);
        eprintln!("{w}x{h}: in process, paced at {fps} fps ...");
        let paced = demo(
            &o,
            (w, h),
            o.frames.min((fps * 10.0) as u64).max(100),
            Some(fps),
        )?;
        eprintln!("{w}x{h}: iceoryx2 pipeline, {frames} frames at {fps} fps ...");
        let ipc = pipeline(&o, (w, h), fps, frames, &format!("{w}"), None)?;
        eprintln!("{w}x{h}: iceoryx2 pipeline on one CPU ...");
        let one = pipeline(
            &o,
            (w, h),
            fps,
            frames,
            &format!("one{w}"),
            Some(&one_cpu_config()),
        )?;
        eprintln!("{w}x{h}: socket pipeline at {fps} fps ...");
        let uds = run_json(Command::new(bin("uds_pipeline")).args([
            "--frames",
            &frames.to_string(),
            "--fps",
            &fps.to_string(),
            "--width",
            &ws,
            "--height",
            &hs,
            "--cpu",
            &last_cpu,
        ]))?;
        eprintln!("{w}x{h}: highest sustainable rate ...");
        let (max_fps, _) = sustainable(&o, (w, h), fps)?;
        eprintln!("{w}x{h}: overload at {} fps ...", 2.0 * max_fps);
        let over = pipeline(
            &o,
            (w, h),
            2.0 * max_fps.max(1.0),
            ((6.0 * max_fps) as u64).clamp(200, 4000),
            &format!("over{w}"),
            None,
        )?;
        let e = |v: &Value| [f(&v["p50"]), f(&v["p99"])];
        let (a, b, c) = (
            e(&inproc["latency_us"]["frame_to_pose"]),
            e(&ipc["latency_us"]["end_to_end"]),
            e(&uds["latency_us"]["end_to_end"]),
        );
        rows.push((format!("{w}×{h}"), [a[0], a[1], b[0], b[1], c[0], c[1]]));
        results.push(json!({
            "width": w, "height": h, "fps": fps,
            "in_process": inproc["latency_us"],
            "in_process_paced": paced["latency_us"],
            "iceoryx2": {"latency_us": ipc["latency_us"], "frames": ipc["frames"], "stages": ipc["stages"]},
            "iceoryx2_one_cpu": {"latency_us": one["latency_us"], "frames": one["frames"], "stages": one["stages"]},
            "sockets": uds["latency_us"],
            "max_sustainable_fps": max_fps,
            "overload": {"fps": 2.0 * max_fps, "frames": over["frames"], "end_to_end": over["latency_us"]["end_to_end"]},
        }));
    }
    let mut corpus_rows = Vec::new();
    for &(w, h) in &o.sizes {
        for name in &o.masks {
            eprintln!(
                "{w}x{h}: iceoryx2 pipeline on the {name} mask, {} frames at {} fps ...",
                o.frames, o.fps
            );
            let mask =
                skelstream_bench::mask(name, w as usize, h as usize).map_err(anyhow::Error::msg)?;
            let r = corpus(&o, (w, h), name, &mask, o.fps, o.frames)?;
            let foreground = mask.iter().filter(|&&m| m != 0).count() as f64 / mask.len() as f64;
            corpus_rows.push(json!({
                "mask": name, "width": w, "height": h, "foreground": foreground, "fps": o.fps,
                "latency_us": r["latency_us"], "frames": r["frames"], "stages": r["stages"],
            }));
        }
    }
    let report = json!({
        "machine": machine(),
        "note": "one run on a possibly shared machine: compare the ratios measured side by side, not the absolute times",
        "wakeup_floor_us": wake,
        "resolutions": results,
        "corpus": corpus_rows,
    });
    std::fs::write(
        o.out.join("pipeline.json"),
        serde_json::to_string_pretty(&report)? + "\n",
    )?;
    std::fs::write(o.out.join("pipeline.svg"), svg(&rows))?;
    let mut md = format!(
        "Machine: {}. One run on a possibly shared machine: read the ratios.\n\n\
         Wake-up floor (pipe ping-pong, one way, µs): {}\n\n\
         | resolution | fps | in-process p50 / p99 | in-process paced p50 / p99 | iceoryx2 p50 / p99 | iceoryx2 / bound (p50) | iceoryx2 one CPU p50 / p99, dropped | sockets p50 / p99 | sockets / iceoryx2 (p50) | hops p50 (iceoryx2) | dropped | max sustainable fps | overload: fps, dropped, e2e p99 |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
        machine(),
        wake
    );
    for r in &results {
        let l = &r["iceoryx2"]["latency_us"];
        let (paced, one) = (&r["in_process_paced"], &r["iceoryx2_one_cpu"]);
        // The performance issue's bound: the paced in-process source and
        // frame-to-pose p50 and three hops of 25 µs.
        let bound = f(&paced["source"]["p50"]) + f(&paced["frame_to_pose"]["p50"]) + 3.0 * HOP_US;
        md += &format!(
            "| {}×{} | {} | {:.0} / {:.0} µs | {:.0} / {:.0} µs | {:.0} / {:.0} µs | {:.2}× | {:.0} / {:.0} µs, {} | {:.0} / {:.0} µs | {:.2}× | {} µs | {} | {:.0} | {:.0}, {}, {:.0} µs |\n",
            r["width"],
            r["height"],
            r["fps"],
            f(&r["in_process"]["frame_to_pose"]["p50"]),
            f(&r["in_process"]["frame_to_pose"]["p99"]),
            f(&paced["frame_to_pose"]["p50"]),
            f(&paced["frame_to_pose"]["p99"]),
            f(&l["end_to_end"]["p50"]),
            f(&l["end_to_end"]["p99"]),
            f(&l["end_to_end"]["p50"]) / bound,
            f(&one["latency_us"]["end_to_end"]["p50"]),
            f(&one["latency_us"]["end_to_end"]["p99"]),
            dropped(&one["frames"]),
            f(&r["sockets"]["end_to_end"]["p50"]),
            f(&r["sockets"]["end_to_end"]["p99"]),
            f(&r["sockets"]["end_to_end"]["p50"]) / f(&l["end_to_end"]["p50"]),
            hops(l),
            dropped(&r["iceoryx2"]["frames"]),
            f(&r["max_sustainable_fps"]),
            f(&r["overload"]["fps"]),
            dropped(&r["overload"]["frames"]),
            f(&r["overload"]["end_to_end"]["p99"]),
        );
    }
    if !corpus_rows.is_empty() {
        md += "\nThe corpus masks through the pipeline (y4m, fixed threshold, the stick figure, the default budgets; compute p50 / p99 per stage, ms):\n\n\
               | mask | resolution | foreground | fps | dropped | source | distmap | skeleton | tracker | end to end | hops p50 (µs) |\n|---|---|---|---|---|---|---|---|---|---|---|\n";
        for r in &corpus_rows {
            let l = &r["latency_us"];
            let ms = |k: &str| {
                format!(
                    "{:.2} / {:.2}",
                    f(&l[k]["p50"]) / 1e3,
                    f(&l[k]["p99"]) / 1e3
                )
            };
            md += &format!(
                "| {} | {}×{} | {:.0} % | {} | {} of {} | {} | {} | {} | {} | {} | {} |\n",
                r["mask"].as_str().unwrap_or("?"),
                r["width"],
                r["height"],
                100.0 * f(&r["foreground"]),
                r["fps"],
                dropped(&r["frames"]),
                f(&r["frames"]["published"]),
                ms("source"),
                ms("distmap"),
                ms("skeleton"),
                ms("tracker"),
                ms("end_to_end"),
                hops(l),
            );
        }
    }
    std::fs::write(o.out.join("pipeline.md"), &md)?;
    print!("{md}");
    Ok(())
}
