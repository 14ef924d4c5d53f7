//! Whole runs: slip, collisions, the built-in routes, reachable area, and what `agent sim` writes.

mod common;

use agent::commands::sim::{SimRunOptions, record};
use agent::sense::SensorEvent;
use agent::sense::sim::world::{World, load_world};
use agent::sense::sim::{SimConfig, Simulator};
use common::{noiseless, room, run_until};
use std::collections::BTreeMap;
use std::path::Path;

fn straight_drive(extra: &str) -> (f64, f64) {
    let script = "[[script]]\nduration = 8.0\nlinear = 0.4\n";
    let mut config = SimConfig::default();
    config.rgbd.enabled = false;
    config.thermal.enabled = false;
    let mut world = room(5.0, &format!("{script}{extra}"));
    world.start.x = -4.0;
    let mut sim = Simulator::new(world, config, 11);
    run_until(&mut sim, 8.5);
    (sim.robot().distance(), sim.encoders().distance())
}

#[test]
fn slippery_floor_makes_odometry_overestimate_the_distance() {
    let (dry_true, dry_odometry) = straight_drive("");
    let wet = "[[floor_regions]]\npolygon = [[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]]\nslip = 0.8\n";
    let (wet_true, wet_odometry) = straight_drive(wet);
    let (dry_ratio, wet_ratio) = (dry_true / dry_odometry, wet_true / wet_odometry);
    assert!(
        (dry_odometry - wet_odometry).abs() < 0.1,
        "the tracks turned alike"
    );
    assert!(dry_ratio > 0.9 && dry_ratio < 1.0, "dry floor: {dry_ratio}");
    assert!(
        wet_ratio < dry_ratio - 0.2,
        "wet {wet_ratio} vs dry {dry_ratio}"
    );
}

#[test]
fn a_collision_stops_the_robot_at_the_wall_and_is_counted_once() {
    let script = "[[script]]\nduration = 10.0\nlinear = 0.5\n";
    let config = noiseless();
    let radius = config.robot.footprint_radius;
    let mut sim = Simulator::new(room(2.0, script), config, 1);
    let mut furthest: f64 = 0.0;
    while sim.time() < 10.0 {
        let event = sim.next_event();
        furthest = furthest.max(event.truth.robot.translation.x);
    }
    assert!(furthest < 2.0 - radius, "passed into the wall: {furthest}");
    assert!(furthest > 2.0 - radius - 0.01, "stopped short: {furthest}");
    assert_eq!(sim.robot().collisions(), 1);
    assert_eq!(sim.robot().velocity().linear, 0.0);
    assert!(sim.robot().in_contact());
}

#[test]
fn the_robot_climbs_a_step_it_can_and_stops_at_one_it_cannot() {
    let drive = |height: f64| {
        let extra = format!(
            "[[steps]]\ncenter = [2.0, 0.0]\nsize = [2.0, 1.5]\nheight = {height}\n\n[[script]]\nduration = 5.0\nlinear = 0.4\n"
        );
        let mut sim = Simulator::new(room(3.0, &extra), noiseless(), 1);
        run_until(&mut sim, 5.0);
        (sim.robot().pose3().translation, sim.robot().collisions())
    };
    let (low, low_hits) = drive(0.05);
    assert!(
        low.x > 1.5 && (low.z - 0.05).abs() < 1e-9 && low_hits == 0,
        "{low:?}"
    );
    let (high, high_hits) = drive(0.15);
    assert!(high.x < 1.0 - 0.29 && high_hits == 1, "{high:?}");
}

fn drive_route(name: &str, seconds: f64) -> (u64, f64) {
    let mut config = SimConfig::default();
    config.rgbd.enabled = false;
    config.thermal.enabled = false;
    config.laser.rate_hz = Some(1.0);
    let world = load_world(name, &config.robot).unwrap();
    let mut sim = Simulator::new(world, config, 7);
    run_until(&mut sim, seconds);
    (sim.robot().collisions(), sim.robot().distance())
}

