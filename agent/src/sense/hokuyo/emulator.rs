//! A Hokuyo sensor played by the simulator, over SCIP 2.0 on TCP: the test bed of the driver,
//! and a way to try the robot's software on a "real" laser without one. The mirror turns
//! whether anyone listens or not: every scan period the simulator's laser (given the model's
//! steps, range and rate) is read along the world's route and stamped with a sensor counter
//! that has an offset and a drift of its own. Each connection speaks SCIP 2.0 with its own
//! state (standby, time adjustment, measuring) and streams scans after `MD`/`ME`, each sent when
//! the sweep is over plus a jitter, as a real sensor's reach the host.
//!
//! Test switches ([`Faults`]) drop the connection for a while (a pulled cable), damage a line,
//! stall the stream, or answer an error status.

use super::model::{Model, SensorParameters};
use super::scip::{self, Encoding, Request, Span, Status, TimeControl};
use crate::geom::Pose3;
use crate::rng::Rng;
use crate::sense::SensorEvent;
use crate::sense::sim::Simulator;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::broadcast;

/// The emulated sensor's own figures.
#[derive(Clone, Debug)]
pub struct EmulatorConfig {
    /// The model played.
    pub model: Model,
    /// The counter's reading when the emulator starts (s): a sensor powered on before the host
    /// started.
    pub clock_offset: f64,
    /// How much faster the counter runs than the host clock (50e-6: 50 ppm).
    pub clock_drift: f64,
    /// Largest extra delay of a scan on its way to the host (s), drawn uniformly: USB or
    /// network jitter.
    pub jitter: f64,
    /// Seed of the jitter.
    pub seed: u64,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        Self {
            model: Model::Utm30lx,
            clock_offset: 0.3,
            clock_drift: 50e-6,
            jitter: 0.004,
            seed: 1,
        }
    }
}

/// A scan the mirror took.
#[derive(Clone, Debug)]
pub struct TakenScan {
    /// When, on the host clock.
    pub taken: Instant,
    /// The counter then (ms, unwrapped: the wire carries its low 24 bits).
    pub counter_ms: i64,
    /// A reading per step from the first to the last (mm; 0 where nothing came back, which
    /// SCIP writes as an error code under 20 mm).
    pub ranges_mm: Vec<u32>,
    /// An intensity per step.
    pub intensities: Vec<u32>,
    /// Where its carrier (the laser itself, or the robot it is on) truly was (x, y, yaw in the
    /// world), for scoring.
    pub truth: (f64, f64, f64),
}

/// Faults to play, switched from a test or the command line.
#[derive(Debug, Default)]
pub struct Faults {
    state: Mutex<FaultState>,
}

#[derive(Debug, Default)]
struct FaultState {
    /// Connections are dropped, and new ones closed at once, until then.
    unplugged_until: Option<Instant>,
    /// Lines to damage (one byte flipped) in the next scans sent.
    damage: usize,
    /// No scan is sent until then (the stream stalls; the connection stays up).
    stalled_until: Option<Instant>,
    /// The next measurement request is answered with this status.
    error: Option<Status>,
}

impl Faults {
    /// Pulls the cable for `duration`.
    pub fn unplug(&self, duration: Duration) {
        self.lock().unplugged_until = Some(Instant::now() + duration);
    }

    /// Damages one line in each of the next `scans` scans sent.
    pub fn damage(&self, scans: usize) {
        self.lock().damage += scans;
    }

    /// Stalls the stream for `duration`.
    pub fn stall(&self, duration: Duration) {
        self.lock().stalled_until = Some(Instant::now() + duration);
    }

