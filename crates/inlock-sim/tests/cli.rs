//! The command line end to end: run a calibration sweep, calibrate from its recording, run an
//! evaluation with that calibration, and score it with `eval --json` (its documented keys).

use std::path::Path;

mod common;
use common::sim_in as sim;

/// `inlock-sim run --scenario data/scenarios/NAME.toml --seed SEED --duration SECS ARGS --out OUT`
/// in `dir`.
fn run(name: &str, seed: &str, secs: &str, args: &[&str], out: &str, dir: &Path) {
    let scenario = common::scenario_path(name).display().to_string();
    let mut a = vec![
        "run",
        "--scenario",
        &scenario,
        "--seed",
        seed,
        "--duration",
        secs,
    ];
    a.extend_from_slice(args);
    a.extend(["--out", out]);
    sim(&a, dir);
}

/// `inlock-sim eval REC --mode MODE --calibration CAL --json` in `dir`: the (x, y) RMSE, m.
fn eval_rmse(rec: &str, mode: &str, calibration: &str, dir: &Path) -> (f64, f64) {
    let json = sim(
        &[
            "eval",
            rec,
            "--mode",
            mode,
            "--calibration",
            calibration,
            "--json",
        ],
        dir,
    );
    let v: serde_json::Value = serde_json::from_str(&json).expect("json");
    let x = v["x"]["rmse_m"].as_f64().expect("x rmse");
    let y = v["y"]["rmse_m"].as_f64().expect("y rmse");
    (x, y)
}

#[test]
fn run_calibrate_eval_round_trip() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = dir.path();
    run("calibration", "3", "90", &[], "cal.mcap", d);
    let text = sim(&["calibrate", "cal.mcap", "--out", "cal/fit.toml"], d);
    assert!(text.contains("PD A") && text.contains("PD C"), "{text}");
    let fit = std::fs::read_to_string(d.join("cal/fit.toml")).expect("calibration written");
    assert!(
        fit.contains("inlock-sim calibrate cal.mcap"),
        "provenance: {fit}"
    );
    let cal =
        inlock_core::calibration::Calibration::from_toml_str(&fit, "fit.toml").expect("loads back");
    assert!(
        cal.geometry
            .is_some_and(|g| (g.height_m - 2.0).abs() < 0.01)
    );
    // The ratio curve's slope dr/dl is about 0.3 for the default beacon (docs/model.md §4 geometry).
    for k in cal.k {
        assert!((0.2..0.4).contains(&k[1]), "k1 = {}", k[1]);
    }

    run(
        "default",
        "4",
        "20",
        &["--calibration", "cal/fit.toml"],
        "eval.mcap",
        d,
    );
    let json = sim(&["eval", "eval.mcap", "--mode", "paper", "--json"], d);
    let v: serde_json::Value = serde_json::from_str(json.trim()).expect("one JSON object");
    for axis in ["x", "y"] {
        for k in ["mean_m", "std_m", "rmse_m", "p95_m", "max_m"] {
            assert!(v[axis][k].is_f64(), "{axis}.{k} missing in {v}");
        }
    }
    for k in ["mean_rad", "std_rad", "rmse_rad", "p95_rad", "max_rad"] {
        assert!(v["heading"][k].is_f64(), "heading.{k} missing in {v}");
    }
    let frames = v["frames"].as_u64().expect("frames");
    assert!(frames > 500, "{frames} frames scored in 20 s at 33 Hz");
    // A short run with a 90 s calibration is noisier than the paper's table; bounds: the
    // paper's claimed class for position (under 10 cm) and twice its 0.1 rad heading claim.
    assert!(v["x"]["rmse_m"].as_f64().unwrap_or(1.0) < 0.10, "{v}");
    assert!(
        v["heading"]["rmse_rad"].as_f64().unwrap_or(1.0) < 0.2,
        "{v}"
    );
    // Re-running the estimator reproduces the simulated device's own estimates.
    let dev: serde_json::Value =
        serde_json::from_str(sim(&["eval", "eval.mcap", "--device", "--json"], d).trim())
            .expect("json");
    assert_eq!(dev["frames"], v["frames"]);
    let (a, b) = (
        dev["x"]["std_m"].as_f64().unwrap_or(0.0),
        v["x"]["std_m"].as_f64().unwrap_or(1.0),
    );
    assert!((a - b).abs() < 1e-9, "device {a} vs re-run {b}");
}

/// `calibrate-both` fits a model table, and `eval --mode paper` / `--mode full` score
/// both modes on the same recording; full mode without a model table is refused by name.
#[test]
fn eval_paper_and_full_on_the_same_recording() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = dir.path();
    let calibration = common::scenario_path("calibration").display().to_string();
    sim(
        &[
            "calibrate-both",
            "--scenario",
            &calibration,
            "--seed",
            "5",
            "--set",
            "duration_s=90",
            "--out",
            "both.toml",
        ],
        d,
    );
    let text = std::fs::read_to_string(d.join("both.toml")).expect("written");
    let cal = inlock_core::calibration::Calibration::from_toml_str(&text, "both.toml")
        .expect("loads back");
    assert!(cal.model.is_some(), "no model table");
    run("default", "6", "30", &[], "eval.mcap", d);
    let score = |mode: &str| {
        let (x, y) = eval_rmse("eval.mcap", mode, "both.toml", d);
        x.hypot(y)
    };
    let (paper, full) = (score("paper"), score("full"));
    // Both track (paper mode's own figures are ~3 cm here); the sweep's ratio is not asserted on
    // one 30 s run, only that full mode is no worse.
    assert!(
        paper < 0.08 && full < 0.08,
        "paper {paper} m, full {full} m"
    );
    assert!(full <= paper, "paper {paper} m, full {full} m");
    // The recording's own calibration has no model table: refused, naming the fix.
    let out = common::sim()
        .args(["eval", "eval.mcap", "--mode", "full"])
        .current_dir(d)
        .output()
        .expect("run");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("model"), "{err}");
}

/// Full mode's physical model fitted from a *recording* (what a lab does with its own
/// calibration run and motion capture), its residuals printed, and full mode tracking with it.
#[test]
fn calibrate_model_from_a_recording() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = dir.path();
    run("calibration", "3", "90", &[], "cal.mcap", d);
    let text = sim(
        &["calibrate", "cal.mcap", "--out", "model.toml", "--model"],
        d,
    );
    assert!(
        text.contains("PD A model") && text.contains("PD C model"),
        "{text}"
    );
    let fit = std::fs::read_to_string(d.join("model.toml")).expect("written");
    let cal = inlock_core::calibration::Calibration::from_toml_str(&fit, "model.toml")
        .expect("loads back");
    let m = cal.model.expect("model table");
    // The twin's amplitude noise is 0.3 % plus 1 mV on amplitudes of 0.1–1 V (≈ 0.3–0.5 % in
    // ln V); a model whose geometry had not converged leaves residuals of several per cent.
    for j in 0..3 {
        for i in 0..2 {
            let r = m.residual_rms_ln[j][i];
            assert!(r > 0.0 && r < 0.01, "PD {j} LED {i}: ln V rms {r}");
        }
    }
    run("default", "6", "30", &[], "eval.mcap", d);
    let (x, y) = eval_rmse("eval.mcap", "full", "model.toml", d);
    // Full mode reaches ~1 cm with a model calibrated this way (README); 3 cm is paper mode's
    // level, so a model that does not fit the beacon fails here.
    assert!(
        x.hypot(y) < 0.03,
        "full mode with the fitted model: {x} m, {y} m"
    );
}
