//! The estimator harness for QEMU's `mps2-an386`, full mode: every input goes through
//! `inlock_core::full::FullEstimator` with the configuration's `full` table and the
//! calibration's physical model (`Calibration::model`, required). Same loop, file formats and
//! timing as the paper-mode binary (src/harness.rs); the Teensy firmware does not link it.
#![no_std]
#![no_main]

mod estimate_words;
mod harness;
mod line;
mod semihosting;
mod systick;

// Linked for its interrupt vector table only (see Cargo.toml).
use mk20d7_pac as _;

use inlock_core::config::Mode;
use inlock_core::full::FullEstimator;
use inlock_core::{Calibration, Config, Estimate, Health, ImuSample, OpticalFrame};

struct Full(FullEstimator);

impl harness::Bench for Full {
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
        Ok(Full(est))
    }
    #[inline(always)]
    fn push_imu(&mut self, s: &ImuSample) -> Health {
        self.0.push_imu(s)
    }
    #[inline(always)]
    fn push_optical(&mut self, f: &OpticalFrame) -> Estimate {
        self.0.push_optical(f)
    }
}

#[cortex_m_rt::entry]
fn main() -> ! {
    harness::run::<Full>()
}
