//! `cargo xtask mcu-bench`: the estimator on a Cortex-M4 under QEMU (mps2-an386, `-icount
//! shift=0`), instructions per optical step, flash and RAM of the Teensy image, and bit-identity
//! with the host. The harness is `firmware/qemu-bench` (same target and release profile as the
//! Teensy firmware; one binary per mode: `inlock-qemu-bench` paper, `inlock-qemu-bench-full`
//! full); the host side is `tools/inlock-mcu-bench`.

use crate::flash::{Image, build_release, firmware_target_dir};
use crate::test::Step;
use crate::util::{cargo, firmware_cargo, root, run as sh};
use anyhow::{Context, Result};
use std::path::PathBuf;

/// Arguments of `cargo xtask mcu-bench`.
#[derive(Debug, clap::Args)]
pub struct McuBenchArgs {
    /// Recording whose inputs are replayed (default: data/recordings/demo.mcap).
    pub recording: Option<PathBuf>,
    /// Replay this many seconds of inputs synthesised from the paper model instead.
    #[arg(long, value_name = "SECONDS", conflicts_with = "recording")]
    pub synthetic: Option<f64>,
    /// Estimator: `paper` (what the Teensy links) or `full` (the FullEstimator).
    #[arg(long, default_value = "paper", value_parser = ["paper", "full"])]
    pub mode: String,
    /// Calibration TOML instead of the recording's (full mode uses its `model` table; without
    /// one the nominal model of the configured geometry, reported as such). Full mode's default:
    /// data/calibration/full-sim.toml.
    #[arg(long, value_name = "FILE")]
    pub calibration: Option<PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Time the receiver's slot lock (firmware/logic) instead of the estimator: the sample
    /// interrupt's part per sample (checked against the 4 kHz tick with the ADC's conversions)
    /// and the main loop's frame-end step apart; `firmware/qemu-bench/src/lock.rs`, which
    /// synthesises a three-LED beacon's nine channels.
    #[arg(long, conflicts_with_all = ["recording", "synthetic", "calibration", "json"])]
    pub lock: bool,
}

/// Builds `inlock-qemu-bench-lock` and runs it under QEMU (same machine and `-icount` as the
/// estimator harness); it prints its one `LOCK ...` line and fails unless the lock held and the
/// worst sample interrupt fits the sample tick.
fn lock_bench() -> Result<()> {
    sh(firmware_cargo()
        .args([
            "build",
            "--release",
            "-p",
            "inlock-qemu-bench",
            "--bin",
            "inlock-qemu-bench-lock",
            "--target-dir",
        ])
        .arg(firmware_target_dir()))?;
    let elf = firmware_target_dir().join("thumbv7em-none-eabi/release/inlock-qemu-bench-lock");
    sh(std::process::Command::new("qemu-system-arm")
        .args(["-M", "mps2-an386", "-cpu", "cortex-m4", "-nographic"])
        .args(["-monitor", "none", "-serial", "none"])
        .args(["-semihosting-config", "enable=on,target=native"])
        .args(["-icount", "shift=0", "-kernel"])
        .arg(elf))
}

/// Goal for one optical frame with its IMU samples, instructions (docs/design.md: a straightforward
/// nalgebra implementation measured about 177,000; the 30 ms frame at 72 MHz holds 2.16 million).
pub const INSTRUCTIONS_PER_STEP_BUDGET: u32 = 50_000;
/// Limit of the Teensy (paper) image's flash use, bytes (`flash::PAPER_FLASH_LIMIT_BYTES`).
pub const FLASH_BUDGET_BYTES: u32 = crate::flash::PAPER_FLASH_LIMIT_BYTES;
/// Goal for one 30 ms tracking frame of full mode with its IMU samples, instructions;
/// asserted by `cargo xtask test` on the demo (the multi-start acquisition frame is reported
/// apart).
pub const FULL_INSTRUCTIONS_PER_STEP_GOAL: u32 = 100_000;

fn harness_elf(mode: &str) -> PathBuf {
    let name = if mode == "full" {
        "inlock-qemu-bench-full"
    } else {
        "inlock-qemu-bench"
    };
    firmware_target_dir()
        .join("thumbv7em-none-eabi/release")
        .join(name)
}

fn default_recording() -> PathBuf {
    root().join("data/recordings/demo.mcap")
}

/// Paper curves plus full mode's fitted `model` table (fitted on the twin's calibration run).
fn full_calibration() -> PathBuf {
    root().join("data/calibration/full-sim.toml")
}

