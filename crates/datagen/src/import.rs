//! `datagen import`: a recorded log → the canonical flight log, through a mapping.
//!
//! Signals are joined by their own timestamps, not by CSV row (one AirPulse row carries
//! three packet groups stamped separately). A canonical row exists for every IMU timestamp
//! at which every mapped signal has a value; other timestamps are dropped and the next row
//! records how many 10 ms samples are missing before it (`gap_steps`). Then the logger's
//! gyro wrap is undone ([`crate::unwrap`]), the yaw-rate target derived, and, for offset-CPG
//! experiments, the CPG phase recovered from the pulses ([`crate::cpg_fit`]).

use std::collections::HashMap;
use std::path::Path;

use snn_infer::stack::StackConfig;

use crate::cpg_fit::{CpgFit, fit_cpg};
use crate::error::{Error, Result};
use crate::log::{Column, FlightLog, csv_error};
use crate::mapping::{CpgKind, Mapping, RecordedFormat, ResolvedSignal};
use crate::units::Unit;
use crate::unwrap::{UnwrapReport, unwrap_gyro};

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
}

/// One timestamped value of a recorded signal, with its CSV line.
#[derive(Debug, Clone, Copy)]
struct Sample {
    line: u64,
    timestamp: f64,
    value: f64,
}

/// Imports `recorded` through `mapping` (read from `mapping_path`), running `stack` to undo
/// the gyro wrap and to recover the CPG phase. `experiment` overrides the automatic choice.
pub fn import(
    recorded: &Path,
    mapping_path: &Path,
    mapping: &Mapping,
    stack: &StackConfig,
    experiment: Option<&str>,
) -> Result<(FlightLog, ImportReport)> {
    let RecordedFormat::PairedTimestamps = mapping.format;
    let bytes = std::fs::read(recorded).map_err(|e| Error::io(recorded, e))?;
    if bytes.iter().all(u8::is_ascii_whitespace) {
        return Err(Error::file(recorded, "empty file: expected a CSV header of NAME_x,NAME_y column pairs"));
    }
    let detection_columns: Vec<&str> = mapping.experiments.iter().map(|e| e.when_nonzero.as_str()).collect();
    let base = mapping.resolve(mapping_path, None)?;
    let mut wanted: Vec<&str> = base.iter().map(|s| s.column.as_str()).collect();
    for experiment in &mapping.experiments {
        wanted.extend(experiment.signals.values().map(|s| s.column.as_str()));
    }
    wanted.extend(detection_columns.iter().copied());
    let recorded_signals = read_paired(recorded, &bytes, mapping.skip_rows, &wanted)?;

    let experiment = match experiment {
        Some(name) => Some(mapping.experiment(mapping_path, name)?),
        None => mapping.experiments.iter().find(|e| {
            recorded_signals.signals.get(&e.when_nonzero).is_some_and(|samples| samples.iter().any(|s| s.value != 0.0))
        }),
    };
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
    let lookups: Vec<(&ResolvedSignal, HashMap<u64, f64>)> = resolved
        .iter()
        .map(|r| {
            let samples = signals[r.column.as_str()];
            let mut by_time = HashMap::with_capacity(samples.len());
            for s in samples {
                by_time.entry(s.timestamp.to_bits()).or_insert(s.value);
            }
            (r, by_time)
        })
        .collect();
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
                    Some(&format!("{timeline_signal}_x")),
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
    Ok((log, report))
}

/// Reads the wanted signals of a paired-timestamp CSV. Empty cells mean "not sent in this
/// row"; anything else must be a finite number.
fn read_paired(path: &Path, bytes: &[u8], skip_rows: usize, wanted: &[&str]) -> Result<RecordedSignals> {
    let mut reader = csv::ReaderBuilder::new().has_headers(true).flexible(false).from_reader(bytes);
    let header = reader.headers().map_err(|e| csv_error(path, e))?.clone();
    let index_of = |name: &str| header.iter().position(|h| h.trim() == name);
    // Columns of other experiments may be absent; the caller checks what it needs.
    let mut columns: Vec<(&str, usize, usize)> = Vec::new();
    for &name in wanted {
        if columns.iter().any(|(n, _, _)| *n == name) {
            continue;
        }
        if let (Some(xi), Some(yi)) = (index_of(&format!("{name}_x")), index_of(&format!("{name}_y"))) {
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
            if x.is_empty() && y.is_empty() {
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
    Ok(RecordedSignals { header, signals, data_rows: data_row.saturating_sub(skip_rows) })
}

/// The signals read from a recorded log.
struct RecordedSignals {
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
        let missing =
            [format!("{name}_x"), format!("{name}_y")].into_iter().find(|c| !self.header.iter().any(|h| h.trim() == c));
        Err(Error::line(
            path,
            1,
            missing.as_deref(),
            format!("no such column, but the mapping {} names signal {name:?}", mapping_path.display()),
        ))
    }
}
