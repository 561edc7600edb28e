//! `inlock`: record an InLock device over serial, and work with recordings afterwards.

use std::fs::File;
use std::io::{BufWriter, IsTerminal};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use inlock_core::{Calibration, Config, Mode};
use inlock_host::record::{self, Link, RecordOptions, SerialLink, StopReason};
use inlock_host::recording::{Recording, RecordingMeta, RecordingWriter};
use inlock_host::{attitude, export, health, replay, serial};
use inlock_wire::{BAUD_RATE, DeviceMsg, ErrorCause, EstimateMsg};

#[derive(Parser, Debug)]
#[command(
    name = "inlock",
    version,
    about = "InLock host tool: record the sensor, inspect, re-estimate and export recordings"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// List serial ports, marking the likely InLock device (Teensy and common USB-serial IDs).
    Ports,
    /// Record a device to an MCAP file (Ctrl-C stops and closes the file cleanly).
    Record {
        /// Serial port path, or `auto` for the only Teensy / USB-serial port.
        #[arg(long, default_value = "auto")]
        port: String,
        /// Baud rate.
        #[arg(long, default_value_t = BAUD_RATE)]
        baud: u32,
        /// Output recording.
        #[arg(long)]
        out: PathBuf,
        /// Stop after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
        /// Stop at the first disconnect instead of waiting for the device to return.
        #[arg(long)]
        no_reconnect: bool,
        /// Configuration TOML the device runs (stored in the recording).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Calibration TOML the device runs (stored in the recording).
        #[arg(long)]
        calibration: Option<PathBuf>,
    },
    /// Show channels, message counts, duration, error counters and configuration of a recording.
    Info {
        /// The recording.
        recording: PathBuf,
        /// Also print the configuration and calibration in full.
        #[arg(long)]
        full: bool,
    },
    /// Export one CSV row per optical frame (true pose, amplitudes, device estimate).
    Export {
        /// The recording.
        recording: PathBuf,
        /// Output CSV.
        #[arg(long)]
        csv: PathBuf,
    },
    /// Re-run the estimator on the raw frames, write its estimates, compare with the device's.
    Estimate {
        /// The recording.
        recording: PathBuf,
        /// Estimator mode (overrides the recorded configuration's mode).
        #[arg(long, value_parser = ["paper", "full"])]
        mode: Option<String>,
        /// Configuration TOML (default: the one stored in the recording, else paper defaults).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Calibration TOML (default: the one stored in the recording).
        #[arg(long)]
        calibration: Option<PathBuf>,
        /// Output recording: the raw frames plus the host estimates.
        #[arg(long)]
        out: PathBuf,
        /// Exit with an error when host and device estimates are not bit-identical.
        #[arg(long)]
        strict: bool,
    },
    /// Ask the device for its self-test report (reset cause, clock, IMU, ADC dark level and
    /// noise, link, stack, firmware version and image hash) and print it; exits 1 on a failure.
    Selftest {
        /// Serial port path, or `auto` for the only Teensy / USB-serial port.
        #[arg(long, default_value = "auto")]
        port: String,
        /// Baud rate.
        #[arg(long, default_value_t = BAUD_RATE)]
        baud: u32,
        /// Seconds to wait for the report (a full-mode acquisition step delays it).
        #[arg(long, default_value_t = 3.0)]
        timeout: f64,
    },
    /// Send a configuration to the device (SetConfig) and wait for its answer: switches between
    /// paper and full mode on the full-mode firmware (`cargo xtask flash --mode full`); the
    /// paper-only firmware refuses full mode and says so.
    SetConfig {
        /// Serial port path, or `auto` for the only Teensy / USB-serial port.
        #[arg(long, default_value = "auto")]
        port: String,
        /// Baud rate.
        #[arg(long, default_value_t = BAUD_RATE)]
        baud: u32,
        /// Configuration TOML (e.g. data/config/paper.toml).
        #[arg(long)]
        config: PathBuf,
        /// Estimator mode (overrides the file's `mode`).
        #[arg(long, value_parser = ["paper", "full"])]
        mode: Option<String>,
        /// Seconds to wait for the device's answer (a full-mode acquisition step delays it by
        /// ~0.2 s).
        #[arg(long, default_value_t = 3.0)]
        timeout: f64,
    },
    /// Run the complementary filter on an IMU CSV (BROAD format) and write `t_s, qw, qx, qy, qz`.
    Attitude {
        /// IMU CSV, plain or gzip, with columns t_s, gyr_{x,y,z}_rad_s, acc_{x,y,z}_m_s2 (and
        /// ref_q* for --heading-noise).
        #[arg(long)]
        imu: PathBuf,
        /// Output CSV.
        #[arg(long)]
        out: PathBuf,
        /// Feed the emulated optical heading (reference yaw plus this Gaussian noise, rad) at 33 Hz.
        #[arg(long)]
        heading_noise: Option<f64>,
        /// Seed of the heading noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Configuration TOML whose `[cf]` section to use (default: the library's time
        /// constants, `ComplementaryConfig::default()`; data/config/paper.toml: the paper's gains).
        #[arg(long)]
        config: Option<PathBuf>,
    },
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Ports => ports(),
        Cmd::Record {
            port,
            baud,
            out,
            duration,
            no_reconnect,
            config,
            calibration,
        } => record_cmd(
            &port,
            baud,
            &out,
            duration,
            !no_reconnect,
            config,
            calibration,
        ),
        Cmd::Info { recording, full } => info(&recording, full),
        Cmd::Export { recording, csv } => export_cmd(&recording, &csv),
        Cmd::Estimate {
            recording,
            mode,
            config,
            calibration,
            out,
            strict,
        } => estimate_cmd(
            &recording,
            mode.as_deref(),
            config,
            calibration,
            &out,
            strict,
        ),
        Cmd::Attitude {
            imu,
            out,
            heading_noise,
            seed,
            config,
        } => attitude_cmd(&imu, &out, heading_noise, seed, config),
        Cmd::SetConfig {
            port,
            baud,
            config,
            mode,
            timeout,
        } => set_config_cmd(&port, baud, &config, mode.as_deref(), timeout),
        Cmd::Selftest {
            port,
            baud,
            timeout,
        } => selftest_cmd(&port, baud, timeout),
    }
}

