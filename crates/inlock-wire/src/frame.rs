//! Framing: `COBS(postcard(Frame) ++ CRC-32 LE) 0x00`, the encoder, the decoder and a streaming
//! accumulator that splits a byte stream at delimiters and never fails on line noise.

use core::fmt;

use serde::Serialize;

use crate::FRAME_DELIMITER;
use crate::cobs::{self, CobsError};
use crate::message::Frame;
use crate::size::{CRC_LEN, MAX_FRAME_LEN, MAX_PAYLOAD_LEN, WireMessage};

/// CRC-32/ISO-HDLC (polynomial 0x04C11DB7 reflected, init and xorout 0xFFFFFFFF; zlib's crc32).
/// One 256-entry table (1 KiB), small enough for the MCU.
#[cfg(not(feature = "fast-crc"))]
pub static CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);
/// CRC-32/ISO-HDLC, slice-by-16 (16 KiB of tables, several times faster; same values). Feature
/// `fast-crc`, for the host.
#[cfg(feature = "fast-crc")]
pub static CRC32: crc::Crc<u32, crc::Table<16>> =
    crc::Crc::<u32, crc::Table<16>>::new(&crc::CRC_32_ISO_HDLC);

/// Why a frame could not be encoded.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum EncodeError {
    /// The message does not serialise within the protocol's largest payload.
    TooLong,
    /// postcard failed for another reason.
    Postcard(postcard::Error),
    /// The output buffer is shorter than the encoded frame.
    BufferTooSmall {
        /// Bytes the frame needs.
        needed: usize,
        /// Bytes the buffer has.
        available: usize,
    },
}

impl fmt::Display for EncodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EncodeError::TooLong => {
                write!(
                    f,
                    "message longer than the {MAX_PAYLOAD_LEN}-byte payload limit"
                )
            }
            EncodeError::Postcard(e) => write!(f, "postcard serialisation failed: {e}"),
            EncodeError::BufferTooSmall { needed, available } => {
                write!(
                    f,
                    "output buffer of {available} bytes too small, frame needs {needed}"
                )
            }
        }
    }
}

impl core::error::Error for EncodeError {}

/// The cause of a rejected frame, for counters. Stable names via [`ErrorCause::name`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ErrorCause {
    /// A delimiter with nothing before it (a doubled delimiter or a sender's restart marker).
    /// Not an error of the link; counted apart from the others.
    Empty,
    /// More bytes than the longest frame before a delimiter.
    TooLong,
    /// Not valid COBS (a code byte pointing past the end).
    Cobs,
    /// The CRC did not match, or the frame was shorter than its CRC.
    Crc,
    /// The CRC matched but postcard could not decode the message (unknown variant, bad UTF-8,
    /// trailing bytes): a sender speaking another protocol version.
    Postcard,
    /// A partial frame discarded because the link went away (device unplugged) before its
    /// delimiter arrived.
    Truncated,
}

impl ErrorCause {
    /// Every cause, in counter order.
    pub const ALL: [ErrorCause; 6] = [
        ErrorCause::Empty,
        ErrorCause::TooLong,
        ErrorCause::Cobs,
        ErrorCause::Crc,
        ErrorCause::Postcard,
        ErrorCause::Truncated,
    ];

    /// Short stable name (used in counters, CSV and recordings).
    pub const fn name(self) -> &'static str {
        match self {
            ErrorCause::Empty => "empty",
            ErrorCause::TooLong => "too_long",
            ErrorCause::Cobs => "cobs",
            ErrorCause::Crc => "crc",
            ErrorCause::Postcard => "postcard",
            ErrorCause::Truncated => "truncated",
        }
    }

    /// Index into [`ErrorCause::ALL`].
    pub const fn index(self) -> usize {
        self as usize
    }

    /// The cause with this [`ErrorCause::name`].
    pub fn from_name(name: &str) -> Option<ErrorCause> {
        ErrorCause::ALL.into_iter().find(|c| c.name() == name)
    }
}

impl fmt::Display for ErrorCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why a frame was rejected.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DecodeError {
    /// No bytes before the delimiter.
    Empty,
    /// The frame is longer than the longest frame of its direction.
    TooLong {
        /// Bytes received, delimiter included.
        len: usize,
        /// The direction's [`WireMessage::MAX_FRAME_LEN`].
        max: usize,
    },
    /// Invalid COBS.
    Cobs(CobsError),
    /// Fewer decoded bytes than a CRC and one byte of message.
    TooShort {
        /// Decoded bytes.
        len: usize,
    },
    /// CRC mismatch.
    Crc {
        /// CRC carried by the frame.
        received: u32,
        /// CRC of the bytes before it.
        computed: u32,
    },
    /// The CRC matched but the message did not decode.
    Postcard(postcard::Error),
    /// The message decoded but bytes were left over before the CRC.
    TrailingBytes {
        /// Bytes left over.
        extra: usize,
    },
}

