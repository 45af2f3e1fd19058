//! The recovery search on a second thread: [`SearchThread`].
//!
//! With a time budget per frame, the search that finds the figure again
//! after a gap (tens of milliseconds: [`crate::track`]'s ambiguity search
//! and re-initialisation) does not fit in a frame, and spread over frames
//! at 3 ms each it follows a moving figure from further and further
//! behind. A [`SearchThread`] given to the tracker
//! ([`Tracker::set_search`]) runs that search whole, without a deadline,
//! on a thread of its own: when a frame is not reported tracked, the
//! tracker hands the frame (its skeleton graph, the box of its distance
//! map the figure covers, the last tracked pose and the capsules' radii)
//! to the thread if it is idle, and goes on with its own budgeted search
//! as before. When the thread has found a pose that tracks, the next frame
//! starts from it (its motion since is the frame-to-frame fit's to follow,
//! as at three times the speed). A frame reported tracked meanwhile ends
//! the episode; the answer to a frame of it already handed over is still
//! taken (the search without a deadline over a budgeted one cut short).
//!
//! The thread is started once and waits on a condition variable between
//! episodes (an idle tracker uses no CPU); a hand-off copies into buffers
//! that grow to the largest frame once. Where it runs (a CPU no stage
//! uses, at idle priority, so that it only takes what the stages leave) is
//! the caller's: `spawn`'s `on_start`. [`SearchThread::inline`] runs the
//! same search on the caller's thread and delivers its answer a given
//! number of frames later: the tests' deterministic model of a search that
//! takes that long.

use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;

use skelstream_model::Model;
use skelstream_skeleton::Graph;

use crate::silhouette::{Map, Widths};
use crate::track::Tracker;

/// Pixels kept around the figure's box (the skeleton's discs) when a
/// frame's distance map is handed over: the map is 0 on the background
/// (a pruned branch's tip can reach a little past its discs).
const MARGIN: usize = 8;

/// One frame handed to the search, in buffers reused from job to job.
struct Job {
    /// Frames not reported tracked in a row are one episode; a new one
    /// starts the search again from `pose`.
    episode: u64,
    graph: Graph,
    /// The frame's distance map, `width × height`; only `region` (x0, x1,
    /// y0, y1) is this frame's (the rest is 0: background).
    map: Vec<f32>,
    width: usize,
    height: usize,
    region: [usize; 4],
    has_map: bool,
    /// The pose last reported tracked, the radii and the model's scale.
    pose: Vec<f64>,
    widths: Widths,
    scale: f64,
}

impl Job {
    fn new(model: &Model) -> Job {
        Job {
            episode: 0,
            graph: Graph::default(),
            map: Vec::new(),
            width: 0,
            height: 0,
            region: [0; 4],
            has_map: false,
            pose: Vec::with_capacity(model.dof()),
            widths: Widths::new(model),
            scale: 1.0,
        }
    }
}

/// A pose the search tracked, for the episode it was found in.
struct Found {
    valid: bool,
    episode: u64,
    params: Vec<f64>,
    widths: Widths,
}

impl Found {
    fn new(model: &Model) -> Found {
        Found {
            valid: false,
            episode: 0,
            params: Vec::with_capacity(model.dof()),
            widths: Widths::new(model),
        }
    }
}

struct State {
    job: Job,
    /// `job` holds a frame the worker has not taken yet.
    full: bool,
    /// The worker is searching a frame.
    busy: bool,
    found: Found,
    quit: bool,
    panicked: bool,
}

struct Shared {
    state: Mutex<State>,
    wake: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // The lock is never held while a search runs.
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// The search's own tracker (at the model's nominal size, rescaled as the
/// hand-offs say), without a deadline.
struct Worker {
    tracker: Tracker,
    nominal: Model,
    scale: f64,
    episode: u64,
}

impl Worker {
    fn new(tracker: Tracker) -> Worker {
        Worker {
            nominal: tracker.model().clone(),
            tracker,
            scale: 1.0,
            episode: 0,
        }
    }

