//! The arm that carries the cameras, as the software sees it: where it sits on the body, its
//! Denavit–Hartenberg links and where the camera sits on the last one, so that a frame's joint
//! readings place the camera on the robot.

use crate::geom::Pose3;
use glam::{DMat3, DQuat, DVec3};
use serde::{Deserialize, Serialize};

/// One Denavit–Hartenberg link: A = Rz(θ)·Tz(d)·Tx(a)·Rx(α).
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DhLink {
    /// Offset along the previous z (m).
    pub d: f64,
    /// Length along the new x (m).
    pub a: f64,
    /// Twist about the new x (rad).
    pub alpha: f64,
}

impl DhLink {
    /// The link transform for joint angle `theta`.
    pub fn transform(&self, theta: f64) -> Pose3 {
        let (st, ct) = theta.sin_cos();
        let (sa, ca) = self.alpha.sin_cos();
        let rotation = DMat3::from_cols(
            DVec3::new(ct, st, 0.0),
            DVec3::new(-st * ca, ct * ca, sa),
            DVec3::new(st * sa, -ct * sa, ca),
        );
        Pose3::from_parts(DVec3::new(self.a * ct, self.a * st, self.d), rotation)
    }
}

/// The arm's geometry (`[arm]` of a robot description).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ArmGeometry {
    /// Position of the arm's base in `base_link` (m).
    pub base: [f64; 3],
    /// The four links, base to wrist.
    pub links: [DhLink; 4],
    /// Offset of the camera's optical centre along the last link's x, y, z (m).
    pub camera_offset: [f64; 3],
    /// Joint angles the arm rests at (rad), base to wrist.
    pub rest: [f64; 4],
}

impl ArmGeometry {
    /// Pose of the camera's optical frame (z forward, x right, y down) in `base_link` for the
    /// joint angles `joints`.
    pub fn camera_in_base(&self, joints: [f64; 4]) -> Pose3 {
        let mut pose = Pose3 {
            translation: DVec3::from_array(self.base),
            rotation: DQuat::IDENTITY,
        };
        for (link, q) in self.links.iter().zip(joints) {
            pose = pose.compose(&link.transform(q));
        }
        // The last link's x looks forward; optical x = link z, optical y = −link y.
        let optical = Pose3::from_parts(
            DVec3::from_array(self.camera_offset),
            DMat3::from_cols(DVec3::Z, DVec3::NEG_Y, DVec3::X),
        );
        pose.compose(&optical)
    }
}
