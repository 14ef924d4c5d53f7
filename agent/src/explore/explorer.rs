//! The exploration strategies, as one state machine stepped at a fixed rate:
//!
//! - **Wall following** (left or right): follow the wall's skeleton section on the local Voronoi
//!   grid; when the robot's path shows it is going round a loop, escape: first to a skeleton
//!   section nearby that it has not followed, else by A* over the whole map's Voronoi grid to the
//!   nearest unexplored area (frontier); on arrival, follow walls again.
//! - **Frontier** (the baseline): always drive to the nearest frontier by the same planner.
//! - **Search** (by name; not yet the default): drive to the unsearched place worth most, its unsearched
//!   surroundings discounted by the way there ([`super::goals`]), and on to the next as soon as
//!   it has been searched.
//!
//! All stop and scan (an RGB-D keyframe) every so many metres or seconds, and finish when no
//! frontier can be reached. The local grid is built from the map and the latest scan, so people
//! walking past are obstacles; it is updated incrementally while the robot stays near its centre.

use super::astar::{self, Goal, Plan, PlanError, PlannerConfig};
use super::drive::{self, DriveConfig};
use super::follower::{FollowError, FollowerConfig, Side, WallFollower};
use super::frontier::{self, Frontier, FrontierConfig};
use super::gaze::GazeConfig;
use super::goals::{self, GoalConfig, ScoredGoal, UnsearchedArea};
use super::loops::{LoopConfig, LoopDetector};
use super::low_obstacles::LowObstacleConfig;
use super::searched::Searched;
use super::victims::VictimConfig;
use super::voronoi::{Status, VoronoiConfig, VoronoiGrid};
use crate::geom::{Pose2, normalize_angle};
use crate::sense::Twist;
use crate::slam::grid::{Cell, OccupancyGrid, cell_center};
use glam::DVec2;
use serde::{Deserialize, Serialize};
use std::borrow::Cow;
use std::collections::HashSet;
use std::time::Instant;

/// How the robot explores.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Strategy {
    /// Follow the wall on the left, escaping loops.
    Left,
    /// Follow the wall on the right, escaping loops.
    Right,
    /// Drive to the nearest frontier (Yamauchi), the baseline.
    Frontier,
    /// Drive to the unsearched place worth most for the way there.
    Search,
}

impl Strategy {
    /// Whether it drives from goal to goal on the whole map (else it follows walls).
    fn plans_goals(self) -> bool {
        matches!(self, Strategy::Frontier | Strategy::Search)
    }
}

impl std::str::FromStr for Strategy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "left" => Ok(Strategy::Left),
            "right" => Ok(Strategy::Right),
            "frontier" => Ok(Strategy::Frontier),
            "search" => Ok(Strategy::Search),
            other => Err(format!(
                "unknown strategy {other:?}: expected search, left, right or frontier"
            )),
        }
    }
}

/// Every stage's parameters (`[explore]` and the sections beside it).
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ExplorerConfig {
    /// The Voronoi grid.
    pub voronoi: VoronoiConfig,
    /// The planner.
    pub planner: PlannerConfig,
    /// The wall follower.
    pub follower: FollowerConfig,
    /// Loop detection.
    pub loops: LoopConfig,
    /// Frontiers.
    pub frontier: FrontierConfig,
    /// Goal scoring for the search.
    pub goals: GoalConfig,
    /// The waypoint controller.
    pub drive: DriveConfig,
    /// Obstacles below the laser, from the depth camera.
    pub low_obstacles: LowObstacleConfig,
    /// Where the camera looks while driving.
    pub gaze: GazeConfig,
    /// Victims, from the thermal camera.
    pub victims: VictimConfig,
    /// The strategy's own settings.
    pub explore: ExploreConfig,
}

/// The strategy's own settings (`[explore]`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ExploreConfig {
    /// Side of the local grid around the robot (m).
    pub local_side: f64,
    /// The local grid is rebuilt when the robot is this far from its centre (m); else updated.
    pub recentre_distance: f64,
    /// Seconds between re-plans of a path over the whole map (the map changes as it is driven).
    pub replan_period: f64,
    /// Seconds between checks that some frontier is left (exploration ends when none is).
    pub finished_check_period: f64,
    /// A path's goal is reached within this distance (m).
    pub arrive_distance: f64,
    /// A goal not reached in this long is given up and avoided (s).
    pub goal_timeout: f64,
    /// A path along which the robot has not moved `route_stuck_distance` in this long (s) is
    /// given up, its goal avoided: the map, seen anew at each turn, opens and closes a way
    /// there, so that each re-plan turns the robot back (it would turn on the spot until the
    /// goal timeout). Driving at 0.1 m/s it moves 1 m in 10 s.
    pub route_stuck_time: f64,
    /// See `route_stuck_time` (m).
    pub route_stuck_distance: f64,
    /// How far a loop escape looks for a skeleton section not yet followed (m of path).
    pub escape_search: f64,
    /// An escape whose goal has been seen from afar goes on to the nearest frontier instead if
    /// the way there is at most this long (m): corners left nearby are searched in one go
    /// rather than each after `no_progress_time` of wall following.
    pub chain_distance: f64,
    /// A skeleton cell this near the path driven has been followed (m).
    pub followed_radius: f64,
    /// How far ahead along a path the waypoint is (m).
    pub path_look_ahead: f64,
    /// A new wall-following waypoint this far off the bearing of the one being driven to waits
    /// until that one is reached (rad).
    pub waypoint_switch_angle: f64,
    /// Asked to drive but not moving for this long (s), the robot is stuck on something the
    /// laser cannot see (a low box, a step): it marks an obstacle ahead and backs off.
    pub stall_time: f64,
    /// Where the unseen obstacle is marked: this far ahead of the robot's centre (m).
    pub bump_distance: f64,
    /// Backing off after a stall: for this long (s) ...
    pub back_off_time: f64,
    /// ... at this speed (m/s).
    pub back_off_speed: f64,
    /// Asked to drive but held still by the safety layer this long (s) (something it can see is
    /// too close ahead, often found only once the robot stood next to it), the robot drives out
    /// to where it has more room before going on.
    pub hold_time: f64,
    /// Driving out to more room ends after this long (s) ...
    pub clear_time: f64,
    /// ... or once the robot is this far (m) beyond the restricted radius from any wall.
    pub clear_margin: f64,
    /// A place counts as searched once it has been this near the robot, in its sight (m).
    pub search_range: f64,
    /// A search goal no way was found to is tried again after this long (s).
    pub unreachable_retry: f64,
    /// The search counts a place searched only once it has been in the cameras' view (the
    /// arm's aim, see [`GazeConfig`], and the thermal camera's field of view), not merely in the
    /// laser's: a victim is found by the cameras.
    pub search_in_camera_view: bool,
    /// Where no place left to search can be reached, the way is planned again taking as walls
    /// only cells whose log-odds is above this: seen occupied about three times more often than
    /// free. A person walking by leaves cells hit by a scan or two, which can box the robot in
    /// until it looks at them again; a wall seen for seconds is at the log-odds' clamp.
    pub boxed_in_wall_log_odds: f32,
    /// Following walls this long (s) without searching `min_new_area` more is going round in
    /// circles too, even where the path never quite closes: escape as from a loop. Along new
    /// ground the robot searches square metres every second; 10 s without one is a wall whose
    /// other side or whose room has been seen already (30 s: arena T90 420–520 s, 10 s: 325–480).
    pub no_progress_time: f64,
    /// The area that counts as progress (m²).
    pub min_new_area: f64,
    /// Stop and scan after this many metres driven (0: never).
    pub scan_every_distance: f64,
    /// Stop and scan after this many seconds (0: never) ...
    pub scan_every_time: f64,
    /// ... once the robot is this far from where it took the last (m): one standing still
    /// (its search finished, or held) sees nothing new, and its keyframes would fill memory.
    pub scan_time_needs_distance: f64,
}

