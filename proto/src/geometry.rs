//! Poses as they travel: plain numbers, no dependency on a maths crate.

use serde::{Deserialize, Serialize};

/// A planar pose in the map frame: position (m) and heading (rad, counter-clockwise from x).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose2 {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading (rad).
    pub theta: f64,
}

/// A pose in 3D: translation (m) and unit quaternion `[x, y, z, w]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose3 {
    /// Translation (m).
    pub translation: [f64; 3],
    /// Rotation as a unit quaternion, `[x, y, z, w]`.
    pub rotation: [f64; 4],
}

impl Default for Pose3 {
    fn default() -> Self {
        Self {
            translation: [0.0; 3],
            rotation: [0.0, 0.0, 0.0, 1.0],
        }
    }
}

/// A point in the map frame (m).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Point3 {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// z (m).
    pub z: f64,
}
