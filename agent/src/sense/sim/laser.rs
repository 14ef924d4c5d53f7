//! The laser range finder: rays cast in 3D from its mount, so a box lower than the scan plane is
//! not seen and a fixed (not levelled) scanner hits the floor on ramps, as on a real robot.

use super::scene::Scene;
use crate::geom::Pose3;
use crate::rng::Rng;
use crate::sense::{LaserScan, Twist};
use glam::{DQuat, DVec3};
use serde::{Deserialize, Serialize};

/// Scanner models with their data-sheet figures.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum LaserModel {
    /// Hokuyo UTM-30LX: 270°, 1081 beams, 0.1–30 m, 40 Hz.
    #[default]
    Utm30lx,
    /// Hokuyo URG-04LX: 240°, 683 beams, 0.02–5.6 m, 10 Hz.
    Urg04lx,
    /// LDS-02 (TurtleBot 3 and 4's 360° lidar): 5 Hz, about 2300 samples a second (some 460 a
    /// turn, as many as the motor's speed gives), 0.16–8 m, a centimetre and more of noise,
    /// many beams without a return; its driver says `range_min` 0 and `range_max` 100.
    #[serde(rename = "lds-02")]
    Lds02,
    /// SLAMTEC RPLIDAR A2 (M8): 360° at 10 Hz, 8000 samples a second (some 800 a turn),
    /// 0.15–12 m, about 1 % of the range of noise; its driver too says 0 and 100.
    #[serde(rename = "rplidar-a2")]
    RplidarA2,
}

/// How the scanner is mounted.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum LaserMount {
    /// On a servo mount that keeps the scan plane horizontal within `level_limit`.
    #[default]
    Levelled,
    /// Rigidly on the body: the scan plane tilts with the robot.
    Fixed,
}

/// Laser parameters; unset figures come from the model.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct LaserConfig {
    /// Scanner model.
    pub model: LaserModel,
    /// Mount kind.
    pub mount: LaserMount,
    /// Largest tilt a levelled mount compensates (rad).
    pub level_limit: f64,
    /// Position of the scanner on the body, in `base_link` (m).
    pub position: [f64; 3],
    /// Field of view (rad).
    pub fov: Option<f64>,
    /// Number of beams.
    pub beams: Option<usize>,
    /// Minimum range (m).
    pub range_min: Option<f64>,
    /// Maximum range (m).
    pub range_max: Option<f64>,
    /// Scans per second.
    pub rate_hz: Option<f64>,
    /// Range noise at zero range (m, one standard deviation).
    pub noise: Option<f64>,
    /// Growth of the range noise per metre of range (m/m).
    pub noise_per_metre: Option<f64>,
    /// Probability that a beam returns nothing (the model's figure if unset).
    pub dropout: Option<f64>,
    /// Beams hitting a surface more obliquely than this (rad from the normal) return nothing.
    pub grazing_limit: f64,
    /// Whether each beam is cast from where the robot is when it is measured, over the
    /// model's turn (the model's choice if unset: the spinning 360° lidars yes; the Hokuyos,
    /// whose 270° take 19 ms, are cast at once).
    pub timed_beams: Option<bool>,
}

impl Default for LaserConfig {
    fn default() -> Self {
        Self {
            model: LaserModel::Utm30lx,
            mount: LaserMount::Levelled,
            level_limit: 20f64.to_radians(),
            position: [0.12, 0.0, 0.35],
            fov: None,
            beams: None,
            range_min: None,
            range_max: None,
            rate_hz: None,
            noise: None,
            noise_per_metre: None,
            dropout: None,
            grazing_limit: 85f64.to_radians(),
            timed_beams: None,
        }
    }
}

