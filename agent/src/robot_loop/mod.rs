//! The one robot loop: every sensor event from the platform advances the tracker, hands scans to
//! SLAM, feeds perception, lets the explorer (or the operator, through the arbiter) decide, and
//! the velocity that reaches the motors is the arbiter's, limited by the safety layer,
//! recomputed at every event. The same [`run`] drives the robot on a real or simulated body
//! (`agent serve`, the station's demo), in lockstep (`agent explore`) and on a recording
//! (`agent replay`, `agent export`): only the platform and the timing of the slower stages
//! ([`stages`]) differ. All times are the platform's robot clock.

pub mod autonomy;
pub mod closure;
pub mod keyframes;
pub mod landmarks;
pub mod mapping;
pub mod motion;
pub mod perception;
pub mod reconstruction;
pub mod scan_poses;
pub mod settings;
pub mod stage_thread;
pub mod stages;
pub mod stations;

use crate::control::arbiter::Arbiter;
use crate::control::safety::Surroundings;
use crate::control::{Hold, Twist};
use crate::explore::gaze::{aim, aim_at};
use crate::geom::{Pose2, Pose3};
use crate::mission::MissionScan;
use crate::platform::{Platform, PlatformEvent, Shown, ShownKeyframe};
use crate::record::{Record, RecordSink};
use crate::robot::RobotDescription;
use crate::sense::{LaserScan, RgbdFrame, SensorEvent};
use autonomy::{AutonomyStage, scan_points};
use keyframes as keyframe;
use landmarks::{victims_in_view, victims_seen};
use mapping::{Estimate, LANDMARK_ANCHOR, TrackedScan};
use motion::{FRAME_WAIT, ScanHere, motor_command};
use perception::Perception;
use proto::messages::{
    AgentMessage, Event, LandmarkKind, Mode, PoseUpdate, Severity, Telemetry, Teleop,
};
use reconstruction::{FromReconstruction, KeyframeJob, ToReconstruction};
pub use settings::{LoopSettings, RatesConfig};
use stages::{ReconstructionStage, SlamStage};
use stations::{Stations, Stores};
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// One step of the control loop, for whoever watches (tests, the station's demo, scoring).
#[derive(Clone, Copy, Debug)]
pub struct ControlStep {
    /// Robot time (s).
    pub time: f64,
    /// What the arbiter asked.
    pub asked: Twist,
    /// What reached the motors.
    pub commanded: Twist,
    /// Why less than asked, if so.
    pub hold: Option<Hold>,
    /// The robot's true pose, where the platform knows it (a simulator): for scoring only.
    pub truth: Option<Pose2>,
    /// The robot's own estimate of its pose in the map.
    pub estimate: Pose2,
    /// When the latest command from a station was handled (s), if any was.
    pub last_command: Option<f64>,
    /// The nearest obstacle the safety layer sees (m from the robot's centre).
    pub nearest_obstacle: Option<f64>,
    /// Whether the explorer stepped (its decision: [`RobotLoop::last_decision`]).
    pub explorer_stepped: bool,
}

/// CPU seconds the loop spent, by stage (a stage on its own thread counts only its hand-over).
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct StageSeconds {
    /// Scan matching.
    pub tracking: f64,
    /// SLAM.
    pub slam: f64,
    /// The explorer.
    pub explorer: f64,
    /// Aligning keyframes and cutting them into planes.
    pub reconstruction: f64,
}

/// What a run did.
#[derive(Clone, Debug, Default)]
pub struct LoopReport {
    /// Robot seconds run.
    pub seconds: f64,
    /// Laser scans tracked.
    pub scans: u64,
    /// Commands handled.
    pub commands: u64,
    /// When the latest command was handled (s).
    pub last_command: Option<f64>,
    /// Map tiles sent, over all stations.
    pub tiles_sent: u64,
    /// Distance the robot truly drove (m), where the platform knows the truth.
    pub distance: f64,
    /// Keyframes taken ("scan here" and stop-and-scan).
    pub keyframes: u64,
    /// Named planes cut from them.
    pub keyframe_planes: usize,
    /// Sum of the keyframes' ICP residuals as placed and after ICP (m), and how many.
    pub icp_residuals: (f64, f64, usize),
    /// Loop closures' corrections taken.
    pub corrections: u64,
    /// What the loop-closure graph had done at the latest correction.
    pub graph: Option<crate::slam::graph::GraphStats>,
    /// CPU seconds by stage.
    pub cpu: StageSeconds,
}

/// A keyframe the robot took, kept for what a run ended with.
#[derive(Clone, Debug)]
pub struct TakenKeyframe {
    /// Its id.
    pub id: u64,
    /// The frame.
    pub frame: Box<RgbdFrame>,
    /// The camera on the robot, from the arm's joints.
    pub camera_in_base: Pose3,
    /// The laser scan taken with it, and the laser's mount.
    pub scan: Option<(LaserScan, Pose2)>,
}

/// The loop's slower stages, the stations and the recorder, as the command running it set
/// them up.
pub struct Stages<'a> {
    /// The stations (a link, none, or a recording's).
    pub stations: &'a dyn Stations,
    /// SLAM.
    pub slam: &'a mut dyn SlamStage,
    /// Loop closure.
    pub closure: &'a mut dyn closure::ClosureStage,
    /// Reconstruction.
    pub reconstruction: &'a mut dyn ReconstructionStage,
    /// Where the loop's inputs and outputs are recorded.
    pub recorder: Option<&'a dyn RecordSink>,
}

/// How long to run and what to keep.
#[derive(Clone, Copy, Debug, Default)]
pub struct RunOptions<'a> {
    /// Stop after this many robot seconds (`None`: until told to stop or the platform ends).
    pub duration: Option<f64>,
    /// Set to stop the loop.
    pub stop: Option<&'a AtomicBool>,
    /// Start in this mode rather than stopped (a robot let loose on its own: `agent explore`).
    pub mode: Option<Mode>,
    /// Keep the keyframes' frames (for the hand-in files).
    pub keep_keyframes: bool,
    /// Keep every scan (for a Foxglove export: a long run's scans are hundreds of megabytes).
    pub keep_scans: bool,
}

/// Why a run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Ending {
    /// The duration was reached.
    Duration,
    /// The stop flag was set.
    Stopped,
    /// The watcher asked it to end.
    Watcher,
    /// The platform has no more events (a recording's end).
    PlatformEnded,
    /// The platform failed (a device gone): the robot was left standing.
    PlatformFailed(String),
}

/// What the robot knows of where it is: the tracker's pose, corrected by the SLAM stage's latest
/// estimate once there is one.
struct Whereabouts {
    tracker: Pose2,
    estimate: Option<Estimate>,
}

