//! Global optimisation: loop closures found by correlative matching against submaps, in a pose
//! graph whose chain comes from the tracker. FastSLAM closes the loops its particles happen to
//! cover; this stage closes the ones they miss, as graph SLAM and Cartographer do, and corrects
//! the whole trajectory (keyframes and landmarks follow the nodes).
//!
//! Nodes are taken every `node_distance` / `node_angle` of tracked motion; consecutive nodes are
//! joined by the tracker's relative motion. Every `submap_nodes` nodes make a submap: the scans
//! between them drawn into a small grid in the frame of its first node (its anchor). A node is
//! searched for in the finished submaps near it; a match becomes an edge anchor → node.

pub mod pose_graph;

use crate::geom::Pose2;
use crate::sense::LaserScan;
use crate::slam::grid::{LogOdds, OccupancyGrid};
use crate::track::correlative::{self, LikelihoodField, Match, SearchWindow};
use crate::track::points::{ScanPoints, SurfaceBreaks};
use glam::{DMat3, DVec2, DVec3};
use pose_graph::{Edge, PoseGraph};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Loop-closure and optimisation parameters.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct GraphConfig {
    /// Run this stage at all.
    pub enabled: bool,
    /// A node after this much travel (m)…
    pub node_distance: f64,
    /// …or this much turning (rad).
    pub node_angle: f64,
    /// Nodes per submap.
    pub submap_nodes: usize,
    /// Grid resolution of the submaps (m).
    pub resolution: f64,
    /// Longest beam used in submaps and matching (m).
    pub max_range: f64,
    /// Blur of the submaps' walls for matching (m): the laser's noise plus the grid's.
    pub field_sigma: f64,
    /// Search for a closure at every n-th node.
    pub search_every: usize,
    /// Translation search half-width against a submap the trajectory is tied to (m)…
    pub search_linear: f64,
    /// …growing with the path travelled since it was last tied to it (its end, or a closure to
    /// it or a neighbour) (m/m), as the tracker's drift does…
    pub search_linear_per_metre: f64,
    /// …up to this (m).
    pub search_linear_max: f64,
    /// Rotation search half-width against a submap the trajectory is tied to (rad)…
    pub search_angular: f64,
    /// …growing with the path since it was last tied to it (rad/m)…
    pub search_angular_per_metre: f64,
    /// …up to this (rad).
    pub search_angular_max: f64,
    /// Least mean field value of a match that is taken as a closure.
    pub min_score: f64,
    /// Tracker increment noise: position per metre travelled (m/m)…
    pub odometry_sigma_per_metre: f64,
    /// …and per node (m).
    pub odometry_sigma_floor: f64,
    /// Tracker heading noise per radian turned (rad/rad; the tracker's turns in fast spins were
    /// measured 4–8 % short before trimming)…
    pub odometry_sigma_per_radian: f64,
    /// …per metre travelled (rad/m). The chain must be stiff in heading where the tracker is:
    /// 0.05 rad/m let a single ill-fitting closure bend a corridor by 45° (ACES), where the
    /// tracker alone drifts some 25° over 500 m…
    pub odometry_sigma_angle_per_metre: f64,
    /// …and per node (rad).
    pub odometry_sigma_angle_floor: f64,
    /// Extra position uncertainty of the chain for each scan the tracker failed to match (m):
    /// it then only guessed the motion…
    pub lost_sigma: f64,
    /// …and heading uncertainty (rad). Both widen the closure search as 3σ.
    pub lost_sigma_angle: f64,
    /// Largest rotation search half-width after such failures (rad).
    pub lost_search_angular_max: f64,
    /// Standard deviation of a closure's position in its best-constrained direction (m).
    pub closure_sigma: f64,
    /// Standard deviation of a closure's heading (rad).
    pub closure_sigma_angle: f64,
    /// Huber threshold on closures (standard deviations).
    pub huber: f64,
    /// A closure still this many standard deviations off after optimisation is dropped.
    pub reject_chi: f64,
    /// Once the log has been read, search again from every n-th node against every submap near
    /// it, earlier or later, with the optimised poses and the base windows (0: no final pass).
    /// The search while driving only looks back and must guess through the drift; once
    /// optimised the poses are close, so a small window finds what it missed: a place seen
    /// again before its submap was finished, a revisit its capped window could not reach
    /// before another closure pulled the trajectory in. Every node (1) rather than every 2nd:
    /// ACES 0.0665 -> 0.059 m, arena 0.151 -> 0.123 m, Intel unchanged, for 12 s more on Intel.
    pub final_search_every: usize,
    /// The final pass skips submaps that end fewer than this many nodes before the node or
    /// start fewer after it. A whole submap's length (30 nodes) left out the corridor where the
    /// tracker stalled or ran on past a stop, which only a closure to the submap just before
    /// can undo. Skipping none (0) ties nodes to the submap they are still beside, against a
    /// chain that is right there (arena 0.30 m), and 10 did so on a 30 s maze run (0.094 ->
    /// 0.108 m). 15 nodes (about 4 m), against 30: ACES 0.0594 -> 0.0589 m, arena 0.123 ->
    /// 0.094 m, lab 0.210 -> 0.201 m, maze 0.066 -> 0.069 m, Intel 0.0258 -> 0.0256 m.
    pub final_skip_nodes: usize,
    /// Optimise after this many new closures…
    pub optimize_after: usize,
    /// …once this many nodes have come since the last optimisation.
    pub optimize_every_nodes: usize,
}

