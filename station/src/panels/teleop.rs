//! Driving: the keyboard (WASD or arrows; held keys send commands at up to 40 Hz, release stops),
//! an on-screen pad, the speed limit, the autonomy buttons and "scan here".

use super::Action;
use crate::robot::Robot;
use egui::{Key, vec2};
use proto::messages::{CommandBody, Mode, Strategy, Teleop};
use std::time::{Duration, Instant};

/// Teleop commands are renewed this often while driving (at most; a window drawing at 60 Hz
/// sends every second frame): see [`crate::link::TELEOP_PERIOD`].
pub const TELEOP_PERIOD: Duration = crate::link::TELEOP_PERIOD;

/// The operator's driving, as it stands.
#[derive(Clone, Debug)]
pub struct TeleopState {
    /// Top forward speed asked (m/s).
    pub speed_limit: f64,
    /// Top turn rate asked (rad/s).
    pub turn_limit: f64,
    /// The pad's direction this frame (forward, left), each −1 to 1.
    pad: [f64; 2],
    /// When the last teleop command went out, and whether it asked for motion.
    last_sent: Option<(Instant, bool)>,
}

impl Default for TeleopState {
    fn default() -> Self {
        Self {
            speed_limit: 0.4,
            turn_limit: 0.8,
            pad: [0.0; 2],
            last_sent: None,
        }
    }
}

impl TeleopState {
    /// The velocity the keys and pad ask for now.
    fn wanted(&self, ctx: &egui::Context) -> Teleop {
        let mut dir = self.pad;
        if !ctx.egui_wants_keyboard_input() {
            ctx.input(|i| {
                let down = |a: Key, b: Key| i.key_down(a) || i.key_down(b);
                if down(Key::W, Key::ArrowUp) {
                    dir[0] += 1.0;
                }
                if down(Key::S, Key::ArrowDown) {
                    dir[0] -= 1.0;
                }
                if down(Key::A, Key::ArrowLeft) {
                    dir[1] += 1.0;
                }
                if down(Key::D, Key::ArrowRight) {
                    dir[1] -= 1.0;
                }
            });
        }
        Teleop {
            linear: dir[0].clamp(-1.0, 1.0) * self.speed_limit,
            angular: dir[1].clamp(-1.0, 1.0) * self.turn_limit,
        }
    }

    /// The teleop command to send now, if any: motion every [`TELEOP_PERIOD`] while asked,
    /// one stop when it ends.
    pub fn step(&mut self, ctx: &egui::Context, now: Instant) -> Option<Teleop> {
        let wanted = self.wanted(ctx);
        self.pad = [0.0; 2];
        let moving = wanted.linear != 0.0 || wanted.angular != 0.0;
        let due = match self.last_sent {
            None => moving,
            Some((_, false)) => moving,
            Some((at, true)) => !moving || now.duration_since(at) >= TELEOP_PERIOD,
        };
        if moving {
            // Keep frames coming while a key is held, even if nothing else changes.
            ctx.request_repaint_after(TELEOP_PERIOD / 2);
        }
        due.then(|| {
            self.last_sent = Some((now, moving));
            wanted
        })
    }
}

/// Draws the panel.
pub fn show(
    ui: &mut egui::Ui,
    teleop: &mut TeleopState,
    robot: Option<(usize, &Robot)>,
    actions: &mut Vec<Action>,
) {
    let Some((index, robot)) = robot else {
        ui.label("no robot");
        return;
    };
    if !robot.has_base() {
        // A laser carried by hand or pushed: nothing to drive, the map is all there is.
        ui.heading("No base");
        ui.label("this robot is a laser with no base: it maps only");
    } else {
        drive_and_mode(ui, teleop, index, robot, actions);
    }
    ui.separator();
    if ui.button("Scan here").clicked() {
        actions.push(Action::Command(index, CommandBody::ScanHere));
    }
    if robot.we_control() {
        if ui.button("Release control").clicked() {
            actions.push(Action::Command(index, CommandBody::ReleaseControl));
        }
    } else if ui.button("Take control").clicked() {
        actions.push(Action::Command(index, CommandBody::TakeControl));
    }
}

/// The pad, the speed limits and the modes: for a robot with a base.
fn drive_and_mode(
    ui: &mut egui::Ui,
    teleop: &mut TeleopState,
    index: usize,
    robot: &Robot,
    actions: &mut Vec<Action>,
) {
    ui.heading("Drive");
    ui.label("WASD or arrow keys; release to stop");
    let pad_button = |ui: &mut egui::Ui, text: &str| {
        ui.add(egui::Button::new(text).min_size(vec2(44.0, 36.0)))
            .is_pointer_button_down_on()
    };
    egui::Grid::new("pad")
        .spacing(vec2(4.0, 4.0))
        .show(ui, |ui| {
            ui.label("");
            if pad_button(ui, "fwd") {
                teleop.pad[0] = 1.0;
            }
            ui.label("");
            ui.end_row();
            if pad_button(ui, "left") {
                teleop.pad[1] = 1.0;
            }
            if pad_button(ui, "stop") {
                teleop.pad = [0.0; 2];
            }
            if pad_button(ui, "right") {
                teleop.pad[1] = -1.0;
            }
            ui.end_row();
            ui.label("");
            if pad_button(ui, "back") {
                teleop.pad[0] = -1.0;
            }
            ui.end_row();
        });
    ui.add(egui::Slider::new(&mut teleop.speed_limit, 0.05..=1.0).text("m/s"));
    ui.add(egui::Slider::new(&mut teleop.turn_limit, 0.1..=2.0).text("rad/s"));
    ui.separator();
    ui.heading("Mode");
    let mode = robot.mode();
    let mut mode_button = |ui: &mut egui::Ui, label: &str, m: Mode| {
        if ui.selectable_label(mode == Some(m), label).clicked() {
            actions.push(Action::Command(index, CommandBody::SetMode(m)));
        }
    };
    mode_button(ui, "Teleop", Mode::Teleop);
    mode_button(ui, "Autonomy: search", Mode::Autonomy(Strategy::Search));
    mode_button(
        ui,
        "Autonomy: left wall",
        Mode::Autonomy(Strategy::WallFollowLeft),
    );
    mode_button(
        ui,
        "Autonomy: right wall",
        Mode::Autonomy(Strategy::WallFollowRight),
    );
    mode_button(ui, "Autonomy: frontier", Mode::Autonomy(Strategy::Frontier));
    mode_button(ui, "Stop", Mode::Stopped);
}
