//! NIR (the Neuromorphic Intermediate Representation) in and out: a trained spiking network
//! as a NIR graph in HDF5, the file format snnTorch, Norse, Spyx, Rockpool and Sinabs read
//! and write, and a NIR graph of that shape back into a network of this crate.
//!
//! # The mapping, at the onboard step `dt`
//!
//! This crate's CUBA-LIF neuron is discrete: per step,
//! `i ← a_i·i + W·u + R·s`, `v ← a_v·v·(1 − s) + i`, `s ← [v > θ]`. NIR's `CubaLIF` is
//! continuous: `τ_syn·di/dt = −i + w_in·x`, `τ_mem·dv/dt = v_leak − v + r·i`, spike when
//! `v > v_threshold`, then `v ← v_reset`. Integrated over one step of `dt` with the current
//! that step's input produced (snnTorch's `Synaptic` and Norse's box `CubaLIF` step exactly
//! so), the continuous model is the discrete one with
//!
//! | this crate | NIR |
//! |---|---|
//! | `a_i` | `tau_syn = dt / (1 − a_i)` |
//! | `a_v` | `tau_mem = dt / (1 − a_v)` |
//! | input gain 1 | `w_in = tau_syn / dt` (so `w_in·dt/tau_syn = 1`) |
//! | voltage gain 1 | `r = tau_mem / dt` (so `r·dt/tau_mem = 1`) |
//! | `θ` | `v_threshold` |
//! | decay to 0, hard reset to 0 | `v_leak = 0`, `v_reset = 0` |
//! | `W` (`[neurons, inputs]`), `R` | `Linear` nodes; `R` on the edge neuron → `R` → neuron |
//!
//! What does not map exactly, and how it is handled:
//! - The fresh current enters the voltage in the step it arrives. A forward-Euler reading of
//!   NIR's equations would let it in one step later (a one-step delay per layer, two around
//!   a recurrent loop); readers that step the Euler way compute another network.
//! - The reset: this crate multiplies the next step's leak by `1 − s`, which is NIR's reset
//!   to `v_reset = 0` in the step of the spike. Other `v_reset` or `v_leak` are refused on
//!   import (snn-infer's neuron has neither).
//! - On import, a neuron's gains `w_in·dt/tau_syn` and `r·dt/tau_mem` other than 1 are
//!   folded into its incoming weights (input and recurrent rows): the same spikes, up to
//!   rounding. Within 1e-6 of 1 they are taken as 1 (the rounding of the stored constants).
//! - Leaks are stored as time constants in f64, so `a → τ → a` returns the same f32; the
//!   import then finds the f32 parameter whose sigmoid is that leak.
//! - The scale vectors `c_x`, `c_y` (the network sees `x·c_x` and produces `y·c_y`) and
//!   the channel names travel as graph metadata; NIR's own nodes stay the network's.
//! - NIR has no ReLU unit, so the ANN baseline has no NIR form (refused, naming the key).

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::Path;

use burn::module::Param;
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor, TensorData};
use datagen::atomic::write_atomically;
use hdf5_pure::{File, FileBuilder, GroupBuilder};

use crate::config::Resolved;
use crate::error::{Error, Result};
use crate::model::{HiddenLayer, Network, NeuronKind, SpikingLayer};
use crate::train::to_host;

/// The NIR release whose HDF5 layout this module writes (the Python `nir` package's
/// `nir.write`).
pub const NIR_VERSION: &str = "1.0.8";

/// The onboard step (100 Hz), for graphs that do not say theirs.
pub const DEFAULT_DT_S: f64 = 0.01;

/// Gains within this of 1 are 1 (the rounding of stored time constants).
pub const UNIT_GAIN_TOLERANCE: f64 = 1e-6;

/// A dense matrix, row-major `[rows, cols]` (NIR's `weight` is `[outputs, inputs]`).
#[derive(Debug, Clone, PartialEq)]
pub struct Matrix {
    pub rows: usize,
    pub cols: usize,
    pub values: Vec<f32>,
}

/// NIR's `CubaLIF`: per-neuron parameters, seconds and NIR's voltage units.
#[derive(Debug, Clone, PartialEq)]
pub struct CubaLif {
    pub tau_syn_s: Vec<f64>,
    pub tau_mem_s: Vec<f64>,
    pub r: Vec<f64>,
    pub v_leak: Vec<f64>,
    pub v_threshold: Vec<f64>,
    pub v_reset: Vec<f64>,
    pub w_in: Vec<f64>,
}

