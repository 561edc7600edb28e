//! `inlock-mcu-bench`: the estimator on a Cortex-M4 (QEMU mps2-an386) against the host, on the
//! inputs of a recording. Normally run through `cargo xtask mcu-bench`, which builds the harness
//! and passes the Teensy image's sizes.

use anyhow::{Context, Result, bail};
use clap::Parser;
use inlock_core::model::{Pose, amplitudes};
use inlock_core::{Calibration, Config, ImuSample, Input, OpticalFrame};
use inlock_mcu_bench::{
    Figures, INPUT_FILE, NOMINAL_INSNS_PER_TICK, compare, encode_inputs, host_estimates,
    parse_output, run_qemu,
};
use std::path::PathBuf;
use std::time::Duration;

/// Replays a recording's inputs through inlock-core on QEMU's Cortex-M4 and on the host, counts
/// instructions per optical step and checks that both give the same bits.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    /// Recording (MCAP) whose inputs, configuration and calibration are used.
    recording: Option<PathBuf>,
    /// Use this many seconds of inputs synthesised from the paper model instead of a recording.
    #[arg(long, value_name = "SECONDS", conflicts_with = "recording")]
    synthetic: Option<f64>,
    /// The harness ELF (firmware/target/thumbv7em-none-eabi/release/inlock-qemu-bench).
    #[arg(long)]
    harness: PathBuf,
    /// qemu-system-arm to run.
    #[arg(long, default_value = "qemu-system-arm")]
    qemu: PathBuf,
    /// Flash used by the Teensy image, bytes (reported; measured by the caller from its ELF).
    #[arg(long)]
    flash_bytes: Option<u64>,
    /// Static RAM used by the Teensy image, bytes.
    #[arg(long)]
    ram_bytes: Option<u64>,
    /// Fail when the largest optical step (with its IMU samples) exceeds this many instructions.
    #[arg(long)]
    max_insns_per_step: Option<f64>,
    /// Fail when the flash use exceeds this many bytes.
    #[arg(long)]
    max_flash_bytes: Option<u64>,
    /// Limit on QEMU's run time, s.
    #[arg(long, default_value_t = 600)]
    timeout_s: u64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Run QEMU in this directory and keep the harness's input and output files there.
    #[arg(long, value_name = "DIR")]
    keep: Option<PathBuf>,
}

/// `seconds` of a level receiver driving a 0.5 m circle around (0, 0.9) m at 0.2 m/s: IMU at
/// 100 Hz, optical frames from eq. 1 every 30 ms.
fn synthetic(cfg: &Config, seconds: f64) -> Vec<Input> {
    let (r, v, cy) = (0.5f32, 0.2f32, 0.9f32);
    let w = v / r; // yaw rate, rad/s
    let mut inputs = Vec::new();
    let end_us = (seconds * 1e6) as u64;
    let mut t_us = 0u64;
    while t_us <= end_us {
        let t = t_us as f32 * 1e-6;
        if t_us.is_multiple_of(10_000) {
            inputs.push(Input::Imu(ImuSample {
                t_us,
                gyro_rad_s: [0.0, 0.0, w],
                // Centripetal acceleration towards the centre is +y in the body (turning left).
                accel_m_s2: [0.0, v * w, 9.81],
            }));
        }
        if t_us.is_multiple_of(30_000) && t_us > 0 {
            let a = w * t;
            let pose = Pose::level(r * a.sin(), cy - r * a.cos(), -cfg.height_m, a);
            inputs.push(Input::Optical(OpticalFrame {
                t_us,
                amplitude_v: amplitudes(&cfg.beacon, &cfg.receiver, &pose),
                led_count: cfg.beacon.led_count() as u8,
            }));
        }
        t_us += 10_000;
    }
    inputs
}

fn load(args: &Args) -> Result<(String, Config, Calibration, Vec<Input>)> {
    if let Some(seconds) = args.synthetic {
        let cfg = Config::paper_default();
        let cal = Calibration::from_model_grid(&cfg.beacon, &cfg.receiver, cfg.height_m, 1.0)
            .context("model calibration for the paper defaults")?;
        let inputs = synthetic(&cfg, seconds);
        return Ok((format!("synthetic {seconds} s"), cfg, cal, inputs));
    }
    let Some(path) = &args.recording else {
        bail!("give a recording (REC.mcap) or --synthetic SECONDS");
    };
    let rec = inlock_host::recording::Recording::open(path)
        .with_context(|| format!("opening {}", path.display()))?;
    let meta = rec.meta();
    let origin = format!("{} (metadata config_toml)", path.display());
    let cfg = Config::from_toml_str(&meta.config_toml, &origin).with_context(|| origin.clone())?;
    let origin = format!("{} (metadata calibration_toml)", path.display());
    let cal = Calibration::from_toml_str(&meta.calibration_toml, &origin)
        .with_context(|| origin.clone())?;
    Ok((path.display().to_string(), cfg, cal, rec.inputs()))
}

