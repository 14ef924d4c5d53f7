//! The robot's body as the software sees it: its footprint, where its sensors sit, its arm and
//! its limits. Read from a `robot.toml` for a real robot (`agent robot-config` prints a
//! documented one); the simulator gives the description of the body it simulates. Every stage
//! reads the body from here, never from the simulator's configuration.

pub mod arm;

use crate::config_file::{FileError, load_toml, parse_toml};
use crate::geom::{Pose2, Pose3};
use arm::ArmGeometry;
use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Where the laser sits on the robot, in `base_link` (REP-103: x forward, y left, z up).
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LaserPlacement {
    /// Forward of the base's centre (m).
    pub x: f64,
    /// Left of it (m).
    pub y: f64,
    /// Above the floor (m).
    pub z: f64,
    /// Turned counter-clockwise from the robot's heading (rad).
    pub yaw: f64,
}

/// A camera fixed to the body (`[camera]`; a RealSense on a TurtleBot), where it is not on an
/// arm: its body frame (REP-103: x along the optical axis, y left, z up) in `base_link`.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraMount {
    /// Forward of the base's centre (m).
    pub x: f64,
    /// Left of it (m).
    pub y: f64,
    /// Above the floor (m).
    pub z: f64,
    /// About its x (rad).
    pub roll: f64,
    /// About its y (rad; positive looks down).
    pub pitch: f64,
    /// About z (rad; positive looks left).
    pub yaw: f64,
}

impl CameraMount {
    /// The pose of the camera's optical frame (z forward, x right, y down) in `base_link`.
    pub fn optical_in_base(&self) -> Pose3 {
        let body = Pose3::from_xyz_rpy(self.x, self.y, self.z, self.roll, self.pitch, self.yaw);
        // Optical z = body x, optical x = −body y, optical y = −body z.
        body.compose(&Pose3::from_parts(
            DVec3::ZERO,
            DMat3::from_cols(DVec3::NEG_Y, DVec3::NEG_Z, DVec3::X),
        ))
    }
}

/// How fast the body may be driven (`[limits]`): the arbiter never asks more.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Fastest forward or backward speed (m/s).
    pub max_linear: f64,
    /// Fastest turn (rad/s).
    pub max_angular: f64,
}

/// How long each sensor may stay quiet before the robot stops (`[timeouts]`, s): a laser that
/// stops talking must stop the motors, not leave them on the last command.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Timeouts {
    /// The laser (s).
    pub laser: f64,
    /// The IMU, where there is one (s).
    pub imu: f64,
}

/// What the software knows of the robot's body.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RobotDescription {
    /// A name for the operators.
    pub name: String,
    /// Radius of a circle round `base_link` that holds the whole body (m).
    pub footprint_radius: f64,
    /// The loop runs at every sensor event; the most frequent one (the IMU's, on most robots)
    /// comes this often (s). A teleop command must stay valid that long ahead.
    pub control_period: f64,
    /// Whether there is a base for the agent to drive. Without one (a laser carried by hand or
    /// pushed on a trolley) the agent maps only: it sends no motor command, refuses teleop and
    /// autonomy, and the stations say "no base".
    #[serde(default = "yes")]
    pub has_base: bool,
    /// The laser's mount.
    pub laser: LaserPlacement,
    /// Speed limits of the base.
    pub limits: Limits,
    /// How long a sensor may go quiet.
    pub timeouts: Timeouts,
    /// The camera arm, if the robot has one.
    pub arm: Option<ArmGeometry>,
    /// A camera fixed to the body, where it is not on an arm.
    #[serde(default)]
    pub camera: Option<CameraMount>,
    /// On a ROS 2 robot, its topics' names where they are not ROS 2's usual ones (boxed: few
    /// bodies have them, and every recording's first record holds the description).
    #[serde(default)]
    pub ros2: Option<Box<Ros2Names>>,
}

