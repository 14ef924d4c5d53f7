//! Victims seen by the thermal camera: pixels well above the ambient temperature, grouped into
//! blobs; each blob is placed in the map by the depth camera's range along its direction (the two
//! cameras share the arm's mount), and blobs near a victim already found are the same victim.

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
    /// Blobs this near a victim already found are that victim (m).
    pub same_victim: f64,
    /// A person may walk this fast (m/s): a blob within `placement_error` plus that far, since
    /// then, of where a victim was last seen is that person moved on, not another victim ...
    pub walking_speed: f64,
    /// ... for this long after the last sighting (s): one seen again later elsewhere may be
    /// someone else.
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
        }
    }
}

/// A victim found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Victim {
    /// Position (m, map frame), the mean of its sightings since it last moved.
    pub position: DVec2,
    /// Sightings since it last moved.
    pub seen: usize,
    /// Where (m) and when (s) it was last seen.
    pub last_seen: (DVec2, f64),
    /// Warmest pixel seen (K).
    pub temperature: f64,
}

/// The victims found so far.
#[derive(Clone, Debug, Default)]
pub struct VictimFinder {
    config: VictimConfig,
    victims: Vec<Victim>,
}

impl VictimFinder {
    /// None found yet.
    pub fn new(config: VictimConfig) -> Self {
        Self {
            config,
            victims: Vec::new(),
        }
    }

    /// The victims found.
    pub fn victims(&self) -> &[Victim] {
        &self.victims
    }

    /// Takes a thermal frame and the depth frame taken with it (the same mount, the same time),
    /// with the robot at `robot` tilted by `attitude` (roll, pitch) and the camera at
    /// `camera_in_base`; returns the victims seen for the first time.
    pub fn take(
        &mut self,
        thermal: &ThermalFrame,
        depth: &RgbdFrame,
        robot: Pose2,
        attitude: (f64, f64),
        camera_in_base: Pose3,
    ) -> Vec<Victim> {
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
        let base = Pose3::from_xyz_rpy(robot.x, robot.y, 0.0, attitude.0, attitude.1, robot.theta);
        let camera = base.compose(&camera_in_base);
        let mut seen = vec![false; w * h];
        let mut new = Vec::new();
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
            let position = DVec2::new(world.x, world.y);
            let temperature = blob
                .iter()
                .map(|&i| f64::from(thermal.kelvin[i]))
                .fold(f64::MIN, f64::max);
            let c = &self.config;
            let time = thermal.time;
            let nearest = |victims: &[Victim], distance: &dyn Fn(&Victim) -> Option<f64>| {
                victims
                    .iter()
                    .enumerate()
                    .filter_map(|(i, v)| distance(v).map(|d| (i, d)))
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .map(|(i, _)| i)
            };
            // Where a victim already is comes first: someone walking past one lying still must
            // not carry that one's record off with them.
            let still = nearest(&self.victims, &|v| {
                let d = v.position.distance(position);
                (d < c.same_victim).then_some(d)
            });
            let walked_on = || {
                nearest(&self.victims, &|v| {
                    let (last, at) = v.last_seen;
                    let since = time - at;
                    let reach = c.placement_error + c.walking_speed * since;
                    let d = last.distance(position);
                    (since >= 0.0 && since <= c.track_time && d < reach).then_some(d)
                })
            };
            match still
                .map(|i| (i, false))
                .or_else(|| walked_on().map(|i| (i, true)))
            {
                Some((i, moved)) => {
                    let v = &mut self.victims[i];
                    if moved {
                        // Walked on: where it is now.
                        v.position = position;
                        v.seen = 1;
                    } else {
                        // Still where it was: the mean of the sightings places it best.
                        v.position =
                            (v.position * v.seen as f64 + position) / (v.seen as f64 + 1.0);
                        v.seen += 1;
                    }
                    v.temperature = v.temperature.max(temperature);
                    v.last_seen = (position, time);
                }
                None => {
                    let v = Victim {
                        position,
                        seen: 1,
                        temperature,
                        last_seen: (position, time),
                    };
                    self.victims.push(v);
                    new.push(v);
                }
            }
        }
        new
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

