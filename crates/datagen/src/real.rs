//! Real datasets: a folder of recorded logs, imported and labelled by replaying the baseline
//! stack over each log's IMU (as the seed paper labels its real flights), in the directory
//! format of a generated dataset — group `real`, one flight per log, split by log (and, on
//! request, each training log's last seconds a validation flight of their own).
//!
//! `flights/NNNN.csv` holds the labels (the replayed stack: attitude, RLS means, offsets,
//! yaw-rate target) with the log's IMU and references; `onboard/NNNN.csv` beside it holds the
//! imported log itself, with what the robot computed onboard. The manifest records the
//! SHA-256 of every recorded log and of the mapping, so a changed input is never mistaken for
//! the dataset it was.

use std::path::{Path, PathBuf};

use snn_infer::stack::StackConfig;

use crate::augment::AugmentConfig;
use crate::calibration::flapping_rows;
use crate::dataset::{FlightEntry, GENERATOR, GenerationSummary, Group, Manifest, RealSource, RecordedFlight, Split};
use crate::error::{Error, Result};
use crate::hash::sha256_hex;
use crate::import::import;
use crate::log::{Column, FlightLog};
use crate::mapping::Mapping;
use crate::replay::{Start, replay_stack};

/// Shortest flapping time a log must hold to be trained on, s.
pub const MIN_FLAPPING_S: f32 = 2.0;

/// Which logs go to validation and test (file names); the others train, with their
/// augmented variants.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RealSplit {
    pub validation: Vec<String>,
    pub test: Vec<String>,
    /// Of every training log at least twice as long, the last `validation_tail_s` seconds
    /// (rows at the sample rate) become a validation flight of their own (0: none): a real
    /// validation split where every log is needed for training, as in a leave-one-log-out
    /// fold. The labels are replayed over the whole log first, so both parts carry what the
    /// robot's stack computed there.
    pub validation_tail_s: f32,
    /// Exact-label variants of every training flight (never of a validation or test one).
    pub augment: Option<AugmentConfig>,
}

/// A log that cannot be trained on, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Unusable {
    pub log: PathBuf,
    pub reason: String,
}

/// What building a real dataset did.
#[derive(Debug, Clone, PartialEq)]
pub struct RealDatasetSummary {
    pub generation: GenerationSummary,
    /// `(log, experiment, split)` of each flight.
    pub flights: Vec<(String, String, Split)>,
    /// Logs left out (with `skip_unusable`).
    pub skipped: Vec<Unusable>,
}

