//! The hot path of a stage allocates nothing of its own: write, send,
//! notify, wait, drain, receive, record the metrics. The one allocation
//! left is iceoryx2 0.10's own, inside every loan (an `Rc` for the loaned
//! sample's shared state, `arc_sync_policy::SingleThreaded::new`): this
//! test pins it to exactly one per loan, so that a change on either side
//! shows. Real iceoryx2 ports, the stage's calls, a counting allocator.

use std::time::Duration;

use skelstream_protocol::{FrameHeader, StageId, Topic, Trace};
use skelstream_runtime::ipc::{Ipc, drain, notify};
use skelstream_runtime::metrics::StageStats;
use skelstream_runtime::process::{CountingAlloc, allocations};
use skelstream_runtime::stage::wait;

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

#[test]
fn a_frame_round_trip_allocates_nothing() {
    let pipeline = format!("noalloc{}", std::process::id());
    let ipc = Ipc::new(&pipeline, "test", "skeltest_").unwrap();
    let frames = ipc.frames().unwrap();
    let publisher = ipc.frames_publisher(64 * 64).unwrap();
    let notifier = ipc.notifier(Topic::Frames).unwrap();
    let subscriber = ipc.slice_subscriber(&frames).unwrap();
    let listener = ipc.listener(Topic::Frames).unwrap();
    let mut stats = StageStats::new(StageId::Distmap, 0);
    let (mut in_loans, mut elsewhere) = (0u64, 0u64);
    let mut step = |i: u64, count: bool| {
        let a0 = allocations();
        let s = publisher.loan_slice_uninit(64 * 64).unwrap();
        let a1 = allocations();
        let mut s = unsafe { s.assume_init() };
        s.payload_mut().fill(i as u8);
        s.user_header_mut().head.index = i;
        s.send().unwrap();
        notify(&notifier);
        assert_ne!(wait(&[&listener], Duration::from_secs(5)), 0);
        drain(&listener);
        let r = subscriber.receive().unwrap().unwrap();
        let h: FrameHeader = *r.user_header();
        assert_eq!(r.payload()[7], i as u8);
        stats.input(h.head.index);
        stats.published(&Trace::default(), 1, 2);
        drop(r);
        if count {
            in_loans += a1 - a0;
            elsewhere += allocations() - a1;
        }
    };
    for i in 0..50 {
        step(i, false);
    }
    for i in 50..250 {
        step(i, true);
    }
    assert_eq!(
        elsewhere, 0,
        "allocations outside the loans in 200 round trips"
    );
    assert_eq!(in_loans, 200, "iceoryx2's allocations in 200 loans");
}
