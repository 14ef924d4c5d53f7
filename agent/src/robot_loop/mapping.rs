//! The SLAM stage of the live robot: FastSLAM over the scans the control loop has tracked, on its
//! own thread so that a filter update (tens of milliseconds, particles in parallel) never delays
//! a motor command. The loop hands every scan over a bounded queue; when the queue is full (the
//! filter is behind) the scan's motion is carried into the next scan handed over, so the filter
//! skips scans but never loses motion. After each filter update the thread sends its estimate
//! back: the best particle's pose and map, and the poses of the keyframes taken so far as that
//! particle has them (so keyframes follow the filter's corrections).
//!
//! [`Mapper`] is the stage itself, run the same way by the thread ([`MappingThread`], on the
//! robot), inline ([`InlineMapping`], in lockstep) and by replay. [`FixedPoseMapping`] maps along
//! an external localisation system's fixes instead.

use super::closure::Correction;
use super::scan_poses::ScanPoses;
use super::stage_thread::StageThread;
use super::stages::{SlamStage, StageStopped};
use crate::geom::Pose2;
use crate::record::SlamTiming;
use crate::sense::{LaserScan, PoseFix};
use crate::slam::fastslam::{FastSlam, FastSlamConfig, integrate_scan};
use crate::slam::grid::{LogOdds, OccupancyGrid};
use std::sync::Arc;
use std::time::Instant;

/// Landmarks ride along the SLAM path as keyframes do, so that a correction of the path moves
/// them too: a landmark is placed under its landmark id with this bit set, a keyframe under its
/// own id.
pub const LANDMARK_ANCHOR: u64 = 1 << 62;

/// One tracked scan for the filter.
#[derive(Clone, Debug)]
pub struct TrackedScan {
    /// The scan's index among all scans tracked (0 for the first).
    pub index: usize,
    /// The scan.
    pub scan: LaserScan,
    /// The laser's pose on the robot.
    pub mount: Pose2,
    /// The tracker's motion since the previous scan handed to the filter.
    pub increment: Pose2,
    /// The tracker's pose at this scan.
    pub tracker: Pose2,
}

/// What the control loop hands the SLAM stage.
#[derive(Clone, Debug)]
pub enum ToMapping {
    /// A scan.
    Scan(Box<TrackedScan>),
    /// A keyframe was taken at scan `scan`, where the tracker had the robot at `tracker`.
    Keyframe {
        /// The keyframe's id.
        id: u64,
        /// Index of the latest scan when it was taken.
        scan: usize,
        /// The tracker's pose then.
        tracker: Pose2,
    },
    /// Loop closure has corrected the path and the map: the filter goes on from them.
    Relocate(Arc<Correction>),
    /// The path as it stands now ([`Mapper::trajectory`]) is wanted on this channel.
    Path(std::sync::mpsc::Sender<Vec<(usize, Pose2)>>),
}

/// The filter's word after an update.
#[derive(Clone, Debug)]
pub struct Estimate {
    /// The scan it was updated with.
    pub index: usize,
    /// That scan's time (s).
    pub time: f64,
    /// The robot's pose in the map at that scan (best particle).
    pub pose: Pose2,
    /// The tracker's pose at that scan.
    pub tracker: Pose2,
    /// The best particle's map (tiles shared, not copied).
    pub map: OccupancyGrid,
    /// Each keyframe's robot pose in the map, as the best particle has it now (and each
    /// landmark's, under [`LANDMARK_ANCHOR`]).
    pub keyframes: Vec<(u64, Pose2)>,
    /// Filter updates so far.
    pub updates: usize,
    /// The loop-closure correction the filter last went on from (its version; 0: none), so
    /// that the graph can tell the jump it made in the path from the robot's motion.
    pub correction: usize,
    /// Seconds of data per second spent updating, over the run so far.
    pub real_time_factor: f64,
}

impl Estimate {
    /// The robot's pose in the map now, where the tracker has it at `tracker_now`: the filter's
    /// pose carried by the tracker's motion since.
    pub fn pose_now(&self, tracker_now: Pose2) -> Pose2 {
        self.pose
            .compose(&self.tracker.inverse().compose(&tracker_now))
    }
}

/// A loop closure's correction as the filter took it: the path up to `latest` is the
/// correction's, carried by the tracker past its own last scan.
struct Relocation {
    correction: Arc<Correction>,
    latest: usize,
    /// The tracker's and the robot's pose at `latest`.
    tracker_latest: Pose2,
    pose_latest: Pose2,
}