impl Default for ExploreConfig {
    fn default() -> Self {
        Self {
            local_side: 8.0,
            recentre_distance: 1.0,
            replan_period: 2.0,
            finished_check_period: 10.0,
            arrive_distance: 0.4,
            goal_timeout: 60.0,
            route_stuck_time: 10.0,
            route_stuck_distance: 0.3,
            escape_search: 6.0,
            chain_distance: 6.0,
            followed_radius: 0.8,
            path_look_ahead: 1.0,
            waypoint_switch_angle: 45f64.to_radians(),
            stall_time: 3.0,
            bump_distance: 0.4,
            back_off_time: 1.5,
            back_off_speed: 0.15,
            hold_time: 1.5,
            clear_time: 4.0,
            clear_margin: 0.1,
            search_range: 4.0,
            unreachable_retry: 30.0,
            search_in_camera_view: true,
            boxed_in_wall_log_odds: 2.5,
            no_progress_time: 10.0,
            min_new_area: 1.0,
            scan_every_distance: 8.0,
            scan_every_time: 90.0,
            scan_time_needs_distance: 0.5,
        }
    }
}

/// What the explorer is doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Activity {
    /// Following a wall.
    FollowingWall,
    /// Escaping a loop along a planned path.
    Escaping,
    /// Driving to a frontier along a planned path.
    ToFrontier,
    /// Driving to the unsearched place worth most along a planned path.
    Searching,
    /// Nothing left to explore that can be reached.
    Finished,
}

/// One step's output.
#[derive(Clone, Debug)]
pub struct Decision {
    /// The velocity asked (the safety layer still limits it).
    pub twist: Twist,
    /// What it is doing.
    pub activity: Activity,
    /// Where it is heading (m).
    pub waypoint: Option<DVec2>,
    /// The path being followed, if any (m).
    pub path: Vec<DVec2>,
    /// Stop and take a keyframe now.
    pub scan_here: bool,
    /// Something to tell the operator.
    pub event: Option<String>,
}

/// What the explorer did over a run, and what it cost.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ExplorerStats {
    /// Loops detected and escaped.
    pub loop_escapes: u64,
    /// Times the safety layer held the robot still long enough that it drove out to more room.
    pub safety_holds: u64,
    /// Escapes to a skeleton section nearby (no whole-map plan needed).
    pub local_escapes: u64,
    /// Plans over the whole map (A* and Dijkstra runs).
    pub plans: u64,
    /// Plans that found no way.
    pub failed_plans: u64,
    /// Goals given up.
    pub goals_given_up: u64,
    /// CPU seconds building and updating the local Voronoi grid.
    pub local_grid_s: f64,
    /// CPU seconds building whole-map Voronoi grids.
    pub map_grid_s: f64,
    /// CPU seconds planning.
    pub planning_s: f64,
    /// CPU seconds in the wall follower.
    pub following_s: f64,
}

/// Why there is no goal to go to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum NoGoal {
    /// Nothing is left unexplored.
    NoneLeft,
    /// Something is, but no way there was found from here.
    Unreachable,
    /// Nothing left can be reached from here, even through cells seen occupied only a few
    /// times: the fault is where the robot stands (or what the map holds of round it).
    BoxedIn,
}

/// A path being followed.
#[derive(Clone, Debug)]
struct Route {
    cells: Vec<Cell>,
    /// Why: escaping a loop, or heading for a frontier.
    activity: Activity,
    started: f64,
    planned: f64,
    /// When and where the robot last moved `route_stuck_distance` along it.
    moved: Option<(f64, DVec2)>,
    /// Whether its goal is a frontier (else a skeleton section nearby).
    to_frontier: bool,
    /// Planned on the map's confirmed walls only (see `boxed_in_wall_log_odds`), and so
    /// planned again.
    confirmed_walls: bool,
}

impl Route {
    /// Along `plan`, for `activity`, planned and started at `time`.
    fn new(plan: Plan, activity: Activity, time: f64) -> Self {
        Self {
            cells: plan.cells,
            activity,
            started: time,
            planned: time,
            moved: None,
            to_frontier: false,
            confirmed_walls: false,
        }
    }

    /// Along `plan` to a frontier.
    fn to_frontier(plan: Plan, activity: Activity, time: f64) -> Self {
        Self {
            to_frontier: true,
            ..Self::new(plan, activity, time)
        }
    }
}

/// The explorer.
pub struct Explorer {
    config: ExplorerConfig,
    strategy: Strategy,
    follower: WallFollower,
    loops: LoopDetector,
    local: Option<(VoronoiGrid, DVec2)>,
    route: Option<Route>,
    /// Goals given up (m), avoided from then on.
    given_up: Vec<DVec2>,
    /// Why goals were given up since the last step, for the operator.
    notices: Vec<String>,
    /// Turning on the spot until this time (s), to look round: see [`NoGoal::BoxedIn`].
    looking_round_until: f64,
    finished: bool,
    finished_checked: f64,
    /// The wall follower's waypoint being driven to.
    held_waypoint: Option<DVec2>,
    /// Obstacles the laser cannot see, found by getting stuck on them (m).
    bumps: Vec<DVec2>,
    /// Obstacles the laser cannot see that other sensors found (the depth camera's low
    /// obstacles, m): whole-map plans go round them too.
    low_obstacles: Vec<DVec2>,
    /// Where the safety layer last held the robot still long enough to drive out (m).
    last_hold: Option<DVec2>,
    /// The last twist the safety layer let through, if told.
    last_commanded: Option<Twist>,
    /// When and where the last escape to a skeleton section nearby started.
    last_local_escape: Option<(f64, DVec2)>,
    /// When and where the robot last made progress while asked to drive.
    progress: (f64, DVec2),
    /// Distance asked since then (m), and when it was last added to.
    asked_distance: f64,
    progress_time: f64,
    /// The last velocity asked.
    last_asked: Twist,
    /// Backing off after a stall until this time (s).
    backing_off_until: f64,
    /// Since when the safety layer has held the robot still while it was asked to drive (s).
    held_since: Option<f64>,
    /// Driving out to more room after being held: until this time (s), towards this point (m).
    clearing: Option<(f64, DVec2)>,
    /// Where the robot has searched.
    searched: Option<Searched>,
    /// The map's cell side (m), as of the last step.
    resolution: f64,
    /// When the searched area last grew by the minimum, and its size then (cells).
    search_progress: (f64, usize),
    last_scan: (f64, f64, DVec2),
    /// The search's goal, and why (its unsearched area and the way there).
    goal: Option<ScoredGoal>,
    /// The last step's waypoint: where the arm aims the cameras.
    last_waypoint: Option<DVec2>,
    /// Search goals no way was found to (m), when last, and how many times: avoided until the
    /// retry time is up.
    unreachable: Vec<(DVec2, f64, u32)>,
    stats: ExplorerStats,
}

impl Explorer {
    /// An explorer with `strategy`.
    pub fn new(config: ExplorerConfig, strategy: Strategy) -> Self {
        let side = match strategy {
            Strategy::Right => Side::Right,
            _ => Side::Left,
        };
        Self {
            follower: WallFollower::new(config.follower.clone(), side),
            loops: LoopDetector::new(config.loops.clone()),
            config,
            strategy,
            local: None,
            route: None,
            given_up: Vec::new(),
            notices: Vec::new(),
            looking_round_until: f64::NEG_INFINITY,
            finished: false,
            held_waypoint: None,
            bumps: Vec::new(),
            low_obstacles: Vec::new(),
            last_hold: None,
            last_commanded: None,
            last_local_escape: None,
            progress: (0.0, DVec2::ZERO),
            asked_distance: 0.0,
            progress_time: 0.0,
            last_asked: Twist::ZERO,
            backing_off_until: f64::NEG_INFINITY,
            held_since: None,
            clearing: None,
            searched: None,
            // Replaced by the map's at the first step.
            resolution: 0.05,
            search_progress: (0.0, 0),
            // The first check waits a period: at the start the map holds next to nothing.
            finished_checked: 0.0,
            last_scan: (0.0, 0.0, DVec2::ZERO),
            goal: None,
            last_waypoint: None,
            unreachable: Vec::new(),
            stats: ExplorerStats::default(),
        }
    }

