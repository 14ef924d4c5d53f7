//! Victims seen by the thermal camera: pixels well above the ambient temperature, grouped into
//! blobs; each blob is placed in the map by the depth camera's range along its direction (the two
//! cameras share the arm's mount). A warm figure is a candidate until it has been seen in one
//! place several times over a couple of seconds: only then is it a victim, reported once. A
//! figure seen walking is a person on their feet, not a victim, unless they stay put for long;
//! and a candidate is forgotten when the camera looks where it was and sees nothing warm there.
//! Blobs near a victim already reported are that victim.

use crate::geom::{Pose2, Pose3};
use crate::sense::{RgbdFrame, ThermalFrame};
use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

/// The detector's parameters (`[explorer.victims]`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct VictimConfig {
    /// A pixel is warm this much above the scene's median temperature (K). Bodies are some 15 K
    /// above a room; heaters and sun-warmed walls rarely are, over a blob.
    pub warm_above_ambient: f64,
    /// Fewest warm pixels in a blob.
    pub min_pixels: usize,
    /// Blobs this near a victim already reported are that victim (m).
    pub same_victim: f64,
    /// A person may walk this fast (m/s): a blob within `placement_error` plus that far, since
    /// then, of where a candidate was last seen is that person moved on, not another one ...
    pub walking_speed: f64,
    /// ... for this long after the last sighting (s): one seen again later elsewhere may be
    /// someone else, and one seen again later in the same place may have walked off and back
    /// (two sightings in one place further apart than this are not one figure standing).
    pub track_time: f64,
    /// How far apart two placements of one figure standing still may be (m): the thermal
    /// placement is some 0.2 m off. Not `same_victim`: with that much slack a placement that
    /// ranged past a figure half hidden (1.3 m beyond it, in the arena) moved the victim there.
    pub placement_error: f64,
    /// Farthest victim placed (m): beyond, the range is too uncertain.
    pub max_range: f64,
    /// The robot keeps this far from where a victim was placed (m), as from an obstacle (and
    /// the footprint's and the margin's distance more). Off (0) by default: the thermal
    /// placement is some 0.2 m off, so a disc large enough to keep the robot off a person by
    /// a wall also closes the gap it is in, and trapped it there (arena, seed 2).
    pub keep_out: f64,
    /// A candidate is a victim once seen this many times in one place (two: a victim glimpsed in
    /// passing is often seen only twice; someone walking is seen to walk, or found gone) ...
    pub confirm_sightings: usize,
    /// ... over at least this long (s). Someone walking at 0.7 m/s who turns back stays within
    /// `placement_error` for about a second, never two.
    pub confirm_time: f64,
    /// A candidate seen walking is a victim only once it has stayed in one place this long (s):
    /// someone who collapsed, not someone pausing.
    pub settle_time: f64,
    /// A candidate unseen for this long is forgotten (s), so that the list stays short.
    pub forget_after: f64,
    /// The camera is turned to a candidate glimpsed, to confirm or refute it, for this long
    /// after it was first seen (s); 0: never.
    pub look_again_for: f64,
}

impl Default for VictimConfig {
    fn default() -> Self {
        Self {
            warm_above_ambient: 8.0,
            min_pixels: 3,
            same_victim: 1.0,
            walking_speed: 1.5,
            track_time: 2.0,
            placement_error: 0.3,
            max_range: 5.0,
            keep_out: 0.0,
            confirm_sightings: 2,
            confirm_time: 2.0,
            settle_time: 10.0,
            forget_after: 120.0,
            look_again_for: 5.0,
        }
    }
}

/// A victim found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Victim {
    /// Position (m, map frame), the mean of its sightings in one place.
    pub position: DVec2,
    /// Sightings.
    pub seen: usize,
    /// Where (m) and when (s) it was last seen.
    pub last_seen: (DVec2, f64),
    /// Warmest pixel seen (K).
    pub temperature: f64,
}

/// A warm figure not yet known to be a victim.
#[derive(Clone, Copy, Debug)]
struct Candidate {
    /// Sum of the placements since it last moved, their count, and when the first was (s).
    sum: DVec2,
    count: usize,
    since: f64,
    /// Where (m) and when (s) it was last seen ...
    last_seen: (DVec2, f64),
    /// ... and the point placed then (m, map frame, 3D): where the camera would see it again.
    last_point: DVec3,
    /// Whether it has been seen walking.
    walked: bool,
    /// Warmest pixel seen (K).
    temperature: f64,
}

