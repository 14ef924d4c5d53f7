//! Encoder-free position tracking by scan matching: each scan is matched against earlier scans to
//! give the robot's motion, with no need for wheel odometry (useless on rescue ground).
//!
//! `mbicp` matches a scan to the previous scan; `ogmbicp` (the default) matches it to a local
//! grid of many earlier scans. Both use the MBICP metric and closed-form step of `metric`.

pub mod correlative;
pub mod deskew;
pub mod mbicp;
pub mod metric;
pub mod ogmbicp;
pub mod points;

use crate::geom::Pose2;
use crate::sense::LaserScan;
use correlative::{LikelihoodField, SearchWindow};
use deskew::Motion;
use glam::DVec2;
use mbicp::{MbicpConfig, match_scans};
use ogmbicp::{LocalMap, OgMbicpConfig};
use points::{ScanPoints, SurfaceBreaks};
use serde::{Deserialize, Serialize};
use std::fmt;

/// How well a match went.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MatchQuality {
    /// Iterations used.
    pub iterations: usize,
    /// Associations in the final step.
    pub associations: usize,
    /// Points of the new scan.
    pub points: usize,
    /// Mean distance between associated points (m).
    pub mean_residual: f64,
}

impl MatchQuality {
    /// The quality of a finished match from its final associations.
    pub fn of(pairs: &[metric::Pair], iterations: usize, points: usize) -> Self {
        let residual = pairs
            .iter()
            .map(|p| p.new.distance(p.reference))
            .sum::<f64>()
            / pairs.len().max(1) as f64;
        Self {
            iterations,
            associations: pairs.len(),
            points,
            mean_residual: residual,
        }
    }
}

/// Why a match failed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MatchError {
    /// Too few valid returns to match.
    TooFewPoints(usize),
    /// Too few points found a partner.
    Association {
        /// Points associated.
        associated: usize,
        /// Points of the scan.
        points: usize,
    },
    /// The least-squares system was singular (a featureless view).
    Degenerate,
    /// No convergence within the iteration limit.
    NotConverged(usize),
    /// The result departs from the motion prior more than a robot can.
    Implausible {
        /// Distance from the prior (m).
        distance: f64,
        /// Angle from the prior (rad).
        angle: f64,
    },
    /// The scan was taken tilted beyond the limit (IMU roll and pitch).
    Tilted {
        /// Roll (rad).
        roll: f64,
        /// Pitch (rad).
        pitch: f64,
    },
}

impl MatchError {
    /// The kind of failure in a few words, for counting failures by reason.
    pub fn kind(&self) -> &'static str {
        match self {
            MatchError::TooFewPoints(_) => "too few valid points",
            MatchError::Association { .. } => "too few points associated",
            MatchError::Degenerate => "degenerate geometry",
            MatchError::NotConverged(_) => "no convergence",
            MatchError::Implausible { .. } => "implausible motion",
            MatchError::Tilted { .. } => "tilted",
        }
    }
}

impl fmt::Display for MatchError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MatchError::TooFewPoints(n) => write!(f, "only {n} valid points"),
            MatchError::Association { associated, points } => {
                write!(f, "only {associated} of {points} points associated")
            }
            MatchError::Degenerate => write!(f, "degenerate geometry (singular system)"),
            MatchError::NotConverged(n) => write!(f, "no convergence in {n} iterations"),
            MatchError::Implausible { distance, angle } => write!(
                f,
                "implausible: {distance:.2} m and {:.1}° from the motion prior",
                angle.to_degrees()
            ),
            MatchError::Tilted { roll, pitch } => write!(
                f,
                "scan dropped: tilted {:.1}° roll, {:.1}° pitch",
                roll.to_degrees(),
                pitch.to_degrees()
            ),
        }
    }
}

impl std::error::Error for MatchError {}

/// Which matcher tracks.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum TrackerKind {
    /// Scan to local grid of many scans (default).
    #[default]
    OgMbicp,
    /// Scan to the previous scan.
    Mbicp,
}

