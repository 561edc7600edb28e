//! The firmware's slot lock on the twin's 4 kHz samples (crates/inlock-sim/src/samples), run as
//! the device splits it (`LockSampler` per sample, `LockLoop::step` through the handoff
//! mailboxes): lock time over the beacon's phase and clock range, and the amplitude read in the
//! settled window against the free-running receiver's largest 2 ms mean.
//!
//! `cargo test -p inlock-sim --test slot_lock -- --nocapture` prints the figures.

// Photodiode and LED indices mirror the amplitude table.
#![allow(clippy::needless_range_loop)]

use inlock_fw_logic::beacon::{Multiplexing, SLOT_US, SlotSequence};
use inlock_fw_logic::slot_lock::{LockState, SETTLE_US, TAIL_US};
use inlock_sim::samples::beacon_clock::BeaconClock;
use inlock_sim::samples::locked_receiver::LockedReceiver;
use inlock_sim::samples::sample_twin::{Amplitudes, SampleTwin};
use std::collections::BTreeMap;

/// Envelope noise over a 2 ms mean, V: `optics.additive_noise_v` of data/scenarios/hardware.toml.
const NOISE_V_2MS: f64 = 0.0020;
/// Per photodiode, LED1..LED3, V: the levels of a receiver 0.8 m off the beacon's axis
/// (docs/hardware/receiver.md: LED1 reads ~1.4 V there), different per photodiode.
const AMPS: Amplitudes = [[1.4, 0.9, 1.1], [1.1, 0.7, 0.8], [0.8, 0.5, 0.6]];
/// Slow drift of the beacon's clock error, ppm/s (a crystal warming by a few kelvin a minute).
const DRIFT_PPM_PER_S: f64 = 0.2;
const RUN_S: f64 = 3.5;
/// Readings from here on (after the 1 s lock requirement and a few loop time constants).
const STATS_FROM_S: f64 = 1.5;

#[derive(Default)]
struct Errors {
    sum: f64,
    sum2: f64,
    n: f64,
}

impl Errors {
    fn add(&mut self, e: f64) {
        self.sum += e;
        self.sum2 += e * e;
        self.n += 1.0;
    }
    fn mean(&self) -> f64 {
        self.sum / self.n
    }
    fn std(&self) -> f64 {
        (self.sum2 / self.n - self.mean().powi(2)).sqrt()
    }
    /// Standard error of the mean (readings of different slots are independent: slots are
    /// 15 ms apart, the detector's memory is under 1 ms).
    fn se(&self) -> f64 {
        self.std() / self.n.sqrt()
    }
}

struct Outcome {
    locked_after_s: Option<f64>,
    settled: Errors,
    free: Errors,
    worst_time_error_s: f64,
}

/// Receiver time at which the beacon's clock reads `tb_s` (fixed point; the rate is within
/// 1e-3 of 1, so a few iterations reach f64 precision).
fn receiver_time(clock: &BeaconClock, tb_s: f64) -> f64 {
    let mut t = tb_s - clock.slot_phase_s;
    for _ in 0..5 {
        t += tb_s - clock.beacon_time_s(t);
    }
    t
}

