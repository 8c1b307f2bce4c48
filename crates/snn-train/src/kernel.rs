//! The fused layers: projection and time loop, forward and backward, in plain Rust.
//!
//! Burn's autodiff graph costs microseconds per op, and a layer at T = 2500 has tens of
//! thousands of ops per sequence; worse, slicing a tracked tensor per step makes the backward
//! quadratic in T. So each recurrent layer — its input projection for all steps at once, then
//! its time loop — runs here on contiguous `f32` buffers, forward and BPTT, and
//! [`crate::fused`] wraps it as one autodiff operation. Projections of spike trains are
//! event-driven: only the weights of inputs that spiked are added (and, in the backward, only
//! their weight gradients accumulated); the recurrent projection of the layer's own spikes
//! likewise. Dense products go through [`crate::simd::gemm`], except the LIF layers' forward
//! projections: they are added step by step onto the leaked current with
//! [`crate::simd::gemm_unfused`], the very operations, in the very order, of snn-infer's
//! runtimes, so that an exported network reproduces its training trace bit for bit.
//!
//! The kernels are compiled for each [`crate::simd::Simd`] level and run the process's
//! level; with the deterministic products (the default, see [`crate::simd`]) every level
//! gives the same bits.
//!
//! Layout is batch-major, `[batch, steps, features]`, so that batch elements — independent
//! through time — run in parallel on fixed chunks stepped in lockstep; partial gradients are
//! summed in chunk order, so results do not depend on the number of threads.
//!
//! CUBA-LIF, as the reference code implements it (the fresh current enters the voltage):
//! `i[t] = a_i·i[t−1] + W·u[t] + R·s[t−1]`, `v[t] = a_v·v[t−1]·(1 − s[t−1]) + i[t]`,
//! `s[t] = [v[t] > θ]`, with the arctan surrogate `∂s/∂v ≈ 1 / (1 + κ(v − θ)²)` in the
//! backward pass, through the surrogate, the hard reset and the recurrence.

use rayon::prelude::*;

use crate::simd::{clones, gemm, gemm_sum_outer, gemm_unfused};

/// Batch elements per parallel task, stepped through time in lockstep so that the per-step
/// recurrent products are small matrix products. Fixed, for determinism.
const BATCH_CHUNK: usize = 16;

/// Shape of one layer's sequences: batch, steps, the layer's inputs and neurons.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    pub batch: usize,
    pub steps: usize,
    pub inputs: usize,
    pub neurons: usize,
}

impl Dims {
    /// Elements of a `[batch, steps, neurons]` buffer.
    pub fn len(&self) -> usize {
        self.batch * self.steps * self.neurons
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Elements of the `[batch, steps, inputs]` input.
    pub fn input_len(&self) -> usize {
        self.batch * self.steps * self.inputs
    }
}

/// `len` copies of `value`, written by the worker threads: a layer's buffers are tens of MB
/// each, and filling them on the calling thread alone would serialise a share of every step.
pub fn filled(len: usize, value: f32) -> Vec<f32> {
    let mut buffer = Vec::with_capacity(len);
    buffer.spare_capacity_mut()[..len]
        .par_chunks_mut(1 << 16)
        .for_each(|chunk| chunk.fill(std::mem::MaybeUninit::new(value)));
    // SAFETY: the first `len` elements were all written just above.
    unsafe { buffer.set_len(len) };
    buffer
}

/// `len` zeros, as [`filled`].
pub fn zeroed(len: usize) -> Vec<f32> {
    filled(len, 0.0)
}

/// `[rows, cols]` → `[cols, rows]`.
pub fn transpose(matrix: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut out = vec![0.0; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            out[c * rows + r] = matrix[r * cols + c];
        }
    }
    out
}

fn add(total: &mut [f32], part: &[f32]) {
    for (t, p) in total.iter_mut().zip(part) {
        *t += p;
    }
}

/// How a layer's input reaches it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputKind {
    /// Real-valued signals: a dense projection.
    Dense,
    /// Spike trains (0/1): the projection adds the weight columns of inputs that spiked.
    Spikes,
}

