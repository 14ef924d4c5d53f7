//! The top bar: each robot with its link, latency, bandwidth and mode, and the e-stop, always
//! in sight.

use super::Action;
use crate::robot::Robot;
use crate::views::map2d::severity_colour;
use egui::{Color32, RichText, vec2};
use proto::messages::{CommandBody, Mode, Strategy};

/// A mode in words.
pub fn mode_name(mode: Option<Mode>) -> &'static str {
    match mode {
        None => "unknown",
        Some(Mode::Stopped) => "stopped",
        Some(Mode::Teleop) => "teleop",
        Some(Mode::Autonomy(Strategy::WallFollowLeft)) => "autonomy: left wall",
        Some(Mode::Autonomy(Strategy::WallFollowRight)) => "autonomy: right wall",
        Some(Mode::Autonomy(Strategy::Frontier)) => "autonomy: frontier",
        Some(Mode::Autonomy(Strategy::Search)) => "autonomy: search",
    }
}

/// Draws the bar; in a review there is no robot to stop, and it says so instead.
pub fn show(
    ui: &mut egui::Ui,
    robots: &[Robot],
    active: usize,
    review: bool,
    actions: &mut Vec<Action>,
) {
    ui.horizontal(|ui| {
        if review {
            ui.add_sized(
                vec2(190.0, 44.0),
                egui::Label::new(RichText::new("REVIEW").size(22.0).strong()),
            );
        } else {
            estop_button(ui, actions);
        }
        for (i, robot) in robots.iter().enumerate() {
            robot_state(ui, i, robot, i == active, review, actions);
        }
    });
}

fn estop_button(ui: &mut egui::Ui, actions: &mut Vec<Action>) {
    let estop = egui::Button::new(
        RichText::new("E-STOP (space)")
            .size(22.0)
            .strong()
            .color(Color32::WHITE),
    )
    .fill(Color32::from_rgb(200, 20, 20))
    .min_size(vec2(190.0, 44.0));
    if ui.add(estop).clicked() {
        actions.push(Action::EStopAll);
    }
}

fn robot_state(
    ui: &mut egui::Ui,
    i: usize,
    robot: &Robot,
    active: bool,
    review: bool,
    actions: &mut Vec<Action>,
) {
    ui.separator();
    let name = RichText::new(&robot.name).color(robot.colour).strong();
    if ui.selectable_label(active, name).clicked() {
        actions.push(Action::Activate(i));
    }
    ui.vertical(|ui| {
        let state = if review {
            "recorded".to_string()
        } else {
            robot.link_state()
        };
        let colour = if robot.is_live() || review {
            Color32::from_rgb(120, 220, 120)
        } else {
            Color32::from_rgb(255, 120, 80)
        };
        ui.label(RichText::new(state).color(colour));
        let latency = robot
            .latency_ms()
            .map_or("–".into(), |l| format!("{l:.0} ms"));
        ui.label(format!(
            "{latency} · {:.0} kB/s",
            robot.bandwidth() / 1000.0
        ));
        // What the window shows that is out of date, worst first, on one line in the worst's
        // colour (the bar keeps its height).
        let stale = robot.staleness(crate::link::wall_time());
        if let Some(worst) = stale.first() {
            let words: Vec<String> = stale.iter().map(|s| s.words()).collect();
            ui.label(RichText::new(words.join(" · ")).color(severity_colour(worst.severity)));
        }
    });
    ui.vertical(|ui| {
        let control = robot.mirror.control.as_ref();
        let latched = control.is_some_and(|c| c.estop_latched);
        if latched {
            ui.label(
                RichText::new("E-STOP LATCHED")
                    .color(Color32::from_rgb(255, 80, 80))
                    .strong(),
            );
            if !review && ui.button("Release e-stop").clicked() {
                actions.push(Action::Command(i, CommandBody::ReleaseEStop));
            }
        } else {
            if robot.has_base() {
                ui.label(format!("mode: {}", mode_name(robot.mode())));
            } else {
                ui.label(RichText::new("no base · mapping only").color(Color32::LIGHT_BLUE));
            }
            let holder = match control {
                Some(c) if c.you_control => "you control".to_string(),
                Some(c) => c
                    .controller
                    .as_ref()
                    .map_or("nobody controls".into(), |n| format!("{n} controls")),
                None => String::new(),
            };
            ui.label(holder);
        }
    });
    if let Some(t) = &robot.mirror.telemetry {
        ui.vertical(|ui| {
            if t.safety_stop {
                ui.label(RichText::new("safety stop").color(Color32::YELLOW));
            }
            if let Some(a) = &robot.mirror.autonomy {
                ui.label(format!(
                    "{} · {:.0} m² searched",
                    a.activity, a.searched_area
                ));
            }
        });
    }
}
