//! The messages the agent publishes for the team's ROS 2 tools (RViz, Foxglove, Nav2), in their
//! serde forms, which `ros2-client` writes as CDR: field order *is* the wire format, so each
//! follows the public `.msg` definition (Jazzy's) line by line. The messages it also reads from
//! bags are in [`crate::sense::ros2::msgs`].

use crate::sense::ros2::msgs::{Header, Pose, Time};
use serde::{Deserialize, Serialize};

/// A `uint8[]` written and read as one block of bytes, not byte by byte: an image is a
/// megabyte, 30 times a second.
mod octets {
    use serde::de::{Deserializer, SeqAccess, Visitor};
    use serde::ser::Serializer;

    pub fn serialize<S: Serializer>(bytes: &[u8], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(bytes)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        struct Octets;
        impl<'de> Visitor<'de> for Octets {
            type Value = Vec<u8>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a sequence of bytes")
            }
            fn visit_bytes<E>(self, v: &[u8]) -> Result<Vec<u8>, E> {
                Ok(v.to_vec())
            }
            fn visit_byte_buf<E>(self, v: Vec<u8>) -> Result<Vec<u8>, E> {
                Ok(v)
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<u8>, A::Error> {
                let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(1 << 20));
                while let Some(b) = seq.next_element()? {
                    out.push(b);
                }
                Ok(out)
            }
        }
        d.deserialize_byte_buf(Octets)
    }
}

/// `nav_msgs/msg/MapMetaData`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct MapMetaData {
    /// When the map was made.
    pub map_load_time: Time,
    /// Metres per cell.
    pub resolution: f32,
    /// Cells along x.
    pub width: u32,
    /// Cells along y.
    pub height: u32,
    /// Where the corner of cell (0, 0) lies in the map frame.
    pub origin: Pose,
}

/// `nav_msgs/msg/OccupancyGrid`: row-major from the origin's corner, rows along +y; each cell
/// 0 (free) to 100 (occupied), -1 unknown.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct OccupancyGrid {
    /// Stamp and the map's frame.
    pub header: Header,
    /// Size, resolution and origin.
    pub info: MapMetaData,
    /// The cells.
    pub data: Vec<i8>,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Stamp and the pose's frame.
    pub header: Header,
    /// The pose.
    pub pose: Pose,
}

/// `std_msgs/msg/ColorRGBA`, each 0 to 1.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ColorRgba {
    /// Red.
    pub r: f32,
    /// Green.
    pub g: f32,
    /// Blue.
    pub b: f32,
    /// Opacity.
    pub a: f32,
}

/// `builtin_interfaces/msg/Duration`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Duration {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

/// `sensor_msgs/msg/CompressedImage` (a marker's texture; ours are empty).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct CompressedImage {
    /// Stamp and frame.
    pub header: Header,
    /// `jpeg` or `png`.
    pub format: String,
    /// The encoded image.
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/UVCoordinate`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct UvCoordinate {
    /// Across the texture, 0 to 1.
    pub u: f32,
    /// Down the texture, 0 to 1.
    pub v: f32,
}

/// `visualization_msgs/msg/MeshFile` (an embedded mesh; ours are empty).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct MeshFile {
    /// Its name (for its extension).
    pub filename: String,
    /// The file.
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/Marker` as Jazzy defines it (with the texture and mesh fields).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Marker {
    /// Stamp and frame.
    pub header: Header,
    /// Namespace: with `id`, names the marker.
    pub ns: String,
    /// Its number in the namespace.
    pub id: i32,
    /// What shape ([`Marker::CYLINDER`], [`Marker::TEXT_VIEW_FACING`], ...).
    pub r#type: i32,
    /// Add, delete, delete all.
    pub action: i32,
    /// Where.
    pub pose: Pose,
    /// Size along x, y, z (m); a text's height is z.
    pub scale: [f64; 3],
    /// Colour.
    pub color: ColorRgba,
    /// How long it stays (zero: until replaced).
    pub lifetime: Duration,
    /// Whether it moves with its frame.
    pub frame_locked: bool,
    /// Points of a line or list marker.
    pub points: Vec<[f64; 3]>,
    /// Their colours.
    pub colors: Vec<ColorRgba>,
    /// A texture's URI.
    pub texture_resource: String,
    /// An embedded texture.
    pub texture: CompressedImage,
    /// Where each vertex lies in the texture.
    pub uv_coordinates: Vec<UvCoordinate>,
    /// A text marker's text.
    pub text: String,
    /// A mesh's URI.
    pub mesh_resource: String,
    /// An embedded mesh.
    pub mesh_file: MeshFile,
    /// Whether the mesh brings its own materials.
    pub mesh_use_embedded_materials: bool,
}

