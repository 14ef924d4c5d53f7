//! Grid-based FastSLAM (a Rao-Blackwellised particle filter): every particle carries a pose, its
//! own occupancy map (tiles shared copy-on-write with its relatives), its trajectory (a list
//! whose tail is shared with its ancestors) and its landmarks. The motion comes from the
//! tracker's increments plus noise; each sampled pose is refined by matching the scan to the
//! particle's own map (a light form of GMapping's improved proposal); weights are kept in the
//! log domain and tempered; resampling is low-variance and happens only when N_eff < N/2.

use super::grid::{LogOdds, OccupancyGrid};
use crate::geom::Pose2;
use crate::rng::Rng;
use crate::sense::LaserScan;
use glam::DVec2;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// How uncertain the tracker's increments are. Scan matching is far better than the wheel
/// odometry such noise was first set for: measured on the Freiburg logs its increments are off
/// by about 2 % in length and a few per cent in the fastest spins, and drift well under
/// 0.1°/m. Noise several times wider scatters the particles faster than the map can pull them
/// back (FastSLAM alone: Intel 0.31 m, ACES 1.76 m with 0.2 m/m and 0.2 rad/m; 0.031 and 0.28
/// with these).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct MotionNoise {
    /// Position noise per metre travelled (m/m).
    pub translation_per_metre: f64,
    /// Position noise per update, however small the motion (m).
    pub translation_floor: f64,
    /// Heading noise per radian turned (rad/rad).
    pub rotation_per_radian: f64,
    /// Heading noise per metre travelled (rad/m).
    pub rotation_per_metre: f64,
    /// Heading noise per update (rad).
    pub rotation_floor: f64,
}

impl Default for MotionNoise {
    fn default() -> Self {
        Self {
            translation_per_metre: 0.05,
            translation_floor: 0.01,
            rotation_per_radian: 0.05,
            rotation_per_metre: 0.02,
            rotation_floor: 0.005,
        }
    }
}

/// FastSLAM parameters.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct FastSlamConfig {
    /// Number of particles.
    pub particles: usize,
    /// Map resolution (m).
    pub resolution: f64,
    /// Filter update after this much travel (m)…
    pub update_distance: f64,
    /// …or this much turning (rad).
    pub update_angle: f64,
    /// Longest beam used for the map and the observation model (m).
    pub max_range: f64,
    /// Every n-th beam in the observation model.
    pub beam_step: usize,
    /// Standard deviation of a beam endpoint about the nearest wall (m).
    pub sigma: f64,
    /// Weight of the uniform part of each beam's likelihood (outliers, people).
    pub outlier_probability: f64,
    /// Tempering: each beam's log-likelihood counts this much (beams are far from independent).
    pub beam_gain: f64,
    /// Resample when N_eff falls below this fraction of the particles.
    pub resample_threshold: f64,
    /// Refine each sampled pose by matching the scan to the particle's map.
    pub refine: bool,
    /// Update the maps (false: localisation on a prior map).
    pub update_map: bool,
    /// Motion noise.
    pub noise: MotionNoise,
    /// Seed of the sampling noise.
    pub seed: u64,
}

impl Default for FastSlamConfig {
    fn default() -> Self {
        Self {
            particles: 30,
            resolution: 0.05,
            update_distance: 0.2,
            update_angle: 10f64.to_radians(),
            max_range: 20.0,
            beam_step: 2,
            sigma: 0.05,
            outlier_probability: 0.1,
            beam_gain: 0.1,
            resample_threshold: 0.5,
            refine: true,
            update_map: true,
            noise: MotionNoise::default(),
            seed: 1,
        }
    }
}

/// One node of a trajectory: the pose at a filter update, and the path before it.
#[derive(Debug)]
struct PathNode {
    scan: usize,
    pose: Pose2,
    parent: Option<Arc<PathNode>>,
}

impl Drop for PathNode {
    /// Unlinks the chain iteratively: dropping a long path recursively would overflow the stack.
    fn drop(&mut self) {
        let mut next = self.parent.take();
        while let Some(node) = next {
            match Arc::try_unwrap(node) {
                Ok(mut node) => next = node.parent.take(),
                Err(_) => break,
            }
        }
    }
}

