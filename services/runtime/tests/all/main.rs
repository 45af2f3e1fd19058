//! The runtime crate's property tests, one binary (`no_alloc.rs` keeps its
//! own: its counting allocator is process-wide).

mod config_fuzz;
mod skeleton_message;
mod validate_fuzz;
