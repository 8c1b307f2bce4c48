//! The deployed cascade, as on the robot: per 100 Hz IMU sample, the input guard
//! ([`crate::failsafe`]) → estimator → (estimated states, references, gyro) → controller →
//! the actuator ([`crate::actuation`]: CPG offsets or direct pulses → servo pulses).
//!
//! Networks run through [`NetworkEstimator`] and [`NetworkController`], which implement the
//! onboard traits (`crate::flight`) over any [`NetworkRuntime`]; the baseline stack
//! implements them too. The simulator's closed loop flies this same `Cascade` (it only puts
//! its command delay between [`Cascade::decide`] and [`Cascade::actuate`]), so simulation
//! and firmware share every line from the IMU sample to the pulses. Pulses are always
//! finite and within the servo limits.
//!
//! Which inputs a controller network may read is decided here, once, at construction
//! ([`Source`]): a channel the cascade does not produce is refused, never fed as zero.

use crate::actuation::{Actuation, Actuator};
use crate::angle::wrap_deg;
use crate::artifact::{ArtifactError, MAX_IO, Network};
use crate::channel::Channel;
use crate::cpg::Offsets;
use crate::failsafe::{Admitted, Health, InputGuard};
use crate::flight::{Command, Controller, Estimate, Estimator, ImuSample, References};
use crate::heading::KinematicHeading;
use crate::mounting::Mounting;
use crate::onboard::OnboardConfig;
use crate::pwm::Pulses;
use crate::runtime::{NetworkRuntime, Signals};
use crate::yaw::{YawIntegrator, YawRateHead};

/// Where a network input comes from onboard.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// Gyro axis, deg/s.
    Gyro(usize),
    /// Accelerometer axis, g.
    Acc(usize),
    /// The heading rate the IMU implies ([`crate::heading`]), deg/s.
    HeadingRate,
    /// The estimator's roll, deg.
    Roll,
    /// The estimator's pitch, deg.
    Pitch,
    /// The estimator's yaw, deg (a network estimator integrates it from its yaw rate).
    Yaw,
    /// The pitch reference, deg; without one, the current pitch (no error to correct).
    RefPitch,
    /// The yaw reference, deg; without one, the current yaw (no error to correct).
    RefYaw,
    /// `wrap(reference yaw − yaw)`.
    YawError,
}

impl Source {
    /// Where `channel` comes from, if the cascade produces it.
    pub fn of(channel: Channel) -> Option<Source> {
        Some(match channel {
            Channel::GyroX => Source::Gyro(0),
            Channel::GyroY => Source::Gyro(1),
            Channel::GyroZ => Source::Gyro(2),
            Channel::AccX => Source::Acc(0),
            Channel::AccY => Source::Acc(1),
            Channel::AccZ => Source::Acc(2),
            Channel::HeadingRateImu => Source::HeadingRate,
            Channel::Roll => Source::Roll,
            Channel::Pitch => Source::Pitch,
            Channel::Yaw => Source::Yaw,
            Channel::RefPitch => Source::RefPitch,
            Channel::RefYaw => Source::RefYaw,
            Channel::YawError => Source::YawError,
            Channel::YawRate
            | Channel::YawRateSlow
            | Channel::YawRateSteady
            | Channel::YawRateCorrection
            | Channel::OffsetPitch
            | Channel::OffsetYaw
            | Channel::PwmLeft
            | Channel::PwmRight => return None,
        })
    }

    /// Read from the IMU alone (directly, or through a filter of it).
    pub fn is_imu(self) -> bool {
        matches!(self, Source::Gyro(_) | Source::Acc(_) | Source::HeadingRate)
    }
}

/// A network's inputs, assembled each step from what the cascade has: the IMU sample, the
/// estimate and the references, and — for a network that reads it — the kinematic heading
/// rate, whose filter it keeps. The exporter's reference cascade assembles with this same
/// type, so training-side parity and the robot read the same numbers.
#[derive(Debug, Clone)]
pub struct InputAssembly {
    sources: [Source; MAX_IO],
    count: usize,
    heading: Option<KinematicHeading>,
}