impl DecodeError {
    /// The counter this error belongs to.
    pub const fn cause(&self) -> ErrorCause {
        match self {
            DecodeError::Empty => ErrorCause::Empty,
            DecodeError::TooLong { .. } => ErrorCause::TooLong,
            DecodeError::Cobs(_) => ErrorCause::Cobs,
            DecodeError::TooShort { .. } | DecodeError::Crc { .. } => ErrorCause::Crc,
            DecodeError::Postcard(_) | DecodeError::TrailingBytes { .. } => ErrorCause::Postcard,
        }
    }
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DecodeError::Empty => f.write_str("empty frame"),
            DecodeError::TooLong { len, max } => {
                write!(f, "frame of {len} bytes exceeds the maximum of {max}")
            }
            DecodeError::Cobs(CobsError::ZeroByte { offset }) => {
                write!(f, "invalid COBS: zero byte at offset {offset}")
            }
            DecodeError::Cobs(CobsError::Truncated { decoded }) => {
                write!(
                    f,
                    "invalid COBS: a code byte points past the end ({decoded} bytes decoded before it)"
                )
            }
            DecodeError::Cobs(CobsError::OutputFull) => f.write_str("invalid COBS: too long"),
            DecodeError::TooShort { len } => {
                write!(f, "frame of {len} decoded bytes is shorter than its CRC")
            }
            DecodeError::Crc { received, computed } => {
                write!(
                    f,
                    "CRC mismatch: frame says {received:#010x}, bytes give {computed:#010x}"
                )
            }
            DecodeError::Postcard(e) => write!(f, "CRC ok but the message does not decode: {e}"),
            DecodeError::TrailingBytes { extra } => {
                write!(f, "CRC ok but {extra} bytes follow the message")
            }
        }
    }
}

impl core::error::Error for DecodeError {}

/// Encodes `frame` into `out` as a complete wire frame, delimiter included, and returns the
/// encoded bytes (a prefix of `out`). A buffer of [`WireMessage::MAX_FRAME_LEN`] always suffices.
pub fn encode<'a, M: Serialize>(
    frame: &Frame<M>,
    out: &'a mut [u8],
) -> Result<&'a [u8], EncodeError> {
    let mut payload = [0u8; MAX_PAYLOAD_LEN];
    let body_len = match postcard::to_slice(frame, &mut payload[..MAX_PAYLOAD_LEN - CRC_LEN]) {
        Ok(body) => body.len(),
        Err(postcard::Error::SerializeBufferFull) => return Err(EncodeError::TooLong),
        Err(e) => return Err(EncodeError::Postcard(e)),
    };
    let crc = CRC32.checksum(&payload[..body_len]);
    let total = body_len + CRC_LEN;
    payload[body_len..total].copy_from_slice(&crc.to_le_bytes());
    let needed = cobs::max_encoded_len(total) + 1;
    if out.len() < needed {
        return Err(EncodeError::BufferTooSmall {
            needed,
            available: out.len(),
        });
    }
    let Some(n) = cobs::encode(&payload[..total], out) else {
        return Err(EncodeError::BufferTooSmall {
            needed,
            available: out.len(),
        });
    };
    out[n] = FRAME_DELIMITER;
    Ok(&out[..=n])
}

/// Scratch for frames up to this many encoded bytes (every device frame).
const SMALL_SCRATCH: usize = crate::size::DEVICE_MAX_FRAME_LEN;

/// Decodes one frame received as `raw` (COBS bytes, with or without the trailing delimiter).
pub fn decode<M: WireMessage>(raw: &[u8]) -> Result<Frame<M>, DecodeError> {
    let body = raw.strip_suffix(&[FRAME_DELIMITER]).unwrap_or(raw);
    if body.is_empty() {
        return Err(DecodeError::Empty);
    }
    if body.len() + 1 > M::MAX_FRAME_LEN {
        return Err(DecodeError::TooLong {
            len: body.len() + 1,
            max: M::MAX_FRAME_LEN,
        });
    }
    // Decoded bytes are fewer than encoded ones. Device frames fit the small scratch, which
    // keeps the per-frame zeroing short; host frames (up to 533 bytes) take the large one.
    if body.len() <= SMALL_SCRATCH {
        let mut scratch = [0u8; SMALL_SCRATCH];
        let n = cobs::decode(body, &mut scratch).map_err(DecodeError::Cobs)?;
        verify_and_parse(&scratch[..n])
    } else {
        let mut scratch = [0u8; MAX_FRAME_LEN];
        let n = cobs::decode(body, &mut scratch).map_err(DecodeError::Cobs)?;
        verify_and_parse(&scratch[..n])
    }
}

/// Like [`decode`] but decodes the COBS in place in `raw` (no scratch copy); `raw` is left
/// holding the decoded bytes at its start.
pub fn decode_in_place<M: WireMessage>(raw: &mut [u8]) -> Result<Frame<M>, DecodeError> {
    let len = match raw.split_last() {
        Some((&FRAME_DELIMITER, rest)) => rest.len(),
        _ => raw.len(),
    };
    if len == 0 {
        return Err(DecodeError::Empty);
    }
    if len + 1 > M::MAX_FRAME_LEN {
        return Err(DecodeError::TooLong {
            len: len + 1,
            max: M::MAX_FRAME_LEN,
        });
    }
    let n = cobs::decode_in_place(&mut raw[..len]).map_err(DecodeError::Cobs)?;
    verify_and_parse(&raw[..n])
}

