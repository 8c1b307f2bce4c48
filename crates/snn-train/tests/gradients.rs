//! The fused kernels against the op-by-op reference, and the reference against finite
//! differences.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor, TensorData};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use snn_train::loss::{LossConfig, SparsityConfig};
use snn_train::model::{Loop, Network, NetworkConfig, NeuronKind};
use snn_train::neuron::SpikeFunction;

fn device() -> Device {
    Device::flex().autodiff()
}

fn random_tensor(shape: [usize; 3], rng: &mut StdRng, low: f32, high: f32, device: &Device) -> Tensor<3> {
    let values: Vec<f32> = (0..shape.iter().product()).map(|_| rng.random_range(low..high)).collect();
    Tensor::from_data(TensorData::new(values, shape), device)
}

/// Every parameter's gradient of `loss`, in the same order as [`parameters`].
fn gradients(model: &Network, loss: Tensor<1>) -> Vec<Vec<f32>> {
    struct Grads<'a> {
        grads: &'a burn::tensor::Gradients,
        out: Vec<Vec<f32>>,
    }
    impl ModuleVisitor for Grads<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let g = param.val().grad(self.grads).expect("every parameter gets a gradient");
            self.out.push(g.into_data().try_into_vec::<f32>().unwrap());
        }
    }
    let grads = loss.backward();
    let mut visitor = Grads { grads: &grads, out: Vec::new() };
    model.visit(&mut visitor);
    visitor.out
}

/// The model with parameter `index` element `element` moved by `delta`.
fn nudged(model: &Network, index: usize, element: usize, delta: f32) -> Network {
    struct Nudge {
        index: usize,
        element: usize,
        delta: f32,
        seen: usize,
    }
    impl ModuleMapper for Nudge {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let this = self.seen;
            self.seen += 1;
            if this != self.index {
                return param;
            }
            let tensor = param.val();
            let shape = tensor.shape();
            let mut values = tensor.into_data().try_into_vec::<f32>().unwrap();
            values[self.element] += self.delta;
            let device = param.lazy_device();
            let id = param.id;
            param.transform_for_load(Tensor::from_data(TensorData::new(values, shape), &device), id)
        }
    }
    model.clone().map(&mut Nudge { index, element, delta, seen: 0 })
}

fn relative_error(a: &[f32], b: &[f32]) -> f32 {
    let diff: f32 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f32>().sqrt();
    let scale: f32 = b.iter().map(|y| y * y).sum::<f32>().sqrt();
    diff / scale.max(1e-12)
}

fn network(neuron: NeuronKind, hidden: Vec<usize>, recurrent: Vec<bool>, seed: u64, device: &Device) -> Network {
    let config =
        NetworkConfig { neuron, hidden, recurrent, surrogate_slope: 30.0, leak_init: [1.5, 0.5], threshold_init: 0.5 };
    config.init(3, 2, seed, device)
}

fn loss(model: &Network, mode: Loop, x: &Tensor<3>, y: &Tensor<3>, pearson: bool) -> Tensor<1> {
    let config = LossConfig {
        warmup_steps: 5,
        huber_delta: 1.0,
        pearson_weight: if pearson { 0.5 } else { 0.0 },
        integral: None,
        windows: None,
    };
    config.loss(model.forward_with(x.clone(), mode).output, y.clone())
}

/// The fused network's loss and every gradient against the op-by-op reference.
fn assert_fused_matches_reference(model: &Network, x: &Tensor<3>, y: &Tensor<3>, pearson: bool, case: &str) {
    let slope = SpikeFunction::Surrogate { slope: model.surrogate_slope };
    let fused = loss(model, Loop::Fused, x, y, pearson);
    let reference = loss(model, Loop::Reference(slope), x, y, pearson);
    let (lf, lr) = (fused.clone().into_scalar::<f32>(), reference.clone().into_scalar::<f32>());
    assert!((lf - lr).abs() <= 1e-5 * lr.abs().max(1.0), "{case}: loss {lf} vs {lr}");
    let (gf, gr) = (gradients(model, fused), gradients(model, reference));
    let names = model.parameters();
    for ((name, _), (a, b)) in names.iter().zip(gf.iter().zip(&gr)) {
        let error = relative_error(a, b);
        assert!(error <= 1e-4, "{case}: gradient of {name} differs by {error:e}");
        assert!(b.iter().any(|v| *v != 0.0), "{case}: gradient of {name} is all zero");
    }
}

