//! Snapshots of the 2D and 3D views, rendered by wgpu on the first adapter found (in CI, Mesa's
//! software Vulkan, lavapipe), of a robot whose mirror is fed a known scene: a 6 m × 4 m room
//! mapped, a pose, a path, a plan, a victim and a keyframe looking at a wall over the floor.
//! `UPDATE_SNAPSHOTS=1 cargo test -p station --test views` writes them anew.

use egui_kittest::{Harness, SnapshotOptions};
use proto::geometry::{Point3, Pose2};
use proto::keyframe::{Intrinsics, Keyframe, KeyframeHeader};
use proto::messages::{
    AgentMessage, ControlState, Landmark, LandmarkKind, MapInfo, Mode, PlanUpdate, PoseUpdate,
    Strategy, VictimState,
};
use proto::tiles::{MapTile, TILE_SIDE, TileKey, map_hash, quantise};
use station::app::{Layout, StationApp};
use station::render::cloud::camera_looking_along_x;
use station::robot::{ROBOT_COLOURS, Robot};
use station::state::Mirror;

const RESOLUTION: f64 = 0.05;

/// The room's cell at (i, j): walls on its edges, free inside, unknown outside.
fn room_cell(i: i32, j: i32) -> i8 {
    let (x, y) = (
        (f64::from(i) + 0.5) * RESOLUTION,
        (f64::from(j) + 0.5) * RESOLUTION,
    );
    let inside = x.abs() < 3.0 && y.abs() < 2.0;
    let wall = inside && (x.abs() > 2.9 || y.abs() > 1.9);
    // A box in the room.
    let block = (0.8..1.2).contains(&x) && (-1.2..-0.6).contains(&y);
    if wall || block {
        quantise(4.0)
    } else if inside {
        quantise(-3.0)
    } else {
        0
    }
}

/// A 160 × 120 frame from a camera 0.5 m up at the origin looking along +x: the wall at x = 2.9
/// in red and white stripes over a grey floor.
fn keyframe() -> Keyframe {
    keyframe_numbered(1)
}

/// [`keyframe`] under the id `id`.
fn keyframe_numbered(id: u64) -> Keyframe {
    let (width, height) = (160u32, 120u32);
    let k = Intrinsics {
        fx: 130.0,
        fy: 130.0,
        cx: 79.5,
        cy: 59.5,
        width,
        height,
    };
    let (mut depth, mut rgb) = (Vec::new(), Vec::new());
    for v in 0..height {
        for u in 0..width {
            let (a, b) = ((f64::from(u) - k.cx) / k.fx, (f64::from(v) - k.cy) / k.fy);
            // Optical z is map x; optical y is map −z; the camera is 0.5 m up.
            let wall: f64 = 2.9;
            let floor = if b > 1e-6 { 0.5 / b } else { f64::INFINITY };
            let d = wall.min(floor);
            depth.push((d * 1000.0) as u16);
            if d < wall {
                rgb.extend([120, 120, 110]);
            } else {
                let y = -a * d;
                let stripe = ((y * 4.0).floor() as i64).rem_euclid(2) == 0;
                rgb.extend(if stripe {
                    [220, 40, 40]
                } else {
                    [235, 235, 235]
                });
            }
        }
    }
    let header = KeyframeHeader {
        id,
        stamp: 10.0,
        camera_pose: camera_looking_along_x([0.0, 0.0, 0.5]),
        intrinsics: k,
        depth_scale: 0.001,
    };
    Keyframe::pack(header, &depth, &rgb, 95).unwrap()
}

fn scene() -> Mirror {
    let mut m = Mirror::default();
    let side = TILE_SIDE as i32;
    let mut hashes = Vec::new();
    let mut tiles = Vec::new();
    for tx in -1..=0 {
        for ty in -1..=0 {
            let mut cells = vec![0i8; TILE_SIDE * TILE_SIDE];
            for row in 0..side {
                for col in 0..side {
                    cells[(row * side + col) as usize] =
                        room_cell(tx * side + col, ty * side + row);
                }
            }
            let key = TileKey { x: tx, y: ty };
            let tile = MapTile::pack(key, 1, &cells).unwrap();
            hashes.push((key, tile.hash));
            tiles.push(tile);
        }
    }
    for tile in tiles {
        m.apply(AgentMessage::MapTile(tile), 100, 0.0);
    }
    m.apply(
        AgentMessage::MapInfo(MapInfo {
            resolution: RESOLUTION,
            tile_side: TILE_SIDE as u32,
            tiles: 4,
            map_hash: map_hash(hashes),
        }),
        20,
        0.0,
    );
    for (seq, x) in [-2.0, -1.5, -1.0, -0.5, 0.0].into_iter().enumerate() {
        m.apply(
            AgentMessage::Pose(PoseUpdate {
                seq: seq as u64,
                stamp: seq as f64,
                pose: Pose2 {
                    x,
                    y: 0.2 * x,
                    theta: 0.2,
                },
                covariance: [0.0; 9],
                sent_wall_time: 0.0,
            }),
            60,
            0.0,
        );
    }
    m.apply(
        AgentMessage::Plan(PlanUpdate {
            stamp: 4.0,
            goal: None,
            waypoints: vec![[0.0, 0.0], [1.5, 0.5], [2.2, 1.4]],
        }),
        40,
        0.0,
    );
    m.apply(
        AgentMessage::Landmark(Landmark {
            id: 3,
            revision: 1,
            kind: LandmarkKind::Victim,
            position: Point3 {
                x: 2.2,
                y: 1.3,
                z: 0.0,
            },
            victim_state: VictimState::Unknown,
            note: "under table".into(),
            author: "agent".into(),
            created: 4.0,
            evidence: Vec::new(),
        }),
        40,
        0.0,
    );
    m.apply(
        AgentMessage::Control(ControlState {
            controller: Some("op".into()),
            you_control: true,
            estop_latched: false,
            mode: Mode::Autonomy(Strategy::WallFollowLeft),
            has_base: true,
        }),
        20,
        0.0,
    );
    m.apply(AgentMessage::Keyframe(Box::new(keyframe())), 30_000, 0.0);
    m
}

