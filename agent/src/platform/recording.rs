//! A recording of the robot loop as a platform, for replay: its sensor events in the order the
//! loop was given them, its link events to the loop's stations, and the live SLAM thread's
//! timing (which scans it took, which estimates the loop took when) to a SLAM stage that follows
//! it. Each step of a recording is its input and what follows it up to the next input; the
//! platform reads a whole step ahead, so what the loop decided in it (kept aside to compare
//! with what the replay decides) and the stages' timing are there when the replayed step needs
//! them.

use super::{CommandError, Platform, PlatformError, PlatformEvent};
use crate::control::arbiter::StationId;
use crate::geom::Pose2;
use crate::link::LinkEvent;
use crate::record::{self, Extent, Record, RecordSink, SlamTiming};
use crate::robot::RobotDescription;
use crate::robot_loop::closure::{Closer, ClosureScan, ClosureSettings, ClosureStage, Correction};
use crate::robot_loop::mapping::{Estimate, Mapper, ToMapping, TrackedScan};
use crate::robot_loop::stages::{SlamStage, StageStopped};
use crate::robot_loop::stations::Stations;
use crate::sense::{SensorEvent, Twist};
use crate::slam::fastslam::FastSlamConfig;
use proto::messages::{AgentMessage, Mode};
use std::cell::RefCell;
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, sync_channel};
use std::thread::JoinHandle;

/// Records decoded ahead of the loop (camera frames are megabytes each: keep few).
const READ_AHEAD: usize = 32;

/// What the recording says beside its sensor events, shared by the platform and the replay's
/// stations and SLAM stage.
#[derive(Default)]
pub struct ReplayFeed {
    links: VecDeque<LinkEvent>,
    /// Scan indices of the estimates the live loop took, in order.
    taken: VecDeque<usize>,
    /// Whether the live SLAM stage took each scan, in order.
    mapped: VecDeque<bool>,
    /// The loop closures' corrections the live loop took, by version, in order.
    closures: VecDeque<usize>,
    /// The recorded outputs, in order, with their robot time.
    pub recorded: Vec<(f64, Record)>,
}

/// A shared handle on the feed.
pub type Feed = Rc<RefCell<ReplayFeed>>;

/// A recording as a platform.
pub struct RecordingPlatform {
    path: PathBuf,
    description: RobotDescription,
    slam: SlamTiming,
    mode: Option<Mode>,
    records: Receiver<(f64, Record)>,
    reader: Option<JoinHandle<Result<Extent, record::RecordingError>>>,
    /// The next step's input, read ahead.
    next: Option<(f64, Record)>,
    feed: Feed,
    extent: Option<Extent>,
    start_time: Option<f64>,
    end_time: f64,
}

fn is_step_input(record: &Record) -> bool {
    record.is_input() && !matches!(record, Record::Link { .. } | Record::Session { .. })
}

impl RecordingPlatform {
    /// Opens a recording; it must start with the session record the loop writes.
    pub fn open(path: &Path) -> Result<Self, PlatformError> {
        let error = |reason: String| PlatformError {
            source_name: path.display().to_string(),
            reason,
        };
        if !path.exists() {
            return Err(error("no such recording".into()));
        }
        let (sender, records) = sync_channel(READ_AHEAD);
        let file = path.to_path_buf();
        let reader = std::thread::Builder::new()
            .name("recording reader".into())
            .spawn(move || {
                record::for_each(&file, |time, r| {
                    // The replay has ended early: nothing more is wanted.
                    let _ = sender.send((time, r));
                })
            })
            .map_err(|e| error(format!("cannot start its reader: {e}")))?;
        let mut platform = Self {
            path: path.to_path_buf(),
            description: crate::platform::sim::describe(&Default::default()),
            slam: SlamTiming::Thread,
            mode: None,
            records,
            reader: Some(reader),
            next: None,
            feed: Feed::default(),
            extent: None,
            start_time: None,
            end_time: 0.0,
        };
        match platform.read() {
            Some((
                _,
                Record::Session {
                    description,
                    slam,
                    mode,
                },
            )) => {
                platform.description = *description;
                platform.slam = slam;
                platform.mode = mode;
            }
            Some((_, other)) => {
                return Err(error(format!(
                    "not a recording of the robot loop: it starts with {} rather than the session",
                    other.kind()
                )));
            }
            None => {
                let why = platform
                    .extent
                    .as_ref()
                    .and_then(|e| e.damage.clone())
                    .unwrap_or_else(|| "it holds no records".into());
                return Err(error(format!("nothing to replay: {why}")));
            }
        }
        Ok(platform)
    }

    /// The feed the replay's stations and SLAM stage read.
    pub fn feed(&self) -> Feed {
        self.feed.clone()
    }

    /// The mode the robot was let loose in, if it was.
    pub fn mode(&self) -> Option<Mode> {
        self.mode
    }

