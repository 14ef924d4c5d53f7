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
            let (next, step) = if t.header.frame_id == frame {
                (&t.child_frame_id, pose3(t))
            } else if t.child_frame_id == frame {
                (&t.header.frame_id, pose3(t).inverse())
            } else {
                continue;
            };
            if !seen.contains(next) {
                seen.push(next.clone());
                queue.push_back((next.clone(), pose.compose(&step), hops + 1));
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
        if body == laser {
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

/// A scan's time: its stamp, or when it was logged where a driver left the stamp at zero.
fn stamp(header: &msgs::Header, log_time: f64) -> f64 {
    let t = header.stamp.seconds();
    if t > 0.0 { t } else { log_time }
}

/// One ROS scan as ours: bearings counter-clockwise from the laser's x, beams in that order.
fn scan(m: &msgs::LaserScan, time: f64, upside_down: bool) -> LaserScan {
    let n = m.ranges.len();
    let (mut start, mut step) = (f64::from(m.angle_min), f64::from(m.angle_increment));
    if upside_down {
        // Seen from above, the sweep runs the other way.
        start = -start;
        step = -step;
    }
    let mut ranges = m.ranges.clone();
    if step < 0.0 {
        start += step * n.saturating_sub(1) as f64;
        step = -step;
        ranges.reverse();
    }
    LaserScan {
        time,
        angle_min: start,
        angle_increment: step,
        range_min: f64::from(m.range_min),
        // Ours: a reading at or beyond range_max is "no return"; ROS keeps range_max itself
        // valid, so the limit moves a hair out.
        range_max: f64::from(m.range_max) * (1.0 + 1e-6),
        ranges,
    }
}

/// The bag as laser-log records; `given_mount` overrides `/tf_static`.
pub fn laser_log(bag: &Ros2Bag, given_mount: Option<Pose2>) -> LaserLog {
    let (mount, mount_source, upside_down) = mount(bag, given_mount);
    let mut timed: Vec<(f64, CarmenRecord)> = Vec::new();
    for m in &bag.scans {
        let time = stamp(&m.message.header, m.log_time);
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
        let o = &m.message;
        let time = stamp(&o.header, m.log_time);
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
        timed.push((
            time,
            CarmenRecord::Odometry(Odometry {
                time,
                pose: Pose2 {
                    x: o.pose.pose.position[0],
                    y: o.pose.pose.position[1],
                    theta: yaw,
                },
                linear_velocity: o.twist.twist.linear[0],
                angular_velocity: o.twist.twist.angular[2],
            }),
        ));
    }
    // Stable: a scan and odometry of one time keep the file's order.
    timed.sort_by(|a, b| a.0.total_cmp(&b.0));
    LaserLog {
        records: timed.into_iter().map(|(_, r)| r).collect(),
        mount,
        mount_source,
        upside_down,
    }
}