#[test]
fn fused_kernels_match_the_reference_loss_and_every_gradient() {
    let device = device();
    for (seed, neuron, hidden, recurrent, pearson) in [
        (1, NeuronKind::Spiking, vec![12, 10], vec![false, true], false),
        (2, NeuronKind::Spiking, vec![9], vec![true], true),
        (3, NeuronKind::Spiking, vec![7, 8], vec![true, true], true),
        (4, NeuronKind::Relu, vec![12, 10], vec![false, true], false),
        (5, NeuronKind::Relu, vec![9], vec![true], true),
    ] {
        let mut rng = StdRng::seed_from_u64(seed);
        let model = network(neuron, hidden, recurrent, seed, &device);
        // Inputs strong enough that the spiking layers spike often (not a silent network).
        let x = random_tensor([3, 60, 3], &mut rng, -1.0, 3.0, &device);
        let y = random_tensor([3, 60, 2], &mut rng, -1.0, 1.0, &device);
        assert_fused_matches_reference(&model, &x, &y, pearson, &format!("seed {seed} {neuron:?}"));
    }
}

/// Spike rates of each hidden layer per sequence, `[layer][sequence]`.
fn rates(model: &Network, x: &Tensor<3>) -> Vec<Vec<f32>> {
    let forward = model.forward_with(x.clone(), Loop::Fused);
    forward.hidden.into_iter().map(|h| h.mean_dim(2).mean_dim(1).into_data().try_into_vec::<f32>().unwrap()).collect()
}

/// Spike trains below the kernel's event-driven density switch (12%): the second layer's
/// input projection and both layers' weight gradients take the event-driven branches.
#[test]
fn sparse_spiking_layers_match_the_reference() {
    let device = device();
    // A high threshold (3 after the relu) and weak inputs: a few percent of spikes.
    let config = NetworkConfig {
        neuron: NeuronKind::Spiking,
        hidden: vec![30, 24],
        recurrent: vec![false, true],
        surrogate_slope: 30.0,
        leak_init: [1.5, 0.5],
        threshold_init: 3.0,
    };
    let model = config.init(3, 2, 31, &device);
    let mut rng = StdRng::seed_from_u64(31);
    let x = random_tensor([3, 80, 3], &mut rng, -1.5, 1.5, &device);
    let y = random_tensor([3, 80, 2], &mut rng, -1.0, 1.0, &device);
    let rates = rates(&model, &x);
    assert!(rates.iter().flatten().all(|r| *r > 0.0 && *r < 0.12), "spike rates per layer and sequence {rates:?}");
    assert_fused_matches_reference(&model, &x, &y, true, "sparse");
}

/// A batch of 20, more than one of the kernel's 16-sequence chunks: the partial gradients
/// of the chunks are summed.
#[test]
fn a_batch_of_several_chunks_matches_the_reference() {
    let device = device();
    for (seed, neuron) in [(41, NeuronKind::Spiking), (42, NeuronKind::Relu)] {
        let model = network(neuron, vec![10, 8], vec![false, true], seed, &device);
        let mut rng = StdRng::seed_from_u64(seed);
        let x = random_tensor([20, 30, 3], &mut rng, -1.0, 3.0, &device);
        let y = random_tensor([20, 30, 2], &mut rng, -1.0, 1.0, &device);
        assert_fused_matches_reference(&model, &x, &y, true, &format!("batch 20 {neuron:?}"));
    }
}

