//! The fused layers as Burn autodiff operations.
//!
//! Each op reads its inputs on the host (a Flex tensor's buffer in place, another backend's
//! copied out), runs [`crate::kernel`] (projection and time loop), and returns the layer's
//! output as one tensor; its backward runs the kernel's BPTT and registers a gradient for
//! every tracked input. On a device without autodiff only the
//! forward runs. [`linear`] does the same for the time-distributed linear layers (the
//! readout), so that every product of a training step goes through [`crate::simd::gemm`].
//! The ops work on any device whose inner backend is Flex or NdArray (the CPU
//! backends this crate enables); the loop itself always runs on the host.

#[allow(deprecated)]
use burn::backend::NdArray;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::{BalancedCheckpointing, CheckpointStrategy, NoCheckpointing};
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, DispatchDevice, DispatchKindConversion, Flex, TensorMetadata};
use burn::tensor::{DispatchTensor, GradientCheckpointingStrategy, Tensor, TensorData};

use std::any::{Any, TypeId};

use rayon::prelude::*;

use burn::backend::flex::FlexTensor;

use crate::kernel::{self, Dims, InputKind, LifParams, TraceView};
use crate::simd;

/// A backend primitive as a host vector (row-major).
fn to_host<B: Backend>(tensor: FloatTensor<B>) -> Vec<f32> {
    let data: TensorData =
        burn::tensor::read_sync(B::float_into_data(tensor)).expect("reading a CPU tensor cannot fail");
    data.try_into_vec::<f32>().expect("the networks are f32")
}

/// A tensor's values on the host (row-major): a contiguous Flex tensor itself, whose buffer
/// is read in place whether or not the graph shares it, else a host copy. Reading a shared
/// Flex tensor out through `into_data` copies it three times over, tens of MB each, on the
/// calling thread; a shared NdArray tensor is slower still to read out, so it is read once,
/// while it is not yet shared.
#[derive(Debug, Clone)]
enum HostValues<B: Backend> {
    InPlace(FloatTensor<B>),
    Copied(Vec<f32>),
}

impl<B: Backend> HostValues<B> {
    /// Takes the tensor: kept when it can be read in place, else read out.
    fn new(tensor: FloatTensor<B>) -> Self {
        match Self::in_place(&tensor) {
            Some(_) => HostValues::InPlace(tensor),
            None => HostValues::Copied(to_host::<B>(tensor)),
        }
    }

    fn in_place(tensor: &FloatTensor<B>) -> Option<&[f32]> {
        (tensor as &dyn Any).downcast_ref::<FlexTensor>()?.as_slice::<f32>()
    }

    fn values(&self) -> &[f32] {
        match self {
            HostValues::InPlace(tensor) => Self::in_place(tensor).expect("checked when made"),
            HostValues::Copied(values) => values,
        }
    }

    /// An op's output tensor made of `values`, and its values for the backward pass.
    fn output<const D: usize>(values: Vec<f32>, shape: [usize; D], device: &B::Device) -> (FloatTensor<B>, Self) {
        if TypeId::of::<FloatTensor<B>>() == TypeId::of::<FlexTensor>() {
            let tensor = from_host::<B, D>(values, shape, device);
            (tensor.clone(), HostValues::InPlace(tensor))
        } else {
            (from_host::<B, D>(values.clone(), shape, device), HostValues::Copied(values))
        }
    }
}

fn from_host<B: Backend, const D: usize>(values: Vec<f32>, shape: [usize; D], device: &B::Device) -> FloatTensor<B> {
    B::float_from_data(TensorData::new(values, shape), device)
}

fn dims_of<P: TensorMetadata>(input: &P, weight: &P) -> Dims {
    let (shape, weight) = (input.shape(), weight.shape());
    Dims { batch: shape[0], steps: shape[1], inputs: shape[2], neurons: weight[0] }
}

