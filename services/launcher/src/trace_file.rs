//! Per-frame traces for Perfetto (ui.perfetto.dev) and `chrome://tracing`:
//! the Chrome trace-event JSON (array form), written as poses and metrics
//! arrive, from the latency trace every pose carries.
//!
//! - One track (a trace "process") per stage, named `skelstream-<stage>`,
//!   labelled with the pids its process had (a restarted stage is a new
//!   pid). Its thread `work` holds one slice per frame, `frame <seq>`,
//!   from the stage's input received to its output published; its thread
//!   `input hop` one slice per frame from the upstream's publication to
//!   this stage's reception (the cost of the process boundary).
//! - A flow (arrow) per frame, id = seq, from its source slice through the
//!   distance map and skeleton to its tracker slice.
//! - Instant events: on a stage's `work` thread when its counters say it
//!   dropped inputs (overwritten before it read them), refused inputs, or
//!   (the source) made frames late, at the time of the metrics snapshot
//!   that said so, with the count; on the tracker's `work` thread, a pose
//!   later than the deadline after its capture; on the source's thread
//!   `lost frames`, each run of sequence numbers no pose came for.
//!
//! Times are CLOCK_MONOTONIC in microseconds, as the stamps are.

use std::io::{BufWriter, Write};
use std::path::Path;

use anyhow::{Context, Result};
use serde_json::json;
use skelstream_protocol::{Pose, STAGES, StageId, StageMetrics};

/// The `tid`s of a stage's track.
const WORK: u32 = 1;
const HOP: u32 = 2;
const LOST: u32 = 3;

/// A trace being written.
pub struct TraceFile {
    out: BufWriter<std::fs::File>,
    events: u64,
    /// Per stage: the pids seen, and the counters of its last snapshot
    /// (dropped, errors, late).
    pids: [Vec<u32>; STAGES],
    counters: [Option<[u64; 3]>; STAGES],
    /// The last pose: its seq and capture time.
    last: Option<(u64, u64)>,
    /// A pose later than this after its capture is late (0: no deadline).
    deadline_ns: u64,
    poses: u64,
}

