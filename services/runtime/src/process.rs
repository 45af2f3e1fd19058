//! The operating-system side of a stage: clocks, CPU pinning, the parent
//! death signal, and a counting allocator that proves the steady state
//! allocates nothing.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

fn clock(id: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid out-pointer; both clocks exist on Linux.
    unsafe { libc::clock_gettime(id, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Nanoseconds of CLOCK_MONOTONIC: the clock of every latency trace, the
/// same in every process of the host.
pub fn now_ns() -> u64 {
    clock(libc::CLOCK_MONOTONIC)
}

/// CPU time consumed by this process, ns.
pub fn cpu_ns() -> u64 {
    clock(libc::CLOCK_PROCESS_CPUTIME_ID)
}

/// CPUs this process may run on, read once, at the first call: a stage
/// reads it (validating its config) before it pins itself to one CPU,
/// after which the thread's own count would be 1.
pub fn cpu_count() -> usize {
    static COUNT: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *COUNT.get_or_init(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

/// Pins the calling process to one CPU.
pub fn pin_to_cpu(cpu: usize) -> std::io::Result<()> {
    // SAFETY: a zeroed cpu_set_t is an empty set; CPU_SET stays in bounds
    // for cpu < CPU_SETSIZE, checked first.
    unsafe {
        if cpu >= libc::CPU_SETSIZE as usize {
            return Err(std::io::Error::from_raw_os_error(libc::EINVAL));
        }
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// Sets the calling thread's scheduling policy (`sched_setscheduler` on
/// thread 0: only this thread, and the threads it starts after).
pub fn set_scheduling(policy: crate::config::Scheduling, priority: i32) -> std::io::Result<()> {
    use crate::config::Scheduling;
    let (policy, priority) = match policy {
        Scheduling::Normal => (libc::SCHED_OTHER, 0),
        Scheduling::Fifo => (libc::SCHED_FIFO, priority),
        Scheduling::Rr => (libc::SCHED_RR, priority),
    };
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: a valid sched_param; pid 0 is the calling thread.
    if unsafe { libc::sched_setscheduler(0, policy, &param) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// Puts the calling thread at idle priority (`SCHED_IDLE`): it runs only
/// when its CPU has nothing else to run, so that a background search never
/// delays a stage, real-time or not.
pub fn set_idle_priority() -> std::io::Result<()> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: a valid sched_param; pid 0 is the calling thread.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// The soft limit of `resource` (`getrlimit`).
fn soft_limit(resource: libc::__rlimit_resource_t) -> libc::rlim_t {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes the struct it is given.
    unsafe { libc::getrlimit(resource, &mut r) };
    r.rlim_cur
}

fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc::geteuid() == 0 }
}

/// Why a real-time policy may be refused here: the soft RLIMIT_RTPRIO
/// (and whether the process is root), in words for a one-line message.
pub fn realtime_limits() -> String {
    let r = soft_limit(libc::RLIMIT_RTPRIO);
    let root = is_root();
    format!(
        "RLIMIT_RTPRIO is {} (`ulimit -r`){}",
        r,
        if root {
            ""
        } else {
            ", not root; raise the limit, or grant CAP_SYS_NICE"
        }
    )
}

/// Bounds the CPU time a real-time thread of this process may use without
/// blocking: SIGXCPU after `ms`, SIGKILL 100 ms later (RLIMIT_RTTIME).
pub fn limit_realtime(ms: u64) -> std::io::Result<()> {
    let soft = ms * 1000;
    let r = libc::rlimit {
        rlim_cur: soft,
        rlim_max: soft + 100_000,
    };
    // SAFETY: a valid rlimit.
    if unsafe { libc::setrlimit(libc::RLIMIT_RTTIME, &r) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// Asks the kernel to send SIGTERM to this process when its parent dies,
/// so that no stage outlives a killed launcher. Returns false if the parent
/// is already gone (the caller should exit).
pub fn terminate_with_parent(expected_parent: u32) -> bool {
    // SAFETY: prctl with PR_SET_PDEATHSIG and a signal number has no
    // memory effects.
    unsafe {
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
    }
    // The parent may have died before the prctl.
    std::os::unix::process::parent_id() == expected_parent
}

/// Sends a signal to a process.
pub fn signal(pid: u32, sig: i32) -> bool {
    // SAFETY: kill has no memory effects.
    unsafe { libc::kill(pid as libc::pid_t, sig) == 0 }
}

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    /// This thread's share of [`ALLOCATIONS`] (a const-initialised `Cell`:
    /// no lazy set-up, no destructor, so it can be used from inside the
    /// allocator).
    static THREAD_ALLOCATIONS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// Counts one allocation, for the process and for this thread.
fn count() {
    ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    let _ = THREAD_ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

/// A global allocator that counts allocations (and reallocations), for
/// the stages' steady-state check. Install it with
/// `#[global_allocator] static A: CountingAlloc = CountingAlloc;`.
pub struct CountingAlloc;

// SAFETY: delegates to the system allocator; the counter has no effect on
// the memory returned.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Allocations so far (0 forever unless [`CountingAlloc`] is installed).
pub fn allocations() -> u64 {
    ALLOCATIONS.load(Ordering::Relaxed)
}

/// Allocations so far by the calling thread: what a test of one thread's
/// work counts, without the test harness's own threads (which print
/// results and allocate while another test is counting).
pub fn thread_allocations() -> u64 {
    THREAD_ALLOCATIONS.try_with(|c| c.get()).unwrap_or(0)
}

/// Locks every page of the process in memory, those mapped now and those
/// mapped later (`mlockall(MCL_CURRENT | MCL_FUTURE)`): locking faults
/// them in, and no page of it is ever paged out. Needs `CAP_IPC_LOCK` or
/// an `RLIMIT_MEMLOCK` (`ulimit -l`) above the process's size.
pub fn lock_memory() -> std::io::Result<()> {
    // SAFETY: mlockall has no memory effects on the program's data.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// Whether [`lock_memory`] may lock a process of any size here: it has
/// `CAP_IPC_LOCK` (bit 14 of `CapEff`), or no RLIMIT_MEMLOCK.
pub fn may_lock_memory() -> bool {
    let cap = std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            let hex = s.lines().find_map(|l| l.strip_prefix("CapEff:"))?.trim();
            u64::from_str_radix(hex, 16).ok()
        })
        .is_some_and(|caps| caps & (1 << 14) != 0);
    cap || soft_limit(libc::RLIMIT_MEMLOCK) == libc::RLIM_INFINITY
}

/// The soft RLIMIT_MEMLOCK, in words for a one-line message.
pub fn memlock_limit() -> String {
    let r = soft_limit(libc::RLIMIT_MEMLOCK);
    let root = is_root();
    let limit = if r == libc::RLIM_INFINITY {
        "unlimited".to_string()
    } else {
        format!("{} KiB", r / 1024)
    };
    format!(
        "RLIMIT_MEMLOCK is {limit} (`ulimit -l`){}",
        if root {
            ""
        } else {
            ", not root; raise the limit, or grant CAP_IPC_LOCK"
        }
    )
}

/// Faults in every page of the process's shared-memory mappings (the
/// iceoryx2 samples of its publishers and of the publishers its
/// subscribers are connected to, in `/dev/shm`), so that the first
/// frames through them do not fault: `MADV_POPULATE_WRITE` where the
/// mapping is writable, `MADV_POPULATE_READ` where it is not (Linux
/// 5.14). Returns the bytes populated.
pub fn prefault_shared_memory() -> std::io::Result<usize> {
    let maps = std::fs::read_to_string("/proc/self/maps")?;
    let mut bytes = 0;
    for line in maps.lines() {
        // "start-end perms offset dev inode path"
        let mut f = line.split_whitespace();
        let (Some(range), Some(perms)) = (f.next(), f.next()) else {
            continue;
        };
        let Some(path) = f.nth(3) else { continue };
        if !path.starts_with("/dev/shm/") || !perms.starts_with('r') {
            continue;
        }
        let Some((a, b)) = range.split_once('-') else {
            continue;
        };
        let (Ok(a), Ok(b)) = (usize::from_str_radix(a, 16), usize::from_str_radix(b, 16)) else {
            continue;
        };
        let advice = if perms.as_bytes().get(1) == Some(&b'w') {
            libc::MADV_POPULATE_WRITE
        } else {
            libc::MADV_POPULATE_READ
        };
        // SAFETY: [a, b) is a mapping of this process (from its own maps);
        // populating changes no byte of it.
        if unsafe { libc::madvise(a as *mut libc::c_void, b - a, advice) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
        bytes += b - a;
    }
    Ok(bytes)
}

/// Touches `bytes` of the calling thread's stack below the current frame,
/// so that a deep call on the hot path finds its pages there.
#[inline(never)]
pub fn prefault_stack(bytes: usize) {
    const CHUNK: usize = 16 * 1024;
    fn touch(left: usize) {
        let mut buf = [0u8; CHUNK];
        // The write must happen: black_box keeps it.
        std::hint::black_box(&mut buf);
        if left > CHUNK {
            touch(left - CHUNK);
        }
        std::hint::black_box(&buf);
    }
    touch(bytes);
}

/// Page faults (minor and major) of the calling thread so far.
pub fn thread_faults() -> u64 {
    // SAFETY: a zeroed rusage is a valid out-parameter.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage writes the struct it is given.
    // RUSAGE_THREAD (1 on Linux; the libc crate has it for uclibc only).
    const RUSAGE_THREAD: libc::c_int = 1;
    unsafe { libc::getrusage(RUSAGE_THREAD, &mut u) };
    (u.ru_minflt + u.ru_majflt) as u64
}
