//! The onboard configuration an artifact carries: everything firmware needs besides the
//! networks, so that it copies no constant of the training side. The exporter writes it
//! from the stack config ([`crate::stack::StackConfig::onboard`]); firmware reads it back.
//!
//! Words of the onboard section (`f32` bits unless marked `u32`):
//!
//! ```text
//! 0       sample rate, Hz
//! 1..4    mounting: body x, y, z as the FC axis 1..3, +8 when negated (u32)
//! 4       gyro bias: start-up samples (u32)
//! 5       gyro bias: largest rate still at rest, deg/s
//! 6..9    CPG: amplitude deg, frequency Hz, initial phase rad
//! 9..15   left servo: centre µs, µs/deg, trim deg, stroke step deg, min µs, max µs
//! 15..21  right servo, the same
//! 21..26  failsafe: IMU hold limit s, gyro limit deg/s, acc limit g,
//!         pitch and yaw reference limits deg
//! 26..28  reserved, zero
//! ```

use crate::cpg::{Cpg, CpgConfig};
use crate::failsafe::FailsafeConfig;
use crate::gyro_bias::GyroBiasConfig;
use crate::mounting::{Axis, Mounting, SignedAxis};
use crate::pwm::{ServoConfig, ServoPair};

/// Words of the onboard section.
pub const ONBOARD_WORDS: usize = 28;

/// A configuration value out of range: the key, and what it must be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InvalidConfig {
    /// The config key of the bad value, dotted (`"servos.left.min_us"`).
    pub key: &'static str,
    /// What the value must be (`"finite and > 0"`).
    pub expected: &'static str,
}

impl core::fmt::Display for InvalidConfig {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "`{}` must be {}", self.key, self.expected)
    }
}

/// `Ok` when `ok`, else the key and what it must be.
pub fn check(ok: bool, key: &'static str, expected: &'static str) -> Result<(), InvalidConfig> {
    if ok { Ok(()) } else { Err(InvalidConfig { key, expected }) }
}

/// What the robot's firmware is configured by, besides its networks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OnboardConfig {
    /// Control-loop and IMU rate, Hz.
    pub sample_rate_hz: f32,
    /// Body axes in terms of the flight controller's (IMU's) axes.
    pub mounting: Mounting,
    /// Start-up gyro-bias calibration.
    pub gyro_bias: GyroBiasConfig,
    /// The wing oscillator.
    pub cpg: CpgConfig,
    /// Servo calibration of both wings.
    pub servos: ServoPair,
    /// Input limits and the IMU hold limit of the cascade.
    pub failsafe: FailsafeConfig,
}

impl OnboardConfig {
    /// Checks every value the cascade divides by, integrates or clamps with.
    pub fn validate(&self) -> Result<(), InvalidConfig> {
        check(self.sample_rate_hz.is_finite() && self.sample_rate_hz > 0.0, "sample_rate_hz", "finite and > 0")?;
        let bias = &self.gyro_bias;
        check(bias.startup_samples >= 1, "gyro_bias.startup_samples", "≥ 1")?;
        check(bias.max_rate_dps.is_finite() && bias.max_rate_dps > 0.0, "gyro_bias.max_rate_dps", "finite and > 0")?;
        let cpg = &self.cpg;
        check(cpg.frequency_hz.is_finite() && cpg.frequency_hz > 0.0, "cpg.frequency_hz", "finite and > 0")?;
        check(cpg.amplitude_deg.is_finite() && cpg.amplitude_deg >= 0.0, "cpg.amplitude_deg", "finite and ≥ 0")?;
        check(cpg.initial_phase_rad.is_finite(), "cpg.initial_phase_rad", "finite")?;
        for (servo, keys) in [
            (&self.servos.left, ["servos.left.min_us", "servos.left.stroke_step_deg", "servos.left"]),
            (&self.servos.right, ["servos.right.min_us", "servos.right.stroke_step_deg", "servos.right"]),
        ] {
            check(servo.min_us.is_finite() && servo.min_us < servo.max_us, keys[0], "finite and below max_us")?;
            check(servo.stroke_step_deg.is_finite() && servo.stroke_step_deg >= 0.0, keys[1], "finite and ≥ 0")?;
            let finite = servo.center_us.is_finite() && servo.us_per_deg.is_finite() && servo.trim_deg.is_finite();
            check(finite && servo.max_us.is_finite(), keys[2], "all finite")?;
        }
        match self.failsafe.invalid_key() {
            Some(key) => Err(InvalidConfig { key, expected: "finite and > 0 (the hold limit ≥ 0)" }),
            None => Ok(()),
        }
    }

    /// Control period, s.
    pub fn sample_period_s(&self) -> f32 {
        1.0 / self.sample_rate_hz
    }

    /// The oscillator.
    pub fn cpg(&self) -> Cpg {
        self.cpg.init(self.sample_period_s())
    }