#[test]
fn the_ndarray_backend_gives_the_same_loss_and_gradients() {
    #[allow(deprecated)]
    let ndarray = Device::ndarray().autodiff();
    let flex = device();
    let mut results = Vec::new();
    for device in [&flex, &ndarray] {
        let mut rng = StdRng::seed_from_u64(21);
        let model = network(NeuronKind::Spiking, vec![12, 10], vec![false, true], 21, device);
        let x = random_tensor([3, 40, 3], &mut rng, -1.0, 3.0, device);
        let y = random_tensor([3, 40, 2], &mut rng, -1.0, 1.0, device);
        let value = loss(&model, Loop::Fused, &x, &y, true);
        results.push((value.clone().into_scalar::<f32>(), gradients(&model, value)));
    }
    assert!((results[0].0 - results[1].0).abs() <= 1e-5, "loss {} vs {}", results[0].0, results[1].0);
    for (a, b) in results[0].1.iter().zip(&results[1].1) {
        assert!(relative_error(a, b) <= 1e-4);
    }
}

#[test]
fn reference_gradients_match_finite_differences() {
    let device = device();
    for (seed, neuron, spike) in [
        (7, NeuronKind::Spiking, SpikeFunction::Smooth { sharpness: 3.0 }),
        (8, NeuronKind::Relu, SpikeFunction::Smooth { sharpness: 3.0 }),
    ] {
        let mut rng = StdRng::seed_from_u64(seed);
        let model = network(neuron, vec![4, 3], vec![false, true], seed, &device);
        let x = random_tensor([2, 12, 3], &mut rng, -1.0, 2.0, &device);
        let y = random_tensor([2, 12, 2], &mut rng, -1.0, 1.0, &device);
        let mode = Loop::Reference(spike);
        let analytic = gradients(&model, loss(&model, mode, &x, &y, true));
        let names = model.parameters();
        let eps = 1e-2;
        for (index, ((name, values), grad)) in names.iter().zip(&analytic).enumerate() {
            for (element, &expected) in grad.iter().enumerate().take(values.len()) {
                let plus = loss(&nudged(&model, index, element, eps), mode, &x, &y, true).into_scalar::<f32>();
                let minus = loss(&nudged(&model, index, element, -eps), mode, &x, &y, true).into_scalar::<f32>();
                let numeric = (plus - minus) / (2.0 * eps);
                let tolerance = 2e-3 + 2e-2 * numeric.abs();
                assert!(
                    (numeric - expected).abs() <= tolerance,
                    "{neuron:?} {name}[{element}]: autodiff {expected} vs finite difference {numeric}"
                );
            }
        }
    }
}

/// The loss with the spike-rate regulariser on; `target_rate` below the network's rates so
/// that the excess term is active.
fn regularised_loss(model: &Network, mode: Loop, x: &Tensor<3>, y: &Tensor<3>) -> Tensor<1> {
    let sparsity = SparsityConfig { l1_weight: vec![0.05, 0.02], target_rate: vec![0.05], excess_weight: vec![2.0] };
    let forward = model.forward_with(x.clone(), mode);
    let penalty = sparsity.penalty(&forward.hidden).expect("terms on");
    let config = LossConfig { warmup_steps: 5, huber_delta: 1.0, pearson_weight: 0.0, integral: None, windows: None };
    config.loss(forward.output, y.clone()) + penalty
}

