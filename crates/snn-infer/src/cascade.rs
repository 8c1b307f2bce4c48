//! The deployed cascade, as on the robot: per 100 Hz IMU sample, estimator → (estimated
//! states, references, gyro) → controller → CPG offsets or direct pulses → servo pulses.
//!
//! Networks run through [`NetworkEstimator`] and [`NetworkController`], which implement the
//! onboard traits (`crate::flight`) over any [`NetworkRuntime`], so the simulator's closed
//! loop flies the same code as firmware. Non-finite IMU samples never propagate: the cascade
//! holds the last good sample (initially at rest, level) and counts the rejects; pulses are
//! always finite and within the servo limits.

use crate::angle::wrap_deg;
use crate::artifact::{ArtifactError, Channel, Network};
use crate::cpg::{Cpg, Offsets};
use crate::flight::{Command, Controller, Estimate, Estimator, ImuSample};
use crate::pwm::{Pulses, ServoPair};
use crate::runtime::{MAX_IO, NetworkRuntime};
use crate::stack::References;
use crate::yaw::YawIntegrator;

/// Where each estimate comes from in the estimator's outputs.
#[derive(Debug, Clone, Copy, PartialEq)]
struct EstimatorOutputs {
    roll: usize,
    pitch: usize,
    yaw_rate: usize,
}

/// An estimator network: IMU channels in; roll, pitch and yaw rate out; yaw integrated.
#[derive(Debug, Clone)]
pub struct NetworkEstimator<'a, R> {
    runtime: R,
    inputs: [Channel; MAX_IO],
    input_count: usize,
    outputs: EstimatorOutputs,
    yaw: YawIntegrator,
    yaw_rate_dps: f32,
    network: Network<'a>,
}

impl<'a, R: NetworkRuntime> NetworkEstimator<'a, R> {
    /// Checks that the network reads only IMU channels and writes roll, pitch and yaw rate.
    pub fn new(network: Network<'a>, runtime: R, sample_period_s: f32) -> Result<Self, ArtifactError> {
        let mut inputs = [Channel::GyroX; MAX_IO];
        for (i, slot) in inputs.iter_mut().enumerate().take(network.inputs()) {
            let channel = network.input_channel(i);
            if !matches!(
                channel,
                Channel::GyroX | Channel::GyroY | Channel::GyroZ | Channel::AccX | Channel::AccY | Channel::AccZ
            ) {
                return Err(ArtifactError::Malformed("estimator input channel (IMU only)"));
            }
            *slot = channel;
        }
        let find = |wanted: Channel| (0..network.outputs()).find(|&o| network.output_channel(o) == wanted);
        let yaw_rate = (0..network.outputs()).find(|&o| network.output_channel(o).is_yaw_rate());
        let outputs = match (find(Channel::Roll), find(Channel::Pitch), yaw_rate) {
            (Some(roll), Some(pitch), Some(yaw_rate)) => EstimatorOutputs { roll, pitch, yaw_rate },
            _ => return Err(ArtifactError::Malformed("estimator outputs (roll, pitch, yaw rate)")),
        };
        Ok(NetworkEstimator {
            runtime,
            inputs,
            input_count: network.inputs(),
            outputs,
            yaw: YawIntegrator::new(0.0, sample_period_s),
            yaw_rate_dps: 0.0,
            network,
        })
    }

    /// The yaw integrator (to reset it to an external heading).
    pub fn yaw_mut(&mut self) -> &mut YawIntegrator {
        &mut self.yaw
    }

    /// The last predicted yaw rate, deg/s.
    pub fn yaw_rate_dps(&self) -> f32 {
        self.yaw_rate_dps
    }

    /// The runtime (for its activity).
    pub fn runtime(&self) -> &R {
        &self.runtime
    }

    /// The network it runs.
    pub fn network(&self) -> &Network<'a> {
        &self.network
    }
}

