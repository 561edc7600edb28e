//! `inlock-sim paper-table`: calibrate on one run, evaluate paper mode on others, and hold the
//! standard deviations to the paper's ±30 % band.

use anyhow::{Context, Result};
use inlock_sim::eval::{self, Metrics};
use inlock_sim::run::simulate;
use inlock_sim::scenario::Scenario;
use inlock_sim::sweep;

use super::{ScenarioArgs, scenario_config};

/// Command-line arguments of `inlock-sim paper-table`.
#[derive(Debug, clap::Args)]
pub struct PaperTableArgs {
    #[command(flatten)]
    scenarios: ScenarioArgs,
    /// Seed of the calibration run.
    #[arg(long, default_value_t = 1)]
    cal_seed: u64,
    /// Seeds of the evaluation runs (pooled).
    #[arg(long, value_delimiter = ',', default_value = "2")]
    seeds: Vec<u64>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn run(a: PaperTableArgs) -> Result<()> {
    let PaperTableArgs {
        scenarios,
        cal_seed,
        seeds,
        json,
    } = a;
    let cal_sc = Scenario::load(&scenarios.calibration_scenario, &scenarios.set)?;
    let sc = Scenario::load(&scenarios.scenario, &scenarios.set)?;
    let cfg = scenario_config(&sc, scenarios.config.as_deref())?;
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
            scenarios.calibration_scenario.display(),
            scenarios.scenario.display(),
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