#[test]
fn spike_rate_regulariser_gradients_match_finite_differences_and_the_fused_kernels() {
    let device = device();
    let mut rng = StdRng::seed_from_u64(31);
    let model = network(NeuronKind::Spiking, vec![4, 3], vec![false, true], 31, &device);
    let x = random_tensor([2, 12, 3], &mut rng, -1.0, 2.0, &device);
    let y = random_tensor([2, 12, 2], &mut rng, -1.0, 1.0, &device);
    // Through a smooth stand-in for the spike, against central finite differences.
    let mode = Loop::Reference(SpikeFunction::Smooth { sharpness: 3.0 });
    let plain = |m: &Network| loss(m, mode, &x, &y, false).into_scalar::<f32>();
    let regularised = |m: &Network| regularised_loss(m, mode, &x, &y).into_scalar::<f32>();
    assert!(regularised(&model) > plain(&model) + 1e-3, "the penalty must count");
    let analytic = gradients(&model, regularised_loss(&model, mode, &x, &y));
    let eps = 1e-2;
    for (index, ((name, values), grad)) in model.parameters().iter().zip(&analytic).enumerate() {
        for (element, &expected) in grad.iter().enumerate().take(values.len()) {
            let plus = regularised(&nudged(&model, index, element, eps));
            let minus = regularised(&nudged(&model, index, element, -eps));
            let numeric = (plus - minus) / (2.0 * eps);
            let tolerance = 2e-3 + 2e-2 * numeric.abs();
            assert!(
                (numeric - expected).abs() <= tolerance,
                "{name}[{element}]: autodiff {expected} vs finite difference {numeric}"
            );
        }
    }
    // Through the fused kernels' surrogate, against the op-by-op reference with the same one.
    let x = random_tensor([3, 60, 3], &mut rng, -1.0, 3.0, &device);
    let y = random_tensor([3, 60, 2], &mut rng, -1.0, 1.0, &device);
    let surrogate = Loop::Reference(SpikeFunction::Surrogate { slope: model.surrogate_slope });
    let fused = regularised_loss(&model, Loop::Fused, &x, &y);
    let reference = regularised_loss(&model, surrogate, &x, &y);
    let (lf, lr) = (fused.clone().into_scalar::<f32>(), reference.clone().into_scalar::<f32>());
    assert!((lf - lr).abs() <= 1e-5 * lr.abs().max(1.0), "loss {lf} vs {lr}");
    for ((name, _), (a, b)) in
        model.parameters().iter().zip(gradients(&model, fused).iter().zip(&gradients(&model, reference)))
    {
        let error = relative_error(a, b);
        assert!(error <= 1e-4, "gradient of {name} differs by {error:e}");
    }
}

/// The regulariser's fused spike rate against Burn's own `mean`: the same bits forward and
/// backward on a spike train (sparse 0/1 values; a size and gradient for which `g/n` and
/// `(1/n)·g` round apart).
#[test]
fn the_fused_spike_rate_is_burns_mean_bit_for_bit() {
    let device = device();
    let mut rng = StdRng::seed_from_u64(5);
    let spikes: Vec<f32> = (0..3 * 97 * 43).map(|_| f32::from(rng.random::<f32>() < 0.07)).collect();
    let leaf = || Tensor::<3>::from_data(TensorData::new(spikes.clone(), [3, 97, 43]), &device).require_grad();
    let (ours, burns) = (leaf(), leaf());
    let (fused, plain) = (snn_train::fused::spike_rate(ours.clone()), burns.clone().mean());
    let bits = |t: Tensor<1>| t.into_scalar::<f32>().to_bits();
    assert_eq!(bits(fused.clone()), bits(plain.clone()), "forward");
    let grad = |t: &Tensor<3>, g: &burn::tensor::Gradients| -> Vec<u32> {
        let values: Vec<f32> = t.grad(g).expect("a gradient").into_data().try_into_vec().unwrap();
        values.iter().map(|v| v.to_bits()).collect()
    };
    let (fused_grads, plain_grads) = (fused.mul_scalar(0.77).backward(), plain.mul_scalar(0.77).backward());
    let fused_grad = grad(&ours, &fused_grads);
    assert!(fused_grad.iter().all(|g| *g != 0), "every element gets the gradient");
    assert_eq!(fused_grad, grad(&burns, &plain_grads), "backward");
}
