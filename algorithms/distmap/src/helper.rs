//! A second thread for one transform at a time: [`Helper`].
//!
//! The exact transform's row pass splits over two threads (its column
//! passes leave every row independent): the caller's thread and a helper
//! started once, parked between frames on a condition variable, so that
//! an idle stage uses no CPU and a frame allocates nothing. The helper
//! owns its own [`Scratch`].

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;

use crate::Scratch;

/// A job of the helper: borrowed by [`Helper::run`], which does not return
/// before the helper is done with it.
type Job<'a> = dyn Fn(&mut Scratch) + Sync + 'a;

/// One helper thread, for the transforms that split their work over two
/// threads ([`crate::distance_map_with`]).
pub struct Helper {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    /// The next [`Helper::run`] waits for the helper to take part.
    join_next: bool,
    min_pixels: usize,
}

/// A transform of a box (the foreground's, widened by a pixel) of fewer
/// pixels runs on one thread, helper or not, by default: the wake-up and
/// the map's halves in two cores' caches cost more than the split saves
/// (the pipeline's arm at 640×480: 0.05 ms less at p50, 0.9 ms more at p99).
pub const DEFAULT_MIN_PIXELS: usize = 512 * 512;

#[derive(Default)]
struct Shared {
    state: Mutex<State>,
    /// The helper waits on it for a job or the end.
    wake: Condvar,
    /// The caller waits on it for the job's end.
    done: Condvar,
}

#[derive(Default)]
struct State {
    job: Option<JobPtr>,
    busy: bool,
    quit: bool,
    panicked: bool,
}

/// [`Job`] with its lifetime erased, to cross to the helper.
struct JobPtr(*const Job<'static>);
// SAFETY: the job is `Sync` (so callable from the helper), and `run` keeps
// it alive until the helper has finished with it.
unsafe impl Send for JobPtr {}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // The lock is never held while a job runs, so a panic cannot poison it
        // in the middle of an update.
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

impl Helper {
    /// Starts the helper thread; `on_start` runs on it first (to pin it to
    /// a CPU, say).
    pub fn spawn(on_start: impl FnOnce() + Send + 'static) -> std::io::Result<Helper> {
        let shared = Arc::new(Shared::default());
        let theirs = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("distmap-helper".into())
            .spawn(move || {
                on_start();
                serve(&theirs);
            })?;
        Ok(Helper {
            shared,
            thread: Some(thread),
            join_next: false,
            min_pixels: DEFAULT_MIN_PIXELS,
        })
    }

    /// Splits only transforms whose box has at least `pixels` pixels
    /// (default [`DEFAULT_MIN_PIXELS`]; 0 splits every one).
    pub fn set_min_pixels(&mut self, pixels: usize) {
        self.min_pixels = pixels;
    }

    pub(crate) fn min_pixels(&self) -> usize {
        self.min_pixels
    }

    /// Makes the next transform wait for the helper to take part, however
    /// late it wakes: a warm-up before a stream, so that the helper's
    /// buffers grow then rather than on a later frame.
    pub fn join_next(&mut self) {
        self.join_next = true;
    }

    /// Runs `theirs` on the helper (with the helper's scratch) and `mine`
    /// here, at the same time; returns when both are done. A helper that
    /// has not started `theirs` by the time `mine` is done does not run it
    /// (so `mine` must do the work left: the jobs share it out as they
    /// go), and this thread does not wait for its wake-up. A panic of
    /// either is raised here.
    pub(crate) fn run<R>(&mut self, theirs: &Job<'_>, mine: impl FnOnce() -> R) -> R {
        // SAFETY (of the erasure): `Wait` below blocks, even while this
        // thread unwinds, until the helper has dropped its use of the job.
        let job: *const Job<'static> = unsafe { std::mem::transmute(theirs as *const Job<'_>) };
        {
            let mut s = self.shared.lock();
            s.job = Some(JobPtr(job));
            s.busy = true;
        }
        self.shared.wake.notify_one();
        let wait = Wait {
            shared: &self.shared,
            withdraw: !std::mem::take(&mut self.join_next),
        };
        let r = mine();
        drop(wait);
        let mut s = self.shared.lock();
        if std::mem::take(&mut s.panicked) {
            drop(s);
            panic!("the distance map's helper thread panicked");
        }
        r
    }
}

