//! The Voronoi grid (ALGORITHMS §4): where the robot may go and the lines it follows.
//!
//! Phase one finds the walls (occupied cells) and the forbidden region around them: cells
//! closer to a wall than the robot's radius plus a margin (the robot's centre may not enter them:
//! it would touch). Phase two expands up to a safety margin beyond that, and finds the skeleton:
//! cells equidistant from two different walls (the generalised Voronoi diagram), plus the
//! "horizon" at the margin's limit in open areas, so that there the robot follows the wall at a
//! fixed clearance rather than heading for a far-away medial axis.
//!
//! Two wall cells closer together than the robot's width (twice the forbidden radius) count as
//! one wall: a gap too narrow for the robot separates nothing and makes no skeleton. The test is
//! made pairwise, on the two nearest wall cells of neighbouring cells (as Lau et al. test
//! adjacency rather than wall identities), which also finds the mid-line of a dead end formed by
//! a single U-shaped wall.
//!
//! Distances come from a [`DistanceMap`], updated incrementally when cells change; only the cells
//! whose nearest wall changed, and their neighbours, are classified again.

use super::distance::{DistanceMap, FAR};
use crate::slam::grid::{Cell, OccupancyGrid, cell_at, cell_center};
use glam::DVec2;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The Voronoi grid's parameters (`[voronoi]`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct VoronoiConfig {
    /// Radius around a wall the robot's centre may not enter (m): its footprint radius (0.30 m
    /// for the simulated robot) plus a margin for the map's and the pose's errors.
    pub restricted: f64,
    /// Radius of the partially restricted zone (m, at least `restricted`): the planner avoids
    /// it, but a robot already inside may drive out.
    pub partial: f64,
    /// Safety margin expanded beyond the partial zone (m); the horizon lies at its end.
    pub expand: f64,
    /// A cell is a wall above this log-odds (0: as likely occupied as not).
    pub wall_log_odds: f32,
    /// A cell has been seen if its log-odds is farther than this from 0.
    pub known_log_odds: f32,
}

impl Default for VoronoiConfig {
    fn default() -> Self {
        Self {
            restricted: 0.35,
            partial: 0.35,
            expand: 0.5,
            wall_log_odds: 0.5,
            known_log_odds: 0.1,
        }
    }
}

/// What a cell is to the robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Status {
    /// Occupied.
    Wall,
    /// The robot's centre may not be here: it would touch a wall.
    Restricted,
    /// Close to a wall: avoided by plans.
    PartiallyRestricted,
    /// Within the safety margin.
    Expansion,
    /// Farther from any wall than the margin.
    Vacant,
}

/// Thresholds in cells.
#[derive(Clone, Copy, Debug)]
struct Limits {
    restricted: f64,
    expand: f64,
    /// Squared distance (cells²) above which two wall cells belong to different walls.
    separation: i64,
    /// The same thresholds as squared distances (cells², rounded down: a cell's squared
    /// distance is a whole number), so classifying takes no square root.
    restricted_squared: u32,
    partial_squared: u32,
    expand_squared: u32,
    /// The horizon's outer edge, half a diagonal beyond the margin.
    horizon_squared: u32,
}

impl Limits {
    fn new(config: &VoronoiConfig, resolution: f64) -> Self {
        // Within a rounding error of a whole number of cells is that number (0.35 / 0.05).
        let cells = |m: f64| (m / resolution - 1e-9).ceil();
        let restricted = cells(config.restricted);
        let partial = cells(config.partial).max(restricted);
        let expand = (config.expand / resolution).round() + partial;
        let connection = 2.0 * restricted;
        let squared = |d: f64| (d * d).floor().min(f64::from(u32::MAX - 1)) as u32;
        Self {
            restricted,
            expand,
            separation: (connection * connection) as i64,
            restricted_squared: squared(restricted),
            partial_squared: squared(partial),
            expand_squared: squared(expand),
            horizon_squared: squared(expand + 1.5),
        }
    }

    /// How far distances must be propagated (cells): the horizon is a cell beyond the margin;
    /// one more so its test has neighbours.
    fn reach(&self) -> f64 {
        self.expand + 3.0
    }
}

/// The Voronoi grid of a rectangular window of the map.
#[derive(Clone, Debug)]
pub struct VoronoiGrid {
    config: VoronoiConfig,
    resolution: f64,
    /// The map cell of window cell (0, 0).
    origin: Cell,
    limits: Limits,
    distance: DistanceMap,
    status: Vec<Status>,
    skeleton: Vec<bool>,
    known: Vec<bool>,
    /// Scratch: cells queued for classification.
    pending: Vec<bool>,
}