    /// Answers the next measurement request (MD/ME/GD/GE) with `status`.
    pub fn answer_error(&self, status: Status) {
        self.lock().error = Some(status);
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, FaultState> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn unplugged(&self) -> bool {
        self.lock()
            .unplugged_until
            .is_some_and(|t| Instant::now() < t)
    }

    fn stalled(&self) -> bool {
        self.lock()
            .stalled_until
            .is_some_and(|t| Instant::now() < t)
    }

    fn take_damage(&self) -> bool {
        let mut s = self.lock();
        if s.damage > 0 {
            s.damage -= 1;
            true
        } else {
            false
        }
    }

    fn take_error(&self) -> Option<Status> {
        self.lock().error.take()
    }
}

/// The emulator's shared state: the sensor's figures, its clock, the latest scan and the
/// fault switches.
pub struct Emulator {
    config: EmulatorConfig,
    parameters: SensorParameters,
    started: Instant,
    scans: broadcast::Sender<Arc<TakenScan>>,
    latest: Mutex<Option<Arc<TakenScan>>>,
    /// The switches.
    pub faults: Faults,
}

impl Emulator {
    /// A sensor whose mirror turns when [`Emulator::sweep`] is called: by [`start`] along the
    /// world's route, or by a simulated robot the loop drives
    /// ([`crate::platform::simulated::SimulatedParts`]). Its counter starts now.
    pub fn new(config: EmulatorConfig) -> Arc<Self> {
        let parameters = config.model.parameters();
        let (scans, _) = broadcast::channel(64);
        Arc::new(Emulator {
            config,
            parameters,
            started: Instant::now(),
            scans,
            latest: Mutex::new(None),
            faults: Faults::default(),
        })
    }

    /// One turn of the mirror: the simulator's `scan` (its laser given the model's figures,
    /// [`configure_laser`]), swept at host instant `taken` with the carrier truly at `truth` in
    /// the world, goes to every connection measuring.
    pub fn sweep(&self, scan: &crate::sense::LaserScan, truth: &Pose3, taken: Instant) {
        let planar = truth.to_pose2();
        let (ranges_mm, intensities) = steps_of(scan, &self.parameters);
        let taken_scan = Arc::new(TakenScan {
            taken,
            counter_ms: self.counter_ms(taken),
            ranges_mm,
            intensities,
            truth: (planar.x, planar.y, planar.theta),
        });
        *self.latest.lock().unwrap_or_else(|p| p.into_inner()) = Some(Arc::clone(&taken_scan));
        // No one listening is no error: the mirror turns anyway.
        let _ = self.scans.send(taken_scan);
    }

    /// The counter (ms, unwrapped) at host instant `at`.
    pub fn counter_ms(&self, at: Instant) -> i64 {
        let host = at.saturating_duration_since(self.started).as_secs_f64();
        ((self.config.clock_offset + host) * (1.0 + self.config.clock_drift) * 1000.0).floor()
            as i64
    }

    /// The model it plays.
    pub fn model(&self) -> Model {
        self.config.model
    }

    /// The host instant the emulator started (the counter read `clock_offset` then).
    pub fn started(&self) -> Instant {
        self.started
    }

    /// Every scan taken from now on.
    pub fn subscribe(&self) -> broadcast::Receiver<Arc<TakenScan>> {
        self.scans.subscribe()
    }

