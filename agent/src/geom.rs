//! Planar and spatial poses (SI units, REP-103: x forward, y left, z up, angles counter-clockwise).

use glam::{DMat3, DQuat, DVec2, DVec3};

/// `x.floor() as i32`, without the call to libm's `floor` that it compiles to on processors
/// without SSE4.1 (the scan matchers take a cell of every point many times a scan); the same
/// for every input, saturating alike (NaN gives 0).
#[inline]
pub fn floor_i32(x: f64) -> i32 {
    let truncated = x as i32;
    if f64::from(truncated) > x {
        truncated.saturating_sub(1)
    } else {
        truncated
    }
}

/// Wraps an angle to (−π, π].
pub fn normalize_angle(angle: f64) -> f64 {
    let wrapped = angle.rem_euclid(std::f64::consts::TAU);
    if wrapped > std::f64::consts::PI {
        wrapped - std::f64::consts::TAU
    } else {
        wrapped
    }
}

/// Eigenvalues (smaller, larger) of the symmetric 2×2 matrix [[a, b], [b, d]].
pub fn symmetric_eigenvalues(a: f64, b: f64, d: f64) -> (f64, f64) {
    let mean = 0.5 * (a + d);
    let spread = (0.25 * (a - d) * (a - d) + b * b).sqrt();
    (mean - spread, mean + spread)
}

/// A pose in the plane: position in metres, heading in radians.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pose2 {
    /// Forward position (m).
    pub x: f64,
    /// Left position (m).
    pub y: f64,
    /// Heading, counter-clockwise from +x (rad).
    pub theta: f64,
}

impl Pose2 {
    /// A pose from its parts.
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }

    /// `self ∘ other`: `other` expressed in this pose's frame, brought to the parent frame.
    pub fn compose(&self, other: &Pose2) -> Pose2 {
        let (s, c) = self.theta.sin_cos();
        Pose2 {
            x: self.x + c * other.x - s * other.y,
            y: self.y + s * other.x + c * other.y,
            theta: normalize_angle(self.theta + other.theta),
        }
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Pose2 {
        let (s, c) = self.theta.sin_cos();
        Pose2 {
            x: -c * self.x - s * self.y,
            y: s * self.x - c * self.y,
            theta: normalize_angle(-self.theta),
        }
    }

    /// A point given in this pose's frame, in the parent frame.
    pub fn transform_point(&self, p: DVec2) -> DVec2 {
        let (s, c) = self.theta.sin_cos();
        DVec2::new(self.x + c * p.x - s * p.y, self.y + s * p.x + c * p.y)
    }

    /// The position as a vector.
    pub fn position(&self) -> DVec2 {
        DVec2::new(self.x, self.y)
    }

    /// The pose a fraction `w` of the way from this one to `other` (position in a straight
    /// line, heading the shorter way round).
    pub fn blend(&self, other: &Pose2, w: f64) -> Pose2 {
        Pose2 {
            x: self.x + w * (other.x - self.x),
            y: self.y + w * (other.y - self.y),
            theta: normalize_angle(self.theta + w * normalize_angle(other.theta - self.theta)),
        }
    }
}

impl From<Pose2> for proto::geometry::Pose2 {
    fn from(p: Pose2) -> Self {
        Self {
            x: p.x,
            y: p.y,
            theta: p.theta,
        }
    }
}

impl From<Pose3> for proto::geometry::Pose3 {
    fn from(p: Pose3) -> Self {
        let q = p.rotation;
        Self {
            translation: p.translation.to_array(),
            rotation: [q.x, q.y, q.z, q.w],
        }
    }
}

impl From<proto::geometry::Pose3> for Pose3 {
    /// A quaternion from elsewhere that is not a unit one is normalised; one that is (within
    /// rounding) is kept bit for bit, so that a pose written and read back is the same pose.
    fn from(p: proto::geometry::Pose3) -> Self {
        let [x, y, z, w] = p.rotation;
        let q = DQuat::from_xyzw(x, y, z, w);
        Self {
            translation: DVec3::from_array(p.translation),
            rotation: if (q.length_squared() - 1.0).abs() < 1e-12 {
                q
            } else {
                q.normalize()
            },
        }
    }
}

/// A rigid transform in space: rotation then translation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose3 {
    /// Translation (m).
    pub translation: DVec3,
    /// Rotation (unit quaternion).
    pub rotation: DQuat,
}

impl Default for Pose3 {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Pose3 {
    /// No motion.
    pub const IDENTITY: Pose3 = Pose3 {
        translation: DVec3::ZERO,
        rotation: DQuat::IDENTITY,
    };

    /// From a position and roll, pitch, yaw (rotation R = Rz(yaw)·Ry(pitch)·Rx(roll)).
    pub fn from_xyz_rpy(x: f64, y: f64, z: f64, roll: f64, pitch: f64, yaw: f64) -> Self {
        Self {
            translation: DVec3::new(x, y, z),
            rotation: DQuat::from_euler(glam::EulerRot::ZYX, yaw, pitch, roll),
        }
    }