impl VoronoiGrid {
    /// An empty grid (no walls, nothing known) over `width` × `height` cells of side
    /// `resolution`, its cell (0, 0) being map cell `origin`.
    pub fn new(
        config: VoronoiConfig,
        resolution: f64,
        origin: Cell,
        width: usize,
        height: usize,
    ) -> Self {
        let limits = Limits::new(&config, resolution);
        let n = width * height;
        Self {
            config,
            resolution,
            origin,
            limits,
            distance: DistanceMap::new(width, height, limits.reach()),
            status: vec![Status::Vacant; n],
            skeleton: vec![false; n],
            known: vec![false; n],
            pending: vec![false; n],
        }
    }

    /// The grid of the walls of `wall` (row-major over `width` × `height` cells, nothing known
    /// yet), computed at once: what [`VoronoiGrid::new`] then [`VoronoiGrid::set_walls`] give,
    /// without first building the empty grid.
    pub fn of_walls(
        config: VoronoiConfig,
        resolution: f64,
        origin: Cell,
        (width, height): (usize, usize),
        wall: &[bool],
    ) -> Self {
        assert_eq!(wall.len(), width * height, "mask of another size");
        let limits = Limits::new(&config, resolution);
        let distance = DistanceMap::of_mask(width, height, limits.reach(), wall);
        let n = width * height;
        let (mut status, mut skeleton) = (Vec::new(), Vec::new());
        classify_all(&distance, &limits, &mut status, &mut skeleton);
        Self {
            config,
            resolution,
            origin,
            limits,
            distance,
            status,
            skeleton,
            known: vec![false; n],
            pending: vec![false; n],
        }
    }

    /// The grid of the whole of `map` (its known extent, plus a margin).
    pub fn of_map(config: VoronoiConfig, map: &OccupancyGrid) -> Self {
        Self::of_map_and(config, map, &[])
    }

    /// As [`VoronoiGrid::of_map`], with `extra` obstacle points within it (ones the laser
    /// cannot see) walls too.
    pub fn of_map_and(config: VoronoiConfig, map: &OccupancyGrid, extra: &[DVec2]) -> Self {
        let margin = 2;
        let (lo, hi) = map.cell_bounds().unwrap_or(((0, 0), (0, 0)));
        let origin = (lo.0 - margin, lo.1 - margin);
        let width = (hi.0 - lo.0 + 1 + 2 * margin) as usize;
        let height = (hi.1 - lo.1 + 1 + 2 * margin) as usize;
        Self::of_window(config, map, origin, (width, height), extra)
    }

    /// The grid of the square of side `side` (m) centred on `centre`, from `map` and `extra`
    /// obstacle points (the latest scan's returns: people walking past are walls too).
    pub fn around(
        config: VoronoiConfig,
        map: &OccupancyGrid,
        centre: DVec2,
        side: f64,
        extra: &[DVec2],
    ) -> Self {
        let cells = (side / map.resolution()).ceil() as i32;
        let c = map.cell_of(centre);
        let origin = (c.0 - cells / 2, c.1 - cells / 2);
        let size = (cells.max(0) as usize, cells.max(0) as usize);
        Self::of_window(config, map, origin, size, extra)
    }

    fn of_window(
        config: VoronoiConfig,
        map: &OccupancyGrid,
        origin: Cell,
        size: (usize, usize),
        extra: &[DVec2],
    ) -> Self {
        let (wall, known) = window_masks(&config, map, origin, size, extra);
        let mut grid = Self::of_walls(config, map.resolution(), origin, size, &wall);
        grid.known = known;
        grid
    }

    /// Takes the walls of `map` within the window, and `extra` obstacle points, as they are now:
    /// only the cells that changed are propagated and classified again.
    pub fn update(&mut self, map: &OccupancyGrid, extra: &[DVec2]) {
        let size = (self.width(), self.height());
        let (wall, known) = window_masks(&self.config, map, self.origin, size, extra);
        self.known = known;
        self.set_walls(&wall);
    }