/// How the tracker finds itself again when a match fails (after a gap in the data, a bump, a
/// fast turn): a correlative search of the scan against what it matches to, over every motion
/// the robot could have made since the last matched scan, then the usual match from there.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct RecoveryConfig {
    /// Search at all.
    pub enabled: bool,
    /// Fastest the robot drives (m/s).
    pub max_speed: f64,
    /// Fastest it turns (rad/s).
    pub max_turn_rate: f64,
    /// Smallest half-width of the translation window (m), however short the time step.
    pub min_linear: f64,
    /// Largest half-width of the translation window (m).
    pub max_linear: f64,
    /// Smallest half-width of the rotation window (rad).
    pub min_angular: f64,
    /// Mean field value, in [0, 1], the found pose must reach. Low: after a gap the scan may
    /// overlap what the tracker knows by half or less, and the match from the found pose must
    /// pass the usual checks anyway.
    pub min_score: f64,
    /// Blur of the field (m).
    pub field_sigma: f64,
    /// Most scan points searched with.
    pub max_points: usize,
    /// A scan this long after the last one matched (s) follows a gap in the data (a cable
    /// pulled, a driver restarted) over which the body may have moved anywhere it can: the
    /// search comes first, not after the iterative match has failed. An iterative match from
    /// a prior that old can settle on a wrong fit that passes its checks.
    pub gap: f64,
}

impl Default for RecoveryConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            max_speed: 1.5,
            max_turn_rate: 1.5,
            min_linear: 0.3,
            max_linear: 2.0,
            min_angular: 0.35,
            min_score: 0.3,
            field_sigma: 0.05,
            max_points: 180,
            gap: 0.5,
        }
    }
}

/// Tracker parameters.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// The matcher.
    pub kind: TrackerKind,
    /// Use wheel odometry as the motion prior when the log has it (else constant velocity).
    pub use_odometry: bool,
    /// Scans taken with |roll| or |pitch| beyond this are dropped (rad).
    pub tilt_limit: f64,
    /// Use every n-th beam.
    pub beam_step: usize,
    /// Returns nearer than this are ignored (m): the robot's own body.
    pub min_range: f64,
    /// Returns farther than this are ignored (m).
    pub max_range: f64,
    /// Which neighbouring returns lie on one surface.
    pub surfaces: SurfaceBreaks,
    /// Largest departure of a match from the motion prior (m).
    pub max_correction: f64,
    /// Largest departure of a match from the motion prior (rad).
    pub max_correction_angle: f64,
    /// Failed matches in a row after which the local map is started afresh.
    pub max_failures: usize,
    /// Without odometry, take OG-MBICP's motion prior from matching the scan to the previous
    /// one (MBICP) rather than from constant velocity: along a corridor the grid match barely
    /// moves from its prior, and a constant-velocity prior lets the speed run down.
    pub scan_to_scan_prior: bool,
    /// Also match from "standing still" when the motion prior is not zero, and keep that match
    /// where it clearly explains more of the scan. Off by default: the scan-to-scan prior
    /// already sees a stop (measured on Intel: 0.036 m without, 0.038 m with, and faster).
    pub try_standing_still: bool,
    /// A match that associates less than this fraction of the points it could reach is
    /// refused: it has locked onto something else.
    pub min_matched_fraction: f64,
    /// OG-MBICP adds a scan to its grid only once the laser has moved this far (m) or turned
    /// this much (rad) since the last it added: half a grid cell, and a turn that moves a return
    /// 5 m away as far.
    pub insert_motion: (f64, f64),
    /// Deskew scans whose beams carry their timing (a spinning lidar's) by the robot's motion
    /// during the turn, before matching and for every stage after (see [`deskew`]).
    pub deskew: bool,
    /// Finding the pose again after a failed match.
    pub recovery: RecoveryConfig,
    /// Scan-to-scan matcher settings.
    pub mbicp: MbicpConfig,
    /// Scan-to-grid matcher settings.
    pub ogmbicp: OgMbicpConfig,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            kind: TrackerKind::OgMbicp,
            use_odometry: false,
            tilt_limit: 0.1,
            beam_step: 1,
            min_range: 0.1,
            max_range: 20.0,
            surfaces: SurfaceBreaks::default(),
            max_correction: 0.3,
            max_correction_angle: 0.5,
            max_failures: 5,
            scan_to_scan_prior: true,
            try_standing_still: false,
            min_matched_fraction: 0.5,
            insert_motion: (0.025, 0.005),
            deskew: true,
            recovery: RecoveryConfig::default(),
            mbicp: MbicpConfig::default(),
            ogmbicp: OgMbicpConfig::default(),
        }
    }
}

