//! `snn-train export`: trained networks → the snn-infer artifact, plus a parity vector, and
//! the proof that every runtime computes what the trained network computes.
//!
//! The artifact ([`snn_infer::artifact`]) holds full-precision weights (f32 bits, so they
//! round-trip exactly), the leaks through their sigmoid and the thresholds through their
//! relu, the scale vectors, and the channel wiring. The parity vector records, over a
//! recorded flight (≥ 2500 steps), the Burn model's inputs, outputs and per-layer spike
//! counts — the estimator on the flight's IMU, and the controller on the inputs the cascade
//! assembles from the estimator's outputs (integrated yaw included). [`check_parity`] replays
//! it through the dense and event-driven SNN runtimes (or the ANN runtime) and through the
//! whole onboard cascade. Only an export whose every check passes writes anything: the
//! artifact, its parity vector (CSV) and its parity flight (binary rows for firmware), each
//! atomically; a failed one removes what an earlier export left at that path, so no firmware
//! build picks up an artifact that was not checked.

use burn::module::Module;
use std::path::{Path, PathBuf};

use burn::tensor::{Tensor, TensorData};
use datagen::atomic::write_atomically;
use datagen::log::{Column, FlightLog};
use snn_infer::artifact::{self, ArtifactBuf, LayerSpec, MAX_IO, NetworkSpec};
use snn_infer::cascade::{InputAssembly, Source};
use snn_infer::channel::Channel;
use snn_infer::fixed::{FixedDenseSnn, FixedEventSnn};
use snn_infer::flight::{Estimate, References};
use snn_infer::onboard::OnboardConfig;
use snn_infer::runtime::{AnnVecs, DenseAnn, DenseSnn, EventSnn, LifStorage, LifVecs, NetworkRuntime};
use snn_infer::stack::StackConfig;
use snn_infer::yaw::{YawIntegrator, YawRateHead};

use crate::config::Resolved;
use crate::deployment::onboard_cascade;
use crate::error::{Error, Result};
use crate::kernel::transpose;
use crate::model::{HiddenLayer, Network, NeuronKind};
use crate::quantize::Width;
use crate::train::to_host;

/// Minimum length of the parity flight.
pub const PARITY_STEPS: usize = 2500;
pub use snn_infer::profile::PARITY_TOLERANCE;
use snn_infer::profile::worse_error;

fn channels(resolved: &Resolved, names: &[String], key: &str) -> Result<Vec<Channel>> {
    names
        .iter()
        .enumerate()
        .map(|(i, name)| {
            Channel::from_name(name).ok_or_else(|| {
                Error::key(
                    &resolved.path,
                    format!("data.{key}[{i}]"),
                    format!("{name:?} cannot be wired onboard (no artifact channel)"),
                )
            })
        })
        .collect()
}

/// Where the cascade takes each input of a network from; refuses (naming the config key) a
/// channel it does not produce onboard, or — for an estimator — one that is not the IMU's.
pub fn input_sources(resolved: &Resolved, estimator: bool) -> Result<Vec<Source>> {
    let names = &resolved.config.data.inputs;
    if names.len() > MAX_IO {
        return Err(Error::key(
            &resolved.path,
            "data.inputs",
            format!("{} channels: an onboard network reads at most {MAX_IO}", names.len()),
        ));
    }
    let channels = channels(resolved, names, "inputs")?;
    channels
        .iter()
        .zip(names)
        .enumerate()
        .map(|(i, (channel, name))| {
            let key = format!("data.inputs[{i}]");
            match Source::of(*channel) {
                Some(source) if source.is_imu() || !estimator => Ok(source),
                Some(_) => {
                    Err(Error::key(&resolved.path, key, format!("{name:?}: an estimator reads IMU channels only")))
                }
                None => Err(Error::key(
                    &resolved.path,
                    key,
                    format!(
                        "{name:?} is not produced by the onboard cascade (it supplies the IMU, roll, pitch, yaw, \
                         the references and the yaw error), so the deployed controller could not be fed it"
                    ),
                )),
            }
        })
        .collect()
}

/// The artifact description of a trained network.
pub fn network_spec(resolved: &Resolved, model: &Network) -> Result<NetworkSpec> {
    let data = &resolved.config.data;
    let mut layers = Vec::with_capacity(model.layers.len());
    for layer in &model.layers {
        let (input, recurrent) = layer.projections();
        let [n, fan_in] = input.val().dims();
        // Spiking layers: the leaks through their sigmoid, the thresholds through their relu.
        let (current_leak, voltage_leak, threshold) = match layer {
            HiddenLayer::Spiking(l) => {
                let (a_i, a_v, theta) = l.constants();
                (to_host(a_i), to_host(a_v), to_host(theta))
            }
            HiddenLayer::Relu(_) => (Vec::new(), Vec::new(), Vec::new()),
        };
        layers.push(LayerSpec {
            neurons: n,
            input_by_source: transpose(&to_host(input.val()), n, fan_in),
            recurrent_by_source: recurrent.map(|r| transpose(&to_host(r.val()), n, n)),
            current_leak,
            voltage_leak,
            threshold,
        });
    }
    let [outputs, last] = model.readout.val().dims();
    Ok(NetworkSpec {
        kind: match resolved.config.model.neuron {
            NeuronKind::Spiking => artifact::NeuronKind::Spiking,
            NeuronKind::Relu => artifact::NeuronKind::Relu,
        },
        input_channels: channels(resolved, &data.inputs, "inputs")?,
        output_channels: channels(resolved, &data.targets, "targets")?,
        input_scale: data.input_scale.clone(),
        output_scale: data.target_scale.clone(),
        layers,
        readout_by_source: transpose(&to_host(model.readout.val()), outputs, last),
    })
}