impl Whereabouts {
    /// The robot's pose in the map now.
    fn map_pose(&self) -> Pose2 {
        self.estimate
            .as_ref()
            .map_or(self.tracker, |e| e.pose_now(self.tracker))
    }
}

/// A landmark as SLAM carries it: where it sits from the robot's pose at the scan it was
/// anchored to, and where the loop last put it.
struct Anchored {
    relative: glam::DVec2,
    placed: proto::geometry::Point3,
}

/// Ids with the robot's pose SLAM has for each (keyframes, landmarks).
type Placed = Vec<(u64, Pose2)>;

/// A landmark moved by SLAM less than this (m) stays where it is (each move is a revision the
/// stations are sent).
const LANDMARK_MOVED: f64 = 0.05;

/// What the loop tells the body after a step.
#[derive(Default)]
struct BodyCommands {
    twist: Option<Twist>,
    aim: Option<Option<[f64; 4]>>,
    frame: bool,
}

/// Whether the robot may move only while `source` speaks: the laser, odometry and IMU that
/// track it do; the cameras, which only look, do not.
fn moves_on(source: &str) -> bool {
    !matches!(source, "rgbd" | "thermal")
}

fn wall_time() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The robot's state between events: every stage the loop runs inline, and what it keeps.
pub struct RobotLoop {
    settings: LoopSettings,
    description: RobotDescription,
    mount: Pose2,
    arbiter: Arbiter,
    tracker: crate::track::Tracker,
    surroundings: Surroundings,
    here: Whereabouts,
    fault: Option<&'static str>,
    /// Sensors that have gone quiet (the robot stands until they speak again).
    quiet: Vec<&'static str>,
    autonomy: AutonomyStage,
    perception: Perception,
    /// Whether the explorer aims the arm now (it gives it back when autonomy stops).
    aiming: bool,
    /// The latest scan's returns (map frame), then the low obstacles round the robot.
    obstacles: Vec<glam::DVec2>,
    /// How many of `obstacles` are the scan's returns.
    laser_returns: usize,
    stores: Stores,
    scan: ScanHere,
    /// The newest scan while a keyframe is under way, taken with it.
    last_scan: Option<LaserScan>,
    map_due: f64,
    telemetry_due: f64,
    telemetry_seq: u64,
    last_hold: Option<std::mem::Discriminant<Hold>>,
    commanded: Twist,
    reconstruction_failed: bool,
    report: LoopReport,
    start_time: Option<f64>,
    /// Each scan's time, by its index.
    scan_times: Vec<f64>,
    /// The latest keyframe: a victim reported after it was taken may be in it.
    latest_keyframe: Option<ShownKeyframe>,
    /// The SLAM path when the run ended: (scan time, pose).
    path_at_end: Vec<(f64, Pose2)>,
    keep_keyframes: bool,
    keep_scans: bool,
    taken: Vec<TakenKeyframe>,
    kept_scans: Vec<MissionScan>,
    /// Landmarks placed along the SLAM path, by landmark id.
    anchored: std::collections::BTreeMap<u64, Anchored>,
    /// What the body was last shown.
    shown: ShownSoFar,
}

/// What the body was last shown (see [`RobotLoop::news`]).
struct ShownSoFar {
    /// Scans whose pose it has.
    scans: u64,
    /// A map round it has not been shown yet.
    map_round: bool,
    /// The landmarks' revision it has (None: it has not been shown them, not even that
    /// there are none).
    landmarks: Option<u64>,
    /// A keyframe taken since it was last shown.
    keyframe: Option<ShownKeyframe>,
}

impl RobotLoop {
    /// The loop for a body described by `description`, run with `settings`.
    pub fn new(description: &RobotDescription, settings: &LoopSettings) -> Self {
        let mut settings = settings.clone();
        // The body sets what the behaviour may ask of it.
        settings.safety.footprint_radius = description.footprint_radius;
        settings.arbiter.max_linear = settings
            .arbiter
            .max_linear
            .min(description.limits.max_linear);
        settings.arbiter.max_angular = settings
            .arbiter
            .max_angular
            .min(description.limits.max_angular);
        Self {
            mount: description.laser_mount(),
            description: description.clone(),
            arbiter: {
                let arbiter = Arbiter::new(settings.arbiter.clone());
                if description.has_base {
                    arbiter
                } else {
                    arbiter.without_base()
                }
            },
            tracker: crate::track::Tracker::new(settings.tracker.clone()),
            surroundings: Surroundings::default(),
            here: Whereabouts {
                tracker: Pose2::default(),
                estimate: None,
            },
            fault: None,
            quiet: Vec::new(),
            autonomy: AutonomyStage::new(settings.explorer.clone(), settings.live.autonomy_rate),
            perception: Perception::new(&settings.explorer),
            aiming: false,
            obstacles: Vec::new(),
            laser_returns: 0,
            stores: Stores::default(),
            scan: ScanHere::default(),
            last_scan: None,
            map_due: 0.0,
            telemetry_due: 0.0,
            telemetry_seq: 0,
            last_hold: None,
            commanded: Twist::ZERO,
            reconstruction_failed: false,
            report: LoopReport::default(),
            start_time: None,
            scan_times: Vec::new(),
            latest_keyframe: None,
            path_at_end: Vec::new(),
            keep_keyframes: false,
            keep_scans: false,
            taken: Vec::new(),
            kept_scans: Vec::new(),
            anchored: Default::default(),
            shown: ShownSoFar {
                scans: 0,
                map_round: false,
                landmarks: None,
                keyframe: None,
            },
            settings,
        }
    }

    /// A "scan here" at `at`: the robot stands for a keyframe, where it has a camera (on its
    /// arm) to take one; false where it has none, and nothing is done.
    fn ask_scan(&mut self, at: f64) -> bool {
        if !self.description.has_camera() {
            return false;
        }
        self.scan
            .asked(at, &self.settings.safety, &self.settings.arbiter);
        true
    }

