//! What one control step of the cascade costs and how active its networks are, over a
//! recorded flight. One measurement serves the firmware (SysTick on the emulated
//! Cortex-M7) and the host benchmark (wall clock): only the [`Clock`] differs.
//!
//! The flight is the exporter's parity vector as `f32` rows (the `.flight` file that
//! `snn-train export` writes beside the artifact, little-endian): per step 6 IMU values,
//! 2 references (NaN when absent), the controller inputs the trained cascade assembled, and
//! the controller outputs the trained model computed.

use crate::artifact::{MAX_IO, MAX_LAYERS, Network};
use crate::cascade::{Cascade, NetworkController, NetworkEstimator};
use crate::flight::{ImuSample, References};
use crate::runtime::NetworkRuntime;

/// Largest difference from the trained model's outputs an exported network may show, in
/// scaled units (the exporter's parity check and the firmware's on-target check).
pub const PARITY_TOLERANCE: f32 = 1e-4;

/// The larger of two parity errors, NaN winning (`f32::max` would drop a NaN and let a
/// non-finite output pass).
pub fn worse_error(worst: f32, error: f32) -> f32 {
    if error.is_nan() || error > worst { error } else { worst }
}

/// A monotonic tick counter (cycles, instructions or nanoseconds).
pub trait Clock {
    /// The current tick count; only differences between two readings are used (wrapping).
    fn now(&mut self) -> u64;
}

/// IMU columns and references lead every row.
pub const LEADING: usize = 8;

/// A flattened parity flight, checked once.
#[derive(Debug, Clone, Copy)]
pub struct Flight<'a> {
    rows: &'a [f32],
    controller_inputs: usize,
    controller_outputs: usize,
}

/// Which network a per-network measurement feeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Feed {
    /// The six IMU columns.
    Estimator,
    /// The controller inputs the trained cascade assembled.
    Controller,
}

impl<'a> Flight<'a> {
    /// `None` when `rows` is not a whole number of rows of this layout.
    pub fn new(rows: &'a [f32], controller_inputs: usize, controller_outputs: usize) -> Option<Self> {
        let stride = LEADING + controller_inputs + controller_outputs;
        (controller_inputs <= MAX_IO && controller_outputs <= MAX_IO && rows.len().is_multiple_of(stride))
            .then_some(Flight { rows, controller_inputs, controller_outputs })
    }

    fn stride(&self) -> usize {
        LEADING + self.controller_inputs + self.controller_outputs
    }

    /// The rows of a `.flight` file (little-endian `f32`s); `None` unless they are whole rows
    /// for a controller with these many inputs and outputs.
    #[cfg(feature = "alloc")]
    pub fn rows_from_le_bytes(
        bytes: &[u8],
        controller_inputs: usize,
        controller_outputs: usize,
    ) -> Option<alloc::vec::Vec<f32>> {
        let (words, rest) = bytes.as_chunks::<4>();
        let rows: alloc::vec::Vec<f32> = words.iter().map(|w| f32::from_le_bytes(*w)).collect();
        (rest.is_empty() && Flight::new(&rows, controller_inputs, controller_outputs).is_some()).then_some(rows)
    }

    /// Recorded steps.
    pub fn steps(&self) -> usize {
        self.rows.len() / self.stride()
    }

    fn row(&self, step: usize) -> &'a [f32] {
        let stride = self.stride();
        &self.rows[step * stride..(step + 1) * stride]
    }

    /// The IMU sample of `step`.
    pub fn imu(&self, step: usize) -> ImuSample {
        let row = self.row(step);
        ImuSample { gyro_dps: [row[0], row[1], row[2]], acc_g: [row[3], row[4], row[5]] }
    }

    /// The references of `step`.
    pub fn references(&self, step: usize) -> References {
        let row = self.row(step);
        let present = |v: f32| if v.is_nan() { None } else { Some(v) };
        References { pitch_deg: present(row[6]), yaw_deg: present(row[7]) }
    }

    /// The inputs `feed` receives at `step`.
    pub fn inputs(&self, feed: Feed, step: usize) -> &'a [f32] {
        let row = self.row(step);
        match feed {
            Feed::Estimator => &row[..6],
            Feed::Controller => &row[LEADING..LEADING + self.controller_inputs],
        }
    }

    /// The controller outputs the trained model computed at `step`.
    pub fn expected(&self, step: usize) -> &'a [f32] {
        &self.row(step)[LEADING + self.controller_inputs..]
    }
}

