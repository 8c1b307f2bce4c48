//! `datagen import`: a recorded log → the canonical flight log, through a mapping.
//!
//! Signals are joined by their own timestamps, not by CSV row (one AirPulse row carries
//! three packet groups stamped separately). A canonical row exists for every IMU timestamp
//! at which every mapped signal has a value; other timestamps are dropped and the next row
//! records how many 10 ms samples are missing before it (`gap_steps`). Then the logger's
//! gyro wrap is undone ([`crate::unwrap`]), the yaw-rate target derived, and, for offset-CPG
//! experiments, the CPG phase recovered from the pulses ([`crate::cpg_fit`]). Last, every
//! mapped onboard column is checked against the replayed stack ([`crate::validation`]),
//! which also chooses between experiments that could fit the log.

use std::collections::HashMap;
use std::path::Path;

use snn_infer::stack::StackConfig;

use crate::cpg_fit::{CpgFit, fit_cpg};
use crate::error::{Error, Result};
use crate::log::{Column, FlightLog, MAX_GAP_STEPS, csv_error};
use crate::mapping::{CpgKind, Experiment, Layout, Mapping, PidChannel, PidGains, ResolvedSignal};
use crate::units::Unit;
use crate::unwrap::{UnwrapReport, unwrap_gyro};
use crate::validation::{Inputs, Recorded, Validation, is_checked, validate};

/// What the import found and did.
#[derive(Debug, Clone)]
pub struct ImportReport {
    pub experiment: String,
    /// IMU timestamps read (after the skipped start-up rows).
    pub imu_samples: usize,
    /// Repeated IMU timestamps dropped.
    pub duplicate_samples: usize,
    /// IMU timestamps dropped because another mapped signal has no value there.
    pub incomplete_samples: usize,
    pub rows: usize,
    /// Rows preceded by missing samples, and how many samples are missing in all.
    pub gaps: usize,
    pub missing_samples: u64,
    pub unwrap: Option<UnwrapReport>,
    pub cpg: Option<CpgFit>,
    /// The gains of the PID this experiment runs, as replayed for the validation.
    pub gains: Option<GainsUsed>,
    /// Every mapped onboard column against the replayed stack.
    pub validation: Validation,
    /// When several experiments' `when_nonzero` columns were non-zero: how each of the
    /// others fared (the chosen one is `validation`).
    pub rejected: Vec<(String, Validation)>,
}

/// Gains of one PID and where they came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GainsUsed {
    pub pid: PidChannel,
    pub gains: PidGains,
    pub source: GainSource,
}

/// Where a flight's PID gains came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GainSource {
    /// The stack config's PID.
    Stack,
    /// The experiment's `gains` in the mapping.
    Mapping,
    /// The file name, by the mapping's `file_name` pattern.
    FileName,
}

/// How to import.
#[derive(Debug, Clone, Copy, Default)]
pub struct ImportOptions<'a> {
    /// Use this experiment of the mapping instead of choosing one.
    pub experiment: Option<&'a str>,
    /// Return the log even when mapped columns disagree with the replay (they are listed
    /// in the report's validation).
    pub accept_mismatch: bool,
}

/// One timestamped value of a recorded signal, with its CSV line.
#[derive(Debug, Clone, Copy)]
struct Sample {
    line: u64,
    timestamp: f64,
    value: f64,
}

/// Imports `recorded` through `mapping` (read from `mapping_path`), running `stack` to undo
/// the gyro wrap, to recover the CPG phase and to validate the mapped columns.
/// `experiment` overrides the automatic choice; a column that disagrees with the replay
/// is an error ([`import_with`] can accept it).
pub fn import(
    recorded: &Path,
    mapping_path: &Path,
    mapping: &Mapping,
    stack: &StackConfig,
    experiment: Option<&str>,
) -> Result<(FlightLog, ImportReport)> {
    import_with(recorded, mapping_path, mapping, stack, ImportOptions { experiment, accept_mismatch: false })
}

