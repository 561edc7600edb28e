//! InLock visualisation in Rerun 0.36: the scene (beacon, emission cones, receiver, light rays,
//! trajectories, covariance), a top view and the time series of a recording or a live device,
//! with a default layout sent as a blueprint.
//!
//! - [`frame`]: plain data (scene geometry, one replay row per optical frame);
//! - [`log`]: logging it (columnar for replays, row by row for live streams);
//! - [`blueprint`]: the default layout;
//! - [`paths`]: the entity paths.
//!
//! Two views diagnose the optical measurements. "model innovation" (`/series/innovation`) is
//! `ln(V/V_model)` for LED1 at the estimated pose: it needs only an estimate, so it also works on
//! a device's recorded or live estimates. "filter update" (`/series/update`) plots what the
//! estimator's own update saw, from `inlock_core::Estimator::last_update` when a replay
//! re-estimates (paper mode; full mode does not report it yet, the device does not send it):
//! the NIS of the applied rows (`/series/update/nis`, χ² with as many degrees of freedom as
//! rows applied, 6 when all are usable, so about 6 on average for a consistent filter) and each
//! row's normalised innovation `ν/√S` against the prior (`/series/update/row/{r_A..g_C}`, about
//! N(0, 1) each; the rows are correlated through the prior, so their squares do not add up to
//! the NIS).

pub mod blueprint;
pub mod frame;
pub mod log;
pub mod paths;
pub mod replay;
pub mod synthetic;

pub use blueprint::{Extent, TIMELINE};
pub use frame::{LedSpec, ReferencePose, ReplayFrame, Scene};
pub use log::{LogOptions, LogStats, RowLogger, log_columns, log_static};

/// Rerun application id of everything InLock logs (the blueprint is keyed on it).
pub const APP_ID: &str = "inlock";
