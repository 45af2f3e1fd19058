//! A fixture stage for the fault tests, in the role of the distance-map
//! worker: it takes frames like the real one and refuses each (it
//! publishes nothing), and
//! after `N` frames, as `SKELSTREAM_FIXTURE` says, it either hangs for good
//! (`hang-after=N`: no more metrics, deaf to SIGTERM) or aborts
//! (`crash-after=N`), or spins without blocking (`spin-after=N`).

use std::process::ExitCode;

use skelstream_protocol::StageId;
use skelstream_runtime::Stage;
use skelstream_runtime::port::{Frames, Input};

fn run(stage: &mut Stage) -> Result<(), String> {
    let spec = std::env::var("SKELSTREAM_FIXTURE").unwrap_or_default();
    let (mode, n) = spec
        .split_once('=')
        .and_then(|(m, n)| Some((m.to_string(), n.parse::<u64>().ok()?)))
        .ok_or_else(|| {
            format!(
                "SKELSTREAM_FIXTURE={spec:?}: expected hang-after=N, crash-after=N or spin-after=N"
            )
        })?;
    let input = Input::<Frames>::open(&stage.ipc).map_err(|e| e.to_string())?;
    // This incarnation's frames (the ledger's counts cover them all).
    let mut taken = 0;
    stage.serve(&input, |stage| {
        if let Some(f) = stage.newest(&input) {
            // Taken and not published: refused, so that it is accounted.
            stage.refuse(format_args!("fixture: frame {} swallowed", f.head().seq));
            taken += 1;
        }
        if taken >= n {
            match mode.as_str() {
                "crash-after" => std::process::abort(),
                // Runaway: busy forever, never blocking (under a real-time
                // policy, only RLIMIT_RTTIME stops it).
                "spin-after" => loop {
                    std::hint::spin_loop();
                },
                _ => loop {
                    // Hung: no metrics, no exit, whatever the signals.
                    std::thread::sleep(std::time::Duration::from_secs(3600));
                },
            }
        }
    });
    Ok(())
}

fn main() -> ExitCode {
    skelstream_runtime::stage::main(StageId::Distmap, run)
}