    /// The strategy.
    pub fn strategy(&self) -> Strategy {
        self.strategy
    }

    /// Switches to another strategy (the operator's choice); a path under way is dropped.
    pub fn set_strategy(&mut self, strategy: Strategy) {
        self.strategy = strategy;
        self.route = None;
        self.finished = false;
        match strategy {
            Strategy::Left => self.follower.set_side(Side::Left),
            Strategy::Right => self.follower.set_side(Side::Right),
            Strategy::Frontier | Strategy::Search => {}
        }
    }

    /// The search's goal being driven to, and why: its unsearched area and the way there.
    pub fn goal(&self) -> Option<&ScoredGoal> {
        self.goal.as_ref().filter(|_| {
            self.route
                .as_ref()
                .is_some_and(|r| r.activity == Activity::Searching)
        })
    }

    /// What it did so far.
    pub fn stats(&self) -> &ExplorerStats {
        &self.stats
    }

    /// The path driven (m of path).
    pub fn path_length(&self) -> f64 {
        self.loops.path_length()
    }

    /// The range within which a place counts as searched (m).
    pub fn search_range(&self) -> f64 {
        self.config.explore.search_range
    }

    /// The area searched so far (m²).
    pub fn searched_area(&self) -> f64 {
        self.searched.as_ref().map_or(0.0, Searched::area)
    }

    /// The local Voronoi grid, as of the last step.
    pub fn local_grid(&self) -> Option<&VoronoiGrid> {
        self.local.as_ref().map(|(g, _)| g)
    }

    /// Obstacles the laser cannot see that other sensors found (m, map frame), for the plans
    /// over the whole map; the local grid takes those near the robot with each step's points.
    pub fn set_low_obstacles(&mut self, points: Vec<DVec2>) {
        self.low_obstacles = points;
    }

    /// Obstacles found by getting stuck on them (m, map frame).
    pub fn bumps(&self) -> &[DVec2] {
        &self.bumps
    }

    /// One step at `time` with the robot at `pose` on `map`, `obstacles` the latest scan's
    /// returns in the map frame.
    pub fn step(
        &mut self,
        time: f64,
        pose: Pose2,
        map: &OccupancyGrid,
        obstacles: &[DVec2],
    ) -> Decision {
        let mut decision = self.decide(time, pose, map, obstacles);
        if decision.event.is_none() && !self.notices.is_empty() {
            decision.event = Some(self.notices.join("; "));
        }
        self.notices.clear();
        self.last_asked = decision.twist;
        self.last_waypoint = decision.waypoint;
        decision
    }

    /// What the safety layer let through of the last step's twist: a robot it stops for an
    /// obstacle it can see has not run into one it cannot.
    pub fn commanded(&mut self, twist: Twist) {
        self.last_commanded = Some(twist);
    }

    /// Whether the safety layer has held the robot still for the hold time while it was asked to
    /// drive (it lets a turn through, so turning alone is never held).
    fn held(&mut self, time: f64) -> bool {
        let asked = self.last_asked.linear.abs();
        let let_through = self.last_commanded.map_or(asked, |t| t.linear.abs());
        if asked < 0.02 || let_through > 0.25 * asked {
            self.held_since = None;
            return false;
        }
        let since = *self.held_since.get_or_insert(time);
        if time - since < self.config.explore.hold_time {
            return false;
        }
        self.held_since = None;
        true
    }

    /// A point a short drive away, in sight, where the robot has the most room: the local
    /// grid's clearance there, less a little for the turn to face it. Backwards if none is
    /// better than here.
    fn more_room(&self, pose: Pose2) -> DVec2 {
        const DIRECTIONS: usize = 16;
        const DISTANCE: f64 = 0.4;
        let here = pose.position();
        let behind = pose.transform_point(DVec2::new(-0.3, 0.0));
        let Some((grid, _)) = &self.local else {
            return behind;
        };
        let own = grid.clearance(grid.cell_of(here));
        let best = (0..DIRECTIONS)
            .filter_map(|k| {
                let heading = k as f64 * std::f64::consts::TAU / DIRECTIONS as f64;
                let to = here + DVec2::from_angle(heading) * DISTANCE;
                let cell = grid.cell_of(to);
                if !grid.is_known(cell)
                    || grid.status(cell) == Status::Wall
                    || !WallFollower::visible(grid, here, to)
                {
                    return None;
                }
                let turn = normalize_angle(heading - pose.theta).abs();
                let room = grid.clearance(cell).min(grid.expansion_limit());
                Some((room - 0.02 * turn, room, to))
            })
            .max_by(|a, b| a.0.total_cmp(&b.0));
        match best {
            Some((_, room, to)) if room > own + 1e-9 => to,
            _ => behind,
        }
    }

    /// Whether the robot has been driven without moving: if so, the unseen obstacle is marked
    /// and the robot backs off.
    fn stalled(&mut self, time: f64, pose: Pose2) -> bool {
        let here = pose.position();
        let c = &self.config.explore;
        // How far it was driven since it last made progress: creeping counts too (a robot
        // driven at 2 cm/s that never moves is as stuck as one driven at 40).
        let driven = self.last_commanded.take().unwrap_or(self.last_asked);
        let dt = (time - self.progress_time).max(0.0);
        self.progress_time = time;
        self.asked_distance += driven.linear.abs() * dt;
        let moved = here.distance(self.progress.1);
        if moved > 0.1 || driven.linear.abs() < 1e-3 {
            self.progress = (time, here);
            self.asked_distance = 0.0;
            return false;
        }
        if time - self.progress.0 < c.stall_time || self.asked_distance < 0.1 {
            return false;
        }
        self.asked_distance = 0.0;
        let ahead = if driven.linear > 0.0 { 1.0 } else { -1.0 } * c.bump_distance;
        // A short mark (the width of the robot's front): a longer one could close a doorway.
        for k in -1..=1 {
            self.bumps
                .push(pose.transform_point(DVec2::new(ahead, 0.1 * f64::from(k))));
        }
        self.progress = (time, here);
        self.backing_off_until = time + c.back_off_time;
        self.held_waypoint = None;
        self.route = None;
        // The old local grid is rebuilt with the new obstacle.
        self.local = None;
        true
    }

