//! Import mappings: how the columns of a recorded log become canonical columns.
//!
//! A mapping names, per canonical column, the recorded column, its sign and its unit, so
//! one file states the log's axis permutation (e.g. body x = −`wy`) explicitly. Fields that
//! depend on the experiment (pitch or yaw tracking, stroke-velocity modulation) sit in
//! `[[experiments]]` entries; the first whose `when_nonzero` column holds a non-zero value
//! are the candidates; the importer keeps the one whose columns agree with the replayed
//! stack ([`crate::validation`]), unless the command line names one.
//!
//! PID gains differ between flights: an experiment may state them (`gains`), or the file
//! name may carry them (`file_name`, a pattern such as
//! `"A_{experiment}_{kp}_{ki}_{kd}_trial{trial}.csv"`). They set the PID the experiment
//! runs: the one whose offset column it maps.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;

use snn_infer::stack::StackConfig;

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
    /// The timestamp column of a [`RecordedFormat::SingleTimestamp`] log (required there,
    /// refused for paired logs).
    pub timestamp_column: Option<String>,
    /// The logger's gyro wrap, when it has one.
    pub gyro_wrap: Option<GyroWrap>,
    /// Signals every log of this kind has.
    pub signals: BTreeMap<String, SignalMapping>,
    #[serde(default)]
    pub experiments: Vec<Experiment>,
    /// Pattern of the recorded file names, with `{kp}`, `{ki}` and `{kd}` fields (other
    /// `{fields}` match any text): the gains of the flight.
    pub file_name: Option<String>,
    /// How far an onboard column may be from the replayed stack (RMSE) and still agree.
    pub expected_rmse: ExpectedRmse,
}

/// The RMSE within which a mapped onboard column agrees with the replay, per kind of
/// column. Beyond it the column is a mismatch.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpectedRmse {
    /// Madgwick roll and pitch against the Madgwick fed the logged IMU, deg.
    pub attitude_deg: f64,
    /// RLS slow means against the RLS fed the logged attitude, deg.
    pub rls_deg: f64,
    /// PID offsets against the PID fed the logged references and RLS/yaw, deg (this also
    /// checks the references).
    pub offset_deg: f64,
    /// Servo pulses against the offset CPG fitted to them, fed the logged offsets, µs.
    pub pulse_us: f64,
}

/// The gains of one PID.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidGains {
    pub kp: f32,
    pub ki: f32,
    pub kd: f32,
}

/// Which PID of the stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PidChannel {
    Pitch,
    Yaw,
}

impl PidChannel {
    pub fn name(self) -> &'static str {
        match self {
            PidChannel::Pitch => "pitch_pid",
            PidChannel::Yaw => "yaw_pid",
        }
    }

    /// The canonical column this PID writes.
    pub fn offset_column(self) -> Column {
        match self {
            PidChannel::Pitch => Column::OffsetPitch,
            PidChannel::Yaw => Column::OffsetYaw,
        }
    }

    /// The stack with this PID's gains replaced.
    pub fn with_gains(self, stack: &StackConfig, gains: PidGains) -> StackConfig {
        let mut stack = *stack;
        let pid = match self {
            PidChannel::Pitch => &mut stack.pitch_pid,
            PidChannel::Yaw => &mut stack.yaw_pid,
        };
        (pid.kp, pid.ki, pid.kd) = (gains.kp, gains.ki, gains.kd);
        stack
    }

    /// This PID's gains in `stack`.
    pub fn gains(self, stack: &StackConfig) -> PidGains {
        let pid = match self {
            PidChannel::Pitch => &stack.pitch_pid,
            PidChannel::Yaw => &stack.yaw_pid,
        };
        PidGains { kp: pid.kp, ki: pid.ki, kd: pid.kd }
    }
}

/// Recorded CSV layouts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RecordedFormat {
    /// Each signal is a pair `NAME_x` (timestamp) and `NAME_y` (value); signals of one
    /// packet share timestamps, packets of one row need not.
    PairedTimestamps,
    /// One timestamp column (`timestamp_column`) for every signal of a row, each signal a
    /// column `NAME`.
    SingleTimestamp,
}

/// Where a signal's timestamps and values are in a recorded log's header.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Layout {
    /// `NAME_x` and `NAME_y`.
    Paired,
    /// The one timestamp column, and `NAME`.
    Single { timestamp_column: String },
}

impl Layout {
    /// The header names of `signal`'s timestamp and value cells.
    pub fn columns(&self, signal: &str) -> (String, String) {
        match self {
            Layout::Paired => (format!("{signal}_x"), format!("{signal}_y")),
            Layout::Single { timestamp_column } => (timestamp_column.clone(), signal.to_owned()),
        }
    }

