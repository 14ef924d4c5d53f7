//! Planar segmentation of an organised cloud by agglomerative hierarchical clustering (PEAC,
//! Feng, Taguchi & Kamat 2014; ALGORITHMS.md §7.1): the image is cut into blocks, blocks that
//! are planes become the nodes of a graph, the node that fits its plane best is merged with the
//! neighbour that keeps the fit best until no merge stays within the sensor's noise, and the
//! planes so found are grown pixel by pixel into the rest of the image.

use super::cloud::{OrganisedCloud, continuous};
use super::hull::{plane_hull, polygon_area_3d};
use super::stats::{PlaneFit, PlaneStats};
use crate::geom::Pose3;
use crate::sense::CameraIntrinsics;
use glam::{DVec3, Vec3};
use serde::{Deserialize, Serialize};
use std::cmp::Reverse;
use std::collections::{BinaryHeap, VecDeque};

/// Segmentation parameters; the noise model is the Kinect's (σ = k·z², Khoshelham & Elberink
/// 2012), and every threshold in metres follows from it.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SegmentConfig {
    /// Block side (px).
    pub block: usize,
    /// Depth noise σ(z) = k·z² (k in 1/m).
    pub noise_coefficient: f64,
    /// Noise floor added to σ when accepting a block (m).
    pub block_tolerance: f64,
    /// Noise floor added to σ when merging (m).
    pub merge_tolerance: f64,
    /// Largest angle between neighbouring blocks' normals that may join, near (rad).
    pub near_angle: f64,
    /// ... and far, growing linearly with depth in between (rad).
    pub far_angle: f64,
    /// Depths at which those hold (m).
    pub near_depth: f64,
    /// (m)
    pub far_depth: f64,
    /// Largest angle between two nodes' normals for a merge (rad).
    pub merge_angle: f64,
    /// A plane needs at least this share of the image's pixels.
    pub min_support: f64,
    /// Pixels join a plane when within this many noise widths of it.
    pub grow_sigmas: f64,
}

impl Default for SegmentConfig {
    fn default() -> Self {
        Self {
            block: 10,
            noise_coefficient: 1.6e-3,
            block_tolerance: 0.005,
            merge_tolerance: 0.008,
            near_angle: 15f64.to_radians(),
            far_angle: 90f64.to_radians(),
            near_depth: 0.5,
            far_depth: 4.0,
            merge_angle: 60f64.to_radians(),
            min_support: 0.002,
            grow_sigmas: 2.5,
        }
    }
}

impl SegmentConfig {
    /// Noise width at depth z for accepting blocks (m).
    fn block_sigma(&self, z: f64) -> f64 {
        self.noise_coefficient * z * z + self.block_tolerance
    }

    /// Noise width at depth z for merging and growing (m).
    fn merge_sigma(&self, z: f64) -> f64 {
        self.noise_coefficient * z * z + self.merge_tolerance
    }

    fn init_angle(&self, z: f64) -> f64 {
        let t = ((z - self.near_depth) / (self.far_depth - self.near_depth)).clamp(0.0, 1.0);
        self.near_angle + t * (self.far_angle - self.near_angle)
    }
}

/// One plane found in a frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    /// Unit normal, facing the camera.
    pub normal: DVec3,
    /// Points p of the plane satisfy normal · p = offset (m).
    pub offset: f64,
    /// Centroid of the inliers (m).
    pub centroid: DVec3,
    /// Inlier pixels.
    pub pixels: usize,
    /// Root mean square distance of the inliers to the plane (m).
    pub rms: f64,
    /// Convex hull of the inliers on the plane, in order.
    pub hull: Vec<DVec3>,
    /// Surface covered by the inliers (m²).
    pub area: f64,
    /// Mean colour of the inliers.
    pub colour: [u8; 3],
    /// Whether it runs out of the top of the image (it is taller than seen).
    pub reaches_top: bool,
}

impl Segment {
    /// The same plane in another frame: `pose` maps this frame's points into it.
    pub fn transformed(&self, pose: &Pose3) -> Self {
        let normal = pose.transform_vector(self.normal);
        let centroid = pose.transform_point(self.centroid);
        Self {
            normal,
            offset: normal.dot(centroid),
            centroid,
            hull: self.hull.iter().map(|p| pose.transform_point(*p)).collect(),
            ..self.clone()
        }
    }