/// Spike density above which a dense product beats adding weight rows one spike at a time
/// (measured on this 2-core machine: the gemm runs ~8× more flops per cycle than the adds).
const EVENT_DRIVEN_MAX_DENSITY: f32 = 0.12;

/// Calls `f(j)` for every `j` where `row[j] ≠ 0`, `j` ascending (the order of the dense
/// products' terms). A word of flags per 32 entries, built branch-free so that it
/// vectorises, then its set bits: a sparse row costs a few compares per 32 entries.
#[inline(always)]
fn for_each_spike(row: &[f32], mut f: impl FnMut(usize)) {
    for (c, chunk) in row.chunks(32).enumerate() {
        let mut flags = chunk.iter().enumerate().fold(0_u32, |flags, (b, s)| flags | (u32::from(*s != 0.0) << b));
        while flags != 0 {
            f(32 * c + flags.trailing_zeros() as usize);
            flags &= flags - 1;
        }
    }
}

/// Steps ahead that the backward pass asks for its trace rows. It walks each of its
/// sequences' rows backwards in lockstep — four traces of 16 sequences, more streams than a
/// CPU's prefetcher follows — so it names them itself (measured: −7% per training step).
const PREFETCH_STEPS: usize = 4;

/// Asks the CPU to bring `data` into its caches (a hint: no effect on any result).
#[inline(always)]
fn prefetch(data: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    for line in data.chunks(16) {
        // SAFETY: a prefetch reads nothing and cannot fault; the address is inside `data`.
        unsafe {
            std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(line.as_ptr().cast());
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = data;
}

/// Whether the rows of `u` are sparse enough for event-driven products.
fn event_driven(kind: InputKind, u: &[f32]) -> bool {
    kind == InputKind::Spikes && {
        let active = u.iter().filter(|v| **v != 0.0).count();
        (active as f32) <= EVENT_DRIVEN_MAX_DENSITY * u.len() as f32
    }
}

/// `i ← i + W·u` for every row of `u: [rows, inputs]` and `i: [rows, neurons]`, with
/// `w_by_input` = `Wᵀ`, `[inputs, neurons]`: each input's term added to `i` in turn, inputs
/// ascending, a multiply then an add, each rounded — as snn-infer's runtimes add it onto
/// the leaked current. For spike trains, adding the rows of the inputs that spiked (the
/// event-driven products) gives the same bits: a 0/1 product is exact.
// Inlined, so that it compiles at its caller's instruction set (the kernels' clones).
#[inline(always)]
fn add_projection(
    event: bool,
    rows: usize,
    inputs: usize,
    neurons: usize,
    u: &[f32],
    w_by_input: &[f32],
    i: &mut [f32],
) {
    if !event {
        return gemm_unfused(rows, inputs, neurons, u, w_by_input, i);
    }
    for r in 0..rows {
        let row = &mut i[r * neurons..(r + 1) * neurons];
        for_each_spike(&u[r * inputs..(r + 1) * inputs], |j| add(row, &w_by_input[j * neurons..(j + 1) * neurons]));
    }
}

/// `dW += δᵀ·u` over rows (`d_w: [neurons, inputs]`), event-driven for spike inputs.
#[inline(always)]
fn project_weight_gradient(
    kind: InputKind,
    rows: usize,
    inputs: usize,
    neurons: usize,
    delta: &[f32],
    u: &[f32],
    d_w_by_input: &mut [f32],
) {
    match event_driven(kind, &u[..rows * inputs]) {
        // dWᵀ[j, k] += Σ_r u[r, j]·δ[r, k]
        false => gemm_sum_outer(rows, inputs, neurons, u, delta, d_w_by_input),
        true => {
            for r in 0..rows {
                let d = &delta[r * neurons..(r + 1) * neurons];
                for_each_spike(&u[r * inputs..(r + 1) * inputs], |j| {
                    add(&mut d_w_by_input[j * neurons..(j + 1) * neurons], d)
                });
            }
        }
    }
}

/// A LIF layer's weights and per-neuron constants (leaks and threshold already through their
/// sigmoid / relu).
#[derive(Debug, Clone, Copy)]
pub struct LifParams<'a> {
    /// `W`, `[neurons, inputs]` row-major.
    pub input_weight: &'a [f32],
    pub input_kind: InputKind,
    /// `a_i`, `[neurons]`.
    pub current_leak: &'a [f32],
    /// `a_v`, `[neurons]`.
    pub voltage_leak: &'a [f32],
    /// `θ`, `[neurons]`.
    pub threshold: &'a [f32],
    /// `R`, `[post, pre]` row-major, or `None` for a feed-forward layer.
    pub recurrent: Option<&'a [f32]>,
    /// Surrogate sharpness κ.
    pub surrogate_slope: f32,
}

/// What the forward pass keeps for the backward pass, `[batch, steps, neurons]` each.
#[derive(Debug, Clone, PartialEq)]
pub struct LifTrace {
    pub spikes: Vec<f32>,
    pub voltage: Vec<f32>,
    pub current: Vec<f32>,
}

impl LifTrace {
    pub fn view(&self) -> TraceView<'_> {
        TraceView { spikes: &self.spikes, voltage: &self.voltage, current: &self.current }
    }
}

