//! Process plumbing shared by the stages, the launcher and the clients,
//! written once: the pipeline config (built from the algorithm crates'
//! parameter types), the iceoryx2 node and topics with their QoS,
//! event-driven waiting and the stop signals, per-stage metrics with HDR
//! histograms, skeleton graphs to and from their message, CPU pinning and
//! a counting allocator.
//!
//! A stage's `main.rs` is `Stage::start`, its typed ports
//! ([`port::Input`], [`port::Output`]: publishing and taking a message are
//! written once, there), and `Stage::serve` with a closure that turns one
//! input sample into one output sample by the algorithm crate's step.

pub mod config;
pub mod ipc;
pub mod ledger;
pub mod logging;
pub mod metrics;
pub mod port;
pub mod pose_message;
pub mod process;
pub mod skeleton_message;
pub mod stage;
pub mod validate;

/// The one iceoryx2 of the workspace, for the stages' port types.
pub use iceoryx2;

pub use config::PipelineConfig;
pub use ipc::{Ipc, IpcError, Sv};
pub use stage::Stage;
