//! The agent and stations over loopback QUIC: real endpoints in this process, the simulated
//! robot running in real time. Timing figures are read off the simulated clock.

use agent::control::Hold;
use agent::link::{Link, LinkConfig};
use agent::platform::sim::{Pacing, SimPlatform};
use agent::record::Recorder;
use agent::robot_loop::{self, ControlStep, LoopSettings, RunOptions};
use agent::sense::sim::world::load_world_from_str;
use agent::sense::sim::{SimConfig, Simulator};
use proto::geometry::Point3;
use proto::identity::Identity;
use proto::messages::{
    AckResult, CommandBody, Holdings, LandmarkChange, LandmarkEdit, LandmarkKind, LandmarkMark,
    Mode, PlaneLabel, Teleop, VictimState,
};
use station::link::{ConnectConfig, ConnectError, StationLink};
use station::state::Mirror;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// A live agent in a closed 10 m room, robot at the centre facing +x.
struct Agent {
    link: Arc<Link>,
    recording: std::path::PathBuf,
    stop: Arc<AtomicBool>,
    steps: Arc<Mutex<Vec<ControlStep>>>,
    thread: Option<JoinHandle<()>>,
    _dir: tempfile::TempDir,
}

/// A 10 m square room, the robot in its middle facing +x.
const ROOM: &str = "[start]\nx = 0.0\ny = 0.0\ntheta = 0.0\n\n[[walls]]\npoints = [[-5, -5], [5, -5], [5, 5], [-5, 5], [-5, -5]]\nthickness = 0.1\nheight = 1.2\n";

impl Agent {
    fn start(authorized: &[&Identity]) -> Agent {
        Self::start_in(authorized, ROOM, false)
    }

    /// An agent in the world `world` (TOML), its cameras on or off (off: faster).
    fn start_in(authorized: &[&Identity], world: &str, cameras: bool) -> Agent {
        let dir = tempfile::tempdir().unwrap();
        let list: String = authorized
            .iter()
            .map(|id| format!("{}\n", id.fingerprint()))
            .collect();
        let file = dir.path().join("authorized");
        std::fs::write(&file, list).unwrap();
        let link = Arc::new(
            Link::start(LinkConfig {
                listen: "127.0.0.1:0".parse().unwrap(),
                identity: Identity::generate("agent").unwrap(),
                authorized: file,
                robot_name: "test robot".into(),
                idle_timeout: agent::link::IDLE_TIMEOUT,
            })
            .unwrap(),
        );
        let mut config = SimConfig::default();
        // As `agent serve` has them.
        config.rgbd.enabled = cameras;
        config.rgbd.period = 0.5;
        config.thermal.enabled = cameras;
        config.thermal.period = 0.5;
        let world = load_world_from_str(world, "room.toml", None, &config.robot).unwrap();
        let sim = Simulator::new(world, config, 3);
        let stop = Arc::new(AtomicBool::new(false));
        let steps = Arc::new(Mutex::new(Vec::new()));
        let recording = dir.path().join("run.mcap");
        let thread = {
            let (link, stop, steps) = (link.clone(), stop.clone(), steps.clone());
            let recording = recording.clone();
            std::thread::spawn(move || {
                let recorder = Recorder::create(&recording).unwrap();
                let mut platform = SimPlatform::new(sim, Pacing::WallClock);
                robot_loop::run_live(
                    &mut platform,
                    link.as_ref(),
                    Some(&recorder),
                    &LoopSettings::default(),
                    &RunOptions {
                        stop: Some(&*stop),
                        ..RunOptions::default()
                    },
                    |s, _, _, _| {
                        steps.lock().unwrap().push(*s);
                        std::ops::ControlFlow::Continue(())
                    },
                );
                recorder.finish().unwrap();
            })
        };
        Agent {
            link,
            recording,
            stop,
            steps,
            thread: Some(thread),
            _dir: dir,
        }
    }

    fn connect(&self, identity: &Identity, name: &str) -> Result<StationLink, ConnectError> {
        self.connect_holding(identity, name, Holdings::default())
    }

    /// Connects as a station that already holds `holdings`.
    fn connect_holding(
        &self,
        identity: &Identity,
        name: &str,
        holdings: Holdings,
    ) -> Result<StationLink, ConnectError> {
        StationLink::connect(ConnectConfig {
            agent: self.link.local_addr(),
            identity: identity.clone(),
            name: name.into(),
            agent_pin: None,
            idle_timeout: 2.0,
            connect_timeout: 5.0,
            holdings,
            protocol_version: proto::PROTOCOL_VERSION,
        })
    }

    fn steps(&self) -> Vec<ControlStep> {
        self.steps.lock().unwrap().clone()
    }
}

impl Agent {
    /// Stops the robot, closing its recording.
    fn stop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.join().unwrap();
        }
    }
}

impl Drop for Agent {
    fn drop(&mut self) {
        self.stop();
    }
}

/// Drives `speed` forward for `seconds`, renewing the command every 100 ms, and gathers what
/// arrives.
fn drive(link: &mut StationLink, mirror: &mut Mirror, speed: f64, seconds: f64) {
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds {
        link.send(CommandBody::Teleop(Teleop {
            linear: speed,
            angular: 0.0,
        }));
        gather(link, mirror, Duration::from_millis(100));
    }
}

fn gather(link: &StationLink, mirror: &mut Mirror, time: Duration) {
    let start = Instant::now();
    while start.elapsed() < time {
        if let Some(m) = link.receive_timeout(Duration::from_millis(5)) {
            mirror.apply(m.message, m.bytes, m.wall_time);
        }
    }
}

