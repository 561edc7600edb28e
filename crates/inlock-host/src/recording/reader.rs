//! [`Recording`]: a recording read back, tolerating a file cut at any byte.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use inlock_core::{Estimate, Input};
use inlock_wire::{
    DeviceMsg, ErrorCause, EstimateMsg, OLDEST_READABLE_PROTOCOL_VERSION, PROTOCOL_VERSION, decode,
};
use mcap::records::Record;

use super::{
    GroundTruth, LinkEvent, PROFILE, RecordedFrame, RecordingError, RecordingMeta, Rejected,
    Result, TOPIC_GROUND_TRUTH, TOPIC_LINK, TOPIC_RAW, TOPIC_REJECTED, TOPIC_REPLAY_ESTIMATE,
};
use crate::reader::LinkStats;
use crate::scan::{self, ScanEnd};

/// Per-channel facts of a recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    /// Topic.
    pub topic: String,
    /// Message encoding.
    pub message_encoding: String,
    /// Schema name and encoding (empty without a schema).
    pub schema: String,
    /// Messages found.
    pub messages: u64,
    /// First and last log time, ns.
    pub log_time_range: Option<(u64, u64)>,
}

/// A recording read back: the raw channel decoded in file order, plus everything else.
#[derive(Debug, Clone)]
pub struct Recording {
    /// The file.
    pub path: PathBuf,
    /// Source, configuration, calibration and scenario.
    pub meta: RecordingMeta,
    /// Protocol version the file says it was written with.
    pub protocol_version: u16,
    /// Verified device frames in file order.
    pub frames: Vec<RecordedFrame>,
    /// Ground truth in file order.
    pub ground_truth: Vec<GroundTruth>,
    /// Rejected bytes.
    pub rejected: Vec<Rejected>,
    /// Link events.
    pub link_events: Vec<LinkEvent>,
    /// Host re-estimates (from `inlock estimate`).
    pub replay_estimates: Vec<EstimateMsg>,
    /// Raw ADC sample blocks (the optional `/inlock/adc_samples` channel), in file order.
    pub adc_samples: Vec<super::AdcSamples>,
    /// Channels with their message counts.
    pub channels: Vec<ChannelInfo>,
    /// Counters the recorder wrote at the end (absent in cut files and simulator output).
    pub link_stats: BTreeMap<String, String>,
    /// All metadata records by name (the `inlock` one included).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Where the file was cut, if it was.
    pub truncated_at: Option<u64>,
}

impl Recording {
    /// Reads `path`, tolerating a file cut at any byte (see [`Recording::truncated_at`]).
    pub fn open(path: impl AsRef<Path>) -> Result<Recording> {
        let path = path.as_ref().to_path_buf();
        let bytes = std::fs::read(&path).map_err(|source| RecordingError::Io {
            path: path.clone(),
            source,
        })?;
        Recording::from_bytes(&path, &bytes)
    }

