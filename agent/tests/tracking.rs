//! The scan-matching trackers on scans the simulator's laser takes of a known world.

use agent::geom::{Pose2, Pose3};
use agent::rng::Rng;
use agent::sense::LaserScan;
use agent::sense::sim::laser::{Laser, LaserConfig};
use agent::sense::sim::robot::RobotConfig;
use agent::sense::sim::scene::Scene;
use agent::sense::sim::world::load_world;
use agent::track::{RecoveryConfig, TrackUpdate, Tracker, TrackerConfig, TrackerKind};

fn scan_at(scene: &Scene, laser: &Laser, time: f64, pose: Pose2, rng: &mut Rng) -> LaserScan {
    let body = Pose3::from_xyz_rpy(pose.x, pose.y, 0.0, 0.0, 0.0, pose.theta);
    laser.scan(time, &body, agent::control::Twist::default(), scene, rng)
}

/// Tracks two scans of the maze `gap` seconds apart, the robot moved by `motion`.
fn track_pair(tracker_config: TrackerConfig, motion: Pose2, noise: bool, gap: f64) -> TrackUpdate {
    let world = load_world("maze", &RobotConfig::default()).unwrap();
    let scene = Scene::new(&world);
    let mut config = LaserConfig {
        position: [0.0, 0.0, 0.35],
        ..LaserConfig::default()
    };
    if !noise {
        config.noise = Some(0.0);
        config.noise_per_metre = Some(0.0);
        config.dropout = Some(0.0);
    }
    let laser = Laser::new(config);
    let mut rng = Rng::new(1, "test");
    let start = world.start;
    let first = scan_at(&scene, &laser, 0.0, start, &mut rng);
    let second = scan_at(&scene, &laser, gap, start.compose(&motion), &mut rng);
    let mut tracker = Tracker::new(tracker_config);
    tracker.track(&first, Pose2::default(), None, None);
    tracker.track(&second, Pose2::default(), None, None)
}

fn recover(kind: TrackerKind, motion: Pose2, noise: bool) -> Pose2 {
    let config = TrackerConfig {
        kind,
        ..TrackerConfig::default()
    };
    let update = track_pair(config, motion, noise, 0.1);
    if let Err(e) = update.outcome {
        panic!("{kind:?} noise {noise}: {e}");
    }
    update.increment
}

#[test]
fn both_trackers_recover_a_known_rigid_motion() {
    let motion = Pose2::new(0.12, -0.05, 0.08);
    for kind in [TrackerKind::Mbicp, TrackerKind::OgMbicp] {
        for noise in [false, true] {
            let got = recover(kind, motion, noise);
            let error = motion.inverse().compose(&got);
            let tolerance = if noise { 0.01 } else { 0.002 };
            assert!(
                error.position().length() < tolerance && error.theta.abs() < tolerance,
                "{kind:?} noise {noise}: {got:?} for {motion:?}"
            );
        }
    }
}

#[test]
fn after_a_gap_in_the_data_the_search_finds_a_turn_no_iterative_match_reaches() {
    // Two seconds without scans, in which the robot turned 90° and drove 0.45 m. (Turns
    // nearer 180° are ambiguous here: the robot stands in a corridor, which looks the same
    // both ways.)
    let motion = Pose2::new(0.4, -0.2, 90f64.to_radians());
    for kind in [TrackerKind::Mbicp, TrackerKind::OgMbicp] {
        let with = |enabled| TrackerConfig {
            kind,
            recovery: RecoveryConfig {
                enabled,
                ..RecoveryConfig::default()
            },
            ..TrackerConfig::default()
        };
        let off = |update: &TrackUpdate| {
            let error = motion.inverse().compose(&update.increment);
            (error.position().length(), error.theta.abs())
        };
        let found = track_pair(with(true), motion, true, 2.0);
        assert!(found.outcome.is_ok(), "{kind:?}: {:?}", found.outcome);
        let (distance, angle) = off(&found);
        assert!(distance < 0.02 && angle < 0.01, "{kind:?}: {found:?}");
        // Without the search the matcher, starting from standing still, cannot get there.
        let (distance, angle) = off(&track_pair(with(false), motion, true, 2.0));
        assert!(
            distance > 0.1 || angle > 0.1,
            "{kind:?}: {distance} m {angle} rad"
        );
    }
}

#[test]
fn a_robot_standing_still_stays_where_it_is() {
    // A minute at 40 Hz standing in the maze: each match has a small bias of its own, which must
    // not add up (adding every scan to the grid, a standing robot drifted 4 mm a second).
    let world = load_world("maze", &RobotConfig::default()).unwrap();
    let scene = Scene::new(&world);
    let laser = Laser::new(LaserConfig::default());
    let mut rng = Rng::new(2, "standing");
    let mut tracker = Tracker::new(TrackerConfig::default());
    for i in 0..2400 {
        let scan = scan_at(&scene, &laser, i as f64 * 0.025, world.start, &mut rng);
        tracker.track(&scan, Pose2::new(0.12, 0.0, 0.0), None, None);
    }
    let drift = tracker.pose();
    assert!(
        drift.position().length() < 0.01 && drift.theta.abs() < 0.005,
        "drifted {drift:?} in 60 s"
    );
}

/// Tracks a low-cost 360° lidar (LDS-02: 5 Hz, each beam measured in turn) on a robot turning
/// on the spot at 1 rad/s for `seconds`; the tracker's heading error at the end (rad).
fn turning_heading_error(deskew: bool, seconds: f64) -> f64 {
    use agent::control::Twist;
    use agent::sense::sim::laser::LaserModel;
    let world = load_world("maze", &RobotConfig::default()).unwrap();
    let scene = Scene::new(&world);
    let laser = Laser::new(LaserConfig {
        model: LaserModel::Lds02,
        position: [0.0, 0.0, 0.2],
        ..LaserConfig::default()
    });
    let mut rng = Rng::new(3, "turning");
    let mut tracker = Tracker::new(TrackerConfig {
        deskew,
        ..TrackerConfig::default()
    });
    let turn = Twist {
        linear: 0.0,
        angular: 1.0,
    };
    let scans = (seconds * 5.0) as usize;
    for i in 0..=scans {
        let t = i as f64 * 0.2;
        let at = world.start.compose(&Pose2::new(0.0, 0.0, t));
        let body = Pose3::from_xyz_rpy(at.x, at.y, 0.0, 0.0, 0.0, at.theta);
        let scan = laser.scan(t, &body, turn, &scene, &mut rng);
        let update = tracker.track(&scan, Pose2::default(), None, None);
        assert!(update.outcome.is_ok(), "scan {i}: {:?}", update.outcome);
    }
    agent::geom::normalize_angle(tracker.pose().theta - scans as f64 * 0.2).abs()
}

#[test]
fn a_spinning_lidar_on_a_robot_turning_on_the_spot_keeps_its_heading_once_deskewed() {
    // Two turns: each scan is bent by 11° over its sweep. Taken as measured, each match comes
    // out short (0.39 rad after the two turns when this was written; deskewed 0.031).
    let raw = turning_heading_error(false, 12.6);
    let mended = turning_heading_error(true, 12.6);
    assert!(mended < 0.05, "deskewed: {mended} rad off after two turns");
    assert!(
        mended < 0.25 * raw,
        "deskewed {mended} rad against {raw} rad"
    );
}
