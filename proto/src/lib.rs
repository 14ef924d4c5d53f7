//! The wire protocol between the robot's agent and the operator stations.
//!
//! Everything that crosses the link is defined here: the message catalogue ([`messages`]), the
//! handshake and its version check ([`handshake`]), map tiles with revisions and content hashes
//! ([`tiles`]), RGB-D keyframes ([`keyframe`]), and the one codec that turns them into bytes
//! ([`codec`]: bincode 2 in length-prefixed frames with a hard size cap), and how the two ends know
//! each other ([`identity`]: certificates known by fingerprint; [`tls`]: the TLS configurations
//! that check them). The transport (QUIC) is the agent's and the station's business; this crate
//! never touches a socket.
//!
//! Units are SI and frames follow REP-103: poses are in the `map` frame, x forward, y left, z up,
//! angles counter-clockwise, times in seconds of the robot's clock.

pub mod codec;
pub mod geometry;
pub mod handshake;
pub mod identity;
pub mod keyframe;
pub mod messages;
pub mod tiles;
pub mod tls;

pub use codec::CodecError;
pub use handshake::PROTOCOL_VERSION;
pub use messages::{AgentMessage, StationMessage};
