//! Obstacles the laser cannot see: boxes and step fields below its scan plane, stair edges. The
//! depth camera's points, placed by the robot's pose and the arm's kinematics, make a height map
//! of the floor ahead; a cell is an obstacle where the floor rises more than the robot can step
//! within a cell or two (an edge), not where it rises gently (a ramp the robot can climb). The
//! camera sees only part of the surroundings at a time, so what it found is kept, cell by cell,
//! until it sees the cell again as passable floor (people and things move). What the laser sees
//! at the same moment (a person's legs and feet, a chair) is left to the laser, whose map and
//! grid clear it when it moves: kept here, a person walking by would leave a trail of obstacles
//! that only the camera could clear, and it seldom looks back.

use crate::geom::{Pose2, Pose3};
use crate::sense::RgbdFrame;
use crate::slam::grid::{Cell, cell_at, cell_center};
use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeSet, HashMap, HashSet};

/// The detector's parameters (`[explorer.low_obstacles]`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct LowObstacleConfig {
    /// Height map cell side (m).
    pub resolution: f64,
    /// The robot steps over a rise of this much (m): its step height (0.08 m simulated).
    pub max_step: f64,
    /// Points higher than this above the floor are above the robot (m): not in its way.
    pub max_height: f64,
    /// Points farther than this from the robot are not used (m): depth noise grows as z².
    pub max_distance: f64,
    /// Points nearer than this to the robot's centre are its own body (m).
    pub min_distance: f64,
    /// Every n-th pixel along rows and columns is used.
    pub pixel_step: usize,
    /// A cell this near a return of the laser's scan of the same moment is the laser's (m):
    /// the toes lie up to 0.2 m ahead of the leg the laser hits.
    pub laser_seen_radius: f64,
}

impl Default for LowObstacleConfig {
    fn default() -> Self {
        Self {
            resolution: 0.05,
            max_step: 0.08,
            max_height: 0.6,
            max_distance: 3.0,
            min_distance: 0.35,
            pixel_step: 4,
            laser_seen_radius: 0.2,
        }
    }
}

/// What one frame changed: cells that became obstacles and cells seen clear again. A recording
/// keeps these, so a replay sees the obstacles the robot saw without its camera frames.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LowChanges {
    /// Cells found to be obstacles (they were not).
    pub added: Vec<Cell>,
    /// Obstacle cells seen as passable floor.
    pub cleared: Vec<Cell>,
}

/// The obstacles found so far, by map cell.
#[derive(Clone, Debug, Default)]
pub struct LowObstacles {
    config: LowObstacleConfig,
    cells: BTreeSet<Cell>,
}

impl LowObstacles {
    /// None found yet.
    pub fn new(config: LowObstacleConfig) -> Self {
        Self {
            config,
            cells: BTreeSet::new(),
        }
    }

    /// Cells that are obstacles.
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// Whether none is.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// Their centres (m, map frame), within `radius` of `around`.
    pub fn near(&self, around: DVec2, radius: f64) -> Vec<DVec2> {
        let r = self.config.resolution;
        self.cells
            .iter()
            .map(|c| cell_center(*c, r))
            .filter(|p| p.distance_squared(around) <= radius * radius)
            .collect()
    }

    /// For each obstacle cell within `radius` of `around`, the point of it nearest to `around`
    /// (m, map frame): what a footprint centred there would touch first (a cell's centre lies
    /// half a cell inside the obstacle's face).
    pub fn nearest_points(&self, around: DVec2, radius: f64) -> Vec<DVec2> {
        let r = self.config.resolution;
        let half = DVec2::splat(r / 2.0);
        self.cells
            .iter()
            .map(|c| {
                let centre = cell_center(*c, r);
                around.clamp(centre - half, centre + half)
            })
            .filter(|p| p.distance_squared(around) <= radius * radius)
            .collect()
    }

