//! A sample-level recording end to end through the command line: `inlock-sim run` with
//! `receiver.sample_level=locked` and a beacon off phase and off frequency writes it, and
//! `inlock-sim eval --mode full --calibration FILE` scores it; a scenario with ambient light
//! refuses the sample level by its key.

mod common;
use common::{json, repo, scenario_path, sim, succeeds};

#[test]
fn a_locked_sample_level_recording_is_scored_by_eval_full() {
    let dir = tempfile::tempdir().expect("tempdir");
    let rec = dir.path().join("locked.mcap");
    succeeds(
        sim()
            .args(["run", "--scenario"])
            .arg(scenario_path("default"))
            .arg("--out")
            .arg(&rec)
            .args(["--duration", "6", "--seed", "3"])
            .args(["--set", "receiver.sample_level=locked"])
            .args(["--set", "beacon.slot_phase_s=0.0311"])
            .args(["--set", "beacon.clock_error_ppm=-120"]),
    );
    let eval = succeeds(
        sim()
            .arg("eval")
            .arg(&rec)
            .args(["--mode", "full", "--json", "--calibration"])
            .arg(repo().join("data/calibration/full-sim.toml")),
    );
    let v = json(&eval);
    let frames = v["frames"].as_u64().expect("frames");
    // ~22 locked frames per second over the 6 s after the warm-up.
    assert!(frames > 50, "{v}");
    let rmse = |axis: &str| v[axis]["rmse_m"].as_f64().expect("rmse");
    // Full mode tracks (tens of millimetres at most over so short a run), far from a failure
    // (the 20 cm divergence threshold of `compare`).
    for axis in ["x", "y"] {
        assert!(rmse(axis) < 0.1, "{axis}: {v}");
    }
    assert!(
        v["heading"]["rmse_rad"].as_f64().expect("heading") < 0.1,
        "{v}"
    );
}

#[test]
fn ambient_light_refuses_the_sample_level_by_its_key() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = sim()
        .current_dir(dir.path())
        .args(["run", "--scenario"])
        .arg(scenario_path("realistic"))
        .args(["--out", "never.mcap", "--duration", "0.5"])
        .args(["--set", "receiver.sample_level=synchronised"])
        .output()
        .expect("run inlock-sim");
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("receiver.sample_level"), "{err}");
}
