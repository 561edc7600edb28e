//! What full mode's errors are made of on one cell and seed of `inlock-sim compare`: the heading
//! error's lag behind the truth in turns, and the height error's bias, spread and course over the
//! run, with the filter's own standard deviations beside them for the first seconds; with
//! `--residuals`, the calibrated model's residuals along the run's true poses.
//!
//!     cargo run --release -p inlock-sim --example error_structure -- \
//!         --scenario data/scenarios/realistic.toml \
//!         --calibration-scenario data/scenarios/realistic-calibration.toml \
//!         --seed 3 --set receiver.height_m=3.0 --set robot.cruise_speed_m_s=0.1
//!
//! `--seed S` is the compare sweep's seed index: calibration run 1001 + 2S, evaluation run
//! 1002 + 2S, as `inlock-sim compare` draws them; `--set` applies to both runs, `--full` to the
//! estimator's full-mode configuration (`--full offset_learn_after_s=5`).

use anyhow::{Context, Result, bail};
use clap::Parser;
use inlock_core::config::{Config, Mode};
use inlock_core::full::ModelParams;
use inlock_core::full::model::amplitudes;
use inlock_core::{Estimate, Health, OpticalFrame, PD_COUNT};
use inlock_sim::compare::{
    WARMUP_S, apply_full_overrides, calibrate_both, full_config_for, model_samples, run_mode,
    workspace_path,
};
use inlock_sim::math::{wrap, yaw};
use inlock_sim::run::{Event, SimOutput, Truth, interpolate, simulate};
use inlock_sim::scenario::Scenario;
use inlock_sim::sweep::config_for;

#[derive(Parser)]
struct Args {
    /// Evaluation scenario.
    #[arg(long, default_value = "data/scenarios/default.toml")]
    scenario: String,
    /// Calibration scenario.
    #[arg(long, default_value = "data/scenarios/calibration.toml")]
    calibration_scenario: String,
    /// The compare sweep's seed index.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Evaluation duration, s (compare's default).
    #[arg(long, default_value_t = 60.0)]
    duration_s: f64,
    /// Scenario overrides for both runs (`key=value`).
    #[arg(long)]
    set: Vec<String>,
    /// Full-mode configuration overrides (`key=value`).
    #[arg(long)]
    full: Vec<String>,
    /// How much of the run the second-by-second table covers, s.
    #[arg(long, default_value_t = 20.0)]
    timeline_s: f64,
    /// Also print the calibrated model's residuals along the evaluation run's true poses.
    #[arg(long)]
    residuals: bool,
}

/// Largest gap between reference samples to interpolate across, µs (as compare scores).
const MAX_GAP_US: u64 = 50_000;

fn main() -> Result<()> {
    let a = Args::parse();
    let mut cal_set = a.set.clone();
    // As compare's cells: the Burger's 0.22 m/s limit raised with the cruise speed.
    let speed = a
        .set
        .iter()
        .find_map(|s| s.strip_prefix("robot.cruise_speed_m_s="))
        .map(str::parse::<f64>)
        .transpose()
        .context("robot.cruise_speed_m_s")?;
    if let Some(v) = speed {
        cal_set.push(format!("robot.max_speed_m_s={}", v.max(0.22)));
    }
    let cal_sc = Scenario::load(&workspace_path(&a.calibration_scenario), &cal_set)?;
    let mut eval_set = cal_set.clone();
    eval_set.push(format!("duration_s={}", a.duration_s));
    let sc = Scenario::load(&workspace_path(&a.scenario), &eval_set)?;
    let cal = calibrate_both(&cal_sc, 1001 + 2 * a.seed)?;
    if let Some(m) = &cal.model
        && !m.usable()
    {
        bail!("the calibration's verdict is inadequate: full mode would not run");
    }
    let out = simulate(&sc, 1002 + 2 * a.seed);
    let base = Config::paper_default();
    let mut cfg = config_for(&sc, &base);
    cfg.mode = Mode::Full;
    cfg.full = full_config_for(&sc, &out, &apply_full_overrides(base.full, &a.full)?);
    let est = run_mode(&cfg, &cal, &out)?;
    let Some(t0) = est
        .iter()
        .find(|e| e.health.contains(Health::INITIALISED))
        .map(|e| e.t_us)
    else {
        bail!("full mode never initialised");
    };
    heading_lag(&est, &out.truth, t0);
    height_course(&est, &out.truth, t0, a.timeline_s);
    if a.residuals
        && let Some(m) = &cal.model
    {
        // As compare's calibration: just below the ADC's full scale.
        let saturation_v = (sc.optics.adc_full_scale_v - 0.01) as f32;
        model_residuals(&m.params, &out, saturation_v, a.timeline_s);
    }
    Ok(())
}

