//! Sensor geometry against analytic cases, and noise statistics.

mod common;

use agent::sense::sim::Simulator;
use agent::sense::sim::laser::LaserMount;
use agent::sense::{LaserScan, SensorEvent};
use common::{next_of, noiseless, room, run_until};

fn is_laser(e: &SensorEvent) -> bool {
    matches!(e, SensorEvent::Laser(_))
}

fn laser_of(e: agent::sense::sim::SimEvent) -> LaserScan {
    match e.sensor {
        SensorEvent::Laser(s) => s,
        _ => unreachable!(),
    }
}

/// Range from (ox, 0) along bearing `a` to the inside of a square of half-size `half`.
fn square_range(ox: f64, half: f64, a: f64) -> f64 {
    let (s, c) = a.sin_cos();
    let mut t = f64::INFINITY;
    if c > 1e-12 {
        t = t.min((half - ox) / c);
    }
    if c < -1e-12 {
        t = t.min((-half - ox) / c);
    }
    if s.abs() > 1e-12 {
        t = t.min(half / s.abs());
    }
    t
}

#[test]
fn laser_in_a_square_room_measures_the_analytic_ranges() {
    let config = noiseless();
    let mount_x = config.laser.position[0];
    let mut sim = Simulator::new(room(2.0, ""), config, 1);
    let scan = laser_of(next_of(&mut sim, is_laser));
    assert_eq!(scan.ranges.len(), 1081);
    assert!((scan.angle_min + 135f64.to_radians()).abs() < 1e-12);
    assert!((scan.angle_increment - 0.25f64.to_radians()).abs() < 1e-12);
    for (i, &r) in scan.ranges.iter().enumerate() {
        let expected = square_range(mount_x, 2.0, scan.bearing(i));
        assert!(
            (f64::from(r) - expected).abs() < 1e-4,
            "beam {i} at {:.2}°: {r} m, expected {expected} m",
            scan.bearing(i).to_degrees()
        );
    }
}

#[test]
fn a_box_below_the_scan_plane_is_unseen_and_a_taller_one_is_seen() {
    let config = noiseless();
    let laser_height = config.laser.position[2];
    let mount_x = config.laser.position[0];
    let box_toml =
        |h: f64| format!("[[boxes]]\ncenter = [1.2, 0.0]\nsize = [0.4, 0.4]\nheight = {h}\n");
    let forward = |h: f64| {
        let mut sim = Simulator::new(room(2.0, &box_toml(h)), config.clone(), 1);
        let scan = laser_of(next_of(&mut sim, is_laser));
        f64::from(scan.ranges[540])
    };
    let low = forward(laser_height - 0.1);
    let tall = forward(laser_height + 0.1);
    assert!((low - (2.0 - mount_x)).abs() < 1e-4, "low box seen: {low}");
    assert!(
        (tall - (1.0 - mount_x)).abs() < 1e-4,
        "tall box missed: {tall}"
    );
}

#[test]
fn laser_noise_matches_its_model() {
    let config = agent::sense::sim::SimConfig::default();
    let spec = config.laser.spec();
    let mount_x = config.laser.position[0];
    let mut sim = Simulator::new(room(2.0, ""), config, 3);
    let (mut sum, mut sum_sq, mut n, mut dropped) = (0.0, 0.0, 0usize, 0usize);
    for _ in 0..40 {
        let scan = laser_of(next_of(&mut sim, is_laser));
        for (i, &r) in scan.ranges.iter().enumerate() {
            if !scan.is_valid(i) {
                dropped += 1;
                continue;
            }
            let expected = square_range(mount_x, 2.0, scan.bearing(i));
            let sigma = spec.noise + spec.noise_per_metre * expected;
            let z = (f64::from(r) - expected) / sigma;
            sum += z;
            sum_sq += z * z;
            n += 1;
        }
    }
    let mean = sum / n as f64;
    let std = (sum_sq / n as f64 - mean * mean).sqrt();
    assert!(mean.abs() < 0.03, "range bias {mean} σ");
    assert!((std - 1.0).abs() < 0.05, "normalised range spread {std}");
    let rate = dropped as f64 / (40.0 * 1081.0);
    assert!(rate < 0.005, "dropout rate {rate}");
}

fn camera_facing_wall(config: &mut agent::sense::sim::SimConfig) {
    let half_pi = std::f64::consts::FRAC_PI_2;
    config.arm.pose = [0.0, half_pi, -half_pi, 0.0];
    config.rgbd.period = 1.0;
    config.thermal.period = 1.0;
}

fn is_rgbd(e: &SensorEvent) -> bool {
    matches!(e, SensorEvent::Rgbd(_))
}

