//! The baseline flight stack wired as it runs on the robot, one call per 100 Hz IMU sample.
//!
//! Timing follows the onboard logs: at step `k` the attitude filter consumes IMU sample
//! `k`, while the control half (RLS slow mean, then PID) works on the attitude and the
//! references of step `k − 1` — the control task runs on the previous estimate. The CPG then
//! turns step `k`'s offsets into stroke angles and servo pulses.
//!
//! Each block is public so that a replay can feed any of them the onboard values of a log
//! and check it alone.

use crate::actuation::Actuator;
use crate::cpg::{Cpg, CpgConfig, Offsets, Strokes};
use crate::failsafe::FailsafeConfig;
use crate::flight::{Command, Controller, Estimate, Estimator, ImuSample, References};
use crate::gyro_bias::GyroBiasConfig;
use crate::madgwick::{Madgwick, MadgwickConfig, quaternion_from_euler_deg};
use crate::mounting::Mounting;
use crate::onboard::{InvalidConfig, OnboardConfig, check};
use crate::pid::{Pid, PidConfig};
use crate::pwm::{Pulses, ServoPair};
use crate::rls::{RlsConfig, WingbeatMean};

use core::f32::consts::PI;

/// Everything the baseline stack is configured by.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize, serde::Serialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct StackConfig {
    /// Control-loop and IMU rate (the robot: 100 Hz).
    pub sample_rate_hz: f32,
    /// Body axes in terms of the flight controller's axes.
    pub mounting: Mounting,
    /// The attitude filter's gain.
    pub madgwick: MadgwickConfig,
    /// Slow mean of pitch and roll; its wingbeat regressor runs at the CPG frequency.
    pub rls: RlsConfig,
    /// Pitch controller: slow pitch mean → symmetric CPG offset.
    pub pitch_pid: PidConfig,
    /// Yaw controller: yaw angle → differential CPG offset (wraps its error).
    pub yaw_pid: PidConfig,
    /// The wing oscillator.
    pub cpg: CpgConfig,
    /// Servo calibration of both wings.
    pub servos: ServoPair,
    /// Start-up gyro-bias calibration of the firmware.
    pub gyro_bias: GyroBiasConfig,
    /// Input limits and the IMU hold limit of the cascade.
    #[cfg_attr(feature = "serde", serde(default))]
    pub failsafe: FailsafeConfig,
}

fn check_pid(pid: &PidConfig, keys: [&'static str; 5]) -> Result<(), InvalidConfig> {
    let finite_non_negative = |v: f32| v.is_finite() && v >= 0.0;
    check(finite_non_negative(pid.kp), keys[0], "finite and ≥ 0")?;
    check(finite_non_negative(pid.ki), keys[1], "finite and ≥ 0")?;
    check(finite_non_negative(pid.kd), keys[2], "finite and ≥ 0")?;
    check(finite_non_negative(pid.integral_limit), keys[3], "finite and ≥ 0")?;
    check(pid.output_limit_deg.is_finite() && pid.output_limit_deg > 0.0, keys[4], "finite and > 0")
}

impl StackConfig {
    /// Checks every value the stack divides by, integrates or clamps with.
    pub fn validate(&self) -> Result<(), InvalidConfig> {
        self.onboard().validate()?;
        check(self.madgwick.beta.is_finite() && self.madgwick.beta >= 0.0, "madgwick.beta", "finite and ≥ 0")?;
        let lambda = self.rls.forgetting;
        check(lambda > 0.0 && lambda <= 1.0, "rls.forgetting", "in (0, 1]")?;
        let p0 = self.rls.initial_covariance;
        check(p0.is_finite() && p0 > 0.0, "rls.initial_covariance", "finite and > 0")?;
        check_pid(
            &self.pitch_pid,
            ["pitch_pid.kp", "pitch_pid.ki", "pitch_pid.kd", "pitch_pid.integral_limit", "pitch_pid.output_limit_deg"],
        )?;
        check_pid(
            &self.yaw_pid,
            ["yaw_pid.kp", "yaw_pid.ki", "yaw_pid.kd", "yaw_pid.integral_limit", "yaw_pid.output_limit_deg"],
        )
    }

    /// What an artifact carries of it for the firmware.
    pub fn onboard(&self) -> OnboardConfig {
        OnboardConfig {
            sample_rate_hz: self.sample_rate_hz,
            mounting: self.mounting,
            gyro_bias: self.gyro_bias,
            cpg: self.cpg,
            servos: self.servos,
            failsafe: self.failsafe,
        }
    }

    /// Control period, s.
    pub fn sample_period_s(&self) -> f32 {
        1.0 / self.sample_rate_hz
    }

    /// The attitude filter, starting at body-labelled Euler angles `initial_attitude_deg`.
    pub fn attitude_estimator(&self, initial_attitude_deg: [f32; 3]) -> AttitudeEstimator {
        let mut estimator = AttitudeEstimator {
            mounting: self.mounting,
            filter: self.madgwick.init([1.0, 0.0, 0.0, 0.0], self.sample_period_s()),
        };
        estimator.reanchor(initial_attitude_deg);
        estimator
    }

    /// The slow-mean filters, starting at the pitch and roll of `initial_attitude_deg`.
    pub fn slow_attitude(&self, initial_attitude_deg: [f32; 3]) -> SlowAttitude {
        SlowAttitude {
            roll: self.rls.init(initial_attitude_deg[0]),
            pitch: self.rls.init(initial_attitude_deg[1]),
            phase_rad: 0.0,
            phase_step_rad: 2.0 * PI * self.cpg.frequency_hz * self.sample_period_s(),
        }
    }

    /// The two offset controllers.
    pub fn offset_pid(&self) -> OffsetPid {
        let dt = self.sample_period_s();
        OffsetPid { pitch: self.pitch_pid.init(dt), yaw: self.yaw_pid.init(dt) }
    }

    /// The control half, starting from `initial_attitude_deg`.
    pub fn baseline_controller(&self, initial_attitude_deg: [f32; 3]) -> BaselineController {
        BaselineController {
            slow: self.slow_attitude(initial_attitude_deg),
            offset_pid: self.offset_pid(),
            previous: Previous { attitude_deg: initial_attitude_deg, references: None },
            last_slow: SlowMeans { roll_deg: initial_attitude_deg[0], pitch_deg: initial_attitude_deg[1] },
        }
    }

    /// The oscillator.
    pub fn cpg(&self) -> Cpg {
        self.cpg.init(self.sample_period_s())
    }

    /// The whole stack. Fails if the config does not validate.
    pub fn init(&self, initial_attitude_deg: [f32; 3]) -> Result<BaselineStack, InvalidConfig> {
        self.validate()?;
        Ok(BaselineStack {
            estimator: self.attitude_estimator(initial_attitude_deg),
            controller: self.baseline_controller(initial_attitude_deg),
            actuator: Actuator::new(self.cpg(), self.servos),
        })
    }
}

/// Madgwick filter in the flight-controller frame, read out in body labels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeEstimator {
    mounting: Mounting,
    filter: Madgwick,
}

