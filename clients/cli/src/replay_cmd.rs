//! `skelstream replay`: feeds a recorded run back through a pipeline, for
//! a deterministic re-run: silhouettes from a directory (`record
//! --silhouettes`), or the poses of a JSON Lines recording drawn again by
//! the synthetic renderer. By default in lock step: each frame waits for
//! its pose before the next goes, so no frame is dropped and two replays
//! of the same input give the same poses.

use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, bail};
use skelstream_model::Model;
use skelstream_model::kinematics::Frame;
use skelstream_source::synthetic::{Style, render};

use crate::record_cmd::pose_json;

#[derive(clap::Args)]
pub struct Args {
    /// A poses recording (JSON Lines from `skelstream record -o`), drawn
    /// again with --model at the recorded parameters.
    poses: Option<PathBuf>,
    /// Or a directory of silhouettes (any image files, name order;
    /// foreground = brighter than 127).
    #[arg(long)]
    frames: Option<PathBuf>,
    /// The model of a poses recording (default: the one named in it).
    #[arg(long)]
    model: Option<String>,
    /// Width of the frames drawn from recorded poses, pixels.
    #[arg(long, default_value_t = 640)]
    width: usize,
    /// Height of the frames drawn from recorded poses, pixels.
    #[arg(long, default_value_t = 480)]
    height: usize,
    #[command(flatten)]
    target: crate::PipelineArgs,
    /// Send at this rate instead of in lock step (frames may then drop).
    #[arg(long)]
    fps: Option<f64>,
    /// The poses of the replay, as JSON Lines.
    #[arg(short, long)]
    output: Option<PathBuf>,
}

/// Writes one replayed frame into a mask and says its size.
type FrameMaker = Box<dyn FnMut(&mut [u8]) -> Result<(usize, usize)>>;

pub fn run(args: Args) -> Result<()> {
    // The frames to send, as a closure writing frame k into a mask.
    let (w, h) = (args.width, args.height);
    let mut sources: Vec<FrameMaker> = Vec::new();
    match (&args.poses, &args.frames) {
        (Some(path), None) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("read {}", path.display()))?;
            let mut model: Option<Model> = args.model.as_deref().map(Model::load).transpose()?;
            for (i, line) in text
                .lines()
                .enumerate()
                .filter(|(_, l)| !l.trim().is_empty())
            {
                let v: serde_json::Value = serde_json::from_str(line)
                    .with_context(|| format!("{}:{}: not JSON", path.display(), i + 1))?;
                if model.is_none() {
                    let name = v["model"]
                        .as_str()
                        .with_context(|| format!("{}:{}: no model", path.display(), i + 1))?;
                    model = Some(Model::load(name)?);
                }
                let m = model.clone().expect("set above");
                let params: Vec<f64> = v["params"]
                    .as_array()
                    .filter(|a| a.len() == m.dof())
                    .with_context(|| {
                        format!("{}:{}: expected {} params", path.display(), i + 1, m.dof())
                    })?
                    .iter()
                    .map(|x| x.as_f64().filter(|f| f.is_finite()))
                    .collect::<Option<_>>()
                    .with_context(|| {
                        format!(
                            "{}:{}: a parameter is not a finite number",
                            path.display(),
                            i + 1
                        )
                    })?;
                let radii = vec![Style::default().radius; m.dof()];
                let mut frames = vec![Frame::default(); m.dof()];
                sources.push(Box::new(move |mask| {
                    render(&m, &params, &radii, &mut frames, mask, w, h);
                    Ok((w, h))
                }));
            }
        }
        (None, Some(dir)) => {
            let files = skelstream_source::images::list(&dir.to_string_lossy())
                .map_err(anyhow::Error::msg)?;
            for f in files {
                sources.push(Box::new(move |mask| {
                    let g = image::open(&f)
                        .with_context(|| format!("{}", f.display()))?
                        .into_luma8();
                    let (fw, fh) = (g.width() as usize, g.height() as usize);
                    if fw * fh > mask.len() {
                        bail!(
                            "{}: {fw}x{fh} is larger than --width × --height",
                            f.display()
                        );
                    }
                    for (o, &v) in mask.iter_mut().zip(g.as_raw()) {
                        *o = (v > 127) as u8;
                    }
                    Ok((fw, fh))
                }));
            }
        }
        _ => bail!("give a poses recording, or --frames DIR (one of them)"),
    }
    // The inputs were read (a bad one is refused, exit 2): the replay
    // itself.
    use crate::AfterStart;
    replay(args, sources).after_start()
}

fn replay(args: Args, mut sources: Vec<FrameMaker>) -> Result<()> {
    let (w, h) = (args.width, args.height);
    let client = args.target.client()?;
    let mut poses = client.poses()?;
    let mut out = match &args.output {
        Some(p) => Some(BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("create {}", p.display()))?,
        )),
        None => None,
    };
    let mut injector = client.injector(w * h)?;
    let mut mask = vec![0u8; w * h];
    let (mut sent, mut received) = (0u64, 0u64);
    for (seq, make) in sources.iter_mut().enumerate() {
        let (fw, fh) = match make(&mut mask) {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!("frame {seq} skipped: {e:#}");
                continue;
            }
        };
        injector.send(seq as u64, &mask[..fw * fh], fw, fh)?;
        sent += 1;
        match args.fps {
            Some(fps) => std::thread::sleep(Duration::from_secs_f64(1.0 / fps)),
            None => {
                // Lock step: the pose of this frame before the next frame.
                loop {
                    let p = poses.next(Duration::from_secs(10))?.with_context(|| {
                        format!("no pose for frame {seq} within 10 s: is pipeline `{}` (prefix {}) running?", args.target.pipeline, args.target.ipc_prefix)
                    })?;
                    if let Some(o) = out.as_mut() {
                        writeln!(o, "{}", pose_json(&p, None))?;
                    }
                    received += 1;
                    if p.head.seq == seq as u64 {
                        break;
                    }
                }
            }
        }
    }
    if let Some(mut o) = out {
        o.flush()?;
    }
    tracing::info!(
        sent,
        received,
        "replay done: {sent} frames sent, {received} poses received"
    );
    Ok(())
}
