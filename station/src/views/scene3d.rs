//! The 3D view: keyframe clouds as GPU splats, the map as a floor with its walls extruded,
//! planes, robots, paths and victim markers with labels; orbit (drag), pan (right or middle
//! drag), zoom (scroll), follow the robot.

use crate::render::camera::OrbitCamera;
use crate::render::cloud::{deproject, pose_matrix};
use crate::render::gpu::{MeshKind, MeshVertex, SceneRenderer};
use crate::render::meshes;
use crate::render::thinning;
use crate::robot::Robot;
use crate::views::map2d::{ROBOT_LENGTH, ROBOT_WIDTH, landmark_colour};
use egui::{Align2, Color32, FontId, Rect, Sense, pos2, vec2};
use glam::{Vec2, Vec3};
use proto::geometry::Pose3;
use proto::keyframe::Keyframe;
use std::collections::{HashMap, VecDeque};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Splat radius (m): about the spacing of a 320-pixel frame's points at 2 m.
const POINT_RADIUS: f32 = 0.006;

/// De-projecting keyframes (decoding their images) stops for the frame after this long; the
/// rest wait for the next frames, so a burst of keyframes never stalls the window.
const UPLOAD_BUDGET: Duration = Duration::from_millis(25);

/// The map mesh is rebuilt at most this often: walls change slowly, and a rebuild is the whole
/// map.
const MAP_MESH_PERIOD: Duration = Duration::from_secs(1);

/// The 3D view's state and its renderer.
pub struct SceneView {
    render_state: egui_wgpu::RenderState,
    /// The renderer.
    pub renderer: SceneRenderer,
    texture: Option<egui::TextureId>,
    /// The camera.
    pub camera: OrbitCamera,
    /// Keep the camera's target on the active robot.
    pub follow: bool,
    /// Each cloud's pose as last uploaded.
    poses: HashMap<u64, Pose3>,
    /// Each robot's map revision the map mesh was built from.
    map_revisions: Vec<u64>,
    map_built: Option<Instant>,
    /// Keyframes that failed to decode: (robot, id) with why.
    pub bad_keyframes: Vec<(usize, u64, String)>,
    /// Keyframes to upload ahead of being shown (a review's), by robot.
    preload: VecDeque<(usize, Arc<Keyframe>)>,
    /// Each cloud held: how finely, and what to thin it from.
    held: HashMap<u64, HeldCloud>,
    /// Clouds uploaded so far: their order of arrival, the oldest thinned first.
    arrivals: u64,
    /// Keyframe points the GPU may hold ([`thinning::POINT_BUDGET`]).
    pub point_budget: u64,
    /// The clouds and budget the thinning last finished for: until either changes there is
    /// nothing to thin, and the frame skips it.
    thinned_for: Option<(u64, u64)>,
}

/// A cloud on the GPU, as the thinning sees it.
struct HeldCloud {
    keyframe: Arc<Keyframe>,
    arrival: u64,
    /// Its points at stride 1.
    full_points: u64,
    stride: u32,
}

/// A cloud's id on the GPU: the robot's index above the keyframe's own id.
fn cloud_key(robot: usize, keyframe: u64) -> u64 {
    ((robot as u64) << 48) | (keyframe & ((1 << 48) - 1))
}

/// The robot and keyframe of a cloud's id ([`cloud_key`]).
fn cloud_owner(key: u64) -> (usize, u64) {
    ((key >> 48) as usize, key & ((1 << 48) - 1))
}

fn rgba(c: Color32, alpha: u8) -> [u8; 4] {
    [c.r(), c.g(), c.b(), alpha]
}

impl SceneView {
    /// A view rendering with egui's own wgpu device.
    pub fn new(render_state: &egui_wgpu::RenderState) -> Self {
        Self {
            renderer: SceneRenderer::new(&render_state.device, &render_state.queue),
            render_state: render_state.clone(),
            texture: None,
            camera: OrbitCamera::default(),
            follow: true,
            poses: HashMap::new(),
            map_revisions: Vec::new(),
            map_built: None,
            bad_keyframes: Vec::new(),
            preload: VecDeque::new(),
            held: HashMap::new(),
            arrivals: 0,
            point_budget: thinning::POINT_BUDGET,
            thinned_for: None,
        }
    }

