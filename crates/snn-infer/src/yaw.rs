//! Yaw reconstructed from the estimator's yaw rate: trapezoidal integration,
//! `ψ[t] = ψ[t−1] + dt/2·(ψ̇[t−1] + ψ̇[t])`, wrapped to [−180°, 180°), with reset; and where
//! the rate comes from in the estimator's outputs ([`YawRateHead`]).

use crate::angle::wrap_deg;
use crate::channel::Channel;
use crate::heading::heading_rate_at_dps;
use crate::mounting::Mounting;

/// Largest correction the kinematic yaw head takes from its network, deg/s. The label it is
/// trained on (the yaw rate less the kinematics at the logged attitude, without its wingbeat
/// harmonics) has a mean within ±0.5 °/s on each of the robot's logs but brief excursions
/// of 25–80 °/s (99th percentile) where Madgwick's accelerometer step turns its Euler yaw,
/// and those carry its integral: at this bound the label's integral stays within 0.2–2.2° of
/// the yaw per 10 s segment, at 10 °/s it is no better than no correction at all. The bound
/// keeps a wild output from spinning the yaw; the label's near-zero mean, not the bound, is
/// what keeps a trained network from adding an offset of its own.
pub const MAX_YAW_RATE_CORRECTION_DPS: f32 = 50.0;

/// Where an estimator's yaw rate comes from in its outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum YawRateHead {
    /// An output is the yaw rate ([`Channel::is_yaw_rate`]).
    Direct {
        /// Index of the yaw-rate output.
        rate: usize,
    },
    /// The kinematic yaw head: the heading rate of the IMU's body rates at the estimator's own
    /// roll and pitch ([`heading_rate_at_dps`]) plus, where the network writes one, its
    /// correction ([`Channel::YawRateCorrection`]) clamped to ±[`MAX_YAW_RATE_CORRECTION_DPS`].
    /// A skip connection on the output: a gyro offset passes into the yaw as it does in
    /// Madgwick, and the network can add at most the bound of its own (nothing, without a
    /// correction output).
    Kinematic {
        /// Index of the [`Channel::YawRateCorrection`] output, if the network writes one.
        correction: Option<usize>,
    },
}

impl YawRateHead {
    /// The head of a network writing `outputs`: a yaw rate read as it is, else the kinematic
    /// head (with the correction output if there is one).
    pub fn of(outputs: &[Channel]) -> YawRateHead {
        let correction = outputs.iter().position(|c| *c == Channel::YawRateCorrection);
        match outputs.iter().position(|c| c.is_yaw_rate()) {
            Some(rate) if correction.is_none() => YawRateHead::Direct { rate },
            _ => YawRateHead::Kinematic { correction },
        }
    }

    /// The yaw rate, deg/s, of one step's network `outputs`, the roll and pitch estimated from
    /// them (deg) and the IMU's body rates (deg/s) at `mounting`.
    pub fn yaw_rate_dps(
        self,
        outputs: &[f32],
        roll_deg: f32,
        pitch_deg: f32,
        gyro_dps: [f32; 3],
        mounting: &Mounting,
    ) -> f32 {
        match self {
            YawRateHead::Direct { rate } => outputs[rate],
            YawRateHead::Kinematic { correction } => {
                let bound = MAX_YAW_RATE_CORRECTION_DPS;
                let learned = correction.map_or(0.0, |c| outputs[c].clamp(-bound, bound));
                heading_rate_at_dps(mounting, gyro_dps, roll_deg, pitch_deg) + learned
            }
        }
    }
}

/// The integrator: the yaw (deg, wrapped), the previous step's rate (deg/s) and the step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct YawIntegrator {
    yaw_deg: f32,
    previous_rate_dps: Option<f32>,
    sample_period_s: f32,
}

impl YawIntegrator {
    /// Starts at `yaw_deg`, integrating over a fixed step of `sample_period_s`.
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

    /// The current yaw, deg, in `[-180, 180)`.
    pub fn yaw_deg(&self) -> f32 {
        self.yaw_deg
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_kinematic_head_adds_a_bounded_correction_to_the_euler_kinematics() {
        let outputs = [Channel::Roll, Channel::YawRateCorrection, Channel::Pitch];
        let head = YawRateHead::of(&outputs);
        assert_eq!(head, YawRateHead::Kinematic { correction: Some(1) });
        // Level: the heading rate is the gyro's z; pitched −60° with no roll, a body rate
        // r reads as r / cos 60° = 2r.
        let m = Mounting::IDENTITY;
        assert!((head.yaw_rate_dps(&[0.0, 3.0, 0.0], 0.0, 0.0, [0.0, 0.0, 20.0], &m) - 23.0).abs() < 1e-4);
        assert!((head.yaw_rate_dps(&[0.0, -3.0, 0.0], 0.0, -60.0, [0.0, 0.0, 20.0], &m) - 37.0).abs() < 1e-3);
        // A correction beyond the bound is clamped to it.
        let wild = head.yaw_rate_dps(&[0.0, -500.0, 0.0], 0.0, 0.0, [0.0, 0.0, 20.0], &m);
        assert!((wild - (20.0 - MAX_YAW_RATE_CORRECTION_DPS)).abs() < 1e-4, "{wild}");
    }

    #[test]
    fn a_yaw_rate_output_is_read_as_it_is() {
        let head = YawRateHead::of(&[Channel::Roll, Channel::Pitch, Channel::YawRateSteady]);
        assert_eq!(head, YawRateHead::Direct { rate: 2 });
        assert_eq!(head.yaw_rate_dps(&[1.0, 2.0, 7.5], 1.0, 2.0, [0.0, 0.0, 99.0], &Mounting::IDENTITY), 7.5);
    }

    #[test]
    fn without_a_yaw_output_the_yaw_rate_is_the_kinematics_alone() {
        let head = YawRateHead::of(&[Channel::Roll, Channel::Pitch]);
        assert_eq!(head, YawRateHead::Kinematic { correction: None });
        assert_eq!(head.yaw_rate_dps(&[0.0, 0.0], 0.0, 0.0, [0.0, 0.0, 20.0], &Mounting::IDENTITY), 20.0);
        // A correction is preferred to a yaw rate written beside it.
        let both = [Channel::YawRateSlow, Channel::Roll, Channel::YawRateCorrection, Channel::Pitch];
        assert_eq!(YawRateHead::of(&both), YawRateHead::Kinematic { correction: Some(2) });
    }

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
