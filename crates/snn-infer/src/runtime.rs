//! The network runtimes: dense SNN, event-driven SNN and dense ANN, one interface.
//!
//! Weights stay in the artifact (flash); a runtime holds only the neuron state, in a
//! storage whose size — hidden neurons over all layers — is checked against the artifact
//! once, at construction: fixed arrays ([`LifArrays`], [`AnnArrays`], sized by a const
//! generic) onboard, vectors on the host (`alloc` feature). Inputs and outputs are
//! physical: the runtime applies `c_x` and divides by `c_y`. They travel in fixed
//! [`MAX_IO`]-long arrays (the network reads its first `inputs()` and writes its first
//! `outputs()`), so that no call can hand a runtime fewer values than its network has.
//!
//! Both SNN runtimes add the same weights in the same order (sources ascending): the dense
//! one multiplies every source by its 0/1 spike, the event-driven one adds only the rows of
//! the sources that spiked, so they compute the same values (a skipped row contributes an
//! exact zero). Real-valued inputs (the network's own input) are projected densely by both.
//! Training's kernel (`snn-train`'s `kernel::lif_forward`) does the same operations in the
//! same order — leaked current, then each input term, then each recurrent row, a multiply
//! then an add — so a runtime holds, step after step, the trained network's very currents
//! and voltages: a voltage one rounding from threshold spikes, or not, in both.

use crate::artifact::MAX_IO;
use crate::artifact::{ArtifactError, Layer, MAX_LAYERS, Network, NeuronKind};

/// Signals in or out of a network: its own in the first `inputs()` / `outputs()` entries.
pub type Signals = [f32; MAX_IO];

/// What every runtime does.
pub trait NetworkRuntime {
    /// One step: physical inputs → physical outputs (entries past the network's outputs are
    /// left as they were).
    fn step(&mut self, input: &Signals, output: &mut Signals);
    /// The network it runs.
    fn network(&self) -> &Network<'_>;
    /// Back to the initial (all-zero) state.
    fn reset(&mut self);
    /// Spikes (or, for ReLU layers, active units) of each hidden layer at the last step.
    fn activity(&self, layer: usize) -> usize;
    /// The neurons of a spiking layer (indices within it, ascending) that spiked at the
    /// last step; empty for ReLU layers.
    fn spiked(&self, _layer: usize) -> &[u16] {
        &[]
    }
}

/// A boxed runtime of any kind (host tools pick the runtime at run time).
#[cfg(feature = "alloc")]
impl<R: NetworkRuntime + ?Sized> NetworkRuntime for alloc::boxed::Box<R> {
    fn step(&mut self, input: &Signals, output: &mut Signals) {
        (**self).step(input, output);
    }
    fn network(&self) -> &Network<'_> {
        (**self).network()
    }
    fn reset(&mut self) {
        (**self).reset();
    }
    fn activity(&self, layer: usize) -> usize {
        (**self).activity(layer)
    }
    fn spiked(&self, layer: usize) -> &[u16] {
        (**self).spiked(layer)
    }
}

/// `x·c_x` of the network's inputs, into `scaled` (its `inputs()` long).
fn scale_input(network: &Network<'_>, input: &Signals, scaled: &mut [f32]) {
    for ((s, x), c) in scaled.iter_mut().zip(input).zip(network.input_scale) {
        *s = x * c;
    }
}

fn unscale_output(network: &Network<'_>, output: &mut [f32]) {
    for (y, c) in output.iter_mut().zip(network.output_scale) {
        *y /= c;
    }
}

// The projections add weight rows four sources at a time, four neurons at a time: the
// accumulators stay in registers across the four rows. Each sum still adds the rows in
// source order, one at a time, so it rounds exactly as a row-by-row loop would — the dense
// and event-driven runtimes agree bit for bit (a zero spike adds an exact zero).

/// `acc[k] = (((acc[k] + t₀) + t₁) + t₂) + t₃` with `tⱼ = uⱼ · rowsⱼ[k]`, or the bare weight
/// `rowsⱼ[k]` for spike-driven rows (`SCALED = false`). Every row is `acc.len()` long.
#[inline(always)]
fn add_four_rows<const SCALED: bool>(acc: &mut [f32], rows: [&[f32]; 4], u: [f32; 4]) {
    let term = |j: usize, w: f32| if SCALED { u[j] * w } else { w };
    let (acc_blocks, acc_tail) = acc.as_chunks_mut::<4>();
    let [(r0, t0), (r1, t1), (r2, t2), (r3, t3)] = rows.map(|r| r.as_chunks::<4>());
    for ((((a, w0), w1), w2), w3) in acc_blocks.iter_mut().zip(r0).zip(r1).zip(r2).zip(r3) {
        for i in 0..4 {
            a[i] = (((a[i] + term(0, w0[i])) + term(1, w1[i])) + term(2, w2[i])) + term(3, w3[i]);
        }
    }
    for ((((a, w0), w1), w2), w3) in acc_tail.iter_mut().zip(t0).zip(t1).zip(t2).zip(t3) {
        *a = (((*a + term(0, *w0)) + term(1, *w1)) + term(2, *w2)) + term(3, *w3);
    }
}

