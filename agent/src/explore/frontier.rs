//! Frontiers (Yamauchi 1997; ALGORITHMS §5.4): cells the robot may stand on that border on cells
//! never seen, grouped into connected regions; regions smaller than the robot are ignored. For a
//! search, free cells not yet searched from near enough (see [`Searched`]) are unexplored too. The
//! baseline explorer drives to the nearest region; the wall follower's loop escape uses them as
//! goals.

use super::searched::Searched;
use super::voronoi::{Status, VoronoiGrid};
use crate::slam::grid::Cell;
use glam::DVec2;
use serde::{Deserialize, Serialize};

/// Frontier detection parameters (`[frontier]`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct FrontierConfig {
    /// Smallest region kept (m of frontier): about the robot's width.
    pub min_length: f64,
}

impl Default for FrontierConfig {
    fn default() -> Self {
        Self { min_length: 0.6 }
    }
}

/// One frontier region.
#[derive(Clone, Debug, PartialEq)]
pub struct Frontier {
    /// Its cells.
    pub cells: Vec<Cell>,
    /// Their mean position (m).
    pub centroid: DVec2,
}

/// Whether map cell `c` is unexplored: a cell the robot may stand on that borders on cells never
/// seen or, with `searched`, that has not been searched. Frontier regions are made of them.
pub fn is_unexplored(grid: &VoronoiGrid, searched: Option<&Searched>, c: Cell) -> bool {
    grid.is_known(c)
        && grid.is_allowed(c)
        && (searched.is_some_and(|s| !s.contains(c))
            || [(1, 0), (-1, 0), (0, 1), (0, -1)]
                .iter()
                .any(|(dx, dy)| !grid.is_known((c.0 + dx, c.1 + dy))))
}

/// [`is_unexplored`] for every cell of `grid`'s window (row-major), in one pass by index.
pub fn unexplored(grid: &VoronoiGrid, searched: Option<&Searched>) -> Vec<bool> {
    let (w, h) = (grid.width(), grid.height());
    let (ox, oy) = grid.origin();
    let known = grid.known_cells();
    let status = grid.statuses();
    let mut out = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            let i = x + y * w;
            if !known[i] || matches!(status[i], Status::Wall | Status::Restricted) {
                continue;
            }
            // Outside the window counts as never seen.
            let open_edge = x == 0
                || y == 0
                || x + 1 == w
                || y + 1 == h
                || !known[i - 1]
                || !known[i + 1]
                || !known[i - w]
                || !known[i + w];
            out[i] =
                open_edge || searched.is_some_and(|s| !s.contains((x as i32 + ox, y as i32 + oy)));
        }
    }
    out
}

