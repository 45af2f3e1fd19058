//! A stage's ledger: its frame counts in a small file mapped into memory,
//! so that they outlive the process. A stage killed with SIGKILL leaves
//! them exact to its last frame (its `metrics` snapshots are up to one
//! interval old); the next incarnation of the stage continues them (so
//! its output `index`, and the source's `seq`, carry on without a
//! repeat); the launcher reads them for the report's frame accounting.
//!
//! The launcher creates one zeroed file per process in its run
//! directory (`<run dir>/<stage>.ledger`) and passes the directory as
//! `--ledgers DIR`; a stage started without it keeps a private ledger in
//! anonymous memory. Every field is written by its stage alone, with one
//! atomic store per event (no system call, no allocation).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use skelstream_protocol::{StageId, origin};

/// `last_index` when no input was taken yet.
pub const NONE: u64 = u64::MAX;

/// The counts of one process over all its incarnations.
#[repr(C)]
#[derive(Debug)]
pub struct Ledger {
    /// Outputs sent (the next output's `index`; the source's next `seq`).
    pub published: AtomicU64,
    /// Inputs taken from the pipeline's upstream stage.
    pub taken: AtomicU64,
    /// Inputs refused (and, for the source, frames it could not make).
    pub errors: AtomicU64,
    /// Inputs of the upstream stage this one never took: overwritten
    /// before it woke (a gap of their `index`), or published while it was
    /// down (the gap its next incarnation finds).
    pub skipped: AtomicU64,
    /// 1 while an input is taken and neither published nor refused.
    pub busy: AtomicU64,
    /// Inputs in flight in an incarnation that died (its `busy`, moved
    /// here by the next one).
    pub crashed: AtomicU64,
    /// The newest upstream `index` taken ([`NONE`] before the first).
    pub last_index: AtomicU64,
    /// Inputs left in the subscriber's buffer at a stop: in flight.
    pub pending: AtomicU64,
    /// Inputs taken from another publisher on the same topic (an
    /// injector, a replay, the bridge's remote frames, a rogue): they
    /// enter the pipeline here.
    pub foreign: AtomicU64,
    /// The iceoryx2 id of this process's output publisher (low and high
    /// 64 bits): how the next stage tells it from other publishers.
    pub publisher_lo: AtomicU64,
    pub publisher_hi: AtomicU64,
    /// Incarnations that started.
    pub incarnations: AtomicU64,
    /// Page faults of the working thread once the stage was ready (its
    /// ports open, its memory prefaulted): faults on the hot path.
    pub faults: AtomicU64,
    /// The source's gray frames learned by its background model (not
    /// published: the model's bootstrap).
    pub learned: AtomicU64,
    /// The source's input frames skipped before its first (a live input's
    /// frames queued while the pipeline started; not published).
    pub stale: AtomicU64,
    /// Outputs that took longer than the stage's `budget_us` (received →
    /// published).
    pub over_budget: AtomicU64,
    /// Outputs made simpler to stay within the stage's budget or its
    /// message (the tracker: a fit stopped at its deadline; the skeleton:
    /// a graph simplified to fit): each counted once.
    pub simplified: AtomicU64,
    /// The tracker's skeletons fitted without their frame's distance map
    /// (not in the buffer any more: the silhouette term skipped).
    pub unpaired: AtomicU64,
    /// The source's silhouettes with no foreground (nobody in view) and
    /// with no background (every pixel foreground: a lighting change, a
    /// covered lens, a threshold to check), segmented from gray frames.
    pub empty: AtomicU64,
    pub full: AtomicU64,
    /// The counts above again, per origin of the frames (the place of
    /// their [`Head::origin`](skelstream_protocol::Head::origin) code):
    /// each publisher's frames accounted for apart.
    pub origins: [OriginRow; origin::CODES],
    /// The place in `origins` of the input held (`busy`), or of the last.
    pub busy_row: AtomicU64,
    /// The iceoryx2 ids (low, high 64 bits) of the foreign publishers that
    /// took this stage's slots (0: free; [`SHARED`]: the last slot, taken
    /// by more than one).
    pub foreign_ids: [[AtomicU64; 2]; origin::SLOTS as usize],
    /// The source's clock: how late each frame was made after its
    /// planned time (actual − planned capture time), as counts per
    /// [`jitter_bucket`], and the largest, ns.
    pub jitter: [AtomicU64; JITTER_BUCKETS],
    pub jitter_max_ns: AtomicU64,
}

