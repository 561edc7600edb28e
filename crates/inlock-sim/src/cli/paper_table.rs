//! `inlock-sim paper-table`: calibrate on one run, evaluate paper mode on others, and hold the
//! standard deviations to the paper's ±30 % band.

use std::path::PathBuf;

use anyhow::{Context, Result};
use inlock_sim::eval::{self, Metrics};
use inlock_sim::run::simulate;
use inlock_sim::scenario::Scenario;
use inlock_sim::sweep;

use super::scenario_config;

/// Command-line arguments of `inlock-sim paper-table`.
#[derive(Debug, clap::Args)]
pub struct PaperTableArgs {
    /// Evaluation scenario.
    #[arg(long, default_value = "data/scenarios/default.toml")]
    scenario: PathBuf,
    /// Calibration scenario.
    #[arg(long, default_value = "data/scenarios/calibration.toml")]
    calibration_scenario: PathBuf,
    /// Seed of the calibration run.
    #[arg(long, default_value_t = 1)]
    cal_seed: u64,
    /// Seeds of the evaluation runs (pooled).
    #[arg(long, value_delimiter = ',', default_value = "2")]
    seeds: Vec<u64>,
    /// Overrides for both scenarios.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Estimator configuration (default: the scenario's).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn run(a: PaperTableArgs) -> Result<()> {
    let PaperTableArgs {
        scenario,
        calibration_scenario,
        cal_seed,
        seeds,
        set,
        config,
        json,
    } = a;
    let cal_sc = Scenario::load(&calibration_scenario, &set)?;
    let sc = Scenario::load(&scenario, &set)?;
    let cfg = scenario_config(&sc, config.as_deref())?;
    let cal = sweep::calibrate_sim(&cal_sc, cal_seed, "paper-table").context("calibration run")?;
    let mut all = Vec::new();
    let mut skipped = 0;
    for &s in &seeds {
        let out = simulate(&sc, s);
        let est = eval::run_estimator(&cfg, &cal, &out.inputs());
        let (e, k) = eval::errors(&est, &out.reference(), eval::DEFAULT_WARMUP_S);
        all.extend(e);
        skipped += k;
    }
    let m = eval::metrics_of(&all, skipped);
    if json {
        println!("{}", m.to_json());
    } else {
        println!(
            "paper mode: calibrated on {} (seed {cal_seed}), evaluated on {} (seeds {:?})",
            calibration_scenario.display(),
            scenario.display(),
            seeds
        );
        print!("{}", m.table());
        println!("{}", band_verdict(&m));
    }
    Ok(())
}

/// The ±30 % band check against the paper as text.
fn band_verdict(m: &Metrics) -> String {
    let p = eval::PAPER;
    let r = [
        ("x", m.x.std / p.x_m.1),
        ("y", m.y.std / p.y_m.1),
        ("heading", m.heading.std / p.heading_rad.1),
    ];
    let all = r.iter().all(|(_, v)| (0.7..=1.3).contains(v));
    let parts: Vec<String> = r
        .iter()
        .map(|(n, v)| {
            format!(
                "{n} {v:.2}{}",
                if (0.7..=1.3).contains(v) {
                    ""
                } else {
                    " (outside)"
                }
            )
        })
        .collect();
    format!(
        "std / paper: {} -> {}",
        parts.join(", "),
        if all {
            "within ±30 %"
        } else {
            "NOT within ±30 %"
        }
    )
}