/// `acc[k] += u · row[k]` (or `row[k]`).
#[inline(always)]
fn add_row<const SCALED: bool>(acc: &mut [f32], row: &[f32], u: f32) {
    for (a, w) in acc.iter_mut().zip(row) {
        *a += if SCALED { u * w } else { *w };
    }
}

/// `acc += u · row` for every source `j` with weight row `rows[j]` (by source, each
/// `acc.len()` long).
#[inline(always)]
fn add_rows_dense(acc: &mut [f32], sources: &[f32], rows: &[f32]) {
    let n = acc.len();
    if n == 0 {
        return;
    }
    let mut rows = rows.chunks_exact(n);
    let (groups, rest) = sources.as_chunks::<4>();
    for u in groups {
        let (Some(r0), Some(r1), Some(r2), Some(r3)) = (rows.next(), rows.next(), rows.next(), rows.next()) else {
            return;
        };
        add_four_rows::<true>(acc, [r0, r1, r2, r3], *u);
    }
    for (u, row) in rest.iter().zip(rows) {
        add_row::<true>(acc, row, *u);
    }
}

/// `acc += row` for every listed source.
#[inline(always)]
fn add_rows_listed(acc: &mut [f32], active: &[u16], rows: &[f32]) {
    let n = acc.len();
    let row = |j: u16| rows.get(j as usize * n..(j as usize + 1) * n);
    let (groups, rest) = active.as_chunks::<4>();
    for g in groups {
        if let (Some(r0), Some(r1), Some(r2), Some(r3)) = (row(g[0]), row(g[1]), row(g[2]), row(g[3])) {
            add_four_rows::<false>(acc, [r0, r1, r2, r3], [1.0; 4]);
        }
    }
    for &j in rest {
        if let Some(r) = row(j) {
            add_row::<false>(acc, r, 1.0);
        }
    }
}

pub(crate) fn check_size(network: &Network<'_>, kind: NeuronKind, n: usize) -> Result<(), ArtifactError> {
    if network.kind != kind {
        return Err(ArtifactError::Malformed("network kind for this runtime"));
    }
    if network.hidden_neurons() != n {
        return Err(ArtifactError::SizeMismatch { expected: n, found: network.hidden_neurons() });
    }
    Ok(())
}

/// A number a spiking runtime keeps its neuron state in: `f32`, or `i32` for the
/// fixed-point runtimes ([`crate::fixed`]).
pub trait StateValue: Copy + core::fmt::Debug {
    /// The initial current and voltage, and no spike.
    const ZERO: Self;
    /// A spike in the dense runtime's spike array (1.0, or the mask −1).
    const SPIKE: Self;
}

impl StateValue for f32 {
    const ZERO: f32 = 0.0;
    const SPIKE: f32 = 1.0;
}

impl StateValue for i32 {
    const ZERO: i32 = 0;
    const SPIKE: i32 = -1;
}

/// Where a spiking runtime keeps the state of its hidden neurons.
pub trait LifStorage {
    /// The number the neuron state is kept in (`f32`, or `i32` in fixed point).
    type Value: StateValue;
    /// Hidden neurons it holds.
    fn neurons(&self) -> usize;
    /// `(current, voltage, spikes, active indices)`, each `neurons()` long. Spikes are
    /// 0.0/1.0 in `f32` storage, 0/−1 masks in `i32` storage.
    #[allow(clippy::type_complexity)]
    fn parts(&mut self) -> (&mut [Self::Value], &mut [Self::Value], &mut [Self::Value], &mut [u16]);
    /// `(current, voltage)` after the last step: the current already leaked (`α·i`), the
    /// voltage after the reset (0 where the neuron spiked).
    fn state(&self) -> (&[Self::Value], &[Self::Value]);
    /// Per layer, from its first neuron's slot: the indices of the neurons that spiked at
    /// the last step (the runtime knows how many).
    fn active(&self) -> &[u16];
    /// Bytes of neuron state it holds (the RAM a layer's neurons take onboard).
    fn state_bytes(&mut self) -> usize {
        let (current, voltage, spikes, active) = self.parts();
        core::mem::size_of_val(current)
            + core::mem::size_of_val(voltage)
            + core::mem::size_of_val(spikes)
            + core::mem::size_of_val(active)
    }
}

/// Fixed-size LIF state for `N` hidden neurons (no allocation), in `V`.
#[derive(Debug, Clone)]
pub struct LifArrays<const N: usize, V = f32> {
    current: [V; N],
    voltage: [V; N],
    spikes: [V; N],
    active: [u16; N],
}

impl<const N: usize, V: StateValue> LifArrays<N, V> {
    /// All-zero state (no current, no voltage, no spike).
    pub const fn new() -> Self {
        LifArrays { current: [V::ZERO; N], voltage: [V::ZERO; N], spikes: [V::ZERO; N], active: [0; N] }
    }
}

