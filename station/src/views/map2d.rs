//! The 2D map view: every robot's map tiles, footprint, path, plan and Voronoi skeleton, and
//! the landmarks; pan (drag), zoom (scroll, about the cursor), follow the robot; a click marks a
//! victim (with the marking tool) or selects the landmark under it.

use crate::robot::Robot;
use crate::staleness::{Severity, Stream};
use egui::{Align2, Color32, FontId, Pos2, Rect, Sense, Shape, Stroke, Vec2, pos2, vec2};
use proto::messages::{LandmarkKind, VictimState};
use proto::tiles::TILE_SIDE;

/// What a click on the map does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MapTool {
    /// Selects the landmark under the cursor.
    Select,
    /// Marks a victim where clicked.
    MarkVictim,
}

/// What the operator did in the map view this frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MapAction {
    /// Mark a victim at this map point (m).
    Mark([f64; 2]),
    /// Select this landmark of this robot.
    Select(usize, u64),
}

/// The view's framing.
#[derive(Clone, Debug)]
pub struct MapView {
    /// Map point at the view's centre (m).
    pub centre: [f64; 2],
    /// Pixels per metre.
    pub scale: f32,
    /// Keep the active robot in the centre.
    pub follow: bool,
    /// What a click does.
    pub tool: MapTool,
    /// Draw the Voronoi skeleton when the agent sends it.
    pub show_voronoi: bool,
    /// Where the view was last drawn (points).
    pub rect: Rect,
}

impl Default for MapView {
    fn default() -> Self {
        Self {
            centre: [0.0, 0.0],
            scale: 40.0,
            follow: true,
            tool: MapTool::Select,
            show_voronoi: true,
            rect: Rect::from_min_size(Pos2::ZERO, vec2(1.0, 1.0)),
        }
    }
}

impl MapView {
    /// The screen point of a map point.
    pub fn to_screen(&self, p: [f64; 2]) -> Pos2 {
        let c = self.rect.center();
        pos2(
            c.x + ((p[0] - self.centre[0]) as f32) * self.scale,
            c.y - ((p[1] - self.centre[1]) as f32) * self.scale,
        )
    }

    /// The map point under a screen point.
    pub fn to_map(&self, s: Pos2) -> [f64; 2] {
        let c = self.rect.center();
        [
            self.centre[0] + f64::from((s.x - c.x) / self.scale),
            self.centre[1] - f64::from((s.y - c.y) / self.scale),
        ]
    }
}

/// The colour of a landmark's marker.
pub fn landmark_colour(kind: LandmarkKind, state: VictimState) -> Color32 {
    match (kind, state) {
        (LandmarkKind::Victim, VictimState::Deceased) => Color32::from_rgb(120, 120, 120),
        (LandmarkKind::Victim, VictimState::Unconscious) => Color32::from_rgb(255, 170, 0),
        (LandmarkKind::Victim, VictimState::Conscious) => Color32::from_rgb(60, 200, 90),
        (LandmarkKind::Victim, VictimState::Unknown) => Color32::from_rgb(235, 40, 40),
        (LandmarkKind::Hazard, _) => Color32::from_rgb(250, 220, 0),
        (LandmarkKind::PointOfInterest, _) => Color32::from_rgb(80, 160, 255),
    }
}