impl Default for GraphConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            node_distance: 0.25,
            node_angle: 10f64.to_radians(),
            submap_nodes: 30,
            resolution: 0.05,
            max_range: 15.0,
            field_sigma: 0.05,
            search_every: 2,
            search_linear: 1.5,
            search_linear_per_metre: 0.05,
            search_linear_max: 8.0,
            search_angular: 15f64.to_radians(),
            search_angular_per_metre: 0.3f64.to_radians(),
            search_angular_max: 45f64.to_radians(),
            min_score: 0.62,
            odometry_sigma_per_metre: 0.03,
            odometry_sigma_floor: 0.005,
            odometry_sigma_per_radian: 0.05,
            odometry_sigma_angle_per_metre: 0.01,
            odometry_sigma_angle_floor: 0.002,
            lost_sigma: 0.1,
            lost_sigma_angle: 0.05,
            lost_search_angular_max: 90f64.to_radians(),
            closure_sigma: 0.03,
            closure_sigma_angle: 0.01,
            huber: 3.0,
            reject_chi: 10.0,
            final_search_every: 1,
            final_skip_nodes: 15,
            optimize_after: 5,
            optimize_every_nodes: 40,
        }
    }
}

/// How far a closure may disagree with the chain before it needs others to agree
/// (`[closure_trust]` of the robot's settings). The robot's chain is FastSLAM's path, which
/// drifts little: a closure that would move a node far from it is a surprise, more often a
/// like-looking place (a maze's corridors, an office's doors) than the chain's error, and a map
/// bent by a false closure is worse than a missed loop. The offline graph, whose chain is the
/// tracker's (10° and metres off before Intel's first loop), takes closures as found.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ClosureTrust {
    /// A closure that would move its node from where the chain has it by more than
    /// `trust_linear` + `trust_linear_per_metre` × the path since the chain was last tied to the
    /// submap (m), or turn it by more than `trust_angular` (rad), is a surprise, taken only once
    /// [`ClosureTrust::surprise_support`] others agree with it… FastSLAM's path is within a few
    /// centimetres of the truth in the arena; a closure 0.29 m off at a score of 0.71 there was
    /// false, and its correction moved the robot 0.13 m the wrong way.
    pub trust_linear: f64,
    /// …(m/m)…
    pub trust_linear_per_metre: f64,
    /// …(rad).
    pub trust_angular: f64,
    /// Least score of a surprising closure: on a maze run the false ones scored 0.62–0.67, the
    /// revisits about it 0.89–0.97.
    pub surprise_min_score: f64,
    /// Surprising closures from other nodes that must agree with one (the relative pose their
    /// matches give the two nodes is the chain's) before all of them are taken (0: take every
    /// closure as found).
    pub surprise_support: usize,
    /// A surprising closure waits this many nodes for support, then is forgotten.
    pub surprise_wait_nodes: usize,
}

impl Default for ClosureTrust {
    fn default() -> Self {
        Self {
            trust_linear: 0.15,
            trust_linear_per_metre: 0.02,
            trust_angular: 5f64.to_radians(),
            surprise_min_score: 0.8,
            surprise_support: 2,
            surprise_wait_nodes: 40,
        }
    }
}

