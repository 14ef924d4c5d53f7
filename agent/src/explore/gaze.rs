//! Where the arm's camera looks while the robot explores: along the way it is about to drive and
//! down at the floor ahead, where the obstacles the laser passes over lie (low boxes, a victim
//! lying down, the first stair, the drop at a ramp's edge). A camera left to sweep the room sees
//! them only by chance before the robot is on them; one held fixed on the way ahead never sees
//! the side of a box it passes close by, so the aim swings a little either side of the way. A
//! camera looking down sees no victim farther than a metre or two, nor one lying on a table:
//! every few swings the wrist lifts the camera to look out for them.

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
    /// The aim swings this far either side of the waypoint's bearing (rad); 0 holds it.
    pub sweep: f64,
    /// Period of a whole swing (s).
    pub sweep_period: f64,
    /// Every this many swings, one looks out instead of down (0: never).
    pub look_out_every: u32,
    /// The wrist's angle (rad) while looking out: the simulated arm's 0° looks 10° down, so
    /// the thermal camera's 39° of height takes in the floor from 2 m and a person on a bed.
    pub look_out_wrist: f64,
}

impl Default for GazeConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            joints: [70f64.to_radians(), -80f64.to_radians(), -25f64.to_radians()],
            max_pan: 0.9,
            // With the camera's 57° field of view: ±52° round the way ahead, each side seen
            // every 4 s (a metre of driving at most), within the arm's joint speed.
            sweep: 0.4,
            sweep_period: 4.0,
            look_out_every: 3,
            look_out_wrist: 0.0,
        }
    }
}

/// The arm's joints (base to wrist) at `time` (s) for a robot at `pose` heading for
/// `waypoint`: the camera turned towards it, or straight ahead without one, and swung by the
/// sweep.
pub fn aim(config: &GazeConfig, pose: Pose2, waypoint: Option<DVec2>, time: f64) -> [f64; 4] {
    let towards = waypoint
        .map(|w| w - pose.position())
        .filter(|d| d.length() > 1e-6)
        .map_or(0.0, |d| normalize_angle(d.y.atan2(d.x) - pose.theta));
    let swing = if config.sweep_period > 0.0 {
        config.sweep * (std::f64::consts::TAU * time / config.sweep_period).sin()
    } else {
        0.0
    };
    let pan = (towards + swing).clamp(-config.max_pan, config.max_pan);
    let [shoulder, elbow, mut wrist] = config.joints;
    if config.look_out_every > 0 && config.sweep_period > 0.0 {
        let swing = (time / config.sweep_period).floor() as i64;
        if swing.rem_euclid(i64::from(config.look_out_every))
            == i64::from(config.look_out_every) - 1
        {
            wrist = config.look_out_wrist;
        }
    }
    [pan, shoulder, elbow, wrist]
}

/// Half the thermal camera's horizontal field of view (rad): 25°, of the simulated camera's 50°
/// and the common 320 × 240 thermal cores'.
pub const CAMERA_HALF_VIEW: f64 = 0.436;

/// How far beyond the base joint's reach (rad) a target is still in view with the camera turned
/// as far as it goes: the camera's half field of view, less 10° so that a figure there is not
/// cut by the image's edge.
const SEEN_BEYOND_PAN: f64 = CAMERA_HALF_VIEW - 0.175;

/// The arm's joints that turn the camera, looking out, to `target` (m, map frame) from a robot
/// at `pose`; `None` where the camera cannot be turned to have it in view.
pub fn aim_at(config: &GazeConfig, pose: Pose2, target: DVec2) -> Option<[f64; 4]> {
    let d = target - pose.position();
    if d.length() < 1e-6 {
        return None;
    }
    let bearing = normalize_angle(d.y.atan2(d.x) - pose.theta);
    let [shoulder, elbow, _] = config.joints;
    let pan = bearing.clamp(-config.max_pan, config.max_pan);
    ((bearing - pan).abs() <= SEEN_BEYOND_PAN).then_some([
        pan,
        shoulder,
        elbow,
        config.look_out_wrist,
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_camera_turns_towards_the_waypoint_as_far_as_it_may() {
        let config = GazeConfig {
            sweep: 0.0,
            look_out_every: 0,
            ..GazeConfig::default()
        };
        let pose = Pose2::new(1.0, 1.0, std::f64::consts::FRAC_PI_2);
        // Ahead-left by 30°: the camera turns 30° left.
        let left = DVec2::new(
            1.0 - 30f64.to_radians().sin(),
            1.0 + 30f64.to_radians().cos(),
        );
        assert!((aim(&config, pose, Some(left), 0.0)[0] - 30f64.to_radians()).abs() < 1e-9);
        // Behind and to the right: as far right as it turns.
        let behind = DVec2::new(1.5, 0.0);
        assert_eq!(aim(&config, pose, Some(behind), 0.0)[0], -config.max_pan);
        assert_eq!(aim(&config, pose, None, 0.0)[0], 0.0);
        assert_eq!(aim(&config, pose, None, 0.0)[1..], config.joints);
    }

    #[test]
    fn the_camera_looks_out_at_a_target_within_reach_and_not_beyond() {
        let config = GazeConfig::default();
        let pose = Pose2::new(1.0, 1.0, std::f64::consts::FRAC_PI_2);
        // 2 m ahead and 2 m right: 45° right.
        let joints = aim_at(&config, pose, DVec2::new(3.0, 3.0)).expect("within reach");
        assert!(
            (joints[0] + std::f64::consts::FRAC_PI_4).abs() < 1e-9,
            "{joints:?}"
        );
        assert_eq!(joints[3], config.look_out_wrist);
        assert_eq!(joints[1..3], config.joints[..2]);
        // A little beyond the base joint's reach: turned as far as it goes, still in view.
        let past = config.max_pan + 0.2;
        let aside = DVec2::new(1.0 + past.sin() * 2.0, 1.0 + past.cos() * 2.0);
        let joints = aim_at(&config, pose, aside).expect("in view at the joint's limit");
        assert!((joints[0] + config.max_pan).abs() < 1e-9, "{joints:?}");
        // Behind: the camera cannot be turned to it.
        assert_eq!(aim_at(&config, pose, DVec2::new(1.0, -1.0)), None);
    }

    #[test]
    fn the_aim_swings_either_side_of_the_way_ahead() {
        let config = GazeConfig::default();
        let pose = Pose2::new(0.0, 0.0, 0.0);
        let ahead = Some(DVec2::new(2.0, 0.0));
        let quarter = config.sweep_period / 4.0;
        let left = aim(&config, pose, ahead, quarter)[0];
        let right = aim(&config, pose, ahead, 3.0 * quarter)[0];
        assert!((left - config.sweep).abs() < 1e-9, "{left}");
        assert!((right + config.sweep).abs() < 1e-9, "{right}");
        // Down for two swings, out for the third.
        let period = config.sweep_period;
        assert_eq!(aim(&config, pose, ahead, 0.5 * period)[3], config.joints[2]);
        assert_eq!(aim(&config, pose, ahead, 1.5 * period)[3], config.joints[2]);
        assert_eq!(
            aim(&config, pose, ahead, 2.5 * period)[3],
            config.look_out_wrist
        );
        assert_eq!(aim(&config, pose, ahead, 3.5 * period)[3], config.joints[2]);
        // Never past the joint's reach, even swung beyond it.
        let aside = Some(DVec2::new(0.0, 2.0));
        assert_eq!(aim(&config, pose, aside, quarter)[0], config.max_pan);
    }
}
