//! Paths over the Voronoi grid (ALGORITHMS §5.3): A* on the 8-connected cells, each step costing
//! its length times (1 + the risk of the cell it enters). The risk grows towards walls, from 0 at
//! the safety margin's end to `risk_at_wall` at the forbidden region's edge, and is halved on the
//! skeleton, so paths keep their distance from walls and run along the skeleton where they can.
//! Walls, the forbidden region and cells never seen cannot be entered. Every multiplier is at
//! least 1, so the octile distance never overestimates; the search is guided by a better
//! estimate, the cost over a coarse grid of blocks (see [`Heuristic`]), which may overestimate:
//! plans come out within 10 % of the cheapest (most of them the cheapest) and are found with a
//! third of the work or less. To
//! reach the nearest of many goals (frontiers, unexplored skeleton) the same search runs as
//! Dijkstra.

use super::voronoi::{Status, VoronoiGrid};
use crate::slam::grid::Cell;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::cmp::Reverse;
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

/// An open cell: its priority's bits above its index, so that the heap compares one integer
/// (non-negative floats order as their bits do).
fn open_key(f: f32, cell: u32) -> Reverse<u64> {
    Reverse((u64::from(f.to_bits()) << 32) | u64::from(cell))
}

/// The step-cost multipliers of the grid's cells, by squared clearance (no square root per
/// step), read once per plan.
struct Costs {
    /// `1 + risk` by squared clearance (cells²), off the skeleton and on it; beyond the table
    /// the risk is 0.
    plain: Vec<f32>,
    skeleton: Vec<f32>,
    enter_partial: bool,
    risk_at_wall: f32,
}

impl Costs {
    fn of(grid: &VoronoiGrid, config: &PlannerConfig) -> Self {
        let resolution = grid.resolution();
        let restricted = grid.restricted_radius();
        let limit = grid.expansion_limit();
        let span = (limit - restricted).max(resolution);
        let cells = (limit / resolution).ceil() as usize + 1;
        let risk = |squared: usize| {
            let clearance = (squared as f64).sqrt() * resolution;
            (config.risk_at_wall * (limit - clearance.min(limit)) / span).max(0.0)
        };
        let table = |discount: f64| {
            (0..=cells * cells)
                .map(|d2| (1.0 + risk(d2) * discount) as f32)
                .collect::<Vec<f32>>()
        };
        Self {
            plain: table(1.0),
            skeleton: table(config.skeleton_discount),
            enter_partial: config.enter_partial,
            risk_at_wall: config.risk_at_wall as f32,
        }
    }

    /// The multiplier of a step into window cell `i`; `None` where the robot may not go.
    #[inline]
    fn factor(&self, grid: &VoronoiGrid, i: u32) -> Option<f32> {
        let (status, known, skeleton, squared) = grid.cell_squared(i);
        if !known {
            return None;
        }
        match status {
            Status::Wall | Status::Restricted => return None,
            Status::PartiallyRestricted if !self.enter_partial => return None,
            _ => {}
        }
        let table = if skeleton {
            &self.skeleton
        } else {
            &self.plain
        };
        Some(table.get(squared as usize).copied().unwrap_or(1.0))
    }
}

/// Window cells per side of a block of the coarse grid that guides the search.
const BLOCK: usize = 5;

/// A block costs this much of its cells' mean multiplier, the rest of its cheapest: the way
/// over the cells keeps to the cheaper ones, which the mean overstates and the cheapest
/// understates.
const MEAN_WEIGHT: f32 = 0.5;

/// What the search has left to go, estimated: the octile distance, or better, the cost of the
/// way to the goal over a coarse grid of blocks, each costing what its cheapest cell costs, found
/// by Dijkstra from the goal's block (with a bucket queue). Walls and doorways are in it, so the search heads for the
/// doorway the plan goes through instead of flooding every room nearer than the goal (risk near
/// walls makes a doorway expensive, which the octile distance cannot know). Any way over the
/// cells is a way over the blocks, so a block without a way to the goal's has none.
enum Heuristic {
    /// Dijkstra: every cell is as near as any.
    Zero,
    /// Towards one cell (window coordinates).
    Guided {
        goal: (i32, i32),
        /// Blocks per row and per column.
        columns: usize,
        rows: usize,
        /// Cost from each block to the goal's (cells, weighted); infinite: no way.
        to_goal: Vec<f32>,
    },
}