impl Relocation {
    /// The robot's pose at scan `scan` (`tracker` the tracker's pose then), up to `latest`.
    fn pose_at(&self, scan: usize, tracker: Pose2) -> Pose2 {
        match self.correction.poses.get(scan) {
            Some(pose) if scan <= self.correction.index => pose,
            _ => self.carried(tracker),
        }
    }

    /// The pose at `latest` carried by the tracker to where it has the robot at `tracker`.
    fn carried(&self, tracker: Pose2) -> Pose2 {
        self.pose_latest
            .compose(&self.tracker_latest.inverse().compose(&tracker))
    }
}

/// The SLAM stage: the filter, the tracker's poses at its updates and the keyframes to place.
pub struct Mapper {
    filter: FastSlam,
    /// The latest loop-closure correction taken.
    relocation: Option<Relocation>,
    /// Filter updates before the latest relocation (the count goes on across them).
    earlier_updates: usize,
    /// The tracker's pose at every scan taken.
    tracker_at: ScanPoses,
    keyframes: Vec<(u64, usize, Pose2)>,
    updates_seen: Option<usize>,
    first_time: Option<f64>,
    busy_seconds: f64,
}

impl Mapper {
    /// A filter building its map from nothing.
    pub fn new(config: FastSlamConfig) -> Self {
        Self {
            filter: FastSlam::new(config),
            relocation: None,
            earlier_updates: 0,
            tracker_at: ScanPoses::new(),
            keyframes: Vec::new(),
            updates_seen: None,
            first_time: None,
            busy_seconds: 0.0,
        }
    }

    /// Takes one input; after a filter update (or the first scan), the new estimate.
    pub fn take(&mut self, input: ToMapping) -> Option<Estimate> {
        let s = match input {
            ToMapping::Keyframe { id, scan, tracker } => {
                self.keyframes.push((id, scan, tracker));
                return None;
            }
            ToMapping::Relocate(c) => return Some(self.relocate(c)),
            ToMapping::Path(reply) => {
                // The asker may have gone: nothing is lost.
                let _ = reply.send(self.trajectory());
                return None;
            }
            ToMapping::Scan(s) => s,
        };
        let started = Instant::now();
        self.filter.process(s.index, &s.scan, s.mount, s.increment);
        self.tracker_at.push(s.index, s.tracker);
        self.busy_seconds += started.elapsed().as_secs_f64();
        let first = *self.first_time.get_or_insert(s.scan.time);
        let updates = self.updates();
        if self.updates_seen == Some(updates) {
            return None;
        }
        self.updates_seen = Some(updates);
        Some(Estimate {
            index: s.index,
            time: s.scan.time,
            pose: self.filter.best_pose(),
            tracker: s.tracker,
            map: self.filter.best_map().clone(),
            keyframes: self.keyframe_poses(),
            updates,
            real_time_factor: (s.scan.time - first) / self.busy_seconds.max(1e-9),
            correction: self.correction_version(),
        })
    }

    /// Goes on from a loop closure's map, the robot where the corrected path has it now; the
    /// estimate that says so.
    fn relocate(&mut self, correction: Arc<Correction>) -> Estimate {
        let (latest, tracker_latest) = self
            .tracker_at
            .last()
            .unwrap_or((correction.index, correction.tracker));
        let at_index = correction.poses.get(correction.index).unwrap_or_default();
        // The graph may lag the filter by a few scans: the tracker carries it on.
        let pose_latest = at_index.compose(&correction.tracker.inverse().compose(&tracker_latest));
        self.earlier_updates += self.filter.updates();
        self.filter = FastSlam::relocated(
            self.filter.config().clone(),
            correction.map.clone(),
            pose_latest,
        );
        let map = correction.map.clone();
        self.relocation = Some(Relocation {
            correction,
            latest,
            tracker_latest,
            pose_latest,
        });
        Estimate {
            index: latest,
            time: 0.0,
            pose: pose_latest,
            tracker: tracker_latest,
            map,
            keyframes: self.keyframe_poses(),
            updates: self.updates(),
            real_time_factor: 0.0,
            correction: self.correction_version(),
        }
    }

    /// The version of the latest correction taken (0: none).
    fn correction_version(&self) -> usize {
        self.relocation.as_ref().map_or(0, |r| r.correction.version)
    }

