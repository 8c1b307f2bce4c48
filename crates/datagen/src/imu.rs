//! IMU model: what the robot's 6-axis sensor reports of the simulated motion.
//!
//! Gyro: body rates of the total motion (slow dynamics and wingbeat undulation) plus a bias
//! that starts random and walks, white sensor noise, and broadband vibration while the
//! wings beat; clipped to the sensor range. Accelerometer: specific force (gravity plus the
//! flapping-induced acceleration) plus noise and vibration, clipped likewise. The vibration
//! terms stand for what the real logs show beyond the phase-locked wingbeat harmonics (servo
//! buzz, stroke-to-stroke variation) and are calibrated to them.

use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::simulator::Motion;

/// Sensor settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuConfig {
    /// White gyro noise, deg/s per sample.
    pub gyro_noise_dps: f32,
    /// Standard deviation of each axis's bias at power-up, deg/s.
    pub gyro_bias_dps: f32,
    /// Bias random walk, deg/s per √s.
    pub gyro_bias_walk_dps_per_sqrt_s: f32,
    /// White accelerometer noise, g per sample.
    pub acc_noise_g: f32,
    /// Broadband vibration while flapping at the nominal amplitude, per body axis.
    pub vibration_gyro_dps: [f32; 3],
    pub vibration_acc_g: [f32; 3],
    /// Full-scale ranges.
    pub gyro_range_dps: f32,
    pub acc_range_g: f32,
}

impl ImuConfig {
    /// Checks ranges and noise levels; keys relative to the `imu` table.
    pub fn validate(&self) -> Result<(), crate::simulator::InvalidValue> {
        let non_negative = |v: f32| v.is_finite() && v >= 0.0;
        let checks = [
            (non_negative(self.gyro_noise_dps), "gyro_noise_dps"),
            (non_negative(self.gyro_bias_dps), "gyro_bias_dps"),
            (non_negative(self.gyro_bias_walk_dps_per_sqrt_s), "gyro_bias_walk_dps_per_sqrt_s"),
            (non_negative(self.acc_noise_g), "acc_noise_g"),
            (self.vibration_gyro_dps.iter().all(|v| non_negative(*v)), "vibration_gyro_dps"),
            (self.vibration_acc_g.iter().all(|v| non_negative(*v)), "vibration_acc_g"),
        ];
        for (ok, key) in checks {
            if !ok {
                return Err(crate::simulator::InvalidValue { key: key.to_owned(), expected: "finite and ≥ 0" });
            }
        }
        for (value, key) in [(self.gyro_range_dps, "gyro_range_dps"), (self.acc_range_g, "acc_range_g")] {
            if !(value.is_finite() && value > 0.0) {
                return Err(crate::simulator::InvalidValue { key: key.to_owned(), expected: "finite and > 0" });
            }
        }
        Ok(())
    }

    /// A sensor with its power-up bias drawn from `rng`.
    pub fn init(&self, rng: &mut impl Rng) -> Imu {
        let bias = [0; 3].map(|_| self.gyro_bias_dps * rng.sample::<f32, _>(StandardNormal));
        Imu { config: *self, bias_dps: bias }
    }
}

/// One raw sensor reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuReading {
    pub gyro_dps: [f32; 3],
    pub acc_g: [f32; 3],
}

/// Sensor state (the bias).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Imu {
    config: ImuConfig,
    bias_dps: [f32; 3],
}

impl Imu {
    /// Reads `motion`; `vibration_scale` is the stroke amplitude relative to nominal (0 while
    /// parked); the bias walks over `period_s` since the last reading.
    pub fn read(&mut self, motion: &Motion, vibration_scale: f32, period_s: f32, rng: &mut impl Rng) -> ImuReading {
        let c = &self.config;
        let walk = c.gyro_bias_walk_dps_per_sqrt_s * period_s.sqrt();
        let mut normal = || rng.sample::<f32, _>(StandardNormal);
        let mut gyro = [0.0; 3];
        let mut acc = [0.0; 3];
        for axis in 0..3 {
            self.bias_dps[axis] += walk * normal();
            let noise = c.gyro_noise_dps * normal() + vibration_scale * c.vibration_gyro_dps[axis] * normal();
            gyro[axis] =
                (motion.rate_dps[axis] + self.bias_dps[axis] + noise).clamp(-c.gyro_range_dps, c.gyro_range_dps);
            let noise = c.acc_noise_g * normal() + vibration_scale * c.vibration_acc_g[axis] * normal();
            acc[axis] = (motion.specific_force_g[axis] + noise).clamp(-c.acc_range_g, c.acc_range_g);
        }
        ImuReading { gyro_dps: gyro, acc_g: acc }
    }

    /// Current gyro bias, deg/s.
    pub fn bias_dps(&self) -> [f32; 3] {
        self.bias_dps
    }
}

/// The AirPulse logger's storage of a gyro rate: int16 of rate × 100, which wraps with a
/// period of 655.36 deg/s and quantises to 0.01 deg/s.
pub fn logger_storage_dps(rate_dps: f32) -> f32 {
    let counts = (f64::from(rate_dps) * 100.0).round() as i64;
    ((counts + 32768).rem_euclid(65536) - 32768) as f32 / 100.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logger_storage_wraps_and_quantises() {
        assert_eq!(logger_storage_dps(12.345), 12.35);
        assert_eq!(logger_storage_dps(327.67), 327.67);
        assert_eq!(logger_storage_dps(327.68), -327.68);
        assert!((logger_storage_dps(500.0) - (500.0 - 655.36)).abs() < 1e-3);
        assert!((logger_storage_dps(1000.0) - (1000.0 - 2.0 * 655.36)).abs() < 1e-3);
        assert!((logger_storage_dps(-1250.0) - (-1250.0 + 2.0 * 655.36)).abs() < 1e-3);
    }
}
