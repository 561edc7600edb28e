//! Consistent Overhead Byte Stuffing (Cheshire & Baker, 1999), without the trailing delimiter.
//!
//! The encoded form of `n` bytes holds no zero byte and is at most [`max_encoded_len`]`(n)` bytes.

/// Upper bound on the COBS encoding of `n` bytes: one code byte per started block of 254.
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
        /// Offset of the code byte.
        offset: usize,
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
    let mut code_at = 0usize;
    let mut out = 1usize;
    let mut code = 1u8;
    for &b in src {
        if b == 0 {
            dst[code_at] = code;
            code_at = out;
            out += 1;
            code = 1;
        } else {
            dst[out] = b;
            out += 1;
            code += 1;
            if code == 0xFF {
                dst[code_at] = code;
                code_at = out;
                out += 1;
                code = 1;
            }
        }
    }
    dst[code_at] = code;
    Some(out)
}

/// Decodes `src` (without its delimiter) into `dst`, returning the decoded length.
pub fn decode(src: &[u8], dst: &mut [u8]) -> Result<usize, CobsError> {
    let mut i = 0usize;
    let mut out = 0usize;
    while i < src.len() {
        let code = src[i];
        if code == 0 {
            return Err(CobsError::ZeroByte { offset: i });
        }
        let run = usize::from(code) - 1;
        let start = i + 1;
        let end = start + run;
        let Some(block) = src.get(start..end) else {
            return Err(CobsError::Truncated { offset: i });
        };
        if let Some(z) = block.iter().position(|&b| b == 0) {
            return Err(CobsError::ZeroByte { offset: start + z });
        }
        let Some(slot) = dst.get_mut(out..out + run) else {
            return Err(CobsError::OutputFull);
        };
        slot.copy_from_slice(block);
        out += run;
        i = end;
        if code != 0xFF && i < src.len() {
            let Some(z) = dst.get_mut(out) else {
                return Err(CobsError::OutputFull);
            };
            *z = 0;
            out += 1;
        }
    }
    Ok(out)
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
    }

    #[test]
    fn known_vectors() {
        // Vectors from the COBS paper / Wikipedia's table.
        let mut enc = [0u8; 16];
        let n = encode(&[0x00], &mut enc).unwrap();
        assert_eq!(&enc[..n], &[0x01, 0x01]);
        let n = encode(&[0x00, 0x00], &mut enc).unwrap();
        assert_eq!(&enc[..n], &[0x01, 0x01, 0x01]);
        let n = encode(&[0x11, 0x22, 0x00, 0x33], &mut enc).unwrap();
        assert_eq!(&enc[..n], &[0x03, 0x11, 0x22, 0x02, 0x33]);
        let n = encode(&[0x11, 0x00, 0x00, 0x00], &mut enc).unwrap();
        assert_eq!(&enc[..n], &[0x02, 0x11, 0x01, 0x01, 0x01]);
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
    fn rejects_bad_input() {
        let mut dec = [0u8; 8];
        assert_eq!(
            decode(&[0x05, 1, 2], &mut dec),
            Err(CobsError::Truncated { offset: 0 })
        );
        assert_eq!(
            decode(&[0x03, 1, 0], &mut dec),
            Err(CobsError::ZeroByte { offset: 2 })
        );
        assert_eq!(
            decode(&[0x0A, 1, 2, 3, 4, 5, 6, 7, 8, 9], &mut dec),
            Err(CobsError::OutputFull)
        );
    }
}
