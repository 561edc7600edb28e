//! Quaternion complementary filter (docs/model.md §6): Valenti, Dryanovski and Xiao, "Keeping a Good
//! Attitude", Sensors 2015, as in ROS imu_tools (`imu_complementary_filter`), plus the InLock
//! optical heading correction of the paper's eqs. 43–48.
//!
//! Valenti keeps the "global w.r.t. local" quaternion `p`; this filter keeps its conjugate, the
//! body → world quaternion `q = p*`, so every public value is body → world. The two forms are
//! the same arithmetic: Valenti's `p ← p ⊗ dq` is `q ← dq* ⊗ q` here (a correction applied in
//! the world frame), and `ṗ = -½ ω ⊗ p` is `q̇ = ½ q ⊗ ω`.
//!
//! Cost per IMU sample (no bias estimation, LERP branch): about 90 multiplications, three
//! `sqrtf` and two divisions; no trigonometry (SLERP, taken only for corrections larger than
//! `acos(slerp_threshold)`, calls `acosf`/`sinf`).
//!
//! The optical heading correction is in `cf/optical.rs`; the gains' two forms (per update, or a
//! time constant that means the same at any rate) in [`CfGain`].

use crate::config::ComplementaryConfig;
use crate::ieee;
use crate::ieee::{f32v, sfv};
use crate::quat;

mod gain;
mod optical;

pub use gain::CfGain;
pub use optical::{OpticalGeometry, optical_yaw_residual};

/// Why an attitude step could not be taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CfError {
    /// The accelerometer vector has zero or non-finite norm (`AccelerometerNormZero`).
    #[error("accelerometer norm is zero or not finite")]
    AccelerometerNormZero,
    /// The magnetometer's horizontal component is zero or not finite.
    #[error("magnetometer has no usable horizontal component")]
    MagnetometerDegenerate,
    /// The photodiode geometry gives a singular heading system (eq. 44).
    #[error("singular heading system (photodiodes collinear in the world x-y plane)")]
    DegenerateGeometry,
    /// A measurement was not finite.
    #[error("non-finite measurement")]
    NonFinite,
}

/// Which interpolation the identity blend used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Blend {
    /// Linear interpolation, then normalisation.
    Lerp,
    /// Spherical linear interpolation.
    Slerp,
}

/// Blends a unit correction quaternion `dq` with the identity by `gain` (Valenti eq. 40–41 /
/// imu_tools `scaleQuaternion`): LERP when `dq_w > threshold`, else SLERP. Returns the
/// normalised result and the branch taken.
pub fn blend_identity(dq: [f32; 4], gain: f32, threshold: f32) -> ([f32; 4], Blend) {
    let (out, kind) = if dq[0] > threshold {
        let one_minus = 1.0 - gain;
        (
            [
                one_minus + gain * dq[0],
                gain * dq[1],
                gain * dq[2],
                gain * dq[3],
            ],
            Blend::Lerp,
        )
    } else {
        let angle = libm::acosf(dq[0].clamp(-1.0, 1.0));
        let sa = libm::sinf(angle);
        if sa.abs() < 1e-6 {
            // dq is ±identity: nothing to interpolate.
            return (
                if dq[0] < 0.0 {
                    [-1.0, 0.0, 0.0, 0.0]
                } else {
                    [1.0, 0.0, 0.0, 0.0]
                },
                Blend::Slerp,
            );
        }
        let a = libm::sinf(angle * (1.0 - gain)) / sa;
        let b = libm::sinf(angle * gain) / sa;
        (
            [a + b * dq[0], b * dq[1], b * dq[2], b * dq[3]],
            Blend::Slerp,
        )
    };
    (quat::normalize(out).unwrap_or([1.0, 0.0, 0.0, 0.0]), kind)
}