/// An agent, and one station of its authorised identity connected as "operator" in teleop.
fn agent_with_operator() -> (Identity, Agent, StationLink, Mirror) {
    let station_id = Identity::generate("station").unwrap();
    let agent = Agent::start(&[&station_id]);
    let mut link = agent.connect(&station_id, "operator").unwrap();
    let mut mirror = Mirror::default();
    take_teleop(&mut link, &mut mirror);
    (station_id, agent, link, mirror)
}

fn take_teleop(link: &mut StationLink, mirror: &mut Mirror) {
    link.send(CommandBody::TakeControl);
    link.send(CommandBody::SetMode(Mode::Teleop));
    gather(link, mirror, Duration::from_millis(300));
    assert!(
        mirror
            .control
            .as_ref()
            .is_some_and(|c| c.you_control && c.mode == Mode::Teleop),
        "{:?}",
        mirror.control
    );
}

/// The first step at or after `from` (sim time) where the motors get nothing.
fn stopped_after(steps: &[ControlStep], from: f64) -> Option<&ControlStep> {
    steps
        .iter()
        .find(|s| s.time >= from && s.commanded.linear == 0.0 && s.commanded.angular == 0.0)
}

#[test]
fn teleop_drives_the_robot_and_a_silent_link_stops_it_within_the_deadman() {
    let station_id = Identity::generate("station").unwrap();
    let mut agent = Agent::start(&[&station_id]);
    let mut link = agent.connect(&station_id, "operator").unwrap();
    assert_eq!(link.robot_name, "test robot");
    let mut mirror = Mirror::default();
    take_teleop(&mut link, &mut mirror);
    drive(&mut link, &mut mirror, 0.3, 2.0);
    // The link goes silent mid-teleop (no close: a radio out of range).
    gather(&link, &mut mirror, Duration::from_millis(800));
    let steps = agent.steps();
    if std::env::var("DEBUG_STEPS").is_ok() {
        for s in steps.iter().step_by(20) {
            println!(
                "{:.3} asked {:.2} cmd {:.2} hold {:?} truth {:.2} {:.2} last {:?}",
                s.time,
                s.asked.linear,
                s.commanded.linear,
                s.hold,
                s.truth.unwrap_or_default().x,
                s.truth.unwrap_or_default().y,
                s.last_command
            );
        }
    }
    let moving: Vec<&ControlStep> = steps.iter().filter(|s| s.commanded.linear > 0.0).collect();
    assert!(!moving.is_empty(), "the robot never moved");
    let truth = |s: &ControlStep| s.truth.expect("the simulator knows the truth");
    let first = truth(moving[0]);
    let last = steps.last().unwrap();
    let travelled = truth(last).position().distance(first.position());
    assert!(travelled > 0.3, "travelled only {travelled:.2} m");
    // The last command arrived at `t`; the motors must get nothing 0.3 s later at the latest.
    let t = moving.last().unwrap().last_command.unwrap();
    let stop = stopped_after(&steps, t).expect("the robot never stopped");
    let delay = stop.time - t;
    println!(
        "stopped {:.0} ms after the last teleop command (simulated clock)",
        delay * 1e3
    );
    assert!(
        delay <= 0.3 + 1e-9,
        "stopped {delay:.3} s after the last command"
    );
    assert_eq!(stop.hold, Some(Hold::Deadman));
    // Poses streamed all along.
    assert!(mirror.stats.poses > 20, "{} poses", mirror.stats.poses);
    let report = mirror.report(3.0);
    println!(
        "pose latency p50 {:?} ms, p99 {:?} ms",
        report.pose_latency_p50_ms, report.pose_latency_p99_ms
    );
    // The recording replays to the same poses and motor commands, commands included.
    drop(link);
    agent.stop();
    let replay =
        agent::commands::replay::replay(&agent.recording, &LoopSettings::default()).unwrap();
    println!("{replay:?}");
    assert!(replay.identical(), "{replay:?}");
    assert!(
        replay.of("motor commands").recorded >= 2
            && replay.of("tracker poses").recorded > 50
            && replay.of("SLAM poses").recorded > 2,
        "{replay:?}"
    );
}

#[test]
fn a_closed_link_stops_the_robot_at_once() {
    let (_, agent, mut link, mut mirror) = agent_with_operator();
    drive(&mut link, &mut mirror, 0.3, 1.0);
    drop(link);
    std::thread::sleep(Duration::from_millis(600));
    let steps = agent.steps();
    let t = steps
        .iter()
        .rev()
        .find(|s| s.commanded.linear > 0.0)
        .expect("the robot moved")
        .time;
    let stop = stopped_after(&steps, t).expect("stopped");
    assert!(
        matches!(stop.hold, Some(Hold::Stopped | Hold::LinkLost)),
        "{:?}",
        stop.hold
    );
    assert!(stop.time - t <= 0.3, "{}", stop.time - t);
}

#[test]
fn an_unauthorised_station_is_refused_and_told_so() {
    let known = Identity::generate("station").unwrap();
    let stranger = Identity::generate("stranger").unwrap();
    let agent = Agent::start(&[&known]);
    match agent.connect(&stranger, "stranger") {
        Err(ConnectError::Refused(fingerprint)) => {
            assert_eq!(fingerprint, stranger.fingerprint());
            let text = ConnectError::Refused(fingerprint).to_string();
            assert!(text.contains("refused"), "{text}");
        }
        Err(other) => panic!("refused for the wrong reason: {other}"),
        Ok(_) => panic!("an unauthorised station got in"),
    }
    // The known station still gets in.
    assert!(agent.connect(&known, "known").is_ok());
}

