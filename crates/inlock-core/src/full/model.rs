//! The physical amplitude model of MODEL.md §3 (eq. 1) in the log domain, with calibrated
//! parameters, and its analytic gradient with respect to the receiver pose for the EKF.
//!
//! ```text
//! ln V_ij = ln gamma_i + ln g_j - theta_ij^2 / (2 sigma_i^2) + ln(cos phi_j / D_ij^2)
//! ```
//!
//! where `g_j` is photodiode j's relative responsivity (A = 1). Writing `d = p_j - L_i` (LED →
//! PD, world frame) and `m` for the PD normal in the world frame, `cos phi_j / D^2 = -m·d / D^3`,
//! so one logarithm covers distance and incidence. The measured amplitude is `V + o_ij` with a
//! calibrated additive offset `o_ij` (demodulator bias), which the estimator subtracts before
//! taking the logarithm.

use serde::{Deserialize, Serialize};

use super::real::Real;
use crate::types::{MAX_LEDS, PD_COUNT};

/// One LED of the beacon as the full-mode model sees it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LedModel {
    /// LED position in the world frame (beacon at the origin), m.
    pub position_m: [f32; 3],
    /// Horizontal components `(n_x, n_y)` of the unit emission axis; `n_z = -sqrt(1 - n_x² - n_y²)`
    /// (pointing down). For tilt `b` and azimuth `a`: `(sin b cos a, sin b sin a)`.
    pub axis_xy: [f32; 2],
    /// Radiant gain `gamma_i`, V·m².
    pub gamma_v_m2: f32,
    /// Beam width `sigma_i` of the Gaussian emission profile, rad.
    pub sigma_rad: f32,
}

impl LedModel {
    /// An LED from its tilt from nadir and azimuth (MODEL.md §3), rad.
    pub fn from_tilt(
        position_m: [f32; 3],
        tilt_rad: f32,
        azimuth_rad: f32,
        gamma_v_m2: f32,
        sigma_rad: f32,
    ) -> Self {
        let sb = libm::sinf(tilt_rad);
        LedModel {
            position_m,
            axis_xy: [sb * libm::cosf(azimuth_rad), sb * libm::sinf(azimuth_rad)],
            gamma_v_m2,
            sigma_rad,
        }
    }

    /// Unit emission axis in the world frame.
    pub fn axis(&self) -> [f32; 3] {
        axis_from_xy(self.axis_xy[0], self.axis_xy[1])
    }
}

/// The calibrated parameters of the physical model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ModelParams {
    /// LEDs in use (2 or 3); entries beyond are ignored.
    pub led_count: u8,
    /// The beacon's LEDs (LED1, LED2, LED3).
    pub leds: [LedModel; MAX_LEDS],
    /// Photodiode positions in the body frame (A, B, C), m. A is the body origin.
    pub pd_body_m: [[f32; 3]; PD_COUNT],
    /// Relative responsivity of each photodiode (A = 1), dimensionless.
    pub pd_gain: [f32; PD_COUNT],
    /// Additive amplitude offset per channel `[pd][led]`, V.
    pub offset_v: [[f32; MAX_LEDS]; PD_COUNT],
}

impl ModelParams {
    /// MODEL.md §3 defaults: gamma 15/13 V·m², sigma 0.3 rad, LED1 nadir, LED2 tilted 0.30 rad
    /// toward -x, LEDs 4 cm apart along x (LED1 at +2 cm, LED2 at -2 cm, as `model::Beacon::paper_default`), PDs A (0,0), B (0.13,0),
    /// C (0,0.19) m. With `led_count == 3`, LED3 (gamma 13 V·m², sigma 0.3 rad) is tilted 0.30 rad
    /// toward -y, 4 cm from the centre along y.
    pub fn paper_default(led_count: u8) -> Self {
        let led1 = LedModel::from_tilt([0.02, 0.0, 0.0], 0.0, 0.0, 15.0, 0.3);
        let led2 = LedModel::from_tilt([-0.02, 0.0, 0.0], 0.30, core::f32::consts::PI, 13.0, 0.3);
        let led3 = LedModel::from_tilt(
            [0.0, 0.04, 0.0],
            0.30,
            -core::f32::consts::FRAC_PI_2,
            13.0,
            0.3,
        );
        ModelParams {
            led_count: led_count.clamp(2, MAX_LEDS as u8),
            leds: [led1, led2, led3],
            pd_body_m: [[0.0, 0.0, 0.0], [0.13, 0.0, 0.0], [0.0, 0.19, 0.0]],
            pd_gain: [1.0; PD_COUNT],
            offset_v: [[0.0; MAX_LEDS]; PD_COUNT],
        }
    }