/// imu_tools' adaptive gain: full gain within 10 % of g, zero beyond 20 %, linear between.
pub fn adaptive_gain(gain: f32, accel_norm_m_s2: f32, gravity_m_s2: f32) -> f32 {
    let error = (accel_norm_m_s2 - gravity_m_s2).abs() / gravity_m_s2;
    const E1: f32 = 0.1;
    const E2: f32 = 0.2;
    let factor = if error < E1 {
        1.0
    } else if error < E2 {
        (E2 - error) / (E2 - E1)
    } else {
        0.0
    };
    factor * gain
}

/// Tilt quaternion (body → world, zero yaw) from a normalised accelerometer vector, eqs. 30–32
/// with both of Valenti's branches (`a_z >= 0` and `a_z < 0`).
fn tilt_from_unit_accel(a: [f32; 3]) -> [f32; 4] {
    if a[2] >= 0.0 {
        let w = libm::sqrtf(0.5 * (a[2] + 1.0));
        let k = 0.5 / w;
        // Valenti's p = [w, -a_y k, a_x k, 0]; q = p*.
        [w, a[1] * k, -a[0] * k, 0.0]
    } else {
        let x = libm::sqrtf(0.5 * (1.0 - a[2]));
        let k = 0.5 / x;
        // Valenti's p = [-a_y k, x, 0, a_x k]; q = p*.
        [-a[1] * k, -x, 0.0, -a[0] * k]
    }
}

/// Yaw rotation (about world z) that turns the horizontal vector `(lx, ly)` onto +x, by
/// half-angle formulas (Valenti eq. 35 for the magnetometer, conjugated for body → world).
fn yaw_to_x(lx: f32, ly: f32) -> Option<[f32; 4]> {
    // Rotation by -atan2(ly, lx): cosine lx/n, sine -ly/n.
    quat::from_yaw_cs(lx, -ly)
}

fn normalize3(v: [f32; 3]) -> Option<([f32; 3], f32)> {
    let n2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    if !(n2 > 1e-20 && n2.is_finite()) {
        return None;
    }
    let n = libm::sqrtf(n2);
    let inv = 1.0 / n;
    Some(([v[0] * inv, v[1] * inv, v[2] * inv], n))
}

/// The complementary filter's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ComplementaryFilter {
    /// Parameters.
    pub cfg: ComplementaryConfig,
    q: [f32; 4],
    bias: [f32; 3],
    prev_gyro: [f32; 3],
    steady: bool,
    initialised: bool,
    /// Cache of [`Self::lerp_c1`]: the gain's bits and `2 (1 - gain) / gain`.
    lerp_gain_bits: u32,
    lerp_c1: f32,
    /// Cache of [`Self::optical_c`].
    optical_gain_bits: u32,
    optical_c: f32,
}

// imu_tools' rest detector thresholds (complementary_filter.cpp).
const K_ACCELERATION_THRESHOLD: f32 = 0.1;
const K_ANGULAR_VELOCITY_THRESHOLD: f32 = 0.2;
const K_DELTA_ANGULAR_VELOCITY_THRESHOLD: f32 = 0.01;

impl ComplementaryFilter {
    /// A filter at identity, not yet initialised.
    pub fn new(cfg: ComplementaryConfig) -> Self {
        ComplementaryFilter {
            cfg,
            q: [1.0, 0.0, 0.0, 0.0],
            bias: [0.0; 3],
            prev_gyro: [0.0; 3],
            steady: false,
            initialised: false,
            // NaN bits: no gain matches, the first LERP step computes the constant.
            lerp_gain_bits: f32::NAN.to_bits(),
            lerp_c1: f32::NAN,
            optical_gain_bits: f32::NAN.to_bits(),
            optical_c: f32::NAN,
        }
    }

    /// Orientation body → world, `[w, x, y, z]`.
    pub fn quaternion(&self) -> [f32; 4] {
        self.q
    }

    /// Sets the orientation (normalised; ignored when not a valid quaternion).
    pub fn set_quaternion(&mut self, q: [f32; 4]) {
        if let Some(q) = quat::normalize(q) {
            self.q = q;
            self.initialised = true;
        }
    }

