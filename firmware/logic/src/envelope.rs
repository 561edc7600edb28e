//! From ADC samples to optical frames (docs/model.md §2: each LED emits alternately for 15 ms; the
//! analog board gives one demodulated amplitude per photodiode and LED).
//!
//! Within each 15 ms LED slot every channel is sampled at a few kHz; the slot's *envelope* of a
//! channel is the largest mean over a short window of consecutive samples ([`WINDOW`]), which
//! ignores the demodulator's rise at the start of the LED's on-time and averages the ripple. The
//! frame's amplitude for photodiode p and LED i is the largest slot envelope of channel (p, i) over
//! the frame's slots. A frame spans as many slots as one beacon frame ([`SlotSequence::len`]:
//! each LED's slot and the dark slot), so every LED's 15 ms on-window lies in it, at least half
//! of it in one receiver slot, far more than the window: no phase lock to the beacon is needed,
//! and each LED's channel is taken from a slot of the frame that lit it. A frame of fewer slots
//! than the beacon's would miss some LED's window in a share of the frames.
//!
//! The channels are those of a pin table: [`ANALOG`] (six, two LEDs) by default,
//! `pins::ANALOG_THREE_LEDS` (nine) for the three-LED beacon.

use crate::beacon::SlotSequence;
use crate::pins::{ADC_COUNTS, ADC_VREF_V, ANALOG, ANALOG_CHANNELS, AnalogPin};
use inlock_core::{MAX_LEDS, OpticalFrame, PD_COUNT};

/// Samples averaged for the envelope (2 ms at the 4 kHz per-channel rate).
pub const WINDOW: usize = 8;
/// Raw counts at or above which a sample is saturated (12-bit full scale 4095, less 4 counts of
/// noise so a clipped signal is recognised even when it dithers below the top code).
pub const SATURATION_COUNTS: u16 = 4091;

/// One finished LED slot of `N` channels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlotResult<const N: usize = ANALOG_CHANNELS> {
    /// End of the slot, µs since start.
    pub end_us: u64,
    /// Envelope of each channel over the slot, V, in the pin table's order.
    pub envelope_v: [f32; N],
    /// Samples at or above [`SATURATION_COUNTS`] per channel.
    pub saturated: [u16; N],
    /// Samples taken in the slot.
    pub samples: u32,
}

/// Accumulates one slot's samples of `N` channels (see the module doc).
#[derive(Debug, Clone)]
pub struct SlotEnvelope<const N: usize = ANALOG_CHANNELS> {
    window: [[u16; WINDOW]; N],
    sum: [u32; N],
    best_sum: [u32; N],
    saturated: [u16; N],
    samples: u32,
}

impl<const N: usize> Default for SlotEnvelope<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> SlotEnvelope<N> {
    /// An empty slot.
    pub const fn new() -> Self {
        SlotEnvelope {
            window: [[0; WINDOW]; N],
            sum: [0; N],
            best_sum: [0; N],
            saturated: [0; N],
            samples: 0,
        }
    }

    /// Adds one sample of every channel, raw 12-bit counts in the pin table's order.
    pub fn push(&mut self, raw: [u16; N]) {
        let slot = self.samples as usize % WINDOW;
        for (ch, &v) in raw.iter().enumerate() {
            let v = v.min((ADC_COUNTS - 1) as u16);
            self.sum[ch] = self.sum[ch] - u32::from(self.window[ch][slot]) + u32::from(v);
            self.window[ch][slot] = v;
            if v >= SATURATION_COUNTS {
                self.saturated[ch] = self.saturated[ch].saturating_add(1);
            }
        }
        self.samples = self.samples.saturating_add(1);
        if self.samples as usize >= WINDOW {
            for ch in 0..N {
                self.best_sum[ch] = self.best_sum[ch].max(self.sum[ch]);
            }
        }
    }