/// Mean spikes (or active ReLU units) per neuron and step, per hidden layer, in ‰.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Rates {
    /// Per hidden layer, ‰ (entries past `layers` are 0).
    pub per_mille: [u32; MAX_LAYERS],
    /// Hidden layers of the network: the entries of `per_mille` that count.
    pub layers: usize,
}

/// Spike counts accumulated over steps.
#[derive(Clone, Copy)]
struct Activity {
    counts: [u64; MAX_LAYERS],
    steps: u64,
}

impl Activity {
    const fn new() -> Self {
        Activity { counts: [0; MAX_LAYERS], steps: 0 }
    }

    fn record<R: NetworkRuntime>(&mut self, runtime: &R) {
        for (count, layer) in self.counts.iter_mut().zip(0..runtime.network().layers().len()) {
            *count += runtime.activity(layer) as u64;
        }
        self.steps += 1;
    }

    fn rates(&self, network: &Network<'_>) -> Rates {
        let mut rates = Rates { layers: network.layers().len(), ..Rates::default() };
        for ((rate, count), layer) in rates.per_mille.iter_mut().zip(self.counts).zip(network.layers()) {
            *rate = (count * 1000 / (self.steps * layer.neurons as u64).max(1)) as u32;
        }
        rates
    }

    /// Over every hidden neuron of the network, ‰.
    fn overall(&self, network: &Network<'_>) -> u32 {
        let total: u64 = self.counts.iter().sum();
        (total * 1000 / (self.steps * network.hidden_neurons() as u64).max(1)) as u32
    }
}

/// One cascade flown over a flight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CascadeProfile {
    /// Mean [`Clock`] ticks of one whole cascade step.
    pub ticks_per_step: u64,
    /// The estimator network's activity.
    pub estimator: Rates,
    /// The controller network's activity.
    pub controller: Rates,
    /// Largest `|output − trained output| · output scale` over the flight and outputs.
    pub max_error_scaled: f32,
}

/// Flies the whole cascade (estimator, controller, CPG, servos) over `flight` from its
/// current state, timing each step.
pub fn profile_cascade<E: NetworkRuntime, C: NetworkRuntime, K: Clock>(
    cascade: &mut Cascade<NetworkEstimator<E>, NetworkController<C>>,
    flight: &Flight<'_>,
    clock: &mut K,
) -> CascadeProfile {
    let (mut estimator_activity, mut controller_activity) = (Activity::new(), Activity::new());
    let (mut ticks, mut worst) = (0u64, 0.0_f32);
    for step in 0..flight.steps() {
        let (imu, references) = (flight.imu(step), flight.references(step));
        let start = clock.now();
        let output = cascade.step(&imu, &references);
        ticks += clock.now().wrapping_sub(start);
        estimator_activity.record(cascade.estimator.runtime());
        controller_activity.record(cascade.controller.runtime());
        let controller = cascade.controller.runtime().network();
        for (o, expected) in flight.expected(step).iter().enumerate().take(controller.outputs()) {
            let channel = controller.output_channels()[o];
            let value = output.decision.command.and_then(|c| c.output(channel)).unwrap_or(f32::NAN);
            worst = worse_error(worst, ((value - expected) * controller.output_scale[o]).abs());
        }
    }
    CascadeProfile {
        ticks_per_step: ticks / flight.steps().max(1) as u64,
        estimator: estimator_activity.rates(cascade.estimator.runtime().network()),
        controller: controller_activity.rates(cascade.controller.runtime().network()),
        max_error_scaled: worst,
    }
}

/// One network alone over a flight's inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NetworkProfile {
    /// Mean [`Clock`] ticks of one network step.
    pub ticks_per_step: u64,
    /// Over all its hidden neurons, ‰.
    pub rate_per_mille: u32,
    /// The factor the recorded inputs were multiplied by.
    pub input_gain: f32,
}

/// Runs `runtime` from reset over the first `steps` steps of `feed`, the inputs multiplied
/// by `input_gain`.
pub fn profile_network<R: NetworkRuntime, K: Clock>(
    runtime: &mut R,
    flight: &Flight<'_>,
    feed: Feed,
    input_gain: f32,
    steps: usize,
    clock: &mut K,
) -> NetworkProfile {
    runtime.reset();
    let (mut input, mut output) = ([0.0_f32; MAX_IO], [0.0_f32; MAX_IO]);
    let mut activity = Activity::new();
    let mut ticks = 0u64;
    for step in 0..steps.min(flight.steps()) {
        let recorded = flight.inputs(feed, step);
        for (x, v) in input.iter_mut().zip(recorded) {
            *x = v * input_gain;
        }
        let start = clock.now();
        runtime.step(&input, &mut output);
        ticks += clock.now().wrapping_sub(start);
        activity.record(runtime);
    }
    NetworkProfile {
        ticks_per_step: ticks / activity.steps.max(1),
        rate_per_mille: activity.overall(runtime.network()),
        input_gain,
    }
}

