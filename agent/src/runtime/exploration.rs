//! `agent explore`: the closed loop in lockstep, faster than real time: the simulator's sensors,
//! the tracker and FastSLAM (or the true pose), the explorer at a fixed rate, the safety layer
//! between the explorer and the motors, stop-and-scan, and a report of how well the world was
//! covered, measured against the simulator's truth.

use super::autonomy::scan_points;
use super::live::ScanHere;
use super::mapping::{Estimate, Mapper, ToMapping, TrackedScan};
use super::perception::Perception;
use super::reconstruction::{
    FromReconstruction, KeyframeJob, ReconstructionStage, ToReconstruction,
};
use crate::control::arbiter::ArbiterConfig;
use crate::control::safety::{self, SafetyConfig, Surroundings};
use crate::eval::coverage::Coverage;
use crate::explore::explorer::{Activity, Explorer, ExplorerConfig, ExplorerStats, Strategy};
use crate::explore::gaze::aim;
use crate::geom::Pose2;
use crate::recon::fuse::ReconConfig;
use crate::sense::sim::world::load_world;
use crate::sense::sim::{SimConfig, Simulator};
use crate::sense::{SensorEvent, Twist};
use crate::slam::fastslam::{FastSlamConfig, integrate_scan};
use crate::slam::grid::{LogOdds, OccupancyGrid};
use crate::track::{Tracker, TrackerConfig};
use anyhow::{Context, Result};
use image::{Rgb, RgbImage};
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

/// Where the explorer's pose comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PoseSource {
    /// Tracker and FastSLAM (the robot's own estimate).
    Slam,
    /// The simulator's truth (to judge exploration apart from localisation).
    Truth,
}

impl std::str::FromStr for PoseSource {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "slam" => Ok(PoseSource::Slam),
            "truth" => Ok(PoseSource::Truth),
            other => Err(format!(
                "unknown pose source {other:?}: expected slam or truth"
            )),
        }
    }
}

/// Settings of a run (`--settings`): `[explorer.*]` (the explorer's sections: `voronoi`,
/// `planner`, `follower`, `loops`, `frontier`, `drive`, `explore`), `[tracker]`, `[fastslam]`,
/// `[safety]` and `[run]`.
#[derive(Clone, Debug, Default, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExplorationSettings {
    /// The explorer.
    pub explorer: ExplorerConfig,
    /// The tracker.
    pub tracker: TrackerConfig,
    /// FastSLAM.
    pub fastslam: FastSlamConfig,
    /// The safety layer.
    pub safety: SafetyConfig,
    /// The run itself.
    pub run: RunConfig,
}

/// The run's own settings (`[run]`).
#[derive(Clone, Debug, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// Explorer steps per second.
    pub rate: f64,
    /// A surface within this range of the laser counts as seen (m): the range at which the
    /// cameras make out a victim.
    pub seen_range: f64,
    /// A laser return nearer than this to the robot's edge is a near miss (m).
    pub near_miss: f64,
    /// Stop once this share of the reachable area is covered (above 1: run to the end).
    pub stop_at_coverage: f64,
    /// A victim reported this near a true one has found it (m).
    pub victim_distance: f64,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            rate: 10.0,
            seen_range: 4.0,
            near_miss: 0.05,
            stop_at_coverage: 2.0,
            victim_distance: 1.0,
        }
    }
}

impl ExplorationSettings {
    /// Reads a settings file (TOML); errors name the file, line and key.
    pub fn load(path: &std::path::Path) -> Result<Self> {
        let file = path.display().to_string();
        let source = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the settings {file}"))?;
        toml::from_str(&source)
            .map_err(|e| crate::sense::sim::world::file_error(&file, &source, &e).into())
    }
}

/// What to run.
#[derive(Clone, Debug)]
pub struct ExplorationOptions {
    /// World: built-in name, TOML or map_server YAML.
    pub world: String,
    /// The strategy.
    pub strategy: Strategy,
    /// Seed of the simulator's noise.
    pub seed: u64,
    /// Simulated seconds at most.
    pub max_time: f64,
    /// Pose source.
    pub pose: PoseSource,
    /// Simulator configuration.
    pub sim_config: Option<PathBuf>,
    /// Settings.
    pub settings: ExplorationSettings,
}

