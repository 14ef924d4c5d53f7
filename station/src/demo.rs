//! `station --demo`: a simulated robot in a built-in world, run in this process on its own
//! threads as `agent serve` runs it (the one robot loop, on the simulator at the wall clock's
//! pace), with throwaway identities, reached over loopback QUIC like
//! any robot.

use crate::link::{ConnectConfig, StationLink};
use agent::link::{Link, LinkConfig};
use agent::platform::sim::{Pacing, SimPlatform};
use agent::record::{RecordSink, Recorder};
use agent::robot_loop::{self, ControlStep, LoopSettings, RunOptions};
use agent::sense::sim::world::load_world;
use agent::sense::sim::{SimConfig, Simulator};
use anyhow::{Context, Result};
use proto::identity::Identity;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

/// The demo's robot: stopped and joined when dropped.
pub struct DemoRobot {
    stop: Arc<AtomicBool>,
    latest: Arc<Mutex<Option<ControlStep>>>,
    thread: Option<JoinHandle<()>>,
    _dir: tempfile::TempDir,
}

impl DemoRobot {
    /// The robot's latest control step as the simulator ran it: its true pose, what reached
    /// the motors and why that was held back, if it was.
    pub fn latest_step(&self) -> Option<ControlStep> {
        *self.latest.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl Drop for DemoRobot {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// What the demo runs.
#[derive(Clone, Debug)]
pub struct DemoOptions {
    /// World: a built-in name, a TOML world or a map_server YAML.
    pub world: String,
    /// Simulator seed.
    pub seed: u64,
    /// Record the run into this MCAP file.
    pub record: Option<PathBuf>,
    /// Run the depth and thermal cameras (off: a lighter robot, for tests of driving).
    pub cameras: bool,
}

/// Starts the robot and connects to it as `station_name`; gives the robot, the link and how to
/// make the link again.
pub fn start(
    options: &DemoOptions,
    station_name: &str,
) -> Result<(DemoRobot, StationLink, ConnectConfig)> {
    let dir = tempfile::tempdir().context("cannot make a folder for the demo's identities")?;
    let station = Identity::generate(station_name)?;
    let agent_identity = Identity::generate("demo robot")?;
    let agent_fingerprint = agent_identity.fingerprint();
    let authorized = dir.path().join("authorized");
    std::fs::write(&authorized, format!("{}\n", station.fingerprint()))?;
    let link = Arc::new(Link::start(LinkConfig {
        listen: "127.0.0.1:0".parse()?,
        identity: agent_identity,
        authorized,
        robot_name: format!("demo robot ({})", options.world),
        idle_timeout: agent::link::IDLE_TIMEOUT,
    })?);
    let mut config = SimConfig::default();
    // As `agent serve`: the depth and thermal cameras look twice a second.
    config.rgbd.enabled = options.cameras;
    config.rgbd.period = 0.5;
    config.thermal.enabled = options.cameras;
    config.thermal.period = 0.5;
    let world = load_world(&options.world, &config.robot)?;
    let sim = Simulator::new(world, config, options.seed);
    let recorder = match &options.record {
        Some(path) => Some(Recorder::create(path)?),
        None => None,
    };
    let stop = Arc::new(AtomicBool::new(false));
    let latest = Arc::new(Mutex::new(None));
    let thread = {
        let (link, stop, latest) = (link.clone(), stop.clone(), latest.clone());
        std::thread::Builder::new()
            .name("demo robot".into())
            .spawn(move || {
                let mut platform = SimPlatform::new(sim, Pacing::WallClock);
                let options = RunOptions {
                    stop: Some(&*stop),
                    ..RunOptions::default()
                };
                robot_loop::run_live(
                    &mut platform,
                    link.as_ref(),
                    recorder.as_ref().map(|r| r as &dyn RecordSink),
                    &LoopSettings::default(),
                    &options,
                    |step, _, _, _| {
                        *latest.lock().unwrap_or_else(|e| e.into_inner()) = Some(*step);
                        std::ops::ControlFlow::Continue(())
                    },
                );
                if let Some(recorder) = recorder
                    && let Err(e) = recorder.finish()
                {
                    eprintln!("the demo's recording: {e}");
                }
            })?
    };
    let robot = DemoRobot {
        stop,
        latest,
        thread: Some(thread),
        _dir: dir,
    };
    let config = ConnectConfig {
        agent: link.local_addr(),
        identity: station,
        name: station_name.to_string(),
        agent_pin: Some(agent_fingerprint),
        idle_timeout: agent::link::IDLE_TIMEOUT,
        connect_timeout: crate::link::HANDSHAKE_TIMEOUT,
        holdings: proto::messages::Holdings::default(),
        protocol_version: proto::PROTOCOL_VERSION,
    };
    let station_link = StationLink::connect(config.clone())?;
    Ok((robot, station_link, config))
}