/// The NIR nodes snn-infer's networks are made of.
#[derive(Debug, Clone, PartialEq)]
pub enum Node {
    Input {
        size: usize,
    },
    Output {
        size: usize,
    },
    Linear(Matrix),
    /// A `Linear` with a bias; only a zero bias maps (the projections are bias-free).
    Affine(Matrix, Vec<f32>),
    CubaLif(CubaLif),
}

/// What travels beside the nodes: the onboard step and the network's units.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Metadata {
    pub dt_s: Option<f64>,
    pub input_channels: Vec<String>,
    pub output_channels: Vec<String>,
    pub input_scale: Vec<f32>,
    pub output_scale: Vec<f32>,
}

/// A NIR graph: named nodes and the edges between them (nested graphs flattened, their
/// nodes named `outer.inner`).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Graph {
    pub nodes: BTreeMap<String, Node>,
    pub edges: Vec<(String, String)>,
    pub metadata: Metadata,
}

/// One hidden layer as the discrete neuron uses it.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteLayer {
    /// `[neurons, inputs]`, gains folded in.
    pub input_weight: Matrix,
    pub recurrent_weight: Option<Matrix>,
    pub current_leak: Vec<f32>,
    pub voltage_leak: Vec<f32>,
    pub threshold: Vec<f32>,
    /// Largest `|gain − 1|` folded into this layer's weights (0 when none was).
    pub folded_gain: f64,
}

/// A NIR graph read as a chain `Input → (Linear → CubaLIF [↺ Linear])+ → Linear → Output`.
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    pub inputs: usize,
    pub layers: Vec<DiscreteLayer>,
    /// `[outputs, last hidden]`.
    pub readout: Matrix,
}

fn node_error(path: &Path, node: &str, message: impl std::fmt::Display) -> Error {
    Error::file(path, format!("node `{node}`: {message}"))
}

impl Graph {
    /// The graph of a trained spiking network at step `dt_s`, with its units as metadata.
    pub fn of_network(resolved: &Resolved, model: &Network, dt_s: f64) -> Result<Graph> {
        if resolved.config.model.neuron != NeuronKind::Spiking {
            return Err(Error::key(
                &resolved.path,
                "model.neuron",
                "NIR has no ReLU unit: only spiking networks have a NIR form",
            ));
        }
        let data = &resolved.config.data;
        let mut graph = Graph {
            metadata: Metadata {
                dt_s: Some(dt_s),
                input_channels: data.inputs.clone(),
                output_channels: data.targets.clone(),
                input_scale: data.input_scale.clone(),
                output_scale: data.target_scale.clone(),
            },
            ..Graph::default()
        };
        let inputs = data.inputs.len();
        graph.nodes.insert("input".into(), Node::Input { size: inputs });
        let mut previous = "input".to_owned();
        for (index, layer) in model.layers.iter().enumerate() {
            let HiddenLayer::Spiking(layer) = layer else { unreachable!("a spiking network's layers spike") };
            let (input, recurrent) = (&layer.input_weight, layer.recurrent_weight.as_ref());
            let (a_i, a_v, theta) = layer.constants();
            let (a_i, a_v, theta) = (to_host(a_i), to_host(a_v), to_host(theta));
            // NIR's time constant τ = dt/(1 − a) is finite and longer than dt only for a leak in
            // (0, 1); a sigmoid saturated to exactly 1 in f32 (no decay) has none, and the
            // graph would not read back.
            let tau = |a: &[f32], kind: &str| -> Result<Vec<f64>> {
                a.iter()
                    .enumerate()
                    .map(|(j, &a)| match a > 0.0 && a < 1.0 {
                        true => Ok(dt_s / (1.0 - f64::from(a))),
                        false => Err(Error::file(
                            &resolved.path,
                            format!(
                                "layer {index}, neuron {j}: its {kind} leak is {a}, which has no NIR time constant \
                                 (τ = dt/(1 − a) needs 0 < a < 1)"
                            ),
                        )),
                    })
                    .collect()
            };
            let (tau_syn_s, tau_mem_s) = (tau(&a_i, "current")?, tau(&a_v, "voltage")?);
            let zeros = vec![0.0; theta.len()];
            let lif = CubaLif {
                w_in: tau_syn_s.iter().map(|t| t / dt_s).collect(),
                r: tau_mem_s.iter().map(|t| t / dt_s).collect(),
                tau_syn_s,
                tau_mem_s,
                v_leak: zeros.clone(),
                v_threshold: theta.iter().map(|&t| f64::from(t)).collect(),
                v_reset: zeros,
            };
            let (projection, neuron) = (format!("layer{index}_input"), format!("layer{index}_lif"));
            graph.nodes.insert(projection.clone(), Node::Linear(matrix(input.val())));
            graph.nodes.insert(neuron.clone(), Node::CubaLif(lif));
            graph.edges.push((previous, projection.clone()));
            graph.edges.push((projection, neuron.clone()));
            if let Some(r) = recurrent {
                let name = format!("layer{index}_recurrent");
                graph.nodes.insert(name.clone(), Node::Linear(matrix(r.val())));
                graph.edges.push((neuron.clone(), name.clone()));
                graph.edges.push((name, neuron.clone()));
            }
            previous = neuron;
        }
        graph.nodes.insert("readout".into(), Node::Linear(matrix(model.readout.val())));
        graph.nodes.insert("output".into(), Node::Output { size: data.targets.len() });
        graph.edges.push((previous, "readout".into()));
        graph.edges.push(("readout".into(), "output".into()));
        Ok(graph)
    }

