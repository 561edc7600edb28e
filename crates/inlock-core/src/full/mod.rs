//! Full mode: the beyond-paper estimator (docs/model.md §9, §10).
//!
//! Instead of the paper's per-photodiode polynomials and closed-form solvers, full mode feeds
//! the raw log amplitudes of every channel (3 photodiodes × 2 or 3 LEDs) through the physical
//! model of eq. 1 with calibrated parameters ([`model`], fitted by [`fit`]) into an EKF over
//! `[x, y, z, yaw, v_x, v_y, b_yaw]` ([`ekf`]). Height is estimated, roll and pitch come from a
//! complementary tilt filter ([`tilt`]) and enter the measurement model, the y sign follows from
//! the photodiode triangle used jointly plus the motion history, and every channel is gated
//! on its own so a saturated or occluded photodiode drops out alone. A lost beacon is
//! re-acquired by a multi-start solve ([`solve`]).
//!
//! Everything on the estimator path is f32 with `libm`, allocation-free and panic-free.

pub mod block_ekf;
pub mod carried;
pub mod config;
pub mod ekf;
pub mod estimator;
mod fault;
pub mod fit;
pub mod model;
mod pose_bias;
pub mod real;
pub mod shape;
pub mod solve;
pub mod tilt;
pub mod verdict;

#[cfg(test)]
mod reference;
#[cfg(test)]
mod tests;

pub use config::{FullConfig, ModelCalibration};
pub use estimator::{FullEstimator, FullStats};
pub use fit::{FitOptions, ModelFitError, ModelSample, ShapeOrders, fit_model};
pub use model::{LedModel, ModelParams};
pub use verdict::ModelVerdict;
