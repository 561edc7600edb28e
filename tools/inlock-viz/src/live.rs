//! `inlock-viz live`: record from the device (inlock-host's recorder, unchanged: verification,
//! rejected-frame counting, reconnects) and stream to the viewer at the same time.
//!
//! The serial link is wrapped in a tee: every byte the recorder reads is also sent to a second
//! thread, which splits it into frames with its own `FrameReader` and logs the device's
//! estimates row by row. The plain `inlock` binary stays free of Rerun.
//!
//! With `--calibration`, that thread also runs a host mirror of the device's estimator on the
//! streamed IMU samples and optical frames (paper mode is bit-identical on host and device) and
//! plots the mirror's `last_update` (NIS, row innovations) with each device estimate of the same
//! frame time: the device itself sends estimates, not its filter's innovations.

use crate::{SinkArgs, open_stream};
use anyhow::{Context, Result};
use inlock_core::{Calibration, Config, Estimate, Estimator, ImuSample, OpticalFrame};
use inlock_host::record::{Link, RecordOptions, SerialLink, record};
use inlock_host::{Event, FrameReader, RecordingMeta, RecordingWriter};
use inlock_viz::{APP_ID, LogOptions, ReplayFrame, RowLogger};
use inlock_wire::DeviceMsg;
use rerun::{RecordingStream, TextLog, TextLogLevel};
use std::io::{self, Read};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

/// Arguments of `inlock-viz live`.
#[derive(Debug, clap::Args)]
pub struct LiveArgs {
    /// Serial device of the receiver.
    #[arg(
        long,
        value_name = "DEVICE",
        required_unless_present = "from_recording"
    )]
    pub port: Option<PathBuf>,
    /// Baud rate.
    #[arg(long, default_value_t = inlock_wire::BAUD_RATE)]
    pub baud: u32,
    /// Record to this MCAP file at the same time (default: live-<unix seconds>.mcap).
    #[arg(long, value_name = "OUT.mcap")]
    pub record: Option<PathBuf>,
    /// Configuration the device runs (for the scene geometry and the metadata); default: the
    /// paper's.
    #[arg(long, value_name = "CONFIG.toml")]
    pub config: Option<PathBuf>,
    /// Calibration the device runs (stored in the recording's metadata; also runs the host
    /// mirror whose update report is plotted).
    #[arg(long, value_name = "CALIBRATION.toml")]
    pub calibration: Option<PathBuf>,
    /// Stop after this many seconds (default: until Ctrl-C).
    #[arg(long, value_name = "SECONDS")]
    pub duration_s: Option<f64>,
    /// Do not draw the light rays LED → photodiode.
    #[arg(long)]
    pub no_rays: bool,
    /// Instead of a serial port, read the raw frames of this recording as the device stream
    /// (exercises the whole live path without a device).
    #[arg(long, value_name = "REC.mcap", conflicts_with = "port")]
    pub from_recording: Option<PathBuf>,
    #[command(flatten)]
    pub sink: SinkArgs,
}

/// The raw device bytes of a recording, as one stream (opened once: no reconnects).
struct RecordingLink {
    path: PathBuf,
    bytes: Option<Vec<u8>>,
}

impl Link for RecordingLink {
    type Port = io::Cursor<Vec<u8>>;
    fn open(&mut self) -> io::Result<Self::Port> {
        self.bytes
            .take()
            .map(io::Cursor::new)
            .ok_or_else(|| io::Error::new(io::ErrorKind::NotFound, "the recording was read once"))
    }
    fn name(&self) -> String {
        format!("recording:{}", self.path.display())
    }
}

/// A link whose stream copies every byte read into a channel.
struct TeeLink<L> {
    inner: L,
    tx: mpsc::Sender<Vec<u8>>,
}

struct Tee<R> {
    inner: R,
    tx: mpsc::Sender<Vec<u8>>,
}

impl<R: Read> Read for Tee<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = self.inner.read(buf)?;
        if n > 0 {
            // The viewer thread may have gone (viewer closed): recording goes on regardless.
            let _ = self.tx.send(buf[..n].to_vec());
        }
        Ok(n)
    }
}

impl<L: Link> Link for TeeLink<L> {
    type Port = Tee<L::Port>;
    fn open(&mut self) -> io::Result<Self::Port> {
        Ok(Tee {
            inner: self.inner.open()?,
            tx: self.tx.clone(),
        })
    }
    fn name(&self) -> String {
        self.inner.name()
    }
}

/// The receiving end of the tee as a blocking `Read` (end of stream when the sender is gone).
struct ChannelReader {
    rx: mpsc::Receiver<Vec<u8>>,
    pending: Vec<u8>,
    pos: usize,
}

