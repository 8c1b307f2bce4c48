//! What the cascade lets in, and what it does when its inputs stop making sense — the
//! flight-stack practice of PX4 and Betaflight at this robot's scale.
//!
//! Every step, the IMU sample and each reference are checked: finite and within their limits
//! (a sample beyond the sensor's full scale is no measurement; a pitch reference beyond
//! ±90° or a yaw reference beyond ±180° is no attitude). A rejected sample is replaced by
//! the last good one, a rejected reference by that channel's last good reference (none
//! before the first: the channel stays uncontrolled). Holding a sample is safe only briefly:
//! once the IMU has been held for more than `imu_hold_limit_s`, the cascade enters the
//! failsafe — wings parked at their servo centres, the networks not stepped — and leaves it
//! at the first good sample, with the networks' state reset (what they had built up before
//! the outage no longer describes the robot). [`Health`] counts it all for the firmware.
//!
//! Parking, rather than flying the baseline stack, because without IMU samples no
//! controller has anything to fly on; a flapping robot that loses its IMU is better on the
//! ground than flapping blind.

use crate::flight::{ImuSample, References};

/// Limits of the inputs and of the time an IMU sample may be held.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize, serde::Serialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct FailsafeConfig {
    /// Longest time the last good IMU sample stands in for rejected ones, s (default 0.1).
    pub imu_hold_limit_s: f32,
    /// Largest believable rate on any gyro axis, deg/s (the sensor's full scale).
    pub gyro_limit_dps: f32,
    /// Largest believable acceleration on any axis, g (the sensor's full scale).
    pub acc_limit_g: f32,
    /// Largest pitch reference, deg.
    pub pitch_reference_limit_deg: f32,
    /// Largest yaw reference, deg (references are headings in `[-180°, 180°)`).
    pub yaw_reference_limit_deg: f32,
}

impl Default for FailsafeConfig {
    fn default() -> Self {
        FailsafeConfig {
            imu_hold_limit_s: 0.1,
            gyro_limit_dps: 2000.0,
            acc_limit_g: 16.0,
            pitch_reference_limit_deg: 90.0,
            yaw_reference_limit_deg: 180.0,
        }
    }
}

impl FailsafeConfig {
    /// The key of the first value that is not finite and positive (the hold limit may be 0:
    /// no sample is ever held).
    pub fn invalid_key(&self) -> Option<&'static str> {
        let positive = |v: f32| v.is_finite() && v > 0.0;
        if !(self.imu_hold_limit_s.is_finite() && self.imu_hold_limit_s >= 0.0) {
            return Some("failsafe.imu_hold_limit_s");
        }
        [
            (self.gyro_limit_dps, "failsafe.gyro_limit_dps"),
            (self.acc_limit_g, "failsafe.acc_limit_g"),
            (self.pitch_reference_limit_deg, "failsafe.pitch_reference_limit_deg"),
            (self.yaw_reference_limit_deg, "failsafe.yaw_reference_limit_deg"),
        ]
        .into_iter()
        .find(|(v, _)| !positive(*v))
        .map(|(_, key)| key)
    }

    /// The guard for a control loop of period `sample_period_s`.
    pub fn init(&self, sample_period_s: f32) -> InputGuard {
        // Rounded, so that 0.1 s at 10 ms is exactly 10 held steps.
        let max_held_steps = libm::roundf(self.imu_hold_limit_s / sample_period_s) as u32;
        InputGuard {
            config: *self,
            max_held_steps,
            last_good: ImuSample { gyro_dps: [0.0; 3], acc_g: [0.0, 0.0, 1.0] },
            held_steps: 0,
            last_references: References::default(),
            health: Health::default(),
        }
    }

    fn imu_is_good(&self, imu: &ImuSample) -> bool {
        let within = |values: &[f32; 3], limit: f32| values.iter().all(|v| v.is_finite() && v.abs() <= limit);
        within(&imu.gyro_dps, self.gyro_limit_dps) && within(&imu.acc_g, self.acc_limit_g)
    }
}