/// One network's run over the parity flight: physical inputs and outputs, and per-layer
/// activity (spikes, or active ReLU units), all `[steps][…]` row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    pub inputs: Vec<f32>,
    pub outputs: Vec<f32>,
    pub activity: Vec<u32>,
    pub input_count: usize,
    pub output_count: usize,
    pub layers: usize,
    /// Per step, per hidden neuron (layers in order): whether it spiked (or, for ReLU,
    /// was active), `[steps][hidden neurons]`.
    pub fired: Vec<bool>,
    /// Hidden neurons per layer.
    pub layer_sizes: Vec<usize>,
}

impl Trace {
    /// Whether each neuron of `layer` fired at `step`.
    fn fired(&self, step: usize, layer: usize) -> &[bool] {
        let hidden: usize = self.layer_sizes.iter().sum();
        let base = step * hidden + self.layer_sizes[..layer].iter().sum::<usize>();
        &self.fired[base..base + self.layer_sizes[layer]]
    }
}

/// Runs the Burn model over `inputs` (`[steps][inputs]`, physical) as one sequence.
fn burn_trace(resolved: &Resolved, model: &Network, inputs: Vec<f32>, steps: usize) -> Trace {
    let data = &resolved.config.data;
    let (ni, no) = (data.inputs.len(), data.targets.len());
    let device = resolved.config.backend.device(false);
    let scaled: Vec<f32> = inputs.iter().enumerate().map(|(k, x)| x * data.input_scale[k % ni]).collect();
    let x = Tensor::<3>::from_data(TensorData::new(scaled, [1, steps, ni]), &device);
    let forward = model.valid().forward_with(x, crate::model::Loop::Fused);
    let outputs: Vec<f32> =
        to_host(forward.output).iter().enumerate().map(|(k, y)| y / data.target_scale[k % no]).collect();
    let layers = forward.hidden.len();
    let hidden: Vec<Vec<f32>> = forward.hidden.into_iter().map(to_host).collect();
    let layer_sizes: Vec<usize> = hidden.iter().map(|h| h.len() / steps).collect();
    let mut activity = vec![0u32; steps * layers];
    let mut fired = Vec::with_capacity(steps * layer_sizes.iter().sum::<usize>());
    for t in 0..steps {
        for (l, (h, n)) in hidden.iter().zip(&layer_sizes).enumerate() {
            let row = &h[t * n..(t + 1) * n];
            activity[t * layers + l] = row.iter().filter(|v| **v > 0.0).count() as u32;
            fired.extend(row.iter().map(|v| *v > 0.0));
        }
    }
    Trace { inputs, outputs, activity, input_count: ni, output_count: no, layers, fired, layer_sizes }
}

/// The parity vector: the estimator and (optionally) the controller over one flight.
#[derive(Debug, Clone, PartialEq)]
pub struct Parity {
    pub steps: usize,
    pub estimator: Trace,
    pub controller: Option<Trace>,
}

impl Parity {
    /// The estimator's trace, then the controller's.
    pub fn traces(&self) -> Vec<&Trace> {
        std::iter::once(&self.estimator).chain(self.controller.as_ref()).collect()
    }
}

/// Runs the trained models as the onboard cascade would, over `log`.
pub fn parity_vector(
    estimator: (&Resolved, &Network),
    controller: Option<(&Resolved, &Network)>,
    log: &FlightLog,
    onboard: &OnboardConfig,
) -> Result<Parity> {
    let steps = log.len();
    let estimator_sources = input_sources(estimator.0, true)?;
    let mut assembly = InputAssembly::new(&estimator_sources, onboard);
    let mut inputs = Vec::with_capacity(steps * estimator_sources.len());
    for k in 0..steps {
        let input = assembly.assemble(&Estimate::default(), &log.imu(k), &References::default());
        inputs.extend_from_slice(&input[..estimator_sources.len()]);
    }
    let estimator_trace = burn_trace(estimator.0, estimator.1, inputs, steps);
    let Some((controller_config, controller_model)) = controller else {
        return Ok(Parity { steps, estimator: estimator_trace, controller: None });
    };
    // The cascade's controller inputs, from the estimator's outputs.
    let outputs = channels(estimator.0, &estimator.0.config.data.targets, "targets")?;
    let find = |wanted: Channel| outputs.iter().position(|c| *c == wanted);
    let (Some(roll), Some(pitch)) = (find(Channel::Roll), find(Channel::Pitch)) else {
        return Err(Error::key(
            &estimator.0.path,
            "data.targets",
            "a cascade's estimator must output roll_deg and pitch_deg",
        ));
    };
    let head = YawRateHead::of(&outputs);
    let no = estimator_trace.output_count;
    let controller_sources = input_sources(controller_config, false)?;
    let mut assembly = InputAssembly::new(&controller_sources, onboard);
    let mut yaw = YawIntegrator::new(0.0, onboard.sample_period_s());
    let mut controller_inputs = Vec::with_capacity(steps * controller_sources.len());
    for k in 0..steps {
        let y = &estimator_trace.outputs[k * no..(k + 1) * no];
        let imu = log.imu(k);
        let rate = head.yaw_rate_dps(y, y[roll], y[pitch], imu.gyro_dps, &onboard.mounting);
        let estimate = Estimate { attitude_deg: [y[roll], y[pitch], yaw.update(rate)] };
        let input = assembly.assemble(&estimate, &imu, &log.references(k));
        controller_inputs.extend_from_slice(&input[..controller_sources.len()]);
    }
    let controller_trace = burn_trace(controller_config, controller_model, controller_inputs, steps);
    Ok(Parity { steps, estimator: estimator_trace, controller: Some(controller_trace) })
}

