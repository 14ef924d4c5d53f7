//! The agent's side of the link: a QUIC server (its own tokio runtime on its own thread) that
//! lets in authorised stations, shakes hands, turns their commands into [`LinkEvent`]s for the
//! runtime, and sends what the runtime publishes: control traffic on each station's control
//! stream, pose and telemetry as datagrams (latest wins).

pub mod low_delay;
pub mod map_sync;
mod pacing;
mod server;

pub use server::{Link, LinkConfig, LinkError};

use std::sync::Arc;
use std::time::Duration;

/// A link silent this long is gone (s): long enough to ride out a burst of loss behind concrete
/// (QUIC's probes back off to seconds there), short enough that the operator knows within
/// seconds. The robot's safety never waits on it: the deadman stops teleop within 0.25 s of the
/// last command, whatever the link does.
pub const IDLE_TIMEOUT: f64 = 10.0;

/// Bytes of the agent's datagrams that may wait to be sent: three poses, or two and a telemetry
/// (quinn counts each pose as about 118 bytes and each telemetry as 77, plus 32 of its own).
/// When the window is shut a pose waits, and the next one (25 ms later, at 40 Hz) supersedes
/// it: past this the oldest are dropped, whatever they are, so a pose that does go out is at
/// most three scans old, not a queue of them behind a stalled window. A telemetry (5 Hz) may
/// be dropped so too; the next one says the same, newer.
pub const AGENT_DATAGRAMS_WAITING: usize = 450;

/// Bytes of the station's datagrams (teleop at 40 Hz, the e-stop every 50 ms until answered,
/// each under 100 bytes) that may wait to be sent: an e-stop must not be pushed out by the
/// teleop queued after it.
pub const STATION_DATAGRAMS_WAITING: usize = 2_000;

/// The QUIC transport both ends use: a link silent for `idle_timeout` (s) is gone, keep-alives
/// go at a quarter of it, and the congestion controller keeps the radio's queue short
/// ([`low_delay`]), so that poses and control never wait behind a buffer full of map tiles;
/// past `datagrams_waiting` bytes the oldest datagrams waiting are dropped.
pub fn transport(idle_timeout: f64, datagrams_waiting: usize) -> quinn::TransportConfig {
    let mut t = quinn::TransportConfig::default();
    let idle = Duration::from_secs_f64(idle_timeout.max(0.2));
    t.max_idle_timeout(quinn::IdleTimeout::try_from(idle).ok());
    t.keep_alive_interval(Some(idle / 4));
    t.congestion_controller_factory(Arc::new(low_delay::LowDelayConfig));
    t.datagram_send_buffer_size(datagrams_waiting);
    t
}

use crate::control::arbiter::StationId;
use proto::messages::{Command, Holdings};

/// What happened on the link, for the runtime (and the recording).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum LinkEvent {
    /// A station shook hands.
    Connected {
        /// Its connection.
        station: StationId,
        /// Its name.
        name: String,
        /// What it already holds.
        holdings: Holdings,
    },
    /// A station told again what it holds.
    Resync {
        /// Its connection.
        station: StationId,
        /// What it holds.
        holdings: Holdings,
    },
    /// A station sent a command.
    Command {
        /// Its connection.
        station: StationId,
        /// Its name.
        name: String,
        /// The command.
        command: Command,
    },
    /// A station's link is gone (closed, timed out or failed).
    Disconnected {
        /// Its connection.
        station: StationId,
    },
}

#[cfg(test)]
mod tests {
    use super::*;
    use proto::messages::{AgentMessage, PoseUpdate, Telemetry, Teleop};

    #[test]
    fn the_largest_pose_and_telemetry_fit_where_they_wait() {
        // Every field at its widest: quinn refuses a datagram larger than the room for it.
        let pose = AgentMessage::Pose(PoseUpdate {
            seq: u64::MAX,
            stamp: f64::MAX,
            pose: proto::geometry::Pose2 {
                x: f64::MAX,
                y: f64::MAX,
                theta: f64::MAX,
            },
            covariance: [f64::MAX; 9],
            sent_wall_time: f64::MAX,
        });
        let telemetry = AgentMessage::Telemetry(Telemetry {
            seq: u64::MAX,
            stamp: f64::MAX,
            commanded: Teleop {
                linear: f64::MAX,
                angular: f64::MAX,
            },
            nearest_obstacle: Some(f64::MAX),
            safety_stop: true,
            battery: Some(f64::MAX),
            slam_real_time_factor: f64::MAX,
            roll_pitch: [f64::MAX; 2],
        });
        // quinn's own count for each datagram waiting.
        let overhead = std::mem::size_of::<bytes::Bytes>();
        let size = |m: &AgentMessage| proto::codec::encode_datagram(m).unwrap().len() + overhead;
        let (pose, telemetry) = (size(&pose), size(&telemetry));
        assert!(
            2 * pose + telemetry <= AGENT_DATAGRAMS_WAITING,
            "two poses of {pose} bytes and a telemetry of {telemetry} do not fit in {AGENT_DATAGRAMS_WAITING}"
        );
        // And no more than three poses wait: a fourth would be a tenth of a second old.
        assert!(4 * pose > AGENT_DATAGRAMS_WAITING, "a pose is {pose} bytes");
    }
}