/// A spiking network's artifact (with `onboard`) rewritten with every threshold multiplied
/// by `factor` — for spike trains, the same as dividing all its weights by `factor`, since
/// with a hard reset to zero the voltage is linear in the weights. A fixed-point network's
/// thresholds are rounded to its state unit (at most `i32::MAX`, where it never fires).
#[cfg(feature = "alloc")]
pub fn with_threshold_factor(
    network: &Network<'_>,
    onboard: &crate::onboard::OnboardConfig,
    factor: f32,
) -> alloc::vec::Vec<u8> {
    if let Some(mut fixed) = crate::artifact::FixedNetworkSpec::of(network) {
        for layer in &mut fixed.layers {
            for t in &mut layer.threshold {
                *t = libm::round(f64::from(*t) * f64::from(factor)).min(f64::from(i32::MAX)) as i32;
            }
        }
        return crate::artifact::build(onboard, &[fixed]);
    }
    let mut spec = crate::artifact::NetworkSpec::from(network);
    for layer in &mut spec.layers {
        layer.threshold.iter_mut().for_each(|t| *t *= factor);
    }
    crate::artifact::build(onboard, &[spec])
}

/// The threshold factor (bisected in log space over `1/64..=64`) that brings the mean spike
/// rate of the event-driven runtime over the first `steps` of `feed` closest to
/// `target_per_mille`, and the rewritten artifact ([`with_threshold_factor`]).
#[cfg(feature = "alloc")]
pub fn threshold_factor_for_rate(
    network: &Network<'_>,
    onboard: &crate::onboard::OnboardConfig,
    flight: &Flight<'_>,
    feed: Feed,
    target_per_mille: u32,
    steps: usize,
) -> Result<(f32, alloc::vec::Vec<u8>), crate::artifact::ArtifactError> {
    use crate::artifact::{ArtifactBuf, NeuronKind};
    use crate::fixed::FixedEventSnn;
    use crate::runtime::{EventSnn, LifVecs};
    struct Untimed;
    impl Clock for Untimed {
        fn now(&mut self) -> u64 {
            0
        }
    }
    let rate = |factor: f32| -> Result<(u32, alloc::vec::Vec<u8>), crate::artifact::ArtifactError> {
        let bytes = with_threshold_factor(network, onboard, factor);
        let buffer = ArtifactBuf::new(&bytes);
        let artifact = buffer.parse()?;
        let scaled = artifact.estimator().ok_or(crate::artifact::ArtifactError::Malformed("network"))?;
        let n = scaled.hidden_neurons();
        let profile = if scaled.kind == NeuronKind::FixedSpiking {
            profile_network(&mut FixedEventSnn::new(scaled, LifVecs::new(n))?, flight, feed, 1.0, steps, &mut Untimed)
        } else {
            profile_network(&mut EventSnn::new(scaled, LifVecs::new(n))?, flight, feed, 1.0, steps, &mut Untimed)
        };
        Ok((profile.rate_per_mille, bytes))
    };
    // A higher threshold, fewer spikes.
    let (mut low, mut high) = (-6.0_f32, 6.0_f32); // log2 of the factor
    for _ in 0..20 {
        let middle = 0.5 * (low + high);
        if rate(libm::exp2f(middle))?.0 > target_per_mille {
            low = middle;
        } else {
            high = middle;
        }
    }
    let factor = libm::exp2f(0.5 * (low + high));
    Ok((factor, rate(factor)?.1))
}

#[cfg(test)]
mod tests {
    use alloc::vec;
    use alloc::vec::Vec;

    use super::*;
    use crate::artifact::{ArtifactBuf, LayerSpec, NetworkSpec, NeuronKind, build};
    use crate::channel::Channel;
    use crate::onboard::tests::airpulse;
    use crate::runtime::{DenseSnn, EventSnn, LifVecs};

    /// One tick per reading: every timed step costs exactly one tick.
    struct Counter(u64);

    impl Clock for Counter {
        fn now(&mut self) -> u64 {
            self.0 += 1;
            self.0
        }
    }

