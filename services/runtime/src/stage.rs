//! The process loop every stage shares: its arguments, its node, waiting
//! for input without polling, the stop signals, and the metrics it
//! publishes.
//!
//! Waiting is poll(2) on the file descriptors of iceoryx2 listeners:
//! event-driven like a WaitSet, but it allocates nothing per wake-up
//! (iceoryx2 0.10's WaitSet collects the triggered descriptors in a fresh
//! Vec each time), and it sees SIGINT/SIGTERM as EINTR.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::FileDescriptorBased;
use skelstream_protocol::{StageId, StageMetrics, Topic};

use crate::config::{ConfigError, PipelineConfig};
use crate::ipc::{Ipc, IpcError, Sv, notify};
use crate::ledger::{self, LedgerMap};
use crate::metrics::StageStats;
use crate::port::{Channel, Companion, Input, Output, SampleOf, Taken};
use crate::process::{now_ns, pin_to_cpu, terminate_with_parent};

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_stop_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// Makes SIGINT and SIGTERM set the stop flag (without SA_RESTART, so a
/// blocked poll, sleep or read returns EINTR and the loop sees the flag).
pub fn install_stop_handlers() {
    // SAFETY: the handler only stores to an atomic, which is
    // async-signal-safe; the sigaction struct is fully initialised.
    unsafe {
        let mut sa: libc::sigaction = std::mem::zeroed();
        sa.sa_sigaction = on_stop_signal as *const () as usize;
        libc::sigemptyset(&mut sa.sa_mask);
        sa.sa_flags = 0;
        libc::sigaction(libc::SIGINT, &sa, std::ptr::null_mut());
        libc::sigaction(libc::SIGTERM, &sa, std::ptr::null_mut());
    }
}

pub fn stop_requested() -> bool {
    STOP.load(Ordering::SeqCst)
}

/// Requests a stop from inside the process (as a signal would).
pub fn request_stop() {
    STOP.store(true, Ordering::SeqCst);
}

/// Blocks until one of `listeners` has an event, the timeout passes, or a
/// signal arrives. Returns a bit per listener that is readable.
pub fn wait(listeners: &[&Listener<Sv>], timeout: Duration) -> u32 {
    const MAX: usize = 8;
    assert!(listeners.len() <= MAX, "at most {MAX} listeners");
    let mut fds = [libc::pollfd {
        fd: -1,
        events: 0,
        revents: 0,
    }; MAX];
    for (p, l) in fds.iter_mut().zip(listeners) {
        // SAFETY: the descriptor belongs to the listener, alive for the call.
        p.fd = unsafe { l.file_descriptor().native_handle() };
        p.events = libc::POLLIN;
    }
    let ms = timeout.as_millis().min(i32::MAX as u128) as i32;
    // SAFETY: `fds` holds `listeners.len()` initialised entries.
    let n = unsafe { libc::poll(fds.as_mut_ptr(), listeners.len() as libc::nfds_t, ms) };
    if n <= 0 {
        return 0;
    }
    let mut ready = 0;
    for (i, p) in fds[..listeners.len()].iter().enumerate() {
        if p.revents != 0 {
            ready |= 1 << i;
        }
    }
    ready
}

impl Stage {
    /// Sleeps until `deadline_ns`, publishing metrics (heartbeats) on the
    /// way; false if a stop was requested.
    pub fn sleep_until(&mut self, deadline_ns: u64) -> bool {
        loop {
            let next = deadline_ns.min(now_ns() + self.interval_ns);
            if !sleep_until(next) {
                return false;
            }
            if next >= deadline_ns {
                return true;
            }
            self.tick();
        }
    }
}

/// Sleeps until `deadline_ns` of CLOCK_MONOTONIC, or until a stop signal.
/// Returns false if a stop was requested.
pub fn sleep_until(deadline_ns: u64) -> bool {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        if stop_requested() {
            return false;
        }
        // SAFETY: `ts` is valid; the remaining-time pointer may be null
        // with TIMER_ABSTIME.
        let r = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if r != libc::EINTR {
            return !stop_requested();
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error("usage: {0} --config FILE [--restarts N] [--parent PID] [--ledgers DIR]")]
    Usage(String),
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("the launcher (pid {0}) is gone")]
    Orphan(u32),
    #[error("cannot run at launcher.scheduling = \"{policy}\", priority {priority}: {why}")]
    Realtime {
        policy: &'static str,
        priority: i32,
        why: String,
    },
    #[error("cannot lock the stage's memory (launcher.lock_memory): {0}")]
    LockMemory(String),
    #[error("ledger {path}: {why}")]
    Ledger { path: String, why: String },
}

