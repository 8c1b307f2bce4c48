//! The CUBA-LIF neuron: its parameterisation and the plain op-by-op reference of its loop.
//!
//! Leaks are learned through a sigmoid (`a = σ(p)`, in (0, 1)) and thresholds through a
//! relu (`θ = relu(p)`); the fused kernel ([`crate::fused`]) and the reference below take the
//! transformed values, so Burn differentiates the transforms. The reference builds one
//! autodiff graph per time step from Burn ops: slow, and quadratic in T through the per-step
//! slicing, but obviously right — it is what the fused kernel is tested against.

use burn::tensor::Tensor;

/// How a neuron turns `v − θ` into a spike in the reference loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SpikeFunction {
    /// Heaviside forward, arctan surrogate `1 / (1 + κu²)` backward (what training uses).
    Surrogate { slope: f32 },
    /// A smooth stand-in, `σ(k·u)`, for finite-difference checks of the reference.
    Smooth { sharpness: f32 },
}

impl SpikeFunction {
    /// Spikes of `u = v − θ`.
    pub fn apply<const D: usize>(self, u: Tensor<D>) -> Tensor<D> {
        match self {
            SpikeFunction::Surrogate { slope } => {
                // atan(√κ·u)/√κ has derivative 1/(1 + κu²); adding the detached difference to
                // the Heaviside makes the forward exact and leaves that derivative.
                let root = slope.sqrt();
                let smooth = u.clone().mul_scalar(root).atan().div_scalar(root);
                let step = u.greater_elem(0.0).float();
                smooth.clone() + (step - smooth).detach()
            }
            SpikeFunction::Smooth { sharpness } => burn::tensor::activation::sigmoid(u.mul_scalar(sharpness)),
        }
    }
}

/// The reference CUBA-LIF loop: `input` currents `[batch, steps, neurons]` → spikes.
pub fn lif_reference(
    input: Tensor<3>,
    current_leak: Tensor<1>,
    voltage_leak: Tensor<1>,
    threshold: Tensor<1>,
    recurrent: Option<Tensor<2>>,
    spike: SpikeFunction,
) -> Tensor<3> {
    let [batch, steps, neurons] = input.dims();
    let device = input.device();
    let (a_i, a_v, theta) = (current_leak.unsqueeze::<2>(), voltage_leak.unsqueeze::<2>(), threshold.unsqueeze::<2>());
    let mut i = Tensor::<2>::zeros([batch, neurons], &device);
    let mut v = Tensor::<2>::zeros([batch, neurons], &device);
    let mut s = Tensor::<2>::zeros([batch, neurons], &device);
    let mut spikes = Vec::with_capacity(steps);
    for t in 0..steps {
        let x = input.clone().narrow(1, t, 1).reshape([batch, neurons]);
        let mut fresh = i * a_i.clone() + x;
        if let Some(r) = &recurrent {
            fresh = fresh + s.clone().matmul(r.clone().transpose());
        }
        i = fresh;
        v = v * a_v.clone() * (s.clone().neg() + 1.0) + i.clone();
        s = spike.apply(v.clone() - theta.clone());
        spikes.push(s.clone());
    }
    Tensor::stack(spikes, 1)
}

/// The reference ReLU recurrent loop: `h[t] = max(0, x[t] + R·h[t−1])`.
pub fn relu_rnn_reference(input: Tensor<3>, recurrent: Tensor<2>) -> Tensor<3> {
    let [batch, steps, neurons] = input.dims();
    let mut h = Tensor::<2>::zeros([batch, neurons], &input.device());
    let mut hidden = Vec::with_capacity(steps);
    for t in 0..steps {
        let x = input.clone().narrow(1, t, 1).reshape([batch, neurons]);
        h = burn::tensor::activation::relu(x + h.matmul(recurrent.clone().transpose()));
        hidden.push(h.clone());
    }
    Tensor::stack(hidden, 1)
}
