//! `agent serve`: the robot loop, served over QUIC, on a simulated body at the pace of the wall
//! clock (its laser over SCIP 2.0 with `--scip-laser`), on a real laser (`--laser`: a Hokuyo
//! with no base, which maps only), or on a ROS 2 robot over DDS (`--ros2`).

use crate::link::{Link, LinkConfig};
use crate::platform::Platform;
use crate::platform::devices::DevicePlatform;
use crate::platform::ros2::{Ros2Config, Ros2Platform};
use crate::platform::sim::{Pacing, SimPlatform};
use crate::record::{RecordSink, Recorder};
use crate::robot::{RobotDescription, Ros2Names};
use crate::robot_loop::{self, Ending, LoopSettings, RunOptions};
use crate::sense::hokuyo::driver::LaserAddress;
use crate::sense::hokuyo::emulator::{self, EmulatorConfig};
use crate::sense::hokuyo::model::Model;
use crate::sense::sim::world::load_world;
use crate::sense::sim::{SimConfig, Simulator};
use anyhow::{Context, Result};
use proto::identity::Identity;
use std::net::SocketAddr;
use std::ops::ControlFlow;
use std::path::PathBuf;

/// What `agent serve` was asked.
#[derive(Clone, Debug)]
pub struct ServeOptions {
    /// World: built-in name, TOML file or map_server YAML.
    pub world: String,
    /// Listening address.
    pub listen: SocketAddr,
    /// Identity folder.
    pub identity: PathBuf,
    /// Authorised-stations file.
    pub authorized: PathBuf,
    /// Simulated seconds to run (`None`: until interrupted).
    pub duration: Option<f64>,
    /// Simulator seed.
    pub seed: u64,
    /// Simulator configuration.
    pub config: Option<PathBuf>,
    /// Arbiter, safety, tracker and publishing settings.
    pub settings: Option<PathBuf>,
    /// Record everything into this MCAP file.
    pub record: Option<PathBuf>,
    /// A real laser instead of the simulator: the robot is that laser and nothing else.
    pub laser: Option<LaserAddress>,
    /// The body's description (`robot.toml`), for a real laser.
    pub robot: Option<PathBuf>,
    /// The simulated robot with its laser played as this Hokuyo over SCIP 2.0 and read back by
    /// the driver.
    pub scip_laser: Option<Model>,
    /// A ROS 2 robot over DDS instead of the simulator.
    pub ros2: Option<Ros2Config>,
    /// Its topics as the command line names them: over `robot.toml`'s `[ros2]`, which is over
    /// `ros2`'s.
    pub ros2_names: Ros2Names,
}

