//! Full mode against the posterior Cramér–Rao bound (`inlock_sim::bound`) in the eq. 1 world
//! (`data/scenarios/default.toml`): its position RMSE within 1.5× of the bound, its position and
//! heading RMSE never below the bound by more than the Monte Carlo error of the RMSE; and the
//! `inlock-sim bound` command on a recording and on a scenario.
//!
//! A reduced `inlock-sim compare` sweep: the default sweep's heights and speeds, two seeds of
//! 60 s per cell, full mode on the shipped calibration `data/calibration/full-sim.toml` (fitted
//! by `inlock-sim calibrate-both` on the calibration scenario at 2 m) instead of one calibration
//! run per cell and seed, so that a debug build runs it in seconds.

use inlock_core::config::{Config, Mode};
use inlock_core::{Estimate, Estimator, Health};
use inlock_sim::bound;
use inlock_sim::compare::full_config_for;
use inlock_sim::math::{wrap, yaw};
use inlock_sim::run::{Truth, interpolate, simulate};
use inlock_sim::scenario::Scenario;
use inlock_sim::sweep::config_for;

mod common;
use common::repo;

/// Seconds after the first estimate that are not scored (the bound skips as many after the
/// first frame): `inlock-sim compare`'s warm-up.
const WARMUP_S: f64 = inlock_sim::compare::WARMUP_S;

/// Squared errors of the scored estimates: horizontal position (m²) and heading (rad²).
fn squared_errors(estimates: &[Estimate], truth: &[Truth]) -> (Vec<f64>, Vec<f64>) {
    let (mut pos, mut hdg) = (Vec::new(), Vec::new());
    let Some(t0) = estimates.first().map(|e| e.t_us) else {
        return (pos, hdg);
    };
    for e in estimates {
        if ((e.t_us - t0) as f64) * 1e-6 < WARMUP_S {
            continue;
        }
        let Some(t) = interpolate(truth, e.t_us, 50_000) else {
            continue;
        };
        assert!(
            e.health.contains(Health::INITIALISED),
            "full mode not tracking at {} µs",
            e.t_us
        );
        let dx = f64::from(e.position_m[0]) - t.position_m[0];
        let dy = f64::from(e.position_m[1]) - t.position_m[1];
        let dpsi = wrap(yaw(e.q_wxyz.map(f64::from)) - t.yaw_rad());
        pos.push(dx * dx + dy * dy);
        hdg.push(dpsi * dpsi);
    }
    (pos, hdg)
}

/// Integrated autocorrelation time of a series, in samples, with Sokal's automatic window (the
/// smallest lag `M` with `M >= 5 τ(M)`): `τ = 1 + 2 Σ_{k=1..M} ρ_k`.
fn autocorrelation_time(s: &[f64]) -> f64 {
    let n = s.len();
    let mean = s.iter().sum::<f64>() / n as f64;
    let c = |k: usize| {
        (0..n - k)
            .map(|i| (s[i] - mean) * (s[i + k] - mean))
            .sum::<f64>()
            / n as f64
    };
    let c0 = c(0);
    if c0 <= 0.0 {
        return 1.0;
    }
    let mut tau = 1.0;
    for m in 1..n / 2 {
        tau += 2.0 * c(m) / c0;
        if m as f64 >= 5.0 * tau {
            break;
        }
    }
    tau.max(1.0)
}

/// One cell's figures pooled over its seeds.
#[derive(Debug, Default)]
struct Cell {
    pos_sq: Vec<f64>,
    hdg_sq: Vec<f64>,
    /// Effective independent samples of the squared errors, Σ N / τ over the runs.
    n_eff_pos: f64,
    n_eff_hdg: f64,
    bound: bound::VarSums,
    /// The bound with full mode's own heading walk (`yaw_noise_rad`).
    bound_declared: bound::VarSums,
}

impl Cell {
    fn rmse(v: &[f64]) -> f64 {
        (v.iter().sum::<f64>() / v.len().max(1) as f64).sqrt()
    }
}

fn run_cell(height_m: f64, speed_m_s: f64, seeds: &[u64], duration_s: f64) -> Cell {
    let sets = vec![
        format!("receiver.height_m={height_m}"),
        format!("robot.cruise_speed_m_s={speed_m_s}"),
        format!("robot.max_speed_m_s={}", speed_m_s.max(0.22)),
        format!("duration_s={duration_s}"),
        "optics.occlusion.rate_per_s=0.0".to_string(),
    ];
    let sc = Scenario::load(&common::scenario_path("default"), &sets).expect("scenario");
    let cal = common::calibration("full-sim");
    let mut cell = Cell::default();
    for &seed in seeds {
        let out = simulate(&sc, seed);
        let mut cfg = config_for(&sc, &Config::paper_default());
        cfg.mode = Mode::Full;
        cfg.full = full_config_for(&sc, &out, &cfg.full);
        let mut est = Estimator::try_new(&cfg, &cal).expect("full mode");
        let estimates: Vec<Estimate> = out.inputs().iter().filter_map(|i| est.push(i)).collect();
        let (pos, hdg) = squared_errors(&estimates, &out.truth);
        cell.n_eff_pos += pos.len() as f64 / autocorrelation_time(&pos);
        cell.n_eff_hdg += hdg.len() as f64 / autocorrelation_time(&hdg);
        cell.pos_sq.extend(pos);
        cell.hdg_sq.extend(hdg);
        let b = bound::of_run(&sc, &out, &cfg.full).expect("bound");
        cell.bound.add(&b.sums(WARMUP_S));
        let d =
            bound::of_run_with(&sc, &out, &cfg.full, bound::HeadingWalk::Declared).expect("bound");
        cell.bound_declared.add(&d.sums(WARMUP_S));
    }
    cell
}

