//! `cargo xtask replay`: a recording through the estimator into the Rerun viewer.
//! (Owned by the viewer work; see issue 7.)

use anyhow::{Result, bail};
use std::path::PathBuf;

/// Arguments of `cargo xtask replay`.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// Recording to replay (default: data/recordings/demo.mcap).
    pub recording: Option<PathBuf>,
    /// Estimator mode.
    #[arg(long, default_value = "paper")]
    pub mode: String,
    /// Save to this .rrd file instead of opening the viewer.
    #[arg(long, value_name = "OUT.rrd")]
    pub save: Option<PathBuf>,
    /// Render headless to this PNG.
    #[arg(long, value_name = "OUT.png")]
    pub screenshot: Option<PathBuf>,
}

pub fn run(_args: &ReplayArgs) -> Result<()> {
    bail!("the viewer does not exist yet (issue 7)")
}

/// Checks this subcommand contributes to `cargo xtask test`.
pub fn test_steps() -> Vec<crate::test::Step> {
    Vec::new()
}
