//! Trajectory accuracy: the relation metric of Kümmerle et al. (2009) used by the public SLAM
//! benchmarks, and the absolute error against a simulator's ground truth; exploration coverage.

pub mod coverage;
pub mod plot;

/// Collisions counted from the simulator's contact steps: one contact that lasts is one
/// collision; a new one starts after a second free of contact.
#[derive(Clone, Debug)]
pub struct Collisions {
    last_contacts: u64,
    last_contact_time: f64,
    /// Collisions so far.
    pub count: u64,
}

impl Default for Collisions {
    fn default() -> Self {
        Self {
            last_contacts: 0,
            last_contact_time: f64::NEG_INFINITY,
            count: 0,
        }
    }
}

impl Collisions {
    /// The simulator has counted `contacts` steps in contact by `now` (s); whether a new
    /// collision began.
    pub fn update(&mut self, contacts: u64, now: f64) -> bool {
        let mut began = false;
        if contacts != self.last_contacts {
            if now - self.last_contact_time > 1.0 {
                self.count += 1;
                began = true;
            }
            self.last_contact_time = now;
        }
        self.last_contacts = contacts;
        began
    }
}

use crate::geom::{Pose2, normalize_angle};
use anyhow::{Context, Result, bail};
use std::path::Path;

/// A trajectory: one pose per scan, in file order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectory {
    /// (time, pose) per scan.
    pub poses: Vec<(f64, Pose2)>,
}

/// Reads a text file of rows of `columns` numbers (`#` comments, blank lines skipped); an error
/// names the line and the expected layout.
fn read_rows(path: &Path, what: &str, columns: usize, layout: &str) -> Result<Vec<Vec<f64>>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read {what} {}", path.display()))?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let values: Vec<f64> = line
            .split_whitespace()
            .map(str::parse)
            .collect::<Result<_, _>>()
            .ok()
            .filter(|v: &Vec<f64>| v.len() == columns && v.iter().all(|x| x.is_finite()))
            .with_context(|| {
                format!(
                    "{}:{}: expected `{layout}`, found `{line}`",
                    path.display(),
                    i + 1
                )
            })?;
        rows.push(values);
    }
    Ok(rows)
}

/// Reads `timestamp x y theta` lines (comments with `#`).
pub fn read_trajectory(path: &Path) -> Result<Trajectory> {
    let rows = read_rows(path, "trajectory", 4, "timestamp x y theta")?;
    Ok(Trajectory {
        poses: rows
            .into_iter()
            .map(|v| (v[0], Pose2::new(v[1], v[2], v[3])))
            .collect(),
    })
}

/// One ground-truth relation: the motion from the pose at `t1` to the pose at `t2`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Relation {
    /// First scan's time.
    pub t1: f64,
    /// Second scan's time.
    pub t2: f64,
    /// True motion, in the first pose's frame.
    pub motion: Pose2,
}

/// Reads a `.relations` file: `t1 t2 dx dy dz droll dpitch dyaw` per line.
pub fn read_relations(path: &Path) -> Result<Vec<Relation>> {
    let rows = read_rows(path, "relations", 8, "t1 t2 dx dy dz droll dpitch dyaw")?;
    Ok(rows
        .into_iter()
        .map(|v| Relation {
            t1: v[0],
            t2: v[1],
            motion: Pose2::new(v[2], v[3], v[7]),
        })
        .collect())
}

/// Mean and standard deviation of a set of errors.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Spread {
    /// Mean.
    pub mean: f64,
    /// Standard deviation.
    pub std: f64,
}

fn spread(values: &[f64]) -> Spread {
    if values.is_empty() {
        return Spread::default();
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    Spread {
        mean,
        std: var.sqrt(),
    }
}

/// The relation metric's result.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RelationError {
    /// Translational error (m).
    pub translation: Spread,
    /// Rotational error (degrees).
    pub rotation_deg: Spread,
    /// Relations whose two scans were found in the trajectory.
    pub matched: usize,
    /// Relations in the file.
    pub total: usize,
    /// The first scan's time of each relation left out: one of its stamps has no pose in the
    /// trajectory.
    pub left_out: Vec<f64>,
    /// Per matched relation: (t1, translational error, rotational error in degrees).
    pub per_relation: Vec<(f64, f64, f64)>,
}

/// How far a pose's time may be from a relation's stamp and still be its scan (s): the
/// benchmark's stamps are written to the microsecond, and a laser gives no two scans within it.
pub const STAMP_TOLERANCE: f64 = 1e-3;

/// The pose of the scan nearest `time` in `sorted` (sorted by time), if one lies within
/// [`STAMP_TOLERANCE`].
fn pose_at(sorted: &[(f64, Pose2)], time: f64) -> Option<Pose2> {
    let i = sorted.partition_point(|(t, _)| *t < time);
    // The nearest is the last before `time` or the first at or after it.
    let before = i.checked_sub(1).and_then(|j| sorted.get(j));
    let after = sorted.get(i);
    [before, after]
        .into_iter()
        .flatten()
        .min_by(|a, b| (a.0 - time).abs().total_cmp(&(b.0 - time).abs()))
        .filter(|(t, _)| (t - time).abs() <= STAMP_TOLERANCE)
        .map(|(_, p)| *p)
}

