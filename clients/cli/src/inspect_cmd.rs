//! `skelstream inspect`: the running pipelines of a resource prefix: their
//! services with publishers and subscribers, the nodes (alive or dead) and,
//! per stage, its rate and when it last showed a sign of life.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use anyhow::Result;
use skelstream_protocol::{STAGES, StageId, StageMetrics, Topic};
use skelstream_runtime::Ipc;
use skelstream_runtime::iceoryx2::node::NodeView;
use skelstream_runtime::iceoryx2::prelude::*;
use skelstream_runtime::iceoryx2::service::static_config::messaging_pattern::MessagingPattern;
use skelstream_runtime::ipc::iceoryx2_config;
use skelstream_runtime::process::now_ns;

#[derive(clap::Args)]
pub struct Args {
    /// The iceoryx2 resource prefix of the pipelines.
    #[arg(long, default_value = "iox2_")]
    ipc_prefix: String,
    /// Only this pipeline.
    #[arg(long)]
    pipeline: Option<String>,
    /// How long to watch the metrics to measure rates, ms (an idle stage
    /// shows itself at its heartbeat, a quarter of the hang timeout:
    /// 1.25 s by default).
    #[arg(long, default_value_t = 1500)]
    window_ms: u64,
    /// One JSON object instead of tables.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<()> {
    use crate::AfterStart;
    inspect(args).after_start()
}

