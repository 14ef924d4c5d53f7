//! The thermal camera: a low-resolution image of apparent temperature in which victims and
//! people are warm against the ambient background.

use super::raster::{DepthBuffer, Face, FaceOwner, rasterize};
use super::world::World;
use crate::geom::Pose3;
use crate::rng::Rng;
use crate::sense::{CameraIntrinsics, ThermalFrame};
use serde::{Deserialize, Serialize};

/// Thermal camera parameters.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ThermalConfig {
    /// Whether the camera runs.
    pub enabled: bool,
    /// Seconds between frames.
    pub period: f64,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Horizontal field of view (rad).
    pub horizontal_fov: f64,
    /// Temperature noise (K, one standard deviation).
    pub noise: f64,
    /// Apparent temperature of open sky or far ceiling (K).
    pub background: f64,
}

impl Default for ThermalConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            period: 0.5,
            width: 80,
            height: 60,
            horizontal_fov: 51f64.to_radians(),
            noise: 0.1,
            background: 288.0,
        }
    }
}

impl ThermalConfig {
    /// The camera's intrinsics.
    pub fn intrinsics(&self) -> CameraIntrinsics {
        let f = f64::from(self.width) / 2.0 / (self.horizontal_fov / 2.0).tan();
        CameraIntrinsics {
            width: self.width,
            height: self.height,
            fx: f,
            fy: f,
            cx: f64::from(self.width) / 2.0 - 0.5,
            cy: f64::from(self.height) / 2.0 - 0.5,
        }
    }
}

/// A thermal camera with its scratch buffer.
#[derive(Clone, Debug)]
pub struct ThermalCamera {
    config: ThermalConfig,
    intrinsics: CameraIntrinsics,
    buffer: DepthBuffer,
}

impl ThermalCamera {
    /// A camera with the given configuration.
    pub fn new(config: ThermalConfig) -> Self {
        let intrinsics = config.intrinsics();
        Self {
            buffer: DepthBuffer::new(intrinsics.width as usize, intrinsics.height as usize),
            intrinsics,
            config,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &ThermalConfig {
        &self.config
    }

    /// One frame from the optical frame `camera`.
    pub fn capture(
        &mut self,
        time: f64,
        camera: &Pose3,
        world: &World,
        faces: &[&[Face]],
        rng: &mut Rng,
    ) -> ThermalFrame {
        rasterize(&mut self.buffer, camera, &self.intrinsics, 0.05, faces);
        let all: Vec<&Face> = faces.iter().flat_map(|l| l.iter()).collect();
        let kelvin = self
            .buffer
            .face
            .iter()
            .map(|&f| {
                let t = match all.get(f as usize).map(|face| face.owner) {
                    None => self.config.background,
                    Some(FaceOwner::Floor) => world.ambient_temperature,
                    Some(FaceOwner::Solid(s)) => world.solids[s].temperature,
                    Some(FaceOwner::Person(p)) => world.people[p].temperature,
                };
                (t + rng.normal(self.config.noise)) as f32
            })
            .collect();
        ThermalFrame {
            time,
            intrinsics: self.intrinsics,
            kelvin,
        }
    }
}
