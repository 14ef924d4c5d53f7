//! Goals for a search (the `search` strategy): the places not yet searched (frontier cells, and
//! cells seen by the laser but never from near enough, see [`Searched`]), each scored by the
//! unsearched area around it that the robot's cameras would take in from there and by the way
//! to it. A goal's value is that area discounted by e for every `distance_scale` metres of the
//! way (next-best-view, González-Baños & Latombe 2002): a big unsearched room far off is worth
//! less than a pocket left round the corner, so pockets are mopped up as they are passed rather
//! than driven back to at the end, and walls whose other side was searched already add nothing.
//!
//! Scoring is cheap enough to run at every re-plan: one pass over the grid builds a summed-area
//! table of the unsearched cells, after which a candidate's area is four lookups; only the best
//! few by straight-line distance have their way planned with A*.

use super::frontier::{is_unexplored, unexplored};
use super::searched::Searched;
use super::voronoi::VoronoiGrid;
use crate::slam::grid::Cell;
use glam::DVec2;
use serde::{Deserialize, Serialize};

/// Goal scoring parameters (`[explorer.goals]`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct GoalConfig {
    /// Candidates are taken on a lattice of this spacing (m): finer than the cameras' reach,
    /// coarser than a cell, so that scoring a 50 m × 50 m floor stays within milliseconds.
    pub spacing: f64,
    /// Least unsearched area (m²) round a goal worth driving to: about the footprint of a person
    /// lying down.
    pub min_area: f64,
    /// A goal's value falls by e every this many metres of the way to it.
    pub distance_scale: f64,
    /// How many of the best goals by straight-line distance have their way planned.
    pub planned: usize,
    /// Planned goals are at least this far apart (m), so that the few planned are not one spot.
    pub planned_apart: f64,
}

impl Default for GoalConfig {
    fn default() -> Self {
        Self {
            spacing: 0.3,
            min_area: 0.5,
            // A goal 2 m farther must promise e times the area: the nearest unsearched place
            // wins unless one a little farther holds much more, so pockets are not left behind
            // to be driven back to at the end (what decides T99).
            distance_scale: 2.0,
            planned: 4,
            planned_apart: 1.0,
        }
    }
}

/// A goal and why it was chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScoredGoal {
    /// Its cell.
    pub cell: Cell,
    /// Its centre (m).
    pub position: DVec2,
    /// Unsearched area within the cameras' range of it (m²).
    pub area: f64,
    /// Distance to it (m): straight, or along the way once planned.
    pub distance: f64,
    /// Its value: `area · exp(−distance / distance_scale)`.
    pub score: f64,
}

/// A summed-area table of the cells of a grid left to search: those unsearched (see
/// [`super::frontier::unexplored`]) and those never seen, which a robot at a frontier is about to see.
pub struct UnsearchedArea {
    width: usize,
    height: usize,
    origin: Cell,
    resolution: f64,
    /// Row-major, (width + 1) × (height + 1): sums[x + y (w + 1)] counts the cells left to
    /// search below x, y.
    sums: Vec<u32>,
    /// Row-major over the grid: whether each cell is unsearched (a goal may be there).
    cells: Vec<bool>,
}

impl UnsearchedArea {
    /// The table of `grid`'s unexplored cells (with `searched`, the unsearched ones too).
    pub fn new(grid: &VoronoiGrid, searched: Option<&Searched>) -> Self {
        let (width, height) = (grid.width(), grid.height());
        let cells = without_specks(&unexplored(grid, searched), width, height);
        let known = grid.known_cells();
        let stride = width + 1;
        let mut sums = vec![0u32; stride * (height + 1)];
        for y in 0..height {
            let mut row = 0u32;
            for x in 0..width {
                let i = x + y * width;
                row += u32::from(cells[i] || !known[i]);
                sums[(x + 1) + (y + 1) * stride] = sums[(x + 1) + y * stride] + row;
            }
        }
        Self {
            width,
            height,
            origin: grid.origin(),
            resolution: grid.resolution(),
            sums,
            cells,
        }
    }

    /// Cells left to search in the square of half-side `half` cells round window cell (x, y).
    fn count(&self, x: usize, y: usize, half: usize) -> u32 {
        let stride = self.width + 1;
        let (x0, y0) = (x.saturating_sub(half), y.saturating_sub(half));
        let (x1, y1) = (
            (x + half + 1).min(self.width),
            (y + half + 1).min(self.height),
        );
        self.sums[x1 + y1 * stride] + self.sums[x0 + y0 * stride]
            - self.sums[x0 + y1 * stride]
            - self.sums[x1 + y0 * stride]
    }

    /// Whether map cell `c` is unsearched.
    pub fn contains(&self, c: Cell) -> bool {
        let (x, y) = (c.0 - self.origin.0, c.1 - self.origin.1);
        x >= 0
            && y >= 0
            && (x as usize) < self.width
            && (y as usize) < self.height
            && self.cells[x as usize + y as usize * self.width]
    }

