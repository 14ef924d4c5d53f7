//! Victims and other landmarks: a list (numbered as on the map), and the selected one's state,
//! note and edits. Edits go to the agent, which holds the truth, and come back from it.

use super::Action;
use crate::render::cloud::pose_matrix;
use crate::robot::Robot;
use crate::views::map2d::{MapTool, landmark_colour};
use egui::{RichText, TextureHandle};
use glam::Vec3;
use proto::keyframe::Keyframe;
use proto::messages::{
    CommandBody, Landmark, LandmarkChange, LandmarkEdit, LandmarkKind, VictimState,
};
use std::collections::HashMap;

/// What the panel keeps between frames: the note being written, and the keyframe pictures
/// shown so far.
#[derive(Default)]
pub struct LandmarkPanel {
    /// The selected landmark's note as edited, with the landmark (robot, id) it is for.
    draft: Option<((usize, u64), String)>,
    /// Keyframe colour images as textures, by (robot, keyframe id); `None`: would not decode.
    pictures: HashMap<(usize, u64), Option<TextureHandle>>,
}

/// Farthest a keyframe may be from a landmark to count as showing it (m): beyond, a victim is a
/// few pixels.
const SEEN_WITHIN: f32 = 6.0;

/// Whether the keyframe's camera had `at` in its field of view, near enough.
pub fn keyframe_sees(keyframe: &Keyframe, at: Vec3) -> bool {
    let h = &keyframe.header;
    let p = pose_matrix(&h.camera_pose).inverse().transform_point3(at);
    let k = h.intrinsics;
    if p.z <= 0.1 || p.length() > SEEN_WITHIN {
        return false;
    }
    let u = k.fx as f32 * p.x / p.z + k.cx as f32;
    let v = k.fy as f32 * p.y / p.z + k.cy as f32;
    (0.0..k.width as f32).contains(&u) && (0.0..k.height as f32).contains(&v)
}

fn keyframes_showing<'a>(
    keyframes: impl Iterator<Item = &'a Keyframe>,
    landmark: &Landmark,
) -> Vec<&'a Keyframe> {
    // The agent's own evidence (checked against each keyframe's depth) comes first; a landmark
    // an operator marked has none, and the keyframes whose camera had it in view show it.
    if !landmark.evidence.is_empty() {
        return keyframes
            .filter(|k| landmark.evidence.contains(&k.header.id))
            .collect();
    }
    let at = Vec3::new(
        landmark.position.x as f32,
        landmark.position.y as f32,
        // A victim lies on the floor: look a little above it.
        landmark.position.z as f32 + 0.2,
    );
    keyframes.filter(|k| keyframe_sees(k, at)).collect()
}

fn kind_name(kind: LandmarkKind) -> &'static str {
    match kind {
        LandmarkKind::Victim => "victim",
        LandmarkKind::Hazard => "hazard",
        LandmarkKind::PointOfInterest => "point of interest",
    }
}

fn state_name(state: VictimState) -> &'static str {
    match state {
        VictimState::Unknown => "not judged",
        VictimState::Conscious => "conscious",
        VictimState::Unconscious => "unconscious",
        VictimState::Deceased => "deceased",
    }
}

/// Draws the panel; `editable` false (a review) shows the landmarks without the means to change
/// them.
pub fn show(
    ui: &mut egui::Ui,
    panel: &mut LandmarkPanel,
    robots: &[Robot],
    selected: Option<(usize, u64)>,
    tool: &mut MapTool,
    editable: bool,
    actions: &mut Vec<Action>,
) {
    ui.heading("Victims and landmarks");
    let marking = *tool == MapTool::MarkVictim;
    if editable
        && ui
            .selectable_label(marking, "Mark victim on map")
            .on_hover_text("then click the map where the victim is")
            .clicked()
    {
        *tool = if marking {
            MapTool::Select
        } else {
            MapTool::MarkVictim
        };
    }
    ui.separator();
    egui::ScrollArea::vertical()
        .max_height(ui.available_height() * 0.5)
        .show(ui, |ui| {
            for (r, robot) in robots.iter().enumerate() {
                for (n, l) in robot.mirror.landmarks.values().enumerate() {
                    let text = RichText::new(format!(
                        "{} {} ({:.1}, {:.1}) {}",
                        n + 1,
                        kind_name(l.kind),
                        l.position.x,
                        l.position.y,
                        if l.kind == LandmarkKind::Victim {
                            state_name(l.victim_state)
                        } else {
                            ""
                        }
                    ))
                    .color(landmark_colour(l.kind, l.victim_state));
                    if ui
                        .selectable_label(selected == Some((r, l.id)), text)
                        .clicked()
                    {
                        actions.push(Action::Select(r, l.id));
                    }
                }
            }
        });
    ui.separator();
    egui::ScrollArea::vertical()
        .id_salt("landmark details")
        .show(ui, |ui| {
            details(ui, panel, robots, selected, editable, actions)
        });
}

