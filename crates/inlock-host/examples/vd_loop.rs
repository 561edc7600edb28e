//! Profiling aid: verify-and-decode of a synthetic stream in a loop (`perf record` this).
use inlock_host::{Event, FrameReader};
use inlock_wire::*;
fn main() {
    let mut stream = Vec::new();
    let mut buf = [0u8; MAX_FRAME_LEN];
    for i in 0..20_000u32 {
        let msg = DeviceMsg::Imu(Imu {
            t_us: u64::from(i) * 1000,
            gyro_rad_s: [0.1, 0.2, 0.3],
            accel_m_s2: [0.0, 0.1, 9.8],
        });
        stream.extend_from_slice(encode(&Frame { seq: i, msg }, &mut buf).unwrap_or(&[]));
    }
    let t = std::time::Instant::now();
    let mut n = 0u64;
    for _ in 0..100 {
        let mut r = FrameReader::new(&stream[..]);
        while let Ok(ev) = r.next_event() {
            match ev {
                Event::Frame { .. } => n += 1,
                Event::Eof => break,
                _ => {}
            }
        }
    }
    println!(
        "{n} frames, {:.0} frames/s",
        n as f64 / t.elapsed().as_secs_f64()
    );
}
