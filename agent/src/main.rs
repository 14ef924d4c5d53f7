//! The agent's command line.

use agent::commands::sim::{SimRunOptions, record};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// `x,y,yaw` in metres, metres and degrees.
fn parse_mount(text: &str) -> Result<agent::geom::Pose2, String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let numbers: Result<Vec<f64>, _> = parts.iter().map(|p| p.parse::<f64>()).collect();
    match numbers {
        Ok(n) if n.len() == 3 && n.iter().all(|v| v.is_finite()) => Ok(agent::geom::Pose2 {
            x: n[0],
            y: n[1],
            theta: n[2].to_radians(),
        }),
        _ => Err(format!(
            "{text:?}: give x,y,yaw as three numbers (m, m, degrees), e.g. 0.2,0,0"
        )),
    }
}

/// A ROS 2 robot's topics as `serve --ros2`'s flags name them (over robot.toml's `[ros2]`).
#[derive(clap::Args, Debug)]
struct Ros2TopicFlags {
    /// With `--ros2`: the laser's topic (`sensor_msgs/LaserScan`) [default: robot.toml's
    /// `[ros2] scan`, else scan].
    #[arg(long)]
    scan: Option<String>,
    /// With `--ros2`: the wheel odometry's topic (`nav_msgs/Odometry`); `none` where the
    /// robot has none (the tracker then goes by the scans alone) [default: robot.toml's
    /// `[ros2] odom`, else odom].
    #[arg(long)]
    odom: Option<String>,
    /// With `--ros2`: the base's velocity command topic [default: robot.toml's
    /// `[ros2] cmd_vel`, else cmd_vel].
    #[arg(long)]
    cmd_vel: Option<String>,
    /// With `--ros2`: commands as `geometry_msgs/TwistStamped` (Jazzy's Nav2) rather than
    /// `Twist`.
    #[arg(long)]
    twist_stamped: bool,
    /// With `--ros2`: the IMU's topic (`sensor_msgs/Imu`) [default: robot.toml's
    /// `[ros2] imu`, else none].
    #[arg(long)]
    imu: Option<String>,
    /// With `--ros2`: the RGB-D camera's colour images (`sensor_msgs/Image`), `none` to
    /// leave it unread [default: robot.toml's `[ros2] color`, else
    /// camera/color/image_raw where the body has a camera].
    #[arg(long)]
    color: Option<String>,
    /// With `--ros2`: its depth images, registered to colour [default: robot.toml's
    /// `[ros2] depth`, else camera/aligned_depth_to_color/image_raw].
    #[arg(long)]
    depth: Option<String>,
    /// With `--ros2`: its intrinsics (`sensor_msgs/CameraInfo`) [default: robot.toml's
    /// `[ros2] camera_info`, else camera/color/camera_info].
    #[arg(long)]
    camera_info: Option<String>,
    /// With `--ros2`: the arm's joints (`sensor_msgs/JointState`), `none` to place frames by
    /// its rest pose [default: robot.toml's `[ros2] joint_states`, else joint_states where
    /// the body has an arm].
    #[arg(long)]
    joint_states: Option<String>,
}

#[derive(Parser)]
#[command(name = "agent", version, about = "The rescue robot's onboard program")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum TrackerChoice {
    /// Scan to a local grid of many earlier scans.
    OgMbicp,
    /// Scan to the previous scan.
    Mbicp,
}

/// Where a node is on the ROS 2 graph.
#[derive(clap::Args, Debug)]
struct Ros2Graph {
    /// The node's namespace (with `--ros2`): relative topics (scan, odom, cmd_vel) are in it.
    #[arg(long, default_value = "/")]
    namespace: String,
    /// The DDS domain (ROS_DOMAIN_ID; with `--ros2`).
    #[arg(long, default_value_t = 0)]
    domain_id: u16,
}