/// A trace as the backward pass reads it, wherever its buffers live (the spikes, say, in
/// the layer's output tensor).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceView<'a> {
    pub spikes: &'a [f32],
    pub voltage: &'a [f32],
    pub current: &'a [f32],
}

/// Gradients of a LIF layer's inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct LifGrads {
    /// Of the layer's input, `[batch, steps, inputs]`.
    pub input: Vec<f32>,
    /// `[neurons, inputs]`.
    pub input_weight: Vec<f32>,
    /// `[post, pre]`, when the layer is recurrent.
    pub recurrent: Option<Vec<f32>>,
    pub current_leak: Vec<f32>,
    pub voltage_leak: Vec<f32>,
    pub threshold: Vec<f32>,
}

clones! {
/// Runs the layer over its `input` (`[batch, steps, inputs]`).
pub fn lif_forward(dims: Dims, input: &[f32], params: &LifParams) -> LifTrace {
    assert_eq!(input.len(), dims.input_len(), "input shape");
    let (n, m) = (dims.neurons, dims.inputs);
    let w_by_input = transpose(params.input_weight, n, m);
    // Column j of R (the weights from presynaptic neuron j) as a contiguous row.
    let r_by_source = params.recurrent.map(|r| transpose(r, n, n));
    let mut trace =
        LifTrace { spikes: zeroed(dims.len()), voltage: zeroed(dims.len()), current: zeroed(dims.len()) };
    let (chunk, input_chunk) = (BATCH_CHUNK * dims.steps * n, BATCH_CHUNK * dims.steps * m);
    trace
        .spikes
        .par_chunks_mut(chunk)
        .zip(trace.voltage.par_chunks_mut(chunk))
        .zip(trace.current.par_chunks_mut(chunk))
        .zip(input.par_chunks(input_chunk))
        .for_each(|(((spikes, voltage), current), input)| {
            let sequences = input.len() / (dims.steps * m);
            let event = event_driven(params.input_kind, input);
            // This step's input of every sequence, for one product per step.
            let mut u = vec![0.0_f32; sequences * m];
            let mut i = vec![0.0_f32; sequences * n];
            let mut v = vec![0.0_f32; sequences * n];
            let mut s = vec![0.0_f32; sequences * n];
            let mut active: Vec<Vec<usize>> = vec![Vec::with_capacity(n); sequences];
            let (a_i, a_v, theta) = (&params.current_leak[..n], &params.voltage_leak[..n], &params.threshold[..n]);
            for t in 0..dims.steps {
                // The operations and their order are the onboard runtimes': the leaked current,
                // then the input terms added to it one by one, then the recurrent rows.
                for (b, i) in i.chunks_exact_mut(n).enumerate() {
                    for (ik, a) in i.iter_mut().zip(a_i) {
                        *ik *= a;
                    }
                    u[b * m..(b + 1) * m].copy_from_slice(&input[(b * dims.steps + t) * m..][..m]);
                }
                add_projection(event, sequences, m, n, &u, &w_by_input, &mut i);
                for (b, active) in active.iter_mut().enumerate() {
                    let row = (b * dims.steps + t) * n;
                    let (i, v, s) =
                        (&mut i[b * n..(b + 1) * n], &mut v[b * n..(b + 1) * n], &mut s[b * n..(b + 1) * n]);
                    if let Some(r_by_source) = &r_by_source {
                        for &j in active.iter() {
                            add(i, &r_by_source[j * n..(j + 1) * n]);
                        }
                    }
                    // Branch-free, so that it vectorises.
                    for k in 0..n {
                        v[k] = a_v[k] * v[k] * (1.0 - s[k]) + i[k];
                        s[k] = if v[k] > theta[k] { 1.0 } else { 0.0 };
                    }
                    if r_by_source.is_some() {
                        active.clear();
                        for_each_spike(s, |k| active.push(k));
                    }
                    spikes[row..row + n].copy_from_slice(s);
                    voltage[row..row + n].copy_from_slice(v);
                    current[row..row + n].copy_from_slice(i);
                }
            }
        });
    trace
}
}

