//! The station's window: the layout, and carrying out what the panels and views ask. Each frame
//! takes in what the links brought, draws the panels and views from the robots' state, then
//! sends the commands they produced.

use crate::panels::landmarks::{self, LandmarkPanel};
use crate::panels::teleop::{self, TeleopState};
use crate::panels::timeline::{self, Playback};
use crate::panels::{Action, top_bar};
use crate::review::hand_in::{self, ExportJob};
use crate::review::session::SessionRecorder;
use crate::review::timeline::{Cursor, Timeline};
use crate::robot::{ROBOT_COLOURS, Robot};
use crate::views::map2d::{self, MapAction, MapView};
use crate::views::scene3d::SceneView;
use egui::Key;
use glam::Vec3;
use proto::geometry::Point3;
use proto::messages::{CommandBody, LandmarkKind, LandmarkMark, VictimState};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Which views share the centre.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// The 2D map and the 3D view side by side.
    Both,
    /// The 2D map alone.
    Map,
    /// The 3D view alone.
    Scene,
}

/// A screenshot to save after a while, then close.
struct ScreenshotPlan {
    path: PathBuf,
    after: Duration,
    requested: bool,
    /// Set by the screenshot's callback: saved, or why not.
    done: Arc<Mutex<Option<Result<(), String>>>>,
}

/// A recorded session being reviewed.
pub struct Review {
    /// The session's timeline.
    pub timeline: Timeline,
    /// Where it stands.
    pub playback: Playback,
    cursors: Vec<Cursor>,
    last_frame: Option<Instant>,
    /// The file.
    pub name: String,
    /// The latest export of hand-in files, if one was asked for.
    pub export: Option<ExportJob>,
}

/// The station app.
pub struct StationApp {
    /// The robots, in the order they joined.
    pub robots: Vec<Robot>,
    /// The robot driven and followed.
    pub active: usize,
    /// The 2D view.
    pub map: MapView,
    /// The 3D view (`None` without a wgpu renderer).
    pub scene: Option<SceneView>,
    /// Driving.
    pub teleop: TeleopState,
    /// The selected landmark (robot, id).
    pub selected: Option<(usize, u64)>,
    /// Which views show.
    pub layout: Layout,
    /// The session under review, if this is a review.
    pub review: Option<Review>,
    /// Where the messages received are recorded, with the session's start.
    recorder: Option<(SessionRecorder, Instant)>,
    landmark_panel: LandmarkPanel,
    screenshot: Option<ScreenshotPlan>,
    started: Instant,
    /// Why the screenshot failed, if it did (the process exits non-zero).
    pub screenshot_error: Option<String>,
    /// Kept alive as long as the window: a demo's robot, for instance.
    _keep: Vec<Box<dyn std::any::Any>>,
}

impl StationApp {
    /// An app over `robots`, rendering 3D with `render_state` when there is one.
    pub fn new(render_state: Option<&egui_wgpu::RenderState>, robots: Vec<Robot>) -> Self {
        Self {
            robots,
            active: 0,
            map: MapView::default(),
            scene: render_state.map(SceneView::new),
            teleop: TeleopState::default(),
            selected: None,
            layout: Layout::Both,
            review: None,
            recorder: None,
            landmark_panel: LandmarkPanel::default(),
            screenshot: None,
            started: Instant::now(),
            screenshot_error: None,
            _keep: Vec::new(),
        }
    }

    /// An app reviewing a recorded session (`name`: the file, for the title), from its start.
    pub fn review(
        render_state: Option<&egui_wgpu::RenderState>,
        timeline: Timeline,
        name: &str,
    ) -> Self {
        let start = timeline.span().0;
        let mut robots = Vec::new();
        let mut cursors = Vec::new();
        for (i, robot_name) in timeline.names().iter().enumerate() {
            let (mirror, cursor) = timeline.seek(i, start);
            robots.push(Robot::offline(
                robot_name,
                mirror,
                ROBOT_COLOURS[i % ROBOT_COLOURS.len()],
            ));
            cursors.push(cursor);
        }
        let mut app = Self::new(render_state, robots);
        if let Some(scene) = &mut app.scene {
            // Decoded ahead, a frame's budget at a time, so that seeking never waits for images.
            for r in 0..app.robots.len() {
                for keyframe in timeline.keyframes(r) {
                    scene.preload(r, keyframe);
                }
            }
        }
        app.review = Some(Review {
            timeline,
            playback: Playback {
                time: start,
                playing: false,
                speed: 1.0,
            },
            cursors,
            last_frame: None,
            name: name.to_string(),
            export: None,
        });
        app
    }

