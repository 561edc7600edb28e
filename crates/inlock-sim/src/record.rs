//! Simulated runs as recordings: the device frames exactly as the firmware would send them
//! (Hello, Imu, Optical, Estimate, Status, encoded with `inlock-wire`), timed as a 460800 Bd
//! serial link delivers them, written through `inlock-host`'s recorder, plus the reference on
//! the ground-truth channel. And the way back: a recording (simulated or real) as calibration
//! and evaluation input.

use std::path::Path;

use anyhow::{Context, Result};
use inlock_core::calibration::Calibration;
use inlock_core::config::Config;
use inlock_core::{Estimator, Health, Input};
use inlock_host::recording::{GroundTruth, Recording, RecordingMeta, RecordingWriter};
use inlock_wire::{DeviceMsg, EstimateMsg, Frame, Hello, Optical, PROTOCOL_VERSION, Status};

use crate::calibrate::TimedFrame;
use crate::run::{Event, SimOutput, Truth};
use crate::scenario::Scenario;

/// Firmware version the simulated device reports.
pub const SIM_FIRMWARE_VERSION: [u16; 3] = [0, 1, 0];

/// Hash of a configuration as the device reports it: FNV-1a of its postcard encoding.
pub fn config_hash(cfg: &Config) -> u32 {
    postcard::to_allocvec(cfg).map_or(0, |b| inlock_wire::config_hash(&b))
}

/// Serial-link timing: frames leave the device at their device time, queue behind each other
/// at `baud` (10 bits per byte) and arrive `latency_us` later. Deterministic.
#[derive(Debug, Clone)]
struct Link {
    ns_per_byte: u64,
    latency_ns: u64,
    epoch_ns: u64,
    free_at_ns: u64,
}

impl Link {
    fn arrive(&mut self, device_ns: u64, len: usize) -> u64 {
        let start = device_ns.max(self.free_at_ns);
        self.free_at_ns = start + self.ns_per_byte * len as u64;
        self.epoch_ns + self.free_at_ns + self.latency_ns
    }
}

/// What to put in a recording beside the simulated frames.
#[derive(Debug, Clone)]
pub struct RecordOptions<'a> {
    /// The estimator configuration and calibration the simulated firmware runs (None: no
    /// Estimate frames, e.g. for a calibration run).
    pub estimator: Option<(&'a Config, &'a Calibration)>,
    /// The configuration reported in Hello and stored as metadata when no estimator runs.
    pub config: &'a Config,
    /// Calibration TOML stored as metadata (empty when none).
    pub calibration_toml: String,
    /// Source text (scenario, seed, command).
    pub source: String,
    /// Value of the recording's creation-time metadata, ns since the Unix epoch (fixed so that
    /// runs are reproducible).
    pub created_unix_ns: u64,
}

