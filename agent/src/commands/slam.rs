//! `agent slam`: runs tracking (and FastSLAM) over a recorded laser log and writes the
//! trajectory, one pose per scan, and the map.

use crate::geom::Pose2;
use crate::sense::carmen::{CarmenReader, CarmenRecord, LaserKind};
use crate::sense::imu_log::ImuLog;
use crate::slam::fastslam::{FastSlam, FastSlamConfig};
use crate::slam::graph::{GraphConfig, GraphStats, LoopClosing};
use crate::slam::grid::{LogOdds, OccupancyGrid};
use crate::track::{Tracker, TrackerConfig};
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::fmt;
use std::fs::File;
use std::io::{BufReader, Write};
use std::path::PathBuf;
use std::time::Instant;

/// The `[tracker]`, `[fastslam]` and `[graph]` sections of a SLAM configuration file.
#[derive(Clone, Debug, Default, serde::Deserialize, serde::Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SlamConfig {
    /// Scan matching.
    pub tracker: TrackerConfig,
    /// The particle filter.
    pub fastslam: FastSlamConfig,
    /// Loop closure and global optimisation.
    pub graph: GraphConfig,
}

impl SlamConfig {
    /// Reads a configuration file (TOML); errors name the file, line and key.
    pub fn load(path: &std::path::Path) -> Result<Self> {
        Ok(crate::config_file::load_toml(path)?)
    }
}

/// What to run and where to write it.
#[derive(Clone, Debug)]
pub struct SlamOptions {
    /// The CARMEN log.
    pub log: PathBuf,
    /// Only track (no particle filter, no loop closure): the map is drawn along the tracker's
    /// path.
    pub tracker_only: bool,
    /// Use the log's wheel odometry as the tracker's motion prior.
    pub odometry: bool,
    /// The scan matcher.
    pub tracker: crate::track::TrackerKind,
    /// Particles (FastSLAM).
    pub particles: usize,
    /// Worker threads (0: all cores).
    pub threads: usize,
    /// Go on past malformed log lines.
    pub skip_bad_lines: bool,
    /// Trajectory output.
    pub trajectory: PathBuf,
    /// Map output (map_server YAML; the PGM beside it), and a PNG with the path.
    pub map: Option<PathBuf>,
    /// Show a progress bar.
    pub progress: bool,
    /// Tracker and filter settings (the command-line flags override theirs).
    pub config: SlamConfig,
    /// Stop after this many scans (a slice of a long log).
    pub max_scans: Option<usize>,
    /// Start from this saved map (map_server YAML) instead of nothing.
    pub prior_map: Option<PathBuf>,
    /// Localise on the prior map without changing it.
    pub localize: bool,
    /// IMU log giving each scan's roll and pitch, for dropping tilted scans.
    pub imu: Option<PathBuf>,
    /// For a ROS 2 bag: the `sensor_msgs/msg/LaserScan` topic.
    pub scan_topic: String,
    /// For a ROS 2 bag: the `nav_msgs/msg/Odometry` topic, used as the tracker's motion prior.
    pub odom_topic: Option<String>,
    /// For a ROS 2 bag: the laser's mount on the robot, overriding `/tf_static`.
    pub laser_mount: Option<Pose2>,
}

impl SlamOptions {
    /// Options for `log` with everything else at its default: the trajectory to `trajectory`.
    pub fn new(log: PathBuf, trajectory: PathBuf) -> Self {
        Self {
            log,
            tracker_only: false,
            odometry: false,
            tracker: crate::track::TrackerKind::OgMbicp,
            particles: FastSlamConfig::default().particles,
            threads: 0,
            skip_bad_lines: false,
            trajectory,
            map: None,
            progress: false,
            config: SlamConfig::default(),
            max_scans: None,
            prior_map: None,
            localize: false,
            imu: None,
            scan_topic: "/scan".into(),
            odom_topic: None,
            laser_mount: None,
        }
    }
}

