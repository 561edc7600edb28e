//! The slot-level twin running the firmware beacon's frame (`beacon.dark_slot = true`): LED1,
//! LED2 and a dark slot, so frames every three slots, each stamped with its LEDs' own slot ends;
//! full mode tracks on such a recording; absent, the paper's frame; the key is refused where
//! no twin can honour it.

use inlock_sim::run::{Event, simulate};

mod common;
use common::{json, repo, scenario, scenario_path, sim, succeeds};

/// The frames' times and slot ends of a slot-level run.
fn frames(over: &[&str]) -> Vec<(u64, [u64; 3])> {
    simulate(&scenario("default", over), 5)
        .events
        .iter()
        .filter_map(|e| match e {
            Event::Optical(f, ends) => Some((f.t_us, *ends)),
            _ => None,
        })
        .collect()
}

#[test]
fn a_dark_slot_frames_every_three_slots_with_each_leds_own_slot_end() {
    let sc = scenario("default", &["beacon.dark_slot=true"]);
    assert!(sc.dark_slot());
    let slot_us = (sc.optics.slot_ms * 1000.0).round() as u64;
    assert_eq!(sc.optical_period_us(), 3 * slot_us, "LED1, LED2, dark");
    let f = frames(&["beacon.dark_slot=true", "duration_s=3"]);
    // The first frame completes with LED2's slot, the dark slot follows.
    assert_eq!(f[0].0, 2 * slot_us);
    for (k, (t, ends)) in f.iter().enumerate() {
        assert_eq!(*t, 2 * slot_us + k as u64 * 3 * slot_us, "frame {k}");
        assert_eq!(
            ends[0],
            t - slot_us,
            "LED1's slot ends one slot before the frame"
        );
        assert_eq!(ends[1], *t, "LED2's slot ends at the frame");
    }
    // 3 s of 45 ms frames.
    assert_eq!(
        f.len(),
        ((3_000_000 - 2 * slot_us) / (3 * slot_us) + 1) as usize
    );
}

#[test]
fn absent_or_false_the_slot_level_twin_frames_the_papers_two_slots() {
    let absent = frames(&["duration_s=2"]);
    assert_eq!(absent, frames(&["duration_s=2", "beacon.dark_slot=false"]));
    let sc = scenario("default", &[]);
    assert!(!sc.dark_slot());
    let slot_us = (sc.optics.slot_ms * 1000.0).round() as u64;
    for w in absent.windows(2) {
        assert_eq!(w[1].0 - w[0].0, 2 * slot_us);
    }
    // The sample-level twin's frame is the firmware's: the dark slot without the key.
    assert!(scenario("default", &["receiver.sample_level=locked"]).dark_slot());
}

#[test]
fn full_mode_tracks_a_dark_slot_recording() {
    let dir = tempfile::tempdir().expect("tempdir");
    let rec = dir.path().join("dark.mcap");
    succeeds(
        sim()
            .args(["run", "--scenario"])
            .arg(scenario_path("default"))
            .arg("--out")
            .arg(&rec)
            .args(["--duration", "20", "--seed", "3"])
            .args(["--set", "beacon.dark_slot=true"]),
    );
    let loaded = inlock_sim::record::load(&rec).expect("recording");
    let t: Vec<u64> = loaded.frames.iter().map(|f| f.frame.t_us).collect();
    assert!(t.windows(2).all(|w| w[1] - w[0] == 45_000), "45 ms frames");
    for (f, ends) in loaded.frames.iter().zip(&loaded.slot_ends_us) {
        assert_eq!([ends[0], ends[1]], [f.frame.t_us - 15_000, f.frame.t_us]);
    }
    let eval = succeeds(
        sim()
            .arg("eval")
            .arg(&rec)
            .args(["--mode", "full", "--json", "--calibration"])
            .arg(repo().join("data/calibration/full-sim.toml")),
    );
    let v = json(&eval);
    assert!(v["frames"].as_u64().expect("frames") > 300, "{v}");
    // Measured on this seeded run: x 1.8 mm, y 5.8 mm, heading 5.2 mrad. The limits give about
    // three times that, so a change that costs full mode accuracy on this frame fails here,
    // and stay inside `compare`'s heading goal (0.02 rad).
    for (axis, limit_m) in [("x", 0.006), ("y", 0.015)] {
        assert!(
            v[axis]["rmse_m"].as_f64().expect("rmse") < limit_m,
            "{axis}: {v}"
        );
    }
    assert!(
        v["heading"]["rmse_rad"].as_f64().expect("heading") < 0.015,
        "{v}"
    );
}

#[test]
fn the_key_is_refused_where_no_twin_honours_it() {
    for (over, why) in [
        (
            ["beacon.dark_slot=true", "optics.multiplexing=false"],
            "frequency division",
        ),
        (
            ["beacon.dark_slot=false", "receiver.sample_level=locked"],
            "the slot lock",
        ),
    ] {
        let o: Vec<String> = over.iter().map(|s| s.to_string()).collect();
        let err = inlock_sim::scenario::Scenario::load(&scenario_path("default"), &o)
            .expect_err("refused")
            .to_string();
        assert!(
            err.contains("beacon.dark_slot") && err.contains(why),
            "{err}"
        );
    }
}
