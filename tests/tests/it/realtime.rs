//! Real-time scheduling: the stages' working threads at their policy and
//! priority, everything else at normal priority, and a runaway stage
//! stopped by the kernel (RLIMIT_RTTIME) and restarted.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use skelstream_tests::*;

/// (policy, rt_priority) of a thread, from /proc (fields 41 and 40).
fn scheduling(pid: u32, tid: u32) -> (u32, u32) {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/task/{tid}/stat")).unwrap_or_default();
    let f: Vec<&str> = stat
        .rsplit(')')
        .next()
        .unwrap_or("")
        .split_whitespace()
        .collect();
    let at = |i: usize| f.get(i).and_then(|v| v.parse().ok()).unwrap_or(u32::MAX);
    (at(38), at(37))
}

fn threads(pid: u32) -> Vec<u32> {
    std::fs::read_dir(format!("/proc/{pid}/task"))
        .map(|d| {
            d.flatten()
                .filter_map(|e| e.file_name().to_str()?.parse().ok())
                .collect()
        })
        .unwrap_or_default()
}

fn may_run_realtime() -> bool {
    Command::new("chrt")
        .args(["-f", "10", "true"])
        .status()
        .is_ok_and(|s| s.success())
}

const SCHED_OTHER: u32 = 0;
const SCHED_FIFO: u32 = 1;
const SCHED_IDLE: u32 = 5;

/// `--scheduling fifo`: each stage's main (working) thread runs SCHED_FIFO
/// at its priority (source 10 < distmap 20 < skeleton 30 < tracker 40);
/// every other thread (the y4m reader) and the launcher stay normal, but
/// the tracker's search thread, at idle priority on the free CPU.
/// Where real time may not be had, the launcher says so in one line and
/// everything runs normal. Seen failing with the y4m reader left at the
/// source's policy (it inherits it).
#[test]
fn the_stages_run_at_their_real_time_priorities_and_the_rest_stays_normal() {
    let (name, prefix) = names("rtprio");
    let dir = scratch_dir("rtprio");
    let mut args = run_args(&name, &prefix, &dir.join("report.json"));
    args.extend(
        [
            "--scheduling",
            "fifo",
            "--source",
            "y4m",
            "--width",
            "640",
            "--height",
            "480",
        ]
        .map(String::from),
    );
    let mut child = spawn_cmd(
        Command::new(bin("skelstream"))
            .args(&args)
            .stdin(Stdio::piped()),
    );
    let stdin = child.stdin.take();
    let deadline = Instant::now() + Duration::from_secs(60);
    let binaries = [
        ("skelstream-source", 10),
        ("skelstream-distmap", 20),
        ("skelstream-skeleton", 30),
        ("skelstream-tracker", 40),
    ];
    let pids: Vec<(u32, u32)> = loop {
        let found: Vec<_> = binaries
            .iter()
            .filter_map(|&(b, p)| child_running(child.id(), b).map(|pid| (pid, p)))
            .collect();
        // The source's reader thread is up once stdin is being read.
        if found.len() == 4 && threads(found[0].0).len() >= 2 {
            break found;
        }
        assert!(Instant::now() < deadline, "the stages did not start");
        std::thread::sleep(Duration::from_millis(50));
    };
    let rt = may_run_realtime();
    let name = |pid: u32, tid: u32| {
        std::fs::read_to_string(format!("/proc/{pid}/task/{tid}/comm")).unwrap_or_default()
    };
    // The distance map's helper (a second thread on the other CPU at
    // 640x480, where the stages share the last) works on the frame too:
    // it runs as the stage's main thread does.
    let distmap = pids[1].0;
    let helper = threads(distmap)
        .into_iter()
        .find(|&t| name(distmap, t).trim() == "distmap-helper");
    if skelstream_runtime::process::cpu_count() >= 2 {
        assert!(
            helper.is_some(),
            "no distmap-helper thread in {:?}",
            threads(distmap)
        );
    }
    // The tracker's search thread (with the y4m source's budget, on the
    // CPU no stage uses) runs at idle priority, under any policy.
    let tracker = pids[3].0;
    let search = threads(tracker)
        .into_iter()
        .find(|&t| name(tracker, t).trim() == "tracker-search");
    if skelstream_runtime::process::cpu_count() >= 2 {
        let search =
            search.unwrap_or_else(|| panic!("no tracker-search thread in {:?}", threads(tracker)));
        assert_eq!(
            scheduling(tracker, search).0,
            SCHED_IDLE,
            "the search thread"
        );
        // (/proc/TID is the thread's own.)
        assert_eq!(cpus_allowed(search), "0", "the search thread's CPUs");
    }
    for &(pid, priority) in &pids {
        for tid in threads(pid) {
            let (policy, prio) = scheduling(pid, tid);
            if Some(tid) == search {
                continue;
            }
            if (tid == pid || Some(tid) == helper) && rt {
                assert_eq!((policy, prio), (SCHED_FIFO, priority), "stage {pid}");
            } else {
                assert_eq!(policy, SCHED_OTHER, "thread {tid} of stage {pid}");
            }
        }
    }
    for tid in threads(child.id()) {
        assert_eq!(scheduling(child.id(), tid).0, SCHED_OTHER, "the launcher");
    }
    drop(stdin);
    signal(child.id(), libc::SIGTERM);
    let out = wait_with_timeout(child, TIMEOUT);
    assert!(out.status.success(), "{}", stderr(&out));
    if !rt {
        let err = stderr(&out);
        let said: Vec<_> = err
            .lines()
            .filter(|l| l.contains("RLIMIT_RTPRIO"))
            .collect();
        assert_eq!(said.len(), 1, "one line naming the limit: {err}");
    }
    assert!(leftovers(&prefix).is_empty(), "{:?}", leftovers(&prefix));
}

