//! `snn-train pipeline`: from flight data to a validated onboard controller in one command —
//! generate the dataset → import the real logs (when their folder is given) → train the
//! estimator and controllers (and the ANN baselines) → export each cascade with its parity
//! check → evaluate the exported artifacts → write the report.
//!
//! Every stage records a hash of its inputs — configs as the programs read them (`extends`
//! merged, overrides applied), the hashes of the stages it consumes, input files, the
//! program version — in `<out>/stages/`: `NAME.started` before it runs, `NAME.done` after.
//! A re-run skips a stage whose inputs are unchanged, resumes one that was interrupted with
//! the same inputs (dataset generation and training resume from what they had written), and
//! redoes from scratch one whose inputs changed, with everything downstream of it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use datagen::atomic::write_atomically;
use datagen::dataset::{DatasetConfig, Manifest, ResolvedConfig, Split};
use datagen::log::FlightLog;
use datagen::residual::ResidualLibrary;
use datagen::scenario::Channels;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::config::{Resolved, TrainConfig};
use crate::dataset::{ResolvedDataset, Teacher};
use crate::deployment::Deployed;
use crate::error::{Error, Result};
use crate::export::{ExportOptions, PARITY_STEPS, PruneAt};
use crate::lab::evaluation::EvaluationConfig;
use crate::lab::evaluation::closed_loop::{closed_loop_evaluation, entries};
use crate::lab::evaluation::hover::hover;
use crate::lab::evaluation::metrics::{Measure, Segments};
use crate::lab::evaluation::offline::{offline_table, real_log_table, run_offline};
use crate::lab::evaluation::sensitivity;
use crate::lab::evaluation::sweep::frequency_sweep;
use crate::lab::evaluation::tables::Instances;
use crate::lab::report::{Example, Report, TrainingResult};
use crate::lab::stage::{Outcome, StageRecord};
use crate::quantize::Width;
use crate::train::{Progress, Which};

/// A pipeline config (`configs/pipeline-quick.toml`); paths relative to its folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineConfig {
    /// Run directory: dataset, runs, artifacts, report.
    pub out: PathBuf,
    /// Dataset config (its stack config is the robot's for every stage).
    pub datagen: PathBuf,
    /// Import mapping of the real logs.
    pub mapping: PathBuf,
    /// Folder of recorded logs (`*.csv`) to import and evaluate on; none: skipped.
    #[serde(default)]
    pub real_logs: Option<PathBuf>,
    /// Overrides of the dataset config (`key=value`, as `--set`).
    #[serde(default)]
    pub datagen_overrides: Vec<String>,
    /// Overrides applied to every training config (e.g. `epochs=20`).
    #[serde(default)]
    pub training_overrides: Vec<String>,
    pub networks: NetworkConfigs,
    /// Real + synthetic training, evaluated leave-one-log-out; none: simulation only.
    #[serde(default)]
    pub real_training: Option<RealTraining>,
    /// How the cascades are exported.
    #[serde(default)]
    pub export: ExportSettings,
    pub evaluation: EvaluationConfig,
}

/// `[export]`: what every exported cascade goes through besides the parity checks.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExportSettings {
    /// Prune each network at this contribution share ([`crate::prune`]); none: unpruned.
    #[serde(default)]
    pub prune_threshold: Option<f32>,
}

/// `[real_training]`: each fold holds one real log out, and retrains the estimators (SNN
/// and ANN) on the synthetic dataset plus the other real logs — from scratch, or from the
/// simulation-only networks with `warm_start`; the held-out log is scored by them beside the
/// simulation-only networks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealTraining {
    /// Sampling weight of the real flights' windows (the synthetic dataset's is 1).
    pub weight: f32,
    /// Loss weight of chosen target channels on the real windows, by channel name (the others
    /// 1), as a dataset's `target_weights`; each name a target of at least one of the folds'
    /// estimators, and applied to those that have it.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub target_weights: BTreeMap<String, f32>,
    /// The same for the retrainings' synthetic windows. A target at weight 0 on both, with
    /// `warm_start.readout_only`, keeps its readout row, hence its output, exactly the
    /// simulation-only network's.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub synthetic_target_weights: BTreeMap<String, f32>,
    /// Targets that the real windows take from the simulation-only estimator's own outputs
    /// instead of the logs' labels (distillation: the fold keeps what the simulator taught it
    /// there); names as in `target_weights`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub teacher_targets: Vec<String>,
    /// Window length and stride over the real flights, steps.
    pub window_steps: usize,
    pub stride_steps: usize,
    /// Folds run: the first `folds` usable logs (file order) are each held out once; 0: all.
    pub folds: usize,
    /// The last this many seconds of each fold's training logs (of those at least twice as
    /// long) validate instead of train, so the fold's best epoch is chosen on real flight
    /// too (0: on the synthetic validation flights alone). At least a window long.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub validation_tail_s: f32,
    /// Dataset config of the folds' synthetic flights, relative to this file (`datagen_overrides`
    /// applied); with `[residual]` on, their residuals are cut from the fold's training logs
    /// only. None: the folds train on the pipeline's dataset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub synthetic: Option<PathBuf>,
    /// Each fold's estimators start from the simulation-only ones' best weights and train
    /// on for this schedule; none: from scratch, on their own configs' schedules.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warm_start: Option<WarmStart>,
    /// Also retrain the estimators, as the folds do, on every usable log (none held out) and
    /// export them with the simulation-only controllers as `artifacts/<cascade>-real.snn`:
    /// the cascades to fly on the robot (scored on the simulator's flights; on the real logs
    /// they trained on, marked as such).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub all_logs: bool,
    /// Exact-label variants of every fold's training flights (`[real_training.augment]`),
    /// drawn from the fold's training logs only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub augment: Option<datagen::augment::AugmentConfig>,
}

