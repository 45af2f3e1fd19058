//! What a user watches a pipeline with: its logs (`tracing`, one format,
//! `RUST_LOG`, `--log-format json`) and per-frame traces for Perfetto
//! (`run --trace`, `record --trace`), checked against the poses an
//! independent recorder saw and the run's report.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::{Command, Stdio};

use serde_json::Value;
use skelstream_tests::*;

const STAGES: [&str; 4] = ["source", "distmap", "skeleton", "tracker"];

/// The trace's events, which must be a JSON array.
fn events(path: &Path) -> Vec<Value> {
    let text = std::fs::read_to_string(path).expect("the trace was written");
    let v: Value = serde_json::from_str(&text).expect("the trace is JSON");
    v.as_array()
        .expect("the trace is an array of events")
        .clone()
}

/// What a trace holds, indexed: per stage's track (pid 1..4), the `work`
/// slices by seq ((ts, dur) in µs) and the `input hop` slices; the flow
/// events by id; instants by category.
#[derive(Default)]
struct Trace {
    names: BTreeMap<u64, String>,
    work: BTreeMap<(u64, u64), (f64, f64)>,
    hops: BTreeMap<(u64, u64), (f64, f64)>,
    flows: BTreeMap<u64, Vec<(String, u64, f64)>>,
    instants: BTreeMap<String, Vec<Value>>,
    deadline_us: f64,
}

fn index(events: &[Value]) -> Trace {
    let mut t = Trace::default();
    for e in events {
        let ph = e["ph"].as_str().expect("every event has a phase");
        let pid = e["pid"].as_u64().expect("every event has a pid");
        let f = |k: &str| e[k].as_f64().unwrap_or(f64::NAN);
        match ph {
            "M" if e["name"] == "process_name" => {
                t.names
                    .insert(pid, e["args"]["name"].as_str().unwrap().to_string());
            }
            "M" if e["name"] == "skelstream_deadline" => {
                t.deadline_us = e["args"]["deadline_us"].as_f64().unwrap();
            }
            "M" => {}
            "X" => {
                let seq = e["args"]["seq"].as_u64().expect("a slice has its seq");
                let map = match e["tid"].as_u64() {
                    Some(1) => &mut t.work,
                    Some(2) => &mut t.hops,
                    other => panic!("a slice on thread {other:?}"),
                };
                let prev = map.insert((pid, seq), (f("ts"), f("dur")));
                assert!(prev.is_none(), "two slices of frame {seq} on pid {pid}");
            }
            "s" | "t" | "f" => {
                let id = e["id"].as_u64().expect("a flow has an id");
                t.flows
                    .entry(id)
                    .or_default()
                    .push((ph.to_string(), pid, f("ts")));
            }
            "i" => t
                .instants
                .entry(e["cat"].as_str().unwrap().to_string())
                .or_default()
                .push(e.clone()),
            other => panic!("unexpected phase {other}: {e}"),
        }
    }
    t
}

impl Trace {
    /// Frame `seq` as a pose's trace shows it: four slices of the
    /// stages' compute times, the hops between them, one flow through
    /// them in order, each flow event inside its slice.
    fn check_frame(&self, seq: u64, latency_us: &Value) {
        let mut ends = Vec::new();
        for (i, stage) in STAGES.iter().enumerate() {
            let pid = i as u64 + 1;
            let &(ts, dur) = self
                .work
                .get(&(pid, seq))
                .unwrap_or_else(|| panic!("no {stage} slice of frame {seq}"));
            let want = latency_us[stage].as_f64().unwrap();
            assert!(
                (dur - want).abs() < 0.01,
                "frame {seq}: {stage} slice of {dur} µs, the pose says {want} µs"
            );
            if i > 0 {
                let &(hts, hdur) = self
                    .hops
                    .get(&(pid, seq))
                    .unwrap_or_else(|| panic!("no hop into {stage} of frame {seq}"));
                let up_end: f64 = ends[i - 1];
                assert!(
                    (hts - up_end).abs() < 0.01 && (hts + hdur - ts).abs() < 0.01,
                    "frame {seq}: the hop into {stage} ({hts} + {hdur}) does not join {up_end} to {ts}"
                );
            }
            ends.push(ts + dur);
        }
        let flow = self
            .flows
            .get(&seq)
            .unwrap_or_else(|| panic!("no flow of frame {seq}"));
        let phases: Vec<(&str, u64)> = flow.iter().map(|(p, pid, _)| (p.as_str(), *pid)).collect();
        assert_eq!(
            phases,
            [("s", 1), ("t", 2), ("t", 3), ("f", 4)],
            "frame {seq}: its flow"
        );
        for (_, pid, ts) in flow {
            let (b, d) = self.work[&(*pid, seq)];
            assert!(
                *ts >= b - 0.001 && *ts <= b + d + 0.001,
                "frame {seq}: a flow event at {ts} outside its slice on pid {pid} ({b} + {d})"
            );
        }
    }