impl AttitudeEstimator {
    /// One IMU sample in body axes (gyro deg/s, accelerometer g) → `[roll, pitch, yaw]`
    /// degrees. A non-finite sample is skipped and the attitude held.
    pub fn update(&mut self, gyro_dps: [f32; 3], acc_g: [f32; 3]) -> [f32; 3] {
        let gyro_rad_s = self.mounting.fc_from_body(gyro_dps).map(f32::to_radians);
        // A rejected sample leaves the attitude as it was, which is the policy we want.
        let _ = self.filter.update(gyro_rad_s, self.mounting.fc_from_body(acc_g));
        self.attitude_deg()
    }

    /// Current `[roll, pitch, yaw]`, degrees, body labels.
    pub fn attitude_deg(&self) -> [f32; 3] {
        self.mounting.body_euler_from_fc(self.filter.euler_deg())
    }

    /// Sets the attitude from body-labelled Euler angles (start-up, or after a gap).
    pub fn reanchor(&mut self, attitude_deg: [f32; 3]) {
        let fc_euler = self.mounting.fc_euler_from_body(attitude_deg);
        self.filter.set_quaternion(quaternion_from_euler_deg(fc_euler));
    }

    /// The underlying filter, in the flight-controller frame.
    pub fn filter(&self) -> &Madgwick {
        &self.filter
    }
}

impl Estimator for AttitudeEstimator {
    fn estimate(&mut self, imu: &ImuSample) -> Estimate {
        Estimate { attitude_deg: self.update(imu.gyro_dps, imu.acc_g) }
    }

    /// Keeps the attitude: the filter's quaternion is its best guess after an outage, and
    /// the accelerometer pulls it back within a few samples.
    fn reset(&mut self) {}
}

/// Slow means of pitch and roll (the RLS filters).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlowAttitude {
    roll: WingbeatMean,
    pitch: WingbeatMean,
    phase_rad: f32,
    phase_step_rad: f32,
}

/// Output of [`SlowAttitude::update`], degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlowMeans {
    /// Slow mean of the roll, deg.
    pub roll_deg: f32,
    /// Slow mean of the pitch, deg.
    pub pitch_deg: f32,
}

impl SlowAttitude {
    /// Feeds one attitude `[roll, pitch, yaw]` (yaw unused); then advances the regressor
    /// phase one step.
    pub fn update(&mut self, attitude_deg: [f32; 3]) -> SlowMeans {
        let means = SlowMeans {
            roll_deg: self.roll.update(attitude_deg[0], self.phase_rad),
            pitch_deg: self.pitch.update(attitude_deg[1], self.phase_rad),
        };
        self.advance(1);
        means
    }

    /// Advances the regressor phase without data (across gaps in a replayed log).
    pub fn advance(&mut self, steps: u32) {
        self.phase_rad = crate::angle::wrap_phase_rad(self.phase_rad + self.phase_step_rad * steps as f32);
    }
}