/// Writes the parity vector as CSV: `step`, the flight's references (`ref_pitch_deg`,
/// `ref_yaw_deg`, empty where it has none), then per network (`est_`, `ctrl_`) its inputs,
/// outputs and per-layer activity.
pub fn write_parity(
    path: &Path,
    parity: &Parity,
    log: &FlightLog,
    names: &[(&str, &[String], &[String])],
) -> Result<()> {
    write_atomically(path, |out| {
        let io = |e| Error::io(path, e);
        let traces = parity.traces();
        let mut header = vec!["step".to_owned(), "ref_pitch_deg".to_owned(), "ref_yaw_deg".to_owned()];
        for ((prefix, inputs, targets), trace) in names.iter().zip(&traces) {
            header.extend(inputs.iter().map(|n| format!("{prefix}_in_{n}")));
            header.extend(targets.iter().map(|n| format!("{prefix}_out_{n}")));
            header.extend((0..trace.layers).map(|l| format!("{prefix}_spikes_layer{l}")));
        }
        writeln!(out, "{}", header.join(",")).map_err(io)?;
        let reference = |c: Column, k: usize| log.get(c).map_or_else(String::new, |r| r[k].to_string());
        for k in 0..parity.steps {
            let mut row = vec![k.to_string(), reference(Column::RefPitch, k), reference(Column::RefYaw, k)];
            for trace in &traces {
                row.extend(trace.inputs[k * trace.input_count..(k + 1) * trace.input_count].iter().map(f32::to_string));
                row.extend(
                    trace.outputs[k * trace.output_count..(k + 1) * trace.output_count].iter().map(f32::to_string),
                );
                row.extend(trace.activity[k * trace.layers..(k + 1) * trace.layers].iter().map(u32::to_string));
            }
            writeln!(out, "{}", row.join(",")).map_err(io)?;
        }
        Ok(())
    })
}

/// How one runtime matched the parity vector.
#[derive(Debug, Clone, PartialEq)]
pub struct RuntimeParity {
    pub runtime: &'static str,
    pub network: &'static str,
    /// Largest output difference, scaled units.
    pub max_error_scaled: f32,
    /// Steps whose per-layer spike counts differ from the Burn model's, counted on every
    /// spiking network of the row; `None` for ReLU networks (no spikes to compare).
    pub spike_mismatch_steps: Option<usize>,
    pub steps: usize,
    /// For a fixed-point runtime: how closely it follows the trained network, which it
    /// cannot match exactly (checked instead of the exact criteria above).
    pub quantized: Option<QuantizedAgreement>,
}

/// How closely a fixed-point runtime follows the trained `f32` network over the parity flight.
///
/// Free-running, the two drift apart whatever the precision: the trained networks amplify
/// any perturbation of their inputs (rounding the inputs of the `f32` estimator alone to
/// 2⁻¹⁴, below the IMU's own resolution, moves its outputs by ~4° RMS over the flight), so
/// free-running figures measure the network's sensitivity more than the quantisation. The
/// check is therefore one step at a time: before each step the fixed-point runtime is given
/// the trained network's state, rounded to its format, and one step of each is compared —
/// the error quantisation adds per step, which a closed loop then has to live with (the
/// pipeline measures that, closed loop).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuantizedAgreement {
    /// One step at a time from the trained state; `None` for the cascade end to end (its
    /// state includes the yaw integrator's and the failsafe's).
    pub one_step: Option<Closeness>,
    /// Over the whole flight from the initial state.
    pub free_running: Closeness,
    /// The largest one-step RMS error that passes, physical units.
    pub tolerance: f32,
}

/// Agreement of a fixed-point runtime's spikes and outputs with the trained network's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closeness {
    /// Share of neuron-steps whose spike (or silence) is the trained network's.
    pub spike_agreement: f64,
    /// Largest and root-mean-square output difference over steps and outputs, physical
    /// units (°, °/s).
    pub max_error: f32,
    pub rms_error: f32,
}

/// Least share of neuron-steps on which a fixed-point runtime must spike as the trained
/// network does, one step at a time.
pub const SPIKE_AGREEMENT: f64 = 0.99;

/// Largest one-step RMS output difference of a fixed-point estimator from the trained one
/// (°, °/s).
pub const QUANTIZED_ESTIMATOR_TOLERANCE: f32 = 0.5;

