//! `agent sim-robot --ros2` against a DDS nobody here wrote: Cyclone DDS (PyPI `cyclonedds`,
//! beneath ROS 2's `rmw_cyclonedds_cpp`) reads its scan and odometry under the ROS 2 type
//! names, drives it by `cmd_vel`, and sees its watchdog stop it when the commands stop.
//! Discovery is by multicast, so both run in a network namespace of their own (`unshare -n`,
//! as root, with only `lo`): no packet leaves the machine. `.ci/run` installs `cyclonedds` into
//! `.venv-peers`; the test does if it is missing, and fails, saying why, if it cannot.

use std::path::Path;
use std::process::{Command, Stdio};

mod common;

#[test]
fn cyclone_dds_reads_the_simulated_robot_and_drives_it_by_cmd_vel() {
    let python = common::peers::python_with("cyclonedds", "11.0.1", &[]);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/ros2_robot_drive.py");
    let agent = env!("CARGO_BIN_EXE_agent");
    let inside = format!(
        // Multicast on loopback, so that discovery goes as it does on a robot's network.
        "ip link set lo up multicast on && ip route add 224.0.0.0/4 dev lo && \
         exec {} {} 7 {agent} sim-robot --ros2 --world arena --domain-id 7 --duration 30",
        python.display(),
        script.display()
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
    let seen: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap_or_else(|e| {
        panic!(
            "the Cyclone peer printed {:?} ({e}); stderr: {stderr}",
            String::from_utf8_lossy(&output.stdout)
        )
    });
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
