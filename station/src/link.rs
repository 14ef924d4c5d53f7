//! The station's side of the link: a QUIC client on its own tokio runtime. It shakes hands, then
//! hands every message from the agent to the rest of the station through a channel, and sends
//! the station's commands, each with its sequence number.

use proto::codec::{self, StreamError};
use proto::handshake::{Hello, HelloReply};
use proto::identity::{Fingerprint, Identity};
use proto::messages::{AgentMessage, Command, CommandBody, Holdings, StationMessage};
use proto::tls::{AgentPin, client_config};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// Where to connect and as whom.
#[derive(Clone, Debug)]
pub struct ConnectConfig {
    /// The agent's address.
    pub agent: SocketAddr,
    /// This station's identity.
    pub identity: Identity,
    /// This station's name, shown to the robot and to other stations.
    pub name: String,
    /// The agent's fingerprint, if known (then nothing else is accepted).
    pub agent_pin: Option<Fingerprint>,
    /// A link silent this long is gone (s).
    pub idle_timeout: f64,
    /// Give up connecting after this long (s).
    pub connect_timeout: f64,
    /// What the station already holds (from an earlier connection): the agent sends the rest.
    pub holdings: Holdings,
    /// The protocol version to announce: [`proto::PROTOCOL_VERSION`], unless testing how an
    /// agent refuses another.
    pub protocol_version: u32,
}

/// How long a handshake may take (s): as long as an established link may stay silent, since
/// through a radio that loses 30 % in bursts at 600 ms round trips it takes seconds.
pub const HANDSHAKE_TIMEOUT: f64 = agent::link::IDLE_TIMEOUT;

/// Why a connection did not come about.
#[derive(Debug, thiserror::Error)]
pub enum ConnectError {
    /// The agent does not know this station's certificate.
    #[error(
        "the agent refused this station: its certificate (fingerprint {0}) is not in the agent's \
         authorized list; ask the robot's operator to add that line"
    )]
    Refused(Fingerprint),
    /// The agent speaks another protocol version (its words).
    #[error("the agent refused this station: {0}")]
    Incompatible(String),
    /// The agent presented another certificate than the one pinned.
    #[error(
        "the agent at this address presented certificate {found}, not the known {expected}: \
         refusing to talk to it (if the robot was re-keyed, remove it from the known agents)"
    )]
    AgentChanged {
        /// The pinned fingerprint.
        expected: Fingerprint,
        /// What it presented.
        found: Fingerprint,
    },
    /// No answer, or the connection failed otherwise.
    #[error("cannot reach the agent at {addr}: {reason}")]
    Unreachable {
        /// The address.
        addr: SocketAddr,
        /// Why.
        reason: String,
    },
}

/// A message from the agent as it arrived.
#[derive(Clone, Debug)]
pub struct Incoming {
    /// The message.
    pub message: AgentMessage,
    /// Its size on the wire (bytes).
    pub bytes: usize,
    /// When it arrived (s since the UNIX epoch).
    pub wall_time: f64,
}

/// How often teleop is renewed while the operator drives (40 Hz). A radio loses datagrams in
/// bursts, and the agent's deadman stops the robot 250 ms after the last teleop it heard: at
/// 20 Hz a burst of five lost in a row interrupts the driving, at 40 Hz it takes ten. Through
/// the `edge` radio (seed 1, 40 s of driving) the robot was stopped by the deadman 15.1 times a
/// minute at 20 Hz and 4.5 at 40 Hz, for 2.8 kB/s of datagrams towards the robot. A cut link
/// still stops the robot within the deadman.
pub const TELEOP_PERIOD: Duration = Duration::from_millis(25);

/// How often the e-stop's datagram is sent again while unanswered: a few times within the
/// radio's round trip, so a burst of loss costs that burst and no more.
pub const ESTOP_RESEND: Duration = Duration::from_millis(50);

/// How long the e-stop's datagram is resent without an answer (the control stream's copy goes
/// on being retransmitted by QUIC after that).
const ESTOP_RESEND_FOR: Duration = Duration::from_secs(10);

