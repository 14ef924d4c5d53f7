//! Paths over the Voronoi grid (ALGORITHMS §5.3): A* on the 8-connected cells, each step costing
//! its length times (1 + the risk of the cell it enters). The risk grows towards walls, from 0 at
//! the safety margin's end to `risk_at_wall` at the forbidden region's edge, and is halved on the
//! skeleton, so paths keep their distance from walls and run along the skeleton where they can.
//! Walls, the forbidden region and cells never seen cannot be entered. Every multiplier is at
//! least 1, so the octile distance is an admissible and consistent heuristic. To reach the nearest
//! of many goals (frontiers, unexplored skeleton) the same search runs as Dijkstra.

use super::voronoi::{Status, VoronoiGrid};
use crate::slam::grid::Cell;
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Costs of the planner (`[planner]`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerConfig {
    /// The step-cost multiplier beyond 1 at the edge of the forbidden region (crosbot: 50).
    pub risk_at_wall: f64,
    /// The risk on the skeleton is multiplied by this.
    pub skeleton_discount: f64,
    /// Whether the partially restricted zone may be entered (it is, by default, equal to the
    /// restricted zone and so empty).
    pub enter_partial: bool,
    /// Most cells a search may expand before it gives up (bounds the time of one plan).
    pub max_expansions: usize,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            risk_at_wall: 50.0,
            skeleton_discount: 0.5,
            enter_partial: false,
            max_expansions: 4_000_000,
        }
    }
}

/// A plan: the cells from start to goal and its cost (cells, weighted).
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// Map cells, start first.
    pub cells: Vec<Cell>,
    /// Its cost.
    pub cost: f64,
    /// Cells expanded to find it.
    pub expanded: usize,
}

/// Why no plan.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// The start is in a wall, or outside the grid.
    #[error("the start is not on the grid or inside a wall")]
    BadStart,
    /// No goal can be reached.
    #[error("no goal can be reached ({expanded} cells searched)")]
    Unreachable {
        /// Cells expanded.
        expanded: usize,
    },
}

/// What the search is looking for.
pub enum Goal<'a> {
    /// One cell.
    Cell(Cell),
    /// The nearest cell for which this holds.
    Nearest(&'a dyn Fn(Cell) -> bool),
}

#[derive(Clone, Copy, PartialEq)]
struct Open {
    f: f64,
    g: f64,
    cell: u32,
}

impl Eq for Open {}

impl Ord for Open {
    fn cmp(&self, other: &Self) -> Ordering {
        // A max-heap: the lowest f first; on equal f, the larger g (closer to the goal).
        other.f.total_cmp(&self.f).then(self.g.total_cmp(&other.g))
    }
}

impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// The costs of the grid's cells, read once per plan.
struct Costs {
    /// Clearance beyond which a cell has no risk (m).
    limit: f64,
    /// From the forbidden region's edge to that (m).
    span: f64,
}

impl Costs {
    fn of(grid: &VoronoiGrid) -> Self {
        let restricted = grid.restricted_radius();
        let limit = grid.expansion_limit();
        Self {
            limit,
            span: (limit - restricted).max(grid.resolution()),
        }
    }

    /// The multiplier of a step into window cell `i`; `None` where the robot may not go.
    #[inline]
    fn factor(&self, grid: &VoronoiGrid, config: &PlannerConfig, i: u32) -> Option<f64> {
        let (status, known, skeleton, clearance) = grid.cell_info(i);
        if !known {
            return None;
        }
        match status {
            Status::Wall | Status::Restricted => return None,
            Status::PartiallyRestricted if !config.enter_partial => return None,
            _ => {}
        }
        let clearance = clearance.min(self.limit);
        let mut risk = (config.risk_at_wall * (self.limit - clearance) / self.span).max(0.0);
        if skeleton {
            risk *= config.skeleton_discount;
        }
        Some(1.0 + risk)
    }
}

