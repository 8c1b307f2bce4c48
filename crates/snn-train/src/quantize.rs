//! Quantisation of an exported `f32` spiking network into the fixed-point format the
//! integer runtimes run ([`snn_infer::fixed`]: the formats and the step).
//!
//! The scales are powers of two, chosen per matrix and per layer:
//!
//! - Inputs: `G` = [`INPUT_FRAC_BITS`] fraction bits, so a scaled input saturates at
//!   ±16 (`c_x` maps the sensors' ranges to about ±1–4).
//! - Layer `l`'s state unit `2^-F_l` is the finest at which every spike-driven weight of the
//!   layer fits an `i16` (the exponent of its largest weight), then coarsened until the
//!   bound below holds. A first layer without spike-driven weights takes the unit of its
//!   input products.
//! - Each matrix is stored at the finest exponent `e ≤ F` its width allows (`|w|·2^e` within
//!   ±32767 or ±127); its shift is `F − e` (`i8` weights sit 8 bits coarser than the state
//!   and shift left). The first layer's input weights are further limited so that
//!   `Σ_j |w_q|·2¹⁵ ≤ 2³⁰` for every neuron (its `i32` product sum cannot overflow), and
//!   their right shift is `e + G − F`.
//! - The bound: per neuron, the largest current any input and spike pattern can build,
//!   `(P + 1) / (1 − α)` with `P` the sum of the magnitudes of every weight it receives (in
//!   state units), must stay within 2³⁰ — and so must its threshold. Then no projection or
//!   current leaves `i32` (the runtime adds them with wrapping arithmetic); voltages
//!   saturate.
//! - Leaks: `round(α·2³¹)`, at most `i32::MAX`. Thresholds: `round(θ·2^F)`.
//! - Readout: the finest exponent `R ≤ 30` at which its weights fit `i16`; `i8` weights
//!   shift left into it.
//!
//! A network these rules cannot fit (a scale out of the format's range) is refused with the
//! layer named.

use snn_infer::artifact::{
    FixedLayerSpec, FixedMatrixSpec, FixedNetworkSpec, MAX_FRAC_BITS, MAX_WEIGHT_SHIFT, NetworkSpec, NeuronKind,
    WeightsSpec,
};
use snn_infer::fixed::INPUT_LIMIT;

/// Fraction bits of a quantised input (inputs saturate at ±2¹⁵/2¹¹ = ±16, scaled units).
pub const INPUT_FRAC_BITS: u32 = 11;

/// Largest magnitude of any sum the runtime forms in `i32` (half its range: the rounding
/// add and the sum of a step's projections onto the leaked current stay inside).
const SUM_LIMIT: f64 = (1u64 << 30) as f64;

/// Weight width of a quantised network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Width {
    Int16,
    Int8,
}

impl Width {
    fn limit(self) -> f64 {
        match self {
            Width::Int16 => f64::from(i16::MAX),
            Width::Int8 => f64::from(i8::MAX),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Width::Int16 => "int16",
            Width::Int8 => "int8",
        }
    }
}

/// Why a network could not be quantised: the layer (or readout) and what overflowed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct QuantizeError {
    pub place: String,
    pub reason: String,
}

impl std::fmt::Display for QuantizeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.place, self.reason)
    }
}

fn refuse(place: &str, reason: impl Into<String>) -> QuantizeError {
    QuantizeError { place: place.to_owned(), reason: reason.into() }
}

/// The largest `e` with `max_abs·2^e ≤ limit` (`None` for an all-zero matrix).
fn exponent(values: &[f32], limit: f64) -> Option<i32> {
    let max_abs = values.iter().fold(0.0_f64, |m, v| m.max(f64::from(v.abs())));
    (max_abs > 0.0).then(|| (limit / max_abs).log2().floor() as i32)
}

fn scaled(value: f32, exponent: i32) -> f64 {
    f64::from(value) * 2f64.powi(exponent)
}