/// A host gradient as a primitive of rank 1 to 3.
fn gradient<B: Backend>(values: Vec<f32>, shape: &[usize], device: &B::Device) -> FloatTensor<B> {
    match shape {
        [a] => from_host::<B, 1>(values, [*a], device),
        [a, b] => from_host::<B, 2>(values, [*a, *b], device),
        [a, b, c] => from_host::<B, 3>(values, [*a, *b, *c], device),
        _ => unreachable!("layer tensors have rank 1 to 3"),
    }
}

/// Registers the gradient of parent `index` when that parent needs one.
macro_rules! register {
    ($B:ty, $ops:expr, $grads:expr, $device:expr, $index:expr, $values:expr, $shape:expr) => {
        if let Some(Some(node)) = $ops.parents.get($index) {
            $grads.register::<$B>(node.id, gradient::<$B>($values, $shape, $device));
        }
    };
}

/// The parameters of a LIF layer's time loop, on the host (its input stays in its tensor).
#[derive(Debug, Clone)]
struct LifHost {
    dims: Dims,
    input_weight: Vec<f32>,
    input_kind: InputKind,
    current_leak: Vec<f32>,
    voltage_leak: Vec<f32>,
    threshold: Vec<f32>,
    recurrent: Option<Vec<f32>>,
    surrogate_slope: f32,
}

impl LifHost {
    fn params(&self) -> LifParams<'_> {
        LifParams {
            input_weight: &self.input_weight,
            input_kind: self.input_kind,
            current_leak: &self.current_leak,
            voltage_leak: &self.voltage_leak,
            threshold: &self.threshold,
            recurrent: self.recurrent.as_deref(),
            surrogate_slope: self.surrogate_slope,
        }
    }
}

/// Saved for the backward pass: the parameters, the layer's input and output (spikes)
/// tensors, and the trace's voltages and currents.
#[derive(Debug, Clone)]
struct LifState<B: Backend> {
    host: LifHost,
    input: HostValues<B>,
    spikes: HostValues<B>,
    voltage: Vec<f32>,
    current: Vec<f32>,
}

#[derive(Debug)]
struct LifBackward;

/// Parents in order: input, input weight, current leak, voltage leak, threshold, then
/// (recurrent layers) the recurrent weights.
impl<B: Backend, const N: usize> Backward<B, N> for LifBackward {
    type State = LifState<B>;

    fn backward(self, ops: Ops<Self::State, N>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let LifState { host, input, spikes, voltage, current } = ops.state;
        let grad_spikes = grads.consume::<B>(&ops.node);
        let device = grad_spikes.device();
        let dims = host.dims;
        let input_gradient = ops.parents[0].is_some();
        let grad_spikes = HostValues::<B>::new(grad_spikes);
        let trace = TraceView { spikes: spikes.values(), voltage: &voltage, current: &current };
        let g = kernel::lif_backward(dims, input.values(), grad_spikes.values(), &host.params(), trace, input_gradient);
        let (n, m) = (dims.neurons, dims.inputs);
        register!(B, ops, grads, &device, 0, g.input, &[dims.batch, dims.steps, m]);
        register!(B, ops, grads, &device, 1, g.input_weight, &[n, m]);
        register!(B, ops, grads, &device, 2, g.current_leak, &[n]);
        register!(B, ops, grads, &device, 3, g.voltage_leak, &[n]);
        register!(B, ops, grads, &device, 4, g.threshold, &[n]);
        if let Some(r) = g.recurrent {
            register!(B, ops, grads, &device, 5, r, &[n, n]);
        }
    }
}

/// The LIF op's inputs, as primitives of one backend.
struct LifInputs<T> {
    input: T,
    input_weight: T,
    current_leak: T,
    voltage_leak: T,
    threshold: T,
    recurrent: Option<T>,
}

/// Host copies of the LIF op's parameters, and its input's values.
fn lif_host<B: Backend>(
    inputs: LifInputs<FloatTensor<B>>,
    input_kind: InputKind,
    surrogate_slope: f32,
) -> (LifHost, HostValues<B>) {
    let host = LifHost {
        dims: dims_of(&inputs.input, &inputs.input_weight),
        input_weight: to_host::<B>(inputs.input_weight),
        input_kind,
        current_leak: to_host::<B>(inputs.current_leak),
        voltage_leak: to_host::<B>(inputs.voltage_leak),
        threshold: to_host::<B>(inputs.threshold),
        recurrent: inputs.recurrent.map(to_host::<B>),
        surrogate_slope,
    };
    (host, HostValues::new(inputs.input))
}

