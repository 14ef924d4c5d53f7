//! OG-MBICP (after the UNSW crosbot tracker): match each scan against a robot-centred local grid
//! of the points of many earlier scans. Each cell keeps short scan segments, an observation count
//! and a life that runs down with every scan it is not seen in, so well-established structure
//! outlives transient returns. The grid is toroidal: a cell is addressed by its world index
//! modulo the window and tagged with that index, so the window follows the robot without copying.

use super::metric::{
    Pair, accelerate, distance_squared, least_squares_step, nearest_on_segment,
    translation_conditioning,
};
use super::points::ScanPoints;
use super::{MatchError, MatchQuality};
use crate::geom::{Pose2, floor_i32};
use glam::DVec2;
use serde::{Deserialize, Serialize};

/// OG-MBICP parameters (defaults from §2 of ALGORITHMS.md).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct OgMbicpConfig {
    /// Side of the local window (m).
    pub map_size: f64,
    /// Cell size (m).
    pub cell_size: f64,
    /// Points kept per cell (the oldest give way).
    pub max_points_per_cell: usize,
    /// Rotation weight L of the metric at the sensor (m); it shrinks linearly to 0 at
    /// `alignment_fix_distance`.
    pub l: f64,
    /// Range at which the rotation weight reaches 0 (m).
    pub alignment_fix_distance: f64,
    /// Largest Euclidean distance of an accepted association (m).
    pub max_align_distance: f64,
    /// Half-width of the cell search window (cells).
    pub search_cells: i32,
    /// Best-ranked cells whose points are examined.
    pub candidate_cells: usize,
    /// Rank candidate cells by distance divided by observation count (crosbot) rather than by
    /// distance alone.
    pub rank_by_observations: bool,
    /// Cells seen fewer times are ignored.
    pub min_cell_count: u32,
    /// Cap of the observation count.
    pub max_observations: u32,
    /// A cell survives `life_ratio` × its observations scans unseen.
    pub life_ratio: f64,
    /// Smallest weight of an association.
    pub min_factor: f64,
    /// Range giving an association full weight (m).
    pub laser_max_distance: f64,
    /// Fewest associations for a match.
    pub min_good: usize,
    /// Fraction of associations kept, best first.
    pub keep_fraction: f64,
    /// Associations farther than this multiple of the median distance are dropped too
    /// (trimmed ICP). Every scan sees some of what the grid does not hold yet: the leading
    /// edge of a turn, the far end of a corridor, a doorway. Those points still find a cell
    /// within the gate, always on the side already seen, so keeping them pulls each match back
    /// towards the previous pose: measured on ACES, keeping 95 % under-turned fast spins by
    /// 4–8 % (heading drift 75° over the log, tracker alone 1.02 m); 3× the median drifts
    /// about 25° (0.28 m)…
    pub trim_median_multiple: f64,
    /// …but never more than leaves this fraction.
    pub min_keep_fraction: f64,
    /// Iteration limit.
    pub max_iterations: usize,
    /// Step below which the match has converged (m, and rad for the angle).
    pub converged_step: f64,
}

impl Default for OgMbicpConfig {
    fn default() -> Self {
        Self {
            map_size: 14.0,
            cell_size: 0.05,
            max_points_per_cell: 12,
            l: 2.0,
            alignment_fix_distance: 7.0,
            max_align_distance: 0.3,
            search_cells: 3,
            candidate_cells: 4,
            rank_by_observations: true,
            min_cell_count: 3,
            max_observations: 1000,
            life_ratio: 3.0,
            min_factor: 0.2,
            laser_max_distance: 10.0,
            min_good: 10,
            keep_fraction: 0.95,
            trim_median_multiple: 3.0,
            min_keep_fraction: 0.5,
            max_iterations: 50,
            converged_step: 1e-4,
        }
    }
}

#[derive(Clone, Debug, Default)]
struct Cell {
    tag: (i32, i32),
    observations: u32,
    life: f64,
    /// Points with their scan successor, when it is close enough to make a segment, and that
    /// segment's length (0 without one).
    points: Vec<(DVec2, Option<DVec2>, f64)>,
}

/// The local grid of earlier scans.
#[derive(Clone, Debug)]
pub struct LocalMap {
    config: OgMbicpConfig,
    side: usize,
    cells: Vec<Cell>,
    active: Vec<usize>,
    scans: u32,
}

impl LocalMap {
    /// An empty map.
    pub fn new(config: OgMbicpConfig) -> Self {
        let side = ((config.map_size / config.cell_size).ceil() as usize).max(8);
        Self {
            side,
            cells: vec![Cell::default(); side * side],
            active: Vec::new(),
            scans: 0,
            config,
        }
    }

    /// Scans inserted since the last reset.
    pub fn scans(&self) -> u32 {
        self.scans
    }

