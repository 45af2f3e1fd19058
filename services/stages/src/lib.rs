//! The pipeline's stage processes, one module each: its `main` wires one
//! algorithm crate to its iceoryx2 ports. The binaries
//! (`skelstream-source`, `-distmap`, `-skeleton`, `-tracker`) are thin
//! files of the `skelstream` package (`clients/cli/src/bin/`), so that one
//! `cargo install --path clients/cli` installs every process `skelstream
//! run` starts.

pub mod distmap;
pub mod skeleton;
pub mod source;
pub mod tracker;
