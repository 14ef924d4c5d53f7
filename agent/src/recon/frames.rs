//! RGB-D frame sets on disk, with the camera pose each frame is placed by:
//! - TUM RGB-D layout: `rgb.txt`, `depth.txt`, `groundtruth.txt` (poses interpolated to each
//!   depth frame's time), 16-bit depth PNGs; a folder with just one colour and one depth PNG
//!   is one frame at the origin.
//! - The simulator's recordings add `robot.txt`, `arm.txt` and `arm.toml`: frames are then
//!   placed as on the robot, by its pose and the arm's kinematics from the joint encoders, and
//!   `groundtruth.txt` (the true camera) with `surface/` and `surfaces.txt` is ground truth.
//! - slambook layout: `color_N.png`, `depth_N.pgm` (16-bit), `pose.txt` (`tx ty tz qx qy qz qw`
//!   per frame, camera to world).

use crate::geom::{Pose2, Pose3};
use crate::robot::arm::ArmGeometry;
use crate::sense::{CameraIntrinsics, LaserScan};
use anyhow::{Context, Result, anyhow, bail};
use glam::{DQuat, DVec3};
use std::fs;
use std::path::{Path, PathBuf};

/// How a frame folder is laid out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Layout {
    /// TUM RGB-D benchmark (and the simulator's recordings).
    Tum,
    /// gaoxiang12/slambook `joinMap` frames.
    Slambook,
}

/// What to read a frame set with.
#[derive(Clone, Debug)]
pub struct LoadOptions {
    /// Layout.
    pub layout: Layout,
    /// fx, fy, cx, cy (px): win over what the folder's `intrinsics.txt` says.
    pub intrinsics: Option<[f64; 4]>,
    /// Depth units per metre: win over what the folder says.
    pub depth_scale: Option<f64>,
    /// Read at most this many frames (evenly spread), if set.
    pub max_frames: Option<usize>,
    /// For the simulator's frames: the robot's x, y and heading from this SLAM trajectory
    /// (`timestamp x y theta`, as `agent slam --trajectory` writes it) instead of the true ones,
    /// as on the robot; fitted to `../truth.txt` by the rigid motion that fits best.
    pub robot_trajectory: Option<PathBuf>,
    /// For the simulator's frames: an error added to each frame's robot pose, drawn afresh per
    /// frame (standard deviations of x and y in metres, of the heading in radians), to see what
    /// ICP puts right; seeded, so runs repeat.
    pub robot_error: Option<(f64, f64)>,
    /// For the simulator's frames: give each frame the laser scan taken with it
    /// (`../laser.clf`), placed by the same robot pose.
    pub laser_scans: bool,
}

impl LoadOptions {
    /// Reading `layout` with what the folder says, every frame, as recorded.
    pub fn new(layout: Layout) -> Self {
        Self {
            layout,
            intrinsics: None,
            depth_scale: None,
            max_frames: None,
            robot_trajectory: None,
            robot_error: None,
            laser_scans: true,
        }
    }
}

/// One RGB-D frame and where it is placed.
#[derive(Clone, Debug)]
pub struct Frame {
    /// File name of its depth image, to name it in messages.
    pub name: String,
    /// Time (s).
    pub time: f64,
    /// Intrinsics.
    pub intrinsics: CameraIntrinsics,
    /// Depth (m), row-major, 0 = none.
    pub depth: Vec<f32>,
    /// Colour, row-major.
    pub rgb: Vec<[u8; 3]>,
    /// Camera optical frame in the world, as placed (before any refinement).
    pub camera: Pose3,
    /// The robot's base in the world, where frames come from a robot.
    pub robot: Option<Pose3>,
    /// Ground truth, where the simulator recorded it.
    pub truth: Option<FrameTruth>,
    /// The laser scan nearest the frame in time, and the laser's pose in the world then, placed
    /// by the frame's own robot pose (moved by the robot's motion between the two).
    pub laser: Option<(LaserScan, Pose2)>,
}

/// What the simulator knows of a frame.
#[derive(Clone, Debug)]
pub struct FrameTruth {
    /// The true camera pose.
    pub camera: Pose3,
    /// Per pixel: the surface it shows (0 = nothing).
    pub surfaces: Vec<u16>,
}