#[test]
fn another_protocol_version_is_refused_with_a_message() {
    let station_id = Identity::generate("station").unwrap();
    let agent = Agent::start(&[&station_id]);
    let result = StationLink::connect(ConnectConfig {
        agent: agent.link.local_addr(),
        identity: station_id,
        name: "old".into(),
        agent_pin: None,
        idle_timeout: 2.0,
        connect_timeout: 5.0,
        holdings: Holdings::default(),
        protocol_version: proto::PROTOCOL_VERSION + 1,
    });
    match result {
        Err(ConnectError::Incompatible(reason)) => {
            assert!(reason.contains("version"), "{reason}");
        }
        Err(other) => panic!("refused for the wrong reason: {other}"),
        Ok(_) => panic!("another version got in"),
    }
}

/// An agent with two stations connected: "operator" and "observer".
struct Stations {
    agent: Agent,
    obs_id: Identity,
    op: StationLink,
    obs: StationLink,
}

fn two_stations() -> Stations {
    let op_id = Identity::generate("a").unwrap();
    let obs_id = Identity::generate("b").unwrap();
    let agent = Agent::start(&[&op_id, &obs_id]);
    let op = agent.connect(&op_id, "operator").unwrap();
    let obs = agent.connect(&obs_id, "observer").unwrap();
    Stations {
        agent,
        obs_id,
        op,
        obs,
    }
}

#[test]
fn two_stations_one_controls_the_other_observes() {
    let Stations {
        // Kept to the end of the test: dropping it stops the robot.
        agent: _agent,
        obs_id: _,
        mut op,
        mut obs,
    } = two_stations();
    let (mut m_op, mut m_obs) = (Mirror::default(), Mirror::default());
    take_teleop(&mut op, &mut m_op);
    let seq = obs.send(CommandBody::Teleop(Teleop {
        linear: 0.3,
        angular: 0.0,
    }));
    gather(&obs, &mut m_obs, Duration::from_millis(400));
    let ack = m_obs.acks.iter().find(|a| a.seq == seq).expect("an answer");
    assert!(
        matches!(&ack.result, AckResult::Refused(why) if why.contains("\"operator\" holds control")),
        "{ack:?}"
    );
    let control = m_obs.control.clone().expect("control state");
    assert!(!control.you_control);
    assert_eq!(control.controller.as_deref(), Some("operator"));
    // Both see the robot.
    gather(&op, &mut m_op, Duration::from_millis(300));
    assert!(m_op.stats.poses > 0 && m_obs.stats.poses > 0);
    // The observer may still stop it: the e-stop is anyone's.
    obs.send(CommandBody::EStop);
    gather(&obs, &mut m_obs, Duration::from_millis(300));
    assert!(m_obs.control.as_ref().unwrap().estop_latched);
}

#[test]
fn a_station_that_reconnects_gets_only_what_changed_and_ends_with_the_agents_map() {
    let (station_id, agent, mut link, mut mirror) = agent_with_operator();
    drive(&mut link, &mut mirror, 0.3, 1.5);
    gather(&link, &mut mirror, Duration::from_millis(1200));
    assert_eq!(
        mirror.map_equal(),
        Some(true),
        "{} tiles",
        mirror.tiles.len()
    );
    assert!(mirror.tiles.len() >= 4, "{} tiles", mirror.tiles.len());
    assert_eq!(mirror.bad_tiles, 0);
    let first_round = mirror.stats.tiles;
    // The link is cut; the robot goes on being driven by nobody, the map may change (the
    // tracker still maps). The station comes back holding what it had.
    drop(link);
    std::thread::sleep(Duration::from_millis(500));
    let again = agent
        .connect_holding(&station_id, "operator", mirror.holdings())
        .unwrap();
    let reconnected = Instant::now();
    mirror.map_info = None;
    let before = mirror.stats.tiles;
    while mirror.map_equal() != Some(true) && reconnected.elapsed() < Duration::from_secs(3) {
        if let Some(m) = again.receive_timeout(Duration::from_millis(5)) {
            mirror.apply(m.message, m.bytes, m.wall_time);
        }
    }
    let took = reconnected.elapsed();
    println!(
        "map equal {:.0} ms after reconnecting; {} tiles resent of {} held (first round {first_round})",
        took.as_secs_f64() * 1e3,
        mirror.stats.tiles - before,
        mirror.tiles.len()
    );
    assert_eq!(mirror.map_equal(), Some(true));
    assert!(took <= Duration::from_secs(1), "{took:?}");
    assert!(mirror.stats.tiles - before < mirror.tiles.len() as u64);
}