fn run(seq: SlotSequence, clock: BeaconClock, seed: u64) -> Outcome {
    let mut twin = SampleTwin::new(seq, clock, NOISE_V_2MS, [[0.0; 3]; 3], seed).unwrap();
    let mut rx = LockedReceiver::new(seq);
    let mut locked_after_s = None;
    let (mut settled, mut free) = (Errors::default(), Errors::default());
    // Old receiver: per absolute beacon LED slot, the largest envelope over the free-running
    // slots that hold at least a 2 ms window of it (as the frame assembler takes the largest
    // slot envelope of a frame).
    let mut old: BTreeMap<u64, [f64; 3]> = BTreeMap::new();
    let slot_s = f64::from(SLOT_US) * 1e-6;
    let mid_of_window_s = (f64::from(SETTLE_US) + f64::from(SLOT_US - TAIL_US)) * 0.5e-6;
    let mut worst_time_error_s = 0.0f64;
    let n = (RUN_S * 4000.0) as usize;
    for _ in 0..n {
        let s = twin.next_sample(&AMPS);
        let out = rx.push(&s);
        if out.state == Some(LockState::Locked) && locked_after_s.is_none() {
            locked_after_s = Some(s.t_s);
        }
        if s.t_s < STATS_FROM_S {
            continue;
        }
        if let Some(m) = out.locked {
            assert_eq!(
                rx.lock().state(),
                LockState::Locked,
                "{clock:?}: lost at {} s",
                s.t_s
            );
            if m.slot < seq.leds() {
                for p in 0..3 {
                    settled.add(m.level_v[p][m.slot] - AMPS[p][m.slot]);
                }
                // The measurement's time against the middle of the settled window of the
                // beacon slot it belongs to (the nearest one of that LED).
                let frame_s = slot_s * seq.len() as f64;
                let tb = clock.beacon_time_s(m.time_s);
                let k = ((tb - m.slot as f64 * slot_s - mid_of_window_s) / frame_s).round();
                let truth = receiver_time(
                    &clock,
                    k * frame_s + m.slot as f64 * slot_s + mid_of_window_s,
                );
                worst_time_error_s = worst_time_error_s.max((m.time_s - truth).abs());
            }
        }
        if let Some(f) = out.free {
            for &(slot, count) in &f.beacon_slots {
                let led = (slot % seq.len() as u64) as usize;
                if count >= 8 && led < 2.min(seq.leds()) {
                    let e = old.entry(slot).or_insert([f64::NEG_INFINITY; 3]);
                    for p in 0..3 {
                        e[p] = e[p].max(f.envelope_v[p][led]);
                    }
                }
            }
        }
    }
    // Drop the last slots (a later free-running slot might still have raised them).
    let keep = old.len().saturating_sub(2);
    for (&slot, e) in old.iter().take(keep) {
        let led = (slot % seq.len() as u64) as usize;
        for p in 0..3 {
            free.add(e[p] - AMPS[p][led]);
        }
    }
    Outcome {
        locked_after_s,
        settled,
        free,
        worst_time_error_s,
    }
}

#[test]
fn locks_within_a_second_and_the_settled_mean_beats_the_largest_2_ms_mean() {
    let seq = SlotSequence::new(2, Multiplexing::Time);
    let frame_s = f64::from(seq.frame_us()) * 1e-6;
    let mut seed = 1;
    for p in [0.0, 0.27, 0.51, 0.83] {
        for e in [-150.0, 0.0, 150.0] {
            let clock = BeaconClock {
                slot_phase_s: p * frame_s,
                clock_error_ppm: e,
                clock_drift_ppm_per_s: DRIFT_PPM_PER_S,
            };
            seed += 1;
            let o = run(seq, clock, seed);
            let at = o
                .locked_after_s
                .unwrap_or_else(|| panic!("{clock:?}: no lock"));
            let (s, f) = (&o.settled, &o.free);
            println!(
                "phase {p:.2} frame, {e:+4.0} ppm: locked after {at:.3} s; settled mean {:+.3} \
                 ± {:.3} mV (n {}), largest 2 ms mean {:+.3} ± {:.3} mV (n {}); time error ≤ {:.3} ms",
                s.mean() * 1e3,
                s.std() * 1e3,
                s.n,
                f.mean() * 1e3,
                f.std() * 1e3,
                f.n,
                o.worst_time_error_s * 1e3
            );
            assert!(at <= 1.0, "{clock:?}: locked after {at} s");
            // White noise of density d averaged over T has σ = d/√T: 9 ms instead of 2 ms
            // gives √(2/9) = 0.47 of the 2 ms noise; the largest of a slot's few independent
            // 2 ms means has a smaller spread than one of them but sits above it, so compare
            // the RMS error about the truth, and ask for at least a third less.
            let rms = |x: &Errors| (x.std().powi(2) + x.mean().powi(2)).sqrt();
            assert!(rms(s) < 0.67 * rms(f), "rms {} vs {}", rms(s), rms(f));
            assert!(s.std() < f.std(), "std {} vs {}", s.std(), f.std());
            // No upward bias: the settled mean is within 3 standard errors of the truth, plus
            // a quarter count (0.2 mV) for the rounding of a 12-bit ADC dithered by noise only a
            // few counts wide. The largest 2 ms mean reads high beyond its own 3 standard errors.
            assert!(
                s.mean().abs() < 3.0 * s.se() + 0.2e-3,
                "settled bias {} (se {})",
                s.mean(),
                s.se()
            );
            assert!(
                f.mean() > 3.0 * f.se(),
                "free-running bias {} (se {})",
                f.mean(),
                f.se()
            );
            // The stamped time is the settled window's middle within the envelopes' lag
            // (under a millisecond: the settled window's tail margin).
            assert!(
                o.worst_time_error_s < f64::from(TAIL_US) * 1e-6,
                "{}",
                o.worst_time_error_s
            );
        }
    }
}