struct Node {
    scan: usize,
    tracker: Pose2,
    /// Path length of the chain up to this node (m).
    travelled: f64,
    /// Scan points in the robot frame, for matching.
    points: Vec<DVec2>,
}

struct Submap {
    anchor: usize,
    last: usize,
    /// Path length of the chain when this submap was last tied to the current trajectory: its
    /// end, or a later closure to it or to a neighbour (m). The drift relative to it grows from
    /// there, whatever closures to other places came since.
    tied_at: f64,
    field: LikelihoodField,
    /// Centre of the nodes in the anchor frame, and the farthest node from it (m).
    centre: DVec2,
    radius: f64,
}

/// Counts of what the stage did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GraphStats {
    /// Nodes in the graph.
    pub nodes: usize,
    /// Finished submaps.
    pub submaps: usize,
    /// Searches run (node × submap).
    pub searches: usize,
    /// Closures kept.
    pub closures: usize,
    /// Searches of the final pass (among `searches`).
    pub final_searches: usize,
    /// Closures found by the final pass (among `closures`, before any is dropped).
    pub final_closures: usize,
    /// Closures dropped after optimisation as inconsistent.
    pub rejected: usize,
    /// Surprising closures (see [`ClosureTrust`]) found…
    pub surprises: usize,
    /// …and taken, once others agreed.
    pub surprises_taken: usize,
    /// Optimisations run.
    pub optimizations: usize,
    /// Wall seconds spent searching for closures.
    pub search_seconds: f64,
    /// Wall seconds spent optimising.
    pub optimize_seconds: f64,
}

/// The loop-closing pose graph, fed scan by scan.
pub struct LoopClosing {
    config: GraphConfig,
    /// Where closures must agree with the chain (none: every closure taken as found).
    trust: Option<ClosureTrust>,
    graph: PoseGraph,
    nodes: Vec<Node>,
    submaps: Vec<Submap>,
    /// The current submap, drawn scan by scan in its anchor's frame (a robot standing still
    /// for an hour adds nothing to it but the counts of its cells).
    building: OccupancyGrid,
    current_anchor: usize,
    closures_since_optimize: usize,
    last_optimized: usize,
    /// Path length of the chain so far (m).
    travelled: f64,
    /// Scans the tracker failed to match since the last node.
    lost_since_node: usize,
    /// Search widening (3σ, m and rad) from such failures since the last closure.
    lost_window: (f64, f64),
    /// Whether the final pass has run (it runs once).
    final_searched: bool,
    /// Surprising closures waiting for others to agree: (submap anchor, node, match).
    surprises: Vec<(usize, usize, Match)>,
    stats: GraphStats,
    log_odds: LogOdds,
}

impl LoopClosing {
    /// An empty graph.
    pub fn new(config: GraphConfig) -> Self {
        Self {
            building: OccupancyGrid::new(config.resolution),
            config,
            trust: None,
            graph: PoseGraph::default(),
            nodes: Vec::new(),
            submaps: Vec::new(),
            current_anchor: 0,
            closures_since_optimize: 0,
            last_optimized: 0,
            travelled: 0.0,
            lost_since_node: 0,
            lost_window: (0.0, 0.0),
            final_searched: false,
            surprises: Vec::new(),
            stats: GraphStats::default(),
            log_odds: LogOdds::default(),
        }
    }

    /// The graph taking surprising closures only as `trust` says.
    pub fn with_trust(mut self, trust: ClosureTrust) -> Self {
        self.trust = Some(trust);
        self
    }

    /// What the stage did so far.
    pub fn stats(&self) -> GraphStats {
        GraphStats {
            nodes: self.nodes.len(),
            submaps: self.submaps.len(),
            ..self.stats
        }
    }