#[derive(Subcommand)]
enum Command {
    /// Make this robot's identity (key pair and certificate) in DIR; prints its fingerprint last.
    Keygen {
        /// The identity folder.
        dir: PathBuf,
        /// The name in the certificate.
        #[arg(long, default_value = "agent")]
        name: String,
    },
    /// Play a Hokuyo laser over SCIP 2.0 on TCP: the simulator's laser carried along a world's
    /// route, with the model's steps, range and rate, and a sensor clock of its own.
    LaserEmulator {
        /// A built-in world (maze, arena, lab, office, collapsed, large), a world TOML file, or a map_server YAML file.
        #[arg(long, default_value = "arena")]
        world: String,
        /// urg-04lx, utm-30lx, utm-30lx-ew, ust-10lx or ust-20lx.
        #[arg(long, default_value = "utm-30lx", value_parser = agent::sense::hokuyo::model::Model::parse)]
        model: agent::sense::hokuyo::model::Model,
        /// Address to listen on (Hokuyo's Ethernet port is 10940).
        #[arg(long, default_value = "127.0.0.1:10940")]
        listen: String,
        /// The sensor counter's reading at start (s).
        #[arg(long, default_value_t = 0.3)]
        clock_offset: f64,
        /// How fast the sensor's counter runs against the host's clock (ppm).
        #[arg(long, default_value_t = 50.0)]
        clock_drift_ppm: f64,
        /// Seed of the simulator's noise.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Also appear as a serial device (a pseudo-terminal, printed), as a USB sensor does.
        #[arg(long)]
        pty: bool,
    },
    /// Log a real laser for later: the robot loop's recording (MCAP, for `agent replay` and
    /// `agent export`) and/or a CARMEN log (for `agent slam`). Ctrl-C stops it; both files are
    /// closed whole.
    Record {
        /// tcp://HOST[:PORT] (Ethernet; port 10940 by default) or serial:/dev/ttyACM0 (USB).
        #[arg(long)]
        laser: agent::sense::hokuyo::driver::LaserAddress,
        /// The body the laser is on (`robot.toml`); a laser carried by hand if left out.
        #[arg(long)]
        robot: Option<PathBuf>,
        /// The loop's recording (MCAP).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Every scan as a CARMEN log.
        #[arg(long)]
        carmen: Option<PathBuf>,
        /// Stop after this many seconds (default: until Ctrl-C).
        #[arg(long)]
        duration: Option<f64>,
    },
    /// Ask a Hokuyo laser who it is (VV, PP, II) and read its clock (TM), in words.
    LaserInfo {
        /// tcp://HOST[:PORT] (Ethernet; port 10940 by default) or serial:/dev/ttyACM0 (USB).
        #[arg(long)]
        laser: agent::sense::hokuyo::driver::LaserAddress,
    },
    /// Run the robot live and serve it to authorised stations over QUIC: on a simulated world
    /// (its laser over SCIP 2.0 with `--scip-laser`), or on a real laser (`--laser`), which
    /// maps with no base.
    Serve {
        /// A built-in world (maze, arena, lab, office, collapsed, large), a world TOML file, or a map_server YAML file.
        #[arg(long, default_value = "arena")]
        world: String,
        /// A real Hokuyo laser instead of the simulator: tcp://HOST[:PORT] (Ethernet) or
        /// serial:/dev/ttyACM0 (USB). With no `--robot`, a laser carried by hand: map only.
        #[arg(long, conflicts_with_all = ["config", "seed"])]
        laser: Option<agent::sense::hokuyo::driver::LaserAddress>,
        /// The body the laser (or the ROS 2 robot) is (`robot.toml`, as `agent robot-config`
        /// prints it).
        #[arg(long)]
        robot: Option<PathBuf>,
        /// A ROS 2 robot instead of the simulator, over DDS (no ROS installation needed): its
        /// scans and odometry in, velocity commands out on cmd_vel. With no `--robot`, a small
        /// base with its laser at base_link.
        #[arg(long, conflicts_with_all = ["laser", "scip_laser", "config", "seed"])]
        ros2: bool,
        #[command(flatten)]
        graph: Ros2Graph,
        #[command(flatten)]
        topics: Box<Ros2TopicFlags>,
        /// The simulated robot, its laser played as this Hokuyo model (urg-04lx, utm-30lx,
        /// utm-30lx-ew, ust-10lx, ust-20lx) over SCIP 2.0 on loopback and read back by the real driver: the loop drives
        /// a robot whose laser comes through the driver, clock estimate and all.
        #[arg(long, conflicts_with = "laser", value_parser = agent::sense::hokuyo::model::Model::parse)]
        scip_laser: Option<agent::sense::hokuyo::model::Model>,
        /// Address to listen on.
        #[arg(long, default_value = "127.0.0.1:7447")]
        listen: std::net::SocketAddr,
        /// The robot's identity folder (`agent keygen DIR`).
        #[arg(long)]
        identity: PathBuf,
        /// Authorised stations: one certificate fingerprint per line.
        #[arg(long)]
        authorized: PathBuf,
        /// Stop after this many seconds (default: run until interrupted).
        #[arg(long)]
        duration: Option<f64>,
        /// Seed of the simulator's noise.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Robot and sensor configuration (TOML, as for `agent sim`).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Arbiter, safety, tracker and publishing settings (TOML, sections `[arbiter]`,
        /// `[safety]`, `[tracker]`, `[live]`).
        #[arg(long)]
        settings: Option<PathBuf>,
        /// Record every sensor input, link event and output into this MCAP file.
        #[arg(long)]
        record: Option<PathBuf>,
        /// The simulator as fast as the machine goes, not at the wall clock's pace: hours of a
        /// mission in minutes, with stations attached (they see the robot's time).
        #[arg(long, conflicts_with_all = ["laser", "ros2", "scip_laser"])]
        lockstep: bool,
        /// Let the robot loose on its own from the start: search (to the unsearched place worth
        /// most, place after place), left or right (wall following with loop escape), or
        /// frontier.
        #[arg(long)]
        autonomy: Option<agent::explore::explorer::Strategy>,
        /// Print the process's memory, CPU by stage and the recording's size every this many
        /// robot seconds (for long missions).
        #[arg(long)]
        figures_every: Option<f64>,
    },
    /// Rerun the pipeline on a recording's sensors and commands and check it gives the recorded
    /// outputs; says how much of a damaged recording could be recovered.
    Replay {
        /// The recording (`agent serve --record`).
        recording: PathBuf,
        /// The settings it was recorded with (`agent serve --settings`).
        #[arg(long)]
        settings: Option<PathBuf>,
    },
    /// Write a run's hand-in files from its recording: the map as a GeoTIFF (RoboCup styling,
    /// path and numbered victims), the victim report (HTML or CSV, with images and map crops),
    /// the coloured cloud and its planes (PLY), the map (map_server), the trajectory, and an
    /// MCAP that Foxglove opens as it is.
    Export {
        /// The recording (`agent serve --record`).
        recording: PathBuf,
        /// The settings it was recorded with (`agent serve --settings`).
        #[arg(long)]
        settings: Option<PathBuf>,
        /// Every hand-in file into this folder (map.tif, victims.html, victims.csv, cloud.ply,
        /// map.yaml, trajectory.txt, foxglove.mcap).
        #[arg(long)]
        hand_in: Option<PathBuf>,
        /// The map as a GeoTIFF.
        #[arg(long)]
        geotiff: Option<PathBuf>,
        /// A victim report: REPORT.html or REPORT.csv (may be given twice); images go in
        /// REPORT_files/.
        #[arg(long)]
        victims: Vec<PathBuf>,
        /// The coloured cloud (PLY); its planes as a mesh beside it (`<stem>_planes.ply`).
        #[arg(long)]
        ply: Option<PathBuf>,
        /// Voxel size of the cloud (m).
        #[arg(long, default_value_t = 0.02)]
        voxel: f64,
        /// The map as map_server YAML (PGM beside it).
        #[arg(long)]
        map: Option<PathBuf>,
        /// The trajectory (`timestamp x y theta`, map frame).
        #[arg(long)]
        trajectory: Option<PathBuf>,
        /// The run for Foxglove (MCAP with Foxglove's well-known schemas).
        #[arg(long)]
        foxglove: Option<PathBuf>,
    },
    /// Explore a simulated world autonomously, in lockstep (faster than real time), and report
    /// how well it was covered.
    Explore {
        /// A built-in world (maze, arena, lab, office, collapsed, large), a world TOML file, or a map_server YAML file.
        #[arg(long, default_value = "arena")]
        world: String,
        /// search (to the unsearched place worth most, place after place), left or right (wall
        /// following with loop escape), or frontier (the baseline).
        #[arg(long, default_value = "left")]
        strategy: agent::explore::explorer::Strategy,
        /// Seed of the simulator's noise.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Simulated seconds at most.
        #[arg(long, default_value_t = 900.0)]
        max_time: f64,
        /// The pose the explorer uses: slam (tracker and FastSLAM) or truth.
        #[arg(long, default_value = "slam")]
        pose: agent::commands::explore::PoseSource,
        /// Write the report here (JSON).
        #[arg(long)]
        report: Option<PathBuf>,
        /// Draw coverage against time here (PNG), and the map with the path beside it
        /// (NAME-map.png).
        #[arg(long)]
        plot: Option<PathBuf>,
        /// Settings (TOML: [explorer.voronoi], [explorer.planner], [explorer.follower],
        /// [explorer.loops], [explorer.frontier], [explorer.drive], [explorer.explore], [tracker],
        /// [fastslam], [safety], [run]).
        #[arg(long)]
        settings: Option<PathBuf>,
        /// Robot and sensor configuration (TOML, as for `agent sim --config`).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Record the run (MCAP) as `agent serve --record` does, for `agent replay` and
        /// `agent export`.
        #[arg(long)]
        record: Option<PathBuf>,
    },
    /// Simulate the robot in a world and write its sensor logs with ground truth.
    Sim {
        /// A built-in world (maze, arena, lab, office, collapsed, large), a world TOML file, or a map_server YAML file.
        #[arg(long, default_value = "arena")]
        world: String,
        /// Simulated seconds.
        #[arg(long, default_value_t = 300.0)]
        duration: f64,
        /// Seed of all noise: the same seed gives identical files.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Robot and sensor configuration (TOML, sections [robot], [laser], ...).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Run at the pace of the wall clock instead of as fast as possible.
        #[arg(long)]
        realtime: bool,
        /// Seconds between RGB-D frames; 0 turns the camera off.
        #[arg(long)]
        rgbd_every: Option<f64>,
        /// Also write the laser and odometry as a ROS 2 bag (bag.mcap), with the beams' timing
        /// a CARMEN log cannot carry.
        #[arg(long)]
        ros2_bag: bool,
    },
    /// The simulator as a ROS 2 robot, speaking DDS (no ROS installation needed): publishes
    /// the laser on `scan` and odometry on `odom`, and obeys `cmd_vel` (a command older than
    /// `--command-timeout` stops it), so the agent or anyone's ROS 2 software can be tried on it.
    SimRobot {
        /// Speak ROS 2 (the only way it speaks today; said so that the command reads as what
        /// it does).
        #[arg(long, required = true)]
        ros2: bool,
        /// A built-in world (maze, arena, lab, office, collapsed, large), a world TOML file, or a map_server YAML file.
        #[arg(long, default_value = "arena")]
        world: String,
        /// Seed of the simulator's noise.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Robot and sensor configuration (TOML, as for `agent sim`).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Stop after this many seconds (default: run until interrupted).
        #[arg(long)]
        duration: Option<f64>,
        #[command(flatten)]
        graph: Ros2Graph,
        /// A cmd_vel older than this many seconds stops the base.
        #[arg(long, default_value_t = 0.5)]
        command_timeout: f64,
        /// Publish the arm's RGB-D camera too, a frame every this many seconds (colour rgb8,
        /// depth 16UC1 in mm, camera info, the arm's joint states), and obey the arm's
        /// trajectory commands; rendering costs CPU (default: no camera).
        #[arg(long)]
        camera_every: Option<f64>,
    },
    /// Print the simulator's default robot and sensor configuration (TOML): a starting point for
    /// `agent sim --config`.
    SimConfig,
    /// Print the simulated robot's description (TOML, documented): a starting point for a real
    /// robot's `robot.toml`.
    RobotConfig,
    /// Track and map a recorded laser log (CARMEN) or ROS 2 bag: encoder-free by default.
    Slam {
        /// The log: a CARMEN file, or a ROS 2 bag (its folder with metadata.yaml, or one of
        /// its .mcap or .db3 files).
        log: PathBuf,
        /// Only the scan-matching tracker, no particle filter, no loop closure.
        #[arg(long)]
        tracker_only: bool,
        /// FastSLAM alone: no loop closure by the pose graph.
        #[arg(long)]
        no_loop_closure: bool,
        /// Use the log's wheel odometry as the tracker's motion prior.
        #[arg(long)]
        odometry: bool,
        /// The scan matcher: og-mbicp (scan to local grid) or mbicp (scan to scan).
        #[arg(long, value_enum, default_value = "og-mbicp")]
        tracker: TrackerChoice,
        /// Particles.
        #[arg(long, default_value_t = 30)]
        particles: usize,
        /// Worker threads (0: one per core).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Go on past malformed lines, counting them.
        #[arg(long)]
        skip_bad_lines: bool,
        /// Trajectory output: `timestamp x y theta`, one line per scan.
        #[arg(long)]
        trajectory: PathBuf,
        /// Map output (ROS map_server YAML; PGM and a PNG with the path beside it).
        #[arg(long)]
        map: Option<PathBuf>,
        /// Tracker, filter and loop-closure settings (TOML, sections [tracker], [fastslam] and
        /// [graph]).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Stop after this many scans.
        #[arg(long)]
        max_scans: Option<usize>,
        /// Start from a saved map (map_server YAML, e.g. an earlier run's --map).
        #[arg(long)]
        prior_map: Option<PathBuf>,
        /// Localise on the prior map and never change it.
        #[arg(long, requires = "prior_map")]
        localize: bool,
        /// IMU log (`timestamp roll pitch yaw_rate`, the simulator's `imu.txt`): scans taken
        /// tilted beyond `[tracker] tilt_limit` are dropped.
        #[arg(long)]
        imu: Option<PathBuf>,
        /// A ROS 2 bag (its folder, or one .mcap or .db3 file; CDR): its
        /// `sensor_msgs/msg/LaserScan` topic.
        #[arg(long, default_value = "/scan")]
        scan_topic: String,
        /// A ROS 2 bag: its `nav_msgs/msg/Odometry` topic, used as the tracker's motion prior.
        #[arg(long)]
        odom_topic: Option<String>,
        /// A ROS 2 bag: the laser's mount on the robot `x,y,yaw` (m, m, degrees), where the
        /// bag's `/tf_static` does not give it; a leading minus is the number's (`-0.03,0,0`).
        #[arg(long, value_parser = parse_mount, allow_hyphen_values = true)]
        laser_mount: Option<agent::geom::Pose2>,
    },
    /// Fuse RGB-D frames with their poses into a coloured cloud (PLY) and named planes (JSON):
    /// ICP against overlapping frames and the floor, planar segmentation, labels with gravity.
    /// The simulator's frames (`agent sim --out D`, then `--frames D/rgbd`) are placed by the
    /// robot's pose and the arm's encoders and scored against ground truth.
    Recon {
        /// The folder of frames.
        #[arg(long)]
        frames: PathBuf,
        /// Its layout.
        #[arg(long, value_enum, default_value = "tum")]
        format: agent::recon::frames::Layout,
        /// Camera intrinsics fx,fy,cx,cy (px); they win over the folder's `intrinsics.txt` (read
        /// as `fx fy cx cy`, `fx fy cx cy width height [depth_scale]` or a 3×3 camera matrix).
        #[arg(long, value_delimiter = ',', num_args = 1)]
        intrinsics: Option<Vec<f64>>,
        /// Depth units per metre (TUM: 5000, slambook: 1000); wins over what the folder says.
        #[arg(long)]
        depth_scale: Option<f64>,
        /// The coloured cloud (PLY); the planes go beside it as `<stem>_planes.ply`.
        #[arg(long)]
        ply: Option<PathBuf>,
        /// The planes (JSON list: normal, offset, hull, area_m2, label, ...).
        #[arg(long)]
        planes: Option<PathBuf>,
        /// The segmentation over each image (PNG; later frames as `<stem>-N.png`).
        #[arg(long)]
        png: Option<PathBuf>,
        /// Voxel size of the exported cloud (m).
        #[arg(long, default_value_t = 0.01)]
        voxel: f64,
        /// Use at most this many frames, evenly spread.
        #[arg(long)]
        max_frames: Option<usize>,
        /// Place frames by their poses only, without ICP.
        #[arg(long)]
        no_icp: bool,
        /// Simulated frames: take the robot's x, y and heading from this SLAM trajectory
        /// (`agent slam --trajectory`) instead of the true ones.
        #[arg(long)]
        robot_trajectory: Option<PathBuf>,
        /// A 2D laser map (map_server YAML, as `agent slam --map` writes it) whose walls ICP
        /// aligns the frames to.
        #[arg(long)]
        map: Option<PathBuf>,
        /// Simulated frames: align to the 2D map made from the recording's scans at their true
        /// poses (`../laser.clf`, `../truth.txt`), as a SLAM map without distortion.
        #[arg(long, conflicts_with = "map")]
        true_map: bool,
        /// Simulated frames: add an error to each frame's robot pose (σ of x and y in metres,
        /// σ of the heading in degrees), to see what ICP puts right.
        #[arg(long, value_delimiter = ',', num_args = 1)]
        robot_error: Option<Vec<f64>>,
        /// Simulated frames: leave out the laser scan taken with each frame (by default ICP
        /// aligns the frame's walls to it).
        #[arg(long)]
        no_scans: bool,
    },
    /// Score a trajectory: against benchmark relations, or a simulator's true trajectory.
    Eval {
        /// The trajectory (`timestamp x y theta`).
        #[arg(long)]
        trajectory: PathBuf,
        /// A `.relations` file of true relative motions.
        #[arg(long, required_unless_present = "truth")]
        relations: Option<PathBuf>,
        /// A true trajectory (the simulator's `truth.txt`).
        #[arg(long)]
        truth: Option<PathBuf>,
        /// A picture of the relation errors along the log (PNG).
        #[arg(long, requires = "relations")]
        plot: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Slam {
            log,
            tracker_only,
            no_loop_closure,
            odometry,
            tracker,
            particles,
            threads,
            skip_bad_lines,
            trajectory,
            map,
            config,
            max_scans,
            prior_map,
            localize,
            imu,
            scan_topic,
            odom_topic,
            laser_mount,
        } => {
            let mut config = match config {
                Some(path) => match agent::commands::slam::SlamConfig::load(&path) {
                    Ok(c) => c,
                    Err(e) => {
                        eprintln!("error: {e:#}");
                        return ExitCode::FAILURE;
                    }
                },
                None => agent::commands::slam::SlamConfig::default(),
            };
            if no_loop_closure {
                config.graph.enabled = false;
            }
            let options = agent::commands::slam::SlamOptions {
                config,
                max_scans,
                prior_map,
                localize,
                imu,
                log,
                tracker_only,
                odometry,
                tracker: match tracker {
                    TrackerChoice::OgMbicp => agent::track::TrackerKind::OgMbicp,
                    TrackerChoice::Mbicp => agent::track::TrackerKind::Mbicp,
                },
                particles,
                threads,
                skip_bad_lines,
                trajectory,
                map,
                progress: true,
                scan_topic,
                odom_topic,
                laser_mount,
            };
            match agent::commands::slam::run(&options) {
                Ok(summary) => {
                    use std::io::Write;
                    match writeln!(std::io::stdout().lock(), "{summary}") {
                        Ok(()) => ExitCode::SUCCESS,
                        Err(e) => {
                            eprintln!("error: cannot write the summary: {e}");
                            ExitCode::FAILURE
                        }
                    }
                }
                Err(e) => {
                    eprintln!("error: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Eval {
            trajectory,
            relations,
            truth,
            plot,
        } => report(agent::commands::eval::evaluate(
            &trajectory,
            relations.as_deref(),
            truth.as_deref(),
            plot.as_deref(),
        )),
        Command::Keygen { dir, name } => match proto::identity::Identity::create(&dir, &name) {
            Ok(id) => {
                println!("identity written to {}", dir.display());
                println!("{}", id.fingerprint());
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        },
        Command::Serve {
            world,
            laser,
            robot,
            ros2,
            graph,
            topics,
            scip_laser,
            listen,
            identity,
            authorized,
            duration,
            seed,
            config,
            settings,
            record,
            lockstep,
            autonomy,
            figures_every,
        } => report(agent::commands::serve::serve(
            &agent::commands::serve::ServeOptions {
                world,
                listen,
                identity,
                authorized,
                duration,
                seed,
                config,
                settings,
                record,
                laser,
                robot,
                scip_laser,
                ros2: ros2.then(|| agent::platform::ros2::Ros2Config {
                    namespace: graph.namespace,
                    domain_id: graph.domain_id,
                    topics: agent::platform::ros2::Ros2Topics::default(),
                }),
                ros2_names: agent::robot::Ros2Names {
                    scan: topics.scan,
                    odom: topics.odom,
                    cmd_vel: topics.cmd_vel,
                    twist_stamped: topics.twist_stamped.then_some(true),
                    imu: topics.imu,
                    color: topics.color,
                    depth: topics.depth,
                    camera_info: topics.camera_info,
                    joint_states: topics.joint_states,
                    ..agent::robot::Ros2Names::default()
                },
                lockstep,
                autonomy,
                figures_every,
            },
        )),
        Command::Export {
            recording,
            settings,
            hand_in,
            geotiff,
            victims,
            ply,
            voxel,
            map,
            trajectory,
            foxglove,
        } => {
            use agent::commands::export::{ExportOptions, run};
            let mut options = match &hand_in {
                Some(folder) => ExportOptions::hand_in(&recording, folder),
                None => ExportOptions {
                    recording: recording.clone(),
                    ..ExportOptions::default()
                },
            };
            options.settings = settings;
            options.voxel = voxel;
            options.geotiff = geotiff.or(options.geotiff);
            options.victims.extend(victims);
            options.ply = ply.or(options.ply);
            options.map = map.or(options.map);
            options.trajectory = trajectory.or(options.trajectory);
            options.foxglove = foxglove.or(options.foxglove);
            let nothing = options.geotiff.is_none()
                && options.victims.is_empty()
                && options.ply.is_none()
                && options.map.is_none()
                && options.trajectory.is_none()
                && options.foxglove.is_none();
            if nothing {
                eprintln!(
                    "error: nothing to export: give --hand-in DIR, or one of --geotiff, --victims, --ply, --map, --trajectory, --foxglove"
                );
                return ExitCode::FAILURE;
            }
            match run(&options) {
                Ok(summary) => {
                    println!("{summary}");
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Replay {
            recording,
            settings,
        } => {
            let run = || -> anyhow::Result<agent::commands::replay::ReplayReport> {
                let settings = match &settings {
                    Some(path) => agent::robot_loop::LoopSettings::load(path)?,
                    None => agent::robot_loop::LoopSettings::default(),
                };
                agent::commands::replay::replay(&recording, &settings)
            };
            match run() {
                Ok(r) => {
                    println!("{r}");
                    if r.identical() {
                        println!("replay           identical to the recording");
                        ExitCode::SUCCESS
                    } else {
                        println!("replay           DIFFERS from the recording");
                        ExitCode::FAILURE
                    }
                }
                Err(e) => {
                    eprintln!("error: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Recon {
            frames,
            format,
            intrinsics,
            depth_scale,
            ply,
            planes,
            png,
            voxel,
            max_frames,
            no_icp,
            robot_trajectory,
            map,
            true_map,
            robot_error,
            no_scans,
        } => {
            if robot_error.as_ref().is_some_and(|v| v.len() != 2) {
                eprintln!("error: --robot-error takes two numbers: metres,degrees");
                return ExitCode::FAILURE;
            }
            if intrinsics.as_ref().is_some_and(|v| v.len() != 4) {
                eprintln!("error: --intrinsics takes four numbers: fx,fy,cx,cy");
                return ExitCode::FAILURE;
            }
            let options = agent::commands::recon::ReconOptions {
                frames,
                load: agent::recon::frames::LoadOptions {
                    layout: format,
                    intrinsics: intrinsics.map(|v| [v[0], v[1], v[2], v[3]]),
                    depth_scale,
                    max_frames,
                    robot_trajectory,
                    robot_error: robot_error.map(|v| (v[0], v[1].to_radians())),
                    laser_scans: !no_scans,
                },
                ply,
                planes,
                png,
                voxel,
                no_icp,
                map,
                true_map,
            };
            match agent::commands::recon::run(&options) {
                Ok(summary) => {
                    print!("{summary}");
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::LaserEmulator {
            world,
            model,
            listen,
            clock_offset,
            clock_drift_ppm,
            seed,
            pty,
        } => report(agent::commands::laser::run_emulator(
            agent::commands::laser::EmulatorOptions {
                world,
                model,
                listen,
                clock_offset,
                clock_drift_ppm,
                seed,
                pty,
            },
        )),
        Command::LaserInfo { laser } => report(agent::commands::laser::laser_info(&laser)),
        Command::Record {
            laser,
            robot,
            out,
            carmen,
            duration,
        } => report(agent::commands::record::record(
            &agent::commands::record::RecordOptions {
                laser,
                robot,
                out,
                carmen,
                duration,
            },
        )),
        Command::RobotConfig => {
            let config = agent::sense::sim::SimConfig::default();
            print!(
                "{}",
                agent::robot::documented(&agent::platform::sim::describe(&config))
            );
            ExitCode::SUCCESS
        }
        Command::SimConfig => {
            print!("{}", agent::sense::sim::SimConfig::default().to_toml());
            ExitCode::SUCCESS
        }
        Command::Explore {
            world,
            strategy,
            seed,
            max_time,
            pose,
            report,
            plot,
            settings,
            config,
            record,
        } => crate::report((|| {
            use agent::commands::explore::{
                ExplorationOptions, ExplorationSettings, Outputs, command,
            };
            let settings = match &settings {
                Some(path) => ExplorationSettings::load(path)?,
                None => ExplorationSettings::default(),
            };
            command(
                &ExplorationOptions {
                    world,
                    strategy,
                    seed,
                    max_time,
                    pose,
                    sim_config: config,
                    settings,
                    record,
                },
                &Outputs { report, plot },
            )
        })()),
        Command::SimRobot {
            ros2: _,
            world,
            seed,
            config,
            duration,
            graph,
            command_timeout,
            camera_every,
        } => report(agent::commands::sim_robot::sim_robot(
            &agent::commands::sim_robot::SimRobotOptions {
                world,
                seed,
                config,
                duration,
                namespace: graph.namespace,
                domain_id: graph.domain_id,
                command_timeout,
                camera_every,
            },
        )),
        Command::Sim {
            world,
            duration,
            seed,
            out,
            config,
            realtime,
            rgbd_every,
            ros2_bag,
        } => {
            let options = SimRunOptions {
                world,
                config,
                duration,
                seed,
                out: out.clone(),
                realtime,
                rgbd_every,
                progress: true,
                ros2_bag,
            };
            match record(&options) {
                Ok(summary) => {
                    use std::io::Write;
                    let written = writeln!(
                        std::io::stdout().lock(),
                        "{summary}\noutput             {}",
                        out.display()
                    );
                    if let Err(e) = written {
                        eprintln!("error: cannot write the summary: {e}");
                        return ExitCode::FAILURE;
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
    }
}

/// A command's outcome as the exit code, its error (with its causes) said first.
fn report(outcome: anyhow::Result<()>) -> ExitCode {
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
