//! A bag file stored as MCAP, streamed record by record with the recordings' guarded reader
//! (schema, channel and message records, chunks decompressed, in file order). Walking records
//! rather than mcap's `MessageStream` lets us see every channel, even one without messages, so
//! "topic missing" can list what the bag really has.

use std::collections::{BTreeMap, HashMap};

use mcap::records::Record;

use super::{Asked, BagErrorKind, Collected, Ros2Bag, Want, seconds};

/// Reads the asked topics from `source`, an MCAP file of `size` bytes from its start.
pub(super) fn read_mcap(
    source: impl std::io::Read,
    size: u64,
    asked: &Asked<'_>,
) -> Result<Ros2Bag, BagErrorKind> {
    use BagErrorKind::*;
    let (mut messages, mut last_ns) = (0usize, None::<u64>);
    let at = |messages, last: Option<u64>| {
        let last = last.map_or(String::new(), |ns| {
            format!(", last log time {:.9} s", seconds(ns))
        });
        format!("({size} bytes) after {messages} messages{last}")
    };
    let corrupt = |source, messages, last| Corrupt {
        at: at(messages, last),
        source,
    };
    let mut reader = crate::record::mcap_file::Records::new(source, size, false, false);
    // Schema id -> (name, encoding); channel id -> (topic, schema id).
    let mut schemas: HashMap<u16, (String, String)> = HashMap::new();
    let mut channels: BTreeMap<u16, (String, u16)> = BTreeMap::new();
    let mut wanted: HashMap<u16, Want> = HashMap::new();
    let mut collected = Collected::default();
    let mut damage = None;
    while let Some(record) = crate::record::mcap_file::next_guarded(&mut reader) {
        // A record the reader could not take runs past the end of the file.
        let record = record.unwrap_or(Err(mcap::McapError::UnexpectedEof));
        let record = match record {
            Ok(r) => r,
            // A bag cut short keeps what came before the cut, once it has scans to give; a disk
            // that fails to read is no cut, and is said as an error.
            Err(e) if !collected.scans.is_empty() && !matches!(e, mcap::McapError::Io(_)) => {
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
                let (name, encoding) = schema.map_or((None, ""), |(n, e)| (Some(n.as_str()), e));
                if let Some(want) = asked.want(&c.topic, name, encoding, &c.message_encoding)? {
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
                collected.take_stored(
                    asked,
                    (want, h.log_time, &data),
                    &channels[&h.channel_id].0,
                    || format!("sequence {}", h.sequence),
                )?;
            }
            _ => {}
        }
    }
    asked.missing(channels.values().map(|(topic, schema)| {
        let name = schemas.get(schema).map_or("no schema", |(n, _)| n.as_str());
        (topic.as_str(), name)
    }))?;
    Ok(collected.into_bag(damage))
}

#[cfg(test)]
mod tests {
    use super::super::{BagMessage, read_bag};
    use super::*;
    use crate::sense::ros2::msgs::tests::{assert_scan_eq, odom, scan};
    use crate::sense::ros2::msgs::{LASER_SCAN, LaserScan, ODOMETRY};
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

    /// The asked topics of the tests: `/scan`, no odometry.
    const SCAN: Asked<'static> = Asked {
        scan: "/scan",
        odom: None,
        zstd_messages: false,
    };

    /// Reads `bag` (bytes) with the asked topics of the tests.
    fn read_bytes(bag: &[u8]) -> Result<Ros2Bag, BagErrorKind> {
        read_mcap(bag, bag.len() as u64, &SCAN)
    }

    #[test]
    fn keeps_what_a_cut_bag_holds() {
        let bag = write_test_bag(Some(mcap::Compression::Zstd));
        let whole = read_bytes(&bag).unwrap();
        assert_eq!(whole.damage, None);
        // Cut inside the closing magic: every message was read, and the cut is reported.
        let cut = bag.len() - 3;
        let eof = "MCAP file ended in the middle of a record";
        let last = "after 12 messages, last log time 2.000000000 s";
        let salvaged = read_bytes(&bag[..cut]).unwrap();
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
            match read_bytes(&bag[..cut]) {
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
    }
}
