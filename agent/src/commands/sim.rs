//! `agent sim`: runs the simulator (lockstep, or in real time) and writes what the robot sensed
//! and what was true: a CARMEN laser log, the true trajectory, TUM-layout RGB-D frames with
//! ground truth, and a top view of the world with the driven path.

use crate::export::ros2_bag::BagWriter;
use crate::files::AtomicFile;
use crate::geom::Pose2;
use crate::sense::SensorEvent;
use crate::sense::carmen::CarmenWriter;
use crate::sense::sim::raster::FaceOwner;
use crate::sense::sim::topview::TopView;
use crate::sense::sim::world::load_world;
use crate::sense::sim::{SimConfig, Simulator};
use crate::sense::tum::TumWriter;
use anyhow::{Context, Result};
use glam::DVec2;
use indicatif::{ProgressBar, ProgressStyle};
use std::fmt;
use std::fs;
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// What to simulate and where to write it.
#[derive(Clone, Debug)]
pub struct SimRunOptions {
    /// Built-in world name, world TOML, or map_server YAML.
    pub world: String,
    /// Robot configuration file, if not the defaults.
    pub config: Option<PathBuf>,
    /// Simulated seconds.
    pub duration: f64,
    /// Seed of all noise.
    pub seed: u64,
    /// Output folder.
    pub out: PathBuf,
    /// Pace the simulation to the wall clock instead of running as fast as possible.
    pub realtime: bool,
    /// Seconds between RGB-D frames (overrides the configuration); 0 turns the camera off.
    pub rgbd_every: Option<f64>,
    /// Show a progress bar (on a terminal).
    pub progress: bool,
    /// Also write the laser and odometry as a ROS 2 bag (`bag.mcap`), which keeps the beams'
    /// timing that a CARMEN log cannot.
    pub ros2_bag: bool,
}

/// Figures of a finished run.
#[derive(Clone, Debug, PartialEq)]
pub struct SimSummary {
    /// World name.
    pub world: String,
    /// Simulated seconds.
    pub simulated: f64,
    /// Wall-clock seconds.
    pub wall: f64,
    /// Laser scans written.
    pub scans: u64,
    /// Odometry messages written.
    pub odometry: u64,
    /// RGB-D frames written.
    pub frames: u64,
    /// Thermal frames written.
    pub thermal_frames: u64,
    /// Collisions of the robot.
    pub collisions: u64,
    /// True distance driven (m).
    pub distance: f64,
    /// Distance by odometry (m).
    pub odometry_distance: f64,
    /// Odometry position error at the end (m).
    pub odometry_error: f64,
    /// Reachable free area of the world (m²).
    pub reachable_area: f64,
}

impl fmt::Display for SimSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "world              {}", self.world)?;
        writeln!(f, "simulated seconds  {:.1}", self.simulated)?;
        writeln!(
            f,
            "wall seconds       {:.2} ({:.0}× real time)",
            self.wall,
            self.simulated / self.wall.max(1e-9)
        )?;
        writeln!(f, "laser scans        {}", self.scans)?;
        writeln!(f, "odometry messages  {}", self.odometry)?;
        writeln!(f, "rgb-d frames       {}", self.frames)?;
        writeln!(f, "thermal frames     {}", self.thermal_frames)?;
        writeln!(f, "collisions         {}", self.collisions)?;
        writeln!(
            f,
            "distance driven    {:.2} m (odometry says {:.2} m; its position is off by {:.2} m at the end)",
            self.distance, self.odometry_distance, self.odometry_error
        )?;
        write!(f, "reachable area     {:.1} m²", self.reachable_area)
    }
}

