//! A real laser's whole path, with the emulator as the laser: a UTM-30LX carried along the
//! arena's route, its counter 0.3 s ahead and 50 ppm fast, served over SCIP 2.0 on TCP; the
//! robot loop on it with no base (`agent serve --laser`), a station over loopback QUIC. The
//! cable is pulled for 3 s on the way. Then the laser on a robot the loop drives
//! (`agent serve --scip-laser`): the simulator's base, the laser through the driver. Figures
//! are printed (`-- --nocapture`).

use agent::control::Hold;
use agent::link::{Link, LinkConfig};
use agent::platform::devices::DevicePlatform;
use agent::platform::{Platform, PlatformEvent};
use agent::robot_loop::stations::NoStations;
use agent::robot_loop::{self, LoopSettings, RunOptions};
use agent::sense::SensorEvent;
use agent::sense::hokuyo::driver::LaserAddress;
use agent::sense::hokuyo::emulator::{self, EmulatorConfig, TakenScan};
use agent::sense::hokuyo::model::Model;
use agent::sense::sim::world::load_world;
use agent::sense::sim::{SimConfig, Simulator};
use glam::DVec2;
use proto::identity::Identity;
use proto::messages::{AckResult, CommandBody, Mode, Strategy};
use station::link::{ConnectConfig, StationLink};
use station::state::Mirror;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How long the laser is carried: the stamp error is judged after a minute.
const RUN: Duration = Duration::from_secs(66);
/// When the cable is pulled, and for how long.
const UNPLUG_AT: Duration = Duration::from_secs(20);
const UNPLUGGED: Duration = Duration::from_secs(3);

/// The tests run in real time and judge timing: one at a time, each with both cores.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// What the loop saw at each laser scan.
#[derive(Clone, Debug)]
struct Seen {
    stamp: f64,
    estimate: agent::geom::Pose2,
    /// Every tenth reading (mm): which of the emulator's scans this is, whatever its stamp.
    sample: Vec<u32>,
}

/// Every tenth reading of a scan, in millimetres.
fn sample_mm(ranges: &[f32]) -> Vec<u32> {
    ranges
        .iter()
        .step_by(10)
        .map(|r| (f64::from(*r) * 1e3).round() as u32)
        .collect()
}

#[derive(Default)]
struct Watched {
    scans: Vec<Seen>,
    /// When (wall clock) the control steps held for the quiet laser were made.
    held: Vec<Instant>,
    /// Robot time of every control step.
    step_times: Vec<f64>,
    /// The laser's clock estimate once a minute had passed.
    clock_at_minute: Option<(f64, f64)>,
}