fn imu_channel(imu: &ImuSample, channel: Channel) -> f32 {
    match channel {
        Channel::GyroX => imu.gyro_dps[0],
        Channel::GyroY => imu.gyro_dps[1],
        Channel::GyroZ => imu.gyro_dps[2],
        Channel::AccX => imu.acc_g[0],
        Channel::AccY => imu.acc_g[1],
        Channel::AccZ => imu.acc_g[2],
        _ => 0.0,
    }
}

impl<R: NetworkRuntime> Estimator for NetworkEstimator<'_, R> {
    fn estimate(&mut self, imu: &ImuSample) -> Estimate {
        let mut input = [0.0_f32; MAX_IO];
        for (x, channel) in input.iter_mut().zip(&self.inputs[..self.input_count]) {
            *x = imu_channel(imu, *channel);
        }
        let mut output = [0.0_f32; MAX_IO];
        self.runtime.step(&input[..self.input_count], &mut output);
        self.yaw_rate_dps = output[self.outputs.yaw_rate];
        let yaw = self.yaw.update(self.yaw_rate_dps);
        Estimate { attitude_deg: [output[self.outputs.roll], output[self.outputs.pitch], yaw] }
    }
}

/// What a controller network commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum CommandKind {
    /// `(pitch output, yaw output)`: CPG offsets (either may be absent).
    Offsets(Option<usize>, Option<usize>),
    /// `(left, right)` pulse widths.
    Pulses(usize, usize),
}

/// A controller network: references, estimates and IMU channels in; offsets or pulses out.
#[derive(Debug, Clone)]
pub struct NetworkController<'a, R> {
    runtime: R,
    inputs: [Channel; MAX_IO],
    input_count: usize,
    command: CommandKind,
    network: Network<'a>,
}

impl<'a, R: NetworkRuntime> NetworkController<'a, R> {
    /// Checks the network's outputs: pitch and/or yaw offsets, or both pulse widths.
    pub fn new(network: Network<'a>, runtime: R) -> Result<Self, ArtifactError> {
        let mut inputs = [Channel::GyroX; MAX_IO];
        for (i, slot) in inputs.iter_mut().enumerate().take(network.inputs()) {
            *slot = network.input_channel(i);
        }
        let find = |wanted: Channel| (0..network.outputs()).find(|&o| network.output_channel(o) == wanted);
        let command = match (
            find(Channel::OffsetPitch),
            find(Channel::OffsetYaw),
            find(Channel::PwmLeft),
            find(Channel::PwmRight),
        ) {
            (pitch, yaw, None, None) if pitch.is_some() || yaw.is_some() => CommandKind::Offsets(pitch, yaw),
            (None, None, Some(left), Some(right)) => CommandKind::Pulses(left, right),
            _ => return Err(ArtifactError::Malformed("controller outputs (offsets, or both pulse widths)")),
        };
        Ok(NetworkController { runtime, inputs, input_count: network.inputs(), command, network })
    }

    /// The runtime (for its activity).
    pub fn runtime(&self) -> &R {
        &self.runtime
    }

    /// The network it runs.
    pub fn network(&self) -> &Network<'a> {
        &self.network
    }
}

/// A controller input channel's value: estimates, references (a channel without a
/// reference holds its current attitude: no error to correct), or IMU. The exporter's
/// reference cascade assembles controller inputs with this same function.
pub fn controller_input(channel: Channel, estimate: &Estimate, imu: &ImuSample, references: &References) -> f32 {
    let [roll, pitch, yaw] = estimate.attitude_deg;
    let ref_yaw = references.yaw_deg.unwrap_or(yaw);
    match channel {
        Channel::Roll => roll,
        Channel::Pitch => pitch,
        Channel::Yaw => yaw,
        Channel::RefPitch => references.pitch_deg.unwrap_or(pitch),
        Channel::RefYaw => ref_yaw,
        Channel::YawError => wrap_deg(ref_yaw - yaw),
        other => imu_channel(imu, other),
    }
}

