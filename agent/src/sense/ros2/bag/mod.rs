//! Reading laser scans and odometry out of a ROS 2 bag, as teams have them: a bag folder (its
//! `metadata.yaml` naming the storage and the files, split bags included), or one of its files,
//! stored as MCAP (the default since ROS 2 Iron) or as rosbag2's sqlite3 `.db3` (the default of
//! Humble and earlier, which most deployed robots run).
//!
//! Neither is read whole into memory: MCAP is streamed record by record, and from a `.db3` only
//! the rows of the wanted topics are taken, in log-time order by the bag's own timestamp
//! index, so a bag of camera images larger than memory still gives its scans. A bag whose
//! files were compressed whole (`compression_mode: FILE`) is the exception: each file is
//! decompressed to a temporary file first (SQLite reads only files), at most 64 times its size.

mod folder;
mod mcap_bag;
mod sqlite_bag;

use std::path::{Path, PathBuf};

use thiserror::Error;

use super::cdr::CdrError;
use super::msgs::{
    LASER_SCAN, LaserScan, ODOMETRY, Odometry, TF_MESSAGE, TfMessage, TransformStamped,
};

/// The topic of the fixed transforms between the robot's frames.
pub const TF_STATIC: &str = "/tf_static";

/// The first bytes of an SQLite database file.
const SQLITE_MAGIC: &[u8] = b"SQLite format 3\0";

/// One decoded message with the time the recorder logged it.
#[derive(Debug, Clone, PartialEq)]
pub struct BagMessage<T> {
    /// Log time (when rosbag2 received it), seconds since the epoch.
    pub log_time: f64,
    /// The decoded message.
    pub message: T,
}

/// The scans and odometry of a bag, each in log-time order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Ros2Bag {
    /// Messages of the scan topic.
    pub scans: Vec<BagMessage<LaserScan>>,
    /// Messages of the odometry topic, empty when none was asked for.
    pub odometry: Vec<BagMessage<Odometry>>,
    /// The transforms of `/tf_static` (the sensors' mounts), when the bag has them.
    pub static_transforms: Vec<TransformStamped>,
    /// `None` if the file is whole; else where it broke off and why (a recorder killed
    /// mid-file): everything before that is here.
    pub damage: Option<String>,
}

/// Why a bag could not be read: the file, and what is wrong with it.
#[derive(Debug, Error)]
#[error("{}: {kind}", path.display())]
pub struct BagError {
    /// The bag.
    pub path: PathBuf,
    /// What went wrong (boxed: mcap's and CDR errors make it large, and errors are rare).
    pub kind: Box<BagErrorKind>,
}