/// Largest one-step RMS output difference of a fixed-point controller from the trained one
/// (°).
pub const QUANTIZED_CONTROLLER_TOLERANCE: f32 = 0.2;

impl QuantizedAgreement {
    /// On the RMS: a spike that differs moves an output by one readout weight for a step,
    /// which a largest-difference criterion would count as a failure however rare.
    pub fn passes(&self) -> bool {
        self.one_step.is_none_or(|c| c.spike_agreement >= SPIKE_AGREEMENT && c.rms_error <= self.tolerance)
    }
}

impl RuntimeParity {
    pub fn passes(&self) -> bool {
        match &self.quantized {
            Some(q) => q.passes(),
            None => self.max_error_scaled <= PARITY_TOLERANCE && self.spike_mismatch_steps.unwrap_or(0) == 0,
        }
    }
}

/// Running sums of a quantised runtime's agreement with the trained network.
#[derive(Debug, Default)]
struct Agreement {
    neuron_steps: usize,
    agreeing: usize,
    max_error: f32,
    square_sum: f64,
    outputs: usize,
}

impl Agreement {
    /// One layer's spikes (`spiked`, indices) against the trained network's (`expected`).
    fn layer(&mut self, expected: &[bool], spiked: &[u16]) {
        // Spiked where the trained network did not, and the reverse.
        let extra = spiked.iter().filter(|&&k| expected.get(k as usize) != Some(&true)).count();
        let missed = expected.iter().filter(|f| **f).count() - (spiked.len() - extra);
        self.neuron_steps += expected.len();
        self.agreeing += expected.len().saturating_sub(extra + missed);
    }

    /// One step's spikes of `runtime` against the trace's.
    fn spikes(&mut self, runtime: &dyn NetworkRuntime, trace: &Trace, step: usize) {
        for layer in 0..trace.layers {
            self.layer(trace.fired(step, layer), runtime.spiked(layer));
        }
    }

    fn output(&mut self, value: f32, expected: f32) {
        let error = (value - expected).abs();
        self.max_error = worse_error(self.max_error, error);
        self.square_sum += f64::from(error) * f64::from(error);
        self.outputs += 1;
    }

    fn finish(&self) -> Closeness {
        Closeness {
            spike_agreement: self.agreeing as f64 / self.neuron_steps.max(1) as f64,
            max_error: self.max_error,
            rms_error: (self.square_sum / self.outputs.max(1) as f64).sqrt() as f32,
        }
    }
}

/// A trained-network state value in a fixed-point layer's unit `2^-frac_bits`, rounded and
/// saturated as the runtime saturates.
fn to_fixed(value: f32, frac_bits: i32) -> i32 {
    (f64::from(value) * 2f64.powi(frac_bits)).round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
}

/// The fixed-point network `fixed` one step at a time from the state of its trained twin
/// `trained`, over the trace's inputs (see [`QuantizedAgreement`]).
fn one_step(fixed: artifact::Network<'_>, trained: artifact::Network<'_>, trace: &Trace) -> Result<Closeness> {
    let bad = |e: artifact::ArtifactError| Error::file(Path::new("artifact"), e.to_string());
    let n = fixed.hidden_neurons();
    let mut reference = EventSnn::new(trained, LifVecs::new(n)).map_err(bad)?;
    let mut quantized = FixedEventSnn::new(fixed, LifVecs::new(n)).map_err(bad)?;
    let units: Vec<i32> =
        fixed.layers().iter().flat_map(|l| std::iter::repeat_n(l.fixed.state_frac_bits, l.neurons)).collect();
    let layers = fixed.layers().len();
    let mut agreement = Agreement::default();
    let (mut expected, mut output) = ([0.0_f32; MAX_IO], [0.0_f32; MAX_IO]);
    for k in 0..trace.inputs.len() / trace.input_count {
        let (current, voltage) = reference.storage().state();
        let current: Vec<i32> = current.iter().zip(&units).map(|(x, f)| to_fixed(*x, *f)).collect();
        let voltage: Vec<i32> = voltage.iter().zip(&units).map(|(x, f)| to_fixed(*x, *f)).collect();
        let spiked: Vec<Vec<u16>> = (0..layers).map(|l| reference.spiked(l).to_vec()).collect();
        let spiked: Vec<&[u16]> = spiked.iter().map(Vec::as_slice).collect();
        quantized.load_state(&current, &voltage, &spiked);
        let input = signals(&trace.inputs[k * trace.input_count..(k + 1) * trace.input_count]);
        reference.step(&input, &mut expected);
        quantized.step(&input, &mut output);
        for (y, e) in output.iter().zip(&expected).take(trace.output_count) {
            agreement.output(*y, *e);
        }
        // The twin fires the trace's spikes (the f32 check, exact, comes first).
        agreement.spikes(&quantized, trace, k);
    }
    Ok(agreement.finish())
}

/// `values` in the first entries of a signal array.
fn signals(values: &[f32]) -> [f32; MAX_IO] {
    let mut signals = [0.0; MAX_IO];
    signals[..values.len()].copy_from_slice(values);
    signals
}

