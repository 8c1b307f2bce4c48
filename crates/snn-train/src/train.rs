//! The training loop: Adam with global gradient-norm clipping, per-epoch validation in
//! physical units, `metrics.csv`, atomic checkpoints every epoch, the best kept, resume.
//!
//! Determinism: the network is initialised from the seed, each epoch's window order from
//! (seed, epoch), and the fused kernels sum in a fixed order, so the same config and seed
//! give bit-identical weights — also across an interruption and `--resume` — on one
//! machine and, with the default deterministic products, on any x86-64 CPU ([`crate::simd`]).

use std::path::{Path, PathBuf};

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use datagen::atomic::write_atomically;
use datagen::dataset::Split;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use crate::config::Resolved;
use crate::dataset::{Batch, ResolvedDataset, Unused, WindowSet};
use crate::error::{Error, Result};
use crate::model::{HiddenLayer, Loop, Network};

const CHECKPOINT: &str = "checkpoint.bin";
const BEST: &str = "best.bin";
const METRICS: &str = "metrics.csv";
const MAGIC: &[u8; 8] = b"SNNCKPT1";

/// One epoch's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    pub epoch: usize,
    /// 1, or 2 for a fine-tune epoch (whose loss has the fine-tune's terms).
    #[serde(default = "first_phase")]
    pub phase: usize,
    pub train_loss: f64,
    /// Over the validated datasets, weighted as they are sampled.
    pub validation_loss: f64,
    /// Per target channel, physical units, over every validation row.
    pub validation_rmse: Vec<f64>,
    /// Per dataset, when the config has several (a real-flight figure is never averaged away).
    #[serde(default)]
    pub validation_by_dataset: Vec<DatasetValidation>,
    /// Mean spike rate of each hidden layer over the validation windows (spikes per
    /// neuron-step); empty for a ReLU network.
    #[serde(default)]
    pub validation_spike_rates: Vec<f64>,
    pub wall_s: f64,
}

/// One dataset's validation figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetValidation {
    pub dataset: String,
    pub loss: f64,
    pub rmse: Vec<f64>,
}

/// Loss and per-channel RMSE of a window set.
#[derive(Debug, Clone, PartialEq)]
pub struct SetEvaluation {
    pub loss: f64,
    /// Per target channel, physical units, over the rows after the loss warm-up.
    pub rmse: Vec<f64>,
    /// Rows scored.
    pub rows: usize,
    /// Mean spike rate of each hidden layer over every step of the windows (empty for ReLU).
    pub spike_rates: Vec<f64>,
}

/// What a checkpoint records besides the weights and the optimiser state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct RunState {
    /// The run's identity (see [`run_identity`]): a resume must match it.
    config: String,
    /// Epochs completed.
    epochs_done: usize,
    best_validation_loss: f64,
    best_epoch: usize,
    metrics: Vec<EpochMetrics>,
    /// Mean training loss of the first epoch (the divergence reference).
    reference_loss: Option<f64>,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainSummary {
    pub metrics: Vec<EpochMetrics>,
    pub best_epoch: usize,
    pub run_dir: PathBuf,
}

fn first_phase() -> usize {
    1
}

/// Batches of a window set as tensors on `device`.
pub fn batch_tensors(batch: &Batch, inputs: usize, targets: usize, device: &Device) -> (Tensor<3>, Tensor<3>) {
    let x = Tensor::<3>::from_data(TensorData::new(batch.inputs.clone(), [batch.batch, batch.steps, inputs]), device);
    let y = Tensor::<3>::from_data(TensorData::new(batch.targets.clone(), [batch.batch, batch.steps, targets]), device);
    (x, y)
}

/// A tensor's values on the host.
pub fn to_host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().expect("f32 tensors")
}

/// Scales the gradient so that its global L2 norm is at most `max_norm` (PyTorch's
/// `clip_grad_norm_`; Burn's own clipping works per parameter tensor). Returns the norm
/// before clipping.
fn clip_global_norm(model: &Network, grads: &mut GradientsParams, max_norm: f32) -> f32 {
    struct Norm<'a> {
        grads: &'a mut GradientsParams,
        squares: f64,
        scale: Option<f32>,
    }
    impl ModuleVisitor for Norm<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let Some(g) = self.grads.remove::<D>(param.id) else { return };
            match self.scale {
                None => {
                    self.squares += f64::from(g.clone().powi_scalar(2).sum().into_scalar::<f32>());
                    self.grads.register::<D>(param.id, g);
                }
                Some(scale) => self.grads.register::<D>(param.id, g.mul_scalar(scale)),
            }
        }
    }
    let mut visitor = Norm { grads, squares: 0.0, scale: None };
    model.visit(&mut visitor);
    let norm = visitor.squares.sqrt() as f32;
    if max_norm > 0.0 && norm > max_norm {
        visitor.scale = Some(max_norm / (norm + 1e-6));
        model.visit(&mut visitor);
    }
    norm
}

