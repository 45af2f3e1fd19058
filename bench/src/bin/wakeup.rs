//! The floor every event-driven hop pays: one process waking another.
//! A pipe ping-pong between two processes, pinned to the same core or to
//! two cores, either back to back (busy) or after an idle gap like a frame
//! period (the pipeline's case): one-way latency quantiles (half the
//! round trip). Then one iceoryx2 hop alone, as the pipeline's stages make
//! it but without their work: a `u64` sample loaned, written and sent, the
//! event service's notifier notified, and the other process waking in
//! poll(2) on its listener's descriptor (`skelstream_runtime::stage::wait`),
//! draining it and receiving the sample, after the same idle gap: the
//! one-way latency from before the send to after the receive (one
//! CLOCK_MONOTONIC), and the sender's own time in `send` and in `notify`.
//! Prints JSON, µs.
//!
//! `wakeup [--rounds N] [--gap-us G]`

use std::io::{Read, Write};
use std::process::{Command, Stdio};

use anyhow::{Context, Result, bail};
use iceoryx2::prelude::*;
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
    Ok(quantiles(v))
}

/// p50, p90, p99 and max of `v` (ns), µs.
fn quantiles(mut v: Vec<u64>) -> serde_json::Value {
    v.sort_unstable();
    let at = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize] as f64 / 1e3;
    serde_json::json!({"p50": at(0.5), "p90": at(0.9), "p99": at(0.99), "max": at(1.0)})
}

/// Warm-up rounds left out of every measurement.
const WARMUP: usize = 50;

/// An iceoryx2 result as anyhow's (its errors are `Debug` only).
fn iox<T, E: std::fmt::Debug>(r: Result<T, E>) -> Result<T> {
    r.map_err(|e| anyhow::anyhow!("{e:?}"))
}

type PubSub =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, u64, ()>;
type Events = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// The node and the two iceoryx2 services (publish-subscribe of a `u64`
/// and its event) of one measurement, `id`: created by the sender, opened
/// by the receiver.
fn iox_services(id: &str, create: bool) -> Result<(Node<ipc::Service>, PubSub, Events)> {
    let node = iox(NodeBuilder::new().create::<ipc::Service>())?;
    let name = iox(ServiceName::new(&format!("skelstream-wakeup/{id}")))?;
    let ps = node.service_builder(&name).publish_subscribe::<u64>();
    let ps = if create {
        iox(ps.create())?
    } else {
        iox(ps.open())?
    };
    let event = node.service_builder(&name).event();
    let event = if create {
        iox(event.create())?
    } else {
        iox(event.open())?
    };
    Ok((node, ps, event))
}

/// The receiving side of the iceoryx2 hop, pinned to `cpu`: waits on the
/// listener, drains it and takes the samples until `u64::MAX` comes, then
/// prints the one-way latencies' quantiles.
fn iox_echo(cpu: usize, id: &str) -> Result<()> {
    pin_to_cpu(cpu)?;
    let (_node, ps, event) = iox_services(id, false)?;
    let subscriber = iox(ps.subscriber_builder().create())?;
    let listener = iox(event.listener_builder().create())?;
    println!("ready");
    std::io::stdout().flush()?;
    let mut v = Vec::new();
    loop {
        if skelstream_runtime::stage::wait(&[&listener], std::time::Duration::from_secs(10)) == 0 {
            bail!("no sample in 10 s");
        }
        let _ = listener.try_wait(|_| {});
        while let Some(s) = iox(subscriber.receive())? {
            let sent = *s.payload();
            if sent == u64::MAX {
                v.drain(..WARMUP.min(v.len()));
                println!("{}", quantiles(v));
                return Ok(());
            }
            v.push(now_ns() - sent);
        }
    }
}

/// One iceoryx2 hop from `here` to `there` after `gap_us` of idle, `rounds`
/// times: the one-way latency and the sender's `send` and `notify`.
fn iox_measure(
    exe: &std::path::Path,
    here: usize,
    there: usize,
    rounds: usize,
    gap_us: u64,
) -> Result<serde_json::Value> {
    pin_to_cpu(here)?;
    let id = format!("{}-{here}-{there}-{gap_us}", std::process::id());
    let (_node, ps, event) = iox_services(&id, true)?;
    let publisher = iox(ps.publisher_builder().create())?;
    let notifier = iox(event.notifier_builder().create())?;
    let mut child = Command::new(exe)
        .args(["--iox-echo", &there.to_string(), &id])
        .stdout(Stdio::piped())
        .spawn()?;
    let mut from = std::io::BufReader::new(child.stdout.take().context("stdout")?);
    let mut line = String::new();
    std::io::BufRead::read_line(&mut from, &mut line)?;
    if line.trim() != "ready" {
        bail!("the iceoryx2 echo did not start: {line:?}");
    }
    let (mut send, mut notify) = (Vec::with_capacity(rounds), Vec::with_capacity(rounds));
    // A sample of its send time, or `value` (the end marker).
    let hop = |value: Option<u64>| -> Result<(u64, u64)> {
        let t0 = now_ns();
        let sample = iox(publisher.loan_uninit())?.write_payload(value.unwrap_or(t0));
        iox(sample.send())?;
        let t1 = now_ns();
        iox(notifier.notify())?;
        Ok((t1 - t0, now_ns() - t1))
    };
    for k in 0..rounds + WARMUP {
        std::thread::sleep(std::time::Duration::from_micros(gap_us));
        let (s, n) = hop(None)?;
        if k >= WARMUP {
            send.push(s);
            notify.push(n);
        }
    }
    // Long enough for the last sample to be taken before the end marker.
    std::thread::sleep(std::time::Duration::from_millis(20));
    hop(Some(u64::MAX))?;
    line.clear();
    std::io::BufRead::read_line(&mut from, &mut line)?;
    if !child.wait()?.success() {
        bail!("the iceoryx2 echo failed");
    }
    let one_way: serde_json::Value = serde_json::from_str(line.trim())?;
    Ok(
        serde_json::json!({"one_way": one_way, "send": quantiles(send), "notify": quantiles(notify)}),
    )
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).is_some_and(|a| a == "--echo") {
        return echo(args[2].parse()?);
    }
    if args.get(1).is_some_and(|a| a == "--iox-echo") {
        return iox_echo(args[2].parse()?, &args[3]);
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
        out.insert(
            format!("iceoryx2_{name}_after_{gap}us_idle"),
            iox_measure(&exe, a, b, rounds, gap)?,
        );
    }
    println!("{}", serde_json::Value::Object(out));
    Ok(())
}
