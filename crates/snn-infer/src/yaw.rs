//! Yaw reconstructed from the estimator's yaw rate: trapezoidal integration,
//! `ψ[t] = ψ[t−1] + dt/2·(ψ̇[t−1] + ψ̇[t])`, wrapped to [−180°, 180°), with reset.

use crate::angle::wrap_deg;

/// The integrator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct YawIntegrator {
    yaw_deg: f32,
    previous_rate_dps: Option<f32>,
    sample_period_s: f32,
}

impl YawIntegrator {
    /// Starts at `yaw_deg`.
    pub fn new(yaw_deg: f32, sample_period_s: f32) -> Self {
        YawIntegrator { yaw_deg: wrap_deg(yaw_deg), previous_rate_dps: None, sample_period_s }
    }

    /// Adds one step at `rate_dps`; returns the yaw. The first step after a reset integrates
    /// the rate alone (no previous sample).
    pub fn update(&mut self, rate_dps: f32) -> f32 {
        let previous = self.previous_rate_dps.unwrap_or(rate_dps);
        self.yaw_deg = wrap_deg(self.yaw_deg + 0.5 * self.sample_period_s * (previous + rate_dps));
        self.previous_rate_dps = Some(rate_dps);
        self.yaw_deg
    }

    /// Restarts from `yaw_deg` (e.g. an external heading).
    pub fn reset(&mut self, yaw_deg: f32) {
        self.yaw_deg = wrap_deg(yaw_deg);
        self.previous_rate_dps = None;
    }

    pub fn yaw_deg(&self) -> f32 {
        self.yaw_deg
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trapezoids_and_wrap() {
        let mut yaw = YawIntegrator::new(170.0, 0.01);
        // 100 °/s for one step: +1°. Then a ramp 100 → 300 °/s: + (100 + 300)/2 · 0.01 = +2°.
        assert!((yaw.update(100.0) - 171.0).abs() < 1e-4);
        assert!((yaw.update(300.0) - 173.0).abs() < 1e-4);
        // 1000 °/s for a second (the first step a trapezoid from 300 °/s: +6.5°) crosses +180°.
        for _ in 0..100 {
            yaw.update(1000.0);
        }
        assert!((yaw.yaw_deg() - wrap_deg(173.0 + 6.5 + 990.0)).abs() < 1e-2, "{}", yaw.yaw_deg());
        yaw.reset(-10.0);
        assert!((yaw.update(-200.0) - (-12.0)).abs() < 1e-4);
    }
}
