//! The estimator's inputs and outputs: the contract between `inlock-core` and everything that
//! feeds it (firmware, simulator, host replay) or reads it (wire, viewer).
//!
//! Conventions (docs/model.md §1): world {E} z up with the origin at the beacon, body {B} REP 103 with
//! the origin at photodiode A, quaternions Hamilton `[w, x, y, z]` body → world, microsecond
//! timestamps.

use serde::{Deserialize, Serialize};

/// Photodiodes on the receiver (A, B, C).
pub const PD_COUNT: usize = 3;
/// LEDs a beacon may have (the paper's two, plus the optional third of the beyond-paper beacon).
pub const MAX_LEDS: usize = 3;

/// One IMU sample in the body frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImuSample {
    /// Sample time, microseconds since the device started.
    pub t_us: u64,
    /// Angular rate about body x, y, z, rad/s.
    pub gyro_rad_s: [f32; 3],
    /// Specific force along body x, y, z, m/s² (about +9.81 on z when level and at rest).
    pub accel_m_s2: [f32; 3],
}

/// One optical frame: an amplitude per photodiode and LED.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OpticalFrame {
    /// Frame time (end of the last LED slot), microseconds since the device started.
    pub t_us: u64,
    /// Demodulated amplitude in volts, indexed `[photodiode][led]` (A, B, C; LED1, LED2, LED3).
    pub amplitude_v: [[f32; MAX_LEDS]; PD_COUNT],
    /// How many LEDs the beacon has (2 or 3); entries beyond it are ignored.
    pub led_count: u8,
}

/// Health and rejection flags, one bit each, as carried on the wire (`u32`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash, Serialize, Deserialize)]
pub struct Health(pub u32);

impl Health {
    /// The position filter has been initialised from the closed-form solvers.
    pub const INITIALISED: Health = Health(1 << 0);
    /// The last optical frame was not used: the state is the prediction only.
    pub const COASTING: Health = Health(1 << 1);
    /// A measurement held NaN or infinity.
    pub const REJECT_NON_FINITE: Health = Health(1 << 2);
    /// An amplitude was zero or negative (occluded photodiode, beacon off).
    pub const REJECT_NON_POSITIVE: Health = Health(1 << 3);
    /// An amplitude was at the ADC's full scale.
    pub const REJECT_SATURATED: Health = Health(1 << 4);
    /// The innovation failed the gate (Mahalanobis distance too large).
    pub const REJECT_GATE: Health = Health(1 << 5);
    /// The closed-form geometry was degenerate (singular system, negative discriminant).
    pub const REJECT_DEGENERATE: Health = Health(1 << 6);
    /// A timestamp went backwards; the sample was dropped.
    pub const TIME_BACKWARDS: Health = Health(1 << 7);
    /// A time step was larger than the configured maximum; the filter was re-initialised.
    pub const TIME_GAP: Health = Health(1 << 8);
    /// An IMU sample was out of range or non-finite and was dropped.
    pub const IMU_REJECTED: Health = Health(1 << 9);
    /// No IMU sample has arrived yet (attitude from optics only).
    pub const NO_IMU: Health = Health(1 << 10);
    /// Full mode was asked for but the calibration judged its physical model inadequate
    /// (`ModelCalibration::verdict`): the estimator runs paper mode instead.
    pub const MODEL_INADEQUATE: Health = Health(1 << 11);
    /// Saturated ADC channel seen by the firmware (device-side flag).
    pub const DEVICE_ADC_SATURATED: Health = Health(1 << 16);
    /// The IMU did not answer on I2C (device-side flag).
    pub const DEVICE_IMU_MISSING: Health = Health(1 << 17);
    /// An I2C transfer failed (device-side flag).
    pub const DEVICE_I2C_ERROR: Health = Health(1 << 18);
    /// The control loop overran its slot (device-side flag).
    pub const DEVICE_OVERRUN: Health = Health(1 << 19);
    /// The receiver is locked to the beacon's slots (device-side flag): its optical frames are
    /// the slots' settled means with each LED's measurement time, not the free-running slots'
    /// envelopes. The status frame's `lock_state` tells the states apart further (searching,
    /// tracking); firmware without the slot lock never sets this bit.
    pub const DEVICE_SLOT_LOCKED: Health = Health(1 << 20);

    /// True when every bit of `other` is set.
    pub const fn contains(self, other: Health) -> bool {
        self.0 & other.0 == other.0
    }
    /// Sets the bits of `other`.
    pub fn insert(&mut self, other: Health) {
        self.0 |= other.0;
    }
    /// Clears the bits of `other`.
    pub fn remove(&mut self, other: Health) {
        self.0 &= !other.0;
    }
}

