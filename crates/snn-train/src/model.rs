//! The networks: spiking (CUBA-LIF) and ReLU (the ANN baseline), Burn modules.
//!
//! A network is a stack of hidden layers — each a bias-free input projection, optionally a
//! recurrent projection of the layer's previous-step output, and the neuron — then a
//! bias-free linear readout of the last layer. The estimator is 6 → 150 → 150 (recurrent) → 3;
//! the controllers are one 130-neuron recurrent layer → 1 or 2 outputs. The time loops run in
//! the fused kernels; [`Loop::Reference`] runs them op by op instead (tests).

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::activation::{relu, sigmoid};
use burn::tensor::{Device, Tensor, TensorData};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::fused::{self, LifLayerInputs};
use crate::kernel::InputKind;
use crate::neuron::{self, SpikeFunction};

/// Which neuron the hidden layers use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NeuronKind {
    /// CUBA-LIF spiking neurons.
    Spiking,
    /// ReLU units (the ANN baseline).
    Relu,
}

/// `[model]` of a training config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkConfig {
    pub neuron: NeuronKind,
    /// Hidden layer sizes, first to last.
    pub hidden: Vec<usize>,
    /// Whether each hidden layer is recurrent.
    pub recurrent: Vec<bool>,
    /// Arctan surrogate sharpness κ (spiking only).
    #[serde(default = "default_slope")]
    pub surrogate_slope: f32,
    /// Mean and standard deviation of the initial leak parameters (before the sigmoid).
    #[serde(default = "default_leak_init")]
    pub leak_init: [f32; 2],
    /// Initial threshold parameter (before the relu).
    #[serde(default = "default_threshold_init")]
    pub threshold_init: f32,
}

fn default_slope() -> f32 {
    30.0
}

fn default_leak_init() -> [f32; 2] {
    [2.0, 0.5]
}

fn default_threshold_init() -> f32 {
    1.0
}

/// A hidden layer of CUBA-LIF neurons.
#[derive(Module, Debug)]
pub struct SpikingLayer {
    /// `[neurons, inputs]`.
    pub input_weight: Param<Tensor<2>>,
    /// `[neurons, neurons]`, from the previous step's spikes.
    pub recurrent_weight: Option<Param<Tensor<2>>>,
    /// Before the sigmoid.
    pub current_leak: Param<Tensor<1>>,
    pub voltage_leak: Param<Tensor<1>>,
    /// Before the relu.
    pub threshold: Param<Tensor<1>>,
}

/// A hidden layer of ReLU units.
#[derive(Module, Debug)]
pub struct ReluLayer {
    pub input_weight: Param<Tensor<2>>,
    pub recurrent_weight: Option<Param<Tensor<2>>>,
}

/// A hidden layer of either kind.
#[derive(Module, Debug)]
#[allow(clippy::large_enum_variant)] // a handful per network
pub enum HiddenLayer {
    Spiking(SpikingLayer),
    Relu(ReluLayer),
}

/// A whole network.
#[derive(Module, Debug)]
pub struct Network {
    pub layers: Vec<HiddenLayer>,
    /// `[outputs, last hidden]`, bias-free.
    pub readout: Param<Tensor<2>>,
    #[module(skip)]
    pub surrogate_slope: f32,
}

/// How the time loops run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Loop {
    /// The fused kernels (training and inference).
    Fused,
    /// Op by op with Burn, with this spike function (tests).
    Reference(SpikeFunction),
}

/// A network's output and each hidden layer's activity.
#[derive(Debug, Clone)]
pub struct Forward {
    /// `[batch, steps, outputs]`.
    pub output: Tensor<3>,
    /// Each hidden layer's output `[batch, steps, neurons]` (spikes, or ReLU activations).
    pub hidden: Vec<Tensor<3>>,
}