/// A landmark (point of interest, victim) placed in a particle's map.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Landmark {
    /// Identifier.
    pub id: u32,
    /// Position in the map frame (m).
    pub position: DVec2,
}

#[derive(Clone, Debug)]
struct Particle {
    pose: Pose2,
    map: OccupancyGrid,
    log_weight: f64,
    /// Log-likelihood summed since the start (inherited on resampling): picks the best particle.
    score: f64,
    path: Option<Arc<PathNode>>,
    landmarks: Arc<Vec<Landmark>>,
}

/// The particle filter.
#[derive(Clone)]
pub struct FastSlam {
    config: FastSlamConfig,
    particles: Vec<Particle>,
    pending: Pose2,
    started: bool,
    updates: usize,
    resamplings: usize,
    log_odds: LogOdds,
}

/// Integrates a scan taken from `laser` into `grid`: returns within `max_range` clear the cells
/// they cross and mark the cell they end in; longer returns clear up to `max_range` (the space
/// before a far wall is free); beams without a return (at or beyond the scan's `range_max`)
/// are left out.
pub fn integrate_scan(
    grid: &mut OccupancyGrid,
    scan: &LaserScan,
    laser: Pose2,
    max_range: f64,
    model: &LogOdds,
) {
    let origin = laser.position();
    for (i, &r) in scan.ranges.iter().enumerate() {
        if !scan.is_valid(i) {
            continue;
        }
        let r = f64::from(r);
        let a = laser.theta + scan.bearing(i);
        let dir = DVec2::new(a.cos(), a.sin());
        if r < max_range {
            grid.integrate_beam(origin, origin + dir * r, true, model);
        } else {
            grid.integrate_beam(origin, origin + dir * max_range, false, model);
        }
    }
}

/// Beam endpoints in the laser frame used by the observation model.
fn observation_points(scan: &LaserScan, step: usize, max_range: f64) -> Vec<DVec2> {
    (0..scan.ranges.len())
        .step_by(step.max(1))
        .filter(|&i| scan.is_valid(i) && f64::from(scan.ranges[i]) < max_range)
        .map(|i| {
            let r = f64::from(scan.ranges[i]);
            let a = scan.bearing(i);
            DVec2::new(r * a.cos(), r * a.sin())
        })
        .collect()
}

/// Matching score and log-likelihood of the scan points seen from `laser` on `map`: each
/// endpoint against the nearest occupied cell around it whose side facing the laser is free.
fn observe(
    map: &OccupancyGrid,
    laser: Pose2,
    points: &[DVec2],
    config: &FastSlamConfig,
) -> (f64, f64) {
    let res = map.resolution();
    let inv_two_sigma_sq = 1.0 / (2.0 * config.sigma * config.sigma);
    let origin = laser.position();
    let (mut score, mut log_likelihood) = (0.0, 0.0);
    for p in points {
        let e = laser.transform_point(*p);
        let toward_laser = (origin - e).normalize_or_zero() * res;
        let c = map.cell_of(e);
        let mut best = f64::INFINITY;
        for dy in -1..=1 {
            for dx in -1..=1 {
                let q = (c.0 + dx, c.1 + dy);
                if map.log_odds(q) <= 0.0 {
                    continue;
                }
                let centre = map.center_of(q);
                if map.log_odds(map.cell_of(centre + toward_laser)) > 0.0 {
                    continue; // the laser could not have seen this cell's far side
                }
                best = best.min(centre.distance_squared(e));
            }
        }
        let s = if best.is_finite() {
            (-best * inv_two_sigma_sq).exp()
        } else {
            0.0
        };
        score += s;
        log_likelihood +=
            (config.outlier_probability + (1.0 - config.outlier_probability) * s).ln();
    }
    (score, log_likelihood)
}

