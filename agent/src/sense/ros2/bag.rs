//! Reading laser scans and odometry out of a ROS 2 bag stored as MCAP.
//!
//! The whole file is read into memory and walked once with mcap's `ChunkFlattener`, which
//! yields schema, channel and message records (chunks decompressed) in file order. Walking
//! records instead of using `MessageStream` lets us see every channel, even one without
//! messages, so "topic missing" can list what the bag really has.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use mcap::records::Record;
use thiserror::Error;

use super::cdr::CdrError;
use super::msgs::{
    LASER_SCAN, LaserScan, ODOMETRY, Odometry, TF_MESSAGE, TfMessage, TransformStamped,
};

/// The topic of the fixed transforms between the robot's frames.
pub const TF_STATIC: &str = "/tf_static";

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
    /// The file does not start with the MCAP magic bytes; holds up to its first 8 bytes.
    #[error("not an MCAP file (starts with {0:02x?}; convert .db3 bags to MCAP first)")]
    NotMcap(Vec<u8>),
    /// The MCAP structure is broken, e.g. the recorder was killed mid-file.
    #[error("corrupt or truncated MCAP {at}: {source}")]
    Corrupt {
        /// Where reading stopped, e.g. `(2763 bytes) after 5 messages, last log time 1.5 s`.
        at: String,
        /// mcap's error.
        source: mcap::McapError,
    },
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
    /// A message's payload did not decode.
    #[error("{topic} message sequence {sequence} at log time {log_time:.9} s: {source}")]
    Decode {
        /// The topic.
        topic: String,
        /// The MCAP message sequence number.
        sequence: u32,
        /// The message's log time, s.
        log_time: f64,
        /// What went wrong in the payload.
        source: CdrError,
    },
}

/// Which of the requested streams a channel feeds.
#[derive(Clone, Copy)]
enum Want {
    Scan,
    Odom,
    StaticTf,
}

fn seconds(ns: u64) -> f64 {
    // Split so the sub-second part is not rounded away together with the whole seconds.
    (ns / 1_000_000_000) as f64 + (ns % 1_000_000_000) as f64 / 1e9
}

/// Reads `scan_topic` (must be `sensor_msgs/msg/LaserScan`) and, if given, `odom_topic`
/// (must be `nav_msgs/msg/Odometry`) from the MCAP bag at `path`; messages come back sorted by
/// log time (file order among equal times), since chunks need not be in time order.
pub fn read_bag(
    path: &Path,
    scan_topic: &str,
    odom_topic: Option<&str>,
) -> Result<Ros2Bag, BagError> {
    let fail = |kind| BagError {
        path: path.to_path_buf(),
        kind: Box::new(kind),
    };
    let data = std::fs::read(path).map_err(|e| fail(BagErrorKind::Io(e)))?;
    read_mcap(&data, scan_topic, odom_topic).map_err(fail)
}

/// Checks that a channel of a requested topic carries `want`'s type as ROS 2 CDR.
fn check_channel(
    c: &mcap::records::Channel,
    schema: Option<&(String, String)>,
    want: Want,
) -> Result<(), BagErrorKind> {
    let expected = match want {
        Want::Scan => LASER_SCAN,
        Want::Odom => ODOMETRY,
        Want::StaticTf => TF_MESSAGE,
    };
    let topic = c.topic.clone();
    let (found, encoding) = schema.map_or(("no schema", ""), |(n, e)| (n.as_str(), e.as_str()));
    // The decoders do not read the schema text, so either ROS 2 schema language will do.
    let ros2 = matches!(encoding, "ros2msg" | "ros2idl");
    if found != expected || !ros2 {
        let hint = match encoding {
            "ros1msg" => " (a ROS 1 \"ros1msg\" schema; only ROS 2 bags are read)".to_owned(),
            _ if ros2 || schema.is_none() => String::new(),
            other => format!(" (schema encoding {other:?}, expected \"ros2msg\")"),
        };
        let found = found.to_owned();
        return Err(BagErrorKind::WrongType {
            topic,
            found,
            expected,
            hint,
        });
    }
    if c.message_encoding != "cdr" {
        let found = c.message_encoding.clone();
        return Err(BagErrorKind::WrongEncoding { topic, found });
    }
    Ok(())
}

