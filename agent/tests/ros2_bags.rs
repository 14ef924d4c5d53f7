//! A team's ROS 2 bag through our SLAM: a simulated run written as a ROS 2 bag would be
//! (MCAP, CDR `sensor_msgs/msg/LaserScan`, `nav_msgs/msg/Odometry` and `/tf_static`, from the
//! public message definitions) reads as the very scans of that run's laser log, also with the
//! laser mounted upside down, and SLAM on it follows the truth; wrong topics are clear errors.

mod common;

use agent::commands::slam::{SlamConfig, SlamOptions, run};
use agent::eval::{absolute_error, read_trajectory};
use agent::geom::Pose2;
use agent::sense::carmen::{CarmenReader, CarmenRecord};
use agent::sense::ros2::laser_log::laser_log;
use agent::sense::ros2::msgs::{
    self, Header, LASER_SCAN, LASER_SCAN_DEFINITION, ODOMETRY, ODOMETRY_DEFINITION, TF_MESSAGE,
    TF_MESSAGE_DEFINITION, Time, TransformStamped,
};
use glam::DQuat;
use std::collections::BTreeMap;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::process::Command;

fn sim_log(dir: &Path) -> PathBuf {
    common::sim_log(dir, "maze", 20.0, 11)
}

fn stamp(t: f64) -> Time {
    let nanos = (t * 1e9).round() as i64;
    Time {
        sec: (nanos / 1_000_000_000) as i32,
        nanosec: (nanos % 1_000_000_000) as u32,
    }
}

/// The laser log written as a ROS 2 bag: the laser in frame `laser`, its mount in
/// `/tf_static`, odometry from the scans' odometry poses; upside down, the laser's own
/// bearings run the other way, as such a driver reports them.
fn write_bag(log: &Path, bag: &Path, upside_down: bool) -> usize {
    let text = std::fs::File::open(log).unwrap();
    let records: Vec<CarmenRecord> = CarmenReader::new(BufReader::new(text), "laser.clf")
        .map(Result::unwrap)
        .collect();
    let mut writer = mcap::WriteOptions::new()
        .profile("ros2")
        .create(std::io::BufWriter::new(std::fs::File::create(bag).unwrap()))
        .unwrap();
    let scan_schema = writer
        .add_schema(LASER_SCAN, "ros2msg", LASER_SCAN_DEFINITION.as_bytes())
        .unwrap();
    let odom_schema = writer
        .add_schema(ODOMETRY, "ros2msg", ODOMETRY_DEFINITION.as_bytes())
        .unwrap();
    let tf_schema = writer
        .add_schema(TF_MESSAGE, "ros2msg", TF_MESSAGE_DEFINITION.as_bytes())
        .unwrap();
    let imu_schema = writer
        .add_schema("sensor_msgs/msg/Imu", "ros2msg", b"std_msgs/Header header")
        .unwrap();
    let none = BTreeMap::new();
    let scan_channel = writer
        .add_channel(scan_schema, "/scan", "cdr", &none)
        .unwrap();
    let odom_channel = writer
        .add_channel(odom_schema, "/odom", "cdr", &none)
        .unwrap();
    let tf_channel = writer
        .add_channel(tf_schema, "/tf_static", "cdr", &none)
        .unwrap();
    writer
        .add_channel(imu_schema, "/imu", "cdr", &none)
        .unwrap();
    let mut sequence = 0;
    let mut put = |writer: &mut mcap::Writer<_>, channel_id, t: f64, data: Vec<u8>| {
        sequence += 1;
        let nanos = (t * 1e9).round() as u64;
        writer
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id,
                    sequence,
                    log_time: nanos,
                    publish_time: nanos,
                },
                &data,
            )
            .unwrap();
    };
    let mut scans = 0;
    let mut mounted = false;
    for r in &records {
        let CarmenRecord::Laser(l) = r else { continue };
        let t = l.scan.time;
        if !mounted {
            mounted = true;
            let yaw = DQuat::from_rotation_z(l.mount.theta);
            let rotation = if upside_down {
                yaw * DQuat::from_rotation_x(std::f64::consts::PI)
            } else {
                yaw
            };
            let tf = msgs::TfMessage {
                transforms: vec![TransformStamped {
                    header: Header {
                        stamp: stamp(t),
                        frame_id: "base_link".into(),
                    },
                    child_frame_id: "laser".into(),
                    translation: [l.mount.x, l.mount.y, 0.3],
                    rotation: rotation.to_array(),
                }],
            };
            put(&mut writer, tf_channel, t, tf.encode());
        }
        let n = l.scan.ranges.len();
        let mut ranges: Vec<f32> = (0..n)
            .map(|i| {
                if l.scan.is_valid(i) {
                    l.scan.ranges[i]
                } else {
                    f32::INFINITY
                }
            })
            .collect();
        let last = l.scan.bearing(n - 1);
        let (angle_min, angle_max) = if upside_down {
            ranges.reverse();
            (-last, -l.scan.angle_min)
        } else {
            (l.scan.angle_min, last)
        };
        let scan = msgs::LaserScan {
            header: Header {
                stamp: stamp(t),
                frame_id: "laser".into(),
            },
            angle_min: angle_min as f32,
            angle_max: angle_max as f32,
            angle_increment: l.scan.angle_increment as f32,
            time_increment: 0.0,
            scan_time: 0.025,
            range_min: l.scan.range_min as f32,
            range_max: l.scan.range_max as f32,
            ranges,
            intensities: vec![],
        };
        put(&mut writer, scan_channel, t, scan.encode());
        let q = DQuat::from_rotation_z(l.odometry.theta);
        let odometry = msgs::Odometry {
            header: Header {
                stamp: stamp(t),
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            pose: msgs::PoseWithCovariance {
                pose: msgs::Pose {
                    position: [l.odometry.x, l.odometry.y, 0.0],
                    orientation: q.to_array(),
                },
                covariance: [0.0; 36],
            },
            twist: msgs::TwistWithCovariance {
                twist: msgs::Twist::default(),
                covariance: [0.0; 36],
            },
        };
        put(&mut writer, odom_channel, t, odometry.encode());
        scans += 1;
    }
    writer.finish().unwrap();
    scans
}

