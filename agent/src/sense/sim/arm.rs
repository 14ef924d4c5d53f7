//! The 4-degree-of-freedom arm that carries the RGB-D and thermal cameras: Denavit–Hartenberg
//! kinematics, rate-limited joints with backlash, and joint encoders with offset and noise, so
//! clouds placed by the reported joints are slightly misaligned, as on the real robot.

use crate::geom::Pose3;
use crate::rng::Rng;
pub use crate::robot::arm::{ArmGeometry, DhLink};
use crate::sense::ArmState;
use serde::{Deserialize, Serialize};

/// The simulated arm: its geometry, and how its joints move and read.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ArmConfig {
    /// Position of the arm's base in `base_link` (m).
    pub base: [f64; 3],
    /// The four links, base to wrist.
    pub links: [DhLink; 4],
    /// Offset of the camera's optical centre along the last link's x, y, z (m).
    pub camera_offset: [f64; 3],
    /// Joint angles the arm holds (rad).
    pub pose: [f64; 4],
    /// Amplitude of the base joint's slow sweep (rad); 0 holds still.
    pub pan_amplitude: f64,
    /// Period of that sweep (s).
    pub pan_period: f64,
    /// Joint speed limit (rad/s).
    pub max_joint_speed: f64,
    /// Backlash of each joint's gearing (rad).
    pub backlash: f64,
    /// Encoder noise (rad, one standard deviation).
    pub encoder_noise: f64,
    /// Standard deviation of each encoder's constant offset, drawn per run (rad).
    pub encoder_offset_sigma: f64,
}

impl Default for ArmConfig {
    fn default() -> Self {
        let half_pi = std::f64::consts::FRAC_PI_2;
        Self {
            base: [0.05, 0.0, 0.30],
            links: [
                DhLink {
                    d: 0.12,
                    a: 0.0,
                    alpha: half_pi,
                },
                DhLink {
                    d: 0.0,
                    a: 0.35,
                    alpha: 0.0,
                },
                DhLink {
                    d: 0.0,
                    a: 0.30,
                    alpha: 0.0,
                },
                DhLink {
                    d: 0.0,
                    a: 0.08,
                    alpha: 0.0,
                },
            ],
            camera_offset: [0.03, 0.0, 0.0],
            pose: [
                0.0,
                70f64.to_radians(),
                -80f64.to_radians(),
                -10f64.to_radians(),
            ],
            pan_amplitude: 0.6,
            pan_period: 40.0,
            max_joint_speed: 1.0,
            backlash: 0.5f64.to_radians(),
            encoder_noise: 0.05f64.to_radians(),
            encoder_offset_sigma: 0.2f64.to_radians(),
        }
    }
}

impl ArmConfig {
    /// The arm's geometry, as the robot's description gives it to the software.
    pub fn geometry(&self) -> ArmGeometry {
        ArmGeometry {
            base: self.base,
            links: self.links,
            camera_offset: self.camera_offset,
            rest: self.pose,
        }
    }

    /// Pose of the camera's optical frame (z forward, x right, y down) in `base_link` for the
    /// joint angles `joints`.
    pub fn camera_in_base(&self, joints: [f64; 4]) -> Pose3 {
        self.geometry().camera_in_base(joints)
    }
}

/// The arm's joints as they move.
#[derive(Clone, Debug)]
pub struct Arm {
    config: ArmConfig,
    /// Joint angles commanded from outside (the explorer aiming the camera), instead of the
    /// held pose and its sweep.
    aim: Option<[f64; 4]>,
    motor: [f64; 4],
    link: [f64; 4],
    offset: [f64; 4],
}