/// [`import`] with options. Candidates are the experiments whose `when_nonzero` column
/// holds a non-zero value (or the one named); the log is imported under each, and kept
/// under the one whose mapped columns all agree with the replay. None or several fitting
/// is an error listing them.
pub fn import_with(
    recorded: &Path,
    mapping_path: &Path,
    mapping: &Mapping,
    stack: &StackConfig,
    options: ImportOptions,
) -> Result<(FlightLog, ImportReport)> {
    let layout = mapping.layout(mapping_path)?;
    let bytes = std::fs::read(recorded).map_err(|e| Error::io(recorded, e))?;
    if bytes.iter().all(u8::is_ascii_whitespace) {
        return Err(Error::file(
            recorded,
            format!("empty file: expected a CSV header of {}", layout.expected_header()),
        ));
    }
    let mut wanted: Vec<&str> = mapping.signals.values().map(|s| s.column.as_str()).collect();
    for experiment in &mapping.experiments {
        wanted.extend(experiment.signals.values().map(|s| s.column.as_str()));
        wanted.push(&experiment.when_nonzero);
    }
    let recorded_signals = read_recorded(recorded, &bytes, layout, mapping.skip_rows, &wanted)?;

    let candidates: Vec<Option<&Experiment>> = match options.experiment {
        Some(name) => vec![Some(mapping.experiment(mapping_path, name)?)],
        None => {
            let nonzero: Vec<Option<&Experiment>> = mapping
                .experiments
                .iter()
                .filter(|e| {
                    recorded_signals
                        .signals
                        .get(&e.when_nonzero)
                        .is_some_and(|samples| samples.iter().any(|s| s.value != 0.0))
                })
                .map(Some)
                .collect();
            if nonzero.is_empty() { vec![None] } else { nonzero }
        }
    };
    let mut imported = Vec::with_capacity(candidates.len());
    for experiment in candidates {
        imported.push(import_as(recorded, mapping_path, mapping, stack, experiment, &recorded_signals)?);
    }
    if let [(_, report)] = imported.as_slice() {
        if report.validation.fits() || options.accept_mismatch {
            return Ok(imported.pop().expect("one"));
        }
        let summary = report.validation.summary();
        return Err(Error::file(
            recorded,
            format!("{} experiment: {summary}; --accept-mismatch imports it anyway", report.experiment),
        ));
    }
    let fitting: Vec<usize> = (0..imported.len()).filter(|&i| imported[i].1.validation.fits()).collect();
    let listing = |i: usize| format!("{}: {}", imported[i].1.experiment, imported[i].1.validation.summary());
    match fitting.as_slice() {
        [chosen] => {
            let chosen = *chosen;
            let rejected: Vec<(String, Validation)> = imported
                .iter()
                .enumerate()
                .filter(|(i, _)| *i != chosen)
                .map(|(_, (_, r))| (r.experiment.clone(), r.validation.clone()))
                .collect();
            let (log, mut report) = imported.swap_remove(chosen);
            report.rejected = rejected;
            Ok((log, report))
        }
        [] => Err(Error::file(
            recorded,
            format!(
                "no experiment of the mapping agrees with the replay ({}); name one with --experiment",
                (0..imported.len()).map(listing).collect::<Vec<_>>().join(" | ")
            ),
        )),
        several => Err(Error::file(
            recorded,
            format!(
                "several experiments of the mapping agree with the replay ({}); name one with --experiment",
                several.iter().map(|&i| listing(i)).collect::<Vec<_>>().join(" | ")
            ),
        )),
    }
}