/// Seconds since the UNIX epoch.
pub fn wall_time() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// A live link to the agent.
pub struct StationLink {
    runtime: Option<tokio::runtime::Runtime>,
    endpoint: quinn::Endpoint,
    connection: quinn::Connection,
    commands: tokio::sync::mpsc::Sender<StationMessage>,
    incoming: mpsc::Receiver<Incoming>,
    closed: Arc<Mutex<Option<String>>>,
    /// The e-stop's sequence number while it waits for the agent's answer (0: none waits).
    estop_unanswered: Arc<AtomicU64>,
    next_seq: u64,
    /// The robot's name, from its welcome.
    pub robot_name: String,
    /// The agent's certificate fingerprint (pin it for next time).
    pub agent_fingerprint: Fingerprint,
}

fn is_crypto_refusal(error: &quinn::ConnectionError) -> bool {
    let code = match error {
        quinn::ConnectionError::ConnectionClosed(close) => u64::from(close.error_code),
        quinn::ConnectionError::TransportError(e) => u64::from(e.code),
        _ => return false,
    };
    // QUIC carries TLS alerts as transport codes 0x100 to 0x1ff.
    (0x100..0x200).contains(&code)
}

impl StationLink {
    /// Connects, shakes hands and starts receiving.
    pub fn connect(config: ConnectConfig) -> Result<Self, ConnectError> {
        let addr = config.agent;
        let unreachable = |reason: String| ConnectError::Unreachable { addr, reason };
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("station-link")
            .enable_all()
            .build()
            .map_err(|e| unreachable(e.to_string()))?;
        let pin = Arc::new(AgentPin::new(config.agent_pin));
        let tls = client_config(&config.identity, pin.clone())
            .map_err(|e| unreachable(format!("TLS: {e}")))?;
        let crypto = quinn::crypto::rustls::QuicClientConfig::try_from(tls)
            .map_err(|e| unreachable(format!("QUIC: {e}")))?;
        let mut client = quinn::ClientConfig::new(Arc::new(crypto));
        client.transport_config(Arc::new(agent::link::transport(
            config.idle_timeout,
            agent::link::STATION_DATAGRAMS_WAITING,
        )));
        let own_fingerprint = config.identity.fingerprint();
        let refusal = |error: &quinn::ConnectionError| -> ConnectError {
            match (config.agent_pin, pin.seen()) {
                (Some(expected), Some(found)) if expected != found => {
                    ConnectError::AgentChanged { expected, found }
                }
                _ if is_crypto_refusal(error) => ConnectError::Refused(own_fingerprint),
                _ => unreachable(error.to_string()),
            }
        };
        let bind: SocketAddr = if addr.is_ipv6() {
            "[::]:0".parse().expect("valid")
        } else {
            "0.0.0.0:0".parse().expect("valid")
        };
        let timeout = Duration::from_secs_f64(config.connect_timeout.max(0.1));
        let (tx, incoming) = mpsc::channel();
        let closed: Arc<Mutex<Option<String>>> = Arc::default();
        let estop_unanswered: Arc<AtomicU64> = Arc::default();
        // Bounded: a link that cannot take commands slows the sender rather than piling them up.
        let (commands, mut commands_rx) = tokio::sync::mpsc::channel::<StationMessage>(1024);
        let (endpoint, connection, robot_name) = runtime.block_on(async {
            let endpoint = quinn::Endpoint::client(bind).map_err(|e| unreachable(e.to_string()))?;
            let connecting = endpoint
                .connect_with(client, addr, "agent")
                .map_err(|e| unreachable(e.to_string()))?;
            let connection = match tokio::time::timeout(timeout, connecting).await {
                Err(_) => return Err(unreachable("no answer".into())),
                Ok(Err(e)) => return Err(refusal(&e)),
                Ok(Ok(c)) => c,
            };
            // In TLS 1.3 the agent judges this station's certificate after the station thinks
            // the handshake is done: a refusal shows as the connection closing from here on.
            let handshake = async {
                let (mut send, mut recv) = connection.open_bi().await?;
                let mut hello = Hello::new(config.name.clone(), config.holdings.clone());
                hello.version = config.protocol_version;
                codec::write_frame(&mut send, &hello)
                    .await
                    .map_err(stream_to_connection)?;
                let mut offset = 0;
                let reply = codec::read_frame::<HelloReply, _>(&mut recv, &mut offset)
                    .await
                    .map_err(stream_to_connection)?;
                Ok::<_, quinn::ConnectionError>((send, recv, offset, reply))
            };
            let (send, recv, offset, reply) = match tokio::time::timeout(timeout, handshake).await {
                Err(_) => return Err(unreachable("no answer to the hello".into())),
                Ok(Err(e)) => {
                    return Err(match connection.close_reason() {
                        Some(reason) => refusal(&reason),
                        None => refusal(&e),
                    });
                }
                Ok(Ok(r)) => r,
            };
            let robot_name = match reply {
                Some(HelloReply::Welcome { robot_name, .. }) => robot_name,
                Some(HelloReply::Refused { reason, .. }) => {
                    return Err(ConnectError::Incompatible(reason));
                }
                None => {
                    return Err(match connection.close_reason() {
                        Some(reason) => refusal(&reason),
                        None => unreachable("the agent closed the control stream".into()),
                    });
                }
            };
            tokio::spawn(read_control(
                recv,
                offset,
                tx.clone(),
                closed.clone(),
                estop_unanswered.clone(),
            ));
            tokio::spawn(read_datagrams(connection.clone(), tx.clone()));
            tokio::spawn(accept_bulk_streams(connection.clone(), tx));
            tokio::spawn(async move {
                let mut send = send;
                codec::write_frames(&mut commands_rx, &mut send).await
            });
            Ok((endpoint, connection, robot_name))
        })?;
        Ok(Self {
            runtime: Some(runtime),
            endpoint,
            agent_fingerprint: pin
                .seen()
                .expect("a connected agent presented a certificate"),
            connection,
            commands,
            incoming,
            closed,
            estop_unanswered,
            next_seq: 1,
            robot_name,
        })
    }

