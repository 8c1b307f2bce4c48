//! The project's one flight-log format: a CSV file, one row per 10 ms control step.
//!
//! Header names carry their units. `t_s`, `gap_steps` and the six IMU columns are required;
//! every other column is optional and, when present, complete (no empty cells, no NaN).
//! Columns a flight did not record are simply absent. Columns appear in the order of
//! [`Column::ALL`]; readers accept any order.

use std::fmt::Write as _;
use std::io::Write;
use std::path::Path;

use snn_infer::flight::ImuSample;
use snn_infer::flight::References;

use crate::atomic::write_atomically;
use crate::error::{Error, Result};

/// Name of the time column: seconds since the first row.
pub const TIME_COLUMN: &str = "t_s";

macro_rules! columns {
    ($($variant:ident = $name:literal, $required:literal, $doc:literal;)*) => {
        /// A canonical column other than time.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum Column { $($variant),* }

        impl Column {
            /// Every column, in file order.
            pub const ALL: &'static [Column] = &[$(Column::$variant),*];

            /// Header name, with its unit.
            pub fn name(self) -> &'static str {
                match self { $(Column::$variant => $name),* }
            }

            /// Must every log have it?
            pub fn required(self) -> bool {
                match self { $(Column::$variant => $required),* }
            }

            /// What it holds.
            pub fn doc(self) -> &'static str {
                match self { $(Column::$variant => $doc),* }
            }
        }
    };
}

columns! {
    GapSteps = "gap_steps", true, "10 ms samples missing just before this row (0: contiguous)";
    GyroX = "gyro_x_dps", true, "body roll-axis rate the attitude filter saw (bias-corrected, unwrapped), deg/s";
    GyroY = "gyro_y_dps", true, "body pitch-axis rate, deg/s";
    GyroZ = "gyro_z_dps", true, "body yaw-axis rate, deg/s";
    AccX = "acc_x_g", true, "body x specific force, g";
    AccY = "acc_y_g", true, "body y specific force, g";
    AccZ = "acc_z_g", true, "body z specific force, g (+1 at rest, level)";
    Roll = "roll_deg", false, "Madgwick roll in body labels, deg";
    Pitch = "pitch_deg", false, "Madgwick pitch in body labels, deg";
    Yaw = "yaw_deg", false, "Madgwick yaw, deg in [-180, 180)";
    PitchRls = "pitch_rls_deg", false, "RLS slow mean of pitch (what the pitch PID tracks), deg";
    RollRls = "roll_rls_deg", false, "RLS slow mean of roll, deg";
    YawRateTarget = "yaw_rate_target_dps", false, "backward difference of yaw_deg over the step, wrapped, deg/s";
    RefPitch = "ref_pitch_deg", false, "pitch reference, deg";
    RefYaw = "ref_yaw_deg", false, "yaw reference, deg";
    OffsetPitch = "offset_pitch_deg", false, "pitch PID output: symmetric CPG offset, deg";
    OffsetYaw = "offset_yaw_deg", false, "yaw PID output: differential CPG offset, deg";
    CpgPhase = "cpg_phase_rad", false, "CPG phase at which this row's strokes were computed, rad in [0, 2pi)";
    CpgAmplitude = "cpg_amplitude_deg", false, "CPG stroke amplitude, deg (0: wings parked)";
    PwmLeft = "pwm_left_us", false, "left servo pulse width, us";
    PwmRight = "pwm_right_us", false, "right servo pulse width, us";
    TrueRoll = "true_roll_deg", false, "ground-truth roll (simulated flights), deg";
    TruePitch = "true_pitch_deg", false, "ground-truth pitch (simulated flights), deg";
    TrueYaw = "true_yaw_deg", false, "ground-truth yaw (simulated flights), deg";
}

impl Column {
    /// The column of a header name.
    pub fn from_name(name: &str) -> Option<Column> {
        Column::ALL.iter().copied().find(|c| c.name() == name)
    }

