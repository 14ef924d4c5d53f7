//! What a run ended with, as the robot loop gives it again from the run's recording: the final
//! map, the path after every correction, the landmarks and the keyframes. The material of the
//! hand-in files (`export/`), made by replay (`commands/replay.rs`).

use crate::geom::{Pose2, Pose3};
use crate::sense::{LaserScan, RgbdFrame};
use crate::slam::grid::OccupancyGrid;
use proto::messages::Landmark;

/// A laser scan of the run, as the robot took it.
#[derive(Clone, Debug)]
pub struct MissionScan {
    /// The scan.
    pub scan: LaserScan,
    /// The laser's pose on the robot.
    pub mount: Pose2,
    /// The tracker's pose after it (odometry frame).
    pub tracker: Pose2,
}

/// A keyframe of the run, placed where the final SLAM estimate has it.
#[derive(Clone, Debug)]
pub struct MissionKeyframe {
    /// Its id.
    pub id: u64,
    /// The frame as the camera gave it.
    pub frame: Box<RgbdFrame>,
    /// The camera on the robot (from the arm's joints).
    pub camera_in_base: Pose3,
    /// The robot's pose in the map when it was taken, as the final estimate has it.
    pub robot: Pose2,
    /// The laser scan taken just before it, with the laser's mount on the robot.
    pub scan: Option<(LaserScan, Pose2)>,
}

/// What a run ended with, as the robot's pipeline gives it again from the recording: the
/// material of the hand-in files.
#[derive(Clone, Debug, Default)]
pub struct Mission {
    /// The final SLAM map (None: the filter never updated).
    pub map: Option<OccupancyGrid>,
    /// The robot's path in the map, (time, pose) per scan SLAM took, after every correction.
    pub trajectory: Vec<(f64, Pose2)>,
    /// Every scan, in order, where the replay was asked to keep them.
    pub scans: Vec<MissionScan>,
    /// The landmarks as the operators and the robot left them (victims with their evidence).
    pub landmarks: Vec<Landmark>,
    /// The keyframes ("scan here" and stop-and-scan).
    pub keyframes: Vec<MissionKeyframe>,
    /// Robot time of the first record (s).
    pub start_time: f64,
    /// Robot time of the last record (s).
    pub end_time: f64,
}