    /// Takes the walls as a mask over the window (row-major), e.g. for tests and benchmarks.
    /// Few changes are propagated; many (a new grid, a corrected map) rebuild it all.
    pub fn set_walls(&mut self, wall: &[bool]) {
        let (mut occupied, mut freed) = (Vec::new(), Vec::new());
        for (i, &is_wall) in wall.iter().enumerate() {
            let i = i as u32;
            match (is_wall, self.distance.is_occupied(i)) {
                (true, false) => occupied.push(i),
                (false, true) => freed.push(i),
                _ => {}
            }
        }
        // A changed wall cell makes the brushfire visit the disc of the margin around it; the
        // transform visits every cell a few times.
        let reach = self.limits.expand as usize + 3;
        if (occupied.len() + freed.len()) * reach * reach * REBUILD_FRACTION > wall.len() {
            self.rebuild(wall);
        } else {
            self.apply(&occupied, &freed);
        }
    }

    /// Computes the whole grid afresh from a wall mask over the window (row-major).
    pub fn rebuild(&mut self, wall: &[bool]) {
        self.distance.rebuild(wall);
        classify_all(
            &self.distance,
            &self.limits,
            &mut self.status,
            &mut self.skeleton,
        );
    }

    /// Cells (window indices) that became walls and cells that stopped being walls: the
    /// distances around them are updated and the cells whose nearest wall changed classified
    /// again. Cost grows with the cells that change, not with the window.
    pub fn apply(&mut self, occupied: &[u32], freed: &[u32]) {
        for &i in occupied {
            self.distance.occupy(i);
        }
        for &i in freed {
            self.distance.clear(i);
        }
        self.distance.update();
        let changed: Vec<u32> = self.distance.changed().to_vec();
        let mut todo = Vec::with_capacity(changed.len() * 2);
        for c in changed {
            let (x, y) = self.distance.coords(c);
            for dy in -1..=1 {
                for dx in -1..=1 {
                    if let Some(n) = self.distance.index(x + dx, y + dy)
                        && !self.pending[n as usize]
                    {
                        self.pending[n as usize] = true;
                        todo.push(n);
                    }
                }
            }
        }
        for i in todo {
            self.pending[i as usize] = false;
            let (status, skeleton) = classify(&self.distance, &self.limits, i);
            self.status[i as usize] = status;
            self.skeleton[i as usize] = skeleton;
        }
    }

    /// Marks every cell known (for worlds given as masks).
    pub fn mark_all_known(&mut self) {
        self.known.fill(true);
    }

    /// What a planner needs of window cell `i`: its status, whether it has been seen, whether it
    /// is on the skeleton, and its clearance (m).
    #[inline]
    pub fn cell_info(&self, i: u32) -> (Status, bool, bool, f64) {
        let c = i as usize;
        (
            self.status[c],
            self.known[c],
            self.skeleton[c],
            self.distance.distance(i) * self.resolution,
        )
    }

    /// As [`VoronoiGrid::cell_info`], with the clearance as the squared distance to the nearest
    /// wall in cells² ([`FAR`] beyond the margin): no square root in a planner's inner loop.
    #[inline]
    pub fn cell_squared(&self, i: u32) -> (Status, bool, bool, u32) {
        let c = i as usize;
        (
            self.status[c],
            self.known[c],
            self.skeleton[c],
            self.distance.squared(i),
        )
    }

    /// Whether each window cell has been seen, row-major.
    pub fn known_cells(&self) -> &[bool] {
        &self.known
    }

    /// What each window cell is, row-major.
    pub fn statuses(&self) -> &[Status] {
        &self.status
    }

    /// The window coordinates of index `i`.
    #[inline]
    pub fn coords(&self, i: u32) -> (i32, i32) {
        self.distance.coords(i)
    }

    /// Width (cells).
    pub fn width(&self) -> usize {
        self.distance.width()
    }

    /// Height (cells).
    pub fn height(&self) -> usize {
        self.distance.height()
    }

    /// Cell side (m).
    pub fn resolution(&self) -> f64 {
        self.resolution
    }

    /// The map cell of the window's cell (0, 0).
    pub fn origin(&self) -> Cell {
        self.origin
    }

    /// The window index of map cell `c`, if inside.
    pub fn index(&self, c: Cell) -> Option<u32> {
        self.distance
            .index(c.0 - self.origin.0, c.1 - self.origin.1)
    }

    /// The map cell of window index `i`.
    pub fn cell(&self, i: u32) -> Cell {
        let (x, y) = self.distance.coords(i);
        (x + self.origin.0, y + self.origin.1)
    }