    /// Writes the graph as NIR's HDF5 layout (`version`, and the graph under `node`),
    /// atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        let mut file = FileBuilder::new();
        file.create_dataset("version").with_vlen_strings(&[NIR_VERSION]).with_shape(&[]);
        let mut root = file.create_group("node");
        root.create_dataset("type").with_vlen_strings(&["NIRGraph"]).with_shape(&[]);
        let flat: Vec<&str> = self.edges.iter().flat_map(|(a, b)| [a.as_str(), b.as_str()]).collect();
        root.create_dataset("edges").with_vlen_strings(&flat).with_shape(&[self.edges.len() as u64, 2]);
        let mut nodes = root.create_group("nodes");
        for (name, node) in &self.nodes {
            let mut group = nodes.create_group(name);
            write_node(&mut group, node);
            nodes.add_group(group.finish());
        }
        root.add_group(nodes.finish());
        let m = &self.metadata;
        let mut metadata = root.create_group("metadata");
        if let Some(dt) = m.dt_s {
            metadata.create_dataset("dt").with_f64_data(&[dt]).with_shape(&[]);
        }
        for (key, names) in [("input_channels", &m.input_channels), ("output_channels", &m.output_channels)] {
            if !names.is_empty() {
                let names: Vec<&str> = names.iter().map(String::as_str).collect();
                metadata.create_dataset(key).with_vlen_strings(&names);
            }
        }
        for (key, scale) in [("input_scale", &m.input_scale), ("output_scale", &m.output_scale)] {
            if !scale.is_empty() {
                metadata.create_dataset(key).with_f32_data(scale);
            }
        }
        metadata.create_dataset("producer").with_vlen_strings(&[concat!("snn-train ", env!("CARGO_PKG_VERSION"))]);
        root.add_group(metadata.finish());
        file.add_group(root.finish());
        let bytes = file.finish().map_err(|e| Error::file(path, format!("cannot encode the NIR graph: {e}")))?;
        write_atomically(path, |out| out.write_all(&bytes).map_err(|e| Error::io(path, e)))
    }

    /// Reads a NIR file; refuses, naming the file and the node, what is not a graph of the
    /// nodes snn-infer runs, or has missing, misshapen or non-finite parameters.
    pub fn read(path: &Path) -> Result<Graph> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let file =
            File::from_bytes(bytes).map_err(|e| Error::file(path, format!("not an HDF5 file (so not NIR): {e}")))?;
        let root = file
            .group("node")
            .map_err(|_| Error::file(path, "an HDF5 file but not NIR: it has no `node` group (the graph)"))?;
        let kind = string(path, "node", &root, "type")?;
        if kind != "NIRGraph" {
            return Err(node_error(path, "node", format!("the top node is a `{kind}`, not a `NIRGraph`")));
        }
        let mut graph = read_graph(path, "", &root)?;
        if root.groups().unwrap_or_default().iter().any(|g| g == "metadata") {
            let metadata = root.group("metadata").map_err(|e| node_error(path, "metadata", e))?;
            graph.metadata = read_metadata(path, &metadata)?;
        }
        Ok(graph)
    }

    /// The graph as a chain of layers at step `dt_s` (see the module docs), or why not.
    pub fn chain(&self, path: &Path, dt_s: f64) -> Result<Chain> {
        let mut successors: HashMap<&str, Vec<&str>> = HashMap::new();
        for (from, to) in &self.edges {
            for end in [from, to] {
                if !self.nodes.contains_key(end) {
                    return Err(Error::file(path, format!("edge `{from}` → `{to}`: there is no node `{end}`")));
                }
            }
            successors.entry(from).or_default().push(to);
        }
        let find = |wanted: fn(&Node) -> bool, what: &str| -> Result<&str> {
            let found: Vec<&str> = self.nodes.iter().filter(|(_, n)| wanted(n)).map(|(k, _)| k.as_str()).collect();
            match found[..] {
                [one] => Ok(one),
                _ => Err(Error::file(path, format!("needs one `{what}` node, has {}: {found:?}", found.len()))),
            }
        };
        let input = find(|n| matches!(n, Node::Input { .. }), "Input")?;
        find(|n| matches!(n, Node::Output { .. }), "Output")?;
        let Node::Input { size: inputs } = self.nodes[input] else { unreachable!() };
        let next = |name: &str, skip: Option<&str>| -> Result<&str> {
            let forward: Vec<&str> =
                successors.get(name).into_iter().flatten().copied().filter(|s| Some(*s) != skip).collect();
            match forward[..] {
                [one] => Ok(one),
                [] => Err(node_error(path, name, "leads nowhere (snn-infer runs Input → … → Output chains)")),
                _ => Err(node_error(path, name, format!("branches to {forward:?} (snn-infer runs chains)"))),
            }
        };
        // A neuron's recurrent projection: a weight node between the neuron and itself.
        let recurrent_of = |neuron: &str| -> Option<&str> {
            successors.get(neuron).into_iter().flatten().copied().find(|w| {
                matches!(self.nodes[*w], Node::Linear(_) | Node::Affine(..))
                    && successors.get(w).is_some_and(|s| s[..] == [neuron])
            })
        };
        let mut layers = Vec::new();
        let mut pending: Option<(&str, Matrix)> = None;
        let mut fan_in = inputs;
        let mut visited = HashSet::from([input]);
        let mut name = next(input, None)?;
        loop {
            if !visited.insert(name) {
                return Err(node_error(path, name, "is reached twice: the graph loops outside a neuron's recurrence"));
            }
            match &self.nodes[name] {
                Node::Linear(w) | Node::Affine(w, _) => {
                    let w = projection(path, name, &self.nodes[name], w)?;
                    if let Some((previous, _)) = pending {
                        return Err(node_error(path, name, format!("follows the projection `{previous}` directly")));
                    }
                    if w.cols != fan_in {
                        return Err(node_error(
                            path,
                            name,
                            format!("weight is [{}, {}] but its input has {fan_in} values", w.rows, w.cols),
                        ));
                    }
                    pending = Some((name, w));
                    name = next(name, None)?;
                }
                Node::CubaLif(lif) => {
                    let Some((_, input_weight)) = pending.take() else {
                        return Err(node_error(path, name, "a CubaLIF must follow a Linear projection"));
                    };
                    let neurons = lif.v_threshold.len();
                    if input_weight.rows != neurons {
                        return Err(node_error(
                            path,
                            name,
                            format!("{neurons} neurons, but its input projection has {} rows", input_weight.rows),
                        ));
                    }
                    let recurrent_name = recurrent_of(name);
                    let recurrent = match recurrent_name {
                        Some(r) => {
                            let (Node::Linear(w) | Node::Affine(w, _)) = &self.nodes[r] else { unreachable!() };
                            let w = projection(path, r, &self.nodes[r], w)?;
                            if (w.rows, w.cols) != (neurons, neurons) {
                                return Err(node_error(
                                    path,
                                    r,
                                    format!(
                                        "recurrent weight is [{}, {}], needs [{neurons}, {neurons}]",
                                        w.rows, w.cols
                                    ),
                                ));
                            }
                            visited.insert(r);
                            Some(w)
                        }
                        None => None,
                    };
                    layers.push(discrete(path, name, lif, dt_s, input_weight, recurrent)?);
                    fan_in = neurons;
                    name = next(name, recurrent_name)?;
                }
                Node::Output { size } => {
                    let Some((_, readout)) = pending.take() else {
                        return Err(node_error(path, name, "the output must follow a Linear readout"));
                    };
                    if readout.rows != *size {
                        return Err(node_error(
                            path,
                            name,
                            format!("{size} outputs, but the readout has {} rows", readout.rows),
                        ));
                    }
                    if layers.is_empty() {
                        return Err(node_error(path, name, "no CubaLIF layer before the output"));
                    }
                    if let Some(extra) = self.nodes.keys().find(|k| !visited.contains(k.as_str())) {
                        return Err(node_error(path, extra, "is not on the chain from the input to the output"));
                    }
                    return Ok(Chain { inputs, layers, readout });
                }
                Node::Input { .. } => return Err(node_error(path, name, "a second input on the chain")),
            }
        }
    }
}

