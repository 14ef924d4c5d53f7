//! The QUIC server.

use super::LinkEvent;
use super::pacing::{self, Budget};
use crate::control::arbiter::StationId;
use proto::codec::{self, StreamError};
use proto::handshake::{self, Hello, HelloPrefix, HelloReply, PROTOCOL_VERSION};
use proto::identity::{Fingerprint, Identity};
use proto::messages::{AgentMessage, Lane, StationMessage};
use proto::tls::{AuthorizedStations, server_config};
use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Messages queued for one station's control stream before it counts as too slow to keep.
const CONTROL_QUEUE: usize = 4096;

/// Map messages queued for one station. When full, tiles wait in the map sync (they are sent in
/// a later round, newest version only): nothing is lost, memory stays bounded.
const MAP_QUEUE: usize = 256;

/// How the server listens and whom it lets in.
#[derive(Clone, Debug)]
pub struct LinkConfig {
    /// Address to listen on.
    pub listen: SocketAddr,
    /// The agent's identity.
    pub identity: Identity,
    /// The authorised-stations file (one fingerprint per line).
    pub authorized: PathBuf,
    /// The robot's name, told to stations.
    pub robot_name: String,
    /// A link silent this long is gone (s); keep-alives go at a quarter of it.
    pub idle_timeout: f64,
}

/// What can stop the server from starting.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The TLS configuration is unusable (a bad key, say).
    #[error("TLS: {0}")]
    Tls(#[from] rustls::Error),
    /// QUIC refused the TLS configuration.
    #[error("QUIC: {0}")]
    Quic(String),
    /// The address cannot be bound.
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// Why.
        source: std::io::Error,
    },
    /// The authorised-stations file cannot be read.
    #[error(transparent)]
    Authorized(#[from] proto::identity::IdentityError),
}

struct StationLink {
    name: String,
    connection: quinn::Connection,
    control: tokio::sync::mpsc::Sender<AgentMessage>,
    map: tokio::sync::mpsc::Sender<AgentMessage>,
    landmarks: tokio::sync::mpsc::Sender<AgentMessage>,
    keyframes: tokio::sync::mpsc::Sender<AgentMessage>,
}

type Stations = Arc<Mutex<HashMap<StationId, StationLink>>>;

/// The running server. Dropping it closes every connection.
pub struct Link {
    runtime: Option<tokio::runtime::Runtime>,
    endpoint: quinn::Endpoint,
    events: Mutex<mpsc::Receiver<LinkEvent>>,
    stations: Stations,
    local_addr: SocketAddr,
}

fn lock(stations: &Stations) -> std::sync::MutexGuard<'_, HashMap<StationId, StationLink>> {
    stations.lock().unwrap_or_else(|e| e.into_inner())
}

impl Link {
    /// Starts listening. Refused stations are reported on standard error with their fingerprint,
    /// so an operator can authorise them.
    pub fn start(config: LinkConfig) -> Result<Self, LinkError> {
        // Fail now, not at the first station, if the file is missing or malformed.
        proto::identity::read_authorized(&config.authorized)?;
        let file = config.authorized.clone();
        let report = Arc::new(move |fingerprint: Fingerprint| {
            eprintln!(
                "refused a station with certificate fingerprint {fingerprint}: add that line to {} to let it in",
                file.display()
            );
        });
        let verifier = Arc::new(AuthorizedStations::new(config.authorized.clone(), report));
        let tls = server_config(&config.identity, verifier)?;
        let crypto = quinn::crypto::rustls::QuicServerConfig::try_from(tls)
            .map_err(|e| LinkError::Quic(e.to_string()))?;
        let mut server = quinn::ServerConfig::with_crypto(Arc::new(crypto));
        server.transport_config(Arc::new(super::transport(
            config.idle_timeout,
            super::AGENT_DATAGRAMS_WAITING,
        )));
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("link")
            .enable_all()
            .build()
            .map_err(|e| LinkError::Quic(e.to_string()))?;
        let endpoint = {
            let _guard = runtime.enter();
            quinn::Endpoint::server(server, config.listen).map_err(|source| LinkError::Bind {
                addr: config.listen,
                source,
            })?
        };
        let local_addr = endpoint
            .local_addr()
            .map_err(|e| LinkError::Quic(e.to_string()))?;
        let (events_tx, events) = mpsc::channel();
        let stations: Stations = Arc::default();
        runtime.spawn(accept_loop(
            endpoint.clone(),
            events_tx,
            stations.clone(),
            config.robot_name.clone(),
        ));
        Ok(Self {
            runtime: Some(runtime),
            endpoint,
            events: Mutex::new(events),
            stations,
            local_addr,
        })
    }