    /// What a header of this layout holds, for messages.
    pub fn expected_header(&self) -> String {
        match self {
            Layout::Paired => "NAME_x,NAME_y column pairs".to_owned(),
            Layout::Single { timestamp_column } => format!("a `{timestamp_column}` column and a column per signal"),
        }
    }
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
    /// Gains of the PID this experiment runs (default: the file name's, else the stack's).
    pub gains: Option<PidGains>,
}

impl Experiment {
    /// The PID this experiment runs: the one whose offset column it maps (`None` when it
    /// maps neither or both).
    pub fn pid(&self) -> Option<PidChannel> {
        let maps = |channel: PidChannel| self.signals.contains_key(channel.offset_column().name());
        match (maps(PidChannel::Pitch), maps(PidChannel::Yaw)) {
            (true, false) => Some(PidChannel::Pitch),
            (false, true) => Some(PidChannel::Yaw),
            _ => None,
        }
    }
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
        mapping.layout(path)?;
        mapping.resolve(path, None)?;
        mapping.check_gains(path)?;
        let expected = mapping.expected_rmse;
        for (key, value) in [
            ("attitude_deg", expected.attitude_deg),
            ("rls_deg", expected.rls_deg),
            ("offset_deg", expected.offset_deg),
            ("pulse_us", expected.pulse_us),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(Error::key(path, format!("expected_rmse.{key}"), "must be finite and > 0"));
            }
        }
        Ok(mapping)
    }

    /// The recorded layout: the format with its timestamp column, checked.
    pub fn layout(&self, path: &Path) -> Result<Layout> {
        match (self.format, &self.timestamp_column) {
            (RecordedFormat::PairedTimestamps, None) => Ok(Layout::Paired),
            (RecordedFormat::SingleTimestamp, Some(column)) if !column.trim().is_empty() => {
                Ok(Layout::Single { timestamp_column: column.trim().to_owned() })
            }
            (RecordedFormat::PairedTimestamps, Some(_)) => Err(Error::key(
                path,
                "timestamp_column",
                "only format = \"single_timestamp\" has a timestamp column (paired logs stamp each signal)",
            )),
            (RecordedFormat::SingleTimestamp, _) => Err(Error::key(
                path,
                "timestamp_column",
                "format = \"single_timestamp\" needs the name of the log's timestamp column",
            )),
        }
    }

    /// Gains and the file-name pattern: finite, ≥ 0, and a PID to apply them to.
    fn check_gains(&self, path: &Path) -> Result<()> {
        if let Some(pattern) = &self.file_name {
            let fields = pattern_fields(pattern).map_err(|message| Error::key(path, "file_name", message))?;
            for gain in ["kp", "ki", "kd"] {
                if fields.iter().filter(|f| **f == gain).count() != 1 {
                    return Err(Error::key(
                        path,
                        "file_name",
                        format!("expected one `{{{gain}}}` field in {pattern:?}"),
                    ));
                }
            }
        }
        for experiment in &self.experiments {
            let key = format!("experiments.{}", experiment.name);
            if let Some(gains) = &experiment.gains {
                for (name, value) in [("kp", gains.kp), ("ki", gains.ki), ("kd", gains.kd)] {
                    if !(value.is_finite() && value >= 0.0) {
                        return Err(Error::key(path, format!("{key}.gains.{name}"), "must be finite and ≥ 0"));
                    }
                }
            }
            if (experiment.gains.is_some() || self.file_name.is_some()) && experiment.pid().is_none() {
                return Err(Error::key(
                    path,
                    key,
                    "gains are given, but the experiment maps not exactly one of offset_pitch_deg and offset_yaw_deg \
                     (the PID they set)",
                ));
            }
        }
        Ok(())
    }

    /// The gains `file` carries by the `file_name` pattern (`None` without a pattern); a
    /// name that does not match is an error naming the file and the pattern.
    pub fn file_name_gains(&self, path: &Path, file: &Path) -> Result<Option<PidGains>> {
        let Some(pattern) = &self.file_name else { return Ok(None) };
        let name = file.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let fields = match_pattern(pattern, &name).ok_or_else(|| {
            Error::file(
                file,
                format!(
                    "file name does not match the pattern {pattern:?} of {} (`{{kp}}`, `{{ki}}`, `{{kd}}`: numbers ≥ 0)",
                    path.display()
                ),
            )
        })?;
        let gain =
            |field: &str| fields.iter().find(|(f, _)| *f == field).and_then(|(_, v)| gain_value(v)).expect("matched");
        Ok(Some(PidGains { kp: gain("kp"), ki: gain("ki"), kd: gain("kd") }))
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

/// A pattern's pieces: literal text and `{field}` names, in order.
enum Piece<'a> {
    Literal(&'a str),
    Field(&'a str),
}

fn pieces(pattern: &str) -> std::result::Result<Vec<Piece<'_>>, String> {
    let mut pieces = Vec::new();
    let mut rest = pattern;
    while !rest.is_empty() {
        match rest.find('{') {
            Some(0) => {
                let end = rest.find('}').ok_or_else(|| format!("unclosed `{{` in {pattern:?}"))?;
                let field = &rest[1..end];
                if field.is_empty() || !field.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
                    return Err(format!("field `{{{field}}}` of {pattern:?}: expected a name"));
                }
                if matches!(pieces.last(), Some(Piece::Field(_))) {
                    return Err(format!("fields without text between them in {pattern:?}"));
                }
                pieces.push(Piece::Field(field));
                rest = &rest[end + 1..];
            }
            Some(start) => {
                pieces.push(Piece::Literal(&rest[..start]));
                rest = &rest[start..];
            }
            None => {
                pieces.push(Piece::Literal(rest));
                rest = "";
            }
        }
    }
    Ok(pieces)
}