#[test]
fn the_built_in_routes_are_driven_without_collisions() {
    for (name, seconds, min_distance) in [
        ("arena", 400.0, 90.0),
        ("maze", 300.0, 80.0),
        ("lab", 300.0, 60.0),
    ] {
        let (collisions, distance) = drive_route(name, seconds);
        assert_eq!(collisions, 0, "{name}");
        assert!(distance > min_distance, "{name}: only {distance} m");
    }
}

#[test]
fn reachable_area_of_a_square_room_is_the_room_less_the_footprint() {
    let config = SimConfig::default();
    let world = room(2.0, "");
    let sim = Simulator::new(world, config.clone(), 1);
    let side = 4.0 - 2.0 * config.robot.footprint_radius;
    let area = sim.reachable().area();
    assert!(
        (area / (side * side) - 1.0).abs() < 0.05,
        "{area} m² vs {}",
        side * side
    );
    assert!(sim.reachable().contains(glam::DVec2::new(1.6, 1.6)));
    assert!(!sim.reachable().contains(glam::DVec2::new(1.8, 0.0)));
}

#[test]
fn a_walking_person_blocks_the_laser_only_while_passing() {
    let person = "[[people]]\nfrom = [1.0, -1.5]\nto = [1.0, 1.5]\nspeed = 1.0\n";
    let mut config = noiseless();
    config.rgbd.enabled = false;
    config.thermal.enabled = false;
    let mut sim = Simulator::new(room(2.0, person), config, 1);
    let mut ahead = Vec::new();
    while sim.time() < 6.0 {
        if let SensorEvent::Laser(scan) = sim.next_event().sensor {
            ahead.push((scan.time, f64::from(scan.ranges[540])));
        }
    }
    let blocked = ahead.iter().filter(|(_, r)| *r < 1.0).count();
    let clear = ahead.iter().filter(|(_, r)| *r > 1.8).count();
    // The person crosses the beam twice in 6 s, taking ~0.5 s each time (0.5 m wide at 1 m/s).
    assert!(blocked > 20 && blocked < 80, "blocked {blocked} scans");
    assert!(clear > 100, "clear {clear} scans");
}

fn read_tree(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut files = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let name = path.strip_prefix(dir).unwrap().display().to_string();
                files.insert(name, std::fs::read(&path).unwrap());
            }
        }
    }
    files
}

fn options(world: &str, seed: u64, out: &Path) -> SimRunOptions {
    SimRunOptions {
        world: world.to_string(),
        config: None,
        duration: 12.0,
        seed,
        out: out.to_path_buf(),
        realtime: false,
        rgbd_every: Some(4.0),
        progress: false,
        ros2_bag: false,
    }
}

#[test]
fn the_same_seed_gives_identical_files_and_another_seed_does_not() {
    let dirs: Vec<_> = (0..3).map(|_| tempfile::tempdir().unwrap()).collect();
    for (dir, seed) in dirs.iter().zip([7, 7, 8]) {
        record(&options("arena", seed, dir.path())).unwrap();
    }
    let trees: Vec<_> = dirs.iter().map(|d| read_tree(d.path())).collect();
    assert!(trees[0].len() > 10, "{:?}", trees[0].keys());
    // Every file in its place, none left under a temporary name.
    for name in [
        "laser.clf",
        "truth.txt",
        "imu.txt",
        "rgbd/rgb.txt",
        "rgbd/depth.txt",
    ] {
        assert!(trees[0].contains_key(name), "{name} missing");
    }
    assert!(
        trees[0].keys().all(|n| !n.ends_with(".part")),
        "{:?}",
        trees[0].keys()
    );
    assert_eq!(
        trees[0].keys().collect::<Vec<_>>(),
        trees[1].keys().collect::<Vec<_>>()
    );
    for (name, bytes) in &trees[0] {
        assert!(
            bytes == &trees[1][name],
            "{name} differs between two runs with one seed"
        );
    }
    assert_ne!(trees[0]["laser.clf"], trees[2]["laser.clf"]);
}