    /// The map cell containing `p`.
    pub fn cell_of(&self, p: DVec2) -> Cell {
        cell_at(p, self.resolution)
    }

    /// The centre of map cell `c` (m).
    pub fn center_of(&self, c: Cell) -> DVec2 {
        cell_center(c, self.resolution)
    }

    /// What map cell `c` is; outside the window, as far from walls as can be.
    pub fn status(&self, c: Cell) -> Status {
        self.index(c)
            .map_or(Status::Vacant, |i| self.status[i as usize])
    }

    /// Whether map cell `c` is on the skeleton.
    pub fn is_skeleton(&self, c: Cell) -> bool {
        self.index(c).is_some_and(|i| self.skeleton[i as usize])
    }

    /// Whether map cell `c` has been seen.
    pub fn is_known(&self, c: Cell) -> bool {
        self.index(c).is_some_and(|i| self.known[i as usize])
    }

    /// Whether the robot's centre may be at map cell `c` (not a wall, not restricted).
    pub fn is_allowed(&self, c: Cell) -> bool {
        !matches!(self.status(c), Status::Wall | Status::Restricted)
    }

    /// Distance from map cell `c` to the nearest wall (m), infinite beyond the margin.
    pub fn clearance(&self, c: Cell) -> f64 {
        self.index(c).map_or(f64::INFINITY, |i| {
            self.distance.distance(i) * self.resolution
        })
    }

    /// The nearest wall cell of map cell `c`, within the margin.
    pub fn nearest_wall(&self, c: Cell) -> Option<Cell> {
        self.index(c)
            .and_then(|i| self.distance.nearest(i))
            .map(|n| self.cell(n))
    }

    /// The margin's end from walls (m): beyond it, cells are vacant.
    pub fn expansion_limit(&self) -> f64 {
        self.limits.expand * self.resolution
    }

    /// The forbidden radius (m).
    pub fn restricted_radius(&self) -> f64 {
        self.limits.restricted * self.resolution
    }

    /// Skeleton cells, as map cells.
    pub fn skeleton_cells(&self) -> impl Iterator<Item = Cell> + '_ {
        self.skeleton
            .iter()
            .enumerate()
            .filter(|(_, s)| **s)
            .map(|(i, _)| self.cell(i as u32))
    }
}

/// The walls and the cells seen of the `size` window at `origin` of `map`, and `extra` obstacle
/// points (walls, and seen), each row-major over the window.
fn window_masks(
    config: &VoronoiConfig,
    map: &OccupancyGrid,
    origin: Cell,
    (width, height): (usize, usize),
    extra: &[DVec2],
) -> (Vec<bool>, Vec<bool>) {
    let n = width * height;
    let (mut wall, mut known) = (vec![false; n], vec![false; n]);
    for y in 0..height {
        for x in 0..width {
            let i = x + y * width;
            let l = map.log_odds((origin.0 + x as i32, origin.1 + y as i32));
            wall[i] = l > config.wall_log_odds;
            known[i] = l.abs() > config.known_log_odds;
        }
    }
    for p in extra {
        let c = map.cell_of(*p);
        let (x, y) = (c.0 - origin.0, c.1 - origin.1);
        if x >= 0 && y >= 0 && (x as usize) < width && (y as usize) < height {
            let i = x as usize + y as usize * width;
            wall[i] = true;
            known[i] = true;
        }
    }
    (wall, known)
}

/// When the discs of the margin round the changed cells would cover this fraction of the grid
/// (as 1/n), a whole rebuild is cheaper than propagating the changes.
const REBUILD_FRACTION: usize = 4;

/// Every cell's status and whether it is on the skeleton, into `status` and `skeleton` (their
/// old contents replaced, their buffers reused), cells in parallel.
fn classify_all(
    distance: &DistanceMap,
    limits: &Limits,
    status: &mut Vec<Status>,
    skeleton: &mut Vec<bool>,
) {
    let n = (distance.width() * distance.height()) as u32;
    (0..n)
        .into_par_iter()
        .map(|i| classify(distance, limits, i))
        .unzip_into_vecs(status, skeleton);
}

