//! Where the robot has searched: map cells that have been within its search range (the range
//! at which its cameras make out a victim) in its line of sight. Exploration for a rescue is not
//! done when the laser has seen the walls from afar, but when every place has been looked at from
//! near enough; the explorer's goals are the places not yet searched.

use crate::slam::grid::{Cell, cell_at};
use glam::DVec2;

/// A growable mask of searched cells, aligned with the map's cells.
#[derive(Clone, Debug)]
pub struct Searched {
    resolution: f64,
    origin: Cell,
    width: usize,
    height: usize,
    cells: Vec<bool>,
    count: usize,
}

impl Searched {
    /// Nothing searched; cells of side `resolution` (m).
    pub fn new(resolution: f64) -> Self {
        Self {
            resolution,
            origin: (0, 0),
            width: 0,
            height: 0,
            cells: Vec::new(),
            count: 0,
        }
    }

    /// Cells searched.
    pub fn count(&self) -> usize {
        self.count
    }

    /// The area searched (m²).
    pub fn area(&self) -> f64 {
        self.count as f64 * self.resolution * self.resolution
    }

    /// Whether map cell `c` has been searched.
    pub fn contains(&self, c: Cell) -> bool {
        self.index(c).is_some_and(|i| self.cells[i])
    }

    fn index(&self, c: Cell) -> Option<usize> {
        let (x, y) = (c.0 - self.origin.0, c.1 - self.origin.1);
        (x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height)
            .then(|| x as usize + y as usize * self.width)
    }

    /// Grows the mask to hold the square of half-side `r` cells around `c`.
    fn reserve(&mut self, c: Cell, r: i32) {
        let (lo, hi) = ((c.0 - r, c.1 - r), (c.0 + r, c.1 + r));
        if self.index(lo).is_some() && self.index(hi).is_some() {
            return;
        }
        // Grow with room to spare, so that growing is rare.
        let spare = 2 * r;
        let (ox, oy) = if self.width == 0 {
            (lo.0 - spare, lo.1 - spare)
        } else {
            (
                self.origin.0.min(lo.0 - spare),
                self.origin.1.min(lo.1 - spare),
            )
        };
        let (ex, ey) = if self.width == 0 {
            (hi.0 + spare, hi.1 + spare)
        } else {
            (
                (self.origin.0 + self.width as i32 - 1).max(hi.0 + spare),
                (self.origin.1 + self.height as i32 - 1).max(hi.1 + spare),
            )
        };
        let (w, h) = ((ex - ox + 1) as usize, (ey - oy + 1) as usize);
        let mut cells = vec![false; w * h];
        for y in 0..self.height {
            for x in 0..self.width {
                if self.cells[x + y * self.width] {
                    let (nx, ny) = (
                        (self.origin.0 + x as i32 - ox) as usize,
                        (self.origin.1 + y as i32 - oy) as usize,
                    );
                    cells[nx + ny * w] = true;
                }
            }
        }
        self.origin = (ox, oy);
        self.width = w;
        self.height = h;
        self.cells = cells;
    }

    /// Marks what the robot at `from` searched towards the returns `points` (m, map frame): the
    /// cells along each ray, up to the return or `range` (m), whichever is nearer.
    pub fn look(&mut self, from: DVec2, points: &[DVec2], range: f64) {
        let resolution = self.resolution;
        let cell_of = |p: DVec2| cell_at(p, resolution);
        let reach = (range / self.resolution).ceil() as i32 + 2;
        self.reserve(cell_of(from), reach);
        let step = 0.7 * self.resolution;
        for p in points {
            let along = *p - from;
            let length = along.length().min(range);
            if length <= 0.0 {
                continue;
            }
            let direction = along / along.length();
            let mut t = 0.0;
            while t <= length {
                if let Some(i) = self.index(cell_of(from + direction * t))
                    && !self.cells[i]
                {
                    self.cells[i] = true;
                    self.count += 1;
                }
                t += step;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_look_searches_along_the_rays_up_to_the_range_and_the_mask_grows() {
        let mut s = Searched::new(0.05);
        s.look(
            DVec2::ZERO,
            &[DVec2::new(10.0, 0.0), DVec2::new(0.0, 1.0)],
            2.0,
        );
        assert!(s.contains((10, 0)) && s.contains((39, 0)));
        assert!(!s.contains((41, 0)), "beyond the range");
        assert!(
            s.contains((0, 19)) && !s.contains((0, 21)),
            "beyond the return"
        );
        assert!(!s.contains((10, 10)), "off the rays");
        let before = s.count();
        // Far away: the mask grows and keeps what it had.
        s.look(DVec2::new(30.0, -20.0), &[DVec2::new(31.0, -20.0)], 2.0);
        assert!(s.contains((10, 0)) && s.contains((610, -400)));
        assert!(s.count() > before);
    }
}