/// One origin's counts in a stage's ledger (see [`Ledger`]'s fields of
/// the same names). `taken` counts the inputs of a foreign publisher too
/// at the stage it entered.
#[repr(C)]
#[derive(Debug)]
pub struct OriginRow {
    pub published: AtomicU64,
    pub taken: AtomicU64,
    pub errors: AtomicU64,
    pub skipped: AtomicU64,
    pub crashed: AtomicU64,
    pub pending: AtomicU64,
    /// The next `origin_index` expected from the upstream (0: none taken
    /// yet), so that a jump counts as skipped.
    pub next_index: AtomicU64,
}

/// A foreign slot shared by more publishers than there are slots.
pub const SHARED: u128 = u128::MAX;

/// Buckets of the clock-jitter histogram: under 1 µs, then 8 per doubling
/// from 1 µs (each at most 9 % wide) up to 55 ms, the last one open.
pub const JITTER_BUCKETS: usize = 128;

/// The bucket of a jitter of `ns`.
pub fn jitter_bucket(ns: u64) -> usize {
    if ns < 1000 {
        return 0;
    }
    let octaves = (ns as f64 / 1000.0).log2();
    (1 + (octaves * 8.0) as usize).min(JITTER_BUCKETS - 1)
}

/// The upper bound of bucket `b`, ns (exclusive).
pub fn jitter_bucket_upper(b: usize) -> u64 {
    (1000.0 * (b as f64 / 8.0).exp2()).ceil() as u64
}

/// The clock jitter's quantiles, from the histogram: each the upper bound
/// of its bucket, at most the largest seen.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Jitter {
    pub frames: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
}

/// The bytes of a ledger file.
pub const SIZE: usize = std::mem::size_of::<Ledger>();

impl Ledger {
    pub fn get(v: &AtomicU64) -> u64 {
        v.load(Ordering::Acquire)
    }

    pub fn set(v: &AtomicU64, x: u64) {
        v.store(x, Ordering::Release);
    }

    pub fn add(v: &AtomicU64, x: u64) {
        // One writer: a load and a store, not a locked add.
        v.store(v.load(Ordering::Relaxed) + x, Ordering::Release);
    }

    /// A 128-bit id kept as its low and high 64 bits.
    pub fn get_id(lo: &AtomicU64, hi: &AtomicU64) -> u128 {
        (Self::get(hi) as u128) << 64 | Self::get(lo) as u128
    }

    pub fn set_id(lo: &AtomicU64, hi: &AtomicU64, id: u128) {
        Self::set(lo, id as u64);
        Self::set(hi, (id >> 64) as u64);
    }

    pub fn publisher(&self) -> u128 {
        Self::get_id(&self.publisher_lo, &self.publisher_hi)
    }

    pub fn set_publisher(&self, id: u128) {
        Self::set_id(&self.publisher_lo, &self.publisher_hi, id);
    }

    /// Records that a frame was made `ns` after its planned time.
    pub fn record_jitter(&self, ns: u64) {
        Self::add(&self.jitter[jitter_bucket(ns)], 1);
        if ns > Self::get(&self.jitter_max_ns) {
            Self::set(&self.jitter_max_ns, ns);
        }
    }