/// Full mode's RMSE at most this multiple of the bound (its efficiency goal).
const EFFICIENCY_GOAL: f64 = 1.5;

/// Standard errors of the RMSE allowed below the bound. The RMSE of `N_eff` independent Gaussian
/// errors has a relative standard error of `1 / sqrt(2 N_eff)`: three of them are
/// `k / sqrt(N_eff)` with `k = 3 / sqrt(2)`.
const K_SANITY: f64 = 3.0 / std::f64::consts::SQRT_2;

/// In every cell of the default sweep's heights and speeds: full mode's horizontal position RMSE
/// within 1.5× of the bound, and neither its position nor its heading RMSE below the bound by more
/// than the Monte Carlo error. Full mode's heading is not within 1.5× of the bound (the bound with
/// the twin's gyroscope: two to four times, printed here; with full mode's own heading walk
/// `yaw_noise_rad`, `inlock-sim bound --heading-walk declared`, the gap narrows but stays above
/// 1.5× at 0.5 m/s): the filter holds no yaw-rate bias state (an integral loop outside it
/// removes the bias) and widens its heading walk to cover it, while the bound estimates the bias
/// and scale with the optics. That goal is reported, not asserted.
#[test]
fn full_mode_position_is_within_1_5x_of_the_posterior_bound_in_the_eq1_world() {
    let seeds = [1002, 1004];
    let duration_s = 60.0;
    let mut failures = Vec::new();
    for height in [2.0, 3.0] {
        for speed in [0.1, 0.5] {
            let c = run_cell(height, speed, &seeds, duration_s);
            let b = c.bound.rmse();
            let bd = c.bound_declared.rmse();
            let (rp, rh) = (Cell::rmse(&c.pos_sq), Cell::rmse(&c.hdg_sq));
            println!(
                "h {height} v {speed}: position {:.3} cm, bound {:.3} cm, ratio {:.2} (N_eff {:.0}); \
                 heading {:.4} rad, bound {:.4} rad, ratio {:.2} (N_eff {:.0}), with full mode's \
                 heading walk {:.4} rad, ratio {:.2}",
                rp * 100.0,
                b.horizontal_m * 100.0,
                rp / b.horizontal_m,
                c.n_eff_pos,
                rh,
                b.heading_rad,
                rh / b.heading_rad,
                c.n_eff_hdg,
                bd.heading_rad,
                rh / bd.heading_rad,
            );
            if rp > EFFICIENCY_GOAL * b.horizontal_m {
                failures.push(format!(
                    "h {height} v {speed}: position RMSE {rp:.5} m above {EFFICIENCY_GOAL} × bound {:.5} m",
                    b.horizontal_m
                ));
            }
            for (name, rmse, bnd, n_eff) in [
                ("position", rp, b.horizontal_m, c.n_eff_pos),
                ("heading", rh, b.heading_rad, c.n_eff_hdg),
            ] {
                let floor = bnd * (1.0 - K_SANITY / n_eff.sqrt());
                if rmse < floor {
                    failures.push(format!(
                        "h {height} v {speed}: {name} RMSE {rmse:.5} below the bound {bnd:.5} \
                         by more than the Monte Carlo error (floor {floor:.5}, N_eff {n_eff:.0})"
                    ));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The `inlock-sim` binary, run from the repository root.
fn sim() -> std::process::Command {
    let mut c = common::sim();
    c.current_dir(repo());
    c
}

fn bound_json(args: &[&str]) -> serde_json::Value {
    common::json(&common::succeeds(
        sim().arg("bound").args(args).arg("--json"),
    ))
}

/// `inlock-sim bound REC.mcap` along a recording's ground-truth channel (motion-capture noise of
/// 0.3 mm and 1 mrad) agrees with the bound along the same run's exact trajectory: the reference's
/// noise enters only the Jacobians, by a relative 1e-3 or so; 2 % is checked.
#[test]
fn bound_of_a_recording_matches_the_bound_of_its_simulated_run() {
    let dir = tempfile::tempdir().expect("temp dir");
    let rec = dir.path().join("run.mcap");
    let st = sim()
        .args([
            "run",
            "--scenario",
            "data/scenarios/default.toml",
            "--seed",
            "3",
        ])
        .args(["--duration", "8", "--out"])
        .arg(&rec)
        .status()
        .expect("inlock-sim run");
    assert!(st.success());
    let from_rec = bound_json(&[rec.to_str().expect("utf-8 path")]);
    let from_sim = bound_json(&[
        "--scenario",
        "data/scenarios/default.toml",
        "--seed",
        "3",
        "--duration",
        "8",
    ]);
    for axis in ["x_m", "y_m", "height_m", "heading_rad"] {
        let a = from_rec["bound"][axis].as_f64().expect("number");
        let b = from_sim["bound"][axis].as_f64().expect("number");
        assert!(a > 0.0 && b > 0.0, "{axis}: {a} {b}");
        assert!(
            (a - b).abs() < 0.02 * b,
            "{axis}: recording {a}, simulated run {b}"
        );
    }
    assert_eq!(from_rec["bound"]["frames"], from_sim["bound"]["frames"]);
}

#[test]
fn bound_without_a_recording_or_scenario_is_refused_clearly() {
    let out = sim().arg("bound").output().expect("inlock-sim runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("give a recording"), "{err}");
    let out = sim()
        .args(["bound", "no-such-file.mcap"])
        .output()
        .expect("inlock-sim runs");
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("no-such-file.mcap"),
        "the error names the file"
    );
}
