//! Throughput of the host's hot paths, in frames per second, with baselines from the same run:
//!
//! * verify-and-decode (`FrameReader` over a byte stream: delimiter search, COBS, CRC-32,
//!   postcard, sequence check) against a plain memcpy of the same bytes and a CRC-only pass;
//! * record-to-MCAP (`RecordingWriter::write_frame`: raw channel, typed JSON channel, ROS 2 CDR
//!   pose) against writing the same raw bytes to a buffered file.
//!
//! After criterion's report a summary prints frames/s and the ratios (best of 7 timed passes).

use std::hint::black_box;
use std::io::Write;
use std::time::Instant;

use criterion::{Criterion, Throughput};
use inlock_host::clock::ClockModel;
use inlock_host::recording::{RecordingMeta, RecordingWriter};
use inlock_host::{Event, FrameReader};
use inlock_wire::{DeviceMsg, EstimateMsg, Frame, Imu, MAX_FRAME_LEN, Optical, decode, encode};

const N: usize = 20_000;

/// A typical device stream: per optical frame three IMU samples and an estimate.
fn frames() -> Vec<Frame<DeviceMsg>> {
    (0..N)
        .map(|i| {
            let t = 1_000_000 + i as u64 * 6_000;
            let x = i as f32 * 1e-3;
            let msg = match i % 5 {
                0..=2 => DeviceMsg::Imu(Imu {
                    t_us: t,
                    gyro_rad_s: [x, -x, 0.3],
                    accel_m_s2: [0.1, x, 9.81],
                }),
                3 => DeviceMsg::Optical(Optical {
                    t_us: t,
                    slot_end_us: [t - 15_000, t, t],
                    led_count: 2,
                    amplitude_v: [0.8 + x, 0.6, 0.0, 0.75, 0.55, 0.0, 0.7, 0.5 - x, 0.0],
                }),
                _ => DeviceMsg::Estimate(EstimateMsg {
                    t_us: t,
                    position_m: [x, 0.9, 0.0],
                    velocity_body_m_s: [0.2, 0.0],
                    q_wxyz: [1.0, 0.0, 0.0, x],
                    position_cov_m2: [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 0.0],
                    yaw_var_rad2: 1e-3,
                    yaw_xy_cov_m_rad: [0.0; 2],
                    tilt_var_rad2: 0.0,
                    health: 1,
                }),
            };
            Frame { seq: i as u32, msg }
        })
        .collect()
}

struct Data {
    raws: Vec<Vec<u8>>,
    stream: Vec<u8>,
    decoded: Vec<Frame<DeviceMsg>>,
}

fn data() -> Data {
    let decoded = frames();
    let raws: Vec<Vec<u8>> = decoded
        .iter()
        .map(|f| {
            let mut b = [0u8; MAX_FRAME_LEN];
            encode(f, &mut b).expect("bench frames encode").to_vec()
        })
        .collect();
    let stream = raws.concat();
    Data {
        raws,
        stream,
        decoded,
    }
}

fn memcpy(d: &Data, dst: &mut Vec<u8>) -> usize {
    dst.clear();
    dst.extend_from_slice(black_box(&d.stream));
    black_box(dst.len())
}

fn crc_only(d: &Data) -> u32 {
    let mut acc = 0u32;
    for r in &d.raws {
        acc ^= inlock_wire::frame::CRC32.checksum(black_box(r));
    }
    acc
}

fn verify_and_decode(d: &Data) -> usize {
    let mut reader = FrameReader::new(black_box(&d.stream[..]));
    let mut n = 0;
    while let Ok(ev) = reader.next_event() {
        match ev {
            Event::Frame { frame, .. } => {
                black_box(&frame);
                n += 1;
            }
            Event::Eof => break,
            _ => {}
        }
    }
    assert_eq!(n, N);
    n
}

fn decode_presplit(d: &Data) -> usize {
    let mut n = 0;
    for r in &d.raws {
        if let Ok(f) = decode::<DeviceMsg>(black_box(r)) {
            black_box(&f);
            n += 1;
        }
    }
    n
}

fn record(d: &Data, path: &std::path::Path) {
    record_with(d, path, ClockModel::new())
}

/// [`record`] with a clock model of the caller's (the batch fit, as before the incremental
/// hull, for the baseline).
fn record_with(d: &Data, path: &std::path::Path, clock: ClockModel) {
    let mut w = RecordingWriter::create(path, &RecordingMeta::default()).expect("create");
    w.set_clock_model(clock);
    for (i, (r, f)) in d.raws.iter().zip(&d.decoded).enumerate() {
        w.write_frame(i as u64 * 1000, r, f).expect("write");
    }
    w.finish().expect("finish");
}

/// A device's arrivals for the clock model alone: per optical frame three IMU samples 10 ms
/// apart, the optical frame and its estimate (the estimate's device time is the optical
/// frame's, after a later IMU sample), arriving 1 ms after the measurement plus an exponential
/// jitter of mean 0.3 ms (a fixed-seed generator); `true` marks the frames a stamp is asked for.
fn clock_arrivals() -> Vec<(u64, u64, bool)> {
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut jitter_ns = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let u = ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
        (-u.ln() * 300_000.0) as u64
    };
    let mut out = Vec::with_capacity(N);
    let mut k = 0u64;
    while out.len() < N {
        let t_us = 1_000_000 + k * 10_000;
        let arrival = |t_us: u64, j: u64| 1_700_000_000_000_000_000 + t_us * 1_000 + 1_000_000 + j;
        out.push((t_us, arrival(t_us, jitter_ns()), false));
        if k % 3 == 2 {
            let t_opt = t_us - 5_000;
            out.push((t_opt, arrival(t_us, jitter_ns()), false));
            out.push((t_opt, arrival(t_us, jitter_ns()) + 200_000, true));
        }
        k += 1;
    }
    out.truncate(N);
    out
}