    /// What the body has not been shown yet: the pose of a new scan, a map round, landmarks
    /// changed; None when nothing is new.
    fn news(&mut self, now: f64) -> Option<Shown<'_>> {
        let pose = (self.report.scans != self.shown.scans).then(|| self.here.map_pose());
        self.shown.scans = self.report.scans;
        let map_round = std::mem::take(&mut self.shown.map_round);
        let revision = self.stores.landmarks.revision();
        let landmarks = self.shown.landmarks != Some(revision);
        self.shown.landmarks = Some(revision);
        let keyframe = self.shown.keyframe.take();
        if pose.is_none() && !map_round && !landmarks && keyframe.is_none() {
            return None;
        }
        Some(Shown {
            keyframe,
            time: self.scan_times.last().copied().unwrap_or(now),
            pose,
            map: self
                .here
                .estimate
                .as_ref()
                .filter(|_| map_round)
                .map(|e| &e.map),
            landmarks: landmarks.then(|| self.stores.landmarks.landmarks().collect()),
        })
    }

    /// What the run did so far.
    pub fn report(&self) -> &LoopReport {
        &self.report
    }

    /// Bytes of the packed keyframe images held for the stations.
    pub fn keyframe_image_bytes(&self) -> usize {
        self.stores.keyframes.image_bytes()
    }

    /// The body the loop runs.
    pub fn description(&self) -> &RobotDescription {
        &self.description
    }

    /// The latest SLAM estimate taken.
    pub fn estimate(&self) -> Option<&Estimate> {
        self.here.estimate.as_ref()
    }

    /// The robot's pose in the map now.
    pub fn map_pose(&self) -> Pose2 {
        self.here.map_pose()
    }

    /// The cameras' detectors and what they found.
    pub fn perception(&self) -> &Perception {
        &self.perception
    }

    /// The explorer as the loop runs it.
    pub fn autonomy(&self) -> &AutonomyStage {
        &self.autonomy
    }

    /// The explorer's latest decision.
    pub fn last_decision(&self) -> Option<&crate::explore::explorer::Decision> {
        self.autonomy.last_decision()
    }

    /// What the robot keeps for the stations (landmarks, keyframes).
    pub fn stores(&self) -> &Stores {
        &self.stores
    }

    /// Each scan's time by its index (s).
    pub fn scan_times(&self) -> &[f64] {
        &self.scan_times
    }

    /// The robot's path as SLAM had it when the run ended, after every correction made since
    /// the scans were taken (what a trajectory is scored on; [`ControlStep::estimate`] is the
    /// pose as the robot knew it then): (scan time in s, pose) of each scan the filter placed.
    /// Empty before [`run`] ends, or where the SLAM stage had stopped.
    pub fn path_at_end(&self) -> &[(f64, Pose2)] {
        &self.path_at_end
    }

    /// The keyframes taken, where asked to keep them.
    pub fn taken_keyframes(&mut self) -> Vec<TakenKeyframe> {
        std::mem::take(&mut self.taken)
    }

    /// Every scan, where asked to keep them.
    pub fn kept_scans(&mut self) -> Vec<MissionScan> {
        std::mem::take(&mut self.kept_scans)
    }

    fn record(&self, stages: &Stages<'_>, time: f64, input: bool, make: impl FnOnce() -> Record) {
        if let Some(r) = stages.recorder
            && (!input || r.keeps_inputs())
        {
            r.record(time, &make());
        }
    }

    fn failed(&mut self, stations: &dyn Stations, stage: &'static str, now: f64) {
        if self.fault.is_none() {
            self.fault = Some(stage);
            stations.broadcast(&AgentMessage::Event(Event {
                stamp: now,
                severity: Severity::Error,
                text: format!("{}", Hold::Fault(stage)),
            }));
        }
    }

    /// The input record of an event.
    fn input_record(event: &PlatformEvent, mount: Pose2) -> Record {
        match event {
            PlatformEvent::Quiet { time, source } => Record::Quiet {
                time: *time,
                source: (*source).to_string(),
            },
            PlatformEvent::Idle { time } => Record::Idle { time: *time },
            PlatformEvent::Notice {
                time,
                source,
                severity,
                text,
            } => Record::Notice {
                time: *time,
                source: (*source).to_string(),
                severity: *severity,
                text: text.clone(),
            },
            PlatformEvent::Sensor(s) => match s {
                SensorEvent::Laser(scan) => Record::Laser {
                    scan: scan.clone(),
                    mount,
                },
                SensorEvent::Odometry(o) => Record::Odometry(*o),
                SensorEvent::Imu(i) => Record::Imu(*i),
                SensorEvent::Rgbd(f) => Record::Rgbd(f.clone()),
                SensorEvent::Thermal(f) => Record::Thermal(f.clone()),
                SensorEvent::Localisation(f) => Record::Localisation(*f),
            },
        }
    }

    /// Takes what loop closure has corrected, and hands it to SLAM.
    fn take_corrections(&mut self, stages: &mut Stages<'_>, now: f64) {
        match stages.closure.corrections() {
            Ok(corrections) => {
                for c in corrections {
                    let version = c.version;
                    self.record(stages, now, false, || Record::Closure { version });
                    self.report.corrections += 1;
                    self.report.graph = Some(c.stats);
                    if let Err(e) = stages.slam.relocate(c) {
                        self.failed(stages.stations, e.0, now);
                    }
                }
            }
            Err(e) => self.failed(stages.stations, e.0, now),
        }
    }

    /// Takes what SLAM has ready.
    fn take_estimates(&mut self, stages: &mut Stages<'_>, now: f64) {
        match stages.slam.estimates() {
            Ok(estimates) => {
                for e in estimates {
                    self.record(stages, now, false, || Record::Slam {
                        index: e.index,
                        pose: e.pose,
                    });
                    let (landmarks, keyframes): (Placed, Placed) = e
                        .keyframes
                        .iter()
                        .partition(|(id, _)| id & LANDMARK_ANCHOR != 0);
                    self.landmarks_moved(&landmarks, stages.stations);
                    if let Some(moved) = self.stores.keyframes.replace(&keyframes) {
                        stages.stations.broadcast(&moved);
                    }
                    if !keyframes.is_empty()
                        && stages
                            .reconstruction
                            .send(ToReconstruction::Moved(keyframes))
                            .is_err()
                    {
                        stations::reconstruction_lost(
                            stages.stations,
                            &mut self.reconstruction_failed,
                            now,
                        );
                    }
                    self.here.estimate = Some(e);
                }
            }
            Err(e) => self.failed(stages.stations, e.0, now),
        }
    }

    /// SLAM's robot poses at the scans the landmarks were anchored to: each landmark moves with
    /// its pose.
    fn landmarks_moved(&mut self, placed: &[(u64, Pose2)], stations: &dyn Stations) {
        for &(anchor, robot) in placed {
            let id = anchor & !LANDMARK_ANCHOR;
            let Some(a) = self.anchored.get_mut(&id) else {
                continue;
            };
            let p = robot.transform_point(a.relative);
            if p.distance(glam::DVec2::new(a.placed.x, a.placed.y)) <= LANDMARK_MOVED {
                continue;
            }
            let point = proto::geometry::Point3 {
                x: p.x,
                y: p.y,
                z: a.placed.z,
            };
            if let Some(news) = self.stores.landmarks.relocate(id, point) {
                if matches!(&news, AgentMessage::Landmark(l) if l.kind == LandmarkKind::Victim) {
                    let from = glam::DVec2::new(a.placed.x, a.placed.y);
                    self.perception.victim_moved(from, p);
                }
                a.placed = point;
                stations.broadcast(&news);
            }
        }
    }

    /// Anchors each landmark new or moved by an operator to the latest scan, so that SLAM
    /// carries it along the path from now on.
    fn anchor_landmarks(&mut self, stages: &mut Stages<'_>, now: f64) {
        let Some(latest) = (self.report.scans as usize).checked_sub(1) else {
            return;
        };
        let fresh: Vec<(u64, proto::geometry::Point3)> = self
            .stores
            .landmarks
            .landmarks()
            .filter(|l| {
                self.anchored
                    .get(&l.id)
                    .is_none_or(|a| a.placed != l.position)
            })
            .map(|l| (l.id, l.position))
            .collect();
        if fresh.is_empty() {
            return;
        }
        let robot = self.here.map_pose().inverse();
        for (id, placed) in fresh {
            let relative = robot.transform_point(glam::DVec2::new(placed.x, placed.y));
            self.anchored.insert(id, Anchored { relative, placed });
            if let Err(e) = stages
                .slam
                .keyframe(LANDMARK_ANCHOR | id, latest, self.here.tracker)
            {
                self.failed(stages.stations, e.0, now);
            }
        }
    }

    /// One event; the commands for the body, and the control step (none for events that change
    /// nothing the motors depend on: thermal frames, localisation fixes).
    fn step(
        &mut self,
        event: &PlatformEvent,
        stages: &mut Stages<'_>,
    ) -> (BodyCommands, Option<ControlStep>) {
        let now = event.time();
        let start_time = *self.start_time.get_or_insert(now);
        let mut body = BodyCommands::default();
        // The input first: replay reads a step as its input and what follows it.
        self.record(stages, now, true, || Self::input_record(event, self.mount));
        for link_event in stages.stations.poll() {
            // A station that just joined or resynced gets its tiles now, not a round later.
            if matches!(
                link_event,
                crate::link::LinkEvent::Connected { .. } | crate::link::LinkEvent::Resync { .. }
            ) {
                self.map_due = now;
            }
            self.record(stages, now, true, || Record::Link {
                time: now,
                event: link_event.clone(),
            });
            if let Some(at) = stations::handle_link_event(
                stages.stations,
                &mut self.arbiter,
                &mut self.stores,
                link_event,
                now,
                &mut self.report,
            ) && !self.ask_scan(at)
            {
                stages.stations.broadcast(&AgentMessage::Event(Event {
                    stamp: now,
                    severity: Severity::Warning,
                    text: "scan here: this robot has no camera to scan with".into(),
                }));
            }
        }
        self.take_corrections(stages, now);
        self.take_estimates(stages, now);
        match event {
            // Said to the operators; the motors do not depend on it.
            PlatformEvent::Notice {
                source,
                severity,
                text,
                ..
            } => {
                stages.stations.broadcast(&AgentMessage::Event(Event {
                    stamp: now,
                    severity: *severity,
                    text: format!("{source}: {text}"),
                }));
                return (body, None);
            }
            PlatformEvent::Idle { .. } => {}
            // A camera that goes quiet holds back keyframes, not the motors: the laser keeps
            // the robot safe.
            PlatformEvent::Quiet { source, .. } if !moves_on(source) => {
                stages.stations.broadcast(&AgentMessage::Event(Event {
                    stamp: now,
                    severity: Severity::Warning,
                    text: format!("the {source} has gone quiet: no keyframes until it speaks"),
                }));
            }
            PlatformEvent::Quiet { source, .. } => {
                if !self.quiet.contains(source) {
                    self.quiet.push(source);
                    stages.stations.broadcast(&AgentMessage::Event(Event {
                        stamp: now,
                        severity: Severity::Error,
                        text: format!("{}", Hold::Quiet(source)),
                    }));
                }
            }
            PlatformEvent::Sensor(sensor) => {
                let source = sensor.source();
                self.quiet.retain(|q| *q != source);
                match sensor {
                    SensorEvent::Laser(laser) => self.laser(laser, stages, now),
                    SensorEvent::Odometry(_) => {}
                    SensorEvent::Imu(i) => self.perception.imu(i),
                    // The thermal frame waits for the depth frame of the same moment; it changes
                    // nothing else, so there is no control step for it.
                    SensorEvent::Thermal(frame) => {
                        self.perception.thermal(frame);
                        return (body, None);
                    }
                    // A fix places the next scan; no control step either.
                    SensorEvent::Localisation(fix) => {
                        stages.slam.fix(*fix);
                        return (body, None);
                    }
                    SensorEvent::Rgbd(frame) => self.rgbd(frame, stages, now),
                }
            }
        }
        self.anchor_landmarks(stages, now);
        self.reconstruction_results(stages, now);
        stations::offer_keyframes(stages.stations, &mut self.stores.keyframes);
        stations::offer_planes(stages.stations, &mut self.stores.planes);
        let map = self.here.estimate.as_ref().map(|e| &e.map);
        let mode = self.arbiter.mode();
        let map_pose = self.here.map_pose();
        let t = Instant::now();
        let perception = &self.perception;
        let decision = self
            .autonomy
            .step(now, mode, map_pose, map, &self.obstacles, |m| {
                perception.for_plans(m)
            })
            .cloned();
        self.report.cpu.explorer += t.elapsed().as_secs_f64();
        let explorer_stepped = decision.is_some();
        if let Some(decision) = decision {
            let gaze = &self.settings.explorer.gaze;
            // Only an arm can be aimed; a fixed camera looks where the robot does.
            if gaze.enabled && self.description.arm.is_some() {
                // A warm figure glimpsed is looked at again before the way ahead: a victim
                // is confirmed by a few seconds' sight of it, someone passing is found gone.
                let joints = self
                    .perception
                    .victim_to_confirm(now)
                    .and_then(|t| aim_at(gaze, map_pose, glam::DVec2::new(t.x, t.y)))
                    .unwrap_or_else(|| aim(gaze, map_pose, decision.waypoint, now));
                body.aim = Some(Some(joints));
                self.aiming = true;
            }
            if decision.scan_here {
                self.ask_scan(now);
            }
            if let Some(text) = &decision.event {
                stages.stations.broadcast(&AgentMessage::Event(Event {
                    stamp: now,
                    severity: Severity::Info,
                    text: format!("autonomy: {text}"),
                }));
            }
        }
        if self.aiming && !matches!(mode, Mode::Autonomy(_)) {
            body.aim = Some(None);
            self.aiming = false;
        }
        if let Some(aim) = body.aim {
            self.record(stages, now, false, || Record::Aim(aim));
        }
        for message in self.autonomy.state_due(now, self.arbiter.mode()) {
            stations::publish_autonomy(stages.stations, &message);
        }
        let (asked, safe, arbiter_hold, safety_hold) = motor_command(
            &self.arbiter,
            &self.settings.safety,
            &self.surroundings,
            now,
            self.description.control_period,
            self.autonomy.asked(),
        );
        self.autonomy.commanded(safe);
        let (safe, safety_hold) = self.scan.hold(safe, safety_hold);
        // A failed stage or a quiet sensor stops the robot whatever else holds it, and is the
        // reason given.
        let failure = match (self.fault, self.quiet.first()) {
            (Some(stage), _) => Some(Hold::Fault(stage)),
            (None, Some(sensor)) => Some(Hold::Quiet(sensor)),
            (None, None) => None,
        };
        let (safe, safety_hold) = match failure {
            Some(h) => (Twist::ZERO, Some(h)),
            None => (safe, safety_hold),
        };
        if self.scan.frame_due(now) {
            body.frame = true;
            self.record(stages, now, false, || Record::FrameRequested);
        }
        if self.scan.given_up(now) {
            stages.stations.broadcast(&AgentMessage::Event(Event {
                stamp: now,
                severity: Severity::Warning,
                text: format!(
                    "scan here: no frame from the camera in {FRAME_WAIT} s; going on without it"
                ),
            }));
        }
        let hold = failure.or(arbiter_hold).or(safety_hold);
        if safe != self.commanded {
            body.twist = Some(safe);
            self.commanded = safe;
            self.record(stages, now, false, || Record::Motors(safe));
        }
        // Said once when the safety layer starts holding the robot for a new reason, not at
        // every step while it approaches a wall.
        let kind = safety_hold.map(|h| std::mem::discriminant(&h));
        if let Some(h) = safety_hold
            && kind != self.last_hold
        {
            stages.stations.broadcast(&AgentMessage::Event(Event {
                stamp: now,
                severity: Severity::Warning,
                text: format!("safety layer: {h}"),
            }));
        }
        self.last_hold = kind;
        self.publish(stages, now, safe, asked, safety_hold);
        self.report.seconds = now - start_time;
        let step = ControlStep {
            time: now,
            asked,
            commanded: safe,
            hold,
            truth: None,
            estimate: self.here.map_pose(),
            last_command: self.report.last_command,
            nearest_obstacle: self.surroundings.nearest(),
            explorer_stepped,
        };
        (body, Some(step))
    }

    /// A laser scan: tracked, handed to SLAM, its obstacles placed and its pose sent.
    fn laser(&mut self, laser: &LaserScan, stages: &mut Stages<'_>, now: f64) {
        let mount = self.mount;
        self.surroundings = Surroundings::from_scan(laser, mount, self.settings.safety.min_range);
        let t = Instant::now();
        let mut update = stages
            .slam
            .needs_tracker()
            .then(|| self.tracker.track(laser, mount, None, None));
        self.report.cpu.tracking += t.elapsed().as_secs_f64();
        // Every stage after the tracker takes the scan as the motion found mends it.
        let deskewed = update.as_mut().and_then(|u| u.deskewed.take());
        let laser = deskewed.as_ref().unwrap_or(laser);
        if self.scan.under_way() {
            self.last_scan = Some(laser.clone());
        }
        let matched = update.as_ref().is_some_and(|u| u.outcome.is_ok());
        let (pose, increment) = update.map_or((Pose2::default(), Pose2::default()), |u| {
            (u.pose, u.increment)
        });
        self.here.tracker = pose;
        let index = self.report.scans as usize;
        let t = Instant::now();
        let mapped = self.fault.is_none()
            && match stages.slam.scan(TrackedScan {
                index,
                scan: laser.clone(),
                mount,
                increment,
                tracker: pose,
            }) {
                Ok(taken) => taken,
                Err(e) => {
                    self.failed(stages.stations, e.0, now);
                    false
                }
            };
        self.report.cpu.slam += t.elapsed().as_secs_f64();
        self.record(stages, now, false, || Record::Mapped(mapped));
        self.record(stages, now, false, || Record::Pose(pose));
        self.scan_times.push(laser.time);
        if self.keep_scans {
            self.kept_scans.push(MissionScan {
                scan: laser.clone(),
                mount,
                tracker: pose,
            });
        }
        if self.fault.is_none()
            && stages.slam.needs_tracker()
            && stages.closure.takes_scans()
            && let Err(e) = stages.closure.scan(closure::ClosureScan {
                index,
                scan: laser.clone(),
                mount,
                tracker: pose,
                chain: self.here.map_pose(),
                chain_correction: self.here.estimate.as_ref().map_or(0, |e| e.correction),
                matched,
            })
        {
            self.failed(stages.stations, e.0, now);
        }
        // Stages that answer at once (lockstep) have what this very scan made ready.
        if stages.closure.answers_at_once() {
            self.take_corrections(stages, now);
        }
        if stages.slam.answers_at_once() {
            self.take_estimates(stages, now);
        }
        let map_pose = self.here.map_pose();
        self.obstacles = scan_points(laser, map_pose.compose(&mount));
        self.laser_returns = self.obstacles.len();
        let map = self.here.estimate.as_ref().map(|e| &e.map);
        // What the depth camera found below the laser stops the robot too, and the explorer
        // goes round it.
        self.surroundings
            .add_obstacles(self.perception.for_safety(map_pose, map));
        self.obstacles
            .extend(self.perception.for_local_grid(map_pose.position(), map));
        self.report.scans += 1;
        // One pose per scan tracked.
        stages.stations.broadcast(&AgentMessage::Pose(PoseUpdate {
            seq: self.report.scans,
            stamp: now,
            pose: map_pose.into(),
            covariance: [0.0; 9],
            sent_wall_time: wall_time(),
        }));
    }

    /// An RGB-D frame: a keyframe if one is due, and always what perception makes of it.
    fn rgbd(&mut self, frame: &RgbdFrame, stages: &mut Stages<'_>, now: f64) {
        // A frame from a body said to have no camera: taken as seen from the base's origin.
        let camera_in_base = self
            .description
            .camera_in_base(frame.arm.joints)
            .unwrap_or_default();
        let keyframe = self.scan.waiting_for_frame();
        if keyframe {
            self.report.keyframes += 1;
            let id = self.report.keyframes;
            self.record(stages, now, false, || Record::Keyframe {
                id,
                camera_in_base: camera_in_base.into(),
            });
            let robot = self.here.map_pose();
            let scan = self.last_scan.take().map(|s| (s, self.mount));
            match keyframe::pack(id, frame, robot, camera_in_base) {
                Ok(k) => {
                    let placed_by = self.here.estimate.as_ref().map(|e| e.index);
                    self.record(stages, now, false, || Record::KeyframePlaced {
                        id,
                        placed_by,
                        camera_pose: k.header.camera_pose,
                    });
                    self.stores.keyframes.add(k, camera_in_base, robot);
                    let taken = ShownKeyframe {
                        id,
                        frame: Box::new(frame.clone()),
                        camera: keyframe::camera_pose(robot, camera_in_base).into(),
                    };
                    self.shown.keyframe = Some(taken.clone());
                    self.latest_keyframe = Some(taken);
                    let job = KeyframeJob {
                        id,
                        frame: frame.clone(),
                        robot,
                        camera_in_base,
                        // The robot stands for a keyframe: the latest scan saw what the camera
                        // sees, from the same pose.
                        scan: scan.clone(),
                    };
                    let t = Instant::now();
                    if stages
                        .reconstruction
                        .send(ToReconstruction::Keyframe(Box::new(job)))
                        .is_err()
                    {
                        stations::reconstruction_lost(
                            stages.stations,
                            &mut self.reconstruction_failed,
                            now,
                        );
                    }
                    self.report.cpu.reconstruction += t.elapsed().as_secs_f64();
                }
                Err(e) => stages.stations.broadcast(&AgentMessage::Event(Event {
                    stamp: now,
                    severity: Severity::Error,
                    text: format!("scan here: {e}"),
                })),
            }
            if self.keep_keyframes {
                self.taken.push(TakenKeyframe {
                    id,
                    frame: Box::new(frame.clone()),
                    camera_in_base,
                    scan,
                });
            }
            // The filter places it from now on, whether or not it could be packed.
            let latest = (self.report.scans as usize).saturating_sub(1);
            if let Err(e) = stages.slam.keyframe(id, latest, self.here.tracker) {
                self.failed(stages.stations, e.0, now);
            }
            self.scan.done();
        }
        let seen = self.perception.rgbd(
            frame,
            self.here.map_pose(),
            camera_in_base,
            &self.obstacles[..self.laser_returns],
        );
        let victims: Vec<([f64; 2], f64)> = seen
            .victims
            .iter()
            .map(|v| ([v.position.x, v.position.y], v.temperature))
            .collect();
        self.record(stages, now, false, || Record::Perceived {
            time: now,
            keyframe,
            low: seen.low.clone(),
            victims: victims.clone(),
        });
        let stations = stages.stations;
        let stop = victims_seen(
            &mut self.stores.landmarks,
            &victims,
            now,
            self.arbiter.mode(),
            |m| stations.broadcast(&m),
        );
        // A keyframe is the evidence of the victims it shows, those just found included.
        if keyframe {
            let camera: Pose3 = keyframe::camera_pose(self.here.map_pose(), camera_in_base).into();
            for id in victims_in_view(&self.stores.landmarks, frame, &camera) {
                if let Some(news) = self
                    .stores
                    .landmarks
                    .add_evidence(id, self.report.keyframes)
                {
                    stations.broadcast(&news);
                }
            }
        }
        // A victim is reported a few seconds after it was first glimpsed: the latest keyframe,
        // taken since, may show it.
        if !victims.is_empty()
            && !keyframe
            && let Some(latest) = &self.latest_keyframe
        {
            for id in victims_in_view(&self.stores.landmarks, &latest.frame, &latest.camera) {
                if let Some(news) = self.stores.landmarks.add_evidence(id, latest.id) {
                    stations.broadcast(&news);
                }
            }
        }
        // A victim seen in a keyframe is in it already.
        if stop && !keyframe {
            self.ask_scan(now);
        }
    }

    fn reconstruction_results(&mut self, stages: &mut Stages<'_>, now: f64) {
        let t = Instant::now();
        let results = stages.reconstruction.results();
        self.report.cpu.reconstruction += t.elapsed().as_secs_f64();
        match results {
            Ok(results) => {
                for result in results {
                    match result {
                        FromReconstruction::Refined {
                            id,
                            camera_in_base,
                            planes,
                            alignment,
                            ..
                        } => {
                            self.report.keyframe_planes += planes.planes.len();
                            if let Some(a) = alignment.filter(|a| {
                                a.residual_before.is_finite() && a.residual_after.is_finite()
                            }) {
                                let r = &mut self.report.icp_residuals;
                                r.0 += a.residual_before;
                                r.1 += a.residual_after;
                                r.2 += 1;
                            }
                            if let Some(moved) = self.stores.keyframes.refine(id, camera_in_base) {
                                stages.stations.broadcast(&moved);
                            }
                            self.stores.planes.put(planes);
                        }
                        FromReconstruction::Planes(planes) => self.stores.planes.put(planes),
                    }
                }
            }
            Err(_) => {
                stations::reconstruction_lost(stages.stations, &mut self.reconstruction_failed, now)
            }
        }
    }

    /// Telemetry and map tiles, when due.
    fn publish(
        &mut self,
        stages: &mut Stages<'_>,
        now: f64,
        safe: Twist,
        asked: Twist,
        safety_hold: Option<Hold>,
    ) {
        let rates = &self.settings.live;
        if now >= self.telemetry_due {
            self.telemetry_due = now + 1.0 / rates.telemetry_rate.max(0.1);
            self.telemetry_seq += 1;
            let (roll, pitch) = self.perception.attitude();
            stages
                .stations
                .broadcast(&AgentMessage::Telemetry(Telemetry {
                    seq: self.telemetry_seq,
                    stamp: now,
                    commanded: Teleop {
                        linear: safe.linear,
                        angular: safe.angular,
                    },
                    nearest_obstacle: self.surroundings.nearest(),
                    safety_stop: safety_hold.is_some() && safe.is_zero() && !asked.is_zero(),
                    battery: None,
                    slam_real_time_factor: self
                        .here
                        .estimate
                        .as_ref()
                        .map_or(0.0, |e| e.real_time_factor),
                    roll_pitch: [roll, pitch],
                }));
        }
        if now >= self.map_due {
            self.map_due = now + rates.map_period;
            if let Some(e) = &self.here.estimate {
                self.stores.map.refresh(&e.map);
                self.shown.map_round = true;
                let (index, hash) = (e.index, self.stores.map.map_hash());
                self.record(stages, now, false, || Record::Map { index, hash });
            }
            self.report.tiles_sent += stations::publish_map(
                stages.stations,
                &mut self.stores.map,
                self.settings.fastslam.resolution,
            );
        }
    }

    /// A command to the body failed: the robot is held from now on.
    fn command_failed(&mut self, stations: &dyn Stations, what: &'static str, now: f64) {
        self.failed(stations, what, now);
    }
}

