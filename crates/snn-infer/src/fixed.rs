//! The fixed-point spiking runtimes: the CUBA-LIF step in integers, for cores without an FPU
//! (the ESP32-C3's RV32IMC, where every `f32` operation is a soft-float call) and for a
//! smaller artifact (`i16` or `i8` weights).
//!
//! Number formats of a fixed-point network ([`NeuronKind::FixedSpiking`], written by
//! `snn-train export --quantize`):
//!
//! - An input `x` (physical) enters as `x_q = round(x·c_x·2^G)`, saturated to ±(2¹⁵ − 1):
//!   one `f32` multiply and conversion per input. With the one multiply and divide per
//!   output they are the step's only float operations; everything between is integer.
//! - Layer `l` holds its currents, voltages and thresholds as `i32` in its state unit
//!   `2^-F_l`.
//! - The first layer's input projection is `Σ_j w_q·x_q` in `i32`, shifted right by the
//!   matrix shift with rounding (half up) into the state unit.
//! - A spike-driven matrix (a deeper layer's input, a recurrent matrix, the readout) adds
//!   `w_q << shift` per spike of its source.
//! - Leaks are Q31: `leak(x, q) = round(x·q / 2³¹)` (half up).
//! - Per step, as in the `f32` runtimes: onto the already leaked current the projections
//!   are added; then `v ← sat(leak(v, β) + i)`, a spike where `v > θ`, `v ← 0` where it
//!   spiked, and `i ← leak(i, α)`.
//! - The readout sums `w_q << shift` over the last layer's spikes: the scaled output is
//!   `y_q · 2^-R`, the physical one that divided by `c_y`.
//!
//! The exporter proves, per neuron, that no projection sum and no current can leave `i32`
//! (the sum of the magnitudes of every weight a neuron can receive, over one minus its
//! current leak), so the projections add with wrapping arithmetic — which is exact where
//! nothing overflows, and associative, so the dense and event-driven runtimes agree bit for
//! bit whatever order they add in. A voltage has no such bound (a long run of inhibition):
//! it saturates. A network whose weights a runtime would read at another width, or an `f32`
//! network, is refused at construction.

use crate::artifact::{FixedMatrix, Layer, MAX_IO, Network, NeuronKind, Weights};
use crate::runtime::{LifArithmetic, Signals, lif_step, spiking_runtime};

/// Largest `|x_q|` of a quantised input.
pub const INPUT_LIMIT: i32 = i16::MAX as i32;

/// A stored fixed-point weight.
trait Weight: Copy {
    fn widen(self) -> i32;
}

impl Weight for i16 {
    #[inline(always)]
    fn widen(self) -> i32 {
        i32::from(self)
    }
}

impl Weight for i8 {
    #[inline(always)]
    fn widen(self) -> i32 {
        i32::from(self)
    }
}

/// `round(x / 2^shift)`, half up (`x` itself for shift 0).
///
/// ```rust
/// use snn_infer::fixed::shift_round;
///
/// assert_eq!(shift_round(160, 4), 10); // 160 / 16 exactly
/// assert_eq!(shift_round(5, 1), 3); // 2.5 rounds half up
/// assert_eq!(shift_round(-5, 1), -2); // −2.5 rounds half up, too
/// assert_eq!(shift_round(7, 0), 7);
/// ```
#[inline(always)]
pub fn shift_round(x: i32, shift: u32) -> i32 {
    if shift == 0 { x } else { x.wrapping_add(1 << (shift - 1)) >> shift }
}

/// `round(x·q / 2³¹)`, half up: a Q31 leak.
///
/// ```rust
/// use snn_infer::fixed::leak;
///
/// let half = 1 << 30; // 0.5 in Q31
/// assert_eq!(leak(16, half), 8);
/// assert_eq!(leak(5, half), 3); // 2.5 rounds half up
/// assert_eq!(leak(-5, half), -2);
/// ```
#[inline(always)]
pub fn leak(x: i32, q31: i32) -> i32 {
    ((i64::from(x) * i64::from(q31) + (1 << 30)) >> 31) as i32
}

