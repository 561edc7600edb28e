//! [`RecordingWriter`]: an append-safe MCAP file, flushed record by record.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use inlock_wire::{DeviceMsg, ErrorCause, EstimateMsg, Frame, PROTOCOL_VERSION, decode};
use mcap::records::MessageHeader;
use serde::Serialize;

use super::schemas::{self, Channels};
use super::{GroundTruth, LinkEvent, PROFILE, RecordingError, RecordingMeta, Rejected, Result};
use crate::clock::ClockModel;
use crate::reader::LinkStats;
use crate::ros2;

/// Writes a recording. Every verified frame goes to the raw channel and its typed channel;
/// call [`RecordingWriter::flush`] now and then so a crash loses at most the last moments.
pub struct RecordingWriter {
    path: PathBuf,
    mcap: mcap::Writer<BufWriter<File>>,
    ch: Channels,
    other_seq: u32,
    frames: u64,
    /// Frames of the ROS 2 poses.
    ros_frames: ros2::FrameConfig,
    /// Device → host time of the frames written, for the poses' stamps.
    clock: ClockModel,
    /// The latest stamp given, ns ([`Self::stamp`]).
    last_stamp_ns: std::cell::Cell<u64>,
    /// The raw-sample channel, once its first block is written.
    adc_channel: Option<u16>,
    adc_seq: u32,
}

impl std::fmt::Debug for RecordingWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingWriter")
            .field("path", &self.path)
            .field("frames", &self.frames)
            .finish()
    }
}

fn now_unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

impl RecordingWriter {
    /// Creates (or replaces) `path` and writes the metadata and attachments.
    pub fn create(path: impl AsRef<Path>, meta: &RecordingMeta) -> Result<Self> {
        Self::create_at(path, meta, now_unix_ns())
    }

    /// Like [`RecordingWriter::create`] with the `created_unix_ns` metadata given instead of
    /// read from the clock, so that a simulator run is reproducible byte for byte.
    pub fn create_at(
        path: impl AsRef<Path>,
        meta: &RecordingMeta,
        created_unix_ns: u64,
    ) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let file = File::create(&path).map_err(|source| RecordingError::Io {
            path: path.clone(),
            source,
        })?;
        let m = |source| RecordingError::Mcap {
            path: path.clone(),
            source,
        };
        let opts = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(format!("inlock-host {}", env!("CARGO_PKG_VERSION")))
            .use_chunks(false)
            .compression(None);
        let mut w = opts
            .create(BufWriter::with_capacity(64 * 1024, file))
            .map_err(m)?;

        let created = created_unix_ns;
        let mut md = BTreeMap::new();
        md.insert("source".to_string(), meta.source.clone());
        md.insert("protocol_version".to_string(), PROTOCOL_VERSION.to_string());
        md.insert(
            "host_version".to_string(),
            env!("CARGO_PKG_VERSION").to_string(),
        );
        md.insert("created_unix_ns".to_string(), created.to_string());
        w.write_metadata(&mcap::records::Metadata {
            name: "inlock".into(),
            metadata: md,
        })
        .map_err(m)?;
        let mut attach = |name: &str, text: &str| {
            w.attach(&mcap::Attachment {
                log_time: created,
                create_time: created,
                name: name.to_string(),
                media_type: "application/toml".to_string(),
                data: std::borrow::Cow::Borrowed(text.as_bytes()),
            })
        };
        attach("config.toml", &meta.config_toml).map_err(m)?;
        attach("calibration.toml", &meta.calibration_toml).map_err(m)?;
        if let Some(s) = &meta.scenario_toml {
            attach("scenario.toml", s).map_err(m)?;
        }

