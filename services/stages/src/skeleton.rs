//! `skelstream-skeleton`: the skeleton worker. It takes the newest distance
//! map, recovers the silhouette from it (foreground where the distance is
//! positive), extracts, prunes and vectorises the skeleton
//! (`skelstream_skeleton::skeletonize_distmap`), and writes the graph
//! straight into a loaned `skeleton` sample (capacity overflow is flagged
//! in the message and counted). With `[skeleton] budget_us`, a frame whose
//! skeleton would not fit the budget (by the stage's measured cost per
//! foreground pixel) is thinned on its distance map sampled every 2 or 4
//! pixels (`skelstream_skeleton::sampling`); a graph larger than the
//! message keeps its longest components whole (`skelstream_skeleton::fit`).
//! Each frame so simplified counts once in `simplified`.

use std::process::ExitCode;

use skelstream_protocol::StageId;
use skelstream_protocol::{MAX_EDGES, MAX_NODES, MAX_POINTS};
use skelstream_runtime::Stage;
use skelstream_runtime::port::{Distmaps, Input, Output, Skeletons};
use skelstream_runtime::skeleton_message::write_skeleton;
use skelstream_skeleton::fit::{Capacity, Fitter};
use skelstream_skeleton::sampling::Sampler;
use skelstream_skeleton::{Graph, Scratch, skeletonize_distmap, skeletonize_distmap_sampled};

/// The process: `skelstream-skeleton`'s `main` (its binary in `clients/cli`
/// declares the counting allocator and calls this).
pub fn main() -> ExitCode {
    skelstream_runtime::stage::main(StageId::Skeleton, run)
}

fn run(stage: &mut Stage) -> anyhow::Result<()> {
    let params = stage.config.skeleton;
    let max_pixels = stage.config.max_frame_pixels();
    let input = Input::<Distmaps>::open(&stage.ipc)?;
    let mut output = Output::<Skeletons>::open(&stage.ipc, StageId::Skeleton)?;
    stage.adopt(&mut output);
    let (mut mask, mut pixels) = (vec![0u8; max_pixels], vec![0u8; max_pixels]);
    let (mut graph, mut scratch) = (Graph::default(), Scratch::new());
    // A frame that would not fit `budget_us` is thinned on its distance
    // map sampled every 2 or 4 pixels (counted in `simplified`).
    let mut sampler = Sampler::new(params.budget_us);
    let (mw, mh) = (
        stage.config.pipeline.max_width as usize,
        stage.config.pipeline.max_height as usize,
    );
    let mut fitter = Fitter::new();
    const CAPACITY: Capacity = Capacity {
        nodes: MAX_NODES,
        edges: MAX_EDGES,
        points: MAX_POINTS,
    };
    let mut coarse = Vec::with_capacity(mw.div_ceil(2) * mh.div_ceil(2));
    if stage.config.launcher.prefault {
        warm_up(
            stage,
            &params,
            (&mut mask, &mut pixels),
            (&mut graph, &mut scratch),
        )?;
    }
    let mut failure = None;
    stage.serve(&input, |stage| {
        let Some(dist) = stage.newest(&input) else {
            return;
        };
        let h = *dist.sample.user_header();
        let (w, ht) = (h.width as usize, h.height as usize);
        let d = dist.sample.payload();
        if let Err(why) = skelstream_runtime::validate::distmap(&h, d.len(), max_pixels) {
            return stage.refuse(format_args!("{why}"));
        }
        // (A pass over the map, only when a budget needs the count.)
        let foreground = match sampler.has_budget() {
            true => d.iter().filter(|&&v| v > 0.0).count(),
            false => 0,
        };
        let factor = sampler.factor(foreground);
        let started = std::time::Instant::now();
        if let Err(e) = skeletonize_distmap_sampled(
            d,
            (w, ht),
            factor,
            &params,
            &mut coarse,
            &mut mask,
            &mut pixels,
            &mut graph,
            &mut scratch,
        ) {
            return stage.refuse(format_args!("distance map {}: {e}", h.head.seq));
        }
        sampler.observe(factor, foreground, started.elapsed().as_nanos() as u64);
        // Clutter beyond the message's capacity: the longest components
        // are kept whole rather than the graph cut in raster order.
        let fitted = fitter.fit(&mut graph, CAPACITY);
        if factor > 1 || fitted {
            stage.stats.simplified();
        }
        let received_ns = dist.received_ns;
        drop(dist);
        let mut sample = match output.loan() {
            Ok(s) => s,
            Err(e) => {
                failure = Some(e.to_string());
                return skelstream_runtime::stage::request_stop();
            }
        };
        // The counts written say which entries of the message are meaningful.
        if write_skeleton(&graph, h.head, sample.payload_mut()) {
            stage.stats.overflows += 1;
        }
        if let Err(e) = output.send_counted(sample, h.head, received_ns, &mut stage.stats) {
            stage.refuse(format_args!("{e}"));
        }
    });
    if sampler.has_budget() {
        let [full, half, quarter] = sampler.frames();
        tracing::info!(
            full,
            half,
            quarter,
            "skeleton sampling: {full} frames thinned at full resolution, {half} every 2 px, {quarter} every 4 px"
        );
    }
    match failure {
        Some(f) => anyhow::bail!(f),
        None => Ok(()),
    }
}

/// One skeleton of the largest frame (the distance map of a rectangle
/// filling it), before the first frame: the buffers grow to their full
/// size and their pages are touched here rather than on the first frames.
fn warm_up(
    stage: &Stage,
    params: &skelstream_skeleton::Params,
    (mask, pixels): (&mut [u8], &mut [u8]),
    (graph, scratch): (&mut Graph, &mut Scratch),
) -> anyhow::Result<()> {
    let (w, ht) = (
        stage.config.pipeline.max_width as usize,
        stage.config.pipeline.max_height as usize,
    );
    let rect: Vec<f32> = (0..w * ht)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            (x + 1).min(y + 1).min(w - x).min(ht - y) as f32 - 1.0
        })
        .collect();
    skeletonize_distmap(&rect, (w, ht), params, mask, pixels, graph, scratch)?;
    Ok(())
}
