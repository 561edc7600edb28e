//! From InLock's estimate to the robot's pose in the map, as ROS 2 expects it (REP 103/105).
//!
//! InLock's world frame has its origin at the beacon, z up (so the receiver is at negative z),
//! and its body frame is the receiver's, origin at photodiode A. A robot wants the pose of its
//! base frame in its map frame. Two configured transforms connect them: the beacon's pose in
//! the map and the receiver's mount on the base. The covariance follows to first order: the
//! mount's lever arm turns attitude uncertainty into position uncertainty, and the map rotation
//! turns both. Axes the estimator does not observe keep a large finite variance
//! ([`inlock_core::error_model::UNOBSERVED_VAR`]) so that a fusing filter ignores them.

use inlock_core::error_model::UNOBSERVED_VAR;
use inlock_wire::EstimateMsg;
use nalgebra::{Matrix3, Matrix6, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::quaternion;

/// A rigid transform: the child frame's origin and orientation in the parent frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// Translation, m.
    pub translation_m: [f64; 3],
    /// Rotation child → parent, Hamilton `[w, x, y, z]`.
    pub q_wxyz: [f64; 4],
}

impl Default for Transform {
    fn default() -> Self {
        Transform::IDENTITY
    }
}

impl Transform {
    /// No translation, no rotation.
    pub const IDENTITY: Transform = Transform {
        translation_m: [0.0; 3],
        q_wxyz: [1.0, 0.0, 0.0, 0.0],
    };

    fn rotation(&self) -> UnitQuaternion<f64> {
        quaternion::rotation(self.q_wxyz)
    }
    fn translation(&self) -> Vector3<f64> {
        Vector3::from(self.translation_m)
    }
}

/// The frames InLock publishes in and the two transforms that place the estimate on the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FrameConfig {
    /// The fixed world frame of the pose (REP 105 `map`).
    pub map_frame: String,
    /// The robot's base frame whose pose is published (REP 105 `base_link`).
    pub base_frame: String,
    /// The receiver's frame (InLock's body frame), child of the base frame on `/tf_static`.
    pub receiver_frame: String,
    /// The beacon's pose (InLock's world frame: origin at the beacon, z up) in the map.
    pub beacon_in_map: Transform,
    /// The receiver's pose (origin at photodiode A, REP 103 axes) in the base frame.
    pub receiver_in_base: Transform,
}

impl Default for FrameConfig {
    fn default() -> Self {
        FrameConfig {
            map_frame: "map".into(),
            base_frame: "base_link".into(),
            receiver_frame: "inlock_receiver".into(),
            beacon_in_map: Transform::IDENTITY,
            receiver_in_base: Transform::IDENTITY,
        }
    }
}

impl FrameConfig {
    /// The same with every frame name prefixed by `namespace/` (nothing for an empty one), so
    /// that several robots share one network and one TF tree.
    pub fn namespaced(&self, namespace: &str) -> FrameConfig {
        let ns = namespace.trim_matches('/');
        if ns.is_empty() {
            return self.clone();
        }
        let p = |f: &str| format!("{ns}/{f}");
        FrameConfig {
            map_frame: p(&self.map_frame),
            base_frame: p(&self.base_frame),
            receiver_frame: p(&self.receiver_frame),
            ..self.clone()
        }
    }
}

/// The robot's base pose in the map with its covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotPose {
    /// Position of the base frame in the map, m.
    pub position_m: [f64; 3],
    /// Orientation base → map, Hamilton `[w, x, y, z]`.
    pub q_wxyz: [f64; 4],
    /// Covariance of `(x, y, z, roll, pitch, yaw)`, row-major 6×6 (m², m·rad, rad²), rotation
    /// errors as small angles about the map's axes.
    pub covariance: [f64; 36],
}