    /// Sends a command; returns its sequence number. Teleop goes as a datagram (a lost one is
    /// superseded by the next, never waited for); the e-stop goes on the control stream and, as
    /// well, as a datagram every [`ESTOP_RESEND`] until the agent answers it, so that neither a
    /// lost packet nor the stream's retransmission timer holds it back.
    pub fn send(&mut self, body: CommandBody) -> u64 {
        let seq = self.next_seq;
        self.next_seq += 1;
        let (teleop, estop) = (
            matches!(body, CommandBody::Teleop(_)),
            body == CommandBody::EStop,
        );
        let message = StationMessage::Command(Command { seq, body });
        let datagram = codec::encode_datagram(&message).ok().filter(|d| {
            self.connection
                .max_datagram_size()
                .is_some_and(|max| d.len() <= max)
        });
        match datagram {
            Some(bytes) if teleop => {
                let _ = self.connection.send_datagram(bytes.into());
                return seq;
            }
            Some(bytes) if estop => {
                self.estop_unanswered.store(seq, Ordering::SeqCst);
                let (connection, unanswered) =
                    (self.connection.clone(), Arc::clone(&self.estop_unanswered));
                let bytes = bytes::Bytes::from(bytes);
                if let Some(runtime) = &self.runtime {
                    runtime.spawn(async move {
                        let give_up = tokio::time::Instant::now() + ESTOP_RESEND_FOR;
                        while unanswered.load(Ordering::SeqCst) == seq
                            && tokio::time::Instant::now() < give_up
                        {
                            if connection.send_datagram(bytes.clone()).is_err() {
                                return;
                            }
                            tokio::time::sleep(ESTOP_RESEND).await;
                        }
                    });
                }
            }
            _ => {}
        }
        // Fails only once the link is gone, which `closed` reports.
        let _ = self.commands.blocking_send(message);
        seq
    }

    /// Messages that arrived since the last call.
    pub fn receive(&self) -> Vec<Incoming> {
        self.incoming.try_iter().collect()
    }