fn harness(layout: Layout) -> Harness<'static, StationApp> {
    // Fail with what to install, not with a bare panic deep in the renderer.
    if let Err(e) = station::render::gpu::headless_device() {
        panic!("the snapshot tests need a GPU adapter: {e}");
    }
    let mut harness = Harness::builder()
        .with_size(egui::vec2(1100.0, 640.0))
        .wgpu()
        .build_eframe(|cc| {
            let robot = Robot::offline("test robot", scene(), ROBOT_COLOURS[0]);
            StationApp::new(cc.wgpu_render_state.as_ref(), vec![robot])
        });
    {
        let app = harness.state_mut();
        app.layout = layout;
        app.map.scale = 70.0;
        if let Some(scene) = &mut app.scene {
            scene.camera.distance = 7.5;
            scene.camera.yaw = -2.6;
            scene.camera.pitch = 0.6;
        }
    }
    for _ in 0..4 {
        harness.step();
    }
    harness
}

fn options() -> SnapshotOptions {
    // Rasterisers differ by a few edge pixels between driver versions.
    SnapshotOptions::new().max_failed_pixels(1500)
}

#[test]
fn the_map_view_shows_tiles_robot_path_plan_and_victim() {
    let mut h = harness(Layout::Map);
    let app = h.state();
    assert_eq!(app.robots[0].tiles.uploads, 4, "each tile uploaded once");
    h.snapshot_options("map_view", &options());
    // Nothing changed: nothing uploaded again.
    h.step();
    assert_eq!(h.state().robots[0].tiles.uploads, 4);
}

#[test]
fn the_3d_view_shows_the_cloud_on_the_extruded_map_with_the_victim_marker() {
    let mut h = harness(Layout::Scene);
    let scene = h.state().scene.as_ref().expect("a wgpu render state");
    let points = scene.renderer.point_count();
    assert!(
        points > 15_000,
        "a 160 × 120 frame gave {points} points on the GPU"
    );
    assert_eq!(
        scene.renderer.point_bytes(),
        points * 16,
        "16 bytes a point"
    );
    h.snapshot_options("scene_view", &options());
}

#[test]
fn a_slam_correction_moves_a_cloud_without_uploading_its_points_again() {
    let mut h = harness(Layout::Scene);
    let before = h.render().expect("renders");
    let bytes = h.state().scene.as_ref().unwrap().renderer.point_bytes();
    let moved = {
        let mirror = &mut h.state_mut().robots[0].mirror;
        let mut pose = mirror.keyframes[&1].header.camera_pose;
        pose.translation[1] += 1.0;
        mirror.apply(
            AgentMessage::KeyframePoses(proto::messages::KeyframePoses {
                poses: vec![(1, pose)],
            }),
            40,
            0.0,
        );
        pose
    };
    h.step();
    let after = h.render().expect("renders");
    let scene = h.state().scene.as_ref().unwrap();
    assert_eq!(scene.renderer.point_bytes(), bytes);
    assert_eq!(
        h.state().robots[0].mirror.keyframes[&1].header.camera_pose,
        moved
    );
    let differing = before
        .pixels()
        .zip(after.pixels())
        .filter(|(a, b)| a != b)
        .count();
    assert!(differing > 2000, "only {differing} pixels changed");
}

#[test]
fn keyframes_past_the_point_budget_are_thinned_oldest_first_and_none_is_dropped() {
    let mut h = harness(Layout::Scene);
    let full = h
        .state()
        .scene
        .as_ref()
        .unwrap()
        .renderer
        .cloud_points(1)
        .expect("the first keyframe's cloud") as u64;
    // Thirteen keyframes where five fit whole: hours of a mission, in small.
    let budget = 5 * full;
    h.state_mut().scene.as_mut().unwrap().point_budget = budget;
    for id in 2..=13 {
        h.state_mut().robots[0].mirror.apply(
            AgentMessage::Keyframe(Box::new(keyframe_numbered(id))),
            30_000,
            0.0,
        );
    }
    for _ in 0..40 {
        h.step();
    }
    let renderer = &h.state().scene.as_ref().unwrap().renderer;
    assert_eq!(renderer.cloud_ids().count(), 13, "every keyframe is held");
    let held = renderer.point_count();
    assert!(held <= budget, "{held} points held, over {budget}");
    let points = |id| u64::from(renderer.cloud_points(id).unwrap());
    for id in 10..=13 {
        assert_eq!(
            points(id),
            full,
            "keyframe {id}, among the newest, is whole"
        );
    }
    assert!(
        points(1) * 3 < full,
        "the oldest thinned: {} of {full}",
        points(1)
    );
    assert!(
        (1..13).all(|id| points(id) <= points(id + 1)),
        "thinner with age"
    );
    assert_eq!(renderer.point_bytes(), held * 16);
}
