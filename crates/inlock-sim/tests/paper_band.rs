//! The digital twin's calibration target: paper mode, calibrated on one simulated run
//! and evaluated on another with a different seed and trajectory, lands within ±30 % of the
//! paper's standard deviations (x 1.1 cm, y 3.2 cm, heading 0.07 rad).
//!
//! Goes through recordings like a user would: `run` → MCAP → `calibrate` from the recording →
//! `run` again with another seed → estimator on the recording's inputs → scores.

use inlock_sim::calibrate::{FitOptions, fit_paper};
use inlock_sim::eval::{self, PAPER};
use inlock_sim::record::{self, RecordOptions};
use inlock_sim::run::simulate;
use inlock_sim::scenario::Scenario;
use inlock_sim::sweep::config_for;

mod common;

#[test]
fn paper_mode_lands_within_30_percent_of_the_paper() {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg0 = inlock_core::config::Config::paper_default();

    // Calibration run: the sweep, seed 1.
    let cal_sc = Scenario::load(&common::scenario_path("calibration"), &[]).expect("scenario");
    assert!(matches!(
        cal_sc.trajectory,
        inlock_sim::scenario::TrajectoryCfg::CalibrationSweep { .. }
    ));
    let cal_cfg = config_for(&cal_sc, &cfg0);
    let cal_rec = dir.path().join("cal.mcap");
    let opts = |cfg| RecordOptions {
        estimator: None,
        config: cfg,
        calibration_toml: String::new(),
        source: "test".into(),
        created_unix_ns: 0,
    };
    record::write_recording(&cal_rec, &cal_sc, &simulate(&cal_sc, 1), &opts(&cal_cfg))
        .expect("write");
    let loaded = record::load(&cal_rec).expect("load");
    let cal = fit_paper(
        &loaded.frames,
        &loaded.reference,
        &cal_cfg.receiver,
        &FitOptions::default(),
        "test",
    )
    .expect("fit");

    // Evaluation run: the figure-eight, seed 2.
    let sc = Scenario::load(&common::scenario_path("default"), &[]).expect("scenario");
    assert!(matches!(
        sc.trajectory,
        inlock_sim::scenario::TrajectoryCfg::FigureEight { .. }
    ));
    let cfg = config_for(&sc, &cfg0);
    let ev_rec = dir.path().join("eval.mcap");
    record::write_recording(&ev_rec, &sc, &simulate(&sc, 2), &opts(&cfg)).expect("write");
    let ev = record::load(&ev_rec).expect("load");
    let est = eval::run_estimator(&cfg, &cal, &ev.inputs);
    let m = eval::metrics(&est, &ev.reference);
    eprintln!("{}", m.table());

    // 60 s at 33 Hz minus the warm-up: nearly every frame must be scored.
    assert!(m.frames > 1800, "only {} estimates scored", m.frames);
    for (name, std, paper) in [
        ("x", m.x.std, PAPER.x_m.1),
        ("y", m.y.std, PAPER.y_m.1),
        ("heading", m.heading.std, PAPER.heading_rad.1),
    ] {
        let ratio = std / paper;
        assert!(
            (0.7..=1.3).contains(&ratio),
            "{name}: std {std:.4} vs paper {paper:.4} (ratio {ratio:.2}) outside ±30 %"
        );
    }
}