    /// True after the first accelerometer initialisation.
    pub fn is_initialised(&self) -> bool {
        self.initialised
    }

    /// Current gyro bias estimate, rad/s.
    pub fn gyro_bias(&self) -> [f32; 3] {
        self.bias
    }

    /// True when the last sample was classified as rest by the bias estimator.
    pub fn is_steady(&self) -> bool {
        self.steady
    }

    /// Initialises the tilt from an accelerometer sample, keeping the current yaw (zero yaw on
    /// the first call).
    pub fn init_from_accel(&mut self, accel: [f32; 3]) -> Result<(), CfError> {
        let (a, _) = normalize3(accel).ok_or(CfError::AccelerometerNormZero)?;
        let tilt = tilt_from_unit_accel(a);
        self.q = if self.initialised {
            let (c, s) = quat::yaw_cs_raw(self.q);
            let yaw = quat::from_yaw_cs(c, s).unwrap_or([1.0, 0.0, 0.0, 0.0]);
            // The tilt quaternion has zero yaw in the ZYX sense only approximately; the heading
            // correction removes what is left.
            quat::normalize(quat::mul(yaw, tilt)).unwrap_or(tilt)
        } else {
            tilt
        };
        self.initialised = true;
        Ok(())
    }

    /// Initialises from a stationary accelerometer and magnetometer sample in the
    /// North-West-Up world frame (Valenti sec. 5; imu_tools `getMeasurement`).
    pub fn init_from_accel_mag(&mut self, accel: [f32; 3], mag: [f32; 3]) -> Result<(), CfError> {
        let (a, _) = normalize3(accel).ok_or(CfError::AccelerometerNormZero)?;
        let tilt = tilt_from_unit_accel(a);
        // Field in the intermediate (levelled, arbitrary-yaw) frame.
        let l = quat::rotate(tilt, mag);
        let yaw = yaw_to_x(l[0], l[1]).ok_or(CfError::MagnetometerDegenerate)?;
        self.q = quat::normalize(quat::mul(yaw, tilt)).ok_or(CfError::MagnetometerDegenerate)?;
        self.initialised = true;
        Ok(())
    }

    fn update_bias(&mut self, gyro: [f32; 3], accel_norm: f32) {
        let mut steady = (accel_norm - self.cfg.gravity_m_s2).abs() <= K_ACCELERATION_THRESHOLD;
        for i in 0..3 {
            steady &= (gyro[i] - self.prev_gyro[i]).abs() <= K_DELTA_ANGULAR_VELOCITY_THRESHOLD;
            steady &= (gyro[i] - self.bias[i]).abs() <= K_ANGULAR_VELOCITY_THRESHOLD;
        }
        self.steady = steady;
        if steady {
            for i in 0..3 {
                self.bias[i] += self.cfg.bias_alpha * (gyro[i] - self.bias[i]);
            }
        }
        self.prev_gyro = gyro;
    }

    /// Gyro prediction (eqs. 36–37): `q ← normalise(q + ½ dt q ⊗ (0, ω - bias))`.
    pub fn predict(&mut self, gyro_rad_s: [f32; 3], dt_s: f32) {
        let h = 0.5 * dt_s;
        let w = [
            (gyro_rad_s[0] - self.bias[0]) * h,
            (gyro_rad_s[1] - self.bias[1]) * h,
            (gyro_rad_s[2] - self.bias[2]) * h,
        ];
        let [q0, q1, q2, q3] = self.q;
        let p = [
            q0 - q1 * w[0] - q2 * w[1] - q3 * w[2],
            q1 + q0 * w[0] + q2 * w[2] - q3 * w[1],
            q2 + q0 * w[1] - q1 * w[2] + q3 * w[0],
            q3 + q0 * w[2] + q1 * w[1] - q2 * w[0],
        ];
        // |p| >= |q| = 1 for any finite ω, so normalisation cannot fail unless ω is not finite.
        if let Some(p) = quat::normalize(p) {
            self.q = p;
        }
    }

