//! Our readings and commands as ROS 2 messages, and back (REP-103 frames: x forward, y left,
//! z up; REP-105 names: `odom`, `base_link`).

use super::msgs as out;
use crate::geom::{Pose2, Pose3};
use crate::sense::ros2::msgs;
use crate::sense::{LaserScan, Odometry, RgbdFrame, Twist};
use crate::slam::grid::{DECIDED, OccupancyGrid};
use proto::messages::{Landmark, LandmarkKind, VictimState};

/// A stamp `seconds` after the Unix epoch.
pub fn stamp(seconds: f64) -> msgs::Time {
    let nanos = (seconds * 1e9).round() as i64;
    msgs::Time {
        sec: nanos.div_euclid(1_000_000_000) as i32,
        nanosec: nanos.rem_euclid(1_000_000_000) as u32,
    }
}

/// A keyframe's pixels are taken every this many along each axis for its cloud: 19 200 points
/// of a 640 × 480 frame, a few centimetres apart at the camera's range, as much as a viewer
/// shows of it.
pub const CLOUD_STRIDE: usize = 4;

/// `sensor_msgs/PointField`'s FLOAT32.
const FLOAT32: u8 = 7;

/// An RGB-D frame's points placed by `camera` (its optical frame in `frame`), as a
/// `sensor_msgs/PointCloud2` with x, y, z and the colour packed in a float32's bits
/// (0x00RRGGBB), the layout PCL and RViz read; every [`CLOUD_STRIDE`]th pixel with a depth.
pub fn keyframe_cloud(
    rgbd: &RgbdFrame,
    camera: &Pose3,
    frame: &str,
    at: msgs::Time,
) -> out::PointCloud2 {
    let k = &rgbd.intrinsics;
    let (width, height) = (k.width as usize, k.height as usize);
    let mut data = Vec::new();
    let mut points = 0u32;
    if rgbd.sizes_agree() {
        for v in (0..height).step_by(CLOUD_STRIDE) {
            for u in (0..width).step_by(CLOUD_STRIDE) {
                let i = v * width + u;
                let z = f64::from(rgbd.depth[i]);
                if !(z.is_finite() && z > 0.0) {
                    continue;
                }
                let optical = glam::DVec3::new(
                    (u as f64 - k.cx) / k.fx * z,
                    (v as f64 - k.cy) / k.fy * z,
                    z,
                );
                let p = camera.transform_point(optical);
                let [r, g, b] = rgbd.rgb[i];
                let rgb = u32::from_be_bytes([0, r, g, b]);
                for value in [p.x as f32, p.y as f32, p.z as f32, f32::from_bits(rgb)] {
                    data.extend(value.to_le_bytes());
                }
                points += 1;
            }
        }
    }
    let field = |name: &str, offset| out::PointField {
        name: name.into(),
        offset,
        datatype: FLOAT32,
        count: 1,
    };
    out::PointCloud2 {
        header: msgs::Header {
            stamp: at,
            frame_id: frame.into(),
        },
        height: 1,
        width: points,
        fields: vec![
            field("x", 0),
            field("y", 4),
            field("z", 8),
            field("rgb", 12),
        ],
        is_bigendian: false,
        point_step: 16,
        row_step: 16 * points,
        data,
        is_dense: true,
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
        // The scan's own timing: 0 for one taken at once (the simulator's Hokuyos), which a
        // reader must not deskew.
        time_increment: scan.time_increment as f32,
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

/// A planar pose as `geometry_msgs/Pose` (z up, turned about z).
pub fn pose(p: Pose2) -> msgs::Pose {
    let (s, c) = (0.5 * p.theta).sin_cos();
    msgs::Pose {
        position: [p.x, p.y, 0.0],
        orientation: [0.0, 0.0, s, c],
    }
}

/// Where `child` lies in `parent`, as `geometry_msgs/TransformStamped`.
pub fn transform(parent: &str, child: &str, p: Pose2, at: msgs::Time) -> msgs::TransformStamped {
    let pose = pose(p);
    msgs::TransformStamped {
        header: msgs::Header {
            stamp: at,
            frame_id: parent.into(),
        },
        child_frame_id: child.into(),
        translation: pose.position,
        rotation: pose.orientation,
    }
}

/// The map as `nav_msgs/OccupancyGrid` in frame `frame`, cells as map_server writes a trinary
/// map (what Nav2's static layer reads): 100 occupied, 0 free, -1 undecided or never seen, by
/// the same [`DECIDED`] threshold as every other map the agent hands out.
pub fn occupancy_grid(grid: &OccupancyGrid, frame: &str, at: msgs::Time) -> out::OccupancyGrid {
    let ((x0, y0), (x1, y1)) = grid.cell_bounds().unwrap_or(((0, 0), (-1, -1)));
    let (width, height) = ((x1 - x0 + 1).max(0), (y1 - y0 + 1).max(0));
    let mut data = Vec::with_capacity((width * height) as usize);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let l = grid.log_odds((x, y));
            data.push(if l > DECIDED {
                100
            } else if l < -DECIDED {
                0
            } else {
                -1
            });
        }
    }
    let r = grid.resolution();
    out::OccupancyGrid {
        header: msgs::Header {
            stamp: at,
            frame_id: frame.into(),
        },
        info: out::MapMetaData {
            map_load_time: at,
            resolution: r as f32,
            width: width as u32,
            height: height as u32,
            origin: pose(Pose2::new(f64::from(x0) * r, f64::from(y0) * r, 0.0)),
        },
        data,
    }
}

