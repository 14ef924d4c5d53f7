//! Organised point clouds: a depth image back-projected through the pinhole model, kept in
//! image order so that neighbours in the image are neighbours in space (ALGORITHMS.md §6.1).

use crate::geom::Pose3;
use crate::sense::CameraIntrinsics;
use glam::{DVec3, Vec3};
use std::collections::HashMap;

/// Points of one depth image in the camera's optical frame (z forward, x right, y down), row
/// by row; a pixel without a depth reading holds NaN.
#[derive(Clone, Debug)]
pub struct OrganisedCloud {
    /// Image width (px).
    pub width: usize,
    /// Image height (px).
    pub height: usize,
    /// One point per pixel (m).
    pub points: Vec<Vec3>,
}

impl OrganisedCloud {
    /// Back-projects `depth` (m along the optical axis, 0 or non-finite = no reading).
    pub fn from_depth(depth: &[f32], k: &CameraIntrinsics) -> Self {
        let (width, height) = (k.width as usize, k.height as usize);
        assert_eq!(depth.len(), width * height, "depth image of the wrong size");
        let (inv_fx, inv_fy) = (1.0 / k.fx as f32, 1.0 / k.fy as f32);
        let (cx, cy) = (k.cx as f32, k.cy as f32);
        let mut points = Vec::with_capacity(depth.len());
        for v in 0..height {
            let y = (v as f32 - cy) * inv_fy;
            for u in 0..width {
                let z = depth[v * width + u];
                points.push(if z.is_finite() && z > 0.0 {
                    Vec3::new((u as f32 - cx) * inv_fx * z, y * z, z)
                } else {
                    Vec3::NAN
                });
            }
        }
        Self {
            width,
            height,
            points,
        }
    }

    /// The point at pixel (u, v), if it has one.
    pub fn at(&self, u: usize, v: usize) -> Option<Vec3> {
        let p = self.points[v * self.width + u];
        p.is_finite().then_some(p)
    }

    /// Pixels with a reading.
    pub fn valid_count(&self) -> usize {
        self.points.iter().filter(|p| p.is_finite()).count()
    }
}

/// Whether two depths (m) are on one surface: the gap allowed grows with range, as the
/// sensor's noise and the spacing of its samples do (PEAC's discontinuity test, §7.1).
pub fn continuous(za: f32, zb: f32) -> bool {
    (za - zb).abs() <= 0.04 * za.min(zb) + 0.01
}

/// Unit normals of an organised cloud (camera frame, facing the camera), from the cross product
/// of the differences to neighbours `step` pixels away; NaN where a neighbour is missing or
/// across a depth discontinuity (flying pixels at edges would give wrong normals, §6.4).
pub fn normals(cloud: &OrganisedCloud, step: usize) -> Vec<Vec3> {
    let (w, h) = (cloud.width, cloud.height);
    let mut out = vec![Vec3::NAN; w * h];
    if w <= 2 * step || h <= 2 * step {
        return out;
    }
    for v in step..h - step {
        for u in step..w - step {
            let i = v * w + u;
            let p = cloud.points[i];
            if !p.is_finite() {
                continue;
            }
            let (l, r) = (cloud.points[i - step], cloud.points[i + step]);
            let (t, b) = (cloud.points[i - step * w], cloud.points[i + step * w]);
            if !(l.is_finite() && r.is_finite() && t.is_finite() && b.is_finite()) {
                continue;
            }
            if !(continuous(l.z, r.z) && continuous(t.z, b.z)) {
                continue;
            }
            let n = (r - l).cross(b - t);
            let len = n.length();
            if len > 0.0 {
                let n = n / len;
                out[i] = if n.dot(p) > 0.0 { -n } else { n };
            }
        }
    }
    out
}

/// A coloured cloud thinned to one point per voxel (the mean of the points that fell in it),
/// for export and for the station's overview.
#[derive(Default)]
pub struct VoxelCloud {
    size: f64,
    voxels: HashMap<(i32, i32, i32), VoxelSum>,
}

#[derive(Clone, Copy, Default)]
struct VoxelSum {
    position: DVec3,
    colour: [u32; 3],
    count: u32,
}

impl VoxelCloud {
    /// An empty cloud of voxels `size` metres wide.
    pub fn new(size: f64) -> Self {
        Self {
            size,
            voxels: HashMap::new(),
        }
    }

    /// Adds a point (m, world frame) with its colour.
    pub fn add(&mut self, p: DVec3, colour: [u8; 3]) {
        let key = (
            (p.x / self.size).floor() as i32,
            (p.y / self.size).floor() as i32,
            (p.z / self.size).floor() as i32,
        );
        let v = self.voxels.entry(key).or_default();
        v.position += p;
        for (sum, c) in v.colour.iter_mut().zip(colour) {
            *sum += u32::from(c);
        }
        v.count += 1;
    }

    /// Adds every valid pixel of `cloud`, placed by `camera` (optical frame in the world).
    pub fn add_cloud(&mut self, cloud: &OrganisedCloud, rgb: &[[u8; 3]], camera: &Pose3) {
        for (p, c) in cloud.points.iter().zip(rgb) {
            if p.is_finite() {
                self.add(camera.transform_point(p.as_dvec3()), *c);
            }
        }
    }

    /// Voxels filled.
    pub fn len(&self) -> usize {
        self.voxels.len()
    }

    /// Whether none is.
    pub fn is_empty(&self) -> bool {
        self.voxels.is_empty()
    }

    /// The points, one per voxel, in a stable order (by voxel).
    pub fn points(&self) -> Vec<(DVec3, [u8; 3])> {
        let mut keys: Vec<_> = self.voxels.keys().copied().collect();
        keys.sort_unstable();
        keys.into_iter()
            .map(|k| {
                let v = self.voxels[&k];
                let n = f64::from(v.count);
                let c = v.colour.map(|s| (s / v.count) as u8);
                (v.position / n, c)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pixel_goes_back_along_its_ray_and_a_flat_wall_has_the_normal_facing_the_camera() {
        let k = CameraIntrinsics::kinect(64, 48);
        let mut depth = vec![2.0f32; k.pixel_count()];
        depth[5] = 0.0;
        let cloud = OrganisedCloud::from_depth(&depth, &k);
        assert!(cloud.at(5, 0).is_none());
        let p = cloud.at(40, 30).unwrap();
        let expected = Vec3::new(
            ((40.0 - k.cx) / k.fx * 2.0) as f32,
            ((30.0 - k.cy) / k.fy * 2.0) as f32,
            2.0,
        );
        assert!((p - expected).length() < 1e-6);
        let n = normals(&cloud, 1);
        let c = n[24 * 64 + 32];
        assert!((c - Vec3::new(0.0, 0.0, -1.0)).length() < 1e-4, "{c}");
        assert!(!n[0].is_finite(), "the border has no normal");
    }

    #[test]
    fn voxels_keep_one_mean_point_each() {
        let mut v = VoxelCloud::new(0.1);
        v.add(DVec3::new(0.01, 0.01, 0.01), [10, 20, 30]);
        v.add(DVec3::new(0.03, 0.05, 0.07), [30, 40, 50]);
        v.add(DVec3::new(0.5, 0.0, 0.0), [0, 0, 0]);
        let points = v.points();
        assert_eq!(points.len(), 2);
        assert!((points[0].0 - DVec3::new(0.02, 0.03, 0.04)).length() < 1e-12);
        assert_eq!(points[0].1, [20, 30, 40]);
    }
}
