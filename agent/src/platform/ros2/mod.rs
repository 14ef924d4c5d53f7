//! A ROS 2 robot behind the seam: its laser's `sensor_msgs/LaserScan` and, where it has them,
//! wheel odometry (`nav_msgs/Odometry`), an IMU (`sensor_msgs/Imu`) and an RGB-D camera (colour
//! and registered depth `sensor_msgs/Image`, `sensor_msgs/CameraInfo`, the arm's
//! `sensor_msgs/JointState`) come in over DDS (taken best effort, as REP 2003 asks of a
//! subscriber to sensor data) and are merged in time order like any device's readings; the
//! loop's velocity commands go out on `cmd_vel` (`geometry_msgs/Twist`, or `TwistStamped` as
//! Jazzy's Nav2 sends them) and its arm's aim as a `trajectory_msgs/JointTrajectory`. What the
//! robot builds goes out for the team's tools: the map, `/tf`, the pose, the landmarks'
//! markers and each keyframe's cloud. The loop does not know the robot is a ROS 2 one.
//!
//! What the robot's side gets wrong is counted by name and told the operators, never a panic:
//! a scan whose ranges do not match its angles or whose geometry is unusable, an image whose
//! size does not match its encoding, a message that does not decode as its type, stamps from
//! another clock (placed by the offset between that clock and ours instead), a publisher of
//! another type under a topic read. A topic that goes quiet is noticed by the merger as a
//! laser's is.

pub mod camera;
pub mod mounts;
pub mod readings;

use super::merge::{LASER_STALE_AFTER, Merger, Notice, SourceSender};
use super::{CommandError, Platform, PlatformError, PlatformEvent, Shown};
use crate::geom::Pose2;
use crate::robot::{LaserPlacement, Limits, RobotDescription, Ros2Names, Timeouts};
use crate::ros2_node::{
    KEYFRAMES, MAP, RELIABLE, Ros2Error, Ros2Node, SENSOR_DATA, STATIC_TRANSFORMS, TypeWatch,
    convert, msgs as out,
};
use crate::sense::ros2::{laser_log, msgs};
use crate::sense::{SensorEvent, Twist};
use camera::{CameraStream, Part};
use proto::messages::Severity;
use ros2_client::{Publisher, Subscription};
use serde::de::DeserializeOwned;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// The longest the merger holds a reading for the other topics (see `devices::MAX_WAIT`).
const MAX_WAIT: Duration = Duration::from_millis(100);

/// How often a subscription's thread looks for messages: a few milliseconds' delay on a 40 Hz
/// laser, and a thread that can be stopped (a blocking take could not).
const POLL: Duration = Duration::from_millis(2);

/// Stamps this far from the time a message arrived (s) are taken to be of another clock (a
/// robot whose clock is not synchronised with ours, or simulated time).
pub const OTHER_CLOCK: f64 = 1.0;

/// The same bad input is told the operators at most this often.
const BAD_TOLD_EVERY: Duration = Duration::from_secs(2);

/// How often the latest non-zero command is sent again: a base's command watchdog (0.5 s on
/// many) must not stop a robot the loop is still driving.
const REPEAT_EVERY: f64 = 0.1;

/// A stop is sent again for this long (s), then nothing, so that the agent does not fight
/// another node (a joystick) that drives the robot while the agent holds it still.
const STOP_REPEATED_FOR: f64 = 0.5;

/// The loop must have asked for an event this recently (s) for its last command to be sent
/// again: a loop that hangs leaves the robot to its base's watchdog, not driving on.
const LOOP_ALIVE: f64 = 0.3;

/// The topics of a ROS 2 robot (`[ros2]` of the robot's settings, or the `serve --ros2` flags).
#[derive(Clone, Debug, PartialEq)]
pub struct Ros2Topics {
    /// The laser's scans.
    pub scan: String,
    /// Wheel odometry (None: the robot has none, and the tracker goes by the scans alone).
    pub odom: Option<String>,
    /// Velocity commands to the base.
    pub cmd_vel: String,
    /// Commands as `geometry_msgs/TwistStamped` rather than `Twist`.
    pub twist_stamped: bool,
    /// The map out (`nav_msgs/OccupancyGrid`, transient local).
    pub map: String,
    /// The robot's pose in the map out (`geometry_msgs/PoseStamped`).
    pub pose: String,
    /// Landmarks (victims, hazards, points of interest) out (`visualization_msgs/MarkerArray`,
    /// transient local).
    pub landmarks: String,
    /// Transforms out (`tf2_msgs/TFMessage`): map→odom, or map→base_link with no odometry.
    pub tf: String,
    /// Each keyframe's coloured cloud out, in the map frame (`sensor_msgs/PointCloud2`,
    /// transient local).
    pub keyframes: String,
    /// The IMU (`sensor_msgs/Imu`), if it is read.
    pub imu: Option<String>,
    /// The RGB-D camera (colour and registered depth `sensor_msgs/Image`, and
    /// `sensor_msgs/CameraInfo`), if it is read.
    pub camera: Option<CameraTopics>,
    /// The arm's joint states (`sensor_msgs/JointState`), if they are read.
    pub joint_states: Option<String>,
    /// The arm's four joints' names there, base to wrist (None: the first four positions).
    pub arm_joints: Option<[String; 4]>,
    /// Where the arm is aimed (`trajectory_msgs/JointTrajectory`), if it is.
    pub arm_command: Option<String>,
}

/// The topics of an RGB-D camera.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraTopics {
    /// Colour images.
    pub color: String,
    /// Depth images registered to colour.
    pub depth: String,
    /// The colour camera's intrinsics.
    pub info: String,
}

impl Default for CameraTopics {
    /// The names the RealSense and Orbbec drivers give them.
    fn default() -> Self {
        Self {
            color: "camera/color/image_raw".into(),
            depth: "camera/aligned_depth_to_color/image_raw".into(),
            info: "camera/color/camera_info".into(),
        }
    }
}