fn lif_autodiff<B: Backend, C: CheckpointStrategy>(
    inputs: LifInputs<FloatTensor<Autodiff<B, C>>>,
    input_kind: InputKind,
    surrogate_slope: f32,
) -> FloatTensor<Autodiff<B, C>> {
    let (input, input_node) = inputs.input.into_parts();
    let (input_weight, weight_node) = inputs.input_weight.into_parts();
    let (current_leak, current_node) = inputs.current_leak.into_parts();
    let (voltage_leak, voltage_node) = inputs.voltage_leak.into_parts();
    let (threshold, threshold_node) = inputs.threshold.into_parts();
    let (recurrent, recurrent_node) = match inputs.recurrent.map(|r| r.into_parts()) {
        Some((r, node)) => (Some(r), Some(node)),
        None => (None, None),
    };
    let device = input.device();
    let inner = LifInputs { input, input_weight, current_leak, voltage_leak, threshold, recurrent };
    let (host, input) = lif_host::<B>(inner, input_kind, surrogate_slope);
    let dims = host.dims;
    let trace = kernel::lif_forward(dims, input.values(), &host.params());
    let (spikes, spike_values) = HostValues::output(trace.spikes, [dims.batch, dims.steps, dims.neurons], &device);
    let state = LifState { host, input, spikes: spike_values, voltage: trace.voltage, current: trace.current };
    let nodes = [input_node, weight_node, current_node, voltage_node, threshold_node];
    match recurrent_node {
        Some(recurrent_node) => {
            let [a, b, c, d, e] = nodes;
            match LifBackward.prepare::<C>([a, b, c, d, e, recurrent_node]).compute_bound().stateful() {
                OpsKind::Tracked(prep) => prep.finish(state, spikes),
                OpsKind::UnTracked(prep) => prep.finish(spikes),
            }
        }
        None => match LifBackward.prepare::<C>(nodes).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish(state, spikes),
            OpsKind::UnTracked(prep) => prep.finish(spikes),
        },
    }
}

fn lif_plain<B: Backend>(
    inputs: LifInputs<FloatTensor<B>>,
    input_kind: InputKind,
    surrogate_slope: f32,
) -> FloatTensor<B> {
    let device = inputs.input.device();
    let (host, input) = lif_host::<B>(inputs, input_kind, surrogate_slope);
    let dims = host.dims;
    let trace = kernel::lif_forward(dims, input.values(), &host.params());
    from_host::<B, 3>(trace.spikes, [dims.batch, dims.steps, dims.neurons], &device)
}

/// Saved for the backward pass: the layer's input, weights and output.
#[derive(Debug, Clone)]
struct RnnState<B: Backend> {
    dims: Dims,
    input: HostValues<B>,
    input_weight: HostValues<B>,
    recurrent: HostValues<B>,
    hidden: HostValues<B>,
}

#[derive(Debug)]
struct RnnBackward;

impl<B: Backend> Backward<B, 3> for RnnBackward {
    type State = RnnState<B>;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let RnnState { dims, input, input_weight, recurrent, hidden } = ops.state;
        let grad_hidden = grads.consume::<B>(&ops.node);
        let device = grad_hidden.device();
        let grad_hidden = HostValues::<B>::new(grad_hidden);
        let g = kernel::relu_rnn_backward(
            dims,
            input.values(),
            grad_hidden.values(),
            input_weight.values(),
            recurrent.values(),
            hidden.values(),
        );
        let (n, m) = (dims.neurons, dims.inputs);
        register!(B, ops, grads, &device, 0, g.input, &[dims.batch, dims.steps, m]);
        register!(B, ops, grads, &device, 1, g.input_weight, &[n, m]);
        register!(B, ops, grads, &device, 2, g.recurrent, &[n, n]);
    }
}

