//! The link loop: read a link, verify, hand every frame to a sink (a recording, or the bridge's
//! outputs, which record too), survive noise and unplugs. Generic over the link so tests drive
//! it with pseudo-terminals or in-memory streams.

use std::io::{self, Read};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use inlock_wire::{DeviceMsg, ErrorCause, Frame};

use crate::reader::{Event, FrameReader, LinkStats};
use crate::recording::{LinkEvent, RecordingError, RecordingWriter};

/// A source of byte streams that can be (re)opened: a serial port path, a test pipe.
pub trait Link {
    /// The open stream.
    type Port: Read;
    /// Opens (or reopens after an unplug) the stream.
    fn open(&mut self) -> io::Result<Self::Port>;
    /// Name for messages and the recording.
    fn name(&self) -> String;
}

/// A serial port by path (re-resolved on every open, so a symlink or a re-enumerated device
/// node works).
#[derive(Debug, Clone)]
pub struct SerialLink {
    /// Device path.
    pub path: std::path::PathBuf,
    /// Baud rate.
    pub baud: u32,
    /// Read timeout (bounds how late Ctrl-C and unplugs are noticed).
    pub timeout: Duration,
}

impl Link for SerialLink {
    type Port = serialport::TTYPort;
    fn open(&mut self) -> io::Result<Self::Port> {
        crate::serial::open(&self.path, self.baud, self.timeout)
    }
    fn name(&self) -> String {
        format!("serial:{}", self.path.display())
    }
}

/// Where [`record`] puts what the link delivers, in arrival order. Only the sink's file can
/// fail; the link's bytes never do.
pub trait FrameSink {
    /// A verified frame, `raw` as received (delimiter included), that arrived at `at_ns`.
    fn frame(
        &mut self,
        at_ns: u64,
        raw: &[u8],
        frame: &Frame<DeviceMsg>,
    ) -> Result<(), RecordingError>;
    /// Bytes that failed verification: why (`cause`, `error`) and how many there were.
    fn rejected(
        &mut self,
        at_ns: u64,
        raw: &[u8],
        cause: ErrorCause,
        error: &str,
        len: usize,
    ) -> Result<(), RecordingError>;
    /// The link connected, went away or came back.
    fn link_event(&mut self, event: &LinkEvent) -> Result<(), RecordingError>;
    /// Nothing arrived within the link's read timeout, or the link is away: time for periodic
    /// work.
    fn idle(&mut self, _now_ns: u64) -> Result<(), RecordingError> {
        Ok(())
    }
    /// Makes what was handed over durable (every `flush_every`, after a disconnect, at the
    /// end).
    fn flush(&mut self) -> Result<(), RecordingError>;
}

impl FrameSink for RecordingWriter {
    fn frame(
        &mut self,
        at_ns: u64,
        raw: &[u8],
        frame: &Frame<DeviceMsg>,
    ) -> Result<(), RecordingError> {
        self.write_frame(at_ns, raw, frame)
    }
    fn rejected(
        &mut self,
        at_ns: u64,
        raw: &[u8],
        cause: ErrorCause,
        error: &str,
        len: usize,
    ) -> Result<(), RecordingError> {
        self.write_rejected(at_ns, raw, cause, error, len)
    }
    fn link_event(&mut self, event: &LinkEvent) -> Result<(), RecordingError> {
        self.write_link_event(event)
    }
    fn flush(&mut self) -> Result<(), RecordingError> {
        RecordingWriter::flush(self)
    }
}

/// Knobs of [`record`].
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// Stop after this long.
    pub duration: Option<Duration>,
    /// How often to retry opening an unplugged link.
    pub reconnect_poll: Duration,
    /// Wait for a device that went away (false: stop at the first disconnect).
    pub reconnect: bool,
    /// How often to flush the file and report status.
    pub flush_every: Duration,
}

impl Default for RecordOptions {
    fn default() -> Self {
        RecordOptions {
            duration: None,
            reconnect_poll: Duration::from_millis(200),
            reconnect: true,
            flush_every: Duration::from_millis(200),
        }
    }
}

