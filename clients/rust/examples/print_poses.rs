//! Prints the poses of a running pipeline as they come:
//! `cargo run --release -p skelstream-client --example print_poses -- [PIPELINE] [PREFIX]`

use std::time::Duration;

use skelstream_client::{Client, skelstream_protocol};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let name = args.next().unwrap_or_else(|| "skelstream".into());
    let prefix = args.next().unwrap_or_else(|| "iox2_".into());
    let client = Client::connect(&name, &prefix)?;
    let mut poses = client.poses()?;
    loop {
        match poses.next(Duration::from_secs(5))? {
            Some(p) => {
                let latency_us = (p.head.trace.stages
                    [skelstream_protocol::StageId::Tracker.index()]
                .published_ns
                    - p.head.trace.capture_ns) as f64
                    / 1e3;
                println!(
                    "frame {:>6} {} status {} residual {:.2} px, {:.0} µs after capture: {:?}",
                    p.head.seq,
                    skelstream_protocol::model_name(&p),
                    p.status,
                    p.residual,
                    latency_us,
                    &p.params[..p.dof as usize]
                );
            }
            None => eprintln!("no pose for 5 s (is pipeline `{name}` running?)"),
        }
    }
}