    fn decide(
        &mut self,
        time: f64,
        pose: Pose2,
        map: &OccupancyGrid,
        obstacles: &[DVec2],
    ) -> Decision {
        let here = pose.position();
        self.resolution = map.resolution();
        let mut event = None;
        let held = self.held(time);
        if self.stalled(time, pose) {
            event = Some(format!(
                "stuck at ({:.2}, {:.2}) on something the laser cannot see: marked, backing off",
                here.x, here.y
            ));
        }
        let in_view = self.in_camera_view(time, pose, obstacles);
        let in_view: &[DVec2] = &in_view;
        self.searched
            .get_or_insert_with(|| Searched::new(map.resolution()))
            .look(here, in_view, self.config.explore.search_range);
        let mut seen: Vec<DVec2> = obstacles.to_vec();
        seen.extend_from_slice(&self.bumps);
        self.update_local(map, here, &seen);
        if time < self.backing_off_until {
            let twist = Twist {
                linear: -self.config.explore.back_off_speed * self.last_asked.linear.signum(),
                angular: 0.0,
            };
            return self.decision(twist, Activity::FollowingWall, None, false, event);
        }
        if held {
            self.stats.safety_holds += 1;
            self.held_waypoint = None;
            // Held again where it was held last: the way this route takes does not pass.
            let again = self.last_hold.is_some_and(|p| p.distance(here) < 0.3);
            self.last_hold = Some(here);
            if again
                && let Some(route) = self.route.take()
                && let Some(goal) = route.cells.last()
            {
                self.give_up(
                    self.grid_center(*goal),
                    "held twice at the same place on the way",
                );
            }
            let target = self.more_room(pose);
            self.clearing = Some((time + self.config.explore.clear_time, target));
            event = Some(format!(
                "held still by the safety layer at ({:.2}, {:.2}): driving out to ({:.2}, {:.2})",
                here.x, here.y, target.x, target.y
            ));
        }
        if let Some((until, target)) = self.clearing {
            let roomy = self.local.as_ref().is_some_and(|(g, _)| {
                g.clearance(g.cell_of(here))
                    >= g.restricted_radius() + self.config.explore.clear_margin
            });
            if time < until && !roomy && target.distance(here) > 0.05 {
                let twist = drive::towards(&self.config.drive, pose, target);
                let activity = self
                    .route
                    .as_ref()
                    .map_or(Activity::FollowingWall, |r| r.activity);
                return self.decision(twist, activity, Some(target), false, event);
            }
            self.clearing = None;
        }
        if time < self.looking_round_until {
            let twist = Twist {
                linear: 0.0,
                angular: self.config.drive.max_angular,
            };
            return self.decision(twist, Activity::Searching, None, false, event);
        }
        let looped = self.loops.update(time, pose);
        let scan_here = self.scan_due(time, here);
        if self.finished {
            return self.decision(Twist::ZERO, Activity::Finished, None, scan_here, None);
        }
        if time - self.finished_checked >= self.config.explore.finished_check_period
            && self.route.is_none()
        {
            self.finished_checked = time;
            let grid = self.map_grid(map);
            // Finished only when nothing is left: a frontier that cannot be reached from here
            // now may be reachable once the map or the robot has moved.
            let left = if self.strategy == Strategy::Search {
                self.best_goal(time, &grid, pose).map(|_| ())
            } else {
                self.nearest_frontier(&grid, &self.frontiers(&grid), pose)
                    .map(|_| ())
            };
            if left == Err(NoGoal::NoneLeft) {
                self.finished = true;
                return self.decision(
                    Twist::ZERO,
                    Activity::Finished,
                    None,
                    scan_here,
                    Some("exploration finished: no frontier left that can be reached".into()),
                );
            }
        }
        let stale = self.no_progress(time);
        if !self.strategy.plans_goals() && self.route.is_none() {
            let why = match (looped, stale) {
                (Some(found), _) => Some(format!(
                    "loop detected ({:.0} m round): escaping",
                    found.length
                )),
                (None, true) => Some(format!(
                    "nothing new searched in {:.0} s: escaping",
                    self.config.explore.no_progress_time
                )),
                (None, false) => None,
            };
            if let Some(why) = why {
                self.stats.loop_escapes += 1;
                self.loops.reset();
                self.search_progress = (time, self.searched.as_ref().map_or(0, Searched::count));
                self.start_escape(time, pose, map);
                let goal = self
                    .route
                    .as_ref()
                    .and_then(|r| r.cells.last())
                    .map(|c| self.grid_center(*c));
                event = Some(match goal {
                    Some(g) => format!("{why} to ({:.2}, {:.2})", g.x, g.y),
                    None => format!("{why}: nowhere to go, following the other wall"),
                });
            }
        }
        if self.strategy.plans_goals() && self.route.is_none() {
            let activity = self.goal_activity();
            if self.strategy == Strategy::Search {
                self.plan_to_goal(time, pose, map);
            } else {
                self.plan_to_frontier(time, pose, map, activity);
            }
            if self.route.is_none() {
                return self.decision(Twist::ZERO, activity, None, scan_here, event);
            }
        }
        if let Some(route) = self.route.clone() {
            if let Some((twist, waypoint)) = self.follow_route(time, pose, map, &route) {
                let activity = self.route.as_ref().map_or(route.activity, |r| r.activity);
                let mut d = self.decision(twist, activity, Some(waypoint), scan_here, event);
                d.path = self.route.as_ref().map_or_else(Vec::new, |r| {
                    r.cells.iter().map(|c| self.grid_center(*c)).collect()
                });
                return d;
            }
            // Arrived or given up: back to the strategy's own behaviour.
            if self.strategy.plans_goals() {
                let activity = self.goal_activity();
                return self.decision(Twist::ZERO, activity, None, scan_here, event);
            }
        }
        let (twist, waypoint) = self.follow_wall(pose);
        self.decision(twist, Activity::FollowingWall, waypoint, scan_here, event)
    }