    /// Area of the convex hull (m²).
    pub fn hull_area(&self) -> f64 {
        polygon_area_3d(&self.hull)
    }
}

/// The planes of one frame and which pixel belongs to which.
#[derive(Clone, Debug)]
pub struct Segmentation {
    /// Planes, largest first.
    pub planes: Vec<Segment>,
    /// Per pixel: 0 for none, k + 1 for `planes[k]`.
    pub labels: Vec<u16>,
}

const NONE: u32 = u32::MAX;

struct Node {
    stats: PlaneStats,
    fit: PlaneFit,
    neighbours: Vec<u32>,
    alive: bool,
}

fn key(mse: f64) -> Reverse<u64> {
    // Non-negative floats order as their bits.
    Reverse(mse.max(0.0).to_bits())
}

/// Finds the planes of `cloud` (camera frame) with colours `rgb`.
pub fn segment(
    cloud: &OrganisedCloud,
    rgb: &[[u8; 3]],
    k: &CameraIntrinsics,
    config: &SegmentConfig,
) -> Segmentation {
    let (w, h) = (cloud.width, cloud.height);
    let b = config.block.max(2);
    let (bw, bh) = (w / b, h / b);
    // 1. Blocks that are planes become nodes.
    let mut nodes: Vec<Node> = Vec::with_capacity(bw * bh);
    let mut block_node = vec![NONE; bw * bh];
    for by in 0..bh {
        for bx in 0..bw {
            if let Some(stats) = block_stats(cloud, bx * b, by * b, b)
                && let Some(fit) = stats.fit()
                && fit.mse.sqrt() < config.block_sigma(fit.centroid.z)
            {
                block_node[by * bw + bx] = nodes.len() as u32;
                nodes.push(Node {
                    stats,
                    fit,
                    neighbours: Vec::with_capacity(4),
                    alive: true,
                });
            }
        }
    }
    for by in 0..bh {
        for bx in 0..bw {
            let a = block_node[by * bw + bx];
            if a == NONE {
                continue;
            }
            for (nx, ny) in [(bx + 1, by), (bx, by + 1)] {
                if nx >= bw || ny >= bh {
                    continue;
                }
                let c = block_node[ny * bw + nx];
                if c == NONE {
                    continue;
                }
                let (fa, fc) = (&nodes[a as usize].fit, &nodes[c as usize].fit);
                let z = fa.centroid.z.min(fc.centroid.z);
                if fa.normal.dot(fc.normal).abs() >= config.init_angle(z).cos() {
                    nodes[a as usize].neighbours.push(c);
                    nodes[c as usize].neighbours.push(a);
                }
            }
        }
    }
    // 2. Agglomerative clustering.
    let mut parent: Vec<u32> = (0..nodes.len() as u32).collect();
    let mut heap: BinaryHeap<(Reverse<u64>, u32)> = nodes
        .iter()
        .enumerate()
        .map(|(i, n)| (key(n.fit.mse), i as u32))
        .collect();
    let cos_merge = config.merge_angle.cos();
    let mut finals: Vec<u32> = Vec::new();
    while let Some((_, v)) = heap.pop() {
        let vi = v as usize;
        if !nodes[vi].alive {
            continue;
        }
        let mut best: Option<(u32, PlaneStats, PlaneFit)> = None;
        for &u in &nodes[vi].neighbours {
            let un = &nodes[u as usize];
            if nodes[vi].fit.normal.dot(un.fit.normal).abs() < cos_merge {
                continue;
            }
            let stats = nodes[vi].stats.merged(&un.stats);
            if let Some(fit) = stats.fit()
                && best.as_ref().is_none_or(|(_, _, f)| fit.mse < f.mse)
            {
                best = Some((u, stats, fit));
            }
        }
        match best {
            Some((u, stats, fit)) if fit.mse.sqrt() < config.merge_sigma(fit.centroid.z) => {
                let wi = nodes.len() as u32;
                let mut neighbours: Vec<u32> = nodes[vi]
                    .neighbours
                    .iter()
                    .chain(&nodes[u as usize].neighbours)
                    .copied()
                    .filter(|&x| x != v && x != u)
                    .collect();
                neighbours.sort_unstable();
                neighbours.dedup();
                for &x in &neighbours {
                    let list = &mut nodes[x as usize].neighbours;
                    list.retain(|&y| y != v && y != u);
                    list.push(wi);
                }
                nodes[vi].alive = false;
                nodes[u as usize].alive = false;
                parent[vi] = wi;
                parent[u as usize] = wi;
                parent.push(wi);
                heap.push((key(fit.mse), wi));
                nodes.push(Node {
                    stats,
                    fit,
                    neighbours,
                    alive: true,
                });
            }
            _ => {
                nodes[vi].alive = false;
                for x in std::mem::take(&mut nodes[vi].neighbours) {
                    nodes[x as usize].neighbours.retain(|&y| y != v);
                }
                finals.push(v);
            }
        }
    }
    let min_pixels = ((w * h) as f64 * config.min_support).max(3.0);
    // Only final nodes large enough at block level are planes to grow: tiny ones are noise.
    let mut plane_of_final = vec![NONE; nodes.len()];
    let mut fits: Vec<PlaneFit> = Vec::new();
    for &f in &finals {
        if nodes[f as usize].stats.count >= min_pixels / 2.0 {
            plane_of_final[f as usize] = fits.len() as u32;
            fits.push(nodes[f as usize].fit);
        }
    }
    let root = |mut i: u32| {
        while parent[i as usize] != i {
            i = parent[i as usize];
        }
        i
    };
    let mut block_plane = vec![NONE; bw * bh];
    for (i, &n) in block_node.iter().enumerate() {
        if n != NONE {
            block_plane[i] = plane_of_final[root(n) as usize];
        }
    }
    // 3. Refinement: blocks inside a plane keep their pixels; its border blocks are eroded and
    // every free pixel is grown into from the planes' pixels.
    let mut labels = vec![NONE; w * h];
    for by in 0..bh {
        for bx in 0..bw {
            let p = block_plane[by * bw + bx];
            if p == NONE {
                continue;
            }
            let interior = [(0i64, 1i64), (0, -1), (1, 0), (-1, 0)]
                .iter()
                .all(|&(dx, dy)| {
                    let (nx, ny) = (bx as i64 + dx, by as i64 + dy);
                    nx < 0
                        || ny < 0
                        || nx >= bw as i64
                        || ny >= bh as i64
                        || block_plane[ny as usize * bw + nx as usize] == p
                });
            if interior {
                for v in by * b..(by + 1) * b {
                    labels[v * w + bx * b..v * w + (bx + 1) * b].fill(p);
                }
            }
        }
    }
    grow(cloud, &mut labels, &fits, config);
    // Refit every plane to its pixels, then keep those with enough support.
    let mut stats = vec![PlaneStats::default(); fits.len()];
    let mut colours = vec![[0u64; 3]; fits.len()];
    for (i, &l) in labels.iter().enumerate() {
        if l != NONE {
            stats[l as usize].push(cloud.points[i].as_dvec3());
            for (s, c) in colours[l as usize].iter_mut().zip(rgb[i]) {
                *s += u64::from(c);
            }
        }
    }
    let mut order: Vec<usize> = (0..fits.len())
        .filter(|&p| stats[p].count >= min_pixels && stats[p].fit().is_some())
        .collect();
    order.sort_by(|&a, &b| stats[b].count.total_cmp(&stats[a].count));
    order.truncate(u16::MAX as usize - 1);
    let mut relabel = vec![0u16; fits.len()];
    for (new, &old) in order.iter().enumerate() {
        relabel[old] = (new + 1) as u16;
    }
    let labels: Vec<u16> = labels
        .iter()
        .map(|&l| if l == NONE { 0 } else { relabel[l as usize] })
        .collect();
    let fitted: Vec<(PlaneFit, f64, [u8; 3])> = order
        .iter()
        .map(|&old| {
            let count = stats[old].count;
            let fit = stats[old].fit().expect("kept planes have a fit");
            (fit, count, colours[old].map(|s| (s as f64 / count) as u8))
        })
        .collect();
    let planes = describe(cloud, &labels, &fitted, k);
    Segmentation { planes, labels }
}

