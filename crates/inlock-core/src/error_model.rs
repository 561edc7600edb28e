//! Error models of the attitude filters, for the variances an [`crate::Estimate`] reports where
//! the filter itself carries no covariance (roll and pitch in both modes, the heading in paper
//! mode). They never feed back into the estimate: positions and headings are unchanged.
//!
//! Sensor figures are the Bosch BNO055 datasheet's (BST-BNO055-DS000, electrical
//! characteristics, Table 0-2), with the datasheet's typical (±) values taken as 2σ, the same
//! reading as the digital twin's default scenario.

use crate::ieee;
use crate::ieee::{Sf32, sfv};

/// Variance reported for an axis the estimator does not observe, in that axis' unit squared:
/// large enough that a fusing filter ignores the axis, finite so that every consumer parses it.
pub const UNOBSERVED_VAR: f32 = 1.0e6;

/// Gyroscope white-noise density, rad/s/√Hz (0.014 °/s/√Hz).
pub const GYRO_NOISE_DENSITY: f32 = 2.44e-4;
/// Gyroscope zero-rate offset left after the filter's bias estimate, 1σ, rad/s (±1 °/s typ).
pub const GYRO_BIAS_STD: f32 = 8.7e-3;
/// Accelerometer white-noise density, m/s²/√Hz (150 µg/√Hz).
pub const ACCEL_NOISE_DENSITY: f32 = 1.47e-3;
/// Accelerometer zero-g offset, 1σ, m/s² (±80 mg typ).
pub const ACCEL_BIAS_STD: f32 = 0.39;
/// Gravity, m/s².
const G: f32 = 9.806_65;

/// Steady-state variance of roll (and of pitch), rad², of a tilt filter that pulls the
/// gyro-propagated attitude towards the accelerometer's with the continuous gain `kp_per_s`
/// (1/s): the first-order filter `dθ/dt = -kp (θ - θ_acc) + w_gyro` has the stationary
/// variance `(N_g² + kp² (N_a/g)²) / (2 kp)`; the accelerometer offset tilts the reference
/// itself by `b/g` whatever the gain, and adds `(σ_b/g)²`. A paper-mode gain `α` per sample at
/// period `dt` is `kp = α / dt`. [`UNOBSERVED_VAR`] for a gain that is not positive and finite.
pub fn tilt_var_rad2(kp_per_s: f32) -> f32 {
    if !(kp_per_s > 0.0 && kp_per_s < f32::INFINITY) {
        return UNOBSERVED_VAR;
    }
    let offset = ACCEL_BIAS_STD / G;
    tilt_white_var_rad2(kp_per_s) + offset * offset
}

/// The white-noise part of [`tilt_var_rad2`], rad².
fn tilt_white_var_rad2(kp_per_s: f32) -> f32 {
    let na_rad = ACCEL_NOISE_DENSITY / G;
    (GYRO_NOISE_DENSITY * GYRO_NOISE_DENSITY + kp_per_s * kp_per_s * na_rad * na_rad)
        / (2.0 * kp_per_s)
}

/// The heading variance of paper mode's complementary filter, propagated per optical frame.
///
/// Between frames the gyroscope integrates its white noise (`N_g² dt`) and its residual offset
/// (`(σ_b dt)²`, as if independent per frame). The optical heading's error `ε` (variance `r`) is
/// taken as persistent over the filter's memory: it comes from the amplitudes' common drift, the
/// calibration's model error across the floor and the floor's tilt, which change over seconds,
/// while the optical gain averages over a fraction of a second, so the blend does not average it
/// down. With the filter's heading error `e` and its covariance `C` with `ε`, the correction
/// `e ← (1-β) e + β ε` of gain `β` gives `P ← (1-β)² P + 2β(1-β) C + β² r` and
/// `C ← (1-β) C + β r`; the first heading (`β = 1`) sets `P = C = r`. The variance therefore sits
/// at `r` plus the gyroscope's share while fixes arrive, grows with the gyroscope's integration
/// while none does, and falls back towards `r` when they resume. (An optical error independent
/// from frame to frame would settle at `β r / (2-β)`, far below the twin's actual heading error:
/// `cargo test -p inlock-host --test paper_heading_variance -- --nocapture` prints both.)
///
/// The frame period and the gain repeat from frame to frame, so their products are kept with the
/// bits they were computed for (the same values, evaluated in the same order: a soft-float
/// operation is a library call on the MCU). With them fixed, the recursion reaches a fixed point
/// within a few dozen frames; from then on a frame whose prediction and correction have the same
/// inputs leaves the variance exactly where it is, and computes nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadingVariance {
    var_rad2: f32,
    /// Covariance of the filter's heading error with the optical heading's, rad².
    cov_rad2: f32,
    /// `dt` bits → (`N_g² dt`, `(σ_b dt)²`).
    gyro: (u32, f32, f32),
    /// (`gain` bits, `r` bits) → `(1-gain)`, `(1-gain)²`, `2 gain (1-gain)`, `gain r`, `gain² r`.
    blend: (u32, u32, [f32; 5]),
    /// The variance before this frame's prediction (NaN when no prediction ran since the last
    /// correction).
    before: f32,
    /// The last full frame (prediction, correction) with the cached inputs left the variance
    /// and the covariance unchanged.
    settled: bool,
    /// A prediction with the cached period was deferred while settled (see [`Self::predict`]).
    pending: bool,
}

