//! The stations as the loop sees them: the link (or none, or a recording's link events), what
//! the robot keeps for them (map tiles, landmarks, keyframes, planes, and who holds what) and
//! how each is published: small state at once, bulky data as each station's queue has room.

use super::keyframes::{KeyframeStore, PlaneStore};
use super::landmarks::LandmarkStore;
use super::motion::decide;
use crate::control::arbiter::{Arbiter, StationId};
use crate::link::map_sync::MapSync;
use crate::link::{Link, LinkEvent};
use crate::slam::grid::TILE;
use proto::messages::{
    Ack, AckResult, AgentMessage, CommandBody, ControlState, Event, MapInfo, PlaneSet, Severity,
};

/// The stations the robot serves.
pub trait Stations {
    /// What happened on the link since the last call.
    fn poll(&self) -> Vec<LinkEvent>;
    /// The stations connected, with their names.
    fn stations(&self) -> Vec<(StationId, String)>;
    /// Sends to one station (small state: never dropped).
    fn send(&self, station: StationId, message: &AgentMessage);
    /// Sends to every station.
    fn broadcast(&self, message: &AgentMessage);
    /// Offers bulky data to one station; false when its queue has no room.
    fn offer(&self, station: StationId, message: &AgentMessage) -> bool;
}

impl Stations for Link {
    fn poll(&self) -> Vec<LinkEvent> {
        Link::poll(self)
    }
    fn stations(&self) -> Vec<(StationId, String)> {
        Link::stations(self)
    }
    fn send(&self, station: StationId, message: &AgentMessage) {
        Link::send(self, station, message);
    }
    fn broadcast(&self, message: &AgentMessage) {
        Link::broadcast(self, message);
    }
    fn offer(&self, station: StationId, message: &AgentMessage) -> bool {
        Link::offer(self, station, message)
    }
}

/// No stations: a robot let loose without a link (`agent explore`).
pub struct NoStations;

impl Stations for NoStations {
    fn poll(&self) -> Vec<LinkEvent> {
        Vec::new()
    }
    fn stations(&self) -> Vec<(StationId, String)> {
        Vec::new()
    }
    fn send(&self, _station: StationId, _message: &AgentMessage) {}
    fn broadcast(&self, _message: &AgentMessage) {}
    fn offer(&self, _station: StationId, _message: &AgentMessage) -> bool {
        false
    }
}

/// The control state as one station should see it.
pub(super) fn control_state(arbiter: &Arbiter, station: StationId) -> AgentMessage {
    AgentMessage::Control(ControlState {
        controller: arbiter.controller().map(|(_, name)| name.to_string()),
        you_control: arbiter.controller().is_some_and(|(id, _)| id == station),
        estop_latched: arbiter.estop_latched(),
        mode: arbiter.mode(),
        has_base: arbiter.has_base(),
    })
}

pub(super) fn publish_control(link: &dyn Stations, arbiter: &Arbiter) {
    for (station, _) in link.stations() {
        link.send(station, &control_state(arbiter, station));
    }
}

/// What the robot keeps for the stations: map tiles, landmarks, keyframes, and who holds what.
#[derive(Default)]
pub struct Stores {
    /// Map tiles.
    pub map: MapSync,
    /// Landmarks.
    pub landmarks: LandmarkStore,
    /// Keyframes.
    pub keyframes: KeyframeStore,
    /// Planes cut from them.
    pub planes: PlaneStore,
    /// When each station was last told a teleop of its was refused.
    pub teleop_refusal_told: std::collections::HashMap<StationId, f64>,
}

/// A station is told again that its teleop is refused after this long (s): teleop comes 40
/// times a second, and a refusal answered each time would be 40 reliable messages a second
/// on the control stream, through the same radio as everything else.
const TELEOP_REFUSAL_PERIOD: f64 = 1.0;

impl Stores {
    /// A station joined or resynced holding `holdings`: it is due what it lacks. Landmarks and
    /// keyframe poses go now; tiles and keyframes as its queues take them.
    fn joined(
        &mut self,
        link: &dyn Stations,
        station: StationId,
        holdings: &proto::messages::Holdings,
    ) {
        self.map.joined(station, holdings);
        for news in self.landmarks.due(&holdings.landmarks) {
            link.send(station, &news);
        }
        if let Some(poses) = self.keyframes.joined(station, &holdings.keyframes) {
            link.send(station, &poses);
        }
        self.planes.joined(station);
    }
}

/// Sends autonomy's state: the small state on the control stream; the path and the overlay,
/// which the next round replaces, only where the map queue has room.
pub(super) fn publish_autonomy(link: &dyn Stations, message: &AgentMessage) {
    match message.lane() {
        proto::messages::Lane::Map => {
            for (station, _) in link.stations() {
                link.offer(station, message);
            }
        }
        _ => link.broadcast(message),
    }
}

