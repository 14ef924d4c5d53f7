//! What moves the robot: the answer to a command (arbiter and landmarks), the velocity for the
//! motors (the arbiter's, limited by the safety layer) and "scan here", which holds the robot
//! still until its keyframe is taken.

use super::landmarks::LandmarkStore;
use crate::control::arbiter::{Arbiter, ArbiterConfig, StationId};
use crate::control::safety::{self, SafetyConfig, Surroundings};
use crate::control::{Hold, Twist};
use proto::messages::{AckResult, AgentMessage, CommandBody};

/// What the robot answers a command from `station` (named `name`) at `now`, with the arbiter
/// and the landmarks updated, and what to tell every station of it .
pub fn decide(
    arbiter: &mut Arbiter,
    landmarks: &mut LandmarkStore,
    station: StationId,
    name: &str,
    now: f64,
    command: &proto::messages::Command,
) -> (AckResult, Option<AgentMessage>) {
    let outcome = match &command.body {
        CommandBody::MarkLandmark(mark) => landmarks.mark(mark, name, now).map(Some),
        CommandBody::EditLandmark(edit) => landmarks.edit(edit, name).map(Some),
        _ => {
            return (
                arbiter
                    .handle(station, name, now, command)
                    .unwrap_or(AckResult::Done),
                None,
            );
        }
    };
    match outcome {
        Ok(news) => (AckResult::Done, news),
        Err(why) => (AckResult::Refused(why), None),
    }
}

/// The velocity for the motors at `now` : the arbiter's
/// (teleop valid until the next control step, or what autonomy asks), limited by the safety
/// layer.
pub fn motor_command(
    arbiter: &Arbiter,
    safety: &SafetyConfig,
    surroundings: &Surroundings,
    now: f64,
    control_period: f64,
    autonomy: Option<Twist>,
) -> (Twist, Twist, Option<Hold>, Option<Hold>) {
    let (asked, arbiter_hold) = arbiter.velocity(now + control_period, autonomy);
    let (safe, safety_hold) = safety::limit(safety, surroundings, asked, now);
    (asked, safe, arbiter_hold, safety_hold)
}

/// "Scan here": the robot stands still from the command until its keyframe is taken, which is
/// asked once it has had time to brake to a stop.
#[derive(Clone, Copy, Debug, Default)]
pub struct ScanHere {
    /// When to take the frame (s), while a scan is under way.
    frame_at: Option<f64>,
    requested: bool,
    /// When the frame was asked for (s).
    requested_at: Option<f64>,
}

/// How long the robot stands for a keyframe's frame once it is asked (s): a camera that does
/// not answer (unplugged, or none on the body) must not hold the robot for ever.
pub const FRAME_WAIT: f64 = 3.0;

impl ScanHere {
    /// A scan was asked at `now`.
    pub fn asked(&mut self, now: f64, safety: &SafetyConfig, arbiter: &ArbiterConfig) {
        if self.frame_at.is_none() {
            let braking = arbiter.max_linear / safety.braking.max(1e-3) + safety.reaction_time;
            self.frame_at = Some(now + braking);
            self.requested = false;
        }
    }

    /// The motors' command while a scan is under way: nothing.
    pub fn hold(&self, command: Twist, hold: Option<Hold>) -> (Twist, Option<Hold>) {
        if self.frame_at.is_some() {
            (Twist::ZERO, Some(Hold::Scanning))
        } else {
            (command, hold)
        }
    }

    /// Whether to ask the camera for the frame now (once per scan).
    pub fn frame_due(&mut self, now: f64) -> bool {
        if self.frame_at.is_some_and(|t| now >= t) && !self.requested {
            self.requested = true;
            self.requested_at = Some(now);
            return true;
        }
        false
    }

    /// Whether the frame asked for has not come within [`FRAME_WAIT`]: the scan is then given
    /// up, and the robot may move again.
    pub fn given_up(&mut self, now: f64) -> bool {
        if self.requested_at.is_some_and(|t| now - t > FRAME_WAIT) {
            self.done();
            return true;
        }
        false
    }

    /// Whether a scan is under way: the robot brakes, stands, and waits for its frame.
    pub fn under_way(&self) -> bool {
        self.frame_at.is_some()
    }

    /// Whether the next RGB-D frame is the scan's.
    pub fn waiting_for_frame(&self) -> bool {
        self.requested
    }

    /// The keyframe is taken: the robot may move again.
    pub fn done(&mut self) {
        *self = Self::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scan_whose_frame_never_comes_is_given_up_and_the_robot_moves_on() {
        let (safety, arbiter) = (SafetyConfig::default(), ArbiterConfig::default());
        let mut scan = ScanHere::default();
        scan.asked(0.0, &safety, &arbiter);
        let drive = Twist {
            linear: 0.3,
            angular: 0.0,
        };
        assert_eq!(scan.hold(drive, None).1, Some(Hold::Scanning));
        // Braked, the frame is asked for once.
        let asked_at = (0..200)
            .map(|k| f64::from(k) * 0.05)
            .find(|&t| scan.frame_due(t))
            .expect("the frame asked for");
        assert!(!scan.frame_due(asked_at + 0.05));
        assert!(!scan.given_up(asked_at + FRAME_WAIT - 0.1));
        assert!(scan.under_way());
        assert!(scan.given_up(asked_at + FRAME_WAIT + 0.1));
        assert!(!scan.under_way());
        assert_eq!(scan.hold(drive, None), (drive, None));
    }
}