/// Scores a trajectory with relations: error of each = δ_true⁻¹ ∘ δ_estimated.
pub fn relation_error(trajectory: &Trajectory, relations: &[Relation]) -> RelationError {
    let mut sorted = trajectory.poses.clone();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut result = RelationError {
        total: relations.len(),
        ..Default::default()
    };
    let (mut trans, mut rot) = (Vec::new(), Vec::new());
    for r in relations {
        let (Some(a), Some(b)) = (pose_at(&sorted, r.t1), pose_at(&sorted, r.t2)) else {
            result.left_out.push(r.t1);
            continue;
        };
        let estimated = a.inverse().compose(&b);
        let error = r.motion.inverse().compose(&estimated);
        let t = error.position().length();
        let d = normalize_angle(error.theta).abs().to_degrees();
        trans.push(t);
        rot.push(d);
        result.per_relation.push((r.t1, t, d));
    }
    result.matched = trans.len();
    result.translation = spread(&trans);
    result.rotation_deg = spread(&rot);
    result
}

/// The share of relations a score may leave out and still stand for the whole trajectory.
pub const MOST_LEFT_OUT: f64 = 0.01;

impl RelationError {
    /// Whether so many relations were left out that the score is not the trajectory's: more
    /// than [`MOST_LEFT_OUT`] of them, or all.
    pub fn too_many_left_out(&self) -> bool {
        self.matched == 0 || self.left_out.len() as f64 > MOST_LEFT_OUT * self.total as f64
    }
}