fn rnn_autodiff<B: Backend, C: CheckpointStrategy>(
    input: FloatTensor<Autodiff<B, C>>,
    input_weight: FloatTensor<Autodiff<B, C>>,
    recurrent: FloatTensor<Autodiff<B, C>>,
) -> FloatTensor<Autodiff<B, C>> {
    let (input, input_node) = input.into_parts();
    let (input_weight, weight_node) = input_weight.into_parts();
    let (recurrent, recurrent_node) = recurrent.into_parts();
    let (output, state) = rnn_forward::<B>(input, input_weight, recurrent);
    match RnnBackward.prepare::<C>([input_node, weight_node, recurrent_node]).compute_bound().stateful() {
        OpsKind::Tracked(prep) => prep.finish(state, output),
        OpsKind::UnTracked(prep) => prep.finish(output),
    }
}

/// Returns the output, and what the backward pass keeps.
fn rnn_forward<B: Backend>(
    input: FloatTensor<B>,
    input_weight: FloatTensor<B>,
    recurrent: FloatTensor<B>,
) -> (FloatTensor<B>, RnnState<B>) {
    let (device, dims) = (input.device(), dims_of(&input, &input_weight));
    let (input, input_weight, recurrent) =
        (HostValues::new(input), HostValues::new(input_weight), HostValues::new(recurrent));
    let hidden = kernel::relu_rnn_forward(dims, input.values(), input_weight.values(), recurrent.values());
    let (output, hidden) = HostValues::output(hidden, [dims.batch, dims.steps, dims.neurons], &device);
    (output, RnnState { dims, input, input_weight, recurrent, hidden })
}

/// Calls `plain` on a device without autodiff and `tracked` (with the device's checkpoint
/// strategy) on an autodiff device, for the inner backend `B`.
macro_rules! dispatch {
    ($B:ty, $device:expr, $plain:expr, $tracked:ident) => {
        match $device.gradient_checkpointing_strategy() {
            None => $plain,
            Some(GradientCheckpointingStrategy::Disabled) => $tracked!($B, NoCheckpointing),
            Some(GradientCheckpointingStrategy::Balanced) => $tracked!($B, BalancedCheckpointing),
        }
    };
}

/// A LIF layer's tensors, for [`lif_layer`].
#[derive(Debug, Clone)]
pub struct LifLayerInputs {
    /// The layer's input `[batch, steps, inputs]`.
    pub input: Tensor<3>,
    /// `[neurons, inputs]`.
    pub input_weight: Tensor<2>,
    /// Per neuron, already through the sigmoid / relu.
    pub current_leak: Tensor<1>,
    pub voltage_leak: Tensor<1>,
    pub threshold: Tensor<1>,
    /// `[post, pre]`.
    pub recurrent: Option<Tensor<2>>,
}

/// Converts every tensor to a primitive of backend `P`.
macro_rules! primitives {
    ($inputs:expr, $P:ty) => {{
        let i = $inputs;
        LifInputs {
            input: i.input.try_into_primitive::<$P>().expect("one device"),
            input_weight: i.input_weight.try_into_primitive::<$P>().expect("one device"),
            current_leak: i.current_leak.try_into_primitive::<$P>().expect("one device"),
            voltage_leak: i.voltage_leak.try_into_primitive::<$P>().expect("one device"),
            threshold: i.threshold.try_into_primitive::<$P>().expect("one device"),
            recurrent: i.recurrent.map(|r| r.try_into_primitive::<$P>().expect("one device")),
        }
    }};
}

