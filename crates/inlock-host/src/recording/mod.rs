//! InLock recordings: MCAP files written append-safe and read back tolerantly.
//!
//! # Layout
//!
//! The file is unchunked, uncompressed MCAP (profile `inlock`), so every record is on disk as
//! soon as it is flushed and a file cut at any byte keeps every complete record before the cut.
//! At the start, before any message:
//!
//! * metadata record `inlock`: `source`, `protocol_version`, `host_version`, `created_unix_ns`;
//! * attachments `config.toml`, `calibration.toml` and, for simulated runs, `scenario.toml`
//!   (media type `application/toml`).
//!
//! Channels (all `log_time` values are host receive times in ns; `publish_time` is the device
//! time `t_us × 1000` where the message has one; `sequence` is the wire sequence number):
//!
//! | topic | message encoding | schema | content |
//! |---|---|---|---|
//! | `/inlock/raw` | `inlock-wire` | none | every verified frame exactly as received: `COBS(postcard(Frame<DeviceMsg>) ++ CRC-32 LE) 0x00` |
//! | `/inlock/hello`, `/inlock/imu`, `/inlock/optical`, `/inlock/estimate`, `/inlock/status`, `/inlock/log`, `/inlock/pong` | `json` | `jsonschema` | the decoded message, field names as in `inlock_wire` |
//! | `/inlock/pose` | `cdr` | `ros2msg` `geometry_msgs/msg/PoseWithCovarianceStamped` | the device estimate, frame `map` |
//! | `/inlock/ground_truth` | `json` | `jsonschema` | [`GroundTruth`] (motion capture or simulator) |
//! | `/inlock/ground_truth/pose` | `cdr` | `ros2msg` `geometry_msgs/msg/PoseStamped` | the same, frame `map` |
//! | `/inlock/rejected` | `json` | `jsonschema` | bytes that failed verification, with the cause |
//! | `/inlock/link` | `json` | `jsonschema` | link events: disconnects, reconnects, the gap |
//! | `/inlock/replay/estimate`, `/inlock/replay/pose` | as above | | estimates recomputed on the host (`inlock estimate`) |
//! | `/inlock/adc_samples` (optional, added with its first message) | `inlock-adc-samples` | none | raw ADC counts at the sample rate ([`AdcSamples`]), from the twin at the sample level |
//!
//! A `SelftestReport` (the answer to `inlock selftest`) has no typed copy: it is kept on the raw
//! channel only, so that every recording has the same channel set.
//!
//! The raw channel is the source of truth: [`Recording::open`] decodes it and ignores the typed
//! copies, which are there for Foxglove, `ros2 bag` and Python users.

mod adc_samples;
mod reader;
mod schemas;
mod writer;

use std::path::PathBuf;

use inlock_wire::{DecodeError, DeviceMsg, Frame};
use serde::{Deserialize, Serialize};

use crate::scan;

pub use adc_samples::{AdcSamples, AdcSamplesError, MAX_CHANNELS as ADC_MAX_CHANNELS};
pub use reader::{ChannelInfo, Recording};
pub use writer::{RecordingWriter, device_time_us};

/// Topic of the optional raw ADC samples ([`AdcSamples`]).
pub const TOPIC_ADC_SAMPLES: &str = "/inlock/adc_samples";
/// Message encoding of [`TOPIC_ADC_SAMPLES`].
pub const ADC_SAMPLES_ENCODING: &str = "inlock-adc-samples";
/// Topic of the raw verified frames.
pub const TOPIC_RAW: &str = "/inlock/raw";
/// Message encoding of [`TOPIC_RAW`].
pub const RAW_ENCODING: &str = "inlock-wire";
/// Topic of the ROS 2 pose of the device estimate.
pub const TOPIC_POSE: &str = "/inlock/pose";
/// Topic of the ground truth.
pub const TOPIC_GROUND_TRUTH: &str = "/inlock/ground_truth";
/// Topic of the ground truth as ROS 2 `geometry_msgs/msg/PoseStamped`.
pub const TOPIC_GROUND_TRUTH_POSE: &str = "/inlock/ground_truth/pose";
/// Topic of rejected bytes.
pub const TOPIC_REJECTED: &str = "/inlock/rejected";
/// Topic of link events.
pub const TOPIC_LINK: &str = "/inlock/link";
/// Topic of host-side re-estimates.
pub const TOPIC_REPLAY_ESTIMATE: &str = "/inlock/replay/estimate";
/// ROS 2 pose of host-side re-estimates.
pub const TOPIC_REPLAY_POSE: &str = "/inlock/replay/pose";
/// MCAP profile written in the header.
pub const PROFILE: &str = "inlock";