impl core::ops::BitOr for Health {
    type Output = Health;
    fn bitor(self, rhs: Health) -> Health {
        Health(self.0 | rhs.0)
    }
}

/// The estimator's output after each optical frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// Time of the optical frame this estimate follows, microseconds.
    pub t_us: u64,
    /// Position of the body origin (photodiode A) in the world frame, m.
    pub position_m: [f32; 3],
    /// Velocity in the robot's own frame (forward, left), m/s.
    pub velocity_body_m_s: [f32; 2],
    /// Orientation body → world, Hamilton `[w, x, y, z]`.
    pub q_wxyz: [f32; 4],
    /// Covariance of `(x, y, z)`, row-major 3×3, m² (z row/column zero when height is known).
    pub position_cov_m2: [f32; 9],
    /// Variance of the heading, rad² (paper mode: the complementary filter's error model;
    /// full mode: the EKF's; [`crate::error_model::UNOBSERVED_VAR`] before the first heading).
    pub yaw_var_rad2: f32,
    /// Covariances of the heading with x and with y, m·rad (zero in paper mode, whose heading
    /// filter and position filter are separate).
    pub yaw_xy_cov_m_rad: [f32; 2],
    /// Variance of roll and of pitch each, rad², from the tilt filter's error model
    /// ([`crate::error_model::tilt_var_rad2`]); [`crate::error_model::UNOBSERVED_VAR`] before
    /// the first IMU sample.
    pub tilt_var_rad2: f32,
    /// Health and rejection flags.
    pub health: Health,
}

/// One input to the estimator, in arrival order (multi-rate: IMU at its rate, optics at theirs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Input {
    /// An IMU sample.
    Imu(ImuSample),
    /// An optical frame.
    Optical(OpticalFrame),
}

/// Most measurement rows one optical update can have (full mode: one log amplitude per
/// photodiode and LED; paper mode uses six: three ratios and three ranges).
pub const MAX_UPDATE_ROWS: usize = PD_COUNT * MAX_LEDS;

/// What a row of an optical update measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum UpdateRowKind {
    /// Paper mode's ratio `r_j = f_j(l_j)` (eq. 11), dimensionless.
    Ratio,
    /// Paper mode's range `g_j = tan²(θ_1j)` (eq. 27), dimensionless.
    Tan2,
    /// Full mode's log amplitude of LED `led` (0-based), ln V.
    LnAmplitude {
        /// LED index (0-based).
        led: u8,
    },
}

/// What happened to a row of an optical update.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum RowStatus {
    /// The measurement was not usable (bad amplitude); the row was not evaluated.
    Unused,
    /// Applied to the state.
    Applied,
    /// Rejected by the innovation gate.
    Gated,
    /// Skipped: non-finite values or a non-positive innovation variance.
    Invalid,
}

/// One row of an optical update.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UpdateRow {
    /// What the row measures.
    pub kind: UpdateRowKind,
    /// Photodiode (0 = A, 1 = B, 2 = C).
    pub pd: u8,
    /// Innovation against the prior, `z - h(X⁻)`, in the row's unit (NaN when `Unused`).
    pub innovation: f32,
    /// Its predicted variance `H P⁻ Hᵀ + R` (NaN when `Unused`). The rows share the prior, so
    /// they are correlated: the `innovation² / variance` of the rows do not add up to
    /// [`UpdateReport::nis`].
    pub variance: f32,
    /// This row's term of the joint NIS: `ν̃² / S̃` of the row processed after the rows before
    /// it (the sequential form of the update, the quantity the gate tests). NaN when `Unused`
    /// or `Invalid`.
    pub nis: f32,
    /// What happened to it.
    pub status: RowStatus,
}

/// The innovations of the last optical update, for consistency checks (NIS) and plots.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UpdateReport {
    /// Time of the optical frame, µs (the last frame's: a frame without an update has no
    /// report).
    pub t_us: u64,
    /// The rows in processing order (paper mode: r_A, r_B, r_C, g_A, g_B, g_C).
    pub rows: heapless::Vec<UpdateRow, MAX_UPDATE_ROWS>,
    /// Normalised innovation squared of the applied rows jointly, `νᵀ S⁻¹ ν` (the sum of the
    /// applied rows' [`UpdateRow::nis`]); χ² with [`UpdateReport::dof`] degrees of freedom
    /// when the filter is consistent.
    pub nis: f32,
    /// Degrees of freedom of `nis`: the number of applied rows.
    pub dof: u8,
}

impl UpdateReport {
    /// `nis / dof` (1 on average for a consistent filter); `None` when no row was applied.
    pub fn nis_per_dof(&self) -> Option<f32> {
        (self.dof > 0).then(|| self.nis / self.dof as f32)
    }
}
