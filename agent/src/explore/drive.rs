//! The waypoint controller (ALGORITHMS §5.1, step 4): turn on the spot towards a waypoint far off
//! the heading, else drive at a speed that falls with the bearing and near the waypoint.

use crate::geom::{Pose2, normalize_angle};
use crate::sense::Twist;
use glam::DVec2;
use serde::{Deserialize, Serialize};

/// The controller's limits (`[drive]`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct DriveConfig {
    /// Top forward speed (m/s).
    pub max_linear: f64,
    /// Top turn rate (rad/s).
    pub max_angular: f64,
    /// Bearings beyond this turn on the spot (rad).
    pub turn_only: f64,
    /// Within this distance of the waypoint the speed falls in proportion (m).
    pub slow_distance: f64,
}

impl Default for DriveConfig {
    fn default() -> Self {
        Self {
            max_linear: 0.4,
            max_angular: 0.8,
            turn_only: 30f64.to_radians(),
            slow_distance: 1.0,
        }
    }
}

/// The velocity that takes a robot at `pose` towards `waypoint`.
pub fn towards(config: &DriveConfig, pose: Pose2, waypoint: DVec2) -> Twist {
    let to = waypoint - pose.position();
    let distance = to.length();
    if distance < 1e-3 {
        return Twist::ZERO;
    }
    let bearing = normalize_angle(to.y.atan2(to.x) - pose.theta);
    if bearing.abs() >= config.turn_only {
        return Twist {
            linear: 0.0,
            angular: config.max_angular * bearing.signum(),
        };
    }
    let share = 1.0 - bearing.abs() / config.turn_only;
    Twist {
        linear: config.max_linear * (distance / config.slow_distance).min(1.0) * share,
        angular: config.max_angular * bearing / config.turn_only,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turns_on_the_spot_then_drives_within_its_limits() {
        let c = DriveConfig::default();
        let behind = towards(&c, Pose2::new(0.0, 0.0, 0.0), DVec2::new(-1.0, 0.2));
        assert_eq!(behind.linear, 0.0);
        assert!(behind.angular > 0.0, "{behind:?}");
        let ahead = towards(&c, Pose2::new(0.0, 0.0, 0.0), DVec2::new(3.0, 0.1));
        assert!(ahead.linear > 0.3 && ahead.linear <= c.max_linear);
        assert!(ahead.angular > 0.0 && ahead.angular <= c.max_angular);
        let near = towards(&c, Pose2::new(0.0, 0.0, 0.0), DVec2::new(0.2, 0.0));
        assert!(near.linear < ahead.linear);
        let right = towards(&c, Pose2::new(0.0, 0.0, 0.0), DVec2::new(2.0, -0.3));
        assert!(right.angular < 0.0);
    }
}
