//! The ROS 2 messages the robot reads from bags, decoded by hand from CDR, and speaks live over
//! DDS (their serde forms, which `ros2-client` writes as the same CDR).
//!
//! Field order here *is* the wire format, so each decode/encode follows the public `.msg`
//! definition line by line; nested messages are inlined with no padding of their own beyond
//! each primitive's alignment. A fixed array is a CDR sequence without a length, as serde's
//! tuple.

use super::cdr::{CdrError, CdrReader, CdrWriter};

/// Schema name of `sensor_msgs/msg/LaserScan` in a ROS 2 bag.
pub const LASER_SCAN: &str = "sensor_msgs/msg/LaserScan";
/// Schema name of `nav_msgs/msg/Odometry` in a ROS 2 bag.
pub const ODOMETRY: &str = "nav_msgs/msg/Odometry";
/// Schema name of `tf2_msgs/msg/TFMessage` (`/tf`, `/tf_static`) in a ROS 2 bag.
pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";

// The definitions below are the public .msg files with comments dropped, each dependency
// appended after a line of 80 '=' and "MSG: pkg/Type", as rosbag2 stores them. The
// dependencies several messages share are written once.

/// A 6×6 covariance as serde's tuple of 36 (serde derives arrays up to 32 only).
mod six_by_six {
    use serde::de::{Error, SeqAccess, Visitor};
    use serde::ser::SerializeTuple;
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer>(values: &[f64; 36], s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(36)?;
        for v in values {
            t.serialize_element(v)?;
        }
        t.end()
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 36], D::Error> {
        struct Six;
        impl<'de> Visitor<'de> for Six {
            type Value = [f64; 36];
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("36 float64s")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<[f64; 36], A::Error> {
                let mut out = [0.0; 36];
                for (i, v) in out.iter_mut().enumerate() {
                    *v = seq
                        .next_element()?
                        .ok_or_else(|| A::Error::invalid_length(i, &self))?;
                }
                Ok(out)
            }
        }
        d.deserialize_tuple(36, Six)
    }
}

/// A dependency's heading in a definition text.
macro_rules! msg {
    ($name:literal) => {
        concat!("================================================================================\nMSG: ", $name, "\n")
    };
}

/// `std_msgs/Header` and its `builtin_interfaces/Time`.
macro_rules! header {
    () => {
        concat!(
            msg!("std_msgs/Header"),
            "builtin_interfaces/Time stamp\nstring frame_id\n",
            msg!("builtin_interfaces/Time"),
            "int32 sec\nuint32 nanosec\n"
        )
    };
}

/// `geometry_msgs/Vector3`.
macro_rules! vector3 {
    () => {
        concat!(
            msg!("geometry_msgs/Vector3"),
            "float64 x\nfloat64 y\nfloat64 z\n"
        )
    };
}

/// `geometry_msgs/Quaternion`, with its defaults.
macro_rules! quaternion {
    () => {
        concat!(
            msg!("geometry_msgs/Quaternion"),
            "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
        )
    };
}

/// Schema data for [`TF_MESSAGE`].
pub const TF_MESSAGE_DEFINITION: &str = concat!(
    "geometry_msgs/TransformStamped[] transforms\n",
    msg!("geometry_msgs/TransformStamped"),
    "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
    header!(),
    msg!("geometry_msgs/Transform"),
    "Vector3 translation\nQuaternion rotation\n",
    vector3!(),
    quaternion!()
);

/// Schema data for [`LASER_SCAN`]: the `.msg` text with its dependencies appended.
pub const LASER_SCAN_DEFINITION: &str = concat!(
    "std_msgs/Header header\n",
    "float32 angle_min\nfloat32 angle_max\nfloat32 angle_increment\nfloat32 time_increment\n",
    "float32 scan_time\nfloat32 range_min\nfloat32 range_max\n",
    "float32[] ranges\nfloat32[] intensities\n",
    header!()
);

