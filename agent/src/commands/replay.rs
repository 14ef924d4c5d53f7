//! `agent replay`: runs the robot loop again on a recording's inputs (sensors, camera frames
//! and link events) and checks that it decides exactly what the recording says it decided:
//! every output of every kind, tracker poses, SLAM estimates taken, maps sent, motor commands,
//! arm aims, keyframes and where they were placed, what perception found. Also what a run ended
//! with, for `agent export`.

use crate::geom::Pose2;
use crate::mission::{Mission, MissionKeyframe};
use crate::platform::recording::{
    OutputLog, RecordingPlatform, ReplayClosure, ReplayMapping, ReplayStations,
};
use crate::record::{Record, SlamTiming};
use crate::robot_loop::closure::{ClosureSettings, ClosureStage, InlineClosure, NoClosure};
use crate::robot_loop::mapping::{FixedPoseMapping, InlineMapping};
use crate::robot_loop::stages::{NoReconstruction, SlamStage};
use crate::robot_loop::{self, Ending, LoopSettings, RunOptions, Stages};
use anyhow::{Result, bail};
use std::collections::HashMap;
use std::ops::ControlFlow;
use std::path::Path;

/// Outputs of one kind as recorded and as replayed.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Compared {
    /// What they are.
    pub kind: &'static str,
    /// How many were recorded.
    pub recorded: usize,
    /// How many the replay gave.
    pub replayed: usize,
    /// Of those both have, how many differ.
    pub differences: usize,
    /// Robot time of the first that differs or is missing on one side (s).
    pub first_difference: Option<f64>,
    /// Replayed past the end of a recording cut short (a crash): their records were lost with
    /// its last chunk, so they are not compared.
    pub past_cut: usize,
}

impl Compared {
    /// Whether the replay gave exactly the recorded outputs of this kind.
    pub fn identical(&self) -> bool {
        self.recorded + self.past_cut == self.replayed && self.differences == 0
    }
}

impl std::fmt::Display for Compared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:<18} {} recorded, {} replayed, {} identical",
            self.kind,
            self.recorded,
            self.replayed,
            self.recorded.min(self.replayed) - self.differences
        )?;
        if let Some(t) = self.first_difference {
            write!(f, " (first difference at {t:.3} s)")?;
        }
        if self.past_cut > 0 {
            write!(
                f,
                ", {} past the cut (lost with the last chunk)",
                self.past_cut
            )?;
        }
        Ok(())
    }
}

/// What a replay found.
#[derive(Clone, Debug, Default)]
pub struct ReplayReport {
    /// What was read from the recording.
    pub recording: String,
    /// Every kind of output, compared.
    pub outputs: Vec<Compared>,
}

impl ReplayReport {
    /// Whether the replay gave exactly the recorded outputs.
    pub fn identical(&self) -> bool {
        self.outputs.iter().all(Compared::identical)
    }

    /// The comparison of one kind of output (as [`Record::kind`] names it).
    pub fn of(&self, kind: &str) -> Compared {
        self.outputs
            .iter()
            .find(|c| c.kind == kind)
            .cloned()
            .unwrap_or_default()
    }
}

impl std::fmt::Display for ReplayReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.recording)?;
        for c in &self.outputs {
            write!(f, "\n{c}")?;
        }
        Ok(())
    }
}

/// Compares the outputs kind by kind, in order. Of a recording `cut` short, what the replay
/// gives beyond the recorded outputs of a kind is past the cut: an output is recorded when its
/// stage gives it, after inputs of later times, so the last chunk can take outputs with it
/// whose inputs were kept.
fn compare(recorded: &[(f64, Record)], replayed: &[(f64, Record)], cut: bool) -> Vec<Compared> {
    let mut kinds: Vec<&'static str> = Vec::new();
    for (_, r) in recorded.iter().chain(replayed) {
        if !kinds.contains(&r.kind()) {
            kinds.push(r.kind());
        }
    }
    kinds
        .into_iter()
        .map(|kind| {
            let a: Vec<&(f64, Record)> = recorded.iter().filter(|r| r.1.kind() == kind).collect();
            let b: Vec<&(f64, Record)> = replayed.iter().filter(|r| r.1.kind() == kind).collect();
            let differing: Vec<f64> = a
                .iter()
                .zip(&b)
                // The records themselves: their times went through the file's nanoseconds.
                .filter(|(x, y)| x.1 != y.1)
                .map(|(x, _)| x.0)
                .collect();
            let past_cut = if cut {
                b.len().saturating_sub(a.len())
            } else {
                0
            };
            let missing = match a.len().cmp(&b.len()) {
                std::cmp::Ordering::Less if cut => None,
                std::cmp::Ordering::Less => b.get(a.len()).map(|r| r.0),
                std::cmp::Ordering::Greater => a.get(b.len()).map(|r| r.0),
                std::cmp::Ordering::Equal => None,
            };
            Compared {
                kind,
                recorded: a.len(),
                replayed: b.len(),
                differences: differing.len(),
                first_difference: differing
                    .first()
                    .copied()
                    .into_iter()
                    .chain(missing)
                    .reduce(f64::min),
                past_cut,
            }
        })
        .collect()
}

