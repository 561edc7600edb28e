//! Unit tests of full mode against a small self-contained twin built on the same eq. 1 (the
//! project's digital twin, inlock-sim, is the end-to-end yardstick; these tests pin the maths).
extern crate std;
use std::vec::Vec;

use super::fit::{FitOptions, ModelSample, fit_model};
use super::model::{
    LedPre, ModelParams, Shape, amplitudes, ln_amplitude, ln_amplitude_jac, rotate, rotation,
};
use super::solve::{Meas, Pre, multistart};
use super::tilt::{TiltFilter, TiltGains, tilt_quaternion};
use super::{FullConfig, FullEstimator, ModelCalibration};
use crate::types::{ImuSample, Input, MAX_LEDS, OpticalFrame, PD_COUNT};

use crate::testing::XorShift as Rng;

fn quat_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// Pose at time t of a figure-eight (radius `r` m, period `per` s) at `height` m, with a small
/// roll/pitch wobble (floor unevenness) and a gentle height ramp `ramp_m`.
#[derive(Clone, Copy)]
struct Traj {
    cx: f64,
    cy: f64,
    r: f64,
    per: f64,
    height: f64,
    tilt: f64,
    ramp_m: f64,
}

struct TruePose {
    p: [f64; 3],
    q: [f64; 4],
    yaw: f64,
}

impl Traj {
    fn pos_xy(&self, t: f64) -> [f64; 2] {
        let w = 2.0 * core::f64::consts::PI / self.per;
        [
            self.cx + self.r * libm::sin(w * t),
            self.cy + 0.5 * self.r * libm::sin(2.0 * w * t),
        ]
    }
    fn pose(&self, t: f64) -> TruePose {
        let h = 1e-4;
        let a = self.pos_xy(t - h);
        let b = self.pos_xy(t + h);
        let yaw = libm::atan2(b[1] - a[1], b[0] - a[0]);
        let roll = self.tilt * libm::sin(1.3 * t);
        let pitch = self.tilt * libm::cos(0.9 * t);
        let xy = self.pos_xy(t);
        let z = -self.height + self.ramp_m * libm::sin(0.2 * t);
        let qz = [libm::cos(yaw / 2.0), 0.0, 0.0, libm::sin(yaw / 2.0)];
        let qy = [libm::cos(pitch / 2.0), 0.0, libm::sin(pitch / 2.0), 0.0];
        let qx = [libm::cos(roll / 2.0), libm::sin(roll / 2.0), 0.0, 0.0];
        TruePose {
            p: [xy[0], xy[1], z],
            q: quat_mul(quat_mul(qz, qy), qx),
            yaw,
        }
    }
}

fn conj(q: [f64; 4]) -> [f64; 4] {
    [q[0], -q[1], -q[2], -q[3]]
}

fn q32(q: [f64; 4]) -> [f32; 4] {
    [q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32]
}

/// Noisy IMU + optical inputs and the true poses at the optical frames.
struct Run {
    inputs: Vec<Input>,
    truth: Vec<(u64, TruePose)>,
}

impl Run {
    /// Each optical frame with its truth: time, µs, pose and amplitudes.
    fn optical_frames(&self) -> impl Iterator<Item = (u64, &TruePose, &OpticalFrame)> {
        let frames = self.inputs.iter().filter_map(|inp| match inp {
            Input::Optical(f) => Some(f),
            _ => None,
        });
        self.truth
            .iter()
            .zip(frames)
            .map(|((t_us, tp), f)| (*t_us, tp, f))
    }
}

#[derive(Clone, Copy)]
struct RunCfg {
    seconds: f64,
    optical_hz: f64,
    noise_rel: f64,
    noise_abs: f64,
    gyro_bias_z: f64,
    occlude: Option<(f64, f64, usize)>,
    blackout: Option<(f64, f64)>,
}

fn simulate(truth_model: &ModelParams, tr: &Traj, rc: &RunCfg, seed: u64) -> Run {
    let mut rng = Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    let mut inputs = Vec::new();
    let mut truth = Vec::new();
    let imu_dt = 0.01;
    let opt_dt = 1.0 / rc.optical_hz;
    let mut t_imu = 0.0;
    let mut t_opt = opt_dt;
    let g = 9.80665;
    while t_imu < rc.seconds || t_opt < rc.seconds {
        if t_imu <= t_opt {
            let h = 1e-3;
            let q0 = tr.pose(t_imu - h).q;
            let q1 = tr.pose(t_imu + h).q;
            // body rate: q0* ⊗ q1 ≈ [1, ω h]
            let dq = quat_mul(conj(q0), q1);
            let mut w = [dq[1] / h, dq[2] / h, dq[3] / h];
            let pm = tr.pose(t_imu - h).p;
            let pc = tr.pose(t_imu).p;
            let pp = tr.pose(t_imu + h).p;
            let acc_w = [
                (pp[0] - 2.0 * pc[0] + pm[0]) / (h * h),
                (pp[1] - 2.0 * pc[1] + pm[1]) / (h * h),
                (pp[2] - 2.0 * pc[2] + pm[2]) / (h * h) + g,
            ];
            let qc = tr.pose(t_imu).q;
            let rt = rotation(conj(qc));
            let mut a = rotate(&rt, acc_w);
            w[2] += rc.gyro_bias_z;
            for v in w.iter_mut() {
                *v += 0.003 * rng.gauss();
            }
            for v in a.iter_mut() {
                *v += 0.02 * rng.gauss();
            }
            inputs.push(Input::Imu(ImuSample {
                t_us: (t_imu * 1e6) as u64,
                gyro_rad_s: [w[0] as f32, w[1] as f32, w[2] as f32],
                accel_m_s2: [a[0] as f32, a[1] as f32, a[2] as f32],
            }));
            t_imu += imu_dt;
        } else {
            let tp = tr.pose(t_opt);
            let mut amp = amplitudes(
                truth_model,
                [tp.p[0] as f32, tp.p[1] as f32, tp.p[2] as f32],
                q32(tp.q),
            );
            for (j, row) in amp.iter_mut().enumerate() {
                for v in row.iter_mut().take(truth_model.leds_used()) {
                    let n = f64::from(*v) * rc.noise_rel * rng.gauss() + rc.noise_abs * rng.gauss();
                    *v = ((f64::from(*v) + n) as f32).clamp(0.0, 3.3);
                    if let Some((t0, t1, pd)) = rc.occlude
                        && t_opt >= t0
                        && t_opt < t1
                        && j == pd
                    {
                        *v *= 0.3;
                    }
                    if let Some((t0, t1)) = rc.blackout
                        && t_opt >= t0
                        && t_opt < t1
                    {
                        *v = 0.0;
                    }
                }
            }
            let t_us = (t_opt * 1e6) as u64;
            inputs.push(Input::Optical(OpticalFrame {
                t_us,
                amplitude_v: amp,
                led_count: truth_model.led_count,
            }));
            truth.push((t_us, tp));
            t_opt += opt_dt;
        }
    }
    Run { inputs, truth }
}

