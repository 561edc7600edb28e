//! Full-mode configuration (filter tuning) and the physical-model calibration (fitted
//! parameters, noise model, residuals), both serde so they live in the TOML files of `data/`.

use serde::{Deserialize, Serialize};

use super::model::ModelParams;
use crate::types::{MAX_LEDS, PD_COUNT};

/// Tuning of the full-mode estimator. Every field has a default (serde `default`), so a config
/// file only names what it changes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FullConfig {
    /// Innovation gate on the normalised innovation squared of one log-amplitude channel
    /// (chi-square, 1 degree of freedom; 16 = 4 sigma).
    pub gate_nis: f32,
    /// Amplitudes at or above this are treated as saturated and dropped, V.
    pub saturation_v: f32,
    /// Amplitudes (after the offset) at or below this are treated as occluded and dropped, V.
    pub min_amplitude_v: f32,
    /// White-noise acceleration driving the forward velocity, m/s²/√Hz.
    pub accel_noise_m_s2: f32,
    /// Position of PD A relative to the robot's wheel-axle centre, robot frame (forward, left),
    /// m: with a differential drive PD A moves sideways at `yaw rate × forward offset`.
    pub mount_offset_m: [f32; 2],
    /// Stationary standard deviation of the beacon's common-mode relative gain (LED power
    /// drift), dimensionless; modelled as an Ornstein–Uhlenbeck process on `c = ln gain`.
    pub gain_drift_std: f32,
    /// Correlation time of that drift, s.
    pub gain_drift_tau_s: f32,
    /// Uncalibrated additive offset of each photodiode's amplitudes (demodulator offset that
    /// changes between runs), standard deviation in V: the prior of the offset states.
    pub offset_uncertainty_v: f32,
    /// Random walk of each photodiode's additive offset (an EKF state), V/√s.
    pub offset_walk_v: f32,
    /// The offset states are updated only this long after a (re-)initialisation, s.
    pub offset_learn_after_s: f32,
    /// Random walk of the horizontal position (model error), m/√s.
    pub position_noise_m: f32,
    /// Random walk of the height (floor unevenness, ramps beyond the tilt model), m/√s.
    pub height_noise_m: f32,
    /// Random walk of the heading (gyroscope noise), rad/√s.
    pub yaw_noise_rad: f32,
    /// Integral gain of the yaw-rate bias loop: each frame the bias moves by this times the
    /// heading correction the optical update applied, 1/s.
    pub yaw_bias_gain_per_s: f32,
    /// Model-error floor added to every channel's log-amplitude standard deviation, dimensionless.
    pub model_noise_ln: f32,
    /// Multiplier on the calibrated measurement standard deviation (accounts for correlated
    /// errors between channels that the sequential update treats as independent), dimensionless.
    pub noise_scale: f32,
    /// Use the tilt filter's roll and pitch in the measurement model (`false`: assume the
    /// receiver level, for floors flatter than the accelerometer's bias).
    pub use_imu_tilt: bool,
    /// Time constant of the accelerometer-bias estimate, s (the tilt filter removes the bias
    /// before every correction and learns it as the slow integral of the body-frame tilt, see
    /// [`super::tilt`]; a world-fixed slope turns with the robot and is not taken for bias);
    /// 0 = no bias removal.
    pub accel_bias_tau_s: f32,
    /// The tilt filter's roll and pitch are used only once the bias estimate has been learnt
    /// this long, s (before, the receiver is taken as level). Learning starts with the offsets,
    /// `offset_learn_after_s` after a (re-)initialisation, when the robot's own acceleration is
    /// known.
    pub accel_bias_min_average_s: f32,
    /// Tilts (after the bias removal) are scaled by `t² / (t² + t0²)` with this `t0`, rad: below
    /// the tilt filter's own error they are shrunk toward level; 0 = use them as they are.
    pub tilt_shrink_rad: f32,
    /// Tilt filter proportional gain, rad/s per unit error.
    pub tilt_kp: f32,
    /// Tilt filter integral (gyro bias) gain, rad/s² per unit error.
    pub tilt_ki: f32,
    /// A frame's mean accelerometer sample whose norm (after removing the robot's own
    /// acceleration) differs from g by more than this does not correct the tilt, m/s² (the first
    /// sample, which sets the tilt, is gated alike).
    pub accel_gate_m_s2: f32,
    /// Without any accepted channel for this long the filter re-initialises from a multi-start
    /// solve when the beacon is seen again, s.
    pub lost_timeout_s: f32,
    /// After this many consecutive frames in which more than half the valid channels fail the gate
    /// the filter re-initialises (it has lost track).
    pub reinit_gated_frames: u16,
    /// Optical frames further apart than this restart the filter, s.
    pub max_dt_s: f32,
    /// Time of each LED's measurement relative to the frame timestamp, s (negative = earlier;
    /// with time multiplexing LED1's slot precedes LED2's; zero for frequency division).
    pub led_time_offset_s: [f32; MAX_LEDS],
    /// A multi-start solution is accepted when its RMS normalised residual is at most this.
    pub init_max_rms: f32,
    /// Initial standard deviation of the velocity after a (re-)initialisation, m/s.
    pub init_velocity_sigma_m_s: f32,
}

