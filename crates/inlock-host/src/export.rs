//! CSV export: one row per optical frame with the true pose, the amplitudes and the estimate.

use std::collections::HashMap;
use std::io::Write;

use inlock_wire::DeviceMsg;

use crate::quaternion;
use crate::recording::{GroundTruth, Recording};

/// Column names of [`write_csv`], in order.
pub const COLUMNS: [&str; 16] = [
    "t_s",
    "true_x_m",
    "true_y_m",
    "true_z_m",
    "true_roll_rad",
    "true_pitch_rad",
    "true_yaw_rad",
    "v_a1",
    "v_a2",
    "v_b1",
    "v_b2",
    "v_c1",
    "v_c2",
    "est_x_m",
    "est_y_m",
    "est_yaw_rad",
];

/// Ground truth further apart than this around a frame is not interpolated, µs (a motion-capture
/// dropout must leave the row empty rather than invent a pose).
pub const MAX_TRUTH_GAP_US: u64 = 100_000;

/// Roll, pitch, yaw (rad) of a body → world quaternion `[w, x, y, z]` with
/// `R = Rz(yaw) Ry(pitch) Rx(roll)` (ROS / REP 103 convention).
pub fn rpy_from_quaternion(q: [f64; 4]) -> [f64; 3] {
    let (roll, pitch, yaw) = quaternion::rotation(q).euler_angles();
    [roll, pitch, yaw]
}

/// Ground truth at `t_us`: linear in position, normalised linear (sign-aligned) in orientation,
/// between the two samples around it; `None` outside the truth or across a gap.
pub fn truth_at(sorted: &[GroundTruth], t_us: u64) -> Option<GroundTruth> {
    let i = sorted.partition_point(|g| g.t_us < t_us);
    let after = sorted.get(i)?;
    if after.t_us == t_us {
        return Some(*after);
    }
    let before = sorted.get(i.checked_sub(1)?)?;
    if after.t_us - before.t_us > MAX_TRUTH_GAP_US {
        return None;
    }
    let s = (t_us - before.t_us) as f64 / (after.t_us - before.t_us) as f64;
    let position_m: [f64; 3] = std::array::from_fn(|k| {
        before.position_m[k] + s * (after.position_m[k] - before.position_m[k])
    });
    Some(GroundTruth {
        t_us,
        position_m,
        q_wxyz: quaternion::nlerp(before.q_wxyz, after.q_wxyz, s)?,
    })
}

/// Writes the CSV of `rec` to `out`; returns the number of rows.
pub fn write_csv<W: Write>(rec: &Recording, out: W) -> csv::Result<usize> {
    let mut truth = rec.ground_truth().to_vec();
    truth.sort_by_key(|g| g.t_us);
    let mut estimates = HashMap::new();
    for f in rec.frames() {
        if let DeviceMsg::Estimate(e) = &f.frame.msg {
            estimates.insert(e.t_us, *e);
        }
    }
    let mut w = csv::Writer::from_writer(out);
    w.write_record(COLUMNS)?;
    let mut rows = 0;
    for f in rec.frames() {
        let DeviceMsg::Optical(o) = &f.frame.msg else {
            continue;
        };
        let mut row: Vec<String> = Vec::with_capacity(COLUMNS.len());
        row.push(format!("{:.6}", o.t_us as f64 / 1e6));
        match truth_at(&truth, o.t_us) {
            Some(g) => {
                let rpy = rpy_from_quaternion(g.q_wxyz);
                row.extend(g.position_m.iter().chain(rpy.iter()).map(|v| v.to_string()));
            }
            None => row.extend(std::iter::repeat_n(String::new(), 6)),
        }
        // [A1, A2, A3, B1, B2, B3, C1, C2, C3]: LED1 and LED2 of each photodiode.
        for i in [0, 1, 3, 4, 6, 7] {
            row.push(o.amplitude_v[i].to_string());
        }
        match estimates.get(&o.t_us) {
            Some(e) => {
                let q = e.q_wxyz.map(f64::from);
                row.push(e.position_m[0].to_string());
                row.push(e.position_m[1].to_string());
                row.push(rpy_from_quaternion(q)[2].to_string());
            }
            None => row.extend(std::iter::repeat_n(String::new(), 3)),
        }
        w.write_record(&row)?;
        rows += 1;
    }
    w.flush()?;
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rpy_matches_the_zyx_convention() {
        // q = Rz(yaw) Ry(pitch) Rx(roll) built from half angles.
        let (r, p, y) = (0.1f64, -0.2f64, 2.5f64);
        let (cr, sr) = ((r / 2.0).cos(), (r / 2.0).sin());
        let (cp, sp) = ((p / 2.0).cos(), (p / 2.0).sin());
        let (cy, sy) = ((y / 2.0).cos(), (y / 2.0).sin());
        let q = [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ];
        let got = rpy_from_quaternion(q);
        // Round-off only: 1e-12 rad.
        for (g, w) in got.iter().zip([r, p, y]) {
            assert!((g - w).abs() < 1e-12, "{got:?}");
        }
    }

    #[test]
    fn truth_is_interpolated_and_not_across_gaps() {
        let g = |t: u64, x: f64| GroundTruth {
            t_us: t,
            position_m: [x, 0.0, 0.0],
            q_wxyz: [1.0, 0.0, 0.0, 0.0],
        };
        let truth = [g(0, 0.0), g(10_000, 1.0), g(500_000, 2.0)];
        assert_eq!(truth_at(&truth, 2_500).unwrap().position_m[0], 0.25);
        assert_eq!(truth_at(&truth, 10_000).unwrap().position_m[0], 1.0);
        assert!(truth_at(&truth, 200_000).is_none(), "across a 490 ms gap");
        assert!(truth_at(&truth, 600_000).is_none(), "after the end");
    }
}