/// Draws the view into the rest of `ui` and says what the operator did.
pub fn show(
    ui: &mut egui::Ui,
    view: &mut MapView,
    robots: &[Robot],
    active: usize,
    selected: Option<(usize, u64)>,
) -> Option<MapAction> {
    let (rect, response) = ui.allocate_exact_size(ui.available_size(), Sense::click_and_drag());
    view.rect = rect;
    if response.dragged() {
        let d = response.drag_delta();
        view.centre[0] -= f64::from(d.x / view.scale);
        view.centre[1] += f64::from(d.y / view.scale);
        view.follow = false;
    }
    if response.hovered() {
        let scroll = ui.input(|i| i.smooth_scroll_delta.y);
        let zoom = ui.input(|i| i.zoom_delta()) * (scroll * 0.002).exp();
        if zoom != 1.0
            && let Some(cursor) = response.hover_pos()
        {
            // Zoom about the cursor: the map point under it stays under it.
            let before = view.to_map(cursor);
            view.scale = (view.scale * zoom).clamp(2.0, 400.0);
            let after = view.to_map(cursor);
            view.centre[0] += before[0] - after[0];
            view.centre[1] += before[1] - after[1];
        }
    }
    if view.follow
        && let Some(pose) = robots.get(active).and_then(|r| r.mirror.pose)
    {
        view.centre = [pose.pose.x, pose.pose.y];
    }
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 0.0, Color32::from_rgb(40, 44, 50));
    for robot in robots {
        draw_tiles(&painter, view, robot);
    }
    for (i, robot) in robots.iter().enumerate() {
        draw_robot(&painter, view, robot, i == active);
    }
    let mut action = None;
    for (i, robot) in robots.iter().enumerate() {
        for (n, l) in robot.mirror.landmarks.values().enumerate() {
            let at = view.to_screen([l.position.x, l.position.y]);
            let colour = landmark_colour(l.kind, l.victim_state);
            let chosen = selected == Some((i, l.id));
            painter.circle(
                at,
                if chosen { 9.0 } else { 7.0 },
                colour,
                Stroke::new(if chosen { 3.0 } else { 1.5 }, Color32::WHITE),
            );
            painter.text(
                at + vec2(10.0, -10.0),
                Align2::LEFT_BOTTOM,
                format!("{}", n + 1),
                FontId::proportional(14.0),
                Color32::WHITE,
            );
        }
    }
    if response.clicked()
        && let Some(pos) = response.interact_pointer_pos()
    {
        action = match view.tool {
            MapTool::MarkVictim => Some(MapAction::Mark(view.to_map(pos))),
            MapTool::Select => {
                nearest_landmark(view, robots, pos).map(|(robot, id)| MapAction::Select(robot, id))
            }
        };
    }
    // Scale bar: 1 m, or 10 m when zoomed out.
    let metres = if view.scale < 12.0 { 10.0 } else { 1.0 };
    let start = rect.left_bottom() + vec2(12.0, -14.0);
    let end = start + vec2(metres * view.scale, 0.0);
    painter.line_segment([start, end], Stroke::new(3.0, Color32::WHITE));
    painter.text(
        end + vec2(6.0, 0.0),
        Align2::LEFT_CENTER,
        format!("{metres} m"),
        FontId::proportional(13.0),
        Color32::WHITE,
    );
    action
}

fn nearest_landmark(view: &MapView, robots: &[Robot], pos: Pos2) -> Option<(usize, u64)> {
    let mut best = None;
    for (i, robot) in robots.iter().enumerate() {
        for l in robot.mirror.landmarks.values() {
            let d = view.to_screen([l.position.x, l.position.y]).distance(pos);
            if d < 14.0 && best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, (i, l.id)));
            }
        }
    }
    best.map(|(_, hit)| hit)
}

fn draw_tiles(painter: &egui::Painter, view: &MapView, robot: &Robot) {
    let Some(info) = robot.mirror.map_info else {
        return;
    };
    let side = (TILE_SIDE as f64) * info.resolution;
    let uv = Rect::from_min_max(pos2(0.0, 0.0), pos2(1.0, 1.0));
    for (key, texture) in robot.tiles.iter() {
        let x0 = f64::from(key.x) * side;
        let y0 = f64::from(key.y) * side;
        let r = Rect::from_two_pos(
            view.to_screen([x0, y0 + side]),
            view.to_screen([x0 + side, y0]),
        );
        if painter.clip_rect().intersects(r) {
            painter.image(texture.id(), r, uv, Color32::WHITE);
        }
    }
}