    /// Uploads `keyframe` of robot `robot` when there is time, hidden until its robot's mirror
    /// holds it: a review seeks without decoding images.
    pub fn preload(&mut self, robot: usize, keyframe: Arc<Keyframe>) {
        self.preload.push_back((robot, keyframe));
    }

    /// Keyframes still waiting to be uploaded ahead.
    pub fn preload_pending(&self) -> usize {
        self.preload.len()
    }

    /// Uploads a keyframe's cloud unless it is held or failed before; says whether it did work.
    fn upload(&mut self, robot: usize, keyframe: &Arc<Keyframe>) -> bool {
        let key = cloud_key(robot, keyframe.header.id);
        if self.renderer.has_cloud(key)
            || self
                .bad_keyframes
                .iter()
                .any(|b| b.0 == robot && b.1 == keyframe.header.id)
        {
            return false;
        }
        let pose = keyframe.header.camera_pose;
        match deproject(keyframe, 1) {
            Ok(points) => {
                self.renderer.set_cloud(key, &points, pose_matrix(&pose));
                self.poses.insert(key, pose);
                self.arrivals += 1;
                self.held.insert(
                    key,
                    HeldCloud {
                        keyframe: Arc::clone(keyframe),
                        arrival: self.arrivals,
                        full_points: points.len() as u64,
                        stride: 1,
                    },
                );
            }
            Err(e) => self
                .bad_keyframes
                .push((robot, keyframe.header.id, e.to_string())),
        }
        true
    }

    /// Holds the clouds within the point budget: those the thinning says must be coarser are
    /// uploaded again at their stride, oldest first, while `started` leaves time this frame.
    fn thin(&mut self, started: Instant) {
        let state = (self.arrivals, self.point_budget);
        if self.thinned_for == Some(state) {
            return;
        }
        let mut order: Vec<(u64, u64)> = self.held.iter().map(|(k, c)| (c.arrival, *k)).collect();
        order.sort_unstable();
        let full: Vec<u64> = order
            .iter()
            .map(|(_, k)| self.held[k].full_points)
            .collect();
        let wanted = thinning::strides(&full, self.point_budget);
        for ((_, key), stride) in order.into_iter().zip(wanted) {
            if started.elapsed() >= UPLOAD_BUDGET {
                return;
            }
            let cloud = &self.held[&key];
            if stride <= cloud.stride {
                continue;
            }
            // Decoded again from the keyframe: keeping every cloud's full points in memory
            // would keep what the thinning is there to bound.
            let Ok(points) = deproject(&cloud.keyframe, stride) else {
                continue;
            };
            let visible = self.renderer.cloud_visible(key);
            let pose = self
                .poses
                .get(&key)
                .copied()
                .unwrap_or(cloud.keyframe.header.camera_pose);
            self.renderer.set_cloud(key, &points, pose_matrix(&pose));
            self.renderer.set_cloud_visible(key, visible);
            if let Some(cloud) = self.held.get_mut(&key) {
                cloud.stride = stride;
            }
        }
        self.thinned_for = Some(state);
    }