/// A surface of the simulated world: `n·p + d = 0`, and what it belongs to.
#[derive(Clone, Debug, PartialEq)]
pub struct TrueSurface {
    /// Unit normal.
    pub normal: DVec3,
    /// Offset d.
    pub d: f64,
    /// Owner as written (`floor`, `wall:3`, `ramp:0`, ...).
    pub owner: String,
}

/// A frame set.
#[derive(Clone, Debug)]
pub struct FrameSet {
    /// Frames in time order.
    pub frames: Vec<Frame>,
    /// The world's up direction, where known (a robot's IMU); otherwise found from the floor.
    pub up: Option<DVec3>,
    /// True surfaces by id, where the simulator wrote them.
    pub surfaces: Option<std::collections::HashMap<u16, TrueSurface>>,
    /// How frames are placed, in words.
    pub placement: String,
    /// The SLAM map's frame in the frames' world, where a SLAM trajectory places them.
    pub map_frame: Option<crate::geom::Pose2>,
}

/// Reads the frame set in `dir`.
pub fn load(dir: &Path, options: &LoadOptions) -> Result<FrameSet> {
    if !dir.is_dir() {
        bail!("{} is not a folder of RGB-D frames", dir.display());
    }
    let mut set = match options.layout {
        Layout::Tum => load_tum(dir, options)?,
        Layout::Slambook => load_slambook(dir, options)?,
    };
    if set.frames.is_empty() {
        bail!("{}: no frames", dir.display());
    }
    if let Some(max) = options.max_frames
        && max > 0
        && set.frames.len() > max
    {
        let n = set.frames.len();
        set.frames = (0..max).map(|i| set.frames[i * n / max].clone()).collect();
    }
    Ok(set)
}

fn read_text(path: &Path) -> Result<String> {
    fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))
}

/// Lines that are not comments or blank, with their line numbers.
fn data_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
}

fn numbers(line: &str, count: usize, path: &Path, number: usize) -> Result<Vec<f64>> {
    let values: Vec<f64> = line
        .split_whitespace()
        .take(count)
        .map(|t| {
            t.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| anyhow!("{}:{number}: '{t}' is not a number", path.display()))
        })
        .collect::<Result<_>>()?;
    if values.len() < count {
        bail!(
            "{}:{number}: expected {count} numbers, found {}",
            path.display(),
            values.len()
        );
    }
    Ok(values)
}

fn pose_from(values: &[f64], path: &Path, number: usize) -> Result<Pose3> {
    let q = DQuat::from_xyzw(values[3], values[4], values[5], values[6]);
    if (q.length() - 1.0).abs() > 0.01 {
        bail!(
            "{}:{number}: the rotation is not a unit quaternion (length {:.3})",
            path.display(),
            q.length()
        );
    }
    Ok(Pose3 {
        translation: DVec3::new(values[0], values[1], values[2]),
        rotation: q.normalize(),
    })
}

/// `timestamp value...` lines, sorted by time.
fn timed<T>(path: &Path, mut parse: impl FnMut(&str, usize) -> Result<T>) -> Result<Vec<(f64, T)>> {
    let text = read_text(path)?;
    let mut out = Vec::new();
    for (number, line) in data_lines(&text) {
        let (stamp, rest) = line.split_once(char::is_whitespace).unwrap_or((line, ""));
        let time: f64 = stamp
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite())
            .ok_or_else(|| anyhow!("{}:{number}: '{stamp}' is not a timestamp", path.display()))?;
        out.push((time, parse(rest.trim(), number)?));
    }
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(out)
}

/// The pose at `time`, interpolated between the two nearest (translation linearly, rotation
/// by slerp); None outside the poses' span by more than `slack` seconds.
fn pose_at(poses: &[(f64, Pose3)], time: f64, slack: f64) -> Option<Pose3> {
    let after = poses.partition_point(|(t, _)| *t < time);
    if after == 0 {
        return poses
            .first()
            .filter(|(t, _)| t - time <= slack)
            .map(|(_, p)| *p);
    }
    if after == poses.len() {
        return poses
            .last()
            .filter(|(t, _)| time - t <= slack)
            .map(|(_, p)| *p);
    }
    let (t0, a) = poses[after - 1];
    let (t1, b) = poses[after];
    let s = if t1 > t0 {
        (time - t0) / (t1 - t0)
    } else {
        0.0
    };
    Some(Pose3 {
        translation: a.translation.lerp(b.translation, s),
        rotation: a.rotation.slerp(b.rotation, s).normalize(),
    })
}

