//! `agent replay`: reruns the robot's pipeline on a recording's sensors and link events and
//! checks it gives the recorded outputs (tracker poses, motor commands) exactly.

use super::live::{LiveSettings, ScanHere, decide, motor_command};
use crate::control::Twist;
use crate::control::arbiter::Arbiter;
use crate::control::safety::Surroundings;
use crate::geom::Pose2;
use crate::link::LinkEvent;
use crate::record::{self, Record};
use crate::runtime::landmarks::LandmarkStore;
use crate::track::Tracker;
use anyhow::Result;
use proto::messages::{AckResult, CommandBody};
use std::path::Path;

/// What a replay found.
#[derive(Clone, Debug, Default)]
pub struct ReplayReport {
    /// What was read from the recording.
    pub recording: String,
    /// Poses recorded and replayed.
    pub poses: (usize, usize),
    /// Poses that differ.
    pub pose_differences: usize,
    /// Motor commands recorded and replayed.
    pub motors: (usize, usize),
    /// Motor commands that differ.
    pub motor_differences: usize,
}

impl ReplayReport {
    /// Whether the replay gave exactly the recorded outputs.
    pub fn identical(&self) -> bool {
        self.poses.0 == self.poses.1
            && self.motors.0 == self.motors.1
            && self.pose_differences == 0
            && self.motor_differences == 0
    }
}

/// Replays `path` with `settings` (those the recording was made with).
pub fn replay(path: &Path, settings: &LiveSettings) -> Result<ReplayReport> {
    let recovered = record::read(path)?;
    let mut tracker = Tracker::new(settings.tracker.clone());
    let mut arbiter = Arbiter::new(settings.arbiter.clone());
    let mut landmarks = LandmarkStore::default();
    let mut scan = ScanHere::default();
    let mut surroundings = Surroundings::default();
    let mut control_period = 0.0;
    let mut commanded = Twist::ZERO;
    let (mut recorded_poses, mut replayed_poses) = (Vec::<Pose2>::new(), Vec::<Pose2>::new());
    let (mut recorded_motors, mut replayed_motors) = (Vec::<Twist>::new(), Vec::<Twist>::new());
    for (_, r) in &recovered.records {
        let now = match r {
            Record::Session { control_period: p } => {
                control_period = *p;
                continue;
            }
            Record::Link { time, event } => {
                match event {
                    LinkEvent::Command {
                        station,
                        name,
                        command,
                    } => {
                        let (result, _) =
                            decide(&mut arbiter, &mut landmarks, *station, name, *time, command);
                        if command.body == CommandBody::ScanHere && result == AckResult::Done {
                            scan.asked(*time, &settings.safety, &settings.arbiter);
                        }
                    }
                    LinkEvent::Disconnected { station } => arbiter.disconnected(*station),
                    LinkEvent::Connected { .. } | LinkEvent::Resync { .. } => {}
                }
                continue;
            }
            Record::Pose(p) => {
                recorded_poses.push(*p);
                continue;
            }
            Record::Motors(t) => {
                recorded_motors.push(*t);
                continue;
            }
            Record::Keyframe { time, .. } => {
                // The frame arrived here in the run (it is not recorded itself).
                scan.done();
                *time
            }
            Record::Laser { scan, mount } => {
                surroundings = Surroundings::from_scan(scan, *mount, settings.safety.min_range);
                let update = tracker.track(scan, *mount, None, None);
                replayed_poses.push(update.pose);
                scan.time
            }
            Record::Odometry(o) => o.time,
            Record::Imu(i) => i.time,
        };
        let (_, safe, _, hold) = motor_command(
            &arbiter,
            &settings.safety,
            &surroundings,
            now,
            control_period,
        );
        let (safe, _) = scan.hold(safe, hold);
        scan.frame_due(now);
        if safe != commanded {
            commanded = safe;
            replayed_motors.push(safe);
        }
    }
    // A recording cut short may end between a scan and its pose.
    if recovered.damage.is_some() {
        replayed_poses.truncate(recorded_poses.len());
        replayed_motors.truncate(recorded_motors.len());
    }
    Ok(ReplayReport {
        recording: recovered.summary(),
        poses: (recorded_poses.len(), replayed_poses.len()),
        pose_differences: recorded_poses
            .iter()
            .zip(&replayed_poses)
            .filter(|(a, b)| a != b)
            .count(),
        motors: (recorded_motors.len(), replayed_motors.len()),
        motor_differences: recorded_motors
            .iter()
            .zip(&replayed_motors)
            .filter(|(a, b)| a != b)
            .count(),
    })
}
