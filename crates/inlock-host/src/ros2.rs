//! ROS 2 `geometry_msgs/msg/PoseWithCovarianceStamped` in CDR, written by hand.
//!
//! Encoding: the 4-byte encapsulation header `00 01 00 00` (CDR, little-endian) followed by the
//! fields in declaration order, each aligned to its own size relative to the end of that header
//! (XCDR1 as used by ROS 2's Fast DDS and Cyclone DDS). Strings are a `u32` length that counts
//! the terminating NUL, the bytes, and the NUL; fixed arrays have no length.

use inlock_wire::EstimateMsg;

/// Schema name (MCAP `ros2msg` convention: `package/msg/Type`).
pub const POSE_SCHEMA_NAME: &str = "geometry_msgs/msg/PoseWithCovarianceStamped";
/// REP 103/105 fixed world frame the estimates are expressed in.
pub const WORLD_FRAME_ID: &str = "map";

/// Separator line between a `ros2msg` definition and each of its dependencies.
macro_rules! dependency {
    ($name:literal, $text:literal) => {
        concat!("================================================================================\nMSG: ", $name, "\n", $text)
    };
}

/// The dependencies both pose messages share: the header (with its time) and the pose.
macro_rules! header_dependencies {
    () => {
        concat!(
            dependency!(
                "std_msgs/Header",
                "builtin_interfaces/Time stamp\nstring frame_id\n"
            ),
            dependency!("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n"),
        )
    };
}
macro_rules! pose_dependencies {
    () => {
        concat!(
            dependency!(
                "geometry_msgs/Pose",
                "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"
            ),
            dependency!("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n"),
            dependency!(
                "geometry_msgs/Quaternion",
                "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"
            ),
        )
    };
}

/// The `ros2msg` schema text: the message definition, then each dependency after a separator
/// line and `MSG: package/Type`, the form `ros2 bag` and Foxglove write.
pub const POSE_SCHEMA: &str = concat!(
    "std_msgs/Header header\ngeometry_msgs/PoseWithCovariance pose\n",
    header_dependencies!(),
    dependency!(
        "geometry_msgs/PoseWithCovariance",
        "geometry_msgs/Pose pose\nfloat64[36] covariance\n"
    ),
    pose_dependencies!(),
);

/// Schema name of the ground-truth pose.
pub const POSE_STAMPED_SCHEMA_NAME: &str = "geometry_msgs/msg/PoseStamped";

/// The `ros2msg` schema text of `geometry_msgs/msg/PoseStamped`.
pub const POSE_STAMPED_SCHEMA: &str = concat!(
    "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
    header_dependencies!(),
    pose_dependencies!(),
);

/// Little-endian CDR writer with alignment relative to the encapsulation header's end.
#[derive(Debug, Default)]
struct Cdr {
    buf: Vec<u8>,
}

impl Cdr {
    fn new() -> Self {
        let mut buf = Vec::with_capacity(368);
        buf.extend_from_slice(&[0x00, 0x01, 0x00, 0x00]);
        Cdr { buf }
    }
    fn align(&mut self, n: usize) {
        while !(self.buf.len() - 4).is_multiple_of(n) {
            self.buf.push(0);
        }
    }
    fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
}

impl Cdr {
    fn header(&mut self, t_us: u64) {
        self.i32((t_us / 1_000_000) as i32);
        self.u32(((t_us % 1_000_000) * 1000) as u32);
        self.string(WORLD_FRAME_ID);
    }
    /// `geometry_msgs/Pose`: the position, then the quaternion in ROS's order (x, y, z, w) from
    /// our `[w, x, y, z]`.
    fn pose(&mut self, position_m: [f64; 3], q_wxyz: [f64; 4]) {
        for p in position_m {
            self.f64(p);
        }
        let [qw, qx, qy, qz] = q_wxyz;
        for q in [qx, qy, qz, qw] {
            self.f64(q);
        }
    }
}