/// `[rows, cols]` uniform in ±1/√cols (PyTorch's default for a linear layer).
fn linear_weight(rows: usize, cols: usize, rng: &mut StdRng, device: &Device) -> Param<Tensor<2>> {
    let bound = 1.0 / (cols as f32).sqrt();
    let values: Vec<f32> = (0..rows * cols).map(|_| rng.random_range(-bound..bound)).collect();
    Param::from_data(TensorData::new(values, [rows, cols]), device)
}

fn constant(n: usize, value: f32, device: &Device) -> Param<Tensor<1>> {
    Param::from_data(TensorData::new(vec![value; n], [n]), device)
}

/// Why a network config was refused: the key, and what it must be.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InvalidNetwork {
    pub key: &'static str,
    pub expected: String,
}

impl NetworkConfig {
    /// Checks sizes and initial values.
    pub fn validate(&self) -> Result<(), InvalidNetwork> {
        let bad = |key, expected: &str| Err(InvalidNetwork { key, expected: expected.to_owned() });
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad("model.hidden", "a non-empty list of sizes ≥ 1");
        }
        if self.recurrent.len() != self.hidden.len() {
            return Err(InvalidNetwork {
                key: "model.recurrent",
                expected: format!("one flag per hidden layer ({} layers)", self.hidden.len()),
            });
        }
        if !(self.surrogate_slope.is_finite() && self.surrogate_slope > 0.0) {
            return bad("model.surrogate_slope", "finite and > 0");
        }
        if !(self.leak_init.iter().all(|v| v.is_finite()) && self.leak_init[1] >= 0.0) {
            return bad("model.leak_init", "[mean, std] finite with std ≥ 0");
        }
        if !self.threshold_init.is_finite() {
            return bad("model.threshold_init", "finite");
        }
        Ok(())
    }

    /// A network of `inputs` → hidden layers → `outputs`, initialised from `seed`.
    pub fn init(&self, inputs: usize, outputs: usize, seed: u64, device: &Device) -> Network {
        let mut rng = StdRng::seed_from_u64(seed);
        let leak = Normal::new(self.leak_init[0], self.leak_init[1]).expect("validated");
        let mut fan_in = inputs;
        let mut layers = Vec::with_capacity(self.hidden.len());
        for (&neurons, &recurrent) in self.hidden.iter().zip(&self.recurrent) {
            let input_weight = linear_weight(neurons, fan_in, &mut rng, device);
            let recurrent_weight = recurrent.then(|| linear_weight(neurons, neurons, &mut rng, device));
            layers.push(match self.neuron {
                NeuronKind::Spiking => {
                    let leaks = |rng: &mut StdRng| {
                        let values: Vec<f32> = (0..neurons).map(|_| leak.sample(rng)).collect();
                        Param::from_data(TensorData::new(values, [neurons]), device)
                    };
                    HiddenLayer::Spiking(SpikingLayer {
                        input_weight,
                        recurrent_weight,
                        current_leak: leaks(&mut rng),
                        voltage_leak: leaks(&mut rng),
                        threshold: constant(neurons, self.threshold_init, device),
                    })
                }
                NeuronKind::Relu => HiddenLayer::Relu(ReluLayer { input_weight, recurrent_weight }),
            });
            fan_in = neurons;
        }
        let readout = linear_weight(outputs, fan_in, &mut rng, device);
        Network { layers, readout, surrogate_slope: self.surrogate_slope }
    }
}

/// `[batch, steps, in] × [out, in]ᵀ → [batch, steps, out]`: one product for all steps, fused
/// (through [`crate::simd::gemm`]) or, for the reference, Burn's matmul.
fn project(x: Tensor<3>, weight: Tensor<2>, mode: Loop) -> Tensor<3> {
    match mode {
        Loop::Fused => fused::linear(x, weight),
        Loop::Reference(_) => fused::burn_linear(x, weight),
    }
}

impl HiddenLayer {
    /// The layer's input projection `[neurons, inputs]` and recurrent one `[neurons, neurons]`.
    pub fn projections(&self) -> (&Param<Tensor<2>>, Option<&Param<Tensor<2>>>) {
        match self {
            HiddenLayer::Spiking(l) => (&l.input_weight, l.recurrent_weight.as_ref()),
            HiddenLayer::Relu(l) => (&l.input_weight, l.recurrent_weight.as_ref()),
        }
    }
}

