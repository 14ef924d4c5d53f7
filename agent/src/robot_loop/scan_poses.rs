//! A pose for every scan, by scan index, kept as runs of consecutive scans at one pose: a robot
//! that stands still for an hour (a finished exploration, a long stop-and-scan) holds one entry
//! for it, not 144 000 at 40 Hz, so the path's memory grows with the driving, not with time.

use crate::geom::{Pose2, normalize_angle};

/// Poses this near each other (m, rad) are one: a millimetre and a milliradian, far below the
/// map's 5 cm cells and the tracker's own noise.
pub const SAME_POSE: (f64, f64) = (1e-3, 1e-3);

/// A pose for each scan taken, by scan index.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ScanPoses {
    runs: Vec<Run>,
    scans: usize,
}

/// Scans `first .. first + count` at `pose`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Run {
    first: usize,
    count: usize,
    pose: Pose2,
}

impl ScanPoses {
    /// None yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds scan `index` at `pose`. Indices rise; one not above the latest is ignored (the
    /// scan already has its pose). The scan joins the latest run where it follows it with the
    /// run's pose, within [`SAME_POSE`].
    pub fn push(&mut self, index: usize, pose: Pose2) {
        if let Some(run) = self.runs.last_mut() {
            if index < run.first + run.count {
                return;
            }
            let same = run.pose.position().distance(pose.position()) <= SAME_POSE.0
                && normalize_angle(run.pose.theta - pose.theta).abs() <= SAME_POSE.1;
            if index == run.first + run.count && same {
                run.count += 1;
                self.scans += 1;
                return;
            }
        }
        self.runs.push(Run {
            first: index,
            count: 1,
            pose,
        });
        self.scans += 1;
    }

    /// The pose at scan `index`, if it was taken.
    pub fn get(&self, index: usize) -> Option<Pose2> {
        let after = self.runs.partition_point(|r| r.first <= index);
        let run = self.runs.get(after.checked_sub(1)?)?;
        (index < run.first + run.count).then_some(run.pose)
    }

    /// The latest scan and its pose.
    pub fn last(&self) -> Option<(usize, Pose2)> {
        self.runs.last().map(|r| (r.first + r.count - 1, r.pose))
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
            .flat_map(|r| (r.first..r.first + r.count).map(move |i| (i, r.pose)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_robot_standing_still_holds_one_entry_and_every_scan_keeps_its_pose() {
        let mut poses = ScanPoses::new();
        // Driving: a pose for each scan.
        for i in 0..10 {
            poses.push(i, Pose2::new(0.01 * i as f64, 0.0, 0.0));
        }
        // Standing for an hour at 40 Hz, the tracker wavering by a tenth of a millimetre.
        let stand = Pose2::new(0.09, 0.0, 0.0);
        for i in 10..144_010 {
            let waver = if i % 2 == 0 { 1e-4 } else { -1e-4 };
            poses.push(i, Pose2::new(0.09 + waver, waver, waver));
        }
        assert_eq!(poses.len(), 144_010);
        assert_eq!(
            poses.runs(),
            10,
            "standing still is one run with the last scan driven"
        );
        assert_eq!(poses.get(5), Some(Pose2::new(0.05, 0.0, 0.0)));
        assert!(
            poses
                .get(100_000)
                .unwrap()
                .position()
                .distance(stand.position())
                < 1e-9
        );
        assert_eq!(poses.get(144_010), None);
        assert_eq!(poses.last().map(|l| l.0), Some(144_009));
        let all: Vec<_> = poses.iter().collect();
        assert_eq!(all.len(), 144_010);
        assert!(all.iter().enumerate().all(|(k, (i, _))| k == *i));
        // Moving a centimetre starts a run; so does a gap in the indices, at the same pose.
        poses.push(144_010, Pose2::new(0.10, 0.0, 0.0));
        poses.push(144_020, Pose2::new(0.10, 0.0, 0.0));
        assert_eq!(poses.runs(), 12);
        assert_eq!(poses.get(144_015), None, "a scan not taken has no pose");
        assert_eq!(poses.get(144_020), Some(Pose2::new(0.10, 0.0, 0.0)));
        // An index already held is not taken again.
        poses.push(3, Pose2::new(5.0, 5.0, 0.0));
        assert_eq!(poses.get(3), Some(Pose2::new(0.03, 0.0, 0.0)));
        assert_eq!(poses.len(), 144_012);
    }

    #[test]
    fn a_turn_on_the_spot_is_not_standing_still() {
        let mut poses = ScanPoses::new();
        for i in 0..100 {
            poses.push(i, Pose2::new(1.0, 2.0, 0.01 * i as f64));
        }
        assert_eq!(poses.runs(), 100);
        assert!((poses.get(42).unwrap().theta - 0.42).abs() < 1e-12);
        assert_eq!(ScanPoses::new().get(0), None);
        assert!(ScanPoses::new().is_empty());
    }
}
