//! Plausible device frames, for tests that play the device.

use inlock_wire::*;

/// The estimate a test device sends for its `k`-th optical frame at `t_us`: a robot swaying
/// along x and in heading, with a small position and heading variance.
pub fn estimate(t_us: u64, k: u64) -> EstimateMsg {
    let x = (k as f32 * 0.01).sin();
    EstimateMsg {
        t_us,
        position_m: [0.5 * x, 0.9, 0.0],
        velocity_body_m_s: [0.2, 0.0],
        q_wxyz: [(x * 0.5).cos(), 0.0, 0.0, (x * 0.5).sin()],
        position_cov_m2: [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 0.0],
        yaw_var_rad2: 1e-3,
        yaw_xy_cov_m_rad: [0.0; 2],
        tilt_var_rad2: 0.0,
        health: 1,
    }
}

/// A plausible device stream: a Hello, then per 30 ms three IMU samples, an optical frame and
/// an estimate; a status every 33 optical frames and a log line now and then.
pub fn device_stream(n_frames: usize) -> Vec<Frame<DeviceMsg>> {
    let mut out = Vec::with_capacity(n_frames);
    let mut seq = 0u32;
    let mut push = |out: &mut Vec<Frame<DeviceMsg>>, msg| {
        out.push(Frame { seq, msg });
        seq = seq.wrapping_add(1);
    };
    push(
        &mut out,
        DeviceMsg::Hello(Hello {
            protocol_version: PROTOCOL_VERSION,
            firmware_version: [0, 1, 0],
            config_hash: 0xABCD_0123,
            led_count: 2,
            optical_scheme: 0,
        }),
    );
    let mut k = 0u64;
    while out.len() < n_frames {
        let t = 1_000_000 + k * 30_000;
        let x = (k as f32 * 0.01).sin();
        for i in 0..3u64 {
            push(
                &mut out,
                DeviceMsg::Imu(Imu {
                    t_us: t + i * 10_000,
                    gyro_rad_s: [0.01 * x, -0.02, 0.3 + x],
                    accel_m_s2: [0.1, -0.05 * x, 9.81],
                }),
            );
        }
        push(
            &mut out,
            DeviceMsg::Optical(Optical {
                t_us: t + 30_000,
                slot_end_us: [t + 15_000, t + 30_000, t + 30_000],
                led_count: 2,
                amplitude_v: [0.8 + x, 0.6, 0.0, 0.75, 0.55 - x * 0.1, 0.0, 0.7, 0.5, 0.0],
            }),
        );
        push(&mut out, DeviceMsg::Estimate(estimate(t + 30_000, k)));
        if k % 33 == 32 {
            push(
                &mut out,
                DeviceMsg::Status(Status {
                    t_us: t,
                    frames_sent: k as u32,
                    ..Status::default()
                }),
            );
        }
        if k % 100 == 50 {
            let text = heapless::String::try_from("tick").unwrap_or_default();
            push(
                &mut out,
                DeviceMsg::Log(Log {
                    t_us: t,
                    level: LogLevel::Info,
                    text,
                }),
            );
        }
        k += 1;
    }
    out.truncate(n_frames);
    out
}

/// The complete wire frame (delimiter included) of `frame`.
pub fn encode_one(frame: &Frame<DeviceMsg>) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    encode(frame, &mut buf)
        .expect("test frames encode")
        .to_vec()
}

/// Complete wire frames (delimiter included) of `frames`.
pub fn encode_all(frames: &[Frame<DeviceMsg>]) -> Vec<Vec<u8>> {
    frames.iter().map(encode_one).collect()
}
