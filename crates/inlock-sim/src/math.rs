//! Small f64 vector and quaternion helpers (Hamilton, `[w, x, y, z]`, body → world).

/// 3-vector.
pub type V3 = [f64; 3];
/// Quaternion `[w, x, y, z]`.
pub type Q = [f64; 4];

/// a + b.
pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
/// a - b.
pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
/// k a.
pub fn scale(a: V3, k: f64) -> V3 {
    [a[0] * k, a[1] * k, a[2] * k]
}
/// a · b.
pub fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
/// a × b.
pub fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
/// |a|.
pub fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}

/// Hamilton product a ⊗ b.
pub fn qmul(a: Q, b: Q) -> Q {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}
/// Conjugate.
pub fn qconj(q: Q) -> Q {
    [q[0], -q[1], -q[2], -q[3]]
}
/// Normalised copy.
pub fn qnorm(q: Q) -> Q {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
}
/// Rotates v by q (q v q*).
pub fn rotate(q: Q, v: V3) -> V3 {
    let p = qmul(qmul(q, [0.0, v[0], v[1], v[2]]), qconj(q));
    [p[1], p[2], p[3]]
}
/// Rotates v by q* (world → body when q is body → world).
pub fn rotate_inv(q: Q, v: V3) -> V3 {
    rotate(qconj(q), v)
}
/// Rotation by `angle` about the unit `axis`.
pub fn qaxis(axis: V3, angle: f64) -> Q {
    let (s, c) = (angle / 2.0).sin_cos();
    [c, axis[0] * s, axis[1] * s, axis[2] * s]
}
/// Rotation vector (axis × angle) → quaternion.
pub fn qexp(r: V3) -> Q {
    let a = norm(r);
    if a < 1e-12 {
        qnorm([1.0, r[0] / 2.0, r[1] / 2.0, r[2] / 2.0])
    } else {
        qaxis(scale(r, 1.0 / a), a)
    }
}
/// Yaw (rotation about world z) of a body → world quaternion, rad.
pub fn yaw(q: Q) -> f64 {
    (2.0 * (q[0] * q[3] + q[1] * q[2])).atan2(1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))
}
/// Wraps an angle to (-pi, pi].
pub fn wrap(a: f64) -> f64 {
    let mut r = a.rem_euclid(std::f64::consts::TAU);
    if r > std::f64::consts::PI {
        r -= std::f64::consts::TAU;
    }
    r
}
/// The shortest rotation taking +z to the unit vector n.
pub fn q_from_z_to(n: V3) -> Q {
    let z = [0.0, 0.0, 1.0];
    let c = dot(z, n);
    let ax = cross(z, n);
    let s = norm(ax);
    if s < 1e-15 {
        return [1.0, 0.0, 0.0, 0.0];
    }
    qaxis(scale(ax, 1.0 / s), s.atan2(c))
}
