//! The simulator: a rescue robot in a 2.5D world, producing the sensor streams a real robot
//! produces (laser, wheel odometry, IMU, RGB-D on an arm, thermal) with ground truth for all of
//! them. Time advances in fixed physics ticks; each sensor fires every whole number of ticks, so
//! a seed gives the same events, bit for bit, however fast the CPU runs it.

pub mod arm;
pub mod driver;
pub mod encoders;
pub mod imu;
pub mod laser;
pub mod raster;
pub mod reachable;
pub mod rgbd;
pub mod robot;
pub mod scene;
pub mod texture;
pub mod thermal;
pub mod topview;
pub mod world;

use crate::geom::Pose3;
use crate::rng::Rng;
use crate::sense::{SensorEvent, Twist};
use arm::{Arm, ArmConfig};
use driver::{Driver, RouteFollower};
use encoders::{EncoderConfig, Encoders};
use imu::{ImuConfig, ImuModel};
use laser::{Laser, LaserConfig};
use raster::{Face, FaceOwner, solid_faces, static_faces};
use reachable::ReachableArea;
use rgbd::{RgbdCamera, RgbdConfig, SurfaceIds};
use robot::{Robot, RobotConfig};
use scene::Scene;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::path::Path;
use thermal::{ThermalCamera, ThermalConfig};
use world::{World, WorldError};

/// The simulation clock.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ClockConfig {
    /// Physics ticks per second; every sensor period is rounded to whole ticks.
    pub physics_rate_hz: f64,
}

impl Default for ClockConfig {
    fn default() -> Self {
        Self {
            physics_rate_hz: 200.0,
        }
    }
}

/// Everything about the simulated robot, one section per part (all optional, with defaults).
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// `[clock]`
    pub clock: ClockConfig,
    /// `[robot]`
    pub robot: RobotConfig,
    /// `[encoders]`
    pub encoders: EncoderConfig,
    /// `[imu]`
    pub imu: ImuConfig,
    /// `[laser]`
    pub laser: LaserConfig,
    /// `[rgbd]`
    pub rgbd: RgbdConfig,
    /// `[thermal]`
    pub thermal: ThermalConfig,
    /// `[arm]`
    pub arm: ArmConfig,
}

impl SimConfig {
    /// Reads a robot configuration file (TOML).
    pub fn load(path: &Path) -> Result<Self, WorldError> {
        let file = path.display().to_string();
        let source = std::fs::read_to_string(path).map_err(|e| WorldError {
            file: file.clone(),
            line: 0,
            key: String::new(),
            message: format!("cannot read the configuration: {e}"),
        })?;
        Self::from_toml(&source, &file)
    }

    /// Parses configuration TOML; `file` names it in errors.
    pub fn from_toml(source: &str, file: &str) -> Result<Self, WorldError> {
        let config: SimConfig =
            toml::from_str(source).map_err(|e| world::file_error(file, source, &e))?;
        config.check(file)?;
        Ok(config)
    }

    /// The configuration as TOML, with every value the model would otherwise fill in written out.
    pub fn to_toml(&self) -> String {
        let mut explicit = self.clone();
        let spec = explicit.laser.spec();
        let laser = &mut explicit.laser;
        laser.fov = Some(spec.fov);
        laser.beams = Some(spec.beams);
        laser.range_min = Some(spec.range_min);
        laser.range_max = Some(spec.range_max);
        laser.rate_hz = Some(spec.rate_hz);
        laser.noise = Some(spec.noise);
        laser.noise_per_metre = Some(spec.noise_per_metre);
        explicit.rgbd.focal_length = Some(explicit.rgbd.intrinsics().fx);
        toml::to_string(&explicit).expect("a configuration always serialises")
    }

