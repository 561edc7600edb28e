//! The estimator harness for QEMU's `mps2-an386`, full mode: every input goes through
//! `inlock_core::full::FullEstimator` with the configuration's `full` table and the
//! calibration's physical model (src/modes.rs). Same loop, file formats and timing as the
//! paper-mode binary (src/harness.rs); the Teensy firmware does not link it.
#![no_std]
#![no_main]

mod estimate_words;
mod harness;
mod line;
mod modes;
mod semihosting;
mod systick;

// Linked for its interrupt vector table only (see Cargo.toml).
use mk20d7_pac as _;

#[cortex_m_rt::entry]
fn main() -> ! {
    harness::run::<inlock_core::full::FullEstimator>()
}