    /// Records every message the robots send from now on into `recorder`.
    pub fn record_to(&mut self, recorder: SessionRecorder) {
        for (i, robot) in self.robots.iter().enumerate() {
            recorder.add_robot(i, &robot.name);
        }
        self.recorder = Some((recorder, Instant::now()));
    }

    /// Closes the session recording, if one is open.
    pub fn finish_recording(&mut self) -> Result<(), String> {
        match self.recorder.take() {
            Some((recorder, _)) => recorder.finish().map_err(|e| e.to_string()),
            None => Ok(()),
        }
    }

    /// Shows the review's moment `time` (s, session time).
    pub fn review_seek(&mut self, time: f64) {
        let Some(review) = &mut self.review else {
            return;
        };
        let (start, end) = review.timeline.span();
        let time = time.clamp(start, end);
        review.playback.time = time;
        for (i, robot) in self.robots.iter_mut().enumerate() {
            review
                .timeline
                .advance(i, &mut robot.mirror, &mut review.cursors[i], time);
        }
    }

    fn review_step(&mut self, now: Instant) {
        let Some(review) = &mut self.review else {
            return;
        };
        let dt = review
            .last_frame
            .map_or(0.0, |t| now.duration_since(t).as_secs_f64());
        review.last_frame = Some(now);
        let end = review.timeline.span().1;
        let mut time = review.playback.time;
        if review.playback.playing {
            time += dt * review.playback.speed;
            if time >= end {
                time = end;
                review.playback.playing = false;
            }
        }
        self.review_seek(time);
    }

    /// Keeps `thing` alive as long as the app.
    pub fn keep(&mut self, thing: Box<dyn std::any::Any>) {
        self._keep.push(thing);
    }

    /// Saves the window to `path` `after` the start, then closes it.
    pub fn screenshot_after(&mut self, path: PathBuf, after: Duration) {
        self.screenshot = Some(ScreenshotPlan {
            path,
            after,
            requested: false,
            done: Arc::new(Mutex::new(None)),
        });
    }

    /// Carries out one action.
    pub fn act(&mut self, action: Action) {
        match action {
            Action::Command(r, body) => {
                if let Some(robot) = self.robots.get_mut(r) {
                    robot.command(body);
                }
            }
            Action::EStopAll => {
                for robot in &mut self.robots {
                    robot.command(CommandBody::EStop);
                }
            }
            Action::Activate(r) => {
                if r < self.robots.len() {
                    self.active = r;
                    self.map.follow = true;
                    if let Some(scene) = &mut self.scene {
                        scene.follow = true;
                    }
                }
            }
            Action::Select(r, id) => {
                self.selected = Some((r, id));
                let at = self
                    .robots
                    .get(r)
                    .and_then(|robot| robot.mirror.landmarks.get(&id))
                    .map(|l| l.position);
                if let Some(p) = at {
                    self.map.centre = [p.x, p.y];
                    self.map.follow = false;
                    if let Some(scene) = &mut self.scene {
                        scene.camera.target = Vec3::new(p.x as f32, p.y as f32, 0.0);
                        scene.follow = false;
                    }
                }
            }
        }
    }

