//! `agent sim-robot --ros2`: the simulator as a ROS 2 robot, so that the agent, or anyone's
//! ROS 2 software, can be tried without one. At the pace of the wall clock it publishes the
//! laser on `scan` (`sensor_msgs/LaserScan`, frame `laser`), wheel odometry on `odom`
//! (`nav_msgs/Odometry`, `odom` → `base_link`), the IMU on `imu` (`sensor_msgs/Imu`, no
//! orientation), the laser's mount on `/tf_static`, and with `--camera-every` the arm's RGB-D
//! camera as a RealSense driver names it (`camera/color/image_raw` rgb8,
//! `camera/aligned_depth_to_color/image_raw` 16UC1, `camera/color/camera_info`) with the arm's
//! `joint_states`, all reliable as REP 2003 asks of a driver (a best-effort subscriber gets them
//! too); it drives the base by `cmd_vel` (`geometry_msgs/Twist`, reliable) and aims the arm by
//! `arm_controller/joint_trajectory` (`trajectory_msgs/JointTrajectory`). A `cmd_vel` older than the
//! command timeout stops the base, as a real base driver's watchdog does. When it stops it says
//! how the robot did, by the simulator's truth (what no ROS 2 software it serves ever sees):
//! the share of the world seen, collisions and the path, as `agent explore` scores a run.

use crate::eval::coverage::Coverage;
use crate::platform::ros2::CameraTopics;
use crate::ros2_node::{MAP, RELIABLE, Ros2Node, convert, msgs as out};
use crate::sense::ros2::msgs;
use crate::sense::sim::world::load_world;
use crate::sense::sim::{SimConfig, Simulator};
use crate::sense::{Imu, RgbdFrame, SensorEvent, Twist};
use anyhow::Result;
use ros2_client::{Publisher, Subscription};
use std::path::PathBuf;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// What `agent sim-robot` was asked.
#[derive(Clone, Debug)]
pub struct SimRobotOptions {
    /// World: built-in name, TOML file or map_server YAML.
    pub world: String,
    /// Simulator seed.
    pub seed: u64,
    /// Simulator configuration.
    pub config: Option<PathBuf>,
    /// Seconds to run (`None`: until interrupted).
    pub duration: Option<f64>,
    /// The node's namespace (`/`, `/robot1`).
    pub namespace: String,
    /// DDS domain.
    pub domain_id: u16,
    /// A `cmd_vel` older than this (s) stops the base.
    pub command_timeout: f64,
    /// Publish the RGB-D camera, a frame this often (s); None: no camera.
    pub camera_every: Option<f64>,
}

/// What the simulated robot's camera and arm publish and obey.
struct CameraOut {
    colour: Publisher<out::Image>,
    depth: Publisher<out::Image>,
    info: Publisher<out::CameraInfo>,
    joints: Publisher<out::JointState>,
    arm: Subscription<out::JointTrajectory>,
}

impl CameraOut {
    fn open(node: &mut Ros2Node) -> Result<Self> {
        let names = CameraTopics::default();
        Ok(Self {
            colour: node.publisher(&names.color, "sensor_msgs", "Image", &RELIABLE)?,
            depth: node.publisher(&names.depth, "sensor_msgs", "Image", &RELIABLE)?,
            info: node.publisher(&names.info, "sensor_msgs", "CameraInfo", &RELIABLE)?,
            joints: node.publisher("joint_states", "sensor_msgs", "JointState", &RELIABLE)?,
            arm: node.subscription(
                "arm_controller/joint_trajectory",
                "trajectory_msgs",
                "JointTrajectory",
                &RELIABLE,
            )?,
        })
    }

