//! `agent serve`: the robot live. The simulator runs at the pace of the wall clock; every sensor
//! event advances the tracker, the link's events reach the arbiter, and the velocity that
//! reaches the motors is the arbiter's, limited by the safety layer, recomputed at every event.
//! All times are the simulated clock's, so a test can measure how fast the robot stops.

use crate::control::arbiter::{Arbiter, ArbiterConfig, StationId};
use crate::control::safety::{self, SafetyConfig, Surroundings};
use crate::control::{Hold, Twist};
use crate::explore::explorer::ExplorerConfig;
use crate::explore::gaze::aim;
use crate::geom::{Pose2, Pose3};
use crate::link::map_sync::MapSync;
use crate::link::{Link, LinkEvent};
use crate::recon::fuse::ReconConfig;
use crate::record::{Record, Recorder};
use crate::runtime::autonomy::{AutonomyStage, scan_points};
use crate::runtime::keyframes::{self as keyframe, KeyframeStore, PlaneStore};
use crate::runtime::landmarks::LandmarkStore;
use crate::runtime::mapping::{Estimate, MappingThread, TrackedScan};
use crate::runtime::perception::Perception;
use crate::runtime::reconstruction::{
    FromReconstruction, KeyframeJob, ReconstructionThread, ToReconstruction,
};
use crate::sense::sim::Simulator;
use crate::sense::{RgbdFrame, SensorEvent};
use crate::slam::fastslam::FastSlamConfig;
use crate::slam::grid::TILE;
use crate::track::{Tracker, TrackerConfig};
use proto::messages::{
    Ack, AckResult, AgentMessage, CommandBody, ControlState, Event, MapInfo, Mode, PlaneSet,
    PoseUpdate, Severity, Telemetry, Teleop,
};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// How the robot runs live; `[arbiter]`, `[safety]`, `[tracker]`, `[fastslam]` and `[live]` of a
/// settings file.
#[derive(Clone, Debug, Default, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LiveSettings {
    /// The command arbiter.
    pub arbiter: ArbiterConfig,
    /// The safety layer.
    pub safety: SafetyConfig,
    /// The tracker.
    pub tracker: TrackerConfig,
    /// The SLAM stage (its `resolution` is the map's the stations get).
    pub fastslam: FastSlamConfig,
    /// Autonomous exploration (`[explorer.voronoi]`, `[explorer.explore]`, ...).
    pub explorer: ExplorerConfig,
    /// Rates of what is published.
    pub live: PublishConfig,
}

/// Rates of what the live robot publishes (`[live]`).
#[derive(Clone, Debug, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PublishConfig {
    /// Telemetry messages per second.
    pub telemetry_rate: f64,
    /// Seconds between rounds of map tiles to the stations.
    pub map_period: f64,
}

impl Default for PublishConfig {
    fn default() -> Self {
        Self {
            telemetry_rate: 5.0,
            map_period: 1.0,
        }
    }
}

impl LiveSettings {
    /// Reads a settings file; errors name the file, line and key.
    pub fn load(path: &std::path::Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", path.display()))?;
        toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    }
}

/// How the live robot runs: the settings, and for how long.
#[derive(Clone, Debug)]
pub struct LiveOptions {
    /// Stop after this many simulated seconds (`None`: until told to stop).
    pub duration: Option<f64>,
    /// Keep pace with the wall clock (false: as fast as the CPU allows, for tests of logic).
    pub real_time: bool,
    /// Arbiter, safety layer, tracker, publishing.
    pub settings: LiveSettings,
}

impl Default for LiveOptions {
    fn default() -> Self {
        Self {
            duration: None,
            real_time: true,
            settings: LiveSettings::default(),
        }
    }
}

