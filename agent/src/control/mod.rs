//! What the robot is allowed to do with its motors: the command arbiter decides whose velocity
//! counts (teleop, autonomy, stopped, e-stop), and the safety layer then limits it by what the
//! laser sees. Data flows one way: commands → arbiter → safety → motors.

pub mod arbiter;
pub mod safety;

pub use crate::sense::Twist;

/// Why the motors get less than was asked, or nothing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Hold {
    /// The emergency stop is latched.
    EStop,
    /// The robot is in the stopped mode.
    Stopped,
    /// No fresh teleop command within the deadman time.
    Deadman,
    /// The controlling station's link is gone.
    LinkLost,
    /// Autonomy gave no command (or failed).
    NoAutonomy,
    /// No laser scan recent enough to drive by.
    NoScan,
    /// An obstacle this far (m) along the way limits the speed.
    Obstacle(f64),
    /// The way ahead lies outside the laser's view: crawling.
    Blind,
    /// Standing still to take a keyframe ("scan here").
    Scanning,
    /// A stage of the robot's pipeline (named) has failed.
    Fault(&'static str),
    /// A sensor (named) has gone quiet.
    Quiet(&'static str),
}

impl std::fmt::Display for Hold {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Hold::EStop => write!(f, "the e-stop is latched"),
            Hold::Stopped => write!(f, "the robot is in the stopped mode"),
            Hold::Deadman => write!(f, "no fresh teleop command: stopped"),
            Hold::LinkLost => write!(f, "the controlling station's link is gone: stopped"),
            Hold::NoAutonomy => write!(f, "autonomy gave no command: stopped"),
            Hold::NoScan => write!(f, "no recent laser scan to drive by: stopped"),
            Hold::Obstacle(d) => write!(f, "an obstacle {d:.2} m along the way limits the speed"),
            Hold::Blind => write!(f, "the way is outside the laser's view: crawling"),
            Hold::Scanning => write!(f, "standing still to take a keyframe"),
            Hold::Fault(stage) => write!(f, "the {stage} stage has failed: stopped"),
            Hold::Quiet(sensor) => write!(f, "the {sensor} has gone quiet: stopped"),
        }
    }
}