/// Writes `out` as a recording at `path`.
pub fn write_recording(
    path: &Path,
    sc: &Scenario,
    out: &SimOutput,
    opt: &RecordOptions<'_>,
) -> Result<()> {
    let meta = RecordingMeta {
        source: opt.source.clone(),
        config_toml: opt
            .config
            .to_toml_string()
            .context("writing the configuration metadata")?,
        calibration_toml: opt.calibration_toml.clone(),
        scenario_toml: Some(sc.source_toml.clone()),
    };
    let mut w = RecordingWriter::create_at(path, &meta, opt.created_unix_ns)
        .with_context(|| format!("creating {}", path.display()))?;
    let mut link = Link {
        ns_per_byte: 10_000_000_000 / u64::from(sc.link.baud),
        latency_ns: sc.link.latency_us * 1000,
        epoch_ns: sc.link.host_epoch_ns,
        free_at_ns: 0,
    };
    let mut est = opt.estimator.map(|(c, k)| Estimator::new_or_paper(c, k));
    let mut seq: u32 = 0;
    let mut buf = [0u8; inlock_wire::MAX_FRAME_LEN];
    let mut emit = |w: &mut RecordingWriter, device_ns: u64, msg: DeviceMsg| -> Result<()> {
        let frame = Frame { seq, msg };
        seq = seq.wrapping_add(1);
        let raw = inlock_wire::encode(&frame, &mut buf).context("encoding a wire frame")?;
        let t = link.arrive(device_ns, raw.len());
        w.write_raw(t, raw)
            .with_context(|| format!("writing {}", path.display()))?;
        Ok(())
    };
    let led_count = sc.beacon.leds.len() as u8;
    emit(
        &mut w,
        0,
        DeviceMsg::Hello(Hello {
            protocol_version: PROTOCOL_VERSION,
            firmware_version: SIM_FIRMWARE_VERSION,
            config_hash: config_hash(opt.config),
            led_count,
            optical_scheme: if sc.optics.multiplexing { 0 } else { 1 },
        }),
    )?;
    let status_period_us = (sc.link.status_period_s * 1e6).round().max(1.0) as u64;
    let mut next_status = status_period_us;
    let (mut frames_sent, mut saturations, mut health) = (1u32, 0u32, 0u32);
    let full_scale = sc.optics.adc_full_scale_v as f32;
    // Raw sample blocks (a sample-level run with `receiver.record_samples`), interleaved in time.
    let mut blocks = out.adc_samples.iter().peekable();
    for ev in &out.events {
        let t_us = match ev {
            Event::Imu(s) => s.t_us,
            Event::Optical(f, _) => f.t_us,
            Event::Reference(r) => r.t_us,
        };
        while let Some(b) = blocks.next_if(|b| b.t0_us <= t_us) {
            w.write_adc_samples(b)
                .with_context(|| format!("writing {}", path.display()))?;
        }
        while t_us >= next_status {
            emit(
                &mut w,
                next_status * 1000,
                DeviceMsg::Status(Status {
                    t_us: next_status,
                    frames_sent,
                    adc_saturations: saturations,
                    health,
                    ..Status::default()
                }),
            )?;
            frames_sent += 1;
            health = 0;
            next_status += status_period_us;
        }
        match ev {
            Event::Imu(s) => {
                emit(&mut w, s.t_us * 1000, DeviceMsg::Imu((*s).into()))?;
                frames_sent += 1;
                if let Some(e) = est.as_mut() {
                    e.push(&Input::Imu(*s));
                }
            }
            Event::Optical(f, ends) => {
                let n = f
                    .amplitude_v
                    .iter()
                    .flat_map(|r| r.iter())
                    .filter(|v| **v >= full_scale)
                    .count() as u32;
                if n > 0 {
                    saturations += n;
                    health |= Health::DEVICE_ADC_SATURATED.0;
                }
                emit(
                    &mut w,
                    f.t_us * 1000,
                    DeviceMsg::Optical(Optical::from_frame(f, *ends)),
                )?;
                frames_sent += 1;
                if let Some(e) = est.as_mut() {
                    let mut m: EstimateMsg = e.push_optical_stamped(f, *ends).into();
                    m.health |= health;
                    emit(&mut w, f.t_us * 1000, DeviceMsg::Estimate(m))?;
                    frames_sent += 1;
                }
            }
            Event::Reference(r) => {
                w.write_ground_truth(&GroundTruth {
                    t_us: r.t_us,
                    position_m: r.position_m,
                    q_wxyz: r.q_wxyz,
                })
                .with_context(|| format!("writing {}", path.display()))?;
            }
        }
    }
    for b in blocks {
        w.write_adc_samples(b)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    w.finish()
        .with_context(|| format!("finishing {}", path.display()))?;
    Ok(())
}

/// A recording read back for calibration or evaluation.
#[derive(Debug, Clone)]
pub struct Loaded {
    /// Estimator inputs in arrival order.
    pub inputs: Vec<Input>,
    /// Optical frames with their slot-centre times.
    pub frames: Vec<TimedFrame>,
    /// The end time of each LED slot of every optical frame, µs (same order as `frames`).
    pub slot_ends_us: Vec<[u64; 3]>,
    /// The reference channel.
    pub reference: Vec<Truth>,
    /// The device's own estimates.
    pub estimates: Vec<inlock_core::Estimate>,
    /// Metadata (configuration, calibration, scenario TOML).
    pub meta: RecordingMeta,
}

/// Opens a recording.
pub fn load(path: &Path) -> Result<Loaded> {
    let rec = Recording::open(path).with_context(|| format!("reading {}", path.display()))?;
    let (frames, slot_ends_us) = rec
        .frames()
        .iter()
        .filter_map(|f| match &f.frame.msg {
            DeviceMsg::Optical(m) => {
                Some((TimedFrame::new((*m).into(), m.slot_end_us), m.slot_end_us))
            }
            _ => None,
        })
        .unzip();
    let mut reference: Vec<Truth> = rec
        .ground_truth()
        .iter()
        .map(|g| Truth {
            t_us: g.t_us,
            position_m: g.position_m,
            q_wxyz: g.q_wxyz,
        })
        .collect();
    reference.sort_by_key(|t| t.t_us);
    Ok(Loaded {
        inputs: rec.inputs(),
        frames,
        slot_ends_us,
        reference,
        estimates: rec.estimates(),
        meta: rec.meta().clone(),
    })
}