    fn check(&self, file: &str) -> Result<(), WorldError> {
        let bad = |key: &str, message: &str| WorldError {
            file: file.to_string(),
            line: 0,
            key: key.to_string(),
            message: message.to_string(),
        };
        let positive = [
            ("clock.physics_rate_hz", self.clock.physics_rate_hz),
            ("robot.max_linear_speed", self.robot.max_linear_speed),
            ("robot.max_angular_speed", self.robot.max_angular_speed),
            (
                "robot.max_linear_acceleration",
                self.robot.max_linear_acceleration,
            ),
            (
                "robot.max_angular_acceleration",
                self.robot.max_angular_acceleration,
            ),
            ("robot.footprint_radius", self.robot.footprint_radius),
            ("robot.height", self.robot.height),
            ("robot.track_width", self.robot.track_width),
            ("encoders.rate_hz", self.encoders.rate_hz),
            ("encoders.ticks_per_metre", self.encoders.ticks_per_metre),
            ("encoders.track_width", self.encoders.track_width),
            ("imu.rate_hz", self.imu.rate_hz),
            ("laser.rate_hz", self.laser.spec().rate_hz),
            ("laser.range_max", self.laser.spec().range_max),
            ("rgbd.period", self.rgbd.period),
            ("rgbd.max_depth", self.rgbd.max_depth),
            ("thermal.period", self.thermal.period),
            ("thermal.horizontal_fov", self.thermal.horizontal_fov),
        ];
        for (key, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(bad(
                    key,
                    &format!("must be a positive number, found {value}"),
                ));
            }
        }
        let non_negative = [
            ("arm.max_joint_speed", self.arm.max_joint_speed),
            ("arm.backlash", self.arm.backlash),
            ("arm.encoder_noise", self.arm.encoder_noise),
            ("arm.encoder_offset_sigma", self.arm.encoder_offset_sigma),
            ("arm.pan_period", self.arm.pan_period),
            ("robot.max_step_height", self.robot.max_step_height),
            (
                "robot.slip.dry_longitudinal",
                self.robot.slip.dry_longitudinal,
            ),
            (
                "robot.slip.slippery_longitudinal",
                self.robot.slip.slippery_longitudinal,
            ),
            (
                "robot.slip.uphill_longitudinal",
                self.robot.slip.uphill_longitudinal,
            ),
            (
                "robot.slip.slippery_rotational",
                self.robot.slip.slippery_rotational,
            ),
            ("robot.slip.noise", self.robot.slip.noise),
            (
                "robot.slip.correlation_time",
                self.robot.slip.correlation_time,
            ),
            ("robot.slip.side_slide", self.robot.slip.side_slide),
            (
                "encoders.scale_error_sigma",
                self.encoders.scale_error_sigma,
            ),
            ("imu.attitude_noise", self.imu.attitude_noise),
            ("imu.attitude_bias_sigma", self.imu.attitude_bias_sigma),
            ("imu.gyro_noise", self.imu.gyro_noise),
            ("imu.gyro_bias_sigma", self.imu.gyro_bias_sigma),
            ("laser.dropout", self.laser.dropout.unwrap_or(0.0)),
            ("laser.level_limit", self.laser.level_limit),
            ("rgbd.noise_coefficient", self.rgbd.noise_coefficient),
            ("rgbd.color_noise", self.rgbd.color_noise),
            ("thermal.noise", self.thermal.noise),
        ];
        for (key, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(bad(key, &format!("must be zero or more, found {value}")));
            }
        }
        let finite = [
            ("robot.slip.dry_rotational", self.robot.slip.dry_rotational),
            ("arm.pan_amplitude", self.arm.pan_amplitude),
        ]
        .into_iter()
        .chain(self.arm.pose.iter().map(|&q| ("arm.pose", q)))
        .chain(self.arm.base.iter().map(|&q| ("arm.base", q)))
        .chain(
            self.arm
                .camera_offset
                .iter()
                .map(|&q| ("arm.camera_offset", q)),
        )
        .chain(self.laser.position.iter().map(|&q| ("laser.position", q)))
        .chain(
            self.arm
                .links
                .iter()
                .flat_map(|l| [l.d, l.a, l.alpha])
                .map(|q| ("arm.links", q)),
        );
        for (key, value) in finite {
            if !value.is_finite() {
                return Err(bad(key, &format!("must be a finite number, found {value}")));
            }
        }
        if self.thermal.horizontal_fov >= std::f64::consts::PI {
            return Err(bad("thermal.horizontal_fov", "must be below π (radians)"));
        }
        if self
            .rgbd
            .focal_length
            .is_some_and(|f| !(f.is_finite() && f > 0.0))
        {
            return Err(bad(
                "rgbd.focal_length",
                "must be a positive number of pixels",
            ));
        }
        if !(self.rgbd.disparity_step.is_finite() && self.rgbd.disparity_step > 0.0) {
            return Err(bad(
                "rgbd.disparity_step",
                "must be a positive number of pixels",
            ));
        }
        if !(self.rgbd.min_depth >= 0.0 && self.rgbd.min_depth < self.rgbd.max_depth) {
            return Err(bad(
                "rgbd.min_depth",
                "must be at least 0 and below rgbd.max_depth",
            ));
        }
        let spec = self.laser.spec();
        if spec.beams < 2 || spec.range_min >= spec.range_max {
            return Err(bad(
                "laser",
                "needs at least two beams and range_min < range_max",
            ));
        }
        if self.rgbd.width < 8
            || self.rgbd.height < 8
            || self.thermal.width < 2
            || self.thermal.height < 2
        {
            return Err(bad("rgbd", "image sizes are too small"));
        }
        Ok(())
    }
}

