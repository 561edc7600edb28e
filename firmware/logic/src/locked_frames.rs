//! Optical frames from the settled slots of a locked receiver ([`crate::lock_sampler`]): each
//! LED's amplitude is the mean of its channels over its slot's settled window, stamped with that
//! window's middle; each channel's dark level is its mean over the dark slot, where every LED is
//! off: the demodulator's offset (plus, on the hardware, the rectified noise floor of an unlit
//! envelope detector, docs/hardware/noise.md). The other LEDs' slots are not dark for a channel:
//! its band-pass passes part of them (LED1's 15 kHz third harmonic reaches the 17 kHz channel,
//! `crate::beacon::band_pass_gain`), so their mean would read that leak as an offset.
//!
//! The frame's time is the last LED's measurement time, and each LED's entry of
//! [`AssembledFrame::slot_end_us`] is its measurement time plus half a slot: the wire's
//! `slot_end_us` is read as "the LED was measured half a slot before this" by every consumer
//! (`inlock_core::full::config::led_time_offsets` takes the slot's middle), so a locked frame
//! reports the end of the 15 ms span centred on its settled window. The lock's own slot ends
//! lie earlier (the window sits late in the slot, after the front end's settling), and a
//! consumer given those would misplace each LED by that difference.

use crate::beacon::{SLOT_US, Slot, SlotSequence};
use crate::envelope::AssembledFrame;
use crate::pins::{ADC_COUNTS, ADC_VREF_V, ANALOG, ANALOG_CHANNELS, AnalogPin};
use crate::settled::SettledSlot;
use inlock_core::{MAX_LEDS, OpticalFrame, PD_COUNT};

/// Collects one beacon frame's settled slots of the `N` channels of a pin table
/// (`pins::ANALOG` by default, `pins::ANALOG_THREE_LEDS` for the three-LED beacon).
#[derive(Debug, Clone)]
pub struct LockedAssembler<const N: usize = ANALOG_CHANNELS> {
    seq: SlotSequence,
    pins: &'static [AnalogPin; N],
    amplitude_v: [f32; N],
    time_us: [u64; MAX_LEDS],
    /// Bit i: LED i's slot arrived in this frame.
    seen: u8,
    dark_sum_v: [f32; N],
    dark_slots: [u8; N],
    dark_v: [f32; N],
    dark_valid: bool,
}

impl LockedAssembler<ANALOG_CHANNELS> {
    /// Frames of the beacon `seq` from the two-LED board's channels ([`ANALOG`]; its LEDs
    /// capped to those two).
    pub fn new(seq: SlotSequence) -> LockedAssembler {
        LockedAssembler::with_pins(seq, &ANALOG)
    }
}

impl<const N: usize> LockedAssembler<N> {
    /// Frames of the beacon `seq` from the channels `pins` (its LEDs capped to those the pins
    /// demodulate).
    pub fn with_pins(seq: SlotSequence, pins: &'static [AnalogPin; N]) -> LockedAssembler<N> {
        LockedAssembler {
            seq,
            pins,
            amplitude_v: [0.0; N],
            time_us: [0; MAX_LEDS],
            seen: 0,
            dark_sum_v: [0.0; N],
            dark_slots: [0; N],
            dark_v: [0.0; N],
            dark_valid: false,
        }
    }

    /// Each channel's dark level of the last complete frame, V, in the pins' order (`None`
    /// before one).
    pub fn dark_v(&self) -> Option<[f32; N]> {
        self.dark_valid.then_some(self.dark_v)
    }

