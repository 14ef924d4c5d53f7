//! The simulator as a robot's body: its sensor events in lockstep (as fast as the machine goes,
//! for `agent explore` and tests) or at the pace of the wall clock (`agent serve`, the station's
//! demo). Its ground truth is kept apart, for scoring, and reaches the loop only where asked for
//! as a localisation sensor (`agent explore --pose truth`).

use super::{CommandError, Platform, PlatformError, PlatformEvent};
use crate::geom::Pose2;
use crate::robot::{LaserPlacement, Limits, RobotDescription, Timeouts};
use crate::sense::sim::{GroundTruth, SimConfig, Simulator};
use crate::sense::{PoseFix, SensorEvent, Twist};
use std::time::{Duration, Instant};

/// How the simulated body keeps time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pacing {
    /// As fast as the machine goes.
    Lockstep,
    /// Each event when the wall clock reaches it.
    WallClock,
}

/// The description of the body a simulator configuration simulates.
pub fn describe(config: &SimConfig) -> RobotDescription {
    let laser = config.laser.position;
    RobotDescription {
        name: "simulated tracked robot".into(),
        footprint_radius: config.robot.footprint_radius,
        control_period: 1.0 / config.imu.rate_hz.max(1.0),
        has_base: true,
        laser: LaserPlacement {
            x: laser[0],
            y: laser[1],
            z: laser[2],
            yaw: 0.0,
        },
        limits: Limits {
            max_linear: config.robot.max_linear_speed,
            max_angular: config.robot.max_angular_speed,
        },
        // A scan period's worth of silence is normal; ten are not.
        timeouts: Timeouts {
            laser: 10.0 / config.laser.spec().rate_hz.max(1.0),
            imu: 10.0 / config.imu.rate_hz.max(1.0),
        },
        arm: Some(config.arm.geometry()),
        camera: None,
        ros2: None,
    }
}

/// The simulator behind the platform seam.
pub struct SimPlatform {
    sim: Simulator,
    description: RobotDescription,
    pacing: Pacing,
    /// Wall clock and simulated time when the first event was handed on.
    started: Option<(Instant, f64)>,
    truth: Option<GroundTruth>,
    /// The robot's start in the world: the origin of the map frame.
    start: Pose2,
    /// Give the robot a perfect localisation fix before every scan.
    fixes: bool,
    /// The scan whose fix has just been handed on.
    held: Option<SensorEvent>,
    /// Seconds spent simulating.
    busy: f64,
}

impl SimPlatform {
    /// The simulator, paced by `pacing`.
    pub fn new(sim: Simulator, pacing: Pacing) -> Self {
        let description = describe(sim.config());
        let start = sim.world().start;
        Self {
            sim,
            description,
            pacing,
            started: None,
            truth: None,
            start,
            fixes: false,
            held: None,
            busy: 0.0,
        }
    }

    /// Hands the robot its true pose in the map frame before every laser scan, as a
    /// localisation sensor: to judge exploration apart from localisation.
    pub fn with_true_localisation(mut self) -> Self {
        self.fixes = true;
        self
    }

    /// The simulator, for scoring (coverage, collisions).
    pub fn simulator(&self) -> &Simulator {
        &self.sim
    }

    /// What was true at the latest event.
    pub fn ground_truth(&self) -> Option<&GroundTruth> {
        self.truth.as_ref()
    }

    /// The robot's true pose in the map frame (its start the origin) at the latest event.
    pub fn truth_in_map(&self) -> Option<Pose2> {
        self.truth
            .as_ref()
            .map(|t| self.start.inverse().compose(&t.robot.to_pose2()))
    }

    /// Seconds of CPU spent simulating so far.
    pub fn busy_seconds(&self) -> f64 {
        self.busy
    }

    fn pace(&mut self, time: f64) {
        if self.pacing != Pacing::WallClock {
            return;
        }
        let (wall, sim) = *self.started.get_or_insert((Instant::now(), time));
        let due = Duration::from_secs_f64((time - sim).max(0.0));
        if let Some(wait) = due.checked_sub(wall.elapsed()) {
            std::thread::sleep(wait);
        }
    }
}

impl Platform for SimPlatform {
    fn description(&self) -> &RobotDescription {
        &self.description
    }

    fn next_event(&mut self) -> Result<Option<PlatformEvent>, PlatformError> {
        if let Some(held) = self.held.take() {
            return Ok(Some(PlatformEvent::Sensor(held)));
        }
        let t = Instant::now();
        let event = self.sim.next_event();
        self.busy += t.elapsed().as_secs_f64();
        let time = event.sensor.time();
        self.pace(time);
        self.truth = Some(event.truth);
        if self.fixes && matches!(event.sensor, SensorEvent::Laser(_)) {
            let pose = self.truth_in_map().unwrap_or_default();
            self.held = Some(event.sensor);
            return Ok(Some(PlatformEvent::Sensor(SensorEvent::Localisation(
                PoseFix { time, pose },
            ))));
        }
        Ok(Some(PlatformEvent::Sensor(event.sensor)))
    }

    fn set_twist(&mut self, twist: Twist) -> Result<(), CommandError> {
        self.sim.set_command(twist);
        Ok(())
    }

    fn aim_arm(&mut self, joints: Option<[f64; 4]>) -> Result<(), CommandError> {
        self.sim.aim_arm(joints);
        Ok(())
    }

    fn request_rgbd(&mut self) -> Result<(), CommandError> {
        self.sim.request_rgbd();
        Ok(())
    }

    fn truth(&self) -> Option<Pose2> {
        self.truth.as_ref().map(|t| t.robot.to_pose2())
    }
}