    /// The robot's pose at each of `scans` (index, tracker pose): the latest loop closure's up
    /// to where it was taken, the best particle's after (carried from the closure until the
    /// filter has updated), the tracker's before the first update.
    fn placed(&self, scans: &[(usize, Pose2)]) -> Vec<Pose2> {
        let filter = self
            .filter
            .best_poses_at(scans, |k| self.tracker_at_scan(k));
        scans
            .iter()
            .zip(filter)
            .map(|(&(scan, tracker), pose)| match &self.relocation {
                Some(r) if scan <= r.latest => r.pose_at(scan, tracker),
                Some(r) => pose.unwrap_or_else(|| r.carried(tracker)),
                None => pose.unwrap_or(tracker),
            })
            .collect()
    }

    /// Each keyframe's robot pose in the map, as the best particle has it now (the tracker's,
    /// for one taken before the first update).
    pub fn keyframe_poses(&self) -> Vec<(u64, Pose2)> {
        let scans: Vec<(usize, Pose2)> = self.keyframes.iter().map(|k| (k.1, k.2)).collect();
        self.keyframes
            .iter()
            .zip(self.placed(&scans))
            .map(|(k, pose)| (k.0, pose))
            .collect()
    }

    /// The robot's pose at every scan the filter took (scan index, pose), as the path stands
    /// now: the trajectory after every correction, not the poses as they were sent. Scans
    /// before the filter's first update have none (but those a loop closure placed).
    pub fn trajectory(&self) -> Vec<(usize, Pose2)> {
        let scans: Vec<(usize, Pose2)> = self.tracker_at.iter().collect();
        let filter = self
            .filter
            .best_poses_at(&scans, |k| self.tracker_at_scan(k));
        scans
            .iter()
            .zip(filter)
            .filter_map(|(&(index, tracker), pose)| {
                let pose = match &self.relocation {
                    Some(r) if index <= r.latest => r.pose_at(index, tracker),
                    Some(r) => pose.unwrap_or_else(|| r.carried(tracker)),
                    None => pose?,
                };
                Some((index, pose))
            })
            .collect()
    }

    /// Filter updates so far.
    pub fn updates(&self) -> usize {
        self.earlier_updates + self.filter.updates()
    }

    /// The best particle's map now.
    pub fn map(&self) -> &OccupancyGrid {
        self.filter.best_map()
    }

    fn tracker_at_scan(&self, index: usize) -> Option<Pose2> {
        self.tracker_at.get(index)
    }
}

/// How many scans may wait for the filter (at 40 Hz: two seconds).
const QUEUE: usize = 80;

/// The SLAM thread, as the control loop sees it.
pub struct MappingThread {
    stage: StageThread<ToMapping, Estimate>,
    /// Motion of scans the filter could not take yet.
    carried: Option<Pose2>,
}

/// The SLAM thread has stopped (it panicked): the robot must not drive on a dead map.
const STOPPED: StageStopped = StageStopped("SLAM");

impl MappingThread {
    /// Starts the thread.
    pub fn start(config: FastSlamConfig) -> Self {
        let stage = StageThread::start("slam", Some(QUEUE), STOPPED, move || {
            // The particles are updated in parallel on all cores but one: the control loop and
            // the link keep a core, so a filter update never delays a pose or a motor command.
            let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(cores.saturating_sub(1).max(1))
                .thread_name(|i| format!("slam particles {i}"))
                .build();
            let mut mapper = Mapper::new(config);
            move |input| match &pool {
                Ok(pool) => pool.install(|| mapper.take(input)),
                Err(_) => mapper.take(input),
            }
        });
        Self {
            stage,
            carried: None,
        }
    }

    /// Hands over a tracked scan (its `increment` the motion since the previous scan); returns
    /// whether the filter took it (false: it is behind, and the motion waits for the next).
    pub fn scan(&mut self, mut scan: TrackedScan) -> Result<bool, StageStopped> {
        if let Some(carried) = self.carried.take() {
            scan.increment = carried.compose(&scan.increment);
        }
        let increment = scan.increment;
        let taken = self.stage.try_send(ToMapping::Scan(Box::new(scan)))?;
        if !taken {
            self.carried = Some(increment);
        }
        Ok(taken)
    }

