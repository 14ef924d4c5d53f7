//! The station's command line: the operator's window (on a live robot, or on a demo robot
//! simulated in this process), or headless: connect, mirror the robot, drive it from a teleop
//! script, and report the link's figures; and the render benchmark.

mod bench;

use clap::{Parser, Subcommand};
use proto::identity::{Fingerprint, Identity};
use proto::messages::{CommandBody, Mode, Strategy, Teleop};
use station::link::{ConnectConfig, ConnectError, StationLink};
use station::robot::{ROBOT_COLOURS, Robot};
use station::script;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

#[derive(Parser)]
#[command(
    name = "station",
    version,
    about = "The rescue robot's operator station"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// Run without a window: connect, follow --teleop / --autonomy, print the link's figures.
    #[arg(long)]
    headless: bool,
    /// Start a simulated robot in this process (throwaway identities, loopback QUIC) and open
    /// the window on it.
    #[arg(long)]
    demo: bool,
    /// The demo robot's world: arena, maze, lab, office, collapsed, large, a world TOML or a map_server YAML.
    #[arg(long, default_value = "arena")]
    world: String,
    /// The demo robot's simulator seed.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Record every message the robots send into this session file (MCAP), for --open.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Record the demo robot's own run (its sensors, as `agent serve --record`) into this MCAP.
    #[arg(long)]
    agent_record: Option<PathBuf>,
    /// Save the window to this PNG after --after seconds, then exit.
    #[arg(long)]
    screenshot: Option<PathBuf>,
    /// Seconds before the screenshot.
    #[arg(long, default_value_t = 10.0)]
    after: f64,
    /// The agent's address; give it again for each robot (each in its own colour).
    #[arg(long)]
    connect: Vec<SocketAddr>,
    /// Review a session this station recorded (--record): timeline, play, pause, speed.
    #[arg(long)]
    open: Option<PathBuf>,
    /// With --open: start the review this many seconds into the session.
    #[arg(long, default_value_t = 0.0)]
    seek: f64,
    /// This station's identity folder (`station keygen DIR`).
    #[arg(long)]
    identity: Option<PathBuf>,
    /// This station's name.
    #[arg(long, default_value = "station")]
    name: String,
    /// The agent's certificate fingerprint; without it the one remembered for this address in
    /// the identity folder's `known_agents` is required, or the first one seen is remembered.
    #[arg(long)]
    agent_fingerprint: Option<String>,
    /// Seconds to stay connected (headless).
    #[arg(long, default_value_t = 30.0)]
    duration: f64,
    /// Write the link's figures here (JSON).
    #[arg(long)]
    stats: Option<PathBuf>,
    /// Take control and drive: "LINEAR ANGULAR DURATIONs; ..."; a segment "scan [DURATIONs]" asks
    /// for a keyframe and stands, "estop [DURATIONs]" presses the e-stop and stands.
    #[arg(long)]
    teleop: Option<String>,
    /// Take control and let the robot explore on its own: search (to the unsearched place worth
    /// most, place after place), left or right (wall following), or frontier. With --teleop, the script drives first and autonomy takes over after it.
    #[arg(long)]
    autonomy: Option<String>,
}

