//! The launcher of a skelstream pipeline: what `skelstream run` does
//! between reading its config and printing its report.
//!
//! | module | what |
//! |---|---|
//! | [`supervisor`] | restart, backoff, hang and give-up decisions: a pure state machine |
//! | [`monitor`] | the processes' metrics, poses against the ground truth, the Prometheus text |
//! | [`report`] | the typed run report (`--report FILE`), its summary |
//! | [`exclusive`] | one live pipeline per name and resource prefix (a kernel lock) |
//! | [`input`] | the frame size from the input (a y4m header, the first image) |
//! | [`launch`] | the child processes and the loop that runs them |
//! | [`trace_file`] | per-frame traces for Perfetto (Chrome trace-event JSON) |
//! | [`http`] | the HTTP endpoints' server (metrics, the viewer): axum on one thread |

pub mod exclusive;
pub mod http;
pub mod input;
pub mod launch;
pub mod monitor;
pub mod report;
pub mod supervisor;
pub mod trace_file;

pub use launch::{Options, Outcome, launch, realtime_or_normal};
pub use monitor::Monitor;
pub use report::Report;