    /// Publishes `frame` as a RealSense driver would: colour, depth registered to it, the
    /// camera info and the arm's joints, all of one stamp.
    fn publish(&self, frame: &RgbdFrame, at: msgs::Time) -> Result<(), String> {
        let k = &frame.intrinsics;
        let header = msgs::Header {
            stamp: at,
            frame_id: "camera_color_optical_frame".into(),
        };
        let image = |encoding: &str, bytes: u32, data: Vec<u8>| out::Image {
            header: header.clone(),
            height: k.height,
            width: k.width,
            encoding: encoding.into(),
            is_bigendian: 0,
            step: k.width * bytes,
            data,
        };
        let rgb = frame.rgb.iter().flatten().copied().collect();
        let depth = frame
            .depth
            .iter()
            .flat_map(|z| {
                let mm = if z.is_finite() && *z > 0.0 {
                    (z * 1000.0).round().min(f32::from(u16::MAX)) as u16
                } else {
                    0
                };
                mm.to_le_bytes()
            })
            .collect();
        let info = out::CameraInfo {
            header: header.clone(),
            height: k.height,
            width: k.width,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            ..out::CameraInfo::default()
        };
        let joints = out::JointState {
            header: msgs::Header {
                stamp: at,
                frame_id: String::new(),
            },
            name: (1..=4).map(|k| format!("joint{k}")).collect(),
            position: frame.arm.joints.to_vec(),
            ..out::JointState::default()
        };
        self.joints.publish(joints).map_err(|e| e.to_string())?;
        self.info.publish(info).map_err(|e| e.to_string())?;
        self.depth
            .publish(image("16UC1", 2, depth))
            .map_err(|e| e.to_string())?;
        self.colour
            .publish(image("rgb8", 3, rgb))
            .map_err(|e| e.to_string())
    }
}

/// An IMU reading as `sensor_msgs/Imu` without an orientation (REP 145), as a bare MEMS IMU's
/// driver gives it: the gravity its attitude makes it feel, and its turn rate.
fn imu_message(imu: &Imu, at: msgs::Time) -> out::Imu {
    let g = 9.806_65;
    let (sr, cr) = imu.roll.sin_cos();
    let (sp, cp) = imu.pitch.sin_cos();
    let mut orientation_covariance = [0.0; 9];
    orientation_covariance[0] = -1.0;
    out::Imu {
        header: msgs::Header {
            stamp: at,
            frame_id: "base_link".into(),
        },
        orientation: [0.0, 0.0, 0.0, 1.0],
        orientation_covariance,
        angular_velocity: [0.0, 0.0, imu.yaw_rate],
        linear_acceleration: [-g * sp, g * cp * sr, g * cp * cr],
        ..out::Imu::default()
    }
}

