//! The receiver's slot logic on the twin's samples, the device's own code and split: the sample
//! side (`inlock_fw_logic::lock_sampler::LockSampler`: the lock's fold and the settled means, as
//! in the sample interrupt) hands each finished frame through a `handoff` mailbox to the
//! frame-end step (`LockLoop::step` via `run_lock_step`, as in the main loop), whose correction
//! comes back through a second mailbox and is applied before the next sample
//! (`take_correction`), as `firmware/logic/src/app.rs` and the Teensy's `main.rs` do. The twin
//! runs the frame-end step at once (the device runs it within a few milliseconds: a correction
//! is a phase offset, valid whenever applied). The channels are the three-LED board's nine
//! (`pins::ANALOG_THREE_LEDS`); a two-LED beacon leaves LED3's channels dark.
//!
//! Beside it, for comparison, the free-running receiver's largest-2-ms-mean envelope per 15 ms
//! slot (`inlock_fw_logic::envelope`, two LEDs: the six channels of `pins::ANALOG`).

use super::front_end::counts_v;
use super::sample_twin::Sample;
use inlock_core::PD_COUNT;
use inlock_fw_logic::beacon::{BEACON_LEDS, SLOT_US, SlotSequence};
use inlock_fw_logic::envelope::{SlotEnvelope, SlotResult};
use inlock_fw_logic::handoff::{Handoff, Receiver, Sender};
use inlock_fw_logic::lock_sampler::{
    LockMail, LockSampler, LockStatus, MIN_CONTRAST_V, replay_sample,
};
use inlock_fw_logic::pins::{ANALOG, ANALOG_CHANNELS, ANALOG_THREE_LEDS, THREE_LED_CHANNELS};
use inlock_fw_logic::settled::SettledSlot;
use inlock_fw_logic::slot_lock::{Correction, LockFrame, LockLoop, LockState, SAMPLE_US, SlotLock};

/// Channels the lock's receiver averages: every photodiode × every beacon LED.
pub const CHANNELS: usize = THREE_LED_CHANNELS;

/// One slot's settled mean.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LockedSlot {
    /// Sequence slot (0 = LED1; `seq.leds()` is the dark slot).
    pub slot: usize,
    /// Mean per photodiode and LED channel, V.
    pub level_v: [[f64; BEACON_LEDS]; PD_COUNT],
    /// Samples averaged.
    pub samples: u32,
    /// Receiver time of the measurement (middle of the averaged samples), s.
    pub time_s: f64,
}

impl LockedSlot {
    fn of(m: &SettledSlot<CHANNELS>) -> LockedSlot {
        LockedSlot {
            slot: m.slot,
            level_v: core::array::from_fn(|p| {
                core::array::from_fn(|l| {
                    let ch = ANALOG_THREE_LEDS
                        .iter()
                        .position(|pin| pin.pd == p && pin.led == l)
                        .expect("nine channels: one per photodiode and LED");
                    counts_v(f64::from(m.mean_counts[ch]))
                })
            }),
            samples: m.samples,
            time_s: m.mid_us as f64 * 1e-6,
        }
    }
}

/// One free-running 15 ms slot of the old receiver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FreeSlot {
    /// Largest 2 ms mean per photodiode and LED (LED1, LED2), V.
    pub envelope_v: [[f64; 2]; PD_COUNT],
    /// Beacon slots (absolute, truth) seen in the slot's samples, with their sample counts.
    pub beacon_slots: [(u64, u32); 3],
    /// The slot as the firmware's envelope gives it.
    pub result: SlotResult,
}

/// What one sample produced.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Output {
    /// The lock's state after the sample.
    pub state: Option<LockState>,
    /// A settled slot that just ended.
    pub locked: Option<LockedSlot>,
    /// The same, as the firmware hands it on (raw means, `pins::ANALOG_THREE_LEDS` order).
    pub settled: Option<SettledSlot<CHANNELS>>,
    /// A free-running slot that just ended.
    pub free: Option<FreeSlot>,
}

/// The device's two mailboxes, one pair per receiver. `Handoff::split` wants a `'static`
/// mailbox (on the device they are statics); a twin receiver leaks its pair (a few kB).
struct Mailboxes {
    frames_tx: Sender<LockFrame>,
    frames_rx: Receiver<LockFrame>,
    corr_tx: Sender<Correction>,
    corr_rx: Receiver<Correction>,
}