impl<const N: usize, V: StateValue> Default for LifArrays<N, V> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize, V: StateValue> LifStorage for LifArrays<N, V> {
    type Value = V;
    fn neurons(&self) -> usize {
        N
    }
    fn parts(&mut self) -> (&mut [V], &mut [V], &mut [V], &mut [u16]) {
        (&mut self.current, &mut self.voltage, &mut self.spikes, &mut self.active)
    }
    fn state(&self) -> (&[V], &[V]) {
        (&self.current, &self.voltage)
    }
    fn active(&self) -> &[u16] {
        &self.active
    }
}

/// Heap-allocated LIF state (host tools), in `V`.
#[cfg(feature = "alloc")]
#[derive(Debug, Clone)]
pub struct LifVecs<V = f32> {
    current: alloc::vec::Vec<V>,
    voltage: alloc::vec::Vec<V>,
    spikes: alloc::vec::Vec<V>,
    active: alloc::vec::Vec<u16>,
}

#[cfg(feature = "alloc")]
impl<V: StateValue> LifVecs<V> {
    /// All-zero state for `neurons` hidden neurons (all layers together).
    pub fn new(neurons: usize) -> Self {
        use alloc::vec;
        LifVecs {
            current: vec![V::ZERO; neurons],
            voltage: vec![V::ZERO; neurons],
            spikes: vec![V::ZERO; neurons],
            active: vec![0; neurons],
        }
    }
}

#[cfg(feature = "alloc")]
impl<V: StateValue> LifStorage for LifVecs<V> {
    type Value = V;
    fn neurons(&self) -> usize {
        self.current.len()
    }
    fn parts(&mut self) -> (&mut [V], &mut [V], &mut [V], &mut [u16]) {
        (&mut self.current, &mut self.voltage, &mut self.spikes, &mut self.active)
    }
    fn state(&self) -> (&[V], &[V]) {
        (&self.current, &self.voltage)
    }
    fn active(&self) -> &[u16] {
        &self.active
    }
}

/// The arithmetic of one spiking format (`f32`, or fixed point in [`crate::fixed`]): what a
/// step does within a layer. [`lif_step`] walks the layers with it, one walk for both.
pub(crate) trait LifArithmetic {
    /// A neuron's current and voltage.
    type Value: StateValue;
    /// One network input as the first layer's projection takes it.
    type Input: Copy;
    const NO_INPUT: Self::Input;
    /// A weight matrix by source, as the artifact holds it.
    type Matrix<'a>: Copy;
    /// The network's physical inputs as the first layer takes them.
    fn prepare(network: &Network<'_>, input: &Signals, prepared: &mut [Self::Input]);
    /// `acc +=` the first layer's projection of the prepared inputs.
    fn add_input(layer: &Layer<'_>, acc: &mut [Self::Value], x: &[Self::Input]);
    fn input_matrix<'a>(layer: &Layer<'a>) -> Self::Matrix<'a>;
    fn recurrent_matrix<'a>(layer: &Layer<'a>) -> Option<Self::Matrix<'a>>;
    /// `acc +=` the rows of the sources that spiked: the listed ones (`EVENT`), or every
    /// source by its spike value.
    fn add_spike_rows<const EVENT: bool>(
        acc: &mut [Self::Value],
        active: &[u16],
        spikes: &[Self::Value],
        matrix: Self::Matrix<'_>,
    );
    /// The LIF update of one layer once its projections are added; returns its spike count.
    fn fire<const EVENT: bool>(
        layer: &Layer<'_>,
        current: &mut [Self::Value],
        voltage: &mut [Self::Value],
        spikes: &mut [Self::Value],
        active: &mut [u16],
    ) -> usize;
    /// The physical outputs from the last layer's spikes.
    fn readout<const EVENT: bool>(network: &Network<'_>, active: &[u16], spikes: &[Self::Value], output: &mut Signals);
}

/// The `f32` format.
pub(crate) struct F32;

impl LifArithmetic for F32 {
    type Value = f32;
    type Input = f32;
    const NO_INPUT: f32 = 0.0;
    type Matrix<'a> = &'a [f32];

    fn prepare(network: &Network<'_>, input: &Signals, prepared: &mut [f32]) {
        scale_input(network, input, prepared);
    }

    #[inline(always)]
    fn add_input(layer: &Layer<'_>, acc: &mut [f32], x: &[f32]) {
        add_rows_dense(acc, x, layer.input_by_source);
    }

