//! The InLock firmware's application logic, free of register access so that it runs (and is
//! tested) on the host exactly as on the Teensy:
//!
//! ```text
//! cd firmware && cargo test --target x86_64-unknown-linux-gnu -p inlock-fw-logic
//! ```
//!
//! The Teensy crate (`firmware/teensy`) owns the registers and implements the small traits of
//! [`hw`]; everything that decides *what* to do with the samples lives here.
#![cfg_attr(not(test), no_std)]

pub mod adc_timing;
pub mod app;
pub mod beacon;
pub mod bno055;
pub mod divisors;
pub mod envelope;
pub mod frame_start;
pub mod handoff;
pub mod health;
pub mod heartbeat;
pub mod hw;
pub mod i2c_recovery;
pub mod link;
pub mod lock_sampler;
pub mod locked_frames;
pub mod pins;
pub mod ring;
pub mod selftest;
pub mod settled;
pub mod settled_digest;
pub mod slot_lock;
pub mod stack;
#[cfg(test)]
mod test_noise;
pub mod time;