    #[test]
    fn a_person_walking_through_the_view_is_one_victim_that_follows_them() {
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
        assert_eq!(found, 1, "{:?}", finder.victims());
        let v = finder.victims()[0];
        let last = 1.2 * 5.5 + 2.0;
        assert!((v.last_seen.0.x - last).abs() < 0.05, "{v:?}");
        assert!((v.position.x - last).abs() < 1.0, "{v:?}");
        // Someone seen a minute later 3 m on is not that person.
        let (thermal, depth, camera) = figure_frames(66.0);
        let robot = Pose2::new(1.2 * 5.5 + 3.0, 0.0, 0.0);
        let new = finder.take(&thermal, &depth, robot, (0.0, 0.0), camera);
        assert_eq!(new.len(), 1);
        assert_eq!(finder.victims().len(), 2);
    }

    #[test]
    fn a_placement_that_ranged_past_a_victim_lying_still_does_not_move_it() {
        let mut finder = VictimFinder::new(VictimConfig::default());
        let robot = Pose2::new(0.0, 0.0, 0.0);
        for k in 0..3 {
            let (thermal, depth, camera) = figure_frames(0.5 * f64::from(k));
            finder.take(&thermal, &depth, robot, (0.0, 0.0), camera);
        }
        let placed = finder.victims()[0].position;
        // Half a second on, the depth along the blob hits the wall 1.3 m behind the figure.
        let (thermal, mut depth, camera) = figure_frames(1.5);
        depth.depth.fill(3.3);
        finder.take(&thermal, &depth, robot, (0.0, 0.0), camera);
        let v = finder.victims()[0];
        assert!(v.position.distance(placed) < 1e-9, "{placed:?} → {v:?}");
        assert!((v.position.x - 2.0).abs() < 0.1, "{v:?}");
    }

    #[test]
    fn a_warm_blob_is_placed_by_the_depth_along_its_direction_and_seen_once() {
        let (mut thermal, depth, camera_in_base) = figure_frames(0.0);
        // One hot pixel alone: noise, not a victim.
        thermal.kelvin[5 + 5 * 80] = 320.0;
        let mut finder = VictimFinder::new(VictimConfig::default());
        let new = finder.take(
            &thermal,
            &depth,
            Pose2::new(1.0, 1.0, 0.0),
            (0.0, 0.0),
            camera_in_base,
        );
        assert_eq!(new.len(), 1, "{new:?}");
        let v = new[0];
        // 2 m ahead, a little to the right (image right is the robot's −y).
        assert!((v.position.x - 3.0).abs() < 0.05, "{v:?}");
        assert!(v.position.y < 1.0 && v.position.y > 0.5, "{v:?}");
        // Seen again: the same victim.
        let again = finder.take(
            &thermal,
            &depth,
            Pose2::new(1.0, 1.0, 0.0),
            (0.0, 0.0),
            camera_in_base,
        );
        assert!(again.is_empty());
        assert_eq!(finder.victims().len(), 1);
        assert_eq!(finder.victims()[0].seen, 2);
    }

    #[test]
    fn a_victim_moves_with_the_path_it_was_seen_from_and_is_not_found_twice() {
        let (thermal, depth, camera) = figure_frames(1.0);
        let mut finder = VictimFinder::new(VictimConfig::default());
        let robot = Pose2::new(0.0, 0.0, 0.0);
        let first = finder.take(&thermal, &depth, robot, (0.0, 0.0), camera);
        assert_eq!(first.len(), 1);
        let at = first[0].position;
        // SLAM learns that the robot stood 1.5 m further along x when it saw it: the victim
        // moves, and the same sighting from the corrected pose is the same victim.
        let shift = DVec2::new(1.5, 0.0);
        assert!(!finder.moved(at + DVec2::new(3.0, 0.0), at + shift));
        assert!(finder.moved(at, at + shift));
        assert!(finder.victims()[0].position.distance(at + shift) < 1e-9);
        let (thermal, depth, camera) = figure_frames(30.0);
        let corrected = Pose2::new(1.5, 0.0, 0.0);
        let again = finder.take(&thermal, &depth, corrected, (0.0, 0.0), camera);
        assert!(again.is_empty(), "found twice: {again:?}");
        assert_eq!(finder.victims().len(), 1);
    }
}
