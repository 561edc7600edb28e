//! The beacon-clock scenario keys (`beacon.slot_phase_s`, `beacon.clock_error_ppm`,
//! `beacon.clock_drift_ppm_per_s`): accepted by every shipped scenario through `--set`, and
//! refused out of range naming the key.

use std::path::PathBuf;

use inlock_sim::scenario::{Scenario, ScenarioError};

mod common;

fn scenarios() -> Vec<PathBuf> {
    let dir = common::repo().join("data/scenarios");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("data/scenarios")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    assert!(v.len() >= 2, "{v:?}");
    v
}

fn sets(phase: &str, ppm: &str, drift: &str) -> Vec<String> {
    vec![
        format!("beacon.slot_phase_s={phase}"),
        format!("beacon.clock_error_ppm={ppm}"),
        format!("beacon.clock_drift_ppm_per_s={drift}"),
    ]
}

#[test]
fn every_scenario_takes_the_keys_and_defaults_them_to_a_synchronised_beacon() {
    for p in scenarios() {
        let plain = Scenario::load(&p, &[]).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        let c = plain.beacon.clock();
        assert_eq!(
            (c.slot_phase_s, c.clock_error_ppm, c.clock_drift_ppm_per_s),
            (0.0, 0.0, 0.0)
        );
        let sc = Scenario::load(&p, &sets("0.0123", "-150", "0.2"))
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        let c = sc.beacon.clock();
        assert_eq!(
            (c.slot_phase_s, c.clock_error_ppm, c.clock_drift_ppm_per_s),
            (0.0123, -150.0, 0.2)
        );
    }
}

#[test]
fn out_of_range_values_are_refused_by_key() {
    // Two LEDs with time multiplexing: LED1, LED2, dark = 45 ms.
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/scenarios/default.toml");
    for (set, key) in [
        (sets("0.045", "0", "0"), "beacon.slot_phase_s"),
        (sets("-0.001", "0", "0"), "beacon.slot_phase_s"),
        (sets("0", "900", "0"), "beacon.clock_error_ppm"),
        (sets("0", "nan", "0"), "beacon.clock_error_ppm"),
        (sets("0", "0", "-50"), "beacon.clock_drift_ppm_per_s"),
    ] {
        match Scenario::load(&p, &set) {
            Err(e @ ScenarioError::Invalid { .. }) => {
                let msg = e.to_string();
                assert!(msg.contains(key) && msg.contains("expected"), "{msg}");
            }
            other => panic!("{set:?}: {other:?}"),
        }
    }
    // Three LEDs: the frame is 60 ms, so 50 ms is a valid phase there.
    let three = p.with_file_name("three-leds.toml");
    Scenario::load(&three, &sets("0.050", "0", "0")).expect("50 ms in a 60 ms frame");
}

#[test]
fn inlock_sim_run_refuses_a_bad_phase_and_takes_a_good_one() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = |phase: &str| {
        common::sim()
            .args(["run", "--scenario"])
            .arg(common::scenario_path("default"))
            .args(["--out", "r.mcap", "--duration", "0.5", "--set"])
            .arg(format!("beacon.slot_phase_s={phase}"))
            .args(["--set", "beacon.clock_error_ppm=120"])
            .current_dir(dir.path())
            .output()
            .expect("run inlock-sim")
    };
    let bad = run("0.2");
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("beacon.slot_phase_s"), "{err}");
    let good = run("0.02");
    assert!(
        good.status.success(),
        "{}",
        String::from_utf8_lossy(&good.stderr)
    );
    assert!(dir.path().join("r.mcap").exists());
}
