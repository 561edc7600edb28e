//! What the application needs from the board, as small traits: the Teensy crate implements them
//! on registers, the tests on plain data.

use crate::envelope::SlotResult;
use crate::lock_sampler::LockStatus;
use crate::pins::ANALOG_CHANNELS;
use crate::settled::SettledSlot;
use crate::slot_lock::LockLoop;
use inlock_core::{Estimate, Health, ImuSample, OpticalFrame};

/// Why an IMU read gave no sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImuError {
    /// The IMU never answered (no ACK at its address, or its chip ID was wrong at start).
    Missing,
    /// A transfer failed mid-way (NACK, arbitration lost, bus stuck, timeout).
    Bus,
    /// The IMU answered but had reset itself (CONFIG mode, all-zero data): it is being
    /// configured again, and the sample is not passed on.
    Reset,
}

/// The board as the application sees it, sampling the `N` channels of a pin table
/// (`pins::ANALOG` by default, `pins::ANALOG_THREE_LEDS` for the three-LED beacon).
pub trait Board<const N: usize = ANALOG_CHANNELS> {
    /// Microseconds since start, monotonic.
    fn now_us(&mut self) -> u64;
    /// A finished LED slot from the ADC sampler, oldest first.
    fn take_slot(&mut self) -> Option<SlotResult<N>>;
    /// Reads one accelerometer + gyroscope sample, stamped `t_us`.
    fn read_imu(&mut self, t_us: u64) -> Result<ImuSample, ImuError>;
    /// Slots the sampler had to drop because the application did not take them in time.
    fn slots_dropped(&mut self) -> u32 {
        0
    }
    /// A slot whose settled window ended (the slot lock's sampler), oldest first.
    fn take_settled(&mut self) -> Option<SettledSlot<N>> {
        None
    }
    /// Runs the slot lock's frame-end step on a frame the sampler handed over, if one waits,
    /// and hands its correction back (`lock_sampler::run_lock_step`).
    fn lock_step(&mut self, _ctl: &mut LockLoop) {}
    /// The slot lock as the sampler sees it now.
    fn lock_status(&mut self) -> LockStatus {
        LockStatus::default()
    }
    /// Tells the watchdog the loop is alive.
    fn feed_watchdog(&mut self) {}
    /// Measures and fills a self-test report (the application adds the firmware version);
    /// `None` on a board that has none.
    fn selftest(&mut self, _t_us: u64) -> Option<inlock_wire::SelftestReport> {
        None
    }
}

/// The estimator as the application drives it (implemented for `inlock_core::Estimator`).
pub trait Filter {
    /// One IMU sample; returns the health after it.
    fn push_imu(&mut self, sample: &ImuSample) -> Health;
    /// One optical frame; returns the estimate after it.
    fn push_optical(&mut self, frame: &OpticalFrame) -> Estimate;
    /// One optical frame with each LED's slot end time, µs, from which full mode takes the
    /// LEDs' measurement times (`inlock_core::Estimator::push_optical_stamped`); a filter without
    /// use for them takes the frame alone.
    fn push_optical_stamped(
        &mut self,
        frame: &OpticalFrame,
        _slot_end_us: [u64; inlock_core::MAX_LEDS],
    ) -> Estimate {
        self.push_optical(frame)
    }
    /// Replaces the configuration from its postcard bytes, or says why not.
    fn set_config(&mut self, postcard: &[u8]) -> Result<(), ConfigRejected>;
    /// The estimator mode running, for the log (`"paper"`, `"full"`), if the filter has modes.
    fn mode_name(&self) -> Option<&'static str> {
        None
    }
}

/// Why a `SetConfig` was refused (its `Display` is the device's log text, after
/// "SetConfig rejected: "). The texts are fixed strings: they cost the paper image 1xx bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConfigRejected {
    /// The bytes are not the postcard form of an `inlock_core::Config`.
    Malformed,
    /// A field is out of range (`Config::validate` fails). The field is not named on the device:
    /// keeping validate's error texts would cost the paper image 1.8 KB; the host names it (the
    /// same `Config::validate` runs when a TOML file is loaded).
    Invalid,
    /// Full mode asked for, but this is the paper-only build (paper mode is always linked).
    FullNotLinked,
    /// Full mode asked for, but the calibration embedded in the image has no `model` table.
    #[cfg(feature = "full")]
    NoModelCalibration,
}

impl ConfigRejected {
    /// The log text.
    pub fn text(self) -> &'static str {
        match self {
            ConfigRejected::Malformed => "not a postcard Config",
            ConfigRejected::Invalid => "a value is out of range (Config::validate)",
            ConfigRejected::FullNotLinked => {
                "mode full is not linked in this firmware (cargo xtask flash --mode full)"
            }
            #[cfg(feature = "full")]
            ConfigRejected::NoModelCalibration => {
                "mode full needs a model table in the calibration; the embedded one has none"
            }
        }
    }
}

impl core::fmt::Display for ConfigRejected {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.text())
    }
}