impl RealTraining {
    /// The loss weight of each of `estimator`'s targets on the real windows (`synthetic`:
    /// on the synthetic ones): the weights of `target_weights` (`synthetic_target_weights`)
    /// that name one of its targets (estimators may name their yaw rates differently), the
    /// others 1. `path`: this pipeline's file, for errors.
    fn target_weight(&self, path: &Path, estimator: &Resolved, synthetic: bool) -> Result<Vec<f32>> {
        let (by_name, key) = if synthetic {
            (&self.synthetic_target_weights, "synthetic_target_weights")
        } else {
            (&self.target_weights, "target_weights")
        };
        let data = &estimator.config.data;
        let own: BTreeMap<String, f32> =
            by_name.iter().filter(|(name, _)| data.targets.contains(name)).map(|(n, w)| (n.clone(), *w)).collect();
        data.target_weight(&own).map_err(|(suffix, what)| {
            let suffix = suffix.replacen("target_weights", key, 1);
            Error::key(path, format!("real_training.{suffix}"), format!("{what} of {}", estimator.path.display()))
        })
    }

    /// How the folds retrain, as a parenthesis for the report (empty: from scratch, every
    /// weight, the logs' labels).
    fn describe(&self) -> String {
        let mut parts: Vec<String> = Vec::new();
        if let Some(warm) = self.warm_start {
            let what = if warm.readout_only { "their readouts only" } else { "every weight" };
            parts.push(format!(
                "from the simulation-only networks, {what}, {} + {} epochs",
                warm.epochs, warm.fine_tune_epochs
            ));
        }
        if !self.teacher_targets.is_empty() {
            parts.push(format!(
                "{} of the real flights taught by the simulation-only network",
                self.teacher_targets.join(" / ")
            ));
        }
        for (flights, by_name) in [("real", &self.target_weights), ("synthetic", &self.synthetic_target_weights)] {
            if !by_name.is_empty() {
                let weights: Vec<String> = by_name.iter().map(|(name, w)| format!("{name} {w}")).collect();
                parts.push(format!("loss weights on the {flights} flights {}", weights.join(", ")));
            }
        }
        if parts.is_empty() { String::new() } else { format!(" ({})", parts.join("; ")) }
    }

    /// The simulation-only `estimator` as the teacher of its `teacher_targets`, if it has any.
    fn teacher(&self, estimator: &Resolved) -> Option<Teacher> {
        let targets: Vec<bool> =
            estimator.config.data.targets.iter().map(|t| self.teacher_targets.contains(t)).collect();
        let checkpoint = crate::train::checkpoint_path(&estimator.run_dir, Which::Best);
        targets.contains(&true).then_some(Teacher { checkpoint, targets })
    }
}

/// `[real_training.warm_start]`: the folds' schedule from the simulation-only weights.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WarmStart {
    /// Epochs of the first phase (the config's loss and learning rate).
    pub epochs: usize,
    /// Epochs of the fine-tune phase, where the config has one.
    pub fine_tune_epochs: usize,
    /// Both phases' learning rates are the config's times this.
    #[serde(default = "one")]
    pub learning_rate_scale: f64,
    /// Only the readouts train (the training config's `readout_only`): the hidden layers
    /// stay the simulation-only networks'.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub readout_only: bool,
}

fn one() -> f64 {
    1.0
}

fn is_zero(value: &f32) -> bool {
    *value == 0.0
}

/// `[networks]`: training configs. Their `data.dataset` and `out` are replaced by the
/// pipeline's dataset and run directories.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkConfigs {
    pub estimator: PathBuf,
    /// CPG-aware pitch-offset controller.
    pub pitch_controller: PathBuf,
    /// CPG-aware yaw-offset controller.
    #[serde(default)]
    pub yaw_controller: Option<PathBuf>,
    /// CPG-agnostic controller (direct PWM) for the frequency sweep.
    #[serde(default)]
    pub pwm_controller: Option<PathBuf>,
    /// ANN baselines.
    #[serde(default)]
    pub ann_estimator: Option<PathBuf>,
    #[serde(default)]
    pub ann_pitch_controller: Option<PathBuf>,
    #[serde(default)]
    pub ann_yaw_controller: Option<PathBuf>,
}

/// Hex SHA-256 of labelled parts (each length-prefixed, so that no two part lists collide).
pub fn hash(parts: &[&[u8]]) -> String {
    let mut hasher = Sha256::new();
    for part in parts {
        hasher.update((part.len() as u64).to_le_bytes());
        hasher.update(part);
    }
    datagen::hash::hex(&hasher.finalize())
}

/// What a pipeline run reports while it works.
pub trait PipelineProgress: Sync {
    /// A stage starts (`outcome` says whether it is skipped, resumed or run).
    fn stage(&self, name: &str, outcome: Outcome);
    /// Dataset flights done.
    fn flights(&self, done: usize, total: usize);
    /// Training progress of the network being trained.
    fn training(&self) -> &dyn Progress;
}

/// The stage records of a run directory.
struct Stages {
    dir: PathBuf,
}

impl Stages {
    fn read(&self, name: &str, suffix: &str) -> Option<String> {
        std::fs::read_to_string(self.dir.join(format!("{name}.{suffix}"))).ok()
    }

    fn write(&self, name: &str, suffix: &str, hash: &str) -> Result<()> {
        let path = self.dir.join(format!("{name}.{suffix}"));
        write_atomically(&path, |w| w.write_all(hash.as_bytes()).map_err(|e| Error::io(&path, e)))
    }

    /// Runs `work` unless the stage finished with `hash`; `outputs` are removed first when
    /// the stage last started with other inputs. `work` gets whether it resumes.
    fn run(
        &self,
        name: &str,
        hash: &str,
        outputs: &[&Path],
        progress: &dyn PipelineProgress,
        records: &mut Vec<StageRecord>,
        work: impl FnOnce(bool) -> Result<()>,
    ) -> Result<()> {
        let started = Instant::now();
        let outcome = if self.read(name, "done").as_deref() == Some(hash) {
            Outcome::Skipped
        } else if self.read(name, "started").as_deref() == Some(hash) {
            Outcome::Resumed
        } else {
            Outcome::Ran
        };
        progress.stage(name, outcome);
        if outcome != Outcome::Skipped {
            let done = self.dir.join(format!("{name}.done"));
            if done.exists() {
                std::fs::remove_file(&done).map_err(|e| Error::io(&done, e))?;
            }
            if outcome == Outcome::Ran {
                for output in outputs {
                    remove(output)?;
                }
            }
            self.write(name, "started", hash)?;
            work(outcome == Outcome::Resumed)?;
            self.write(name, "done", hash)?;
        }
        records.push(StageRecord { name: name.to_owned(), outcome, wall_s: started.elapsed().as_secs_f64() });
        Ok(())
    }
}

