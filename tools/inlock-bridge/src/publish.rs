//! One frame in, every output out: the recording first (so a failing network loses nothing),
//! then ROS 2 and Foxglove, stamped by the clock model.

use std::path::PathBuf;
use std::time::Instant;

use inlock_core::Health;
use inlock_host::clock::ClockModel;
use inlock_host::record::FrameSink;
use inlock_host::recording::{LinkEvent, RecordingError, RecordingWriter, device_time_us};
use inlock_host::ros2::{
    self, DiagnosticLevel, DiagnosticStatus, FrameConfig, Time, TransformStamped, pose::robot_pose,
};
use inlock_wire::{DeviceMsg, ErrorCause, EstimateMsg, Frame, Status};

use crate::dds::{Ros2, send};
use crate::fox::{self, Foxglove};

/// Diagnostics period, ns.
const DIAGNOSTICS_EVERY_NS: u64 = 1_000_000_000;
/// Recording flush period, ns.
const FLUSH_EVERY_NS: u64 = 200_000_000;
/// Latencies kept for the end-of-run figures: the most recent (about an hour at 30 Hz), so
/// that a bridge running for weeks does not grow without bound.
const LATENCIES_KEPT: usize = 1 << 17;

/// The outputs and what they report.
pub struct Publisher {
    frames: FrameConfig,
    ros: Option<Ros2>,
    fox: Option<Foxglove>,
    writer: Option<RecordingWriter>,
    name: String,
    clock: ClockModel,
    frames_in: u64,
    estimates: u64,
    rejected: u64,
    disconnects: u64,
    dds_dropped: u64,
    last_health: u32,
    last_status: Option<Status>,
    last_diag_ns: u64,
    last_flush_ns: u64,
    estimates_at_diag: u64,
    /// Frame arrival → published, ns, per recent estimate (the figures printed at the end).
    latency_ns: std::collections::VecDeque<u64>,
}

impl std::fmt::Debug for Publisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Publisher")
            .field("name", &self.name)
            .finish_non_exhaustive()
    }
}

impl Publisher {
    /// The outputs; the receiver mount goes to `/tf_static` at once (transient local).
    pub fn new(
        frames: FrameConfig,
        ros: Option<Ros2>,
        fox: Option<Foxglove>,
        writer: Option<RecordingWriter>,
        name: String,
    ) -> Publisher {
        let mut p = Publisher {
            frames,
            ros,
            fox,
            writer,
            name,
            clock: ClockModel::new(),
            frames_in: 0,
            estimates: 0,
            rejected: 0,
            disconnects: 0,
            dds_dropped: 0,
            last_health: 0,
            last_status: None,
            last_diag_ns: 0,
            last_flush_ns: 0,
            estimates_at_diag: 0,
            latency_ns: std::collections::VecDeque::new(),
        };
        if let Some(r) = &p.ros {
            let t = TransformStamped {
                stamp: Time::from_ns(inlock_host::record::now_ns()),
                parent: p.frames.base_frame.clone(),
                child: p.frames.receiver_frame.clone(),
                transform: p.frames.receiver_in_base,
            };
            send(&r.tf_static, ros2::tf_message(&[t]), &mut p.dds_dropped);
        }
        p
    }

    /// One verified frame that arrived at `arrival_ns`; `clock_ns` is the arrival the clock
    /// model sees (the same, or the recorded one under sim time).
    pub fn on_frame(
        &mut self,
        arrival_ns: u64,
        clock_ns: u64,
        raw: &[u8],
        frame: &Frame<DeviceMsg>,
    ) -> Result<(), RecordingError> {
        let arrived = Instant::now();
        if let Some(w) = &mut self.writer {
            w.write_frame(arrival_ns, raw, frame)?;
        }
        self.frames_in += 1;
        if let Some(t) = device_time_us(&frame.msg) {
            self.clock.observe(t, clock_ns);
        }
        if let Some(e) = frame.msg.estimate() {
            self.publish_estimate(&e, clock_ns);
            if self.latency_ns.len() == LATENCIES_KEPT {
                self.latency_ns.pop_front();
            }
            self.latency_ns
                .push_back(arrived.elapsed().as_nanos() as u64);
        }
        match &frame.msg {
            DeviceMsg::Optical(o) => self.publish_amplitudes(o.t_us, &o.amplitude_v),
            DeviceMsg::Status(s) => self.last_status = Some(*s),
            _ => {}
        }
        if let Some(r) = &self.ros
            && let Some(c) = &r.clock
        {
            send(
                c,
                ros2::clock(Time::from_ns(clock_ns)),
                &mut self.dds_dropped,
            );
        }
        self.tick(clock_ns)
    }

    fn stamp_ns(&self, t_us: u64, fallback_ns: u64) -> u64 {
        self.clock.to_host_ns(t_us).unwrap_or(fallback_ns)
    }