/// What is wrong with a bag.
#[derive(Debug, Error)]
pub enum BagErrorKind {
    /// The file could not be read at all.
    #[error("cannot read: {0}")]
    Io(#[source] std::io::Error),
    /// The file is neither MCAP nor SQLite; holds up to its first 8 bytes.
    #[error(
        "neither an MCAP file nor a rosbag2 sqlite3 (.db3) file (starts with {0:02x?}); give the bag's folder or one of its .mcap or .db3 files"
    )]
    NotABag(Vec<u8>),
    /// The MCAP structure is broken, e.g. the recorder was killed mid-file.
    #[error("corrupt or truncated MCAP {at}: {source}")]
    Corrupt {
        /// Where reading stopped, e.g. `(2763 bytes) after 5 messages, last log time 1.5 s`.
        at: String,
        /// mcap's error.
        source: mcap::McapError,
    },
    /// The `.db3` file is not a rosbag2 database, or SQLite could not read it.
    #[error("rosbag2 sqlite3 {at}: {source}")]
    Sqlite {
        /// What was being read, e.g. `topics table` or `messages after 120 rows`.
        at: String,
        /// SQLite's error.
        source: rusqlite::Error,
    },
    /// An SQLite file laid out otherwise than rosbag2 lays out its bags.
    #[error("not a rosbag2 sqlite3 bag: {0}")]
    NotRosbag2(String),
    /// A bag folder's `metadata.yaml` is missing or does not say what the bag holds.
    #[error("{0}")]
    Metadata(String),
    /// No channel carries the requested topic.
    #[error("no topic {topic}; the bag has: {available}")]
    MissingTopic {
        /// The requested topic.
        topic: String,
        /// The bag's topics with their types, e.g. `/scan (sensor_msgs/msg/LaserScan)`.
        available: String,
    },
    /// The topic's schema is another message type (or not a ROS 2 schema).
    #[error("{topic} carries {found}, expected {expected}{hint}")]
    WrongType {
        /// The topic.
        topic: String,
        /// The schema name found (or `no schema`).
        found: String,
        /// The schema name wanted.
        expected: &'static str,
        /// Extra advice, e.g. for ROS 1 schemas; empty otherwise.
        hint: String,
    },
    /// The topic's messages are not CDR.
    #[error("{topic} has message encoding {found:?}, expected \"cdr\"")]
    WrongEncoding {
        /// The topic.
        topic: String,
        /// The encoding found.
        found: String,
    },
    /// A message of a bag whose messages are compressed did not decompress.
    #[error("{topic} message {message}: not a zstd frame of at most 64 MB: {source}")]
    Decompress {
        /// The topic.
        topic: String,
        /// Which message.
        message: String,
        /// zstd's error.
        source: std::io::Error,
    },
    /// A message's payload did not decode.
    #[error("{topic} message {message} at log time {log_time:.9} s: {source}")]
    Decode {
        /// The topic.
        topic: String,
        /// Which message: `sequence N` in MCAP, `row N` in a `.db3`.
        message: String,
        /// The message's log time, s.
        log_time: f64,
        /// What went wrong in the payload.
        source: CdrError,
    },
}

/// Which of the requested streams a topic feeds.
#[derive(Clone, Copy)]
enum Want {
    Scan,
    Odom,
    StaticTf,
}

impl Want {
    /// The message type this stream must carry.
    fn message_type(self) -> &'static str {
        match self {
            Self::Scan => LASER_SCAN,
            Self::Odom => ODOMETRY,
            Self::StaticTf => TF_MESSAGE,
        }
    }
}

/// The topics asked for, and how their messages are stored.
#[derive(Clone, Copy)]
struct Asked<'a> {
    scan: &'a str,
    odom: Option<&'a str>,
    /// Each message's data is a zstd frame (a bag folder's `compression_mode: MESSAGE`).
    zstd_messages: bool,
}

/// The most one compressed message may grow to (bytes): a scan or an odometry is kilobytes,
/// and a hostile frame must not claim gigabytes.
pub(super) const LARGEST_MESSAGE: usize = 64 << 20;

impl Asked<'_> {
    /// What `topic` of type `found` (schema language `schema_encoding`, messages in
    /// `message_encoding`) feeds, if anything; an error if it is asked for and is not what it
    /// must be. A `/tf_static` of another make is passed over: the mounts are optional.
    fn want(
        &self,
        topic: &str,
        found: Option<&str>,
        schema_encoding: &str,
        message_encoding: &str,
    ) -> Result<Option<Want>, BagErrorKind> {
        let want = if topic == self.scan {
            Want::Scan
        } else if Some(topic) == self.odom {
            Want::Odom
        } else if topic == TF_STATIC {
            return Ok(check_topic(
                topic,
                found,
                schema_encoding,
                message_encoding,
                Want::StaticTf,
            )
            .ok()
            .map(|()| Want::StaticTf));
        } else {
            return Ok(None);
        };
        check_topic(topic, found, schema_encoding, message_encoding, want)?;
        Ok(Some(want))
    }

    /// The error for the first asked topic not among `topics` (topic, type), if any.
    fn missing<'t>(
        &self,
        topics: impl Iterator<Item = (&'t str, &'t str)> + Clone,
    ) -> Result<(), BagErrorKind> {
        for topic in std::iter::once(self.scan).chain(self.odom) {
            if topics.clone().any(|(t, _)| t == topic) {
                continue;
            }
            let mut list: Vec<String> = topics
                .clone()
                .map(|(t, kind)| format!("{t} ({kind})"))
                .collect();
            list.sort();
            list.dedup();
            let available = if list.is_empty() {
                "no topics".into()
            } else {
                list.join(", ")
            };
            return Err(BagErrorKind::MissingTopic {
                topic: topic.to_owned(),
                available,
            });
        }
        Ok(())
    }
}