impl Marker {
    /// A cylinder along z.
    pub const CYLINDER: i32 = 3;
    /// A text that faces the viewer.
    pub const TEXT_VIEW_FACING: i32 = 9;
    /// Add or replace.
    pub const ADD: i32 = 0;
    /// Delete every marker (before the current set).
    pub const DELETEALL: i32 = 3;
}

/// `visualization_msgs/msg/MarkerArray`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct MarkerArray {
    /// The markers.
    pub markers: Vec<Marker>,
}

/// `sensor_msgs/msg/Imu`. An orientation covariance whose first element is -1 says there is
/// no orientation (REP 145).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Imu {
    /// Stamp and the IMU's frame.
    pub header: Header,
    /// Attitude as a quaternion (x, y, z, w).
    pub orientation: [f64; 4],
    /// Its covariance, row-major (rad²).
    pub orientation_covariance: [f64; 9],
    /// Turn rates about x, y, z (rad/s).
    pub angular_velocity: [f64; 3],
    /// Their covariance.
    pub angular_velocity_covariance: [f64; 9],
    /// Specific force along x, y, z (m/s²): gravity reads +9.8 along z at rest.
    pub linear_acceleration: [f64; 3],
    /// Its covariance.
    pub linear_acceleration_covariance: [f64; 9],
}

/// `sensor_msgs/msg/Image`: rows of `step` bytes, top row first.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Image {
    /// Stamp and the camera's optical frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel layout (`rgb8`, `bgr8`, `16UC1`, `32FC1` ...).
    pub encoding: String,
    /// Whether multi-byte values are big-endian.
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    /// The pixels.
    #[serde(with = "octets")]
    pub data: Vec<u8>,
}

/// `sensor_msgs/msg/RegionOfInterest`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RegionOfInterest {
    /// Leftmost column.
    pub x_offset: u32,
    /// Topmost row.
    pub y_offset: u32,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Whether the region is to be rectified.
    pub do_rectify: bool,
}

/// `sensor_msgs/msg/CameraInfo`: the intrinsics of the images of the same stamp.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct CameraInfo {
    /// Stamp and the camera's optical frame.
    pub header: Header,
    /// Rows of the images.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Distortion model (`plumb_bob` ...).
    pub distortion_model: String,
    /// Its coefficients.
    pub d: Vec<f64>,
    /// Intrinsic matrix, row-major: fx 0 cx / 0 fy cy / 0 0 1 (px).
    pub k: [f64; 9],
    /// Rectification rotation.
    pub r: [f64; 9],
    /// Projection matrix, row-major 3×4.
    pub p: [f64; 12],
    /// Binning along x.
    pub binning_x: u32,
    /// Binning along y.
    pub binning_y: u32,
    /// Region of interest.
    pub roi: RegionOfInterest,
}

/// `sensor_msgs/msg/JointState`: joints by name; the lists may be empty.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointState {
    /// Stamp.
    pub header: Header,
    /// The joints' names.
    pub name: Vec<String>,
    /// Their angles (rad) or positions (m).
    pub position: Vec<f64>,
    /// Their speeds.
    pub velocity: Vec<f64>,
    /// Their efforts.
    pub effort: Vec<f64>,
}

/// `sensor_msgs/msg/PointField`: one field of a cloud's points.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PointField {
    /// Its name (`x`, `rgb` ...).
    pub name: String,
    /// Its byte offset within a point.
    pub offset: u32,
    /// Its type (7: float32).
    pub datatype: u8,
    /// Values in it.
    pub count: u32,
}

/// `sensor_msgs/msg/PointCloud2`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PointCloud2 {
    /// Stamp and the cloud's frame.
    pub header: Header,
    /// Rows (1: unordered).
    pub height: u32,
    /// Points in a row.
    pub width: u32,
    /// What a point holds.
    pub fields: Vec<PointField>,
    /// Whether its values are big-endian.
    pub is_bigendian: bool,
    /// Bytes per point.
    pub point_step: u32,
    /// Bytes per row.
    pub row_step: u32,
    /// The points.
    #[serde(with = "octets")]
    pub data: Vec<u8>,
    /// Whether every point is finite.
    pub is_dense: bool,
}

/// `trajectory_msgs/msg/JointTrajectoryPoint`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointTrajectoryPoint {
    /// Joint positions (rad).
    pub positions: Vec<f64>,
    /// Joint speeds (may be empty).
    pub velocities: Vec<f64>,
    /// Joint accelerations (may be empty).
    pub accelerations: Vec<f64>,
    /// Joint efforts (may be empty).
    pub effort: Vec<f64>,
    /// When to be there, from the trajectory's start.
    pub time_from_start: Duration,
}

/// `trajectory_msgs/msg/JointTrajectory`: where to take named joints, and when.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointTrajectory {
    /// Stamp (zero: start now).
    pub header: Header,
    /// The joints, in the order of each point's values.
    pub joint_names: Vec<String>,
    /// The points to pass.
    pub points: Vec<JointTrajectoryPoint>,
}