/// Schema data for [`ODOMETRY`]: the `.msg` text with its dependencies appended.
pub const ODOMETRY_DEFINITION: &str = concat!(
    "std_msgs/Header header\nstring child_frame_id\n",
    "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
    header!(),
    msg!("geometry_msgs/PoseWithCovariance"),
    "Pose pose\nfloat64[36] covariance\n",
    msg!("geometry_msgs/Pose"),
    "Point position\nQuaternion orientation\n",
    msg!("geometry_msgs/Point"),
    "float64 x\nfloat64 y\nfloat64 z\n",
    quaternion!(),
    msg!("geometry_msgs/TwistWithCovariance"),
    "Twist twist\nfloat64[36] covariance\n",
    msg!("geometry_msgs/Twist"),
    "Vector3  linear\nVector3  angular\n",
    vector3!()
);

/// `builtin_interfaces/msg/Time`: seconds and nanoseconds since the epoch (or sim start).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

impl Time {
    /// The time as floating-point seconds.
    pub fn seconds(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) / 1e9
    }
}

/// `std_msgs/msg/Header`: when and in which frame the data was taken.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Header {
    /// Acquisition time.
    pub stamp: Time,
    /// Coordinate frame of the data.
    pub frame_id: String,
}

impl Header {
    fn read(r: &mut CdrReader) -> Result<Self, CdrError> {
        let stamp = Time {
            sec: r.i32("header.stamp.sec")?,
            nanosec: r.u32("header.stamp.nanosec")?,
        };
        Ok(Self {
            stamp,
            frame_id: r.string("header.frame_id")?,
        })
    }
    fn write(&self, w: &mut CdrWriter) {
        w.i32(self.stamp.sec);
        w.u32(self.stamp.nanosec);
        w.string(&self.frame_id);
    }
}

/// `sensor_msgs/msg/LaserScan`: one sweep of a planar range finder.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct LaserScan {
    /// Stamp of the first ray and the laser's frame.
    pub header: Header,
    /// Angle of the first ray, rad.
    pub angle_min: f32,
    /// Angle of the last ray, rad.
    pub angle_max: f32,
    /// Angle between rays, rad.
    pub angle_increment: f32,
    /// Time between rays, s.
    pub time_increment: f32,
    /// Time between scans, s.
    pub scan_time: f32,
    /// Shortest valid range, m.
    pub range_min: f32,
    /// Longest valid range, m.
    pub range_max: f32,
    /// Ranges, m; values outside `[range_min, range_max]` (incl. NaN/inf) are invalid.
    pub ranges: Vec<f32>,
    /// Intensities, device units; often empty.
    pub intensities: Vec<f32>,
}

impl LaserScan {
    /// Decodes a CDR payload; errors name the field, e.g. `LaserScan.ranges`.
    pub fn decode(data: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(data)?;
        Self::read(&mut r).map_err(|e| e.in_type("LaserScan"))
    }
    fn read(r: &mut CdrReader) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::read(r)?,
            angle_min: r.f32("angle_min")?,
            angle_max: r.f32("angle_max")?,
            angle_increment: r.f32("angle_increment")?,
            time_increment: r.f32("time_increment")?,
            scan_time: r.f32("scan_time")?,
            range_min: r.f32("range_min")?,
            range_max: r.f32("range_max")?,
            ranges: r.f32_sequence("ranges")?,
            intensities: r.f32_sequence("intensities")?,
        })
    }
    /// Encodes as little-endian CDR, header included.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.write(&mut w);
        for v in [
            self.angle_min,
            self.angle_max,
            self.angle_increment,
            self.time_increment,
        ] {
            w.f32(v);
        }
        for v in [self.scan_time, self.range_min, self.range_max] {
            w.f32(v);
        }
        w.f32_sequence(&self.ranges);
        w.f32_sequence(&self.intensities);
        w.into_bytes()
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Pose {
    /// Point x, y, z, m.
    pub position: [f64; 3],
    /// Quaternion x, y, z, w.
    pub orientation: [f64; 4],
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PoseWithCovariance {
    /// The pose estimate.
    pub pose: Pose,
    /// Row-major 6x6 covariance over (x, y, z, rot x, rot y, rot z).
    #[serde(with = "six_by_six")]
    pub covariance: [f64; 36],
}

/// `geometry_msgs/msg/Twist`.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Twist {
    /// Vector3 linear velocity x, y, z, m/s.
    pub linear: [f64; 3],
    /// Vector3 angular velocity x, y, z, rad/s.
    pub angular: [f64; 3],
}