    /// The returns of `obstacles` that the cameras look towards, for a search that counts only
    /// what they saw (all of them otherwise): the arm aims as the robot loop aims it for the
    /// last waypoint ([`super::gaze::aim`]), and the camera takes in its field of view round
    /// that.
    fn in_camera_view<'a>(
        &self,
        time: f64,
        pose: Pose2,
        obstacles: &'a [DVec2],
    ) -> Cow<'a, [DVec2]> {
        let gaze = &self.config.gaze;
        if self.strategy != Strategy::Search || !self.config.explore.search_in_camera_view {
            return Cow::Borrowed(obstacles);
        }
        let pan = if gaze.enabled {
            super::gaze::aim(gaze, pose, self.last_waypoint, time)[0]
        } else {
            0.0
        };
        let here = pose.position();
        let towards = pose.theta + pan;
        obstacles
            .iter()
            .copied()
            .filter(|p| {
                let d = *p - here;
                normalize_angle(d.y.atan2(d.x) - towards).abs() <= super::gaze::CAMERA_HALF_VIEW
            })
            .collect::<Vec<_>>()
            .into()
    }

    /// Whether the searched area has not grown by the minimum for the no-progress time.
    fn no_progress(&mut self, time: f64) -> bool {
        let c = &self.config.explore;
        let count = self.searched.as_ref().map_or(0, Searched::count);
        let cell_area = self
            .local
            .as_ref()
            .map_or(0.0025, |(g, _)| g.resolution() * g.resolution());
        if (count - self.search_progress.1.min(count)) as f64 * cell_area >= c.min_new_area
            || self.route.is_some()
        {
            self.search_progress = (time, count);
            return false;
        }
        time - self.search_progress.0 >= c.no_progress_time
    }

    fn decision(
        &self,
        twist: Twist,
        activity: Activity,
        waypoint: Option<DVec2>,
        scan_here: bool,
        event: Option<String>,
    ) -> Decision {
        Decision {
            twist,
            activity,
            waypoint,
            path: Vec::new(),
            scan_here,
            event,
        }
    }

    fn grid_center(&self, c: Cell) -> DVec2 {
        cell_center(c, self.resolution)
    }

    fn scan_due(&mut self, time: f64, here: DVec2) -> bool {
        let c = &self.config.explore;
        let (at_path, at_time, at) = self.last_scan;
        let path = self.loops.path_length();
        let due = scan_due(c, path - at_path, here.distance(at), time - at_time);
        if due {
            self.last_scan = (path, time, here);
        }
        due
    }

    fn update_local(&mut self, map: &OccupancyGrid, here: DVec2, obstacles: &[DVec2]) {
        let started = Instant::now();
        let c = &self.config.explore;
        match &mut self.local {
            Some((grid, centre)) if centre.distance(here) < c.recentre_distance => {
                grid.update(map, obstacles);
            }
            _ => {
                let grid = VoronoiGrid::around(
                    self.config.voronoi.clone(),
                    map,
                    here,
                    c.local_side,
                    obstacles,
                );
                self.local = Some((grid, here));
            }
        }
        self.stats.local_grid_s += started.elapsed().as_secs_f64();
    }

    fn map_grid(&mut self, map: &OccupancyGrid) -> VoronoiGrid {
        self.map_grid_with(map, self.config.voronoi.clone())
    }

    /// The map's grid with only its confirmed walls (`boxed_in_wall_log_odds`).
    fn confirmed_walls_grid(&mut self, map: &OccupancyGrid) -> VoronoiGrid {
        let config = VoronoiConfig {
            wall_log_odds: self.config.explore.boxed_in_wall_log_odds,
            ..self.config.voronoi.clone()
        };
        self.map_grid_with(map, config)
    }

    fn map_grid_with(&mut self, map: &OccupancyGrid, config: VoronoiConfig) -> VoronoiGrid {
        let started = Instant::now();
        let mut extra = self.bumps.clone();
        extra.extend_from_slice(&self.low_obstacles);
        let grid = VoronoiGrid::of_map_and(config, map, &extra);
        self.stats.map_grid_s += started.elapsed().as_secs_f64();
        grid
    }

    fn follow_wall(&mut self, pose: Pose2) -> (Twist, Option<DVec2>) {
        let started = Instant::now();
        let Some((grid, _)) = &self.local else {
            return (Twist::ZERO, None);
        };
        let result = self.follower.target(grid, pose);
        self.stats.following_s += started.elapsed().as_secs_f64();
        let drive = &self.config.drive;
        match result {
            Ok(target) => {
                let waypoint = hold_waypoint(
                    &mut self.held_waypoint,
                    &self.config.explore,
                    grid,
                    pose,
                    target.waypoint,
                );
                (drive::towards(drive, pose, waypoint), Some(waypoint))
            }
            // No wall near: go straight until one is (the safety layer slows it near one).
            Err(FollowError::NoWall) => {
                let ahead = pose.transform_point(DVec2::new(1.0, 0.0));
                (drive::towards(drive, pose, ahead), Some(ahead))
            }
            // A wall but no line beside it that can be seen (a tight spot, say with something
            // found just now close round it): the way out to the nearest skeleton, else turn
            // away from the wall to find one.
            Err(FollowError::NoSkeleton | FollowError::ClosedLoop) => {
                match way_out(grid, &self.config.planner, pose) {
                    Some(waypoint) => (drive::towards(drive, pose, waypoint), Some(waypoint)),
                    None => (
                        Twist {
                            linear: 0.0,
                            angular: -self.follower.side().sign() * drive.max_angular * 0.5,
                        },
                        None,
                    ),
                }
            }
        }
    }

    /// A loop was found: to an unfollowed skeleton section nearby, else to the nearest frontier.
    fn start_escape(&mut self, time: f64, pose: Pose2, map: &OccupancyGrid) {
        let started = Instant::now();
        // An escape nearby that led to no new ground soon after is not tried again: the
        // skeleton sections left round here (a ramp's rims, a cluttered corner) are not where
        // the unexplored is.
        let c = &self.config.explore;
        let local_failed = self.last_local_escape.is_some_and(|(at, from)| {
            time - at < 2.0 * c.no_progress_time + c.goal_timeout
                && from.distance(pose.position()) < c.escape_search
        });
        let local = self
            .local
            .as_ref()
            .map(|(g, _)| g)
            .filter(|_| !local_failed);
        let here = pose.position();
        let local_plan = local.and_then(|grid| {
            let loops = &self.loops;
            let searched = self.searched.as_ref();
            let radius = self.config.explore.followed_radius;
            let reach = self.config.explore.escape_search;
            let unfollowed = |c: Cell| {
                let p = grid.center_of(c);
                grid.is_skeleton(c)
                    && p.distance(here) > radius
                    && p.distance(here) < reach
                    && !loops.passed_near(p, radius)
                    && searched.is_none_or(|s| !s.contains(c))
            };
            astar::plan(
                grid,
                &self.config.planner,
                grid.cell_of(here),
                Goal::Nearest(&unfollowed),
            )
            .ok()
        });
        self.stats.planning_s += started.elapsed().as_secs_f64();
        if let Some(plan) = local_plan {
            self.stats.local_escapes += 1;
            self.last_local_escape = Some((time, here));
            self.route = Some(Route::new(plan, Activity::Escaping, time));
            return;
        }
        self.plan_to_frontier(time, pose, map, Activity::Escaping);
        if self.route.is_none() {
            // Nowhere to escape to: follow the other wall instead, which leaves the loop.
            let other = self.follower.side().other();
            self.follower.set_side(other);
            self.held_waypoint = None;
        }
    }

    fn frontiers(&self, grid: &VoronoiGrid) -> Vec<Frontier> {
        frontier::frontiers(grid, &self.config.frontier, self.searched.as_ref())
    }

    /// A plan to the nearest of `regions` (the frontiers of `grid`) not given up.
    fn nearest_frontier(
        &mut self,
        grid: &VoronoiGrid,
        regions: &[Frontier],
        pose: Pose2,
    ) -> Result<Plan, NoGoal> {
        let started = Instant::now();
        let given_up = &self.given_up;
        let radius = self.config.explore.arrive_distance.max(1.0);
        let cells: HashSet<Cell> = regions
            .iter()
            .flat_map(|r| r.cells.iter().copied())
            .filter(|c| {
                let p = grid.center_of(*c);
                !given_up.iter().any(|g| g.distance(p) < radius)
            })
            .collect();
        if cells.is_empty() {
            self.stats.planning_s += started.elapsed().as_secs_f64();
            return Err(NoGoal::NoneLeft);
        }
        let is_goal = |c: Cell| cells.contains(&c);
        let result = astar::plan(
            grid,
            &self.config.planner,
            grid.cell_of(pose.position()),
            Goal::Nearest(&is_goal),
        );
        self.stats.plans += 1;
        self.stats.planning_s += started.elapsed().as_secs_f64();
        result.map_err(|_| {
            self.stats.failed_plans += 1;
            NoGoal::Unreachable
        })
    }

    /// What a goal-planning strategy is doing while it drives.
    fn goal_activity(&self) -> Activity {
        if self.strategy == Strategy::Search {
            Activity::Searching
        } else {
            Activity::ToFrontier
        }
    }

    /// The unsearched place worth most from `pose` on `grid`, and the way there: the best few
    /// by straight-line distance planned with A*, then valued by their ways' lengths.
    fn best_goal(
        &mut self,
        time: f64,
        grid: &VoronoiGrid,
        pose: Pose2,
    ) -> Result<(Plan, ScoredGoal), NoGoal> {
        let started = Instant::now();
        let here = pose.position();
        let config = &self.config;
        let avoid = config.explore.arrive_distance.max(1.0);
        let unsearched = UnsearchedArea::new(grid, self.searched.as_ref());
        let candidates = unsearched.candidates(
            &config.goals,
            config.explore.search_range,
            here,
            &self.given_up,
            avoid,
        );
        if candidates.is_empty() {
            self.stats.planning_s += started.elapsed().as_secs_f64();
            return Err(NoGoal::NoneLeft);
        }
        let retry = config.explore.unreachable_retry;
        let unreachable = &self.unreachable;
        let candidates: Vec<ScoredGoal> = candidates
            .into_iter()
            .filter(|g| {
                unreachable
                    .iter()
                    .all(|(p, at, _)| time - at >= retry || p.distance(g.position) >= avoid)
            })
            .collect();
        if candidates.is_empty() {
            self.stats.planning_s += started.elapsed().as_secs_f64();
            return Err(NoGoal::Unreachable);
        }
        let start = grid.cell_of(here);
        let mut best: Option<(Plan, ScoredGoal)> = None;
        // Not planned for again at every step: the search goes elsewhere, and tries again later
        // (the map or the robot may have moved by then).
        let mut unreachable: Vec<DVec2> = Vec::new();
        let mut start_blocked = false;
        for mut goal in goals::to_plan(&config.goals, &candidates) {
            self.stats.plans += 1;
            let plan = match astar::plan(grid, &config.planner, start, Goal::Cell(goal.cell)) {
                Ok(plan) => plan,
                Err(PlanError::BadStart) => {
                    self.stats.failed_plans += 1;
                    start_blocked = true;
                    break;
                }
                Err(PlanError::Unreachable { .. }) => {
                    self.stats.failed_plans += 1;
                    unreachable.push(goal.position);
                    continue;
                }
            };
            goal.distance = way_length(config, grid, pose, &plan.cells);
            goal.score = goals::value(&config.goals, goal.area, goal.distance);
            if best.as_ref().is_none_or(|(_, b)| goal.score > b.score) {
                best = Some((plan, goal));
            }
        }
        if best.is_none() && !start_blocked {
            // None of the best few can be reached: the nearest candidate that can.
            let cells: HashSet<Cell> = candidates.iter().map(|g| g.cell).collect();
            let is_goal = |c: Cell| cells.contains(&c);
            self.stats.plans += 1;
            match astar::plan(grid, &config.planner, start, Goal::Nearest(&is_goal)) {
                Ok(plan) => {
                    if let Some(mut goal) = plan
                        .cells
                        .last()
                        .and_then(|c| candidates.iter().find(|g| g.cell == *c))
                        .copied()
                    {
                        goal.distance = way_length(config, grid, pose, &plan.cells);
                        goal.score = goals::value(&config.goals, goal.area, goal.distance);
                        best = Some((plan, goal));
                    }
                }
                Err(PlanError::Unreachable { expanded }) if !boxed_in(grid, expanded) => {
                    // The robot reaches most of what it has seen: what is left lies where no
                    // way goes (seen through a gap, past a wall); all of it is tried again after
                    // the retry time, and given up after the tries.
                    self.stats.failed_plans += 1;
                    unreachable.extend(candidates.iter().map(|g| g.position));
                }
                Err(_) => {
                    self.stats.failed_plans += 1;
                    start_blocked = true;
                }
            }
        }
        if start_blocked {
            // No place left to search can be reached from here, or the robot's own cell is a
            // wall on the map: the fault is where the robot stands, not in the goals, none of
            // which is counted against.
            self.stats.planning_s += started.elapsed().as_secs_f64();
            return Err(NoGoal::BoxedIn);
        }
        for at in unreachable {
            self.found_unreachable(at, time);
        }
        self.stats.planning_s += started.elapsed().as_secs_f64();
        best.ok_or(NoGoal::Unreachable)
    }

    /// Whether map cell `c` is searched and borders on no cell never seen (by the local grid):
    /// no goal for a search.
    fn goal_searched(&self, c: Cell) -> bool {
        let Some((grid, _)) = &self.local else {
            return false;
        };
        self.searched.as_ref().is_some_and(|s| s.contains(c))
            && [(1, 0), (-1, 0), (0, 1), (0, -1)]
                .iter()
                .all(|(dx, dy)| grid.is_known((c.0 + dx, c.1 + dy)))
    }

    /// `goal` is no goal again (a search does not go within a metre of it), for the reason `why`.
    fn give_up(&mut self, goal: DVec2, why: &str) {
        self.stats.goals_given_up += 1;
        self.given_up.push(goal);
        self.notices.push(format!(
            "gave up the goal at ({:.2}, {:.2}): {why}",
            goal.x, goal.y
        ));
    }

    /// No way was found to the search goal at `at`: it is avoided for the retry time, and given
    /// up after [`UNREACHABLE_TRIES`] tries.
    fn found_unreachable(&mut self, at: DVec2, time: f64) {
        let near = self.config.explore.arrive_distance.max(1.0);
        match self
            .unreachable
            .iter_mut()
            .find(|(p, _, _)| p.distance(at) < near)
        {
            Some(entry) => {
                entry.1 = time;
                entry.2 += 1;
                if entry.2 >= UNREACHABLE_TRIES {
                    self.give_up(at, "no way found there in three tries");
                }
            }
            None => self.unreachable.push((at, time, 1)),
        }
    }

    fn plan_to_goal(&mut self, time: f64, pose: Pose2, map: &OccupancyGrid) {
        let grid = self.map_grid(map);
        let mut found = self.best_goal(time, &grid, pose);
        let mut confirmed_walls = false;
        if found.as_ref().err() == Some(&NoGoal::BoxedIn) {
            // Boxed in by the map as it is: perhaps by what someone walking by left in it.
            let grid = self.confirmed_walls_grid(map);
            found = self.best_goal(time, &grid, pose);
            confirmed_walls = found.is_ok();
        }
        let here = pose.position();
        self.route = match found {
            Ok((plan, goal)) => {
                if confirmed_walls {
                    self.notices.push(format!(
                        "no way out of ({:.2}, {:.2}) on the map: heading for ({:.2}, {:.2}) \
                         through cells seen occupied only a few times",
                        here.x, here.y, goal.position.x, goal.position.y
                    ));
                }
                self.goal = Some(goal);
                let mut route = Route::to_frontier(plan, Activity::Searching, time);
                route.confirmed_walls = confirmed_walls;
                Some(route)
            }
            Err(NoGoal::BoxedIn) => {
                // Drives out to more room (off a low obstacle marked under it), then turns
                // round on the spot: the map takes no scan from a robot standing still, so what
                // boxed it in (someone who stood in a doorway) is not cleared until it moves.
                let target = self.more_room(pose);
                let drive = &self.config.drive;
                let turn = std::f64::consts::TAU / drive.max_angular.max(1e-3);
                self.clearing = Some((time + self.config.explore.clear_time, target));
                // No goal is planned for until the turn is done (`decide` turns first).
                self.looking_round_until = time + turn;
                self.notices.push(format!(
                    "no place left to search can be reached from ({:.2}, {:.2}): driving out to \
                     ({:.2}, {:.2}), looking round, and trying again",
                    here.x, here.y, target.x, target.y
                ));
                None
            }
            Err(_) => None,
        };
    }

    fn plan_to_frontier(
        &mut self,
        time: f64,
        pose: Pose2,
        map: &OccupancyGrid,
        activity: Activity,
    ) {
        let grid = self.map_grid(map);
        self.route = self
            .nearest_frontier(&grid, &self.frontiers(&grid), pose)
            .ok()
            .map(|plan| Route::to_frontier(plan, activity, time));
    }

    /// Drives along the route; `None` once it is over (arrived, or given up).
    fn follow_route(
        &mut self,
        time: f64,
        pose: Pose2,
        map: &OccupancyGrid,
        route: &Route,
    ) -> Option<(Twist, DVec2)> {
        let here = pose.position();
        let goal_cell = *route.cells.last()?;
        let goal = self.grid_center(goal_cell);
        let c = self.config.explore.clone();
        if goal.distance(here) <= c.arrive_distance {
            // A frontier still there once the robot stands at it cannot be seen from the floor
            // (behind a ramp's rise, under a table): it is not a goal again. A search's goal
            // searched on the way is no goal anyway, and giving it up would take the places
            // round it, which the cameras may not have looked at yet, with it.
            let searched_now =
                route.activity == Activity::Searching && self.goal_searched(goal_cell);
            if route.activity != Activity::FollowingWall && !searched_now {
                self.give_up(goal, "still unseen with the robot standing at it");
            }
            self.route = None;
            return None;
        }
        let moved = match route.moved {
            Some((_, at)) if at.distance(here) <= c.route_stuck_distance => route.moved,
            _ => Some((time, here)),
        };
        let stuck = moved.is_some_and(|(since, _)| time - since > c.route_stuck_time);
        if time - route.started > c.goal_timeout || stuck {
            let why = if stuck {
                "the robot made no way towards it"
            } else {
                "not reached in time"
            };
            self.give_up(goal, why);
            self.route = None;
            return None;
        }
        if let Some(r) = self.route.as_mut() {
            r.moved = moved;
        }
        // Frontier paths are planned again as the map grows: the frontier moves as it is seen.
        if route.activity != Activity::FollowingWall
            && time - route.planned >= c.replan_period
            && route.cells.len() > 1
        {
            let grid = if route.confirmed_walls {
                self.confirmed_walls_grid(map)
            } else {
                self.map_grid(map)
            };
            if route.activity == Activity::Searching {
                return self.follow_search(time, pose, &grid, goal_cell);
            }
            let regions = self.frontiers(&grid);
            let still_frontier = regions.iter().any(|r| r.cells.contains(&goal_cell));
            // The baseline goes on to the next frontier wherever it is; an escape does only to
            // one near (a corner left round here), else it goes on to its goal, so that wall
            // following resumes there, in the new ground, not back where it looped.
            let onward = (!still_frontier && route.to_frontier)
                .then(|| self.nearest_frontier(&grid, &regions, pose))
                .filter(|onward| {
                    self.strategy.plans_goals()
                        || onward.as_ref().is_ok_and(|plan| {
                            path_length(&plan.cells, grid.resolution()) <= c.chain_distance
                        })
                });
            if let Some(onward) = onward {
                let activity = route.activity;
                self.route = onward
                    .ok()
                    .map(|plan| Route::to_frontier(plan, activity, time));
            } else {
                let start = Instant::now();
                let replanned = astar::plan(
                    &grid,
                    &self.config.planner,
                    grid.cell_of(here),
                    Goal::Cell(goal_cell),
                );
                self.stats.plans += 1;
                self.stats.planning_s += start.elapsed().as_secs_f64();
                match replanned {
                    Ok(plan) => {
                        if let Some(r) = self.route.as_mut() {
                            r.cells = plan.cells;
                            r.planned = time;
                        }
                    }
                    Err(_) => {
                        self.stats.failed_plans += 1;
                        self.give_up(goal, "no way there on the grown map");
                        self.route = None;
                        return None;
                    }
                }
            }
        }
        self.drive_along_route(pose, goal)
    }

    /// A search's route, re-planned: on to the best goal once this one has been searched (seen
    /// from near enough), else the way to it planned again on the grown map.
    fn follow_search(
        &mut self,
        time: f64,
        pose: Pose2,
        grid: &VoronoiGrid,
        goal_cell: Cell,
    ) -> Option<(Twist, DVec2)> {
        let goal = self.grid_center(goal_cell);
        let searched = !goals::is_unsearched(grid, self.searched.as_ref(), goal_cell);
        let plan = if searched {
            self.best_goal(time, grid, pose).ok().map(|(plan, scored)| {
                self.goal = Some(scored);
                plan
            })
        } else {
            let start = Instant::now();
            let replanned = astar::plan(
                grid,
                &self.config.planner,
                grid.cell_of(pose.position()),
                Goal::Cell(goal_cell),
            );
            self.stats.plans += 1;
            self.stats.planning_s += start.elapsed().as_secs_f64();
            if replanned.is_err() {
                self.stats.failed_plans += 1;
                self.give_up(goal, "no way there on the grown map");
            }
            replanned.ok()
        };
        let Some(plan) = plan else {
            self.route = None;
            return None;
        };
        let same_goal = plan.cells.last() == Some(&goal_cell);
        let confirmed_walls = self.route.as_ref().is_some_and(|r| r.confirmed_walls);
        match self.route.as_mut() {
            Some(r) if same_goal => {
                r.cells = plan.cells;
                r.planned = time;
            }
            _ => {
                let mut route = Route::to_frontier(plan, Activity::Searching, time);
                route.confirmed_walls = confirmed_walls;
                self.route = Some(route);
            }
        }
        let goal = self.grid_center(*self.route.as_ref()?.cells.last()?);
        self.drive_along_route(pose, goal)
    }

    /// The twist along the route towards `goal`, and the waypoint; `None` (the route given up)
    /// when nothing of the way ahead can be seen on a route that is not a search's.
    fn drive_along_route(&mut self, pose: Pose2, goal: DVec2) -> Option<(Twist, DVec2)> {
        let here = pose.position();
        let c = &self.config.explore;
        let route = self.route.as_ref()?;
        let (grid, _) = self.local.as_ref()?;
        // The farthest cell of the path within the look-ahead that can be seen from here.
        let nearest = route
            .cells
            .iter()
            .enumerate()
            .min_by(|a, b| {
                let da = grid.center_of(*a.1).distance_squared(here);
                let db = grid.center_of(*b.1).distance_squared(here);
                da.total_cmp(&db)
            })
            .map_or(0, |(i, _)| i);
        let mut waypoint = grid.center_of(route.cells[nearest]);
        for cell in &route.cells[nearest..] {
            let p = grid.center_of(*cell);
            if p.distance(here) > c.path_look_ahead || !WallFollower::visible(grid, here, p) {
                break;
            }
            waypoint = p;
        }
        // Nothing of the way ahead can be seen from here: the plan passes closer to something
        // than the robot stands now (a narrow gap), or something new blocks it. A search goes
        // on along its plan a step at a time, for the plan says it passes: something that
        // blocks it holds it (safety), and a route it makes no way along is given up
        // (`route_stuck_time`). An escape or a frontier gives the goal up, and the wall
        // follower or the next frontier takes over: stepping on, a wall follower wedged itself
        // in the collapsed world's gaps (43.6 % searched, 2 036 near misses).
        if waypoint.distance(here) < 2.0 * grid.resolution()
            && goal.distance(here) > c.path_look_ahead
        {
            if route.activity != Activity::Searching {
                self.give_up(goal, "nothing of the way ahead can be seen");
                self.route = None;
                return None;
            }
            let step = BLIND_STEP.max(2.0 * grid.resolution());
            waypoint = route.cells[nearest..]
                .iter()
                .map(|cell| grid.center_of(*cell))
                .find(|p| p.distance(here) >= step)
                .unwrap_or(goal);
        }
        Some((drive::towards(&self.config.drive, pose, waypoint), waypoint))
    }
}

