//! The keyframes the robot has taken, as sent: packed once, kept for stations that join later,
//! and re-placed when SLAM corrects the trajectory (stations get new poses, never new pixels).

use crate::control::arbiter::StationId;
use crate::geom::{Pose2, Pose3};
use crate::sense::RgbdFrame;
use proto::geometry;
use proto::keyframe::{Intrinsics, Keyframe, KeyframeError, KeyframeHeader};
use proto::messages::{AgentMessage, KeyframePoses, PlaneSet};
use std::collections::{BTreeMap, BTreeSet, HashMap};

/// A keyframe's robot pose must move this far (m) before stations are sent its new pose.
const MOVED_DISTANCE: f64 = 0.01;
/// Or turn this far (rad).
const MOVED_ANGLE: f64 = 0.2 * std::f64::consts::PI / 180.0;

struct Stored {
    keyframe: Keyframe,
    camera_in_base: Pose3,
    /// The robot pose its header's camera pose was made from.
    robot: Pose2,
}

/// The keyframes taken and which station holds which.
#[derive(Default)]
pub struct KeyframeStore {
    frames: BTreeMap<u64, Stored>,
    held: HashMap<StationId, BTreeSet<u64>>,
}

impl KeyframeStore {
    /// Bytes of packed images held (depth PNG and colour JPEG, every keyframe kept for the
    /// stations that have yet to get it): a long mission's figure.
    pub fn image_bytes(&self) -> usize {
        self.frames
            .values()
            .map(|s| s.keyframe.depth_png.len() + s.keyframe.colour_jpeg.len())
            .sum()
    }
}

/// The camera's pose in the map, on the wire: the robot's pose (on the floor) ∘ the arm.
pub fn camera_pose(robot: Pose2, camera_in_base: Pose3) -> geometry::Pose3 {
    let base = Pose3::from_xyz_rpy(robot.x, robot.y, 0.0, 0.0, 0.0, robot.theta);
    base.compose(&camera_in_base).into()
}

/// Packs an RGB-D frame as keyframe `id`: depth in millimetres (16-bit PNG), colour as JPEG,
/// placed by the robot's pose and the arm's kinematics.
pub fn pack(
    id: u64,
    frame: &RgbdFrame,
    robot: Pose2,
    camera_in_base: Pose3,
) -> Result<Keyframe, KeyframeError> {
    let depth: Vec<u16> = frame
        .depth
        .iter()
        .map(|&d| {
            if d.is_finite() && d > 0.0 {
                (f64::from(d) * 1000.0).round().clamp(1.0, 65535.0) as u16
            } else {
                0
            }
        })
        .collect();
    let rgb: Vec<u8> = frame.rgb.iter().flatten().copied().collect();
    let i = &frame.intrinsics;
    Keyframe::pack(
        KeyframeHeader {
            id,
            stamp: frame.time,
            camera_pose: camera_pose(robot, camera_in_base),
            intrinsics: Intrinsics {
                fx: i.fx,
                fy: i.fy,
                cx: i.cx,
                cy: i.cy,
                width: i.width,
                height: i.height,
            },
            depth_scale: 0.001,
        },
        &depth,
        &rgb,
        90,
    )
}

impl KeyframeStore {
    /// Keeps a keyframe taken with the robot at `robot` and the camera at `camera_in_base`.
    pub fn add(&mut self, keyframe: Keyframe, camera_in_base: Pose3, robot: Pose2) {
        self.frames.insert(
            keyframe.header.id,
            Stored {
                keyframe,
                camera_in_base,
                robot,
            },
        );
    }

    /// Keyframes kept.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether none is kept.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Takes the filter's robot poses for the keyframes; the new camera poses of those that
    /// moved noticeably, for every station.
    pub fn replace(&mut self, placed: &[(u64, Pose2)]) -> Option<AgentMessage> {
        let mut poses = Vec::new();
        for &(id, robot) in placed {
            let Some(s) = self.frames.get_mut(&id) else {
                continue;
            };
            let moved = s.robot.position().distance(robot.position()) > MOVED_DISTANCE
                || crate::geom::normalize_angle(s.robot.theta - robot.theta).abs() > MOVED_ANGLE;
            if moved {
                s.robot = robot;
                s.keyframe.header.camera_pose = camera_pose(robot, s.camera_in_base);
                poses.push((id, s.keyframe.header.camera_pose));
            }
        }
        (!poses.is_empty()).then_some(AgentMessage::KeyframePoses(KeyframePoses { poses }))
    }