/// A ROS 2 bag's scans and odometry as log records; says where the laser's mount came from.
fn bag_records(options: &SlamOptions) -> Result<Vec<CarmenRecord>> {
    use crate::sense::ros2::{bag, laser_log};
    let bag = bag::read_bag(
        &options.log,
        &options.scan_topic,
        options.odom_topic.as_deref(),
    )?;
    anyhow::ensure!(
        !bag.scans.is_empty(),
        "{}: the topic {} holds no scans",
        options.log.display(),
        options.scan_topic
    );
    if let Some(damage) = &bag.damage {
        eprintln!(
            "warning: {}: the bag ends early, at {damage}; what came before is used",
            options.log.display()
        );
    }
    let log = laser_log::laser_log(&bag, options.laser_mount);
    if log.unusable > 0 {
        eprintln!(
            "warning: {}: {} scans on {} have no usable geometry (angle step or range window) and are left out",
            options.log.display(),
            log.unusable,
            options.scan_topic
        );
    }
    eprintln!(
        "{}: {} scans on {}, {} odometry messages, times from {}; laser mount ({:.3} m, {:.3} m, {:.1}°) from {}{}",
        options.log.display(),
        bag.scans.len(),
        options.scan_topic,
        bag.odometry.len(),
        log.clock,
        log.mount.x,
        log.mount.y,
        log.mount.theta.to_degrees(),
        log.mount_source,
        if log.upside_down {
            "; mounted upside down, sweep reversed"
        } else {
            ""
        }
    );
    Ok(log.records)
}

/// Figures of a run.
#[derive(Clone, Debug, PartialEq)]
pub struct SlamSummary {
    /// Scans processed.
    pub scans: usize,
    /// Scans whose match failed (pose from the motion prior).
    pub failed_matches: usize,
    /// Failed matches by reason (first word of the reason), most frequent first.
    pub failure_reasons: Vec<(String, usize)>,
    /// Malformed lines skipped.
    pub skipped_lines: usize,
    /// Seconds of data (last scan time − first).
    pub data_seconds: f64,
    /// Wall seconds.
    pub wall_seconds: f64,
    /// Particles (0 for tracker only).
    pub particles: usize,
    /// Filter updates.
    pub updates: usize,
    /// Resamplings.
    pub resamplings: usize,
    /// What loop closure did (None when it did not run).
    pub graph: Option<GraphStats>,
    /// Peak resident memory (bytes), where the system reports it.
    pub peak_memory: Option<u64>,
}

impl fmt::Display for SlamSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "scans              {} ({} failed matches)",
            self.scans, self.failed_matches
        )?;
        for (reason, count) in &self.failure_reasons {
            writeln!(f, "  {count:>6} × {reason}")?;
        }
        if self.skipped_lines > 0 {
            writeln!(f, "skipped lines      {}", self.skipped_lines)?;
        }
        writeln!(f, "data seconds       {:.1}", self.data_seconds)?;
        writeln!(
            f,
            "wall seconds       {:.2} ({:.1}× real time)",
            self.wall_seconds,
            self.data_seconds / self.wall_seconds.max(1e-9)
        )?;
        writeln!(
            f,
            "particles          {} ({} updates, {} resamplings)",
            self.particles, self.updates, self.resamplings
        )?;
        if let Some(g) = &self.graph {
            writeln!(
                f,
                "loop closure       {} nodes, {} submaps, {} closures kept of {} searches ({} dropped)",
                g.nodes, g.submaps, g.closures, g.searches, g.rejected
            )?;
            writeln!(
                f,
                "                   final pass: {} closures from {} searches",
                g.final_closures, g.final_searches
            )?;
            writeln!(
                f,
                "                   {:.1} s searching, {:.1} s in {} optimisations",
                g.search_seconds, g.optimize_seconds, g.optimizations
            )?;
        }
        match self.peak_memory {
            Some(bytes) => write!(f, "peak memory        {:.1} MB", bytes as f64 / 1e6),
            None => write!(f, "peak memory        not reported by this system"),
        }
    }
}

/// Tracked scans that may wait for the filter and the graph (a minute of Intel's log): the
/// tracker runs ahead while an optimisation or a wide search holds the mapping up.
const TRACKED_QUEUE: usize = 4096;

/// A laser record as the tracker mended it (deskewed where it could be), with what the tracker
/// made of it.
struct Tracked {
    laser: Box<crate::sense::carmen::LaserRecord>,
    update: crate::track::TrackUpdate,
}