/// Whether a robot that reaches `expanded` cells of `grid` is boxed in: fewer than half of the
/// free cells seen. It drove to all of them, so they were reachable; a map that now shuts it in
/// a small part of them is wrong round it (what someone standing in a doorway left).
fn boxed_in(grid: &VoronoiGrid, expanded: usize) -> bool {
    let free = grid
        .known_cells()
        .iter()
        .zip(grid.statuses())
        .filter(|(known, status)| **known && **status != Status::Wall)
        .count();
    2 * expanded < free
}

/// How far along its path (m) a robot goes at a time where it cannot see its way ahead.
const BLIND_STEP: f64 = 0.15;

/// Tries after which a search goal no way is found to is given up for good: the map has had
/// a minute or more to open a way there.
const UNREACHABLE_TRIES: u32 = 3;

/// The way along `cells` from a robot at `pose`, as the distance it could have driven in the
/// time it takes (m): the path's length, and the turn on the spot to set off along it at the
/// top speed the turn costs (a way behind the robot is 1.6 m longer at 0.4 m/s and 0.8 rad/s).
fn way_length(config: &ExplorerConfig, grid: &VoronoiGrid, pose: Pose2, cells: &[Cell]) -> f64 {
    let length = path_length(cells, grid.resolution());
    let here = pose.position();
    let ahead = cells
        .iter()
        .map(|c| grid.center_of(*c))
        .find(|p| p.distance(here) >= config.explore.path_look_ahead);
    let turn = ahead.map_or(0.0, |p| {
        let d = p - here;
        normalize_angle(d.y.atan2(d.x) - pose.theta).abs()
    });
    let drive = &config.drive;
    length + turn * drive.max_linear / drive.max_angular.max(1e-3)
}