/// What a recording is and how the estimator was set up.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RecordingMeta {
    /// Where the frames came from, e.g. `serial:/dev/ttyACM0` or `sim:scenario.toml seed 1`.
    pub source: String,
    /// The estimator configuration (TOML) the device or simulator ran.
    pub config_toml: String,
    /// The calibration (TOML) the device or simulator ran.
    pub calibration_toml: String,
    /// The simulator scenario (TOML), for simulated runs.
    pub scenario_toml: Option<String>,
}

/// A reference pose (motion capture or simulator truth), body → world.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GroundTruth {
    /// Time on the device clock, µs.
    pub t_us: u64,
    /// Position of the body origin (photodiode A) in the world frame, m.
    pub position_m: [f64; 3],
    /// Orientation body → world, Hamilton `[w, x, y, z]`.
    pub q_wxyz: [f64; 4],
}

/// A verified device frame as recorded.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedFrame {
    /// Host receive time, ns (Unix epoch for live recordings; the device clock for simulated).
    pub receive_time_ns: u64,
    /// The bytes exactly as received, trailing delimiter included.
    pub raw: Vec<u8>,
    /// The decoded frame.
    pub frame: Frame<DeviceMsg>,
}

/// Bytes that failed verification, as recorded.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Rejected {
    /// Host receive time, ns.
    pub receive_time_ns: u64,
    /// Why they were rejected ([`ErrorCause::name`]).
    pub cause: String,
    /// The decoder's message.
    pub error: String,
    /// Length received, bytes.
    pub len: u64,
    /// The bytes as hex (empty for frames too long to keep).
    pub bytes_hex: String,
}

/// Something that happened to the link.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinkEvent {
    /// Host time, ns.
    pub receive_time_ns: u64,
    /// `connected`, `disconnected` or `reconnected`.
    pub kind: String,
    /// Port and error text.
    pub detail: String,
    /// For `reconnected`: how long the device was away, s.
    pub gap_s: Option<f64>,
}

/// Errors of writing and reading recordings; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// The file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("{path}: MCAP: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The error.
        source: mcap::McapError,
    },
    /// The file is not MCAP, or an MCAP record is malformed.
    #[error("{path}: {source}")]
    Scan {
        /// The file.
        path: PathBuf,
        /// What was wrong, with the byte offset.
        source: scan::ScanError,
    },
    /// A valid MCAP file that is not an InLock recording.
    #[error("{path}: not an InLock recording: {detail}")]
    NotInlock {
        /// The file.
        path: PathBuf,
        /// What was missing.
        detail: String,
    },
    /// A recording made with another protocol version.
    #[error(
        "{path}: recorded with InLock protocol version {found}, this build reads versions {oldest} to {supported}"
    )]
    ProtocolVersion {
        /// The file.
        path: PathBuf,
        /// Its version.
        found: u16,
        /// Ours.
        supported: u16,
        /// The oldest we read.
        oldest: u16,
    },
    /// A raw frame in the file fails verification (the file was damaged after writing).
    #[error(
        "{path}: raw frame #{index} (record at byte offset {offset}) fails verification: {error}"
    )]
    BadRawFrame {
        /// The file.
        path: PathBuf,
        /// Index among the raw frames.
        index: usize,
        /// Byte offset of its record.
        offset: u64,
        /// The decoder's error.
        error: DecodeError,
    },
    /// A typed record (ground truth, metadata, events) does not parse.
    #[error("{path}: {what} at byte offset {offset}: {detail}")]
    BadRecord {
        /// The file.
        path: PathBuf,
        /// Which record.
        what: String,
        /// Byte offset.
        offset: u64,
        /// What was wrong.
        detail: String,
    },
    /// `write_raw` was given bytes that are not a valid frame.
    #[error("{path}: refusing to record an invalid frame: {error}")]
    InvalidFrame {
        /// The file.
        path: PathBuf,
        /// Why it is invalid.
        error: DecodeError,
    },
}

/// Result of this module.
pub type Result<T> = std::result::Result<T, RecordingError>;