fn pid(s: usize) -> u32 {
    s as u32 + 1
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

impl TraceFile {
    /// Creates `path`, with the tracks' names. `deadline_ns`: a pose later
    /// than that after its capture is marked late (0: none is).
    pub fn create(path: &Path, deadline_ns: u64) -> Result<TraceFile> {
        let f = std::fs::File::create(path)
            .with_context(|| format!("create the trace {}", path.display()))?;
        let mut t = TraceFile {
            out: BufWriter::new(f),
            events: 0,
            pids: Default::default(),
            counters: [None; STAGES],
            last: None,
            deadline_ns,
            poses: 0,
        };
        t.out.write_all(b"[\n")?;
        for s in StageId::STAGES {
            let p = pid(s.index());
            t.event(json!({"ph": "M", "name": "process_name", "pid": p,
                "args": {"name": format!("skelstream-{s}")}}))?;
            t.event(json!({"ph": "M", "name": "process_sort_index", "pid": p,
                "args": {"sort_index": p}}))?;
            t.event(
                json!({"ph": "M", "name": "thread_name", "pid": p, "tid": WORK,
                "args": {"name": "work"}}),
            )?;
            if s != StageId::Source {
                t.event(
                    json!({"ph": "M", "name": "thread_name", "pid": p, "tid": HOP,
                    "args": {"name": "input hop"}}),
                )?;
            }
        }
        t.event(
            json!({"ph": "M", "name": "thread_name", "pid": pid(0), "tid": LOST,
            "args": {"name": "lost frames"}}),
        )?;
        // Not a viewer's: the deadline late frames were measured against.
        t.event(
            json!({"ph": "M", "name": "skelstream_deadline", "pid": pid(STAGES - 1),
            "args": {"deadline_us": us(deadline_ns)}}),
        )?;
        Ok(t)
    }

    fn event(&mut self, e: serde_json::Value) -> Result<()> {
        if self.events > 0 {
            self.out.write_all(b",\n")?;
        }
        serde_json::to_writer(&mut self.out, &e)?;
        self.events += 1;
        Ok(())
    }

    /// The slices, hops and flow of one pose's frame; a run of frames with
    /// no pose since the last one; a late pose.
    pub fn on_pose(&mut self, p: &Pose) -> Result<()> {
        let (seq, t) = (p.head.seq, &p.head.trace);
        self.poses += 1;
        if let Some((last_seq, last_capture)) = self.last
            && seq > last_seq + 1
        {
            let (from, to) = (last_seq + 1, seq - 1);
            let ts = us(last_capture + t.capture_ns.saturating_sub(last_capture) / 2);
            self.event(
                json!({"ph": "i", "s": "t", "name": format!("no pose for frames {from}-{to}"),
                "cat": "lost", "pid": pid(0), "tid": LOST, "ts": ts,
                "args": {"first": from, "last": to, "count": to - from + 1}}),
            )?;
        }
        if self.last.is_none_or(|(s, _)| seq > s) {
            self.last = Some((seq, t.capture_ns));
        }
        let stamps = &t.stages;
        for (s, st) in stamps.iter().enumerate() {
            if st.published_ns == 0 {
                continue;
            }
            let (b, e) = (st.received_ns.min(st.published_ns), st.published_ns);
            self.event(
                json!({"ph": "X", "name": format!("frame {seq}"), "cat": "frame",
                "pid": pid(s), "tid": WORK, "ts": us(b), "dur": us(e - b),
                "args": {"seq": seq}}),
            )?;
            // The flow through this slice, bound at its middle.
            let ph = match s {
                0 => "s",
                _ if s + 1 == STAGES => "f",
                _ => "t",
            };
            self.event(
                json!({"ph": ph, "bp": "e", "id": seq, "name": "frame", "cat": "frame",
                "pid": pid(s), "tid": WORK, "ts": us(b + (e - b) / 2)}),
            )?;
            if s > 0 && stamps[s - 1].published_ns != 0 {
                let up = stamps[s - 1].published_ns;
                let r = st.received_ns.max(up);
                self.event(
                    json!({"ph": "X", "name": format!("hop {seq}"), "cat": "hop",
                    "pid": pid(s), "tid": HOP, "ts": us(up), "dur": us(r - up),
                    "args": {"seq": seq}}),
                )?;
            }
        }
        let end = stamps[STAGES - 1].published_ns;
        if self.deadline_ns > 0 && crate::monitor::late(t, self.deadline_ns) {
            self.event(
                json!({"ph": "i", "s": "t", "name": format!("late frame {seq}"),
                "cat": "late", "pid": pid(STAGES - 1), "tid": WORK, "ts": us(end),
                "args": {"seq": seq, "end_to_end_us": us(end - t.capture_ns),
                    "deadline_us": us(self.deadline_ns)}}),
            )?;
        }
        Ok(())
    }

    /// A stage's pid, and instants for the inputs it dropped or refused
    /// and the frames it made late since its last snapshot.
    pub fn on_metrics(&mut self, m: &StageMetrics) -> Result<()> {
        let s = m.stage as usize;
        if s >= STAGES {
            return Ok(());
        }
        if !self.pids[s].contains(&m.pid) {
            self.pids[s].push(m.pid);
            let label = self.pids[s]
                .iter()
                .map(|p| format!("pid {p}"))
                .collect::<Vec<_>>()
                .join(", then ");
            self.event(json!({"ph": "M", "name": "process_labels", "pid": pid(s),
                "args": {"labels": label}}))?;
        }
        let now = [m.dropped, m.errors, m.late];
        // A restarted process counts from its ledger: never less, unless
        // it is a new ledger; only increases are events.
        let before = self.counters[s].unwrap_or([0; 3]);
        for (k, what) in ["dropped", "refused", "late"].into_iter().enumerate() {
            if now[k] > before[k] {
                let n = now[k] - before[k];
                self.event(json!({"ph": "i", "s": "t", "name": format!("{what} {n}"),
                    "cat": what, "pid": pid(s), "tid": WORK, "ts": us(m.time_ns),
                    "args": {"count": n, "total": now[k]}}))?;
            }
        }
        self.counters[s] = Some(now);
        Ok(())
    }

    /// How many poses went into the trace.
    pub fn poses(&self) -> u64 {
        self.poses
    }

    /// Closes the array and flushes the file.
    pub fn finish(mut self) -> Result<()> {
        self.out.write_all(b"\n]\n")?;
        self.out.flush()?;
        Ok(())
    }
}