    /// The nominal model of a configured beacon and receiver (the starting point of the fit):
    /// LED positions, axes, gains and widths from `beacon`, PD positions from `receiver`, unit
    /// responsivities and zero offsets.
    pub fn from_geometry(beacon: &crate::model::Beacon, receiver: &crate::model::Receiver) -> Self {
        let mut p = ModelParams::paper_default(2);
        p.led_count = beacon.led_count().clamp(1, MAX_LEDS) as u8;
        for (dst, led) in p.leds.iter_mut().zip(beacon.leds.iter()) {
            *dst = LedModel::from_tilt(
                led.position_m,
                led.tilt_rad,
                led.azimuth_rad,
                led.gain_v_m2,
                led.width_rad,
            );
        }
        p.pd_body_m = receiver.pd_positions_m;
        p
    }

    /// LEDs in use, clamped to `1..=MAX_LEDS`.
    pub fn leds_used(&self) -> usize {
        (self.led_count as usize).clamp(1, MAX_LEDS)
    }
}

/// Unit axis from its horizontal components (clamped so the axis stays a unit vector).
pub fn axis_from_xy<T: Real>(nx: T, ny: T) -> [T; 3] {
    let h2 = nx * nx + ny * ny;
    let one = T::of(1.0);
    if h2 < one {
        [nx, ny, -(one - h2).sqrt()]
    } else {
        let h = h2.sqrt();
        [nx / h, ny / h, T::of(0.0)]
    }
}

fn dot<T: Real>(a: [T; 3], b: [T; 3]) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Rotation matrix (body → world) of a unit quaternion `[w, x, y, z]`, row-major.
pub fn rotation<T: Real>(q: [T; 4]) -> [[T; 3]; 3] {
    let [w, x, y, z] = q;
    let one = T::of(1.0);
    let two = T::of(2.0);
    [
        [
            one - two * (y * y + z * z),
            two * (x * y - w * z),
            two * (x * z + w * y),
        ],
        [
            two * (x * y + w * z),
            one - two * (x * x + z * z),
            two * (y * z - w * x),
        ],
        [
            two * (x * z - w * y),
            two * (y * z + w * x),
            one - two * (x * x + y * y),
        ],
    ]
}

/// `R v`.
pub fn rotate<T: Real>(r: &[[T; 3]; 3], v: [T; 3]) -> [T; 3] {
    [dot(r[0], v), dot(r[1], v), dot(r[2], v)]
}

/// Log amplitude (without offset) of eq. 1 for one LED / photodiode pair, or `None` when the
/// photodiode faces away from the LED or sits on it.
///
/// `ln_gain = ln gamma_i + ln g_j`, `k = 1 / (2 sigma_i^2)`; `pd` is the PD position and `normal`
/// its unit normal, both in the world frame.
pub fn ln_amplitude<T: Real>(
    led_pos: [T; 3],
    axis: [T; 3],
    ln_gain: T,
    k: T,
    pd: [T; 3],
    normal: [T; 3],
) -> Option<T> {
    let d = [pd[0] - led_pos[0], pd[1] - led_pos[1], pd[2] - led_pos[2]];
    let d2 = dot(d, d);
    if !(d2 > T::of(1e-6)) {
        return None;
    }
    let dd = d2.sqrt();
    let md = -dot(normal, d);
    if !(md > T::of(0.0)) {
        return None;
    }
    let mut u = dot(axis, d) / dd;
    if u > T::of(1.0) {
        u = T::of(1.0);
    }
    if u < T::of(-1.0) {
        u = T::of(-1.0);
    }
    let th = u.acos();
    let v = ln_gain - k * th * th + (md / (d2 * dd)).ln();
    if v.finite() { Some(v) } else { None }
}

/// Amplitudes `[pd][led]` the model predicts at a pose (position of PD A in the world frame, m;
/// orientation body → world `[w, x, y, z]`), offsets included. Zero where eq. 1 gives no light.
pub fn amplitudes(
    params: &ModelParams,
    position_m: [f32; 3],
    q_wxyz: [f32; 4],
) -> [[f32; MAX_LEDS]; PD_COUNT] {
    let r = rotation(q_wxyz);
    let normal = [r[0][2], r[1][2], r[2][2]];
    let mut out = [[0.0f32; MAX_LEDS]; PD_COUNT];
    for (j, row) in out.iter_mut().enumerate() {
        let lever = rotate(&r, params.pd_body_m[j]);
        let pd = [
            position_m[0] + lever[0],
            position_m[1] + lever[1],
            position_m[2] + lever[2],
        ];
        for (i, led) in params.leds.iter().enumerate().take(params.leds_used()) {
            let ln_gain = libm::logf(led.gamma_v_m2 * params.pd_gain[j]);
            let k = 0.5 / (led.sigma_rad * led.sigma_rad);
            row[i] = match ln_amplitude(led.position_m, led.axis(), ln_gain, k, pd, normal) {
                Some(l) => libm::expf(l) + params.offset_v[j][i],
                None => params.offset_v[j][i],
            };
        }
    }
    out
}