/// `geometry_msgs/msg/TwistStamped`: a velocity command as Jazzy's Nav2 sends it.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct TwistStamped {
    /// When it was asked, and the frame of the velocities (the body's).
    pub header: Header,
    /// The velocities.
    pub twist: Twist,
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TwistWithCovariance {
    /// The velocity estimate.
    pub twist: Twist,
    /// Row-major 6x6 covariance over (vx, vy, vz, wx, wy, wz).
    #[serde(with = "six_by_six")]
    pub covariance: [f64; 36],
}

/// `nav_msgs/msg/Odometry`: pose in `header.frame_id`, twist in `child_frame_id`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Odometry {
    /// Stamp and the pose's frame.
    pub header: Header,
    /// Frame of the twist (the robot's body frame).
    pub child_frame_id: String,
    /// Pose estimate.
    pub pose: PoseWithCovariance,
    /// Velocity estimate.
    pub twist: TwistWithCovariance,
}

impl Odometry {
    /// Decodes a CDR payload; errors name the field, e.g. `Odometry.pose.covariance`.
    pub fn decode(data: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(data)?;
        Self::read(&mut r).map_err(|e| e.in_type("Odometry"))
    }
    fn read(r: &mut CdrReader) -> Result<Self, CdrError> {
        Ok(Self {
            header: Header::read(r)?,
            child_frame_id: r.string("child_frame_id")?,
            pose: PoseWithCovariance {
                pose: Pose {
                    position: r.f64_array("pose.pose.position")?,
                    orientation: r.f64_array("pose.pose.orientation")?,
                },
                covariance: r.f64_array("pose.covariance")?,
            },
            twist: TwistWithCovariance {
                twist: Twist {
                    linear: r.f64_array("twist.twist.linear")?,
                    angular: r.f64_array("twist.twist.angular")?,
                },
                covariance: r.f64_array("twist.covariance")?,
            },
        })
    }
    /// Encodes as little-endian CDR, header included.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.write(&mut w);
        w.string(&self.child_frame_id);
        let (p, t) = (&self.pose, &self.twist);
        for a in [&p.pose.position[..], &p.pose.orientation, &p.covariance] {
            w.f64_array(a);
        }
        for a in [&t.twist.linear[..], &t.twist.angular, &t.covariance] {
            w.f64_array(a);
        }
        w.into_bytes()
    }
}

/// `geometry_msgs/msg/TransformStamped`: where `child_frame_id` lies in `header.frame_id`. The
/// nested `Transform` (a `Vector3` and a `Quaternion`) is laid out flat, as CDR writes it.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct TransformStamped {
    /// Stamp and the parent frame.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// Translation x, y, z (m) of the child in the parent.
    pub translation: [f64; 3],
    /// Rotation x, y, z, w of the child in the parent.
    pub rotation: [f64; 4],
}

/// `tf2_msgs/msg/TFMessage`: a batch of transforms.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct TfMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}

