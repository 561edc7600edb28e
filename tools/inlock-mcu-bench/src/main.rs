//! `inlock-mcu-bench`: the estimator on a Cortex-M4 (QEMU mps2-an386) against the host, on the
//! inputs of a recording. Normally run through `cargo xtask mcu-bench`, which builds the harness
//! and passes the Teensy image's sizes.

use anyhow::{Context, Result, bail};
use clap::Parser;
use inlock_core::model::{Pose, amplitudes};
use inlock_core::{Calibration, Config, ImuSample, Input, OpticalFrame};
use inlock_core::{MAX_LEDS, Mode};
use inlock_host::recording::Recording;
use inlock_mcu_bench::{
    Figures, INPUT_FILE, ModelSource, NOMINAL_INSNS_PER_TICK, compare, encode_inputs,
    full_mode_setup, host_estimates, led_time_offsets, parse_output, run_qemu, tracking_steps,
};
use inlock_wire::DeviceMsg;
use std::path::{Path, PathBuf};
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
    /// Estimator to run: `paper` (PaperEstimator, what the Teensy links) or `full`
    /// (FullEstimator).
    #[arg(long, value_enum, default_value_t = BenchMode::Paper)]
    mode: BenchMode,
    /// Calibration TOML to use instead of the recording's (full mode takes its `model` table;
    /// without one it runs the nominal model of the configured geometry and says so).
    #[arg(long, value_name = "FILE")]
    calibration: Option<PathBuf>,
    /// The harness ELF for the mode (firmware/target/thumbv7em-none-eabi/release/
    /// inlock-qemu-bench for paper, inlock-qemu-bench-full for full).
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
    /// Fail when the largest optical step (with its IMU samples) exceeds this many instructions
    /// (paper: over all steps; full: over the tracking steps, not the multi-start acquisitions).
    #[arg(long)]
    max_insns_per_step: Option<f64>,
    /// Report the largest step against this goal (met, or the gap), without failing (same steps
    /// as `--max-insns-per-step`).
    #[arg(long)]
    goal_insns_per_step: Option<f64>,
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
    /// Replay the slot lock on the recording's raw samples (`/inlock/adc_samples`) instead of
    /// the estimator: `--harness` is then `inlock-qemu-bench-lock`; the settled slots' digests
    /// on the Cortex-M4 and on this machine must be equal.
    #[arg(long, conflicts_with_all = ["synthetic", "calibration"])]
    lock_replay: bool,
}

/// Which estimator the harness runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum BenchMode {
    /// The paper's estimator.
    Paper,
    /// The beyond-paper estimator.
    Full,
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

/// What a run replays: source name, configuration, calibration, inputs and the LED
/// measurement-time offsets within a frame (s; zeros for synthetic frames).
struct Loaded {
    source: String,
    cfg: Config,
    cal: Calibration,
    inputs: Vec<Input>,
    led_time_offset_s: [f32; MAX_LEDS],
}

fn load(args: &Args) -> Result<Loaded> {
    if let Some(seconds) = args.synthetic {
        let cfg = Config::paper_default();
        let cal = Calibration::from_model_grid(&cfg.beacon, &cfg.receiver, cfg.height_m, 1.0)
            .context("model calibration for the paper defaults")?;
        let inputs = synthetic(&cfg, seconds);
        return Ok(Loaded {
            source: format!("synthetic {seconds} s"),
            cfg,
            cal,
            inputs,
            led_time_offset_s: [0.0; MAX_LEDS],
        });
    }
    let Some(path) = &args.recording else {
        bail!("give a recording (REC.mcap) or --synthetic SECONDS");
    };
    let rec = Recording::open(path).with_context(|| format!("opening {}", path.display()))?;
    let meta = rec.meta();
    let origin = format!("{} (metadata config_toml)", path.display());
    let cfg = Config::from_toml_str(&meta.config_toml, &origin).with_context(|| origin.clone())?;
    let origin = format!("{} (metadata calibration_toml)", path.display());
    let cal = Calibration::from_toml_str(&meta.calibration_toml, &origin)
        .with_context(|| origin.clone())?;
    // The slot timing of the first optical frame (the schedule does not change in a run).
    let led_time_offset_s = rec
        .frames()
        .iter()
        .find_map(|f| match &f.frame.msg {
            DeviceMsg::Optical(o) => Some(led_time_offsets(o.t_us, o.slot_end_us, o.led_count)),
            _ => None,
        })
        .unwrap_or([0.0; MAX_LEDS]);
    Ok(Loaded {
        source: path.display().to_string(),
        cfg,
        cal,
        inputs: rec.inputs(),
        led_time_offset_s,
    })
}

/// QEMU's working directory, where the harness's files are: `--keep`'s (created if missing) or
/// the temporary `tmp`.
fn work_dir(args: &Args, tmp: &Path) -> Result<PathBuf> {
    match &args.keep {
        Some(d) => {
            std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
            Ok(d.clone())
        }
        None => Ok(tmp.to_path_buf()),
    }
}

