//! What each plane is, from its orientation to gravity, its height above the floor and its
//! extent (ALGORITHMS.md §7.4): floor, wall, table or other horizontal, step, ramp, box side.
//! Treads at a steady rise advancing one way make a staircase, whose treads and risers are steps.

use super::segment::Segment;
use glam::DVec3;
use serde::{Deserialize, Serialize};

pub use proto::messages::PlaneLabel;

/// Thresholds of the classification (m, rad).
#[derive(Clone, Debug, PartialEq)]
pub struct ClassifyConfig {
    /// Tilt below which a plane is horizontal.
    pub horizontal_tilt: f64,
    /// Tilt above which it is vertical.
    pub vertical_tilt: f64,
    /// Steepest ramp.
    pub max_ramp: f64,
    /// A horizontal plane this near the floor's height is floor.
    pub floor_band: f64,
    /// The highest step.
    pub max_step: f64,
    /// A vertical plane this tall, or this wide, is a wall.
    pub wall_height: f64,
    /// (m)
    pub wall_width: f64,
}

impl Default for ClassifyConfig {
    fn default() -> Self {
        Self {
            horizontal_tilt: 10f64.to_radians(),
            vertical_tilt: 80f64.to_radians(),
            max_ramp: 35f64.to_radians(),
            floor_band: 0.05,
            max_step: 0.30,
            wall_height: 1.0,
            wall_width: 1.2,
        }
    }
}

/// A plane's label and what was measured of it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Classified {
    /// What it is.
    pub label: PlaneLabel,
    /// Angle of its normal to the vertical (rad).
    pub tilt: f64,
    /// Height of its centroid above the floor (m).
    pub height: f64,
    /// Extent along gravity (m).
    pub vertical_extent: f64,
    /// Longest horizontal extent (m).
    pub horizontal_extent: f64,
    /// Slope of a ramp (rad).
    pub slope: Option<f64>,
    /// Height of a step above the floor or of a riser (m).
    pub step_height: Option<f64>,
    /// Index of the staircase it belongs to, if any.
    pub staircase: Option<usize>,
}

/// A staircase: treads at a steady rise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Staircase {
    /// Its treads (indices into the planes), lowest first.
    pub treads: Vec<usize>,
    /// Mean rise (m).
    pub rise: f64,
    /// Mean run (m).
    pub run: f64,
}

/// The floor's height along `up`: the lowest horizontal plane among the larger ones.
pub fn find_floor(planes: &[Segment], up: DVec3, config: &ClassifyConfig) -> Option<f64> {
    let horizontal: Vec<&Segment> = planes
        .iter()
        .filter(|p| tilt(p, up) < config.horizontal_tilt)
        .collect();
    let largest = horizontal.iter().map(|p| p.area).fold(0.0, f64::max);
    horizontal
        .iter()
        .filter(|p| p.area >= 0.25 * largest)
        .map(|p| p.centroid.dot(up))
        .min_by(f64::total_cmp)
}

fn tilt(p: &Segment, up: DVec3) -> f64 {
    p.normal.dot(up).abs().clamp(0.0, 1.0).acos()
}

/// Labels `planes` (world frame) with gravity `up` and the floor at height `floor` along it.
pub fn classify(
    planes: &[Segment],
    up: DVec3,
    floor: f64,
    config: &ClassifyConfig,
) -> (Vec<Classified>, Vec<Staircase>) {
    let mut out: Vec<Classified> = planes
        .iter()
        .map(|p| {
            let t = tilt(p, up);
            let heights = p.hull.iter().map(|q| q.dot(up) - floor);
            let (low, high) = heights.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), h| {
                (a.min(h), b.max(h))
            });
            let horizontal_extent = horizontal_extent(p, up);
            let height = p.centroid.dot(up) - floor;
            let vertical_extent = (high - low).max(0.0);
            let (label, slope, step_height) = if t < config.horizontal_tilt {
                if height.abs() <= config.floor_band {
                    (PlaneLabel::Floor, None, None)
                } else if height > 0.0 && height <= config.max_step {
                    (PlaneLabel::Step, None, Some(height))
                } else {
                    (PlaneLabel::Horizontal, None, None)
                }
            } else if t > config.vertical_tilt {
                // A plane running out of the top of the view is taller than seen.
                if vertical_extent >= config.wall_height
                    || horizontal_extent >= config.wall_width
                    || (p.reaches_top && high > config.max_step)
                {
                    (PlaneLabel::Wall, None, None)
                } else {
                    (PlaneLabel::BoxSide, None, None)
                }
            } else if t <= config.max_ramp {
                (PlaneLabel::Ramp, Some(t), None)
            } else {
                (PlaneLabel::Other, None, None)
            };
            Classified {
                label,
                tilt: t,
                height,
                vertical_extent,
                horizontal_extent,
                slope,
                step_height,
                staircase: None,
            }
        })
        .collect();
    let stairs = staircases(planes, &mut out, up, config);
    (out, stairs)
}