/// The `main` of a stage process: starts the stage (exit code 2 on a bad
/// command line or config), runs it, publishes its last metrics, and maps
/// an error to one line on stderr and exit code 1.
pub fn main<E: std::fmt::Display>(
    stage: StageId,
    run: impl FnOnce(&mut Stage) -> Result<(), E>,
) -> std::process::ExitCode {
    crate::logging::init(&format!("skelstream-{}", stage.name()));
    let mut s = match Stage::start(stage) {
        Ok(s) => s,
        Err(e) => {
            tracing::error!("{e}");
            return std::process::ExitCode::from(2);
        }
    };
    let result = run(&mut s);
    s.publish_metrics();
    s.leave();
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            std::process::ExitCode::from(1)
        }
    }
}

/// Puts the calling (working) thread of a stage at its real-time policy
/// and priority when the config asks for one, after bounding its CPU
/// time without blocking (`launcher.realtime_limit_ms`): a stage that
/// spins is stopped by the kernel and restarted by the launcher. The
/// launcher has checked that the policy may be had; a refusal here is an
/// error if it is required, else one line and normal priority.
fn set_realtime(stage: StageId, config: &PipelineConfig) -> Result<(), StartError> {
    use crate::config::Scheduling;
    let l = &config.launcher;
    let Some(priority) = config.priority_of(stage) else {
        return Ok(());
    };
    if l.scheduling == Scheduling::Normal {
        return Ok(());
    }
    let fail = |e: std::io::Error| StartError::Realtime {
        policy: l.scheduling.name(),
        priority,
        why: format!("{e}; {}", crate::process::realtime_limits()),
    };
    let r = crate::process::limit_realtime(l.realtime_limit_ms)
        .and_then(|()| crate::process::set_scheduling(l.scheduling, priority));
    match r {
        Ok(()) => Ok(()),
        Err(e) if l.require_realtime => Err(fail(e)),
        Err(e) => {
            tracing::warn!("{} (running at normal priority)", fail(e));
            Ok(())
        }
    }
}

/// Locks the stage's memory, current and future, when the config asks
/// (before its ports are opened: their mappings are locked as they come).
/// The launcher has checked that it may be had; a refusal here is an
/// error if real time is required, else one line and unlocked memory.
fn lock_memory(config: &PipelineConfig) -> Result<(), StartError> {
    if !config.launcher.lock_memory {
        return Ok(());
    }
    match crate::process::lock_memory() {
        Ok(()) => Ok(()),
        Err(e) => {
            let why = format!("{e}; {}", crate::process::memlock_limit());
            if config.launcher.require_realtime {
                return Err(StartError::LockMemory(why));
            }
            tracing::warn!("cannot lock memory: {why} (running unlocked)");
            Ok(())
        }
    }
}

/// Faults in every page of the process's shared memory and 256 KiB of
/// the calling thread's stack.
fn prefault() {
    if let Err(e) = crate::process::prefault_shared_memory() {
        tracing::warn!("cannot prefault shared memory: {e}");
    }
    crate::process::prefault_stack(256 * 1024);
}

/// The stage's counters on its ledger in `dir` (and its upstream's), or
/// on a private one without a launcher.
pub fn open_stats(
    stage: StageId,
    restarts: u32,
    dir: Option<&std::path::Path>,
) -> Result<StageStats, StartError> {
    let Some(dir) = dir else {
        return Ok(StageStats::new(stage, restarts));
    };
    let open = |s: StageId| {
        let p = ledger::path(dir, s);
        LedgerMap::open(&p).map_err(|e| StartError::Ledger {
            path: p.display().to_string(),
            why: e.to_string(),
        })
    };
    let upstream = stage.upstream().map(open).transpose()?;
    Ok(StageStats::with_ledger(
        stage,
        restarts,
        open(stage)?,
        upstream,
    ))
}