/// Statistics of the block at (x0, y0), or None if it has a hole or a depth discontinuity.
fn block_stats(cloud: &OrganisedCloud, x0: usize, y0: usize, b: usize) -> Option<PlaneStats> {
    let w = cloud.width;
    let mut stats = PlaneStats::default();
    for v in y0..y0 + b {
        let row = &cloud.points[v * w + x0..v * w + x0 + b];
        for (i, p) in row.iter().enumerate() {
            if !p.is_finite() {
                return None;
            }
            if i + 1 < b && !continuous(p.z, row[i + 1].z) {
                return None;
            }
            if v + 1 < y0 + b && !continuous(p.z, cloud.points[(v + 1) * w + x0 + i].z) {
                return None;
            }
            stats.push(p.as_dvec3());
        }
    }
    Some(stats)
}

/// Grows the labelled pixels into free ones, breadth first from every labelled pixel: a free
/// pixel joins the plane that reaches it if it is near that plane and continuous with the pixel
/// it was reached from; a grown pixel that another plane reaches goes to the nearer of the two.
fn grow(cloud: &OrganisedCloud, labels: &mut [u32], fits: &[PlaneFit], config: &SegmentConfig) {
    let (w, h) = (cloud.width, cloud.height);
    let normals: Vec<(Vec3, f32)> = fits
        .iter()
        .map(|f| (f.normal.as_vec3(), f.normal.dot(f.centroid) as f32))
        .collect();
    // Distance of each grown pixel to its plane; −1 for the blocks' pixels, which stay.
    let mut distance: Vec<f32> = labels
        .iter()
        .map(|&l| if l == NONE { f32::INFINITY } else { -1.0 })
        .collect();
    let mut queue: VecDeque<u32> = VecDeque::new();
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            if labels[i] == NONE {
                continue;
            }
            let free_neighbour = (u > 0 && labels[i - 1] == NONE)
                || (u + 1 < w && labels[i + 1] == NONE)
                || (v > 0 && labels[i - w] == NONE)
                || (v + 1 < h && labels[i + w] == NONE);
            if free_neighbour {
                queue.push_back(i as u32);
            }
        }
    }
    let k = config.noise_coefficient as f32;
    let tolerance = config.merge_tolerance as f32;
    let sigmas = config.grow_sigmas as f32;
    while let Some(i) = queue.pop_front() {
        let i = i as usize;
        let plane = labels[i];
        let from = cloud.points[i];
        let (n, d) = normals[plane as usize];
        let (u, v) = (i % w, i / w);
        let mut visit = |j: usize| {
            if labels[j] == plane {
                return;
            }
            let p = cloud.points[j];
            if !p.is_finite() || !continuous(from.z, p.z) {
                return;
            }
            let off = (n.dot(p) - d).abs();
            if off <= sigmas * (k * p.z * p.z + tolerance) && off < distance[j] {
                labels[j] = plane;
                distance[j] = off;
                queue.push_back(j as u32);
            }
        };
        if u > 0 {
            visit(i - 1);
        }
        if u + 1 < w {
            visit(i + 1);
        }
        if v > 0 {
            visit(i - w);
        }
        if v + 1 < h {
            visit(i + w);
        }
    }
}

