//! The laser range finder: rays cast in 3D from its mount, so a box lower than the scan plane is
//! not seen and a fixed (not levelled) scanner hits the floor on ramps, as on a real robot.

use super::scene::Scene;
use crate::geom::Pose3;
use crate::rng::Rng;
use crate::sense::LaserScan;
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
    /// Probability that a beam returns nothing.
    pub dropout: f64,
    /// Beams hitting a surface more obliquely than this (rad from the normal) return nothing.
    pub grazing_limit: f64,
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
            dropout: 0.001,
            grazing_limit: 85f64.to_radians(),
        }
    }
}

/// The figures in force once the model's defaults are applied.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LaserSpec {
    /// Field of view (rad).
    pub fov: f64,
    /// Number of beams.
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
            },
            LaserModel::Urg04lx => LaserSpec {
                fov: 240f64.to_radians(),
                beams: 683,
                range_min: 0.02,
                range_max: 5.6,
                rate_hz: 10.0,
                noise: 0.003,
                noise_per_metre: 0.005,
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
        }
    }
}

/// A laser scanner ready to scan.
#[derive(Clone, Debug)]
pub struct Laser {
    config: LaserConfig,
    spec: LaserSpec,
    bearings: Vec<(f64, f64)>,
}

impl Laser {
    /// A scanner with the given configuration.
    pub fn new(config: LaserConfig) -> Self {
        let spec = config.spec();
        let bearings = (0..spec.beams)
            .map(|i| {
                let a = -spec.fov / 2.0 + spec.fov * i as f64 / (spec.beams.max(2) - 1) as f64;
                (a.cos(), a.sin())
            })
            .collect();
        Self {
            config,
            spec,
            bearings,
        }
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

    /// One scan from the body pose `body` at `time`.
    pub fn scan(&self, time: f64, body: &Pose3, scene: &Scene, rng: &mut Rng) -> LaserScan {
        let pose = self.sensor_pose(body);
        let ax = pose.rotation * DVec3::X;
        let ay = pose.rotation * DVec3::Y;
        let s = &self.spec;
        let cos_grazing = self.config.grazing_limit.cos();
        let ranges = self
            .bearings
            .iter()
            .map(|&(c, sn)| {
                let dir = ax * c + ay * sn;
                let Some(hit) = scene.cast_ray(pose.translation, dir, s.range_max) else {
                    return s.range_max as f32;
                };
                let oblique = hit.normal.dot(dir).abs() < cos_grazing;
                if oblique || rng.chance(self.config.dropout) {
                    return s.range_max as f32;
                }
                let sigma = s.noise + s.noise_per_metre * hit.distance;
                let r = hit.distance + sigma * rng.gaussian_fast();
                if r < s.range_min {
                    0.0
                } else {
                    r.min(s.range_max) as f32
                }
            })
            .collect();
        LaserScan {
            time,
            angle_min: -s.fov / 2.0,
            angle_increment: s.fov / (s.beams.max(2) - 1) as f64,
            range_min: s.range_min,
            range_max: s.range_max,
            ranges,
        }
    }
}
