//! The driver: a thread that opens the sensor (TCP for Ethernet models, a serial port for USB
//! ones), asks who it is (`VV`, `PP`, `II`), reads its clock (`TM`), streams scans (`MD`, or
//! `ME` with intensities), stamps each in host time from the sensor's counter, and hands them
//! on. A link that goes silent for longer than `quiet_after` or closes is reported lost at once
//! and opened again until the sensor answers; a damaged line is counted and skipped.
//!
//! Blocking reads with timeouts on the device's own thread serve both transports with one
//! code path (the serial port has no async interface), and the loop only ever sees events.

use super::clock::{Handshake, SensorClock, Unwrapper};
use super::model::SensorParameters;
use super::scip::{self, Encoding, RawScan, Reply, Request, Span, Status, TimeControl};
use crate::sense::LaserScan;
use std::io::{Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// What the `TM1` requests of a clock handshake are spaced by beyond whole milliseconds: ten
/// of them meet the counter's millisecond tick at ten phases a tenth apart.
const HANDSHAKE_STEP: Duration = Duration::from_micros(100);

/// Where the sensor is.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LaserAddress {
    /// `tcp://HOST:PORT` (UST-10LX/20LX, UTM-30LX-EW; port 10940 by default).
    Tcp(String),
    /// `serial:/dev/ttyACM0` (URG-04LX, UTM-30LX over USB).
    Serial(PathBuf),
}

impl std::str::FromStr for LaserAddress {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        if let Some(rest) = s.strip_prefix("tcp://") {
            let address = if rest.contains(':') {
                rest.to_string()
            } else {
                format!("{rest}:10940")
            };
            Ok(LaserAddress::Tcp(address))
        } else if let Some(path) = s.strip_prefix("serial:") {
            Ok(LaserAddress::Serial(PathBuf::from(path)))
        } else {
            Err(format!(
                "laser address {s:?}: write tcp://HOST[:PORT] (Ethernet, port 10940 by default) \
                 or serial:/dev/ttyACM0 (USB)"
            ))
        }
    }
}

impl std::fmt::Display for LaserAddress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LaserAddress::Tcp(a) => write!(f, "tcp://{a}"),
            LaserAddress::Serial(p) => write!(f, "serial:{}", p.display()),
        }
    }
}

/// How the driver talks to the sensor.
#[derive(Clone, Debug)]
pub struct DriverConfig {
    /// Where it is.
    pub address: LaserAddress,
    /// Ask for intensities (`ME` rather than `MD`).
    pub intensities: bool,
    /// A link silent this long is lost (s): four scans of the slowest model (URG-04LX, 10 Hz)
    /// and well inside the half second the robot may run blind.
    pub quiet_after: Duration,
    /// Wait between attempts to open the link again.
    pub retry_every: Duration,
    /// `TM1` exchanges in the clock handshake.
    pub handshakes: usize,
}

impl DriverConfig {
    /// The defaults for a sensor at `address`.
    pub fn new(address: LaserAddress) -> Self {
        Self {
            address,
            intensities: false,
            quiet_after: Duration::from_millis(400),
            retry_every: Duration::from_millis(200),
            handshakes: 10,
        }
    }
}

/// What a sensor says of itself.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorInfo {
    /// `VV` fields (vendor, product, firmware, protocol, serial number).
    pub version: Vec<(String, String)>,
    /// `PP`, read.
    pub parameters: SensorParameters,
    /// `II` fields (laser, motor speed, mode, state).
    pub state: Vec<(String, String)>,
}

/// A scan as the driver hands it on.
#[derive(Clone, Debug, PartialEq)]
pub struct HokuyoScan {
    /// The scan, stamped in host time (s since the driver's origin).
    pub scan: LaserScan,
    /// Intensities, one per reading (empty unless asked for).
    pub intensities: Vec<u32>,
    /// The sensor's counter for it (ms, unwrapped).
    pub counter_ms: i64,
    /// When it arrived (s since the driver's origin).
    pub arrival: f64,
    /// The sensor's clock as estimated after this scan: offset (host s at counter zero) and
    /// drift (host s per counter s, less one).
    pub clock: (f64, f64),
}

