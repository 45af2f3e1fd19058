//! `skelstream`: a thin command line over the stage libraries.

mod classify_cmd;
mod demo_cmd;
mod distmap_cmd;
mod draw;
mod ik_cmd;
mod imageio;
mod inspect_cmd;
mod record_cmd;
mod reeb_cmd;
mod replay_cmd;
mod run_cmd;
mod skeleton_cmd;
mod top_cmd;
mod viewer_cmd;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "skelstream",
    version,
    about = "Real-time tracking of articulated shapes"
)]
struct Cli {
    /// How log lines are written (stderr): text, or one JSON object per
    /// line for log shippers. The processes `run` starts write the same.
    /// `RUST_LOG` filters them (default `info`).
    #[arg(long, global = true, value_enum, value_name = "FORMAT")]
    log_format: Option<LogFormatArg>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum LogFormatArg {
    /// time, level, process[pid]: message fields
    Text,
    /// one JSON object per line
    Json,
}

#[derive(Subcommand)]
enum Command {
    /// Run the pipeline: the four stages as processes over shared memory
    /// (by default the synthetic source until Ctrl-C, with a status line).
    Run(run_cmd::Args),
    /// A live view of a running pipeline's metrics.
    Top(top_cmd::Args),
    /// Record a running pipeline: poses as JSON Lines, an annotated GIF or
    /// PNG frames.
    Record(record_cmd::Args),
    /// Feed a recording (silhouettes, or poses drawn again) through a
    /// pipeline, in lock step by default: a deterministic re-run.
    Replay(replay_cmd::Args),
    /// A live web view of a running pipeline: annotated frames and latency
    /// histograms.
    Viewer(viewer_cmd::Args),
    /// Bridge a pipeline onto Zenoh: poses, skeletons and metrics out,
    /// remote frames in (runs `skelstream-bridge`; `--help` shows its
    /// flags).
    #[command(disable_help_flag = true)]
    Bridge {
        /// `skelstream-bridge`'s flags (`skelstream bridge --help`).
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
    /// The memory layout of every message (JSON), for other languages'
    /// mirrors.
    ProtocolLayout,
    /// The running pipelines: services, publishers and subscribers, nodes,
    /// stage rates and last-seen times.
    Inspect(inspect_cmd::Args),
    /// Distance map of an image file's silhouette.
    Distmap(distmap_cmd::Args),
    /// Skeleton and skeleton graph of an image file's silhouette.
    Skeleton(skeleton_cmd::Args),
    /// Reeb graph (horizontal slices) of an image file's silhouette.
    Reeb(reeb_cmd::Args),
    /// Classify shapes by their Reeb graphs (nearest neighbour).
    Classify(classify_cmd::Args),
    /// Inverse kinematics: JSON Lines of targets in, of solutions out.
    Ik(ik_cmd::Args),
    /// The four stages in one process on the synthetic source: latency and
    /// accuracy against the ground truth.
    Demo(demo_cmd::Args),
    /// A shell completion script on stdout (e.g. `skelstream completions
    /// bash > ~/.local/share/bash-completion/completions/skelstream`).
    Completions {
        /// The shell.
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
}

/// The exit-code rule of every command and process: 2 when refused
/// before any work starts (a bad flag, config or input file, a pipeline
/// name or address already taken, real-time scheduling required but
/// denied), 1 when something fails after the start (a stage cannot
/// start, a crash loop, a run that processed no frame, a pipeline that
/// went away, no pose in time), 0 otherwise, Ctrl-C included. An error
/// is a refusal unless it is [`Failed`].
#[derive(Debug, thiserror::Error)]
#[error("{0:#}")]
pub struct Failed(pub anyhow::Error);

/// A child's exit code, passed on (it said why itself).
#[derive(Debug, thiserror::Error)]
#[error("exited with {0}")]
struct Exited(u8);

/// Marks the errors of a command's work, once its arguments and inputs
/// were accepted, as failures (exit 1).
pub trait AfterStart<T> {
    fn after_start(self) -> anyhow::Result<T>;
}

impl<T, E: Into<anyhow::Error>> AfterStart<T> for Result<T, E> {
    fn after_start(self) -> anyhow::Result<T> {
        self.map_err(|e| anyhow::Error::new(Failed(e.into())))
    }
}

/// Which running pipeline a client command talks to.
#[derive(clap::Args, Clone)]
pub struct PipelineArgs {
    /// The pipeline's name.
    #[arg(long, default_value = "skelstream")]
    pub pipeline: String,
    /// The pipeline's iceoryx2 resource prefix.
    #[arg(long, default_value = "iox2_")]
    pub ipc_prefix: String,
}

impl PipelineArgs {
    /// A client of the pipeline, once it is up (30 s at most).
    pub fn client(&self) -> anyhow::Result<skelstream_client::Client> {
        Ok(skelstream_client::Client::connect_when_ready(
            &self.pipeline,
            &self.ipc_prefix,
            std::time::Duration::from_secs(30),
        )?)
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        // --help and --version.
        Err(e) if !e.use_stderr() => {
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
        // One line, like every other error: what was wrong and what is
        // accepted (clap's own text, its usage and hint lines left out).
        Err(e) => {
            skelstream_runtime::logging::init("skelstream");
            tracing::error!("{}", skelstream_runtime::logging::one_line(&e.to_string()));
            return ExitCode::from(2);
        }
    };
    if let Some(f) = cli.log_format {
        let f = match f {
            LogFormatArg::Text => skelstream_runtime::logging::LogFormat::Text,
            LogFormatArg::Json => skelstream_runtime::logging::LogFormat::Json,
        };
        // SAFETY: no other thread has started yet (clap's parsing starts
        // none); the processes `run` starts inherit the variable.
        unsafe { std::env::set_var(skelstream_runtime::logging::FORMAT_VAR, f.name()) };
    }
    skelstream_runtime::logging::init("skelstream");
    let result = match cli.command {
        Command::Run(args) => run_cmd::run(args),
        Command::Top(args) => top_cmd::run(args),
        Command::Inspect(args) => inspect_cmd::run(args),
        Command::Record(args) => record_cmd::run(args),
        Command::Replay(args) => replay_cmd::run(args),
        Command::Viewer(args) => viewer_cmd::run(args),
        Command::Bridge { args } => (|| {
            let exe = std::env::current_exe()?;
            let bin = exe.with_file_name("skelstream-bridge");
            // Ctrl-C or SIGTERM stop the bridge (its own handlers: it
            // leaves cleanly, exit 0) and this wrapper waits for it.
            skelstream_runtime::stage::install_stop_handlers();
            let mut cmd = std::process::Command::new(&bin);
            cmd.args(&args);
            // A wrapper that is killed takes its bridge down with it
            // (the kernel sends it SIGTERM), as a launcher's stages.
            // SAFETY: prctl is async-signal-safe; nothing else runs
            // between fork and exec.
            unsafe {
                use std::os::unix::process::CommandExt;
                cmd.pre_exec(|| {
                    libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                    Ok(())
                });
            }
            let mut child = cmd
                .spawn()
                .map_err(|e| anyhow::anyhow!("start {}: {e}", bin.display()))?;
            let mut forwarded = false;
            let status = loop {
                if let Some(s) = child.try_wait()? {
                    break s;
                }
                if skelstream_runtime::stage::stop_requested() && !forwarded {
                    // SAFETY: kill(2) on our own child's pid.
                    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
                    forwarded = true;
                }
                // A wrapper's check, ten times a second (not a hot path).
                std::thread::sleep(std::time::Duration::from_millis(100));
            };
            // Its exit code is this command's (it said why itself).
            match status.code() {
                Some(0) => Ok(()),
                Some(c) => Err(anyhow::Error::new(Exited(c as u8))),
                None => Err(anyhow::Error::new(Failed(anyhow::anyhow!(
                    "skelstream-bridge ended by {status}"
                )))),
            }
        })(),
        Command::ProtocolLayout => {
            let types: serde_json::Map<String, serde_json::Value> = skelstream_protocol::layouts()
                .into_iter()
                .map(|t| {
                    let fields: serde_json::Map<String, serde_json::Value> = t
                        .fields
                        .into_iter()
                        .map(|f| {
                            (
                                f.name.to_string(),
                                serde_json::json!({"offset": f.offset, "type": f.ty}),
                            )
                        })
                        .collect();
                    (
                        t.type_name.to_string(),
                        serde_json::json!({"size": t.size, "fields": fields}),
                    )
                })
                .collect();
            let capacities: serde_json::Map<String, serde_json::Value> =
                skelstream_protocol::capacities()
                    .into_iter()
                    .map(|(k, v)| (k.to_string(), v.into()))
                    .collect();
            println!(
                "{}",
                serde_json::json!({"types": types, "capacities": capacities})
            );
            Ok(())
        }
        Command::Distmap(args) => distmap_cmd::run(args),
        Command::Skeleton(args) => skeleton_cmd::run(args),
        Command::Reeb(args) => reeb_cmd::run(args),
        Command::Classify(args) => classify_cmd::run(args),
        Command::Ik(args) => ik_cmd::run(args),
        Command::Demo(args) => demo_cmd::run(args),
        Command::Completions { shell } => {
            use clap::CommandFactory;
            clap_complete::generate(
                shell,
                &mut Cli::command(),
                "skelstream",
                &mut std::io::stdout(),
            );
            Ok(())
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            if let Some(Exited(c)) = e.downcast_ref::<Exited>() {
                return ExitCode::from(*c);
            }
            // One line: the error and its causes. A command that failed
            // after it started exits 1; anything refused before, 2.
            tracing::error!("{e:#}");
            match e.downcast_ref::<Failed>() {
                Some(_) => ExitCode::from(1),
                None => ExitCode::from(2),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// Every flag of every command says what it is for in `--help`.
    #[test]
    fn every_flag_has_a_help_line() {
        let mut missing = Vec::new();
        fn walk(c: &clap::Command, path: &str, missing: &mut Vec<String>) {
            for a in c.get_arguments() {
                let id = a.get_id().as_str();
                if id == "help" || id == "version" {
                    continue;
                }
                if a.get_help().is_none() && a.get_long_help().is_none() {
                    missing.push(format!("{path} {id}"));
                }
            }
            for s in c.get_subcommands() {
                walk(s, &format!("{path} {}", s.get_name()), missing);
            }
        }
        walk(&super::Cli::command(), "skelstream", &mut missing);
        assert!(missing.is_empty(), "flags without help: {missing:#?}");
    }
}