/// The topics of a ROS 2 robot (`[ros2]` of `robot.toml`), each where it is not the usual name:
/// `agent serve --ros2`'s flags override them.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Ros2Names {
    /// The laser's scans (`sensor_msgs/LaserScan`; `scan`).
    pub scan: Option<String>,
    /// Wheel odometry (`nav_msgs/Odometry`; `odom`), `none` where there is none.
    pub odom: Option<String>,
    /// Velocity commands to the base (`cmd_vel`).
    pub cmd_vel: Option<String>,
    /// Commands as `geometry_msgs/TwistStamped` (Jazzy's Nav2) rather than `Twist`.
    pub twist_stamped: Option<bool>,
    /// The map out (`map`).
    pub map: Option<String>,
    /// The pose out (`pose`).
    pub pose: Option<String>,
    /// The landmarks' markers out (`landmarks`).
    pub landmarks: Option<String>,
    /// Transforms out (`/tf`).
    pub tf: Option<String>,
    /// Keyframes' coloured clouds out (`sensor_msgs/PointCloud2`; `keyframes`).
    pub keyframes: Option<String>,
    /// The IMU (`sensor_msgs/Imu`), read only where named.
    pub imu: Option<String>,
    /// The RGB-D camera's colour images (`sensor_msgs/Image`; on a body with a camera,
    /// `camera/color/image_raw`), `none` to leave the camera unread.
    pub color: Option<String>,
    /// Its depth images, registered to colour (`16UC1` mm or `32FC1` m;
    /// `camera/aligned_depth_to_color/image_raw`).
    pub depth: Option<String>,
    /// Its intrinsics (`sensor_msgs/CameraInfo`; `camera/color/camera_info`).
    pub camera_info: Option<String>,
    /// The arm's joints (`sensor_msgs/JointState`; on a body with an arm, `joint_states`),
    /// `none` to place frames by the arm's rest pose.
    pub joint_states: Option<String>,
    /// The arm's four joints' names in those joint states, base to wrist (else the first
    /// four positions).
    pub arm_joints: Option<[String; 4]>,
    /// Where the arm is aimed (`trajectory_msgs/JointTrajectory`, as ros2_control's joint
    /// trajectory controller takes it; on a body with an arm,
    /// `arm_controller/joint_trajectory`), `none` to leave it unaimed.
    pub arm_command: Option<String>,
}

fn yes() -> bool {
    true
}

impl RobotDescription {
    /// Reads a `robot.toml`; errors name the file, line and key.
    pub fn load(path: &Path) -> Result<Self, FileError> {
        let description: Self = load_toml(path)?;
        description.check(&path.display().to_string())?;
        Ok(description)
    }

    /// Parses a description; `file` names it in errors.
    pub fn from_toml(source: &str, file: &str) -> Result<Self, FileError> {
        let description: Self = parse_toml(source, file)?;
        description.check(file)?;
        Ok(description)
    }

    /// The description as TOML, every value written out.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a robot description always serialises")
    }

    /// A laser and nothing else, carried by hand or pushed on a trolley: no base, no arm, the
    /// laser the body's origin. `scan_period` is the laser's (s); it is silent too long after
    /// ten of them, and never less than a quarter of a second.
    pub fn laser_only(name: &str, scan_period: f64) -> Self {
        Self {
            name: name.to_string(),
            // A person carrying it: what the safety layer would keep clear, were there motors.
            footprint_radius: 0.3,
            control_period: scan_period,
            has_base: false,
            laser: LaserPlacement {
                x: 0.0,
                y: 0.0,
                z: 1.0,
                yaw: 0.0,
            },
            // Walking pace; nothing is driven, these only bound what a command could ask.
            limits: Limits {
                max_linear: 1.5,
                max_angular: 2.0,
            },
            timeouts: Timeouts {
                laser: (10.0 * scan_period).max(0.25),
                imu: 1.0,
            },
            arm: None,
            camera: None,
            ros2: None,
        }
    }

    /// Whether the body carries an RGB-D camera (on its arm, or fixed).
    pub fn has_camera(&self) -> bool {
        self.arm.is_some() || self.camera.is_some()
    }

    /// The camera's optical frame in `base_link` when the arm's joints read `joints` (a fixed
    /// camera ignores them); None on a body with no camera.
    pub fn camera_in_base(&self, joints: [f64; 4]) -> Option<Pose3> {
        match (&self.arm, &self.camera) {
            (Some(arm), _) => Some(arm.camera_in_base(joints)),
            (None, Some(fixed)) => Some(fixed.optical_in_base()),
            (None, None) => None,
        }
    }

    /// The laser's pose on the robot in the plane.
    pub fn laser_mount(&self) -> Pose2 {
        Pose2::new(self.laser.x, self.laser.y, self.laser.yaw)
    }

    fn check(&self, file: &str) -> Result<(), FileError> {
        let bad = |key: &str, message: &str| FileError {
            file: file.to_string(),
            line: 0,
            key: key.to_string(),
            message: message.to_string(),
        };
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !positive(self.footprint_radius) {
            return Err(bad("footprint_radius", "must be a positive length (m)"));
        }
        if !positive(self.control_period) || self.control_period > 1.0 {
            return Err(bad(
                "control_period",
                "must be a positive time of at most 1 s",
            ));
        }
        if !positive(self.limits.max_linear) || !positive(self.limits.max_angular) {
            return Err(bad("limits", "speed limits must be positive"));
        }
        if !positive(self.timeouts.laser) || !positive(self.timeouts.imu) {
            return Err(bad("timeouts", "timeouts must be positive times (s)"));
        }
        let l = &self.laser;
        if ![l.x, l.y, l.z, l.yaw].iter().all(|v| v.is_finite()) {
            return Err(bad("laser", "the laser's placement must be finite numbers"));
        }
        if let Some(c) = &self.camera {
            if ![c.x, c.y, c.z, c.roll, c.pitch, c.yaw]
                .iter()
                .all(|v| v.is_finite())
            {
                return Err(bad(
                    "camera",
                    "the camera's placement must be finite numbers",
                ));
            }
            if self.arm.is_some() {
                return Err(bad(
                    "camera",
                    "a body has its camera on the arm or fixed, not both: leave one out",
                ));
            }
        }
        Ok(())
    }
}