/// The gains `experiment`'s PID runs with: the experiment's own, else the file name's,
/// else the stack's. The mapping and the file name disagreeing is an error.
fn gains_for(
    recorded: &Path,
    mapping_path: &Path,
    stack: &StackConfig,
    experiment: &Experiment,
    file_gains: Option<PidGains>,
) -> Result<Option<GainsUsed>> {
    let Some(pid) = experiment.pid() else { return Ok(None) };
    let (gains, source) = match (experiment.gains, file_gains) {
        (Some(declared), Some(named)) if declared != named => {
            return Err(Error::file(
                recorded,
                format!(
                    "the file name gives {} kp {} ki {} kd {}, but key `experiments.{}.gains` of {} says kp {} ki {} kd {}",
                    pid.name(),
                    named.kp,
                    named.ki,
                    named.kd,
                    experiment.name,
                    mapping_path.display(),
                    declared.kp,
                    declared.ki,
                    declared.kd
                ),
            ));
        }
        (Some(declared), _) => (declared, GainSource::Mapping),
        (None, Some(named)) => (named, GainSource::FileName),
        (None, None) => (pid.gains(stack), GainSource::Stack),
    };
    Ok(Some(GainsUsed { pid, gains, source }))
}

/// The import under one experiment (or the base mapping alone), validated.
fn import_as(
    recorded: &Path,
    mapping_path: &Path,
    mapping: &Mapping,
    stack: &StackConfig,
    experiment: Option<&Experiment>,
    recorded_signals: &RecordedSignals,
) -> Result<(FlightLog, ImportReport)> {
    let resolved = mapping.resolve(mapping_path, experiment)?;
    let mut signals: HashMap<&str, &[Sample]> = HashMap::new();
    for signal in &resolved {
        signals.insert(&signal.column, recorded_signals.require(recorded, &signal.column, mapping_path)?);
    }
    if recorded_signals.data_rows == 0 {
        let skipped = mapping.skip_rows;
        return Err(Error::file(
            recorded,
            format!("no data rows after the header and {skipped} skipped start-up row(s)"),
        ));
    }
    let experiment_name = experiment.map_or_else(|| "base".to_owned(), |e| e.name.clone());

    // The IMU's timestamps are the timeline.
    let timeline_signal = &resolved.iter().find(|r| r.target == Column::GyroX).expect("gyro_x is required").column;
    let timeline = signals[timeline_signal.as_str()];
    let lookups: Vec<(&ResolvedSignal, HashMap<u64, f64>)> =
        resolved.iter().map(|r| (r, by_time(signals[r.column.as_str()]))).collect();
    let timestamp_to_s = mapping.timestamp_unit.factor_to(Unit::Second).ok_or_else(|| {
        Error::key(mapping_path, "timestamp_unit", "expected a unit of time: \"s\", \"ms\" or \"us\"")
    })?;
    let sample_period_s = f64::from(stack.sample_period_s());

    let mut report = ImportReport {
        experiment: experiment_name,
        imu_samples: timeline.len(),
        duplicate_samples: 0,
        incomplete_samples: 0,
        rows: 0,
        gaps: 0,
        missing_samples: 0,
        unwrap: None,
        cpg: None,
        gains: None,
        validation: Validation::default(),
        rejected: Vec::new(),
    };
    let mut timestamps: Vec<f64> = Vec::with_capacity(timeline.len());
    let mut values: Vec<Vec<f32>> = vec![Vec::with_capacity(timeline.len()); resolved.len()];
    let mut previous: Option<Sample> = None;
    for sample in timeline {
        if let Some(previous) = previous {
            let elapsed_steps = (sample.timestamp - previous.timestamp) * timestamp_to_s / sample_period_s;
            if elapsed_steps < 0.0 {
                return Err(Error::line(
                    recorded,
                    sample.line,
                    Some(&recorded_signals.layout.columns(timeline_signal).0),
                    format!("timestamp goes backwards ({} after {})", sample.timestamp, previous.timestamp),
                ));
            }
            // Same sample sent twice (or a fraction of a period apart): keep the first.
            if elapsed_steps < 0.5 {
                report.duplicate_samples += 1;
                continue;
            }
        }
        previous = Some(*sample);
        let row: Option<Vec<f64>> =
            lookups.iter().map(|(_, by_time)| by_time.get(&sample.timestamp.to_bits()).copied()).collect();
        let Some(row) = row else {
            report.incomplete_samples += 1;
            continue;
        };
        timestamps.push(sample.timestamp);
        for ((column, value), (signal, _)) in values.iter_mut().zip(row).zip(&lookups) {
            column.push((value * signal.factor) as f32);
        }
    }
    if timestamps.is_empty() {
        return Err(Error::file(recorded, "no timestamp at which every mapped signal has a value"));
    }
    let t0 = timestamps[0];
    let time_s: Vec<f64> = timestamps.iter().map(|t| (t - t0) * timestamp_to_s).collect();
    let mut gap_steps = vec![0.0_f32; time_s.len()];
    for k in 1..time_s.len() {
        let missing = ((time_s[k] - time_s[k - 1]) / sample_period_s).round() - 1.0;
        if missing > f64::from(MAX_GAP_STEPS) {
            let line = timeline.iter().find(|s| s.timestamp == timestamps[k]).map_or(0, |s| s.line);
            return Err(Error::line(
                recorded,
                line,
                Some(&recorded_signals.layout.columns(timeline_signal).0),
                format!(
                    "the timestamp jumps {:.1} s past the previous sample: more than {MAX_GAP_STEPS} samples \
                     missing (a longer gap is another flight: split the log)",
                    time_s[k] - time_s[k - 1]
                ),
            ));
        }
        if missing >= 1.0 {
            gap_steps[k] = missing as f32;
            report.gaps += 1;
            report.missing_samples += missing as u64;
        }
    }
    let mut log = FlightLog::new(time_s);
    log.set(Column::GapSteps, gap_steps);
    for ((signal, _), column) in lookups.iter().zip(values) {
        log.set(signal.target, column);
    }
    report.rows = log.len();

    if let Some(wrap) = &mapping.gyro_wrap {
        report.unwrap = Some(unwrap_gyro(&mut log, stack, wrap));
    }
    log.derive_yaw_rate_target(stack.sample_period_s());
    if experiment.is_some_and(|e| e.cpg == CpgKind::Offset) {
        report.cpg = fit_cpg(&mut log, stack);
    }
    let file_gains = mapping.file_name_gains(mapping_path, recorded)?;
    report.gains = match experiment {
        Some(e) => gains_for(recorded, mapping_path, stack, e, file_gains)?,
        None => None,
    };
    let replay_stack = report.gains.map_or(*stack, |g| g.pid.with_gains(stack, g.gains));
    let mapped: Vec<(Column, String)> = resolved.iter().map(|r| (r.target, r.column.clone())).collect();
    let sources = validation_sources(mapping, mapping_path, recorded_signals, &timestamps)?;
    let inputs = Inputs {
        log: &log,
        mapped: &mapped,
        sources: &sources,
        expected: &mapping.expected_rmse,
        cpg: report.cpg.as_ref(),
    };
    report.validation = validate(&inputs, &replay_stack);
    Ok((log, report))
}

