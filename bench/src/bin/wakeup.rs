//! The floor every event-driven hop pays: one process waking another.
//! A pipe ping-pong between two processes, pinned to the same core or to
//! two cores, either back to back (busy) or after an idle gap like a frame
//! period (the pipeline's case). Prints JSON: one-way latency quantiles
//! (half the round trip), µs.
//!
//! `wakeup [--rounds N] [--gap-us G]`

use std::io::{Read, Write};
use std::process::{Command, Stdio};

use anyhow::{Context, Result};
use skelstream_runtime::process::{cpu_count, now_ns, pin_to_cpu};

fn echo(cpu: usize) -> Result<()> {
    pin_to_cpu(cpu)?;
    let (mut i, mut o) = (std::io::stdin().lock(), std::io::stdout().lock());
    let mut b = [0u8; 1];
    while i.read_exact(&mut b).is_ok() {
        o.write_all(&b)?;
        o.flush()?;
    }
    Ok(())
}

fn measure(
    exe: &std::path::Path,
    here: usize,
    there: usize,
    rounds: usize,
    gap_us: u64,
) -> Result<serde_json::Value> {
    pin_to_cpu(here)?;
    let mut child = Command::new(exe)
        .args(["--echo", &there.to_string()])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()?;
    let (mut to, mut from) = (
        child.stdin.take().context("stdin")?,
        child.stdout.take().context("stdout")?,
    );
    let mut v = Vec::with_capacity(rounds);
    let mut b = [7u8; 1];
    for k in 0..rounds + 50 {
        if gap_us > 0 {
            std::thread::sleep(std::time::Duration::from_micros(gap_us));
        }
        let t0 = now_ns();
        to.write_all(&b)?;
        from.read_exact(&mut b)?;
        if k >= 50 {
            v.push((now_ns() - t0) / 2);
        }
    }
    drop(to);
    child.wait()?;
    v.sort_unstable();
    let at = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize] as f64 / 1e3;
    Ok(serde_json::json!({"p50": at(0.5), "p90": at(0.9), "p99": at(0.99), "max": at(1.0)}))
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).is_some_and(|a| a == "--echo") {
        return echo(args[2].parse()?);
    }
    let get = |k: &str, d: u64| -> u64 {
        args.iter()
            .position(|a| a == k)
            .and_then(|i| args.get(i + 1)?.parse().ok())
            .unwrap_or(d)
    };
    let (rounds, gap) = (get("--rounds", 2000) as usize, get("--gap-us", 10_000));
    let exe = std::env::current_exe()?;
    let last = cpu_count() - 1;
    let mut out = serde_json::Map::new();
    for (name, a, b) in [("same_core", last, last), ("cross_core", 0, last)] {
        if name == "cross_core" && last == 0 {
            continue;
        }
        out.insert(format!("{name}_busy"), measure(&exe, a, b, rounds * 5, 0)?);
        out.insert(
            format!("{name}_after_{gap}us_idle"),
            measure(&exe, a, b, rounds, gap)?,
        );
    }
    println!("{}", serde_json::Value::Object(out));
    Ok(())
}