/// The entry nearest in time to `time`, if within `slack` seconds.
fn nearest<T>(list: &[(f64, T)], time: f64, slack: f64) -> Option<&T> {
    let i = list.partition_point(|(t, _)| *t < time);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter_map(|j| list.get(j))
        .filter(|(t, _)| (t - time).abs() <= slack)
        .min_by(|a, b| (a.0 - time).abs().total_cmp(&(b.0 - time).abs()))
        .map(|(_, v)| v)
}

fn read_rgb(path: &Path) -> Result<(u32, u32, Vec<[u8; 3]>)> {
    let image = image::open(path)
        .with_context(|| format!("cannot read the colour image {}", path.display()))?
        .to_rgb8();
    let (w, h) = image.dimensions();
    Ok((w, h, image.pixels().map(|p| p.0).collect()))
}

/// A 16-bit depth image in metres.
fn read_depth(path: &Path, scale: f64) -> Result<(u32, u32, Vec<f32>)> {
    let image = image::open(path)
        .with_context(|| format!("cannot read the depth image {}", path.display()))?;
    let image = match image {
        image::DynamicImage::ImageLuma16(i) => i,
        other => bail!(
            "{}: a depth image must be 16-bit grey, this one is {:?}",
            path.display(),
            other.color()
        ),
    };
    let (w, h) = image.dimensions();
    let depth = image
        .pixels()
        .map(|p| {
            if p.0[0] == 0 {
                0.0
            } else {
                (f64::from(p.0[0]) / scale) as f32
            }
        })
        .collect();
    Ok((w, h, depth))
}

fn intrinsics_for(options: &LoadOptions, w: u32, h: u32, source: &str) -> Result<CameraIntrinsics> {
    match options.intrinsics {
        Some([fx, fy, cx, cy]) => {
            if !(fx > 0.0 && fy > 0.0) {
                bail!("--intrinsics: the focal lengths must be positive");
            }
            Ok(CameraIntrinsics {
                width: w,
                height: h,
                fx,
                fy,
                cx,
                cy,
            })
        }
        None => {
            eprintln!(
                "{source}: no intrinsics given (--intrinsics fx,fy,cx,cy): using the Kinect's nominal ones"
            );
            Ok(CameraIntrinsics::kinect(w, h))
        }
    }
}

/// What a folder's `intrinsics.txt` says: the pinhole always, the image size and depth scale
/// where the form carries them.
#[derive(Clone, Copy, Debug, PartialEq)]
struct FileIntrinsics {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    size: Option<(u32, u32)>,
    depth_scale: Option<f64>,
}

/// Reads the common forms of an intrinsics file: `fx fy cx cy` (the most common), `fx fy cx cy
/// width height`, `fx fy cx cy width height depth_scale` (as the simulator writes it), or the
/// 3×3 camera matrix `fx 0 cx / 0 fy cy / 0 0 1` on one line or three.
fn read_intrinsics_file(path: &Path) -> Result<FileIntrinsics> {
    parse_intrinsics(&read_text(path)?, path)
}