/// `values` at exponent `e` in `width` (round half away from zero: within the limit, since
/// `e` is at most the matrix's [`exponent`]).
fn weights(values: &[f32], e: i32, width: Width) -> WeightsSpec {
    let q = values.iter().map(|v| scaled(*v, e).round());
    match width {
        Width::Int16 => WeightsSpec::I16(q.map(|v| v as i16).collect()),
        Width::Int8 => WeightsSpec::I8(q.map(|v| v as i8).collect()),
    }
}

/// The magnitude `|w_q|` of weight `index`.
fn magnitude(w: &WeightsSpec, index: usize) -> f64 {
    match w {
        WeightsSpec::I16(v) => f64::from(v[index]).abs(),
        WeightsSpec::I8(v) => f64::from(v[index]).abs(),
    }
}

/// A spike-driven matrix into a layer of state exponent `f`: stored at the finest exponent
/// `≤ f` its width allows, shifted left by the rest.
fn spike_matrix(values: &[f32], f: i32, width: Width, place: &str) -> Result<FixedMatrixSpec, QuantizeError> {
    let e = exponent(values, width.limit()).map_or(f, |e| e.min(f));
    let shift = f - e;
    if shift as u32 > MAX_WEIGHT_SHIFT {
        return Err(refuse(place, format!("needs a weight shift of {shift} (at most {MAX_WEIGHT_SHIFT})")));
    }
    Ok(FixedMatrixSpec { by_source: weights(values, e, width), shift: shift as u32 })
}

/// Per target neuron, `Σ_j |w_q[j][k]| << shift` (a by-source matrix into `neurons`).
fn column_sums(matrix: &FixedMatrixSpec, neurons: usize) -> Vec<f64> {
    let mut sums = vec![0.0; neurons];
    let count = match &matrix.by_source {
        WeightsSpec::I16(v) => v.len(),
        WeightsSpec::I8(v) => v.len(),
    };
    for index in 0..count {
        sums[index % neurons] += magnitude(&matrix.by_source, index) * f64::from(1u32 << matrix.shift);
    }
    sums
}

fn q31(leak: f32) -> i32 {
    (f64::from(leak) * 2f64.powi(31)).round().clamp(0.0, f64::from(i32::MAX)) as i32
}

/// The exponent of a first layer's input weights: the finest the width allows with
/// `Σ_j |w_q|·2¹⁵ ≤ 2³⁰` for every neuron (its `i32` product sum cannot overflow); `None`
/// for all-zero weights.
fn first_layer_exponent(layer: &snn_infer::artifact::LayerSpec, width: Width) -> Option<i32> {
    let n = layer.neurons;
    let row_sum = (0..n)
        .map(|k| layer.input_by_source.iter().skip(k).step_by(n).map(|w| f64::from(w.abs())).sum::<f64>())
        .fold(0.0_f64, f64::max);
    let by_sum = (row_sum > 0.0).then(|| (SUM_LIMIT / (f64::from(INPUT_LIMIT) * row_sum)).log2().floor() as i32);
    Some(exponent(&layer.input_by_source, width.limit())?.min(by_sum?))
}

