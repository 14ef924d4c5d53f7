//! Sensor data and its sources.
//!
//! Every source (the simulator, recordings, real logs and drivers) produces [`SensorEvent`]s in
//! time order; every later stage reads only these types. Time is in seconds, lengths in metres, angles
//! in radians.

pub mod carmen;
pub mod depth_mm;
pub mod hokuyo;
pub mod imu_log;
pub mod ros2;
pub mod sim;
pub mod tum;

use crate::geom::Pose2;

/// A planar laser scan, beams ordered counter-clockwise (right to left).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LaserScan {
    /// Time of the scan (s).
    pub time: f64,
    /// Bearing of the first beam in the laser frame (rad).
    pub angle_min: f64,
    /// Angle between consecutive beams (rad).
    pub angle_increment: f64,
    /// Shortest range the sensor measures (m); a reading below it is invalid.
    pub range_min: f64,
    /// Longest range (m); a reading at or above it means "no return".
    pub range_max: f64,
    /// Time from one beam's measurement to the next (s): a spinning lidar takes its beams one
    /// after another over a turn, so a robot that moves meanwhile skews the scan (see
    /// [`LaserScan::beam_time`]). 0 where all beams are taken at `time` or the timing is not
    /// known; negative where the beams run from the last measured to the first.
    pub time_increment: f64,
    /// Measured ranges (m), one per beam.
    pub ranges: Vec<f32>,
}

/// Readings nearer than this are never returns, whatever the driver says its `range_min` is:
/// no laser of these kinds measures nearer (the URG-04LX, nearest of them, from 2 cm), and
/// drivers that report `range_min` 0 give 0 for "no return".
pub const NEAREST_RETURN: f64 = 0.02;

impl LaserScan {
    /// Bearing of beam `i` in the laser frame (rad).
    pub fn bearing(&self, i: usize) -> f64 {
        self.angle_min + self.angle_increment * i as f64
    }

    /// Whether beam `i` is a valid return: within the driver's limits, and never nearer than
    /// [`NEAREST_RETURN`] (NaN and infinity are none).
    pub fn is_valid(&self, i: usize) -> bool {
        let r = f64::from(self.ranges[i]);
        r >= self.range_min.max(NEAREST_RETURN) && r < self.range_max
    }

    /// When beam `i` was measured, after `time` (s).
    pub fn beam_time(&self, i: usize) -> f64 {
        if self.time_increment >= 0.0 {
            i as f64 * self.time_increment
        } else {
            (self.ranges.len().saturating_sub(1) - i.min(self.ranges.len().saturating_sub(1)))
                as f64
                * -self.time_increment
        }
    }

    /// How long the beams took, first to last (s).
    pub fn sweep_duration(&self) -> f64 {
        self.ranges.len().saturating_sub(1) as f64 * self.time_increment.abs()
    }
}

/// Wheel odometry: the pose integrated from the encoders since start, and the measured speeds.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Odometry {
    /// Time (s).
    pub time: f64,
    /// Integrated pose in the odometry frame.
    pub pose: Pose2,
    /// Measured forward speed (m/s).
    pub linear_velocity: f64,
    /// Measured turn rate (rad/s).
    pub angular_velocity: f64,
}

/// Inertial measurement: attitude from the accelerometers and the gyro's yaw rate.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Imu {
    /// Time (s).
    pub time: f64,
    /// Roll about +x (rad; positive lifts the left side).
    pub roll: f64,
    /// Pitch about +y (rad; positive lowers the nose).
    pub pitch: f64,
    /// Turn rate about +z (rad/s).
    pub yaw_rate: f64,
}

/// The arm's joint angles as its encoders report them.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ArmState {
    /// Time (s).
    pub time: f64,
    /// Joint angles (rad), base to wrist.
    pub joints: [f64; 4],
}

/// Pinhole intrinsics of a camera, in pixels (pixel centres at integer coordinates).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CameraIntrinsics {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Focal length along u (px).
    pub fx: f64,
    /// Focal length along v (px).
    pub fy: f64,
    /// Principal point u (px).
    pub cx: f64,
    /// Principal point v (px).
    pub cy: f64,
}

