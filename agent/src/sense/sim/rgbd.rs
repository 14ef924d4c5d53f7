//! The RGB-D camera (Kinect v1 model): depth along the optical axis with noise growing with z²,
//! disparity quantisation, no return out of range or at grazing angles; colour from the surfaces'
//! textures with simple shading. Also the per-pixel surface id as ground truth.

use super::raster::{DepthBuffer, Face, FaceOwner, rasterize};
use super::texture;
use super::world::World;
use crate::geom::Pose3;
use crate::rng::Rng;
use crate::sense::{ArmState, CameraIntrinsics, RgbdFrame};
use glam::{DMat3, DVec2, DVec3};
use serde::{Deserialize, Serialize};

/// RGB-D camera parameters.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct RgbdConfig {
    /// Whether the camera runs.
    pub enabled: bool,
    /// Seconds between captured frames (keyframes, not the sensor's 30 Hz stream).
    pub period: f64,
    /// Image width (px); 640 or 320 for a Kinect.
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Focal length (px); by default 525 scaled to the width.
    pub focal_length: Option<f64>,
    /// Nearest measured depth (m).
    pub min_depth: f64,
    /// Farthest measured depth (m).
    pub max_depth: f64,
    /// Depth noise σ = k·z² (k in 1/m).
    pub noise_coefficient: f64,
    /// Projector–camera baseline for disparity quantisation (m).
    pub baseline: f64,
    /// Disparity resolution (px).
    pub disparity_step: f64,
    /// Pixels whose surface is seen more obliquely than this (rad from the normal) are invalid.
    pub grazing_limit: f64,
    /// Colour noise (8-bit levels, one standard deviation).
    pub color_noise: f64,
}

impl Default for RgbdConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            period: 2.0,
            width: 640,
            height: 480,
            focal_length: None,
            min_depth: 0.5,
            max_depth: 4.5,
            noise_coefficient: 1.6e-3,
            baseline: 0.075,
            disparity_step: 0.125,
            grazing_limit: 78f64.to_radians(),
            color_noise: 2.0,
        }
    }
}

impl RgbdConfig {
    /// The camera's intrinsics.
    pub fn intrinsics(&self) -> CameraIntrinsics {
        let mut k = CameraIntrinsics::kinect(self.width, self.height);
        if let Some(f) = self.focal_length {
            k.fx = f;
            k.fy = f;
        }
        k
    }
}

/// Direction of the light used for shading (from above, slightly sideways).
fn light() -> DVec3 {
    DVec3::new(0.35, 0.25, 1.0).normalize()
}

/// An RGB-D camera with its scratch buffers.
#[derive(Clone, Debug)]
pub struct RgbdCamera {
    config: RgbdConfig,
    intrinsics: CameraIntrinsics,
    buffer: DepthBuffer,
    /// Per pixel: the ray through it (z = 1) and its inverse length.
    rays: Vec<(DVec3, f64)>,
}

/// What the camera saw at each pixel: surface ids (0 = nothing).
pub type SurfaceIds = Vec<u32>;