fn inspect(args: Args) -> Result<()> {
    let config = iceoryx2_config(&args.ipc_prefix)?;
    // Services, grouped by pipeline (the part of the name before '/').
    let mut services: BTreeMap<String, Vec<(String, &'static str, usize)>> = BTreeMap::new();
    ipc::Service::list(&config, |s| {
        let name = s.static_details.name().to_string();
        let pattern = match s.static_details.messaging_pattern() {
            MessagingPattern::PublishSubscribe(_) => "publish-subscribe",
            MessagingPattern::Event(_) => "event",
            _ => "other",
        };
        let nodes = s.dynamic_details.as_ref().map_or(0, |d| d.nodes.len());
        if let Some((pipeline, topic)) = name.split_once('/')
            && args.pipeline.as_deref().is_none_or(|p| p == pipeline)
        {
            services.entry(pipeline.to_string()).or_default().push((
                topic.to_string(),
                pattern,
                nodes,
            ));
        }
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow::anyhow!("list the services: {e:?}"))?;
    let mut nodes = Vec::new();
    Node::<ipc::Service>::list(&config, |n| {
        let (state, details) = match &n {
            NodeState::Alive(v) => ("alive", v.details().clone()),
            NodeState::Dead(v) => ("dead", v.details().clone()),
            _ => ("unknown", None),
        };
        if let Some(d) = details {
            nodes.push((d.name().to_string(), d.process_id(), state));
        }
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow::anyhow!("list the nodes: {e:?}"))?;
    let mut out = serde_json::Map::new();
    for (pipeline, topics) in &services {
        let mut ipc = Ipc::new(
            pipeline,
            &format!("inspect{}", std::process::id()),
            &args.ipc_prefix,
        )?;
        // Only look: open what exists, create nothing.
        ipc.create = false;
        let count = |topic: Topic| -> (usize, usize) {
            let port = |f: &dyn Fn() -> Option<(usize, usize)>| f().unwrap_or((0, 0));
            port(&|| match topic {
                Topic::Frames => ipc.frames().ok().map(|s| {
                    let d = s.dynamic_config();
                    (d.number_of_publishers(), d.number_of_subscribers())
                }),
                Topic::Camera => ipc.camera().ok().map(|s| {
                    let d = s.dynamic_config();
                    (d.number_of_publishers(), d.number_of_subscribers())
                }),
                Topic::Distmap => ipc.distmap().ok().map(|s| {
                    let d = s.dynamic_config();
                    (d.number_of_publishers(), d.number_of_subscribers())
                }),
                Topic::Skeleton => ipc.skeleton().ok().map(|s| {
                    let d = s.dynamic_config();
                    (d.number_of_publishers(), d.number_of_subscribers())
                }),
                Topic::Pose => ipc.pose().ok().map(|s| {
                    let d = s.dynamic_config();
                    (d.number_of_publishers(), d.number_of_subscribers())
                }),
                Topic::Truth => ipc.truth().ok().map(|s| {
                    let d = s.dynamic_config();
                    (d.number_of_publishers(), d.number_of_subscribers())
                }),
                Topic::Metrics => ipc.metrics().ok().map(|s| {
                    let d = s.dynamic_config();
                    (d.number_of_publishers(), d.number_of_subscribers())
                }),
            })
        };
        let known: Vec<serde_json::Value> = Topic::ALL
            .iter()
            .filter(|t| {
                topics
                    .iter()
                    .any(|(n, p, _)| n == t.name() && *p == "publish-subscribe")
            })
            .map(|&t| {
                let (p, s) = count(t);
                // Our own subscriber below is not counted yet.
                serde_json::json!({"topic": t.name(), "publishers": p, "subscribers": s})
            })
            .collect();
        // Rates: two snapshots of each stage, `window_ms` apart.
        let metrics = ipc.subscriber(&ipc.metrics()?)?;
        let mut first: [Option<StageMetrics>; STAGES] = [None; STAGES];
        let mut last = first;
        let start = Instant::now();
        while start.elapsed() < Duration::from_millis(args.window_ms) {
            while let Ok(Some(m)) = metrics.receive() {
                if let Some(slot) = first.get_mut(m.stage as usize) {
                    slot.get_or_insert(*m);
                    last[m.stage as usize] = Some(*m);
                }
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let now = now_ns();
        let stages: Vec<serde_json::Value> = (0..STAGES)
            .filter_map(|s| {
                let (a, b) = (first[s]?, last[s]?);
                let wall = b.wall_ns.saturating_sub(a.wall_ns) as f64;
                let rate = if a.pid == b.pid && wall > 0.0 {
                    (b.processed - a.processed) as f64 * 1e9 / wall
                } else {
                    0.0
                };
                Some(serde_json::json!({
                    "stage": StageId::ALL[s].name(), "pid": b.pid, "restarts": b.restarts,
                    "fps": rate, "processed": b.processed, "dropped": b.dropped, "errors": b.errors,
                    "last_seen_ms": now.saturating_sub(b.time_ns) as f64 / 1e6,
                }))
            })
            .collect();
        let node_list: Vec<serde_json::Value> = nodes
            .iter()
            .filter(|(n, _, _)| n.starts_with(&format!("{pipeline}.")) && !n.contains(".inspect"))
            .map(|(n, pid, st)| serde_json::json!({"node": n, "pid": pid, "state": st}))
            .collect();
        out.insert(
            pipeline.clone(),
            serde_json::json!({"services": known, "nodes": node_list, "stages": stages}),
        );
    }
    if args.json {
        println!("{}", serde_json::Value::Object(out));
        return Ok(());
    }
    if out.is_empty() {
        println!("no pipeline under resource prefix {}", args.ipc_prefix);
    }
    for (pipeline, v) in &out {
        println!("pipeline `{pipeline}` (prefix {})", args.ipc_prefix);
        println!(
            "  {:<10} {:>10} {:>11}",
            "topic", "publishers", "subscribers"
        );
        for s in v["services"].as_array().into_iter().flatten() {
            let n = |k: &str| s[k].as_u64().unwrap_or(0);
            println!(
                "  {:<10} {:>10} {:>11}",
                s["topic"].as_str().unwrap_or(""),
                n("publishers"),
                n("subscribers")
            );
        }
        println!(
            "  {:<9} {:>7} {:>3} {:>8} {:>10} {:>8} {:>7} {:>13}",
            "stage", "pid", "rst", "fps", "processed", "dropped", "errors", "last seen ms"
        );
        for s in v["stages"].as_array().into_iter().flatten() {
            let n = |k: &str| s[k].as_u64().unwrap_or(0);
            println!(
                "  {:<9} {:>7} {:>3} {:>8.1} {:>10} {:>8} {:>7} {:>13.0}",
                s["stage"].as_str().unwrap_or(""),
                n("pid"),
                n("restarts"),
                s["fps"].as_f64().unwrap_or(0.0),
                n("processed"),
                n("dropped"),
                n("errors"),
                s["last_seen_ms"].as_f64().unwrap_or(0.0)
            );
        }
        for n in v["nodes"].as_array().into_iter().flatten() {
            println!(
                "  node {} pid {} {}",
                n["node"].as_str().unwrap_or(""),
                n["pid"],
                n["state"].as_str().unwrap_or("")
            );
        }
    }
    Ok(())
}