        let ch = schemas::add_channels(&mut w).map_err(m)?;
        let mut wr = RecordingWriter {
            path,
            mcap: w,
            ch,
            other_seq: 0,
            frames: 0,
            ros_frames: ros2::FrameConfig::default(),
            clock: ClockModel::new(),
            last_stamp_ns: std::cell::Cell::new(0),
            adc_channel: None,
            adc_seq: 0,
        };
        wr.flush()?;
        Ok(wr)
    }

    /// Sets the frames (names, beacon in the map, receiver mount) of the ROS 2 poses written
    /// from now on (default: [`ros2::FrameConfig::default`]).
    pub fn set_ros2_frames(&mut self, frames: ros2::FrameConfig) {
        self.ros_frames = frames;
    }

    /// The device → host clock model fitted on the frames written so far.
    pub fn clock(&self) -> &ClockModel {
        &self.clock
    }

    /// Replaces the clock model (before the first frame; the throughput benchmark's baseline
    /// runs [`ClockModel::batch_reference`]).
    #[doc(hidden)]
    pub fn set_clock_model(&mut self, clock: ClockModel) {
        self.clock = clock;
    }

    /// The stamp of a measurement at device time `t_us`: its host time by the clock model (the
    /// device time itself before any frame).
    /// Never earlier than the last stamp given: a clock model refitted on a burst of frames
    /// must not send a consumer's time backwards.
    fn stamp(&self, t_us: u64) -> ros2::Time {
        let ns = self
            .clock
            .to_host_ns(t_us)
            .unwrap_or(t_us.saturating_mul(1000))
            .max(self.last_stamp_ns.get());
        self.last_stamp_ns.set(ns);
        ros2::Time::from_ns(ns)
    }

    /// CDR bytes of the robot's pose for estimate `e`, stamped at its measurement time.
    fn pose_cdr(&self, e: &EstimateMsg) -> Vec<u8> {
        let pose = ros2::pose::robot_pose(e, &self.ros_frames);
        ros2::pose_with_covariance_stamped(self.stamp(e.t_us), &self.ros_frames.map_frame, &pose)
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Verified frames written so far.
    pub fn frames_written(&self) -> u64 {
        self.frames
    }

    fn m(&self) -> impl Fn(mcap::McapError) -> RecordingError + '_ {
        |source| RecordingError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    fn put(
        &mut self,
        channel: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<()> {
        let header = MessageHeader {
            channel_id: channel,
            sequence,
            log_time,
            publish_time,
        };
        match self.mcap.write_to_known_channel(&header, data) {
            Ok(()) => Ok(()),
            Err(source) => Err(RecordingError::Mcap {
                path: self.path.clone(),
                source,
            }),
        }
    }

    fn put_json<T: Serialize>(
        &mut self,
        channel: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        value: &T,
    ) -> Result<()> {
        let data = serde_json::to_vec(value).map_err(|e| RecordingError::BadRecord {
            path: self.path.clone(),
            what: "JSON encoding".into(),
            offset: 0,
            detail: e.to_string(),
        })?;
        self.put(channel, sequence, log_time, publish_time, &data)
    }

    fn next_other_seq(&mut self) -> u32 {
        self.other_seq = self.other_seq.wrapping_add(1);
        self.other_seq
    }

    /// Verifies and decodes `raw_frame` (bytes exactly as received, with or without the
    /// delimiter) and writes it to the raw and typed channels.
    pub fn write_raw(&mut self, receive_time_ns: u64, raw_frame: &[u8]) -> Result<()> {
        match decode::<DeviceMsg>(raw_frame) {
            Ok(frame) => self.write_frame(receive_time_ns, raw_frame, &frame),
            Err(error) => Err(RecordingError::InvalidFrame {
                path: self.path.clone(),
                error,
            }),
        }
    }

    /// Like [`RecordingWriter::write_raw`] for a frame the caller already verified and decoded
    /// from exactly these bytes.
    pub fn write_frame(
        &mut self,
        receive_time_ns: u64,
        raw_frame: &[u8],
        frame: &Frame<DeviceMsg>,
    ) -> Result<()> {
        let seq = frame.seq;
        if let Some(t_us) = device_time_us(&frame.msg) {
            self.clock.observe(t_us, receive_time_ns);
        }
        let device_ns = |t_us: u64| t_us.saturating_mul(1000);
        let rt = receive_time_ns;
        self.put(self.ch.raw, seq, rt, rt, raw_frame)?;
        match &frame.msg {
            DeviceMsg::Hello(h) => self.put_json(self.ch.hello, seq, rt, rt, h)?,
            DeviceMsg::Imu(m) => self.put_json(self.ch.imu, seq, rt, device_ns(m.t_us), m)?,
            DeviceMsg::Optical(m) => {
                self.put_json(self.ch.optical, seq, rt, device_ns(m.t_us), m)?
            }
            DeviceMsg::Estimate(_) | DeviceMsg::EstimateV1(_) => {
                if let Some(m) = frame.msg.estimate() {
                    self.put_json(self.ch.estimate, seq, rt, device_ns(m.t_us), &m)?;
                    let cdr = self.pose_cdr(&m);
                    self.put(self.ch.pose, seq, rt, device_ns(m.t_us), &cdr)?;
                }
            }
            DeviceMsg::Status(_) | DeviceMsg::StatusV2(_) => {
                if let Some(m) = frame.msg.status() {
                    self.put_json(self.ch.status, seq, rt, device_ns(m.t_us), &m)?;
                }
            }
            DeviceMsg::Log(m) => self.put_json(self.ch.log, seq, rt, device_ns(m.t_us), m)?,
            DeviceMsg::Pong(t) => self.put_json(self.ch.pong, seq, rt, rt, t)?,
            // A bring-up answer (`inlock selftest` prints it): kept in the raw channel only,
            // so that recordings keep the same channel set.
            DeviceMsg::SelftestReport(_) | DeviceMsg::SelftestReportV3(_) => {}
        }
        self.frames += 1;
        Ok(())
    }

    /// Records bytes that failed verification, with their cause.
    pub fn write_rejected(
        &mut self,
        receive_time_ns: u64,
        raw: &[u8],
        cause: ErrorCause,
        error: &str,
        len: usize,
    ) -> Result<()> {
        let r = Rejected {
            receive_time_ns,
            cause: cause.name().to_string(),
            error: error.to_string(),
            len: len as u64,
            bytes_hex: raw.iter().map(|b| format!("{b:02x}")).collect(),
        };
        let s = self.next_other_seq();
        self.put_json(self.ch.rejected, s, receive_time_ns, receive_time_ns, &r)
    }

    /// Records a link event (disconnect, reconnect).
    pub fn write_link_event(&mut self, event: &LinkEvent) -> Result<()> {
        let s = self.next_other_seq();
        self.put_json(
            self.ch.link,
            s,
            event.receive_time_ns,
            event.receive_time_ns,
            event,
        )
    }

    /// Records a ground-truth pose; its log time is the device time `t_us × 1000`.
    pub fn write_ground_truth(&mut self, truth: &GroundTruth) -> Result<()> {
        let s = self.next_other_seq();
        let t = truth.t_us.saturating_mul(1000);
        self.put_json(self.ch.ground_truth, s, t, t, truth)?;
        let (p, q) = ros2::pose::base_pose_in_map(truth.position_m, truth.q_wxyz, &self.ros_frames);
        let cdr = ros2::pose_stamped(self.stamp(truth.t_us), &self.ros_frames.map_frame, p, q);
        self.put(self.ch.ground_truth_pose, s, t, t, &cdr)
    }

    /// Records a block of raw ADC samples on [`super::TOPIC_ADC_SAMPLES`] (the channel is added
    /// with the first block, so recordings without samples keep the standard channel set); its
    /// log time is the first sample's device time.
    pub fn write_adc_samples(&mut self, block: &super::AdcSamples) -> Result<()> {
        let ch = match self.adc_channel {
            Some(c) => c,
            None => {
                let c = self
                    .mcap
                    .add_channel(
                        0,
                        super::TOPIC_ADC_SAMPLES,
                        super::ADC_SAMPLES_ENCODING,
                        &BTreeMap::new(),
                    )
                    .map_err(self.m())?;
                self.adc_channel = Some(c);
                c
            }
        };
        let s = self.adc_seq;
        self.adc_seq = self.adc_seq.wrapping_add(1);
        let t = block.t0_us.saturating_mul(1000);
        self.put(ch, s, t, t, &block.encode())
    }

    /// Records an estimate recomputed on the host (JSON and ROS 2 pose).
    pub fn write_replay_estimate(&mut self, log_time_ns: u64, e: &EstimateMsg) -> Result<()> {
        let s = self.next_other_seq();
        let t = e.t_us.saturating_mul(1000);
        self.put_json(self.ch.replay_estimate, s, log_time_ns, t, e)?;
        let cdr = self.pose_cdr(e);
        self.put(self.ch.replay_pose, s, log_time_ns, t, &cdr)
    }

    /// Writes buffered records to the file.
    pub fn flush(&mut self) -> Result<()> {
        self.mcap.flush().map_err(self.m())
    }

    /// Writes the link counters as metadata `inlock.link`, the summary and the footer.
    pub fn finish_with_stats(mut self, stats: Option<&LinkStats>) -> Result<PathBuf> {
        if let Some(s) = stats {
            let mut md = BTreeMap::new();
            if let Ok(serde_json::Value::Object(map)) = serde_json::to_value(s) {
                for (k, v) in map {
                    md.insert(k, v.to_string());
                }
            }
            self.mcap
                .write_metadata(&mcap::records::Metadata {
                    name: "inlock.link".into(),
                    metadata: md,
                })
                .map_err(self.m())?;
        }
        self.mcap.finish().map_err(self.m())?;
        let path = self.path.clone();
        let mut inner = self.mcap.into_inner();
        inner.flush().map_err(|source| RecordingError::Io {
            path: path.clone(),
            source,
        })?;
        Ok(path)
    }

    /// Writes the summary and footer and closes the file.
    pub fn finish(self) -> Result<PathBuf> {
        self.finish_with_stats(None)
    }
}

/// The device time a message carries, µs (none for `Hello` and `Pong`).
pub fn device_time_us(msg: &DeviceMsg) -> Option<u64> {
    match msg {
        DeviceMsg::Imu(m) => Some(m.t_us),
        DeviceMsg::Optical(m) => Some(m.t_us),
        DeviceMsg::Estimate(m) => Some(m.t_us),
        DeviceMsg::EstimateV1(m) => Some(m.t_us),
        DeviceMsg::Status(m) => Some(m.t_us),
        DeviceMsg::StatusV2(m) => Some(m.t_us),
        DeviceMsg::Log(m) => Some(m.t_us),
        DeviceMsg::SelftestReport(m) => Some(m.t_us),
        DeviceMsg::SelftestReportV3(m) => Some(m.t_us),
        DeviceMsg::Hello(_) | DeviceMsg::Pong(_) => None,
    }
}