impl CameraIntrinsics {
    /// Nominal Kinect v1 intrinsics scaled to `width` × `height` (f ≈ 525 px at 640 × 480).
    pub fn kinect(width: u32, height: u32) -> Self {
        let scale = f64::from(width) / 640.0;
        Self {
            width,
            height,
            fx: 525.0 * scale,
            fy: 525.0 * scale,
            cx: f64::from(width) / 2.0 - 0.5,
            cy: f64::from(height) / 2.0 - 0.5,
        }
    }

    /// Number of pixels.
    pub fn pixel_count(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

/// An organised RGB-D frame, depth registered to colour.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RgbdFrame {
    /// Time (s).
    pub time: f64,
    /// Intrinsics shared by colour and depth.
    pub intrinsics: CameraIntrinsics,
    /// Depth along the optical axis (m), row-major; 0 = no measurement. Held to the
    /// millimetre once in the robot loop, and recorded so ([`depth_mm`]).
    #[serde(with = "depth_mm")]
    pub depth: Vec<f32>,
    /// Colour, row-major RGB.
    pub rgb: Vec<[u8; 3]>,
    /// The arm's reported joints when the frame was taken.
    pub arm: ArmState,
}

impl RgbdFrame {
    /// Rounds its depth to the millimetre, as the camera's 16-bit depth would be (what a
    /// recording keeps).
    pub fn round_depth_to_mm(&mut self) {
        for d in &mut self.depth {
            *d = depth_mm::round(*d);
        }
    }

    /// Whether its depth and colour both hold one value per pixel of its intrinsics (a frame
    /// from a damaged file may not).
    pub fn sizes_agree(&self) -> bool {
        let n = self.intrinsics.width as usize * self.intrinsics.height as usize;
        n > 0 && self.depth.len() == n && self.rgb.len() == n
    }
}

/// A low-resolution thermal image.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ThermalFrame {
    /// Time (s).
    pub time: f64,
    /// Intrinsics of the thermal camera.
    pub intrinsics: CameraIntrinsics,
    /// Apparent temperature per pixel (K), row-major.
    pub kelvin: Vec<f32>,
}

/// A pose of the robot in the map frame from outside the robot (a motion-capture arena; the
/// simulator's truth for `agent explore --pose truth`), in place of the robot's own estimate.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PoseFix {
    /// Time (s).
    pub time: f64,
    /// The robot's pose in the map frame.
    pub pose: Pose2,
}

/// One reading from any sensor.
#[derive(Clone, Debug, PartialEq)]
pub enum SensorEvent {
    /// A laser scan.
    Laser(LaserScan),
    /// Wheel odometry.
    Odometry(Odometry),
    /// IMU attitude and yaw rate.
    Imu(Imu),
    /// An RGB-D frame.
    Rgbd(Box<RgbdFrame>),
    /// A thermal frame.
    Thermal(ThermalFrame),
    /// A pose from an external localisation system.
    Localisation(PoseFix),
}

impl SensorEvent {
    /// The event's time (s).
    pub fn time(&self) -> f64 {
        match self {
            SensorEvent::Laser(s) => s.time,
            SensorEvent::Odometry(o) => o.time,
            SensorEvent::Imu(i) => i.time,
            SensorEvent::Rgbd(f) => f.time,
            SensorEvent::Thermal(f) => f.time,
            SensorEvent::Localisation(f) => f.time,
        }
    }

    /// The sensor it came from, as timeouts and quiet-sensor events name it.
    pub fn source(&self) -> &'static str {
        match self {
            SensorEvent::Laser(_) => "laser",
            SensorEvent::Odometry(_) => "odometry",
            SensorEvent::Imu(_) => "imu",
            SensorEvent::Rgbd(_) => "rgbd",
            SensorEvent::Thermal(_) => "thermal",
            SensorEvent::Localisation(_) => "localisation",
        }
    }
}

/// A velocity command for the base: forward speed and turn rate.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Twist {
    /// Forward speed (m/s).
    pub linear: f64,
    /// Turn rate (rad/s, counter-clockwise).
    pub angular: f64,
}

impl Twist {
    /// Standing still.
    pub const ZERO: Twist = Twist {
        linear: 0.0,
        angular: 0.0,
    };

    /// Whether this is standing still.
    pub fn is_zero(&self) -> bool {
        self.linear == 0.0 && self.angular == 0.0
    }
}
