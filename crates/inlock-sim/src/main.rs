//! `inlock-sim`: the InLock digital twin's command line. This file parses and dispatches; each
//! subcommand lives in `cli/`.

mod cli;

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(
    name = "inlock-sim",
    version,
    about = "InLock digital twin: simulate, calibrate, evaluate, sweep, optimise"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Simulate a scenario and write a recording (wire frames + ground truth), as the host
    /// recorder writes one from the real device.
    Run(cli::run::RunArgs),
    /// Fit the paper's calibration curves f and g per photodiode from a recording with a
    /// reference (ground-truth) channel; with `--model` also full mode's physical model.
    Calibrate(cli::calibrate::CalibrateArgs),
    /// Run the estimator on recordings and score x, y and heading against the reference.
    Eval(cli::eval::EvalArgs),
    /// Simulate a calibration run and fit both calibrations from it: the paper's curves and
    /// full mode's physical model (the `model` table `--mode full` needs).
    CalibrateBoth(cli::calibrate::CalibrateBothArgs),
    /// Calibrate on one run and evaluate paper mode on another (different seed and trajectory),
    /// and compare the standard deviations with the paper's (±30 % band).
    PaperTable(cli::paper_table::PaperTableArgs),
    /// Monte Carlo over seeds and a scenario matrix (heights × speeds × trajectories), both
    /// cores; one row per cell.
    Sweep(cli::sweep::SweepArgs),
    /// Paper mode against full mode on identical runs: heights × speeds × occlusion, one row per cell.
    Compare(inlock_sim::compare::CompareArgs),
    /// The posterior Cramér–Rao bound on x, y, height and heading along a recording's (or a
    /// simulated run's) true trajectory, for full mode's declared model and the twin's noise.
    Bound(inlock_sim::bound::BoundArgs),
    /// The twin's optics: indirect (room) over direct light at angles out to each LED's lobe edge.
    Optics(inlock_sim::optics::report::OpticsArgs),
    /// Search the LED2 tilt and the photodiode leg lengths for a height range and an area,
    /// scored by the one-frame Cramér–Rao bound; prints the optimum beside the paper's default.
    Optimize(cli::optimize::OptimizeArgs),
}

fn main() -> Result<()> {
    match Cli::parse().cmd {
        Cmd::Run(a) => cli::run::run(a),
        Cmd::Calibrate(a) => cli::calibrate::calibrate(a),
        Cmd::Eval(a) => cli::eval::run(a),
        Cmd::CalibrateBoth(a) => cli::calibrate::calibrate_both(a),
        Cmd::PaperTable(a) => cli::paper_table::run(a),
        Cmd::Sweep(a) => cli::sweep::run(a),
        Cmd::Compare(a) => inlock_sim::compare::run_cli(&a),
        Cmd::Bound(a) => inlock_sim::bound::run_cli(&a),
        Cmd::Optics(a) => inlock_sim::optics::report::run_cli(&a),
        Cmd::Optimize(a) => cli::optimize::run(a),
    }
}
