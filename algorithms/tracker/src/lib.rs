//! The tracker's core: inverse kinematics and tracking an articulated
//! model (the `skelstream-model` crate) on skeleton graphs.
//!
//! | module | what |
//! |---|---|
//! | [`solver`] | `pinv` with limits, `dls`, `transpose`, `ccd`, `analytic` |
//! | [`track`] | features of a skeleton graph, association (Hungarian), tracking from frame to frame |
//! | [`assign`] | optimal assignment |
//! | [`budget`] | the margin kept from a per-frame budget after a fit cut at its deadline, learned from the frames cut |
//! | [`silhouette`] | the silhouette term: the model's capsules fitted to the outline read from the distance map |
//! | [`search_thread`] | the recovery search after a gap, whole, on a second thread beside a budgeted tracker |
//! | [`walk`] | a serial chain laid along its skeleton from its base: a pose from the frame alone, tried first after a loss and in the search |
//! | [`calibrate`] | the model's scale from the skeletons of the first frames, refined while tracking |
//! | [`chains`] | generated chains and trees, for tests and benchmarks |
//! | [`rendered`] | a model drawn, through the EDT and the skeleton: the frames of the tracking tests |

pub mod ambiguity;
pub mod assign;
pub mod budget;
pub mod calibrate;
pub mod chains;
pub mod curves;
pub mod rendered;
pub mod search_thread;
pub mod silhouette;
pub mod solver;
pub mod track;
pub mod walk;

pub use solver::{Config, Solution, Solver, SolverKind, Status, Target};