fn matrix(t: Tensor<2>) -> Matrix {
    let [rows, cols] = t.dims();
    Matrix { rows, cols, values: to_host(t) }
}

/// A projection's weight, refusing a non-zero bias.
fn projection(path: &Path, name: &str, node: &Node, weight: &Matrix) -> Result<Matrix> {
    if let Node::Affine(_, bias) = node
        && let Some(i) = bias.iter().position(|&b| b != 0.0)
    {
        return Err(node_error(
            path,
            name,
            format!("bias[{i}] = {} ≠ 0: snn-infer's projections are bias-free", bias[i]),
        ));
    }
    Ok(weight.clone())
}

/// A CubaLIF at step `dt_s` as the discrete neuron, its gains folded into the weights.
fn discrete(
    path: &Path,
    name: &str,
    lif: &CubaLif,
    dt_s: f64,
    mut input_weight: Matrix,
    mut recurrent_weight: Option<Matrix>,
) -> Result<DiscreteLayer> {
    let neurons = lif.v_threshold.len();
    let leak = |taus: &[f64], key: &str| -> Result<Vec<f32>> {
        taus.iter()
            .enumerate()
            .map(|(j, &tau)| {
                let a = 1.0 - dt_s / tau;
                if tau > dt_s && a < 1.0 {
                    Ok(a as f32)
                } else {
                    Err(node_error(
                        path,
                        name,
                        format!(
                            "{key}[{j}] = {tau:e} s is not longer than dt = {dt_s:e} s, so its leak per step \
                             1 − dt/{key} is not in (0, 1); was the file written for another dt (--dt)?"
                        ),
                    ))
                }
            })
            .collect()
    };
    let current_leak = leak(&lif.tau_syn_s, "tau_syn")?;
    let voltage_leak = leak(&lif.tau_mem_s, "tau_mem")?;
    for (key, values) in [("v_leak", &lif.v_leak), ("v_reset", &lif.v_reset)] {
        if let Some(j) = values.iter().position(|&v| v != 0.0) {
            return Err(node_error(
                path,
                name,
                format!("{key}[{j}] = {} ≠ 0: snn-infer's neuron decays and resets to 0", values[j]),
            ));
        }
    }
    if let Some(j) = lif.v_threshold.iter().position(|&t| t < 0.0) {
        return Err(node_error(path, name, format!("v_threshold[{j}] = {} < 0", lif.v_threshold[j])));
    }
    let mut folded_gain: f64 = 0.0;
    for j in 0..neurons {
        let gain = lif.w_in[j] * dt_s / lif.tau_syn_s[j] * lif.r[j] * dt_s / lif.tau_mem_s[j];
        if (gain - 1.0).abs() <= UNIT_GAIN_TOLERANCE {
            continue;
        }
        if !gain.is_finite() {
            return Err(node_error(
                path,
                name,
                format!("neuron {j}'s input gain w_in·r·dt²/(tau_syn·tau_mem) is {gain}"),
            ));
        }
        folded_gain = folded_gain.max((gain - 1.0).abs());
        for w in std::iter::once(&mut input_weight).chain(recurrent_weight.as_mut()) {
            for value in &mut w.values[j * w.cols..(j + 1) * w.cols] {
                *value = (f64::from(*value) * gain) as f32;
            }
        }
    }
    Ok(DiscreteLayer {
        input_weight,
        recurrent_weight,
        current_leak,
        voltage_leak,
        threshold: lif.v_threshold.iter().map(|&t| t as f32).collect(),
        folded_gain,
    })
}

