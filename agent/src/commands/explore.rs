//! `agent explore`: the robot loop in lockstep on the simulator, faster than real time, let
//! loose exploring: the simulator's sensors, the tracker and FastSLAM (or the true pose as a
//! localisation sensor), the explorer, the safety layer between it and the motors,
//! stop-and-scan, and a report of how well the world was covered, measured against the
//! simulator's truth, which never reaches the loop's stages.

use crate::control::arbiter::ArbiterConfig;
use crate::control::safety::SafetyConfig;
use crate::eval::coverage::Coverage;
use crate::explore::explorer::{Activity, ExplorerConfig, ExplorerStats, Strategy};
use crate::geom::Pose2;
use crate::platform::sim::{Pacing, SimPlatform};
use crate::platform::{Platform, PlatformEvent};
use crate::recon::fuse::ReconConfig;
use crate::record::{RecordSink, Recorder};
use crate::robot_loop::closure::{ClosureSettings, ClosureStage, InlineClosure, NoClosure};
use crate::robot_loop::mapping::{FixedPoseMapping, InlineMapping};
use crate::robot_loop::reconstruction::InlineReconstruction;
use crate::robot_loop::stages::SlamStage;
use crate::robot_loop::stations::NoStations;
use crate::robot_loop::{self, LoopSettings, RatesConfig, RunOptions, Stages};
use crate::sense::SensorEvent;
use crate::sense::sim::world::load_world;
use crate::sense::sim::{SimConfig, Simulator};
use crate::slam::fastslam::FastSlamConfig;
use crate::slam::graph::{ClosureTrust, GraphConfig};
use crate::slam::grid::OccupancyGrid;
use crate::track::TrackerConfig;
use anyhow::Result;
use image::{Rgb, RgbImage};
use proto::messages::Mode;
use serde::Serialize;
use std::ops::ControlFlow;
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

/// Settings of a run (`--settings`): the loop's sections (`[explorer.*]`: `voronoi`,
/// `planner`, `follower`, `loops`, `frontier`, `drive`, `explore`, ...; `[tracker]`,
/// `[fastslam]`, `[graph]`, `[closure_trust]`, `[safety]`, `[arbiter]`, `[live]`) and the run's
/// own `[run]`.
#[derive(Clone, Debug, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExplorationSettings {
    /// The explorer.
    pub explorer: ExplorerConfig,
    /// The tracker.
    pub tracker: TrackerConfig,
    /// FastSLAM.
    pub fastslam: FastSlamConfig,
    /// Loop closure.
    pub graph: GraphConfig,
    /// When loop closure takes a closure that disagrees with SLAM's path.
    pub closure_trust: ClosureTrust,
    /// The safety layer.
    pub safety: SafetyConfig,
    /// The arbiter.
    pub arbiter: ArbiterConfig,
    /// Rates of the loop's periodic work (`autonomy_rate`: explorer steps per second).
    pub live: RatesConfig,
    /// The run itself.
    pub run: RunConfig,
}

impl Default for ExplorationSettings {
    fn default() -> Self {
        let robot = LoopSettings::default();
        Self {
            explorer: robot.explorer,
            tracker: robot.tracker,
            fastslam: robot.fastslam,
            graph: robot.graph,
            closure_trust: robot.closure_trust,
            safety: robot.safety,
            arbiter: robot.arbiter,
            live: robot.live,
            run: RunConfig::default(),
        }
    }
}

impl ExplorationSettings {
    /// The settings the robot loop runs with.
    pub fn loop_settings(&self) -> LoopSettings {
        LoopSettings {
            arbiter: self.arbiter.clone(),
            safety: self.safety.clone(),
            tracker: self.tracker.clone(),
            fastslam: self.fastslam.clone(),
            graph: self.graph.clone(),
            closure_trust: self.closure_trust.clone(),
            explorer: self.explorer.clone(),
            live: self.live.clone(),
        }
    }
}

/// The run's own settings (`[run]`): how it is scored, never what the robot does.
#[derive(Clone, Debug, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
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
        Ok(crate::config_file::load_toml(path)?)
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
    /// Record the run here (MCAP), as `agent serve --record` does: `agent replay` and `agent
    /// export` take it.
    pub record: Option<PathBuf>,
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
    /// Loop closure: searching for closures and optimising the graph, as of its latest
    /// correction (wall seconds).
    pub loop_closure: f64,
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
    /// Largest position error of the pose used, over the samples and the end (m).
    pub max_pose_error_m: f64,
    /// (time s, position error m) of the pose used, every few seconds.
    pub pose_error_over_time: Vec<(f64, f64)>,
    /// Loop closures the robot's pose graph kept, and the corrections it handed SLAM.
    pub loop_closures: usize,
    /// Corrections of the path and map by loop closure.
    pub corrections: u64,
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