fn options(log: PathBuf, trajectory: PathBuf) -> SlamOptions {
    let mut config = SlamConfig::default();
    config.tracker.beam_step = 3;
    SlamOptions {
        particles: 10,
        threads: 2,
        config,
        ..SlamOptions::new(log, trajectory)
    }
}

/// Each valid beam of a scan as (bearing on the robot, range), in sweep order.
fn beams(scan: &agent::sense::LaserScan, mount: Pose2) -> Vec<(f64, f32)> {
    (0..scan.ranges.len())
        .filter(|&i| scan.is_valid(i))
        .map(|i| (mount.theta + scan.bearing(i), scan.ranges[i]))
        .collect()
}

/// The laser log's scans, as `agent sim` wrote them.
fn logged_scans(log: &Path) -> Vec<agent::sense::carmen::LaserRecord> {
    let text = std::fs::File::open(log).unwrap();
    CarmenReader::new(BufReader::new(text), "laser.clf")
        .filter_map(|r| match r.unwrap() {
            CarmenRecord::Laser(l) => Some(*l),
            _ => None,
        })
        .collect()
}

/// Checks that `read` gives the very scans of `logged` (bearings in the robot's frame, ranges
/// bit for bit, the mount); returns how many odometry records it gives.
fn assert_reads_as_logged(
    read: &agent::sense::ros2::bag::Ros2Bag,
    logged: &[agent::sense::carmen::LaserRecord],
    upside_down: bool,
) -> usize {
    let converted = laser_log(read, None);
    assert_eq!(converted.upside_down, upside_down);
    let lasers: Vec<_> = converted.lasers().collect();
    assert_eq!(lasers.len(), logged.len());
    for (ours, theirs) in lasers.iter().zip(logged) {
        assert!((ours.scan.time - theirs.scan.time).abs() < 1e-6);
        assert!(ours.mount.position().distance(theirs.mount.position()) < 1e-6);
        let (a, b) = (
            beams(&ours.scan, ours.mount),
            beams(&theirs.scan, theirs.mount),
        );
        assert_eq!(a.len(), b.len(), "valid beams at {}", ours.scan.time);
        for ((bearing_a, range_a), (bearing_b, range_b)) in a.iter().zip(&b) {
            assert!(
                (bearing_a - bearing_b).abs() < 1e-5,
                "{bearing_a} vs {bearing_b}"
            );
            assert_eq!(range_a, range_b);
        }
    }
    converted
        .records
        .iter()
        .filter(|r| matches!(r, CarmenRecord::Odometry(_)))
        .count()
}

