//! Loop closure on the robot: the pose graph (`slam::graph`) fed every tracked scan, on its own
//! thread so that its searches and optimisations never stall tracking. FastSLAM closes the loops
//! its particles happen to cover; the graph closes the ones they miss. When an optimisation with
//! new closures has moved the path, the stage hands out a [`Correction`]: every scan's corrected
//! pose and the map drawn again from the graph's node scans along them. The loop passes it to
//! the SLAM stage, which goes on from that map and pose, so the map, the keyframes and the
//! landmarks (placed along the SLAM path) all move with it.

use super::scan_poses::ScanPoses;
use super::settings::LoopSettings;
use super::stage_thread::StageThread;
use super::stages::StageStopped;
use crate::geom::Pose2;
use crate::sense::LaserScan;
use crate::slam::fastslam::integrate_scan;
use crate::slam::graph::{ClosureTrust, GraphConfig, GraphStats, LoopClosing};
use crate::slam::grid::{LogOdds, OccupancyGrid};
use std::sync::Arc;

/// A tracked scan for the graph.
#[derive(Clone, Debug)]
pub struct ClosureScan {
    /// Its index among all scans tracked.
    pub index: usize,
    /// The scan.
    pub scan: LaserScan,
    /// The laser's pose on the robot.
    pub mount: Pose2,
    /// The tracker's pose at it (its motion carries the robot between scans).
    pub tracker: Pose2,
    /// The robot's pose in the map at it, as SLAM has it: the chain the graph is built on, so
    /// that closures bend SLAM's path rather than the tracker's.
    pub chain: Pose2,
    /// The correction SLAM last went on from when it gave `chain` (its version; 0: none). Where
    /// it changes, the chain jumped by that correction rather than by the robot's motion.
    pub chain_correction: usize,
    /// Whether the tracker matched it (else its pose is the motion prior's guess).
    pub matched: bool,
}

/// What a loop closure changed.
#[derive(Clone, Debug)]
pub struct Correction {
    /// Its number: the first is 1.
    pub version: usize,
    /// The latest scan the graph had taken.
    pub index: usize,
    /// The tracker's pose at it.
    pub tracker: Pose2,
    /// How far the correction moves the robot's pose at it (m, rad).
    pub shift: (f64, f64),
    /// The corrected pose of every scan up to `index` that the graph took, by scan index.
    pub poses: ScanPoses,
    /// The map drawn from the graph's node scans at their corrected poses.
    pub map: OccupancyGrid,
    /// What the graph has done so far.
    pub stats: GraphStats,
}

/// A correction that moves the robot's pose less than this (m, rad) is not handed out: SLAM and
/// the graph agree, and going on from a map drawn again would only lose SLAM's detail.
pub const MIN_SHIFT: (f64, f64) = (0.1, 0.03);

/// What the stage is built from: the graph and how far it trusts a closure, and the map the
/// SLAM stage draws (its resolution and longest beam), which a correction's map must match.
#[derive(Clone, Debug)]
pub struct ClosureSettings {
    /// The pose graph.
    pub graph: GraphConfig,
    /// When a closure that disagrees with SLAM's path is taken.
    pub trust: ClosureTrust,
    /// Cell size of the maps drawn (m).
    pub resolution: f64,
    /// Longest beam drawn (m).
    pub max_range: f64,
}

impl ClosureSettings {
    /// Those of a loop's settings.
    pub fn of(settings: &LoopSettings) -> Self {
        Self {
            graph: settings.graph.clone(),
            trust: settings.closure_trust.clone(),
            resolution: settings.fastslam.resolution,
            max_range: settings.fastslam.max_range,
        }
    }
}

/// The stage itself: the graph, the chain's pose at every scan, and the node scans the map is
/// drawn from.
pub struct Closer {
    graph: LoopClosing,
    /// The chain as the graph takes it, by scan index: SLAM's path with the jumps that the
    /// graph's own corrections made in it taken out (see [`Closer::continuous_chain`]).
    tracker: ScanPoses,
    /// What turns SLAM's chain into the graph's since the latest correction SLAM took, and that
    /// correction's version.
    chain_offset: (Pose2, usize),
    /// The latest scan's tracker pose and chain as the graph took it.
    latest: Option<(Pose2, Pose2)>,
    node_scans: Vec<(usize, LaserScan, Pose2)>,
    resolution: f64,
    max_range: f64,
    log_odds: LogOdds,
    closures_corrected: usize,
    version: usize,
}