fn parse_intrinsics(text: &str, path: &Path) -> Result<FileIntrinsics> {
    let mut values = Vec::new();
    for (number, line) in data_lines(text) {
        for token in line.split(|c: char| c.is_whitespace() || c == ',') {
            if token.is_empty() {
                continue;
            }
            let v = token
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| anyhow!("{}:{number}: '{token}' is not a number", path.display()))?;
            values.push(v);
        }
    }
    let size = |w: f64, h: f64| -> Result<(u32, u32)> {
        if w >= 1.0 && h >= 1.0 && w.fract() == 0.0 && h.fract() == 0.0 {
            Ok((w as u32, h as u32))
        } else {
            bail!(
                "{}: the image size {w}×{h} is not whole pixels",
                path.display()
            )
        }
    };
    let pinhole = |fx, fy, cx, cy| FileIntrinsics {
        fx,
        fy,
        cx,
        cy,
        size: None,
        depth_scale: None,
    };
    let k = match values[..] {
        [fx, fy, cx, cy] => pinhole(fx, fy, cx, cy),
        [fx, fy, cx, cy, w, h] => FileIntrinsics {
            size: Some(size(w, h)?),
            ..pinhole(fx, fy, cx, cy)
        },
        [fx, fy, cx, cy, w, h, scale] => FileIntrinsics {
            size: Some(size(w, h)?),
            depth_scale: Some(scale),
            ..pinhole(fx, fy, cx, cy)
        },
        [fx, s, cx, z0, fy, cy, z1, z2, one] => {
            if s != 0.0 || z0 != 0.0 || z1 != 0.0 || z2 != 0.0 || one != 1.0 {
                bail!(
                    "{}: a camera matrix must read fx 0 cx / 0 fy cy / 0 0 1",
                    path.display()
                );
            }
            pinhole(fx, fy, cx, cy)
        }
        _ => bail!(
            "{}: {} numbers: expected fx fy cx cy [width height [depth_scale]], or a 3×3 camera \
             matrix",
            path.display(),
            values.len()
        ),
    };
    if !(k.fx > 0.0 && k.fy > 0.0) {
        bail!("{}: the focal lengths must be positive", path.display());
    }
    if k.depth_scale.is_some_and(|s| s <= 0.0) {
        bail!("{}: the depth scale must be positive", path.display());
    }
    Ok(k)
}

/// The camera of a frame of `w`×`h` pixels: the user's `--intrinsics` win over the folder's
/// file, which wins over the Kinect's nominal ones (said on standard error).
fn camera_for(
    options: &LoadOptions,
    file: Option<&FileIntrinsics>,
    w: u32,
    h: u32,
    source: &str,
) -> Result<CameraIntrinsics> {
    match (options.intrinsics, file) {
        (None, Some(f)) => {
            let (width, height) = f.size.unwrap_or((w, h));
            Ok(CameraIntrinsics {
                width,
                height,
                fx: f.fx,
                fy: f.fy,
                cx: f.cx,
                cy: f.cy,
            })
        }
        _ => intrinsics_for(options, w, h, source),
    }
}

fn check_size(frame: &Frame, k: &CameraIntrinsics) -> Result<()> {
    if frame.depth.len() != k.pixel_count() || frame.rgb.len() != k.pixel_count() {
        bail!(
            "{}: colour and depth images differ in size, or differ from {}×{}",
            frame.name,
            k.width,
            k.height
        );
    }
    Ok(())
}

