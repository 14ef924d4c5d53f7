//! Offline review as the operator uses it: a recorded session opened in the window, played with
//! the timeline's buttons, and scrubbed back.

use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use proto::geometry::{Point3, Pose2};
use proto::keyframe::{Intrinsics, Keyframe, KeyframeHeader};
use proto::messages::{AgentMessage, Landmark, LandmarkKind, PoseUpdate, VictimState};
use station::app::StationApp;
use station::render::cloud::camera_looking_along_x;
use station::review::session::{self, SessionRecorder};
use station::review::timeline::Timeline;
use std::time::{Duration, Instant};

/// 60 s of a robot driving along x at 0.5 m/s, posing at 20 Hz, finding a victim at 20 s and
/// taking a keyframe at 30 s.
fn record(path: &std::path::Path) {
    let recorder = SessionRecorder::create(path).unwrap();
    recorder.add_robot(0, "recorded robot");
    for i in 0..1200u64 {
        let t = i as f64 * 0.05;
        recorder.record(
            0,
            t,
            &AgentMessage::Pose(PoseUpdate {
                seq: i,
                stamp: t,
                pose: Pose2 {
                    x: 0.5 * t,
                    y: 0.0,
                    theta: 0.0,
                },
                covariance: [0.0; 9],
                sent_wall_time: 0.0,
            }),
        );
        if i == 600 {
            // At 30 s, a keyframe.
            let (w, h) = (32u32, 24u32);
            let header = KeyframeHeader {
                id: 9,
                stamp: t,
                camera_pose: camera_looking_along_x([0.5 * t, 0.0, 0.5]),
                intrinsics: Intrinsics {
                    fx: 30.0,
                    fy: 30.0,
                    cx: 15.5,
                    cy: 11.5,
                    width: w,
                    height: h,
                },
                depth_scale: 0.001,
            };
            let n = (w * h) as usize;
            let keyframe = Keyframe::pack(header, &vec![2000; n], &vec![128; 3 * n], 90).unwrap();
            recorder.record(0, t, &AgentMessage::Keyframe(Box::new(keyframe)));
        }
        if i == 400 {
            recorder.record(
                0,
                t,
                &AgentMessage::Landmark(Landmark {
                    id: 1,
                    revision: 1,
                    kind: LandmarkKind::Victim,
                    position: Point3 {
                        x: 10.0,
                        y: 1.0,
                        z: 0.0,
                    },
                    victim_state: VictimState::Unknown,
                    note: String::new(),
                    author: "agent".into(),
                    created: t,
                    evidence: Vec::new(),
                }),
            );
        }
    }
    recorder.finish().unwrap();
}

#[test]
fn a_recorded_session_plays_with_the_timeline_and_scrubs_back() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("session.mcap");
    record(&path);
    let timeline = Timeline::new(session::read(&path).unwrap());
    if let Err(e) = station::render::gpu::headless_device() {
        panic!("the review test draws its 3D view and needs a GPU adapter: {e}");
    }
    let mut h = Harness::builder()
        .with_size(egui::vec2(1200.0, 760.0))
        .wgpu()
        .build_eframe(|cc| StationApp::review(cc.wgpu_render_state.as_ref(), timeline, "session"));
    h.step();
    let x = |h: &Harness<StationApp>| h.state().robots[0].mirror.pose.unwrap().pose.x;
    let shown = |h: &Harness<StationApp>| {
        h.state()
            .scene
            .as_ref()
            .unwrap()
            .renderer
            .visible_point_count()
    };
    let held = |h: &Harness<StationApp>| h.state().scene.as_ref().unwrap().renderer.point_count();
    assert_eq!(
        held(&h),
        32 * 24,
        "the session's keyframe is uploaded ahead"
    );
    assert_eq!(shown(&h), 0, "and hidden before its time");
    assert_eq!(x(&h), 0.0, "the review opens at the start");
    assert!(h.state().robots[0].mirror.landmarks.is_empty());
    h.get_by_label("16x").click();
    h.get_by_label("Play").click();
    // Play for about 1.6 s of wall clock: about 26 s of session at 16x.
    let start = Instant::now();
    while start.elapsed() < Duration::from_millis(1600) {
        h.step();
        std::thread::sleep(Duration::from_millis(20));
    }
    let played = h.state().review.as_ref().unwrap().playback.time;
    assert!(played > 20.0 && played < 40.0, "played to {played:.1} s");
    assert!(
        (x(&h) - 0.5 * played).abs() < 0.1,
        "pose {} at {played}",
        x(&h)
    );
    assert_eq!(
        h.state().robots[0].mirror.landmarks.len(),
        1,
        "the victim found at 20 s is there"
    );
    h.get_by_label("Pause").click();
    h.step();
    // On to 45 s: the keyframe taken at 30 s shows, uploaded once.
    h.state_mut().review_seek(45.0);
    h.step();
    assert_eq!(shown(&h), 32 * 24);
    assert_eq!(held(&h), 32 * 24);
    // Scrubbed back before the victim was found: it is gone, and the robot is where it was.
    h.state_mut().review_seek(12.0);
    h.step();
    assert!(h.state().robots[0].mirror.landmarks.is_empty());
    assert!((x(&h) - 6.0).abs() < 0.03, "{}", x(&h));
    assert!(
        h.state().robots[0].mirror.path.len() < 130,
        "the path is that of the first 12 s"
    );
}

