//! The agent's side of the link: a QUIC server (its own tokio runtime on its own thread) that
//! lets in authorised stations, shakes hands, turns their commands into [`LinkEvent`]s for the
//! runtime, and sends what the runtime publishes: control traffic on each station's control
//! stream, pose and telemetry as datagrams (latest wins).

pub mod map_sync;
mod server;

pub use server::{Link, LinkConfig, LinkError};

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
