//! MBICP, scan to scan: associate every new point with the nearest point of the reference scan's
//! surfaces under the MBICP metric (within an angular window), trim the worst, solve the 3×3
//! least-squares step in closed form, repeat until the step vanishes.

use super::metric::{
    Pair, accelerate, distance_squared, least_squares_step, nearest_on_segment,
    translation_conditioning,
};
use super::points::ScanPoints;
use super::{MatchError, MatchQuality};
use crate::geom::Pose2;
use glam::DVec2;
use serde::{Deserialize, Serialize};

/// MBICP parameters (defaults: the Player driver's, §1.6 of ALGORITHMS.md).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct MbicpConfig {
    /// Rotation weight L of the metric (m).
    pub l: f64,
    /// Half-width of the bearing window for candidates (rad).
    pub angular_window: f64,
    /// Largest metric distance of an accepted association (m).
    pub radial_window: f64,
    /// Fraction of associations kept, best first.
    pub keep_fraction: f64,
    /// Fewest associations, as a fraction of the new points.
    pub min_associated: f64,
    /// Iteration limit.
    pub max_iterations: usize,
    /// Step below which an iteration counts as converged (m, and rad for the angle).
    pub converged_step: f64,
    /// Converged iterations in a row needed to stop.
    pub converged_iterations: usize,
}

impl Default for MbicpConfig {
    fn default() -> Self {
        Self {
            l: 3.0,
            angular_window: std::f64::consts::FRAC_PI_6,
            radial_window: 0.3,
            keep_fraction: 0.95,
            min_associated: 0.1,
            max_iterations: 200,
            converged_step: 1e-4,
            converged_iterations: 2,
        }
    }
}

/// Applies a planar motion to a point.
fn apply(q: &Pose2, p: DVec2) -> DVec2 {
    q.transform_point(p)
}

/// Estimates the pose of the new scan's frame in the reference scan's frame, from `guess`.
pub fn match_scans(
    reference: &ScanPoints,
    new: &ScanPoints,
    guess: Pose2,
    config: &MbicpConfig,
) -> Result<(Pose2, MatchQuality), MatchError> {
    if reference.len() < 3 || new.len() < 3 {
        return Err(MatchError::TooFewPoints(reference.len().min(new.len())));
    }
    let surfaces = Surfaces::of(reference);
    let mut estimate = guess;
    let mut converged = 0;
    let mut previous = None;
    let mut pairs = Vec::with_capacity(new.len());
    let mut found: Vec<Pair> = Vec::with_capacity(new.len());
    // (metric distance, index into `found`): sorting these rather than the pairs moves a
    // sixth of the bytes, in the same order.
    let mut scored: Vec<(f64, u32)> = Vec::with_capacity(new.len());
    for iteration in 1..=config.max_iterations {
        scored.clear();
        found.clear();
        for p in &new.points {
            let moved = apply(&estimate, *p);
            if let Some((d, reference)) = surfaces.nearest(moved, config) {
                scored.push((d, found.len() as u32));
                found.push(Pair {
                    new: moved,
                    reference,
                    weight: 1.0,
                    l: config.l,
                });
            }
        }
        if (scored.len() as f64) < config.min_associated * new.len() as f64 || scored.len() < 3 {
            return Err(MatchError::Association {
                associated: scored.len(),
                points: new.len(),
            });
        }
        scored.sort_by(|a, b| a.0.total_cmp(&b.0));
        let keep = ((scored.len() as f64 * config.keep_fraction).ceil() as usize).max(3);
        pairs.clear();
        pairs.extend(scored.iter().take(keep).map(|&(_, i)| found[i as usize]));
        let raw = least_squares_step(&pairs).ok_or(MatchError::Degenerate)?;
        let (x, y, th) = raw;
        // Never extrapolate along a direction the scan hardly constrains (a corridor).
        let (ax, ay, ath) = if translation_conditioning(&pairs) > 0.05 {
            accelerate(raw, previous, config.l)
        } else {
            raw
        };
        previous = Some(raw);
        estimate = Pose2::new(ax, ay, ath).compose(&estimate);
        let small = x.abs() < config.converged_step
            && y.abs() < config.converged_step
            && th.abs() < config.converged_step;
        converged = if small { converged + 1 } else { 0 };
        if converged >= config.converged_iterations {
            return Ok((estimate, MatchQuality::of(&pairs, iteration, new.len())));
        }
    }
    Err(MatchError::NotConverged(config.max_iterations))
}