fn selftest_cmd(port: &str, baud: u32, timeout_s: f64) -> Result<()> {
    use inlock_host::selftest;
    anyhow::ensure!(
        timeout_s.is_finite() && timeout_s > 0.0,
        "--timeout must be a positive number of seconds"
    );
    let path = port_path(port)?;
    let mut tty = serial::open(&path, baud, Duration::from_millis(100))
        .with_context(|| format!("opening {}", path.display()))?;
    let report = selftest::ask(&mut tty, Duration::from_secs_f64(timeout_s))
        .with_context(|| format!("selftest on {}", path.display()))?;
    print!("{}", selftest::format_report(&report));
    anyhow::ensure!(
        selftest::passed(&report),
        "the selftest found failures (above)"
    );
    Ok(())
}

fn set_config_cmd(
    port: &str,
    baud: u32,
    config: &Path,
    mode: Option<&str>,
    timeout_s: f64,
) -> Result<()> {
    use inlock_host::setconfig::{self, Answer};
    let mut cfg = Config::load(config).with_context(|| format!("loading {}", config.display()))?;
    match mode {
        Some("full") => cfg.mode = Mode::Full,
        Some(_) => cfg.mode = Mode::Paper,
        None => {}
    }
    cfg.validate()
        .map_err(|e| anyhow::anyhow!("{}: {e}", config.display()))?;
    if setconfig::for_device(&mut cfg) {
        eprintln!(
            "full.led_time_offset_s was all zero: using the firmware's slot schedule {:?} s",
            cfg.full.led_time_offset_s
        );
    }
    anyhow::ensure!(
        timeout_s.is_finite() && timeout_s > 0.0,
        "--timeout must be a positive number of seconds"
    );
    let path = port_path(port)?;
    let mut tty = serial::open(&path, baud, Duration::from_millis(100))
        .with_context(|| format!("opening {}", path.display()))?;
    let answer = setconfig::send(&mut tty, &cfg, Duration::from_secs_f64(timeout_s))
        .with_context(|| format!("SetConfig to {}", path.display()))?;
    match answer {
        Answer::Accepted { config_hash } => {
            println!(
                "accepted: the device now runs {} mode (config hash {config_hash:08x})",
                match cfg.mode {
                    Mode::Paper => "paper",
                    Mode::Full => "full",
                }
            );
            Ok(())
        }
        Answer::Rejected(text) => anyhow::bail!("the device refused the configuration: {text}"),
    }
}

/// The serial port `--port` names: a path, or `auto` for [`serial::auto_port`].
fn port_path(port: &str) -> Result<PathBuf> {
    if port == "auto" {
        serial::auto_port()
            .map_err(anyhow::Error::msg)
            .context("--port auto")
    } else {
        Ok(PathBuf::from(port))
    }
}

