//! What the cameras add to the laser: the depth camera's low obstacles (for the safety layer and
//! the explorer) and the thermal camera's victims, both placed with the IMU's roll and pitch.
//! One stage for the simulated harness, the live loop and replay, so that all three see alike.

use crate::explore::explorer::ExplorerConfig;
use crate::explore::low_obstacles::{LowChanges, LowObstacles};
use crate::explore::victims::{Victim, VictimFinder};
use crate::geom::{Pose2, Pose3};
use crate::sense::{Imu, RgbdFrame, ThermalFrame};
use crate::slam::grid::OccupancyGrid;
use glam::DVec2;
use std::time::Instant;

/// Low obstacles this near the robot go to the safety layer (m).
const SAFETY_RANGE: f64 = 1.5;
/// Low obstacles this near the robot go into the explorer's local grid with the scan (m).
const LOCAL_RANGE: f64 = 6.0;
/// Points on the circle kept clear round a victim.
const KEEP_OUT_POINTS: usize = 16;

/// What one depth frame (and the thermal frame taken with it) showed.
#[derive(Clone, Debug, Default)]
pub struct Seen {
    /// Low obstacle cells found and cleared.
    pub low: LowChanges,
    /// Victims seen for the first time.
    pub victims: Vec<Victim>,
}

/// CPU seconds spent, by detector.
#[derive(Clone, Copy, Debug, Default)]
pub struct PerceptionSeconds {
    /// Finding low obstacles.
    pub low_obstacles: f64,
    /// Finding victims.
    pub victims: f64,
}

/// The cameras' detectors and what they found.
pub struct Perception {
    low: LowObstacles,
    finder: VictimFinder,
    /// Roll and pitch from the IMU (rad).
    attitude: (f64, f64),
    /// The latest thermal frame, until the depth frame of the same moment comes.
    thermal: Option<ThermalFrame>,
    wall_log_odds: f32,
    /// Where each victim was first seen (m, map frame): the robot keeps clear of it.
    victims_at: Vec<DVec2>,
    /// How far (m).
    keep_out: f64,
    seconds: PerceptionSeconds,
}

impl Perception {
    /// Detectors set up as `config` says.
    pub fn new(config: &ExplorerConfig) -> Self {
        Self {
            low: LowObstacles::new(config.low_obstacles.clone()),
            finder: VictimFinder::new(config.victims.clone()),
            attitude: (0.0, 0.0),
            thermal: None,
            wall_log_odds: config.voronoi.wall_log_odds,
            victims_at: Vec::new(),
            keep_out: config.victims.keep_out,
            seconds: PerceptionSeconds::default(),
        }
    }

    /// Takes the IMU's attitude.
    pub fn imu(&mut self, imu: &Imu) {
        self.attitude = (imu.roll, imu.pitch);
    }

    /// Roll and pitch (rad) as of the latest IMU reading.
    pub fn attitude(&self) -> (f64, f64) {
        self.attitude
    }

    /// Keeps a thermal frame for the depth frame taken with it.
    pub fn thermal(&mut self, frame: &ThermalFrame) {
        self.thermal = Some(frame.clone());
    }

    /// Takes a depth frame, the robot at `robot` (map frame) and the camera at `camera_in_base`,
    /// with `laser` the latest scan's returns (map frame): the low obstacles it shows and, with
    /// the thermal frame of the same moment, the victims.
    pub fn rgbd(
        &mut self,
        frame: &RgbdFrame,
        robot: Pose2,
        camera_in_base: Pose3,
        laser: &[DVec2],
    ) -> Seen {
        let t = Instant::now();
        let low = self
            .low
            .take(frame, robot, self.attitude, camera_in_base, laser);
        self.seconds.low_obstacles += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let victims = match self
            .thermal
            .take()
            .filter(|h| (h.time - frame.time).abs() < 1e-6)
        {
            Some(heat) => self
                .finder
                .take(&heat, frame, robot, self.attitude, camera_in_base),
            None => Vec::new(),
        };
        self.seconds.victims += t.elapsed().as_secs_f64();
        self.victims_at.extend(victims.iter().map(|v| v.position));
        Seen { low, victims }
    }