impl Default for Ros2Topics {
    fn default() -> Self {
        Self {
            scan: "scan".into(),
            odom: Some("odom".into()),
            cmd_vel: "cmd_vel".into(),
            twist_stamped: false,
            map: "map".into(),
            pose: "pose".into(),
            landmarks: "landmarks".into(),
            tf: "/tf".into(),
            keyframes: "keyframes".into(),
            imu: None,
            camera: None,
            joint_states: None,
            arm_joints: None,
            arm_command: None,
        }
    }
}

impl Ros2Topics {
    /// These topics with what `body` carries read at the usual names where nothing is named
    /// yet: a camera's (RealSense's names), an arm's joint states and its trajectory command.
    pub fn for_body(mut self, body: &RobotDescription) -> Self {
        if body.has_camera() && self.camera.is_none() {
            self.camera = Some(CameraTopics::default());
        }
        if body.arm.is_some() {
            self.joint_states
                .get_or_insert_with(|| "joint_states".into());
            self.arm_command
                .get_or_insert_with(|| "arm_controller/joint_trajectory".into());
        }
        self
    }

    /// These topics with those `names` gives renamed (`"none"`: not there, for odometry, the
    /// IMU, the camera, the joint states and the arm's command).
    pub fn named(mut self, names: &Ros2Names) -> Self {
        let set = |topic: &mut String, name: &Option<String>| {
            if let Some(name) = name {
                topic.clone_from(name);
            }
        };
        set(&mut self.scan, &names.scan);
        set(&mut self.cmd_vel, &names.cmd_vel);
        set(&mut self.map, &names.map);
        set(&mut self.pose, &names.pose);
        set(&mut self.landmarks, &names.landmarks);
        set(&mut self.tf, &names.tf);
        set(&mut self.keyframes, &names.keyframes);
        let optional = |topic: &mut Option<String>, name: &Option<String>| {
            if let Some(name) = name {
                *topic = (name != "none").then(|| name.clone());
            }
        };
        optional(&mut self.odom, &names.odom);
        optional(&mut self.imu, &names.imu);
        optional(&mut self.joint_states, &names.joint_states);
        optional(&mut self.arm_command, &names.arm_command);
        if names.arm_joints.is_some() {
            self.arm_joints.clone_from(&names.arm_joints);
        }
        // The camera's three are one: any named opens it, "none" for colour closes it.
        if names.color.as_deref() == Some("none") {
            self.camera = None;
        } else if names.color.is_some() || names.depth.is_some() || names.camera_info.is_some() {
            let mut camera = self.camera.take().unwrap_or_default();
            set(&mut camera.color, &names.color);
            set(&mut camera.depth, &names.depth);
            set(&mut camera.info, &names.camera_info);
            self.camera = Some(camera);
        }
        if let Some(stamped) = names.twist_stamped {
            self.twist_stamped = stamped;
        }
        self
    }
}

/// Where the robot is on the ROS 2 graph.
#[derive(Clone, Debug, PartialEq)]
pub struct Ros2Config {
    /// Its namespace (`/`, `/robot1`): relative topic names are in it.
    pub namespace: String,
    /// The DDS domain.
    pub domain_id: u16,
    /// Its topics.
    pub topics: Ros2Topics,
}

/// Bad input from the robot's side, counted by what was wrong and where.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BadInput {
    /// (topic, what was wrong) → how many.
    pub counts: BTreeMap<(String, String), u64>,
}

impl BadInput {
    /// All of them.
    pub fn total(&self) -> u64 {
        self.counts.values().sum()
    }
}

/// Places the robot's stamps on our clock. A robot's stamps are the robot's clock: where it is
/// ours (within [`OTHER_CLOCK`] of arrival), a stamp is used as it is; where it is not, every
/// topic's stamps are moved by one offset, the least delay from stamp to arrival seen on any of
/// them, so that readings keep their order and spacing (one clock for them all, as in a bag).
#[derive(Clone, Debug, Default)]
pub struct StampClock {
    /// Our clock minus the robot's, once its stamps were found to be of another clock.
    offset: Option<f64>,
}

impl StampClock {
    /// A message stamped `stamp` (s, the robot's clock) arrived at `arrived` (s, ours): its time
    /// on our clock, and whether its stamp was of another clock. A stamp of zero or less (a
    /// driver that never set it) is taken as the arrival time.
    pub fn place(&mut self, stamp: f64, arrived: f64) -> (f64, bool) {
        if !stamp.is_finite() || stamp <= 0.0 {
            return (arrived, true);
        }
        let delay = arrived - stamp;
        if self.offset.is_none() && delay.abs() <= OTHER_CLOCK {
            return (stamp, false);
        }
        let offset = self.offset.map_or(delay, |o| o.min(delay));
        self.offset = Some(offset);
        (stamp + offset, true)
    }

    /// A time on our clock (s) back on the robot's, as its stamps are: what the agent
    /// publishes is stamped so, that the robot's tools line it up with its own data.
    pub fn unplace(&self, time: f64) -> f64 {
        time - self.offset.unwrap_or(0.0)
    }
}

/// The robot's own odometry of the last few seconds, to give `/tf` the map→odom transform at a
/// scan's time: the frames it names, and its poses by time (our clock, s).
#[derive(Clone, Debug, Default)]
pub struct OdometryTrail {
    /// The odometry's frame and the body's (`odom`, `base_link`), from its messages.
    pub frames: Option<(String, String)>,
    poses: std::collections::VecDeque<(f64, Pose2)>,
}

/// How much odometry the trail keeps (s): more than a scan takes to reach the loop.
const TRAIL: f64 = 2.0;

/// The odometry at a time this far (s) past its newest reading is taken to be that reading (a
/// robot standing, or a reading on its way).
const TRAIL_AHEAD: f64 = 0.2;

impl OdometryTrail {
    /// Adds a reading at `time` (in time order; an older one is dropped).
    pub fn push(&mut self, time: f64, pose: Pose2) {
        if self.poses.back().is_some_and(|(t, _)| *t >= time) {
            return;
        }
        self.poses.push_back((time, pose));
        while self.poses.front().is_some_and(|(t, _)| time - t > TRAIL) {
            self.poses.pop_front();
        }
    }