impl TfMessage {
    /// Decodes a CDR payload; errors name the field, e.g. `TFMessage.transforms`.
    pub fn decode(data: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(data)?;
        Self::read(&mut r).map_err(|e| e.in_type("TFMessage"))
    }
    fn read(r: &mut CdrReader) -> Result<Self, CdrError> {
        // A transform takes at least its stamp, two string lengths and seven doubles.
        let n = r.sequence_len("transforms", "TransformStamped", 4 + 4 + 4 + 4 + 56)?;
        let mut transforms = Vec::with_capacity(n);
        for _ in 0..n {
            transforms.push(TransformStamped {
                header: Header::read(r)?,
                child_frame_id: r.string("transforms.child_frame_id")?,
                translation: r.f64_array("transforms.transform.translation")?,
                rotation: r.f64_array("transforms.transform.rotation")?,
            });
        }
        Ok(Self { transforms })
    }
    /// Encodes as little-endian CDR.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.sequence_len(self.transforms.len());
        for t in &self.transforms {
            t.header.write(&mut w);
            w.string(&t.child_frame_id);
            w.f64_array(&t.translation);
            w.f64_array(&t.rotation);
        }
        w.into_bytes()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Bit-level float comparison, so NaN equals NaN and -0.0 differs from 0.0.
    pub(crate) fn same(a: &[f32], b: &[f32]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    }

    pub(crate) fn scan(frame: &str, i: usize) -> LaserScan {
        LaserScan {
            header: Header {
                stamp: Time {
                    sec: -3 + i as i32,
                    nanosec: 999_999_999,
                },
                frame_id: frame.into(),
            },
            angle_min: -1.5,
            angle_max: 1.25,
            angle_increment: 0.01,
            time_increment: 1e-5,
            scan_time: 0.1,
            range_min: 0.05,
            range_max: 30.0,
            ranges: vec![1.0, f32::NAN, f32::INFINITY, i as f32, -0.0],
            intensities: if i.is_multiple_of(2) {
                vec![]
            } else {
                vec![7.0; i]
            },
        }
    }

    pub(crate) fn odom(frame: &str, child: &str, i: usize) -> Odometry {
        let k = i as f64;
        let cov = |s: f64| std::array::from_fn(|j| s * j as f64 - 3.0);
        Odometry {
            header: Header {
                stamp: Time {
                    sec: 100 + i as i32,
                    nanosec: 5,
                },
                frame_id: frame.into(),
            },
            child_frame_id: child.into(),
            pose: PoseWithCovariance {
                pose: Pose {
                    position: [k, -2.0, 3.5],
                    orientation: [0.0, 0.0, 0.6, 0.8],
                },
                covariance: cov(0.5 + k),
            },
            twist: TwistWithCovariance {
                twist: Twist {
                    linear: [0.25, k, f64::MIN_POSITIVE],
                    angular: [-1e300, 0.0, 9.0],
                },
                covariance: cov(-1.0),
            },
        }
    }

    pub(crate) fn assert_scan_eq(a: &LaserScan, b: &LaserScan) {
        assert_eq!(a.header, b.header);
        let fa = [
            a.angle_min,
            a.angle_max,
            a.angle_increment,
            a.time_increment,
            a.scan_time,
            a.range_min,
            a.range_max,
        ];
        let fb = [
            b.angle_min,
            b.angle_max,
            b.angle_increment,
            b.time_increment,
            b.scan_time,
            b.range_min,
            b.range_max,
        ];
        assert!(same(&fa, &fb), "{fa:?} != {fb:?}");
        assert!(
            same(&a.ranges, &b.ranges),
            "{:?} != {:?}",
            a.ranges,
            b.ranges
        );
        assert!(
            same(&a.intensities, &b.intensities),
            "{:?} != {:?}",
            a.intensities,
            b.intensities
        );
    }

    #[test]
    fn round_trip_with_awkward_padding() {
        for (i, frame) in ["", "a", "abc", "base_ln"].into_iter().enumerate() {
            let s = scan(frame, i);
            assert_scan_eq(&LaserScan::decode(&s.encode()).unwrap(), &s);
            for child in ["", "b", "odo", "laser_1"] {
                let o = odom(frame, child, i);
                assert_eq!(Odometry::decode(&o.encode()).unwrap(), o);
            }
        }
        assert_eq!(
            Time {
                sec: 2,
                nanosec: 250_000_000
            }
            .seconds(),
            2.25
        );
    }