/// A signal's values by timestamp (the first of repeated timestamps).
fn by_time(samples: &[Sample]) -> HashMap<u64, f64> {
    let mut by_time = HashMap::with_capacity(samples.len());
    for s in samples {
        by_time.entry(s.timestamp.to_bits()).or_insert(s.value);
    }
    by_time
}

/// Every recorded column the mapping maps (in any experiment) to a column the validation
/// checks, on the rows at `timestamps`: the candidates for what a mismatched column agrees
/// with instead.
fn validation_sources(
    mapping: &Mapping,
    mapping_path: &Path,
    recorded_signals: &RecordedSignals,
    timestamps: &[f64],
) -> Result<Vec<Recorded>> {
    let mut sources: Vec<Recorded> = Vec::new();
    for experiment in std::iter::once(None).chain(mapping.experiments.iter().map(Some)) {
        for signal in mapping.resolve(mapping_path, experiment)? {
            if !is_checked(signal.target) || sources.iter().any(|s| s.column == signal.column) {
                continue;
            }
            let Some(samples) = recorded_signals.signals.get(&signal.column) else { continue };
            let by_time = by_time(samples);
            let values = timestamps
                .iter()
                .map(|t| by_time.get(&t.to_bits()).map_or(f32::NAN, |v| (v * signal.factor) as f32))
                .collect();
            sources.push(Recorded { column: signal.column, target: signal.target, values });
        }
    }
    Ok(sources)
}