/// Occupancy probability for matching of the `level`×`level` block of cells at block index `c`
/// (the most occupied cell of the block): unknown 0.5, free below, occupied above.
#[inline]
fn occupancy(map: &OccupancyGrid, c: (i32, i32), level: i32) -> f64 {
    let mut l = f32::NEG_INFINITY;
    for dy in 0..level {
        for dx in 0..level {
            l = l.max(map.log_odds((c.0 * level + dx, c.1 * level + dy)));
        }
    }
    1.0 / (1.0 + (-f64::from(l)).exp())
}

/// Bilinearly interpolated occupancy at `p` on the map coarsened by `level`, and its gradient.
fn occupancy_and_gradient(map: &OccupancyGrid, p: DVec2, level: i32) -> (f64, DVec2) {
    let res = map.resolution() * f64::from(level);
    let g = p / res - DVec2::splat(0.5);
    let (x0, y0) = (g.x.floor(), g.y.floor());
    let (fx, fy) = (g.x - x0, g.y - y0);
    let (ix, iy) = (x0 as i32, y0 as i32);
    let v00 = occupancy(map, (ix, iy), level);
    let v10 = occupancy(map, (ix + 1, iy), level);
    let v01 = occupancy(map, (ix, iy + 1), level);
    let v11 = occupancy(map, (ix + 1, iy + 1), level);
    let value = (1.0 - fy) * ((1.0 - fx) * v00 + fx * v10) + fy * ((1.0 - fx) * v01 + fx * v11);
    let dx = ((1.0 - fy) * (v10 - v00) + fy * (v11 - v01)) / res;
    let dy = ((1.0 - fx) * (v01 - v00) + fx * (v11 - v10)) / res;
    (value, DVec2::new(dx, dy))
}

/// Gauss–Newton on the interpolated occupancy at the beam endpoints, at one map level.
fn gauss_newton(map: &OccupancyGrid, start: Pose2, points: &[DVec2], level: i32) -> Pose2 {
    let mut pose = start;
    let limit = 0.05 * f64::from(level) * 2.0;
    for _ in 0..6 {
        let (s, c) = pose.theta.sin_cos();
        let mut h = glam::DMat3::ZERO;
        let mut g = glam::DVec3::ZERO;
        for p in points {
            let world = pose.transform_point(*p);
            let (value, grad) = occupancy_and_gradient(map, world, level);
            let d_theta = DVec2::new(-s * p.x - c * p.y, c * p.x - s * p.y);
            let j = glam::DVec3::new(grad.x, grad.y, grad.dot(d_theta));
            h += glam::DMat3::from_cols(j * j.x, j * j.y, j * j.z);
            g += j * (1.0 - value);
        }
        // A little damping keeps the step sane where the map constrains a direction weakly.
        h += glam::DMat3::from_diagonal(glam::DVec3::splat(1e-3 * points.len() as f64));
        if h.determinant().abs() < 1e-12 {
            break;
        }
        let step = h.inverse() * g;
        let step = glam::DVec3::new(
            step.x.clamp(-limit, limit),
            step.y.clamp(-limit, limit),
            step.z.clamp(-limit, limit),
        );
        pose = Pose2::new(pose.x + step.x, pose.y + step.y, pose.theta + step.z);
        if step.truncate().length() < 1e-4 && step.z.abs() < 1e-4 {
            break;
        }
    }
    pose
}

/// Refines the laser pose on the particle's own map from `start` (as Hector SLAM matches scans):
/// coarse to fine over map levels, so that a particle that has drifted a few cells is still
/// pulled in, then sub-cell accurate. Keeps `start` if the match does not improve the score.
fn refine(map: &OccupancyGrid, start: Pose2, points: &[DVec2], config: &FastSlamConfig) -> Pose2 {
    let mut pose = start;
    for level in [4, 2, 1] {
        pose = gauss_newton(map, pose, points, level);
    }
    let before = observe(map, start, points, config).0;
    let after = observe(map, pose, points, config).0;
    if after >= before { pose } else { start }
}

impl FastSlam {
    /// A filter building its map from nothing.
    pub fn new(config: FastSlamConfig) -> Self {
        let map = OccupancyGrid::new(config.resolution);
        Self::with_map(config, map)
    }