/// Observes every arrival and stamps the estimates, as the recorder does; returns a checksum.
fn clock_only(arrivals: &[(u64, u64, bool)], mut m: ClockModel) -> u64 {
    let mut sum = 0u64;
    for &(t_us, arrival_ns, stamp) in arrivals {
        m.observe(t_us, arrival_ns);
        if stamp {
            sum = sum.wrapping_add(m.to_host_ns(t_us).unwrap_or(0));
        }
    }
    black_box(sum)
}

fn raw_file(d: &Data, path: &std::path::Path) {
    let mut w =
        std::io::BufWriter::with_capacity(64 * 1024, std::fs::File::create(path).expect("create"));
    for r in &d.raws {
        w.write_all(r).expect("write");
    }
    w.flush().expect("flush");
}

fn best_of<F: FnMut()>(mut f: F) -> f64 {
    (0..7)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    let d = data();
    let dir = tempfile::tempdir().expect("tempdir");
    let rec_path = dir.path().join("bench.mcap");
    let raw_path = dir.path().join("bench.raw");
    let mut c = Criterion::default().configure_from_args();
    {
        let mut g = c.benchmark_group("verify_decode");
        g.throughput(Throughput::Elements(N as u64));
        let mut dst = Vec::with_capacity(d.stream.len());
        g.bench_function("baseline_memcpy", |b| b.iter(|| memcpy(&d, &mut dst)));
        g.bench_function("baseline_crc_only", |b| b.iter(|| crc_only(&d)));
        g.bench_function("decode_presplit", |b| b.iter(|| decode_presplit(&d)));
        g.bench_function("frame_reader_verify_decode", |b| {
            b.iter(|| verify_and_decode(&d))
        });
        g.finish();
    }
    {
        let mut g = c.benchmark_group("record_to_mcap");
        g.throughput(Throughput::Elements(N as u64));
        g.sample_size(10);
        g.bench_function("baseline_raw_file", |b| b.iter(|| raw_file(&d, &raw_path)));
        g.bench_function("recording_writer", |b| b.iter(|| record(&d, &rec_path)));
        g.finish();
    }
    c.final_summary();

    let mut dst = Vec::with_capacity(d.stream.len());
    let t_memcpy = best_of(|| {
        memcpy(&d, &mut dst);
    });
    let t_crc = best_of(|| {
        black_box(crc_only(&d));
    });
    let t_pre = best_of(|| {
        black_box(decode_presplit(&d));
    });
    let t_vd = best_of(|| {
        black_box(verify_and_decode(&d));
    });
    let t_raw = best_of(|| raw_file(&d, &raw_path));
    let t_rec = best_of(|| record(&d, &rec_path));
    let t_rec_batch = best_of(|| record_with(&d, &rec_path, ClockModel::batch_reference()));
    let arrivals = clock_arrivals();
    // The same stamps (to the nanosecond of rounding each: the batch fit's intercept is a
    // minimum over every arrival, the incremental one's over the hull's vertices).
    let stamps = arrivals.iter().filter(|a| a.2).count() as u64;
    let (a, b) = (
        clock_only(&arrivals, ClockModel::new()),
        clock_only(&arrivals, ClockModel::batch_reference()),
    );
    assert!(
        a.abs_diff(b) <= stamps,
        "incremental and batch stamps differ"
    );
    let t_clock = best_of(|| {
        clock_only(&arrivals, ClockModel::new());
    });
    let t_clock_batch = best_of(|| {
        clock_only(&arrivals, ClockModel::batch_reference());
    });
    let fps = |t: f64| N as f64 / t;
    let bytes = d.stream.len() as f64 / N as f64;
    println!("\nsummary ({N} frames, {bytes:.1} bytes/frame on average, one core, best of 7):");
    println!(
        "  baseline memcpy            {:>12.0} frames/s",
        fps(t_memcpy)
    );
    println!("  baseline CRC-32 only       {:>12.0} frames/s", fps(t_crc));
    println!("  decode (pre-split frames)  {:>12.0} frames/s", fps(t_pre));
    println!(
        "  verify-and-decode (stream) {:>12.0} frames/s  = {:.2}x the CRC-only time, {:.1}x memcpy; goal 1,000,000: {}",
        fps(t_vd),
        t_vd / t_crc,
        t_vd / t_memcpy,
        if fps(t_vd) >= 1e6 { "met" } else { "NOT met" }
    );
    println!("  baseline raw bytes to file {:>12.0} frames/s", fps(t_raw));
    println!(
        "  record to MCAP             {:>12.0} frames/s  = {:.1}x the raw-file time",
        fps(t_rec),
        t_rec / t_raw
    );
    println!(
        "  record to MCAP, batch clock {:>11.0} frames/s  (the clock fit before it was incremental; {:.2}x the time)",
        fps(t_rec_batch),
        t_rec_batch / t_rec
    );
    println!(
        "  clock model alone           {:>11.0} frames/s  (device-like arrivals, a stamp per estimate)",
        fps(t_clock)
    );
    println!(
        "  clock model alone, batch    {:>11.0} frames/s  ({:.1}x the time)",
        fps(t_clock_batch),
        t_clock_batch / t_clock
    );
}
