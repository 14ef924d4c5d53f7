//! Point-to-plane ICP (Chen & Medioni; linearised as in Low 2004, ALGORITHMS.md §6.2) of one
//! keyframe against what is already known: earlier keyframes (projective association into
//! their organised clouds), the floor plane (it fixes height, roll and pitch), and the walls of
//! the 2D laser map (they fix x, y and yaw). Directions the correspondences do not constrain
//! (one plane, a corridor) are found from the normal matrix's eigenvalues and left alone.

use super::cloud::OrganisedCloud;
use crate::geom::Pose3;
use crate::sense::CameraIntrinsics;
use crate::slam::grid::OccupancyGrid;
use glam::{DQuat, DVec2, DVec3, Vec3};
use nalgebra::{Matrix6, SymmetricEigen, Vector6};

/// Heights above the robot's base (m) between which a vertical surface is taken to be what a
/// ground robot's laser saw: its scan plane (the simulator's at 0.35 m) with room for walls'
/// height on either side of it.
pub const SCAN_HEIGHTS: (f64, f64) = (0.15, 0.6);

/// ICP parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct IcpConfig {
    /// Iterations at most.
    pub max_iterations: usize,
    /// Pairs farther apart than this are not pairs (m), at the first iteration.
    pub distance_gate: f64,
    /// ... shrinking to this by the last (m).
    pub final_gate: f64,
    /// Pairs whose normals differ more than this are not pairs (rad).
    pub normal_gate: f64,
    /// Every n-th pixel of the source, along rows and columns.
    pub stride: usize,
    /// Residuals beyond this weigh less (Huber, m).
    pub huber: f64,
    /// A direction whose eigenvalue is below this share of the largest is unconstrained.
    pub degenerate_ratio: f64,
    /// Stop when the update is below this (m, rad).
    pub tolerance: f64,
    /// Fewest pairs to move at all.
    pub min_pairs: usize,
}

impl Default for IcpConfig {
    fn default() -> Self {
        Self {
            max_iterations: 30,
            distance_gate: 0.10,
            final_gate: 0.04,
            normal_gate: 20f64.to_radians(),
            stride: 4,
            huber: 0.02,
            degenerate_ratio: 2e-3,
            tolerance: 1e-5,
            min_pairs: 100,
        }
    }
}

/// An earlier keyframe, as a surface to align to.
pub struct KeyframeSurface<'a> {
    /// Its cloud (its camera frame).
    pub cloud: &'a OrganisedCloud,
    /// Its normals (its camera frame).
    pub normals: &'a [Vec3],
    /// Its intrinsics.
    pub intrinsics: &'a CameraIntrinsics,
    /// Its camera in the world.
    pub camera: Pose3,
}

/// The walls of the 2D laser map, for points on vertical surfaces at heights the laser sees.
pub struct MapWalls<'a> {
    /// The map.
    pub map: &'a OccupancyGrid,
    /// The map's frame in the frame ICP works in.
    pub frame: crate::geom::Pose2,
    /// Log-odds above which a cell is a wall.
    pub occupied: f32,
    /// Heights (m) between which a vertical surface is taken to be what the laser saw.
    pub heights: (f64, f64),
}

/// The laser scan taken with the keyframe, laid into the frame ICP works in: the surfaces the
/// laser saw at that moment, as short line pieces fitted to a few neighbouring returns. They fix
/// the camera's x, y and heading against the robot's own laser, with no grid in between.
#[derive(Clone, Debug, Default)]
pub struct ScanWalls {
    /// Each piece: a point on it (fitted centroid) and its level normal, facing the laser.
    pieces: Vec<(DVec2, DVec2)>,
    /// Heights (m) between which a vertical surface is taken to be what the laser saw.
    heights: (f64, f64),
    /// Pieces by bucket of [`SCAN_BUCKET`] metres, for the nearest one.
    buckets: std::collections::HashMap<(i32, i32), Vec<usize>>,
}

/// Side of the buckets that index scan pieces (m).
const SCAN_BUCKET: f64 = 0.1;
/// Returns on either side of a beam looked at for its piece (those within [`PIECE_REACH`]).
const PIECE_HALF: usize = 40;
/// Fewest returns a piece is fitted to.
const PIECE_MIN: usize = 9;
/// Returns farther than this from the beam's (m) belong to another surface.
const PIECE_REACH: f64 = 0.25;
/// A piece whose returns stray more than this from their line (RMS, m) is a corner or clutter.
const PIECE_SPREAD: f64 = 0.012;
/// Range noise of a scanning laser (m, one standard deviation; Hokuyo-class data sheets).
const LASER_SIGMA: f64 = 0.01;

