//! The `inlock-viz` binary end to end: replay to an .rrd, the live path fed from a recording's
//! raw bytes, and (with the provisioned viewer) `rerun rrd verify`.

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_inlock-viz"))
}

fn demo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/recordings/demo.mcap")
}

fn run_ok(cmd: &mut Command) -> String {
    let out = cmd.output().expect("inlock-viz starts");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{cmd:?} failed:\n{stderr}");
    stderr
}

fn rrd_verify(rrd: &Path) {
    let Some(rerun) = std::env::var_os("INLOCK_RERUN") else {
        panic!("INLOCK_RERUN is not set (cargo xtask test provides it)");
    };
    let out = Command::new(rerun)
        .args(["rrd", "verify"])
        .arg(rrd)
        .output()
        .expect("rerun starts");
    assert!(
        out.status.success(),
        "rerun rrd verify {}: {}",
        rrd.display(),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn replay_demo_saves_an_rrd() {
    let dir = tempfile::tempdir().unwrap();
    let rrd = dir.path().join("demo.rrd");
    let log = run_ok(bin().arg("replay").arg(demo()).arg("--save").arg(&rrd));
    let size = std::fs::metadata(&rrd).expect("the .rrd exists").len();
    // The demo's scene, series and rays: far more than the few kB of an empty recording.
    assert!(size > 100_000, "{} bytes\n{log}", size);
    assert!(log.contains("frames"), "{log}");
}

#[test]
fn synthetic_replay_without_a_recording() {
    let dir = tempfile::tempdir().unwrap();
    let rrd = dir.path().join("syn.rrd");
    run_ok(
        bin()
            .args(["replay", "--synthetic-s", "5", "--save"])
            .arg(&rrd),
    );
    assert!(std::fs::metadata(&rrd).unwrap().len() > 10_000);
}

#[test]
fn replay_errors_name_the_file() {
    let out = bin()
        .args(["replay", "/nonexistent/x.mcap", "--save", "/tmp/never.rrd"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/x.mcap"), "{err}");

    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, b"not an mcap file at all").unwrap();
    let out = bin()
        .arg("replay")
        .arg(&bad)
        .arg("--save")
        .arg(dir.path().join("o.rrd"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("bad.mcap"));

    let out = bin()
        .arg("replay")
        .arg(demo())
        .args(["--mode", "banana", "--save"])
        .arg(dir.path().join("o.rrd"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("banana"));
}

#[test]
fn live_path_records_and_streams_the_demo_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("live.mcap");
    let rrd = dir.path().join("live.rrd");
    let log = run_ok(
        bin()
            .arg("live")
            .arg("--from-recording")
            .arg(demo())
            .arg("--record")
            .arg(&mcap)
            .arg("--save")
            .arg(&rrd),
    );
    let original = inlock_host::Recording::open(demo()).unwrap();
    let copy = inlock_host::Recording::open(&mcap).unwrap();
    // Every verified frame of the demo went through the tee into the new recording.
    assert_eq!(copy.frames().len(), original.frames().len(), "{log}");
    let n_est = original.estimates().len();
    assert!(n_est > 0);
    assert!(
        log.contains(&format!("{n_est} estimates streamed")),
        "expected {n_est} estimates streamed:\n{log}"
    );
    assert!(std::fs::metadata(&rrd).unwrap().len() > 50_000);
}

#[test]
fn full_mode_replay_falls_back_to_a_model_calibration() {
    // The demo's calibration is paper mode's only: full mode refuses it, and takes the model
    // fallback when one is given, saying so.
    let dir = tempfile::tempdir().unwrap();
    let out = bin()
        .arg("replay")
        .arg(demo())
        .args(["--mode", "full", "--save"])
        .arg(dir.path().join("no.rrd"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("model calibration"), "{err}");
    let full_cal =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/calibration/full-sim.toml");
    let log = run_ok(
        bin()
            .arg("replay")
            .arg(demo())
            .args(["--mode", "full", "--model-fallback"])
            .arg(&full_cal)
            .arg("--save")
            .arg(dir.path().join("full.rrd")),
    );
    assert!(
        log.contains("has no `model` table") && log.contains("full-sim.toml"),
        "{log}"
    );
    // An explicit calibration wins: no fallback note.
    let log = run_ok(
        bin()
            .arg("replay")
            .arg(demo())
            .args(["--mode", "full", "--calibration"])
            .arg(&full_cal)
            .arg("--model-fallback")
            .arg(&full_cal)
            .arg("--save")
            .arg(dir.path().join("full2.rrd")),
    );
    assert!(!log.contains("has no `model` table"), "{log}");
}

#[test]
fn live_with_calibration_mirrors_the_estimator_and_reports_its_updates() {
    // The demo's device estimates come from paper mode with the shipped simulator calibration:
    // the host mirror, fed the same stream, reports an update for every estimate of a frame
    // that updated the filter (all but the first few, before the filter exists).
    let dir = tempfile::tempdir().unwrap();
    let log = run_ok(
        bin()
            .arg("live")
            .arg("--from-recording")
            .arg(demo())
            .arg("--calibration")
            .arg(
                PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                    .join("../../data/calibration/paper-sim.toml"),
            )
            .arg("--record")
            .arg(dir.path().join("live.mcap"))
            .arg("--save")
            .arg(dir.path().join("live.rrd")),
    );
    let n_est = inlock_host::Recording::open(demo())
        .unwrap()
        .estimates()
        .len();
    let reported = log
        .split("estimates streamed (")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|n| n.parse::<usize>().ok())
        .unwrap_or_else(|| panic!("no mirror count in:\n{log}"));
    assert!(
        reported + 5 >= n_est && reported <= n_est,
        "{reported} of {n_est} estimates with a report:\n{log}"
    );
}

#[test]
#[ignore = "needs INLOCK_RERUN (cargo xtask test provides it)"]
fn rerun_verifies_replay_and_live_rrds() {
    let dir = tempfile::tempdir().unwrap();
    let rrd = dir.path().join("demo.rrd");
    run_ok(bin().arg("replay").arg(demo()).arg("--save").arg(&rrd));
    rrd_verify(&rrd);
    let live = dir.path().join("live.rrd");
    run_ok(
        bin()
            .arg("live")
            .arg("--from-recording")
            .arg(demo())
            .arg("--record")
            .arg(dir.path().join("l.mcap"))
            .arg("--save")
            .arg(&live),
    );
    rrd_verify(&live);
}
