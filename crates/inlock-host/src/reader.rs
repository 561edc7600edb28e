//! Reading device frames from any byte stream (`std::io::Read`: a serial port, a file, a slice),
//! verifying them and counting what was rejected, by cause, and what was dropped, by sequence.

use std::io::{self, Read};

use inlock_wire::{
    Chunk, DEVICE_MAX_FRAME_LEN, DecodeError, DeviceMsg, ErrorCause, Frame, FrameAccumulator,
    decode_in_place,
};
use serde::{Deserialize, Serialize};

/// Counters of one link (or of a whole recording).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LinkStats {
    /// Bytes read.
    pub bytes: u64,
    /// Frames that passed verification.
    pub frames: u64,
    /// Frames missing according to sequence-number gaps.
    pub dropped: u64,
    /// Times the sequence number went backwards (the device restarted).
    pub seq_restarts: u64,
    /// Delimiters with nothing before them (restart markers, doubled delimiters; harmless).
    pub empty: u64,
    /// Frames longer than the longest device frame.
    pub too_long: u64,
    /// Frames that were not valid COBS.
    pub cobs: u64,
    /// Frames whose CRC did not match (or too short to hold one).
    pub crc: u64,
    /// Frames whose CRC matched but whose message did not decode (another protocol version).
    pub postcard: u64,
    /// Partial frames discarded when the link went away.
    pub truncated: u64,
    /// Times the link went away.
    pub disconnects: u64,
    /// Last sequence number seen.
    pub last_seq: Option<u32>,
}

impl LinkStats {
    /// Counts one rejected frame.
    pub fn count(&mut self, cause: ErrorCause) {
        let c = match cause {
            ErrorCause::Empty => &mut self.empty,
            ErrorCause::TooLong => &mut self.too_long,
            ErrorCause::Cobs => &mut self.cobs,
            ErrorCause::Crc => &mut self.crc,
            ErrorCause::Postcard => &mut self.postcard,
            ErrorCause::Truncated => &mut self.truncated,
        };
        *c += 1;
    }

    /// The counter of `cause`.
    pub fn by_cause(&self, cause: ErrorCause) -> u64 {
        match cause {
            ErrorCause::Empty => self.empty,
            ErrorCause::TooLong => self.too_long,
            ErrorCause::Cobs => self.cobs,
            ErrorCause::Crc => self.crc,
            ErrorCause::Postcard => self.postcard,
            ErrorCause::Truncated => self.truncated,
        }
    }

    /// Rejected frames of every cause except [`ErrorCause::Empty`].
    pub fn errors(&self) -> u64 {
        self.too_long + self.cobs + self.crc + self.postcard + self.truncated
    }

    /// Counts a verified frame's sequence number: gaps are drops, going backwards a restart.
    pub fn count_seq(&mut self, seq: u32) {
        self.frames += 1;
        if let Some(last) = self.last_seq {
            let gap = seq.wrapping_sub(last.wrapping_add(1));
            if gap != 0 {
                if gap < 0x8000_0000 {
                    self.dropped += u64::from(gap);
                } else {
                    self.seq_restarts += 1;
                }
            }
        }
        self.last_seq = Some(seq);
    }

    /// One line for a status display.
    pub fn summary(&self) -> String {
        format!(
            "{} frames, {} dropped (seq gaps), errors: crc {} cobs {} too_long {} postcard {} truncated {}, {} empty, {} restarts, {} disconnects",
            self.frames,
            self.dropped,
            self.crc,
            self.cobs,
            self.too_long,
            self.postcard,
            self.truncated,
            self.empty,
            self.seq_restarts,
            self.disconnects
        )
    }
}

/// What [`FrameReader::next_event`] found.
#[derive(Debug)]
pub enum Event<'a> {
    /// A verified frame and its bytes exactly as received (trailing delimiter included).
    Frame {
        /// Bytes as received.
        raw: &'a [u8],
        /// The decoded frame.
        frame: Frame<DeviceMsg>,
    },
    /// A rejected frame (already counted).
    Rejected {
        /// Its bytes as received, or empty when it was too long to keep.
        raw: &'a [u8],
        /// Why.
        cause: ErrorCause,
        /// The decoder's error (None for too-long frames).
        error: Option<DecodeError>,
        /// Bytes it had.
        len: usize,
    },
    /// No data arrived within the port's timeout.
    Idle,
    /// The stream ended (`read` returned 0).
    Eof,
}