impl Closer {
    /// An empty graph.
    pub fn new(settings: ClosureSettings) -> Self {
        let ClosureSettings {
            graph,
            trust,
            resolution,
            max_range,
        } = settings;
        Self {
            graph: LoopClosing::new(graph).with_trust(trust),
            tracker: ScanPoses::new(),
            chain_offset: (Pose2::default(), 0),
            latest: None,
            node_scans: Vec::new(),
            resolution,
            max_range,
            log_odds: LogOdds::default(),
            closures_corrected: 0,
            version: 0,
        }
    }

    /// Takes one scan; a correction when an optimisation with closures new since the last one
    /// has moved the path.
    pub fn take(&mut self, s: ClosureScan) -> Option<Correction> {
        let before = self.graph.stats();
        let chain = self.continuous_chain(&s);
        self.latest = Some((s.tracker, chain));
        self.graph
            .process(s.index, &s.scan, s.mount, chain, s.matched);
        self.tracker.push(s.index, chain);
        let after = self.graph.stats();
        if after.nodes > before.nodes {
            self.node_scans.push((s.index, s.scan, s.mount));
        }
        if after.optimizations == before.optimizations || after.closures <= self.closures_corrected
        {
            return None;
        }
        self.closures_corrected = after.closures;
        // Every scan's chain, for the graph to bend: only while a correction is made.
        let scans: Vec<(usize, Pose2)> = self.tracker.iter().collect();
        let poses = self.graph.poses_at(&scans);
        let now = poses.last().copied().unwrap_or_default();
        let shift = (
            now.position().distance(s.chain.position()),
            crate::geom::normalize_angle(now.theta - s.chain.theta).abs(),
        );
        if shift.0 < MIN_SHIFT.0 && shift.1 < MIN_SHIFT.1 {
            return None;
        }
        self.version += 1;
        let mut map = OccupancyGrid::new(self.resolution);
        for (index, scan, mount) in &self.node_scans {
            // Scan indices are those of `tracker`, every one of them, from 0.
            if let Some(pose) = position_of(&scans, *index).map(|i| poses[i]) {
                integrate_scan(
                    &mut map,
                    scan,
                    pose.compose(mount),
                    self.max_range,
                    &self.log_odds,
                );
            }
        }
        let mut by_index = ScanPoses::new();
        for (&(index, _), pose) in scans.iter().zip(&poses) {
            by_index.push(index, *pose);
        }
        Some(Correction {
            version: self.version,
            index: s.index,
            tracker: s.tracker,
            shift,
            poses: by_index,
            map,
            stats: after,
        })
    }

    /// The chain at scan `s` as the graph takes it. Once SLAM goes on from a correction, its
    /// path jumps by it; the graph's nodes already stand where the correction put them, so
    /// taking that jump as motion would move the robot twice (a metre's correction would
    /// become a metre's error, which the next closures fight). Across the jump the graph's
    /// chain follows the tracker's motion instead, and SLAM's from there on, re-based.
    fn continuous_chain(&mut self, s: &ClosureScan) -> Pose2 {
        if s.chain_correction != self.chain_offset.1 {
            let offset = match self.latest {
                Some((tracker, chain)) => chain
                    .compose(&tracker.inverse().compose(&s.tracker))
                    .compose(&s.chain.inverse()),
                None => Pose2::default(),
            };
            self.chain_offset = (offset, s.chain_correction);
        }
        self.chain_offset.0.compose(&s.chain)
    }
}

/// Where scan `index` is among `scans` (in index order).
fn position_of(scans: &[(usize, Pose2)], index: usize) -> Option<usize> {
    scans.binary_search_by_key(&index, |t| t.0).ok()
}

/// The loop-closure stage as the loop sees it.
pub trait ClosureStage {
    /// Hands over a tracked scan.
    fn scan(&mut self, scan: ClosureScan) -> Result<(), StageStopped>;

    /// The corrections ready since the last call, oldest first.
    fn corrections(&mut self) -> Result<Vec<Arc<Correction>>, StageStopped>;

    /// Whether the stage wants the scans at all (the loop then copies each one for it).
    fn takes_scans(&self) -> bool {
        true
    }

    /// Whether the stage answers a scan at once (inline), so the loop takes a correction in the
    /// same step.
    fn answers_at_once(&self) -> bool {
        false
    }
}

