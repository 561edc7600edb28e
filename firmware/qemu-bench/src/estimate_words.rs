//! The floats of an `Estimate` as the harness prints them on an `E` line. Shared word for word
//! with the host side (`tools/inlock-mcu-bench` includes this file), so both compare the same
//! fields in the same order.

use inlock_core::Estimate;

/// Floats of an estimate: position 3, velocity 2, quaternion 4, position covariance 9, heading
/// variance 1, heading-position covariances 2, tilt variance 1.
pub const ESTIMATE_WORDS: usize = 22;

/// Every float of `e` as its bits, in the `E` line's order (time and health are printed apart).
/// The destructuring names every field, so a field added to `Estimate` does not build until it
/// is printed and compared.
pub fn estimate_words(e: &Estimate) -> [u32; ESTIMATE_WORDS] {
    let Estimate {
        t_us: _,
        position_m: p,
        velocity_body_m_s: v,
        q_wxyz: q,
        position_cov_m2: c,
        yaw_var_rad2,
        yaw_xy_cov_m_rad: yxy,
        tilt_var_rad2,
        health: _,
    } = e;
    [
        p[0],
        p[1],
        p[2],
        v[0],
        v[1],
        q[0],
        q[1],
        q[2],
        q[3],
        c[0],
        c[1],
        c[2],
        c[3],
        c[4],
        c[5],
        c[6],
        c[7],
        c[8],
        *yaw_var_rad2,
        yxy[0],
        yxy[1],
        *tilt_var_rad2,
    ]
    .map(f32::to_bits)
}