/// CDR bytes of a `PoseStamped` (frame `map`) at device time `t_us` for a body → world pose
/// with `q_wxyz` in our order (written as ROS's x, y, z, w).
pub fn pose_stamped(t_us: u64, position_m: [f64; 3], q_wxyz: [f64; 4]) -> Vec<u8> {
    let mut w = Cdr::new();
    w.header(t_us);
    w.pose(position_m, q_wxyz);
    w.buf
}

/// The 6×6 row-major covariance of `(x, y, z, rot x, rot y, rot z)`: position from the
/// estimate's 3×3, heading variance on rot z; roll and pitch variances are 0 because the
/// estimator carries no covariance for them (they come from the complementary filter).
pub fn pose_covariance(e: &EstimateMsg) -> [f64; 36] {
    let mut c = [0.0f64; 36];
    for r in 0..3 {
        for k in 0..3 {
            c[r * 6 + k] = f64::from(e.position_cov_m2[r * 3 + k]);
        }
    }
    c[5 * 6 + 5] = f64::from(e.yaw_var_rad2);
    c
}

/// CDR bytes of a `PoseWithCovarianceStamped` for `e`, stamped with the device time `e.t_us`.
pub fn pose_with_covariance_stamped(e: &EstimateMsg) -> Vec<u8> {
    let mut w = Cdr::new();
    w.header(e.t_us);
    w.pose(e.position_m.map(f64::from), e.q_wxyz.map(f64::from));
    for v in pose_covariance(e) {
        w.f64(v);
    }
    w.buf
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_is_as_specified() {
        let e = EstimateMsg {
            t_us: 3_250_000,
            position_m: [1.0, 2.0, 0.5],
            velocity_body_m_s: [0.0; 2],
            q_wxyz: [0.5, 0.25, 0.125, 0.0625],
            position_cov_m2: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0],
            yaw_var_rad2: 0.75,
            health: 0,
        };
        let b = pose_with_covariance_stamped(&e);
        // header 4 + sec 4 + nanosec 4 + len 4 + "map\0" 4 = 20, then 8-aligned f64s:
        // 7 pose values + 36 covariance values.
        assert_eq!(b.len(), 20 + 43 * 8);
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        assert_eq!(i32::from_le_bytes(b[4..8].try_into().unwrap()), 3);
        assert_eq!(
            u32::from_le_bytes(b[8..12].try_into().unwrap()),
            250_000_000
        );
        assert_eq!(u32::from_le_bytes(b[12..16].try_into().unwrap()), 4);
        assert_eq!(&b[16..20], b"map\0");
        let f = |i: usize| f64::from_le_bytes(b[20 + 8 * i..28 + 8 * i].try_into().unwrap());
        assert_eq!([f(0), f(1), f(2)], [1.0, 2.0, 0.5]);
        assert_eq!([f(3), f(4), f(5), f(6)], [0.25, 0.125, 0.0625, 0.5]);
        assert_eq!(f(7), 1.0); // cov[0][0]
        assert_eq!(f(7 + 6 + 2), 6.0); // cov[1][2] = position_cov[1*3+2]
        assert_eq!(f(7 + 35), 0.75); // yaw variance
        assert_eq!(f(7 + 21), 0.0); // roll variance
    }

    #[test]
    fn pose_stamped_layout() {
        let b = pose_stamped(1_500_000, [1.0, 2.0, 3.0], [0.5, 0.1, 0.2, 0.3]);
        assert_eq!(b.len(), 20 + 7 * 8);
        assert_eq!(&b[16..20], b"map\0");
        let f = |i: usize| f64::from_le_bytes(b[20 + 8 * i..28 + 8 * i].try_into().unwrap());
        assert_eq!(
            [f(0), f(1), f(2), f(3), f(4), f(5), f(6)],
            [1.0, 2.0, 3.0, 0.1, 0.2, 0.3, 0.5]
        );
    }
}