/// One batch's training loss as the training loop computes it: `loss` (with the dataset's
/// channel weights) on the forward of `x`, or with `contraction` its terms on `x` and `x` plus
/// the batch's noise (scaled, `[batch, steps, inputs]`; see [`crate::contraction`]), plus the
/// spike-rate penalty of the forward's hidden layers; and that forward.
pub fn batch_loss(
    model: &Network,
    x: Tensor<3>,
    y: Tensor<3>,
    channel_weight: Option<&[f32]>,
    loss: &crate::loss::LossConfig,
    sparsity: &crate::loss::SparsityConfig,
    contraction: Option<(&crate::contraction::ContractionConfig, Tensor<3>)>,
) -> (Tensor<1>, crate::model::Forward) {
    let (forward, task) = match contraction {
        None => {
            let forward = model.forward_with(x, Loop::Fused);
            let task = loss.weighted_loss(forward.output.clone(), y, channel_weight);
            (forward, task)
        }
        Some((contraction, noise)) if contraction.consistency_weight == 0.0 => {
            let forward = model.forward_with(x + noise, Loop::Fused);
            let task = loss.weighted_loss(forward.output.clone(), y, channel_weight);
            (forward, task)
        }
        Some((contraction, noise)) => {
            // Both copies in one forward, stacked on the batch.
            let windows = x.dims()[0];
            let perturbed = x.clone() + noise;
            let forward = model.forward_with(Tensor::cat(vec![x, perturbed], 0), Loop::Fused);
            let clean = forward.output.clone().narrow(0, 0, windows);
            let moved = forward.output.clone().narrow(0, windows, windows);
            let task = loss.weighted_loss(clean.clone(), y, channel_weight);
            let term = crate::contraction::consistency(clean, moved, loss.warmup_steps, channel_weight);
            (forward, task + term.mul_scalar(contraction.consistency_weight))
        }
    };
    match sparsity.penalty(&forward.hidden) {
        Some(penalty) => (task + penalty, forward),
        None => (task, forward),
    }
}

/// Loss and per-channel RMSE in physical units (rows after the loss warm-up) of a window set.
pub fn evaluate(resolved: &Resolved, model: &Network, set: &WindowSet, device: &Device) -> SetEvaluation {
    let c = &resolved.config;
    let (inputs, targets) = (set.input_channels, set.target_channels);
    let model = model.valid();
    let skip = c.loss.warmup_steps;
    let (mut loss_sum, mut batches) = (0.0_f64, 0usize);
    let mut squares = vec![0.0_f64; targets];
    let mut rows = 0usize;
    let spiking = model.layers.iter().all(|l| matches!(l, HiddenLayer::Spiking(_)));
    let mut spikes = vec![0.0_f64; if spiking { model.layers.len() } else { 0 }];
    let mut neuron_steps = vec![0usize; spikes.len()];
    let indices: Vec<usize> = (0..set.windows.len()).collect();
    for chunk in indices.chunks(c.batch_size) {
        let batch = set.batch(chunk);
        let (x, y) = batch_tensors(&batch, inputs, targets, device);
        let forward = model.forward_with(x, Loop::Fused);
        for ((sum, count), layer) in spikes.iter_mut().zip(&mut neuron_steps).zip(&forward.hidden) {
            *sum += f64::from(layer.clone().sum().into_scalar::<f32>());
            *count += layer.dims().iter().product::<usize>();
        }
        let prediction = forward.output;
        loss_sum += f64::from(c.loss.weighted_loss(prediction.clone(), y, set.loss_weight()).into_scalar::<f32>());
        batches += 1;
        let p = to_host(prediction);
        for b in 0..batch.batch {
            for t in skip..batch.steps {
                let row = (b * batch.steps + t) * targets;
                for k in 0..targets {
                    let scale = f64::from(c.data.target_scale[k]);
                    let e = f64::from(p[row + k] - batch.targets[row + k]) / scale;
                    squares[k] += e * e;
                }
            }
        }
        rows += batch.batch * (batch.steps - skip);
    }
    let rmse = squares.iter().map(|s| (s / rows.max(1) as f64).sqrt()).collect();
    let spike_rates = spikes.iter().zip(&neuron_steps).map(|(s, n)| s / (*n).max(1) as f64).collect();
    SetEvaluation { loss: loss_sum / batches.max(1) as f64, rmse, rows, spike_rates }
}

/// The validation of several datasets as one: the loss weighted by the sampling weights,
/// the RMSE over all their rows, the spike rates weighted by rows.
fn combine(evaluations: &[(f32, SetEvaluation)]) -> (f64, Vec<f64>, Vec<f64>) {
    let weight: f64 = evaluations.iter().map(|(w, _)| f64::from(*w)).sum();
    let loss = evaluations.iter().map(|(w, e)| f64::from(*w) * e.loss).sum::<f64>() / weight;
    let rows: usize = evaluations.iter().map(|(_, e)| e.rows).sum();
    let channels = evaluations.first().map_or(0, |(_, e)| e.rmse.len());
    let rmse = (0..channels)
        .map(|k| {
            let squares: f64 = evaluations.iter().map(|(_, e)| e.rmse[k].powi(2) * e.rows as f64).sum();
            (squares / rows.max(1) as f64).sqrt()
        })
        .collect();
    let layers = evaluations.first().map_or(0, |(_, e)| e.spike_rates.len());
    let spike_rates = (0..layers)
        .map(|l| evaluations.iter().map(|(_, e)| e.spike_rates[l] * e.rows as f64).sum::<f64>() / rows.max(1) as f64)
        .collect();
    (loss, rmse, spike_rates)
}

