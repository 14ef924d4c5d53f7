//! Recordings of the robot loop, in MCAP: every sensor input (camera frames included), every
//! link event (commands included) and every output the loop decides (poses, motor commands, SLAM
//! estimates taken, keyframes, what perception found), chunked and zstd-compressed. A chunk is closed every second of robot time, so a crash (even `kill -9`)
//! loses at most the last second; [`read`] recovers everything before it and says so.

use crate::explore::low_obstacles::LowChanges;
use crate::geom::Pose2;
use crate::link::LinkEvent;
use crate::robot::RobotDescription;
use crate::sense::{Imu, LaserScan, Odometry, PoseFix, RgbdFrame, ThermalFrame, Twist};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub mod mcap_file;

pub use mcap_file::{ChunkedWriter, for_each_message};

/// How a run's SLAM stage was timed, which replay must follow.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum SlamTiming {
    /// On its own thread: estimates taken when ready, as the recording says.
    Thread,
    /// Inline (lockstep): every scan answered at once.
    Inline,
    /// Mapping along external localisation fixes, inline.
    FixedPose,
}

/// One recorded item: an input to the robot loop (what its sensors and the link gave it), or
/// one of its outputs (what it decided), which replay makes again and compares.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Record {
    /// How the loop ran: the first record.
    Session {
        /// The body: the robot's description (boxed: the other records are small).
        description: Box<RobotDescription>,
        /// How its SLAM stage was timed.
        slam: SlamTiming,
        /// The mode it was let loose in, where it was (a robot exploring on its own).
        mode: Option<proto::messages::Mode>,
    },
    /// A laser scan, with the laser's mount on the robot.
    Laser {
        /// The scan.
        scan: LaserScan,
        /// The laser's pose on the robot.
        mount: Pose2,
    },
    /// Wheel odometry.
    Odometry(Odometry),
    /// IMU.
    Imu(Imu),
    /// An RGB-D frame, every one the loop was given.
    Rgbd(Box<RgbdFrame>),
    /// A thermal frame.
    Thermal(ThermalFrame),
    /// A pose from an external localisation system.
    Localisation(PoseFix),
    /// A sensor went quiet at `time` (s).
    Quiet {
        /// Robot time (s).
        time: f64,
        /// The sensor.
        source: String,
    },
    /// Nothing came from the sensors for a while; the loop stepped on time alone.
    Idle {
        /// Robot time (s).
        time: f64,
    },
    /// A device said something for the operators at `time` (s).
    Notice {
        /// Robot time (s).
        time: f64,
        /// The device.
        source: String,
        /// How much it matters.
        severity: proto::messages::Severity,
        /// What it said.
        text: String,
    },
    /// Something on the link (a station came or went, or sent a command), handled at `time`.
    Link {
        /// Robot time it was handled at (s).
        time: f64,
        /// What happened.
        event: LinkEvent,
    },
    /// Whether the SLAM stage took the scan before (false: it was behind, and the scan's
    /// motion went with the next one it took): the live thread's timing, which replay follows.
    Mapped(bool),
    /// The tracker's pose after a scan.
    Pose(Pose2),
    /// What reached the motors.
    Motors(Twist),
    /// Where the arm was told to aim (None: back to its own motion).
    Aim(Option<[f64; 4]>),
    /// An RGB-D frame was asked for ("scan here", stop-and-scan).
    FrameRequested,
    /// The RGB-D frame just before was taken as keyframe `id`, the camera where the arm's
    /// kinematics put it on the robot.
    Keyframe {
        /// The keyframe's id.
        id: u64,
        /// The camera's pose on the robot (from the arm's joints in the frame).
        camera_in_base: proto::geometry::Pose3,
    },
    /// Where a keyframe was first placed: by the SLAM estimate after scan `placed_by` (none yet:
    /// by the tracker), carried to the tracker's pose then.
    KeyframePlaced {
        /// The keyframe's id.
        id: u64,
        /// Index of the scan of the SLAM estimate used.
        placed_by: Option<usize>,
        /// The camera's pose in the map.
        camera_pose: proto::geometry::Pose3,
    },
    /// The loop took the SLAM stage's estimate after its update with scan `index`: an output,
    /// and the moment replay hands the same estimate to its loop.
    Slam {
        /// Index of the scan (0: the first tracked).
        index: usize,
        /// The robot's pose in the map then.
        pose: Pose2,
    },
    /// The loop took the loop-closure stage's correction `version` and handed it to SLAM.
    Closure {
        /// The correction's number.
        version: usize,
    },
    /// The map as sent to the stations: that of the SLAM estimate after scan `index`.
    Map {
        /// Index of the scan of the estimate.
        index: usize,
        /// Its hash ([`proto::tiles::map_hash`]).
        hash: u64,
    },
    /// What the cameras showed in one depth frame, and the thermal frame taken with it.
    Perceived {
        /// Robot time of the frames (s).
        time: f64,
        /// Whether the depth frame was a keyframe.
        keyframe: bool,
        /// Low obstacle cells found and cleared.
        low: LowChanges,
        /// Victims seen for the first time: where (m, map frame) and the warmest pixel (K).
        victims: Vec<([f64; 2], f64)>,
    },
}

