//! Scores a reconstruction of simulated frames against the simulator's ground truth: how far
//! the keyframes' points lie from the true surfaces before and after ICP, which true planes the
//! segmentation found, and whether their labels are right.

use super::classify::PlaneLabel;
use super::frames::{FrameSet, TrueSurface};
use super::fuse::Reconstruction;
use glam::DVec3;
use serde::Serialize;
use std::collections::HashMap;

/// True planes smaller than this are not counted for recall (m²).
pub const RECALL_AREA: f64 = 0.1;

/// The scores.
#[derive(Clone, Debug, Default, Serialize)]
pub struct TruthReport {
    /// Keyframes scored.
    pub keyframes: usize,
    /// Points scored.
    pub points: usize,
    /// Mean distance of the points to their true surface as placed by robot and arm (m).
    pub distance_before: f64,
    /// ... and after ICP (m).
    pub distance_after: f64,
    /// ... and placed by the true camera pose (m): the depth sensor's own noise, the least any
    /// placement can reach.
    pub distance_floor: f64,
    /// Mean distance of the camera from its true position, as placed (m) ...
    pub camera_before: f64,
    /// ... and after ICP (m).
    pub camera_after: f64,
    /// Mean angle of the camera from its true orientation, as placed (rad) ...
    pub turn_before: f64,
    /// ... and after ICP (rad).
    pub turn_after: f64,
    /// True planes larger than [`RECALL_AREA`] in view, summed over keyframes.
    pub true_planes: usize,
    /// Of those, the ones that one found plane covers at least half of.
    pub recalled: usize,
    /// Found planes with a true surface under most of their pixels.
    pub labelled: usize,
    /// Of those, the ones labelled as the true surface is.
    pub labels_right: usize,
    /// (true, found) → count, for the wrong ones.
    pub confusions: Vec<(String, String, usize)>,
}

impl TruthReport {
    /// Share of true planes found.
    pub fn recall(&self) -> f64 {
        self.recalled as f64 / self.true_planes.max(1) as f64
    }

    /// Share of found planes labelled right.
    pub fn label_accuracy(&self) -> f64 {
        self.labels_right as f64 / self.labelled.max(1) as f64
    }
}

/// What a true surface is: from what it belongs to and its true height (up is +z, the floor
/// at 0), by the same physical definitions the classifier uses.
pub fn true_label(surface: &TrueSurface) -> PlaneLabel {
    let kind = surface.owner.split(':').next().unwrap_or("");
    if kind == "floor" {
        return PlaneLabel::Floor;
    }
    let tilt = surface.normal.z.abs().clamp(0.0, 1.0).acos().to_degrees();
    if tilt < 10.0 {
        let height = -surface.d / surface.normal.z;
        return match kind {
            "stair" => PlaneLabel::Step,
            _ if height.abs() <= 0.05 => PlaneLabel::Floor,
            _ if height > 0.0 && height <= 0.30 => PlaneLabel::Step,
            _ => PlaneLabel::Horizontal,
        };
    }
    if tilt > 80.0 {
        return match kind {
            "wall" => PlaneLabel::Wall,
            "stair" => PlaneLabel::Step,
            _ => PlaneLabel::BoxSide,
        };
    }
    if kind == "ramp" && tilt <= 35.0 {
        PlaneLabel::Ramp
    } else {
        PlaneLabel::Other
    }
}