    fn publish_estimate(&mut self, e: &EstimateMsg, now_ns: u64) {
        self.estimates += 1;
        self.last_health = e.health;
        let stamp_ns = self.stamp_ns(e.t_us, now_ns);
        let stamp = Time::from_ns(stamp_ns);
        let pose = robot_pose(e, &self.frames);
        let cdr = ros2::pose_with_covariance_stamped(stamp, &self.frames.map_frame, &pose);
        if let Some(f) = &self.fox {
            fox::log(&f.pose, &cdr, stamp_ns);
            let beacon = self.frames.beacon_in_map.translation_m;
            let scene = fox::scene(
                stamp_ns,
                &self.frames.map_frame,
                beacon,
                (pose.position_m, pose.q_wxyz),
                &[pose.position_m],
            );
            fox::log(&f.scene, &scene, stamp_ns);
        }
        if let Some(r) = &self.ros {
            if let Some(tf) = &r.tf {
                let t = TransformStamped {
                    stamp,
                    parent: self.frames.map_frame.clone(),
                    child: self.frames.base_frame.clone(),
                    transform: ros2::Transform {
                        translation_m: pose.position_m,
                        q_wxyz: pose.q_wxyz,
                    },
                };
                send(tf, ros2::tf_message(&[t]), &mut self.dds_dropped);
            }
            send(&r.pose, cdr, &mut self.dds_dropped);
        }
    }

    fn publish_amplitudes(&mut self, t_us: u64, amplitude_v: &[f32; 9]) {
        if let Some(r) = &self.ros {
            let cdr = ros2::float32_multi_array("A1 A2 A3 B1 B2 B3 C1 C2 C3 (V)", amplitude_v);
            send(&r.amplitudes, cdr, &mut self.dds_dropped);
        }
        if let Some(f) = &self.fox {
            let stamp_ns = self.stamp_ns(t_us, 0);
            let j = serde_json::json!({"t_us": t_us, "amplitude_v": amplitude_v});
            fox::log(&f.amplitudes, j.to_string().as_bytes(), stamp_ns);
        }
    }

    /// Periodic work: diagnostics every second, flushing the recording.
    pub fn tick(&mut self, now_ns: u64) -> Result<(), RecordingError> {
        if now_ns.saturating_sub(self.last_flush_ns) >= FLUSH_EVERY_NS {
            if let Some(w) = &mut self.writer {
                w.flush()?;
            }
            self.last_flush_ns = now_ns;
        }
        let dt = now_ns.saturating_sub(self.last_diag_ns);
        if dt >= DIAGNOSTICS_EVERY_NS {
            let rate = if self.last_diag_ns == 0 {
                0.0
            } else {
                (self.estimates - self.estimates_at_diag) as f64 / (dt as f64 * 1e-9)
            };
            self.publish_diagnostics(now_ns, rate);
            self.last_diag_ns = now_ns;
            self.estimates_at_diag = self.estimates;
        }
        Ok(())
    }

    fn diagnostics(&self, rate_hz: f64) -> Vec<DiagnosticStatus> {
        let h = Health(self.last_health);
        let flags: Vec<&str> = inlock_host::health::NAMES
            .iter()
            .filter(|(f, _)| h.contains(*f))
            .map(|(_, n)| *n)
            .collect();
        let locked =
            self.estimates > 0 && h.contains(Health::INITIALISED) && !h.contains(Health::COASTING);
        let level = if locked {
            DiagnosticLevel::Ok
        } else {
            DiagnosticLevel::Warn
        };
        let kv = |k: &str, v: String| (k.to_string(), v);
        let mut out = vec![
            DiagnosticStatus {
                level,
                name: "inlock: lock".into(),
                message: if flags.is_empty() {
                    "no estimate yet".into()
                } else {
                    flags.join(", ")
                },
                hardware_id: self.name.clone(),
                values: vec![
                    kv("health", format!("0x{:08x}", self.last_health)),
                    kv("estimates", self.estimates.to_string()),
                    kv("estimate_rate_hz", format!("{rate_hz:.1}")),
                ],
            },
            DiagnosticStatus {
                level: if self.disconnects > 0 || self.rejected > 0 {
                    DiagnosticLevel::Warn
                } else {
                    DiagnosticLevel::Ok
                },
                name: "inlock: link".into(),
                message: format!(
                    "{} frames, {} rejected, {} disconnects",
                    self.frames_in, self.rejected, self.disconnects
                ),
                hardware_id: self.name.clone(),
                values: vec![
                    kv("frames", self.frames_in.to_string()),
                    kv("rejected", self.rejected.to_string()),
                    kv("disconnects", self.disconnects.to_string()),
                    kv("dds_dropped", self.dds_dropped.to_string()),
                ],
            },
            DiagnosticStatus {
                level: DiagnosticLevel::Ok,
                name: "inlock: clock".into(),
                message: "device clock mapped to host time".into(),
                hardware_id: self.name.clone(),
                values: vec![
                    kv(
                        "drift_ppm",
                        format!("{:.1}", self.clock.drift_ppm().unwrap_or(0.0)),
                    ),
                    kv(
                        "jitter_us",
                        format!("{:.0}", self.clock.jitter_s().unwrap_or(0.0) * 1e6),
                    ),
                    kv("samples", self.clock.samples().to_string()),
                    kv("resets", self.clock.resets().to_string()),
                ],
            },
        ];
        if let Some(s) = &self.last_status {
            out.push(DiagnosticStatus {
                level: if s.overruns > 0 || s.tx_dropped > 0 {
                    DiagnosticLevel::Warn
                } else {
                    DiagnosticLevel::Ok
                },
                name: "inlock: device".into(),
                message: format!("step max {} µs", s.step_max_us),
                hardware_id: self.name.clone(),
                values: vec![
                    kv("frames_sent", s.frames_sent.to_string()),
                    kv("tx_dropped", s.tx_dropped.to_string()),
                    kv("overruns", s.overruns.to_string()),
                    kv("i2c_errors", s.i2c_errors.to_string()),
                    kv("adc_saturations", s.adc_saturations.to_string()),
                ],
            });
        }
        out
    }

