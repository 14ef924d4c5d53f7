//! Correlative scan matching by branch and bound (Olson 2009; Hess et al. 2016): the exhaustive
//! search of a translation × rotation window for the pose that puts most scan points on walls,
//! made fast by precomputed coarse grids whose cells hold the best value below them, so whole
//! blocks of translations are ruled out at once. The result is then refined sub-cell by
//! Gauss–Newton on the interpolated field. Used where an iterative matcher has no good first
//! guess: loop closures, and the tracker's recovery after a gap in the data.

use crate::geom::{Pose2, floor_i32};
use glam::{DMat3, DVec2, DVec3};

/// Coarsest level: blocks of 2^6 = 64 cells (3.2 m at 0.05 m).
const LEVELS: usize = 7;

/// How close each grid cell is to a wall, in [0, 1], with its coarse maxima for the search.
#[derive(Clone, Debug)]
pub struct LikelihoodField {
    resolution: f64,
    /// Position of the corner of cell (0, 0) of the padded arrays.
    origin: DVec2,
    width: usize,
    height: usize,
    /// Level h: each cell the maximum of the 2^h × 2^h block starting at it, quantised to u8.
    levels: Vec<Vec<u8>>,
}

impl LikelihoodField {
    /// The field of occupied cells (indices at `resolution` metres, cell (0, 0) with its corner
    /// at the origin; repeats are harmless), each spread as a Gaussian of `sigma` metres (the
    /// laser's and the map's blur). None without cells.
    pub fn from_cells(cells: &[(i32, i32)], resolution: f64, sigma: f64) -> Option<Self> {
        let lo = cells
            .iter()
            .copied()
            .reduce(|a, b| (a.0.min(b.0), a.1.min(b.1)))?;
        let hi = cells
            .iter()
            .copied()
            .reduce(|a, b| (a.0.max(b.0), a.1.max(b.1)))?;
        let res = resolution;
        let spread = (2.5 * sigma / res).ceil().max(1.0) as i32;
        let pad = (1usize << (LEVELS - 1)) as i32 + spread;
        let width = (hi.0 - lo.0 + 1 + 2 * pad) as usize;
        let height = (hi.1 - lo.1 + 1 + 2 * pad) as usize;
        let base = (lo.0 - pad, lo.1 - pad);
        let mut field = vec![0u8; width * height];
        let mut kernel = Vec::new();
        for dy in -spread..=spread {
            for dx in -spread..=spread {
                let d2 = f64::from(dx * dx + dy * dy) * res * res;
                let v = (-d2 / (2.0 * sigma * sigma)).exp();
                if v > 0.02 {
                    kernel.push((dx, dy, (v * 255.0).round() as u8));
                }
            }
        }
        for &(x, y) in cells {
            let (cx, cy) = (x - base.0, y - base.1);
            for &(dx, dy, v) in &kernel {
                let i = (cy + dy) as usize * width + (cx + dx) as usize;
                field[i] = field[i].max(v);
            }
        }
        let mut levels = vec![field];
        for h in 1..LEVELS {
            let s = 1usize << (h - 1);
            let below = &levels[h - 1];
            // The maximum over the 2 × 2 blocks of level h − 1 cells, s apart, taken along rows
            // then along columns (cells past the edge count as 0).
            let mut along_rows = vec![0u8; width * height];
            for (row, out) in below
                .chunks_exact(width)
                .zip(along_rows.chunks_exact_mut(width))
            {
                let split = width.saturating_sub(s);
                for x in 0..split {
                    out[x] = row[x].max(row[x + s]);
                }
                out[split..].copy_from_slice(&row[split..]);
            }
            let mut next = along_rows.clone();
            for y in 0..height.saturating_sub(s) {
                let (upper, lower) = along_rows.split_at((y + s) * width);
                let (here, there) = (&upper[y * width..(y + 1) * width], &lower[..width]);
                for ((out, a), b) in next[y * width..(y + 1) * width]
                    .iter_mut()
                    .zip(here)
                    .zip(there)
                {
                    *out = (*a).max(*b);
                }
            }
            levels.push(next);
        }
        Some(Self {
            resolution: res,
            origin: DVec2::new(f64::from(base.0) * res, f64::from(base.1) * res),
            width,
            height,
            levels,
        })
    }