impl Record {
    fn topic(&self) -> &'static str {
        if self.is_input() {
            if matches!(self, Record::Link { .. }) {
                "/link"
            } else {
                "/sensors"
            }
        } else {
            "/outputs"
        }
    }

    /// Whether this is what the loop was given (sensors, link, the session) rather than what it
    /// decided.
    pub fn is_input(&self) -> bool {
        matches!(
            self,
            Record::Session { .. }
                | Record::Laser { .. }
                | Record::Odometry(_)
                | Record::Imu(_)
                | Record::Rgbd(_)
                | Record::Thermal(_)
                | Record::Localisation(_)
                | Record::Quiet { .. }
                | Record::Notice { .. }
                | Record::Idle { .. }
                | Record::Link { .. }
        )
    }

    /// The kind of record, as replay's comparison names it.
    pub fn kind(&self) -> &'static str {
        match self {
            Record::Session { .. } => "session",
            Record::Laser { .. } => "laser scans",
            Record::Odometry(_) => "odometry",
            Record::Imu(_) => "IMU",
            Record::Rgbd(_) => "RGB-D frames",
            Record::Thermal(_) => "thermal frames",
            Record::Localisation(_) => "localisation fixes",
            Record::Quiet { .. } => "quiet sensors",
            Record::Notice { .. } => "device notices",
            Record::Idle { .. } => "idle steps",
            Record::Link { .. } => "link events",
            Record::Mapped(_) => "scans SLAM took",
            Record::Pose(_) => "tracker poses",
            Record::Motors(_) => "motor commands",
            Record::Aim(_) => "arm aims",
            Record::FrameRequested => "frames asked",
            Record::Keyframe { .. } => "keyframes taken",
            Record::KeyframePlaced { .. } => "keyframes placed",
            Record::Slam { .. } => "SLAM poses",
            Record::Map { .. } => "maps sent",
            Record::Closure { .. } => "loop closures",
            Record::Perceived { .. } => "perception",
        }
    }
}

const TOPICS: [&str; 3] = ["/sensors", "/link", "/outputs"];

/// What went wrong with a recording.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// The file cannot be made, written or read.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The recording was made in another format than this agent reads.
    #[error(
        "{path}: recorded in recording format {found}; this agent reads format {RECORDING_FORMAT}: \
         replay it with the agent that recorded it"
    )]
    Format {
        /// The file.
        path: PathBuf,
        /// The format it says it is in ("1, unversioned" before versions were written).
        found: String,
    },
    /// A message in the recording is not a record.
    #[error("{path}: message {sequence} on {topic} is malformed: {reason}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// Its sequence number.
        sequence: u32,
        /// Its topic.
        topic: String,
        /// What the decoder said.
        reason: String,
    },
}

/// The recording format this agent writes and reads, in every channel's metadata under
/// [`FORMAT_KEY`]. 2: depth as 16-bit millimetres; 3: laser scans carry their beams' timing. Recordings
/// without it are format 1.
pub const RECORDING_FORMAT: u32 = 3;

/// The channel metadata key of [`RECORDING_FORMAT`].
pub const FORMAT_KEY: &str = "usar-recording-format";

/// Where the loop's records go.
pub trait RecordSink {
    /// Records one item at robot time `time` (s).
    fn record(&self, time: f64, record: &Record);

    /// Whether it keeps the loop's inputs as well as its outputs (a file does; replay, which has
    /// the inputs already, keeps only outputs).
    fn keeps_inputs(&self) -> bool {
        true
    }
}