    /// The odometry pose at `time`, between the readings around it; None outside what the
    /// trail holds (beyond [`TRAIL_AHEAD`] of its newest).
    pub fn at(&self, time: f64) -> Option<Pose2> {
        let after = self.poses.iter().position(|(t, _)| *t >= time);
        match after {
            Some(0) => {
                let (t, p) = self.poses[0];
                (t == time).then_some(p)
            }
            Some(i) => {
                let ((t0, p0), (t1, p1)) = (self.poses[i - 1], self.poses[i]);
                Some(p0.blend(&p1, (time - t0) / (t1 - t0)))
            }
            None => self
                .poses
                .back()
                .filter(|(t, _)| time - t <= TRAIL_AHEAD)
                .map(|(_, p)| *p),
        }
    }
}

/// Why a scan cannot be used, if it cannot: its geometry, or ranges that do not match its
/// angles (`angle_max` must be `angle_min` plus a step per beam after the first, within half
/// a step).
pub fn scan_fault(m: &msgs::LaserScan) -> Option<&'static str> {
    if !laser_log::usable(m) {
        return Some("unusable geometry (no angle step, or no range window)");
    }
    let n = m.ranges.len();
    let span = f64::from(m.angle_max) - f64::from(m.angle_min);
    let expected = f64::from(m.angle_increment) * (n - 1) as f64;
    if (span - expected).abs() > 0.5 * f64::from(m.angle_increment).abs() {
        return Some("ranges that do not match its angles");
    }
    None
}

/// What the command thread sends now, if anything: a new command at once; the latest again
/// every [`REPEAT_EVERY`] while it drives and the loop is alive (it last asked for an event at
/// `loop_seen`); a stop for [`STOP_REPEATED_FOR`] after it was set, or after the loop went quiet
/// while a drive command stood. `latest` is the command and when it was set, `last_sent` what
/// went out last and when.
pub fn command_due(
    latest: (Twist, f64),
    loop_seen: f64,
    last_sent: Option<(Twist, f64)>,
    now: f64,
) -> Option<Twist> {
    let (twist, set_at) = latest;
    // What the base should do now, and since when: drive only while the loop lives, rather than
    // on a hung loop's last word.
    let (wanted, since) = if twist != Twist::ZERO && now - loop_seen > LOOP_ALIVE {
        (Twist::ZERO, loop_seen + LOOP_ALIVE)
    } else {
        (twist, set_at)
    };
    if wanted == Twist::ZERO && now - since > STOP_REPEATED_FOR {
        return None;
    }
    match last_sent {
        Some((sent, at)) if sent == wanted && now - at < REPEAT_EVERY => None,
        _ => Some(wanted),
    }
}

/// What the command thread and the platform share.
struct Commands {
    latest: (Twist, f64),
    loop_seen: f64,
}

/// The publisher of velocity commands, of whichever type the base takes.
enum CommandPublisher {
    Twist(Publisher<msgs::Twist>),
    Stamped(Publisher<msgs::TwistStamped>),
}

impl CommandPublisher {
    fn send(&self, twist: Twist, epoch: f64, now: f64) -> Result<(), String> {
        let body = msgs::Twist {
            linear: [twist.linear, 0.0, 0.0],
            angular: [0.0, 0.0, twist.angular],
        };
        match self {
            Self::Twist(p) => p.publish(body).map_err(|e| e.to_string()),
            Self::Stamped(p) => p
                .publish(msgs::TwistStamped {
                    header: msgs::Header {
                        stamp: convert::stamp(epoch + now),
                        frame_id: "base_link".into(),
                    },
                    twist: body,
                })
                .map_err(|e| e.to_string()),
        }
    }
}

/// The robot's body as a ROS 2 robot shows it to the agent when no `robot.toml` says more: a
/// base, its laser at `base_link` (the scans' own frame), a footprint and limits of a small
/// research robot (TurtleBot class), the laser silent too long after half a second.
pub fn default_description() -> RobotDescription {
    RobotDescription {
        name: "ROS 2 robot".into(),
        footprint_radius: 0.25,
        control_period: 0.05,
        has_base: true,
        laser: LaserPlacement {
            x: 0.0,
            y: 0.0,
            z: 0.2,
            yaw: 0.0,
        },
        limits: Limits {
            max_linear: 0.5,
            max_angular: 1.5,
        },
        timeouts: Timeouts {
            laser: 0.5,
            imu: 1.0,
        },
        arm: None,
        camera: None,
        ros2: None,
    }
}

/// The frame of the map the agent builds.
pub const MAP_FRAME: &str = "map";

/// The body's frame where the robot has no odometry to name it.
pub const BASE_FRAME: &str = "base_link";

/// What the agent publishes for the team's ROS 2 tools.
struct Outputs {
    map: Publisher<out::OccupancyGrid>,
    pose: Publisher<out::PoseStamped>,
    landmarks: Publisher<out::MarkerArray>,
    tf: Publisher<msgs::TfMessage>,
    keyframes: Publisher<out::PointCloud2>,
    /// The arm's trajectory command, where the body has an arm and it is aimed.
    arm: Option<Publisher<out::JointTrajectory>>,
    /// Whether the robot has odometry (`/tf` then gives map→odom, else map→base_link).
    with_odometry: bool,
    topics: Ros2Topics,
}

/// What the subscription threads share.
#[derive(Clone)]
struct Shared {
    origin: Instant,
    epoch: f64,
    clock: Arc<Mutex<StampClock>>,
    bad: Arc<Mutex<BadInput>>,
    told: Arc<Mutex<BTreeMap<(String, String), Instant>>>,
    notices: Sender<Notice>,
    stop: Arc<AtomicBool>,
    odometry: Arc<Mutex<OdometryTrail>>,
    /// The laser's frame, as its first scan names it.
    laser_frame: Arc<Mutex<Option<String>>>,
}

impl Shared {
    fn now(&self) -> f64 {
        self.origin.elapsed().as_secs_f64()
    }

