//! Pruning at export: a trained network without the hidden neurons that do not matter.
//!
//! A neuron's *contribution* through an outgoing matrix (the next layer's input projection,
//! or the readout for the last layer; the layer's own recurrent projection) is its mean
//! activity over the training data — spike rate, or mean ReLU activation — times the summed
//! magnitude of its weights in that matrix. Normalised by the layer's total through the same
//! matrix it is the neuron's *share*; a neuron goes when its share through every outgoing
//! matrix is at most the threshold. So a neuron that never fires on the training data (share
//! 0) always goes, and at threshold 0 only those do, which leaves every output on the
//! training data as it was. Stroobants et al. mask neurons whose normalised readout
//! contribution is at most 0.001; with this normalisation (a layer's shares sum to 1) that
//! costs the quick start's estimator a quarter of its pitch accuracy, and
//! [`DEFAULT_CONTRIBUTION_THRESHOLD`] = 10⁻⁴ nothing measurable (docs/experiments/2026-12-24-export-and-onboard.md).
//!
//! The pruned network is an ordinary [`Network`]: the exporter checks its artifact against
//! it exactly, and reports how far its outputs are from the unpruned network's.

use burn::module::{Module, Param};
use burn::tensor::{Device, Tensor, TensorData};
use datagen::dataset::Split;

use crate::config::Resolved;
use crate::dataset::Sequence;
use crate::error::Result;
use crate::model::{HiddenLayer, Loop, Network, ReluLayer, SpikingLayer};
use crate::train::to_host;

/// Share of its layer's contribution at or below which a neuron is removed.
pub const DEFAULT_CONTRIBUTION_THRESHOLD: f32 = 1e-4;

/// Whether `threshold` can be a contribution threshold; otherwise what it must be.
pub fn check_threshold(threshold: f32) -> std::result::Result<(), &'static str> {
    if (0.0..1.0).contains(&threshold) { Ok(()) } else { Err("a contribution share in [0, 1)") }
}

/// Mean activity (spikes or ReLU activation per step) of every hidden neuron, per layer.
#[derive(Debug, Clone, PartialEq)]
pub struct Activity {
    pub layers: Vec<Vec<f64>>,
    /// Steps it was measured over.
    pub steps: usize,
}

/// The mean activity of `model`'s neurons over `sequences` (scaled inputs), each run from the
/// zero state as one sequence.
pub fn activity<'a>(model: &Network, sequences: impl IntoIterator<Item = &'a Sequence>, device: &Device) -> Activity {
    let model = model.valid();
    let mut sums: Vec<Vec<f64>> = Vec::new();
    let mut steps = 0;
    for sequence in sequences {
        let inputs = sequence.inputs.len() / sequence.steps.max(1);
        let x = Tensor::<3>::from_data(TensorData::new(sequence.inputs.clone(), [1, sequence.steps, inputs]), device);
        let forward = model.forward_with(x, Loop::Fused);
        sums.resize(forward.hidden.len(), Vec::new());
        for (sum, layer) in sums.iter_mut().zip(forward.hidden) {
            let per_neuron = to_host(layer.sum_dim(1));
            sum.resize(per_neuron.len(), 0.0);
            sum.iter_mut().zip(per_neuron).for_each(|(s, v)| *s += f64::from(v));
        }
        steps += sequence.steps;
    }
    let layers = sums.into_iter().map(|s| s.into_iter().map(|v| v / steps.max(1) as f64).collect()).collect();
    Activity { layers, steps }
}

/// The mean activity of `model`'s neurons over the training flights of every dataset its
/// config trains on.
pub fn training_activity(resolved: &Resolved, model: &Network) -> Result<Activity> {
    let mut sequences = Vec::new();
    for dataset in &resolved.datasets {
        sequences.extend(resolved.config.data.load(&resolved.path, dataset, Split::Train)?.sequences);
    }
    Ok(activity(model, &sequences, &resolved.config.backend.device(false)))
}

/// `[rows, cols]` of a matrix parameter, on the host.
fn matrix(param: &Param<Tensor<2>>) -> (Vec<f32>, usize, usize) {
    let [rows, cols] = param.val().dims();
    (to_host(param.val()), rows, cols)
}

/// Each neuron's share of `activity · Σ_rows |w|` over the columns of `[rows, cols]` `w`.
fn column_shares(activity: &[f64], (w, rows, cols): &(Vec<f32>, usize, usize)) -> Vec<f64> {
    let contribution: Vec<f64> =
        (0..*cols).map(|j| activity[j] * (0..*rows).map(|i| f64::from(w[i * cols + j].abs())).sum::<f64>()).collect();
    let total: f64 = contribution.iter().sum();
    contribution.iter().map(|c| if total > 0.0 { c / total } else { 0.0 }).collect()
}