    /// A filter starting from `map` (with `update_map` false: localisation only).
    pub fn with_map(config: FastSlamConfig, map: OccupancyGrid) -> Self {
        let particle = Particle {
            pose: Pose2::default(),
            map,
            log_weight: 0.0,
            score: 0.0,
            path: None,
            landmarks: Arc::new(Vec::new()),
        };
        Self {
            particles: vec![particle; config.particles.max(1)],
            config,
            pending: Pose2::default(),
            started: false,
            updates: 0,
            resamplings: 0,
            log_odds: LogOdds::default(),
        }
    }

    /// A filter that goes on from `map` with the robot at `pose` (after a loop closure has
    /// corrected the map and the path): every particle there, the map kept as it is.
    pub fn relocated(config: FastSlamConfig, map: OccupancyGrid, pose: Pose2) -> Self {
        let mut filter = Self::with_map(config, map);
        for p in &mut filter.particles {
            p.pose = pose;
        }
        filter.started = true;
        filter
    }

    /// The configuration.
    pub fn config(&self) -> &FastSlamConfig {
        &self.config
    }

    /// Filter updates so far.
    pub fn updates(&self) -> usize {
        self.updates
    }

    /// Resamplings so far.
    pub fn resamplings(&self) -> usize {
        self.resamplings
    }

    fn best_index(&self) -> usize {
        (0..self.particles.len())
            .max_by(|&a, &b| self.particles[a].score.total_cmp(&self.particles[b].score))
            .unwrap_or(0)
    }

    /// The best particle's map.
    pub fn best_map(&self) -> &OccupancyGrid {
        &self.particles[self.best_index()].map
    }

    /// The best particle's current pose.
    pub fn best_pose(&self) -> Pose2 {
        self.particles[self.best_index()]
            .pose
            .compose(&self.pending)
    }

    /// The best particle's landmarks.
    pub fn best_landmarks(&self) -> Vec<Landmark> {
        self.particles[self.best_index()].landmarks.to_vec()
    }

    /// Places a landmark seen at `relative` (robot frame, now) in every particle's map.
    pub fn add_landmark(&mut self, id: u32, relative: DVec2) {
        let pending = self.pending;
        for p in &mut self.particles {
            let position = p.pose.compose(&pending).transform_point(relative);
            Arc::make_mut(&mut p.landmarks).push(Landmark { id, position });
        }
    }

    /// Memory held by the particles' distinct tiles (bytes).
    pub fn distinct_tile_bytes(&self) -> usize {
        let mut seen = std::collections::HashSet::new();
        for p in &self.particles {
            for (_, tile) in p.map.tiles() {
                seen.insert(Arc::as_ptr(tile) as usize);
            }
        }
        seen.len() * std::mem::size_of::<f32>() * super::grid::TILE * super::grid::TILE
    }

    /// Takes scan number `index` (laser at `mount` on the robot) and the tracker's motion since
    /// the previous scan.
    pub fn process(&mut self, index: usize, scan: &LaserScan, mount: Pose2, increment: Pose2) {
        self.pending = self.pending.compose(&increment);
        if !self.started {
            self.started = true;
            self.pending = Pose2::default();
            let first = &mut self.particles[0];
            if self.config.update_map {
                integrate_scan(
                    &mut first.map,
                    scan,
                    mount,
                    self.config.max_range,
                    &self.log_odds,
                );
            }
            first.path = Some(Arc::new(PathNode {
                scan: index,
                pose: Pose2::default(),
                parent: None,
            }));
            let first = first.clone();
            for p in &mut self.particles[1..] {
                *p = first.clone();
            }
            return;
        }
        let moved = self.pending.position().length();
        if moved < self.config.update_distance
            && self.pending.theta.abs() < self.config.update_angle
        {
            return;
        }
        let motion = self.pending;
        self.pending = Pose2::default();
        self.updates += 1;
        let points = observation_points(scan, self.config.beam_step, self.config.max_range);
        let config = &self.config;
        let log_odds = self.log_odds;
        let update = self.updates as u64;
        self.particles
            .par_iter_mut()
            .enumerate()
            .for_each(|(i, p)| {
                let mut rng = Rng::new(
                    config.seed ^ update.wrapping_mul(0x9E37_79B9_7F4A_7C15),
                    &format!("particle {i}"),
                );
                let n = &config.noise;
                let sigma_xy = n.translation_floor + n.translation_per_metre * moved;
                let sigma_th = n.rotation_floor
                    + n.rotation_per_radian * motion.theta.abs()
                    + n.rotation_per_metre * moved;
                let noisy = Pose2::new(
                    motion.x + rng.normal(sigma_xy),
                    motion.y + rng.normal(sigma_xy),
                    motion.theta + rng.normal(sigma_th),
                );
                let mut laser = p.pose.compose(&noisy).compose(&mount);
                if config.refine {
                    laser = refine(&p.map, laser, &points, config);
                }
                let (_, log_likelihood) = observe(&p.map, laser, &points, config);
                p.log_weight += config.beam_gain * log_likelihood;
                p.score += config.beam_gain * log_likelihood;
                p.pose = laser.compose(&mount.inverse());
                if config.update_map {
                    integrate_scan(&mut p.map, scan, laser, config.max_range, &log_odds);
                }
                p.path = Some(Arc::new(PathNode {
                    scan: index,
                    pose: p.pose,
                    parent: p.path.take(),
                }));
            });
        self.resample_if_needed();
    }

