//! Wheel (track) encoders and the odometry integrated from them: systematic scale errors per side
//! and tick quantisation on top of the slip the robot model adds, so odometry is realistically bad.

use super::robot::TrackMotion;
use crate::geom::{Pose2, normalize_angle};
use crate::rng::Rng;
use crate::sense::Odometry;
use serde::{Deserialize, Serialize};

/// Encoder and odometry parameters.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct EncoderConfig {
    /// Odometry messages per second.
    pub rate_hz: f64,
    /// Standard deviation of each side's scale error (fraction), drawn once per run.
    pub scale_error_sigma: f64,
    /// Encoder resolution (ticks per metre of track travel).
    pub ticks_per_metre: f64,
    /// Track width the odometry assumes (m).
    pub track_width: f64,
}

impl Default for EncoderConfig {
    fn default() -> Self {
        Self {
            rate_hz: 50.0,
            scale_error_sigma: 0.003,
            ticks_per_metre: 4000.0,
            track_width: 0.42,
        }
    }
}

/// Integrates encoder ticks into an odometry pose.
#[derive(Clone, Debug)]
pub struct Encoders {
    config: EncoderConfig,
    scale: [f64; 2],
    fraction: [f64; 2],
    pose: Pose2,
    travelled: [f64; 2],
    window: [f64; 2],
    window_time: f64,
    distance: f64,
}

impl Encoders {
    /// Encoders with their scale errors drawn from `rng`.
    pub fn new(config: EncoderConfig, rng: &mut Rng) -> Self {
        let scale = [
            1.0 + rng.normal(config.scale_error_sigma),
            1.0 + rng.normal(config.scale_error_sigma),
        ];
        Self {
            config,
            scale,
            fraction: [0.0; 2],
            pose: Pose2::default(),
            travelled: [0.0; 2],
            window: [0.0; 2],
            window_time: 0.0,
            distance: 0.0,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &EncoderConfig {
        &self.config
    }

    /// Counts the ticks of one physics step and integrates them.
    pub fn integrate(&mut self, tracks: &TrackMotion, dt: f64) {
        let mut measured = [0.0; 2];
        for (side, speed) in [tracks.left, tracks.right].into_iter().enumerate() {
            let ticks =
                speed * dt * self.scale[side] * self.config.ticks_per_metre + self.fraction[side];
            let whole = ticks.trunc();
            self.fraction[side] = ticks - whole;
            measured[side] = whole / self.config.ticks_per_metre;
            self.travelled[side] += measured[side];
            self.window[side] += measured[side];
        }
        self.window_time += dt;
        let forward = (measured[0] + measured[1]) / 2.0;
        let turn = (measured[1] - measured[0]) / self.config.track_width;
        let mid = self.pose.theta + turn / 2.0;
        self.pose.x += forward * mid.cos();
        self.pose.y += forward * mid.sin();
        self.pose.theta = normalize_angle(self.pose.theta + turn);
        self.distance += forward.abs();
    }

    /// The integrated odometry pose now.
    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// Distance the odometry believes was driven (m).
    pub fn distance(&self) -> f64 {
        self.distance
    }

    /// The odometry reading now; speeds are averaged since the last reading.
    pub fn read(&mut self, time: f64) -> Odometry {
        let dt = self.window_time.max(1e-9);
        let reading = Odometry {
            time,
            pose: self.pose,
            linear_velocity: (self.window[0] + self.window[1]) / 2.0 / dt,
            angular_velocity: (self.window[1] - self.window[0]) / self.config.track_width / dt,
        };
        self.window = [0.0; 2];
        self.window_time = 0.0;
        reading
    }
}