/// The planes labelled 1, 2, ... in one pass over the image: each oriented to face the
/// camera, its hull from its border pixels, its area from its pixels' footprints.
fn describe(
    cloud: &OrganisedCloud,
    labels: &[u16],
    fitted: &[(PlaneFit, f64, [u8; 3])],
    k: &CameraIntrinsics,
) -> Vec<Segment> {
    let (w, h) = (cloud.width, cloud.height);
    // The camera sits at the origin: each normal points from its plane towards it.
    let normals: Vec<DVec3> = fitted
        .iter()
        .map(|(fit, _, _)| {
            if fit.normal.dot(fit.centroid) > 0.0 {
                -fit.normal
            } else {
                fit.normal
            }
        })
        .collect();
    let n32: Vec<Vec3> = normals.iter().map(|n| n.as_vec3()).collect();
    let pixel_area = 1.0 / (k.fx * k.fy);
    let mut area = vec![0.0; fitted.len()];
    let mut border: Vec<Vec<DVec3>> = vec![Vec::new(); fitted.len()];
    let mut top = vec![false; fitted.len()];
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let label = labels[i];
            if label == 0 {
                continue;
            }
            let plane = label as usize - 1;
            let p = cloud.points[i];
            // A pixel's footprint on the plane: z³ / (fx·fy·|n·p|), the incidence capped.
            let z = f64::from(p.z);
            let incidence = f64::from(n32[plane].dot(p).abs()).max(0.1 * f64::from(p.length()));
            area[plane] += z * z * z * pixel_area / incidence;
            let edge = u == 0
                || v == 0
                || u + 1 == w
                || v + 1 == h
                || labels[i - 1] != label
                || labels[i + 1] != label
                || labels[i - w] != label
                || labels[i + w] != label;
            if edge {
                border[plane].push(p.as_dvec3());
            }
            // The top rows: the plane goes on above the view.
            if v < 3 {
                top[plane] = true;
            }
        }
    }
    fitted
        .iter()
        .enumerate()
        .map(|(plane, (fit, count, colour))| Segment {
            normal: normals[plane],
            offset: normals[plane].dot(fit.centroid),
            centroid: fit.centroid,
            pixels: *count as usize,
            rms: fit.mse.sqrt(),
            hull: plane_hull(&border[plane], fit.centroid, normals[plane]),
            area: area[plane],
            colour: *colour,
            reaches_top: top[plane],
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A camera 0.8 m above a floor, looking horizontally at a wall 4 m away, with the front
    /// of a box (0.8 m wide, 0.3 m high) 2 m ahead: depth by ray casting against the planes.
    fn room() -> (OrganisedCloud, CameraIntrinsics) {
        let k = CameraIntrinsics::kinect(320, 240);
        let mut depth = vec![0.0f32; k.pixel_count()];
        for v in 0..240 {
            for u in 0..320 {
                // Optical frame: y down. Floor y = 0.8, wall z = 4, box front z = 2 for
                // x in [-0.4, 0.4], y in [0.5, 0.8].
                let ray = DVec3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
                let mut t = 4.0;
                if ray.y > 0.0 {
                    t = f64::min(t, 0.8 / ray.y);
                }
                let front = ray * 2.0;
                if front.x.abs() < 0.4 && front.y > 0.5 && front.y < 0.8 {
                    t = t.min(2.0);
                }
                depth[v * 320 + u] = t as f32;
            }
        }
        (OrganisedCloud::from_depth(&depth, &k), k)
    }

    #[test]
    fn a_room_gives_its_wall_floor_and_box_front_with_the_right_normals() {
        let (cloud, k) = room();
        let rgb = vec![[100, 100, 100]; k.pixel_count()];
        let s = segment(&cloud, &rgb, &k, &SegmentConfig::default());
        assert_eq!(s.planes.len(), 3, "{:#?}", s.planes);
        let wall = s
            .planes
            .iter()
            .find(|p| (p.normal - DVec3::NEG_Z).length() < 0.01)
            .expect("the wall faces the camera");
        assert!((wall.offset - -4.0).abs() < 0.01);
        let floor = s
            .planes
            .iter()
            .find(|p| (p.normal - DVec3::NEG_Y).length() < 0.01)
            .expect("the floor faces up (−y in the optical frame)");
        assert!((floor.offset - -0.8).abs() < 0.01);
        let front = s
            .planes
            .iter()
            .find(|p| (p.offset - -2.0).abs() < 0.01)
            .expect("the box front is at 2 m");
        // 0.8 m × 0.3 m.
        assert!((front.area - 0.24).abs() < 0.03, "area {}", front.area);
        assert!((front.hull_area() - 0.24).abs() < 0.04);
        // Nearly every pixel is on one of the three planes.
        let labelled = s.labels.iter().filter(|&&l| l > 0).count();
        assert!(
            labelled as f64 > 0.97 * k.pixel_count() as f64,
            "{labelled}"
        );
    }

    #[test]
    fn an_image_without_depth_has_no_planes() {
        let k = CameraIntrinsics::kinect(64, 48);
        let cloud = OrganisedCloud::from_depth(&vec![0.0; k.pixel_count()], &k);
        let rgb = vec![[0, 0, 0]; k.pixel_count()];
        let s = segment(&cloud, &rgb, &k, &SegmentConfig::default());
        assert!(s.planes.is_empty());
        assert!(s.labels.iter().all(|&l| l == 0));
    }
}