    /// Brings the GPU up to date with the robots' mirrors: new keyframes uploaded once, moved
    /// keyframes re-posed, the map mesh rebuilt when the map changed, overlays every frame.
    pub fn sync(&mut self, robots: &[Robot]) {
        let started = Instant::now();
        // Clouds of keyframes no mirror holds (a review before they were taken) are hidden, and
        // shown again, without decoding anything, when the mirror holds them once more.
        let ids: Vec<u64> = self.renderer.cloud_ids().collect();
        for key in ids {
            let (r, id) = cloud_owner(key);
            let held = robots
                .get(r)
                .is_some_and(|robot| robot.mirror.keyframes.contains_key(&id));
            self.renderer.set_cloud_visible(key, held);
        }
        for (r, robot) in robots.iter().enumerate() {
            for (id, keyframe) in &robot.mirror.keyframes {
                let key = cloud_key(r, *id);
                if !self.renderer.has_cloud(key) {
                    if started.elapsed() < UPLOAD_BUDGET && self.upload(r, keyframe) {
                        self.renderer.set_cloud_visible(key, true);
                    }
                    continue;
                }
                let pose = keyframe.header.camera_pose;
                if self.poses.get(&key) != Some(&pose) {
                    self.renderer.set_cloud_pose(key, pose_matrix(&pose));
                    self.poses.insert(key, pose);
                }
            }
        }
        while started.elapsed() < UPLOAD_BUDGET
            && let Some((r, keyframe)) = self.preload.pop_front()
        {
            let key = cloud_key(r, keyframe.header.id);
            if self.upload(r, &keyframe) {
                let held = robots
                    .get(r)
                    .is_some_and(|robot| robot.mirror.keyframes.contains_key(&keyframe.header.id));
                self.renderer.set_cloud_visible(key, held);
            }
        }
        self.thin(started);
        let revisions: Vec<u64> = robots.iter().map(|r| r.mirror.map_revision).collect();
        if revisions != self.map_revisions
            && self
                .map_built
                .is_none_or(|t| t.elapsed() >= MAP_MESH_PERIOD)
        {
            let mut mesh = Vec::new();
            for robot in robots {
                if let Some(info) = robot.mirror.map_info {
                    mesh.extend(meshes::map_mesh(&robot.mirror.tiles, info.resolution));
                }
            }
            self.renderer.set_mesh("map", MeshKind::Opaque, &mesh);
            self.map_revisions = revisions;
            self.map_built = Some(Instant::now());
        }
        let (mut solid, mut lines, mut glass): (Vec<MeshVertex>, Vec<MeshVertex>, Vec<MeshVertex>) =
            Default::default();
        for robot in robots {
            let m = &robot.mirror;
            let path: Vec<Vec2> = m
                .path
                .iter()
                .map(|p| Vec2::new(p[0] as f32, p[1] as f32))
                .collect();
            meshes::path_lines(&mut lines, &path, 0.03, rgba(robot.colour, 255));
            if let Some(plan) = &m.plan {
                let route: Vec<Vec2> = plan
                    .waypoints
                    .iter()
                    .map(|p| Vec2::new(p[0] as f32, p[1] as f32))
                    .collect();
                meshes::path_lines(&mut lines, &route, 0.05, [120, 255, 120, 255]);
            }
            if let Some(pose) = m.pose {
                meshes::robot(
                    &mut solid,
                    Vec2::new(pose.pose.x as f32, pose.pose.y as f32),
                    pose.pose.theta as f32,
                    ROBOT_LENGTH as f32,
                    ROBOT_WIDTH as f32,
                    rgba(robot.colour, 255),
                );
            }
            for l in m.landmarks.values() {
                let at = Vec3::new(l.position.x as f32, l.position.y as f32, 0.0);
                meshes::marker(
                    &mut solid,
                    at,
                    rgba(landmark_colour(l.kind, l.victim_state), 255),
                );
            }
            for set in m.planes.values() {
                for plane in &set.planes {
                    let outline: Vec<Vec3> = plane
                        .outline
                        .iter()
                        .map(|p| Vec3::new(p.x as f32, p.y as f32, p.z as f32))
                        .collect();
                    // Coloured by what it is: floor, wall, step, ramp...
                    let c = plane.label.colour();
                    meshes::polygon(&mut glass, &outline, [c[0], c[1], c[2], 110]);
                }
            }
        }
        self.renderer.set_mesh("solid", MeshKind::Opaque, &solid);
        self.renderer.set_mesh("lines", MeshKind::Lines, &lines);
        self.renderer
            .set_mesh("planes", MeshKind::Translucent, &glass);
    }