/// The longest distance between two hull points across gravity (m).
fn horizontal_extent(p: &Segment, up: DVec3) -> f64 {
    let flat: Vec<DVec3> = p.hull.iter().map(|q| *q - up * q.dot(up)).collect();
    let mut best: f64 = 0.0;
    for (i, a) in flat.iter().enumerate() {
        for b in &flat[i + 1..] {
            best = best.max(a.distance(*b));
        }
    }
    best
}

/// Finds staircases among the horizontal planes above the floor: chains of treads, each one
/// rise (0.1–0.25 m) above the last and one run (0.15–0.45 m) further on in one direction,
/// with rises that agree within 3 cm. Their treads, and vertical planes between two of them,
/// become steps.
fn staircases(
    planes: &[Segment],
    out: &mut [Classified],
    up: DVec3,
    config: &ClassifyConfig,
) -> Vec<Staircase> {
    let mut treads: Vec<usize> = (0..planes.len())
        .filter(|&i| {
            matches!(out[i].label, PlaneLabel::Step | PlaneLabel::Horizontal)
                && out[i].height > config.floor_band
                && planes[i].area < 2.0
        })
        .collect();
    treads.sort_by(|&a, &b| out[a].height.total_cmp(&out[b].height));
    let flat = |i: usize| planes[i].centroid - up * planes[i].centroid.dot(up);
    let mut stairs = Vec::new();
    let mut used = vec![false; planes.len()];
    for &start in &treads {
        if used[start] {
            continue;
        }
        let mut chain = vec![start];
        let mut direction: Option<DVec3> = None;
        loop {
            let last = *chain.last().expect("chain starts non-empty");
            let next = treads.iter().copied().find(|&j| {
                if used[j] || chain.contains(&j) {
                    return false;
                }
                let rise = out[j].height - out[last].height;
                let step = flat(j) - flat(last);
                let run = step.length();
                let along = direction.is_none_or(|d| step.normalize_or_zero().dot(d) > 0.9);
                (0.10..=0.25).contains(&rise) && (0.15..=0.45).contains(&run) && along
            });
            match next {
                Some(j) => {
                    let step = flat(j) - flat(last);
                    direction.get_or_insert(step.normalize_or_zero());
                    chain.push(j);
                }
                None => break,
            }
        }
        if chain.len() < 2 {
            continue;
        }
        let rises: Vec<f64> = chain
            .windows(2)
            .map(|w| out[w[1]].height - out[w[0]].height)
            .collect();
        let spread = rises.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b))
            - rises.iter().fold(f64::INFINITY, |a, &b| a.min(b));
        if spread > 0.03 {
            continue;
        }
        let index = stairs.len();
        let run = chain
            .windows(2)
            .map(|w| (flat(w[1]) - flat(w[0])).length())
            .sum::<f64>()
            / rises.len() as f64;
        let rise = rises.iter().sum::<f64>() / rises.len() as f64;
        for &i in &chain {
            used[i] = true;
            out[i].label = PlaneLabel::Step;
            out[i].step_height = Some(rise);
            out[i].staircase = Some(index);
        }
        // Risers: vertical planes no taller than a rise, between the lowest and highest tread.
        let (low, high) = (
            out[chain[0]].height - rise,
            out[*chain.last().expect("two treads")].height,
        );
        for (i, c) in out.iter_mut().enumerate() {
            if c.label == PlaneLabel::BoxSide
                && c.vertical_extent <= rise + 0.05
                && c.height > low
                && c.height < high
                && chain
                    .iter()
                    .any(|&t| flat(t).distance(flat(i)) < run + planes[t].hull_area().sqrt())
            {
                c.label = PlaneLabel::Step;
                c.step_height = Some(c.vertical_extent);
                c.staircase = Some(index);
            }
        }
        stairs.push(Staircase {
            treads: chain,
            rise,
            run,
        });
    }
    stairs
}

