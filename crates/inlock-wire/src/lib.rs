//! InLock wire protocol, shared by the firmware, the simulator and the host.
//!
//! A frame on the wire is `COBS(postcard(Frame) ++ CRC-32/ISO-HDLC little-endian) 0x00`:
//!
//! * [`Frame`] carries a per-direction wrapping sequence number and one message
//!   ([`DeviceMsg`] device → host, [`HostMsg`] host → device), postcard-encoded;
//! * the CRC-32 (ISO-HDLC, the zlib/Ethernet one) of those postcard bytes follows, little-endian;
//! * the whole is COBS-encoded so it holds no zero byte, and one `0x00` ends it.
//!
//! A sender that (re)starts a stream writes one [`FRAME_DELIMITER`] first, so that whatever a
//! receiver had half-read before is closed off as one bad frame instead of swallowing the first
//! good one. Extra delimiters between frames are harmless (the receiver counts them as empty).
//!
//! Only append enum variants and never reorder fields: postcard encodes the variant index and the
//! fields in order. Anything incompatible bumps [`PROTOCOL_VERSION`].
//!
//! Sizes are bounded at compile time: [`WireMessage::MAX_FRAME_LEN`] for each direction and
//! [`MAX_FRAME_LEN`] for both; tests build the largest message of each direction and check it
//! encodes to exactly that bound.
#![cfg_attr(not(feature = "std"), no_std)]

pub mod cobs;
#[cfg(feature = "core")]
pub mod convert;
pub mod frame;
pub mod message;
pub mod schedule;
pub mod size;

pub use frame::{
    Chunk, DecodeError, EncodeError, ErrorCause, FrameAccumulator, decode, decode_in_place, encode,
};
pub use message::*;
pub use size::{DEVICE_MAX_FRAME_LEN, HOST_MAX_FRAME_LEN, MAX_FRAME_LEN, WireMessage};

/// The byte that ends every frame (COBS guarantees it appears nowhere else).
pub const FRAME_DELIMITER: u8 = 0x00;

#[cfg(test)]
extern crate std;
