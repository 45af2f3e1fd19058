//! The loaded benchmark: the real pipeline while a background load keeps
//! both cores and the memory busy, side by side in one run with the quiet
//! machine, and with and without each real-time setting (`--scheduling
//! fifo`, `--lock-memory`).
//!
//! The load is started by the harness itself and bounded in time: one
//! CPU-bound process per core (a spin loop) and one memory-bandwidth hog
//! (copying 64 MiB back and forth), each a copy of this binary (`--hog
//! cpu|memory SECONDS`), killed when its run ends (and ending by itself at
//! the bound if the harness dies). Per run: end-to-end p50/p99/p99.9/max
//! from the report, frames dropped and poses late (end to end longer than
//! the frame period), and the machine's steal time (`/proc/stat`: time a
//! virtual CPU was ready but its host ran something else, which no
//! scheduling policy inside the guest can win back). Every late pose, and
//! every gap in the poses' seq (frames dropped or refused on the way), is
//! logged with the steal time of the 100 ms before it. Writes
//! `loaded.json` and `loaded.md` into the output directory.
//!
//! The last loaded run places the stages on both cores (source and tracker
//! on CPU 0, distance map and skeleton on CPU 1) instead of all on the
//! last CPU.
//!
//! `cargo build --release -p skelstream -p skelstream-stages -p skelstream-bench && target/release/loaded_harness [--frames N] [--fps F] [--sizes 640x480,1280x720] [--out bench/out]`

use std::process::{Child, Command};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use serde_json::{Value, json};
use skelstream_protocol::StageId;
use skelstream_runtime::process::now_ns;

type Opts = skelstream_bench::HarnessOpts;

fn opts() -> Opts {
    Opts::parse_or_exit(3000, &[(640, 480), (1280, 720)], false)
}

/// A hog: spins (`cpu`) or streams memory (`memory`) until `seconds`
/// have passed.
fn hog(kind: &str, seconds: f64) -> Result<()> {
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    match kind {
        "cpu" => {
            let mut x = 0u64;
            while Instant::now() < end {
                for _ in 0..100_000 {
                    x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
                }
            }
        }
        "memory" => {
            // Two 32 MiB buffers, far larger than the caches: every copy
            // goes to memory and back.
            let n = 32 << 20;
            let (mut a, mut b) = (vec![1u8; n], vec![2u8; n]);
            while Instant::now() < end {
                b.copy_from_slice(&a);
                a.copy_from_slice(std::hint::black_box(&b));
            }
        }
        _ => bail!("unknown hog {kind}"),
    }
    Ok(())
}

/// The background load: one CPU hog per core and one memory hog, killed
/// on drop.
struct Load(Vec<Child>);

