//! A bag file in rosbag2's sqlite3 storage (`.db3`): a `topics` table (id, name, type,
//! serialization format) and a `messages` table (topic id, timestamp in ns, CDR data), the
//! layout of every ROS 2 release from Foxy on. Only the rows of the wanted topics are read, in
//! the order of the bag's timestamp index; a big message of another topic (an image) is never
//! loaded, as SQLite reads a row's data only when it is asked for.

use std::collections::HashMap;
use std::path::Path;

use rusqlite::{Connection, OpenFlags};

use super::{Asked, BagErrorKind, Collected, Ros2Bag, Want};

/// Reads the asked topics from the `.db3` file at `path`, never writing to it.
pub(super) fn read_sqlite(path: &Path, asked: &Asked<'_>) -> Result<Ros2Bag, BagErrorKind> {
    let sqlite = |at: &str| {
        let at = at.to_owned();
        move |source| BagErrorKind::Sqlite { at, source }
    };
    // Read-only: a bag is evidence, and may sit on a read-only medium.
    let connection = Connection::open_with_flags(
        path,
        OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
    )
    .map_err(sqlite("open"))?;
    harden(&connection)?;
    let topics = read_topics(&connection).map_err(sqlite("topics table"))?;
    let mut wanted: HashMap<i64, (Want, &str)> = HashMap::new();
    for (id, name, kind, format) in &topics {
        // A .db3 names the type, not the schema language: always a ROS 2 .msg.
        if let Some(want) = asked.want(name, Some(kind), "ros2msg", format)? {
            wanted.insert(*id, (want, name));
        }
    }
    asked.missing(
        topics
            .iter()
            .map(|(_, name, kind, _)| (name.as_str(), kind.as_str())),
    )?;
    let ids: Vec<String> = wanted.keys().map(i64::to_string).collect();
    // The ids are the database's own integers, so they go into the text as they are.
    let query = format!(
        "SELECT id, topic_id, timestamp, data FROM messages WHERE topic_id IN ({}) ORDER BY timestamp, id",
        ids.join(",")
    );
    let mut collected = Collected::default();
    let mut damage = None;
    let mut statement = connection
        .prepare(&query)
        .map_err(sqlite("messages table"))?;
    let mut rows = statement.query([]).map_err(sqlite("messages table"))?;
    let mut taken = 0usize;
    loop {
        let row = match rows.next() {
            Ok(Some(row)) => row,
            Ok(None) => break,
            // A damaged database keeps the rows before the damage, once it has scans to give.
            Err(e) if !collected.scans.is_empty() => {
                damage = Some(format!("after {taken} messages: {e}"));
                break;
            }
            Err(e) => return Err(sqlite(&format!("messages, after {taken} rows"))(e)),
        };
        let read = |row: &rusqlite::Row<'_>| -> rusqlite::Result<(i64, i64, i64, Vec<u8>)> {
            Ok((row.get(0)?, row.get(1)?, row.get(2)?, row.get(3)?))
        };
        let (row_id, topic_id, timestamp, data) =
            read(row).map_err(sqlite(&format!("messages, after {taken} rows")))?;
        taken += 1;
        let Some(&(want, topic)) = wanted.get(&topic_id) else {
            continue;
        };
        // A negative time is before 1970: no recorder writes one; taken as 0.
        let log_time = u64::try_from(timestamp).unwrap_or(0);
        collected.take_stored(asked, (want, log_time, &data), topic, || {
            format!("row {row_id}")
        })?;
    }
    Ok(collected.into_bag(damage))
}

/// A bag is someone else's file, possibly hostile: its two tables must be tables (a view could
/// compute rows without end), none of its values may be larger than a message we would
/// decompress, its schema may call no function with side effects, and damaged pages are
/// found rather than trusted.
fn harden(connection: &Connection) -> Result<(), BagErrorKind> {
    let sqlite = |source| BagErrorKind::Sqlite {
        at: "open".into(),
        source,
    };
    let largest = i32::try_from(super::LARGEST_MESSAGE).unwrap_or(i32::MAX);
    connection
        .set_limit(rusqlite::limits::Limit::SQLITE_LIMIT_LENGTH, largest)
        .map_err(sqlite)?;
    connection
        .pragma_update(None, "trusted_schema", "OFF")
        .map_err(sqlite)?;
    connection
        .pragma_update(None, "cell_size_check", "ON")
        .map_err(sqlite)?;
    for table in ["topics", "messages"] {
        let kind: Option<String> = connection
            .query_row(
                "SELECT type FROM sqlite_schema WHERE name = ?1",
                [table],
                |row| row.get(0),
            )
            .or_else(|e| match e {
                rusqlite::Error::QueryReturnedNoRows => Ok(None),
                e => Err(e),
            })
            .map_err(sqlite)?;
        match kind.as_deref() {
            Some("table") => {}
            Some(other) => {
                return Err(BagErrorKind::NotRosbag2(format!(
                    "its {table} is a {other}, not a table"
                )));
            }
            None => {
                return Err(BagErrorKind::NotRosbag2(format!("no {table} table")));
            }
        }
    }
    Ok(())
}

/// Every topic: (id, name, type, serialization format).
fn read_topics(connection: &Connection) -> rusqlite::Result<Vec<(i64, String, String, String)>> {
    let mut statement =
        connection.prepare("SELECT id, name, type, serialization_format FROM topics")?;
    statement
        .query_map([], |row| {
            Ok((row.get(0)?, row.get(1)?, row.get(2)?, row.get(3)?))
        })?
        .collect()
}