/// Checks that `topic` carries `want`'s type as ROS 2 CDR.
fn check_topic(
    topic: &str,
    found: Option<&str>,
    schema_encoding: &str,
    message_encoding: &str,
    want: Want,
) -> Result<(), BagErrorKind> {
    let expected = want.message_type();
    let found = found.unwrap_or("no schema");
    // The decoders do not read the schema text, so either ROS 2 schema language will do.
    let ros2 = matches!(schema_encoding, "ros2msg" | "ros2idl");
    if found != expected || !ros2 {
        let hint = match schema_encoding {
            "ros1msg" => " (a ROS 1 \"ros1msg\" schema; only ROS 2 bags are read)".to_owned(),
            _ if ros2 || found == "no schema" => String::new(),
            other => format!(" (schema encoding {other:?}, expected \"ros2msg\")"),
        };
        return Err(BagErrorKind::WrongType {
            topic: topic.to_owned(),
            found: found.to_owned(),
            expected,
            hint,
        });
    }
    if message_encoding != "cdr" {
        return Err(BagErrorKind::WrongEncoding {
            topic: topic.to_owned(),
            found: message_encoding.to_owned(),
        });
    }
    Ok(())
}

/// The wanted messages as a storage yields them, decoded, with their log times (ns).
#[derive(Default)]
struct Collected {
    scans: Vec<(u64, LaserScan)>,
    odometry: Vec<(u64, Odometry)>,
    static_transforms: Vec<TransformStamped>,
}

impl Collected {
    /// Decodes one stored message of `want`'s stream, decompressing it first if the bag's
    /// messages are; an error names the message by `topic` and `message`.
    fn take_stored(
        &mut self,
        asked: &Asked<'_>,
        (want, log_time, data): (Want, u64, &[u8]),
        topic: &str,
        message: impl Fn() -> String,
    ) -> Result<(), BagErrorKind> {
        let decompressed;
        let data = if asked.zstd_messages {
            decompressed = zstd::bulk::decompress(data, LARGEST_MESSAGE).map_err(|source| {
                BagErrorKind::Decompress {
                    topic: topic.to_owned(),
                    message: message(),
                    source,
                }
            })?;
            &decompressed[..]
        } else {
            data
        };
        self.take(want, log_time, data)
            .map_err(|source| BagErrorKind::Decode {
                topic: topic.to_owned(),
                message: message(),
                log_time: seconds(log_time),
                source,
            })
    }

    /// Decodes one message of `want`'s stream.
    fn take(&mut self, want: Want, log_time: u64, data: &[u8]) -> Result<(), CdrError> {
        match want {
            Want::Scan => self.scans.push((log_time, LaserScan::decode(data)?)),
            Want::Odom => self.odometry.push((log_time, Odometry::decode(data)?)),
            Want::StaticTf => self
                .static_transforms
                .extend(TfMessage::decode(data)?.transforms),
        }
        Ok(())
    }

    /// The bag, each stream sorted by log time (storage order among equal times).
    fn into_bag(self, damage: Option<String>) -> Ros2Bag {
        fn sorted<T>(mut v: Vec<(u64, T)>) -> Vec<BagMessage<T>> {
            v.sort_by_key(|(t, _)| *t);
            v.into_iter()
                .map(|(t, message)| BagMessage {
                    log_time: seconds(t),
                    message,
                })
                .collect()
        }
        Ros2Bag {
            scans: sorted(self.scans),
            odometry: sorted(self.odometry),
            static_transforms: self.static_transforms,
            damage,
        }
    }
}