/// A stage that spins under SCHED_FIFO (the fixture, `spin-after=30`) is
/// stopped by the kernel once it has used `launcher.realtime_limit_ms`
/// of CPU without blocking, and restarted; the hang watchdog (5 s) never
/// has to act. Seen failing with the RLIMIT_RTTIME guard left out (the
/// watchdog found it hung after 5 s instead).
#[test]
fn a_spinning_real_time_stage_is_stopped_by_the_kernel_and_restarted() {
    if !may_run_realtime() {
        eprintln!("SCHED_FIFO is not permitted here: the guard cannot be exercised");
        return;
    }
    let dir = scratch_dir("rtspin");
    let (name, prefix) = names("rtspin");
    let config = dir.join("pipeline.toml");
    std::fs::write(
        &config,
        format!(
            "[pipeline]\nname = \"{name}\"\nipc_prefix = \"{prefix}\"\nfps = 100.0\nframes = 300\n\
             [launcher]\nscheduling = \"fifo\"\nrealtime_limit_ms = 100\nrequire_realtime = true\n\
             [launcher.stage.distmap]\nbinary = \"{}\"\n",
            bin("skelstream-fixture").display()
        ),
    )
    .unwrap();
    let report = dir.join("report.json");
    let observer = Recorder::start(&name, &prefix);
    let child = spawn_cmd(
        Command::new(bin("skelstream"))
            .args([
                "run",
                "--quiet",
                "--config",
                config.to_str().unwrap(),
                "--report",
            ])
            .arg(&report)
            .env("SKELSTREAM_FIXTURE", "spin-after=30"),
    );
    let out = wait_with_timeout(child, TIMEOUT);
    // The fixture publishes nothing: no pose, exit 1 saying so.
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let err = stderr(&out);
    let r = read_report(&report);
    observer.finish().assert_observed_but_unseen(&r);
    assert!(r.restarts["distmap"] >= 1, "{err}\n{r:?}");
    assert_eq!(r.hangs["distmap"], 0, "the kernel, not the watchdog: {err}");
    assert!(err.contains("stage distmap exited"), "{err}");
    assert!(leftovers(&prefix).is_empty(), "{:?}", leftovers(&prefix));
}

