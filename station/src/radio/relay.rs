//! The relay on loopback: stations send to its address as to the agent's; each station's
//! datagrams go on to the agent from a socket of its own (so the agent sees one peer per
//! station, as over a radio), and the agent's replies come back the same way, each direction
//! through its own [`Channel`]. What the channels let through is sent when they say it arrives.

use super::channel::{Channel, ChannelConfig, Fate};
use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};
use std::io;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::net::UdpSocket;
use tokio::sync::mpsc;

/// Largest datagram carried (bytes): more than any QUIC packet.
const DATAGRAM: usize = 65_535;

/// What became of the datagrams one way.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DirectionStats {
    /// Offered to the link.
    pub offered: u64,
    /// Delivered.
    pub arrived: u64,
    /// Bytes delivered.
    pub bytes_arrived: u64,
    /// Lost on the air.
    pub lost: u64,
    /// Dropped by a full queue.
    pub queue_full: u64,
    /// Dropped in an outage.
    pub outage: u64,
    /// How long the datagrams offered waited in the radio's queue: counts in bins of
    /// [`WAIT_BIN`] seconds, the last bin holding all longer waits.
    pub queue_waits: [u64; WAIT_BINS],
    /// Transits of those delivered (offered to arrived: queue, delay, jitter and waiting for
    /// the one ahead), counted in the same bins: the radio's own delay, which whatever crosses
    /// it cannot beat.
    pub transits: [u64; WAIT_BINS],
}

/// The width of a queue-wait bin (s).
pub const WAIT_BIN: f64 = 0.010;

/// Queue-wait bins: 10 ms each up to 2 s.
pub const WAIT_BINS: usize = 200;

impl Default for DirectionStats {
    fn default() -> Self {
        Self {
            offered: 0,
            arrived: 0,
            bytes_arrived: 0,
            lost: 0,
            queue_full: 0,
            outage: 0,
            queue_waits: [0; WAIT_BINS],
            transits: [0; WAIT_BINS],
        }
    }
}

fn bin_of(seconds: f64) -> usize {
    ((seconds.max(0.0) / WAIT_BIN) as usize).min(WAIT_BINS - 1)
}

/// The `q` quantile of counts in [`WAIT_BIN`]-wide bins (s, to the bin's upper edge; 0 when
/// empty).
fn bins_quantile(bins: &[u64; WAIT_BINS], q: f64) -> f64 {
    let total: u64 = bins.iter().sum();
    if total == 0 {
        return 0.0;
    }
    let wanted = ((q * total as f64).ceil() as u64).max(1);
    let mut seen = 0;
    for (bin, n) in bins.iter().enumerate() {
        seen += n;
        if seen >= wanted {
            return (bin + 1) as f64 * WAIT_BIN;
        }
    }
    0.0
}

impl DirectionStats {
    /// The `q` quantile of the waits in the radio's queue (s, to the bin's upper edge).
    pub fn queue_wait(&self, q: f64) -> f64 {
        bins_quantile(&self.queue_waits, q)
    }

    /// The `q` quantile of the transits of datagrams delivered (s, to the bin's upper edge).
    pub fn transit(&self, q: f64) -> f64 {
        bins_quantile(&self.transits, q)
    }

    fn waited(&mut self, wait: f64) {
        self.queue_waits[bin_of(wait)] += 1;
    }

    fn crossed(&mut self, transit: f64) {
        self.transits[bin_of(transit)] += 1;
    }

    fn count(&mut self, fate: Fate, bytes: usize) {
        self.offered += 1;
        match fate {
            Fate::Arrives(_) => {
                self.arrived += 1;
                self.bytes_arrived += bytes as u64;
            }
            Fate::Lost => self.lost += 1,
            Fate::QueueFull => self.queue_full += 1,
            Fate::Outage => self.outage += 1,
        }
    }
}

/// Both ways.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RelayStats {
    /// Stations to the agent.
    pub up: DirectionStats,
    /// The agent to stations.
    pub down: DirectionStats,
}

/// A running relay; it stops when dropped.
pub struct Relay {
    address: SocketAddr,
    stats: Arc<Mutex<RelayStats>>,
    task: tokio::task::JoinHandle<()>,
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.task.abort();
    }
}

/// Where a datagram that arrives goes.
enum Towards {
    Agent(Arc<UdpSocket>),
    Station(SocketAddr),
}

