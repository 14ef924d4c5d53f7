//! The reconstruction stage of the live robot, on its own thread (a keyframe takes tens of
//! milliseconds to segment and align): keyframes go in placed by the robot's pose and the arm,
//! each is aligned by ICP to the keyframes before it, the floor and the SLAM map, and cut into
//! named planes. Out come the refined camera mount (so the keyframe follows later SLAM
//! corrections with its refinement kept) and the planes for the stations; when SLAM moves a
//! keyframe, its planes come out again where it now is.

use super::keyframes::camera_pose;
use super::stage_thread::StageThread;
use super::stages::{ReconstructionStage, StageStopped};
use crate::geom::{Pose2, Pose3};
use crate::recon::fuse::{FrameInput, KEPT_CLOUDS, ReconConfig, ReconKeyframe, Reconstruction};
use crate::recon::icp::Alignment;
use crate::recon::icp::SCAN_HEIGHTS;
use crate::recon::icp::ScanWalls;
use crate::sense::{LaserScan, RgbdFrame};
use glam::DVec3;
use proto::geometry::Point3;
use proto::messages::{Plane, PlaneLabel, PlaneSet};
use std::collections::HashMap;
use std::time::Instant;

/// A keyframe moved by SLAM this far (m) or this much (rad) has its planes sent again.
const MOVED: (f64, f64) = (0.01, 0.0035);

/// A keyframe for the stage.
pub struct KeyframeJob {
    /// Its id.
    pub id: u64,
    /// The frame.
    pub frame: RgbdFrame,
    /// The robot's pose in the map when it was taken.
    pub robot: Pose2,
    /// The camera on the robot, from the arm's encoders.
    pub camera_in_base: Pose3,
    /// The laser scan taken with it, and the laser's mount on the robot.
    pub scan: Option<(LaserScan, Pose2)>,
}

/// What the control loop hands the stage.
pub enum ToReconstruction {
    /// A new keyframe.
    Keyframe(Box<KeyframeJob>),
    /// SLAM's robot poses of the keyframes now.
    Moved(Vec<(u64, Pose2)>),
}

/// What the stage hands back.
#[derive(Debug)]
pub enum FromReconstruction {
    /// A new keyframe done.
    Refined {
        /// Its id.
        id: u64,
        /// The camera's pose on the robot that makes it fit.
        camera_in_base: Pose3,
        /// Its planes in the map.
        planes: PlaneSet,
        /// What ICP did.
        alignment: Option<Alignment>,
        /// Seconds it took.
        seconds: f64,
    },
    /// A keyframe's planes where SLAM has now put it.
    Planes(PlaneSet),
}

/// Adds keyframe `id`, taken by a robot standing at `robot` (map frame) with its camera at
/// `camera_in_base` and, where given, the laser scan taken with it (and the laser's mount), to
/// `reconstruction`, aligned by ICP to the floor, that scan and the keyframes before it.
pub fn add_robot_keyframe<'r>(
    reconstruction: &'r mut Reconstruction,
    id: u64,
    frame: &RgbdFrame,
    robot: Pose2,
    camera_in_base: Pose3,
    scan: Option<&(LaserScan, Pose2)>,
) -> &'r ReconKeyframe {
    let placed: Pose3 = camera_pose(robot, camera_in_base).into();
    let walls =
        scan.map(|(scan, mount)| ScanWalls::from_scan(scan, robot.compose(mount), SCAN_HEIGHTS));
    reconstruction.add(
        id,
        FrameInput {
            depth: &frame.depth,
            rgb: &frame.rgb,
            intrinsics: &frame.intrinsics,
            placed,
            scan: walls.as_ref(),
        },
        // The map's walls stay out: at 5 cm cells they pull a keyframe about a centimetre off
        // (measured on the simulator), more than the arm's errors; the scan taken with the
        // keyframe gives the walls without a grid.
        None,
        true,
    )
}

/// The stage itself (run by the thread, or inline in lockstep).
pub struct Reconstructor {
    reconstruction: Reconstruction,
    /// Per keyframe: the robot pose it is placed from and the refined mount.
    placed: HashMap<u64, (Pose2, Pose3)>,
}

fn base(robot: Pose2) -> Pose3 {
    Pose3::from_xyz_rpy(robot.x, robot.y, 0.0, 0.0, 0.0, robot.theta)
}

