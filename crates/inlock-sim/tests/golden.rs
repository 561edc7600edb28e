//! "Same bits": both estimator modes over a set of short deterministic recordings, every
//! estimate hashed and compared with the committed values in `tests/golden.toml`.
//!
//! The recordings are the demo (`data/recordings/demo.mcap` as shipped) and runs the twin
//! generates here with fixed seeds: occlusions, a beacon lost long enough for full mode to fall
//! back to its multi-start acquisition and found again, three LEDs, and frequency division. Each
//! is written to MCAP and read back, then re-estimated the way `inlock-sim eval` does it
//! (`record::load`, the configuration and calibration, `eval::try_run_estimator`): paper mode
//! with the recording's calibration, full mode with `data/calibration/full-sim.toml` (three LEDs:
//! `three-leds-sim.toml`) and the LED slot times the recording's frames report.
//!
//! The hash is 64-bit FNV-1a over, per estimate in order, the little-endian bytes of `t_us`
//! (u64), then the f32 bit patterns of `position_m`, `velocity_body_m_s`, `q_wxyz`,
//! `position_cov_m2` and `yaw_var_rad2`, then `health` (u32). Any changed bit of any estimate
//! changes it.
//!
//! Bless (rewrite `golden.toml` from this build):
//!
//!     INLOCK_BLESS=1 cargo test -p inlock-sim --test golden
//!
//! The rule: work that changes estimates on purpose re-blesses in the same commit and says in
//! the commit message why the estimates changed. Work that should not change them must pass
//! this test unchanged.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use inlock_core::calibration::Calibration;
use inlock_core::config::{Config, Mode};
use inlock_core::{Estimate, Health};
use inlock_sim::record::{self, RecordOptions, write_recording};
use inlock_sim::run::simulate;
use inlock_sim::scenario::Scenario;

mod common;
use common::repo;

fn golden_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden.toml")
}

/// 64-bit FNV-1a (offset basis 0xcbf29ce484222325, prime 0x100000001b3).
struct Fnv1a(u64);

impl Fnv1a {
    fn new() -> Self {
        Fnv1a(0xcbf2_9ce4_8422_2325)
    }
    fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 ^= u64::from(x);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn f32s(&mut self, v: &[f32]) {
        for x in v {
            self.bytes(&x.to_bits().to_le_bytes());
        }
    }
}

/// The hash of a run's estimates (the order of the module documentation).
fn hash(estimates: &[Estimate]) -> u64 {
    let mut h = Fnv1a::new();
    for e in estimates {
        // Destructured so that a new field cannot be left out of the hash unnoticed.
        let Estimate {
            t_us,
            position_m,
            velocity_body_m_s,
            q_wxyz,
            position_cov_m2,
            yaw_var_rad2,
            yaw_xy_cov_m_rad,
            tilt_var_rad2,
            health,
        } = e;
        h.bytes(&t_us.to_le_bytes());
        h.f32s(position_m);
        h.f32s(velocity_body_m_s);
        h.f32s(q_wxyz);
        h.f32s(position_cov_m2);
        h.f32s(&[*yaw_var_rad2]);
        h.f32s(yaw_xy_cov_m_rad);
        h.f32s(&[*tilt_var_rad2]);
        h.bytes(&health.0.to_le_bytes());
    }
    h.0
}

/// One recording of the set.
struct Case {
    name: &'static str,
    /// Shipped recording, or a scenario (file, overrides, seed) the twin records here.
    source: Source,
    /// Full mode's calibration (with the `model` table).
    full_calibration: &'static str,
}

enum Source {
    File(&'static str),
    Twin {
        scenario: &'static str,
        set: &'static [&'static str],
        seed: u64,
    },
}

const CASES: [Case; 5] = [
    Case {
        name: "demo",
        source: Source::File("data/recordings/demo.mcap"),
        full_calibration: "data/calibration/full-sim.toml",
    },
    Case {
        name: "occlusion",
        source: Source::Twin {
            scenario: "data/scenarios/default.toml",
            // A photodiode shadowed for 0.3 s about twice a second.
            set: &["duration_s=6", "optics.occlusion.rate_per_s=2.0"],
            seed: 11,
        },
        full_calibration: "data/calibration/full-sim.toml",
    },
    Case {
        name: "lost_and_found",
        source: Source::Twin {
            scenario: "data/scenarios/default.toml",
            // Long, complete shadows: with this seed every photodiode is dark at once for longer
            // than full mode's `lost_timeout_s`, and the beacon is seen again later (the test
            // checks that full mode did lose it and re-acquire).
            set: &[
                "duration_s=10",
                "optics.occlusion.rate_per_s=1.0",
                "optics.occlusion.duration_s=1.5",
                "optics.occlusion.attenuation=0.0",
            ],
            seed: 2,
        },
        full_calibration: "data/calibration/full-sim.toml",
    },
    Case {
        name: "three_leds",
        source: Source::Twin {
            scenario: "data/scenarios/three-leds.toml",
            set: &["duration_s=6"],
            seed: 3,
        },
        full_calibration: "data/calibration/three-leds-sim.toml",
    },
    Case {
        name: "frequency_division",
        source: Source::Twin {
            scenario: "data/scenarios/default.toml",
            set: &["duration_s=5", "optics.multiplexing=false"],
            seed: 4,
        },
        full_calibration: "data/calibration/full-sim.toml",
    },
];