/// The documented `robot.toml` that `agent robot-config` prints: the simulated robot's body.
pub fn documented(description: &RobotDescription) -> String {
    let mut out = String::from(
        "# The robot's body as the agent sees it (REP-103: x forward, y left, z up; metres,\n\
         # seconds, radians). Every key but has_base is required; unknown keys are\n\
         # errors.\n\
         #   name              a name for the operators\n\
         #   footprint_radius  a circle round base_link that holds the whole body (m)\n\
         #   control_period    period of the most frequent sensor, the loop's step (s)\n\
         #   has_base          false for a laser with no base (carried, pushed): map only;\n\
         #                     true when left out\n\
         #   [laser]           the scanner's mount in base_link: x, y, z (m), yaw (rad)\n\
         #   [limits]          max_linear (m/s), max_angular (rad/s) of the base\n\
         #   [timeouts]        laser, imu: how long each may go quiet before the robot stops (s)\n\
         #   [arm]             the camera arm, if any: base [x, y, z] in base_link (m), four\n\
         #                     Denavit-Hartenberg links {d, a, alpha}, camera_offset [x, y, z]\n\
         #                     on the last link (m), rest joint angles (rad)\n\
         #   [camera]          a camera fixed to the body instead of an arm: x, y, z (m),\n\
         #                     roll, pitch, yaw (rad) of its body frame (x along the lens)\n\
         #   [ros2]            on a ROS 2 robot, topics not named as usual (all optional;\n\
         #                     serve's flags win): scan, odom (\"none\": no odometry),\n\
         #                     cmd_vel, twist_stamped (true: TwistStamped), map, pose,\n\
         #                     landmarks, tf, keyframes (clouds out); imu (read only\n\
         #                     where named); color, depth (registered to colour),\n\
         #                     camera_info (read where the body has a camera),\n\
         #                     joint_states, arm_joints (four names), arm_command (where\n\
         #                     it has an arm); \"none\" leaves one out\n\n",
    );
    out.push_str(&description.to_toml());
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sense::sim::SimConfig;

    #[test]
    fn the_printed_description_reads_back_and_a_wrong_key_is_named() {
        let simulated = crate::platform::sim::describe(&SimConfig::default());
        let text = documented(&simulated);
        let back = RobotDescription::from_toml(&text, "robot.toml").unwrap();
        assert_eq!(back, simulated);
        let wrong = text.replace("footprint_radius", "footprint");
        let err = RobotDescription::from_toml(&wrong, "robot.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("robot.toml") && err.contains("footprint"),
            "{err}"
        );
        let negative = text.replace("control_period = ", "control_period = -");
        let err = RobotDescription::from_toml(&negative, "robot.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("control_period"), "{err}");
    }
}
