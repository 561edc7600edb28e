//! Small helpers shared by the subcommands: paths, echoing command runner.

use anyhow::{Context, Result, bail};
use std::path::PathBuf;
use std::process::{Command, Output};

/// The workspace root (the parent of `xtask/`).
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// `cargo` as the one that runs us (nested calls use `$CARGO`).
pub fn cargo() -> Command {
    let mut cmd = Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()));
    cmd.current_dir(root());
    cmd
}

/// The firmware workspace's target folder: firmware/target, or `INLOCK_FIRMWARE_TARGET_DIR`
/// (lets several people build on one tree). Every [`firmware_cargo`] command builds there.
pub fn firmware_target_dir() -> PathBuf {
    std::env::var_os("INLOCK_FIRMWARE_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("firmware/target"))
}

/// The firmware workspace's cargo: run from inside `firmware/` so its `.cargo/config.toml` applies,
/// building into [`firmware_target_dir`] (as `CARGO_TARGET_DIR`, which also keeps the host
/// workspace's target dir from leaking into the firmware build).
pub fn firmware_cargo() -> Command {
    let mut cmd = cargo();
    cmd.current_dir(root().join("firmware"));
    cmd.env("CARGO_TARGET_DIR", firmware_target_dir());
    cmd
}

fn describe(cmd: &Command) -> String {
    let mut s = cmd.get_program().to_string_lossy().into_owned();
    for a in cmd.get_args() {
        s.push(' ');
        s.push_str(&a.to_string_lossy());
    }
    s
}

/// Runs `cmd` with inherited output, echoing it first; fails on a non-zero exit.
pub fn run(cmd: &mut Command) -> Result<()> {
    eprintln!("$ {}", describe(cmd));
    let status = cmd
        .status()
        .with_context(|| format!("cannot start `{}`", describe(cmd)))?;
    if !status.success() {
        bail!("`{}` failed ({status})", describe(cmd));
    }
    Ok(())
}

/// Runs `cmd` capturing its output (echoed first); returns the output whatever the exit status.
pub fn capture(cmd: &mut Command) -> Result<Output> {
    eprintln!("$ {}", describe(cmd));
    cmd.output()
        .with_context(|| format!("cannot start `{}`", describe(cmd)))
}

/// True when `program` is found on `PATH`.
pub fn on_path(program: &str) -> bool {
    std::env::var_os("PATH")
        .map(|paths| std::env::split_paths(&paths).any(|p| p.join(program).is_file()))
        .unwrap_or(false)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn firmware_cargo_builds_in_the_firmware_target_dir() {
        let cmd = firmware_cargo();
        let dir = cmd
            .get_envs()
            .find(|(k, _)| *k == "CARGO_TARGET_DIR")
            .and_then(|(_, v)| v)
            .map(PathBuf::from);
        assert_eq!(dir, Some(firmware_target_dir()));
        assert_eq!(
            cmd.get_current_dir(),
            Some(root().join("firmware").as_path())
        );
    }
}