#[test]
fn a_ros2_bag_reads_as_its_laser_log_and_slam_follows_the_truth_on_it() {
    let dir = tempfile::tempdir().unwrap();
    let log = sim_log(dir.path());
    let logged = logged_scans(&log);
    let truth = read_trajectory(&dir.path().join("truth.txt")).unwrap();
    for upside_down in [false, true] {
        let bag = dir.path().join(format!("run-{upside_down}.mcap"));
        let scans = write_bag(&log, &bag, upside_down);
        let read = agent::sense::ros2::bag::read_bag(&bag, "/scan", Some("/odom")).unwrap();
        let odometry = assert_reads_as_logged(&read, &logged, upside_down);
        assert_eq!(odometry, scans);
        let trajectory = dir.path().join(format!("from_bag-{upside_down}.txt"));
        let summary = run(&options(bag, trajectory.clone())).unwrap();
        assert_eq!(summary.scans, scans);
        let (error, matched) =
            absolute_error(&read_trajectory(&trajectory).unwrap(), &truth).unwrap();
        println!("upside down {upside_down}: {error:?}");
        assert_eq!(matched, truth.poses.len());
        assert!(error.mean < 0.15, "upside down {upside_down}: {error:?}");
    }
}

#[test]
fn agent_slam_reads_a_bag_with_odometry_and_names_a_wrong_topic() {
    let dir = tempfile::tempdir().unwrap();
    let log = sim_log(dir.path());
    let bag = dir.path().join("run.mcap");
    write_bag(&log, &bag, false);
    let agent = env!("CARGO_BIN_EXE_agent");
    let trajectory = dir.path().join("t.txt");
    let out = Command::new(agent)
        .arg("slam")
        .arg(&bag)
        .args([
            "--scan-topic",
            "/scan",
            "--odom-topic",
            "/odom",
            "--particles",
            "10",
        ])
        .arg("--trajectory")
        .arg(&trajectory)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("laser mount") && stderr.contains("/tf_static: laser in base_link"),
        "{stderr}"
    );
    let truth = read_trajectory(&dir.path().join("truth.txt")).unwrap();
    let estimate = read_trajectory(&trajectory).unwrap();
    let (error, matched) = absolute_error(&estimate, &truth).unwrap();
    println!("agent slam on the bag, odometry on: {error:?}");
    assert_eq!(matched, truth.poses.len());
    assert!(error.mean < 0.15, "{error:?}");
    for (topic, wanted) in [
        (
            "/imu",
            "/imu carries sensor_msgs/msg/Imu, expected sensor_msgs/msg/LaserScan",
        ),
        (
            "/scans",
            "no topic /scans; the bag has: /imu (sensor_msgs/msg/Imu), /odom",
        ),
    ] {
        let out = Command::new(agent)
            .arg("slam")
            .arg(&bag)
            .args(["--scan-topic", topic, "--trajectory"])
            .arg(dir.path().join("never.txt"))
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success());
        assert!(
            stderr.contains(wanted) && stderr.contains("run.mcap"),
            "{stderr}"
        );
    }
}

