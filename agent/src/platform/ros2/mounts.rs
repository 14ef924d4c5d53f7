//! Where a ROS 2 robot's `/tf_static` puts its laser, checked against the body's description:
//! the mount the tracker uses comes from `robot.toml`, and a `robot.toml` that disagrees with
//! the robot's own URDF (a laser 10 cm off, or turned) would bend every map, so the operators
//! are told.

use crate::geom::Pose3;
use crate::robot::LaserPlacement;
use crate::sense::ros2::msgs::TfMessage;
use glam::{DQuat, DVec3};
use std::collections::HashMap;

/// The frames a body's tree is rooted at, as REP 105 names them, in the order they are tried.
pub const BASE_FRAMES: [&str; 2] = ["base_link", "base_footprint"];

/// A mount this far (m) or turned this much (rad) from the description's is told.
pub const MOUNT_TOLERANCE: (f64, f64) = (0.02, 0.02);

/// Longest chain of frames followed (a loop in a broken tree ends there).
const MAX_HOPS: usize = 32;

/// The static transforms heard: each child frame in its parent.
#[derive(Clone, Debug, Default)]
pub struct StaticTree {
    parents: HashMap<String, (String, Pose3)>,
}

impl StaticTree {
    /// Adds a batch of transforms (a later one for the same child replaces it).
    pub fn add(&mut self, message: &TfMessage) {
        for t in &message.transforms {
            let [x, y, z, w] = t.rotation;
            let rotation = DQuat::from_xyzw(x, y, z, w);
            let usable = rotation.is_finite()
                && rotation.length() > 0.5
                && t.translation.iter().all(|v| v.is_finite());
            if !usable {
                continue;
            }
            let pose = Pose3 {
                translation: DVec3::from_array(t.translation),
                rotation: rotation.normalize(),
            };
            let child = t.child_frame_id.trim_start_matches('/').to_string();
            let parent = t.header.frame_id.trim_start_matches('/').to_string();
            self.parents.insert(child, (parent, pose));
        }
    }

    /// Frame `child` in frame `base`, composed up the tree; None where no chain joins them.
    pub fn in_frame(&self, base: &str, child: &str) -> Option<Pose3> {
        let mut pose = Pose3::IDENTITY;
        let mut frame = child.trim_start_matches('/');
        for _ in 0..MAX_HOPS {
            if frame == base {
                return Some(pose);
            }
            let (parent, in_parent) = self.parents.get(frame)?;
            pose = in_parent.compose(&pose);
            frame = parent;
        }
        None
    }

    /// The laser's frame in whichever of [`BASE_FRAMES`] the tree joins it to.
    pub fn in_base(&self, laser_frame: &str) -> Option<(&'static str, Pose3)> {
        BASE_FRAMES
            .iter()
            .find_map(|base| self.in_frame(base, laser_frame).map(|p| (*base, p)))
    }
}

/// What is wrong with the description's laser `placement`, as the tree puts the laser at
/// `found` in `base`: None where they agree within [`MOUNT_TOLERANCE`] (the height is not
/// compared: `base_footprint` is on the floor, `base_link` need not be).
pub fn disagreement(placement: &LaserPlacement, base: &str, found: &Pose3) -> Option<String> {
    let (roll, pitch, yaw) = found.roll_pitch_yaw();
    let t = found.translation;
    let off = (t.x - placement.x).hypot(t.y - placement.y);
    let turned = crate::geom::normalize_angle(yaw - placement.yaw).abs();
    let (far, much) = MOUNT_TOLERANCE;
    if roll.abs() > much || pitch.abs() > much {
        return Some(format!(
            "/tf_static has the laser tilted (roll {roll:.2}, pitch {pitch:.2} rad) in {base}: \
             a planar laser must lie level, face up"
        ));
    }
    (off > far || turned > much).then(|| {
        format!(
            "/tf_static puts the laser at x {:.3}, y {:.3} m, yaw {yaw:.3} rad in {base}; the \
             robot's description at x {:.3}, y {:.3} m, yaw {:.3} rad: the description is used, \
             so give robot.toml the robot's mount",
            t.x, t.y, placement.x, placement.y, placement.yaw
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sense::ros2::msgs::{Header, TransformStamped};

    fn link(parent: &str, child: &str, xyz: [f64; 3], yaw: f64) -> TransformStamped {
        let q = DQuat::from_rotation_z(yaw);
        TransformStamped {
            header: Header {
                frame_id: parent.into(),
                ..Header::default()
            },
            child_frame_id: child.into(),
            translation: xyz,
            rotation: [q.x, q.y, q.z, q.w],
        }
    }

    #[test]
    fn the_laser_is_found_up_the_tree_and_a_description_that_disagrees_is_told() {
        let mut tree = StaticTree::default();
        // base_footprint → base_link (up 0.1) → mast (ahead 0.1, turned a quarter) → laser
        // (0.05 along the mast's x, which is base_link's y).
        tree.add(&TfMessage {
            transforms: vec![
                link("base_footprint", "base_link", [0.0, 0.0, 0.1], 0.0),
                link(
                    "base_link",
                    "mast",
                    [0.1, 0.0, 0.2],
                    std::f64::consts::FRAC_PI_2,
                ),
                link(
                    "/mast",
                    "laser",
                    [0.05, 0.0, 0.0],
                    -std::f64::consts::FRAC_PI_2,
                ),
            ],
        });
        let (base, laser) = tree.in_base("laser").unwrap();
        assert_eq!(base, "base_link");
        assert!((laser.translation - DVec3::new(0.1, 0.05, 0.2)).length() < 1e-9);
        assert!(laser.roll_pitch_yaw().2.abs() < 1e-9);
        let right = LaserPlacement {
            x: 0.1,
            y: 0.05,
            z: 0.3,
            yaw: 0.0,
        };
        assert_eq!(disagreement(&right, base, &laser), None);
        let wrong = LaserPlacement { x: 0.0, ..right };
        let told = disagreement(&wrong, base, &laser).unwrap();
        assert!(
            told.contains("x 0.100") && told.contains("robot.toml"),
            "{told}"
        );
        assert!(tree.in_base("camera").is_none());
        // Upside down: said, whatever the position.
        let flipped = Pose3::from_xyz_rpy(0.1, 0.05, 0.2, std::f64::consts::PI, 0.0, 0.0);
        assert!(
            disagreement(&right, base, &flipped)
                .unwrap()
                .contains("tilted")
        );
    }
}
