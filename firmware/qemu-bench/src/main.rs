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
mod modes;
mod semihosting;
mod systick;

// Linked for its interrupt vector table only (see Cargo.toml).
use mk20d7_pac as _;

#[cortex_m_rt::entry]
fn main() -> ! {
    harness::run::<inlock_core::paper::PaperEstimator>()
}
