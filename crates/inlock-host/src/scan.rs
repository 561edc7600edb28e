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
    let mut sc = Scanner::new(buf)?;
    let mut out = Vec::new();
    for r in sc.by_ref() {
        out.push(r?);
    }
    Ok((
        out,
        sc.end().unwrap_or(ScanEnd::Truncated {
            offset: buf.len() as u64,
        }),
    ))
}

/// Streaming form of [`scan`]: yields records one at a time (memory stays flat however long
/// the file), then [`Scanner::end`] says how the file ended.
#[derive(Debug)]
pub struct Scanner<'a> {
    buf: &'a [u8],
    pos: usize,
    pending: std::collections::VecDeque<Located<'a>>,
    end: Option<ScanEnd>,
    failed: bool,
}

impl<'a> Scanner<'a> {
    /// Checks the magic and positions the scanner after it.
    pub fn new(buf: &'a [u8]) -> Result<Self, ScanError> {
        let magic = mcap::MAGIC;
        let mut sc = Scanner {
            buf,
            pos: magic.len(),
            pending: Default::default(),
            end: None,
            failed: false,
        };
        if buf.len() < magic.len() || &buf[..magic.len()] != magic {
            if !buf.is_empty() && buf.len() < magic.len() && magic.starts_with(buf) {
                // A file cut inside its own magic: an empty, truncated recording.
                sc.end = Some(ScanEnd::Truncated { offset: 0 });
                return Ok(sc);
            }
            let found: Vec<String> = buf.iter().take(8).map(|b| format!("{b:02x}")).collect();
            let found = if found.is_empty() {
                "nothing (empty file)".to_string()
            } else {
                found.join(" ")
            };
            return Err(ScanError::NotMcap { found });
        }
        Ok(sc)
    }

    /// How the file ended, once the iterator is exhausted (None before, or after an error).
    pub fn end(&self) -> Option<ScanEnd> {
        if self.pending.is_empty() {
            self.end.clone()
        } else {
            None
        }
    }

    /// One record: `Ok(None)` at the end, `Ok(Some(None))` after an empty chunk.
    fn step(&mut self) -> Result<Option<Option<Located<'a>>>, ScanError> {
        let buf = self.buf;
        let magic = mcap::MAGIC;
        let pos = self.pos;
        if pos == buf.len() {
            self.end = Some(ScanEnd::Truncated { offset: pos as u64 });
            return Ok(None);
        }
        let Some(head) = buf.get(pos..pos + 9) else {
            self.end = Some(ScanEnd::Truncated { offset: pos as u64 });
            return Ok(None);
        };
        let opcode = head[0];
        let len = u64::from_le_bytes([
            head[1], head[2], head[3], head[4], head[5], head[6], head[7], head[8],
        ]);
        let start = pos + 9;
        let end = usize::try_from(len).ok().and_then(|l| start.checked_add(l));
        let Some(body) = end.and_then(|e| buf.get(start..e)) else {
            self.end = Some(ScanEnd::Truncated { offset: pos as u64 });
            return Ok(None);
        };
        let offset = pos as u64;
        let malformed = |detail: String| ScanError::Malformed {
            offset,
            opcode,
            detail,
        };
        let record = mcap::parse_record(opcode, body).map_err(|e| malformed(e.to_string()))?;
        self.pos = start + body.len();
        match record {
            Record::Chunk { header, data } => {
                let data: &'a [u8] = match data {
                    Cow::Borrowed(d) => d,
                    Cow::Owned(_) => return Err(malformed("unexpected owned chunk".into())),
                };
                let reader = mcap::read::ChunkReader::new(header, data)
                    .map_err(|e| malformed(format!("chunk: {e}")))?;
                for inner in reader {
                    let record = inner.map_err(|e| malformed(format!("inside chunk: {e}")))?;
                    self.pending.push_back(Located { offset, record });
                }
                Ok(Some(self.pending.pop_front()))
            }
            Record::Footer(_) => {
                self.end = Some(
                    if buf.get(self.pos..self.pos + magic.len()) == Some(magic) {
                        ScanEnd::Complete
                    } else {
                        ScanEnd::Truncated {
                            offset: self.pos as u64,
                        }
                    },
                );
                Ok(Some(Some(Located { offset, record })))
            }
            record => Ok(Some(Some(Located { offset, record }))),
        }
    }
}

impl<'a> Iterator for Scanner<'a> {
    type Item = Result<Located<'a>, ScanError>;

    fn next(&mut self) -> Option<Self::Item> {
        if let Some(r) = self.pending.pop_front() {
            return Some(Ok(r));
        }
        loop {
            if self.failed || self.end.is_some() {
                return None;
            }
            match self.step() {
                Ok(None) => return None,
                Ok(Some(None)) => continue,
                Ok(Some(Some(r))) => return Some(Ok(r)),
                Err(e) => {
                    self.failed = true;
                    return Some(Err(e));
                }
            }
        }
    }
}
