//! Gyro bias from stationary start-up samples, subtracted from every later sample.
//!
//! The firmware averages the first `startup_samples` readings taken while the robot sits
//! still; a reading faster than `max_rate_dps` on any axis means it moved, and the average
//! starts over. Logs record the corrected rates (what the attitude filter saw).

/// Calibration settings.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize, serde::Serialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct GyroBiasConfig {
    /// Stationary samples averaged (100 = 1 s at 100 Hz).
    pub startup_samples: u32,
    /// Fastest rate on any axis still counted as stationary, deg/s.
    pub max_rate_dps: f32,
}

impl GyroBiasConfig {
    /// A calibration that has seen no sample yet.
    pub fn init(&self) -> GyroBias {
        GyroBias { config: *self, sum_dps: [0.0; 3], count: 0, bias_dps: None }
    }
}

/// Calibration state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroBias {
    config: GyroBiasConfig,
    sum_dps: [f32; 3],
    count: u32,
    bias_dps: Option<[f32; 3]>,
}

impl GyroBias {
    /// Feeds one raw reading. While calibrating, returns `None`; afterwards, the reading
    /// minus the bias. Non-finite readings are not counted.
    pub fn correct(&mut self, gyro_dps: [f32; 3]) -> Option<[f32; 3]> {
        if let Some(bias) = self.bias_dps {
            return Some([gyro_dps[0] - bias[0], gyro_dps[1] - bias[1], gyro_dps[2] - bias[2]]);
        }
        if !gyro_dps.iter().all(|v| v.is_finite()) {
            return None;
        }
        if gyro_dps.iter().any(|v| v.abs() > self.config.max_rate_dps) {
            self.sum_dps = [0.0; 3];
            self.count = 0;
            return None;
        }
        for (sum, value) in self.sum_dps.iter_mut().zip(gyro_dps) {
            *sum += value;
        }
        self.count += 1;
        if self.count >= self.config.startup_samples {
            let n = self.count.max(1) as f32;
            self.bias_dps = Some(self.sum_dps.map(|s| s / n));
        }
        None
    }

    /// The estimated bias, once calibrated.
    pub fn bias_dps(&self) -> Option<[f32; 3]> {
        self.bias_dps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn averages_stationary_samples_then_subtracts() {
        let mut bias = GyroBiasConfig { startup_samples: 4, max_rate_dps: 5.0 }.init();
        for reading in [[1.0, -2.0, 0.5], [1.2, -1.8, 0.5], [0.8, -2.2, 0.5]] {
            assert_eq!(bias.correct(reading), None);
        }
        assert_eq!(bias.correct([1.0, -2.0, 0.5]), None);
        let b = bias.bias_dps().unwrap();
        assert!((b[0] - 1.0).abs() < 1e-6 && (b[1] + 2.0).abs() < 1e-6 && (b[2] - 0.5).abs() < 1e-6);
        let corrected = bias.correct([11.0, 8.0, 0.5]).unwrap();
        assert!((corrected[0] - 10.0).abs() < 1e-5 && (corrected[1] - 10.0).abs() < 1e-5);
    }

    #[test]
    fn motion_restarts_the_average() {
        let mut bias = GyroBiasConfig { startup_samples: 2, max_rate_dps: 5.0 }.init();
        bias.correct([100.0, 0.0, 0.0]);
        bias.correct([3.0, 0.0, 0.0]);
        bias.correct([50.0, 0.0, 0.0]); // moved: start over
        bias.correct([1.0, 0.0, 0.0]);
        assert_eq!(bias.bias_dps(), None);
        bias.correct([f32::NAN, 0.0, 0.0]); // ignored
        bias.correct([2.0, 0.0, 0.0]);
        assert_eq!(bias.bias_dps(), Some([1.5, 0.0, 0.0]));
    }
}