    /// The address it listens on (with the port the system chose for port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// Everything that happened since the last call.
    pub fn poll(&self) -> Vec<LinkEvent> {
        self.events
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .try_iter()
            .collect()
    }

    /// The stations connected now.
    pub fn stations(&self) -> Vec<(StationId, String)> {
        let mut list: Vec<_> = lock(&self.stations)
            .iter()
            .map(|(id, s)| (*id, s.name.clone()))
            .collect();
        list.sort();
        list
    }

    /// Sends a message to one station on its lane. Datagrams that do not fit or find the path
    /// congested are dropped (the next one supersedes them); a station whose control queue is
    /// full is too far behind to keep and is disconnected.
    pub fn send(&self, station: StationId, message: &AgentMessage) {
        let stations = lock(&self.stations);
        if let Some(link) = stations.get(&station) {
            deliver(station, link, message);
        }
    }

    /// Sends a message to every station.
    pub fn broadcast(&self, message: &AgentMessage) {
        for (id, link) in lock(&self.stations).iter() {
            deliver(*id, link, message);
        }
    }

    /// Queues a bulk message (a map tile or map info, a keyframe) for one station's stream of
    /// its lane; false if the queue is full or the station gone (offer it again later). Bulk
    /// messages leave room in the keyframe queue for the small ones (new keyframe poses) that
    /// must never be dropped.
    pub fn offer(&self, station: StationId, message: &AgentMessage) -> bool {
        let stations = lock(&self.stations);
        let Some(link) = stations.get(&station) else {
            return false;
        };
        let (queue, reserve) = match message.lane() {
            Lane::Map => (&link.map, 0),
            Lane::Keyframes => (&link.keyframes, KEYFRAME_QUEUE / 2),
            _ => {
                deliver(station, link, message);
                return true;
            }
        };
        queue.capacity() > reserve && queue.try_send(message.clone()).is_ok()
    }
}

/// Messages queued per station on the keyframe stream. A keyframe is about 0.3 MB: a few
/// queued is plenty.
const KEYFRAME_QUEUE: usize = 32;

fn deliver(station: StationId, link: &StationLink, message: &AgentMessage) {
    match message.lane() {
        Lane::Datagram => {
            if let Ok(bytes) = codec::encode_datagram(message) {
                let _ = link.connection.send_datagram(bytes::Bytes::from(bytes));
            }
        }
        // Landmarks are never dropped: a station that cannot take them is too far behind.
        lane => {
            let queue = match lane {
                Lane::Landmarks => &link.landmarks,
                Lane::Keyframes => &link.keyframes,
                _ => &link.control,
            };
            if queue.try_send(message.clone()).is_err() {
                eprintln!(
                    "station {station} (\"{}\") is too far behind: disconnecting it",
                    link.name
                );
                link.connection.close(1u32.into(), b"too slow");
            }
        }
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        self.endpoint.close(0u32.into(), b"agent shutting down");
        if let Some(runtime) = self.runtime.take() {
            let endpoint = self.endpoint.clone();
            runtime.block_on(async {
                let _ =
                    tokio::time::timeout(Duration::from_millis(250), endpoint.wait_idle()).await;
            });
            runtime.shutdown_timeout(Duration::from_millis(200));
        }
    }
}

