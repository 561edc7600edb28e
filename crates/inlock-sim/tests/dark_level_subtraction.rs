//! Whether full mode gains from the measured dark levels: the device's locked frames on the
//! sample-level twin, each amplitude taken as is (full mode learns one offset state per
//! photodiode) or minus its channel's dark level (the dark slot's, `DeviceReceiver::dark_v`, or
//! the mean over every slot where the channel's LED is off), at the default scenario's offsets
//! (2 mV per photodiode) and at offsets ten times beyond full mode's offset prior.
//! The subtraction lives here, not in the receiver: it is not wired (docs/design-notes.md).
//!
//! `cargo test --release -p inlock-sim --test dark_level_subtraction -- --nocapture` prints the
//! figures.

use inlock_core::Estimator;
use inlock_core::calibration::Calibration;
use inlock_core::config::{Config, Mode};
use inlock_fw_logic::pins::{ADC_COUNTS, ADC_VREF_V, ANALOG_THREE_LEDS};
use inlock_fw_logic::slot_lock::LockState;
use inlock_sim::compare::{full_config_for, led_time_offsets, score};
use inlock_sim::run::{Event, SimOutput, simulate_sample_level};
use inlock_sim::samples::device_receiver::DeviceReceiver;
use inlock_sim::samples::locked_receiver::CHANNELS;
use inlock_sim::samples::sample_twin::Sample;
use inlock_sim::scenario::Scenario;
use rayon::prelude::*;

mod common;

const SEEDS: u64 = 4;
const DURATION_S: f64 = 10.0;

/// What is subtracted from each locked frame's amplitudes.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Subtracted {
    /// Nothing: full mode's offset states absorb the offsets.
    Nothing,
    /// The dark slot's level (what the status frame reports).
    DarkSlot,
    /// The mean over every slot where the channel's LED is off.
    EveryOffSlot,
}
const VARIANTS: [Subtracted; 3] = [
    Subtracted::Nothing,
    Subtracted::DarkSlot,
    Subtracted::EveryOffSlot,
];

/// The device's frames replayed from the run's samples, the locked ones corrected by `dark`.
fn frames(out: &SimOutput, sc: &Scenario, dark: Subtracted) -> SimOutput {
    let seq = sc.beacon.sequence(true);
    let mut dev = DeviceReceiver::new(seq);
    let volts_per_count = f64::from(ADC_VREF_V) / f64::from(ADC_COUNTS - 1);
    let (mut off_sum, mut off_n) = ([0.0f64; CHANNELS], [0u32; CHANNELS]);
    let mut every_off: Option<[f64; CHANNELS]> = None;
    let mut made = Vec::new();
    for b in &out.adc_samples {
        for k in 0..b.samples() {
            let c = b.sample(k);
            let (f, o) = dev.push(&Sample {
                t_s: b.t_us(k) as f64 * 1e-6,
                raw: core::array::from_fn(|p| core::array::from_fn(|l| c[p * 3 + l])),
                beacon_slot: 0,
            });
            if let Some(m) = o.settled {
                for (ch, pin) in ANALOG_THREE_LEDS.iter().enumerate() {
                    if !seq.is_on(m.slot, pin.led) {
                        off_sum[ch] += f64::from(m.mean_counts[ch]) * volts_per_count;
                        off_n[ch] += 1;
                    }
                }
                if m.slot + 1 == seq.len() {
                    every_off = Some(core::array::from_fn(|ch| {
                        off_sum[ch] / f64::from(off_n[ch].max(1))
                    }));
                    (off_sum, off_n) = ([0.0; CHANNELS], [0; CHANNELS]);
                }
            }
            let Some((mut frame, ends)) = f else { continue };
            let level: Option<[f64; CHANNELS]> = match dark {
                _ if o.state != Some(LockState::Locked) => None,
                Subtracted::Nothing => None,
                Subtracted::DarkSlot => dev.dark_v().map(|d| d.map(f64::from)),
                Subtracted::EveryOffSlot => every_off,
            };
            if let Some(d) = level {
                for (ch, pin) in ANALOG_THREE_LEDS.iter().enumerate() {
                    if pin.led < usize::from(frame.led_count) {
                        frame.amplitude_v[pin.pd][pin.led] -= d[ch] as f32;
                    }
                }
            }
            made.push((frame, ends));
        }
    }
    let mut run = out.clone();
    let mut made = made.into_iter();
    for e in &mut run.events {
        if let Event::Optical(f, ends) = e {
            let (nf, ne) = made.next().expect("as many frames as the run's");
            if dark == Subtracted::Nothing {
                assert_eq!((*f, *ends), (nf, ne), "the replay gives the run's frames");
            }
            (*f, *ends) = (nf, ne);
        }
    }
    assert!(made.next().is_none());
    run
}