    /// One frame of the whole window inside `ui`.
    pub fn frame(&mut self, ui: &mut egui::Ui) {
        let ctx = ui.ctx().clone();
        self.review_step(Instant::now());
        for (i, robot) in self.robots.iter_mut().enumerate() {
            match &self.recorder {
                Some((recorder, start)) => {
                    let time = start.elapsed().as_secs_f64();
                    robot.pump(|m| recorder.record(i, time, m));
                }
                None => robot.pump(|_| {}),
            }
            robot
                .tiles
                .sync(&ctx, &robot.mirror.tiles, robot.mirror.map_revision);
        }
        self.active = self.active.min(self.robots.len().saturating_sub(1));
        let mut actions = Vec::new();
        // The space bar is the e-stop, unless the operator is typing.
        if self.review.is_none()
            && !ctx.egui_wants_keyboard_input()
            && ctx.input(|i| i.key_pressed(Key::Space))
        {
            actions.push(Action::EStopAll);
        }
        egui::Panel::top("top bar").show(ui, |ui| {
            top_bar::show(
                ui,
                &self.robots,
                self.active,
                self.review.is_some(),
                &mut actions,
            );
        });
        if let Some(review) = &mut self.review {
            let before = review.playback;
            egui::Panel::bottom("timeline").show(ui, |ui| {
                let span = review.timeline.span();
                timeline::show(
                    ui,
                    &mut review.playback,
                    span,
                    review.timeline.damage.as_deref(),
                );
                let robot = self.robots.get(self.active);
                if let Some(robot) = robot
                    && export_bar(ui, review.export.as_ref())
                {
                    let session = PathBuf::from(&review.name);
                    let mut folder = hand_in::folder_for(&session);
                    if self.robots.len() > 1 {
                        // A robot's name is its own: only safe characters reach the path.
                        let name: String = robot
                            .name
                            .chars()
                            .map(|c| {
                                if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                                    c
                                } else {
                                    '_'
                                }
                            })
                            .collect();
                        folder.as_mut_os_string().push(format!("-{name}"));
                    }
                    review.export = Some(ExportJob::start(robot.mirror.clone(), session, folder));
                }
            });
            if review.playback.time != before.time {
                let time = review.playback.time;
                self.review_seek(time);
            }
        }
        egui::Panel::left("drive")
            .resizable(false)
            .default_size(210.0)
            .show(ui, |ui| {
                if let Some(review) = &self.review {
                    ui.heading("Review");
                    ui.label(&review.name);
                    ui.label(format!(
                        "{} robots, {} snapshots",
                        self.robots.len(),
                        review.timeline.snapshots()
                    ));
                } else {
                    let robot = self.robots.get(self.active).map(|r| (self.active, r));
                    teleop::show(ui, &mut self.teleop, robot, &mut actions);
                }
                ui.separator();
                ui.heading("Views");
                ui.horizontal(|ui| {
                    ui.selectable_value(&mut self.layout, Layout::Both, "2D + 3D");
                    ui.selectable_value(&mut self.layout, Layout::Map, "2D");
                    ui.selectable_value(&mut self.layout, Layout::Scene, "3D");
                });
                ui.checkbox(&mut self.map.follow, "2D follows robot");
                if let Some(scene) = &mut self.scene {
                    ui.checkbox(&mut scene.follow, "3D follows robot");
                }
                ui.checkbox(&mut self.map.show_voronoi, "Voronoi overlay");
            });
        egui::Panel::right("landmarks")
            .default_size(280.0)
            .show(ui, |ui| {
                landmarks::show(
                    ui,
                    &mut self.landmark_panel,
                    &self.robots,
                    self.selected,
                    &mut self.map.tool,
                    self.review.is_none(),
                    &mut actions,
                );
            });
        let mut map_action = None;
        egui::CentralPanel::default().show(ui, |ui| {
            let show_map = self.layout != Layout::Scene || self.scene.is_none();
            let show_scene = self.layout != Layout::Map && self.scene.is_some();
            let full = ui.available_rect_before_wrap();
            let (map_rect, scene_rect) = match (show_map, show_scene) {
                (true, true) => {
                    let mid = full.center().x;
                    let (l, r) = full.split_left_right_at_x(mid);
                    (Some(l.shrink(1.0)), Some(r.shrink(1.0)))
                }
                (true, false) => (Some(full), None),
                (false, _) => (None, Some(full)),
            };
            if let Some(rect) = map_rect {
                let mut child = ui.new_child(egui::UiBuilder::new().max_rect(rect));
                map_action = map2d::show(
                    &mut child,
                    &mut self.map,
                    &self.robots,
                    self.active,
                    self.selected,
                );
            }
            if let (Some(rect), Some(scene)) = (scene_rect, &mut self.scene) {
                let mut child = ui.new_child(egui::UiBuilder::new().max_rect(rect));
                scene.show(&mut child, &self.robots, self.active);
            }
            ui.advance_cursor_after_rect(full);
        });
        match map_action {
            Some(MapAction::Mark(p)) => {
                actions.push(Action::Command(
                    self.active,
                    CommandBody::MarkLandmark(LandmarkMark {
                        kind: LandmarkKind::Victim,
                        position: Point3 {
                            x: p[0],
                            y: p[1],
                            z: 0.0,
                        },
                        victim_state: VictimState::Unknown,
                        note: String::new(),
                    }),
                ));
                self.map.tool = map2d::MapTool::Select;
            }
            Some(MapAction::Select(r, id)) => actions.push(Action::Select(r, id)),
            None => {}
        }
        if let Some(velocity) = self.teleop.step(&ctx, Instant::now())
            && !self.robots.is_empty()
            && self.review.is_none()
        {
            actions.push(Action::Command(self.active, CommandBody::Teleop(velocity)));
        }
        for action in actions {
            self.act(action);
        }
        self.screenshot_step(&ctx);
        // Live data arrives without input: look again soon. A paused review waits for input.
        if self.review.as_ref().is_none_or(|r| r.playback.playing) {
            ctx.request_repaint_after(Duration::from_millis(50));
        }
    }

    fn screenshot_step(&mut self, ctx: &egui::Context) {
        let Some(plan) = &mut self.screenshot else {
            return;
        };
        // Frames must keep coming until the screenshot is taken, even in a paused review.
        ctx.request_repaint_after(Duration::from_millis(100));
        if !plan.requested && self.started.elapsed() >= plan.after {
            plan.requested = true;
            let (path, done) = (plan.path.clone(), plan.done.clone());
            let repaint = ctx.clone();
            ctx.request_screenshot(move |image| {
                let result = save_png(&path, &image);
                *done.lock().unwrap_or_else(|e| e.into_inner()) = Some(result);
                repaint.request_repaint();
            });
        }
        let done = plan.done.lock().unwrap_or_else(|e| e.into_inner()).take();
        if let Some(result) = done {
            match result {
                Ok(()) => println!("screenshot saved to {}", plan.path.display()),
                Err(e) => self.screenshot_error = Some(e),
            }
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
        }
    }
}

