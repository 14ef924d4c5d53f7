//! `agent replay`: reruns the robot's pipeline on a recording's sensors and link events and
//! checks it gives the recorded outputs exactly: tracker poses, motor commands, the SLAM stage's
//! poses and maps, and where keyframes were placed.

use super::autonomy::{AutonomyStage, scan_points};
use super::keyframes as keyframe;
use super::live::{LiveSettings, ScanHere, decide, motor_command, victims_in_view, victims_seen};
use super::mapping::{Estimate, Mapper, ToMapping, TrackedScan};
use super::perception::Perception;
use crate::control::Twist;
use crate::control::arbiter::Arbiter;
use crate::control::safety::Surroundings;
use crate::geom::{Pose2, Pose3};
use crate::link::LinkEvent;
use crate::link::map_sync::MapSync;
use crate::record::{self, Record};
use crate::runtime::landmarks::LandmarkStore;
use crate::sense::{LaserScan, RgbdFrame};
use crate::slam::grid::OccupancyGrid;
use crate::track::Tracker;
use anyhow::Result;
use proto::messages::Landmark;
use proto::messages::{AckResult, CommandBody};
use std::collections::{HashMap, VecDeque};
use std::path::Path;

/// Outputs of one kind as recorded and as replayed.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Compared {
    /// How many were recorded.
    pub recorded: usize,
    /// How many the replay gave.
    pub replayed: usize,
    /// Of those both have, how many differ.
    pub differences: usize,
}

impl Compared {
    fn of<T: PartialEq>(recorded: &[T], replayed: &[T]) -> Self {
        Self {
            recorded: recorded.len(),
            replayed: replayed.len(),
            differences: recorded
                .iter()
                .zip(replayed)
                .filter(|(a, b)| a != b)
                .count(),
        }
    }

    fn identical(&self) -> bool {
        self.recorded == self.replayed && self.differences == 0
    }
}

impl std::fmt::Display for Compared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} recorded, {} replayed, {} identical",
            self.recorded,
            self.replayed,
            self.recorded.min(self.replayed) - self.differences
        )
    }
}

/// What a replay found.
#[derive(Clone, Debug, Default)]
pub struct ReplayReport {
    /// What was read from the recording.
    pub recording: String,
    /// The tracker's poses.
    pub poses: Compared,
    /// Motor commands.
    pub motors: Compared,
    /// The SLAM stage's poses at its updates.
    pub slam: Compared,
    /// Hashes of the maps sent.
    pub maps: Compared,
    /// Where keyframes were placed when taken.
    pub keyframes: Compared,
}

impl ReplayReport {
    /// Whether the replay gave exactly the recorded outputs.
    pub fn identical(&self) -> bool {
        [
            &self.poses,
            &self.motors,
            &self.slam,
            &self.maps,
            &self.keyframes,
        ]
        .iter()
        .all(|c| c.identical())
    }
}

impl std::fmt::Display for ReplayReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "{}", self.recording)?;
        writeln!(f, "tracker poses    {}", self.poses)?;
        writeln!(f, "motor commands   {}", self.motors)?;
        writeln!(f, "SLAM poses       {}", self.slam)?;
        writeln!(f, "maps sent        {}", self.maps)?;
        write!(f, "keyframes placed {}", self.keyframes)
    }
}

/// The recorded outputs, and the replayed ones, in order.
#[derive(Default)]
struct Outputs {
    poses: Vec<Pose2>,
    motors: Vec<Twist>,
    slam: Vec<(usize, Pose2)>,
    maps: Vec<(usize, u64)>,
    keyframes: Vec<(u64, proto::geometry::Pose3)>,
}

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
    /// Every scan, in order, where [`rerun`] was asked to keep them.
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

/// A keyframe taken in the run: id, frame, camera on the robot, and the scan before it.
type Taken = (u64, Box<RgbdFrame>, Pose3, Option<(LaserScan, Pose2)>);

/// Replays `path` with `settings` (those the recording was made with).
pub fn replay(path: &Path, settings: &LiveSettings) -> Result<ReplayReport> {
    rerun(path, settings, false).map(|(report, _)| report)
}