/// Absolute trajectory error against a true trajectory (same scans, matched by time), after
/// aligning both at their first pose: mean and std of the position error (m).
pub fn absolute_error(estimate: &Trajectory, truth: &Trajectory) -> Result<(Spread, usize)> {
    let mut sorted = truth.poses.clone();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    let Some(&(t0, first_estimate)) = estimate.poses.first() else {
        bail!("the trajectory is empty");
    };
    let first_truth =
        pose_at(&sorted, t0).context("the truth has no pose at the trajectory's first scan")?;
    let align = first_truth.compose(&first_estimate.inverse());
    let errors: Vec<f64> = estimate
        .poses
        .iter()
        .filter_map(|(t, p)| {
            pose_at(&sorted, *t)
                .map(|truth| (align.compose(p).position() - truth.position()).length())
        })
        .collect();
    Ok((spread(&errors), errors.len()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_malformed_line_names_its_file_and_line() {
        let dir = std::env::temp_dir().join(format!("eval-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.txt");
        std::fs::write(&path, "# header\n1.0 0 0 0\n2.0 0 zero 0\n").unwrap();
        let err = read_trajectory(&path).unwrap_err().to_string();
        assert!(
            err.contains("t.txt:3:") && err.contains("timestamp x y theta"),
            "{err}"
        );
        std::fs::write(&path, "1 2 3 4 5 6 7\n").unwrap();
        let err = read_relations(&path).unwrap_err().to_string();
        assert!(err.contains("t.txt:1:") && err.contains("dyaw"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Writes `text` to a file `name` in a fresh folder; the folder goes with the handle.
    fn file(name: &str, text: &str) -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        (dir, path)
    }

    #[test]
    fn relations_laid_out_by_hand_are_read_as_motions_in_the_first_poses_frame() {
        // A robot at (1, 2) facing +y (90°) drives 1 m forward to (1, 3), then moves 1 m to its
        // left, to (0, 3), turning to face -x (180°). In the first pose's frame each motion is:
        // forward 1 m; then 1 m to the left and a quarter turn; the two together 1 m forward,
        // 1 m left and a quarter turn. Written by hand, in radians, as the benchmark's are.
        let (_t, trajectory) = file(
            "t.txt",
            "10.0 1 2 1.5707963267948966\n11.0 1 3 1.5707963267948966\n12.0 0 3 3.141592653589793\n",
        );
        let (_r, relations) = file(
            "r.relations",
            "10.0 11.0 1 0 0 0 0 0\n11.0 12.0 0 1 0 0 0 1.5707963267948966\n10.0 12.0 1 1 0 0 0 1.5707963267948966\n",
        );
        let trajectory = read_trajectory(&trajectory).unwrap();
        let e = relation_error(&trajectory, &read_relations(&relations).unwrap());
        assert_eq!((e.matched, e.left_out.len()), (3, 0));
        assert!(e.translation.mean < 1e-9, "{e:?}");
        assert!(e.rotation_deg.mean < 1e-6, "{e:?}");
        // The same motions written in the world's frame (the mistake a reader could make) are
        // scored as errors: forward 1 m is +y in the world.
        let (_w, world) = file(
            "w.relations",
            "10.0 11.0 0 1 0 0 0 0\n11.0 12.0 -1 0 0 0 0 1.5707963267948966\n",
        );
        let e = relation_error(&trajectory, &read_relations(&world).unwrap());
        assert!(
            (e.translation.mean - 2f64.sqrt()).abs() < 1e-9,
            "a world-frame relation scored {e:?}"
        );
        // One relation's error by hand: the estimate drove 1.1 m where the truth says 1 m, and
        // turned 0.02 rad: the error is 0.1 m and 0.02 rad (1.146°).
        let (_o, off) = file("o.relations", "10.0 11.0 1 0 0 0 0 0\n");
        let drove = Trajectory {
            poses: vec![
                (10.0, Pose2::new(1.0, 2.0, std::f64::consts::FRAC_PI_2)),
                (
                    11.0,
                    Pose2::new(1.0, 3.1, std::f64::consts::FRAC_PI_2 + 0.02),
                ),
            ],
        };
        let e = relation_error(&drove, &read_relations(&off).unwrap());
        assert!((e.translation.mean - 0.1).abs() < 1e-9, "{e:?}");
        assert!(
            (e.rotation_deg.mean - 0.02f64.to_degrees()).abs() < 1e-9,
            "{e:?}"
        );
    }

    #[test]
    fn each_stamp_is_matched_to_its_nearest_scan_and_what_has_none_is_left_out() {
        // Two scans 0.4 ms apart, both within the tolerance of 100.0003: the nearer is its.
        let poses = vec![
            (99.9999, Pose2::new(5.0, 0.0, 0.0)),
            (100.0003, Pose2::new(0.0, 0.0, 0.0)),
            (101.0, Pose2::new(1.0, 0.0, 0.0)),
        ];
        let truth = [Relation {
            t1: 100.0003,
            t2: 101.0,
            motion: Pose2::new(1.0, 0.0, 0.0),
        }];
        let trajectory = Trajectory { poses };
        let e = relation_error(&trajectory, &truth);
        assert_eq!(e.matched, 1);
        assert!(e.translation.mean < 1e-9, "matched the farther scan: {e:?}");
        // 200 relations; the trajectory's last scans missing leave out one relation each: 2
        // (1 %) left out and the score stands, 3 and it does not, all and it does not.
        let poses: Vec<_> = (0..201)
            .map(|i| (i as f64, Pose2::new(i as f64, 0.0, 0.0)))
            .collect();
        let relations: Vec<Relation> = (0..200)
            .map(|i| Relation {
                t1: i as f64,
                t2: i as f64 + 1.0,
                motion: Pose2::new(1.0, 0.0, 0.0),
            })
            .collect();
        for (missing, too_many) in [(0, false), (2, false), (3, true), (201, true)] {
            let kept = Trajectory {
                poses: poses[..poses.len() - missing].to_vec(),
            };
            let e = relation_error(&kept, &relations);
            assert_eq!(e.matched + e.left_out.len(), 200);
            assert_eq!(
                e.too_many_left_out(),
                too_many,
                "{missing} scans missing: {e:?}"
            );
        }
    }

    #[test]
    fn a_perfect_trajectory_scores_zero_and_a_bent_one_does_not() {
        let truth: Vec<(f64, Pose2)> = (0..10)
            .map(|i| (i as f64, Pose2::new(i as f64 * 0.5, 0.0, 0.1 * i as f64)))
            .collect();
        let relations: Vec<Relation> = (0..9)
            .map(|i| Relation {
                t1: i as f64,
                t2: i as f64 + 1.0,
                motion: truth[i].1.inverse().compose(&truth[i + 1].1),
            })
            .collect();
        let exact = relation_error(
            &Trajectory {
                poses: truth.clone(),
            },
            &relations,
        );
        assert_eq!(exact.matched, 9);
        assert!(exact.translation.mean < 1e-12 && exact.rotation_deg.mean < 1e-9);
        // Shift one pose 0.1 m sideways in its own frame: two relations see it.
        let mut bent = truth.clone();
        bent[5].1 = bent[5].1.compose(&Pose2::new(0.0, 0.1, 0.0));
        let err = relation_error(&Trajectory { poses: bent }, &relations);
        assert!(
            (err.translation.mean - 2.0 * 0.1 / 9.0).abs() < 0.01,
            "{:?}",
            err.translation
        );
        // A whole-trajectory offset changes nothing in relations.
        let moved: Vec<_> = truth
            .iter()
            .map(|(t, p)| (*t, Pose2::new(3.0, -1.0, 0.7).compose(p)))
            .collect();
        let err = relation_error(
            &Trajectory {
                poses: moved.clone(),
            },
            &relations,
        );
        assert!(err.translation.mean < 1e-9);
        let (ate, n) =
            absolute_error(&Trajectory { poses: moved }, &Trajectory { poses: truth }).unwrap();
        assert_eq!(n, 10);
        assert!(ate.mean < 1e-9);
    }
}
