//! The message catalogue: everything the agent and a station say to each other.
//!
//! The agent sends [`AgentMessage`]s, a station sends [`StationMessage`]s. Each message knows the
//! [`Lane`] it travels on, so the link can give control traffic priority over bulk data and send
//! what only matters while fresh (pose, telemetry) as datagrams.

use crate::geometry::{Point3, Pose2, Pose3};
use crate::keyframe::Keyframe;
use crate::tiles::{MapTile, TileKey};
use serde::{Deserialize, Serialize};

/// How a message travels, highest priority first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Lane {
    /// The control stream: bidirectional, reliable, ordered (handshake, commands, acks, state).
    Control,
    /// A datagram: unreliable, latest wins (pose, telemetry).
    Datagram,
    /// A unidirectional stream of landmarks and their edits.
    Landmarks,
    /// A unidirectional stream of map tiles, paths and planes.
    Map,
    /// A unidirectional stream of keyframes and their pose corrections.
    Keyframes,
}

/// What the agent sends.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum AgentMessage {
    /// The robot's pose estimate.
    Pose(PoseUpdate),
    /// Health and motion of the robot.
    Telemetry(Telemetry),
    /// The map's geometry (sent before any tile, and again if it changes).
    MapInfo(MapInfo),
    /// One map tile, whole.
    MapTile(MapTile),
    /// The robot's path so far (the SLAM estimate, decimated).
    Path(PathUpdate),
    /// A planned route (exploration's goal and the way to it).
    Plan(PlanUpdate),
    /// An RGB-D keyframe.
    Keyframe(Box<Keyframe>),
    /// New poses for keyframes already sent, after SLAM corrected the trajectory.
    KeyframePoses(KeyframePoses),
    /// Planar segments found in a keyframe's cloud.
    Planes(PlaneSet),
    /// A landmark (victim, hazard, point of interest), new or edited.
    Landmark(Landmark),
    /// A landmark was deleted.
    LandmarkRemoved {
        /// Its id.
        id: u64,
        /// The revision that removed it.
        revision: u64,
    },
    /// What the robot is doing on its own.
    Autonomy(AutonomyState),
    /// The Voronoi grid around the robot, for the overlay.
    LocalGrid(LocalGrid),
    /// Who holds control, and whether the e-stop is latched.
    Control(ControlState),
    /// Something the operator should know about.
    Event(Event),
    /// The answer to a command.
    Ack(Ack),
}

impl AgentMessage {
    /// The lane this message travels on.
    pub fn lane(&self) -> Lane {
        match self {
            Self::Pose(_) | Self::Telemetry(_) => Lane::Datagram,
            Self::MapInfo(_) | Self::MapTile(_) | Self::Path(_) | Self::Plan(_) => Lane::Map,
            Self::LocalGrid(_) => Lane::Map,
            Self::Planes(_) => Lane::Map,
            Self::Keyframe(_) | Self::KeyframePoses(_) => Lane::Keyframes,
            Self::Landmark(_) | Self::LandmarkRemoved { .. } => Lane::Landmarks,
            Self::Autonomy(_) | Self::Control(_) | Self::Event(_) | Self::Ack(_) => Lane::Control,
        }
    }
}

/// What a station sends (after its [`crate::handshake::Hello`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum StationMessage {
    /// A command; the agent answers every one with an [`Ack`] of the same sequence number.
    Command(Command),
    /// What the station holds, so the agent sends only the rest (also after a hiccup without a
    /// reconnection).
    Resync(Holdings),
}

impl StationMessage {
    /// The lane this message travels on: everything a station says is control.
    pub fn lane(&self) -> Lane {
        Lane::Control
    }
}

/// A command with its sequence number (strictly increasing per station connection).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Command {
    /// Sequence number: acks refer to it, and a teleop command older than the newest one seen is
    /// ignored.
    pub seq: u64,
    /// The command.
    pub body: CommandBody,
}

/// What a station can ask.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum CommandBody {
    /// Switch between teleop, autonomy and stopped.
    SetMode(Mode),
    /// Drive: valid until the deadman runs out, unless renewed.
    Teleop(Teleop),
    /// Latch the emergency stop.
    EStop,
    /// Release the emergency stop (the controlling station only).
    ReleaseEStop,
    /// Mark a new landmark.
    MarkLandmark(LandmarkMark),
    /// Edit or delete a landmark.
    EditLandmark(LandmarkEdit),
    /// Stop, take an RGB-D keyframe here, and go on.
    ScanHere,
    /// Take control of the robot (others then observe).
    TakeControl,
    /// Give control back.
    ReleaseControl,
}

impl CommandBody {
    /// Whether the command may also come as a datagram, ahead of the control stream: the
    /// e-stop (a copy of the one on the stream, resent until answered, so a lost packet never
    /// holds it back) and teleop (superseded by the next one, so a lost one is not waited for).
    /// The agent takes each sequence number once, whichever way it came.
    pub fn may_travel_as_datagram(&self) -> bool {
        matches!(self, CommandBody::EStop | CommandBody::Teleop(_))
    }
}