fn verify_and_parse<M: WireMessage>(decoded: &[u8]) -> Result<Frame<M>, DecodeError> {
    if decoded.len() <= CRC_LEN {
        return Err(DecodeError::TooShort { len: decoded.len() });
    }
    let (body, crc_bytes) = decoded.split_at(decoded.len() - CRC_LEN);
    let received = u32::from_le_bytes([crc_bytes[0], crc_bytes[1], crc_bytes[2], crc_bytes[3]]);
    let computed = CRC32.checksum(body);
    if received != computed {
        return Err(DecodeError::Crc { received, computed });
    }
    match postcard::take_from_bytes::<Frame<M>>(body) {
        Ok((frame, [])) => Ok(frame),
        Ok((_, rest)) => Err(DecodeError::TrailingBytes { extra: rest.len() }),
        Err(e) => Err(DecodeError::Postcard(e)),
    }
}

/// What [`FrameAccumulator::feed`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Chunk<'a> {
    /// The bytes of one frame exactly as received, the trailing delimiter included; pass them to
    /// [`decode`]. Valid until the next call to `feed`.
    Frame(&'a [u8]),
    /// A delimiter with nothing before it.
    Empty,
    /// More than the accumulator's capacity arrived before a delimiter; the bytes were dropped.
    TooLong {
        /// Bytes received up to and including the delimiter.
        len: usize,
    },
}

/// Splits a byte stream into frames at delimiters, holding at most `N` bytes (default
/// [`MAX_FRAME_LEN`]). It cannot fail: noise ends up in a [`Chunk`] that [`decode`] rejects.
///
/// ```
/// # use inlock_wire::{Chunk, FrameAccumulator};
/// let mut acc = FrameAccumulator::<64>::new();
/// let mut input: &[u8] = &[0x02, 0x11, 0x00, 0x00];
/// let mut frames = 0;
/// while !input.is_empty() {
///     let (used, chunk) = acc.feed(input);
///     if let Some(Chunk::Frame(raw)) = chunk {
///         assert_eq!(raw, &[0x02, 0x11, 0x00]);
///         frames += 1;
///     }
///     input = &input[used..];
/// }
/// assert_eq!(frames, 1);
/// ```
#[derive(Debug, Clone)]
pub struct FrameAccumulator<const N: usize = MAX_FRAME_LEN> {
    buf: [u8; N],
    len: usize,
    /// Bytes seen in the current frame beyond `buf` (0 unless the frame is too long).
    overflow: usize,
    /// The previous call handed out the buffer; clear it before using it again.
    reset_pending: bool,
}

impl<const N: usize> Default for FrameAccumulator<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> FrameAccumulator<N> {
    /// An empty accumulator.
    pub const fn new() -> Self {
        FrameAccumulator {
            buf: [0; N],
            len: 0,
            overflow: 0,
            reset_pending: false,
        }
    }

    fn clear_if_pending(&mut self) {
        if self.reset_pending {
            self.len = 0;
            self.overflow = 0;
            self.reset_pending = false;
        }
    }

    /// Bytes of an unfinished frame held now.
    pub fn pending_len(&mut self) -> usize {
        self.clear_if_pending();
        self.len + self.overflow
    }

    /// Drops an unfinished frame (the link went away); returns how many bytes it had.
    pub fn discard_pending(&mut self) -> usize {
        let n = self.pending_len();
        self.len = 0;
        self.overflow = 0;
        n
    }

    /// Consumes bytes from `input` up to and including the first delimiter. Returns how many
    /// bytes were consumed and, when a delimiter was among them, what it ended.
    pub fn feed(&mut self, input: &[u8]) -> (usize, Option<Chunk<'_>>) {
        self.clear_if_pending();
        match input.iter().position(|&b| b == FRAME_DELIMITER) {
            None => {
                self.append(input);
                (input.len(), None)
            }
            Some(p) => {
                self.append(&input[..=p]);
                self.reset_pending = true;
                let total = self.len + self.overflow;
                let chunk = if total == 1 {
                    Chunk::Empty
                } else if self.overflow > 0 {
                    Chunk::TooLong { len: total }
                } else {
                    Chunk::Frame(&self.buf[..self.len])
                };
                (p + 1, Some(chunk))
            }
        }
    }

    fn append(&mut self, bytes: &[u8]) {
        if self.overflow > 0 {
            self.overflow += bytes.len();
            return;
        }
        let room = N - self.len;
        if bytes.len() <= room {
            self.buf[self.len..self.len + bytes.len()].copy_from_slice(bytes);
            self.len += bytes.len();
        } else {
            self.overflow = self.len + bytes.len();
            self.len = 0;
        }
    }
}