fn octile(a: Cell, b: Cell) -> f64 {
    let dx = f64::from((a.0 - b.0).abs());
    let dy = f64::from((a.1 - b.1).abs());
    dx.max(dy) + (std::f64::consts::SQRT_2 - 1.0) * dx.min(dy)
}

const STEPS: [(i32, i32, f64); 8] = [
    (1, 0, 1.0),
    (-1, 0, 1.0),
    (0, 1, 1.0),
    (0, -1, 1.0),
    (1, 1, std::f64::consts::SQRT_2),
    (1, -1, std::f64::consts::SQRT_2),
    (-1, 1, std::f64::consts::SQRT_2),
    (-1, -1, std::f64::consts::SQRT_2),
];

/// Plans from `start` to `goal` over `grid`. A start inside the forbidden region (the robot got
/// closer to a wall than it should) may still be left: the first steps may cross that region as
/// long as they move away from the wall.
pub fn plan(
    grid: &VoronoiGrid,
    config: &PlannerConfig,
    start: Cell,
    goal: Goal<'_>,
) -> Result<Plan, PlanError> {
    let Some(start_i) = grid.index(start) else {
        return Err(PlanError::BadStart);
    };
    if grid.status(start) == Status::Wall {
        return Err(PlanError::BadStart);
    }
    let n = grid.width() * grid.height();
    let mut g = vec![f64::INFINITY; n];
    let mut parent = vec![u32::MAX; n];
    let mut closed = vec![false; n];
    let mut open = BinaryHeap::new();
    let costs = Costs::of(grid);
    let heuristic = |c: Cell| match &goal {
        Goal::Cell(target) => octile(c, *target),
        Goal::Nearest(_) => 0.0,
    };
    let reached = |c: Cell| match &goal {
        Goal::Cell(target) => c == *target,
        Goal::Nearest(test) => test(c),
    };
    g[start_i as usize] = 0.0;
    open.push(Open {
        f: heuristic(start),
        g: 0.0,
        cell: start_i,
    });
    let mut expanded = 0;
    while let Some(Open { g: cost, cell, .. }) = open.pop() {
        let ci = cell as usize;
        if closed[ci] {
            continue;
        }
        closed[ci] = true;
        expanded += 1;
        let c = grid.cell(cell);
        if reached(c) {
            let mut cells = vec![c];
            let mut at = cell;
            while parent[at as usize] != u32::MAX {
                at = parent[at as usize];
                cells.push(grid.cell(at));
            }
            cells.reverse();
            return Ok(Plan {
                cells,
                cost,
                expanded,
            });
        }
        if expanded >= config.max_expansions {
            break;
        }
        let (x, y) = grid.coords(cell);
        let (w, h) = (grid.width() as i32, grid.height() as i32);
        let (here_status, _, _, here_clearance) = grid.cell_info(cell);
        let here_allowed = !matches!(here_status, Status::Wall | Status::Restricted);
        let is_wall = |i: i32| grid.cell_info(i as u32).0 == Status::Wall;
        for (dx, dy, length) in STEPS {
            let (nx, ny) = (x + dx, y + dy);
            if nx < 0 || ny < 0 || nx >= w || ny >= h {
                continue;
            }
            let ni = (nx + ny * w) as u32;
            if closed[ni as usize] {
                continue;
            }
            let factor = match costs.factor(grid, config, ni) {
                Some(f) => f,
                None => {
                    // Out of the forbidden region the way it came in: away from the wall.
                    let (status, known, _, clearance) = grid.cell_info(ni);
                    if known
                        && status != Status::Wall
                        && !here_allowed
                        && clearance > here_clearance
                    {
                        1.0 + config.risk_at_wall
                    } else {
                        continue;
                    }
                }
            };
            // No corner cutting past a wall cell.
            if dx != 0 && dy != 0 && (is_wall(x + dx + y * w) || is_wall(x + (y + dy) * w)) {
                continue;
            }
            let tentative = cost + length * factor;
            if tentative < g[ni as usize] {
                g[ni as usize] = tentative;
                parent[ni as usize] = cell;
                let next = grid.cell(ni);
                open.push(Open {
                    f: tentative + heuristic(next),
                    g: tentative,
                    cell: ni,
                });
            }
        }
    }
    Err(PlanError::Unreachable { expanded })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::explore::voronoi::VoronoiConfig;
    use crate::rng::Rng;

    fn room_with_pillars(seed: u64) -> VoronoiGrid {
        let (w, h) = (200usize, 160usize);
        let mut wall = vec![false; w * h];
        let mut put = |x: i32, y: i32| {
            if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                wall[x as usize + y as usize * w] = true;
            }
        };
        for x in 0..w as i32 {
            put(x, 0);
            put(x, h as i32 - 1);
        }
        for y in 0..h as i32 {
            put(0, y);
            put(w as i32 - 1, y);
        }
        let mut rng = Rng::new(seed, "pillars");
        for _ in 0..25 {
            let (cx, cy) = (
                rng.uniform_in(20.0, 180.0) as i32,
                rng.uniform_in(20.0, 140.0) as i32,
            );
            for dy in -4..=4 {
                for dx in -4..=4 {
                    put(cx + dx, cy + dy);
                }
            }
        }
        let mut g = VoronoiGrid::new(VoronoiConfig::default(), 0.05, (0, 0), w, h);
        g.set_walls(&wall);
        g.mark_all_known();
        g
    }

    #[test]
    fn paths_never_cross_the_forbidden_region_and_keep_clear_of_walls() {
        let config = PlannerConfig::default();
        for seed in 0..6 {
            let g = room_with_pillars(seed);
            let (start, goal) = ((12, 12), (187, 147));
            if !g.is_allowed(start) || !g.is_allowed(goal) {
                continue;
            }
            let plan = plan(&g, &config, start, Goal::Cell(goal)).expect("a way round");
            assert_eq!(plan.cells.first(), Some(&start));
            assert_eq!(plan.cells.last(), Some(&goal));
            for pair in plan.cells.windows(2) {
                let (a, b) = (pair[0], pair[1]);
                assert!((a.0 - b.0).abs() <= 1 && (a.1 - b.1).abs() <= 1);
                assert!(g.is_allowed(b), "seed {seed}: path enters {b:?}");
            }
            // Not longer than a detour round every pillar would make.
            assert!(plan.cells.len() < 400, "{}", plan.cells.len());
        }
    }

    #[test]
    fn the_nearest_goal_is_found_and_an_enclosed_one_is_unreachable() {
        let g = room_with_pillars(3);
        let config = PlannerConfig::default();
        let near = |c: Cell| c.0 >= 150 && c.1 <= 40 && g.is_allowed(c);
        let p = plan(&g, &config, (12, 12), Goal::Nearest(&near)).unwrap();
        assert!(near(*p.cells.last().unwrap()));
        // A goal inside a wall cannot be reached; nor can anything from inside a wall.
        let err = plan(&g, &config, (12, 12), Goal::Cell((0, 50))).unwrap_err();
        assert!(matches!(err, PlanError::Unreachable { .. }), "{err:?}");
        assert_eq!(
            plan(&g, &config, (0, 0), Goal::Cell((12, 12))).unwrap_err(),
            PlanError::BadStart
        );
    }

    #[test]
    fn a_robot_too_close_to_a_wall_may_still_leave() {
        let g = room_with_pillars(1);
        let config = PlannerConfig::default();
        // Three cells off the left wall: inside the forbidden region.
        let start = (3, 80);
        assert!(!g.is_allowed(start));
        let away = |c: Cell| c.0 >= 20 && g.is_allowed(c);
        let p = plan(&g, &config, start, Goal::Nearest(&away)).expect("the way out");
        let first_allowed = p.cells.iter().position(|c| g.is_allowed(*c)).unwrap();
        for pair in p.cells[..=first_allowed].windows(2) {
            assert!(g.clearance(pair[1]) > g.clearance(pair[0]));
        }
    }
}