/// Replays `path` with `settings`, and keeps what the run ended with; its every scan only when
/// `keep_scans` (a long run's scans are hundreds of megabytes).
pub fn rerun(
    path: &Path,
    settings: &LiveSettings,
    keep_scans: bool,
) -> Result<(ReplayReport, Mission)> {
    let mut tracker = Tracker::new(settings.tracker.clone());
    let mut mapper = Mapper::new(settings.fastslam.clone());
    let mut arbiter = Arbiter::new(settings.arbiter.clone());
    let mut landmarks = LandmarkStore::default();
    let mut scan = ScanHere::default();
    let mut surroundings = Surroundings::default();
    let mut control_period = 0.0;
    let mut commanded = Twist::ZERO;
    let (mut recorded, mut replayed) = (Outputs::default(), Outputs::default());
    // The replayed estimates by scan index (pose, tracker pose), and the hash of each one's map.
    let mut estimates: HashMap<usize, (Pose2, Pose2)> = HashMap::new();
    let mut map_hashes: HashMap<usize, u64> = HashMap::new();
    let mut map_sync = MapSync::default();
    let mut tracker_pose = Pose2::default();
    let mut scans = 0usize;
    let mut carried: Option<Pose2> = None;
    // The estimates the replay's filter has made that the live loop had not taken yet, and the
    // one it had taken (named by the recording's SLAM records): what autonomy saw.
    let mut pending: VecDeque<Estimate> = VecDeque::new();
    let mut current: Option<Estimate> = None;
    let mut autonomy = AutonomyStage::new(settings.explorer.clone());
    let mut perception = Perception::new(&settings.explorer);
    let mut obstacles = Vec::new();
    // The latest keyframe taken: its id, frame and camera on the robot, and the tracker then.
    let mut taken: Option<(u64, Box<RgbdFrame>, Pose3, Pose2)> = None;
    let mut mission = Mission::default();
    let mut first_time: Option<f64> = None;
    // Each scan's time by its index, for the final trajectory.
    let mut scan_times: Vec<f64> = Vec::new();
    let mut keyframes: Vec<Taken> = Vec::new();
    let mut last_scan: Option<(LaserScan, Pose2)> = None;
    let extent = record::for_each(path, |time, r| {
        first_time.get_or_insert(time);
        mission.end_time = mission.end_time.max(time);
        let r = &r;
        let now = match r {
            Record::Session { control_period: p } => {
                control_period = *p;
                return;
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
                return;
            }
            Record::Pose(p) => {
                recorded.poses.push(*p);
                return;
            }
            Record::Motors(t) => {
                recorded.motors.push(*t);
                return;
            }
            Record::Slam { index, pose } => {
                recorded.slam.push((*index, *pose));
                while let Some(e) = pending.pop_front() {
                    if e.index == *index {
                        current = Some(e);
                        break;
                    }
                }
                return;
            }
            Record::Map { index, hash } => {
                recorded.maps.push((*index, *hash));
                replayed
                    .maps
                    .push((*index, map_hashes.get(index).copied().unwrap_or(0)));
                return;
            }
            Record::KeyframePlaced {
                id,
                placed_by,
                camera_pose,
            } => {
                recorded.keyframes.push((*id, *camera_pose));
                if let Some((taken_id, frame, camera_in_base, tracker_then)) = taken.take() {
                    let robot = match placed_by {
                        Some(i) => estimates.get(i).map_or(tracker_then, |(pose, at)| {
                            pose.compose(&at.inverse().compose(&tracker_then))
                        }),
                        None => tracker_then,
                    };
                    if let Ok(k) = keyframe::pack(taken_id, &frame, robot, camera_in_base) {
                        replayed.keyframes.push((taken_id, k.header.camera_pose));
                    }
                    // A keyframe is the evidence of the victims it shows, as on the robot.
                    let camera: Pose3 = keyframe::camera_pose(robot, camera_in_base).into();
                    for id in victims_in_view(&landmarks, &frame, &camera) {
                        landmarks.add_evidence(id, taken_id);
                    }
                    keyframes.push((taken_id, frame, camera_in_base, last_scan.take()));
                }
                return;
            }
            Record::Keyframe {
                id,
                frame,
                camera_in_base,
            } => {
                mapper.take(ToMapping::Keyframe {
                    id: *id,
                    scan: scans.saturating_sub(1),
                    tracker: tracker_pose,
                });
                taken = Some((*id, frame.clone(), (*camera_in_base).into(), tracker_pose));
                scan.done();
                // The control step of this frame follows its perception record.
                return;
            }
            Record::Perceived {
                time,
                keyframe,
                low,
                victims,
            } => {
                perception.apply(low, victims);
                let stop = victims_seen(&mut landmarks, victims, *time, arbiter.mode(), |_| {});
                if stop && !keyframe {
                    scan.asked(*time, &settings.safety, &settings.arbiter);
                }
                *time
            }
            Record::Laser {
                scan: laser,
                mount,
                mapped,
            } => {
                surroundings = Surroundings::from_scan(laser, *mount, settings.safety.min_range);
                let update = tracker.track(laser, *mount, None, None);
                tracker_pose = update.pose;
                scan_times.push(laser.time);
                // As on the robot: the scan a keyframe is taken with.
                if scan.under_way() {
                    last_scan = Some((laser.clone(), *mount));
                }
                if keep_scans {
                    mission.scans.push(MissionScan {
                        scan: laser.clone(),
                        mount: *mount,
                        tracker: update.pose,
                    });
                }
                replayed.poses.push(update.pose);
                let increment = match carried.take() {
                    Some(c) => c.compose(&update.increment),
                    None => update.increment,
                };
                if *mapped {
                    let input = TrackedScan {
                        index: scans,
                        scan: laser.clone(),
                        mount: *mount,
                        increment,
                        tracker: update.pose,
                    };
                    if let Some(e) = mapper.take(ToMapping::Scan(Box::new(input))) {
                        replayed.slam.push((e.index, e.pose));
                        estimates.insert(e.index, (e.pose, e.tracker));
                        map_sync.refresh(&e.map);
                        map_hashes.insert(e.index, map_sync.map_hash());
                        pending.push_back(e);
                    }
                } else {
                    carried = Some(increment);
                }
                scans += 1;
                let map_pose = current
                    .as_ref()
                    .map_or(tracker_pose, |e| e.pose_now(tracker_pose));
                obstacles = scan_points(laser, map_pose.compose(mount));
                let map = current.as_ref().map(|e| &e.map);
                surroundings.add_obstacles(perception.for_safety(map_pose, map));
                obstacles.extend(perception.for_local_grid(map_pose.position(), map));
                laser.time
            }
            Record::Odometry(o) => o.time,
            Record::Imu(i) => i.time,
        };
        let map_pose = current
            .as_ref()
            .map_or(tracker_pose, |e| e.pose_now(tracker_pose));
        let map = current.as_ref().map(|e| &e.map);
        if let Some(decision) = autonomy.step(now, arbiter.mode(), map_pose, map, &obstacles, |m| {
            perception.for_plans(m)
        }) && decision.scan_here
        {
            scan.asked(now, &settings.safety, &settings.arbiter);
        }
        let (_, safe, _, hold) = motor_command(
            &arbiter,
            &settings.safety,
            &surroundings,
            now,
            control_period,
            autonomy.asked(),
        );
        autonomy.commanded(safe);
        let (safe, _) = scan.hold(safe, hold);
        scan.frame_due(now);
        if safe != commanded {
            commanded = safe;
            replayed.motors.push(safe);
        }
    })?;
    // The SLAM thread's last estimates may still have been on their way when the run ended.
    replayed.slam.truncate(recorded.slam.len());
    // A recording cut short may end between an input and its output.
    if extent.damage.is_some() {
        replayed.poses.truncate(recorded.poses.len());
        replayed.motors.truncate(recorded.motors.len());
    }
    mission.start_time = first_time.unwrap_or(0.0);
    if mapper.updates() > 0 {
        mission.map = Some(mapper.map().clone());
    }
    mission.trajectory = mapper
        .trajectory()
        .into_iter()
        .filter_map(|(index, pose)| Some((*scan_times.get(index)?, pose)))
        .collect();
    let placed: HashMap<u64, Pose2> = mapper.keyframe_poses().into_iter().collect();
    mission.keyframes = keyframes
        .into_iter()
        // A frame whose images do not match its size cannot be fused or shown.
        .filter(|k| k.1.sizes_agree())
        .filter_map(|(id, frame, camera_in_base, scan)| {
            Some(MissionKeyframe {
                id,
                frame,
                camera_in_base,
                robot: *placed.get(&id)?,
                scan,
            })
        })
        .collect();
    mission.landmarks = landmarks.landmarks().cloned().collect();
    let report = ReplayReport {
        recording: extent.summary(),
        poses: Compared::of(&recorded.poses, &replayed.poses),
        motors: Compared::of(&recorded.motors, &replayed.motors),
        slam: Compared::of(&recorded.slam, &replayed.slam),
        maps: Compared::of(&recorded.maps, &replayed.maps),
        keyframes: Compared::of(&recorded.keyframes, &replayed.keyframes),
    };
    Ok((report, mission))
}
