//! Loop detection from the robot's own path (ALGORITHMS §5.2): a wall follower circling an island
//! comes back to where it was, going the same way. The path is kept as a pose every few
//! centimetres; a loop is when the robot is near a kept pose that is old enough, far enough back
//! along the path (so dithering on the spot is not a loop) and was passed heading about the same
//! way.

use crate::geom::{Pose2, normalize_angle};
use glam::DVec2;
use serde::{Deserialize, Serialize};

/// The detector's parameters (`[loops]`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct LoopConfig {
    /// Path spacing of the kept poses (m).
    pub spacing: f64,
    /// How near a kept pose counts as back there (m).
    pub radius: f64,
    /// How old the kept pose must be (s).
    pub min_age: f64,
    /// How far back along the path it must be (m).
    pub min_path: f64,
    /// Largest heading difference that counts as the same way (rad).
    pub max_heading_difference: f64,
    /// The path in between must have gone at least this far from the spot (m): going round
    /// something, not dithering in place.
    pub min_excursion: f64,
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            spacing: 0.1,
            radius: 0.5,
            min_age: 30.0,
            min_path: 5.0,
            max_heading_difference: 45f64.to_radians(),
            min_excursion: 1.5,
        }
    }
}

#[derive(Clone, Copy, Debug)]
struct Kept {
    time: f64,
    pose: Pose2,
    /// Path length driven when it was kept (m).
    path: f64,
}

/// A loop found: where the robot is back.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopFound {
    /// When it was there before (s).
    pub since: f64,
    /// Path length of the loop (m).
    pub length: f64,
    /// Where (m).
    pub at: DVec2,
}

/// The robot's path, and the loops in it.
#[derive(Clone, Debug)]
pub struct LoopDetector {
    config: LoopConfig,
    kept: Vec<Kept>,
    path: f64,
    last: Option<Pose2>,
    /// Poses before this index are ignored (a loop already handled is not found again).
    horizon: usize,
}

impl LoopDetector {
    /// An empty path.
    pub fn new(config: LoopConfig) -> Self {
        Self {
            config,
            kept: Vec::new(),
            path: 0.0,
            last: None,
            horizon: 0,
        }
    }

    /// Path length so far (m).
    pub fn path_length(&self) -> f64 {
        self.path
    }

    /// The kept poses, oldest first.
    pub fn poses(&self) -> impl Iterator<Item = Pose2> + '_ {
        self.kept.iter().map(|k| k.pose)
    }

    /// Whether the path has come within `radius` (m) of `p`.
    pub fn passed_near(&self, p: DVec2, radius: f64) -> bool {
        self.kept
            .iter()
            .any(|k| k.pose.position().distance_squared(p) <= radius * radius)
    }

    /// Forgets the loops so far: after an escape the old path is not a loop again.
    pub fn reset(&mut self) {
        self.horizon = self.kept.len();
    }

    /// Takes the robot's pose at `time`; a loop if it is back where it was.
    pub fn update(&mut self, time: f64, pose: Pose2) -> Option<LoopFound> {
        if let Some(last) = self.last {
            self.path += last.position().distance(pose.position());
        }
        self.last = Some(pose);
        let due = self
            .kept
            .last()
            .is_none_or(|k| k.pose.position().distance(pose.position()) >= self.config.spacing);
        if !due {
            return None;
        }
        let c = &self.config;
        let here = pose.position();
        let candidates = &self.kept[self.horizon..];
        let found = candidates.iter().enumerate().find(|(i, k)| {
            time - k.time >= c.min_age
                && self.path - k.path >= c.min_path
                && k.pose.position().distance(here) <= c.radius
                && normalize_angle(k.pose.theta - pose.theta).abs() <= c.max_heading_difference
                && candidates[*i..]
                    .iter()
                    .any(|later| later.pose.position().distance(here) >= c.min_excursion)
        });
        let found = found.map(|(_, k)| k);
        let result = found.map(|k| LoopFound {
            since: k.time,
            length: self.path - k.path,
            at: pose.position(),
        });
        self.kept.push(Kept {
            time,
            pose,
            path: self.path,
        });
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn circling_an_island_is_a_loop_and_dithering_is_not() {
        let mut d = LoopDetector::new(LoopConfig::default());
        // Dithering back and forth on the spot for a minute: never a loop.
        for k in 0..600 {
            let t = k as f64 * 0.1;
            let x = 0.3 * (t * 0.5).sin();
            assert!(d.update(t, Pose2::new(x, 0.0, 0.0)).is_none(), "at {t}");
        }
        // Round a 3 m radius island at 0.3 m/s, anticlockwise.
        let mut found = None;
        for k in 0..2000 {
            let t = 60.0 + k as f64 * 0.1;
            let a = 0.1 * (t - 60.0);
            let pose = Pose2::new(3.0 * a.cos() + 10.0, 3.0 * a.sin() + 3.0, a + PI / 2.0);
            if let Some(f) = d.update(t, pose) {
                found = Some((t, f));
                break;
            }
        }
        let (t, f) = found.expect("the loop is found");
        // One lap is 18.8 m, 63 s: found about then, not before.
        assert!((60.0 + 60.0..60.0 + 70.0).contains(&t), "found at {t}");
        assert!(f.length > 15.0, "{f:?}");
        // Once handled, the same lap is not a loop again at once.
        d.reset();
        let a = 0.1 * (t + 0.2 - 60.0);
        let pose = Pose2::new(3.0 * a.cos() + 10.0, 3.0 * a.sin() + 3.0, a + PI / 2.0);
        assert!(d.update(t + 0.2, pose).is_none());
    }

    #[test]
    fn coming_back_the_other_way_is_not_a_loop() {
        let mut d = LoopDetector::new(LoopConfig::default());
        // Down a 10 m corridor and back: the same places, heading the other way.
        let mut t = 0.0;
        for k in 0..=100 {
            d.update(t, Pose2::new(k as f64 * 0.1, 0.0, 0.0));
            t += 0.5;
        }
        for k in (0..=100).rev() {
            assert!(d.update(t, Pose2::new(k as f64 * 0.1, 0.0, PI)).is_none());
            t += 0.5;
        }
    }
}