#[test]
fn a_hokuyo_with_no_base_maps_through_a_pulled_cable_and_the_station_holds_the_same_map() {
    let _alone = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    // The sensor, carried along the arena's route.
    let mut config = SimConfig::default();
    emulator::configure_laser(&mut config, Model::Utm30lx);
    let world = load_world("arena", &config.robot).unwrap();
    let start = world.start;
    let truth_config = EmulatorConfig {
        model: Model::Utm30lx,
        clock_offset: 0.3,
        clock_drift: 50e-6,
        ..EmulatorConfig::default()
    };
    let emu = emulator::start(truth_config.clone(), Simulator::new(world, config, 11));
    let taken = every_scan_swept(&emu);
    let address = emulator::serve_in_background(Arc::clone(&emu), "127.0.0.1:0").unwrap();

    // The agent: the robot loop on that laser, served over QUIC.
    let station_id = Identity::generate("station").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let authorized = dir.path().join("authorized");
    std::fs::write(&authorized, format!("{}\n", station_id.fingerprint())).unwrap();
    let link = Arc::new(
        Link::start(LinkConfig {
            listen: "127.0.0.1:0".parse().unwrap(),
            identity: Identity::generate("agent").unwrap(),
            authorized,
            robot_name: "hand-held laser".into(),
            idle_timeout: 2.0,
        })
        .unwrap(),
    );
    let mut platform =
        DevicePlatform::laser_only(&LaserAddress::Tcp(address.to_string()), None).unwrap();
    let origin = platform.origin();
    let stop = Arc::new(AtomicBool::new(false));
    let watched: Arc<Mutex<Watched>> = Arc::default();
    let agent = {
        let (link, stop, watched) = (link.clone(), stop.clone(), watched.clone());
        std::thread::spawn(move || {
            let (robot, _) = robot_loop::run_live(
                &mut platform,
                link.as_ref(),
                None,
                &LoopSettings::default(),
                &RunOptions {
                    stop: Some(&*stop),
                    ..RunOptions::default()
                },
                |step, event, _, platform| {
                    let mut w = watched.lock().unwrap();
                    if let PlatformEvent::Sensor(SensorEvent::Laser(scan)) = event {
                        w.scans.push(Seen {
                            stamp: scan.time,
                            estimate: step.estimate,
                            sample: sample_mm(&scan.ranges),
                        });
                    }
                    if step.hold == Some(Hold::Quiet("laser")) {
                        w.held.push(Instant::now());
                    }
                    w.step_times.push(step.time);
                    if w.clock_at_minute.is_none() && step.time >= 60.0 {
                        w.clock_at_minute = platform.laser_status().clock;
                    }
                    std::ops::ControlFlow::Continue(())
                },
            );
            (
                robot.report().scans,
                robot.path_at_end().to_vec(),
                platform.laser_status(),
                platform.late_readings(),
                platform.dropped_scans(),
            )
        })
    };

    // The operator's station.
    let mut station = StationLink::connect(ConnectConfig {
        agent: link.local_addr(),
        identity: station_id.clone(),
        name: "operator".into(),
        agent_pin: None,
        idle_timeout: 2.0,
        connect_timeout: 5.0,
        holdings: Default::default(),
        protocol_version: proto::PROTOCOL_VERSION,
    })
    .unwrap();
    let mut mirror = Mirror::default();
    station.send(CommandBody::TakeControl);
    let refused = station.send(CommandBody::SetMode(Mode::Teleop));
    let began = Instant::now();
    let mut unplugged_at = None;
    while began.elapsed() < RUN {
        if unplugged_at.is_none() && began.elapsed() >= UNPLUG_AT {
            emu.faults.unplug(UNPLUGGED);
            unplugged_at = Some(Instant::now());
        }
        if let Some(m) = station.receive_timeout(Duration::from_millis(5)) {
            mirror.apply(m.message, m.bytes, m.wall_time);
        }
    }
    // The last round of tiles and its map info.
    let settle = Instant::now();
    while settle.elapsed() < Duration::from_secs(2) {
        if let Some(m) = station.receive_timeout(Duration::from_millis(5)) {
            mirror.apply(m.message, m.bytes, m.wall_time);
        }
    }
    stop.store(true, Ordering::Relaxed);
    let (scans, path, status, late, dropped) = agent.join().unwrap();
    let watched = watched.lock().unwrap();

    // No base: the station is told so, and driving is refused in words.
    let control = mirror
        .control
        .as_ref()
        .expect("the station got the control state");
    assert!(!control.has_base, "{control:?}");
    let answer = mirror.acks.iter().find(|a| a.seq == refused);
    assert!(
        matches!(answer.map(|a| &a.result), Some(AckResult::Refused(why)) if why.contains("no base")),
        "{answer:?}"
    );

    // Every scan in time order, none stamped twice.
    let stamps: Vec<f64> = watched.scans.iter().map(|s| s.stamp).collect();
    assert!(
        stamps.windows(2).all(|w| w[0] < w[1]),
        "a scan out of order"
    );
    assert_eq!(late, 0, "readings handed on late");
    // And the loop's clock never went back, through quiet, idle and notice steps alike.
    assert!(
        watched.step_times.windows(2).all(|w| w[0] <= w[1]),
        "the loop's clock went back"
    );

    // The pulled cable: noticed (the robot held for the quiet laser) within half a second, the
    // driver back by itself, and scans tracked again after it.
    // By the wall clock: the step's robot time is said a little in the past (the merger's
    // bounded wait), which would flatter the figure.
    let pulled = unplugged_at.unwrap();
    let unplugged = pulled.duration_since(origin).as_secs_f64();
    let first_hold = watched
        .held
        .iter()
        .copied()
        .find(|&t| t >= pulled)
        .expect("the quiet laser never held the robot");
    let noticed = first_hold.duration_since(pulled).as_secs_f64();
    let first_hold = first_hold.duration_since(origin).as_secs_f64();
    let back = stamps
        .iter()
        .copied()
        .find(|&t| t > unplugged + UNPLUGGED.as_secs_f64())
        .expect("no scan after the cable came back");
    println!(
        "cable pulled at {unplugged:.2} s: held at {first_hold:.2} s ({:.0} ms later); the first scan after, {back:.2} s; {} connections, {} losses; {scans} scans tracked, {dropped} dropped (the loop behind)",
        noticed * 1e3,
        status.connections,
        status.losses
    );
    assert!(noticed <= 0.5, "noticed {noticed:.3} s after");
    assert_eq!(status.connections, 2, "{status:?}");
    assert_eq!(status.losses, 1, "{status:?}");
    assert!(
        back - unplugged < UNPLUGGED.as_secs_f64() + 1.5,
        "back at {back}"
    );
    assert!(
        scans as f64 > 0.9 * 40.0 * (RUN - UNPLUGGED).as_secs_f64() - 80.0,
        "{scans} scans"
    );

    // Stamps against the sensor's truth: each scan's true host time, from the emulator.
    let taken = taken.lock().unwrap();
    let truth_at = |stamp: f64| -> Option<(f64, &TakenScan)> {
        taken
            .iter()
            .map(|t| {
                let time = t.taken.duration_since(origin).as_secs_f64();
                (time, t.as_ref())
            })
            .min_by(|a, b| (a.0 - stamp).abs().total_cmp(&(b.0 - stamp).abs()))
    };
    // The nearest scan in time must be the very scan: its readings are the same.
    let mismatched = watched
        .scans
        .iter()
        .filter(|s| {
            let Some((_, t)) = truth_at(s.stamp) else {
                return true;
            };
            let max = Model::Utm30lx.parameters().max_range_mm;
            s.sample
                .iter()
                .zip(t.ranges_mm.iter().step_by(10))
                .any(|(got, mm)| (20..=max).contains(mm) && got != mm)
        })
        .count();
    assert_eq!(
        mismatched, 0,
        "scans matched to a neighbour by their stamps"
    );
    let errors_after_minute: Vec<f64> = watched
        .scans
        .iter()
        .filter(|s| s.stamp >= 60.0)
        .filter_map(|s| truth_at(s.stamp).map(|(t, _)| (s.stamp - t).abs()))
        .collect();
    assert!(
        errors_after_minute.len() > 100,
        "{} scans after a minute",
        errors_after_minute.len()
    );
    let worst = errors_after_minute.iter().copied().fold(0.0, f64::max);
    let mean = errors_after_minute.iter().sum::<f64>() / errors_after_minute.len() as f64;
    // The true clock in the platform's terms: host time (since origin) at counter zero, and
    // host seconds per counter second less one.
    let since_start = origin.duration_since(emu.started()).as_secs_f64();
    let true_offset = -(truth_config.clock_offset + since_start);
    let true_drift = 1.0 / (1.0 + truth_config.clock_drift) - 1.0;
    let (offset, drift) = watched.clock_at_minute.expect("a minute of scans");
    println!(
        "stamps after 60 s: mean error {:.3} ms, worst {:.3} ms over {} scans; counter zero at {offset:.5} s (true {true_offset:.5} s), drift {:.1} ppm (true {:.1} ppm)",
        mean * 1e3,
        worst * 1e3,
        errors_after_minute.len(),
        drift * 1e6,
        true_drift * 1e6
    );
    assert!(worst <= 1e-3, "worst stamp error {worst}");
    assert!((drift - true_drift).abs() < 10e-6, "drift {drift}");

    // The trajectory against the truth: ATE as Sturm et al. define it, the RMS of position
    // errors once the estimate is put on the truth by the rigid motion that fits best. Scored
    // on SLAM's path as it stood at the end (as a SLAM benchmark scores it), and on the pose
    // the robot knew at each scan (what the operator saw, before later corrections).
    let (first_time, first) = truth_at(stamps[0]).unwrap();
    assert!((first_time - stamps[0]).abs() < 0.005);
    let true_position = |stamp: f64| truth_at(stamp).map(|(_, t)| DVec2::new(t.truth.0, t.truth.1));
    let worst = |e: &[(f64, f64)]| {
        e.iter()
            .copied()
            .fold((0.0, 0.0), |a, b| if b.1 > a.1 { b } else { a })
    };
    let live = position_errors(
        watched.scans.iter().map(|s| (s.stamp, s.estimate)),
        true_position,
    );
    let slam = position_errors(path.iter().copied(), true_position);
    for (name, errors) in [("SLAM's path at the end", &slam), ("live pose", &live)] {
        let (worst_at, worst) = worst(errors);
        let before = errors.iter().take_while(|e| e.0 < unplugged).count();
        println!(
            "{name}: ATE {:.3} m RMS over {} scans (before the cable was pulled {:.3} m, after {:.3} m), worst {worst:.3} m at {worst_at:.1} s; every 5 s: {:?}",
            rms(errors),
            errors.len(),
            rms(&errors[..before]),
            rms(&errors[before..]),
            errors
                .iter()
                .step_by(200)
                .map(|e| (e.1 * 1000.0).round() / 1000.0)
                .collect::<Vec<_>>()
        );
    }
    let (last_time, last) = truth_at(*stamps.last().unwrap()).unwrap();
    let travelled: f64 = taken
        .windows(2)
        .filter(|w| w[0].taken >= first.taken && w[1].taken <= last.taken)
        .map(|w| DVec2::new(w[1].truth.0 - w[0].truth.0, w[1].truth.1 - w[0].truth.1).length())
        .sum();
    println!(
        "route: {travelled:.1} m in {:.0} s from ({:.1}, {:.1})",
        last_time - first_time,
        start.x,
        start.y
    );
    assert!(travelled > 10.0, "the laser moved {travelled} m");
    // Most scans are on the path (the filter's thread may pass over some while it is behind),
    // whatever the pulled cable did.
    assert!(
        slam.len() as f64 > 0.5 * live.len() as f64,
        "{} of {} scans on the path",
        slam.len(),
        live.len()
    );
    // The 5 cm is for SLAM's path. The live pose (the debug build on two cores that
    // also run the station, before later corrections) is allowed twice that. Without the
    // search after the gap it was 0.68 m.
    assert!(rms(&slam) <= 0.05, "SLAM's path: ATE {} m", rms(&slam));
    assert!(rms(&live) <= 0.1, "live pose: ATE {} m", rms(&live));

    // The station holds the agent's map.
    println!(
        "station: {} tiles, map hash equal: {:?}",
        mirror.tiles.len(),
        mirror.map_equal()
    );
    assert!(mirror.tiles.len() >= 10, "{} tiles", mirror.tiles.len());
    assert_eq!(mirror.map_equal(), Some(true));
    assert_eq!(mirror.bad_tiles, 0);
    let events: Vec<&str> = mirror.events.iter().map(|e| e.text.as_str()).collect();
    assert!(
        events.iter().any(|e| e.starts_with("laser: lost")),
        "{events:?}"
    );
    assert!(
        events.iter().any(|e| e.starts_with("laser: back")),
        "{events:?}"
    );
}

