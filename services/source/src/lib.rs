//! Frame sources, as pure functions (the process around them comes with
//! the pipeline).
//!
//! [`synthetic`]: a preset model rendered with thick limbs drawn as
//! capsules, so that the medial axis of a limb ends at its end point,
//! deformable (limb widths varying over time, optional boundary noise),
//! moving along a smooth trajectory inside its joint limits; the first frame
//! is the model's initial pose. Deterministic for a given seed.

pub mod synthetic;