    #[test]
    fn hand_laid_little_endian_scan() {
        #[rustfmt::skip]
        let m: Vec<u8> = vec![
            0x00, 0x01, 0x00, 0x00, // 0: CDR_LE header; body offsets are these minus 4
            0x05, 0x00, 0x00, 0x00, // 4: stamp.sec = 5
            0x00, 0x65, 0xCD, 0x1D, // 8: stamp.nanosec = 500_000_000
            0x03, 0x00, 0x00, 0x00, // 12: frame_id length 3 (with NUL)
            b'a', b'b', 0x00,       // 16: "ab\0"
            0xEE,                   // 19: padding to body offset 16 (value ignored)
            0x00, 0x00, 0x80, 0xBF, // 20: angle_min = -1.0
            0x00, 0x00, 0x80, 0x3F, // 24: angle_max = 1.0
            0x00, 0x00, 0x00, 0x3F, // 28: angle_increment = 0.5
            0x00, 0x00, 0x00, 0x00, // 32: time_increment = 0.0
            0x00, 0x00, 0x80, 0x3E, // 36: scan_time = 0.25
            0x00, 0x00, 0x00, 0x3E, // 40: range_min = 0.125
            0x00, 0x00, 0x00, 0x41, // 44: range_max = 8.0
            0x02, 0x00, 0x00, 0x00, // 48: ranges count 2
            0x00, 0x00, 0xC0, 0x3F, // 52: 1.5
            0x00, 0x00, 0xC0, 0x7F, // 56: NaN
            0x01, 0x00, 0x00, 0x00, // 60: intensities count 1
            0x00, 0x00, 0xC8, 0x42, // 64: 100.0
        ];
        let s = LaserScan::decode(&m).unwrap();
        assert_eq!(
            s.header,
            Header {
                stamp: Time {
                    sec: 5,
                    nanosec: 500_000_000
                },
                frame_id: "ab".into()
            }
        );
        assert_eq!(s.header.stamp.seconds(), 5.5);
        let f = [
            s.angle_min,
            s.angle_max,
            s.angle_increment,
            s.time_increment,
            s.scan_time,
            s.range_min,
            s.range_max,
        ];
        assert_eq!(f, [-1.0, 1.0, 0.5, 0.0, 0.25, 0.125, 8.0]);
        assert!(same(&s.ranges, &[1.5, f32::NAN]));
        assert_eq!(s.intensities, [100.0]);

        // Hostile count in place of "2": refused with the field named, nothing allocated.
        let mut bad = m.clone();
        bad[48..52].copy_from_slice(&4_000_000_000u32.to_le_bytes());
        let e = LaserScan::decode(&bad).unwrap_err().to_string();
        assert_eq!(
            e,
            "LaserScan.ranges: sequence of 4000000000 float32 at byte 48 runs past the message's 68 bytes"
        );

        // Truncation inside range_max.
        let e = LaserScan::decode(&m[..46]).unwrap_err().to_string();
        assert_eq!(
            e,
            "LaserScan.range_max: float32 at byte 44 runs past the message's 46 bytes"
        );
        // Truncation inside the ranges data (count fits, elements do not).
        let e = LaserScan::decode(&m[..55]).unwrap_err().to_string();
        assert!(
            e.starts_with("LaserScan.ranges: sequence of 2 float32"),
            "{e}"
        );
        // Every shorter prefix fails cleanly instead of panicking.
        assert!((0..m.len()).all(|n| LaserScan::decode(&m[..n]).is_err()));
    }

