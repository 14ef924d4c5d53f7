//! The station's command line. Today it runs headless: it connects, mirrors the robot, can drive
//! it from a teleop script, and reports the link's figures.

use clap::{Parser, Subcommand};
use proto::identity::{Fingerprint, Identity};
use proto::messages::{CommandBody, Mode, Strategy, Teleop};
use station::link::{ConnectConfig, ConnectError, StationLink};
use station::script;
use station::state::Mirror;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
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
    /// Run without a window (the only mode so far).
    #[arg(long)]
    headless: bool,
    /// The agent's address.
    #[arg(long)]
    connect: Option<SocketAddr>,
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
    /// Seconds to stay connected.
    #[arg(long, default_value_t = 30.0)]
    duration: f64,
    /// Write the link's figures here (JSON).
    #[arg(long)]
    stats: Option<PathBuf>,
    /// Take control and drive: "LINEAR ANGULAR DURATIONs; ..."; a segment "scan [DURATIONs]" asks
    /// for a keyframe and stands.
    #[arg(long)]
    teleop: Option<String>,
    /// Take control and let the robot explore on its own: left or right (wall following), or
    /// frontier. With --teleop, the script drives first and autonomy takes over after it.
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
    if !cli.headless {
        eprintln!("error: the station's window is not built yet; run with --headless (see README)");
        return ExitCode::from(2);
    }
    match headless(&cli) {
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

fn headless(cli: &Cli) -> anyhow::Result<()> {
    let addr = cli
        .connect
        .ok_or_else(|| anyhow::anyhow!("--headless needs --connect ADDR"))?;
    let dir = cli
        .identity
        .as_ref()
        .ok_or_else(|| anyhow::anyhow!("--headless needs --identity DIR"))?;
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
    let segments = match &cli.teleop {
        Some(text) => Some(script::parse(text)?),
        None => None,
    };
    let mut link = match StationLink::connect(ConnectConfig {
        agent: addr,
        identity,
        name: cli.name.clone(),
        agent_pin: pinned,
        idle_timeout: 3.0,
        connect_timeout: 5.0,
        holdings: proto::messages::Holdings::default(),
        protocol_version: proto::PROTOCOL_VERSION,
    }) {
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
    let mut mirror = Mirror::default();
    let start = Instant::now();
    if segments.is_some() {
        link.send(CommandBody::TakeControl);
        link.send(CommandBody::SetMode(Mode::Teleop));
    }
    let strategy = match cli.autonomy.as_deref() {
        None => None,
        Some("left") => Some(Strategy::WallFollowLeft),
        Some("right") => Some(Strategy::WallFollowRight),
        Some("frontier") => Some(Strategy::Frontier),
        Some(other) => anyhow::bail!("--autonomy {other:?}: expected left, right or frontier"),
    };
    if let Some(strategy) = strategy
        && segments.is_none()
    {
        link.send(CommandBody::TakeControl);
        link.send(CommandBody::SetMode(Mode::Autonomy(strategy)));
    }
    let mut driving = segments.is_some();
    // Renewed well within the agent's 300 ms deadman.
    let teleop_period = Duration::from_millis(100);
    let mut next_teleop = Instant::now();
    let mut segment = None;
    while start.elapsed().as_secs_f64() < cli.duration {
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
                    link.send(CommandBody::ScanHere);
                }
            }
            link.send(CommandBody::Teleop(Teleop { linear, angular }));
            if now.is_none() {
                let after = strategy.map_or(Mode::Stopped, Mode::Autonomy);
                link.send(CommandBody::SetMode(after));
                driving = false;
            }
        }
        if let Some(incoming) = link.receive_timeout(Duration::from_millis(10)) {
            mirror.apply(incoming.message, incoming.bytes, incoming.wall_time);
        }
        for incoming in link.receive() {
            mirror.apply(incoming.message, incoming.bytes, incoming.wall_time);
        }
        if let Some(reason) = link.closed() {
            eprintln!("link closed: {reason}");
            break;
        }
    }
    let report = mirror.report(start.elapsed().as_secs_f64());
    let json = serde_json::to_string_pretty(&report)?;
    println!("{json}");
    if let Some(path) = &cli.stats {
        std::fs::write(path, &json)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    }
    Ok(())
}