impl Reconstructor {
    /// A stage for a robot on its map's ground: up is +z and the floor is at z = 0.
    pub fn new(config: ReconConfig) -> Self {
        Self {
            reconstruction: Reconstruction::new(config, Some((DVec3::Z, 0.0))),
            placed: HashMap::new(),
        }
    }

    /// Takes one input; what it gives.
    pub fn take(&mut self, input: ToReconstruction) -> Vec<FromReconstruction> {
        match input {
            ToReconstruction::Keyframe(job) => {
                let t = Instant::now();
                let k = add_robot_keyframe(
                    &mut self.reconstruction,
                    job.id,
                    &job.frame,
                    job.robot,
                    job.camera_in_base,
                    job.scan.as_ref(),
                );
                let alignment = k.alignment.clone();
                let camera_in_base = base(job.robot).inverse().compose(&k.camera);
                self.placed.insert(job.id, (job.robot, camera_in_base));
                self.reconstruction.thin_clouds(KEPT_CLOUDS);
                vec![FromReconstruction::Refined {
                    id: job.id,
                    camera_in_base,
                    planes: self.plane_set(job.id),
                    alignment,
                    seconds: t.elapsed().as_secs_f64(),
                }]
            }
            ToReconstruction::Moved(poses) => {
                let mut out = Vec::new();
                for (id, robot) in poses {
                    let Some((was, mount)) = self.placed.get(&id).copied() else {
                        continue;
                    };
                    let moved = was.position().distance(robot.position()) > MOVED.0
                        || crate::geom::normalize_angle(was.theta - robot.theta).abs() > MOVED.1;
                    if !moved {
                        continue;
                    }
                    self.placed.insert(id, (robot, mount));
                    self.reconstruction
                        .move_keyframe(id, base(robot).compose(&mount));
                    out.push(FromReconstruction::Planes(self.plane_set(id)));
                }
                out
            }
        }
    }

    /// Keyframe `id`'s planes, in the map frame, for the stations.
    fn plane_set(&self, id: u64) -> PlaneSet {
        PlaneSet {
            keyframe: id,
            planes: self
                .reconstruction
                .keyframe_planes(id)
                .into_iter()
                .map(|(p, c)| Plane {
                    normal: p.normal.to_array(),
                    offset: p.offset,
                    outline: p
                        .hull
                        .iter()
                        .map(|q| Point3 {
                            x: q.x,
                            y: q.y,
                            z: q.z,
                        })
                        .collect(),
                    colour: p.colour,
                    points: p.pixels as u32,
                    label: c.label,
                    measure: match c.label {
                        PlaneLabel::Ramp => c.slope,
                        PlaneLabel::Step => c.step_height,
                        _ => None,
                    },
                })
                .collect(),
        }
    }
}

/// The stage has stopped (it panicked): keyframes go on unrefined.
const STOPPED: StageStopped = StageStopped("reconstruction");

/// The stage's thread, as the control loop sees it (keyframes are few: the queue is
/// unbounded).
pub struct ReconstructionThread(StageThread<ToReconstruction, FromReconstruction>);

impl ReconstructionThread {
    /// Starts the thread.
    pub fn start(config: ReconConfig) -> Self {
        Self(StageThread::start(
            "reconstruction",
            None,
            STOPPED,
            move || {
                let mut stage = Reconstructor::new(config);
                move |input| stage.take(input)
            },
        ))
    }
}

impl ReconstructionStage for ReconstructionThread {
    fn send(&mut self, input: ToReconstruction) -> Result<(), StageStopped> {
        self.0.send(input)
    }

    fn results(&mut self) -> Result<Vec<FromReconstruction>, StageStopped> {
        self.0.results()
    }
}

/// The stage run inline: each keyframe refined as it comes (lockstep runs).
pub struct InlineReconstruction {
    stage: Reconstructor,
    out: Vec<FromReconstruction>,
}

impl InlineReconstruction {
    /// A stage for a robot on its map's ground.
    pub fn new(config: ReconConfig) -> Self {
        Self {
            stage: Reconstructor::new(config),
            out: Vec::new(),
        }
    }
}

impl ReconstructionStage for InlineReconstruction {
    fn send(&mut self, input: ToReconstruction) -> Result<(), StageStopped> {
        let out = self.stage.take(input);
        self.out.extend(out);
        Ok(())
    }

    fn results(&mut self) -> Result<Vec<FromReconstruction>, StageStopped> {
        Ok(std::mem::take(&mut self.out))
    }
}