    fn tracker_frames(&self) -> BTreeSet<u64> {
        self.work
            .keys()
            .filter(|(pid, _)| *pid == 4)
            .map(|&(_, seq)| seq)
            .collect()
    }

    fn instant_counts(&self, cat: &str) -> BTreeMap<u64, u64> {
        let mut by_pid = BTreeMap::new();
        for e in self.instants.get(cat).into_iter().flatten() {
            *by_pid.entry(e["pid"].as_u64().unwrap()).or_insert(0) +=
                e["args"]["count"].as_u64().unwrap();
        }
        by_pid
    }
}

fn poses_of(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .expect("the poses were written")
        .lines()
        .map(|l| serde_json::from_str(l).expect("a pose is JSON"))
        .collect()
}

/// `run --trace` and `record --trace` on one paced run: every pose the
/// recorder saw is in both traces with its stages' slices, hops and flow
/// as its latency trace says; the run's trace has every pose the report
/// counted, and its late frames are the report's; the recorder's deadline
/// is the frame period it measured.
#[test]
fn traces_for_perfetto_hold_every_frame_as_the_poses_say() {
    build_binaries();
    let dir = scratch_dir("trace-paced");
    let (name, prefix) = names("tracepaced");
    let report = dir.join("report.json");
    let run_trace = dir.join("run-trace.json");
    let mut args = run_args(&name, &prefix, &report);
    args.extend(
        [
            "--frames", "240", "--fps", "60", "--model", "arm3", "--trace",
        ]
        .map(String::from),
    );
    args.push(run_trace.display().to_string());
    let pipeline = spawn(&args);
    let (poses, rec_trace) = (dir.join("poses.jsonl"), dir.join("record-trace.json"));
    let record = skelstream(&[
        "record",
        "--pipeline",
        &name,
        "--ipc-prefix",
        &prefix,
        "--frames",
        "60",
        "-o",
        poses.to_str().unwrap(),
        "--trace",
        rec_trace.to_str().unwrap(),
    ]);
    assert!(record.status.success(), "{}", stderr(&record));
    let out = wait_with_timeout(pipeline, TIMEOUT);
    assert!(out.status.success(), "{}", stderr(&out));
    let r = read_report(&report);
    let recorded = poses_of(&poses);
    assert_eq!(recorded.len(), 60);

    let run = index(&events(&run_trace));
    for (i, s) in STAGES.iter().enumerate() {
        assert_eq!(run.names[&(i as u64 + 1)], format!("skelstream-{s}"));
    }
    for p in &recorded {
        run.check_frame(p["seq"].as_u64().unwrap(), &p["latency_us"]);
    }
    assert_eq!(
        run.tracker_frames().len() as u64,
        r.frames.poses,
        "the run's trace holds every pose the report counted"
    );
    let late = run.instants.get("late").map_or(0, Vec::len) as u64;
    assert_eq!(late, r.deadline.late_poses, "late frames: trace and report");

    let rec = index(&events(&rec_trace));
    let seqs: BTreeSet<u64> = recorded
        .iter()
        .map(|p| p["seq"].as_u64().unwrap())
        .collect();
    assert_eq!(
        rec.tracker_frames(),
        seqs,
        "the recorder's trace: its poses"
    );
    for p in &recorded {
        rec.check_frame(p["seq"].as_u64().unwrap(), &p["latency_us"]);
    }
    // Its deadline is the period it measured (60 fps), and a pose is
    // marked late exactly when its end to end exceeds it.
    let d = rec.deadline_us;
    assert!((d - 1e6 / 60.0).abs() < 200.0, "deadline {d} µs at 60 fps");
    let late: BTreeSet<u64> = rec
        .instants
        .get("late")
        .into_iter()
        .flatten()
        .map(|e| e["args"]["seq"].as_u64().unwrap())
        .collect();
    for p in &recorded {
        let seq = p["seq"].as_u64().unwrap();
        let e2e = p["latency_us"]["end_to_end"].as_f64().unwrap();
        assert_eq!(
            late.contains(&seq),
            e2e > d,
            "frame {seq}: {e2e} µs end to end, deadline {d}"
        );
    }
}