    /// Applies what a frame showed, from a recording (replay has no camera frames): low
    /// obstacle changes and where new victims were first seen.
    pub fn apply(&mut self, changes: &LowChanges, victims: &[([f64; 2], f64)]) {
        self.low.apply(changes);
        self.victims_at
            .extend(victims.iter().map(|(p, _)| DVec2::new(p[0], p[1])));
    }

    /// SLAM corrected the path a victim found at `from` was seen from: it is at `to` now, and
    /// is kept clear of there (else the next sighting, at `to`, would count it again).
    pub fn victim_moved(&mut self, from: DVec2, to: DVec2) {
        if !self.finder.moved(from, to) {
            return;
        }
        if let Some(v) = self
            .victims_at
            .iter_mut()
            .min_by(|a, b| a.distance(from).total_cmp(&b.distance(from)))
        {
            *v += to - from;
        }
    }

    /// Points on a circle of the keep-out radius round every victim found (m, map frame),
    /// within `radius` of `around`: a person lying on the floor is below the laser, and the
    /// depth camera may not have seen the side the robot passes, so the robot keeps clear of
    /// where the thermal camera placed them, as of an obstacle.
    fn round_victims(&self, around: DVec2, radius: f64) -> impl Iterator<Item = DVec2> + '_ {
        let keep_out = self.keep_out;
        self.victims_at
            .iter()
            .filter(move |v| keep_out > 0.0 && v.distance(around) <= radius + keep_out)
            .flat_map(move |v| {
                (0..KEEP_OUT_POINTS).map(move |k| {
                    let a = k as f64 * std::f64::consts::TAU / KEEP_OUT_POINTS as f64;
                    *v + DVec2::from_angle(a) * keep_out
                })
            })
    }

    /// Where the camera should look now to confirm a warm figure glimpsed (m, map frame).
    pub fn victim_to_confirm(&self, time: f64) -> Option<glam::DVec3> {
        self.finder.to_confirm(time)
    }

    /// Victims found so far.
    pub fn victims(&self) -> &[Victim] {
        self.finder.victims()
    }

    /// CPU time spent so far.
    pub fn seconds(&self) -> PerceptionSeconds {
        self.seconds
    }

    /// Low obstacle cells within `radius` of `around` (m, map frame), their centres.
    pub fn low_near(&self, around: DVec2, radius: f64) -> Vec<DVec2> {
        self.low.near(around, radius)
    }

    /// For the safety layer, in the robot's frame: the point of each low obstacle cell near the
    /// robot at `robot` nearest to it, off the walls of `map`.
    pub fn for_safety(&self, robot: Pose2, map: Option<&OccupancyGrid>) -> Vec<DVec2> {
        let to_robot = robot.inverse();
        let points = self.low.nearest_points(robot.position(), SAFETY_RANGE);
        self.off_walls(points, map)
            .chain(self.round_victims(robot.position(), SAFETY_RANGE))
            .map(|p| to_robot.transform_point(p))
            .collect()
    }

    /// For the explorer's local grid, with the scan (map frame): the low obstacles round the
    /// robot, off the walls of `map`.
    pub fn for_local_grid(&self, around: DVec2, map: Option<&OccupancyGrid>) -> Vec<DVec2> {
        self.off_walls(self.low.near(around, LOCAL_RANGE), map)
            .chain(self.round_victims(around, LOCAL_RANGE))
            .collect()
    }

    /// For plans over the whole map (map frame): all low obstacles, off the walls of `map`.
    pub fn for_plans(&self, map: &OccupancyGrid) -> Vec<DVec2> {
        self.off_walls(self.low.near(DVec2::ZERO, f64::INFINITY), Some(map))
            .chain(self.round_victims(DVec2::ZERO, f64::INFINITY))
            .collect()
    }

    /// The points that do not lie beside a wall of `map` (all of them without a map yet).
    fn off_walls<'a>(
        &'a self,
        points: Vec<DVec2>,
        map: Option<&'a OccupancyGrid>,
    ) -> impl Iterator<Item = DVec2> + 'a {
        let wall = self.wall_log_odds;
        points
            .into_iter()
            .filter(move |p| !map.is_some_and(|m| beside_wall(m, *p, wall)))
    }
}

