//! The subcommands of `inlock-sim`, a file each (or a group that shares its output), and the
//! pieces more than one of them uses: the progress bar, the scenario arguments and how a
//! scenario names its configuration and calibration.

pub mod calibrate;
pub mod eval;
pub mod optimize;
pub mod paper_table;
pub mod run;
pub mod sweep;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use inlock_core::calibration::Calibration;
use inlock_core::config::Config;
use inlock_sim::scenario::Scenario;
use inlock_sim::sweep::config_for;

/// A progress bar over `n` steps, labelled `what` (cleared by the caller when done).
pub fn progress(n: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(n);
    pb.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ({eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}

/// The evaluation and calibration scenarios a command simulates, the overrides both take and
/// the estimator configuration (the arguments `paper-table` and `sweep` share).
#[derive(Debug, clap::Args)]
pub struct ScenarioArgs {
    /// Evaluation scenario.
    #[arg(long, default_value = "data/scenarios/default.toml")]
    pub scenario: PathBuf,
    /// Calibration scenario (a sweep runs it at each cell's height and speed).
    #[arg(long, default_value = "data/scenarios/calibration.toml")]
    pub calibration_scenario: PathBuf,
    /// Overrides for both scenarios (in a sweep, for every cell).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Estimator configuration (default: the scenario's).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// The configuration a scenario names, fitted to the scenario ([`config_for`]).
pub fn scenario_config(sc: &Scenario, over: Option<&Path>) -> Result<Config> {
    Ok(config_for(sc, &base_config(sc, over)?))
}

/// The configuration file `over` or, without it, the one the scenario names, as written (paper
/// defaults when the scenario names none or its file is missing).
pub fn base_config(sc: &Scenario, over: Option<&Path>) -> Result<Config> {
    let path = match over {
        Some(p) => Some(p.to_path_buf()),
        None if !sc.estimator.config.is_empty() => Some(sc.resolve(&sc.estimator.config)),
        None => None,
    };
    let base = match path {
        Some(p) if p.exists() || over.is_some() => {
            Config::load(&p).with_context(|| format!("loading configuration {}", p.display()))?
        }
        Some(p) => {
            eprintln!(
                "note: {} not found; using the built-in paper configuration",
                p.display()
            );
            Config::paper_default()
        }
        None => Config::paper_default(),
    };
    Ok(base)
}

/// A calibration file, its path named in the error.
pub fn load_calibration(p: &Path) -> Result<Calibration> {
    Calibration::load(p).with_context(|| format!("loading calibration {}", p.display()))
}
