//! The safety layer: whatever the command, the robot never drives into what its laser sees.
//!
//! The footprint is a circle (the simulator's and most tracked rescue robots' bounding circle),
//! so turning in place never sweeps anything new; moving sweeps the circle along the arc the
//! command describes. The speed along it is limited to what can still stop, at the robot's
//! braking deceleration after its reaction time, a margin short of the first return in the way.
//! A way outside the laser's field of view is crawled, and without a recent scan the robot stops.

use super::{Hold, Twist};
use crate::geom::Pose2;
use crate::sense::LaserScan;
use glam::DVec2;
use serde::{Deserialize, Serialize};

/// Safety-layer settings (`[safety]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetyConfig {
    /// Radius of the circle that holds the footprint (m).
    pub footprint_radius: f64,
    /// Clearance kept between the footprint and any return once stopped (m).
    pub stop_margin: f64,
    /// Deceleration the robot can brake at (m/s²).
    pub braking: f64,
    /// Time from a command to the motors acting on it (s), travelled at full speed.
    pub reaction_time: f64,
    /// Speed allowed where the laser does not see the way (m/s).
    pub blind_speed: f64,
    /// A scan older than this cannot be driven by (s).
    pub max_scan_age: f64,
    /// Returns nearer than this are the robot itself (m).
    pub min_range: f64,
    /// Step along the swept arc (m).
    pub sweep_step: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            footprint_radius: 0.3,
            stop_margin: 0.1,
            braking: 1.0,
            reaction_time: 0.1,
            blind_speed: 0.1,
            max_scan_age: 0.3,
            min_range: 0.05,
            sweep_step: 0.02,
        }
    }
}

/// The latest laser scan in the robot frame.
#[derive(Clone, Debug, Default)]
pub struct Surroundings {
    /// Returns in the robot frame (m).
    points: Vec<DVec2>,
    /// The laser's field of view as bearings from the robot centre: (first, last) (rad).
    view: Option<(f64, f64)>,
    /// When the scan was taken (s).
    time: Option<f64>,
}

impl Surroundings {
    /// From a scan taken by a laser mounted at `mount` on the robot.
    pub fn from_scan(scan: &LaserScan, mount: Pose2, min_range: f64) -> Self {
        let points = (0..scan.ranges.len())
            .filter(|&i| scan.is_valid(i) && f64::from(scan.ranges[i]) >= min_range)
            .map(|i| {
                let r = f64::from(scan.ranges[i]);
                let a = scan.bearing(i);
                mount.transform_point(DVec2::new(r * a.cos(), r * a.sin()))
            })
            .collect();
        let last = scan.bearing(scan.ranges.len().saturating_sub(1));
        Self {
            points,
            view: Some((scan.angle_min + mount.theta, last + mount.theta)),
            time: Some(scan.time),
        }
    }

    /// Adds obstacles another sensor found (robot frame, m): the depth camera's low obstacles,
    /// which the laser passes over. They count wherever the laser looks.
    pub fn add_obstacles(&mut self, points: impl IntoIterator<Item = DVec2>) {
        self.points.extend(points);
    }

    /// Distance from the robot's centre to the nearest return (m), if any.
    pub fn nearest(&self) -> Option<f64> {
        self.points
            .iter()
            .map(|p| p.length())
            .min_by(f64::total_cmp)
    }

    /// Whether a direction (bearing in the robot frame, rad) lies inside the laser's view.
    fn sees(&self, bearing: f64) -> bool {
        let Some((first, last)) = self.view else {
            return false;
        };
        if last - first >= std::f64::consts::TAU - 1e-6 {
            return true;
        }
        let relative = (bearing - first).rem_euclid(std::f64::consts::TAU);
        relative <= last - first
    }
}

/// Distance (m) the footprint can travel along the arc of `command` (from the robot's pose, in
/// the direction the command moves) before touching a return, up to `horizon`.
pub fn free_distance(
    points: &[DVec2],
    command: Twist,
    radius: f64,
    horizon: f64,
    step: f64,
) -> f64 {
    if command.linear == 0.0 {
        return horizon;
    }
    let direction = command.linear.signum();
    // Heading change per metre of signed travel.
    let curvature = command.angular / command.linear;
    // Only returns ahead of the robot along its way can be run into; one beside or behind it
    // (already within the radius, say after a bump) must not pin it in place.
    let r2 = radius * radius;
    let mut travelled = 0.0;
    while travelled <= horizon {
        let centre = arc_point(direction * travelled, curvature);
        if points
            .iter()
            .any(|p| p.x * direction > 0.0 && p.distance_squared(centre) < r2)
        {
            return (travelled - step).max(0.0);
        }
        travelled += step;
    }
    horizon
}

/// The point reached after `s` metres of signed travel (negative: backing up) along an arc of
/// `curvature` (rad per metre of signed travel), from the origin facing +x.
fn arc_point(s: f64, curvature: f64) -> DVec2 {
    if curvature.abs() < 1e-9 {
        return DVec2::new(s, 0.0);
    }
    let angle = s * curvature;
    DVec2::new(angle.sin() / curvature, (1.0 - angle.cos()) / curvature)
}

