//! The same scenario and seed give byte-identical recordings; another seed does not.

use std::path::Path;

use inlock_sim::record::{RecordOptions, write_recording};
use inlock_sim::run::simulate;
use inlock_sim::scenario::Scenario;

mod common;

fn record(sc: &Scenario, seed: u64, path: &Path) -> Vec<u8> {
    let cfg = inlock_sim::sweep::config_for(sc, &inlock_core::config::Config::paper_default());
    let cal = common::calibration("paper-sim");
    write_recording(
        path,
        sc,
        &simulate(sc, seed),
        &RecordOptions {
            estimator: Some((&cfg, &cal)),
            config: &cfg,
            calibration_toml: cal.to_toml_string().expect("calibration TOML"),
            source: format!("test seed {seed}"),
            created_unix_ns: sc.link.host_epoch_ns,
        },
    )
    .expect("write");
    std::fs::read(path).expect("read")
}

#[test]
fn same_scenario_and_seed_give_the_same_bytes() {
    let sc = Scenario::load(&common::scenario_path("default"), &["duration_s=8".into()])
        .expect("scenario");
    let dir = tempfile::tempdir().expect("tempdir");
    let a = record(&sc, 42, &dir.path().join("a.mcap"));
    let b = record(&sc, 42, &dir.path().join("b.mcap"));
    assert!(a.len() > 100_000, "recording too small: {} bytes", a.len());
    assert!(
        a == b,
        "two runs with seed 42 differ ({} vs {} bytes)",
        a.len(),
        b.len()
    );
    // The in-memory events are equal too, and a different seed changes them.
    assert_eq!(simulate(&sc, 42).events, simulate(&sc, 42).events);
    assert_ne!(simulate(&sc, 42).events, simulate(&sc, 43).events);
}
