//! The twin at the receiver's sample level: each channel's 4 kHz ADC samples from per-slot true
//! amplitudes, and the firmware's own slot logic run on them.
//!
//! - [`beacon_clock`]: the beacon's slot phase, clock error and drift against the receiver.
//! - [`front_end`]: one channel's envelope detector (band-pass envelope and low-pass), its
//!   correlated noise, the band-passes' leak between LED frequencies, and the ADC.
//! - [`sample_twin`]: the beacon's slots through the front end, sample by sample.
//! - [`locked_receiver`]: `inlock_fw_logic::slot_lock` and `settled` on those samples (the
//!   device's code), beside the free-running receiver's largest-2-ms-mean envelope
//!   (`inlock_fw_logic::envelope`) for comparison.
//!
//! - [`device_receiver`]: the device's receiver (lock, settled frames, free-running frames
//!   before the lock), and its replay from a recording's raw samples.
//! - [`receivers`]: three receivers on the same samples, each making optical frames: the
//!   device's (locked), one handed the true beacon phase (synchronised), the old free-running
//!   one.
//!
//! `run::simulate` drives them when the scenario's `receiver.sample_level` is not `off`: the
//! amplitudes at each sample come from the optics at the robot's pose then.

pub mod beacon_clock;
pub mod device_receiver;
pub mod front_end;
pub mod locked_receiver;
pub mod receivers;
pub mod sample_twin;

use serde::{Deserialize, Serialize};

/// Which receiver makes a run's optical frames (scenario key `receiver.sample_level`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SampleLevel {
    /// No sample level: one noisy amplitude per slot (`run::simulate`'s amplitude twin).
    #[default]
    Off,
    /// The device: the slot lock's settled means once locked, free-running frames before.
    Locked,
    /// The settled means at the true beacon phase (what a perfect lock would give).
    Synchronised,
    /// The free-running largest-2-ms-mean envelope over each beacon frame, fixed LED times.
    FreeRunning,
}