/// The figures in force once the model's defaults are applied.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LaserSpec {
    /// Field of view (rad).
    pub fov: f64,
    /// Number of beams (at the nominal rate, for a model whose count follows its motor).
    pub beams: usize,
    /// Minimum range (m).
    pub range_min: f64,
    /// Maximum range (m).
    pub range_max: f64,
    /// Scans per second.
    pub rate_hz: f64,
    /// Noise at zero range (m).
    pub noise: f64,
    /// Noise growth (m/m).
    pub noise_per_metre: f64,
    /// Probability that a beam returns nothing.
    pub dropout: f64,
    /// Spread of the motor's speed from turn to turn (fraction, one standard deviation): the
    /// beam count of a turn follows it, as a sampling lidar's does.
    pub rate_spread: f64,
    /// Whether the beams are cast over the turn, each from where the robot then is.
    pub timed_beams: bool,
    /// What the driver reports as `range_min` and `range_max`, where not the true limits.
    pub reported_limits: Option<(f64, f64)>,
    /// What a beam without a return reads: `range_max` (the Hokuyos as our driver gives them)
    /// or NaN.
    pub no_return_nan: bool,
}

impl LaserConfig {
    /// The model's figures with this configuration's overrides.
    pub fn spec(&self) -> LaserSpec {
        let base = match self.model {
            LaserModel::Utm30lx => LaserSpec {
                fov: 270f64.to_radians(),
                beams: 1081,
                range_min: 0.1,
                range_max: 30.0,
                rate_hz: 40.0,
                noise: 0.01,
                noise_per_metre: 0.0007,
                dropout: 0.001,
                rate_spread: 0.0,
                timed_beams: false,
                reported_limits: None,
                no_return_nan: false,
            },
            LaserModel::Urg04lx => LaserSpec {
                fov: 240f64.to_radians(),
                beams: 683,
                range_min: 0.02,
                range_max: 5.6,
                rate_hz: 10.0,
                noise: 0.003,
                noise_per_metre: 0.005,
                dropout: 0.001,
                rate_spread: 0.0,
                timed_beams: false,
                reported_limits: None,
                no_return_nan: false,
            },
            LaserModel::Lds02 => LaserSpec {
                fov: std::f64::consts::TAU,
                beams: 460,
                range_min: 0.16,
                range_max: 8.0,
                rate_hz: 5.0,
                noise: 0.01,
                noise_per_metre: 0.004,
                dropout: 0.17,
                rate_spread: 0.03,
                timed_beams: true,
                reported_limits: Some((0.0, 100.0)),
                no_return_nan: true,
            },
            LaserModel::RplidarA2 => LaserSpec {
                fov: std::f64::consts::TAU,
                beams: 800,
                range_min: 0.15,
                range_max: 12.0,
                rate_hz: 10.0,
                noise: 0.005,
                noise_per_metre: 0.004,
                dropout: 0.15,
                rate_spread: 0.03,
                timed_beams: true,
                reported_limits: Some((0.0, 100.0)),
                no_return_nan: true,
            },
        };
        LaserSpec {
            fov: self.fov.unwrap_or(base.fov),
            beams: self.beams.unwrap_or(base.beams),
            range_min: self.range_min.unwrap_or(base.range_min),
            range_max: self.range_max.unwrap_or(base.range_max),
            rate_hz: self.rate_hz.unwrap_or(base.rate_hz),
            noise: self.noise.unwrap_or(base.noise),
            noise_per_metre: self.noise_per_metre.unwrap_or(base.noise_per_metre),
            dropout: self.dropout.unwrap_or(base.dropout),
            timed_beams: self.timed_beams.unwrap_or(base.timed_beams),
            ..base
        }
    }
}

/// Whether a field of view closes the circle, beams spread over it without the last falling
/// on the first.
fn full_turn(fov: f64) -> bool {
    fov >= std::f64::consts::TAU - 1e-9
}

/// A laser scanner ready to scan.
#[derive(Clone, Debug)]
pub struct Laser {
    config: LaserConfig,
    spec: LaserSpec,
}

impl Laser {
    /// A scanner with the given configuration.
    pub fn new(config: LaserConfig) -> Self {
        let spec = config.spec();
        Self { config, spec }
    }

    /// The figures in force.
    pub fn spec(&self) -> &LaserSpec {
        &self.spec
    }

    /// The configuration.
    pub fn config(&self) -> &LaserConfig {
        &self.config
    }