impl InputAssembly {
    /// For `sources` (at most [`MAX_IO`]), at the onboard mounting and rate.
    pub fn new(sources: &[Source], onboard: &OnboardConfig) -> Self {
        let count = sources.len().min(MAX_IO);
        let mut slots = [Source::Gyro(0); MAX_IO];
        slots[..count].copy_from_slice(&sources[..count]);
        let heading = sources
            .contains(&Source::HeadingRate)
            .then(|| KinematicHeading::new(onboard.mounting, onboard.sample_period_s()));
        InputAssembly { sources: slots, count, heading }
    }

    /// This step's inputs (physical units), in the network's order.
    pub fn assemble(&mut self, estimate: &Estimate, imu: &ImuSample, references: &References) -> Signals {
        let heading_rate_dps = self.heading.as_mut().map_or(0.0, |h| h.update(imu));
        let [roll, pitch, yaw] = estimate.attitude_deg;
        let ref_yaw = references.yaw_deg.unwrap_or(yaw);
        let mut input = [0.0_f32; MAX_IO];
        for (x, source) in input.iter_mut().zip(&self.sources[..self.count]) {
            *x = match *source {
                Source::Gyro(axis) => imu.gyro_dps[axis],
                Source::Acc(axis) => imu.acc_g[axis],
                Source::HeadingRate => heading_rate_dps,
                Source::Roll => roll,
                Source::Pitch => pitch,
                Source::Yaw => yaw,
                Source::RefPitch => references.pitch_deg.unwrap_or(pitch),
                Source::RefYaw => ref_yaw,
                Source::YawError => wrap_deg(ref_yaw - yaw),
            };
        }
        input
    }

    /// Forgets the heading filter's attitude.
    pub fn reset(&mut self) {
        if let Some(heading) = self.heading.as_mut() {
            heading.reset();
        }
    }
}

/// The sources of a network's inputs; fails on the first channel the cascade does not
/// produce, or (`imu_only`) that is not an IMU channel.
fn sources(network: &Network<'_>, imu_only: bool, onboard: &OnboardConfig) -> Result<InputAssembly, ArtifactError> {
    let mut sources = [Source::Gyro(0); MAX_IO];
    for (slot, channel) in sources.iter_mut().zip(network.input_channels()) {
        *slot = match Source::of(*channel) {
            Some(source) if source.is_imu() || !imu_only => source,
            Some(_) => return Err(ArtifactError::Wiring("estimator inputs must be IMU channels")),
            None => return Err(ArtifactError::UnavailableInput(*channel)),
        };
    }
    Ok(InputAssembly::new(&sources[..network.inputs()], onboard))
}

/// Where each estimate comes from in the estimator's outputs.
#[derive(Debug, Clone, Copy, PartialEq)]
struct EstimatorOutputs {
    roll: usize,
    pitch: usize,
    yaw_rate: YawRateHead,
}

/// An estimator network: IMU channels in; roll, pitch and a yaw rate out (or the kinematic yaw
/// head's correction, or nothing for the kinematic head alone: [`YawRateHead`]); yaw integrated.
#[derive(Debug, Clone)]
pub struct NetworkEstimator<R> {
    runtime: R,
    inputs: InputAssembly,
    outputs: EstimatorOutputs,
    mounting: Mounting,
    yaw: YawIntegrator,
    yaw_rate_dps: f32,
}

