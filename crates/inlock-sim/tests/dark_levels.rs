//! The device's dark levels (the status frame's `dark_v`) on the sample-level twin measure each
//! channel's demodulator offset, the 17 kHz channels included: there LED1's 15 kHz third
//! harmonic leaks through the band-pass during LED1's slot, which a mean over every slot where
//! the channel's own LED is off would read as tens of millivolts of offset.

use inlock_fw_logic::pins::ANALOG_THREE_LEDS;
use inlock_sim::run::simulate_sample_level;
use inlock_sim::samples::device_receiver::DeviceReceiver;
use inlock_sim::samples::sample_twin::Sample;

mod common;

/// Offset of every channel of the run: one value, so that each dark level has a known target
/// (positive, so that the ADC's clipping at 0 V does not bias it).
const OFFSET_V: f64 = 0.02;

#[test]
fn dark_levels_read_the_offset_not_the_other_leds_leak() {
    let sc = common::scenario(
        "default",
        &[
            "duration_s=3",
            "receiver.sample_level=locked",
            "receiver.record_samples=true",
            &format!("optics.ambient_offset_v={OFFSET_V}"),
            "optics.ambient_offset_std_v=0",
        ],
    );
    let run = simulate_sample_level(&sc, 4);
    assert!(run.locked_after_s.is_some_and(|t| t < 1.0), "locks");
    // The device's receiver on the run's own samples (as `device_receiver::replay`).
    let mut dev = DeviceReceiver::new(sc.beacon.sequence(true));
    let mut levels = Vec::new();
    for b in &run.locked.adc_samples {
        for k in 0..b.samples() {
            let c = b.sample(k);
            dev.push(&Sample {
                t_s: b.t_us(k) as f64 * 1e-6,
                raw: core::array::from_fn(|p| core::array::from_fn(|l| c[p * 3 + l])),
                beacon_slot: 0,
            });
            if let Some(d) = dev.dark_v()
                && levels.last() != Some(&d)
            {
                levels.push(d);
            }
        }
    }
    assert!(levels.len() > 20, "a dark level per locked frame");
    // One settled window's mean of the front end's noise: `optics.additive_noise_v` (1 mV over
    // 2 ms) over a window of about 9 ms is ~0.5 mV; 5 of those, and the 0.8 mV ADC step.
    let tolerance_v = 5.0 * 0.5e-3 + 0.8e-3;
    for d in &levels {
        for (v, pin) in d.iter().zip(&ANALOG_THREE_LEDS) {
            assert!(
                (f64::from(*v) - OFFSET_V).abs() < tolerance_v,
                "PD {} LED {}: dark {v} V, offset {OFFSET_V} V",
                pin.pd,
                pin.led + 1
            );
        }
    }
}