/// One step of the control loop, for whoever watches (tests, the recorder).
#[derive(Clone, Copy, Debug)]
pub struct ControlStep {
    /// Simulated time (s).
    pub time: f64,
    /// What the arbiter asked.
    pub asked: Twist,
    /// What reached the motors.
    pub commanded: Twist,
    /// Why less than asked, if so.
    pub hold: Option<Hold>,
    /// The robot's true pose (simulator).
    pub truth: Pose2,
    /// The tracker's pose.
    pub estimate: Pose2,
    /// When the latest command from a station was handled (s, simulated), if any was.
    pub last_command: Option<f64>,
}

/// What a live run did.
#[derive(Clone, Debug, Default)]
pub struct LiveReport {
    /// Simulated seconds run.
    pub seconds: f64,
    /// Laser scans tracked.
    pub scans: u64,
    /// Commands handled.
    pub commands: u64,
    /// When the latest command was handled (s, simulated).
    pub last_command: Option<f64>,
    /// Map tiles sent, over all stations.
    pub tiles_sent: u64,
    /// Distance the robot truly drove (m).
    pub distance: f64,
}

fn wall_time() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The control state as one station should see it.
fn control_state(arbiter: &Arbiter, station: StationId) -> AgentMessage {
    AgentMessage::Control(ControlState {
        controller: arbiter.controller().map(|(_, name)| name.to_string()),
        you_control: arbiter.controller().is_some_and(|(id, _)| id == station),
        estop_latched: arbiter.estop_latched(),
        mode: arbiter.mode(),
    })
}