impl Default for FullConfig {
    fn default() -> Self {
        FullConfig {
            gate_nis: 16.0,
            saturation_v: 3.25,
            min_amplitude_v: 0.01,
            accel_noise_m_s2: 0.5,
            mount_offset_m: [0.0, 0.0],
            gain_drift_std: 0.06,
            gain_drift_tau_s: 5.0,
            offset_uncertainty_v: 0.002,
            offset_walk_v: 1e-5,
            offset_learn_after_s: 0.5,
            position_noise_m: 0.002,
            height_noise_m: 0.002,
            yaw_noise_rad: 0.003,
            yaw_bias_gain_per_s: 3.0,
            model_noise_ln: 0.003,
            noise_scale: 1.0,
            use_imu_tilt: true,
            accel_bias_tau_s: 3.0,
            accel_bias_min_average_s: 10.0,
            tilt_shrink_rad: 0.02,
            tilt_kp: 1.0,
            tilt_ki: 0.02,
            accel_gate_m_s2: 1.0,
            lost_timeout_s: 0.5,
            reinit_gated_frames: 10,
            max_dt_s: 1.0,
            led_time_offset_s: [0.0; MAX_LEDS],
            init_max_rms: 4.0,
            init_velocity_sigma_m_s: 0.3,
        }
    }
}

impl FullConfig {
    /// Every field finite and in its range (gates, noise terms, gains and times positive or
    /// non-negative as they must be: a NaN or infinite setting would reach the filter's
    /// arithmetic unchecked). Called by [`crate::Config::validate`].
    pub fn validate(&self) -> Result<(), crate::config::InvalidField> {
        use crate::config::{check, nonneg, pos};
        for (v, field) in [
            (self.gate_nis, "full.gate_nis"),
            (self.saturation_v, "full.saturation_v"),
            (self.gain_drift_tau_s, "full.gain_drift_tau_s"),
            (self.noise_scale, "full.noise_scale"),
            (self.accel_gate_m_s2, "full.accel_gate_m_s2"),
            (self.lost_timeout_s, "full.lost_timeout_s"),
            (self.max_dt_s, "full.max_dt_s"),
            (self.init_max_rms, "full.init_max_rms"),
            (self.init_velocity_sigma_m_s, "full.init_velocity_sigma_m_s"),
        ] {
            check(pos(v), field, "a positive finite number")?;
        }
        for (v, field) in [
            (self.min_amplitude_v, "full.min_amplitude_v"),
            (self.accel_noise_m_s2, "full.accel_noise_m_s2"),
            (self.gain_drift_std, "full.gain_drift_std"),
            (self.offset_uncertainty_v, "full.offset_uncertainty_v"),
            (self.offset_walk_v, "full.offset_walk_v"),
            (self.position_noise_m, "full.position_noise_m"),
            (self.height_noise_m, "full.height_noise_m"),
            (self.yaw_noise_rad, "full.yaw_noise_rad"),
            (self.yaw_bias_gain_per_s, "full.yaw_bias_gain_per_s"),
            (self.model_noise_ln, "full.model_noise_ln"),
            (self.accel_bias_tau_s, "full.accel_bias_tau_s"),
            (self.tilt_shrink_rad, "full.tilt_shrink_rad"),
            (self.tilt_kp, "full.tilt_kp"),
            (self.tilt_ki, "full.tilt_ki"),
        ] {
            check(nonneg(v), field, "a finite number >= 0")?;
        }
        // Learning delays may be infinite (never learn), not NaN or negative.
        for (v, field) in [
            (self.offset_learn_after_s, "full.offset_learn_after_s"),
            (
                self.accel_bias_min_average_s,
                "full.accel_bias_min_average_s",
            ),
        ] {
            check(v >= 0.0, field, "a time >= 0 in s (inf: never)")?;
        }
        check(
            self.mount_offset_m
                .iter()
                .chain(self.led_time_offset_s.iter())
                .all(|v| v.is_finite()),
            "full.mount_offset_m / full.led_time_offset_s",
            "finite values",
        )
    }
}

/// Each LED's measurement time from a frame's own slot end times, when they say it: time
/// multiplexing with two or more LEDs whose last slot ends after the first (the lock's frames, the
/// twin's, and a free-running receiver's when it found each LED in its own slot). `None`
/// otherwise (one LED, frequency division, or a free-running frame whose LEDs' best windows came
/// out of order): the configured fixed offsets then stand.
pub fn stamped_led_times(
    t_us: u64,
    slot_end_us: [u64; MAX_LEDS],
    led_count: u8,
) -> Option<[f32; MAX_LEDS]> {
    let n = usize::from(led_count).min(MAX_LEDS);
    (n >= 2 && slot_end_us[n - 1] > slot_end_us[0])
        .then(|| led_time_offsets(t_us, slot_end_us, led_count))
}