/// Runs the closed loop: the robot loop in lockstep on the simulator, let loose exploring,
/// scored against the simulator's truth as it goes.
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
    let sim = Simulator::new(world, sim_config, options.seed);
    let settings = &options.settings;
    let mut coverage = Coverage::new(sim.reachable().clone(), settings.run.seen_range);
    let mut platform = SimPlatform::new(sim, Pacing::Lockstep);
    if options.pose == PoseSource::Truth {
        platform = platform.with_true_localisation();
    }
    let description = platform.description().clone();
    let mount = description.laser_mount();
    let footprint = description.footprint_radius;
    let loop_settings = settings.loop_settings();
    let mut inline = InlineMapping::new(loop_settings.fastslam.clone());
    let mut fixed = FixedPoseMapping::new(&loop_settings.fastslam);
    let slam: &mut dyn SlamStage = match options.pose {
        PoseSource::Slam => &mut inline,
        PoseSource::Truth => &mut fixed,
    };
    let mut graph = InlineClosure::new(ClosureSettings::of(&loop_settings));
    let closure: &mut dyn ClosureStage =
        if options.pose == PoseSource::Slam && loop_settings.graph.enabled {
            &mut graph
        } else {
            &mut NoClosure
        };
    // Keyframes go through the robot's reconstruction stage, in lockstep.
    let mut reconstruction = InlineReconstruction::new(ReconConfig::default());
    let recorder = options
        .record
        .as_deref()
        .map(Recorder::create)
        .transpose()?;
    let mode = Mode::Autonomy(match options.strategy {
        Strategy::Left => proto::messages::Strategy::WallFollowLeft,
        Strategy::Right => proto::messages::Strategy::WallFollowRight,
        Strategy::Frontier => proto::messages::Strategy::Frontier,
        Strategy::Search => proto::messages::Strategy::Search,
    });
    // A line per explorer step on standard error, for looking into what it did.
    let trace = std::env::var_os("AGENT_EXPLORE_TRACE").is_some();
    let mut evaluation = 0.0;
    let (mut near, mut near_misses) = (false, 0u64);
    let mut collisions = crate::eval::Collisions::default();
    let mut path = Vec::new();
    let mut next_sample = 0.0;
    let mut pose_errors: Vec<(f64, f64)> = Vec::new();
    let mut corrections_seen = 0u64;
    let mut scans_seen = 0usize;
    let mut finished = false;
    let (robot, _ending) = robot_loop::run(
        &mut platform,
        Stages {
            stations: &NoStations,
            slam,
            closure,
            reconstruction: &mut reconstruction,
            recorder: recorder.as_ref().map(|r| r as &dyn RecordSink),
        },
        &loop_settings,
        &RunOptions {
            duration: Some(options.max_time),
            mode: Some(mode),
            ..RunOptions::default()
        },
        |step, event, robot, platform| {
            let now = step.time;
            let t = Instant::now();
            if let PlatformEvent::Sensor(SensorEvent::Laser(scan)) = event {
                let is_near = step.nearest_obstacle.unwrap_or(f64::INFINITY)
                    < footprint + settings.run.near_miss;
                if is_near && !near {
                    near_misses += 1;
                }
                near = is_near;
                scans_seen += 1;
                if scans_seen.is_multiple_of(4)
                    && let Some(truth) = platform.ground_truth()
                {
                    coverage.see(scan, truth.robot.to_pose2().compose(&mount), 2);
                }
            }
            // The simulator counts every physics step in contact.
            if collisions.update(platform.simulator().robot().collisions(), now) && trace {
                eprintln!(
                    "{now:7.1} s  COLLISION at {:?}, commanded {:?}, hold {:?}",
                    step.truth, step.commanded, step.hold
                );
            }
            let error = || {
                platform
                    .truth_in_map()
                    .map(|t| robot.map_pose().position().distance(t.position()))
            };
            if now >= next_sample {
                next_sample = now + 5.0;
                coverage.sample(now);
                pose_errors.extend(error().map(|e| (now, e)));
            }
            let corrections = robot.report().corrections;
            if corrections != corrections_seen {
                corrections_seen = corrections;
                if trace {
                    let graph = robot.report().graph.unwrap_or_default();
                    eprintln!(
                        "{now:7.1} s  CORRECTION {corrections} ({} closures): pose error now {:.3} m, {:.3} m at {:.0} s",
                        graph.closures,
                        error().unwrap_or(f64::NAN),
                        pose_errors.last().map_or(f64::NAN, |e| e.1),
                        pose_errors.last().map_or(f64::NAN, |e| e.0),
                    );
                }
            }
            evaluation += t.elapsed().as_secs_f64();
            if step.explorer_stepped
                && let Some(decision) = robot.last_decision()
            {
                path.push(step.estimate);
                if trace {
                    eprintln!(
                        "{now:7.1} s  pose {:6.2} {:6.2} {:6.1}°  {:?}  asked {:.2} {:.2}  waypoint {:?}  low {}{}",
                        step.estimate.x,
                        step.estimate.y,
                        step.estimate.theta.to_degrees(),
                        decision.activity,
                        decision.twist.linear,
                        decision.twist.angular,
                        decision.waypoint.map(|w| (
                            (w.x * 100.0).round() / 100.0,
                            (w.y * 100.0).round() / 100.0
                        )),
                        robot
                            .perception()
                            .low_near(step.estimate.position(), 1.0)
                            .len(),
                        decision
                            .event
                            .as_deref()
                            .map_or(String::new(), |e| format!("  {e}"))
                    );
                }
                if decision.activity == Activity::Finished {
                    finished = true;
                    return ControlFlow::Break(());
                }
            }
            if coverage.fraction() >= settings.run.stop_at_coverage {
                return ControlFlow::Break(());
            }
            ControlFlow::Continue(())
        },
    );
    if let Some(recorder) = recorder {
        recorder.finish()?;
    }
    let end = robot.report().seconds;
    coverage.sample(end);
    let final_truth = platform.truth_in_map().unwrap_or_default();
    let final_error = robot.map_pose().position().distance(final_truth.position());
    let map = robot
        .estimate()
        .map(|e| e.map.clone())
        .unwrap_or_else(|| OccupancyGrid::new(loop_settings.fastslam.resolution));
    let report = robot.report();
    let stats = robot.autonomy().stats();
    let perception = robot.perception();
    let (before, after, aligned) = report.icp_residuals;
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
        path_length_m: report.distance,
        collisions: collisions.count,
        contact_steps: platform.simulator().robot().collisions(),
        struck_while_still: platform.simulator().robot().struck(),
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
        keyframes: report.keyframes,
        keyframe_planes: report.keyframe_planes,
        icp_residual_before_m: (aligned > 0).then(|| before / aligned as f64),
        icp_residual_after_m: (aligned > 0).then(|| after / aligned as f64),
        explorer: stats,
        cpu_s: StageSeconds {
            simulator: platform.busy_seconds(),
            tracking: report.cpu.tracking,
            slam: report.cpu.slam,
            explorer: report.cpu.explorer,
            low_obstacles: perception.seconds().low_obstacles,
            victims: perception.seconds().victims,
            reconstruction: report.cpu.reconstruction,
            loop_closure: report
                .graph
                .map_or(0.0, |g| g.search_seconds + g.optimize_seconds),
            evaluation,
        },
        wall_s: started.elapsed().as_secs_f64(),
        coverage_over_time: coverage.samples.clone(),
        final_pose_error_m: final_error,
        // The end is a sample too: the largest is never below the final.
        max_pose_error_m: pose_errors.iter().map(|e| e.1).fold(final_error, f64::max),
        pose_error_over_time: pose_errors,
        loop_closures: report.graph.map_or(0, |g| g.closures),
        corrections: report.corrections,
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