impl ScanWalls {
    /// The pieces of `scan`, taken by a laser at `laser` (its pose in ICP's frame), for vertical
    /// surfaces between `heights`.
    pub fn from_scan(
        scan: &crate::sense::LaserScan,
        laser: crate::geom::Pose2,
        heights: (f64, f64),
    ) -> Self {
        let points: Vec<Option<DVec2>> = (0..scan.ranges.len())
            .map(|i| {
                scan.is_valid(i).then(|| {
                    let r = f64::from(scan.ranges[i]);
                    laser.transform_point(DVec2::from_angle(scan.bearing(i)) * r)
                })
            })
            .collect();
        let origin = laser.position();
        let mut walls = Self {
            heights,
            ..Self::default()
        };
        for (i, p) in points.iter().enumerate() {
            let Some(p) = *p else { continue };
            let near: Vec<DVec2> = points
                [i.saturating_sub(PIECE_HALF)..(i + PIECE_HALF + 1).min(points.len())]
                .iter()
                .flatten()
                .copied()
                .filter(|q| q.distance(p) <= PIECE_REACH)
                .collect();
            if near.len() < PIECE_MIN {
                continue;
            }
            let Some((centre, normal, spread)) = fit_line(&near) else {
                continue;
            };
            // Once more without the returns off the line: a corner's other wall, clutter.
            let inliers: Vec<DVec2> = near
                .iter()
                .copied()
                .filter(|q| (*q - centre).dot(normal).abs() <= 2.5 * LASER_SIGMA)
                .collect();
            if inliers.len() < PIECE_MIN || spread > 2.0 * PIECE_SPREAD {
                continue;
            }
            let Some((centre, normal, spread)) = fit_line(&inliers) else {
                continue;
            };
            if spread > PIECE_SPREAD {
                continue;
            }
            let normal = if normal.dot(origin - centre) < 0.0 {
                -normal
            } else {
                normal
            };
            let index = walls.pieces.len();
            walls.pieces.push((centre, normal));
            walls.buckets.entry(bucket(centre)).or_default().push(index);
        }
        walls
    }

    /// Pieces fitted.
    pub fn len(&self) -> usize {
        self.pieces.len()
    }

    /// Whether none was.
    pub fn is_empty(&self) -> bool {
        self.pieces.is_empty()
    }

    /// The piece nearest `at` within `gate` whose normal is within the gate of `level`.
    fn nearest(
        &self,
        at: DVec2,
        level: DVec2,
        gate: f64,
        cos_normal: f64,
    ) -> Option<(DVec2, DVec2)> {
        let reach = (gate / SCAN_BUCKET).ceil() as i32;
        let (cx, cy) = bucket(at);
        let mut best: Option<(f64, (DVec2, DVec2))> = None;
        for dy in -reach..=reach {
            for dx in -reach..=reach {
                let Some(list) = self.buckets.get(&(cx + dx, cy + dy)) else {
                    continue;
                };
                for &k in list {
                    let (q, n) = self.pieces[k];
                    // The distance to the piece's line, not to its centre: the pieces are
                    // a few centimetres long.
                    let along = (at - q).perp_dot(n).abs();
                    let across = (at - q).dot(n).abs();
                    // Pieces face the laser and samples their camera, both on the robot: a
                    // piece facing away is the far side of a thin wall.
                    if along > PIECE_REACH || across >= gate || n.dot(level) < cos_normal {
                        continue;
                    }
                    if best.is_none_or(|(d, _)| across < d) {
                        best = Some((across, (q, n)));
                    }
                }
            }
        }
        best.map(|(_, piece)| piece)
    }
}