/// What was true when a sensor event happened.
#[derive(Clone, Debug, PartialEq)]
pub struct GroundTruth {
    /// The robot's `base_link` in the world.
    pub robot: Pose3,
    /// For camera events: the optical frame in the world.
    pub camera: Option<Pose3>,
    /// For RGB-D events: the surface id of every pixel (0 = nothing; see [`Simulator::faces`]).
    pub surface_ids: Option<SurfaceIds>,
}

/// A sensor event with its ground truth.
#[derive(Clone, Debug, PartialEq)]
pub struct SimEvent {
    /// The reading.
    pub sensor: SensorEvent,
    /// What was true.
    pub truth: GroundTruth,
}

#[derive(Clone, Copy, Debug)]
struct Periods {
    odometry: u64,
    imu: u64,
    laser: u64,
    thermal: u64,
    rgbd: u64,
}

#[derive(Clone, Debug)]
struct Streams {
    motion: Rng,
    imu: Rng,
    laser: Rng,
    rgbd: Rng,
    thermal: Rng,
    arm: Rng,
}

/// The simulated robot in its world.
pub struct Simulator {
    world: World,
    config: SimConfig,
    scene: Scene,
    reachable: ReachableArea,
    robot: Robot,
    encoders: Encoders,
    imu: ImuModel,
    laser: Laser,
    rgbd: RgbdCamera,
    thermal: ThermalCamera,
    arm: Arm,
    driver: Driver,
    faces: Vec<Face>,
    tick: u64,
    dt: f64,
    periods: Periods,
    streams: Streams,
    pending: VecDeque<SimEvent>,
    body_yaw_rate: f64,
    /// One RGB-D frame asked for outside the camera's period ("scan here").
    rgbd_requested: bool,
    /// Each person's own time along their walk (behind the clock after waiting).
    people_clocks: Vec<f64>,
}

/// Physics ticks between readings at `rate` (Hz); 0 = never. A period of 0 s (rate ∞) means
/// off, not "every tick".
fn period_ticks(physics_rate: f64, rate: f64, enabled: bool) -> u64 {
    if enabled && rate > 0.0 && rate.is_finite() {
        ((physics_rate / rate).round() as u64).max(1)
    } else {
        0
    }
}