    /// Draws the view into the rest of `ui`.
    pub fn show(&mut self, ui: &mut egui::Ui, robots: &[Robot], active: usize) {
        let (rect, response) = ui.allocate_exact_size(ui.available_size(), Sense::click_and_drag());
        if response.dragged_by(egui::PointerButton::Primary) {
            let d = response.drag_delta();
            self.camera.orbit(Vec2::new(d.x, d.y));
        }
        if response.dragged_by(egui::PointerButton::Secondary)
            || response.dragged_by(egui::PointerButton::Middle)
        {
            let d = response.drag_delta();
            self.camera.pan(Vec2::new(d.x, d.y), rect.height());
            self.follow = false;
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            let zoom = ui.input(|i| i.zoom_delta()) * (scroll * 0.002).exp();
            if zoom != 1.0 {
                self.camera.zoom(zoom);
            }
        }
        if self.follow
            && let Some(pose) = robots.get(active).and_then(|r| r.mirror.pose)
        {
            self.camera.target = Vec3::new(pose.pose.x as f32, pose.pose.y as f32, 0.0);
        }
        self.sync(robots);
        let ppp = ui.ctx().pixels_per_point();
        let size = [
            (rect.width() * ppp).round().max(1.0) as u32,
            (rect.height() * ppp).round().max(1.0) as u32,
        ];
        let uniform = self.camera.uniform(size, POINT_RADIUS);
        let new_target = self.renderer.render(size, &uniform);
        if let Some(view) = self.renderer.target_view() {
            let mut renderer = self.render_state.renderer.write();
            let device = &self.render_state.device;
            match self.texture {
                None => {
                    self.texture = Some(renderer.register_native_texture(
                        device,
                        view,
                        wgpu::FilterMode::Linear,
                    ));
                }
                Some(id) if new_target => {
                    renderer.update_egui_texture_from_wgpu_texture(
                        device,
                        view,
                        wgpu::FilterMode::Linear,
                        id,
                    );
                }
                Some(_) => {}
            }
        }
        let painter = ui.painter_at(rect);
        if let Some(id) = self.texture {
            let uv = Rect::from_min_max(pos2(0.0, 0.0), pos2(1.0, 1.0));
            painter.image(id, rect, uv, Color32::WHITE);
        }
        // Labels over the markers, numbered as in the list.
        let view_size = Vec2::new(rect.width(), rect.height());
        for robot in robots {
            for (n, l) in robot.mirror.landmarks.values().enumerate() {
                let top = Vec3::new(l.position.x as f32, l.position.y as f32, 1.2);
                if let Some(p) = self.camera.project(top, view_size) {
                    let label = if l.note.is_empty() {
                        format!("{}", n + 1)
                    } else {
                        format!("{} {}", n + 1, l.note)
                    };
                    painter.text(
                        rect.min + vec2(p.x, p.y),
                        Align2::CENTER_BOTTOM,
                        label,
                        FontId::proportional(14.0),
                        Color32::WHITE,
                    );
                }
            }
        }
        let points = self.renderer.visible_point_count();
        let thinned = self.held.values().filter(|c| c.stride > 1).count();
        painter.text(
            rect.left_bottom() + vec2(8.0, -8.0),
            Align2::LEFT_BOTTOM,
            format!(
                "{} keyframes{}, {:.2} M points, {:.1} MB",
                robots
                    .iter()
                    .map(|r| r.mirror.keyframes.len())
                    .sum::<usize>(),
                if thinned > 0 {
                    format!(" ({thinned} older thinned)")
                } else {
                    String::new()
                },
                points as f64 / 1e6,
                (points * std::mem::size_of::<crate::render::gpu::PointVertex>() as u64) as f64
                    / 1e6
            ),
            FontId::proportional(13.0),
            Color32::from_gray(220),
        );
    }
}