    /// The channels' pins.
    pub fn pins(&self) -> &'static [AnalogPin; N] {
        self.pins
    }

    /// Forgets the frame in progress (the lock was lost: its slots may be missing).
    pub fn restart(&mut self) {
        self.seen = 0;
        self.dark_sum_v = [0.0; N];
        self.dark_slots = [0; N];
    }

    /// LEDs a frame carries: the beacon's, as far as the pins demodulate them.
    fn leds(&self) -> usize {
        let demodulated = self.pins.iter().map(|p| p.led + 1).max().unwrap_or(0);
        self.seq.leds().min(demodulated).min(MAX_LEDS)
    }

    /// Adds a settled slot; returns the frame when its last LED's slot completes it (all LEDs
    /// seen since the frame's first slot).
    pub fn push(&mut self, s: &SettledSlot<N>) -> Option<AssembledFrame> {
        let volts_per_count = ADC_VREF_V / (ADC_COUNTS - 1) as f32;
        let leds = self.leds();
        if s.slot == 0 {
            self.seen = 0;
        }
        let dark = self.seq.slot(s.slot) == Slot::Dark;
        for (ch, pin) in self.pins.iter().enumerate() {
            let v = s.mean_counts[ch] * volts_per_count;
            if self.seq.is_on(s.slot, pin.led) {
                self.amplitude_v[ch] = v;
            } else if dark {
                self.dark_sum_v[ch] += v;
                self.dark_slots[ch] += 1;
            }
        }
        if s.slot < leds {
            self.seen |= 1 << s.slot;
            self.time_us[s.slot] = s.mid_us;
        }
        if s.slot + 1 == self.seq.len() {
            // The frame's last slot: its dark levels are complete.
            for ch in 0..N {
                if self.dark_slots[ch] > 0 {
                    self.dark_v[ch] = self.dark_sum_v[ch] / f32::from(self.dark_slots[ch]);
                }
            }
            self.dark_valid = self.dark_slots.iter().all(|&n| n > 0);
            self.dark_sum_v = [0.0; N];
            self.dark_slots = [0; N];
        }
        if s.slot + 1 != leds || self.seen != (1u8 << leds) - 1 {
            return None;
        }
        let mut amplitude_v = [[0.0f32; MAX_LEDS]; PD_COUNT];
        for (ch, pin) in self.pins.iter().enumerate() {
            if pin.led < leds {
                amplitude_v[pin.pd][pin.led] = self.amplitude_v[ch];
            }
        }
        // Measurement time + half a slot (see the module doc).
        let half_slot_us = u64::from(SLOT_US / 2);
        let mut time_us = [s.mid_us + half_slot_us; MAX_LEDS];
        for (t, &mid) in time_us.iter_mut().zip(&self.time_us[..leds]) {
            *t = mid + half_slot_us;
        }
        self.seen = 0;
        Some(AssembledFrame {
            frame: OpticalFrame {
                t_us: s.mid_us,
                amplitude_v,
                led_count: leds as u8,
            },
            slot_end_us: time_us,
            saturated: false,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::beacon::Multiplexing;

    fn slot(slot: usize, counts: [f32; ANALOG_CHANNELS], mid_us: u64) -> SettledSlot<6> {
        SettledSlot {
            slot,
            mean_counts: counts,
            samples: 36,
            mid_us,
        }
    }

    #[test]
    fn a_frame_per_beacon_frame_with_each_leds_time_and_the_dark_levels() {
        let mut a = LockedAssembler::new(SlotSequence::new(2, Multiplexing::Time));
        let v = ADC_VREF_V / (ADC_COUNTS - 1) as f32;
        // Channels in ANALOG order: (A,1) (A,2) (B,1) (B,2) (C,1) (C,2).
        let on1 = [1000.0, 10.0, 800.0, 12.0, 600.0, 14.0];
        let on2 = [20.0, 900.0, 22.0, 700.0, 24.0, 500.0];
        let dark = [30.0, 16.0, 32.0, 18.0, 34.0, 20.0];
        // A frame starting mid-way (only LED2's slot) gives nothing.
        assert_eq!(a.push(&slot(1, on2, 5_000)), None);
        assert_eq!(a.push(&slot(2, dark, 20_000)), None);
        assert_eq!(a.push(&slot(0, on1, 35_000)), None);
        let f = a.push(&slot(1, on2, 50_000)).expect("frame at LED2's slot");
        assert_eq!(f.frame.led_count, 2);
        assert_eq!(f.frame.t_us, 50_000);
        // Each LED's measurement time plus half a slot (the wire's slot-end convention).
        assert_eq!(f.slot_end_us[..2], [42_500, 57_500]);
        let offsets = inlock_core::full::config::led_time_offsets(f.frame.t_us, f.slot_end_us, 2);
        assert!((offsets[0] + 0.015).abs() < 1e-9, "{offsets:?}");
        assert_eq!(offsets[1], 0.0);
        for (ch, pin) in ANALOG.iter().enumerate() {
            let want = if pin.led == 0 { on1[ch] } else { on2[ch] };
            assert_eq!(f.frame.amplitude_v[pin.pd][pin.led], want * v);
        }
        assert_eq!(a.push(&slot(2, dark, 65_000)), None);
        let d = a.dark_v().expect("dark levels after the dark slot");
        for ch in 0..ANALOG_CHANNELS {
            // The dark slot's alone: the other LED's slot (where `on1` / `on2` put a leak of
            // 10 to 24 counts on the unlit channels) is not dark for the channel.
            let want = dark[ch] * v;
            assert!(
                (d[ch] - want).abs() <= 1e-6 * want,
                "ch {ch}: {} vs {want}",
                d[ch]
            );
        }
    }

    #[test]
    fn three_leds_on_nine_channels_make_one_frame_with_every_led() {
        use crate::pins::{ANALOG_THREE_LEDS, THREE_LED_CHANNELS};
        let seq = SlotSequence::new(3, Multiplexing::Time);
        let mut a = LockedAssembler::with_pins(seq, &ANALOG_THREE_LEDS);
        let v = ADC_VREF_V / (ADC_COUNTS - 1) as f32;
        // Slot i lights LED i: its channels read 1000 + 10·pd counts, the others 20 + ch.
        let counts = |slot: usize| -> [f32; THREE_LED_CHANNELS] {
            core::array::from_fn(|ch| {
                let pin = ANALOG_THREE_LEDS[ch];
                if pin.led == slot {
                    1000.0 + 10.0 * pin.pd as f32
                } else {
                    20.0 + ch as f32
                }
            })
        };
        let slot9 = |slot: usize, mid_us: u64| SettledSlot {
            slot,
            mean_counts: counts(slot),
            samples: 36,
            mid_us,
        };
        assert_eq!(a.push(&slot9(0, 10_000)), None);
        assert_eq!(a.push(&slot9(1, 25_000)), None);
        let f = a.push(&slot9(2, 40_000)).expect("frame at LED3's slot");
        assert_eq!(f.frame.led_count, 3);
        assert_eq!(f.frame.t_us, 40_000);
        assert_eq!(f.slot_end_us, [17_500, 32_500, 47_500]);
        for pd in 0..PD_COUNT {
            for led in 0..3 {
                let want = (1000.0 + 10.0 * pd as f32) * v;
                assert_eq!(f.frame.amplitude_v[pd][led], want, "pd {pd} led {led}");
            }
        }
        assert_eq!(a.dark_v(), None, "no dark slot yet");
        assert_eq!(a.push(&slot9(3, 55_000)), None);
        let d = a.dark_v().expect("dark levels after the dark slot");
        for (ch, dv) in d.iter().enumerate() {
            // The dark slot's 20 + ch counts.
            let want = (20.0 + ch as f32) * v;
            assert!((dv - want).abs() <= 1e-6 * want, "ch {ch}: {dv} vs {want}");
        }
    }

    #[test]
    fn a_missing_slot_gives_no_frame() {
        let mut a = LockedAssembler::new(SlotSequence::new(2, Multiplexing::Time));
        let c = [100.0; ANALOG_CHANNELS];
        assert_eq!(a.push(&slot(0, c, 0)), None);
        a.restart();
        assert_eq!(
            a.push(&slot(1, c, 15_000)),
            None,
            "LED1's slot was forgotten"
        );
        assert_eq!(a.push(&slot(0, c, 45_000)), None);
        assert!(a.push(&slot(1, c, 60_000)).is_some());
    }
}