/// Every hidden neuron's share (see the module docs): the larger of its shares through its
/// feed-forward and its recurrent outgoing matrix.
pub fn shares(model: &Network, activity: &Activity) -> Vec<Vec<f64>> {
    (0..model.layers.len())
        .map(|l| {
            let next = match model.layers.get(l + 1) {
                Some(next) => next.projections().0,
                None => &model.readout,
            };
            let mut share = column_shares(&activity.layers[l], &matrix(next));
            if let Some(recurrent) = model.layers[l].projections().1 {
                let through_recurrent = column_shares(&activity.layers[l], &matrix(recurrent));
                share.iter_mut().zip(through_recurrent).for_each(|(s, r)| *s = s.max(r));
            }
            share
        })
        .collect()
}

/// Pruning would leave a layer without neurons.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmptyLayer {
    pub layer: usize,
    pub threshold: f32,
}

impl std::fmt::Display for EmptyLayer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "removes every neuron of hidden layer {} (none has a contribution share above {}); lower it",
            self.layer, self.threshold
        )
    }
}

/// The neurons kept in each layer (indices, ascending): those whose share is above
/// `threshold`.
pub fn kept(shares: &[Vec<f64>], threshold: f32) -> std::result::Result<Vec<Vec<usize>>, EmptyLayer> {
    shares
        .iter()
        .enumerate()
        .map(|(layer, share)| {
            let kept: Vec<usize> = (0..share.len()).filter(|&j| share[j] > f64::from(threshold)).collect();
            if kept.is_empty() { Err(EmptyLayer { layer, threshold }) } else { Ok(kept) }
        })
        .collect()
}

/// The rows `rows` and columns `cols` of a `[_, width]` matrix parameter.
fn select_matrix(param: &Param<Tensor<2>>, rows: &[usize], cols: &[usize], device: &Device) -> Param<Tensor<2>> {
    let (w, _, width) = matrix(param);
    let w = &w;
    let values: Vec<f32> = rows.iter().flat_map(|&i| cols.iter().map(move |&j| w[i * width + j])).collect();
    Param::from_data(TensorData::new(values, [rows.len(), cols.len()]), device)
}

fn select_vector(param: &Param<Tensor<1>>, keep: &[usize], device: &Device) -> Param<Tensor<1>> {
    let v = to_host(param.val());
    Param::from_data(TensorData::new(keep.iter().map(|&j| v[j]).collect::<Vec<f32>>(), [keep.len()]), device)
}

/// `model` with only the neurons `kept` (per layer, ascending), every weight to, from and
/// within them unchanged.
pub fn select(model: &Network, kept: &[Vec<usize>], device: &Device) -> Network {
    let [_, inputs] = model.layers[0].projections().0.val().dims();
    let all_inputs: Vec<usize> = (0..inputs).collect();
    let mut sources = all_inputs.as_slice();
    let mut layers = Vec::with_capacity(model.layers.len());
    for (layer, keep) in model.layers.iter().zip(kept) {
        let (input, recurrent) = layer.projections();
        let input_weight = select_matrix(input, keep, sources, device);
        let recurrent_weight = recurrent.map(|r| select_matrix(r, keep, keep, device));
        layers.push(match layer {
            HiddenLayer::Spiking(l) => HiddenLayer::Spiking(SpikingLayer {
                input_weight,
                recurrent_weight,
                current_leak: select_vector(&l.current_leak, keep, device),
                voltage_leak: select_vector(&l.voltage_leak, keep, device),
                threshold: select_vector(&l.threshold, keep, device),
            }),
            HiddenLayer::Relu(_) => HiddenLayer::Relu(ReluLayer { input_weight, recurrent_weight }),
        });
        sources = keep;
    }
    let [outputs, _] = model.readout.val().dims();
    let readout = select_matrix(&model.readout, &(0..outputs).collect::<Vec<_>>(), sources, device);
    Network { layers, readout, surrogate_slope: model.surrogate_slope }
}

/// A pruned network and what was kept.
#[derive(Debug)]
pub struct Pruned {
    pub network: Network,
    /// Neurons kept per layer (indices into the unpruned layer).
    pub kept: Vec<Vec<usize>>,
    /// Neurons per layer before pruning.
    pub neurons_before: Vec<usize>,
}

/// `model` without the neurons whose share at `activity` is at most `threshold`.
pub fn prune(
    model: &Network,
    activity: &Activity,
    threshold: f32,
    device: &Device,
) -> std::result::Result<Pruned, EmptyLayer> {
    let kept = kept(&shares(model, activity), threshold)?;
    let neurons_before = activity.layers.iter().map(Vec::len).collect();
    Ok(Pruned { network: select(model, &kept, device), kept, neurons_before })
}