/// The status of cell `i` and whether it is on the skeleton.
fn classify(distance: &DistanceMap, l: &Limits, i: u32) -> (Status, bool) {
    // FAR (nothing within reach) is above every threshold.
    let d = distance.squared(i);
    let status = if distance.is_occupied(i) {
        Status::Wall
    } else if d <= l.restricted_squared {
        Status::Restricted
    } else if d <= l.partial_squared {
        Status::PartiallyRestricted
    } else if d <= l.expand_squared {
        Status::Expansion
    } else {
        Status::Vacant
    };
    let skeleton = match status {
        Status::Wall | Status::Restricted | Status::PartiallyRestricted => false,
        // The horizon: a contour just beyond the margin.
        Status::Vacant => d <= l.horizon_squared,
        Status::Expansion => between_two_walls(distance, l, i),
    };
    (status, skeleton)
}

/// Whether `i` lies where two walls are equally near: a 4-neighbour's nearest wall cell
/// belongs to another wall (is farther from `i`'s than the robot's width), and `i` is the
/// more stable of the two (Lau: the one the other's wall is relatively nearer to; both on a
/// tie), so the line is one or two cells wide.
fn between_two_walls(distance: &DistanceMap, l: &Limits, i: u32) -> bool {
    let Some(own) = distance.nearest(i) else {
        return false;
    };
    let (x, y) = distance.coords(i);
    let (ox, oy) = distance.coords(own);
    let squared = |(ax, ay): (i32, i32), (bx, by): (i32, i32)| {
        let (dx, dy) = (i64::from(ax - bx), i64::from(ay - by));
        dx * dx + dy * dy
    };
    for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
        let Some(n) = distance.index(x + dx, y + dy) else {
            continue;
        };
        let Some(theirs) = distance.nearest(n) else {
            continue;
        };
        let t = distance.coords(theirs);
        if squared((ox, oy), t) <= l.separation {
            continue;
        }
        let mine = i64::from(distance.squared(i));
        let their_d = i64::from(distance.squared(n));
        if mine == i64::from(FAR) || their_d == i64::from(FAR) {
            continue;
        }
        let stability_here = squared((x, y), t) - mine;
        let stability_there = squared((x + dx, y + dy), (ox, oy)) - their_d;
        if stability_here >= 0 && stability_here <= stability_there {
            return true;
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A grid from rows of text: `#` wall, `.` free; row 0 at the top is the highest y.
    fn grid_of(rows: &[&str]) -> VoronoiGrid {
        let height = rows.len();
        let width = rows[0].len();
        let mut wall = vec![false; width * height];
        for (r, row) in rows.iter().enumerate() {
            let y = height - 1 - r;
            for (x, ch) in row.chars().enumerate() {
                wall[x + y * width] = ch == '#';
            }
        }
        let mut g = VoronoiGrid::new(VoronoiConfig::default(), 0.05, (0, 0), width, height);
        g.set_walls(&wall);
        g.mark_all_known();
        g
    }

    /// A corridor `inner` cells wide between two walls, `length` cells long.
    fn corridor(inner: usize, length: usize) -> VoronoiGrid {
        let wall = "#".repeat(length);
        let free = ".".repeat(length);
        let mut rows = vec![free.as_str(); 4];
        rows.push(wall.as_str());
        rows.extend(std::iter::repeat_n(free.as_str(), inner));
        rows.push(wall.as_str());
        rows.extend(std::iter::repeat_n(free.as_str(), 4));
        grid_of(&rows)
    }

    #[test]
    fn a_corridors_skeleton_is_its_mid_line() {
        // 1.2 m between the walls (rows 4 and 29 from the bottom: 24 free cells).
        let g = corridor(24, 120);
        let (low, high) = (4, 29);
        let mid = f64::from(low + high) / 2.0;
        for x in 20..100 {
            let on: Vec<i32> = (low + 1..high).filter(|&y| g.is_skeleton((x, y))).collect();
            assert!(!on.is_empty() && on.len() <= 2, "column {x}: {on:?}");
            for y in on {
                assert!(
                    (f64::from(y) - mid).abs() <= 1.0,
                    "column {x}: skeleton at {y}"
                );
            }
            // The forbidden band is the robot's radius plus the margin from each wall.
            assert_eq!(g.status((x, low + 7)), Status::Restricted);
            assert_eq!(g.status((x, low + 8)), Status::Expansion);
        }
    }

    #[test]
    fn a_gap_narrower_than_the_robot_makes_no_skeleton_through_it() {
        // A wall across a wide room with a 0.5 m gap (10 cells): the robot (0.7 m across with
        // its margin) cannot pass, so no skeleton line crosses the wall there.
        let width = 120;
        let height = 80;
        let mut wall = vec![false; width * height];
        for x in 0..width {
            if !(55..65).contains(&x) {
                wall[x + 40 * width] = true;
            }
        }
        let mut g = VoronoiGrid::new(VoronoiConfig::default(), 0.05, (0, 0), width, height);
        g.set_walls(&wall);
        for y in 30..50 {
            for x in 50..70 {
                assert!(!g.is_skeleton((x, y)), "skeleton at {x} {y}");
            }
        }
        for x in 55..65 {
            assert!(!g.is_allowed((x, 40)));
        }
        // A gap of 1.0 m (20 cells) lets the robot through, and the skeleton goes with it.
        let mut wide = vec![false; width * height];
        for x in 0..width {
            if !(50..70).contains(&x) {
                wide[x + 40 * width] = true;
            }
        }
        g.set_walls(&wide);
        assert!(
            (35..46).all(|y| (57..63).any(|x| g.is_skeleton((x, y)))),
            "no skeleton through the 1 m gap"
        );
        assert!(g.is_allowed((60, 40)));
    }

    #[test]
    fn open_space_has_a_horizon_at_the_margin_from_a_lone_wall() {
        let width = 100;
        let mut wall = vec![false; width * width];
        for x in 10..90 {
            wall[x + 10 * width] = true;
        }
        let mut g = VoronoiGrid::new(VoronoiConfig::default(), 0.05, (0, 0), width, width);
        g.set_walls(&wall);
        let limit = (g.expansion_limit() / 0.05).round() as i32;
        for x in 30..70 {
            let on: Vec<i32> = (11..60).filter(|&y| g.is_skeleton((x, y))).collect();
            assert!(!on.is_empty(), "column {x}");
            assert!(
                on.iter().all(|&y| (y - 10 - limit).abs() <= 2),
                "column {x}: {on:?}, horizon expected at {}",
                10 + limit
            );
        }
    }

    #[test]
    fn an_incremental_update_gives_what_a_rebuild_gives() {
        let mut g = corridor(24, 120);
        let mut walls: Vec<bool> = (0..g.status.len())
            .map(|i| g.distance.is_occupied(i as u32))
            .collect();
        // Someone stands in the corridor, then leaves: propagated (`apply`), not rebuilt.
        let person: Vec<u32> = [(60, 17), (61, 17), (60, 18), (61, 18)]
            .iter()
            .map(|&(x, y)| (x + y * 120) as u32)
            .collect();
        for &i in &person {
            walls[i as usize] = true;
        }
        g.apply(&person, &[]);
        let mut fresh = VoronoiGrid::new(VoronoiConfig::default(), 0.05, (0, 0), 120, g.height());
        fresh.rebuild(&walls);
        assert_eq!(g.status, fresh.status);
        assert_eq!(g.skeleton, fresh.skeleton);
        assert!(!g.is_allowed((60, 22)));
        g.apply(&[], &person);
        let again = corridor(24, 120);
        assert_eq!(g.status, again.status);
        assert_eq!(g.skeleton, again.skeleton);
    }

    #[test]
    fn a_grid_built_at_once_is_the_grid_set_on_an_empty_one() {
        // Rooms and scattered boxes, tall enough that the column pass runs in several bands.
        let (width, height) = (90, 160);
        let mut rng = crate::rng::Rng::new(3, "voronoi of walls");
        let mut wall = vec![false; width * height];
        for y in 0..height {
            for x in 0..width {
                let room_wall = (x % 45 == 0 || y % 40 == 0) && !(15..30).contains(&(x % 45));
                wall[x + y * width] = room_wall || rng.uniform() < 0.004;
            }
        }
        let at_once = VoronoiGrid::of_walls(
            VoronoiConfig::default(),
            0.05,
            (3, -4),
            (width, height),
            &wall,
        );
        let mut set = VoronoiGrid::new(VoronoiConfig::default(), 0.05, (3, -4), width, height);
        set.set_walls(&wall);
        assert_eq!(at_once.status, set.status);
        assert_eq!(at_once.skeleton, set.skeleton);
        assert!(at_once.skeleton.iter().filter(|&&k| k).count() > 100);
        for i in 0..(width * height) as u32 {
            assert_eq!(
                at_once.distance.squared(i),
                set.distance.squared(i),
                "cell {i}"
            );
            assert_eq!(at_once.cell(i), set.cell(i));
        }
    }
}