clones! {
/// BPTT of [`lif_forward`], given the layer input and the gradient of the loss with respect
/// to the spikes. The input's own gradient is computed only when `input_gradient` is set
/// (a network's first layer does not need it).
pub fn lif_backward(
    dims: Dims,
    input: &[f32],
    grad_spikes: &[f32],
    params: &LifParams,
    trace: TraceView<'_>,
    input_gradient: bool,
) -> LifGrads {
    assert_eq!(grad_spikes.len(), dims.len(), "gradient shape");
    let (n, m) = (dims.neurons, dims.inputs);
    let (chunk, input_chunk) = (BATCH_CHUNK * dims.steps * n, BATCH_CHUNK * dims.steps * m);
    let mut grad_input = zeroed(if input_gradient { dims.input_len() } else { 0 });
    // Without an input gradient there is nothing to write: one empty slice per chunk.
    let outputs: Vec<&mut [f32]> = if input_gradient {
        grad_input.chunks_mut(input_chunk).collect()
    } else {
        (0..dims.batch.div_ceil(BATCH_CHUNK)).map(|_| <&mut [f32]>::default()).collect()
    };
    let partials: Vec<[Vec<f32>; 5]> = outputs
        .into_par_iter()
        .zip(input.par_chunks(input_chunk))
        .zip(grad_spikes.par_chunks(chunk))
        .zip(trace.spikes.par_chunks(chunk))
        .zip(trace.voltage.par_chunks(chunk).zip(trace.current.par_chunks(chunk)))
        .map(|((((grad_input, input), grad_spikes), spikes), (voltage, current))| {
            let sequences = grad_spikes.len() / (dims.steps * n);
            let mut d_current_leak = vec![0.0_f32; n];
            let mut d_voltage_leak = vec![0.0_f32; n];
            let mut d_threshold = vec![0.0_f32; n];
            // δi for every step of the chunk: the gradient of the projected input current.
            let mut d_current = vec![0.0_f32; sequences * dims.steps * n];
            let mut dv_next = vec![0.0_f32; sequences * n];
            let mut di_next = vec![0.0_f32; sequences * n];
            let mut g = vec![0.0_f32; sequences * n];
            // Cut to the layer's width, so that the loops over the neurons carry no bounds checks
            // and vectorise.
            let (a_i, a_v, theta) = (&params.current_leak[..n], &params.voltage_leak[..n], &params.threshold[..n]);
            for t in (0..dims.steps).rev() {
                if let Some(ahead) = t.checked_sub(PREFETCH_STEPS) {
                    for b in 0..sequences {
                        let row = (b * dims.steps + ahead) * n;
                        for trace in [grad_spikes, voltage, spikes, current] {
                            prefetch(&trace[row..row + n]);
                        }
                    }
                }
                // dL/ds[t]: downstream, through the own reset at t + 1, through R at t + 1.
                for b in 0..sequences {
                    let row = (b * dims.steps + t) * n;
                    let (grad_s, v) = (&grad_spikes[row..row + n], &voltage[row..row + n]);
                    for (k, (g, dv_next)) in g[b * n..(b + 1) * n].iter_mut().zip(&dv_next[b * n..(b + 1) * n]).enumerate() {
                        *g = grad_s[k] - a_v[k] * v[k] * dv_next;
                    }
                }
                if let Some(r) = params.recurrent {
                    gemm(sequences, n, n, &di_next, r, false, true, &mut g);
                }
                for b in 0..sequences {
                    let row = (b * dims.steps + t) * n;
                    let (v, s) = (&voltage[row..row + n], &spikes[row..row + n]);
                    let (g, dv_next, di_next) =
                        (&g[b * n..(b + 1) * n], &mut dv_next[b * n..(b + 1) * n], &mut di_next[b * n..(b + 1) * n]);
                    let d_current = &mut d_current[row..row + n];
                    let d_threshold = &mut d_threshold[..n];
                    let slope = params.surrogate_slope;
                    // Branch-free over the neurons, so that it vectorises.
                    for k in 0..n {
                        let u = v[k] - theta[k];
                        let surrogate = 1.0 / (1.0 + slope * u * u);
                        let dv = g[k] * surrogate + dv_next[k] * a_v[k] * (1.0 - s[k]);
                        let di = dv + di_next[k] * a_i[k];
                        d_current[k] = di;
                        d_threshold[k] -= g[k] * surrogate;
                        dv_next[k] = dv;
                        di_next[k] = di;
                    }
                    if t > 0 {
                        let p = row - n;
                        let (i_prev, v_prev, s_prev) = (&current[p..p + n], &voltage[p..p + n], &spikes[p..p + n]);
                        let (d_current_leak, d_voltage_leak) = (&mut d_current_leak[..n], &mut d_voltage_leak[..n]);
                        for k in 0..n {
                            d_current_leak[k] += di_next[k] * i_prev[k];
                            d_voltage_leak[k] += dv_next[k] * v_prev[k] * (1.0 - s_prev[k]);
                        }
                    }
                }
            }
            let rows = sequences * dims.steps;
            // Through the projection: dL/du = δi·W, dWᵀ += uᵀ·δi.
            if input_gradient {
                gemm(rows, n, m, &d_current, params.input_weight, false, false, grad_input);
            }
            let mut d_w_by_input = vec![0.0_f32; m * n];
            project_weight_gradient(params.input_kind, rows, m, n, &d_current, input, &mut d_w_by_input);
            // dRᵀ[j, k] += Σ s[t−1, j]·δi[t, k]: event-driven over the previous step's spikes.
            let mut d_r_by_source = vec![0.0_f32; if params.recurrent.is_some() { n * n } else { 0 }];
            if params.recurrent.is_some() {
                for b in 0..sequences {
                    let start = b * dims.steps * n;
                    let steps = dims.steps - 1;
                    project_weight_gradient(
                        InputKind::Spikes,
                        steps,
                        n,
                        n,
                        &d_current[start + n..],
                        &spikes[start..],
                        &mut d_r_by_source,
                    );
                }
            }
            [d_w_by_input, d_r_by_source, d_current_leak, d_voltage_leak, d_threshold]
        })
        .collect();
    let mut total = [
        vec![0.0_f32; m * n],
        vec![0.0_f32; if params.recurrent.is_some() { n * n } else { 0 }],
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
    ];
    for part in &partials {
        for (t, p) in total.iter_mut().zip(part) {
            add(t, p);
        }
    }
    let [d_w_by_input, d_r_by_source, current_leak, voltage_leak, threshold] = total;
    LifGrads {
        input: grad_input,
        input_weight: transpose(&d_w_by_input, m, n),
        recurrent: params.recurrent.map(|_| transpose(&d_r_by_source, n, n)),
        current_leak,
        voltage_leak,
        threshold,
    }
}
}

