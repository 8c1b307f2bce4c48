//! Quantisation: the fixed-point runtimes against an independent integer formulation of the
//! same network (bit for bit), the quantised network against the `f32` one it came from, and
//! networks the format cannot hold refused with the layer named.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use snn_infer::artifact::{
    ArtifactBuf, FixedMatrixSpec, FixedNetworkSpec, LayerSpec, MAX_IO, NetworkSpec, NeuronKind, WeightsSpec, build,
};
use snn_infer::channel::Channel;
use snn_infer::fixed::{FixedDenseSnn, FixedEventSnn};
use snn_infer::runtime::{EventSnn, LifStorage, LifVecs, NetworkRuntime};
use snn_train::quantize::{INPUT_FRAC_BITS, Width, quantize};

fn onboard() -> snn_infer::onboard::OnboardConfig {
    let stack: snn_infer::stack::StackConfig = datagen::config::load(
        &std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs/stack.toml"),
        &[],
    )
    .unwrap();
    stack.onboard()
}

fn uniform(rng: &mut StdRng, count: usize, low: f32, high: f32) -> Vec<f32> {
    (0..count).map(|_| rng.random_range(low..high)).collect()
}

/// A random network shaped like ours: 6 inputs → 24 (recurrent) → 16 (recurrent) → 3, with
/// leaks and thresholds in the trained ranges.
fn network(seed: u64) -> NetworkSpec {
    let mut rng = StdRng::seed_from_u64(seed);
    let sizes = [24, 16];
    let mut fan_in = 6;
    let mut layers = Vec::new();
    for n in sizes {
        layers.push(LayerSpec {
            neurons: n,
            input_by_source: uniform(&mut rng, fan_in * n, -0.6, 0.8),
            recurrent_by_source: Some(uniform(&mut rng, n * n, -0.3, 0.3)),
            current_leak: uniform(&mut rng, n, 0.2, 0.95),
            voltage_leak: uniform(&mut rng, n, 0.3, 0.98),
            threshold: uniform(&mut rng, n, 0.5, 1.5),
        });
        fan_in = n;
    }
    NetworkSpec {
        kind: NeuronKind::Spiking,
        input_channels: Channel::IMU.to_vec(),
        output_channels: vec![Channel::Roll, Channel::Pitch, Channel::YawRate],
        input_scale: vec![0.02, 0.02, 0.02, 1.0, 1.0, 1.0],
        output_scale: vec![0.05, 0.05, 0.02],
        layers,
        readout_by_source: uniform(&mut rng, 16 * 3, -2.0, 2.0),
    }
}

/// Physical inputs that keep the network busy: gyro ±100 °/s, accelerometer ±1.5 g, with
/// occasional values beyond the inputs' saturation.
fn inputs(seed: u64, steps: usize, saturating: bool) -> Vec<[f32; MAX_IO]> {
    let mut rng = StdRng::seed_from_u64(seed);
    (0..steps)
        .map(|k| {
            let mut x = [0.0; MAX_IO];
            for (j, v) in x[..6].iter_mut().enumerate() {
                let range = if j < 3 { 100.0 } else { 1.5 };
                let phase = k as f32 * 0.21 + j as f32;
                *v = range * (0.7 * phase.sin() + rng.random_range(-0.5..0.5));
            }
            if saturating && k % 97 == 0 {
                x[0] = 5000.0;
            }
            x
        })
        .collect()
}

fn values(w: &WeightsSpec) -> Vec<i64> {
    match w {
        WeightsSpec::I16(v) => v.iter().map(|&w| i64::from(w)).collect(),
        WeightsSpec::I8(v) => v.iter().map(|&w| i64::from(w)).collect(),
    }
}

/// `round(x / 2^shift)`, half up, by division.
fn divide_rounding(x: i64, shift: u32) -> i64 {
    (x + (1i64 << shift >> 1)).div_euclid(1i64 << shift)
}