/// Length (m) of a path through the centres of `cells`.
fn path_length(cells: &[Cell], resolution: f64) -> f64 {
    cells
        .windows(2)
        .map(|w| {
            let (dx, dy) = (w[1].0 - w[0].0, w[1].1 - w[0].1);
            f64::from(dx * dx + dy * dy).sqrt() * resolution
        })
        .sum()
}

/// The waypoint to drive to, given the follower's new one: at a junction of skeleton lines
/// the trace may pick one branch, then the other, from one step to the next; a waypoint that
/// turns the robot far from the one it is driving to waits until that one is reached (or lost
/// from sight), so the robot does not swing on the spot between them.
fn hold_waypoint(
    held: &mut Option<DVec2>,
    config: &ExploreConfig,
    grid: &VoronoiGrid,
    pose: Pose2,
    new: DVec2,
) -> DVec2 {
    let here = pose.position();
    let bearing = |p: DVec2| (p - here).y.atan2((p - here).x);
    let keep = held.filter(|held| {
        held.distance(here) > config.arrive_distance
            && crate::geom::normalize_angle(bearing(*held) - bearing(new)).abs()
                > config.waypoint_switch_angle
            && WallFollower::visible(grid, here, *held)
    });
    let chosen = keep.unwrap_or(new);
    *held = Some(chosen);
    chosen
}