/// The least-squares line through `points`: a point on it (their centroid), its unit normal,
/// and the RMS distance of the points from it.
fn fit_line(points: &[DVec2]) -> Option<(DVec2, DVec2, f64)> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let centre = points.iter().sum::<DVec2>() / n;
    let (mut a, mut b, mut d) = (0.0, 0.0, 0.0);
    for q in points {
        let e = *q - centre;
        a += e.x * e.x;
        b += e.x * e.y;
        d += e.y * e.y;
    }
    let (a, b, d) = (a / n, b / n, d / n);
    let (small, _) = crate::geom::symmetric_eigenvalues(a, b, d);
    // The eigenvector of the smaller eigenvalue is the line's normal.
    let normal = if b.abs() > 1e-15 {
        DVec2::new(b, small - a)
    } else if a < d {
        DVec2::X
    } else {
        DVec2::Y
    };
    let normal = normal.try_normalize()?;
    Some((centre, normal, small.max(0.0).sqrt()))
}

fn bucket(p: DVec2) -> (i32, i32) {
    (
        (p.x / SCAN_BUCKET).floor() as i32,
        (p.y / SCAN_BUCKET).floor() as i32,
    )
}

/// What the source keyframe is aligned against.
#[derive(Default)]
pub struct Surfaces<'a> {
    /// Earlier keyframes.
    pub keyframes: Vec<KeyframeSurface<'a>>,
    /// The floor: up and its height along up.
    pub floor: Option<(DVec3, f64)>,
    /// The laser map's walls.
    pub walls: Option<MapWalls<'a>>,
    /// The laser scan taken with the keyframe.
    pub scan: Option<&'a ScanWalls>,
}

/// What an alignment did.
#[derive(Clone, Debug, PartialEq)]
pub struct Alignment {
    /// The refined camera pose.
    pub camera: Pose3,
    /// Iterations run.
    pub iterations: usize,
    /// Pairs at the last iteration.
    pub pairs: usize,
    /// Mean point-to-plane distance of the pairs at the first iteration (m).
    pub residual_before: f64,
    /// ... and at the last (m).
    pub residual_after: f64,
    /// Directions (of six) the pairs constrained.
    pub constrained: usize,
}

/// Every `stride`-th pixel along rows and columns that has a point and a normal; `floor` says
/// which pixel index may pair with the floor.
fn samples(
    cloud: &OrganisedCloud,
    normals: &[Vec3],
    stride: usize,
    floor: impl Fn(usize) -> bool,
) -> Vec<Sample> {
    let stride = stride.max(1);
    (0..cloud.height)
        .step_by(stride)
        .flat_map(|v| {
            (0..cloud.width)
                .step_by(stride)
                .map(move |u| v * cloud.width + u)
        })
        .filter(|&i| cloud.points[i].is_finite() && normals[i].is_finite())
        .map(|i| Sample {
            point: cloud.points[i].as_dvec3(),
            normal: normals[i].as_dvec3(),
            floor: floor(i),
        })
        .collect()
}

struct Sample {
    point: DVec3,
    normal: DVec3,
    floor: bool,
}

struct Pair {
    source: DVec3,
    target: DVec3,
    normal: DVec3,
    /// 1/σ² of the pair's depth noise, relative to a point 1 m away.
    weight: f64,
}

/// Depth noise σ(z) = k·z² (Kinect, §6.1) with a floor for the rest of the chain (m).
fn depth_sigma(z: f64) -> f64 {
    1.6e-3 * z * z + 2e-3
}

/// The weight of a pair whose points lie `za` and `zb` metres from their cameras.
fn noise_weight(za: f64, zb: f64) -> f64 {
    let unit = 2.0 * depth_sigma(1.0).powi(2);
    unit / (depth_sigma(za).powi(2) + depth_sigma(zb).powi(2))
}

fn rotation_from(omega: DVec3) -> DQuat {
    let angle = omega.length();
    if angle < 1e-15 {
        DQuat::IDENTITY
    } else {
        DQuat::from_axis_angle(omega / angle, angle)
    }
}