/// Whether the runtime's per-layer activity at this step differs from the trace's.
fn activity_differs(runtime: &dyn NetworkRuntime, trace: &Trace, step: usize) -> bool {
    let counts = &trace.activity[step * trace.layers..(step + 1) * trace.layers];
    counts.iter().enumerate().any(|(l, &n)| runtime.activity(l) as u32 != n)
}

/// The tolerance a fixed-point network is held to (physical units).
fn quantized_tolerance(network: &str) -> f32 {
    if network == "estimator" { QUANTIZED_ESTIMATOR_TOLERANCE } else { QUANTIZED_CONTROLLER_TOLERANCE }
}

/// Replays one network's trace through `runtime`.
fn replay(
    runtime: &mut dyn NetworkRuntime,
    trace: &Trace,
    network: &'static str,
    runtime_name: &'static str,
) -> RuntimeParity {
    let kind = runtime.network().kind;
    let output_scale = runtime.network().output_scale.to_vec();
    let steps = trace.inputs.len() / trace.input_count;
    let (mut worst, mut mismatches, mut agreement) = (0.0_f32, 0, Agreement::default());
    let mut output = [0.0_f32; MAX_IO];
    for k in 0..steps {
        runtime.step(&signals(&trace.inputs[k * trace.input_count..(k + 1) * trace.input_count]), &mut output);
        let expected = &trace.outputs[k * trace.output_count..(k + 1) * trace.output_count];
        for ((y, e), c) in output.iter().zip(expected).zip(&output_scale) {
            worst = worse_error(worst, ((y - e) * c).abs());
            agreement.output(*y, *e);
        }
        mismatches += usize::from(activity_differs(runtime, trace, k));
        agreement.spikes(runtime, trace, k);
    }
    RuntimeParity {
        runtime: runtime_name,
        network,
        max_error_scaled: worst,
        spike_mismatch_steps: kind.is_spiking().then_some(mismatches),
        steps,
        quantized: (kind == artifact::NeuronKind::FixedSpiking).then(|| QuantizedAgreement {
            one_step: None,
            free_running: agreement.finish(),
            tolerance: quantized_tolerance(network),
        }),
    }
}

/// What [`check_parity`] found, and what the onboard cascade commanded.
#[derive(Debug, Clone, PartialEq)]
pub struct ParityCheck {
    pub results: Vec<RuntimeParity>,
    /// The onboard cascade's controller outputs over the flight, `[steps][outputs]`
    /// physical (NaN where it commanded nothing); empty without a controller.
    pub cascade_outputs: Vec<f32>,
}

/// Replays the parity vector through every runtime of every network in the artifact, and
/// through the onboard cascade end to end (as firmware builds it from the artifact). `f32`
/// runtimes must match the trained network exactly (within [`PARITY_TOLERANCE`], the same
/// spike counts); fixed-point ones closely ([`QuantizedAgreement`]), one step at a time from
/// the state of their `f32` twins in `trained_bytes` (the same networks' `f32` artifact).
pub fn check_parity(
    artifact_bytes: &[u8],
    parity: &Parity,
    log: &FlightLog,
    trained_bytes: Option<&[u8]>,
) -> Result<ParityCheck> {
    // Parse from a 4-byte aligned copy, as firmware reads an aligned `include_bytes!`.
    let buffer = ArtifactBuf::new(artifact_bytes);
    let bad = |e: artifact::ArtifactError| Error::file(Path::new("artifact"), e.to_string());
    let artifact = buffer.parse().map_err(bad)?;
    let trained_buffer = trained_bytes.map(ArtifactBuf::new);
    let trained = trained_buffer.as_ref().map(ArtifactBuf::parse).transpose().map_err(bad)?;
    let mut results = Vec::new();
    let networks = [
        ("estimator", artifact.estimator(), trained.as_ref().and_then(|t| t.estimator()), Some(&parity.estimator)),
        (
            "controller",
            artifact.controller(),
            trained.as_ref().and_then(|t| t.controller()),
            parity.controller.as_ref(),
        ),
    ];
    for (name, network, twin, trace) in networks {
        let (Some(network), Some(trace)) = (network, trace) else { continue };
        // A fixed-point network is checked one step at a time from its trained twin's state.
        let one_step = match (network.kind, twin) {
            (artifact::NeuronKind::FixedSpiking, Some(twin)) => Some(one_step(network, twin, trace)?),
            (artifact::NeuronKind::FixedSpiking, None) => {
                return Err(Error::file(
                    Path::new("artifact"),
                    "a fixed-point network is checked against its f32 twin",
                ));
            }
            _ => None,
        };
        let n = network.hidden_neurons();
        let runtimes: Vec<(&'static str, Box<dyn NetworkRuntime + '_>)> = match network.kind {
            artifact::NeuronKind::Spiking => vec![
                ("dense SNN", Box::new(DenseSnn::new(network, LifVecs::new(n)).map_err(bad)?)),
                ("event-driven SNN", Box::new(EventSnn::new(network, LifVecs::new(n)).map_err(bad)?)),
            ],
            artifact::NeuronKind::FixedSpiking => vec![
                ("fixed dense SNN", Box::new(FixedDenseSnn::new(network, LifVecs::new(n)).map_err(bad)?)),
                ("fixed event-driven SNN", Box::new(FixedEventSnn::new(network, LifVecs::new(n)).map_err(bad)?)),
            ],
            artifact::NeuronKind::Relu => {
                vec![("dense ANN", Box::new(DenseAnn::new(network, AnnVecs::new(n)).map_err(bad)?))]
            }
        };
        for (runtime_name, mut runtime) in runtimes {
            let mut result = replay(runtime.as_mut(), trace, name, runtime_name);
            // The dense runtime computes the event-driven one's bits (tested): one figure.
            if let Some(q) = &mut result.quantized {
                q.one_step = one_step;
            }
            results.push(result);
        }
    }
    // End to end: the onboard cascade (event-driven, or ANN) against the Burn cascade, its
    // controller outputs and both networks' spikes.
    let mut cascade_outputs = Vec::new();
    if let (Some(controller), Some(trace)) = (artifact.controller(), &parity.controller) {
        let mut cascade = onboard_cascade(&artifact, Path::new("artifact"))?;
        let (mut worst, mut mismatches, mut agreement) = (0.0_f32, 0, Agreement::default());
        for k in 0..log.len() {
            let output = cascade.step(&log.imu(k), &log.references(k));
            let expected = &trace.outputs[k * trace.output_count..(k + 1) * trace.output_count];
            for (o, (e, c)) in expected.iter().zip(controller.output_scale).enumerate() {
                let channel = controller.output_channels()[o];
                let y = output.decision.command.and_then(|command| command.output(channel)).unwrap_or(f32::NAN);
                worst = worse_error(worst, ((y - e) * c).abs());
                agreement.output(y, *e);
                cascade_outputs.push(y);
            }
            let (estimator, controller) = (cascade.estimator.runtime().as_ref(), cascade.controller.runtime().as_ref());
            let differs = activity_differs(estimator, &parity.estimator, k) || activity_differs(controller, trace, k);
            mismatches += usize::from(differs);
            agreement.spikes(estimator, &parity.estimator, k);
            agreement.spikes(controller, trace, k);
        }
        results.push(RuntimeParity {
            runtime: "onboard cascade",
            network: "end to end",
            max_error_scaled: worst,
            spike_mismatch_steps: controller.kind.is_spiking().then_some(mismatches),
            steps: parity.steps,
            quantized: (controller.kind == artifact::NeuronKind::FixedSpiking).then(|| QuantizedAgreement {
                one_step: None,
                free_running: agreement.finish(),
                tolerance: QUANTIZED_CONTROLLER_TOLERANCE,
            }),
        });
    }
    Ok(ParityCheck { results, cascade_outputs })
}

