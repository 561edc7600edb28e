//! Paper mode's reported heading variance against the digital twin's actual heading error, on
//! the twin's demo recording (`data/recordings/demo.mcap`, with the simulator's truth).

use std::collections::BTreeMap;
use std::path::PathBuf;

use inlock_core::{Calibration, Config, Estimator, Health};
use inlock_host::recording::Recording;

fn demo() -> Recording {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/recordings/demo.mcap");
    Recording::open(&path).expect("the demo recording")
}

/// Yaw of a body → world quaternion `[w, x, y, z]` (ZYX).
fn yaw(q: [f64; 4]) -> f64 {
    let [w, x, y, z] = q;
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

#[test]
fn reported_heading_variance_against_the_twins_heading_error() {
    let rec = demo();
    let cfg = Config::from_toml_str(&rec.meta.config_toml, "demo config").unwrap();
    let cal = Calibration::from_toml_str(&rec.meta.calibration_toml, "demo calibration").unwrap();
    let truth: BTreeMap<u64, [f64; 4]> = rec
        .ground_truth()
        .iter()
        .map(|g| (g.t_us, g.q_wxyz))
        .collect();
    let mut est = Estimator::try_new(&cfg, &cal).unwrap();
    // (reported variance, actual error) per tracking frame.
    let mut rows = Vec::new();
    let mut first_var = None;
    for input in rec.inputs() {
        let Some(e) = est.push(&input) else {
            continue;
        };
        if e.health.contains(Health::COASTING) || !e.health.contains(Health::INITIALISED) {
            continue;
        }
        first_var.get_or_insert(e.yaw_var_rad2);
        let q_est = e.q_wxyz.map(f64::from);
        let q_true = *truth
            .get(&e.t_us)
            .expect("truth at every optical frame time");
        rows.push((f64::from(e.yaw_var_rad2), wrap(yaw(q_est) - yaw(q_true))));
    }
    assert!(rows.len() > 1_000, "{} tracking frames", rows.len());
    // The filter starts from one optical heading (its variance r) and blends in more with the
    // same persistent error: the variance stays at r plus the gyroscope's small share.
    let r = f64::from(cfg.heading_var_rad2);
    assert_eq!(first_var.map(f64::from), Some(r));
    let settled = &rows[rows.len() / 4..];
    let (lo, hi) = settled
        .iter()
        .fold((f64::MAX, 0.0f64), |(lo, hi), &(v, _)| {
            (lo.min(v), hi.max(v))
        });
    assert!(lo >= r && hi <= 1.001 * r, "settled at {lo}..{hi}, r = {r}");

    let n = settled.len() as f64;
    let predicted = settled.iter().map(|r| r.0).sum::<f64>() / n;
    let mse = settled.iter().map(|r| r.1 * r.1).sum::<f64>() / n;
    let mean = settled.iter().map(|r| r.1).sum::<f64>() / n;
    let var = mse - mean * mean;
    let ratio_mse = mse / predicted;
    let ratio_var = var / predicted;
    // A filter blending headings whose errors were independent from frame to frame would
    // report β r / (2-β).
    let beta = match cfg.cf.gain_optical {
        inlock_core::cf::CfGain::PerUpdate(b) => f64::from(b),
        g => panic!("paper mode's optical gain is per update, not {g:?}"),
    };
    let white = beta * r / (2.0 - beta);
    eprintln!(
        "reported heading variance {predicted:.3e} rad² (σ {:.4} rad); twin's heading error: \
         mean {mean:.4} rad, std {:.4} rad, RMSE {:.4} rad; actual / reported: {ratio_var:.2} \
         (variance about the mean), {ratio_mse:.2} (mean square); with independent optical \
         errors the model would report {white:.3e} rad², {:.1} times below the mean square",
        predicted.sqrt(),
        var.sqrt(),
        mse.sqrt(),
        mse / white
    );
    // The model's one parameter is the paper's heading error (0.07 rad std), not fitted to the
    // twin, and the twin's error has a mean (a calibration bias) the filter cannot know: within
    // a factor of 2 either way, by both measures.
    for ratio in [ratio_var, ratio_mse] {
        assert!((0.5..=2.0).contains(&ratio), "actual / reported {ratio:.2}");
    }
}