/// The field names of a file-name pattern, checked.
fn pattern_fields(pattern: &str) -> std::result::Result<Vec<&str>, String> {
    Ok(pieces(pattern)?
        .into_iter()
        .filter_map(|p| match p {
            Piece::Field(f) => Some(f),
            Piece::Literal(_) => None,
        })
        .collect())
}

/// A gain field's value: a finite number ≥ 0.
fn gain_value(text: &str) -> Option<f32> {
    text.parse::<f32>().ok().filter(|v| v.is_finite() && *v >= 0.0)
}

/// Matches `name` against `pattern` (each field: one or more characters, a gain field a
/// number ≥ 0; the first split that lets the rest match); the fields' texts, or `None`.
fn match_pattern<'p>(pattern: &'p str, name: &str) -> Option<Vec<(&'p str, String)>> {
    fn matches<'p>(pieces: &[Piece<'p>], name: &str, fields: &mut Vec<(&'p str, String)>) -> bool {
        match pieces.split_first() {
            None => name.is_empty(),
            Some((Piece::Literal(text), rest)) => {
                name.strip_prefix(text).is_some_and(|tail| matches(rest, tail, fields))
            }
            Some((Piece::Field(field), rest)) => {
                (1..=name.len()).filter(|&end| name.is_char_boundary(end)).any(|end| {
                    if ["kp", "ki", "kd"].contains(field) && gain_value(&name[..end]).is_none() {
                        return false;
                    }
                    fields.push((field, name[..end].to_owned()));
                    let matched = matches(rest, &name[end..], fields);
                    if !matched {
                        fields.pop();
                    }
                    matched
                })
            }
        }
    }
    let pieces = pieces(pattern).ok()?;
    let mut fields = Vec::new();
    matches(&pieces, name, &mut fields).then_some(fields)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_name_patterns_match_and_refuse() {
        let pattern = "A_{experiment}_{kp}_{ki}_{kd}_trial{trial}.csv";
        let fields = match_pattern(pattern, "A_strokvel_0.6_0.7_0.07_trial2.csv").unwrap();
        let texts: Vec<(&str, &str)> = fields.iter().map(|(f, v)| (*f, v.as_str())).collect();
        assert_eq!(texts, [("experiment", "strokvel"), ("kp", "0.6"), ("ki", "0.7"), ("kd", "0.07"), ("trial", "2")]);
        // A field may hold the separator when the rest still matches.
        let fields = match_pattern(pattern, "A_pitch_offset_1_0_0_trial10.csv").unwrap();
        assert_eq!(fields[0].1, "pitch_offset");
        assert_eq!(fields[1].1, "1");
        for name in [
            "A_offset_x_0.55_0.05_trial2.csv",
            "A_offset_-1_0.55_0.05_trial2.csv",
            "A_offset_0.6_0.55_trial2.csv",
            "B_offset_0.6_0.55_0.05_trial2.csv",
            "A_offset_0.6_0.55_0.05_trial2.txt",
            "A_offset_0.6_0.55_0.05_trial.csv",
        ] {
            assert!(match_pattern(pattern, name).is_none(), "{name}");
        }
        assert!(pattern_fields("A_{kp}{ki}.csv").is_err());
        assert!(pattern_fields("A_{kp.csv").is_err());
        assert!(pattern_fields("A_{}.csv").is_err());
    }
}