fn remove(path: &Path) -> Result<()> {
    if path.is_dir() {
        std::fs::remove_dir_all(path).map_err(|e| Error::io(path, e))
    } else if path.exists() {
        std::fs::remove_file(path).map_err(|e| Error::io(path, e))
    } else {
        Ok(())
    }
}

/// A trained network of the run.
#[derive(Debug, Clone)]
struct Trained {
    key: &'static str,
    resolved: Resolved,
    hash: String,
}

/// A cascade of an estimator that real + synthetic flights retrain.
struct RetrainedCascade {
    controller: &'static str,
    /// A fold's cascade: the pitch instance, which its held-out log is scored by.
    fold: Option<&'static str>,
    /// The all-logs cascade.
    all_logs: &'static str,
    /// Fixed point, for cores without an FPU (f32 when `None`).
    width: Option<Width>,
}

/// The estimators that real + synthetic flights retrain, and their cascades.
const RETRAINED: [(&str, &[RetrainedCascade]); 2] = [
    (
        "estimator",
        &[
            RetrainedCascade {
                controller: "pitch_controller",
                fold: Some("snn-pitch"),
                all_logs: "snn-pitch-real",
                width: None,
            },
            RetrainedCascade { controller: "yaw_controller", fold: None, all_logs: "snn-yaw-real", width: None },
            // What the ESP32-C3 (no FPU) flies.
            RetrainedCascade {
                controller: "pitch_controller",
                fold: None,
                all_logs: "snn-pitch-real-int16",
                width: Some(Width::Int16),
            },
        ],
    ),
    (
        "ann_estimator",
        &[
            RetrainedCascade {
                controller: "ann_pitch_controller",
                fold: Some("ann-pitch"),
                all_logs: "ann-pitch-real",
                width: None,
            },
            RetrainedCascade { controller: "ann_yaw_controller", fold: None, all_logs: "ann-yaw-real", width: None },
        ],
    ),
];

/// A cascade to export: estimator and controller keys.
const CASCADES: [(&str, &str, &str, Option<Width>); 8] = [
    ("snn-pitch", "estimator", "pitch_controller", None),
    ("snn-yaw", "estimator", "yaw_controller", None),
    ("snn-pwm", "estimator", "pwm_controller", None),
    ("ann-pitch", "ann_estimator", "ann_pitch_controller", None),
    ("ann-yaw", "ann_estimator", "ann_yaw_controller", None),
    // The spiking cascades in fixed point, for cores without an FPU.
    ("snn-pitch-int16", "estimator", "pitch_controller", Some(Width::Int16)),
    ("snn-yaw-int16", "estimator", "yaw_controller", Some(Width::Int16)),
    ("snn-pitch-int8", "estimator", "pitch_controller", Some(Width::Int8)),
];

/// The pipeline config's key of the pruning threshold.
const PRUNE_KEY: &str = "export.prune_threshold";

/// A finished run.
#[derive(Debug, Clone)]
pub struct PipelineSummary {
    pub out: PathBuf,
    pub report: PathBuf,
    /// The report's tables (Markdown), as printed at the end.
    pub tables: String,
    pub stages: Vec<StageRecord>,
}

