//! Process-level tests: the real binaries over real iceoryx2, one test
//! binary for the crate (one link), a module per area.

mod bridge;
mod classify_cli;
mod cli;
mod client;
mod demo_cli;
mod distmap_cli;
mod faults;
mod ik_cli;
mod observability;
mod pipeline;
mod python_client;
mod realtime;
mod skeleton_cli;
