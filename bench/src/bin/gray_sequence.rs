//! The gray synthetic sequence for the background-subtraction peers
//! (`bench/peers/background_peers.py`): `gray_sequence DIR [--model M]
//! [--backdrop PHOTO] [--noise-sigma S] [--frames N] [--size WxH]
//! [--seed K]` writes, for every frame (the empty scene's
//! `bootstrap_frames` first), `gray-NNNN.pgm` (what the camera sees) and
//! `truth-NNNN.pgm` (the figure's silhouette, 255; all 0 for an empty
//! frame), and for every frame after the bootstrap `mask-NNNN.pgm`:
//! skelstream's `silhouette = "background"` with its default clean-up.
//! `times.json` has the time of each `Segmenter::segment` call (one
//! thread, ns) and the bootstrap's length.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use skelstream_model::Model;
use skelstream_model::kinematics::Frame;
use skelstream_source::appearance::Scene;
use skelstream_source::segment::{Segmented, Segmenter};
use skelstream_source::synthetic::{Trajectory, radii, render};
use skelstream_source::{Params, Silhouette};

fn pgm(path: &PathBuf, w: usize, h: usize, px: &[u8]) -> Result<()> {
    let mut out = format!("P5\n{w} {h}\n255\n").into_bytes();
    out.extend_from_slice(px);
    std::fs::write(path, out).with_context(|| format!("writing {}", path.display()))
}

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let dir = PathBuf::from(args.next().unwrap_or_else(|| "bench/out/gray".into()));
    let (mut model, mut backdrop, mut noise, mut frames, mut size, mut seed) = (
        "arm3".to_string(),
        String::new(),
        8.0,
        300usize,
        (640usize, 480usize),
        42u64,
    );
    while let Some(flag) = args.next() {
        let mut value = || args.next().with_context(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--model" => model = value()?,
            "--backdrop" => backdrop = value()?,
            "--noise-sigma" => noise = value()?.parse().context("--noise-sigma")?,
            "--frames" => frames = value()?.parse().context("--frames")?,
            "--seed" => seed = value()?.parse().context("--seed")?,
            "--size" => {
                let v = value()?;
                let (w, h) = v.split_once('x').context("--size WxH")?;
                size = (w.parse().context("--size")?, h.parse().context("--size")?);
            }
            _ => bail!("unknown flag {flag}"),
        }
    }
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let model = Model::load(&model)?;
    let (w, h) = size;
    let params = Params {
        silhouette: Silhouette::Background,
        noise_sigma: noise,
        backdrop: backdrop.clone(),
        seed,
        ..Params::default()
    };
    params.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
    let style = params.style();
    let mut scene = Scene::from_params(&params, w, h).map_err(anyhow::Error::msg)?;
    let mut seg = Segmenter::new(&params, w, h).map_err(anyhow::Error::msg)?;
    let traj = Trajectory::new(&model, &style, seed);
    let (mut q, mut r) = (vec![0.0; model.dof()], vec![0.0; model.dof()]);
    let mut kin = vec![Frame::default(); model.dof()];
    let (mut fig, mut gray, mut mask) = (vec![0u8; w * h], vec![0u8; w * h], vec![0u8; w * h]);
    let empty = params.background.bootstrap_frames as usize;
    let mut times = Vec::new();
    for t in 0..empty + frames {
        let shown = t.checked_sub(empty);
        match shown {
            Some(p) => {
                traj.params(p, &mut q);
                radii(&model, &style, seed, p, &mut r);
                render(&model, &q, &r, &mut kin, &mut fig, w, h);
                scene.draw(Some(&fig), t, &mut gray);
            }
            None => {
                fig.fill(0);
                scene.draw(None, t, &mut gray);
            }
        }
        let t0 = std::time::Instant::now();
        let out = seg.segment(&gray, w, &mut mask);
        times.push(t0.elapsed().as_nanos() as u64);
        pgm(&dir.join(format!("gray-{t:04}.pgm")), w, h, &gray)?;
        let truth: Vec<u8> = fig.iter().map(|&v| v * 255).collect();
        pgm(&dir.join(format!("truth-{t:04}.pgm")), w, h, &truth)?;
        match out {
            Segmented::Mask(_) => {
                let m: Vec<u8> = mask.iter().map(|&v| v * 255).collect();
                pgm(&dir.join(format!("mask-{t:04}.pgm")), w, h, &m)?;
            }
            Segmented::Learning { .. } => {}
            Segmented::Relearn { foreground, .. } => {
                bail!("frame {t}: {foreground} px of foreground refused")
            }
        }
    }
    let json = serde_json::json!({
        "width": w, "height": h, "bootstrap_frames": empty, "frames": empty + frames,
        "noise_sigma": noise, "backdrop": backdrop, "segment_ns": times,
    });
    std::fs::write(dir.join("times.json"), json.to_string())?;
    println!("{}", dir.display());
    Ok(())
}