impl Candidate {
    fn mean(&self) -> DVec2 {
        self.sum / self.count as f64
    }
}

/// A blob placed in the map.
struct Placement {
    position: DVec2,
    point: DVec3,
    temperature: f64,
}

/// The victims found so far.
#[derive(Clone, Debug, Default)]
pub struct VictimFinder {
    config: VictimConfig,
    victims: Vec<Victim>,
    candidates: Vec<Candidate>,
    walkers: usize,
}

impl VictimFinder {
    /// None found yet.
    pub fn new(config: VictimConfig) -> Self {
        Self {
            config,
            victims: Vec::new(),
            candidates: Vec::new(),
            walkers: 0,
        }
    }

    /// The victims found.
    pub fn victims(&self) -> &[Victim] {
        &self.victims
    }

    /// Where the camera should look at `time` (s) to confirm a candidate (m, map frame, 3D):
    /// the one glimpsed most lately, within `look_again_for` of first seeing it, that has not
    /// been seen walking. A victim glimpsed once in passing is then seen again, or found gone.
    pub fn to_confirm(&self, time: f64) -> Option<DVec3> {
        let c = &self.config;
        self.candidates
            .iter()
            .filter(|k| !k.walked && time - k.since <= c.look_again_for && time >= k.since)
            .max_by(|a, b| a.last_seen.1.total_cmp(&b.last_seen.1))
            .map(|k| k.last_point)
    }

    /// Times a warm figure was seen walking (one person may count again after being lost).
    pub fn walkers_seen(&self) -> usize {
        self.walkers
    }

    /// Takes a thermal frame and the depth frame taken with it (the same mount, the same time),
    /// with the robot at `robot` tilted by `attitude` (roll, pitch) and the camera at
    /// `camera_in_base`; returns the victims confirmed by it.
    pub fn take(
        &mut self,
        thermal: &ThermalFrame,
        depth: &RgbdFrame,
        robot: Pose2,
        attitude: (f64, f64),
        camera_in_base: Pose3,
    ) -> Vec<Victim> {
        let base = Pose3::from_xyz_rpy(robot.x, robot.y, 0.0, attitude.0, attitude.1, robot.theta);
        let camera = base.compose(&camera_in_base);
        let placements = self.blobs(thermal, depth, &camera);
        let time = thermal.time;
        let mut new = Vec::new();
        for placed in &placements {
            if let Some(v) = self.confirmed_match(placed, &camera) {
                let v = &mut self.victims[v];
                if v.position.distance(placed.position) < self.config.placement_error {
                    // Where it was: the mean of the sightings places it best.
                    v.position =
                        (v.position * v.seen as f64 + placed.position) / (v.seen as f64 + 1.0);
                }
                v.seen += 1;
                v.temperature = v.temperature.max(placed.temperature);
                v.last_seen = (placed.position, time);
                continue;
            }
            let candidate = self.candidate_seen(placed, time);
            if let Some(victim) = self.confirmed(candidate) {
                self.candidates.swap_remove(candidate);
                self.victims.push(victim);
                new.push(victim);
            }
        }
        self.forget(&placements, &camera, depth, thermal);
        new
    }