/// Reads the wanted signals of a recorded CSV in `layout`. A row where a signal's cells are
/// empty did not send it (for a single-timestamp log: its value cell); anything else must
/// be a finite number.
fn read_recorded(
    path: &Path,
    bytes: &[u8],
    layout: Layout,
    skip_rows: usize,
    wanted: &[&str],
) -> Result<RecordedSignals> {
    let mut reader = csv::ReaderBuilder::new().has_headers(true).flexible(false).from_reader(bytes);
    let header = reader.headers().map_err(|e| csv_error(path, e))?.clone();
    let index_of = |name: &str| header.iter().position(|h| h.trim() == name);
    // Columns of other experiments may be absent; the caller checks what it needs.
    let mut columns: Vec<(&str, usize, usize)> = Vec::new();
    for &name in wanted {
        if columns.iter().any(|(n, _, _)| *n == name) {
            continue;
        }
        let (timestamp, value) = layout.columns(name);
        if let (Some(xi), Some(yi)) = (index_of(&timestamp), index_of(&value)) {
            columns.push((name, xi, yi));
        }
    }
    let mut signals: HashMap<String, Vec<Sample>> =
        columns.iter().map(|(n, _, _)| (n.to_string(), Vec::new())).collect();
    let mut record = csv::StringRecord::new();
    let mut data_row = 0usize;
    loop {
        match reader.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => return Err(csv_error(path, e)),
        }
        data_row += 1;
        if data_row <= skip_rows {
            continue;
        }
        let line = record.position().map_or(0, |p| p.line());
        for (name, xi, yi) in &columns {
            let (x, y) = (record[*xi].trim(), record[*yi].trim());
            if y.is_empty() && (x.is_empty() || matches!(layout, Layout::Single { .. })) {
                continue;
            }
            let parse = |cell: &str, index: usize| -> Result<f64> {
                let value: f64 = cell.parse().map_err(|_| {
                    Error::line(path, line, Some(&header[index]), format!("expected a number, found {cell:?}"))
                })?;
                if value.is_finite() {
                    Ok(value)
                } else {
                    Err(Error::line(
                        path,
                        line,
                        Some(&header[index]),
                        format!("expected a finite number, found {cell:?}"),
                    ))
                }
            };
            let timestamp = parse(x, *xi)?;
            let value = parse(y, *yi)?;
            signals.get_mut(*name).expect("inserted above").push(Sample { line, timestamp, value });
        }
    }
    let header = header.iter().map(str::to_owned).collect();
    Ok(RecordedSignals { layout, header, signals, data_rows: data_row.saturating_sub(skip_rows) })
}

/// The signals read from a recorded log.
struct RecordedSignals {
    layout: Layout,
    header: Vec<String>,
    signals: HashMap<String, Vec<Sample>>,
    /// Rows after the skipped start-up rows.
    data_rows: usize,
}

impl RecordedSignals {
    /// The samples of a signal the mapping needs; an error names the missing column.
    fn require(&self, path: &Path, name: &str, mapping_path: &Path) -> Result<&[Sample]> {
        if let Some(samples) = self.signals.get(name) {
            return Ok(samples);
        }
        let (timestamp, value) = self.layout.columns(name);
        let missing = [timestamp, value].into_iter().find(|c| !self.header.iter().any(|h| h.trim() == c));
        Err(Error::line(
            path,
            1,
            missing.as_deref(),
            format!("no such column, but the mapping {} names signal {name:?}", mapping_path.display()),
        ))
    }
}