    /// Accelerometer correction (eqs. 38–42) with the configured (or adaptive) gain, `dt_s`
    /// after the previous one.
    pub fn correct_accel(&mut self, accel_m_s2: [f32; 3], dt_s: f32) -> Result<(), CfError> {
        let (a, norm) = normalize3(accel_m_s2).ok_or(CfError::AccelerometerNormZero)?;
        let gain_acc = self.cfg.gain_acc.for_interval(dt_s);
        let gain = if self.cfg.do_adaptive_gain {
            adaptive_gain(gain_acc, norm, self.cfg.gravity_m_s2)
        } else {
            gain_acc
        };
        self.correct_accel_unit(a, gain);
        Ok(())
    }

    fn correct_accel_unit(&mut self, a: [f32; 3], gain: f32) {
        if !(gain > 0.0) {
            return;
        }
        // Predicted gravity direction in the world frame.
        let g = quat::rotate(self.q, a);
        // Rotation taking g onto +z (Valenti's dq_acc, conjugated). g_z > -1 unless the
        // prediction is upside down by exactly 180°, which the max() keeps finite.
        let w = libm::sqrtf((0.5 * (g[2] + 1.0)).max(1e-12));
        let k = 0.5 / w;
        let dq = [w, g[1] * k, -g[0] * k, 0.0];
        let (dq, _) = blend_identity(dq, gain, self.cfg.slerp_threshold);
        if let Some(q) = quat::normalize(quat::mul(dq, self.q)) {
            self.q = q;
        }
    }

