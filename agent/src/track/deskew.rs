//! Deskewing: a spinning lidar measures its beams one after another over a turn (0.1–0.2 s for
//! the 360° lidars of low-cost robots), so a robot that moves meanwhile bends the scan: turning
//! at 1 rad/s, a 5 Hz lidar's last beam is 11° off its first, and a wall seen at both ends of the
//! turn is seen twice. Each beam is put where the laser was at the scan's time (its first beam)
//! by the robot's motion since, taken as steady over the scan, and the scan is given again as if
//! taken at once.

use crate::geom::Pose2;
use crate::sense::LaserScan;
use glam::DVec2;
use std::f64::consts::TAU;

/// The robot's motion over a span: its pose change `increment` (in the frame of its pose at the
/// span's start) over `seconds`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Motion {
    /// Pose change (m, m, rad).
    pub increment: Pose2,
    /// Length of the span (s).
    pub seconds: f64,
}

/// Spans outside this (s) give no velocity to go by: too short to divide by, or so long (a gap
/// in the data) that the motion over them says nothing about the next fraction of a second.
const SPAN: (f64, f64) = (1e-3, 1.0);

/// Motion over the sweep below this (m, rad) bends no beam enough to matter.
const NEGLIGIBLE: (f64, f64) = (1e-4, 1e-4);

/// A steady velocity: forward and left speed (m/s) and turn rate (rad/s), body frame.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Velocity {
    linear: DVec2,
    angular: f64,
}

/// The rotation part's "V" matrix of the plane's exponential, applied to `t`.
fn v_times(turn: f64, t: DVec2) -> DVec2 {
    if turn.abs() < 1e-9 {
        return t;
    }
    let (a, b) = (turn.sin() / turn, (1.0 - turn.cos()) / turn);
    DVec2::new(a * t.x - b * t.y, b * t.x + a * t.y)
}

impl Velocity {
    /// The steady velocity that moves by `motion.increment` in `motion.seconds`.
    fn of(motion: Motion) -> Option<Self> {
        if !(motion.seconds >= SPAN.0 && motion.seconds <= SPAN.1) {
            return None;
        }
        let turn = motion.increment.theta;
        let d = motion.increment.position();
        // Invert V: V = [[a, -b], [b, a]].
        let t = if turn.abs() < 1e-9 {
            d
        } else {
            let (a, b) = (turn.sin() / turn, (1.0 - turn.cos()) / turn);
            DVec2::new(a * d.x + b * d.y, -b * d.x + a * d.y) / (a * a + b * b)
        };
        Some(Self {
            linear: t / motion.seconds,
            angular: turn / motion.seconds,
        })
    }

    /// The pose change over `seconds` at this velocity.
    fn over(&self, seconds: f64) -> Pose2 {
        let turn = self.angular * seconds;
        let p = v_times(turn, self.linear * seconds);
        Pose2::new(p.x, p.y, turn)
    }
}

/// Where each beam of `scan` (taken by a laser mounted at `mount` on a robot moving as `motion`
/// says) hit, in the laser's frame at the scan's time: a function of the beam's index and its
/// point where the beam was measured. None where there is nothing to mend (beams taken at once,
/// or no motion to speak of).
pub fn beam_mover(
    scan: &LaserScan,
    mount: Pose2,
    motion: Motion,
) -> Option<impl Fn(usize, DVec2) -> DVec2 + '_> {
    let sweep = scan.sweep_duration();
    if sweep <= 0.0 {
        return None;
    }
    let velocity = Velocity::of(motion)?;
    if velocity.linear.length() * sweep < NEGLIGIBLE.0
        && velocity.angular.abs() * sweep < NEGLIGIBLE.1
    {
        return None;
    }
    let unmount = mount.inverse();
    Some(move |i: usize, p: DVec2| {
        // The laser at the beam's time, seen from the laser at the scan's.
        let laser = unmount
            .compose(&velocity.over(scan.beam_time(i)))
            .compose(&mount);
        laser.transform_point(p)
    })
}