    /// Reads a recording held in memory; `path` names it in errors.
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<Recording> {
        let path = path.to_path_buf();
        let mut scanner = scan::Scanner::new(bytes).map_err(|source| RecordingError::Scan {
            path: path.clone(),
            source,
        })?;
        let mut rec = Recording {
            path: path.clone(),
            meta: RecordingMeta::default(),
            protocol_version: 0,
            frames: Vec::new(),
            ground_truth: Vec::new(),
            rejected: Vec::new(),
            link_events: Vec::new(),
            replay_estimates: Vec::new(),
            adc_samples: Vec::new(),
            channels: Vec::new(),
            link_stats: BTreeMap::new(),
            metadata: BTreeMap::new(),
            truncated_at: None,
        };
        let mut schemas: BTreeMap<u16, String> = BTreeMap::new();
        // channel id → index into rec.channels
        let mut chan: BTreeMap<u16, usize> = BTreeMap::new();
        let mut saw_inlock_meta = false;
        let bad = |what: &str, offset: u64, detail: String| RecordingError::BadRecord {
            path: path.clone(),
            what: what.to_string(),
            offset,
            detail,
        };
        for located in scanner.by_ref() {
            let located = located.map_err(|source| RecordingError::Scan {
                path: path.clone(),
                source,
            })?;
            let offset = located.offset;
            match located.record {
                Record::Header(h) if !h.profile.is_empty() && h.profile != PROFILE => {
                    return Err(RecordingError::NotInlock {
                        path,
                        detail: format!("MCAP profile is {:?}, expected {PROFILE:?}", h.profile),
                    });
                }
                Record::Schema { header, .. } => {
                    schemas.insert(header.id, format!("{} ({})", header.name, header.encoding));
                }
                Record::Channel(c) => {
                    if let std::collections::btree_map::Entry::Vacant(v) = chan.entry(c.id) {
                        v.insert(rec.channels.len());
                        rec.channels.push(ChannelInfo {
                            topic: c.topic.clone(),
                            message_encoding: c.message_encoding.clone(),
                            schema: schemas.get(&c.schema_id).cloned().unwrap_or_default(),
                            messages: 0,
                            log_time_range: None,
                        });
                    }
                }
                Record::Metadata(md) => {
                    if md.name == "inlock" {
                        saw_inlock_meta = true;
                        let v = md.metadata.get("protocol_version").ok_or_else(|| {
                            bad("metadata `inlock`", offset, "no protocol_version".into())
                        })?;
                        let found: u16 = v.parse().map_err(|_| {
                            bad(
                                "metadata `inlock`",
                                offset,
                                format!("protocol_version {v:?} is not a number"),
                            )
                        })?;
                        if !readable(found) {
                            return Err(RecordingError::ProtocolVersion {
                                path,
                                found,
                                supported: PROTOCOL_VERSION,
                                oldest: OLDEST_READABLE_PROTOCOL_VERSION,
                            });
                        }
                        rec.protocol_version = found;
                        rec.meta.source = md.metadata.get("source").cloned().unwrap_or_default();
                    }
                    if md.name == "inlock.link" {
                        rec.link_stats = md.metadata.clone();
                    }
                    rec.metadata.insert(md.name, md.metadata);
                }
                Record::Attachment { header, data, .. } => {
                    let text = || {
                        String::from_utf8(data.to_vec()).map_err(|e| {
                            bad(
                                &format!("attachment {}", header.name),
                                offset,
                                format!("not UTF-8: {e}"),
                            )
                        })
                    };
                    match header.name.as_str() {
                        "config.toml" => rec.meta.config_toml = text()?,
                        "calibration.toml" => rec.meta.calibration_toml = text()?,
                        "scenario.toml" => rec.meta.scenario_toml = Some(text()?),
                        _ => {}
                    }
                }
                Record::Message { header, data } => {
                    let Some(&ci) = chan.get(&header.channel_id) else {
                        return Err(bad(
                            "message",
                            offset,
                            format!(
                                "refers to channel {} that was never defined",
                                header.channel_id
                            ),
                        ));
                    };
                    let info = &mut rec.channels[ci];
                    info.messages += 1;
                    info.log_time_range = Some(match info.log_time_range {
                        None => (header.log_time, header.log_time),
                        Some((a, b)) => (a.min(header.log_time), b.max(header.log_time)),
                    });
                    match info.topic.as_str() {
                        TOPIC_RAW => {
                            let index = rec.frames.len();
                            let frame = decode::<DeviceMsg>(&data).map_err(|error| {
                                RecordingError::BadRawFrame {
                                    path: path.clone(),
                                    index,
                                    offset,
                                    error,
                                }
                            })?;
                            if let DeviceMsg::Hello(h) = &frame.msg
                                && !readable(h.protocol_version)
                            {
                                return Err(RecordingError::ProtocolVersion {
                                    path,
                                    found: h.protocol_version,
                                    supported: PROTOCOL_VERSION,
                                    oldest: OLDEST_READABLE_PROTOCOL_VERSION,
                                });
                            }
                            rec.frames.push(RecordedFrame {
                                receive_time_ns: header.log_time,
                                raw: data.into_owned(),
                                frame,
                            });
                        }
                        super::TOPIC_ADC_SAMPLES => rec.adc_samples.push(
                            super::AdcSamples::decode(&data)
                                .map_err(|e| bad("raw ADC sample block", offset, e.to_string()))?,
                        ),
                        TOPIC_GROUND_TRUTH => rec.ground_truth.push(
                            serde_json::from_slice(&data)
                                .map_err(|e| bad("ground-truth message", offset, e.to_string()))?,
                        ),
                        TOPIC_REJECTED => {
                            rec.rejected
                                .push(serde_json::from_slice(&data).map_err(|e| {
                                    bad("rejected-bytes message", offset, e.to_string())
                                })?)
                        }
                        TOPIC_LINK => rec.link_events.push(
                            serde_json::from_slice(&data)
                                .map_err(|e| bad("link-event message", offset, e.to_string()))?,
                        ),
                        TOPIC_REPLAY_ESTIMATE => {
                            rec.replay_estimates
                                .push(serde_json::from_slice(&data).map_err(|e| {
                                    bad("replay-estimate message", offset, e.to_string())
                                })?)
                        }
                        _ => {}
                    }
                }
                _ => {}
            }
        }
        rec.truncated_at = match scanner.end() {
            Some(ScanEnd::Complete) => None,
            Some(ScanEnd::Truncated { offset }) => Some(offset),
            None => Some(bytes.len() as u64),
        };
        let has_raw = rec.channels.iter().any(|c| c.topic == TOPIC_RAW);
        if !saw_inlock_meta || !has_raw {
            // A file cut before its first records is an empty recording, not a foreign file.
            let cut_early =
                rec.truncated_at.is_some() && rec.frames.is_empty() && rec.channels.len() <= 1;
            if !(cut_early && (saw_inlock_meta || rec.channels.is_empty())) {
                let what = if !saw_inlock_meta {
                    "no `inlock` metadata record"
                } else {
                    "no /inlock/raw channel"
                };
                return Err(RecordingError::NotInlock {
                    path,
                    detail: what.to_string(),
                });
            }
            rec.protocol_version = PROTOCOL_VERSION;
        }
        Ok(rec)
    }