/// Reads the log's laser records, tracks each, and hands them on in order; stops at
/// `--max-scans`, at the first bad record (its error returned), or when the receiver is gone.
fn track_log(
    records: impl Iterator<Item = Result<CarmenRecord>>,
    mut tracker: Tracker,
    mut imu: Option<ImuLog>,
    options: &SlamOptions,
    to_mapping: std::sync::mpsc::SyncSender<Tracked>,
) -> Result<()> {
    let mut last_odometry: Option<Pose2> = None;
    let mut sent = 0;
    for record in records {
        if options.max_scans.is_some_and(|n| sent >= n) {
            break;
        }
        let mut laser = match record? {
            CarmenRecord::Laser(l) if l.kind != LaserKind::Rear => l,
            CarmenRecord::Odometry(o) => {
                last_odometry = Some(o.pose);
                continue;
            }
            _ => continue,
        };
        let odometry = if laser.kind == LaserKind::Robot || laser.odometry != Pose2::default() {
            Some(laser.odometry)
        } else {
            last_odometry
        };
        let attitude = match imu.as_mut() {
            Some(imu) => imu.attitude_at(laser.scan.time)?,
            None => None,
        };
        let mut update = tracker.track(&laser.scan, laser.mount, odometry, attitude);
        // The filter and the graph take the scan as the motion found mends it.
        if let Some(deskewed) = update.deskewed.take() {
            laser.scan = deskewed;
        }
        if to_mapping.send(Tracked { laser, update }).is_err() {
            break;
        }
        sent += 1;
    }
    Ok(())
}