/// An epoch's batches, `(dataset, window indices)`: `weight × windows` draws of each
/// dataset (whole shuffled passes, then part of one), cut into batches, interleaved at random
/// when there are several datasets.
fn epoch_batches(sets: &[(f32, &WindowSet)], batch_size: usize, seed: u64, epoch: usize) -> Vec<(usize, Vec<usize>)> {
    let mut rng = StdRng::seed_from_u64(seed ^ (epoch as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let mut batches = Vec::new();
    for (dataset, (weight, set)) in sets.iter().enumerate() {
        let n = set.windows.len();
        let draws = ((f64::from(*weight) * n as f64).round() as usize).max(usize::from(n > 0));
        let mut order: Vec<usize> = Vec::with_capacity(draws);
        while order.len() < draws {
            let mut pass: Vec<usize> = (0..n).collect();
            pass.shuffle(&mut rng);
            let missing = draws - order.len();
            order.extend(pass.into_iter().take(missing));
        }
        batches.extend(order.chunks(batch_size).map(|chunk| (dataset, chunk.to_vec())));
    }
    if sets.len() > 1 {
        batches.shuffle(&mut rng);
    }
    batches
}

/// A flight's per-channel RMSE, or the channel it lacks.
pub type FlightRmse = std::result::Result<Vec<f64>, String>;

/// Per-channel RMSE (physical units, rows after the loss warm-up) of the model over whole
/// flights, e.g. imported real logs; for a flight without every channel, the one it lacks.
pub fn evaluate_flights(
    resolved: &Resolved,
    model: &Network,
    flights: &[(String, datagen::log::FlightLog)],
    device: &Device,
) -> Result<Vec<(String, FlightRmse)>> {
    let c = &resolved.config;
    let (inputs, targets) = c.data.validate(&resolved.path)?;
    let model = model.valid();
    // Channels derived onboard are computed at the primary dataset's mounting and rate.
    let onboard = datagen::dataset::Manifest::load(&resolved.datasets[0].path)?.stack.onboard();
    let mut results = Vec::with_capacity(flights.len());
    for (name, log) in flights {
        let sequence = match c.data.sequence(log, name, &inputs, &targets, &onboard) {
            Ok(sequence) => sequence,
            Err(missing) => {
                results.push((name.clone(), Err(missing)));
                continue;
            }
        };
        let set = WindowSet {
            windows: vec![(0, 0)],
            window_steps: sequence.steps,
            input_channels: inputs.len(),
            target_channels: targets.len(),
            target_weight: vec![1.0; targets.len()],
            sequences: vec![sequence],
            skipped: Vec::new(),
        };
        results.push((name.clone(), Ok(evaluate(resolved, &model, &set, device).rmse)));
    }
    Ok(results)
}

fn optimizer(resolved: &Resolved) -> ModuleOptimizer {
    let o = &resolved.config.optimizer;
    AdamConfig::new().with_beta_1(o.beta_1).with_beta_2(o.beta_2).with_epsilon(o.epsilon).init()
}

/// Writes a checkpoint: magic, then three length-prefixed blocks (run state TOML, module
/// record, optimiser record), atomically.
fn save_checkpoint(path: &Path, state: &RunState, model: &Network, optim: &ModuleOptimizer) -> Result<()> {
    let text = toml::to_string(state).map_err(|e| Error::file(path, format!("cannot serialise the run state: {e}")))?;
    let model_bytes = model
        .clone()
        .into_record()
        .into_bytes()
        .map_err(|e| Error::file(path, format!("cannot serialise the model: {e:?}")))?;
    let optim_bytes =
        optim.clone().into_bytes().map_err(|e| Error::file(path, format!("cannot serialise the optimiser: {e:?}")))?;
    write_atomically(path, |out| {
        let io = |e| Error::io(path, e);
        out.write_all(MAGIC).map_err(io)?;
        for block in [text.as_bytes(), &model_bytes[..], &optim_bytes[..]] {
            out.write_all(&(block.len() as u64).to_le_bytes()).map_err(io)?;
            out.write_all(block).map_err(io)?;
        }
        Ok(())
    })
}

struct Checkpoint {
    state: RunState,
    model: Network,
    optim: ModuleOptimizer,
}

fn load_checkpoint(path: &Path, resolved: &Resolved, template: Network) -> Result<Checkpoint> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let corrupt = |what: &str| Error::file(path, format!("not a checkpoint of this program ({what})"));
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        return Err(corrupt("bad magic"));
    }
    let mut offset = MAGIC.len();
    let mut blocks = Vec::with_capacity(3);
    for _ in 0..3 {
        let block = |offset: usize, length: usize| offset.checked_add(length).and_then(|end| bytes.get(offset..end));
        let length_bytes = block(offset, 8).ok_or_else(|| corrupt("truncated"))?;
        let length = usize::try_from(u64::from_le_bytes(length_bytes.try_into().expect("8 bytes")))
            .map_err(|_| corrupt("a block longer than memory"))?;
        offset += 8;
        blocks.push(block(offset, length).ok_or_else(|| corrupt("truncated"))?.to_vec());
        offset += length;
    }
    let text = String::from_utf8(blocks[0].clone()).map_err(|_| corrupt("state is not text"))?;
    let state: RunState = toml::from_str(&text).map_err(|e| Error::file(path, format!("bad run state: {e}")))?;
    // Burn cannot load a record into a network of other shapes (it panics): say so first.
    let trained = toml::from_str(&state.config)
        .ok()
        .and_then(|c| network_shape(&c))
        .ok_or_else(|| corrupt("its run state holds no readable network config"))?;
    let described = toml::Value::try_from(&resolved.config).ok().and_then(|c| network_shape(&c));
    if let Some(described) = described
        && trained != described
    {
        return Err(Error::file(
            path,
            format!("a checkpoint of {trained}, but {} describes {described}", resolved.path.display()),
        ));
    }
    let record = burn::store::ModuleRecord::from_bytes(burn::tensor::Bytes::from_bytes_vec(blocks[1].clone()))
        .map_err(|e| Error::file(path, format!("bad model record: {e:?}")))?;
    // A record of the right shapes can still hold tensors Burn's loader panics on (a corrupt
    // file): that panic is this file's error, not the program's.
    let model = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| template.load_record(record)))
        .map_err(|_| corrupt("its model record does not fit the network it describes"))?;
    let optim = optimizer(resolved)
        .from_bytes(burn::tensor::Bytes::from_bytes_vec(blocks[2].clone()))
        .map_err(|e| Error::file(path, format!("bad optimiser record: {e:?}")))?;
    Ok(Checkpoint { state, model, optim })
}