#[derive(Subcommand)]
enum Command {
    /// Make this station's identity in DIR; prints its fingerprint last (for the agent's
    /// authorised-stations file).
    Keygen {
        /// The identity folder.
        dir: PathBuf,
        /// The name in the certificate.
        #[arg(long, default_value = "station")]
        name: String,
    },
    /// Time frames of the 3D view's point splats (1, 5 and 20 million points by default) on the
    /// first GPU adapter found (software ones too); prints medians.
    BenchRender(bench::BenchOptions),
    /// Time seeks anywhere in a long session (a recorded one played several times end to
    /// end); prints the median and the worst.
    BenchSeek(bench::SeekOptions),
    /// A bad radio on loopback: relay stations on LISTEN to the agent at --agent through a
    /// radio profile (good, edge, behind-concrete, outage), seeded; prints what it did to the
    /// datagrams every 5 s.
    Radio(station::radio::RadioOptions),
    /// The operator's figures through each radio profile in one table: e-stop press to motors
    /// at zero, driving interrupted by the deadman, pose latency, a scan-here keyframe, the map
    /// equal after driving stops (and after a 30 s outage, reconnecting), bytes a second.
    BenchRadio(station::radio::bench::BenchRadioOptions),
    /// The operator's window through each radio profile: frame times (input to triangles, the
    /// 3D view left out) against the good radio's, and how often it said something was out of
    /// date, while the demo's robot explores behind the relay.
    BenchWindow(station::radio::window::BenchWindowOptions),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Some(Command::Keygen { dir, name }) = &cli.command {
        return match Identity::create(dir, name) {
            Ok(id) => {
                println!("identity written to {}", dir.display());
                println!("{}", id.fingerprint());
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        };
    }
    let bench = match &cli.command {
        Some(Command::BenchRender(options)) => Some(bench::run(options)),
        Some(Command::BenchSeek(options)) => Some(bench::seek(options)),
        Some(Command::Radio(options)) => Some(station::radio::run(options)),
        Some(Command::BenchRadio(options)) => Some(station::radio::bench::run(options)),
        Some(Command::BenchWindow(options)) => Some(station::radio::window::run(options)),
        _ => None,
    };
    if let Some(result) = bench {
        return match result {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::FAILURE
            }
        };
    }
    let result = if cli.headless {
        headless(&cli)
    } else {
        window(&cli)
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

const KNOWN_AGENTS: &str = "known_agents";

/// The fingerprint remembered for `addr` in the identity folder's `known_agents`.
fn known_agent(dir: &Path, addr: SocketAddr) -> anyhow::Result<Option<Fingerprint>> {
    let path = dir.join(KNOWN_AGENTS);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(None);
    };
    for (i, line) in text.lines().enumerate() {
        let mut fields = line.split_whitespace();
        let (Some(a), Some(f)) = (fields.next(), fields.next()) else {
            continue;
        };
        if a == addr.to_string() {
            let fingerprint = f.parse().map_err(|()| {
                anyhow::anyhow!("{}:{}: not a fingerprint: {f:?}", path.display(), i + 1)
            })?;
            return Ok(Some(fingerprint));
        }
    }
    Ok(None)
}

fn parse_strategy(text: Option<&str>) -> anyhow::Result<Option<Strategy>> {
    Ok(match text {
        None => None,
        Some("left") => Some(Strategy::WallFollowLeft),
        Some("right") => Some(Strategy::WallFollowRight),
        Some("frontier") => Some(Strategy::Frontier),
        Some("search") => Some(Strategy::Search),
        Some(other) => {
            anyhow::bail!("--autonomy {other:?}: expected search, left, right or frontier")
        }
    })
}

/// The operator's window, on the demo robot or the one at --connect.
fn window(cli: &Cli) -> anyhow::Result<()> {
    use station::app::StationApp;
    use station::review::{session, timeline::Timeline};
    use station::robot::{ROBOT_COLOURS, Robot};
    let strategy = parse_strategy(cli.autonomy.as_deref())?;
    if let Some(path) = &cli.open {
        let recorded = session::read(path)?;
        let timeline = Timeline::new(recorded);
        let (start, end) = timeline.span();
        println!(
            "{}: {} robots, {:.1} s, {} snapshots",
            path.display(),
            timeline.names().len(),
            end - start,
            timeline.snapshots()
        );
        if let Some(damage) = &timeline.damage {
            eprintln!(
                "warning: {}: the recording ends early: {damage}",
                path.display()
            );
        }
        let name = path.display().to_string();
        let screenshot = screenshot_plan(cli);
        let seek = start + cli.seek;
        return run_window(Box::new(move |cc| {
            let mut app = StationApp::review(cc.wgpu_render_state.as_ref(), timeline, &name);
            app.review_seek(seek);
            if let Some((path, after)) = screenshot {
                app.screenshot_after(path, after);
            }
            app
        }));
    }
    let mut links = Vec::new();
    let demo = if cli.demo {
        let (robot, link, config) = station::demo::start(
            &station::demo::DemoOptions {
                world: cli.world.clone(),
                seed: cli.seed,
                record: cli.agent_record.clone(),
                cameras: true,
            },
            &cli.name,
        )?;
        links.push((link, config));
        Some(robot)
    } else {
        None
    };
    for addr in &cli.connect {
        links.push(connect(cli, *addr)?);
    }
    if links.is_empty() {
        anyhow::bail!(
            "nothing to show: give --demo (a simulated robot), --connect ADDR --identity DIR, or \
             --open SESSION.mcap"
        );
    }
    let mut robots: Vec<Robot> = links
        .into_iter()
        .enumerate()
        .map(|(i, (link, config))| {
            Robot::reconnecting(link, config, ROBOT_COLOURS[i % ROBOT_COLOURS.len()])
        })
        .collect();
    if let Some(strategy) = strategy {
        for robot in &mut robots {
            robot.command(CommandBody::SetMode(Mode::Autonomy(strategy)));
        }
    }
    let recorder = match &cli.record {
        Some(path) => Some(session::SessionRecorder::create(path)?),
        None => None,
    };
    let screenshot = screenshot_plan(cli);
    let mut demo = demo;
    run_window(Box::new(move |cc| {
        let mut app = StationApp::new(cc.wgpu_render_state.as_ref(), robots);
        if let Some(d) = demo.take() {
            app.keep(Box::new(d));
        }
        if let Some(recorder) = recorder {
            app.record_to(recorder);
        }
        if let Some((path, after)) = screenshot {
            app.screenshot_after(path, after);
        }
        app
    }))
}

fn screenshot_plan(cli: &Cli) -> Option<(PathBuf, Duration)> {
    cli.screenshot
        .clone()
        .map(|path| (path, Duration::from_secs_f64(cli.after.max(0.0))))
}

type MakeApp = Box<dyn FnOnce(&eframe::CreationContext<'_>) -> station::app::StationApp>;

/// Opens the window on the app `make` builds, until it is closed.
fn run_window(make: MakeApp) -> anyhow::Result<()> {
    let error = std::sync::Arc::new(std::sync::Mutex::new(None));
    let error_out = error.clone();
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("Rescue station")
            .with_inner_size([1440.0, 860.0]),
        ..Default::default()
    };
    eframe::run_native(
        "rescue-station",
        options,
        Box::new(move |cc| {
            let app = make(cc);
            Ok(Box::new(ExitReporter {
                app,
                error: error_out,
            }))
        }),
    )
    .map_err(|e| anyhow::anyhow!("cannot open the window: {e}"))?;
    if let Some(e) = error.lock().unwrap_or_else(|e| e.into_inner()).take() {
        anyhow::bail!("{e}");
    }
    Ok(())
}

/// Passes a failed screenshot out of the window to the exit code.
struct ExitReporter {
    app: station::app::StationApp,
    error: std::sync::Arc<std::sync::Mutex<Option<String>>>,
}

impl eframe::App for ExitReporter {
    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        eframe::App::ui(&mut self.app, ui, frame);
        if let Some(e) = self.app.screenshot_error.take() {
            *self.error.lock().unwrap_or_else(|e| e.into_inner()) =
                Some(format!("screenshot: {e}"));
        }
    }

