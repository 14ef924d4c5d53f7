//! The reconstruction on real Kinect frames (`../shared/data/rgbd`): the planes of a dining room
//! (five frames with poses, fused) and of an office desk (one frame) come out with the right
//! orientations and labels, and the files written open in a PLY parser.

mod common;

use agent::commands::recon::{ReconOptions, run};
use agent::recon::classify::PlaneLabel;
use agent::recon::frames::{Layout, LoadOptions};
use ply_rs_bw::parser::Parser;
use ply_rs_bw::ply::DefaultElement;
use std::path::Path;

#[derive(serde::Deserialize)]
struct PlaneRecord {
    label: PlaneLabel,
    normal: [f64; 3],
    area_m2: f64,
    hull: Vec<[f64; 3]>,
}

fn angle(a: [f64; 3], b: [f64; 3]) -> f64 {
    let dot: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
    dot.abs().clamp(0.0, 1.0).acos().to_degrees()
}

fn recon(frames: &Path, layout: Layout, intrinsics: [f64; 4], out: &Path) -> Vec<PlaneRecord> {
    let options = ReconOptions {
        frames: frames.to_path_buf(),
        load: LoadOptions {
            intrinsics: Some(intrinsics),
            ..LoadOptions::new(layout)
        },
        ply: Some(out.join("cloud.ply")),
        planes: Some(out.join("planes.json")),
        png: Some(out.join("planes.png")),
        voxel: 0.01,
        no_icp: false,
        map: None,
        true_map: false,
    };
    let summary = run(&options).expect("the frames reconstruct");
    println!("{summary}");
    let text = std::fs::read_to_string(out.join("planes.json")).unwrap();
    serde_json::from_str(&text).expect("the planes file is a list of planes")
}

/// The largest plane with `label`.
fn largest(planes: &[PlaneRecord], label: PlaneLabel) -> &PlaneRecord {
    planes
        .iter()
        .filter(|p| p.label == label)
        .max_by(|a, b| a.area_m2.total_cmp(&b.area_m2))
        .unwrap_or_else(|| panic!("no {label:?} plane"))
}

#[test]
fn five_dining_room_frames_fuse_into_a_level_floor_table_and_upright_walls() {
    let out = tempfile::tempdir().unwrap();
    let planes = recon(
        &common::shared_data("rgbd/slambook"),
        Layout::Slambook,
        [518.0, 519.0, 325.5, 253.5],
        out.path(),
    );
    let floor = largest(&planes, PlaneLabel::Floor);
    let table = largest(&planes, PlaneLabel::Horizontal);
    assert!(
        floor.area_m2 > 5.0,
        "the floor is large: {} m²",
        floor.area_m2
    );
    assert!(table.area_m2 > 0.5, "the table top: {} m²", table.area_m2);
    assert!(angle(floor.normal, table.normal) < 5.0);
    let walls: Vec<&PlaneRecord> = planes
        .iter()
        .filter(|p| p.label == PlaneLabel::Wall && p.area_m2 > 1.0)
        .collect();
    assert!(walls.len() >= 2, "{} large walls", walls.len());
    for wall in walls {
        let a = angle(floor.normal, wall.normal);
        assert!(a > 80.0, "a wall {a:.1}° from the floor's normal");
    }
    // Both PLY files read back.
    let parser = Parser::<DefaultElement>::new();
    for (name, element, at_least) in [
        ("cloud.ply", "vertex", 100_000),
        ("cloud_planes.ply", "face", planes.len()),
    ] {
        let file = std::fs::File::open(out.path().join(name)).unwrap();
        let ply = parser
            .read_ply(&mut std::io::BufReader::new(file))
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(ply.payload[element].len() >= at_least, "{name}");
    }
    assert!(image::open(out.path().join("planes-5.png")).is_ok());
}

#[test]
fn the_office_frame_gives_the_desk_top_above_the_floor() {
    let out = tempfile::tempdir().unwrap();
    let planes = recon(
        &common::shared_data("rgbd/tum"),
        Layout::Tum,
        [517.3, 516.5, 318.6, 255.3],
        out.path(),
    );
    let floor = largest(&planes, PlaneLabel::Floor);
    let desk = largest(&planes, PlaneLabel::Horizontal);
    assert!(angle(floor.normal, desk.normal) < 5.0);
    // The desk top stands 0.5–1 m above the floor, along the floor's normal.
    let height = |p: &PlaneRecord| {
        p.hull
            .iter()
            .map(|q| q.iter().zip(floor.normal).map(|(a, b)| a * b).sum::<f64>())
            .sum::<f64>()
            / p.hull.len() as f64
    };
    let rise = (height(desk) - height(floor)).abs();
    assert!(
        (0.5..1.0).contains(&rise),
        "desk {rise:.2} m above the floor"
    );
}

#[test]
fn simulated_arena_frames_are_scored_against_the_true_surfaces() {
    let out = tempfile::tempdir().unwrap();
    agent::commands::sim::record(&agent::commands::sim::SimRunOptions {
        world: "arena".into(),
        config: None,
        duration: 60.0,
        seed: 3,
        out: out.path().to_path_buf(),
        realtime: false,
        rgbd_every: Some(6.0),
        progress: false,
        ros2_bag: false,
    })
    .expect("the simulator records");
    let summary = run(&ReconOptions {
        frames: out.path().join("rgbd"),
        load: LoadOptions::new(Layout::Tum),
        ply: None,
        planes: None,
        png: None,
        voxel: 0.02,
        no_icp: false,
        map: None,
        true_map: false,
    })
    .expect("the simulated frames reconstruct");
    println!("{summary}");
    assert!(
        !summary.up_from_data,
        "the robot's frames come with gravity"
    );
    let truth = summary.truth.expect("simulated frames carry ground truth");
    assert!(truth.keyframes >= 8, "{} keyframes", truth.keyframes);
    assert!(truth.distance_after < 0.02, "{truth:?}");
    // ICP against the floor and the scan taken with each frame brings the points nearer the
    // true surfaces than the arm's encoders put them, though never nearer than the depth's noise.
    assert!(truth.distance_after < truth.distance_before, "{truth:?}");
    assert!(truth.distance_floor < truth.distance_after, "{truth:?}");
    assert!(truth.recall() >= 0.75, "{truth:?}");
    assert!(truth.label_accuracy() >= 0.75, "{truth:?}");
}