/// Replaces the `taught` target channels of every flight of `set` by `teacher`'s outputs
/// over the whole flight (scaled, as the targets are).
pub fn teach(teacher: &Network, taught: &[bool], set: &mut WindowSet, device: &Device) {
    let (inputs, targets) = (set.input_channels, set.target_channels);
    for sequence in &mut set.sequences {
        let x = Tensor::<3>::from_data(TensorData::new(sequence.inputs.clone(), [1, sequence.steps, inputs]), device);
        let output = to_host(teacher.forward_with(x, Loop::Fused).output);
        for (row, predicted) in sequence.targets.chunks_mut(targets).zip(output.chunks(targets)) {
            for ((target, value), taught) in row.iter_mut().zip(predicted).zip(taught) {
                if *taught {
                    *target = *value;
                }
            }
        }
    }
}

/// Loads the weights of a checkpoint file into a freshly built network (for evaluation
/// and export).
pub fn load_weights(path: &Path, resolved: &Resolved, device: &Device) -> Result<Network> {
    let (inputs, outputs) = (resolved.config.data.inputs.len(), resolved.config.data.targets.len());
    let template = resolved.config.model.init(inputs, outputs, resolved.config.seed, device);
    Ok(load_checkpoint(path, resolved, template)?.model)
}

/// Writes `model` as a run's starting point (an imported network): both checkpoints of
/// `resolved`'s run directory, with no epoch done, so `export` and `evaluate` read it and
/// training with `--resume` fine-tunes it. Refuses to overwrite a run's checkpoint.
pub fn save_initial(resolved: &Resolved, model: &Network) -> Result<()> {
    let run_dir = &resolved.run_dir;
    let (latest, best) = checkpoint_paths(run_dir);
    if let Some(existing) = [&latest, &best].into_iter().find(|p| p.exists()) {
        return Err(Error::file(existing, "exists: point the config's `out` at another directory, or remove the run"));
    }
    std::fs::create_dir_all(run_dir).map_err(|e| Error::io(run_dir, e))?;
    let state = RunState {
        config: run_identity(resolved)?,
        epochs_done: 0,
        best_validation_loss: f64::INFINITY,
        best_epoch: 0,
        metrics: Vec::new(),
        reference_loss: None,
    };
    let optim = optimizer(resolved);
    save_checkpoint(&best, &state, model, &optim)?;
    save_checkpoint(&latest, &state, model, &optim)
}

/// `metrics.csv`: per epoch, the losses, the validation RMSE per target, the validation
/// spike rate per hidden layer (`val_spike_rate_layerL`, spiking networks) and, with several
/// datasets, each dataset's (`val_loss@NAME`, `val_rmse_TARGET@NAME`).
fn write_metrics(path: &Path, targets: &[String], metrics: &[EpochMetrics]) -> Result<()> {
    write_atomically(path, |out| {
        let io = |e| Error::io(path, e);
        let mut columns: Vec<String> = targets.iter().map(|t| format!("val_rmse_{t}")).collect();
        let layers = metrics.first().map_or(0, |m| m.validation_spike_rates.len());
        columns.extend((0..layers).map(|l| format!("val_spike_rate_layer{l}")));
        for d in metrics.first().map_or(&[][..], |m| &m.validation_by_dataset) {
            columns.push(format!("val_loss@{}", d.dataset));
            columns.extend(targets.iter().map(|t| format!("val_rmse_{t}@{}", d.dataset)));
        }
        writeln!(out, "epoch,phase,train_loss,val_loss,{},wall_s", columns.join(",")).map_err(io)?;
        for m in metrics {
            let mut values: Vec<String> = m.validation_rmse.iter().map(|r| format!("{r}")).collect();
            values.extend(m.validation_spike_rates.iter().map(|r| format!("{r}")));
            for d in &m.validation_by_dataset {
                values.push(format!("{}", d.loss));
                values.extend(d.rmse.iter().map(|r| format!("{r}")));
            }
            let (epoch, phase, train, validation) = (m.epoch, m.phase, m.train_loss, m.validation_loss);
            writeln!(out, "{epoch},{phase},{train},{validation},{},{}", values.join(","), m.wall_s).map_err(io)?;
        }
        Ok(())
    })
}