    /// Takes a depth frame taken with the robot at `robot` (map frame), tilted by `attitude`
    /// (roll, pitch from the IMU: on a ramp the camera looks across it, not down at the floor)
    /// and the camera at `camera_in_base`, with `laser` the returns of the latest laser scan
    /// (map frame); returns what it changed.
    pub fn take(
        &mut self,
        frame: &RgbdFrame,
        robot: Pose2,
        attitude: (f64, f64),
        camera_in_base: Pose3,
        laser: &[DVec2],
    ) -> LowChanges {
        let c = &self.config;
        let (roll, pitch) = attitude;
        let base = Pose3::from_xyz_rpy(robot.x, robot.y, 0.0, roll, pitch, robot.theta);
        let camera = base.compose(&camera_in_base);
        let i = &frame.intrinsics;
        let (w, h) = (i.width as usize, i.height as usize);
        let step = c.pixel_step.max(1);
        let (columns, rows) = (w.div_ceil(step), h.div_ceil(step));
        // The floor point of each pixel used, if it is one to use.
        let mut points: Vec<Option<DVec3>> = Vec::with_capacity(columns * rows);
        for v in (0..h).step_by(step) {
            for u in (0..w).step_by(step) {
                let d = f64::from(frame.depth[u + v * w]);
                if !(d.is_finite() && d > 0.0) {
                    points.push(None);
                    continue;
                }
                let p = DVec3::new(
                    (u as f64 - i.cx) * d / i.fx,
                    (v as f64 - i.cy) * d / i.fy,
                    d,
                );
                let world = camera.transform_point(p);
                let from_robot = DVec2::new(world.x, world.y).distance(robot.position());
                let usable = from_robot <= c.max_distance
                    && from_robot >= c.min_distance
                    && world.z <= c.max_height;
                points.push(usable.then_some(world));
            }
        }
        // Highest and lowest floor seen per cell.
        let mut heights: HashMap<Cell, (f64, f64)> = HashMap::new();
        for world in points.iter().flatten() {
            let cell = cell_at(DVec2::new(world.x, world.y), c.resolution);
            let e = heights.entry(cell).or_insert((world.z, world.z));
            e.0 = e.0.max(world.z);
            e.1 = e.1.min(world.z);
        }
        // The rim of a drop (a ramp's or platform's edge, a hole): going up an image column, away
        // from the robot, the surface seen next lies more than a step lower. The floor just past
        // the rim is hidden behind it, so the height map alone would show no edge there.
        let mut rims: HashSet<Cell> = HashSet::new();
        for u in 0..columns {
            let mut previous: Option<DVec3> = None;
            for v in (0..rows).rev() {
                let Some(p) = points[u + v * columns] else {
                    continue;
                };
                if let Some(q) = previous
                    && p.z < q.z - c.max_step
                {
                    rims.insert(cell_at(DVec2::new(q.x, q.y), c.resolution));
                }
                previous = Some(p);
            }
        }
        // An edge: the cell stands more than a step above a cell up to two away. A ramp rises
        // well under a step over that distance.
        let laser_seen = self.laser_seen(laser, robot.position());
        let mut changes = LowChanges::default();
        for (&cell, &(top, _)) in &heights {
            let mut edge = false;
            let mut surrounded = true;
            for dy in -2..=2 {
                for dx in -2..=2 {
                    match heights.get(&(cell.0 + dx, cell.1 + dy)) {
                        Some(&(_, low)) => edge |= top - low > c.max_step,
                        None => surrounded = false,
                    }
                }
            }
            if edge || rims.contains(&cell) {
                if !laser_seen.contains(&cell) && self.cells.insert(cell) {
                    changes.added.push(cell);
                }
            } else if surrounded && top.abs() <= c.max_step {
                // Seen as passable floor at the robot's own level, with all that lies round it:
                // whatever was there has gone. A cell at the edge of the view keeps what it
                // was (the floor below a box's side may just be out of sight), and so does one
                // seen higher or lower: the top of a box's side, seen past points on its face
                // that hide the floor beside it, looks flat.
                if self.cells.remove(&cell) {
                    changes.cleared.push(cell);
                }
            }
        }
        // In cell order, so that a frame's changes are the same from run to run.
        changes.added.sort_unstable();
        changes.cleared.sort_unstable();
        changes
    }