impl Arm {
    /// The arm at its held pose, with encoder offsets drawn from `rng`.
    pub fn new(config: ArmConfig, rng: &mut Rng) -> Self {
        let offset = [0; 4].map(|_| rng.normal(config.encoder_offset_sigma));
        Self {
            aim: None,
            motor: config.pose,
            link: config.pose,
            offset,
            config,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &ArmConfig {
        &self.config
    }

    /// Drives the motors towards `target` for `dt` seconds; the links follow through backlash.
    pub fn drive_to(&mut self, target: [f64; 4], dt: f64) {
        let step = self.config.max_joint_speed * dt;
        let half = self.config.backlash / 2.0;
        for ((motor, link), goal) in self.motor.iter_mut().zip(&mut self.link).zip(target) {
            *motor += (goal - *motor).clamp(-step, step);
            // The link lags the motor by up to half the backlash on either side.
            *link = link.clamp(*motor - half, *motor + half);
        }
    }

    /// Holds the joints at `target` from now on (within the speed limit); `None` goes back to
    /// the held pose and its sweep.
    pub fn aim(&mut self, target: Option<[f64; 4]>) {
        self.aim = target;
    }

    /// Advances the arm's own motion (the aimed joints, else the held pose with its slow sweep)
    /// to `time`.
    pub fn step(&mut self, time: f64, dt: f64) {
        if let Some(target) = self.aim {
            self.drive_to(target, dt);
            return;
        }
        let mut target = self.config.pose;
        if self.config.pan_amplitude != 0.0 && self.config.pan_period > 0.0 {
            target[0] += self.config.pan_amplitude
                * (std::f64::consts::TAU * time / self.config.pan_period).sin();
        }
        self.drive_to(target, dt);
    }

    /// The true joint angles (after backlash).
    pub fn true_joints(&self) -> [f64; 4] {
        self.link
    }

    /// What the encoders report.
    pub fn read(&self, time: f64, rng: &mut Rng) -> ArmState {
        let mut joints = self.motor;
        for (j, q) in joints.iter_mut().enumerate() {
            *q += self.offset[j] + rng.normal(self.config.encoder_noise);
        }
        ArmState { time, joints }
    }

    /// The true camera pose in `base_link`.
    pub fn camera_in_base(&self) -> Pose3 {
        self.config.camera_in_base(self.link)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    #[test]
    fn forward_kinematics_matches_the_hand_computed_pose() {
        let config = ArmConfig::default();
        // Straight up from the shoulder, wrist level: x_link points up.
        let half_pi = std::f64::consts::FRAC_PI_2;
        let cam = config.camera_in_base([0.0, half_pi, -half_pi, 0.0]);
        // Shoulder at base + d1 up; upper arm 0.35 up; forearm 0.30 forward; wrist 0.08; cam 0.03.
        let expected = DVec3::new(0.05 + 0.30 + 0.08 + 0.03, 0.0, 0.30 + 0.12 + 0.35);
        assert!(
            (cam.translation - expected).length() < 1e-9,
            "{:?}",
            cam.translation
        );
        // Optical axis (z) forward, optical x to the robot's right, optical y down.
        assert!((cam.transform_vector(DVec3::Z) - DVec3::X).length() < 1e-9);
        assert!((cam.transform_vector(DVec3::X) - DVec3::NEG_Y).length() < 1e-9);
        assert!((cam.transform_vector(DVec3::Y) - DVec3::NEG_Z).length() < 1e-9);
        // Base yaw turns the whole arm about the vertical.
        let turned = config.camera_in_base([half_pi, half_pi, -half_pi, 0.0]);
        assert!((turned.transform_vector(DVec3::Z) - DVec3::Y).length() < 1e-9);
    }

    #[test]
    fn backlash_makes_the_link_lag_after_a_reversal() {
        let config = ArmConfig {
            encoder_noise: 0.0,
            encoder_offset_sigma: 0.0,
            ..ArmConfig::default()
        };
        let mut rng = Rng::new(0, "arm");
        let mut arm = Arm::new(config.clone(), &mut rng);
        let mut target = config.pose;
        target[0] = 0.3;
        for _ in 0..100 {
            arm.drive_to(target, 0.01);
        }
        let forward = arm.true_joints()[0] - arm.read(0.0, &mut rng).joints[0];
        target[0] = 0.0;
        for _ in 0..100 {
            arm.drive_to(target, 0.01);
        }
        let back = arm.true_joints()[0] - arm.read(0.0, &mut rng).joints[0];
        assert!((forward + config.backlash / 2.0).abs() < 1e-9, "{forward}");
        assert!((back - config.backlash / 2.0).abs() < 1e-9, "{back}");
    }
}