#[test]
fn camera_facing_a_wall_sees_its_distance_in_every_pixel_of_the_middle_row() {
    let mut config = noiseless();
    camera_facing_wall(&mut config);
    let mut sim = Simulator::new(room(2.0, ""), config, 1);
    let camera = sim.camera_pose();
    let expected = 2.0 - camera.translation.x;
    let event = next_of(&mut sim, is_rgbd);
    let SensorEvent::Rgbd(frame) = &event.sensor else {
        unreachable!()
    };
    let (w, h) = (
        frame.intrinsics.width as usize,
        frame.intrinsics.height as usize,
    );
    assert_eq!((w, h), (640, 480));
    let row = h / 2;
    for u in 0..w {
        let d = f64::from(frame.depth[row * w + u]);
        assert!(
            (d - expected).abs() < 1e-3,
            "pixel {u}: {d} m, expected {expected} m"
        );
    }
    // The middle pixel's surface is a face of the east wall, facing the camera.
    let ids = event.truth.surface_ids.as_ref().expect("surface ids");
    let id = ids[row * w + w / 2] as usize;
    let face = &sim.faces()[id - 1];
    assert!(
        (face.normal.x + 1.0).abs() < 1e-9,
        "normal {:?}",
        face.normal
    );
    // Top rows look over the 1.2 m wall: no depth there.
    assert_eq!(frame.depth[w / 2], 0.0);
}

