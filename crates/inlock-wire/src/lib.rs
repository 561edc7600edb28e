//! InLock wire protocol, shared by the firmware, the simulator and the host.
//!
//! A frame on the wire is `COBS(postcard(Frame) ++ CRC-32/ISO-HDLC little-endian) 0x00`.
//! Only append enum variants: postcard encodes the variant index.
#![cfg_attr(not(feature = "std"), no_std)]

pub mod message;

pub use message::*;
