//! The hot path of a stage allocates nothing of its own: write, send,
//! notify, wait, drain, receive, record the metrics, through the typed
//! ports every stage uses. The one allocation
//! left is iceoryx2 0.10's own, inside every loan (an `Rc` for the loaned
//! sample's shared state, `arc_sync_policy::SingleThreaded::new`): this
//! test pins it to exactly one per loan, so that a change on either side
//! shows. Real iceoryx2 ports, the stage's calls, a counting allocator.

use std::time::Duration;

use skelstream_protocol::{Head, StageId};
use skelstream_runtime::ipc::Ipc;
use skelstream_runtime::metrics::StageStats;
use skelstream_runtime::port::{Frames, Input, Output};
use skelstream_runtime::process::{CountingAlloc, allocations, now_ns};
use skelstream_runtime::stage::wait;

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

#[test]
fn a_frame_round_trip_allocates_nothing() {
    let pipeline = format!("noalloc{}", std::process::id());
    let ipc = Ipc::new(&pipeline, "test", "skeltest_").unwrap();
    let mut output = Output::<Frames>::open_slice(&ipc, StageId::Source, 64 * 64).unwrap();
    let input = Input::<Frames>::open(&ipc).unwrap();
    let mut stats = StageStats::new(StageId::Distmap, 0);
    let (mut in_loans, mut elsewhere) = (0u64, 0u64);
    let mut step = |i: u64, count: bool| {
        let a0 = allocations();
        let mut s = output.loan_slice(64 * 64).unwrap();
        let a1 = allocations();
        s.payload_mut().fill(i as u8);
        let head = Head {
            seq: i,
            ..Head::default()
        };
        let sent = output.send(s, head, now_ns()).unwrap();
        stats.sent(&sent);
        assert_ne!(wait(&[&input.listener], Duration::from_secs(5)), 0);
        input.drain();
        let r = input.newest(&mut stats).unwrap().unwrap();
        assert_eq!(r.head().seq, i);
        assert_eq!(r.head().index, i);
        assert_eq!(r.sample.payload()[7], i as u8);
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
    assert_eq!(stats.dropped(), 0, "no frame skipped");
    assert_eq!(
        elsewhere, 0,
        "allocations outside the loans in 200 round trips"
    );
    assert_eq!(in_loans, 200, "iceoryx2's allocations in 200 loans");
    drop((output, input, ipc));
    // The test's prefix leaves nothing behind.
    skelstream_runtime::ipc::remove_counter_if_unused("skeltest_", None).unwrap();
}