    fn input_matrix<'a>(layer: &Layer<'a>) -> &'a [f32] {
        layer.input_by_source
    }

    fn recurrent_matrix<'a>(layer: &Layer<'a>) -> Option<&'a [f32]> {
        layer.recurrent_by_source
    }

    #[inline(always)]
    fn add_spike_rows<const EVENT: bool>(acc: &mut [f32], active: &[u16], spikes: &[f32], matrix: &[f32]) {
        if EVENT { add_rows_listed(acc, active, matrix) } else { add_rows_dense(acc, spikes, matrix) }
    }

    /// The LIF update of one layer once this step's input and recurrent currents are added
    /// to `current`: `v = β·v + i`, spike where `v > θ`. The voltage is kept after the hard
    /// reset (0 where it spiked), which is `β·v·(1 − s)` of the next step; the current is kept
    /// already leaked (`α·i`), ready for the next step's rows. The 0/1 spike values are kept
    /// only for the dense runtime (`EVENT = false`), which multiplies by them.
    #[inline(always)]
    fn fire<const EVENT: bool>(
        layer: &Layer<'_>,
        current: &mut [f32],
        voltage: &mut [f32],
        spikes: &mut [f32],
        active: &mut [u16],
    ) -> usize {
        let mut count = 0;
        let mut update = |k: usize, i: &mut f32, v: &mut f32, s: &mut f32, alpha: f32, beta: f32, theta: f32| {
            let potential = beta * *v + *i;
            let spike = potential > theta;
            *v = if spike { 0.0 } else { potential };
            if !EVENT {
                *s = if spike { 1.0 } else { 0.0 };
            }
            *i *= alpha;
            if spike {
                if let Some(slot) = active.get_mut(count) {
                    *slot = k as u16;
                }
                count += 1;
            }
        };
        // Four neurons at a time: one pointer step per array for four updates.
        let (i4, i_tail) = current.as_chunks_mut::<4>();
        let (v4, v_tail) = voltage.as_chunks_mut::<4>();
        let (s4, s_tail) = spikes.as_chunks_mut::<4>();
        let (a4, a_tail) = layer.current_leak.as_chunks::<4>();
        let (b4, b_tail) = layer.voltage_leak.as_chunks::<4>();
        let (t4, t_tail) = layer.threshold.as_chunks::<4>();
        let blocks = i4.iter_mut().zip(v4.iter_mut()).zip(s4.iter_mut()).zip(a4.iter().zip(b4).zip(t4));
        for (block, (((i, v), s), ((a, b), t))) in blocks.enumerate() {
            for j in 0..4 {
                update(4 * block + j, &mut i[j], &mut v[j], &mut s[j], a[j], b[j], t[j]);
            }
        }
        let first = 4 * i4.len();
        let tail =
            i_tail.iter_mut().zip(v_tail.iter_mut()).zip(s_tail.iter_mut()).zip(a_tail.iter().zip(b_tail).zip(t_tail));
        for (k, (((i, v), s), ((a, b), t))) in tail.enumerate() {
            update(first + k, i, v, s, *a, *b, *t);
        }
        count
    }

    #[inline(always)]
    fn readout<const EVENT: bool>(network: &Network<'_>, active: &[u16], spikes: &[f32], output: &mut Signals) {
        let y = &mut output[..network.outputs()];
        y.fill(0.0);
        Self::add_spike_rows::<EVENT>(y, active, spikes, network.readout_by_source);
        unscale_output(network, y);
    }
}

/// One step of a spiking network in format `A`; `EVENT` picks the event-driven projections.
/// Onto each layer's already leaked current: the input projection (dense for the network's
/// real-valued input, by spike otherwise), then the layer's own spikes of the previous step
/// through R; then the LIF update; last the readout of the last layer's spikes.
pub(crate) fn lif_step<A: LifArithmetic, const EVENT: bool, S: LifStorage<Value = A::Value>>(
    network: &Network<'_>,
    storage: &mut S,
    active_len: &mut [usize; MAX_LAYERS],
    input: &Signals,
    output: &mut Signals,
) {
    let mut prepared = [A::NO_INPUT; MAX_IO];
    let x = &mut prepared[..network.inputs()];
    A::prepare(network, input, x);
    let (current, voltage, spikes, active) = storage.parts();
    let mut base = 0;
    let mut previous: Option<(usize, usize)> = None; // (base, neurons) of the layer below
    for (index, layer) in network.layers().iter().enumerate() {
        let n = layer.neurons;
        let range = base..base + n;
        let acc = &mut current[range.clone()];
        match previous {
            None => A::add_input(layer, acc, x),
            Some((below, below_n)) => A::add_spike_rows::<EVENT>(
                acc,
                &active[below..below + active_len[index - 1]],
                &spikes[below..below + below_n],
                A::input_matrix(layer),
            ),
        }
        if let Some(recurrent) = A::recurrent_matrix(layer) {
            A::add_spike_rows::<EVENT>(acc, &active[base..base + active_len[index]], &spikes[range.clone()], recurrent);
        }
        active_len[index] = A::fire::<EVENT>(
            layer,
            &mut current[range.clone()],
            &mut voltage[range.clone()],
            &mut spikes[range.clone()],
            &mut active[range],
        );
        previous = Some((base, n));
        base += n;
    }
    let (last_base, last_n) = previous.unwrap_or((0, 0));
    let last = network.layers().len().saturating_sub(1);
    A::readout::<EVENT>(
        network,
        &active[last_base..last_base + active_len[last]],
        &spikes[last_base..last_base + last_n],
        output,
    );
}