/// A "true" beacon that differs from the nominal one, so calibration has something to find.
fn true_model(leds: u8) -> ModelParams {
    let mut p = ModelParams::paper_default(leds);
    p.leds[0].gamma_v_m2 = 14.2;
    p.leds[1].gamma_v_m2 = 13.6;
    p.leds[2].gamma_v_m2 = 12.5;
    p.leds[0].sigma_rad = 0.31;
    p.leds[1].sigma_rad = 0.29;
    p.leds[0].axis_xy = [0.01, -0.005];
    p.leds[1].axis_xy = [-0.31, 0.01];
    p.pd_body_m[1] = [0.131, 0.002, 0.0];
    p.pd_body_m[2] = [-0.001, 0.188, 0.0];
    p.pd_gain = [1.0, 1.03, 0.98];
    p.offset_v[0][0] = 0.004;
    p
}

fn calibration_samples(truth: &ModelParams, seed: u64) -> Vec<ModelSample> {
    // A lawnmower-like sweep: a slow large figure-eight at two heights gives the fit range.
    let mut out = Vec::new();
    for (k, h) in [1.6, 2.4].iter().enumerate() {
        let tr = Traj {
            cx: 0.0,
            cy: 0.0,
            r: 1.0,
            per: 60.0,
            height: *h,
            tilt: 0.02,
            ramp_m: 0.0,
        };
        let rc = RunCfg {
            seconds: 60.0,
            optical_hz: 33.0,
            noise_rel: 0.01,
            noise_abs: 0.002,
            gyro_bias_z: 0.0,
            occlude: None,
            blackout: None,
        };
        let run = simulate(truth, &tr, &rc, seed + k as u64);
        for (t_us, tp, f) in run.optical_frames() {
            // A common-mode beacon gain drift (LED power), ±5 % over 17 s, which the fit
            // must separate from the geometry.
            let t_s = t_us as f64 * 1e-6 + 100.0 * k as f64;
            let gain = 1.0 + 0.05 * libm::sin(2.0 * core::f64::consts::PI * t_s / 17.0);
            let mut amp = f.amplitude_v;
            for v in amp.iter_mut().flatten() {
                // Clipped values stay clipped (the twin clips before this drift is applied).
                if *v < 3.29 {
                    *v = ((f64::from(*v) * gain) as f32).min(3.3);
                }
            }
            out.push(ModelSample {
                position_m: [tp.p[0] as f32, tp.p[1] as f32, tp.p[2] as f32],
                q_wxyz: q32(tp.q),
                amplitude_v: amp,
                frame: out.len() as u32,
                still: false,
            });
        }
    }
    out
}

#[test]
fn jacobian_matches_finite_differences() {
    jacobian_matches_finite_differences_for(&ModelParams::paper_default(3));
}

#[test]
fn jacobian_with_shape_corrections_matches_finite_differences() {
    // Corrections of the size a diffused LED and a non-cosine photodiode need (ln V changes of
    // order one at the edge of their range), every term non-zero.
    let mut params = ModelParams::paper_default(3);
    let spline = |n: u8, c: &[f32]| {
        let mut s = super::shape::AngleSpline {
            intervals: n,
            ..Default::default()
        };
        s.coefficients[..c.len()].copy_from_slice(c);
        s
    };
    params.leds[0].pattern = spline(4, &[0.2, -0.1, -0.5, -1.5, -2.5, -3.0, -3.2]);
    params.leds[1].pattern = spline(2, &[0.1, 0.3, -0.2, -0.8, -1.0]);
    params.leds[2].pattern = spline(
        8,
        &[
            0.0, 0.1, 0.0, -0.2, -0.4, -0.5, -0.9, -1.0, -1.4, -1.5, -1.6,
        ],
    );
    params.pd_response = spline(1, &[0.05, -0.1, -0.3, -0.6]);
    jacobian_matches_finite_differences_for(&params);
}

fn jacobian_matches_finite_differences_for(params: &ModelParams) {
    let pre = Pre::new(params);
    let q = [0.99f64, 0.03, -0.02, 0.12];
    let n = libm::sqrt(q.iter().map(|v| v * v).sum::<f64>());
    let q = [q[0] / n, q[1] / n, q[2] / n, q[3] / n];
    for &(x, y, z, yaw) in &[
        (0.3f64, -0.4f64, -2.0f64, 0.7f64),
        (-0.8, 0.6, -1.5, -2.5),
        (0.05, 0.02, -3.0, 3.0),
    ] {
        let qz = [libm::cos(yaw / 2.0), 0.0, 0.0, libm::sin(yaw / 2.0)];
        let qq = quat_mul(qz, q);
        let r = rotation(qq);
        let normal = [r[0][2], r[1][2], r[2][2]];
        for j in 0..PD_COUNT {
            let b = [
                f64::from(params.pd_body_m[j][0]),
                f64::from(params.pd_body_m[j][1]),
                0.0,
            ];
            let lever = rotate(&r, b);
            for i in 0..3 {
                let led: &LedPre = &pre.leds[i];
                let pd = [x + lever[0], y + lever[1], z + lever[2]];
                let f32v = |v: [f64; 3]| [v[0] as f32, v[1] as f32, v[2] as f32];
                let jac = ln_amplitude_jac(
                    led,
                    pre.response.as_ref(),
                    0.0,
                    f32v(pd),
                    f32v(normal),
                    f32v(lever),
                )
                .expect("visible");
                let shape = Shape::<f64>::of(&params.leds[i].pattern, &params.pd_response);
                let f = |pp: [f64; 3], yaw_d: f64| {
                    let qz = [
                        libm::cos((yaw + yaw_d) / 2.0),
                        0.0,
                        0.0,
                        libm::sin((yaw + yaw_d) / 2.0),
                    ];
                    let r = rotation(quat_mul(qz, q));
                    let lever = rotate(&r, b);
                    let lp = [
                        f64::from(led.position_m[0]),
                        f64::from(led.position_m[1]),
                        f64::from(led.position_m[2]),
                    ];
                    let ax = [
                        f64::from(led.axis[0]),
                        f64::from(led.axis[1]),
                        f64::from(led.axis[2]),
                    ];
                    ln_amplitude(
                        lp,
                        ax,
                        f64::from(led.ln_gamma),
                        f64::from(led.k),
                        &shape,
                        [pp[0] + lever[0], pp[1] + lever[1], pp[2] + lever[2]],
                        [r[0][2], r[1][2], r[2][2]],
                    )
                    .expect("visible")
                };
                let h = 1e-6;
                let p0 = [x, y, z];
                for a in 0..3 {
                    let mut pp = p0;
                    pp[a] += h;
                    let mut pm = p0;
                    pm[a] -= h;
                    let fd = (f(pp, 0.0) - f(pm, 0.0)) / (2.0 * h);
                    // f32 analytic gradient vs f64 central difference: 1e-3 relative plus 1e-3/m absolute.
                    assert!(
                        (f64::from(jac.d_pos[a]) - fd).abs() < 1e-3 * fd.abs() + 1e-3,
                        "pd {j} led {i} axis {a}: {} vs {fd}",
                        jac.d_pos[a]
                    );
                }
                let fd = (f(p0, h) - f(p0, -h)) / (2.0 * h);
                assert!(
                    (f64::from(jac.d_yaw) - fd).abs() < 1e-3 * fd.abs() + 1e-3,
                    "yaw pd {j} led {i}: {} vs {fd}",
                    jac.d_yaw
                );
                assert!((f64::from(jac.ln_v()) - f(p0, 0.0)).abs() < 1e-5);
            }
        }
    }
}