fn load_tum(dir: &Path, options: &LoadOptions) -> Result<FrameSet> {
    let rgb_index = dir.join("rgb.txt");
    if !rgb_index.exists() {
        return load_single_pair(dir, options);
    }
    let listed = |path: &Path| timed(path, |rest, _| Ok(PathBuf::from(rest)));
    let colours = listed(&rgb_index)?;
    let depths = listed(&dir.join("depth.txt"))?;
    let pose_lines = |path: &Path| {
        timed(path, |rest, number| {
            let v = numbers(rest, 7, path, number)?;
            pose_from(&v, path, number)
        })
    };
    let groundtruth = dir.join("groundtruth.txt");
    let cameras = if groundtruth.exists() {
        pose_lines(&groundtruth)?
    } else {
        Vec::new()
    };
    // What the user says wins: a file the flags cover entirely is not even read.
    let file_intrinsics = dir.join("intrinsics.txt");
    let covered = options.intrinsics.is_some() && options.depth_scale.is_some();
    let file = if file_intrinsics.exists() && !covered {
        Some(read_intrinsics_file(&file_intrinsics)?)
    } else {
        None
    };
    let scale = options
        .depth_scale
        .or(file.and_then(|f| f.depth_scale))
        .unwrap_or(crate::sense::tum::DEPTH_SCALE);
    // The simulator's robot layout: frames placed by the robot and the arm, as on the robot.
    let robot_file = dir.join("robot.txt");
    let arm_file = dir.join("arm.txt");
    let arm_config = dir.join("arm.toml");
    let robot_layout = robot_file.exists() && arm_file.exists() && arm_config.exists();
    // With a SLAM trajectory: its map frame in the world, from the first scan's true pose.
    let slam = match (&options.robot_trajectory, robot_layout) {
        (Some(path), true) => Some(slam_in_world(path, dir)?),
        (Some(_), false) => bail!(
            "{}: a robot trajectory places only the simulator's frames (robot.txt, arm.txt, arm.toml)",
            dir.display()
        ),
        _ => None,
    };
    let (robots, arms, arm) = if robot_layout {
        let arm: ArmGeometry = toml::from_str(&read_text(&arm_config)?)
            .with_context(|| format!("{} is not an arm description", arm_config.display()))?;
        let arms = timed(&arm_file, |rest, number| {
            let v = numbers(rest, 4, &arm_file, number)?;
            Ok([v[0], v[1], v[2], v[3]])
        })?;
        (pose_lines(&robot_file)?, arms, Some(arm))
    } else {
        (Vec::new(), Vec::new(), None)
    };
    let surface_index = dir.join("surface.txt");
    let surface_list = if robot_layout && surface_index.exists() {
        listed(&surface_index)?
    } else {
        Vec::new()
    };
    let surfaces = if robot_layout && dir.join("surfaces.txt").exists() {
        Some(read_surfaces(&dir.join("surfaces.txt"))?)
    } else {
        None
    };
    let scans = if robot_layout && options.laser_scans {
        read_scans(dir)?
    } else {
        Vec::new()
    };
    let mut frames = Vec::new();
    let mut rng = crate::rng::Rng::new(1, "robot pose error");
    for (time, depth_file) in &depths {
        let Some(colour_file) = nearest(&colours, *time, 0.02) else {
            continue;
        };
        let name = depth_file.display().to_string();
        let (w, h, depth) = read_depth(&dir.join(depth_file), scale)?;
        let (_, _, rgb) = read_rgb(&dir.join(colour_file))?;
        let k = camera_for(options, file.as_ref(), w, h, &dir.display().to_string())?;
        let true_camera = pose_at(&cameras, *time, 0.05);
        let mut laser = None;
        let (camera, robot, truth) = match &arm {
            Some(arm) => {
                let mut robot = *nearest(&robots, *time, 1e-3)
                    .ok_or_else(|| anyhow!("{name}: no robot pose in robot.txt at {time}"))?;
                if let Some((frame, trajectory)) = &slam {
                    // x, y and heading from SLAM; height, roll and pitch as the IMU and
                    // terrain give them.
                    let p = nearest(trajectory, *time, 0.1).ok_or_else(|| {
                        anyhow!("{name}: the SLAM trajectory has no pose near {time}")
                    })?;
                    let p = frame.compose(p);
                    let (roll, pitch, _) = robot.roll_pitch_yaw();
                    robot =
                        Pose3::from_xyz_rpy(p.x, p.y, robot.translation.z, roll, pitch, p.theta);
                }
                if let Some((metres, radians)) = options.robot_error {
                    let (roll, pitch, yaw) = robot.roll_pitch_yaw();
                    let t = robot.translation;
                    robot = Pose3::from_xyz_rpy(
                        t.x + rng.normal(metres),
                        t.y + rng.normal(metres),
                        t.z,
                        roll,
                        pitch,
                        yaw + rng.normal(radians),
                    );
                }
                let joints = *nearest(&arms, *time, 1e-3)
                    .ok_or_else(|| anyhow!("{name}: no arm reading in arm.txt at {time}"))?;
                let camera = robot.compose(&arm.camera_in_base(joints));
                let true_robot = nearest(&robots, *time, 1e-3).map(|r| r.to_pose2());
                laser = match (nearest(&scans, *time, SCAN_SLACK), true_robot) {
                    (Some((scan, mount, true_pose)), Some(true_robot)) => {
                        // The robot's true motion from the frame to the scan, from the frame's
                        // placed pose: the scan shares the frame's pose error.
                        let moved = true_robot.inverse().compose(true_pose);
                        let laser = robot.to_pose2().compose(&moved).compose(mount);
                        Some((scan.clone(), laser))
                    }
                    _ => None,
                };
                let truth = match (true_camera, nearest(&surface_list, *time, 1e-3)) {
                    (Some(c), Some(file)) => Some(FrameTruth {
                        camera: c,
                        surfaces: read_surface_ids(&dir.join(file))?,
                    }),
                    _ => None,
                };
                (camera, Some(robot), truth)
            }
            None => match true_camera {
                Some(c) => (c, None, None),
                None if cameras.is_empty() => (Pose3::IDENTITY, None, None),
                None => continue,
            },
        };
        let frame = Frame {
            name,
            time: *time,
            intrinsics: k,
            depth,
            rgb,
            camera,
            robot,
            truth,
            laser,
        };
        check_size(&frame, &k)?;
        frames.push(frame);
    }
    let placement = if slam.is_some() {
        "SLAM robot pose (x, y, heading) with the true height, roll and pitch ∘ arm kinematics from the joint encoders"
    } else if robot_layout {
        "robot pose (robot.txt) ∘ arm kinematics from the joint encoders (arm.txt, arm.toml)"
    } else if cameras.is_empty() {
        "no poses: every frame at the origin"
    } else {
        "camera poses of groundtruth.txt, interpolated to each depth frame"
    };
    Ok(FrameSet {
        frames,
        up: robot_layout.then_some(DVec3::Z),
        surfaces,
        placement: placement.to_string(),
        map_frame: slam.map(|(frame, _)| frame),
    })
}

