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
    c.laser.dropout = Some(0.0);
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
        ros2_bag: false,
    })
    .expect("the simulator records");
    dir.join("laser.clf")
}