/// Quantises one layer at state exponent `f`; `None` when the bound fails at this `f`.
fn layer_at(
    layer: &snn_infer::artifact::LayerSpec,
    first: bool,
    f: i32,
    width: Width,
    place: &str,
) -> Result<Option<FixedLayerSpec>, QuantizeError> {
    let n = layer.neurons;
    let (input, input_sums) = if first {
        let e = first_layer_exponent(layer, width).unwrap_or(f - INPUT_FRAC_BITS as i32);
        let shift = e + INPUT_FRAC_BITS as i32 - f;
        if shift < 0 {
            // A state unit finer than the products': a coarser one serves.
            return Ok(None);
        }
        if shift > 31 {
            return Err(refuse(place, format!("input product shift {shift} beyond 31")));
        }
        let matrix = FixedMatrixSpec { by_source: weights(&layer.input_by_source, e, width), shift: shift as u32 };
        // The largest projection: every input at its limit, through the right shift.
        let unshifted = column_sums(&FixedMatrixSpec { shift: 0, ..matrix.clone() }, n);
        let sums = unshifted.iter().map(|s| (s * f64::from(INPUT_LIMIT) / 2f64.powi(shift)).ceil()).collect();
        (matrix, sums)
    } else {
        let matrix = spike_matrix(&layer.input_by_source, f, width, place)?;
        let sums = column_sums(&matrix, n);
        (matrix, sums)
    };
    let recurrent = layer.recurrent_by_source.as_ref().map(|r| spike_matrix(r, f, width, place)).transpose()?;
    let recurrent_sums = recurrent.as_ref().map_or_else(|| vec![0.0; n], |r| column_sums(r, n));
    let current_leak: Vec<i32> = layer.current_leak.iter().map(|a| q31(*a)).collect();
    let threshold_scaled: Vec<f64> = layer.threshold.iter().map(|t| scaled(*t, f).round()).collect();
    for k in 0..n {
        let alpha = f64::from(current_leak[k]) / 2f64.powi(31);
        let bound = (input_sums[k] + recurrent_sums[k] + 1.0) / (1.0 - alpha);
        if bound > SUM_LIMIT || threshold_scaled[k] > SUM_LIMIT {
            return Ok(None);
        }
    }
    Ok(Some(FixedLayerSpec {
        neurons: n,
        state_frac_bits: f,
        input,
        recurrent,
        current_leak,
        voltage_leak: layer.voltage_leak.iter().map(|b| q31(*b)).collect(),
        threshold: threshold_scaled.iter().map(|t| *t as i32).collect(),
    }))
}

/// The fixed-point network of a spiking `f32` network (module docs for the scales).
pub fn quantize(network: &NetworkSpec, width: Width) -> Result<FixedNetworkSpec, QuantizeError> {
    if network.kind != NeuronKind::Spiking {
        return Err(refuse("network", "only spiking networks are quantised (the ANN runtime is f32)"));
    }
    let mut layers = Vec::with_capacity(network.layers.len());
    for (l, layer) in network.layers.iter().enumerate() {
        let place = format!("layer {l}");
        let first = l == 0;
        // The finest state exponent the spike-driven weights allow at `i16`.
        let spike_driven = (!first)
            .then_some(layer.input_by_source.as_slice())
            .into_iter()
            .chain(layer.recurrent_by_source.as_deref());
        let finest = spike_driven.filter_map(|w| exponent(w, f64::from(i16::MAX))).min();
        let finest = match (finest, first) {
            (Some(f), _) => f,
            // A first layer without recurrence: its input products' unit.
            (None, true) => first_layer_exponent(layer, width).unwrap_or(0) + INPUT_FRAC_BITS as i32,
            (None, false) => 0,
        };
        // Coarsen until the current bound holds (at most 24 bits: beyond, the layer is not
        // worth running in fixed point).
        let mut quantized = None;
        for f in (finest - 24..=finest).rev() {
            if let Some(q) = layer_at(layer, first, f, width, &place)? {
                quantized = Some(q);
                break;
            }
        }
        let Some(q) = quantized else {
            return Err(refuse(
                &place,
                "its largest possible current or its threshold exceeds i32 at every scale within 24 bits of its \
                 weights' (a current leak too close to 1, or a threshold far beyond its weights?)",
            ));
        };
        layers.push(q);
    }
    let readout_frac = exponent(&network.readout_by_source, f64::from(i16::MAX))
        .unwrap_or(MAX_FRAC_BITS as i32)
        .min(MAX_FRAC_BITS as i32);
    if readout_frac < 0 {
        return Err(refuse("readout", "weights beyond ±32767 cannot be held in fixed point"));
    }
    let readout = spike_matrix(&network.readout_by_source, readout_frac, width, "readout")?;
    Ok(FixedNetworkSpec {
        input_channels: network.input_channels.clone(),
        output_channels: network.output_channels.clone(),
        input_scale: network.input_scale.clone(),
        output_scale: network.output_scale.clone(),
        input_frac_bits: INPUT_FRAC_BITS,
        readout_frac_bits: readout_frac as u32,
        layers,
        readout,
    })
}