/// A scan, the laser's mount, and the robot's true pose when it was taken.
pub(crate) type TimedScan = (LaserScan, Pose2, Pose2);

/// A scan this far (s) from a frame is not the one taken with it.
const SCAN_SLACK: f64 = 0.05;

/// The scans of the recording the frames folder belongs to (`../laser.clf`), each with the
/// laser's mount and the robot's true pose then (`../truth.txt`, one line per scan); none where
/// there is no log.
pub(crate) fn read_scans(dir: &Path) -> Result<Vec<(f64, TimedScan)>> {
    use crate::sense::carmen::{CarmenReader, CarmenRecord};
    let Some(parent) = dir.parent() else {
        return Ok(Vec::new());
    };
    let (log, truth_file) = (parent.join("laser.clf"), parent.join("truth.txt"));
    if !log.exists() || !truth_file.exists() {
        return Ok(Vec::new());
    }
    let truth = timed(&truth_file, |rest, number| {
        let v = numbers(rest, 3, &truth_file, number)?;
        Ok(Pose2::new(v[0], v[1], v[2]))
    })?;
    let file = fs::File::open(&log).with_context(|| format!("cannot read {}", log.display()))?;
    let mut out = Vec::new();
    for record in CarmenReader::new(std::io::BufReader::new(file), &log.display().to_string()) {
        if let CarmenRecord::Laser(l) = record?
            && l.kind != crate::sense::carmen::LaserKind::Rear
            && let Some(pose) = nearest(&truth, l.scan.time, 1e-3)
        {
            out.push((l.scan.time, (l.scan, l.mount, *pose)));
        }
    }
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(out)
}

/// A SLAM trajectory and its map frame in the world: the rigid motion that best fits the
/// trajectory to the true one of `../truth.txt` (least squares over the positions, as for the
/// absolute trajectory error), so that what remains is SLAM's own distortion.
fn slam_in_world(
    path: &Path,
    dir: &Path,
) -> Result<(crate::geom::Pose2, Vec<(f64, crate::geom::Pose2)>)> {
    use crate::geom::Pose2;
    use glam::DVec2;
    let planar = |file: &Path| {
        timed(file, |rest, number| {
            let v = numbers(rest, 3, file, number)?;
            Ok(Pose2::new(v[0], v[1], v[2]))
        })
    };
    let trajectory = planar(path)?;
    let truth_file = dir
        .parent()
        .map(|p| p.join("truth.txt"))
        .ok_or_else(|| anyhow!("{}: no folder above it for truth.txt", dir.display()))?;
    let truth = planar(&truth_file)?;
    let pairs: Vec<(DVec2, DVec2)> = truth
        .iter()
        .filter_map(|(t, b)| nearest(&trajectory, *t, 0.02).map(|a| (a.position(), b.position())))
        .collect();
    if pairs.len() < 2 {
        bail!(
            "{} and {} share fewer than two times",
            path.display(),
            truth_file.display()
        );
    }
    let n = pairs.len() as f64;
    let ca = pairs.iter().map(|(a, _)| *a).sum::<DVec2>() / n;
    let cb = pairs.iter().map(|(_, b)| *b).sum::<DVec2>() / n;
    let (mut cross, mut dot) = (0.0, 0.0);
    for (a, b) in &pairs {
        let (a, b) = (*a - ca, *b - cb);
        cross += a.perp_dot(b);
        dot += a.dot(b);
    }
    let angle = cross.atan2(dot);
    let t = cb - DVec2::from_angle(angle).rotate(ca);
    Ok((Pose2::new(t.x, t.y, angle), trajectory))
}