    /// Takes scan number `index` (laser at `mount`) with the tracker's pose for it, and whether
    /// the tracker matched it (else its pose is only the motion prior's guess).
    pub fn process(
        &mut self,
        index: usize,
        scan: &LaserScan,
        mount: Pose2,
        tracker: Pose2,
        matched: bool,
    ) {
        if !matched {
            self.lost_since_node += 1;
            self.lost_window.0 += 3.0 * self.config.lost_sigma;
            self.lost_window.1 += 3.0 * self.config.lost_sigma_angle;
        }
        let due = match self.nodes.last() {
            None => true,
            Some(last) => {
                let moved = last.tracker.inverse().compose(&tracker);
                moved.position().length() >= self.config.node_distance
                    || moved.theta.abs() >= self.config.node_angle
            }
        };
        if !due {
            self.draw(scan, tracker, mount);
            return;
        }
        let points = robot_points(scan, mount, self.config.max_range);
        let node = match self.nodes.last() {
            None => self.graph.add_node(Pose2::default()),
            Some(last) => {
                let previous = self.nodes.len() - 1;
                let step = last.tracker.inverse().compose(&tracker);
                self.travelled += step.position().length();
                let initial = self.graph.poses[previous].compose(&step);
                let node = self.graph.add_node(initial);
                let information = self.odometry_information(step, self.lost_since_node);
                self.lost_since_node = 0;
                self.graph.add_edge(Edge {
                    from: previous,
                    to: node,
                    measurement: step,
                    information,
                    robust: false,
                });
                node
            }
        };
        self.nodes.push(Node {
            scan: index,
            tracker,
            travelled: self.travelled,
            points,
        });
        self.draw(scan, tracker, mount);
        if node - self.current_anchor >= self.config.submap_nodes {
            self.finish_submap(node);
            // The next submap starts with the scan of its anchor.
            self.draw(scan, tracker, mount);
        }
        if node % self.config.search_every.max(1) == 0 {
            self.search_closures(node);
        }
        if self.closures_since_optimize >= self.config.optimize_after.max(1)
            && node >= self.last_optimized + self.config.optimize_every_nodes
        {
            self.optimize(3, false);
        }
    }

    /// The information of a chain step, over which the tracker failed `lost` scans.
    fn odometry_information(&self, step: Pose2, lost: usize) -> DMat3 {
        let c = &self.config;
        let d = step.position().length();
        let lost = lost as f64;
        let sxy = c.odometry_sigma_floor + c.odometry_sigma_per_metre * d + c.lost_sigma * lost;
        let sth = c.odometry_sigma_angle_floor
            + c.odometry_sigma_per_radian * step.theta.abs()
            + c.odometry_sigma_angle_per_metre * d
            + c.lost_sigma_angle * lost;
        DMat3::from_diagonal(DVec3::new(
            1.0 / (sxy * sxy),
            1.0 / (sxy * sxy),
            1.0 / (sth * sth),
        ))
    }

    /// Draws a scan into the current submap, in its anchor's frame.
    fn draw(&mut self, scan: &LaserScan, tracker: Pose2, mount: Pose2) {
        let anchor_tracker = self.nodes[self.current_anchor].tracker;
        let laser = anchor_tracker.inverse().compose(&tracker).compose(&mount);
        crate::slam::fastslam::integrate_scan(
            &mut self.building,
            scan,
            laser,
            self.config.max_range,
            &self.log_odds,
        );
    }

    /// Finishes the current submap (its scans drawn since its anchor) and starts the next at
    /// `last`.
    fn finish_submap(&mut self, last: usize) {
        let anchor = self.current_anchor;
        let anchor_tracker = self.nodes[anchor].tracker;
        let grid = std::mem::replace(
            &mut self.building,
            OccupancyGrid::new(self.config.resolution),
        );
        let positions: Vec<DVec2> = (anchor..=last)
            .map(|k| {
                anchor_tracker
                    .inverse()
                    .compose(&self.nodes[k].tracker)
                    .position()
            })
            .collect();
        let centre = positions.iter().copied().sum::<DVec2>() / positions.len() as f64;
        let radius = positions
            .iter()
            .map(|p| p.distance(centre))
            .fold(0.0, f64::max);
        if let Some(field) = grid.likelihood_field(self.config.field_sigma) {
            self.submaps.push(Submap {
                anchor,
                last,
                tied_at: self.nodes[last].travelled,
                field,
                centre,
                radius,
            });
        }
        self.current_anchor = last;
    }

