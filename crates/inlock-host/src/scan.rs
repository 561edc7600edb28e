//! A tolerant linear reader of MCAP files: every complete record up to the end of the file or
//! up to a cut (a recording whose writer died), without needing the summary section.
//!
//! InLock writes unchunked MCAP, so each message is its own top-level record and a file cut at
//! any byte keeps every record that ends before the cut. Chunked files from other tools are
//! read too (uncompressed chunks; compressed ones only where the `mcap` crate was built with
//! the decompressor).

use std::borrow::Cow;

use mcap::records::Record;

/// How the scan ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ScanEnd {
    /// Footer and closing magic present: the writer finished the file.
    Complete,
    /// The file stops early (a crash or a copy in progress); everything before is intact.
    Truncated {
        /// Byte offset of the first incomplete record (or of the missing closing magic).
        offset: u64,
    },
}

/// Why a file could not be scanned.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ScanError {
    /// The first eight bytes are not MCAP's magic.
    #[error("not an MCAP file: it starts with {found} instead of 89 4d 43 41 50 30 0d 0a")]
    NotMcap {
        /// The bytes found, as hex.
        found: String,
    },
    /// A complete record whose body does not parse.
    #[error("malformed MCAP record (opcode {opcode:#04x}) at byte offset {offset}: {detail}")]
    Malformed {
        /// Offset of the record's opcode byte.
        offset: u64,
        /// Its opcode.
        opcode: u8,
        /// What the parser said.
        detail: String,
    },
}

/// A record and the byte offset of its opcode in the file (for records inside a chunk, the
/// chunk's offset).
#[derive(Debug)]
pub struct Located<'a> {
    /// Offset of the opcode byte (or of the enclosing chunk).
    pub offset: u64,
    /// The record.
    pub record: Record<'a>,
}

/// Reads every complete record of `buf` in file order; chunk contents are expanded in place.
pub fn scan(buf: &[u8]) -> Result<(Vec<Located<'_>>, ScanEnd), ScanError> {
    let magic = mcap::MAGIC;
    if buf.len() < magic.len() || &buf[..magic.len()] != magic {
        let found: Vec<String> = buf.iter().take(8).map(|b| format!("{b:02x}")).collect();
        if !buf.is_empty() && buf.len() < magic.len() && magic.starts_with(buf) {
            // A file cut inside its own magic: an empty, truncated recording.
            return Ok((Vec::new(), ScanEnd::Truncated { offset: 0 }));
        }
        let found = if found.is_empty() {
            "nothing (empty file)".to_string()
        } else {
            found.join(" ")
        };
        return Err(ScanError::NotMcap { found });
    }
    let mut pos = magic.len();
    let mut out = Vec::new();
    loop {
        if pos == buf.len() {
            return Ok((out, ScanEnd::Truncated { offset: pos as u64 }));
        }
        let Some(head) = buf.get(pos..pos + 9) else {
            return Ok((out, ScanEnd::Truncated { offset: pos as u64 }));
        };
        let opcode = head[0];
        let len = u64::from_le_bytes([
            head[1], head[2], head[3], head[4], head[5], head[6], head[7], head[8],
        ]);
        let start = pos + 9;
        let end = usize::try_from(len).ok().and_then(|l| start.checked_add(l));
        let Some(body) = end.and_then(|e| buf.get(start..e)) else {
            return Ok((out, ScanEnd::Truncated { offset: pos as u64 }));
        };
        let offset = pos as u64;
        let malformed = |detail: String| ScanError::Malformed {
            offset,
            opcode,
            detail,
        };
        let record = mcap::parse_record(opcode, body).map_err(|e| malformed(e.to_string()))?;
        pos = start + body.len();
        match record {
            Record::Chunk { header, data } => {
                let data: &[u8] = match data {
                    Cow::Borrowed(d) => d,
                    Cow::Owned(_) => return Err(malformed("unexpected owned chunk".into())),
                };
                let reader = mcap::read::ChunkReader::new(header, data)
                    .map_err(|e| malformed(format!("chunk: {e}")))?;
                for inner in reader {
                    let record = inner.map_err(|e| malformed(format!("inside chunk: {e}")))?;
                    out.push(Located { offset, record });
                }
            }
            Record::Footer(_) => {
                out.push(Located { offset, record });
                return if buf.get(pos..pos + magic.len()) == Some(magic) {
                    Ok((out, ScanEnd::Complete))
                } else {
                    Ok((out, ScanEnd::Truncated { offset: pos as u64 }))
                };
            }
            record => out.push(Located { offset, record }),
        }
    }
}