/// `x_q` of a scaled input `x·c_x`: `round(x·c_x·2^frac_bits)` (half away from zero),
/// saturated to ±[`INPUT_LIMIT`]; NaN gives 0.
///
/// ```rust
/// use snn_infer::fixed::{quantize_input, INPUT_LIMIT};
///
/// // 0.6 with 4 fractional bits: round(9.6) = 10, in units of 2⁻⁴.
/// assert_eq!(quantize_input(0.6, 4), 10);
/// assert_eq!(quantize_input(-0.6, 4), -10);
/// assert_eq!(quantize_input(1e9, 4), INPUT_LIMIT);
/// assert_eq!(quantize_input(f32::NAN, 4), 0);
/// ```
#[inline(always)]
pub fn quantize_input(scaled: f32, frac_bits: u32) -> i32 {
    // Exact scaling by a power of two, then a correctly rounded `round` (adding ½ before
    // truncating would round 0.49999997 up); `as` saturates and maps NaN to 0.
    (libm::roundf(scaled * (1u32 << frac_bits) as f32) as i32).clamp(-INPUT_LIMIT, INPUT_LIMIT)
}

/// `acc[k] += shift_round(Σ_j x[j]·w[j][k], shift)`: the first layer's projection of the
/// quantised inputs (`by_source` is `[x.len()][acc.len()]`).
#[inline(always)]
fn add_input_projection<W: Weight>(acc: &mut [i32], x: &[i32], by_source: &[W], shift: u32) {
    let n = acc.len();
    if n == 0 {
        return;
    }
    let rows = by_source.chunks_exact(n);
    let (blocks, tail) = acc.as_chunks_mut::<4>();
    for (b, a) in blocks.iter_mut().enumerate() {
        let mut sum = [0i32; 4];
        for (row, xj) in rows.clone().zip(x) {
            if let Some(w) = row.as_chunks::<4>().0.get(b) {
                for i in 0..4 {
                    sum[i] = sum[i].wrapping_add(xj.wrapping_mul(w[i].widen()));
                }
            }
        }
        for i in 0..4 {
            a[i] = a[i].wrapping_add(shift_round(sum[i], shift));
        }
    }
    let first = 4 * blocks.len();
    for (k, a) in tail.iter_mut().enumerate() {
        let mut sum = 0i32;
        for (row, xj) in rows.clone().zip(x) {
            if let Some(w) = row.get(first + k) {
                sum = sum.wrapping_add(xj.wrapping_mul(w.widen()));
            }
        }
        *a = a.wrapping_add(shift_round(sum, shift));
    }
}

/// `acc += row << shift` for every listed source (event-driven).
#[inline(always)]
fn add_rows_listed<W: Weight>(acc: &mut [i32], active: &[u16], by_source: &[W], shift: u32) {
    let n = acc.len();
    let row = |j: u16| by_source.get(j as usize * n..(j as usize + 1) * n);
    let (groups, rest) = active.as_chunks::<4>();
    for g in groups {
        if let (Some(r0), Some(r1), Some(r2), Some(r3)) = (row(g[0]), row(g[1]), row(g[2]), row(g[3])) {
            for ((((a, w0), w1), w2), w3) in acc.iter_mut().zip(r0).zip(r1).zip(r2).zip(r3) {
                let sum = w0.widen() + w1.widen() + w2.widen() + w3.widen();
                *a = a.wrapping_add(sum << shift);
            }
        }
    }
    for &j in rest {
        if let Some(r) = row(j) {
            for (a, w) in acc.iter_mut().zip(r) {
                *a = a.wrapping_add(w.widen() << shift);
            }
        }
    }
}

/// `acc += (row & mask) << shift` for every source, its mask 0 or −1 (dense).
#[inline(always)]
fn add_rows_masked<W: Weight>(acc: &mut [i32], masks: &[i32], by_source: &[W], shift: u32) {
    let n = acc.len();
    if n == 0 {
        return;
    }
    let mut rows = by_source.chunks_exact(n);
    let (groups, rest) = masks.as_chunks::<4>();
    for m in groups {
        let (Some(r0), Some(r1), Some(r2), Some(r3)) = (rows.next(), rows.next(), rows.next(), rows.next()) else {
            return;
        };
        for ((((a, w0), w1), w2), w3) in acc.iter_mut().zip(r0).zip(r1).zip(r2).zip(r3) {
            let sum = (w0.widen() & m[0]) + (w1.widen() & m[1]) + (w2.widen() & m[2]) + (w3.widen() & m[3]);
            *a = a.wrapping_add(sum << shift);
        }
    }
    for (m, r) in rest.iter().zip(rows) {
        for (a, w) in acc.iter_mut().zip(r) {
            *a = a.wrapping_add((w.widen() & m) << shift);
        }
    }
}