/// The frontier regions of `grid` (with `searched`: the regions not yet searched too), largest
/// first.
pub fn frontiers(
    grid: &VoronoiGrid,
    config: &FrontierConfig,
    searched: Option<&Searched>,
) -> Vec<Frontier> {
    let (w, h) = (grid.width() as i32, grid.height() as i32);
    let (ox, oy) = grid.origin();
    let mut open = unexplored(grid, searched);
    // Takes window cell (x, y) if it is unexplored and not yet in a region.
    let mut take = |x: i32, y: i32| {
        let inside = x >= 0 && y >= 0 && x < w && y < h;
        let i = (x + y * w) as usize;
        inside && std::mem::take(&mut open[i])
    };
    let mut regions = Vec::new();
    let min_cells = (config.min_length / grid.resolution()).ceil() as usize;
    for y in 0..h {
        for x in 0..w {
            if !take(x, y) {
                continue;
            }
            let mut cells = vec![(ox + x, oy + y)];
            let mut k = 0;
            while k < cells.len() {
                let at = cells[k];
                k += 1;
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let n = (at.0 + dx, at.1 + dy);
                        if take(n.0 - ox, n.1 - oy) {
                            cells.push(n);
                        }
                    }
                }
            }
            if cells.len() >= min_cells {
                let sum = cells
                    .iter()
                    .fold(DVec2::ZERO, |s, c| s + grid.center_of(*c));
                let centroid = sum / cells.len() as f64;
                regions.push(Frontier { cells, centroid });
            }
        }
    }
    regions.sort_by_key(|r| std::cmp::Reverse(r.cells.len()));
    regions
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::explore::voronoi::VoronoiConfig;
    use crate::slam::grid::{LogOdds, OccupancyGrid};

    #[test]
    fn the_edge_of_what_was_seen_is_a_frontier_and_a_speck_is_not() {
        // Seen: a 4 m × 3 m patch of free floor, a wall on its left, and one lone cell beyond.
        let mut map = OccupancyGrid::new(0.05);
        let model = LogOdds::default();
        for k in 0..60 {
            // Along the middle of each row of cells.
            let y = k as f64 * 0.05 + 0.025;
            map.integrate_beam(DVec2::new(0.0, y), DVec2::new(4.0, y), false, &model);
            map.integrate_beam(DVec2::new(0.0, y), DVec2::new(-0.3, y), true, &model);
        }
        map.integrate_beam(DVec2::new(6.0, 1.0), DVec2::new(6.01, 1.0), false, &model);
        let grid = VoronoiGrid::of_map(VoronoiConfig::default(), &map);
        let found = frontiers(&grid, &FrontierConfig::default(), None);
        // The pass by index is the per-cell test, cell for cell.
        let (ox, oy) = grid.origin();
        let mask = unexplored(&grid, None);
        for (i, &m) in mask.iter().enumerate() {
            let c = (
                ox + (i % grid.width()) as i32,
                oy + (i / grid.width()) as i32,
            );
            assert_eq!(m, is_unexplored(&grid, None, c), "cell {c:?}");
        }
        assert!(mask.iter().any(|&m| m) && mask.iter().any(|&m| !m));
        assert!(!found.is_empty());
        // The open edges (far end, top, bottom) are frontier; the wall and the space behind it
        // are not; the lone cell is too small to count.
        let far_edge = found[0]
            .cells
            .iter()
            .filter(|c| grid.center_of(**c).x > 3.9)
            .count();
        assert!(far_edge > 40, "{far_edge} cells on the far edge");
        for f in &found {
            assert!(f.cells.len() >= 12);
            assert!(f.cells.iter().all(|c| grid.center_of(*c).x > 0.0));
            assert!(f.centroid.distance(DVec2::new(6.0, 1.0)) > 0.5);
        }
        // Searched up to 2 m from x = 0: the unsearched far half of the patch is unexplored.
        let mut searched = Searched::new(0.05);
        let row = |k: usize| k as f64 * 0.05 + 0.025;
        for k in 0..60 {
            searched.look(DVec2::new(0.0, row(k)), &[DVec2::new(4.0, row(k))], 2.0);
        }
        let unsearched = frontiers(&grid, &FrontierConfig::default(), Some(&searched));
        let mask = unexplored(&grid, Some(&searched));
        for (i, &m) in mask.iter().enumerate() {
            let c = (
                ox + (i % grid.width()) as i32,
                oy + (i / grid.width()) as i32,
            );
            assert_eq!(m, is_unexplored(&grid, Some(&searched), c), "cell {c:?}");
        }
        let cells: usize = unsearched.iter().map(|f| f.cells.len()).sum();
        assert!(cells > found.iter().map(|f| f.cells.len()).sum::<usize>() + 500);
        let near: Vec<DVec2> = unsearched
            .iter()
            .flat_map(|f| &f.cells)
            .map(|c| grid.center_of(*c))
            .filter(|p| p.x <= 1.9 && p.y > 0.1 && p.y < 2.9)
            .collect();
        assert!(near.is_empty(), "{:?}", &near[..near.len().min(5)]);
    }
}