    /// Particle weights relative to the largest (in (0, 1]), from the log weights.
    fn relative_weights(&self) -> Vec<f64> {
        let max = self
            .particles
            .iter()
            .map(|p| p.log_weight)
            .fold(f64::NEG_INFINITY, f64::max);
        self.particles
            .iter()
            .map(|p| (p.log_weight - max).exp())
            .collect()
    }

    /// Effective number of particles from the normalised weights.
    pub fn effective_particles(&self) -> f64 {
        let w = self.relative_weights();
        let sum: f64 = w.iter().sum();
        1.0 / w.iter().map(|x| (x / sum).powi(2)).sum::<f64>()
    }

    fn resample_if_needed(&mut self) {
        let n = self.particles.len();
        if self.effective_particles() >= self.config.resample_threshold * n as f64 {
            return;
        }
        self.resamplings += 1;
        let weights = self.relative_weights();
        let total: f64 = weights.iter().sum();
        // Low-variance (systematic) resampling: one random offset, N evenly spaced pointers.
        let mut rng = Rng::new(self.config.seed ^ self.updates as u64, "resampling");
        let step = total / n as f64;
        let mut pointer = rng.uniform() * step;
        let mut cumulative = weights[0];
        let mut i = 0;
        let mut chosen = Vec::with_capacity(n);
        for _ in 0..n {
            while pointer > cumulative && i + 1 < n {
                i += 1;
                cumulative += weights[i];
            }
            chosen.push(i);
            pointer += step;
        }
        let mut next: Vec<Particle> = chosen.iter().map(|&k| self.particles[k].clone()).collect();
        for p in &mut next {
            p.log_weight = 0.0;
        }
        self.particles = next;
    }

    /// The best particle's pose at each of `scans` (scan index, the tracker's pose then), from
    /// its poses at the filter updates around that scan ([`between_updates`]; `tracker_at(k)`:
    /// the tracker's pose at update scan `k`). One walk down the path for all of them: this is
    /// how keyframes placed earlier follow the filter's corrections.
    pub fn best_poses_at(
        &self,
        scans: &[(usize, Pose2)],
        tracker_at: impl Fn(usize) -> Option<Pose2>,
    ) -> Vec<Option<Pose2>> {
        let mut order: Vec<usize> = (0..scans.len()).collect();
        order.sort_by_key(|&i| std::cmp::Reverse(scans[i].0));
        let mut out = vec![None; scans.len()];
        let mut node = self.particles[self.best_index()].path.as_deref();
        // The update after `node` on the path, once the walk has passed one.
        let mut newer: Option<&PathNode> = None;
        // The updates around `node` (scan, pose, tracker pose), looked up once per node: many
        // scans fall between the same two.
        type Update = (usize, Pose2, Pose2);
        let mut around: Option<(usize, Option<Update>, Option<Update>)> = None;
        for i in order {
            let (scan, tracker) = scans[i];
            while let Some(n) = node
                && n.scan > scan
            {
                newer = Some(n);
                node = n.parent.as_deref();
            }
            let Some(n) = node else {
                continue;
            };
            if around.is_none_or(|(at, _, _)| at != n.scan) {
                let before = tracker_at(n.scan).map(|t| (n.scan, n.pose, t));
                let after = newer.and_then(|m| Some((m.scan, m.pose, tracker_at(m.scan)?)));
                around = Some((n.scan, before, after));
            }
            if let Some((_, Some(before), after)) = around {
                out[i] = Some(between_updates(before, after, scan, tracker));
            }
        }
        out
    }

