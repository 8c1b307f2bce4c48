//! The onboard control loop's interfaces: an estimator turns each IMU sample into an
//! attitude estimate, a controller turns estimate, sample and references into a wing
//! command. The baseline stack implements both; the learned networks implement them too, so
//! the simulator's closed loop and the firmware run either without change.

use crate::channel::Channel;
use crate::cpg::Offsets;
use crate::pwm::Pulses;

/// One 100 Hz IMU sample in body axes, bias-corrected.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuSample {
    /// Angular rate about body x, y, z, deg/s.
    pub gyro_dps: [f32; 3],
    /// Specific force along body x, y, z, g.
    pub acc_g: [f32; 3],
}

/// An attitude estimate `[roll, pitch, yaw]` in body labels, degrees.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Estimate {
    /// Roll, pitch, yaw, deg.
    pub attitude_deg: [f32; 3],
}

/// Attitude references, degrees; `None` leaves that channel uncontrolled (zero offset),
/// as in the logs where only one channel was flown.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct References {
    /// Pitch reference, deg; `None` leaves pitch uncontrolled.
    pub pitch_deg: Option<f32>,
    /// Yaw reference, deg; `None` leaves yaw uncontrolled.
    pub yaw_deg: Option<f32>,
}

/// What a controller asks of the wings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// CPG offsets (CPG-aware controllers): the CPG keeps the rhythm.
    Offsets(Offsets),
    /// Servo pulses directly (CPG-agnostic controllers).
    Pulses(Pulses),
}

impl Command {
    /// The value it gives an output channel; `None` for a channel it does not carry.
    pub fn output(&self, channel: Channel) -> Option<f32> {
        match (self, channel) {
            (Command::Offsets(o), Channel::OffsetPitch) => Some(o.pitch_deg),
            (Command::Offsets(o), Channel::OffsetYaw) => Some(o.yaw_deg),
            (Command::Pulses(p), Channel::PwmLeft) => Some(p.left_us),
            (Command::Pulses(p), Channel::PwmRight) => Some(p.right_us),
            _ => None,
        }
    }
}

/// IMU sample → attitude estimate, once per control step.
pub trait Estimator {
    /// Takes in one sample and returns the attitude estimate after it.
    fn estimate(&mut self, imu: &ImuSample) -> Estimate;
    /// Forgets what the past samples built up (the cascade calls it when it leaves the
    /// failsafe: the state before the outage no longer describes the robot).
    fn reset(&mut self);
}

/// Estimate, raw sample and references → wing command, once per control step.
pub trait Controller {
    /// The wing command for this step, from the current estimate, the sample it was made
    /// from and the references.
    fn command(&mut self, estimate: &Estimate, imu: &ImuSample, references: &References) -> Command;
    /// Forgets its state (integrators, memory), as [`Estimator::reset`].
    fn reset(&mut self);
}

// Borrowed estimators and controllers (e.g. trait objects) fly a `Cascade` too.
impl<T: Estimator + ?Sized> Estimator for &mut T {
    fn estimate(&mut self, imu: &ImuSample) -> Estimate {
        (**self).estimate(imu)
    }
    fn reset(&mut self) {
        (**self).reset();
    }
}

impl<T: Controller + ?Sized> Controller for &mut T {
    fn command(&mut self, estimate: &Estimate, imu: &ImuSample, references: &References) -> Command {
        (**self).command(estimate, imu, references)
    }
    fn reset(&mut self) {
        (**self).reset();
    }
}