    #[inline]
    fn at(&self, level: usize, x: i32, y: i32) -> u8 {
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height {
            0
        } else {
            self.levels[level][y as usize * self.width + x as usize]
        }
    }

    fn cell_of(&self, p: DVec2) -> (i32, i32) {
        let g = (p - self.origin) / self.resolution;
        (floor_i32(g.x), floor_i32(g.y))
    }

    /// Bilinear field value in [0, 1] at `p`, and its gradient (per metre).
    fn value_and_gradient(&self, p: DVec2) -> (f64, DVec2) {
        let g = (p - self.origin) / self.resolution - DVec2::splat(0.5);
        let (x0, y0) = (g.x.floor(), g.y.floor());
        let (fx, fy) = (g.x - x0, g.y - y0);
        let (ix, iy) = (x0 as i32, y0 as i32);
        let v = |x, y| f64::from(self.at(0, x, y)) / 255.0;
        let (v00, v10, v01, v11) = (v(ix, iy), v(ix + 1, iy), v(ix, iy + 1), v(ix + 1, iy + 1));
        let value = (1.0 - fy) * ((1.0 - fx) * v00 + fx * v10) + fy * ((1.0 - fx) * v01 + fx * v11);
        let dx = ((1.0 - fy) * (v10 - v00) + fy * (v11 - v01)) / self.resolution;
        let dy = ((1.0 - fx) * (v01 - v00) + fx * (v11 - v10)) / self.resolution;
        (value, DVec2::new(dx, dy))
    }

    /// Mean interpolated field value of `points` placed by `pose`.
    pub fn score(&self, pose: Pose2, points: &[DVec2]) -> f64 {
        if points.is_empty() {
            return 0.0;
        }
        points
            .iter()
            .map(|p| self.value_and_gradient(pose.transform_point(*p)).0)
            .sum::<f64>()
            / points.len() as f64
    }
}

/// Where to search around the first guess.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SearchWindow {
    /// Half-width of the translation window (m).
    pub linear: f64,
    /// Half-width of the rotation window (rad).
    pub angular: f64,
}

/// A match found by the search.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Match {
    /// The pose of the points' frame in the field's frame.
    pub pose: Pose2,
    /// Mean field value of the points there, in [0, 1].
    pub score: f64,
    /// Gauss–Newton curvature of the score at the match (x, y, θ), per point: how well each
    /// direction is pinned down (a corridor leaves its length weak).
    pub curvature: DMat3,
}

struct Candidate {
    angle: usize,
    dx: i32,
    dy: i32,
    score: u32,
}

/// The scan's points at one rotation of the search, as the grid cells they fall in with no
/// translation. The search scores each point at every offset of its window: a point whose
/// cell stays inside the field at every offset is kept as its index into the field's arrays
/// (one add per score, most of a search's time); the few near the field's edge keep their
/// cells and are looked up with bounds; a point outside the field at every offset adds
/// nothing and is dropped.
struct Rotation {
    theta: f64,
    inside: Vec<u32>,
    edge: Vec<(i32, i32)>,
}

impl Rotation {
    fn new(field: &LikelihoodField, pose: Pose2, points: &[DVec2], cells: i32) -> Self {
        let (w, h) = (field.width as i32, field.height as i32);
        let mut inside = Vec::with_capacity(points.len());
        let mut edge = Vec::new();
        for p in points {
            let (x, y) = field.cell_of(pose.transform_point(*p));
            if x - cells >= 0 && x + cells < w && y - cells >= 0 && y + cells < h {
                inside.push((y * w + x) as u32);
            } else if x + cells >= 0 && x - cells < w && y + cells >= 0 && y - cells < h {
                edge.push((x, y));
            }
        }
        Self {
            theta: pose.theta,
            inside,
            edge,
        }
    }

    /// Sum of the level's values under the points moved by (`dx`, `dy`) cells, each within
    /// the window the rotation was made for.
    #[inline]
    fn total(&self, field: &LikelihoodField, level: usize, dx: i32, dy: i32) -> u32 {
        let values = &field.levels[level];
        let shift = i64::from(dy) * field.width as i64 + i64::from(dx);
        let mut sum = 0u32;
        for &i in &self.inside {
            sum += u32::from(values[(i64::from(i) + shift) as usize]);
        }
        for &(x, y) in &self.edge {
            sum += u32::from(field.at(level, x + dx, y + dy));
        }
        sum
    }
}

