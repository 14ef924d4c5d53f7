//! Tracking and FastSLAM end to end: on simulated runs with ground truth, and on a slice of the
//! real Intel log with its relations, and on the whole ACES log.

mod common;

use common::shared_data;

use agent::commands::slam::{SlamConfig, SlamOptions, run};
use agent::eval::{absolute_error, read_relations, read_trajectory, relation_error};
use agent::geom::Pose2;
use agent::sense::SensorEvent;
use agent::sense::sim::world::load_world;
use agent::sense::sim::{SimConfig, Simulator};
use agent::slam::fastslam::{FastSlam, FastSlamConfig};
use agent::track::{Tracker, TrackerConfig};
use std::path::{Path, PathBuf};

fn quiet_sim(world: &str, seed: u64) -> Simulator {
    let mut config = SimConfig::default();
    config.rgbd.enabled = false;
    config.thermal.enabled = false;
    let world = load_world(world, &config.robot).unwrap();
    Simulator::new(world, config, seed)
}

#[test]
fn tracking_round_the_maze_island_closes_the_loop() {
    // The maze route starts by driving once round the island (about 18 m, back to its start).
    let mut sim = quiet_sim("maze", 4);
    let mut tracker = Tracker::new(TrackerConfig {
        beam_step: 3,
        ..TrackerConfig::default()
    });
    let start = sim.robot().pose2();
    let mut last = None;
    while sim.time() < 62.0 {
        let event = sim.next_event();
        if let SensorEvent::Laser(scan) = &event.sensor {
            let update = tracker.track(scan, Pose2::new(0.12, 0.0, 0.0), None, None);
            last = Some((update.pose, event.truth.robot.to_pose2()));
        }
    }
    let (estimate, truth) = last.unwrap();
    let truth = start.inverse().compose(&truth);
    let error = (estimate.position() - truth.position()).length();
    assert!(
        sim.robot().distance() > 15.0,
        "drove {} m",
        sim.robot().distance()
    );
    assert!(
        error < 0.25,
        "after the loop: {estimate:?} vs {truth:?} ({error} m)"
    );
}

#[test]
fn copy_on_write_maps_share_what_particles_have_in_common() {
    let mut sim = quiet_sim("arena", 2);
    // Short beams: each update writes a few tiles of a map that keeps growing, as in a building
    // much larger than the laser's reach.
    let config = FastSlamConfig {
        particles: 100,
        max_range: 3.0,
        ..FastSlamConfig::default()
    };
    let mut filter = FastSlam::new(config);
    let mut tracker = Tracker::new(TrackerConfig {
        beam_step: 3,
        ..TrackerConfig::default()
    });
    let mut index = 0;
    while sim.time() < 70.0 {
        if let SensorEvent::Laser(scan) = sim.next_event().sensor {
            let update = tracker.track(&scan, Pose2::new(0.12, 0.0, 0.0), None, None);
            filter.process(index, &scan, Pose2::new(0.12, 0.0, 0.0), update.increment);
            index += 1;
        }
    }
    assert!(filter.updates() > 10, "{} updates", filter.updates());
    let one_map = filter.best_map().tile_count()
        * std::mem::size_of::<f32>()
        * agent::slam::grid::TILE
        * agent::slam::grid::TILE;
    let all = filter.distinct_tile_bytes();
    assert!(
        all < 100 * one_map / 2,
        "100 particles hold {all} bytes of tiles; one map is {one_map}"
    );
}

fn sim_log(dir: &Path, seconds: f64) -> PathBuf {
    common::sim_log(dir, "maze", seconds, 5)
}

fn slam_options(log: PathBuf, dir: &Path, tracker_only: bool) -> SlamOptions {
    let mut config = SlamConfig::default();
    config.tracker.beam_step = 3;
    SlamOptions {
        tracker_only,
        particles: 10,
        threads: 2,
        map: Some(dir.join("map.yaml")),
        config,
        ..SlamOptions::new(log, dir.join("trajectory.txt"))
    }
}