/// No loop closure (mapping along external fixes, or `[graph] enabled = false`).
pub struct NoClosure;

impl ClosureStage for NoClosure {
    fn takes_scans(&self) -> bool {
        false
    }

    fn scan(&mut self, _scan: ClosureScan) -> Result<(), StageStopped> {
        Ok(())
    }

    fn corrections(&mut self) -> Result<Vec<Arc<Correction>>, StageStopped> {
        Ok(Vec::new())
    }
}

/// The stage run inline: every scan answered at once (lockstep runs).
pub struct InlineClosure {
    closer: Closer,
    ready: Vec<Arc<Correction>>,
}

impl InlineClosure {
    /// An empty graph.
    pub fn new(settings: ClosureSettings) -> Self {
        Self {
            closer: Closer::new(settings),
            ready: Vec::new(),
        }
    }
}

impl ClosureStage for InlineClosure {
    fn scan(&mut self, scan: ClosureScan) -> Result<(), StageStopped> {
        self.ready.extend(self.closer.take(scan).map(Arc::new));
        Ok(())
    }

    fn corrections(&mut self) -> Result<Vec<Arc<Correction>>, StageStopped> {
        Ok(std::mem::take(&mut self.ready))
    }

    fn answers_at_once(&self) -> bool {
        true
    }
}

const STOPPED: StageStopped = StageStopped("loop closure");

/// The stage on its own thread. Its queue is unbounded: a scan is a few kilobytes, and the graph
/// keeps up on average (it searches at every second node, a quarter metre apart), catching up
/// after an optimisation.
pub struct ClosureThread(StageThread<ClosureScan, Arc<Correction>>);

impl ClosureThread {
    /// Starts the thread.
    pub fn start(settings: ClosureSettings) -> Self {
        Self(StageThread::start(
            "loop closure",
            None,
            STOPPED,
            move || {
                // The searches run in parallel on all cores but one, as the filter's particles
                // do: the control loop and the link keep a core.
                let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(cores.saturating_sub(1).max(1))
                    .thread_name(|i| format!("loop closure search {i}"))
                    .build();
                let mut closer = Closer::new(settings);
                move |scan| match &pool {
                    Ok(pool) => pool.install(|| closer.take(scan)).map(Arc::new),
                    Err(_) => closer.take(scan).map(Arc::new),
                }
            },
        ))
    }
}

impl ClosureStage for ClosureThread {
    fn scan(&mut self, scan: ClosureScan) -> Result<(), StageStopped> {
        self.0.send(scan)
    }

    fn corrections(&mut self) -> Result<Vec<Arc<Correction>>, StageStopped> {
        self.0.results()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scan_at(index: usize, tracker: Pose2, chain: Pose2, chain_correction: usize) -> ClosureScan {
        ClosureScan {
            index,
            scan: LaserScan {
                time: index as f64 * 0.1,
                angle_min: 0.0,
                angle_increment: 0.1,
                range_min: 0.1,
                range_max: 30.0,
                time_increment: 0.0,
                ranges: vec![2.0; 10],
            },
            mount: Pose2::default(),
            tracker,
            chain,
            chain_correction,
            matched: true,
        }
    }

    #[test]
    fn the_graph_takes_a_correction_jump_in_slams_path_as_no_motion() {
        let mut closer = Closer::new(ClosureSettings {
            graph: GraphConfig::default(),
            trust: ClosureTrust::default(),
            resolution: 0.05,
            max_range: 15.0,
        });
        // The robot drives along x at 0.1 m a scan; SLAM agrees with the tracker, then, from
        // scan 5, goes on from a correction that put it 1 m to the left, turned by 0.1 rad.
        let jump = Pose2::new(0.0, 1.0, 0.1);
        for k in 0..10 {
            let tracker = Pose2::new(0.1 * k as f64, 0.0, 0.0);
            let (chain, version) = if k < 5 {
                (tracker, 0)
            } else {
                (jump.compose(&tracker), 1)
            };
            closer.take(scan_at(k, tracker, chain, version));
        }
        assert_eq!(closer.tracker.len(), 10);
        for (k, chain) in closer.tracker.iter() {
            let expected = Pose2::new(0.1 * k as f64, 0.0, 0.0);
            assert!(
                chain.position().distance(expected.position()) < 1e-9 && chain.theta.abs() < 1e-9,
                "scan {k}: the graph's chain is {chain:?}, not {expected:?}"
            );
        }
    }
}