/// Progress reports from [`train`].
pub trait Progress {
    /// A new epoch of `batches` batches begins.
    fn epoch(&self, epoch: usize, epochs: usize, batches: usize);
    /// A batch finished, with the running mean loss of the epoch.
    fn batch(&self, done: usize, running_loss: f64);
    /// An epoch finished.
    fn epoch_done(&self, metrics: &EpochMetrics, best: bool);
    /// Something the user should know (e.g. a flight that gives no window).
    fn note(&self, line: &str);
}

/// Trains the configured network (or resumes its run).
pub fn train(resolved: &Resolved, resume: bool, progress: &dyn Progress) -> Result<TrainSummary> {
    let c = &resolved.config;
    let mut train_sets = Vec::with_capacity(resolved.datasets.len());
    let mut validation_sets = Vec::with_capacity(resolved.datasets.len());
    for dataset in &resolved.datasets {
        let mut train_set = c.data.load(&resolved.path, dataset, Split::Train)?;
        let mut validation_set = c.data.load(&resolved.path, dataset, Split::Validation)?;
        if let Some(teacher) = &dataset.teacher {
            let device = c.backend.device(false);
            let network = load_weights(&teacher.checkpoint, resolved, &device)?;
            for set in [&mut train_set, &mut validation_set] {
                teach(&network, &teacher.targets, set, &device);
            }
        }
        for (set, split) in [(&train_set, "training"), (&validation_set, "validation")] {
            // One line per reason, naming every flight it leaves out.
            let mut reasons: Vec<(String, Vec<&str>)> = Vec::new();
            for (flight, reason) in &set.skipped {
                let reason = reason.to_string();
                match reasons.iter_mut().find(|(r, _)| *r == reason) {
                    Some((_, flights)) => flights.push(flight),
                    None => reasons.push((reason, vec![flight])),
                }
            }
            for (reason, flights) in reasons {
                progress.note(&format!(
                    "{}: {} {split} flight(s) not used, {reason}: {}",
                    dataset.name,
                    flights.len(),
                    flights.join(", ")
                ));
            }
        }
        check_windows(resolved, dataset, &train_set, "training")?;
        train_sets.push(train_set);
        validation_sets.push((dataset, validation_set));
    }
    validation_sets.retain(|(_, set)| !set.windows.is_empty());
    if validation_sets.is_empty() {
        let first = &resolved.datasets[0];
        let set = c.data.load(&resolved.path, first, Split::Validation)?;
        check_windows(resolved, first, &set, "validation")?;
    }
    let (inputs, outputs) = (train_sets[0].input_channels, train_sets[0].target_channels);
    let device = c.backend.device(true);
    let valid_device = c.backend.device(false);
    let run_dir = &resolved.run_dir;
    std::fs::create_dir_all(run_dir).map_err(|e| Error::io(run_dir, e))?;
    let checkpoint_path = run_dir.join(CHECKPOINT);
    let config_text = run_identity(resolved)?;

    let fresh = c.model.init(inputs, outputs, c.seed, &device);
    let (mut model, mut optim, mut state) = if resume && checkpoint_path.exists() {
        let checkpoint = load_checkpoint(&checkpoint_path, resolved, fresh)?;
        if checkpoint.state.config != config_text {
            return Err(Error::file(
                &checkpoint_path,
                format!(
                    "was written by a run of another config than {}; resume with that config or start a new run",
                    resolved.path.display()
                ),
            ));
        }
        let first_phase = checkpoint.state.metrics.iter().filter(|m| m.phase == 1).count();
        if checkpoint.state.metrics.iter().any(|m| m.phase == 2) && first_phase != c.epochs {
            return Err(Error::key(
                &resolved.path,
                "epochs",
                format!("must stay {first_phase}: the run's fine-tune phase began after that epoch"),
            ));
        }
        (checkpoint.model, checkpoint.optim, checkpoint.state)
    } else {
        if !resume && checkpoint_path.exists() {
            return Err(Error::file(
                &checkpoint_path,
                "exists: pass --resume to continue that run, or point `out` at another directory",
            ));
        }
        let state = RunState {
            config: config_text,
            epochs_done: 0,
            best_validation_loss: f64::INFINITY,
            best_epoch: 0,
            metrics: Vec::new(),
            reference_loss: None,
        };
        (fresh, optimizer(resolved), state)
    };

    let freeze = |model: Network| if c.readout_only { model.hidden_frozen() } else { model };
    model = freeze(model);
    // The fine-tune phase: the same run with its loss and learning rate.
    let fine_tune = c.fine_tune.as_ref().filter(|f| f.epochs > 0);
    let mut tuned = resolved.clone();
    if let Some(f) = fine_tune {
        tuned.config.loss.integral = Some(f.integral.clone());
        tuned.config.optimizer.learning_rate = f.learning_rate;
    }
    let total_epochs = c.epochs + fine_tune.map_or(0, |f| f.epochs);
    let input_lsb = crate::contraction::scaled_lsb(&c.data);
    for epoch in state.epochs_done..total_epochs {
        let phase = if epoch < c.epochs { resolved } else { &tuned };
        if epoch == c.epochs {
            // From the first phase's best weights, with a fresh optimiser; its best is this phase's.
            model = freeze(load_weights(&run_dir.join(BEST), resolved, &device)?);
            optim = optimizer(resolved);
            state.best_validation_loss = f64::INFINITY;
        }
        let c = &phase.config;
        let started = std::time::Instant::now();
        let weighted: Vec<(f32, &WindowSet)> =
            resolved.datasets.iter().zip(&train_sets).map(|(d, set)| (d.weight, set)).collect();
        let mut batches = epoch_batches(&weighted, c.batch_size, c.seed, epoch);
        if c.max_batches_per_epoch > 0 {
            batches.truncate(c.max_batches_per_epoch);
        }
        progress.epoch(epoch + 1, total_epochs, batches.len());
        let mut loss_sum = 0.0_f64;
        for (i, (dataset, chunk)) in batches.iter().enumerate() {
            let batch = train_sets[*dataset].batch(chunk);
            let (x, y) = batch_tensors(&batch, inputs, outputs, &device);
            let noise = c.contraction.as_ref().map(|contraction| {
                let noise = contraction.noise(&input_lsb, batch.batch, batch.steps, c.seed, epoch, i);
                (
                    contraction,
                    Tensor::<3>::from_data(TensorData::new(noise, [batch.batch, batch.steps, inputs]), &device),
                )
            });
            let (loss, _) = batch_loss(&model, x, y, train_sets[*dataset].loss_weight(), &c.loss, &c.sparsity, noise);
            let value = f64::from(loss.clone().into_scalar::<f32>());
            let diverged = match state.reference_loss {
                Some(reference) => value > reference * f64::from(c.divergence_factor),
                None => false,
            };
            if !value.is_finite() || diverged {
                return Err(Error::file(
                    &checkpoint_path,
                    format!(
                        "training diverged in epoch {} batch {} (loss {value}); the last good checkpoint (after epoch {}) is kept — lower optimizer.learning_rate and --resume",
                        epoch + 1,
                        i + 1,
                        state.epochs_done
                    ),
                ));
            }
            let mut grads = GradientsParams::from_grads(loss.backward(), &model);
            clip_global_norm(&model, &mut grads, c.optimizer.gradient_clip_norm);
            model = optim.step(c.optimizer.learning_rate, model, grads);
            loss_sum += value;
            progress.batch(i + 1, loss_sum / (i + 1) as f64);
        }
        let train_loss = loss_sum / batches.len().max(1) as f64;
        state.reference_loss.get_or_insert(train_loss);
        let evaluations: Vec<(&ResolvedDataset, SetEvaluation)> =
            validation_sets.iter().map(|(d, set)| (*d, evaluate(phase, &model, set, &valid_device))).collect();
        let (validation_loss, validation_rmse, validation_spike_rates) =
            combine(&evaluations.iter().map(|(d, e)| (d.weight, e.clone())).collect::<Vec<_>>());
        let validation_by_dataset = if resolved.datasets.len() > 1 {
            evaluations
                .into_iter()
                .map(|(d, e)| DatasetValidation { dataset: d.name.clone(), loss: e.loss, rmse: e.rmse })
                .collect()
        } else {
            Vec::new()
        };
        let metrics = EpochMetrics {
            epoch: epoch + 1,
            phase: if epoch < c.epochs { 1 } else { 2 },
            train_loss,
            validation_loss,
            validation_rmse,
            validation_by_dataset,
            validation_spike_rates,
            wall_s: started.elapsed().as_secs_f64(),
        };
        let best = validation_loss < state.best_validation_loss;
        if best {
            state.best_validation_loss = validation_loss;
            state.best_epoch = epoch + 1;
        }
        state.epochs_done = epoch + 1;
        state.metrics.push(metrics.clone());
        save_checkpoint(&checkpoint_path, &state, &model, &optim)?;
        if best {
            save_checkpoint(&run_dir.join(BEST), &state, &model, &optim)?;
        }
        write_metrics(&run_dir.join(METRICS), &c.data.targets, &state.metrics)?;
        progress.epoch_done(&metrics, best);
    }
    Ok(TrainSummary { metrics: state.metrics, best_epoch: state.best_epoch, run_dir: run_dir.clone() })
}