    /// Counts bad input on `topic`, telling the operators (at most every [`BAD_TOLD_EVERY`]).
    fn bad(&self, source: &'static str, topic: &str, what: &str) {
        let key = (topic.to_string(), what.to_string());
        let count = {
            let mut bad = self.bad.lock().unwrap_or_else(|p| p.into_inner());
            let count = bad.counts.entry(key.clone()).or_default();
            *count += 1;
            *count
        };
        let mut told = self.told.lock().unwrap_or_else(|p| p.into_inner());
        let now = Instant::now();
        if told.get(&key).is_some_and(|t| now - *t < BAD_TOLD_EVERY) {
            return;
        }
        told.insert(key, now);
        let _ = self.notices.send(Notice {
            source,
            severity: Severity::Warning,
            text: format!("{topic}: {what} ({count} so far)"),
        });
    }

    /// The time on our clock of a message stamped `stamp` on `topic`.
    fn place(&self, source: &'static str, topic: &str, stamp: &msgs::Time) -> f64 {
        let arrived = self.now();
        let robot = stamp.seconds() - self.epoch;
        let (time, other) = self
            .clock
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .place(robot, arrived);
        if other {
            self.bad(
                source,
                topic,
                "stamps from another clock, placed by its offset",
            );
        }
        // Never in the future: a reading cannot be later than its arrival.
        time.min(arrived)
    }
}

/// A ROS 2 robot's laser, odometry and base.
pub struct Ros2Platform {
    description: RobotDescription,
    merger: Merger,
    shared: Shared,
    commands: Arc<Mutex<Commands>>,
    /// The command thread, joined on drop so that its last stop goes out. The subscriptions'
    /// threads end on the stop flag (or when the merger is gone) and are not waited for: one
    /// may be blocked on the merger's full queue until the merger is dropped.
    commander: Option<JoinHandle<()>>,
    outputs: Outputs,
    /// The camera's stream, where it is read: asked for a frame by [`Platform::request_rgbd`].
    camera: Option<Arc<Mutex<CameraStream>>>,
    /// Last: the node outlives its subscriptions' threads.
    _node: Ros2Node,
}

impl Ros2Platform {
    /// Joins the ROS 2 graph as `config` says, the body `description` (else
    /// [`default_description`]).
    pub fn open(
        config: &Ros2Config,
        description: Option<RobotDescription>,
    ) -> Result<Self, Ros2Error> {
        let description = description.unwrap_or_else(default_description);
        let mut node = Ros2Node::open("rescue_agent", &config.namespace, config.domain_id)?;
        let origin = Instant::now();
        let epoch = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64());
        // The loop steps at least this often with every topic silent, so that a station's
        // lost deadman is seen soon and the stop goes out.
        let idle = Duration::from_secs_f64(description.control_period.clamp(0.02, 0.05));
        let mut merger = Merger::with_origin(MAX_WAIT, origin).idle_after(idle);
        let shared = Shared {
            origin,
            epoch,
            clock: Arc::default(),
            bad: Arc::default(),
            told: Arc::default(),
            notices: merger.notices(),
            stop: Arc::default(),
            odometry: Arc::default(),
            laser_frame: Arc::default(),
        };
        let topics = &config.topics;
        let scans: Subscription<msgs::LaserScan> =
            node.subscription(&topics.scan, "sensor_msgs", "LaserScan", &SENSOR_DATA)?;
        let sender = merger.add_live_source(
            "laser",
            Duration::from_secs_f64(description.timeouts.laser),
            LASER_STALE_AFTER,
        );
        let topic = topics.scan.clone();
        listen(
            scans,
            "laser",
            topic,
            sender,
            shared.clone(),
            |m, s, topic| {
                if let Some(fault) = scan_fault(&m) {
                    s.bad("laser", topic, fault);
                    return None;
                }
                let time = s.place("laser", topic, &m.header.stamp);
                let mut frame = s.laser_frame.lock().unwrap_or_else(|p| p.into_inner());
                if frame.is_none() {
                    *frame = Some(m.header.frame_id.clone());
                }
                drop(frame);
                Some(SensorEvent::Laser(laser_log::scan(&m, time, false)))
            },
        )?;
        if let Some(odom) = &topics.odom {
            let readings: Subscription<msgs::Odometry> =
                node.subscription(odom, "nav_msgs", "Odometry", &SENSOR_DATA)?;
            // As quiet as the laser may be: the tracker leans on it as on the scans.
            let sender = merger.add_source(
                "odometry",
                Duration::from_secs_f64(description.timeouts.laser),
            );
            listen(
                readings,
                "odometry",
                odom.clone(),
                sender,
                shared.clone(),
                |m, s, topic| {
                    let o = &m.pose.pose;
                    if !(o
                        .position
                        .iter()
                        .chain(&o.orientation)
                        .all(|v| v.is_finite()))
                    {
                        s.bad("odometry", topic, "a pose that is not finite");
                        return None;
                    }
                    let time = s.place("odometry", topic, &m.header.stamp);
                    let reading = laser_log::odometry(&m, time);
                    let mut trail = s.odometry.lock().unwrap_or_else(|p| p.into_inner());
                    if trail.frames.is_none() {
                        trail.frames = Some((m.header.frame_id.clone(), m.child_frame_id.clone()));
                    }
                    trail.push(time, reading.pose);
                    Some(SensorEvent::Odometry(reading))
                },
            )?;
        }
        if let Some(imu) = &topics.imu {
            let readings: Subscription<out::Imu> =
                node.subscription(imu, "sensor_msgs", "Imu", &SENSOR_DATA)?;
            let sender =
                merger.add_source("imu", Duration::from_secs_f64(description.timeouts.imu));
            listen(
                readings,
                "imu",
                imu.clone(),
                sender,
                shared.clone(),
                |m, s, topic| {
                    let time = s.place("imu", topic, &m.header.stamp);
                    match readings::imu(&m, time) {
                        Ok(reading) => Some(SensorEvent::Imu(reading)),
                        Err(why) => {
                            s.bad("imu", topic, &why);
                            None
                        }
                    }
                },
            )?;
        }
        let camera = match &topics.camera {
            Some(camera_topics) => {
                let rest = description.arm.as_ref().map_or([0.0; 4], |a| a.rest);
                let stream = Arc::new(Mutex::new(CameraStream::new(
                    topics.joint_states.is_some(),
                    rest,
                )));
                let subscriptions = CameraSubscriptions {
                    colour: node.subscription(
                        &camera_topics.color,
                        "sensor_msgs",
                        "Image",
                        &SENSOR_DATA,
                    )?,
                    depth: node.subscription(
                        &camera_topics.depth,
                        "sensor_msgs",
                        "Image",
                        &SENSOR_DATA,
                    )?,
                    info: node.subscription(
                        &camera_topics.info,
                        "sensor_msgs",
                        "CameraInfo",
                        &SENSOR_DATA,
                    )?,
                    joints: topics
                        .joint_states
                        .as_ref()
                        .map(|t| node.subscription(t, "sensor_msgs", "JointState", &SENSOR_DATA))
                        .transpose()?,
                };
                // Frames come a second apart unasked: quiet after a few of them missed.
                let sender = merger.add_occasional_source(
                    "rgbd",
                    Duration::from_secs_f64(3.0 * camera::FRAME_EVERY),
                );
                watch_camera(
                    subscriptions,
                    CameraNames {
                        topics: camera_topics.clone(),
                        joints: topics.joint_states.clone().unwrap_or_default(),
                        arm_joints: topics.arm_joints.clone(),
                    },
                    Arc::clone(&stream),
                    sender,
                    shared.clone(),
                )?;
                Some(stream)
            }
            None => None,
        };
        let arm_command = match (&topics.arm_command, &description.arm) {
            (Some(topic), Some(_)) => {
                Some(node.publisher(topic, "trajectory_msgs", "JointTrajectory", &RELIABLE)?)
            }
            _ => None,
        };
        let statics =
            node.subscription("/tf_static", "tf2_msgs", "TFMessage", &STATIC_TRANSFORMS)?;
        watch_mount(statics, description.laser, shared.clone())?;
        watch_types(node.type_watch(), shared.clone())?;
        let publisher = if topics.twist_stamped {
            CommandPublisher::Stamped(node.publisher(
                &topics.cmd_vel,
                "geometry_msgs",
                "TwistStamped",
                &RELIABLE,
            )?)
        } else {
            CommandPublisher::Twist(node.publisher(
                &topics.cmd_vel,
                "geometry_msgs",
                "Twist",
                &RELIABLE,
            )?)
        };
        let commands = Arc::new(Mutex::new(Commands {
            latest: (Twist::ZERO, 0.0),
            loop_seen: 0.0,
        }));
        let commander = description
            .has_base
            .then(|| {
                send_commands(
                    publisher,
                    Arc::clone(&commands),
                    shared.clone(),
                    topics.cmd_vel.clone(),
                )
            })
            .transpose()?;
        let outputs = Outputs {
            map: node.publisher(&topics.map, "nav_msgs", "OccupancyGrid", &MAP)?,
            pose: node.publisher(&topics.pose, "geometry_msgs", "PoseStamped", &RELIABLE)?,
            landmarks: node.publisher(
                &topics.landmarks,
                "visualization_msgs",
                "MarkerArray",
                &MAP,
            )?,
            tf: node.publisher(&topics.tf, "tf2_msgs", "TFMessage", &RELIABLE)?,
            keyframes: node.publisher(
                &topics.keyframes,
                "sensor_msgs",
                "PointCloud2",
                &KEYFRAMES,
            )?,
            arm: arm_command,
            with_odometry: topics.odom.is_some(),
            topics: topics.clone(),
        };
        Ok(Self {
            description,
            merger,
            shared,
            commands,
            commander,
            outputs,
            camera,
            _node: node,
        })
    }

    /// Scans dropped because the loop fell behind, so far.
    pub fn dropped_scans(&self) -> u64 {
        self.merger.dropped().iter().map(|(_, n)| n).sum()
    }

    /// The bad input counted so far.
    pub fn bad_input(&self) -> BadInput {
        self.shared
            .bad
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }
}