    /// Waits up to `timeout` for a message.
    pub fn receive_timeout(&self, timeout: Duration) -> Option<Incoming> {
        self.incoming.recv_timeout(timeout).ok()
    }

    /// Closes the link with `reason` (the agent sees the station leave at once).
    pub fn close(&self, reason: &str) {
        self.connection.close(1u32.into(), reason.as_bytes());
    }

    /// Why the link is gone, once it is.
    pub fn closed(&self) -> Option<String> {
        if let Some(reason) = self.connection.close_reason() {
            return Some(reason.to_string());
        }
        self.closed
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }
}

impl Drop for StationLink {
    fn drop(&mut self) {
        self.connection.close(0u32.into(), b"station leaving");
        if let Some(runtime) = self.runtime.take() {
            // Let the close reach the agent, so it knows at once rather than at the idle timeout.
            let endpoint = self.endpoint.clone();
            runtime.block_on(async {
                let _ =
                    tokio::time::timeout(Duration::from_millis(250), endpoint.wait_idle()).await;
            });
            runtime.shutdown_timeout(Duration::from_millis(200));
        }
    }
}

fn stream_to_connection(e: StreamError) -> quinn::ConnectionError {
    match e {
        StreamError::Io(io) => match io.downcast::<quinn::ReadError>() {
            Ok(quinn::ReadError::ConnectionLost(c)) => c,
            _ => quinn::ConnectionError::LocallyClosed,
        },
        StreamError::Codec(_) => quinn::ConnectionError::LocallyClosed,
    }
}

/// Hands every message of a stream to `tx` until the stream ends (`Ok`), fails (`Err`) or
/// nobody listens any more (`Ok`).
async fn forward_frames(
    stream: &mut quinn::RecvStream,
    mut offset: u64,
    tx: &mpsc::Sender<Incoming>,
    estop_unanswered: Option<&AtomicU64>,
) -> Result<(), String> {
    loop {
        let start = offset;
        match codec::read_frame::<AgentMessage, _>(stream, &mut offset).await {
            Ok(Some(message)) => {
                if let (AgentMessage::Ack(ack), Some(unanswered)) = (&message, estop_unanswered) {
                    let _ =
                        unanswered.compare_exchange(ack.seq, 0, Ordering::SeqCst, Ordering::SeqCst);
                }
                let incoming = Incoming {
                    message,
                    bytes: (offset - start) as usize,
                    wall_time: wall_time(),
                };
                if tx.send(incoming).is_err() {
                    return Ok(());
                }
            }
            Ok(None) => return Ok(()),
            Err(e) => return Err(e.to_string()),
        }
    }
}

async fn read_control(
    mut recv: quinn::RecvStream,
    offset: u64,
    tx: mpsc::Sender<Incoming>,
    closed: Arc<Mutex<Option<String>>>,
    estop_unanswered: Arc<AtomicU64>,
) {
    let why = match forward_frames(&mut recv, offset, &tx, Some(&estop_unanswered)).await {
        Ok(()) => "the agent closed the control stream".to_string(),
        Err(e) => e,
    };
    *closed.lock().unwrap_or_else(|e| e.into_inner()) = Some(why);
}

/// Every unidirectional stream the agent opens (map tiles, landmarks, keyframes) is read to its
/// end.
async fn accept_bulk_streams(connection: quinn::Connection, tx: mpsc::Sender<Incoming>) {
    while let Ok(mut stream) = connection.accept_uni().await {
        let tx = tx.clone();
        tokio::spawn(async move {
            let _ = forward_frames(&mut stream, 0, &tx, None).await;
        });
    }
}

async fn read_datagrams(connection: quinn::Connection, tx: mpsc::Sender<Incoming>) {
    while let Ok(bytes) = connection.read_datagram().await {
        // A malformed datagram is dropped: the next pose supersedes it.
        if let Ok(message) = codec::decode::<AgentMessage>(&bytes) {
            let incoming = Incoming {
                message,
                bytes: bytes.len(),
                wall_time: wall_time(),
            };
            if tx.send(incoming).is_err() {
                return;
            }
        }
    }
}
