//! A ROS 2 robot's IMU, RGB-D camera and arm as the agent reads them, against a DDS nobody here
//! wrote: Cyclone DDS (PyPI `cyclonedds`) publishes them as their drivers do (a RealSense's
//! names; colour and depth of one stamp; joint states; an IMU; the laser's mount on
//! `/tf_static`, elsewhere than the agent's description has it), breaks its colour images for
//! two seconds and puts a topic of the wrong type under `joint_states`; the agent's ROS 2 platform
//! (in this process) pairs the frames, asks for one, aims the arm, shows a keyframe's cloud, and
//! Cyclone reads the cloud and the arm's trajectory back. Discovery is by multicast, so the test
//! runs itself again inside a network namespace of its own (`unshare -n`, as root).

mod common;

use agent::geom::Pose3;
use agent::platform::ros2::{Ros2Config, Ros2Platform, Ros2Topics};
use agent::platform::{Platform, PlatformEvent, Shown, ShownKeyframe};
use agent::sense::{Imu, RgbdFrame, SensorEvent};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The DDS domain (alone in the namespace, any would do).
const DOMAIN: u16 = 14;

/// How long the Cyclone robot publishes (s).
const PLAYED: f64 = 10.0;

/// When the agent asks for a frame and aims the arm (s after it joined).
const ASK_AT: f64 = 2.5;
const AIM_AT: f64 = 3.0;

/// The Cyclone robot's camera, as its script has it.
const WIDTH: usize = 64;
const JOINTS: [f64; 4] = [0.1, 0.2, 0.3, 0.4];
const AIMED: [f64; 4] = [0.5, 0.4, 0.3, 0.2];