/// A folder with one colour and one depth PNG (depth's name says "depth"): one frame.
fn load_single_pair(dir: &Path, options: &LoadOptions) -> Result<FrameSet> {
    let mut pngs: Vec<PathBuf> = fs::read_dir(dir)
        .with_context(|| format!("cannot list {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")))
        .collect();
    pngs.sort();
    let is_depth = |p: &PathBuf| {
        p.file_name()
            .is_some_and(|n| n.to_string_lossy().to_lowercase().contains("depth"))
    };
    let depths: Vec<&PathBuf> = pngs.iter().filter(|p| is_depth(p)).collect();
    let colours: Vec<&PathBuf> = pngs.iter().filter(|p| !is_depth(p)).collect();
    if depths.len() != 1 || colours.len() != 1 {
        bail!(
            "{}: not a TUM folder (no rgb.txt), and not one colour PNG with one depth PNG \
             (found {} depth and {} other PNGs)",
            dir.display(),
            depths.len(),
            colours.len()
        );
    }
    let scale = options
        .depth_scale
        .unwrap_or(crate::sense::tum::DEPTH_SCALE);
    let (w, h, depth) = read_depth(depths[0], scale)?;
    let (_, _, rgb) = read_rgb(colours[0])?;
    let k = intrinsics_for(options, w, h, &dir.display().to_string())?;
    let frame = Frame {
        name: depths[0].display().to_string(),
        time: 0.0,
        intrinsics: k,
        depth,
        rgb,
        camera: Pose3::IDENTITY,
        robot: None,
        truth: None,
        laser: None,
    };
    check_size(&frame, &k)?;
    Ok(FrameSet {
        frames: vec![frame],
        up: None,
        surfaces: None,
        placement: "one frame, at the origin".to_string(),
        map_frame: None,
    })
}

fn load_slambook(dir: &Path, options: &LoadOptions) -> Result<FrameSet> {
    let pose_file = dir.join("pose.txt");
    let text = read_text(&pose_file)?;
    let scale = options.depth_scale.unwrap_or(1000.0);
    let mut frames = Vec::new();
    for (index, (number, line)) in data_lines(&text).enumerate() {
        let v = numbers(line, 7, &pose_file, number)?;
        let camera = pose_from(&v, &pose_file, number)?;
        let n = index + 1;
        let depth_path = dir.join(format!("depth_{n}.pgm"));
        let (w, h, depth) = read_depth(&depth_path, scale)?;
        let (_, _, rgb) = read_rgb(&dir.join(format!("color_{n}.png")))?;
        let k = intrinsics_for(options, w, h, &dir.display().to_string())?;
        let frame = Frame {
            name: depth_path.display().to_string(),
            time: index as f64,
            intrinsics: k,
            depth,
            rgb,
            camera,
            robot: None,
            truth: None,
            laser: None,
        };
        check_size(&frame, &k)?;
        frames.push(frame);
    }
    Ok(FrameSet {
        frames,
        up: None,
        surfaces: None,
        placement: "camera poses of pose.txt".to_string(),
        map_frame: None,
    })
}

fn read_surface_ids(path: &Path) -> Result<Vec<u16>> {
    let image = image::open(path)
        .with_context(|| format!("cannot read the surface image {}", path.display()))?;
    match image {
        image::DynamicImage::ImageLuma16(i) => Ok(i.into_raw()),
        _ => bail!("{}: surface ids must be a 16-bit grey PNG", path.display()),
    }
}

