//! Full mode with each frame's own LED times (`Estimator::push_optical_timed`, what a locked
//! receiver stamps per frame) against the configured fixed offsets: the same bits when the
//! times are the fixed ones (the amplitude twin's frames all share one schedule), a different
//! estimate when they differ; frames pushed plainly between timed ones use the configuration's.

use inlock_core::calibration::Calibration;
use inlock_core::config::{Config, Mode};
use inlock_core::full::config::led_time_offsets;
use inlock_core::{Estimate, Estimator, Input, MAX_LEDS};
use inlock_sim::run::{Event, simulate};
use inlock_sim::scenario::Scenario;

mod common;

/// Runs `cfg` on `events`, each frame pushed with the LED times `times` gives it (`None`: the
/// configured offsets, `Estimator::push`).
fn run(
    cfg: &Config,
    cal: &Calibration,
    events: &[Event],
    times: impl Fn(&inlock_core::OpticalFrame, [u64; MAX_LEDS]) -> Option<[f32; MAX_LEDS]>,
) -> Vec<Estimate> {
    let mut est = Estimator::try_new(cfg, cal).expect("estimator");
    let mut out = Vec::new();
    for e in events {
        match e {
            Event::Imu(s) => {
                est.push(&Input::Imu(*s));
            }
            Event::Optical(f, ends) => out.push(match times(f, *ends) {
                Some(t) => est.push_optical_timed(f, &t),
                None => est.push_optical(f),
            }),
            Event::Reference(_) => {}
        }
    }
    out
}

#[test]
fn per_frame_times_equal_to_the_fixed_ones_give_the_same_bits_and_others_do_not() {
    let sc = Scenario::load(&common::scenario_path("default"), &["duration_s=6".into()])
        .expect("scenario");
    let cal = common::calibration("full-sim");
    let out = simulate(&sc, 11);
    let mut cfg = inlock_sim::sweep::config_for(&sc, &Config::paper_default());
    cfg.mode = Mode::Full;
    cfg.full = inlock_sim::compare::full_config_for(&sc, &out, &cfg.full);
    assert!(
        cfg.full.led_time_offset_s[0] < 0.0,
        "time multiplexing: LED1 before the frame time"
    );
    let fixed = run(&cfg, &cal, &out.events, |_, _| None);
    let per_frame = run(&cfg, &cal, &out.events, |f, ends| {
        Some(led_time_offsets(f.t_us, ends, f.led_count))
    });
    assert!(fixed.len() > 100);
    assert_eq!(fixed, per_frame, "same times, same estimates");
    // All LEDs at the frame time instead: full mode moves each LED's measurement.
    let simultaneous = run(&cfg, &cal, &out.events, |_, _| Some([0.0; MAX_LEDS]));
    assert_eq!(simultaneous.len(), fixed.len());
    assert_ne!(simultaneous, fixed, "the per-frame times reach the update");
    // Every other frame timed with the fixed offsets, the rest plain: the configured offsets
    // are in force again after each timed frame.
    let alternating = run(&cfg, &cal, &out.events, |f, ends| {
        (f.t_us / 1000 % 2 == 0).then(|| led_time_offsets(f.t_us, ends, f.led_count))
    });
    assert_eq!(alternating, fixed);
}
