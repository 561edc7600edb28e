//! `inlock-sim run`: simulate a scenario and write its recording.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use inlock_sim::record::{self, RecordOptions};
use inlock_sim::run::simulate;
use inlock_sim::scenario::Scenario;

use super::{load_calibration, scenario_config};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum OnOff {
    On,
    Off,
}

/// Command-line arguments of `inlock-sim run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Scenario TOML.
    #[arg(long)]
    scenario: PathBuf,
    /// Output MCAP recording.
    #[arg(long)]
    out: PathBuf,
    /// Seed of every random term (default: the scenario's `seed`).
    #[arg(long)]
    seed: Option<u64>,
    /// Simulated duration, s (default: the scenario's `duration_s`).
    #[arg(long)]
    duration: Option<f64>,
    /// `off` removes every random term (noise, offsets, biases, drifts, floor, occlusions).
    #[arg(long, value_enum, default_value = "on")]
    noise: OnOff,
    /// Override a scenario key by dotted path (repeatable), e.g. `receiver.height_m=2.5`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Calibration the simulated firmware runs (default: the scenario's `estimator.calibration`).
    #[arg(long)]
    calibration: Option<PathBuf>,
    /// Estimator configuration (default: the scenario's `estimator.config`).
    #[arg(long)]
    config: Option<PathBuf>,
}

pub fn run(a: RunArgs) -> Result<()> {
    let RunArgs {
        scenario,
        out,
        seed,
        duration,
        noise,
        set,
        calibration,
        config,
    } = a;
    let mut sc = Scenario::load(&scenario, &set)?;
    if let Some(d) = duration {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration: expected a positive number of seconds, found {d}");
        }
        sc.duration_s = d;
    }
    if noise == OnOff::Off {
        sc = sc.without_noise();
    }
    let seed = seed.unwrap_or(sc.seed);
    let cfg = scenario_config(&sc, config.as_deref())?;
    let cal_path = match calibration {
        Some(p) => Some(p),
        None if sc.estimator.enabled && !sc.estimator.calibration.is_empty() => {
            Some(sc.resolve(&sc.estimator.calibration))
        }
        None => None,
    };
    let cal = match &cal_path {
        Some(p) if p.exists() => Some(load_calibration(p)?),
        Some(p) => {
            eprintln!(
                "warning: calibration {} not found: the recording gets no Estimate frames",
                p.display()
            );
            None
        }
        None => None,
    };
    let t0 = std::time::Instant::now();
    let sim = simulate(&sc, seed);
    let mut source = format!("sim:{} seed {seed}", scenario.display());
    for s in &set {
        source.push_str(&format!(" --set {s}"));
    }
    if noise == OnOff::Off {
        source.push_str(" --noise off");
    }
    let calibration_toml = match &cal {
        Some(c) => c
            .to_toml_string()
            .context("writing the calibration metadata")?,
        None => String::new(),
    };
    let opts = RecordOptions {
        estimator: cal
            .as_ref()
            .filter(|_| sc.estimator.enabled)
            .map(|c| (&cfg, c)),
        config: &cfg,
        calibration_toml,
        source,
        created_unix_ns: sc.link.host_epoch_ns,
    };
    record::write_recording(&out, &sc, &sim, &opts)?;
    let size = std::fs::metadata(&out).map(|m| m.len()).unwrap_or(0);
    eprintln!(
        "{}: {:.1} s simulated (seed {seed}) in {:.2} s, {} events, {} saturated amplitudes, {} occlusions, {:.2} MB",
        out.display(),
        sc.duration_s,
        t0.elapsed().as_secs_f64(),
        sim.events.len(),
        sim.saturated_amplitudes,
        sim.occlusions.len(),
        size as f64 / 1e6
    );
    Ok(())
}