/// Runs the log through the tracker (and FastSLAM) and writes the outputs.
pub fn run(options: &SlamOptions) -> Result<SlamSummary> {
    let file = File::open(&options.log)
        .with_context(|| format!("cannot open the log {}", options.log.display()))?;
    let size = file.metadata().map(|m| m.len()).unwrap_or(0);
    let name = options.log.display().to_string();
    let progress = if options.progress {
        ProgressBar::new(size)
    } else {
        ProgressBar::hidden()
    };
    progress.set_style(
        ProgressStyle::with_template("{bar:40} {bytes}/{total_bytes} {msg} {elapsed_precise}")
            .expect("a valid progress template"),
    );
    let input = BufReader::new(progress.wrap_read(file));
    let mut reader = CarmenReader::new(input, &name).skip_bad_lines(options.skip_bad_lines);
    let bag = if crate::sense::ros2::bag::is_bag(&options.log) {
        Some(bag_records(options)?)
    } else {
        None
    };
    let records: Box<dyn Iterator<Item = Result<CarmenRecord>> + Send + '_> = match bag {
        Some(records) => Box::new(records.into_iter().map(Ok)),
        None => Box::new(reader.by_ref().map(|r| r.map_err(anyhow::Error::from))),
    };
    let tracker_config = TrackerConfig {
        // A bag's odometry topic is there to be used.
        use_odometry: options.odometry || options.odom_topic.is_some(),
        kind: options.tracker,
        ..options.config.tracker.clone()
    };
    let tracker = Tracker::new(tracker_config);
    let slam_config = FastSlamConfig {
        particles: options.particles.max(1),
        ..options.config.fastslam.clone()
    };
    anyhow::ensure!(
        !options.localize || options.prior_map.is_some(),
        "--localize needs a map to localise on (--prior-map M.yaml)"
    );
    let mut filter = if options.tracker_only {
        None
    } else if let Some(path) = &options.prior_map {
        let map = crate::sense::sim::world::read_map_server(path)?;
        anyhow::ensure!(
            map.origin.theta.abs() < 1e-9,
            "{}: a map origin turned by {} rad is not supported; the map must be axis-aligned",
            path.display(),
            map.origin.theta
        );
        let config = FastSlamConfig {
            update_map: !options.localize,
            resolution: map.resolution,
            ..slam_config.clone()
        };
        Some(FastSlam::with_map(
            config,
            OccupancyGrid::from_map_server(&map, 4.0),
        ))
    } else {
        Some(FastSlam::new(slam_config.clone()))
    };
    let mut loop_closing =
        (!options.tracker_only && !options.localize && options.config.graph.enabled)
            .then(|| LoopClosing::new(options.config.graph.clone()));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(options.threads)
        .build()
        .context("cannot start the worker threads")?;
    let started = Instant::now();
    let mut stamps: Vec<String> = Vec::new();
    let mut tracker_poses: Vec<Pose2> = Vec::new();
    let mut scans_for_map = Vec::new();
    let mut failed = 0;
    let mut reasons = std::collections::BTreeMap::new();
    let (mut first_time, mut last_time) = (None, 0.0);
    let imu = options.imu.as_deref().map(ImuLog::open).transpose()?;
    // The tracker runs on a thread of its own, ahead of the filter and the graph, which take
    // its output in order: nothing flows back to it, so the figures are those of one thread,
    // and on two cores the tracking no longer waits for the mapping.
    std::thread::scope(|scope| -> Result<()> {
        let (to_mapping, tracked) = std::sync::mpsc::sync_channel::<Tracked>(TRACKED_QUEUE);
        let tracking = scope.spawn(move || track_log(records, tracker, imu, options, to_mapping));
        for t in tracked {
            let Tracked { laser, update } = t;
            if let Err(e) = &update.outcome {
                failed += 1;
                *reasons.entry(e.kind().to_string()).or_insert(0usize) += 1;
            }
            first_time.get_or_insert(laser.scan.time);
            last_time = laser.scan.time;
            let index = stamps.len();
            stamps.push(laser.stamp.clone());
            tracker_poses.push(update.pose);
            if let Some(filter) = filter.as_mut() {
                pool.install(|| filter.process(index, &laser.scan, laser.mount, update.increment));
            }
            if let Some(graph) = loop_closing.as_mut() {
                pool.install(|| {
                    graph.process(
                        index,
                        &laser.scan,
                        laser.mount,
                        update.pose,
                        update.outcome.is_ok(),
                    )
                });
            }
            if options.map.is_some() && (filter.is_none() || loop_closing.is_some()) {
                scans_for_map.push((laser.scan, laser.mount));
            }
            if index.is_multiple_of(200) {
                progress.set_message(format!("{index} scans"));
            }
        }
        match tracking.join() {
            Ok(result) => result,
            Err(panic) => std::panic::resume_unwind(panic),
        }
    })?;
    progress.finish_and_clear();
    let poses = match (&mut loop_closing, &filter) {
        (Some(graph), _) => pool.install(|| graph.trajectory(&tracker_poses)),
        (None, Some(f)) => f.best_trajectory(&tracker_poses),
        (None, None) => tracker_poses.clone(),
    };
    let mut out = crate::files::AtomicFile::create(&options.trajectory)?;
    writeln!(out, "# timestamp x y theta (one line per scan)")?;
    for (stamp, p) in stamps.iter().zip(&poses) {
        writeln!(out, "{stamp} {:.6} {:.6} {:.6}", p.x, p.y, p.theta)?;
    }
    out.commit()?;
    if let Some(map_path) = &options.map {
        let grid = match (&filter, &loop_closing) {
            (Some(f), None) => f.best_map().clone(),
            _ => {
                let mut grid = OccupancyGrid::new(slam_config.resolution);
                let model = LogOdds::default();
                for ((scan, mount), pose) in scans_for_map.iter().zip(&poses) {
                    crate::slam::fastslam::integrate_scan(
                        &mut grid,
                        scan,
                        pose.compose(mount),
                        slam_config.max_range,
                        &model,
                    );
                }
                grid
            }
        };
        grid.write_map_server(map_path)
            .with_context(|| format!("cannot write the map {}", map_path.display()))?;
        crate::slam::picture::map_with_path(&grid, &poses)
            .save(map_path.with_extension("png"))
            .with_context(|| {
                format!("cannot write the map picture beside {}", map_path.display())
            })?;
    }
    Ok(SlamSummary {
        scans: stamps.len(),
        failed_matches: failed,
        failure_reasons: {
            let mut r: Vec<(String, usize)> = reasons.into_iter().collect();
            r.sort_by_key(|x| std::cmp::Reverse(x.1));
            r
        },
        skipped_lines: reader.skipped(),
        data_seconds: first_time.map_or(0.0, |t| last_time - t),
        wall_seconds: started.elapsed().as_secs_f64(),
        particles: filter.as_ref().map_or(0, |f| f.config().particles),
        updates: filter.as_ref().map_or(0, |f| f.updates()),
        resamplings: filter.as_ref().map_or(0, |f| f.resamplings()),
        graph: loop_closing.as_ref().map(LoopClosing::stats),
        peak_memory: crate::process::peak_memory(),
    })
}