enum Outcome {
    Frame(Frame<DeviceMsg>),
    Rejected {
        cause: ErrorCause,
        error: Option<DecodeError>,
        len: usize,
        keep: bool,
    },
    Idle,
    Eof,
}

/// Splits a byte stream into verified device frames. Never fails on line noise: bad bytes come
/// out as [`Event::Rejected`] and the reader resynchronises at the next delimiter.
#[derive(Debug)]
pub struct FrameReader<R> {
    inner: R,
    acc: FrameAccumulator<{ DEVICE_MAX_FRAME_LEN }>,
    buf: Vec<u8>,
    start: usize,
    end: usize,
    last: Vec<u8>,
    work: Vec<u8>,
    stats: LinkStats,
}

impl<R: Read> FrameReader<R> {
    /// A reader over `inner` with a 4 KiB read buffer.
    pub fn new(inner: R) -> Self {
        FrameReader {
            inner,
            acc: FrameAccumulator::new(),
            buf: vec![0; 4096],
            start: 0,
            end: 0,
            last: Vec::with_capacity(DEVICE_MAX_FRAME_LEN),
            work: Vec::with_capacity(DEVICE_MAX_FRAME_LEN),
            stats: LinkStats::default(),
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> &LinkStats {
        &self.stats
    }

    /// Mutable counters (the recorder adds disconnects).
    pub fn stats_mut(&mut self) -> &mut LinkStats {
        &mut self.stats
    }

    /// The underlying stream.
    pub fn get_mut(&mut self) -> &mut R {
        &mut self.inner
    }

    /// Replaces the stream (after a reconnect), discarding unread and partial bytes. Returns the
    /// length of a partial frame that was discarded (counted as [`ErrorCause::Truncated`]).
    pub fn replace_inner(&mut self, inner: R) -> usize {
        self.inner = inner;
        self.discard_partial()
    }

    /// Drops a partial frame and buffered bytes (the link went away); counts it as truncated.
    pub fn discard_partial(&mut self) -> usize {
        self.start = 0;
        self.end = 0;
        let n = self.acc.discard_pending();
        if n > 0 {
            self.stats.count(ErrorCause::Truncated);
        }
        n
    }

    /// Reads until the next frame, rejected frame, timeout or end of stream.
    pub fn next_event(&mut self) -> io::Result<Event<'_>> {
        let outcome = self.advance()?;
        Ok(match outcome {
            Outcome::Frame(frame) => Event::Frame {
                raw: &self.last,
                frame,
            },
            Outcome::Rejected {
                cause,
                error,
                len,
                keep,
            } => Event::Rejected {
                raw: if keep { &self.last } else { &[] },
                cause,
                error,
                len,
            },
            Outcome::Idle => Event::Idle,
            Outcome::Eof => Event::Eof,
        })
    }

    fn advance(&mut self) -> io::Result<Outcome> {
        loop {
            if self.start == self.end {
                match self.inner.read(&mut self.buf) {
                    Ok(0) => return Ok(Outcome::Eof),
                    Ok(n) => {
                        self.start = 0;
                        self.end = n;
                        self.stats.bytes += n as u64;
                    }
                    Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                    Err(e)
                        if matches!(
                            e.kind(),
                            io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock
                        ) =>
                    {
                        return Ok(Outcome::Idle);
                    }
                    Err(e) => return Err(e),
                }
            }
            let (used, chunk) = self.acc.feed(&self.buf[self.start..self.end]);
            self.start += used;
            match chunk {
                None => {}
                Some(Chunk::Empty) => self.stats.count(ErrorCause::Empty),
                Some(Chunk::TooLong { len }) => {
                    self.stats.count(ErrorCause::TooLong);
                    return Ok(Outcome::Rejected {
                        cause: ErrorCause::TooLong,
                        error: None,
                        len,
                        keep: false,
                    });
                }
                Some(Chunk::Frame(raw)) => {
                    self.last.clear();
                    self.last.extend_from_slice(raw);
                    // Decode in place in a reused copy: no scratch to zero per frame.
                    self.work.clear();
                    self.work.extend_from_slice(raw);
                    return Ok(match decode_in_place::<DeviceMsg>(&mut self.work) {
                        Ok(frame) => {
                            self.stats.count_seq(frame.seq);
                            Outcome::Frame(frame)
                        }
                        Err(e) => {
                            let cause = e.cause();
                            self.stats.count(cause);
                            Outcome::Rejected {
                                cause,
                                error: Some(e),
                                len: raw.len(),
                                keep: true,
                            }
                        }
                    });
                }
            }
        }
    }
}