/// CPU seconds per stage.
#[derive(Clone, Debug, Default, Serialize)]
pub struct StageSeconds {
    /// The simulator.
    pub simulator: f64,
    /// Scan matching.
    pub tracking: f64,
    /// FastSLAM.
    pub slam: f64,
    /// The explorer, all of it.
    pub explorer: f64,
    /// Finding obstacles below the laser in the depth images.
    pub low_obstacles: f64,
    /// Finding victims in the thermal images.
    pub victims: f64,
    /// Aligning keyframes and cutting them into planes.
    pub reconstruction: f64,
    /// Coverage bookkeeping (truth; not part of the robot).
    pub evaluation: f64,
}

/// The report (`--report`).
#[derive(Clone, Debug, Serialize)]
pub struct ExplorationReport {
    /// World.
    pub world: String,
    /// Strategy.
    pub strategy: Strategy,
    /// Seed.
    pub seed: u64,
    /// Pose source: "slam" or "truth".
    pub pose: &'static str,
    /// Share of the reachable area seen at the end (0–1).
    pub coverage: f64,
    /// Reachable free area of the world (m²).
    pub reachable_area_m2: f64,
    /// Seconds to 90 % coverage.
    pub t90_s: Option<f64>,
    /// Seconds to 99 % coverage.
    pub t99_s: Option<f64>,
    /// Simulated seconds run.
    pub duration_s: f64,
    /// Whether the explorer said it had finished.
    pub finished: bool,
    /// Distance truly driven (m).
    pub path_length_m: f64,
    /// Collisions with the world: contacts, one however long it lasts.
    pub collisions: u64,
    /// Physics steps spent in contact with the world.
    pub contact_steps: u64,
    /// Times something moving (a walking person) ran into the robot while it stood or turned
    /// on the spot: not counted in `collisions`, which are the robot's own.
    pub struck_while_still: u64,
    /// Times a laser return came within the near-miss distance of the robot's edge.
    pub near_misses: u64,
    /// Victims seen.
    pub victims_found: usize,
    /// Victims in the world.
    pub victims_total: usize,
    /// Victims the robot reported (more than found: false alarms or one victim twice).
    pub victims_reported: usize,
    /// Loops detected and escaped.
    pub loop_escapes: u64,
    /// Whole-map plans run.
    pub astar_runs: u64,
    /// Keyframes taken by stop-and-scan.
    pub keyframes: u64,
    /// Named planes cut from those keyframes, as the live robot streams them.
    pub keyframe_planes: usize,
    /// Mean point-to-plane residual of the keyframes' ICP pairs as placed (m; None: no keyframe
    /// was aligned) ...
    pub icp_residual_before_m: Option<f64>,
    /// ... and after ICP (m).
    pub icp_residual_after_m: Option<f64>,
    /// What the explorer did.
    pub explorer: ExplorerStats,
    /// CPU seconds per stage.
    pub cpu_s: StageSeconds,
    /// Wall seconds for the run.
    pub wall_s: f64,
    /// (time s, coverage) every few seconds.
    pub coverage_over_time: Vec<(f64, f64)>,
    /// Position error of the pose used at the end (m; 0 with the true pose).
    pub final_pose_error_m: f64,
}

/// What a run leaves besides the report: the map and the path, for pictures.
pub struct ExplorationRun {
    /// The report.
    pub report: ExplorationReport,
    /// The robot's map (its frame: the start pose).
    pub map: OccupancyGrid,
    /// The pose used, every explorer step.
    pub path: Vec<Pose2>,
}