impl Simulator {
    /// A simulation of `world` with `config`, all noise drawn from `seed`. The robot drives the
    /// world's script, else its route, else stands still.
    pub fn new(world: World, config: SimConfig, seed: u64) -> Self {
        let scene = Scene::new(&world);
        let reachable = ReachableArea::compute(&world, &scene, &config.robot);
        let mut setup = Rng::new(seed, "setup");
        let robot = Robot::new(config.robot.clone(), &world, &scene);
        let encoders = Encoders::new(config.encoders.clone(), &mut setup);
        let imu = ImuModel::new(config.imu.clone(), &mut setup);
        let arm = Arm::new(config.arm.clone(), &mut setup);
        let rate = config.clock.physics_rate_hz;
        let periods = Periods {
            odometry: period_ticks(rate, config.encoders.rate_hz, true),
            imu: period_ticks(rate, config.imu.rate_hz, true),
            laser: period_ticks(rate, config.laser.spec().rate_hz, true),
            thermal: period_ticks(rate, 1.0 / config.thermal.period, config.thermal.enabled),
            rgbd: period_ticks(rate, 1.0 / config.rgbd.period, config.rgbd.enabled),
        };
        let driver = if !world.script.is_empty() {
            Driver::Script(world.script.clone())
        } else if let Some(route) = &world.route {
            Driver::Route(RouteFollower::new(route.clone()))
        } else {
            Driver::Idle
        };
        let world_people = world.people.len();
        let mut sim = Self {
            faces: static_faces(&world),
            laser: Laser::new(config.laser.clone()),
            rgbd: RgbdCamera::new(config.rgbd.clone()),
            thermal: ThermalCamera::new(config.thermal.clone()),
            streams: Streams {
                motion: Rng::new(seed, "motion"),
                imu: Rng::new(seed, "imu"),
                laser: Rng::new(seed, "laser"),
                rgbd: Rng::new(seed, "rgbd"),
                thermal: Rng::new(seed, "thermal"),
                arm: Rng::new(seed, "arm"),
            },
            dt: 1.0 / rate,
            world,
            config,
            scene,
            reachable,
            robot,
            encoders,
            imu,
            arm,
            people_clocks: vec![0.0; world_people],
            driver,
            tick: 0,
            periods,
            pending: VecDeque::new(),
            body_yaw_rate: 0.0,
            rgbd_requested: false,
        };
        sim.emit_due();
        sim
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.tick as f64 * self.dt
    }

    /// The world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The spatial index of the world (people placed at the current time).
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The robot's true state.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// The laser scanner.
    pub fn laser(&self) -> &Laser {
        &self.laser
    }

    /// The RGB-D camera.
    pub fn rgbd(&self) -> &RgbdCamera {
        &self.rgbd
    }

    /// The encoders (odometry).
    pub fn encoders(&self) -> &Encoders {
        &self.encoders
    }

    /// Ground truth: where the robot can get to from its start.
    pub fn reachable(&self) -> &ReachableArea {
        &self.reachable
    }

    /// The static faces of the world; a surface id in an RGB-D frame is `faces()[id − 1]`
    /// (ids beyond belong to people, numbered per frame).
    pub fn faces(&self) -> &[Face] {
        &self.faces
    }

    /// Replaces what drives the robot.
    pub fn set_driver(&mut self, driver: Driver) {
        self.driver = driver;
    }

    /// Takes one RGB-D frame at the next physics step, whatever the camera's period (even with
    /// periodic frames off).
    pub fn request_rgbd(&mut self) {
        self.rgbd_requested = true;
    }

    /// Drives the robot with `twist` from now on (teleop, autonomy).
    pub fn set_command(&mut self, twist: Twist) {
        self.driver = Driver::External(twist);
    }

    /// Aims the arm: its joints go to `joints` (rad, base to wrist) within their speed limit;
    /// `None` returns to the configured pose and sweep.
    pub fn aim_arm(&mut self, joints: Option<[f64; 4]>) {
        self.arm.aim(joints);
    }

    /// The true optical frame of the arm's camera in the world.
    pub fn camera_pose(&self) -> Pose3 {
        self.robot.pose3().compose(&self.arm.camera_in_base())
    }

    /// People walk on, but none walks into the robot: one whose next step would bring them
    /// within a hand's breadth of its footprint, nearer than they are, waits (as people do).
    fn walk_people(&mut self) {
        const GAP: f64 = 0.1;
        let robot = self.robot.pose2().position();
        let footprint = self.config.robot.footprint_radius;
        for (person, clock) in self.world.people.iter().zip(&mut self.people_clocks) {
            let (now, next) = (
                person.position_at(*clock),
                person.position_at(*clock + self.dt),
            );
            let keep = footprint + person.radius + GAP;
            let closing = next.distance(robot) < now.distance(robot);
            if !(closing && next.distance(robot) < keep) {
                *clock += self.dt;
            }
        }
        self.scene.place_people_at(&self.world, &self.people_clocks);
    }

