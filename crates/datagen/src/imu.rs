//! IMU model: what the robot's 6-axis sensor reports of the simulated motion.
//!
//! Gyro: body rates of the total motion (slow dynamics and wingbeat undulation) plus a bias
//! that starts random and walks, white sensor noise, and broadband vibration while the
//! wings beat; clipped to the sensor range. Accelerometer: specific force (gravity plus the
//! flapping-induced acceleration) plus noise and vibration, clipped likewise. The vibration
//! terms stand for what the real logs show beyond the phase-locked wingbeat harmonics (servo
//! buzz, stroke-to-stroke variation) and are calibrated to them; impulses (a sample now and
//! then carrying a large Gaussian kick) make the flapping signals heavy-tailed, as the real
//! ones are. Each flight scales its noise, vibration and impulse levels by one draw
//! (`ImuConfig::randomised`).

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
    /// Probability that a sample of one axis carries an impulse while flapping, per sample.
    pub impulse_probability: f32,
    /// Standard deviation of an impulse at the nominal amplitude, deg/s and g, per body axis.
    pub impulse_gyro_dps: [f32; 3],
    pub impulse_acc_g: [f32; 3],
    /// Per-flight relative standard deviation of the noise, vibration and impulse levels
    /// (one draw per flight scales them all), fraction.
    pub flight_noise_variation: f32,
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
            (self.impulse_gyro_dps.iter().all(|v| non_negative(*v)), "impulse_gyro_dps"),
            (self.impulse_acc_g.iter().all(|v| non_negative(*v)), "impulse_acc_g"),
            (non_negative(self.flight_noise_variation), "flight_noise_variation"),
        ];
        for (ok, key) in checks {
            if !ok {
                return Err(crate::simulator::InvalidValue { key: key.to_owned(), expected: "finite and ≥ 0" });
            }
        }
        if !(0.0..=1.0).contains(&self.impulse_probability) {
            return Err(crate::simulator::InvalidValue {
                key: "impulse_probability".to_owned(),
                expected: "in [0, 1]",
            });
        }
        for (value, key) in [(self.gyro_range_dps, "gyro_range_dps"), (self.acc_range_g, "acc_range_g")] {
            if !(value.is_finite() && value > 0.0) {
                return Err(crate::simulator::InvalidValue { key: key.to_owned(), expected: "finite and > 0" });
            }
        }
        Ok(())
    }

    /// This flight's sensor: noise, vibration and impulse levels scaled by one draw of
    /// `1 + flight_noise_variation·N(0, 1)` (at least 0).
    /// Without variation it draws nothing (a flight's stream is the one it had without it).
    pub fn randomised(&self, rng: &mut impl Rng) -> ImuConfig {
        if self.flight_noise_variation == 0.0 {
            return *self;
        }
        let scale = (1.0 + self.flight_noise_variation * rng.sample::<f32, _>(StandardNormal)).max(0.0);
        let scaled = |v: [f32; 3]| v.map(|x| x * scale);
        ImuConfig {
            gyro_noise_dps: self.gyro_noise_dps * scale,
            acc_noise_g: self.acc_noise_g * scale,
            vibration_gyro_dps: scaled(self.vibration_gyro_dps),
            vibration_acc_g: scaled(self.vibration_acc_g),
            impulse_gyro_dps: scaled(self.impulse_gyro_dps),
            impulse_acc_g: scaled(self.impulse_acc_g),
            ..*self
        }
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
    pub fn read<R: Rng>(&mut self, motion: &Motion, vibration_scale: f32, period_s: f32, rng: &mut R) -> ImuReading {
        let c = &self.config;
        let walk = c.gyro_bias_walk_dps_per_sqrt_s * period_s.sqrt();
        let mut gyro = [0.0; 3];
        let mut acc = [0.0; 3];
        // An impulse on this sample and axis (only drawn while flapping).
        let impulse = |std: f32, rng: &mut R| {
            let hit = vibration_scale > 0.0 && std > 0.0 && rng.random::<f32>() < c.impulse_probability;
            if hit { vibration_scale * std * rng.sample::<f32, _>(StandardNormal) } else { 0.0 }
        };
        for axis in 0..3 {
            let mut normal = || rng.sample::<f32, _>(StandardNormal);
            self.bias_dps[axis] += walk * normal();
            let noise = c.gyro_noise_dps * normal() + vibration_scale * c.vibration_gyro_dps[axis] * normal();
            let noise = noise + impulse(c.impulse_gyro_dps[axis], rng);
            gyro[axis] =
                (motion.rate_dps[axis] + self.bias_dps[axis] + noise).clamp(-c.gyro_range_dps, c.gyro_range_dps);
            let mut normal = || rng.sample::<f32, _>(StandardNormal);
            let noise = c.acc_noise_g * normal() + vibration_scale * c.vibration_acc_g[axis] * normal();
            let noise = noise + impulse(c.impulse_acc_g[axis], rng);
            acc[axis] = (motion.specific_force_g[axis] + noise).clamp(-c.acc_range_g, c.acc_range_g);
        }
        ImuReading { gyro_dps: gyro, acc_g: acc }
    }

    /// `reading` plus `gain` times `extra` (gyro x, y, z in deg/s, then accelerometer in g),
    /// clipped to the ranges.
    pub fn perturbed(&self, reading: ImuReading, extra: [f32; 6], gain: f32) -> ImuReading {
        let c = &self.config;
        ImuReading {
            gyro_dps: std::array::from_fn(|a| {
                (reading.gyro_dps[a] + gain * extra[a]).clamp(-c.gyro_range_dps, c.gyro_range_dps)
            }),
            acc_g: std::array::from_fn(|a| {
                (reading.acc_g[a] + gain * extra[3 + a]).clamp(-c.acc_range_g, c.acc_range_g)
            }),
        }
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
    use rand::SeedableRng;
    use rand::rngs::StdRng;

    fn flapping_gyro_x(config: &ImuConfig, seed: u64) -> Vec<f64> {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut imu = config.randomised(&mut rng).init(&mut rng);
        let motion = Motion { attitude_deg: [0.0; 3], rate_dps: [0.0; 3], specific_force_g: [0.0, 0.0, 1.0] };
        (0..50_000).map(|_| f64::from(imu.read(&motion, 1.0, 0.01, &mut rng).gyro_dps[0])).collect()
    }

    #[test]
    fn impulses_make_the_flapping_imu_heavy_tailed_and_flights_differ() {
        let gaussian = ImuConfig {
            gyro_noise_dps: 0.0,
            gyro_bias_dps: 0.0,
            gyro_bias_walk_dps_per_sqrt_s: 0.0,
            acc_noise_g: 0.0,
            vibration_gyro_dps: [10.0; 3],
            vibration_acc_g: [0.0; 3],
            impulse_probability: 0.0,
            impulse_gyro_dps: [0.0; 3],
            impulse_acc_g: [0.0; 3],
            flight_noise_variation: 0.0,
            gyro_range_dps: 2000.0,
            acc_range_g: 16.0,
        };
        let spiky = ImuConfig { impulse_probability: 0.01, impulse_gyro_dps: [50.0; 3], ..gaussian };
        let (kurtosis, _) = crate::spectral::tails(&flapping_gyro_x(&gaussian, 1));
        assert!(kurtosis.abs() < 0.1, "{kurtosis}");
        // A 1% mixture of 5σ kicks: excess kurtosis 3p·r²/(1 + p·r)² with r = 25: 12.
        let (kurtosis, outliers) = crate::spectral::tails(&flapping_gyro_x(&spiky, 1));
        assert!((kurtosis - 12.0).abs() < 3.0 && outliers > 0.003, "{kurtosis} {outliers}");
        // Per-flight noise levels: the same seed gives the same flight, another seed another level.
        let varied = ImuConfig { flight_noise_variation: 0.3, ..gaussian };
        assert_eq!(flapping_gyro_x(&varied, 2), flapping_gyro_x(&varied, 2));
        let rms = |v: Vec<f64>| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        assert!((rms(flapping_gyro_x(&varied, 2)) - rms(flapping_gyro_x(&varied, 3))).abs() > 0.1);
    }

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
