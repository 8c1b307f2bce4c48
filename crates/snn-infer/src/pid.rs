//! PID on a tracking error, as the robot's baseline controller runs it.
//!
//! `u = clamp(Kp·e + Ki·I + Kd·ė, ±output_limit)` with the integral `I = Σ e·dt` in
//! deg·s, clamped to `±integral_limit` (anti-windup: the integral cannot grow while the
//! clamp holds it). The derivative is a backward difference over one step, on the error
//! (what the robot does: a reference step gives a one-step derivative kick) or, optionally,
//! on the measurement. The first step has no derivative term. The yaw channel wraps its
//! error to `[-180°, 180°)`.

use crate::angle::wrap_deg;

/// What the derivative term differentiates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize, serde::Serialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum DerivativeForm {
    /// `ė = (e[k] − e[k−1]) / dt`.
    OnError,
    /// `−(y[k] − y[k−1]) / dt`: no kick on reference steps.
    OnMeasurement,
}

/// Gains and limits of one channel.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize, serde::Serialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct PidConfig {
    /// Proportional gain, deg of offset per deg of error.
    pub kp: f32,
    /// Integral gain, deg of offset per deg·s of integrated error.
    pub ki: f32,
    /// Derivative gain, deg of offset per deg/s of error rate.
    pub kd: f32,
    /// Bound on the integral, deg·s.
    pub integral_limit: f32,
    /// Output saturation, degrees of CPG offset.
    pub output_limit_deg: f32,
    /// What the derivative term differentiates (error or measurement).
    pub derivative: DerivativeForm,
    /// Wrap the error to `[-180°, 180°)` (yaw).
    pub wrap_error: bool,
}

impl PidConfig {
    /// Builds the controller for a fixed step of `sample_period_s`.
    pub fn init(&self, sample_period_s: f32) -> Pid {
        Pid { config: *self, sample_period_s, integral: 0.0, previous: None, command: 0.0 }
    }
}

/// Controller state: one channel's PID, stepped once per control period by
/// [`Pid::update`]. Built by [`PidConfig::init`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pid {
    config: PidConfig,
    sample_period_s: f32,
    integral: f32,
    /// Error and measurement of the previous step.
    previous: Option<(f32, f32)>,
    command: f32,
}

impl Pid {
    /// One step: returns the saturated command. A non-finite input changes no state and
    /// repeats the last command.
    ///
    /// `reference` and `measurement` in degrees; the command in degrees of CPG offset.
    ///
    /// ```rust
    /// use snn_infer::pid::{DerivativeForm, PidConfig};
    ///
    /// let config = PidConfig {
    ///     kp: 2.0,
    ///     ki: 1.0,
    ///     kd: 0.1,
    ///     integral_limit: 10.0,
    ///     output_limit_deg: 15.0,
    ///     derivative: DerivativeForm::OnError,
    ///     wrap_error: false,
    /// };
    /// let mut pid = config.init(0.01); // 100 Hz
    /// // e = 5: I = 0.05 deg·s, no derivative on the first step; u = 2·5 + 1·0.05.
    /// assert!((pid.update(5.0, 0.0) - 10.05).abs() < 1e-5);
    /// // e = 4: I = 0.09, ė = (4 − 5)/0.01 = −100 deg/s; u = 8 + 0.09 − 10.
    /// assert!((pid.update(5.0, 1.0) - (-1.91)).abs() < 1e-4);
    /// // A large error saturates at the output limit.
    /// assert_eq!(pid.update(100.0, 0.0), 15.0);
    /// // A non-finite input repeats the last command.
    /// assert_eq!(pid.update(f32::NAN, 0.0), 15.0);
    /// ```
    pub fn update(&mut self, reference: f32, measurement: f32) -> f32 {
        let c = &self.config;
        if !(reference.is_finite() && measurement.is_finite()) {
            return self.command;
        }
        let raw_error = reference - measurement;
        let error = if c.wrap_error { wrap_deg(raw_error) } else { raw_error };
        self.integral = (self.integral + error * self.sample_period_s).clamp(-c.integral_limit, c.integral_limit);
        let derivative = match (self.previous, c.derivative) {
            (None, _) => 0.0,
            (Some((previous_error, _)), DerivativeForm::OnError) => {
                let delta = error - previous_error;
                // A wrapped error jumps by 360° when the yaw crosses ±180°: not a real rate.
                let delta = if c.wrap_error { wrap_deg(delta) } else { delta };
                delta / self.sample_period_s
            }
            (Some((_, previous_measurement)), DerivativeForm::OnMeasurement) => {
                let delta = measurement - previous_measurement;
                let delta = if c.wrap_error { wrap_deg(delta) } else { delta };
                -delta / self.sample_period_s
            }
        };
        self.previous = Some((error, measurement));
        let command = c.kp * error + c.ki * self.integral + c.kd * derivative;
        self.command = command.clamp(-c.output_limit_deg, c.output_limit_deg);
        self.command
    }