/// A waypoint on the way from `pose` to the nearest skeleton cell of `grid` at least a cell
/// away (the planner may leave the forbidden region, moving away from the wall), half a metre
/// along it; `None` without one.
fn way_out(grid: &VoronoiGrid, planner: &PlannerConfig, pose: Pose2) -> Option<DVec2> {
    let here = grid.cell_of(pose.position());
    let target = |c: Cell| c != here && grid.is_skeleton(c);
    let plan = astar::plan(grid, planner, here, Goal::Nearest(&target)).ok()?;
    let from = pose.position();
    plan.cells
        .iter()
        .map(|c| grid.center_of(*c))
        .take_while(|p| p.distance(from) <= 0.5)
        .last()
        .filter(|p| p.distance(from) > 1e-6)
}

/// Whether a stop-and-scan is due, `driven` metres along the path, `moved` metres away and
/// `elapsed` seconds after the last. The time rule takes the distance moved, not driven: a
/// pose standing still wavers by millimetres a scan, and that adds up along a path.
fn scan_due(c: &ExploreConfig, driven: f64, moved: f64, elapsed: f64) -> bool {
    (c.scan_every_distance > 0.0 && driven >= c.scan_every_distance)
        || (c.scan_every_time > 0.0
            && elapsed >= c.scan_every_time
            && moved >= c.scan_time_needs_distance)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn a_robot_standing_still_takes_no_timed_keyframes() {
        let c = ExploreConfig::default();
        // Every 8 m driven, however soon.
        assert!(scan_due(&c, 8.0, 8.0, 1.0));
        assert!(!scan_due(&c, 7.9, 7.9, 1.0));
        // Every 90 s, once it has moved.
        assert!(scan_due(&c, 1.0, 1.0, 90.0));
        assert!(!scan_due(&c, 1.0, 1.0, 89.0));
        // Standing (its search done, or held) for an hour, its pose wavering a metre's worth
        // of path: none.
        assert!(!scan_due(&c, 0.0, 0.0, 3600.0));
        assert!(!scan_due(&c, 1.0, 0.4, 3600.0));
    }

    /// A room 6 m × 4 m, all of it seen: walls round it, free inside.
    fn room() -> OccupancyGrid {
        let mut map = OccupancyGrid::new(0.05);
        for x in -20..100 {
            for y in -20..60 {
                let wall = x == -20 || x == 99 || y == -20 || y == 59;
                map.add((x, y), if wall { 3.0 } else { -3.0 }, 10.0);
            }
        }
        map
    }

    /// An explorer on its way from `from` to `goal` in the room.
    fn on_route(map: &OccupancyGrid, from: Pose2, goal: DVec2) -> Explorer {
        let mut explorer = Explorer::new(ExplorerConfig::default(), Strategy::Left);
        explorer.update_local(map, from.position(), &[]);
        let grid = explorer.map_grid(map);
        let plan = astar::plan(
            &grid,
            &explorer.config.planner,
            grid.cell_of(from.position()),
            Goal::Cell(grid.cell_of(goal)),
        )
        .expect("a way across the room");
        explorer.route = Some(Route::new(plan, Activity::Escaping, 0.0));
        explorer
    }

    #[test]
    fn a_route_the_robot_does_not_move_along_is_given_up_and_one_it_drives_is_not() {
        let map = room();
        let (from, goal) = (Pose2::new(0.0, 0.5, 0.0), DVec2::new(4.0, 1.0));
        let stuck = ExploreConfig::default().route_stuck_time;
        // Turning on the spot (each re-plan turning it back): on its way for the stuck time,
        // then the goal is given up.
        let mut explorer = on_route(&map, from, goal);
        let mut time = 0.0;
        while time < stuck {
            let route = explorer.route.clone().expect("still on its way");
            let pose = Pose2::new(from.x, from.y, 0.3 * (time * 2.0).sin());
            assert!(
                explorer.follow_route(time, pose, &map, &route).is_some(),
                "at {time} s"
            );
            time += 0.5;
        }
        let route = explorer.route.clone().expect("still on its way");
        assert!(
            explorer
                .follow_route(stuck + 0.5, from, &map, &route)
                .is_none()
        );
        assert!(explorer.route.is_none());
        assert!(explorer.given_up.iter().any(|g| g.distance(goal) < 0.1));
        // Driving along at 0.2 m/s, as slowly as it may: never given up on the way.
        let mut explorer = on_route(&map, from, goal);
        let mut time = 0.0;
        while time <= stuck + 2.0 {
            let route = explorer.route.clone().expect("still on its way");
            let pose = Pose2::new(from.x + 0.2 * time, from.y, 0.0);
            assert!(
                explorer.follow_route(time, pose, &map, &route).is_some(),
                "at {time} s"
            );
            time += 0.5;
        }
        assert!(explorer.given_up.is_empty());
    }

    /// A room split by a wall at x = 0.5 m whose doorway (y 0.5–1.5 m) holds cells of log-odds
    /// `doorway`; beyond it, the room is known up to x = 4 m and unseen after.
    fn split_room(doorway: f32) -> OccupancyGrid {
        let mut map = OccupancyGrid::new(0.05);
        for x in -20..100 {
            for y in -20..60 {
                let outer = x == -20 || x == 99 || y == -20 || y == 59;
                let inner = x == 10;
                let l = if inner && (10..30).contains(&y) {
                    doorway
                } else if outer || inner {
                    3.0
                } else if x >= 80 {
                    continue;
                } else {
                    -3.0
                };
                map.add((x, y), l, 10.0);
            }
        }
        map
    }

    #[test]
    fn a_robot_shut_in_by_cells_seen_occupied_only_a_few_times_plans_through_them() {
        let pose = Pose2::new(-0.5, 1.0, 0.0);
        let search = |map: &OccupancyGrid| {
            let mut explorer = Explorer::new(ExplorerConfig::default(), Strategy::Search);
            explorer.update_local(map, pose.position(), &[]);
            explorer.plan_to_goal(10.0, pose, map);
            explorer
        };
        // Someone stood in the doorway: its cells were seen occupied a scan or two.
        let explorer = search(&split_room(1.0));
        let route = explorer.route.as_ref().expect("a way through the doorway");
        assert!(route.confirmed_walls);
        assert!(route.cells.iter().any(|c| c.0 > 10), "{route:?}");
        assert!(explorer.given_up.is_empty());
        // A wall seen for seconds: boxed in. It looks round and tries again, and no goal is
        // counted against: the fault is where it stands.
        let explorer = search(&split_room(3.0));
        assert!(explorer.route.is_none());
        assert!(explorer.looking_round_until > 10.0);
        assert!(explorer.given_up.is_empty() && explorer.unreachable.is_empty());
        // The doorway open: an ordinary route.
        let explorer = search(&split_room(-3.0));
        let route = explorer.route.as_ref().expect("a way through the doorway");
        assert!(!route.confirmed_walls);
    }

    #[test]
    fn a_way_behind_the_robot_costs_the_turn_to_set_off_along_it() {
        let config = ExplorerConfig::default();
        let grid = VoronoiGrid::of_map(config.voronoi.clone(), &room());
        let ahead: Vec<Cell> = (0..60).map(|x| (x, 10)).collect();
        let (east, west) = (Pose2::new(0.025, 0.525, 0.0), Pose2::new(0.025, 0.525, PI));
        let length = path_length(&ahead, 0.05);
        assert!((way_length(&config, &grid, east, &ahead) - length).abs() < 1e-9);
        let turn = PI * config.drive.max_linear / config.drive.max_angular;
        let behind = way_length(&config, &grid, west, &ahead);
        assert!(
            (behind - length - turn).abs() < 1e-6,
            "{behind} against {length}"
        );
    }

    #[test]
    fn a_paths_length_counts_diagonal_steps_as_such() {
        let cells = [(0, 0), (1, 0), (2, 1), (2, 2)];
        let expected = (2.0 + 2f64.sqrt()) * 0.05;
        assert!((path_length(&cells, 0.05) - expected).abs() < 1e-12);
        assert_eq!(path_length(&cells[..1], 0.05), 0.0);
    }
}