fn publish_control(link: &Link, arbiter: &Arbiter) {
    for (station, _) in link.stations() {
        link.send(station, &control_state(arbiter, station));
    }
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

/// Runs the robot until the duration is reached or `stop` is set, calling `watch` at every
/// control step.
pub fn run(
    mut sim: Simulator,
    link: &Link,
    options: &LiveOptions,
    stop: &AtomicBool,
    recorder: Option<&Recorder>,
    mut watch: impl FnMut(&ControlStep),
) -> LiveReport {
    let record = |time: f64, r: Record| {
        if let Some(recorder) = recorder {
            recorder.record(time, &r);
        }
    };
    let settings = &options.settings;
    let mut arbiter = Arbiter::new(settings.arbiter.clone());
    let mut tracker = Tracker::new(settings.tracker.clone());
    let mut mapping = MappingThread::start(settings.fastslam.clone());
    let reconstruction = ReconstructionThread::start(ReconConfig::default());
    let mut reconstruction_failed = false;
    let laser_position = sim.laser().config().position;
    let mount = Pose2::new(laser_position[0], laser_position[1], 0.0);
    let mut surroundings = Surroundings::default();
    let mut here = Whereabouts {
        tracker: Pose2::default(),
        estimate: None,
    };
    let mut fault: Option<&'static str> = None;
    let mut autonomy = AutonomyStage::new(settings.explorer.clone());
    let mut perception = Perception::new(&settings.explorer);
    // Whether the explorer aims the arm now (it gives it back when autonomy stops).
    let mut aiming = false;
    let mut obstacles = Vec::new();
    let mut stores = Stores::default();
    let mut scan = ScanHere::default();
    let mut keyframes = 0u64;
    // The newest scan while a keyframe is under way, taken with it.
    let mut last_scan: Option<crate::sense::LaserScan> = None;
    let mut map_due = 0.0;
    let mut last_truth: Option<Pose2> = None;
    let mut report = LiveReport::default();
    let mut last_hold = None;
    let mut telemetry_due = 0.0;
    let mut telemetry_seq = 0;
    let mut commanded = Twist::ZERO;
    // The loop runs at every sensor event; the IMU's are the most frequent, so a velocity set now
    // holds until about one IMU period later. It must still be valid then: a teleop command
    // that would outlive the deadman before the next step is dropped now.
    let control_period = 1.0 / sim.config().imu.rate_hz.max(1.0);
    record(sim.time(), Record::Session { control_period });
    let start = Instant::now();
    let start_time = sim.time();
    let failed = |fault: &mut Option<&'static str>, stage: &'static str, now: f64| {
        if fault.is_none() {
            *fault = Some(stage);
            link.broadcast(&AgentMessage::Event(Event {
                stamp: now,
                severity: Severity::Error,
                text: format!("{}", Hold::Fault(stage)),
            }));
        }
    };
    loop {
        let event = sim.next_event();
        let now = event.sensor.time();
        if stop.load(Ordering::Relaxed) || options.duration.is_some_and(|d| now - start_time >= d) {
            break;
        }
        if options.real_time {
            let due = Duration::from_secs_f64((now - start_time).max(0.0));
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        for link_event in link.poll() {
            // A station that just joined or resynced gets its tiles now, not a round later.
            if matches!(
                link_event,
                LinkEvent::Connected { .. } | LinkEvent::Resync { .. }
            ) {
                map_due = now;
            }
            record(
                now,
                Record::Link {
                    time: now,
                    event: link_event.clone(),
                },
            );
            if let Some(at) = handle_link_event(
                link,
                &mut arbiter,
                &mut stores,
                link_event,
                now,
                &mut report,
            ) {
                scan.asked(at, &settings.safety, &settings.arbiter);
            }
        }
        match mapping.estimates() {
            Ok(estimates) => {
                for e in estimates {
                    record(
                        now,
                        Record::Slam {
                            index: e.index,
                            pose: e.pose,
                        },
                    );
                    if let Some(moved) = stores.keyframes.replace(&e.keyframes) {
                        link.broadcast(&moved);
                    }
                    if !e.keyframes.is_empty()
                        && reconstruction
                            .send(ToReconstruction::Moved(e.keyframes.clone()))
                            .is_err()
                    {
                        reconstruction_lost(link, &mut reconstruction_failed, now);
                    }
                    here.estimate = Some(e);
                }
            }
            Err(_) => failed(&mut fault, "SLAM", now),
        }
        match &event.sensor {
            SensorEvent::Laser(laser) => {
                if scan.under_way() {
                    last_scan = Some(laser.clone());
                }
                surroundings = Surroundings::from_scan(laser, mount, settings.safety.min_range);
                let update = tracker.track(laser, mount, None, None);
                here.tracker = update.pose;
                let index = report.scans as usize;
                let mapped = fault.is_none()
                    && mapping
                        .scan(TrackedScan {
                            index,
                            scan: laser.clone(),
                            mount,
                            increment: update.increment,
                            tracker: update.pose,
                        })
                        .unwrap_or_else(|_| {
                            failed(&mut fault, "SLAM", now);
                            false
                        });
                record(
                    now,
                    Record::Laser {
                        scan: laser.clone(),
                        mount,
                        mapped,
                    },
                );
                record(now, Record::Pose(update.pose));
                obstacles = scan_points(laser, here.map_pose().compose(&mount));
                // What the depth camera found below the laser stops the robot too, and the
                // explorer goes round it.
                let map = here.estimate.as_ref().map(|e| &e.map);
                surroundings.add_obstacles(perception.for_safety(here.map_pose(), map));
                obstacles.extend(perception.for_local_grid(here.map_pose().position(), map));
                report.scans += 1;
                // One pose per scan tracked.
                link.broadcast(&AgentMessage::Pose(PoseUpdate {
                    seq: report.scans,
                    stamp: now,
                    pose: here.map_pose().into(),
                    covariance: [0.0; 9],
                    sent_wall_time: wall_time(),
                }));
            }
            SensorEvent::Odometry(o) => record(now, Record::Odometry(*o)),
            SensorEvent::Imu(i) => {
                record(now, Record::Imu(*i));
                perception.imu(i);
            }
            // The thermal frame waits for the depth frame of the same moment; it changes
            // nothing else, so there is no control step for it (replay has none either).
            SensorEvent::Thermal(frame) => {
                perception.thermal(frame);
                continue;
            }
            SensorEvent::Rgbd(frame) => {
                let camera_in_base = sim.config().arm.camera_in_base(frame.arm.joints);
                let keyframe = scan.waiting_for_frame();
                if keyframe {
                    keyframes += 1;
                    record(
                        now,
                        Record::Keyframe {
                            id: keyframes,
                            frame: frame.clone(),
                            camera_in_base: camera_in_base.into(),
                        },
                    );
                    let robot = here.map_pose();
                    match keyframe::pack(keyframes, frame, robot, camera_in_base) {
                        Ok(k) => {
                            record(
                                now,
                                Record::KeyframePlaced {
                                    id: keyframes,
                                    placed_by: here.estimate.as_ref().map(|e| e.index),
                                    camera_pose: k.header.camera_pose,
                                },
                            );
                            stores.keyframes.add(k, camera_in_base, robot);
                            let job = KeyframeJob {
                                id: keyframes,
                                frame: (**frame).clone(),
                                robot,
                                camera_in_base,
                                // The robot stands for a keyframe: the latest scan saw what
                                // the camera sees, from the same pose.
                                scan: last_scan.take().map(|s| (s, mount)),
                            };
                            if reconstruction
                                .send(ToReconstruction::Keyframe(Box::new(job)))
                                .is_err()
                            {
                                reconstruction_lost(link, &mut reconstruction_failed, now);
                            }
                        }
                        Err(e) => link.broadcast(&AgentMessage::Event(Event {
                            stamp: now,
                            severity: Severity::Error,
                            text: format!("scan here: {e}"),
                        })),
                    }
                    // The filter places it from now on, whether or not it could be packed.
                    let latest = (report.scans as usize).saturating_sub(1);
                    if mapping.keyframe(keyframes, latest, here.tracker).is_err() {
                        failed(&mut fault, "SLAM", now);
                    }
                    scan.done();
                }
                let seen = perception.rgbd(frame, here.map_pose(), camera_in_base);
                let victims: Vec<([f64; 2], f64)> = seen
                    .victims
                    .iter()
                    .map(|v| ([v.position.x, v.position.y], v.temperature))
                    .collect();
                // Every frame, for replay to step where the live loop stepped.
                record(
                    now,
                    Record::Perceived {
                        time: now,
                        keyframe,
                        low: seen.low,
                        victims: victims.clone(),
                    },
                );
                let stop =
                    victims_seen(&mut stores.landmarks, &victims, now, arbiter.mode(), |m| {
                        link.broadcast(&m)
                    });
                // A keyframe is the evidence of the victims it shows, those just found included.
                if keyframe {
                    let camera: Pose3 =
                        keyframe::camera_pose(here.map_pose(), camera_in_base).into();
                    for id in victims_in_view(&stores.landmarks, frame, &camera) {
                        if let Some(news) = stores.landmarks.add_evidence(id, keyframes) {
                            link.broadcast(&news);
                        }
                    }
                }
                // A victim seen in a keyframe is in it already.
                if stop && !keyframe {
                    scan.asked(now, &settings.safety, &settings.arbiter);
                }
            }
        }
        match reconstruction.results() {
            Ok(results) => {
                for result in results {
                    match result {
                        FromReconstruction::Refined {
                            id,
                            camera_in_base,
                            planes,
                            ..
                        } => {
                            if let Some(moved) = stores.keyframes.refine(id, camera_in_base) {
                                link.broadcast(&moved);
                            }
                            stores.planes.put(planes);
                        }
                        FromReconstruction::Planes(planes) => stores.planes.put(planes),
                    }
                }
            }
            Err(_) => reconstruction_lost(link, &mut reconstruction_failed, now),
        }
        offer_keyframes(link, &mut stores.keyframes);
        offer_planes(link, &mut stores.planes);
        let map = here.estimate.as_ref().map(|e| &e.map);
        let mode = arbiter.mode();
        if let Some(decision) = autonomy.step(now, mode, here.map_pose(), map, &obstacles, |m| {
            perception.for_plans(m)
        }) {
            let gaze = &settings.explorer.gaze;
            if gaze.enabled {
                sim.aim_arm(Some(aim(gaze, here.map_pose(), decision.waypoint, now)));
                aiming = true;
            }
            if decision.scan_here {
                scan.asked(now, &settings.safety, &settings.arbiter);
            }
            if let Some(text) = &decision.event {
                link.broadcast(&AgentMessage::Event(Event {
                    stamp: now,
                    severity: Severity::Info,
                    text: format!("autonomy: {text}"),
                }));
            }
        }
        if aiming && !matches!(mode, Mode::Autonomy(_)) {
            sim.aim_arm(None);
            aiming = false;
        }
        for message in autonomy.state_due(now, arbiter.mode()) {
            publish_autonomy(link, &message);
        }
        let (asked, safe, arbiter_hold, safety_hold) = motor_command(
            &arbiter,
            &settings.safety,
            &surroundings,
            now,
            control_period,
            autonomy.asked(),
        );
        autonomy.commanded(safe);
        let (safe, safety_hold) = scan.hold(safe, safety_hold);
        let (safe, safety_hold) = match fault {
            Some(stage) => (Twist::ZERO, Some(Hold::Fault(stage))),
            None => (safe, safety_hold),
        };
        if scan.frame_due(now) {
            sim.request_rgbd();
        }
        let hold = arbiter_hold.or(safety_hold);
        if safe != commanded {
            sim.set_command(safe);
            commanded = safe;
            record(now, Record::Motors(safe));
        }
        // Said once when the safety layer starts holding the robot for a new reason, not at
        // every step while it approaches a wall.
        let kind = safety_hold.map(|h| std::mem::discriminant(&h));
        if let Some(h) = safety_hold
            && kind != last_hold
        {
            link.broadcast(&AgentMessage::Event(Event {
                stamp: now,
                severity: Severity::Warning,
                text: format!("safety layer: {h}"),
            }));
        }
        last_hold = kind;
        if now >= telemetry_due {
            telemetry_due = now + 1.0 / settings.live.telemetry_rate.max(0.1);
            telemetry_seq += 1;
            link.broadcast(&AgentMessage::Telemetry(Telemetry {
                seq: telemetry_seq,
                stamp: now,
                commanded: Teleop {
                    linear: safe.linear,
                    angular: safe.angular,
                },
                nearest_obstacle: surroundings.nearest(),
                safety_stop: safety_hold.is_some() && safe.is_zero() && !asked.is_zero(),
                battery: None,
                slam_real_time_factor: here.estimate.as_ref().map_or(0.0, |e| e.real_time_factor),
                roll_pitch: {
                    let (roll, pitch) = perception.attitude();
                    [roll, pitch]
                },
            }));
        }
        if now >= map_due {
            map_due = now + settings.live.map_period;
            if let Some(e) = &here.estimate {
                stores.map.refresh(&e.map);
                record(
                    now,
                    Record::Map {
                        index: e.index,
                        hash: stores.map.map_hash(),
                    },
                );
            }
            report.tiles_sent += publish_map(link, &mut stores.map, settings.fastslam.resolution);
        }
        let truth = event.truth.robot.to_pose2();
        if let Some(before) = last_truth {
            report.distance += truth.position().distance(before.position());
        }
        last_truth = Some(truth);
        watch(&ControlStep {
            time: now,
            asked,
            commanded: safe,
            hold,
            truth,
            estimate: here.map_pose(),
            last_command: report.last_command,
        });
        report.seconds = now - start_time;
    }
    // Whatever ended the run, the robot is left standing.
    sim.set_command(Twist::ZERO);
    report
}

/// Makes a landmark of each victim the thermal camera found for the first time and sends it
/// with `send`; whether autonomy should stop and scan there (it does at every victim it sees).
pub(crate) fn victims_seen(
    landmarks: &mut LandmarkStore,
    victims: &[([f64; 2], f64)],
    now: f64,
    mode: Mode,
    mut send: impl FnMut(AgentMessage),
) -> bool {
    for &(position, kelvin) in victims {
        if let Some(message) = landmarks.victim_found(position, kelvin, now) {
            send(message);
        }
    }
    !victims.is_empty() && matches!(mode, Mode::Autonomy(_))
}

/// Sends autonomy's state: the small state on the control stream; the path and the overlay,
/// which the next round replaces, only where the map queue has room.
fn publish_autonomy(link: &Link, message: &AgentMessage) {
    match message.lane() {
        proto::messages::Lane::Map => {
            for (station, _) in link.stations() {
                link.offer(station, message);
            }
        }
        _ => link.broadcast(message),
    }
}

/// What the robot keeps for the stations: map tiles, landmarks, keyframes, and who holds what.
#[derive(Default)]
struct Stores {
    map: MapSync,
    landmarks: LandmarkStore,
    keyframes: KeyframeStore,
    planes: PlaneStore,
}

impl Stores {
    /// A station joined or resynced holding `holdings`: it is due what it lacks. Landmarks and
    /// keyframe poses go now; tiles and keyframes as its queues take them.
    fn joined(&mut self, link: &Link, station: StationId, holdings: &proto::messages::Holdings) {
        self.map.joined(station, holdings);
        for news in self.landmarks.due(&holdings.landmarks) {
            link.send(station, &news);
        }
        if let Some(poses) = self.keyframes.joined(station, &holdings.keyframes) {
            link.send(station, &poses);
        }
        self.planes.joined(station);
    }
}

/// Victims this far from the camera (m) are too small in its image to be evidence.
const EVIDENCE_RANGE: f64 = 6.0;

/// The victims a frame taken by `camera` (optical frame, map) shows: in its view, within
/// [`EVIDENCE_RANGE`], and not behind what its depth image saw there.
pub fn victims_in_view(landmarks: &LandmarkStore, frame: &RgbdFrame, camera: &Pose3) -> Vec<u64> {
    let k = &frame.intrinsics;
    let to_camera = camera.inverse();
    landmarks
        .landmarks()
        .filter(|l| l.kind == proto::messages::LandmarkKind::Victim)
        .filter(|l| {
            // A victim lies on the floor: look at a point a little above it.
            let p = glam::DVec3::new(l.position.x, l.position.y, l.position.z + 0.15);
            let q = to_camera.transform_point(p);
            if !(0.3..EVIDENCE_RANGE).contains(&q.z) {
                return false;
            }
            let u = q.x / q.z * k.fx + k.cx;
            let v = q.y / q.z * k.fy + k.cy;
            if u < 0.0 || v < 0.0 || u >= f64::from(k.width) || v >= f64::from(k.height) {
                return false;
            }
            let seen = f64::from(frame.depth[v as usize * k.width as usize + u as usize]);
            // No reading there, or one at or beyond the victim: nothing stands in between.
            seen <= 0.0 || seen >= q.z - 0.5
        })
        .map(|l| l.id)
        .collect()
}

/// Says once that the reconstruction stage stopped: keyframes go on, unrefined and without
/// planes; nothing that moves the robot depends on it.
fn reconstruction_lost(link: &Link, said: &mut bool, now: f64) {
    if !*said {
        *said = true;
        link.broadcast(&AgentMessage::Event(Event {
            stamp: now,
            severity: Severity::Error,
            text: "the reconstruction stage stopped: keyframes are no longer refined or cut into planes".into(),
        }));
    }
}

/// Offers each station the plane sets it lacks in their latest form, as far as its map queue
/// has room.
fn offer_planes(link: &Link, store: &mut PlaneStore) {
    if store.is_empty() {
        return;
    }
    for (station, _) in link.stations() {
        let due: Vec<(u64, PlaneSet)> = store
            .due(station)
            .into_iter()
            .map(|(revision, set)| (revision, set.clone()))
            .collect();
        for (revision, set) in due {
            let keyframe = set.keyframe;
            if !link.offer(station, &AgentMessage::Planes(set)) {
                break;
            }
            store.sent(station, keyframe, revision);
        }
    }
}

/// Offers each station the keyframes it lacks, as far as its queue has room.
fn offer_keyframes(link: &Link, store: &mut KeyframeStore) {
    if store.is_empty() {
        return;
    }
    for (station, _) in link.stations() {
        let due: Vec<_> = store.due(station).into_iter().cloned().collect();
        for k in due {
            let id = k.header.id;
            if !link.offer(station, &AgentMessage::Keyframe(Box::new(k))) {
                break;
            }
            store.sent(station, id);
        }
    }
}

/// Sends each station the tiles it lacks, then the map's hash; returns the tiles sent.
fn publish_map(link: &Link, sync: &mut MapSync, resolution: f64) -> u64 {
    let mut sent = 0;
    let info = AgentMessage::MapInfo(MapInfo {
        resolution,
        tile_side: TILE as u32,
        tiles: sync.tiles() as u32,
        map_hash: sync.map_hash(),
    });
    for (station, _) in link.stations() {
        let due: Vec<_> = sync.due(station).into_iter().cloned().collect();
        let mut complete = true;
        for tile in due {
            let (key, hash) = (tile.key, tile.hash);
            if link.offer(station, &AgentMessage::MapTile(tile)) {
                sync.sent(station, key, hash);
                sent += 1;
            } else {
                // Queue full: the rest go next round.
                complete = false;
                break;
            }
        }
        if complete {
            link.offer(station, &info);
        }
    }
    sent
}

/// What the robot answers a command from `station` (named `name`) at `now`, with the arbiter
/// and the landmarks updated, and what to tell every station of it (shared by the live loop and
/// replay).
pub fn decide(
    arbiter: &mut Arbiter,
    landmarks: &mut LandmarkStore,
    station: StationId,
    name: &str,
    now: f64,
    command: &proto::messages::Command,
) -> (AckResult, Option<AgentMessage>) {
    let outcome = match &command.body {
        CommandBody::MarkLandmark(mark) => landmarks.mark(mark, name, now).map(Some),
        CommandBody::EditLandmark(edit) => landmarks.edit(edit, name).map(Some),
        _ => {
            return (
                arbiter
                    .handle(station, name, now, command)
                    .unwrap_or(AckResult::Done),
                None,
            );
        }
    };
    match outcome {
        Ok(news) => (AckResult::Done, news),
        Err(why) => (AckResult::Refused(why), None),
    }
}

/// The velocity for the motors at `now` (shared by the live loop and replay): the arbiter's
/// (teleop valid until the next control step, or what autonomy asks), limited by the safety
/// layer.
pub fn motor_command(
    arbiter: &Arbiter,
    safety: &SafetyConfig,
    surroundings: &Surroundings,
    now: f64,
    control_period: f64,
    autonomy: Option<Twist>,
) -> (Twist, Twist, Option<Hold>, Option<Hold>) {
    let (asked, arbiter_hold) = arbiter.velocity(now + control_period, autonomy);
    let (safe, safety_hold) = safety::limit(safety, surroundings, asked, now);
    (asked, safe, arbiter_hold, safety_hold)
}

/// "Scan here": the robot stands still from the command until its keyframe is taken, which is
/// asked once it has had time to brake to a stop.
#[derive(Clone, Copy, Debug, Default)]
pub struct ScanHere {
    /// When to take the frame (s), while a scan is under way.
    frame_at: Option<f64>,
    requested: bool,
}

impl ScanHere {
    /// A scan was asked at `now`.
    pub fn asked(&mut self, now: f64, safety: &SafetyConfig, arbiter: &ArbiterConfig) {
        if self.frame_at.is_none() {
            let braking = arbiter.max_linear / safety.braking.max(1e-3) + safety.reaction_time;
            self.frame_at = Some(now + braking);
            self.requested = false;
        }
    }

    /// The motors' command while a scan is under way: nothing.
    pub fn hold(&self, command: Twist, hold: Option<Hold>) -> (Twist, Option<Hold>) {
        if self.frame_at.is_some() {
            (Twist::ZERO, Some(Hold::Scanning))
        } else {
            (command, hold)
        }
    }

    /// Whether to ask the camera for the frame now (once per scan).
    pub fn frame_due(&mut self, now: f64) -> bool {
        if self.frame_at.is_some_and(|t| now >= t) && !self.requested {
            self.requested = true;
            return true;
        }
        false
    }

    /// Whether a scan is under way: the robot brakes, stands, and waits for its frame.
    pub fn under_way(&self) -> bool {
        self.frame_at.is_some()
    }

    /// Whether the next RGB-D frame is the scan's.
    pub fn waiting_for_frame(&self) -> bool {
        self.requested
    }

    /// The keyframe is taken: the robot may move again.
    pub fn done(&mut self) {
        *self = Self::default();
    }
}

/// Handles one link event; returns the time of an accepted "scan here".
fn handle_link_event(
    link: &Link,
    arbiter: &mut Arbiter,
    stores: &mut Stores,
    event: LinkEvent,
    now: f64,
    report: &mut LiveReport,
) -> Option<f64> {
    let mut scan = None;
    match event {
        LinkEvent::Connected {
            station, holdings, ..
        } => {
            link.send(station, &control_state(arbiter, station));
            stores.joined(link, station, &holdings);
        }
        LinkEvent::Resync { station, holdings } => stores.joined(link, station, &holdings),
        LinkEvent::Disconnected { station } => {
            stores.map.left(station);
            stores.keyframes.left(station);
            stores.planes.left(station);
            let controlled = arbiter.controller().is_some_and(|(id, _)| id == station);
            arbiter.disconnected(station);
            if controlled {
                publish_control(link, arbiter);
            }
        }
        LinkEvent::Command {
            station,
            name,
            command,
        } => {
            report.commands += 1;
            report.last_command = Some(now);
            let (result, news) = decide(
                arbiter,
                &mut stores.landmarks,
                station,
                &name,
                now,
                &command,
            );
            if command.body == CommandBody::ScanHere && result == AckResult::Done {
                scan = Some(now);
            }
            if let Some(news) = news {
                link.broadcast(&news);
            }
            link.send(
                station,
                &AgentMessage::Ack(Ack {
                    seq: command.seq,
                    result,
                }),
            );
            if !matches!(command.body, CommandBody::Teleop(_)) {
                publish_control(link, arbiter);
            }
        }
    }
    scan
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_take_partial_sections_and_name_a_wrong_key() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("live.toml");
        std::fs::write(
            &path,
            "[arbiter]\nautonomy_without_link = false\n\n[live]\nmap_period = 2.0\n",
        )
        .unwrap();
        let s = LiveSettings::load(&path).unwrap();
        assert!(!s.arbiter.autonomy_without_link);
        assert_eq!(s.arbiter.deadman, 0.3);
        assert_eq!(s.live.map_period, 2.0);
        assert_eq!(s.live.telemetry_rate, 5.0);
        std::fs::write(&path, "[safety]\nstop_distance = 0.2\n").unwrap();
        let err = LiveSettings::load(&path).unwrap_err().to_string();
        assert!(
            err.contains("live.toml") && err.contains("stop_distance"),
            "{err}"
        );
        assert!(err.contains("line 2"), "{err}");
    }
}