/// The fixed-point step written independently of the runtime: neuron by neuron (the
/// runtime goes source by source), in `i64` (the runtime wraps in `i32`), multiplying where
/// it shifts, dividing where it shifts right. It asserts that nothing leaves `i32` — the
/// bound the exporter proves.
struct Reference {
    network: FixedNetworkSpec,
    current: Vec<Vec<i64>>,
    voltage: Vec<Vec<i64>>,
    spikes: Vec<Vec<bool>>,
}

impl Reference {
    fn new(network: FixedNetworkSpec) -> Self {
        let zeros = |v| network.layers.iter().map(|l| vec![v; l.neurons]).collect::<Vec<_>>();
        let (current, voltage, spikes) =
            (zeros(0), zeros(0), network.layers.iter().map(|l| vec![false; l.neurons]).collect());
        Reference { network, current, voltage, spikes }
    }

    fn leak(x: i64, q31: i32) -> i64 {
        divide_rounding(x * i64::from(q31), 31)
    }

    /// Spike-driven contribution of `sources` through a by-source matrix to neuron `k`.
    fn spike_sum(matrix: &FixedMatrixSpec, sources: &[bool], k: usize, neurons: usize) -> i64 {
        let w = values(&matrix.by_source);
        sources.iter().enumerate().filter(|(_, s)| **s).map(|(j, _)| w[j * neurons + k] * (1i64 << matrix.shift)).sum()
    }

    fn step(&mut self, input: &[f32]) -> Vec<f32> {
        let net = &self.network;
        let x: Vec<i64> = input
            .iter()
            .zip(&net.input_scale)
            .map(|(x, c)| {
                let q = (f64::from(x * c) * f64::from(1u32 << net.input_frac_bits)).round();
                if q.is_nan() { 0 } else { q.clamp(-32767.0, 32767.0) as i64 }
            })
            .collect();
        let mut below: Option<Vec<bool>> = None;
        for (l, layer) in net.layers.iter().enumerate() {
            let n = layer.neurons;
            let previous_own = self.spikes[l].clone();
            let mut fired = vec![false; n];
            for k in 0..n {
                let projection = match &below {
                    None => {
                        let w = values(&layer.input.by_source);
                        let sum: i64 = x.iter().enumerate().map(|(j, xj)| xj * w[j * n + k]).sum();
                        assert!(sum.abs() < 1 << 31, "layer {l} neuron {k}: product sum {sum}");
                        divide_rounding(sum, layer.input.shift)
                    }
                    Some(spikes) => Self::spike_sum(&layer.input, spikes, k, n),
                };
                let recurrent = layer.recurrent.as_ref().map_or(0, |r| Self::spike_sum(r, &previous_own, k, n));
                let i = self.current[l][k] + projection + recurrent;
                assert!(i.abs() < 1 << 31, "layer {l} neuron {k}: current {i}");
                let v = (Self::leak(self.voltage[l][k], layer.voltage_leak[k]) + i)
                    .clamp(i64::from(i32::MIN), i64::from(i32::MAX));
                fired[k] = v > i64::from(layer.threshold[k]);
                self.voltage[l][k] = if fired[k] { 0 } else { v };
                self.current[l][k] = Self::leak(i, layer.current_leak[k]);
            }
            self.spikes[l] = fired.clone();
            below = Some(fired);
        }
        let last = below.unwrap();
        let outputs = net.output_scale.len();
        let unit = 1.0 / (1u64 << net.readout_frac_bits) as f32;
        (0..outputs)
            .map(|o| {
                let y_q = Self::spike_sum(&net.readout, &last, o, outputs);
                y_q as i32 as f32 * unit / net.output_scale[o]
            })
            .collect()
    }
}

