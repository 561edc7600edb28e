//! Three receivers on the same samples, each turning them into optical frames with the times
//! the wire carries (`slot_end_us`: each LED's measurement time plus half a slot, the consumers'
//! convention, see `inlock_fw_logic::locked_frames`):
//!
//! - **locked**, the device as `firmware/logic/src/app.rs` runs it ([`DeviceReceiver`]: the
//!   slot lock, settled frames once it holds, free-running frames before).
//! - **synchronised**: the same settled means with the true beacon phase handed to the
//!   receiver (the slot and settled window of every sample from the beacon's clock), the
//!   reference a perfect lock would reach.
//! - **free-running**: the old receiver, the largest 2 ms mean of each 15 ms slot
//!   (`SlotEnvelope`), the largest of each channel over one beacon frame's slots (so that every
//!   frame holds each LED's slot whatever the phase), stamped with the fixed schedule of a
//!   synchronised beacon (LED i in slot i of the frame).

use super::beacon_clock::BeaconClock;
use super::device_receiver::DeviceReceiver;
use super::locked_receiver::{CHANNELS, LockedReceiver};
use super::sample_twin::Sample;
use inlock_core::{MAX_LEDS, OpticalFrame, PD_COUNT};
use inlock_fw_logic::beacon::{SLOT_US, SlotSequence};
use inlock_fw_logic::envelope::SlotResult;
use inlock_fw_logic::locked_frames::LockedAssembler;
use inlock_fw_logic::pins::{ANALOG, ANALOG_THREE_LEDS};
use inlock_fw_logic::settled::SettledAverage;
use inlock_fw_logic::slot_lock::{LockState, SETTLE_US, SampleInfo, TAIL_US};

/// An optical frame and the wire's `slot_end_us` beside it.
pub type TimedFrame = (OpticalFrame, [u64; MAX_LEDS]);

/// What one sample gave each receiver.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Frames {
    /// The device's frame (locked or, before the lock, free-running).
    pub locked: Option<TimedFrame>,
    /// The frame at the true phase.
    pub synchronised: Option<TimedFrame>,
    /// The old receiver's frame.
    pub free_running: Option<TimedFrame>,
}

/// The old receiver's frames: the largest slot envelope per channel over `slots` slots.
#[derive(Debug, Clone)]
struct FreeFrames {
    leds: usize,
    slots: usize,
    seen: usize,
    best_v: [[f32; MAX_LEDS]; PD_COUNT],
}

impl FreeFrames {
    fn push(&mut self, r: &SlotResult) -> Option<TimedFrame> {
        for (ch, pin) in ANALOG.iter().enumerate() {
            let b = &mut self.best_v[pin.pd][pin.led];
            if self.seen == 0 || r.envelope_v[ch] > *b {
                *b = r.envelope_v[ch];
            }
        }
        self.seen += 1;
        if self.seen < self.slots {
            return None;
        }
        self.seen = 0;
        let mut amplitude_v = [[0.0f32; MAX_LEDS]; PD_COUNT];
        for (row, best) in amplitude_v.iter_mut().zip(&self.best_v) {
            row[..self.leds].copy_from_slice(&best[..self.leds]);
        }
        let slot = u64::from(SLOT_US);
        let mut ends = [r.end_us; MAX_LEDS];
        for (i, e) in ends.iter_mut().enumerate().take(self.leds) {
            *e = r.end_us - (self.slots - 1 - i) as u64 * slot;
        }
        Some((
            OpticalFrame {
                t_us: r.end_us,
                amplitude_v,
                led_count: self.leds as u8,
            },
            ends,
        ))
    }
}

/// The three receivers.
#[derive(Debug)]
pub struct Receivers {
    seq: SlotSequence,
    clock: BeaconClock,
    device: DeviceReceiver,
    oracle: SettledAverage<CHANNELS>,
    oracle_frames: LockedAssembler<CHANNELS>,
    free: FreeFrames,
    /// The beacon slot the run started in (the front end was still dark before the run: that
    /// slot gives the synchronised receiver no settled reading), and whether it has ended.
    first_slot: Option<u64>,
    started: bool,
}

impl Receivers {
    /// Receivers of the beacon `seq` running on `clock` (the truth the synchronised one uses).
    pub fn new(seq: SlotSequence, clock: BeaconClock) -> Receivers {
        let leds = seq.leds().min(2);
        Receivers {
            seq,
            clock,
            device: DeviceReceiver::new(seq),
            oracle: SettledAverage::new(),
            oracle_frames: LockedAssembler::with_pins(seq, &ANALOG_THREE_LEDS),
            free: FreeFrames {
                leds,
                slots: seq.len(),
                seen: 0,
                best_v: [[0.0; MAX_LEDS]; PD_COUNT],
            },
            first_slot: None,
            started: false,
        }
    }

    /// The device's slot logic (its lock and status).
    pub fn device(&self) -> &LockedReceiver {
        self.device.slot_logic()
    }

    /// Receiver time at which the device's lock was first declared, s.
    pub fn locked_after_s(&self) -> Option<f64> {
        self.device.locked_after_s
    }

    /// Times the device's lock was lost after it was first declared.
    pub fn losses(&self) -> u32 {
        self.device.losses
    }

    /// Feeds one sample to all three.
    pub fn push(&mut self, s: &Sample) -> Frames {
        let raw: [u16; CHANNELS] =
            core::array::from_fn(|i| s.raw[ANALOG_THREE_LEDS[i].pd][ANALOG_THREE_LEDS[i].led]);
        let now_us = (s.t_s * 1e6).round() as u64;
        let mut out = Frames::default();

        // The device.
        let (frame, o) = self.device.push(s);
        out.locked = frame;
        if let Some(free) = &o.free {
            out.free_running = self.free.push(&free.result);
        }

        // The true phase: the sample's slot and place in it from the beacon's clock, from the
        // first slot that began within the run.
        if self.oracle_started(s.beacon_slot) {
            out.synchronised = self.synchronised(s, &raw, now_us);
        }
        out
    }

    fn oracle_started(&mut self, slot: u64) -> bool {
        if !self.started {
            let first = *self.first_slot.get_or_insert(slot);
            self.started = slot != first;
        }
        self.started
    }

    fn synchronised(
        &mut self,
        s: &Sample,
        raw: &[u16; CHANNELS],
        now_us: u64,
    ) -> Option<TimedFrame> {
        let slot_s = f64::from(SLOT_US) * 1e-6;
        let tb = self.clock.beacon_time_s(s.t_s);
        let in_slot_us = (tb - (tb / slot_s).floor() * slot_s) * 1e6;
        let info = SampleInfo {
            state: LockState::Locked,
            slot: Some((s.beacon_slot % self.seq.len() as u64) as usize),
            settled: (f64::from(SETTLE_US)..f64::from(SLOT_US - TAIL_US)).contains(&in_slot_us),
        };
        self.oracle
            .push(raw, &info, now_us)
            .and_then(|m| self.oracle_frames.push(&m))
            .map(|f| (f.frame, f.slot_end_us))
    }
}
