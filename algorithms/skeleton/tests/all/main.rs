//! The skeleton crate's tests, one binary: invariants on random shapes,
//! hand-made shapes, the Reeb graph, classification.

mod budget;
mod classify;
mod common;
mod reeb;
mod skeleton;