/// The parity file next to an artifact.
pub fn parity_path(artifact: &Path) -> PathBuf {
    artifact.with_extension("parity.csv")
}

/// The parity flight next to an artifact: per step the IMU sample, the references (NaN
/// where absent), the controller's inputs and the trained controller's outputs, `f32`
/// little-endian (the rows `snn_infer::profile::Flight` reads; firmware embeds them).
pub fn flight_path(artifact: &Path) -> PathBuf {
    artifact.with_extension("flight")
}

/// Writes the parity flight of a cascade's parity vector; `expected` (`[steps][outputs]`)
/// are the outputs a target must reproduce: the trained controller's for an `f32` cascade,
/// the host's fixed-point cascade's for a quantised one (which the trained network only
/// approximates, and which a target must compute exactly).
pub fn write_flight(path: &Path, parity: &Parity, controller: &Trace, log: &FlightLog, expected: &[f32]) -> Result<()> {
    let (ni, no) = (controller.input_count, controller.output_count);
    let mut bytes = Vec::with_capacity(parity.steps * (8 + ni + no) * 4);
    for k in 0..parity.steps {
        let (imu, references) = (log.imu(k), log.references(k));
        let row = imu
            .gyro_dps
            .iter()
            .chain(&imu.acc_g)
            .copied()
            .chain([references.pitch_deg.unwrap_or(f32::NAN), references.yaw_deg.unwrap_or(f32::NAN)])
            .chain(controller.inputs[k * ni..(k + 1) * ni].iter().copied())
            .chain(expected[k * no..(k + 1) * no].iter().copied());
        bytes.extend(row.flat_map(f32::to_le_bytes));
    }
    write_atomically(path, |w| w.write_all(&bytes).map_err(|e| Error::io(path, e)))
}

/// What an export wrote and found.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportReport {
    pub artifact: PathBuf,
    pub parity: PathBuf,
    pub artifact_bytes: usize,
    /// The same networks' artifact at `f32` (its size beside a quantised one's).
    pub f32_artifact_bytes: usize,
    /// Weight width of a quantised export.
    pub quantized: Option<Width>,
    /// What pruning removed, when the export pruned.
    pub pruning: Option<Pruning>,
    pub flight: String,
    pub results: Vec<RuntimeParity>,
    /// The NIR graphs written (estimator, controller), with `--nir`.
    pub nir: Vec<PathBuf>,
}

impl ExportReport {
    pub fn passes(&self) -> bool {
        self.results.iter().all(RuntimeParity::passes)
    }
}

/// What pruning did to an export ([`crate::prune`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Pruning {
    pub threshold: f32,
    /// The unpruned networks' `f32` artifact.
    pub unpruned_artifact_bytes: usize,
    pub networks: Vec<PrunedNetwork>,
}