    /// Takes ICP's refinement of keyframe `id`: the camera's pose on the robot that puts the
    /// keyframe where it fits the map and the keyframes before it. The keyframe's new camera
    /// pose for every station, if it moved noticeably.
    pub fn refine(&mut self, id: u64, camera_in_base: Pose3) -> Option<AgentMessage> {
        let s = self.frames.get_mut(&id)?;
        let before = s.keyframe.header.camera_pose;
        s.camera_in_base = camera_in_base;
        let after = camera_pose(s.robot, camera_in_base);
        s.keyframe.header.camera_pose = after;
        let (a, b): (Pose3, Pose3) = (before.into(), after.into());
        let moved = a.translation.distance(b.translation) > MOVED_DISTANCE / 10.0
            || a.rotation.angle_between(b.rotation) > MOVED_ANGLE / 10.0;
        moved.then(|| {
            AgentMessage::KeyframePoses(KeyframePoses {
                poses: vec![(id, after)],
            })
        })
    }

    /// A station joined holding keyframes `held`; returns the current poses of those it holds
    /// (they may have moved while it was away).
    pub fn joined(&mut self, station: StationId, held: &[u64]) -> Option<AgentMessage> {
        let held: BTreeSet<u64> = held
            .iter()
            .copied()
            .filter(|id| self.frames.contains_key(id))
            .collect();
        let poses: Vec<_> = held
            .iter()
            .map(|id| (*id, self.frames[id].keyframe.header.camera_pose))
            .collect();
        self.held.insert(station, held);
        (!poses.is_empty()).then_some(AgentMessage::KeyframePoses(KeyframePoses { poses }))
    }

    /// A station left.
    pub fn left(&mut self, station: StationId) {
        self.held.remove(&station);
    }

    /// The keyframes `station` lacks, oldest first.
    pub fn due(&self, station: StationId) -> Vec<&Keyframe> {
        let Some(held) = self.held.get(&station) else {
            return Vec::new();
        };
        self.frames
            .iter()
            .filter(|(id, _)| !held.contains(id))
            .map(|(_, s)| &s.keyframe)
            .collect()
    }

    /// Keyframe `id` is on its way to `station`.
    pub fn sent(&mut self, station: StationId, id: u64) {
        if let Some(held) = self.held.get_mut(&station) {
            held.insert(id);
        }
    }
}

/// The plane sets of the keyframes, as sent: each station is due the sets it has not had in
/// their latest form (a set is sent again when SLAM moves its keyframe).
#[derive(Default)]
pub struct PlaneStore {
    sets: BTreeMap<u64, (u64, PlaneSet)>,
    revision: u64,
    sent: HashMap<StationId, HashMap<u64, u64>>,
}

impl PlaneStore {
    /// Keeps the latest planes of a keyframe.
    pub fn put(&mut self, set: PlaneSet) {
        self.revision += 1;
        self.sets.insert(set.keyframe, (self.revision, set));
    }

    /// Sets kept.
    pub fn len(&self) -> usize {
        self.sets.len()
    }

    /// Whether none is.
    pub fn is_empty(&self) -> bool {
        self.sets.is_empty()
    }

    /// A station joined (or resynced): it is due every set.
    pub fn joined(&mut self, station: StationId) {
        self.sent.insert(station, HashMap::new());
    }

    /// A station left.
    pub fn left(&mut self, station: StationId) {
        self.sent.remove(&station);
    }

    /// The sets `station` lacks in their latest form, with their revisions, oldest keyframe
    /// first.
    pub fn due(&self, station: StationId) -> Vec<(u64, &PlaneSet)> {
        let Some(sent) = self.sent.get(&station) else {
            return Vec::new();
        };
        self.sets
            .values()
            .filter(|(revision, set)| sent.get(&set.keyframe) != Some(revision))
            .map(|(revision, set)| (*revision, set))
            .collect()
    }