    fn on_exit(&mut self) {
        if let Err(e) = self.app.finish_recording() {
            *self.error.lock().unwrap_or_else(|e| e.into_inner()) = Some(e);
        }
    }
}

/// Connects to the robot at `addr` as the identity in --identity; gives the link and how to
/// make it again.
fn connect(cli: &Cli, addr: SocketAddr) -> anyhow::Result<(StationLink, ConnectConfig)> {
    let dir = cli
        .identity
        .as_ref()
        .ok_or_else(|| anyhow::anyhow!("--connect needs --identity DIR"))?;
    let identity = Identity::load(dir).map_err(|e| {
        anyhow::anyhow!(
            "{e}: make an identity with `station keygen {}`",
            dir.display()
        )
    })?;
    let pinned = match &cli.agent_fingerprint {
        Some(text) => Some(
            text.parse::<Fingerprint>()
                .map_err(|()| anyhow::anyhow!("--agent-fingerprint: not 64 hex digits"))?,
        ),
        None => known_agent(dir, addr)?,
    };
    let config = ConnectConfig {
        agent: addr,
        identity,
        name: cli.name.clone(),
        agent_pin: pinned,
        idle_timeout: agent::link::IDLE_TIMEOUT,
        connect_timeout: station::link::HANDSHAKE_TIMEOUT,
        holdings: proto::messages::Holdings::default(),
        protocol_version: proto::PROTOCOL_VERSION,
    };
    let link = match StationLink::connect(config.clone()) {
        Ok(link) => link,
        Err(e @ (ConnectError::Refused(_) | ConnectError::Incompatible(_))) => {
            anyhow::bail!("{e}")
        }
        Err(e) => return Err(e.into()),
    };
    if pinned.is_none() {
        use std::io::Write;
        let path = dir.join(KNOWN_AGENTS);
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)?;
        writeln!(file, "{addr} {}", link.agent_fingerprint)?;
        println!(
            "first contact with {addr}: remembered its certificate {} in {}",
            link.agent_fingerprint,
            path.display()
        );
    }
    println!("connected to robot \"{}\" at {addr}", link.robot_name);
    Ok((link, config))
}