#[test]
fn agent_sim_writes_a_carmen_log_truth_and_tum_frames() {
    let dir = tempfile::tempdir().unwrap();
    let summary = record(&options("arena", 7, dir.path())).unwrap();
    assert_eq!(summary.scans, 12 * 40 + 1);
    assert_eq!(summary.frames, 4);
    assert_eq!(summary.collisions, 0);
    let log = std::fs::read_to_string(dir.path().join("laser.clf")).unwrap();
    let mut flaser_times = Vec::new();
    let mut params = Vec::new();
    for line in log.lines() {
        let fields: Vec<&str> = line.split_whitespace().collect();
        match fields.first() {
            Some(&"FLASER") => {
                let n: usize = fields[1].parse().unwrap();
                assert_eq!(n, 1081);
                assert_eq!(fields.len(), 2 + n + 9);
                assert_eq!(fields[2 + n + 7], "sim");
                flaser_times.push(fields[2 + n + 6].parse::<f64>().unwrap());
            }
            Some(&"ODOM") => assert_eq!(fields.len(), 10),
            Some(&"PARAM") => params.push(fields[1].to_string()),
            _ => {}
        }
    }
    assert!(params.contains(&"laser_front_laser_fov".to_string()));
    // Our reader takes the geometry back from the PARAM lines.
    let reader = agent::sense::carmen::CarmenReader::new(log.as_bytes(), "laser.clf");
    let scan = reader
        .filter_map(|r| match r.unwrap() {
            agent::sense::carmen::CarmenRecord::Laser(l) => Some(l),
            _ => None,
        })
        .next()
        .unwrap();
    assert!((scan.scan.angle_min + 135f64.to_radians()).abs() < 1e-9);
    assert!((scan.scan.angle_increment - 0.25f64.to_radians()).abs() < 1e-9);
    assert!((scan.mount.x - 0.12).abs() < 1e-9);
    assert_eq!(scan.scan.range_max, 30.0);
    assert!(params.contains(&"robot_frontlaser_offset".to_string()));
    let truth = std::fs::read_to_string(dir.path().join("truth.txt")).unwrap();
    let truth_times: Vec<f64> = truth
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.split_whitespace().next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(truth_times, flaser_times);
    // TUM layout: indexes point at 16-bit depth PNGs in units of 1/5000 m.
    let depth_index = std::fs::read_to_string(dir.path().join("rgbd/depth.txt")).unwrap();
    let first = depth_index.lines().find(|l| !l.starts_with('#')).unwrap();
    let file = first.split_whitespace().nth(1).unwrap();
    let depth = image::open(dir.path().join("rgbd").join(file)).unwrap();
    assert!(matches!(depth, image::DynamicImage::ImageLuma16(_)));
    let depth = depth.to_luma16();
    let valid: Vec<u16> = depth.pixels().map(|p| p.0[0]).filter(|&d| d > 0).collect();
    assert!(valid.len() > 10_000);
    assert!(
        valid.iter().all(|d| (2500..=22500).contains(d)),
        "depth outside 0.5–4.5 m"
    );
    let groundtruth = std::fs::read_to_string(dir.path().join("rgbd/groundtruth.txt")).unwrap();
    assert_eq!(
        groundtruth.lines().filter(|l| !l.starts_with('#')).count(),
        4
    );
    assert!(dir.path().join("world.png").exists());
    // The reachable area reads back as a map_server map of the same area.
    let yaml = dir.path().join("reachable.yaml");
    let map = image::open(dir.path().join("reachable.pgm"))
        .unwrap()
        .to_luma8();
    let free = map.pixels().filter(|p| p.0[0] == 254).count() as f64 * 0.05 * 0.05;
    assert!(
        (free - summary.reachable_area).abs() < 1e-6,
        "{free} vs {}",
        summary.reachable_area
    );
    assert!(
        std::fs::read_to_string(yaml)
            .unwrap()
            .contains("resolution: 0.05")
    );
}

#[test]
fn odometry_drifts_from_the_truth_in_the_arena() {
    let mut config = SimConfig::default();
    config.rgbd.enabled = false;
    config.thermal.enabled = false;
    let world: World = load_world("arena", &config.robot).unwrap();
    let mut sim = Simulator::new(world, config, 7);
    run_until(&mut sim, 120.0);
    let truth = sim.robot().distance();
    let odometry = sim.encoders().distance();
    // Slip on the ramps and the wet corridor: the tracks turn further than the body moves.
    assert!(
        odometry > truth * 1.02,
        "odometry {odometry} m, truth {truth} m"
    );
    assert!(odometry < truth * 1.5);
}

