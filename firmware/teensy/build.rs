//! Build script of the Teensy firmware:
//! - puts this board's memory.x where cortex-m-rt's link.x looks for it (the QEMU harness in the
//!   same workspace has its own);
//! - embeds the estimator configuration and calibration the firmware starts with, read from the
//!   project's TOML files with inlock-core's own loaders and stored as postcard bytes, so that
//!   neither a TOML parser nor the calibration fit takes flash. Override the files with
//!   `INLOCK_CONFIG` / `INLOCK_CALIBRATION`.
//!
//! - selects the analog channels from the configuration's beacon: `cfg(inlock_nine_channels)`
//!   (the nine of `pins::ANALOG_THREE_LEDS`) for three LEDs, the six of `pins::ANALOG` otherwise.
//!
//! Defaults: data/config/paper.toml and data/calibration/paper-sim.toml. With feature `full`:
//! data/config/paper.toml switched to `mode = "full"` (the default `[full]` table, LED measurement
//! times from this firmware's slot schedule) and data/calibration/full-sim.toml (paper curves and
//! the fitted physical-model table), so the board starts in full mode and the host can switch to
//! paper mode and back with SetConfig. Refused at build time: a full-mode configuration in the
//! paper-only build (it would silently run paper mode), and full mode without a `model` table.
// LED measurement times of this firmware's slot schedule (the one inlock-fw-logic runs):
// -22.5 ms and -7.5 ms, the middle of each LED's 15 ms slot before the frame's stamp.
use inlock_wire::schedule::led_time_offsets_s;
use std::path::{Path, PathBuf};

fn postcard_file<T: serde::Serialize>(value: &T, path: &Path) {
    let mut buf = vec![0u8; 8192];
    let n = postcard::to_slice(value, &mut buf)
        .expect("postcard encoding")
        .len();
    std::fs::write(path, &buf[..n]).expect("write embedded file");
}

fn main() {
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::write(out.join("memory.x"), include_bytes!("memory.x")).expect("write memory.x");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    println!("cargo:rerun-if-changed=build.rs");

    let full = std::env::var_os("CARGO_FEATURE_FULL").is_some();
    let data = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data");
    let cfg_env = std::env::var_os("INLOCK_CONFIG").map(PathBuf::from);
    let cfg_path = cfg_env
        .clone()
        .unwrap_or_else(|| data.join("config/paper.toml"));
    let cal_path = std::env::var_os("INLOCK_CALIBRATION")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            data.join(if full {
                "calibration/full-sim.toml"
            } else {
                "calibration/paper-sim.toml"
            })
        });
    println!("cargo:rerun-if-env-changed=INLOCK_CONFIG");
    println!("cargo:rerun-if-env-changed=INLOCK_CALIBRATION");
    println!("cargo:rerun-if-changed={}", cfg_path.display());
    println!("cargo:rerun-if-changed={}", cal_path.display());
    let mut cfg = inlock_core::Config::load(&cfg_path)
        .unwrap_or_else(|e| panic!("{}: {e}", cfg_path.display()));
    let cal = inlock_core::Calibration::load(&cal_path)
        .unwrap_or_else(|e| panic!("{}: {e}", cal_path.display()));
    if full && cfg_env.is_none() {
        cfg.mode = inlock_core::Mode::Full;
        cfg.full.led_time_offset_s = led_time_offsets_s();
    }
    if cfg.mode == inlock_core::Mode::Full {
        assert!(
            full,
            "{}: mode = \"full\", but this build links paper mode only; build with feature \
             `full` (cargo xtask flash --mode full) or use a paper-mode configuration",
            cfg_path.display()
        );
        assert!(
            cal.model.is_some(),
            "{}: full mode needs a calibration with a [model] table (e.g. \
             data/calibration/full-sim.toml, from inlock-sim calibrate-both)",
            cal_path.display()
        );
        if cfg.full.led_time_offset_s == [0.0; inlock_core::MAX_LEDS] {
            println!(
                "cargo:warning={}: full.led_time_offset_s is all zero, but this firmware \
                 time-multiplexes the LEDs (15 ms slots): {:?} s would match it",
                cfg_path.display(),
                led_time_offsets_s()
            );
        }
    }
    // The channels the image samples (src/channels.rs): nine when the beacon has three LEDs.
    println!("cargo::rustc-check-cfg=cfg(inlock_nine_channels)");
    if cfg.beacon.led_count() >= 3 {
        println!("cargo::rustc-cfg=inlock_nine_channels");
    }
    postcard_file(&cfg, &out.join("config.postcard"));
    postcard_file(&cal, &out.join("calibration.postcard"));
}
