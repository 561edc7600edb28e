//! InLock visualisation in Rerun 0.36: the scene (beacon, emission cones, receiver, light rays,
//! trajectories, covariance), a top view and the time series of a recording or a live device,
//! with a default layout sent as a blueprint.
//!
//! - [`frame`]: plain data (scene geometry, one replay row per optical frame);
//! - [`log`]: logging it (columnar for replays, row by row for live streams);
//! - [`blueprint`]: the default layout;
//! - [`paths`]: the entity paths.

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