fn read_mcap(data: &[u8], scan: &str, odom: Option<&str>) -> Result<Ros2Bag, BagErrorKind> {
    use BagErrorKind::*;
    if !data.starts_with(mcap::MAGIC) {
        return Err(NotMcap(data.iter().take(8).copied().collect()));
    }
    let (mut messages, mut last_ns) = (0usize, None::<u64>);
    let at = |messages, last: Option<u64>| {
        let last = last.map_or(String::new(), |ns| {
            format!(", last log time {:.9} s", seconds(ns))
        });
        format!("({} bytes) after {messages} messages{last}", data.len())
    };
    let corrupt = |source, messages, last| Corrupt {
        at: at(messages, last),
        source,
    };
    let reader = crate::record::mcap_file::Records::new(data, data.len() as u64, false, false);
    // Schema id -> (name, encoding); channel id -> (topic, schema id).
    let mut schemas: HashMap<u16, (String, String)> = HashMap::new();
    let mut channels: BTreeMap<u16, (String, u16)> = BTreeMap::new();
    let mut wanted: HashMap<u16, Want> = HashMap::new();
    let (mut scans, mut odometry, mut static_transforms) = (Vec::new(), Vec::new(), Vec::new());
    let mut damage = None;
    let mut reader = reader;
    while let Some(record) = crate::record::mcap_file::next_guarded(&mut reader) {
        // A record the reader could not take runs past the end of the file.
        let record = record.unwrap_or(Err(mcap::McapError::UnexpectedEof));
        let record = match record {
            Ok(r) => r,
            // A bag cut short keeps what came before the cut, once it has scans to give.
            Err(e) if !scans.is_empty() => {
                damage = Some(format!("{}: {e}", at(messages, last_ns)));
                break;
            }
            Err(e) => return Err(corrupt(e, messages, last_ns)),
        };
        match record {
            Record::Schema { header: h, .. } => {
                schemas.insert(h.id, (h.name, h.encoding));
            }
            Record::Channel(c) => {
                let schema = schemas.get(&c.schema_id);
                if schema.is_none() && c.schema_id != 0 {
                    let e = mcap::McapError::UnknownSchema(c.topic, c.schema_id);
                    return Err(corrupt(e, messages, last_ns));
                }
                let want = if c.topic == scan {
                    Some(Want::Scan)
                } else if Some(c.topic.as_str()) == odom {
                    Some(Want::Odom)
                } else if c.topic == TF_STATIC {
                    // Optional: a /tf_static of another make is passed over, not an error.
                    check_channel(&c, schema, Want::StaticTf)
                        .is_ok()
                        .then_some(Want::StaticTf)
                } else {
                    None
                };
                if let Some(want) = want {
                    check_channel(&c, schema, want)?;
                    wanted.insert(c.id, want);
                }
                channels.insert(c.id, (c.topic, c.schema_id));
            }
            Record::Message { header: h, data } => {
                messages += 1;
                last_ns = Some(h.log_time);
                let Some(&want) = wanted.get(&h.channel_id) else {
                    continue;
                };
                let decode_err = |source| Decode {
                    topic: channels[&h.channel_id].0.clone(),
                    sequence: h.sequence,
                    log_time: seconds(h.log_time),
                    source,
                };
                match want {
                    Want::Scan => {
                        scans.push((h.log_time, LaserScan::decode(&data).map_err(decode_err)?))
                    }
                    Want::Odom => {
                        odometry.push((h.log_time, Odometry::decode(&data).map_err(decode_err)?))
                    }
                    Want::StaticTf => static_transforms
                        .extend(TfMessage::decode(&data).map_err(decode_err)?.transforms),
                }
            }
            _ => {}
        }
    }
    for topic in std::iter::once(scan).chain(odom) {
        if !channels.values().any(|(t, _)| t == topic) {
            let name = |s| {
                schemas
                    .get(s)
                    .map_or("no schema", |(n, _): &(String, String)| n)
            };
            let mut list: Vec<String> = channels
                .values()
                .map(|(t, s)| format!("{t} ({})", name(s)))
                .collect();
            list.sort();
            list.dedup();
            let available = if list.is_empty() {
                "no topics".into()
            } else {
                list.join(", ")
            };
            return Err(MissingTopic {
                topic: topic.to_owned(),
                available,
            });
        }
    }
    fn sorted<T>(mut v: Vec<(u64, T)>) -> Vec<BagMessage<T>> {
        v.sort_by_key(|(t, _)| *t);
        v.into_iter()
            .map(|(t, message)| BagMessage {
                log_time: seconds(t),
                message,
            })
            .collect()
    }
    Ok(Ros2Bag {
        scans: sorted(scans),
        odometry: sorted(odometry),
        static_transforms,
        damage,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sense::ros2::msgs::tests::{assert_scan_eq, odom, scan};
    use crate::sense::ros2::msgs::{LASER_SCAN_DEFINITION, ODOMETRY_DEFINITION};
    use mcap::records::MessageHeader;

    /// Writes a ROS 2 MCAP bag to memory: `/scan` (4 scans, logged out of order), `/odom`
    /// (3 odometry), `/imu`, and channels with a ROS 1 schema, JSON encoding and a bad payload.
    fn write_test_bag(compression: Option<mcap::Compression>) -> Vec<u8> {
        let opts = mcap::WriteOptions::new()
            .profile("ros2")
            .compression(compression)
            .chunk_size(Some(512));
        let mut w = mcap::Writer::with_options(std::io::Cursor::new(Vec::new()), opts).unwrap();
        let none = BTreeMap::new();
        let scan_schema = w
            .add_schema(LASER_SCAN, "ros2msg", LASER_SCAN_DEFINITION.as_bytes())
            .unwrap();
        let odom_schema = w
            .add_schema(ODOMETRY, "ros2msg", ODOMETRY_DEFINITION.as_bytes())
            .unwrap();
        let imu_schema = w
            .add_schema(
                "sensor_msgs/msg/Imu",
                "ros2msg",
                b"std_msgs/Header header\n",
            )
            .unwrap();
        let ros1_schema = w
            .add_schema("sensor_msgs/LaserScan", "ros1msg", b"Header header\n")
            .unwrap();
        let scan_ch = w.add_channel(scan_schema, "/scan", "cdr", &none).unwrap();
        let odom_ch = w.add_channel(odom_schema, "/odom", "cdr", &none).unwrap();
        let imu_ch = w.add_channel(imu_schema, "/imu", "cdr", &none).unwrap();
        w.add_channel(ros1_schema, "/scan_ros1", "ros1", &none)
            .unwrap();
        w.add_channel(scan_schema, "/scan_json", "json", &none)
            .unwrap();
        let bad_ch = w
            .add_channel(scan_schema, "/scan_bad", "cdr", &none)
            .unwrap();
        let mut put = |channel_id, sequence, log_time, data: &[u8]| {
            let h = MessageHeader {
                channel_id,
                sequence,
                log_time,
                publish_time: log_time,
            };
            w.write_to_known_channel(&h, data).unwrap();
        };
        for (i, frame) in ["", "a", "abc", "base_ln"].into_iter().enumerate() {
            // Log times 3, 2, 1, 0 s (+7 ns) to check the reader sorts.
            put(
                scan_ch,
                i as u32,
                (3 - i as u64) * 1_000_000_000 + 7,
                &scan(frame, i).encode(),
            );
            put(imu_ch, i as u32, 10 + i as u64, &[0, 1, 0, 0, 9]);
        }
        for i in 0..3 {
            put(
                odom_ch,
                i as u32,
                1_500_000_000 * i as u64,
                &odom("odom", "base_link", i).encode(),
            );
        }
        put(bad_ch, 41, 2_000_000_000, &scan("x", 1).encode()[..26]);
        w.finish().unwrap();
        w.into_inner().into_inner()
    }

    fn bag_file(bytes: &[u8]) -> tempfile::NamedTempFile {
        let f = tempfile::NamedTempFile::new().unwrap();
        std::fs::write(f.path(), bytes).unwrap();
        f
    }

    fn err(bytes: &[u8], scan_topic: &str, odom_topic: Option<&str>) -> String {
        let f = bag_file(bytes);
        let e = read_bag(f.path(), scan_topic, odom_topic)
            .unwrap_err()
            .to_string();
        let name = f.path().display().to_string();
        assert!(
            e.starts_with(&format!("{name}: ")),
            "error does not name the file: {e}"
        );
        e[name.len() + 2..].to_owned()
    }

    #[test]
    fn reads_every_field_of_every_message() {
        for compression in [None, Some(mcap::Compression::Zstd)] {
            let f = bag_file(&write_test_bag(compression));
            let bag = read_bag(f.path(), "/scan", Some("/odom")).unwrap();
            let times: Vec<f64> = bag.scans.iter().map(|m| m.log_time).collect();
            assert_eq!(times, [7e-9, 1.000000007, 2.000000007, 3.000000007]);
            for (m, (i, frame)) in
                bag.scans
                    .iter()
                    .zip([(3, "base_ln"), (2, "abc"), (1, "a"), (0, "")])
            {
                assert_scan_eq(&m.message, &scan(frame, i));
            }
            assert_eq!(bag.odometry.len(), 3);
            for (i, m) in bag.odometry.iter().enumerate() {
                assert_eq!(m.log_time, 1.5 * i as f64);
                assert_eq!(m.message, odom("odom", "base_link", i));
            }
            let no_odom = read_bag(f.path(), "/scan", None).unwrap();
            assert!(no_odom.odometry.is_empty() && no_odom.scans.len() == 4);
        }
    }

    #[test]
    fn names_what_is_wrong_with_a_topic() {
        let bag = write_test_bag(None);
        let e = err(&bag, "/imu", None);
        assert_eq!(
            e,
            "/imu carries sensor_msgs/msg/Imu, expected sensor_msgs/msg/LaserScan"
        );
        let e = err(&bag, "/scan", Some("/scan_bad"));
        assert_eq!(
            e,
            "/scan_bad carries sensor_msgs/msg/LaserScan, expected nav_msgs/msg/Odometry"
        );
        let e = err(&bag, "/scan_ros1", None);
        assert!(e.starts_with("/scan_ros1 carries sensor_msgs/LaserScan, expected sensor_msgs/msg/LaserScan (a ROS 1 \"ros1msg\" schema"), "{e}");
        let e = err(&bag, "/scan_json", None);
        assert_eq!(
            e,
            "/scan_json has message encoding \"json\", expected \"cdr\""
        );
        let e = err(&bag, "/nope", None);
        assert!(e.starts_with("no topic /nope; the bag has: /imu (sensor_msgs/msg/Imu), /odom (nav_msgs/msg/Odometry), /scan (sensor_msgs/msg/LaserScan)"), "{e}");
        let e = err(&bag, "/scan", Some("/odometry"));
        assert!(
            e.starts_with("no topic /odometry; the bag has: /imu"),
            "{e}"
        );
        let e = err(&bag, "/scan_bad", None);
        assert!(e.starts_with("/scan_bad message sequence 41 at log time 2.000000000 s: LaserScan.angle_max: float32 at byte 24 runs past the message's 26 bytes"), "{e}");
    }

    #[test]
    fn refuses_what_is_not_mcap_and_keeps_what_a_cut_bag_holds() {
        let e = err(b"SQLite format 3\0garbage", "/scan", None);
        assert!(
            e.starts_with("not an MCAP file (starts with [53, 51, 4c, 69, 74, 65, 20, 66]"),
            "{e}"
        );
        assert!(err(b"", "/scan", None).starts_with("not an MCAP file (starts with []"));
        let bag = write_test_bag(Some(mcap::Compression::Zstd));
        let whole = read_mcap(&bag, "/scan", None).unwrap();
        assert_eq!(whole.damage, None);
        // Cut inside the closing magic: every message was read, and the cut is reported.
        let cut = bag.len() - 3;
        let eof = "MCAP file ended in the middle of a record";
        let last = "after 12 messages, last log time 2.000000000 s";
        let salvaged = read_mcap(&bag[..cut], "/scan", None).unwrap();
        // NaN ranges: compared bit for bit.
        let same = |a: &[BagMessage<LaserScan>], b: &[BagMessage<LaserScan>]| {
            assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(b) {
                assert_eq!(x.log_time, y.log_time);
                assert_scan_eq(&x.message, &y.message);
            }
        };
        same(&salvaged.scans, &whole.scans);
        assert_eq!(
            salvaged.damage,
            Some(format!("({cut} bytes) {last}: {eof}"))
        );
        // Cut in the data section: the scans before the cut, never one after it.
        let (mut kept, mut refused) = (Vec::new(), 0);
        for cut in (64..bag.len()).step_by(97) {
            match read_mcap(&bag[..cut], "/scan", None) {
                Ok(part) => {
                    assert!(part.damage.is_some(), "a cut at {cut} is reported");
                    same(&part.scans, &whole.scans[..part.scans.len()]);
                    kept.push(part.scans.len());
                }
                Err(e) => {
                    let e = e.to_string();
                    assert!(
                        e.starts_with(&format!("corrupt or truncated MCAP ({cut} bytes)")),
                        "{e}"
                    );
                    assert!(
                        kept.is_empty(),
                        "refused at {cut} after keeping scans before"
                    );
                    refused += 1;
                }
            }
        }
        assert!(kept.windows(2).all(|w| w[0] <= w[1]), "{kept:?}");
        // Cuts before the first scan are refused; later ones keep what came before.
        assert!(
            refused > 0 && !kept.is_empty(),
            "{refused} refused, kept {kept:?}"
        );
        let e = err(&bag[..100], "/scan", None);
        assert!(
            e.starts_with("corrupt or truncated MCAP (100 bytes) after "),
            "{e}"
        );
        assert!(e.ends_with(eof), "{e}");
        let missing = std::env::temp_dir().join("no-such-dir-ros2/bag.mcap");
        let e = read_bag(&missing, "/scan", None).unwrap_err().to_string();
        assert!(
            e.contains("no-such-dir-ros2/bag.mcap: cannot read: "),
            "{e}"
        );
    }
}