    /// Searches `job`'s frame: whether its pose (in the tracker's result)
    /// tracks.
    fn search(&mut self, job: &Job) -> bool {
        if job.scale != self.scale {
            self.tracker.rescale(&self.nominal, job.scale);
            self.scale = job.scale;
        }
        if job.episode != self.episode {
            // A new episode: from the last tracked pose, as after a loss
            // (the search from that pose, and the re-initialisation from
            // spread seeds when it does not track, in the same frame;
            // from the pose and its motion, as a tracker fits the first
            // frame after a gap, arm6 came back less often: 9.3° against
            // 6.6° from the fifth frame after a gap in the test's model).
            self.episode = job.episode;
            self.tracker.reset(&job.pose);
            self.tracker.widths_mut().copy_from(&job.widths);
        }
        self.tracker.set_deadline(None);
        // The frames it is handed are not each other's next: no motion
        // keeps a limb's identity between them.
        self.tracker.elapsed(u32::MAX);
        let map = job
            .has_map
            .then(|| Map::new(&job.map, job.width, job.height))
            .flatten();
        self.tracker
            .track_with_map(&job.graph, map.as_ref())
            .tracked
    }

    /// The pose just found, for `episode`.
    fn record(&self, found: &mut Found, episode: u64) {
        found.valid = true;
        found.episode = episode;
        found.params.clear();
        found.params.extend_from_slice(&self.tracker.result.params);
        found.widths.copy_from(self.tracker.widths());
    }
}

enum Mode {
    Thread {
        shared: Arc<Shared>,
        thread: Option<JoinHandle<()>>,
    },
    /// The search on the caller's thread, its answer delivered `delay`
    /// frames after the hand-off (the worker busy until then).
    Inline(Box<Inline>),
}

struct Inline {
    worker: Worker,
    job: Job,
    found: Found,
    delay: usize,
    /// Frames until the pending answer is delivered (0: idle).
    countdown: usize,
}

/// A recovery search on its own thread (see the module).
pub struct SearchThread {
    mode: Mode,
    /// The episode open (frames not reported tracked since), if any.
    episode: u64,
    open: bool,
    /// A frame of the open episode was handed over.
    handed_open: bool,
    /// The last episode ended (a frame reported tracked) while a frame of
    /// it was still searched: its answer is still taken.
    awaiting: bool,
    /// The pose last reported tracked.
    last_tracked: Vec<f64>,
    /// Hand-offs made, and poses taken from the search.
    pub handed: u64,
    pub taken: u64,
}

impl SearchThread {
    /// Starts the search's thread with `tracker` (a tracker of the same
    /// model at its nominal size and config as the one it will serve; its
    /// own deadline is never set); `on_start` runs on the thread first (to
    /// pin it, lower its priority).
    pub fn spawn(
        tracker: Tracker,
        on_start: impl FnOnce() + Send + 'static,
    ) -> std::io::Result<SearchThread> {
        let worker = Worker::new(tracker);
        let n = worker.nominal.dof();
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                job: Job::new(&worker.nominal),
                full: false,
                busy: false,
                found: Found::new(&worker.nominal),
                quit: false,
                panicked: false,
            }),
            wake: Condvar::new(),
        });
        let theirs = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("tracker-search".into())
            .spawn(move || {
                on_start();
                serve(&theirs, worker);
            })?;
        Ok(SearchThread::with_mode(
            Mode::Thread {
                shared,
                thread: Some(thread),
            },
            n,
        ))
    }

    /// The same search on the caller's thread: run at the hand-off, its
    /// answer delivered `delay` frames later (at least 1), no hand-off
    /// taken meanwhile.
    pub fn inline(tracker: Tracker, delay: usize) -> SearchThread {
        let worker = Worker::new(tracker);
        let n = worker.nominal.dof();
        let (job, found) = (Job::new(&worker.nominal), Found::new(&worker.nominal));
        SearchThread::with_mode(
            Mode::Inline(Box::new(Inline {
                worker,
                job,
                found,
                delay: delay.max(1),
                countdown: 0,
            })),
            n,
        )
    }

    fn with_mode(mode: Mode, n: usize) -> SearchThread {
        SearchThread {
            mode,
            episode: 0,
            open: false,
            handed_open: false,
            awaiting: false,
            last_tracked: Vec::with_capacity(n),
            handed: 0,
            taken: 0,
        }
    }

    /// A frame reported tracked: the episode, if one was open, ends; if a
    /// frame of it was handed over, the search's answer is still awaited
    /// and taken. (A budgeted search, cut at its deadline, can settle on
    /// a wrong pose that explains the silhouette: the stick figure's knees
    /// bent the wrong way while its thighs overlap, reported tracked to
    /// the next gap; the search without a deadline finds the right one.)
    pub(crate) fn tracked(&mut self, params: &[f64]) {
        self.awaiting |= self.open && self.handed_open;
        self.open = false;
        self.last_tracked.clear();
        self.last_tracked.extend_from_slice(params);
    }

    /// A frame not reported tracked: opens an episode if none is, and
    /// hands the frame over if the search is idle.
    pub(crate) fn offer(&mut self, graph: &Graph, map: Option<&Map>, widths: &Widths, scale: f64) {
        if self.last_tracked.is_empty() {
            // Nothing tracked yet: the tracker's own initialisation first.
            return;
        }
        if !self.open {
            self.open = true;
            self.episode += 1;
            self.handed_open = false;
            self.awaiting = false;
        }
        let episode = self.episode;
        let pose = &self.last_tracked;
        let fill = |job: &mut Job| fill(job, episode, graph, map, pose, widths, scale);
        match &mut self.mode {
            Mode::Thread { shared, .. } => {
                let mut s = shared.lock();
                if s.busy || s.full {
                    return;
                }
                fill(&mut s.job);
                s.full = true;
                drop(s);
                shared.wake.notify_one();
            }
            Mode::Inline(inline) => {
                let Inline {
                    worker,
                    job,
                    found,
                    delay,
                    countdown,
                } = &mut **inline;
                if *countdown > 0 {
                    return;
                }
                fill(job);
                if worker.search(job) {
                    worker.record(found, job.episode);
                }
                *countdown = *delay;
            }
        }
        self.handed += 1;
        self.handed_open = true;
    }

    /// At a frame's start: the pose the search found for the open
    /// episode, if it has one, into `params` and `widths`.
    pub(crate) fn take(&mut self, params: &mut [f64], widths: &mut Widths) -> bool {
        let episode = self.episode;
        let wanted = self.open || self.awaiting;
        let taken = match &mut self.mode {
            Mode::Thread { shared, .. } => {
                let mut s = shared.lock();
                if s.panicked {
                    drop(s);
                    panic!("the tracker's search thread panicked");
                }
                let idle = !s.busy && !s.full;
                let taken = take_found(&mut s.found, wanted, episode, params, widths);
                // The awaited search is over, found or not.
                self.awaiting &= !(taken || idle);
                taken
            }
            Mode::Inline(inline) => {
                let Inline {
                    found, countdown, ..
                } = &mut **inline;
                if *countdown > 0 {
                    *countdown -= 1;
                    if *countdown > 0 {
                        return false;
                    }
                }
                self.awaiting = false;
                take_found(found, wanted, episode, params, widths)
            }
        };
        self.taken += taken as u64;
        taken
    }
}