fn read_surfaces(path: &Path) -> Result<std::collections::HashMap<u16, TrueSurface>> {
    let text = read_text(path)?;
    let mut out = std::collections::HashMap::new();
    for (number, line) in data_lines(&text) {
        let mut parts = line.split_whitespace();
        let id: u16 = parts
            .next()
            .and_then(|t| t.parse().ok())
            .ok_or_else(|| anyhow!("{}:{number}: no surface id", path.display()))?;
        let owner = parts
            .next()
            .ok_or_else(|| anyhow!("{}:{number}: no owner", path.display()))?
            .to_string();
        let rest: Vec<&str> = parts.collect();
        let v = numbers(&rest.join(" "), 4, path, number)?;
        out.insert(
            id,
            TrueSurface {
                normal: DVec3::new(v[0], v[1], v[2]),
                d: v[3],
                owner,
            },
        );
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_common_forms_of_an_intrinsics_file_are_read_and_flags_win_over_them() {
        let path = Path::new("intrinsics.txt");
        let four = parse_intrinsics("# fx fy cx cy\n525 526 319.5 239.5\n", path).unwrap();
        assert_eq!(
            (four.fx, four.fy, four.cx, four.cy),
            (525.0, 526.0, 319.5, 239.5)
        );
        assert_eq!((four.size, four.depth_scale), (None, None));
        let seven = parse_intrinsics("525 525 320 240 640 480 5000", path).unwrap();
        assert_eq!(
            (seven.size, seven.depth_scale),
            (Some((640, 480)), Some(5000.0))
        );
        let six = parse_intrinsics("525,525,320,240,640,480", path).unwrap();
        assert_eq!(six.size, Some((640, 480)));
        let matrix = parse_intrinsics("525 0 320\n0 526 240\n0 0 1\n", path).unwrap();
        assert_eq!(
            (matrix.fx, matrix.fy, matrix.cx, matrix.cy),
            (525.0, 526.0, 320.0, 240.0)
        );
        for bad in [
            "525 525 320",
            "525 0 320 1 526 240 0 0 1",
            "-1 525 320 240",
            "a b c d",
        ] {
            let e = parse_intrinsics(bad, path).unwrap_err().to_string();
            assert!(e.contains("intrinsics.txt"), "{bad}: {e}");
        }
        // The flag wins over the file; the file over the nominal camera.
        let mut options = LoadOptions::new(Layout::Tum);
        let k = camera_for(&options, Some(&four), 640, 480, "here").unwrap();
        assert_eq!((k.fx, k.width, k.height), (525.0, 640, 480));
        options.intrinsics = Some([600.0, 601.0, 300.0, 200.0]);
        let k = camera_for(&options, Some(&seven), 640, 480, "here").unwrap();
        assert_eq!((k.fx, k.fy, k.cx, k.cy), (600.0, 601.0, 300.0, 200.0));
    }

    #[test]
    fn poses_are_interpolated_to_the_frame_and_not_made_up_beyond_the_poses() {
        let a = Pose3::from_xyz_rpy(0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let b = Pose3::from_xyz_rpy(2.0, 0.0, 0.0, 0.0, 0.0, 1.0);
        let poses = vec![(10.0, a), (12.0, b)];
        let mid = pose_at(&poses, 11.0, 0.05).unwrap();
        assert!((mid.translation.x - 1.0).abs() < 1e-12);
        assert!((mid.roll_pitch_yaw().2 - 0.5).abs() < 1e-9);
        assert!(pose_at(&poses, 12.5, 0.05).is_none());
        assert!(pose_at(&poses, 12.01, 0.05).is_some());
    }

    #[test]
    fn a_malformed_pose_line_is_named_with_its_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        fs::write(
            dir.path().join("pose.txt"),
            "0 0 0 0 0 0 1\n1 2 x 0 0 0 1\n",
        )
        .unwrap();
        let err = load(dir.path(), &LoadOptions::new(Layout::Slambook)).unwrap_err();
        // The first frame's images are missing: that is named first.
        assert!(format!("{err:#}").contains("depth_1.pgm"), "{err:#}");
        fs::write(dir.path().join("pose.txt"), "1 2 x 0 0 0 1\n").unwrap();
        let err = load(dir.path(), &LoadOptions::new(Layout::Slambook)).unwrap_err();
        let text = format!("{err:#}");
        assert!(
            text.contains("pose.txt:1") && text.contains("'x'"),
            "{text}"
        );
    }
}