#[test]
fn tilt_quaternion_maps_up_to_z() {
    for u in [[0.0f32, 0.0, 1.0], [0.1, -0.05, 0.99], [-0.2, 0.1, 0.97]] {
        let n = libm::sqrtf(u.iter().map(|v| v * v).sum::<f32>());
        let u = [u[0] / n, u[1] / n, u[2] / n];
        let r = rotation(tilt_quaternion(u));
        let z = rotate(&r, u);
        assert!(
            (z[0]).abs() < 1e-6 && (z[1]).abs() < 1e-6 && (z[2] - 1.0).abs() < 1e-6,
            "{z:?}"
        );
    }
}

fn drift_options() -> FitOptions {
    FitOptions {
        profile_common_gain: true,
        ..FitOptions::default()
    }
}

#[test]
fn fit_recovers_the_true_beacon() {
    let truth = true_model(2);
    let samples = calibration_samples(&truth, 7);
    let cal = fit_model(&samples, &ModelParams::paper_default(2), &drift_options()).expect("fit");
    let p = cal.params;
    // With 1 % / 2 mV noise over ~4000 frames the parameters are determined to well below these.
    for i in 0..2 {
        assert!(
            (p.leds[i].gamma_v_m2 / truth.leds[i].gamma_v_m2 - 1.0).abs() < 0.01,
            "gamma {i}: {}",
            p.leds[i].gamma_v_m2
        );
        assert!(
            (p.leds[i].sigma_rad - truth.leds[i].sigma_rad).abs() < 0.003,
            "sigma {i}: {}",
            p.leds[i].sigma_rad
        );
        for a in 0..2 {
            assert!(
                (p.leds[i].axis_xy[a] - truth.leds[i].axis_xy[a]).abs() < 0.003,
                "axis {i}: {:?}",
                p.leds[i].axis_xy
            );
        }
    }
    for j in 1..3 {
        for a in 0..2 {
            assert!(
                (p.pd_body_m[j][a] - truth.pd_body_m[j][a]).abs() < 0.002,
                "pd {j}: {:?}",
                p.pd_body_m[j]
            );
        }
        assert!(
            (p.pd_gain[j] - truth.pd_gain[j]).abs() < 0.005,
            "gain {j}: {}",
            p.pd_gain[j]
        );
    }
    // Noise model: the twin used 1 % and 2 mV.
    assert!(
        (cal.noise_rel - 0.01).abs() < 0.002,
        "noise_rel {}",
        cal.noise_rel
    );
    assert!(
        (cal.noise_abs_v - 0.002).abs() < 0.001,
        "noise_abs {}",
        cal.noise_abs_v
    );
    // Residuals: LED1 is bright everywhere, so its log residual is the 1 % proportional noise
    // (plus at most ~0.2 % from the 2 mV term); LED2 is tilted away and dim at the far edge, where
    // 2 mV / V dominates, so its RMS is larger but bounded by the noise model at its smallest
    // amplitudes (< 0.06 for V > 0.04 V).
    for j in 0..PD_COUNT {
        let r1 = cal.residual_rms_ln[j][0];
        // Profiling the frame's common gain removes one of its six degrees of freedom:
        // 1 % × sqrt(5/6) ≈ 0.0091 expected.
        assert!(r1 > 0.0075 && r1 < 0.0125, "LED1 residual pd {j}: {r1}");
        let r2 = cal.residual_rms_ln[j][1];
        assert!(r2 > r1 && r2 < 0.06, "LED2 residual pd {j}: {r2}");
    }
}

struct Errors {
    pos_rmse: f64,
    yaw_rmse: f64,
    z_rmse: f64,
    max_pos: f64,
    frames: usize,
}

fn run_estimator(cal: &ModelCalibration, cfg: &FullConfig, run: &Run, skip_s: f64) -> Errors {
    let mut est = FullEstimator::new(cfg, cal);
    let mut it = run.truth.iter();
    let (mut sp, mut sy, mut sz, mut n, mut maxp) = (0.0, 0.0, 0.0, 0usize, 0.0f64);
    for inp in &run.inputs {
        if let Some(e) = est.push(inp) {
            let (t_us, tp) = it.next().expect("truth per frame");
            for v in e.position_m.iter().chain(e.q_wxyz.iter()) {
                assert!(v.is_finite());
            }
            if (*t_us as f64) * 1e-6 < skip_s {
                continue;
            }
            let q = e.q_wxyz;
            let yaw = libm::atan2(
                2.0 * f64::from(q[0] * q[3] + q[1] * q[2]),
                1.0 - 2.0 * f64::from(q[2] * q[2] + q[3] * q[3]),
            );
            let mut dy = yaw - tp.yaw;
            while dy > core::f64::consts::PI {
                dy -= 2.0 * core::f64::consts::PI;
            }
            while dy < -core::f64::consts::PI {
                dy += 2.0 * core::f64::consts::PI;
            }
            let dx = f64::from(e.position_m[0]) - tp.p[0];
            let dyy = f64::from(e.position_m[1]) - tp.p[1];
            let dz = f64::from(e.position_m[2]) - tp.p[2];
            let d2 = dx * dx + dyy * dyy;
            maxp = maxp.max(libm::sqrt(d2));
            sp += d2;
            sy += dy * dy;
            sz += dz * dz;
            n += 1;
        }
    }
    let nf = n.max(1) as f64;
    Errors {
        pos_rmse: libm::sqrt(sp / nf),
        yaw_rmse: libm::sqrt(sy / nf),
        z_rmse: libm::sqrt(sz / nf),
        max_pos: maxp,
        frames: n,
    }
}

fn default_run_cfg() -> RunCfg {
    RunCfg {
        seconds: 40.0,
        optical_hz: 33.0,
        noise_rel: 0.01,
        noise_abs: 0.002,
        gyro_bias_z: 0.01,
        occlude: None,
        blackout: None,
    }
}