impl RgbdCamera {
    /// A camera with the given configuration.
    pub fn new(config: RgbdConfig) -> Self {
        let intrinsics = config.intrinsics();
        let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
        let rays = (0..h)
            .flat_map(|v| {
                (0..w).map(move |u| {
                    let ray = DVec3::new(
                        (u as f64 - intrinsics.cx) / intrinsics.fx,
                        (v as f64 - intrinsics.cy) / intrinsics.fy,
                        1.0,
                    );
                    (ray, 1.0 / ray.length())
                })
            })
            .collect();
        Self {
            buffer: DepthBuffer::new(w, h),
            intrinsics,
            config,
            rays,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &RgbdConfig {
        &self.config
    }

    /// The intrinsics.
    pub fn intrinsics(&self) -> &CameraIntrinsics {
        &self.intrinsics
    }

    /// Renders one frame from the optical frame `camera` (in the world).
    pub fn capture(
        &mut self,
        time: f64,
        camera: &Pose3,
        arm: ArmState,
        world: &World,
        faces: &[&[Face]],
        rng: &mut Rng,
    ) -> (RgbdFrame, SurfaceIds) {
        rasterize(&mut self.buffer, camera, &self.intrinsics, 0.05, faces);
        let c = &self.config;
        let focal_baseline = self.intrinsics.fx * c.baseline;
        let cos_grazing = c.grazing_limit.cos();
        let steps_per_pixel = 1.0 / c.disparity_step;
        let light = light();
        let n = self.intrinsics.pixel_count();
        let mut depth = vec![0.0f32; n];
        let mut rgb = vec![[0u8; 3]; n];
        let mut ids = vec![0u32; n];
        let face_at = |mut index: usize| {
            for list in faces {
                if index < list.len() {
                    return &list[index];
                }
                index -= list.len();
            }
            unreachable!("face index beyond the drawn lists")
        };
        let rotation = DMat3::from_quat(camera.rotation);
        let eye = camera.translation;
        let region_bounds: Vec<(DVec2, DVec2)> = world
            .floor_regions
            .iter()
            .map(|r| {
                r.polygon.iter().fold(
                    (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY)),
                    |(lo, hi), p| (lo.min(*p), hi.max(*p)),
                )
            })
            .collect();
        for i in 0..n {
            let inv = self.buffer.inverse_depth[i];
            if inv <= 0.0 {
                // Nothing there (open sky above the arena): a dim ceiling colour, no depth.
                rgb[i] = [70, 75, 85];
                continue;
            }
            let face = face_at(self.buffer.face[i] as usize);
            let z = 1.0 / f64::from(inv);
            let (ray_cam, inverse_length) = self.rays[i];
            let ray = rotation * ray_cam;
            let point = eye + ray * z;
            ids[i] = face.id;
            let (u, v) = face.texture_coordinates(point);
            let surface = match face.owner {
                FaceOwner::Floor => {
                    let mut s = world.floor_surface;
                    let p = point.truncate();
                    let region =
                        world
                            .floor_regions
                            .iter()
                            .zip(&region_bounds)
                            .find(|(r, (lo, hi))| {
                                p.x >= lo.x
                                    && p.y >= lo.y
                                    && p.x <= hi.x
                                    && p.y <= hi.y
                                    && r.contains(p)
                            });
                    if let Some(color) = region.and_then(|(r, _)| r.color) {
                        s.color = color;
                        s.color2 = color.map(|c| c / 4 * 3);
                    }
                    s
                }
                FaceOwner::Solid(s) => world.solids[s].surface,
                FaceOwner::Person(p) => world.people[p].surface,
            };
            let base = texture::sample(&surface, u, v);
            let shade = 0.55 + 0.45 * face.normal.dot(light).max(0.0);
            // Colour noise: a triangular distribution per channel from two random bytes each.
            let bits = rng.next_u64();
            let mut channel = 0;
            rgb[i] = base.map(|value| {
                let pair = (bits >> (16 * channel)) & 0xFFFF;
                channel += 1;
                let unit = ((pair & 0xFF) + (pair >> 8)) as f64 / 255.0 - 1.0;
                let noisy = f64::from(value) * shade + c.color_noise * 2.449_489_7 * unit;
                (noisy + 0.5).clamp(0.0, 255.0) as u8
            });
            let incidence = face.normal.dot(ray).abs() * inverse_length;
            if incidence < cos_grazing {
                continue;
            }
            let noisy = z + c.noise_coefficient * z * z * rng.gaussian_fast();
            // Kinect depth comes from disparity measured in fractions of a pixel.
            // Rounded by a cast: disparities are positive, and round() is a library call.
            let disparity =
                ((focal_baseline / noisy * steps_per_pixel + 0.5) as i64) as f64 * c.disparity_step;
            let measured = focal_baseline / disparity;
            if disparity > 0.0 && (c.min_depth..=c.max_depth).contains(&measured) {
                depth[i] = measured as f32;
            }
        }
        let frame = RgbdFrame {
            time,
            intrinsics: self.intrinsics,
            depth,
            rgb,
            arm,
        };
        (frame, ids)
    }
}
