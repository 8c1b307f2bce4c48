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
use crate::dataset::{Batch, WindowSet};
use crate::error::{Error, Result};
use crate::model::Network;

const CHECKPOINT: &str = "checkpoint.bin";
const BEST: &str = "best.bin";
const METRICS: &str = "metrics.csv";
const MAGIC: &[u8; 8] = b"SNNCKPT1";

/// One epoch's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    pub epoch: usize,
    pub train_loss: f64,
    pub validation_loss: f64,
    /// Per target channel, physical units.
    pub validation_rmse: Vec<f64>,
    pub wall_s: f64,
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

/// Batches of a window set as tensors on `device`.
pub fn batch_tensors(batch: &Batch, inputs: usize, targets: usize, device: &Device) -> (Tensor<3>, Tensor<3>) {
    let x = Tensor::<3>::from_data(TensorData::new(batch.inputs.clone(), [batch.batch, batch.steps, inputs]), device);
    let y = Tensor::<3>::from_data(TensorData::new(batch.targets.clone(), [batch.batch, batch.steps, targets]), device);
    (x, y)
}

fn to_host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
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

/// Validation loss and per-channel RMSE in physical units (rows after the loss warm-up).
pub fn evaluate(resolved: &Resolved, model: &Network, set: &WindowSet, device: &Device) -> (f64, Vec<f64>) {
    let c = &resolved.config;
    let (inputs, targets) = (set.input_channels, set.target_channels);
    let model = model.valid();
    let skip = c.loss.warmup_steps;
    let (mut loss_sum, mut batches) = (0.0_f64, 0usize);
    let mut squares = vec![0.0_f64; targets];
    let mut rows = 0usize;
    let indices: Vec<usize> = (0..set.windows.len()).collect();
    for chunk in indices.chunks(c.batch_size) {
        let batch = set.batch(chunk);
        let (x, y) = batch_tensors(&batch, inputs, targets, device);
        let prediction = model.forward(x);
        loss_sum += f64::from(c.loss.loss(prediction.clone(), y).into_scalar::<f32>());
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
    (loss_sum / batches.max(1) as f64, rmse)
}

/// Per-channel RMSE (physical units, rows after the loss warm-up) of the model over whole
/// flights, e.g. imported real logs; `None` for a flight without every channel.
pub fn evaluate_flights(
    resolved: &Resolved,
    model: &Network,
    flights: &[(String, datagen::log::FlightLog)],
    device: &Device,
) -> Result<Vec<(String, Option<Vec<f64>>)>> {
    let c = &resolved.config;
    let (inputs, targets) = c.data.validate(&resolved.path)?;
    let model = model.valid();
    let mut results = Vec::with_capacity(flights.len());
    for (name, log) in flights {
        let Some(sequence) = c.data.sequence(log, name, &inputs, &targets) else {
            results.push((name.clone(), None));
            continue;
        };
        let set = WindowSet {
            windows: vec![(0, 0)],
            window_steps: sequence.steps,
            input_channels: inputs.len(),
            target_channels: targets.len(),
            sequences: vec![sequence],
            skipped_flights: 0,
        };
        results.push((name.clone(), Some(evaluate(resolved, &model, &set, device).1)));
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
        let length_bytes = bytes.get(offset..offset + 8).ok_or_else(|| corrupt("truncated"))?;
        let length = u64::from_le_bytes(length_bytes.try_into().expect("8 bytes")) as usize;
        offset += 8;
        blocks.push(bytes.get(offset..offset + length).ok_or_else(|| corrupt("truncated"))?.to_vec());
        offset += length;
    }
    let text = String::from_utf8(blocks[0].clone()).map_err(|_| corrupt("state is not text"))?;
    let state: RunState = toml::from_str(&text).map_err(|e| Error::file(path, format!("bad run state: {e}")))?;
    let record = burn::store::ModuleRecord::from_bytes(burn::tensor::Bytes::from_bytes_vec(blocks[1].clone()))
        .map_err(|e| Error::file(path, format!("bad model record: {e:?}")))?;
    let model = template.load_record(record);
    let optim = optimizer(resolved)
        .from_bytes(burn::tensor::Bytes::from_bytes_vec(blocks[2].clone()))
        .map_err(|e| Error::file(path, format!("bad optimiser record: {e:?}")))?;
    Ok(Checkpoint { state, model, optim })
}

/// Loads the weights of a checkpoint file into a freshly built network (for evaluation
/// and export).
pub fn load_weights(path: &Path, resolved: &Resolved, device: &Device) -> Result<Network> {
    let (inputs, outputs) = (resolved.config.data.inputs.len(), resolved.config.data.targets.len());
    let template = resolved.config.model.init(inputs, outputs, resolved.config.seed, device);
    Ok(load_checkpoint(path, resolved, template)?.model)
}

fn write_metrics(path: &Path, targets: &[String], metrics: &[EpochMetrics]) -> Result<()> {
    write_atomically(path, |out| {
        let io = |e| Error::io(path, e);
        let columns: Vec<String> = targets.iter().map(|t| format!("val_rmse_{t}")).collect();
        writeln!(out, "epoch,train_loss,val_loss,{},wall_s", columns.join(",")).map_err(io)?;
        for m in metrics {
            let rmse: Vec<String> = m.validation_rmse.iter().map(|r| format!("{r}")).collect();
            writeln!(out, "{},{},{},{},{}", m.epoch, m.train_loss, m.validation_loss, rmse.join(","), m.wall_s)
                .map_err(io)?;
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
}

/// Trains the configured network (or resumes its run).
pub fn train(resolved: &Resolved, resume: bool, progress: &dyn Progress) -> Result<TrainSummary> {
    let c = &resolved.config;
    let train_set = c.data.load(&resolved.path, &resolved.dataset, Split::Train)?;
    let validation_set = c.data.load(&resolved.path, &resolved.dataset, Split::Validation)?;
    check_windows(resolved, &train_set, "training")?;
    check_windows(resolved, &validation_set, "validation")?;
    let device = c.backend.device(true);
    let valid_device = c.backend.device(false);
    let (inputs, outputs) = (train_set.input_channels, train_set.target_channels);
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

    for epoch in state.epochs_done..c.epochs {
        let started = std::time::Instant::now();
        let mut order: Vec<usize> = (0..train_set.windows.len()).collect();
        order.shuffle(&mut StdRng::seed_from_u64(c.seed ^ (epoch as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15)));
        let mut batches: Vec<&[usize]> = order.chunks(c.batch_size).collect();
        if c.max_batches_per_epoch > 0 {
            batches.truncate(c.max_batches_per_epoch);
        }
        progress.epoch(epoch + 1, c.epochs, batches.len());
        let mut loss_sum = 0.0_f64;
        for (i, chunk) in batches.iter().enumerate() {
            let batch = train_set.batch(chunk);
            let (x, y) = batch_tensors(&batch, inputs, outputs, &device);
            let loss = c.loss.loss(model.forward(x), y);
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
        let (validation_loss, validation_rmse) = evaluate(resolved, &model, &validation_set, &valid_device);
        let metrics = EpochMetrics {
            epoch: epoch + 1,
            train_loss,
            validation_loss,
            validation_rmse,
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
/// (more epochs; a lower learning rate or another divergence limit after a divergence).
fn run_identity(resolved: &Resolved) -> Result<String> {
    let mut c = resolved.config.clone();
    c.epochs = 0;
    c.optimizer.learning_rate = 0.0;
    c.divergence_factor = 0.0;
    toml::to_string(&c).map_err(|e| Error::file(&resolved.path, format!("cannot serialise: {e}")))
}

fn check_windows(resolved: &Resolved, set: &WindowSet, split: &str) -> Result<()> {
    if !set.windows.is_empty() {
        return Ok(());
    }
    let longest = set.sequences.iter().map(|s| s.steps).max().unwrap_or(0);
    let message = if set.sequences.is_empty() {
        format!("no {split} flight of {} has every channel the config names", resolved.dataset.display())
    } else {
        format!(
            "= {} steps is longer than every {split} flight (the longest has {longest})",
            resolved.config.data.window_steps
        )
    };
    Err(Error::key(&resolved.path, "data.window_steps", message))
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
