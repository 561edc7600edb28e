//! Re-running the estimator on a recording's raw frames and comparing with the device.

use inlock_core::{Estimate, Estimator, Input};
use inlock_wire::{DeviceMsg, EstimateMsg};

use crate::recording::Recording;

/// One host estimate and the receive time of the optical frame it followed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Replayed {
    /// Receive time of the optical frame, ns.
    pub receive_time_ns: u64,
    /// The estimate.
    pub estimate: Estimate,
}

/// Runs `est` over the recording's inputs in arrival order.
pub fn run(rec: &Recording, est: &mut Estimator) -> Vec<Replayed> {
    let mut out = Vec::new();
    for f in rec.frames() {
        // Optical frames with their slot end times, as the device feeds its estimator.
        let estimate = match &f.frame.msg {
            DeviceMsg::Imu(m) => est.push(&Input::Imu((*m).into())),
            DeviceMsg::Optical(m) => Some(est.push_optical_stamped(&(*m).into(), m.slot_end_us)),
            _ => continue,
        };
        if let Some(estimate) = estimate {
            out.push(Replayed {
                receive_time_ns: f.receive_time_ns,
                estimate,
            });
        }
    }
    out
}

/// Bit patterns of every field, so NaN == NaN and -0 != +0 (bit identity, not closeness).
fn bits(e: &EstimateMsg) -> Vec<u32> {
    let mut v = Vec::with_capacity(24);
    v.extend(e.position_m.iter().map(|x| x.to_bits()));
    v.extend(e.velocity_body_m_s.iter().map(|x| x.to_bits()));
    v.extend(e.q_wxyz.iter().map(|x| x.to_bits()));
    v.extend(e.position_cov_m2.iter().map(|x| x.to_bits()));
    v.push(e.yaw_var_rad2.to_bits());
    // The device adds its own flags (the slot lock, a missing IMU, ...) to each estimate; the
    // host's estimator cannot know them, so only the estimator's bits are compared.
    v.push(e.health & !crate::health::DEVICE_SIDE);
    v
}

/// How host and device estimates compare.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Comparison {
    /// Device estimates in the recording.
    pub device: usize,
    /// Host estimates.
    pub host: usize,
    /// Pairs (same index) that are bit-identical, time included.
    pub identical: usize,
    /// Pairs that differ.
    pub differing: usize,
    /// Index, time and a description of the first few differences.
    pub first_differences: Vec<(usize, u64, String)>,
    /// Largest |host − device| position difference over the pairs, m.
    pub max_position_diff_m: f64,
}

/// Compares host estimates with the device's, pair by pair in order.
pub fn compare(device: &[Estimate], host: &[Replayed]) -> Comparison {
    let mut c = Comparison {
        device: device.len(),
        host: host.len(),
        ..Comparison::default()
    };
    for (i, (d, h)) in device.iter().zip(host).enumerate() {
        let dm = EstimateMsg::from(*d);
        let hm = EstimateMsg::from(h.estimate);
        let dp = (0..3)
            .map(|k| f64::from(dm.position_m[k]) - f64::from(hm.position_m[k]))
            .map(f64::abs)
            .fold(0.0, f64::max);
        if dp.is_finite() {
            c.max_position_diff_m = c.max_position_diff_m.max(dp);
        }
        if dm.t_us == hm.t_us && bits(&dm) == bits(&hm) {
            c.identical += 1;
        } else {
            c.differing += 1;
            if c.first_differences.len() < 5 {
                let what = if dm.t_us != hm.t_us {
                    format!(
                        "time {} µs on the device, {} µs on the host",
                        dm.t_us, hm.t_us
                    )
                } else {
                    format!(
                        "device position {:?} health {:#x}, host position {:?} health {:#x}",
                        dm.position_m, dm.health, hm.position_m, hm.health
                    )
                };
                c.first_differences.push((i, dm.t_us, what));
            }
        }
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;
    use inlock_core::Health;

    fn estimate(health: Health) -> Estimate {
        Estimate {
            t_us: 30_000,
            position_m: [0.5, -0.25, -2.0],
            velocity_body_m_s: [0.0; 2],
            q_wxyz: [1.0, 0.0, 0.0, 0.0],
            position_cov_m2: [0.0; 9],
            yaw_var_rad2: 1e-3,
            yaw_xy_cov_m_rad: [0.0; 2],
            tilt_var_rad2: 1e-4,
            health,
        }
    }

    #[test]
    fn the_devices_own_flags_do_not_count_as_a_difference_the_estimators_do() {
        let host = |h| Replayed {
            receive_time_ns: 0,
            estimate: estimate(h),
        };
        let device = [estimate(Health::INITIALISED | Health::DEVICE_SLOT_LOCKED)];
        let same = compare(&device, &[host(Health::INITIALISED)]);
        assert_eq!((same.identical, same.differing), (1, 0));
        let other = compare(&device, &[host(Health::INITIALISED | Health::COASTING)]);
        assert_eq!((other.identical, other.differing), (0, 1));
    }
}