impl<R: NetworkRuntime> NetworkEstimator<R> {
    /// Checks that the runtime's network reads only IMU channels and writes roll and pitch;
    /// integrates the yaw and filters the IMU at the onboard rate and mounting.
    pub fn new(runtime: R, onboard: &OnboardConfig) -> Result<Self, ArtifactError> {
        let network = runtime.network();
        let inputs = sources(network, true, onboard)?;
        let yaw_rate = YawRateHead::of(network.output_channels());
        let outputs = match (network.output_index(Channel::Roll), network.output_index(Channel::Pitch)) {
            (Some(roll), Some(pitch)) => EstimatorOutputs { roll, pitch, yaw_rate },
            _ => return Err(ArtifactError::Wiring("estimator outputs must include roll and pitch")),
        };
        Ok(NetworkEstimator {
            runtime,
            inputs,
            outputs,
            mounting: onboard.mounting,
            yaw: YawIntegrator::new(0.0, onboard.sample_period_s()),
            yaw_rate_dps: 0.0,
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

    /// The runtime (for its network and activity).
    pub fn runtime(&self) -> &R {
        &self.runtime
    }
}

impl<R: NetworkRuntime> Estimator for NetworkEstimator<R> {
    fn estimate(&mut self, imu: &ImuSample) -> Estimate {
        let input = self.inputs.assemble(&Estimate::default(), imu, &References::default());
        let mut output = [0.0_f32; MAX_IO];
        self.runtime.step(&input, &mut output);
        let (roll, pitch) = (output[self.outputs.roll], output[self.outputs.pitch]);
        self.yaw_rate_dps = self.outputs.yaw_rate.yaw_rate_dps(&output, roll, pitch, imu.gyro_dps, &self.mounting);
        let yaw = self.yaw.update(self.yaw_rate_dps);
        Estimate { attitude_deg: [roll, pitch, yaw] }
    }

    /// The network's state; the yaw keeps its heading (integration restarts from it).
    fn reset(&mut self) {
        self.runtime.reset();
        self.inputs.reset();
        self.yaw.reset(self.yaw.yaw_deg());
        self.yaw_rate_dps = 0.0;
    }
}

/// What a controller network commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandKind {
    /// CPG offsets: the outputs of the pitch and the yaw offset (either may be absent).
    Offsets {
        /// Output index of the pitch offset, if it commands one.
        pitch: Option<usize>,
        /// Output index of the yaw offset, if it commands one.
        yaw: Option<usize>,
    },
    /// Both pulse widths: their outputs.
    Pulses {
        /// Output index of the left pulse width.
        left: usize,
        /// Output index of the right pulse width.
        right: usize,
    },
}

/// A controller network: references, estimates and IMU channels in; offsets or pulses out.
#[derive(Debug, Clone)]
pub struct NetworkController<R> {
    runtime: R,
    inputs: InputAssembly,
    command: CommandKind,
}

impl<R: NetworkRuntime> NetworkController<R> {
    /// Checks the network's inputs (each produced by the cascade) and outputs (pitch and/or
    /// yaw offsets, or both pulse widths).
    pub fn new(runtime: R, onboard: &OnboardConfig) -> Result<Self, ArtifactError> {
        let network = runtime.network();
        let inputs = sources(network, false, onboard)?;
        let find = |wanted: Channel| network.output_index(wanted);
        let command = match (
            find(Channel::OffsetPitch),
            find(Channel::OffsetYaw),
            find(Channel::PwmLeft),
            find(Channel::PwmRight),
        ) {
            (pitch, yaw, None, None) if pitch.is_some() || yaw.is_some() => CommandKind::Offsets { pitch, yaw },
            (None, None, Some(left), Some(right)) => CommandKind::Pulses { left, right },
            _ => return Err(ArtifactError::Wiring("controller outputs must be offsets, or both pulse widths")),
        };
        Ok(NetworkController { runtime, inputs, command })
    }

    /// The runtime (for its network and activity).
    pub fn runtime(&self) -> &R {
        &self.runtime
    }

    /// What it drives.
    pub fn command_kind(&self) -> CommandKind {
        self.command
    }
}

impl<R: NetworkRuntime> Controller for NetworkController<R> {
    fn command(&mut self, estimate: &Estimate, imu: &ImuSample, references: &References) -> Command {
        let input = self.inputs.assemble(estimate, imu, references);
        let mut output = [0.0_f32; MAX_IO];
        self.runtime.step(&input, &mut output);
        match self.command {
            CommandKind::Offsets { pitch, yaw } => Command::Offsets(Offsets {
                pitch_deg: pitch.map_or(0.0, |i| output[i]),
                yaw_deg: yaw.map_or(0.0, |i| output[i]),
            }),
            CommandKind::Pulses { left, right } => {
                Command::Pulses(Pulses { left_us: output[left], right_us: output[right] })
            }
        }
    }

    fn reset(&mut self) {
        self.runtime.reset();
        self.inputs.reset();
    }
}

/// What the cascade decided in one step, before actuation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// This step's estimate (the last one while in the failsafe).
    pub estimate: Estimate,
    /// `None` in the failsafe: park the wings.
    pub command: Option<Command>,
    /// The IMU sample was rejected and the last good one used.
    pub held_sample: bool,
}

/// One cascade step's results.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CascadeOutput {
    /// The estimate and command of this step.
    pub decision: Decision,
    /// What the wings were given (CPG phase, strokes, pulses).
    pub actuation: Actuation,
}