fn load_calibration(rel: &str) -> Calibration {
    Calibration::load(repo().join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

/// The recording of a case: the shipped file, or the twin's run written to `dir`.
fn recording(case: &Case, dir: &Path) -> PathBuf {
    match &case.source {
        Source::File(rel) => repo().join(rel),
        Source::Twin {
            scenario,
            set,
            seed,
        } => {
            let set: Vec<String> = set.iter().map(|s| s.to_string()).collect();
            let sc = Scenario::load(&repo().join(scenario), &set)
                .unwrap_or_else(|e| panic!("{scenario}: {e}"));
            let cfg = inlock_sim::sweep::config_for(&sc, &Config::paper_default());
            let cal_text = std::fs::read_to_string(repo().join(case.full_calibration))
                .expect("calibration file");
            let path = dir.join(format!("{}.mcap", case.name));
            write_recording(
                &path,
                &sc,
                &simulate(&sc, *seed),
                &RecordOptions {
                    estimator: None,
                    config: &cfg,
                    calibration_toml: cal_text,
                    source: format!("golden test {} seed {seed}", case.name),
                    created_unix_ns: sc.link.host_epoch_ns,
                },
            )
            .unwrap_or_else(|e| panic!("{}: {e:#}", case.name));
            path
        }
    }
}

/// Re-estimates a recording in `mode` as `inlock-sim eval --mode` does.
fn estimates(rec: &record::Loaded, mode: Mode, full_cal: &Calibration) -> Vec<Estimate> {
    let mut cfg = Config::from_toml_str(&rec.meta.config_toml, "config metadata")
        .expect("configuration metadata");
    cfg.mode = mode;
    let cal = match mode {
        Mode::Paper => Calibration::from_toml_str(&rec.meta.calibration_toml, "calibration")
            .expect("calibration metadata"),
        Mode::Full => {
            if let (Some(f), Some(ends)) = (rec.frames.first(), rec.slot_ends_us.first()) {
                cfg.full.led_time_offset_s = inlock_sim::compare::led_time_offsets(&f.frame, *ends);
            }
            full_cal.clone()
        }
    };
    inlock_sim::eval::try_run_estimator(&cfg, &cal, &rec.inputs).expect("estimator")
}

/// True when the run has an initialised estimate, then an uninitialised one (lost), then an
/// initialised one again (re-acquired).
fn lost_and_reacquired(est: &[Estimate]) -> bool {
    let init: Vec<bool> = est
        .iter()
        .map(|e| e.health.contains(Health::INITIALISED))
        .collect();
    let first = init.iter().position(|&i| i);
    first.is_some_and(|k| {
        init[k..]
            .iter()
            .position(|&i| !i)
            .is_some_and(|l| init[k + l..].iter().any(|&i| i))
    })
}

#[derive(Debug, Clone, PartialEq)]
struct Entry {
    estimates: usize,
    fnv1a64: String,
}

fn read_golden() -> BTreeMap<String, Entry> {
    let path = golden_path();
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "{}: {e} (create it with INLOCK_BLESS=1 cargo test -p inlock-sim --test golden)",
            path.display()
        )
    });
    let table: toml::Table = text
        .parse()
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut out = BTreeMap::new();
    for (case, modes) in &table {
        let modes = modes.as_table().expect("a table per recording");
        for (mode, v) in modes {
            let v = v.as_table().expect("a table per mode");
            out.insert(
                format!("{case}.{mode}"),
                Entry {
                    estimates: v["estimates"].as_integer().expect("estimates") as usize,
                    fnv1a64: v["fnv1a64"].as_str().expect("fnv1a64").to_string(),
                },
            );
        }
    }
    out
}