/// The calibrated model's residual `ln V_meas - ln V_model` per channel at the evaluation run's
/// true pose (each LED's slot centre, paired as the calibration pairs them: `model_samples`),
/// each frame's mean over its channels removed (the common gain drift), averaged per second:
/// what full mode's measurements say the model gets wrong where, before any filter. The run's
/// own demodulator offsets are in it too (a few mV). Clipped channels are left out, as the
/// estimator leaves them out.
fn model_residuals(params: &ModelParams, out: &SimOutput, saturation_v: f32, timeline_s: f64) {
    let leds = params.leds_used();
    let frames: Vec<(&OpticalFrame, [u64; 3])> = out
        .events
        .iter()
        .filter_map(|e| match e {
            Event::Optical(f, ends) => Some((f, *ends)),
            _ => None,
        })
        .collect();
    let mut per_frame = vec![vec![f64::NAN; PD_COUNT * leds]; frames.len()];
    for s in model_samples(frames.iter().copied(), &out.truth, 1) {
        let pred = amplitudes(params, s.position_m, s.q_wxyz);
        for j in 0..PD_COUNT {
            for i in 0..leds {
                let (vm, vp) = (s.amplitude_v[j][i], pred[j][i]);
                if vm > 0.0 && vm < saturation_v && vp > 0.0 {
                    per_frame[s.frame as usize][j * leds + i] = f64::from(vm / vp).ln();
                }
            }
        }
    }
    let t_first = out.truth.first().map_or(0, |t| t.t_us);
    let rows: Vec<(f64, Vec<f64>)> = frames
        .iter()
        .zip(per_frame)
        .filter_map(|((f, _), r)| {
            let ok: Vec<f64> = r.iter().copied().filter(|v| v.is_finite()).collect();
            if ok.is_empty() {
                return None;
            }
            let mean = ok.iter().sum::<f64>() / ok.len() as f64;
            Some((
                f.t_us.saturating_sub(t_first) as f64 * 1e-6,
                r.iter().map(|v| v - mean).collect(),
            ))
        })
        .collect();
    let names: Vec<String> = (0..PD_COUNT)
        .flat_map(|j| (0..leds).map(move |i| format!("{}{}", ["A", "B", "C"][j], i + 1)))
        .collect();
    println!(
        "model residual along the true poses, ln V x 1e3, frame mean removed:\n    t s {}",
        names.iter().map(|n| format!("{n:>7}")).collect::<String>()
    );
    let mut k = 0;
    let mut second = 0.0;
    while second < timeline_s && k < rows.len() {
        let mut sums = vec![(0.0, 0usize); names.len()];
        while k < rows.len() && rows[k].0 < second + 1.0 {
            for (s, v) in sums.iter_mut().zip(&rows[k].1) {
                if v.is_finite() {
                    s.0 += v;
                    s.1 += 1;
                }
            }
            k += 1;
        }
        let cells: String = sums
            .iter()
            .map(|(s, c)| format!("{:7.1}", 1e3 * s / (*c).max(1) as f64))
            .collect();
        println!("{second:7.1} {cells}");
        second += 1.0;
    }
}

/// The heading error against the truth's yaw rate: the least-squares lag (est = truth(t − lag)
/// to first order) and the RMSE with and without it.
fn heading_lag(est: &[Estimate], truth: &[Truth], t0: u64) {
    let (mut ee, mut ww, mut we, mut n) = (0.0, 0.0, 0.0, 0.0);
    for e in scored(est, t0) {
        let at = |dt: i64| interpolate(truth, e.t_us.saturating_add_signed(dt), MAX_GAP_US);
        let (Some(t), Some(b), Some(c)) = (at(0), at(-5_000), at(5_000)) else {
            continue;
        };
        let err = wrap(yaw(e.q_wxyz.map(f64::from)) - t.yaw_rad());
        let rate = wrap(c.yaw_rad() - b.yaw_rad()) / 0.01;
        ee += err * err;
        ww += rate * rate;
        we += rate * err;
        n += 1.0;
    }
    if n == 0.0 || ww == 0.0 {
        println!("heading: nothing scored");
        return;
    }
    let lag = -we / ww;
    let left = (ee - we * we / ww).max(0.0);
    println!(
        "heading: RMSE {:.2} mrad; lag behind the truth {:.2} ms (RMS yaw rate {:.3} rad/s), \
         RMSE without the lag's part {:.2} mrad",
        1e3 * (ee / n).sqrt(),
        1e3 * lag,
        (ww / n).sqrt(),
        1e3 * (left / n).sqrt()
    );
}