/// The selected landmark: its state, note, edits (if `editable`) and the keyframes that show
/// it.
fn details(
    ui: &mut egui::Ui,
    panel: &mut LandmarkPanel,
    robots: &[Robot],
    selected: Option<(usize, u64)>,
    editable: bool,
    actions: &mut Vec<Action>,
) {
    let Some((r, id)) = selected else {
        ui.label("select a landmark to judge it or write a note");
        return;
    };
    let Some(l) = robots
        .get(r)
        .and_then(|robot| robot.mirror.landmarks.get(&id))
    else {
        return;
    };
    let edit = |change| {
        Action::Command(
            r,
            CommandBody::EditLandmark(LandmarkEdit {
                id,
                base_revision: l.revision,
                change,
            }),
        )
    };
    ui.label(format!(
        "{} {id} by {}, found at {:.0} s",
        kind_name(l.kind),
        l.author,
        l.created
    ));
    if l.kind == LandmarkKind::Victim && !editable {
        ui.label(format!("state: {}", state_name(l.victim_state)));
    } else if l.kind == LandmarkKind::Victim {
        ui.horizontal_wrapped(|ui| {
            for state in [
                VictimState::Unknown,
                VictimState::Conscious,
                VictimState::Unconscious,
                VictimState::Deceased,
            ] {
                if ui
                    .selectable_label(l.victim_state == state, state_name(state))
                    .clicked()
                {
                    actions.push(edit(LandmarkChange::VictimState(state)));
                }
            }
        });
    }
    if editable {
        let draft = match &mut panel.draft {
            Some((key, text)) if *key == (r, id) => text,
            other => {
                *other = Some(((r, id), l.note.clone()));
                &mut other.as_mut().expect("just set").1
            }
        };
        ui.add(egui::TextEdit::multiline(draft).hint_text("note"));
        ui.horizontal(|ui| {
            if ui
                .add_enabled(*draft != l.note, egui::Button::new("Save note"))
                .clicked()
            {
                actions.push(edit(LandmarkChange::Note(draft.clone())));
            }
            if ui.button("Delete").clicked() {
                actions.push(edit(LandmarkChange::Remove));
            }
        });
    } else if !l.note.is_empty() {
        ui.label(format!("note: {}", l.note));
    }
    let robot = &robots[r];
    let showing = keyframes_showing(robot.mirror.keyframes.values().map(|k| &**k), l);
    if !showing.is_empty() {
        ui.label(format!("seen in {} keyframe(s):", showing.len()));
        // The latest three.
        for keyframe in showing.iter().rev().take(3) {
            let key = (r, keyframe.header.id);
            let picture = panel.pictures.entry(key).or_insert_with(|| {
                let rgb = keyframe.colour().ok()?;
                let k = keyframe.header.intrinsics;
                let image = egui::ColorImage::from_rgb([k.width as usize, k.height as usize], &rgb);
                Some(ui.ctx().load_texture(
                    format!("keyframe {} {}", key.0, key.1),
                    image,
                    egui::TextureOptions::LINEAR,
                ))
            });
            match picture {
                Some(texture) => {
                    let width = ui.available_width().min(260.0);
                    let size = texture.size_vec2() * (width / texture.size_vec2().x);
                    ui.image((texture.id(), size));
                    ui.label(format!(
                        "keyframe {} at {:.0} s",
                        key.1, keyframe.header.stamp
                    ));
                }
                None => {
                    ui.label(format!("keyframe {}: its image does not decode", key.1));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::cloud::camera_looking_along_x;
    use proto::keyframe::{Intrinsics, KeyframeHeader};

    #[test]
    fn a_keyframe_sees_what_is_ahead_of_its_camera_near_enough_and_in_its_field() {
        let (width, height) = (64u32, 48u32);
        let header = KeyframeHeader {
            id: 1,
            stamp: 0.0,
            camera_pose: camera_looking_along_x([0.0, 0.0, 0.5]),
            intrinsics: Intrinsics {
                fx: 50.0,
                fy: 50.0,
                cx: 31.5,
                cy: 23.5,
                width,
                height,
            },
            depth_scale: 0.001,
        };
        let pixels = (width * height) as usize;
        let k = Keyframe::pack(header, &vec![1000; pixels], &vec![0; 3 * pixels], 80).unwrap();
        assert!(keyframe_sees(&k, Vec3::new(3.0, 0.0, 0.2)));
        assert!(
            keyframe_sees(&k, Vec3::new(3.0, 1.5, 0.2)),
            "left of centre, in view"
        );
        assert!(!keyframe_sees(&k, Vec3::new(-3.0, 0.0, 0.2)), "behind");
        assert!(
            !keyframe_sees(&k, Vec3::new(3.0, 4.0, 0.2)),
            "outside the field of view"
        );
        assert!(!keyframe_sees(&k, Vec3::new(8.0, 0.0, 0.2)), "too far");
    }
}
