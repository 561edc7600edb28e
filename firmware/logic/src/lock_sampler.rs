//! The sample-interrupt side of the receiver's slot lock: every ADC sample is folded into the
//! lock ([`SlotLock::fold`]) and, once locked, into the settled mean of its slot
//! ([`SettledAverage`]). The frame-end correlation does not run here: a frame that is due is
//! exported to the main loop through a [`Handoff`](crate::handoff::Handoff), which runs
//! [`LockLoop::step`] on it and hands the [`Correction`] back ([`run_lock_step`]).

use crate::beacon::{Multiplexing, SlotSequence};
use crate::handoff::{Receiver, Sender};
use crate::pins::{ADC_COUNTS, ADC_VREF_V, ANALOG, ANALOG_CHANNELS, AnalogPin};
use crate::settled::{SettledAverage, SettledSlot};
use crate::slot_lock::{Correction, LockFrame, LockLoop, LockState, SAMPLE_US, SlotLock};

/// Smallest frame-to-frame contrast of a per-LED sum over the photodiodes (V) for the lock to
/// use that LED's channel: well above the noise of one sample summed over three photodiodes.
pub const MIN_CONTRAST_V: f32 = 0.1;

/// The beacon sequence a receiver of `led_count` LEDs locks to: time multiplexing with its
/// dark slot (`crate::beacon`).
pub fn sequence(led_count: u8) -> SlotSequence {
    SlotSequence::new(led_count, Multiplexing::Time)
}

/// The lock as the main loop reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LockStatus {
    /// The lock's state.
    pub state: LockState,
    /// Where the receiver's sample clock stands in the beacon's frame, µs from LED1's slot start.
    pub phase_us: f32,
    /// The beacon's clock against the receiver's, minus 1 (positive: the beacon runs fast).
    pub clock_error: f32,
}

impl LockStatus {
    /// Before any lock (usable in a `static`).
    pub const fn new() -> LockStatus {
        LockStatus {
            state: LockState::Searching,
            phase_us: 0.0,
            clock_error: 0.0,
        }
    }
}

impl Default for LockStatus {
    fn default() -> Self {
        Self::new()
    }
}

/// What one sample gave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LockSample<const N: usize = ANALOG_CHANNELS> {
    /// A slot whose settled window just ended.
    pub settled: Option<SettledSlot<N>>,
    /// The sample ended a frame: export it for the frame-end step.
    pub frame_due: bool,
}

/// The interrupt side (see the module doc), for the `N` channels of a pin table
/// (`pins::ANALOG` by default; `pins::ANALOG_THREE_LEDS` for the three-LED beacon).
#[derive(Debug, Clone)]
pub struct LockSampler<const N: usize = ANALOG_CHANNELS> {
    lock: SlotLock,
    settled: SettledAverage<N>,
    pins: &'static [AnalogPin; N],
}

impl LockSampler<ANALOG_CHANNELS> {
    /// A sampler of the two-LED board's channels ([`ANALOG`]) locking to the beacon of
    /// `led_count` LEDs.
    pub fn new(led_count: u8) -> LockSampler {
        LockSampler::with_pins(led_count, &ANALOG)
    }
}

impl<const N: usize> LockSampler<N> {
    /// A sampler of the channels `pins` (raw samples in that order) locking to the beacon of
    /// `led_count` LEDs.
    pub fn with_pins(led_count: u8, pins: &'static [AnalogPin; N]) -> LockSampler<N> {
        LockSampler {
            lock: SlotLock::new(sequence(led_count), MIN_CONTRAST_V),
            settled: SettledAverage::new(),
            pins,
        }
    }

    /// The lock.
    pub fn lock(&self) -> &SlotLock {
        &self.lock
    }

    /// The lock's state, phase and clock ratio.
    pub fn status(&self) -> LockStatus {
        LockStatus {
            state: self.lock.state(),
            phase_us: self.lock.position() * SAMPLE_US as f32,
            clock_error: self.lock.clock_error(),
        }
    }

    /// Applies a correction from the main loop (before the next sample is folded).
    pub fn apply(&mut self, c: Correction) {
        self.lock.apply(c);
    }

    /// One sample of the channels (raw counts, in the order of the sampler's pins) taken at
    /// `now_us`.
    pub fn on_sample(&mut self, raw: &[u16; N], now_us: u64) -> LockSample<N> {
        let volts_per_count = ADC_VREF_V / (ADC_COUNTS - 1) as f32;
        let mut levels = [0.0f32; crate::beacon::BEACON_LEDS];
        for (pin, &v) in self.pins.iter().zip(raw) {
            levels[pin.led] += f32::from(v) * volts_per_count;
        }
        let (info, frame_due) = self.lock.fold(&levels);
        LockSample {
            settled: self.settled.push(raw, &info, now_us),
            frame_due,
        }
    }

    /// Hands the frame just ended to the main loop; false if it still holds the previous one
    /// (the frame is then not evaluated: the loop skips it, which it tolerates).
    pub fn export(&self, frames: &mut Sender<LockFrame>) -> bool {
        frames.offer(|f| self.lock.export(f))
    }
}

/// The main loop's half: runs the frame-end step on a frame the sampler handed over and sends
/// the correction back; true if a frame was evaluated.
pub fn run_lock_step(
    ctl: &mut LockLoop,
    frames: &mut Receiver<LockFrame>,
    corrections: &mut Sender<Correction>,
) -> bool {
    match frames.take(|f| ctl.step(&f.data, f.searching)) {
        Some(c) => {
            // The sampler takes a correction every sample, so the mailbox is empty by now;
            // if not, this one is dropped and the next frame measures the error again.
            let _ = corrections.offer(|slot| *slot = c);
            true
        }
        None => false,
    }
}

/// The interrupt's half of [`run_lock_step`]: a waiting correction, applied.
pub fn take_correction<const N: usize>(
    sampler: &mut LockSampler<N>,
    corrections: &mut Receiver<Correction>,
) {
    if let Some(c) = corrections.take(|c| *c) {
        sampler.apply(c);
    }
}

/// The two mailboxes' ends between the sample interrupt and the main loop.
#[derive(Debug)]
pub struct LockMail<'a> {
    /// The interrupt hands finished frames out here...
    pub frames_tx: &'a mut Sender<LockFrame>,
    /// ...and the main loop takes them here.
    pub frames_rx: &'a mut Receiver<LockFrame>,
    /// The main loop offers corrections here...
    pub corrections_tx: &'a mut Sender<Correction>,
    /// ...and the interrupt takes them here.
    pub corrections_rx: &'a mut Receiver<Correction>,
}

/// One sample through the device's split path at once, as a replay of recorded samples runs
/// it: the interrupt's part (the waiting correction, the fold, a due frame handed out), then the
/// main loop's frame-end step. On the device the main loop runs a few milliseconds later, which
/// changes nothing: a correction is a phase offset, valid whenever it is applied. Also says
/// whether a due frame could not be handed out (the previous one not yet taken).
pub fn replay_sample<const N: usize>(
    sampler: &mut LockSampler<N>,
    ctl: &mut LockLoop,
    mail: &mut LockMail<'_>,
    raw: &[u16; N],
    now_us: u64,
) -> (LockSample<N>, bool) {
    take_correction(sampler, mail.corrections_rx);
    let o = sampler.on_sample(raw, now_us);
    let skipped = o.frame_due && !sampler.export(mail.frames_tx);
    run_lock_step(ctl, mail.frames_rx, mail.corrections_tx);
    (o, skipped)
}