    /// The next sensor event, advancing the physics as far as needed.
    pub fn next_event(&mut self) -> SimEvent {
        loop {
            if let Some(event) = self.pending.pop_front() {
                return event;
            }
            self.advance();
        }
    }

    /// Advances one physics tick and queues the events due then.
    fn advance(&mut self) {
        let command = self.driver.command(self.time(), self.robot.pose2());
        let tracks = self.robot.step(
            self.dt,
            command,
            &self.world,
            &self.scene,
            &mut self.streams.motion,
        );
        self.body_yaw_rate = tracks.body_yaw_rate;
        self.encoders.integrate(&tracks, self.dt);
        self.tick += 1;
        self.arm.step(self.time(), self.dt);
        if !self.world.people.is_empty() {
            self.walk_people();
        }
        self.emit_due();
    }

    fn due(&self, period: u64) -> bool {
        period > 0 && self.tick.is_multiple_of(period)
    }

    fn truth(&self) -> GroundTruth {
        GroundTruth {
            robot: self.robot.pose3(),
            camera: None,
            surface_ids: None,
        }
    }

    fn people_faces(&self) -> Vec<Face> {
        let mut next_id = self.faces.len() as u32 + 1;
        let mut faces = Vec::new();
        for (i, solid) in self.scene.people().enumerate() {
            solid_faces(solid, FaceOwner::Person(i), &mut next_id, &mut faces);
        }
        faces
    }

    fn emit_due(&mut self) {
        let time = self.time();
        if self.due(self.periods.odometry) {
            let reading = self.encoders.read(time);
            self.pending.push_back(SimEvent {
                sensor: SensorEvent::Odometry(reading),
                truth: self.truth(),
            });
        }
        if self.due(self.periods.imu) {
            let (roll, pitch) = self.robot.attitude();
            let reading =
                self.imu
                    .read(time, roll, pitch, self.body_yaw_rate, &mut self.streams.imu);
            self.pending.push_back(SimEvent {
                sensor: SensorEvent::Imu(reading),
                truth: self.truth(),
            });
        }
        if self.due(self.periods.laser) {
            let scan = self.laser.scan(
                time,
                &self.robot.pose3(),
                self.robot.velocity(),
                &self.scene,
                &mut self.streams.laser,
            );
            self.pending.push_back(SimEvent {
                sensor: SensorEvent::Laser(scan),
                truth: self.truth(),
            });
        }
        let thermal_due = self.due(self.periods.thermal);
        let rgbd_due = self.due(self.periods.rgbd) || std::mem::take(&mut self.rgbd_requested);
        if thermal_due || rgbd_due {
            let camera = self.camera_pose();
            let people = self.people_faces();
            let lists: [&[Face]; 2] = [&self.faces, &people];
            if thermal_due {
                let frame = self.thermal.capture(
                    time,
                    &camera,
                    &self.world,
                    &lists,
                    &mut self.streams.thermal,
                );
                self.pending.push_back(SimEvent {
                    sensor: SensorEvent::Thermal(frame),
                    truth: GroundTruth {
                        camera: Some(camera),
                        ..self.truth()
                    },
                });
            }
            if rgbd_due {
                let joints = self.arm.read(time, &mut self.streams.arm);
                let (frame, ids) = self.rgbd.capture(
                    time,
                    &camera,
                    joints,
                    &self.world,
                    &lists,
                    &mut self.streams.rgbd,
                );
                self.pending.push_back(SimEvent {
                    sensor: SensorEvent::Rgbd(Box::new(frame)),
                    truth: GroundTruth {
                        camera: Some(camera),
                        surface_ids: Some(ids),
                        ..self.truth()
                    },
                });
            }
        }
    }
}
