//! Training data from a datagen dataset: chosen channels, fixed scale vectors, windows.
//!
//! Channels are canonical flight-log columns named in the config, plus the derived
//! `yaw_error_deg` (the reference minus the yaw, wrapped, which is what the yaw PID sees).
//! Signals are trained in a scaled space, `x̃ = c_x ⊙ x`, `ỹ = c_y ⊙ y`, with the same
//! vectors at export and onboard. Each split's flights (as the manifest assigns them) are cut
//! into windows of `window_steps` every `stride_steps`; the last window of a flight ends at
//! its end, so every row is seen.

use std::path::{Path, PathBuf};

use datagen::dataset::{Manifest, Split};
use datagen::log::{Column, FlightLog};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// `[data]` of a training config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    /// A datagen dataset directory, relative to the config file.
    pub dataset: PathBuf,
    pub inputs: Vec<String>,
    pub targets: Vec<String>,
    /// `c_x`, one per input.
    pub input_scale: Vec<f32>,
    /// `c_y`, one per target.
    pub target_scale: Vec<f32>,
    pub window_steps: usize,
    pub stride_steps: usize,
}

/// A channel the loader can produce.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    Column(Column),
    /// `wrap(ref_yaw_deg − yaw_deg)`.
    YawError,
    /// `yaw_rate_slow_dps`: the yaw change over the last wingbeat period, per second — the
    /// yaw rate without the wingbeat's oscillation, whose integral is the yaw. The period is
    /// the flight's mean CPG phase advance while flapping; the first rows use what precedes them.
    YawRateSlow,
}

impl Channel {
    /// The channel called `name`, if any.
    pub fn from_name(name: &str) -> Option<Channel> {
        match name {
            "yaw_error_deg" => return Some(Channel::YawError),
            "yaw_rate_slow_dps" => return Some(Channel::YawRateSlow),
            _ => {}
        }
        Column::from_name(name).filter(|c| *c != Column::GapSteps).map(Channel::Column)
    }

    /// The channel's values over a flight, if the flight has what it needs.
    pub fn values(self, log: &FlightLog) -> Option<Vec<f32>> {
        match self {
            Channel::Column(column) => log.get(column).map(<[f32]>::to_vec),
            Channel::YawError => {
                let (reference, yaw) = (log.get(Column::RefYaw)?, log.get(Column::Yaw)?);
                Some(reference.iter().zip(yaw).map(|(r, y)| snn_infer::angle::wrap_deg(r - y)).collect())
            }
            Channel::YawRateSlow => slow_yaw_rate(log),
        }
    }
}

/// See [`Channel::YawRateSlow`]; `None` without yaw, CPG phase or flapping rows.
pub fn slow_yaw_rate(log: &FlightLog) -> Option<Vec<f32>> {
    let (yaw, phase) = (log.get(Column::Yaw)?, log.get(Column::CpgPhase)?);
    let amplitude = log.get(Column::CpgAmplitude);
    let (gaps, time_s) = (log.gap_steps(), log.time_s());
    let (mut advance, mut rows) = (0.0_f64, 0usize);
    for k in 1..log.len() {
        if gaps[k] == 0 && amplitude.is_none_or(|a| a[k] > 0.0 && a[k - 1] > 0.0) {
            advance += f64::from(snn_infer::angle::wrap_phase_rad(phase[k] - phase[k - 1]));
            rows += 1;
        }
    }
    let advance = advance / rows.max(1) as f64;
    if rows == 0 || advance <= 0.0 {
        return None;
    }
    let period = ((std::f64::consts::TAU / advance).round() as usize).max(1);
    Some(
        (0..log.len())
            .map(|k| {
                let j = k.saturating_sub(period);
                if j == k {
                    return 0.0;
                }
                (f64::from(snn_infer::angle::wrap_deg(yaw[k] - yaw[j])) / (time_s[k] - time_s[j])) as f32
            })
            .collect(),
    )
}

/// One flight's scaled signals, `[steps, channels]` row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Sequence {
    pub name: String,
    pub inputs: Vec<f32>,
    pub targets: Vec<f32>,
    pub steps: usize,
}