/// The config as far as it defines the run: everything but what may change on a resume
/// (more epochs, in either phase; a lower learning rate or another divergence limit after a
/// divergence).
/// `"a spiking network 6 → [150, 150] → 3"` of a config (as TOML), if it has those keys.
fn network_shape(config: &toml::Value) -> Option<String> {
    let (data, model) = (config.get("data")?, config.get("model")?);
    let count = |key: &str| data.get(key).and_then(toml::Value::as_array).map(Vec::len);
    let hidden: Vec<i64> =
        model.get("hidden")?.as_array()?.iter().map(toml::Value::as_integer).collect::<Option<_>>()?;
    let recurrent = model.get("recurrent")?.as_array()?;
    let neuron = model.get("neuron")?.as_str()?;
    Some(format!(
        "a {neuron} network {} → {hidden:?} (recurrent {recurrent:?}) → {}",
        count("inputs")?,
        count("targets")?,
        recurrent = recurrent.iter().filter_map(toml::Value::as_bool).collect::<Vec<_>>()
    ))
}

fn run_identity(resolved: &Resolved) -> Result<String> {
    let mut c = resolved.config.clone();
    c.epochs = 0;
    c.optimizer.learning_rate = 0.0;
    c.divergence_factor = 0.0;
    if let Some(f) = &mut c.fine_tune {
        f.epochs = 0;
        f.learning_rate = 0.0;
    }
    toml::to_string(&c).map_err(|e| Error::file(&resolved.path, format!("cannot serialise: {e}")))
}

