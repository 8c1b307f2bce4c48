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

use std::path::{Path, PathBuf};
use std::time::Instant;

use datagen::atomic::write_atomically;
use datagen::dataset::{DatasetConfig, Manifest, ResolvedConfig, Split};
use datagen::log::FlightLog;
use datagen::scenario::Channels;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::config::{Resolved, TrainConfig};
use crate::deployment::Deployed;
use crate::error::{Error, Result};
use crate::export::PARITY_STEPS;
use crate::lab::evaluation::EvaluationConfig;
use crate::lab::evaluation::closed_loop::{closed_loop_evaluation, entries};
use crate::lab::evaluation::hover::hover;
use crate::lab::evaluation::metrics::Segments;
use crate::lab::evaluation::offline::{offline_table, real_log_table, run_offline};
use crate::lab::evaluation::sweep::frequency_sweep;
use crate::lab::evaluation::tables::Instances;
use crate::lab::report::{Example, Report, TrainingResult};
use crate::lab::stage::{Outcome, StageRecord};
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
    pub evaluation: EvaluationConfig,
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
    hasher.finalize().iter().map(|b| format!("{b:02x}")).collect()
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

/// A cascade to export: estimator and controller keys.
const CASCADES: [(&str, &str, &str); 5] = [
    ("snn-pitch", "estimator", "pitch_controller"),
    ("snn-yaw", "estimator", "yaw_controller"),
    ("snn-pwm", "estimator", "pwm_controller"),
    ("ann-pitch", "ann_estimator", "ann_pitch_controller"),
    ("ann-yaw", "ann_estimator", "ann_yaw_controller"),
];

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
    networks: Vec<(&'static str, PathBuf)>,
}

impl LoadedPipeline {
    /// Reads `path` (`overrides`: `key.path=value`).
    pub fn load(path: &Path, overrides: &[String]) -> Result<LoadedPipeline> {
        let config: PipelineConfig = datagen::config::load(path, overrides)?;
        config.evaluation.validate(path)?;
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
            networks,
            path: path.to_path_buf(),
            config,
        })
    }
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
    let data_dir = out.join("data");
    let parity_flight = out.join("parity-flight.csv");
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
        let recorded = recorded_logs(folder)?;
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
        resolved.dataset = data_dir.clone();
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
    for (cascade, estimator_key, controller_key) in CASCADES {
        let find = |key: &str| trained.iter().find(|t| t.key == key);
        let (Some(estimator), Some(controller)) = (find(estimator_key), find(controller_key)) else { continue };
        let artifact = artifacts_dir.join(format!("{cascade}.snn"));
        let (parity, flight) = (crate::export::parity_path(&artifact), crate::export::flight_path(&artifact));
        let summary = artifact.with_extension("export.txt");
        let export_hash = hash(&[b"export", VERSION, estimator.hash.as_bytes(), controller.hash.as_bytes()]);
        stages.run(
            &format!("export-{cascade}"),
            &export_hash,
            &[&artifact, &parity, &flight, &summary],
            progress,
            &mut records,
            |_| {
                let report = crate::export::export(
                    &estimator.resolved,
                    Some(&controller.resolved),
                    Which::Best,
                    &artifact,
                    Some(&parity_flight),
                    &stack,
                )?;
                let text = crate::lab::report::parity_markdown(&report);
                if !report.passes() {
                    return Err(Error::file(
                        &artifact,
                        format!(
                            "parity check failed: a runtime does not compute what the trained model computes\n{text}"
                        ),
                    ));
                }
                write_atomically(&summary, |w| w.write_all(text.as_bytes()).map_err(|e| Error::io(&summary, e)))
            },
        )?;
        exported.push((cascade, artifact, export_hash));
    }

    // 5. Evaluation and report.
    let report_dir = out.join("report");
    let evaluation_text =
        toml::to_string(&pipeline.config.evaluation).map_err(|e| Error::file(&pipeline.path, e.to_string()))?;
    let mut parts: Vec<&[u8]> =
        vec![b"report", VERSION, evaluation_text.as_bytes(), data_hash.as_bytes(), real_hash.as_bytes()];
    parts.extend(exported.iter().map(|(_, _, h)| h.as_bytes()));
    let report_hash = hash(&parts);
    let report_path = report_dir.join("report.md");
    let stage_records = records.clone();
    stages.run("report", &report_hash, &[&report_dir], progress, &mut records, |_| {
        let deployed: Vec<Deployed> =
            exported.iter().map(|(name, path, _)| Deployed::load(name, path)).collect::<Result<_>>()?;
        let real_logs = match &pipeline.real_logs {
            Some(folder) => recorded_logs(folder)?
                .iter()
                .map(|f| {
                    let name = f.file_name().unwrap_or_default();
                    Ok((name.to_string_lossy().into_owned(), FlightLog::read(&real_dir.join(name))?))
                })
                .collect::<Result<Vec<_>>>()?,
            None => Vec::new(),
        };
        let report = evaluate(pipeline, &dataset_config, &data_dir, &deployed, &trained, &real_logs, &artifacts_dir)?;
        crate::lab::report::write(&report_dir, &report, &stage_records, stack.sample_period_s(), &stack)
    })?;
    let text = std::fs::read_to_string(&report_path).map_err(|e| Error::io(&report_path, e))?;
    Ok(PipelineSummary { out: out.clone(), report: report_path, tables: text, stages: records })
}