/// Runs the simulated robot on the ROS 2 graph.
pub fn sim_robot(options: &SimRobotOptions) -> Result<()> {
    anyhow::ensure!(
        options.command_timeout.is_finite() && options.command_timeout > 0.0,
        "--command-timeout must be a positive number of seconds, not {}",
        options.command_timeout
    );
    let mut config = match &options.config {
        Some(path) => SimConfig::load(path)?,
        None => SimConfig::default(),
    };
    // The camera only where asked for: rendering it holds the laser back on a small machine.
    // Thermal images are not published.
    match options.camera_every {
        Some(every) => {
            anyhow::ensure!(
                every.is_finite() && every > 0.0,
                "--camera-every must be a positive number of seconds, not {every}"
            );
            config.rgbd.enabled = true;
            config.rgbd.period = every;
        }
        None => config.rgbd.enabled = false,
    }
    config.thermal.enabled = false;
    let world = load_world(&options.world, &config.robot)?;
    let scan_time = 1.0 / config.laser.spec().rate_hz.max(1.0);
    let mount = crate::platform::sim::describe(&config).laser_mount();
    let mut sim = Simulator::new(world, config, options.seed);
    let run = crate::commands::explore::RunConfig::default();
    let mut coverage = Coverage::new(sim.reachable().clone(), run.seen_range);
    let mut collisions = crate::eval::Collisions::default();
    let (mut path, mut last_truth, mut scans_seen, mut next_sample) = (0.0, None, 0u64, 0.0);
    // Standing until told to move: not on the world's route.
    sim.set_command(Twist::ZERO);
    let mut node = Ros2Node::open("sim_robot", &options.namespace, options.domain_id)?;
    let scans = node.publisher::<msgs::LaserScan>("scan", "sensor_msgs", "LaserScan", &RELIABLE)?;
    let odometry = node.publisher::<msgs::Odometry>("odom", "nav_msgs", "Odometry", &RELIABLE)?;
    let commands =
        node.subscription::<msgs::Twist>("cmd_vel", "geometry_msgs", "Twist", &RELIABLE)?;
    let imu = node.publisher::<out::Imu>("imu", "sensor_msgs", "Imu", &RELIABLE)?;
    let camera = options
        .camera_every
        .map(|_| CameraOut::open(&mut node))
        .transpose()?;
    // Where the laser sits, for the graph's tools (transient local: a late reader gets it).
    let statics = node.publisher::<msgs::TfMessage>("/tf_static", "tf2_msgs", "TFMessage", &MAP)?;
    let stop = super::interrupt::stop_on_interrupt()?;
    println!(
        "simulated robot in {} on ROS 2 domain {}, namespace {}: publishing scan, odom, imu{}, \
         driven by cmd_vel",
        options.world,
        options.domain_id,
        options.namespace,
        if camera.is_some() {
            ", the arm's camera and joint_states, aimed by arm_controller/joint_trajectory"
        } else {
            ""
        }
    );
    let started = Instant::now();
    let epoch = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    statics
        .publish(msgs::TfMessage {
            transforms: vec![convert::transform(
                "base_link",
                "laser",
                mount,
                convert::stamp(epoch),
            )],
        })
        .map_err(|e| anyhow::anyhow!("publishing /tf_static: {e}"))?;
    let mut last_command: Option<Instant> = None;
    let (mut published, mut taken) = (0u64, 0u64);
    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
        // The base's watchdog: the latest command, until it is too old.
        while let Ok(Some((message, _))) = commands.take() {
            taken += 1;
            match convert::twist(&message) {
                Some(twist) => {
                    sim.set_command(twist);
                    last_command = Some(Instant::now());
                }
                None => eprintln!("cmd_vel: a command that is not finite, ignored: {message:?}"),
            }
        }
        // The arm goes where the latest trajectory's last point says.
        if let Some(camera) = &camera {
            while let Ok(Some((trajectory, _))) = camera.arm.take() {
                taken += 1;
                match trajectory.points.last().map(|p| p.positions.as_slice()) {
                    Some(&[a, b, c, d, ..]) if [a, b, c, d].iter().all(|v| v.is_finite()) => {
                        sim.aim_arm(Some([a, b, c, d]));
                    }
                    _ => eprintln!("arm: a trajectory without four finite joints, ignored"),
                }
            }
        }
        if last_command.is_some_and(|t| t.elapsed().as_secs_f64() > options.command_timeout) {
            sim.set_command(Twist::ZERO);
            last_command = None;
        }
        let event = sim.next_event();
        let time = event.sensor.time();
        if options.duration.is_some_and(|d| time >= d) {
            break;
        }
        let due = started + Duration::from_secs_f64(time.max(0.0));
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        // The truth, for the report only.
        let truth = event.truth.robot.to_pose2();
        if let Some(before) = last_truth.replace(truth) {
            path += truth.position().distance(before.position());
        }
        collisions.update(sim.robot().collisions(), time);
        if let SensorEvent::Laser(scan) = &event.sensor {
            scans_seen += 1;
            // Every fourth scan, as `agent explore` scores coverage.
            if scans_seen.is_multiple_of(4) {
                coverage.see(scan, truth.compose(&mount), 2);
            }
        }
        if time >= next_sample {
            coverage.sample(time);
            next_sample += 5.0;
        }
        let at = convert::stamp(epoch + time);
        let sent = match &event.sensor {
            SensorEvent::Laser(scan) => scans
                .publish(convert::laser_scan(scan, "laser", at, scan_time))
                .map_err(|e| e.to_string()),
            SensorEvent::Odometry(reading) => odometry
                .publish(convert::odometry(reading, at))
                .map_err(|e| e.to_string()),
            SensorEvent::Imu(reading) => imu
                .publish(imu_message(reading, at))
                .map_err(|e| e.to_string()),
            SensorEvent::Rgbd(frame) => match &camera {
                Some(camera) => camera.publish(frame, at),
                None => continue,
            },
            _ => continue,
        };
        match sent {
            Ok(()) => published += 1,
            Err(e) => eprintln!("ROS 2: publishing {}: {e}", event.sensor.source()),
        }
    }
    println!("published {published} messages, took {taken} commands");
    let seconds = |t: Option<f64>| t.map_or("not reached".into(), |t| format!("{t:.0} s"));
    println!(
        "by the simulator's truth: coverage {:.1} % of {:.0} m² (T90 {}, T99 {}), path {path:.1} m, \
         {} collisions",
        100.0 * coverage.fraction(),
        coverage.reachable_area(),
        seconds(coverage.time_to(0.9)),
        seconds(coverage.time_to(0.99)),
        collisions.count
    );
    Ok(())
}