fn calibrated(leds: u8) -> ModelCalibration {
    let truth = true_model(leds);
    let samples = calibration_samples(&truth, 11);
    fit_model(
        &samples,
        &ModelParams::paper_default(leds),
        &drift_options(),
    )
    .expect("fit")
}

#[test]
fn tracks_a_figure_eight_with_height_ramp_and_tilt_without_diverging() {
    let cal = calibrated(2);
    let truth = true_model(2);
    let tr = Traj {
        cx: 0.3,
        cy: -0.4,
        r: 0.6,
        per: 25.0,
        height: 2.0,
        tilt: 0.03,
        ramp_m: 0.1,
    };
    let run = simulate(&truth, &tr, &default_run_cfg(), 3);
    // This world's accelerometer has no bias, and its receiver rocks by 30 mrad (a bumpy chassis
    // rather than a floor). With the default bias removal the receiver is taken as level until
    // the bias has been learnt for 10 s, which here costs up to 0.24 m in the first seconds
    // (measured); the estimator is told there is no bias to remove.
    let cfg = FullConfig {
        accel_bias_tau_s: 0.0,
        ..FullConfig::default()
    };
    let e = run_estimator(&cal, &cfg, &run, 3.0);
    std::println!(
        "pos {:.4} m, yaw {:.4} rad, z {:.4} m, max {:.3} m over {} frames",
        e.pos_rmse,
        e.yaw_rmse,
        e.z_rmse,
        e.max_pos,
        e.frames
    );
    // The comparison's divergence criterion is an error above 20 cm for more than 1 s; here no frame
    // after the start-up may exceed 20 cm at all.
    assert!(e.max_pos < 0.20, "max position error {} m", e.max_pos);
    // Full mode's accuracy goals (heading 0.02 rad, height 2 cm) are not for this world (1 %
    // amplitude noise, 10 cm ramp, 30 mrad rocking): they are measured on the digital twin
    // (`inlock-sim compare`).
}

#[test]
fn three_leds_improve_on_two() {
    let tr = Traj {
        cx: 0.0,
        cy: 0.5,
        r: 0.7,
        per: 30.0,
        height: 2.5,
        tilt: 0.02,
        ramp_m: 0.0,
    };
    let mut errs = [0.0f64; 2];
    for (k, leds) in [2u8, 3].iter().enumerate() {
        let cal = calibrated(*leds);
        let truth = true_model(*leds);
        for seed in 0..3 {
            let run = simulate(&truth, &tr, &default_run_cfg(), 100 + seed);
            errs[k] += run_estimator(&cal, &FullConfig::default(), &run, 3.0).pos_rmse / 3.0;
        }
    }
    std::println!("2 LEDs {:.4} m, 3 LEDs {:.4} m", errs[0], errs[1]);
    assert!(
        errs[1] < errs[0],
        "3 LEDs {} vs 2 LEDs {}",
        errs[1],
        errs[0]
    );
}

#[test]
fn mirror_sign_resolved_without_prior() {
    let cal = calibrated(2);
    let truth = true_model(2);
    let pre = Pre::new(&cal.params);
    let tilt = rotation([1.0f32, 0.0, 0.0, 0.0]);
    let cfg = FullConfig::default();
    for &(x, y, yaw) in &[
        (0.2f32, 0.6f32, 0.3f32),
        (0.2, -0.6, 0.3),
        (-0.5, -0.4, 2.0),
        (0.4, 0.35, -2.5),
        (0.0, -0.9, 1.57),
    ] {
        let q = [libm::cosf(yaw / 2.0), 0.0, 0.0, libm::sinf(yaw / 2.0)];
        let amp = amplitudes(&truth, [x, y, -2.0], q);
        let mut m = Meas::default();
        for j in 0..PD_COUNT {
            for i in 0..2 {
                m.v[j][i] = amp[j][i] - cal.params.offset_v[j][i];
                m.var[j][i] = 0.01 * 0.01;
            }
        }
        let (p, rms) = multistart(&pre, &m, &tilt, cfg.init_max_rms).expect("solution");
        assert!(rms < cfg.init_max_rms);
        // Noise-free input, calibrated (not exact) model: within 2 cm and 0.02 rad, right side.
        assert!(
            (p[0] - x).abs() < 0.02 && (p[1] - y).abs() < 0.02,
            "({x}, {y}) -> {p:?}"
        );
        assert!(
            (super::solve::wrap(p[3] - yaw)).abs() < 0.02,
            "yaw {yaw} -> {}",
            p[3]
        );
        assert!((p[2] + 2.0).abs() < 0.02);
    }
}

/// A noisy frame at pose `(x, y, z, yaw)` (1.7 % amplitude noise), or `None` where a channel is
/// too dark to use.
fn noisy_frame(
    truth: &ModelParams,
    cal: &ModelCalibration,
    pose: [f32; 4],
    rng: &mut Rng,
) -> Option<Meas> {
    let [x, y, z, yaw] = pose;
    let q = [libm::cosf(yaw / 2.0), 0.0, 0.0, libm::sinf(yaw / 2.0)];
    let amp = amplitudes(truth, [x, y, z], q);
    let mut m = Meas::default();
    for j in 0..PD_COUNT {
        for i in 0..2 {
            let v = amp[j][i] * (1.0 + 0.01 * (rng.unit_f32() * 2.0 - 1.0) * 1.7);
            m.v[j][i] = v - cal.params.offset_v[j][i];
            m.var[j][i] = 0.01 * 0.01;
        }
    }
    m.v.iter()
        .all(|row| row[0] > 0.02 && row[1] > 0.02)
        .then_some(m)
}

/// Within 10 cm and 0.1 rad of `truth`: the right basin (noise and the calibrated model's own
/// error move the minimum by centimetres at 3 m; the wrong basins are decimetres off).
fn near(p: [f32; 4], truth: [f32; 4]) -> bool {
    let d =
        ((p[0] - truth[0]).powi(2) + (p[1] - truth[1]).powi(2) + (p[2] - truth[2]).powi(2)).sqrt();
    d < 0.1 && super::solve::wrap(p[3] - truth[3]).abs() < 0.1
}