impl Heuristic {
    fn guided(grid: &VoronoiGrid, costs: &Costs, goal: (i32, i32)) -> Self {
        let (w, h) = (grid.width(), grid.height());
        let (columns, rows) = (w.div_ceil(BLOCK), h.div_ceil(BLOCK));
        // The mean multiplier of each block's passable cells, a row of blocks at a time (the
        // cheapest cell would say too little: the risk changes by half its range across a block
        // beside a wall).
        let mut cheapest = vec![f32::INFINITY; columns * rows];
        cheapest
            .par_chunks_mut(columns)
            .enumerate()
            .for_each(|(by, row)| {
                let ys = by * BLOCK..((by + 1) * BLOCK).min(h);
                for (bx, block) in row.iter_mut().enumerate() {
                    // Summed in registers over the block's cells, written once.
                    let (mut sum, mut count, mut least) = (0.0f32, 0u32, f32::INFINITY);
                    for y in ys.clone() {
                        for x in bx * BLOCK..((bx + 1) * BLOCK).min(w) {
                            if let Some(f) = costs.factor(grid, (x + y * w) as u32) {
                                sum += f;
                                count += 1;
                                least = least.min(f);
                            }
                        }
                    }
                    if count > 0 {
                        *block = MEAN_WEIGHT * sum / count as f32 + (1.0 - MEAN_WEIGHT) * least;
                    }
                }
            });
        let goal_block = goal.0 as usize / BLOCK + goal.1 as usize / BLOCK * columns;
        let mut to_goal = vec![f32::INFINITY; columns * rows];
        to_goal[goal_block] = 0.0;
        // Dijkstra with a bucket queue (Dial's): a step between blocks costs at least a block's
        // side (every multiplier is at least 1), so with buckets that wide every block a step
        // reaches lies in a later bucket, and taking the buckets in turn settles the blocks in
        // the order of their cost, as a heap would, without its logarithm. A step costs at most
        // the widest bucket span, so a ring of buckets that long holds all that is queued.
        let side = BLOCK as f32;
        let per_bucket = 1.0 / side;
        let widest = side * std::f32::consts::SQRT_2 * (1.0 + costs.risk_at_wall.max(0.0));
        // A power of two, so that the ring's index is a mask, not a division.
        let ring = ((widest / side) as usize + 2).next_power_of_two();
        let mut buckets: Vec<Vec<(u32, u32)>> = vec![Vec::new(); ring];
        let bucket = |d: f32| (d * per_bucket) as usize;
        // Blocks are queued by their coordinates: no division to find them again.
        let (gx, gy) = (goal.0 as u32 / BLOCK as u32, goal.1 as u32 / BLOCK as u32);
        buckets[0].push((gx, gy));
        let (mut current, mut queued) = (0usize, 1usize);
        while queued > 0 {
            let Some((bx, by)) = buckets[current & (ring - 1)].pop() else {
                current += 1;
                continue;
            };
            queued -= 1;
            let b = bx as usize + by as usize * columns;
            let d = to_goal[b];
            // Queued again since, at a lower cost: this entry is stale.
            if bucket(d) != current {
                continue;
            }
            let own = cheapest[b];
            for (dx, dy, length) in STEPS {
                let (nx, ny) = (bx as i32 + dx, by as i32 + dy);
                if nx < 0 || ny < 0 || nx >= columns as i32 || ny >= rows as i32 {
                    continue;
                }
                let n = nx as usize + ny as usize * columns;
                let theirs = cheapest[n];
                if theirs == f32::INFINITY {
                    continue;
                }
                let next = d + side * length as f32 * theirs.min(own);
                if next < to_goal[n] {
                    to_goal[n] = next;
                    buckets[bucket(next) & (ring - 1)].push((nx as u32, ny as u32));
                    queued += 1;
                }
            }
        }
        Heuristic::Guided {
            goal,
            columns,
            rows,
            to_goal,
        }
    }