/// Spikes `[batch, steps, neurons]` of a CUBA-LIF layer: projection of its input (dense, or
/// event-driven when the input is a spike train) and time loop, fused.
pub fn lif_layer(inputs: LifLayerInputs, input_kind: InputKind, surrogate_slope: f32) -> Tensor<3> {
    fn on<B: Backend>(inputs: LifLayerInputs, kind: InputKind, slope: f32) -> Tensor<3>
    where
        DispatchTensor: DispatchKindConversion<B>
            + DispatchKindConversion<Autodiff<B, NoCheckpointing>>
            + DispatchKindConversion<Autodiff<B, BalancedCheckpointing>>,
    {
        macro_rules! tracked {
            ($inner:ty, $C:ty) => {
                Tensor::from_primitive::<Autodiff<$inner, $C>>(lif_autodiff::<$inner, $C>(primitives!(inputs, Autodiff<$inner, $C>), kind, slope))
            };
        }
        let device = inputs.input.device();
        dispatch!(B, device, Tensor::from_primitive::<B>(lif_plain::<B>(primitives!(inputs, B), kind, slope)), tracked)
    }
    match inputs.input.device().without_autodiff().as_dispatch() {
        DispatchDevice::Flex(_) => on::<Flex>(inputs, input_kind, surrogate_slope),
        #[allow(deprecated)]
        DispatchDevice::NdArray(_) => on::<NdArray>(inputs, input_kind, surrogate_slope),
        #[allow(unreachable_patterns)]
        other => panic!("the fused LIF layer runs on the CPU backends (Flex, NdArray), not {other:?}"),
    }
}

/// Hidden states `[batch, steps, neurons]` of a bias-free ReLU recurrent layer with input
/// weight `[neurons, inputs]` and recurrent weight `[neurons, neurons]`.
pub fn relu_rnn_layer(input: Tensor<3>, input_weight: Tensor<2>, recurrent: Tensor<2>) -> Tensor<3> {
    fn on<B: Backend>(input: Tensor<3>, input_weight: Tensor<2>, recurrent: Tensor<2>) -> Tensor<3>
    where
        DispatchTensor: DispatchKindConversion<B>
            + DispatchKindConversion<Autodiff<B, NoCheckpointing>>
            + DispatchKindConversion<Autodiff<B, BalancedCheckpointing>>,
    {
        let device = input.device();
        macro_rules! tracked {
            ($inner:ty, $C:ty) => {{
                let p = |t: Tensor<2>| t.try_into_primitive::<Autodiff<$inner, $C>>().expect("one device");
                let input = input.try_into_primitive::<Autodiff<$inner, $C>>().expect("one device");
                Tensor::from_primitive::<Autodiff<$inner, $C>>(rnn_autodiff::<$inner, $C>(
                    input,
                    p(input_weight),
                    p(recurrent),
                ))
            }};
        }
        dispatch!(
            B,
            device,
            {
                let p = |t: Tensor<2>| t.try_into_primitive::<B>().expect("one device");
                let input = input.try_into_primitive::<B>().expect("one device");
                Tensor::from_primitive::<B>(rnn_forward::<B>(input, p(input_weight), p(recurrent)).0)
            },
            tracked
        )
    }
    match input.device().without_autodiff().as_dispatch() {
        DispatchDevice::Flex(_) => on::<Flex>(input, input_weight, recurrent),
        #[allow(deprecated)]
        DispatchDevice::NdArray(_) => on::<NdArray>(input, input_weight, recurrent),
        #[allow(unreachable_patterns)]
        other => panic!("the fused ReLU layer runs on the CPU backends (Flex, NdArray), not {other:?}"),
    }
}

#[derive(Debug)]
struct LinearBackward;

/// Parents: input `[batch, steps, inputs]`, weight `[outputs, inputs]`; the state keeps both.
impl<B: Backend> Backward<B, 2> for LinearBackward {
    type State = (Dims, HostValues<B>, HostValues<B>);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let (dims, input, weight) = ops.state;
        let grad_output = grads.consume::<B>(&ops.node);
        let device = grad_output.device();
        let (rows, m, n) = (dims.batch * dims.steps, dims.inputs, dims.neurons);
        let grad_output = HostValues::<B>::new(grad_output);
        let grad_output = grad_output.values();
        if ops.parents[0].is_some() {
            // dL/dx = δ·W
            let mut grad_input = kernel::zeroed(rows * m);
            simd::gemm(rows, n, m, grad_output, weight.values(), false, false, &mut grad_input);
            register!(B, ops, grads, &device, 0, grad_input, &[dims.batch, dims.steps, m]);
        }
        if ops.parents[1].is_some() {
            // dL/dW = δᵀ·x, summed over rows in order
            let mut grad_weight = vec![0.0; n * m];
            simd::gemm_sum_outer(rows, n, m, grad_output, input.values(), &mut grad_weight);
            register!(B, ops, grads, &device, 1, grad_weight, &[n, m]);
        }
    }
}