/// Scores `reconstruction`, built from `set` in order, if the set has ground truth.
pub fn evaluate(reconstruction: &Reconstruction, set: &FrameSet) -> Option<TruthReport> {
    let surfaces = set.surfaces.as_ref()?;
    let mut report = TruthReport::default();
    let (mut before, mut after, mut floor) = (0.0, 0.0, 0.0);
    let mut confusions: HashMap<(PlaneLabel, PlaneLabel), usize> = HashMap::new();
    for (keyframe, frame) in reconstruction.keyframes().iter().zip(&set.frames) {
        let Some(truth) = &frame.truth else {
            continue;
        };
        report.keyframes += 1;
        report.camera_before += keyframe
            .placed
            .translation
            .distance(truth.camera.translation);
        report.camera_after += keyframe
            .camera
            .translation
            .distance(truth.camera.translation);
        report.turn_before += keyframe
            .placed
            .rotation
            .angle_between(truth.camera.rotation);
        report.turn_after += keyframe
            .camera
            .rotation
            .angle_between(truth.camera.rotation);
        let k = &keyframe.intrinsics;
        let to_camera = truth.camera.inverse();
        // Per true surface: valid pixels, area, and how many each found plane has of them.
        let mut seen: HashMap<u16, (usize, f64, HashMap<u16, usize>)> = HashMap::new();
        for (i, p) in keyframe.cloud.points.iter().enumerate() {
            let id = truth.surfaces[i];
            if !p.is_finite() || id == 0 {
                continue;
            }
            let Some(surface) = surfaces.get(&id) else {
                continue;
            };
            let p = p.as_dvec3();
            if i % 2 == 0 && (i / keyframe.cloud.width) % 2 == 0 {
                let distance = |q: DVec3| (surface.normal.dot(q) + surface.d).abs();
                before += distance(keyframe.placed.transform_point(p));
                after += distance(keyframe.camera.transform_point(p));
                floor += distance(truth.camera.transform_point(p));
                report.points += 1;
            }
            let normal = to_camera.transform_vector(surface.normal);
            let incidence = normal.dot(p).abs().max(0.1 * p.length());
            let entry = seen.entry(id).or_default();
            entry.0 += 1;
            entry.1 += p.z * p.z * p.z / (k.fx * k.fy * incidence);
            *entry.2.entry(keyframe.segmentation.labels[i]).or_default() += 1;
        }
        for (pixels, area, found) in seen.values() {
            if *area < RECALL_AREA {
                continue;
            }
            report.true_planes += 1;
            let best = found
                .iter()
                .filter(|(label, _)| **label != 0)
                .map(|(_, n)| *n)
                .max()
                .unwrap_or(0);
            if best * 2 >= *pixels {
                report.recalled += 1;
            }
        }
        let labels: Vec<PlaneLabel> = reconstruction
            .keyframe_planes(keyframe.id)
            .into_iter()
            .map(|(_, c)| c.label)
            .collect();
        for (plane_index, found_label) in labels.iter().enumerate() {
            let label = (plane_index + 1) as u16;
            let mut under: HashMap<u16, usize> = HashMap::new();
            let mut total = 0;
            for (i, &l) in keyframe.segmentation.labels.iter().enumerate() {
                if l == label {
                    total += 1;
                    *under.entry(truth.surfaces[i]).or_default() += 1;
                }
            }
            let Some((&id, &count)) = under.iter().max_by_key(|(_, n)| **n) else {
                continue;
            };
            let Some(surface) = surfaces.get(&id) else {
                continue;
            };
            if id == 0 || count * 2 < total {
                continue;
            }
            report.labelled += 1;
            let expected = true_label(surface);
            if expected == *found_label {
                report.labels_right += 1;
            } else {
                *confusions.entry((expected, *found_label)).or_default() += 1;
            }
        }
    }
    let n = report.keyframes.max(1) as f64;
    report.camera_before /= n;
    report.camera_after /= n;
    report.turn_before /= n;
    report.turn_after /= n;
    if report.points > 0 {
        report.distance_before = before / report.points as f64;
        report.distance_after = after / report.points as f64;
        report.distance_floor = floor / report.points as f64;
    }
    let mut confusions: Vec<_> = confusions
        .into_iter()
        .map(|((t, f), n)| (t.name().to_string(), f.name().to_string(), n))
        .collect();
    confusions.sort_by_key(|c| std::cmp::Reverse(c.2));
    report.confusions = confusions;
    Some(report)
}