    /// The clock jitter's quantiles so far.
    pub fn jitter(&self) -> Jitter {
        let counts: Vec<u64> = self.jitter.iter().map(Self::get).collect();
        let frames: u64 = counts.iter().sum();
        let max_ns = Self::get(&self.jitter_max_ns);
        let at = |q: f64| {
            let rank = ((q * frames as f64).ceil() as u64).max(1);
            let mut seen = 0;
            for (b, &c) in counts.iter().enumerate() {
                seen += c;
                if seen >= rank {
                    return jitter_bucket_upper(b).min(max_ns);
                }
            }
            max_ns
        };
        if frames == 0 {
            return Jitter::default();
        }
        Jitter {
            frames,
            p50_ns: at(0.5),
            p99_ns: at(0.99),
            max_ns,
        }
    }

    /// A copy of every count, for reports.
    pub fn counts(&self) -> Counts {
        Counts {
            published: Self::get(&self.published),
            taken: Self::get(&self.taken),
            errors: Self::get(&self.errors),
            skipped: Self::get(&self.skipped),
            busy: Self::get(&self.busy),
            crashed: Self::get(&self.crashed),
            pending: Self::get(&self.pending),
            foreign: Self::get(&self.foreign),
            incarnations: Self::get(&self.incarnations),
            faults: Self::get(&self.faults),
            learned: Self::get(&self.learned),
            stale: Self::get(&self.stale),
            over_budget: Self::get(&self.over_budget),
            simplified: Self::get(&self.simplified),
            unpaired: Self::get(&self.unpaired),
            empty: Self::get(&self.empty),
            full: Self::get(&self.full),
            origins: std::array::from_fn(|r| {
                let o = &self.origins[r];
                OriginCounts {
                    published: Self::get(&o.published),
                    taken: Self::get(&o.taken),
                    errors: Self::get(&o.errors),
                    skipped: Self::get(&o.skipped),
                    crashed: Self::get(&o.crashed),
                    pending: Self::get(&o.pending),
                    busy: u64::from(
                        Self::get(&self.busy) == 1 && Self::get(&self.busy_row) == r as u64,
                    ),
                }
            }),
            foreign_ids: std::array::from_fn(|k| {
                let [lo, hi] = &self.foreign_ids[k];
                Self::get_id(lo, hi)
            }),
        }
    }
}

/// One origin's counts, copied out (`busy`: 1 when the input held is of
/// this origin).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OriginCounts {
    pub published: u64,
    pub taken: u64,
    pub errors: u64,
    pub skipped: u64,
    pub crashed: u64,
    pub pending: u64,
    pub busy: u64,
}

/// What a ledger holds, copied out.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    pub published: u64,
    pub taken: u64,
    pub errors: u64,
    pub skipped: u64,
    pub busy: u64,
    pub crashed: u64,
    pub pending: u64,
    pub foreign: u64,
    pub incarnations: u64,
    pub faults: u64,
    pub learned: u64,
    pub stale: u64,
    pub over_budget: u64,
    pub simplified: u64,
    pub unpaired: u64,
    pub empty: u64,
    pub full: u64,
    pub origins: [OriginCounts; origin::CODES],
    /// The publisher ids of the foreign slots (0: free; all ones: shared).
    pub foreign_ids: [u128; origin::SLOTS as usize],
}

/// A ledger mapped from its file (shared with the other processes that
/// map it), or private.
pub struct LedgerMap {
    ptr: std::ptr::NonNull<Ledger>,
}

// SAFETY: the mapping holds atomics only; it is unmapped once, on drop.
unsafe impl Send for LedgerMap {}
unsafe impl Sync for LedgerMap {}

/// The ledger file of process `s` in the launcher's directory `dir`.
pub fn path(dir: &Path, s: StageId) -> PathBuf {
    dir.join(format!("{}.ledger", s.name()))
}

impl LedgerMap {
    /// Creates (zeroed) the ledger file at `path` if it is not there, and
    /// maps it.
    pub fn open(path: &Path) -> std::io::Result<Self> {
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(path)?;
        if file.metadata()?.len() < SIZE as u64 {
            file.set_len(SIZE as u64)?;
        }
        use std::os::fd::AsRawFd;
        Self::map(file.as_raw_fd(), libc::MAP_SHARED)
    }

