//! The public estimator: one type for every mode, dispatching on `Config::mode` to the mode's
//! implementation ([`PaperEstimator`] for `Mode::Paper`, [`FullEstimator`] for `Mode::Full`).
//!
//! Adding a mode: a variant of [`crate::config::Mode`], a type with `push_imu(&ImuSample) ->
//! Health` and `push_optical(&OpticalFrame) -> Estimate`, and one arm per `match` below. No
//! allocation: the enum is as large as the largest mode.

use crate::calibration::Calibration;
use crate::config::{Config, Mode};
use crate::full::FullEstimator;
use crate::paper::PaperEstimator;
use crate::types::{Estimate, Health, ImuSample, Input, OpticalFrame, UpdateReport};

#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)]
enum Inner {
    Paper(PaperEstimator),
    Full(FullEstimator),
}

/// Why an estimator could not be built for the requested mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum EstimatorError {
    /// `Mode::Full` needs the physical-model calibration (`Calibration::model`).
    #[error("mode `full` needs a model calibration (`model` table in the calibration file)")]
    MissingModelCalibration,
    /// A full-mode setting out of its range ([`crate::full::FullConfig::validate`]).
    #[error("invalid full-mode setting: {0}")]
    InvalidFullConfig(crate::config::InvalidField),
}

/// The verdict that makes `Mode::Full` run paper mode on this calibration, if it does: the
/// model calibration was judged inadequate (see [`Estimator::try_new`]).
pub fn full_mode_refusal<'a>(
    cfg: &Config,
    cal: &'a Calibration,
) -> Option<&'a crate::full::ModelVerdict> {
    if cfg.mode != Mode::Full {
        return None;
    }
    cal.model.as_ref()?.verdict.as_ref().filter(|v| !v.adequate)
}

/// The InLock estimator (multi-rate: IMU samples and optical frames in arrival order).
#[derive(Debug, Clone)]
pub struct Estimator {
    inner: Inner,
    last: Option<Estimate>,
    /// Flags set on every estimate (why the mode running is not the one asked for).
    standing: Health,
}

impl Estimator {
    /// A new estimator for `cfg.mode`; an error when the calibration lacks what the mode needs.
    ///
    /// `Mode::Full` on a model calibration whose verdict is inadequate runs paper mode instead
    /// and says so: [`Health::MODEL_INADEQUATE`] on every estimate (a model that does not
    /// describe the world makes full mode diverge, paper mode's curves do not depend on it).
    pub fn try_new(cfg: &Config, cal: &Calibration) -> Result<Self, EstimatorError> {
        let mut standing = Health::default();
        let inner = match cfg.mode {
            Mode::Paper => Inner::Paper(PaperEstimator::new(cfg, cal)),
            Mode::Full => {
                cfg.full
                    .validate()
                    .map_err(EstimatorError::InvalidFullConfig)?;
                let model = cal
                    .model
                    .as_ref()
                    .ok_or(EstimatorError::MissingModelCalibration)?;
                if model.usable() {
                    Inner::Full(FullEstimator::new(&cfg.full, model))
                } else {
                    standing = Health::MODEL_INADEQUATE;
                    Inner::Paper(PaperEstimator::new(cfg, cal))
                }
            }
        };
        Ok(Estimator {
            inner,
            last: None,
            standing,
        })
    }

    /// A new estimator for `cfg.mode`, or for paper mode when `cfg.mode` cannot be built from
    /// `cal` (full mode without a model calibration, or an invalid full-mode setting): for
    /// callers that must run something, e.g. a device whose configuration arrives later.
    /// [`Estimator::mode`] tells which runs; [`Estimator::try_new`] gives the error instead.
    pub fn new_or_paper(cfg: &Config, cal: &Calibration) -> Self {
        Self::try_new(cfg, cal).unwrap_or_else(|_| Estimator {
            inner: Inner::Paper(PaperEstimator::new(cfg, cal)),
            last: None,
            standing: Health::default(),
        })
    }