/// What the driver reports.
#[derive(Clone, Debug, PartialEq)]
pub enum LaserEvent {
    /// The link is up and the sensor streaming; what it is, and its clock as estimated.
    Connected {
        /// The sensor's answers.
        info: Box<SensorInfo>,
        /// The counter's offset (host s at counter zero) and drift (host s per counter s, less
        /// one) as the handshake gave them.
        clock: (f64, f64),
    },
    /// A scan.
    Scan(HokuyoScan),
    /// The link was lost: why. The driver keeps trying to open it again.
    Lost(String),
    /// A damaged reply was skipped (the count so far, and what was wrong).
    Damaged {
        /// Damaged replies so far.
        count: u64,
        /// The error.
        why: String,
    },
}

/// A failure on the link.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The transport failed or timed out.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// The link was silent too long.
    #[error("no data from the sensor for {0:.2} s")]
    Silent(f64),
    /// The sensor closed the link.
    #[error("the sensor closed the connection")]
    Closed,
    /// The sensor answered with an error status.
    #[error("{command}: {words}")]
    Status {
        /// The request.
        command: String,
        /// The status in words.
        words: String,
    },
    /// A reply broke the protocol.
    #[error(transparent)]
    Protocol(#[from] scip::ScipError),
    /// PP did not describe a scanner.
    #[error(transparent)]
    Parameters(#[from] super::model::ParametersError),
}

/// A byte stream with a read timeout: a TCP socket or a serial port.
trait Transport: Read + Write + Send {
    fn set_timeout(&mut self, timeout: Duration) -> std::io::Result<()>;
}

impl Transport for TcpStream {
    fn set_timeout(&mut self, timeout: Duration) -> std::io::Result<()> {
        self.set_read_timeout(Some(timeout.max(Duration::from_millis(1))))
    }
}

struct Serial(Box<dyn serialport::SerialPort>);

impl Read for Serial {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.0.read(buf)
    }
}

impl Write for Serial {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.0.flush()
    }
}

impl Transport for Serial {
    fn set_timeout(&mut self, timeout: Duration) -> std::io::Result<()> {
        self.0.set_timeout(timeout).map_err(std::io::Error::other)
    }
}

/// One open link to the sensor, with what it has read and not yet framed.
pub struct Link {
    transport: Box<dyn Transport>,
    buffer: Vec<u8>,
    /// How much of the buffer has been searched for a reply's end.
    searched: usize,
    origin: Instant,
}

impl Link {
    /// Opens the link (within a second).
    pub fn open(address: &LaserAddress, origin: Instant) -> Result<Self, LinkError> {
        let transport: Box<dyn Transport> = match address {
            LaserAddress::Tcp(a) => {
                let target = a
                    .to_socket_addrs()?
                    .next()
                    .ok_or_else(|| std::io::Error::other(format!("{a} names no address")))?;
                let stream = TcpStream::connect_timeout(&target, Duration::from_secs(1))?;
                stream.set_nodelay(true)?;
                Box::new(stream)
            }
            LaserAddress::Serial(path) => {
                // The baud rate is ignored over USB CDC; 115200 suits a real serial line.
                let port = serialport::new(path.to_string_lossy(), 115_200)
                    .timeout(Duration::from_millis(100))
                    .open()
                    .map_err(|e| std::io::Error::other(format!("{}: {e}", path.display())))?;
                Box::new(Serial(port))
            }
        };
        Ok(Self {
            transport,
            buffer: Vec::with_capacity(8192),
            searched: 0,
            origin,
        })
    }

    /// Seconds since the origin.
    fn now(&self) -> f64 {
        self.origin.elapsed().as_secs_f64()
    }

    fn send(&mut self, request: &Request) -> Result<f64, LinkError> {
        self.transport.write_all(&request.bytes())?;
        self.transport.flush()?;
        Ok(self.now())
    }