impl<R: NetworkRuntime> Controller for NetworkController<'_, R> {
    fn command(&mut self, estimate: &Estimate, imu: &ImuSample, references: &References) -> Command {
        let mut input = [0.0_f32; MAX_IO];
        for (x, channel) in input.iter_mut().zip(&self.inputs[..self.input_count]) {
            *x = controller_input(*channel, estimate, imu, references);
        }
        let mut output = [0.0_f32; MAX_IO];
        self.runtime.step(&input[..self.input_count], &mut output);
        match self.command {
            CommandKind::Offsets(p, y) => Command::Offsets(Offsets {
                pitch_deg: p.map_or(0.0, |i| output[i]),
                yaw_deg: y.map_or(0.0, |i| output[i]),
            }),
            CommandKind::Pulses(l, r) => Command::Pulses(Pulses { left_us: output[l], right_us: output[r] }),
        }
    }
}

/// One cascade step's results.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CascadeOutput {
    pub estimate: Estimate,
    pub command: Command,
    /// Within the servo limits.
    pub pulses: Pulses,
    /// Whether the IMU sample was rejected (non-finite) and the last good one used.
    pub held_sample: bool,
}

/// Estimator → controller → CPG → servos.
#[derive(Debug, Clone)]
pub struct Cascade<E, C> {
    pub estimator: E,
    pub controller: C,
    cpg: Cpg,
    servos: ServoPair,
    last_good: ImuSample,
    rejected: u32,
}

impl<E: Estimator, C: Controller> Cascade<E, C> {
    pub fn new(estimator: E, controller: C, cpg: Cpg, servos: ServoPair) -> Self {
        let at_rest = ImuSample { gyro_dps: [0.0; 3], acc_g: [0.0, 0.0, 1.0] };
        Cascade { estimator, controller, cpg, servos, last_good: at_rest, rejected: 0 }
    }

    /// One control step.
    pub fn step(&mut self, imu: &ImuSample, references: &References) -> CascadeOutput {
        let finite = imu.gyro_dps.iter().chain(&imu.acc_g).all(|v| v.is_finite());
        if finite {
            self.last_good = *imu;
        } else {
            self.rejected = self.rejected.saturating_add(1);
        }
        let sample = self.last_good;
        let estimate = self.estimator.estimate(&sample);
        let command = self.controller.command(&estimate, &sample, references);
        let pulses = match command {
            Command::Offsets(offsets) => {
                let strokes = self.cpg.step(offsets);
                self.servos.pulses(strokes)
            }
            Command::Pulses(pulses) => {
                self.cpg.advance(1);
                let clamp = |p: f32, servo: &crate::pwm::ServoConfig| {
                    if p.is_finite() { p.clamp(servo.min_us, servo.max_us) } else { servo.center_us }
                };
                Pulses {
                    left_us: clamp(pulses.left_us, &self.servos.left),
                    right_us: clamp(pulses.right_us, &self.servos.right),
                }
            }
        };
        CascadeOutput { estimate, command, pulses, held_sample: !finite }
    }

    /// Samples rejected so far.
    pub fn rejected_samples(&self) -> u32 {
        self.rejected
    }

    /// The oscillator.
    pub fn cpg(&self) -> &Cpg {
        &self.cpg
    }
}

#[cfg(all(test, feature = "alloc"))]
mod tests {
    use alloc::vec;

    use super::*;
    use crate::artifact::{Artifact, LayerSpec, NetworkSpec, NeuronKind, build};
    use crate::cpg::CpgConfig;
    use crate::pwm::ServoConfig;
    use crate::runtime::{EventSnn, LifArrays};

    fn layer(fan_in: usize, neurons: usize, weight: f32) -> LayerSpec {
        LayerSpec {
            neurons,
            input_by_source: vec![weight; fan_in * neurons],
            recurrent_by_source: Some(vec![0.05; neurons * neurons]),
            current_leak: vec![0.8; neurons],
            voltage_leak: vec![0.8; neurons],
            threshold: vec![0.5; neurons],
        }
    }

