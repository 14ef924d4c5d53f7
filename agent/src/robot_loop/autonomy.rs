//! The autonomy stage of the robot loop: the explorer, stepped at a fixed rate on the SLAM map and
//! pose while the arbiter's mode is autonomy, its velocity handed to the arbiter (the safety layer
//! still limits it). The operator switches strategy or side, pauses (stopped) and takes over
//! (teleop) with the mode command; the explorer keeps what it learnt (path, loops, searched
//! area) across a pause.

use crate::explore::explorer::{
    Activity, Decision, Explorer, ExplorerConfig, ExplorerStats, Strategy,
};
use crate::geom::Pose2;
use crate::sense::{LaserScan, Twist};
use crate::slam::grid::OccupancyGrid;
use glam::DVec2;
use proto::messages::{AgentMessage, AutonomyState, LocalGrid, Mode, PlanUpdate};

/// How often its state goes to the stations (s).
const STATE_PERIOD: f64 = 0.5;

/// The explorer as the runtime holds it.
pub struct AutonomyStage {
    config: ExplorerConfig,
    /// Explorer steps per second.
    rate: f64,
    explorer: Option<Explorer>,
    next_step: f64,
    asked: Option<Twist>,
    last: Option<Decision>,
    next_state: f64,
}

/// The explorer's strategy for a protocol one.
fn strategy(s: proto::messages::Strategy) -> Strategy {
    match s {
        proto::messages::Strategy::Frontier => Strategy::Frontier,
        proto::messages::Strategy::WallFollowLeft => Strategy::Left,
        proto::messages::Strategy::WallFollowRight => Strategy::Right,
        proto::messages::Strategy::Search => Strategy::Search,
    }
}

/// The returns of a scan taken from the laser's pose `laser`, in the map frame.
pub fn scan_points(scan: &LaserScan, laser: Pose2) -> Vec<DVec2> {
    (0..scan.ranges.len())
        .filter(|&i| scan.is_valid(i))
        .map(|i| {
            let r = f64::from(scan.ranges[i]);
            laser.transform_point(DVec2::from_angle(scan.bearing(i)) * r)
        })
        .collect()
}

impl AutonomyStage {
    /// The stage, idle until the mode is autonomy; it steps the explorer `rate` times a second.
    pub fn new(config: ExplorerConfig, rate: f64) -> Self {
        Self {
            config,
            rate: rate.max(0.1),
            explorer: None,
            next_step: 0.0,
            asked: None,
            last: None,
            next_state: 0.0,
        }
    }

    /// What the explorer did so far (nothing before autonomy first ran).
    pub fn stats(&self) -> ExplorerStats {
        self.explorer
            .as_ref()
            .map(|e| e.stats().clone())
            .unwrap_or_default()
    }

    /// The latest decision, if the explorer has stepped.
    pub fn last_decision(&self) -> Option<&Decision> {
        self.last.as_ref()
    }

    /// What autonomy asks the arbiter now (`None` when it is not running or has nothing).
    pub fn asked(&self) -> Option<Twist> {
        self.asked
    }

    /// What the safety layer let through of what autonomy asked (the explorer judges from it
    /// whether something holds the robot).
    pub fn commanded(&mut self, twist: Twist) {
        if self.asked.is_some()
            && let Some(explorer) = &mut self.explorer
        {
            explorer.commanded(twist);
        }
    }

    /// Steps the explorer if the mode is autonomy and a step is due; the decision, if it
    /// stepped. `obstacles` are the scan's and the cameras' points round the robot;
    /// `plan_obstacles` gives, when it steps, what the laser misses over the whole map.
    pub fn step(
        &mut self,
        now: f64,
        mode: Mode,
        pose: Pose2,
        map: Option<&OccupancyGrid>,
        obstacles: &[DVec2],
        plan_obstacles: impl FnOnce(&OccupancyGrid) -> Vec<DVec2>,
    ) -> Option<&Decision> {
        let Mode::Autonomy(wanted) = mode else {
            self.asked = None;
            return None;
        };
        if now < self.next_step {
            return None;
        }
        self.next_step = now + 1.0 / self.rate;
        let map = map?;
        let wanted = strategy(wanted);
        let explorer = self
            .explorer
            .get_or_insert_with(|| Explorer::new(self.config.clone(), wanted));
        if explorer.strategy() != wanted {
            explorer.set_strategy(wanted);
        }
        explorer.set_low_obstacles(plan_obstacles(map));
        let decision = explorer.step(now, pose, map, obstacles);
        self.asked = Some(decision.twist);
        self.last = Some(decision);
        self.last.as_ref()
    }

    /// The state for the stations, when due: what it is doing, its path and the local skeleton.
    pub fn state_due(&mut self, now: f64, mode: Mode) -> Vec<AgentMessage> {
        if now < self.next_state || !matches!(mode, Mode::Autonomy(_)) {
            return Vec::new();
        }
        self.next_state = now + STATE_PERIOD;
        let (Some(explorer), Some(last)) = (&self.explorer, &self.last) else {
            return Vec::new();
        };
        let activity = match last.activity {
            Activity::FollowingWall => {
                format!("following the {:?} wall", explorer.strategy()).to_lowercase()
            }
            Activity::Escaping => "escaping a loop".into(),
            Activity::ToFrontier => "heading for unexplored ground".into(),
            Activity::Searching => match explorer.goal() {
                Some(g) => format!(
                    "searching: to ({:.1}, {:.1}), {:.0} m² unsearched within {:.0} m of it, \
                     {:.1} m away",
                    g.position.x,
                    g.position.y,
                    g.area,
                    explorer.search_range(),
                    g.distance
                ),
                None => "searching: choosing the next place".into(),
            },
            Activity::Finished => "finished: nothing left to explore".into(),
        };
        let goal = last.path.last().map(|p| proto::geometry::Pose2 {
            x: p.x,
            y: p.y,
            theta: 0.0,
        });
        let mut out = vec![AgentMessage::Autonomy(AutonomyState {
            stamp: now,
            mode,
            activity,
            goal,
            waypoint: last.waypoint.map(|w| [w.x, w.y]),
            searched_area: explorer.searched_area(),
            loop_escapes: explorer.stats().loop_escapes,
        })];
        out.push(AgentMessage::Plan(PlanUpdate {
            stamp: now,
            goal,
            // Every fifth cell of the path: 25 cm apart is plenty for a drawing.
            waypoints: last.path.iter().step_by(5).map(|p| [p.x, p.y]).collect(),
        }));
        if let Some(grid) = explorer.local_grid() {
            out.push(AgentMessage::LocalGrid(LocalGrid {
                stamp: now,
                resolution: grid.resolution(),
                skeleton: grid.skeleton_cells().map(|c| [c.0, c.1]).collect(),
            }));
        }
        out
    }
}
