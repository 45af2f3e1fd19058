//! Typed ports: what every publisher and subscriber of a stage topic does,
//! written once.
//!
//! - An [`Output`] loans a sample (initialised in place, see [`crate::ipc`]),
//!   and [`Output::send`] writes the message's [`Head`]: the frame's `seq`
//!   and trace from the input, this publisher's `index`, the stage's
//!   received/published stamps; then it sends, notifies the listeners and
//!   counts. The source, the three workers, the client's injector and the
//!   bridge's remote frames all publish through it.
//! - An [`Input`] waits on its topic's listener, drains it, and takes the
//!   newest sample ([`Input::newest`], latest frame wins) or the next one
//!   ([`Input::next`], for consumers of every message); each taken
//!   sample's publisher index goes to [`StageStats::input`], which counts
//!   the gaps of each publisher as drops.
//!
//! A [`Channel`] names a topic's payload and header types and where its
//! `Head` lives (the user header of frames and distance maps, the payload
//! of skeletons and poses).

use std::fmt::Debug;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use skelstream_protocol::{DistHeader, FrameHeader, Head, Pose, Skeleton, StageId, Topic, Trace};

use crate::ipc::{Ipc, IpcError, Sv, drain, notify};
use crate::metrics::StageStats;
use crate::process::now_ns;

/// A received sample of a channel.
pub type SampleOf<C> = Sample<Sv, <C as Channel>::Payload, <C as Channel>::Header>;

/// A topic's message types, and where its [`Head`] is.
pub trait Channel: 'static {
    type Payload: ?Sized + Debug + IceoryxSend;
    type Header: Debug + ZeroCopySend;
    const TOPIC: Topic;
    fn service(ipc: &Ipc) -> Result<PortFactory<Sv, Self::Payload, Self::Header>, IpcError>;
    fn head(sample: &Sample<Sv, Self::Payload, Self::Header>) -> &Head;
    fn head_mut(sample: &mut SampleMut<Sv, Self::Payload, Self::Header>) -> &mut Head;
    /// One receive (iceoryx2's is defined apart for slices and values).
    #[allow(clippy::type_complexity)]
    fn receive(
        subscriber: &Subscriber<Sv, Self::Payload, Self::Header>,
    ) -> Result<Option<Sample<Sv, Self::Payload, Self::Header>>, String>;
}

/// The same `receive` for each channel.
macro_rules! receive {
    () => {
        fn receive(
            subscriber: &Subscriber<Sv, Self::Payload, Self::Header>,
        ) -> Result<Option<Sample<Sv, Self::Payload, Self::Header>>, String> {
            subscriber.receive().map_err(|e| format!("{e:?}"))
        }
    };
}

/// `<pipeline>/frames`: silhouettes (`[u8]`, header [`FrameHeader`]).
pub struct Frames;
/// `<pipeline>/camera`: the gray frames of the silhouettes (`[u8]`,
/// header [`FrameHeader`], format `GRAY8`).
pub struct Camera;
/// `<pipeline>/distmap`: distance maps (`[f32]`, header [`DistHeader`]).
pub struct Distmaps;
/// `<pipeline>/skeleton`: skeleton graphs.
pub struct Skeletons;
/// `<pipeline>/pose`: poses.
pub struct Poses;

impl Channel for Frames {
    type Payload = [u8];
    type Header = FrameHeader;
    const TOPIC: Topic = Topic::Frames;
    fn service(ipc: &Ipc) -> Result<PortFactory<Sv, [u8], FrameHeader>, IpcError> {
        ipc.frames()
    }
    fn head(s: &Sample<Sv, [u8], FrameHeader>) -> &Head {
        &s.user_header().head
    }
    fn head_mut(s: &mut SampleMut<Sv, [u8], FrameHeader>) -> &mut Head {
        &mut s.user_header_mut().head
    }
    receive!();
}

impl Channel for Camera {
    type Payload = [u8];
    type Header = FrameHeader;
    const TOPIC: Topic = Topic::Camera;
    fn service(ipc: &Ipc) -> Result<PortFactory<Sv, [u8], FrameHeader>, IpcError> {
        ipc.camera()
    }
    fn head(s: &Sample<Sv, [u8], FrameHeader>) -> &Head {
        &s.user_header().head
    }
    fn head_mut(s: &mut SampleMut<Sv, [u8], FrameHeader>) -> &mut Head {
        &mut s.user_header_mut().head
    }
    receive!();
}