    /// The area left to search (m²) within `range` metres of map cell `c`: a square of the
    /// disc's area (half-side range·√π/2).
    pub fn area_near(&self, c: Cell, range: f64) -> f64 {
        let (x, y) = (c.0 - self.origin.0, c.1 - self.origin.1);
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height {
            return 0.0;
        }
        let half = self.half_side(range);
        f64::from(self.count(x as usize, y as usize, half)) * self.resolution * self.resolution
    }

    fn half_side(&self, range: f64) -> usize {
        (range * std::f64::consts::PI.sqrt() / 2.0 / self.resolution).round() as usize
    }

    /// Candidate goals, best first by straight-line distance from `here`: an unsearched cell in
    /// each square of the lattice that holds one (so that a frontier one cell thin is never
    /// missed), with at least the least area left to search within `range` of it, not within
    /// `avoid` metres of any of `avoided`.
    pub fn candidates(
        &self,
        config: &GoalConfig,
        range: f64,
        here: DVec2,
        avoided: &[DVec2],
        avoid: f64,
    ) -> Vec<ScoredGoal> {
        let step = ((config.spacing / self.resolution).round() as usize).max(1);
        let half = self.half_side(range);
        let least = (config.min_area / (self.resolution * self.resolution)).ceil() as u32;
        let cell_area = self.resolution * self.resolution;
        let mut out = Vec::new();
        for y0 in (0..self.height).step_by(step) {
            for x0 in (0..self.width).step_by(step) {
                // The square's first unsearched cell, row by row.
                let Some((x, y)) = (y0..(y0 + step).min(self.height)).find_map(|y| {
                    let row = y * self.width;
                    (x0..(x0 + step).min(self.width))
                        .find(|&x| self.cells[x + row])
                        .map(|x| (x, y))
                }) else {
                    continue;
                };
                let count = self.count(x, y, half);
                if count < least {
                    continue;
                }
                let cell = (x as i32 + self.origin.0, y as i32 + self.origin.1);
                let position = crate::slam::grid::cell_center(cell, self.resolution);
                if avoided.iter().any(|a| a.distance(position) < avoid) {
                    continue;
                }
                let area = f64::from(count) * cell_area;
                let distance = position.distance(here);
                out.push(ScoredGoal {
                    cell,
                    position,
                    area,
                    distance,
                    score: value(config, area, distance),
                });
            }
        }
        out.sort_unstable_by(|a, b| b.score.total_cmp(&a.score));
        out
    }
}

/// Whether map cell `c` of `grid` is unsearched as [`UnsearchedArea::contains`] would say of a
/// table made now: unexplored, inside the window's border, with at least two of its eight
/// neighbours unexplored. Asks a handful of cells, not the whole grid.
pub fn is_unsearched(grid: &VoronoiGrid, searched: Option<&Searched>, c: Cell) -> bool {
    let (x, y) = (c.0 - grid.origin().0, c.1 - grid.origin().1);
    let interior = x > 0 && y > 0 && x + 1 < grid.width() as i32 && y + 1 < grid.height() as i32;
    interior
        && is_unexplored(grid, searched, c)
        && NEIGHBOURS
            .iter()
            .filter(|(dx, dy)| is_unexplored(grid, searched, (c.0 + dx, c.1 + dy)))
            .count()
            >= 2
}

