//! `inlock-sim calibrate` (fit from a recording) and `inlock-sim calibrate-both` (simulate a
//! calibration run and fit from it): both write a calibration TOML and print its residuals.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use inlock_core::calibration::Calibration;
use inlock_core::config::Config;
use inlock_sim::calibrate;
use inlock_sim::record;
use inlock_sim::scenario::Scenario;

/// Command-line arguments of `inlock-sim calibrate`.
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// Recording with optical frames and a ground-truth channel.
    recording: PathBuf,
    /// Output calibration TOML.
    #[arg(long)]
    out: PathBuf,
    /// Also fit full mode's physical model (the `model` table `--mode full` needs) by
    /// nonlinear least squares, starting from the geometry in the recording's configuration.
    #[arg(long)]
    model: bool,
    /// Text recorded as the calibration's provenance (default: the command and the
    /// recording's source).
    #[arg(long)]
    provenance: Option<String>,
}

/// Command-line arguments of `inlock-sim calibrate-both`.
#[derive(Debug, clap::Args)]
pub struct CalibrateBothArgs {
    /// Calibration scenario.
    #[arg(long, default_value = "data/scenarios/calibration.toml")]
    scenario: PathBuf,
    /// Seed of the calibration run.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Scenario overrides `KEY=VALUE`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Output calibration TOML.
    #[arg(long)]
    out: PathBuf,
}

pub fn calibrate(a: CalibrateArgs) -> Result<()> {
    let CalibrateArgs {
        recording,
        out,
        model,
        provenance,
    } = a;
    let rec = record::load(&recording)?;
    if rec.reference.is_empty() {
        bail!(
            "{}: no ground-truth channel (/inlock/ground_truth): calibration needs a reference",
            recording.display()
        );
    }
    let cfg = if rec.meta.config_toml.trim().is_empty() {
        Config::paper_default()
    } else {
        Config::from_toml_str(
            &rec.meta.config_toml,
            &format!("{} (config metadata)", recording.display()),
        )
        .with_context(|| format!("{}: configuration metadata", recording.display()))?
    };
    let opt = calibrate::FitOptions {
        saturation_v: cfg.gates.adc_full_scale_v - cfg.gates.saturation_margin_v,
        ..calibrate::FitOptions::default()
    };
    let prov =
        provenance.unwrap_or_else(|| format!("inlock-sim calibrate {}", recording.display()));
    let mut cal = calibrate::fit_paper(&rec.frames, &rec.reference, &cfg.receiver, &opt, &prov)
        .with_context(|| format!("{}: calibration", recording.display()))?;
    if model {
        let frames = rec
            .frames
            .iter()
            .map(|t| &t.frame)
            .zip(rec.slot_ends_us.iter().copied());
        let samples = inlock_sim::compare::model_samples(frames, &rec.reference, 1);
        let init = inlock_core::full::ModelParams::from_geometry(&cfg.beacon, &cfg.receiver);
        let m = inlock_sim::compare::fit_physical_model(&samples, &init, opt.saturation_v)
            .with_context(|| format!("{}: physical-model fit", recording.display()))?;
        cal.model = Some(m);
    }
    let mut text = String::new();
    text.push_str("# InLock paper-mode calibration (f_j(l) = k0 + k1 l + k2 l^2, g_j(V1) = b0 + b1 V1 + b2 V1^2)\n");
    if model {
        text.push_str(
            "# and full mode's physical model (docs/model.md eq. 1, nonlinear least squares)\n",
        );
    }
    text.push_str(&format!("# fitted by: {prov}\n"));
    text.push_str(&format!("# recording source: {}\n", rec.meta.source));
    text.push_str(&format!(
        "# {} optical frames, {} reference samples\n",
        rec.frames.len(),
        rec.reference.len()
    ));
    write_calibration(&out, &text, &cal)?;
    for (j, name) in ["A", "B", "C"].iter().enumerate() {
        let r = &cal.residuals;
        println!(
            "PD {name}: f rms {:.2e} (max {:.2e}, {} samples), g rms {:.2e} (max {:.2e}, {} samples)",
            r.ratio_rms[j],
            r.ratio_max_abs[j],
            r.samples[j][0],
            r.tan2_rms[j],
            r.tan2_max_abs[j],
            r.samples[j][1]
        );
    }
    if let Some(m) = &cal.model {
        print_model_residuals(m);
    }
    Ok(())
}

pub fn calibrate_both(a: CalibrateBothArgs) -> Result<()> {
    let CalibrateBothArgs {
        scenario,
        seed,
        set,
        out,
    } = a;
    let sc = Scenario::load(&scenario, &set)
        .with_context(|| format!("loading {}", scenario.display()))?;
    let cal = inlock_sim::compare::calibrate_both(&sc, seed)
        .with_context(|| format!("{}: calibration", scenario.display()))?;
    let header = format!(
        "# InLock calibration: paper-mode curves and full mode's physical model\n\
         # fitted by: inlock-sim calibrate-both --scenario {} --seed {seed}{}\n",
        scenario.display(),
        set.iter()
            .map(|s| format!(" --set {s}"))
            .collect::<String>()
    );
    write_calibration(&out, &header, &cal)?;
    if let Some(m) = &cal.model {
        print_model_residuals(m);
    }
    Ok(())
}

/// The physical model's residuals, per channel (as the paper curves' are printed).
fn print_model_residuals(m: &inlock_core::full::ModelCalibration) {
    for (j, name) in ["A", "B", "C"].iter().enumerate() {
        let per_led: Vec<String> = (0..m.params.leds_used())
            .map(|i| {
                format!(
                    "LED{} ln V rms {:.2e} (V rms {:.2e} V)",
                    i + 1,
                    m.residual_rms_ln[j][i],
                    m.residual_rms_v[j][i]
                )
            })
            .collect();
        println!("PD {name} model: {}", per_led.join(", "));
    }
    println!(
        "model noise: {:.2e} relative + {:.2e} V; {} channel samples used, {} rejected",
        m.noise_rel, m.noise_abs_v, m.samples_used, m.samples_rejected
    );
    print_model_verdict(m);
}

/// The calibration's verdict on its physical model, and what full mode will do with it.
fn print_model_verdict(m: &inlock_core::full::ModelCalibration) {
    match &m.verdict {
        Some(v) => {
            println!("model verdict: {v}");
            if !v.adequate {
                println!(
                    "model verdict: full mode will run paper mode instead (health flag MODEL_INADEQUATE)"
                );
            }
        }
        None => println!("model verdict: none (calibration from before the verdict)"),
    }
}

/// Writes a calibration TOML after its comment `header` (creating the folder) and says so.
fn write_calibration(out: &Path, header: &str, cal: &Calibration) -> Result<()> {
    let body = cal
        .to_toml_string()
        .with_context(|| format!("{}: writing the calibration", out.display()))?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(out, format!("{header}{body}"))
        .with_context(|| format!("writing {}", out.display()))?;
    println!("{}: written", out.display());
    Ok(())
}