/// An overloaded run's trace: the inputs each stage dropped are its
/// instants, summed to what the report says the stage counted itself,
/// and every frame between the first and last pose either has a pose's
/// slices or is in exactly one `lost` run.
#[test]
fn an_overloaded_runs_trace_shows_where_frames_were_dropped() {
    build_binaries();
    let dir = scratch_dir("trace-overload");
    let (name, prefix) = names("traceover");
    let config = dir.join("pipeline.toml");
    std::fs::write(&config, "[distmap]\nmethod = \"danielsson\"\n").unwrap();
    let report = dir.join("report.json");
    let trace = dir.join("trace.json");
    let mut args = run_args(&name, &prefix, &report);
    args.extend(
        [
            "--config",
            config.to_str().unwrap(),
            "--frames",
            "1500",
            "--fps",
            "1000",
            "--trace",
            trace.to_str().unwrap(),
        ]
        .map(String::from),
    );
    let out = run_ok(&args);
    drop(out);
    let r = read_report(&report);
    let t = index(&events(&trace));
    let dropped = t.instant_counts("dropped");
    let mut any = 0;
    for (i, s) in STAGES.iter().enumerate().skip(1) {
        let seen = r.stages[*s].dropped_seen;
        any += seen;
        assert_eq!(
            dropped.get(&(i as u64 + 1)).copied().unwrap_or(0),
            seen,
            "{s}: dropped instants against the report"
        );
    }
    assert!(any > 100, "the run was overloaded: {:?}", r.frames);
    let posed = t.tracker_frames();
    let (first, last) = (*posed.first().unwrap(), *posed.last().unwrap());
    let mut covered: BTreeMap<u64, u32> = posed.iter().map(|&s| (s, 1)).collect();
    for e in t.instants.get("lost").into_iter().flatten() {
        for s in e["args"]["first"].as_u64().unwrap()..=e["args"]["last"].as_u64().unwrap() {
            *covered.entry(s).or_insert(0) += 1;
        }
    }
    for s in first..=last {
        assert_eq!(covered.get(&s), Some(&1), "frame {s}: posed or lost, once");
    }
    assert_eq!(covered.len() as u64, last - first + 1);
}

