//! Pruning: contribution shares by hand, the selected weights, the refusal of an emptied
//! layer, and a network without its silent neurons computing exactly what it computed.

use burn::module::Param;
use burn::tensor::{Device, Tensor, TensorData};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use snn_train::config::BackendKind;
use snn_train::dataset::Sequence;
use snn_train::model::{HiddenLayer, Loop, Network, NetworkConfig, NeuronKind, SpikingLayer};
use snn_train::prune::{Activity, EmptyLayer, activity, kept, prune, select, shares};
use snn_train::train::to_host;

fn device() -> Device {
    BackendKind::Flex.device(false)
}

fn matrix(values: &[f32], rows: usize, cols: usize) -> Param<Tensor<2>> {
    Param::from_data(TensorData::new(values.to_vec(), [rows, cols]), &device())
}

fn vector(values: &[f32]) -> Param<Tensor<1>> {
    Param::from_data(TensorData::new(values.to_vec(), [values.len()]), &device())
}

fn layer(input: &[f32], neurons: usize, fan_in: usize, recurrent: Option<&[f32]>) -> HiddenLayer {
    let leaks: Vec<f32> = (0..neurons).map(|j| j as f32).collect();
    HiddenLayer::Spiking(SpikingLayer {
        input_weight: matrix(input, neurons, fan_in),
        recurrent_weight: recurrent.map(|r| matrix(r, neurons, neurons)),
        current_leak: vector(&leaks),
        voltage_leak: vector(&leaks.iter().map(|v| v + 10.0).collect::<Vec<_>>()),
        threshold: vector(&leaks.iter().map(|v| v + 20.0).collect::<Vec<_>>()),
    })
}

/// 2 inputs → 3 neurons → 2 recurrent neurons → 1 output.
fn small() -> Network {
    Network {
        layers: vec![
            layer(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 3, 2, None),
            layer(&[1.0, -2.0, 0.0, 3.0, 0.0, -1.0], 2, 3, Some(&[0.0, 1.0, 2.0, 0.0])),
        ],
        readout: matrix(&[0.5, -1.0], 1, 2),
        surrogate_slope: 30.0,
    }
}

#[test]
fn shares_are_activity_times_outgoing_weight_magnitude_normalised_per_layer() {
    let activity = Activity { layers: vec![vec![0.5, 0.0, 0.25], vec![0.1, 0.2]], steps: 10 };
    let shares = shares(&small(), &activity);
    // Layer 0 through layer 1's inputs: |columns| 4, 2, 1 → 2, 0, 0.25 of 2.25.
    let expected = [vec![2.0 / 2.25, 0.0, 0.25 / 2.25], vec![0.5, 0.8]];
    // Layer 1: through the readout 0.05, 0.2 of 0.25 (0.2, 0.8); through the recurrent
    // matrix (columns 2, 1) 0.2, 0.2 (0.5, 0.5); the larger of each.
    for (got, want) in shares.iter().zip(&expected) {
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-12, "{shares:?}");
        }
    }
    assert_eq!(kept(&shares, 0.0).unwrap(), [vec![0, 2], vec![0, 1]]);
    assert_eq!(kept(&shares, 0.2).unwrap(), [vec![0], vec![0, 1]]);
    assert_eq!(kept(&shares, 0.6).unwrap(), [vec![0], vec![1]]);
    assert_eq!(kept(&shares, 0.9).unwrap_err(), EmptyLayer { layer: 0, threshold: 0.9 });
    let message = EmptyLayer { layer: 1, threshold: 0.9 }.to_string();
    assert!(message.contains("removes every neuron of hidden layer 1"), "{message}");
}

