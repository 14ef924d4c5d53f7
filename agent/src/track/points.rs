//! Laser scans as points in the laser's own frame, with their ranges, and which neighbours lie
//! on one surface.

use crate::sense::LaserScan;
use glam::DVec2;
use serde::{Deserialize, Serialize};

/// When two neighbouring returns lie on one surface: the adaptive breakpoint test (Borges and
/// Aldon 2004). A surface seen at incidence λ puts the next beam's hit up to
/// r·sin Δφ / sin(λ − Δφ) away; neighbours farther apart than that (plus range noise) are a
/// depth jump or a gap, and a matcher must not interpolate across them. Between joined
/// neighbours it must: matching to the returns alone pulls a scan along a wall towards the
/// previous scan's sampling of it, a lag that shortened every corridor by 3–5 %.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SurfaceBreaks {
    /// Shallowest incidence at which a surface is still taken as continuous (rad).
    pub min_incidence: f64,
    /// Range noise of the laser, one standard deviation (m).
    pub range_noise: f64,
}

impl Default for SurfaceBreaks {
    fn default() -> Self {
        Self {
            min_incidence: 10f64.to_radians(),
            range_noise: 0.02,
        }
    }
}

impl SurfaceBreaks {
    /// Whether returns `a` and `b` (laser frame, ranges `ra`, `rb`) lie on one surface.
    pub fn joins(&self, a: DVec2, ra: f64, b: DVec2, rb: f64) -> bool {
        let beam_gap = (a.x * b.y - a.y * b.x).atan2(a.dot(b)).abs();
        if beam_gap >= self.min_incidence {
            return false;
        }
        let reach = ra.min(rb) * beam_gap.sin() / (self.min_incidence - beam_gap).sin()
            + 3.0 * self.range_noise;
        a.distance_squared(b) <= reach * reach
    }
}

/// A scan's valid returns as points (m) in the laser frame, in beam order.
#[derive(Clone, Debug, Default)]
pub struct ScanPoints {
    /// The points.
    pub points: Vec<DVec2>,
    /// Range of each point (m).
    pub ranges: Vec<f64>,
    /// `joined[k]`: points k and k + 1 lie on one surface (false for the last point).
    pub joined: Vec<bool>,
}

impl ScanPoints {
    /// Every `step`-th valid beam no nearer than `min_range` and no farther than `max_range`.
    /// The tracker's own limits bound the driver's: some report `range_min` 0 and `range_max`
    /// 100 whatever the laser measures.
    pub fn from_scan(
        scan: &LaserScan,
        step: usize,
        min_range: f64,
        max_range: f64,
        breaks: &SurfaceBreaks,
    ) -> Self {
        Self::from_moved_scan(scan, step, min_range, max_range, breaks, None)
    }

    /// As [`Self::from_scan`], each beam's point (by beam index) then moved by `mover` where
    /// given (a deskewing: [`super::deskew::beam_mover`]).
    pub fn from_moved_scan(
        scan: &LaserScan,
        step: usize,
        min_range: f64,
        max_range: f64,
        breaks: &SurfaceBreaks,
        mover: Option<&dyn Fn(usize, DVec2) -> DVec2>,
    ) -> Self {
        let mut out = Self::default();
        let max_range = max_range.min(scan.range_max);
        for i in (0..scan.ranges.len()).step_by(step.max(1)) {
            let r = f64::from(scan.ranges[i]);
            if !(r
                >= min_range
                    .max(scan.range_min)
                    .max(crate::sense::NEAREST_RETURN)
                && r < max_range)
            {
                continue;
            }
            let a = scan.bearing(i);
            let p = DVec2::new(r * a.cos(), r * a.sin());
            match mover {
                Some(mover) => {
                    let moved = mover(i, p);
                    out.points.push(moved);
                    out.ranges.push(moved.length());
                }
                None => {
                    out.points.push(p);
                    out.ranges.push(r);
                }
            }
        }
        out.join(breaks);
        out
    }

    /// Every k-th point, k chosen so that at most `max` remain (a copy either way), with its
    /// surfaces found anew (wider gaps between beams reach farther).
    pub fn thinned(&self, max: usize, breaks: &SurfaceBreaks) -> ScanPoints {
        let step = self.points.len().div_ceil(max.max(1)).max(1);
        let mut out = ScanPoints {
            points: self.points.iter().step_by(step).copied().collect(),
            ranges: self.ranges.iter().step_by(step).copied().collect(),
            joined: Vec::new(),
        };
        out.join(breaks);
        out
    }

    fn join(&mut self, breaks: &SurfaceBreaks) {
        let n = self.points.len();
        self.joined = (0..n)
            .map(|k| {
                k + 1 < n
                    && breaks.joins(
                        self.points[k],
                        self.ranges[k],
                        self.points[k + 1],
                        self.ranges[k + 1],
                    )
            })
            .collect();
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn polar(r: f64, deg: f64) -> DVec2 {
        let a = deg.to_radians();
        DVec2::new(r * a.cos(), r * a.sin())
    }

    #[test]
    fn a_wall_at_a_grazing_angle_is_one_surface_and_a_depth_jump_is_not() {
        let breaks = SurfaceBreaks::default();
        // A wall 1 m to the left, seen 1° apart at bearings 14° and 15° along it: the hits are
        // 0.26 m apart, yet on one surface (incidence 14°, above the 10° limit).
        let wall = |deg: f64| 1.0 / deg.to_radians().sin();
        let (r1, r2) = (wall(14.0), wall(15.0));
        let (a, b) = (polar(r1, 14.0), polar(r2, 15.0));
        assert!(a.distance(b) > 0.25, "{}", a.distance(b));
        assert!(breaks.joins(a, r1, b, r2));
        // The same wall at 6° incidence: too shallow to trust.
        let (r1, r2) = (wall(6.0), wall(7.0));
        let (a, b) = (polar(r1, 6.0), polar(r2, 7.0));
        assert!(!breaks.joins(a, r1, b, r2));
        // A door frame at 2 m in front of a wall at 4 m, neighbouring beams: a jump.
        assert!(!breaks.joins(polar(2.0, 0.0), 2.0, polar(4.0, 1.0), 4.0));
        // Beams 20° apart never join.
        assert!(!breaks.joins(polar(1.0, 0.0), 1.0, polar(1.0, 20.0), 1.0));
    }
}