/// What `agent explore` writes besides its headline figures.
#[derive(Clone, Debug, Default)]
pub struct Outputs {
    /// The report (JSON).
    pub report: Option<PathBuf>,
    /// Coverage against time (PNG), and the map with the path beside it (NAME-map.png).
    pub plot: Option<PathBuf>,
}

/// `agent explore`: runs, prints the headline figures, writes the report and plots.
pub fn command(options: &ExplorationOptions, outputs: &Outputs) -> Result<()> {
    let (report, plot) = (&outputs.report, &outputs.plot);
    let run = run(options)?;
    let r = &run.report;
    let time = |t: Option<f64>| t.map_or("not reached".to_string(), |t| format!("{t:.0} s"));
    println!(
        "{} {:?} seed {} ({} pose): coverage {:.1} % of {:.0} m² in {:.0} s (T90 {}, T99 {}), \
         path {:.1} m, {} collisions ({} times run into while still), {} near misses, \
         victims {} of {} ({} reported), \
         {} loop escapes, {} A* runs, {} keyframes ({} named planes, ICP residual {}), \
         {} loop closures in {} corrections, final pose error {:.3} m (largest {:.3} m){}; \
         {:.1} s wall ({:.1}× real time)",
        r.world,
        r.strategy,
        r.seed,
        r.pose,
        100.0 * r.coverage,
        r.reachable_area_m2,
        r.duration_s,
        time(r.t90_s),
        time(r.t99_s),
        r.path_length_m,
        r.collisions,
        r.struck_while_still,
        r.near_misses,
        r.victims_found,
        r.victims_total,
        r.victims_reported,
        r.loop_escapes,
        r.astar_runs,
        r.keyframes,
        r.keyframe_planes,
        match (r.icp_residual_before_m, r.icp_residual_after_m) {
            (Some(b), Some(a)) => format!("{:.1} → {:.1} mm", b * 1000.0, a * 1000.0),
            _ => "n/a".into(),
        },
        r.loop_closures,
        r.corrections,
        r.final_pose_error_m,
        r.max_pose_error_m,
        if r.finished { ", finished" } else { "" },
        r.wall_s,
        r.duration_s / r.wall_s.max(1e-9)
    );
    if let Some(path) = &report {
        let json = serde_json::to_string_pretty(r)?;
        crate::files::write(path, json)?;
    }
    if let Some(path) = &plot {
        coverage_plot(r)
            .save(path)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
        let stem = path
            .file_stem()
            .map_or("explore".into(), |s| s.to_string_lossy().to_string());
        let map_path = path.with_file_name(format!("{stem}-map.png"));
        crate::slam::picture::map_with_path(&run.map, &run.path)
            .save(&map_path)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", map_path.display()))?;
    }
    Ok(())
}