/// The multi-start's successive halving (every start a few iterations, the lowest few to
/// convergence, the rest only when those do not fit) against running every start to
/// convergence, on poses over the whole floor at 1.5-3 m depth with measurement noise, on two
/// seeds: the true pose whenever the exhaustive solve finds it; and at a pose where the three
/// cheapest starts after the first round are all in wrong basins (found in review), every time.
#[test]
fn successive_halving_finds_the_exhaustive_multistarts_solution() {
    use super::solve::solve_from;
    let cal = calibrated(2);
    let truth = true_model(2);
    let pre = Pre::new(&cal.params);
    let tilt = rotation([1.0f32, 0.0, 0.0, 0.0]);
    let accept = FullConfig::default().init_max_rms;
    let exhaustive = |m: &Meas| {
        let mut best: Option<([f32; 4], f32)> = None;
        for &yaw0 in &[
            0.0,
            core::f32::consts::FRAC_PI_2,
            core::f32::consts::PI,
            -core::f32::consts::FRAC_PI_2,
        ] {
            for &y0 in &[0.5f32, -0.5] {
                if let Some((p, c, _)) = solve_from(&pre, m, &tilt, [0.0, y0, -2.0, yaw0], 25)
                    && best.is_none_or(|b| c < b.1)
                {
                    best = Some((p, c));
                }
            }
        }
        best
    };
    let (mut found, mut cases) = (0, 0);
    for seed in [0x5eed_1234_abcd_0042u64, 0x0dd_ba11_cafe_f00d] {
        let mut rng = Rng(seed);
        for _ in 0..150 {
            let pose = [
                rng.unit_f32() * 2.0 - 1.0,
                rng.unit_f32() * 2.0 - 1.0,
                -1.5 - 1.5 * rng.unit_f32(),
                (rng.unit_f32() * 2.0 - 1.0) * core::f32::consts::PI,
            ];
            let Some(m) = noisy_frame(&truth, &cal, pose, &mut rng) else {
                continue;
            };
            if !exhaustive(&m).is_some_and(|(p, _)| near(p, pose)) {
                continue;
            }
            cases += 1;
            if multistart(&pre, &m, &tilt, accept)
                .is_some_and(|(p, r)| near(p, pose) && r <= accept)
            {
                found += 1;
            }
        }
    }
    std::println!("successive halving finds the true pose in {found} of {cases}");
    assert!(cases >= 200, "{cases} usable poses");
    assert_eq!(found, cases);
    // The pose where the cheapest three after four iterations are all wrong.
    let hard = [-0.914f32, -0.950, -1.502, -2.302];
    let mut rng = Rng(0x0123_4567_89ab_cdef);
    for draw in 0..50 {
        let m = noisy_frame(&truth, &cal, hard, &mut rng).expect("visible");
        let r = multistart(&pre, &m, &tilt, accept);
        assert!(
            r.is_some_and(|(p, rms)| near(p, hard) && rms <= accept),
            "draw {draw}: {r:?}"
        );
    }
}

#[test]
fn occluded_photodiode_is_dropped_alone_and_blackout_recovers() {
    let cal = calibrated(2);
    let truth = true_model(2);
    let tr = Traj {
        cx: 0.0,
        cy: -0.5,
        r: 0.6,
        per: 25.0,
        height: 2.0,
        tilt: 0.02,
        ramp_m: 0.0,
    };
    let mut rc = default_run_cfg();
    rc.occlude = Some((10.0, 14.0, 1));
    rc.blackout = Some((20.0, 23.0));
    let run = simulate(&truth, &tr, &rc, 5);
    let mut est = FullEstimator::new(&FullConfig::default(), &cal);
    let mut it = run.truth.iter();
    let mut worst_after_recovery = 0.0f64;
    let mut worst_during_occlusion = 0.0f64;
    for inp in &run.inputs {
        if let Some(e) = est.push(inp) {
            let (t_us, tp) = it.next().expect("truth");
            let t = *t_us as f64 * 1e-6;
            let err = libm::hypot(
                f64::from(e.position_m[0]) - tp.p[0],
                f64::from(e.position_m[1]) - tp.p[1],
            );
            if (10.5..14.0).contains(&t) {
                worst_during_occlusion = worst_during_occlusion.max(err);
            }
            if t > 24.0 {
                worst_after_recovery = worst_after_recovery.max(err);
            }
        }
    }
    let st = est.stats();
    std::println!("{st:?} occl {worst_during_occlusion:.3} after {worst_after_recovery:.3}");
    assert!(
        st.channels_gated > 150,
        "occluded channels must be gated: {st:?}"
    );
    assert!(
        st.inits >= 2,
        "blackout must trigger a re-initialisation: {st:?}"
    );
    // With PD B's two channels gone the other four still fix the pose: within 5 cm.
    assert!(worst_during_occlusion < 0.05, "{worst_during_occlusion}");
    assert!(worst_after_recovery < 0.05, "{worst_after_recovery}");
}

#[test]
fn frequency_division_at_100_hz_is_more_accurate() {
    let cal = calibrated(2);
    let truth = true_model(2);
    let tr = Traj {
        cx: 0.3,
        cy: 0.4,
        r: 0.6,
        per: 25.0,
        height: 2.0,
        tilt: 0.02,
        ramp_m: 0.0,
    };
    let (mut e33, mut e100) = (0.0, 0.0);
    // This world's offsets are fixed and calibrated (`true_model`, fitted with `fit_offsets`),
    // so the run-to-run offset states have nothing to learn: they are off here. Learning them
    // where there is nothing to learn costs accuracy (100 Hz: 0.009 -> 0.025 m in this test, the
    // faster rate locks the offsets in sooner); in the twin, whose demodulator offsets are
    // redrawn every run, it halves the error (`inlock-sim compare`).
    let fc = FullConfig {
        offset_learn_after_s: f32::INFINITY,
        ..FullConfig::default()
    };
    for seed in 0..3 {
        let run = simulate(&truth, &tr, &default_run_cfg(), 40 + seed);
        e33 += run_estimator(&cal, &fc, &run, 3.0).pos_rmse;
        let mut rc = default_run_cfg();
        rc.optical_hz = 100.0;
        let run = simulate(&truth, &tr, &rc, 40 + seed);
        e100 += run_estimator(&cal, &fc, &run, 3.0).pos_rmse;
    }
    std::println!("33 Hz {:.4} m, 100 Hz {:.4} m", e33 / 3.0, e100 / 3.0);
    assert!(e100 < e33);
}

#[test]
fn garbage_never_poisons_the_state() {
    let cal = calibrated(2);
    let mut est = FullEstimator::new(&FullConfig::default(), &cal);
    let mut rng = Rng(99);
    let vals = [f32::NAN, f32::INFINITY, -1.0, 0.0, 3.3, 1e-30, 1e30, 0.5];
    for k in 0..3000u64 {
        let pick = |rng: &mut Rng| vals[(rng.unit_f64() * vals.len() as f64) as usize % vals.len()];
        if k % 3 == 0 {
            let mut a = [[0.0f32; MAX_LEDS]; PD_COUNT];
            for row in a.iter_mut() {
                for v in row.iter_mut() {
                    *v = if rng.unit_f64() < 0.5 {
                        pick(&mut rng)
                    } else {
                        (rng.unit_f64() * 3.0) as f32
                    };
                }
            }
            let t = if rng.unit_f64() < 0.05 {
                k * 100
            } else {
                k * 10_000
            };
            let e = est.push_optical(&OpticalFrame {
                t_us: t,
                amplitude_v: a,
                led_count: if rng.unit_f64() < 0.5 { 2 } else { 3 },
            });
            for v in e
                .position_m
                .iter()
                .chain(e.q_wxyz.iter())
                .chain(e.position_cov_m2.iter())
            {
                assert!(v.is_finite(), "{e:?}");
            }
        } else {
            let g = [pick(&mut rng), (rng.unit_f64() - 0.5) as f32, 0.0];
            let a = [(rng.unit_f64() - 0.5) as f32, pick(&mut rng), 9.8];
            let _ = est.push_imu(&ImuSample {
                t_us: k * 10_000,
                gyro_rad_s: g,
                accel_m_s2: a,
            });
        }
    }
    assert!(est.state().iter().all(|v| v.is_finite()));
}