impl Default for HeadingVariance {
    fn default() -> Self {
        HeadingVariance {
            var_rad2: UNOBSERVED_VAR,
            cov_rad2: 0.0,
            // Zero period: no growth. NaN gain bits: never a real gain, so the first use fills it.
            gyro: (0, 0.0, 0.0),
            blend: (u32::MAX, 0, [0.0; 5]),
            before: f32::NAN,
            settled: false,
            pending: false,
        }
    }
}

impl HeadingVariance {
    /// The variance now, rad² ([`UNOBSERVED_VAR`] before the first heading).
    pub fn get(&self) -> f32 {
        if self.pending {
            self.grown()
        } else {
            self.var_rad2
        }
    }

    /// The variance after the cached period's growth.
    // One copy, its sums the outlined Sf32 ones: inlined into each caller, the integer
    // additions cost more flash than the Teensy image can spare (`cargo xtask mcu-bench`
    // prints its size).
    #[inline(never)]
    fn grown(&self) -> f32 {
        let v = (Sf32(self.var_rad2) + Sf32(self.gyro.1) + Sf32(self.gyro.2)).get();
        if ieee::gt(v, UNOBSERVED_VAR) {
            UNOBSERVED_VAR
        } else {
            v
        }
    }

    /// Applies a deferred prediction.
    fn catch_up(&mut self) {
        if self.pending {
            self.var_rad2 = self.grown();
            self.pending = false;
            self.settled = false;
        }
    }

    /// Gyroscope integration over `dt_s` seconds.
    pub fn predict(&mut self, dt_s: f32) {
        // A deferred prediction not followed by a correction is applied first.
        self.catch_up();
        if ieee::ge(self.var_rad2, UNOBSERVED_VAR) {
            return;
        }
        if self.gyro.0 != dt_s.to_bits() {
            let bias = GYRO_BIAS_STD * dt_s;
            self.gyro = (
                dt_s.to_bits(),
                GYRO_NOISE_DENSITY * GYRO_NOISE_DENSITY * dt_s,
                bias * bias,
            );
            self.settled = false;
        }
        if self.settled {
            // At the fixed point: a correction with the cached blend cancels this growth.
            self.pending = true;
            return;
        }
        self.before = self.var_rad2;
        self.var_rad2 = self.grown();
    }

