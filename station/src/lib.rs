//! The operator's station. Today: the link to the robot ([`link`]: QUIC client on its own tokio
//! thread, talking to the rest by channels), the mirror of what the robot told it ([`state`]),
//! and scripted teleop ([`script`]) for headless use and tests.

pub mod link;
pub mod script;
pub mod state;