/// `x·Wᵀ` for every row of `input`, on the host. A narrow output (the readout's few
/// channels) is computed transposed, `W·xᵀ`, so that the product vectorises across rows;
/// each output's sum is the same either way.
/// Returns the output, and the op's shape and operands for its backward pass.
fn linear_forward<B: Backend>(
    input: FloatTensor<B>,
    weight: FloatTensor<B>,
) -> (FloatTensor<B>, (Dims, HostValues<B>, HostValues<B>)) {
    let (device, dims) = (input.device(), dims_of(&input, &weight));
    let (rows, m, n) = (dims.batch * dims.steps, dims.inputs, dims.neurons);
    let (input, weight) = (HostValues::new(input), HostValues::new(weight));
    let output = if n >= 16 {
        let mut output = kernel::zeroed(rows * n);
        simd::gemm(rows, m, n, input.values(), weight.values(), true, false, &mut output);
        output
    } else {
        let mut transposed = kernel::zeroed(n * rows);
        simd::gemm(n, m, rows, weight.values(), input.values(), true, false, &mut transposed);
        kernel::transpose(&transposed, n, rows)
    };
    (from_host::<B, 3>(output, [dims.batch, dims.steps, n], &device), (dims, input, weight))
}

fn linear_autodiff<B: Backend, C: CheckpointStrategy>(
    input: FloatTensor<Autodiff<B, C>>,
    weight: FloatTensor<Autodiff<B, C>>,
) -> FloatTensor<Autodiff<B, C>> {
    let (input, input_node) = input.into_parts();
    let (weight, weight_node) = weight.into_parts();
    let (output, state) = linear_forward::<B>(input, weight);
    match LinearBackward.prepare::<C>([input_node, weight_node]).compute_bound().stateful() {
        OpsKind::Tracked(prep) => prep.finish(state, output),
        OpsKind::UnTracked(prep) => prep.finish(output),
    }
}

/// `[batch, steps, inputs] × [outputs, inputs]ᵀ → [batch, steps, outputs]`, forward and
/// backward through [`simd::gemm`], so that deterministic products cover every product of
/// a training step (Burn's matmul picks its kernel and blocking by CPU).
pub fn linear(input: Tensor<3>, weight: Tensor<2>) -> Tensor<3> {
    fn on<B: Backend>(input: Tensor<3>, weight: Tensor<2>) -> Tensor<3>
    where
        DispatchTensor: DispatchKindConversion<B>
            + DispatchKindConversion<Autodiff<B, NoCheckpointing>>
            + DispatchKindConversion<Autodiff<B, BalancedCheckpointing>>,
    {
        let device = input.device();
        macro_rules! tracked {
            ($inner:ty, $C:ty) => {{
                let input = input.try_into_primitive::<Autodiff<$inner, $C>>().expect("one device");
                let weight = weight.try_into_primitive::<Autodiff<$inner, $C>>().expect("one device");
                Tensor::from_primitive::<Autodiff<$inner, $C>>(linear_autodiff::<$inner, $C>(input, weight))
            }};
        }
        dispatch!(
            B,
            device,
            {
                let input = input.try_into_primitive::<B>().expect("one device");
                let weight = weight.try_into_primitive::<B>().expect("one device");
                Tensor::from_primitive::<B>(linear_forward::<B>(input, weight).0)
            },
            tracked
        )
    }
    match input.device().without_autodiff().as_dispatch() {
        DispatchDevice::Flex(_) => on::<Flex>(input, weight),
        // burn-ndarray: its host copies of shared tensors are slow (0.5 s a step), and its
        // reductions depend on the CPU anyway.
        #[allow(deprecated)]
        DispatchDevice::NdArray(_) => burn_linear(input, weight),
        #[allow(unreachable_patterns)]
        other => panic!("the fused linear layer runs on the CPU backends (Flex, NdArray), not {other:?}"),
    }
}

