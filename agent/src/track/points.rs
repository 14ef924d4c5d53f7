//! Laser scans as points in the laser's own frame, with their bearings.

use crate::sense::LaserScan;
use glam::DVec2;

/// A scan's valid returns as points (m) in the laser frame, in beam order.
#[derive(Clone, Debug, Default)]
pub struct ScanPoints {
    /// The points.
    pub points: Vec<DVec2>,
    /// Range of each point (m).
    pub ranges: Vec<f64>,
}

impl ScanPoints {
    /// Every `step`-th valid beam no nearer than `min_range` and no farther than `max_range`.
    pub fn from_scan(scan: &LaserScan, step: usize, min_range: f64, max_range: f64) -> Self {
        let mut out = Self::default();
        let max_range = max_range.min(scan.range_max);
        for i in (0..scan.ranges.len()).step_by(step.max(1)) {
            let r = f64::from(scan.ranges[i]);
            if !(r >= min_range.max(scan.range_min) && r < max_range) {
                continue;
            }
            let a = scan.bearing(i);
            out.points.push(DVec2::new(r * a.cos(), r * a.sin()));
            out.ranges.push(r);
        }
        out
    }

    /// Every k-th point, k chosen so that at most `max` remain (a copy either way).
    pub fn thinned(&self, max: usize) -> ScanPoints {
        let step = self.points.len().div_ceil(max.max(1)).max(1);
        ScanPoints {
            points: self.points.iter().step_by(step).copied().collect(),
            ranges: self.ranges.iter().step_by(step).copied().collect(),
        }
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