/// Input guard → estimator → controller → actuator.
#[derive(Debug, Clone)]
pub struct Cascade<E, C> {
    /// The attitude estimator (a network, or the baseline's Madgwick).
    pub estimator: E,
    /// The controller (a network, or the baseline's PIDs).
    pub controller: C,
    actuator: Actuator,
    guard: InputGuard,
    last_estimate: Estimate,
}

impl<E: Estimator, C: Controller> Cascade<E, C> {
    /// The cascade configured as `onboard` says (an artifact's, or the stack config's).
    pub fn new(estimator: E, controller: C, onboard: &OnboardConfig) -> Self {
        Cascade {
            estimator,
            controller,
            actuator: Actuator::new(onboard.cpg(), onboard.servos),
            guard: onboard.failsafe.init(onboard.sample_period_s()),
            last_estimate: Estimate::default(),
        }
    }

    /// One control step: decide, then actuate.
    pub fn step(&mut self, imu: &ImuSample, references: &References) -> CascadeOutput {
        let decision = self.decide(imu, references);
        CascadeOutput { decision, actuation: self.actuate(decision.command.as_ref()) }
    }

    /// The first half of a step: checks the inputs, then estimates and commands (or, in the
    /// failsafe, neither).
    pub fn decide(&mut self, imu: &ImuSample, references: &References) -> Decision {
        match self.guard.admit(imu, references) {
            Admitted::Failsafe => Decision { estimate: self.last_estimate, command: None, held_sample: true },
            Admitted::Fly { imu, references, held_sample, recovered } => {
                if recovered {
                    self.estimator.reset();
                    self.controller.reset();
                }
                let estimate = self.estimator.estimate(&imu);
                let command = self.controller.command(&estimate, &imu, &references);
                self.last_estimate = estimate;
                Decision { estimate, command: Some(command), held_sample }
            }
        }
    }

    /// The second half of a step: the command to the wings (`None`: parked).
    pub fn actuate(&mut self, command: Option<&Command>) -> Actuation {
        match command {
            Some(command) => self.actuator.actuate(command),
            None => self.actuator.park(),
        }
    }

    /// Rejected inputs and failsafe entries so far.
    pub fn health(&self) -> Health {
        self.guard.health()
    }

    /// CPG and servos.
    pub fn actuator(&self) -> &Actuator {
        &self.actuator
    }

    /// CPG and servos (to change the flapping frequency, as the simulator's pilot does).
    pub fn actuator_mut(&mut self) -> &mut Actuator {
        &mut self.actuator
    }
}

#[cfg(test)]
mod tests {
    use alloc::vec;
    use alloc::vec::Vec;