fn ports() -> Result<()> {
    let ports = serial::list().context("listing serial ports")?;
    if ports.is_empty() {
        println!("no serial ports found");
    }
    for p in &ports {
        println!("{}", serial::describe(p));
    }
    Ok(())
}

fn read_text(path: &Path, what: &str) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("reading the {what} {}", path.display()))
}

fn record_cmd(
    port: &str,
    baud: u32,
    out: &Path,
    duration: Option<f64>,
    reconnect: bool,
    config: Option<PathBuf>,
    calibration: Option<PathBuf>,
) -> Result<()> {
    let path = port_path(port)?;
    let mut link = SerialLink {
        path: path.clone(),
        baud,
        timeout: Duration::from_millis(100),
    };
    let meta = RecordingMeta {
        source: format!("serial:{} @ {baud} Bd", path.display()),
        config_toml: match &config {
            Some(p) => read_text(p, "configuration")?,
            None => String::new(),
        },
        calibration_toml: match &calibration {
            Some(p) => read_text(p, "calibration")?,
            None => String::new(),
        },
        scenario_toml: None,
    };
    // Open the port before creating the file, so a wrong port leaves no empty recording.
    drop(
        link.open()
            .with_context(|| format!("opening serial port {}", path.display()))?,
    );
    let mut writer = RecordingWriter::create(out, &meta)
        .with_context(|| format!("creating recording {}", out.display()))?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed))
            .context("installing the Ctrl-C handler")?;
    }
    let bar = ProgressBar::new_spinner();
    if !std::io::stderr().is_terminal() {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    bar.set_style(
        ProgressStyle::with_template("{spinner} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    let opts = RecordOptions {
        duration: duration.map(Duration::from_secs_f64),
        reconnect,
        ..RecordOptions::default()
    };
    let mut last = (0u64, 0.0f64);
    let (reason, stats) = record::record(&mut link, &mut writer, &stop, &opts, |s, elapsed| {
        let t = elapsed.as_secs_f64();
        let rate = if t > last.1 { (s.frames - last.0) as f64 / (t - last.1) } else { 0.0 };
        last = (s.frames, t);
        bar.set_message(format!(
            "{t:7.1} s  {:8} frames  {rate:7.1} frames/s  drops {}  crc {}  cobs {}  too_long {}  postcard {}  truncated {}  disconnects {}",
            s.frames, s.dropped, s.crc, s.cobs, s.too_long, s.postcard, s.truncated, s.disconnects
        ));
        bar.tick();
    })
    .with_context(|| format!("recording {} to {}", path.display(), out.display()))?;
    bar.finish_and_clear();
    writer
        .finish_with_stats(Some(&stats))
        .with_context(|| format!("closing recording {}", out.display()))?;
    let why = match reason {
        StopReason::Stopped => "stopped (Ctrl-C)",
        StopReason::Duration => "duration reached",
        StopReason::Disconnected => "device disconnected",
    };
    eprintln!("{}: {why}; {}", out.display(), stats.summary());
    Ok(())
}

fn open_recording(path: &Path) -> Result<Recording> {
    Recording::open(path).with_context(|| format!("reading recording {}", path.display()))
}

fn info(path: &Path, full: bool) -> Result<()> {
    let rec = open_recording(path)?;
    println!("recording  {}", path.display());
    println!("source     {}", rec.meta.source);
    println!("protocol   {}", rec.protocol_version);
    match rec.truncated_at {
        None => println!("state      complete (footer present)"),
        Some(o) => println!("state      TRUNCATED at byte {o}: everything before it was read"),
    }
    for f in rec.frames() {
        if let DeviceMsg::Hello(h) = &f.frame.msg {
            println!(
                "device     firmware {}.{}.{}, protocol {}, config hash {:#010x}, {} LEDs, optical scheme {}",
                h.firmware_version[0],
                h.firmware_version[1],
                h.firmware_version[2],
                h.protocol_version,
                h.config_hash,
                h.led_count,
                h.optical_scheme
            );
            break;
        }
    }
    let device_t: Vec<u64> = rec
        .frames()
        .iter()
        .filter_map(|f| match &f.frame.msg {
            DeviceMsg::Imu(m) => Some(m.t_us),
            DeviceMsg::Optical(m) => Some(m.t_us),
            _ => None,
        })
        .collect();
    if let (Some(a), Some(b)) = (device_t.iter().min(), device_t.iter().max()) {
        println!(
            "duration   {:.3} s of device time ({:.3} s .. {:.3} s)",
            (b - a) as f64 / 1e6,
            *a as f64 / 1e6,
            *b as f64 / 1e6
        );
    }
    if let (Some(a), Some(b)) = (rec.frames().first(), rec.frames().last()) {
        println!(
            "received   over {:.3} s of host time",
            (b.receive_time_ns - a.receive_time_ns) as f64 / 1e9
        );
    }
    println!();
    println!(
        "{:<26} {:>9}  {:<12} schema",
        "channel", "messages", "encoding"
    );
    for c in &rec.channels {
        println!(
            "{:<26} {:>9}  {:<12} {}",
            c.topic, c.messages, c.message_encoding, c.schema
        );
    }
    println!();
    let s = rec.recomputed_stats();
    println!(
        "frames     {} verified, {} dropped by sequence gaps, {} sequence restarts",
        s.frames, s.dropped, s.seq_restarts
    );
    print!("rejected  ");
    for c in ErrorCause::ALL {
        if c != ErrorCause::Empty {
            print!(" {} {}", c.name(), s.by_cause(c));
        }
    }
    println!();
    println!("link       {} disconnects", s.disconnects);
    for e in &rec.link_events {
        if e.kind == "reconnected" {
            println!(
                "           gap of {:.3} s ended at host time {} ns",
                e.gap_s.unwrap_or(0.0),
                e.receive_time_ns
            );
        }
    }
    if !rec.link_stats.is_empty() {
        let kv: Vec<String> = rec
            .link_stats
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect();
        println!("recorder   {}", kv.join(" "));
    }
    println!("truth      {} ground-truth poses", rec.ground_truth().len());
    // The health bits by name: the estimates' (estimator and device flags) and the status
    // reports' (device flags, the slot lock among them).
    let (mut est_bits, mut status_bits) = (Vec::new(), Vec::new());
    for f in rec.frames() {
        if let Some(e) = f.frame.msg.estimate() {
            est_bits.push(e.health);
        }
        if let Some(s) = f.frame.msg.status() {
            status_bits.push(s.health);
        }
    }
    println!(
        "health     {} estimates: {}",
        est_bits.len(),
        health::format_counts(&health::counts(est_bits.iter().copied()))
    );
    println!(
        "           {} statuses: {}",
        status_bits.len(),
        health::format_counts(&health::counts(status_bits.iter().copied()))
    );
    println!();
    let show = |name: &str, text: &str| {
        if text.is_empty() {
            println!("{name}: (none stored)");
        } else if full {
            println!("{name}:\n{text}");
        } else {
            let lines: Vec<&str> = text
                .lines()
                .filter(|l| !l.trim_start().starts_with('#') && !l.trim().is_empty())
                .take(6)
                .collect();
            println!("{name} ({} bytes; --full prints it):", text.len());
            for l in lines {
                println!("  {l}");
            }
        }
    };
    show("configuration", &rec.meta.config_toml);
    show("calibration", &rec.meta.calibration_toml);
    if let Some(s) = &rec.meta.scenario_toml {
        show("scenario", s);
    }
    Ok(())
}

fn export_cmd(path: &Path, csv: &Path) -> Result<()> {
    let rec = open_recording(path)?;
    let file = File::create(csv).with_context(|| format!("creating {}", csv.display()))?;
    let rows = export::write_csv(&rec, BufWriter::new(file))
        .with_context(|| format!("writing {}", csv.display()))?;
    eprintln!("{}: {rows} optical frames", csv.display());
    Ok(())
}

fn estimate_cmd(
    path: &Path,
    mode: Option<&str>,
    config: Option<PathBuf>,
    calibration: Option<PathBuf>,
    out: &Path,
    strict: bool,
) -> Result<()> {
    let rec = open_recording(path)?;
    let mut cfg = match &config {
        Some(p) => Config::load(p).with_context(|| format!("configuration {}", p.display()))?,
        None if !rec.meta.config_toml.trim().is_empty() => Config::from_toml_str(
            &rec.meta.config_toml,
            &format!("{} (config.toml attachment)", path.display()),
        )
        .with_context(|| format!("configuration stored in {}", path.display()))?,
        None => Config::paper_default(),
    };
    match mode {
        Some("paper") => cfg.mode = Mode::Paper,
        Some("full") => cfg.mode = Mode::Full,
        _ => {}
    }
    let cal = match &calibration {
        Some(p) => Calibration::load(p).with_context(|| format!("calibration {}", p.display()))?,
        None if !rec.meta.calibration_toml.trim().is_empty() => Calibration::from_toml_str(
            &rec.meta.calibration_toml,
            &format!("{} (calibration.toml attachment)", path.display()),
        )
        .with_context(|| format!("calibration stored in {}", path.display()))?,
        None => bail!(
            "{} stores no calibration; give one with --calibration FILE",
            path.display()
        ),
    };
    let mut est = inlock_core::Estimator::try_new(&cfg, &cal)
        .with_context(|| format!("building the {:?} estimator", cfg.mode))?;
    if let Some(v) = inlock_core::estimator::full_mode_refusal(&cfg, &cal) {
        eprintln!(
            "warning: full mode refused by the calibration's verdict, running paper mode (health flag MODEL_INADEQUATE on every estimate): {v}"
        );
    }
    let bar = if std::io::stderr().is_terminal() {
        ProgressBar::new_spinner()
    } else {
        ProgressBar::hidden()
    };
    bar.set_message(format!("estimating {} frames", rec.frames().len()));
    let host = replay::run(&rec, &mut est);
    bar.finish_and_clear();

    let meta = RecordingMeta {
        source: format!("inlock estimate {} ({})", path.display(), rec.meta.source),
        config_toml: cfg
            .to_toml_string()
            .context("writing the configuration metadata")?,
        calibration_toml: cal
            .to_toml_string()
            .context("writing the calibration metadata")?,
        scenario_toml: rec.meta.scenario_toml.clone(),
    };
    let mut w = RecordingWriter::create(out, &meta)
        .with_context(|| format!("creating {}", out.display()))?;
    for f in rec.frames() {
        w.write_frame(f.receive_time_ns, &f.raw, &f.frame)
            .with_context(|| format!("writing {}", out.display()))?;
    }
    for g in rec.ground_truth() {
        w.write_ground_truth(g)
            .with_context(|| format!("writing {}", out.display()))?;
    }
    for h in &host {
        w.write_replay_estimate(h.receive_time_ns, &EstimateMsg::from(h.estimate))
            .with_context(|| format!("writing {}", out.display()))?;
    }
    w.finish()
        .with_context(|| format!("closing {}", out.display()))?;

    let device = rec.estimates();
    let c = replay::compare(&device, &host);
    println!(
        "{}: {} host estimates ({:?} mode) written",
        out.display(),
        c.host,
        cfg.mode
    );
    if device.is_empty() {
        println!("the recording holds no device estimates to compare with");
        return Ok(());
    }
    println!(
        "device estimates {}, host estimates {}: {} bit-identical, {} differ; max |Δposition| {:.3e} m",
        c.device, c.host, c.identical, c.differing, c.max_position_diff_m
    );
    for (i, t, what) in &c.first_differences {
        println!("  estimate #{i} at {:.6} s: {what}", *t as f64 / 1e6);
    }
    if c.device != c.host {
        println!(
            "  counts differ: the device produced {} estimates, the host {}",
            c.device, c.host
        );
    }
    if strict && (c.differing > 0 || c.device != c.host) {
        bail!("host and device estimates are not bit-identical");
    }
    Ok(())
}

fn attitude_cmd(
    imu: &Path,
    out: &Path,
    heading_noise: Option<f64>,
    seed: u64,
    config: Option<PathBuf>,
) -> Result<()> {
    let cf = match &config {
        Some(p) => {
            Config::load(p)
                .with_context(|| format!("configuration {}", p.display()))?
                .cf
        }
        None => inlock_core::config::ComplementaryConfig::default(),
    };
    if let Some(n) = heading_noise
        && !(n >= 0.0 && n.is_finite())
    {
        bail!("--heading-noise must be a finite, non-negative angle in rad, got {n}");
    }
    let input = attitude::open_csv(imu).with_context(|| format!("opening {}", imu.display()))?;
    let output = File::create(out).with_context(|| format!("creating {}", out.display()))?;
    let opts = attitude::AttitudeOptions {
        cf,
        heading_noise_rad: heading_noise,
        heading_rate_hz: 33.0,
        seed,
    };
    let s = attitude::run(
        input,
        &imu.display().to_string(),
        BufWriter::new(output),
        &opts,
    )?;
    eprintln!(
        "{}: {} rows, {} heading updates, {} rejected IMU steps",
        out.display(),
        s.rows,
        s.heading_updates,
        s.rejected_steps
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_port_path_other_than_auto_is_taken_as_is() {
        assert_eq!(
            port_path("/dev/ttyACM7").unwrap(),
            PathBuf::from("/dev/ttyACM7")
        );
    }
}
