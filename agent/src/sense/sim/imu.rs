//! The IMU: roll and pitch (from the accelerometers, so noisy and slightly biased) and the gyro's
//! yaw rate with a bias.

use crate::rng::Rng;
use crate::sense::Imu;
use serde::{Deserialize, Serialize};

/// IMU parameters.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ImuConfig {
    /// Readings per second.
    pub rate_hz: f64,
    /// Noise of roll and pitch (rad).
    pub attitude_noise: f64,
    /// Standard deviation of the constant roll/pitch bias drawn per run (rad).
    pub attitude_bias_sigma: f64,
    /// Noise of the yaw rate (rad/s).
    pub gyro_noise: f64,
    /// Standard deviation of the constant gyro bias drawn per run (rad/s).
    pub gyro_bias_sigma: f64,
}

impl Default for ImuConfig {
    fn default() -> Self {
        Self {
            rate_hz: 100.0,
            attitude_noise: 0.5f64.to_radians(),
            attitude_bias_sigma: 0.2f64.to_radians(),
            gyro_noise: 0.01,
            gyro_bias_sigma: 0.002,
        }
    }
}

/// An IMU with its biases drawn once.
#[derive(Clone, Debug)]
pub struct ImuModel {
    config: ImuConfig,
    bias: [f64; 3],
}

impl ImuModel {
    /// A model with biases drawn from `rng`.
    pub fn new(config: ImuConfig, rng: &mut Rng) -> Self {
        let bias = [
            rng.normal(config.attitude_bias_sigma),
            rng.normal(config.attitude_bias_sigma),
            rng.normal(config.gyro_bias_sigma),
        ];
        Self { config, bias }
    }

    /// The configuration.
    pub fn config(&self) -> &ImuConfig {
        &self.config
    }

    /// A reading of the true roll, pitch and yaw rate.
    pub fn read(&self, time: f64, roll: f64, pitch: f64, yaw_rate: f64, rng: &mut Rng) -> Imu {
        let c = &self.config;
        Imu {
            time,
            roll: roll + self.bias[0] + rng.normal(c.attitude_noise),
            pitch: pitch + self.bias[1] + rng.normal(c.attitude_noise),
            yaw_rate: yaw_rate + self.bias[2] + rng.normal(c.gyro_noise),
        }
    }
}
