//! Where frames come from: a serial device (reconnecting after unplugs) or a recording played
//! back in real time.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Result;
use inlock_host::record::{RecordOptions, SerialLink, StopReason, now_ns, record};
use inlock_host::recording::{Recording, RecordingMeta};

use crate::publish::Publisher;

/// A frame source.
#[derive(Debug)]
pub enum Source {
    /// A device on a serial port.
    Serial { path: PathBuf, baud: u32 },
    /// A recording.
    Replay {
        rec: Box<Recording>,
        speed: f64,
        sim_time: bool,
    },
}

impl Source {
    /// The device at `path`.
    pub fn serial(path: PathBuf, baud: u32) -> Source {
        Source::Serial { path, baud }
    }

    /// The recording at `path`, read (and verified) whole before playing.
    pub fn replay(path: &Path, speed: f64, sim_time: bool) -> Result<Source> {
        let rec = Recording::open(path)?;
        if rec.frames.is_empty() {
            anyhow::bail!("{}: no device frames to replay", path.display());
        }
        Ok(Source::Replay {
            rec: Box::new(rec),
            speed,
            sim_time,
        })
    }

    /// Name for diagnostics and the recording.
    pub fn name(&self) -> String {
        match self {
            Source::Serial { path, .. } => format!("serial:{}", path.display()),
            Source::Replay { rec, .. } => format!("replay:{}", rec.path.display()),
        }
    }

    /// Metadata of a recording made from this source.
    pub fn meta(&self) -> RecordingMeta {
        match self {
            Source::Serial { .. } => RecordingMeta {
                source: self.name(),
                ..RecordingMeta::default()
            },
            Source::Replay { rec, .. } => RecordingMeta {
                source: self.name(),
                ..rec.meta.clone()
            },
        }
    }

    /// Feeds every frame to `p` until the stream ends, `stop` is raised or `duration` passes;
    /// returns why it ended.
    pub fn run(
        &self,
        stop: &AtomicBool,
        duration: Option<f64>,
        p: &mut Publisher,
    ) -> Result<String> {
        match self {
            Source::Replay {
                rec,
                speed,
                sim_time,
            } => {
                let start = Instant::now();
                let over = || duration.is_some_and(|d| start.elapsed().as_secs_f64() >= d);
                let t0 = rec.frames[0].receive_time_ns;
                for (i, f) in rec.frames.iter().enumerate() {
                    let due = Duration::from_secs_f64(
                        (f.receive_time_ns.saturating_sub(t0)) as f64 * 1e-9 / speed,
                    );
                    loop {
                        if stop.load(Ordering::Relaxed) {
                            return Ok(format!("stopped after {i} of {} frames", rec.frames.len()));
                        }
                        if over() {
                            return Ok(format!("duration reached after {i} frames"));
                        }
                        let now = start.elapsed();
                        if now >= due {
                            break;
                        }
                        std::thread::sleep((due - now).min(Duration::from_millis(50)));
                    }
                    let arrival = now_ns();
                    let clock_arrival = if *sim_time {
                        f.receive_time_ns
                    } else {
                        arrival
                    };
                    p.on_frame(arrival, clock_arrival, &f.raw, &f.frame)?;
                }
                Ok(format!("recording ended after {} frames", rec.frames.len()))
            }
            Source::Serial { path, baud } => {
                let mut link = SerialLink {
                    path: path.clone(),
                    baud: *baud,
                    timeout: Duration::from_millis(100),
                };
                let opts = RecordOptions {
                    duration: duration.map(Duration::from_secs_f64),
                    ..RecordOptions::default()
                };
                let (reason, stats) = record(&mut link, p, stop, &opts, |_, _| {})?;
                let frames = stats.frames;
                Ok(match reason {
                    StopReason::Stopped => format!("stopped after {frames} frames"),
                    StopReason::Duration => format!("duration reached after {frames} frames"),
                    StopReason::Disconnected => {
                        format!("the device went away after {frames} frames")
                    }
                })
            }
        }
    }
}