/// Runs the closed loop.
pub fn run(options: &ExplorationOptions) -> Result<ExplorationRun> {
    let started = Instant::now();
    let mut sim_config = match &options.sim_config {
        Some(path) => SimConfig::load(path)?,
        None => SimConfig::default(),
    };
    // The depth camera looks for obstacles below the laser's plane twice a second, at a quarter
    // of its full resolution (enough at 5 cm cells, and four times cheaper to render); the
    // thermal camera beside it looks for victims at the same moments.
    sim_config.rgbd.enabled = true;
    sim_config.rgbd.period = 0.5;
    sim_config.rgbd.width = 320;
    sim_config.rgbd.height = 240;
    sim_config.thermal.enabled = true;
    sim_config.thermal.period = 0.5;
    let world = load_world(&options.world, &sim_config.robot)?;
    let victims_total = world.victims.len();
    let true_victims: Vec<glam::DVec2> = world.victims.iter().map(|v| v.position).collect();
    let start_truth = world.start;
    let mut sim = Simulator::new(world, sim_config, options.seed);
    let settings = &options.settings;
    let mut coverage = Coverage::new(sim.reachable().clone(), settings.run.seen_range);
    let mut tracker = Tracker::new(settings.tracker.clone());
    let mut mapper = Mapper::new(settings.fastslam.clone());
    let mut estimate: Option<Estimate> = None;
    let mut truth_map = OccupancyGrid::new(settings.fastslam.resolution);
    let log_odds = LogOdds::default();
    let mut explorer = Explorer::new(settings.explorer.clone(), options.strategy);
    let mut perception = Perception::new(&settings.explorer);
    let laser_position = sim.laser().config().position;
    let mount = Pose2::new(laser_position[0], laser_position[1], 0.0);
    let footprint = sim.config().robot.footprint_radius;
    let mut surroundings = Surroundings::default();
    let mut scan_here = ScanHere::default();
    let arbiter = ArbiterConfig::default();
    let mut cpu = StageSeconds::default();
    let mut asked = Twist::ZERO;
    let mut commanded = Twist::ZERO;
    let mut next_step = 0.0;
    let mut next_sample = 0.0;
    let mut scans = 0usize;
    let mut near = false;
    let mut near_misses = 0;
    let mut keyframes = 0;
    // Keyframes go through the live robot's reconstruction stage, in lockstep.
    let mut reconstruction = ReconstructionStage::new(ReconConfig::default());
    let mut last_scan: Option<crate::sense::LaserScan> = None;
    let (mut keyframe_planes, mut residuals, mut aligned) = (0usize, (0.0, 0.0), 0usize);
    let mut finished = false;
    let mut path = Vec::new();
    let mut distance = 0.0;
    let mut last_truth: Option<Pose2> = None;
    let mut last_points = Vec::new();
    let mut pose_now = Pose2::default();
    let start_time = sim.time();
    // A line per explorer step on standard error, for looking into what it did.
    let trace = std::env::var_os("AGENT_EXPLORE_TRACE").is_some();
    let mut last_contacts = 0;
    let mut last_contact_time = f64::NEG_INFINITY;
    let mut collisions = 0u64;
    // Poses in the map frame: the start pose is its origin.
    let to_map = |world_pose: Pose2| start_truth.inverse().compose(&world_pose);
    loop {
        let t = Instant::now();
        let event = sim.next_event();
        cpu.simulator += t.elapsed().as_secs_f64();
        let now = event.sensor.time() - start_time;
        if now >= options.max_time || finished {
            break;
        }
        let truth = event.truth.robot.to_pose2();
        if let Some(before) = last_truth {
            distance += truth.position().distance(before.position());
        }
        last_truth = Some(truth);
        match &event.sensor {
            SensorEvent::Laser(scan) => {
                // Kept only while a keyframe is under way: the one it is taken with.
                if scan_here.under_way() {
                    last_scan = Some(scan.clone());
                }
                let t = Instant::now();
                // With the true pose the tracker is not needed.
                let update = match options.pose {
                    PoseSource::Slam => Some(tracker.track(scan, mount, None, None)),
                    PoseSource::Truth => None,
                };
                cpu.tracking += t.elapsed().as_secs_f64();
                surroundings = Surroundings::from_scan(scan, mount, settings.safety.min_range);
                // What the depth camera found below the laser stops the robot too.
                let map = map_in_use(options.pose, &estimate, &truth_map);
                surroundings.add_obstacles(perception.for_safety(pose_now, map));
                let nearest = surroundings.nearest().unwrap_or(f64::INFINITY);
                let is_near = nearest < footprint + settings.run.near_miss;
                if is_near && !near {
                    near_misses += 1;
                }
                near = is_near;
                let t = Instant::now();
                match update {
                    Some(update) => {
                        if let Some(e) = mapper.take(ToMapping::Scan(Box::new(TrackedScan {
                            index: scans,
                            scan: scan.clone(),
                            mount,
                            increment: update.increment,
                            tracker: update.pose,
                        }))) {
                            estimate = Some(e);
                        }
                        pose_now = estimate
                            .as_ref()
                            .map_or(update.pose, |e| e.pose_now(update.pose));
                    }
                    None => {
                        pose_now = to_map(truth);
                        integrate_scan(
                            &mut truth_map,
                            scan,
                            pose_now.compose(&mount),
                            settings.fastslam.max_range,
                            &log_odds,
                        );
                    }
                }
                cpu.slam += t.elapsed().as_secs_f64();
                scans += 1;
                last_points = scan_points(scan, pose_now.compose(&mount));
                let map = map_in_use(options.pose, &estimate, &truth_map);
                last_points.extend(perception.for_local_grid(pose_now.position(), map));
                if scans.is_multiple_of(4) {
                    let t = Instant::now();
                    coverage.see(scan, truth.compose(&mount), 2);
                    cpu.evaluation += t.elapsed().as_secs_f64();
                }
            }
            SensorEvent::Imu(imu) => perception.imu(imu),
            SensorEvent::Thermal(frame) => perception.thermal(frame),
            SensorEvent::Rgbd(frame) => {
                let camera_in_base = sim.config().arm.camera_in_base(frame.arm.joints);
                let seen = perception.rgbd(frame, pose_now, camera_in_base);
                for v in &seen.victims {
                    if trace {
                        eprintln!(
                            "{now:7.1} s  VICTIM at ({:.2}, {:.2}), {:.1} K",
                            v.position.x, v.position.y, v.temperature
                        );
                    }
                }
                // Stop and scan at every victim seen.
                if !seen.victims.is_empty() {
                    scan_here.asked(now, &settings.safety, &arbiter);
                }
                if scan_here.waiting_for_frame() {
                    keyframes += 1;
                    scan_here.done();
                    let t = Instant::now();
                    let job = KeyframeJob {
                        id: keyframes,
                        frame: (**frame).clone(),
                        robot: pose_now,
                        camera_in_base,
                        scan: last_scan.take().map(|s| (s, mount)),
                    };
                    for out in reconstruction.take(ToReconstruction::Keyframe(Box::new(job))) {
                        if let FromReconstruction::Refined {
                            planes, alignment, ..
                        } = out
                        {
                            keyframe_planes += planes.planes.len();
                            if let Some(a) = alignment.filter(|a| {
                                a.residual_before.is_finite() && a.residual_after.is_finite()
                            }) {
                                residuals.0 += a.residual_before;
                                residuals.1 += a.residual_after;
                                aligned += 1;
                            }
                        }
                    }
                    cpu.reconstruction += t.elapsed().as_secs_f64();
                }
            }
            _ => {}
        }
        if now >= next_step {
            next_step = now + 1.0 / settings.run.rate.max(0.1);
            if let Some(map) = map_in_use(options.pose, &estimate, &truth_map) {
                let t = Instant::now();
                explorer.set_low_obstacles(perception.for_plans(map));
                let decision = explorer.step(now, pose_now, map, &last_points);
                cpu.explorer += t.elapsed().as_secs_f64();
                if trace {
                    eprintln!(
                        "{now:7.1} s  pose {:6.2} {:6.2} {:6.1}°  {:?}  asked {:.2} {:.2}  waypoint {:?}  low {}{}",
                        pose_now.x,
                        pose_now.y,
                        pose_now.theta.to_degrees(),
                        decision.activity,
                        decision.twist.linear,
                        decision.twist.angular,
                        decision.waypoint.map(|w| (
                            (w.x * 100.0).round() / 100.0,
                            (w.y * 100.0).round() / 100.0
                        )),
                        perception.low_near(pose_now.position(), 1.0).len(),
                        decision
                            .event
                            .as_deref()
                            .map_or(String::new(), |e| format!("  {e}"))
                    );
                }
                asked = decision.twist;
                let gaze = &settings.explorer.gaze;
                if gaze.enabled {
                    sim.aim_arm(Some(aim(gaze, pose_now, decision.waypoint, now)));
                }
                path.push(pose_now);
                if decision.scan_here {
                    scan_here.asked(now, &settings.safety, &arbiter);
                }
                if decision.activity == Activity::Finished {
                    finished = true;
                }
            }
        }
        let (safe, hold) = safety::limit(&settings.safety, &surroundings, asked, now);
        explorer.commanded(safe);
        // The simulator counts every physics step in contact; one contact that lasts is one
        // collision (a new one starts after a second free of contact).
        let contacts = sim.robot().collisions();
        if contacts != last_contacts {
            if now - last_contact_time > 1.0 {
                collisions += 1;
                if trace {
                    eprintln!(
                        "{now:7.1} s  COLLISION at {truth:?}, commanded {commanded:?}, hold {hold:?}"
                    );
                }
            }
            last_contact_time = now;
        }
        last_contacts = contacts;
        let (safe, _) = scan_here.hold(safe, hold);
        if scan_here.frame_due(now) {
            sim.request_rgbd();
        }
        if safe != commanded {
            sim.set_command(safe);
            commanded = safe;
        }
        if now >= next_sample {
            next_sample = now + 5.0;
            coverage.sample(now);
            if coverage.fraction() >= settings.run.stop_at_coverage {
                break;
            }
        }
    }
    let end = sim.time() - start_time;
    cpu.low_obstacles = perception.seconds().low_obstacles;
    cpu.victims = perception.seconds().victims;
    coverage.sample(end);
    let final_truth = last_truth.map_or(Pose2::default(), to_map);
    let map = match options.pose {
        PoseSource::Slam => estimate.map(|e| e.map).unwrap_or(truth_map),
        PoseSource::Truth => truth_map,
    };
    let stats = explorer.stats().clone();
    let report = ExplorationReport {
        world: options.world.clone(),
        strategy: options.strategy,
        seed: options.seed,
        pose: match options.pose {
            PoseSource::Slam => "slam",
            PoseSource::Truth => "truth",
        },
        coverage: coverage.fraction(),
        reachable_area_m2: coverage.reachable_area(),
        t90_s: coverage.time_to(0.9),
        t99_s: coverage.time_to(0.99),
        duration_s: end,
        finished,
        path_length_m: distance,
        collisions,
        contact_steps: sim.robot().collisions(),
        struck_while_still: sim.robot().struck(),
        near_misses,
        victims_found: true_victims
            .iter()
            .filter(|v| {
                let in_map = start_truth.inverse().transform_point(**v);
                perception
                    .victims()
                    .iter()
                    .any(|f| f.position.distance(in_map) < settings.run.victim_distance)
            })
            .count(),
        victims_reported: perception.victims().len(),
        victims_total,
        loop_escapes: stats.loop_escapes,
        astar_runs: stats.plans,
        keyframes,
        keyframe_planes,
        icp_residual_before_m: (aligned > 0).then(|| residuals.0 / aligned as f64),
        icp_residual_after_m: (aligned > 0).then(|| residuals.1 / aligned as f64),
        explorer: stats,
        cpu_s: cpu,
        wall_s: started.elapsed().as_secs_f64(),
        coverage_over_time: coverage.samples.clone(),
        final_pose_error_m: pose_now.position().distance(final_truth.position()),
    };
    Ok(ExplorationRun { report, map, path })
}