/// Replays `path` with `settings` (those the recording was made with).
pub fn replay(path: &Path, settings: &LoopSettings) -> Result<ReplayReport> {
    rerun(path, settings, false).map(|(report, _)| report)
}

/// The SLAM stage a replay runs: timed as the recorded run's was.
enum ReplaySlam {
    Thread(ReplayMapping),
    Inline(InlineMapping),
    FixedPose(FixedPoseMapping),
}

impl ReplaySlam {
    fn stage(&mut self) -> &mut dyn SlamStage {
        match self {
            ReplaySlam::Thread(s) => s,
            ReplaySlam::Inline(s) => s,
            ReplaySlam::FixedPose(s) => s,
        }
    }

    /// The final map (None: it never updated), the path after every correction (scan index,
    /// pose) and each keyframe's robot pose.
    #[allow(clippy::type_complexity)]
    fn ended_with(
        &self,
    ) -> (
        Option<crate::slam::grid::OccupancyGrid>,
        Vec<(usize, Pose2)>,
        Vec<(u64, Pose2)>,
    ) {
        let mapper = match self {
            ReplaySlam::Thread(s) => &s.mapper,
            ReplaySlam::Inline(s) => &s.mapper,
            ReplaySlam::FixedPose(s) => {
                return (
                    (!s.trajectory().is_empty()).then(|| s.map().clone()),
                    s.trajectory().to_vec(),
                    s.keyframe_poses().to_vec(),
                );
            }
        };
        (
            (mapper.updates() > 0).then(|| mapper.map().clone()),
            mapper.trajectory(),
            mapper.keyframe_poses(),
        )
    }
}

/// Replays `path` with `settings`, and keeps what the run ended with; its every scan only when
/// `keep_scans` (a long run's scans are hundreds of megabytes).
pub fn rerun(
    path: &Path,
    settings: &LoopSettings,
    keep_scans: bool,
) -> Result<(ReplayReport, Mission)> {
    let mut platform = RecordingPlatform::open(path)?;
    let feed = platform.feed();
    let stations = ReplayStations(feed.clone());
    let outputs = OutputLog::default();
    let mut slam = match platform.slam_timing() {
        SlamTiming::Thread => {
            ReplaySlam::Thread(ReplayMapping::new(settings.fastslam.clone(), feed.clone()))
        }
        SlamTiming::Inline => ReplaySlam::Inline(InlineMapping::new(settings.fastslam.clone())),
        SlamTiming::FixedPose => ReplaySlam::FixedPose(FixedPoseMapping::new(&settings.fastslam)),
    };
    let graph = ClosureSettings::of(settings);
    let mut closure: Box<dyn ClosureStage> = match platform.slam_timing() {
        _ if !graph.graph.enabled => Box::new(NoClosure),
        SlamTiming::Thread => Box::new(ReplayClosure::new(graph, feed.clone())),
        SlamTiming::Inline => Box::new(InlineClosure::new(graph)),
        SlamTiming::FixedPose => Box::new(NoClosure),
    };
    let mut reconstruction = NoReconstruction;
    let options = RunOptions {
        mode: platform.mode(),
        keep_keyframes: true,
        keep_scans,
        ..RunOptions::default()
    };
    let (mut robot, ending) = robot_loop::run(
        &mut platform,
        Stages {
            stations: &stations,
            slam: slam.stage(),
            closure: closure.as_mut(),
            reconstruction: &mut reconstruction,
            recorder: Some(&outputs),
        },
        settings,
        &options,
        |_, _, _, _| ControlFlow::Continue(()),
    );
    if let Ending::PlatformFailed(why) = ending {
        bail!("{why}");
    }
    let extent = platform.extent().cloned().unwrap_or_default();
    let recorded = std::mem::take(&mut feed.borrow_mut().recorded);
    let report = ReplayReport {
        recording: extent.summary(),
        outputs: compare(&recorded, &outputs.0.borrow(), extent.damage.is_some()),
    };
    let (map, trajectory, placed) = slam.ended_with();
    let placed: HashMap<u64, Pose2> = placed.into_iter().collect();
    let scan_times = robot.scan_times().to_vec();
    let (start_time, end_time) = platform.span();
    let mission = Mission {
        map,
        trajectory: trajectory
            .into_iter()
            .filter_map(|(index, pose)| Some((*scan_times.get(index)?, pose)))
            .collect(),
        scans: robot.kept_scans(),
        landmarks: robot.stores().landmarks.landmarks().cloned().collect(),
        keyframes: robot
            .taken_keyframes()
            .into_iter()
            // A frame whose images do not match its size cannot be fused or shown.
            .filter(|k| k.frame.sizes_agree())
            .filter_map(|k| {
                Some(MissionKeyframe {
                    id: k.id,
                    robot: *placed.get(&k.id)?,
                    frame: k.frame,
                    camera_in_base: k.camera_in_base,
                    scan: k.scan,
                })
            })
            .collect(),
        start_time,
        end_time,
    };
    Ok((report, mission))
}