impl Drop for Ros2Platform {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.commander.take() {
            let _ = thread.join();
        }
    }
}

/// Starts the thread (left to end on the stop flag) that takes `subscription`'s messages, turns each into a reading with
/// `reading` (None: bad input, counted there) and sends it to the merger as `source`.
fn listen<M: DeserializeOwned + Send + 'static>(
    subscription: Subscription<M>,
    source: &'static str,
    topic: String,
    sender: SourceSender,
    shared: Shared,
    reading: impl Fn(M, &Shared, &str) -> Option<SensorEvent> + Send + 'static,
) -> Result<(), Ros2Error> {
    std::thread::Builder::new()
        .name(format!("ros2 {topic}"))
        .spawn(move || {
            while !shared.stop.load(Ordering::Relaxed) {
                match subscription.take() {
                    Ok(Some((message, _))) => {
                        if let Some(event) = reading(message, &shared, &topic)
                            && sender.send(event).is_err()
                        {
                            return;
                        }
                    }
                    Ok(None) => std::thread::sleep(POLL),
                    Err(e) => shared.bad(
                        source,
                        &topic,
                        &format!("a message that does not decode: {e}"),
                    ),
                }
            }
        })
        .map_err(|e| Ros2Error {
            what: format!("the thread for {source}"),
            why: e.to_string(),
        })
        .map(drop)
}

/// How long `/tf_static` is listened to for the laser's mount once the laser has named its
/// frame (s): a robot's state publisher has long sent it by then.
const MOUNT_LISTENED: Duration = Duration::from_secs(30);

