//! Import mappings: how the columns of a recorded log become canonical columns.
//!
//! A mapping names, per canonical column, the recorded column, its sign and its unit, so
//! one file states the log's axis permutation (e.g. body x = −`wy`) explicitly. Fields that
//! depend on the experiment (pitch or yaw tracking, stroke-velocity modulation) sit in
//! `[[experiments]]` entries; the first whose `when_nonzero` column holds a non-zero value
//! is selected, unless the command line names one.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;

use crate::error::{Error, Result};
use crate::log::Column;
use crate::units::Unit;

/// A whole mapping file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mapping {
    /// Layout of the recorded CSV.
    pub format: RecordedFormat,
    /// Data rows dropped from the start (AirPulse: one start-up row).
    #[serde(default)]
    pub skip_rows: usize,
    /// Unit of the recorded timestamps.
    pub timestamp_unit: Unit,
    /// The logger's gyro wrap, when it has one.
    pub gyro_wrap: Option<GyroWrap>,
    /// Signals every log of this kind has.
    pub signals: BTreeMap<String, SignalMapping>,
    #[serde(default)]
    pub experiments: Vec<Experiment>,
}

/// Recorded CSV layouts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RecordedFormat {
    /// Each signal is a pair `NAME_x` (timestamp) and `NAME_y` (value); signals of one
    /// packet share timestamps, packets of one row need not.
    PairedTimestamps,
}

/// The logger stores gyro rates in a type that wraps.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GyroWrap {
    /// Wrap period, deg/s (int16 / 100: 655.36).
    pub period_dps: f64,
    /// The sensor's full-scale range, deg/s: candidates beyond it are not considered.
    pub sensor_range_dps: f64,
}

/// One canonical column's source.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SignalMapping {
    /// Recorded column (for paired logs, the name without `_x`/`_y`).
    pub column: String,
    /// +1 or −1.
    #[serde(default = "plus_one")]
    pub sign: i8,
    /// Unit of the recorded values.
    pub unit: Unit,
}

fn plus_one() -> i8 {
    1
}

/// How the robot's PWM relates to its CPG in this experiment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CpgKind {
    /// The seed paper's offset CPG: the importer recovers its phase from the pulses.
    Offset,
    /// Some other wing pattern (e.g. stroke-velocity modulation): no phase is recovered.
    Other,
}

/// Fields of one experiment type.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    pub name: String,
    /// Selected when this recorded column holds any non-zero value.
    pub when_nonzero: String,
    pub cpg: CpgKind,
    #[serde(default)]
    pub signals: BTreeMap<String, SignalMapping>,
}

/// A mapping entry checked against the canonical columns.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedSignal {
    pub target: Column,
    pub column: String,
    /// Sign times unit conversion.
    pub factor: f64,
}

impl Mapping {
    /// Reads and checks a mapping file.
    pub fn load(path: &Path) -> Result<Mapping> {
        let mapping: Mapping = crate::config::load(path, &[])?;
        mapping.resolve(path, None)?;
        Ok(mapping)
    }

    /// The experiment called `name`.
    pub fn experiment(&self, path: &Path, name: &str) -> Result<&Experiment> {
        self.experiments.iter().find(|e| e.name == name).ok_or_else(|| {
            let known: Vec<&str> = self.experiments.iter().map(|e| e.name.as_str()).collect();
            Error::key(path, "experiments", format!("no experiment named {name:?}; the mapping has {known:?}"))
        })
    }

    /// The signals of the base mapping plus `experiment`, checked: canonical names, ±1
    /// signs, units of the right kind, no column mapped twice.
    pub fn resolve(&self, path: &Path, experiment: Option<&Experiment>) -> Result<Vec<ResolvedSignal>> {
        let mut resolved: Vec<ResolvedSignal> = Vec::new();
        let experiment_entries = experiment.into_iter().flat_map(|e| {
            e.signals.iter().map(move |(name, signal)| (format!("experiments.{}.signals.{name}", e.name), name, signal))
        });
        let base = self.signals.iter().map(|(name, signal)| (format!("signals.{name}"), name, signal));
        for (key, name, signal) in base.chain(experiment_entries) {
            let target = Column::from_name(name)
                .filter(|c| *c != Column::GapSteps)
                .ok_or_else(|| Error::key(path, &key, "not a canonical flight-log column that can be imported"))?;
            if resolved.iter().any(|r| r.target == target) {
                return Err(Error::key(path, &key, "column is mapped twice"));
            }
            if signal.sign != 1 && signal.sign != -1 {
                return Err(Error::key(path, format!("{key}.sign"), "expected 1 or -1"));
            }
            let canonical = Unit::of_column(name).expect("every importable column name ends in a unit");
            let factor = signal.unit.factor_to(canonical).ok_or_else(|| {
                Error::key(
                    path,
                    format!("{key}.unit"),
                    format!("{:?} does not measure what `{name}` holds", signal.unit),
                )
            })?;
            resolved.push(ResolvedSignal {
                target,
                column: signal.column.clone(),
                factor: f64::from(signal.sign) * factor,
            });
        }
        for required in Column::ALL.iter().filter(|c| c.required() && **c != Column::GapSteps) {
            if !resolved.iter().any(|r| r.target == *required) {
                return Err(Error::key(path, format!("signals.{}", required.name()), "required column is not mapped"));
            }
        }
        if let Some(wrap) = &self.gyro_wrap {
            if !(wrap.period_dps > 0.0 && wrap.sensor_range_dps > 0.0) {
                return Err(Error::key(path, "gyro_wrap", "period_dps and sensor_range_dps must be > 0"));
            }
            for attitude in Column::ATTITUDE {
                if !resolved.iter().any(|r| r.target == attitude) {
                    return Err(Error::key(
                        path,
                        "gyro_wrap",
                        format!("undoing the wrap needs the onboard attitude: map `{}`", attitude.name()),
                    ));
                }
            }
        }
        Ok(resolved)
    }
}
