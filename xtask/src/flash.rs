//! `cargo xtask flash`: release build, ELF → Intel HEX, image checks, teensy_loader_cli.
//! (Owned by the firmware work; see issue 6.)

use anyhow::{Result, bail};
use std::path::PathBuf;

/// Arguments of `cargo xtask flash`.
#[derive(Debug, clap::Args)]
pub struct FlashArgs {
    /// Write the checked hex file here and stop (no board needed).
    #[arg(long, value_name = "PATH")]
    pub hex_only: Option<PathBuf>,
}

pub fn run(_args: &FlashArgs) -> Result<()> {
    bail!("the firmware does not exist yet (issue 6)")
}

/// Checks this subcommand contributes to `cargo xtask test`.
pub fn test_steps() -> Vec<crate::test::Step> {
    Vec::new()
}