/// Runs `--harness` under QEMU in `dir` (named by its absolute path, since its files are
/// relative to QEMU's working directory) and returns what it printed.
fn run_harness(args: &Args, dir: &Path) -> Result<String> {
    let harness = std::fs::canonicalize(&args.harness)
        .with_context(|| format!("harness ELF {}", args.harness.display()))?;
    run_qemu(
        &args.qemu,
        &harness,
        dir,
        Duration::from_secs(args.timeout_s),
    )
}

/// `--lock-replay`: the slot lock on recorded samples, QEMU against the host.
fn lock_replay(args: &Args) -> Result<()> {
    use inlock_mcu_bench::lock_replay::{REPLAY_FILE, host_replay, parse_line, replay_file};
    let Some(path) = &args.recording else {
        bail!("--lock-replay needs a recording with raw samples (REC.mcap)");
    };
    let rec = Recording::open(path).with_context(|| format!("opening {}", path.display()))?;
    let leds = rec
        .frames
        .iter()
        .find_map(|f| match &f.frame.msg {
            DeviceMsg::Hello(h) => Some(h.led_count),
            _ => None,
        })
        .with_context(|| format!("{}: no Hello (the beacon's LED count)", path.display()))?;
    let file = replay_file(&rec.adc_samples, leds)
        .with_context(|| format!("{}: raw samples", path.display()))?;
    let tmp = tempfile::tempdir().context("temporary directory for QEMU")?;
    let dir = work_dir(args, tmp.path())?;
    let replay_path = dir.join(REPLAY_FILE);
    std::fs::write(&replay_path, &file)
        .with_context(|| format!("writing {}", replay_path.display()))?;
    let out = run_harness(args, &dir)?;
    let mcu = parse_line(&out)?;
    let host = host_replay(&rec.adc_samples, leds)?;
    println!(
        "slot lock replayed on {} ({} LEDs): {} samples, {} settled slots, lock {}",
        path.display(),
        leds,
        host.samples,
        host.settled,
        host.state
    );
    println!(
        "  digest on the Cortex-M4 (QEMU) {:016x}, on the host {:016x}",
        mcu.digest, host.digest
    );
    if mcu != host {
        bail!("the lock's replay differs between the Cortex-M4 and the host: {mcu:?} vs {host:?}");
    }
    println!("  bit-identical");
    Ok(())
}

