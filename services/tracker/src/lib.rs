//! The tracker's core: planar articulated models, forward and inverse
//! kinematics, and tracking a model on skeleton graphs.
//!
//! | module | what |
//! |---|---|
//! | [`model`] | models from TOML, validation, presets (`arm2`, `arm3`, `arm6`, `stick-figure`) |
//! | [`kinematics`] | forward kinematics, the analytic Jacobian |
//! | [`solver`] | `pinv` with limits, `dls`, `transpose`, `ccd`, `analytic` |
//! | [`track`] | features of a skeleton graph, association (Hungarian), tracking from frame to frame |
//! | [`assign`] | optimal assignment |
//! | [`chains`] | generated chains and trees, for tests and benchmarks |

pub mod assign;
pub mod chains;
pub mod kinematics;
pub mod model;
pub mod solver;
pub mod track;

pub use kinematics::Point;
pub use model::{Model, ModelError};
pub use solver::{Config, Solution, Solver, SolverKind, Status, Target};