/// Writes every message of `queue` as a frame on a new unidirectional stream of `priority`, as
/// fast as the station's bulk `budget` lets it.
async fn write_stream(
    connection: quinn::Connection,
    mut queue: tokio::sync::mpsc::Receiver<AgentMessage>,
    priority: i32,
    budget: Arc<Budget>,
) {
    let Ok(mut stream) = connection.open_uni().await else {
        return;
    };
    let _ = stream.set_priority(priority);
    let _ = pacing::write_frames(&mut queue, &mut stream, &budget).await;
}

/// The sequence numbers of a station's latest commands, whichever way they came.
#[derive(Debug, Default)]
struct SeenCommands(std::collections::BTreeSet<u64>);

/// Commands remembered per station: more than a station sends in the seconds a copy may lag.
const SEEN_COMMANDS: usize = 512;

/// Whether command `seq` is new (and now seen); a copy of one taken already is not.
fn first_time(seen: &Mutex<SeenCommands>, seq: u64) -> bool {
    let mut seen = seen.lock().unwrap_or_else(|p| p.into_inner());
    if seen.0.first().is_some_and(|&oldest| seq < oldest) && seen.0.len() >= SEEN_COMMANDS {
        return false;
    }
    if !seen.0.insert(seq) {
        return false;
    }
    while seen.0.len() > SEEN_COMMANDS {
        seen.0.pop_first();
    }
    true
}

/// A station's datagrams: the commands that must not wait behind a lost packet of the control
/// stream (the e-stop, sent both ways until answered, and teleop, which the next one supersedes).
/// Anything else, or bytes that do not decode, is dropped: a datagram is only ever a faster copy.
async fn read_datagrams(
    connection: quinn::Connection,
    id: StationId,
    name: String,
    events: mpsc::Sender<LinkEvent>,
    seen: Arc<Mutex<SeenCommands>>,
) {
    while let Ok(bytes) = connection.read_datagram().await {
        let Ok(StationMessage::Command(command)) = codec::decode::<StationMessage>(&bytes) else {
            continue;
        };
        if !command.body.may_travel_as_datagram() || !first_time(&seen, command.seq) {
            continue;
        }
        let event = LinkEvent::Command {
            station: id,
            name: name.clone(),
            command,
        };
        if events.send(event).is_err() {
            return;
        }
    }
}

/// Whether a stream error is just the station leaving (it closed the connection).
fn closed_by_peer(error: &StreamError) -> bool {
    let StreamError::Io(io) = error else {
        return false;
    };
    io.get_ref()
        .and_then(|inner| inner.downcast_ref::<quinn::ReadError>())
        .is_some_and(|e| {
            matches!(
                e,
                quinn::ReadError::ConnectionLost(quinn::ConnectionError::ApplicationClosed(_))
            )
        })
}

async fn accept_loop(
    endpoint: quinn::Endpoint,
    events: mpsc::Sender<LinkEvent>,
    stations: Stations,
    robot_name: String,
) {
    let next_id = Arc::new(AtomicU64::new(1));
    while let Some(incoming) = endpoint.accept().await {
        let id = next_id.fetch_add(1, Ordering::Relaxed);
        let (events, stations, robot_name) = (events.clone(), stations.clone(), robot_name.clone());
        tokio::spawn(async move {
            // A refused certificate fails here; the verifier has already said so.
            let Ok(connection) = incoming.await else {
                return;
            };
            if let Err(e) = serve_station(id, connection, &events, &stations, &robot_name).await {
                eprintln!("station {id}: {e}");
            }
            if lock(&stations).remove(&id).is_some() {
                let _ = events.send(LinkEvent::Disconnected { station: id });
            }
        });
    }
}