    /// The reported victim a placement is of: one within `same_victim`, or one nearer the
    /// camera than the placement and on its line of sight (the depth ranged past its edge).
    fn confirmed_match(&self, placed: &Placement, camera: &Pose3) -> Option<usize> {
        let c = &self.config;
        let eye = DVec2::new(camera.translation.x, camera.translation.y);
        let along = placed.position - eye;
        let length = along.length();
        self.victims
            .iter()
            .enumerate()
            .filter_map(|(i, v)| {
                let d = v.position.distance(placed.position);
                if d < c.same_victim {
                    return Some((i, d));
                }
                let t = (v.position - eye).dot(along) / length.max(1e-9);
                let off = (v.position - eye - along * (t / length.max(1e-9))).length();
                (t > 0.0 && t < length && off < c.placement_error).then_some((i, d))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
    }

    /// Adds a sighting to the candidate it is of (one in the same place, else one that could
    /// have walked there since), or a new one; returns its index.
    fn candidate_seen(&mut self, placed: &Placement, time: f64) -> usize {
        let c = &self.config;
        let nearest = |candidates: &[Candidate], distance: &dyn Fn(&Candidate) -> Option<f64>| {
            candidates
                .iter()
                .enumerate()
                .filter_map(|(i, k)| distance(k).map(|d| (i, d)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(i, _)| i)
        };
        let position = placed.position;
        // A track seen lately comes first, whether it stood or walked: else a candidate left
        // where someone once passed would take their sightings as they pass again.
        let tracked = nearest(&self.candidates, &|k| {
            let (last, at) = k.last_seen;
            let since = time - at;
            let reach = c.placement_error + c.walking_speed * since;
            let d = last.distance(position);
            (since >= 0.0 && since <= c.track_time && d < reach).then_some(d)
        });
        let still_at = |k: &Candidate| k.mean().distance(position) < c.placement_error;
        let matched = tracked
            .map(|i| (i, still_at(&self.candidates[i])))
            .or_else(|| {
                nearest(&self.candidates, &|k| {
                    still_at(k).then(|| k.mean().distance(position))
                })
                .map(|i| (i, true))
            });
        let index = match matched {
            Some((i, still)) => {
                let k = &mut self.candidates[i];
                if still && time - k.last_seen.1 <= c.track_time {
                    k.sum += position;
                    k.count += 1;
                } else if still {
                    // Seen there again after a while unseen: they may have walked off and back
                    // (someone walking back and forth passes the same places again and again),
                    // so they have stayed put only from now.
                    k.sum = position;
                    k.count = 1;
                    k.since = time;
                } else {
                    // Walked on: a person on their feet, from here.
                    if !k.walked {
                        self.walkers += 1;
                    }
                    k.walked = true;
                    k.sum = position;
                    k.count = 1;
                    k.since = time;
                }
                i
            }
            None => {
                self.candidates.push(Candidate {
                    sum: position,
                    count: 1,
                    since: time,
                    last_seen: (position, time),
                    last_point: placed.point,
                    walked: false,
                    temperature: placed.temperature,
                });
                self.candidates.len() - 1
            }
        };
        let k = &mut self.candidates[index];
        k.last_seen = (position, time);
        k.last_point = placed.point;
        k.temperature = k.temperature.max(placed.temperature);
        index
    }

    /// The victim a candidate has become, if it has been in one place long enough.
    fn confirmed(&self, index: usize) -> Option<Victim> {
        let c = &self.config;
        let k = &self.candidates[index];
        let needed = if k.walked {
            c.settle_time
        } else {
            c.confirm_time
        };
        let stayed = k.last_seen.1 - k.since;
        (k.count >= c.confirm_sightings && stayed >= needed).then(|| Victim {
            position: k.mean(),
            seen: k.count,
            last_seen: k.last_seen,
            temperature: k.temperature,
        })
    }

    /// Forgets the candidates this frame should have shown and did not (nothing warm placed
    /// within `same_victim` of one the camera had in view, unhidden): someone who walked away,
    /// or a warm patch that was not a person. And those unseen for `forget_after`.
    fn forget(
        &mut self,
        placements: &[Placement],
        camera: &Pose3,
        depth: &RgbdFrame,
        thermal: &ThermalFrame,
    ) {
        // The fields apart: the settings read while the candidates are kept or dropped.
        let c = &self.config;
        let to_camera = camera.inverse();
        let time = thermal.time;
        self.candidates.retain(|k| {
            if time - k.last_seen.1 > c.forget_after {
                return false;
            }
            let shown = placements
                .iter()
                .any(|p| p.position.distance(k.mean()) < c.same_victim);
            shown
                || !in_view(
                    to_camera.transform_point(k.last_point),
                    thermal,
                    depth,
                    c.max_range,
                )
        });
    }

    /// The warm blobs of a thermal frame, placed in the map.
    fn blobs(&self, thermal: &ThermalFrame, depth: &RgbdFrame, camera: &Pose3) -> Vec<Placement> {
        let t = &thermal.intrinsics;
        let (w, h) = (t.width as usize, t.height as usize);
        let mut sorted: Vec<f32> = thermal.kelvin.clone();
        sorted.sort_by(f32::total_cmp);
        let Some(&median) = sorted.get(sorted.len() / 2) else {
            return Vec::new();
        };
        let threshold = f64::from(median) + self.config.warm_above_ambient;
        let warm: Vec<bool> = thermal
            .kelvin
            .iter()
            .map(|&k| f64::from(k) > threshold)
            .collect();
        let mut seen = vec![false; w * h];
        let mut placements = Vec::new();
        for start in 0..w * h {
            if !warm[start] || seen[start] {
                continue;
            }
            // One blob by flood fill (4-connected).
            seen[start] = true;
            let mut blob = vec![start];
            let mut k = 0;
            while k < blob.len() {
                let i = blob[k];
                k += 1;
                let (x, y) = ((i % w) as i32, (i / w) as i32);
                for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                    let (nx, ny) = (x + dx, y + dy);
                    if nx < 0 || ny < 0 || nx >= w as i32 || ny >= h as i32 {
                        continue;
                    }
                    let n = nx as usize + ny as usize * w;
                    if warm[n] && !seen[n] {
                        seen[n] = true;
                        blob.push(n);
                    }
                }
            }
            if blob.len() < self.config.min_pixels {
                continue;
            }
            let Some(point) = self.place(&blob, thermal, depth) else {
                continue;
            };
            let world = camera.transform_point(point);
            placements.push(Placement {
                position: DVec2::new(world.x, world.y),
                point: world,
                temperature: blob
                    .iter()
                    .map(|&i| f64::from(thermal.kelvin[i]))
                    .fold(f64::MIN, f64::max),
            });
        }
        placements
    }

    /// Moves the victim nearest `from` (within the distance at which sightings are one victim)
    /// by `to - from`: SLAM corrected the path it was seen from. Whether one moved.
    pub fn moved(&mut self, from: DVec2, to: DVec2) -> bool {
        let within = self.config.same_victim;
        let Some(v) = self
            .victims
            .iter_mut()
            .filter(|v| v.position.distance(from) < within)
            .min_by(|a, b| {
                a.position
                    .distance(from)
                    .total_cmp(&b.position.distance(from))
            })
        else {
            return false;
        };
        let shift = to - from;
        v.position += shift;
        v.last_seen.0 += shift;
        true
    }

    /// The blob's point in the camera's optical frame: along its pixels' directions, at the
    /// median depth the depth camera measured there.
    fn place(&self, blob: &[usize], thermal: &ThermalFrame, depth: &RgbdFrame) -> Option<DVec3> {
        let t = &thermal.intrinsics;
        let d = &depth.intrinsics;
        let mut ranges = Vec::new();
        let mut direction = DVec3::ZERO;
        for &i in blob {
            let (u, v) = ((i % t.width as usize) as f64, (i / t.width as usize) as f64);
            let ray = DVec3::new((u - t.cx) / t.fx, (v - t.cy) / t.fy, 1.0);
            direction += ray;
            let (du, dv) = (d.cx + d.fx * ray.x, d.cy + d.fy * ray.y);
            if du < 0.0 || dv < 0.0 || du >= f64::from(d.width) || dv >= f64::from(d.height) {
                continue;
            }
            let z = f64::from(depth.depth[du as usize + dv as usize * d.width as usize]);
            if z.is_finite() && z > 0.0 {
                ranges.push(z);
            }
        }
        if ranges.is_empty() {
            return None;
        }
        ranges.sort_by(f64::total_cmp);
        let z = ranges[ranges.len() / 2];
        if z > self.config.max_range {
            return None;
        }
        let ray = direction / blob.len() as f64;
        Some(DVec3::new(ray.x / ray.z * z, ray.y / ray.z * z, z))
    }
}

/// Whether a point in the camera's optical frame (m) is in the thermal camera's view, within
/// `max_range` and not hidden behind something the depth camera saw nearer. Where the depth
/// camera has no range, it is not known to be in view.
fn in_view(point: DVec3, thermal: &ThermalFrame, depth: &RgbdFrame, max_range: f64) -> bool {
    // Figures at the image's edge are cut into blobs too small to count: a margin of pixels.
    const MARGIN: f64 = 6.0;
    // A surface this much nearer than the point hides it (m): a figure's own far side does not.
    const HIDDEN_BY: f64 = 0.4;
    if point.z < 0.3 || point.z > max_range {
        return false;
    }
    let (x, y) = (point.x / point.z, point.y / point.z);
    let t = &thermal.intrinsics;
    let (u, v) = (t.cx + t.fx * x, t.cy + t.fy * y);
    if u < MARGIN
        || v < MARGIN
        || u >= f64::from(t.width) - MARGIN
        || v >= f64::from(t.height) - MARGIN
    {
        return false;
    }
    let d = &depth.intrinsics;
    let (du, dv) = (d.cx + d.fx * x, d.cy + d.fy * y);
    if du < 0.0 || dv < 0.0 || du >= f64::from(d.width) || dv >= f64::from(d.height) {
        return false;
    }
    let z = f64::from(depth.depth[du as usize + dv as usize * d.width as usize]);
    z.is_finite() && z > 0.0 && z > point.z - HIDDEN_BY
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sense::{ArmState, CameraIntrinsics};

    /// A warm figure right of the image centre, at `time`, 2 m away, and the camera looking
    /// along the robot's +x from 0.5 m up.
    fn figure_frames(time: f64) -> (ThermalFrame, RgbdFrame, Pose3) {
        let thermal_intrinsics = CameraIntrinsics::kinect(80, 60);
        let mut kelvin = vec![293.0f32; 80 * 60];
        for v in 25..35 {
            for u in 50..56 {
                kelvin[u + v * 80] = 309.0;
            }
        }
        let thermal = ThermalFrame {
            time,
            intrinsics: thermal_intrinsics,
            kelvin,
        };
        let depth = RgbdFrame {
            time,
            intrinsics: CameraIntrinsics::kinect(160, 120),
            depth: vec![2.0; 160 * 120],
            rgb: vec![[0, 0, 0]; 160 * 120],
            arm: ArmState {
                time,
                joints: [0.0; 4],
            },
        };
        let camera_in_base = Pose3::from_parts(
            DVec3::new(0.0, 0.0, 0.5),
            glam::DMat3::from_cols(DVec3::NEG_Y, DVec3::NEG_Z, DVec3::X),
        );
        (thermal, depth, camera_in_base)
    }

    /// A thermal frame without anything warm, and its depth frame, at `time`.
    fn empty_frames(time: f64) -> (ThermalFrame, RgbdFrame, Pose3) {
        let (mut thermal, depth, camera) = figure_frames(time);
        thermal.kelvin.fill(293.0);
        (thermal, depth, camera)
    }

    /// Shows the figure of [`figure_frames`] at `at` (the robot 2 m behind it, facing +x) at
    /// each of `times`; returns the victims confirmed.
    fn show(finder: &mut VictimFinder, sightings: &[(f64, DVec2)]) -> Vec<Victim> {
        let mut new = Vec::new();
        for &(time, at) in sightings {
            let (thermal, depth, camera) = figure_frames(time);
            // The figure is placed 2 m ahead and 0.4 m right of the robot (see below).
            let robot = Pose2::new(at.x - 2.0, at.y + FIGURE_RIGHT, 0.0);
            new.extend(finder.take(&thermal, &depth, robot, (0.0, 0.0), camera));
        }
        new
    }

    /// How far right of the robot the figure of [`figure_frames`] is placed (m).
    const FIGURE_RIGHT: f64 = 0.396;

    #[test]
    fn the_figure_of_the_tests_is_placed_where_show_says() {
        let mut finder = VictimFinder::new(VictimConfig::default());
        let at = DVec2::new(5.0, 3.0);
        let sightings: Vec<(f64, DVec2)> = (0..5).map(|k| (0.5 * f64::from(k), at)).collect();
        let new = show(&mut finder, &sightings);
        assert_eq!(new.len(), 1, "{new:?}");
        assert!(new[0].position.distance(at) < 0.05, "{new:?}");
    }

    #[test]
    fn a_person_walking_back_and_forth_in_and_out_of_view_is_never_a_victim() {
        let mut finder = VictimFinder::new(VictimConfig::default());
        // At 0.7 m/s between x = 1 and x = 4, seen twice a second except for 3 s in every 10
        // (the camera looks away, or they are behind a shelf): turning back, they stay within
        // the placement error for about a second.
        let walk = |t: f64| {
            let phase = (0.7 * t) % 6.0;
            DVec2::new(1.0 + if phase < 3.0 { phase } else { 6.0 - phase }, 2.0)
        };
        let sightings: Vec<(f64, DVec2)> = (0..234)
            .map(|k| 0.5 * f64::from(k))
            .filter(|t| t % 10.0 < 7.0)
            .map(|t| (t, walk(t)))
            .collect();
        let new = show(&mut finder, &sightings);
        assert!(new.is_empty(), "{new:?}");
        assert!(finder.victims().is_empty());
        assert!(finder.walkers_seen() >= 1);
        // Then they collapse where they are and lie there: a victim once they have stayed put
        // for the settling time, not before.
        let fell = walk(116.5);
        let lying: Vec<(f64, DVec2)> = (234..256).map(|k| (0.5 * f64::from(k), fell)).collect();
        let new = show(&mut finder, &lying[..19]);
        assert!(new.is_empty(), "{new:?}");
        let new = show(&mut finder, &lying[19..]);
        assert_eq!(new.len(), 1, "{new:?}");
        assert!(new[0].position.distance(fell) < 0.05);
    }

    #[test]
    fn someone_glimpsed_twice_at_one_place_long_apart_is_not_a_victim() {
        let mut finder = VictimFinder::new(VictimConfig::default());
        let at = DVec2::new(6.2, 4.2);
        // Glimpsed once crossing the room, the camera looking elsewhere since; 19.5 s on, they
        // cross the same place again (lab, frontier, seed 1).
        let new = show(
            &mut finder,
            &[(8.5, at), (28.0, at + DVec2::new(-0.05, -0.1))],
        );
        assert!(new.is_empty(), "{new:?}");
        // Seen there twice over two seconds: a victim.
        assert_eq!(show(&mut finder, &[(29.0, at), (30.0, at)]).len(), 1);
    }

    #[test]
    fn a_candidate_the_camera_looks_at_again_and_finds_cold_is_forgotten() {
        let mut finder = VictimFinder::new(VictimConfig::default());
        let at = DVec2::new(3.0, 0.0);
        show(&mut finder, &[(0.0, at), (0.5, at), (1.0, at)]);
        // The same view, nothing warm in it: whoever it was has gone.
        let (thermal, depth, camera) = empty_frames(1.5);
        let robot = Pose2::new(at.x - 2.0, at.y + FIGURE_RIGHT, 0.0);
        finder.take(&thermal, &depth, robot, (0.0, 0.0), camera);
        // Seen again from 2.0 s: not a victim on its 3rd sighting since (the 6th in all) ...
        let again: Vec<(f64, DVec2)> = (4..9).map(|k| (0.5 * f64::from(k), at)).collect();
        assert!(show(&mut finder, &again[..3]).is_empty());
        // ... but two seconds on.
        assert_eq!(show(&mut finder, &again[3..]).len(), 1);
        // A candidate the camera cannot see (behind a wall nearer than it) is kept.
        let mut finder = VictimFinder::new(VictimConfig::default());
        show(&mut finder, &[(0.0, at), (0.5, at), (1.0, at)]);
        let (thermal, mut depth, camera) = empty_frames(1.5);
        depth.depth.fill(1.0);
        finder.take(&thermal, &depth, robot, (0.0, 0.0), camera);
        assert_eq!(
            show(&mut finder, &[(2.0, at)]).len(),
            1,
            "kept while hidden"
        );
    }

    #[test]
    fn a_person_walking_through_the_view_is_not_a_victim_and_one_standing_is() {
        let mut finder = VictimFinder::new(VictimConfig::default());
        // The robot keeps pace with someone walking at 1.2 m/s, seen twice a second.
        let mut found = 0;
        for k in 0..12 {
            let time = 0.5 * f64::from(k);
            let (thermal, depth, camera) = figure_frames(time);
            let robot = Pose2::new(1.2 * time, 0.0, 0.0);
            found += finder
                .take(&thermal, &depth, robot, (0.0, 0.0), camera)
                .len();
        }
        assert_eq!(found, 0, "{:?}", finder.victims());
        assert_eq!(finder.walkers_seen(), 1);
        // Someone seen a minute later 3 m on, standing still for 2 s, is a victim.
        let robot = Pose2::new(1.2 * 5.5 + 3.0, 0.0, 0.0);
        let mut new = Vec::new();
        for k in 0..5 {
            let (thermal, depth, camera) = figure_frames(66.0 + 0.5 * f64::from(k));
            new.extend(finder.take(&thermal, &depth, robot, (0.0, 0.0), camera));
        }
        assert_eq!(new.len(), 1);
        assert_eq!(finder.victims().len(), 1);
    }

    #[test]
    fn a_placement_that_ranged_past_a_victim_lying_still_does_not_move_it() {
        let mut finder = VictimFinder::new(VictimConfig::default());
        let robot = Pose2::new(0.0, 0.0, 0.0);
        for k in 0..5 {
            let (thermal, depth, camera) = figure_frames(0.5 * f64::from(k));
            finder.take(&thermal, &depth, robot, (0.0, 0.0), camera);
        }
        let placed = finder.victims()[0].position;
        // Half a second on, the depth along the blob hits the wall 1.3 m behind the figure,
        // three times: along the victim's line of sight, so that victim, not another.
        for k in 5..8 {
            let (thermal, mut depth, camera) = figure_frames(0.5 * f64::from(k));
            depth.depth.fill(3.3);
            finder.take(&thermal, &depth, robot, (0.0, 0.0), camera);
        }
        assert_eq!(finder.victims().len(), 1, "{:?}", finder.victims());
        let v = finder.victims()[0];
        assert!(v.position.distance(placed) < 1e-9, "{placed:?} → {v:?}");
        assert!((v.position.x - 2.0).abs() < 0.1, "{v:?}");
    }

    #[test]
    fn a_warm_blob_is_placed_by_the_depth_along_its_direction_and_reported_once() {
        let (mut thermal, depth, camera_in_base) = figure_frames(0.0);
        // One hot pixel alone: noise, not a victim.
        thermal.kelvin[5 + 5 * 80] = 320.0;
        let mut finder = VictimFinder::new(VictimConfig::default());
        let mut new = Vec::new();
        for k in 0..5 {
            thermal.time = 0.5 * f64::from(k);
            let got = finder.take(
                &thermal,
                &depth,
                Pose2::new(1.0, 1.0, 0.0),
                (0.0, 0.0),
                camera_in_base,
            );
            // A victim once seen in one place for two seconds, not before.
            assert_eq!(
                got.len(),
                usize::from(k == 4),
                "at {} s: {got:?}",
                thermal.time
            );
            new.extend(got);
        }
        let v = new[0];
        // 2 m ahead, a little to the right (image right is the robot's −y).
        assert!((v.position.x - 3.0).abs() < 0.05, "{v:?}");
        assert!(v.position.y < 1.0 && v.position.y > 0.5, "{v:?}");
        assert!((v.position.y - (1.0 - FIGURE_RIGHT)).abs() < 0.05, "{v:?}");
        // Seen again: the same victim.
        thermal.time = 3.0;
        let again = finder.take(
            &thermal,
            &depth,
            Pose2::new(1.0, 1.0, 0.0),
            (0.0, 0.0),
            camera_in_base,
        );
        assert!(again.is_empty());
        assert_eq!(finder.victims().len(), 1);
        assert_eq!(finder.victims()[0].seen, 6);
    }

    #[test]
    fn a_victim_moves_with_the_path_it_was_seen_from_and_is_not_found_twice() {
        let mut finder = VictimFinder::new(VictimConfig::default());
        let robot = Pose2::new(0.0, 0.0, 0.0);
        let mut first = Vec::new();
        for k in 0..5 {
            let (thermal, depth, camera) = figure_frames(1.0 + 0.5 * f64::from(k));
            first.extend(finder.take(&thermal, &depth, robot, (0.0, 0.0), camera));
        }
        assert_eq!(first.len(), 1);
        let at = first[0].position;
        // SLAM learns that the robot stood 1.5 m further along x when it saw it: the victim
        // moves, and the same sighting from the corrected pose is the same victim.
        let shift = DVec2::new(1.5, 0.0);
        assert!(!finder.moved(at + DVec2::new(3.0, 0.0), at + shift));
        assert!(finder.moved(at, at + shift));
        assert!(finder.victims()[0].position.distance(at + shift) < 1e-9);
        let corrected = Pose2::new(1.5, 0.0, 0.0);
        for k in 0..5 {
            let (thermal, depth, camera) = figure_frames(30.0 + 0.5 * f64::from(k));
            let again = finder.take(&thermal, &depth, corrected, (0.0, 0.0), camera);
            assert!(again.is_empty(), "found twice: {again:?}");
        }
        assert_eq!(finder.victims().len(), 1);
    }
}
