//! The beacon's slots through every receiver channel, one 4 kHz ADC sample at a time.
//!
//! Each sample interval (250 µs) is integrated in [`SUBSTEPS`] steps; in each the beacon's
//! clock ([`BeaconClock`]) says which slot is lit, so an LED switching inside an interval shows
//! in the samples by its sub-sample phase, as on the hardware. Channel (photodiode p, LED c)
//! sees `Σ_l on(l) · amplitude(p, l) · leak(c, l)`: its own LED at the given amplitude and the
//! others through the band-pass's leak (which matters under frequency division).

use super::beacon_clock::BeaconClock;
use super::front_end::{Channel, adc_counts, leak};
use inlock_core::PD_COUNT;
use inlock_fw_logic::beacon::{BEACON_LEDS, LED_FREQUENCIES_HZ, SLOT_US, SlotSequence};
use inlock_fw_logic::slot_lock::SAMPLE_US;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Integration steps per sample interval: 10 µs, small against the fastest time constant
/// (the 17 kHz envelope's 0.19 ms) and the low-pass's 0.15 ms (1/ω).
pub const SUBSTEPS: u32 = 25;

/// True envelope amplitudes, V per photodiode and LED (the LED's own channel while it is on).
pub type Amplitudes = [[f64; BEACON_LEDS]; PD_COUNT];

/// One sample of every channel (the channels of LEDs the beacon does not drive read their dark
/// level: not simulated, they would only cost time).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Receiver time of the sample, s.
    pub t_s: f64,
    /// Raw 12-bit counts per photodiode and LED channel (channels of undriven LEDs included).
    pub raw: [[u16; BEACON_LEDS]; PD_COUNT],
    /// Beacon slots since the beacon's time 0 at the sample instant (truth; `% seq.len()` is
    /// the slot of the sequence).
    pub beacon_slot: u64,
}

/// The generator.
#[derive(Debug, Clone)]
pub struct SampleTwin {
    seq: SlotSequence,
    clock: BeaconClock,
    channels: [[Channel; BEACON_LEDS]; PD_COUNT],
    dark_v: [[f64; BEACON_LEDS]; PD_COUNT],
    rng: ChaCha8Rng,
    k: u64,
}

impl SampleTwin {
    /// A twin for the beacon `seq` on `clock`; `noise_v_2ms` is the envelope noise's standard
    /// deviation over a 2 ms mean (the scenario's `optics.additive_noise_v`), `dark_v` each
    /// channel's level with its LED off (demodulator offsets).
    pub fn new(
        seq: SlotSequence,
        clock: BeaconClock,
        noise_v_2ms: f64,
        dark_v: [[f64; BEACON_LEDS]; PD_COUNT],
        seed: u64,
    ) -> Result<SampleTwin, String> {
        clock
            .validate(f64::from(seq.frame_us()) * 1e-6)
            .map_err(|(key, msg)| format!("{key}: {msg}"))?;
        if !(noise_v_2ms.is_finite() && noise_v_2ms >= 0.0) {
            return Err(format!(
                "envelope noise {noise_v_2ms} V: must be finite and ≥ 0"
            ));
        }
        let density = noise_v_2ms * 2e-3f64.sqrt();
        Ok(SampleTwin {
            seq,
            clock,
            channels: core::array::from_fn(|_| {
                core::array::from_fn(|c| Channel::new(f64::from(LED_FREQUENCIES_HZ[c]), density))
            }),
            dark_v,
            rng: ChaCha8Rng::seed_from_u64(seed),
            k: 0,
        })
    }

    /// The beacon's sequence.
    pub fn sequence(&self) -> SlotSequence {
        self.seq
    }

    /// The next sample, with the true amplitudes `amps` over its interval.
    pub fn next_sample(&mut self, amps: &Amplitudes) -> Sample {
        let period = f64::from(SAMPLE_US) * 1e-6;
        let slot_s = f64::from(SLOT_US) * 1e-6;
        let dt = period / f64::from(SUBSTEPS);
        let t0 = self.k as f64 * period;
        for i in 0..SUBSTEPS {
            let t = t0 + (f64::from(i) + 0.5) * dt;
            let slot = (self.clock.beacon_time_s(t) / slot_s).floor() as u64;
            let on: [bool; BEACON_LEDS] = core::array::from_fn(|l| {
                self.seq.is_on((slot % self.seq.len() as u64) as usize, l)
            });
            for (p, row) in self.channels.iter_mut().enumerate() {
                // Channels of LEDs the beacon does not drive stay at their dark level.
                for (c, ch) in row.iter_mut().enumerate().take(self.seq.leds()) {
                    let u: f64 = (0..BEACON_LEDS)
                        .filter(|&l| on[l])
                        .map(|l| amps[p][l] * leak(c, l))
                        .sum();
                    ch.step(dt, u, StandardNormal.sample(&mut self.rng));
                }
            }
        }
        self.k += 1;
        let t_s = self.k as f64 * period;
        Sample {
            t_s,
            raw: core::array::from_fn(|p| {
                core::array::from_fn(|c| {
                    adc_counts(self.dark_v[p][c] + self.channels[p][c].output_v())
                })
            }),
            beacon_slot: (self.clock.beacon_time_s(t_s) / slot_s).floor() as u64,
        }
    }
}
