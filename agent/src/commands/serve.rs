//! `agent serve`: the robot loop, served over QUIC, on a simulated body at the pace of the wall
//! clock (its laser over SCIP 2.0 with `--scip-laser`), on a real laser (`--laser`: a Hokuyo
//! with no base, which maps only), or on a ROS 2 robot over DDS (`--ros2`).

use crate::explore::explorer::Strategy;
use crate::link::{Link, LinkConfig};
use crate::platform::Platform;
use crate::platform::devices::DevicePlatform;
use crate::platform::ros2::{Ros2Config, Ros2Platform};
use crate::platform::sim::{Pacing, SimPlatform};
use crate::record::{RecordSink, Recorder};
use crate::robot::{RobotDescription, Ros2Names};
use crate::robot_loop::{self, Ending, LoopSettings, RobotLoop, RunOptions};
use crate::sense::hokuyo::driver::LaserAddress;
use crate::sense::hokuyo::emulator::{self, EmulatorConfig};
use crate::sense::hokuyo::model::Model;
use crate::sense::sim::world::load_world;
use crate::sense::sim::{SimConfig, Simulator};
use anyhow::{Context, Result};
use proto::identity::Identity;
use proto::messages::Mode;
use std::net::SocketAddr;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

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
    /// The simulator as fast as the machine goes rather than at the wall clock's pace: hours of
    /// a mission in minutes, stations attached (they see the robot's time).
    pub lockstep: bool,
    /// Let the robot loose on its own from the start, exploring by this strategy.
    pub autonomy: Option<Strategy>,
    /// Print what the process takes (memory, CPU by stage, the recording's size) every this
    /// many robot seconds.
    pub figures_every: Option<f64>,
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
            let pacing = if options.lockstep {
                Pacing::Lockstep
            } else {
                Pacing::WallClock
            };
            let mut platform = SimPlatform::new(sim, pacing);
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
    let mut figures = options.figures_every.map(Figures::new);
    let (robot, ending) = robot_loop::run_live(
        platform,
        &link,
        recorder.as_ref().map(|r| r as &dyn RecordSink),
        settings,
        &RunOptions {
            duration: options.duration,
            stop: Some(&*stop),
            mode: options.autonomy.map(autonomy_mode),
            ..RunOptions::default()
        },
        |step, _, robot, _| {
            if let Some(figures) = figures.as_mut() {
                figures.at(step.time, robot, options.record.as_deref());
            }
            ControlFlow::Continue(())
        },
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

/// The mode that explores by `strategy`.
fn autonomy_mode(strategy: Strategy) -> Mode {
    Mode::Autonomy(match strategy {
        Strategy::Left => proto::messages::Strategy::WallFollowLeft,
        Strategy::Right => proto::messages::Strategy::WallFollowRight,
        Strategy::Frontier => proto::messages::Strategy::Frontier,
        Strategy::Search => proto::messages::Strategy::Search,
    })
}

/// A line of figures every so many robot seconds: what a long mission takes of the machine.
struct Figures {
    every: f64,
    next: f64,
    started: Instant,
    first: Option<f64>,
}

impl Figures {
    fn new(every: f64) -> Self {
        Self {
            every: every.max(1.0),
            next: 0.0,
            started: Instant::now(),
            first: None,
        }
    }

    fn at(&mut self, time: f64, robot: &RobotLoop, recording: Option<&Path>) {
        let first = *self.first.get_or_insert(time);
        let robot_seconds = time - first;
        if robot_seconds < self.next {
            return;
        }
        self.next += self.every;
        let mb = |b: Option<u64>| b.map_or("–".to_string(), |b| format!("{:.1}", b as f64 / 1e6));
        let cpu = &robot.report().cpu;
        let heap = crate::process::heap();
        let wall = self.started.elapsed().as_secs_f64();
        println!(
            "figures at {robot_seconds:.0} s (wall {wall:.0} s, {:.1}× real time): RSS {} MB (heap {} MB in use of {} MB held), \
             recording {} MB; CPU {} s (tracking {:.1}, SLAM {:.1}, explorer {:.1}, \
             reconstruction {:.1}); {} scans, {} keyframes ({:.1} MB of packed images held), \
             {} tiles sent",
            robot_seconds / wall.max(1e-9),
            mb(crate::process::resident_memory()),
            mb(heap.map(|h| h.in_use)),
            mb(heap.map(|h| h.held)),
            mb(recording
                .and_then(|p| std::fs::metadata(p).ok())
                .map(|m| m.len())),
            crate::process::cpu_seconds().map_or("–".to_string(), |s| format!("{s:.0}")),
            cpu.tracking,
            cpu.slam,
            cpu.explorer,
            cpu.reconstruction,
            robot.report().scans,
            robot.report().keyframes,
            robot.keyframe_image_bytes() as f64 / 1e6,
            robot.report().tiles_sent,
        );
    }
}