    /// Tells the filter a keyframe was taken (waits for room: keyframes are never dropped).
    pub fn keyframe_taken(&self, id: u64, scan: usize, tracker: Pose2) -> Result<(), StageStopped> {
        self.stage.send(ToMapping::Keyframe { id, scan, tracker })
    }

    /// The estimates that arrived since the last call, oldest first.
    pub fn ready(&self) -> Result<Vec<Estimate>, StageStopped> {
        self.stage.results()
    }
}

impl SlamStage for MappingThread {
    fn scan(&mut self, scan: TrackedScan) -> Result<bool, StageStopped> {
        MappingThread::scan(self, scan)
    }

    fn relocate(&mut self, correction: Arc<Correction>) -> Result<(), StageStopped> {
        // Waits for room: a correction is never dropped.
        self.stage.send(ToMapping::Relocate(correction))
    }

    fn keyframe(&mut self, id: u64, scan: usize, tracker: Pose2) -> Result<(), StageStopped> {
        self.keyframe_taken(id, scan, tracker)
    }

    fn estimates(&mut self) -> Result<Vec<Estimate>, StageStopped> {
        self.ready()
    }

    fn path(&mut self) -> Result<Vec<(usize, Pose2)>, StageStopped> {
        // Waits behind the scans queued before: the path they end.
        let (reply, answer) = std::sync::mpsc::channel();
        self.stage.send(ToMapping::Path(reply))?;
        answer.recv().map_err(|_| STOPPED)
    }

    fn timing(&self) -> SlamTiming {
        SlamTiming::Thread
    }
}

/// The SLAM stage run inline: every scan taken and answered at once (lockstep runs, which must
/// give the same figures however fast the machine is).
pub struct InlineMapping {
    /// The stage.
    pub mapper: Mapper,
    ready: Vec<Estimate>,
}

impl InlineMapping {
    /// A filter building its map from nothing.
    pub fn new(config: FastSlamConfig) -> Self {
        Self {
            mapper: Mapper::new(config),
            ready: Vec::new(),
        }
    }
}

impl SlamStage for InlineMapping {
    fn scan(&mut self, scan: TrackedScan) -> Result<bool, StageStopped> {
        if let Some(e) = self.mapper.take(ToMapping::Scan(Box::new(scan))) {
            self.ready.push(e);
        }
        Ok(true)
    }

    fn relocate(&mut self, correction: Arc<Correction>) -> Result<(), StageStopped> {
        self.ready
            .extend(self.mapper.take(ToMapping::Relocate(correction)));
        Ok(())
    }

    fn keyframe(&mut self, id: u64, scan: usize, tracker: Pose2) -> Result<(), StageStopped> {
        self.mapper.take(ToMapping::Keyframe { id, scan, tracker });
        Ok(())
    }

    fn estimates(&mut self) -> Result<Vec<Estimate>, StageStopped> {
        Ok(std::mem::take(&mut self.ready))
    }

    fn path(&mut self) -> Result<Vec<(usize, Pose2)>, StageStopped> {
        Ok(self.mapper.trajectory())
    }

    fn timing(&self) -> SlamTiming {
        SlamTiming::Inline
    }

    fn answers_at_once(&self) -> bool {
        true
    }
}

/// Mapping along an external localisation system's fixes (a motion-capture arena; the
/// simulator's truth, to judge exploration apart from localisation): each scan is laid into
/// the map at the latest fix, and the estimate is that fix.
pub struct FixedPoseMapping {
    map: OccupancyGrid,
    max_range: f64,
    log_odds: LogOdds,
    fix: Option<PoseFix>,
    keyframes: Vec<(u64, Pose2)>,
    /// (scan index, pose) of every scan laid in.
    trajectory: Vec<(usize, Pose2)>,
    updates: usize,
    ready: Vec<Estimate>,
}

impl FixedPoseMapping {
    /// An empty map at the filter's resolution and range.
    pub fn new(config: &FastSlamConfig) -> Self {
        Self {
            map: OccupancyGrid::new(config.resolution),
            max_range: config.max_range,
            log_odds: LogOdds::default(),
            fix: None,
            keyframes: Vec::new(),
            trajectory: Vec::new(),
            updates: 0,
            ready: Vec::new(),
        }
    }
}

impl FixedPoseMapping {
    /// The map laid along the fixes.
    pub fn map(&self) -> &OccupancyGrid {
        &self.map
    }