clones! {
/// A bias-free ReLU recurrent layer (the ANN baseline): `h[t] = max(0, W·u[t] + R·h[t−1])`.
/// Returns `h`, `[batch, steps, neurons]`.
pub fn relu_rnn_forward(dims: Dims, input: &[f32], input_weight: &[f32], recurrent: &[f32]) -> Vec<f32> {
    assert_eq!(input.len(), dims.input_len(), "input shape");
    let (n, m) = (dims.neurons, dims.inputs);
    let (chunk, input_chunk) = (BATCH_CHUNK * dims.steps * n, BATCH_CHUNK * dims.steps * m);
    let w_by_input = transpose(input_weight, n, m);
    let r_by_source = transpose(recurrent, n, n);
    let mut hidden = zeroed(dims.len());
    hidden.par_chunks_mut(chunk).zip(input.par_chunks(input_chunk)).for_each(|(hidden, input)| {
        let sequences = input.len() / (dims.steps * m);
        gemm(sequences * dims.steps, m, n, input, &w_by_input, false, false, hidden);
        let mut state = vec![0.0_f32; sequences * n];
        let mut pre = vec![0.0_f32; sequences * n];
        for t in 0..dims.steps {
            for b in 0..sequences {
                let row = (b * dims.steps + t) * n;
                pre[b * n..(b + 1) * n].copy_from_slice(&hidden[row..row + n]);
            }
            gemm(sequences, n, n, &state, &r_by_source, false, true, &mut pre);
            for b in 0..sequences {
                let row = (b * dims.steps + t) * n;
                let out = state[b * n..(b + 1) * n].iter_mut().zip(&mut hidden[row..row + n]);
                for ((state, hidden), pre) in out.zip(&pre[b * n..(b + 1) * n]) {
                    *state = pre.max(0.0);
                    *hidden = *state;
                }
            }
        }
    });
    hidden
}
}