/// The recorded logs (`*.csv`) of a folder, sorted; an empty folder is an error.
pub fn recorded_logs(folder: &Path) -> Result<Vec<PathBuf>> {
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

/// Why an imported log cannot be trained on, if it cannot: the wings must beat for at least
/// [`MIN_FLAPPING_S`].
pub fn unusable_reason(log: &FlightLog, sample_period_s: f32) -> Option<String> {
    let flapping = flapping_rows(log).len();
    let flapping_s = flapping as f32 * sample_period_s;
    if flapping == 0 {
        Some("no flapping rows: the wings never beat (expected a flight)".to_owned())
    } else if flapping_s < MIN_FLAPPING_S {
        Some(format!("{flapping_s:.1} s of flapping; at least {MIN_FLAPPING_S} s expected"))
    } else {
        None
    }
}

/// The baseline's labels of an imported log. Logs without a CPG phase (other wing patterns)
/// keep none: the free-running CPG the replay flies is not what the robot's wings did, so its
/// phase, amplitude and pulses are dropped from the labels.
pub fn label(onboard: &FlightLog, stack: &StackConfig) -> FlightLog {
    let mut labels = replay_stack(onboard, stack, Start::Logged).expect("the stack config was validated");
    if onboard.get(Column::CpgPhase).is_none() {
        for column in [Column::CpgPhase, Column::CpgAmplitude, Column::PwmLeft, Column::PwmRight] {
            labels.remove(column);
        }
    }
    labels
}

fn file_name(path: &Path) -> String {
    path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
}

/// Builds (or finishes) the real dataset of the logs in `folder` in `out`. An unusable log is
/// an error naming it, unless `skip_unusable`, which leaves it out and lists it.
pub fn build(
    folder: &Path,
    mapping_path: &Path,
    stack: &StackConfig,
    split: &RealSplit,
    skip_unusable: bool,
    out: &Path,
) -> Result<RealDatasetSummary> {
    let mapping = Mapping::load(mapping_path)?;
    let logs = recorded_logs(folder)?;
    let names: Vec<String> = logs.iter().map(|p| file_name(p)).collect();
    for (flag, wanted) in [("--validation", &split.validation), ("--test", &split.test)] {
        if let Some(unknown) = wanted.iter().find(|w| !names.contains(w)) {
            return Err(Error::file(folder, format!("{flag} {unknown:?} is not one of its logs {names:?}")));
        }
    }
    if let Some(both) = split.validation.iter().find(|v| split.test.contains(v)) {
        return Err(Error::file(folder, format!("{both:?} is given both as --validation and as --test")));
    }
    if let Some(message) = split.augment.as_ref().and_then(AugmentConfig::invalid) {
        return Err(Error::file(folder, format!("augmentation: {message}")));
    }
    if !(split.validation_tail_s.is_finite() && split.validation_tail_s >= 0.0) {
        return Err(Error::file(
            folder,
            format!("validation tail of {} s: expected a finite length ≥ 0 s", split.validation_tail_s),
        ));
    }
    let augment_config = split.augment.as_ref();
    let mapping_bytes = std::fs::read(mapping_path).map_err(|e| Error::io(mapping_path, e))?;
    let dt = stack.sample_period_s();
    let mut flights: Vec<(FlightEntry, FlightLog, FlightLog)> = Vec::new();
    let mut skipped = Vec::new();
    let mut hashes = Vec::new();
    for (path, name) in logs.iter().zip(&names) {
        let (onboard, report) = import(path, mapping_path, &mapping, stack, None)?;
        if let Some(reason) = unusable_reason(&onboard, dt) {
            if !skip_unusable {
                return Err(Error::file(path, format!("cannot be trained on: {reason}")));
            }
            skipped.push(Unusable { log: path.clone(), reason });
            continue;
        }
        hashes.push((name.clone(), sha256_hex(&std::fs::read(path).map_err(|e| Error::io(path, e))?)));
        let labels = label(&onboard, stack);
        let wingbeat_hz = crate::wingbeat::period_rows(&labels).map(|p| 1.0 / (p as f32 * dt));
        let frequency_hz = wingbeat_hz.unwrap_or(stack.cpg.frequency_hz);
        let log_split = if split.test.contains(name) {
            Split::Test
        } else if split.validation.contains(name) {
            Split::Validation
        } else {
            Split::Train
        };
        let rows = onboard.len();
        let tail_rows = (split.validation_tail_s / dt).round() as usize;
        let parts = if log_split == Split::Train && tail_rows > 0 && rows >= 2 * tail_rows {
            vec![(0..rows - tail_rows, Split::Train), (rows - tail_rows..rows, Split::Validation)]
        } else {
            vec![(0..rows, log_split)]
        };
        for (range, split) in parts {
            let index = flights.len();
            let (labels, onboard) = (labels.rows(range.clone()), onboard.rows(range.clone()));
            // From the log's start (a tail: its first row) to the end of the last row.
            let time_s = onboard.time_s();
            let start_s = if range.start == 0 { 0.0 } else { time_s[0] };
            let entry = FlightEntry {
                file: format!("flights/{index:04}.csv"),
                group: Group::Real,
                scenario: report.experiment.clone(),
                split,
                duration_s: (time_s.last().copied().unwrap_or(0.0) - start_s + f64::from(dt)) as f32,
                frequency_hz: [frequency_hz; 2],
                seed: 0,
                recorded: Some(RecordedFlight {
                    source: name.clone(),
                    onboard: format!("onboard/{index:04}.csv"),
                    augmentation: None,
                }),
            };
            let augment = augment_config.filter(|_| entry.split == Split::Train);
            let variants = augment.map(|a| a.variants(name, wingbeat_hz)).unwrap_or_default();
            // The replayed attitude separates gravity in a variant's time scaling; the replay
            // over the variant starts (and re-anchors) from its rotated copy.
            let recorded = (!variants.is_empty()).then(|| {
                let mut recorded = onboard.clone();
                for column in Column::ATTITUDE {
                    recorded.set(column, labels.get(column).expect("the replay sets the attitude").to_vec());
                }
                recorded
            });
            flights.push((entry.clone(), labels, onboard));
            for variant in variants {
                let recorded = recorded.as_ref().expect("made where there are variants");
                let index = flights.len();
                let input = variant.apply(recorded, &stack.mounting, dt);
                let labels = label(&input, stack);
                let mut entry = entry.clone();
                entry.file = format!("flights/{index:04}.csv");
                let time_s = input.time_s();
                entry.duration_s = (time_s[time_s.len() - 1] - time_s[0] + f64::from(dt)) as f32;
                entry.frequency_hz = entry.frequency_hz.map(|f| f * variant.time_scale);
                entry.seed = variant.noise_seed;
                entry.recorded = Some(RecordedFlight {
                    source: name.clone(),
                    onboard: format!("onboard/{index:04}.csv"),
                    augmentation: Some(variant),
                });
                flights.push((entry, labels, input));
            }
        }
    }
    if flights.is_empty() {
        return Err(Error::file(folder, "holds no log that can be trained on (every one is listed above as unusable)"));
    }
    let manifest = Manifest {
        generator: GENERATOR.to_owned(),
        seed: 0,
        config: None,
        recorded: Some(RealSource {
            folder: folder.to_path_buf(),
            mapping: mapping_path.to_path_buf(),
            mapping_sha256: sha256_hex(&mapping_bytes),
            logs: hashes,
            augment: split.augment.clone(),
        }),
        residuals: Vec::new(),
        stack: *stack,
        flights: flights.iter().map(|(entry, _, _)| entry.clone()).collect(),
    };
    let what = format!("other logs, mapping, stack or splits than {}", folder.display());
    let generation = crate::dataset::write_dataset(&manifest, out, &what, &|_, _| {}, &|entry| {
        let (_, labels, onboard) = flights.iter().find(|(e, _, _)| e.file == entry.file).expect("planned above");
        labels.write(&out.join(&entry.file))?;
        onboard.write(&out.join(&entry.recorded.as_ref().expect("real flights are recorded").onboard))
    })?;
    Ok(RealDatasetSummary {
        generation,
        flights: flights
            .iter()
            .map(|(e, _, _)| {
                (e.recorded.as_ref().map(|r| r.source.clone()).unwrap_or_default(), e.scenario.clone(), e.split)
            })
            .collect(),
        skipped,
    })
}