fn draw_robot(painter: &egui::Painter, view: &MapView, robot: &Robot, active: bool) {
    let m = &robot.mirror;
    let colour = robot.colour;
    if m.path.len() >= 2 {
        let points: Vec<Pos2> = m.path.iter().map(|p| view.to_screen(*p)).collect();
        painter.add(Shape::line(
            points,
            Stroke::new(2.0, colour.gamma_multiply(0.8)),
        ));
    }
    if view.show_voronoi
        && let Some(grid) = &m.local_grid
    {
        let r = grid.resolution;
        let size = ((r as f32) * view.scale).max(1.5);
        for cell in &grid.skeleton {
            let at = view.to_screen([
                (f64::from(cell[0]) + 0.5) * r,
                (f64::from(cell[1]) + 0.5) * r,
            ]);
            painter.rect_filled(
                Rect::from_center_size(at, Vec2::splat(size)),
                0.0,
                Color32::from_rgba_unmultiplied(80, 200, 255, 140),
            );
        }
    }
    if let Some(plan) = &m.plan
        && plan.waypoints.len() >= 2
    {
        let points: Vec<Pos2> = plan.waypoints.iter().map(|p| view.to_screen(*p)).collect();
        painter.add(Shape::dashed_line(
            &points,
            Stroke::new(2.0, Color32::from_rgb(120, 255, 120)),
            6.0,
            4.0,
        ));
    }
    if let Some(goal) = m.autonomy.as_ref().and_then(|a| a.waypoint) {
        painter.circle_stroke(
            view.to_screen(goal),
            5.0,
            Stroke::new(2.0, Color32::from_rgb(120, 255, 120)),
        );
    }
    let Some(pose) = m.pose else {
        return;
    };
    let p = pose.pose;
    let (s, c) = p.theta.sin_cos();
    let corner = |x: f64, y: f64| view.to_screen([p.x + c * x - s * y, p.y + s * x + c * y]);
    let (l, w) = (ROBOT_LENGTH / 2.0, ROBOT_WIDTH / 2.0);
    let outline = vec![corner(l, w), corner(-l, w), corner(-l, -w), corner(l, -w)];
    // A pose out of date is drawn as a ghost with its age: the robot is no longer there, or
    // not known to be.
    let stale = robot
        .staleness(crate::link::wall_time())
        .into_iter()
        .find(|s| s.stream == Stream::Pose);
    let (fill, edge) = match stale {
        Some(_) => (colour.gamma_multiply(0.25), Color32::GRAY),
        None => (colour.gamma_multiply(0.85), Color32::WHITE),
    };
    painter.add(Shape::convex_polygon(
        outline,
        fill,
        Stroke::new(if active { 2.5 } else { 1.0 }, edge),
    ));
    painter.line_segment(
        [corner(0.0, 0.0), corner(l * 1.6, 0.0)],
        Stroke::new(2.5, edge),
    );
    if let Some(stale) = stale {
        painter.text(
            corner(0.0, 0.0) + Vec2::new(14.0, -14.0),
            Align2::LEFT_BOTTOM,
            stale.words(),
            FontId::proportional(14.0),
            severity_colour(stale.severity),
        );
    }
}

/// The colour a stale stream is told in: amber when late, red when lost.
pub fn severity_colour(severity: Severity) -> Color32 {
    match severity {
        Severity::Late => Color32::from_rgb(255, 190, 60),
        Severity::Lost => Color32::from_rgb(255, 80, 80),
    }
}

/// The robot's footprint as drawn (m): the simulated robot's body; the agent does not send
/// its own yet.
pub const ROBOT_LENGTH: f64 = 0.5;
/// See [`ROBOT_LENGTH`].
pub const ROBOT_WIDTH: f64 = 0.42;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn screen_and_map_points_round_trip_and_north_is_up() {
        let view = MapView {
            centre: [3.0, -2.0],
            scale: 20.0,
            rect: Rect::from_min_size(pos2(100.0, 50.0), vec2(400.0, 300.0)),
            ..Default::default()
        };
        let s = view.to_screen([4.0, -1.0]);
        assert_eq!(s, pos2(300.0 + 20.0, 200.0 - 20.0));
        let back = view.to_map(s);
        assert!((back[0] - 4.0).abs() < 1e-6 && (back[1] + 1.0).abs() < 1e-6);
    }
}
