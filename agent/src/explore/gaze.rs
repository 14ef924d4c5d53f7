//! Where the arm's camera looks while the robot explores: along the way it is about to drive and
//! down at the floor ahead, where the obstacles the laser passes over lie (low boxes, a victim
//! lying down, the first stair, the drop at a ramp's edge). A camera left to sweep the room sees
//! them only by chance before the robot is on them.

use crate::geom::{Pose2, normalize_angle};
use glam::DVec2;
use serde::{Deserialize, Serialize};

/// The camera's aim while driving (`[explorer.gaze]`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct GazeConfig {
    /// Whether the explorer aims the arm (else it keeps its own pose and sweep).
    pub enabled: bool,
    /// Shoulder, elbow and wrist angles (rad) that hold the camera high and looking down ahead.
    /// The simulated arm's 70°, −80°, −25° looks 35° down from 0.67 m: the floor from about 0.9 m
    /// ahead of the robot's centre outwards.
    pub joints: [f64; 3],
    /// The base joint turns the camera towards the waypoint up to this far (rad).
    pub max_pan: f64,
}

impl Default for GazeConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            joints: [70f64.to_radians(), -80f64.to_radians(), -25f64.to_radians()],
            max_pan: 0.9,
        }
    }
}

/// The arm's joints (base to wrist) for a robot at `pose` heading for `waypoint`: the camera
/// turned towards it, or straight ahead without one.
pub fn aim(config: &GazeConfig, pose: Pose2, waypoint: Option<DVec2>) -> [f64; 4] {
    let pan = waypoint
        .map(|w| w - pose.position())
        .filter(|d| d.length() > 1e-6)
        .map_or(0.0, |d| {
            normalize_angle(d.y.atan2(d.x) - pose.theta).clamp(-config.max_pan, config.max_pan)
        });
    let [shoulder, elbow, wrist] = config.joints;
    [pan, shoulder, elbow, wrist]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_camera_turns_towards_the_waypoint_as_far_as_it_may() {
        let config = GazeConfig::default();
        let pose = Pose2::new(1.0, 1.0, std::f64::consts::FRAC_PI_2);
        // Ahead-left by 30°: the camera turns 30° left.
        let left = DVec2::new(
            1.0 - 30f64.to_radians().sin(),
            1.0 + 30f64.to_radians().cos(),
        );
        assert!((aim(&config, pose, Some(left))[0] - 30f64.to_radians()).abs() < 1e-9);
        // Behind and to the right: as far right as it turns.
        let behind = DVec2::new(1.5, 0.0);
        assert_eq!(aim(&config, pose, Some(behind))[0], -config.max_pan);
        assert_eq!(aim(&config, pose, None)[0], 0.0);
        assert_eq!(aim(&config, pose, None)[1..], config.joints);
    }
}
