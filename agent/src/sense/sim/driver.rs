//! What drives the simulated robot until teleop and autonomy do: a waypoint follower on ground
//! truth, or a script of velocity segments.

use super::world::{DriveSegment, Route};
use crate::geom::{Pose2, normalize_angle};
use crate::sense::Twist;

/// Distance at which a waypoint counts as reached (m).
const REACHED: f64 = 0.2;
/// Heading error beyond which the follower turns in place (rad).
const TURN_IN_PLACE: f64 = 0.5;

/// The source of velocity commands.
#[derive(Clone, Debug)]
pub enum Driver {
    /// Stand still.
    Idle,
    /// Follow a route on the true pose.
    Route(RouteFollower),
    /// Play a script of velocity segments.
    Script(Vec<DriveSegment>),
    /// Commands set from outside (teleop, autonomy).
    External(Twist),
}

impl Driver {
    /// The command at `time` for the robot at true pose `pose`.
    pub fn command(&mut self, time: f64, pose: Pose2) -> Twist {
        match self {
            Driver::Idle => Twist::default(),
            Driver::Route(follower) => follower.command(pose),
            Driver::Script(segments) => {
                let mut start = 0.0;
                for segment in segments.iter() {
                    if time < start + segment.duration {
                        return segment.twist;
                    }
                    start += segment.duration;
                }
                Twist::default()
            }
            Driver::External(twist) => *twist,
        }
    }
}

/// Drives through waypoints: turn towards the next one, then go, slowing as it nears.
#[derive(Clone, Debug)]
pub struct RouteFollower {
    route: Route,
    next: usize,
    finished: bool,
    laps: u32,
}

impl RouteFollower {
    /// A follower at the first waypoint of `route`.
    pub fn new(route: Route) -> Self {
        Self {
            route,
            next: 0,
            finished: false,
            laps: 0,
        }
    }

    /// Completed laps of the route.
    pub fn laps(&self) -> u32 {
        self.laps
    }

    /// The command for the robot at `pose`.
    pub fn command(&mut self, pose: Pose2) -> Twist {
        if self.finished {
            return Twist::default();
        }
        let mut delta = self.route.waypoints[self.next] - pose.position();
        if delta.length() < REACHED {
            self.next += 1;
            if self.next == self.route.waypoints.len() {
                self.laps += 1;
                if !self.route.repeat {
                    self.finished = true;
                    return Twist::default();
                }
                self.next = 0;
            }
            delta = self.route.waypoints[self.next] - pose.position();
        }
        let error = normalize_angle(delta.y.atan2(delta.x) - pose.theta);
        let angular = (2.0 * error).clamp(-1.2, 1.2);
        if error.abs() > TURN_IN_PLACE {
            return Twist {
                linear: 0.0,
                angular,
            };
        }
        let linear =
            self.route.speed.min(0.8 * delta.length() + 0.08) * (1.0 - error.abs() / TURN_IN_PLACE);
        Twist { linear, angular }
    }
}
