//! Our readings and commands as ROS 2 messages, and back (REP-103 frames: x forward, y left,
//! z up; REP-105 names: `odom`, `base_link`).

use crate::sense::ros2::msgs;
use crate::sense::{LaserScan, Odometry, Twist};

/// A stamp `seconds` after the Unix epoch.
pub fn stamp(seconds: f64) -> msgs::Time {
    let nanos = (seconds * 1e9).round() as i64;
    msgs::Time {
        sec: nanos.div_euclid(1_000_000_000) as i32,
        nanosec: nanos.rem_euclid(1_000_000_000) as u32,
    }
}

/// A scan as `sensor_msgs/LaserScan` in frame `frame`, stamped `at`. Our "no return" (at or
/// beyond the range) is written as +inf, as REP 117 asks.
pub fn laser_scan(
    scan: &LaserScan,
    frame: &str,
    at: msgs::Time,
    scan_time: f64,
) -> msgs::LaserScan {
    let n = scan.ranges.len();
    let ranges = scan
        .ranges
        .iter()
        .map(|&r| {
            if f64::from(r) >= scan.range_max {
                f32::INFINITY
            } else {
                r
            }
        })
        .collect();
    msgs::LaserScan {
        header: msgs::Header {
            stamp: at,
            frame_id: frame.into(),
        },
        angle_min: scan.angle_min as f32,
        angle_max: (scan.angle_min + scan.angle_increment * n.saturating_sub(1) as f64) as f32,
        angle_increment: scan.angle_increment as f32,
        // Between beams: the mirror's turn over one step, not the scan time over the beams (a
        // 270° laser turns a full circle per scan).
        time_increment: (scan_time * scan.angle_increment / std::f64::consts::TAU) as f32,
        scan_time: scan_time as f32,
        range_min: scan.range_min as f32,
        range_max: scan.range_max as f32,
        ranges,
        intensities: Vec::new(),
    }
}

/// Wheel odometry as `nav_msgs/Odometry`: the pose in `odom`, the twist in `base_link`.
pub fn odometry(odometry: &Odometry, at: msgs::Time) -> msgs::Odometry {
    let (s, c) = (0.5 * odometry.pose.theta).sin_cos();
    let mut pose_covariance = [0.0; 36];
    let mut twist_covariance = [0.0; 36];
    // A nominal spread (0.1 m, 0.1 rad) on the planar terms; z, roll and pitch are not
    // measured, and zero is what ROS 2 drivers write for them.
    for i in [0, 7, 35] {
        pose_covariance[i] = 0.01;
        twist_covariance[i] = 0.01;
    }
    msgs::Odometry {
        header: msgs::Header {
            stamp: at,
            frame_id: "odom".into(),
        },
        child_frame_id: "base_link".into(),
        pose: msgs::PoseWithCovariance {
            pose: msgs::Pose {
                position: [odometry.pose.x, odometry.pose.y, 0.0],
                orientation: [0.0, 0.0, s, c],
            },
            covariance: pose_covariance,
        },
        twist: msgs::TwistWithCovariance {
            twist: msgs::Twist {
                linear: [odometry.linear_velocity, 0.0, 0.0],
                angular: [0.0, 0.0, odometry.angular_velocity],
            },
            covariance: twist_covariance,
        },
    }
}

/// A `geometry_msgs/Twist` as the base's command: forward speed and turn rate. A command that
/// is not finite is no command (None).
pub fn twist(message: &msgs::Twist) -> Option<Twist> {
    let (linear, angular) = (message.linear[0], message.angular[2]);
    (linear.is_finite() && angular.is_finite()).then_some(Twist { linear, angular })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scan_keeps_its_bearings_and_no_return_is_infinite() {
        let scan = LaserScan {
            time: 1.0,
            angle_min: -1.0,
            angle_increment: 0.5,
            range_min: 0.1,
            range_max: 30.0,
            ranges: vec![1.0, 30.0, 2.5, 40.0, 3.0],
        };
        let m = laser_scan(&scan, "laser", stamp(12.25), 0.025);
        assert_eq!(m.angle_max, 1.0);
        assert_eq!(m.ranges[0], 1.0);
        assert!(m.ranges[1].is_infinite() && m.ranges[3].is_infinite());
        assert_eq!(m.header.stamp.sec, 12);
        assert_eq!(m.header.stamp.nanosec, 250_000_000);
        // A whole second's nanoseconds carry into the seconds.
        let carried = stamp(1.999_999_999_9);
        assert_eq!((carried.sec, carried.nanosec), (2, 0));
        // A 270° scan of 5 beams 0.5 rad apart, 25 ms per full turn.
        assert!((f64::from(m.time_increment) - 0.025 * 0.5 / std::f64::consts::TAU).abs() < 1e-9);
        assert!(
            twist(&msgs::Twist {
                linear: [f64::NAN, 0.0, 0.0],
                angular: [0.0; 3]
            })
            .is_none()
        );
    }
}