#[test]
fn fixed_runtimes_equal_an_independent_integer_formulation_bit_for_bit() {
    for (seed, width) in [(1, Width::Int16), (2, Width::Int16), (3, Width::Int8)] {
        let fixed = quantize(&network(seed), width).unwrap();
        let bytes = build(&onboard(), std::slice::from_ref(&fixed));
        let buffer = ArtifactBuf::new(&bytes);
        let parsed = buffer.parse().unwrap().estimator().unwrap();
        assert_eq!(parsed.kind, NeuronKind::FixedSpiking);
        let n = parsed.hidden_neurons();
        let mut event = FixedEventSnn::new(parsed, LifVecs::new(n)).unwrap();
        let mut dense = FixedDenseSnn::new(parsed, LifVecs::new(n)).unwrap();
        let mut reference = Reference::new(fixed);
        let mut spikes = 0;
        for (k, x) in inputs(seed, 400, true).iter().enumerate() {
            let (mut a, mut b) = ([0.0; MAX_IO], [0.0; MAX_IO]);
            event.step(x, &mut a);
            dense.step(x, &mut b);
            let expected = reference.step(&x[..6]);
            assert_eq!(a, b, "step {k}: event-driven and dense differ");
            assert_eq!(&a[..3], &expected[..], "seed {seed} {width:?} step {k}: outputs");
            let (current, voltage) = event.storage().state();
            let flat = |v: &[Vec<i64>]| v.iter().flatten().map(|&x| x as i32).collect::<Vec<_>>();
            assert_eq!(current, &flat(&reference.current)[..], "step {k}: currents");
            assert_eq!(voltage, &flat(&reference.voltage)[..], "step {k}: voltages");
            spikes += event.activity(0) + event.activity(1);
        }
        // A test of the spike path needs spikes, in both layers, but not every neuron firing.
        assert!(spikes > 400 * 4 && spikes < 400 * 30, "seed {seed}: {spikes} spikes");
    }
}

/// The share of neuron-steps on which the fixed-point network spikes as the `f32` one
/// does, and the largest output difference (scaled) on steps whose last-layer spikes agree.
fn agreement(spec: &NetworkSpec, width: Width) -> (f64, f32) {
    let f32_bytes = build(&onboard(), std::slice::from_ref(spec));
    let fixed_bytes = build(&onboard(), &[quantize(spec, width).unwrap()]);
    let (f32_buffer, fixed_buffer) = (ArtifactBuf::new(&f32_bytes), ArtifactBuf::new(&fixed_bytes));
    let (trained, fixed) =
        (f32_buffer.parse().unwrap().estimator().unwrap(), fixed_buffer.parse().unwrap().estimator().unwrap());
    let n = trained.hidden_neurons();
    let mut reference = EventSnn::new(trained, LifVecs::new(n)).unwrap();
    let mut quantized = FixedEventSnn::new(fixed, LifVecs::new(n)).unwrap();
    let (mut agreeing, mut total, mut worst) = (0usize, 0usize, 0.0_f32);
    let last = spec.layers.len() - 1;
    for x in inputs(7, 600, false) {
        let (mut a, mut b) = ([0.0; MAX_IO], [0.0; MAX_IO]);
        reference.step(&x, &mut a);
        quantized.step(&x, &mut b);
        if reference.spiked(last) == quantized.spiked(last) {
            for ((ya, yb), c) in a.iter().zip(&b).zip(&spec.output_scale) {
                worst = worst.max(((ya - yb) * c).abs());
            }
        }
        for (l, layer) in spec.layers.iter().enumerate() {
            let (s, t) = (reference.spiked(l), quantized.spiked(l));
            let differing = (0..layer.neurons as u16).filter(|k| s.contains(k) != t.contains(k)).count();
            agreeing += layer.neurons - differing;
            total += layer.neurons;
        }
    }
    (agreeing as f64 / total as f64, worst)
}

#[test]
fn quantised_networks_follow_the_f32_network() {
    let spec = network(11);
    let (int16, int16_error) = agreement(&spec, Width::Int16);
    let (int8, int8_error) = agreement(&spec, Width::Int8);
    // int16 keeps ~15 significant bits of every weight (the first layer ~13): a spike
    // differs only where a voltage lies within a few units of its threshold.
    assert!(int16 >= 0.99, "int16 spike agreement {int16}");
    // int8 keeps 7: coarser, but still mostly the same spikes.
    assert!(int8 >= 0.9 && int8 <= int16, "int8 spike agreement {int8} (int16 {int16})");
    // Where the last layer fires the same spikes, an output differs only by its readout
    // weights' rounding: at most 16 spikes × half a unit of 2⁻¹⁴ (int16; int8 8 bits more).
    assert!(int16_error <= 16.0 * 0.5 / 16384.0, "int16 output difference {int16_error} (scaled)");
    assert!(int8_error <= 16.0 * 0.5 / 64.0, "int8 output difference {int8_error} (scaled)");
}