    /// Forgets everything.
    pub fn clear(&mut self) {
        for &i in &self.active {
            self.cells[i] = Cell::default();
        }
        self.active.clear();
        self.scans = 0;
    }

    fn index_of(&self, p: DVec2) -> (i32, i32) {
        (
            floor_i32(p.x / self.config.cell_size),
            floor_i32(p.y / self.config.cell_size),
        )
    }

    fn slot(&self, tag: (i32, i32)) -> usize {
        let s = self.side as i32;
        (tag.1.rem_euclid(s) * s + tag.0.rem_euclid(s)) as usize
    }

    /// Adds a scan (points in beam order, in the map frame, `joined[k]` where points k and k + 1
    /// lie on one surface) seen from `origin`, and ages every other cell. Only points within the
    /// window round the robot are kept: farther ones would alias onto near cells of the
    /// toroidal grid.
    pub fn insert(&mut self, points: &[DVec2], joined: &[bool], origin: DVec2) {
        let reach_sq = (self.config.map_size / 2.0).powi(2);
        for (k, &p) in points.iter().enumerate() {
            if p.distance_squared(origin) >= reach_sq {
                continue;
            }
            let next = points
                .get(k + 1)
                .filter(|_| joined.get(k).copied().unwrap_or(false))
                .copied();
            let tag = self.index_of(p);
            let slot = self.slot(tag);
            let cell = &mut self.cells[slot];
            if cell.tag != tag || cell.life <= 0.0 {
                if cell.life <= 0.0 {
                    self.active.push(slot);
                }
                *cell = Cell {
                    tag,
                    ..Cell::default()
                };
            }
            if cell.points.len() >= self.config.max_points_per_cell {
                cell.points.remove(0);
            }
            let surface = next.map_or(0.0, |n| n.distance(p));
            cell.points.push((p, next, surface));
            cell.observations = (cell.observations + 1).min(self.config.max_observations);
            // One more than the ageing below takes away, so a cell seen now stays alive.
            cell.life = self.config.life_ratio * f64::from(cell.observations) + 1.0;
        }
        let cells = &mut self.cells;
        self.active.retain(|&i| {
            let cell = &mut cells[i];
            cell.life -= 1.0;
            if cell.life <= 0.0 {
                // The memory goes with the points: people walking by touch every cell of the
                // floor in time, and a cleared cell that kept its capacity held 60 MB of the
                // toroidal grid after an hour where the live cells need 2.
                *cell = Cell::default();
                false
            } else {
                true
            }
        });
        self.active.sort_unstable();
        self.active.dedup();
        self.scans += 1;
    }

    /// Every cell holding points (world indices at `cell_size`): after a gap, what the robot
    /// saw only briefly (the last moments of a fast turn) may be all that overlaps.
    pub fn occupied_cells(&self) -> Vec<(i32, i32)> {
        self.active
            .iter()
            .map(|&i| &self.cells[i])
            .filter(|cell| cell.life > 0.0 && !cell.points.is_empty())
            .map(|cell| cell.tag)
            .collect()
    }

