//! `station bench-radio`: the operator's figures through each radio profile, one after another,
//! in one table. For each: the demo's robot (the one loop on the simulator at the wall clock's
//! pace, cameras on) behind the relay, a station that drives it by teleop at 40 Hz, presses the
//! e-stop every few seconds (timed from the press to the robot's motors at zero, on the robot's
//! own steps), asks for a keyframe, then stops and waits for its map to equal the agent's.
//! Under `outage` the link is cut for 30 s while it drives: the station reconnects by itself
//! and the figures say how long until it holds the agent's map again.

use super::channel::ChannelConfig;
use crate::demo::DemoRobot;
use crate::link::{ConnectConfig, StationLink};
use crate::state::{Mirror, quantile};
use agent::control::Hold;
use proto::messages::{CommandBody, Mode, Teleop};
use std::time::{Duration, Instant};

/// What `station bench-radio` was asked.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchRadioOptions {
    /// The profiles, in order (comma-separated).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "good,edge,behind-concrete,outage"
    )]
    pub profiles: Vec<String>,
    /// Seconds of driving per profile.
    #[arg(long, default_value_t = 60.0)]
    pub seconds: f64,
    /// E-stop presses while driving, spread over it.
    #[arg(long, default_value_t = 12)]
    pub presses: usize,
    /// Seed of the radio's chance.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The robot's world.
    #[arg(long, default_value = "arena")]
    pub world: String,
    /// Teleop commands a second (the station's own rate: `station::link::TELEOP_PERIOD`).
    #[arg(long, default_value_t = 1.0 / crate::link::TELEOP_PERIOD.as_secs_f64())]
    pub teleop_hz: f64,
}

/// One profile's figures.
#[derive(Clone, Debug, Default)]
pub struct RadioFigures {
    /// The profile.
    pub profile: String,
    /// Press to motors at zero (s), each press that got there.
    pub estop: Vec<f64>,
    /// Presses that never got there in 10 s (the link was down).
    pub estop_unreached: usize,
    /// Times the robot held for the deadman while the operator was driving, per minute.
    pub interruptions_per_minute: f64,
    /// Pose latency p50 and p99 (ms).
    pub pose_latency_ms: (Option<f64>, Option<f64>),
    /// Poses a second.
    pub pose_rate_hz: f64,
    /// Scan-here to its keyframe whole at the station (s), if it came.
    pub keyframe_after: Option<f64>,
    /// Driving stopped to the station's map equal to the agent's (s), if it came.
    pub map_equal_after: Option<f64>,
    /// Bytes a second from the agent, all lanes.
    pub bytes_per_s: f64,
    /// Reconnections the station made.
    pub reconnections: u64,
    /// The radio's queue wait p99 towards the station (s).
    pub queue_wait_p99: f64,
    /// The radio's own transit p99 towards the station (s): what a pose cannot beat.
    pub transit_p99: f64,
}

/// Runs every profile asked and prints the table.
pub fn run(options: &BenchRadioOptions) -> anyhow::Result<()> {
    let mut rows = Vec::new();
    for name in &options.profiles {
        let (outage_at, outage) = (options.seconds / 4.0, 30.0);
        let profile = super::profile(name, outage_at, outage).ok_or_else(|| {
            anyhow::anyhow!(
                "no radio profile {name:?}: one of {}",
                super::PROFILES.join(", ")
            )
        })?;
        eprintln!("radio '{name}': {:.0} s of driving...", options.seconds);
        let figures = bench_profile(name, &profile.channel, options)?;
        print_row(&figures);
        rows.push(figures);
    }
    println!();
    println!(
        "| profile | e-stop p50 / p99 / worst (ms) | driving interrupted (/min) | pose p50 / p99 (ms) | pose Hz | keyframe after (s) | map equal after stop (s) | kB/s | reconnections | radio queue p99 (ms) | radio transit p99 (ms) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for f in &rows {
        print_row(f);
    }
    Ok(())
}