fn write_node(group: &mut GroupBuilder, node: &Node) {
    let kind = match node {
        Node::Input { .. } => "Input",
        Node::Output { .. } => "Output",
        Node::Linear(_) => "Linear",
        Node::Affine(..) => "Affine",
        Node::CubaLif(_) => "CubaLIF",
    };
    group.create_dataset("type").with_vlen_strings(&[kind]).with_shape(&[]);
    match node {
        Node::Input { size } | Node::Output { size } => {
            group.create_dataset("shape").with_i64_data(&[*size as i64]);
        }
        Node::Linear(w) | Node::Affine(w, _) => {
            group.create_dataset("weight").with_f32_data(&w.values).with_shape(&[w.rows as u64, w.cols as u64]);
            if let Node::Affine(_, bias) = node {
                group.create_dataset("bias").with_f32_data(bias);
            }
        }
        Node::CubaLif(lif) => {
            for (key, values) in lif_parameters(lif) {
                group.create_dataset(key).with_f64_data(values);
            }
        }
    }
}

fn lif_parameters(lif: &CubaLif) -> [(&'static str, &Vec<f64>); 7] {
    [
        ("tau_syn", &lif.tau_syn_s),
        ("tau_mem", &lif.tau_mem_s),
        ("r", &lif.r),
        ("v_leak", &lif.v_leak),
        ("v_threshold", &lif.v_threshold),
        ("v_reset", &lif.v_reset),
        ("w_in", &lif.w_in),
    ]
}

fn string(path: &Path, node: &str, group: &hdf5_pure::Group, key: &str) -> Result<String> {
    let dataset = group.dataset(key).map_err(|_| node_error(path, node, format!("missing `{key}`")))?;
    let values = dataset.read_string().map_err(|e| node_error(path, node, format!("`{key}` is not text: {e}")))?;
    match &values[..] {
        [one] => Ok(one.clone()),
        _ => Err(node_error(path, node, format!("`{key}` holds {} strings, not one", values.len()))),
    }
}

/// A numeric parameter: its shape and finite values.
fn numbers(path: &Path, node: &str, group: &hdf5_pure::Group, key: &str) -> Result<(Vec<u64>, Vec<f64>)> {
    let dataset = group.dataset(key).map_err(|_| node_error(path, node, format!("missing parameter `{key}`")))?;
    let shape = dataset.shape().map_err(|e| node_error(path, node, format!("`{key}`: {e}")))?;
    let values = dataset.read_f64().map_err(|e| node_error(path, node, format!("`{key}` is not numeric: {e}")))?;
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(node_error(path, node, format!("`{key}`[{i}] = {} is not finite", values[i])));
    }
    Ok((shape, values))
}

