//! The command arbiter: which station controls the robot, which mode it is in, and so which
//! velocity reaches the safety layer. Every rule errs towards standing still: a teleop command
//! lives only for the deadman time, the e-stop is latched until the controlling station releases
//! it (and the robot then waits, stopped), and losing the controller's link stops teleop.

use super::{Hold, Twist};
use proto::messages::{AckResult, Command, CommandBody, Mode};
use serde::{Deserialize, Serialize};

/// Identifies one station connection.
pub type StationId = u64;

/// Arbiter settings (`[arbiter]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArbiterConfig {
    /// A teleop command drives the robot for this long (s) unless renewed: a quarter second, so
    /// that a link cut a moment after a command arrived has the base told to stop within 0.3 s
    /// (the loop's next step and the body's command path take the rest), while a station's
    /// 10 Hz teleop may lose one packet without a stutter.
    pub deadman: f64,
    /// Fastest forward or backward speed a command may ask (m/s).
    pub max_linear: f64,
    /// Fastest turn a command may ask (rad/s).
    pub max_angular: f64,
    /// Keep exploring when the controlling station's link is lost (the robot may have driven out
    /// of radio range and come back into it); false stops it.
    pub autonomy_without_link: bool,
}

impl Default for ArbiterConfig {
    fn default() -> Self {
        Self {
            deadman: 0.25,
            max_linear: 0.5,
            max_angular: 1.5,
            autonomy_without_link: true,
        }
    }
}

/// The latest teleop command: its sequence number, when it arrived (s) and what it asked.
#[derive(Clone, Copy, Debug, PartialEq)]
struct TeleopCommand {
    seq: u64,
    time: f64,
    velocity: Twist,
}

/// Decides whose command moves the robot.
#[derive(Clone, Debug)]
pub struct Arbiter {
    config: ArbiterConfig,
    mode: Mode,
    controller: Option<(StationId, String)>,
    estop: bool,
    teleop: Option<TeleopCommand>,
    /// Highest teleop sequence number seen from the controller.
    last_teleop_seq: Option<u64>,
    /// Whether there is a base to drive (false: a laser carried by hand; map only).
    has_base: bool,
    /// The sequence number of each station's latest e-stop taken. An e-stop may come as a
    /// datagram and overtake a release or a mode the station sent before it on the control
    /// stream; those, arriving after, must not undo it.
    estop_seqs: std::collections::HashMap<StationId, u64>,
}

/// Why a release or a mode sent before the station's latest e-stop is refused.
pub const BEFORE_ESTOP: &str = "sent before this station's latest e-stop, which stands";

/// Why a robot with no base refuses to be driven.
pub const NO_BASE: &str = "this robot has no base: it maps only";

impl Arbiter {
    /// Stopped, no station in control, e-stop released.
    pub fn new(config: ArbiterConfig) -> Self {
        Self {
            config,
            mode: Mode::Stopped,
            controller: None,
            estop: false,
            teleop: None,
            last_teleop_seq: None,
            has_base: true,
            estop_seqs: std::collections::HashMap::new(),
        }
    }

    /// An arbiter for a body with no base: it stays stopped, refusing teleop and autonomy.
    pub fn without_base(mut self) -> Self {
        self.has_base = false;
        self.mode = Mode::Stopped;
        self
    }

    /// Whether there is a base to drive.
    pub fn has_base(&self) -> bool {
        self.has_base
    }

    /// Puts the robot in `mode` with no station in control: a robot let loose on its own (an
    /// exploration run with no operator). A station that connects later takes control as usual.
    pub fn let_loose(&mut self, mode: Mode) {
        if self.has_base {
            self.mode = mode;
        }
    }

    /// The mode in force.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The station in control, with its name.
    pub fn controller(&self) -> Option<(StationId, &str)> {
        self.controller
            .as_ref()
            .map(|(id, name)| (*id, name.as_str()))
    }

    /// Whether the e-stop is latched.
    pub fn estop_latched(&self) -> bool {
        self.estop
    }

    fn is_controller(&self, station: StationId) -> bool {
        self.controller
            .as_ref()
            .is_some_and(|(id, _)| *id == station)
    }

    fn forget_teleop(&mut self) {
        self.teleop = None;
    }