impl Load {
    fn start(seconds: f64) -> Result<Load> {
        let exe = std::env::current_exe()?;
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        let mut kinds = vec!["cpu"; cores];
        kinds.push("memory");
        let children = kinds
            .into_iter()
            .map(|k| {
                Command::new(&exe)
                    .args(["--hog", k, &seconds.to_string()])
                    .spawn()
                    .with_context(|| format!("start the {k} hog"))
            })
            .collect::<Result<_>>()?;
        Ok(Load(children))
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The machine's steal time so far, ms (all CPUs; `/proc/stat` counts in
/// ticks of 10 ms).
fn steal_ms() -> f64 {
    let stat = std::fs::read_to_string("/proc/stat").unwrap_or_default();
    let ticks: f64 = stat
        .lines()
        .find(|l| l.starts_with("cpu "))
        .and_then(|l| l.split_whitespace().nth(8))
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0);
    ticks * 10.0
}

/// Steal time sampled every 20 ms: (CLOCK_MONOTONIC ns, steal ms).
#[derive(Default)]
struct Steal(Vec<(u64, f64)>);

impl Steal {
    /// Steal time within `window_ns` before `t`.
    fn before(&self, t: u64, window_ns: u64) -> f64 {
        let at = |t: u64| {
            self.0
                .iter()
                .rev()
                .find(|&&(s, _)| s <= t)
                .or(self.0.first())
                .map_or(0.0, |&(_, v)| v)
        };
        at(t) - at(t.saturating_sub(window_ns))
    }
}

/// A pose later than the frame period.
/// A pose later than the frame period, or (`missing` > 0) the first pose
/// after frames that made none: dropped or refused on the way.
struct Late {
    seq: u64,
    capture_ns: u64,
    latency_us: f64,
    missing: u64,
}

/// One run of the pipeline with `flags`, under `load` or not: its report,
/// its late poses as an independent subscriber saw them, and the steal
/// samples over it.
fn run(
    o: &Opts,
    (w, h): (u32, u32),
    flags: &[&str],
    tag: &str,
) -> Result<(Value, Vec<Late>, Steal)> {
    let name = format!("loaded-{}-{tag}", std::process::id());
    let prefix = "loaded_";
    let report = std::env::temp_dir().join(format!("{name}.json"));
    let mut child = Command::new(o.bin.join("skelstream"))
        .args([
            "run",
            "--quiet",
            "--pipeline",
            &name,
            "--ipc-prefix",
            prefix,
        ])
        .args(["--width", &w.to_string(), "--height", &h.to_string()])
        .args([
            "--fps",
            &o.fps.to_string(),
            "--frames",
            &o.frames.to_string(),
        ])
        .args(flags)
        .arg("--report")
        .arg(&report)
        .spawn()?;
    let done = Arc::new(AtomicBool::new(false));
    let steal = Arc::new(Mutex::new(Steal::default()));
    let sampler = {
        let (done, steal) = (done.clone(), steal.clone());
        std::thread::spawn(move || {
            while !done.load(Ordering::Relaxed) {
                steal.lock().unwrap().0.push((now_ns(), steal_ms()));
                std::thread::sleep(Duration::from_millis(20));
            }
        })
    };
    let period_ns = (1e9 / o.fps) as u64;
    let watcher = {
        let done = done.clone();
        let name = name.clone();
        std::thread::spawn(move || -> Result<Vec<Late>> {
            let client = skelstream_client::Client::connect_when_ready(
                &name,
                prefix,
                Duration::from_secs(60),
            )?;
            let mut poses = client.poses()?;
            let mut late = Vec::new();
            let mut next_seq = 0;
            while !done.load(Ordering::Relaxed) {
                let Some(p) = poses.next(Duration::from_millis(200))? else {
                    continue;
                };
                let t = p.head.trace;
                let e2e = t.stages[StageId::Tracker.index()]
                    .published_ns
                    .saturating_sub(t.capture_ns);
                let missing = p.head.seq.saturating_sub(next_seq);
                next_seq = next_seq.max(p.head.seq + 1);
                if e2e > period_ns || missing > 0 {
                    late.push(Late {
                        seq: p.head.seq,
                        capture_ns: t.capture_ns,
                        latency_us: e2e as f64 / 1000.0,
                        missing,
                    });
                }
            }
            Ok(late)
        })
    };
    let status = child.wait()?;
    done.store(true, Ordering::Relaxed);
    let late = watcher
        .join()
        .map_err(|_| anyhow::anyhow!("watcher panicked"))??;
    sampler
        .join()
        .map_err(|_| anyhow::anyhow!("sampler panicked"))?;
    if !status.success() {
        bail!("skelstream run {flags:?} failed at {w}x{h}: {status}");
    }
    let r: Value = serde_json::from_str(&std::fs::read_to_string(&report)?)?;
    let _ = std::fs::remove_file(&report);
    let steal = std::mem::take(&mut *steal.lock().unwrap());
    Ok((r, late, steal))
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

fn dropped(frames: &Value) -> f64 {
    frames["dropped_at"]
        .as_object()
        .map_or(0.0, |m| m.values().filter_map(Value::as_f64).sum())
}

/// The first 100 frames of a fresh pipeline (quiet machine), five runs
/// of each, alternating: nothing prefaulted (`launcher.prefault =
/// false`), prefaulted (the default), and locked (`--lock-memory`).
/// Median over the runs of each one's end-to-end p50, p99 and max, and
/// its page faults on the hot path (all stages).
fn first_frames(o: &Opts) -> Result<String> {
    let config =
        std::env::temp_dir().join(format!("loaded-{}-noprefault.toml", std::process::id()));
    std::fs::write(&config, "[launcher]\nprefault = false\n")?;
    let cfg = config.display().to_string();
    let variants: [(&str, Vec<&str>); 3] = [
        ("nothing prefaulted", vec!["--config", &cfg]),
        ("prefaulted (default)", vec![]),
        ("prefaulted + lock_memory", vec!["--lock-memory"]),
    ];
    let o = Opts {
        frames: 100,
        ..o.clone()
    };
    let mut md = String::from(
        "# The first 100 frames\n\nFive fresh pipelines of each kind, alternating, on the quiet machine; the median of each run's figure.\n\n| size | memory | e2e p50 µs | p99 µs | max µs | page faults |\n|---|---|---|---|---|---|\n",
    );
    for &(w, h) in &o.sizes {
        let mut runs: Vec<Vec<[f64; 4]>> = vec![Vec::new(); variants.len()];
        for rep in 0..5 {
            for (i, (_, flags)) in variants.iter().enumerate() {
                let (r, _, _) = run(&o, (w, h), flags, &format!("first-{w}x{h}-{i}-{rep}"))?;
                let e = &r["latency_us"]["end_to_end"];
                let faults: f64 = r["stages"]
                    .as_object()
                    .map_or(0.0, |s| s.values().map(|v| f(&v["page_faults"])).sum());
                runs[i].push([f(&e["p50"]), f(&e["p99"]), f(&e["max"]), faults]);
            }
        }
        for (i, (label, _)) in variants.iter().enumerate() {
            let med = |k: usize| {
                let mut v: Vec<f64> = runs[i].iter().map(|r| r[k]).collect();
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            };
            md.push_str(&format!(
                "| {w}×{h} | {label} | {:.0} | {:.0} | {:.0} | {:.0} |\n",
                med(0),
                med(1),
                med(2),
                med(3)
            ));
        }
    }
    let _ = std::fs::remove_file(&config);
    eprint!("{md}");
    Ok(md)
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("--hog") {
        let (kind, secs) = (
            args.get(2).context("hog kind")?,
            args.get(3).context("seconds")?,
        );
        return hog(kind, secs.parse()?);
    }
    let o = opts();
    std::fs::create_dir_all(&o.out)?;
    let mut md = first_frames(&o)?;
    let run_seconds = o.frames as f64 / o.fps;
    // The split placement of bench/README's placement table: source and
    // tracker on CPU 0, distance map and skeleton on CPU 1.
    let split = std::env::temp_dir().join(format!("loaded-{}-split.toml", std::process::id()));
    std::fs::write(
        &split,
        "[launcher.stage.source]\ncpu = 0\n[launcher.stage.distmap]\ncpu = 1\n\
         [launcher.stage.skeleton]\ncpu = 1\n[launcher.stage.tracker]\ncpu = 0\n",
    )?;
    let split = split.display().to_string();
    let configs: [(&str, bool, &[&str]); 6] = [
        ("quiet", false, &[]),
        ("loaded", true, &[]),
        ("loaded, lock_memory", true, &["--lock-memory"]),
        (
            "loaded, fifo",
            true,
            &["--scheduling", "fifo", "--require-realtime"],
        ),
        (
            "loaded, fifo + lock_memory",
            true,
            &[
                "--scheduling",
                "fifo",
                "--lock-memory",
                "--require-realtime",
            ],
        ),
        (
            "loaded, fifo + lock_memory, two cores [0, 1, 1, 0]",
            true,
            &[
                "--scheduling",
                "fifo",
                "--lock-memory",
                "--require-realtime",
                "--config",
                &split,
            ],
        ),
    ];
    let mut rows = Vec::new();
    md += &format!(
        "\n# Loaded pipeline, {} frames per run at {} fps\n\nLoad: one spinning process per core and one copying 64 MiB, started by the harness for each loaded run. Steal: time the host ran something else while a virtual CPU was ready (both CPUs, ms per second of run).\n\n| size | run | e2e p50 µs | p99 µs | p99.9 µs | max µs | dropped | late | per 10 000 | steal ms/s |\n|---|---|---|---|---|---|---|---|---|---|\n",
        o.frames, o.fps
    );
    let mut log = String::new();
    for &(w, h) in &o.sizes {
        for (i, (label, loaded, flags)) in configs.iter().enumerate() {
            // Bounded in time: the run, plus the start, plus a margin.
            let load = if *loaded {
                Some(Load::start(run_seconds + 30.0)?)
            } else {
                None
            };
            let (steal0, t0) = (steal_ms(), Instant::now());
            let (r, late, steal) = run(&o, (w, h), flags, &format!("{w}x{h}-{i}"))?;
            let steal_rate = (steal_ms() - steal0) / t0.elapsed().as_secs_f64();
            drop(load);
            let e = &r["latency_us"]["end_to_end"];
            let published = f(&r["frames"]["published"]);
            let (drops, late_n) = (dropped(&r["frames"]), f(&r["deadline"]["late_poses"]));
            let per_10k = (drops + late_n) * 10_000.0 / published.max(1.0);
            md.push_str(&format!(
                "| {w}×{h} | {label} | {:.0} | {:.0} | {:.0} | {:.0} | {drops} | {late_n} | {per_10k:.1} | {steal_rate:.1} |\n",
                f(&e["p50"]),
                f(&e["p99"]),
                f(&e["p999"]),
                f(&e["max"]),
            ));
            for l in &late {
                let what = match l.missing {
                    0 => format!("pose {} late", l.seq),
                    n => format!("{n} frame(s) before {} made no pose", l.seq),
                };
                log.push_str(&format!(
                    "{w}x{h} {label}: {what}, {:.0} µs end to end; steal {:.0} ms in the 100 ms before\n",
                    l.latency_us,
                    steal.before(l.capture_ns + (l.latency_us * 1000.0) as u64, 100_000_000)
                ));
            }
            eprintln!(
                "{w}x{h} {label}: p99 {:.0} µs, {drops} dropped, {late_n} late",
                f(&e["p99"])
            );
            rows.push(json!({
                "size": format!("{w}x{h}"),
                "run": label,
                "flags": flags,
                "end_to_end_us": e,
                "published": published,
                "dropped": drops,
                "late_poses": late_n,
                "late_seen": late.iter().filter(|l| l.latency_us * 1000.0 > 1e9 / o.fps).count(),
                "missing_seen": late.iter().map(|l| l.missing).sum::<u64>(),
                "steal_ms_per_s": steal_rate,
                "clock_jitter": r["deadline"]["clock_jitter"],
                "page_faults": r["stages"].as_object().map(|s| s.iter().map(|(k, v)| (k.clone(), v["page_faults"].clone())).collect::<serde_json::Map<_, _>>()),
            }));
        }
    }
    if !log.is_empty() {
        md.push_str("\n## Late poses and frames without a pose\n\n```\n");
        md.push_str(&log);
        md.push_str("```\n");
    }
    std::fs::write(
        o.out.join("loaded.json"),
        serde_json::to_string_pretty(&rows)?,
    )?;
    std::fs::write(o.out.join("loaded.md"), &md)?;
    print!("{md}");
    Ok(())
}