#[test]
fn a_ros_2_robots_imu_camera_and_arm_are_read_and_its_keyframes_go_out_as_clouds() {
    if common::peers::rerun_in_own_network(
        "a_ros_2_robots_imu_camera_and_arm_are_read_and_its_keyframes_go_out_as_clouds",
    ) {
        return;
    }
    let python = common::peers::python_with("cyclonedds", "11.0.1", &[]);
    let robot = Command::new(&python)
        .arg(common::peers::script("ros2_camera_robot.py"))
        .args([DOMAIN.to_string(), PLAYED.to_string()])
        .stdout(Stdio::piped())
        .spawn()
        .expect("the Cyclone robot starts");

    // The simulated body (its camera on an arm), its IMU named.
    let body = agent::platform::sim::describe(&agent::sense::sim::SimConfig::default());
    let topics = Ros2Topics {
        imu: Some("imu".into()),
        ..Ros2Topics::default()
    }
    .for_body(&body);
    let config = Ros2Config {
        namespace: "/".into(),
        domain_id: DOMAIN,
        topics,
    };
    let joined = Instant::now();
    let mut platform = Ros2Platform::open(&config, Some(body)).expect("the ROS 2 platform opens");
    // The platform's clock started within this long after ours.
    let opened = joined.elapsed().as_secs_f64();
    let mut imus: Vec<Imu> = Vec::new();
    let mut frames: Vec<RgbdFrame> = Vec::new();
    let mut notices = Vec::new();
    let (mut asked_at, mut asked_frame, mut shown, mut aimed) = (None, None, None, false);
    while joined.elapsed() < Duration::from_secs_f64(PLAYED - 1.0) {
        let at = joined.elapsed().as_secs_f64();
        match platform.next_event().expect("events") {
            Some(PlatformEvent::Sensor(SensorEvent::Imu(i))) => imus.push(i),
            Some(PlatformEvent::Sensor(SensorEvent::Rgbd(frame))) => {
                if asked_at.is_some_and(|t| frame.time >= t - opened) && asked_frame.is_none() {
                    asked_frame = Some((at, frames.len()));
                }
                frames.push(*frame);
            }
            Some(PlatformEvent::Notice { text, .. }) => notices.push(text),
            Some(_) => {}
            None => break,
        }
        if at >= ASK_AT && asked_at.is_none() {
            platform.request_rgbd().expect("a camera to ask");
            asked_at = Some(at);
        }
        if at >= AIM_AT && !aimed {
            platform.aim_arm(Some(AIMED)).expect("an arm to aim");
            aimed = true;
        }
        // The asked frame as a keyframe, its camera 1 m ahead, 2 m left and 0.5 m up in the map.
        if let (Some((_, index)), None) = (asked_frame, &shown) {
            let frame = frames[index].clone();
            let camera = Pose3::from_xyz_rpy(1.0, 2.0, 0.5, 0.0, 0.0, 0.0);
            platform.show(&Shown {
                time: frame.time,
                pose: None,
                map: None,
                landmarks: None,
                keyframe: Some(ShownKeyframe {
                    id: 1,
                    frame: Box::new(frame.clone()),
                    camera,
                }),
            });
            shown = Some((frame, camera));
        }
    }
    let bad = platform.bad_input();
    drop(platform);
    let output = robot.wait_with_output().expect("the Cyclone robot ends");
    let seen: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap_or_else(|e| {
        panic!(
            "the Cyclone robot printed {:?}: {e}",
            String::from_utf8_lossy(&output.stdout)
        )
    });
    println!(
        "{} IMU readings, {} frames, bad input {:?}, notices {notices:?}",
        imus.len(),
        frames.len(),
        bad.counts
    );

    // The IMU at its rate, its attitude and turn rate as published.
    assert!(imus.len() > 300, "{} IMU readings", imus.len());
    let last = imus.last().unwrap();
    assert!(
        (last.roll - 0.1).abs() < 1e-6 && (last.pitch + 0.05).abs() < 1e-6,
        "{last:?}"
    );
    assert!((last.yaw_rate - 0.2).abs() < 1e-9, "{last:?}");

    // Frames about a second apart unasked, each colour with its own depth, placed by the joints.
    assert!(frames.len() >= 3, "{} frames", frames.len());
    for f in &frames {
        assert!(f.sizes_agree());
        let k = f.intrinsics;
        assert_eq!(
            (k.width, k.height, k.fx, k.cx, k.cy),
            (64, 48, 50.0, 31.5, 23.5)
        );
        assert_eq!(f.rgb[1][..2], [4, 0]);
        assert_eq!(f.rgb[WIDTH][..2], [0, 5]);
        assert!(f.depth.iter().all(|d| (d - 2.0).abs() < 1e-6));
        assert_eq!(f.arm.joints, JOINTS);
    }
    let (answered, index) = asked_frame.expect("the asked frame came");
    let asked = asked_at.unwrap();
    assert!(
        answered - asked < 0.5,
        "the asked frame came {} s after the ask",
        answered - asked
    );
    for pair in frames.windows(2).take(index.saturating_sub(1)) {
        assert!(
            pair[1].time - pair[0].time > 0.9,
            "unasked frames too close"
        );
    }

    // Broken colour images and the wrong type under joint_states: counted by name, and told.
    let count = |topic: &str, what: &str| -> u64 {
        bad.counts
            .iter()
            .filter(|((t, w), _)| t == topic && w.contains(what))
            .map(|(_, n)| n)
            .sum()
    };
    assert!(
        count("camera/color/image_raw", "100 bytes") >= 1,
        "{:?}",
        bad.counts
    );
    assert_eq!(
        count("/joint_states", "std_msgs/msg/String"),
        1,
        "{:?}",
        bad.counts
    );
    assert!(
        notices.iter().any(|n| n.contains("camera/color/image_raw")),
        "{notices:?}"
    );

    // The robot's /tf_static puts the laser elsewhere than the description: told.
    assert!(
        notices
            .iter()
            .any(|n| n.contains("/tf_static puts the laser at x 0.300")),
        "{notices:?}"
    );

    // The keyframe's cloud as Cyclone reads it: x, y, z and packed colour, every fourth pixel,
    // placed in the map by the camera's pose.
    let (frame, camera) = shown.expect("a keyframe shown");
    let clouds = seen["clouds"].as_array().unwrap();
    assert!(!clouds.is_empty(), "no cloud read back: {seen}");
    let cloud = &clouds[0];
    assert_eq!(cloud["frame"], "map");
    assert_eq!(
        cloud["fields"],
        serde_json::json!([
            ["x", 0, 7, 1],
            ["y", 4, 7, 1],
            ["z", 8, 7, 1],
            ["rgb", 12, 7, 1]
        ])
    );
    assert_eq!(cloud["width"], 16 * 12);
    assert_eq!(cloud["point_step"], 16);
    assert_eq!(cloud["bytes"], 16 * 16 * 12);
    let first = &cloud["first"][0];
    let expected = camera.transform_point(glam::DVec3::new(
        -31.5 / 50.0 * 2.0,
        -23.5 / 50.0 * 2.0,
        2.0,
    ));
    for (axis, want) in [expected.x, expected.y, expected.z].into_iter().enumerate() {
        let got = first[axis].as_f64().unwrap();
        assert!((got - want).abs() < 1e-5, "axis {axis}: {got} for {want}");
    }
    let colour: Vec<u8> = (3..6).map(|i| first[i].as_u64().unwrap() as u8).collect();
    assert_eq!(colour, frame.rgb[0]);

    // The arm aimed by a joint trajectory, joints by name.
    let trajectories = seen["trajectories"].as_array().unwrap();
    assert!(
        trajectories
            .iter()
            .any(|t| t["positions"] == serde_json::json!([AIMED])
                && t["names"] == serde_json::json!(["joint1", "joint2", "joint3", "joint4"])),
        "{trajectories:?}"
    );
}
