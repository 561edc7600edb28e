//! Paper mode reports its heading variance by the complementary filter's error model
//! (`error_model::HeadingVariance`): set by the first optical heading, grown by the gyroscope's
//! integration between optical fixes, shrunk by each fix.

mod common;

use common::{CircleSpec, circle};
use inlock_core::calibration::Calibration;
use inlock_core::config::Config;
use inlock_core::error_model::{GYRO_BIAS_STD, GYRO_NOISE_DENSITY, UNOBSERVED_VAR};
use inlock_core::paper::PaperEstimator;
use inlock_core::{Health, Input};

/// Occluded from 10 s to 12 s of the run (every amplitude zero: no ratio, no heading fix).
const OCCLUDED_US: std::ops::Range<u64> = 10_000_000..12_000_000;

#[test]
fn heading_variance_grows_without_fixes_and_falls_with_them() {
    let cfg = Config::paper_default();
    let cal = Calibration::from_model_grid(&cfg.beacon, &cfg.receiver, cfg.height_m, 1.5).unwrap();
    let spec = CircleSpec {
        duration_s: 20.0,
        amp_noise: 0.003,
        gyro_noise: 0.002,
        ..CircleSpec::default()
    };
    let mut run = circle(&cfg.beacon, &cfg.receiver, &spec, 3);
    for input in &mut run.inputs {
        if let Input::Optical(f) = input
            && OCCLUDED_US.contains(&f.t_us)
        {
            f.amplitude_v = [[0.0; inlock_core::MAX_LEDS]; inlock_core::PD_COUNT];
        }
    }
    let mut est = PaperEstimator::new(&cfg, &cal);
    assert_eq!(est.last_estimate().yaw_var_rad2, UNOBSERVED_VAR);
    // (t_us, variance, whether the frame had its ratios).
    let mut rows = Vec::new();
    let mut last_dt_s = 0.0f32;
    let mut last_t = None;
    for input in &run.inputs {
        match input {
            Input::Imu(s) => {
                est.push_imu(s);
            }
            Input::Optical(f) => {
                let e = est.push_optical(f);
                let fixed = !e.health.contains(Health::REJECT_NON_POSITIVE);
                if let Some(t0) = last_t {
                    last_dt_s = (f.t_us - t0) as f32 * 1e-6;
                }
                last_t = Some(f.t_us);
                rows.push((f.t_us, e.yaw_var_rad2, fixed));
            }
        }
    }
    let r = cfg.heading_var_rad2;
    let beta = match cfg.cf.gain_optical {
        inlock_core::cf::CfGain::PerUpdate(b) => b,
        g => panic!("paper mode's optical gain is per update, not {g:?}"),
    };
    // The first optical heading sets the variance to its own.
    assert_eq!(rows[0].1, r, "the first heading's variance");

    // Before the occlusion the recursion settles at its fixed point: with the optical error
    // persistent (its covariance with the filter's error at r),
    // P = (1-β)² (P + q) + 2β(1-β) r + β² r, so P = r + (1-β)² q / (1 - (1-β)²), with
    // q = N_g² dt + (σ_b dt)² over the frame period dt.
    let dt = f64::from(last_dt_s);
    let q = f64::from(GYRO_NOISE_DENSITY).powi(2) * dt + (f64::from(GYRO_BIAS_STD) * dt).powi(2);
    let (b, r64) = (f64::from(beta), f64::from(r));
    let k = (1.0 - b).powi(2);
    let fixed_point = r64 + k * q / (1.0 - k);
    let before = rows
        .iter()
        .rev()
        .find(|row| row.0 < OCCLUDED_US.start)
        .unwrap()
        .1;
    // f32 rounding of recursions that contract by (1-β)² and 1-β per frame: a few ulps of r
    // over 1 - (1-β).
    let tol = 64.0 * r64 * f64::from(f32::EPSILON);
    assert!(
        (f64::from(before) - fixed_point).abs() <= tol,
        "settled at {before}, fixed point {fixed_point}"
    );
    assert!(before > r, "the gyroscope adds to the optical error");

    // Without fixes it grows by q per frame, and only grows.
    let dark: Vec<_> = rows
        .iter()
        .filter(|row| OCCLUDED_US.contains(&row.0))
        .collect();
    assert!(dark.len() > 50 && dark.iter().all(|row| !row.2));
    let mut prev = before;
    for row in &dark {
        let growth = f64::from(row.1) - f64::from(prev);
        // Two f32 roundings of the sum with P, half an ulp of P each.
        let ulp = f64::from(prev) * f64::from(f32::EPSILON);
        assert!(
            (growth - q).abs() <= ulp,
            "t {} µs: grew by {growth:e}, the error model's q is {q:e}",
            row.0
        );
        prev = row.1;
    }
    let grown = prev;
    assert!(f64::from(grown) - f64::from(before) > 0.9 * q * dark.len() as f64);

    // The first fix after the occlusion shrinks it by the blend, then it falls back to the
    // fixed point.
    let after: Vec<_> = rows.iter().filter(|row| row.0 >= OCCLUDED_US.end).collect();
    assert!(after[0].2, "fixes resume after the occlusion");
    let want = k * (f64::from(grown) + q) + 2.0 * b * (1.0 - b) * r64 + b * b * r64;
    assert!(
        (f64::from(after[0].1) - want).abs() <= tol,
        "first fix: {} vs {want}",
        after[0].1
    );
    assert!(after[0].1 < grown);
    let end = after.last().unwrap().1;
    assert!(
        (f64::from(end) - fixed_point).abs() <= tol,
        "back at {end}, fixed point {fixed_point}"
    );
}