/// The measurement time of each LED relative to its frame's timestamp, s, from one frame's slot
/// end times, µs (time multiplexing: the middle of each LED's slot; zeros under frequency
/// division): what [`FullConfig::led_time_offset_s`] is set to for a recording or a device.
/// Configuration-time code (f64 for exact microsecond arithmetic), not on the estimator path.
pub fn led_time_offsets(t_us: u64, slot_end_us: [u64; MAX_LEDS], led_count: u8) -> [f32; MAX_LEDS] {
    let n = usize::from(led_count).clamp(1, MAX_LEDS);
    let slot_us = if n >= 2 && slot_end_us[n - 1] > slot_end_us[0] {
        (slot_end_us[n - 1] - slot_end_us[0]) as f64 / (n - 1) as f64
    } else {
        0.0
    };
    let mut out = [0.0f32; MAX_LEDS];
    for (i, o) in out.iter_mut().enumerate().take(n) {
        if slot_us > 0.0 {
            *o = ((slot_end_us[i] as f64 - slot_us / 2.0) - t_us as f64) as f32 * 1e-6;
        }
    }
    out
}

/// The physical-model calibration: fitted parameters, the measurement-noise model and the fit
/// residuals (the full-mode counterpart of the paper's curve coefficients).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelCalibration {
    /// Fitted model parameters.
    pub params: ModelParams,
    /// Proportional part of the amplitude noise: standard deviation of `ln V` at large `V`.
    pub noise_rel: f32,
    /// Additive part of the amplitude noise, standard deviation in V (contributes `noise_abs_v / V`
    /// to the standard deviation of `ln V`).
    pub noise_abs_v: f32,
    /// RMS residual of `ln V` per channel `[pd][led]` after the fit, dimensionless.
    pub residual_rms_ln: [[f32; MAX_LEDS]; PD_COUNT],
    /// RMS residual of `V` per channel `[pd][led]` after the fit, V.
    pub residual_rms_v: [[f32; MAX_LEDS]; PD_COUNT],
    /// Channel samples used in the final iteration.
    pub samples_used: u32,
    /// Channel samples rejected as outliers, saturated or non-positive.
    pub samples_rejected: u32,
    /// Levenberg–Marquardt iterations run.
    pub iterations: u32,
    /// Whether the model describes its calibration run ([`super::verdict`]); absent in files
    /// from before the verdict (then full mode runs as before).
    #[serde(default)]
    pub verdict: Option<super::verdict::ModelVerdict>,
}

impl ModelCalibration {
    /// True unless the calibration was judged and found inadequate.
    pub fn usable(&self) -> bool {
        self.verdict.is_none_or(|v| v.adequate)
    }
}

impl ModelCalibration {
    /// An uncalibrated model: the given parameters with a nominal noise model (1 % proportional,
    /// 2 mV additive) and no residuals.
    pub fn nominal(params: ModelParams) -> Self {
        ModelCalibration {
            params,
            noise_rel: 0.01,
            noise_abs_v: 0.002,
            residual_rms_ln: [[0.0; MAX_LEDS]; PD_COUNT],
            residual_rms_v: [[0.0; MAX_LEDS]; PD_COUNT],
            samples_used: 0,
            samples_rejected: 0,
            iterations: 0,
            verdict: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Equal to within the one f32 rounding of the µs-to-s product (2^-24 relative of 0.04 s).
    fn close(a: &[f32], b: &[f32]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 3e-9)
    }

    #[test]
    fn stamped_led_times_follow_the_slot_ends_where_they_say_it() {
        let t = 1_000_000u64;
        // A locked frame: each LED's slot end is its measurement time plus half a 15 ms slot.
        let locked = stamped_led_times(t, [t - 7_500, t + 7_500, 0], 2).expect("multiplexed");
        assert!(close(&locked, &[-0.015, 0.0, 0.0]), "{locked:?}");
        // The twin's and the free-running receiver's: slot ends, measured at the middles.
        let ends = stamped_led_times(t, [t - 15_000, t, 0], 2).expect("multiplexed");
        assert!(close(&ends, &[-0.0225, -0.0075, 0.0]), "{ends:?}");
        assert_eq!(ends, led_time_offsets(t, [t - 15_000, t, 0], 2));
        // Three LEDs.
        let three = stamped_led_times(t, [t - 30_000, t - 15_000, t], 3).expect("multiplexed");
        assert!(close(&three, &[-0.0375, -0.0225, -0.0075]), "{three:?}");
        // One LED, frequency division (equal ends), LEDs out of order: the fixed offsets stand.
        assert_eq!(stamped_led_times(t, [t, 0, 0], 1), None);
        assert_eq!(stamped_led_times(t, [t, t, 0], 2), None);
        assert_eq!(stamped_led_times(t, [t, t - 15_000, 0], 2), None);
    }
}