/// Full mode's position and heading RMSE on `out` (after `compare`'s warm-up), mm and mrad.
fn full_mode(sc: &Scenario, out: &SimOutput, cal: &Calibration) -> (f64, f64) {
    let mut cfg = inlock_sim::sweep::config_for(sc, &Config::paper_default());
    cfg.mode = Mode::Full;
    cfg.full = full_config_for(sc, out, &cfg.full);
    let mut est = Estimator::try_new(&cfg, cal).expect("estimator");
    let mut estimates = Vec::new();
    for e in &out.events {
        match e {
            Event::Imu(s) => {
                est.push_imu(s);
            }
            Event::Optical(f, ends) => {
                estimates.push(est.push_optical_timed(f, &led_time_offsets(f, *ends)))
            }
            Event::Reference(_) => {}
        }
    }
    let s = score(&estimates, &out.truth);
    assert!(s.frames > 0 && !s.diverged());
    let n = s.frames as f64;
    ((s.pos_sq / n).sqrt() * 1e3, (s.heading_sq / n).sqrt() * 1e3)
}

/// Mean (position, heading) RMSE per variant over the seeds, with the offsets `over` set.
fn measure(over: &[&str]) -> Vec<(f64, f64)> {
    let cal = common::calibration("full-sim");
    let per_seed: Vec<Vec<(f64, f64)>> = (0..SEEDS)
        .into_par_iter()
        .map(|seed| {
            let mut o = vec![
                format!("duration_s={DURATION_S}"),
                "receiver.sample_level=locked".into(),
                "receiver.record_samples=true".into(),
                format!(
                    "beacon.slot_phase_s={}",
                    0.045 * (0.37 * seed as f64).fract()
                ),
            ];
            o.extend(over.iter().map(|s| s.to_string()));
            let sc = Scenario::load(&common::scenario_path("default"), &o).expect("scenario");
            let run = simulate_sample_level(&sc, 200 + seed);
            VARIANTS
                .iter()
                .map(|&d| full_mode(&sc, &frames(&run.locked, &sc, d), &cal))
                .collect()
        })
        .collect();
    let n = SEEDS as f64;
    (0..VARIANTS.len())
        .map(|i| {
            let (p, h) = per_seed
                .iter()
                .fold((0.0, 0.0), |a, r| (a.0 + r[i].0, a.1 + r[i].1));
            (p / n, h / n)
        })
        .collect()
}

#[test]
fn dark_levels_help_only_offsets_beyond_full_modes_prior() {
    let cases: [(&str, Vec<&str>); 2] = [
        ("default offsets (2 mV per photodiode)", vec![]),
        (
            "offsets 20 +- 2 mV",
            vec![
                "optics.ambient_offset_v=0.02",
                "optics.ambient_offset_std_v=0.002",
            ],
        ),
    ];
    let mut results = Vec::new();
    for (what, over) in &cases {
        let r = measure(over);
        for (d, (p, h)) in VARIANTS.iter().zip(&r) {
            println!("{what}, {d:?} subtracted: position {p:.2} mm, heading {h:.2} mrad");
        }
        results.push(r);
    }
    let (default, large) = (&results[0], &results[1]);
    // Beyond the offset states' prior (full.offset_uncertainty_v = 2 mV) and their slow walk,
    // full mode cannot learn a 20 mV offset within the run; the dark slot measures it.
    assert!(large[1].0 < 0.5 * large[0].0, "{large:?}");
    // Every LED-off slot includes the other LEDs' slots, where the band-pass leak (LED1's
    // third harmonic in the 17 kHz channel, about an eighth of LED1's amplitude) is read as an
    // offset: far more than the offsets themselves.
    assert!(default[2].0 > 2.0 * default[0].0, "{default:?}");
}