/// Aligns the keyframe `cloud` (its camera frame, normals `normals`), placed at `initial`,
/// to `surfaces`. Only pixels in `on_floor` (all, if None) are paired with the floor: a ramp's
/// foot or a low step near the floor must not be pulled onto it.
pub fn align(
    cloud: &OrganisedCloud,
    normals: &[Vec3],
    on_floor: Option<&[bool]>,
    initial: Pose3,
    surfaces: &Surfaces,
    config: &IcpConfig,
) -> Alignment {
    let samples = samples(cloud, normals, config.stride, |i| {
        on_floor.is_none_or(|f| f[i])
    });
    let mut pose = initial;
    let mut result = Alignment {
        camera: initial,
        iterations: 0,
        pairs: 0,
        residual_before: f64::NAN,
        residual_after: f64::NAN,
        constrained: 0,
    };
    let cos_normal = config.normal_gate.cos();
    for iteration in 0..config.max_iterations {
        let t = if config.max_iterations > 1 {
            iteration as f64 / (config.max_iterations - 1) as f64
        } else {
            1.0
        };
        let gate = config.distance_gate + (config.final_gate - config.distance_gate) * t.min(1.0);
        let pairs = associate(&samples, &pose, surfaces, gate, cos_normal);
        let residual = mean_residual(&pairs);
        if iteration == 0 {
            result.residual_before = residual;
        }
        result.residual_after = residual;
        result.pairs = pairs.len();
        result.iterations = iteration + 1;
        if pairs.len() < config.min_pairs {
            break;
        }
        let Some((step, constrained)) = solve(&pairs, config) else {
            break;
        };
        result.constrained = constrained;
        // The step turns about the pairs' centroid, then shifts.
        let centre = pairs.iter().map(|p| p.source).sum::<DVec3>() / pairs.len() as f64;
        let rotation = rotation_from(DVec3::new(step[0], step[1], step[2]));
        let shift = DVec3::new(step[3], step[4], step[5]);
        let increment = Pose3 {
            translation: centre + shift - rotation * centre,
            rotation,
        };
        pose = increment.compose(&pose);
        let size = DVec3::new(step[0], step[1], step[2])
            .length()
            .max(shift.length());
        if size < config.tolerance {
            break;
        }
    }
    result.camera = pose;
    result
}

fn mean_residual(pairs: &[Pair]) -> f64 {
    if pairs.is_empty() {
        return f64::NAN;
    }
    pairs
        .iter()
        .map(|p| (p.source - p.target).dot(p.normal).abs())
        .sum::<f64>()
        / pairs.len() as f64
}

/// Pairs of the samples (placed by `pose`) with the surfaces, in the world frame.
fn associate(
    samples: &[Sample],
    pose: &Pose3,
    surfaces: &Surfaces,
    gate: f64,
    cos_normal: f64,
) -> Vec<Pair> {
    let mut pairs = Vec::with_capacity(samples.len());
    let to_keyframes: Vec<Pose3> = surfaces
        .keyframes
        .iter()
        .map(|k| k.camera.inverse())
        .collect();
    for sample in samples {
        let world = pose.transform_point(sample.point);
        let normal = pose.transform_vector(sample.normal);
        // The floor is known exactly: its own pixels pair with it before any keyframe.
        if let Some((up, height)) = surfaces.floor
            && sample.floor
        {
            let off = world.dot(up) - height;
            if off.abs() < gate && normal.dot(up) >= cos_normal {
                pairs.push(Pair {
                    source: world,
                    target: world - up * off,
                    normal: up,
                    weight: noise_weight(sample.point.z, sample.point.z),
                });
                continue;
            }
        }
        // The robot's own laser, at that moment, saw these surfaces: they come before the
        // keyframes, which carry their own placement errors.
        if let Some(scan) = surfaces.scan
            && let Some(pair) = scan_pair(scan, world, normal, sample.point.z, gate, cos_normal)
        {
            pairs.push(pair);
            continue;
        }
        // The nearest keyframe pair, if any.
        let mut best: Option<Pair> = None;
        let mut best_distance = gate;
        for (k, to_k) in surfaces.keyframes.iter().zip(&to_keyframes) {
            let q = to_k.transform_point(world);
            if q.z <= 0.1 {
                continue;
            }
            let ki = k.intrinsics;
            let u = (q.x / q.z * ki.fx + ki.cx).round();
            let v = (q.y / q.z * ki.fy + ki.cy).round();
            if u < 0.0 || v < 0.0 || u >= f64::from(ki.width) || v >= f64::from(ki.height) {
                continue;
            }
            let i = v as usize * k.cloud.width + u as usize;
            let (target, target_normal) = (k.cloud.points[i], k.normals[i]);
            if !target.is_finite() || !target_normal.is_finite() {
                continue;
            }
            let target = k.camera.transform_point(target.as_dvec3());
            let target_normal = k.camera.transform_vector(target_normal.as_dvec3());
            let distance = world.distance(target);
            if distance < best_distance && normal.dot(target_normal) >= cos_normal {
                best_distance = distance;
                best = Some(Pair {
                    source: world,
                    target,
                    normal: target_normal,
                    weight: noise_weight(sample.point.z, q.z),
                });
            }
        }
        if let Some(pair) = best {
            pairs.push(pair);
            continue;
        }
        if let Some(walls) = &surfaces.walls
            && let Some(mut pair) = wall_pair(walls, world, normal, gate, cos_normal)
        {
            // A wall is known to within its cells (σ of half a cell), far less well than a
            // keyframe's or the floor's points.
            let map_sigma = walls.map.resolution() / 2.0;
            let unit = 2.0 * depth_sigma(1.0).powi(2);
            pair.weight = unit / (depth_sigma(sample.point.z).powi(2) + map_sigma * map_sigma);
            pairs.push(pair);
        }
    }
    pairs
}

