//! A ROS 2 bag's scans and odometry as the laser log our SLAM reads: REP-103 frames already,
//! so only units of time, the laser's mount (from `/tf_static`) and the sweep's direction need
//! care. A laser mounted upside down sweeps clockwise as the robot sees it: its beams are put
//! back in counter-clockwise order.

use super::bag::Ros2Bag;
use super::msgs::{self, TransformStamped};
use crate::geom::{Pose2, Pose3};
use crate::sense::carmen::{CarmenRecord, LaserKind, LaserRecord};
use crate::sense::{LaserScan, Odometry};
use glam::{DQuat, DVec3};
use std::collections::VecDeque;

/// Frames tried, in order, as the robot's body when no odometry names it.
const BODY_FRAMES: [&str; 3] = ["base_link", "base_footprint", "base"];
/// Longest chain of transforms followed from the body to the laser.
const MAX_HOPS: usize = 8;

/// A bag turned into laser-log records.
#[derive(Clone, Debug)]
pub struct LaserLog {
    /// Scans and odometry, in time order.
    pub records: Vec<CarmenRecord>,
    /// The laser's pose on the robot used for every scan.
    pub mount: Pose2,
    /// Where the mount came from, for the user.
    pub mount_source: String,
    /// Whether the laser looks down (mounted upside down) and its sweep was reversed.
    pub upside_down: bool,
    /// Which clock the times come from ("header stamps" or "log times").
    pub clock: &'static str,
    /// Scans left out because their geometry is unusable (no angle step, no range window).
    pub unusable: usize,
}

impl LaserLog {
    /// The laser records, in time order.
    pub fn lasers(&self) -> impl Iterator<Item = &LaserRecord> {
        self.records.iter().filter_map(|r| match r {
            CarmenRecord::Laser(l) => Some(l.as_ref()),
            _ => None,
        })
    }
}

fn pose3(t: &TransformStamped) -> Pose3 {
    let [x, y, z, w] = t.rotation;
    let q = DQuat::from_xyzw(x, y, z, w);
    // A zero quaternion (an unset field) is taken as no rotation.
    let rotation = if q.length() > 1e-9 {
        q.normalize()
    } else {
        DQuat::IDENTITY
    };
    Pose3 {
        translation: DVec3::from_array(t.translation),
        rotation,
    }
}

/// The pose of frame `to` in frame `from` through the static transforms (either way along
/// each), or None when no chain of at most [`MAX_HOPS`] joins them.
fn chain(transforms: &[TransformStamped], from: &str, to: &str) -> Option<Pose3> {
    // Bags converted from ROS 1 may name frames "/base_link".
    let name = |f: &str| f.trim_start_matches('/').to_string();
    let (from, to) = (name(from), name(to));
    let (from, to) = (from.as_str(), to.as_str());
    let mut queue = VecDeque::from([(
        from.to_string(),
        Pose3::from_xyz_rpy(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        0,
    )]);
    let mut seen = vec![from.to_string()];
    while let Some((frame, pose, hops)) = queue.pop_front() {
        if frame == to {
            return Some(pose);
        }
        if hops == MAX_HOPS {
            continue;
        }
        for t in transforms {
            let (parent, child) = (name(&t.header.frame_id), name(&t.child_frame_id));
            let (next, step) = if parent == frame {
                (child, pose3(t))
            } else if child == frame {
                (parent, pose3(t).inverse())
            } else {
                continue;
            };
            if !seen.contains(&next) {
                seen.push(next.clone());
                queue.push_back((next, pose.compose(&step), hops + 1));
            }
        }
    }
    None
}

/// The laser's mount: `given` if any, else from `/tf_static` between the robot's body frame
/// and the scans' frame; and whether it looks down.
fn mount(bag: &Ros2Bag, given: Option<Pose2>) -> (Pose2, String, bool) {
    if let Some(m) = given {
        return (m, "given on the command line".into(), false);
    }
    let Some(first) = bag.scans.first() else {
        return (Pose2::default(), "no scans".into(), false);
    };
    let laser = first.message.header.frame_id.as_str();
    let odometry_body = bag
        .odometry
        .first()
        .map(|o| o.message.child_frame_id.as_str())
        .filter(|f| !f.is_empty());
    for body in odometry_body.into_iter().chain(BODY_FRAMES) {
        if body.trim_start_matches('/') == laser.trim_start_matches('/') {
            return (
                Pose2::default(),
                format!("the scans are in the body frame {body}"),
                false,
            );
        }
        if let Some(p) = chain(&bag.static_transforms, body, laser) {
            let down = p.transform_vector(DVec3::Z).z < 0.0;
            // The heading of the laser's x axis, which Euler angles would fold into roll
            // for a laser turned over.
            let forward = p.transform_vector(DVec3::X);
            let heading = forward.y.atan2(forward.x);
            return (
                Pose2 {
                    x: p.translation.x,
                    y: p.translation.y,
                    theta: heading,
                },
                format!("{TF}: {laser} in {body}", TF = super::bag::TF_STATIC),
                down,
            );
        }
    }
    (
        Pose2::default(),
        format!(
            "none: no {} joins {laser} to the robot's body; the laser is taken at its centre (give --laser-mount)",
            super::bag::TF_STATIC
        ),
        false,
    )
}

/// Which clock a stream's times come from: its stamps, or when they were logged where any
/// stamp is zero or less (a driver that never set it, or sim time before the first `/clock`).
/// One clock for the whole stream, so its messages never change order between the two.
fn use_stamps<'a>(headers: impl Iterator<Item = &'a msgs::Header>) -> bool {
    headers.into_iter().all(|h| h.stamp.seconds() > 0.0)
}

