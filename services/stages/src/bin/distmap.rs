//! `skelstream-distmap`: the distance-map worker. It takes the newest
//! frame, checks its header against its payload, and computes the
//! configured distance map straight into a loaned `distmap` sample.

use std::process::ExitCode;

use skelstream_distmap::{Mask, Method, Scratch, Spacing, distance_map};
use skelstream_protocol::{DistHeader, StageId, Topic};
use skelstream_runtime::Stage;
use skelstream_runtime::ipc::notify;
use skelstream_runtime::process::{CountingAlloc, now_ns};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

fn main() -> ExitCode {
    skelstream_runtime::stage::main(StageId::Distmap, run)
}

fn run(stage: &mut Stage) -> anyhow::Result<()> {
    let method = stage.config.distmap.method;
    let method_index = Method::ALL.iter().position(|&m| m == method).unwrap_or(0) as u32;
    let max_pixels = stage.config.max_frame_pixels();
    let frames = stage.ipc.frames()?;
    let input = stage.ipc.slice_subscriber(&frames)?;
    let listener = stage.ipc.listener(Topic::Frames)?;
    let output = stage.ipc.distmap_publisher(max_pixels)?;
    let notifier = stage.ipc.notifier(Topic::Distmap)?;
    let mut scratch = Scratch::new();
    let mut failure = None;
    stage.serve(&listener, |stage| {
        // Latest frame wins: older ones still queued count as dropped.
        let Some(frame) = skelstream_runtime::latest!(input, stage) else {
            return;
        };
        let received_ns = now_ns();
        let h = *frame.user_header();
        stage.stats.input(h.head.index);
        let payload = frame.payload();
        if let Err(why) = skelstream_runtime::validate::frame(&h, payload.len(), max_pixels) {
            stage.refuse(format_args!("{why}"));
            return;
        }
        let (w, ht) = (h.width as usize, h.height as usize);
        let mask = match Mask::new(payload, w, ht, h.stride as usize) {
            Ok(m) => m,
            Err(e) => return stage.refuse(format_args!("frame {}: {e}", h.head.seq)),
        };
        let sample = match output.loan_slice_uninit(w * ht) {
            Ok(s) => s,
            Err(e) => {
                failure = Some(format!("loan a distance map: {e:?}"));
                return skelstream_runtime::stage::request_stop();
            }
        };
        // SAFETY: shared memory is always initialised and f32 has no
        // invalid values (see skelstream_runtime::ipc); the distance map writes every
        // element.
        let mut sample = unsafe { sample.assume_init() };
        if let Err(e) = distance_map(
            method,
            &mask,
            Spacing::UNIT,
            sample.payload_mut(),
            &mut scratch,
        ) {
            return stage.refuse(format_args!("frame {}: {e}", h.head.seq));
        }
        let mut head = h.head;
        head.index = stage.stats.published;
        head.trace.stages[StageId::Distmap.index()].received_ns = received_ns;
        drop(frame);
        let published_ns = now_ns();
        head.trace.stages[StageId::Distmap.index()].published_ns = published_ns;
        *sample.user_header_mut() = DistHeader {
            head,
            width: w as u32,
            height: ht as u32,
            method: method_index,
            _reserved: 0,
        };
        match sample.send() {
            Ok(_) => {
                notify(&notifier);
                stage
                    .stats
                    .published(&head.trace, received_ns, published_ns);
            }
            Err(e) => stage.refuse(format_args!("send: {e:?}")),
        }
    });
    match failure {
        Some(f) => anyhow::bail!(f),
        None => Ok(()),
    }
}