/// Runs the robot and its server.
pub fn serve(options: &ServeOptions) -> Result<()> {
    let settings = match &options.settings {
        Some(path) => LoopSettings::load(path)?,
        None => LoopSettings::default(),
    };
    if let Some(ros2) = &options.ros2 {
        let description = options
            .robot
            .as_deref()
            .map(RobotDescription::load)
            .transpose()?;
        let mut ros2 = ros2.clone();
        let body = description
            .clone()
            .unwrap_or_else(crate::platform::ros2::default_description);
        ros2.topics = ros2.topics.for_body(&body);
        if let Some(names) = description.as_ref().and_then(|d| d.ros2.as_ref()) {
            ros2.topics = ros2.topics.named(names);
        }
        ros2.topics = ros2.topics.named(&options.ros2_names);
        let ros2 = &ros2;
        let mut platform = Ros2Platform::open(ros2, description)?;
        let what = format!(
            "{} on ROS 2 domain {}, namespace {} (scans on {}, commands on {})",
            platform.description().name,
            ros2.domain_id,
            ros2.namespace,
            ros2.topics.scan,
            ros2.topics.cmd_vel
        );
        let served = serve_on(&mut platform, &what, options, &settings);
        let dropped = platform.dropped_scans();
        if dropped > 0 {
            eprintln!("{dropped} scans dropped while the loop was behind");
        }
        let bad = platform.bad_input();
        for ((topic, what), count) in &bad.counts {
            eprintln!("bad input on {topic}: {what}, {count} times");
        }
        return served;
    }
    anyhow::ensure!(
        options.robot.is_none() || options.laser.is_some(),
        "--robot describes a real body: give it with --laser or --ros2"
    );
    if let Some(address) = &options.laser {
        let mut platform = DevicePlatform::open(address, options.robot.as_deref())?;
        let what = format!("{} on {address}", platform.description().name);
        return serve_on(&mut platform, &what, options, &settings);
    }
    let mut config = match &options.config {
        Some(path) => SimConfig::load(path)?,
        None => SimConfig::default(),
    };
    // The depth and thermal cameras look for low obstacles and victims twice a second, as in
    // `agent explore`; "scan here" takes its own frame between.
    config.rgbd.enabled = true;
    config.rgbd.period = 0.5;
    config.thermal.enabled = true;
    config.thermal.period = 0.5;
    if let Some(model) = options.scip_laser {
        emulator::configure_mounted_laser(&mut config, model);
    }
    let world = load_world(&options.world, &config.robot)?;
    let sim = Simulator::new(world, config, options.seed);
    match options.scip_laser {
        Some(model) => {
            let (mut platform, _) = DevicePlatform::on_simulated_robot(
                sim,
                EmulatorConfig {
                    model,
                    ..EmulatorConfig::default()
                },
            )?;
            let what = format!("{} in {}", platform.description().name, options.world);
            serve_on(&mut platform, &what, options, &settings)
        }
        None => {
            let mut platform = SimPlatform::new(sim, Pacing::WallClock);
            serve_on(&mut platform, &options.world, options, &settings)
        }
    }
}

/// Serves the robot loop on `platform` (described as `what`) until the duration, an
/// interrupt, or the platform's end.
fn serve_on<P: Platform>(
    platform: &mut P,
    what: &str,
    options: &ServeOptions,
    settings: &LoopSettings,
) -> Result<()> {
    let identity = Identity::load(&options.identity).with_context(|| {
        format!(
            "no identity in {}: make one with `agent keygen {}`",
            options.identity.display(),
            options.identity.display()
        )
    })?;
    let fingerprint = identity.fingerprint();
    let link = Link::start(LinkConfig {
        listen: options.listen,
        identity,
        authorized: options.authorized.clone(),
        robot_name: platform.description().name.clone(),
        idle_timeout: crate::link::IDLE_TIMEOUT,
    })?;
    println!(
        "serving {what} on {} (agent certificate {fingerprint})",
        link.local_addr()
    );
    if !platform.description().has_base {
        println!("no base: mapping only (teleop and autonomy are refused)");
    }
    // Before the recording is made, so that no Ctrl-C leaves it unfinished.
    let stop = super::interrupt::stop_on_interrupt()?;
    let recorder = options
        .record
        .as_deref()
        .map(Recorder::create)
        .transpose()?;
    let (robot, ending) = robot_loop::run_live(
        platform,
        &link,
        recorder.as_ref().map(|r| r as &dyn RecordSink),
        settings,
        &RunOptions {
            duration: options.duration,
            stop: Some(&*stop),
            ..RunOptions::default()
        },
        |_, _, _, _| ControlFlow::Continue(()),
    );
    let report = robot.report();
    if let Ending::PlatformFailed(why) = &ending {
        eprintln!("the robot stopped: {why}");
    }
    if let Some(recorder) = recorder {
        recorder.finish()?;
    }
    // Only a simulator knows how far the robot truly drove.
    let driven = match platform.truth() {
        Some(_) => format!("drove {:.1} m, ", report.distance),
        None => String::new(),
    };
    println!(
        "ran {:.1} s: {driven}{} scans tracked (a pose sent for each), {} commands, {} map tiles sent",
        report.seconds, report.scans, report.commands, report.tiles_sent
    );
    Ok(())
}
