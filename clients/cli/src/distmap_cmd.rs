//! `skelstream distmap`: the distance map of an image's silhouette.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use skelstream_distmap::{Helper, Mask, Method, Scratch, Spacing, distance_map_with};

use crate::imageio::{self, FloatFormat, SilhouetteArgs};

#[derive(clap::Args)]
pub struct Args {
    /// Input image (PNG, PGM, JPEG, TIFF, ...); colour is taken as luma.
    input: PathBuf,
    /// Output: .npy (float32), .tiff (float32) or .png (8-bit visualisation).
    #[arg(short, long, value_name = "OUT")]
    output: Option<PathBuf>,
    /// The distance.
    #[arg(long, value_enum, default_value_t)]
    method: Method,
    /// Pixel spacing ROW,COL (edt, danielsson, brute-force-euclidean only).
    #[arg(long, value_name = "ROW,COL")]
    spacing: Option<String>,
    #[command(flatten)]
    silhouette: SilhouetteArgs,
    /// Time N runs on the loaded mask and print one JSON line.
    #[arg(long, value_name = "N")]
    repeat: Option<u32>,
    /// Threads: 2 splits `edt`'s row pass with a second thread (the other
    /// methods use one).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=2))]
    threads: u8,
    /// Pin the second thread to this CPU (and the first with `taskset`, to
    /// time the split as the pipeline's stage runs it).
    #[arg(long, value_name = "CPU", requires = "threads")]
    helper_cpu: Option<usize>,
    /// With --repeat: sleep this long before each timed run, as between a
    /// stream's frames (a core that has been idle computes slower).
    #[arg(long, value_name = "MS", default_value_t = 0, requires = "repeat")]
    gap_ms: u64,
}

pub fn parse_spacing(s: &str) -> Result<Spacing> {
    let parts: Vec<&str> = s.split(',').collect();
    let [row, col] = parts[..] else {
        bail!("invalid --spacing `{s}`: expected ROW,COL");
    };
    let parse = |v: &str| {
        v.trim()
            .parse::<f64>()
            .with_context(|| format!("invalid --spacing `{s}`: `{v}` is not a number"))
    };
    Spacing::new(parse(row)?, parse(col)?).with_context(|| format!("invalid --spacing `{s}`"))
}

pub fn run(args: Args) -> Result<()> {
    let method = args.method;
    let spacing = match &args.spacing {
        Some(s) => {
            let sp = parse_spacing(s)?;
            if !method.supports_spacing() {
                bail!(
                    "--spacing is not supported by method `{method}` (only edt, danielsson and brute-force-euclidean)"
                );
            }
            sp
        }
        None => Spacing::UNIT,
    };
    if args.output.is_none() && args.repeat.is_none() {
        bail!("missing output: give -o OUT (or --repeat N to time only)");
    }
    if let Some(out) = &args.output {
        FloatFormat::from_path(out)?;
    }
    if args.repeat == Some(0) {
        bail!("--repeat must be at least 1");
    }
    let sil = imageio::load_silhouette(&args.input, args.silhouette)?;
    let mask = Mask::packed(&sil.pixels, sil.width, sil.height)?;
    let mut out = vec![0f32; mask.len()];
    let mut scratch = Scratch::new();
    let mut helper = match args.threads {
        2 => {
            let cpu = args.helper_cpu;
            Some(
                Helper::spawn(move || {
                    if let Some(c) = cpu
                        && let Err(e) = skelstream_runtime::process::pin_to_cpu(c)
                    {
                        eprintln!("warning: cannot pin the second thread to CPU {c}: {e}");
                    }
                })
                .context("cannot start the second thread")?,
            )
        }
        _ => None,
    };
    let (w, h) = (sil.width, sil.height);
    let mut transform = || {
        distance_map_with(
            method,
            &mask,
            spacing,
            &mut out,
            &mut scratch,
            helper.as_mut(),
        )
    };
    match args.repeat {
        Some(n) => {
            let gap = std::time::Duration::from_millis(args.gap_ms);
            println!("{}", repeat_timing(method.name(), w, h, n, gap, transform)?);
        }
        None => transform()?,
    }
    if let Some(path) = &args.output {
        imageio::write_float_image(path, sil.width, sil.height, &out)?;
    }
    Ok(())
}

/// Runs `f` `n` times (after a first run, not counted, has sized the
/// buffers: the runs are warm, as in a stream), each after sleeping
/// `gap` (as between a stream's frames), and returns the timing line.
pub fn repeat_timing<E: std::error::Error + Send + Sync + 'static>(
    method: &str,
    width: usize,
    height: usize,
    n: u32,
    gap: std::time::Duration,
    mut f: impl FnMut() -> Result<(), E>,
) -> Result<String> {
    f()?;
    let mut times = Vec::with_capacity(n as usize);
    for _ in 0..n {
        std::thread::sleep(gap);
        let t = Instant::now();
        f()?;
        times.push(t.elapsed().as_secs_f64() * 1e6);
    }
    Ok(timing_json(method, width, height, &mut times))
}

/// The `--repeat` line: `{"method", "width", "height", "runs", "median_us", "min_us", "p99_us", "max_us"}`.
pub fn timing_json(method: &str, width: usize, height: usize, times_us: &mut [f64]) -> String {
    times_us.sort_by(f64::total_cmp);
    let n = times_us.len();
    let median = if n % 2 == 1 {
        times_us[n / 2]
    } else {
        (times_us[n / 2 - 1] + times_us[n / 2]) / 2.0
    };
    #[derive(serde::Serialize)]
    struct Timing<'a> {
        method: &'a str,
        width: usize,
        height: usize,
        runs: usize,
        median_us: f64,
        min_us: f64,
        p99_us: f64,
        max_us: f64,
    }
    serde_json::to_string(&Timing {
        method,
        width,
        height,
        runs: n,
        median_us: median,
        min_us: times_us[0],
        // The nearest rank.
        p99_us: times_us[(n * 99).div_ceil(100).max(1) - 1],
        max_us: times_us[n - 1],
    })
    .expect("plain numbers serialise")
}