/// A message's time on its stream's clock.
fn stamp(header: &msgs::Header, log_time: f64, stamps: bool) -> f64 {
    if stamps {
        header.stamp.seconds()
    } else {
        log_time
    }
}

/// Whether a scan's geometry can be used: a finite, non-zero step and a range window.
pub fn usable(m: &msgs::LaserScan) -> bool {
    m.angle_increment.is_finite()
        && m.angle_increment != 0.0
        && m.angle_min.is_finite()
        && m.range_min.is_finite()
        && m.range_max.is_finite()
        && m.range_max > m.range_min.max(0.0)
        && !m.ranges.is_empty()
}

/// One ROS scan as ours, taken at `time`: bearings counter-clockwise from the laser's x, beams
/// in that order.
pub fn scan(m: &msgs::LaserScan, time: f64, upside_down: bool) -> LaserScan {
    let n = m.ranges.len();
    let (mut start, mut step) = (f64::from(m.angle_min), f64::from(m.angle_increment));
    if upside_down {
        // Seen from above, the sweep runs the other way.
        start = -start;
        step = -step;
    }
    let mut ranges = m.ranges.clone();
    // A driver's beam timing is believed only where a sweep could take it: under a second a
    // turn, and zero where it is not given.
    let mut time_increment = f64::from(m.time_increment);
    if !time_increment.is_finite() || time_increment.abs() * n as f64 > 1.0 {
        time_increment = 0.0;
    }
    if step < 0.0 {
        start += step * n.saturating_sub(1) as f64;
        step = -step;
        ranges.reverse();
        // Beams now run from the last measured to the first.
        time_increment = -time_increment;
    }
    LaserScan {
        time,
        angle_min: start,
        angle_increment: step,
        range_min: f64::from(m.range_min),
        // Ours: a reading at or beyond range_max is "no return"; ROS keeps range_max itself
        // valid, so the limit moves a hair out.
        range_max: f64::from(m.range_max) * (1.0 + 1e-6),
        time_increment,
        ranges,
    }
}

/// One ROS odometry message as ours, taken at `time`: the pose in the plane (yaw from its
/// quaternion; an unset, zero one is no turn), forward speed and turn rate.
pub fn odometry(o: &msgs::Odometry, time: f64) -> Odometry {
    let [x, y, z, w] = o.pose.pose.orientation;
    let q = DQuat::from_xyzw(x, y, z, w);
    let yaw = if q.length() > 1e-9 {
        let (_, _, yaw) = Pose3 {
            translation: DVec3::ZERO,
            rotation: q.normalize(),
        }
        .roll_pitch_yaw();
        yaw
    } else {
        0.0
    };
    Odometry {
        time,
        pose: Pose2 {
            x: o.pose.pose.position[0],
            y: o.pose.pose.position[1],
            theta: yaw,
        },
        linear_velocity: o.twist.twist.linear[0],
        angular_velocity: o.twist.twist.angular[2],
    }
}