/// Coverage against time, 0–1 up, the run's length across.
pub fn coverage_plot(report: &ExplorationReport) -> RgbImage {
    let (w, h, margin) = (800u32, 300u32, 20u32);
    let mut image = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let span = report.duration_s.max(1.0);
    let x = |t: f64| margin + ((t / span) * f64::from(w - 2 * margin)) as u32;
    let y = |c: f64| h - margin - (c.clamp(0.0, 1.0) * f64::from(h - 2 * margin)) as u32;
    for level in [0.9, 0.99] {
        for px in margin..w - margin {
            image.put_pixel(px, y(level), Rgb([200, 200, 200]));
        }
    }
    for pair in report.coverage_over_time.windows(2) {
        let (x0, x1) = (x(pair[0].0), x(pair[1].0).max(x(pair[0].0)));
        for px in x0..=x1.min(w - 1) {
            let f = if x1 > x0 {
                f64::from(px - x0) / f64::from(x1 - x0)
            } else {
                0.0
            };
            let c = pair[0].1 + f * (pair[1].1 - pair[0].1);
            image.put_pixel(px, y(c), Rgb([20, 60, 200]));
        }
    }
    image
}

/// The map the explorer drives by: SLAM's, or the one built along the true path.
fn map_in_use<'a>(
    pose: PoseSource,
    estimate: &'a Option<Estimate>,
    truth_map: &'a OccupancyGrid,
) -> Option<&'a OccupancyGrid> {
    match pose {
        PoseSource::Slam => estimate.as_ref().map(|e| &e.map),
        PoseSource::Truth => Some(truth_map),
    }
}