impl Channel for Distmaps {
    type Payload = [f32];
    type Header = DistHeader;
    const TOPIC: Topic = Topic::Distmap;
    fn service(ipc: &Ipc) -> Result<PortFactory<Sv, [f32], DistHeader>, IpcError> {
        ipc.distmap()
    }
    fn head(s: &Sample<Sv, [f32], DistHeader>) -> &Head {
        &s.user_header().head
    }
    fn head_mut(s: &mut SampleMut<Sv, [f32], DistHeader>) -> &mut Head {
        &mut s.user_header_mut().head
    }
    receive!();
}

impl Channel for Skeletons {
    type Payload = Skeleton;
    type Header = ();
    const TOPIC: Topic = Topic::Skeleton;
    fn service(ipc: &Ipc) -> Result<PortFactory<Sv, Skeleton, ()>, IpcError> {
        ipc.skeleton()
    }
    fn head(s: &Sample<Sv, Skeleton, ()>) -> &Head {
        &s.payload().head
    }
    fn head_mut(s: &mut SampleMut<Sv, Skeleton, ()>) -> &mut Head {
        &mut s.payload_mut().head
    }
    receive!();
}

impl Channel for Poses {
    type Payload = Pose;
    type Header = ();
    const TOPIC: Topic = Topic::Pose;
    fn service(ipc: &Ipc) -> Result<PortFactory<Sv, Pose, ()>, IpcError> {
        ipc.pose()
    }
    fn head(s: &Sample<Sv, Pose, ()>) -> &Head {
        &s.payload().head
    }
    fn head_mut(s: &mut SampleMut<Sv, Pose, ()>) -> &mut Head {
        &mut s.payload_mut().head
    }
    receive!();
}

/// A message sent: its trace (with this stage's stamp) and when the stage
/// took its input and published it (ns of CLOCK_MONOTONIC).
#[derive(Clone, Copy, Debug)]
pub struct Sent {
    pub trace: Trace,
    pub received_ns: u64,
    pub published_ns: u64,
}

impl StageStats {
    /// Records a message sent through an [`Output`].
    pub fn sent(&mut self, s: &Sent) {
        self.published_output(&s.trace, s.received_ns, s.published_ns);
    }
}

