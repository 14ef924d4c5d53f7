//! The messages the agent publishes for the team's ROS 2 tools (RViz, Foxglove, Nav2), in their
//! serde forms, which `ros2-client` writes as CDR: field order *is* the wire format, so each
//! follows the public `.msg` definition (Jazzy's) line by line. The messages it also reads from
//! bags are in [`crate::sense::ros2::msgs`].

use crate::sense::ros2::msgs::{Header, Pose, Time};
use serde::{Deserialize, Serialize};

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