/// One network's pruning: neurons per layer, and how far the pruned network's outputs are
/// from the unpruned one's over the parity flight (the controller's on the inputs each
/// cascade feeds it).
#[derive(Debug, Clone, PartialEq)]
pub struct PrunedNetwork {
    pub network: &'static str,
    pub neurons_before: Vec<usize>,
    pub neurons_after: Vec<usize>,
    /// Physical units (°, °/s).
    pub max_difference: f32,
    pub rms_difference: f32,
}

/// Largest and RMS difference between two traces' outputs.
fn output_difference(pruned: &Trace, unpruned: &Trace) -> (f32, f32) {
    let mut agreement = Agreement::default();
    for (y, e) in pruned.outputs.iter().zip(&unpruned.outputs) {
        agreement.output(*y, *e);
    }
    let closeness = agreement.finish();
    (closeness.max_error, closeness.rms_error)
}

/// Pruning at an export: the threshold, and where it was set (file and key, or program and
/// flag) for the error when it would empty a layer.
#[derive(Debug, Clone, Copy)]
pub struct PruneAt<'a> {
    pub threshold: f32,
    pub set_in: (&'a Path, &'a str),
}

/// How to export.
#[derive(Debug, Clone, Copy, Default)]
pub struct ExportOptions<'a> {
    /// The parity flight (default: the first test flight of the estimator's dataset with
    /// every channel and ≥ [`PARITY_STEPS`] rows).
    pub flight: Option<&'a Path>,
    /// Fixed-point weights of this width ([`crate::quantize`]).
    pub quantize: Option<Width>,
    /// Remove the neurons that do not matter first ([`crate::prune`]).
    pub prune: Option<PruneAt<'a>>,
    /// Also write the checked networks as NIR graphs ([`crate::nir`]): the estimator here,
    /// the controller beside it ([`nir_paths`]).
    pub nir: Option<&'a Path>,
}

/// Where `export` writes the NIR graphs for `--nir PATH`: the estimator at PATH, the
/// controller (of a cascade) at PATH with the extension `controller.nir`.
pub fn nir_paths(path: &Path, networks: usize) -> Vec<PathBuf> {
    [path.to_path_buf(), path.with_extension("controller.nir")].into_iter().take(networks).collect()
}

/// The first test flight of `resolved`'s dataset that has every channel of both networks and
/// at least [`PARITY_STEPS`] rows.
fn default_flight(configs: &[&Resolved], onboard: &OnboardConfig) -> Result<(String, FlightLog)> {
    let first = configs[0];
    let dataset = &first.datasets[0];
    let manifest = datagen::dataset::Manifest::load(&dataset.path)?;
    let flights = manifest.flights.iter().filter(|f| f.split == datagen::dataset::Split::Test);
    for entry in flights {
        let log = FlightLog::read(&dataset.path.join(&entry.file))?;
        let usable = log.len() >= PARITY_STEPS
            && configs.iter().all(|c| {
                let d = &c.config.data;
                d.inputs
                    .iter()
                    .chain(&d.targets)
                    .all(|n| crate::dataset::Channel::from_name(n).is_some_and(|ch| ch.values(&log, onboard).is_some()))
            });
        if usable {
            return Ok((entry.file.clone(), log));
        }
    }
    Err(Error::key(
        &first.path,
        &dataset.key,
        format!("no test flight with every channel and ≥ {PARITY_STEPS} steps for a parity vector; pass --flight"),
    ))
}