/// Why [`record`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// The stop flag was raised (Ctrl-C).
    Stopped,
    /// The duration elapsed.
    Duration,
    /// The link went away and reconnecting was off.
    Disconnected,
}

/// Errors of [`record`]: only the sink's file can stop it, never the link's bytes.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The first open failed.
    #[error("cannot open {link}: {source}")]
    Open {
        /// The link.
        link: String,
        /// Why.
        source: io::Error,
    },
    /// Writing the recording failed.
    #[error(transparent)]
    Recording(#[from] RecordingError),
}

/// Host time, ns since the Unix epoch.
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// Reads `link` into `sink` until `stop`, the duration, or (without reconnecting) a disconnect.
/// `status` is called every `flush_every` with the counters and the elapsed time.
pub fn record<L: Link, S: FrameSink>(
    link: &mut L,
    sink: &mut S,
    stop: &AtomicBool,
    opts: &RecordOptions,
    mut status: impl FnMut(&LinkStats, Duration),
) -> Result<(StopReason, LinkStats), RecordError> {
    let name = link.name();
    let port = link.open().map_err(|source| RecordError::Open {
        link: name.clone(),
        source,
    })?;
    sink.link_event(&LinkEvent {
        receive_time_ns: now_ns(),
        kind: "connected".into(),
        detail: name.clone(),
        gap_s: None,
    })?;
    let mut reader = FrameReader::new(port);
    let start = Instant::now();
    let mut last_flush = Instant::now();
    let reason = 'outer: loop {
        if stop.load(Ordering::Relaxed) {
            break StopReason::Stopped;
        }
        if opts.duration.is_some_and(|d| start.elapsed() >= d) {
            break StopReason::Duration;
        }
        if last_flush.elapsed() >= opts.flush_every {
            sink.flush()?;
            status(reader.stats(), start.elapsed());
            last_flush = Instant::now();
        }
        let lost = match reader.next_event() {
            Ok(Event::Frame { raw, frame }) => {
                sink.frame(now_ns(), raw, &frame)?;
                None
            }
            Ok(Event::Rejected {
                raw,
                cause,
                error,
                len,
            }) => {
                let text = error
                    .map(|e| e.to_string())
                    .unwrap_or_else(|| format!("{len} bytes before a delimiter"));
                sink.rejected(now_ns(), raw, cause, &text, len)?;
                None
            }
            Ok(Event::Idle) => {
                sink.idle(now_ns())?;
                None
            }
            Ok(Event::Eof) => Some("end of stream".to_string()),
            Err(e) => Some(e.to_string()),
        };
        let Some(why) = lost else { continue };
        // The link went away: keep everything, mark the gap, wait for the device.
        let lost_at = Instant::now();
        let partial = reader.discard_partial();
        reader.stats_mut().disconnects += 1;
        if partial > 0 {
            sink.rejected(
                now_ns(),
                &[],
                inlock_wire::ErrorCause::Truncated,
                "partial frame when the link went away",
                partial,
            )?;
        }
        sink.link_event(&LinkEvent {
            receive_time_ns: now_ns(),
            kind: "disconnected".into(),
            detail: format!("{name}: {why}"),
            gap_s: None,
        })?;
        sink.flush()?;
        status(reader.stats(), start.elapsed());
        if !opts.reconnect {
            break StopReason::Disconnected;
        }
        loop {
            if stop.load(Ordering::Relaxed) {
                break 'outer StopReason::Stopped;
            }
            if opts.duration.is_some_and(|d| start.elapsed() >= d) {
                break 'outer StopReason::Duration;
            }
            std::thread::sleep(opts.reconnect_poll);
            sink.idle(now_ns())?;
            if let Ok(port) = link.open() {
                reader.replace_inner(port);
                sink.link_event(&LinkEvent {
                    receive_time_ns: now_ns(),
                    kind: "reconnected".into(),
                    detail: name.clone(),
                    gap_s: Some(lost_at.elapsed().as_secs_f64()),
                })?;
                break;
            }
        }
    };
    sink.flush()?;
    let stats = reader.stats().clone();
    status(&stats, start.elapsed());
    Ok((reason, stats))
}