/// The eight neighbours of a cell.
const NEIGHBOURS: [(i32, i32); 8] = [
    (-1, -1),
    (0, -1),
    (1, -1),
    (-1, 0),
    (1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
];

/// `cells` (row-major, `width` × `height`) less those with fewer than two of their eight
/// neighbours set: the specks a fan of laser rays leaves unswept between its rays far out, which
/// no one would drive to, while a frontier one cell thin keeps its two neighbours along it.
fn without_specks(cells: &[bool], width: usize, height: usize) -> Vec<bool> {
    let mut out = vec![false; cells.len()];
    for y in 1..height.saturating_sub(1) {
        for x in 1..width.saturating_sub(1) {
            let i = x + y * width;
            if !cells[i] {
                continue;
            }
            let set = |&(dx, dy): &(i32, i32)| {
                cells[(x as i32 + dx) as usize + (y as i32 + dy) as usize * width]
            };
            out[i] = NEIGHBOURS.iter().filter(|d| set(d)).count() >= 2;
        }
    }
    out
}

/// A goal's value: `area` (m²) discounted by e every `distance_scale` metres of `distance`.
pub fn value(config: &GoalConfig, area: f64, distance: f64) -> f64 {
    area * (-distance / config.distance_scale).exp()
}

/// The best `config.planned` of `candidates` (sorted best first), at least `planned_apart`
/// from each other.
pub fn to_plan(config: &GoalConfig, candidates: &[ScoredGoal]) -> Vec<ScoredGoal> {
    let mut chosen: Vec<ScoredGoal> = Vec::new();
    for c in candidates {
        if chosen.len() >= config.planned {
            break;
        }
        if chosen
            .iter()
            .all(|k| k.position.distance(c.position) >= config.planned_apart)
        {
            chosen.push(*c);
        }
    }
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::explore::voronoi::VoronoiConfig;

    /// A known 10 m × 6 m room (5 cm cells) walled round, nothing searched.
    fn room() -> VoronoiGrid {
        let (w, h) = (200usize, 120usize);
        let mut wall = vec![false; w * h];
        for x in 0..w {
            wall[x] = true;
            wall[x + (h - 1) * w] = true;
        }
        for y in 0..h {
            wall[y * w] = true;
            wall[w - 1 + y * w] = true;
        }
        let mut g = VoronoiGrid::of_walls(VoronoiConfig::default(), 0.05, (0, 0), (w, h), &wall);
        g.mark_all_known();
        g
    }

    #[test]
    fn a_pocket_near_is_worth_more_than_a_room_far_and_searched_places_nothing() {
        let grid = room();
        // Searched: everything but a pocket 1 m wide below x = 2 and the far end beyond x = 8.
        let mut searched = Searched::new(0.05);
        for k in 0..120 {
            let y = k as f64 * 0.05 + 0.025;
            searched.look(DVec2::new(2.0, y), &[DVec2::new(8.0, y)], 10.0);
            if !(2.0..3.0).contains(&y) {
                searched.look(DVec2::new(2.0, y), &[DVec2::new(0.0, y)], 10.0);
            }
        }
        let unsearched = UnsearchedArea::new(&grid, Some(&searched));
        // The one-cell question answers as the table does, cell for cell.
        for y in -1..=grid.height() as i32 {
            for x in -1..=grid.width() as i32 {
                let c = (x, y);
                assert_eq!(
                    unsearched.contains(c),
                    is_unsearched(&grid, Some(&searched), c)
                );
            }
        }
        assert!(!unsearched.contains(grid.cell_of(DVec2::new(5.0, 3.0))));
        assert!(unsearched.contains(grid.cell_of(DVec2::new(1.5, 2.5))));
        assert!(unsearched.contains(grid.cell_of(DVec2::new(9.0, 3.0))));
        let config = GoalConfig::default();
        // The far end holds 2 m × 6 m less the walls' margin; the pocket 1 m by 2 m less it.
        let far = unsearched.area_near(grid.cell_of(DVec2::new(9.0, 3.0)), 4.0);
        let pocket = unsearched.area_near(grid.cell_of(DVec2::new(1.5, 2.5)), 4.0);
        assert!(far > 5.0 && pocket > 1.0 && pocket < 2.0, "{far} {pocket}");
        // From x = 2.5: the pocket round the corner beats the far end 5.5 m away ...
        let here = DVec2::new(2.5, 2.5);
        let best = unsearched.candidates(&config, 4.0, here, &[], 1.0);
        let p = best[0].position;
        assert!(p.x < 2.0 && (2.0..3.0).contains(&p.y), "{:?}", best[0]);
        assert!(best.windows(2).all(|w| w[0].score >= w[1].score));
        // ... and from x = 7 the far end wins.
        let best = unsearched.candidates(&config, 4.0, DVec2::new(7.0, 3.0), &[], 1.0);
        assert!(best[0].position.x > 8.0, "{:?}", best[0]);
        // A goal given up is not one again; the ones planned are apart.
        let avoided = [best[0].position];
        let again = unsearched.candidates(&config, 4.0, DVec2::new(7.0, 3.0), &avoided, 1.0);
        assert!(again.iter().all(|g| g.position.distance(avoided[0]) >= 1.0));
        let planned = to_plan(&config, &again);
        assert_eq!(planned.len(), config.planned);
        for (i, a) in planned.iter().enumerate() {
            for b in &planned[i + 1..] {
                assert!(a.position.distance(b.position) >= config.planned_apart);
            }
        }
        // Everything searched: no goal.
        let mut all = Searched::new(0.05);
        for k in 0..120 {
            let y = k as f64 * 0.05 + 0.025;
            all.look(
                DVec2::new(5.0, y),
                &[DVec2::new(0.0, y), DVec2::new(10.0, y)],
                10.0,
            );
        }
        let none = UnsearchedArea::new(&grid, Some(&all));
        assert!(none.candidates(&config, 4.0, here, &[], 1.0).is_empty());
    }

    #[test]
    fn specks_between_rays_are_no_goals_and_a_thin_frontier_is() {
        let (w, h) = (20usize, 10usize);
        let mut cells = vec![false; w * h];
        // Lone cells, and a pair touching at a corner only.
        for i in [3 + 3 * w, 8 + 5 * w, 12 + 2 * w, 13 + 3 * w] {
            cells[i] = true;
        }
        // A frontier one cell thin along row 7.
        for x in 2..18 {
            cells[x + 7 * w] = true;
        }
        let kept = without_specks(&cells, w, h);
        assert!(!kept[3 + 3 * w] && !kept[8 + 5 * w] && !kept[12 + 2 * w] && !kept[13 + 3 * w]);
        assert!((3..17).all(|x| kept[x + 7 * w]));
    }
}
