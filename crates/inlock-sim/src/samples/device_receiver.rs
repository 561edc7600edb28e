//! The device's receiver on the twin's samples, as `firmware/logic/src/app.rs` runs it: the
//! slot lock ([`LockedReceiver`], the firmware's split path) and, once it holds, one frame of
//! settled means per beacon frame (`LockedAssembler`); before that (and after a loss) the
//! free-running frames of the device's `FrameAssembler`.
//!
//! It needs nothing but the raw counts and their times, so [`replay`] runs it again on a
//! recording's `/inlock/adc_samples` blocks and must give the recording's frames bit for bit.

use super::locked_receiver::{CHANNELS, LockedReceiver, Output};
use super::receivers::TimedFrame;
use super::sample_twin::Sample;
use inlock_core::PD_COUNT;
use inlock_fw_logic::beacon::{BEACON_LEDS, SlotSequence};
use inlock_fw_logic::envelope::FrameAssembler;
use inlock_fw_logic::locked_frames::LockedAssembler;
use inlock_fw_logic::pins::ANALOG_THREE_LEDS;
use inlock_fw_logic::slot_lock::LockState;
use inlock_host::recording::AdcSamples;

/// The device's receiver.
#[derive(Debug)]
pub struct DeviceReceiver {
    rx: LockedReceiver,
    locked_frames: LockedAssembler<CHANNELS>,
    fallback: FrameAssembler,
    was_locked: bool,
    /// Receiver time at which the lock was first declared, s.
    pub locked_after_s: Option<f64>,
    /// Locked samples after the first lock that found the lock lost.
    pub losses: u32,
}

impl DeviceReceiver {
    /// The receiver of the beacon `seq`.
    pub fn new(seq: SlotSequence) -> DeviceReceiver {
        DeviceReceiver {
            rx: LockedReceiver::new(seq),
            locked_frames: LockedAssembler::with_pins(seq, &ANALOG_THREE_LEDS),
            fallback: FrameAssembler::new(seq.leds() as u8),
            was_locked: false,
            locked_after_s: None,
            losses: 0,
        }
    }

    /// The slot logic (its lock and status).
    pub fn slot_logic(&self) -> &LockedReceiver {
        &self.rx
    }

    /// Each channel's dark level of the last complete locked frame, V, in
    /// `pins::ANALOG_THREE_LEDS` order (what the status frame reports; `None` before one).
    pub fn dark_v(&self) -> Option<[f32; CHANNELS]> {
        self.locked_frames.dark_v()
    }

    /// Feeds one sample: the device's frame, if one ends here, and the slot logic's output
    /// (whose free-running slot the other receivers use too).
    pub fn push(&mut self, s: &Sample) -> (Option<TimedFrame>, Output) {
        let o = self.rx.push(s);
        let locked = o.state == Some(LockState::Locked);
        if locked && self.locked_after_s.is_none() {
            self.locked_after_s = Some(s.t_s);
        }
        if self.was_locked && !locked {
            self.losses += 1;
            self.locked_frames.restart();
        }
        self.was_locked = locked;
        let locked_frame = o
            .settled
            .and_then(|m| self.locked_frames.push(&m))
            .map(|f| (f.frame, f.slot_end_us));
        let mut frame = if locked { locked_frame } else { None };
        if let Some(free) = &o.free {
            let fallback = self.fallback.push(&free.result);
            if !locked {
                frame = fallback.map(|f| (f.frame, f.slot_end_us));
            }
        }
        (frame, o)
    }
}

/// Why recorded samples cannot be replayed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ReplayError {
    /// A block without the nine channels the receiver samples.
    #[error("sample block at {t0_us} µs has {channels} channels, the receiver samples {CHANNELS}")]
    Channels {
        /// The block's first sample time, µs.
        t0_us: u64,
        /// Its channels.
        channels: u8,
    },
}

/// The device's frames from a recording's raw sample blocks (channel `pd * 3 + led`).
pub fn replay(blocks: &[AdcSamples], seq: SlotSequence) -> Result<Vec<TimedFrame>, ReplayError> {
    let mut dev = DeviceReceiver::new(seq);
    let mut frames = Vec::new();
    for b in blocks {
        if usize::from(b.channels) != CHANNELS {
            return Err(ReplayError::Channels {
                t0_us: b.t0_us,
                channels: b.channels,
            });
        }
        for k in 0..b.samples() {
            let c = b.sample(k);
            let s = Sample {
                t_s: b.t_us(k) as f64 * 1e-6,
                raw: core::array::from_fn::<_, PD_COUNT, _>(|p| {
                    core::array::from_fn::<_, BEACON_LEDS, _>(|l| c[p * BEACON_LEDS + l])
                }),
                // Truth the device never sees (the free-running slot's diagnostics only).
                beacon_slot: 0,
            };
            frames.extend(dev.push(&s).0);
        }
    }
    Ok(frames)
}