#[test]
fn landmarks_reach_every_station_and_an_edit_of_a_stale_revision_is_refused() {
    let Stations {
        agent,
        obs_id: b,
        mut op,
        mut obs,
    } = two_stations();
    let (mut m_op, mut m_obs) = (Mirror::default(), Mirror::default());
    op.send(CommandBody::MarkLandmark(LandmarkMark {
        kind: LandmarkKind::Victim,
        position: Point3 {
            x: 1.5,
            y: 0.5,
            z: 0.2,
        },
        victim_state: VictimState::Unknown,
        note: "behind the door".into(),
    }));
    gather(&op, &mut m_op, Duration::from_millis(300));
    gather(&obs, &mut m_obs, Duration::from_millis(100));
    let seen = m_obs
        .landmarks
        .values()
        .next()
        .expect("the observer sees it")
        .clone();
    assert_eq!(seen.author, "operator");
    assert_eq!(m_op.landmarks.len(), 1);
    let edit = |base, change| {
        CommandBody::EditLandmark(LandmarkEdit {
            id: seen.id,
            base_revision: base,
            change,
        })
    };
    obs.send(edit(
        seen.revision,
        LandmarkChange::VictimState(VictimState::Conscious),
    ));
    gather(&obs, &mut m_obs, Duration::from_millis(300));
    // The operator edits what it saw before the observer's change: refused.
    let seq = op.send(edit(seen.revision, LandmarkChange::Note("moved".into())));
    gather(&op, &mut m_op, Duration::from_millis(300));
    let ack = m_op.acks.iter().find(|x| x.seq == seq).expect("answered");
    assert!(
        matches!(&ack.result, AckResult::Refused(why) if why.contains("changed since")),
        "{ack:?}"
    );
    assert_eq!(
        m_op.landmarks[&seen.id].victim_state,
        VictimState::Conscious
    );
    // The observer leaves, the landmark is deleted, the observer comes back and learns of it.
    let holdings = m_obs.holdings();
    drop(obs);
    let current = m_op.landmarks[&seen.id].revision;
    op.send(edit(current, LandmarkChange::Remove));
    gather(&op, &mut m_op, Duration::from_millis(300));
    assert!(m_op.landmarks.is_empty());
    let back = agent.connect_holding(&b, "observer", holdings).unwrap();
    gather(&back, &mut m_obs, Duration::from_millis(300));
    assert!(m_obs.landmarks.is_empty(), "{:?}", m_obs.landmarks);
}

#[test]
fn scan_here_stops_the_robot_and_sends_a_keyframe_placed_by_its_pose() {
    let (station_id, mut agent, mut link, mut mirror) = agent_with_operator();
    drive(&mut link, &mut mirror, 0.3, 1.0);
    let seq = link.send(CommandBody::ScanHere);
    // Teleop goes on being sent: the scan must hold the robot anyway. Drive on until the keyframe
    // comes and then some more, so the robot travels after it however slow the machine is.
    let asked = Instant::now();
    while mirror.stats.keyframes == 0 && asked.elapsed() < Duration::from_secs(20) {
        drive(&mut link, &mut mirror, 0.3, 0.1);
    }
    drive(&mut link, &mut mirror, 0.3, 2.0);
    gather(&link, &mut mirror, Duration::from_millis(500));
    let ack = mirror.acks.iter().find(|a| a.seq == seq).expect("answered");
    assert_eq!(ack.result, AckResult::Done);
    assert_eq!(mirror.stats.keyframes, 1);
    let steps = agent.steps();
    let held: Vec<&ControlStep> = steps
        .iter()
        .filter(|s| s.hold == Some(Hold::Scanning))
        .collect();
    assert!(!held.is_empty(), "never held for the scan");
    assert!(
        held.iter()
            .all(|s| s.commanded == agent::control::Twist::ZERO)
    );
    // After the keyframe, teleop drives again.
    let end = held.last().unwrap().time;
    assert!(
        steps
            .iter()
            .any(|s| s.time > end && s.commanded.linear > 0.0),
        "the robot did not go on after the scan"
    );
    // The keyframe is held, with its camera where the arm puts it on the robot as it stood.
    let kf = mirror
        .keyframes
        .values()
        .next()
        .expect("the keyframe is kept");
    let scan_step = held[held.len() / 2];
    let arm = SimConfig::default().arm;
    let nominal = arm.camera_in_base(arm.pose).translation;
    let [x, y, z] = kf.header.camera_pose.translation;
    let reach = ((x - scan_step.estimate.x).powi(2) + (y - scan_step.estimate.y).powi(2)).sqrt();
    assert!(
        (reach - nominal.truncate().length()).abs() < 0.15 && (z - nominal.z).abs() < 0.1,
        "camera at {x} {y} {z}, robot at {:?}, arm reach {nominal:?}",
        scan_step.estimate
    );
    // The keyframe is cut into planes named with gravity: the floor it was taken over is one,
    // level at the map's ground.
    let id = kf.header.id;
    let waited = Instant::now();
    while !mirror.planes.contains_key(&id) && waited.elapsed() < Duration::from_secs(30) {
        gather(&link, &mut mirror, Duration::from_millis(200));
    }
    let planes = mirror.planes.get(&id).expect("the keyframe's planes came");
    let floor = planes
        .planes
        .iter()
        .find(|p| p.label == PlaneLabel::Floor)
        .unwrap_or_else(|| panic!("no floor among {:?}", planes.planes));
    assert!(
        floor.normal[2] > 0.99 && floor.offset.abs() < 0.03,
        "{floor:?}"
    );
    // A station that comes back holding it is not sent it again; one holding nothing is.
    let holdings = mirror.holdings();
    assert_eq!(holdings.keyframes, vec![id]);
    drop(link);
    let back = agent
        .connect_holding(&station_id, "operator", holdings)
        .unwrap();
    let mut again = Mirror::default();
    gather(&back, &mut again, Duration::from_millis(500));
    assert_eq!(again.stats.keyframes, 0);
    drop(back);
    let fresh = agent.connect(&station_id, "operator").unwrap();
    let mut anew = Mirror::default();
    gather(&fresh, &mut anew, Duration::from_millis(500));
    assert_eq!(anew.stats.keyframes, 1);
    assert_eq!(anew.keyframes.len(), 1);
    drop(fresh);
    agent.stop();
    let replay =
        agent::commands::replay::replay(&agent.recording, &LoopSettings::default()).unwrap();
    assert!(replay.identical(), "{replay}");
    assert_eq!(replay.of("keyframes placed").recorded, 1, "{replay}");
    assert!(
        replay.of("SLAM poses").recorded > 3 && replay.of("maps sent").recorded > 1,
        "{replay}"
    );
}

