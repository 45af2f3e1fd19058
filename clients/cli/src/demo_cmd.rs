//! `skelstream demo`: source, distance map, skeleton and tracker called in
//! one thread on the synthetic figure, with per-stage latency and the
//! accuracy against the ground truth. It is the in-process lower bound of
//! the pipeline (which puts each stage in its own process).

use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use skelstream_distmap::{
    Mask, Method as DistMethod, Scratch as DistScratch, Spacing, distance_map,
};
use skelstream_model::JointKind;
use skelstream_model::kinematics::{Frame, Point, forward, point};
use skelstream_skeleton::{Graph, Params, Scratch, skeletonize_distmap};
use skelstream_source::appearance::Scene;
use skelstream_source::segment::{Segmented, Segmenter, mask_cleaner};
use skelstream_source::synthetic::{
    Style, Trajectory, boundary_noise, closest_limbs, radii, render,
};
use skelstream_source::{Appearance, Motion, Silhouette};
use skelstream_tracker::calibrate::{Calibrator, Figure, Step};
use skelstream_tracker::track::{TrackConfig, Tracker};
use skelstream_tracker::{Config, Solver};

use crate::ik_cmd::load_model;

/// Limbs of the drawn figure closer than this (px, between capsules)
/// touch: the silhouette may not show them apart (as in the tracking
/// tests).
const APART_PX: f64 = 2.0;

#[derive(clap::Args)]
pub struct Args {
    /// The model: a preset (arm2, arm3, arm6, stick-figure) or a TOML file.
    #[arg(long, default_value = "arm3")]
    model: String,
    /// How many frames of the synthetic source.
    #[arg(long, default_value_t = 600)]
    frames: usize,
    /// Frame width, pixels.
    #[arg(long, default_value_t = 640)]
    width: usize,
    /// Frame height, pixels.
    #[arg(long, default_value_t = 480)]
    height: usize,
    /// Seed of the trajectory and the limb widths.
    #[arg(long, default_value_t = 42)]
    seed: u64,
    /// How the frames look: the silhouette itself, or a camera's gray
    /// view (the figure over a background, with noise, an illumination
    /// drift and a shadow) segmented by the background model after
    /// `[source.background] bootstrap_frames` frames of the empty scene.
    #[arg(long, value_enum, default_value = "mask")]
    appearance: Appearance,
    /// Gray: the background image (default: a texture from the seed).
    #[arg(long)]
    backdrop: Option<String>,
    /// Gray: the sensor noise's standard deviation, in gray levels.
    #[arg(long, default_value_t = 4.0)]
    noise_sigma: f64,
    /// Frames per second: each frame starts at its slot (`t / fps` after
    /// the first), as `skelstream run --fps` paces the pipeline, so that
    /// the stages meet the same idle gaps between frames (cold caches, a
    /// sleeping core). Without it the frames run back to back.
    #[arg(long)]
    fps: Option<f64>,
    /// The figure drawn this many times its nominal size (links and limb
    /// widths, about the model's base), as a subject of unknown size.
    #[arg(long, default_value_t = 1.0)]
    scale: f64,
    /// Estimate the model's scale from the first frames' skeletons and
    /// refine it while tracking (`[tracker] calibrate`).
    #[arg(long)]
    calibrate: bool,
    /// Accuracy over the frames from this one on (time to calibrate).
    #[arg(long, default_value_t = 0)]
    settle: usize,
    /// The figure moves this many times faster: frame t shows the
    /// trajectory at step speed × t (a harder sequence, same ground truth).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=10))]
    speed: u32,
    /// Gaps in the sequence, `EVERY:SKIP`: after every EVERY frames shown,
    /// SKIP frames of the trajectory are not (a camera that stalls).
    #[arg(long, value_parser = parse_gaps)]
    gaps: Option<(usize, usize)>,
    /// Each frame of the trajectory is not shown with this probability
    /// (seeded by --seed): frames dropped at random.
    #[arg(long, default_value_t = 0.0)]
    drop: f64,
    /// How the figure moves: random smooth sines per joint, or (the stick
    /// figure) a choreography of limbs crossing on purpose: arms crossed,
    /// a clap, a step across.
    #[arg(long, value_enum, default_value = "sines")]
    motion: Motion,
    /// Each pixel on the drawn figure's outline flips with this
    /// probability (seeded by --seed and the frame), as
    /// `[source] boundary_noise`: a ragged silhouette.
    #[arg(long, default_value_t = 0.0)]
    boundary_noise: f64,
    /// The silhouette's clean-up (`[source.cleanup] max_hole_area`): holes
    /// of at most this many pixels filled (default: none for the mask,
    /// the background method's 100 for gray).
    #[arg(long)]
    max_hole_area: Option<u32>,
    /// The silhouette's clean-up (`[source.cleanup] open_radius`): an
    /// opening by a (2R+1)² square (default: none for the mask, 2 for
    /// gray).
    #[arg(long)]
    open_radius: Option<u32>,
    /// The silhouette's clean-up (`[source.cleanup] median_radius`): a
    /// median over a (2R+1)² square (default: none for the mask, 2 for
    /// gray).
    #[arg(long)]
    median_radius: Option<u32>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    json: bool,
}

