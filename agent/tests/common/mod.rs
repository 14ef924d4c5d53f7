//! Helpers shared by the agent's integration tests.
#![allow(dead_code)]

pub mod peers;

use agent::sense::SensorEvent;
use agent::sense::sim::world::{World, load_world_from_str};
use agent::sense::sim::{SimConfig, SimEvent, Simulator};

/// A closed square room whose inner wall faces are at x, y = ±`half` (walls 0.1 m thick,
/// 1.2 m high), the robot at the origin facing +x, plus `extra` TOML.
pub fn room(half: f64, extra: &str) -> World {
    let c = half + 0.05;
    let source = format!(
        "[start]\nx = 0.0\ny = 0.0\ntheta = 0.0\n\n[[walls]]\npoints = [[{m}, {m}], [{c}, {m}], [{c}, {c}], [{m}, {c}], [{m}, {m}]]\nthickness = 0.1\nheight = 1.2\n\n{extra}",
        m = -c,
    );
    load_world_from_str(&source, "room.toml", None, &SimConfig::default().robot)
        .expect("test room loads")
}

/// A configuration with every noise source, slip and dropout turned off.
pub fn noiseless() -> SimConfig {
    let mut c = SimConfig::default();
    c.laser.noise = Some(0.0);
    c.laser.noise_per_metre = Some(0.0);
    c.laser.dropout = 0.0;
    c.rgbd.noise_coefficient = 0.0;
    c.rgbd.disparity_step = 1e-6;
    c.rgbd.color_noise = 0.0;
    c.thermal.noise = 0.0;
    c.imu.attitude_noise = 0.0;
    c.imu.attitude_bias_sigma = 0.0;
    c.imu.gyro_noise = 0.0;
    c.imu.gyro_bias_sigma = 0.0;
    c.encoders.scale_error_sigma = 0.0;
    c.arm.pan_amplitude = 0.0;
    c.arm.encoder_noise = 0.0;
    c.arm.encoder_offset_sigma = 0.0;
    c.arm.backlash = 0.0;
    let s = &mut c.robot.slip;
    s.dry_longitudinal = 0.0;
    s.slippery_longitudinal = 0.0;
    s.uphill_longitudinal = 0.0;
    s.dry_rotational = 0.0;
    s.slippery_rotational = 0.0;
    s.noise = 0.0;
    s.side_slide = 0.0;
    c
}

/// Runs until the first event of the wanted kind.
pub fn next_of(sim: &mut Simulator, wanted: fn(&SensorEvent) -> bool) -> SimEvent {
    for _ in 0..1_000_000 {
        let event = sim.next_event();
        if wanted(&event.sensor) {
            return event;
        }
    }
    panic!("no such event in a million");
}

/// Runs the simulation until `time` (s).
pub fn run_until(sim: &mut Simulator, time: f64) {
    while sim.time() < time {
        sim.next_event();
    }
}

/// A file under the shared data folder beside the repository, or a loud failure naming it.
pub fn shared_data(relative: &str) -> std::path::PathBuf {
    let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data")
        .join(relative);
    assert!(
        path.exists(),
        "missing real data {}: the tests need ../shared/data beside the repository (see its README)",
        path.display()
    );
    path
}

/// Simulates `seconds` of the robot driving the built-in `world` with noise seed `seed`, the
/// cameras off, into `dir`; its laser log (`dir/laser.clf`, with `truth.txt` beside it).
pub fn sim_log(dir: &std::path::Path, world: &str, seconds: f64, seed: u64) -> std::path::PathBuf {
    agent::commands::sim::record(&agent::commands::sim::SimRunOptions {
        world: world.to_string(),
        config: None,
        duration: seconds,
        seed,
        out: dir.to_path_buf(),
        realtime: false,
        rgbd_every: Some(0.0),
        progress: false,
    })
    .expect("the simulator records");
    dir.join("laser.clf")
}

/// How a map read from `/map` (as the peers print it: `width`, `height`, `resolution`,
/// `origin`, row-major `cells` of 100, 0 and -1) agrees with a map_server map on disk.
#[derive(Debug)]
pub struct MapAgreement {
    /// Cells decided (occupied or free) in either map.
    pub decided: usize,
    /// The share of those with the same state in both.
    pub same: f64,
}

/// Compares a `/map` as a peer printed it with the map_server map `yaml`, cell by cell in
/// the map frame (the two may span different cells).
pub fn map_agreement(map: &serde_json::Value, yaml: &std::path::Path) -> MapAgreement {
    let disk = agent::sense::sim::world::read_map_server(yaml)
        .unwrap_or_else(|e| panic!("{}: {e}", yaml.display()));
    let resolution = map["resolution"].as_f64().expect("a resolution");
    assert!(
        (resolution - disk.resolution).abs() < 1e-6,
        "/map at {resolution} m, the file at {} m",
        disk.resolution
    );
    let (width, height) = (
        map["width"].as_i64().unwrap(),
        map["height"].as_i64().unwrap(),
    );
    let cells: Vec<i64> = map["cells"]
        .as_array()
        .expect("the cells")
        .iter()
        .map(|c| c.as_i64().unwrap())
        .collect();
    assert_eq!(cells.len() as i64, width * height);
    let corner = |x: f64| (x / resolution).round() as i64;
    let (mx, my) = (
        corner(map["origin"][0].as_f64().unwrap()),
        corner(map["origin"][1].as_f64().unwrap()),
    );
    let (dx, dy) = (corner(disk.origin.x), corner(disk.origin.y));
    let of_map = |x: i64, y: i64| -> Option<bool> {
        let (c, r) = (x - mx, y - my);
        if c < 0 || r < 0 || c >= width || r >= height {
            return None;
        }
        match cells[(r * width + c) as usize] {
            100 => Some(true),
            0 => Some(false),
            _ => None,
        }
    };
    let of_disk = |x: i64, y: i64| -> Option<bool> {
        let (c, r) = (x - dx, y - dy);
        if c < 0 || r < 0 || c >= i64::from(disk.width) || r >= i64::from(disk.height) {
            return None;
        }
        disk.cell(c as u32, r as u32)
    };
    let (x0, y0) = (mx.min(dx), my.min(dy));
    let (x1, y1) = (
        (mx + width).max(dx + i64::from(disk.width)),
        (my + height).max(dy + i64::from(disk.height)),
    );
    let (mut decided, mut same) = (0usize, 0usize);
    for y in y0..y1 {
        for x in x0..x1 {
            let (a, b) = (of_map(x, y), of_disk(x, y));
            if a.is_some() || b.is_some() {
                decided += 1;
                same += usize::from(a == b);
            }
        }
    }
    MapAgreement {
        decided,
        same: same as f64 / decided.max(1) as f64,
    }
}
