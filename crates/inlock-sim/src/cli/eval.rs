//! `inlock-sim eval`: run the estimator on recordings (or take the device's estimates) and score
//! them against the reference.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use inlock_core::calibration::Calibration;
use inlock_core::config::{Config, Mode};
use inlock_sim::eval;
use inlock_sim::record;

use super::load_calibration;

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ModeArg {
    /// docs/model.md §4–7 exactly (calibrated curves, complementary filter, 4-state EKF).
    Paper,
    /// Full mode (physical model, 9-state EKF); needs a calibration with a `model`
    /// table (e.g. `--calibration data/calibration/full-sim.toml`).
    Full,
    /// Whatever mode the recording's configuration names.
    Recorded,
}

/// Command-line arguments of `inlock-sim eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Recordings (pooled).
    #[arg(required = true)]
    recordings: Vec<PathBuf>,
    /// Estimator mode.
    #[arg(long, value_enum, default_value = "paper")]
    mode: ModeArg,
    /// Calibration (default: the one stored in each recording).
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// Configuration (default: the one stored in each recording).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Score the estimates the device recorded instead of re-running the estimator.
    #[arg(long)]
    device: bool,
    /// Seconds after initialisation not scored.
    #[arg(long, default_value_t = eval::DEFAULT_WARMUP_S)]
    warmup_s: f64,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn run(a: EvalArgs) -> Result<()> {
    let EvalArgs {
        recordings,
        mode,
        calibration,
        config,
        device,
        warmup_s,
        json,
    } = a;
    let cal_over = calibration.as_deref().map(load_calibration).transpose()?;
    let cfg_over = config
        .as_deref()
        .map(|p| Config::load(p).with_context(|| format!("loading configuration {}", p.display())))
        .transpose()?;
    let mut all = Vec::new();
    let mut skipped = 0;
    for path in &recordings {
        let rec = record::load(path)?;
        if rec.reference.is_empty() {
            bail!(
                "{}: no ground-truth channel to score against",
                path.display()
            );
        }
        let estimates = if device {
            rec.estimates.clone()
        } else {
            let mut cfg = match &cfg_over {
                Some(c) => c.clone(),
                None => Config::from_toml_str(
                    &rec.meta.config_toml,
                    &format!("{} (config metadata)", path.display()),
                )
                .with_context(|| format!("{}: configuration metadata", path.display()))?,
            };
            match mode {
                ModeArg::Paper => cfg.mode = Mode::Paper,
                ModeArg::Full => {
                    cfg.mode = Mode::Full;
                    // Each frame runs at its own slot times (below); these, the last
                    // frame's, serve a frame without them (a locked receiver's frames
                    // before the lock are free-running ones).
                    if let (Some(f), Some(ends)) = (rec.frames.last(), rec.slot_ends_us.last()) {
                        cfg.full.led_time_offset_s =
                            inlock_sim::compare::led_time_offsets(&f.frame, *ends);
                    }
                }
                ModeArg::Recorded => {}
            }
            let cal = match &cal_over {
                Some(c) => c.clone(),
                None => Calibration::from_toml_str(
                    &rec.meta.calibration_toml,
                    &format!("{} (calibration metadata)", path.display()),
                )
                .with_context(|| {
                    format!(
                        "{}: calibration metadata (give --calibration)",
                        path.display()
                    )
                })?,
            };
            if let Some(v) = inlock_core::estimator::full_mode_refusal(&cfg, &cal) {
                eprintln!(
                    "warning: {}: full mode refused by the calibration's verdict, running paper mode (health flag MODEL_INADEQUATE): {v}",
                    path.display()
                );
            }
            eval::try_run_estimator_stamped(&cfg, &cal, &rec.inputs, &rec.slot_ends_us)
                .with_context(|| {
                    format!(
                        "{}: estimator (full mode: give a calibration with a model table, \
                         e.g. --calibration data/calibration/full-sim.toml)",
                        path.display()
                    )
                })?
        };
        let (e, s) = eval::errors(&estimates, &rec.reference, warmup_s);
        all.extend(e);
        skipped += s;
    }
    let m = eval::metrics_of(&all, skipped);
    if json {
        println!("{}", m.to_json());
    } else {
        print!("{}", m.table());
    }
    Ok(())
}