#[test]
fn three_led_beacon_locks_and_reads_every_led() {
    let seq = SlotSequence::new(3, Multiplexing::Time);
    let clock = BeaconClock {
        slot_phase_s: 0.037,
        clock_error_ppm: 90.0,
        clock_drift_ppm_per_s: -DRIFT_PPM_PER_S,
    };
    let o = run(seq, clock, 99);
    let at = o.locked_after_s.expect("no lock");
    println!(
        "three LEDs: locked after {at:.3} s, settled mean {:+.3} ± {:.3} mV (n {})",
        o.settled.mean() * 1e3,
        o.settled.std() * 1e3,
        o.settled.n
    );
    assert!(at <= 1.0, "locked after {at} s");
    // Three LEDs × three photodiodes per frame (60 ms) over the statistics' 3.5 s, less a frame.
    assert!(o.settled.n >= 9.0 * ((RUN_S - STATS_FROM_S) / 0.06 - 1.0).floor());
    assert!(o.settled.mean().abs() < 3.0 * o.settled.se() + 0.2e-3);
}

/// The dark slot gives every channel its level with no LED on (the demodulator offsets full
/// mode otherwise learns); an LED's slot reads amplitude + offset. The other LED's slot is no
/// dark reading for a channel: the band-passes leak (LED1's 15 kHz harmonic into 17 kHz).
#[test]
fn the_dark_slot_reads_each_channels_offset() {
    let seq = SlotSequence::new(2, Multiplexing::Time);
    let clock = BeaconClock {
        slot_phase_s: 0.021,
        clock_error_ppm: -80.0,
        clock_drift_ppm_per_s: DRIFT_PPM_PER_S,
    };
    // Offsets of a few tens of mV, different per channel (well above the noise: no clipping).
    let dark: [[f64; 3]; 3] =
        core::array::from_fn(|p| core::array::from_fn(|c| 0.02 + 0.004 * (3 * p + c) as f64));
    let mut twin = SampleTwin::new(seq, clock, NOISE_V_2MS, dark, 5).unwrap();
    let mut rx = LockedReceiver::new(seq);
    let mut sums: [[[Errors; 2]; 2]; 3] = Default::default();
    for _ in 0..(RUN_S * 4000.0) as usize {
        let s = twin.next_sample(&AMPS);
        let Some(m) = rx.push(&s).locked else {
            continue;
        };
        if s.t_s < STATS_FROM_S {
            continue;
        }
        for p in 0..3 {
            for c in 0..2 {
                let (truth, which) = if m.slot == seq.leds() {
                    (dark[p][c], 0)
                } else if m.slot == c {
                    (dark[p][c] + AMPS[p][c], 1)
                } else {
                    continue;
                };
                sums[p][c][which].add(m.level_v[p][c] - truth);
            }
        }
    }
    for p in 0..3 {
        for c in 0..2 {
            for e in &sums[p][c] {
                // One reading per 45 ms frame over the statistics' 2 s, less a frame.
                let frames = ((RUN_S - STATS_FROM_S) / 0.045 - 1.0).floor();
                assert!(e.n >= frames, "pd {p} LED {c}: {} readings", e.n);
                // Same bound as the amplitudes': 3 standard errors plus a quarter count.
                assert!(
                    e.mean().abs() < 3.0 * e.se() + 0.2e-3,
                    "pd {p} LED {c}: {}",
                    e.mean()
                );
            }
        }
    }
}
