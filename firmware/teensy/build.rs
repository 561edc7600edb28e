//! Build script of the Teensy firmware:
//! - puts this board's memory.x where cortex-m-rt's link.x looks for it (the QEMU harness in the
//!   same workspace has its own);
//! - embeds the estimator configuration and calibration the firmware starts with, read from the
//!   project's TOML files with inlock-core's own loaders and stored as postcard bytes, so that
//!   neither a TOML parser nor the calibration fit takes flash. Override the files with
//!   `INLOCK_CONFIG` / `INLOCK_CALIBRATION`.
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

    let data = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data");
    let cfg_path = std::env::var_os("INLOCK_CONFIG")
        .map(PathBuf::from)
        .unwrap_or_else(|| data.join("config/paper.toml"));
    let cal_path = std::env::var_os("INLOCK_CALIBRATION")
        .map(PathBuf::from)
        .unwrap_or_else(|| data.join("calibration/paper-sim.toml"));
    println!("cargo:rerun-if-env-changed=INLOCK_CONFIG");
    println!("cargo:rerun-if-env-changed=INLOCK_CALIBRATION");
    println!("cargo:rerun-if-changed={}", cfg_path.display());
    println!("cargo:rerun-if-changed={}", cal_path.display());
    let cfg = inlock_core::Config::load(&cfg_path)
        .unwrap_or_else(|e| panic!("{}: {e}", cfg_path.display()));
    let cal = inlock_core::Calibration::load(&cal_path)
        .unwrap_or_else(|e| panic!("{}: {e}", cal_path.display()));
    postcard_file(&cfg, &out.join("config.postcard"));
    postcard_file(&cal, &out.join("calibration.postcard"));
}