/// What the guard has seen, for the firmware to report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Health {
    /// IMU samples rejected (replaced by the last good one, or not used in the failsafe).
    pub rejected_samples: u32,
    /// References rejected (each channel counted on its own).
    pub rejected_references: u32,
    /// Times the failsafe was entered.
    pub failsafe_entries: u32,
    /// In the failsafe now.
    pub in_failsafe: bool,
}

/// What the cascade may fly on this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Admitted {
    /// Inputs to fly on.
    Fly {
        /// The sample to fly on: this step's, or the last good one while held.
        imu: ImuSample,
        /// The admitted references (a rejected one replaced by that channel's last good one).
        references: References,
        /// The sample was rejected and the last good one stands in.
        held_sample: bool,
        /// The first good sample after the failsafe: reset the networks before using it.
        recovered: bool,
    },
    /// Held too long: park the wings.
    Failsafe,
}

/// The input checks and the failsafe state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputGuard {
    config: FailsafeConfig,
    max_held_steps: u32,
    /// Initially at rest, level.
    last_good: ImuSample,
    /// Consecutive steps the last good sample has stood in.
    held_steps: u32,
    last_references: References,
    health: Health,
}

impl InputGuard {
    /// Checks one step's inputs.
    ///
    /// ```rust
    /// use snn_infer::failsafe::{Admitted, FailsafeConfig};
    /// use snn_infer::flight::{ImuSample, References};
    ///
    /// // 0.02 s at 100 Hz: a bad sample may be stood in for twice.
    /// let config = FailsafeConfig { imu_hold_limit_s: 0.02, ..FailsafeConfig::default() };
    /// let mut guard = config.init(0.01);
    /// let good = ImuSample { gyro_dps: [1.0, 0.0, 0.0], acc_g: [0.0, 0.0, 1.0] };
    /// let bad = ImuSample { gyro_dps: [f32::NAN, 0.0, 0.0], ..good };
    /// let refs = References { pitch_deg: Some(-20.0), yaw_deg: None };
    /// assert!(matches!(guard.admit(&good, &refs), Admitted::Fly { held_sample: false, .. }));
    /// for _ in 0..2 {
    ///     match guard.admit(&bad, &refs) {
    ///         Admitted::Fly { imu, held_sample: true, .. } => assert_eq!(imu, good),
    ///         other => panic!("{other:?}"),
    ///     }
    /// }
    /// // The third bad sample in a row parks the wings ...
    /// assert_eq!(guard.admit(&bad, &refs), Admitted::Failsafe);
    /// assert!(guard.health().in_failsafe);
    /// // ... and the first good one leaves the failsafe, asking for a reset.
    /// assert!(matches!(guard.admit(&good, &refs), Admitted::Fly { recovered: true, .. }));
    /// assert_eq!((guard.health().rejected_samples, guard.health().failsafe_entries), (3, 1));
    /// ```
    pub fn admit(&mut self, imu: &ImuSample, references: &References) -> Admitted {
        let references = self.admit_references(references);
        if self.config.imu_is_good(imu) {
            self.last_good = *imu;
            self.held_steps = 0;
            let recovered = self.health.in_failsafe;
            self.health.in_failsafe = false;
            return Admitted::Fly { imu: *imu, references, held_sample: false, recovered };
        }
        self.health.rejected_samples = self.health.rejected_samples.saturating_add(1);
        self.held_steps = self.held_steps.saturating_add(1);
        if self.health.in_failsafe || self.held_steps > self.max_held_steps {
            if !self.health.in_failsafe {
                self.health.failsafe_entries = self.health.failsafe_entries.saturating_add(1);
                self.health.in_failsafe = true;
            }
            return Admitted::Failsafe;
        }
        Admitted::Fly { imu: self.last_good, references, held_sample: true, recovered: false }
    }