#[test]
fn scales_follow_the_documented_rules() {
    let spec = network(5);
    let fixed = quantize(&spec, Width::Int16).unwrap();
    assert_eq!(fixed.input_frac_bits, INPUT_FRAC_BITS);
    for (l, (q, f)) in fixed.layers.iter().zip(&spec.layers).enumerate() {
        // The layer's state unit, recovered from its thresholds: each is θ·2^F rounded.
        let unit = f64::from(q.threshold[0]) / f64::from(f.threshold[0]);
        let f_exp = unit.log2().round() as i32;
        for (tq, t) in q.threshold.iter().zip(&f.threshold) {
            assert_eq!(f64::from(*tq), (f64::from(*t) * 2f64.powi(f_exp)).round(), "layer {l}");
        }
        // Leaks in Q31.
        for (a, b) in q.current_leak.iter().zip(&f.current_leak) {
            assert!((f64::from(*a) / 2f64.powi(31) - f64::from(*b)).abs() < 1e-9);
        }
        // Every stored weight within its width, the largest near its top (fine scales) —
        // the first layer's limited instead by its product sum: Σ_j |w_q| ≤ 2¹⁵.
        let w = values(&q.input.by_source);
        let max = w.iter().map(|v| v.abs()).max().unwrap();
        assert!(max <= 32767 && max > 8000 || l == 0, "layer {l}: largest weight {max}");
        if l == 0 {
            let n = q.neurons;
            let row_sums = (0..n).map(|k| w.iter().skip(k).step_by(n).map(|v| v.abs()).sum::<i64>());
            assert!(row_sums.clone().all(|s| s <= 1 << 15) && row_sums.max().unwrap() > 1 << 14);
        }
        // The stored weight times its unit is the f32 weight, within half a unit.
        let e =
            if l == 0 { q.input.shift as i32 + f_exp - INPUT_FRAC_BITS as i32 } else { f_exp - q.input.shift as i32 };
        for (wq, wf) in w.iter().zip(&f.input_by_source) {
            assert!((*wq as f64 - f64::from(*wf) * 2f64.powi(e)).abs() <= 0.5, "layer {l}: {wq} vs {wf}");
        }
    }
    // int8 weights are 8 bits coarser than int16 ones or shifted into the same state unit.
    let int8 = quantize(&spec, Width::Int8).unwrap();
    let w8 = values(&int8.layers[1].input.by_source);
    assert!(w8.iter().all(|v| v.abs() <= 127) && w8.iter().any(|v| v.abs() > 60));
}

#[test]
fn networks_the_format_cannot_hold_are_refused_with_the_layer_named() {
    let mut ann = network(3);
    ann.kind = NeuronKind::Relu;
    assert!(quantize(&ann, Width::Int16).unwrap_err().to_string().contains("only spiking networks"));
    // A current that never decays has no bound at any scale.
    let mut held = network(3);
    held.layers[1].current_leak[4] = 1.0;
    let error = quantize(&held, Width::Int16).unwrap_err().to_string();
    assert!(error.starts_with("layer 1:") && error.contains("exceeds i32"), "{error}");
    // A threshold no i32 voltage of the layer's scale can reach.
    let mut unreachable = network(3);
    unreachable.layers[0].threshold[0] = 1e12;
    let error = quantize(&unreachable, Width::Int16).unwrap_err().to_string();
    assert!(error.starts_with("layer 0:"), "{error}");
    // Readout weights beyond what i16 holds at any fraction.
    let mut huge = network(3);
    huge.readout_by_source[2] = 1e6;
    let error = quantize(&huge, Width::Int16).unwrap_err().to_string();
    assert!(error.starts_with("readout:"), "{error}");
}