    /// The mode running.
    pub fn mode(&self) -> Mode {
        match &self.inner {
            Inner::Paper(_) => Mode::Paper,
            Inner::Full(_) => Mode::Full,
        }
    }

    /// The paper-mode estimator, when that is the mode.
    pub fn as_paper(&self) -> Option<&PaperEstimator> {
        match &self.inner {
            Inner::Paper(p) => Some(p),
            Inner::Full(_) => None,
        }
    }

    /// The full-mode estimator, when that is the mode.
    pub fn as_full(&self) -> Option<&FullEstimator> {
        match &self.inner {
            Inner::Full(f) => Some(f),
            Inner::Paper(_) => None,
        }
    }

    /// Feeds one IMU sample; returns its flags (also carried into the next estimate).
    pub fn push_imu(&mut self, s: &ImuSample) -> Health {
        let h = match &mut self.inner {
            Inner::Paper(p) => p.push_imu(s),
            Inner::Full(f) => f.push_imu(s),
        };
        h | self.standing
    }

    /// Flags every estimate carries because of how the estimator was built
    /// ([`Health::MODEL_INADEQUATE`]); empty when the mode running is the one asked for.
    pub fn standing_flags(&self) -> Health {
        self.standing
    }

    /// Feeds one optical frame; returns the new estimate.
    pub fn push_optical(&mut self, frame: &OpticalFrame) -> Estimate {
        let mut e = match &mut self.inner {
            Inner::Paper(p) => p.push_optical(frame),
            Inner::Full(f) => f.push_optical(frame),
        };
        e.health.insert(self.standing);
        self.last = Some(e);
        e
    }

    /// Feeds one optical frame with each LED's measurement time relative to the frame's
    /// timestamp, s (full mode uses them instead of its configured fixed offsets; paper mode
    /// ignores them); returns the new estimate.
    pub fn push_optical_timed(
        &mut self,
        frame: &OpticalFrame,
        led_time_offset_s: &[f32; crate::MAX_LEDS],
    ) -> Estimate {
        let mut e = match &mut self.inner {
            Inner::Paper(p) => p.push_optical(frame),
            Inner::Full(f) => f.push_optical_timed(frame, led_time_offset_s),
        };
        e.health.insert(self.standing);
        self.last = Some(e);
        e
    }

    /// Feeds one optical frame with the end time of each LED's slot, µs (the wire's
    /// `slot_end_us`): full mode takes each LED's measurement time from them where they give it
    /// ([`crate::full::config::stamped_led_times`]), else its configured offsets. What the device,
    /// the host's replay and the twin's recorder all call, so that their estimates agree bit for
    /// bit.
    pub fn push_optical_stamped(
        &mut self,
        frame: &OpticalFrame,
        slot_end_us: [u64; crate::MAX_LEDS],
    ) -> Estimate {
        match crate::full::config::stamped_led_times(frame.t_us, slot_end_us, frame.led_count) {
            Some(t) => self.push_optical_timed(frame, &t),
            None => self.push_optical(frame),
        }
    }

    /// Feeds one input; returns an estimate after optical frames.
    pub fn push(&mut self, input: &Input) -> Option<Estimate> {
        match input {
            Input::Imu(s) => {
                self.push_imu(s);
                None
            }
            Input::Optical(f) => Some(self.push_optical(f)),
        }
    }

    /// The last estimate produced, if any frame has been pushed.
    pub fn last_estimate(&self) -> Option<&Estimate> {
        self.last.as_ref()
    }

    /// Whether [`Estimator::last_update`] can report in full mode (default on; see
    /// [`FullEstimator::set_update_reports`]). Paper mode always can.
    pub fn set_update_reports(&mut self, on: bool) {
        if let Inner::Full(f) = &mut self.inner {
            f.set_update_reports(on);
        }
    }

    /// The innovations and NIS of the last optical frame's update, evaluated on demand;
    /// `None` when that frame made no update.
    pub fn last_update(&self) -> Option<UpdateReport> {
        match &self.inner {
            Inner::Paper(p) => p.last_update(),
            Inner::Full(f) => f.last_update(),
        }
    }
}