/// Limits `command` by what the robot sees at `now`; says why when it did.
pub fn limit(
    config: &SafetyConfig,
    surroundings: &Surroundings,
    command: Twist,
    now: f64,
) -> (Twist, Option<Hold>) {
    if command.is_zero() {
        return (command, None);
    }
    match surroundings.time {
        Some(t) if now - t <= config.max_scan_age => {}
        _ => return (Twist::ZERO, Some(Hold::NoScan)),
    }
    if command.linear == 0.0 {
        // A circle turning in place sweeps nothing new.
        return (command, None);
    }
    let bearing = if command.linear > 0.0 {
        0.0
    } else {
        std::f64::consts::PI
    };
    let speed = command.linear.abs();
    let scale_to = |allowed: f64, hold: Hold| {
        let k = allowed / speed;
        (
            Twist {
                linear: command.linear * k,
                angular: command.angular * k,
            },
            Some(hold),
        )
    };
    if !surroundings.sees(bearing) {
        if speed > config.blind_speed {
            return scale_to(config.blind_speed, Hold::Blind);
        }
        return (command, None);
    }
    // Far enough to stop from the commanded speed, with some room to spare.
    let needed = speed * config.reaction_time + speed * speed / (2.0 * config.braking);
    let horizon = needed + config.stop_margin + 0.5;
    let free = free_distance(
        &surroundings.points,
        command,
        config.footprint_radius,
        horizon,
        config.sweep_step,
    );
    let room = free - config.stop_margin;
    if room >= needed {
        return (command, None);
    }
    if room <= 0.0 {
        // No travel, but the turn on the spot stays (the round footprint sweeps nothing new):
        // a driver, or the explorer, can still face a way that is free.
        let turn = Twist {
            linear: 0.0,
            angular: command.angular,
        };
        return (turn, Some(Hold::Obstacle(free)));
    }
    // The fastest speed v that stops within the room: v·t + v²/(2a) = room.
    let (a, t) = (config.braking, config.reaction_time);
    let allowed = a * (-t + (t * t + 2.0 * room / a).sqrt());
    scale_to(allowed.min(speed), Hold::Obstacle(free))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall_ahead(distance: f64, time: f64) -> Surroundings {
        // A 181-beam laser at the robot centre facing forward, a wall across at `distance`.
        let n = 181;
        let ranges = (0..n)
            .map(|i| {
                let a = (-90.0 + i as f64).to_radians();
                if a.cos() > 1e-3 {
                    ((distance / a.cos()).min(29.0)) as f32
                } else {
                    30.0
                }
            })
            .collect();
        let scan = LaserScan {
            time,
            angle_min: -std::f64::consts::FRAC_PI_2,
            angle_increment: 1f64.to_radians(),
            range_min: 0.02,
            range_max: 30.0,
            time_increment: 0.0,
            ranges,
        };
        Surroundings::from_scan(&scan, Pose2::default(), 0.05)
    }

    #[test]
    fn the_robot_slows_towards_a_wall_and_stops_short_of_it() {
        let c = SafetyConfig::default();
        let ahead = Twist {
            linear: 0.5,
            angular: 0.0,
        };
        // Far away: untouched.
        assert_eq!(limit(&c, &wall_ahead(5.0, 0.0), ahead, 0.0), (ahead, None));
        // Nearer than the robot needs to stop from 0.5 m/s (radius 0.3 + margin 0.1 + reaction
        // 0.05 + braking 0.125): slowed.
        let (v, hold) = limit(&c, &wall_ahead(0.5, 0.0), ahead, 0.0);
        assert!(v.linear > 0.0 && v.linear < 0.5, "{v:?}");
        let Some(Hold::Obstacle(free)) = hold else {
            panic!("{hold:?}")
        };
        assert!((free - 0.2).abs() <= c.sweep_step + 1e-9, "{free}");
        // The allowed speed stops within the room: v t + v²/2a ≤ free − margin.
        let stop = v.linear * c.reaction_time + v.linear.powi(2) / (2.0 * c.braking);
        assert!(stop <= free - c.stop_margin + 1e-9, "{stop}");
        // At the margin: stopped, but free to back away and to turn, even while asking to
        // go on.
        let close = wall_ahead(c.footprint_radius + c.stop_margin, 0.0);
        assert_eq!(limit(&c, &close, ahead, 0.0).0, Twist::ZERO);
        let curving = Twist {
            linear: 0.2,
            angular: 0.5,
        };
        assert_eq!(
            limit(&c, &close, curving, 0.0).0,
            Twist {
                linear: 0.0,
                angular: 0.5
            }
        );
        let turn = Twist {
            linear: 0.0,
            angular: 1.0,
        };
        assert_eq!(limit(&c, &close, turn, 0.0), (turn, None));
        // Backing up: the laser does not see behind, so the robot crawls.
        let back = Twist {
            linear: -0.4,
            angular: 0.0,
        };
        let (v, hold) = limit(&c, &close, back, 0.0);
        assert_eq!(hold, Some(Hold::Blind));
        assert!((v.linear + c.blind_speed).abs() < 1e-12, "{v:?}");
    }

    #[test]
    fn an_arc_that_clears_the_obstacle_is_not_held_and_a_stale_scan_stops_the_robot() {
        let c = SafetyConfig::default();
        // A post 0.5 m ahead, slightly left.
        let mut s = wall_ahead(50.0, 0.0);
        s.points = vec![DVec2::new(0.5, 0.05)];
        let straight = Twist {
            linear: 0.5,
            angular: 0.0,
        };
        assert!(matches!(
            limit(&c, &s, straight, 0.0).1,
            Some(Hold::Obstacle(_))
        ));
        // A hard right turn swings the body clear of it.
        let right = Twist {
            linear: 0.3,
            angular: -1.5,
        };
        assert_eq!(limit(&c, &s, right, 0.0), (right, None));
        // The same scan 0.5 s later is too old to drive by.
        assert_eq!(
            limit(&c, &s, straight, 0.5),
            (Twist::ZERO, Some(Hold::NoScan))
        );
        assert_eq!(
            limit(&c, &Surroundings::default(), straight, 0.0).1,
            Some(Hold::NoScan)
        );
    }
}