    /// The best particle's whole path, one pose per scan (`tracker[k]`: the tracker's pose at
    /// scan `k`), from its poses at the filter updates ([`between_updates`]).
    pub fn best_trajectory(&self, tracker: &[Pose2]) -> Vec<Pose2> {
        let mut nodes = Vec::new();
        let mut node = self.particles[self.best_index()].path.clone();
        while let Some(n) = node {
            nodes.push((n.scan, n.pose));
            node = n.parent.clone();
        }
        nodes.reverse();
        let mut out = Vec::with_capacity(tracker.len());
        let mut current = 0;
        for (k, t) in tracker.iter().enumerate() {
            while current + 1 < nodes.len() && nodes[current + 1].0 <= k {
                current += 1;
            }
            let Some(&(scan, pose)) = nodes.get(current) else {
                out.push(*t);
                continue;
            };
            let after = nodes
                .get(current + 1)
                .and_then(|&(s, p)| Some((s, p, *tracker.get(s)?)));
            out.push(between_updates((scan, pose, tracker[scan]), after, k, *t));
        }
        out
    }
}

/// The robot's pose at scan `scan` (the tracker then at `tracker`) between two filter updates,
/// each (scan index, the particle's pose, the tracker's pose): carried by the tracker's motion
/// from the update before, and, where there is an update after, blended towards the pose
/// carried back from it in proportion to the scans gone by. The correction an update makes is
/// what the tracker got wrong since the one before; put all of it at the update, the path
/// would jump there (along a corridor, where the tracker falls behind, by a quarter metre).
fn between_updates(
    before: (usize, Pose2, Pose2),
    after: Option<(usize, Pose2, Pose2)>,
    scan: usize,
    tracker: Pose2,
) -> Pose2 {
    let carried =
        |(_, pose, at): (usize, Pose2, Pose2)| pose.compose(&at.inverse().compose(&tracker));
    let forward = carried(before);
    match after {
        Some(after) if after.0 > before.0 && scan > before.0 => {
            let w = ((scan - before.0) as f64 / (after.0 - before.0) as f64).min(1.0);
            forward.blend(&carried(after), w)
        }
        _ => forward,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_correction_at_an_update_is_shared_by_the_scans_since_the_one_before() {
        // The tracker stalled in a corridor: it has the robot standing at x = 1 over scans 10 to
        // 20, while the update at 20 puts it at x = 1.5.
        let before = (10, Pose2::new(1.0, 0.0, 0.0), Pose2::new(1.0, 0.0, 0.0));
        let after = Some((20, Pose2::new(1.5, 0.0, 0.0), Pose2::new(1.0, 0.0, 0.0)));
        let at = |scan| between_updates(before, after, scan, Pose2::new(1.0, 0.0, 0.0));
        assert_eq!(at(10), Pose2::new(1.0, 0.0, 0.0));
        assert!((at(15).x - 1.25).abs() < 1e-12, "{:?}", at(15));
        assert!((at(20).x - 1.5).abs() < 1e-12, "{:?}", at(20));
        // Past the latest update, the tracker's motion alone carries it.
        let ahead = between_updates(before, None, 25, Pose2::new(1.2, 0.0, 0.1));
        assert!((ahead.x - 1.2).abs() < 1e-12 && (ahead.theta - 0.1).abs() < 1e-12);
    }
}
