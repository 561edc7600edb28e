//! Consistent Overhead Byte Stuffing (Cheshire & Baker, 1999), without the trailing delimiter:
//! the `cobs` crate's encoder and decoders, with the errors this protocol reports.
//!
//! The encoded form of `n` bytes holds no zero byte and is at most [`max_encoded_len`]`(n)` bytes.
//! The crate's decoders take the first zero byte for the end of the frame; a frame that holds a
//! zero is rejected here first, by its offset, so that it counts as bad COBS and not as a bad
//! CRC of its first part.

/// Upper bound on the COBS encoding of `n` bytes: one code byte per started block of 254, and
/// one for an empty input (the protocol's frame sizes are derived from it, `size.rs`).
pub const fn max_encoded_len(n: usize) -> usize {
    n + n / 254 + 1
}

/// Why a COBS block could not be decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CobsError {
    /// A zero byte inside the encoded data (only the delimiter may be zero).
    ZeroByte {
        /// Offset of the zero byte in the encoded input.
        offset: usize,
    },
    /// A code byte points past the end of the input.
    Truncated {
        /// Bytes decoded before it.
        decoded: usize,
    },
    /// The decoded data does not fit in the output buffer.
    OutputFull,
}

/// Encodes `src` into `dst`, returning the encoded length, or `None` when `dst` is shorter than
/// [`max_encoded_len`]`(src.len())`.
pub fn encode(src: &[u8], dst: &mut [u8]) -> Option<usize> {
    if dst.len() < max_encoded_len(src.len()) {
        return None;
    }
    cobs::try_encode(src, dst).ok()
}

/// Decodes `src` (without its delimiter) into `dst`, returning the decoded length.
pub fn decode(src: &[u8], dst: &mut [u8]) -> Result<usize, CobsError> {
    check_no_zero(src)?;
    if src.is_empty() {
        return Ok(0);
    }
    cobs::decode(src, dst).map_err(error)
}

/// Decodes `buf` (without its delimiter) in place, returning the decoded length: the decoded
/// bytes are left at its start (the output never overtakes the input).
pub fn decode_in_place(buf: &mut [u8]) -> Result<usize, CobsError> {
    check_no_zero(buf)?;
    if buf.is_empty() {
        return Ok(0);
    }
    cobs::decode_in_place(buf).map_err(error)
}

fn check_no_zero(src: &[u8]) -> Result<(), CobsError> {
    match src.iter().position(|&b| b == 0) {
        Some(offset) => Err(CobsError::ZeroByte { offset }),
        None => Ok(()),
    }
}

/// The crate's error for input without zero bytes: an empty input is decoded before, so a
/// malformed frame is a code byte pointing past the end.
fn error(e: cobs::DecodeError) -> CobsError {
    match e {
        cobs::DecodeError::TargetBufTooSmall => CobsError::OutputFull,
        cobs::DecodeError::InvalidFrame { decoded_bytes } => CobsError::Truncated {
            decoded: decoded_bytes,
        },
        cobs::DecodeError::EmptyFrame => CobsError::Truncated { decoded: 0 },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn roundtrip(data: &[u8]) {
        let mut enc = [0u8; 1200];
        let n = encode(data, &mut enc).unwrap();
        assert!(n <= max_encoded_len(data.len()));
        assert!(!enc[..n].contains(&0), "encoded data holds a zero");
        let mut dec = [0u8; 1200];
        let m = decode(&enc[..n], &mut dec).unwrap();
        assert_eq!(&dec[..m], data);
        let mut in_place = enc;
        let m = decode_in_place(&mut in_place[..n]).unwrap();
        assert_eq!(&in_place[..m], data);
    }

    #[test]
    fn known_vectors() {
        // Vectors from the COBS paper / Wikipedia's table.
        let mut enc = [0u8; 300];
        let n = encode(&[0x00], &mut enc).unwrap();
        assert_eq!(&enc[..n], &[0x01, 0x01]);
        let n = encode(&[0x00, 0x00], &mut enc).unwrap();
        assert_eq!(&enc[..n], &[0x01, 0x01, 0x01]);
        let n = encode(&[0x11, 0x22, 0x00, 0x33], &mut enc).unwrap();
        assert_eq!(&enc[..n], &[0x03, 0x11, 0x22, 0x02, 0x33]);
        let n = encode(&[0x11, 0x00, 0x00, 0x00], &mut enc).unwrap();
        assert_eq!(&enc[..n], &[0x02, 0x11, 0x01, 0x01, 0x01]);
        // 01 … FE (254 bytes): one full block, no code byte after it.
        let run: std::vec::Vec<u8> = (1..=254).collect();
        let n = encode(&run, &mut enc).unwrap();
        assert_eq!(n, 255);
        assert_eq!((enc[0], &enc[1..n]), (0xFF, &run[..]));
    }

    #[test]
    fn roundtrips_around_block_boundaries() {
        for len in [0, 1, 2, 253, 254, 255, 256, 508, 509, 1000] {
            let nonzero: std::vec::Vec<u8> = (0..len).map(|i| (i % 255 + 1) as u8).collect();
            roundtrip(&nonzero);
            let mixed: std::vec::Vec<u8> = (0..len).map(|i| (i * 7 % 5) as u8).collect();
            roundtrip(&mixed);
        }
    }

    #[test]
    fn a_full_block_with_a_closing_code_byte_decodes_alike() {
        // Encoders differ on whether a final full block is followed by an empty block (0x01):
        // both forms decode to the same bytes.
        let run: std::vec::Vec<u8> = (1..=254).collect();
        let mut enc = std::vec![0xFF];
        enc.extend_from_slice(&run);
        enc.push(0x01);
        let mut dec = [0u8; 300];
        let m = decode(&enc, &mut dec).unwrap();
        assert_eq!(&dec[..m], &run[..]);
    }

    #[test]
    fn rejects_bad_input() {
        let mut dec = [0u8; 8];
        assert!(matches!(
            decode(&[0x05, 1, 2], &mut dec),
            Err(CobsError::Truncated { .. })
        ));
        assert_eq!(
            decode(&[0x03, 1, 0], &mut dec),
            Err(CobsError::ZeroByte { offset: 2 })
        );
        assert_eq!(
            decode(&[0x02, 1, 0, 0x02, 5], &mut dec),
            Err(CobsError::ZeroByte { offset: 2 })
        );
        assert_eq!(
            decode(&[0x0A, 1, 2, 3, 4, 5, 6, 7, 8, 9], &mut dec),
            Err(CobsError::OutputFull)
        );
        let mut buf = [0x05, 1, 2];
        assert!(matches!(
            decode_in_place(&mut buf),
            Err(CobsError::Truncated { .. })
        ));
        let mut buf = [0x02, 1, 0, 0x01];
        assert_eq!(
            decode_in_place(&mut buf),
            Err(CobsError::ZeroByte { offset: 2 })
        );
    }
}
