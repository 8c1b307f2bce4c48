//! Residual injection: what the robot's IMU shows beyond its wingbeat, added to the
//! simulated IMU.
//!
//! A recorded flight's residual is its IMU minus a fitted wingbeat model. The model at a row
//! is the least-squares periodic fit over the [`BEATS`] wingbeats around it — the mean of the
//! samples a whole number of periods away (interpolated, as the period is fractional) — which
//! holds the phase-locked harmonics and the slow motion of those beats and leaves what
//! changes from beat to beat: impulses, servo buzz, stroke-to-stroke variation, the spread the
//! simulator's Gaussian vibration only stands in for. The contiguous flapping runs are cut
//! into segments; each simulated flight draws segments at random from a stream of its own (so
//! the flight's physics, pilot and sensor noise are the ones it has without residuals) and
//! adds them, scaled by the stroke amplitude, to its IMU while the wings beat.

use std::path::{Path, PathBuf};

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use snn_infer::stack::StackConfig;

use crate::calibration::flapping_rows;
use crate::error::{Error, Result};
use crate::import::import;
use crate::log::{Column, FlightLog};
use crate::mapping::Mapping;
use crate::simulator::InvalidValue;
use crate::spectral::contiguous_runs;
use crate::wingbeat::period_rows_fractional;

/// Wingbeats the wingbeat model is fitted over, centred on the row (odd).
pub const BEATS: usize = 5;

/// `[residual]` of a dataset config: off unless `scale > 0`; a key left out keeps its default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ResidualConfig {
    /// Factor on the recorded residual at the nominal stroke amplitude; 0: no injection.
    pub scale: f32,
    /// Length of the segments the recorded flapping runs are cut into, s.
    pub segment_s: f32,
}

impl Default for ResidualConfig {
    fn default() -> Self {
        ResidualConfig { scale: 0.0, segment_s: 2.0 }
    }
}

impl ResidualConfig {
    /// Whether residuals are injected.
    pub fn is_on(&self) -> bool {
        self.scale > 0.0
    }

    /// Whether this is the default (off) setting, left out of written configs and manifests.
    pub fn is_default(&self) -> bool {
        *self == ResidualConfig::default()
    }

    /// Rows per segment at `sample_period_s`.
    pub fn segment_rows(&self, sample_period_s: f32) -> usize {
        ((self.segment_s / sample_period_s).round() as usize).max(1)
    }

    /// Checks the values; keys relative to the `residual` table.
    pub fn validate(&self) -> Result<(), InvalidValue> {
        if !(self.scale.is_finite() && self.scale >= 0.0) {
            return Err(InvalidValue { key: "scale".to_owned(), expected: "finite and ≥ 0" });
        }
        if !(self.segment_s.is_finite() && self.segment_s > 0.0) {
            return Err(InvalidValue { key: "segment_s".to_owned(), expected: "finite and > 0" });
        }
        Ok(())
    }
}

/// One IMU row of residual: gyro x, y, z (deg/s), accelerometer x, y, z (g).
pub type ResidualRow = [f32; 6];

/// A recorded log that residuals were cut from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ResidualSource {
    /// The log's file name.
    pub log: String,
    /// SHA-256 of the recorded file's bytes, hex.
    pub sha256: String,
    pub segments: usize,
}

/// The residual segments of a set of recorded logs.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ResidualLibrary {
    pub sources: Vec<ResidualSource>,
    segments: Vec<Vec<ResidualRow>>,
}

impl ResidualLibrary {
    /// Adds the segments of `log` (imported from the file `name`, whose bytes hash to
    /// `sha256`), `segment_rows` long; returns how many it had.
    pub fn add(&mut self, name: &str, sha256: &str, log: &FlightLog, segment_rows: usize) -> usize {
        let segments = segments(log, segment_rows);
        let count = segments.len();
        self.segments.extend(segments);
        self.sources.push(ResidualSource { log: name.to_owned(), sha256: sha256.to_owned(), segments: count });
        count
    }

