//! Training configs (`configs/est.toml`, …): strict TOML, checked before training starts.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::dataset::{DataConfig, ResolvedDataset};
use crate::error::{Error, Result};
use crate::loss::{LossConfig, SparsityConfig};
use crate::model::NetworkConfig;

/// The CPU backend Burn runs the model on (the fused loops run on the host either way).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BackendKind {
    /// burn-flex: Burn's pure-Rust CPU backend (the default: faster here).
    Flex,
    /// burn-ndarray (deprecated upstream, kept usable).
    Ndarray,
}

impl BackendKind {
    /// The device, with or without autodiff.
    pub fn device(self, autodiff: bool) -> burn::tensor::Device {
        #[allow(deprecated)]
        let device = match self {
            BackendKind::Flex => burn::tensor::Device::flex(),
            BackendKind::Ndarray => burn::tensor::Device::ndarray(),
        };
        if autodiff { device.autodiff() } else { device }
    }
}

/// `[optimizer]`: Adam with global gradient-norm clipping.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimizerConfig {
    pub learning_rate: f64,
    /// Global L2 norm the gradient is clipped to (0: no clipping).
    pub gradient_clip_norm: f32,
    #[serde(default = "default_beta_1")]
    pub beta_1: f32,
    #[serde(default = "default_beta_2")]
    pub beta_2: f32,
    #[serde(default = "default_epsilon")]
    pub epsilon: f32,
}

fn default_beta_1() -> f32 {
    0.9
}
fn default_beta_2() -> f32 {
    0.999
}
fn default_epsilon() -> f32 {
    1e-8
}

/// A whole training config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Run name (reports, exported artifacts).
    pub name: String,
    /// Run directory (checkpoints, metrics), relative to the config file.
    pub out: PathBuf,
    pub seed: u64,
    #[serde(default = "default_backend")]
    pub backend: BackendKind,
    pub epochs: usize,
    pub batch_size: usize,
    /// Caps the training batches per epoch (0: all).
    #[serde(default)]
    pub max_batches_per_epoch: usize,
    /// A batch loss above this multiple of the first epoch's mean is a divergence.
    #[serde(default = "default_explode")]
    pub divergence_factor: f32,
    pub data: DataConfig,
    pub model: NetworkConfig,
    pub loss: LossConfig,
    /// Spike-rate regularisation (off when absent; not written out then, so the run identity
    /// of a config without it is what it was before the section existed).
    #[serde(default, skip_serializing_if = "SparsityConfig::is_unset")]
    pub sparsity: SparsityConfig,
    /// Input noise and the consistency term (off when absent; not written out then).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contraction: Option<crate::contraction::ContractionConfig>,
    pub optimizer: OptimizerConfig,
    /// A second phase after `epochs` (off when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fine_tune: Option<FineTuneConfig>,
    /// Only the readout trains; the hidden layers keep their starting weights (a fine-tune
    /// from a trained network that must not move what its hidden layers compute).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub readout_only: bool,
}

/// `[fine_tune]`: after `epochs`, training goes on from the best epoch's weights (with a fresh
/// optimiser) for `epochs` more at `learning_rate`, its loss the config's plus `[fine_tune.integral]`;
/// the best epoch of this phase, by that loss, is the run's best. The integral term trained
/// from the start slows everything else down (measured: docs/experiments/2026-12-24-estimator-training.md); added to a trained network
/// it removes drift at no cost to the other outputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FineTuneConfig {
    /// Epochs of the phase (0: no phase).
    pub epochs: usize,
    pub learning_rate: f64,
    pub integral: crate::loss::IntegralLoss,
}

fn default_backend() -> BackendKind {
    BackendKind::Flex
}

fn default_explode() -> f32 {
    1e3
}

/// A config and the paths it names, resolved against its folder.
#[derive(Debug, Clone, PartialEq)]
pub struct Resolved {
    pub path: PathBuf,
    pub config: TrainConfig,
    /// The datasets trained on; the first is the primary (export's default parity flight).
    pub datasets: Vec<ResolvedDataset>,
    pub run_dir: PathBuf,
}