fn parse_gaps(s: &str) -> Result<(usize, usize), String> {
    let bad = || format!("{s:?}: expected EVERY:SKIP, two whole numbers with EVERY >= 1");
    let (a, b) = s.split_once(':').ok_or_else(bad)?;
    let (every, skip) = (a.parse().map_err(|_| bad())?, b.parse().map_err(|_| bad())?);
    if every == 0 {
        return Err(bad());
    }
    Ok((every, skip))
}

/// The trajectory step each shown frame is at: `speed` steps a frame,
/// `skip` more after every `every` frames (`gaps`), and one more with
/// probability `drop` (a splitmix64 stream of `seed`).
struct Sequence {
    speed: usize,
    gaps: Option<(usize, usize)>,
    drop: f64,
    state: u64,
    step: usize,
}

impl Sequence {
    fn next_random(&mut self) -> f64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        (z ^ (z >> 31)) as f64 / u64::MAX as f64
    }

    /// The step of shown frame `t` (called for t = 0, 1, 2, ...).
    fn at(&mut self, t: usize) -> usize {
        if t > 0 {
            self.step += self.speed;
            if let Some((every, skip)) = self.gaps
                && t.is_multiple_of(every)
            {
                self.step += skip * self.speed;
            }
            while self.drop > 0.0 && self.next_random() < self.drop {
                self.step += self.speed;
            }
        }
        self.step
    }
}

fn percentiles(v: &mut [f64]) -> serde_json::Value {
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    serde_json::json!({"p50": q(0.5), "p90": q(0.9), "p99": q(0.99), "max": q(1.0)})
}