/// Runs the robot on `platform` until the duration is reached, `stop` is set, the watcher
/// breaks, or the platform ends; `watch` sees every control step with the event that made it,
/// the loop and the platform (for its truth, in scoring). The robot is left standing whatever ended the run. Gives the loop
/// as it ended, and why.
pub fn run<P: Platform>(
    platform: &mut P,
    mut stages: Stages<'_>,
    settings: &LoopSettings,
    options: &RunOptions<'_>,
    mut watch: impl FnMut(&ControlStep, &PlatformEvent, &RobotLoop, &P) -> ControlFlow<()>,
) -> (RobotLoop, Ending) {
    let description = platform.description().clone();
    let mut robot = RobotLoop::new(&description, settings);
    robot.keep_keyframes = options.keep_keyframes;
    robot.keep_scans = options.keep_scans;
    if let Some(mode) = options.mode {
        robot.arbiter.let_loose(mode);
    }
    let mut start: Option<f64> = None;
    let mut last_truth: Option<Pose2> = None;
    let mut session_recorded = false;
    let ending = loop {
        if options.stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
            break Ending::Stopped;
        }
        let mut event = match platform.next_event() {
            Ok(Some(event)) => event,
            Ok(None) => break Ending::PlatformEnded,
            Err(e) => break Ending::PlatformFailed(e.to_string()),
        };
        // Depth to the millimetre, as the recording keeps it: replay perceives the same.
        if let PlatformEvent::Sensor(SensorEvent::Rgbd(frame)) = &mut event {
            frame.round_depth_to_mm();
        }
        let now = event.time();
        let start = *start.get_or_insert(now);
        if options.duration.is_some_and(|d| now - start >= d) {
            break Ending::Duration;
        }
        if !session_recorded {
            session_recorded = true;
            let slam = stages.slam.timing();
            robot.record(&stages, now, true, || Record::Session {
                description: Box::new(description.clone()),
                slam,
                mode: options.mode,
            });
        }
        let (body, step) = robot.step(&event, &mut stages);
        if let Some(twist) = body.twist
            && let Err(e) = platform.set_twist(twist)
        {
            robot.command_failed(stages.stations, "motors", now);
            eprintln!("the motors refused a command: {e}");
        }
        if let Some(joints) = body.aim
            && let Err(e) = platform.aim_arm(joints)
        {
            // The arm only aims the camera: the robot may go on without it.
            stages.stations.broadcast(&AgentMessage::Event(Event {
                stamp: now,
                severity: Severity::Warning,
                text: format!("the arm: {e}"),
            }));
        }
        if body.frame
            && let Err(e) = platform.request_rgbd()
        {
            stages.stations.broadcast(&AgentMessage::Event(Event {
                stamp: now,
                severity: Severity::Warning,
                text: format!("the camera: {e}"),
            }));
        }
        if let Some(news) = robot.news(now) {
            platform.show(&news);
        }
        let Some(mut step) = step else {
            continue;
        };
        step.truth = platform.truth();
        if let Some(truth) = step.truth {
            if let Some(before) = last_truth {
                robot.report.distance += truth.position().distance(before.position());
            }
            last_truth = Some(truth);
        }
        if watch(&step, &event, &robot, platform).is_break() {
            break Ending::Watcher;
        }
    };
    // Whatever ended the run, the robot is left standing.
    if let Err(e) = platform.set_twist(Twist::ZERO) {
        eprintln!("the motors refused the final stop: {e}");
    }
    if let Ok(path) = stages.slam.path() {
        robot.path_at_end = path
            .into_iter()
            .filter_map(|(index, pose)| Some((*robot.scan_times.get(index)?, pose)))
            .collect();
    }
    (robot, ending)
}