    /// The set of `keyframe` at `revision` is on its way to `station`.
    pub fn sent(&mut self, station: StationId, keyframe: u64, revision: u64) {
        if let Some(sent) = self.sent.get_mut(&station) {
            sent.insert(keyframe, revision);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sense::{ArmState, CameraIntrinsics};

    fn frame() -> RgbdFrame {
        let intrinsics = CameraIntrinsics::kinect(32, 24);
        RgbdFrame {
            time: 1.0,
            intrinsics,
            depth: vec![1.5; intrinsics.pixel_count()],
            rgb: vec![[90, 120, 30]; intrinsics.pixel_count()],
            arm: ArmState {
                time: 1.0,
                joints: [0.0; 4],
            },
        }
    }

    #[test]
    fn a_station_gets_the_keyframes_it_lacks_and_the_new_poses_of_those_it_holds() {
        let arm = Pose3::from_xyz_rpy(0.1, 0.0, 0.5, 0.0, 0.0, 0.0);
        let mut store = KeyframeStore::default();
        for id in 1..=3 {
            let k = pack(id, &frame(), Pose2::new(id as f64, 0.0, 0.0), arm).unwrap();
            store.add(k, arm, Pose2::new(id as f64, 0.0, 0.0));
        }
        assert!(store.joined(5, &[]).is_none());
        assert_eq!(store.due(5).len(), 3);
        store.sent(5, 1);
        store.sent(5, 2);
        assert_eq!(store.due(5)[0].header.id, 3);
        // A correction below the threshold is not sent; one above is, and changes the header.
        assert!(store.replace(&[(1, Pose2::new(1.005, 0.0, 0.0))]).is_none());
        let Some(AgentMessage::KeyframePoses(p)) =
            store.replace(&[(1, Pose2::new(1.2, 0.3, 0.1)), (9, Pose2::default())])
        else {
            panic!("a correction of 0.36 m is sent");
        };
        assert_eq!(p.poses.len(), 1);
        assert_eq!(p.poses[0].0, 1);
        let expected = camera_pose(Pose2::new(1.2, 0.3, 0.1), arm);
        assert_eq!(p.poses[0].1, expected);
        // A station coming back with 1 and an unknown id is sent 1's pose, then 2 and 3.
        let Some(AgentMessage::KeyframePoses(back)) = store.joined(6, &[1, 42]) else {
            panic!("the held keyframe's pose is sent");
        };
        assert_eq!(back.poses, vec![(1, expected)]);
        let due: Vec<u64> = store.due(6).iter().map(|k| k.header.id).collect();
        assert_eq!(due, vec![2, 3]);
    }

    #[test]
    fn a_refined_mount_moves_the_keyframe_and_plane_sets_go_again_when_renewed() {
        let arm = Pose3::from_xyz_rpy(0.1, 0.0, 0.5, 0.0, 0.0, 0.0);
        let mut store = KeyframeStore::default();
        let k = pack(1, &frame(), Pose2::new(1.0, 0.0, 0.0), arm).unwrap();
        store.add(k, arm, Pose2::new(1.0, 0.0, 0.0));
        assert!(store.refine(1, arm).is_none(), "no change, no message");
        let refined = Pose3::from_xyz_rpy(0.1, 0.01, 0.49, 0.0, 0.01, 0.0);
        let Some(AgentMessage::KeyframePoses(p)) = store.refine(1, refined) else {
            panic!("a refined mount moves the keyframe");
        };
        assert_eq!(
            p.poses,
            vec![(1, camera_pose(Pose2::new(1.0, 0.0, 0.0), refined))]
        );
        // A later SLAM correction keeps the refined mount.
        let Some(AgentMessage::KeyframePoses(p)) = store.replace(&[(1, Pose2::new(2.0, 0.0, 0.0))])
        else {
            panic!("moved a metre");
        };
        assert_eq!(
            p.poses[0].1,
            camera_pose(Pose2::new(2.0, 0.0, 0.0), refined)
        );

        let mut planes = PlaneStore::default();
        let set = |keyframe| PlaneSet {
            keyframe,
            planes: Vec::new(),
        };
        planes.put(set(1));
        assert!(planes.due(7).is_empty(), "unknown stations are due nothing");
        planes.joined(7);
        let due: Vec<(u64, u64)> = planes
            .due(7)
            .iter()
            .map(|(r, s)| (*r, s.keyframe))
            .collect();
        assert_eq!(due, vec![(1, 1)]);
        planes.sent(7, 1, 1);
        assert!(planes.due(7).is_empty());
        planes.put(set(1));
        planes.put(set(2));
        assert_eq!(planes.due(7).len(), 2, "the renewed set and the new one");
    }

    #[test]
    fn the_camera_sits_on_the_robot_turned_with_it() {
        let arm = Pose3::from_xyz_rpy(0.2, 0.0, 0.6, 0.0, 0.0, 0.0);
        let p = camera_pose(Pose2::new(1.0, 2.0, std::f64::consts::FRAC_PI_2), arm);
        let [x, y, z] = p.translation;
        assert!((x - 1.0).abs() < 1e-12 && (y - 2.2).abs() < 1e-12 && (z - 0.6).abs() < 1e-12);
    }
}
