//! The operator's window driven as an operator would (egui_kittest: clicks and keys on the real
//! UI), against a real agent over loopback QUIC: the demo robot in a closed room, in real time.
//! What the robot did is read off the simulator (true pose, motors, holds), and what the agent
//! holds off what it sent back.

use agent::control::Hold;
use egui::Key;
use egui_kittest::Harness;
use egui_kittest::kittest::Queryable;
use proto::messages::{LandmarkKind, Mode, Strategy};
use station::app::StationApp;
use station::demo::{self, DemoOptions, DemoRobot};
use station::link::StationLink;
use station::radio::channel::ChannelConfig;
use station::radio::relay::Relay;
use station::robot::{ROBOT_COLOURS, Robot};
use std::time::{Duration, Instant};

/// A 10 m square room, the robot in its middle facing +x.
const ROOM: &str = "[start]\nx = 0.0\ny = 0.0\ntheta = 0.0\n\n[[walls]]\npoints = [[-5, -5], [5, -5], [5, 5], [-5, 5], [-5, -5]]\nthickness = 0.1\nheight = 1.2\n";

struct Session {
    harness: Harness<'static, StationApp>,
    robot: DemoRobot,
    _dir: tempfile::TempDir,
    /// The radio between station and robot, where there is one (its runtime runs it).
    _radio: Option<(tokio::runtime::Runtime, Relay)>,
}

fn start() -> Session {
    start_through(None)
}

/// The operator's window on the demo robot, through `radio` where one is given.
fn start_through(radio: Option<ChannelConfig>) -> Session {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("room.toml");
    std::fs::write(&world, ROOM).unwrap();
    let options = DemoOptions {
        world: world.display().to_string(),
        seed: 3,
        record: None,
        cameras: false,
    };
    let (robot, mut link, mut config) =
        demo::start(&options, "test operator").expect("demo robot starts");
    let radio = radio.map(|channel| {
        let runtime = tokio::runtime::Runtime::new().unwrap();
        let relay = runtime
            .block_on(Relay::start(
                "127.0.0.1:0".parse().unwrap(),
                config.agent,
                channel.clone(),
                channel,
                1,
            ))
            .expect("the radio relay starts");
        config.agent = relay.address();
        link =
            StationLink::connect(config.clone()).expect("the station connects through the radio");
        (runtime, relay)
    });
    let harness = Harness::builder()
        .with_size(egui::vec2(1280.0, 800.0))
        .build_eframe(move |cc| {
            StationApp::new(
                cc.wgpu_render_state.as_ref(),
                vec![Robot::reconnecting(link, config, ROBOT_COLOURS[0])],
            )
        });
    let mut session = Session {
        harness,
        robot,
        _dir: dir,
        _radio: radio,
    };
    // The welcome, the control state and the first poses.
    session.run_for(Duration::from_millis(800));
    assert!(
        session.harness.state().robots[0].mirror.control.is_some(),
        "the agent's control state arrived"
    );
    session
}