/// How the discrete search space is covered.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Strategy {
    /// Branch and bound over the coarse maxima (the default).
    BranchAndBound,
    /// Every translation and rotation scored: the reference the bound must agree with.
    Exhaustive,
}

/// Finds the pose within `window` of `guess` that scores best, if any scores at least
/// `min_score`; `points` are in the frame whose pose is sought.
pub fn search(
    field: &LikelihoodField,
    points: &[DVec2],
    guess: Pose2,
    window: SearchWindow,
    min_score: f64,
) -> Option<Match> {
    search_with(
        field,
        points,
        guess,
        window,
        min_score,
        Strategy::BranchAndBound,
    )
}

/// [`search`] with a choice of strategy.
pub fn search_with(
    field: &LikelihoodField,
    points: &[DVec2],
    guess: Pose2,
    window: SearchWindow,
    min_score: f64,
    strategy: Strategy,
) -> Option<Match> {
    if points.is_empty() {
        return None;
    }
    let res = field.resolution;
    let reach = points.iter().map(|p| p.length()).fold(res, f64::max);
    // An angle step that moves the farthest point by about one cell.
    let angle_step = (1.0 - res * res / (2.0 * reach * reach))
        .clamp(-1.0, 1.0)
        .acos()
        .max(1e-4);
    let angles = (window.angular / angle_step).ceil() as i32;
    let cells = (window.linear / res).ceil() as i32;
    let rotated: Vec<Rotation> = (-angles..=angles)
        .map(|k| {
            let theta = guess.theta + f64::from(k) * angle_step;
            let pose = Pose2::new(guess.x, guess.y, theta);
            Rotation::new(field, pose, points, cells)
        })
        .collect();
    let total = |angle: usize, dx: i32, dy: i32, level: usize| -> u32 {
        rotated[angle].total(field, level, dx, dy)
    };
    let threshold = (min_score * 255.0 * points.len() as f64).ceil() as u32;
    let best = match strategy {
        Strategy::BranchAndBound => branch_and_bound(&rotated, cells, threshold, &total),
        Strategy::Exhaustive => exhaustive(rotated.len(), cells, threshold, &total),
    }?;
    let coarse = Pose2::new(
        guess.x + f64::from(best.dx) * res,
        guess.y + f64::from(best.dy) * res,
        rotated[best.angle].theta,
    );
    let (pose, curvature) = refine(field, coarse, points);
    let score = field.score(pose, points);
    (score >= min_score).then_some(Match {
        pose,
        score,
        curvature,
    })
}

/// The best cell-level candidate scoring at least `threshold`, every one scored.
fn exhaustive(
    angles: usize,
    cells: i32,
    threshold: u32,
    total: &dyn Fn(usize, i32, i32, usize) -> u32,
) -> Option<Candidate> {
    let mut best: Option<Candidate> = None;
    for angle in 0..angles {
        for dx in -cells..=cells {
            for dy in -cells..=cells {
                let score = total(angle, dx, dy, 0);
                if score >= threshold && best.as_ref().is_none_or(|b| score > b.score) {
                    best = Some(Candidate {
                        angle,
                        dx,
                        dy,
                        score,
                    });
                }
            }
        }
    }
    best
}

