//! A pose for every scan, by scan index, kept as runs of consecutive scans whose poses lie on a
//! line (a robot standing, or driving or turning steadily): a robot that stands still for an
//! hour (a finished exploration, a long stop-and-scan) holds one entry for it, not 144 000 at
//! 40 Hz, so the path's memory grows with the changes of motion, not with time.

use crate::geom::{Pose2, normalize_angle};

/// How far a scan's pose may lie from its run's line (m, rad): 5 mm and 5 mrad, a tenth of the
/// map's 5 cm cells and below the scan matcher's own noise, which a robot standing among people
/// walking shows from scan to scan (at 1 mm and 1 mrad nearly every scan of a standing robot
/// began a run: 131 072 entries after 40 minutes of the lab, 5 MB in each of two stages).
pub const SAME_POSE: (f64, f64) = (5e-3, 5e-3);

/// A pose for each scan taken, by scan index.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ScanPoses {
    runs: Vec<Run>,
    scans: usize,
}

/// Scans `first .. first + count` at `pose` and on by `step` a scan.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Run {
    first: usize,
    count: usize,
    pose: Pose2,
    /// Change of pose from one scan to the next, in the map frame (m, m, rad).
    step: Pose2,
}

impl Run {
    /// The pose of the run's `k`-th scan.
    fn at(&self, k: usize) -> Pose2 {
        let k = k as f64;
        Pose2::new(
            self.pose.x + k * self.step.x,
            self.pose.y + k * self.step.y,
            normalize_angle(self.pose.theta + k * self.step.theta),
        )
    }
}

/// Whether `a` and `b` are within [`SAME_POSE`] of each other.
fn near(a: Pose2, b: Pose2) -> bool {
    a.position().distance(b.position()) <= SAME_POSE.0
        && normalize_angle(a.theta - b.theta).abs() <= SAME_POSE.1
}

impl ScanPoses {
    /// None yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds scan `index` at `pose`. Indices rise; one not above the latest is ignored (the
    /// scan already has its pose). The scan joins the latest run where it follows it and lies
    /// on its line within [`SAME_POSE`]; a run's second scan sets the line (standing, if it is
    /// that near the first).
    pub fn push(&mut self, index: usize, pose: Pose2) {
        if let Some(run) = self.runs.last_mut() {
            if index < run.first + run.count {
                return;
            }
            if index == run.first + run.count {
                if run.count == 1 {
                    if !near(run.pose, pose) {
                        run.step = Pose2::new(
                            pose.x - run.pose.x,
                            pose.y - run.pose.y,
                            normalize_angle(pose.theta - run.pose.theta),
                        );
                    }
                    run.count = 2;
                    self.scans += 1;
                    return;
                }
                if near(run.at(run.count), pose) {
                    run.count += 1;
                    self.scans += 1;
                    return;
                }
            }
        }
        self.runs.push(Run {
            first: index,
            count: 1,
            pose,
            step: Pose2::default(),
        });
        self.scans += 1;
    }

    /// The pose at scan `index`, if it was taken.
    pub fn get(&self, index: usize) -> Option<Pose2> {
        let after = self.runs.partition_point(|r| r.first <= index);
        let run = self.runs.get(after.checked_sub(1)?)?;
        (index < run.first + run.count).then(|| run.at(index - run.first))
    }

    /// The latest scan and its pose.
    pub fn last(&self) -> Option<(usize, Pose2)> {
        self.runs
            .last()
            .map(|r| (r.first + r.count - 1, r.at(r.count - 1)))
    }

    /// Scans held.
    pub fn len(&self) -> usize {
        self.scans
    }

    /// Whether none is.
    pub fn is_empty(&self) -> bool {
        self.scans == 0
    }

    /// Entries held in memory: one per run.
    pub fn runs(&self) -> usize {
        self.runs.len()
    }