#[test]
fn selecting_neurons_keeps_their_weights_and_parameters() {
    let pruned = select(&small(), &[vec![0, 2], vec![1]], &device());
    let HiddenLayer::Spiking(first) = &pruned.layers[0] else { panic!("spiking") };
    assert_eq!(to_host(first.input_weight.val()), [1.0, 2.0, 5.0, 6.0]);
    assert_eq!(to_host(first.current_leak.val()), [0.0, 2.0]);
    assert_eq!(to_host(first.voltage_leak.val()), [10.0, 12.0]);
    assert_eq!(to_host(first.threshold.val()), [20.0, 22.0]);
    let HiddenLayer::Spiking(second) = &pruned.layers[1] else { panic!("spiking") };
    assert_eq!(second.input_weight.val().dims(), [1, 2]);
    assert_eq!(to_host(second.input_weight.val()), [3.0, -1.0]);
    assert_eq!(to_host(second.recurrent_weight.as_ref().unwrap().val()), [0.0]);
    assert_eq!(to_host(second.threshold.val()), [21.0]);
    assert_eq!(to_host(pruned.readout.val()), [-1.0]);
}

fn sequences(inputs: usize, seed: u64) -> Vec<Sequence> {
    let mut rng = StdRng::seed_from_u64(seed);
    (0..3)
        .map(|i| {
            let steps = 300 + 50 * i;
            Sequence {
                name: format!("flight {i}"),
                inputs: (0..steps * inputs).map(|_| rng.random_range(-2.0..2.0)).collect(),
                targets: Vec::new(),
                steps,
            }
        })
        .collect()
}

fn outputs(model: &Network, sequence: &Sequence) -> Vec<f32> {
    let inputs = sequence.inputs.len() / sequence.steps;
    let x = Tensor::<3>::from_data(TensorData::new(sequence.inputs.clone(), [1, sequence.steps, inputs]), &device());
    to_host(model.forward_with(x, Loop::Fused).output)
}

#[test]
fn removing_the_neurons_that_never_fire_changes_no_output_bit() {
    let config = NetworkConfig {
        neuron: NeuronKind::Spiking,
        hidden: vec![24, 20],
        recurrent: vec![false, true],
        surrogate_slope: 30.0,
        leak_init: [2.0, 0.5],
        threshold_init: 0.3,
    };
    let mut model = config.init(6, 3, 7, &device());
    // Thresholds out of reach silence neurons 3, 4 and 11 of the first layer and 5 of the second.
    for (layer, silent) in [(0, vec![3, 4, 11]), (1, vec![5])] {
        let HiddenLayer::Spiking(l) = &mut model.layers[layer] else { panic!("spiking") };
        let mut threshold = to_host(l.threshold.val());
        silent.iter().for_each(|&j| threshold[j] = 1e6);
        l.threshold = vector(&threshold);
    }
    let flights = sequences(6, 1);
    let measured = activity(&model, &flights, &device());
    assert_eq!(measured.steps, 300 + 350 + 400);
    let pruned = prune(&model, &measured, 0.0, &device()).unwrap();
    assert_eq!(pruned.neurons_before, [24, 20]);
    for (layer, silent) in [(0, [3, 4, 11].as_slice()), (1, &[5])] {
        assert!(silent.iter().all(|j| !pruned.kept[layer].contains(j)), "{:?}", pruned.kept);
        // Neurons that fired are kept at threshold 0.
        let fired = measured.layers[layer].iter().filter(|a| **a > 0.0).count();
        assert!(fired > silent.len());
        assert_eq!(pruned.kept[layer].len(), fired);
    }
    for flight in &flights {
        let (a, b) = (outputs(&model, flight), outputs(&pruned.network, flight));
        assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()), "{}", flight.name);
    }
    // At a higher share, more go, and the outputs move.
    let harder = prune(&model, &measured, 0.02, &device()).unwrap();
    let (before, after): (usize, usize) =
        (pruned.kept.iter().map(Vec::len).sum(), harder.kept.iter().map(Vec::len).sum());
    assert!(after < before, "{before} → {after}");
    assert_ne!(outputs(&model, &flights[0]), outputs(&harder.network, &flights[0]));
}