pub(crate) fn reset_lif<S: LifStorage>(storage: &mut S, active_len: &mut [usize; MAX_LAYERS]) {
    let (current, voltage, spikes, active) = storage.parts();
    current.fill(StateValue::ZERO);
    voltage.fill(StateValue::ZERO);
    spikes.fill(StateValue::ZERO);
    active.fill(0);
    *active_len = [0; MAX_LAYERS];
}

/// A spiking runtime type: `$step` (`fn(network, storage, active_len, input, output)`) on
/// `$kind` networks, its neuron state in `LifStorage<Value = $value>`.
macro_rules! spiking_runtime {
    ($(#[$doc:meta])* $name:ident, $kind:expr, $value:ty, $step:expr) => {
        $(#[$doc])*
        #[derive(Debug, Clone)]
        pub struct $name<'a, S> {
            network: $crate::artifact::Network<'a>,
            storage: S,
            active_len: [usize; $crate::artifact::MAX_LAYERS],
        }

        impl<'a, S: $crate::runtime::LifStorage<Value = $value>> $name<'a, S> {
            /// Fails if `network` is not of this runtime's kind or `storage` does not hold its
            /// hidden neurons.
            pub fn new(
                network: $crate::artifact::Network<'a>,
                mut storage: S,
            ) -> Result<Self, $crate::artifact::ArtifactError> {
                $crate::runtime::check_size(&network, $kind, storage.neurons())?;
                let mut active_len = [0; $crate::artifact::MAX_LAYERS];
                $crate::runtime::reset_lif(&mut storage, &mut active_len);
                Ok($name { network, storage, active_len })
            }

            /// The neuron state (for checks against the trained network).
            pub fn storage(&self) -> &S {
                &self.storage
            }

            /// Sets the state after a step, as [`LifStorage::state`](crate::runtime::LifStorage::state) and `spiked` report it:
            /// every hidden neuron's current and voltage, and per layer the neurons that
            /// spiked (ascending). Host tools step a runtime from another's state with it;
            /// a length or index that does not fit leaves the rest of the state as it was.
            pub fn load_state(&mut self, current: &[$value], voltage: &[$value], spiked: &[&[u16]]) {
                let (c, v, spikes, active) = self.storage.parts();
                c.iter_mut().zip(current).for_each(|(to, from)| *to = *from);
                v.iter_mut().zip(voltage).for_each(|(to, from)| *to = *from);
                spikes.fill(<$value as $crate::runtime::StateValue>::ZERO);
                let mut base = 0;
                for (index, layer) in self.network.layers().iter().enumerate() {
                    let listed = spiked.get(index).copied().unwrap_or(&[]);
                    let mut count = 0;
                    for &k in listed.iter().filter(|&&k| (k as usize) < layer.neurons) {
                        spikes[base + k as usize] = <$value as $crate::runtime::StateValue>::SPIKE;
                        active[base + count] = k;
                        count += 1;
                    }
                    self.active_len[index] = count;
                    base += layer.neurons;
                }
            }
        }

        impl<S: $crate::runtime::LifStorage<Value = $value>> $crate::runtime::NetworkRuntime for $name<'_, S> {
            fn step(&mut self, input: &$crate::runtime::Signals, output: &mut $crate::runtime::Signals) {
                $step(&self.network, &mut self.storage, &mut self.active_len, input, output);
            }

            fn network(&self) -> &$crate::artifact::Network<'_> {
                &self.network
            }

            fn reset(&mut self) {
                $crate::runtime::reset_lif(&mut self.storage, &mut self.active_len);
            }

            fn activity(&self, layer: usize) -> usize {
                self.active_len.get(layer).copied().unwrap_or(0)
            }

            fn spiked(&self, layer: usize) -> &[u16] {
                let base: usize = self.network.layers().iter().take(layer).map(|l| l.neurons).sum();
                let count = self.active_len.get(layer).copied().unwrap_or(0);
                self.storage.active().get(base..base + count).unwrap_or(&[])
            }
        }
    };
}
pub(crate) use spiking_runtime;

spiking_runtime!(
    /// The dense SNN runtime: every weight every step.
    DenseSnn,
    NeuronKind::Spiking,
    f32,
    lif_step::<F32, false, S>
);

spiking_runtime!(
    /// The event-driven SNN runtime: spike-driven projections add only the weight rows of
    /// the neurons that spiked.
    EventSnn,
    NeuronKind::Spiking,
    f32,
    lif_step::<F32, true, S>
);

