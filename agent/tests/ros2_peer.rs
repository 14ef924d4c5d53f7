//! The agent's ROS 2 side against a DDS nobody here wrote, Cyclone DDS (PyPI `cyclonedds`,
//! beneath ROS 2's `rmw_cyclonedds_cpp`): it reads `agent sim-robot --ros2`'s scan and odometry
//! under the ROS 2 type names, drives it by `cmd_vel`, and sees its watchdog stop it when the
//! commands stop; and it plays a real laser log as a ROS 2 robot for `agent serve --ros2`.
//! Discovery is by multicast, so both run in a network namespace of their own (`unshare -n`,
//! as root, with only `lo`): no packet leaves the machine. `.ci/run` installs `cyclonedds` into
//! `.venv-peers`; the test does if it is missing, and fails, saying why, if it cannot.

use std::process::{Command, Stdio};

mod common;

/// Runs `command` (the peer, which starts the agent) in a network namespace of its own, with
/// multicast on its loopback so that discovery goes as on a robot's network; what the peer
/// printed, as JSON.
fn in_own_network(command: &str) -> serde_json::Value {
    let inside = format!(
        "ip link set lo up multicast on && ip route add 224.0.0.0/4 dev lo && exec {command}"
    );
    let output = Command::new("unshare")
        .args(["-n", "sh", "-c", &inside])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("unshare runs (util-linux)")
        .wait_with_output()
        .expect("the namespace's processes end");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        output.status.success(),
        "the ROS 2 peer test could not run in a network namespace of its own (it needs root \
         for `unshare -n`, and iproute2's `ip`): {stderr}"
    );
    serde_json::from_slice(&output.stdout).unwrap_or_else(|e| {
        panic!(
            "the Cyclone peer printed {:?} ({e}); stderr: {stderr}",
            String::from_utf8_lossy(&output.stdout)
        )
    })
}

#[test]
fn cyclone_dds_reads_the_simulated_robot_and_drives_it_by_cmd_vel() {
    let python = common::peers::python_with("cyclonedds", "11.0.1", &[]);
    let agent = env!("CARGO_BIN_EXE_agent");
    let seen = in_own_network(&format!(
        "{} {} 7 {agent} sim-robot --ros2 --world arena --domain-id 7 --duration 30",
        python.display(),
        common::peers::script("ros2_robot_drive.py")
    ));
    println!("{seen}");

    // The laser at its rate (40 Hz in the default configuration), beams and bearings whole.
    let rate = seen["scans"].as_f64().unwrap() / seen["scan_seconds"].as_f64().unwrap();
    assert!(
        (30.0..=45.0).contains(&rate),
        "{rate} scans a second: {seen}"
    );
    let beams = seen["beams"].as_f64().unwrap();
    let span = seen["angle_max"].as_f64().unwrap() - seen["angle_min"].as_f64().unwrap();
    let increment = seen["angle_increment"].as_f64().unwrap();
    assert!(beams > 100.0, "{seen}");
    assert!(
        ((span / increment) + 1.0 - beams).abs() < 0.01,
        "ranges do not match the angles: {seen}"
    );
    assert_eq!(seen["frame"], "laser");
    assert!(
        seen["finite_ranges"].as_f64().unwrap() > 0.5 * beams,
        "{seen}"
    );

    // Odometry in REP 105's frames; standing until told, then driven forward by cmd_vel.
    assert!(seen["odom"].as_u64().unwrap() > 100, "{seen}");
    assert_eq!(
        seen["odom_frames"],
        serde_json::json!(["odom", "base_link"])
    );
    let at = |key: &str| -> (f64, f64) {
        let p = &seen[key];
        (p[0].as_f64().unwrap(), p[1].as_f64().unwrap())
    };
    let (standing, driven) = (at("standing"), at("driven"));
    assert!(
        standing.0.hypot(standing.1) < 0.02,
        "moved before any cmd_vel: {seen}"
    );
    let moved = (driven.0 - standing.0).hypot(driven.1 - standing.1);
    assert!(
        (0.3..=0.8).contains(&moved),
        "0.2 m/s for 3 s drove {moved} m: {seen}"
    );
    assert!(seen["speed_while_driven"].as_f64().unwrap() > 0.1, "{seen}");
    // Turned by cmd_vel's angular z (0.5 rad/s for 2 s), counter-clockwise as REP 103 has it.
    let turned = seen["yaw_turned"].as_f64().unwrap();
    assert!((0.6..=1.2).contains(&turned), "turned {turned} rad: {seen}");
    assert!(
        seen["turn_rate_while_turned"].as_f64().unwrap() > 0.3,
        "{seen}"
    );
    // Stamped on the host's clock, as it arrives: a few milliseconds behind, never ahead.
    let lag = &seen["stamp_lag_s"];
    let (least, most) = (lag[0].as_f64().unwrap(), lag[1].as_f64().unwrap());
    assert!(
        least > -0.005 && most < 0.5,
        "stamps {least}..{most} s off the clock: {seen}"
    );

    // Silence on cmd_vel: the watchdog (0.5 s) has stopped the base a second later.
    let after = seen["speed_after_silence"].as_array().unwrap();
    assert!(!after.is_empty(), "{seen}");
    assert!(
        after.iter().all(|v| v.as_f64().unwrap().abs() < 0.02),
        "still moving after cmd_vel stopped: {seen}"
    );
}

