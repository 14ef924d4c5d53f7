//! The simulated robot as devices: its base, odometry, IMU, arm and cameras as the parts of a
//! [`super::devices::DevicePlatform`] whose laser is a Hokuyo read over SCIP 2.0. The
//! simulator's own laser is swept into a SCIP emulator ([`Emulator::sweep`]) that the real
//! driver reads back, so a robot the loop drives (teleop, autonomy) sees its laser through the
//! driver's whole path: the sensor's clock and its fit, the link, reconnection, the merger's
//! bounded wait. It is the test bed of a laser on a robot whose other parts come from elsewhere.

use crate::geom::Pose2;
use crate::sense::hokuyo::emulator::Emulator;
use crate::sense::sim::Simulator;
use crate::sense::{SensorEvent, Twist};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// What the loop asks of the simulated parts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PartsCommand {
    /// Drive the base.
    Twist(Twist),
    /// Aim the arm's joints (rad); `None`: its own motion.
    AimArm(Option<[f64; 4]>),
    /// Take one RGB-D frame.
    RequestRgbd,
}

/// The simulator stepping at the pace of the wall clock on a thread of its own.
pub struct SimulatedParts {
    commands: Sender<PartsCommand>,
    truth: Arc<Mutex<Option<Pose2>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl SimulatedParts {
    /// Starts `sim` (whose clock must read 0: a new simulator) so that its clock reads 0 at
    /// host instant `origin`: every reading but the laser's goes to `readings` as it falls due,
    /// stamped on that clock; each laser scan is swept into `laser` at its stamp (the link adds
    /// the sweep's own duration, as a sensor's does). The robot stands until the loop drives
    /// it (a world's route is not followed). The thread ends when `readings` refuses one (the
    /// platform is gone) or on drop.
    pub fn start(
        mut sim: Simulator,
        origin: Instant,
        laser: Arc<Emulator>,
        mut readings: impl FnMut(SensorEvent) -> bool + Send + 'static,
    ) -> Self {
        let (commands, asked): (Sender<PartsCommand>, Receiver<PartsCommand>) = channel();
        let truth: Arc<Mutex<Option<Pose2>>> = Arc::default();
        let stop = Arc::new(AtomicBool::new(false));
        let (true_pose, stopped) = (Arc::clone(&truth), Arc::clone(&stop));
        // Standing, not on the world's route: only the loop's commands move it.
        sim.set_command(Twist::ZERO);
        let thread = std::thread::Builder::new()
            .name("simulated parts".into())
            .spawn(move || {
                while !stopped.load(Ordering::Relaxed) {
                    for command in asked.try_iter() {
                        match command {
                            PartsCommand::Twist(twist) => sim.set_command(twist),
                            PartsCommand::AimArm(joints) => sim.aim_arm(joints),
                            PartsCommand::RequestRgbd => sim.request_rgbd(),
                        }
                    }
                    let event = sim.next_event();
                    let due = origin + Duration::from_secs_f64(event.sensor.time().max(0.0));
                    let now = Instant::now();
                    if due > now {
                        std::thread::sleep(due - now);
                    }
                    *true_pose.lock().unwrap_or_else(|p| p.into_inner()) =
                        Some(event.truth.robot.to_pose2());
                    match event.sensor {
                        SensorEvent::Laser(scan) => laser.sweep(&scan, &event.truth.robot, due),
                        other => {
                            if !readings(other) {
                                return;
                            }
                        }
                    }
                }
            })
            .expect("the system can start a thread");
        Self {
            commands,
            truth,
            stop,
            thread: Some(thread),
        }
    }

    /// Hands the simulator a command; false once its thread has ended.
    pub fn command(&self, command: PartsCommand) -> bool {
        self.commands.send(command).is_ok()
    }

    /// Whether the simulator's thread has ended (it panicked, or the platform is going).
    pub fn ended(&self) -> bool {
        self.thread.as_ref().is_none_or(JoinHandle::is_finished)
    }

    /// Where the simulated robot truly is, in the world (for scoring).
    pub fn truth(&self) -> Option<Pose2> {
        *self.truth.lock().unwrap_or_else(|p| p.into_inner())
    }
}

impl Drop for SimulatedParts {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}