/// Runs the robot as it runs on its body: SLAM and reconstruction on their own threads, the
/// stations over `stations`, recording into `recorder` if given (`agent serve`, the station's
/// demo). See [`run`].
pub fn run_live<P: Platform>(
    platform: &mut P,
    stations: &dyn Stations,
    recorder: Option<&dyn RecordSink>,
    settings: &LoopSettings,
    options: &RunOptions<'_>,
    watch: impl FnMut(&ControlStep, &PlatformEvent, &RobotLoop, &P) -> ControlFlow<()>,
) -> (RobotLoop, Ending) {
    let mut slam = mapping::MappingThread::start(settings.fastslam.clone());
    let mut reconstruction =
        reconstruction::ReconstructionThread::start(crate::recon::fuse::ReconConfig::default());
    // The loop-closure thread only where the graph is on (`[graph] enabled`).
    let mut graph = settings
        .graph
        .enabled
        .then(|| closure::ClosureThread::start(closure::ClosureSettings::of(settings)));
    let mut none = closure::NoClosure;
    run(
        platform,
        Stages {
            stations,
            slam: &mut slam,
            closure: match graph.as_mut() {
                Some(graph) => graph,
                None => &mut none,
            },
            reconstruction: &mut reconstruction,
            recorder,
        },
        settings,
        options,
        watch,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::platform::{CommandError, PlatformError};
    use crate::sense::Imu;
    use mapping::InlineMapping;
    use stages::NoReconstruction;
    use stations::NoStations;
    use std::collections::VecDeque;

    /// A body whose events are written out beforehand.
    struct Scripted {
        description: RobotDescription,
        events: VecDeque<PlatformEvent>,
    }

    impl Platform for Scripted {
        fn description(&self) -> &RobotDescription {
            &self.description
        }
        fn next_event(&mut self) -> Result<Option<PlatformEvent>, PlatformError> {
            Ok(self.events.pop_front())
        }
        fn set_twist(&mut self, _twist: Twist) -> Result<(), CommandError> {
            Ok(())
        }
        fn aim_arm(&mut self, _joints: Option<[f64; 4]>) -> Result<(), CommandError> {
            Ok(())
        }
        fn request_rgbd(&mut self) -> Result<(), CommandError> {
            Ok(())
        }
    }

    fn laser(time: f64) -> PlatformEvent {
        PlatformEvent::Sensor(SensorEvent::Laser(LaserScan {
            time,
            angle_min: -2.0,
            angle_increment: 0.01,
            range_min: 0.1,
            range_max: 30.0,
            time_increment: 0.0,
            ranges: vec![4.0; 401],
        }))
    }

    fn imu(time: f64) -> PlatformEvent {
        PlatformEvent::Sensor(SensorEvent::Imu(Imu {
            time,
            roll: 0.0,
            pitch: 0.0,
            yaw_rate: 0.0,
        }))
    }

    #[test]
    fn a_quiet_laser_holds_the_robot_until_it_speaks_again() {
        let events = vec![
            laser(0.0),
            imu(0.01),
            PlatformEvent::Quiet {
                time: 0.02,
                source: "laser",
            },
            imu(0.03),
            laser(0.04),
            imu(0.05),
        ];
        let mut platform = Scripted {
            description: crate::platform::sim::describe(&crate::sense::sim::SimConfig::default()),
            events: events.into(),
        };
        let mut slam = InlineMapping::new(Default::default());
        let mut steps = Vec::new();
        let (_, ending) = run(
            &mut platform,
            Stages {
                stations: &NoStations,
                slam: &mut slam,
                closure: &mut closure::NoClosure,
                reconstruction: &mut NoReconstruction,
                recorder: None,
            },
            &LoopSettings::default(),
            &RunOptions {
                mode: Some(Mode::Autonomy(proto::messages::Strategy::Frontier)),
                ..RunOptions::default()
            },
            |step, _, _, _| {
                steps.push((step.time, step.hold, step.commanded));
                ControlFlow::Continue(())
            },
        );
        assert_eq!(ending, Ending::PlatformEnded);
        let at = |t: f64| {
            steps
                .iter()
                .find(|s| (s.0 - t).abs() < 1e-9)
                .copied()
                .expect("a step then")
        };
        for t in [0.02, 0.03] {
            let (_, hold, commanded) = at(t);
            assert_eq!(hold, Some(Hold::Quiet("laser")), "at {t} s");
            assert!(commanded.is_zero());
        }
        for t in [0.0, 0.01, 0.04, 0.05] {
            assert_ne!(at(t).1, Some(Hold::Quiet("laser")), "at {t} s");
        }
    }

    /// A SLAM stage whose estimates are written out beforehand; it keeps what it was asked to
    /// place.
    #[derive(Default)]
    struct ScriptedSlam {
        placed: Vec<(u64, usize, Pose2)>,
        ready: Vec<Estimate>,
    }

    impl SlamStage for ScriptedSlam {
        fn scan(&mut self, _scan: TrackedScan) -> Result<bool, stages::StageStopped> {
            Ok(true)
        }
        fn keyframe(
            &mut self,
            id: u64,
            scan: usize,
            tracker: Pose2,
        ) -> Result<(), stages::StageStopped> {
            self.placed.push((id, scan, tracker));
            Ok(())
        }
        fn estimates(&mut self) -> Result<Vec<Estimate>, stages::StageStopped> {
            Ok(std::mem::take(&mut self.ready))
        }
        fn path(&mut self) -> Result<Vec<(usize, Pose2)>, stages::StageStopped> {
            Ok(Vec::new())
        }
        fn timing(&self) -> crate::record::SlamTiming {
            crate::record::SlamTiming::Inline
        }
    }

    #[test]
    fn a_body_with_no_camera_is_never_held_for_a_scan() {
        let mut description =
            crate::platform::sim::describe(&crate::sense::sim::SimConfig::default());
        let mut with_camera = RobotLoop::new(&description, &LoopSettings::default());
        assert!(with_camera.ask_scan(1.0));
        assert!(with_camera.scan.under_way());
        description.arm = None;
        let mut without = RobotLoop::new(&description, &LoopSettings::default());
        assert!(!without.ask_scan(1.0));
        assert!(!without.scan.under_way());
    }

    #[test]
    fn a_landmark_moves_with_the_slam_path_it_was_placed_from() {
        let description = crate::platform::sim::describe(&crate::sense::sim::SimConfig::default());
        let mut robot = RobotLoop::new(&description, &LoopSettings::default());
        // Five scans in, the robot at (1, 0) facing +x finds a victim 1 m ahead and 1 m left.
        robot.report.scans = 5;
        robot.here.tracker = Pose2::new(1.0, 0.0, 0.0);
        robot.stores.landmarks.victim_found([2.0, 1.0], 310.0, 1.0);
        let mut slam = ScriptedSlam::default();
        let mut reconstruction = NoReconstruction;
        let mut stages = Stages {
            stations: &NoStations,
            slam: &mut slam,
            closure: &mut closure::NoClosure,
            reconstruction: &mut reconstruction,
            recorder: None,
        };
        robot.anchor_landmarks(&mut stages, 1.0);
        // Anchored once, to the latest scan, not again at the next step.
        robot.anchor_landmarks(&mut stages, 1.1);
        assert_eq!(
            slam.placed,
            vec![(LANDMARK_ANCHOR | 1, 4, Pose2::new(1.0, 0.0, 0.0))]
        );
        // SLAM corrects the path: at that scan the robot was 0.5 m further left, facing +y.
        slam.ready.push(Estimate {
            index: 6,
            time: 2.0,
            pose: Pose2::new(1.0, 0.5, std::f64::consts::FRAC_PI_2),
            tracker: Pose2::new(1.0, 0.0, 0.0),
            map: crate::slam::grid::OccupancyGrid::new(0.05),
            keyframes: vec![(
                LANDMARK_ANCHOR | 1,
                Pose2::new(1.0, 0.5, std::f64::consts::FRAC_PI_2),
            )],
            updates: 1,
            real_time_factor: 0.0,
            correction: 0,
        });
        let mut stages = Stages {
            stations: &NoStations,
            slam: &mut slam,
            closure: &mut closure::NoClosure,
            reconstruction: &mut reconstruction,
            recorder: None,
        };
        robot.take_estimates(&mut stages, 2.0);
        let victim = robot
            .stores
            .landmarks
            .landmarks()
            .next()
            .expect("the victim");
        // 1 m ahead and 1 m left of (1, 0.5) facing +y is (0, 1.5).
        assert!((victim.position.x - 0.0).abs() < 1e-9, "{victim:?}");
        assert!((victim.position.y - 1.5).abs() < 1e-9, "{victim:?}");
        assert!(victim.revision > 1, "stations are sent the move");
        // The operator's view of it did not re-anchor it where SLAM put it.
        robot.anchor_landmarks(&mut stages, 2.1);
        assert_eq!(slam.placed.len(), 1);
    }
}