    /// The pose of every scan laid in (scan index, pose).
    pub fn trajectory(&self) -> &[(usize, Pose2)] {
        &self.trajectory
    }

    /// Each keyframe's robot pose.
    pub fn keyframe_poses(&self) -> &[(u64, Pose2)] {
        &self.keyframes
    }
}

impl SlamStage for FixedPoseMapping {
    fn scan(&mut self, scan: TrackedScan) -> Result<bool, StageStopped> {
        let Some(fix) = self.fix else {
            return Ok(true);
        };
        integrate_scan(
            &mut self.map,
            &scan.scan,
            fix.pose.compose(&scan.mount),
            self.max_range,
            &self.log_odds,
        );
        self.updates += 1;
        self.trajectory.push((scan.index, fix.pose));
        self.ready.push(Estimate {
            index: scan.index,
            time: scan.scan.time,
            pose: fix.pose,
            tracker: scan.tracker,
            map: self.map.clone(),
            keyframes: self.keyframes.clone(),
            updates: self.updates,
            real_time_factor: 0.0,
            correction: 0,
        });
        Ok(true)
    }

    fn keyframe(&mut self, id: u64, _scan: usize, _tracker: Pose2) -> Result<(), StageStopped> {
        if let Some(fix) = self.fix {
            self.keyframes.push((id, fix.pose));
        }
        Ok(())
    }

    fn fix(&mut self, fix: PoseFix) {
        self.fix = Some(fix);
    }

    fn needs_tracker(&self) -> bool {
        false
    }

    fn estimates(&mut self) -> Result<Vec<Estimate>, StageStopped> {
        Ok(std::mem::take(&mut self.ready))
    }

    fn path(&mut self) -> Result<Vec<(usize, Pose2)>, StageStopped> {
        Ok(self.trajectory.clone())
    }

    fn timing(&self) -> SlamTiming {
        SlamTiming::FixedPose
    }

