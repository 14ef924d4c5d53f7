//! One robot as the station holds it: its link, the mirror of what it said, and the few things
//! the station remembers about what it asked of it.

use crate::link::{ConnectConfig, StationLink};
use crate::render::tiles::TileTextures;
use crate::staleness::Stale;
use crate::state::Mirror;
use egui::Color32;
use proto::messages::{CommandBody, Mode};
use std::collections::VecDeque;
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Colours of robots, in the order they join: distinct on the dark map and on the floor.
pub const ROBOT_COLOURS: [Color32; 6] = [
    Color32::from_rgb(255, 140, 0),
    Color32::from_rgb(0, 190, 255),
    Color32::from_rgb(200, 90, 255),
    Color32::from_rgb(90, 220, 90),
    Color32::from_rgb(255, 90, 140),
    Color32::from_rgb(240, 220, 60),
];

/// Bytes received over a sliding window, for the top bar's bandwidth.
#[derive(Debug, Default)]
struct BandwidthMeter {
    samples: VecDeque<(Instant, u64)>,
}

const BANDWIDTH_WINDOW: Duration = Duration::from_secs(2);

impl BandwidthMeter {
    fn sample(&mut self, now: Instant, total: u64) {
        self.samples.push_back((now, total));
        while self
            .samples
            .front()
            .is_some_and(|(t, _)| now.duration_since(*t) > BANDWIDTH_WINDOW)
        {
            self.samples.pop_front();
        }
    }

    fn bytes_per_s(&self) -> f64 {
        match (self.samples.front(), self.samples.back()) {
            (Some((t0, b0)), Some((t1, b1))) if t1 > t0 => {
                (b1 - b0) as f64 / t1.duration_since(*t0).as_secs_f64()
            }
            _ => 0.0,
        }
    }
}

/// A robot: live over a link, or a mirror alone (a review, a test).
pub struct Robot {
    /// Its name, from its welcome.
    pub name: String,
    /// Its colour in every view.
    pub colour: Color32,
    /// What it told this station.
    pub mirror: Mirror,
    /// The map's tiles as textures.
    pub tiles: TileTextures,
    link: Option<StationLink>,
    closed: Option<String>,
    bandwidth: BandwidthMeter,
    /// The mode last asked for and not yet confirmed by the agent: a held teleop key asks for
    /// teleop once, not every frame.
    requested_mode: Option<Mode>,
    /// When control was last asked for: asked again only if the agent has not granted it
    /// within a second.
    control_requested: Option<Instant>,
    /// Commands sent (all kinds).
    pub commands_sent: u64,
    /// How to reach the robot again when the link drops.
    reconnect: Option<ConnectConfig>,
    /// A reconnection under way, and when the last one started.
    attempt: Option<mpsc::Receiver<Result<StationLink, String>>>,
    last_attempt: Option<Instant>,
    /// Why the last reconnection failed.
    reconnect_error: Option<String>,
    /// Links made again after a loss.
    pub reconnections: u64,
}

/// Seconds between tries to reach a robot whose link dropped.
const RECONNECT_PERIOD: Duration = Duration::from_secs(2);

impl Robot {
    /// A robot over a live link.
    pub fn live(link: StationLink, colour: Color32) -> Self {
        Self {
            name: link.robot_name.clone(),
            link: Some(link),
            ..Self::offline("robot", Mirror::default(), colour)
        }
    }

    /// A robot known only by its mirror.
    pub fn offline(name: &str, mirror: Mirror, colour: Color32) -> Self {
        Self {
            name: name.to_string(),
            colour,
            mirror,
            tiles: TileTextures::default(),
            link: None,
            closed: None,
            bandwidth: BandwidthMeter::default(),
            requested_mode: None,
            control_requested: None,
            commands_sent: 0,
            reconnect: None,
            attempt: None,
            last_attempt: None,
            reconnect_error: None,
            reconnections: 0,
        }
    }

    /// A robot over a live link that is made again, with what the station holds (so only the
    /// rest is sent), whenever it drops.
    pub fn reconnecting(link: StationLink, config: ConnectConfig, colour: Color32) -> Self {
        let pinned = Some(link.agent_fingerprint);
        Self {
            reconnect: Some(ConnectConfig {
                agent_pin: pinned,
                ..config
            }),
            ..Self::live(link, colour)
        }
    }

    /// Tries to reach the robot again while its link is down, one try at a time on a thread of
    /// its own (a try may take the connect timeout); takes a new link when one is made.
    fn keep_linked(&mut self) {
        let Some(config) = &self.reconnect else {
            return;
        };
        if let Some(attempt) = &self.attempt {
            match attempt.try_recv() {
                Ok(Ok(link)) => {
                    self.link = Some(link);
                    self.closed = None;
                    self.reconnect_error = None;
                    self.requested_mode = None;
                    self.control_requested = None;
                    self.reconnections += 1;
                    self.attempt = None;
                }
                Ok(Err(e)) => {
                    self.reconnect_error = Some(e);
                    self.attempt = None;
                }
                Err(mpsc::TryRecvError::Empty) => {}
                Err(mpsc::TryRecvError::Disconnected) => self.attempt = None,
            }
            return;
        }
        if self.closed.is_none()
            || self
                .last_attempt
                .is_some_and(|t| t.elapsed() < RECONNECT_PERIOD)
        {
            return;
        }
        let config = ConnectConfig {
            holdings: self.mirror.holdings(),
            ..config.clone()
        };
        let (tx, rx) = mpsc::channel();
        let started = std::thread::Builder::new()
            .name("reconnect".into())
            .spawn(move || {
                let _ = tx.send(StationLink::connect(config).map_err(|e| e.to_string()));
            });
        if started.is_ok() {
            self.attempt = Some(rx);
            self.last_attempt = Some(Instant::now());
        }
    }