impl Read for ChannelReader {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if self.pos >= self.pending.len() {
            match self.rx.recv() {
                Ok(bytes) => {
                    self.pending = bytes;
                    self.pos = 0;
                }
                Err(_) => return Ok(0),
            }
        }
        let n = buf.len().min(self.pending.len() - self.pos);
        buf[..n].copy_from_slice(&self.pending[self.pos..self.pos + n]);
        self.pos += n;
        Ok(n)
    }
}

/// Turns device frames into replay rows and logs them.
pub struct LiveLogger {
    cfg: Config,
    rows: RowLogger,
    last_optical: Option<OpticalFrame>,
    t0_us: Option<u64>,
    /// Host mirror of the device's estimator, for the update report.
    mirror: Option<Estimator>,
    /// Rows logged.
    pub frames: u64,
    /// Rows logged with the mirror's update report.
    pub reported: u64,
}

impl LiveLogger {
    /// Logger for a device running `cfg`.
    pub fn new(cfg: Config, opts: LogOptions) -> Self {
        let scene = inlock_viz::replay::scene_from_config(&cfg);
        LiveLogger {
            cfg,
            rows: RowLogger::new(scene, opts),
            last_optical: None,
            t0_us: None,
            mirror: None,
            frames: 0,
            reported: 0,
        }
    }

    /// Also runs a host mirror of the device's estimator with `cal` (and the logger's
    /// configuration) and plots its update report.
    pub fn with_mirror(
        mut self,
        cal: &Calibration,
    ) -> Result<Self, inlock_core::estimator::EstimatorError> {
        self.mirror = Some(Estimator::try_new(&self.cfg, cal)?);
        Ok(self)
    }

    /// Handles one device message.
    pub fn handle(&mut self, rec: &RecordingStream, msg: &DeviceMsg) -> Result<()> {
        match msg {
            DeviceMsg::Imu(m) => {
                if let Some(est) = self.mirror.as_mut() {
                    est.push_imu(&ImuSample::from(*m));
                }
            }
            DeviceMsg::Optical(o) => {
                let f = OpticalFrame::from(*o);
                self.t0_us.get_or_insert(f.t_us);
                self.last_optical = Some(f);
                if let Some(est) = self.mirror.as_mut() {
                    est.push_optical(&f);
                }
            }
            DeviceMsg::Estimate(m) => {
                let e = Estimate::from(*m);
                let t0 = *self.t0_us.get_or_insert(e.t_us);
                // The optical frame this estimate follows (same timestamp), when it arrived.
                let optical = self.last_optical.filter(|o| o.t_us == e.t_us);
                let (amplitude_v, led_count) = optical
                    .map(|o| (o.amplitude_v, o.led_count))
                    .unwrap_or(([[f32::NAN; 3]; 3], self.cfg.beacon.led_count() as u8));
                let innovation = inlock_viz::replay::model_innovation(&self.cfg, &e, &amplitude_v);
                // The mirror's report of this frame (it saw the same optical frame just before).
                let report = self
                    .mirror
                    .as_ref()
                    .and_then(|m| m.last_update())
                    .filter(|r| r.t_us == e.t_us);
                self.reported += u64::from(report.is_some());
                let (nis, nis_dof, update_rows) = inlock_viz::frame::update_fields(report.as_ref());
                let frame = ReplayFrame {
                    t_s: e.t_us.saturating_sub(t0) as f64 * 1e-6,
                    estimate: Some(e),
                    reference: None,
                    amplitude_v,
                    led_count,
                    innovation,
                    nis,
                    nis_dof,
                    update_rows,
                };
                self.rows.log(rec, &frame)?;
                self.frames += 1;
            }
            DeviceMsg::Log(l) => {
                rec.log(
                    "/events/device",
                    &TextLog::new(format!("{:?}: {}", l.level, l.text))
                        .with_level(TextLogLevel::INFO),
                )?;
            }
            _ => {}
        }
        Ok(())
    }
}

fn load_setup(args: &LiveArgs) -> Result<(Config, String, String)> {
    let cfg = match &args.config {
        Some(p) => Config::load(p).with_context(|| format!("loading {}", p.display()))?,
        None => Config::paper_default(),
    };
    let cal_toml = match &args.calibration {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            Calibration::from_toml_str(&text, &p.display().to_string())
                .with_context(|| format!("parsing {}", p.display()))?;
            text
        }
        None => String::new(),
    };
    let cfg_toml = cfg
        .to_toml_string()
        .context("writing the configuration metadata")?;
    Ok((cfg, cfg_toml, cal_toml))
}