    /// The residuals of the recorded logs `logs`, imported with the mapping at
    /// `mapping_path`; refused when none of them has a flapping run long enough for one
    /// segment (an empty list gives an empty library).
    pub fn from_recorded(
        logs: &[PathBuf],
        mapping_path: &Path,
        mapping: &Mapping,
        stack: &StackConfig,
        config: &ResidualConfig,
    ) -> Result<ResidualLibrary> {
        let segment_rows = config.segment_rows(stack.sample_period_s());
        let mut library = ResidualLibrary::default();
        for path in logs {
            let (log, _) = import(path, mapping_path, mapping, stack, None)?;
            library.add_recorded(path, &log, segment_rows)?;
        }
        if let (true, Some(first)) = (library.is_empty(), logs.first()) {
            let shown =
                if logs.len() > 1 { format!(" (nor any of the other {})", logs.len() - 1) } else { String::new() };
            return Err(Error::file(
                first,
                format!(
                    "has no flapping run long enough for a residual segment of {} s and its {BEATS}-beat wingbeat model{shown}",
                    config.segment_s
                ),
            ));
        }
        Ok(library)
    }

    /// [`ResidualLibrary::add`] for `log`, imported from the recorded file at `recorded`.
    pub fn add_recorded(&mut self, recorded: &Path, log: &FlightLog, segment_rows: usize) -> Result<usize> {
        let name = recorded.file_name().unwrap_or_default().to_string_lossy().into_owned();
        let bytes = std::fs::read(recorded).map_err(|e| Error::io(recorded, e))?;
        Ok(self.add(&name, &crate::hash::sha256_hex(&bytes), log, segment_rows))
    }

    pub fn is_empty(&self) -> bool {
        self.segments.is_empty()
    }

    /// A flight's stream of residual rows, drawn from `seed`.
    pub fn stream(&self, seed: u64) -> ResidualStream<'_> {
        ResidualStream { library: self, rng: StdRng::seed_from_u64(seed), segment: 0, row: usize::MAX }
    }
}

/// Residuals for one flight: where they come from, at which scale, from which seed.
#[derive(Debug, Clone, Copy)]
pub struct ResidualInjection<'a> {
    pub library: &'a ResidualLibrary,
    /// Factor on the residual at the nominal stroke amplitude.
    pub scale: f32,
    pub seed: u64,
}

/// Residual rows for one flight: segments drawn at random, one after another.
#[derive(Debug, Clone)]
pub struct ResidualStream<'a> {
    library: &'a ResidualLibrary,
    rng: StdRng,
    segment: usize,
    row: usize,
}

impl ResidualStream<'_> {
    /// The next row (zeros from an empty library).
    pub fn next_row(&mut self) -> ResidualRow {
        let segments = &self.library.segments;
        if segments.is_empty() {
            return [0.0; 6];
        }
        if self.row >= segments[self.segment].len() {
            self.segment = self.rng.random_range(0..segments.len());
            self.row = 0;
        }
        self.row += 1;
        segments[self.segment][self.row - 1]
    }
}

/// The residual of each IMU axis of `log` over its contiguous flapping runs, cut into
/// segments of `segment_rows` (what is left at a run's end is dropped); none without a
/// wingbeat or an IMU.
pub fn segments(log: &FlightLog, segment_rows: usize) -> Vec<Vec<ResidualRow>> {
    let Some(period) = period_rows_fractional(log) else { return Vec::new() };
    let axes: Option<Vec<&[f32]>> = Column::GYRO.iter().chain(&Column::ACC).map(|&c| log.get(c)).collect();
    let Some(axes) = axes else { return Vec::new() };
    let mut segments = Vec::new();
    for run in contiguous_runs(&flapping_rows(log), &log.gap_steps()) {
        let residuals: Vec<Vec<f32>> = axes.iter().map(|x| run_residual(&x[run.clone()], period)).collect();
        let rows = residuals[0].len();
        for start in (0..rows / segment_rows.max(1)).map(|i| i * segment_rows) {
            segments.push((start..start + segment_rows).map(|k| std::array::from_fn(|a| residuals[a][k])).collect());
        }
    }
    segments
}