/// Where the ANN runtime keeps its hidden values: `(hidden, pre-activations)`.
pub trait AnnStorage {
    /// Hidden units it holds.
    fn units(&self) -> usize;
    /// `(hidden, pre-activations)`, each `units()` long: the ReLU outputs of the last step,
    /// and the scratch the next step sums into.
    fn parts(&mut self) -> (&mut [f32], &mut [f32]);
    /// The hidden units' values (ReLU outputs) after the last step.
    fn hidden(&self) -> &[f32];
    /// Bytes of unit state it holds.
    fn state_bytes(&mut self) -> usize {
        let (hidden, pre) = self.parts();
        core::mem::size_of_val(hidden) + core::mem::size_of_val(pre)
    }
}

/// Fixed-size ANN state for `N` hidden units.
#[derive(Debug, Clone)]
pub struct AnnArrays<const N: usize> {
    hidden: [f32; N],
    pre: [f32; N],
}

impl<const N: usize> AnnArrays<N> {
    /// All-zero state.
    pub const fn new() -> Self {
        AnnArrays { hidden: [0.0; N], pre: [0.0; N] }
    }
}

impl<const N: usize> Default for AnnArrays<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> AnnStorage for AnnArrays<N> {
    fn units(&self) -> usize {
        N
    }
    fn parts(&mut self) -> (&mut [f32], &mut [f32]) {
        (&mut self.hidden, &mut self.pre)
    }
    fn hidden(&self) -> &[f32] {
        &self.hidden
    }
}

/// Heap-allocated ANN state (host tools).
#[cfg(feature = "alloc")]
#[derive(Debug, Clone)]
pub struct AnnVecs {
    hidden: alloc::vec::Vec<f32>,
    pre: alloc::vec::Vec<f32>,
}

#[cfg(feature = "alloc")]
impl AnnVecs {
    /// All-zero state for `units` hidden units (all layers together).
    pub fn new(units: usize) -> Self {
        AnnVecs { hidden: alloc::vec![0.0; units], pre: alloc::vec![0.0; units] }
    }
}

#[cfg(feature = "alloc")]
impl AnnStorage for AnnVecs {
    fn units(&self) -> usize {
        self.hidden.len()
    }
    fn parts(&mut self) -> (&mut [f32], &mut [f32]) {
        (&mut self.hidden, &mut self.pre)
    }
    fn hidden(&self) -> &[f32] {
        &self.hidden
    }
}

/// The dense ANN runtime (bias-free ReLU units).
#[derive(Debug, Clone)]
pub struct DenseAnn<'a, S> {
    network: Network<'a>,
    storage: S,
}

impl<'a, S: AnnStorage> DenseAnn<'a, S> {
    /// Fails if `network` is not ReLU or `storage` does not hold its hidden units.
    pub fn new(network: Network<'a>, mut storage: S) -> Result<Self, ArtifactError> {
        check_size(&network, NeuronKind::Relu, storage.units())?;
        storage.parts().0.fill(0.0);
        Ok(DenseAnn { network, storage })
    }
}