    fn search_closures(&mut self, node: usize) {
        let started = std::time::Instant::now();
        let c = &self.config;
        // The drift relative to a submap grows with the path since the trajectory was last
        // tied to it; failed tracking since the last closure widens every window.
        let window_for = |submap: &Submap| {
            let path = (self.travelled - submap.tied_at).max(0.0);
            SearchWindow {
                linear: (c.search_linear + c.search_linear_per_metre * path + self.lost_window.0)
                    .min(c.search_linear_max),
                angular: (c.search_angular
                    + c.search_angular_per_metre * path
                    + self.lost_window.1)
                    .min(c.search_angular_max.max(c.lost_search_angular_max)),
            }
        };
        // The submap just before the node's own is already tied to it by the chain.
        let near: Vec<(usize, SearchWindow)> = self
            .submaps
            .iter()
            .enumerate()
            .filter(|(_, submap)| submap.last + self.config.submap_nodes < node)
            .map(|(k, submap)| (k, window_for(submap)))
            .filter(|&(k, window)| self.within_reach(&self.submaps[k], node, window))
            .collect();
        let searches = near.len();
        // Each search stands alone: run on the worker threads there are, kept in order.
        let found: Vec<(usize, Match)> = near
            .par_iter()
            .filter_map(|&(k, window)| {
                Some((k, self.match_submap(&self.submaps[k], node, window)?))
            })
            .collect();
        self.stats.searches += searches;
        let found = self.trusted(node, found);
        if !found.is_empty() {
            self.lost_window = (0.0, 0.0);
        }
        let travelled = self.travelled;
        for &(k, _) in &found {
            // A closure ties the submap and its neighbours in time to the trajectory again.
            for n in k.saturating_sub(1)..=(k + 1).min(self.submaps.len() - 1) {
                self.submaps[n].tied_at = travelled;
            }
        }
        for (k, m) in found {
            self.add_closure(self.submaps[k].anchor, node, &m);
        }
        self.stats.search_seconds += started.elapsed().as_secs_f64();
    }

    /// Of the closures `found` for `node` (submap index, match), those to take now: the ones
    /// the chain can have drifted to, and surprising ones (see [`ClosureTrust`]) once enough
    /// others agree, with those others.
    fn trusted(&mut self, node: usize, found: Vec<(usize, Match)>) -> Vec<(usize, Match)> {
        let Some(c) = self.trust.clone().filter(|t| t.surprise_support > 0) else {
            return found;
        };
        self.surprises
            .retain(|s| s.1 + c.surprise_wait_nodes >= node);
        let mut taken = Vec::new();
        for (k, m) in found {
            let submap = &self.submaps[k];
            let path = (self.travelled - submap.tied_at).max(0.0);
            let off = self.off_chain(submap.anchor, node, &m);
            if off.position().length() <= c.trust_linear + c.trust_linear_per_metre * path
                && off.theta.abs() <= c.trust_angular
            {
                taken.push((k, m));
                continue;
            }
            self.stats.surprises += 1;
            if m.score < c.surprise_min_score {
                continue;
            }
            let surprise = (submap.anchor, node, m);
            let agreeing: Vec<usize> = (0..self.surprises.len())
                .filter(|&i| {
                    self.surprises[i].1 != node && self.agree(&c, &self.surprises[i], &surprise)
                })
                .collect();
            if agreeing.len() < c.surprise_support {
                self.surprises.push(surprise);
                continue;
            }
            taken.push((k, surprise.2));
            for &i in agreeing.iter().rev() {
                let (anchor, other, m) = self.surprises.remove(i);
                self.stats.surprises_taken += 1;
                // Taken at once: its node is an earlier one, so it ties no submap again.
                self.add_closure(anchor, other, &m);
            }
            self.stats.surprises_taken += 1;
        }
        taken
    }

    /// How far match `m` of `node` against the submap anchored at `anchor` would move the
    /// node from where the chain has it, in the node's frame.
    fn off_chain(&self, anchor: usize, node: usize, m: &Match) -> Pose2 {
        let chain = self.graph.poses[anchor]
            .inverse()
            .compose(&self.graph.poses[node]);
        chain.inverse().compose(&m.pose)
    }