#[test]
fn a_robot_driven_by_the_loop_explores_on_its_laser_read_through_the_driver() {
    let _alone = ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner());
    // The simulated robot, its laser a UTM-30LX where the robot carries it.
    let mut config = SimConfig::default();
    emulator::configure_mounted_laser(&mut config, Model::Utm30lx);
    let world = load_world("arena", &config.robot).unwrap();
    let (mut platform, emu) = DevicePlatform::on_simulated_robot(
        Simulator::new(world, config, 3),
        EmulatorConfig::default(),
    )
    .unwrap();
    assert!(platform.description().has_base);
    let origin = platform.origin();
    let taken = every_scan_swept(&emu);
    // Let loose along the left wall for 40 s.
    let mut seen: Vec<(f64, agent::geom::Pose2)> = Vec::new();
    let mut fastest = 0.0_f64;
    let mut held_for_laser = 0;
    let (robot, _) = robot_loop::run_live(
        &mut platform,
        &NoStations,
        None,
        &LoopSettings::default(),
        &RunOptions {
            duration: Some(40.0),
            mode: Some(Mode::Autonomy(Strategy::WallFollowLeft)),
            ..RunOptions::default()
        },
        |step, event, _, _| {
            if let PlatformEvent::Sensor(SensorEvent::Laser(scan)) = event {
                seen.push((scan.time, step.estimate));
            }
            if step.hold == Some(Hold::Quiet("laser")) {
                held_for_laser += 1;
            }
            fastest = fastest.max(step.commanded.linear.abs());
            std::ops::ControlFlow::Continue(())
        },
    );
    let status = platform.laser_status();
    let late = platform.late_readings();
    drop(platform);
    let report = robot.report();
    println!(
        "driven on the SCIP laser: {:.1} m in {:.0} s, fastest command {fastest:.2} m/s, {} scans tracked, {} on SLAM's path, {held_for_laser} steps held for the laser, {late} readings late, {status:?}",
        report.distance,
        report.seconds,
        report.scans,
        robot.path_at_end().len()
    );
    assert!(report.distance > 4.0, "drove {} m", report.distance);
    assert_eq!(status.connections, 1, "{status:?}");
    assert_eq!(status.damaged, 0, "{status:?}");
    assert_eq!(
        held_for_laser, 0,
        "the laser went quiet on a robot that drives"
    );
    assert!(
        report.scans as f64 > 0.9 * 40.0 * 40.0,
        "{} scans in 40 s at 40 Hz",
        report.scans
    );

    // Its trajectory against the simulator's truth, each scan matched by its stamp.
    let taken = taken.lock().unwrap();
    let truth_at = |stamp: f64| -> Option<DVec2> {
        let at = |t: &TakenScan| t.taken.duration_since(origin).as_secs_f64() - stamp;
        let t = taken
            .iter()
            .min_by(|a, b| at(a).abs().total_cmp(&at(b).abs()))?;
        // The very scan, not a neighbour 25 ms away.
        assert!(at(t).abs() < 0.005, "no scan swept near stamp {stamp}");
        Some(DVec2::new(t.truth.0, t.truth.1))
    };
    for (name, path) in [
        ("SLAM's path at the end", robot.path_at_end()),
        ("live pose", &seen[..]),
    ] {
        let errors = position_errors(path.iter().copied(), truth_at);
        let ate = rms(&errors);
        println!("{name}: ATE {ate:.3} m RMS over {} scans", errors.len());
        assert!(errors.len() > 800, "{name}: {} scans", errors.len());
        // The live pose before later corrections, as in the test above, is allowed twice.
        let allowed = if name == "live pose" { 0.1 } else { 0.05 };
        assert!(ate <= allowed, "{name}: ATE {ate} m");
    }
}