/// Who drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Mode {
    /// The operator drives with teleop commands.
    Teleop,
    /// The robot explores on its own with this strategy.
    Autonomy(Strategy),
    /// Standing still.
    Stopped,
}

/// How the robot explores on its own.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Strategy {
    /// Towards the frontier, along the Voronoi graph of the free space.
    Frontier,
    /// Keep a wall on the left.
    WallFollowLeft,
    /// Keep a wall on the right.
    WallFollowRight,
    /// To the unsearched place worth most for the way there, place after place.
    Search,
}

/// A velocity command in the robot frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Teleop {
    /// Forward speed (m/s).
    pub linear: f64,
    /// Turn rate (rad/s, counter-clockwise).
    pub angular: f64,
}

/// The agent's answer to a command.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ack {
    /// The command's sequence number.
    pub seq: u64,
    /// Done, or why not.
    pub result: AckResult,
}

/// Whether a command was carried out.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum AckResult {
    /// Carried out.
    Done,
    /// Refused, with the reason for the operator (e.g. "another station holds control").
    Refused(String),
}

/// The robot's pose estimate at a time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseUpdate {
    /// Increases with every pose sent: a datagram older than the last one shown is dropped.
    pub seq: u64,
    /// Time of the estimate (s, robot clock).
    pub stamp: f64,
    /// The estimate in the map frame.
    pub pose: Pose2,
    /// Its covariance, row-major over (x, y, θ).
    pub covariance: [f64; 9],
    /// The sender's wall clock when it was sent (s since the UNIX epoch): the link's latency.
    pub sent_wall_time: f64,
}

/// Health and motion of the robot.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Telemetry {
    /// Increases with every telemetry sent.
    pub seq: u64,
    /// Time (s, robot clock).
    pub stamp: f64,
    /// The velocity the robot is commanded now, after the safety layer (m/s, rad/s).
    pub commanded: Teleop,
    /// Nearest obstacle the laser sees (m), if any.
    pub nearest_obstacle: Option<f64>,
    /// The safety layer is holding the robot.
    pub safety_stop: bool,
    /// Battery charge, 0 to 1, when known.
    pub battery: Option<f64>,
    /// Real-time factor of the SLAM stage (1 = keeping up).
    pub slam_real_time_factor: f64,
    /// Body roll and pitch (rad).
    pub roll_pitch: [f64; 2],
}

/// The map's geometry and what it holds, sent after each round of tiles on the map stream:
/// a station that has applied every tile before it holds exactly this map.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapInfo {
    /// Cell side (m).
    pub resolution: f64,
    /// Cells per tile side.
    pub tile_side: u32,
    /// Tiles in the map.
    pub tiles: u32,
    /// [`crate::tiles::map_hash`] of the agent's map.
    pub map_hash: u64,
}

/// The robot's path.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PathUpdate {
    /// Time of the newest pose (s).
    pub stamp: f64,
    /// Poses, oldest first, with their times (s).
    pub poses: Vec<(f64, Pose2)>,
}

/// A route the robot plans to take.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanUpdate {
    /// Time of planning (s).
    pub stamp: f64,
    /// The goal, if any.
    pub goal: Option<Pose2>,
    /// Waypoints in the map frame (m).
    pub waypoints: Vec<[f64; 2]>,
}

/// New poses for keyframes already sent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct KeyframePoses {
    /// Keyframe id and its camera pose in the map frame.
    pub poses: Vec<(u64, Pose3)>,
}

/// Planar segments of one keyframe's cloud.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlaneSet {
    /// The keyframe they come from.
    pub keyframe: u64,
    /// The planes.
    pub planes: Vec<Plane>,
}

/// One planar segment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plane {
    /// Unit normal in the map frame.
    pub normal: [f64; 3],
    /// Offset: points p of the plane satisfy normal · p = offset (m).
    pub offset: f64,
    /// Its outline, in the map frame, in order.
    pub outline: Vec<Point3>,
    /// Mean colour (RGB).
    pub colour: [u8; 3],
    /// Points supporting it.
    pub points: u32,
    /// What it is.
    pub label: PlaneLabel,
    /// A ramp's slope (rad), or a step's height above the floor (m).
    pub measure: Option<f64>,
}

/// What a plane is, judged with gravity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlaneLabel {
    /// The floor the robot drives on.
    Floor,
    /// A wall.
    Wall,
    /// A table top or another horizontal surface too high to be a step.
    Horizontal,
    /// A step: a horizontal surface a robot could climb, or a riser of a staircase.
    Step,
    /// A ramp.
    Ramp,
    /// The side of a box or another object on the floor.
    BoxSide,
    /// Anything else.
    Other,
}

impl PlaneLabel {
    /// Every label, for tallies.
    pub const ALL: [PlaneLabel; 7] = [
        Self::Floor,
        Self::Wall,
        Self::Horizontal,
        Self::Step,
        Self::Ramp,
        Self::BoxSide,
        Self::Other,
    ];