#[test]
fn scans_taken_tilted_by_the_imu_are_dropped_and_the_rest_tracked() {
    let dir = tempfile::tempdir().unwrap();
    let log = sim_log(dir.path(), 20.0);
    // The simulator's IMU log, with the robot pitched 0.3 rad (beyond the 0.1 rad limit)
    // from 8 s to 10 s, as when it climbs a ramp.
    let imu: String = std::fs::read_to_string(dir.path().join("imu.txt"))
        .unwrap()
        .lines()
        .map(|line| {
            let f: Vec<&str> = line.split_whitespace().collect();
            match f[0].parse::<f64>() {
                Ok(t) if (8.0..=10.0).contains(&t) => format!("{} {} 0.3 {}\n", f[0], f[1], f[3]),
                _ => format!("{line}\n"),
            }
        })
        .collect();
    let tilted = dir.path().join("tilted.txt");
    std::fs::write(&tilted, imu).unwrap();
    let scans_in_window = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .filter(|l| l.starts_with("FLASER"))
        .filter(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            let t: f64 = f[f.len() - 3].parse().unwrap();
            (8.0..=10.0).contains(&t)
        })
        .count();
    assert!(
        scans_in_window > 10,
        "{scans_in_window} scans in the window"
    );
    let mut options = slam_options(log, dir.path(), true);
    options.imu = Some(tilted);
    let summary = run(&options).unwrap();
    let dropped = summary
        .failure_reasons
        .iter()
        .find(|(reason, _)| reason == "tilted")
        .map_or(0, |(_, n)| *n);
    // Scans on the edges of the window may be interpolated to just under the limit.
    assert!(
        dropped + 2 >= scans_in_window && dropped <= scans_in_window,
        "{dropped} dropped of {scans_in_window}"
    );
    // Dropped scans follow the motion prior; the track stays close to the truth.
    let truth = read_trajectory(&dir.path().join("truth.txt")).unwrap();
    let estimate = read_trajectory(&options.trajectory).unwrap();
    let (error, _) = absolute_error(&estimate, &truth).unwrap();
    assert!(error.mean < 0.2, "{error:?}");
}

#[test]
fn agent_slam_on_a_simulated_log_follows_the_truth() {
    let dir = tempfile::tempdir().unwrap();
    let log = sim_log(dir.path(), 30.0);
    let truth = read_trajectory(&dir.path().join("truth.txt")).unwrap();
    for tracker_only in [true, false] {
        let summary = run(&slam_options(log.clone(), dir.path(), tracker_only)).unwrap();
        assert_eq!(summary.scans, truth.poses.len());
        let estimate = read_trajectory(&dir.path().join("trajectory.txt")).unwrap();
        assert_eq!(estimate.poses.len(), truth.poses.len());
        let (error, matched) = absolute_error(&estimate, &truth).unwrap();
        assert_eq!(matched, truth.poses.len());
        assert!(error.mean < 0.15, "tracker only {tracker_only}: {error:?}");
        let map = image::open(dir.path().join("map.pgm")).unwrap().to_luma8();
        let occupied = map.pixels().filter(|p| p.0[0] == 0).count();
        assert!(occupied > 500, "{occupied} occupied cells");
    }
}

#[test]
fn tracking_a_slice_of_the_intel_log_is_locally_accurate() {
    let dir = tempfile::tempdir().unwrap();
    let mut options = slam_options(shared_data("intel/intel.clf"), dir.path(), true);
    options.config.tracker.beam_step = 1;
    options.max_scans = Some(2500);
    options.map = None;
    let summary = run(&options).unwrap();
    assert_eq!(summary.scans, 2500);
    let estimate = read_trajectory(&options.trajectory).unwrap();
    // The tracker alone drifts over long loops; between scans less than 10 s apart it must be
    // accurate (published plain scan matching: 0.22 m over all relations).
    let relations: Vec<_> = read_relations(&shared_data("intel/intel.relations"))
        .unwrap()
        .into_iter()
        .filter(|r| (r.t2 - r.t1).abs() < 10.0)
        .collect();
    let error = relation_error(&estimate, &relations);
    assert!(
        error.matched > 200,
        "{} relations in the slice",
        error.matched
    );
    // Measured 0.028 m and 0.23° with the release build.
    assert!(error.translation.mean < 0.04, "{:?}", error.translation);
    assert!(error.rotation_deg.mean < 0.5, "{:?}", error.rotation_deg);
}

#[test]
fn localising_on_a_saved_map_follows_the_truth_and_leaves_the_map_alone() {
    let dir = tempfile::tempdir().unwrap();
    let log = sim_log(dir.path(), 30.0);
    // Build a map, then localise the same run on it.
    run(&slam_options(log.clone(), dir.path(), false)).unwrap();
    let before = std::fs::read(dir.path().join("map.pgm")).unwrap();
    let mut options = slam_options(log, dir.path(), false);
    options.prior_map = Some(dir.path().join("map.yaml"));
    options.localize = true;
    options.map = Some(dir.path().join("localised.yaml"));
    run(&options).unwrap();
    let truth = read_trajectory(&dir.path().join("truth.txt")).unwrap();
    let estimate = read_trajectory(&options.trajectory).unwrap();
    let (error, _) = absolute_error(&estimate, &truth).unwrap();
    assert!(error.mean < 0.15, "{error:?}");
    // The map written after localisation is the prior map, unchanged.
    let after = std::fs::read(dir.path().join("localised.pgm")).unwrap();
    assert_eq!(before.len(), after.len());
    let differing = before.iter().zip(&after).filter(|(a, b)| a != b).count();
    assert!(differing < before.len() / 100, "{differing} bytes changed");
}