#[cfg(test)]
pub(super) mod tests {
    use super::super::read_bag;
    use crate::sense::ros2::msgs::tests::{assert_scan_eq, odom, scan};
    use crate::sense::ros2::msgs::{LASER_SCAN, ODOMETRY};

    /// A `.db3` laid out as rosbag2 Humble writes it: `/scan` (3 scans, rows out of time
    /// order), `/odom` (2), a `/camera` image and a `/scan_bad` whose payload is cut.
    pub(in crate::sense::ros2::bag) fn write_db3(path: &std::path::Path) {
        let db = rusqlite::Connection::open(path).unwrap();
        db.execute_batch(
            "CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);
             INSERT INTO schema VALUES (3, 'humble');
             CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
                 serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);
             CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,
                 timestamp INTEGER NOT NULL, data BLOB NOT NULL);
             CREATE INDEX timestamp_idx ON messages (timestamp ASC);",
        )
        .unwrap();
        for (id, name, kind, format) in [
            (1, "/scan", LASER_SCAN, "cdr"),
            (2, "/odom", ODOMETRY, "cdr"),
            (3, "/camera", "sensor_msgs/msg/Image", "cdr"),
            (4, "/scan_bad", LASER_SCAN, "cdr"),
            (5, "/scan_json", LASER_SCAN, "json"),
        ] {
            db.execute(
                "INSERT INTO topics VALUES (?1, ?2, ?3, ?4, '')",
                rusqlite::params![id, name, kind, format],
            )
            .unwrap();
        }
        let put = |topic: i64, t: i64, data: Vec<u8>| {
            db.execute(
                "INSERT INTO messages (topic_id, timestamp, data) VALUES (?1, ?2, ?3)",
                rusqlite::params![topic, t, data],
            )
            .unwrap();
        };
        for (i, frame) in ["", "a", "abc"].into_iter().enumerate() {
            // Rows logged at 2, 1, 0 s (+5 ns): the reader goes by time, not by row.
            put(
                1,
                (2 - i as i64) * 1_000_000_000 + 5,
                scan(frame, i).encode(),
            );
            put(3, i as i64, vec![7; 100_000]);
        }
        for i in 0..2 {
            put(
                2,
                1_500_000_000 * i as i64,
                odom("odom", "base_link", i).encode(),
            );
        }
        put(4, 3_000_000_000, scan("x", 1).encode()[..26].to_vec());
    }

    #[test]
    fn reads_a_humble_db3_by_time_and_names_what_is_wrong() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run_0.db3");
        write_db3(&path);
        let bag = read_bag(&path, "/scan", Some("/odom")).unwrap();
        let times: Vec<f64> = bag.scans.iter().map(|m| m.log_time).collect();
        assert_eq!(times, [5e-9, 1.000000005, 2.000000005]);
        for (m, (i, frame)) in bag.scans.iter().zip([(2, "abc"), (1, "a"), (0, "")]) {
            assert_scan_eq(&m.message, &scan(frame, i));
        }
        assert_eq!(bag.odometry.len(), 2);
        assert_eq!(bag.odometry[1].message, odom("odom", "base_link", 1));
        assert_eq!(bag.damage, None);
        let name = path.display().to_string();
        let e =
            |scan: &str, odom: Option<&str>| read_bag(&path, scan, odom).unwrap_err().to_string();
        assert_eq!(
            e("/camera", None),
            format!("{name}: /camera carries sensor_msgs/msg/Image, expected {LASER_SCAN}")
        );
        assert_eq!(
            e("/scan_json", None),
            format!("{name}: /scan_json has message encoding \"json\", expected \"cdr\"")
        );
        assert!(
            e("/scan", Some("/odometry")).starts_with(&format!(
                "{name}: no topic /odometry; the bag has: /camera (sensor_msgs/msg/Image), /odom ({ODOMETRY})"
            )),
            "{}",
            e("/scan", Some("/odometry"))
        );
        let bad = e("/scan_bad", None);
        assert!(
            bad.starts_with(&format!(
                "{name}: /scan_bad message row 9 at log time 3.000000000 s: LaserScan.angle_max"
            )),
            "{bad}"
        );
        // An SQLite file that is not a bag.
        let other = dir.path().join("other.db3");
        rusqlite::Connection::open(&other)
            .unwrap()
            .execute_batch("CREATE TABLE t(x INTEGER);")
            .unwrap();
        let e = read_bag(&other, "/scan", None).unwrap_err().to_string();
        assert!(
            e.contains("not a rosbag2 sqlite3 bag: no topics table"),
            "{e}"
        );
        // A hostile one: `messages` a view that would count without end.
        let hostile = dir.path().join("hostile.db3");
        write_db3(&hostile);
        rusqlite::Connection::open(&hostile)
            .unwrap()
            .execute_batch(
                "DROP TABLE messages;
                 CREATE VIEW messages AS WITH RECURSIVE n(i) AS (SELECT 1 UNION ALL SELECT i + 1 FROM n)
                     SELECT i AS id, 1 AS topic_id, i AS timestamp, zeroblob(1000) AS data FROM n;",
            )
            .unwrap();
        let e = read_bag(&hostile, "/scan", None).unwrap_err().to_string();
        assert!(e.contains("its messages is a view, not a table"), "{e}");
    }
}
