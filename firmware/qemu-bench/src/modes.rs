//! The estimators the harness measures, each checking that the configuration asks for its mode.
//! A binary names one in `harness::run`; the other is never instantiated there, so the paper
//! binary links no full-mode code.

use crate::harness::Bench;
use inlock_core::config::Mode;
use inlock_core::full::FullEstimator;
use inlock_core::paper::PaperEstimator;
use inlock_core::{Calibration, Config, Estimate, Health, ImuSample, OpticalFrame};

/// Paper mode: `PaperEstimator`, what the Teensy firmware links.
impl Bench for PaperEstimator {
    fn new(cfg: &Config, cal: &Calibration) -> Result<Self, &'static str> {
        if cfg.mode != Mode::Paper {
            return Err("this harness runs paper mode (full mode: inlock-qemu-bench-full)");
        }
        Ok(PaperEstimator::new(cfg, cal))
    }
    #[inline(always)]
    fn push_imu(&mut self, s: &ImuSample) -> Health {
        PaperEstimator::push_imu(self, s)
    }
    #[inline(always)]
    fn push_optical(&mut self, f: &OpticalFrame) -> Estimate {
        PaperEstimator::push_optical(self, f)
    }
}

/// Full mode: `FullEstimator` with the configuration's `full` table and the calibration's
/// physical model (`Calibration::model`, required).
impl Bench for FullEstimator {
    fn new(cfg: &Config, cal: &Calibration) -> Result<Self, &'static str> {
        if cfg.mode != Mode::Full {
            return Err("this harness runs full mode (paper mode: inlock-qemu-bench)");
        }
        let Some(model) = cal.model.as_ref() else {
            return Err("full mode needs a model calibration (Calibration::model)");
        };
        let mut est = FullEstimator::new(&cfg.full, model);
        // As on the Teensy: nothing asks for update reports on the MCU.
        est.set_update_reports(false);
        Ok(est)
    }
    #[inline(always)]
    fn push_imu(&mut self, s: &ImuSample) -> Health {
        FullEstimator::push_imu(self, s)
    }
    #[inline(always)]
    fn push_optical(&mut self, f: &OpticalFrame) -> Estimate {
        FullEstimator::push_optical(self, f)
    }
}