/// The residual of one contiguous run `x` with a wingbeat of `period` rows, over the rows
/// whose model beats lie inside the run: `(x[k] − m[k]) / g`, `m[k]` the mean of
/// `x(k + j·period)` over `j = −(BEATS−1)/2 … (BEATS−1)/2` (cubic interpolation: a linear one
/// would leave a percent of the wingbeat's sharp harmonics behind) and `g` the gain that takes
/// white noise through `x − m` (so a white residual keeps its level).
fn run_residual(x: &[f32], period: f64) -> Vec<f32> {
    let half = (BEATS / 2) as f64;
    let reach = (half * period).ceil() as usize + 2;
    if period <= 0.0 || x.len() <= 2 * reach {
        return Vec::new();
    }
    let n = BEATS as f64;
    // A row's fraction of a period is the same on every row, so are the weights.
    let beats: Vec<(isize, [f64; 4])> = (0..BEATS)
        .map(|j| j as f64 - half)
        .filter(|j| *j != 0.0)
        .map(|j| {
            let at = j * period;
            (at.floor() as isize, cubic_weights(at - at.floor()))
        })
        .collect();
    let noise_gain =
        ((1.0 - 1.0 / n).powi(2) + beats.iter().flat_map(|(_, w)| w).map(|w| w * w).sum::<f64>() / (n * n)).sqrt();
    (reach..x.len() - reach)
        .map(|k| {
            let mut sum = f64::from(x[k]);
            for (offset, weights) in &beats {
                let i = (k as isize + offset - 1) as usize;
                sum += weights.iter().zip(&x[i..i + 4]).map(|(w, v)| w * f64::from(*v)).sum::<f64>();
            }
            ((f64::from(x[k]) - sum / n) / noise_gain) as f32
        })
        .collect()
}