/// The fixed-point format (module docs), for [`lif_step`].
pub(crate) struct Fixed;

impl LifArithmetic for Fixed {
    type Value = i32;
    type Input = i32;
    const NO_INPUT: i32 = 0;
    type Matrix<'a> = FixedMatrix<'a>;

    fn prepare(network: &Network<'_>, input: &Signals, prepared: &mut [i32]) {
        for ((q, x), c) in prepared.iter_mut().zip(input).zip(network.input_scale) {
            *q = quantize_input(x * c, network.fixed.input_frac_bits);
        }
    }

    #[inline(always)]
    fn add_input(layer: &Layer<'_>, acc: &mut [i32], x: &[i32]) {
        let input = &layer.fixed.input;
        match input.by_source {
            Weights::I16(w) => add_input_projection(acc, x, w, input.shift),
            Weights::I8(w) => add_input_projection(acc, x, w, input.shift),
        }
    }

    fn input_matrix<'a>(layer: &Layer<'a>) -> FixedMatrix<'a> {
        layer.fixed.input
    }

    fn recurrent_matrix<'a>(layer: &Layer<'a>) -> Option<FixedMatrix<'a>> {
        layer.fixed.recurrent
    }

    #[inline(always)]
    fn add_spike_rows<const EVENT: bool>(acc: &mut [i32], active: &[u16], masks: &[i32], matrix: FixedMatrix<'_>) {
        match (matrix.by_source, EVENT) {
            (Weights::I16(w), true) => add_rows_listed(acc, active, w, matrix.shift),
            (Weights::I8(w), true) => add_rows_listed(acc, active, w, matrix.shift),
            (Weights::I16(w), false) => add_rows_masked(acc, masks, w, matrix.shift),
            (Weights::I8(w), false) => add_rows_masked(acc, masks, w, matrix.shift),
        }
    }

    /// The LIF update of one layer once this step's projections are added to `current` (see
    /// the module docs); returns its spike count.
    #[inline(always)]
    fn fire<const EVENT: bool>(
        layer: &Layer<'_>,
        current: &mut [i32],
        voltage: &mut [i32],
        masks: &mut [i32],
        active: &mut [u16],
    ) -> usize {
        let layer = &layer.fixed;
        let mut count = 0;
        let constants = layer.current_leak.iter().zip(layer.voltage_leak).zip(layer.threshold);
        let state = current.iter_mut().zip(voltage.iter_mut()).zip(masks.iter_mut());
        for (k, (((i, v), s), ((alpha, beta), theta))) in state.zip(constants).enumerate() {
            let potential = leak(*v, *beta).saturating_add(*i);
            let spike = potential > *theta;
            *v = if spike { 0 } else { potential };
            if !EVENT {
                *s = -i32::from(spike);
            }
            *i = leak(*i, *alpha);
            if spike {
                if let Some(slot) = active.get_mut(count) {
                    *slot = k as u16;
                }
                count += 1;
            }
        }
        count
    }

    #[inline(always)]
    fn readout<const EVENT: bool>(network: &Network<'_>, active: &[u16], masks: &[i32], output: &mut Signals) {
        let mut sums = [0i32; MAX_IO];
        let y_q = &mut sums[..network.outputs()];
        Self::add_spike_rows::<EVENT>(y_q, active, masks, network.fixed.readout);
        let unit = 1.0 / (1u64 << network.fixed.readout_frac_bits) as f32;
        for ((y, q), c) in output.iter_mut().zip(y_q.iter()).zip(network.output_scale) {
            *y = *q as f32 * unit / c;
        }
    }
}

spiking_runtime!(
    /// The dense fixed-point SNN runtime: every weight every step, masked by its spike.
    FixedDenseSnn,
    NeuronKind::FixedSpiking,
    i32,
    lif_step::<Fixed, false, S>
);

spiking_runtime!(
    /// The event-driven fixed-point SNN runtime: spike-driven projections add only the
    /// weight rows of the neurons that spiked.
    FixedEventSnn,
    NeuronKind::FixedSpiking,
    i32,
    lif_step::<Fixed, true, S>
);

#[cfg(test)]
mod tests {
    use alloc::vec;
    use alloc::vec::Vec;

    use super::*;
    use crate::artifact::{
        ArtifactBuf, ArtifactError, FixedLayerSpec, FixedMatrixSpec, FixedNetworkSpec, WeightsSpec, build,
    };
    use crate::channel::Channel;
    use crate::onboard::tests::airpulse;
    use crate::runtime::{DenseSnn, LifArrays, LifStorage, LifVecs, NetworkRuntime};