/// Gradients of a ReLU recurrent layer: of its input, `W` and `R`.
#[derive(Debug, Clone, PartialEq)]
pub struct RnnGrads {
    pub input: Vec<f32>,
    pub input_weight: Vec<f32>,
    pub recurrent: Vec<f32>,
}

clones! {
/// BPTT of [`relu_rnn_forward`].
pub fn relu_rnn_backward(
    dims: Dims,
    input: &[f32],
    grad_hidden: &[f32],
    input_weight: &[f32],
    recurrent: &[f32],
    hidden: &[f32],
) -> RnnGrads {
    let (n, m) = (dims.neurons, dims.inputs);
    let (chunk, input_chunk) = (BATCH_CHUNK * dims.steps * n, BATCH_CHUNK * dims.steps * m);
    let mut grad_input = zeroed(dims.input_len());
    let partials: Vec<[Vec<f32>; 2]> = grad_input
        .par_chunks_mut(input_chunk)
        .zip(input.par_chunks(input_chunk))
        .zip(grad_hidden.par_chunks(chunk).zip(hidden.par_chunks(chunk)))
        .map(|((grad_input, input), (grad_hidden, hidden))| {
            let sequences = grad_hidden.len() / (dims.steps * n);
            let mut d_pre = vec![0.0_f32; sequences * dims.steps * n];
            let mut d_pre_next = vec![0.0_f32; sequences * n];
            let mut g = vec![0.0_f32; sequences * n];
            for t in (0..dims.steps).rev() {
                for b in 0..sequences {
                    let row = (b * dims.steps + t) * n;
                    g[b * n..(b + 1) * n].copy_from_slice(&grad_hidden[row..row + n]);
                }
                // dL/dh[t] += δpre[t + 1]·R
                gemm(sequences, n, n, &d_pre_next, recurrent, false, true, &mut g);
                for b in 0..sequences {
                    let row = (b * dims.steps + t) * n;
                    let out = d_pre_next[b * n..(b + 1) * n].iter_mut().zip(&mut d_pre[row..row + n]);
                    for ((next, d), (h, g)) in out.zip(hidden[row..row + n].iter().zip(&g[b * n..(b + 1) * n])) {
                        *next = if *h > 0.0 { *g } else { 0.0 };
                        *d = *next;
                    }
                }
            }
            let rows = sequences * dims.steps;
            gemm(rows, n, m, &d_pre, input_weight, false, false, grad_input);
            let mut d_w_by_input = vec![0.0_f32; m * n];
            project_weight_gradient(InputKind::Dense, rows, m, n, &d_pre, input, &mut d_w_by_input);
            let mut d_r_by_source = vec![0.0_f32; n * n];
            for b in 0..sequences {
                let start = b * dims.steps * n;
                project_weight_gradient(
                    InputKind::Dense,
                    dims.steps - 1,
                    n,
                    n,
                    &d_pre[start + n..],
                    &hidden[start..],
                    &mut d_r_by_source,
                );
            }
            [d_w_by_input, d_r_by_source]
        })
        .collect();
    let mut total = [vec![0.0_f32; m * n], vec![0.0_f32; n * n]];
    for part in &partials {
        for (t, p) in total.iter_mut().zip(part) {
            add(t, p);
        }
    }
    let [d_w_by_input, d_r_by_source] = total;
    RnnGrads {
        input: grad_input,
        input_weight: transpose(&d_w_by_input, m, n),
        recurrent: transpose(&d_r_by_source, n, n),
    }
}
}