    /// The coarse cost at cell (x, y), interpolated between the centres of the blocks round
    /// it: a block's own cost alone is flat across the block, and the search would flood each
    /// block before it found the way down to the next. Beside a block without a way, its own.
    #[inline]
    fn coarse(to_goal: &[f32], columns: usize, rows: usize, x: i32, y: i32) -> f32 {
        let side = BLOCK as f32;
        let (fx, fy) = ((x as f32 + 0.5) / side - 0.5, (y as f32 + 0.5) / side - 0.5);
        // Truncation is the floor here: below 0 is clamped to 0 anyway.
        let (bx, by) = ((fx.max(0.0) as usize) as f32, (fy.max(0.0) as usize) as f32);
        let (tx, ty) = ((fx - bx).clamp(0.0, 1.0), (fy - by).clamp(0.0, 1.0));
        let (x0, y0) = (bx as usize, by as usize);
        let (x1, y1) = ((x0 + 1).min(columns - 1), (y0 + 1).min(rows - 1));
        let at = |bx: usize, by: usize| to_goal[bx + by * columns];
        let corners = [at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1)];
        if corners.iter().any(|c| !c.is_finite()) {
            return to_goal[x as usize / BLOCK + y as usize / BLOCK * columns];
        }
        let top = corners[0] + (corners[1] - corners[0]) * tx;
        let bottom = corners[2] + (corners[3] - corners[2]) * tx;
        top + (bottom - top) * ty
    }

    #[inline]
    fn at(&self, x: i32, y: i32) -> f32 {
        match self {
            Heuristic::Zero => 0.0,
            Heuristic::Guided {
                goal,
                columns,
                rows,
                to_goal,
            } => {
                let octile = octile((x, y), *goal) as f32;
                let coarse = Self::coarse(to_goal, *columns, *rows, x, y);
                // The coarse way is a block's side or so too long or short at either end. A
                // thousandth more breaks ties towards the goal: among the many equally cheap
                // ways across open floor, the search follows one instead of all.
                let estimate = if coarse.is_finite() {
                    octile.max(coarse - 2.0 * BLOCK as f32)
                } else {
                    octile
                };
                estimate * 1.001
            }
        }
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
    let costs = Costs::of(grid, config);
    let target = match &goal {
        Goal::Cell(c) => {
            let Some(i) = grid.index(*c) else {
                return Err(PlanError::Unreachable { expanded: 0 });
            };
            Some(i)
        }
        Goal::Nearest(_) => None,
    };
    let heuristic = match target {
        Some(i) => Heuristic::guided(grid, &costs, grid.coords(i)),
        None => Heuristic::Zero,
    };
    SCRATCH.with(|scratch| {
        let mut scratch = scratch.borrow_mut();
        scratch.fit(n);
        let result = search(
            grid,
            config,
            &costs,
            &heuristic,
            &goal,
            target,
            start_i,
            &mut scratch,
        );
        scratch.reset();
        result
    })
}

/// The search's per-cell state, kept between plans on a thread: allocating and paging in some
/// megabytes per plan cost as much as the search. Only the cells touched are reset.
#[derive(Default)]
struct Scratch {
    g: Vec<f32>,
    parent: Vec<u32>,
    closed: Vec<bool>,
    touched: Vec<u32>,
}

impl Scratch {
    fn fit(&mut self, n: usize) {
        if self.g.len() < n {
            self.g.resize(n, f32::INFINITY);
            self.parent.resize(n, u32::MAX);
            self.closed.resize(n, false);
        }
    }