#[test]
fn autonomy_explores_on_its_own_is_watched_and_goes_on_out_of_radio_range() {
    let (_, mut agent, mut link, mut mirror) = agent_with_operator();
    let seq = link.send(CommandBody::SetMode(Mode::Autonomy(
        proto::messages::Strategy::WallFollowLeft,
    )));
    gather(&link, &mut mirror, Duration::from_secs(4));
    let ack = mirror.acks.iter().find(|a| a.seq == seq).expect("answered");
    assert_eq!(ack.result, AckResult::Done);
    // The station watches: what autonomy does, its overlay.
    let state = mirror.autonomy.as_ref().expect("autonomy state received");
    assert!(!state.activity.is_empty());
    let overlay = mirror
        .local_grid
        .as_ref()
        .expect("the local Voronoi overlay");
    assert!(!overlay.skeleton.is_empty());
    let moved_by = |steps: &[ControlStep], from: f64| {
        let mut d = 0.0;
        for pair in steps.windows(2).filter(|p| p[0].time >= from) {
            let (a, b) = (pair[0].truth.unwrap(), pair[1].truth.unwrap());
            d += (b.x - a.x).hypot(b.y - a.y);
        }
        d
    };
    let steps = agent.steps();
    assert!(moved_by(&steps, 0.0) > 0.5, "autonomy did not drive");
    // No teleop was sent: once in autonomy, no deadman holds the robot.
    let end = steps.last().unwrap().time;
    assert!(
        steps
            .iter()
            .filter(|s| s.time > end - 2.0)
            .all(|s| s.hold != Some(Hold::Deadman))
    );
    // Out of radio range: autonomy goes on (the default), as the robots of the paper did.
    drop(link);
    let cut = agent.steps().last().unwrap().time;
    std::thread::sleep(Duration::from_secs(3));
    let after = agent.steps();
    assert!(
        moved_by(&after, cut + 0.5) > 0.3,
        "autonomy stopped with the link"
    );
    assert!(after.iter().all(|s| s.hold != Some(Hold::EStop)));
    agent.stop();
    let replay =
        agent::commands::replay::replay(&agent.recording, &LoopSettings::default()).unwrap();
    assert!(replay.identical(), "{replay}");
    assert!(replay.of("motor commands").recorded > 10, "{replay}");
}

#[test]
fn a_victim_the_thermal_camera_sees_becomes_the_agents_landmark_and_replays_alike() {
    let operator = Identity::generate("operator").unwrap();
    let world = format!("{ROOM}\n[[victims]]\nname = \"V\"\nposition = [1.8, 0.3]\n");
    let mut agent = Agent::start_in(&[&operator], &world, true);
    let mut link = agent.connect(&operator, "operator").unwrap();
    let mut mirror = Mirror::default();
    take_teleop(&mut link, &mut mirror);
    // The victim is in view from the start: a scan here takes a keyframe that shows it.
    link.send(CommandBody::ScanHere);
    gather(&link, &mut mirror, Duration::from_secs(2));
    let seq = link.send(CommandBody::SetMode(Mode::Autonomy(
        proto::messages::Strategy::WallFollowLeft,
    )));
    gather(&link, &mut mirror, Duration::from_secs(6));
    assert!(
        mirror
            .acks
            .iter()
            .any(|a| a.seq == seq && a.result == AckResult::Done)
    );
    let found: Vec<_> = mirror
        .landmarks
        .values()
        .filter(|l| l.author == "agent" && l.kind == proto::messages::LandmarkKind::Victim)
        .collect();
    assert_eq!(found.len(), 1, "{:?}", mirror.landmarks);
    assert_eq!(mirror.report(6.0).victims_found_by_agent, 1);
    let at = &found[0].position;
    assert!(
        (at.x - 1.8).hypot(at.y - 0.3) < 0.5,
        "victim placed at ({:.2}, {:.2}), truly at (1.80, 0.30)",
        at.x,
        at.y
    );
    // Roll and pitch come from the IMU: on the flat floor, about nothing.
    let attitude = mirror.telemetry.as_ref().expect("telemetry").roll_pitch;
    assert!(attitude.iter().all(|a| a.abs() < 0.05), "{attitude:?}");
    // The keyframe taken with the victim in view is its evidence, and the station holds it.
    let id = found[0].id;
    let shown = |m: &Mirror| {
        let evidence = &m.landmarks[&id].evidence;
        !evidence.is_empty() && evidence.iter().all(|k| m.keyframes.contains_key(k))
    };
    let waited = Instant::now();
    while !shown(&mirror) && waited.elapsed() < Duration::from_secs(30) {
        gather(&link, &mut mirror, Duration::from_millis(300));
    }
    assert!(shown(&mirror), "{:?}", mirror.landmarks[&id]);
    // The operator judges the victim and notes what the rescuers must know.
    let note = "trapped under a beam, \"responds\" to voice";
    let revision = mirror.landmarks[&id].revision;
    link.send(CommandBody::EditLandmark(LandmarkEdit {
        id,
        base_revision: revision,
        change: LandmarkChange::VictimState(VictimState::Conscious),
    }));
    gather(&link, &mut mirror, Duration::from_millis(400));
    let revision = mirror.landmarks[&id].revision;
    link.send(CommandBody::EditLandmark(LandmarkEdit {
        id,
        base_revision: revision,
        change: LandmarkChange::Note(note.into()),
    }));
    gather(&link, &mut mirror, Duration::from_millis(400));
    assert_eq!(mirror.landmarks[&id].note, note);
    let victim = mirror.landmarks[&id].clone();
    drop(link);
    agent.stop();
    // The recording holds what the cameras showed: a replay without the frames sees the same
    // obstacles and victims, so autonomy drives the same.
    let replay =
        agent::commands::replay::replay(&agent.recording, &LoopSettings::default()).unwrap();
    assert!(replay.identical(), "{replay}");
    assert!(replay.of("motor commands").recorded > 10, "{replay}");
    hand_in_files_show_the_victim(&agent.recording, &victim);
}