#[test]
fn a_laser_mount_behind_the_base_parses_with_its_leading_minus() {
    let dir = tempfile::tempdir().unwrap();
    let log = sim_log(dir.path());
    let bag = dir.path().join("run.mcap");
    write_bag(&log, &bag, false);
    let out = Command::new(env!("CARGO_BIN_EXE_agent"))
        .arg("slam")
        .arg(&bag)
        .args([
            "--laser-mount",
            "-0.03,0,0",
            "--max-scans",
            "20",
            "--trajectory",
        ])
        .arg(dir.path().join("t.txt"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("laser mount") && stderr.contains("-0.03"),
        "the mount given is not said: {stderr}"
    );
}

/// The run written for the `rosbags` peer: the mount, then one JSON line per scan.
fn write_run_for_rosbags(log: &Path, out: &Path) {
    use std::fmt::Write;
    let text = std::fs::File::open(log).unwrap();
    let records: Vec<CarmenRecord> = CarmenReader::new(BufReader::new(text), "laser.clf")
        .map(Result::unwrap)
        .collect();
    let mut lines = String::new();
    let mut mounted = false;
    for r in &records {
        let CarmenRecord::Laser(l) = r else { continue };
        if !mounted {
            mounted = true;
            let m = l.mount;
            writeln!(
                lines,
                "{}",
                serde_json::json!({"mount": [m.x, m.y, 0.3, m.theta]})
            )
            .unwrap();
        }
        let ranges: Vec<Option<f32>> = (0..l.scan.ranges.len())
            .map(|i| l.scan.is_valid(i).then_some(l.scan.ranges[i]))
            .collect();
        let o = l.odometry;
        let line = serde_json::json!({
            "t": l.scan.time,
            "angle_min": l.scan.angle_min,
            "angle_increment": l.scan.angle_increment,
            "range_min": l.scan.range_min,
            "range_max": l.scan.range_max,
            "ranges": ranges,
            "odom": [o.x, o.y, o.theta],
        });
        writeln!(lines, "{line}").unwrap();
    }
    std::fs::write(out, lines).unwrap();
}

#[test]
fn bags_rosbags_writes_read_as_the_laser_log_in_each_storage_and_compression() {
    // rosbags (PyPI) writes the bag folders: sqlite3 as Humble's recorder does, MCAP as
    // Jazzy's, and zstd of whole files and of each message; a camera topic rides along.
    let python = common::peers::python_with("rosbags", ROSBAGS, &[]);
    let dir = tempfile::tempdir().unwrap();
    let log = sim_log(dir.path());
    let logged = logged_scans(&log);
    let run_file = dir.path().join("run.jsonl");
    write_run_for_rosbags(&log, &run_file);
    let mut folders = Vec::new();
    for (storage, compression) in [
        ("sqlite3", "none"),
        ("sqlite3", "file"),
        ("sqlite3", "message"),
        ("mcap", "none"),
    ] {
        let folder = dir.path().join(format!("bag-{storage}-{compression}"));
        let out = Command::new(&python)
            .arg(common::peers::script("rosbags_write.py"))
            .arg(&run_file)
            .arg(&folder)
            .args([storage, compression])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "rosbags could not write the bag: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let read = agent::sense::ros2::bag::read_bag(&folder, "/scan", Some("/odom"))
            .unwrap_or_else(|e| panic!("{storage}, compression {compression}: {e}"));
        assert_eq!(read.damage, None);
        let odometry = assert_reads_as_logged(&read, &logged, false);
        assert_eq!(odometry, logged.len(), "{storage}, {compression}");
        folders.push(folder);
    }
    // A .db3 file given alone reads as its folder does.
    let db3 = std::fs::read_dir(&folders[0])
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "db3"))
        .expect("rosbags wrote a .db3");
    let alone = agent::sense::ros2::bag::read_bag(&db3, "/scan", Some("/odom")).unwrap();
    assert_reads_as_logged(&alone, &logged, false);
    // And `agent slam` takes the folder and follows the truth.
    let trajectory = dir.path().join("t.txt");
    let out = Command::new(env!("CARGO_BIN_EXE_agent"))
        .arg("slam")
        .arg(&folders[0])
        .args(["--odom-topic", "/odom", "--particles", "10", "--trajectory"])
        .arg(&trajectory)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let truth = read_trajectory(&dir.path().join("truth.txt")).unwrap();
    let (error, matched) = absolute_error(&read_trajectory(&trajectory).unwrap(), &truth).unwrap();
    println!("agent slam on rosbags' sqlite3 folder: {error:?}");
    assert_eq!(matched, truth.poses.len());
    assert!(error.mean < 0.15, "{error:?}");
}

