//! No heap allocation per solve, nor per tracked frame (with the
//! silhouette term's outline and the solver's normal equations), once the
//! buffers have grown: counted by a global allocator wrapper (this test
//! binary only).

use glam::DVec2;
use skelstream_model::kinematics::Point;
use skelstream_model::kinematics::{Frame, forward, point};
use skelstream_runtime::process::{CountingAlloc, thread_allocations};
use skelstream_tracker::{Config, Solution, Solver, Status, Target, chains};

#[global_allocator]
static A: CountingAlloc = CountingAlloc;

/// Each test counts its own thread's allocations (the harness's threads
/// allocate as they print another test's result); they still take turns.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn solves_allocate_nothing() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    for (model, name) in [
        (chains::chain(16, 20.0), "chain16"),
        (chains::tree(4, 5, 20.0), "tree4x5"),
    ] {
        let n = model.dof();
        let mut frames = vec![Frame::default(); n];
        let mut solver = Solver::new(model.clone(), Config::default());
        let mut sol = Solution {
            params: Vec::with_capacity(n),
            error: 0.0,
            iterations: 0,
            status: Status::MaxIterations,
        };
        let problems: Vec<(Vec<Target>, Vec<f64>)> = (0..50)
            .map(|k| {
                let truth: Vec<f64> = (0..n)
                    .map(|i| 40.0 * ((k * 7 + i * 3) as f64).sin())
                    .collect();
                forward(&model, &truth, &mut frames);
                let targets: Vec<Target> = (0..model.effectors.len())
                    .map(|e| {
                        Target::at(
                            Point::Effector(e),
                            point(&model, &frames, Point::Effector(e)).0,
                            1.0,
                        )
                    })
                    .collect();
                let seed: Vec<f64> = truth
                    .iter()
                    .enumerate()
                    .map(|(i, v)| v + 9.0 * ((i + k) as f64).cos())
                    .collect();
                (targets, seed)
            })
            .collect();
        // Warm up: the buffers grow to their size once.
        for (t, s) in &problems {
            solver.solve(t, s, &mut sol);
        }
        let before = thread_allocations() as usize;
        for (t, s) in &problems {
            solver.solve(t, s, &mut sol);
        }
        let after = thread_allocations() as usize;
        assert_eq!(
            after - before,
            0,
            "{name}: {} allocations in {} solves",
            after - before,
            problems.len()
        );
        let _ = DVec2::ZERO;
    }
}

/// The tracker on rendered stick-figure frames, through the real distance
/// map and skeleton, with the silhouette term: after a warm-up, tracking
/// allocates nothing (the outline, the radii, the tall Jacobian's normal
/// equations, the targets and the ambiguity search's poses all in reused
/// buffers).
#[test]
fn tracking_with_the_silhouette_allocates_nothing() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    use skelstream_model::Model;
    use skelstream_source::synthetic::{Style, Trajectory, radii};
    use skelstream_tracker::rendered::Rendered;
    use skelstream_tracker::track::{TrackConfig, Tracker};
    // arm6 also lays its chain along the skeleton (`walk`) after the gaps.
    for name in ["stick-figure", "arm6"] {
        let m = Model::preset(name).unwrap();
        let n = m.dof();
        let style = Style::default();
        let tr = Trajectory::new(&m, &style, 42);
        let mut tracker = Tracker::new(
            Solver::new(m.clone(), Config::default()),
            TrackConfig::default(),
        );
        let mut rendered = Rendered::new(640, 480);
        let (mut truth, mut r) = (vec![0.0; n], vec![0.0; n]);
        let mut frames_in = |t: usize, tracker: &mut Tracker| -> usize {
            tr.params(t, &mut truth);
            radii(&m, &style, 42, t, &mut r);
            let (graph, map) = rendered.frame(&m, &truth, &r);
            let before = thread_allocations() as usize;
            let res = tracker.track_with_map(graph, Some(&map));
            assert!(res.tracked, "{name}: frame {t}");
            thread_allocations() as usize - before
        };
        // Warm-up: the 450 frames the gaps below show; the buffers grow to the largest frame's needs
        // (the most features, curves and targets), as they do in a stage.
        for t in 0..450 {
            frames_in(t, &mut tracker);
        }
        // The same frames backwards (a continuous motion, each frame's needs
        // met before): nothing is allocated.
        let counted: usize = (0..450).rev().map(|t| frames_in(t, &mut tracker)).sum();
        assert_eq!(
            counted, 0,
            "{name}: {counted} allocations in 450 tracked frames"
        );
        // Gaps of 25 frames after every 20: the fits from before a gap go
        // through the ambiguity search (flips, swaps, turns) and the
        // re-initialisations, in the same buffers.
        let shown = |k: usize| k + 25 * (k / 20);
        let counted: usize = (0..200).map(|k| frames_in(shown(k), &mut tracker)).sum();
        assert_eq!(
            counted, 0,
            "{name}: {counted} allocations in 200 frames with gaps"
        );
    }
}

/// A tracker on a budget (50 solver iterations a frame) with its recovery
/// search on a search thread, run inline so that the hand-offs, the
/// search's own tracker and the poses taken back are all on this thread:
/// after a warm-up on the same gaps, nothing is allocated.
#[test]
fn the_search_thread_allocates_nothing_once_warm() {
    let _turn = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    use skelstream_model::Model;
    use skelstream_source::synthetic::{Style, Trajectory, radii};
    use skelstream_tracker::rendered::Rendered;
    use skelstream_tracker::search_thread::SearchThread;
    use skelstream_tracker::track::{TrackConfig, Tracker};
    let m = Model::preset("stick-figure").unwrap();
    let n = m.dof();
    let style = Style::default();
    let tr = Trajectory::new(&m, &style, 42);
    let new_tracker = || {
        Tracker::new(
            Solver::new(m.clone(), Config::default()),
            TrackConfig::default(),
        )
    };
    let mut tracker = new_tracker();
    tracker.set_search(Some(SearchThread::inline(new_tracker(), 3)));
    let mut rendered = Rendered::new(640, 480);
    let (mut truth, mut r) = (vec![0.0; n], vec![0.0; n]);
    let mut frame = |t: usize, tracker: &mut Tracker| -> usize {
        tr.params(t, &mut truth);
        radii(&m, &style, 42, t, &mut r);
        let (graph, map) = rendered.frame(&m, &truth, &r);
        tracker.set_iteration_budget(Some(50));
        let before = thread_allocations() as usize;
        tracker.track_with_map(graph, Some(&map));
        thread_allocations() as usize - before
    };
    let shown = |k: usize| k + 25 * (k / 20);
    for k in 0..400 {
        frame(shown(k), &mut tracker);
    }
    let handed = tracker.search().map_or(0, |s| s.handed);
    let counted: usize = (0..400).map(|k| frame(shown(k), &mut tracker)).sum();
    let handed = tracker.search().map_or(0, |s| s.handed) - handed;
    assert!(handed > 0, "no frame was handed to the search");
    assert_eq!(
        counted, 0,
        "{counted} allocations in 400 frames, {handed} handed over"
    );
}