    #[test]
    fn hand_laid_big_endian_scan() {
        #[rustfmt::skip]
        let m: Vec<u8> = vec![
            0x00, 0x00, 0x00, 0x00, // 0: CDR_BE header
            0xFF, 0xFF, 0xFF, 0xFF, // 4: stamp.sec = -1
            0x00, 0x00, 0x00, 0x07, // 8: stamp.nanosec = 7
            0x00, 0x00, 0x00, 0x01, // 12: frame_id length 1: empty string
            0x00,                   // 16: NUL
            0x00, 0x00, 0x00,       // 17: padding to body offset 16
            0x3F, 0x80, 0x00, 0x00, // 20: angle_min = 1.0
            0x40, 0x00, 0x00, 0x00, // 24: angle_max = 2.0
            0x00, 0x00, 0x00, 0x00, // 28: angle_increment = 0
            0x00, 0x00, 0x00, 0x00, // 32: time_increment = 0
            0x00, 0x00, 0x00, 0x00, // 36: scan_time = 0
            0x00, 0x00, 0x00, 0x00, // 40: range_min = 0
            0x7F, 0x80, 0x00, 0x00, // 44: range_max = +inf
            0x00, 0x00, 0x00, 0x00, // 48: ranges: empty
            0x00, 0x00, 0x00, 0x01, // 52: intensities count 1
            0xC1, 0x20, 0x00, 0x00, // 56: -10.0
        ];
        let s = LaserScan::decode(&m).unwrap();
        assert_eq!(
            s.header.stamp,
            Time {
                sec: -1,
                nanosec: 7
            }
        );
        assert_eq!(s.header.frame_id, "");
        assert_eq!(
            (s.angle_min, s.angle_max, s.range_max),
            (1.0, 2.0, f32::INFINITY)
        );
        assert!(s.ranges.is_empty());
        assert_eq!(s.intensities, [-10.0]);
    }

    #[test]
    fn hand_laid_odometry_aligns_f64_to_the_body() {
        #[rustfmt::skip]
        let mut m: Vec<u8> = vec![
            0x00, 0x01, 0x00, 0x00, // 0: CDR_LE header
            0x01, 0x00, 0x00, 0x00, // 4: stamp.sec = 1
            0x02, 0x00, 0x00, 0x00, // 8: stamp.nanosec = 2
            0x02, 0x00, 0x00, 0x00, // 12: frame_id length 2
            b'm', 0x00,             // 16: "m\0"
            0x00, 0x00,             // 18: padding to body offset 16
            0x01, 0x00, 0x00, 0x00, // 20: child_frame_id length 1
            0x00,                   // 24: "" NUL (body offset 20)
            0x00, 0x00, 0x00,       // 25: padding to body offset 24 (byte 28), not byte 32
        ];
        // 28..708: the 85 float64s in field order; value i at byte 28 + 8 i.
        (0..85).for_each(|i| m.extend(f64::from(i).to_le_bytes()));
        let o = Odometry::decode(&m).unwrap();
        assert_eq!(
            o.header,
            Header {
                stamp: Time { sec: 1, nanosec: 2 },
                frame_id: "m".into()
            }
        );
        assert_eq!(o.child_frame_id, "");
        assert_eq!(o.pose.pose.position, [0.0, 1.0, 2.0]);
        assert_eq!(o.pose.pose.orientation, [3.0, 4.0, 5.0, 6.0]);
        assert_eq!(o.pose.covariance[0], 7.0);
        assert_eq!(o.pose.covariance[35], 42.0);
        assert_eq!(o.twist.twist.linear, [43.0, 44.0, 45.0]);
        assert_eq!(o.twist.twist.angular, [46.0, 47.0, 48.0]);
        assert_eq!(
            (o.twist.covariance[0], o.twist.covariance[35]),
            (49.0, 84.0)
        );
        assert_eq!(o.encode(), m);
        let e = Odometry::decode(&m[..700]).unwrap_err().to_string();
        assert_eq!(
            e,
            "Odometry.twist.covariance: 36 float64 at byte 420 runs past the message's 700 bytes"
        );
    }
}