    /// The colour it is drawn in, the same in the station and in exported meshes.
    pub fn colour(self) -> [u8; 3] {
        match self {
            Self::Floor => [90, 160, 90],
            Self::Wall => [200, 190, 170],
            Self::Horizontal => [70, 120, 220],
            Self::Step => [240, 170, 30],
            Self::Ramp => [220, 60, 200],
            Self::BoxSide => [200, 80, 60],
            Self::Other => [130, 130, 130],
        }
    }

    /// The label's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Floor => "floor",
            Self::Wall => "wall",
            Self::Horizontal => "horizontal",
            Self::Step => "step",
            Self::Ramp => "ramp",
            Self::BoxSide => "box_side",
            Self::Other => "other",
        }
    }
}

/// What a landmark is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum LandmarkKind {
    /// A victim.
    Victim,
    /// A hazard (fire, gas, unstable structure).
    Hazard,
    /// Anything else worth coming back to.
    PointOfInterest,
}

/// A victim's state as the operator judges it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum VictimState {
    /// Not judged yet.
    Unknown,
    /// Conscious and responsive.
    Conscious,
    /// Unconscious.
    Unconscious,
    /// Dead.
    Deceased,
}

/// A landmark as the agent holds it (it moves with the map when SLAM corrects it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Landmark {
    /// Unique id, given by the agent.
    pub id: u64,
    /// Increases with every change.
    pub revision: u64,
    /// What it is.
    pub kind: LandmarkKind,
    /// Where, in the map frame.
    pub position: Point3,
    /// Victim state, for victims.
    pub victim_state: VictimState,
    /// The operator's note.
    pub note: String,
    /// Which station (or "agent") made the last change.
    pub author: String,
    /// When it was first marked (s, robot clock).
    pub created: f64,
    /// Keyframes that show it: their image and cloud are its evidence.
    pub evidence: Vec<u64>,
}

/// A station marks a new landmark.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LandmarkMark {
    /// What it is.
    pub kind: LandmarkKind,
    /// Where, in the map frame.
    pub position: Point3,
    /// Victim state, for victims.
    pub victim_state: VictimState,
    /// The operator's note.
    pub note: String,
}

/// A station edits a landmark.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LandmarkEdit {
    /// The landmark.
    pub id: u64,
    /// The revision the station saw: an edit of an older revision is refused, so two operators
    /// never overwrite each other unknowingly.
    pub base_revision: u64,
    /// The change.
    pub change: LandmarkChange,
}

/// One change to a landmark.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum LandmarkChange {
    /// Move it.
    Move(Point3),
    /// Set the victim state.
    VictimState(VictimState),
    /// Replace the note.
    Note(String),
    /// Change what it is.
    Kind(LandmarkKind),
    /// Delete it.
    Remove,
}

/// What the autonomy is doing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AutonomyState {
    /// Robot time (s).
    pub stamp: f64,
    /// The mode in force.
    pub mode: Mode,
    /// What it is doing, in words ("following the left wall", "escaping a loop").
    pub activity: String,
    /// Its goal, if any.
    pub goal: Option<Pose2>,
    /// The waypoint it is driving to now (m, map frame).
    pub waypoint: Option<[f64; 2]>,
    /// The area searched so far: seen from within the search range (m²).
    pub searched_area: f64,
    /// Loops detected and escaped so far.
    pub loop_escapes: u64,
}

/// The Voronoi grid around the robot, for the operator's overlay: its skeleton cells.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LocalGrid {
    /// Robot time (s).
    pub stamp: f64,
    /// Cell side (m); cell (i, j) spans [i·r, (i+1)·r) × [j·r, (j+1)·r) in the map frame.
    pub resolution: f64,
    /// Skeleton cells (the lines the robot follows).
    pub skeleton: Vec<[i32; 2]>,
}

/// Who holds control.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControlState {
    /// The name of the station in control, if any.
    pub controller: Option<String>,
    /// Whether the receiving station is the one in control.
    pub you_control: bool,
    /// The emergency stop is latched.
    pub estop_latched: bool,
    /// The mode in force.
    pub mode: Mode,
    /// Whether the robot has a base to drive; false: a laser carried by hand or pushed, which
    /// maps only and refuses teleop and autonomy.
    pub has_base: bool,
}

/// How much an event matters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Severity {
    /// For the log.
    Info,
    /// The operator should look.
    Warning,
    /// Something failed; the robot has stopped or will.
    Error,
}

/// Something the operator should know about.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// When (s, robot clock).
    pub stamp: f64,
    /// How much it matters.
    pub severity: Severity,
    /// What happened, in words.
    pub text: String,
}

/// What a station already holds.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Holdings {
    /// Tiles with the hash of the content held.
    pub tiles: Vec<(TileKey, u64)>,
    /// Keyframe ids held.
    pub keyframes: Vec<u64>,
    /// Landmarks with the revision held.
    pub landmarks: Vec<(u64, u64)>,
}