    /// The next whole reply, and when its end arrived; silent for `timeout`: an error.
    fn next_frame(&mut self, timeout: Duration) -> Result<(Vec<u8>, f64), LinkError> {
        let deadline = Instant::now() + timeout;
        loop {
            // Only what arrived since the last look is searched (less one byte: the end may
            // straddle two reads): a serial port hands a 3 kB reply over in small pieces.
            let from = self.searched.saturating_sub(1);
            if let Some(end) = scip::frame_end(&self.buffer[from..]) {
                let frame: Vec<u8> = self.buffer.drain(..from + end).collect();
                self.searched = 0;
                return Ok((frame, self.now()));
            }
            self.searched = self.buffer.len();
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(LinkError::Silent(timeout.as_secs_f64()));
            }
            self.transport.set_timeout(left)?;
            let mut chunk = [0u8; 4096];
            match self.transport.read(&mut chunk) {
                Ok(0) => return Err(LinkError::Closed),
                Ok(n) => self.buffer.extend_from_slice(&chunk[..n]),
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    return Err(LinkError::Silent(timeout.as_secs_f64()));
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e.into()),
            }
        }
    }

    /// Sends `request` and waits for its reply (skipping replies to anything else, such as
    /// scans still streaming from an earlier session); the reply's frame.
    pub fn request(
        &mut self,
        request: &Request,
        timeout: Duration,
    ) -> Result<(Vec<u8>, f64, f64), LinkError> {
        let sent = self.send(request)?;
        let echo = request.line();
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let (frame, received) = self.next_frame(left)?;
            if frame.starts_with(echo.as_bytes())
                && frame
                    .get(echo.len())
                    .is_some_and(|&b| b == b'\n' || b == b';')
            {
                return Ok((frame, sent, received));
            }
        }
    }

    /// Sends `request` and reads its answer's `KEY:value` fields, the status required to be 00.
    fn fields(
        &mut self,
        request: &Request,
        timeout: Duration,
    ) -> Result<Vec<(String, String)>, LinkError> {
        let (frame, _, _) = self.request(request, timeout)?;
        let reply = Reply::parse(&frame)?;
        ok(&reply, request)?;
        Ok(reply.fields()?)
    }

    /// Stops whatever the sensor was doing and asks who it is.
    pub fn identify(&mut self) -> Result<SensorInfo, LinkError> {
        let t = Duration::from_secs(1);
        // A sensor left streaming by an earlier client: stop it, and drop what it sent.
        self.request(&Request::LaserOff, t)?;
        // SCIP 1.1 sensors (old URG-04LX firmware) switch to 2.0; 2.0 ones say so.
        self.request(&Request::Scip2, t)?;
        let version = self.fields(&Request::Version, t)?;
        let parameters = SensorParameters::from_fields(&self.fields(&Request::Parameters, t)?)?;
        let state = self.fields(&Request::State, t)?;
        Ok(SensorInfo {
            version,
            parameters,
            state,
        })
    }

    /// The `TM` handshake: `n` readings of the counter between request and reply.
    pub fn handshake(
        &mut self,
        n: usize,
        unwrap: &mut Unwrapper,
    ) -> Result<Vec<Handshake>, LinkError> {
        let t = Duration::from_secs(1);
        let enter = Request::Time(TimeControl::Enter);
        let (frame, _, _) = self.request(&enter, t)?;
        let reply = Reply::parse(&frame)?;
        // 02: already in adjustment mode (an earlier client left it there).
        if reply.status != Status::OK && reply.status != Status(*b"02") {
            ok(&reply, &enter)?;
        }
        let read = Request::Time(TimeControl::Read);
        let mut exchanges = Vec::with_capacity(n);
        let mut due = Instant::now();
        for _ in 0..n {
            // The counter reads whole milliseconds: requests spaced by whole milliseconds
            // (enough for a round trip) and a tenth meet its tick at phases spread over the
            // millisecond, so the floor averages out over the exchanges instead of all sharing
            // one (back to back on loopback, the offset was up to 0.8 ms off).
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
            let asked = Instant::now();
            let (frame, sent, received) = self.request(&read, t)?;
            let whole_ms = asked.elapsed().as_millis() as u64 + 1;
            due += Duration::from_millis(whole_ms) + HANDSHAKE_STEP;
            let reply = Reply::parse(&frame)?;
            ok(&reply, &read)?;
            let line = reply
                .lines
                .first()
                .ok_or(scip::ScipError::Truncated("no time in the TM1 reply"))?;
            let counter = scip::decode_value(scip::checked(line, 2)?, 0)?;
            exchanges.push(Handshake {
                sent,
                received,
                counter_ms: unwrap.unwrap(counter),
            });
        }
        let leave = Request::Time(TimeControl::Leave);
        let (frame, _, _) = self.request(&leave, t)?;
        ok(&Reply::parse(&frame)?, &leave)?;
        Ok(exchanges)
    }
}

