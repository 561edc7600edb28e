//! InLock's orientations as they travel (wire messages, recordings, CSV): Hamilton quaternions
//! as `[w, x, y, z]` arrays, turned into nalgebra rotations for the host's arithmetic. (The
//! estimator core keeps its own f32 quaternion: its bits must match the MCU's.)

use nalgebra::{Quaternion, UnitQuaternion};

/// The rotation of `q_wxyz`, normalised.
pub fn rotation(q_wxyz: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(quaternion(q_wxyz))
}

/// `q` as `[w, x, y, z]`.
pub fn wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

/// Normalised linear interpolation from `a` (`s = 0`) to `b` (`s = 1`), `b` taken with the sign
/// that puts it on `a`'s side (the shorter way round); `None` when the interpolated quaternion
/// has no direction (zero or NaN norm).
pub fn nlerp(a: [f64; 4], b: [f64; 4], s: f64) -> Option<[f64; 4]> {
    let (a, b) = (quaternion(a), quaternion(b));
    let b = if a.dot(&b) < 0.0 { -b } else { b };
    UnitQuaternion::try_new(a.lerp(&b, s), 0.0).map(|q| wxyz(&q))
}

/// `q_wxyz` as it is (not normalised).
fn quaternion(q_wxyz: [f64; 4]) -> Quaternion<f64> {
    let [w, x, y, z] = q_wxyz;
    Quaternion::new(w, x, y, z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arrays_round_trip_and_are_normalised() {
        let q = [0.5, 0.25, 0.125, 0.0625];
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        let back = wxyz(&rotation(q));
        // One division and a square root of four terms: a few ulp.
        for (b, v) in back.iter().zip(q) {
            assert!((b - v / n).abs() < 1e-15, "{back:?}");
        }
    }

    #[test]
    fn nlerp_goes_the_short_way_and_refuses_no_direction() {
        let yaw = |a: f64| [(a / 2.0).cos(), 0.0, 0.0, (a / 2.0).sin()];
        // b's negation is the same rotation: the midpoint lies between 0.2 and 0.6 rad either way.
        for sign in [1.0, -1.0] {
            let b = yaw(0.6).map(|v| sign * v);
            let m = nlerp(yaw(0.2), b, 0.5).expect("a direction");
            let got = 2.0 * m[3].atan2(m[0]);
            // The midpoint of a normalised lerp of two rotations about one axis is exact in angle.
            assert!((got - 0.4).abs() < 1e-12, "{sign}: {got}");
        }
        assert!(nlerp([0.0; 4], [0.0; 4], 0.5).is_none());
        assert!(nlerp([f64::NAN, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], 0.5).is_none());
    }
}
