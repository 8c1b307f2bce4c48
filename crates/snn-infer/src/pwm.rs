//! Servo pulse widths (µs of the 50 Hz servo signal) from commanded stroke angles.
//!
//! The robot maps each stroke angle to `center + us_per_deg · n`, with `n` the angle plus
//! the wing's trim in steps of `stroke_step_deg` (whole degrees on AirPulse: pulses move in
//! 11 µs steps). The servos are mirrored, so the right wing's `us_per_deg` is negative.
//! Pulses are clamped to the servo's limits; parked wings sit at the center.

use crate::cpg::Strokes;

/// One servo channel.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize, serde::Serialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct ServoConfig {
    /// Pulse at zero stroke (and while parked), µs.
    pub center_us: f32,
    /// Pulse change per degree of stroke, µs (negative for a mirrored servo).
    pub us_per_deg: f32,
    /// Mechanical trim added to the commanded stroke, degrees.
    pub trim_deg: f32,
    /// Stroke resolution, degrees; 0 means continuous.
    pub stroke_step_deg: f32,
    /// Lower servo limit, µs.
    pub min_us: f32,
    /// Upper servo limit, µs.
    pub max_us: f32,
}

impl ServoConfig {
    /// Pulse width for a commanded stroke; `None` (parked) gives the center. A non-finite
    /// stroke also parks the servo rather than driving it to a limit.
    ///
    /// ```rust
    /// use snn_infer::pwm::ServoConfig;
    ///
    /// let servo = ServoConfig {
    ///     center_us: 1400.0,
    ///     us_per_deg: 11.0,
    ///     trim_deg: 3.0,
    ///     stroke_step_deg: 1.0,
    ///     min_us: 500.0,
    ///     max_us: 2500.0,
    /// };
    /// // 10.4 + 3 = 13.4 deg → 13 whole steps → 1400 + 11·13 µs.
    /// assert_eq!(servo.pulse_us(Some(10.4)), 1543.0);
    /// // Far past the limit: clamped.
    /// assert_eq!(servo.pulse_us(Some(500.0)), 2500.0);
    /// // Parked, or a non-finite stroke: the centre.
    /// assert_eq!(servo.pulse_us(None), 1400.0);
    /// assert_eq!(servo.pulse_us(Some(f32::NAN)), 1400.0);
    /// ```
    pub fn pulse_us(&self, stroke_deg: Option<f32>) -> f32 {
        let Some(stroke_deg) = stroke_deg.filter(|s| s.is_finite()) else {
            return self.limit_pulse_us(self.center_us);
        };
        let angle = stroke_deg + self.trim_deg;
        let steps = if self.stroke_step_deg > 0.0 {
            libm::roundf(angle / self.stroke_step_deg) * self.stroke_step_deg
        } else {
            angle
        };
        self.limit_pulse_us(self.center_us + self.us_per_deg * steps)
    }
}

impl ServoConfig {
    /// A commanded pulse within the servo's limits; a non-finite one parks the servo at its
    /// centre.
    pub fn limit_pulse_us(&self, pulse_us: f32) -> f32 {
        let pulse_us = if pulse_us.is_finite() { pulse_us } else { self.center_us };
        pulse_us.clamp(self.min_us, self.max_us)
    }

    /// The stroke angle a pulse commands (inverse of [`ServoConfig::pulse_us`] up to the
    /// stroke step), deg.
    pub fn stroke_deg(&self, pulse_us: f32) -> f32 {
        (pulse_us - self.center_us) / self.us_per_deg - self.trim_deg
    }
}

/// The two wing servos.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize, serde::Serialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct ServoPair {
    /// Left wing servo.
    pub left: ServoConfig,
    /// Right wing servo (mirrored: negative `us_per_deg`).
    pub right: ServoConfig,
}

/// Pulse widths of both servos, µs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pulses {
    /// Left servo pulse width, µs.
    pub left_us: f32,
    /// Right servo pulse width, µs.
    pub right_us: f32,
}

impl ServoPair {
    /// Pulses for the strokes, or the centers while parked.
    pub fn pulses(&self, strokes: Option<Strokes>) -> Pulses {
        Pulses {
            left_us: self.left.pulse_us(strokes.map(|s| s.left_deg)),
            right_us: self.right.pulse_us(strokes.map(|s| s.right_deg)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn left() -> ServoConfig {
        ServoConfig {
            center_us: 1400.0,
            us_per_deg: 11.0,
            trim_deg: 3.2,
            stroke_step_deg: 1.0,
            min_us: 500.0,
            max_us: 2500.0,
        }
    }

    #[test]
    fn whole_degree_steps_with_trim() {
        // 10.0 + 3.2 = 13.2 → 13 steps → 1400 + 143.
        assert_eq!(left().pulse_us(Some(10.0)), 1543.0);
        // −10.0 + 3.2 = −6.8 → −7 → 1323.
        assert_eq!(left().pulse_us(Some(-10.0)), 1323.0);
        let right = ServoConfig { center_us: 1600.0, us_per_deg: -11.0, trim_deg: -2.8, ..left() };
        // 10 − 2.8 = 7.2 → 7 → 1600 − 77.
        assert_eq!(right.pulse_us(Some(10.0)), 1523.0);
        let continuous = ServoConfig { stroke_step_deg: 0.0, ..left() };
        assert!((continuous.pulse_us(Some(10.0)) - 1545.2).abs() < 1e-3);
    }

    #[test]
    fn stroke_inverts_pulse() {
        let servo = ServoConfig { stroke_step_deg: 0.0, ..left() };
        for stroke in [-40.0, 0.0, 12.5] {
            assert!((servo.stroke_deg(servo.pulse_us(Some(stroke))) - stroke).abs() < 1e-3);
        }
    }

    #[test]
    fn limits_hold_and_parking_centers() {
        assert_eq!(left().pulse_us(Some(1000.0)), 2500.0);
        assert_eq!(left().pulse_us(Some(-1000.0)), 500.0);
        assert_eq!(left().pulse_us(None), 1400.0);
        assert_eq!(left().pulse_us(Some(f32::NAN)), 1400.0);
        assert_eq!(left().pulse_us(Some(f32::INFINITY)), 1400.0);
        let pair = ServoPair { left: left(), right: left() };
        let parked = pair.pulses(None);
        assert_eq!((parked.left_us, parked.right_us), (1400.0, 1400.0));
    }
}