#[test]
fn loop_closure_on_a_slice_of_the_intel_log_corrects_the_trackers_drift() {
    use agent::sense::carmen::{CarmenReader, CarmenRecord, LaserKind};
    use agent::slam::graph::{GraphConfig, LoopClosing};
    let path = shared_data("intel/intel.clf");
    let file = std::fs::File::open(&path).unwrap();
    let reader = CarmenReader::new(std::io::BufReader::new(file), "intel.clf");
    let mut tracker = Tracker::new(TrackerConfig::default());
    let mut graph = LoopClosing::new(GraphConfig::default());
    // The same run without the final pass, to show what it adds.
    let mut online_only = LoopClosing::new(GraphConfig {
        final_search_every: 0,
        ..GraphConfig::default()
    });
    let (mut stamps, mut tracked) = (Vec::new(), Vec::new());
    for record in reader {
        let CarmenRecord::Laser(laser) = record.unwrap() else {
            continue;
        };
        if laser.kind == LaserKind::Rear {
            continue;
        }
        let update = tracker.track(&laser.scan, laser.mount, None, None);
        for g in [&mut graph, &mut online_only] {
            g.process(
                tracked.len(),
                &laser.scan,
                laser.mount,
                update.pose,
                update.outcome.is_ok(),
            );
        }
        stamps.push(laser.scan.time);
        tracked.push(update.pose);
        if tracked.len() == 4000 {
            break;
        }
    }
    let corrected = graph.trajectory(&tracked);
    let stats = graph.stats();
    assert!(stats.closures > 50, "{stats:?}");
    assert!(stats.final_closures > 0, "{stats:?}");
    let online = online_only.trajectory(&tracked);
    assert_eq!(online_only.stats().final_searches, 0);
    let as_trajectory = |poses: &[Pose2]| agent::eval::Trajectory {
        poses: stamps.iter().copied().zip(poses.iter().copied()).collect(),
    };
    // Relations between scans far apart in time: where drift shows.
    let relations: Vec<_> = read_relations(&shared_data("intel/intel.relations"))
        .unwrap()
        .into_iter()
        .filter(|r| (r.t2 - r.t1).abs() > 30.0)
        .collect();
    let before = relation_error(&as_trajectory(&tracked), &relations);
    let after = relation_error(&as_trajectory(&corrected), &relations);
    assert!(
        after.matched > 100,
        "{} relations in the slice",
        after.matched
    );
    assert!(
        after.translation.mean < 0.5 * before.translation.mean,
        "tracker {:?}, with loop closure {:?}",
        before.translation,
        after.translation
    );
    assert!(after.translation.mean < 0.25, "{:?}", after.translation);
    let without_final = relation_error(&as_trajectory(&online), &relations);
    eprintln!(
        "long relations: tracker {:.3} m, online closures {:.3} m, with the final pass {:.3} m",
        before.translation.mean, without_final.translation.mean, after.translation.mean
    );
    assert!(
        after.translation.mean <= without_final.translation.mean,
        "final pass {:?}, online closures only {:?}",
        after.translation,
        without_final.translation
    );
}

#[test]
fn the_whole_aces_log_keeps_its_benchmark_figures() {
    // `agent slam` with its defaults over the whole ACES log, scored on all its relations:
    // release build 0.0586 m mean, 18 relations over 0.5 m. A tracker change once made it
    // 0.217 m and 50 (broken places at the log's end, against its start), and no test caught it.
    let dir = tempfile::tempdir().unwrap();
    let options = SlamOptions {
        map: None,
        ..SlamOptions::new(
            shared_data("aces/aces.clf"),
            dir.path().join("trajectory.txt"),
        )
    };
    let summary = run(&options).unwrap();
    assert!(summary.failed_matches <= 5, "{summary}");
    let estimate = read_trajectory(&options.trajectory).unwrap();
    let relations = read_relations(&shared_data("aces/aces.relations")).unwrap();
    let error = relation_error(&estimate, &relations);
    assert_eq!(error.matched, error.total, "{:?}", error.left_out);
    let broken = error
        .per_relation
        .iter()
        .filter(|(_, translation, _)| *translation > 0.5)
        .count();
    eprintln!(
        "ACES: {:?}, {broken} over 0.5 m; {summary}",
        error.translation
    );
    assert!(
        error.translation.mean < 0.07 && broken <= 20,
        "{:?}, {broken} relations off by more than 0.5 m",
        error.translation
    );
}
