//! `skelstream-distmap`: the distance-map worker. It takes the newest
//! frame, checks its header against its payload, and computes the
//! configured distance map straight into a loaned `distmap` sample.

use std::process::ExitCode;

use skelstream_distmap::{Helper, Mask, Method, Scratch, Spacing, distance_map_with};
use skelstream_protocol::{DistHeader, StageId};
use skelstream_runtime::Stage;
use skelstream_runtime::port::{Distmaps, Frames, Input, Output};

/// The process: `skelstream-distmap`'s `main` (its binary in `clients/cli`
/// declares the counting allocator and calls this).
pub fn main() -> ExitCode {
    skelstream_runtime::stage::main(StageId::Distmap, run)
}

fn run(stage: &mut Stage) -> anyhow::Result<()> {
    let method = stage.config.distmap.method;
    let method_index = Method::ALL.iter().position(|&m| m == method).unwrap_or(0) as u32;
    let max_pixels = stage.config.max_frame_pixels();
    let input = Input::<Frames>::open(&stage.ipc)?;
    let mut output = Output::<Distmaps>::open_slice(&stage.ipc, StageId::Distmap, max_pixels)?;
    stage.adopt(&mut output);
    let mut scratch = Scratch::new();
    // A second thread on the CPU beside the stage's, started once: `edt`
    // splits its row pass with it (the other methods have no use for it).
    let mut helper = match stage.config.distmap_threads() {
        2 if method == Method::Edt => {
            let cpu = stage.config.distmap_helper_cpu();
            Some(Helper::spawn(move || {
                if let Some(c) = cpu
                    && let Err(e) = skelstream_runtime::process::pin_to_cpu(c)
                {
                    tracing::warn!("distmap helper: cannot pin to CPU {c}: {e}");
                }
            })?)
        }
        _ => None,
    };
    if stage.config.launcher.prefault {
        warm_up(stage, method, &mut output, &mut scratch, helper.as_mut())?;
    }
    let mut failure = None;
    stage.serve(&input, |stage| {
        // Latest frame wins: older ones still queued count as dropped.
        let Some(frame) = stage.newest(&input) else {
            return;
        };
        let h = *frame.sample.user_header();
        let payload = frame.sample.payload();
        if let Err(why) = skelstream_runtime::validate::frame(&h, payload.len(), max_pixels) {
            return stage.refuse(format_args!("{why}"));
        }
        let (w, ht) = (h.width as usize, h.height as usize);
        let mask = match Mask::new(payload, w, ht, h.stride as usize) {
            Ok(m) => m,
            Err(e) => return stage.refuse(format_args!("frame {}: {e}", h.head.seq)),
        };
        let mut sample = match output.loan_slice(w * ht) {
            Ok(s) => s,
            Err(e) => {
                failure = Some(e.to_string());
                return skelstream_runtime::stage::request_stop();
            }
        };
        // The distance map writes every element of the sample.
        if let Err(e) = distance_map_with(
            method,
            &mask,
            Spacing::UNIT,
            sample.payload_mut(),
            &mut scratch,
            helper.as_mut(),
        ) {
            return stage.refuse(format_args!("frame {}: {e}", h.head.seq));
        }
        let received_ns = frame.received_ns;
        drop(frame);
        *sample.user_header_mut() = DistHeader {
            head: h.head,
            width: w as u32,
            height: ht as u32,
            method: method_index,
            _reserved: 0,
        };
        if let Err(e) = output.send_counted(sample, h.head, received_ns, &mut stage.stats) {
            stage.refuse(format_args!("{e}"));
        }
    });
    match failure {
        Some(f) => anyhow::bail!(f),
        None => Ok(()),
    }
}

/// Computes one map of the largest frame (a rectangle one pixel inside
/// it) into a sample that is not sent, before the first frame: the
/// scratch buffers grow to their full size, and their pages and the
/// sample's are touched, here rather than on the first frames.
fn warm_up(
    stage: &Stage,
    method: Method,
    output: &mut Output<Distmaps>,
    scratch: &mut Scratch,
    mut helper: Option<&mut Helper>,
) -> anyhow::Result<()> {
    let (w, h) = (
        stage.config.pipeline.max_width as usize,
        stage.config.pipeline.max_height as usize,
    );
    let mut mask = vec![0u8; w * h];
    for y in 1..h.saturating_sub(1) {
        mask[y * w + 1..(y + 1) * w - 1].fill(1);
    }
    let mask = Mask::new(&mask, w, h, w)?;
    let mut sample = output.loan_slice(w * h)?;
    if let Some(h) = helper.as_deref_mut() {
        // Its buffers grow now, not on a frame.
        h.join_next();
    }
    distance_map_with(
        method,
        &mask,
        Spacing::UNIT,
        sample.payload_mut(),
        scratch,
        helper,
    )?;
    Ok(())
}