    /// One IMU step: bias estimation (optional), gyro prediction, accelerometer correction.
    /// Initialises from the accelerometer on the first call.
    ///
    /// This is the per-sample hot path on the MCU, written out so that it costs one `sqrtf`
    /// and one division per normalisation and nothing else: the accelerometer is not
    /// normalised before the rotation (the rotated vector is scaled instead), the LERP blend
    /// and the correction product share one normalisation (norms multiply), and the
    /// correction quaternion's zero z component is not multiplied. It computes the same as
    /// [`Self::predict`] followed by [`Self::correct_accel`] (a test checks it).
    pub fn update_imu(
        &mut self,
        gyro_rad_s: [f32; 3],
        accel_m_s2: [f32; 3],
        dt_s: f32,
    ) -> Result<(), CfError> {
        if !self.initialised {
            return self.init_from_accel(accel_m_s2);
        }
        let a = accel_m_s2;
        let n2 = a[0] * a[0] + a[1] * a[1] + a[2] * a[2];
        if !ieee::gt_finite(n2, 1e-20) {
            return Err(CfError::AccelerometerNormZero);
        }
        let n = libm::sqrtf(n2);
        let mut w = gyro_rad_s;
        if self.cfg.do_bias_estimation {
            self.update_bias(gyro_rad_s, n);
            for i in 0..3 {
                w[i] -= self.bias[i];
            }
        }
        // Prediction (eqs. 36–37): p = q + ½ dt q ⊗ (0, ω) = q ⊗ (1, ω dt/2). Its norm is
        // known, |p|² = |q|² (1 + |ω dt/2|²) with |q| = 1, so instead of normalising p here
        // (the final product is normalised anyway) the rotation below divides by it.
        let h = ieee::half(dt_s);
        let (wx, wy, wz) = (w[0] * h, w[1] * h, w[2] * h);
        let [q0, q1, q2, q3] = self.q;
        let p = [
            q0 - q1 * wx - q2 * wy - q3 * wz,
            q1 + q0 * wx + q2 * wz - q3 * wy,
            q2 + q0 * wy - q1 * wz + q3 * wx,
            q3 + q0 * wz + q1 * wy - q2 * wx,
        ];
        let nu = 1.0 + (wx * wx + wy * wy + wz * wz);
        if !ieee::finite(nu) {
            return Err(CfError::NonFinite);
        }
        let gain_acc = self.cfg.gain_acc.for_interval(dt_s);
        let gain = if self.cfg.do_adaptive_gain {
            adaptive_gain(gain_acc, n, self.cfg.gravity_m_s2)
        } else {
            gain_acc
        };
        if !ieee::gt(gain, 0.0) {
            if let Some(p) = quat::normalize(p) {
                self.q = p;
            }
            return Ok(());
        }
        // Predicted gravity direction g = R(p̂) a / |a| (eq. 39), by v + 2w(u×v) + 2u×(u×v):
        // for p = √ν p̂ that formula gives a + ν (R(p̂) a - a), hence the 1/ν below.
        let (u0, u1, u2) = (p[1], p[2], p[3]);
        let t = [
            u1 * a[2] - u2 * a[1],
            u2 * a[0] - u0 * a[2],
            u0 * a[1] - u1 * a[0],
        ];
        let v = [
            p[0] * t[0] + (u1 * t[2] - u2 * t[1]),
            p[0] * t[1] + (u2 * t[0] - u0 * t[2]),
            p[0] * t[2] + (u0 * t[1] - u1 * t[0]),
        ];
        // One division for both scale factors: 1/|a| = ν/(|a| ν), 2/(|a| ν).
        // g = (ν a + 2 v) / (|a| ν). Its x and y components enter the fast blend below only up
        // to a common positive scale, so they stay unscaled there (G = |a| ν g).
        let m = n * nu;
        let inv = 1.0 / m;
        let gx = a[0] * nu + ieee::twice(v[0]);
        let gy = a[1] * nu + ieee::twice(v[1]);
        let g2 = (a[2] * nu + ieee::twice(v[2])) * inv;
        // Δq_acc (eq. 40, conjugated for body → world) = [w, g_y/(2w), -g_x/(2w), 0].
        // max(·, 1e-12) by integer compare (NaN also gives 1e-12, as f32::max does).
        let hv = ieee::half(g2 + 1.0);
        let hb = ieee::bits(hv);
        let hv = if hb > 1e-12f32.to_bits() && hb <= 0x7f80_0000 {
            hv
        } else {
            1e-12
        };
        let dw = libm::sqrtf(hv);
        let c1 = self.lerp_c1(gain);
        let lerp = ieee::gt(dw, self.cfg.slerp_threshold);
        let d = if lerp && ieee::finite(c1) {
            // LERP with identity (eq. 41), [(1 - α) + α w, α g_y/(2w), -α g_x/(2w)], left
            // unnormalised: the product below is normalised, so the blend is scaled by
            // 2w |a| ν/α > 0, giving [(2(1 - α)/α + 2w) w |a| ν, G_y, -G_x] with no division.
            [(c1 + ieee::twice(dw)) * dw * m, gy, -gx]
        } else if lerp {
            let k = 0.5 * gain * inv;
            [((1.0 - gain) + gain * dw) * dw, gy * k, -gx * k]
        } else {
            let k = 0.5 / dw * inv;
            let (b, _) = blend_identity([dw, gy * k, -gx * k, 0.0], gain, self.cfg.slerp_threshold);
            [b[0], b[1], b[2]]
        };
        // q = Δq ⊗ p (eq. 42) with Δq_z = 0.
        // Sf32: the same operations in the same order (the same bits), by the inlined integer
        // forms instead of the soft-float library's calls (this runs three times per frame).
        let (d, p) = (sfv(d), sfv(p));
        let r = f32v([
            d[0] * p[0] - d[1] * p[1] - d[2] * p[2],
            d[0] * p[1] + d[1] * p[0] + d[2] * p[3],
            d[0] * p[2] - d[1] * p[3] + d[2] * p[0],
            d[0] * p[3] + d[1] * p[2] - d[2] * p[1],
        ]);
        if let Some(r) = quat::normalize(r) {
            self.q = r;
        }
        Ok(())
    }