    /// The latest scan taken.
    pub fn latest(&self) -> Option<Arc<TakenScan>> {
        self.latest
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }
}

/// Sets the simulator's laser to the model's figures, at the carrier's origin: what is carried
/// along the route is the sensor itself, so the route's truth is the sensor's.
pub fn configure_laser(config: &mut crate::sense::sim::SimConfig, model: Model) {
    config.laser.position[0] = 0.0;
    config.laser.position[1] = 0.0;
    configure_mounted_laser(config, model);
}

/// Sets the simulator's laser to the model's figures, where the robot carries it.
pub fn configure_mounted_laser(config: &mut crate::sense::sim::SimConfig, model: Model) {
    let p = model.parameters();
    let laser = &mut config.laser;
    // The simulator's beams are symmetric about straight ahead; a model's steps need not be
    // (URG-04LX: 340 steps right of the front, 341 left). The beams span the wider side on both,
    // one per step, so that every step falls on a beam exactly.
    let side = (p.front_step - p.first_step).max(p.last_step - p.front_step);
    laser.fov = Some(f64::from(2 * side) * p.step_angle());
    laser.beams = Some(2 * side as usize + 1);
    laser.range_min = Some(f64::from(p.min_range_mm) * 1e-3);
    laser.range_max = Some(model.rated_range());
    laser.rate_hz = Some(f64::from(p.rpm) / 60.0);
    laser.noise = Some(model.range_sigma());
    // The mirror takes its steps one after another, as the driver's beam timing says.
    laser.timed_beams = Some(true);
}

/// Starts the sensor carried along the world's route: a thread that reads the simulator's
/// laser every scan period in real time (the simulator's clock paced by the host's). The
/// simulator's laser must have the model's figures ([`configure_laser`]).
pub fn start(config: EmulatorConfig, mut sim: Simulator) -> Arc<Emulator> {
    let emulator = Emulator::new(config);
    let shared = Arc::clone(&emulator);
    std::thread::Builder::new()
        .name("laser emulator".into())
        .spawn(move || {
            let first_sim_time = sim.time();
            loop {
                let event = sim.next_event();
                let SensorEvent::Laser(scan) = event.sensor else {
                    continue;
                };
                let taken =
                    shared.started + Duration::from_secs_f64((scan.time - first_sim_time).max(0.0));
                let now = Instant::now();
                if taken > now {
                    std::thread::sleep(taken - now);
                }
                shared.sweep(&scan, &event.truth.robot, taken);
                if Arc::strong_count(&shared) == 1 {
                    return;
                }
            }
        })
        .expect("the system can start a thread");
    emulator
}

/// The simulator's beams resampled onto the model's steps (nearest beam), in millimetres;
/// nothing back is 0, as SCIP writes an error code.
fn steps_of(scan: &crate::sense::LaserScan, p: &SensorParameters) -> (Vec<u32>, Vec<u32>) {
    let mut ranges = Vec::with_capacity(p.steps());
    let mut intensities = Vec::with_capacity(p.steps());
    for step in p.first_step..=p.last_step {
        let bearing = p.bearing(step);
        let k = ((bearing - scan.angle_min) / scan.angle_increment).round();
        let r = if k >= 0.0 && (k as usize) < scan.ranges.len() {
            f64::from(scan.ranges[k as usize])
        } else {
            f64::INFINITY
        };
        if r.is_finite() && r > scan.range_min && r < scan.range_max {
            let mm = (r * 1000.0).round() as u32;
            ranges.push(mm.clamp(p.min_range_mm, p.max_range_mm));
            // Bright up close, dimmer far away, as a matt wall returns.
            intensities.push((8000.0 / (1.0 + r)) as u32);
        } else {
            ranges.push(0);
            intensities.push(0);
        }
    }
    (ranges, intensities)
}

/// Serves the emulator on `address` from a runtime of its own on a background thread (for
/// tests and tools that are not async); the address it listens on.
pub fn serve_in_background(
    emulator: Arc<Emulator>,
    address: &str,
) -> std::io::Result<std::net::SocketAddr> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let listener = runtime.block_on(TcpListener::bind(address))?;
    let local = listener.local_addr()?;
    std::thread::Builder::new()
        .name("laser emulator link".into())
        .spawn(move || runtime.block_on(serve(listener, emulator)))?;
    Ok(local)
}