/// Seconds of the Intel log the peer plays.
const PLAYED: f64 = 60.0;

#[test]
fn the_agent_maps_a_ros_2_robot_played_by_cyclone_dds_from_a_real_log() {
    let python = common::peers::python_with("cyclonedds", "11.0.1", &[]);
    let agent = env!("CARGO_BIN_EXE_agent");
    let log = common::shared_data("intel/intel.clf");
    let dir = tempfile::tempdir().unwrap();
    let identity = dir.path().join("identity");
    let status = Command::new(agent)
        .arg("keygen")
        .arg(&identity)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    let authorized = dir.path().join("authorized");
    std::fs::write(&authorized, "").unwrap();
    let recording = dir.path().join("ros2.mcap");
    // The agent runs past the log: discovery first, then the log at its own rate.
    let seen = in_own_network(&format!(
        "{} {} 8 {} {PLAYED} {agent} serve --ros2 --domain-id 8 --identity {} --authorized {} \
         --duration {} --record {}",
        python.display(),
        common::peers::script("ros2_log_robot.py"),
        log.display(),
        identity.display(),
        authorized.display(),
        PLAYED + 10.0,
        recording.display()
    ));
    let sent = &seen["sent"];
    let stdout = seen["stdout"].as_str().unwrap();
    let stderr = seen["stderr"].as_str().unwrap();
    println!(
        "sent {sent}, {} s; agent: {stdout}{stderr}",
        seen["seconds"]
    );
    assert_eq!(seen["agent_status"], 0, "{seen}");

    // Every scan the robot published tracked, the broken one counted by name and left out.
    let scans = sent["scans"].as_u64().unwrap();
    assert!(scans > 250, "{seen}");
    let tracked: u64 = stdout
        .split(" scans tracked")
        .next()
        .and_then(|s| s.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no scan count in {stdout}"));
    assert_eq!(tracked, scans, "{stdout}");
    assert!(
        stderr.contains("bad input on scan: ranges that do not match its angles, 1 times"),
        "{stderr}"
    );
    assert!(!stderr.contains("another clock"), "{stderr}");

    // Nobody drove it: what the agent said on cmd_vel was stop, and it said it.
    assert!(seen["cmd_vel"].as_u64().unwrap() > 0, "{seen}");
    assert_eq!(seen["cmd_vel_moving"], 0, "{seen}");

    // The recording replays identically.
    let replay = Command::new(agent)
        .arg("replay")
        .arg(&recording)
        .output()
        .unwrap();
    let replayed = String::from_utf8_lossy(&replay.stdout);
    assert!(
        replay.status.success() && replayed.contains("identical to the recording"),
        "{replayed}{}",
        String::from_utf8_lossy(&replay.stderr)
    );

    // SLAM's path, scan by scan, scored against the log's relations (each scan at its log time);
    // and its map as map_server files.
    let trajectory = dir.path().join("trajectory.txt");
    let map_yaml = dir.path().join("map.yaml");
    let export = Command::new(agent)
        .arg("export")
        .arg(&recording)
        .arg("--trajectory")
        .arg(&trajectory)
        .arg("--map")
        .arg(&map_yaml)
        .output()
        .unwrap();
    assert!(export.status.success(), "{export:?}");

    // What the team's ROS 2 tools saw, read back by Cyclone.
    let outputs = &seen["outputs"];
    let quiet = |v: &serde_json::Value| {
        let mut v = v.clone();
        for key in ["map", "late_map"] {
            if let Some(m) = v.get_mut(key).and_then(|m| m.as_object_mut()) {
                m.remove("cells");
            }
        }
        v
    };
    println!("outputs {}", quiet(outputs));
    // A pose for every scan tracked, stamped as the scan was (so matched to it by stamp).
    let poses = outputs["poses"].as_u64().unwrap();
    assert!(poses >= scans, "{poses} poses of {scans} scans");
    assert_eq!(outputs["poses_matched"].as_u64().unwrap(), poses);
    let p50 = outputs["latency_p50_s"].as_f64().unwrap();
    let p99 = outputs["latency_p99_s"].as_f64().unwrap();
    println!("scan written to its pose read back: p50 {p50:.4} s, p99 {p99:.4} s");
    assert!(p50 < 0.15 && p99 < 0.5, "p50 {p50} s, p99 {p99} s");
    // The robot has odometry: map→odom, in the odometry's own frame names, once per pose.
    let tf = &outputs["transforms"]["map>odom"];
    assert!(
        tf["count"].as_u64().unwrap() >= scans * 9 / 10,
        "{}",
        outputs["transforms"]
    );
    assert!(outputs["transforms"].get("map>base_link").is_none());
    // No landmarks: one array that clears the display.
    assert!(outputs["marker_arrays"].as_u64().unwrap() >= 1);
    assert_eq!(
        outputs["markers"].as_array().unwrap().len(),
        1,
        "{}",
        outputs["markers"]
    );
    assert_eq!(outputs["markers"][0]["action"], 3);
    // The map, once a second, in the map frame, trinary as map_server writes it; its cells are
    // those of the map the recording ends with (the last round is up to a second older).
    assert!(
        outputs["maps"].as_f64().unwrap() >= PLAYED / 2.0,
        "{}",
        outputs["maps"]
    );
    let map = &outputs["map"];
    assert_eq!(map["frame"], "map");
    assert_eq!(map["other"], 0, "cells other than 100, 0 and -1");
    assert!(
        map["occupied"].as_u64().unwrap() > 500,
        "{}",
        quiet(outputs)
    );
    let agreement = common::peers::map_agreement(map, &map_yaml);
    println!("the last /map against the recording's map: {agreement:?}");
    assert!(
        agreement.same >= 0.97,
        "the /map Cyclone read and the agent's map: {agreement:?}"
    );
    // An RViz started late is handed the map at once (transient local).
    let late = &seen["late_map"];
    assert!(
        late.is_object(),
        "a late reader got no map: {}",
        seen["late_map_wait_s"]
    );
    assert!(seen["late_map_wait_s"].as_f64().unwrap() < 2.0);
    assert!(common::peers::map_agreement(late, &map_yaml).same >= 0.97);
    let poses: Vec<String> = std::fs::read_to_string(&trajectory)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(String::from)
        .collect();
    let times = seen["scan_log_times"].as_array().unwrap();
    assert_eq!(poses.len(), times.len(), "a pose for every scan sent");
    let at_log_times: String = poses
        .iter()
        .zip(times)
        .map(|(line, t)| {
            let pose: Vec<&str> = line.split_whitespace().skip(1).collect();
            format!("{:.6} {}\n", t.as_f64().unwrap(), pose.join(" "))
        })
        .collect();
    let scored = dir.path().join("at_log_times.txt");
    std::fs::write(&scored, at_log_times).unwrap();
    // The relations among the scans sent: `agent eval` refuses a trajectory that leaves out
    // more than 1 % of those it is given.
    let sent: Vec<f64> = times.iter().map(|t| t.as_f64().unwrap()).collect();
    let among_sent = |t: &str| {
        let t: f64 = t.parse().unwrap();
        sent.iter().any(|s| (s - t).abs() <= 1e-3)
    };
    let relations: String = std::fs::read_to_string(common::shared_data("intel/intel.relations"))
        .unwrap()
        .lines()
        .filter(|l| {
            let mut stamps = l.split_whitespace();
            stamps.next().is_some_and(among_sent) && stamps.next().is_some_and(among_sent)
        })
        .map(|l| format!("{l}\n"))
        .collect();
    let relations_sent = dir.path().join("sent.relations");
    std::fs::write(&relations_sent, relations).unwrap();
    let eval = Command::new(agent)
        .arg("eval")
        .arg("--trajectory")
        .arg(&scored)
        .arg("--relations")
        .arg(&relations_sent)
        .output()
        .unwrap();
    let figures = String::from_utf8_lossy(&eval.stdout);
    println!("{figures}");
    assert!(
        eval.status.success(),
        "{figures}{}",
        String::from_utf8_lossy(&eval.stderr)
    );
    let figure = |label: &str| -> f64 {
        figures
            .lines()
            .find(|l| l.starts_with(label))
            .and_then(|l| l[label.len()..].split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no {label} in {figures}"))
    };
    let matched = figure("relations matched");
    assert!(matched >= 3.0, "{figures}");
    // Offline `agent slam` on the same scans: 0.045 m, 0.29°; the live loop is held to what
    // it reaches today with room for run-to-run noise (see the note of issue 22).
    assert!(figure("translation error") <= 0.25, "{figures}");
    assert!(figure("rotation error") <= 6.0, "{figures}");
}