/// Starts the thread (left to end on the stop flag) that checks the laser's mount in the
/// body's description against `/tf_static` and tells the operators once whether they agree.
fn watch_mount(
    statics: Subscription<msgs::TfMessage>,
    placement: LaserPlacement,
    shared: Shared,
) -> Result<(), Ros2Error> {
    std::thread::Builder::new()
        .name("ros2 tf_static".into())
        .spawn(move || {
            let mut tree = mounts::StaticTree::default();
            let mut named_at = None;
            while !shared.stop.load(Ordering::Relaxed) {
                drain(
                    &statics,
                    "laser",
                    "/tf_static",
                    &shared,
                    |m: msgs::TfMessage| tree.add(&m),
                );
                let frame = shared
                    .laser_frame
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .clone();
                if let Some(frame) = frame {
                    let since = *named_at.get_or_insert_with(Instant::now);
                    if let Some((base, found)) = tree.in_base(&frame) {
                        let (severity, text) = match mounts::disagreement(&placement, base, &found)
                        {
                            Some(wrong) => (Severity::Warning, wrong),
                            None => (
                                Severity::Info,
                                format!(
                                    "/tf_static agrees with the description on {frame}'s mount"
                                ),
                            ),
                        };
                        let _ = shared.notices.send(Notice {
                            source: "laser",
                            severity,
                            text,
                        });
                        return;
                    }
                    if since.elapsed() > MOUNT_LISTENED {
                        return;
                    }
                }
                std::thread::sleep(Duration::from_millis(100));
            }
        })
        .map_err(|e| Ros2Error {
            what: "the thread for /tf_static".into(),
            why: e.to_string(),
        })
        .map(drop)
}

/// How often the graph is looked over for publishers of the wrong type.
const TYPES_CHECKED_EVERY: Duration = Duration::from_secs(1);

