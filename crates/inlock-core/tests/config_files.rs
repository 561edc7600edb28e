//! The shipped configuration files parse, validate, and equal the compiled-in defaults.
#![cfg(feature = "std")]

use std::path::PathBuf;

use inlock_core::config::{Config, ConfigError};

fn data(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../data")
        .join(path)
}

#[test]
fn paper_toml_equals_paper_default() {
    let cfg = Config::load(data("config/paper.toml")).expect("data/config/paper.toml loads");
    let mut def = Config::paper_default();
    // The TOML writes pi to 8 digits; compare the azimuth to f32 precision.
    assert!((cfg.beacon.leds[1].azimuth_rad - def.beacon.leds[1].azimuth_rad).abs() < 1e-6);
    def.beacon.leds[1].azimuth_rad = cfg.beacon.leds[1].azimuth_rad;
    assert_eq!(cfg, def);
}

#[test]
fn toml_round_trip() {
    let def = Config::paper_default();
    let text = def.to_toml_string().unwrap();
    let back = Config::from_toml_str(&text, "<round trip>").unwrap();
    assert_eq!(back, def);
}

#[test]
fn errors_name_file_and_field() {
    let text = std::fs::read_to_string(data("config/paper.toml")).unwrap();
    let bad = text.replace("gain_acc = 0.1", "gain_acc = \"high\"");
    let err = Config::from_toml_str(&bad, "paper.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("paper.toml") && err.contains("gain_acc"),
        "{err}"
    );
    let out_of_range = text.replace("gain_acc = 0.1", "gain_acc = 2.0");
    let err = Config::from_toml_str(&out_of_range, "paper.toml").unwrap_err();
    assert!(matches!(err, ConfigError::Invalid { .. }));
    assert!(err.to_string().contains("cf.gain_acc"), "{err}");
    let unknown = text.replace("gain_acc = 0.1", "gain_acc = 0.1\ngain_accel = 0.2");
    let err = Config::from_toml_str(&unknown, "paper.toml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("gain_accel"), "{err}");
    let err = Config::load("/nonexistent/inlock.toml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("/nonexistent/inlock.toml"), "{err}");
}