/// A pipeline config, checked, with its paths resolved.
#[derive(Debug, Clone)]
pub struct LoadedPipeline {
    pub path: PathBuf,
    pub config: PipelineConfig,
    pub out: PathBuf,
    pub datagen: PathBuf,
    pub mapping: PathBuf,
    pub real_logs: Option<PathBuf>,
    /// `real_training.synthetic`, resolved.
    pub fold_synthetic: Option<PathBuf>,
    networks: Vec<(&'static str, PathBuf)>,
}

impl LoadedPipeline {
    /// Reads `path` (`overrides`: `key.path=value`).
    pub fn load(path: &Path, overrides: &[String]) -> Result<LoadedPipeline> {
        let config: PipelineConfig = datagen::config::load(path, overrides)?;
        config.evaluation.validate(path)?;
        if let Some(threshold) = config.export.prune_threshold {
            crate::prune::check_threshold(threshold)
                .map_err(|expected| Error::key(path, PRUNE_KEY, format!("must be {expected}")))?;
        }
        let folder = path.parent().unwrap_or(Path::new("."));
        let n = &config.networks;
        let mut networks =
            vec![("estimator", folder.join(&n.estimator)), ("pitch_controller", folder.join(&n.pitch_controller))];
        for (key, value) in [
            ("yaw_controller", &n.yaw_controller),
            ("pwm_controller", &n.pwm_controller),
            ("ann_estimator", &n.ann_estimator),
            ("ann_pitch_controller", &n.ann_pitch_controller),
            ("ann_yaw_controller", &n.ann_yaw_controller),
        ] {
            if let Some(value) = value {
                networks.push((key, folder.join(value)));
            }
        }
        let has = |key: &str| networks.iter().any(|(k, _)| *k == key);
        if has("ann_estimator") != has("ann_pitch_controller") {
            return Err(Error::key(
                path,
                "networks.ann_estimator",
                "and networks.ann_pitch_controller must be given together (the ANN baseline cascade)",
            ));
        }
        if has("ann_yaw_controller") && !has("ann_estimator") {
            return Err(Error::key(path, "networks.ann_yaw_controller", "needs networks.ann_estimator"));
        }
        if let Some(r) = &config.real_training {
            if !(r.weight.is_finite() && r.weight > 0.0) {
                return Err(Error::key(path, "real_training.weight", "must be finite and > 0"));
            }
            if r.window_steps == 0 || r.stride_steps == 0 {
                return Err(Error::key(path, "real_training.window_steps", "and stride_steps must be ≥ 1"));
            }
            if !(r.validation_tail_s.is_finite() && r.validation_tail_s >= 0.0) {
                return Err(Error::key(path, "real_training.validation_tail_s", "must be finite and ≥ 0 s"));
            }
            if let Some(message) = r.augment.as_ref().and_then(datagen::augment::AugmentConfig::invalid) {
                return Err(Error::key(path, "real_training.augment", message));
            }
            if let Some(warm) = r.warm_start {
                if warm.epochs == 0 {
                    return Err(Error::key(path, "real_training.warm_start.epochs", "must be ≥ 1"));
                }
                if !(warm.learning_rate_scale.is_finite() && warm.learning_rate_scale > 0.0) {
                    return Err(Error::key(
                        path,
                        "real_training.warm_start.learning_rate_scale",
                        "must be finite and > 0",
                    ));
                }
            }
            if let Some(synthetic) = r.synthetic.as_ref().map(|s| folder.join(s))
                && !synthetic.is_file()
            {
                let message = format!("{} is not a dataset config file", synthetic.display());
                return Err(Error::key(path, "real_training.synthetic", message));
            }
            // Checked here against the estimators the folds retrain, before any work starts.
            let mut targets: Vec<String> = Vec::new();
            for (_, network) in networks.iter().filter(|(k, _)| matches!(*k, "estimator" | "ann_estimator")) {
                let estimator = TrainConfig::load(network, &config.training_overrides)?;
                r.target_weight(path, &estimator, false)?;
                r.target_weight(path, &estimator, true)?;
                targets.extend(estimator.config.data.targets);
            }
            let what = || format!("names no target of the estimators ({})", targets.join(", "));
            for (key, by_name) in
                [("target_weights", &r.target_weights), ("synthetic_target_weights", &r.synthetic_target_weights)]
            {
                if let Some(name) = by_name.keys().find(|name| !targets.contains(name)) {
                    return Err(Error::key(path, format!("real_training.{key}.{name}"), what()));
                }
            }
            if let Some(i) = r.teacher_targets.iter().position(|name| !targets.contains(name)) {
                return Err(Error::key(path, format!("real_training.teacher_targets[{i}]"), what()));
            }
        }
        let real_logs = config.real_logs.as_ref().map(|r| folder.join(r));
        if let Some(real) = &real_logs
            && !real.is_dir()
        {
            return Err(Error::key(path, "real_logs", format!("{} is not a folder of recorded logs", real.display())));
        }
        Ok(LoadedPipeline {
            out: folder.join(&config.out),
            datagen: folder.join(&config.datagen),
            mapping: folder.join(&config.mapping),
            real_logs,
            fold_synthetic: config.real_training.as_ref().and_then(|r| r.synthetic.as_ref()).map(|s| folder.join(s)),
            networks,
            path: path.to_path_buf(),
            config,
        })
    }
}

/// A fold's synthetic dataset config (at `path`, with `overrides`), drawing its residuals from
/// every recorded log of `folder` but `held_out`, if any (imported in `real_dir`).
fn fold_synthetic_config(
    path: &Path,
    overrides: &[String],
    folder: &Path,
    real_dir: &Path,
    held_out: Option<&str>,
) -> Result<ResolvedConfig> {
    let config = DatasetConfig::load_with(path, overrides)?;
    if !config.dataset.residual.is_on() {
        return Ok(config);
    }
    let segment_rows = config.dataset.residual.segment_rows(config.stack.sample_period_s());
    let mut library = ResidualLibrary::default();
    for file in datagen::real::recorded_logs(folder)? {
        let name = file.file_name().unwrap_or_default().to_string_lossy().into_owned();
        if Some(name.as_str()) != held_out {
            library.add_recorded(&file, &FlightLog::read(&real_dir.join(&name))?, segment_rows)?;
        }
    }
    Ok(config.with_residuals(library))
}

fn canonical(path: &Path, overrides: &[String]) -> Result<Vec<u8>> {
    datagen::config::canonical(path, overrides).map(String::into_bytes)
}

const VERSION: &[u8] = concat!("snn-train ", env!("CARGO_PKG_VERSION")).as_bytes();

/// Runs (or re-runs) the pipeline.
pub fn run(pipeline: &LoadedPipeline, progress: &dyn PipelineProgress) -> Result<PipelineSummary> {
    let out = &pipeline.out;
    let stages = Stages { dir: out.join("stages") };
    std::fs::create_dir_all(&stages.dir).map_err(|e| Error::io(&stages.dir, e))?;
    let mut records = Vec::new();

    // 1. Dataset, and the recorded flight every export's parity vector is made from.
    let c = &pipeline.config;
    let dataset_config = DatasetConfig::load_with(&pipeline.datagen, &c.datagen_overrides)?;
    if let Some(r) = &c.real_training {
        // A tail shorter than a window would validate nothing and train on less.
        let window_s = r.window_steps as f32 * dataset_config.stack.sample_period_s();
        if r.validation_tail_s > 0.0 && r.validation_tail_s < window_s {
            return Err(Error::key(
                &pipeline.path,
                "real_training.validation_tail_s",
                format!("must be 0 or at least a window: {window_s} s (real_training.window_steps)"),
            ));
        }
    }
    let data_dir = out.join("data");
    let parity_flight = out.join("parity-flight.csv");
    let prune = c.export.prune_threshold.map(|threshold| PruneAt { threshold, set_in: (&pipeline.path, PRUNE_KEY) });
    let stack_path = pipeline.datagen.parent().unwrap_or(Path::new(".")).join(&dataset_config.dataset.stack);
    let data_hash =
        hash(&[b"data", VERSION, &canonical(&pipeline.datagen, &c.datagen_overrides)?, &canonical(&stack_path, &[])?]);
    stages.run("data", &data_hash, &[&data_dir, &parity_flight], progress, &mut records, |_| {
        datagen::dataset::generate(&pipeline.datagen, &dataset_config, &data_dir, &|d, t| progress.flights(d, t))?;
        parity_log(&dataset_config)?.write(&parity_flight)
    })?;
    let stack = dataset_config.stack;

    // 2. Real logs.
    let real_dir = out.join("real");
    let mut real_hash = String::new();
    if let Some(folder) = &pipeline.real_logs {
        let recorded = datagen::real::recorded_logs(folder)?;
        let mut parts: Vec<Vec<u8>> = vec![
            b"real".to_vec(),
            VERSION.to_vec(),
            canonical(&pipeline.mapping, &[])?,
            data_hash.clone().into_bytes(),
        ];
        for file in &recorded {
            parts.push(file.file_name().unwrap_or_default().to_string_lossy().as_bytes().to_vec());
            parts.push(std::fs::read(file).map_err(|e| Error::io(file, e))?);
        }
        real_hash = hash(&parts.iter().map(Vec::as_slice).collect::<Vec<_>>());
        stages.run("real", &real_hash, &[&real_dir], progress, &mut records, |_| {
            let mapping = datagen::mapping::Mapping::load(&pipeline.mapping)?;
            std::fs::create_dir_all(&real_dir).map_err(|e| Error::io(&real_dir, e))?;
            for file in &recorded {
                let (log, _) = datagen::import::import(file, &pipeline.mapping, &mapping, &stack, None)?;
                log.write(&real_dir.join(file.file_name().unwrap_or_default()))?;
            }
            Ok(())
        })?;
    }

    // 3. Training.
    let mut trained: Vec<Trained> = Vec::new();
    for (key, config_path) in &pipeline.networks {
        let mut resolved = TrainConfig::load(config_path, &c.training_overrides)?;
        let data = &resolved.config.data;
        resolved.datasets = vec![ResolvedDataset {
            name: "synthetic".to_owned(),
            path: data_dir.clone(),
            weight: 1.0,
            window_steps: data.window_steps,
            stride_steps: data.stride_steps,
            target_weight: vec![1.0; data.targets.len()],
            teacher: None,
            key: "data.dataset".to_owned(),
            window_key: "data.window_steps".to_owned(),
        }];
        resolved.run_dir = out.join("train").join(&resolved.config.name);
        if trained.iter().any(|t| t.resolved.config.name == resolved.config.name) {
            return Err(Error::key(
                config_path,
                "name",
                "is the name of another network of this pipeline (run directories would collide)",
            ));
        }
        let train_hash =
            hash(&[b"train", VERSION, &canonical(config_path, &c.training_overrides)?, data_hash.as_bytes()]);
        let stage = format!("train-{}", resolved.config.name);
        stages.run(&stage, &train_hash, &[&resolved.run_dir], progress, &mut records, |_| {
            crate::train::train(&resolved, true, progress.training()).map(drop)
        })?;
        trained.push(Trained { key, resolved, hash: train_hash });
    }

    // 4. Export, each cascade checked against the trained networks.
    let artifacts_dir = out.join("artifacts");
    std::fs::create_dir_all(&artifacts_dir).map_err(|e| Error::io(&artifacts_dir, e))?;
    let mut exported: Vec<(&'static str, PathBuf, String)> = Vec::new();
    for (cascade, estimator_key, controller_key, quantize) in CASCADES {
        let find = |key: &str| trained.iter().find(|t| t.key == key);
        let (Some(estimator), Some(controller)) = (find(estimator_key), find(controller_key)) else { continue };
        let artifact = artifacts_dir.join(format!("{cascade}.snn"));
        // The f32 spiking cascades also as NIR graphs, for snnTorch, Norse and the like.
        let nir = (cascade.starts_with("snn-") && quantize.is_none()).then(|| artifact.with_extension("nir"));
        let stage = format!("export-{cascade}");
        let export_hash = export_cascade(
            &stages,
            &stage,
            estimator,
            controller,
            &artifact,
            &stack,
            ExportOptions { flight: Some(&parity_flight), quantize, prune, nir: nir.as_deref() },
            progress,
            &mut records,
        )?;
        if artifact.exists() {
            exported.push((cascade, artifact, export_hash));
        } else {
            not_deployed(cascade, progress);
        }
    }

    // 5. Real + synthetic: each leave-one-log-out fold retrains the estimators on the
    // synthetic flights plus the other real logs, and (`all_logs`) one retraining on every
    // usable log gives the cascades to fly on the robot; all with the simulation-only
    // controllers.
    let mut folds: Vec<Fold> = Vec::new();
    let mut unusable: Vec<(String, String)> = Vec::new();
    if let (Some(folder), Some(real_training)) = (&pipeline.real_logs, &c.real_training) {
        let mut usable = Vec::new();
        for file in datagen::real::recorded_logs(folder)? {
            let name = file.file_name().unwrap_or_default().to_string_lossy().into_owned();
            let log = FlightLog::read(&real_dir.join(&name))?;
            match datagen::real::unusable_reason(&log, stack.sample_period_s()) {
                Some(reason) => {
                    progress.training().note(&format!("real log {name} is not trained on: {reason}"));
                    unusable.push((name, reason));
                }
                None => usable.push(name),
            }
        }
        let count = if usable.len() < 2 {
            progress.training().note(&format!(
                "leave-one-log-out needs two real logs that can be trained on; {} has {}",
                folder.display(),
                usable.len()
            ));
            0
        } else if real_training.folds == 0 {
            usable.len()
        } else {
            real_training.folds.min(usable.len())
        };
        let mut retrainings: Vec<Option<&String>> = usable.iter().take(count).map(Some).collect();
        if real_training.all_logs && !usable.is_empty() {
            retrainings.push(None);
        }
        let real_text = toml::to_string(real_training).map_err(|e| Error::file(&pipeline.path, e.to_string()))?;
        for held_out in retrainings {
            let (prefix, fold_dir) = match held_out {
                Some(log) => {
                    let stem = Path::new(log).file_stem().unwrap_or_default().to_string_lossy().into_owned();
                    (format!("fold-{stem}"), out.join("folds").join(&stem))
                }
                None => ("all-logs".to_owned(), out.join("all-logs")),
            };
            let dataset_dir = fold_dir.join("real");
            let tail_s = real_training.validation_tail_s;
            let held_out_name = held_out.map_or(&b""[..], |log| log.as_bytes());
            let augment = real_training.augment.as_ref();
            let augment_text =
                augment.map(toml::to_string).transpose().map_err(|e| Error::file(&pipeline.path, e.to_string()))?;
            let fold_hash = hash(&[
                b"fold",
                VERSION,
                real_hash.as_bytes(),
                held_out_name,
                &tail_s.to_le_bytes(),
                augment_text.unwrap_or_default().as_bytes(),
            ]);
            stages.run(&format!("{prefix}-data"), &fold_hash, &[&dataset_dir], progress, &mut records, |_| {
                let split = datagen::real::RealSplit {
                    validation: Vec::new(),
                    test: held_out.into_iter().cloned().collect(),
                    validation_tail_s: tail_s,
                    augment: augment.cloned(),
                };
                datagen::real::build(folder, &pipeline.mapping, &stack, &split, true, &dataset_dir).map(drop)
            })?;
            // The fold's synthetic flights carry the residuals of its training logs only.
            let synthetic_dir = fold_dir.join("synthetic");
            let synthetic = pipeline.fold_synthetic.as_ref().map(|config| (config, &synthetic_dir));
            let mut synthetic_hash = String::new();
            if let Some((config_path, synthetic_dir)) = synthetic {
                synthetic_hash = hash(&[
                    b"fold-synthetic",
                    VERSION,
                    &canonical(config_path, &c.datagen_overrides)?,
                    &canonical(&stack_path, &[])?,
                    fold_hash.as_bytes(),
                ]);
                let stage = format!("{prefix}-synthetic");
                stages.run(&stage, &synthetic_hash, &[synthetic_dir], progress, &mut records, |_| {
                    let held_out = held_out.map(String::as_str);
                    let config = fold_synthetic_config(config_path, &c.datagen_overrides, folder, &real_dir, held_out)?;
                    let generate = |d, t| progress.flights(d, t);
                    datagen::dataset::generate(config_path, &config, synthetic_dir, &generate).map(drop)
                })?;
            }
            let mut fold = Fold { log: held_out.cloned().unwrap_or_default(), artifacts: Vec::new() };
            for (estimator_key, cascades) in RETRAINED {
                let find = |key: &str| trained.iter().find(|t| t.key == key);
                let Some(base) = find(estimator_key) else { continue };
                let mut resolved = base.resolved.clone();
                resolved.run_dir = fold_dir.join("train").join(&resolved.config.name);
                if let Some(warm) = real_training.warm_start {
                    resolved.config.epochs = warm.epochs;
                    resolved.config.optimizer.learning_rate *= warm.learning_rate_scale;
                    resolved.config.readout_only = warm.readout_only;
                    if let Some(fine_tune) = &mut resolved.config.fine_tune {
                        fine_tune.epochs = warm.fine_tune_epochs;
                        fine_tune.learning_rate *= warm.learning_rate_scale;
                    }
                }
                if let Some((_, synthetic_dir)) = synthetic {
                    resolved.datasets[0].path = synthetic_dir.clone();
                }
                resolved.datasets[0].target_weight =
                    real_training.target_weight(&pipeline.path, &base.resolved, true)?;
                let target_weight = real_training.target_weight(&pipeline.path, &base.resolved, false)?;
                resolved.datasets.push(ResolvedDataset {
                    name: "real".to_owned(),
                    path: dataset_dir.clone(),
                    weight: real_training.weight,
                    window_steps: real_training.window_steps,
                    stride_steps: real_training.stride_steps,
                    target_weight,
                    teacher: real_training.teacher(&base.resolved),
                    key: "real_training".to_owned(),
                    window_key: "real_training.window_steps".to_owned(),
                });
                let train_hash = hash(&[
                    b"fold-train",
                    VERSION,
                    base.hash.as_bytes(),
                    fold_hash.as_bytes(),
                    real_text.as_bytes(),
                    synthetic_hash.as_bytes(),
                ]);
                let stage = format!("{prefix}-train-{}", resolved.config.name);
                stages.run(&stage, &train_hash, &[&resolved.run_dir], progress, &mut records, |_| {
                    let (latest, _) = crate::train::checkpoint_paths(&resolved.run_dir);
                    if real_training.warm_start.is_some() && !latest.exists() {
                        let best = crate::train::checkpoint_path(&base.resolved.run_dir, Which::Best);
                        let device = resolved.config.backend.device(false);
                        let weights = crate::train::load_weights(&best, &base.resolved, &device)?;
                        crate::train::save_initial(&resolved, &weights)?;
                    }
                    crate::train::train(&resolved, true, progress.training()).map(drop)
                })?;
                let estimator = Trained { key: estimator_key, resolved, hash: train_hash };
                // The all-logs cascades sit beside the simulation-only artifacts.
                for &RetrainedCascade { controller, fold: fold_cascade, all_logs: all_logs_cascade, width } in
                    cascades.iter()
                {
                    let Some(controller) = find(controller) else { continue };
                    let (name, artifact, stage) = match (held_out, fold_cascade) {
                        (Some(_), Some(cascade)) => {
                            (cascade, fold_dir.join(format!("{cascade}.snn")), format!("{prefix}-export-{cascade}"))
                        }
                        (Some(_), None) => continue,
                        (None, _) => (
                            all_logs_cascade,
                            artifacts_dir.join(format!("{all_logs_cascade}.snn")),
                            format!("export-{all_logs_cascade}"),
                        ),
                    };
                    let export_hash = export_cascade(
                        &stages,
                        &stage,
                        &estimator,
                        controller,
                        &artifact,
                        &stack,
                        ExportOptions { flight: Some(&parity_flight), quantize: width, prune, nir: None },
                        progress,
                        &mut records,
                    )?;
                    match held_out {
                        Some(_) => fold.artifacts.push((name, artifact, export_hash)),
                        None if artifact.exists() => exported.push((name, artifact, export_hash)),
                        None => not_deployed(name, progress),
                    }
                }
            }
            if held_out.is_some() {
                folds.push(fold);
            }
        }
    }

    // 6. Evaluation and report.
    let report_dir = out.join("report");
    let evaluation_text =
        toml::to_string(&pipeline.config.evaluation).map_err(|e| Error::file(&pipeline.path, e.to_string()))?;
    let mut parts: Vec<&[u8]> =
        vec![b"report", VERSION, evaluation_text.as_bytes(), data_hash.as_bytes(), real_hash.as_bytes()];
    parts.extend(exported.iter().map(|(_, _, h)| h.as_bytes()));
    parts.extend(folds.iter().flat_map(|f| f.artifacts.iter().map(|(_, _, h)| h.as_bytes())));
    let report_hash = hash(&parts);
    let report_path = report_dir.join("report.md");
    let stage_records = records.clone();
    stages.run("report", &report_hash, &[&report_dir], progress, &mut records, |_| {
        let deployed: Vec<Deployed> =
            exported.iter().map(|(name, path, _)| Deployed::load(name, path)).collect::<Result<_>>()?;
        let real_logs = match &pipeline.real_logs {
            Some(folder) => datagen::real::recorded_logs(folder)?
                .iter()
                .map(|f| {
                    let name = f.file_name().unwrap_or_default();
                    Ok((name.to_string_lossy().into_owned(), FlightLog::read(&real_dir.join(name))?))
                })
                .collect::<Result<Vec<_>>>()?,
            None => Vec::new(),
        };
        let folds: Vec<(String, Vec<Deployed>)> = folds
            .iter()
            .map(|f| {
                let deployed =
                    f.artifacts.iter().map(|(name, path, _)| Deployed::load(name, path)).collect::<Result<_>>()?;
                Ok((f.log.clone(), deployed))
            })
            .collect::<Result<_>>()?;
        let retraining = c.real_training.as_ref().map(RealTraining::describe).unwrap_or_default();
        let real = RealEvaluation { logs: &real_logs, folds: &folds, unusable: &unusable, retraining };
        let report = evaluate(pipeline, &dataset_config, &data_dir, &deployed, &trained, &real, &artifacts_dir)?;
        crate::lab::report::write(&report_dir, &report, &stage_records, stack.sample_period_s(), &stack)
    })?;
    let text = std::fs::read_to_string(&report_path).map_err(|e| Error::io(&report_path, e))?;
    Ok(PipelineSummary { out: out.clone(), report: report_path, tables: text, stages: records })
}

/// The real-log tables, RMSE and mean error: per log, each kind's simulation-only cascade,
/// when a fold held the log out that fold's real + synthetic cascade, and the cascades
/// retrained on every log.
fn real_tables(
    kinds: &[(&str, Instances)],
    all_logs_kinds: &[(&str, Instances)],
    real: &RealEvaluation,
    stack: &snn_infer::stack::StackConfig,
    segments: Segments,
) -> Result<Vec<crate::lab::evaluation::tables::Table>> {
    let mut columns: Vec<String> = kinds.iter().map(|(n, _)| format!("{n} (sim)")).collect();
    // The folds retrain the f32 kinds' estimators.
    let fold_kinds: Vec<(&str, &str)> = kinds
        .iter()
        .filter_map(|(n, _)| match *n {
            "SNN" => Some((*n, "snn-pitch")),
            "ANN" => Some((*n, "ann-pitch")),
            _ => None,
        })
        .collect();
    if !real.folds.is_empty() {
        columns.extend(fold_kinds.iter().map(|(n, _)| format!("{n} (real + sim, log held out)")));
    }
    columns.extend(all_logs_kinds.iter().map(|(n, _)| format!("{n} (all logs, this one trained on)")));
    let scored: Vec<_> = real
        .logs
        .iter()
        .map(|(name, log)| {
            let mut cascades: Vec<Option<&Deployed>> = kinds.iter().map(|(_, i)| Some(i.pitch)).collect();
            if !real.folds.is_empty() {
                let fold = real.folds.iter().find(|(held_out, _)| held_out == name);
                cascades.extend(
                    fold_kinds
                        .iter()
                        .map(|(_, k)| fold.and_then(|(_, deployed)| deployed.iter().find(|d| d.name == *k))),
                );
            }
            cascades.extend(all_logs_kinds.iter().map(|(_, i)| Some(i.pitch)));
            (name.clone(), log, cascades)
        })
        .collect();
    let mut table = real_log_table(&columns, &scored, stack, segments, Measure::Rmse)?;
    let mut bias = real_log_table(&columns, &scored, stack, segments, Measure::MeanError)?;
    bias.note.push_str(" Columns as in the table above.");
    table.note.push_str(&format!(
        " \"sim\": the pipeline's networks, trained on simulated flights only (the simulator was calibrated on real logs, these among them). \"real + sim\": estimators retrained{} on the synthetic flights plus every other real log (leave-one-log-out), with the same controllers; a log's cell is empty where no fold held it out.",
        real.retraining
    ));
    if !all_logs_kinds.is_empty() {
        table.note.push_str(" \"all logs\": the same retraining on every usable log, none held out — the cascades to fly on the robot (`artifacts/*-real.snn`) — scored on logs they trained on, so not held out.");
    }
    for (log, reason) in real.unusable {
        table.note.push_str(&format!(" {log} is not trained on: {reason}."));
    }
    Ok(vec![table, bias])
}

/// One leave-one-log-out fold: the held-out log and its cascades `(name, artifact, hash)`.
struct Fold {
    log: String,
    artifacts: Vec<(&'static str, PathBuf, String)>,
}

/// The real logs as the report scores them.
struct RealEvaluation<'a> {
    logs: &'a [(String, FlightLog)],
    /// Per fold, the held-out log and the cascades that never saw it.
    folds: &'a [(String, Vec<Deployed>)],
    /// Logs not trained on, and why.
    unusable: &'a [(String, String)],
    /// How the folds retrain the estimators, for the table's note.
    retraining: String,
}

/// Exports and parity-checks a cascade as a stage (its summary beside the artifact); returns
/// the stage's hash (of the two trainings it exports).
#[allow(clippy::too_many_arguments)]
fn export_cascade(
    stages: &Stages,
    stage: &str,
    estimator: &Trained,
    controller: &Trained,
    artifact: &Path,
    stack: &snn_infer::stack::StackConfig,
    options: ExportOptions,
    progress: &dyn PipelineProgress,
    records: &mut Vec<StageRecord>,
) -> Result<String> {
    let width = options.quantize.map_or("f32", Width::name);
    let prune = options.prune.map_or_else(|| "unpruned".to_owned(), |at| at.threshold.to_string());
    let export_hash = hash(&[
        b"export",
        VERSION,
        estimator.hash.as_bytes(),
        controller.hash.as_bytes(),
        width.as_bytes(),
        prune.as_bytes(),
        if options.nir.is_some() { b"nir" } else { b"" },
    ]);
    let (parity, flight) = (crate::export::parity_path(artifact), crate::export::flight_path(artifact));
    let summary = artifact.with_extension("export.txt");
    let nir = options.nir.map(|path| crate::export::nir_paths(path, 2)).unwrap_or_default();
    let outputs: Vec<&Path> =
        [artifact, &parity, &flight, &summary].into_iter().chain(nir.iter().map(PathBuf::as_path)).collect();
    stages.run(stage, &export_hash, &outputs, progress, records, |_| {
        let report = crate::export::export(
            &estimator.resolved,
            Some(&controller.resolved),
            Which::Best,
            artifact,
            stack,
            options,
        )?;
        let mut text = crate::lab::report::parity_markdown(&report);
        if !report.passes() && options.quantize.is_some() {
            // A fixed-point cascade that does not follow the trained one closely enough is
            // reported, not deployed (export wrote no artifact); the f32 cascades still are.
            text = format!("**Not deployed**: below its parity criteria.\n\n{text}");
        } else if !report.passes() {
            return Err(Error::file(
                artifact,
                format!("parity check failed: a runtime does not compute what the trained model computes\n{text}"),
            ));
        }
        write_atomically(&summary, |w| w.write_all(text.as_bytes()).map_err(|e| Error::io(&summary, e)))
    })?;
    Ok(export_hash)
}

/// Says that a fixed-point cascade below its parity criteria was not written (the report's
/// parity section has its table).
fn not_deployed(cascade: &str, progress: &dyn PipelineProgress) {
    progress.training().note(&format!("{cascade} is not deployed: below its parity criteria (report)"));
}

/// A baseline flight of the first synthetic scenario that flies both channels, long
/// enough for a parity vector: what every export replays.
fn parity_log(config: &ResolvedConfig) -> Result<FlightLog> {
    let d = &config.dataset;
    let scenario =
        d.scenarios.iter().chain(&d.demonstrations).find(|s| s.channels == Channels::Both).ok_or_else(|| {
            Error::key(
                Path::new("datagen config"),
                "scenarios",
                "needs a scenario with channels = \"both\" for the parity flight",
            )
        })?;
    let duration_s = d.parked_s + (PARITY_STEPS as f32 + 500.0) * config.stack.sample_period_s();
    let entry = &entries(&scenario.name, 1, duration_s, d.frequency.nominal_hz, d.seed ^ 0x9a41_7e57)[0];
    Ok(datagen::dataset::generate_flight(config, entry))
}

fn evaluate(
    pipeline: &LoadedPipeline,
    dataset: &ResolvedConfig,
    data_dir: &Path,
    deployed: &[Deployed],
    trained: &[Trained],
    real: &RealEvaluation,
    artifacts_dir: &Path,
) -> Result<Report> {
    let stack = &dataset.stack;
    let dt = stack.sample_period_s();
    let evaluation = &pipeline.config.evaluation;
    let segments = Segments::new(evaluation, dt);
    let get = |name: &str| deployed.iter().find(|d| d.name == name);
    let snn =
        get("snn-pitch").ok_or_else(|| Error::file(&pipeline.path, "no SNN pitch-offset cascade was exported"))?;
    let mut kinds = vec![("SNN", Instances { pitch: snn, yaw: get("snn-yaw") })];
    let instances = |list: &[(&'static str, &str, &str)]| -> Vec<(&'static str, Instances)> {
        list.iter()
            .filter_map(|&(kind, pitch, yaw)| get(pitch).map(|pitch| (kind, Instances { pitch, yaw: get(yaw) })))
            .collect()
    };
    kinds.extend(instances(&[
        ("SNN int16", "snn-pitch-int16", "snn-yaw-int16"),
        ("SNN int8", "snn-pitch-int8", ""),
        ("ANN", "ann-pitch", "ann-yaw"),
    ]));
    let simulation_only = kinds.len();
    // Retrained on every real log (`real_training.all_logs`): apart in the real-log table.
    kinds.extend(instances(&[
        ("SNN real + sim", "snn-pitch-real", "snn-yaw-real"),
        ("ANN real + sim", "ann-pitch-real", "ann-yaw-real"),
    ]));

    let manifest = Manifest::load(data_dir)?;
    let test: Vec<(String, FlightLog)> = manifest
        .flights
        .iter()
        .filter(|f| f.split == Split::Test)
        .map(|f| Ok((f.file.clone(), FlightLog::read(&data_dir.join(&f.file))?)))
        .collect::<Result<_>>()?;
    let offline = offline_table(&kinds, &test, stack, segments)?;
    let (sim_kinds, all_logs_kinds) = kinds.split_at(simulation_only);
    let real =
        if real.logs.is_empty() { Vec::new() } else { real_tables(sim_kinds, all_logs_kinds, real, stack, segments)? };
    let closed_loop = closed_loop_evaluation(dataset, evaluation, &kinds, segments)?;
    let yaw_networks: Vec<(&str, &Deployed)> = kinds.iter().filter_map(|(n, i)| i.yaw.map(|d| (*n, d))).collect();
    let hover = hover(dataset, evaluation, &yaw_networks)?;
    let mut sweepers = vec![("SNN CPG-aware", snn)];
    if let Some(pwm) = get("snn-pwm") {
        sweepers.push(("SNN CPG-agnostic", pwm));
    }
    let sweep = frequency_sweep(dataset, evaluation, &sweepers, segments)?;
    let costs = deployed.iter().map(|d| crate::lab::onboard::cascade_cost(d, 5)).collect::<Result<Vec<_>>>()?;
    let sensitivity = deployed
        .iter()
        .map(|d| {
            let samples = sensitivity::flight_samples(d, &crate::export::flight_path(&d.path))?;
            sensitivity::sensitivity(d, &samples)
        })
        .collect::<Result<Vec<_>>>()?;

    let example = test.iter().find(|(_, log)| log.get(datagen::log::Column::RefPitch).is_some()).map(|(name, log)| {
        let outputs =
            kinds.iter().map(|(n, i)| Ok((n.to_string(), run_offline(i.pitch, log)?))).collect::<Result<Vec<_>>>();
        outputs.map(|outputs| Example { flight: name.clone(), log: log.clone(), outputs })
    });
    let training = trained
        .iter()
        .map(|t| {
            let metrics = t.resolved.run_dir.join("metrics.csv");
            let best = crate::lab::report::best_epoch(&metrics)?;
            Ok(TrainingResult { network: t.resolved.config.name.clone(), best, metrics })
        })
        .collect::<Result<Vec<_>>>()?;
    let all_logs = RETRAINED.iter().flat_map(|(_, cascades)| cascades.iter().map(|c| c.all_logs));
    let parity = CASCADES
        .iter()
        .map(|(name, _, _, _)| *name)
        .chain(all_logs)
        .filter_map(|name| {
            let path = artifacts_dir.join(format!("{name}.export.txt"));
            std::fs::read_to_string(&path).ok().map(|text| (name.to_string(), text))
        })
        .collect();
    Ok(Report {
        training,
        parity,
        offline,
        real,
        closed_loop,
        hover,
        sweep,
        costs,
        sensitivity,
        example: example.transpose()?,
        dataset_minutes: manifest.minutes(),
    })
}
