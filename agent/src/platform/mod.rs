//! The seam between the robot's software and its body. A [`Platform`] is whatever gives the
//! robot loop its sensor events in time order and takes its commands: the simulator (in
//! lockstep or at the pace of the wall clock), a recording (for replay and export), and real
//! devices, whose threads push their readings into a [`merge::Merger`] that puts them in time
//! order and notices one that goes quiet. Ground truth, where a body knows it, is given
//! separately, for scoring only: it never reaches the loop's stages.

pub mod devices;
pub mod merge;
pub mod recording;
pub mod ros2;
pub mod sim;
pub mod simulated;

use crate::geom::{Pose2, Pose3};
use crate::robot::RobotDescription;
use crate::sense::{RgbdFrame, SensorEvent, Twist};
use crate::slam::grid::OccupancyGrid;
use proto::messages::Landmark;

/// What a platform hands the loop.
#[derive(Clone, Debug, PartialEq)]
pub enum PlatformEvent {
    /// A sensor reading.
    Sensor(SensorEvent),
    /// A sensor (named as [`SensorEvent::source`] names it) has said nothing for longer than its
    /// timeout, at robot time `time` (s): the robot must stop until it speaks again.
    Quiet {
        /// Robot time it was noticed (s).
        time: f64,
        /// The sensor.
        source: &'static str,
    },
    /// Nothing came for a while (a sensor is quiet, or the only one there is): the loop runs its
    /// control step on time alone, so stations are still served and commands still held.
    Idle {
        /// Robot time (s).
        time: f64,
    },
    /// A device says something the operators should know (a laser connected, lost, back
    /// again, a damaged line skipped); nothing the motors depend on.
    Notice {
        /// Robot time it was said (s).
        time: f64,
        /// The device (as [`SensorEvent::source`] names it).
        source: &'static str,
        /// How much it matters.
        severity: proto::messages::Severity,
        /// What happened, in words.
        text: String,
    },
}

impl PlatformEvent {
    /// The event's robot time (s).
    pub fn time(&self) -> f64 {
        match self {
            PlatformEvent::Sensor(e) => e.time(),
            PlatformEvent::Quiet { time, .. }
            | PlatformEvent::Idle { time }
            | PlatformEvent::Notice { time, .. } => *time,
        }
    }
}

/// What the robot has made of the world, as the loop shows it to a body that passes it on to
/// others (a ROS 2 robot's `/map`, `/tf`, pose and markers): after each event that changed any
/// of it, only what changed.
#[derive(Clone, Debug)]
pub struct Shown<'a> {
    /// The latest scan's robot time (s).
    pub time: f64,
    /// The robot's pose in the map at that scan, when it is a new scan's.
    pub pose: Option<Pose2>,
    /// The map, at each of the rounds the stations are sent it in (every map period).
    pub map: Option<&'a OccupancyGrid>,
    /// Every landmark, when one was marked, moved, edited or deleted.
    pub landmarks: Option<Vec<&'a Landmark>>,
    /// A keyframe taken since the last showing.
    pub keyframe: Option<ShownKeyframe>,
}

/// A keyframe as the loop shows it: the frame, and where its camera was in the map when it
/// was taken.
#[derive(Clone, Debug)]
pub struct ShownKeyframe {
    /// The keyframe's id, as the stations know it.
    pub id: u64,
    /// The RGB-D frame.
    pub frame: Box<RgbdFrame>,
    /// The camera's optical frame (z forward, x right, y down) in the map.
    pub camera: Pose3,
}

/// A platform could not give the next event.
#[derive(Debug, thiserror::Error)]
#[error("{source_name}: {reason}")]
pub struct PlatformError {
    /// Which source (a device, a file).
    pub source_name: String,
    /// What went wrong.
    pub reason: String,
}

/// A command the body could not carry out.
#[derive(Debug, thiserror::Error)]
#[error("{command}: {reason}")]
pub struct CommandError {
    /// Which command.
    pub command: &'static str,
    /// Why.
    pub reason: String,
}

/// What a robot's body offers the software.
pub trait Platform {
    /// The body: footprint, sensor mounts, arm, limits.
    fn description(&self) -> &RobotDescription;

    /// The next event, in time order, waiting as the platform's clock says (lockstep: not at
    /// all); `Ok(None)` when the source has ended (a recording read to its end).
    fn next_event(&mut self) -> Result<Option<PlatformEvent>, PlatformError>;

    /// Drives the base with `twist` until told otherwise.
    fn set_twist(&mut self, twist: Twist) -> Result<(), CommandError>;

    /// Aims the camera arm's joints (rad, base to wrist); `None` gives it back to its own
    /// resting motion.
    fn aim_arm(&mut self, joints: Option<[f64; 4]>) -> Result<(), CommandError>;

    /// Takes one RGB-D frame as soon as it can, whatever the camera's own period.
    fn request_rgbd(&mut self) -> Result<(), CommandError>;

    /// Passes on what the robot has made of the world, where the body has others to show it
    /// to (most have not). Never fails the loop: a body that cannot pass it on says so itself.
    fn show(&mut self, _shown: &Shown<'_>) {}

    /// Where the robot truly is, for scoring and tests, where the body knows it (a simulator);
    /// the loop never hands it to a stage.
    fn truth(&self) -> Option<Pose2> {
        None
    }
}