    /// Ends the slot at `end_us` and starts a new one.
    pub fn finish(&mut self, end_us: u64) -> SlotResult<N> {
        // A slot shorter than the window (only after a stall) uses the mean of what it has.
        let (sums, n) = if self.samples as usize >= WINDOW {
            (self.best_sum, WINDOW as u32)
        } else {
            (self.sum, self.samples.max(1))
        };
        let volts_per_count = ADC_VREF_V / (ADC_COUNTS - 1) as f32;
        let mut envelope_v = [0.0f32; N];
        for ch in 0..N {
            envelope_v[ch] = sums[ch] as f32 / n as f32 * volts_per_count;
        }
        let result = SlotResult {
            end_us,
            envelope_v,
            saturated: self.saturated,
            samples: self.samples,
        };
        *self = SlotEnvelope::new();
        result
    }
}

/// An assembled optical frame with what the wire carries beside it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AssembledFrame {
    /// The estimator's input.
    pub frame: OpticalFrame,
    /// End of the slot where each LED's amplitude was found, µs.
    pub slot_end_us: [u64; MAX_LEDS],
    /// Some channel of the frame reached full scale.
    pub saturated: bool,
}

/// Collects one beacon frame's worth of slots of the `N` channels of a pin table into one
/// optical frame (see the module doc).
#[derive(Debug, Clone)]
pub struct FrameAssembler<const N: usize = ANALOG_CHANNELS> {
    pins: &'static [AnalogPin; N],
    /// Slots per frame: the beacon frame's.
    slots_per_frame: u8,
    /// LEDs a frame carries: the beacon's, as far as the pins demodulate them.
    leds: u8,
    slots: u8,
    best_v: [f32; N],
    best_end_us: [u64; N],
    saturated: bool,
}

impl FrameAssembler<ANALOG_CHANNELS> {
    /// Frames of the two-LED board's channels ([`ANALOG`]) over the frame of the beacon of
    /// `led_count` LEDs (time multiplexing with its dark slot, `lock_sampler::sequence`: three
    /// slots for two LEDs, four for three); the six channels carry at most two LEDs.
    pub fn new(led_count: u8) -> Self {
        FrameAssembler::with_pins(crate::lock_sampler::sequence(led_count), &ANALOG)
    }
}

impl<const N: usize> FrameAssembler<N> {
    /// Frames over one frame of the beacon `seq` from the channels `pins` (raw samples in that
    /// order).
    pub fn with_pins(seq: SlotSequence, pins: &'static [AnalogPin; N]) -> Self {
        let demodulated = pins.iter().map(|p| p.led + 1).max().unwrap_or(1);
        let leds = seq.leds().min(demodulated).clamp(1, MAX_LEDS);
        FrameAssembler {
            pins,
            // A sequence is at most `beacon::MAX_SEQUENCE` slots long.
            slots_per_frame: seq.len() as u8,
            leds: leds as u8,
            slots: 0,
            best_v: [0.0; N],
            best_end_us: [0; N],
            saturated: false,
        }
    }

    /// Slots per frame.
    pub fn slots_per_frame(&self) -> u8 {
        self.slots_per_frame
    }

    /// LEDs per frame.
    pub fn leds(&self) -> u8 {
        self.leds
    }