    /// Drops the link as if it were lost (for tests of what follows).
    pub fn drop_link(&self, reason: &str) {
        if let Some(link) = &self.link {
            link.close(reason);
        }
    }

    /// Takes in what arrived on the link, handing each message to `record` first.
    pub fn pump(&mut self, mut record: impl FnMut(&proto::messages::AgentMessage)) {
        self.keep_linked();
        let Some(link) = &mut self.link else {
            return;
        };
        for incoming in link.receive() {
            record(&incoming.message);
            self.mirror
                .apply(incoming.message, incoming.bytes, incoming.wall_time);
        }
        if self.closed.is_none()
            && let Some(reason) = link.closed()
        {
            self.closed = Some(reason);
        }
        let total = self.mirror.stats.bytes.values().sum();
        self.bandwidth.sample(Instant::now(), total);
        if let (Some(asked), Some(control)) = (self.requested_mode, &self.mirror.control)
            && control.mode == asked
        {
            self.requested_mode = None;
        }
    }

    /// How the link stands, in words.
    pub fn link_state(&self) -> String {
        match (&self.link, &self.closed) {
            (None, _) => "offline".into(),
            (Some(_), Some(reason)) => match (&self.reconnect, &self.reconnect_error) {
                (Some(_), Some(e)) => format!("link lost ({reason}); reconnecting: {e}"),
                (Some(_), None) => format!("link lost ({reason}); reconnecting"),
                (None, _) => format!("link lost: {reason}"),
            },
            (Some(_), None) => "connected".into(),
        }
    }

    /// What of it is out of date at `now` (s since the UNIX epoch), worst first; nothing for a
    /// robot that never had a link (a review, a mirror alone), whose times are not this clock's.
    pub fn staleness(&self, now: f64) -> Vec<Stale> {
        if self.link.is_none() {
            return Vec::new();
        }
        crate::staleness::assess(&self.mirror.heard, now)
    }

    /// Whether commands can reach it.
    pub fn is_live(&self) -> bool {
        self.link.is_some() && self.closed.is_none()
    }

    /// Bytes per second received lately.
    pub fn bandwidth(&self) -> f64 {
        self.bandwidth.bytes_per_s()
    }

    /// Median latency of the latest poses (ms).
    pub fn latency_ms(&self) -> Option<f64> {
        self.mirror.stats.pose_latency.recent_median()
    }

    /// Whether this station holds control.
    pub fn we_control(&self) -> bool {
        self.mirror.control.as_ref().is_some_and(|c| c.you_control)
    }

    /// The mode in force, as the agent last said.
    pub fn mode(&self) -> Option<Mode> {
        self.mirror.control.as_ref().map(|c| c.mode)
    }

    /// Whether the robot has a base to drive (until it has said, it is taken to have one).
    pub fn has_base(&self) -> bool {
        self.mirror.control.as_ref().is_none_or(|c| c.has_base)
    }

    /// Sends a command as it is.
    fn send_raw(&mut self, body: CommandBody) -> bool {
        let Some(link) = &mut self.link else {
            return false;
        };
        if self.closed.is_some() {
            return false;
        }
        link.send(body);
        self.commands_sent += 1;
        true
    }

    /// Sends a command, taking control first when it needs control, and switching to teleop
    /// first for a teleop command: the operator's hand on the keys overrides autonomy.
    pub fn command(&mut self, body: CommandBody) -> bool {
        let needs_control = matches!(
            body,
            CommandBody::SetMode(_)
                | CommandBody::Teleop(_)
                | CommandBody::ReleaseEStop
                | CommandBody::ScanHere
        );
        if needs_control
            && !self.we_control()
            && self
                .control_requested
                .is_none_or(|t| t.elapsed() > Duration::from_secs(1))
        {
            self.control_requested = Some(Instant::now());
            self.send_raw(CommandBody::TakeControl);
        }
        if let CommandBody::SetMode(mode) = body {
            self.requested_mode = Some(mode);
        }
        if matches!(body, CommandBody::Teleop(_))
            && self.mode() != Some(Mode::Teleop)
            && self.requested_mode != Some(Mode::Teleop)
        {
            // Stopped or exploring: the operator's hand on the keys takes over.
            self.requested_mode = Some(Mode::Teleop);
            self.send_raw(CommandBody::SetMode(Mode::Teleop));
        }
        self.send_raw(body)
    }
}