#[test]
fn model_matches_core_eq1() {
    use crate::model::{Beacon, Pose, Receiver, amplitudes as core_amplitudes};
    let beacon = Beacon::paper_default();
    let receiver = Receiver::paper_default();
    let params = ModelParams::from_geometry(&beacon, &receiver);
    for &(x, y, z, r, p, yw) in &[
        (0.3f32, 0.9f32, -2.0f32, 0.02f32, -0.01f32, 0.5f32),
        (-1.0, 0.2, -1.5, 0.0, 0.0, 3.0),
        (0.1, -0.7, -3.0, -0.03, 0.02, -1.2),
    ] {
        let pose = Pose::from_rpy([x, y, z], r, p, yw);
        let a = core_amplitudes(&beacon, &receiver, &pose);
        let b = amplitudes(&params, pose.position_m, pose.q_wxyz);
        for j in 0..PD_COUNT {
            for i in 0..2 {
                // Same eq. 1 evaluated by two implementations in f32: 1e-4 relative.
                assert!(
                    (a[j][i] - b[j][i]).abs() <= 1e-4 * a[j][i].abs() + 1e-7,
                    "pd {j} led {i}: core {} full {}",
                    a[j][i],
                    b[j][i]
                );
            }
        }
    }
}

#[test]
fn last_update_replays_the_step_exactly() {
    let cal = calibrated(2);
    let truth = true_model(2);
    let tr = Traj {
        cx: 0.3,
        cy: 0.4,
        r: 0.6,
        per: 25.0,
        height: 2.0,
        tilt: 0.0,
        ramp_m: 0.0,
    };
    let run = simulate(&truth, &tr, &default_run_cfg(), 5);
    let mut est = FullEstimator::new(&FullConfig::default(), &cal);
    let (mut reports, mut nis_sum, mut dof_sum) = (0usize, 0.0f64, 0usize);
    for inp in &run.inputs {
        let before = est.stats();
        if est.push(inp).is_none() {
            continue;
        }
        let after = est.stats();
        let Some(r) = est.last_update() else {
            // No report: the frame made no update (initialisation or coasting).
            assert!(after.inits > before.inits || !est.initialised());
            continue;
        };
        reports += 1;
        // One row per channel, and the replay gates exactly what the step gated.
        assert_eq!(r.rows.len(), 6);
        assert_eq!(
            usize::from(r.dof),
            (after.channels_used - before.channels_used) as usize
        );
        let gated = r
            .rows
            .iter()
            .filter(|w| w.status == crate::types::RowStatus::Gated)
            .count();
        assert_eq!(
            gated,
            (after.channels_gated - before.channels_gated) as usize
        );
        assert!(r.nis.is_finite() && r.nis >= 0.0);
        nis_sum += f64::from(r.nis);
        dof_sum += usize::from(r.dof);
    }
    assert!(reports > 1000, "{reports} reports");
    // Consistency: the mean NIS per degree of freedom of a tuned filter is near 1; the model's
    // floor and noise scale make it conservative, so only a gross mismatch (10x) fails.
    let per_dof = nis_sum / dof_sum as f64;
    std::println!("mean NIS per dof {per_dof:.3} over {reports} frames");
    assert!((0.1..10.0).contains(&per_dof), "{per_dof}");
}

/// The tilt filter driven by a robot turning at `rate(t)` rad/s on a surface of world-fixed
/// slope `(sx, sy)` (rad, small) with a body-fixed accelerometer bias, the accelerometer
/// correcting every `per_correction` samples (3: once per optical frame, as the estimator
/// does): returns the largest up-vector error over the last 10 s (rad) and the final bias
/// estimate (m/s²).
fn turning_tilt_run(
    slope: [f64; 2],
    bias: [f64; 2],
    seconds: f64,
    per_correction: usize,
    rate: impl Fn(f64) -> f64,
) -> (f64, [f32; 2]) {
    let g = 9.80665;
    let dt = 0.01;
    let gains = TiltGains {
        kp: 1.0,
        ki: 0.02,
        accel_bias_gain_per_s: 1.0 / 3.0,
    };
    let mut f = TiltFilter::new(1.0);
    let (mut psi, mut worst) = (0.0f64, 0.0f64);
    let steps = (seconds / dt) as usize;
    for k in 0..steps {
        let t = k as f64 * dt;
        let w = rate(t);
        psi += w * dt;
        // World up seen from the body: the world-fixed slope turned by -psi.
        let (s, c) = libm::sincos(psi);
        let ux = c * slope[0] + s * slope[1];
        let uy = -s * slope[0] + c * slope[1];
        let accel = [
            (g * ux + bias[0]) as f32,
            (g * uy + bias[1]) as f32,
            g as f32,
        ];
        f.propagate([0.0, 0.0, w as f32], accel, dt as f32);
        if (k + 1) % per_correction == 0 {
            f.correct([0.0; 3], &gains);
        }
        if t > seconds - 10.0 {
            let u = f.up_body();
            let e = libm::hypot(f64::from(u[0]) - ux, f64::from(u[1]) - uy);
            worst = worst.max(e);
        }
    }
    (worst, f.accel_bias_m_s2())
}