fn vector(path: &Path, node: &str, group: &hdf5_pure::Group, key: &str) -> Result<Vec<f64>> {
    let (shape, values) = numbers(path, node, group, key)?;
    if shape.len() > 1 {
        return Err(node_error(path, node, format!("`{key}` has shape {shape:?}, needs one value per neuron")));
    }
    Ok(values)
}

fn weight(path: &Path, node: &str, group: &hdf5_pure::Group) -> Result<Matrix> {
    let (shape, values) = numbers(path, node, group, "weight")?;
    let [rows, cols] = shape[..] else {
        return Err(node_error(path, node, format!("`weight` has shape {shape:?}, needs [outputs, inputs]")));
    };
    let values: Vec<f32> = values.iter().map(|&v| v as f32).collect();
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(node_error(path, node, format!("`weight`[{i}] overflows f32")));
    }
    Ok(Matrix { rows: rows as usize, cols: cols as usize, values })
}

fn size(path: &Path, node: &str, group: &hdf5_pure::Group) -> Result<usize> {
    let (_, shape) = numbers(path, node, group, "shape")?;
    match shape[..] {
        [n] if n >= 1.0 && n.fract() == 0.0 => Ok(n as usize),
        _ => Err(node_error(path, node, format!("`shape` {shape:?}: snn-infer's inputs and outputs are vectors"))),
    }
}

fn read_node(path: &Path, name: &str, group: &hdf5_pure::Group) -> Result<Node> {
    let kind = string(path, name, group, "type")?;
    Ok(match kind.as_str() {
        "Input" => Node::Input { size: size(path, name, group)? },
        "Output" => Node::Output { size: size(path, name, group)? },
        "Linear" => Node::Linear(weight(path, name, group)?),
        "Affine" => {
            let w = weight(path, name, group)?;
            let bias: Vec<f32> = vector(path, name, group, "bias")?.iter().map(|&b| b as f32).collect();
            if bias.len() != w.rows {
                return Err(node_error(path, name, format!("{} biases for {} rows", bias.len(), w.rows)));
            }
            Node::Affine(w, bias)
        }
        "CubaLIF" => {
            let get = |key| vector(path, name, group, key);
            let v_threshold = get("v_threshold")?;
            let n = v_threshold.len();
            let optional = |key, default: f64| -> Result<Vec<f64>> {
                if group.datasets().unwrap_or_default().iter().any(|d| d == key) {
                    get(key)
                } else {
                    Ok(vec![default; n])
                }
            };
            let lif = CubaLif {
                tau_syn_s: get("tau_syn")?,
                tau_mem_s: get("tau_mem")?,
                r: get("r")?,
                v_leak: get("v_leak")?,
                v_reset: optional("v_reset", 0.0)?,
                w_in: optional("w_in", 1.0)?,
                v_threshold,
            };
            for (key, values) in lif_parameters(&lif) {
                if values.len() != n {
                    return Err(node_error(
                        path,
                        name,
                        format!("`{key}` has {} values, `v_threshold` {n}", values.len()),
                    ));
                }
            }
            Node::CubaLif(lif)
        }
        other => {
            return Err(node_error(
                path,
                name,
                format!(
                    "type `{other}` cannot run on snn-infer (it runs Input, Linear, Affine with zero bias, CubaLIF \
                     and Output)"
                ),
            ));
        }
    })
}

