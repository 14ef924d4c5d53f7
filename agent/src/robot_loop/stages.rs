//! How the loop talks to its slower stages. SLAM and reconstruction take tens of milliseconds a
//! step, so on the robot they run on their own threads and the loop takes what they have ready
//! at each step; in lockstep (`agent explore`, tests) they run inline, every input answered at
//! once; in replay they run inline but hand their answers over exactly when the recording says
//! the live loop took them. The loop is the same whichever runs behind these traits.

use super::closure::Correction;
use super::mapping::{Estimate, TrackedScan};
use super::reconstruction::{FromReconstruction, ToReconstruction};
use crate::geom::Pose2;
use crate::record::SlamTiming;
use crate::sense::PoseFix;
use std::sync::Arc;

/// A stage's thread has stopped (it panicked): the robot must not drive on what it gave.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the {0} stage has stopped")]
pub struct StageStopped(pub &'static str);

/// The SLAM stage as the loop sees it.
pub trait SlamStage {
    /// Hands over a tracked scan (its `increment` the tracker's motion since the previous
    /// scan); whether the stage took it (false: it is behind, and the motion waits for the next).
    fn scan(&mut self, scan: TrackedScan) -> Result<bool, StageStopped>;

    /// A keyframe was taken at scan `scan`, the tracker then at `tracker`: the stage places it
    /// from now on.
    fn keyframe(&mut self, id: u64, scan: usize, tracker: Pose2) -> Result<(), StageStopped>;

    /// Loop closure has corrected the path and the map: the stage goes on from them (one that
    /// localises by other means ignores it).
    fn relocate(&mut self, _correction: Arc<Correction>) -> Result<(), StageStopped> {
        Ok(())
    }

    /// A pose from an external localisation system (ignored by stages that localise the robot
    /// themselves).
    fn fix(&mut self, _fix: PoseFix) {}

    /// Whether the stage needs the loop's scan-matching tracker (false for one that maps along
    /// external fixes).
    fn needs_tracker(&self) -> bool {
        true
    }

    /// The estimates ready since the last call, oldest first.
    fn estimates(&mut self) -> Result<Vec<Estimate>, StageStopped>;

    /// The robot's path as the stage has it now, after every correction: (scan index, pose) of
    /// each scan it placed. A stage on a thread answers once it has taken what was queued.
    fn path(&mut self) -> Result<Vec<(usize, Pose2)>, StageStopped>;

    /// How the stage is timed, for the recording.
    fn timing(&self) -> SlamTiming;

    /// Whether the stage answers a scan at once (inline, in lockstep), so that the loop takes
    /// its estimate in the same step, rather than at a later one (a thread).
    fn answers_at_once(&self) -> bool {
        false
    }
}

/// The reconstruction stage as the loop sees it.
pub trait ReconstructionStage {
    /// Hands over an input.
    fn send(&mut self, input: ToReconstruction) -> Result<(), StageStopped>;

    /// What came out since the last call.
    fn results(&mut self) -> Result<Vec<FromReconstruction>, StageStopped>;
}

/// No reconstruction (replay, whose compared outputs do not depend on it): keyframes stay as
/// the robot placed them.
pub struct NoReconstruction;

impl ReconstructionStage for NoReconstruction {
    fn send(&mut self, _input: ToReconstruction) -> Result<(), StageStopped> {
        Ok(())
    }

    fn results(&mut self) -> Result<Vec<FromReconstruction>, StageStopped> {
        Ok(Vec::new())
    }
}
