//! The tracker crate's tests, one binary: IK solvers, tracking rendered
//! sequences through the real EDT and skeleton.

mod calibrate;
mod ik;
mod tracking;