impl Session {
    /// Runs frames for `time` of wall clock, as a window would (about 50 per second).
    fn run_for(&mut self, time: Duration) {
        let end = Instant::now() + time;
        while Instant::now() < end {
            self.harness.step();
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Runs frames until `done` holds, for at most `time`; says whether it held.
    fn run_until(&mut self, time: Duration, mut done: impl FnMut(&Self) -> bool) -> bool {
        let end = Instant::now() + time;
        while Instant::now() < end {
            self.harness.step();
            if done(self) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        false
    }

    /// Holds W until the motors turn; says whether they did within 3 s.
    fn drive_forward(&mut self) -> bool {
        self.harness.key_down(Key::W);
        self.run_until(Duration::from_secs(3), |s| {
            s.robot
                .latest_step()
                .is_some_and(|st| st.commanded.linear > 0.05)
        })
    }

    /// Clicks the map `offset` points from its centre, as a mouse would.
    fn click_map(&mut self, offset: egui::Vec2) {
        let click = self.app().map.rect.center() + offset;
        for pressed in [true, false] {
            self.harness.event(egui::Event::PointerMoved(click));
            self.harness.event(egui::Event::PointerButton {
                pos: click,
                button: egui::PointerButton::Primary,
                pressed,
                modifiers: Default::default(),
            });
            self.harness.step();
        }
    }

    fn truth(&self) -> (f64, f64) {
        let step = self.robot.latest_step().expect("the robot runs");
        let truth = step.truth.expect("the simulator knows the truth");
        (truth.x, truth.y)
    }

    fn app(&self) -> &StationApp {
        self.harness.state()
    }
}

fn distance(a: (f64, f64), b: (f64, f64)) -> f64 {
    (a.0 - b.0).hypot(a.1 - b.1)
}

#[test]
fn the_autonomy_button_sets_the_agents_mode_and_the_robot_explores() {
    let mut s = start();
    let before = s.truth();
    s.harness.get_by_label("Autonomy: left wall").click();
    let left = Mode::Autonomy(Strategy::WallFollowLeft);
    assert!(
        s.run_until(Duration::from_secs(3), |s| s.app().robots[0].mode()
            == Some(left)),
        "the agent did not report left-wall autonomy: {:?}",
        s.app().robots[0].mirror.control
    );
    assert!(s.app().robots[0].we_control(), "the click took control");
    assert!(
        s.run_until(Duration::from_secs(8), |s| distance(s.truth(), before)
            > 0.3),
        "the robot did not move on its own: {:?}",
        s.robot.latest_step()
    );
}

#[test]
fn a_held_drive_key_moves_the_robot_and_its_release_stops_it() {
    let mut s = start();
    let before = s.truth();
    s.harness.key_down(Key::W);
    s.run_for(Duration::from_millis(2000));
    let step = s.robot.latest_step().unwrap();
    let moved = s.truth().0 - before.0;
    assert!(
        moved > 0.2,
        "W held 2 s moved the robot {moved:.3} m forward"
    );
    assert!(step.asked.linear > 0.0 && step.hold.is_none(), "{step:?}");
    assert_eq!(s.app().robots[0].mode(), Some(Mode::Teleop));
    s.harness.key_up(Key::W);
    // The release sends a stop at once: the robot is asked for nothing well before the 300 ms
    // deadman would have run out.
    let released = Instant::now();
    assert!(
        s.run_until(Duration::from_secs(1), |s| s
            .robot
            .latest_step()
            .is_some_and(|st| st.asked.linear == 0.0 && st.asked.angular == 0.0)),
        "the robot was still asked to move after the key was released"
    );
    let stopped_in = released.elapsed();
    let step = s.robot.latest_step().unwrap();
    assert_ne!(
        step.hold,
        Some(Hold::Deadman),
        "stopped by the release, not the deadman"
    );
    assert!(stopped_in < Duration::from_millis(300), "{stopped_in:?}");
    // And it stays where it stopped.
    s.run_for(Duration::from_millis(700));
    let resting = s.truth();
    s.run_for(Duration::from_millis(500));
    assert!(distance(s.truth(), resting) < 0.01);
}

#[test]
fn a_victim_marked_on_the_map_becomes_the_agents_landmark_at_that_place() {
    let mut s = start();
    s.harness.get_by_label("Mark victim on map").click();
    s.run_for(Duration::from_millis(100));
    let rect = s.app().map.rect;
    let click = rect.center() + egui::vec2(120.0, -60.0);
    let expected = s.app().map.to_map(click);
    // Stop following first so the view does not move between the click and the check.
    s.harness.state_mut().map.follow = false;
    s.run_for(Duration::from_millis(60));
    let expected_now = s.app().map.to_map(click);
    assert!((expected_now[0] - expected[0]).abs() < 0.1);
    s.click_map(click - rect.center());
    assert!(
        s.run_until(Duration::from_secs(3), |s| !s.app().robots[0]
            .mirror
            .landmarks
            .is_empty()),
        "no landmark came back from the agent"
    );
    let landmarks = &s.app().robots[0].mirror.landmarks;
    assert_eq!(landmarks.len(), 1);
    let l = landmarks.values().next().unwrap();
    assert_eq!(l.kind, LandmarkKind::Victim);
    assert_eq!(l.author, "test operator");
    let metres_per_px = 1.0 / f64::from(s.app().map.scale);
    let error = (l.position.x - expected_now[0]).hypot(l.position.y - expected_now[1]);
    assert!(
        error <= metres_per_px,
        "landmark at ({:.3}, {:.3}), clicked ({:.3}, {:.3})",
        l.position.x,
        l.position.y,
        expected_now[0],
        expected_now[1]
    );
}

#[test]
fn the_e_stop_button_and_the_space_bar_stop_the_robot() {
    let mut s = start();
    assert!(s.drive_forward(), "the robot never drove");
    s.harness.get_by_label("E-STOP (space)").click();
    assert!(
        s.run_until(Duration::from_secs(1), |s| s
            .robot
            .latest_step()
            .is_some_and(
                |st| st.hold == Some(Hold::EStop) && st.commanded.linear == 0.0
            )),
        "the e-stop did not stop the motors: {:?}",
        s.robot.latest_step()
    );
    s.harness.key_up(Key::W);
    assert!(s.run_until(Duration::from_secs(2), |s| {
        s.app().robots[0]
            .mirror
            .control
            .as_ref()
            .is_some_and(|c| c.estop_latched)
    }));
    // Released, and driven again: then the space bar stops it.
    s.harness.get_by_label("Release e-stop").click();
    assert!(s.run_until(Duration::from_secs(2), |s| {
        !s.app().robots[0]
            .mirror
            .control
            .as_ref()
            .is_some_and(|c| c.estop_latched)
    }));
    assert!(
        s.drive_forward(),
        "the robot never drove again after the release"
    );
    s.harness.key_press(Key::Space);
    assert!(
        s.run_until(Duration::from_secs(1), |s| s
            .robot
            .latest_step()
            .is_some_and(|st| st.hold == Some(Hold::EStop))),
        "the space bar did not latch the e-stop"
    );
    s.harness.key_up(Key::W);
}

#[test]
fn a_dropped_link_is_made_again_and_the_robot_driven_again() {
    let mut s = start();
    // Map tiles and a landmark held before the loss.
    s.harness.get_by_label("Mark victim on map").click();
    s.run_for(Duration::from_millis(100));
    s.click_map(egui::vec2(80.0, 40.0));
    assert!(s.run_until(Duration::from_secs(3), |s| {
        let m = &s.app().robots[0].mirror;
        !m.landmarks.is_empty() && !m.tiles.is_empty()
    }));
    s.harness.state().robots[0].drop_link("test: radio lost");
    assert!(
        s.run_until(Duration::from_secs(2), |s| !s.app().robots[0].is_live()),
        "the loss was not seen"
    );
    assert!(s.app().robots[0].link_state().contains("reconnecting"));
    assert!(
        s.run_until(Duration::from_secs(8), |s| s.app().robots[0].is_live()),
        "not reconnected: {}",
        s.app().robots[0].link_state()
    );
    assert_eq!(s.app().robots[0].reconnections, 1);
    // What it held is kept: one landmark, not two.
    s.run_for(Duration::from_millis(500));
    assert_eq!(s.app().robots[0].mirror.landmarks.len(), 1);
    // And it drives again: a held key takes control back.
    assert!(s.drive_forward(), "no driving after the reconnection");
    s.harness.key_up(Key::W);
}

#[test]
fn two_robots_show_in_their_own_colours_and_the_e_stop_stops_both() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("room.toml");
    std::fs::write(&world, ROOM).unwrap();
    let mut robots = Vec::new();
    let mut demos = Vec::new();
    for (i, seed) in [3u64, 4].into_iter().enumerate() {
        let options = DemoOptions {
            world: world.display().to_string(),
            seed,
            record: None,
            cameras: false,
        };
        let (robot, link, config) = demo::start(&options, "test operator").unwrap();
        demos.push(robot);
        robots.push(Robot::reconnecting(link, config, ROBOT_COLOURS[i]));
    }
    let mut harness = Harness::builder()
        .with_size(egui::vec2(1400.0, 800.0))
        .build_eframe(move |cc| StationApp::new(cc.wgpu_render_state.as_ref(), robots));
    let run = |h: &mut Harness<StationApp>, time: Duration, done: &dyn Fn(&StationApp) -> bool| {
        let end = Instant::now() + time;
        while Instant::now() < end {
            h.step();
            if done(h.state()) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        false
    };
    assert!(run(&mut harness, Duration::from_secs(3), &|app| app
        .robots
        .iter()
        .all(|r| r.mirror.control.is_some() && r.mirror.pose.is_some())));
    assert_ne!(
        harness.state().robots[0].colour,
        harness.state().robots[1].colour
    );
    // Both set exploring, each from its own button in the drive panel after selecting it.
    for i in 0..2 {
        harness
            .state_mut()
            .act(station::panels::Action::Activate(i));
        harness.step();
        harness.get_by_label("Autonomy: right wall").click();
        harness.step();
    }
    let right = Mode::Autonomy(Strategy::WallFollowRight);
    assert!(
        run(&mut harness, Duration::from_secs(3), &|app| app
            .robots
            .iter()
            .all(|r| r.mode() == Some(right))),
        "both robots explore"
    );
    // Each has driven at some moment (one may be turning on the spot when the other drives).
    let drove = [std::cell::Cell::new(false), std::cell::Cell::new(false)];
    assert!(
        run(&mut harness, Duration::from_secs(8), &|_| {
            for (d, flag) in demos.iter().zip(&drove) {
                if d.latest_step().is_some_and(|s| s.commanded.linear > 0.05) {
                    flag.set(true);
                }
            }
            drove.iter().all(std::cell::Cell::get)
        }),
        "both robots drive on their own"
    );
    harness.get_by_label("E-STOP (space)").click();
    assert!(
        run(&mut harness, Duration::from_secs(2), &|_| demos.iter().all(
            |d| d
                .latest_step()
                .is_some_and(|s| s.hold == Some(Hold::EStop) && s.commanded.linear == 0.0)
        )),
        "the e-stop stops both"
    );
}

#[test]
fn a_radio_gone_silent_is_told_as_out_of_date_until_it_comes_back() {
    // A good radio, cut for 4 s from 3 s after it starts: the link outlives it (its idle
    // timeout is 10 s), so nothing but the silence says the window is out of date.
    let radio = station::radio::profile("outage", 3.0, 4.0)
        .expect("the outage profile")
        .channel;
    let mut s = start_through(Some(radio));
    let stale_words = |s: &Session| {
        s.app().robots[0]
            .staleness(station::link::wall_time())
            .iter()
            .map(|st| st.words())
            .collect::<Vec<_>>()
    };
    assert!(
        s.run_until(Duration::from_secs(2), |s| s.app().robots[0]
            .mirror
            .pose
            .is_some()
            && stale_words(s).is_empty()),
        "fresh before the outage: {:?}",
        stale_words(&s)
    );
    // Into the outage: the pose first, then the link as a whole, said in the top bar.
    assert!(
        s.run_until(Duration::from_secs(5), |s| s
            .harness
            .query_by_label_contains("nothing heard for")
            .is_some()),
        "the silence was not told: {:?}",
        stale_words(&s)
    );
    let told = stale_words(&s);
    assert!(
        told.iter()
            .any(|w| w.starts_with("pose ") && w.ends_with(" s old")),
        "{told:?}"
    );
    assert!(
        s.app().robots[0].is_live(),
        "the link outlives a 4 s outage"
    );
    // The radio back: fresh again, with nothing said.
    assert!(
        s.run_until(Duration::from_secs(8), |s| stale_words(s).is_empty()),
        "still out of date after the outage: {:?}",
        stale_words(&s)
    );
    assert!(
        s.harness
            .query_by_label_contains("nothing heard for")
            .is_none(),
        "the top bar still tells the silence"
    );
}