/// A running stage: its config, node, counters and metrics port.
pub struct Stage {
    pub config: PipelineConfig,
    pub ipc: Ipc,
    pub stats: StageStats,
    metrics: Publisher<Sv, StageMetrics, ()>,
    metrics_notifier: Notifier<Sv>,
    interval_ns: u64,
    last_metrics_ns: u64,
    errors_logged: u64,
}

impl Stage {
    /// Parses `--config FILE [--restarts N] [--parent PID]`, validates the
    /// config, pins the process to the stage's CPU, installs the stop
    /// handlers and opens the node and the metrics topic.
    pub fn start(stage: StageId) -> Result<Stage, StartError> {
        let name = stage.name();
        let usage = || StartError::Usage(format!("skelstream-{name}"));
        let mut args = std::env::args().skip(1);
        let (mut path, mut restarts, mut parent, mut ledgers) = (None, 0u32, None, None);
        while let Some(a) = args.next() {
            let mut value = || args.next().ok_or_else(usage);
            match a.as_str() {
                "--config" => path = Some(value()?),
                "--restarts" => restarts = value()?.parse().map_err(|_| usage())?,
                "--parent" => parent = Some(value()?.parse::<u32>().map_err(|_| usage())?),
                "--ledgers" => ledgers = Some(std::path::PathBuf::from(value()?)),
                _ => return Err(usage()),
            }
        }
        let path = path.ok_or_else(usage)?;
        if let Some(p) = parent
            && !terminate_with_parent(p)
        {
            return Err(StartError::Orphan(p));
        }
        let mut config = PipelineConfig::read(&path)?;
        config.validate()?;
        install_stop_handlers();
        if let Some(cpu) = config.cpu_of(stage)
            && let Err(e) = pin_to_cpu(cpu)
        {
            tracing::warn!("cannot pin to CPU {cpu}: {e} (running unpinned)");
        }
        set_realtime(stage, &config)?;
        lock_memory(&config)?;
        let mut ipc = Ipc::new(&config.pipeline.name, name, &config.pipeline.ipc_prefix)?;
        ipc.consumers = config.pipeline.consumers as usize;
        let metrics = ipc.publisher(&ipc.metrics()?)?;
        let metrics_notifier = ipc.notifier(Topic::Metrics)?;
        let mut stats = open_stats(stage, restarts, ledgers.as_deref())?;
        stats.budget_ns = config.budget_us(stage) * 1000;
        Ok(Stage {
            interval_ns: config.metrics.interval_ms * 1_000_000,
            config,
            stats,
            metrics,
            metrics_notifier,
            ipc,
            last_metrics_ns: 0,
            errors_logged: 0,
        })
    }

