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
    let bearings: Vec<f64> = reference.points.iter().map(|p| p.y.atan2(p.x)).collect();
    // The length of the surface from each return to the next (0 where they do not join): a
    // point farther from a return than that plus the reach below cannot be near its surface.
    let surface: Vec<f64> = (0..reference.len())
        .map(|j| {
            let joined = j + 1 < reference.len() && reference.joined[j];
            if joined {
                reference.points[j].distance(reference.points[j + 1])
            } else {
                0.0
            }
        })
        .collect();
    let mut estimate = guess;
    let mut converged = 0;
    let mut previous = None;
    let mut pairs = Vec::with_capacity(new.len());
    let mut scored: Vec<(f64, Pair)> = Vec::with_capacity(new.len());
    let br2 = config.radial_window * config.radial_window;
    for iteration in 1..=config.max_iterations {
        scored.clear();
        for p in &new.points {
            let moved = apply(&estimate, *p);
            let bearing = moved.y.atan2(moved.x);
            let mut best = (f64::INFINITY, DVec2::ZERO);
            // Reference bearings increase along the scan: the window is one contiguous run.
            let window = config.angular_window;
            let first = bearings
                .partition_point(|&b| b < bearing - window)
                .saturating_sub(1);
            let last = bearings
                .partition_point(|&b| b <= bearing + window)
                .min(reference.len() - 1);
            // The metric is at least L² / (|p|² + L²) times the squared Euclidean distance (the
            // rotation it forgives is at most all of it), so nothing farther than `reach` in
            // plain distance can be accepted: those are passed over without the metric's cost.
            // The pairs found are the same as without this.
            let reach = (br2 * (moved.length_squared() + config.l * config.l)
                / (config.l * config.l))
                .sqrt();
            // Each return, and the surface between it and its neighbour where they join: never
            // across a depth jump, where a point between would be empty space.
            for (j, &surface) in surface.iter().enumerate().take(last + 1).skip(first) {
                let a = reference.points[j];
                // A hair of slack keeps the bound on the safe side of rounding.
                let within = (reach + if j < last { surface } else { 0.0 }) * (1.0 + 1e-9);
                if a.distance_squared(moved) >= within * within {
                    continue;
                }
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
            if best.0 < br2 {
                scored.push((
                    best.0,
                    Pair {
                        new: moved,
                        reference: best.1,
                        weight: 1.0,
                        l: config.l,
                    },
                ));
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
        pairs.extend(scored.iter().take(keep).map(|(_, p)| *p));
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
