//! A skid-steer (tracked or four-wheeled) base: velocity limits, acceleration limits, track slip
//! that grows on slippery floor and uphill, the full 3D pose taken from the terrain under it, and
//! collisions that stop it (never pass through) and are counted.

use super::scene::{Scene, SupportPlane};
use super::world::{SolidKind, TopPlane, World};
use crate::geom::{Pose2, Pose3, normalize_angle};
use crate::rng::Rng;
use crate::sense::Twist;
use glam::DVec2;
use serde::{Deserialize, Serialize};

/// Clearance (m) the robot must regain before a new contact counts as a new collision.
const CONTACT_MARGIN: f64 = 0.02;

/// The robot's body and drive.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// Top forward speed (m/s).
    pub max_linear_speed: f64,
    /// Top turn rate (rad/s).
    pub max_angular_speed: f64,
    /// Forward acceleration limit (m/s²).
    pub max_linear_acceleration: f64,
    /// Turn acceleration limit (rad/s²).
    pub max_angular_acceleration: f64,
    /// Radius of the circle that holds the footprint (m).
    pub footprint_radius: f64,
    /// Height of the body (m): it drives under anything higher.
    pub height: f64,
    /// Distance between the left and right tracks (m).
    pub track_width: f64,
    /// Highest edge it climbs (m).
    pub max_step_height: f64,
    /// Steepest ramp a world may hold for this robot (rad); steeper ramps are refused at load.
    pub max_climb_slope: f64,
    /// How the tracks slip.
    pub slip: SlipConfig,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            max_linear_speed: 0.5,
            max_angular_speed: 1.5,
            max_linear_acceleration: 1.0,
            max_angular_acceleration: 3.0,
            footprint_radius: 0.3,
            height: 0.45,
            track_width: 0.42,
            max_step_height: 0.08,
            max_climb_slope: 25f64.to_radians(),
            slip: SlipConfig::default(),
        }
    }
}

/// Track slip: how far the body's motion falls short of, or strays from, what the tracks turned.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SlipConfig {
    /// Fraction of track travel lost on dry floor.
    pub dry_longitudinal: f64,
    /// Extra fraction lost per unit of the floor's slip factor.
    pub slippery_longitudinal: f64,
    /// Extra fraction lost per unit of sin(uphill slope).
    pub uphill_longitudinal: f64,
    /// Relative error of the turn rate on dry floor (skid-steer turns are never exact).
    pub dry_rotational: f64,
    /// Standard deviation of the relative turn-rate error per unit of slip factor.
    pub slippery_rotational: f64,
    /// Standard deviation of the random part of the slip (fraction), on dry floor.
    pub noise: f64,
    /// Correlation time of the random slip (s).
    pub correlation_time: f64,
    /// Sideways slide downhill per unit of sin(roll), as a fraction of the forward speed.
    pub side_slide: f64,
}

impl Default for SlipConfig {
    fn default() -> Self {
        Self {
            dry_longitudinal: 0.03,
            slippery_longitudinal: 0.5,
            uphill_longitudinal: 0.6,
            dry_rotational: -0.04,
            slippery_rotational: 0.35,
            noise: 0.04,
            correlation_time: 0.8,
            side_slide: 0.5,
        }
    }
}

/// The robot's true state.
#[derive(Clone, Debug)]
pub struct Robot {
    config: RobotConfig,
    pose: Pose2,
    z: f64,
    roll: f64,
    pitch: f64,
    support: SupportPlane,
    linear: f64,
    angular: f64,
    slip_state: [f64; 2],
    in_contact: bool,
    collisions: u64,
    /// Times something moving (a person) ran into the robot while it stood (turning on the
    /// spot at most): not the robot's collisions.
    struck: u64,
    struck_now: bool,
    distance: f64,
}

/// What the tracks did during one physics step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrackMotion {
    /// Left track surface speed (m/s).
    pub left: f64,
    /// Right track surface speed (m/s).
    pub right: f64,
    /// True turn rate of the body (rad/s), for the gyro.
    pub body_yaw_rate: f64,
}