/// The tracker's answer for one scan.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackUpdate {
    /// The robot's pose in the tracker's frame (origin at the first scan).
    pub pose: Pose2,
    /// Motion since the previous scan, in the previous pose's frame.
    pub increment: Pose2,
    /// The match, or why there was none (the pose then follows the motion prior).
    pub outcome: Result<MatchQuality, MatchError>,
    /// The scan deskewed by the motion found (see [`deskew`]), for the stages after the
    /// tracker; None where it needed no mending (beams taken at once, or a robot standing).
    pub deskewed: Option<LaserScan>,
}

/// Most points per scan in the scan-to-scan prior match.
const PRIOR_POINTS: usize = 360;

/// Tracks the robot from scan to scan.
pub struct Tracker {
    config: TrackerConfig,
    pose: Pose2,
    last_increment: Pose2,
    last_odometry: Option<Pose2>,
    /// The pose and time of the last matched scan: where a recovery search starts.
    last_matched: Option<(Pose2, f64)>,
    reference: Option<(ScanPoints, Pose2)>,
    local: LocalMap,
    failures: usize,
    started: bool,
    /// The laser's pose at the last scan added to the local grid.
    last_inserted: Option<Pose2>,
    /// The first scan was a sweep that could not be deskewed: the grid starts with the next.
    awaiting_motion: bool,
    /// The previous scan's time.
    last_time: Option<f64>,
}