fn take_found(
    found: &mut Found,
    wanted: bool,
    episode: u64,
    params: &mut [f64],
    widths: &mut Widths,
) -> bool {
    if !found.valid {
        return false;
    }
    found.valid = false;
    if !wanted || found.episode != episode {
        return false;
    }
    params.copy_from_slice(&found.params);
    widths.copy_from(&found.widths);
    true
}

/// Copies a frame into `job`: the graph, and of the map only the box the
/// figure covers (clearing the last job's).
fn fill(
    job: &mut Job,
    episode: u64,
    graph: &Graph,
    map: Option<&Map>,
    pose: &[f64],
    widths: &Widths,
    scale: f64,
) {
    job.episode = episode;
    job.scale = scale;
    job.pose.clear();
    job.pose.extend_from_slice(pose);
    job.widths.copy_from(widths);
    let g = &mut job.graph;
    (g.width, g.height) = (graph.width, graph.height);
    g.nodes.clear();
    g.nodes.extend_from_slice(&graph.nodes);
    g.edges.clear();
    g.edges.extend_from_slice(&graph.edges);
    g.points.clear();
    g.points.extend_from_slice(&graph.points);
    g.pixels.clear();
    g.pixels.extend_from_slice(&graph.pixels);
    job.has_map = map.is_some();
    let Some(map) = map else {
        return;
    };
    let (w, h) = (map.width, map.height);
    if (job.width, job.height) != (w, h) {
        job.map.clear();
        job.map.resize(w * h, 0.0);
        (job.width, job.height, job.region) = (w, h, [0; 4]);
    }
    // The skeleton's discs, and a margin: the figure, whose map is all that
    // is not 0.
    let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
    for p in &graph.points {
        lo = [lo[0].min(p.x - p.radius), lo[1].min(p.y - p.radius)];
        hi = [hi[0].max(p.x + p.radius), hi[1].max(p.y + p.radius)];
    }
    let span = |lo: f32, hi: f32, n: usize| {
        let a = (lo.max(0.0) as usize).saturating_sub(MARGIN).min(n);
        (a, (hi.max(0.0) as usize + 1 + MARGIN).clamp(a, n))
    };
    let region = if lo[0] <= hi[0] {
        let ((x0, x1), (y0, y1)) = (span(lo[0], hi[0], w), span(lo[1], hi[1], h));
        [x0, x1, y0, y1]
    } else {
        [0; 4]
    };
    // The last job's region cleared, this one's copied.
    let [x0, x1, y0, y1] = job.region;
    for y in y0..y1 {
        job.map[y * w + x0..y * w + x1].fill(0.0);
    }
    let [x0, x1, y0, y1] = region;
    for y in y0..y1 {
        job.map[y * w + x0..y * w + x1].copy_from_slice(&map.data[y * w + x0..y * w + x1]);
    }
    job.region = region;
}

