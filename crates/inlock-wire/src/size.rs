//! Compile-time bounds on encoded sizes.
//!
//! postcard writes integers wider than a byte as LEB128 varints (u16 ≤ 3 bytes, u32 ≤ 5,
//! u64 ≤ 10), `f32` as 4 bytes, `u8` as 1, enum variant indices as varints (1 byte below 128),
//! and sequence lengths as a varint before the items. The bounds below add these up field by
//! field; the tests in `frame.rs` build the largest message of each direction and check it
//! encodes to exactly the bound, so a field added without updating the bound fails the tests.

use crate::cobs::max_encoded_len;
use crate::message::{
    DeviceMsg, HostMsg, LOG_TEXT_MAX, SELFTEST_ADC_CHANNELS, SELFTEST_V3_ADC_CHANNELS,
    SET_CONFIG_MAX,
};

/// Largest postcard varint of a `u16`, bytes.
pub const VARINT_U16_MAX: usize = 3;
/// Largest postcard varint of a `u32`, bytes.
pub const VARINT_U32_MAX: usize = 5;
/// Largest postcard varint of a `u64`, bytes.
pub const VARINT_U64_MAX: usize = 10;
/// CRC-32 trailer, bytes.
pub const CRC_LEN: usize = 4;

const fn varint_len(n: usize) -> usize {
    let mut len = 1;
    let mut v = n >> 7;
    while v > 0 {
        len += 1;
        v >>= 7;
    }
    len
}

const fn max(a: usize, b: usize) -> usize {
    if a > b { a } else { b }
}

/// Bytes of a complete frame (COBS of postcard + CRC, plus the delimiter) for `postcard_len`.
pub const fn frame_len_for(postcard_len: usize) -> usize {
    max_encoded_len(postcard_len + CRC_LEN) + 1
}

/// A message type that travels in a [`crate::Frame`], with its size bounds.
pub trait WireMessage: serde::Serialize + serde::de::DeserializeOwned {
    /// Longest postcard encoding of a `Frame<Self>`, bytes.
    const MAX_POSTCARD_LEN: usize;
    /// Longest complete frame on the wire including the `0x00` delimiter, bytes.
    const MAX_FRAME_LEN: usize = frame_len_for(Self::MAX_POSTCARD_LEN);
}

// Device → host, per variant (payload only; the variant index and sequence number come after).
const HELLO_MAX: usize = VARINT_U16_MAX + 3 * VARINT_U16_MAX + VARINT_U32_MAX + 1 + 1;
const IMU_MAX: usize = VARINT_U64_MAX + 6 * 4;
const OPTICAL_MAX: usize = VARINT_U64_MAX + 3 * VARINT_U64_MAX + 1 + 9 * 4;
const ESTIMATE_V1_MAX: usize = VARINT_U64_MAX + (3 + 2 + 4 + 9 + 1) * 4 + VARINT_U32_MAX;
const ESTIMATE_MAX: usize = ESTIMATE_V1_MAX + (2 + 1) * 4;
const STATUS_V2_MAX: usize = VARINT_U64_MAX + 9 * VARINT_U32_MAX;
const STATUS_MAX: usize = STATUS_V2_MAX + 1 + 2 * 4 + 1 + 9 * 4;
const LOG_MAX: usize = VARINT_U64_MAX + 1 + varint_len(LOG_TEXT_MAX) + LOG_TEXT_MAX;
const PONG_MAX: usize = VARINT_U32_MAX;
/// Longest postcard payload of a [`crate::SelftestReportV3Msg`], bytes.
pub const SELFTEST_REPORT_V3_MAX: usize = selftest_report_max(SELFTEST_V3_ADC_CHANNELS);
/// Longest postcard payload of a [`crate::SelftestReport`], bytes: version 3's with nine
/// channels and the LED count byte.
pub const SELFTEST_REPORT_MAX: usize = selftest_report_max(SELFTEST_ADC_CHANNELS) + 1;

/// The self-test report's fields, in order, with `channels` entries in each ADC array.
const fn selftest_report_max(channels: usize) -> usize {
    VARINT_U64_MAX
        + 2
        + VARINT_U32_MAX
        + 3
        + 2 * VARINT_U32_MAX
        + 2 * channels * VARINT_U16_MAX
        + VARINT_U16_MAX
        + VARINT_U32_MAX
        + 1
        + 2 * VARINT_U32_MAX
        + 3 * VARINT_U16_MAX
        + VARINT_U32_MAX
}

const DEVICE_PAYLOAD_MAX: usize = max(
    max(max(HELLO_MAX, IMU_MAX), max(OPTICAL_MAX, ESTIMATE_MAX)),
    max(
        max(
            max(STATUS_MAX, LOG_MAX),
            max(PONG_MAX, SELFTEST_REPORT_V3_MAX),
        ),
        SELFTEST_REPORT_MAX,
    ),
);

// Host → device.
const PING_MAX: usize = VARINT_U32_MAX;
const SET_CONFIG_PAYLOAD_MAX: usize = VARINT_U32_MAX + varint_len(SET_CONFIG_MAX) + SET_CONFIG_MAX;
const HOST_PAYLOAD_MAX: usize = max(PING_MAX, SET_CONFIG_PAYLOAD_MAX);

/// Variant index of an enum with fewer than 128 variants: one byte.
const VARIANT_LEN: usize = 1;

impl WireMessage for DeviceMsg {
    const MAX_POSTCARD_LEN: usize = VARINT_U32_MAX + VARIANT_LEN + DEVICE_PAYLOAD_MAX;
}

impl WireMessage for HostMsg {
    const MAX_POSTCARD_LEN: usize = VARINT_U32_MAX + VARIANT_LEN + HOST_PAYLOAD_MAX;
}

/// Longest device → host frame on the wire, delimiter included, bytes.
pub const DEVICE_MAX_FRAME_LEN: usize = <DeviceMsg as WireMessage>::MAX_FRAME_LEN;
/// Longest host → device frame on the wire, delimiter included, bytes.
pub const HOST_MAX_FRAME_LEN: usize = <HostMsg as WireMessage>::MAX_FRAME_LEN;
/// Longest frame in either direction, delimiter included: a buffer this long holds any frame.
pub const MAX_FRAME_LEN: usize = max(DEVICE_MAX_FRAME_LEN, HOST_MAX_FRAME_LEN);
/// Longest postcard payload plus CRC in either direction (the decoder's scratch size), bytes.
pub const MAX_PAYLOAD_LEN: usize = max(
    <DeviceMsg as WireMessage>::MAX_POSTCARD_LEN,
    <HostMsg as WireMessage>::MAX_POSTCARD_LEN,
) + CRC_LEN;

// The numbers other code relies on, pinned: a change here is a protocol change to announce.
// The nine-channel self-test report is the longest device message (protocol version 4).
const _: () = assert!(DEVICE_MAX_FRAME_LEN == 130);
const _: () = assert!(HOST_MAX_FRAME_LEN == 533);
// Device frames need one COBS code byte (payload below 254 bytes).
const _: () = assert!(<DeviceMsg as WireMessage>::MAX_POSTCARD_LEN + CRC_LEN < 254);
// A device frame leaves the 460 800 Bd UART (10 bits per byte) in under 3 ms.
const _: () = assert!(DEVICE_MAX_FRAME_LEN * 10 * 1_000_000 / 460_800 < 3_000);