    /// A ledger in anonymous memory: for a stage started without a
    /// launcher, and for tests.
    pub fn private() -> Self {
        Self::map(-1, libc::MAP_SHARED | libc::MAP_ANONYMOUS).expect("anonymous memory")
    }

    fn map(fd: i32, flags: i32) -> std::io::Result<Self> {
        // SAFETY: a fresh mapping of SIZE bytes, read-write; the file (if
        // any) is at least SIZE bytes long.
        let p = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                SIZE,
                libc::PROT_READ | libc::PROT_WRITE,
                flags,
                fd,
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(std::io::Error::last_os_error());
        }
        let ptr = std::ptr::NonNull::new(p as *mut Ledger).expect("mmap returns non-null");
        let m = LedgerMap { ptr };
        if Ledger::get(&m.last_index) == 0 && Ledger::get(&m.incarnations) == 0 {
            // A fresh ledger: no input taken yet.
            Ledger::set(&m.last_index, NONE);
        }
        Ok(m)
    }
}

impl std::ops::Deref for LedgerMap {
    type Target = Ledger;
    fn deref(&self) -> &Ledger {
        // SAFETY: mapped for the life of self; atomics are valid for any
        // bit pattern (zeroed memory is all counts 0).
        unsafe { self.ptr.as_ref() }
    }
}

impl Drop for LedgerMap {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `map`, unmapped once.
        unsafe { libc::munmap(self.ptr.as_ptr() as *mut libc::c_void, SIZE) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every value falls in a bucket whose bounds hold it, and the
    /// quantiles come out within a bucket of the exact ones, never above
    /// the largest. Seen failing with the bucket's bound one bucket low
    /// and with the quantile not capped at the largest.
    #[test]
    fn jitter_quantiles_are_within_a_bucket() {
        for ns in [0, 999, 1000, 1001, 1500, 16_667, 1_000_000, 54_000_000] {
            let b = jitter_bucket(ns);
            assert!(ns < jitter_bucket_upper(b), "{ns} in bucket {b}");
            if b > 0 {
                assert!(ns >= jitter_bucket_upper(b - 1), "{ns} above bucket {b}");
            }
        }
        let l = LedgerMap::private();
        assert_eq!(l.jitter(), Jitter::default());
        // 1..=1000 µs: p50 500 µs, p99 990 µs, max 1000 µs.
        for us in 1..=1000u64 {
            l.record_jitter(us * 1000);
        }
        let j = l.jitter();
        assert_eq!((j.frames, j.max_ns), (1000, 1_000_000));
        assert!((500_000..=500_000 * 109 / 100).contains(&j.p50_ns), "{j:?}");
        assert!((990_000..=1_000_000).contains(&j.p99_ns), "{j:?}");
    }

    /// Two mappings of one file see each other's counts, and a fresh
    /// file starts with no input taken. Seen failing with MAP_PRIVATE.
    #[test]
    fn a_ledger_file_is_shared_and_outlives_its_mapping() {
        let dir = std::env::temp_dir().join(format!("ledger-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = path(&dir, StageId::Distmap);
        let _ = std::fs::remove_file(&p);
        let a = LedgerMap::open(&p).unwrap();
        assert_eq!(Ledger::get(&a.last_index), NONE);
        Ledger::add(&a.published, 5);
        Ledger::add(&a.incarnations, 1);
        let b = LedgerMap::open(&p).unwrap();
        assert_eq!(Ledger::get(&b.published), 5);
        Ledger::add(&b.published, 2);
        assert_eq!(Ledger::get(&a.published), 7);
        drop((a, b));
        let c = LedgerMap::open(&p).unwrap();
        assert_eq!(c.counts().published, 7, "the file keeps the counts");
        assert_eq!(Ledger::get(&c.last_index), NONE);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