/// Offers each station the plane sets it lacks in their latest form, as far as its map queue
/// has room.
pub(super) fn offer_planes(link: &dyn Stations, store: &mut PlaneStore) {
    if store.is_empty() {
        return;
    }
    for (station, _) in link.stations() {
        let due: Vec<(u64, PlaneSet)> = store
            .due(station)
            .into_iter()
            .map(|(revision, set)| (revision, set.clone()))
            .collect();
        for (revision, set) in due {
            let keyframe = set.keyframe;
            if !link.offer(station, &AgentMessage::Planes(set)) {
                break;
            }
            store.sent(station, keyframe, revision);
        }
    }
}

/// Offers each station the keyframes it lacks, as far as its queue has room.
pub(super) fn offer_keyframes(link: &dyn Stations, store: &mut KeyframeStore) {
    if store.is_empty() {
        return;
    }
    for (station, _) in link.stations() {
        let due: Vec<_> = store.due(station).into_iter().cloned().collect();
        for k in due {
            let id = k.header.id;
            if !link.offer(station, &AgentMessage::Keyframe(Box::new(k))) {
                break;
            }
            store.sent(station, id);
        }
    }
}

/// Sends each station the tiles it lacks, then the map's hash; returns the tiles sent.
pub(super) fn publish_map(link: &dyn Stations, sync: &mut MapSync, resolution: f64) -> u64 {
    let mut sent = 0;
    let info = AgentMessage::MapInfo(MapInfo {
        resolution,
        tile_side: TILE as u32,
        tiles: sync.tiles() as u32,
        map_hash: sync.map_hash(),
    });
    for (station, _) in link.stations() {
        let due: Vec<_> = sync.due(station).into_iter().cloned().collect();
        let mut complete = true;
        for tile in due {
            let (key, hash) = (tile.key, tile.hash);
            if link.offer(station, &AgentMessage::MapTile(tile)) {
                sync.sent(station, key, hash);
                sent += 1;
            } else {
                // Queue full: the rest go next round.
                complete = false;
                break;
            }
        }
        if complete {
            link.offer(station, &info);
        }
    }
    sent
}

/// Says once that the reconstruction stage stopped: keyframes go on, unrefined and without
/// planes; nothing that moves the robot depends on it.
pub(super) fn reconstruction_lost(link: &dyn Stations, said: &mut bool, now: f64) {
    if !*said {
        *said = true;
        link.broadcast(&AgentMessage::Event(Event {
            stamp: now,
            severity: Severity::Error,
            text: "the reconstruction stage stopped: keyframes are no longer refined or cut into planes".into(),
        }));
    }
}

/// Handles one link event; returns the time of an accepted "scan here".
pub(super) fn handle_link_event(
    link: &dyn Stations,
    arbiter: &mut Arbiter,
    stores: &mut Stores,
    event: LinkEvent,
    now: f64,
    report: &mut super::LoopReport,
) -> Option<f64> {
    let mut scan = None;
    match event {
        LinkEvent::Connected {
            station, holdings, ..
        } => {
            link.send(station, &control_state(arbiter, station));
            stores.joined(link, station, &holdings);
        }
        LinkEvent::Resync { station, holdings } => stores.joined(link, station, &holdings),
        LinkEvent::Disconnected { station } => {
            stores.teleop_refusal_told.remove(&station);
            stores.map.left(station);
            stores.keyframes.left(station);
            stores.planes.left(station);
            let controlled = arbiter.controller().is_some_and(|(id, _)| id == station);
            arbiter.disconnected(station);
            if controlled {
                publish_control(link, arbiter);
            }
        }
        LinkEvent::Command {
            station,
            name,
            command,
        } => {
            report.commands += 1;
            report.last_command = Some(now);
            let (result, news) = decide(
                arbiter,
                &mut stores.landmarks,
                station,
                &name,
                now,
                &command,
            );
            if command.body == CommandBody::ScanHere && result == AckResult::Done {
                scan = Some(now);
            }
            if let Some(news) = news {
                link.broadcast(&news);
            }
            let teleop = matches!(command.body, CommandBody::Teleop(_));
            // A teleop that is taken needs no answer (the robot moving is one; it is superseded
            // in 25 ms); one refused is said once a second.
            let answer = match (&result, teleop) {
                (_, false) => true,
                (AckResult::Done, true) => false,
                (_, true) => stores
                    .teleop_refusal_told
                    .get(&station)
                    .is_none_or(|told| !(*told..*told + TELEOP_REFUSAL_PERIOD).contains(&now)),
            };
            if answer {
                if teleop {
                    stores.teleop_refusal_told.insert(station, now);
                }
                link.send(
                    station,
                    &AgentMessage::Ack(Ack {
                        seq: command.seq,
                        result,
                    }),
                );
            }
            if !teleop {
                publish_control(link, arbiter);
            }
        }
    }
    scan
}