    fn admit_references(&mut self, references: &References) -> References {
        let (pitch_limit, yaw_limit) = (self.config.pitch_reference_limit_deg, self.config.yaw_reference_limit_deg);
        let rejected = &mut self.health.rejected_references;
        let mut admit = |value: Option<f32>, last: &mut Option<f32>, limit: f32| match value {
            Some(r) if r.is_finite() && r.abs() <= limit => {
                *last = Some(r);
                Some(r)
            }
            Some(_) => {
                *rejected = rejected.saturating_add(1);
                *last
            }
            None => None,
        };
        let last = &mut self.last_references;
        References {
            pitch_deg: admit(references.pitch_deg, &mut last.pitch_deg, pitch_limit),
            yaw_deg: admit(references.yaw_deg, &mut last.yaw_deg, yaw_limit),
        }
    }

    /// The counters.
    pub fn health(&self) -> Health {
        self.health
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(gyro_x: f32) -> ImuSample {
        ImuSample { gyro_dps: [gyro_x, 0.0, 0.0], acc_g: [0.0, 0.0, 1.0] }
    }

    #[test]
    fn holds_briefly_then_parks_then_recovers() {
        // 0.05 s at 10 ms: five held steps, the sixth bad one enters the failsafe.
        let mut guard = FailsafeConfig { imu_hold_limit_s: 0.05, ..FailsafeConfig::default() }.init(0.01);
        let none = References::default();
        assert!(matches!(guard.admit(&sample(10.0), &none), Admitted::Fly { held_sample: false, .. }));
        for step in 0..5 {
            match guard.admit(&sample(f32::NAN), &none) {
                Admitted::Fly { imu, held_sample: true, recovered: false, .. } => assert_eq!(imu, sample(10.0)),
                other => panic!("step {step}: {other:?}"),
            }
        }
        assert_eq!(guard.admit(&sample(3000.0), &none), Admitted::Failsafe); // beyond full scale
        assert_eq!(guard.admit(&sample(f32::INFINITY), &none), Admitted::Failsafe);
        let health = guard.health();
        assert_eq!((health.rejected_samples, health.failsafe_entries, health.in_failsafe), (7, 1, true));
        assert!(matches!(guard.admit(&sample(20.0), &none), Admitted::Fly { recovered: true, held_sample: false, .. }));
        assert!(matches!(guard.admit(&sample(20.0), &none), Admitted::Fly { recovered: false, .. }));
        assert!(!guard.health().in_failsafe);
        // A burst within the limit again, after recovery: held, no new entry.
        for _ in 0..5 {
            assert!(matches!(guard.admit(&sample(f32::NAN), &none), Admitted::Fly { held_sample: true, .. }));
        }
        assert_eq!(guard.health().failsafe_entries, 1);
    }

    #[test]
    fn bad_references_keep_the_last_good_one() {
        let mut guard = FailsafeConfig::default().init(0.01);
        let fly = |guard: &mut InputGuard, pitch: Option<f32>, yaw: Option<f32>| match guard
            .admit(&sample(0.0), &References { pitch_deg: pitch, yaw_deg: yaw })
        {
            Admitted::Fly { references, .. } => references,
            Admitted::Failsafe => panic!("good samples never park"),
        };
        // No good reference yet: a bad one leaves the channel uncontrolled.
        assert_eq!(fly(&mut guard, Some(f32::NAN), None), References { pitch_deg: None, yaw_deg: None });
        assert_eq!(fly(&mut guard, Some(-20.0), Some(170.0)).pitch_deg, Some(-20.0));
        for bad in [f32::NAN, f32::INFINITY, -1e30, 181.0] {
            assert_eq!(
                fly(&mut guard, Some(bad), Some(bad)),
                References { pitch_deg: Some(-20.0), yaw_deg: Some(170.0) }
            );
        }
        assert_eq!(guard.health().rejected_references, 1 + 2 * 4);
        assert_eq!(fly(&mut guard, None, None), References::default());
    }

    #[test]
    fn config_keys_are_named() {
        assert_eq!(FailsafeConfig::default().invalid_key(), None);
        let bad = FailsafeConfig { acc_limit_g: 0.0, ..FailsafeConfig::default() };
        assert_eq!(bad.invalid_key(), Some("failsafe.acc_limit_g"));
        let bad = FailsafeConfig { imu_hold_limit_s: f32::NAN, ..FailsafeConfig::default() };
        assert_eq!(bad.invalid_key(), Some("failsafe.imu_hold_limit_s"));
    }
}