    use super::*;
    use crate::artifact::{ArtifactBuf, LayerSpec, NetworkSpec, NeuronKind, build};
    use crate::onboard::tests::airpulse;
    use crate::runtime::{EventSnn, LifArrays};

    /// Weights and thresholds spread over the neurons, so that they fire at different rates
    /// and their state matters.
    fn layer(fan_in: usize, neurons: usize, weight: f32) -> LayerSpec {
        let spread = |k: usize, j: usize| weight * (0.3 + ((k * 7 + j * 3) % 11) as f32 / 10.0);
        LayerSpec {
            neurons,
            input_by_source: (0..fan_in * neurons).map(|i| spread(i % neurons, i / neurons)).collect(),
            recurrent_by_source: Some(
                (0..neurons * neurons).map(|i| 0.1 * spread(i % neurons, i / neurons) - 0.05).collect(),
            ),
            current_leak: vec![0.8; neurons],
            voltage_leak: vec![0.8; neurons],
            threshold: (0..neurons).map(|k| 1.0 + 0.8 * k as f32).collect(),
        }
    }

    fn estimator_spec() -> NetworkSpec {
        NetworkSpec {
            kind: NeuronKind::Spiking,
            input_channels: Channel::IMU.to_vec(),
            output_channels: vec![Channel::Roll, Channel::Pitch, Channel::YawRate],
            input_scale: vec![0.01, 0.01, 0.01, 1.0, 1.0, 1.0],
            output_scale: vec![0.1, 0.1, 0.1],
            layers: vec![layer(6, 4, 0.3)],
            readout_by_source: (0..12).map(|k| 0.1 + 0.05 * k as f32).collect(),
        }
    }

    fn controller_spec(inputs: Vec<Channel>) -> NetworkSpec {
        NetworkSpec {
            kind: NeuronKind::Spiking,
            input_scale: vec![0.03; inputs.len()],
            layers: vec![layer(inputs.len(), 5, 0.4)],
            input_channels: inputs,
            output_channels: vec![Channel::OffsetPitch],
            output_scale: vec![0.1],
            readout_by_source: vec![0.3; 5],
        }
    }

    fn artifact() -> ArtifactBuf {
        let controller = controller_spec(vec![Channel::RefPitch, Channel::Pitch, Channel::GyroY]);
        ArtifactBuf::new(&build(&airpulse(), &[estimator_spec(), controller]))
    }

    type TestCascade<'a> =
        Cascade<NetworkEstimator<EventSnn<'a, LifArrays<4>>>, NetworkController<EventSnn<'a, LifArrays<5>>>>;

