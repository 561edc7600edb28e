//! What the application's tests share: a sink that keeps every byte, the slot sampler driven at
//! [`SAMPLE_RATE_HZ`], a level and still IMU, a still estimate, and the sent frames decoded.

use super::*;
use inlock_core::{Estimate, ImuSample};
use inlock_wire::Status;

/// A sink that keeps every byte.
#[derive(Debug, Default)]
pub(super) struct Sink(pub(super) Vec<u8>);
impl ByteSink for Sink {
    fn push_all(&mut self, b: &[u8]) -> bool {
        self.0.extend_from_slice(b);
        true
    }
}

/// Runs `sampler` for `us` from `*t_us` (advanced) at [`SAMPLE_RATE_HZ`] in front of the
/// two-LED beacon synchronised with it (LED1, LED2, dark in 15 ms slots: LED
/// `(t - 1) / SLOT_US % 3` lit, none in the third slot): channel `ch` reads `on[ch]` while its
/// LED is lit and `off` otherwise. Each slot the sampler closes goes to `slot`.
pub(super) fn drive_sampler(
    sampler: &mut SlotSampler,
    t_us: &mut u64,
    us: u64,
    on: [u16; 6],
    off: u16,
    mut slot: impl FnMut(SlotResult),
) {
    let period = 1_000_000 / u64::from(SAMPLE_RATE_HZ);
    for _ in 0..us / period {
        *t_us += period;
        let led = ((*t_us - 1) / SLOT_US % 3) as usize;
        let mut raw = [off; 6];
        for (ch, pin) in crate::pins::ANALOG.iter().enumerate() {
            if pin.led == led {
                raw[ch] = on[ch];
            }
        }
        if let Some(s) = sampler.on_sample(raw, *t_us) {
            slot(s);
        }
    }
}

/// The IMU sample of a receiver at rest and level, taken at `t_us`.
pub(super) fn level_imu(t_us: u64) -> ImuSample {
    ImuSample {
        t_us,
        gyro_rad_s: [0.0; 3],
        accel_m_s2: [0.0, 0.0, 9.81],
    }
}

/// An estimate at `position_m`, level, at rest, with zero covariances and `health`.
pub(super) fn still_estimate(t_us: u64, position_m: [f32; 3], health: Health) -> Estimate {
    Estimate {
        t_us,
        position_m,
        velocity_body_m_s: [0.0; 2],
        q_wxyz: [1.0, 0.0, 0.0, 0.0],
        position_cov_m2: [0.0; 9],
        yaw_var_rad2: 0.0,
        yaw_xy_cov_m_rad: [0.0; 2],
        tilt_var_rad2: 0.0,
        health,
    }
}

/// Every frame in `bytes` (a sink's), decoded.
pub(super) fn device_msgs(bytes: &[u8]) -> Vec<DeviceMsg> {
    bytes
        .split_inclusive(|&b| b == 0)
        .filter(|f| f.len() > 1)
        .map(|f| {
            inlock_wire::decode::<DeviceMsg>(f)
                .expect("every frame decodes")
                .msg
        })
        .collect()
}

/// The status frames among `bytes`.
pub(super) fn statuses_in(bytes: &[u8]) -> Vec<Status> {
    device_msgs(bytes)
        .into_iter()
        .filter_map(|m| match m {
            DeviceMsg::Status(s) => Some(s),
            _ => None,
        })
        .collect()
}
