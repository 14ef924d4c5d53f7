//! Exploration coverage against the simulator's truth: the share of the world's reachable free
//! area that has been within sensor range of the robot, in its line of sight, over time.

use crate::geom::Pose2;
use crate::sense::LaserScan;
use crate::sense::sim::reachable::{RESOLUTION, ReachableArea};
use glam::DVec2;

/// What has been seen of the reachable area.
#[derive(Clone, Debug)]
pub struct Coverage {
    area: ReachableArea,
    seen: Vec<bool>,
    reachable: usize,
    seen_reachable: usize,
    /// Range within which a surface counts as seen (m).
    range: f64,
    /// (time s, coverage 0–1), one sample per call of [`Coverage::sample`].
    pub samples: Vec<(f64, f64)>,
}

impl Coverage {
    /// Nothing seen yet of `area`; cells count as seen within `range` (m) of the sensor.
    pub fn new(area: ReachableArea, range: f64) -> Self {
        let reachable = area.cells.iter().filter(|&&c| c).count();
        let seen = vec![false; area.cells.len()];
        Self {
            area,
            seen,
            reachable,
            seen_reachable: 0,
            range,
            samples: Vec::new(),
        }
    }

    /// Marks what a scan taken from the laser's true pose `laser` (world frame) saw: the cells
    /// along every `step`-th beam up to its return or the range.
    pub fn see(&mut self, scan: &LaserScan, laser: Pose2, step: usize) {
        let origin = laser.position();
        for i in (0..scan.ranges.len()).step_by(step.max(1)) {
            let r = f64::from(scan.ranges[i]);
            let reach = if scan.is_valid(i) { r } else { scan.range_max }.min(self.range);
            let direction = DVec2::from_angle(laser.theta + scan.bearing(i));
            let mut along = 0.0;
            while along <= reach {
                self.mark(origin + direction * along);
                along += 0.7 * RESOLUTION;
            }
        }
    }

    fn mark(&mut self, p: DVec2) {
        let rel = (p - self.area.origin) / RESOLUTION;
        if rel.x < 0.0 || rel.y < 0.0 {
            return;
        }
        let (x, y) = (rel.x as usize, rel.y as usize);
        if x >= self.area.width || y >= self.area.height {
            return;
        }
        let i = x + y * self.area.width;
        if self.area.cells[i] && !self.seen[i] {
            self.seen[i] = true;
            self.seen_reachable += 1;
        }
    }

    /// The share seen (0–1).
    pub fn fraction(&self) -> f64 {
        self.seen_reachable as f64 / self.reachable.max(1) as f64
    }

    /// The reachable area (m²).
    pub fn reachable_area(&self) -> f64 {
        self.reachable as f64 * RESOLUTION * RESOLUTION
    }

    /// Records the share seen at `time`.
    pub fn sample(&mut self, time: f64) {
        let f = self.fraction();
        self.samples.push((time, f));
    }

    /// The first time the share reached `level`, if it did.
    pub fn time_to(&self, level: f64) -> Option<f64> {
        self.samples.iter().find(|s| s.1 >= level).map(|s| s.0)
    }

    /// Reachable cells never seen, as world points (for plots).
    pub fn unseen(&self) -> Vec<DVec2> {
        (0..self.seen.len())
            .filter(|&i| self.area.cells[i] && !self.seen[i])
            .map(|i| {
                self.area.origin
                    + DVec2::new(
                        ((i % self.area.width) as f64 + 0.5) * RESOLUTION,
                        ((i / self.area.width) as f64 + 0.5) * RESOLUTION,
                    )
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scan_sees_what_is_in_range_and_in_sight() {
        // A 4 m × 1 m strip, all reachable.
        let area = ReachableArea {
            origin: DVec2::ZERO,
            width: 80,
            height: 20,
            cells: vec![true; 1600],
        };
        let mut c = Coverage::new(area, 2.0);
        let scan = LaserScan {
            time: 0.0,
            angle_min: -0.5,
            angle_increment: 0.01,
            range_min: 0.05,
            range_max: 10.0,
            time_increment: 0.0,
            ranges: vec![8.0; 101],
        };
        c.see(&scan, Pose2::new(0.0, 0.5, 0.0), 1);
        // Seen: the cone within 2 m (half the strip at most); nothing beyond.
        let f = c.fraction();
        assert!(f > 0.2 && f <= 0.5, "{f}");
        assert!(c.unseen().iter().all(|p| p.x > 0.0));
        assert!(c.unseen().iter().any(|p| p.x > 2.1));
        c.sample(3.0);
        assert_eq!(c.time_to(0.2), Some(3.0));
        assert_eq!(c.time_to(0.9), None);
    }
}