/// A point on a vertical surface at the laser's heights paired with the scan's piece of surface
/// it lies on, weighed by the depth's noise and the piece's.
fn scan_pair(
    scan: &ScanWalls,
    world: DVec3,
    normal: DVec3,
    depth: f64,
    gate: f64,
    cos_normal: f64,
) -> Option<Pair> {
    if !(scan.heights.0..=scan.heights.1).contains(&world.z) {
        return None;
    }
    let level = DVec2::new(normal.x, normal.y);
    if level.length() < cos_normal {
        return None;
    }
    let (q, n) = scan.nearest(world.truncate(), level.normalize(), gate, cos_normal)?;
    let unit = 2.0 * depth_sigma(1.0).powi(2);
    let piece = LASER_SIGMA * LASER_SIGMA / PIECE_MIN as f64;
    Some(Pair {
        source: world,
        target: q.extend(world.z),
        normal: n.extend(0.0),
        weight: unit / (depth_sigma(depth).powi(2) + piece),
    })
}

/// A point on a vertical surface paired with the nearest wall cell of the laser map, the
/// wall's normal taken as the point's own, level.
fn wall_pair(
    walls: &MapWalls,
    world: DVec3,
    normal: DVec3,
    gate: f64,
    cos_normal: f64,
) -> Option<Pair> {
    if !(walls.heights.0..=walls.heights.1).contains(&world.z) {
        return None;
    }
    let level = DVec3::new(normal.x, normal.y, 0.0);
    if level.length() < cos_normal {
        return None;
    }
    let level = level.normalize();
    let to_map = walls.frame.inverse();
    let at = to_map.transform_point(world.truncate());
    let resolution = walls.map.resolution();
    let reach = (gate / resolution).ceil() as i32;
    let centre = walls.map.cell_of(at);
    let mut best: Option<(f64, DVec2)> = None;
    for dy in -reach..=reach {
        for dx in -reach..=reach {
            let c = (centre.0 + dx, centre.1 + dy);
            if walls.map.log_odds(c) < walls.occupied {
                continue;
            }
            let q = walls.map.center_of(c);
            let d = q.distance(at);
            if d < gate && best.is_none_or(|(b, _)| d < b) {
                best = Some((d, q));
            }
        }
    }
    let (_, nearest) = best?;
    // The wall's surface is where its hits fell, inside the cells: the centroid of the occupied
    // cells round the nearest one (weighed by their evidence) sits on it, where a cell's centre
    // would be up to half a cell off and pull the keyframe onto the grid. Only cells within a
    // cell of the point across the wall count: a thin wall's far face is not this one.
    let around = walls.map.cell_of(nearest);
    let across = DVec2::from_angle(-walls.frame.theta).rotate(level.truncate());
    let (mut sum, mut weight) = (DVec2::ZERO, 0.0);
    for dy in -2..=2 {
        for dx in -2..=2 {
            let c = (around.0 + dx, around.1 + dy);
            let l = walls.map.log_odds(c);
            if l >= walls.occupied && (walls.map.center_of(c) - at).dot(across).abs() <= resolution
            {
                sum += walls.map.center_of(c) * f64::from(l);
                weight += f64::from(l);
            }
        }
    }
    if weight <= 0.0 {
        // The nearest wall cell is across the wall from the point: not its face.
        return None;
    }
    let q = sum / weight;
    Some(Pair {
        source: world,
        target: walls.frame.transform_point(q).extend(world.z),
        normal: level,
        weight: 1.0,
    })
}

