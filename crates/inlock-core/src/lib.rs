//! InLock estimator core: the radiometric model, calibrated curves, closed-form solvers, the
//! quaternion complementary filter and the EKF of `MODEL.md`, in f32 with `libm`, allocation-free
//! and panic-free, so the Teensy and the host compute the same bits.
#![cfg_attr(not(feature = "std"), no_std)]

pub mod types;

pub use types::*;