/// A datagram on its way, due at `at` (s from the relay's start).
struct Pending {
    at: f64,
    seq: u64,
    towards: Towards,
    data: Vec<u8>,
}

impl PartialEq for Pending {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other).is_eq()
    }
}
impl Eq for Pending {}
impl PartialOrd for Pending {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Pending {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.at.total_cmp(&other.at).then(self.seq.cmp(&other.seq))
    }
}

/// A station as the relay knows it: its socket towards the agent and its two channels.
struct Peer {
    back: Arc<UdpSocket>,
    up: Channel,
    down: Channel,
}

impl Relay {
    /// Listens on `listen` for stations and relays them to the agent at `agent`, stations' way
    /// through `up` and the agent's through `down`, each station's chance drawn from `seed`
    /// and its number. Both addresses must be loopback ones: the relay never reaches a network.
    pub async fn start(
        listen: SocketAddr,
        agent: SocketAddr,
        up: ChannelConfig,
        down: ChannelConfig,
        seed: u64,
    ) -> io::Result<Relay> {
        if !(listen.ip().is_loopback() && agent.ip().is_loopback()) {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("the radio relay sits on loopback only, not {listen} → {agent}"),
            ));
        }
        let front = Arc::new(UdpSocket::bind(listen).await?);
        let address = front.local_addr()?;
        let stats = Arc::new(Mutex::new(RelayStats::default()));
        let task = tokio::spawn(run(front, agent, (up, down), seed, Arc::clone(&stats)));
        Ok(Relay {
            address,
            stats,
            task,
        })
    }

    /// The address stations connect to.
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// What became of the datagrams so far.
    pub fn stats(&self) -> RelayStats {
        *self.stats.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// The relay's one task: takes datagrams from both sides, asks their channels what becomes of
/// them, and sends those that arrive when they arrive.
async fn run(
    front: Arc<UdpSocket>,
    agent: SocketAddr,
    (up, down): (ChannelConfig, ChannelConfig),
    seed: u64,
    stats: Arc<Mutex<RelayStats>>,
) {
    let start = Instant::now();
    let now = move || start.elapsed().as_secs_f64();
    let mut peers: HashMap<SocketAddr, Peer> = HashMap::new();
    let mut pending: BinaryHeap<Reverse<Pending>> = BinaryHeap::new();
    let mut seq = 0u64;
    let (replies, mut from_agent) = mpsc::unbounded_channel::<(SocketAddr, Vec<u8>, f64)>();
    let mut buffer = vec![0u8; DATAGRAM];
    loop {
        let due = pending
            .peek()
            .map(|Reverse(p)| start + Duration::from_secs_f64(p.at));
        tokio::select! {
            received = front.recv_from(&mut buffer) => {
                let Ok((n, station)) = received else { continue };
                let at = now();
                if !peers.contains_key(&station) {
                    let Ok(peer) = open_peer(agent, &up, &down, seed, peers.len(), station, replies.clone(), start) else {
                        continue;
                    };
                    peers.insert(station, peer);
                }
                let Some(peer) = peers.get_mut(&station) else { continue };
                let wait = peer.up.queue_wait(at);
                let fate = peer.up.offer(at, n);
                let mut s = stats.lock().unwrap_or_else(|p| p.into_inner());
                s.up.count(fate, n);
                s.up.waited(wait);
                if let Fate::Arrives(arrives) = fate {
                    s.up.crossed(arrives - at);
                }
                drop(s);
                if let Fate::Arrives(at) = fate {
                    seq += 1;
                    pending.push(Reverse(Pending { at, seq, towards: Towards::Agent(Arc::clone(&peer.back)), data: buffer[..n].to_vec() }));
                }
            }
            Some((station, data, at)) = from_agent.recv() => {
                let Some(peer) = peers.get_mut(&station) else { continue };
                let wait = peer.down.queue_wait(at);
                let fate = peer.down.offer(at, data.len());
                let mut s = stats.lock().unwrap_or_else(|p| p.into_inner());
                s.down.count(fate, data.len());
                s.down.waited(wait);
                if let Fate::Arrives(arrives) = fate {
                    s.down.crossed(arrives - at);
                }
                drop(s);
                if let Fate::Arrives(at) = fate {
                    seq += 1;
                    pending.push(Reverse(Pending { at, seq, towards: Towards::Station(station), data }));
                }
            }
            () = sleep_until(due), if due.is_some() => {
                let t = now();
                while pending.peek().is_some_and(|Reverse(p)| p.at <= t) {
                    let Some(Reverse(p)) = pending.pop() else { break };
                    // A datagram the kernel will not take is lost, as on a radio.
                    let _ = match p.towards {
                        Towards::Agent(back) => back.send(&p.data).await,
                        Towards::Station(station) => front.send_to(&p.data, station).await,
                    };
                }
            }
        }
    }
}

async fn sleep_until(due: Option<Instant>) {
    if let Some(due) = due {
        tokio::time::sleep_until(due.into()).await;
    }
}

/// A new station's socket towards the agent, and the task that hands the relay what the agent
/// sends back on it.
#[allow(clippy::too_many_arguments)]
fn open_peer(
    agent: SocketAddr,
    up: &ChannelConfig,
    down: &ChannelConfig,
    seed: u64,
    number: usize,
    station: SocketAddr,
    replies: mpsc::UnboundedSender<(SocketAddr, Vec<u8>, f64)>,
    start: Instant,
) -> io::Result<Peer> {
    let socket = std::net::UdpSocket::bind((agent.ip(), 0))?;
    socket.connect(agent)?;
    socket.set_nonblocking(true)?;
    let back = Arc::new(UdpSocket::from_std(socket)?);
    let reader = Arc::clone(&back);
    tokio::spawn(async move {
        let mut buffer = vec![0u8; DATAGRAM];
        while let Ok(n) = reader.recv(&mut buffer).await {
            let at = start.elapsed().as_secs_f64();
            if replies.send((station, buffer[..n].to_vec(), at)).is_err() {
                return;
            }
        }
    });
    let stream = seed.wrapping_mul(0x100).wrapping_add(2 * number as u64);
    Ok(Peer {
        back,
        up: Channel::new(up.clone(), stream),
        down: Channel::new(down.clone(), stream + 1),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::radio::channel::Loss;

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn datagrams_cross_the_relay_delayed_and_thinned_as_their_channel_says() {
        // An echo server as the agent.
        let echo = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let agent = echo.local_addr().unwrap();
        tokio::spawn(async move {
            let mut b = [0u8; 2048];
            while let Ok((n, from)) = echo.recv_from(&mut b).await {
                let _ = echo.send_to(&b[..n], from).await;
            }
        });
        let up = ChannelConfig {
            loss: Loss::independent(0.05),
            delay: 0.020,
            ..ChannelConfig::default()
        };
        let relay = Relay::start(
            "127.0.0.1:0".parse().unwrap(),
            agent,
            up,
            ChannelConfig::default(),
            9,
        )
        .await
        .unwrap();
        let station = Arc::new(UdpSocket::bind("127.0.0.1:0").await.unwrap());
        station.connect(relay.address()).await.unwrap();
        let sent_at = Instant::now();
        // Echoes are taken as they come: a socket's buffer holds only a few hundred.
        let receiver = {
            let station = Arc::clone(&station);
            tokio::spawn(async move {
                let mut back = Vec::new();
                let mut b = [0u8; 16];
                while let Ok(Ok(n)) =
                    tokio::time::timeout(Duration::from_millis(500), station.recv(&mut b)).await
                {
                    back.push((
                        u32::from_le_bytes(b[..n].try_into().unwrap()),
                        sent_at.elapsed(),
                    ));
                }
                back
            })
        };
        for i in 0u32..400 {
            station.send(&i.to_le_bytes()).await.unwrap();
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        let back = receiver.await.unwrap();
        let stats = relay.stats();
        assert_eq!(stats.up.offered, 400);
        assert_eq!(stats.up.arrived + stats.up.lost, 400);
        assert_eq!(back.len() as u64, stats.up.arrived);
        assert!((340..=395).contains(&back.len()), "{} echoed", back.len());
        // The first could not be back before the channel's delay.
        assert!(back[0].1 >= Duration::from_millis(20), "{:?}", back[0].1);
        // In order: the channel keeps it.
        assert!(back.windows(2).all(|w| w[0].0 < w[1].0));
        // Off loopback it will not go.
        assert!(
            Relay::start(
                "0.0.0.0:0".parse().unwrap(),
                agent,
                ChannelConfig::default(),
                ChannelConfig::default(),
                1
            )
            .await
            .is_err()
        );
    }
}