/// Runs the simulation described by `options` and writes its files.
pub fn record(options: &SimRunOptions) -> Result<SimSummary> {
    let mut config = match &options.config {
        Some(path) => SimConfig::load(path)?,
        None => SimConfig::default(),
    };
    if let Some(every) = options.rgbd_every {
        if every > 0.0 {
            config.rgbd.period = every;
        } else {
            config.rgbd.enabled = false;
        }
    }
    anyhow::ensure!(
        options.duration.is_finite() && options.duration > 0.0,
        "--duration must be a positive number of seconds, not {}",
        options.duration
    );
    let world = load_world(&options.world, &config.robot)?;
    let mut sim = Simulator::new(world, config, options.seed);
    let out = &options.out;
    fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;

    // Each file under a temporary name until the run is done: one cut short leaves none that
    // looks whole.
    let open = |name: &str| -> Result<AtomicFile> { Ok(AtomicFile::create(&out.join(name))?) };
    let laser_position = sim.laser().config().position;
    let laser_offset = Pose2::new(laser_position[0], laser_position[1], 0.0);
    let spec = *sim.laser().spec();
    let mut carmen = CarmenWriter::new(open("laser.clf")?, "sim");
    carmen.header(
        &format!(
            "simulated world {}, seed {}, {:?} laser, {} beams",
            sim.world().name,
            options.seed,
            sim.laser().config().model,
            spec.beams
        ),
        laser_offset,
        spec.fov,
        spec.fov / (spec.beams - 1) as f64,
        spec.range_max,
    )?;
    let mut bag = options
        .ros2_bag
        .then(|| BagWriter::create(&out.join("bag.mcap"), laser_offset))
        .transpose()?;
    let mut truth = open("truth.txt")?;
    writeln!(
        truth,
        "# true base_link pose at each laser scan\n# timestamp x y theta"
    )?;
    let mut imu = open("imu.txt")?;
    writeln!(imu, "# timestamp roll pitch yaw_rate")?;
    let mut tum = if sim.config().rgbd.enabled || sim.config().thermal.enabled {
        let dir = out.join("rgbd");
        let writer = TumWriter::create(&dir)?;
        writer.intrinsics(sim.rgbd().intrinsics(), "intrinsics.txt")?;
        writer.intrinsics(&sim.config().thermal.intrinsics(), "thermal_intrinsics.txt")?;
        write_surfaces(&sim, &dir.join("surfaces.txt"))?;
        crate::files::write(
            &dir.join("arm.toml"),
            format!(
                "# The arm that carries the cameras (Denavit–Hartenberg links, metres, radians)\n{}",
                toml::to_string(&sim.config().arm.geometry()).context("cannot describe the arm")?
            ),
        )?;
        Some(writer)
    } else {
        None
    };

    let progress = if options.progress {
        ProgressBar::new((options.duration * 10.0) as u64)
    } else {
        ProgressBar::hidden()
    };
    progress.set_style(
        ProgressStyle::with_template("{bar:40} {msg} simulated s {elapsed_precise}")
            .expect("a valid progress template"),
    );
    let started = Instant::now();
    let mut summary = SimSummary {
        world: sim.world().name.clone(),
        simulated: 0.0,
        wall: 0.0,
        scans: 0,
        odometry: 0,
        frames: 0,
        thermal_frames: 0,
        collisions: 0,
        distance: 0.0,
        odometry_distance: 0.0,
        odometry_error: 0.0,
        reachable_area: sim.reachable().area(),
    };
    let mut last_odometry = Pose2::default();
    let mut path: Vec<DVec2> = vec![sim.robot().pose2().position()];
    let mut odometry_path: Vec<DVec2> = vec![sim.robot().pose2().position()];
    let start = sim.world().start;
    loop {
        let event = sim.next_event();
        let time = event.sensor.time();
        if time > options.duration + 1e-9 {
            break;
        }
        if options.realtime {
            let due = Duration::from_secs_f64(time);
            if let Some(wait) = due.checked_sub(started.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        match &event.sensor {
            SensorEvent::Odometry(o) => {
                carmen.odometry(o)?;
                if let Some(bag) = bag.as_mut() {
                    bag.odometry(o)?;
                }
                last_odometry = o.pose;
                summary.odometry += 1;
            }
            SensorEvent::Imu(i) => {
                writeln!(
                    imu,
                    "{:.6} {:.6} {:.6} {:.6}",
                    i.time, i.roll, i.pitch, i.yaw_rate
                )?;
            }
            SensorEvent::Laser(scan) => {
                // The odometry pose at the scan's own tick (odometry messages come at their rate).
                let odometry = sim.encoders().pose();
                carmen.laser(scan, odometry.compose(&laser_offset), odometry)?;
                if let Some(bag) = bag.as_mut() {
                    bag.scan(scan, 1.0 / spec.rate_hz)?;
                }
                let p = event.truth.robot.to_pose2();
                writeln!(
                    truth,
                    "{:.6} {:.6} {:.6} {:.6}",
                    scan.time, p.x, p.y, p.theta
                )?;
                summary.scans += 1;
                if (p.position() - *path.last().expect("path starts non-empty")).length() > 0.05 {
                    path.push(p.position());
                    odometry_path.push(start.compose(&odometry).position());
                }
                progress.set_position((time * 10.0) as u64);
                progress.set_message(format!("{time:.0}/{:.0}", options.duration));
            }
            SensorEvent::Rgbd(frame) => {
                if let (Some(writer), Some(camera), Some(ids)) = (
                    tum.as_mut(),
                    event.truth.camera,
                    event.truth.surface_ids.as_ref(),
                ) {
                    writer.frame(frame, &camera, ids, &event.truth.robot)?;
                    summary.frames += 1;
                }
            }
            SensorEvent::Thermal(frame) => {
                if let (Some(writer), Some(camera)) = (tum.as_mut(), event.truth.camera) {
                    writer.thermal(frame, &camera)?;
                    summary.thermal_frames += 1;
                }
            }
            // The simulator gives no fixes of its own: they are the platform's, for exploring
            // with the true pose.
            SensorEvent::Localisation(_) => {}
        }
        summary.simulated = time;
    }
    progress.finish_and_clear();
    carmen.finish()?.commit()?;
    if let Some(bag) = bag {
        bag.finish()?;
    }
    truth.commit()?;
    imu.commit()?;
    if let Some(writer) = tum {
        writer.finish()?;
    }
    summary.wall = started.elapsed().as_secs_f64();
    summary.collisions = sim.robot().collisions();
    summary.distance = sim.robot().distance();
    summary.odometry_distance = sim.encoders().distance();
    summary.odometry_error =
        (start.compose(&last_odometry).position() - sim.robot().pose2().position()).length();

    let mut view = TopView::new(sim.world(), sim.scene(), Some(sim.reachable()));
    view.polyline(&odometry_path, [240, 140, 0], 0);
    view.polyline(&path, [20, 60, 220], 1);
    sim.reachable()
        .write_map_server(out, "reachable")
        .with_context(|| format!("cannot write the reachable-area map in {}", out.display()))?;
    crate::sense::tum::save_png(view.image, &out.join("world.png"))?;
    Ok(summary)
}

/// Writes the plane of every static face: `id owner nx ny nz d` (n·p + d = 0, world frame).
fn write_surfaces(sim: &Simulator, path: &std::path::Path) -> Result<()> {
    let mut out = AtomicFile::create(path)?;
    writeln!(
        out,
        "# surface id, what it belongs to, plane n·p + d = 0 in the world\n# id owner nx ny nz d"
    )?;
    for face in sim.faces() {
        let owner = match face.owner {
            FaceOwner::Floor => "floor".to_string(),
            FaceOwner::Solid(i) => format!("{:?}:{i}", sim.world().solids[i].kind).to_lowercase(),
            FaceOwner::Person(i) => format!("person:{i}"),
        };
        let n = face.normal;
        writeln!(
            out,
            "{} {} {:.6} {:.6} {:.6} {:.6}",
            face.id,
            owner.replace(['(', ')'], ""),
            n.x,
            n.y,
            n.z,
            face.plane_offset()
        )?;
    }
    out.commit()?;
    Ok(())
}