    const HALF_Q31: i32 = 1 << 30;

    fn matrix(values: &[i16], shift: u32) -> FixedMatrixSpec {
        FixedMatrixSpec { by_source: WeightsSpec::I16(values.to_vec()), shift }
    }

    /// The runtime tests' tiny network (`runtime::tests::tiny`) in fixed point: state unit
    /// 2⁻⁴ (θ = 1.0 is 16), inputs with G = 4, W = [1, 0.5] as 16, 8 (units 2⁻⁴, so the
    /// product 2⁻⁸ shifts right by 4), R: 0.8 → 13, α = β = 0.5, readout 1 and 3 (R = 0).
    fn tiny() -> FixedNetworkSpec {
        FixedNetworkSpec {
            input_channels: vec![Channel::GyroX],
            output_channels: vec![Channel::Roll],
            input_scale: vec![0.5],
            output_scale: vec![2.0],
            input_frac_bits: 4,
            readout_frac_bits: 0,
            layers: vec![FixedLayerSpec {
                neurons: 2,
                state_frac_bits: 4,
                input: matrix(&[16, 8], 4),
                recurrent: Some(matrix(&[0, 13, 0, 0], 0)),
                current_leak: vec![HALF_Q31; 2],
                voltage_leak: vec![HALF_Q31; 2],
                threshold: vec![16, 16],
            }],
            readout: matrix(&[1, 3], 0),
        }
    }

    fn signals(values: &[f32]) -> Signals {
        let mut signals = [0.0; MAX_IO];
        signals[..values.len()].copy_from_slice(values);
        signals
    }

    #[test]
    fn arithmetic_by_hand() {
        assert_eq!((shift_round(10 * 16, 4), shift_round(5, 1), shift_round(-5, 1), shift_round(7, 0)), (10, 3, -2, 7));
        assert_eq!(
            (leak(5, HALF_Q31), leak(-5, HALF_Q31), leak(15, HALF_Q31), leak(i32::MAX, i32::MAX)),
            (3, -2, 8, i32::MAX - 1)
        );
        assert_eq!(
            (quantize_input(0.6, 4), quantize_input(-0.6, 4), quantize_input(1e9, 4), quantize_input(f32::NAN, 4)),
            (10, -10, INPUT_LIMIT, 0)
        );
        // Just below one half rounds down (an add-½-and-truncate would round it up).
        assert_eq!((quantize_input(0.49999997 / 16.0, 4), quantize_input(0.5 / 16.0, 4)), (0, 1));
    }

    #[test]
    fn fixed_runtimes_hand_computed() {
        let buffer = ArtifactBuf::new(&build(&airpulse(), &[tiny()]));
        let network = buffer.parse().unwrap().estimator().unwrap();
        let mut dense = FixedDenseSnn::new(network, LifArrays::<2, i32>::new()).unwrap();
        let mut event = FixedEventSnn::new(network, LifArrays::<2, i32>::new()).unwrap();
        // x_q = round(1.2·0.5·16) = 10: neuron 0 gets 10, neuron 1 gets 5 per step.
        // Step 1: i0 = 10, v0 = 10; i1 = 5, v1 = 5; leaked i = 5, 3.
        // Step 2: i0 = 15, v0 = 5 + 15 = 20 > 16 → spike; i1 = 3 + 5 = 8, v1 = 3 + 8 = 11;
        //         leaked i = 8, 4. Output (1·s0) / 2 = 0.5.
        // Step 3: i0 = 18, v0 = 18 → spike; i1 = 4 + 5 + 13 = 22, v1 = 6 + 22 = 28 → spike;
        //         leaked i = 9, 11. Output (1 + 3) / 2 = 2.
        for want in [0.0, 0.5, 2.0] {
            let (mut a, mut b) = ([0.0_f32; MAX_IO], [0.0_f32; MAX_IO]);
            dense.step(&signals(&[1.2]), &mut a);
            event.step(&signals(&[1.2]), &mut b);
            assert_eq!(a, b);
            assert_eq!(a[0], want);
        }
        assert_eq!(event.storage().state(), (&[9, 11][..], &[0, 0][..]));
        assert_eq!(dense.storage().state(), event.storage().state());
        assert_eq!((event.activity(0), dense.activity(0)), (2, 2));
        // At the threshold exactly, no spike: x = 2 gives x_q = 16, so neuron 0's first
        // potential is 16 = θ; it fires a step later (8 + 8 + 16 = 32).
        for runtime in [&mut dense as &mut dyn NetworkRuntime, &mut event] {
            runtime.reset();
            let mut y = [0.0_f32; MAX_IO];
            runtime.step(&signals(&[2.0]), &mut y);
            assert_eq!(runtime.spiked(0), &[] as &[u16]);
            runtime.step(&signals(&[2.0]), &mut y);
            assert_eq!(runtime.spiked(0), &[0]);
        }
        assert_eq!(event.storage().state().1, dense.storage().state().1);
    }