impl Robot {
    /// The robot at the world's start pose, at rest.
    pub fn new(config: RobotConfig, world: &World, scene: &Scene) -> Self {
        let mut robot = Self {
            config,
            pose: world.start,
            z: 0.0,
            roll: 0.0,
            pitch: 0.0,
            support: TopPlane::flat(0.0),
            linear: 0.0,
            angular: 0.0,
            slip_state: [0.0; 2],
            in_contact: false,
            collisions: 0,
            struck: 0,
            struck_now: false,
            distance: 0.0,
        };
        robot.support = TopPlane::flat(
            scene.ground_height(world.start.position(), robot.config.max_step_height),
        );
        let (z, roll, pitch, support) = rest_on(scene, world.start, &robot.support, &robot.config);
        robot.z = z;
        robot.roll = roll;
        robot.pitch = pitch;
        robot.support = support;
        robot
    }

    /// The configuration.
    pub fn config(&self) -> &RobotConfig {
        &self.config
    }

    /// The true planar pose.
    pub fn pose2(&self) -> Pose2 {
        self.pose
    }

    /// The true 3D pose of `base_link` (on the ground, at the body's centre).
    pub fn pose3(&self) -> Pose3 {
        Pose3::from_xyz_rpy(
            self.pose.x,
            self.pose.y,
            self.z,
            self.roll,
            self.pitch,
            self.pose.theta,
        )
    }

    /// True roll and pitch (rad).
    pub fn attitude(&self) -> (f64, f64) {
        (self.roll, self.pitch)
    }

    /// The body's current velocity (after limits).
    pub fn velocity(&self) -> Twist {
        Twist {
            linear: self.linear,
            angular: self.angular,
        }
    }

    /// Number of collisions so far (each contact counts once).
    pub fn collisions(&self) -> u64 {
        self.collisions
    }

    /// Times something moving ran into the robot while it stood or turned on the spot.
    pub fn struck(&self) -> u64 {
        self.struck
    }

    /// Whether the robot is pressed against an obstacle now.
    pub fn in_contact(&self) -> bool {
        self.in_contact
    }

    /// True distance driven (m).
    pub fn distance(&self) -> f64 {
        self.distance
    }

    /// Advances the robot by `dt` seconds under `command`; returns what the tracks did.
    pub fn step(
        &mut self,
        dt: f64,
        command: Twist,
        world: &World,
        scene: &Scene,
        rng: &mut Rng,
    ) -> TrackMotion {
        let c = &self.config;
        let target_v = command
            .linear
            .clamp(-c.max_linear_speed, c.max_linear_speed);
        let target_w = command
            .angular
            .clamp(-c.max_angular_speed, c.max_angular_speed);
        let dv = c.max_linear_acceleration * dt;
        let dw = c.max_angular_acceleration * dt;
        self.linear += (target_v - self.linear).clamp(-dv, dv);
        self.angular += (target_w - self.angular).clamp(-dw, dw);
        let (v, w) = (self.linear, self.angular);
        let half_track = c.track_width / 2.0;
        let tracks = TrackMotion {
            left: v - w * half_track,
            right: v + w * half_track,
            body_yaw_rate: 0.0,
        };

        // Random slip as two unit Ornstein–Uhlenbeck processes.
        let decay = (-dt / c.slip.correlation_time.max(1e-3)).exp();
        let kick = (1.0 - decay * decay).sqrt();
        for state in &mut self.slip_state {
            *state = decay * *state + kick * rng.gaussian();
        }
        let slip = world.slip_at(self.pose.position());
        let s = &c.slip;
        let uphill = (-self.pitch * v.signum()).sin().max(0.0);
        let longitudinal = (s.dry_longitudinal
            + s.slippery_longitudinal * slip
            + s.uphill_longitudinal * uphill
            + s.noise * (1.0 + 4.0 * slip) * self.slip_state[0])
            .clamp(0.0, 0.95);
        let rotation_factor =
            1.0 + s.dry_rotational + (s.noise + s.slippery_rotational * slip) * self.slip_state[1];
        let v_body = v * (1.0 - longitudinal);
        let w_body = w * rotation_factor;
        let v_side = -s.side_slide * self.roll.sin() * v.abs();

        let mid = self.pose.theta + 0.5 * w_body * dt;
        let (sn, cs) = mid.sin_cos();
        let candidate = Pose2::new(
            self.pose.x + (v_body * cs - v_side * sn) * dt,
            self.pose.y + (v_body * sn + v_side * cs) * dt,
            normalize_angle(self.pose.theta + w_body * dt),
        );
        let (z, roll, pitch, support) = rest_on(scene, candidate, &self.support, &self.config);
        // A body already pressed into an obstacle (a person walked into it, it slid off a step)
        // may move so as to come out of it, never farther in.
        let depth = |at: DVec2, support: &SupportPlane| {
            scene
                .footprint_contact(at, c.footprint_radius, support, &self.config)
                .map_or(0.0, |(_, d)| d)
        };
        let into = depth(candidate.position(), &support);
        // Turning on the spot sweeps nothing new with a round footprint: what overlaps a robot
        // that does not travel came to it.
        let travels = candidate.position().distance(self.pose.position()) > 1e-12;
        if !travels {
            if into > 0.0 && !self.struck_now {
                self.struck += 1;
            }
            self.struck_now = into > 0.0;
        }
        let blocked =
            travels && into > 0.0 && into >= depth(self.pose.position(), &self.support) - 1e-6;
        if blocked {
            if !self.in_contact {
                self.collisions += 1;
            }
            self.in_contact = true;
            // The body stops dead against the obstacle, but the round footprint can still turn
            // on the spot: keep the turn so that a driver can steer away.
            self.linear = 0.0;
            self.pose.theta = normalize_angle(self.pose.theta + w_body * dt);
            return TrackMotion {
                left: -w * half_track,
                right: w * half_track,
                body_yaw_rate: w_body,
            };
        }
        if self.in_contact {
            // Contact ends only once the robot has backed off, so that pressing on against an
            // obstacle (or an edge) counts as one collision: it lasts while a little farther on
            // along the way it drives would be blocked.
            let ahead = candidate.position()
                + DVec2::from_angle(candidate.theta) * (CONTACT_MARGIN * v.signum());
            let probe = Pose2::new(ahead.x, ahead.y, candidate.theta);
            let (_, _, _, probe_support) = rest_on(scene, probe, &support, &self.config);
            self.in_contact = depth(ahead, &probe_support) > 0.0;
        }
        self.distance += (candidate.position() - self.pose.position()).length();
        self.pose = candidate;
        self.z = z;
        self.roll = roll;
        self.pitch = pitch;
        self.support = support;
        TrackMotion {
            body_yaw_rate: w_body,
            ..tracks
        }
    }