impl Tracker {
    /// A tracker at the origin.
    pub fn new(config: TrackerConfig) -> Self {
        Self {
            local: LocalMap::new(config.ogmbicp.clone()),
            config,
            pose: Pose2::default(),
            last_increment: Pose2::default(),
            last_odometry: None,
            last_matched: None,
            reference: None,
            failures: 0,
            started: false,
            last_inserted: None,
            awaiting_motion: false,
            last_time: None,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// The current pose.
    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// Tracks one scan taken by a laser mounted at `mount` on the robot, with the odometry pose
    /// logged with it (if any) and the IMU attitude (if any).
    pub fn track(
        &mut self,
        scan: &LaserScan,
        mount: Pose2,
        odometry: Option<Pose2>,
        attitude: Option<(f64, f64)>,
    ) -> TrackUpdate {
        let c = &self.config;
        let odometry_prior = match (c.use_odometry, odometry, self.last_odometry) {
            (true, Some(now), Some(before)) => Some(before.inverse().compose(&now)),
            _ => None,
        };
        self.last_odometry = odometry;
        // A time step is never negative (real logs' stamps go backwards now and then).
        let span = self.last_time.map(|t| (scan.time - t).max(0.0));
        self.last_time = Some(scan.time);
        let raw = ScanPoints::from_scan(scan, c.beam_step, c.min_range, c.max_range, &c.surfaces);
        // OG-MBICP keeps the previous scan only for its prior, and a prior needs no more than a
        // degree's resolution (MBICP's cost grows with the points): thinned once, kept as the
        // next scan's reference. Both scans of that match are taken as measured: bent alike by
        // a steady motion, they still give the motion between them.
        let prior_points = (c.kind == TrackerKind::OgMbicp && c.scan_to_scan_prior)
            .then(|| raw.thinned(PRIOR_POINTS, &c.surfaces));
        let prior = match (odometry_prior, &prior_points) {
            (Some(p), _) => p,
            (None, Some(thinned)) => self
                .match_previous(thinned, self.pose.compose(&self.last_increment), mount)
                .map(|(pose, _)| self.pose.inverse().compose(&pose))
                .unwrap_or(self.last_increment),
            (None, None) => self.last_increment,
        };
        // The beams are deskewed by this very span's motion prior, taken as steady over the
        // scan. Not by the previous match's motion: a match of a scan deskewed by too fast a
        // turn comes out short by half the excess over its sweep, so the next deskewing is too
        // slow, and the heading rang from scan to scan (0.5 rad off within two turns on the spot).
        let mover = span.filter(|_| c.deskew).and_then(|seconds| {
            deskew::beam_mover(
                scan,
                mount,
                Motion {
                    increment: prior,
                    seconds,
                },
            )
        });
        let points = match &mover {
            Some(mover) => ScanPoints::from_moved_scan(
                scan,
                c.beam_step,
                c.min_range,
                c.max_range,
                &c.surfaces,
                Some(mover),
            ),
            None => raw,
        };
        let guess = self.pose.compose(&prior);
        if let Some((roll, pitch)) = attitude
            && (roll.abs() > c.tilt_limit || pitch.abs() > c.tilt_limit)
        {
            return self.fail(guess, prior, MatchError::Tilted { roll, pitch });
        }
        if !self.started {
            // The very first scan of a lidar whose beams are timed cannot be deskewed (no motion
            // is known yet): it is only the next scan's reference, and the grid starts with the
            // next, mended by the motion between them. Started with it, the grid kept its bend,
            // and every later match was half a sweep's turn off.
            let unmended_sweep = c.deskew && span.is_none() && scan.sweep_duration() > 0.0;
            let pose = if self.awaiting_motion {
                guess
            } else {
                self.pose
            };
            self.awaiting_motion = unmended_sweep;
            if !unmended_sweep {
                self.started = true;
                self.last_matched = Some((pose, scan.time));
                self.insert(&points, pose.compose(&mount));
            }
            let increment = self.pose.inverse().compose(&pose);
            self.pose = pose;
            self.reference = Some((prior_points.unwrap_or(points), pose));
            return TrackUpdate {
                pose,
                increment,
                outcome: Ok(MatchQuality {
                    iterations: 0,
                    associations: 0,
                    points: 0,
                    mean_residual: 0.0,
                }),
                deskewed: None,
            };
        }
        let after_gap = self
            .last_matched
            .is_some_and(|(_, t)| scan.time - t > c.recovery.gap);
        let searched = (c.recovery.enabled && after_gap)
            .then(|| self.recover(&points, mount, scan.time))
            .flatten();
        let checked = match searched {
            Some(found) => Ok((found, true)),
            // After a gap whose search found nothing, searching again would find nothing too.
            None => self.iterate(&points, mount, guess, prior, scan.time, !after_gap),
        };
        let (checked, points) = match (checked, span) {
            (Ok(((pose, quality), false)), Some(seconds)) if mover.is_some() => {
                self.mend_again(scan, mount, seconds, prior, (pose, quality), points)
            }
            (checked, _) => (checked, points),
        };
        match checked {
            Ok(((pose, quality), placed_by_search)) => {
                let increment = self.pose.inverse().compose(&pose);
                self.pose = pose;
                // The motion over a gap is no scan's velocity: taken as the next prior it
                // would throw the next scans as far again. A search that places a scan one
                // step on (its match failed) finds that step's motion, which is: taken as
                // standing still, ACES went from 0.059 to 0.21 m.
                let over_gap = placed_by_search && after_gap;
                self.last_increment = if over_gap {
                    Pose2::default()
                } else {
                    increment
                };
                self.failures = 0;
                self.last_matched = Some((pose, scan.time));
                self.insert(&points, pose.compose(&mount));
                self.reference = Some((prior_points.unwrap_or(points), pose));
                // The stages after the tracker get the scan mended by the motion found (a
                // search's motion spans a gap: no velocity).
                let deskewed = span
                    .filter(|_| self.config.deskew && !over_gap)
                    .and_then(|seconds| deskew::deskew(scan, mount, Motion { increment, seconds }));
                TrackUpdate {
                    pose,
                    increment,
                    outcome: Ok(quality),
                    deskewed,
                }
            }
            Err(e) => self.fail(guess, prior, e),
        }
    }

    /// The iterative match from `guess` (the prior `prior` on from the last pose), checked,
    /// with the search as the fallback when it fails if `may_search`; the match, and whether
    /// the search placed it.
    fn iterate(
        &self,
        points: &ScanPoints,
        mount: Pose2,
        guess: Pose2,
        prior: Pose2,
        time: f64,
        may_search: bool,
    ) -> Result<((Pose2, MatchQuality), bool), MatchError> {
        let c = &self.config;
        let result = match c.kind {
            TrackerKind::OgMbicp => {
                // Two starting guesses: the motion prior, and standing still (robots stop and
                // start abruptly, where a constant-velocity prior is furthest off). The match
                // that explains more of the scan wins.
                let moving = self.local.match_scan(points, guess.compose(&mount));
                let still = if c.try_standing_still
                    && (prior.position().length() > 1e-3 || prior.theta.abs() > 1e-3)
                {
                    self.local.match_scan(points, self.pose.compose(&mount))
                } else {
                    Err(MatchError::Degenerate)
                };
                // Standing still must explain clearly more: in a corridor both guesses fit the
                // walls equally, and the prior is then the better judge along it.
                let better = |a: &MatchQuality, b: &MatchQuality| {
                    a.associations as f64 > 1.05 * b.associations as f64
                        && a.mean_residual < b.mean_residual
                };
                let best = match (moving, still) {
                    (Ok(m), Ok(s)) => Ok(if better(&s.1, &m.1) { s } else { m }),
                    (Ok(m), Err(_)) => Ok(m),
                    (Err(_), Ok(s)) => Ok(s),
                    (Err(e), Err(_)) => Err(e),
                };
                best.map(|(laser, q)| (laser.compose(&mount.inverse()), q))
            }
            TrackerKind::Mbicp => self.match_previous(points, guess, mount),
        };
        result
            .and_then(|m| self.plausible(guess, m))
            .and_then(|m| self.enough_matched(m))
            .map(|m| (m, false))
            .or_else(|e| {
                if c.recovery.enabled && may_search {
                    self.recover(points, mount, time)
                        .map(|m| (m, true))
                        .ok_or(e)
                } else {
                    Err(e)
                }
            })
    }

    /// Refuses a match farther from where it started (`from`) than the matcher may move.
    fn plausible(
        &self,
        from: Pose2,
        (pose, quality): (Pose2, MatchQuality),
    ) -> Result<(Pose2, MatchQuality), MatchError> {
        let off = from.inverse().compose(&pose);
        let distance = off.position().length();
        if distance > self.config.max_correction
            || off.theta.abs() > self.config.max_correction_angle
        {
            Err(MatchError::Implausible {
                distance,
                angle: off.theta,
            })
        } else {
            Ok((pose, quality))
        }
    }

    /// Refuses a match that explains too little of the scan.
    fn enough_matched(
        &self,
        (pose, quality): (Pose2, MatchQuality),
    ) -> Result<(Pose2, MatchQuality), MatchError> {
        if (quality.associations as f64) < self.config.min_matched_fraction * quality.points as f64
        {
            Err(MatchError::Association {
                associated: quality.associations,
                points: quality.points,
            })
        } else {
            Ok((pose, quality))
        }
    }

    /// Searches every motion possible since the last matched scan for where `points` (laser at
    /// `mount`, taken at `time`) fit what the tracker matches to, then matches from there; None
    /// if nothing fits well. Counting from the last match, not the last scan, lets the window
    /// grow over a run of failures, while the robot may come to see more of the known area.
    fn recover(
        &self,
        points: &ScanPoints,
        mount: Pose2,
        time: f64,
    ) -> Option<(Pose2, MatchQuality)> {
        let (last_pose, last_time) = self.last_matched?;
        // Timestamps of real logs go backwards now and then: a time step is never negative.
        let dt = (time - last_time).max(0.0);
        let c = &self.config;
        let r = &c.recovery;
        let (cells, resolution, reach) = match c.kind {
            TrackerKind::OgMbicp => (
                self.local.occupied_cells(),
                c.ogmbicp.cell_size,
                c.ogmbicp.map_size / 2.0,
            ),
            TrackerKind::Mbicp => {
                let (reference, at) = self.reference.as_ref()?;
                let laser = at.compose(&mount);
                let resolution = c.ogmbicp.cell_size;
                let cells = reference
                    .points
                    .iter()
                    .map(|p| {
                        let w = laser.transform_point(*p) / resolution;
                        (w.x.floor() as i32, w.y.floor() as i32)
                    })
                    .collect();
                (cells, resolution, c.max_range)
            }
        };
        let field = LikelihoodField::from_cells(&cells, resolution, r.field_sigma)?;
        let near: Vec<DVec2> = points
            .points
            .iter()
            .zip(&points.ranges)
            .filter(|(_, range)| **range < reach)
            .map(|(p, _)| *p)
            .collect();
        let step = near.len().div_ceil(r.max_points.max(1)).max(1);
        let near: Vec<DVec2> = near.into_iter().step_by(step).collect();
        let window = SearchWindow {
            linear: (r.max_speed * dt).clamp(r.min_linear, r.max_linear.max(r.min_linear)),
            angular: (r.max_turn_rate * dt).clamp(r.min_angular, std::f64::consts::PI),
        };
        let laser_guess = last_pose.compose(&mount);
        let found = correlative::search(&field, &near, laser_guess, window, r.min_score)?;
        let robot = found.pose.compose(&mount.inverse());
        let matched = match c.kind {
            TrackerKind::OgMbicp => self
                .local
                .match_scan(points, found.pose)
                .map(|(laser, q)| (laser.compose(&mount.inverse()), q)),
            TrackerKind::Mbicp => self.match_previous(points, robot, mount),
        };
        // No share of the scan is asked of the refined match: after a gap the overlap with the
        // known area may be a third, and the search has already placed the scan as a whole.
        matched.and_then(|m| self.plausible(robot, m)).ok()
    }

    /// Where the match (`found`, of `points` deskewed by `prior` over `seconds`) moved the
    /// motion the beams were deskewed by enough to bend them a milliradian or millimetre more,
    /// deskews them again by the motion found and matches once more from there: a steady turn
    /// deskewed by too slow a prior leaves the match short by half the difference over the
    /// sweep. The better of the two matches, and its points.
    #[allow(clippy::type_complexity)]
    fn mend_again(
        &self,
        scan: &LaserScan,
        mount: Pose2,
        seconds: f64,
        prior: Pose2,
        found: (Pose2, MatchQuality),
        points: ScanPoints,
    ) -> (
        Result<((Pose2, MatchQuality), bool), MatchError>,
        ScanPoints,
    ) {
        let c = &self.config;
        let increment = self.pose.inverse().compose(&found.0);
        let off = prior.inverse().compose(&increment);
        let bend = scan.sweep_duration() / seconds.max(1e-3);
        if off.theta.abs() * bend < 1e-3 && off.position().length() * bend < 1e-3 {
            return (Ok((found, false)), points);
        }
        let Some(mover) = deskew::beam_mover(scan, mount, Motion { increment, seconds }) else {
            return (Ok((found, false)), points);
        };
        let again = ScanPoints::from_moved_scan(
            scan,
            c.beam_step,
            c.min_range,
            c.max_range,
            &c.surfaces,
            Some(&mover),
        );
        match self.iterate(&again, mount, found.0, increment, scan.time, false) {
            Ok((second, _)) => (Ok((second, false)), again),
            Err(_) => (Ok((found, false)), points),
        }
    }

    /// Adds a scan to the local grid, where the laser (at `laser`) has moved since the last
    /// scan added by [`TrackerConfig::insert_motion`] or more: a robot standing still matches
    /// against a grid that stands still too. Adding every scan, each match's own small bias
    /// moved the grid with it, and a robot standing in an empty room drifted 4 mm and 1 mrad a
    /// second (1.3 m in 5 minutes).
    fn insert(&mut self, points: &ScanPoints, laser: Pose2) {
        let (distance, angle) = self.config.insert_motion;
        let moved = self.last_inserted.is_none_or(|last| {
            let off = last.inverse().compose(&laser);
            off.position().length() >= distance || off.theta.abs() >= angle
        });
        if self.config.kind == TrackerKind::OgMbicp && moved {
            self.last_inserted = Some(laser);
            let world: Vec<_> = points
                .points
                .iter()
                .map(|p| laser.transform_point(*p))
                .collect();
            self.local.insert(&world, &points.joined, laser.position());
        }
    }

    /// The robot's pose found by matching `points` (laser at `mount`) to the previous scan
    /// (MBICP) from the robot pose `guess`.
    fn match_previous(
        &self,
        points: &ScanPoints,
        guess: Pose2,
        mount: Pose2,
    ) -> Result<(Pose2, MatchQuality), MatchError> {
        // There is no previous scan only before the first one.
        let (reference, at) = self.reference.as_ref().ok_or(MatchError::TooFewPoints(0))?;
        // The new laser frame in the reference laser frame.
        let reference_laser = at.compose(&mount);
        let laser_guess = reference_laser.inverse().compose(&guess.compose(&mount));
        match_scans(reference, points, laser_guess, &self.config.mbicp)
            .map(|(laser, q)| (reference_laser.compose(&laser).compose(&mount.inverse()), q))
    }

    /// A failed match: follow the prior, leave the local map alone (a bad match baked into it
    /// would attract later scans), and start afresh after too many failures in a row.
    fn fail(&mut self, guess: Pose2, prior: Pose2, error: MatchError) -> TrackUpdate {
        self.pose = guess;
        self.failures += 1;
        if self.failures >= self.config.max_failures {
            self.local.clear();
            self.last_inserted = None;
            self.started = false;
            self.last_matched = None;
            self.last_increment = Pose2::default();
            self.failures = 0;
        }
        TrackUpdate {
            pose: guess,
            increment: prior,
            outcome: Err(error),
            deskewed: None,
        }
    }
}