fn main() -> Result<()> {
    let args = Args::parse();
    if args.lock_replay {
        return lock_replay(&args);
    }
    let Loaded {
        source,
        cfg,
        cal,
        inputs,
        led_time_offset_s,
    } = load(&args)?;
    let (cal, cal_source) = match &args.calibration {
        Some(p) => (
            Calibration::load(p).with_context(|| format!("calibration {}", p.display()))?,
            p.display().to_string(),
        ),
        None => (cal, format!("{source} (metadata calibration_toml)")),
    };
    let (cfg, cal, model) = match args.mode {
        BenchMode::Paper => {
            let mut cfg = cfg;
            cfg.mode = Mode::Paper;
            (cfg, cal, None)
        }
        BenchMode::Full => {
            let (cfg, cal, src) = full_mode_setup(&cfg, &cal, led_time_offset_s);
            let what = match src {
                ModelSource::Fitted => format!("fitted, from {cal_source}"),
                ModelSource::Nominal => format!(
                    "NOMINAL (no model table in {cal_source}): ModelCalibration::nominal(ModelParams::from_geometry(beacon, receiver))"
                ),
            };
            (cfg, cal, Some((src, what)))
        }
    };
    let optical = inputs
        .iter()
        .filter(|i| matches!(i, Input::Optical(_)))
        .count();
    if optical == 0 {
        bail!("{source} holds no optical frame");
    }
    let tmp = tempfile::tempdir().context("temporary directory for QEMU")?;
    let dir = work_dir(&args, tmp.path())?;
    let input_path = dir.join(INPUT_FILE);
    std::fs::write(&input_path, encode_inputs(&cfg, &cal, &inputs)?)
        .with_context(|| format!("writing {}", input_path.display()))?;
    eprintln!(
        "running {} inputs ({optical} optical frames) of {source} on QEMU mps2-an386 ...",
        inputs.len()
    );
    let text = run_harness(&args, &dir)?;
    let run = parse_output(&text)?;
    let fig = Figures::from_run(&run)?;
    let tracking = tracking_steps(&run);
    let acquisitions = tracking.iter().filter(|t| !**t).count();
    let track = Figures::from_steps(&run, &tracking).ok();
    // Paper mode's budget covers every step (its initialisation is closed-form); full mode's
    // goal covers the tracking steps, its multi-start (re-)acquisition is reported apart.
    let (checked, what) = match (args.mode, &track) {
        (BenchMode::Full, Some(t)) => (*t, "the tracking steps"),
        _ => (fig, "all steps"),
    };
    // The tick → instruction ratio is a property of QEMU's icount, checked on every run.
    if (fig.insns_per_tick - NOMINAL_INSNS_PER_TICK).abs() > 0.01 * NOMINAL_INSNS_PER_TICK {
        bail!(
            "calibration loop gives {:.2} instructions per SysTick tick, expected {NOMINAL_INSNS_PER_TICK} \
             (is -icount shift=0 in effect?)",
            fig.insns_per_tick
        );
    }
    let host = host_estimates(&cfg, &cal, &inputs)?;
    let mcu: Vec<_> = run.steps.iter().map(|s| s.estimate).collect();
    let mismatch = compare(&host, &mcu);
    let bit_identical = mismatch.is_none();

    if args.json {
        let obj = serde_json::json!({
            "source": source,
            "mode": match args.mode { BenchMode::Paper => "paper", BenchMode::Full => "full" },
            "calibration": cal_source,
            "model_calibration": model.as_ref().map(|(s, _)| match s {
                ModelSource::Fitted => "fitted",
                ModelSource::Nominal => "nominal",
            }),
            "led_count": cfg.beacon.led_count(),
            "led_time_offset_s": cfg.full.led_time_offset_s,
            "optical_steps": fig.steps,
            "instructions_per_step_mean": fig.per_step_mean.round(),
            "instructions_per_step_max": fig.per_step_max.round(),
            "instructions_optical_mean": fig.optical_mean.round(),
            "instructions_optical_max": fig.optical_max.round(),
            "instructions_imu_mean": fig.imu_mean.round(),
            "instructions_imu_per_step_mean": fig.imu_per_step_mean.round(),
            "instructions_imu_per_step_max": fig.imu_per_step_max.round(),
            "instructions_per_tick": fig.insns_per_tick,
            "flash_bytes": args.flash_bytes,
            "ram_bytes": args.ram_bytes,
            "stack_peak_bytes": run.stack_peak_bytes,
            "bit_identical": bit_identical,
            "goal_instructions_per_step": args.goal_insns_per_step,
            "acquisition_steps": acquisitions,
            "tracking": track.map(|t| serde_json::json!({
                "steps": t.steps,
                "instructions_per_step_mean": t.per_step_mean.round(),
                "instructions_per_step_max": t.per_step_max.round(),
                "instructions_optical_mean": t.optical_mean.round(),
                "instructions_optical_max": t.optical_max.round(),
                "instructions_imu_per_step_mean": t.imu_per_step_mean.round(),
                "instructions_imu_per_step_max": t.imu_per_step_max.round(),
            })),
        });
        println!("{obj}");
    } else {
        let at72 = |insns: f64| insns / 72e6 * 1e3; // ms at 72 MHz, one instruction per cycle
        println!("source                         {source}");
        match &model {
            None => println!("mode                           paper"),
            Some((_, what)) => {
                println!(
                    "mode                           full ({} LEDs, LED time offsets {:?} s)",
                    cfg.beacon.led_count(),
                    cfg.full.led_time_offset_s
                );
                println!("model calibration              {what}");
            }
        }
        println!(
            "optical steps                  {} ({acquisitions} not tracking: before the first \
             estimate or (re-)acquisition)",
            fig.steps
        );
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
        println!(
            "  push_optical mean / max      {:>9.0} / {:.0}",
            fig.optical_mean, fig.optical_max
        );
        println!(
            "  push_imu per step mean / max {:>9.0} / {:.0}",
            fig.imu_per_step_mean, fig.imu_per_step_max
        );
        println!("  push_imu per call mean       {:>9.0}", fig.imu_mean);
        if let (BenchMode::Full, Some(t)) = (args.mode, &track) {
            println!("tracking steps only            {:>9}", t.steps);
            println!(
                "  per step mean / max          {:>9.0} / {:.0}",
                t.per_step_mean, t.per_step_max
            );
            println!(
                "  push_optical mean / max      {:>9.0} / {:.0}",
                t.optical_mean, t.optical_max
            );
            println!(
                "  push_imu per step mean / max {:>9.0} / {:.0}",
                t.imu_per_step_mean, t.imu_per_step_max
            );
        }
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
        if let Some(goal) = args.goal_insns_per_step {
            if checked.per_step_max <= goal {
                println!(
                    "goal {goal:.0} per step          met by {what} (max {:.0})",
                    checked.per_step_max
                );
            } else {
                println!(
                    "goal {goal:.0} per step          NOT MET by {what}: max {:.0} ({:+.0}), mean {:.0} ({:+.0})",
                    checked.per_step_max,
                    checked.per_step_max - goal,
                    checked.per_step_mean,
                    checked.per_step_mean - goal
                );
            }
        }
    }
    if let Some(m) = mismatch {
        bail!("the MCU's estimates differ from the host's: {m}");
    }
    if let Some(max) = args.max_insns_per_step
        && checked.per_step_max > max
    {
        bail!(
            "largest optical step ({what}) takes {:.0} instructions, over the budget of {max:.0}",
            checked.per_step_max
        );
    }
    if let (Some(max), Some(b)) = (args.max_flash_bytes, args.flash_bytes)
        && b > max
    {
        bail!("flash use {b} bytes is over the budget of {max} bytes");
    }
    Ok(())
}