impl RecordSink for Recorder {
    fn record(&self, time: f64, record: &Record) {
        Recorder::record(self, time, record);
    }
}

/// Writes a recording on its own thread.
pub struct Recorder {
    writer: ChunkedWriter,
}

impl Recorder {
    /// Starts recording into `path` (replacing it).
    pub fn create(path: &Path) -> Result<Self, RecordingError> {
        // A recorder that falls 4096 records behind slows the robot's loop rather than losing
        // data.
        let writer = ChunkedWriter::create(path, "usar-robot", 4096)?;
        let metadata = BTreeMap::from([(FORMAT_KEY.to_string(), RECORDING_FORMAT.to_string())]);
        for (key, topic) in TOPICS.iter().enumerate() {
            writer.add_channel(key, topic, metadata.clone());
        }
        Ok(Self { writer })
    }

    /// Records one item at robot time `time` (s).
    pub fn record(&self, time: f64, record: &Record) {
        if let Ok(bytes) = proto::codec::encode(record) {
            let key = TOPICS
                .iter()
                .position(|t| *t == record.topic())
                .unwrap_or(0);
            self.writer.write(key, time, bytes);
        }
    }

    /// Closes the recording, writing its index.
    pub fn finish(self) -> Result<(), RecordingError> {
        self.writer.finish()
    }
}

/// What reading a recording found, besides its records.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Extent {
    /// Records read.
    pub records: usize,
    /// Robot time of the first and last record (s).
    pub span: Option<(f64, f64)>,
    /// `None` if the file is whole; else what was wrong where reading stopped.
    pub damage: Option<String>,
}

impl Extent {
    /// A line for the operator: what was read and whether it is all.
    pub fn summary(&self) -> String {
        let span = match self.span {
            Some((a, b)) => format!("{a:.1}–{b:.1} s"),
            None => "nothing".into(),
        };
        match &self.damage {
            None => format!("{} records, {span}, complete", self.records),
            Some(why) => format!(
                "{} records recovered, {span}; the recording was cut short ({why}): what followed \
                 the last closed chunk is lost",
                self.records
            ),
        }
    }
}

/// A recording as read back whole.
#[derive(Debug)]
pub struct Recovered {
    /// Records with their robot time (s), in order.
    pub records: Vec<(f64, Record)>,
    /// `None` if the file is whole; else what was wrong where reading stopped.
    pub damage: Option<String>,
}

impl Recovered {
    /// A line for the operator: what was read and whether it is all.
    pub fn summary(&self) -> String {
        Extent {
            records: self.records.len(),
            span: self
                .records
                .first()
                .zip(self.records.last())
                .map(|(a, b)| (a.0, b.0)),
            damage: self.damage.clone(),
        }
        .summary()
    }
}

/// Reads a whole recording into memory (see [`for_each`]).
pub fn read(path: &Path) -> Result<Recovered, RecordingError> {
    let mut records = Vec::new();
    let extent = for_each(path, |time, record| records.push((time, record)))?;
    Ok(Recovered {
        records,
        damage: extent.damage,
    })
}

/// Hands each record of a recording, in the order written, with its robot time (s), to `take`,
/// one chunk decompressed at a time (an hour's recording is never decoded into memory at once).
/// Recovers what a crash left: every message before the first damaged record. A message that
/// decodes wrongly inside an intact chunk is an error.
pub fn for_each(path: &Path, mut take: impl FnMut(f64, Record)) -> Result<Extent, RecordingError> {
    let mut extent = Extent::default();
    let format = RECORDING_FORMAT.to_string();
    extent.damage = for_each_message(path, |message| {
        let found = message.channel.metadata.get(FORMAT_KEY);
        if found != Some(&format) {
            return Err(RecordingError::Format {
                path: path.to_path_buf(),
                found: found.map_or_else(|| "1, unversioned".to_string(), Clone::clone),
            });
        }
        let record: Record =
            proto::codec::decode(&message.data).map_err(|e| RecordingError::Malformed {
                path: path.to_path_buf(),
                sequence: message.sequence,
                topic: message.channel.topic.clone(),
                reason: e.to_string(),
            })?;
        let time = message.log_time as f64 * 1e-9;
        extent.records += 1;
        extent.span = Some((extent.span.map_or(time, |s| s.0), time));
        take(time, record);
        Ok(())
    })?;
    Ok(extent)
}
