//! A ROS 2 robot as its operators and its team's ROS 2 tools see it: Cyclone DDS (PyPI
//! `cyclonedds`, nobody's here) plays the simulator's arena log as a ROS 2 robot's drivers would;
//! `agent serve --ros2` (in this process) maps it live and serves it over QUIC; operators'
//! stations (this crate's binary, headless) drive it, one has its radio cut (killed), another
//! presses the e-stop and drives on; Cyclone reads `/cmd_vel`, `/map`, `/tf`, the pose and the
//! markers back. Discovery is by multicast, so the test runs itself again inside a network
//! namespace of its own (`unshare -n`, as root): no packet leaves the machine.

#[path = "../../agent/tests/common/peers.rs"]
mod peers;

use agent::commands::serve::{ServeOptions, serve};
use agent::platform::ros2::{Ros2Config, Ros2Topics};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Seconds of the simulator's log the robot plays.
const PLAYED: f64 = 120.0;

/// The DDS domain and the agent's QUIC port (alone in the namespace, any would do).
const DOMAIN: u16 = 12;
const PORT: u16 = 7461;

/// When the first station is killed (s into the log), and how long its commands live on the
/// agent (the deadman) plus the most the stop may take to reach the base: the zero on
/// `cmd_vel` must come within 300 ms of the cut.
const CUT_AT: f64 = 16.0;
const STOPPED_WITHIN: f64 = 0.3;

/// The second station: drives 4 s, presses the e-stop, tries to drive 4 s more.
const ESTOP_STATION_AT: f64 = 24.0;

/// The simulated robot's body, as `agent robot-config` prints it, less the arm (a ROS 2 robot's
/// camera is not read yet): its laser 0.12 m ahead of base_link, 40 Hz.
const ROBOT_TOML: &str = "name = \"simulated tracked robot on ROS 2\"
footprint_radius = 0.3
control_period = 0.025
has_base = true

[laser]
x = 0.12
y = 0.0
z = 0.35
yaw = 0.0

[limits]
max_linear = 0.5
max_angular = 1.5

[timeouts]
laser = 0.25
imu = 1.0
";

/// Makes an identity in `dir` with the agent's or the station's keygen; its fingerprint.
fn identity(dir: &Path, name: &str) -> String {
    proto::identity::Identity::create(dir, name)
        .unwrap_or_else(|e| panic!("identity in {}: {e}", dir.display()))
        .fingerprint()
        .to_string()
}