/// Kilobytes locked in memory by process `pid` (`VmLck`).
fn locked_kb(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix("VmLck:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

fn hot_path_faults(r: &skelstream_launcher::report::Report) -> u64 {
    r.stages.values().map(|s| s.page_faults).sum()
}

/// The real-time settings together (`--scheduling fifo --lock-memory
/// --require-realtime`, 150 synthetic frames at 60 fps): every stage has
/// its memory locked (`VmLck`) while it runs, the observer's counts agree
/// with the report (poses, drops, late poses), the source's clock
/// recorded its lateness once per frame it made, and the stages' working
/// threads took almost no page fault once ready: at most 10 in all; and
/// the same run with nothing prefaulted (`launcher.prefault = false`)
/// takes more than 40 times as many as it and as the default run
/// (prefaulted, not locked): about 1290 against 0–2 and 7–14 here. Seen
/// failing with `mlockall` left out (VmLck 0), with the prefault of the
/// shared memory made a no-op (the default run: 128 faults) and with the
/// jitter recorded twice per frame (300 for 150).
#[test]
fn with_the_real_time_settings_every_frame_is_counted_and_nothing_faults() {
    if !may_run_realtime() {
        eprintln!("SCHED_FIFO is not permitted here: the settings cannot be exercised");
        return;
    }
    let (name, prefix) = names("rtlock");
    let dir = scratch_dir("rtlock");
    let report = dir.join("report.json");
    let mut args = run_args(&name, &prefix, &report);
    let frames = ["--frames", "150", "--fps", "60"].map(String::from);
    args.extend(frames.iter().cloned());
    args.extend(
        [
            "--scheduling",
            "fifo",
            "--lock-memory",
            "--require-realtime",
        ]
        .map(String::from),
    );
    let observer = Recorder::start(&name, &prefix);
    let child = spawn_cmd(Command::new(bin("skelstream")).args(&args));
    let stages = [
        "skelstream-source",
        "skelstream-distmap",
        "skelstream-skeleton",
        "skelstream-tracker",
    ];
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut locked = vec![0u64; stages.len()];
    while locked.contains(&0) && Instant::now() < deadline {
        for (l, b) in locked.iter_mut().zip(stages) {
            if let Some(pid) = child_running(child.id(), b) {
                *l = (*l).max(locked_kb(pid));
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        !locked.contains(&0),
        "every stage locks its memory: {locked:?} kB"
    );
    let out = wait_with_timeout(child, TIMEOUT);
    assert!(out.status.success(), "{}", stderr(&out));
    let r = read_report(&report);
    observer.finish().assert_observed(&r);
    let jitter = r.deadline.clock_jitter;
    assert_eq!(jitter.frames, r.frames.published, "{:?}", r.deadline);
    assert!(jitter.p50_us <= jitter.p99_us && jitter.p99_us <= jitter.max_us);
    let faults = hot_path_faults(&r);
    assert!(leftovers(&prefix).is_empty(), "{:?}", leftovers(&prefix));

    // The same run with nothing prefaulted, for comparison.
    let (name, prefix) = names("rtnopf");
    let config = dir.join("noprefault.toml");
    std::fs::write(&config, "[launcher]\nprefault = false\n").unwrap();
    let mut args = run_args(&name, &prefix, &report);
    args.extend(frames.iter().cloned());
    args.extend(["--config".to_string(), config.display().to_string()]);
    run_ok(&args);
    let unprefaulted = hot_path_faults(&read_report(&report));
    assert!(leftovers(&prefix).is_empty(), "{:?}", leftovers(&prefix));
    // And as by default: prefaulted, not locked.
    let (name, prefix) = names("rtdeflt");
    let mut args = run_args(&name, &prefix, &report);
    args.extend(frames.iter().cloned());
    run_ok(&args);
    let prefaulted = hot_path_faults(&read_report(&report));
    assert!(
        faults <= 10 && unprefaulted > 40 * faults.max(prefaulted).max(1),
        "hot-path faults: {faults} prefaulted and locked, {prefaulted} prefaulted, \
         {unprefaulted} with nothing prefaulted"
    );
    assert!(leftovers(&prefix).is_empty(), "{:?}", leftovers(&prefix));
}

/// The CPUs a process may run on (`Cpus_allowed_list` of /proc).
fn cpus_allowed(pid: u32) -> String {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
        .unwrap_or("")
        .trim()
        .to_string()
}

/// At 1920×1080 the distance map runs on the first CPU and the other
/// stages on the last (one core no longer holds a real frame's work at
/// 60 fps; `default_cpu`); at 640×480 they all share the last. Read from
/// the running processes' affinity, so it checks that the stages pin
/// themselves as configured. Seen failing with the stages' pinning taken
/// out of `Stage::start` (every stage on "0-1").
#[test]
fn above_720p_the_distance_map_runs_on_a_cpu_of_its_own() {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let last = (cores - 1).to_string();
    for (w, h, distmap_cpu) in [("1920", "1080", "0"), ("640", "480", last.as_str())] {
        let (name, prefix) = names(&format!("cpus{w}"));
        let dir = scratch_dir(&format!("cpus{w}"));
        let report = dir.join("report.json");
        let mut args = run_args(&name, &prefix, &report);
        args.extend(
            [
                "--width", w, "--height", h, "--frames", "300", "--fps", "60",
            ]
            .map(String::from),
        );
        let launcher = spawn(&args);
        let mut seen = Vec::new();
        for (binary, want) in [
            ("skelstream-source", last.as_str()),
            ("skelstream-distmap", distmap_cpu),
            ("skelstream-skeleton", last.as_str()),
            ("skelstream-tracker", last.as_str()),
        ] {
            let pid = wait_for_child(launcher.id(), binary, Duration::from_secs(60));
            // A stage pins itself as it starts: wait for it (a little:
            // the run lasts 5 s).
            let pinned_by = Instant::now() + Duration::from_secs(2);
            let cpus = loop {
                let c = cpus_allowed(pid);
                if c == want || Instant::now() > pinned_by {
                    break c;
                }
                std::thread::sleep(Duration::from_millis(20));
            };
            seen.push(format!("{binary} on {cpus}"));
            assert_eq!(cpus, want, "{binary} at {w}x{h} ({cores} CPUs): {seen:?}");
        }
        let out = wait_with_timeout(launcher, TIMEOUT);
        assert!(out.status.success(), "{}", stderr(&out));
        assert_eq!(read_report(&report).frames.published, 300);
    }
}