fn default_record_path() -> PathBuf {
    let secs = inlock_host::record::now_ns() / 1_000_000_000;
    PathBuf::from(format!("live-{secs}.mcap"))
}

pub fn run(args: &LiveArgs) -> Result<()> {
    match (&args.from_recording, &args.port) {
        (Some(path), _) => {
            let r = inlock_host::Recording::open(path)
                .with_context(|| format!("opening {}", path.display()))?;
            let bytes: Vec<u8> = r
                .frames()
                .iter()
                .flat_map(|f| f.raw.iter().copied())
                .collect();
            let link = RecordingLink {
                path: path.clone(),
                bytes: Some(bytes),
            };
            run_with(args, link, false)
        }
        (None, Some(port)) => {
            let link = SerialLink {
                path: port.clone(),
                baud: args.baud,
                timeout: Duration::from_millis(100),
            };
            run_with(args, link, true)
        }
        (None, None) => anyhow::bail!("give --port DEVICE (or --from-recording REC.mcap)"),
    }
}

fn run_with<L: Link>(args: &LiveArgs, link: L, reconnect: bool) -> Result<()> {
    let opts = LogOptions {
        rays: !args.no_rays,
    };
    let (cfg, config_toml, calibration_toml) = load_setup(args)?;
    let mirror_cal = if calibration_toml.trim().is_empty() {
        None
    } else {
        Some(
            Calibration::from_toml_str(&calibration_toml, "--calibration")
                .context("parsing the calibration for the host mirror")?,
        )
    };
    let out = args.record.clone().unwrap_or_else(default_record_path);
    let name = link.name();
    let meta = RecordingMeta {
        source: name.clone(),
        config_toml,
        calibration_toml,
        scenario_toml: None,
    };
    let mut writer = RecordingWriter::create(&out, &meta)
        .with_context(|| format!("creating {}", out.display()))?;

    let rec = open_stream(&args.sink, &format!("live {name}"))?;
    let scene = inlock_viz::replay::scene_from_config(&cfg);
    let extent = inlock_viz::Extent::default();
    inlock_viz::blueprint::send_default_blueprint(&rec, APP_ID, extent, scene.receiver_plane_z_m)?;
    inlock_viz::log_static(&rec, &scene, extent)?;

    let (tx, rx) = mpsc::channel();
    let viewer_rec = rec.clone();
    let viewer = std::thread::spawn(move || -> Result<(u64, u64)> {
        let mut reader = FrameReader::new(ChannelReader {
            rx,
            pending: Vec::new(),
            pos: 0,
        });
        let mut live = LiveLogger::new(cfg, opts);
        if let Some(cal) = &mirror_cal {
            live = live
                .with_mirror(cal)
                .context("building the host mirror of the estimator")?;
        }
        loop {
            match reader.next_event() {
                Ok(Event::Frame { frame, .. }) => live.handle(&viewer_rec, &frame.msg)?,
                Ok(Event::Eof) => break,
                Ok(_) => {}
                Err(e) => return Err(e).context("reading the tee of the device stream"),
            }
        }
        Ok((live.frames, live.reported))
    });

    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed))
            .context("installing the Ctrl-C handler")?;
    }
    let mut link = TeeLink { inner: link, tx };
    let rec_opts = RecordOptions {
        duration: args.duration_s.map(Duration::from_secs_f64),
        reconnect,
        ..RecordOptions::default()
    };
    eprintln!("live: recording {name} to {} (Ctrl-C stops)", out.display());
    let result = record(
        &mut link,
        &mut writer,
        &stop,
        &rec_opts,
        |stats, elapsed| {
            if std::io::IsTerminal::is_terminal(&std::io::stderr()) {
                eprint!(
                    "\rlive: {:>6.1} s  {}",
                    elapsed.as_secs_f64(),
                    stats.summary()
                );
            }
        },
    );
    eprintln!();
    drop(link); // closes the tee: the viewer thread drains what is left and ends
    let path = writer.finish().context("closing the recording")?;
    let (frames, reported) = viewer
        .join()
        .map_err(|_| anyhow::anyhow!("the viewer thread panicked"))??;
    let (reason, stats) = result.context("recording")?;
    finish_stream(rec, &args.sink)?;
    eprintln!(
        "live: stopped ({reason:?}); {}; {frames} estimates streamed ({reported} with the host mirror's update report); recording {}",
        stats.summary(),
        path.display()
    );
    Ok(())
}

fn finish_stream(rec: RecordingStream, sink: &SinkArgs) -> Result<()> {
    crate::finish(rec, sink)
}