fn station(id: &Path, name: &str, duration: f64, teleop: &str, stats: &Path) -> Vec<String> {
    [
        env!("CARGO_BIN_EXE_station"),
        "--headless",
        "--connect",
        &format!("127.0.0.1:{PORT}"),
        "--identity",
        &id.display().to_string(),
        "--name",
        name,
        "--duration",
        &duration.to_string(),
        "--teleop",
        teleop,
        "--stats",
        &stats.display().to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

fn poses_published(outputs: &serde_json::Value) -> u64 {
    outputs["poses"].as_u64().unwrap()
}

#[test]
fn an_operator_drives_a_ros_2_robot_and_the_team_sees_the_map_it_builds() {
    if peers::rerun_in_own_network(
        "an_operator_drives_a_ros_2_robot_and_the_team_sees_the_map_it_builds",
    ) {
        return;
    }
    let python = peers::python_with("cyclonedds", "11.0.1", &[]);
    let dir = tempfile::tempdir().unwrap();
    let log_dir = dir.path().join("log");
    agent::commands::sim::record(&agent::commands::sim::SimRunOptions {
        world: "arena".into(),
        config: None,
        duration: PLAYED + 2.0,
        seed: 5,
        out: log_dir.clone(),
        realtime: false,
        rgbd_every: Some(0.0),
        progress: false,
        ros2_bag: false,
    })
    .expect("the simulator records");
    let log = log_dir.join("laser.clf");
    let robot = dir.path().join("robot.toml");
    std::fs::write(&robot, ROBOT_TOML).unwrap();
    let (agent_id, station_id) = (dir.path().join("agent-id"), dir.path().join("station-id"));
    identity(&agent_id, "robot");
    let authorized = dir.path().join("authorized");
    std::fs::write(
        &authorized,
        format!("{}\n", identity(&station_id, "station")),
    )
    .unwrap();
    let recording = dir.path().join("ros2.mcap");
    let (cut_stats, estop_stats) = (dir.path().join("cut.json"), dir.path().join("estop.json"));
    let side: PathBuf = dir.path().join("side.json");
    let estop_duration = PLAYED - ESTOP_STATION_AT + 1.5;
    std::fs::write(
        &side,
        serde_json::json!([
            {"name": "cut", "start_at": 6.0, "kill_at": CUT_AT,
             "argv": station(&station_id, "cut", 60.0, "0.2 0 60s", &cut_stats)},
            {"name": "estop", "start_at": ESTOP_STATION_AT, "kill_at": null,
             "argv": station(&station_id, "operator", estop_duration,
                             "0.2 0 4s; estop 1s; 0.2 0 4s", &estop_stats)},
        ])
        .to_string(),
    )
    .unwrap();

    // The agent, as `agent serve --ros2 --robot robot.toml --record ros2.mcap` runs it.
    let options = ServeOptions {
        world: String::new(),
        listen: format!("127.0.0.1:{PORT}").parse().unwrap(),
        identity: agent_id.clone(),
        authorized: authorized.clone(),
        duration: Some(PLAYED + 15.0),
        seed: 0,
        config: None,
        settings: None,
        record: Some(recording.clone()),
        laser: None,
        robot: Some(robot.clone()),
        scip_laser: None,
        ros2: Some(Ros2Config {
            namespace: "/".into(),
            domain_id: DOMAIN,
            topics: Ros2Topics::default(),
        }),
        ros2_names: Default::default(),
        lockstep: false,
        autonomy: None,
        figures_every: None,
    };
    let agent = std::thread::spawn(move || serve(&options).map_err(|e| format!("{e:#}")));
    let output = Command::new(&python)
        .arg(peers::script("ros2_log_robot.py"))
        .args([&DOMAIN.to_string(), &log.display().to_string()])
        .arg(PLAYED.to_string())
        .arg("--side")
        .arg(&side)
        .output()
        .expect("the Cyclone robot runs");
    let stderr = String::from_utf8_lossy(&output.stderr);
    let seen: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap_or_else(|e| {
        panic!(
            "the Cyclone robot printed {:?} ({e}); stderr: {stderr}",
            String::from_utf8_lossy(&output.stdout)
        )
    });
    agent
        .join()
        .expect("the agent's thread")
        .expect("agent serve --ros2");
    let outputs = &seen["outputs"];
    let started = seen["log_started"].as_f64().unwrap();
    let sides = &seen["side"];
    for name in ["cut", "estop"] {
        println!(
            "station {name}: {}",
            sides[name]["stderr"].as_str().unwrap_or("")
        );
    }

    // The agent tracked the robot's scans, a pose for each on `pose`, stamped as the scan was;
    // those it dropped when it fell behind are few.
    let scans = seen["sent"]["scans"].as_u64().unwrap();
    let poses = outputs["poses"].as_u64().unwrap();
    assert!(scans as f64 >= PLAYED * 35.0, "{scans} scans sent");
    println!(
        "{poses} poses for {scans} scans ({} dropped while the loop was behind)",
        scans.saturating_sub(poses)
    );
    assert!(poses * 10 >= scans * 9, "{poses} poses for {scans} scans");
    assert_eq!(outputs["poses_matched"].as_u64().unwrap(), poses);
    let (p50, p99) = (
        outputs["latency_p50_s"].as_f64().unwrap(),
        outputs["latency_p99_s"].as_f64().unwrap(),
    );
    println!(
        "a scan written to its pose published: p50 {p50:.4} s, p99 {p99:.4} s; the worst \
         (s into the log, s): {}",
        outputs["latency_worst"]
    );
    assert!(p50 < 0.1 && p99 < 0.3, "p50 {p50} s, p99 {p99} s");

    // Teleop reached the robot as cmd_vel; the cut radio stopped it within 300 ms.
    let commands: Vec<(f64, f64, f64)> = seen["cmd_vel_log"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            (
                c[0].as_f64().unwrap(),
                c[1].as_f64().unwrap(),
                c[2].as_f64().unwrap(),
            )
        })
        .collect();
    let moving = |&(_, v, w): &(f64, f64, f64)| v != 0.0 || w != 0.0;
    let killed = sides["cut"]["killed"]
        .as_f64()
        .expect("the first station was killed");
    let driven: Vec<_> = commands
        .iter()
        .filter(|c| c.0 > started + 6.0 && c.0 < killed)
        .collect();
    assert!(
        driven.iter().any(|c| c.1 > 0.1),
        "no teleop reached cmd_vel before the cut: {driven:?}"
    );
    let stop = commands
        .iter()
        .find(|c| c.0 > killed && !moving(c))
        .expect("a stop on cmd_vel after the cut");
    println!("radio cut to a zero on cmd_vel: {:.3} s", stop.0 - killed);
    assert!(
        stop.0 - killed <= STOPPED_WITHIN,
        "the stop came {:.3} s after the cut",
        stop.0 - killed
    );
    assert!(
        !commands
            .iter()
            .any(|c| c.0 > stop.0 && c.0 < started + ESTOP_STATION_AT && moving(c)),
        "driven again after the cut, before any other station"
    );

    // The second station drove it, then the e-stop latched: its later teleop never moved it.
    let pressed = started + ESTOP_STATION_AT + 4.0;
    assert!(
        commands
            .iter()
            .any(|c| c.0 > started + ESTOP_STATION_AT && c.0 < pressed && c.1 > 0.1),
        "the second station's teleop did not reach cmd_vel"
    );
    let after = pressed + 0.5;
    assert!(
        !commands.iter().any(|c| c.0 > after && moving(c)),
        "moved after the e-stop: {:?}",
        commands
            .iter()
            .filter(|c| c.0 > after && moving(c))
            .take(5)
            .collect::<Vec<_>>()
    );
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&estop_stats).unwrap()).unwrap();
    println!("station operator: {stats}");
    assert_eq!(stats["estop_latched"], true, "{stats}");
    assert!(stats["commands_refused"].as_u64().unwrap() > 0, "{stats}");
    // The station holds the agent's map, as of its last round.
    assert_eq!(stats["map_hash_equal"], true, "{stats}");

    // The map the team's tools read is the map the recording ends with.
    let map_yaml = dir.path().join("map.yaml");
    let trajectory = dir.path().join("trajectory.txt");
    agent::commands::export::run(&agent::commands::export::ExportOptions {
        recording: recording.clone(),
        settings: None,
        geotiff: None,
        victims: Vec::new(),
        ply: None,
        voxel: 0.02,
        map: Some(map_yaml.clone()),
        trajectory: Some(trajectory.clone()),
        foxglove: None,
    })
    .expect("the recording exports");
    let agreement = peers::map_agreement(&outputs["map"], &map_yaml);
    println!("the last /map against the recording's map: {agreement:?}");
    assert!(
        agreement.decided > 10_000 && agreement.same >= 0.97,
        "{agreement:?}"
    );
    assert!(outputs["maps"].as_f64().unwrap() >= PLAYED * 0.8);
    assert!(outputs["transforms"]["map>odom"]["count"].as_u64().unwrap() >= scans * 9 / 10);

    // The path SLAM ends with, each scan at its time in the log (found by its stamp: the
    // agent's clock is the stamps' less one offset, that of the first scan), against the
    // simulator's truth.
    let number = |v: &serde_json::Value| v.as_f64().unwrap();
    let times: Vec<f64> = seen["scan_log_times"]
        .as_array()
        .unwrap()
        .iter()
        .map(number)
        .collect();
    let stamps: Vec<f64> = seen["scan_stamps"]
        .as_array()
        .unwrap()
        .iter()
        .map(number)
        .collect();
    let poses = agent::eval::read_trajectory(&trajectory).unwrap().poses;
    assert_eq!(
        poses.len() as u64,
        poses_published(outputs),
        "a pose for every scan tracked"
    );
    let offset = stamps[0] - poses[0].0;
    let at_log_times = agent::eval::Trajectory {
        poses: poses
            .iter()
            .map(|(t, pose)| {
                let k = stamps.partition_point(|s| *s < t + offset - 0.005);
                assert!(
                    (stamps[k] - (t + offset)).abs() < 0.005,
                    "no scan sent at the trajectory's {t} s"
                );
                (times[k], *pose)
            })
            .collect(),
    };
    let truth = agent::eval::read_trajectory(&log_dir.join("truth.txt")).unwrap();
    let (error, matched) = agent::eval::absolute_error(&at_log_times, &truth).unwrap();
    println!(
        "ATE against the truth: {:.4} ± {:.4} m over {matched} scans",
        error.mean, error.std
    );
    assert!(matched as u64 >= scans * 9 / 10);
    // A live run: DDS and the threads time it, so FastSLAM's run differs from one to the next.
    // Measured here over nine runs: 0.036 ± 0.018 m in seven, 0.060 and 0.074 m in the two on
    // a fresh clone; a broken tracker or SLAM is off by decimetres.
    assert!(error.mean <= 0.10, "ATE {:.4} m", error.mean);
}
