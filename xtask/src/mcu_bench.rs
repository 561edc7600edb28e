//! `cargo xtask mcu-bench`: the estimator on a Cortex-M4 under QEMU, instructions per step.
//! (Owned by the firmware work; see issue 6.)

use anyhow::{Result, bail};
use std::path::PathBuf;

/// Arguments of `cargo xtask mcu-bench`.
#[derive(Debug, clap::Args)]
pub struct McuBenchArgs {
    /// Recording whose inputs are replayed (default: data/recordings/demo.mcap).
    pub recording: Option<PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(_args: &McuBenchArgs) -> Result<()> {
    bail!("the QEMU harness does not exist yet (issue 6)")
}

/// Checks this subcommand contributes to `cargo xtask test`.
pub fn test_steps() -> Vec<crate::test::Step> {
    Vec::new()
}
