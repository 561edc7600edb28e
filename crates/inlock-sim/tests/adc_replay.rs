//! The raw-sample channel end to end: `inlock-sim run` at the sample level with
//! `receiver.record_samples` writes the receiver's ADC counts beside its frames; the device's
//! receiver replayed on those counts (`samples::device_receiver::replay`) gives the recorded
//! optical frames bit for bit, and a single changed count changes them. The key is refused where
//! the twin makes no samples.

use std::path::{Path, PathBuf};
use std::process::Command;

use inlock_core::OpticalFrame;
use inlock_host::recording::Recording;
use inlock_sim::samples::device_receiver::replay;
use inlock_sim::scenario::Scenario;
use inlock_wire::DeviceMsg;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

const SETS: [&str; 4] = [
    "receiver.sample_level=locked",
    "receiver.record_samples=true",
    "beacon.slot_phase_s=0.0173",
    "beacon.clock_error_ppm=90",
];

fn record(out: &Path, duration_s: &str) -> std::process::Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_inlock-sim"));
    c.args(["run", "--scenario"])
        .arg(repo().join("data/scenarios/default.toml"))
        .arg("--out")
        .arg(out)
        .args(["--duration", duration_s, "--seed", "5"]);
    for s in SETS {
        c.args(["--set", s]);
    }
    c.output().expect("run inlock-sim")
}

fn recorded_frames(rec: &Recording) -> Vec<(OpticalFrame, [u64; 3])> {
    rec.frames
        .iter()
        .filter_map(|f| match &f.frame.msg {
            DeviceMsg::Optical(m) => Some(((*m).into(), m.slot_end_us)),
            _ => None,
        })
        .collect()
}

#[test]
fn the_device_receiver_replayed_on_the_recorded_samples_gives_the_recorded_frames() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("samples.mcap");
    let run = record(&path, "4");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let rec = Recording::open(&path).expect("recording reads back");
    // Every sample of the 4 s at 4 kHz, nine channels each, one block per 15 ms slot.
    let samples: usize = rec.adc_samples.iter().map(|b| b.samples()).sum();
    assert_eq!(samples, 16_000);
    assert!(rec.adc_samples.iter().all(|b| b.channels == 9));
    assert!(
        rec.adc_samples
            .windows(2)
            .all(|w| w[1].t0_us == w[0].t_us(w[0].samples()))
    );

    let overrides: Vec<String> = SETS.iter().map(|s| s.to_string()).collect();
    let sc =
        Scenario::load(&repo().join("data/scenarios/default.toml"), &overrides).expect("scenario");
    let seq = sc.beacon.sequence(sc.optics.multiplexing);
    let want = recorded_frames(&rec);
    assert!(want.len() > 60, "{} frames", want.len());
    let got = replay(&rec.adc_samples, seq).expect("replay");
    assert_eq!(got.len(), want.len());
    for (k, (g, w)) in got.iter().zip(&want).enumerate() {
        // The wire carries the amplitudes as f32 and the stamps as integers: exact equality.
        assert_eq!(g, w, "frame {k}");
    }

    // One count changed by a tenth of the range in the middle of the run: the replay no longer
    // reproduces the recording (so the equality above is not vacuous).
    let mut bent = rec.adc_samples.clone();
    let mid = bent.len() / 2;
    for c in bent[mid].counts.iter_mut().take(9 * 30) {
        *c = c.saturating_add(400).min(4095);
    }
    let changed = replay(&bent, seq).expect("replay");
    assert!(
        changed.iter().zip(&want).any(|(g, w)| g != w),
        "a changed sample block left every frame as recorded"
    );
}

#[test]
fn record_samples_is_refused_without_the_sample_level() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = Command::new(env!("CARGO_BIN_EXE_inlock-sim"))
        .args(["run", "--scenario"])
        .arg(repo().join("data/scenarios/default.toml"))
        .arg("--out")
        .arg(dir.path().join("never.mcap"))
        .args(["--duration", "0.5", "--set", "receiver.record_samples=true"])
        .output()
        .expect("run inlock-sim");
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("receiver.record_samples"), "{err}");
}