    /// How the live loop's SLAM stage was timed.
    pub fn slam_timing(&self) -> SlamTiming {
        self.slam
    }

    /// What reading found, once the recording has been read to its end (or its damage).
    pub fn extent(&self) -> Option<&Extent> {
        self.extent.as_ref()
    }

    /// Robot time of the first and last record read (s).
    pub fn span(&self) -> (f64, f64) {
        (self.start_time.unwrap_or(0.0), self.end_time)
    }

    /// The next record, or `None` at the end, where the reader's verdict is kept.
    fn read(&mut self) -> Option<(f64, Record)> {
        match self.records.recv() {
            Ok((time, r)) => {
                self.start_time.get_or_insert(time);
                self.end_time = self.end_time.max(time);
                Some((time, r))
            }
            Err(_) => {
                if let Some(reader) = self.reader.take() {
                    self.extent = Some(match reader.join() {
                        Ok(Ok(extent)) => extent,
                        Ok(Err(e)) => Extent {
                            damage: Some(e.to_string()),
                            ..Extent::default()
                        },
                        Err(_) => Extent {
                            damage: Some("its reader failed".into()),
                            ..Extent::default()
                        },
                    });
                }
                None
            }
        }
    }

    /// Files what is not a step's input where the replay's stages find it.
    fn file(&mut self, time: f64, record: Record) {
        let mut feed = self.feed.borrow_mut();
        match record {
            Record::Link { event, .. } => feed.links.push_back(event),
            Record::Session { .. } => {}
            other => {
                match &other {
                    Record::Slam { index, .. } => feed.taken.push_back(*index),
                    Record::Mapped(mapped) => feed.mapped.push_back(*mapped),
                    Record::Closure { version } => feed.closures.push_back(*version),
                    _ => {}
                }
                feed.recorded.push((time, other));
            }
        }
    }
}

impl Platform for RecordingPlatform {
    fn description(&self) -> &RobotDescription {
        &self.description
    }

    fn next_event(&mut self) -> Result<Option<PlatformEvent>, PlatformError> {
        let input = loop {
            let Some((time, record)) = self.next.take().or_else(|| self.read()) else {
                return Ok(None);
            };
            if is_step_input(&record) {
                break record;
            }
            self.file(time, record);
        };
        // The rest of the step: up to the next step's input.
        while let Some((time, record)) = self.read() {
            if is_step_input(&record) {
                self.next = Some((time, record));
                break;
            }
            self.file(time, record);
        }
        let event = match input {
            Record::Laser { scan, .. } => SensorEvent::Laser(scan),
            Record::Odometry(o) => SensorEvent::Odometry(o),
            Record::Imu(i) => SensorEvent::Imu(i),
            Record::Rgbd(f) => SensorEvent::Rgbd(f),
            Record::Thermal(f) => SensorEvent::Thermal(f),
            Record::Localisation(f) => SensorEvent::Localisation(f),
            Record::Quiet { time, source } => {
                return Ok(Some(PlatformEvent::Quiet {
                    time,
                    source: quiet_source(&source),
                }));
            }
            Record::Idle { time } => return Ok(Some(PlatformEvent::Idle { time })),
            Record::Notice {
                time,
                source,
                severity,
                text,
            } => {
                return Ok(Some(PlatformEvent::Notice {
                    time,
                    source: quiet_source(&source),
                    severity,
                    text,
                }));
            }
            other => {
                return Err(PlatformError {
                    source_name: self.path.display().to_string(),
                    reason: format!("{} is not a sensor input", other.kind()),
                });
            }
        };
        Ok(Some(PlatformEvent::Sensor(event)))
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

/// The static name of a recorded quiet sensor (one the loop knows; anything else is named as
/// some sensor, so the robot still holds).
fn quiet_source(name: &str) -> &'static str {
    [
        "laser",
        "imu",
        "odometry",
        "rgbd",
        "thermal",
        "localisation",
    ]
    .into_iter()
    .find(|s| *s == name)
    .unwrap_or("sensor")
}

/// The recording's link events, as the replayed loop's stations; what it sends goes nowhere.
pub struct ReplayStations(pub Feed);

impl Stations for ReplayStations {
    fn poll(&self) -> Vec<LinkEvent> {
        self.0.borrow_mut().links.drain(..).collect()
    }
    fn stations(&self) -> Vec<(StationId, String)> {
        Vec::new()
    }
    fn send(&self, _station: StationId, _message: &AgentMessage) {}
    fn broadcast(&self, _message: &AgentMessage) {}
    fn offer(&self, _station: StationId, _message: &AgentMessage) -> bool {
        false
    }
}

/// The SLAM stage as the live thread ran it: the filter inline, taking the scans the thread took
/// (the motion of the others carried, as the thread's queue carries it) and handing over each
/// estimate when the recording says the live loop took it.
pub struct ReplayMapping {
    /// The stage.
    pub mapper: Mapper,
    feed: Feed,
    carried: Option<Pose2>,
    computed: VecDeque<Estimate>,
    /// The latest scan index handed over.
    handed: Option<usize>,
}

impl ReplayMapping {
    /// A filter building its map from nothing, timed by `feed`.
    pub fn new(config: FastSlamConfig, feed: Feed) -> Self {
        Self {
            mapper: Mapper::new(config),
            feed,
            carried: None,
            computed: VecDeque::new(),
            handed: None,
        }
    }
}

impl SlamStage for ReplayMapping {
    fn scan(&mut self, mut scan: TrackedScan) -> Result<bool, StageStopped> {
        // A recording without the flag (tampered with) is taken as mapped: the difference shows.
        let mapped = self.feed.borrow_mut().mapped.pop_front().unwrap_or(true);
        if let Some(carried) = self.carried.take() {
            scan.increment = carried.compose(&scan.increment);
        }
        self.handed = Some(scan.index);
        if mapped {
            if let Some(e) = self.mapper.take(ToMapping::Scan(Box::new(scan))) {
                self.computed.push_back(e);
            }
        } else {
            self.carried = Some(scan.increment);
        }
        Ok(mapped)
    }