/// Serves the emulator as a USB sensor would appear: a serial device (a pseudo-terminal),
/// bridged to the emulator's TCP port at `tcp` (from [`serve_in_background`]). Bytes the host
/// writes to the device go to the sensor and back; when the sensor drops the connection (a
/// pulled cable) the bridge connects again, as a sensor powering up enumerates again. The
/// path to open (`serial:PATH`) is returned; the bridge lives as long as the process.
#[cfg(unix)]
pub fn serve_on_pty(tcp: std::net::SocketAddr) -> std::io::Result<std::path::PathBuf> {
    use serialport::{SerialPort, TTYPort};
    use std::io::{Read, Write};
    let (mut master, slave) = TTYPort::pair().map_err(std::io::Error::other)?;
    let path = slave
        .name()
        .ok_or_else(|| std::io::Error::other("the pseudo-terminal has no name"))?;
    master
        .set_timeout(Duration::from_millis(100))
        .map_err(std::io::Error::other)?;
    let mut to_sensor = master.try_clone_native().map_err(std::io::Error::other)?;
    let current: Arc<Mutex<Option<std::net::TcpStream>>> = Arc::default();
    let sensor = Arc::clone(&current);
    // The host's requests, to whichever connection is up (none: lost, as on a dead cable).
    std::thread::Builder::new()
        .name("laser pty in".into())
        .spawn(move || {
            // Held open so that the master never reads end-of-file between the host's opens.
            let _slave = slave;
            let mut buffer = [0u8; 1024];
            loop {
                match to_sensor.read(&mut buffer) {
                    Ok(0) => return,
                    Ok(n) => {
                        let mut up = sensor.lock().unwrap_or_else(|p| p.into_inner());
                        if let Some(stream) = up.as_mut()
                            && stream.write_all(&buffer[..n]).is_err()
                        {
                            *up = None;
                        }
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                    Err(_) => std::thread::sleep(Duration::from_millis(20)),
                }
            }
        })?;
    // The sensor's replies, to the host.
    std::thread::Builder::new()
        .name("laser pty out".into())
        .spawn(move || {
            loop {
                let Ok(stream) = std::net::TcpStream::connect(tcp) else {
                    std::thread::sleep(Duration::from_millis(100));
                    continue;
                };
                let Ok(mut reading) = stream.try_clone() else {
                    continue;
                };
                *current.lock().unwrap_or_else(|p| p.into_inner()) = Some(stream);
                let mut buffer = [0u8; 8192];
                while let Ok(n) = reading.read(&mut buffer) {
                    if n == 0 || master.write_all(&buffer[..n]).is_err() {
                        break;
                    }
                }
                *current.lock().unwrap_or_else(|p| p.into_inner()) = None;
                std::thread::sleep(Duration::from_millis(100));
            }
        })?;
    Ok(std::path::PathBuf::from(path))
}

/// Serves SCIP 2.0 on `listener` until the emulator is dropped by everyone else.
pub async fn serve(listener: TcpListener, emulator: Arc<Emulator>) -> std::io::Result<()> {
    let mut seed = emulator.config.seed;
    loop {
        let (stream, _) = listener.accept().await?;
        if emulator.faults.unplugged() {
            // The cable is out: nothing gets through.
            drop(stream);
            continue;
        }
        let _ = stream.set_nodelay(true);
        seed = seed.wrapping_add(1);
        tokio::spawn(connection(stream, Arc::clone(&emulator), seed));
    }
}

/// A connection's SCIP state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum State {
    Standby,
    TimeAdjust,
    Measuring,
}

/// A continuous measurement in progress.
struct Streaming {
    echo_prefix: String,
    tag: Option<String>,
    encoding: Encoding,
    span: Span,
    interval: u32,
    remaining: Option<u32>,
    skipped: u32,
}

async fn connection(stream: TcpStream, emulator: Arc<Emulator>, seed: u64) {
    let (reader, mut writer) = stream.into_split();
    let mut lines = BufReader::new(reader).lines();
    let mut scans = emulator.subscribe();
    let mut state = State::Standby;
    let mut streaming: Option<Streaming> = None;
    let mut rng = Rng::new(seed, "laser emulator jitter");
    let mut check = tokio::time::interval(Duration::from_millis(20));
    loop {
        let mut out = Vec::new();
        tokio::select! {
            line = lines.next_line() => {
                let Ok(Some(line)) = line else { return };
                let line = line.trim_end_matches('\r');
                answer(&emulator, line, &mut state, &mut streaming, &mut out);
            }
            scan = scans.recv() => {
                let scan = match scan {
                    Ok(s) => s,
                    Err(broadcast::error::RecvError::Lagged(_)) => continue,
                    Err(broadcast::error::RecvError::Closed) => return,
                };
                let Some(s) = streaming.as_mut() else { continue };
                if emulator.faults.stalled() {
                    continue;
                }
                if s.skipped < s.interval {
                    s.skipped += 1;
                    continue;
                }
                s.skipped = 0;
                // Sent once the sweep is over, plus the way's jitter.
                let delay = emulator.parameters.sweep_duration()
                    + emulator.config.jitter * rng.uniform();
                tokio::time::sleep_until((scan.taken + Duration::from_secs_f64(delay)).into()).await;
                scan_reply(&emulator, s, &scan, &mut out);
                // The laser stays lit after the last scan asked for (the state is Measuring).
                if s.remaining == Some(0) {
                    streaming = None;
                }
            }
            _ = check.tick() => {
                if emulator.faults.unplugged() {
                    return;
                }
                continue;
            }
        }
        if emulator.faults.unplugged() || writer.write_all(&out).await.is_err() {
            return;
        }
    }
}