/// The windows of one split.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowSet {
    pub sequences: Vec<Sequence>,
    /// `(sequence, first step)`.
    pub windows: Vec<(usize, usize)>,
    pub window_steps: usize,
    pub input_channels: usize,
    pub target_channels: usize,
    /// Flights of the split without every channel (not used).
    pub skipped_flights: usize,
}

/// Inputs and targets of a batch, `[batch, steps, channels]` row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    pub inputs: Vec<f32>,
    pub targets: Vec<f32>,
    pub batch: usize,
    pub steps: usize,
}

impl DataConfig {
    /// Checks the channel names and scale vectors; `config_path` names the file in errors.
    pub fn validate(&self, config_path: &Path) -> Result<(Vec<Channel>, Vec<Channel>)> {
        let resolve = |names: &[String], key: &str| -> Result<Vec<Channel>> {
            if names.is_empty() {
                return Err(Error::key(config_path, format!("data.{key}"), "must name at least one channel"));
            }
            names
                .iter()
                .enumerate()
                .map(|(i, name)| {
                    Channel::from_name(name).ok_or_else(|| {
                        Error::key(
                            config_path,
                            format!("data.{key}[{i}]"),
                            format!(
                                "unknown channel {name:?}: expected a flight-log column (README) or \"yaw_error_deg\""
                            ),
                        )
                    })
                })
                .collect()
        };
        let inputs = resolve(&self.inputs, "inputs")?;
        let targets = resolve(&self.targets, "targets")?;
        for (key, scale, names) in
            [("input_scale", &self.input_scale, &self.inputs), ("target_scale", &self.target_scale, &self.targets)]
        {
            if scale.len() != names.len() {
                let which = if key == "input_scale" { "inputs" } else { "targets" };
                return Err(Error::key(
                    config_path,
                    format!("data.{key}"),
                    format!("has {} values but data.{which} names {} channels", scale.len(), names.len()),
                ));
            }
            if let Some(i) = scale.iter().position(|c| !(c.is_finite() && *c != 0.0)) {
                return Err(Error::key(config_path, format!("data.{key}[{i}]"), "must be finite and non-zero"));
            }
        }
        if self.window_steps == 0 {
            return Err(Error::key(config_path, "data.window_steps", "must be ≥ 1"));
        }
        if self.stride_steps == 0 {
            return Err(Error::key(config_path, "data.stride_steps", "must be ≥ 1"));
        }
        Ok((inputs, targets))
    }

    /// Loads one split of the dataset at `dataset_dir`.
    pub fn load(&self, config_path: &Path, dataset_dir: &Path, split: Split) -> Result<WindowSet> {
        let (inputs, targets) = self.validate(config_path)?;
        if !dataset_dir.join("manifest.toml").is_file() {
            return Err(Error::key(
                config_path,
                "data.dataset",
                format!(
                    "{} is not a datagen dataset (no manifest.toml); run `datagen generate` first",
                    dataset_dir.display()
                ),
            ));
        }
        let manifest = Manifest::load(dataset_dir)?;
        let mut set = WindowSet {
            sequences: Vec::new(),
            windows: Vec::new(),
            window_steps: self.window_steps,
            input_channels: inputs.len(),
            target_channels: targets.len(),
            skipped_flights: 0,
        };
        for entry in manifest.flights.iter().filter(|f| f.split == split) {
            let log = FlightLog::read(&dataset_dir.join(&entry.file))?;
            match self.sequence(&log, &entry.file, &inputs, &targets) {
                Some(sequence) => set.add(sequence, self.stride_steps),
                None => set.skipped_flights += 1,
            }
        }
        Ok(set)
    }