    /// Handles a command from `station` (named `name`) arriving at `now` (s, robot clock).
    /// Returns the answer for the station, or `None` for commands that are not the arbiter's
    /// (landmarks); `ScanHere` is answered only as to whether the station may ask it.
    pub fn handle(
        &mut self,
        station: StationId,
        name: &str,
        now: f64,
        command: &Command,
    ) -> Option<AckResult> {
        let refuse = |why: &str| Some(AckResult::Refused(why.to_string()));
        let controls = self.is_controller(station);
        let not_controller = || {
            refuse(match &self.controller {
                Some((_, holder)) => {
                    return Some(AckResult::Refused(format!(
                        "station \"{holder}\" holds control: take control first"
                    )));
                }
                None => "no station holds control: take control first",
            })
        };
        let before_estop = self
            .estop_seqs
            .get(&station)
            .is_some_and(|estop| command.seq < *estop);
        if before_estop
            && matches!(
                command.body,
                CommandBody::ReleaseEStop | CommandBody::SetMode(_)
            )
        {
            return refuse(BEFORE_ESTOP);
        }
        match &command.body {
            CommandBody::TakeControl => {
                // Taking over is explicit: the new controller starts from standing still.
                self.controller = Some((station, name.to_string()));
                self.forget_teleop();
                self.last_teleop_seq = None;
                Some(AckResult::Done)
            }
            CommandBody::ReleaseControl => {
                if !controls {
                    return not_controller();
                }
                self.release_controller();
                Some(AckResult::Done)
            }
            CommandBody::EStop => {
                // Anyone watching may stop the robot.
                self.estop = true;
                let latest = self.estop_seqs.entry(station).or_insert(command.seq);
                *latest = (*latest).max(command.seq);
                self.forget_teleop();
                Some(AckResult::Done)
            }
            CommandBody::ReleaseEStop => {
                if !controls {
                    return not_controller();
                }
                // Released, the robot waits, stopped, for the operator to choose a mode again.
                self.estop = false;
                self.mode = Mode::Stopped;
                self.forget_teleop();
                Some(AckResult::Done)
            }
            CommandBody::SetMode(mode) => {
                if !controls {
                    return not_controller();
                }
                if !self.has_base && *mode != Mode::Stopped {
                    return refuse(NO_BASE);
                }
                self.mode = *mode;
                self.forget_teleop();
                Some(AckResult::Done)
            }
            CommandBody::Teleop(t) => {
                if !controls {
                    return not_controller();
                }
                if !self.has_base {
                    return refuse(NO_BASE);
                }
                if self.estop {
                    return refuse("the e-stop is latched: release it first");
                }
                if self.mode != Mode::Teleop {
                    return refuse("the robot is not in teleop mode");
                }
                if !(t.linear.is_finite() && t.angular.is_finite()) {
                    return refuse("teleop velocity is not a finite number");
                }
                if self.last_teleop_seq.is_some_and(|last| command.seq <= last) {
                    return refuse("stale teleop command: a newer one has arrived");
                }
                self.last_teleop_seq = Some(command.seq);
                let c = &self.config;
                self.teleop = Some(TeleopCommand {
                    seq: command.seq,
                    time: now,
                    velocity: Twist {
                        linear: t.linear.clamp(-c.max_linear, c.max_linear),
                        angular: t.angular.clamp(-c.max_angular, c.max_angular),
                    },
                });
                Some(AckResult::Done)
            }
            CommandBody::ScanHere => {
                if !controls {
                    return not_controller();
                }
                Some(AckResult::Done)
            }
            CommandBody::MarkLandmark(_) | CommandBody::EditLandmark(_) => None,
        }
    }

    fn release_controller(&mut self) {
        self.controller = None;
        self.forget_teleop();
        self.last_teleop_seq = None;
        if self.mode == Mode::Teleop {
            self.mode = Mode::Stopped;
        }
    }

    /// The link to `station` is gone. If it held control: teleop stops at once; autonomy goes on
    /// or stops as configured.
    pub fn disconnected(&mut self, station: StationId) {
        self.estop_seqs.remove(&station);
        if !self.is_controller(station) {
            return;
        }
        self.release_controller();
        if matches!(self.mode, Mode::Autonomy(_)) && !self.config.autonomy_without_link {
            self.mode = Mode::Stopped;
        }
    }