/// `scan` with each beam put where the laser was at the scan's time (see [`beam_mover`]); None
/// where there is nothing to mend. Beams keep their bearings' bins: a return moved to another
/// bin takes it (the nearer where two fall in one), a bin left without one reads NaN, and a beam
/// that had no return keeps its reading.
pub fn deskew(scan: &LaserScan, mount: Pose2, motion: Motion) -> Option<LaserScan> {
    let n = scan.ranges.len();
    // A NaN increment is no geometry either.
    if n < 2 || scan.angle_increment.is_nan() || scan.angle_increment <= 0.0 {
        return None;
    }
    let mover = beam_mover(scan, mount, motion)?;
    let full_turn = n as f64 * scan.angle_increment >= TAU - 0.5 * scan.angle_increment;
    let mut ranges: Vec<f32> = (0..n)
        .map(|i| {
            if scan.is_valid(i) {
                f32::NAN
            } else {
                scan.ranges[i]
            }
        })
        .collect();
    let mut filled = vec![false; n];
    for i in (0..n).filter(|&i| scan.is_valid(i)) {
        let r = f64::from(scan.ranges[i]);
        let a = scan.bearing(i);
        let q = mover(i, DVec2::new(r * a.cos(), r * a.sin()));
        let bin = ((q.y.atan2(q.x) - scan.angle_min) / scan.angle_increment).round();
        let bin = if full_turn {
            bin.rem_euclid(n as f64) as usize % n
        } else if bin >= 0.0 && bin < n as f64 {
            bin as usize
        } else {
            continue;
        };
        let range = q.length() as f32;
        if !filled[bin] || range < ranges[bin] {
            ranges[bin] = range;
            filled[bin] = true;
        }
    }
    Some(LaserScan {
        time_increment: 0.0,
        ranges,
        ..scan.clone()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 360° scan of a square room 4 m across, centred on the robot at the start, taken by a
    /// lidar turning at `rate` Hz on a robot moving at (`v`, `w`), beam by beam.
    fn skewed_room(beams: usize, rate: f64, v: f64, w: f64, mount: Pose2) -> LaserScan {
        let increment = TAU / beams as f64;
        let time_increment = 1.0 / rate / beams as f64;
        let velocity = Velocity {
            linear: DVec2::new(v, 0.0),
            angular: w,
        };
        let ranges = (0..beams)
            .map(|i| {
                let t = i as f64 * time_increment;
                let laser = velocity.over(t).compose(&mount);
                let a = -std::f64::consts::PI + i as f64 * increment;
                let dir = DVec2::new((laser.theta + a).cos(), (laser.theta + a).sin());
                let o = laser.position();
                // Nearest of the four walls at ±2 m.
                let hits = [
                    (2.0 - o.x) / dir.x,
                    (-2.0 - o.x) / dir.x,
                    (2.0 - o.y) / dir.y,
                    (-2.0 - o.y) / dir.y,
                ];
                hits.into_iter()
                    .filter(|d| d.is_finite() && *d > 0.0)
                    .fold(f64::INFINITY, f64::min) as f32
            })
            .collect();
        LaserScan {
            time: 0.0,
            angle_min: -std::f64::consts::PI,
            angle_increment: increment,
            range_min: 0.0,
            range_max: 100.0,
            time_increment,
            ranges,
        }
    }

    /// Distance of each valid return (robot frame, at the scan's time) from the room's walls.
    fn wall_errors(scan: &LaserScan, mount: Pose2) -> Vec<f64> {
        (0..scan.ranges.len())
            .filter(|&i| scan.is_valid(i))
            .map(|i| {
                let r = f64::from(scan.ranges[i]);
                let a = scan.bearing(i);
                let p = mount.transform_point(DVec2::new(r * a.cos(), r * a.sin()));
                (p.x.abs() - 2.0).abs().min((p.y.abs() - 2.0).abs())
            })
            .collect()
    }

    #[test]
    fn a_turning_robots_scan_is_put_back_where_the_laser_was_at_its_start() {
        // A 5 Hz lidar of 460 beams, 0.1 m ahead of the centre, on a robot turning at 1 rad/s
        // while driving at 0.2 m/s: 11° and 4 cm of motion over the turn.
        let mount = Pose2::new(0.1, 0.0, 0.0);
        let scan = skewed_room(460, 5.0, 0.2, 1.0, mount);
        let worst = |e: Vec<f64>| e.into_iter().fold(0.0, f64::max);
        let skewed = worst(wall_errors(&scan, mount));
        assert!(skewed > 0.3, "the raw scan is bent: {skewed} m");
        let motion = Motion {
            increment: Velocity {
                linear: DVec2::new(0.2, 0.0),
                angular: 1.0,
            }
            .over(0.2),
            seconds: 0.2,
        };
        let mended = deskew(&scan, mount, motion).expect("a moving robot's timed scan");
        assert_eq!(mended.time_increment, 0.0);
        assert_eq!(mended.ranges.len(), 460);
        let errors = wall_errors(&mended, mount);
        assert!(errors.len() > 440, "{} returns kept of 460", errors.len());
        assert!(
            worst(errors) < 0.02,
            "mended: {} m",
            worst(wall_errors(&mended, mount))
        );
    }

    #[test]
    fn nothing_to_mend_gives_nothing_and_no_returns_are_kept() {
        let mount = Pose2::default();
        let mut scan = skewed_room(360, 10.0, 0.0, 0.0, mount);
        let still = Motion {
            increment: Pose2::default(),
            seconds: 0.1,
        };
        assert_eq!(deskew(&scan, mount, still), None, "standing still");
        let turning = Motion {
            increment: Pose2::new(0.0, 0.0, 0.1),
            seconds: 0.1,
        };
        let gap = Motion {
            seconds: 3.0,
            ..turning
        };
        assert_eq!(deskew(&scan, mount, gap), None, "a gap is no velocity");
        scan.ranges[7] = f32::NAN;
        scan.ranges[8] = 0.0;
        let mended = deskew(&scan, mount, turning).expect("turning");
        assert!(mended.ranges[8] == 0.0, "a no-return reads as it did");
        scan.time_increment = 0.0;
        assert_eq!(deskew(&scan, mount, turning), None, "beams taken at once");
    }

    #[test]
    fn a_steady_velocity_gives_back_its_motion() {
        let motion = Motion {
            increment: Pose2::new(0.3, 0.1, 0.8),
            seconds: 0.5,
        };
        let v = Velocity::of(motion).unwrap();
        let back = v.over(0.5);
        assert!(back.position().distance(motion.increment.position()) < 1e-12);
        assert!((back.theta - 0.8).abs() < 1e-12);
    }
}
