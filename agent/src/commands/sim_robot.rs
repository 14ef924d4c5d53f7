//! `agent sim-robot --ros2`: the simulator as a ROS 2 robot, so that the agent, or anyone's
//! ROS 2 software, can be tried without one. At the pace of the wall clock it publishes the
//! laser on `scan` (`sensor_msgs/LaserScan`, frame `laser`) and wheel odometry on `odom`
//! (`nav_msgs/Odometry`, `odom` → `base_link`), both reliable as REP 2003 asks of a driver (a
//! best-effort subscriber gets them too), and drives the base by `cmd_vel`
//! (`geometry_msgs/Twist`, reliable). A `cmd_vel` older than the
//! command timeout stops the base, as a real base driver's watchdog does. When it stops it says
//! how the robot did, by the simulator's truth (what no ROS 2 software it serves ever sees):
//! the share of the world seen, collisions and the path, as `agent explore` scores a run.

use crate::eval::coverage::Coverage;
use crate::ros2_node::{RELIABLE, Ros2Node, convert};
use crate::sense::SensorEvent;
use crate::sense::Twist;
use crate::sense::ros2::msgs;
use crate::sense::sim::world::load_world;
use crate::sense::sim::{SimConfig, Simulator};
use anyhow::Result;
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
    // Its cameras are not published yet: rendering them would only hold the laser back.
    config.rgbd.enabled = false;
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
    let stop = super::interrupt::stop_on_interrupt()?;
    println!(
        "simulated robot in {} on ROS 2 domain {}, namespace {}: publishing scan and odom, driven by cmd_vel",
        options.world, options.domain_id, options.namespace
    );
    let started = Instant::now();
    let epoch = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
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