/// [`linear`] with Burn's matmul: one product for all steps.
pub fn burn_linear(input: Tensor<3>, weight: Tensor<2>) -> Tensor<3> {
    let [batch, steps, inputs] = input.dims();
    let outputs = weight.dims()[0];
    input.reshape([batch * steps, inputs]).matmul(weight.transpose()).reshape([batch, steps, outputs])
}

#[derive(Debug)]
struct RateBackward;

/// Parent: the spike train; the state, its shape.
impl<B: Backend> Backward<B, 1> for RateBackward {
    type State = [usize; 3];

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let shape = ops.state;
        let grad = grads.consume::<B>(&ops.node);
        let device = grad.device();
        let grad = to_host::<B>(grad)[0];
        let elements = shape.iter().product::<usize>();
        // Burn's `mean` backward: `(1/n as f64) as f32 · grad` in every element. A zero one
        // (a rate under its target, without an L1 term) is left out rather than added.
        let each = (1.0_f64 / elements as f64) as f32 * grad;
        if each != 0.0 {
            register!(B, ops, grads, &device, 0, kernel::filled(elements, each), &shape);
        }
    }
}

/// The mean of `spikes`, counted on the host: `Σ / n` in `f32` as Burn's `mean`, the sum
/// taken in `f64` over fixed chunks in parallel — exact for a spike train (an integer count),
/// so the same bits as Burn's, whose serial sum was a tenth of a training step.
fn rate_forward<B: Backend>(spikes: FloatTensor<B>) -> (FloatTensor<B>, [usize; 3]) {
    let device = spikes.device();
    let dims = spikes.shape();
    let shape = [dims[0], dims[1], dims[2]];
    let values = HostValues::<B>::new(spikes);
    let sum: f64 = values
        .values()
        .par_chunks(1 << 16)
        .map(|chunk| chunk.iter().map(|v| f64::from(*v)).sum::<f64>())
        .collect::<Vec<f64>>()
        .into_iter()
        .sum();
    let rate = sum as f32 / values.values().len() as f32;
    (from_host::<B, 1>(vec![rate], [1], &device), shape)
}

fn rate_autodiff<B: Backend, C: CheckpointStrategy>(
    spikes: FloatTensor<Autodiff<B, C>>,
) -> FloatTensor<Autodiff<B, C>> {
    let (spikes, node) = spikes.into_parts();
    let (rate, shape) = rate_forward::<B>(spikes);
    match RateBackward.prepare::<C>([node]).compute_bound().stateful() {
        OpsKind::Tracked(prep) => prep.finish(shape, rate),
        OpsKind::UnTracked(prep) => prep.finish(rate),
    }
}

/// A layer's spike rate, the mean of its spike train `[batch, steps, neurons]` (spikes per
/// neuron-step), as Burn's `mean` computes it, bit for bit, forward and backward — on the
/// worker threads (Flex; Burn's own `mean` elsewhere).
pub fn spike_rate(spikes: Tensor<3>) -> Tensor<1> {
    fn on<B: Backend>(spikes: Tensor<3>) -> Tensor<1>
    where
        DispatchTensor: DispatchKindConversion<B>
            + DispatchKindConversion<Autodiff<B, NoCheckpointing>>
            + DispatchKindConversion<Autodiff<B, BalancedCheckpointing>>,
    {
        let device = spikes.device();
        macro_rules! tracked {
            ($inner:ty, $C:ty) => {{
                let spikes = spikes.try_into_primitive::<Autodiff<$inner, $C>>().expect("one device");
                Tensor::from_primitive::<Autodiff<$inner, $C>>(rate_autodiff::<$inner, $C>(spikes))
            }};
        }
        dispatch!(
            B,
            device,
            Tensor::from_primitive::<B>(rate_forward::<B>(spikes.try_into_primitive::<B>().expect("one device")).0),
            tracked
        )
    }
    match spikes.device().without_autodiff().as_dispatch() {
        DispatchDevice::Flex(_) => on::<Flex>(spikes),
        _ => spikes.mean(),
    }
}