/// The height error: mean, standard deviation and RMSE over the scored run, its mean in each
/// sixth of the run, and the first `timeline_s` second by second with the filter's standard
/// deviation, the horizontal errors, the heading error with the filter's standard deviation,
/// the true pose, and whether the frame coasted.
fn height_course(est: &[Estimate], truth: &[Truth], t0: u64, timeline_s: f64) {
    let rows: Vec<Row> = est
        .iter()
        .filter(|e| e.t_us >= t0)
        .filter_map(|e| {
            let t = interpolate(truth, e.t_us, MAX_GAP_US)?;
            let d = |k: usize| f64::from(e.position_m[k]) - t.position_m[k];
            Some(Row {
                t_s: (e.t_us - t0) as f64 * 1e-6,
                dz: d(2),
                sd_z: f64::from(e.position_cov_m2[8]).max(0.0).sqrt(),
                dx: d(0),
                dy: d(1),
                dpsi: wrap(yaw(e.q_wxyz.map(f64::from)) - t.yaw_rad()),
                sd_psi: f64::from(e.yaw_var_rad2).max(0.0).sqrt(),
                truth_xy_yaw: [t.position_m[0], t.position_m[1], t.yaw_rad()],
                coasting: e.health.contains(Health::COASTING),
            })
        })
        .collect();
    let scored: Vec<&Row> = rows.iter().filter(|r| r.t_s >= WARMUP_S).collect();
    let Some(last) = scored.last() else {
        println!("height: nothing scored");
        return;
    };
    let n = scored.len() as f64;
    let mean = scored.iter().map(|r| r.dz).sum::<f64>() / n;
    let ms = scored.iter().map(|r| r.dz * r.dz).sum::<f64>() / n;
    let span = (last.t_s - WARMUP_S).max(1e-9);
    let mut sixths = [(0.0f64, 0usize); 6];
    for r in &scored {
        let k = (((r.t_s - WARMUP_S) / span * 6.0) as usize).min(5);
        sixths[k].0 += r.dz;
        sixths[k].1 += 1;
    }
    let sixths: Vec<String> = sixths
        .iter()
        .map(|(s, c)| format!("{:.0}", 1e3 * s / (*c).max(1) as f64))
        .collect();
    println!(
        "height: mean {:.1} mm, std {:.1} mm, RMSE {:.1} mm; mean per sixth of the run (mm): {}",
        1e3 * mean,
        1e3 * (ms - mean * mean).max(0.0).sqrt(),
        1e3 * ms.sqrt(),
        sixths.join(", ")
    );
    println!(
        "    t s    dz mm   sd mm    dx mm    dy mm  dpsi mrad    sd mrad |  x m    y m  yaw rad"
    );
    let mut next = 0.0;
    for r in rows.iter().take_while(|r| r.t_s <= timeline_s) {
        if r.t_s + 1e-6 >= next {
            println!(
                "{:7.1} {:8.1} {:7.1} {:8.1} {:8.1} {:10.1} {:10.1} | {:5.2} {:6.2} {:8.2}{}",
                r.t_s,
                1e3 * r.dz,
                1e3 * r.sd_z,
                1e3 * r.dx,
                1e3 * r.dy,
                1e3 * r.dpsi,
                1e3 * r.sd_psi,
                r.truth_xy_yaw[0],
                r.truth_xy_yaw[1],
                r.truth_xy_yaw[2],
                if r.coasting { "  coasting" } else { "" }
            );
            next += 1.0;
        }
    }
}

/// One estimate's errors against the truth.
struct Row {
    /// Time since the first initialisation, s.
    t_s: f64,
    /// Height error, m.
    dz: f64,
    /// The filter's standard deviation of the height, m.
    sd_z: f64,
    /// Horizontal errors, m.
    dx: f64,
    dy: f64,
    /// Heading error, rad.
    dpsi: f64,
    /// The filter's standard deviation of the heading, rad.
    sd_psi: f64,
    /// The true position (x, y), m, and heading, rad.
    truth_xy_yaw: [f64; 3],
    /// The frame gave no fix (every channel rejected or saturated).
    coasting: bool,
}

/// The estimates compare scores: initialised, finite, after the warm-up.
fn scored(est: &[Estimate], t0: u64) -> impl Iterator<Item = &Estimate> {
    est.iter().filter(move |e| {
        e.health.contains(Health::INITIALISED)
            && (e.t_us.saturating_sub(t0)) as f64 * 1e-6 >= WARMUP_S
            && e.q_wxyz.iter().all(|v| v.is_finite())
    })
}