    fn network_artifact() -> ArtifactBuf {
        // Input weights spread over a range, so the spike rate rises with the input gain.
        let neurons = 20;
        let input_by_source = (0..6 * neurons).map(|i| 0.02 + 0.01 * (i % neurons) as f32).collect();
        let spec = NetworkSpec {
            kind: NeuronKind::Spiking,
            input_channels: Channel::IMU.to_vec(),
            output_channels: vec![Channel::Roll, Channel::Pitch, Channel::YawRate],
            input_scale: vec![1.0; 6],
            output_scale: vec![1.0; 3],
            layers: vec![LayerSpec {
                neurons,
                input_by_source,
                recurrent_by_source: None,
                current_leak: vec![0.5; neurons],
                voltage_leak: vec![0.9; neurons],
                threshold: vec![1.0; neurons],
            }],
            readout_by_source: vec![0.1; 3 * neurons],
        };
        ArtifactBuf::new(&build(&airpulse(), &[spec]))
    }

    #[test]
    fn flight_rows_follow_the_documented_layout() {
        // Per step: 6 IMU values, 2 references, 1 controller input, 1 controller output.
        let rows: Vec<f32> =
            (0..3).flat_map(|k| [k as f32, 1.0, 2.0, 0.5, 0.0, 1.0, -20.0, f32::NAN, -20.0, 0.25 * k as f32]).collect();
        let flight = Flight::new(&rows, 1, 1).unwrap();
        assert_eq!(flight.steps(), 3);
        assert_eq!(flight.imu(2), ImuSample { gyro_dps: [2.0, 1.0, 2.0], acc_g: [0.5, 0.0, 1.0] });
        assert_eq!(flight.references(1), References { pitch_deg: Some(-20.0), yaw_deg: None });
        assert_eq!(flight.inputs(Feed::Controller, 0), &[-20.0]);
        assert_eq!(flight.inputs(Feed::Estimator, 1), &[1.0, 1.0, 2.0, 0.5, 0.0, 1.0]);
        assert_eq!(flight.expected(2), &[0.5]);
        assert!(Flight::new(&rows[1..], 1, 1).is_none());
        // As a `.flight` file: the same rows back, and nothing for a partial row or word.
        let bytes: Vec<u8> = rows.iter().flat_map(|v| v.to_le_bytes()).collect();
        let decoded = Flight::rows_from_le_bytes(&bytes, 1, 1).unwrap();
        assert!(decoded.iter().zip(&rows).all(|(a, b)| a.to_bits() == b.to_bits()));
        assert_eq!(Flight::rows_from_le_bytes(&bytes[4..], 1, 1), None);
        assert_eq!(Flight::rows_from_le_bytes(&bytes[..bytes.len() - 1], 1, 1), None);
    }

    #[test]
    fn network_profile_counts_ticks_and_spikes_and_threshold_factors_reach_the_target_rate() {
        let buffer = network_artifact();
        let network = buffer.parse().unwrap().estimator().unwrap();
        let rows: Vec<f32> = (0..400)
            .flat_map(|k| {
                let s = libm::sinf(k as f32 * 0.3);
                [s, 1.0, -s, 0.5, 0.2, 1.0, f32::NAN, f32::NAN, 0.0, 0.0]
            })
            .collect();
        let flight = Flight::new(&rows, 1, 1).unwrap();
        let mut event = EventSnn::new(network, LifVecs::new(20)).unwrap();
        let silent = profile_network(&mut event, &flight, Feed::Estimator, 0.0, 300, &mut Counter(0));
        assert_eq!((silent.ticks_per_step, silent.rate_per_mille), (1, 0));
        for target in [50, 100, 200] {
            let (factor, bytes) =
                threshold_factor_for_rate(&network, &airpulse(), &flight, Feed::Estimator, target, 300).unwrap();
            let scaled_buffer = ArtifactBuf::new(&bytes);
            let scaled = scaled_buffer.parse().unwrap().estimator().unwrap();
            assert_eq!(scaled.layers()[0].threshold[3], network.layers()[0].threshold[3] * factor);
            let mut event = EventSnn::new(scaled, LifVecs::new(20)).unwrap();
            let mut dense = DenseSnn::new(scaled, LifVecs::new(20)).unwrap();
            let found = profile_network(&mut event, &flight, Feed::Estimator, 1.0, 300, &mut Counter(0));
            assert!(found.rate_per_mille.abs_diff(target) <= 10, "target {target}‰: {found:?} at {factor}");
            // The dense runtime fires the same spikes.
            let twin = profile_network(&mut dense, &flight, Feed::Estimator, 1.0, 300, &mut Counter(0));
            assert_eq!(twin.rate_per_mille, found.rate_per_mille);
        }
    }
}