    pub fn name(&self) -> &'static str {
        self.stats.stage.name()
    }

    /// Ends the stage's node. The last node out of a private prefix
    /// removes iceoryx2's node counter; a stage may be that node when its
    /// launcher was killed (SIGKILL: the stages follow it and the launcher
    /// cleans nothing up). Each stage checks after its own node is gone,
    /// so of stages that go at one moment the last one sees no other.
    /// The dead launcher's node goes first.
    fn leave(self) {
        let prefix = self.config.pipeline.ipc_prefix.clone();
        self.ipc.node.try_cleanup_dead_nodes();
        drop(self);
        if prefix != crate::ipc::DEFAULT_PREFIX {
            let _ = crate::ipc::remove_counter_if_unused(&prefix, None);
        }
    }

    /// Publishes the metrics now.
    pub fn publish_metrics(&mut self) {
        if let Ok(sample) = self.metrics.loan_uninit() {
            let mut m = StageMetrics::default();
            self.stats.snapshot(&mut m);
            if sample.write_payload(m).send().is_ok() {
                notify(&self.metrics_notifier);
            }
        }
        self.last_metrics_ns = now_ns();
    }

    /// How long until `tick` has something to publish: the rest of the
    /// interval when the metrics changed, else the rest of the heartbeat
    /// period. An idle stage so wakes once per heartbeat, not per interval.
    pub fn until_metrics_due(&self) -> Duration {
        let period = if self.stats.dirty {
            self.interval_ns
        } else {
            self.config.heartbeat_ns()
        };
        let due = self.last_metrics_ns + period;
        // At least 1 ms: a timeout of 0 would spin until `tick` publishes.
        Duration::from_nanos(due.saturating_sub(now_ns()).max(1_000_000))
    }

    /// Publishes the metrics if they changed and the interval has passed,
    /// or as a heartbeat (`PipelineConfig::heartbeat_ns`) when idle.
    pub fn tick(&mut self) {
        let now = now_ns();
        if (self.stats.dirty && now >= self.last_metrics_ns + self.interval_ns)
            || now >= self.last_metrics_ns + self.config.heartbeat_ns()
        {
            self.publish_metrics();
        }
    }

    /// Counts an input refused and logs it: every one of the first ten,
    /// then one in a thousand (with the count).
    pub fn refuse(&mut self, why: std::fmt::Arguments) {
        self.stats.error();
        self.errors_logged += 1;
        if self.errors_logged <= 10 || self.errors_logged.is_multiple_of(1000) {
            tracing::warn!(refused = self.stats.errors(), "input refused: {why}");
        }
    }

    /// The newest sample of `input` (see [`Input::newest`]); a receive
    /// error is counted and logged as a refused input.
    ///
    /// The first sample of a new upstream publisher (the first frame, or
    /// one after the upstream restarted) comes from shared memory mapped
    /// as it was received: it is prefaulted then, and the faults of the
    /// mapping and the prefault are not counted as the hot path's (one
    /// `getrusage` per call tells them apart: with `lock_memory`, mapping
    /// the segment populates it, and that counts as ~300 faults).
    pub fn newest<C: Channel>(&mut self, input: &Input<C>) -> Option<Taken<C>> {
        let before = self.stats.faults_now();
        let taken = input.newest(&mut self.stats);
        if input.take_new_origin() && self.config.launcher.prefault {
            self.stats.uncounted_since(before, prefault);
        }
        match taken {
            Ok(t) => t,
            Err(e) => {
                self.refuse(format_args!("{e}"));
                None
            }
        }
    }

    /// The message of `head`'s frame from a [`Companion`] (see
    /// [`Companion::paired`]), its shared memory prefaulted as for
    /// [`Stage::newest`] when it comes from a new publisher; a receive
    /// error is logged and taken as no message.
    pub fn paired<C: Channel>(
        &mut self,
        companion: &mut Companion<C>,
        head: &skelstream_protocol::Head,
    ) -> Option<SampleOf<C>> {
        let before = self.stats.faults_now();
        let paired = companion.paired(head);
        if companion.take_new_origin() && self.config.launcher.prefault {
            self.stats.uncounted_since(before, prefault);
        }
        paired
            .inspect_err(|e| tracing::warn!("frame {}: {e}", head.seq))
            .ok()
            .flatten()
    }

    /// Makes `output` this stage's: its `index` goes on from the
    /// ledger's count, and its id is recorded for the next stage.
    pub fn adopt<C: Channel>(&mut self, output: &mut Output<C>) {
        output.continue_from(self.stats.published());
        self.stats.set_publisher(output.id());
    }

    /// Makes the stage ready for frames, once its ports are open and its
    /// scratch buffers sized: faults in every page of its shared memory
    /// and 256 KiB of its stack (so the first frames do not fault; unless
    /// `launcher.prefault = false`), starts counting its working thread's
    /// page faults (the report's `page_faults`), and publishes the first
    /// snapshot, which says the ports are up (the launcher starts the
    /// source only when every worker has said so). Call it on the working
    /// thread.
    pub fn ready(&mut self) {
        if self.config.launcher.prefault {
            prefault();
        }
        tracing::info!(
            pipeline = %self.config.pipeline.name,
            restarts = self.stats.restarts,
            "ready"
        );
        self.stats.count_faults_from_here();
        self.publish_metrics();
    }

    /// The worker loop: waits on `input` and calls `on_input` at each
    /// wake-up (after draining the listener) until a stop signal; metrics
    /// go out while it runs and once more at the end, after what is left
    /// in the input's buffer is counted as pending.
    pub fn serve<C: Channel>(&mut self, input: &Input<C>, mut on_input: impl FnMut(&mut Stage)) {
        self.ready();
        while !stop_requested() {
            if wait(&[&input.listener], self.until_metrics_due()) != 0 {
                input.drain();
                on_input(self);
            }
            self.tick();
        }
        input.release_pending(&mut self.stats);
        self.publish_metrics();
    }
}
