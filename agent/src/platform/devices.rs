//! A body made of real devices: each device's driver runs on its own thread and pushes its
//! readings into a [`Merger`], which hands them to the loop in time order, notices one that
//! goes quiet, and passes on what a driver has to say to the operators (connected, lost, back
//! again) as [`PlatformEvent::Notice`]. Today's devices: a Hokuyo laser over SCIP 2.0, with no
//! base (a laser carried by hand or pushed on a trolley: the loop maps only) or as the laser of
//! the simulated robot, whose other parts the simulator plays ([`SimulatedParts`]).

use super::merge::{LASER_STALE_AFTER, Merger, Notice, SourceSender};
use super::simulated::{PartsCommand, SimulatedParts};
use super::{CommandError, Platform, PlatformError, PlatformEvent};
use crate::geom::Pose2;
use crate::robot::RobotDescription;
use crate::sense::hokuyo::driver::{Driver, DriverConfig, LaserAddress, LaserEvent, Link};
use crate::sense::hokuyo::emulator::{self, Emulator, EmulatorConfig};
use crate::sense::hokuyo::model::SensorParameters;
use crate::sense::sim::Simulator;
use crate::sense::{SensorEvent, Twist};
use proto::messages::Severity;
use std::path::Path;
use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The longest the merger holds a reading for the other devices, and so the longest the
/// devices' delays from stamp to arrival may differ and their readings still come in order: a
/// URG-04LX sends its scan 67 ms after the sweep began, an IMU at once.
const MAX_WAIT: Duration = Duration::from_millis(100);

/// How long to wait for the laser's first answer before giving up.
const FIRST_ANSWER: Duration = Duration::from_secs(5);

/// Damaged replies are told the operators at most this often (a noisy line damages many).
const DAMAGE_TOLD_EVERY: Duration = Duration::from_secs(1);

/// The laser's figures as the driver last saw them, for the operators and for scoring.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LaserStatus {
    /// Times it connected (1 when it never dropped).
    pub connections: u64,
    /// Times a working link was lost.
    pub losses: u64,
    /// Damaged replies skipped.
    pub damaged: u64,
    /// The sensor's clock as last estimated: host s at counter zero, and drift (host s per
    /// counter s, less one).
    pub clock: Option<(f64, f64)>,
}

/// What the laser's driver thread keeps between its events.
#[derive(Default)]
struct LaserState {
    status: LaserStatus,
    /// When a damaged reply was last told the operators.
    damage_told: Option<Instant>,
}

/// Real devices behind the seam.
pub struct DevicePlatform {
    description: RobotDescription,
    merger: Merger,
    origin: Instant,
    laser: Arc<Mutex<LaserState>>,
    /// The drivers: stopped when the platform is dropped.
    drivers: Vec<Driver>,
    /// The simulated robot's other parts, where the laser is on one. Last: dropped after the
    /// merger, so that its thread finds no one to send to rather than a full queue.
    parts: Option<SimulatedParts>,
}

impl DevicePlatform {
    /// A Hokuyo at `address` and nothing else, the body described by the `robot.toml` at
    /// `robot` if given, else a laser carried by hand. See [`DevicePlatform::laser_only`].
    pub fn open(address: &LaserAddress, robot: Option<&Path>) -> anyhow::Result<Self> {
        let description = robot.map(RobotDescription::load).transpose()?;
        Ok(Self::laser_only(address, description)?)
    }

    /// A Hokuyo at `address` and nothing else. The sensor is asked who it is first (waiting a
    /// few seconds for it to answer), so that the body's timeouts follow its scan rate; the
    /// body is `description` if given, else a laser carried by hand. A description with a
    /// base or an arm is refused: there is no driver for either here.
    pub fn laser_only(
        address: &LaserAddress,
        description: Option<RobotDescription>,
    ) -> Result<Self, PlatformError> {
        let refuse = |reason: &str| PlatformError {
            source_name: "robot.toml".into(),
            reason: reason.into(),
        };
        match &description {
            Some(d) if d.has_base => {
                return Err(refuse(
                    "has_base is true (its default), but a laser alone drives no base: set \
                     has_base = false to map with it",
                ));
            }
            Some(d) if d.arm.is_some() => {
                return Err(refuse(
                    "it has an [arm], but a laser alone has no arm to aim: leave [arm] out",
                ));
            }
            _ => {}
        }
        let origin = Instant::now();
        let parameters = first_answer(address, origin)?;
        let description = description.unwrap_or_else(|| {
            RobotDescription::laser_only(
                &format!("{} carried by hand", parameters.model),
                parameters.scan_period(),
            )
        });
        let mut platform = Self {
            merger: body_merger(&description, origin),
            description,
            origin,
            laser: Arc::default(),
            drivers: Vec::new(),
            parts: None,
        };
        platform.add_hokuyo(DriverConfig::new(address.clone()));
        Ok(platform)
    }