    /// The velocity to hand the safety layer at `now`, given what autonomy asks (if it runs),
    /// and why it is less than asked, if it is.
    pub fn velocity(&self, now: f64, autonomy: Option<Twist>) -> (Twist, Option<Hold>) {
        if self.estop {
            return (Twist::ZERO, Some(Hold::EStop));
        }
        let c = &self.config;
        let clamp = |v: Twist| Twist {
            linear: v.linear.clamp(-c.max_linear, c.max_linear),
            angular: v.angular.clamp(-c.max_angular, c.max_angular),
        };
        match self.mode {
            Mode::Stopped => (Twist::ZERO, Some(Hold::Stopped)),
            Mode::Teleop => match self.teleop {
                // A command from the future (clock trouble) is as untrustworthy as a stale one.
                Some(t) if now >= t.time && now - t.time <= c.deadman => (t.velocity, None),
                _ if self.controller.is_none() => (Twist::ZERO, Some(Hold::LinkLost)),
                _ => (Twist::ZERO, Some(Hold::Deadman)),
            },
            Mode::Autonomy(_) => match autonomy {
                Some(v) if v.linear.is_finite() && v.angular.is_finite() => (clamp(v), None),
                _ => (Twist::ZERO, Some(Hold::NoAutonomy)),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proto::messages::{Strategy, Teleop};

    fn cmd(seq: u64, body: CommandBody) -> Command {
        Command { seq, body }
    }

    fn drive(seq: u64, linear: f64) -> Command {
        cmd(
            seq,
            CommandBody::Teleop(Teleop {
                linear,
                angular: 0.0,
            }),
        )
    }

    fn teleop_by(station: StationId) -> Arbiter {
        let mut a = Arbiter::new(ArbiterConfig::default());
        assert_eq!(
            a.handle(station, "op", 0.0, &cmd(1, CommandBody::TakeControl)),
            Some(AckResult::Done)
        );
        assert_eq!(
            a.handle(
                station,
                "op",
                0.0,
                &cmd(2, CommandBody::SetMode(Mode::Teleop))
            ),
            Some(AckResult::Done)
        );
        a
    }

    #[test]
    fn a_robot_with_no_base_refuses_to_be_driven_but_takes_the_rest() {
        let mut a = Arbiter::new(ArbiterConfig::default()).without_base();
        a.let_loose(Mode::Autonomy(Strategy::Frontier));
        assert_eq!(a.mode(), Mode::Stopped);
        assert_eq!(
            a.handle(1, "op", 0.0, &cmd(1, CommandBody::TakeControl)),
            Some(AckResult::Done)
        );
        for mode in [Mode::Teleop, Mode::Autonomy(Strategy::Frontier)] {
            assert_eq!(
                a.handle(1, "op", 0.0, &cmd(2, CommandBody::SetMode(mode))),
                Some(AckResult::Refused(NO_BASE.into()))
            );
        }
        assert_eq!(
            a.handle(1, "op", 0.0, &drive(3, 0.3)),
            Some(AckResult::Refused(NO_BASE.into()))
        );
        assert_eq!(a.velocity(0.1, None), (Twist::ZERO, Some(Hold::Stopped)));
        assert_eq!(
            a.handle(1, "op", 0.0, &cmd(4, CommandBody::EStop)),
            Some(AckResult::Done)
        );
    }

    #[test]
    fn a_release_or_mode_sent_before_an_e_stop_that_overtook_it_does_not_undo_it() {
        // The station released (7) and chose teleop (8) on the control stream, then pressed
        // the e-stop (9), whose datagram came first.
        let mut a = teleop_by(1);
        assert_eq!(
            a.handle(1, "op", 1.0, &cmd(9, CommandBody::EStop)),
            Some(AckResult::Done)
        );
        for (seq, body) in [
            (7, CommandBody::ReleaseEStop),
            (8, CommandBody::SetMode(Mode::Teleop)),
        ] {
            assert_eq!(
                a.handle(1, "op", 1.1, &cmd(seq, body)),
                Some(AckResult::Refused(BEFORE_ESTOP.into()))
            );
        }
        assert!(a.estop_latched());
        assert_eq!(a.velocity(1.1, None), (Twist::ZERO, Some(Hold::EStop)));
        // The e-stop's own copy on the stream changes nothing; a release sent after it frees.
        a.handle(1, "op", 1.2, &cmd(9, CommandBody::EStop));
        assert_eq!(
            a.handle(1, "op", 1.3, &cmd(10, CommandBody::ReleaseEStop)),
            Some(AckResult::Done)
        );
        assert!(!a.estop_latched());
        // Another station's numbers are its own.
        a.handle(1, "op", 1.4, &cmd(11, CommandBody::EStop));
        a.handle(2, "observer", 1.5, &cmd(1, CommandBody::TakeControl));
        assert_eq!(
            a.handle(2, "observer", 1.6, &cmd(2, CommandBody::ReleaseEStop)),
            Some(AckResult::Done)
        );
    }

    #[test]
    fn teleop_lives_only_for_the_deadman_time() {
        let mut a = teleop_by(1);
        assert_eq!(a.velocity(0.0, None), (Twist::ZERO, Some(Hold::Deadman)));
        assert_eq!(
            a.handle(1, "op", 1.0, &drive(3, 0.3)),
            Some(AckResult::Done)
        );
        assert_eq!(a.velocity(1.2, None).0.linear, 0.3);
        assert_eq!(a.velocity(1.24, None).0.linear, 0.3);
        assert_eq!(a.velocity(1.26, None), (Twist::ZERO, Some(Hold::Deadman)));
        // Too fast is clamped; an old sequence number is refused and changes nothing.
        a.handle(1, "op", 2.0, &drive(4, 9.0));
        assert_eq!(a.velocity(2.0, None).0.linear, 0.5);
        assert!(matches!(
            a.handle(1, "op", 2.1, &drive(4, 0.1)),
            Some(AckResult::Refused(_))
        ));
        assert!(matches!(
            a.handle(1, "op", 2.1, &drive(5, f64::NAN)),
            Some(AckResult::Refused(_))
        ));
        assert_eq!(a.velocity(2.1, None).0.linear, 0.5);
    }

    #[test]
    fn observers_cannot_drive_but_can_stop_and_only_the_controller_releases() {
        let mut a = teleop_by(1);
        let refused = a.handle(2, "observer", 0.0, &drive(1, 0.3));
        assert!(
            matches!(&refused, Some(AckResult::Refused(why)) if why.contains("\"op\" holds control")),
            "{refused:?}"
        );
        a.handle(1, "op", 0.0, &drive(3, 0.3));
        assert_eq!(
            a.handle(2, "observer", 0.1, &cmd(2, CommandBody::EStop)),
            Some(AckResult::Done)
        );
        assert_eq!(a.velocity(0.1, None), (Twist::ZERO, Some(Hold::EStop)));
        assert!(matches!(
            a.handle(2, "observer", 0.2, &cmd(3, CommandBody::ReleaseEStop)),
            Some(AckResult::Refused(_))
        ));
        assert!(matches!(
            a.handle(1, "op", 0.2, &drive(4, 0.3)),
            Some(AckResult::Refused(_))
        ));
        assert_eq!(
            a.handle(1, "op", 0.3, &cmd(5, CommandBody::ReleaseEStop)),
            Some(AckResult::Done)
        );
        // Released, it waits stopped: the operator chooses a mode again.
        assert_eq!(a.mode(), Mode::Stopped);
        assert_eq!(a.velocity(0.3, None), (Twist::ZERO, Some(Hold::Stopped)));
    }

    #[test]
    fn taking_over_is_explicit_and_starts_from_standing_still() {
        let mut a = teleop_by(1);
        a.handle(1, "op", 0.0, &drive(3, 0.3));
        assert_eq!(
            a.handle(2, "second", 0.1, &cmd(1, CommandBody::TakeControl)),
            Some(AckResult::Done)
        );
        assert_eq!(a.controller(), Some((2, "second")));
        assert_eq!(a.velocity(0.1, None).0, Twist::ZERO);
        assert!(matches!(
            a.handle(1, "op", 0.1, &drive(4, 0.3)),
            Some(AckResult::Refused(_))
        ));
        assert_eq!(
            a.handle(2, "second", 0.2, &drive(2, 0.2)),
            Some(AckResult::Done)
        );
        assert_eq!(a.velocity(0.25, None).0.linear, 0.2);
    }

    #[test]
    fn losing_the_link_stops_teleop_and_autonomy_goes_on_only_if_configured() {
        let mut a = teleop_by(1);
        a.handle(1, "op", 0.0, &drive(3, 0.3));
        a.disconnected(2);
        assert_eq!(
            a.velocity(0.1, None).0.linear,
            0.3,
            "an observer leaving changes nothing"
        );
        a.disconnected(1);
        assert_eq!(a.velocity(0.1, None), (Twist::ZERO, Some(Hold::Stopped)));
        assert_eq!(a.controller(), None);

        let explore = Mode::Autonomy(Strategy::Frontier);
        let ahead = Some(Twist {
            linear: 0.4,
            angular: 0.1,
        });
        for keep in [true, false] {
            let mut a = Arbiter::new(ArbiterConfig {
                autonomy_without_link: keep,
                ..ArbiterConfig::default()
            });
            a.handle(1, "op", 0.0, &cmd(1, CommandBody::TakeControl));
            a.handle(1, "op", 0.0, &cmd(2, CommandBody::SetMode(explore)));
            assert_eq!(a.velocity(0.5, ahead).0.linear, 0.4);
            assert_eq!(a.velocity(0.5, None).1, Some(Hold::NoAutonomy));
            a.disconnected(1);
            let moving = a.velocity(1.0, ahead).0.linear > 0.0;
            assert_eq!(moving, keep);
        }
    }
}