/// Whether `p` lies within two cells of a wall the laser mapped: the depth camera sees the foot
/// of every wall as an edge, a cell or two thick with its noise, which would only make the wall
/// thicker (and a doorway too narrow to pass). What it finds below the laser lies elsewhere.
fn beside_wall(map: &OccupancyGrid, p: DVec2, wall_log_odds: f32) -> bool {
    let c = map.cell_of(p);
    (-2..=2).any(|dy| (-2..=2).any(|dx| map.log_odds((c.0 + dx, c.1 + dy)) > wall_log_odds))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn low_obstacles_beside_a_mapped_wall_are_left_to_the_laser() {
        let config = ExplorerConfig::default();
        let mut perception = Perception::new(&config);
        let resolution = config.low_obstacles.resolution;
        // Two obstacle cells: one 1 m ahead in the open, one at the foot of a wall 2 m ahead.
        let open = (20, 0);
        let by_wall = (40, 0);
        perception.apply(
            &LowChanges {
                added: vec![open, by_wall],
                cleared: Vec::new(),
            },
            &[],
        );
        let mut map = OccupancyGrid::new(resolution);
        for y in -5..=5 {
            map.add((41, y), 2.0, 4.0);
        }
        let robot = Pose2::new(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        // Without a map both count; with it, only the one in the open.
        assert_eq!(
            perception.for_plans(&OccupancyGrid::new(resolution)).len(),
            2
        );
        let planned = perception.for_plans(&map);
        assert_eq!(planned.len(), 1);
        assert!((planned[0].x - 1.025).abs() < 1e-9, "{planned:?}");
        // The safety layer gets the nearest point of the cell, in the robot's frame: the robot
        // faces +y, so the cell 1 m along +x lies to its right.
        let near = perception.for_safety(robot, Some(&map));
        assert_eq!(near.len(), 1);
        assert!(
            (near[0].y + 1.0).abs() < 1e-9 && near[0].x.abs() < 1e-9,
            "{near:?}"
        );
        // Cleared again: nothing left.
        perception.apply(
            &LowChanges {
                added: Vec::new(),
                cleared: vec![open],
            },
            &[],
        );
        assert!(perception.for_safety(robot, Some(&map)).is_empty());
    }

    #[test]
    fn the_robot_keeps_clear_of_a_victim_as_of_an_obstacle() {
        let mut config = ExplorerConfig::default();
        config.victims.keep_out = 0.3;
        let keep_out = config.victims.keep_out;
        let mut perception = Perception::new(&config);
        perception.apply(&LowChanges::default(), &[([1.0, 0.0], 310.0)]);
        let robot = Pose2::new(0.0, 0.0, 0.0);
        let near = perception.for_safety(robot, None);
        assert_eq!(near.len(), KEEP_OUT_POINTS);
        // All on the circle round the victim; the nearest straight ahead, short of it.
        for p in &near {
            assert!((p.distance(DVec2::new(1.0, 0.0)) - keep_out).abs() < 1e-9);
        }
        let nearest = near
            .iter()
            .map(|p| p.length())
            .fold(f64::INFINITY, f64::min);
        assert!((nearest - (1.0 - keep_out)).abs() < 1e-9, "{nearest}");
        // Far away, the safety layer is not told of it; the plans are.
        let far = Pose2::new(10.0, 0.0, 0.0);
        assert!(perception.for_safety(far, None).is_empty());
        let map = OccupancyGrid::new(config.low_obstacles.resolution);
        assert_eq!(perception.for_plans(&map).len(), KEEP_OUT_POINTS);
    }
}