    /// Gyro columns x, y, z.
    pub const GYRO: [Column; 3] = [Column::GyroX, Column::GyroY, Column::GyroZ];
    /// Accelerometer columns x, y, z.
    pub const ACC: [Column; 3] = [Column::AccX, Column::AccY, Column::AccZ];
    /// Madgwick attitude columns roll, pitch, yaw.
    pub const ATTITUDE: [Column; 3] = [Column::Roll, Column::Pitch, Column::Yaw];
}

/// The most samples a gap may miss: an hour at 100 Hz. A longer pause is another flight, and
/// the bound keeps every step count (`gap + 1`, sums of gaps) far from overflow.
pub const MAX_GAP_STEPS: u32 = 360_000;

/// A flight log in memory: time plus the columns it has.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FlightLog {
    time_s: Vec<f64>,
    /// Sorted by column.
    columns: Vec<(Column, Vec<f32>)>,
}

impl FlightLog {
    /// A log of these row times and no columns yet.
    pub fn new(time_s: Vec<f64>) -> FlightLog {
        FlightLog { time_s, columns: Vec::new() }
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.time_s.len()
    }

    pub fn is_empty(&self) -> bool {
        self.time_s.is_empty()
    }

    /// Row times, s.
    pub fn time_s(&self) -> &[f64] {
        &self.time_s
    }

    /// Adds or replaces a column. Panics if its length differs from the log's: that is a
    /// programming error, not bad input.
    pub fn set(&mut self, column: Column, values: Vec<f32>) {
        assert_eq!(values.len(), self.len(), "column {} has the wrong length", column.name());
        match self.columns.binary_search_by_key(&column, |(c, _)| *c) {
            Ok(i) => self.columns[i].1 = values,
            Err(i) => self.columns.insert(i, (column, values)),
        }
    }

    /// A column's values, if the log has it.
    pub fn get(&self, column: Column) -> Option<&[f32]> {
        self.columns.binary_search_by_key(&column, |(c, _)| *c).ok().map(|i| self.columns[i].1.as_slice())
    }

    /// Removes a column.
    pub fn remove(&mut self, column: Column) -> Option<Vec<f32>> {
        let i = self.columns.binary_search_by_key(&column, |(c, _)| *c).ok()?;
        Some(self.columns.remove(i).1)
    }