    /// Whether two surprising closures (anchor, node, match) place their nodes as the chain
    /// does relative to each other, within a closure's own noise (3σ) and the chain's drift
    /// between them.
    fn agree(
        &self,
        trust: &ClosureTrust,
        a: &(usize, usize, Match),
        b: &(usize, usize, Match),
    ) -> bool {
        let c = &self.config;
        let placed = |s: &(usize, usize, Match)| self.graph.poses[s.0].compose(&s.2.pose);
        let by_matches = placed(a).inverse().compose(&placed(b));
        let by_chain = self.graph.poses[a.1]
            .inverse()
            .compose(&self.graph.poses[b.1]);
        let between = (self.nodes[a.1].travelled - self.nodes[b.1].travelled).abs();
        let d = by_chain.inverse().compose(&by_matches);
        d.position().length() <= 3.0 * c.closure_sigma + trust.trust_linear_per_metre * between
            && d.theta.abs() <= 3.0 * c.closure_sigma_angle
    }

    /// Whether node `node` is within `window` of the submap's area at all, as the graph has
    /// them.
    fn within_reach(&self, submap: &Submap, node: usize, window: SearchWindow) -> bool {
        let pose = self.graph.poses[node];
        let centre = self.graph.poses[submap.anchor].transform_point(submap.centre);
        centre.distance(pose.position()) <= submap.radius + window.linear
    }

    /// Node `node`'s scan matched against `submap` within `window` of where the graph puts it.
    fn match_submap(&self, submap: &Submap, node: usize, window: SearchWindow) -> Option<Match> {
        let pose = self.graph.poses[node];
        let anchor = self.graph.poses[submap.anchor];
        let guess = anchor.inverse().compose(&pose);
        let points = &self.nodes[node].points;
        correlative::search(&submap.field, points, guess, window, self.config.min_score)
    }

    /// Adds the closure `m` from submap anchor `anchor` to `node`.
    fn add_closure(&mut self, anchor: usize, node: usize, m: &Match) {
        if tracing_closures() {
            let chain = self.graph.poses[anchor]
                .inverse()
                .compose(&self.graph.poses[node]);
            let off = chain.inverse().compose(&m.pose);
            eprintln!(
                "CLOSURE node {node} scan {} anchor {anchor}: score {:.3}, off {:.3} m {:.1}°",
                self.nodes[node].scan,
                m.score,
                off.position().length(),
                off.theta.to_degrees()
            );
        }
        let information = self.closure_information(&m.curvature);
        self.graph.add_edge(Edge {
            from: anchor,
            to: node,
            measurement: m.pose,
            information,
            robust: true,
        });
        self.stats.closures += 1;
        self.closures_since_optimize += 1;
    }

    /// A closure's information: `closure_sigma` in the best-constrained direction, weaker where
    /// the match's curvature is weaker (along a corridor).
    fn closure_information(&self, curvature: &DMat3) -> DMat3 {
        let c = &self.config;
        let (a, b, d) = (curvature.x_axis.x, curvature.y_axis.x, curvature.y_axis.y);
        // The larger eigenvalue of the 2×2 translation block.
        let largest = crate::geom::symmetric_eigenvalues(a, b, d).1.max(1e-12);
        let scale = 1.0 / (c.closure_sigma * c.closure_sigma * largest);
        let t = DMat3::from_cols(
            DVec3::new(a * scale, b * scale, 0.0),
            DVec3::new(b * scale, d * scale, 0.0),
            DVec3::new(
                0.0,
                0.0,
                1.0 / (c.closure_sigma_angle * c.closure_sigma_angle),
            ),
        );
        // Keep a floor so no direction is entirely free.
        let floor = 1e-3 / (c.closure_sigma * c.closure_sigma);
        t + DMat3::from_diagonal(DVec3::new(floor, floor, 0.0))
    }

    /// Optimises; with `prune`, then drops closures that stay inconsistent and optimises again
    /// if any went.
    pub fn optimize(&mut self, iterations: usize, prune: bool) {
        let started = std::time::Instant::now();
        self.closures_since_optimize = 0;
        self.last_optimized = self.nodes.len().saturating_sub(1);
        self.graph.optimize(iterations, self.config.huber);
        self.stats.optimizations += 1;
        if !prune {
            self.stats.optimize_seconds += started.elapsed().as_secs_f64();
            return;
        }
        let before = self.graph.edges.len();
        let poses = &self.graph.poses;
        let limit = self.config.reject_chi;
        self.graph
            .edges
            .retain(|e| !e.robust || e.chi(poses) <= limit);
        let dropped = before - self.graph.edges.len();
        if dropped > 0 {
            self.stats.rejected += dropped;
            self.stats.closures -= dropped;
            self.graph.optimize(iterations, self.config.huber);
            self.stats.optimizations += 1;
        }
        self.stats.optimize_seconds += started.elapsed().as_secs_f64();
    }