    /// Back to the initial state: no integral, no previous error, zero command.
    pub fn reset(&mut self) {
        (self.integral, self.previous, self.command) = (0.0, None, 0.0);
    }

    /// Integral state, deg·s.
    pub fn integral(&self) -> f32 {
        self.integral
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pitch() -> PidConfig {
        PidConfig {
            kp: 0.6,
            ki: 0.55,
            kd: 0.05,
            integral_limit: 3.0,
            output_limit_deg: 15.0,
            derivative: DerivativeForm::OnError,
            wrap_error: false,
        }
    }

    #[test]
    fn step_response_matches_hand_computation() {
        let mut pid = pitch().init(0.01);
        // Step 1: e = 10 → I = 0.1; u = 6 + 0.055 + 0 (no derivative on the first step).
        assert!((pid.update(10.0, 0.0) - 6.055).abs() < 1e-5);
        // Step 2: e = 8 → I = 0.18; ė = −200; u = 4.8 + 0.099 − 10 = −5.101.
        assert!((pid.update(10.0, 2.0) - (-5.101)).abs() < 1e-4);
        // Step 3: e = 8 → I = 0.26; ė = 0; u = 4.8 + 0.143 = 4.943.
        assert!((pid.update(10.0, 2.0) - 4.943).abs() < 1e-4);
    }

    #[test]
    fn output_saturates() {
        let mut pid = pitch().init(0.01);
        assert_eq!(pid.update(100.0, 0.0), 15.0);
        assert_eq!(pid.update(-100.0, 0.0), -15.0);
    }

    #[test]
    fn integral_is_clamped_and_recovers_at_once() {
        let mut pid = PidConfig { kp: 0.0, kd: 0.0, ..pitch() }.init(0.01);
        for _ in 0..10_000 {
            pid.update(20.0, 0.0);
        }
        assert_eq!(pid.integral(), 3.0);
        // Without anti-windup the integral would be 2000 deg·s and take 100 s to unwind;
        // clamped, a reversed error brings it down immediately.
        pid.update(-20.0, 0.0);
        assert!((pid.integral() - 2.8).abs() < 1e-5);
    }

    #[test]
    fn yaw_error_wraps_the_short_way() {
        let config = PidConfig {
            kp: 0.15,
            ki: 0.0,
            kd: 0.0,
            integral_limit: 0.0,
            output_limit_deg: 15.0,
            derivative: DerivativeForm::OnError,
            wrap_error: true,
        };
        let mut pid = config.init(0.01);
        // Reference 170°, yaw −170°: the error is −20°, not +340°.
        assert!((pid.update(170.0, -170.0) - (-3.0)).abs() < 1e-5);
        assert!((pid.update(-170.0, 170.0) - 3.0).abs() < 1e-5);
        // Exactly opposite: −180° by the half-open convention.
        assert_eq!(pid.update(0.0, 180.0), -15.0);
        // Non-finite input repeats the last command.
        assert_eq!(pid.update(f32::NAN, 0.0), -15.0);
    }

    #[test]
    fn derivative_on_measurement_has_no_reference_kick() {
        let mut on_error = pitch().init(0.01);
        let mut on_measurement = PidConfig { derivative: DerivativeForm::OnMeasurement, ..pitch() }.init(0.01);
        on_error.update(0.0, 0.0);
        on_measurement.update(0.0, 0.0);
        // Reference step of 1°: the kick is Kd·1/0.01 = 5° on the error form only.
        let kick = on_error.update(1.0, 0.0) - on_measurement.update(1.0, 0.0);
        assert!((kick - 5.0).abs() < 1e-4, "kick {kick}");
    }
}