/// The least-squares step (ω, t) about the pairs' centroid, in the constrained directions
/// only; and how many directions those are.
fn solve(pairs: &[Pair], config: &IcpConfig) -> Option<(Vector6<f64>, usize)> {
    let centre = pairs.iter().map(|p| p.source).sum::<DVec3>() / pairs.len() as f64;
    let mut h = Matrix6::<f64>::zeros();
    let mut g = Vector6::<f64>::zeros();
    for p in pairs {
        let s = p.source - centre;
        let c = s.cross(p.normal);
        let a = Vector6::new(c.x, c.y, c.z, p.normal.x, p.normal.y, p.normal.z);
        let b = p.normal.dot(p.target - p.source);
        let robust = if b.abs() <= config.huber {
            1.0
        } else {
            config.huber / b.abs()
        };
        let w = robust * p.weight;
        h += a * a.transpose() * w;
        g += a * (b * w);
    }
    let eigen = SymmetricEigen::new(h);
    let largest = eigen.eigenvalues.iter().copied().fold(0.0, f64::max);
    if largest <= 0.0 || !largest.is_finite() {
        return None;
    }
    let mut step = Vector6::zeros();
    let mut constrained = 0;
    for k in 0..6 {
        let value = eigen.eigenvalues[k];
        if value > largest * config.degenerate_ratio {
            let v = eigen.eigenvectors.column(k);
            step += v * (v.dot(&g) / value);
            constrained += 1;
        }
    }
    Some((step, constrained))
}

/// The mean point-to-plane distance (m) between a keyframe placed at `pose` and a surface, over
/// the pairs found within `gate` metres, and how many there were.
pub fn overlap_residual(
    cloud: &OrganisedCloud,
    normals: &[Vec3],
    pose: &Pose3,
    surface: KeyframeSurface,
    gate: f64,
    stride: usize,
) -> (f64, usize) {
    let samples = samples(cloud, normals, stride, |_| false);
    let surfaces = Surfaces {
        keyframes: vec![surface],
        floor: None,
        walls: None,
        scan: None,
    };
    let pairs = associate(
        &samples,
        pose,
        &surfaces,
        gate,
        IcpConfig::default().normal_gate.cos(),
    );
    (mean_residual(&pairs), pairs.len())
}

#[cfg(test)]
mod tests {
    use super::super::cloud::normals as normals_of;
    use super::*;