    #[test]
    fn kinds_and_sizes_are_checked_at_construction() {
        let buffer = ArtifactBuf::new(&build(&airpulse(), &[tiny()]));
        let network = buffer.parse().unwrap().estimator().unwrap();
        assert_eq!(network.kind, NeuronKind::FixedSpiking);
        assert!(DenseSnn::new(network, LifArrays::<2>::new()).is_err(), "a fixed-point network is not f32");
        assert_eq!(
            FixedEventSnn::new(network, LifVecs::<i32>::new(3)).err(),
            Some(ArtifactError::SizeMismatch { expected: 3, found: 2 })
        );
        let f32_buffer = ArtifactBuf::new(&build(&airpulse(), &[crate::runtime::tests::tiny(NeuronKind::Spiking)]));
        let f32_network = f32_buffer.parse().unwrap().estimator().unwrap();
        assert!(FixedEventSnn::new(f32_network, LifArrays::<2, i32>::new()).is_err(), "an f32 network is not fixed");
    }

    #[test]
    fn round_trip_and_bad_fields() {
        let mut spec = tiny();
        spec.layers[0].input = FixedMatrixSpec { by_source: WeightsSpec::I8(vec![16, 8]), shift: 4 };
        spec.layers[0].recurrent = Some(FixedMatrixSpec { by_source: WeightsSpec::I8(vec![0, 13, 0, -3]), shift: 2 });
        spec.readout = FixedMatrixSpec { by_source: WeightsSpec::I8(vec![1, 3]), shift: 0 };
        let bytes = build(&airpulse(), &[spec.clone()]);
        let buffer = ArtifactBuf::new(&bytes);
        let network = buffer.parse().unwrap().estimator().unwrap();
        assert_eq!(FixedNetworkSpec::of(&network), Some(spec.clone()));
        assert_eq!(network.fixed.weight_bits, 8);
        // A section's words: header 4, channels 2, shapes 2, format 4, scales 2, shifts and
        // state fraction bits 3, then the packed input weights.
        let words: Vec<u32> = bytemuck::cast_slice(buffer.bytes()).to_vec();
        let section = words[6] as usize;
        let reseal = |mut w: Vec<u32>| {
            let last = w.len() - 1;
            w[last] = crate::artifact::checksum(bytemuck::cast_slice(&w[..last]));
            ArtifactBuf::new(bytemuck::cast_slice(&w))
        };
        let mut bits = words.clone();
        bits[section + 8] = 12;
        assert_eq!(reseal(bits).parse().err(), Some(ArtifactError::Malformed("weight bits")));
        let mut shift = words.clone();
        shift[section + 15] = 17; // the recurrent shift
        assert_eq!(reseal(shift).parse().err(), Some(ArtifactError::Malformed("recurrent weights")));
        let mut unit = words.clone();
        unit[section + 16] = 100;
        assert_eq!(reseal(unit).parse().err(), Some(ArtifactError::Malformed("state fraction bits")));
        let mut padding = words.clone();
        padding[section + 17] |= 0xFF00_0000; // past the two int8 input weights
        assert_eq!(reseal(padding).parse().err(), Some(ArtifactError::Malformed("input weights")));
        let mut leak = words.clone();
        leak[section + 19] = (-1i32) as u32; // the first current leak
        assert_eq!(reseal(leak).parse().err(), Some(ArtifactError::Malformed("current leak")));
    }