#[derive(Debug, thiserror::Error)]
pub enum PortError {
    #[error("loan a {topic} sample: {why}")]
    Loan { topic: &'static str, why: String },
    #[error("send a {topic} sample: {why}")]
    Send { topic: &'static str, why: String },
    #[error("receive from {topic}: {why}")]
    Receive { topic: &'static str, why: String },
}

/// The publishing side of a topic, for the process `stage` (whose stamp
/// in the trace it fills).
pub struct Output<C: Channel> {
    publisher: Publisher<Sv, C::Payload, C::Header>,
    notifier: Notifier<Sv>,
    stage: StageId,
    sent: u64,
}

impl<C: Channel> Output<C> {
    fn new(
        publisher: Publisher<Sv, C::Payload, C::Header>,
        ipc: &Ipc,
        stage: StageId,
    ) -> Result<Self, IpcError> {
        Ok(Output {
            publisher,
            notifier: ipc.notifier(C::TOPIC)?,
            stage,
            sent: 0,
        })
    }

    /// Messages sent so far (the next one's `index`).
    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// Goes on from `sent` messages (a restarted stage's count, from its
    /// ledger): the `index` carries on without a repeat.
    pub fn continue_from(&mut self, sent: u64) {
        self.sent = sent;
    }

    /// iceoryx2's unique id of this port (the `origin` of its samples).
    pub fn id(&self) -> u128 {
        self.publisher.id().value()
    }

    /// Sends `sample` with `head` (its `seq` and trace; `index` and this
    /// stage's stamp are written here), notifies, and counts it.
    /// `received_ns`: when the stage took the input (or began the frame).
    pub fn send(
        &mut self,
        mut sample: SampleMut<Sv, C::Payload, C::Header>,
        mut head: Head,
        received_ns: u64,
    ) -> Result<Sent, PortError> {
        head.index = self.sent;
        let stamp = &mut head.trace.stages[self.stage.index()];
        stamp.received_ns = received_ns;
        let published_ns = now_ns();
        stamp.published_ns = published_ns;
        *C::head_mut(&mut sample) = head;
        sample.send().map_err(|e| PortError::Send {
            topic: C::TOPIC.name(),
            why: format!("{e:?}"),
        })?;
        notify(&self.notifier);
        self.sent += 1;
        Ok(Sent {
            trace: head.trace,
            received_ns,
            published_ns,
        })
    }
}

impl<C: Channel> Output<C> {
    /// [`Output::send`] for a stage: the output is counted in the stage's
    /// ledger before it is sent (taken back if the send fails), and its
    /// latencies recorded after.
    pub fn send_counted(
        &mut self,
        sample: SampleMut<Sv, C::Payload, C::Header>,
        head: Head,
        received_ns: u64,
        stats: &mut StageStats,
    ) -> Result<(), PortError> {
        let mut head = head;
        (head.origin, head.origin_index) = stats.count_output();
        match self.send(sample, head, received_ns) {
            Ok(s) => {
                stats.record_output(&s.trace, s.received_ns, s.published_ns);
                Ok(())
            }
            Err(e) => {
                stats.uncount_output();
                Err(e)
            }
        }
    }
}

impl<T, C> Output<C>
where
    T: Debug + ZeroCopySend + 'static,
    C: Channel<Payload = [T]>,
    C::Header: Default,
{
    /// A publisher of slices of up to `max_len` elements: one sample loaned
    /// at a time, the segment sized for the largest, never grown.
    pub fn open_slice(ipc: &Ipc, stage: StageId, max_len: usize) -> Result<Self, IpcError> {
        let publisher = C::service(ipc)?
            .publisher_builder()
            .initial_max_slice_len(max_len)
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .create()
            .map_err(|e| IpcError {
                what: format!("{} publisher", C::TOPIC.name()),
                why: format!("{e:?}"),
            })?;
        Self::new(publisher, ipc, stage)
    }

    /// Loans a sample of `len` elements, to be written in place. Its
    /// contents are whatever the segment held (see [`crate::ipc`]): the
    /// caller writes every element it publishes.
    pub fn loan_slice(&self, len: usize) -> Result<SampleMut<Sv, [T], C::Header>, PortError> {
        let sample = self
            .publisher
            .loan_slice_uninit(len)
            .map_err(|e| PortError::Loan {
                topic: C::TOPIC.name(),
                why: format!("{e:?}"),
            })?;
        // SAFETY: shared memory is always initialised and every payload
        // type of the protocol is plain numbers, any bit pattern valid
        // (see crate::ipc).
        Ok(unsafe { sample.assume_init() })
    }
}

impl<C> Output<C>
where
    C: Channel<Header = ()>,
    C::Payload: Sized + ZeroCopySend,
{
    /// A publisher of fixed-size messages, one loaned at a time.
    pub fn open(ipc: &Ipc, stage: StageId) -> Result<Self, IpcError> {
        let publisher = ipc.publisher(&C::service(ipc)?)?;
        Self::new(publisher, ipc, stage)
    }

    /// Loans a message, to be written in place (see [`Output::loan_slice`]).
    pub fn loan(&self) -> Result<SampleMut<Sv, C::Payload, ()>, PortError> {
        let sample = self.publisher.loan_uninit().map_err(|e| PortError::Loan {
            topic: C::TOPIC.name(),
            why: format!("{e:?}"),
        })?;
        // SAFETY: as in `loan_slice`.
        Ok(unsafe { sample.assume_init() })
    }
}

/// A sample taken from an [`Input`], with when it was taken.
pub struct Taken<C: Channel> {
    pub sample: Sample<Sv, C::Payload, C::Header>,
    pub received_ns: u64,
}

impl<C: Channel> Taken<C> {
    pub fn head(&self) -> &Head {
        C::head(&self.sample)
    }
}

/// The subscribing side of a topic, and its listener.
pub struct Input<C: Channel> {
    subscriber: Subscriber<Sv, C::Payload, C::Header>,
    pub listener: Listener<Sv>,
    /// The publisher of the last sample taken, and whether it was one not
    /// seen just before: its shared memory was mapped just now.
    origin: std::cell::Cell<u128>,
    new_origin: std::cell::Cell<bool>,
}

impl<C: Channel> Input<C> {
    pub fn open(ipc: &Ipc) -> Result<Self, IpcError> {
        let subscriber = C::service(ipc)?
            .subscriber_builder()
            .create()
            .map_err(|e| IpcError {
                what: format!("{} subscriber", C::TOPIC.name()),
                why: format!("{e:?}"),
            })?;
        Ok(Input {
            subscriber,
            listener: ipc.listener(C::TOPIC)?,
            origin: std::cell::Cell::new(0),
            new_origin: std::cell::Cell::new(false),
        })
    }

    /// Empties the listener, so that a wait does not wake again at once.
    pub fn drain(&self) {
        drain(&self.listener);
    }

    /// Releases what is left in the buffer at a stop, counting the
    /// upstream's as pending (in flight).
    pub fn release_pending(&self, stats: &mut StageStats) {
        while let Ok(Some(s)) = self.receive() {
            stats.pending(s.origin().value(), C::head(&s));
        }
    }

    fn receive(&self) -> Result<Option<SampleOf<C>>, PortError> {
        C::receive(&self.subscriber).map_err(|why| PortError::Receive {
            topic: C::TOPIC.name(),
            why,
        })
    }

    /// The newest sample held (older ones are released: latest frame
    /// wins; each skipped one shows in `stats` as a gap of its
    /// publisher's index), or None; a message seen before (see
    /// [`StageStats::input`]) is released untaken.
    pub fn newest(&self, stats: &mut StageStats) -> Result<Option<Taken<C>>, PortError> {
        let mut newest = None;
        while let Some(s) = self.receive()? {
            newest = Some(s);
        }
        Ok(newest.and_then(|s| self.taken(s, stats)))
    }

    /// The oldest sample held not seen before, or None (for consumers of
    /// every message).
    pub fn next(&self, stats: &mut StageStats) -> Result<Option<Taken<C>>, PortError> {
        while let Some(s) = self.receive()? {
            if let Some(t) = self.taken(s, stats) {
                return Ok(Some(t));
            }
        }
        Ok(None)
    }

    /// Whether a sample taken since the last call came from a publisher
    /// other than the one before it (so from shared memory the subscriber
    /// mapped when it connected, after the stage was ready).
    pub fn take_new_origin(&self) -> bool {
        self.new_origin.replace(false)
    }

    fn taken(&self, sample: SampleOf<C>, stats: &mut StageStats) -> Option<Taken<C>> {
        let received_ns = now_ns();
        let origin = sample.origin().value();
        if self.origin.replace(origin) != origin {
            self.new_origin.set(true);
        }
        stats.input(origin, C::head(&sample)).then_some(Taken {
            sample,
            received_ns,
        })
    }
}

/// A second subscription beside a stage's input, to the messages of the
/// same frames on an earlier topic (the tracker's distance maps beside its
/// skeletons): no listener (the stage wakes on its input), nothing counted
/// in the ledger as frames, and each message paired with the input's
/// frame by its `seq` and capture time. Its buffer holds
/// [`COMPANION_BUFFER`] messages, so that the frame's message is still
/// there when the input of that frame arrives, after the stage between
/// them took its time.
pub struct Companion<C: Channel> {
    subscriber: Subscriber<Sv, C::Payload, C::Header>,
    /// A message of a later frame, received while looking for an earlier
    /// one: kept for its own frame.
    ahead: Option<SampleOf<C>>,
    /// The publisher of the last message received, and whether one came
    /// from a publisher not seen just before (its shared memory mapped
    /// just now): see [`Input::take_new_origin`].
    origin: u128,
    new_origin: bool,
}

/// Messages a [`Companion`] holds (the distance-map service's buffer).
pub const COMPANION_BUFFER: usize = 2;

impl<C: Channel> Companion<C> {
    pub fn open(ipc: &Ipc) -> Result<Self, IpcError> {
        let subscriber = C::service(ipc)?
            .subscriber_builder()
            .buffer_size(COMPANION_BUFFER)
            .create()
            .map_err(|e| IpcError {
                what: format!("{} companion subscriber", C::TOPIC.name()),
                why: format!("{e:?}"),
            })?;
        Ok(Companion {
            subscriber,
            ahead: None,
            origin: 0,
            new_origin: false,
        })
    }

    /// The message of the frame of `head` (the same `seq` and capture
    /// time), if it is still held; the older ones are released, and a
    /// later one is kept for its frame. `None`: it was overwritten in the
    /// buffer (the topic ran more than [`COMPANION_BUFFER`] frames ahead)
    /// or never published.
    pub fn paired(&mut self, head: &Head) -> Result<Option<SampleOf<C>>, PortError> {
        loop {
            let sample = match self.ahead.take() {
                Some(s) => s,
                None => match C::receive(&self.subscriber) {
                    Ok(Some(s)) => {
                        let origin = s.origin().value();
                        if std::mem::replace(&mut self.origin, origin) != origin {
                            self.new_origin = true;
                        }
                        s
                    }
                    Ok(None) => return Ok(None),
                    Err(why) => {
                        return Err(PortError::Receive {
                            topic: C::TOPIC.name(),
                            why,
                        });
                    }
                },
            };
            let h = C::head(&sample);
            if h.seq == head.seq && h.trace.capture_ns == head.trace.capture_ns {
                return Ok(Some(sample));
            }
            if h.seq > head.seq && h.origin == head.origin {
                self.ahead = Some(sample);
                return Ok(None);
            }
        }
    }

    /// Whether a message received since the last call came from a
    /// publisher other than the one before it.
    pub fn take_new_origin(&mut self) -> bool {
        std::mem::replace(&mut self.new_origin, false)
    }
}