/// Answers one request line.
fn answer(
    emulator: &Emulator,
    line: &str,
    state: &mut State,
    streaming: &mut Option<Streaming>,
    out: &mut Vec<u8>,
) {
    if line.is_empty() {
        return;
    }
    let (request, tag) = match Request::parse(line) {
        Ok(r) => r,
        Err(scip::ScipError::BadParameters { .. }) => {
            scip::write_reply(line, Status(*b"0C"), &[], out);
            return;
        }
        Err(_) => {
            scip::write_reply(line, Status(*b"0E"), &[], out);
            return;
        }
    };
    let p = &emulator.parameters;
    let ok = Status::OK;
    match request {
        Request::Scip2 => {
            // Already in SCIP 2.0: the status without a checksum, as the sensors answer.
            out.extend_from_slice(b"SCIP2.0\n0\n\n");
        }
        Request::Version => {
            let lines = [
                scip::info_line("VEND", "Hokuyo Automatic Co.,Ltd."),
                scip::info_line("PROD", &format!("SOKUIKI Sensor {} (emulated)", p.model)),
                scip::info_line("FIRM", "1.0.0 (rescue-robot emulator)"),
                scip::info_line("PROT", "SCIP 2.0"),
                scip::info_line("SERI", "EMU00001"),
            ];
            scip::write_info_reply(line, ok, &lines, out);
        }
        Request::Parameters => {
            let lines: Vec<Vec<u8>> = p
                .fields()
                .iter()
                .map(|(k, v)| scip::info_line(k, v))
                .collect();
            scip::write_info_reply(line, ok, &lines, out);
        }
        Request::State => {
            let mut counter = Vec::new();
            scip::encode_value(emulator.counter_ms(Instant::now()) as u32, 4, &mut counter);
            let lines = [
                scip::info_line("MODL", &p.model),
                scip::info_line(
                    "LASR",
                    if *state == State::Measuring {
                        "ON"
                    } else {
                        "OFF"
                    },
                ),
                scip::info_line("SCSP", &format!("Initial({}[rpm])", p.rpm)),
                scip::info_line("MESM", "Measuring by Normal Mode"),
                scip::info_line("SBPS", "Ethernet 100 [Mbps]"),
                scip::info_line("TIME", &String::from_utf8_lossy(&counter)),
                scip::info_line("STAT", "Stable 000 no error."),
            ];
            scip::write_info_reply(line, ok, &lines, out);
        }
        Request::StateCode => {
            let code: &[u8] = match (*state, streaming.is_some()) {
                (State::TimeAdjust, _) => b"002",
                (_, true) => b"004",
                (State::Measuring, false) => b"003",
                (State::Standby, false) => b"000",
            };
            scip::write_reply(line, ok, &[code.to_vec()], out);
        }
        Request::LaserOn => {
            let status = if *state == State::Measuring {
                Status(*b"02")
            } else {
                ok
            };
            *state = State::Measuring;
            scip::write_reply(line, status, &[], out);
        }
        Request::LaserOff | Request::Reset => {
            *state = State::Standby;
            *streaming = None;
            scip::write_reply(line, ok, &[], out);
        }
        Request::Time(control) => {
            let (status, lines) = match (control, *state) {
                (TimeControl::Enter, State::TimeAdjust) => (Status(*b"02"), vec![]),
                (TimeControl::Enter, _) => {
                    *state = State::TimeAdjust;
                    *streaming = None;
                    (ok, vec![])
                }
                (TimeControl::Read, State::TimeAdjust) => {
                    let mut counter = Vec::new();
                    scip::encode_value(emulator.counter_ms(Instant::now()) as u32, 4, &mut counter);
                    (ok, vec![counter])
                }
                (TimeControl::Read, _) => (Status(*b"04"), vec![]),
                (TimeControl::Leave, State::TimeAdjust) => {
                    *state = State::Standby;
                    (ok, vec![])
                }
                (TimeControl::Leave, _) => (Status(*b"03"), vec![]),
            };
            scip::write_reply(line, status, &lines, out);
        }
        Request::Continuous {
            encoding,
            span,
            interval,
            scans,
        } => {
            if let Some(status) = emulator.faults.take_error().or(span_error(p, span)) {
                scip::write_reply(line, status, &[], out);
                return;
            }
            *state = State::Measuring;
            let body = line.split(';').next().unwrap_or(line);
            *streaming = Some(Streaming {
                echo_prefix: body[..body.len() - 2].to_string(),
                tag,
                encoding,
                span,
                interval,
                remaining: (scans > 0).then_some(scans),
                skipped: interval,
            });
            scip::write_reply(line, ok, &[], out);
        }
        Request::Single { encoding, span } => {
            let status = emulator
                .faults
                .take_error()
                .or(span_error(p, span))
                .or((*state != State::Measuring).then_some(Status(*b"10")));
            if let Some(status) = status {
                scip::write_reply(line, status, &[], out);
                return;
            }
            let Some(scan) = emulator.latest() else {
                scip::write_reply(line, Status(*b"0M"), &[], out);
                return;
            };
            let (ranges, intensities) = clustered(&scan, p, span);
            let lines = scip::scan_lines(scan.counter_ms as u32, &ranges, &intensities, encoding);
            scip::write_reply(line, ok, &lines, out);
        }
    }
}