#[cfg(test)]
mod tests {
    use super::*;

    fn single(input: &[f32]) -> Dims {
        Dims { batch: 1, steps: input.len(), inputs: 1, neurons: 1 }
    }

    #[test]
    fn lif_forward_hand_computed() {
        // One neuron, W = 1, a_i = a_v = 0.5, θ = 1, input 0.6 each step:
        // i = 0.6, 0.9, 1.05; v = 0.6, 1.2 (spike), 1.05 (reset removes 0.5·1.2) → spike.
        let params = LifParams {
            input_weight: &[1.0],
            input_kind: InputKind::Dense,
            current_leak: &[0.5],
            voltage_leak: &[0.5],
            threshold: &[1.0],
            recurrent: None,
            surrogate_slope: 30.0,
        };
        let input = [0.6, 0.6, 0.6];
        let trace = lif_forward(single(&input), &input, &params);
        assert_eq!(trace.spikes, vec![0.0, 1.0, 1.0]);
        for (got, want) in trace.current.iter().zip([0.6, 0.9, 1.05]) {
            assert!((got - want).abs() < 1e-6);
        }
        for (got, want) in trace.voltage.iter().zip([0.6, 1.2, 1.05]) {
            assert!((got - want).abs() < 1e-6);
        }
    }

    #[test]
    fn recurrent_spikes_feed_the_next_step() {
        // Neuron 0 spikes at t = 0 and, through R[1][0] = 2, makes neuron 1 spike at t = 1.
        // One input spike in 2 steps × 9 inputs: the event-driven projection.
        let dims = Dims { batch: 1, steps: 2, inputs: 9, neurons: 2 };
        let mut input = vec![0.0; dims.input_len()];
        input[0] = 1.0;
        assert!(event_driven(InputKind::Spikes, &input));
        let mut input_weight = vec![0.0; 18];
        (input_weight[0], input_weight[10]) = (1.0, 1.0);
        let params = LifParams {
            input_weight: &input_weight,
            input_kind: InputKind::Spikes,
            current_leak: &[0.0, 0.0],
            voltage_leak: &[0.0, 0.0],
            threshold: &[0.5, 1.0],
            recurrent: Some(&[0.0, 0.0, 2.0, 0.0]),
            surrogate_slope: 30.0,
        };
        let trace = lif_forward(dims, &input, &params);
        assert_eq!(trace.spikes, vec![1.0, 0.0, 0.0, 1.0]);
    }