/// Builds the firmware image and the harness and runs the host tool in `mode` with `extra`
/// arguments.
fn bench(source: &[String], mode: &str, json: bool, extra: &[String]) -> Result<()> {
    // Separate invocations: cortex-m-rt's features must not be unified between the two bins.
    let elf = build_release()?;
    sh(firmware_cargo()
        .args([
            "build",
            "--release",
            "-p",
            "inlock-qemu-bench",
            "--target-dir",
        ])
        .arg(firmware_target_dir()))?;
    let bytes = std::fs::read(&elf).with_context(|| format!("reading {}", elf.display()))?;
    let image = Image::from_elf(&bytes).with_context(|| format!("reading {}", elf.display()))?;
    let mut cmd = cargo();
    cmd.args(["run", "--quiet", "-p", "inlock-mcu-bench", "--"]);
    cmd.args(source);
    cmd.args(["--mode", mode]);
    cmd.arg("--harness").arg(harness_elf(mode));
    cmd.args(["--flash-bytes", &image.flash_bytes().to_string()]);
    cmd.args(["--ram-bytes", &image.ram_bytes.to_string()]);
    if json {
        cmd.arg("--json");
    }
    cmd.args(extra);
    sh(&mut cmd)
}

fn source_args(recording: Option<&PathBuf>, synthetic: Option<f64>) -> Vec<String> {
    match (recording, synthetic) {
        (_, Some(s)) => vec!["--synthetic".into(), s.to_string()],
        (Some(r), None) => vec![r.display().to_string()],
        (None, None) => vec![default_recording().display().to_string()],
    }
}

pub fn run(args: &McuBenchArgs) -> Result<()> {
    if args.lock {
        return lock_bench();
    }
    let mut extra = Vec::new();
    if args.mode == "full" {
        extra.push("--goal-insns-per-step".to_string());
        extra.push(FULL_INSTRUCTIONS_PER_STEP_GOAL.to_string());
    }
    let calibration = args.calibration.clone().or_else(|| {
        // Full mode needs the physical-model table the demo's own calibration lacks.
        (args.mode == "full")
            .then(full_calibration)
            .filter(|p| p.is_file())
    });
    if let Some(c) = &calibration {
        extra.push("--calibration".to_string());
        extra.push(c.display().to_string());
    }
    bench(
        &source_args(args.recording.as_ref(), args.synthetic),
        &args.mode,
        args.json,
        &extra,
    )
}

/// The demo recording when it exists; otherwise 20 s synthesised from the model.
fn test_source() -> Vec<String> {
    let rec = default_recording();
    if rec.is_file() {
        source_args(Some(&rec), None)
    } else {
        eprintln!(
            "{} not found: using 20 s of synthetic inputs",
            rec.display()
        );
        source_args(None, Some(20.0))
    }
}

/// Checks this subcommand contributes to `cargo xtask test`.
pub fn test_steps() -> Vec<Step> {
    let budget = vec![
        "--max-insns-per-step".to_string(),
        INSTRUCTIONS_PER_STEP_BUDGET.to_string(),
        "--max-flash-bytes".to_string(),
        FLASH_BUDGET_BYTES.to_string(),
    ];
    // The tool's own unit tests run in the `test inlock-mcu-bench` member step.
    vec![
        Step::external(
            "mcu-bench: QEMU Cortex-M4 vs host, bit-identical, budgets",
            move |_| bench(&test_source(), "paper", false, &budget),
        ),
        // Full mode: bit-identity and the 100,000 goal on the tracking frames.
        Step::external(
            "mcu-bench full mode: QEMU Cortex-M4 vs host, bit-identical, goal",
            move |_| {
                let goal = FULL_INSTRUCTIONS_PER_STEP_GOAL.to_string();
                let mut extra = vec![
                    "--goal-insns-per-step".to_string(),
                    goal.clone(),
                    "--max-insns-per-step".to_string(),
                    goal,
                ];
                let cal = full_calibration();
                if cal.is_file() {
                    extra.push("--calibration".to_string());
                    extra.push(cal.display().to_string());
                }
                bench(&test_source(), "full", false, &extra)
            },
        ),
        // The receiver's slot lock on the Cortex-M4: it must lock (its cost is printed).
        Step::external("mcu-bench slot lock: QEMU Cortex-M4, locks", |_| {
            lock_bench()
        }),
    ]
}