fn headless(cli: &Cli) -> anyhow::Result<()> {
    let addr = match cli.connect.as_slice() {
        [addr] => *addr,
        [] => anyhow::bail!("--headless needs --connect ADDR"),
        _ => anyhow::bail!("--headless drives one robot: give --connect once"),
    };
    let segments = match &cli.teleop {
        Some(text) => Some(script::parse(text)?),
        None => None,
    };
    // Ctrl-C or TERM ends the run early with its figures written, as the duration's end does.
    let stop = agent::commands::interrupt::stop_on_interrupt()?;
    // A robot whose link is made again (every 2 s, saying what the station holds) when the
    // radio drops it, as the window's are: a long mission outlives its outages.
    let (link, config) = connect(cli, addr)?;
    let mut robot = Robot::reconnecting(link, config, ROBOT_COLOURS[0]);
    let start = Instant::now();
    let strategy = parse_strategy(cli.autonomy.as_deref())?;
    if let Some(strategy) = strategy
        && segments.is_none()
    {
        robot.command(CommandBody::SetMode(Mode::Autonomy(strategy)));
    }
    let mut driving = segments.is_some();
    // Renewed well within the agent's 250 ms deadman, often enough that a burst of loss does
    // not stop the robot (see TELEOP_PERIOD); a cut link stops it within the deadman.
    let teleop_period = station::link::TELEOP_PERIOD;
    let mut next_teleop = Instant::now();
    let mut segment = None;
    let mut was_live = true;
    while start.elapsed().as_secs_f64() < cli.duration && !stop.load(Ordering::Relaxed) {
        if let Some(segments) = &segments
            && driving
            && Instant::now() >= next_teleop
        {
            next_teleop += teleop_period;
            let now = script::at(segments, start.elapsed().as_secs_f64());
            let (linear, angular) = now.map_or((0.0, 0.0), |(_, s)| (s.linear, s.angular));
            if let Some((i, s)) = now
                && segment != Some(i)
            {
                segment = Some(i);
                if s.scan_here {
                    robot.command(CommandBody::ScanHere);
                }
                if s.estop {
                    robot.command(CommandBody::EStop);
                }
            }
            // Control and teleop mode are taken first, and again after a reconnection.
            robot.command(CommandBody::Teleop(Teleop { linear, angular }));
            if now.is_none() {
                let after = strategy.map_or(Mode::Stopped, Mode::Autonomy);
                robot.command(CommandBody::SetMode(after));
                driving = false;
            }
        }
        robot.pump(|_| {});
        let live = robot.is_live();
        if live != was_live {
            eprintln!("{}", robot.link_state());
            was_live = live;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let mirror = &robot.mirror;
    let mut report = mirror.report(start.elapsed().as_secs_f64());
    report.reconnections = robot.reconnections;
    let json = serde_json::to_string_pretty(&report)?;
    println!("{json}");
    if let Some(path) = &cli.stats {
        agent::files::write(path, &json)?;
    }
    Ok(())
}
