//! The `inlock` command from the outside: help, export columns, estimate's bit-identity report,
//! attitude accuracy on real IMU data, and errors that name the file.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use inlock_core::{Calibration, Config, Estimator, Input};
use inlock_host::recording::{GroundTruth, Recording, RecordingMeta, RecordingWriter};
use inlock_test_device::frames::device_stream;
use inlock_wire::{DeviceMsg, EstimateMsg, Frame, MAX_FRAME_LEN, encode};

fn inlock(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_inlock"))
        .args(args)
        .output()
        .expect("run inlock")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn every_subcommand_has_help() {
    for (cmd, must) in [
        ("ports", "serial ports"),
        ("record", "--port"),
        ("info", "--full"),
        ("export", "--csv"),
        ("estimate", "--calibration"),
        ("attitude", "--heading-noise"),
    ] {
        let o = inlock(&[cmd, "--help"]);
        assert!(o.status.success(), "{cmd} --help: {}", text(&o));
        assert!(
            text(&o).contains(must),
            "{cmd} --help lacks {must}: {}",
            text(&o)
        );
    }
    assert!(inlock(&["--help"]).status.success());
}

fn encode_frame(f: &Frame<DeviceMsg>) -> Vec<u8> {
    let mut b = [0u8; MAX_FRAME_LEN];
    encode(f, &mut b).unwrap().to_vec()
}

/// A recording whose device estimates come from running the estimator, as the firmware does.
fn recording_with_estimates(path: &Path, tamper: Option<usize>) -> usize {
    let cfg = Config::paper_default();
    let cal_text = std::fs::read_to_string(repo().join("data/calibration/paper-sim.toml")).unwrap();
    let cal = Calibration::from_toml_str(&cal_text, "paper-sim.toml").unwrap();
    let meta = RecordingMeta {
        source: "test:estimate".into(),
        config_toml: cfg.to_toml_string().unwrap(),
        calibration_toml: cal_text,
        scenario_toml: None,
    };
    let mut est = Estimator::try_new(&cfg, &cal).expect("estimator for the configured mode");
    let mut w = RecordingWriter::create(path, &meta).unwrap();
    let mut seq = 0u32;
    let mut n_est = 0;
    let mut put = |w: &mut RecordingWriter, msg: DeviceMsg| {
        let raw = encode_frame(&Frame { seq, msg });
        w.write_raw(u64::from(seq) * 1000, &raw).unwrap();
        seq += 1;
    };
    for f in device_stream(1200) {
        let input = match f.msg {
            DeviceMsg::Imu(m) => Input::Imu(m.into()),
            DeviceMsg::Optical(m) => Input::Optical(m.into()),
            _ => continue,
        };
        put(&mut w, f.msg.clone());
        if let Some(e) = est.push(&input) {
            let mut m = EstimateMsg::from(e);
            if tamper == Some(n_est) {
                m.position_m[0] = f32::from_bits(m.position_m[0].to_bits() ^ 1);
            }
            put(&mut w, DeviceMsg::Estimate(m));
            n_est += 1;
        }
    }
    w.finish().unwrap();
    n_est
}

#[test]
fn estimate_reports_bit_identity_and_differences() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("dev.mcap");
    let n = recording_with_estimates(&rec, None);
    assert!(n > 100);
    let out = dir.path().join("host.mcap");
    let o = inlock(&[
        "estimate",
        rec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--strict",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains(&format!("{n} bit-identical, 0 differ")),
        "{}",
        text(&o)
    );
    let r = Recording::open(&out).unwrap();
    assert_eq!(r.replay_estimates.len(), n);
    assert_eq!(
        r.frames().len(),
        Recording::open(&rec).unwrap().frames().len()
    );

    // One bit of one device estimate changed: found, named, and --strict fails.
    let bad = dir.path().join("tampered.mcap");
    recording_with_estimates(&bad, Some(17));
    let o = inlock(&[
        "estimate",
        bad.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--strict",
    ]);
    assert!(!o.status.success());
    let t = text(&o);
    assert!(
        t.contains(&format!("{} bit-identical, 1 differ", n - 1)) && t.contains("estimate #17"),
        "{t}"
    );
}

#[test]
fn export_writes_the_documented_columns() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("e.mcap");
    let frames = device_stream(400);
    let mut w = RecordingWriter::create(&path, &RecordingMeta::default()).unwrap();
    for (i, f) in frames.iter().enumerate() {
        w.write_raw(i as u64, &encode_frame(f)).unwrap();
    }
    // Truth every 10 ms from 1.0 s to 3.0 s: yaw 0.5 rad, roll 0.1 rad, x = t.
    let (roll, yaw) = (0.1f64, 0.5f64);
    let q = [
        (roll / 2.0).cos() * (yaw / 2.0).cos(),
        (roll / 2.0).sin() * (yaw / 2.0).cos(),
        (roll / 2.0).sin() * (yaw / 2.0).sin(),
        (roll / 2.0).cos() * (yaw / 2.0).sin(),
    ];
    for k in 0..=200u64 {
        let t_us = 1_000_000 + k * 10_000;
        w.write_ground_truth(&GroundTruth {
            t_us,
            position_m: [t_us as f64 / 1e6, 0.9, -2.0],
            q_wxyz: q,
        })
        .unwrap();
    }
    w.finish().unwrap();
    let csv_path = dir.path().join("e.csv");
    let o = inlock(&[
        "export",
        path.to_str().unwrap(),
        "--csv",
        csv_path.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let mut rd = csv::Reader::from_path(&csv_path).unwrap();
    let header: Vec<String> = rd.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(
        header.join(","),
        "t_s,true_x_m,true_y_m,true_z_m,true_roll_rad,true_pitch_rad,true_yaw_rad,v_a1,v_a2,v_b1,v_b2,v_c1,v_c2,est_x_m,est_y_m,est_yaw_rad"
    );
    let opticals: Vec<_> = frames
        .iter()
        .filter_map(|f| match &f.msg {
            DeviceMsg::Optical(o) => Some(*o),
            _ => None,
        })
        .collect();
    let rows: Vec<csv::StringRecord> = rd.records().map(|r| r.unwrap()).collect();
    assert_eq!(rows.len(), opticals.len());
    let mut with_truth = 0;
    for (r, o) in rows.iter().zip(&opticals) {
        let t = o.t_us as f64 / 1e6;
        assert_eq!(r[0].parse::<f64>().unwrap(), (t * 1e6).round() / 1e6);
        // Amplitudes exactly as sent (f32 printed shortest-roundtrip).
        for (col, idx) in [(7, 0), (8, 1), (9, 3), (10, 4), (11, 6), (12, 7)] {
            assert_eq!(r[col].parse::<f32>().unwrap(), o.amplitude_v[idx]);
        }
        if (1.0..=3.0).contains(&t) {
            with_truth += 1;
            // Linear interpolation of x = t is exact up to round-off (1e-9 m).
            assert!((r[1].parse::<f64>().unwrap() - t).abs() < 1e-9);
            assert!(
                (r[4].parse::<f64>().unwrap() - roll).abs() < 1e-9,
                "roll {}",
                &r[4]
            );
            assert!(r[5].parse::<f64>().unwrap().abs() < 1e-9, "pitch {}", &r[5]);
            assert!(
                (r[6].parse::<f64>().unwrap() - yaw).abs() < 1e-9,
                "yaw {}",
                &r[6]
            );
        } else {
            assert!(
                r[1].is_empty() && r[6].is_empty(),
                "no truth outside 1..3 s"
            );
        }
        assert!(
            !r[13].is_empty(),
            "every optical frame of the stream has an estimate"
        );
    }
    assert!(with_truth > 50);
}

/// A BROAD trial as shipped (gzip CSV, data/broad/README.md).
fn broad(name: &str) -> PathBuf {
    repo().join("data/broad").join(name)
}

fn gz_csv(path: &Path) -> csv::Reader<Box<dyn std::io::Read>> {
    let input =
        inlock_host::attitude::open_csv(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    csv::Reader::from_reader(input)
}

/// RMSE (deg) of inclination and heading over scored rows, as the BROAD README defines them.
fn broad_errors(reference: &Path, estimate: &Path) -> (f64, f64) {
    let mut r = gz_csv(reference);
    let h = r.headers().unwrap().clone();
    let col = |n: &str| h.iter().position(|c| c == n).unwrap();
    let (qw, qx, qy, qz, mv) = (
        col("ref_qw"),
        col("ref_qx"),
        col("ref_qy"),
        col("ref_qz"),
        col("movement"),
    );
    let mut e = csv::Reader::from_path(estimate).unwrap();
    let (mut inc, mut head, mut n) = (0.0, 0.0, 0usize);
    for (a, b) in r.records().zip(e.records()) {
        let (a, b) = (a.unwrap(), b.unwrap());
        let q: Vec<f64> = [qw, qx, qy, qz]
            .iter()
            .map(|&i| a[i].parse::<f64>().unwrap())
            .collect();
        if &a[mv] != "1" || q.iter().any(|v| v.is_nan()) {
            continue;
        }
        let p: Vec<f64> = (1..5).map(|i| b[i].parse::<f64>().unwrap()).collect();
        // e = q_est ⊗ conj(q_ref)
        let (w1, x1, y1, z1) = (p[0], p[1], p[2], p[3]);
        let (w2, x2, y2, z2) = (q[0], -q[1], -q[2], -q[3]);
        let w = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2;
        let z = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2;
        let x = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2;
        let y = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2;
        let nrm = (w * w + x * x + y * y + z * z).sqrt();
        let (w, z) = (w / nrm, z / nrm);
        inc += (2.0 * (w * w + z * z).sqrt().min(1.0).acos()).powi(2);
        head += (2.0 * (z / w).abs().atan()).powi(2);
        n += 1;
    }
    assert!(n > 10_000, "scored rows: {n}");
    (
        (inc / n as f64).sqrt().to_degrees(),
        (head / n as f64).sqrt().to_degrees(),
    )
}

#[test]
fn attitude_default_meets_the_broad_goals_on_every_shipped_trial() {
    // The command a new user runs (crates/inlock-host/README.md), on each shipped BROAD trial:
    //   inlock attitude --imu data/broad/T.csv.gz --out q.csv --heading-noise 0.07
    // with the library's default time constants. Goals: inclination RMSE <= 2.5 deg on average
    // and <= 4 deg on every trial, heading RMSE <= 2 deg with the emulated optical heading (the
    // paper's 0.07 rad heading noise at 33 Hz). Without the heading feed the heading has no
    // absolute reference, so it must be clearly worse, and the inclination the same (the feed
    // only turns about world z).
    let trials = [
        "02_undisturbed_slow_rotation_B",
        "07_undisturbed_fast_rotation_B",
        "10_undisturbed_slow_translation_A",
        "24_disturbed_tapping_A",
    ];
    let dir = tempfile::tempdir().unwrap();
    let mut mean_inclination = 0.0;
    for name in trials {
        let imu = broad(&format!("{name}.csv.gz"));
        assert!(
            imu.exists(),
            "the BROAD trial is missing: {}",
            imu.display()
        );
        let with = dir.path().join(format!("{name}-with.csv"));
        let without = dir.path().join(format!("{name}-without.csv"));
        let o = inlock(&[
            "attitude",
            "--imu",
            imu.to_str().unwrap(),
            "--out",
            with.to_str().unwrap(),
            "--heading-noise",
            "0.07",
        ]);
        assert!(o.status.success(), "{}", text(&o));
        let o = inlock(&[
            "attitude",
            "--imu",
            imu.to_str().unwrap(),
            "--out",
            without.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", text(&o));
        let mut rd = csv::Reader::from_path(&with).unwrap();
        assert_eq!(
            rd.headers().unwrap().iter().collect::<Vec<_>>(),
            ["t_s", "qw", "qx", "qy", "qz"]
        );
        let (inc_w, head_w) = broad_errors(&imu, &with);
        let (inc_o, head_o) = broad_errors(&imu, &without);
        println!(
            "{name}: inclination {inc_w:.2} deg, heading {head_w:.2} deg (without the feed {head_o:.2} deg)"
        );
        mean_inclination += inc_w / trials.len() as f64;
        assert!(inc_w <= 4.0, "{name}: inclination {inc_w:.2} deg > 4 deg");
        assert!(head_w <= 2.0, "{name}: heading {head_w:.2} deg > 2 deg");
        assert!(
            head_o > 2.0 * head_w,
            "{name}: heading without the feed {head_o:.2} deg vs with {head_w:.2} deg"
        );
        // Same inclination with and without the yaw-only feed, up to what a rotation about
        // world z changes in the f32 arithmetic.
        assert!(
            (inc_w - inc_o).abs() < 0.05,
            "{name}: inclination {inc_w:.3} vs {inc_o:.3} deg"
        );
    }
    assert!(
        mean_inclination <= 2.5,
        "mean inclination {mean_inclination:.2} deg > 2.5 deg"
    );
}

#[test]
fn bad_inputs_fail_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, "definitely not mcap").unwrap();
    for args in [
        vec!["info", junk.to_str().unwrap()],
        vec!["export", junk.to_str().unwrap(), "--csv", "/dev/null"],
        vec!["estimate", junk.to_str().unwrap(), "--out", "/dev/null"],
    ] {
        let o = inlock(&args);
        assert!(!o.status.success());
        let t = text(&o);
        assert!(
            t.contains("junk.mcap") && t.contains("not an MCAP file"),
            "{args:?}: {t}"
        );
    }
    let csv_path = dir.path().join("imu.csv");
    std::fs::write(&csv_path, "t_s,gyr_x_rad_s\n0,0\n").unwrap();
    let o = inlock(&[
        "attitude",
        "--imu",
        csv_path.to_str().unwrap(),
        "--out",
        "/dev/null",
    ]);
    assert!(!o.status.success());
    let t = text(&o);
    assert!(t.contains("imu.csv") && t.contains("gyr_y_rad_s"), "{t}");
    let o = inlock(&[
        "record",
        "--port",
        "/nonexistent/ttyX",
        "--out",
        dir.path().join("x.mcap").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(text(&o).contains("/nonexistent/ttyX"), "{}", text(&o));
    assert!(
        !dir.path().join("x.mcap").exists(),
        "no empty recording for a wrong port"
    );
}

#[test]
fn info_reads_a_cut_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cut.mcap");
    let mut w = RecordingWriter::create(&path, &RecordingMeta::default()).unwrap();
    for (i, f) in device_stream(300).iter().enumerate() {
        w.write_raw(i as u64, &encode_frame(f)).unwrap();
    }
    w.finish().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let o = inlock(&["info", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(t.contains("TRUNCATED at byte"), "{t}");
    let n = Recording::open(&path).unwrap().frames().len();
    assert!(n > 100 && n < 300);
    assert!(t.contains(&format!("frames     {n} verified")), "{t}");
}