fn print_row(f: &RadioFigures) {
    let ms = |v: Option<f64>| v.map_or("–".into(), |v| format!("{v:.0}"));
    let s = |v: Option<f64>| v.map_or("never".into(), |v| format!("{v:.1}"));
    let worst = f
        .estop
        .iter()
        .copied()
        .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v))));
    println!(
        "| {} | {} / {} / {} of {}{} | {:.1} | {} / {} | {:.1} | {} | {} | {:.1} | {} | {:.0} | {:.0} |",
        f.profile,
        ms(quantile(&f.estop, 0.5).map(|v| v * 1e3)),
        ms(quantile(&f.estop, 0.99).map(|v| v * 1e3)),
        ms(worst.map(|v| v * 1e3)),
        f.estop.len(),
        if f.estop_unreached > 0 {
            format!(" ({} in the outage never)", f.estop_unreached)
        } else {
            String::new()
        },
        f.interruptions_per_minute,
        ms(f.pose_latency_ms.0),
        ms(f.pose_latency_ms.1),
        f.pose_rate_hz,
        s(f.keyframe_after),
        s(f.map_equal_after),
        f.bytes_per_s / 1e3,
        f.reconnections,
        f.queue_wait_p99 * 1e3,
        f.transit_p99 * 1e3
    );
}

/// The station's side: its link (made again when lost) and mirror.
struct Operator {
    link: StationLink,
    config: ConnectConfig,
    mirror: Mirror,
    reconnections: u64,
    connected_for: f64,
    since: Instant,
}

impl Operator {
    /// Takes in what arrived; reconnects (with what it holds) when the link is gone.
    fn gather(&mut self, time: Duration) {
        let until = Instant::now() + time;
        loop {
            let left = until.saturating_duration_since(Instant::now());
            if let Some(m) = self
                .link
                .receive_timeout(left.min(Duration::from_millis(5)))
            {
                self.mirror.apply(m.message, m.bytes, m.wall_time);
            }
            if self.link.closed().is_some() {
                self.reconnect();
            }
            if Instant::now() >= until {
                return;
            }
        }
    }

    fn reconnect(&mut self) {
        if let Some(reason) = self.link.closed()
            && self.since.elapsed() > Duration::from_millis(100)
        {
            eprintln!("  link lost ({reason}): reconnecting");
        }
        let mut config = self.config.clone();
        config.holdings = self.mirror.holdings();
        if let Ok(link) = StationLink::connect(config) {
            self.connected_for += self.since.elapsed().as_secs_f64();
            self.since = Instant::now();
            self.link = link;
            self.reconnections += 1;
            // Control is the operator's again, as a station's operator would take it.
            self.link.send(CommandBody::TakeControl);
            self.link.send(CommandBody::SetMode(Mode::Teleop));
        }
    }

    /// Takes control in teleop, however many tries the radio takes.
    fn take_teleop(&mut self, give_up: Duration) -> anyhow::Result<()> {
        let start = Instant::now();
        while !self
            .mirror
            .control
            .as_ref()
            .is_some_and(|c| c.you_control && c.mode == Mode::Teleop && !c.estop_latched)
        {
            if start.elapsed() > give_up {
                anyhow::bail!("no control of the robot through the radio in {give_up:?}");
            }
            if self
                .mirror
                .control
                .as_ref()
                .is_some_and(|c| c.estop_latched)
            {
                self.link.send(CommandBody::ReleaseEStop);
            }
            self.link.send(CommandBody::TakeControl);
            self.link.send(CommandBody::SetMode(Mode::Teleop));
            self.gather(Duration::from_millis(300));
        }
        Ok(())
    }
}

/// Teleop: forward, then a turn, over and over (the arena's walls keep it in; the
/// safety layer stops it short of them).
fn teleop_at(t: f64) -> Teleop {
    if t % 8.0 < 5.0 {
        Teleop {
            linear: 0.3,
            angular: 0.0,
        }
    } else {
        Teleop {
            linear: 0.0,
            angular: 0.8,
        }
    }
}