pub fn run(args: Args) -> Result<()> {
    if args.frames == 0
        || args.width < 16
        || args.height < 16
        || args.width > 8192
        || args.height > 8192
    {
        bail!("--frames must be >= 1 and --width/--height within 16..=8192");
    }
    if let Some(fps) = args.fps
        && !(fps > 0.0 && fps <= 10_000.0)
    {
        bail!("--fps {fps}: expected a rate in (0, 10000] frames per second");
    }
    if !(0.0..=0.5).contains(&args.drop) {
        bail!("--drop {}: expected a probability in 0..=0.5", args.drop);
    }
    if !(0.0..=1.0).contains(&args.boundary_noise) {
        bail!(
            "--boundary-noise {}: expected a probability in 0..=1",
            args.boundary_noise
        );
    }
    let mut sequence = Sequence {
        speed: args.speed as usize,
        gaps: args.gaps,
        drop: args.drop,
        state: args.seed ^ 0xD1B5_4A32_D192_ED03,
        step: 0,
    };
    let model = load_model(&args.model)?;
    if !(args.scale.is_finite() && (0.1..=10.0).contains(&args.scale)) {
        bail!("--scale {}: expected 0.1 to 10", args.scale);
    }
    // What the source draws: the subject at its own size.
    let drawn = model.scaled(args.scale);
    let (w, h, n) = (args.width, args.height, model.dof());
    let style = Style {
        boundary_noise: args.boundary_noise,
        ..Style::default()
    };
    let mut calibrator = args.calibrate.then(|| {
        Calibrator::with_figure(
            &model,
            Figure::new(&model, style.radius, &Params::default()),
        )
    });
    let tr = Trajectory::of(args.motion, &model, &style, args.seed).map_err(anyhow::Error::msg)?;
    let mut tracker = Tracker::new(
        Solver::new(model.clone(), Config::default()),
        TrackConfig::default(),
    );
    let (mut mask, mut dist, mut skel) = (vec![0u8; w * h], vec![0f32; w * h], vec![0u8; w * h]);
    let (mut recovered, mut noise_scratch) = (vec![0u8; w * h], Vec::with_capacity(w * h));
    let (mut graph, mut sk, mut ds) = (Graph::default(), Scratch::new(), DistScratch::new());
    let (mut truth, mut r, mut fr, mut fr2) = (
        vec![0.0; n],
        vec![0.0; n],
        vec![Frame::default(); n],
        vec![Frame::default(); n],
    );
    // The source's settings: the clean-up, and for a camera's view its
    // segmentation by the background model.
    let mut params = skelstream_source::Params {
        noise_sigma: args.noise_sigma,
        backdrop: args.backdrop.clone().unwrap_or_default(),
        seed: args.seed,
        radius: style.radius,
        ..Default::default()
    };
    if args.appearance == Appearance::Gray {
        params.silhouette = Silhouette::Background;
    }
    params.cleanup.max_hole_area = args.max_hole_area;
    params.cleanup.open_radius = args.open_radius;
    params.cleanup.median_radius = args.median_radius;
    params.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
    // The drawn silhouette's clean-up (a segmented one's is the
    // segmenter's), as the pipeline's source does it.
    let mut drawn_cleaner = match args.appearance {
        Appearance::Mask => mask_cleaner(&params, w, h).map_err(anyhow::Error::msg)?,
        Appearance::Gray => None,
    };
    // A camera's view: the scene, its gray frame, the segmentation.
    let mut camera = match args.appearance {
        Appearance::Mask => None,
        Appearance::Gray => {
            let mut scene = Scene::from_params(&params, w, h).map_err(anyhow::Error::msg)?;
            let mut seg = Segmenter::new(&params, w, h).map_err(anyhow::Error::msg)?;
            let mut gray = vec![0u8; w * h];
            // The empty scene, learned.
            let empty = params.background.bootstrap_frames as usize;
            for t in 0..empty {
                scene.draw(None, t, &mut gray);
                seg.segment(&gray, w, &mut mask);
            }
            Some((scene, seg, gray, vec![0u8; w * h], empty))
        }
    };
    let mut times: [Vec<f64>; 5] = Default::default();
    let (mut sq, mut count, mut tracked, mut eff_err) = (0.0, 0usize, 0usize, Vec::new());
    let mut per_joint = vec![0.0; n];
    // Per contact kind (the two limbs of the drawn figure that touch, or
    // "apart"): the revolute joints' squared errors, their count, frames.
    let mut contacts: std::collections::BTreeMap<String, (f64, usize, usize)> = Default::default();
    // Paced: frames that could not start at their slot (the previous one
    // ran past it), so that a rate too high for the machine shows.
    let (start, mut late) = (Instant::now(), 0usize);
    let mut refined = None;
    for t in 0..args.frames {
        if let Some(fps) = args.fps {
            let slot = start + Duration::from_secs_f64(t as f64 / fps);
            match slot.checked_duration_since(Instant::now()) {
                Some(wait) => std::thread::sleep(wait),
                None if t > 0 => late += 1,
                None => {}
            }
        }
        let t0 = Instant::now();
        let last = sequence.step;
        let step = sequence.at(t);
        // The camera's frames since the last one shown (gaps, drops): no
        // motion carries a limb's identity across them.
        // (0 for the first frame: `elapsed` counts it as the next.)
        tracker.elapsed(((step - last) / sequence.speed) as u32);
        tr.params(step, &mut truth);
        radii(&model, &style, args.seed, step, &mut r);
        r.iter_mut().for_each(|r| *r *= args.scale);
        // The figure as the pipeline's synthetic source draws it
        // (`services/stages/src/source.rs`): the noise seeded by the frame.
        let mut draw = |figure: &mut [u8]| {
            render(&drawn, &truth, &r, &mut fr, figure, w, h);
            let p = style.boundary_noise;
            boundary_noise(figure, w, h, p, args.seed, t, &mut noise_scratch);
        };
        match &mut camera {
            None => {
                draw(&mut mask);
                if let Some(c) = &mut drawn_cleaner {
                    c.apply(&mut mask);
                }
            }
            Some((scene, seg, gray, figure, empty)) => {
                draw(figure);
                scene.draw(Some(figure), t + *empty, gray);
                if let Segmented::Relearn { foreground, .. } = seg.segment(gray, w, &mut mask) {
                    bail!(
                        "frame {t}: {foreground} px of foreground: the background model refused it"
                    );
                }
            }
        }
        let t1 = Instant::now();
        let m = Mask::packed(&mask, w, h)?;
        distance_map(DistMethod::Edt, &m, Spacing::UNIT, &mut dist, &mut ds)?;
        let t2 = Instant::now();
        // The skeleton stage's step, as the pipeline runs it: from the
        // distance map alone.
        skeletonize_distmap(
            &dist,
            (w, h),
            &Params::default(),
            &mut recovered,
            &mut skel,
            &mut graph,
            &mut sk,
        )?;
        let t3 = Instant::now();
        // The last frame's refinement, then this frame's estimate.
        if let Some(s) = refined.take() {
            tracker.rescale(&model, s);
        }
        let step = calibrator.as_mut().map(|c| c.observe(&graph));
        if let Some(Step::Changed(s)) = step {
            tracker.rescale(&model, s);
        }
        if step == Some(Step::Gathering) {
            // No frame measured yet: no scale, no pose (counted as not
            // tracked).
            tracker.result.tracked = false;
            tracker.result.params.copy_from_slice(&model.initial());
        } else {
            tracker.track_with_map(
                &graph,
                skelstream_tracker::silhouette::Map::new(&dist, w, h).as_ref(),
            );
        }
        // The fit refines the scale, for the next frame (this one's pose
        // is scored at the scale it was fitted at).
        if let Some(Step::Changed(s)) = calibrator.as_mut().map(|c| c.refine(&mut tracker, &model))
        {
            refined = Some(s);
        }
        let res = &tracker.result;
        let t4 = Instant::now();
        for (k, (a, b)) in [(t0, t1), (t1, t2), (t2, t3), (t3, t4), (t1, t4)]
            .into_iter()
            .enumerate()
        {
            times[k].push((b - a).as_secs_f64() * 1e6);
        }
        if t < args.settle {
            continue;
        }
        tracked += res.tracked as usize;
        for ((a, b), j) in res.params.iter().zip(&truth).zip(&mut per_joint) {
            sq += (a - b) * (a - b);
            *j += (a - b) * (a - b);
            count += 1;
        }
        let kind = match closest_limbs(&drawn, &truth, &r, &mut fr) {
            (gap, Some((a, b))) if gap < APART_PX => {
                let limb = |k: usize| match drawn.joints.get(k) {
                    Some(j) => j.name.as_str(),
                    None => drawn.effectors[k - n].name.as_str(),
                };
                format!("{} × {}", limb(a), limb(b))
            }
            _ => "apart".to_string(),
        };
        let c = contacts.entry(kind).or_default();
        for ((a, b), j) in res.params.iter().zip(&truth).zip(&drawn.joints) {
            if j.kind == JointKind::Revolute {
                c.0 += (a - b) * (a - b);
                c.1 += 1;
            }
        }
        c.2 += 1;
        forward(&drawn, &truth, &mut fr);
        let fitted = tracker.model();
        forward(fitted, &res.params, &mut fr2);
        for e in 0..model.effectors.len() {
            eff_err.push(
                (point(&drawn, &fr, Point::Effector(e)).0
                    - point(fitted, &fr2, Point::Effector(e)).0)
                    .length(),
            );
        }
    }
    eff_err.sort_by(f64::total_cmp);
    let scored = args.frames.saturating_sub(args.settle).max(1) as f64;
    let joints: serde_json::Map<String, serde_json::Value> = model
        .joints
        .iter()
        .zip(&per_joint)
        .map(|(j, &e)| (j.name.clone(), (e / scored).sqrt().into()))
        .collect();
    let summary = serde_json::json!({
        "model": model.name,
        "frames": args.frames,
        "width": w,
        "height": h,
        "fps": args.fps,
        "drawn_scale": args.scale,
        "estimated_scale": calibrator.as_ref().and_then(|c| c.scale()),
        "late_frames": late,
        "speed": args.speed,
        "gaps": args.gaps.map(|(every, skip)| serde_json::json!({"every": every, "skip": skip})),
        "drop": args.drop,
        "boundary_noise": args.boundary_noise,
        "cleanup": {
            "max_hole_area": args.max_hole_area,
            "open_radius": args.open_radius,
            "median_radius": args.median_radius,
        },
        "motion": format!("{:?}", args.motion).to_lowercase(),
        "sequence_steps": sequence.step + 1,
        "latency_us": {
            "source": percentiles(&mut times[0]),
            "distmap": percentiles(&mut times[1]),
            "skeleton": percentiles(&mut times[2]),
            "tracker": percentiles(&mut times[3]),
            "frame_to_pose": percentiles(&mut times[4]),
        },
        "accuracy": {
            "joint_rmse_deg": (sq / count as f64).sqrt(),
            "per_joint_rmse": joints,
            "effector_error_px": {"median": eff_err[eff_err.len() / 2], "p95": eff_err[(eff_err.len() - 1) * 95 / 100]},
            "tracked_fraction": tracked as f64 / args.frames.saturating_sub(args.settle).max(1) as f64,
            "contacts": contacts.iter().map(|(k, &(s, c, f))| (k.clone(), serde_json::json!({
                "frames": f,
                "joint_rmse_deg": (s / c.max(1) as f64).sqrt(),
            }))).collect::<serde_json::Map<String, serde_json::Value>>(),
        },
    });
    if args.json {
        println!("{summary}");
        return Ok(());
    }
    let l = &summary["latency_us"];
    let pace = match args.fps {
        Some(fps) => format!("paced at {fps} fps ({late} frames late)"),
        None => "back to back".into(),
    };
    println!(
        "skelstream demo: {} on {}x{}, {} frames {pace}, stages in one thread (the pipeline's lower bound)",
        model.name, w, h, args.frames
    );
    println!(
        "{:<14} {:>9} {:>9} {:>9} {:>9}",
        "latency (µs)", "p50", "p90", "p99", "max"
    );
    for stage in ["source", "distmap", "skeleton", "tracker", "frame_to_pose"] {
        let s = &l[stage];
        let f = |k: &str| s[k].as_f64().unwrap_or(f64::NAN);
        println!(
            "{stage:<14} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
            f("p50"),
            f("p90"),
            f("p99"),
            f("max")
        );
    }
    let a = &summary["accuracy"];
    println!(
        "accuracy: joint RMSE {:.3}°, effector error median {:.3} px (p95 {:.3}), tracked {:.1} % of frames",
        a["joint_rmse_deg"].as_f64().unwrap_or(f64::NAN),
        a["effector_error_px"]["median"]
            .as_f64()
            .unwrap_or(f64::NAN),
        a["effector_error_px"]["p95"].as_f64().unwrap_or(f64::NAN),
        100.0 * a["tracked_fraction"].as_f64().unwrap_or(f64::NAN)
    );
    if let Some((name, e)) = model
        .joints
        .iter()
        .zip(&per_joint)
        .max_by(|a, b| a.1.total_cmp(b.1))
    {
        println!(
            "worst joint: {} at {:.3}° RMSE",
            name.name,
            (e / scored).sqrt()
        );
    }
    // Where the error lives: by contact kind, the most frequent first.
    let mut kinds: Vec<_> = contacts.iter().collect();
    kinds.sort_by_key(|(_, c)| std::cmp::Reverse(c.2));
    for (kind, &(s, c, f)) in kinds {
        println!(
            "  {kind:<32} {:>5.1} % of frames, revolute joints' RMSE {:.3}°",
            100.0 * f as f64 / scored,
            (s / c.max(1) as f64).sqrt()
        );
    }
    Ok(())
}