/// Starts the thread (left to end on the stop flag) that tells, once for each, of a publisher
/// of another type under a topic read: DDS does not match it, so it is never heard.
fn watch_types(watch: TypeWatch, shared: Shared) -> Result<(), Ros2Error> {
    std::thread::Builder::new()
        .name("ros2 types".into())
        .spawn(move || {
            let mut told = std::collections::BTreeSet::new();
            let mut next = Instant::now();
            while !shared.stop.load(Ordering::Relaxed) {
                if Instant::now() >= next {
                    next += TYPES_CHECKED_EVERY;
                    for w in watch.wrong_types() {
                        if told.insert(w.writer.clone()) {
                            shared.bad(
                                "graph",
                                &w.topic,
                                &format!(
                                    "a publisher of {} under this name, where {} is read: \
                                     it is not heard",
                                    w.found, w.expected
                                ),
                            );
                        }
                    }
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        })
        .map_err(|e| Ros2Error {
            what: "the thread that watches the graph's types".into(),
            why: e.to_string(),
        })
        .map(drop)
}

/// The camera's subscriptions.
struct CameraSubscriptions {
    colour: Subscription<out::Image>,
    depth: Subscription<out::Image>,
    info: Subscription<out::CameraInfo>,
    joints: Option<Subscription<out::JointState>>,
}

/// The names bad camera input is told under.
struct CameraNames {
    topics: CameraTopics,
    joints: String,
    arm_joints: Option<[String; 4]>,
}

impl CameraNames {
    fn of(&self, part: Part) -> &str {
        match part {
            Part::Colour => &self.topics.color,
            Part::Depth => &self.topics.depth,
            Part::Info => &self.topics.info,
            Part::Joints => &self.joints,
        }
    }
}

/// Takes every message `subscription` holds, handing each to `each`; true if there was any.
fn drain<M: DeserializeOwned + 'static>(
    subscription: &Subscription<M>,
    source: &'static str,
    topic: &str,
    shared: &Shared,
    mut each: impl FnMut(M),
) -> bool {
    let mut any = false;
    loop {
        match subscription.take() {
            Ok(Some((message, _))) => {
                any = true;
                each(message);
            }
            Ok(None) => return any,
            Err(e) => shared.bad(
                source,
                topic,
                &format!("a message that does not decode: {e}"),
            ),
        }
    }
}

/// Starts the thread (left to end on the stop flag) that pairs the camera's images into
/// frames and sends the merger those due (see [`CameraStream`]).
fn watch_camera(
    subscriptions: CameraSubscriptions,
    names: CameraNames,
    stream: Arc<Mutex<CameraStream>>,
    sender: SourceSender,
    shared: Shared,
) -> Result<(), Ros2Error> {
    std::thread::Builder::new()
        .name("ros2 camera".into())
        .spawn(move || {
            let s = &shared;
            while !s.stop.load(Ordering::Relaxed) {
                let mut camera = stream.lock().unwrap_or_else(|p| p.into_inner());
                let topics = &names.topics;
                let mut any = drain(&subscriptions.colour, "rgbd", &topics.color, s, |m| {
                    let time = s.place("rgbd", &topics.color, &m.header.stamp);
                    camera.colour(time, m);
                });
                any |= drain(&subscriptions.depth, "rgbd", &topics.depth, s, |m| {
                    let time = s.place("rgbd", &topics.depth, &m.header.stamp);
                    camera.depth(time, m);
                });
                any |= drain(&subscriptions.info, "rgbd", &topics.info, s, |m| {
                    match readings::intrinsics(&m) {
                        Ok(k) => camera.intrinsics(k),
                        Err(why) => s.bad("rgbd", &topics.info, &why),
                    }
                });
                if let Some(joints) = &subscriptions.joints {
                    any |= drain(
                        joints,
                        "rgbd",
                        &names.joints,
                        s,
                        |m| match readings::arm_joints(&m, names.arm_joints.as_ref()) {
                            Ok(j) => {
                                let time = s.place("rgbd", &names.joints, &m.header.stamp);
                                camera.joints(time, j);
                            }
                            Err(why) => s.bad("rgbd", &names.joints, &why),
                        },
                    );
                }
                let mut frames = Vec::new();
                while let Some(made) = camera.next_frame() {
                    match made {
                        Ok(frame) => frames.push(frame),
                        Err((part, why)) => s.bad("rgbd", names.of(part), &why),
                    }
                }
                drop(camera);
                for frame in frames {
                    if sender.send(SensorEvent::Rgbd(Box::new(frame))).is_err() {
                        return;
                    }
                }
                if !any {
                    std::thread::sleep(POLL);
                }
            }
        })
        .map_err(|e| Ros2Error {
            what: "the thread for the camera".into(),
            why: e.to_string(),
        })
        .map(drop)
}

/// Starts the thread that sends the base its commands (see [`command_due`]).
fn send_commands(
    publisher: CommandPublisher,
    commands: Arc<Mutex<Commands>>,
    shared: Shared,
    topic: String,
) -> Result<JoinHandle<()>, Ros2Error> {
    std::thread::Builder::new()
        .name("ros2 cmd_vel".into())
        .spawn(move || {
            let mut last_sent = None;
            while !shared.stop.load(Ordering::Relaxed) {
                let now = shared.now();
                let due = {
                    let c = commands.lock().unwrap_or_else(|p| p.into_inner());
                    command_due(c.latest, c.loop_seen, last_sent, now)
                };
                if let Some(twist) = due {
                    last_sent = Some((twist, now));
                    if let Err(e) = publisher.send(twist, shared.epoch, now) {
                        shared.bad("motors", &topic, &format!("a command not sent: {e}"));
                    }
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            // Whatever ended it, the robot is left standing.
            let _ = publisher.send(Twist::ZERO, shared.epoch, shared.now());
        })
        .map_err(|e| Ros2Error {
            what: "the thread for cmd_vel".into(),
            why: e.to_string(),
        })
}

impl Platform for Ros2Platform {
    fn description(&self) -> &RobotDescription {
        &self.description
    }

    fn next_event(&mut self) -> Result<Option<PlatformEvent>, PlatformError> {
        let now = self.shared.now();
        self.commands
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .loop_seen = now;
        Ok(self.merger.next_event())
    }

    fn set_twist(&mut self, twist: Twist) -> Result<(), CommandError> {
        if !self.description.has_base {
            return if twist == Twist::ZERO {
                Ok(())
            } else {
                Err(CommandError {
                    command: "twist",
                    reason: "there is no base to drive".into(),
                })
            };
        }
        let now = self.shared.now();
        let mut c = self.commands.lock().unwrap_or_else(|p| p.into_inner());
        c.latest = (twist, now);
        c.loop_seen = now;
        Ok(())
    }

    fn aim_arm(&mut self, joints: Option<[f64; 4]>) -> Result<(), CommandError> {
        let (Some(publisher), Some(arm)) = (&self.outputs.arm, &self.description.arm) else {
            return Err(CommandError {
                command: "arm",
                reason: "no arm, or no arm command topic, on this ROS 2 robot".into(),
            });
        };
        let names = self
            .outputs
            .topics
            .arm_joints
            .clone()
            .unwrap_or_else(|| std::array::from_fn(|k| format!("joint{}", k + 1)));
        // At the arm's own pace: it is there when it can be (the controller limits it).
        let trajectory = out::JointTrajectory {
            header: msgs::Header::default(),
            joint_names: names.to_vec(),
            points: vec![out::JointTrajectoryPoint {
                positions: joints.unwrap_or(arm.rest).to_vec(),
                time_from_start: out::Duration {
                    sec: 0,
                    nanosec: 200_000_000,
                },
                ..out::JointTrajectoryPoint::default()
            }],
        };
        publisher.publish(trajectory).map_err(|e| CommandError {
            command: "arm",
            reason: e.to_string(),
        })
    }

    fn request_rgbd(&mut self) -> Result<(), CommandError> {
        let camera = self.camera.as_ref().ok_or(CommandError {
            command: "rgbd",
            reason: "no camera is read on this ROS 2 robot".into(),
        })?;
        let now = self.shared.now();
        camera.lock().unwrap_or_else(|p| p.into_inner()).ask(now);
        Ok(())
    }

    fn show(&mut self, shown: &Shown<'_>) {
        let robot_time = self
            .shared
            .clock
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .unplace(shown.time);
        let at = convert::stamp(self.shared.epoch + robot_time);
        let o = &self.outputs;
        let mut failed = Vec::new();
        if let Some(pose) = shown.pose {
            let stamped = out::PoseStamped {
                header: msgs::Header {
                    stamp: at,
                    frame_id: MAP_FRAME.into(),
                },
                pose: convert::pose(pose),
            };
            if let Err(e) = o.pose.publish(stamped) {
                failed.push((&o.topics.pose, e.to_string()));
            }
            let transform = if o.with_odometry {
                let trail = self
                    .shared
                    .odometry
                    .lock()
                    .unwrap_or_else(|p| p.into_inner());
                // Until the odometry is heard at the scan's time, nothing: a made-up map→odom
                // would throw the robot's tree off.
                trail
                    .at(shown.time)
                    .zip(trail.frames.clone())
                    .map(|(odometry, (odom, _))| {
                        convert::transform(MAP_FRAME, &odom, pose.compose(&odometry.inverse()), at)
                    })
            } else {
                Some(convert::transform(MAP_FRAME, BASE_FRAME, pose, at))
            };
            if let Some(t) = transform
                && let Err(e) = o.tf.publish(msgs::TfMessage {
                    transforms: vec![t],
                })
            {
                failed.push((&o.topics.tf, e.to_string()));
            }
        }
        if let Some(map) = shown.map
            && let Err(e) = o.map.publish(convert::occupancy_grid(map, MAP_FRAME, at))
        {
            failed.push((&o.topics.map, e.to_string()));
        }
        if let Some(keyframe) = &shown.keyframe
            && let Err(e) = o.keyframes.publish(convert::keyframe_cloud(
                &keyframe.frame,
                &keyframe.camera,
                MAP_FRAME,
                at,
            ))
        {
            failed.push((&o.topics.keyframes, e.to_string()));
        }
        if let Some(landmarks) = &shown.landmarks
            && let Err(e) = o
                .landmarks
                .publish(convert::landmark_markers(landmarks, MAP_FRAME, at))
        {
            failed.push((&o.topics.landmarks, e.to_string()));
        }
        for (topic, why) in failed {
            self.shared
                .bad("outputs", topic, &format!("not published: {why}"));
        }
    }

    fn truth(&self) -> Option<Pose2> {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ros_scan(angle_max: f32, beams: usize) -> msgs::LaserScan {
        msgs::LaserScan {
            angle_min: -1.0,
            angle_max,
            angle_increment: 0.5,
            range_min: 0.1,
            range_max: 10.0,
            ranges: vec![1.0; beams],
            ..msgs::LaserScan::default()
        }
    }

    #[test]
    fn a_scan_whose_ranges_do_not_match_its_angles_is_refused_by_name() {
        assert_eq!(scan_fault(&ros_scan(1.0, 5)), None);
        assert_eq!(
            scan_fault(&ros_scan(1.0, 7)),
            Some("ranges that do not match its angles")
        );
        let mut flat = ros_scan(1.0, 5);
        flat.angle_increment = 0.0;
        assert!(scan_fault(&flat).unwrap().contains("geometry"));
    }

    #[test]
    fn stamps_of_our_clock_are_kept_and_another_clocks_moved_by_one_offset() {
        let mut ours = StampClock::default();
        assert_eq!(ours.place(100.0, 100.05), (100.0, false));
        // Simulated time from zero, arriving 1000 s into our clock: laser 50 ms late,
        // odometry 5 ms; both moved by the least delay, so they keep their spacing.
        let mut sim = StampClock::default();
        let (laser, other) = sim.place(10.0, 1010.05);
        assert!(other && (laser - 1010.05).abs() < 1e-9);
        let (odometry, _) = sim.place(10.02, 1010.025);
        assert!((odometry - 1010.025).abs() < 1e-9);
        let (next_laser, _) = sim.place(10.1, 1010.15);
        assert!((next_laser - odometry - 0.08).abs() < 1e-9, "{next_laser}");
        // An unset stamp is its arrival.
        assert_eq!(StampClock::default().place(0.0, 5.0), (5.0, true));
        // What the agent publishes goes back on the robot's clock.
        assert!((sim.unplace(next_laser) - 10.1).abs() < 1e-9);
        assert_eq!(ours.unplace(100.0), 100.0);
    }

    #[test]
    fn robot_toml_renames_topics_and_the_command_line_renames_them_again() {
        let toml = RobotDescription::from_toml(
            &format!(
                "{}\n[ros2]\nscan = \"front/scan\"\nodom = \"none\"\ntwist_stamped = true\n",
                default_description().to_toml()
            ),
            "robot.toml",
        )
        .unwrap();
        let names = toml.ros2.clone().unwrap();
        let topics = Ros2Topics::default().named(&names);
        assert_eq!(topics.scan, "front/scan");
        assert_eq!(topics.odom, None);
        assert!(topics.twist_stamped);
        assert_eq!(topics.cmd_vel, "cmd_vel");
        let flags = Ros2Names {
            scan: Some("scan_filtered".into()),
            odom: Some("wheel/odom".into()),
            ..Ros2Names::default()
        };
        let topics = topics.named(&flags);
        assert_eq!(topics.scan, "scan_filtered");
        assert_eq!(topics.odom.as_deref(), Some("wheel/odom"));
        let wrong = RobotDescription::from_toml(
            &format!(
                "{}\n[ros2]\nscans = \"x\"\n",
                default_description().to_toml()
            ),
            "robot.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(wrong.contains("scans"), "{wrong}");
    }

    #[test]
    fn the_odometry_at_a_scans_time_is_between_the_readings_around_it() {
        let mut trail = OdometryTrail::default();
        assert_eq!(trail.at(1.0), None);
        trail.push(1.0, Pose2::new(0.0, 0.0, 0.0));
        trail.push(1.1, Pose2::new(0.1, 0.0, 0.2));
        // An older reading is no news.
        trail.push(1.05, Pose2::new(5.0, 5.0, 0.0));
        let halfway = trail.at(1.05).unwrap();
        assert!((halfway.x - 0.05).abs() < 1e-9 && (halfway.theta - 0.1).abs() < 1e-9);
        assert_eq!(trail.at(1.0), Some(Pose2::new(0.0, 0.0, 0.0)));
        // Before the trail, nothing; a little past its newest, the newest; long past, nothing.
        assert_eq!(trail.at(0.9), None);
        assert_eq!(trail.at(1.2), Some(Pose2::new(0.1, 0.0, 0.2)));
        assert_eq!(trail.at(1.5), None);
        // It keeps a couple of seconds.
        trail.push(4.0, Pose2::new(1.0, 0.0, 0.0));
        assert_eq!(trail.at(1.05), None);
    }

    #[test]
    fn a_new_command_goes_at_once_a_drive_is_repeated_while_the_loop_lives_a_stop_briefly() {
        let drive = Twist {
            linear: 0.3,
            angular: 0.0,
        };
        // A new command goes at once, and again every tenth of a second while the loop asks for
        // events.
        assert_eq!(command_due((drive, 1.0), 1.0, None, 1.0), Some(drive));
        let sent = Some((drive, 1.0));
        assert_eq!(command_due((drive, 1.05), 1.05, sent, 1.05), None);
        assert_eq!(command_due((drive, 1.05), 1.1, sent, 1.1), Some(drive));
        // A stop goes at once, however lately the drive went.
        assert_eq!(
            command_due((Twist::ZERO, 1.12), 1.12, Some((drive, 1.1)), 1.12),
            Some(Twist::ZERO)
        );
        // The loop hangs: a stop, then silence (the base's watchdog holds it).
        let sent = Some((drive, 1.1));
        assert_eq!(
            command_due((drive, 1.0), 1.1, sent, 1.45),
            Some(Twist::ZERO)
        );
        let stopped = Some((Twist::ZERO, 1.45));
        assert_eq!(command_due((drive, 1.0), 1.1, stopped, 1.5), None);
        assert_eq!(
            command_due((drive, 1.0), 1.1, stopped, 1.6),
            Some(Twist::ZERO)
        );
        assert_eq!(command_due((drive, 1.0), 1.1, stopped, 2.5), None);
        // A stop is sent for half a second, then the agent keeps quiet.
        let stopped = Some((Twist::ZERO, 3.1));
        assert_eq!(
            command_due((Twist::ZERO, 3.0), 3.0, stopped, 3.2),
            Some(Twist::ZERO)
        );
        assert_eq!(command_due((Twist::ZERO, 3.0), 4.0, stopped, 4.0), None);
    }
}