/// Fails unless the reply's status is 00.
fn ok(reply: &Reply<'_>, request: &Request) -> Result<(), LinkError> {
    if reply.status == Status::OK {
        return Ok(());
    }
    let line = request.line();
    let command = line.get(..2).unwrap_or(&line);
    Err(LinkError::Status {
        command: line.clone(),
        words: reply.status.describe(command),
    })
}

/// The running driver: its thread, stopped when this is dropped.
pub struct Driver {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Driver {
    /// Starts the driver; `deliver` gets every event, and returning `false` stops it. Times are
    /// seconds since `origin`.
    pub fn start(
        config: DriverConfig,
        origin: Instant,
        mut deliver: impl FnMut(LaserEvent) -> bool + Send + 'static,
    ) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let stopping = Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name("hokuyo".into())
            .spawn(move || {
                let mut session = Session::new(config, origin);
                while !stopping.load(Ordering::Relaxed) {
                    let mut alive = |e: LaserEvent| deliver(e) && !stopping.load(Ordering::Relaxed);
                    if let Err(e) = session.run(&mut alive) {
                        if !alive(LaserEvent::Lost(e.to_string())) {
                            return;
                        }
                        std::thread::sleep(session.config.retry_every);
                    } else {
                        return;
                    }
                }
            })
            .expect("the system can start a thread");
        Self {
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// What lasts across reconnections: the clock's drift, the last stamp (so none goes back),
/// the damage count.
struct Session {
    config: DriverConfig,
    origin: Instant,
    clock: Option<SensorClock>,
    last_stamp: f64,
    damaged: u64,
}

impl Session {
    fn new(config: DriverConfig, origin: Instant) -> Self {
        Self {
            config,
            origin,
            clock: None,
            last_stamp: f64::NEG_INFINITY,
            damaged: 0,
        }
    }

    /// Opens the link and streams until it fails (`Err`) or `deliver` says stop (`Ok`).
    fn run(&mut self, deliver: &mut dyn FnMut(LaserEvent) -> bool) -> Result<(), LinkError> {
        let mut link = Link::open(&self.config.address, self.origin)?;
        let info = link.identify()?;
        let mut unwrap = Unwrapper::default();
        let exchanges = link.handshake(self.config.handshakes, &mut unwrap)?;
        let clock = match &self.clock {
            Some(c) => c.rebased(&exchanges),
            None => SensorClock::from_handshake(&exchanges),
        }
        .ok_or(scip::ScipError::Truncated("no TM1 exchange"))?;
        let p = info.parameters.clone();
        let encoding = if self.config.intensities {
            Encoding::ThreeWithIntensity
        } else {
            Encoding::Three
        };
        let measure = Request::Continuous {
            encoding,
            span: Span {
                start: p.first_step,
                end: p.last_step,
                cluster: 1,
            },
            interval: 0,
            scans: 0,
        };
        let (frame, _, _) = link.request(&measure, Duration::from_secs(1))?;
        ok(&Reply::parse(&frame)?, &measure)?;
        if !deliver(LaserEvent::Connected {
            clock: (clock.offset(), clock.drift()),
            info: Box::new(info),
        }) {
            return Ok(());
        }
        self.clock = Some(clock);
        let echo = measure.line();
        let prefix = &echo.as_bytes()[..echo.len() - 2];
        let mut raw = RawScan::default();
        loop {
            let (frame, arrival) = link.next_frame(self.config.quiet_after)?;
            if !frame.starts_with(prefix) {
                continue;
            }
            let reply = match Reply::parse(&frame) {
                Ok(r) => r,
                Err(e) => {
                    if !self.damage(e, deliver) {
                        return Ok(());
                    }
                    continue;
                }
            };
            if reply.status == Status(*b"0M") {
                continue;
            }
            if reply.status != Status::SCAN {
                return Err(LinkError::Status {
                    command: reply.echo_text(),
                    words: reply.status.describe("MD"),
                });
            }
            if let Err(e) = scip::decode_scan(&reply.lines, encoding, &mut raw) {
                if !self.damage(e, deliver) {
                    return Ok(());
                }
                continue;
            }
            let counter_ms = unwrap.unwrap(raw.timestamp);
            let clock = self.clock.as_mut().expect("set above");
            let stamp = clock.stamp(counter_ms, arrival);
            // Never after it arrived, never before the last one.
            let stamp = stamp.min(arrival).max(self.last_stamp + 1e-6);
            self.last_stamp = stamp;
            let scan = to_laser_scan(&p, &raw, stamp);
            let clock = (clock.offset(), clock.drift());
            if !deliver(LaserEvent::Scan(HokuyoScan {
                scan,
                intensities: std::mem::take(&mut raw.intensities),
                counter_ms,
                arrival,
                clock,
            })) {
                return Ok(());
            }
        }
    }

    fn damage(&mut self, e: scip::ScipError, deliver: &mut dyn FnMut(LaserEvent) -> bool) -> bool {
        self.damaged += 1;
        deliver(LaserEvent::Damaged {
            count: self.damaged,
            why: e.to_string(),
        })
    }
}

/// A decoded scan as a [`LaserScan`]: metres, bearings from the model's steps, and readings
/// under `DMIN` (the sensors' error codes) or over `DMAX` as no-returns (`range_max`).
pub fn to_laser_scan(p: &SensorParameters, raw: &RawScan, time: f64) -> LaserScan {
    let range_max = f64::from(p.max_range_mm) * 1e-3;
    let ranges = raw
        .ranges
        .iter()
        .map(|&mm| {
            if mm < p.min_range_mm.max(20) || mm > p.max_range_mm {
                range_max as f32
            } else {
                mm as f32 * 1e-3
            }
        })
        .collect();
    LaserScan {
        time,
        angle_min: p.bearing(p.first_step),
        angle_increment: p.step_angle(),
        range_min: f64::from(p.min_range_mm) * 1e-3,
        range_max,
        // One step of the mirror's turn a reading.
        time_increment: if p.rpm > 0 && p.steps_per_turn > 0 {
            60.0 / (f64::from(p.rpm) * f64::from(p.steps_per_turn))
        } else {
            0.0
        },
        ranges,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sense::hokuyo::model::Model;

    #[test]
    fn a_scan_gets_the_models_bearings_and_error_codes_become_no_returns() {
        // URG-04LX: steps 44 to 725, straight ahead at 384, 1024 to a turn, 20 mm to 5.6 m.
        let p = Model::Urg04lx.parameters();
        let mut ranges = vec![1000u32; p.steps()];
        ranges[0] = 0; // an error code
        ranges[1] = 19; // under 20 mm: an error code too
        ranges[2] = p.max_range_mm + 1; // past the rated range
        ranges[3] = 20;
        let raw = RawScan {
            ranges,
            ..RawScan::default()
        };
        let scan = to_laser_scan(&p, &raw, 2.5);
        let step = std::f64::consts::TAU / 1024.0;
        assert_eq!(scan.time, 2.5);
        assert!((scan.angle_increment - step).abs() < 1e-12);
        assert!((scan.angle_min - (44.0 - 384.0) * step).abs() < 1e-12);
        assert_eq!(scan.ranges.len(), 682);
        let last = scan.angle_min + 681.0 * scan.angle_increment;
        assert!((last - (725.0 - 384.0) * step).abs() < 1e-12);
        let none = scan.range_max as f32;
        assert_eq!(&scan.ranges[..3], &[none, none, none]);
        assert!((scan.ranges[3] - 0.020).abs() < 1e-6);
        assert!((scan.ranges[4] - 1.0).abs() < 1e-6);
        assert!((scan.range_max - f64::from(p.max_range_mm) * 1e-3).abs() < 1e-12);
    }
}