fn write_golden(got: &BTreeMap<String, Entry>) {
    let mut s = String::from(
        "# Hashes of every estimate of both modes over the golden recordings (tests/golden.rs).\n\
         # Rewritten by: INLOCK_BLESS=1 cargo test -p inlock-sim --test golden\n\
         # Re-bless only with a change that alters estimates on purpose, in the same commit,\n\
         # saying why in its message.\n",
    );
    let mut last_case = "";
    for (key, e) in got {
        let (case, mode) = key.split_once('.').expect("case.mode");
        if case != last_case {
            s.push_str(&format!("\n[{case}]\n"));
            last_case = case;
        }
        s.push_str(&format!(
            "{mode} = {{ estimates = {}, fnv1a64 = \"{}\" }}\n",
            e.estimates, e.fnv1a64
        ));
    }
    std::fs::write(golden_path(), s).expect("writing golden.toml");
}

#[test]
fn both_modes_give_the_committed_bits_on_every_golden_recording() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut got = BTreeMap::new();
    for case in &CASES {
        let rec = record::load(&recording(case, dir.path()))
            .unwrap_or_else(|e| panic!("{}: {e:#}", case.name));
        let full_cal = load_calibration(case.full_calibration);
        for (mode, label) in [(Mode::Paper, "paper"), (Mode::Full, "full")] {
            let est = estimates(&rec, mode, &full_cal);
            assert!(
                est.len() > 100,
                "{}: {label}: only {} estimates",
                case.name,
                est.len()
            );
            if mode == Mode::Paper && !rec.estimates.is_empty() {
                // The demo carries the simulated device's own paper-mode estimates: the
                // re-estimate is the same, bit for bit (as `inlock estimate --strict` checks).
                assert!(
                    rec.estimates == est,
                    "{}: paper-mode re-estimate differs from the recorded estimates",
                    case.name
                );
            }
            if case.name == "lost_and_found" && mode == Mode::Full {
                let initialised: String = est
                    .iter()
                    .map(|e| {
                        if e.health.contains(Health::INITIALISED) {
                            '1'
                        } else {
                            '0'
                        }
                    })
                    .collect();
                assert!(
                    lost_and_reacquired(&est),
                    "lost_and_found: full mode did not lose the beacon and re-acquire it \
                     (initialised per estimate: {initialised})"
                );
            }
            got.insert(
                format!("{}.{label}", case.name),
                Entry {
                    estimates: est.len(),
                    fnv1a64: format!("{:016x}", hash(&est)),
                },
            );
        }
    }
    if std::env::var_os("INLOCK_BLESS").is_some_and(|v| v == "1") {
        write_golden(&got);
        println!("blessed {}", golden_path().display());
        return;
    }
    let want = read_golden();
    let mismatches: Vec<String> = got
        .iter()
        .filter(|(k, e)| want.get(*k) != Some(e))
        .map(|(k, e)| format!("{k}: got {e:?}, committed {:?}", want.get(k)))
        .collect();
    let missing: Vec<&String> = want.keys().filter(|k| !got.contains_key(*k)).collect();
    assert!(
        mismatches.is_empty() && missing.is_empty(),
        "estimates differ from tests/golden.toml (if on purpose: INLOCK_BLESS=1 cargo test -p \
         inlock-sim --test golden, and say why in the commit):\n{}\nno longer produced: \
         {missing:?}",
        mismatches.join("\n")
    );
}

#[test]
fn the_hash_sees_a_single_bit() {
    let e = Estimate {
        t_us: 1,
        position_m: [0.1, 0.2, -2.0],
        velocity_body_m_s: [0.0; 2],
        q_wxyz: [1.0, 0.0, 0.0, 0.0],
        position_cov_m2: [0.0; 9],
        yaw_var_rad2: 0.01,
        yaw_xy_cov_m_rad: [0.0; 2],
        tilt_var_rad2: 1e-4,
        health: Health::INITIALISED,
    };
    let mut f = e;
    f.position_cov_m2[8] = f32::from_bits(1);
    let mut g = e;
    g.q_wxyz[0] = -0.0;
    let (a, b, c) = (hash(&[e]), hash(&[f]), hash(&[g]));
    assert!(a != b && a != c && b != c, "{a:x} {b:x} {c:x}");
    // FNV-1a of the empty input is the offset basis; of "a" the published test vector.
    assert_eq!(hash(&[]), 0xcbf2_9ce4_8422_2325);
    let mut h = Fnv1a::new();
    h.bytes(b"a");
    assert_eq!(h.0, 0xaf63_dc4c_8601_ec8c);
}
