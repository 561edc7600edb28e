//! Malformed scenarios are refused with the file, the key and what was expected; overrides
//! apply by dotted path.

use std::path::Path;

use inlock_sim::scenario::{Scenario, ScenarioError};

mod common;

fn default_text() -> String {
    std::fs::read_to_string(common::scenario_path("default")).expect("default.toml")
}

fn load_str(text: &str) -> Result<Scenario, ScenarioError> {
    Scenario::from_toml_str(text, "bad.toml", Path::new("."), &[])
}

#[test]
fn shipped_scenarios_load() {
    for name in ["default", "model-check", "calibration"] {
        let p = common::scenario_path(name);
        let sc = Scenario::load(&p, &[]).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(sc.name, name);
    }
}

#[test]
fn wrong_type_names_file_key_and_expectation() {
    let text = default_text().replace("height_m = 2.0", "height_m = \"two\"");
    let e = load_str(&text).expect_err("must be refused").to_string();
    assert!(e.contains("bad.toml"), "{e}");
    assert!(e.contains("receiver.height_m"), "{e}");
    assert!(e.contains("f64") || e.contains("float"), "{e}");
}

#[test]
fn unknown_key_is_refused_by_name() {
    let text = default_text().replace("adc_bits = 12", "adc_bits = 12\nadc_bitz = 3");
    let e = load_str(&text).expect_err("must be refused").to_string();
    assert!(e.contains("bad.toml") && e.contains("adc_bitz"), "{e}");
    assert!(e.contains("optics"), "{e}");
}

#[test]
fn missing_key_is_named() {
    let text = default_text().replace("cruise_speed_m_s = 0.2", "");
    let e = load_str(&text).expect_err("must be refused").to_string();
    assert!(e.contains("cruise_speed_m_s"), "{e}");
}

#[test]
fn out_of_range_value_names_key_and_range() {
    let text = default_text().replace(
        "sigma_rad = 0.3                   # paper: diffuser",
        "sigma_rad = -0.3 # diffuser",
    );
    let e = load_str(&text).expect_err("must be refused").to_string();
    assert!(
        e.contains("beacon.leds.0.sigma_rad") && e.contains("> 0"),
        "{e}"
    );
    let e = load_str(&default_text().replace("adc_full_scale_v = 3.3", "adc_full_scale_v = 0"))
        .expect_err("must be refused")
        .to_string();
    assert!(e.contains("optics.adc_full_scale_v"), "{e}");
}

#[test]
fn unknown_trajectory_kind_is_refused() {
    let text = default_text().replace("kind = \"figure_eight\"", "kind = \"spiral\"");
    let e = load_str(&text).expect_err("must be refused").to_string();
    assert!(e.contains("trajectory") && e.contains("spiral"), "{e}");
}

#[test]
fn syntax_error_names_the_file_and_line() {
    let e = load_str("name = \"x\"\nseed = [1,\n").expect_err("must be refused");
    assert!(matches!(e, ScenarioError::Syntax { .. }), "{e:?}");
    let e = e.to_string();
    assert!(e.contains("bad.toml") && e.contains("line"), "{e}");
}

#[test]
fn overrides_apply_by_dotted_path_and_are_checked() {
    let p = common::scenario_path("default");
    let sc = Scenario::load(
        &p,
        &[
            "receiver.height_m=2.5".into(),
            "beacon.leds.1.tilt_rad=0.4".into(),
            "optics.multiplexing=false".into(),
            "trajectory.center_m=[0.1, 0.9]".into(),
        ],
    )
    .expect("overrides");
    assert_eq!(sc.receiver.height_m, 2.5);
    assert_eq!(sc.beacon.leds[1].tilt_rad, 0.4);
    assert!(!sc.optics.multiplexing);
    assert!(
        sc.source_toml.contains("2.5"),
        "the stored scenario carries the override"
    );
    match Scenario::load(&p, &["receiver.heigth_m=2.5".into()]) {
        Err(e) => assert!(e.to_string().contains("heigth_m"), "{e}"),
        Ok(_) => panic!("a misspelt override key must be refused"),
    }
    match Scenario::load(&p, &["beacon.leds.5.tilt_rad=0.1".into()]) {
        Err(ScenarioError::Override { reason, .. }) => {
            assert!(reason.contains("out of range"), "{reason}")
        }
        other => panic!("expected an override error, got {other:?}"),
    }
    match Scenario::load(&p, &["receiver.height_m".into()]) {
        Err(ScenarioError::Override { reason, .. }) => {
            assert!(reason.contains("KEY=VALUE"), "{reason}")
        }
        other => panic!("expected an override error, got {other:?}"),
    }
}

#[test]
fn cli_refuses_a_malformed_scenario_with_file_and_key() {
    let dir = tempfile::tempdir().expect("tempdir");
    let bad = dir.path().join("broken.toml");
    std::fs::write(
        &bad,
        default_text().replace(
            "rate_hz = 100.0                              # IMU",
            "rate_hz = true # IMU",
        ),
    )
    .expect("write");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_inlock-sim"))
        .args(["run", "--scenario"])
        .arg(&bad)
        .arg("--out")
        .arg(dir.path().join("x.mcap"))
        .output()
        .expect("run the binary");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("broken.toml") && err.contains("imu.rate_hz"),
        "{err}"
    );
    assert!(
        !dir.path().join("x.mcap").exists(),
        "no output on a bad scenario"
    );
}