fn main() -> Result<()> {
    let args = Args::parse();
    let (source, cfg, cal, inputs) = load(&args)?;
    let optical = inputs
        .iter()
        .filter(|i| matches!(i, Input::Optical(_)))
        .count();
    if optical == 0 {
        bail!("{source} holds no optical frame");
    }
    let tmp = tempfile::tempdir().context("temporary directory for QEMU")?;
    let dir = match &args.keep {
        Some(d) => {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
            d.clone()
        }
        None => tmp.path().to_path_buf(),
    };
    let input_path = dir.join(INPUT_FILE);
    std::fs::write(&input_path, encode_inputs(&cfg, &cal, &inputs)?)
        .with_context(|| format!("writing {}", input_path.display()))?;
    eprintln!(
        "running {} inputs ({optical} optical frames) of {source} on QEMU mps2-an386 ...",
        inputs.len()
    );
    // QEMU runs in the temporary directory (the harness's files are relative to it).
    let harness = std::fs::canonicalize(&args.harness)
        .with_context(|| format!("harness ELF {}", args.harness.display()))?;
    let text = run_qemu(
        &args.qemu,
        &harness,
        &dir,
        Duration::from_secs(args.timeout_s),
    )?;
    let run = parse_output(&text)?;
    let fig = Figures::from_run(&run)?;
    // The tick → instruction ratio is a property of QEMU's icount, checked on every run.
    if (fig.insns_per_tick - NOMINAL_INSNS_PER_TICK).abs() > 0.01 * NOMINAL_INSNS_PER_TICK {
        bail!(
            "calibration loop gives {:.2} instructions per SysTick tick, expected {NOMINAL_INSNS_PER_TICK} \
             (is -icount shift=0 in effect?)",
            fig.insns_per_tick
        );
    }
    let host = host_estimates(&cfg, &cal, &inputs);
    let mcu: Vec<_> = run.steps.iter().map(|s| s.estimate).collect();
    let mismatch = compare(&host, &mcu);
    let bit_identical = mismatch.is_none();

    if args.json {
        let obj = serde_json::json!({
            "source": source,
            "optical_steps": fig.steps,
            "instructions_per_step_mean": fig.per_step_mean.round(),
            "instructions_per_step_max": fig.per_step_max.round(),
            "instructions_optical_mean": fig.optical_mean.round(),
            "instructions_imu_mean": fig.imu_mean.round(),
            "instructions_per_tick": fig.insns_per_tick,
            "flash_bytes": args.flash_bytes,
            "ram_bytes": args.ram_bytes,
            "stack_peak_bytes": run.stack_peak_bytes,
            "bit_identical": bit_identical,
        });
        println!("{obj}");
    } else {
        let at72 = |insns: f64| insns / 72e6 * 1e3; // ms at 72 MHz, one instruction per cycle
        println!("source                         {source}");
        println!("optical steps                  {}", fig.steps);
        println!(
            "instructions per step, mean    {:>9.0}  (≈ {:.2} ms at 72 MHz, 1 instr/cycle)",
            fig.per_step_mean,
            at72(fig.per_step_mean)
        );
        println!(
            "instructions per step, max     {:>9.0}  (≈ {:.2} ms)",
            fig.per_step_max,
            at72(fig.per_step_max)
        );
        println!("  push_optical mean            {:>9.0}", fig.optical_mean);
        println!("  push_imu mean                {:>9.0}", fig.imu_mean);
        if let Some(b) = args.flash_bytes {
            println!(
                "flash (Teensy image)           {b:>9} bytes ({:.1} KiB)",
                b as f64 / 1024.0
            );
        }
        if let Some(b) = args.ram_bytes {
            println!("static RAM (Teensy image)      {b:>9} bytes");
        }
        println!(
            "stack peak (harness)           {:>9} bytes",
            run.stack_peak_bytes
        );
        println!("bit-identical to the host      {bit_identical}");
    }
    if let Some(m) = mismatch {
        bail!("the MCU's estimates differ from the host's: {m}");
    }
    if let Some(max) = args.max_insns_per_step
        && fig.per_step_max > max
    {
        bail!(
            "largest optical step takes {:.0} instructions, over the budget of {max:.0}",
            fig.per_step_max
        );
    }
    if let (Some(max), Some(b)) = (args.max_flash_bytes, args.flash_bytes)
        && b > max
    {
        bail!("flash use {b} bytes is over the budget of {max} bytes");
    }
    Ok(())
}
