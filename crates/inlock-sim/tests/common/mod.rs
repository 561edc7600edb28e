//! What the inlock-sim integration tests share: the repository's shipped files, and the
//! `inlock-sim` binary run with its failure shown.

// Each test file is its own crate and uses only some of these.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use inlock_core::calibration::Calibration;
use inlock_sim::scenario::Scenario;

/// The repository root (scenarios, calibrations and configurations are named from it).
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// `data/scenarios/NAME.toml`.
pub fn scenario_path(name: &str) -> PathBuf {
    repo().join(format!("data/scenarios/{name}.toml"))
}

/// The shipped scenario `name` with the `KEY=VALUE` overrides `over`.
pub fn scenario(name: &str, over: &[&str]) -> Scenario {
    let o: Vec<String> = over.iter().map(|s| s.to_string()).collect();
    Scenario::load(&scenario_path(name), &o).unwrap_or_else(|e| panic!("scenario {name}: {e}"))
}

/// `data/calibration/NAME.toml`.
pub fn calibration(name: &str) -> Calibration {
    let p = repo().join(format!("data/calibration/{name}.toml"));
    Calibration::load(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The `inlock-sim` binary of this build, to be given its arguments.
pub fn sim() -> Command {
    Command::new(env!("CARGO_BIN_EXE_inlock-sim"))
}

/// Runs `cmd` and asserts it succeeds, showing its standard error if not.
pub fn succeeds(cmd: &mut Command) -> Output {
    let out = cmd.output().expect("run inlock-sim");
    assert!(
        out.status.success(),
        "{cmd:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// `inlock-sim ARGS` in `dir`, which must succeed: its standard output.
pub fn sim_in(args: &[&str], dir: &Path) -> String {
    let out = succeeds(sim().args(args).current_dir(dir));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A command's standard output as the one JSON value it prints.
pub fn json(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).expect("one JSON value on standard output")
}