    fn keyframe(&mut self, id: u64, scan: usize, tracker: Pose2) -> Result<(), StageStopped> {
        self.mapper.take(ToMapping::Keyframe { id, scan, tracker });
        Ok(())
    }

    fn relocate(&mut self, correction: Arc<Correction>) -> Result<(), StageStopped> {
        self.computed
            .extend(self.mapper.take(ToMapping::Relocate(correction)));
        Ok(())
    }

    fn timing(&self) -> SlamTiming {
        SlamTiming::Thread
    }

    fn path(&mut self) -> Result<Vec<(usize, Pose2)>, StageStopped> {
        Ok(self.mapper.trajectory())
    }

    fn estimates(&mut self) -> Result<Vec<Estimate>, StageStopped> {
        let mut out = Vec::new();
        let mut feed = self.feed.borrow_mut();
        while let Some(&wanted) = feed.taken.front() {
            // Not handed yet: the live loop took it later in the step.
            if self.handed.is_none_or(|h| wanted > h) {
                break;
            }
            // Estimates live never had (other settings) are passed over.
            while self.computed.front().is_some_and(|e| e.index < wanted) {
                self.computed.pop_front();
            }
            feed.taken.pop_front();
            if self.computed.front().is_some_and(|e| e.index == wanted) {
                out.extend(self.computed.pop_front());
            }
            // Else the replay's filter made no estimate where live did: the missing SLAM
            // output shows the difference.
        }
        Ok(out)
    }
}

/// The loop-closure stage as the live thread ran it: the graph inline, each correction handed
/// over when the recording says the live loop took it.
pub struct ReplayClosure {
    closer: Closer,
    feed: Feed,
    computed: VecDeque<Arc<Correction>>,
}

impl ReplayClosure {
    /// An empty graph, timed by `feed`.
    pub fn new(settings: ClosureSettings, feed: Feed) -> Self {
        Self {
            closer: Closer::new(settings),
            feed,
            computed: VecDeque::new(),
        }
    }
}

impl ClosureStage for ReplayClosure {
    fn scan(&mut self, scan: ClosureScan) -> Result<(), StageStopped> {
        self.computed.extend(self.closer.take(scan).map(Arc::new));
        Ok(())
    }

    fn corrections(&mut self) -> Result<Vec<Arc<Correction>>, StageStopped> {
        let mut out = Vec::new();
        let mut feed = self.feed.borrow_mut();
        while let Some(&wanted) = feed.closures.front() {
            // Corrections live never had (other settings) are passed over.
            while self.computed.front().is_some_and(|c| c.version < wanted) {
                self.computed.pop_front();
            }
            match self.computed.front() {
                Some(c) if c.version == wanted => {
                    out.extend(self.computed.pop_front());
                    feed.closures.pop_front();
                }
                // The replay's graph went past it without making it: the missing one shows.
                Some(_) => {
                    feed.closures.pop_front();
                }
                // Not made yet: it comes with a later scan.
                None => break,
            }
        }
        Ok(out)
    }
}

/// The replayed loop's outputs, kept in memory to compare with the recorded ones.
#[derive(Default)]
pub struct OutputLog(pub RefCell<Vec<(f64, Record)>>);

impl RecordSink for OutputLog {
    fn record(&self, time: f64, record: &Record) {
        if !record.is_input() {
            self.0.borrow_mut().push((time, record.clone()));
        }
    }

    fn keeps_inputs(&self) -> bool {
        false
    }
}