impl<S: AnnStorage> NetworkRuntime for DenseAnn<'_, S> {
    fn network(&self) -> &Network<'_> {
        &self.network
    }

    fn step(&mut self, input: &Signals, output: &mut Signals) {
        let network = &self.network;
        let mut scaled = [0.0_f32; MAX_IO];
        let x = &mut scaled[..network.inputs()];
        scale_input(network, input, x);
        let x: &[f32] = x;
        // The recurrence needs the previous values while the new ones are summed: the
        // pre-activations go to their own buffer.
        let (hidden, pre) = self.storage.parts();
        let mut base = 0;
        let mut previous: Option<(usize, usize)> = None;
        for layer in network.layers() {
            let n = layer.neurons;
            let pre = &mut pre[base..base + n];
            pre.fill(0.0);
            match previous {
                None => add_rows_dense(pre, x, layer.input_by_source),
                Some((below, below_n)) => add_rows_dense(pre, &hidden[below..below + below_n], layer.input_by_source),
            }
            if let Some(recurrent) = layer.recurrent_by_source {
                add_rows_dense(pre, &hidden[base..base + n], recurrent);
            }
            for (h, p) in hidden[base..base + n].iter_mut().zip(pre.iter()) {
                *h = p.max(0.0);
            }
            previous = Some((base, n));
            base += n;
        }
        let (last_base, last_n) = previous.unwrap_or((0, 0));
        let y = &mut output[..network.outputs()];
        y.fill(0.0);
        add_rows_dense(y, &hidden[last_base..last_base + last_n], network.readout_by_source);
        unscale_output(network, y);
    }

    fn reset(&mut self) {
        self.storage.parts().0.fill(0.0);
    }

    fn activity(&self, layer: usize) -> usize {
        let mut base = 0;
        for (index, l) in self.network.layers().iter().enumerate() {
            if index == layer {
                return self.storage.hidden()[base..base + l.neurons].iter().filter(|h| **h > 0.0).count();
            }
            base += l.neurons;
        }
        0
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use alloc::vec;
    use alloc::vec::Vec;

    use super::*;
    use crate::artifact::{Artifact, ArtifactBuf, ArtifactError, LayerSpec, NetworkSpec, build};
    use crate::channel::Channel;
    use crate::onboard::tests::airpulse;

    /// One input → 2 recurrent LIF neurons → 1 output, every constant by hand.
    pub(crate) fn tiny(kind: NeuronKind) -> NetworkSpec {
        let spiking = kind == NeuronKind::Spiking;
        NetworkSpec {
            kind,
            input_channels: vec![Channel::GyroX],
            output_channels: vec![Channel::Roll],
            input_scale: vec![0.5],
            output_scale: vec![2.0],
            layers: vec![LayerSpec {
                neurons: 2,
                // W = [[1], [0.5]] by source: the one input's row [1, 0.5].
                input_by_source: vec![1.0, 0.5],
                // R: neuron 0 drives neuron 1 with 0.8 (row of source 0 = [0, 0.8]).
                recurrent_by_source: Some(vec![0.0, 0.8, 0.0, 0.0]),
                current_leak: if spiking { vec![0.5, 0.5] } else { vec![] },
                voltage_leak: if spiking { vec![0.5, 0.5] } else { vec![] },
                threshold: if spiking { vec![1.0, 1.0] } else { vec![] },
            }],
            // Readout y = 1·s0 + 3·s1, by source.
            readout_by_source: vec![1.0, 3.0],
        }
    }

    fn artifact(spec: NetworkSpec) -> ArtifactBuf {
        ArtifactBuf::new(&build(&airpulse(), &[spec]))
    }

    /// `values` in the first entries of a signal array.
    fn signals(values: &[f32]) -> Signals {
        let mut signals = [0.0; MAX_IO];
        signals[..values.len()].copy_from_slice(values);
        signals
    }

    #[test]
    fn lif_runtimes_hand_computed() {
        let buffer = artifact(tiny(NeuronKind::Spiking));
        let network = buffer.parse().unwrap().estimator().unwrap();
        let mut dense = DenseSnn::new(network, LifArrays::<2>::new()).unwrap();
        let mut event = EventSnn::new(network, LifArrays::<2>::new()).unwrap();
        // Input 1.2 → scaled 0.6 each step. Neuron 0: i = 0.6, 0.9, 1.05; v = 0.6, 1.2 → spike,
        // 1.05 → spike. Neuron 1 (input 0.3): i = 0.3, 0.45, 0.525 + 0.8 (s0 of step 1)
        // = 1.325; v = 0.3, 0.6, 1.625 → spike at step 2. Output (1·s0 + 3·s1) / 2.
        let expected = [(0.0, &[][..]), (0.5, &[0]), (2.0, &[0, 1])];
        for (want, spiked) in expected {
            let (mut a, mut b) = ([0.0_f32; MAX_IO], [0.0_f32; MAX_IO]);
            dense.step(&signals(&[1.2]), &mut a);
            event.step(&signals(&[1.2]), &mut b);
            assert_eq!(a, b);
            assert!((a[0] - want).abs() < 1e-6, "{} vs {want}", a[0]);
            assert_eq!((dense.spiked(0), event.spiked(0)), (spiked, spiked));
            assert_eq!(event.spiked(1), &[] as &[u16], "no second layer");
        }
        assert_eq!((event.activity(0), dense.activity(0)), (2, 2));
        dense.reset();
        let mut y = [9.0_f32; MAX_IO];
        dense.step(&signals(&[1.2]), &mut y);
        assert_eq!(y[..2], [0.0, 9.0], "its one output written, the rest left");
    }

    #[test]
    fn ann_runtime_hand_computed() {
        let buffer = artifact(tiny(NeuronKind::Relu));
        let network = buffer.parse().unwrap().estimator().unwrap();
        let mut ann = DenseAnn::new(network, AnnArrays::<2>::new()).unwrap();
        // Step 1: h = relu([0.6, 0.3]); y = (0.6 + 0.9) / 2 = 0.75.
        // Step 2: h = [0.6, 0.3 + 0.8·0.6 = 0.78]; y = (0.6 + 2.34) / 2 = 1.47.
        let mut y = [0.0_f32; MAX_IO];
        ann.step(&signals(&[1.2]), &mut y);
        assert!((y[0] - 0.75).abs() < 1e-6);
        ann.step(&signals(&[1.2]), &mut y);
        assert!((y[0] - 1.47).abs() < 1e-5, "{}", y[0]);
    }

    #[test]
    fn bad_artifacts_are_refused_at_construction() {
        let buffer = artifact(tiny(NeuronKind::Spiking));
        let words: Vec<u32> = bytemuck::cast_slice(buffer.bytes()).to_vec();
        let as_bytes = |words: &[u32]| ArtifactBuf::new(bytemuck::cast_slice(words));
        let good = buffer.bytes();
        // Sizes that disagree with the runtime.
        let network = Artifact::parse(good).unwrap().estimator().unwrap();
        assert_eq!(
            DenseSnn::new(network, LifArrays::<3>::new()).err(),
            Some(ArtifactError::SizeMismatch { expected: 3, found: 2 })
        );
        assert!(DenseAnn::new(network, AnnArrays::<2>::new()).is_err(), "a spiking network is not an ANN");
        // Corrupted: any flipped bit.
        let mut corrupted = words.clone();
        corrupted[12] ^= 0x10;
        assert_eq!(as_bytes(&corrupted).parse().err(), Some(ArtifactError::Corrupted));
        // Truncated.
        assert_eq!(Artifact::parse(&good[..good.len() - 4]).err(), Some(ArtifactError::Truncated));
        assert_eq!(Artifact::parse(&good[..16]).err(), Some(ArtifactError::Truncated));
        // Misaligned in memory.
        let mut shifted = vec![0u8; good.len() + 4];
        let start = (1..4).find(|&o| shifted[o..].as_ptr().align_offset(4) != 0).unwrap();
        shifted[start..start + good.len()].copy_from_slice(good);
        assert_eq!(Artifact::parse(&shifted[start..start + good.len()]).err(), Some(ArtifactError::Misaligned));
        // Another version, another magic.
        let mut version = words.clone();
        version[2] = 99;
        assert_eq!(as_bytes(&version).parse().err(), Some(ArtifactError::UnsupportedVersion(99)));
        let mut magic = words.clone();
        magic[0] = 0;
        assert_eq!(as_bytes(&magic).parse().err(), Some(ArtifactError::BadMagic));
        // A non-finite weight, with a valid checksum.
        let mut spec = tiny(NeuronKind::Spiking);
        spec.layers[0].input_by_source[1] = f32::NAN;
        assert_eq!(artifact(spec).parse().err(), Some(ArtifactError::NonFinite));
    }

    /// A pseudo-random two-layer spiking network (the second layer recurrent).
    fn random_network(seed: u32) -> NetworkSpec {
        let mut state = seed;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            (state as f32 / u32::MAX as f32) * 2.0 - 1.0
        };
        let mut values =
            |n: usize, scale: f32, offset: f32| (0..n).map(|_| next() * scale + offset).collect::<Vec<f32>>();
        let layer =
            |fan_in: usize, n: usize, recurrent: bool, values: &mut dyn FnMut(usize, f32, f32) -> Vec<f32>| LayerSpec {
                neurons: n,
                input_by_source: values(fan_in * n, 0.8, 0.1),
                recurrent_by_source: recurrent.then(|| values(n * n, 0.4, 0.0)),
                current_leak: values(n, 0.1, 0.85),
                voltage_leak: values(n, 0.1, 0.85),
                threshold: values(n, 0.2, 1.0),
            };
        let first = layer(3, 12, false, &mut values);
        let second = layer(12, 9, true, &mut values);
        NetworkSpec {
            kind: NeuronKind::Spiking,
            input_channels: vec![Channel::GyroX, Channel::GyroY, Channel::GyroZ],
            output_channels: vec![Channel::Roll, Channel::Pitch],
            input_scale: vec![1.0, 0.5, 2.0],
            output_scale: vec![0.25, 4.0],
            layers: vec![first, second],
            readout_by_source: values(9 * 2, 1.0, 0.0),
        }
    }

    #[test]
    fn dense_and_event_driven_agree_exactly() {
        for seed in [1, 7, 99] {
            let buffer = artifact(random_network(seed));
            let network = buffer.parse().unwrap().estimator().unwrap();
            let (mut dense, mut event) = (
                DenseSnn::new(network, LifVecs::new(21)).unwrap(),
                EventSnn::new(network, LifArrays::<21>::new()).unwrap(),
            );
            let mut spikes = 0;
            for t in 0..500 {
                let phase = t as f32 * 0.1;
                let input = signals(&[libm::sinf(phase) * 1.5 + 0.5, libm::cosf(phase * 0.7), 0.3]);
                let (mut a, mut b) = ([0.0_f32; MAX_IO], [0.0_f32; MAX_IO]);
                dense.step(&input, &mut a);
                event.step(&input, &mut b);
                assert_eq!(a, b, "seed {seed} step {t}");
                assert_eq!((dense.activity(0), dense.activity(1)), (event.activity(0), event.activity(1)));
                spikes += event.activity(1);
            }
            assert!(spikes > 100, "seed {seed}: the test network must spike ({spikes})");
        }
    }

    #[test]
    fn state_bytes_are_the_fixed_size_storage() {
        assert_eq!(LifArrays::<150, f32>::new().state_bytes(), core::mem::size_of::<LifArrays<150>>());
        assert_eq!(LifVecs::<f32>::new(150).state_bytes(), core::mem::size_of::<LifArrays<150>>());
        assert_eq!(LifVecs::<i32>::new(150).state_bytes(), core::mem::size_of::<LifArrays<150, i32>>());
        assert_eq!(AnnArrays::<130>::new().state_bytes(), core::mem::size_of::<AnnArrays<130>>());
        assert_eq!(AnnVecs::new(130).state_bytes(), core::mem::size_of::<AnnArrays<130>>());
    }
}