/// Every scan the emulator sweeps from now on, with its truth, kept by a thread of its own.
fn every_scan_swept(emu: &emulator::Emulator) -> Arc<Mutex<Vec<Arc<TakenScan>>>> {
    let taken: Arc<Mutex<Vec<Arc<TakenScan>>>> = Arc::default();
    let mut scans = emu.subscribe();
    let kept = Arc::clone(&taken);
    std::thread::spawn(move || {
        use tokio::sync::broadcast::error::RecvError;
        loop {
            match scans.blocking_recv() {
                Ok(s) => kept.lock().unwrap().push(s),
                // Scans missed show as a stamp with no truth near it.
                Err(RecvError::Lagged(_)) => continue,
                Err(RecvError::Closed) => return,
            }
        }
    });
    taken
}

/// Each estimate's position error (stamp, m) against the truth at its stamp, once the
/// estimates are put on the truth by the rigid motion that fits best (ATE as Sturm et al.
/// define it); estimates with no truth are left out.
fn position_errors(
    estimates: impl Iterator<Item = (f64, agent::geom::Pose2)>,
    truth_at: impl Fn(f64) -> Option<DVec2>,
) -> Vec<(f64, f64)> {
    let pairs: Vec<(f64, DVec2, DVec2)> = estimates
        .filter_map(|(stamp, pose)| Some((stamp, pose.position(), truth_at(stamp)?)))
        .collect();
    let fit = best_rigid_fit(&pairs.iter().map(|p| (p.1, p.2)).collect::<Vec<_>>());
    pairs
        .iter()
        .map(|(stamp, estimate, truth)| {
            (*stamp, (fit.transform_point(*estimate) - *truth).length())
        })
        .collect()
}

/// The root mean square of the errors (m).
fn rms(errors: &[(f64, f64)]) -> f64 {
    (errors.iter().map(|e| e.1 * e.1).sum::<f64>() / errors.len().max(1) as f64).sqrt()
}

/// The rigid motion `m` that minimises the sum of |m(a) − b|² over the pairs (Umeyama, in the
/// plane, without scale).
fn best_rigid_fit(pairs: &[(DVec2, DVec2)]) -> agent::geom::Pose2 {
    let n = pairs.len() as f64;
    let ca = pairs.iter().map(|p| p.0).sum::<DVec2>() / n;
    let cb = pairs.iter().map(|p| p.1).sum::<DVec2>() / n;
    let (mut dot, mut cross) = (0.0, 0.0);
    for (a, b) in pairs {
        let (a, b) = (*a - ca, *b - cb);
        dot += a.dot(b);
        cross += a.perp_dot(b);
    }
    let theta = cross.atan2(dot);
    let rotated = DVec2::from_angle(theta).rotate(ca);
    agent::geom::Pose2::new(cb.x - rotated.x, cb.y - rotated.y, theta)
}