    /// Finishes the graph (a last optimisation) and returns one pose per scan: each scan placed
    /// from the nodes before and after it by the tracker's relative motion, blended by position
    /// in between so the corrections change smoothly.
    pub fn trajectory(&mut self, tracker: &[Pose2]) -> Vec<Pose2> {
        if self.stats.closures > 0 {
            self.optimize(20, true);
        }
        if self.config.final_search_every > 0 && !self.final_searched {
            self.final_searched = true;
            self.final_search();
            if self.stats.closures > 0 {
                self.optimize(20, true);
            }
        }
        let scans: Vec<(usize, Pose2)> = tracker.iter().copied().enumerate().collect();
        self.poses_at(&scans)
    }

    /// The graph's pose, as it stands (no final pass), of each of `scans` (scan index, the
    /// tracker's pose then, in order of index): placed from the nodes before and after it by
    /// the tracker's relative motion, blended by position in between so the corrections change
    /// smoothly; before the first node, the tracker's.
    pub fn poses_at(&self, scans: &[(usize, Pose2)]) -> Vec<Pose2> {
        let mut out = Vec::with_capacity(scans.len());
        let mut next = 0;
        for &(k, ref t) in scans {
            while next < self.nodes.len() && self.nodes[next].scan <= k {
                next += 1;
            }
            let Some(before) = next.checked_sub(1) else {
                out.push(*t);
                continue;
            };
            let from_before = self.place(before, t);
            let Some(after) = self.nodes.get(next) else {
                out.push(from_before);
                continue;
            };
            let from_after = self.place(next, t);
            let span = (after.scan - self.nodes[before].scan) as f64;
            let w = (k - self.nodes[before].scan) as f64 / span.max(1.0);
            out.push(from_before.blend(&from_after, w));
        }
        out
    }

    /// The final pass (see [`GraphConfig::final_search_every`]): closures from every n-th node
    /// to each submap near its optimised pose that it is not tied to yet, and not its own or
    /// one next to it in time (see [`GraphConfig::final_skip_nodes`]).
    fn final_search(&mut self) {
        let started = std::time::Instant::now();
        let c = &self.config;
        let window = SearchWindow {
            linear: c.search_linear,
            angular: c.search_angular,
        };
        let tied: std::collections::HashSet<(usize, usize)> = self
            .graph
            .edges
            .iter()
            .filter(|e| e.robust)
            .map(|e| (e.from, e.to))
            .collect();
        let pairs: Vec<(usize, usize)> = (0..self.nodes.len())
            .step_by(c.final_search_every)
            .flat_map(|node| (0..self.submaps.len()).map(move |k| (node, k)))
            .filter(|&(node, k)| {
                let submap = &self.submaps[k];
                // A submap the node helped build, or one ending just before or after it, is
                // tied by the chain.
                let near_in_time = node + c.final_skip_nodes >= submap.anchor
                    && node <= submap.last + c.final_skip_nodes;
                !near_in_time
                    && !tied.contains(&(submap.anchor, node))
                    && self.within_reach(submap, node, window)
            })
            .collect();
        let searches = pairs.len();
        // Every search stands alone: run on the worker threads there are, kept in order.
        let found: Vec<(usize, usize, Match)> = pairs
            .par_iter()
            .filter_map(|&(node, k)| {
                let submap = &self.submaps[k];
                Some((
                    submap.anchor,
                    node,
                    self.match_submap(submap, node, window)?,
                ))
            })
            .collect();
        self.stats.searches += searches;
        self.stats.final_searches += searches;
        self.stats.final_closures += found.len();
        for (anchor, node, m) in found {
            self.add_closure(anchor, node, &m);
        }
        self.stats.search_seconds += started.elapsed().as_secs_f64();
    }

    /// Scan pose `tracker` placed relative to node `node`.
    fn place(&self, node: usize, tracker: &Pose2) -> Pose2 {
        let relative = self.nodes[node].tracker.inverse().compose(tracker);
        self.graph.poses[node].compose(&relative)
    }
}

