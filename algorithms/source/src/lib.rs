//! Frame sources, as pure functions, and their parameters ([`params`]);
//! the process around them is `services/stages/src/bin/source.rs`.
//!
//! - [`synthetic`]: a preset model rendered with thick limbs drawn as
//!   capsules, so that the medial axis of a limb ends at its end point,
//!   deformable (limb widths varying over time, optional boundary noise),
//!   moving along a smooth trajectory inside its joint limits; the first
//!   frame is the model's initial pose. Deterministic for a given seed.
//! - [`images`]: the files of an image sequence, in name order.
//! - [`y4m`]: YUV4MPEG2 streams (luma plane).
//! - [`silhouette`]: gray to binary, by a fixed threshold or Otsu's.
//! - [`background`]: a per-pixel background model for a fixed camera.
//! - [`cleanup`]: opening, closing, holes filled, small components
//!   removed, an ignore mask.
//! - [`segment`]: one frame size's segmentation, the method then the
//!   clean-up, into the caller's mask.
//! - [`appearance`]: the synthetic figure as a camera sees it.

pub mod appearance;
pub mod background;
pub mod cleanup;
pub mod images;
pub mod params;
pub mod segment;
pub mod silhouette;
pub mod synthetic;
pub mod y4m;

pub use params::{Appearance, CleanupParams, Motion, Params, Silhouette, SourceKind, Threshold};
