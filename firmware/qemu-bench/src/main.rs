//! The estimator harness for QEMU's `mps2-an386` (Cortex-M4, no FPU used: `thumbv7em-none-eabi`,
//! the Teensy's target and release profile), paper mode: every input goes through
//! `inlock_core::paper::PaperEstimator`, what the Teensy firmware links. Full mode is the other
//! binary, `inlock-qemu-bench-full` (src/full.rs); the loop, file formats and timing are shared
//! (src/harness.rs).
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
use inlock_core::paper::PaperEstimator;
use inlock_core::{Calibration, Config, Estimate, Health, ImuSample, OpticalFrame};

struct Paper(PaperEstimator);

impl harness::Bench for Paper {
    fn new(cfg: &Config, cal: &Calibration) -> Result<Self, &'static str> {
        if cfg.mode != Mode::Paper {
            return Err("this harness runs paper mode (full mode: inlock-qemu-bench-full)");
        }
        Ok(Paper(PaperEstimator::new(cfg, cal)))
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
    harness::run::<Paper>()
}