    /// `2 (1 - α) / α` for the LERP blend of [`Self::update_imu`], cached for the last `α`
    /// (bit pattern; recomputed when the gain changes, e.g. adaptive gain).
    #[inline]
    fn lerp_c1(&mut self, gain: f32) -> f32 {
        if gain.to_bits() != self.lerp_gain_bits {
            self.lerp_c1 = 2.0 * (1.0 - gain) / gain;
            self.lerp_gain_bits = gain.to_bits();
        }
        self.lerp_c1
    }

    /// `(1 - β) / β` for the optical LERP blend, cached for the last `β` like
    /// [`Self::lerp_c1`].
    #[inline]
    fn optical_c(&mut self, gain: f32) -> f32 {
        if gain.to_bits() != self.optical_gain_bits {
            self.optical_c = (1.0 - gain) / gain;
            self.optical_gain_bits = gain.to_bits();
        }
        self.optical_c
    }

    /// Magnetometer correction (Valenti sec. 4.2; world North-West-Up): turns the horizontal
    /// field toward +x with gain `gain_mag`, `dt_s` after the previous one.
    pub fn correct_mag(&mut self, mag: [f32; 3], dt_s: f32) -> Result<(), CfError> {
        if !quat::all_finite(&mag) {
            return Err(CfError::NonFinite);
        }
        let l = quat::rotate(self.q, mag);
        let dq = yaw_to_x(l[0], l[1]).ok_or(CfError::MagnetometerDegenerate)?;
        self.apply_yaw_correction(dq, self.cfg.gain_mag.for_interval(dt_s));
        Ok(())
    }

    /// Full MARG step as in imu_tools: prediction, accelerometer and magnetometer corrections.
    pub fn update_marg(
        &mut self,
        gyro_rad_s: [f32; 3],
        accel_m_s2: [f32; 3],
        mag: [f32; 3],
        dt_s: f32,
    ) -> Result<(), CfError> {
        if !self.initialised {
            return self.init_from_accel_mag(accel_m_s2, mag);
        }
        self.update_imu(gyro_rad_s, accel_m_s2, dt_s)?;
        self.correct_mag(mag, dt_s)
    }

    /// Applies a world-z correction `dq` (unit, only w and z non-zero) blended with identity by
    /// `gain` (eqs. 47–48).
    pub fn apply_yaw_correction(&mut self, dq: [f32; 4], gain: f32) {
        if !(gain > 0.0) {
            return;
        }
        let (dq, _) = blend_identity(dq, gain, self.cfg.slerp_threshold);
        if let Some(q) = quat::normalize(quat::mul(dq, self.q)) {
            self.q = q;
        }
    }