#[test]
fn tilt_filter_learns_a_body_fixed_accelerometer_bias_while_turning() {
    // A figure-eight's yaw rate: ±1 rad/s, changing sign every 6 s.
    let eight = |t: f64| libm::sin(2.0 * core::f64::consts::PI * t / 12.0);
    // 0.3 / -0.25 m/s² is 31 / 25 mrad of false tilt (the BNO055's ±0.4 m/s² class).
    // Correcting with every sample, with the mean of three (the estimator's frame) and of ten
    // (its cadence without optical frames): the correction's bandwidth (0.16 Hz) is far below
    // every one of these rates, so the same bounds hold.
    for per_correction in [1, 3, 10] {
        let (worst, b) = turning_tilt_run([0.0, 0.0], [0.3, -0.25], 60.0, per_correction, eight);
        std::println!("level, 1/{per_correction}: worst tilt error {worst:.4} rad, bias {b:?}");
        // 2 mrad: a tenth of the bias and below the floor's slopes.
        assert!(worst < 0.002, "tilt error {worst} rad");
        assert!(
            (b[0] - 0.3).abs() < 0.02 && (b[1] + 0.25).abs() < 0.02,
            "bias {b:?}"
        );
        // A world-fixed 40 mrad slope on a 1 rad/s circle turns in the body frame, so the bias
        // loop (rate 1/3 s) takes only kb / √(kb² + ω²) = 32 % of it for bias: 12.6 mrad of
        // tilt error, 16 with the filter's own lag. (Removing the mean tilt instead would take
        // all of it.)
        let (worst, b) = turning_tilt_run([0.04, 0.0], [0.3, -0.25], 60.0, per_correction, |_| 1.0);
        std::println!("slope, 1/{per_correction}: worst tilt error {worst:.4} rad, bias {b:?}");
        assert!(worst < 0.016, "tilt error on a slope {worst} rad");
    }
}

/// The diffused LED of the twin's super-Gaussian variant relative to the Gaussian of width
/// `sigma`: `0.97 exp(-(theta / 1.07 sigma)³ / 2) + 0.03 cos² theta` over `exp(-theta² / 2 sigma²)`.
fn super_gaussian_over_gaussian(theta: f64, sigma: f64) -> f64 {
    let sg = 0.97 * libm::exp(-0.5 * libm::pow(theta / (1.07 * sigma), 3.0))
        + 0.03 * libm::cos(theta) * libm::cos(theta);
    sg / libm::exp(-0.5 * theta * theta / (sigma * sigma))
}

/// Calibration samples of [`calibration_samples`] with every LED's pattern changed to the
/// super-Gaussian (the amplitudes scaled by its ratio to the Gaussian, computed from the
/// reference pose here, independently of the model code).
fn super_gaussian_samples(truth: &ModelParams, seed: u64) -> Vec<ModelSample> {
    let mut samples = calibration_samples(truth, seed);
    for s in samples.iter_mut() {
        let q = [
            f64::from(s.q_wxyz[0]),
            f64::from(s.q_wxyz[1]),
            f64::from(s.q_wxyz[2]),
            f64::from(s.q_wxyz[3]),
        ];
        let r = rotation(q);
        for j in 0..PD_COUNT {
            let b = truth.pd_body_m[j].map(f64::from);
            let lever = rotate(&r, b);
            let pd: [f64; 3] = core::array::from_fn(|a| f64::from(s.position_m[a]) + lever[a]);
            for i in 0..truth.leds_used() {
                let led = &truth.leds[i];
                let d: [f64; 3] = core::array::from_fn(|a| pd[a] - f64::from(led.position_m[a]));
                let axis = led.axis().map(f64::from);
                let dd = libm::sqrt(d.iter().map(|x| x * x).sum::<f64>());
                let u = (axis[0] * d[0] + axis[1] * d[1] + axis[2] * d[2]) / dd;
                let theta = libm::acos(u.clamp(-1.0, 1.0));
                let v = &mut s.amplitude_v[j][i];
                if v.is_finite() && *v < 3.29 {
                    let scale = super_gaussian_over_gaussian(theta, f64::from(led.sigma_rad));
                    *v = ((f64::from(*v) * scale) as f32).min(3.3);
                }
            }
        }
    }
    samples
}

#[test]
fn verdict_adequate_where_eq1_is_the_world() {
    let truth = true_model(2);
    let samples = calibration_samples(&truth, 7);
    let cal = fit_model(&samples, &ModelParams::paper_default(2), &drift_options()).expect("fit");
    let v = cal.verdict.expect("verdict");
    std::println!("eq. 1 world: {v}");
    assert!(v.adequate, "{v}");
    // The test twin's noise (1 % + 2 mV, independent per frame) measured from frame-to-frame
    // differences while moving: within 10 % (the motion between two frames adds a little).
    assert_eq!(
        v.noise_source,
        super::verdict::NoiseSource::FrameDifferences
    );
    assert!(
        (v.measured_noise_rel / 0.01 - 1.0).abs() < 0.1,
        "{}",
        v.measured_noise_rel
    );
    // Held-out validation adds no shape correction to a world without one.
    assert_eq!((v.pattern_intervals, v.response_intervals), (0, 0), "{v}");
    // A model without error causes no pose bias: what the estimate shows is its own sampling
    // noise, about (2 / windows)^¼ = 0.36 of one window's noise (12 mm here), so 4 mm; the
    // limits are five times that.
    let b = v.pose_bias;
    let limit = super::verdict::POSE_BIAS_MAX_M / 2.0;
    assert!(b.horizontal_m < limit && b.height_m < limit, "{v}");
    assert!(
        b.heading_rad < super::verdict::HEADING_BIAS_MAX_RAD / 2.0,
        "{v}"
    );
}

#[test]
fn verdict_inadequate_for_a_gaussian_fitted_to_a_super_gaussian_world() {
    let truth = true_model(2);
    let samples = super_gaussian_samples(&truth, 7);
    let o = FitOptions {
        shape_orders: super::fit::ShapeOrders::Fixed(0, 0),
        ..drift_options()
    };
    let cal = fit_model(&samples, &ModelParams::paper_default(2), &o).expect("fit");
    let v = cal.verdict.expect("verdict");
    std::println!("Gaussian model, super-Gaussian world: {v}");
    assert!(!v.adequate, "{v}");
    // Its structure would cost far more than the goals (over 20 times here).
    assert!(
        v.pose_bias.horizontal_m > 5.0 * super::verdict::POSE_BIAS_MAX_M,
        "{v}"
    );
    assert!(!cal.usable());
}

#[test]
fn learned_pattern_makes_the_super_gaussian_world_adequate() {
    let truth = true_model(2);
    let samples = super_gaussian_samples(&truth, 7);
    let cal = fit_model(&samples, &ModelParams::paper_default(2), &drift_options()).expect("fit");
    let v = cal.verdict.expect("verdict");
    std::println!("learned pattern, super-Gaussian world: {v}");
    assert!(v.pattern_intervals > 0, "{v}");
    assert!(v.adequate, "{v}");
}