/// The status a measurement's steps earn, if they are wrong.
fn span_error(p: &SensorParameters, span: Span) -> Option<Status> {
    if span.end > p.last_step || span.start < p.first_step {
        Some(Status(*b"04"))
    } else if span.end < span.start {
        Some(Status(*b"05"))
    } else {
        None
    }
}

/// The scan's readings for `span`, clusters merged as the sensors do (the nearest valid).
fn clustered(scan: &TakenScan, p: &SensorParameters, span: Span) -> (Vec<u32>, Vec<u32>) {
    let cluster = span.cluster.max(1) as usize;
    let from = (span.start - p.first_step) as usize;
    let to = (span.end - p.first_step) as usize;
    let mut ranges = Vec::new();
    let mut intensities = Vec::new();
    let mut k = from;
    while k <= to {
        let end = (k + cluster).min(to + 1);
        let best = (k..end)
            .filter(|&i| scan.ranges_mm[i] >= p.min_range_mm)
            .min_by_key(|&i| scan.ranges_mm[i]);
        match best {
            Some(i) => {
                ranges.push(scan.ranges_mm[i]);
                intensities.push(scan.intensities[i]);
            }
            None => {
                ranges.push(scan.ranges_mm[k]);
                intensities.push(0);
            }
        }
        k = end;
    }
    (ranges, intensities)
}

/// One scan of a continuous measurement.
fn scan_reply(emulator: &Emulator, s: &mut Streaming, scan: &TakenScan, out: &mut Vec<u8>) {
    let remaining = match &mut s.remaining {
        Some(n) => {
            *n = n.saturating_sub(1);
            *n
        }
        None => 0,
    };
    let mut echo = format!("{}{:02}", s.echo_prefix, remaining);
    if let Some(tag) = &s.tag {
        echo.push(';');
        echo.push_str(tag);
    }
    let (ranges, intensities) = clustered(scan, &emulator.parameters, s.span);
    let lines = scip::scan_lines(scan.counter_ms as u32, &ranges, &intensities, s.encoding);
    let start = out.len();
    scip::write_reply(&echo, Status::SCAN, &lines, out);
    if emulator.faults.take_damage() {
        // One byte of the first data block flipped, its checksum left as it was.
        let at = start + echo.len() + 1 + 4 + 6 + 3;
        if let Some(b) = out.get_mut(at) {
            *b = if *b == b'0' { b'1' } else { b'0' };
        }
    }
}