    fn cascade(buffer: &ArtifactBuf) -> TestCascade<'_> {
        let artifact = buffer.parse().unwrap();
        let (e, c) = (artifact.estimator().unwrap(), artifact.controller().unwrap());
        let onboard = artifact.onboard();
        let estimator = NetworkEstimator::new(EventSnn::new(e, LifArrays::new()).unwrap(), onboard);
        let controller = NetworkController::new(EventSnn::new(c, LifArrays::new()).unwrap(), onboard);
        Cascade::new(estimator.unwrap(), controller.unwrap(), onboard)
    }

    /// A flapping robot's sample at step `k`.
    fn clean(k: usize) -> ImuSample {
        let phase = k as f32 * 0.2;
        ImuSample { gyro_dps: [300.0 * libm::sinf(phase), 50.0, -20.0], acc_g: [0.3, 0.0, 0.95] }
    }

    const PITCH: References = References { pitch_deg: Some(-20.0), yaw_deg: None };

    fn within_limits(out: &CascadeOutput) -> bool {
        let p = out.actuation.pulses;
        (500.0..=2500.0).contains(&p.left_us) && (500.0..=2500.0).contains(&p.right_us)
    }

    #[test]
    fn short_bursts_hold_the_last_good_sample() {
        let buffer = artifact();
        let mut cascade = cascade(&buffer);
        // A clean twin fed the last good sample in place of every bad one must agree exactly.
        let mut twin = cascade.clone();
        let mut last_good = ImuSample { gyro_dps: [0.0; 3], acc_g: [0.0, 0.0, 1.0] };
        let mut held = 0;
        for k in 0..400 {
            // Bursts of 5 (within the 100 ms limit) and single bad values, on every channel.
            let corrupt = match k % 50 {
                10..=14 => Some(f32::NAN),
                30 => Some(f32::INFINITY),
                31 => Some(f32::NEG_INFINITY),
                40 => Some(1e30),
                _ => None,
            };
            let mut sample = clean(k);
            if let Some(bad) = corrupt {
                let channel = k % 6;
                if channel < 3 { sample.gyro_dps[channel] = bad } else { sample.acc_g[channel - 3] = bad }
            } else {
                last_good = sample;
            }
            let out = cascade.step(&sample, &PITCH);
            let reference = twin.step(&last_good, &PITCH);
            held += usize::from(out.decision.held_sample);
            assert_eq!(out.actuation.pulses, reference.actuation.pulses, "step {k}");
            assert!(out.decision.estimate.attitude_deg.iter().all(|v| v.is_finite()));
            assert!(within_limits(&out));
        }
        assert_eq!(held, 8 * 8);
        let health = cascade.health();
        assert_eq!((health.rejected_samples, health.failsafe_entries), (64, 0));
    }

    #[test]
    fn long_outages_park_the_wings_and_recovery_resets_the_networks() {
        let buffer = artifact();
        let mut cascade = cascade(&buffer);
        let mut twin = cascade.clone();
        let parked = Pulses { left_us: 1400.0, right_us: 1600.0 };
        let mut spiking_steps = 0;
        for k in 0..600 {
            // Outages of 30 steps (0.3 s, beyond the 0.1 s limit) at 100 and 350.
            let outage = (100..130).contains(&k) || (350..380).contains(&k);
            let sample = if outage { ImuSample { gyro_dps: [f32::NAN; 3], acc_g: [f32::NAN; 3] } } else { clean(k) };
            let out = cascade.step(&sample, &PITCH);
            // The twin: held for 10 steps, parked after, networks reset at the first good sample.
            let in_failsafe = outage && (k % 250) >= 110;
            let mut twin_command = None;
            let expected = if in_failsafe {
                twin.actuate(None)
            } else {
                if !outage && (k == 130 || k == 380) {
                    twin.estimator.reset();
                    twin.controller.reset();
                }
                let sample = if outage { clean(99 + 250 * (k / 350)) } else { clean(k) };
                let command = twin.decide_unguarded(&sample);
                twin_command = Some(command);
                twin.actuate(Some(&command))
            };
            assert_eq!(out.actuation.pulses, expected.pulses, "step {k}");
            assert_eq!(out.decision.command.is_none(), in_failsafe, "step {k}");
            assert_eq!(out.decision.command, twin_command, "step {k}");
            let active = cascade.controller.runtime().activity(0);
            spiking_steps += usize::from(active > 0 && active < 5);
            if in_failsafe {
                assert_eq!(out.actuation.pulses, parked);
            }
            assert!(within_limits(&out));
        }
        let health = cascade.health();
        assert_eq!((health.rejected_samples, health.failsafe_entries, health.in_failsafe), (60, 2, false));
        assert!(
            spiking_steps > 300,
            "partly active networks, whose state matters' state must matter ({spiking_steps})"
        );
    }

    impl TestCascade<'_> {
        /// Estimator and controller on a sample, without the guard.
        fn decide_unguarded(&mut self, imu: &ImuSample) -> Command {
            let estimate = self.estimator.estimate(imu);
            self.controller.command(&estimate, imu, &PITCH)
        }
    }

    #[test]
    fn bad_references_never_reach_the_networks() {
        let buffer = artifact();
        let mut cascade = cascade(&buffer);
        let mut twin = cascade.clone();
        for k in 0..300 {
            let bad = [f32::NAN, f32::INFINITY, -f32::INFINITY, 1e30, -195.0][k % 5];
            let references =
                if (50..150).contains(&k) { References { pitch_deg: Some(bad), yaw_deg: Some(bad) } } else { PITCH };
            let out = cascade.step(&clean(k), &references);
            // The last good reference stands in: the twin flies the clean reference throughout.
            let expected = twin.step(&clean(k), &PITCH);
            assert_eq!(out.actuation.pulses, expected.actuation.pulses, "step {k}");
            assert!(out.decision.estimate.attitude_deg.iter().all(|v| v.is_finite()));
        }
        // Pitch and yaw rejected on each of the 100 steps (no yaw reference was ever good).
        assert_eq!(cascade.health().rejected_references, 200);
        assert_eq!(cascade.health().failsafe_entries, 0);
    }

    #[test]
    fn random_garbage_always_gives_finite_pulses_within_limits() {
        let buffer = artifact();
        let mut cascade = cascade(&buffer);
        let mut state = 12345u32;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            state
        };
        let garbage = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 1e30, -1e30, f32::MAX, 5000.0, -17.0];
        let mut burst = 0;
        for k in 0..3000 {
            if burst == 0 && next() % 20 == 0 {
                burst = 1 + next() as usize % 40;
            }
            let mut sample = clean(k);
            let mut references = PITCH;
            if burst > 0 {
                burst -= 1;
                let bad = garbage[next() as usize % garbage.len()];
                match next() % 8 {
                    channel @ 0..=2 => sample.gyro_dps[channel as usize] = bad,
                    channel @ 3..=5 => sample.acc_g[channel as usize - 3] = bad,
                    6 => references.pitch_deg = Some(bad),
                    _ => references.yaw_deg = Some(bad),
                }
            }
            let out = cascade.step(&sample, &references);
            assert!(within_limits(&out), "step {k}: {:?}", out.actuation.pulses);
            assert!(out.decision.estimate.attitude_deg.iter().all(|v| v.is_finite()), "step {k}");
        }
        let health = cascade.health();
        assert!(health.failsafe_entries > 0 && health.rejected_samples > 0 && health.rejected_references > 0);
    }

    #[test]
    fn inputs_assemble_from_the_sample_the_estimate_and_the_heading_filter() {
        let onboard = airpulse();
        let sources = [Source::Gyro(2), Source::HeadingRate, Source::Pitch, Source::YawError];
        let mut assembly = InputAssembly::new(&sources, &onboard);
        let mut heading = KinematicHeading::new(onboard.mounting, onboard.sample_period_s());
        let estimate = Estimate { attitude_deg: [1.0, -20.0, 170.0] };
        let references = References { pitch_deg: None, yaw_deg: Some(-170.0) };
        for k in 0..50 {
            let sample = clean(k);
            let input = assembly.assemble(&estimate, &sample, &references);
            assert_eq!(input[..4], [sample.gyro_dps[2], heading.update(&sample), -20.0, 20.0], "step {k}");
            assert!(input[4..].iter().all(|x| *x == 0.0));
        }
        // A reset forgets the filter's attitude: it starts again from the next sample.
        assembly.reset();
        let mut fresh = KinematicHeading::new(onboard.mounting, onboard.sample_period_s());
        let sample = clean(7);
        assert_eq!(assembly.assemble(&estimate, &sample, &references)[1], fresh.update(&sample));
        // Networks that do not read it keep no filter.
        assert!(InputAssembly::new(&sources[..1], &onboard).heading.is_none());
    }

    #[test]
    fn controllers_reading_what_the_cascade_does_not_produce_are_refused() {
        for channel in [Channel::YawRate, Channel::YawRateSlow, Channel::OffsetPitch, Channel::PwmLeft] {
            let spec = controller_spec(vec![Channel::RefPitch, channel]);
            let buffer = ArtifactBuf::new(&build(&airpulse(), &[estimator_spec(), spec]));
            let c = buffer.parse().unwrap().controller().unwrap();
            let refused = NetworkController::new(EventSnn::new(c, LifArrays::<5>::new()).unwrap(), &airpulse()).err();
            assert_eq!(refused, Some(ArtifactError::UnavailableInput(channel)));
        }
        // An estimator reading a non-IMU channel.
        let mut spec = estimator_spec();
        spec.input_channels[0] = Channel::Pitch;
        let buffer = ArtifactBuf::new(&build(&airpulse(), &[spec]));
        let e = buffer.parse().unwrap().estimator().unwrap();
        let refused = NetworkEstimator::new(EventSnn::new(e, LifArrays::<4>::new()).unwrap(), &airpulse()).err();
        assert!(matches!(refused, Some(ArtifactError::Wiring(_))));
    }

    #[test]
    fn an_estimator_of_roll_and_pitch_alone_integrates_the_kinematics() {
        let mut spec = estimator_spec();
        spec.output_channels.truncate(2);
        spec.output_scale.truncate(2);
        spec.readout_by_source.truncate(8);
        let buffer = ArtifactBuf::new(&build(&airpulse(), &[spec]));
        let onboard = airpulse();
        let e = buffer.parse().unwrap().estimator().unwrap();
        let mut estimator = NetworkEstimator::new(EventSnn::new(e, LifArrays::<4>::new()).unwrap(), &onboard).unwrap();
        let mut yaw = YawIntegrator::new(0.0, onboard.sample_period_s());
        for k in 0..50 {
            let sample = clean(k);
            let [roll, pitch, integrated] = estimator.estimate(&sample).attitude_deg;
            let kinematic = crate::heading::heading_rate_at_dps(&onboard.mounting, sample.gyro_dps, roll, pitch);
            assert_eq!(estimator.yaw_rate_dps(), kinematic, "step {k}");
            assert_eq!(integrated, yaw.update(kinematic), "step {k}");
        }
    }

    #[test]
    fn an_estimator_writing_a_correction_integrates_the_kinematic_head() {
        let mut spec = estimator_spec();
        spec.output_channels[2] = Channel::YawRateCorrection;
        let buffer = ArtifactBuf::new(&build(&airpulse(), &[spec.clone()]));
        let onboard = airpulse();
        let e = buffer.parse().unwrap().estimator().unwrap();
        let mut estimator = NetworkEstimator::new(EventSnn::new(e, LifArrays::<4>::new()).unwrap(), &onboard).unwrap();
        // The same network writing a yaw rate gives the raw outputs to compare with.
        spec.output_channels[2] = Channel::YawRate;
        let raw_buffer = ArtifactBuf::new(&build(&airpulse(), &[spec]));
        let raw = raw_buffer.parse().unwrap().estimator().unwrap();
        let mut raw = NetworkEstimator::new(EventSnn::new(raw, LifArrays::<4>::new()).unwrap(), &onboard).unwrap();
        let mut yaw = YawIntegrator::new(0.0, onboard.sample_period_s());
        for k in 0..50 {
            let sample = clean(k);
            let estimate = estimator.estimate(&sample);
            let out = raw.estimate(&sample);
            let [roll, pitch, _] = out.attitude_deg;
            assert_eq!(estimate.attitude_deg[..2], out.attitude_deg[..2], "step {k}");
            let bound = crate::yaw::MAX_YAW_RATE_CORRECTION_DPS;
            let kinematic = crate::heading::heading_rate_at_dps(&onboard.mounting, sample.gyro_dps, roll, pitch);
            let expected = kinematic + raw.yaw_rate_dps().clamp(-bound, bound);
            assert_eq!(estimator.yaw_rate_dps(), expected, "step {k}");
            assert_eq!(estimate.attitude_deg[2], yaw.update(expected), "step {k}");
        }
    }
}