#[test]
fn sim_config_prints_every_default_and_reads_back() {
    let defaults = SimConfig::default();
    let text = defaults.to_toml();
    assert!(
        text.contains("[laser]") && text.contains("beams = 1081"),
        "{text}"
    );
    let back = SimConfig::from_toml(&text, "defaults.toml").unwrap();
    assert_eq!(back.laser.spec(), defaults.laser.spec());
    assert_eq!(back.robot, defaults.robot);
    assert_eq!(back.rgbd.intrinsics(), defaults.rgbd.intrinsics());
}

#[test]
fn a_robot_pressed_against_a_wall_can_still_turn_away() {
    let script = "[[script]]\nduration = 6.0\nlinear = 0.5\n\n[[script]]\nduration = 3.0\nlinear = 0.3\nangular = 1.0\n";
    let mut sim = Simulator::new(room(2.0, script), noiseless(), 1);
    run_until(&mut sim, 6.0);
    let heading_at_wall = sim.robot().pose2().theta;
    run_until(&mut sim, 9.0);
    let pose = sim.robot().pose2();
    assert!(
        (pose.theta - heading_at_wall).abs() > 1.0,
        "did not turn: {}",
        pose.theta
    );
    assert!(
        pose.y.abs() > 0.1,
        "did not drive off along the wall: {pose:?}"
    );
}

#[test]
fn a_robot_driven_off_the_top_of_a_ramp_stops_at_the_edge_and_can_back_away() {
    // A ramp up to 0.3 m whose high end drops straight to the floor (x = 2.5); the robot drives up
    // it and on, then reverses. Half its footprint over the drop must not jam it: it stops with
    // its centre at the edge, counted as a contact, and drives back down.
    let extra = "[[ramps]]\ncenter = [1.5, 0.0]\nsize = [2.0, 2.0]\nslope = 0.1489\nascent = \"+x\"\n\n\
                 [[script]]\nduration = 8.0\nlinear = 0.4\n\n\
                 [[script]]\nduration = 5.0\nlinear = -0.4\n";
    let world = room(4.0, extra);
    let mut sim = Simulator::new(world, noiseless(), 1);
    run_until(&mut sim, 8.0);
    let at_edge = sim.robot().pose3().translation;
    assert!(
        (at_edge.x - 2.5).abs() < 0.05 && at_edge.z > 0.25,
        "should stand at the edge, on the ramp: {at_edge:?}"
    );
    assert_eq!(sim.robot().collisions(), 1, "the drop is a contact");
    run_until(&mut sim, 13.0);
    let back = sim.robot().pose3().translation;
    assert!(back.x < at_edge.x - 1.0, "did not back away: {back:?}");
}

#[test]
fn a_person_walking_at_a_standing_robot_waits_short_of_it() {
    // The walk passes through the robot's centre: the person stops a hand's breadth short and
    // never touches it; the laser straight ahead keeps seeing them there.
    let person = "[[people]]\nfrom = [1.5, 0.0]\nto = [-1.5, 0.0]\nspeed = 1.0\n";
    let mut config = noiseless();
    config.rgbd.enabled = false;
    config.thermal.enabled = false;
    let mut sim = Simulator::new(room(2.0, person), config, 1);
    let mut nearest = f64::INFINITY;
    while sim.time() < 4.0 {
        if let SensorEvent::Laser(scan) = sim.next_event().sensor {
            nearest = nearest.min(f64::from(scan.ranges[540]));
        }
    }
    let person = sim.scene().people().next().expect("one person");
    let (d, _) = person.footprint_distance(sim.robot().pose2().position());
    let footprint = sim.config().robot.footprint_radius;
    assert!(
        d > footprint && d < footprint + 0.2,
        "waits {d} m from the robot's centre"
    );
    assert_eq!(sim.robot().struck(), 0);
    assert_eq!(sim.robot().collisions(), 0);
    assert!(nearest < 0.6, "the laser saw them come: {nearest}");
}