    fn answers_at_once(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sense::sim::world::load_world;
    use crate::sense::sim::{SimConfig, Simulator};
    use crate::sense::{SensorEvent, Twist};
    use crate::track::{Tracker, TrackerConfig};

    /// Drives the simulator's arena in an arc for `seconds` and hands every scan to `hand`.
    fn drive(seconds: f64, mut hand: impl FnMut(TrackedScan)) -> Pose2 {
        let mut config = SimConfig::default();
        config.rgbd.enabled = false;
        config.thermal.enabled = false;
        let world = load_world("arena", &config.robot).unwrap();
        let mut sim = Simulator::new(world, config, 3);
        let mut tracker = Tracker::new(TrackerConfig::default());
        let mount = {
            let p = sim.laser().config().position;
            Pose2::new(p[0], p[1], 0.0)
        };
        sim.set_command(Twist {
            linear: 0.3,
            angular: 0.15,
        });
        let mut index = 0;
        let start = sim.time();
        let mut truth = Pose2::default();
        while sim.time() - start < seconds {
            let event = sim.next_event();
            truth = event.truth.robot.to_pose2();
            if let SensorEvent::Laser(scan) = &event.sensor {
                let update = tracker.track(scan, mount, None, None);
                hand(TrackedScan {
                    index,
                    scan: scan.clone(),
                    mount,
                    increment: update.increment,
                    tracker: update.pose,
                });
                index += 1;
            }
        }
        truth
    }

    #[test]
    fn the_thread_gives_what_the_stage_gives_run_inline() {
        let config = FastSlamConfig {
            particles: 8,
            ..FastSlamConfig::default()
        };
        let mut inline = Mapper::new(config.clone());
        let mut thread = MappingThread::start(config);
        let (mut expected, mut got) = (Vec::new(), Vec::new());
        drive(6.0, |scan| {
            if let Some(e) = inline.take(ToMapping::Scan(Box::new(scan.clone()))) {
                expected.push((e.index, e.pose));
            }
            // Waits for room, handing the refused scan again with no motion of its own (its
            // motion is carried), so the thread takes the scans the inline stage took.
            let mut attempt = scan;
            while !thread.scan(attempt.clone()).unwrap() {
                std::thread::sleep(std::time::Duration::from_millis(1));
                attempt.increment = Pose2::default();
            }
            got.extend(
                thread
                    .estimates()
                    .unwrap()
                    .iter()
                    .map(|e| (e.index, e.pose)),
            );
        });
        assert!(thread.stage.finish(), "the SLAM thread ends cleanly");
        got.extend(
            thread
                .estimates()
                .unwrap_or_default()
                .iter()
                .map(|e| (e.index, e.pose)),
        );
        assert!(expected.len() > 5, "{} updates", expected.len());
        assert_eq!(got, expected);
    }

    #[test]
    fn a_stopped_thread_is_an_error_not_a_hang() {
        let mut thread = MappingThread::start(FastSlamConfig::default());
        assert!(thread.stage.finish(), "the SLAM thread ends cleanly");
        assert!(thread.estimates().is_err());
        assert!(thread.keyframe(1, 0, Pose2::default()).is_err());
    }

    #[test]
    fn a_keyframe_sits_where_the_robot_was_when_it_was_taken() {
        let mut mapper = Mapper::new(FastSlamConfig {
            particles: 8,
            ..FastSlamConfig::default()
        });
        let mut last = None;
        let mut at_keyframe = None;
        drive(8.0, |scan| {
            if scan.index == 120 {
                mapper.take(ToMapping::Keyframe {
                    id: 7,
                    scan: scan.index,
                    tracker: scan.tracker,
                });
            }
            let index = scan.index;
            if let Some(e) = mapper.take(ToMapping::Scan(Box::new(scan))) {
                if index <= 120 {
                    at_keyframe = Some(e.clone());
                }
                last = Some(e);
            }
        });
        let estimate = last.expect("the filter updated");
        assert_eq!(estimate.keyframes.len(), 1);
        let (id, placed) = estimate.keyframes[0];
        assert_eq!(id, 7);
        // About 3 s of 0.3 m/s from the start, well away from where the robot is now.
        let from_start = placed.position().length();
        assert!((0.6..1.2).contains(&from_start), "{placed:?}");
        assert!(
            estimate.pose.position().distance(placed.position()) > 0.5,
            "{:?} {placed:?}",
            estimate.pose
        );
        // Where the filter had the robot at the keyframe's scan, up to what it corrected since.
        let then = at_keyframe.expect("an update before the keyframe");
        let carried = then.pose_now(then.tracker);
        assert!(
            carried.position().distance(placed.position()) < 0.2,
            "{carried:?} {placed:?}"
        );
    }

    #[test]
    fn a_loop_closure_moves_the_path_the_keyframes_and_the_pose_with_it() {
        let mut mapper = Mapper::new(FastSlamConfig {
            particles: 8,
            ..FastSlamConfig::default()
        });
        let mut last_scan = None;
        drive(4.0, |scan| {
            if scan.index == 60 {
                mapper.take(ToMapping::Keyframe {
                    id: 3,
                    scan: scan.index,
                    tracker: scan.tracker,
                });
            }
            last_scan = Some((scan.index, scan.tracker));
            mapper.take(ToMapping::Scan(Box::new(scan)));
        });
        let (index, tracker) = last_scan.expect("scans");
        let before = mapper.keyframe_poses()[0].1;
        let path_before = mapper.trajectory();
        // The graph says the whole path lies 1 m further along x than the filter has it.
        let shifted = |p: Pose2| Pose2::new(p.x + 1.0, p.y, p.theta);
        let mut poses = ScanPoses::new();
        for &(k, pose) in &path_before {
            poses.push(k, shifted(pose));
        }
        let correction = Arc::new(Correction {
            version: 1,
            index,
            tracker,
            shift: (1.0, 0.0),
            poses,
            map: OccupancyGrid::new(0.05),
            stats: Default::default(),
        });
        let estimate = mapper
            .take(ToMapping::Relocate(correction))
            .expect("a relocation is an estimate");
        let (_, last_pose) = *path_before.last().unwrap();
        assert!(
            estimate
                .pose
                .position()
                .distance(shifted(last_pose).position())
                < 1e-9
        );
        // Within what the path's runs hold a scan's pose to.
        let kept = 2.0 * super::super::scan_poses::SAME_POSE.0;
        let after = mapper.keyframe_poses()[0].1;
        assert!(
            after.position().distance(shifted(before).position()) < kept,
            "{before:?} -> {after:?}"
        );
        // The path the hand-in files draw moved with it, and updates go on counting.
        let path_after = mapper.trajectory();
        assert_eq!(path_after.len(), path_before.len());
        assert!((path_after[10].1.x - path_before[10].1.x - 1.0).abs() < kept);
        assert!(estimate.updates >= 1);
    }
}