    /// Heading correction from an external yaw measurement (rad, ZYX yaw of body → world):
    /// the residual `δ = yaw_meas - yaw(q)` applied like eqs. 46–48 with `gain`. Used to emulate
    /// the optical heading on inertial data sets.
    pub fn correct_yaw_measurement(&mut self, yaw_meas_rad: f32, gain: f32) -> Result<(), CfError> {
        if !yaw_meas_rad.is_finite() {
            return Err(CfError::NonFinite);
        }
        let (c, s) = quat::yaw_cs_raw(self.q);
        let (cm, sm) = (libm::cosf(yaw_meas_rad), libm::sinf(yaw_meas_rad));
        // cos δ, sin δ of δ = yaw_meas - yaw_est (unnormalised: from_yaw_cs normalises).
        let dq = quat::from_yaw_cs(cm * c + sm * s, sm * c - cm * s).ok_or(CfError::NonFinite)?;
        self.apply_yaw_correction(dq, gain);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close_up_to_sign(q: [f32; 4], e: [f32; 4], tol: f32) -> bool {
        let d1 = (0..4).all(|i| (q[i] - e[i]).abs() <= tol);
        let d2 = (0..4).all(|i| (q[i] + e[i]).abs() <= tol);
        d1 || d2
    }

    #[test]
    fn imu_tools_stationary_initialisation() {
        // The stationary vectors of ROS imu_tools' tests (NWU world); expected body → world.
        // Tolerance 0.05 per component: the expected values are printed to two decimals.
        let cases: [([f32; 3], [f32; 3], [f32; 4]); 4] = [
            ([0.0, 0.0, 9.81], [5e-4, 0.0, -5e-4], [1.0, 0.0, 0.0, 0.0]),
            ([0.0, 0.0, -9.81], [5e-4, 0.0, 5e-4], [0.0, 1.0, 0.0, 0.0]),
            (
                [0.12, 0.29, -9.83],
                [6.363e-6, 1.0908e-5, 4.2723e-5],
                [0.01, 0.86, 0.50, 0.012],
            ),
            (
                [0.20, 0.55, 9.779],
                [8.484e-6, 8.181e-6, -4.3329e-5],
                [0.91, 0.03, -0.02, -0.41],
            ),
        ];
        for (a, m, e) in cases {
            let mut f = ComplementaryFilter::new(ComplementaryConfig::paper_default());
            f.init_from_accel_mag(a, m).unwrap();
            let q = f.quaternion();
            assert!(
                close_up_to_sign(q, e, 0.05),
                "acc {a:?} mag {m:?}: got {q:?}, expected {e:?}"
            );
            // Also the stationary update path (imu_tools runs update() on the same sample).
            let mut g = ComplementaryFilter::new(ComplementaryConfig::paper_default());
            for _ in 0..50 {
                g.update_marg([0.0; 3], a, m, 0.01).unwrap();
            }
            assert!(
                close_up_to_sign(g.quaternion(), e, 0.05),
                "update path {:?}",
                g.quaternion()
            );
        }
    }

    #[test]
    fn fast_path_matches_reference_steps() {
        let mut cfg = ComplementaryConfig::paper_default();
        for (adaptive, thr) in [(false, 0.9), (true, 0.9), (false, 1.0)] {
            cfg.do_adaptive_gain = adaptive;
            cfg.slerp_threshold = thr;
            let mut fast = ComplementaryFilter::new(cfg);
            fast.set_quaternion(quat::from_rpy(0.2, -0.3, 1.0));
            let mut slow = fast;
            for k in 0..200 {
                let kf = k as f32;
                let gyro = [
                    0.3 * libm::sinf(kf * 0.1),
                    -0.2,
                    1.5 * libm::cosf(kf * 0.05),
                ];
                let accel = [
                    0.5 * libm::sinf(kf * 0.3),
                    1.0,
                    9.6 + 0.8 * libm::cosf(kf * 0.2),
                ];
                fast.update_imu(gyro, accel, 0.01).unwrap();
                slow.predict(gyro, 0.01);
                slow.correct_accel(accel, 0.01).unwrap();
                let (a, b) = (fast.quaternion(), slow.quaternion());
                // Same algebra in a different order of f32 operations: a few ulp per step,
                // not accumulating (both are pulled to the same accelerometer fixed point).
                assert!(
                    (0..4).all(|i| (a[i] - b[i]).abs() < 2e-5),
                    "step {k}: {a:?} vs {b:?}"
                );
            }
        }
    }

    #[test]
    fn lerp_slerp_switch_at_threshold() {
        let half = 0.6f32; // half-angle of the correction, rad
        let dq = [libm::cosf(half), libm::sinf(half), 0.0, 0.0]; // w = 0.825
        let gain = 0.3;
        let (_, k_hi) = blend_identity(dq, gain, 0.83);
        let (_, k_lo) = blend_identity(dq, gain, 0.82);
        assert_eq!(k_hi, Blend::Slerp);
        assert_eq!(k_lo, Blend::Lerp);
        // SLERP gives exactly gain × angle; LERP is measurably different at this angle.
        let (qs, _) = blend_identity(dq, gain, 0.99);
        assert!((libm::atan2f(qs[1], qs[0]) - gain * half).abs() < 1e-5);
        let (ql, _) = blend_identity(dq, gain, -1.0);
        let lerp_angle = libm::atan2f(ql[1], ql[0]);
        assert!((lerp_angle - gain * half).abs() > 1e-3, "{lerp_angle}");
    }
}