#[cfg(test)]
mod tests {
    use super::*;

    fn horizontal(x: f64, z: f64, size: f64) -> Segment {
        let c = DVec3::new(x, 0.0, z);
        let h = size / 2.0;
        Segment {
            normal: DVec3::Z,
            offset: z,
            centroid: c,
            pixels: 1000,
            rms: 0.0,
            hull: vec![
                c + DVec3::new(-h, -h, 0.0),
                c + DVec3::new(h, -h, 0.0),
                c + DVec3::new(h, h, 0.0),
                c + DVec3::new(-h, h, 0.0),
            ],
            area: size * size,
            colour: [0; 3],
            reaches_top: false,
        }
    }

    fn vertical(x: f64, width: f64, bottom: f64, top: f64) -> Segment {
        let c = DVec3::new(x, 0.0, (bottom + top) / 2.0);
        let h = width / 2.0;
        Segment {
            normal: DVec3::NEG_X,
            offset: -x,
            centroid: c,
            pixels: 1000,
            rms: 0.0,
            hull: vec![
                DVec3::new(x, -h, bottom),
                DVec3::new(x, h, bottom),
                DVec3::new(x, h, top),
                DVec3::new(x, -h, top),
            ],
            area: width * (top - bottom),
            colour: [0; 3],
            reaches_top: false,
        }
    }

    fn tilted(slope: f64) -> Segment {
        let mut p = horizontal(1.0, 0.1, 1.0);
        p.normal = DVec3::new(-slope.sin(), 0.0, slope.cos());
        p
    }

    #[test]
    fn floor_wall_table_box_ramp_and_a_staircase_are_told_apart() {
        let mut planes = vec![
            horizontal(0.0, 0.0, 3.0),
            vertical(3.0, 4.0, 0.0, 2.0),
            horizontal(1.0, 0.75, 1.0),
            vertical(-1.0, 0.5, 0.0, 0.4),
            tilted(15f64.to_radians()),
            tilted(50f64.to_radians()),
            horizontal(-2.0, 0.15, 0.4),
        ];
        // A staircase of three treads at 0.17 m rise, 0.28 m run, with risers.
        for k in 0..3 {
            let x = 5.0 + 0.28 * k as f64;
            planes.push(horizontal(x, 0.17 * (k + 1) as f64, 0.26));
            planes.push(vertical(
                x - 0.14,
                0.26,
                0.17 * k as f64,
                0.17 * (k + 1) as f64,
            ));
        }
        let up = DVec3::Z;
        let config = ClassifyConfig::default();
        let floor = find_floor(&planes, up, &config).unwrap();
        assert!(floor.abs() < 1e-12);
        let (labels, stairs) = classify(&planes, up, floor, &config);
        let names: Vec<PlaneLabel> = labels.iter().map(|c| c.label).collect();
        use PlaneLabel::*;
        assert_eq!(
            names,
            vec![
                Floor, Wall, Horizontal, BoxSide, Ramp, Other, Step, Step, Step, Step, Step, Step,
                Step
            ]
        );
        assert!((labels[4].slope.unwrap() - 15f64.to_radians()).abs() < 1e-9);
        assert!((labels[6].step_height.unwrap() - 0.15).abs() < 1e-9);
        assert_eq!(stairs.len(), 1);
        assert_eq!(stairs[0].treads.len(), 3);
        assert!((stairs[0].rise - 0.17).abs() < 1e-9 && (stairs[0].run - 0.28).abs() < 1e-9);
    }
}