#[test]
fn verdict_measures_the_noise_in_static_dwells() {
    let truth = true_model(2);
    let mut samples = calibration_samples(&truth, 7);
    // Ten stops of 60 frames each at fixed poses, the test twin's noise (1 % + 2 mV) drawn
    // afresh every frame.
    let mut rng = Rng(0x5eed_d0e1_5eed_d0e1u64);
    for stop in 0..10 {
        let a = 0.6 * stop as f32;
        let pos = [0.8 * libm::cosf(a), 0.8 * libm::sinf(a), -2.0];
        let q = [libm::cosf(a / 2.0), 0.0, 0.0, libm::sinf(a / 2.0)];
        let clean = amplitudes(&truth, pos, q);
        for _ in 0..60 {
            let mut amp = clean;
            for v in amp.iter_mut().flatten() {
                let n = f64::from(*v) * 0.01 * rng.gauss() + 0.002 * rng.gauss();
                *v = (f64::from(*v) + n) as f32;
            }
            for row in amp.iter_mut() {
                row[2] = f32::NAN;
            }
            samples.push(ModelSample {
                position_m: pos,
                q_wxyz: q,
                amplitude_v: amp,
                frame: samples.len() as u32,
                still: true,
            });
        }
    }
    let o = FitOptions {
        shape_orders: super::fit::ShapeOrders::Fixed(0, 0),
        ..drift_options()
    };
    let cal = fit_model(&samples, &ModelParams::paper_default(2), &o).expect("fit");
    let v = cal.verdict.expect("verdict");
    std::println!("with dwells: {v}");
    assert_eq!(v.noise_source, super::verdict::NoiseSource::StaticDwells);
    // Some 3,500 pairs: the proportional part within 10 % of the twin's 1 %.
    assert!(
        (v.measured_noise_rel / 0.01 - 1.0).abs() < 0.1,
        "{}",
        v.measured_noise_rel
    );
    assert!(v.adequate, "{v}");
}

/// Calibration samples of [`calibration_samples`] with the room's indirect light added: a
/// constant amplitude per LED at every photodiode (`inlock-sim optics` shows it nearly constant
/// over the receiver's area), 25 mV of LED1's light and 20 mV of LED2's.
fn samples_with_indirect_light(truth: &ModelParams, seed: u64) -> Vec<ModelSample> {
    let mut samples = calibration_samples(truth, seed);
    for s in samples.iter_mut() {
        for row in s.amplitude_v.iter_mut() {
            for (v, add) in row.iter_mut().zip([0.025f32, 0.020]) {
                if v.is_finite() && *v < 3.29 {
                    *v += add;
                }
            }
        }
    }
    samples
}

#[test]
fn verdict_inadequate_when_the_indirect_light_is_not_carried() {
    let truth = true_model(2);
    let samples = samples_with_indirect_light(&truth, 7);
    let o = FitOptions {
        carried_offsets: super::fit::CarriedOffsets::Zero,
        ..drift_options()
    };
    let cal = fit_model(&samples, &ModelParams::paper_default(2), &o).expect("fit");
    let v = cal.verdict.expect("verdict");
    std::println!("indirect light dropped: {v}");
    assert!(!v.adequate, "{v}");
    assert_eq!(cal.params.offset_v, [[0.0; MAX_LEDS]; PD_COUNT]);
}

#[test]
fn verdict_adequate_when_the_indirect_light_is_carried() {
    let truth = true_model(2);
    let samples = samples_with_indirect_light(&truth, 7);
    let o = FitOptions {
        carried_offsets: super::fit::CarriedOffsets::RunInvariant,
        ..drift_options()
    };
    let cal = fit_model(&samples, &ModelParams::paper_default(2), &o).expect("fit");
    let v = cal.verdict.expect("verdict");
    std::println!("indirect light carried: {v}");
    assert!(v.adequate, "{v}");
    // The carried offsets are the run-invariant part of the twin's own channel offsets plus the
    // indirect light: within 2 mV (the fit trades offsets against gains and widths at the
    // twin's 2 mV additive noise: about 1 mV here).
    let mut world = truth.offset_v;
    for row in world.iter_mut() {
        row[0] += 0.025;
        row[1] += 0.020;
    }
    let want = super::carried::run_invariant_offsets(&world, 2);
    for (row, want) in cal.params.offset_v.iter().zip(want.iter()) {
        for (o, w) in row.iter().zip(want.iter()) {
            assert!(
                (o - w).abs() < 0.002,
                "{:?} vs {want:?}",
                cal.params.offset_v
            );
        }
    }
}

/// The noise-free calibration samples of a figure-eight at 2 m, with the reference poses moved by
/// `shift` (m, world frame) and turned by `yaw` (rad about the vertical through PD A).
fn misreferenced_samples(truth: &ModelParams, shift: [f64; 3], yaw: f64) -> Vec<ModelSample> {
    let tr = Traj {
        cx: 0.0,
        cy: 0.0,
        r: 1.0,
        per: 30.0,
        height: 2.0,
        tilt: 0.02,
        ramp_m: 0.0,
    };
    let rc = RunCfg {
        seconds: 30.0,
        optical_hz: 33.0,
        noise_rel: 0.0,
        noise_abs: 0.0,
        gyro_bias_z: 0.0,
        occlude: None,
        blackout: None,
    };
    let run = simulate(truth, &tr, &rc, 1);
    let turn = [libm::cos(yaw / 2.0), 0.0, 0.0, libm::sin(yaw / 2.0)];
    run.optical_frames()
        .enumerate()
        .map(|(frame, (_, tp, f))| ModelSample {
            position_m: core::array::from_fn(|a| (tp.p[a] + shift[a]) as f32),
            q_wxyz: q32(quat_mul(turn, tp.q)),
            amplitude_v: f.amplitude_v,
            frame: frame as u32,
            still: false,
        })
        .collect()
}

#[test]
fn pose_bias_recovers_a_misreferenced_pose() {
    // A reference that is off by a known pose makes the true model's residuals exactly those of
    // that pose error: the pose bias must find it. Noise-free samples and a negligible noise law,
    // so nothing is subtracted. Each shift is 5 mm or 5 mrad in size; the least squares is
    // linear in it, and the second-order terms it leaves (0.5 % of the size at most here) plus
    // the f32 amplitudes' rounding stay within the 1 % allowed.
    let truth = true_model(2);
    let o = drift_options();
    let noise = super::fit::Noise::new(1e-4, 0.0, f64::INFINITY);
    let v = super::fit::pack(&truth);
    let n = truth.leds_used();
    let tol = 0.01 * 0.005;
    for (shift, yaw) in [
        ([0.005, 0.0, 0.0], 0.0),
        ([0.0, -0.004, 0.003], 0.0),
        ([0.0; 3], 0.005),
    ] {
        let samples = misreferenced_samples(&truth, shift, yaw);
        let b = super::pose_bias::pose_bias(&v, &truth, n, &samples, &o, &noise, (1e-12, 0.0));
        let horizontal = libm::hypot(shift[0], shift[1]);
        std::println!("shift {shift:?}, yaw {yaw}: {b:?}");
        assert!(b.windows > 20, "{b:?}");
        assert!(
            (f64::from(b.horizontal_m) - horizontal).abs() < tol,
            "{b:?}"
        );
        assert!(
            (f64::from(b.height_m) - shift[2].abs()).abs() < tol,
            "{b:?}"
        );
        assert!((f64::from(b.heading_rad) - yaw).abs() < tol, "{b:?}");
    }
}