    /// From a translation and a rotation matrix.
    pub fn from_parts(translation: DVec3, rotation: DMat3) -> Self {
        Self {
            translation,
            rotation: DQuat::from_mat3(&rotation).normalize(),
        }
    }

    /// Roll, pitch, yaw of the rotation (inverse of [`Pose3::from_xyz_rpy`]).
    pub fn roll_pitch_yaw(&self) -> (f64, f64, f64) {
        let (yaw, pitch, roll) = self.rotation.to_euler(glam::EulerRot::ZYX);
        (roll, pitch, yaw)
    }

    /// `self ∘ other`.
    pub fn compose(&self, other: &Pose3) -> Pose3 {
        Pose3 {
            translation: self.translation + self.rotation * other.translation,
            rotation: (self.rotation * other.rotation).normalize(),
        }
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Pose3 {
        let rotation = self.rotation.inverse();
        Pose3 {
            translation: -(rotation * self.translation),
            rotation,
        }
    }

    /// A point given in this frame, in the parent frame.
    pub fn transform_point(&self, p: DVec3) -> DVec3 {
        self.translation + self.rotation * p
    }

    /// A direction given in this frame, in the parent frame.
    pub fn transform_vector(&self, v: DVec3) -> DVec3 {
        self.rotation * v
    }

    /// The planar part: x, y and yaw.
    pub fn to_pose2(&self) -> Pose2 {
        let (_, _, yaw) = self.roll_pitch_yaw();
        Pose2::new(self.translation.x, self.translation.y, yaw)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floor_i32_is_floor_as_i32_everywhere() {
        let mut rng = crate::rng::Rng::new(9, "floor");
        let edges = [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            2.999_999_999_999,
            -2.999_999_999_999,
            1e-300,
            -1e-300,
            2147483647.5,
            2147483648.0,
            -2147483648.0,
            -2147483649.5,
            1e300,
            -1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ];
        let random = (0..10_000).map(|_| rng.normal(1000.0));
        for x in edges.into_iter().chain(random) {
            assert_eq!(floor_i32(x), x.floor() as i32, "{x}");
        }
    }

    #[test]
    fn a_blend_goes_the_shorter_way_round() {
        let a = Pose2::new(0.0, 0.0, 3.0);
        let b = Pose2::new(2.0, -2.0, -3.0);
        let half = a.blend(&b, 0.5);
        assert!((half.x - 1.0).abs() < 1e-12 && (half.y + 1.0).abs() < 1e-12);
        // Through π, not through 0.
        assert!(
            (half.theta.abs() - std::f64::consts::PI).abs() < 1e-9,
            "{half:?}"
        );
        assert_eq!(a.blend(&b, 0.0), a);
    }

    #[test]
    fn a_pose_sent_and_read_back_is_the_same_pose_bit_for_bit() {
        let arm = Pose3::from_xyz_rpy(0.1, -0.2, 0.6, 0.3, -1.1, 2.0);
        let p = Pose3::from_xyz_rpy(1.3, 0.0, 0.0, 0.0, 0.0, 1.64).compose(&arm);
        let wire: proto::geometry::Pose3 = p.into();
        let back: Pose3 = wire.into();
        assert_eq!(back, p);
        // A quaternion that is not a unit one is made one.
        let odd: Pose3 = proto::geometry::Pose3 {
            translation: [0.0; 3],
            rotation: [0.0, 0.0, 0.0, 2.0],
        }
        .into();
        assert_eq!(odd.rotation, DQuat::IDENTITY);
    }

    #[test]
    fn pose2_compose_with_inverse_is_identity() {
        let a = Pose2::new(1.0, -2.0, 2.5);
        let b = Pose2::new(0.3, 0.7, -1.0);
        let c = a.compose(&b).compose(&b.inverse());
        assert!((c.x - a.x).abs() < 1e-12 && (c.y - a.y).abs() < 1e-12);
        assert!(normalize_angle(c.theta - a.theta).abs() < 1e-12);
        let p = a.transform_point(DVec2::new(1.0, 0.0));
        assert!((p - DVec2::new(1.0 + 2.5f64.cos(), -2.0 + 2.5f64.sin())).length() < 1e-12);
    }

    #[test]
    fn pose3_rpy_round_trips_and_follows_rep103() {
        let pose = Pose3::from_xyz_rpy(1.0, 2.0, 3.0, 0.1, -0.2, 0.3);
        let (r, p, y) = pose.roll_pitch_yaw();
        assert!((r - 0.1).abs() < 1e-12 && (p + 0.2).abs() < 1e-12 && (y - 0.3).abs() < 1e-12);
        // Positive pitch turns the nose (+x) down (−z).
        let nose = Pose3::from_xyz_rpy(0.0, 0.0, 0.0, 0.0, 0.3, 0.0).transform_vector(DVec3::X);
        assert!(nose.z < 0.0);
        let back = pose.compose(&pose.inverse());
        assert!(back.translation.length() < 1e-12);
    }

    #[test]
    fn angles_wrap() {
        assert!((normalize_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-9);
        assert!((normalize_angle(-0.5) + 0.5).abs() < 1e-12);
    }
}
