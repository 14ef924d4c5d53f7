//! The wall follower (ALGORITHMS §5.1): find the wall on the chosen side, the skeleton section
//! beside it, and trace that section with a maze rule (keep turning towards the wall) up to a
//! look-ahead distance, as far as the robot can see along it; the last cell is the waypoint.

use super::voronoi::{Status, VoronoiGrid};
use crate::geom::{Pose2, normalize_angle};
use crate::slam::grid::Cell;
use glam::DVec2;
use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use std::f64::consts::PI;

/// Which hand stays on the wall.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// The wall on the robot's left.
    Left,
    /// The wall on the robot's right.
    Right,
}

impl Side {
    /// +1 for left (counter-clockwise), −1 for right.
    pub fn sign(self) -> f64 {
        match self {
            Side::Left => 1.0,
            Side::Right => -1.0,
        }
    }

    /// The other side.
    pub fn other(self) -> Side {
        match self {
            Side::Left => Side::Right,
            Side::Right => Side::Left,
        }
    }
}

/// The follower's parameters (`[follower]`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct FollowerConfig {
    /// How far to look for the wall and the skeleton (m). At least the horizon's distance from
    /// the forbidden region, so a robot on the horizon still finds its wall.
    pub search_distance: f64,
    /// How far along the skeleton the waypoint is set (m).
    pub look_ahead: f64,
    /// Angular step of the ray sweeps (rad).
    pub angle_step: f64,
    /// Most skeleton cells traced for one waypoint.
    pub max_steps: usize,
}

impl Default for FollowerConfig {
    fn default() -> Self {
        Self {
            search_distance: 1.2,
            look_ahead: 1.0,
            angle_step: 1f64.to_radians(),
            max_steps: 1000,
        }
    }
}

/// What the follower found.
#[derive(Clone, Debug, PartialEq)]
pub struct FollowTarget {
    /// Where to drive (m, map frame).
    pub waypoint: DVec2,
    /// The wall cell it follows.
    pub wall: Cell,
    /// The skeleton cells traced, in order.
    pub traced: Vec<Cell>,
}

/// Why the follower has no waypoint.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FollowError {
    /// No wall within the search distance on any bearing.
    #[error("no wall within reach")]
    NoWall,
    /// A wall, but no skeleton beside it that the robot can see.
    #[error("no skeleton beside the wall")]
    NoSkeleton,
    /// The trace went round without getting anywhere: the skeleton is a small closed loop.
    #[error("the skeleton is a small closed loop")]
    ClosedLoop,
}

/// Follows the wall on one side.
#[derive(Clone, Debug)]
pub struct WallFollower {
    config: FollowerConfig,
    side: Side,
    /// The wall's bearing relative to the robot at the last waypoint.
    last_wall_bearing: Option<f64>,
}

/// The 8 directions, counter-clockwise from +x.
const DIRECTIONS: [(i32, i32); 8] = [
    (1, 0),
    (1, 1),
    (0, 1),
    (-1, 1),
    (-1, 0),
    (-1, -1),
    (0, -1),
    (1, -1),
];

impl WallFollower {
    /// A follower keeping the wall on `side`.
    pub fn new(config: FollowerConfig, side: Side) -> Self {
        Self {
            config,
            side,
            last_wall_bearing: None,
        }
    }

    /// The side followed.
    pub fn side(&self) -> Side {
        self.side
    }

    /// Follows the other wall from now on.
    pub fn set_side(&mut self, side: Side) {
        if side != self.side {
            self.side = side;
            self.last_wall_bearing = None;
        }
    }

    /// Casts a ray from `from` along `heading` up to `reach` (m); calls `stop` with each cell
    /// passed until it returns `Some`.
    fn cast<T>(
        grid: &VoronoiGrid,
        from: DVec2,
        heading: f64,
        reach: f64,
        mut stop: impl FnMut(Cell) -> Option<T>,
    ) -> Option<T> {
        let step = 0.9 * grid.resolution();
        let direction = DVec2::from_angle(heading);
        let mut travelled = 0.0;
        while travelled <= reach {
            let c = grid.cell_of(from + direction * travelled);
            if let Some(found) = stop(c) {
                return Some(found);
            }
            travelled += step;
        }
        None
    }

    /// Whether the straight line between two points crosses no wall or forbidden cell. From
    /// inside the forbidden region (the robot got too close to something) only the cells nearer
    /// to a wall than the robot itself block: it may see, and drive, its way out.
    pub fn visible(grid: &VoronoiGrid, from: DVec2, to: DVec2) -> bool {
        let along = to - from;
        let heading = along.y.atan2(along.x);
        let target = grid.cell_of(to);
        let own = grid
            .clearance(grid.cell_of(from))
            .min(grid.restricted_radius());
        Self::cast(grid, from, heading, along.length(), |c| {
            if c == target {
                Some(true)
            } else if grid.status(c) == Status::Wall
                || (grid.status(c) == Status::Restricted && grid.clearance(c) < own - 1e-9)
            {
                Some(false)
            } else {
                None
            }
        })
        .unwrap_or(true)
    }

