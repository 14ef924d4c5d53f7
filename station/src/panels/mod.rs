//! The panels around the views: each reads the robots' state and says what the operator asked
//! ([`Action`]); the app carries it out.

pub mod landmarks;
pub mod teleop;
pub mod timeline;
pub mod top_bar;

use proto::messages::CommandBody;

/// What the operator asked for in a panel.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    /// Send this command to this robot.
    Command(usize, CommandBody),
    /// Latch the e-stop of every robot.
    EStopAll,
    /// Make this robot the one driven and followed.
    Activate(usize),
    /// Select this landmark of this robot (and centre the views on it).
    Select(usize, u64),
}