    /// Estimates the laser's pose in the map frame from `guess`, matching `scan` (laser frame).
    pub fn match_scan(
        &self,
        scan: &ScanPoints,
        guess: Pose2,
    ) -> Result<(Pose2, MatchQuality), MatchError> {
        let c = &self.config;
        if scan.len() < c.min_good {
            return Err(MatchError::TooFewPoints(scan.len()));
        }
        let min_count = c.min_cell_count.min(self.scans.max(1));
        let gate_sq = c.max_align_distance * c.max_align_distance;
        // Points beyond the window can have nothing to match: the quality counts the others.
        let reach = c.map_size / 2.0;
        let reachable = scan.ranges.iter().filter(|&&r| r < reach).count();
        let mut estimate = guess;
        let mut previous = None;
        let mut scored: Vec<(f64, Pair)> = Vec::with_capacity(scan.len());
        let mut ranked: Vec<(f64, usize)> = Vec::new();
        // The window's columns and rows round a point's cell: (world index, slot), wrapped
        // without a division per cell.
        let mut columns: Vec<(i32, usize)> = Vec::new();
        let mut rows: Vec<(i32, usize)> = Vec::new();
        let side = self.side as i32;
        let wrapped = |first: i32, out: &mut Vec<(i32, usize)>| {
            out.clear();
            let mut slot = first.rem_euclid(side);
            for index in first..=first + 2 * c.search_cells {
                out.push((index, slot as usize));
                slot += 1;
                if slot == side {
                    slot = 0;
                }
            }
        };
        for iteration in 1..=c.max_iterations {
            scored.clear();
            let origin = estimate.position();
            for (p, &range) in scan.points.iter().zip(&scan.ranges) {
                let moved = estimate.transform_point(*p);
                let rel = moved - origin;
                let l =
                    (c.l * (c.alignment_fix_distance - range) / c.alignment_fix_distance).max(0.0);
                let centre_tag = self.index_of(moved);
                ranked.clear();
                wrapped(centre_tag.0 - c.search_cells, &mut columns);
                wrapped(centre_tag.1 - c.search_cells, &mut rows);
                for &(ty, row) in &rows {
                    for &(tx, column) in &columns {
                        let tag = (tx, ty);
                        let slot = row * self.side + column;
                        let cell = &self.cells[slot];
                        if cell.tag != tag || cell.life <= 0.0 || cell.observations < min_count {
                            continue;
                        }
                        let centre = DVec2::new(
                            (f64::from(tag.0) + 0.5) * c.cell_size,
                            (f64::from(tag.1) + 0.5) * c.cell_size,
                        );
                        let mut h = distance_squared(rel, centre - origin, l);
                        if c.rank_by_observations {
                            h *= f64::from(c.max_observations) / f64::from(cell.observations);
                        }
                        ranked.push((h, slot));
                    }
                }
                if ranked.is_empty() {
                    continue;
                }
                let keep = c.candidate_cells.min(ranked.len());
                ranked.select_nth_unstable_by(keep - 1, |a, b| a.0.total_cmp(&b.0));
                let mut best: Option<(f64, DVec2, u32)> = None;
                // The metric is at least l² / (|p|² + l²) times the squared plain distance: once
                // a candidate is found, nothing farther than this can beat it. A far point's
                // l is 0, and the bound then says nothing: no cut.
                let k_over_l2 = (l > 0.0).then(|| (rel.length_squared() + l * l) / (l * l));
                let mut beaten_beyond = f64::INFINITY;
                for &(_, slot) in &ranked[..keep] {
                    let cell = &self.cells[slot];
                    for &(a, next, surface) in &cell.points {
                        // Nothing of a segment is nearer than its start less its length: one
                        // that far is outside the gate whatever the metric makes of it, or
                        // beyond what the best so far can be beaten from.
                        // A hair of slack keeps the bound on the safe side of rounding.
                        let within =
                            (c.max_align_distance.min(beaten_beyond) + surface) * (1.0 + 1e-9);
                        if a.distance_squared(moved) > within * within {
                            continue;
                        }
                        let candidate = match next {
                            Some(b) => nearest_on_segment(rel, a - origin, b - origin, l),
                            None => a - origin,
                        };
                        if candidate.distance_squared(rel) > gate_sq {
                            continue;
                        }
                        let d = distance_squared(rel, candidate, l);
                        if best.is_none_or(|b| d < b.0) {
                            best = Some((d, candidate, cell.observations));
                            if let Some(k_over_l2) = k_over_l2 {
                                beaten_beyond = (d.max(0.0) * k_over_l2).sqrt();
                            }
                        }
                    }
                }
                if let Some((d, reference, observations)) = best {
                    let weight = ((range / c.laser_max_distance)
                        * (f64::from(observations) / f64::from(c.max_observations)))
                    .max(c.min_factor);
                    scored.push((
                        d,
                        Pair {
                            new: rel,
                            reference,
                            weight,
                            l,
                        },
                    ));
                }
            }
            if scored.len() < c.min_good {
                return Err(MatchError::Association {
                    associated: scored.len(),
                    points: scan.len(),
                });
            }
            scored.sort_by(|a, b| a.0.total_cmp(&b.0));
            let median = scored[scored.len() / 2].0;
            let within =
                scored.partition_point(|(d, _)| *d <= c.trim_median_multiple.powi(2) * median);
            let keep = ((scored.len() as f64 * c.keep_fraction).ceil() as usize)
                .min(within.max((scored.len() as f64 * c.min_keep_fraction).ceil() as usize))
                .max(c.min_good);
            let pairs: Vec<Pair> = scored.iter().take(keep).map(|(_, p)| *p).collect();
            let raw = least_squares_step(&pairs).ok_or(MatchError::Degenerate)?;
            let (x, y, th) = raw;
            // Never extrapolate along a direction the scan hardly constrains: in a corridor that
            // would run away along it.
            let (ax, ay, ath) = if translation_conditioning(&pairs) > 0.05 {
                accelerate(raw, previous, c.l)
            } else {
                raw
            };
            previous = Some(raw);
            // The step rotates about the laser's origin: move the origin, turn the heading.
            estimate = Pose2::new(origin.x + ax, origin.y + ay, estimate.theta + ath);
            estimate.theta = crate::geom::normalize_angle(estimate.theta);
            if x.abs() < c.converged_step
                && y.abs() < c.converged_step
                && th.abs() < c.converged_step
            {
                return Ok((estimate, MatchQuality::of(&pairs, iteration, reachable)));
            }
        }
        Err(MatchError::NotConverged(c.max_iterations))
    }
}