    fn reset(&mut self) {
        for &i in &self.touched {
            let i = i as usize;
            self.g[i] = f32::INFINITY;
            self.parent[i] = u32::MAX;
            self.closed[i] = false;
        }
        self.touched.clear();
    }
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

#[allow(clippy::too_many_arguments)]
fn search(
    grid: &VoronoiGrid,
    config: &PlannerConfig,
    costs: &Costs,
    heuristic: &Heuristic,
    goal: &Goal<'_>,
    target: Option<u32>,
    start_i: u32,
    scratch: &mut Scratch,
) -> Result<Plan, PlanError> {
    let (w, h) = (grid.width() as i32, grid.height() as i32);
    let Scratch {
        g,
        parent,
        closed,
        touched,
    } = scratch;
    let mut open = BinaryHeap::new();
    g[start_i as usize] = 0.0;
    touched.push(start_i);
    let (sx, sy) = grid.coords(start_i);
    open.push(open_key(heuristic.at(sx, sy), start_i));
    let mut expanded = 0;
    while let Some(Reverse(key)) = open.pop() {
        let cell = key as u32;
        let ci = cell as usize;
        if closed[ci] {
            continue;
        }
        closed[ci] = true;
        expanded += 1;
        let reached = match (goal, target) {
            (_, Some(t)) => cell == t,
            (Goal::Nearest(test), None) => test(grid.cell(cell)),
            (Goal::Cell(_), None) => false,
        };
        if reached {
            let mut cells = vec![grid.cell(cell)];
            let mut at = cell;
            while parent[at as usize] != u32::MAX {
                at = parent[at as usize];
                cells.push(grid.cell(at));
            }
            cells.reverse();
            return Ok(Plan {
                cells,
                cost: f64::from(g[ci]),
                expanded,
            });
        }
        if expanded >= config.max_expansions {
            break;
        }
        let cost = g[ci];
        let (x, y) = grid.coords(cell);
        let (here_status, _, _, here_clearance) = grid.cell_squared(cell);
        let here_allowed = !matches!(here_status, Status::Wall | Status::Restricted);
        let is_wall = |i: i32| grid.cell_squared(i as u32).0 == Status::Wall;
        for (dx, dy, length) in STEPS {
            let (nx, ny) = (x + dx, y + dy);
            if nx < 0 || ny < 0 || nx >= w || ny >= h {
                continue;
            }
            let ni = (nx + ny * w) as u32;
            if closed[ni as usize] {
                continue;
            }
            let factor = match costs.factor(grid, ni) {
                Some(f) => f,
                None => {
                    // Out of the forbidden region the way it came in: away from the wall.
                    let (status, known, _, clearance) = grid.cell_squared(ni);
                    if known
                        && status != Status::Wall
                        && !here_allowed
                        && clearance > here_clearance
                    {
                        1.0 + costs.risk_at_wall
                    } else {
                        continue;
                    }
                }
            };
            // No corner cutting past a wall cell.
            if dx != 0 && dy != 0 && (is_wall(x + dx + y * w) || is_wall(x + (y + dy) * w)) {
                continue;
            }
            let tentative = cost + length as f32 * factor;
            if tentative < g[ni as usize] {
                if g[ni as usize] == f32::INFINITY {
                    touched.push(ni);
                }
                g[ni as usize] = tentative;
                parent[ni as usize] = cell;
                open.push(open_key(tentative + heuristic.at(nx, ny), ni));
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

    /// Rooms of 60 cells with doorways 24 cells wide between them.
    fn rooms() -> VoronoiGrid {
        let side = 300usize;
        let mut wall = vec![false; side * side];
        for line in (0..side).step_by(60).chain([side - 1]) {
            for along in 0..side {
                if line > 0 && line < side - 1 && (18..42).contains(&(along % 60)) {
                    continue;
                }
                wall[along + line * side] = true;
                wall[line + along * side] = true;
            }
        }
        let mut g = VoronoiGrid::new(VoronoiConfig::default(), 0.05, (0, 0), side, side);
        g.set_walls(&wall);
        g.mark_all_known();
        g
    }

    #[test]
    fn the_guided_search_finds_a_plan_nearly_as_cheap_as_the_cheapest_with_less_work() {
        let config = PlannerConfig::default();
        for (g, start, goal) in [
            (rooms(), (30, 30), (270, 270)),
            (rooms(), (270, 30), (30, 150)),
            (room_with_pillars(2), (12, 12), (187, 147)),
        ] {
            let guided = plan(&g, &config, start, Goal::Cell(goal)).unwrap();
            // Dijkstra to the same cell: the cheapest plan there is.
            let is_goal = |c: Cell| c == goal;
            let cheapest = plan(&g, &config, start, Goal::Nearest(&is_goal)).unwrap();
            assert!(
                guided.cost <= cheapest.cost * 1.1,
                "{start:?} to {goal:?}: {} against {}",
                guided.cost,
                cheapest.cost
            );
            assert!(guided.cost >= cheapest.cost * (1.0 - 1e-5));
            assert!(
                guided.expanded * 3 < cheapest.expanded,
                "expanded {} against {}",
                guided.expanded,
                cheapest.expanded
            );
        }
    }
}