/// The bag as laser-log records; `given_mount` overrides `/tf_static`.
pub fn laser_log(bag: &Ros2Bag, given_mount: Option<Pose2>) -> LaserLog {
    let (mount, mount_source, upside_down) = mount(bag, given_mount);
    let mut timed: Vec<(f64, CarmenRecord)> = Vec::new();
    let scan_stamps = use_stamps(bag.scans.iter().map(|m| &m.message.header));
    let odometry_stamps = use_stamps(bag.odometry.iter().map(|m| &m.message.header));
    // Both streams on one clock: stamps only if both have them.
    let stamps = scan_stamps && (bag.odometry.is_empty() || odometry_stamps);
    let mut unusable = 0;
    for m in &bag.scans {
        if !usable(&m.message) {
            unusable += 1;
            continue;
        }
        let time = stamp(&m.message.header, m.log_time, stamps);
        timed.push((
            time,
            CarmenRecord::Laser(Box::new(LaserRecord {
                kind: LaserKind::Front,
                scan: scan(&m.message, time, upside_down),
                stamp: format!("{time:.6}"),
                laser_pose: Pose2::default(),
                // The odometry comes in its own records.
                odometry: Pose2::default(),
                mount,
            })),
        ));
    }
    for m in &bag.odometry {
        let time = stamp(&m.message.header, m.log_time, stamps);
        timed.push((time, CarmenRecord::Odometry(odometry(&m.message, time))));
    }
    // Stable: a scan and odometry of one time keep the file's order.
    timed.sort_by(|a, b| a.0.total_cmp(&b.0));
    LaserLog {
        records: timed.into_iter().map(|(_, r)| r).collect(),
        mount,
        mount_source,
        upside_down,
        clock: if stamps { "header stamps" } else { "log times" },
        unusable,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sense::ros2::bag::BagMessage;
    use crate::sense::ros2::msgs::{Header, LaserScan as RosScan, Time};

    fn scan(sec: i32, frame: &str) -> RosScan {
        RosScan {
            header: Header {
                stamp: Time { sec, nanosec: 0 },
                frame_id: frame.into(),
            },
            angle_min: -1.0,
            angle_max: 1.0,
            angle_increment: 1.0,
            time_increment: 0.0,
            scan_time: 0.1,
            range_min: 0.1,
            range_max: 10.0,
            ranges: vec![1.0, 2.0, 3.0],
            intensities: vec![],
        }
    }

    fn times(log: &LaserLog) -> Vec<f64> {
        log.records
            .iter()
            .filter_map(|r| match r {
                CarmenRecord::Laser(l) => Some(l.scan.time),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn one_clock_per_bag_and_unusable_scans_left_out() {
        // Sim time before the first /clock: the first stamps are zero.
        let mut bag = Ros2Bag::default();
        for (i, sec) in [0, 0, 5, 6].into_iter().enumerate() {
            bag.scans.push(BagMessage {
                log_time: 1.7e9 + i as f64,
                message: scan(sec, "laser"),
            });
        }
        let log = laser_log(&bag, None);
        assert_eq!(log.clock, "log times");
        assert_eq!(
            times(&log),
            vec![1.7e9, 1.7e9 + 1.0, 1.7e9 + 2.0, 1.7e9 + 3.0]
        );
        // Every stamp set: stamps, and a scan without an angle step is left out.
        for (i, m) in bag.scans.iter_mut().enumerate() {
            m.message.header.stamp.sec = 10 + i as i32;
        }
        bag.scans[1].message.angle_increment = 0.0;
        let log = laser_log(&bag, None);
        assert_eq!(log.clock, "header stamps");
        assert_eq!(log.unusable, 1);
        assert_eq!(times(&log), vec![10.0, 12.0, 13.0]);
    }

    #[test]
    fn frames_named_the_ros_1_way_still_join() {
        let mut bag = Ros2Bag::default();
        bag.scans.push(BagMessage {
            log_time: 1.0,
            message: scan(1, "/laser"),
        });
        bag.static_transforms.push(TransformStamped {
            header: Header {
                stamp: Time::default(),
                frame_id: "base_link".into(),
            },
            child_frame_id: "laser".into(),
            translation: [0.2, -0.1, 0.3],
            rotation: DQuat::from_rotation_z(0.5).to_array(),
        });
        let log = laser_log(&bag, None);
        assert!((log.mount.x - 0.2).abs() < 1e-12 && (log.mount.y + 0.1).abs() < 1e-12);
        assert!((log.mount.theta - 0.5).abs() < 1e-12, "{:?}", log.mount);
        assert!(!log.upside_down);
    }
}