    /// Every scan and its pose, in order.
    pub fn iter(&self) -> impl Iterator<Item = (usize, Pose2)> + '_ {
        self.runs
            .iter()
            .flat_map(|r| (0..r.count).map(move |k| (r.first + k, r.at(k))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn a_robot_standing_still_holds_one_entry_and_every_scan_keeps_its_pose() {
        let mut poses = ScanPoses::new();
        // Driving steadily: one run.
        for i in 0..10 {
            poses.push(i, Pose2::new(0.01 * i as f64, 0.0, 0.0));
        }
        assert_eq!(poses.runs(), 1, "a steady drive is one line");
        // Standing for an hour at 40 Hz, the tracker wavering by two millimetres.
        let stand = Pose2::new(0.10, 0.0, 0.0);
        for i in 10..144_010 {
            let waver = if i % 2 == 0 { 2e-3 } else { -2e-3 };
            poses.push(i, Pose2::new(0.10 + waver, 0.5 * waver, waver));
        }
        assert_eq!(poses.len(), 144_010);
        assert_eq!(poses.runs(), 2, "standing still is one run after the drive");
        assert!(
            poses
                .get(5)
                .unwrap()
                .position()
                .distance(glam::DVec2::new(0.05, 0.0))
                < 1e-12
        );
        let standing = poses.get(100_000).unwrap();
        assert!(standing.position().distance(stand.position()) <= 3e-3);
        assert_eq!(poses.get(144_010), None);
        assert_eq!(poses.last().map(|l| l.0), Some(144_009));
        let all: Vec<_> = poses.iter().collect();
        assert_eq!(all.len(), 144_010);
        assert!(all.iter().enumerate().all(|(k, (i, _))| k == *i));
        // Moving a centimetre starts a run; so does a gap in the indices, at the same pose.
        poses.push(144_010, Pose2::new(0.12, 0.0, 0.0));
        poses.push(144_020, Pose2::new(0.12, 0.0, 0.0));
        assert_eq!(poses.runs(), 4);
        assert_eq!(poses.get(144_015), None, "a scan not taken has no pose");
        assert_eq!(poses.get(144_020), Some(Pose2::new(0.12, 0.0, 0.0)));
        // An index already held is not taken again.
        poses.push(3, Pose2::new(5.0, 5.0, 0.0));
        assert!((poses.get(3).unwrap().x - 0.03).abs() < 1e-12);
        assert_eq!(poses.len(), 144_012);
    }

    #[test]
    fn a_steady_turn_on_the_spot_is_one_run_and_a_change_of_motion_starts_one() {
        let mut poses = ScanPoses::new();
        // Across the ±π seam too.
        for i in 0..400 {
            poses.push(i, Pose2::new(1.0, 2.0, normalize_angle(0.01 * i as f64)));
        }
        assert_eq!(poses.runs(), 1);
        assert!((poses.get(42).unwrap().theta - 0.42).abs() < 1e-12);
        assert!((poses.get(399).unwrap().theta - normalize_angle(3.99)).abs() < 1e-12);
        // Setting off forwards after the turn.
        for i in 400..410 {
            poses.push(
                i,
                Pose2::new(1.0 + 0.02 * (i - 399) as f64, 2.0, normalize_angle(3.99)),
            );
        }
        assert_eq!(poses.runs(), 2);
        assert_eq!(ScanPoses::new().get(0), None);
        assert!(ScanPoses::new().is_empty());
    }

    #[test]
    fn every_scan_keeps_its_pose_within_the_tolerance() {
        // A robot driving, turning and stopping by turns, with the tracker's noise.
        let mut rng = Rng::new(3, "scan poses");
        let mut poses = ScanPoses::new();
        let mut truth = Pose2::default();
        let mut pushed = Vec::new();
        let (mut v, mut w) = (0.0, 0.0);
        for i in 0..20_000 {
            if i % 200 == 0 {
                v = [0.0, 0.3, 0.6][(rng.uniform() * 3.0) as usize % 3] / 40.0;
                w = [0.0, 0.5, -0.5][(rng.uniform() * 3.0) as usize % 3] / 40.0;
            }
            truth = truth.compose(&Pose2::new(v, 0.0, w));
            let seen = Pose2::new(
                truth.x + 1e-3 * rng.gaussian(),
                truth.y + 1e-3 * rng.gaussian(),
                normalize_angle(truth.theta + 1e-3 * rng.gaussian()),
            );
            poses.push(i, seen);
            pushed.push(seen);
        }
        for (i, p) in poses.iter() {
            let off = p.position().distance(pushed[i].position());
            let turn = normalize_angle(p.theta - pushed[i].theta).abs();
            assert!(
                off <= SAME_POSE.0 + 1e-12 && turn <= SAME_POSE.1 + 1e-12,
                "scan {i}: {off} m, {turn} rad"
            );
        }
        assert!(
            poses.runs() < 20_000 / 2,
            "{} runs for 20 000 scans",
            poses.runs()
        );
    }
}