/// Lagrange weights of the rows −1, 0, 1, 2 for the value at fraction `f` of a row past row 0.
fn cubic_weights(f: f64) -> [f64; 4] {
    [
        -f * (f - 1.0) * (f - 2.0) / 6.0,
        (f + 1.0) * (f - 1.0) * (f - 2.0) / 2.0,
        -(f + 1.0) * f * (f - 2.0) / 2.0,
        (f + 1.0) * f * (f - 1.0) / 6.0,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A flapping log at 100 Hz: a 3.25 Hz wingbeat of three harmonics with slowly varying
    /// amplitude and a slow drift on every axis, plus `kick` at row 1000 on gyro x.
    fn flapping(rows: usize, kick: f32) -> FlightLog {
        let t: Vec<f64> = (0..rows).map(|k| k as f64 * 0.01).collect();
        let phase: Vec<f64> = t.iter().map(|t| std::f64::consts::TAU * 3.25 * t).collect();
        let mut log = FlightLog::new(t.clone());
        log.set(Column::GapSteps, vec![0.0; rows]);
        log.set(Column::CpgPhase, phase.iter().map(|p| snn_infer::angle::wrap_phase_rad(*p as f32)).collect());
        log.set(Column::CpgAmplitude, vec![40.0; rows]);
        for (i, &c) in Column::GYRO.iter().chain(&Column::ACC).enumerate() {
            let scale = [600.0, 500.0, 80.0, 1.0, 0.2, 1.2][i];
            let values = (0..rows).map(|k| {
                let amplitude = 1.0 + 0.1 * (0.05 * t[k]).sin();
                let wingbeat = phase[k].sin() + 0.3 * (2.0 * phase[k] + 0.5).sin() + 0.1 * (3.0 * phase[k]).cos();
                let kicked = if i == 0 && k == 1000 { f64::from(kick) } else { 0.0 };
                (scale * (amplitude * wingbeat + 0.2 * (0.1 * t[k]).sin()) + kicked) as f32
            });
            log.set(c, values.collect());
        }
        log
    }

    #[test]
    fn the_wingbeat_and_slow_motion_leave_no_residual() {
        let rows = 3000;
        let segments = segments(&flapping(rows, 0.0), 200);
        // 3000 rows less the model's reach at both ends (⌈2 beats of 30.77 rows⌉ + 2) cut by 200.
        assert_eq!(segments.len(), (rows - 2 * 64) / 200);
        let worst = segments.iter().flatten().flat_map(|r| r.iter()).fold(0.0_f32, |m, v| m.max(v.abs()));
        // Against wingbeats of 80 to 600 deg/s: what is left is the drift's curvature.
        assert!(worst < 0.5, "{worst}");
    }

    #[test]
    fn a_kick_stays_in_the_residual_at_its_level() {
        let plain = segments(&flapping(3000, 0.0), 200).concat();
        let kicked = segments(&flapping(3000, 100.0), 200).concat();
        let difference: Vec<f32> = plain.iter().zip(&kicked).map(|(p, k)| k[0] - p[0]).collect();
        // The kick at row 1000 (residual row 1000 − 64: the model reaches ⌈2·30.77⌉ + 2 rows)
        // keeps 4/5 of itself, and the model rows a whole number of periods away take −1/5 of
        // it between them; all over the white-noise gain √(16/25 + Σ w²/25), w the four
        // beats' interpolation weights.
        let at = difference[1000 - 64];
        let period = 100.0 / 3.25_f64;
        let squares: f64 = [-2.0, -1.0, 1.0, 2.0]
            .iter()
            .flat_map(|j: &f64| cubic_weights((j * period).rem_euclid(1.0)))
            .map(|w| w * w)
            .sum();
        let gain = (16.0 / 25.0 + squares / 25.0).sqrt();
        assert!((f64::from(at) - 80.0 / gain).abs() < 0.01, "{at} {gain}");
        let elsewhere = difference.iter().map(|d| f64::from(*d)).sum::<f64>() - f64::from(at);
        assert!((elsewhere + 4.0 * 20.0 / gain).abs() < 0.05, "{elsewhere}");
        // Lagrange weights interpolate: a whole row is that row, and they sum to 1.
        assert_eq!(cubic_weights(0.0), [0.0, 1.0, 0.0, 0.0]);
        assert!((cubic_weights(0.37).iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn white_noise_keeps_its_level() {
        let mut log = flapping(20_000, 0.0);
        let mut rng = StdRng::seed_from_u64(5);
        let noisy: Vec<f32> = log
            .get(Column::GyroZ)
            .unwrap()
            .iter()
            .map(|v| v + 10.0 * rng.sample::<f32, _>(rand_distr::StandardNormal))
            .collect();
        log.set(Column::GyroZ, noisy);
        let z: Vec<f64> = segments(&log, 500).concat().iter().map(|r| f64::from(r[2])).collect();
        let rms = (z.iter().map(|v| v * v).sum::<f64>() / z.len() as f64).sqrt();
        assert!((rms - 10.0).abs() < 0.2, "{rms}");
    }

    #[test]
    fn no_wingbeat_no_segments_and_streams_are_seeded() {
        let mut parked = flapping(3000, 0.0);
        parked.set(Column::CpgAmplitude, vec![0.0; 3000]);
        assert!(segments(&parked, 200).is_empty());

        let mut library = ResidualLibrary::default();
        assert_eq!(library.add("a.csv", "00", &flapping(3000, 100.0), 200), 14);
        let rows = |seed| {
            let mut stream = library.stream(seed);
            (0..1000).map(|_| stream.next_row()).collect::<Vec<_>>()
        };
        assert_eq!(rows(1), rows(1));
        assert_ne!(rows(1), rows(2));
        assert_eq!(ResidualLibrary::default().stream(1).next_row(), [0.0; 6]);
    }
}