    /// Adds a slot; returns the frame when it completes one.
    pub fn push(&mut self, slot: &SlotResult<N>) -> Option<AssembledFrame> {
        for ch in 0..N {
            if self.slots == 0 || slot.envelope_v[ch] > self.best_v[ch] {
                self.best_v[ch] = slot.envelope_v[ch];
                self.best_end_us[ch] = slot.end_us;
            }
            if slot.saturated[ch] > 0 {
                self.saturated = true;
            }
        }
        self.slots += 1;
        if self.slots < self.slots_per_frame {
            return None;
        }
        let mut amplitude_v = [[0.0f32; MAX_LEDS]; PD_COUNT];
        let mut slot_end_us = [slot.end_us; MAX_LEDS];
        for (ch, pin) in self.pins.iter().enumerate() {
            if usize::from(self.leds) > pin.led {
                amplitude_v[pin.pd][pin.led] = self.best_v[ch];
                // Photodiode A's channel times each LED's slot.
                if pin.pd == 0 {
                    slot_end_us[pin.led] = self.best_end_us[ch];
                }
            }
        }
        let out = AssembledFrame {
            frame: OpticalFrame {
                t_us: slot.end_us,
                amplitude_v,
                led_count: self.leds,
            },
            slot_end_us,
            saturated: self.saturated,
        };
        self.slots = 0;
        self.saturated = false;
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const V_PER_COUNT: f32 = 3.3 / 4095.0;

    fn counts(v: f32) -> u16 {
        (v / V_PER_COUNT).round() as u16
    }

    /// Samples of one slot where the channels of `led` follow a first-order rise to `level_v`
    /// and the other LED's channels stay at a small offset.
    fn slot(env: &mut SlotEnvelope, led: usize, level_v: [f32; 3], n: usize) {
        for k in 0..n {
            let rise = 1.0 - (-(k as f32) / 4.0).exp(); // τ = 4 samples = 1 ms
            let mut raw = [0u16; ANALOG_CHANNELS];
            for (ch, pin) in ANALOG.iter().enumerate() {
                let v = if pin.led == led {
                    level_v[pin.pd] * rise
                } else {
                    0.01
                };
                // ±2 counts of alternating ripple, as the demodulator leaves.
                let ripple: i32 = if k % 2 == 0 { 2 } else { -2 };
                raw[ch] = (i32::from(counts(v)) + ripple).clamp(0, 4095) as u16;
            }
            env.push(raw);
        }
    }

    #[test]
    fn envelope_finds_the_settled_level_despite_rise_and_ripple() {
        let mut env = SlotEnvelope::new();
        slot(&mut env, 0, [1.2, 0.8, 0.5], 60);
        let r = env.finish(15_000);
        assert_eq!(r.samples, 60);
        for (ch, pin) in ANALOG.iter().enumerate() {
            let want = if pin.led == 0 {
                [1.2, 0.8, 0.5][pin.pd]
            } else {
                0.01
            };
            // A window of 8 alternating ±2 ripple averages to 0; rounding to counts leaves
            // ±0.5 count (0.4 mV) and the rise's tail after 52 samples is e^-13 of the level.
            assert!(
                (r.envelope_v[ch] - want).abs() < 2.0 * V_PER_COUNT,
                "ch {ch}: {}",
                r.envelope_v[ch]
            );
        }
        assert_eq!(r.saturated, [0; 6]);
        // finish() starts a fresh slot.
        assert_eq!(env.finish(30_000).samples, 0);
    }

    #[test]
    #[allow(clippy::needless_range_loop)] // pd/led index two tables at once
    fn frame_takes_each_leds_channel_from_its_own_slot() {
        let mut env = SlotEnvelope::new();
        let mut asm = FrameAssembler::new(2);
        assert_eq!(asm.slots_per_frame(), 3, "LED1, LED2 and the dark slot");
        slot(&mut env, 0, [1.0, 0.9, 0.8], 60);
        assert!(asm.push(&env.finish(15_000)).is_none());
        slot(&mut env, 1, [0.7, 0.6, 0.5], 60);
        assert!(asm.push(&env.finish(30_000)).is_none());
        slot(&mut env, 2, [0.0; 3], 60);
        let f = asm
            .push(&env.finish(45_000))
            .expect("a beacon frame's three slots make a frame");
        assert_eq!(f.frame.t_us, 45_000);
        assert_eq!(f.frame.led_count, 2);
        assert_eq!(f.slot_end_us[0], 15_000);
        assert_eq!(f.slot_end_us[1], 30_000);
        let want = [[1.0, 0.7], [0.9, 0.6], [0.8, 0.5]];
        for pd in 0..3 {
            for led in 0..2 {
                assert!(
                    (f.frame.amplitude_v[pd][led] - want[pd][led]).abs() < 0.002,
                    "{pd} {led}"
                );
            }
            assert_eq!(f.frame.amplitude_v[pd][2], 0.0, "no third LED channel");
        }
        assert!(!f.saturated);
    }

    #[test]
    fn beacon_out_of_phase_with_the_slots_still_gives_the_level() {
        // The beacon's LED1 window straddles our slot boundary: 20 samples at the end of slot 1,
        // 40 at the start of slot 2. Each frame still reports LED1's level.
        let mut env = SlotEnvelope::new();
        let mut asm = FrameAssembler::new(2);
        for _ in 0..40 {
            env.push([counts(0.01); 6]);
        }
        slot(&mut env, 0, [1.0, 1.0, 1.0], 20);
        assert!(asm.push(&env.finish(15_000)).is_none());
        slot(&mut env, 0, [1.0, 1.0, 1.0], 40);
        assert!(asm.push(&env.finish(30_000)).is_none());
        slot(&mut env, 1, [1.0, 1.0, 1.0], 60);
        let f = asm.push(&env.finish(45_000)).unwrap();
        assert!((f.frame.amplitude_v[0][0] - 1.0).abs() < 0.002);
        assert_eq!(
            f.slot_end_us[0], 30_000,
            "the fuller part of the window is in slot 2"
        );
    }

    #[test]
    fn saturation_is_counted_and_flagged() {
        let mut env = SlotEnvelope::new();
        let mut asm = FrameAssembler::new(2);
        for _ in 0..30 {
            env.push([4095, 100, 100, 100, 100, 100]);
        }
        let r = env.finish(15_000);
        assert_eq!(r.saturated, [30, 0, 0, 0, 0, 0]);
        assert!(asm.push(&r).is_none());
        assert!(asm.push(&env.finish(30_000)).is_none());
        let f = asm.push(&env.finish(45_000)).unwrap();
        assert!(f.saturated);
        assert!((f.frame.amplitude_v[0][0] - 3.3).abs() < 1e-3);
        // The next frame starts clean.
        env.push([100; 6]);
        asm.push(&env.finish(60_000));
        asm.push(&env.finish(75_000));
        assert!(!asm.push(&env.finish(90_000)).unwrap().saturated);
    }

    #[test]
    fn short_slot_uses_the_mean_of_what_it_has() {
        let mut env = SlotEnvelope::new();
        env.push([1000; 6]);
        env.push([3000; 6]);
        let r = env.finish(1);
        assert!((r.envelope_v[0] - 2000.0 * V_PER_COUNT).abs() < 1e-4);
        assert_eq!(r.samples, 2);
    }

    /// A time-multiplexed beacon (its slot sequence with the dark slot) whose frame starts
    /// `phase_us` before receiver time 0, seen through first-order envelopes (τ = 1 ms) and
    /// sampled at 4 kHz by the free-running receiver on the channels `pins`; LED l's channel
    /// of photodiode p settles at `level_v(p, l)`, 0.01 V while its LED is off. Returns the
    /// frames with, per frame, each LED's lit interval(s) of beacon time mapped to receiver µs.
    fn free_running<const N: usize>(
        leds: u8,
        pins: &'static [AnalogPin; N],
        asm: &mut FrameAssembler<N>,
        phase_us: u64,
        frames: usize,
    ) -> std::vec::Vec<AssembledFrame> {
        let seq = crate::lock_sampler::sequence(leds);
        let slot_us = u64::from(crate::beacon::SLOT_US);
        let mut sampler = crate::app::SlotSampler::<N>::new();
        let mut env = [0.01f64; N];
        let decay = (-250.0f64 / 1000.0).exp();
        let mut out = std::vec::Vec::new();
        let mut t_us = 0u64;
        while out.len() < frames {
            t_us += 250;
            // The LED lit during the sample interval just ended (slot edges fall on the
            // 250 µs grid only for some phases; the interval's middle decides).
            let beacon_slot = ((t_us - 125 + phase_us) / slot_us) as usize;
            let mut raw = [0u16; N];
            for (ch, pin) in pins.iter().enumerate() {
                let target = if seq.is_on(beacon_slot, pin.led) {
                    level_v(pin.pd, pin.led)
                } else {
                    0.01
                };
                env[ch] = target + (env[ch] - target) * decay;
                raw[ch] = counts(env[ch] as f32);
            }
            if let Some(r) = sampler.on_sample(raw, t_us) {
                out.extend(asm.push(&r));
            }
        }
        out
    }

    fn level_v(pd: usize, led: usize) -> f64 {
        [1.2, 0.5, 0.8][led] * (1.0 - 0.15 * pd as f64)
    }

    /// Every frame carries every LED it can at its settled level, and the slot it reports
    /// for LED l overlaps LED l's on-window of the beacon.
    fn check_every_led_in_every_frame<const N: usize>(
        leds: u8,
        pins: &'static [AnalogPin; N],
        asm: &mut FrameAssembler<N>,
        want_leds: usize,
    ) {
        let seq = crate::lock_sampler::sequence(leds);
        let slot_us = u64::from(crate::beacon::SLOT_US);
        let frame_us = u64::from(seq.frame_us());
        // Phases across the whole beacon frame, on and off the 250 µs sample grid.
        for phase_us in (0..frame_us).step_by(2_125) {
            // The first frame may start before the envelopes have risen: skipped.
            let frames = free_running(leds, pins, asm, phase_us, 20);
            for f in &frames[1..] {
                assert_eq!(usize::from(f.frame.led_count), want_leds);
                assert_eq!(f.frame.t_us % slot_us, 0);
                for led in 0..want_leds {
                    for pd in 0..PD_COUNT {
                        let want = level_v(pd, led) as f32;
                        let got = f.frame.amplitude_v[pd][led];
                        // At least half of the LED's 15 ms (30 samples) lies in one receiver
                        // slot: the best 8-sample window ends ≥ 22 samples (5.5 τ) into the
                        // rise, e^-5.5 = 0.4 % low, plus half a count of rounding.
                        assert!(
                            (got - want).abs() <= 0.005 * want + V_PER_COUNT,
                            "{leds} LEDs, phase {phase_us} µs, frame at {}: pd {pd} LED{} \
                             reads {got} V, not {want} V",
                            f.frame.t_us,
                            led + 1
                        );
                    }
                    // The reported slot [end − 15 ms, end) overlaps the LED's on-window
                    // [start, start + 15 ms) of receiver time, start = (k·len + led)·15 ms − φ.
                    let end = f.slot_end_us[led];
                    let overlaps = (0..=f.frame.t_us / frame_us + 1).any(|k| {
                        let start = (k * frame_us + led as u64 * slot_us) as i64 - phase_us as i64;
                        let (a, b) = ((end - slot_us) as i64, end as i64);
                        a < start + slot_us as i64 && start < b
                    });
                    assert!(overlaps, "phase {phase_us}: LED{} stamped {end}", led + 1);
                }
            }
        }
    }

    #[test]
    fn three_led_beacon_free_running_every_led_in_every_frame_on_nine_channels() {
        use crate::pins::ANALOG_THREE_LEDS;
        let mut asm =
            FrameAssembler::with_pins(crate::lock_sampler::sequence(3), &ANALOG_THREE_LEDS);
        assert_eq!(
            asm.slots_per_frame(),
            4,
            "LED1, LED2, LED3 and the dark slot"
        );
        check_every_led_in_every_frame(3, &ANALOG_THREE_LEDS, &mut asm, 3);
    }

    #[test]
    fn three_led_beacon_on_the_six_channel_board_gives_both_its_leds_in_every_frame() {
        let mut asm = FrameAssembler::new(3);
        assert_eq!(asm.slots_per_frame(), 4);
        check_every_led_in_every_frame(3, &ANALOG, &mut asm, 2);
    }

    #[test]
    fn two_led_beacon_free_running_every_led_in_every_frame() {
        // The two-LED beacon's frame is LED1, LED2, dark: 45 ms.
        let mut asm = FrameAssembler::new(2);
        check_every_led_in_every_frame(2, &ANALOG, &mut asm, 2);
    }
}