fn check_windows(resolved: &Resolved, dataset: &ResolvedDataset, set: &WindowSet, split: &str) -> Result<()> {
    if !set.windows.is_empty() {
        return Ok(());
    }
    let path = dataset.path.display();
    let longest = set.skipped.iter().filter_map(|(_, u)| if let Unused::Short(n) = u { Some(*n) } else { None }).max();
    let (key, message) = match (longest, set.skipped.first()) {
        (Some(longest), _) => (
            dataset.window_key.as_str(),
            format!(
                "= {} steps is longer than every {split} flight of {path} with every channel (the longest has {longest})",
                dataset.window_steps
            ),
        ),
        (None, Some((_, reason))) => {
            (dataset.key.as_str(), format!("no {split} flight of {path} has every channel the config names ({reason})"))
        }
        (None, None) => (dataset.key.as_str(), format!("{path} has no {split} flight")),
    };
    Err(Error::key(&resolved.path, key, message))
}

/// The checkpoint files of a run directory: (latest, best).
pub fn checkpoint_paths(run_dir: &Path) -> (PathBuf, PathBuf) {
    (run_dir.join(CHECKPOINT), run_dir.join(BEST))
}

/// Which checkpoint of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Which {
    /// Lowest validation loss.
    Best,
    /// After the last completed epoch.
    Latest,
}