    fn artifact_words() -> alloc::vec::Vec<u32> {
        let estimator = NetworkSpec {
            kind: NeuronKind::Spiking,
            input_channels: Channel::IMU.to_vec(),
            output_channels: vec![Channel::Roll, Channel::Pitch, Channel::YawRate],
            input_scale: vec![0.01, 0.01, 0.01, 1.0, 1.0, 1.0],
            output_scale: vec![0.1, 0.1, 0.1],
            layers: vec![layer(6, 4, 0.3)],
            readout_by_source: vec![0.2; 12],
        };
        let controller = NetworkSpec {
            kind: NeuronKind::Spiking,
            input_channels: vec![Channel::RefPitch, Channel::Pitch, Channel::GyroY],
            output_channels: vec![Channel::OffsetPitch],
            input_scale: vec![0.03, 0.03, 0.01],
            output_scale: vec![0.1],
            layers: vec![layer(3, 5, 0.4)],
            readout_by_source: vec![0.3; 5],
        };
        build(&[estimator, controller]).chunks(4).map(|c| u32::from_le_bytes(c.try_into().unwrap())).collect()
    }

    fn servos() -> ServoPair {
        let left = ServoConfig {
            center_us: 1400.0,
            us_per_deg: 11.0,
            trim_deg: 3.0,
            stroke_step_deg: 1.0,
            min_us: 500.0,
            max_us: 2500.0,
        };
        ServoPair { left, right: ServoConfig { center_us: 1600.0, us_per_deg: -11.0, ..left } }
    }

    #[test]
    fn non_finite_bursts_hold_the_last_good_sample() {
        let words = artifact_words();
        let artifact = Artifact::parse(bytemuck::cast_slice(&words)).unwrap();
        let (e, c) = (artifact.estimator().unwrap(), artifact.controller().unwrap());
        let cpg = CpgConfig { amplitude_deg: 64.4, frequency_hz: 3.25, initial_phase_rad: 0.0 }.init(0.01);
        let estimator = NetworkEstimator::new(e, EventSnn::new(e, LifArrays::<4>::new()).unwrap(), 0.01).unwrap();
        let controller = NetworkController::new(c, EventSnn::new(c, LifArrays::<5>::new()).unwrap()).unwrap();
        let mut cascade = Cascade::new(estimator, controller, cpg, servos());
        // A clean twin fed the last good sample in place of every bad one must agree exactly.
        let mut twin = cascade.clone();
        let references = References { pitch_deg: Some(-20.0), yaw_deg: None };
        let mut last_good = ImuSample { gyro_dps: [0.0; 3], acc_g: [0.0, 0.0, 1.0] };
        let mut held = 0;
        for k in 0..400 {
            let phase = k as f32 * 0.2;
            let clean = ImuSample { gyro_dps: [300.0 * libm::sinf(phase), 50.0, -20.0], acc_g: [0.3, 0.0, 0.95] };
            let corrupt = match k % 50 {
                10..=14 => Some(f32::NAN),
                30 => Some(f32::INFINITY),
                31 => Some(f32::NEG_INFINITY),
                _ => None,
            };
            let sample = match corrupt {
                Some(bad) => ImuSample { gyro_dps: [bad, 1.0, 2.0], acc_g: [0.0, bad, 1.0] },
                None => clean,
            };
            if corrupt.is_none() {
                last_good = clean;
            }
            let out = cascade.step(&sample, &references);
            let reference = twin.step(&last_good, &references);
            held += usize::from(out.held_sample);
            assert_eq!(out.pulses, reference.pulses, "step {k}");
            assert!(out.estimate.attitude_deg.iter().all(|v| v.is_finite()));
            assert!((500.0..=2500.0).contains(&out.pulses.left_us) && (500.0..=2500.0).contains(&out.pulses.right_us));
        }
        assert_eq!(held, 8 * 7);
        assert_eq!(cascade.rejected_samples(), 56);
    }
}