    /// The simulated robot `sim` (a new one) with its laser played as a Hokuyo `sensor` over
    /// SCIP 2.0 on loopback and read back by the driver: the loop drives the simulator's base
    /// and aims its arm, and its odometry, IMU and cameras come as they would from their own
    /// drivers. The simulator's laser must have the model's figures
    /// ([`emulator::configure_mounted_laser`]). Also the emulator, for its switches and truth.
    pub fn on_simulated_robot(
        sim: Simulator,
        sensor: EmulatorConfig,
    ) -> Result<(Self, Arc<Emulator>), PlatformError> {
        let laser = Emulator::new(sensor);
        let failed = |e: std::io::Error| PlatformError {
            source_name: "laser emulator".into(),
            reason: format!("could not listen on loopback: {e}"),
        };
        let address =
            emulator::serve_in_background(Arc::clone(&laser), "127.0.0.1:0").map_err(failed)?;
        let address = LaserAddress::Tcp(address.to_string());
        let mut description = super::sim::describe(sim.config());
        description.name = format!(
            "simulated robot, its {} over SCIP 2.0",
            laser.model().name()
        );
        let origin = Instant::now();
        let mut merger = body_merger(&description, origin);
        // The simulator's readings but the laser's come in one stream, kept alive by its IMU.
        // Its cameras are rendered on the same thread, which may hold the IMU back a while: a
        // dead simulator is told by its thread's end ([`Platform::next_event`]), not by this.
        let quiet_after = Duration::from_secs_f64(description.timeouts.imu.max(0.5));
        let readings = merger.add_source("imu", quiet_after);
        let parts = SimulatedParts::start(sim, origin, Arc::clone(&laser), move |event| {
            readings.send(event).is_ok()
        });
        let mut platform = Self {
            merger,
            description,
            origin,
            laser: Arc::default(),
            drivers: Vec::new(),
            parts: Some(parts),
        };
        // The emulator's mirror turns once the simulator runs; its answers come before.
        first_answer(&address, origin)?;
        platform.add_hokuyo(DriverConfig::new(address));
        Ok((platform, laser))
    }

    /// Starts a Hokuyo driver as the body's laser.
    fn add_hokuyo(&mut self, config: DriverConfig) {
        let timeout = Duration::from_secs_f64(self.description.timeouts.laser);
        let scans = self
            .merger
            .add_live_source("laser", timeout, LASER_STALE_AFTER);
        let notify = self.merger.notices();
        let state = Arc::clone(&self.laser);
        let address = config.address.clone();
        self.drivers
            .push(Driver::start(config, self.origin, move |event| {
                laser_event(event, &address, &scans, &notify, &state)
            }));
    }

    /// The laser's figures so far.
    pub fn laser_status(&self) -> LaserStatus {
        self.laser
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .status
            .clone()
    }

    /// The instant the robot clock reads 0: every stamp is seconds since then.
    pub fn origin(&self) -> Instant {
        self.origin
    }

    /// Readings the merger handed on out of time order (a device later than the bounded wait).
    pub fn late_readings(&self) -> u64 {
        self.merger.late
    }

    /// Scans dropped because the loop fell behind, so far.
    pub fn dropped_scans(&self) -> u64 {
        self.merger.dropped().iter().map(|(_, n)| n).sum()
    }
}

/// The merger of a body's devices, its robot clock 0 at `origin`. The loop steps on time alone
/// when every device is silent, at least ten times a second: the stations are served and a base
/// held even with the laser unplugged.
fn body_merger(description: &RobotDescription, origin: Instant) -> Merger {
    let idle = Duration::from_secs_f64((2.0 * description.control_period).clamp(0.02, 0.1));
    Merger::with_origin(MAX_WAIT, origin).idle_after(idle)
}