/// The nodes and edges of a graph group, nested graphs flattened into `prefix`.
fn read_graph(path: &Path, prefix: &str, group: &hdf5_pure::Group) -> Result<Graph> {
    let here = if prefix.is_empty() { "node".to_owned() } else { prefix.trim_end_matches('.').to_owned() };
    let edges = group.dataset("edges").map_err(|_| node_error(path, &here, "a NIRGraph without `edges`"))?;
    let flat = edges.read_string().map_err(|e| node_error(path, &here, format!("`edges` are not names: {e}")))?;
    if flat.len() % 2 != 0 {
        return Err(node_error(path, &here, "`edges` is not a list of [from, to] pairs"));
    }
    let mut graph = Graph {
        edges: flat.chunks(2).map(|p| (format!("{prefix}{}", p[0]), format!("{prefix}{}", p[1]))).collect(),
        ..Graph::default()
    };
    let nodes = group.group("nodes").map_err(|_| node_error(path, &here, "a NIRGraph without `nodes`"))?;
    for name in nodes.groups().map_err(|e| node_error(path, &here, e))? {
        let full = format!("{prefix}{name}");
        let node = nodes.group(&name).map_err(|e| node_error(path, &full, e))?;
        if string(path, &full, &node, "type")? == "NIRGraph" {
            let inner = read_graph(path, &format!("{full}."), &node)?;
            splice(path, &mut graph, &full, inner)?;
        } else {
            graph.nodes.insert(full.clone(), read_node(path, &full, &node)?);
        }
    }
    Ok(graph)
}

/// Replaces the node `name` of `graph` by the flattened subgraph `inner`: edges into it go
/// to what its Input feeds, edges out of it leave from what feeds its Output.
fn splice(path: &Path, graph: &mut Graph, name: &str, inner: Graph) -> Result<()> {
    let only = |wanted: fn(&Node) -> bool, what: &str| -> Result<String> {
        let found: Vec<&String> = inner.nodes.iter().filter(|(_, n)| wanted(n)).map(|(k, _)| k).collect();
        match found[..] {
            [one] => Ok(one.clone()),
            _ => Err(node_error(path, name, format!("a nested graph needs one `{what}`, has {}", found.len()))),
        }
    };
    let (input, output) =
        (only(|n| matches!(n, Node::Input { .. }), "Input")?, only(|n| matches!(n, Node::Output { .. }), "Output")?);
    let entries: Vec<String> = inner.edges.iter().filter(|(a, _)| *a == input).map(|(_, b)| b.clone()).collect();
    let exits: Vec<String> = inner.edges.iter().filter(|(_, b)| *b == output).map(|(a, _)| a.clone()).collect();
    let mut edges = Vec::new();
    for (from, to) in graph.edges.drain(..) {
        match (from == name, to == name) {
            (false, false) => edges.push((from, to)),
            (false, true) => edges.extend(entries.iter().map(|e| (from.clone(), e.clone()))),
            (true, false) => edges.extend(exits.iter().map(|e| (e.clone(), to.clone()))),
            (true, true) => return Err(node_error(path, name, "a nested graph feeds itself")),
        }
    }
    edges.extend(inner.edges.into_iter().filter(|(a, b)| *a != input && *b != output));
    graph.edges = edges;
    graph.nodes.extend(inner.nodes.into_iter().filter(|(k, _)| *k != input && *k != output));
    Ok(())
}

fn read_metadata(path: &Path, group: &hdf5_pure::Group) -> Result<Metadata> {
    let keys = group.datasets().map_err(|e| node_error(path, "metadata", e))?;
    let has = |key: &str| keys.iter().any(|k| k == key);
    let mut metadata = Metadata::default();
    if has("dt") {
        let (_, dt) = numbers(path, "metadata", group, "dt")?;
        match dt[..] {
            [dt] if dt > 0.0 => metadata.dt_s = Some(dt),
            _ => return Err(node_error(path, "metadata", format!("`dt` {dt:?} is not one step > 0 s"))),
        }
    }
    for (key, field) in
        [("input_channels", &mut metadata.input_channels), ("output_channels", &mut metadata.output_channels)]
    {
        if has(key) {
            let dataset = group.dataset(key).map_err(|e| node_error(path, "metadata", e))?;
            *field = dataset.read_string().map_err(|e| node_error(path, "metadata", format!("`{key}`: {e}")))?;
        }
    }
    for (key, field) in [("input_scale", &mut metadata.input_scale), ("output_scale", &mut metadata.output_scale)] {
        if has(key) {
            *field = vector(path, "metadata", group, key)?.iter().map(|&v| v as f32).collect();
        }
    }
    Ok(metadata)
}

