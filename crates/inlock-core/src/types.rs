//! The estimator's inputs and outputs: the contract between `inlock-core` and everything that
//! feeds it (firmware, simulator, host replay) or reads it (wire, viewer).
//!
//! Conventions (MODEL.md §1): world {E} z up with the origin at the beacon, body {B} REP 103 with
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
    /// Saturated ADC channel seen by the firmware (device-side flag).
    pub const DEVICE_ADC_SATURATED: Health = Health(1 << 16);
    /// The IMU did not answer on I2C (device-side flag).
    pub const DEVICE_IMU_MISSING: Health = Health(1 << 17);
    /// An I2C transfer failed (device-side flag).
    pub const DEVICE_I2C_ERROR: Health = Health(1 << 18);
    /// The control loop overran its slot (device-side flag).
    pub const DEVICE_OVERRUN: Health = Health(1 << 19);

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
    /// Variance of the heading, rad².
    pub yaw_var_rad2: f32,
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