/// Asks the sensor at `address` who it is, trying for a few seconds (it may be powering up).
fn first_answer(
    address: &LaserAddress,
    origin: Instant,
) -> Result<SensorParameters, PlatformError> {
    let give_up = Instant::now() + FIRST_ANSWER;
    loop {
        let answer = Link::open(address, origin).and_then(|mut link| link.identify());
        match answer {
            Ok(info) => return Ok(info.parameters),
            Err(e) if Instant::now() >= give_up => {
                return Err(PlatformError {
                    source_name: address.to_string(),
                    reason: format!(
                        "no answer from the laser in {} s: {e}",
                        FIRST_ANSWER.as_secs()
                    ),
                });
            }
            Err(_) => std::thread::sleep(Duration::from_millis(250)),
        }
    }
}

/// One driver event: a scan to the merger, anything else to the operators. `false` once the
/// platform is gone.
fn laser_event(
    event: LaserEvent,
    address: &LaserAddress,
    scans: &SourceSender,
    notify: &Sender<Notice>,
    state: &Mutex<LaserState>,
) -> bool {
    let (severity, text) = {
        let mut state = state.lock().unwrap_or_else(|p| p.into_inner());
        let s = &mut state.status;
        match event {
            LaserEvent::Scan(scan) => {
                s.clock = Some(scan.clock);
                drop(state);
                // Sent with the lock released: a full queue blocks this thread, not the loop.
                return scans.send(SensorEvent::Laser(scan.scan)).is_ok();
            }
            LaserEvent::Connected { info, clock } => {
                s.connections += 1;
                s.clock = Some(clock);
                let p = &info.parameters;
                let again = if s.connections > 1 { "back: " } else { "" };
                let text = format!(
                    "{again}{} on {address}, {} steps at {:.0} Hz (its counter read {:.3} s at start)",
                    p.model,
                    p.steps(),
                    1.0 / p.scan_period(),
                    -clock.0
                );
                (Severity::Info, text)
            }
            LaserEvent::Lost(why) => {
                // Said once when a working link goes; the failed attempts to reopen it are not
                // news.
                if s.losses >= s.connections {
                    return true;
                }
                s.losses += 1;
                (
                    Severity::Error,
                    format!("lost ({why}); trying {address} again"),
                )
            }
            LaserEvent::Damaged { count, why } => {
                s.damaged = count;
                let now = Instant::now();
                if state
                    .damage_told
                    .is_some_and(|t| now - t < DAMAGE_TOLD_EVERY)
                {
                    return true;
                }
                state.damage_told = Some(now);
                (
                    Severity::Warning,
                    format!("a damaged reply skipped ({count} so far): {why}"),
                )
            }
        }
    };
    notify
        .send(Notice {
            source: "laser",
            severity,
            text,
        })
        .is_ok()
}

impl Platform for DevicePlatform {
    fn description(&self) -> &RobotDescription {
        &self.description
    }

    fn next_event(&mut self) -> Result<Option<PlatformEvent>, PlatformError> {
        if self.parts.as_ref().is_some_and(SimulatedParts::ended) {
            return Err(PlatformError {
                source_name: "simulator".into(),
                reason: "the simulated robot's thread has stopped".into(),
            });
        }
        Ok(self.merger.next_event())
    }

    fn set_twist(&mut self, twist: Twist) -> Result<(), CommandError> {
        match &self.parts {
            Some(parts) => to_parts(parts, "twist", PartsCommand::Twist(twist)),
            None if twist == Twist::ZERO => Ok(()),
            None => Err(CommandError {
                command: "twist",
                reason: "there is no base to drive".into(),
            }),
        }
    }

    fn aim_arm(&mut self, joints: Option<[f64; 4]>) -> Result<(), CommandError> {
        match &self.parts {
            Some(parts) => to_parts(parts, "arm", PartsCommand::AimArm(joints)),
            None => Err(CommandError {
                command: "arm",
                reason: "this body has no arm".into(),
            }),
        }
    }

    fn request_rgbd(&mut self) -> Result<(), CommandError> {
        match &self.parts {
            Some(parts) => to_parts(parts, "rgbd", PartsCommand::RequestRgbd),
            None => Err(CommandError {
                command: "rgbd",
                reason: "this body has no depth camera".into(),
            }),
        }
    }

    fn truth(&self) -> Option<Pose2> {
        self.parts.as_ref().and_then(SimulatedParts::truth)
    }
}

/// Hands the simulated parts a command.
fn to_parts(
    parts: &SimulatedParts,
    command: &'static str,
    what: PartsCommand,
) -> Result<(), CommandError> {
    if parts.command(what) {
        Ok(())
    } else {
        Err(CommandError {
            command,
            reason: "the simulator has stopped".into(),
        })
    }
}