    /// A corner of a room (floor and two walls) seen from a camera at `camera`.
    fn corner_view(camera: &Pose3, k: &CameraIntrinsics) -> OrganisedCloud {
        let planes = [
            (DVec3::Z, 0.0),
            (DVec3::NEG_X, -3.0),
            (DVec3::NEG_Y, -2.0),
            (DVec3::Y, -2.0),
        ];
        let mut depth = vec![0.0f32; k.pixel_count()];
        for v in 0..k.height as usize {
            for u in 0..k.width as usize {
                let ray_cam = DVec3::new((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0);
                let origin = camera.translation;
                let ray = camera.transform_vector(ray_cam);
                let mut best = f64::INFINITY;
                for (n, d) in planes {
                    // n·p = d
                    let denom = n.dot(ray);
                    if denom.abs() > 1e-9 {
                        let t = (d - n.dot(origin)) / denom;
                        if t > 0.0 && t < best {
                            best = t;
                        }
                    }
                }
                if best.is_finite() && best < 8.0 {
                    depth[v * k.width as usize + u] = best as f32;
                }
            }
        }
        OrganisedCloud::from_depth(&depth, k)
    }

    fn looking_along_x(x: f64, y: f64, z: f64, yaw: f64, pitch: f64) -> Pose3 {
        // Optical frame: z forward, x right, y down.
        let base = Pose3::from_xyz_rpy(x, y, z, 0.0, pitch, yaw);
        let optical = Pose3::from_parts(
            DVec3::ZERO,
            glam::DMat3::from_cols(DVec3::NEG_Y, DVec3::NEG_Z, DVec3::X),
        );
        base.compose(&optical)
    }

    #[test]
    fn a_misplaced_view_of_a_corner_is_put_back_and_a_lone_floor_moves_only_what_it_fixes() {
        let k = CameraIntrinsics::kinect(160, 120);
        let first = looking_along_x(0.0, 0.0, 1.0, 0.5, 0.35);
        let second = looking_along_x(0.3, 0.2, 1.0, 0.6, 0.35);
        let a = corner_view(&first, &k);
        let b = corner_view(&second, &k);
        let (na, nb) = (normals_of(&a, 1), normals_of(&b, 1));
        let error = Pose3::from_xyz_rpy(0.04, -0.03, 0.02, 0.01, -0.015, 0.02);
        let initial = error.compose(&second);
        let surfaces = Surfaces {
            keyframes: vec![KeyframeSurface {
                cloud: &a,
                normals: &na,
                intrinsics: &k,
                camera: first,
            }],
            floor: None,
            walls: None,
            scan: None,
        };
        let config = IcpConfig {
            stride: 2,
            ..IcpConfig::default()
        };
        let result = align(&b, &nb, None, initial, &surfaces, &config);
        let moved = result.camera.translation.distance(second.translation);
        let turned = result.camera.rotation.angle_between(second.rotation);
        assert!(moved < 0.003, "{moved} m off: {result:?}");
        assert!(turned < 0.1f64.to_radians(), "{turned} rad off");
        assert!(
            result.residual_after < result.residual_before / 5.0,
            "{result:?}"
        );
        assert_eq!(result.constrained, 6);

        // The floor alone fixes height, roll and pitch, and leaves x, y and yaw as they were.
        let floor_only = Surfaces {
            keyframes: vec![],
            floor: Some((DVec3::Z, 0.0)),
            walls: None,
            scan: None,
        };
        let result = align(&b, &nb, None, initial, &floor_only, &config);
        assert_eq!(result.constrained, 3, "{result:?}");
        let placed = result.camera.transform_point(DVec3::new(0.0, 0.0, 2.0));
        let true_point = second.transform_point(DVec3::new(0.0, 0.0, 2.0));
        let initial_point = initial.transform_point(DVec3::new(0.0, 0.0, 2.0));
        assert!((placed.z - true_point.z).abs() < 0.003, "height fixed");
        let level = |p: DVec3| p.truncate();
        assert!(
            level(placed).distance(level(initial_point)) < 0.03,
            "x and y stay about where they were"
        );
    }

    #[test]
    fn the_laser_maps_walls_put_back_x_y_and_heading() {
        let k = CameraIntrinsics::kinect(160, 120);
        let truth = looking_along_x(0.3, 0.2, 1.0, 0.6, 0.35);
        let cloud = corner_view(&truth, &k);
        let normals = normals_of(&cloud, 1);
        // The walls as a laser maps them: beams from where the robot stands, each ending a
        // centimetre or so about the face it hits, clearing the cells they pass.
        let mut map = OccupancyGrid::new(0.05);
        let model = crate::slam::grid::LogOdds::default();
        let mut rng = crate::rng::Rng::new(5, "laser");
        let laser = DVec2::new(0.3, 0.2);
        let shift = DVec2::new(0.013, 0.019);
        for pass in 0..20 {
            for i in 0..360 {
                let a = (f64::from(i) + 0.05 * f64::from(pass)) * std::f64::consts::TAU / 360.0;
                let d = DVec2::from_angle(a);
                // The room: x = 3 ahead, y = ±2 to the sides (and open behind); the faces lie
                // inside cells, as a building's walls do, not on the grid's lines.
                let mut t = f64::INFINITY;
                if d.x > 1e-9 {
                    t = t.min((3.0 - laser.x) / d.x);
                }
                if d.y > 1e-9 {
                    t = t.min((2.0 - laser.y) / d.y);
                }
                if d.y < -1e-9 {
                    t = t.min((-2.0 - laser.y) / d.y);
                }
                if t.is_finite() && t < 6.0 {
                    // The map's frame is shifted so that the faces fall inside its cells.
                    let hit = laser + d * (t + rng.normal(0.01));
                    map.integrate_beam(laser - shift, hit - shift, true, &model);
                }
            }
        }
        let error = Pose3::from_xyz_rpy(0.04, -0.03, 0.0, 0.0, 0.0, 0.02);
        let initial = error.compose(&truth);
        let surfaces = Surfaces {
            keyframes: vec![],
            floor: Some((DVec3::Z, 0.0)),
            walls: Some(MapWalls {
                map: &map,
                frame: crate::geom::Pose2::new(shift.x, shift.y, 0.0),
                occupied: 1.0,
                heights: (0.1, 2.0),
            }),
            scan: None,
        };
        let config = IcpConfig {
            stride: 2,
            ..IcpConfig::default()
        };
        let result = align(&cloud, &normals, None, initial, &surfaces, &config);
        let moved = result.camera.translation.distance(truth.translation);
        let turned = result.camera.rotation.angle_between(truth.rotation);
        assert!(moved < 0.02, "{moved} m off: {result:?}");
        assert!(turned < 0.3f64.to_radians(), "{turned} rad off");
    }

    /// A laser scan of the corner's room from `laser` (pose in the world), with 1 cm of range
    /// noise, and 0.25° between beams over 270°.
    fn room_scan(laser: crate::geom::Pose2) -> crate::sense::LaserScan {
        let mut rng = crate::rng::Rng::new(9, "laser");
        let (n, step) = (1081, 0.25f64.to_radians());
        let start = -135f64.to_radians();
        let ranges = (0..n)
            .map(|i| {
                let d = DVec2::from_angle(laser.theta + start + step * i as f64);
                let o = laser.position();
                let mut t = f64::INFINITY;
                if d.x > 1e-9 {
                    t = t.min((3.0 - o.x) / d.x);
                }
                if d.y > 1e-9 {
                    t = t.min((2.0 - o.y) / d.y);
                }
                if d.y < -1e-9 {
                    t = t.min((-2.0 - o.y) / d.y);
                }
                if t < 29.0 {
                    (t + rng.normal(0.01)) as f32
                } else {
                    30.0
                }
            })
            .collect();
        crate::sense::LaserScan {
            time: 0.0,
            angle_min: start,
            angle_increment: step,
            range_min: 0.1,
            range_max: 30.0,
            time_increment: 0.0,
            ranges,
        }
    }

    #[test]
    fn the_scan_taken_with_the_keyframe_puts_back_x_y_and_heading() {
        let k = CameraIntrinsics::kinect(160, 120);
        let truth = looking_along_x(0.3, 0.2, 1.0, 0.6, 0.35);
        let cloud = corner_view(&truth, &k);
        let normals = normals_of(&cloud, 1);
        let laser = crate::geom::Pose2::new(0.1, 0.25, 0.1);
        let walls = ScanWalls::from_scan(&room_scan(laser), laser, (0.1, 2.0));
        // Pieces on the three walls, none across the room's corners.
        assert!(walls.len() > 900, "{} pieces", walls.len());
        let mut off = 0.0;
        for (q, n) in &walls.pieces {
            let on_wall = (q.x - 3.0).abs() < 0.03 || (q.y.abs() - 2.0).abs() < 0.03;
            assert!(on_wall, "a piece at {q} off the walls");
            assert!(n.dot(laser.position() - *q) > 0.0, "normals face the laser");
            // 1 cm of range noise over pieces of 30 cm or less: a degree or so each.
            let cos = n.x.abs().max(n.y.abs());
            assert!(
                cos > 4f64.to_radians().cos(),
                "normal {n} at {q} not a wall's"
            );
            off += cos.min(1.0).acos();
        }
        let mean = off / walls.len() as f64;
        assert!(
            mean < 1f64.to_radians(),
            "normals {mean} rad off on average"
        );
        let error = Pose3::from_xyz_rpy(0.04, -0.03, 0.0, 0.0, 0.0, 0.02);
        let initial = error.compose(&truth);
        let surfaces = Surfaces {
            keyframes: vec![],
            floor: Some((DVec3::Z, 0.0)),
            walls: None,
            scan: Some(&walls),
        };
        let config = IcpConfig {
            stride: 2,
            ..IcpConfig::default()
        };
        let result = align(&cloud, &normals, None, initial, &surfaces, &config);
        assert_eq!(result.constrained, 6, "{result:?}");
        let moved = result.camera.translation.distance(truth.translation);
        let turned = result.camera.rotation.angle_between(truth.rotation);
        assert!(moved < 0.005, "{moved} m off: {result:?}");
        assert!(turned < 0.1f64.to_radians(), "{turned} rad off");
        // Without the scan, x, y and heading stay wrong.
        let floor_only = Surfaces {
            scan: None,
            ..surfaces
        };
        let result = align(&cloud, &normals, None, initial, &floor_only, &config);
        assert!(result.camera.translation.distance(truth.translation) > 0.03);
    }
}