/// The reference scan as association needs it: each return's bearing from the reference sensor
/// (increasing along the scan), and the length of the surface from each return to the next (0
/// where they do not join).
struct Surfaces<'a> {
    scan: &'a ScanPoints,
    bearings: Vec<f64>,
    lengths: Vec<f64>,
}

impl<'a> Surfaces<'a> {
    fn of(scan: &'a ScanPoints) -> Self {
        let bearings = scan.points.iter().map(|p| p.y.atan2(p.x)).collect();
        let lengths = (0..scan.len())
            .map(|j| {
                if j + 1 < scan.len() && scan.joined[j] {
                    scan.points[j].distance(scan.points[j + 1])
                } else {
                    0.0
                }
            })
            .collect();
        Self {
            scan,
            bearings,
            lengths,
        }
    }

    /// The point of the reference's returns, and of the surfaces between returns that join
    /// (never across a depth jump, where a point between would be empty space), nearest to
    /// `moved` under the metric within the angular and radial windows, and its squared metric
    /// distance.
    fn nearest(&self, moved: DVec2, config: &MbicpConfig) -> Option<(f64, DVec2)> {
        let points = &self.scan.points;
        let bearing = moved.y.atan2(moved.x);
        // Reference bearings increase along the scan: the window is one contiguous run.
        let window = config.angular_window;
        let first = self
            .bearings
            .partition_point(|&b| b < bearing - window)
            .saturating_sub(1);
        let last = self
            .bearings
            .partition_point(|&b| b <= bearing + window)
            .min(points.len() - 1);
        // The metric is at least L² / (|p|² + L²) times the squared Euclidean distance (the
        // rotation it forgives is at most all of it), so nothing farther than `limit` in plain
        // distance can be taken: at first the radial window's reach, then the best so far's
        // (nothing farther can beat it). What lies within `limit` lies within `spread` of the
        // point's bearing as the sensor sees it, and a surface between two returns spans the
        // bearings between theirs: the search goes out from the point's bearing both ways and
        // stops where that bearing is passed (a point 5 m away reaches 7° of the 30° either
        // side, and the first good candidate narrows it to a degree or two). A hair of slack
        // keeps every bound on the safe side of rounding.
        let l2 = config.l * config.l;
        let k_over_l2 = (moved.length_squared() + l2) / l2;
        let distance = moved.length();
        // tan(asin(r / d)) = r / √(d² − r²) bounds the angle asin(r / d) from above, for a
        // fraction of asin's cost.
        let spread_for = |limit: f64| {
            let bound = limit * (1.0 + 1e-9);
            if bound < distance {
                bound / (distance * distance - bound * bound).sqrt() * (1.0 + 1e-9) + 1e-12
            } else {
                f64::INFINITY
            }
        };
        let br2 = config.radial_window * config.radial_window;
        let mut limit = (br2 * k_over_l2).sqrt();
        let mut spread = spread_for(limit);
        let mut best = (f64::INFINITY, DVec2::ZERO);
        let mut best_index = usize::MAX;
        let mut visit = |j: usize, limit: &mut f64, spread: &mut f64| {
            let a = points[j];
            let surface = if j < last { self.lengths[j] } else { 0.0 };
            let within = (*limit + surface) * (1.0 + 1e-9);
            if a.distance_squared(moved) >= within * within {
                return;
            }
            let c = if j < last && self.scan.joined[j] {
                nearest_on_segment(moved, a, points[j + 1], config.l)
            } else {
                a
            };
            let d = distance_squared(moved, c, config.l);
            // Of equals, the first along the scan: a return where two surfaces meet is both
            // one's end and the other's start.
            if d < best.0 || (d == best.0 && j < best_index) {
                best = (d, c);
                best_index = j;
                *limit = limit.min((d * k_over_l2).sqrt());
                *spread = spread_for(*limit);
            }
        };
        let centre = self.bearings.partition_point(|&b| b < bearing).max(first);
        for j in centre..=last {
            if self.bearings[j] > bearing + spread {
                break;
            }
            visit(j, &mut limit, &mut spread);
        }
        for j in (first..centre.min(last + 1)).rev() {
            if self
                .bearings
                .get(j + 1)
                .is_some_and(|&b| b < bearing - spread)
            {
                break;
            }
            visit(j, &mut limit, &mut spread);
        }
        (best.0 < br2).then_some(best.1).map(|c| (best.0, c))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The association as first written: every return of the angular window looked at.
    fn nearest_by_every_return(
        reference: &ScanPoints,
        moved: DVec2,
        config: &MbicpConfig,
    ) -> Option<(f64, DVec2)> {
        let surfaces = Surfaces::of(reference);
        let bearing = moved.y.atan2(moved.x);
        let w = config.angular_window;
        let first = surfaces
            .bearings
            .partition_point(|&b| b < bearing - w)
            .saturating_sub(1);
        let last = surfaces
            .bearings
            .partition_point(|&b| b <= bearing + w)
            .min(reference.len() - 1);
        let mut best = (f64::INFINITY, DVec2::ZERO);
        for j in first..=last {
            let a = reference.points[j];
            let c = if j < last && reference.joined[j] {
                nearest_on_segment(moved, a, reference.points[j + 1], config.l)
            } else {
                a
            };
            let d = distance_squared(moved, c, config.l);
            if d < best.0 {
                best = (d, c);
            }
        }
        let br2 = config.radial_window * config.radial_window;
        (best.0 < br2).then_some(best)
    }

    #[test]
    fn the_association_looks_at_few_returns_and_finds_what_looking_at_all_finds() {
        // A room's walls with a pillar and gaps, seen over 270° (bearings increasing), and
        // points scattered near and between them.
        let mut rng = crate::rng::Rng::new(11, "mbicp association");
        let mut points = Vec::new();
        let mut joined = Vec::new();
        for k in 0..541 {
            let bearing =
                -0.75 * std::f64::consts::PI + k as f64 * 1.5 * std::f64::consts::PI / 540.0;
            let wall = if (k / 60) % 3 == 2 {
                1.2
            } else {
                4.0 / bearing.cos().abs().max(0.5)
            };
            let range = wall + rng.normal(0.01);
            points.push(DVec2::new(range * bearing.cos(), range * bearing.sin()));
            joined.push(k % 60 != 59);
        }
        *joined.last_mut().unwrap() = false;
        let ranges = points.iter().map(|p| p.length()).collect();
        let reference = ScanPoints {
            points,
            ranges,
            joined,
        };
        let config = MbicpConfig::default();
        let surfaces = Surfaces::of(&reference);
        let mut taken = 0;
        for _ in 0..5000 {
            let k = (rng.uniform() * reference.len() as f64) as usize % reference.len();
            let moved = reference.points[k] + DVec2::new(rng.normal(0.15), rng.normal(0.15));
            let fast = surfaces.nearest(moved, &config);
            let slow = nearest_by_every_return(&reference, moved, &config);
            assert_eq!(fast, slow, "at {moved:?}");
            taken += usize::from(fast.is_some());
        }
        assert!(taken > 2500, "{taken} of 5000 associated");
    }
}