/// Every process logs through one subscriber: with `--log-format json`
/// every line on stderr of a run (launcher and stages) is a JSON object
/// with its time, level, process and pid, the stages say `ready` at
/// `info`, iceoryx2's events come through at `debug`; `RUST_LOG=warn`
/// keeps the `info` lines out, and the text format names the process and
/// its pid on each line.
#[test]
fn every_process_logs_one_format_filtered_by_rust_log() {
    build_binaries();
    let dir = scratch_dir("logging");
    let run = |tag: &str, format: Option<&str>, filter: &str| {
        let (name, prefix) = names(tag);
        let mut cmd = Command::new(bin("skelstream"));
        if let Some(f) = format {
            cmd.args(["--log-format", f]);
        }
        cmd.args(run_args(&name, &prefix, &dir.join(format!("{tag}.json"))))
            .args(["--frames", "30", "--fps", "100"])
            .env("RUST_LOG", filter)
            .env_remove("IOX2_LOG_LEVEL")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        let out = wait_with_timeout(spawn_cmd(&mut cmd), TIMEOUT);
        assert!(out.status.success(), "{}", stderr(&out));
        stderr(&out)
    };
    let text = run("logjson", Some("json"), "debug");
    let mut ready = BTreeSet::new();
    let mut iceoryx2 = 0;
    for line in text.lines() {
        let v: Value =
            serde_json::from_str(line).unwrap_or_else(|e| panic!("not a JSON line ({e}): {line}"));
        for k in ["timestamp", "level", "process", "pid", "target", "message"] {
            assert!(!v[k].is_null(), "no `{k}`: {line}");
        }
        assert!(v["timestamp"].as_str().unwrap().ends_with('Z'), "{line}");
        let process = v["process"].as_str().unwrap();
        assert!(process.starts_with("skelstream"), "{line}");
        if v["message"] == "ready" && v["level"] == "INFO" {
            assert!(v["pid"].as_u64().unwrap() > 0);
            ready.insert(process.to_string());
        }
        if v["target"].as_str().unwrap().starts_with("iceoryx2") {
            iceoryx2 += 1;
        }
    }
    let want: BTreeSet<String> = STAGES.iter().map(|s| format!("skelstream-{s}")).collect();
    assert_eq!(ready, want, "each stage said it was ready:\n{text}");
    assert!(
        iceoryx2 > 0,
        "iceoryx2's debug events reach the subscriber:\n{text}"
    );

    let quiet = run("logwarn", Some("json"), "warn");
    assert!(
        !quiet.contains("\"ready\""),
        "RUST_LOG=warn lets info through:\n{quiet}"
    );

    let plain = run("logtext", None, "info");
    // `<time>  INFO skelstream-<stage>[<pid>]: ready pipeline=... restarts=0`
    let mut ready = BTreeSet::new();
    for l in plain.lines().filter(|l| l.contains("]: ready ")) {
        let (head, _) = l.split_once("]: ").unwrap();
        let (who, pid) = head.rsplit_once('[').unwrap();
        assert!(pid.parse::<u32>().is_ok_and(|p| p > 0), "{l}");
        let (time, rest) = who.split_once(' ').unwrap();
        assert!(time.ends_with('Z') && time.contains('T'), "{l}");
        let (level, process) = rest.trim_start().split_once(' ').unwrap();
        assert_eq!(level, "INFO", "{l}");
        ready.insert(process.to_string());
    }
    assert_eq!(ready, want, "{plain}");
    // A bad filter is said, and the default used.
    let bad = run("logbad", None, "=x=");
    assert!(bad.contains("WARN") && bad.contains("RUST_LOG"), "{bad}");
}

fn threads(pid: u32) -> usize {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap()
        .lines()
        .find_map(|l| l.strip_prefix("Threads:"))
        .and_then(|n| n.trim().parse().ok())
        .unwrap()
}

/// The metrics endpoint beside clients that hold connections open and say
/// nothing (or half a request): a scrape is still answered at once, a
/// POST gets 405, and the launcher's threads do not grow with the
/// connections (no thread per client).
#[test]
fn the_metrics_endpoint_answers_beside_idle_clients_on_bounded_threads() {
    use std::io::Write;
    let dir = scratch_dir("metrics-idle");
    let (name, prefix) = names("metricsidle");
    let port = free_port();
    let mut args = run_args(&name, &prefix, &dir.join("report.json"));
    args.extend(["--metrics-addr".into(), format!("127.0.0.1:{port}")]);
    let observer = Recorder::poses_only(&name, &prefix);
    let child = spawn(&args);
    let pid = child.id();
    observer.wait_for_poses(10);
    assert!(http_get(port).is_some_and(|t| t.contains("skelstream_latency_seconds")));
    let before = threads(pid);
    let idle: Vec<std::net::TcpStream> = (0..40)
        .map(|i| {
            let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
            if i % 2 == 0 {
                s.write_all(b"GET /metrics HTTP/1.1\r\nHost:").unwrap();
            }
            s
        })
        .collect();
    std::thread::sleep(std::time::Duration::from_millis(500));
    // `http_get` waits 5 s at most.
    let text = http_get(port).expect("a scrape beside 40 idle clients");
    assert!(text.starts_with("HTTP/1.1 200"), "{text}");
    assert!(text.contains("skelstream_latency_seconds"), "{text}");
    let during = threads(pid);
    assert!(
        during <= before + 2,
        "threads grew from {before} to {during} with 40 idle connections"
    );
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.write_all(
        b"POST /metrics HTTP/1.1\r\nHost: x\r\nContent-Length: 0\r\nConnection: close\r\n\r\n",
    )
    .unwrap();
    let mut answer = String::new();
    use std::io::Read;
    s.read_to_string(&mut answer).unwrap();
    assert!(answer.starts_with("HTTP/1.1 405"), "{answer}");
    drop(idle);
    signal(pid, libc::SIGTERM);
    let out = wait_with_timeout(child, TIMEOUT);
    assert!(out.status.success(), "{}", stderr(&out));
    observer.finish();
}