    /// An optical heading of variance `meas_var_rad2` blended in with gain `gain` (0..1).
    pub fn correct(&mut self, gain: f32, meas_var_rad2: f32) {
        let key = (gain.to_bits(), meas_var_rad2.to_bits());
        if self.pending && (self.blend.0, self.blend.1) == key {
            // Settled: prediction and correction with the cached inputs give the variance back.
            self.pending = false;
            return;
        }
        self.catch_up();
        if !ieee::gt(1.0, gain) || ieee::ge(self.var_rad2, UNOBSERVED_VAR) {
            self.var_rad2 = meas_var_rad2;
            self.cov_rad2 = meas_var_rad2;
            self.settled = false;
            self.before = f32::NAN;
            return;
        }
        if (self.blend.0, self.blend.1) != key {
            let keep = 1.0 - gain;
            let consts = [
                keep,
                keep * keep,
                2.0 * gain * keep,
                gain * meas_var_rad2,
                gain * gain * meas_var_rad2,
            ];
            self.blend = (key.0, key.1, consts);
            self.settled = false;
        }
        let [keep, keep2, cross, gain_r, gain2_r] = sfv(self.blend.2);
        let (var, cov) = (Sf32(self.var_rad2), Sf32(self.cov_rad2));
        let v = (keep2 * var + cross * cov + gain2_r).get();
        let c = (keep * cov + gain_r).get();
        // A fixed point only if this frame's prediction ran from `before` with these inputs.
        self.settled =
            v.to_bits() == self.before.to_bits() && c.to_bits() == self.cov_rad2.to_bits();
        self.before = f32::NAN;
        self.var_rad2 = v;
        self.cov_rad2 = c;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The recursion written plainly, every product computed every frame: (variance,
    /// covariance with the optical error).
    fn reference((var, cov): (f32, f32), dt: Option<f32>, blend: Option<(f32, f32)>) -> (f32, f32) {
        let (mut v, mut c) = (var, cov);
        if let Some(dt) = dt
            && v < UNOBSERVED_VAR
        {
            let bias = GYRO_BIAS_STD * dt;
            v = (v + GYRO_NOISE_DENSITY * GYRO_NOISE_DENSITY * dt + bias * bias)
                .min(UNOBSERVED_VAR);
        }
        if let Some((gain, r)) = blend {
            if !(gain < 1.0) || v >= UNOBSERVED_VAR {
                (v, c) = (r, r);
            } else {
                let keep = 1.0 - gain;
                v = keep * keep * v + 2.0 * gain * keep * c + gain * gain * r;
                c = keep * c + gain * r;
            }
        }
        (v, c)
    }

    #[test]
    fn cached_and_settled_heading_variance_has_the_plain_recursions_bits() {
        // Long runs of identical frames (to reach the fixed point), then changes of period and
        // gain, frames without a correction and without a prediction, and restarts at gain 1.
        let mut rng = crate::testing::XorShift(0x9e37_79b9_7f4a_7c15);
        let mut hv = HeadingVariance::default();
        let mut plain = (UNOBSERVED_VAR, 0.0);
        let mut settled_frames = 0;
        for k in 0..20_000 {
            let phase = (k / 500) % 4;
            let dt = match phase {
                0 | 1 => Some(0.03),
                2 => Some(0.03 + 0.001 * (rng.next_u64() % 3) as f32),
                _ => (!rng.next_u64().is_multiple_of(7)).then_some(0.045),
            };
            let blend = match rng.next_u64() % 400 {
                0 => None,
                1 => Some((1.0, 0.0049)),
                _ if phase == 1 => Some((0.1, 0.0049)),
                _ => Some((0.05 + 0.05 * (k / 1000 % 2) as f32, 0.0049)),
            };
            if let Some(dt) = dt {
                hv.predict(dt);
            }
            if let Some((g, r)) = blend {
                hv.correct(g, r);
            }
            plain = reference(plain, dt, blend);
            settled_frames += usize::from(hv.settled);
            assert_eq!(hv.get().to_bits(), plain.0.to_bits(), "frame {k}");
            assert_eq!(hv.cov_rad2.to_bits(), plain.1.to_bits(), "frame {k}");
        }
        // The fast path must be exercised: most frames of the constant phases settle.
        assert!(
            settled_frames > 2_000,
            "the fast path ran {settled_frames} times"
        );
    }

    #[test]
    fn tilt_variance_is_the_first_order_filter_stationary_variance() {
        // The white part is minimal at kp = N_g / (N_a/g), where it is N_g · N_a/g (its two
        // halves equal), and grows on both sides; the offset part is a floor under every gain.
        let floor = (ACCEL_BIAS_STD / G) * (ACCEL_BIAS_STD / G);
        let k_opt = GYRO_NOISE_DENSITY / (ACCEL_NOISE_DENSITY / G);
        let at = tilt_white_var_rad2;
        assert!(at(k_opt) < at(k_opt * 4.0) && at(k_opt) < at(k_opt / 4.0));
        let want = GYRO_NOISE_DENSITY * ACCEL_NOISE_DENSITY / G;
        // A few f32 roundings of the same quantities.
        assert!((at(k_opt) - want).abs() <= 1e-5 * want);
        for k in [0.1f32, 1.0, 10.0] {
            assert!(tilt_var_rad2(k) > floor);
        }
        assert_eq!(tilt_var_rad2(0.0), UNOBSERVED_VAR);
        assert_eq!(tilt_var_rad2(f32::NAN), UNOBSERVED_VAR);
    }

    #[test]
    fn heading_variance_converges_to_the_recursion_fixed_point() {
        let (beta, r, dt) = (0.1f32, 0.0049f32, 1.0 / 30.0);
        let mut h = HeadingVariance::default();
        assert_eq!(h.get(), UNOBSERVED_VAR);
        h.predict(dt);
        assert_eq!(
            h.get(),
            UNOBSERVED_VAR,
            "no heading yet: nothing to propagate"
        );
        h.correct(1.0, r);
        assert_eq!(h.get(), r);
        for _ in 0..500 {
            h.predict(dt);
            h.correct(beta, r);
        }
        // With C = r at its fixed point, P = (1-β)² (P + q) + 2β(1-β) r + β² r gives
        // P = r + (1-β)² q / (1 - (1-β)²): the persistent optical error plus the gyroscope's
        // share, which blending more headings with the same error does not remove.
        let (beta, r, dt) = (f64::from(beta), f64::from(r), f64::from(dt));
        let q =
            f64::from(GYRO_NOISE_DENSITY).powi(2) * dt + (f64::from(GYRO_BIAS_STD) * dt).powi(2);
        let k = (1.0 - beta) * (1.0 - beta);
        let gyro_share = k * q / (1.0 - k);
        let fixed = r + gyro_share;
        // f32 rounding of two recursions contracting by (1-β)² and (1-β) per frame: a few ulps
        // of r over 1 - (1-β), far below the gyroscope's share.
        let got = f64::from(h.get());
        assert!(
            (got - fixed).abs() <= 64.0 * r * f64::from(f32::EPSILON),
            "{got} vs {fixed}"
        );
        assert!(got - r > 0.9 * gyro_share, "the gyroscope's share is there");
        assert!((f64::from(h.cov_rad2) - r).abs() <= 16.0 * r * f64::from(f32::EPSILON));
    }
}