async fn serve_station(
    id: StationId,
    connection: quinn::Connection,
    events: &mpsc::Sender<LinkEvent>,
    stations: &Stations,
    robot_name: &str,
) -> Result<(), StreamError> {
    let (mut send, mut recv) = match connection.accept_bi().await {
        Ok(streams) => streams,
        Err(_) => return Ok(()),
    };
    // The hello: its frozen prefix first, so another version is refused in words.
    let mut offset = 0;
    let Some(raw) = codec::read_frame_bytes(&mut recv, &mut offset).await? else {
        return Ok(());
    };
    let body_offset = codec::PREFIX as u64;
    let (prefix, _) = codec::decode_prefix_at::<HelloPrefix>(&raw, body_offset)?;
    if let Err(why) = handshake::check(&prefix) {
        let reply = HelloReply::Refused {
            agent_version: PROTOCOL_VERSION,
            reason: why.to_string(),
        };
        codec::write_frame(&mut send, &reply).await?;
        let _ = send.finish();
        // Let the refusal arrive before the connection goes.
        let _ = tokio::time::timeout(Duration::from_secs(2), connection.closed()).await;
        return Ok(());
    }
    let hello: Hello = codec::decode_at(&raw, body_offset)?;
    codec::write_frame(
        &mut send,
        &HelloReply::Welcome {
            agent_version: PROTOCOL_VERSION,
            robot_name: robot_name.to_string(),
        },
    )
    .await?;
    let name = hello.station_name.clone();
    let (control_tx, mut control_rx) = tokio::sync::mpsc::channel::<AgentMessage>(CONTROL_QUEUE);
    let (map_tx, map_rx) = tokio::sync::mpsc::channel::<AgentMessage>(MAP_QUEUE);
    let (landmarks_tx, landmarks_rx) = tokio::sync::mpsc::channel::<AgentMessage>(CONTROL_QUEUE);
    let (keyframes_tx, keyframes_rx) = tokio::sync::mpsc::channel::<AgentMessage>(KEYFRAME_QUEUE);
    lock(stations).insert(
        id,
        StationLink {
            name: name.clone(),
            connection: connection.clone(),
            control: control_tx,
            map: map_tx,
            landmarks: landmarks_tx,
            keyframes: keyframes_tx,
        },
    );
    let _ = events.send(LinkEvent::Connected {
        station: id,
        name: name.clone(),
        holdings: hello.holdings,
    });
    // Bulk data on streams of their own, below control in priority, so a burst of tiles never
    // delays an ack, and paced under the path's rate, so a pose never waits for room behind
    // them.
    let budget = Budget::new(connection.clone());
    let bulk = |queue, priority| {
        tokio::spawn(write_stream(
            connection.clone(),
            queue,
            priority,
            Arc::clone(&budget),
        ))
    };
    let map_writer = bulk(map_rx, -2);
    let landmarks_writer = bulk(landmarks_rx, -1);
    let keyframes_writer = bulk(keyframes_rx, -3);
    let writer = tokio::spawn(async move { codec::write_frames(&mut control_rx, &mut send).await });
    let seen: Arc<Mutex<SeenCommands>> = Arc::default();
    let datagrams = tokio::spawn(read_datagrams(
        connection.clone(),
        id,
        name.clone(),
        events.clone(),
        Arc::clone(&seen),
    ));
    let result = loop {
        match codec::read_frame::<StationMessage, _>(&mut recv, &mut offset).await {
            Ok(Some(StationMessage::Command(command))) => {
                if !first_time(&seen, command.seq) {
                    continue;
                }
                let _ = events.send(LinkEvent::Command {
                    station: id,
                    name: name.clone(),
                    command,
                });
            }
            Ok(Some(StationMessage::Resync(holdings))) => {
                let _ = events.send(LinkEvent::Resync {
                    station: id,
                    holdings,
                });
            }
            Ok(None) => break Ok(()),
            Err(e) if closed_by_peer(&e) => break Ok(()),
            Err(e) => {
                // A hostile or broken frame: this station goes, nothing else is touched.
                connection.close(2u32.into(), b"malformed frame");
                break Err(e);
            }
        }
    };
    writer.abort();
    datagrams.abort();
    map_writer.abort();
    landmarks_writer.abort();
    keyframes_writer.abort();
    result
}