/// The best cell-level candidate scoring at least `threshold`, by branch and bound.
fn branch_and_bound(
    rotated: &[Rotation],
    cells: i32,
    threshold: u32,
    total: &dyn Fn(usize, i32, i32, usize) -> u32,
) -> Option<Candidate> {
    let top = LEVELS - 1;
    let block = 1i32 << top;
    let mut roots = Vec::new();
    for angle in 0..rotated.len() {
        let mut dx = -cells;
        while dx <= cells {
            let mut dy = -cells;
            while dy <= cells {
                let score = total(angle, dx, dy, top);
                if score >= threshold {
                    roots.push(Candidate {
                        angle,
                        dx,
                        dy,
                        score,
                    });
                }
                dy += block;
            }
            dx += block;
        }
    }
    roots.sort_unstable_by_key(|c| std::cmp::Reverse(c.score));
    let mut best: Option<Candidate> = None;
    let mut best_score = threshold.saturating_sub(1);
    // Depth first, best child first; a block whose bound cannot beat the best is dropped.
    let mut stack: Vec<(usize, Candidate)> = roots.into_iter().rev().map(|c| (top, c)).collect();
    while let Some((level, c)) = stack.pop() {
        if c.score <= best_score {
            continue;
        }
        if level == 0 {
            best_score = c.score;
            best = Some(c);
            continue;
        }
        let half = 1i32 << (level - 1);
        let mut children = Vec::with_capacity(4);
        for (ox, oy) in [(0, 0), (half, 0), (0, half), (half, half)] {
            let (dx, dy) = (c.dx + ox, c.dy + oy);
            if dx > cells || dy > cells {
                continue;
            }
            let score = total(c.angle, dx, dy, level - 1);
            if score > best_score {
                children.push(Candidate {
                    angle: c.angle,
                    dx,
                    dy,
                    score,
                });
            }
        }
        children.sort_unstable_by_key(|c| c.score);
        stack.extend(children.into_iter().map(|c| (level - 1, c)));
    }
    best
}