#[test]
fn the_export_button_writes_the_hand_in_files_of_the_moment_shown() {
    use proto::messages::MapInfo;
    use proto::tiles::{MapTile, TILE_CELLS, TILE_SIDE, TileKey, content_hash, quantise};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("session.mcap");
    record(&path);
    // A map over the robot's drive: one tile of free cells with an occupied row at y ≈ 2 m.
    let mut session = session::read(&path).unwrap();
    let mut cells = vec![quantise(-2.0); TILE_CELLS];
    for x in 0..TILE_SIDE {
        cells[40 * TILE_SIDE + x] = quantise(3.0);
    }
    let tile = MapTile::pack(TileKey { x: 3, y: 0 }, 1, &cells).unwrap();
    assert_eq!(tile.hash, content_hash(&cells));
    let robot = &mut session.robots[0];
    robot.messages.insert(
        0,
        (
            0.0,
            AgentMessage::MapInfo(MapInfo {
                resolution: 0.05,
                tile_side: TILE_SIDE as u32,
                tiles: 1,
                map_hash: 0,
            }),
        ),
    );
    robot.messages.insert(1, (0.0, AgentMessage::MapTile(tile)));
    let timeline = Timeline::new(session);
    let name = path.display().to_string();
    let mut h = Harness::builder()
        .with_size(egui::vec2(1200.0, 760.0))
        .build_eframe(|cc| StationApp::review(cc.wgpu_render_state.as_ref(), timeline, &name));
    h.state_mut().review_seek(45.0);
    h.step();
    h.get_by_label("Export hand-in files").click();
    let start = Instant::now();
    let outcome = loop {
        h.step();
        let job = h.state().review.as_ref().unwrap().export.clone();
        if let Some(outcome) = job.and_then(|j| j.outcome()) {
            break outcome;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the export never ended"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let said = outcome.unwrap();
    let folder = dir.path().join("session-hand-in");
    assert!(said.contains("session-hand-in"), "{said}");
    h.step();
    h.get_by_label(&said);
    // The victim found at 20 s, as the review shows it at 45 s, in the report and on the map.
    let csv = std::fs::read_to_string(folder.join("victims.csv")).unwrap();
    assert!(
        csv.lines().nth(1).unwrap().starts_with("1,10.000,1.000,"),
        "{csv}"
    );
    let tif = std::fs::read(folder.join("map.tif")).unwrap();
    assert!(tif.starts_with(b"II*\0"));
    let yaml = std::fs::read_to_string(folder.join("map.yaml")).unwrap();
    assert!(yaml.contains("resolution: 0.05"), "{yaml}");
    let pgm = image::open(folder.join("map.pgm")).unwrap().to_luma8();
    assert_eq!(pgm.dimensions(), (64, 64), "the one tile");
    assert_eq!(pgm.get_pixel(5, 63 - 40).0[0], 0, "the occupied row");
    assert_eq!(pgm.get_pixel(5, 10).0[0], 254, "free");
    let ply = std::fs::read(folder.join("cloud.ply")).unwrap();
    assert!(ply.starts_with(b"ply\n"));
}