    /// The estimator's inputs (IMU samples and optical frames) in arrival order.
    pub fn inputs(&self) -> Vec<Input> {
        self.frames
            .iter()
            .filter_map(|f| match &f.frame.msg {
                DeviceMsg::Imu(m) => Some(Input::Imu((*m).into())),
                DeviceMsg::Optical(m) => Some(Input::Optical((*m).into())),
                _ => None,
            })
            .collect()
    }

    /// The device's own estimates in order (of either protocol version).
    pub fn estimates(&self) -> Vec<Estimate> {
        self.frames
            .iter()
            .filter_map(|f| f.frame.msg.estimate().map(Estimate::from))
            .collect()
    }

    /// The ground truth in file order.
    pub fn ground_truth(&self) -> &[GroundTruth] {
        &self.ground_truth
    }

    /// The decoded device frames in file order.
    pub fn frames(&self) -> &[RecordedFrame] {
        &self.frames
    }

    /// Source, configuration, calibration, scenario.
    pub fn meta(&self) -> &RecordingMeta {
        &self.meta
    }

    /// Link counters recomputed from the file's content: sequence gaps of the raw frames and
    /// rejected bytes by cause (the recorder's own end-of-run counters are in `link_stats`).
    pub fn recomputed_stats(&self) -> LinkStats {
        let mut s = LinkStats::default();
        for f in &self.frames {
            s.bytes += f.raw.len() as u64;
            s.count_seq(f.frame.seq);
        }
        for r in &self.rejected {
            if let Some(c) = ErrorCause::from_name(&r.cause) {
                s.count(c);
            }
        }
        s.disconnects = self
            .link_events
            .iter()
            .filter(|e| e.kind == "disconnected")
            .count() as u64;
        s
    }
}

/// Whether this build decodes frames of protocol version `v`.
fn readable(v: u16) -> bool {
    (OLDEST_READABLE_PROTOCOL_VERSION..=PROTOCOL_VERSION).contains(&v)
}
