//! `skelstream-skeleton`: the skeleton worker. It takes the newest distance
//! map, recovers the silhouette from it (foreground where the distance is
//! positive), extracts, prunes and vectorises the skeleton, and writes the
//! graph straight into a loaned `skeleton` sample (capacity overflow is
//! flagged in the message and counted).

use std::process::ExitCode;

use skelstream_protocol::{StageId, Topic};
use skelstream_runtime::Stage;
use skelstream_runtime::ipc::notify;
use skelstream_runtime::process::{CountingAlloc, now_ns};
use skelstream_runtime::skeleton_message::write_skeleton;
use skelstream_skeleton::{Graph, Scratch, skeletonize};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

fn main() -> ExitCode {
    skelstream_runtime::stage::main(StageId::Skeleton, run)
}

fn run(stage: &mut Stage) -> anyhow::Result<()> {
    let params = stage.config.skeleton;
    let max_pixels = stage.config.max_frame_pixels();
    let dist_service = stage.ipc.distmap()?;
    let input = stage.ipc.slice_subscriber(&dist_service)?;
    let listener = stage.ipc.listener(Topic::Distmap)?;
    let skel_service = stage.ipc.skeleton()?;
    let output = stage.ipc.publisher(&skel_service)?;
    let notifier = stage.ipc.notifier(Topic::Skeleton)?;
    let (mut mask, mut pixels) = (vec![0u8; max_pixels], vec![0u8; max_pixels]);
    let (mut graph, mut scratch) = (Graph::default(), Scratch::new());
    let mut failure = None;
    stage.serve(&listener, |stage| {
        let Some(dist) = skelstream_runtime::latest!(input, stage) else {
            return;
        };
        let received_ns = now_ns();
        let h = *dist.user_header();
        stage.stats.input(h.head.index);
        let (w, ht) = (h.width as usize, h.height as usize);
        let d = dist.payload();
        if let Err(why) = skelstream_runtime::validate::distmap(&h, d.len(), max_pixels) {
            return stage.refuse(format_args!("{why}"));
        }
        let m = &mut mask[..w * ht];
        for (o, &v) in m.iter_mut().zip(d) {
            *o = (v > 0.0) as u8;
        }
        let Ok(m) = skelstream_distmap::Mask::packed(m, w, ht) else {
            return stage.refuse(format_args!("distance map {}: bad size", h.head.seq));
        };
        if let Err(e) = skeletonize(
            &m,
            d,
            &params,
            &mut pixels[..w * ht],
            &mut graph,
            &mut scratch,
        ) {
            return stage.refuse(format_args!("distance map {}: {e}", h.head.seq));
        }
        drop(dist);
        let sample = match output.loan_uninit() {
            Ok(s) => s,
            Err(e) => {
                failure = Some(format!("loan a skeleton: {e:?}"));
                return skelstream_runtime::stage::request_stop();
            }
        };
        // SAFETY: shared memory is always initialised and a Skeleton is
        // plain numbers (see skelstream_runtime::ipc); the counts written below say
        // which entries are meaningful.
        let mut sample = unsafe { sample.assume_init() };
        let mut head = h.head;
        head.index = stage.stats.published;
        head.trace.stages[StageId::Skeleton.index()].received_ns = received_ns;
        if write_skeleton(&graph, head, sample.payload_mut()) {
            stage.stats.overflows += 1;
        }
        let published_ns = now_ns();
        sample.payload_mut().head.trace.stages[StageId::Skeleton.index()].published_ns =
            published_ns;
        head.trace.stages[StageId::Skeleton.index()].published_ns = published_ns;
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