/// Pitch and yaw PIDs producing the CPG offsets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffsetPid {
    pitch: Pid,
    yaw: Pid,
}

impl OffsetPid {
    /// Both PIDs back to their initial state.
    pub fn reset(&mut self) {
        self.pitch.reset();
        self.yaw.reset();
    }

    /// Pitch PID on the slow pitch mean, yaw PID on the yaw angle.
    pub fn update(&mut self, references: References, pitch_mean_deg: f32, yaw_deg: f32) -> Offsets {
        Offsets {
            pitch_deg: references.pitch_deg.map_or(0.0, |r| self.pitch.update(r, pitch_mean_deg)),
            yaw_deg: references.yaw_deg.map_or(0.0, |r| self.yaw.update(r, yaw_deg)),
        }
    }
}

/// The control half of the baseline: RLS slow means, then the offset PIDs, working (as
/// onboard) on the previous step's attitude and references.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaselineController {
    slow: SlowAttitude,
    offset_pid: OffsetPid,
    previous: Previous,
    last_slow: SlowMeans,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Previous {
    attitude_deg: [f32; 3],
    references: Option<References>,
}

impl BaselineController {
    /// One step: consumes the previous step's attitude and references, remembers these.
    pub fn update(&mut self, attitude_deg: [f32; 3], references: References) -> (SlowMeans, Offsets) {
        let previous_attitude = self.previous.attitude_deg;
        let previous_references = self.previous.references.unwrap_or(references);
        let slow = self.slow.update(previous_attitude);
        let offsets = self.offset_pid.update(previous_references, slow.pitch_deg, previous_attitude[2]);
        self.previous = Previous { attitude_deg, references: Some(references) };
        self.last_slow = slow;
        (slow, offsets)
    }

    /// The slow means computed by the last step.
    pub fn last_slow(&self) -> SlowMeans {
        self.last_slow
    }

    /// Advances the RLS phase over samples that never arrived.
    pub fn skip(&mut self, missed_steps: u32) {
        self.slow.advance(missed_steps);
    }

    /// Replaces the attitude the next step works on.
    pub fn reanchor(&mut self, attitude_deg: [f32; 3]) {
        self.previous.attitude_deg = attitude_deg;
    }
}

impl Controller for BaselineController {
    fn command(&mut self, estimate: &Estimate, _imu: &ImuSample, references: &References) -> Command {
        Command::Offsets(self.update(estimate.attitude_deg, *references).1)
    }

    /// Clears the PIDs' integrals and derivative memory (the RLS means re-converge by
    /// themselves within a wingbeat).
    fn reset(&mut self) {
        self.offset_pid.reset();
    }
}

/// One IMU sample and the pilot's references, body axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StackInput {
    /// This step's bias-corrected IMU sample.
    pub imu: ImuSample,
    /// This step's pitch and yaw references.
    pub references: References,
}

/// Everything the stack computes in one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StackOutput {
    /// Madgwick `[roll, pitch, yaw]` of this step's sample, degrees.
    pub attitude_deg: [f32; 3],
    /// Slow means of the previous step's attitude.
    pub slow: SlowMeans,
    /// CPG offsets the PIDs commanded this step, deg.
    pub offsets: Offsets,
    /// CPG phase at which this step's strokes were computed.
    pub cpg_phase_rad: f32,
    /// `None` while the wings are parked.
    pub strokes: Option<Strokes>,
    /// Servo pulse widths sent this step, µs.
    pub pulses: Pulses,
}

/// The complete baseline stack.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaselineStack {
    estimator: AttitudeEstimator,
    controller: BaselineController,
    actuator: Actuator,
}

impl BaselineStack {
    /// One control step.
    pub fn step(&mut self, input: &StackInput) -> StackOutput {
        let attitude_deg = self.estimator.update(input.imu.gyro_dps, input.imu.acc_g);
        let (slow, offsets) = self.controller.update(attitude_deg, input.references);
        let actuation = self.actuator.actuate(&Command::Offsets(offsets));
        StackOutput {
            attitude_deg,
            slow,
            offsets,
            cpg_phase_rad: actuation.cpg_phase_rad,
            strokes: actuation.strokes,
            pulses: actuation.pulses,
        }
    }

    /// Accounts for `missed_steps` samples that never reached the stack (a gap in a
    /// replayed log): the oscillator phases move on.
    pub fn skip(&mut self, missed_steps: u32) {
        self.controller.skip(missed_steps);
        self.actuator.cpg_mut().advance(missed_steps);
    }

    /// Replaces the current attitude estimate (with what the robot recorded after a gap);
    /// the next step's control uses it.
    pub fn reanchor(&mut self, attitude_deg: [f32; 3]) {
        self.estimator.reanchor(attitude_deg);
        self.controller.reanchor(attitude_deg);
    }

    /// The oscillator (to replay the phase and amplitude a log recorded).
    pub fn cpg_mut(&mut self) -> &mut Cpg {
        self.actuator.cpg_mut()
    }

    /// The attitude filter.
    pub fn estimator(&self) -> &AttitudeEstimator {
        &self.estimator
    }
}