fn save_png(path: &std::path::Path, image: &egui::ColorImage) -> Result<(), String> {
    let [w, h] = image.size;
    let bytes: Vec<u8> = image
        .pixels
        .iter()
        .flat_map(|c| c.to_srgba_unmultiplied())
        .collect();
    let picture = image::RgbaImage::from_raw(w as u32, h as u32, bytes)
        .ok_or_else(|| "the screenshot has the wrong size".to_string())?;
    picture
        .save(path)
        .map_err(|e| format!("cannot write {}: {e}", path.display()))
}

impl eframe::App for StationApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.frame(ui);
    }
}

/// The export button and what the last export came to; whether it was clicked.
fn export_bar(ui: &mut egui::Ui, job: Option<&ExportJob>) -> bool {
    let outcome = job.map(ExportJob::outcome);
    let running = matches!(outcome, Some(None));
    ui.horizontal(|ui| {
        let clicked = ui
            .add_enabled(!running, egui::Button::new("Export hand-in files"))
            .on_hover_text(
                "the map (GeoTIFF, map_server), the victim report (HTML, CSV) and the cloud (PLY) \
                 of the active robot as shown now, into a folder beside the session",
            )
            .clicked();
        match outcome {
            Some(None) => {
                ui.spinner();
                ui.label("exporting…");
            }
            Some(Some(Ok(text))) => {
                ui.label(egui::RichText::new(text).color(egui::Color32::LIGHT_GREEN));
            }
            Some(Some(Err(why))) => {
                ui.label(
                    egui::RichText::new(format!("export failed: {why}")).color(egui::Color32::RED),
                );
            }
            None => {}
        }
        clicked
    })
    .inner
}
