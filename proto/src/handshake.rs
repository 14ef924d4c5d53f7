//! The first exchange on the control stream: the station says who it is, which protocol it
//! speaks and what it already holds; the agent welcomes it or says why not.

use crate::messages::Holdings;
use serde::{Deserialize, Serialize};
use std::fmt;

/// The protocol this build speaks. Any change to a message's encoding bumps it: bincode has no
/// field names or tags to fall back on, so two versions never talk.
pub const PROTOCOL_VERSION: u32 = 5;

/// Magic bytes opening a hello, so that a peer speaking something else entirely is told so
/// instead of being decoded as garbage.
pub const MAGIC: [u8; 4] = *b"USR1";

/// The station's opening message.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Hello {
    /// Always [`MAGIC`].
    pub magic: [u8; 4],
    /// The protocol the station speaks.
    pub version: u32,
    /// A name for the operator's screen and the robot's log.
    pub station_name: String,
    /// What the station already holds (empty on a first connection): the agent sends the rest.
    pub holdings: Holdings,
}

impl Hello {
    /// A hello for this build's protocol.
    pub fn new(station_name: impl Into<String>, holdings: Holdings) -> Self {
        Self {
            magic: MAGIC,
            version: PROTOCOL_VERSION,
            station_name: station_name.into(),
            holdings,
        }
    }
}

/// The first two fields of any version's [`Hello`]: they are never to move, so an agent can read
/// them from a hello of any version and refuse it with a clear message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct HelloPrefix {
    /// Should be [`MAGIC`].
    pub magic: [u8; 4],
    /// The protocol the peer speaks.
    pub version: u32,
}

/// The agent's answer to a hello. Its encoding is frozen across versions, so that a station
/// of any version can read why it was refused.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum HelloReply {
    /// Welcome: the agent's version and the robot's name. The agent's state follows.
    Welcome {
        /// The protocol the agent speaks.
        agent_version: u32,
        /// The robot's name.
        robot_name: String,
    },
    /// Refused, with the reason in words for the operator.
    Refused {
        /// The protocol the agent speaks.
        agent_version: u32,
        /// Why.
        reason: String,
    },
}

/// Why a peer cannot be talked to.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Incompatible {
    /// The hello did not start with [`MAGIC`]: not this protocol at all.
    NotThisProtocol,
    /// Both speak this protocol, in different versions.
    Version {
        /// The version the agent speaks.
        agent: u32,
        /// The version the station speaks.
        station: u32,
    },
}

impl fmt::Display for Incompatible {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NotThisProtocol => {
                write!(f, "the peer does not speak the rescue-robot protocol")
            }
            Self::Version { agent, station } => write!(
                f,
                "protocol version mismatch: the agent speaks version {agent}, the station \
                 version {station}; run the same release on both"
            ),
        }
    }
}

impl std::error::Error for Incompatible {}

/// Checks a station's hello against this build (the agent's side of the handshake).
pub fn check(hello: &HelloPrefix) -> Result<(), Incompatible> {
    if hello.magic != MAGIC {
        return Err(Incompatible::NotThisProtocol);
    }
    if hello.version != PROTOCOL_VERSION {
        return Err(Incompatible::Version {
            agent: PROTOCOL_VERSION,
            station: hello.version,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn another_version_is_refused_with_both_numbers_in_the_message() {
        let full = Hello::new("laptop", Holdings::default());
        let mut hello = HelloPrefix {
            magic: full.magic,
            version: full.version,
        };
        assert_eq!(check(&hello), Ok(()));
        hello.version = PROTOCOL_VERSION + 1;
        let refusal = check(&hello).unwrap_err();
        let text = refusal.to_string();
        assert!(
            text.contains(&format!("version {PROTOCOL_VERSION}")),
            "{text}"
        );
        assert!(
            text.contains(&format!("version {}", PROTOCOL_VERSION + 1)),
            "{text}"
        );
        hello.magic = *b"HTTP";
        assert_eq!(check(&hello), Err(Incompatible::NotThisProtocol));
    }
}