fn seconds(ns: u64) -> f64 {
    // Split so the sub-second part is not rounded away together with the whole seconds.
    (ns / 1_000_000_000) as f64 + (ns % 1_000_000_000) as f64 / 1e9
}

/// Reads `scan_topic` (must be `sensor_msgs/msg/LaserScan`) and, if given, `odom_topic`
/// (must be `nav_msgs/msg/Odometry`) from the bag at `path`: a bag folder with its
/// `metadata.yaml`, or one `.mcap` or `.db3` file (told apart by their first bytes). Messages
/// come back sorted by log time (storage order among equal times): MCAP chunks need not be in
/// time order, and a split bag's files are read in turn.
pub fn read_bag(
    path: &Path,
    scan_topic: &str,
    odom_topic: Option<&str>,
) -> Result<Ros2Bag, BagError> {
    let asked = Asked {
        scan: scan_topic,
        odom: odom_topic,
        zstd_messages: false,
    };
    if path.is_dir() {
        folder::read_folder(path, &asked)
    } else {
        read_file(path, &asked)
    }
}

/// Whether `path` is a ROS 2 bag: a folder, or a file starting as MCAP or SQLite does.
pub fn is_bag(path: &Path) -> bool {
    path.is_dir()
        || std::fs::File::open(path)
            .and_then(|f| first_bytes(&f))
            .is_ok_and(|start| start.starts_with(mcap::MAGIC) || start.starts_with(SQLITE_MAGIC))
}

/// The first bytes of `file`, enough to tell MCAP from SQLite (fewer if it is shorter).
fn first_bytes(file: &std::fs::File) -> std::io::Result<Vec<u8>> {
    use std::io::Read;
    let mut start = Vec::with_capacity(SQLITE_MAGIC.len());
    file.take(SQLITE_MAGIC.len() as u64)
        .read_to_end(&mut start)?;
    Ok(start)
}

/// One file of a bag, by what its first bytes say it is.
fn read_file(path: &Path, asked: &Asked<'_>) -> Result<Ros2Bag, BagError> {
    use std::io::{Seek, SeekFrom};
    let fail = |kind| BagError {
        path: path.to_path_buf(),
        kind: Box::new(kind),
    };
    let io = |e| fail(BagErrorKind::Io(e));
    let mut file = std::fs::File::open(path).map_err(io)?;
    let size = file.metadata().map_err(io)?.len();
    let start = first_bytes(&file).map_err(io)?;
    if start.starts_with(mcap::MAGIC) {
        file.seek(SeekFrom::Start(0)).map_err(io)?;
        mcap_bag::read_mcap(std::io::BufReader::new(file), size, asked).map_err(fail)
    } else if start.starts_with(SQLITE_MAGIC) {
        sqlite_bag::read_sqlite(path, asked).map_err(fail)
    } else {
        Err(fail(BagErrorKind::NotABag(
            start.into_iter().take(8).collect(),
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_what_is_neither_storage_and_names_a_missing_file() {
        let f = tempfile::NamedTempFile::new().unwrap();
        std::fs::write(f.path(), b"#ROSBAG V2.0\n").unwrap();
        let e = read_bag(f.path(), "/scan", None).unwrap_err().to_string();
        assert!(
            e.contains("neither an MCAP file nor a rosbag2 sqlite3 (.db3) file (starts with [23, 52, 4f, 53, 42, 41, 47, 20])"),
            "{e}"
        );
        std::fs::write(f.path(), b"").unwrap();
        let e = read_bag(f.path(), "/scan", None).unwrap_err().to_string();
        assert!(e.contains("(starts with [])"), "{e}");
        let missing = std::env::temp_dir().join("no-such-dir-ros2/bag.mcap");
        let e = read_bag(&missing, "/scan", None).unwrap_err().to_string();
        assert!(
            e.contains("no-such-dir-ros2/bag.mcap: cannot read: "),
            "{e}"
        );
    }
}