    /// The waypoint for a robot at `pose` on `grid`.
    pub fn target(&mut self, grid: &VoronoiGrid, pose: Pose2) -> Result<FollowTarget, FollowError> {
        let from = pose.position();
        let sign = self.side.sign();
        let reach = self.config.search_distance;
        // 1. The wall: sweep from the side (or where it was last time) round towards the front.
        let side_bearing = sign * PI / 2.0;
        let start = match self.last_wall_bearing {
            Some(b) if normalize_angle(b - side_bearing).abs() < 10f64.to_radians() => b,
            _ => side_bearing,
        };
        let steps = (2.0 * PI / self.config.angle_step).round() as usize;
        let mut wall = None;
        for k in 0..steps {
            let bearing = start - sign * k as f64 * self.config.angle_step;
            let hit = Self::cast(grid, from, pose.theta + bearing, reach, |c| {
                match grid.status(c) {
                    Status::Wall => Some(c),
                    // The forbidden region stands for the wall it surrounds.
                    Status::Restricted if c != grid.cell_of(from) => {
                        Some(grid.nearest_wall(c).unwrap_or(c))
                    }
                    _ => None,
                }
            });
            if let Some(c) = hit {
                wall = Some((c, bearing));
                break;
            }
        }
        let Some((wall_cell, wall_bearing)) = wall else {
            self.last_wall_bearing = None;
            return Err(FollowError::NoWall);
        };
        self.last_wall_bearing = Some(normalize_angle(wall_bearing));
        // 2. The skeleton beside it: sweep from the wall's bearing away from it.
        let mut entry = None;
        for k in 0..steps {
            let bearing = wall_bearing - sign * k as f64 * self.config.angle_step;
            let hit = Self::cast(grid, from, pose.theta + bearing, reach, |c| {
                if grid.is_skeleton(c) {
                    Some(Some(c))
                } else if matches!(grid.status(c), Status::Wall | Status::Restricted)
                    && c != grid.cell_of(from)
                {
                    Some(None)
                } else {
                    None
                }
            });
            if let Some(Some(c)) = hit {
                entry = Some(c);
                break;
            }
        }
        let Some(entry) = entry else {
            return Err(FollowError::NoSkeleton);
        };
        // 3. Trace it, the wall kept on our side: the first step goes along the wall.
        let along = normalize_angle(pose.theta + wall_bearing - sign * PI / 2.0);
        let mut direction = ((along / (PI / 4.0)).round() as i32).rem_euclid(8) as usize;
        let mut traced = vec![entry];
        let mut visited = HashSet::from([entry]);
        let mut at = entry;
        let order: [i32; 8] = [2, 1, 0, -1, -2, -3, 3, 4];
        for _ in 0..self.config.max_steps {
            let next = order.iter().find_map(|&turn| {
                let d = (direction as i32 + turn * sign as i32).rem_euclid(8) as usize;
                let (dx, dy) = DIRECTIONS[d];
                let c = (at.0 + dx, at.1 + dy);
                (grid.is_skeleton(c) && !visited.contains(&c)).then_some((d, c))
            });
            let Some((d, c)) = next else {
                break;
            };
            let point = grid.center_of(c);
            if point.distance(from) > self.config.look_ahead || !Self::visible(grid, from, point) {
                break;
            }
            direction = d;
            at = c;
            visited.insert(c);
            traced.push(c);
        }
        if traced.len() >= self.config.max_steps {
            return Err(FollowError::ClosedLoop);
        }
        Ok(FollowTarget {
            waypoint: grid.center_of(at),
            wall: wall_cell,
            traced,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::explore::voronoi::VoronoiConfig;

    /// A square room of side `side` cells with walls one cell thick.
    fn room(side: usize) -> VoronoiGrid {
        let mut wall = vec![false; side * side];
        for k in 0..side {
            wall[k] = true;
            wall[k + (side - 1) * side] = true;
            wall[k * side] = true;
            wall[side - 1 + k * side] = true;
        }
        let mut g = VoronoiGrid::new(VoronoiConfig::default(), 0.05, (0, 0), side, side);
        g.set_walls(&wall);
        g.mark_all_known();
        g
    }

    /// Drives a point robot to each waypoint in turn (a step of at most 0.2 m per waypoint).
    fn run(side: Side, steps: usize) -> Vec<Pose2> {
        let g = room(120);
        let mut follower = WallFollower::new(FollowerConfig::default(), side);
        let mut pose = Pose2::new(3.0, 1.0, 0.0);
        let mut path = vec![pose];
        for _ in 0..steps {
            let target = follower.target(&g, pose).expect("a waypoint");
            let to = target.waypoint - pose.position();
            let heading = to.y.atan2(to.x);
            let step = to.length().min(0.2);
            pose = Pose2::new(
                pose.x + step * heading.cos(),
                pose.y + step * heading.sin(),
                heading,
            );
            path.push(pose);
        }
        path
    }

    #[test]
    fn the_follower_keeps_its_side_and_goes_round_the_room() {
        for side in [Side::Left, Side::Right] {
            let path = run(side, 220);
            // Turning always the same way: the wall stays on the chosen side.
            let mut turned = 0.0;
            for pair in path.windows(2).skip(5) {
                turned += normalize_angle(pair[1].theta - pair[0].theta);
            }
            // Left wall: round the room clockwise (negative turns); right: anticlockwise.
            assert!(
                -side.sign() * turned > 1.5 * PI,
                "{side:?}: turned {turned:.2} rad"
            );
            // Always at a safe distance from the walls (room 6 m, walls at 0 and 5.95 m).
            for p in &path[5..] {
                let clearance = [p.x, p.y, 5.95 - p.x, 5.95 - p.y]
                    .into_iter()
                    .fold(f64::INFINITY, f64::min);
                assert!(clearance > 0.35, "{side:?}: {p:?} too close to a wall");
            }
        }
    }

    #[test]
    fn far_from_any_wall_there_is_none_to_follow() {
        let g = room(200);
        let mut follower = WallFollower::new(FollowerConfig::default(), Side::Left);
        let err = follower.target(&g, Pose2::new(5.0, 5.0, 0.0)).unwrap_err();
        assert_eq!(err, FollowError::NoWall);
    }
}