#[test]
fn depth_noise_grows_with_the_square_of_depth() {
    let mut spreads = Vec::new();
    for half in [1.5, 3.0] {
        let mut config = noiseless();
        camera_facing_wall(&mut config);
        config.rgbd.noise_coefficient = 1.6e-3;
        let k = config.rgbd.noise_coefficient;
        let mut sim = Simulator::new(room(half, ""), config, 5);
        let expected = half - sim.camera_pose().translation.x;
        let event = next_of(&mut sim, is_rgbd);
        let SensorEvent::Rgbd(frame) = &event.sensor else {
            unreachable!()
        };
        let w = frame.intrinsics.width as usize;
        let row = &frame.depth[240 * w..241 * w];
        let n = row.len() as f64;
        let mean = row.iter().map(|&d| f64::from(d)).sum::<f64>() / n;
        let std = (row
            .iter()
            .map(|&d| (f64::from(d) - mean).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        let sigma = k * expected * expected;
        assert!(
            (mean - expected).abs() < 3.0 * sigma / n.sqrt() + 1e-4,
            "bias at {expected} m"
        );
        assert!(
            (std / sigma - 1.0).abs() < 0.15,
            "spread {std} vs {sigma} at {expected} m"
        );
        spreads.push(std);
    }
    assert!(
        spreads[1] > 3.0 * spreads[0],
        "noise did not grow with range: {spreads:?}"
    );
}

#[test]
fn disparity_quantisation_makes_far_depth_coarser() {
    let mut config = noiseless();
    camera_facing_wall(&mut config);
    config.rgbd.disparity_step = 0.125;
    let mut sim = Simulator::new(room(4.0, ""), config.clone(), 1);
    let event = next_of(&mut sim, is_rgbd);
    let SensorEvent::Rgbd(frame) = &event.sensor else {
        unreachable!()
    };
    let focal_baseline = frame.intrinsics.fx * config.rgbd.baseline;
    let d = f64::from(frame.depth[240 * 640 + 320]);
    let disparity = focal_baseline / d;
    // The reported depth sits exactly on a disparity step.
    assert!(((disparity / 0.125) - (disparity / 0.125).round()).abs() < 1e-3);
    assert!(d > 3.0 && d < 4.0);
}

#[test]
fn thermal_camera_sees_a_victim_warm_against_ambient() {
    let mut config = noiseless();
    camera_facing_wall(&mut config);
    let victim = "[[victims]]\nposition = [1.6, 0.0]\nheight = 1.0\ntemperature = 310.0\n";
    let mut sim = Simulator::new(room(2.0, victim), config, 1);
    let event = next_of(&mut sim, |e| matches!(e, SensorEvent::Thermal(_)));
    let SensorEvent::Thermal(frame) = &event.sensor else {
        unreachable!()
    };
    let hottest = frame.kelvin.iter().cloned().fold(f32::MIN, f32::max);
    let w = frame.intrinsics.width as usize;
    let corner = frame.kelvin[(frame.intrinsics.height as usize - 1) * w];
    assert!((hottest - 310.0).abs() < 1e-3, "hottest {hottest}");
    assert!((corner - 293.15).abs() < 1e-3, "floor {corner}");
    let warm = frame.kelvin.iter().filter(|&&k| k > 300.0).count();
    assert!(warm > 20, "victim covers only {warm} pixels");
}

#[test]
fn imu_noise_is_within_its_model() {
    let config = agent::sense::sim::SimConfig::default();
    let sigma = config.imu.attitude_noise;
    let mut sim = Simulator::new(room(2.0, ""), config, 9);
    let mut rolls = Vec::new();
    while rolls.len() < 2000 {
        if let SensorEvent::Imu(imu) = sim.next_event().sensor {
            rolls.push(imu.roll);
        }
    }
    let n = rolls.len() as f64;
    let mean = rolls.iter().sum::<f64>() / n;
    let std = (rolls.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
    assert!(
        (std / sigma - 1.0).abs() < 0.1,
        "roll noise {std} vs {sigma}"
    );
    assert!(mean.abs() < 1e-2, "roll bias {mean}");
}

#[test]
fn on_a_ramp_the_pose_tilts_and_a_fixed_laser_hits_the_floor() {
    // Reverse up a 15° ramp: the nose points downhill, so a fixed scanner looks into the floor.
    let ramp = "[[ramps]]\ncenter = [2.0, 0.0]\nsize = [2.4, 1.6]\nslope = 0.2618\nascent = \"+x\"\n\n[[script]]\nduration = 8.0\nlinear = -0.3\n";
    let source_for = |mount: LaserMount| {
        let mut config = noiseless();
        config.laser.mount = mount;
        let mut world = room(4.0, ramp);
        world.start.theta = std::f64::consts::PI;
        world.start.x = -0.5;
        let mut sim = Simulator::new(world, config, 1);
        run_until(&mut sim, 7.9);
        let event = next_of(&mut sim, is_laser);
        (event.truth.robot, laser_of(event))
    };
    let (pose, levelled) = source_for(LaserMount::Levelled);
    let (roll, pitch, _) = pose.roll_pitch_yaw();
    assert!((pitch - 0.2618).abs() < 1e-3, "pitch {pitch}");
    assert!(roll.abs() < 1e-6);
    assert!(pose.translation.z > 0.2, "z {}", pose.translation.z);
    let (_, fixed) = source_for(LaserMount::Fixed);
    let ahead_levelled = f64::from(levelled.ranges[540]);
    let ahead_fixed = f64::from(fixed.ranges[540]);
    // Levelled: the far west wall. Fixed: the floor, about (height of scanner)/sin(slope) ahead.
    assert!(ahead_levelled > 4.0, "levelled {ahead_levelled}");
    assert!(
        ahead_fixed < 3.0 && ahead_fixed > 1.0,
        "fixed {ahead_fixed}"
    );
}

#[test]
fn a_320_by_240_camera_scales_its_focal_length_and_sees_the_same_wall() {
    let mut config = noiseless();
    camera_facing_wall(&mut config);
    config.rgbd.width = 320;
    config.rgbd.height = 240;
    let mut sim = Simulator::new(room(2.0, ""), config, 1);
    let expected = 2.0 - sim.camera_pose().translation.x;
    let event = next_of(&mut sim, is_rgbd);
    let SensorEvent::Rgbd(frame) = &event.sensor else {
        unreachable!()
    };
    assert_eq!(frame.intrinsics.fx, 262.5);
    assert_eq!(frame.depth.len(), 320 * 240);
    let d = f64::from(frame.depth[120 * 320 + 160]);
    assert!((d - expected).abs() < 1e-3, "{d} vs {expected}");
}

#[test]
fn grazing_surfaces_and_surfaces_out_of_range_give_no_depth() {
    let mut config = noiseless();
    camera_facing_wall(&mut config);
    // Looking along a long corridor: the side walls are seen ever more obliquely, the far wall
    // is beyond 4.5 m.
    let corridor = "[[walls]]\npoints = [[-1.0, 0.5], [9.0, 0.5]]\n[[walls]]\npoints = [[-1.0, -0.5], [9.0, -0.5]]\n";
    let mut world = room(6.0, corridor);
    world.start.x = -0.5;
    let mut sim = Simulator::new(world, config, 1);
    let event = next_of(&mut sim, is_rgbd);
    let SensorEvent::Rgbd(frame) = &event.sensor else {
        unreachable!()
    };
    let w = 640;
    let middle = frame.depth[240 * w + 320];
    assert_eq!(middle, 0.0, "the far wall is out of range");
    // Near the image's side edges the side walls are close and seen at a fair angle: valid.
    let near_side = frame.depth[240 * w + 5];
    assert!(near_side > 0.5 && near_side < 1.5, "{near_side}");
    // Towards the middle the side wall is hit at grazing incidence: invalid before out of range.
    let row = &frame.depth[240 * w..240 * w + 320];
    let first_invalid = row.iter().position(|&d| d == 0.0).unwrap();
    let last_valid = row[first_invalid - 1];
    assert!(
        last_valid < 4.5,
        "validity ended by range, not by angle: {last_valid}"
    );
}

#[test]
fn a_low_cost_lidar_sweeps_a_full_turn_with_its_drivers_figures_and_gaps() {
    use agent::control::Twist;
    use agent::geom::Pose3;
    use agent::rng::Rng;
    use agent::sense::sim::laser::{Laser, LaserConfig, LaserModel};
    use agent::sense::sim::scene::Scene;
    let world = room(2.0, "");
    let scene = Scene::new(&world);
    for (model, rate, beams) in [
        (LaserModel::Lds02, 5.0, 460.0),
        (LaserModel::RplidarA2, 10.0, 800.0),
    ] {
        let laser = Laser::new(LaserConfig {
            model,
            position: [0.0, 0.0, 0.2],
            ..LaserConfig::default()
        });
        let mut rng = Rng::new(4, "lidar");
        let still = Pose3::from_xyz_rpy(0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let scans: Vec<_> = (0..50)
            .map(|i| laser.scan(i as f64 / rate, &still, Twist::default(), &scene, &mut rng))
            .collect();
        let counts: std::collections::BTreeSet<usize> =
            scans.iter().map(|s| s.ranges.len()).collect();
        assert!(
            counts.len() > 5,
            "{model:?}: the beam count follows the motor: {counts:?}"
        );
        let (low, high) = (
            *counts.first().unwrap() as f64,
            *counts.last().unwrap() as f64,
        );
        assert!(
            low > 0.85 * beams && high < 1.15 * beams,
            "{model:?}: {counts:?}"
        );
        let (mut nan, mut total) = (0usize, 0usize);
        for s in &scans {
            // As its driver reports it; a full turn, its last beam not on its first.
            assert_eq!((s.range_min, s.range_max), (0.0, 100.0));
            let n = s.ranges.len() as f64;
            assert!((s.angle_increment * n - std::f64::consts::TAU).abs() < 1e-9);
            assert!((s.sweep_duration() - (n - 1.0) / n / rate).abs() < 0.15 / rate);
            nan += s.ranges.iter().filter(|r| r.is_nan()).count();
            total += s.ranges.len();
            for (i, &r) in s.ranges.iter().enumerate().filter(|(_, r)| !r.is_nan()) {
                let expected = square_range(0.0, 2.0, s.bearing(i));
                assert!(
                    (f64::from(r) - expected).abs() < 0.1,
                    "{model:?} beam {i}: {r} for {expected}"
                );
            }
        }
        let share = nan as f64 / total as f64;
        assert!(
            (0.12..0.22).contains(&share),
            "{model:?}: {share} of beams NaN"
        );
        // Turning at 1 rad/s, the last beams are cast a fifth (a tenth) of a turn later.
        let quiet = Laser::new(LaserConfig {
            model,
            position: [0.0, 0.0, 0.2],
            noise: Some(0.0),
            noise_per_metre: Some(0.0),
            dropout: Some(0.0),
            ..LaserConfig::default()
        });
        let mut rng = Rng::new(5, "lidar");
        let turning = Twist {
            linear: 0.0,
            angular: 1.0,
        };
        let off_square = Pose3::from_xyz_rpy(0.5, 0.3, 0.0, 0.0, 0.0, 0.0);
        let s = quiet.scan(0.0, &off_square, turning, &scene, &mut rng);
        let first = f64::from(s.ranges[0]);
        let last = s.ranges.len() - 1;
        let at = |i: usize, turned: f64| square_range_from(0.5, 0.3, 2.0, s.bearing(i) + turned);
        assert!(
            (first - at(0, 0.0)).abs() < 1e-3,
            "the first beam is cast at the scan's time"
        );
        let late = s.sweep_duration();
        assert!(
            (f64::from(s.ranges[last]) - at(last, late)).abs() < 1e-3,
            "the last beam is cast {late} s later, the robot turned {late} rad"
        );
    }
}

/// Range from (ox, oy) along bearing `a` to the inside of a square of half-size `half`.
fn square_range_from(ox: f64, oy: f64, half: f64, a: f64) -> f64 {
    let (s, c) = a.sin_cos();
    let mut t = f64::INFINITY;
    for (d, o) in [(c, ox), (s, oy)] {
        if d > 1e-12 {
            t = t.min((half - o) / d);
        }
        if d < -1e-12 {
            t = t.min((-half - o) / d);
        }
    }
    t
}
