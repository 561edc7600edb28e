//! What the application needs from the board, as small traits: the Teensy crate implements them
//! on registers, the tests on plain data.

use crate::envelope::SlotResult;
use inlock_core::{Estimate, Health, ImuSample, OpticalFrame};

/// Why an IMU read gave no sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImuError {
    /// The IMU never answered (no ACK at its address, or its chip ID was wrong at start).
    Missing,
    /// A transfer failed mid-way (NACK, arbitration lost, bus stuck, timeout).
    Bus,
}

/// The board as the application sees it.
pub trait Board {
    /// Microseconds since start, monotonic.
    fn now_us(&mut self) -> u64;
    /// A finished LED slot from the ADC sampler, oldest first.
    fn take_slot(&mut self) -> Option<SlotResult>;
    /// Reads one accelerometer + gyroscope sample, stamped `t_us`.
    fn read_imu(&mut self, t_us: u64) -> Result<ImuSample, ImuError>;
    /// Slots the sampler had to drop because the application did not take them in time.
    fn slots_dropped(&mut self) -> u32 {
        0
    }
    /// Tells the watchdog the loop is alive.
    fn feed_watchdog(&mut self) {}
}

/// The estimator as the application drives it (implemented for `inlock_core::Estimator`).
pub trait Filter {
    /// One IMU sample; returns the health after it.
    fn push_imu(&mut self, sample: &ImuSample) -> Health;
    /// One optical frame; returns the estimate after it.
    fn push_optical(&mut self, frame: &OpticalFrame) -> Estimate;
    /// Replaces the configuration from its postcard bytes; returns false if they are not one.
    fn set_config(&mut self, _postcard: &[u8]) -> bool {
        false
    }
}

/// Bytes leaving the device (the UART transmit ring).
pub trait ByteSink {
    /// Queues all of `bytes` or none; false when they do not fit.
    fn push_all(&mut self, bytes: &[u8]) -> bool;
}

impl<const N: usize> ByteSink for crate::ring::Producer<N> {
    fn push_all(&mut self, bytes: &[u8]) -> bool {
        crate::ring::Producer::push_all(self, bytes)
    }
}

/// The paper-mode estimator (`inlock_core::paper::PaperEstimator`) as the application's
/// [`Filter`], keeping the calibration so that a `SetConfig` from the host can rebuild the
/// estimator with the new configuration.
///
/// The firmware runs paper mode only: it uses `PaperEstimator` directly rather than the
/// mode-dispatching `inlock_core::Estimator`, so the linker leaves full mode (~23 KB) out of
/// the 64 KiB image. A `SetConfig` asking for another mode is refused.
#[derive(Debug, Clone)]
pub struct CoreFilter {
    est: inlock_core::paper::PaperEstimator,
    cal: inlock_core::Calibration,
}

impl CoreFilter {
    /// An estimator for `cfg` and `cal`.
    pub fn new(cfg: &inlock_core::Config, cal: inlock_core::Calibration) -> Self {
        CoreFilter {
            est: inlock_core::paper::PaperEstimator::new(cfg, &cal),
            cal,
        }
    }
}

impl Filter for CoreFilter {
    fn push_imu(&mut self, sample: &ImuSample) -> Health {
        self.est.push_imu(sample)
    }
    fn push_optical(&mut self, frame: &OpticalFrame) -> Estimate {
        self.est.push_optical(frame)
    }
    fn set_config(&mut self, bytes: &[u8]) -> bool {
        match postcard::from_bytes::<inlock_core::Config>(bytes) {
            Ok(cfg) if cfg.mode == inlock_core::Mode::Paper && cfg.validate().is_ok() => {
                self.est = inlock_core::paper::PaperEstimator::new(&cfg, &self.cal);
                true
            }
            _ => false,
        }
    }
}

/// FNV-1a hash of the postcard form of `cfg` (what `Hello` reports); 0 if it does not encode.
pub fn config_hash(cfg: &inlock_core::Config) -> u32 {
    // Larger than a SetConfig payload: the hash must exist even for a configuration the host
    // could not send.
    let mut buf = [0u8; 1024];
    match postcard::to_slice(cfg, &mut buf) {
        Ok(bytes) => crate::link::fnv1a32(bytes),
        Err(_) => 0,
    }
}