    /// Pose of the scan frame in the world when the body is at `body`.
    pub fn sensor_pose(&self, body: &Pose3) -> Pose3 {
        let origin = body.transform_point(DVec3::from_array(self.config.position));
        let rotation = match self.config.mount {
            LaserMount::Fixed => body.rotation,
            LaserMount::Levelled => {
                let (roll, pitch, yaw) = body.roll_pitch_yaw();
                let residual = |a: f64| a.signum() * (a.abs() - self.config.level_limit).max(0.0);
                DQuat::from_euler(glam::EulerRot::ZYX, yaw, residual(pitch), residual(roll))
            }
        };
        Pose3 {
            translation: origin,
            rotation,
        }
    }

    /// One scan begun at `time` with the body at `body` and moving at `velocity` (body frame):
    /// a model with timed beams casts each from where the body will be when it is measured,
    /// as a spinning lidar on a moving robot does.
    pub fn scan(
        &self,
        time: f64,
        body: &Pose3,
        velocity: Twist,
        scene: &Scene,
        rng: &mut Rng,
    ) -> LaserScan {
        let s = &self.spec;
        // A sampling lidar's beams a turn follow its motor's speed.
        let rate = if s.rate_spread > 0.0 {
            s.rate_hz * (1.0 + s.rate_spread * rng.gaussian()).clamp(0.8, 1.2)
        } else {
            s.rate_hz
        };
        let beams = ((s.beams as f64 * s.rate_hz / rate).round() as usize).max(2);
        let full = full_turn(s.fov);
        let increment = if full {
            s.fov / beams as f64
        } else {
            s.fov / (beams - 1) as f64
        };
        // 360° lidars start behind (as their drivers give them, -π to π); others on the right.
        let angle_min = -s.fov / 2.0;
        let time_increment = if s.timed_beams {
            increment / std::f64::consts::TAU / rate
        } else {
            0.0
        };
        let at_once = self.sensor_pose(body);
        let cos_grazing = self.config.grazing_limit.cos();
        let no_return = if s.no_return_nan {
            f32::NAN
        } else {
            s.range_max as f32
        };
        let ranges = (0..beams)
            .map(|i| {
                let pose = if time_increment > 0.0 {
                    self.sensor_pose(&moved(body, velocity, i as f64 * time_increment))
                } else {
                    at_once
                };
                let a = if full {
                    angle_min + increment * i as f64
                } else {
                    angle_min + s.fov * i as f64 / (beams - 1) as f64
                };
                let dir = pose.rotation * DVec3::X * a.cos() + pose.rotation * DVec3::Y * a.sin();
                let Some(hit) = scene.cast_ray(pose.translation, dir, s.range_max) else {
                    return no_return;
                };
                let oblique = hit.normal.dot(dir).abs() < cos_grazing;
                if oblique || rng.chance(s.dropout) {
                    return no_return;
                }
                let sigma = s.noise + s.noise_per_metre * hit.distance;
                let r = hit.distance + sigma * rng.gaussian_fast();
                if r < s.range_min {
                    if s.no_return_nan { f32::NAN } else { 0.0 }
                } else {
                    r.min(s.range_max) as f32
                }
            })
            .collect();
        let (range_min, range_max) = s.reported_limits.unwrap_or((s.range_min, s.range_max));
        LaserScan {
            time,
            angle_min,
            angle_increment: increment,
            range_min,
            range_max,
            time_increment,
            ranges,
        }
    }
}

/// Where a body at `body` moving at `velocity` (body frame, level) is `seconds` later.
fn moved(body: &Pose3, velocity: Twist, seconds: f64) -> Pose3 {
    let turn = velocity.angular * seconds;
    let (forward, left) = if turn.abs() < 1e-9 {
        (velocity.linear * seconds, 0.0)
    } else {
        let radius = velocity.linear / velocity.angular;
        (radius * turn.sin(), radius * (1.0 - turn.cos()))
    };
    body.compose(&Pose3::from_xyz_rpy(forward, left, 0.0, 0.0, 0.0, turn))
}