    /// The columns present, in file order.
    pub fn columns(&self) -> impl Iterator<Item = Column> + '_ {
        self.columns.iter().map(|(c, _)| *c)
    }

    /// The rows in `range`, every column with them (row times as they were).
    pub fn rows(&self, range: std::ops::Range<usize>) -> FlightLog {
        FlightLog {
            time_s: self.time_s[range.clone()].to_vec(),
            columns: self.columns.iter().map(|(c, v)| (*c, v[range.clone()].to_vec())).collect(),
        }
    }

    /// Three columns as vectors, if all are present.
    pub fn vectors(&self, columns: [Column; 3]) -> Option<Vec<[f32; 3]>> {
        let [x, y, z] = columns.map(|c| self.get(c));
        let (x, y, z) = (x?, y?, z?);
        Some((0..self.len()).map(|k| [x[k], y[k], z[k]]).collect())
    }

    /// The IMU sample of row `k` (absent columns read 0).
    pub fn imu(&self, k: usize) -> ImuSample {
        let column = |c: Column| self.get(c).map_or(0.0, |v| v[k]);
        ImuSample { gyro_dps: Column::GYRO.map(column), acc_g: Column::ACC.map(column) }
    }

    /// The references of row `k` (a channel without its column is uncontrolled).
    pub fn references(&self, k: usize) -> References {
        References {
            pitch_deg: self.get(Column::RefPitch).map(|r| r[k]),
            yaw_deg: self.get(Column::RefYaw).map(|r| r[k]),
        }
    }

    /// Missing samples before each row (0 where the log has no gap column); each at most
    /// [`MAX_GAP_STEPS`] in a log that was read or imported.
    pub fn gap_steps(&self) -> Vec<u32> {
        match self.get(Column::GapSteps) {
            Some(gaps) => gaps.iter().map(|&g| g as u32).collect(),
            None => vec![0; self.len()],
        }
    }

    /// Sets `yaw_rate_target_dps` from `yaw_deg` (when present): the backward difference of
    /// yaw over the elapsed steps, wrapped across ±180°, per second (the paper divides by
    /// the step in milliseconds; deg/s keeps the unit in the name, and the training scale
    /// vectors absorb the factor). The first row has no predecessor and gets 0.
    pub fn derive_yaw_rate_target(&mut self, sample_period_s: f32) {
        let Some(yaw) = self.get(Column::Yaw) else {
            return;
        };
        let gaps = self.gap_steps();
        let mut rate = vec![0.0_f32; yaw.len()];
        for k in 1..yaw.len() {
            let elapsed_s = (gaps[k] + 1) as f32 * sample_period_s;
            rate[k] = snn_infer::angle::wrap_deg(yaw[k] - yaw[k - 1]) / elapsed_s;
        }
        self.set(Column::YawRateTarget, rate);
    }

    /// Reads and checks a canonical log.
    pub fn read(path: &Path) -> Result<FlightLog> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        if bytes.iter().all(u8::is_ascii_whitespace) {
            return Err(Error::file(path, "empty file: expected a CSV header starting with `t_s`"));
        }
        let mut reader = csv::ReaderBuilder::new().has_headers(true).from_reader(bytes.as_slice());
        let header = reader.headers().map_err(|e| csv_error(path, e))?.clone();
        let mut header_columns = Vec::with_capacity(header.len());
        let mut time_index = None;
        for (i, name) in header.iter().enumerate() {
            let name = name.trim();
            if name == TIME_COLUMN {
                if time_index.replace(i).is_some() {
                    return Err(Error::line(path, 1, Some(name), "column appears twice"));
                }
                header_columns.push(None);
                continue;
            }
            let Some(column) = Column::from_name(name) else {
                return Err(Error::line(
                    path,
                    1,
                    Some(name),
                    "unknown column: expected canonical flight-log columns (docs/formats/flight-log.md)",
                ));
            };
            if header_columns.contains(&Some(column)) {
                return Err(Error::line(path, 1, Some(name), "column appears twice"));
            }
            header_columns.push(Some(column));
        }
        let Some(time_index) = time_index else {
            return Err(Error::line(
                path,
                1,
                Some(TIME_COLUMN),
                "missing required column (is this a canonical flight log?)",
            ));
        };
        for required in Column::ALL.iter().filter(|c| c.required()) {
            if !header_columns.contains(&Some(*required)) {
                return Err(Error::line(path, 1, Some(required.name()), "missing required column"));
            }
        }
        let mut time_s = Vec::new();
        let mut values: Vec<Vec<f32>> = vec![Vec::new(); header.len()];
        let mut record = csv::StringRecord::new();
        loop {
            match reader.read_record(&mut record) {
                Ok(false) => break,
                Ok(true) => {}
                Err(e) => return Err(csv_error(path, e)),
            }
            let line = record.position().map_or(0, |p| p.line());
            for (i, cell) in record.iter().enumerate() {
                let name = header_columns[i].map_or(TIME_COLUMN, Column::name);
                let value: f64 = cell
                    .trim()
                    .parse()
                    .map_err(|_| Error::line(path, line, Some(name), format!("expected a number, found {cell:?}")))?;
                if !value.is_finite() {
                    return Err(Error::line(
                        path,
                        line,
                        Some(name),
                        format!("expected a finite number, found {cell:?}"),
                    ));
                }
                if i == time_index {
                    if let Some(&previous) = time_s.last()
                        && value <= previous
                    {
                        let message = format!("time goes backwards or repeats ({value} after {previous})");
                        return Err(Error::line(path, line, Some(name), message));
                    }
                    time_s.push(value);
                } else {
                    if header_columns[i] == Some(Column::GapSteps)
                        && !(value >= 0.0 && value.fract() == 0.0 && value <= f64::from(MAX_GAP_STEPS))
                    {
                        return Err(Error::line(
                            path,
                            line,
                            Some(name),
                            format!(
                                "expected a whole number of missing samples from 0 to {MAX_GAP_STEPS} (a longer gap is \
                                 another flight), found {cell:?}"
                            ),
                        ));
                    }
                    values[i].push(value as f32);
                }
            }
        }
        if time_s.is_empty() {
            return Err(Error::file(path, "no data rows after the header"));
        }
        let mut log = FlightLog::new(time_s);
        for (column, values) in header_columns.into_iter().zip(values) {
            if let Some(column) = column {
                log.set(column, values);
            }
        }
        Ok(log)
    }

    /// Writes the log (atomically) in canonical column order.
    pub fn write(&self, path: &Path) -> Result<()> {
        write_atomically(path, |out| self.write_to(out).map_err(|e| Error::io(path, e)))
    }

    /// Writes the CSV text.
    pub fn write_to(&self, out: &mut dyn Write) -> std::io::Result<()> {
        let mut line = String::with_capacity(256);
        line.push_str(TIME_COLUMN);
        for column in self.columns() {
            line.push(',');
            line.push_str(column.name());
        }
        line.push('\n');
        out.write_all(line.as_bytes())?;
        for k in 0..self.len() {
            line.clear();
            // Shortest representations that read back to the same value.
            let _ = write!(line, "{}", self.time_s[k]);
            for (_, values) in &self.columns {
                let _ = write!(line, ",{}", values[k]);
            }
            line.push('\n');
            out.write_all(line.as_bytes())?;
        }
        Ok(())
    }
}