impl SpikingLayer {
    /// Per-neuron leaks and threshold as the neuron uses them.
    pub fn constants(&self) -> (Tensor<1>, Tensor<1>, Tensor<1>) {
        (sigmoid(self.current_leak.val()), sigmoid(self.voltage_leak.val()), relu(self.threshold.val()))
    }

    /// Spikes of the layer; `input_kind` says whether `x` is a spike train.
    fn forward(&self, x: Tensor<3>, input_kind: InputKind, slope: f32, mode: Loop) -> Tensor<3> {
        let (current_leak, voltage_leak, threshold) = self.constants();
        let recurrent = self.recurrent_weight.as_ref().map(Param::val);
        match mode {
            Loop::Fused => {
                let inputs = LifLayerInputs {
                    input: x,
                    input_weight: self.input_weight.val(),
                    current_leak,
                    voltage_leak,
                    threshold,
                    recurrent,
                };
                fused::lif_layer(inputs, input_kind, slope)
            }
            Loop::Reference(spike) => {
                let current = project(x, self.input_weight.val(), mode);
                neuron::lif_reference(current, current_leak, voltage_leak, threshold, recurrent, spike)
            }
        }
    }
}

impl ReluLayer {
    fn forward(&self, x: Tensor<3>, mode: Loop) -> Tensor<3> {
        match (&self.recurrent_weight, mode) {
            (None, _) => relu(project(x, self.input_weight.val(), mode)),
            (Some(r), Loop::Fused) => fused::relu_rnn_layer(x, self.input_weight.val(), r.val()),
            (Some(r), Loop::Reference(_)) => {
                neuron::relu_rnn_reference(project(x, self.input_weight.val(), mode), r.val())
            }
        }
    }
}

impl Network {
    /// The network with its hidden layers out of the gradient (only the readout trains).
    pub fn hidden_frozen(mut self) -> Self {
        self.layers = self.layers.into_iter().map(Module::no_grad).collect();
        self
    }

    /// Outputs `[batch, steps, outputs]` (scaled units) of inputs `[batch, steps, inputs]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.forward_with(x, Loop::Fused).output
    }

    /// The output and every hidden layer's activity, with the loops run as `mode` says.
    pub fn forward_with(&self, x: Tensor<3>, mode: Loop) -> Forward {
        let mut hidden = Vec::with_capacity(self.layers.len());
        let mut h = x;
        for (index, layer) in self.layers.iter().enumerate() {
            // The network input is real-valued; a spiking layer's input after that is spikes.
            let input_kind = if index == 0 { InputKind::Dense } else { InputKind::Spikes };
            h = match layer {
                HiddenLayer::Spiking(l) => l.forward(h, input_kind, self.surrogate_slope, mode),
                HiddenLayer::Relu(l) => l.forward(h, mode),
            };
            hidden.push(h.clone());
        }
        Forward { output: project(h, self.readout.val(), mode), hidden }
    }

    /// Number of trainable values.
    pub fn parameter_count(&self) -> usize {
        self.num_params()
    }

    /// Every parameter's path (e.g. `layers.1.Spiking.threshold`) and values, in module order.
    pub fn parameters(&self) -> Vec<(String, Vec<f32>)> {
        #[derive(Default)]
        struct Collect {
            path: Vec<String>,
            out: Vec<(String, Vec<f32>)>,
        }
        impl ModuleVisitor for Collect {
            fn enter_module(&mut self, name: &str, _container: &str) {
                self.path.push(name.to_owned());
            }
            fn exit_module(&mut self, _name: &str, _container: &str) {
                self.path.pop();
            }
            fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
                let values = param.val().into_data().try_into_vec::<f32>().expect("f32 parameters");
                self.out.push((self.path.join("."), values));
            }
        }
        let mut collect = Collect::default();
        self.visit(&mut collect);
        collect.out
    }
}