    /// The section's words.
    pub fn to_words(&self) -> [u32; ONBOARD_WORDS] {
        let mut words = [0u32; ONBOARD_WORDS];
        let f = f32::to_bits;
        words[0] = f(self.sample_rate_hz);
        for (word, axis) in words[1..4].iter_mut().zip(self.mounting.axes()) {
            *word = axis.axis as u32 + 1 + if axis.negated { 8 } else { 0 };
        }
        words[4] = self.gyro_bias.startup_samples;
        words[5] = f(self.gyro_bias.max_rate_dps);
        let cpg = &self.cpg;
        words[6..9].copy_from_slice(&[f(cpg.amplitude_deg), f(cpg.frequency_hz), f(cpg.initial_phase_rad)]);
        for (chunk, s) in words[9..21].chunks_mut(6).zip([&self.servos.left, &self.servos.right]) {
            chunk.copy_from_slice(
                &[s.center_us, s.us_per_deg, s.trim_deg, s.stroke_step_deg, s.min_us, s.max_us].map(f),
            );
        }
        let fs = &self.failsafe;
        words[21..26].copy_from_slice(
            &[
                fs.imu_hold_limit_s,
                fs.gyro_limit_dps,
                fs.acc_limit_g,
                fs.pitch_reference_limit_deg,
                fs.yaw_reference_limit_deg,
            ]
            .map(f),
        );
        words
    }

    /// Reads and validates the section's words; an error names the key of the bad value.
    pub fn from_words(words: &[u32; ONBOARD_WORDS]) -> Result<OnboardConfig, &'static str> {
        let f = |i: usize| f32::from_bits(words[i]);
        let mut axes = [SignedAxis { axis: Axis::X, negated: false }; 3];
        for (axis, code) in axes.iter_mut().zip(&words[1..4]) {
            let index = match code & 7 {
                1 => Axis::X,
                2 => Axis::Y,
                3 => Axis::Z,
                _ => return Err("mounting"),
            };
            if code & !0xF != 0 {
                return Err("mounting");
            }
            *axis = SignedAxis { axis: index, negated: code & 8 != 0 };
        }
        let servo = |at: usize| ServoConfig {
            center_us: f(at),
            us_per_deg: f(at + 1),
            trim_deg: f(at + 2),
            stroke_step_deg: f(at + 3),
            min_us: f(at + 4),
            max_us: f(at + 5),
        };
        let config = OnboardConfig {
            sample_rate_hz: f(0),
            mounting: Mounting::new(axes).map_err(|_| "mounting")?,
            gyro_bias: GyroBiasConfig { startup_samples: words[4], max_rate_dps: f(5) },
            cpg: CpgConfig { amplitude_deg: f(6), frequency_hz: f(7), initial_phase_rad: f(8) },
            servos: ServoPair { left: servo(9), right: servo(15) },
            failsafe: FailsafeConfig {
                imu_hold_limit_s: f(21),
                gyro_limit_dps: f(22),
                acc_limit_g: f(23),
                pitch_reference_limit_deg: f(24),
                yaw_reference_limit_deg: f(25),
            },
        };
        if words[26..].iter().any(|w| *w != 0) {
            return Err("reserved words");
        }
        config.validate().map_err(|e| e.key)?;
        Ok(config)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The AirPulse robot's onboard configuration (configs/stack.toml).
    pub(crate) fn airpulse() -> OnboardConfig {
        let left = ServoConfig {
            center_us: 1400.0,
            us_per_deg: 11.0,
            trim_deg: 3.04,
            stroke_step_deg: 1.0,
            min_us: 500.0,
            max_us: 2500.0,
        };
        let axes = ["-y", "+x", "+z"].map(|a| SignedAxis::try_from(a).unwrap());
        OnboardConfig {
            sample_rate_hz: 100.0,
            mounting: Mounting::new(axes).unwrap(),
            gyro_bias: GyroBiasConfig { startup_samples: 100, max_rate_dps: 5.0 },
            cpg: CpgConfig { amplitude_deg: 64.4, frequency_hz: 3.25, initial_phase_rad: 0.0 },
            servos: ServoPair {
                left,
                right: ServoConfig { center_us: 1600.0, us_per_deg: -11.0, trim_deg: -2.93, ..left },
            },
            failsafe: FailsafeConfig::default(),
        }
    }

    #[test]
    fn words_round_trip_and_bad_values_are_named() {
        let config = airpulse();
        let words = config.to_words();
        assert_eq!(words[1..4], [2 + 8, 1, 3]); // -y, +x, +z
        assert_eq!(OnboardConfig::from_words(&words), Ok(config));
        let with = |index: usize, value: u32| {
            let mut w = words;
            w[index] = value;
            OnboardConfig::from_words(&w)
        };
        assert_eq!(with(0, f32::NAN.to_bits()), Err("sample_rate_hz"));
        assert_eq!(with(1, 1), Err("mounting")); // +x twice
        assert_eq!(with(2, 7), Err("mounting"));
        assert_eq!(with(4, 0), Err("gyro_bias.startup_samples"));
        assert_eq!(with(13, 3000f32.to_bits()), Err("servos.left.min_us"));
        assert_eq!(with(23, (-1f32).to_bits()), Err("failsafe.acc_limit_g"));
        assert_eq!(with(27, 1), Err("reserved words"));
    }
}