/// A CSV reader error as a one-line error naming the file and line.
pub(crate) fn csv_error(path: &Path, error: csv::Error) -> Error {
    let line = error.position().map(|p| p.line());
    let message = match error.kind() {
        csv::ErrorKind::Utf8 { .. } => "not CSV text: invalid UTF-8".to_owned(),
        csv::ErrorKind::UnequalLengths { expected_len, len, .. } => {
            format!("expected {expected_len} fields like the header, found {len}")
        }
        _ => error.to_string(),
    };
    match line {
        Some(line) => Error::line(path, line, None, message),
        None => Error::file(path, message),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_rate_target_wraps_and_spans_gaps() {
        let mut log = FlightLog::new(vec![0.0, 0.01, 0.02, 0.05]);
        log.set(Column::GapSteps, vec![0.0, 0.0, 0.0, 2.0]);
        log.set(Column::Yaw, vec![178.0, 179.5, -179.5, -176.5]);
        log.derive_yaw_rate_target(0.01);
        let rate = log.get(Column::YawRateTarget).unwrap();
        // 1.5° in 10 ms; +1° across the ±180° seam; 3° over three steps.
        let want = [0.0, 150.0, 100.0, 100.0];
        for (got, want) in rate.iter().zip(want) {
            assert!((got - want).abs() < 0.05, "{rate:?}");
        }
    }

    #[test]
    fn the_guide_documents_every_column() {
        let page = include_str!("../../../docs/formats/flight-log.md");
        for column in Column::ALL {
            assert!(
                page.contains(&format!("`{}`", column.name())),
                "docs/formats/flight-log.md lacks `{}`",
                column.name()
            );
        }
    }

    #[test]
    fn every_column_name_is_unique_and_has_a_unit() {
        for (i, a) in Column::ALL.iter().enumerate() {
            assert_eq!(Column::from_name(a.name()), Some(*a));
            assert!(Column::ALL[i + 1..].iter().all(|b| b.name() != a.name()));
            let unit_suffix = ["_dps", "_g", "_deg", "_rad", "_us", "_steps"];
            assert!(unit_suffix.iter().any(|u| a.name().ends_with(u)), "{} has no unit", a.name());
        }
    }
}