/// The hand-in files of a run that found `victim`: each opens, and each shows it.
fn hand_in_files_show_the_victim(recording: &std::path::Path, victim: &proto::messages::Landmark) {
    use agent::commands::export::{ExportOptions, run};
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("hand-in");
    let summary = run(&ExportOptions::hand_in(recording, &out)).unwrap();
    println!("{summary}");
    assert_eq!(summary.victims, 1);
    // The GeoTIFF, read back with a TIFF parser: size, georeferencing and the victim's marker.
    let file = std::fs::File::open(out.join("map.tif")).unwrap();
    let mut tiff = tiff::decoder::Decoder::new(std::io::BufReader::new(file)).unwrap();
    let (width, height) = tiff.dimensions().unwrap();
    assert!(width > 100 && height > 100, "{width}×{height}");
    let doubles = |tiff: &mut tiff::decoder::Decoder<_>, tag| {
        tiff.get_tag_f64_vec(tiff::tags::Tag::Unknown(tag)).unwrap()
    };
    let scale = doubles(&mut tiff, 33550);
    let tie = doubles(&mut tiff, 33922);
    assert_eq!(scale.len(), 3);
    assert!(
        scale[0] > 0.0 && scale[0] <= 0.05 && scale[0] == scale[1],
        "{scale:?}"
    );
    assert_eq!(&tie[..3], &[0.0, 0.0, 0.0]);
    let keys = tiff
        .get_tag_u16_vec(tiff::tags::Tag::Unknown(34735))
        .unwrap();
    assert!(
        keys.chunks(4).skip(1).any(|k| k == [3076, 0, 1, 9001]),
        "linear units in metres: {keys:?}"
    );
    // The room is 10 m across, the robot started at its centre.
    assert!(
        tie[3] <= -5.0 && tie[4] >= 5.0,
        "top-left corner ({}, {})",
        tie[3],
        tie[4]
    );
    assert!(tie[3] + f64::from(width) * scale[0] >= 5.0);
    let tiff::decoder::DecodingResult::U8(pixels) = tiff.read_image().unwrap() else {
        panic!("8-bit RGB expected")
    };
    let colour = |x: f64, y: f64| {
        let column = ((x - tie[3]) / scale[0]) as usize;
        let row = ((tie[4] - y) / scale[1]) as usize;
        let i = (row * width as usize + column) * 3;
        [pixels[i], pixels[i + 1], pixels[i + 2]]
    };
    let style = agent::export::map_picture::MapStyle::default();
    let (vx, vy) = (victim.position.x, victim.position.y);
    assert_eq!(colour(vx + 0.2, vy), style.victim, "the victim's marker");
    assert_eq!(colour(vx, vy - 0.2), style.victim, "the victim's marker");
    let number_pixels = (-10..=10)
        .flat_map(|i| (-10..=10).map(move |j| (f64::from(i) * 0.01, f64::from(j) * 0.01)))
        .filter(|(dx, dy)| colour(vx + dx, vy + dy) == style.victim_number)
        .count();
    assert!(number_pixels > 10, "the victim's number on its marker");
    assert_eq!(colour(0.0, 4.98), style.occupied, "the room's wall");
    // Most of the room was seen free, all round it lies the unknown checkerboard.
    let inside =
        (-45..45).flat_map(|i| (-45..45).map(move |j| (f64::from(i) * 0.1, f64::from(j) * 0.1)));
    let free = inside
        .clone()
        .filter(|&(x, y)| colour(x, y) == style.free)
        .count();
    assert!(free > inside.count() / 2, "{free} free of 8100");
    assert!(style.unknown.contains(&colour(tie[3] + 0.1, tie[4] - 0.1)));
    gdal_reads(&out.join("map.tif"), scale[0], tie[3], tie[4]);
    // The report, in both forms, with its images on disc.
    let csv = std::fs::read_to_string(out.join("victims.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 2, "{csv}");
    assert!(rows[1].starts_with(&format!("{},", victim.id)), "{csv}");
    assert!(rows[1].contains(",conscious,"), "{csv}");
    assert!(
        rows[1].contains("\"trapped under a beam, \"\"responds\"\" to voice\""),
        "{csv}"
    );
    let html = std::fs::read_to_string(out.join("victims.html")).unwrap();
    assert!(html.contains("trapped under a beam, &quot;responds&quot; to voice"));
    let images: Vec<&str> = html
        .split("src=\"")
        .skip(1)
        .map(|s| s.split('"').next().unwrap())
        .collect();
    assert!(images.len() >= 2, "a map crop and a keyframe: {images:?}");
    for image in images {
        let picture = image::open(out.join(image)).unwrap();
        assert!(picture.width() > 50, "{image}");
    }
    // The cloud and its planes, the map, the trajectory, the Foxglove file.
    let cloud = std::fs::read(out.join("cloud.ply")).unwrap();
    assert!(cloud.starts_with(b"ply\nformat binary_little_endian 1.0\n"));
    assert!(out.join("cloud_planes.ply").exists());
    assert!(out.join("map.yaml").exists() && out.join("map.pgm").exists());
    let trajectory = std::fs::read_to_string(out.join("trajectory.txt")).unwrap();
    assert!(trajectory.lines().count() > 20);
    let bytes = std::fs::read(out.join("foxglove.mcap")).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let victims = summary
        .channels
        .values()
        .find(|c| c.topic == "/victims")
        .unwrap();
    assert_eq!(
        victims.schema.as_ref().unwrap().name,
        "foxglove.SceneUpdate"
    );
    assert_eq!(
        summary.stats.as_ref().unwrap().channel_message_counts[&victims.id],
        1
    );
}

/// Where GDAL is installed (CI installs gdal-bin), gdalinfo reads the scale and origin.
fn gdal_reads(path: &std::path::Path, pixel: f64, x0: f64, y0: f64) {
    match std::process::Command::new("gdalinfo").arg(path).output() {
        Ok(out) => {
            let text = String::from_utf8_lossy(&out.stdout);
            assert!(out.status.success(), "{text}");
            assert!(
                text.contains(&format!("Origin = ({x0:.15},{y0:.15})")),
                "{text}"
            );
            assert!(
                text.contains(&format!("Pixel Size = ({pixel:.15},-{pixel:.15})")),
                "{text}"
            );
        }
        Err(e) => {
            eprintln!(
                "*** gdalinfo not found ({e}): install gdal-bin to check the GeoTIFF with GDAL ***"
            );
            assert!(
                std::env::var_os("REQUIRE_GDAL").is_none(),
                "REQUIRE_GDAL is set but gdalinfo cannot run: {e}"
            );
        }
    }
}

/// The agent behind a bad radio: a relay on loopback between it and the stations, both ways
/// through `profile`, its chance from `seed`; the runtime that runs it goes with it.
fn behind_radio(
    agent: &Agent,
    profile: &str,
    seed: u64,
) -> (tokio::runtime::Runtime, station::radio::relay::Relay) {
    let channel = station::radio::profile(profile, 0.0, 0.0).unwrap().channel;
    behind_channel(agent, channel, seed)
}

/// The agent behind a relay whose both ways are `channel`.
fn behind_channel(
    agent: &Agent,
    channel: station::radio::channel::ChannelConfig,
    seed: u64,
) -> (tokio::runtime::Runtime, station::radio::relay::Relay) {
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let relay = runtime
        .block_on(station::radio::relay::Relay::start(
            "127.0.0.1:0".parse().unwrap(),
            agent.link.local_addr(),
            channel.clone(),
            channel,
            seed,
        ))
        .unwrap();
    (runtime, relay)
}

/// A station named "operator" connected through `relay`, given a handshake's full time.
fn connect_through(
    relay: &station::radio::relay::Relay,
    identity: &Identity,
) -> Result<StationLink, station::link::ConnectError> {
    connect_through_holding(relay, identity, Holdings::default())
}

/// [`connect_through`], saying what the station holds already.
fn connect_through_holding(
    relay: &station::radio::relay::Relay,
    identity: &Identity,
    holdings: Holdings,
) -> Result<StationLink, station::link::ConnectError> {
    StationLink::connect(ConnectConfig {
        agent: relay.address(),
        identity: identity.clone(),
        name: "operator".into(),
        agent_pin: None,
        idle_timeout: agent::link::IDLE_TIMEOUT,
        connect_timeout: station::link::HANDSHAKE_TIMEOUT,
        holdings,
        protocol_version: proto::PROTOCOL_VERSION,
    })
}

#[test]
fn after_an_outage_longer_than_the_idle_timeout_the_station_comes_back_to_the_agents_map() {
    let station_id = Identity::generate("station").unwrap();
    let agent = Agent::start(&[&station_id]);
    // A good radio, cut for 12 s from 3 s after it starts: longer than the link's 10 s idle
    // timeout, so the link dies and the station must make it again.
    let (outage_at, outage) = (3.0, 12.0);
    let channel = station::radio::profile("outage", outage_at, outage)
        .unwrap()
        .channel;
    let (_runtime, relay) = behind_channel(&agent, channel, 1);
    let radio_started = Instant::now();
    let mut link = connect_through(&relay, &station_id).expect("a station connects");
    let mut mirror = Mirror::default();
    take_teleop(&mut link, &mut mirror);
    // Driving into the outage, the operator's hand on the stick.
    while radio_started.elapsed().as_secs_f64() < outage_at + 1.0 {
        drive(&mut link, &mut mirror, 0.3, 0.1);
    }
    let held = agent.steps().last().cloned().expect("the robot runs");
    assert!(
        held.commanded.linear == 0.0 && held.hold == Some(Hold::Deadman),
        "1 s into the outage the robot is not held by the deadman: {held:?}"
    );
    assert_eq!(mirror.map_equal(), Some(true), "the map before the outage");
    // The link dies of silence; the station tries again every 2 s, saying what it holds.
    let mut tries = 0;
    let (link_again, reconnected) = loop {
        if link.closed().is_some() {
            tries += 1;
            if let Ok(again) = connect_through_holding(&relay, &station_id, mirror.holdings()) {
                break (again, Instant::now());
            }
            std::thread::sleep(Duration::from_secs(2));
        } else {
            drive(&mut link, &mut mirror, 0.3, 0.1);
        }
        assert!(
            radio_started.elapsed() < Duration::from_secs(40),
            "no link again 25 s after the outage ended ({tries} tries)"
        );
    };
    let outage_end = Duration::from_secs_f64(outage_at + outage);
    assert!(
        radio_started.elapsed() >= outage_end,
        "connected again before the outage ended"
    );
    let mut link = link_again;
    let before = mirror.stats.tiles;
    mirror.map_info = None;
    while mirror.map_equal() != Some(true) && reconnected.elapsed() < Duration::from_secs(5) {
        gather(&link, &mut mirror, Duration::from_millis(50));
    }
    println!(
        "outage {outage} s: connected again {:.1} s after it ended ({tries} tries), map equal {:.2} s later, {} tiles sent again of {} held",
        (reconnected - radio_started).as_secs_f64() - (outage_at + outage),
        reconnected.elapsed().as_secs_f64(),
        mirror.stats.tiles - before,
        mirror.tiles.len()
    );
    assert_eq!(mirror.map_equal(), Some(true), "the map after the outage");
    assert!(
        (reconnected - radio_started) < outage_end + Duration::from_secs(5),
        "the station came back {:?} after the radio",
        (reconnected - radio_started).saturating_sub(outage_end)
    );
    // And the operator drives again.
    take_teleop(&mut link, &mut mirror);
    let moved_from = agent.steps().len();
    drive(&mut link, &mut mirror, 0.3, 1.0);
    assert!(
        agent.steps()[moved_from..]
            .iter()
            .any(|s| s.commanded.linear > 0.0),
        "no driving after the outage"
    );
}

#[test]
fn through_an_edge_radio_the_e_stop_stops_the_robot_within_the_delay_and_two_round_trips() {
    let station_id = Identity::generate("station").unwrap();
    let agent = Agent::start(&[&station_id]);
    let (_runtime, relay) = behind_radio(&agent, "edge", 5);
    let mut link = connect_through(&relay, &station_id).expect("a station connects through edge");
    let mut mirror = Mirror::default();
    // Control, however many tries the radio takes.
    let start = Instant::now();
    while !mirror
        .control
        .as_ref()
        .is_some_and(|c| c.you_control && c.mode == Mode::Teleop)
    {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "no control through the radio"
        );
        link.send(CommandBody::TakeControl);
        link.send(CommandBody::SetMode(Mode::Teleop));
        gather(&link, &mut mirror, Duration::from_millis(500));
    }
    drive(&mut link, &mut mirror, 0.3, 3.0);
    // The press, on the robot's clock: the loop's latest step.
    let pressed = agent.steps().last().unwrap().time;
    link.send(CommandBody::EStop);
    // Teleop goes on, as an operator's hand would still be on the stick.
    drive(&mut link, &mut mirror, 0.3, 3.0);
    let steps = agent.steps();
    let held = steps
        .iter()
        .find(|s| s.time >= pressed && s.hold == Some(Hold::EStop))
        .expect("the e-stop never reached the robot");
    let took = held.time - pressed;
    let edge = station::radio::profile("edge", 0.0, 0.0).unwrap().channel;
    let (delay, round_trip) = (edge.delay + edge.jitter, 2.0 * (edge.delay + edge.jitter));
    println!(
        "e-stop through the edge radio: {:.0} ms from the press to the motors at zero; the radio lost {} datagrams up, {} down",
        took * 1e3,
        relay.stats().up.lost,
        relay.stats().down.lost
    );
    assert!(
        took <= delay + 2.0 * round_trip,
        "the e-stop took {took:.3} s through the edge radio"
    );
    assert_eq!(held.commanded.linear, 0.0);
    // Latched: nothing drove the robot after it.
    assert!(
        steps
            .iter()
            .filter(|s| s.time >= held.time)
            .all(|s| s.commanded.linear == 0.0 && s.commanded.angular == 0.0)
    );
    // The station is told of the latch (the control state goes on the control stream).
    let told = Instant::now();
    while !mirror.control.as_ref().unwrap().estop_latched
        && told.elapsed() < Duration::from_secs(10)
    {
        gather(&link, &mut mirror, Duration::from_millis(100));
    }
    assert!(
        mirror.control.as_ref().unwrap().estop_latched,
        "the station was never told of the latch"
    );
    // The radio did its part: datagrams lost both ways.
    let stats = relay.stats();
    assert!(stats.up.lost > 0 && stats.down.lost > 0, "{stats:?}");
}

#[test]
fn behind_concrete_the_link_holds_and_poses_keep_coming() {
    // Both ends' windows full, each waiting for ACKs the other may not send (quinn holds ACKs
    // back with the data a full window stops): before the controller let a packet out of a
    // window shut in silence, this link died of silence within half a minute.
    let station_id = Identity::generate("station").unwrap();
    let agent = Agent::start_in(&[&station_id], ROOM, true);
    let (_runtime, relay) = behind_radio(&agent, "behind-concrete", 1);
    let mut link =
        connect_through(&relay, &station_id).expect("a station connects from behind concrete");
    let mut mirror = Mirror::default();
    link.send(CommandBody::TakeControl);
    link.send(CommandBody::SetMode(Mode::Teleop));
    let mut quiet_spans = Vec::new();
    for span in 0..6 {
        let before = mirror.stats.poses;
        drive(&mut link, &mut mirror, 0.2, 5.0);
        assert!(
            link.closed().is_none(),
            "the link died behind concrete after {} s: {:?}; the radio: {:?}",
            (span + 1) * 5,
            link.closed(),
            relay.stats()
        );
        quiet_spans.extend((mirror.stats.poses == before).then_some(span));
    }
    println!(
        "behind concrete, 30 s: {} poses, the radio lost {} datagrams up and {} down",
        mirror.stats.poses,
        relay.stats().up.lost,
        relay.stats().down.lost
    );
    assert!(
        quiet_spans.is_empty(),
        "no pose for 5 s in spans {quiet_spans:?}"
    );
}