/// Exports the trained estimator (and controller) of the configs' runs, with `stack`'s
/// onboard configuration, and checks every runtime against the parity vector; only when all
/// pass are the artifact (`out`), the parity vector and the parity flight written (see the
/// module docs). With `options.prune`, the networks lose the neurons that do not matter on
/// their training data first ([`crate::prune`]), and the pruned networks are what every
/// check holds the runtimes to. With `options.quantize`, the artifact holds the networks in
/// fixed point ([`crate::quantize`]): the `f32` export is checked first (exactly), then the
/// fixed-point runtimes against the same trained outputs. The report says whether they passed.
pub fn export(
    estimator: &Resolved,
    controller: Option<&Resolved>,
    checkpoint: crate::train::Which,
    out: &Path,
    stack: &StackConfig,
    options: ExportOptions,
) -> Result<ExportReport> {
    let load = |r: &Resolved| {
        crate::train::load_weights(
            &crate::train::checkpoint_path(&r.run_dir, checkpoint),
            r,
            &r.config.backend.device(false),
        )
    };
    // Refused before any work: inputs the deployed cascade could not feed.
    input_sources(estimator, true)?;
    if let Some(c) = controller {
        input_sources(c, false)?;
    }
    let configs: Vec<&Resolved> = std::iter::once(estimator).chain(controller).collect();
    let mut models = vec![load(estimator)?];
    if let Some(c) = controller {
        models.push(load(c)?);
    }
    let (flight_name, log) = match options.flight {
        Some(path) => (path.display().to_string(), FlightLog::read(path)?),
        None => default_flight(&configs, &stack.onboard())?,
    };
    if log.len() < PARITY_STEPS {
        return Err(Error::file(
            Path::new(&flight_name),
            format!("has {} rows; a parity vector needs ≥ {PARITY_STEPS}", log.len()),
        ));
    }
    let parity_of = |models: &[Network]| {
        parity_vector((estimator, &models[0]), controller.zip(models.get(1)), &log, &stack.onboard())
    };
    let specs_of = |models: &[Network]| -> Result<Vec<NetworkSpec>> {
        configs.iter().zip(models).map(|(config, model)| network_spec(config, model)).collect()
    };
    // Pruned: what was removed, and the unpruned networks' parity vector to compare with.
    let mut unpruned = None;
    if let Some(at) = options.prune {
        let parity = parity_of(&models)?;
        let bytes = artifact::build(&stack.onboard(), &specs_of(&models)?).len();
        let mut neurons = Vec::with_capacity(models.len());
        for ((config, model), name) in configs.iter().zip(models.iter_mut()).zip(["estimator", "controller"]) {
            let activity = crate::prune::training_activity(config, model)?;
            let device = config.config.backend.device(false);
            let pruned = crate::prune::prune(model, &activity, at.threshold, &device).map_err(|e| {
                Error::key(at.set_in.0, at.set_in.1, format!("{} on the {name}'s training data {e}", at.threshold))
            })?;
            neurons.push((name, pruned.neurons_before, pruned.kept.iter().map(Vec::len).collect::<Vec<_>>()));
            *model = pruned.network;
        }
        unpruned = Some((at.threshold, bytes, neurons, parity));
    }
    // The NIR forms of exactly the networks checked below (refused up front for an ANN).
    let dt_s = 1.0 / f64::from(stack.sample_rate_hz);
    let graphs = match options.nir {
        Some(path) => {
            let graphs: Vec<_> = configs
                .iter()
                .zip(&models)
                .map(|(config, model)| crate::nir::Graph::of_network(config, model, dt_s))
                .collect::<Result<_>>()?;
            nir_paths(path, graphs.len()).into_iter().zip(graphs).collect()
        }
        None => Vec::new(),
    };
    let specs = specs_of(&models)?;
    let f32_bytes = artifact::build(&stack.onboard(), &specs);
    let quantize = options.quantize;
    let fixed_bytes = match quantize {
        Some(width) => {
            let mut fixed = Vec::with_capacity(specs.len());
            for (spec, config) in specs.iter().zip(&configs) {
                let quantized = crate::quantize::quantize(spec, width).map_err(|e| {
                    Error::key(&config.path, "model", format!("cannot be quantised to {}: {e}", width.name()))
                })?;
                fixed.push(quantized);
            }
            Some(artifact::build(&stack.onboard(), &fixed))
        }
        None => None,
    };
    let parity = parity_of(&models)?;
    let pruning = unpruned.map(|(threshold, unpruned_artifact_bytes, neurons, unpruned)| {
        let networks = neurons
            .into_iter()
            .zip(parity.traces().into_iter().zip(unpruned.traces()))
            .map(|((network, neurons_before, neurons_after), (pruned, unpruned))| {
                let (max_difference, rms_difference) = output_difference(pruned, unpruned);
                PrunedNetwork { network, neurons_before, neurons_after, max_difference, rms_difference }
            })
            .collect();
        Pruning { threshold, unpruned_artifact_bytes, networks }
    });
    let mut check = check_parity(&f32_bytes, &parity, &log, None)?;
    if let Some(fixed) = &fixed_bytes {
        let quantized = check_parity(fixed, &parity, &log, Some(&f32_bytes))?;
        check.results.extend(quantized.results);
        check.cascade_outputs = quantized.cascade_outputs;
    }
    let bytes = fixed_bytes.as_ref().unwrap_or(&f32_bytes);
    let report = ExportReport {
        artifact: out.to_path_buf(),
        parity: parity_path(out),
        artifact_bytes: bytes.len(),
        f32_artifact_bytes: f32_bytes.len(),
        quantized: quantize,
        pruning,
        flight: flight_name,
        results: check.results,
        nir: graphs.iter().map(|(path, _)| path.clone()).collect(),
    };
    let flight_file = flight_path(out);
    if !report.passes() {
        // Nothing unchecked is left where a firmware build would pick it up.
        for stale in [out, &report.parity, &flight_file].into_iter().chain(report.nir.iter().map(PathBuf::as_path)) {
            match std::fs::remove_file(stale) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(Error::io(stale, e)),
                _ => {}
            }
        }
        return Ok(report);
    }
    write_atomically(out, |w| w.write_all(bytes).map_err(|e| Error::io(out, e)))?;
    let names: Vec<(&str, &[String], &[String])> = configs
        .iter()
        .zip(["est", "ctrl"])
        .map(|(c, prefix)| (prefix, c.config.data.inputs.as_slice(), c.config.data.targets.as_slice()))
        .collect();
    write_parity(&report.parity, &parity, &log, &names)?;
    if let Some(controller_trace) = &parity.controller {
        let expected = if quantize.is_some() { &check.cascade_outputs } else { &controller_trace.outputs };
        write_flight(&flight_file, &parity, controller_trace, &log, expected)?;
    }
    for (path, graph) in &graphs {
        graph.write(path)?;
    }
    Ok(report)
}
