//! Entity paths of everything InLock logs (one place, so the blueprint, the tests and the
//! checks of `cargo xtask replay` agree).

/// 3D scene root (world frame, z up).
pub const WORLD: &str = "/world";
/// Beacon LEDs (points, labelled with their frequency).
pub const BEACON_LEDS: &str = "/world/beacon/leds";
/// LED emission axes (arrows).
pub const BEACON_AXES: &str = "/world/beacon/axes";
/// 1σ and 2σ emission cones (line strips down to the receiver plane).
pub const BEACON_CONES: &str = "/world/beacon/cones";
/// Floor grid at the receiver plane.
pub const FLOOR: &str = "/world/floor";
/// Robot transform from the estimate.
pub const ROBOT: &str = "/world/robot";
/// Receiver board outline under the robot transform.
pub const ROBOT_BOARD: &str = "/world/robot/board";
/// Photodiodes A, B, C under the robot transform.
pub const ROBOT_PDS: &str = "/world/robot/photodiodes";
/// Ghost robot transform from the reference.
pub const GHOST: &str = "/world/reference";
/// Ghost board outline.
pub const GHOST_BOARD: &str = "/world/reference/board";
/// Ghost photodiodes.
pub const GHOST_PDS: &str = "/world/reference/photodiodes";
/// Estimated trajectory (segments; the blueprint shows all of them up to the cursor).
pub const TRAJ_EST_3D: &str = "/world/trajectory/estimate";
/// Reference trajectory.
pub const TRAJ_REF_3D: &str = "/world/trajectory/reference";
/// Position covariance ellipse (2σ, in the receiver plane).
pub const COVARIANCE_3D: &str = "/world/covariance";
/// Light rays LED → photodiode coloured by amplitude.
pub const RAYS: &str = "/world/rays";

/// Top view root (2D).
pub const TOP: &str = "/top";
/// Map frame of the top view: carries the y flip so world +y points up on screen.
pub const TOP_MAP: &str = "/top/map";
/// Grid lines of the top view.
pub const TOP_GRID: &str = "/top/map/grid";
/// Beacon position in the top view.
pub const TOP_BEACON: &str = "/top/map/beacon";
/// Estimated trajectory, top view.
pub const TRAJ_EST_2D: &str = "/top/map/trajectory/estimate";
/// Reference trajectory, top view.
pub const TRAJ_REF_2D: &str = "/top/map/trajectory/reference";
/// Current estimated position, top view.
pub const TOP_ROBOT: &str = "/top/map/robot";
/// Current reference position, top view.
pub const TOP_GHOST: &str = "/top/map/reference";
/// Covariance ellipse, top view.
pub const COVARIANCE_2D: &str = "/top/map/covariance";

/// Time series: x.
pub const SERIES_X: &str = "/series/x";
/// Time series: y.
pub const SERIES_Y: &str = "/series/y";
/// Time series: heading.
pub const SERIES_HEADING: &str = "/series/heading";
/// Time series: errors (estimate − reference).
pub const SERIES_ERROR: &str = "/series/error";
/// Time series: amplitudes.
pub const SERIES_AMPLITUDE: &str = "/series/amplitude";
/// Time series: `l = ln(V2/V1)`.
pub const SERIES_L: &str = "/series/l";
/// Time series: model innovation `ln(V/V_model)` at the estimated pose (any estimate source).
pub const SERIES_INNOVATION: &str = "/series/innovation";
/// Time series: the filter update's NIS and normalised row innovations (`last_update`).
pub const SERIES_UPDATE: &str = "/series/update";
/// Time series: covariance trace.
pub const SERIES_COVARIANCE: &str = "/series/covariance";
/// Time series: health flags as events.
pub const SERIES_HEALTH: &str = "/series/health";
/// Text log of health transitions.
pub const EVENTS: &str = "/events/health";

/// Photodiode names, in the order of `amplitude_v`.
pub const PD_NAMES: [&str; 3] = ["A", "B", "C"];