/// The f32 parameters whose sigmoid (Burn's, on `device`) is each leak: the logit, nudged by
/// ulps until the sigmoid matches. Returns them and how many matched exactly.
fn leak_parameters(leaks: &[f32], device: &Device) -> (Vec<f32>, usize) {
    let mut p: Vec<f32> = leaks.iter().map(|&a| (f64::from(a) / (1.0 - f64::from(a))).ln() as f32).collect();
    let sig = |p: &[f32]| to_host(sigmoid(Tensor::<1>::from_data(TensorData::new(p.to_vec(), [p.len()]), device)));
    for _ in 0..16 {
        let s = sig(&p);
        let mut changed = false;
        for ((p, s), a) in p.iter_mut().zip(&s).zip(leaks) {
            if s != a {
                *p = if s < a { p.next_up() } else { p.next_down() };
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    let exact = sig(&p).iter().zip(leaks).filter(|(s, a)| s == a).count();
    (p, exact)
}

/// What an import did: the network, and how exact its leaks are.
#[derive(Debug)]
pub struct Imported {
    pub network: Network,
    /// Leak parameters whose sigmoid is the file's leak exactly, and how many leaks.
    pub exact_leaks: (usize, usize),
    /// Largest `|gain − 1|` folded into weights.
    pub folded_gain: f64,
}

/// The chain as a network of `resolved`'s shape: refuses, naming the node or the key, what
/// does not fit the config (layer sizes, recurrence, channels, units).
pub fn into_network(
    path: &Path,
    graph: &Graph,
    chain: Chain,
    resolved: &Resolved,
    device: &Device,
) -> Result<Imported> {
    let c = &resolved.config;
    let key =
        |key: &str, message: String| Error::key(&resolved.path, key, format!("{message} (in {})", path.display()));
    if c.model.neuron != NeuronKind::Spiking {
        return Err(key("model.neuron", "must be `spiking`: a NIR CubaLIF graph is a spiking network".into()));
    }
    if chain.inputs != c.data.inputs.len() {
        return Err(key("data.inputs", format!("{} channels, the graph takes {}", c.data.inputs.len(), chain.inputs)));
    }
    if chain.readout.rows != c.data.targets.len() {
        return Err(key(
            "data.targets",
            format!("{} channels, the graph gives {}", c.data.targets.len(), chain.readout.rows),
        ));
    }
    let sizes: Vec<usize> = chain.layers.iter().map(|l| l.threshold.len()).collect();
    if sizes != c.model.hidden {
        return Err(key("model.hidden", format!("is {:?}, the graph's layers are {sizes:?}", c.model.hidden)));
    }
    let recurrent: Vec<bool> = chain.layers.iter().map(|l| l.recurrent_weight.is_some()).collect();
    if recurrent != c.model.recurrent {
        return Err(key(
            "model.recurrent",
            format!("is {:?}, the graph's layers are {recurrent:?}", c.model.recurrent),
        ));
    }
    let m = &graph.metadata;
    let units = [
        ("input_channels", "data.inputs", !m.input_channels.is_empty() && m.input_channels != c.data.inputs),
        ("output_channels", "data.targets", !m.output_channels.is_empty() && m.output_channels != c.data.targets),
        ("input_scale", "data.input_scale", !m.input_scale.is_empty() && m.input_scale != c.data.input_scale),
        ("output_scale", "data.target_scale", !m.output_scale.is_empty() && m.output_scale != c.data.target_scale),
    ];
    if let Some((meta, config_key, _)) = units.iter().find(|(_, _, differs)| *differs) {
        return Err(key(
            config_key,
            format!("differs from the graph's metadata `{meta}`: it was trained in other units"),
        ));
    }
    let param2 = |m: &Matrix| Param::from_data(TensorData::new(m.values.clone(), [m.rows, m.cols]), device);
    let param1 = |v: Vec<f32>| {
        let n = v.len();
        Param::from_data(TensorData::new(v, [n]), device)
    };
    let mut exact = (0, 0);
    let mut folded_gain: f64 = 0.0;
    let layers = chain
        .layers
        .iter()
        .map(|l| {
            let (current_leak, exact_i) = leak_parameters(&l.current_leak, device);
            let (voltage_leak, exact_v) = leak_parameters(&l.voltage_leak, device);
            exact = (exact.0 + exact_i + exact_v, exact.1 + 2 * l.threshold.len());
            folded_gain = folded_gain.max(l.folded_gain);
            HiddenLayer::Spiking(SpikingLayer {
                input_weight: param2(&l.input_weight),
                recurrent_weight: l.recurrent_weight.as_ref().map(param2),
                current_leak: param1(current_leak),
                voltage_leak: param1(voltage_leak),
                threshold: param1(l.threshold.clone()),
            })
        })
        .collect();
    let network = Network { layers, readout: param2(&chain.readout), surrogate_slope: c.model.surrogate_slope };
    Ok(Imported { network, exact_leaks: exact, folded_gain })
}
