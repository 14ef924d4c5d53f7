//! Bulk data (map tiles, landmarks, keyframes) handed to QUIC no faster than a share of what the
//! path carries, so the congestion window always has room left for the poses, telemetry and
//! control: a datagram waits for a free place in the window, and a window full of tiles would
//! keep it waiting a round trip. The rate follows the window ([`super::low_delay`]) over the
//! smoothed round trip; every bulk stream of a station draws on one budget.

use proto::codec::{self, StreamError};
use proto::messages::AgentMessage;
use std::sync::Arc;
use std::time::Duration;
use tokio::time::Instant;

/// The share of the path's rate that bulk data may take; the rest is the headroom that keeps
/// poses and control from waiting.
const BULK_SHARE: f64 = 0.5;

/// Bytes written at a time: a keyframe of 150 kB goes in pieces, between which the map's tiles
/// and a new pose find their turn.
const CHUNK: usize = 4096;

/// A budget may save this long of its rate for a burst after a quiet spell.
const BURST: Duration = Duration::from_millis(20);

/// The slowest a budget goes (bytes/s), whatever the path says: a window at its least over a
/// round trip of seconds must still move a tile now and then.
const SLOWEST: f64 = 2_000.0;

/// One station's budget for bulk bytes, shared by its bulk streams.
#[derive(Debug)]
pub struct Budget {
    /// When the next byte may go.
    next: tokio::sync::Mutex<Instant>,
    connection: quinn::Connection,
}

impl Budget {
    /// A budget for bulk data on `connection`.
    pub fn new(connection: quinn::Connection) -> Arc<Self> {
        Arc::new(Self {
            next: tokio::sync::Mutex::new(Instant::now()),
            connection,
        })
    }

    /// The rate bulk data may take now (bytes/s).
    pub fn rate(&self) -> f64 {
        let path = self.connection.stats().path;
        let rtt = self.connection.rtt().as_secs_f64().max(1e-3);
        (BULK_SHARE * path.cwnd as f64 / rtt).max(SLOWEST)
    }

    /// Waits until `bytes` may go.
    async fn take(&self, bytes: usize) {
        let mut next = self.next.lock().await;
        let now = Instant::now();
        // Unused budget is kept for a short burst only.
        let start = (*next).max(now - BURST);
        if start > now {
            tokio::time::sleep_until(start).await;
        }
        *next = start + Duration::from_secs_f64(bytes as f64 / self.rate());
    }
}

/// Writes every message of `queue` as a frame on `stream`, in chunks drawn from `budget`.
pub async fn write_frames(
    queue: &mut tokio::sync::mpsc::Receiver<AgentMessage>,
    stream: &mut quinn::SendStream,
    budget: &Budget,
) -> Result<(), StreamError> {
    while let Some(message) = queue.recv().await {
        let frame = codec::encode_frame(&message)?;
        for chunk in frame.chunks(CHUNK) {
            budget.take(chunk.len()).await;
            stream
                .write_all(chunk)
                .await
                .map_err(std::io::Error::from)?;
        }
    }
    Ok(())
}