    /// A flight's scaled channels, or `None` if it lacks one.
    pub fn sequence(&self, log: &FlightLog, name: &str, inputs: &[Channel], targets: &[Channel]) -> Option<Sequence> {
        let interleave = |channels: &[Channel], scale: &[f32]| -> Option<Vec<f32>> {
            let columns: Vec<Vec<f32>> = channels.iter().map(|c| c.values(log)).collect::<Option<_>>()?;
            let mut out = Vec::with_capacity(log.len() * channels.len());
            for k in 0..log.len() {
                out.extend(columns.iter().zip(scale).map(|(column, c)| column[k] * c));
            }
            Some(out)
        };
        Some(Sequence {
            name: name.to_owned(),
            inputs: interleave(inputs, &self.input_scale)?,
            targets: interleave(targets, &self.target_scale)?,
            steps: log.len(),
        })
    }
}

impl WindowSet {
    fn add(&mut self, sequence: Sequence, stride: usize) {
        let index = self.sequences.len();
        if sequence.steps >= self.window_steps {
            let last = sequence.steps - self.window_steps;
            let mut start = 0;
            while start < last {
                self.windows.push((index, start));
                start += stride;
            }
            self.windows.push((index, last));
        }
        self.sequences.push(sequence);
    }

    /// The windows at `indices`, stacked.
    pub fn batch(&self, indices: &[usize]) -> Batch {
        let (t, ci, co) = (self.window_steps, self.input_channels, self.target_channels);
        let mut batch = Batch {
            inputs: Vec::with_capacity(indices.len() * t * ci),
            targets: Vec::with_capacity(indices.len() * t * co),
            batch: indices.len(),
            steps: t,
        };
        for &w in indices {
            let (sequence, start) = self.windows[w];
            let s = &self.sequences[sequence];
            batch.inputs.extend_from_slice(&s.inputs[start * ci..(start + t) * ci]);
            batch.targets.extend_from_slice(&s.targets[start * co..(start + t) * co]);
        }
        batch
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_cover_every_row() {
        let mut set = WindowSet {
            sequences: Vec::new(),
            windows: Vec::new(),
            window_steps: 4,
            input_channels: 1,
            target_channels: 1,
            skipped_flights: 0,
        };
        let sequence = |steps: usize| Sequence {
            name: String::new(),
            inputs: (0..steps).map(|v| v as f32).collect(),
            targets: vec![0.0; steps],
            steps,
        };
        set.add(sequence(11), 3);
        set.add(sequence(3), 3); // shorter than a window: no windows
        set.add(sequence(4), 3);
        assert_eq!(set.windows, vec![(0, 0), (0, 3), (0, 6), (0, 7), (2, 0)]);
        let batch = set.batch(&[3]);
        assert_eq!(batch.inputs, vec![7.0, 8.0, 9.0, 10.0]);
    }

    #[test]
    fn slow_yaw_rate_cancels_the_wingbeat() {
        // 3.125 Hz at 100 Hz: a wingbeat of exactly 32 rows. Yaw turns at 40 °/s through ±180°
        // with a 3° wingbeat wobble; the slow rate is 40 °/s once a whole period precedes.
        let (n, dt) = (300, 0.01_f64);
        let mut log = FlightLog::new((0..n).map(|k| k as f64 * dt).collect());
        let phase = |k: usize| (std::f64::consts::TAU * 3.125 * k as f64 * dt) as f32;
        log.set(Column::GapSteps, vec![0.0; n]);
        log.set(Column::CpgPhase, (0..n).map(|k| snn_infer::angle::wrap_phase_rad(phase(k))).collect());
        log.set(Column::CpgAmplitude, vec![60.0; n]);
        log.set(
            Column::Yaw,
            (0..n)
                .map(|k| snn_infer::angle::wrap_deg(150.0 + 40.0 * (k as f64 * dt) as f32 + 3.0 * phase(k).sin()))
                .collect(),
        );
        let rate = Channel::from_name("yaw_rate_slow_dps").unwrap().values(&log).unwrap();
        assert_eq!(rate[0], 0.0);
        for (k, r) in rate.iter().enumerate().skip(32) {
            assert!((r - 40.0).abs() < 1e-2, "row {k}: {r}");
        }
        log.remove(Column::CpgPhase);
        assert!(slow_yaw_rate(&log).is_none());
    }
}