/// The 6×6 covariance of the receiver's pose in InLock's world frame, `(x, y, z, roll, pitch,
/// yaw)`: the estimate's position block and heading cross terms, its tilt variance on roll and
/// pitch, and [`UNOBSERVED_VAR`] on z when the estimate carries none (paper mode's height is
/// configured, not measured).
pub fn receiver_covariance(e: &EstimateMsg) -> Matrix6<f64> {
    let mut c = Matrix6::zeros();
    for r in 0..3 {
        for k in 0..3 {
            c[(r, k)] = f64::from(e.position_cov_m2[r * 3 + k]);
        }
    }
    if c[(2, 2)].is_nan() || c[(2, 2)] <= 0.0 {
        for k in 0..6 {
            c[(2, k)] = 0.0;
            c[(k, 2)] = 0.0;
        }
        c[(2, 2)] = f64::from(UNOBSERVED_VAR);
    }
    let tilt = f64::from(e.tilt_var_rad2);
    c[(3, 3)] = tilt;
    c[(4, 4)] = tilt;
    c[(5, 5)] = f64::from(e.yaw_var_rad2);
    for (k, v) in e.yaw_xy_cov_m_rad.iter().enumerate() {
        c[(k, 5)] = f64::from(*v);
        c[(5, k)] = f64::from(*v);
    }
    c
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The base frame's pose in the map, `(position, q_wxyz)`, for the receiver at `position_m`
/// with orientation `q_wxyz` (receiver → InLock world) under the frames `f`; also the lever arm
/// from the base to the receiver in world axes and the map's rotation, for the covariance.
fn base_in_map(
    position_m: [f64; 3],
    q_wxyz: [f64; 4],
    f: &FrameConfig,
) -> ([f64; 3], [f64; 4], Vector3<f64>, UnitQuaternion<f64>) {
    let r_world_rx = quaternion::rotation(q_wxyz);
    let mount = &f.receiver_in_base;
    // base → world = (receiver → world) · (receiver → base)⁻¹.
    let r_world_base = r_world_rx * mount.rotation().inverse();
    let lever = r_world_base * mount.translation();
    let p_world_base = Vector3::from(position_m) - lever;
    let r_map_world = f.beacon_in_map.rotation();
    let p = r_map_world * p_world_base + f.beacon_in_map.translation();
    let q = r_map_world * r_world_base;
    (p.into(), quaternion::wxyz(&q), lever, r_map_world)
}

/// The base frame's pose in the map for a receiver pose in InLock's world (ground truth).
pub fn base_pose_in_map(
    position_m: [f64; 3],
    q_wxyz: [f64; 4],
    f: &FrameConfig,
) -> ([f64; 3], [f64; 4]) {
    let (p, q, _, _) = base_in_map(position_m, q_wxyz, f);
    (p, q)
}

/// The robot's base pose in the map for estimate `e` under the frames `f`.
pub fn robot_pose(e: &EstimateMsg, f: &FrameConfig) -> RobotPose {
    let (position_m, q_wxyz, lever, r_map_world) =
        base_in_map(e.position_m.map(f64::from), e.q_wxyz.map(f64::from), f);

    // δp_base = δp_rx + [lever]× δθ, δθ_base = δθ (small rotations about the world axes); the
    // map rotation turns both blocks.
    let mut j = Matrix6::identity();
    j.fixed_view_mut::<3, 3>(0, 3).copy_from(&skew(&lever));
    let rm = r_map_world.to_rotation_matrix().into_inner();
    let mut b = Matrix6::zeros();
    b.fixed_view_mut::<3, 3>(0, 0).copy_from(&rm);
    b.fixed_view_mut::<3, 3>(3, 3).copy_from(&rm);
    let t = b * j;
    let c = t * receiver_covariance(e) * t.transpose();
    let c = (c + c.transpose()) * 0.5;
    let mut covariance = [0.0; 36];
    for r in 0..6 {
        for k in 0..6 {
            covariance[r * 6 + k] = c[(r, k)];
        }
    }
    RobotPose {
        position_m,
        q_wxyz,
        covariance,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn estimate() -> EstimateMsg {
        let yaw = 0.5f32;
        EstimateMsg {
            t_us: 1_000_000,
            position_m: [1.0, 2.0, -2.5],
            velocity_body_m_s: [0.0; 2],
            q_wxyz: [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()],
            position_cov_m2: [4e-4, 1e-4, 0.0, 1e-4, 9e-4, 0.0, 0.0, 0.0, 0.0],
            yaw_var_rad2: 2.5e-3,
            yaw_xy_cov_m_rad: [2e-4, -3e-4],
            tilt_var_rad2: 4e-4,
            health: 1,
        }
    }

    #[test]
    fn identity_frames_keep_the_estimate_and_mark_z_unobserved() {
        let e = estimate();
        let p = robot_pose(&e, &FrameConfig::default());
        assert_eq!(p.position_m, e.position_m.map(f64::from));
        let c = |r: usize, k: usize| p.covariance[r * 6 + k];
        assert_eq!(c(0, 0), f64::from(4e-4f32));
        assert_eq!(c(0, 5), f64::from(2e-4f32));
        assert_eq!(c(5, 1), f64::from(-3e-4f32));
        assert_eq!(c(2, 2), f64::from(UNOBSERVED_VAR));
        assert_eq!(c(3, 3), f64::from(4e-4f32));
        assert_eq!(c(5, 5), f64::from(2.5e-3f32));
    }

    #[test]
    fn the_mount_lever_arm_moves_the_base_and_couples_yaw_into_position() {
        let e = estimate();
        let f = FrameConfig {
            receiver_in_base: Transform {
                translation_m: [0.2, 0.0, 0.0],
                q_wxyz: [1.0, 0.0, 0.0, 0.0],
            },
            beacon_in_map: Transform {
                translation_m: [5.0, 0.0, 3.0],
                q_wxyz: [1.0, 0.0, 0.0, 0.0],
            },
            ..FrameConfig::default()
        };
        let p = robot_pose(&e, &f);
        let yaw = 0.5f64;
        // The base is 0.2 m behind the receiver along the robot's heading.
        let tol = 1e-6; // f32 inputs
        assert!((p.position_m[0] - (5.0 + 1.0 - 0.2 * yaw.cos())).abs() < tol);
        assert!((p.position_m[1] - (2.0 - 0.2 * yaw.sin())).abs() < tol);
        assert!((p.position_m[2] - 0.5).abs() < tol);
        // x variance gains lever² sin² yaw var and the cross term: var(x - 0.2 cos ψ...) where
        // δx_base = δx + 0.2 sin ψ δψ.
        let s = 0.2 * yaw.sin();
        let want = 4e-4f32 as f64 + 2.0 * s * 2e-4f32 as f64 + s * s * 2.5e-3f32 as f64;
        assert!(
            (p.covariance[0] - want).abs() < 1e-9,
            "{} {want}",
            p.covariance[0]
        );
        for r in 0..6 {
            for k in 0..6 {
                assert_eq!(p.covariance[r * 6 + k], p.covariance[k * 6 + r]);
            }
        }
    }

    #[test]
    fn namespaces_prefix_every_frame() {
        let f = FrameConfig::default().namespaced("/robot3/");
        assert_eq!(f.map_frame, "robot3/map");
        assert_eq!(f.base_frame, "robot3/base_link");
        assert_eq!(
            FrameConfig::default().namespaced(""),
            FrameConfig::default()
        );
    }
}