    fn publish_diagnostics(&mut self, now_ns: u64, rate_hz: f64) {
        let st = self.diagnostics(rate_hz);
        if let Some(r) = &self.ros {
            let cdr = ros2::diagnostic_array(Time::from_ns(now_ns), &st);
            send(&r.diagnostics, cdr, &mut self.dds_dropped);
        }
        if let Some(f) = &self.fox {
            let j: Vec<serde_json::Value> = st
                .iter()
                .map(|s| {
                    serde_json::json!({
                        "level": s.level as u8, "name": s.name, "message": s.message,
                        "values": s.values.iter().map(|(k, v)| serde_json::json!({"key": k, "value": v})).collect::<Vec<_>>(),
                    })
                })
                .collect();
            fox::log(
                &f.health,
                serde_json::json!({"status": j}).to_string().as_bytes(),
                now_ns,
            );
        }
    }

    /// Closes the recording (summary, footer) and the servers; prints the latency figures.
    pub fn finish(mut self) -> Result<Option<PathBuf>, RecordingError> {
        if !self.latency_ns.is_empty() {
            let mut l = Vec::from(std::mem::take(&mut self.latency_ns));
            l.sort_unstable();
            let q = |p: f64| l[((l.len() - 1) as f64 * p).round() as usize] as f64 * 1e-3;
            eprintln!(
                "inlock-bridge: latency frame arrival -> published: median {:.1} µs, p99 {:.1} µs over {} estimates",
                q(0.5),
                q(0.99),
                l.len()
            );
        }
        if let Some(f) = self.fox.take() {
            f.stop();
        }
        drop(self.ros.take());
        match self.writer.take() {
            Some(w) => Ok(Some(w.finish()?)),
            None => Ok(None),
        }
    }
}

/// A device read by [`inlock_host::record::record`]: frames go out as they arrive, and the
/// link's comings and goings are recorded (flushed at once) and told on stderr.
impl FrameSink for Publisher {
    fn frame(
        &mut self,
        at_ns: u64,
        raw: &[u8],
        frame: &Frame<DeviceMsg>,
    ) -> Result<(), RecordingError> {
        self.on_frame(at_ns, at_ns, raw, frame)
    }

    fn rejected(
        &mut self,
        at_ns: u64,
        raw: &[u8],
        cause: ErrorCause,
        error: &str,
        len: usize,
    ) -> Result<(), RecordingError> {
        self.rejected += 1;
        if let Some(w) = &mut self.writer {
            w.write_rejected(at_ns, raw, cause, error, len)?;
        }
        self.tick(at_ns)
    }

    fn link_event(&mut self, event: &LinkEvent) -> Result<(), RecordingError> {
        match (event.kind.as_str(), event.gap_s) {
            ("disconnected", _) => {
                self.disconnects += 1;
                eprintln!(
                    "inlock-bridge: the device went away ({}); waiting for it",
                    event.detail
                );
            }
            ("reconnected", Some(gap)) => {
                eprintln!("inlock-bridge: {} is back after {gap:.1} s", event.detail);
            }
            _ => {}
        }
        if let Some(w) = &mut self.writer {
            w.write_link_event(event)?;
            w.flush()?;
        }
        Ok(())
    }

    fn idle(&mut self, now_ns: u64) -> Result<(), RecordingError> {
        self.tick(now_ns)
    }

    fn flush(&mut self) -> Result<(), RecordingError> {
        match &mut self.writer {
            Some(w) => w.flush(),
            None => Ok(()),
        }
    }
}