impl core::fmt::Debug for Mailboxes {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("Mailboxes")
    }
}

impl Mailboxes {
    fn new() -> Mailboxes {
        let frames: &'static Handoff<LockFrame> =
            Box::leak(Box::new(Handoff::new(LockFrame::new())));
        let corr: &'static Handoff<Correction> =
            Box::leak(Box::new(Handoff::new(Correction::None)));
        let (frames_tx, frames_rx) = frames.split().expect("a fresh mailbox");
        let (corr_tx, corr_rx) = corr.split().expect("a fresh mailbox");
        Mailboxes {
            frames_tx,
            frames_rx,
            corr_tx,
            corr_rx,
        }
    }
}

/// Both receivers side by side.
#[derive(Debug)]
pub struct LockedReceiver {
    sampler: LockSampler<CHANNELS>,
    ctl: LockLoop,
    mail: Mailboxes,
    free: SlotEnvelope,
    free_slots: [(u64, u32); 3],
    samples: u64,
    /// Frames the sample side could not hand out (the previous one not yet taken).
    pub frames_skipped: u32,
}

impl LockedReceiver {
    /// Receivers for the beacon `seq` (time multiplexing, `seq.leds()` LEDs).
    pub fn new(seq: SlotSequence) -> LockedReceiver {
        let led_count = seq.leds() as u8;
        let sampler = LockSampler::with_pins(led_count, &ANALOG_THREE_LEDS);
        LockedReceiver {
            ctl: LockLoop::new(sampler.lock().sequence(), MIN_CONTRAST_V),
            sampler,
            mail: Mailboxes::new(),
            free: SlotEnvelope::new(),
            free_slots: [(u64::MAX, 0); 3],
            samples: 0,
            frames_skipped: 0,
        }
    }

    /// The lock.
    pub fn lock(&self) -> &SlotLock {
        self.sampler.lock()
    }

    /// The lock's state, phase and clock ratio, as the device's status reports them.
    pub fn status(&self) -> LockStatus {
        self.sampler.status()
    }

    /// Feeds one sample.
    pub fn push(&mut self, s: &Sample) -> Output {
        let raw: [u16; CHANNELS] =
            core::array::from_fn(|i| s.raw[ANALOG_THREE_LEDS[i].pd][ANALOG_THREE_LEDS[i].led]);
        let now_us = (s.t_s * 1e6).round() as u64;
        // The interrupt (the waiting correction, the fold, a due frame handed out), then the
        // main loop's frame-end step on a handed-out frame.
        let mut mail = LockMail {
            frames_tx: &mut self.mail.frames_tx,
            frames_rx: &mut self.mail.frames_rx,
            corrections_tx: &mut self.mail.corr_tx,
            corrections_rx: &mut self.mail.corr_rx,
        };
        let (out, skipped) =
            replay_sample(&mut self.sampler, &mut self.ctl, &mut mail, &raw, now_us);
        self.frames_skipped += u32::from(skipped);

        let old: [u16; ANALOG_CHANNELS] =
            core::array::from_fn(|i| s.raw[ANALOG[i].pd][ANALOG[i].led]);
        self.free.push(old);
        if let Some(e) = self.free_slots.iter_mut().find(|e| e.0 == s.beacon_slot) {
            e.1 += 1;
        } else if let Some(e) = self.free_slots.iter_mut().find(|e| e.1 == 0) {
            *e = (s.beacon_slot, 1);
        }
        self.samples += 1;
        let per_slot = u64::from(SLOT_US / SAMPLE_US);
        let free = self.samples.is_multiple_of(per_slot).then(|| {
            let r = self.free.finish(now_us);
            let mut envelope_v = [[0.0; 2]; PD_COUNT];
            for (i, pin) in ANALOG.iter().enumerate() {
                envelope_v[pin.pd][pin.led] = f64::from(r.envelope_v[i]);
            }
            FreeSlot {
                envelope_v,
                beacon_slots: core::mem::replace(&mut self.free_slots, [(u64::MAX, 0); 3]),
                result: r,
            }
        });
        Output {
            state: Some(self.sampler.lock().state()),
            locked: out.settled.as_ref().map(LockedSlot::of),
            settled: out.settled,
            free,
        }
    }
}