/// Waits for the helper's job to end (on drop, so also on unwinding), or
/// withdraws it if the helper has not taken it yet.
struct Wait<'a> {
    shared: &'a Shared,
    withdraw: bool,
}

impl Drop for Wait<'_> {
    fn drop(&mut self) {
        let mut s = self.shared.lock();
        if self.withdraw && s.job.take().is_some() {
            s.busy = false;
        }
        while s.busy {
            s = self
                .shared
                .done
                .wait(s)
                .unwrap_or_else(PoisonError::into_inner);
        }
    }
}

/// The helper's loop: a job at a time until told to quit.
fn serve(shared: &Shared) {
    let mut scratch = Scratch::new();
    loop {
        let job = {
            let mut s = shared.lock();
            loop {
                if s.quit {
                    return;
                }
                if let Some(job) = s.job.take() {
                    break job;
                }
                s = shared.wake.wait(s).unwrap_or_else(PoisonError::into_inner);
            }
        };
        // SAFETY: `run` keeps the job alive until `busy` is cleared below.
        let ok = catch_unwind(AssertUnwindSafe(|| unsafe { (*job.0)(&mut scratch) })).is_ok();
        let mut s = shared.lock();
        s.busy = false;
        s.panicked |= !ok;
        drop(s);
        shared.done.notify_one();
    }
}

impl Drop for Helper {
    fn drop(&mut self) {
        self.shared.lock().quit = true;
        self.shared.wake.notify_one();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl std::fmt::Debug for Helper {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Helper")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn both_sides_run_and_the_helper_is_reused() {
        let mut h = Helper::spawn(|| {}).unwrap();
        for round in 1..=50 {
            let n = AtomicUsize::new(0);
            h.join_next();
            let r = h.run(
                &|_| {
                    n.fetch_add(1, Ordering::Relaxed);
                },
                || {
                    n.fetch_add(10, Ordering::Relaxed);
                    round
                },
            );
            assert_eq!((r, n.load(Ordering::Relaxed)), (round, 11));
        }
    }

    /// A helper that is slow to wake does not hold the caller up: its job
    /// is withdrawn, and it still serves the next one.
    #[test]
    fn a_job_the_helper_has_not_taken_is_withdrawn() {
        let (tx, rx) = std::sync::mpsc::channel::<()>();
        // The helper is held in `on_start` until the first run is over
        // (or for 2 s, so that a caller that waits fails rather than hangs).
        let mut h = Helper::spawn(move || {
            let _ = rx.recv_timeout(std::time::Duration::from_secs(2));
        })
        .unwrap();
        let n = AtomicUsize::new(0);
        h.run(
            &|_| {
                n.fetch_add(1, Ordering::Relaxed);
            },
            || (),
        );
        assert_eq!(n.load(Ordering::Relaxed), 0, "the withdrawn job ran");
        tx.send(()).unwrap();
        h.join_next();
        h.run(
            &|_| {
                n.fetch_add(1, Ordering::Relaxed);
            },
            || (),
        );
        assert_eq!(
            n.load(Ordering::Relaxed),
            1,
            "join_next did not wait for the helper"
        );
    }

    #[test]
    fn a_panic_on_the_helper_is_raised_by_the_caller() {
        let mut h = Helper::spawn(|| {}).unwrap();
        h.join_next();
        let r = catch_unwind(AssertUnwindSafe(|| h.run(&|_| panic!("boom"), || ())));
        assert!(r.is_err());
        // And the helper still serves.
        let n = AtomicUsize::new(0);
        h.join_next();
        h.run(
            &|_| {
                n.fetch_add(1, Ordering::Relaxed);
            },
            || (),
        );
        assert_eq!(n.load(Ordering::Relaxed), 1);
    }
}
