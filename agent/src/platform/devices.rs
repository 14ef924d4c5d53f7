//! A body made of real devices: each device's driver runs on its own thread and pushes its
//! readings into a [`Merger`], which hands them to the loop in time order and notices one that
//! goes quiet; what a driver has to say to the operators (connected, lost, back again) comes
//! through as [`PlatformEvent::Notice`]. Today's devices: a Hokuyo laser over SCIP 2.0, with
//! no base (a laser carried by hand or pushed on a trolley: the loop maps only).

use super::merge::{Merger, SourceSender};
use super::{CommandError, Platform, PlatformError, PlatformEvent};
use crate::robot::RobotDescription;
use crate::sense::hokuyo::driver::{Driver, DriverConfig, LaserAddress, LaserEvent, Link};
use crate::sense::hokuyo::model::SensorParameters;
use crate::sense::{SensorEvent, Twist};
use proto::messages::Severity;
use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The longest the merger holds a reading for the other devices: a few milliseconds of USB
/// latency between them, and well inside a control period.
const MAX_WAIT: Duration = Duration::from_millis(20);

/// How long to wait for the laser's first answer before giving up.
const FIRST_ANSWER: Duration = Duration::from_secs(5);

/// What a driver says for the operators, on its way to the loop.
struct Notice {
    time: f64,
    source: &'static str,
    severity: Severity,
    text: String,
}

/// The laser's figures as the driver last saw them, for the operators and for scoring.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LaserStatus {
    /// What the sensor said of itself when it last connected.
    pub parameters: Option<SensorParameters>,
    /// Times it connected (1 when it never dropped).
    pub connections: u64,
    /// Times a working link was lost.
    pub losses: u64,
    /// Damaged replies skipped.
    pub damaged: u64,
    /// Scans handed on.
    pub scans: u64,
    /// The sensor's clock as last estimated: host s at counter zero, and drift (host s per
    /// counter s, less one).
    pub clock: Option<(f64, f64)>,
    /// The last scan's counter (ms) and its stamp (s since the platform's origin).
    pub last_counter: Option<(i64, f64)>,
}

/// Real devices behind the seam.
pub struct DevicePlatform {
    description: RobotDescription,
    merger: Merger,
    origin: Instant,
    notices: Receiver<Notice>,
    notify: Sender<Notice>,
    laser: Arc<Mutex<LaserStatus>>,
    /// The time of the latest event handed on (s).
    last_time: f64,
    /// The drivers: stopped when the platform is dropped.
    drivers: Vec<Driver>,
}

impl DevicePlatform {
    /// A Hokuyo at `address` and nothing else. The sensor is asked who it is first (waiting a
    /// few seconds for it to answer), so that the body's timeouts follow its scan rate; the
    /// body is `description` if given (a `robot.toml`), else a laser carried by hand.
    pub fn laser_only(
        address: &LaserAddress,
        description: Option<RobotDescription>,
    ) -> Result<Self, PlatformError> {
        let origin = Instant::now();
        let parameters = first_answer(address, origin)?;
        let description = description.unwrap_or_else(|| {
            RobotDescription::laser_only(
                &format!("{} carried by hand", parameters.model),
                parameters.scan_period(),
            )
        });
        let mut platform = Self::new(description, origin);
        platform.add_hokuyo(DriverConfig::new(address.clone()));
        Ok(platform)
    }

    /// No devices yet, the robot clock reading 0 at `origin`.
    fn new(description: RobotDescription, origin: Instant) -> Self {
        let (notify, notices) = channel();
        // The loop steps on time alone when every device is silent, at least ten times a
        // second: the stations are served and a base held even with the laser unplugged.
        let idle = Duration::from_secs_f64((2.0 * description.control_period).clamp(0.02, 0.1));
        Self {
            merger: Merger::with_origin(MAX_WAIT, origin).idle_after(idle),
            description,
            origin,
            notices,
            notify,
            laser: Arc::default(),
            last_time: f64::NEG_INFINITY,
            drivers: Vec::new(),
        }
    }

    /// Starts a Hokuyo driver as the body's laser.
    fn add_hokuyo(&mut self, config: DriverConfig) {
        let timeout = Duration::from_secs_f64(self.description.timeouts.laser);
        let scans = self.merger.add_source("laser", timeout);
        let notify = self.notify.clone();
        let status = Arc::clone(&self.laser);
        let origin = self.origin;
        let address = config.address.clone();
        self.drivers
            .push(Driver::start(config, origin, move |event| {
                laser_event(event, &address, &scans, &notify, &status, origin)
            }));
    }

    /// The laser's figures so far.
    pub fn laser_status(&self) -> LaserStatus {
        self.laser.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// The instant the robot clock reads 0: every stamp is seconds since then.
    pub fn origin(&self) -> Instant {
        self.origin
    }

    /// Readings the merger handed on out of time order (a device later than the bounded wait).
    pub fn late_readings(&self) -> u64 {
        self.merger.late
    }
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
    status: &Mutex<LaserStatus>,
    origin: Instant,
) -> bool {
    let mut s = status.lock().unwrap_or_else(|p| p.into_inner());
    let (severity, text) = match event {
        LaserEvent::Scan(scan) => {
            s.scans += 1;
            s.clock = Some(scan.clock);
            s.last_counter = Some((scan.counter_ms, scan.scan.time));
            drop(s);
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
            s.parameters = Some(info.parameters);
            (Severity::Info, text)
        }
        LaserEvent::Lost(why) => {
            // Said once when a working link goes; the failed attempts to reopen it are not news.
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
            (
                Severity::Warning,
                format!("a damaged reply skipped ({count} so far): {why}"),
            )
        }
    };
    drop(s);
    notify
        .send(Notice {
            time: origin.elapsed().as_secs_f64(),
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
        if let Ok(n) = self.notices.try_recv() {
            // Readings the merger still holds may be older than the notice: within the wait,
            // it is said at the latest reading's time, so that the loop's clock never goes back.
            let time = if n.time - self.last_time < 2.0 * MAX_WAIT.as_secs_f64() {
                self.last_time
            } else {
                n.time
            };
            self.last_time = time;
            return Ok(Some(PlatformEvent::Notice {
                time,
                source: n.source,
                severity: n.severity,
                text: n.text,
            }));
        }
        let event = self.merger.next_event();
        if let Some(e) = &event {
            self.last_time = self.last_time.max(e.time());
        }
        Ok(event)
    }

    fn set_twist(&mut self, twist: Twist) -> Result<(), CommandError> {
        if twist == Twist::ZERO || self.description.has_base {
            return Ok(());
        }
        Err(CommandError {
            command: "twist",
            reason: "there is no base to drive".into(),
        })
    }

    fn aim_arm(&mut self, _joints: Option<[f64; 4]>) -> Result<(), CommandError> {
        Err(CommandError {
            command: "arm",
            reason: "this body has no arm".into(),
        })
    }

    fn request_rgbd(&mut self) -> Result<(), CommandError> {
        Err(CommandError {
            command: "rgbd",
            reason: "this body has no depth camera".into(),
        })
    }
}
