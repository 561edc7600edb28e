//! The clock model end to end through a real pseudo-terminal: a fake device whose clock runs
//! 100 ppm fast (and, in a second run, 100 ppm slow) against the host's writes frames to the
//! master side; `inlock-bridge --port SLAVE --record OUT.mcap` reads the slave like a serial
//! port. Every `/inlock/pose` it records carries the stamp the clock model gave the
//! measurement, which must lie within [`BOUND_NS`] of the host time at which the fake device
//! measured (the instant it wrote the frame).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use inlock_host::record::now_ns;
use inlock_test_device::frames::{encode_one, estimate};
use inlock_test_device::pty::{pair, write_all};
use inlock_wire::{DeviceMsg, Frame, Hello, Imu, PROTOCOL_VERSION};

/// Device frame period, µs of true time: IMU at 100 Hz, an estimate with every third.
const PERIOD_US: u64 = 10_000;
/// Length of each run, s: several clock-model windows, so that an uncorrected 100 ppm drift
/// (100 µs per second) would have grown well past the bound.
const RUN_S: f64 = 12.0;
/// Stamps are judged once the model fits a slope (after `MIN_SLOPE_SPAN_S` of device time).
const SETTLE_S: f64 = inlock_host::clock::MIN_SLOPE_SPAN_S + 0.5;
/// Allowed median |stamp − true measurement time|: the model lays its line on the lower
/// envelope of the arrivals, so a stamp is late by the pty's minimum latency (tens of µs) plus
/// the envelope's error (a few µs: `inlock_host::clock`'s burst test derives it). A model that
/// ignored the drift would be off by 100 ppm × the time since its fastest frame: about 380 µs in
/// the middle of a window of 1024 frames at 133 frames/s.
const MEDIAN_BOUND_NS: f64 = 250_000.0;
/// Allowed worst |stamp − true measurement time|: when the bridge's process is not scheduled
/// for a while, the frames that waited arrive late together, but above the envelope, which they
/// do not move. The envelope is off by at most about three times the latency, above the pty's
/// minimum, of the fastest frame in each quarter of the window (`inlock_host::clock`'s burst
/// test): only a bridge starved for most of a quarter window (330 frames, 2.5 s) comes near
/// this bound.
const WORST_BOUND_NS: f64 = 1_000_000.0;

struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Plays a device whose clock runs `ppm` off the host's for `RUN_S`; returns the bridge's
/// recording and, per estimate's device time, the host time it was measured at.
fn run(ppm: f64, dir: &Path) -> (PathBuf, HashMap<u64, u64>) {
    let (mut master, slave, name) = pair();
    let out = dir.join(format!("clock{ppm:+}.mcap"));
    let child = Command::new(env!("CARGO_BIN_EXE_inlock-bridge"))
        .arg("--port")
        .arg(&name)
        .arg("--record")
        .arg(&out)
        .args(["--duration", &format!("{}", RUN_S + 5.0)])
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start inlock-bridge");
    let mut bridge = Kill(child);
    // The bridge creates the recording once it has opened the port.
    let deadline = Instant::now() + Duration::from_secs(20);
    while !out.exists() {
        assert!(Instant::now() < deadline, "inlock-bridge did not start");
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut seq = 0u32;
    let hello = DeviceMsg::Hello(Hello {
        protocol_version: PROTOCOL_VERSION,
        firmware_version: [0, 1, 0],
        config_hash: 1,
        led_count: 2,
        optical_scheme: 0,
    });
    write_all(&mut master, &encode_one(&Frame { seq, msg: hello }));
    // The device clock: an arbitrary epoch, then (1 + ppm·1e-6) device µs per host µs.
    let device_epoch_us = 7_000_000.0;
    let start_ns = now_ns();
    let start = Instant::now();
    let mut measured = HashMap::new();
    let mut k = 0u64;
    while start.elapsed().as_secs_f64() < RUN_S {
        let due = Duration::from_micros(k * PERIOD_US);
        if let Some(wait) = due.checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
        // The measurement is taken now and sent at once.
        let host_ns = now_ns();
        let t_us = (device_epoch_us + (host_ns - start_ns) as f64 * 1e-3 * (1.0 + ppm * 1e-6))
            .round() as u64;
        seq = seq.wrapping_add(1);
        let msg = if k % 3 == 2 {
            measured.insert(t_us, host_ns);
            DeviceMsg::Estimate(estimate(t_us, k))
        } else {
            DeviceMsg::Imu(Imu {
                t_us,
                gyro_rad_s: [0.0, 0.0, 0.1],
                accel_m_s2: [0.0, 0.0, 9.81],
            })
        };
        write_all(&mut master, &encode_one(&Frame { seq, msg }));
        k += 1;
    }
    // Ctrl-C's way out: the bridge closes the recording on SIGINT.
    // SAFETY: a signal to the child this test spawned.
    unsafe {
        libc::kill(bridge.0.id() as i32, libc::SIGINT);
    }
    let status = bridge.0.wait().expect("bridge exit");
    assert!(status.success(), "inlock-bridge failed: {status}");
    drop(master);
    drop(slave);
    (out, measured)
}

/// `(device µs, stamp ns)` of every `/inlock/pose` in `path`: the device time from the
/// message's publish time (the recording's convention), the stamp from its CDR header.
fn recorded_stamps(path: &Path) -> Vec<(u64, u64)> {
    let bytes = std::fs::read(path).expect("recording");
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let m = m.expect("MCAP message");
        if m.channel.topic != "/inlock/pose" {
            continue;
        }
        let d = &m.data;
        assert_eq!(&d[..4], &[0, 1, 0, 0], "CDR little-endian");
        let sec = u32::from_le_bytes(d[4..8].try_into().unwrap());
        let nsec = u32::from_le_bytes(d[8..12].try_into().unwrap());
        out.push((
            m.publish_time / 1000,
            u64::from(sec) * 1_000_000_000 + u64::from(nsec),
        ));
    }
    out
}

fn check(ppm: f64, path: &Path, measured: &HashMap<u64, u64>) {
    let stamps = recorded_stamps(path);
    assert!(
        stamps.len() as f64 > 0.9 * measured.len() as f64,
        "{} poses recorded of {} sent",
        stamps.len(),
        measured.len()
    );
    let first_us = stamps.iter().map(|s| s.0).min().unwrap();
    let mut errors = Vec::new();
    for &(t_us, stamp_ns) in &stamps {
        let truth = *measured
            .get(&t_us)
            .unwrap_or_else(|| panic!("pose at device time {t_us} µs was never sent"));
        if (t_us - first_us) as f64 * 1e-6 < SETTLE_S {
            continue;
        }
        let err = stamp_ns as f64 - truth as f64;
        errors.push(err.abs());
    }
    assert!(errors.len() > 200, "{} poses judged", errors.len());
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    let worst = errors[errors.len() - 1];
    eprintln!(
        "clock {ppm:+} ppm: |stamp - measurement| median {:.0} µs, worst {:.0} µs over {} poses",
        median * 1e-3,
        worst * 1e-3,
        errors.len()
    );
    assert!(
        median <= MEDIAN_BOUND_NS,
        "{ppm:+} ppm: stamps are {:.0} µs off their measurements in the median (bound {:.0} µs)",
        median * 1e-3,
        MEDIAN_BOUND_NS * 1e-3
    );
    assert!(
        worst <= WORST_BOUND_NS,
        "{ppm:+} ppm: a stamp is {:.0} µs off its measurement (bound {:.0} µs)",
        worst * 1e-3,
        WORST_BOUND_NS * 1e-3
    );
}

#[test]
fn stamps_follow_measurements_with_the_device_clock_100_ppm_off() {
    let dir = tempfile::tempdir().unwrap();
    // Both runs at once: independent ptys and bridges.
    let d = dir.path().to_path_buf();
    let slow = std::thread::spawn(move || run(-100.0, &d));
    let (fast_path, fast) = run(100.0, dir.path());
    let (slow_path, slow) = slow.join().expect("the -100 ppm run");
    check(100.0, &fast_path, &fast);
    check(-100.0, &slow_path, &slow);
}