/// Whether `AGENT_GRAPH_TRACE` is set: a line per closure taken on standard error, for looking
/// into what the graph did.
fn tracing_closures() -> bool {
    static TRACE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *TRACE.get_or_init(|| std::env::var_os("AGENT_GRAPH_TRACE").is_some())
}

/// Valid returns shorter than `max_range`, in the robot frame, every k-th beam so that at
/// most about 360 remain.
fn robot_points(scan: &LaserScan, mount: Pose2, max_range: f64) -> Vec<DVec2> {
    let step = scan.ranges.len().div_ceil(360).max(1);
    ScanPoints::from_scan(scan, step, 0.0, max_range, &SurfaceBreaks::default())
        .points
        .into_iter()
        .map(|p| mount.transform_point(p))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A graph trusting as `ClosureTrust::default()` says, whose chain runs straight along x,
    /// a node every 0.25 m, with one finished submap anchored at node 0.
    fn straight_graph(nodes: usize) -> LoopClosing {
        let mut g = LoopClosing::new(GraphConfig::default()).with_trust(ClosureTrust::default());
        for k in 0..nodes {
            let pose = Pose2::new(0.25 * k as f64, 0.0, 0.0);
            g.graph.add_node(pose);
            g.nodes.push(Node {
                scan: 10 * k,
                tracker: pose,
                travelled: 0.25 * k as f64,
                points: Vec::new(),
            });
        }
        g.travelled = 0.25 * (nodes - 1) as f64;
        g.submaps.push(Submap {
            anchor: 0,
            last: 29,
            tied_at: g.travelled,
            field: LikelihoodField::from_cells(&[(0, 0)], 0.05, 0.05).unwrap(),
            centre: DVec2::ZERO,
            radius: 7.0,
        });
        g
    }

    /// Node `node` matched against the submap at node 0 with the chain's pose moved by `off`
    /// (in the node's frame), at `score`.
    fn matched(g: &LoopClosing, node: usize, off: Pose2, score: f64) -> (usize, Match) {
        let chain = g.graph.poses[0].inverse().compose(&g.graph.poses[node]);
        (
            0,
            Match {
                pose: chain.compose(&off),
                score,
                curvature: DMat3::IDENTITY,
            },
        )
    }

    #[test]
    fn a_closure_far_from_the_chain_waits_for_others_that_agree_with_it() {
        let mut g = straight_graph(60);
        // Near where the chain has the node: taken as found.
        let near = matched(&g, 40, Pose2::new(0.1, 0.05, 0.01), 0.7);
        assert_eq!(g.trusted(40, vec![near]).len(), 1);
        // A metre off the chain at a middling score: a like-looking place, never taken.
        let weak = matched(&g, 42, Pose2::new(1.0, 0.0, 0.0), 0.7);
        assert!(g.trusted(42, vec![weak]).is_empty());
        assert!(g.surprises.is_empty());
        // A metre off at a high score waits; one that places its node otherwise does not back
        // it; the second that agrees brings both in.
        let off = Pose2::new(1.0, 0.0, 0.0);
        let first = matched(&g, 44, off, 0.9);
        assert!(g.trusted(44, vec![first]).is_empty());
        let elsewhere = matched(&g, 46, Pose2::new(-1.0, 0.5, 0.0), 0.9);
        assert!(g.trusted(46, vec![elsewhere]).is_empty());
        let second = matched(&g, 48, off, 0.9);
        assert!(g.trusted(48, vec![second]).is_empty());
        let edges = g.graph.edges.len();
        let third = matched(&g, 50, off, 0.9);
        let taken = g.trusted(50, vec![third]);
        assert_eq!(taken.len(), 1, "the third agreeing closure is taken");
        assert_eq!(g.graph.edges.len(), edges + 2, "with the two that waited");
        assert_eq!(g.stats.surprises, 5);
        assert_eq!(g.stats.surprises_taken, 3);
        // The one that disagreed is still waiting, until it has waited too long.
        assert_eq!(g.surprises.len(), 1);
        assert!(g.trusted(46 + 41, Vec::new()).is_empty());
        assert!(g.surprises.is_empty());
    }

    #[test]
    fn without_trust_every_closure_is_taken_as_found() {
        let mut g = straight_graph(60);
        g.trust = None;
        let far = matched(&g, 44, Pose2::new(2.0, 0.0, 0.3), 0.65);
        assert_eq!(g.trusted(44, vec![far]).len(), 1);
    }
}