/// What a landmark's marker says: its kind, number and (for a victim) state.
fn label(landmark: &Landmark) -> String {
    let kind = match landmark.kind {
        LandmarkKind::Victim => "victim",
        LandmarkKind::Hazard => "hazard",
        LandmarkKind::PointOfInterest => "point of interest",
    };
    let state = match (landmark.kind, landmark.victim_state) {
        (LandmarkKind::Victim, VictimState::Conscious) => " (conscious)",
        (LandmarkKind::Victim, VictimState::Unconscious) => " (unconscious)",
        (LandmarkKind::Victim, VictimState::Deceased) => " (deceased)",
        _ => "",
    };
    format!("{kind} {}{state}", landmark.id)
}

/// The landmarks as `visualization_msgs/MarkerArray` in frame `frame`: a delete-all first (so
/// a landmark deleted since goes too), then for each a coloured post (victims red, hazards
/// orange, the rest blue) and its label above it, both numbered by the landmark's id.
pub fn landmark_markers(landmarks: &[&Landmark], frame: &str, at: msgs::Time) -> out::MarkerArray {
    let header = msgs::Header {
        stamp: at,
        frame_id: frame.into(),
    };
    let mut markers = vec![out::Marker {
        header: header.clone(),
        action: out::Marker::DELETEALL,
        ..out::Marker::default()
    }];
    const HEIGHT: f64 = 0.5;
    for l in landmarks {
        let (r, g, b) = match l.kind {
            LandmarkKind::Victim => (0.9, 0.1, 0.1),
            LandmarkKind::Hazard => (1.0, 0.55, 0.0),
            LandmarkKind::PointOfInterest => (0.2, 0.4, 1.0),
        };
        let ns = match l.kind {
            LandmarkKind::Victim => "victims",
            LandmarkKind::Hazard => "hazards",
            LandmarkKind::PointOfInterest => "points_of_interest",
        };
        let at_height = |z: f64| msgs::Pose {
            position: [l.position.x, l.position.y, z],
            orientation: [0.0, 0.0, 0.0, 1.0],
        };
        let id = i32::try_from(l.id).unwrap_or(i32::MAX);
        markers.push(out::Marker {
            header: header.clone(),
            ns: ns.into(),
            id,
            r#type: out::Marker::CYLINDER,
            action: out::Marker::ADD,
            pose: at_height(l.position.z + 0.5 * HEIGHT),
            scale: [0.3, 0.3, HEIGHT],
            color: out::ColorRgba { r, g, b, a: 0.9 },
            ..out::Marker::default()
        });
        markers.push(out::Marker {
            header: header.clone(),
            ns: format!("{ns}_labels"),
            id,
            r#type: out::Marker::TEXT_VIEW_FACING,
            action: out::Marker::ADD,
            pose: at_height(l.position.z + HEIGHT + 0.25),
            scale: [0.0, 0.0, 0.25],
            color: out::ColorRgba {
                r: 1.0,
                g: 1.0,
                b: 1.0,
                a: 1.0,
            },
            text: label(l),
            ..out::Marker::default()
        });
    }
    out::MarkerArray { markers }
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
    fn the_map_goes_out_trinary_from_its_lowest_cell_rows_along_y() {
        let mut grid = OccupancyGrid::new(0.05);
        let model = crate::slam::grid::LogOdds::default();
        for _ in 0..5 {
            grid.integrate_beam(
                glam::DVec2::new(-1.0, 0.52),
                glam::DVec2::new(1.02, 0.52),
                true,
                &model,
            );
        }
        let m = occupancy_grid(&grid, "map", stamp(3.0));
        let ((x0, y0), (x1, y1)) = grid.cell_bounds().unwrap();
        assert_eq!(m.info.width as i32, x1 - x0 + 1);
        assert_eq!(m.info.height as i32, y1 - y0 + 1);
        assert_eq!(m.data.len(), (m.info.width * m.info.height) as usize);
        assert!((m.info.origin.position[0] - f64::from(x0) * 0.05).abs() < 1e-9);
        assert!((m.info.origin.position[1] - f64::from(y0) * 0.05).abs() < 1e-9);
        let at = |p: glam::DVec2| {
            let (x, y) = grid.cell_of(p);
            m.data[((y - y0) * m.info.width as i32 + (x - x0)) as usize]
        };
        assert_eq!(at(glam::DVec2::new(1.02, 0.52)), 100);
        assert_eq!(at(glam::DVec2::new(0.0, 0.52)), 0);
        assert_eq!(at(glam::DVec2::new(0.0, 1.5)), -1);
        assert_eq!(m.data.iter().filter(|&&v| v == 100).count(), 1);
    }

    #[test]
    fn landmarks_go_out_after_a_delete_all_each_as_a_post_and_a_label() {
        let victim = Landmark {
            id: 4,
            revision: 9,
            kind: LandmarkKind::Victim,
            position: proto::geometry::Point3 {
                x: 2.0,
                y: -1.0,
                z: 0.0,
            },
            victim_state: VictimState::Conscious,
            note: String::new(),
            author: "agent".into(),
            created: 1.0,
            evidence: Vec::new(),
        };
        let m = landmark_markers(&[&victim], "map", stamp(1.0));
        assert_eq!(m.markers.len(), 3);
        assert_eq!(m.markers[0].action, out::Marker::DELETEALL);
        let (post, label) = (&m.markers[1], &m.markers[2]);
        assert_eq!((post.id, post.r#type), (4, out::Marker::CYLINDER));
        assert_eq!(post.pose.position[..2], [2.0, -1.0]);
        assert_eq!(label.text, "victim 4 (conscious)");
        assert!(label.pose.position[2] > post.pose.position[2]);
    }

    #[test]
    fn a_scan_keeps_its_bearings_and_no_return_is_infinite() {
        let scan = LaserScan {
            time: 1.0,
            angle_min: -1.0,
            angle_increment: 0.5,
            range_min: 0.1,
            range_max: 30.0,
            time_increment: 2e-5,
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
        // The beams' timing as the scan has it.
        assert!((f64::from(m.time_increment) - 2e-5).abs() < 1e-9);
        assert!(
            twist(&msgs::Twist {
                linear: [f64::NAN, 0.0, 0.0],
                angular: [0.0; 3]
            })
            .is_none()
        );
    }
}