/// The file of a run's checkpoint.
pub fn checkpoint_path(run_dir: &Path, which: Which) -> PathBuf {
    let (latest, best) = checkpoint_paths(run_dir);
    match which {
        Which::Best => best,
        Which::Latest => latest,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn windows(count: usize) -> WindowSet {
        WindowSet {
            sequences: Vec::new(),
            windows: (0..count).map(|w| (0, w)).collect(),
            window_steps: 1,
            input_channels: 1,
            target_channels: 1,
            target_weight: vec![1.0],
            skipped: Vec::new(),
        }
    }

    #[test]
    fn an_epoch_draws_each_dataset_by_its_weight() {
        let (a, b) = (windows(10), windows(4));
        let batches = epoch_batches(&[(1.0, &a), (2.5, &b)], 3, 7, 0);
        let drawn = |dataset: usize| -> Vec<usize> {
            let mut counts = vec![0; [10, 4][dataset]];
            for (_, chunk) in batches.iter().filter(|(d, _)| *d == dataset) {
                chunk.iter().for_each(|&w| counts[w] += 1);
            }
            counts
        };
        // Weight 1: every window once. Weight 2.5 of 4 windows: 10 draws, two whole passes
        // and half of a third.
        assert_eq!(drawn(0), vec![1; 10]);
        let b_counts = drawn(1);
        assert_eq!(b_counts.iter().sum::<usize>(), 10);
        assert!(b_counts.iter().all(|c| (2..=3).contains(c)), "{b_counts:?}");
        // Batches of one dataset each, 3 windows (the last of each dataset shorter).
        assert_eq!(batches.len(), 8);
        assert!(batches.iter().all(|(_, chunk)| (1..=3).contains(&chunk.len())));
        // A lone dataset at weight 1 is drawn as single-dataset training always was: one
        // shuffled pass in chunks, in order.
        let single = epoch_batches(&[(1.0, &a)], 3, 7, 0);
        let mut order: Vec<usize> = (0..10).collect();
        order.shuffle(&mut StdRng::seed_from_u64(7 ^ 0x9E37_79B9_7F4A_7C15));
        assert_eq!(single, order.chunks(3).map(|c| (0, c.to_vec())).collect::<Vec<_>>());
        // Deterministic per (seed, epoch).
        assert_eq!(batches, epoch_batches(&[(1.0, &a), (2.5, &b)], 3, 7, 0));
        assert_ne!(batches, epoch_batches(&[(1.0, &a), (2.5, &b)], 3, 7, 1));
    }

    #[test]
    fn the_consistency_loss_is_the_clean_loss_plus_the_two_forwards_difference() {
        use crate::contraction::{ContractionConfig, consistency};
        use crate::loss::{LossConfig, SparsityConfig};
        use crate::model::{NetworkConfig, NeuronKind};
        let device = Device::flex();
        let config = NetworkConfig {
            neuron: NeuronKind::Spiking,
            hidden: vec![12, 12],
            recurrent: vec![false, true],
            surrogate_slope: 30.0,
            leak_init: [2.0, 0.5],
            threshold_init: 0.3,
        };
        let model = config.init(2, 2, 5, &device);
        let (batch, steps) = (3, 60);
        let tensor = |values: Vec<f32>, channels: usize| {
            Tensor::<3>::from_data(TensorData::new(values, [batch, steps, channels]), &device)
        };
        let x = tensor((0..batch * steps * 2).map(|k| (k as f32 * 0.21).sin() * 2.0).collect(), 2);
        let y = tensor((0..batch * steps * 2).map(|k| (k as f32 * 0.05).cos()).collect(), 2);
        let noise = tensor((0..batch * steps * 2).map(|k| 0.3 * (k as f32 * 1.7).sin()).collect(), 2);
        let loss =
            LossConfig { warmup_steps: 10, huber_delta: 1.0, pearson_weight: 0.0, integral: None, windows: None };
        let sparsity = SparsityConfig::default();
        let value = |contraction: Option<(&ContractionConfig, Tensor<3>)>| {
            batch_loss(&model, x.clone(), y.clone(), None, &loss, &sparsity, contraction).0.into_scalar::<f32>()
        };
        // Independently: two forwards, one per copy.
        let clean = model.forward_with(x.clone(), Loop::Fused).output;
        let moved = model.forward_with(x.clone() + noise.clone(), Loop::Fused).output;
        let clean_loss = loss.loss(clean.clone(), y.clone()).into_scalar::<f32>();
        let difference = consistency(clean.clone(), moved.clone(), 10, None).into_scalar::<f32>();
        assert!(difference > 0.0, "the noise must move the outputs for the test to mean anything");
        let with_consistency = ContractionConfig { noise_lsb: [1.0, 1.0], consistency_weight: 2.5 };
        let expected = clean_loss + 2.5 * difference;
        let got = value(Some((&with_consistency, noise.clone())));
        assert!((got - expected).abs() < 1e-5 * expected, "{got} against {expected}");
        // Noise alone: the loss of the perturbed forward.
        let noise_only = ContractionConfig { noise_lsb: [1.0, 1.0], consistency_weight: 0.0 };
        let expected = loss.loss(moved.clone(), y.clone()).into_scalar::<f32>();
        assert!((value(Some((&noise_only, noise.clone()))) - expected).abs() < 1e-6, "noise training");
        assert_eq!(value(None), clean_loss);
        // Channel weights weigh both terms: a channel at 0 is neither taught nor held still.
        let weight = [1.0, 0.0];
        let got =
            batch_loss(&model, x.clone(), y.clone(), Some(&weight), &loss, &sparsity, Some((&with_consistency, noise)))
                .0
                .into_scalar::<f32>();
        let expected = loss.weighted_loss(clean.clone(), y.clone(), Some(&weight)).into_scalar::<f32>()
            + 2.5 * consistency(clean, moved, 10, Some(&weight)).into_scalar::<f32>();
        assert!((got - expected).abs() < 1e-5 * expected, "{got} against {expected}");
    }

    #[test]
    fn a_teacher_replaces_only_its_channels_with_its_outputs_over_each_flight() {
        use crate::dataset::Sequence;
        use crate::model::{NetworkConfig, NeuronKind};
        use crate::neuron::SpikeFunction;
        let device = Device::flex();
        let config = NetworkConfig {
            neuron: NeuronKind::Spiking,
            hidden: vec![8],
            recurrent: vec![true],
            surrogate_slope: 30.0,
            leak_init: [1.5, 0.5],
            threshold_init: 0.5,
        };
        let teacher = config.init(2, 2, 3, &device);
        let sequence = |steps: usize, offset: f32| Sequence {
            name: String::new(),
            inputs: (0..steps * 2).map(|k| (k as f32 * 0.37 + offset).sin()).collect(),
            targets: (0..steps * 2).map(|k| 100.0 + k as f32).collect(),
            steps,
        };
        let mut set = WindowSet {
            sequences: vec![sequence(40, 0.0), sequence(25, 1.0)],
            windows: vec![(0, 0), (1, 0)],
            window_steps: 20,
            input_channels: 2,
            target_channels: 2,
            target_weight: vec![1.0, 1.0],
            skipped: Vec::new(),
        };
        let labels = set.clone();
        teach(&teacher, &[false, true], &mut set, &device);
        for (taught, labelled) in set.sequences.iter().zip(&labels.sequences) {
            // Independently: the op-by-op forward of the flight alone.
            let x = Tensor::<3>::from_data(TensorData::new(labelled.inputs.clone(), [1, labelled.steps, 2]), &device);
            let reference =
                to_host(teacher.forward_with(x, Loop::Reference(SpikeFunction::Surrogate { slope: 30.0 })).output);
            for k in 0..labelled.steps {
                assert_eq!(taught.targets[2 * k], labelled.targets[2 * k], "a label not taught is kept");
                let (got, expected) = (taught.targets[2 * k + 1], reference[2 * k + 1]);
                assert!((got - expected).abs() <= 1e-5 * (1.0 + expected.abs()), "step {k}: {got} against {expected}");
            }
            assert!(taught.targets.iter().skip(1).step_by(2).any(|v| *v != 0.0), "the teacher's outputs are not all 0");
        }
    }
}