    /// A pseudo-random two-layer fixed-point network (the second layer recurrent).
    fn random_network(seed: u32, int8: bool) -> FixedNetworkSpec {
        let mut state = seed;
        let mut next = move |range: i32| {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            (state % (2 * range as u32 + 1)) as i32 - range
        };
        let mut weights = |count: usize, range: i32, bias: i32| -> WeightsSpec {
            let values = (0..count).map(|_| next(range) + bias);
            if int8 {
                WeightsSpec::I8(values.map(|v| v.clamp(-127, 127) as i8).collect())
            } else {
                WeightsSpec::I16(values.map(|v| v as i16).collect())
            }
        };
        let (w_range, shift) = if int8 { (100, 6) } else { (6000, 0) };
        let first_input = weights(3 * 12, w_range, w_range / 8);
        let second_input = weights(12 * 9, w_range, w_range / 8);
        let second_recurrent = weights(9 * 9, w_range / 2, 0);
        let readout = weights(9 * 2, w_range, 0);
        let constants = |n: usize, q: i32| vec![q; n];
        FixedNetworkSpec {
            input_channels: vec![Channel::GyroX, Channel::GyroY, Channel::GyroZ],
            output_channels: vec![Channel::Roll, Channel::Pitch],
            input_scale: vec![1.0, 0.5, 2.0],
            output_scale: vec![0.25, 4.0],
            input_frac_bits: 12,
            readout_frac_bits: 13,
            layers: vec![
                FixedLayerSpec {
                    neurons: 12,
                    state_frac_bits: 13,
                    input: FixedMatrixSpec { by_source: first_input, shift: 12 - shift },
                    recurrent: None,
                    current_leak: constants(12, 0x7000_0000),
                    voltage_leak: constants(12, 0x7400_0000),
                    threshold: constants(12, 8192),
                },
                FixedLayerSpec {
                    neurons: 9,
                    state_frac_bits: 13,
                    input: FixedMatrixSpec { by_source: second_input, shift },
                    recurrent: Some(FixedMatrixSpec { by_source: second_recurrent, shift }),
                    current_leak: constants(9, 0x6C00_0000),
                    voltage_leak: constants(9, 0x7800_0000),
                    threshold: constants(9, 8192),
                },
            ],
            readout: FixedMatrixSpec { by_source: readout, shift },
        }
    }

    #[test]
    fn dense_and_event_driven_agree_exactly() {
        for (seed, int8) in [(1, false), (7, true), (99, false)] {
            let buffer = ArtifactBuf::new(&build(&airpulse(), &[random_network(seed, int8)]));
            let network = buffer.parse().unwrap().estimator().unwrap();
            let mut dense = FixedDenseSnn::new(network, LifVecs::<i32>::new(21)).unwrap();
            let mut event = FixedEventSnn::new(network, LifArrays::<21, i32>::new()).unwrap();
            let mut spikes = [0; 2];
            for t in 0..500 {
                let phase = t as f32 * 0.1;
                let input = signals(&[libm::sinf(phase) * 1.5 + 0.5, libm::cosf(phase * 0.7), 0.3]);
                let (mut a, mut b) = ([0.0_f32; MAX_IO], [0.0_f32; MAX_IO]);
                dense.step(&input, &mut a);
                event.step(&input, &mut b);
                assert_eq!(a, b, "seed {seed} step {t}");
                assert_eq!(dense.storage().state(), event.storage().state(), "seed {seed} step {t}");
                spikes[0] += event.activity(0);
                spikes[1] += event.activity(1);
            }
            assert!(spikes.iter().all(|s| *s > 100), "seed {seed}: both layers must spike ({spikes:?})");
            // A fresh runtime of either kind given this state goes on exactly as this one.
            let (current, voltage) = event.storage().state();
            let spiked = [event.spiked(0), event.spiked(1)];
            let mut dense_twin = FixedDenseSnn::new(network, LifVecs::<i32>::new(21)).unwrap();
            let mut event_twin = FixedEventSnn::new(network, LifVecs::<i32>::new(21)).unwrap();
            dense_twin.load_state(current, voltage, &spiked);
            event_twin.load_state(current, voltage, &spiked);
            for t in 0..50 {
                let input = signals(&[libm::sinf(t as f32), 0.4, -0.2]);
                let (mut a, mut b, mut c) = ([0.0_f32; MAX_IO], [0.0_f32; MAX_IO], [0.0_f32; MAX_IO]);
                event.step(&input, &mut a);
                dense_twin.step(&input, &mut b);
                event_twin.step(&input, &mut c);
                assert_eq!((a, a), (b, c), "seed {seed} step {t} after loading the state");
                assert_eq!(event.storage().state(), event_twin.storage().state());
                assert_eq!(event.storage().state(), dense_twin.storage().state());
            }
        }
    }
}