/// Gauss–Newton on 1 − field value at the points, from `start`; returns the pose and the
/// per-point curvature there.
fn refine(field: &LikelihoodField, start: Pose2, points: &[DVec2]) -> (Pose2, DMat3) {
    let mut pose = start;
    let mut curvature = DMat3::ZERO;
    let start_score = field.score(start, points);
    for _ in 0..10 {
        let (s, c) = pose.theta.sin_cos();
        let mut h = DMat3::ZERO;
        let mut g = DVec3::ZERO;
        for p in points {
            let (value, grad) = field.value_and_gradient(pose.transform_point(*p));
            let d_theta = DVec2::new(-s * p.x - c * p.y, c * p.x - s * p.y);
            let j = DVec3::new(grad.x, grad.y, grad.dot(d_theta));
            h += DMat3::from_cols(j * j.x, j * j.y, j * j.z);
            g += j * (1.0 - value);
        }
        curvature = h * (1.0 / points.len() as f64);
        let largest = h.x_axis.x.max(h.y_axis.y).max(h.z_axis.z);
        let damped = h + DMat3::from_diagonal(DVec3::splat(1e-6 + 1e-3 * largest));
        if damped.determinant().abs() < 1e-18 {
            break;
        }
        let step = damped.inverse() * g;
        // Stay within the cell the search chose.
        let limit = field.resolution;
        let step = DVec3::new(
            step.x.clamp(-limit, limit),
            step.y.clamp(-limit, limit),
            step.z.clamp(-0.02, 0.02),
        );
        pose = Pose2::new(pose.x + step.x, pose.y + step.y, pose.theta + step.z);
        if step.truncate().length() < 1e-5 && step.z.abs() < 1e-5 {
            break;
        }
    }
    if field.score(pose, points) < start_score {
        pose = start;
    }
    (pose, curvature)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::slam::grid::{LogOdds, OccupancyGrid};

    /// An L-shaped room corner plus a pillar, as points and as a grid.
    fn room() -> (OccupancyGrid, Vec<DVec2>) {
        let mut points = Vec::new();
        for k in 0..120 {
            let t = k as f64 * 0.05;
            // On cell centres: the grid cannot place a wall finer than its cells.
            points.push(DVec2::new(t - 0.975, 3.025));
            points.push(DVec2::new(5.025, t - 2.475));
        }
        for k in 0..20 {
            let a = k as f64 * std::f64::consts::TAU / 20.0;
            points.push(DVec2::new(2.0 + 0.2 * a.cos(), -1.0 + 0.2 * a.sin()));
        }
        let mut grid = OccupancyGrid::new(0.05);
        let model = LogOdds::default();
        for p in &points {
            grid.integrate_beam(DVec2::ZERO, *p, true, &model);
        }
        (grid, points)
    }

    /// `world` points as seen from `pose`.
    fn seen_from(world: &[DVec2], pose: Pose2) -> Vec<DVec2> {
        world
            .iter()
            .map(|p| pose.inverse().transform_point(*p))
            .collect()
    }

    #[test]
    fn finds_a_large_offset_and_refines_it_below_a_cell() {
        let (grid, world) = room();
        let field = grid.likelihood_field(0.05).expect("a field");
        let truth = Pose2::new(0.3, -0.2, 0.1);
        let seen = seen_from(&world, truth);
        let guess = Pose2::new(1.4, 0.6, -0.15);
        let window = SearchWindow {
            linear: 1.5,
            angular: 0.4,
        };
        let found = search(&field, &seen, guess, window, 0.5).expect("a match");
        assert!(
            found.pose.position().distance(truth.position()) < 0.02,
            "{found:?}"
        );
        assert!((found.pose.theta - truth.theta).abs() < 0.01, "{found:?}");
        assert!(found.score > 0.8, "{found:?}");
    }

    #[test]
    fn each_coarse_cell_holds_the_maximum_of_its_block() {
        let mut rng = crate::rng::Rng::new(5, "levels");
        let cells: Vec<(i32, i32)> = (0..60)
            .map(|_| {
                (
                    (rng.normal(1.0) * 40.0) as i32,
                    (rng.normal(1.0) * 25.0) as i32,
                )
            })
            .collect();
        let field = LikelihoodField::from_cells(&cells, 0.05, 0.05).expect("a field");
        let (w, h) = (field.width as i32, field.height as i32);
        for level in 1..LEVELS {
            let block = 1i32 << level;
            for y in (0..h).step_by(7) {
                for x in (0..w).step_by(5) {
                    let mut most = 0;
                    for dy in 0..block {
                        for dx in 0..block {
                            most = most.max(field.at(0, x + dx, y + dy));
                        }
                    }
                    assert_eq!(field.at(level, x, y), most, "level {level} at ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn branch_and_bound_finds_the_exhaustive_optimum() {
        let (grid, world) = room();
        let field = grid.likelihood_field(0.05).expect("a field");
        let mut rng = crate::rng::Rng::new(3, "bnb");
        for _ in 0..5 {
            let truth = Pose2::new(rng.normal(0.3), rng.normal(0.3), rng.normal(0.1));
            let seen = seen_from(&world, truth);
            let guess = Pose2::new(truth.x + 0.4, truth.y - 0.3, truth.theta + 0.05);
            let window = SearchWindow {
                linear: 0.6,
                angular: 0.1,
            };
            let fast = search(&field, &seen, guess, window, 0.3).expect("a match");
            let slow = search_with(&field, &seen, guess, window, 0.3, Strategy::Exhaustive)
                .expect("a match");
            assert!(
                (fast.score - slow.score).abs() < 1e-9,
                "bound {fast:?} exhaustive {slow:?}"
            );
        }
    }

    #[test]
    fn reports_nothing_outside_the_window_or_below_the_score() {
        let (grid, world) = room();
        let field = grid.likelihood_field(0.05).expect("a field");
        let truth = Pose2::new(0.3, -0.2, 0.1);
        let seen = seen_from(&world, truth);
        let far = Pose2::new(4.0, 4.0, 0.1);
        let small = SearchWindow {
            linear: 0.5,
            angular: 0.05,
        };
        let found = search(&field, &seen, far, small, 0.6);
        assert!(found.is_none(), "matched noise: {found:?}");
    }

    #[test]
    fn a_single_wall_leaves_its_length_unconstrained() {
        let mut grid = OccupancyGrid::new(0.05);
        let model = LogOdds::default();
        let wall: Vec<DVec2> = (0..200)
            .map(|k| DVec2::new(k as f64 * 0.05 - 4.975, 2.025))
            .collect();
        for p in &wall {
            grid.integrate_beam(DVec2::ZERO, *p, true, &model);
        }
        let field = grid.likelihood_field(0.05).expect("a field");
        let seen: Vec<DVec2> = wall[50..150].to_vec();
        let window = SearchWindow {
            linear: 0.3,
            angular: 0.05,
        };
        let found = search(&field, &seen, Pose2::new(0.0, 0.1, 0.0), window, 0.5).expect("a match");
        let along = found.curvature.x_axis.x;
        let across = found.curvature.y_axis.y;
        assert!(
            across > 20.0 * along.max(1e-9),
            "along {along} across {across}"
        );
        assert!(found.pose.y.abs() < 0.02, "{found:?}");
    }
}