/// One LED's model constants in the form the estimator step uses (computed once).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LedPre {
    /// LED position, world frame, m.
    pub position_m: [f32; 3],
    /// Unit emission axis, world frame.
    pub axis: [f32; 3],
    /// `ln gamma_i`.
    pub ln_gamma: f32,
    /// `1 / (2 sigma_i^2)`, 1/rad².
    pub k: f32,
}

impl LedPre {
    /// Precomputes one LED's constants.
    pub fn new(led: &LedModel) -> Self {
        LedPre {
            position_m: led.position_m,
            axis: led.axis(),
            ln_gamma: libm::logf(led.gamma_v_m2),
            k: 0.5 / (led.sigma_rad * led.sigma_rad),
        }
    }
}

/// One channel's model value in split form and its gradient with respect to the body position
/// and yaw. `ln V = expo + ln(geo)`; keeping `geo` linear lets the estimator form the innovation
/// `ln(V_meas / geo) - expo` with a single logarithm per channel.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ChannelJac {
    /// `ln gamma_i + ln g_j - theta² / (2 sigma_i²)`.
    pub expo: f32,
    /// `cos phi_j / D_ij²`, 1/m².
    pub geo: f32,
    /// `d ln V / d (x, y, z)` of the body origin, 1/m.
    pub d_pos: [f32; 3],
    /// `d ln V / d yaw` (rotation about world z), 1/rad.
    pub d_yaw: f32,
}

impl ChannelJac {
    /// Predicted `ln V` (no offset).
    pub fn ln_v(&self) -> f32 {
        self.expo + libm::logf(self.geo)
    }

    /// `ln(v) - ln V_pred` for an offset-corrected amplitude `v > 0` (one logarithm).
    pub fn residual(&self, v: f32) -> f32 {
        libm::logf(v / self.geo) - self.expo
    }
}

/// Evaluates one channel with its analytic gradient (f32, the estimator path).
///
/// `pd` and `normal` are the PD position and normal in the world frame, `lever = R b_j` the PD's
/// offset from the body origin in the world frame, `ln_gain_pd = ln g_j`. A yaw change rotates
/// both the lever and the normal about world z.
pub fn ln_amplitude_jac(
    led: &LedPre,
    ln_gain_pd: f32,
    pd: [f32; 3],
    normal: [f32; 3],
    lever: [f32; 3],
) -> Option<ChannelJac> {
    let d = [
        pd[0] - led.position_m[0],
        pd[1] - led.position_m[1],
        pd[2] - led.position_m[2],
    ];
    let d2 = dot(d, d);
    if !(d2 > 1e-6) {
        return None;
    }
    let inv_dd = 1.0 / libm::sqrtf(d2);
    let inv_d2 = inv_dd * inv_dd;
    let md = -dot(normal, d);
    if !(md > 0.0) {
        return None;
    }
    let u = (dot(led.axis, d) * inv_dd).clamp(-1.0, 1.0);
    let th = libm::acosf(u);
    let expo = led.ln_gamma + ln_gain_pd - led.k * th * th;
    let geo = md * inv_d2 * inv_dd;
    // theta / sin(theta) -> 1 as theta -> 0; sin from u avoids a second transcendental.
    let s2 = 1.0 - u * u;
    let th_over_s = if s2 > 1e-8 { th / libm::sqrtf(s2) } else { 1.0 };
    let c_th = 2.0 * led.k * th_over_s * inv_dd;
    let inv_md = 1.0 / md;
    let three_inv_d2 = 3.0 * inv_d2;
    let u_inv_dd = u * inv_dd;
    let mut g = [0.0f32; 3];
    for a in 0..3 {
        // d(-k th²)/dd + d ln(-m·d)/dd + d(-1.5 ln D²)/dd
        g[a] = c_th * (led.axis[a] - u_inv_dd * d[a]) - normal[a] * inv_md - three_inv_d2 * d[a];
    }
    // yaw: pd moves by ez × lever, the normal turns by ez × normal.
    let d_yaw = g[1] * lever[0] - g[0] * lever[1] + (d[0] * normal[1] - d[1] * normal[0]) * inv_md;
    if !(expo.is_finite()
        && geo > 0.0
        && geo.is_finite()
        && g[0].is_finite()
        && g[1].is_finite()
        && g[2].is_finite()
        && d_yaw.is_finite())
    {
        return None;
    }
    Some(ChannelJac {
        expo,
        geo,
        d_pos: g,
        d_yaw,
    })
}
