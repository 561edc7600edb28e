//! Monte Carlo sweeps: a matrix of scenario variants (height, speed, trajectory, any `--set`),
//! each cell run for several seeds: a calibration run at the cell's height, then an evaluation
//! run with another seed, paper mode scored against the reference. Cells and seeds run in
//! parallel on every core (rayon).

use inlock_core::calibration::Calibration;
use inlock_core::config::Config;
use rayon::prelude::*;

use crate::calibrate::{FitOptions, TimedFrame, fit_paper};
use crate::eval::{self, Metrics, Stats};
use crate::run::{Event, SimOutput, simulate};
use crate::scenario::{Scenario, ScenarioError};
use crate::sensors::Geometry;

/// The optical frames of a simulated run, with their pairing times.
pub fn timed_frames(out: &SimOutput) -> Vec<TimedFrame> {
    out.events
        .iter()
        .filter_map(|e| match e {
            Event::Optical(f, ends) => Some(TimedFrame::new(*f, *ends)),
            _ => None,
        })
        .collect()
}

/// The estimator configuration a run uses: the given configuration with the scenario's known
/// height, receiver and beacon (what the firmware would be configured with for that setup).
pub fn config_for(sc: &Scenario, base: &Config) -> Config {
    let mut cfg = base.clone();
    let g = Geometry::new(sc);
    cfg.height_m = sc.receiver.height_m as f32;
    cfg.receiver = g.receiver;
    cfg.beacon = g.beacon;
    cfg.gates.adc_full_scale_v = sc.optics.adc_full_scale_v as f32;
    cfg
}

/// Calibrates paper mode from a simulated calibration run.
pub fn calibrate_sim(
    cal_sc: &Scenario,
    seed: u64,
    provenance: &str,
) -> Result<Calibration, crate::calibrate::CalibrateError> {
    let out = simulate(cal_sc, seed);
    let frames = timed_frames(&out);
    let receiver = Geometry::new(cal_sc).receiver;
    let opt = FitOptions {
        saturation_v: (cal_sc.optics.adc_full_scale_v - 0.01) as f32,
        ..FitOptions::default()
    };
    fit_paper(&frames, &out.reference(), &receiver, &opt, provenance)
}

/// Runs paper mode on a simulated evaluation run and scores it.
pub fn evaluate_sim(sc: &Scenario, seed: u64, base: &Config, cal: &Calibration) -> Metrics {
    let out = simulate(sc, seed);
    let cfg = config_for(sc, base);
    let est = eval::run_estimator(&cfg, cal, &out.inputs());
    eval::metrics(&est, &out.reference())
}

/// One cell of the matrix: a label and the overrides that make it.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// Label, e.g. `h=2.0 v=0.2 figure_eight`.
    pub label: String,
    /// `--set` overrides applied to both the evaluation and the calibration scenario.
    pub overrides: Vec<String>,
    /// Overrides applied to the evaluation scenario only (trajectory).
    pub eval_overrides: Vec<String>,
}

/// The result of one cell over its seeds.
#[derive(Debug, Clone, PartialEq)]
pub struct CellResult {
    /// The cell.
    pub cell: Cell,
    /// Metrics of every seed (failed seeds are left out and counted).
    pub runs: Vec<Metrics>,
    /// Seeds whose calibration failed.
    pub failed: usize,
}

impl CellResult {
    /// Mean over seeds of each statistic.
    pub fn mean(&self) -> Metrics {
        let n = self.runs.len().max(1) as f64;
        let avg = |f: &dyn Fn(&Metrics) -> Stats| {
            let mut s = Stats::default();
            for m in &self.runs {
                let v = f(m);
                s.mean += v.mean / n;
                s.std += v.std / n;
                s.rmse += v.rmse / n;
                s.p95 += v.p95 / n;
                s.max += v.max / n;
            }
            s
        };
        Metrics {
            x: avg(&|m| m.x),
            y: avg(&|m| m.y),
            heading: avg(&|m| m.heading),
            frames: self.runs.iter().map(|m| m.frames).sum(),
            skipped: self.runs.iter().map(|m| m.skipped).sum(),
        }
    }
}

/// The trajectory table for a kind name, centred like the default figure-eight.
pub fn trajectory_overrides(kind: &str) -> Result<Vec<String>, String> {
    let t = match kind {
        "figure_eight" => {
            r#"trajectory={kind="figure_eight", center_m=[0.0, 0.8], length_m=1.0, width_m=0.5}"#
        }
        "circle" => r#"trajectory={kind="circle", center_m=[0.0, 0.8], radius_m=0.25}"#,
        "line" => {
            r#"trajectory={kind="line", center_m=[0.0, 0.8], length_m=1.0, direction_rad=0.0}"#
        }
        "lawnmower" => {
            r#"trajectory={kind="lawnmower", center_m=[0.0, 0.8], size_m=[1.0, 0.5], spacing_m=0.125}"#
        }
        "random_waypoints" => {
            r#"trajectory={kind="random_waypoints", center_m=[0.0, 0.8], size_m=[1.0, 0.5], count=12}"#
        }
        other => {
            return Err(format!(
                "unknown trajectory `{other}` (figure_eight, circle, line, lawnmower, random_waypoints)"
            ));
        }
    };
    Ok(vec![t.to_string()])
}

/// Runs every cell for `seeds` seeds in parallel. `eval_path` and `cal_path` are the
/// evaluation and calibration scenarios; `progress` ticks once per (cell, seed).
pub fn run_matrix(
    eval_path: &std::path::Path,
    cal_path: &std::path::Path,
    cells: &[Cell],
    seeds: &[u64],
    base: &Config,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<CellResult>, ScenarioError> {
    // Load every scenario first so a bad override fails before any work.
    let mut loaded = Vec::new();
    for c in cells {
        let mut e = c.overrides.clone();
        e.extend(c.eval_overrides.iter().cloned());
        let sc = Scenario::load(eval_path, &e)?;
        let cal = Scenario::load(cal_path, &c.overrides)?;
        loaded.push((sc, cal));
    }
    let jobs: Vec<(usize, u64)> = (0..cells.len())
        .flat_map(|i| seeds.iter().map(move |&s| (i, s)))
        .collect();
    let results: Vec<(usize, Option<Metrics>)> = jobs
        .par_iter()
        .map(|&(i, seed)| {
            let (sc, cal_sc) = &loaded[i];
            // Calibration and evaluation use different seeds (and trajectories).
            let m = calibrate_sim(cal_sc, seed.wrapping_mul(2).wrapping_add(1), "sweep")
                .ok()
                .map(|cal| evaluate_sim(sc, seed.wrapping_mul(2).wrapping_add(2), base, &cal));
            progress();
            (i, m)
        })
        .collect();
    let mut out: Vec<CellResult> = cells
        .iter()
        .map(|c| CellResult {
            cell: c.clone(),
            runs: Vec::new(),
            failed: 0,
        })
        .collect();
    for (i, m) in results {
        match m {
            Some(m) => out[i].runs.push(m),
            None => out[i].failed += 1,
        }
    }
    Ok(out)
}