/// The mode's name as in the configuration files (`mode = "paper"`).
pub fn mode_name(m: inlock_core::Mode) -> &'static str {
    match m {
        inlock_core::Mode::Paper => "paper",
        inlock_core::Mode::Full => "full",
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

/// The estimator the firmware links. Default build: paper mode only
/// (`inlock_core::paper::PaperEstimator` used directly rather than the mode-dispatching
/// `inlock_core::Estimator`, so the linker leaves full mode (~23 KB) out of the paper image).
/// Feature `full`: the dispatching `inlock_core::Estimator`, paper and full mode, chosen by
/// `Config::mode` at start and by every `SetConfig`.
#[cfg(not(feature = "full"))]
type Inner = inlock_core::paper::PaperEstimator;
/// See the paper-only definition.
#[cfg(feature = "full")]
type Inner = inlock_core::Estimator;

/// The firmware's estimator as the application's [`Filter`], keeping the calibration so that a
/// `SetConfig` from the host can rebuild the estimator with the new configuration.
///
/// A `SetConfig` asking for full mode is refused in the paper-only build
/// ([`ConfigRejected::FullNotLinked`]) and, with feature `full`, when the embedded calibration
/// has no `model` table (`ConfigRejected::NoModelCalibration`); the running estimator is kept.
#[derive(Debug, Clone)]
pub struct CoreFilter {
    est: Inner,
    cal: inlock_core::Calibration,
}

impl CoreFilter {
    /// An estimator for `cfg` and `cal`. In the paper-only build `cfg.mode` is not looked at
    /// (the firmware's build script refuses to embed a full-mode configuration into it); with
    /// feature `full`, full mode without `cal.model` falls back to paper mode (see
    /// [`CoreFilter::mode`]; the build script refuses that combination too).
    pub fn new(cfg: &inlock_core::Config, cal: inlock_core::Calibration) -> Self {
        #[cfg(not(feature = "full"))]
        let est = inlock_core::paper::PaperEstimator::new(cfg, &cal);
        #[cfg(feature = "full")]
        let est = {
            let mut e = inlock_core::Estimator::new_or_paper(cfg, &cal);
            // Nothing on the board asks for update reports: no prior copy per frame.
            e.set_update_reports(false);
            e
        };
        CoreFilter { est, cal }
    }

    /// The mode running.
    pub fn mode(&self) -> inlock_core::Mode {
        #[cfg(not(feature = "full"))]
        return inlock_core::Mode::Paper;
        #[cfg(feature = "full")]
        return self.est.mode();
    }
}

/// A filter the application borrows for good: the firmware keeps its estimator in a static
/// (full mode's estimator and calibration are too large for the 32 KiB stack).
impl<F: Filter + ?Sized> Filter for &mut F {
    fn push_imu(&mut self, sample: &ImuSample) -> Health {
        (**self).push_imu(sample)
    }
    fn push_optical(&mut self, frame: &OpticalFrame) -> Estimate {
        (**self).push_optical(frame)
    }
    fn push_optical_stamped(
        &mut self,
        frame: &OpticalFrame,
        slot_end_us: [u64; inlock_core::MAX_LEDS],
    ) -> Estimate {
        (**self).push_optical_stamped(frame, slot_end_us)
    }
    fn set_config(&mut self, postcard: &[u8]) -> Result<(), ConfigRejected> {
        (**self).set_config(postcard)
    }
    fn mode_name(&self) -> Option<&'static str> {
        (**self).mode_name()
    }
}

impl Filter for CoreFilter {
    fn push_imu(&mut self, sample: &ImuSample) -> Health {
        self.est.push_imu(sample)
    }
    fn push_optical(&mut self, frame: &OpticalFrame) -> Estimate {
        self.est.push_optical(frame)
    }
    // Paper mode ignores the LED times: the paper-only image keeps the plain call (and no f64
    // arithmetic).
    #[cfg(feature = "full")]
    fn push_optical_stamped(
        &mut self,
        frame: &OpticalFrame,
        slot_end_us: [u64; inlock_core::MAX_LEDS],
    ) -> Estimate {
        self.est.push_optical_stamped(frame, slot_end_us)
    }
    fn mode_name(&self) -> Option<&'static str> {
        Some(mode_name(self.mode()))
    }
    fn set_config(&mut self, bytes: &[u8]) -> Result<(), ConfigRejected> {
        let cfg = postcard::from_bytes::<inlock_core::Config>(bytes)
            .map_err(|_| ConfigRejected::Malformed)?;
        #[cfg(not(feature = "full"))]
        if cfg.mode != inlock_core::Mode::Paper {
            return Err(ConfigRejected::FullNotLinked);
        }
        if cfg.validate().is_err() {
            return Err(ConfigRejected::Invalid);
        }
        #[cfg(not(feature = "full"))]
        {
            self.est = inlock_core::paper::PaperEstimator::new(&cfg, &self.cal);
        }
        #[cfg(feature = "full")]
        {
            self.est = inlock_core::Estimator::try_new(&cfg, &self.cal).map_err(|e| match e {
                inlock_core::estimator::EstimatorError::MissingModelCalibration => {
                    ConfigRejected::NoModelCalibration
                }
                // A full-mode setting out of range (the host's Config::validate names it).
                inlock_core::estimator::EstimatorError::InvalidFullConfig(_) => {
                    ConfigRejected::Invalid
                }
            })?;
            self.est.set_update_reports(false);
        }
        Ok(())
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