/// The search's loop: a frame at a time until told to quit.
fn serve(shared: &Shared, mut worker: Worker) {
    let mut job = Job::new(&worker.nominal);
    loop {
        {
            let mut s = shared.lock();
            loop {
                if s.quit {
                    return;
                }
                if s.full {
                    break;
                }
                s = shared.wake.wait(s).unwrap_or_else(PoisonError::into_inner);
            }
            std::mem::swap(&mut s.job, &mut job);
            s.full = false;
            s.busy = true;
        }
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| worker.search(&job)));
        let mut s = shared.lock();
        s.busy = false;
        match result {
            Ok(true) => worker.record(&mut s.found, job.episode),
            Ok(false) => {}
            Err(_) => {
                s.panicked = true;
                return;
            }
        }
    }
}

impl Drop for SearchThread {
    fn drop(&mut self) {
        if let Mode::Thread { shared, thread } = &mut self.mode {
            shared.lock().quit = true;
            shared.wake.notify_one();
            if let Some(t) = thread.take() {
                let _ = t.join();
            }
        }
    }
}

impl std::fmt::Debug for SearchThread {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SearchThread")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rendered::Rendered;
    use crate::track::TrackConfig;
    use crate::{Config, Solver};
    use skelstream_model::JointKind;
    use skelstream_source::synthetic::{Style, Trajectory, radii};

    /// The answer to a frame handed over is taken even when a later frame
    /// was reported tracked before it came (a budgeted tracker's own
    /// search, cut at its deadline, can settle on a wrong pose that
    /// explains the silhouette); an answer for an episode a newer one has
    /// replaced is not. Seen failing with the answer dropped once a frame
    /// is reported tracked (as before: the stick figure with the budget
    /// and the thread, from the fifth frame after a gap, 1.55° against
    /// 0.65° in three runs each of `tracking --only gaps`).
    #[test]
    fn an_answer_awaited_past_a_tracked_frame_is_taken() {
        let m = Model::preset("arm2").unwrap();
        let tracker = Tracker::new(
            Solver::new(m.clone(), Config::default()),
            TrackConfig::default(),
        );
        let mut search = SearchThread::inline(tracker, 2);
        let style = Style::default();
        let tr = Trajectory::new(&m, &style, 42);
        let (mut q, mut r) = (vec![0.0; m.dof()], vec![0.0; m.dof()]);
        tr.params(40, &mut q);
        radii(&m, &style, 42, 40, &mut r);
        let mut rendered = Rendered::new(640, 480);
        let (graph, map) = rendered.frame(&m, &q, &r);
        let widths = Widths::new(&m);
        let (mut params, mut taken_widths) = (vec![0.0; m.dof()], Widths::new(&m));
        // Tracked once (at the initial pose), then a frame not tracked:
        // handed over, its answer due two frames later.
        search.tracked(&m.initial());
        search.offer(graph, Some(&map), &widths, 1.0);
        assert_eq!(search.handed, 1);
        // The next frame is reported tracked: the episode ends, and its
        // answer is still awaited.
        search.tracked(&m.initial());
        assert!(!search.take(&mut params, &mut taken_widths), "not yet due");
        assert!(
            search.take(&mut params, &mut taken_widths),
            "the awaited answer is taken"
        );
        let worst = params
            .iter()
            .zip(&q)
            .zip(&m.joints)
            .filter(|(_, j)| j.kind == JointKind::Revolute)
            .map(|((a, b), _)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst < 2.0, "the search's pose, {worst:.2}° off");
        // A frame handed over, its episode ended by a tracked frame, then
        // a new episode: the old answer is not taken.
        search.offer(graph, Some(&map), &widths, 1.0);
        search.tracked(&m.initial());
        search.offer(graph, Some(&map), &widths, 1.0);
        assert_eq!(search.handed, 2, "busy: the new episode's frame waits");
        assert!(!search.take(&mut params, &mut taken_widths));
        assert!(
            !search.take(&mut params, &mut taken_widths),
            "an answer for a replaced episode"
        );
    }
}