/// The rosbags release the peer test installs (`.ci/run` installs it too).
const ROSBAGS: &str = "0.11.9";

#[test]
fn a_bag_the_simulator_writes_reads_in_rosbags_as_in_ours() {
    // rosbags (PyPI) reads `agent sim --ros2-bag` of a low-cost lidar: the same scans, each with
    // its beam timing and its own beam count, the odometry, and the laser's mount.
    let python = common::peers::python_with("rosbags", ROSBAGS, &[]);
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("lds02.toml");
    std::fs::write(&config, "[laser]\nmodel = \"lds-02\"\n").unwrap();
    let out_dir = dir.path().join("run");
    let sim = Command::new(env!("CARGO_BIN_EXE_agent"))
        .args([
            "sim",
            "--world",
            "lab",
            "--duration",
            "6",
            "--rgbd-every",
            "0",
            "--ros2-bag",
        ])
        .arg("--config")
        .arg(&config)
        .arg("--out")
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(
        sim.status.success(),
        "{}",
        String::from_utf8_lossy(&sim.stderr)
    );
    let bag = out_dir.join("bag.mcap");
    let peer = Command::new(&python)
        .arg(common::peers::script("rosbags_read.py"))
        .arg(&bag)
        .output()
        .unwrap();
    assert!(
        peer.status.success(),
        "rosbags could not read the bag: {}",
        String::from_utf8_lossy(&peer.stderr)
    );
    let theirs: serde_json::Value = serde_json::from_slice(&peer.stdout).unwrap();
    let ours = agent::sense::ros2::bag::read_bag(&bag, "/scan", Some("/odom")).unwrap();
    assert_eq!(theirs["topics"]["/scan"], ours.scans.len());
    assert_eq!(theirs["topics"]["/odom"], ours.odometry.len());
    assert_eq!(ours.scans.len(), 31, "5 Hz for 6 s");
    let scans = theirs["scans"].as_array().unwrap();
    let counts: std::collections::BTreeSet<u64> =
        scans.iter().map(|s| s[2].as_u64().unwrap()).collect();
    assert!(counts.len() > 1, "beam counts that vary: {counts:?}");
    for (t, o) in scans.iter().zip(&ours.scans) {
        let stamp = t[0].as_f64().unwrap();
        assert!((stamp - o.message.header.stamp.seconds()).abs() < 1e-6);
        let increment = t[1].as_f64().unwrap();
        assert!(increment > 0.0 && (increment - f64::from(o.message.time_increment)).abs() < 1e-9);
        assert_eq!(t[2].as_u64().unwrap() as usize, o.message.ranges.len());
    }
    let tf = &theirs["tf_static"][0];
    assert_eq!(
        (tf[0].as_str(), tf[1].as_str()),
        (Some("base_link"), Some("laser"))
    );
    assert!((tf[2].as_f64().unwrap() - 0.12).abs() < 1e-9);
}