/// The recorded logs of a folder, sorted.
fn recorded_logs(folder: &Path) -> Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(folder)
        .map_err(|e| Error::io(folder, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "csv"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(Error::file(folder, "holds no recorded logs (*.csv)"));
    }
    Ok(files)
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
    real_logs: &[(String, FlightLog)],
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
    if let Some(ann) = get("ann-pitch") {
        kinds.push(("ANN", Instances { pitch: ann, yaw: get("ann-yaw") }));
    }

    let manifest = Manifest::load(data_dir)?;
    let test: Vec<(String, FlightLog)> = manifest
        .flights
        .iter()
        .filter(|f| f.split == Split::Test)
        .map(|f| Ok((f.file.clone(), FlightLog::read(&data_dir.join(&f.file))?)))
        .collect::<Result<_>>()?;
    let offline = offline_table(&kinds, &test, stack, segments)?;
    let estimators: Vec<(&str, &Deployed)> = kinds.iter().map(|(n, i)| (*n, i.pitch)).collect();
    let real = (!real_logs.is_empty()).then(|| real_log_table(&estimators, real_logs, stack, segments)).transpose()?;
    let closed_loop = closed_loop_evaluation(dataset, evaluation, &kinds, segments)?;
    let yaw_networks: Vec<(&str, &Deployed)> = kinds.iter().filter_map(|(n, i)| i.yaw.map(|d| (*n, d))).collect();
    let hover = hover(dataset, evaluation, &yaw_networks)?;
    let mut sweepers = vec![("SNN CPG-aware", snn)];
    if let Some(pwm) = get("snn-pwm") {
        sweepers.push(("SNN CPG-agnostic", pwm));
    }
    let sweep = frequency_sweep(dataset, evaluation, &sweepers, segments)?;
    let costs = deployed.iter().map(|d| crate::lab::onboard::cascade_cost(d, 5)).collect::<Result<Vec<_>>>()?;

    let example = test.iter().find(|(_, log)| log.get(datagen::log::Column::RefPitch).is_some()).map(|(name, log)| {
        let outputs =
            kinds.iter().map(|(n, i)| Ok((n.to_string(), run_offline(i.pitch, log)?))).collect::<Result<Vec<_>>>();
        outputs.map(|outputs| Example { flight: name.clone(), log: log.clone(), outputs })
    });
    let training = trained
        .iter()
        .map(|t| {
            let best = crate::lab::report::best_epoch(&t.resolved.run_dir.join("metrics.csv"))?;
            Ok(TrainingResult { network: t.resolved.config.name.clone(), best })
        })
        .collect::<Result<Vec<_>>>()?;
    let parity = CASCADES
        .iter()
        .filter_map(|(name, _, _)| {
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
        example: example.transpose()?,
        dataset_minutes: manifest.minutes(),
    })
}