    /// The event-driven projections (spike input below [`EVENT_DRIVEN_MAX_DENSITY`]) against
    /// the same layer with its input declared dense, which takes the dense product.
    #[test]
    fn event_driven_and_dense_projections_agree() {
        let dims = Dims { batch: 3, steps: 40, inputs: 25, neurons: 7 };
        // About 8% of the inputs spike, scattered (a multiplicative hash of the index).
        let input: Vec<f32> = (0..dims.input_len())
            .map(|k| (((k as u32).wrapping_mul(2_654_435_761) >> 16) % 100 < 8) as u8 as f32)
            .collect();
        let density = input.iter().sum::<f32>() / input.len() as f32;
        assert!(density > 0.05 && event_driven(InputKind::Spikes, &input), "density {density}");
        let weight: Vec<f32> = (0..dims.neurons * dims.inputs).map(|k| (k as f32 * 0.37).sin() + 0.3).collect();
        let recurrent: Vec<f32> = (0..dims.neurons * dims.neurons).map(|k| (k as f32 * 0.91).cos() * 0.2).collect();
        let params = |input_kind| LifParams {
            input_weight: &weight,
            input_kind,
            current_leak: &[0.8, 0.7, 0.9, 0.6, 0.85, 0.75, 0.5],
            voltage_leak: &[0.8, 0.9, 0.6, 0.7, 0.95, 0.5, 0.8],
            threshold: &[0.3, 0.4, 0.5, 0.35, 0.45, 0.6, 0.25],
            recurrent: Some(&recurrent),
            surrogate_slope: 30.0,
        };
        let (dense, sparse) = (
            lif_forward(dims, &input, &params(InputKind::Dense)),
            lif_forward(dims, &input, &params(InputKind::Spikes)),
        );
        let rate = sparse.spikes.iter().sum::<f32>() / sparse.spikes.len() as f32;
        assert!(rate > 0.02, "the layer spikes ({rate})");
        let close = |a: &[f32], b: &[f32], what: &str| {
            let scale = b.iter().fold(0.0_f32, |m, v| m.max(v.abs()));
            for (k, (x, y)) in a.iter().zip(b).enumerate() {
                assert!((x - y).abs() <= 1e-5 * scale.max(1.0), "{what}[{k}]: {x} vs {y}");
            }
        };
        assert_eq!(dense.spikes, sparse.spikes);
        close(&sparse.current, &dense.current, "current");
        let g: Vec<f32> = (0..dims.len()).map(|k| (k as f32).cos()).collect();
        let (a, b) = (
            lif_backward(dims, &input, &g, &params(InputKind::Dense), dense.view(), true),
            lif_backward(dims, &input, &g, &params(InputKind::Spikes), sparse.view(), true),
        );
        assert!(b.input_weight.iter().filter(|v| **v != 0.0).count() > b.input_weight.len() / 2);
        close(&b.input_weight, &a.input_weight, "input weight gradient");
        close(&b.input, &a.input, "input gradient");
    }

    #[test]
    fn relu_rnn_hand_computed() {
        let dims = Dims { batch: 1, steps: 2, inputs: 1, neurons: 1 };
        // W = 1: h0 = relu(1) = 1; h1 = relu(−0.2 + 0.5·1) = 0.3.
        let h = relu_rnn_forward(dims, &[1.0, -0.2], &[1.0], &[0.5]);
        assert!((h[0] - 1.0).abs() < 1e-6 && (h[1] - 0.3).abs() < 1e-6);
        // L = h1: dL/du1 = 1, dL/du0 = 0.5 (through R), dL/dR = h0 = 1, dL/dW = u1 + 0.5·u0 = 0.3.
        let g = relu_rnn_backward(dims, &[1.0, -0.2], &[0.0, 1.0], &[1.0], &[0.5], &h);
        assert!((g.input[0] - 0.5).abs() < 1e-6 && (g.input[1] - 1.0).abs() < 1e-6);
        assert!((g.recurrent[0] - 1.0).abs() < 1e-6 && (g.input_weight[0] - 0.3).abs() < 1e-6);
    }
}