    /// Whether the footprint at the current pose touches an obstacle of this kind or any.
    pub fn obstacle_here(&self, scene: &Scene) -> Option<SolidKind> {
        scene.footprint_obstacle(
            self.pose.position(),
            self.config.footprint_radius,
            &self.support,
            &self.config,
        )
    }
}

/// Height, roll, pitch and support plane of a body resting at `pose`, coming from `previous`
/// (only surfaces within a step of where it was can carry it).
pub fn rest_on(
    scene: &Scene,
    pose: Pose2,
    previous: &SupportPlane,
    config: &RobotConfig,
) -> (f64, f64, f64, SupportPlane) {
    let a = 0.8 * config.footprint_radius;
    let sample = |dx: f64, dy: f64| {
        let p = pose.transform_point(DVec2::new(dx, dy));
        scene.ground_height(p, previous.height_at(p) + config.max_step_height)
    };
    // A side hanging over a drop (the edge of a ramp or platform) rests on nothing: the body
    // lies on the surface under its centre, continued from the opposite side.
    let centre = sample(0.0, 0.0);
    let rest = |near: f64, far: f64| {
        let drop = |h: f64| h < centre - config.max_step_height;
        match (drop(near), drop(far)) {
            (false, false) => (near, far),
            (true, false) => (2.0 * centre - far, far),
            (false, true) => (near, 2.0 * centre - near),
            (true, true) => (centre, centre),
        }
    };
    let (front, back) = rest(sample(a, 0.0), sample(-a, 0.0));
    let (left, right) = rest(sample(0.0, a), sample(0.0, -a));
    let z = (front + back + left + right) / 4.0;
    let gx = (front - back) / (2.0 * a);
    let gy = (left - right) / (2.0 * a);
    let (s, c) = pose.theta.sin_cos();
    let world_g = DVec2::new(c * gx - s * gy, s * gx + c * gy);
    let support = TopPlane {
        z0: z - world_g.dot(pose.position()),
        gx: world_g.x,
        gy: world_g.y,
    };
    // With R = Rz·Ry·Rx the body's z axis is the surface normal (−gx, −gy, 1) for this roll.
    (z, (gy / (1.0 + gx * gx).sqrt()).atan(), -gx.atan(), support)
}