fn bench_profile(
    name: &str,
    channel: &ChannelConfig,
    options: &BenchRadioOptions,
) -> anyhow::Result<RadioFigures> {
    // Taken apart field by field: what is left (the relay's runtime) lives to the end.
    let radio = super::demo_behind(&options.world, channel, options.seed)?;
    let (robot, link, config, relay) = (radio.robot, radio.link, radio.config, radio.relay);
    let mut op = Operator {
        link,
        config,
        mirror: Mirror::default(),
        reconnections: 0,
        connected_for: 0.0,
        since: Instant::now(),
    };
    op.take_teleop(Duration::from_secs(120))?;
    let mut figures = RadioFigures {
        profile: name.to_string(),
        ..RadioFigures::default()
    };
    let started = Instant::now();
    let press_every = options.seconds / (options.presses + 1) as f64;
    let mut next_press = press_every;
    let mut interruptions = 0u64;
    // Held since the robot last drove: an interruption is a hold after driving, not the
    // moments before the first teleop reaches it after an e-stop's release.
    let mut was_held = true;
    let mut driving_seconds = 0.0;
    let mut scan_asked: Option<(Instant, u64)> = None;
    let teleop_period = Duration::from_secs_f64(1.0 / options.teleop_hz.clamp(1.0, 200.0));
    while started.elapsed().as_secs_f64() < options.seconds {
        let t = started.elapsed().as_secs_f64();
        if t >= next_press {
            next_press += press_every;
            match press_estop(&mut op, &robot, teleop_period) {
                Some(took) => figures.estop.push(took),
                None => figures.estop_unreached += 1,
            }
            // The station told of the latch (else it would take the state before the press for
            // the state after), then released, and back to driving.
            let told = Instant::now();
            while !op.mirror.control.as_ref().is_some_and(|c| c.estop_latched)
                && told.elapsed() < Duration::from_secs(60)
            {
                op.gather(Duration::from_millis(50));
            }
            op.take_teleop(Duration::from_secs(120))?;
            was_held = true;
            continue;
        }
        if scan_asked.is_none() && t >= options.seconds / 2.0 {
            op.link.send(CommandBody::ScanHere);
            scan_asked = Some((Instant::now(), op.mirror.stats.keyframes));
        }
        if let Some((asked, before)) = scan_asked
            && figures.keyframe_after.is_none()
            && op.mirror.stats.keyframes > before
        {
            figures.keyframe_after = Some(asked.elapsed().as_secs_f64());
        }
        op.link.send(CommandBody::Teleop(teleop_at(t)));
        op.gather(teleop_period);
        driving_seconds += teleop_period.as_secs_f64();
        let held = robot
            .latest_step()
            .is_some_and(|s| matches!(s.hold, Some(Hold::Deadman)));
        if held && !was_held {
            interruptions += 1;
        }
        was_held = held;
    }
    figures.interruptions_per_minute = interruptions as f64 / (driving_seconds / 60.0).max(1e-9);
    // Stop, and wait for the map.
    let stopped = Instant::now();
    while stopped.elapsed() < Duration::from_secs(90) {
        op.link.send(CommandBody::SetMode(Mode::Stopped));
        op.gather(Duration::from_millis(500));
        if let Some((asked, before)) = scan_asked
            && figures.keyframe_after.is_none()
            && op.mirror.stats.keyframes > before
        {
            figures.keyframe_after = Some(asked.elapsed().as_secs_f64());
        }
        if op.mirror.map_equal() == Some(true) && figures.map_equal_after.is_none() {
            figures.map_equal_after = Some(stopped.elapsed().as_secs_f64());
        }
        if figures.map_equal_after.is_some()
            && (scan_asked.is_none() || figures.keyframe_after.is_some())
        {
            break;
        }
    }
    let connected = op.connected_for + op.since.elapsed().as_secs_f64();
    let report = op.mirror.report(connected);
    figures.pose_latency_ms = (report.pose_latency_p50_ms, report.pose_latency_p99_ms);
    figures.pose_rate_hz = report.pose_rate_hz;
    figures.bytes_per_s = report.bytes_per_s.values().sum();
    figures.reconnections = op.reconnections;
    figures.queue_wait_p99 = relay.stats().down.queue_wait(0.99);
    figures.transit_p99 = relay.stats().down.transit(0.99);
    Ok(figures)
}

/// Presses the e-stop while driving and times it to the robot's motors at zero (s, by the wall
/// clock, polled every millisecond); `None` if it never got there in 10 s (the link down).
fn press_estop(op: &mut Operator, robot: &DemoRobot, teleop_period: Duration) -> Option<f64> {
    let pressed = Instant::now();
    op.link.send(CommandBody::EStop);
    let mut next_teleop = pressed + teleop_period;
    while pressed.elapsed() < Duration::from_secs(10) {
        if robot
            .latest_step()
            .is_some_and(|s| s.hold == Some(Hold::EStop) && s.commanded.linear == 0.0)
        {
            return Some(pressed.elapsed().as_secs_f64());
        }
        // The operator's hand stays on the stick.
        if Instant::now() >= next_teleop {
            next_teleop += teleop_period;
            op.link.send(CommandBody::Teleop(Teleop {
                linear: 0.3,
                angular: 0.0,
            }));
        }
        op.gather(Duration::from_millis(1));
    }
    eprintln!(
        "  an e-stop did not reach the motors in 10 s: the robot's last step {:?}, the link {}",
        robot.latest_step().map(|s| (s.time, s.hold, s.commanded)),
        op.link
            .closed()
            .map_or("open".to_string(), |why| format!("closed ({why})"))
    );
    None
}