impl TrainConfig {
    /// Reads and checks a config (`overrides`: `key.path=value`, as in datagen).
    pub fn load(path: &Path, overrides: &[String]) -> Result<Resolved> {
        let config: TrainConfig = datagen::config::load(path, overrides)?;
        config.validate(path)?;
        let folder = path.parent().unwrap_or(Path::new("."));
        let datasets = config.data.resolve_datasets(path, folder)?;
        if let Some(short) = datasets.iter().find(|d| config.loss.warmup_steps >= d.window_steps) {
            return Err(Error::key(
                path,
                "loss.warmup_steps",
                format!("must be shorter than the windows of {} ({} steps)", short.key, short.window_steps),
            ));
        }
        if let Some(windows) = &config.loss.windows {
            let scored = datasets.iter().map(|d| d.window_steps - config.loss.warmup_steps).min().unwrap_or(0);
            windows
                .validate(config.data.targets.len(), scored)
                .map_err(|(k, expected)| Error::key(path, k, format!("must be {expected}")))?;
        }
        Ok(Resolved { path: path.to_path_buf(), datasets, run_dir: folder.join(&config.out), config })
    }

    fn validate(&self, path: &Path) -> Result<()> {
        let key = |k: &str, expected: &str| Err(Error::key(path, k, format!("must be {expected}")));
        if self.name.is_empty() {
            return key("name", "non-empty");
        }
        if self.epochs == 0 {
            return key("epochs", "≥ 1");
        }
        if self.batch_size == 0 {
            return key("batch_size", "≥ 1");
        }
        if !(self.divergence_factor.is_finite() && self.divergence_factor > 1.0) {
            return key("divergence_factor", "finite and > 1");
        }
        self.data.validate(path)?;
        self.model.validate().map_err(|e| Error::key(path, e.key, format!("must be {}", e.expected)))?;
        let l = &self.loss;
        if !(l.huber_delta.is_finite() && l.huber_delta > 0.0) {
            return key("loss.huber_delta", "finite and > 0");
        }
        if !(l.pearson_weight.is_finite() && l.pearson_weight >= 0.0) {
            return key("loss.pearson_weight", "finite and ≥ 0");
        }
        let targets = self.data.targets.len();
        let integrals = l.integral.iter().map(|i| (i, "loss.integral"));
        for (integral, section) in integrals.chain(self.fine_tune.iter().map(|f| (&f.integral, "fine_tune.integral"))) {
            integral
                .validate(targets, section)
                .map_err(|(k, expected)| Error::key(path, k, format!("must be {expected}")))?;
        }
        if let Some(fine_tune) = &self.fine_tune
            && !(fine_tune.learning_rate.is_finite() && fine_tune.learning_rate > 0.0)
        {
            return key("fine_tune.learning_rate", "finite and > 0");
        }
        let spiking = self.model.neuron == crate::model::NeuronKind::Spiking;
        self.sparsity
            .validate(self.model.hidden.len(), spiking)
            .map_err(|e| Error::key(path, e.key, format!("must be {}", e.expected)))?;
        if let Some(contraction) = &self.contraction {
            contraction
                .validate(&self.data)
                .map_err(|(k, expected)| Error::key(path, k, format!("must be {expected}")))?;
        }
        let o = &self.optimizer;
        if !(o.learning_rate.is_finite() && o.learning_rate > 0.0) {
            return key("optimizer.learning_rate", "finite and > 0");
        }
        if !(o.gradient_clip_norm.is_finite() && o.gradient_clip_norm >= 0.0) {
            return key("optimizer.gradient_clip_norm", "finite and ≥ 0");
        }
        for (value, name) in [(o.beta_1, "optimizer.beta_1"), (o.beta_2, "optimizer.beta_2")] {
            if !(0.0..1.0).contains(&value) {
                return key(name, "in [0, 1)");
            }
        }
        if !(o.epsilon.is_finite() && o.epsilon > 0.0) {
            return key("optimizer.epsilon", "finite and > 0");
        }
        Ok(())
    }
}