    /// The cells within `laser_seen_radius` of a laser return that may be in the camera's reach
    /// of the robot at `here`.
    fn laser_seen(&self, laser: &[DVec2], here: DVec2) -> HashSet<Cell> {
        let c = &self.config;
        let reach = c.max_distance + c.laser_seen_radius;
        let r = (c.laser_seen_radius / c.resolution).ceil() as i32;
        let mut cells = HashSet::new();
        for p in laser.iter().filter(|p| p.distance(here) <= reach) {
            let centre = cell_at(*p, c.resolution);
            for dy in -r..=r {
                for dx in -r..=r {
                    let cell = (centre.0 + dx, centre.1 + dy);
                    if cell_center(cell, c.resolution).distance(*p) <= c.laser_seen_radius {
                        cells.insert(cell);
                    }
                }
            }
        }
        cells
    }

    /// Applies what a frame changed (as `take` returned it, say from a recording).
    pub fn apply(&mut self, changes: &LowChanges) {
        self.cells.extend(changes.added.iter().copied());
        for c in &changes.cleared {
            self.cells.remove(c);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sense::{ArmState, CameraIntrinsics};

    /// A camera 0.6 m up looking straight down at the floor ahead; `surface(x, y)` the height of
    /// what it sees (m).
    fn frame_of(surface: impl Fn(f64, f64) -> f64) -> (RgbdFrame, Pose3) {
        let intrinsics = CameraIntrinsics::kinect(160, 120);
        // Optical z down, x right (−y of the robot), y back (−x of the robot).
        let camera_in_base = Pose3::from_parts(
            DVec3::new(1.0, 0.0, 0.6),
            glam::DMat3::from_cols(DVec3::NEG_Y, DVec3::NEG_X, DVec3::NEG_Z),
        );
        let mut depth = vec![0f32; intrinsics.pixel_count()];
        for v in 0..120 {
            for u in 0..160 {
                // The ray's ground point, then the surface's height there (flat enough).
                let (rx, ry) = (
                    (u as f64 - intrinsics.cx) / intrinsics.fx,
                    (v as f64 - intrinsics.cy) / intrinsics.fy,
                );
                let ground = camera_in_base.transform_point(DVec3::new(rx * 0.6, ry * 0.6, 0.6));
                let z = surface(ground.x, ground.y);
                depth[u + v * 160] = (0.6 - z) as f32;
            }
        }
        let frame = RgbdFrame {
            time: 0.0,
            intrinsics,
            depth,
            rgb: vec![[0, 0, 0]; intrinsics.pixel_count()],
            arm: ArmState {
                time: 0.0,
                joints: [0.0; 4],
            },
        };
        (frame, camera_in_base)
    }

    #[test]
    fn a_low_box_is_an_obstacle_a_ramp_is_not_and_a_box_taken_away_is_forgotten() {
        let config = LowObstacleConfig {
            pixel_step: 1,
            ..LowObstacleConfig::default()
        };
        let mut found = LowObstacles::new(config);
        // A 0.2 m box ahead-left: below a laser at 0.3 m would still be seen, one at 0.15 m not.
        let (frame, arm) = frame_of(|x, y| if x > 1.05 && y > 0.0 { 0.2 } else { 0.0 });
        found.take(&frame, Pose2::default(), (0.0, 0.0), arm, &[]);
        assert!(!found.is_empty());
        let near = found.near(DVec2::ZERO, 5.0);
        assert!(near.iter().all(|p| p.x > 0.9 && p.y > -0.15), "{near:?}");
        // The nearest points lie on the cells' faces, half a cell nearer than their centres.
        let from = DVec2::new(0.7, 0.2);
        let closest = |points: Vec<DVec2>| {
            points
                .iter()
                .map(|p| p.distance(from))
                .fold(f64::INFINITY, f64::min)
        };
        let (face, centre) = (
            closest(found.nearest_points(from, 5.0)),
            closest(found.near(from, 5.0)),
        );
        assert!(
            face <= centre - 0.02 && face >= centre - 0.036,
            "{face} against {centre}"
        );
        // A 15° ramp rising ahead: no obstacle.
        let mut ramp = LowObstacles::new(LowObstacleConfig {
            pixel_step: 1,
            ..LowObstacleConfig::default()
        });
        let (frame, arm) = frame_of(|x, _| (x - 0.8).max(0.0) * 15f64.to_radians().tan());
        ramp.take(&frame, Pose2::default(), (0.0, 0.0), arm, &[]);
        assert!(ramp.is_empty(), "{} cells on a ramp", ramp.len());
        // The box is gone: the floor seen there again clears it.
        let (frame, arm) = frame_of(|_, _| 0.0);
        found.take(&frame, Pose2::default(), (0.0, 0.0), arm, &[]);
        assert!(found.is_empty(), "{} cells left", found.len());
    }

    #[test]
    fn what_the_laser_sees_is_left_to_it() {
        let config = LowObstacleConfig {
            pixel_step: 1,
            ..LowObstacleConfig::default()
        };
        // A foot and a leg 0.5 m high ahead-left (the laser hits the leg's face at x = 1.2), and
        // a low box ahead-right the laser passes over.
        let (frame, arm) = frame_of(|x, y| {
            let leg = (1.2..1.35).contains(&x) && (0.1..0.25).contains(&y);
            let foot = (1.1..1.35).contains(&x) && (0.1..0.25).contains(&y);
            let box_ = (1.2..1.5).contains(&x) && (-0.4..-0.1).contains(&y);
            if leg {
                0.5
            } else if foot || box_ {
                0.1
            } else {
                0.0
            }
        });
        let laser: Vec<DVec2> = (0..4)
            .map(|k| DVec2::new(1.2, 0.1 + 0.05 * k as f64))
            .collect();
        let mut found = LowObstacles::new(config.clone());
        found.take(&frame, Pose2::default(), (0.0, 0.0), arm, &laser);
        let near = found.near(DVec2::ZERO, 5.0);
        assert!(!near.is_empty(), "the box is not found");
        assert!(near.iter().all(|p| p.y < 0.0), "the leg kept: {near:?}");
        // Without the laser's returns, the leg and foot would have been kept.
        let mut unseen = LowObstacles::new(config);
        unseen.take(&frame, Pose2::default(), (0.0, 0.0), arm, &[]);
        let unseen = unseen.near(DVec2::ZERO, 5.0);
        assert!(unseen.iter().any(|p| p.y > 0.0), "{unseen:?}");
    }

    #[test]
    fn the_rim_of_a_drop_is_an_obstacle_and_the_floor_below_is_not() {
        let mut found = LowObstacles::new(LowObstacleConfig {
            pixel_step: 1,
            ..LowObstacleConfig::default()
        });
        // The floor ends at x = 1.0 m; beyond it lies 0.3 m lower (a platform's edge), and the
        // first 0.15 m of it is hidden behind the rim (no depth there, NaN): no cell within
        // two of the rim is seen lower, so only the walk up the image columns finds the drop.
        let (frame, arm) = frame_of(|x, _| match x {
            x if x <= 1.0 => 0.0,
            x if x < 1.15 => f64::NAN,
            _ => -0.3,
        });
        found.take(&frame, Pose2::default(), (0.0, 0.0), arm, &[]);
        let near = found.near(DVec2::ZERO, 5.0);
        assert!(!near.is_empty(), "no rim found");
        assert!(
            near.iter().all(|p| p.x > 0.9 && p.x < 1.05),
            "obstacles off the rim: {near:?}"
        );
    }
}