fn realistic(over: &[&str]) -> Result<Scenario, ScenarioError> {
    let o: Vec<String> = over.iter().map(|s| s.to_string()).collect();
    Scenario::load(&common::scenario_path("realistic"), &o)
}

fn refused(over: &[&str]) -> String {
    match realistic(over) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("{over:?} must be refused"),
    }
}

#[test]
fn shipped_optics_scenarios_load() {
    for name in [
        "realistic",
        "realistic-calibration",
        "super-gaussian",
        "super-gaussian-calibration",
    ] {
        let p = common::scenario_path(name);
        let sc = Scenario::load(&p, &[]).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(sc.name, name);
        assert!(sc.beacon.leds.iter().all(|l| l.pattern.is_some()), "{name}");
    }
    let sc = realistic(&[]).expect("realistic");
    assert!(sc.room.is_some() && sc.ambient.is_some());
    assert!(sc.receiver.photodiode_response.is_some());
}

#[test]
fn optics_keys_work_with_set_counting_leds_from_0() {
    let sc = realistic(&[
        "beacon.leds.1.pattern_spread=0.05",
        "beacon.leds.0.pattern={angle_deg=[0.0, 30.0, 90.0], relative=[1.0, 0.4, 0.0]}",
        "receiver.photodiode_tilt_std_rad=0.02",
        "room.albedo_walls=0.5",
        "ambient.irradiance_w_m2=2.0",
    ])
    .expect("overrides");
    assert_eq!(sc.beacon.leds[1].pattern_spread, 0.05);
    assert_eq!(
        sc.beacon.leds[0]
            .pattern
            .as_ref()
            .map(|p| p.angle_deg.len()),
        Some(3)
    );
    assert_eq!(sc.receiver.photodiode_tilt_std_rad, 0.02);
    assert_eq!(sc.room.as_ref().map(|r| r.albedo_walls), Some(0.5));
    assert_eq!(sc.ambient.as_ref().map(|a| a.irradiance_w_m2), Some(2.0));
}

#[test]
fn malformed_optics_tables_are_refused_with_what_is_wrong() {
    let e =
        refused(&["beacon.leds.1.pattern={angle_deg=[0.0, 20.0, 10.0], relative=[1.0, 0.5, 0.2]}"]);
    assert!(
        e.contains("beacon.leds.1.pattern") && e.contains("increasing"),
        "{e}"
    );
    let e =
        refused(&["receiver.photodiode_response={angle_deg=[0.0, 45.0], relative=[1.0, -0.2]}"]);
    assert!(
        e.contains("receiver.photodiode_response") && e.contains(">= 0"),
        "{e}"
    );
    let e = refused(&["beacon.leds.0.pattern={angle_deg=[0.0, 45.0, 90.0], relative=[1.0, 0.2]}"]);
    assert!(
        e.contains("beacon.leds.0.pattern") && e.contains("same length"),
        "{e}"
    );
    let e = refused(&["beacon.leds.0.pattern={angle_deg=[0.0, 45.0], relative=[0.8, 0.2]}"]);
    assert!(e.contains("1.0 on the axis"), "{e}");
    let e = refused(&["beacon.leds.0.pattern_spread=-0.1"]);
    assert!(
        e.contains("beacon.leds.0.pattern_spread") && e.contains(">= 0"),
        "{e}"
    );
}

#[test]
fn room_and_ambient_values_out_of_range_are_refused() {
    for key in [
        "room.albedo_floor",
        "room.albedo_walls",
        "room.albedo_ceiling",
    ] {
        let e = refused(&[&format!("{key}=1.2")]);
        assert!(e.contains(key) && e.contains("albedo in [0, 1]"), "{e}");
        let e = refused(&[&format!("{key}=-0.1")]);
        assert!(e.contains(key), "{e}");
    }
    let e = refused(&["room.beacon_position_m=[3.5, 9.0, 3.5]"]);
    assert!(
        e.contains("room.beacon_position_m.1") && e.contains("inside the room"),
        "{e}"
    );
    let e = refused(&["receiver.height_m=3.6"]);
    assert!(
        e.contains("receiver.height_m") && e.contains("above the floor"),
        "{e}"
    );
    let e = refused(&["room.patch_m=0.01"]);
    assert!(e.contains("room.patch_m") && e.contains("patches"), "{e}");
    let e = refused(&["ambient.interference_depth=[0.1, 0.2]"]);
    assert!(
        e.contains("ambient.interference_depth") && e.contains("one depth per frequency"),
        "{e}"
    );
    let e = refused(&["ambient.mains_depth=1.5"]);
    assert!(e.contains("ambient.mains_depth"), "{e}");
    let e = refused(&["receiver.front_end.bandpass_q=0"]);
    assert!(
        e.contains("receiver.front_end.bandpass_q") && e.contains("> 0"),
        "{e}"
    );
}

#[test]
fn ambient_light_needs_a_front_end() {
    let p = common::scenario_path("default");
    match Scenario::load(&p, &["ambient={irradiance_w_m2=0.5}".into()]) {
        Err(e) => {
            let e = e.to_string();
            assert!(e.contains("receiver.front_end"), "{e}");
        }
        Ok(_) => panic!("ambient light without a front end must be refused"),
    }
}
