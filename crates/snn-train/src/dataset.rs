//! Training data from datagen datasets: chosen channels, fixed scale vectors, windows.
//!
//! A config trains on one dataset (`data.dataset`) or more (`data.extra_datasets`, e.g. the
//! real one beside the synthetic one), each with a sampling weight: an epoch draws
//! `weight × windows` windows of each dataset, in batches of one dataset each (a dataset
//! may set its own window length, e.g. short real flights), interleaved at random.
//!
//! Channels are canonical flight-log columns named in the config, plus the derived
//! `yaw_error_deg` (the reference minus the yaw, wrapped, which is what the yaw PID sees).
//! Signals are trained in a scaled space, `x̃ = c_x ⊙ x`, `ỹ = c_y ⊙ y`, with the same
//! vectors at export and onboard. Each split's flights (as the manifest assigns them) are cut
//! into windows of `window_steps` every `stride_steps`; the last window of a flight ends at
//! its end, so every row is seen.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use datagen::dataset::{Manifest, Split};
use datagen::log::{Column, FlightLog};
use serde::{Deserialize, Serialize};
use snn_infer::heading::{KinematicHeading, heading_rate_at_dps};
use snn_infer::onboard::OnboardConfig;
use snn_infer::yaw::MAX_YAW_RATE_CORRECTION_DPS;

use crate::error::{Error, Result};

/// `[data]` of a training config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    /// The primary datagen dataset directory, relative to the config file (sampling weight 1).
    pub dataset: PathBuf,
    /// More datasets, each with its sampling weight relative to the primary's (e.g. a real
    /// dataset at 10).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub extra_datasets: Vec<DatasetSource>,
    pub inputs: Vec<String>,
    pub targets: Vec<String>,
    /// `c_x`, one per input.
    pub input_scale: Vec<f32>,
    /// `c_y`, one per target.
    pub target_scale: Vec<f32>,
    pub window_steps: usize,
    pub stride_steps: usize,
}

/// One dataset of `data.extra_datasets`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetSource {
    /// A datagen dataset directory, relative to the config file.
    pub path: PathBuf,
    /// Windows drawn per epoch, per window of the dataset (10: each window ten times).
    pub weight: f32,
    /// Name in metrics and reports (default: the directory's name).
    #[serde(default)]
    pub name: Option<String>,
    /// This dataset's window length and stride, steps (default: `data.window_steps`,
    /// `data.stride_steps`).
    #[serde(default)]
    pub window_steps: Option<usize>,
    #[serde(default)]
    pub stride_steps: Option<usize>,
    /// Loss weight of chosen target channels on this dataset's windows, by channel name
    /// (the others 1; 0 leaves a channel out, e.g. a label this data should not teach).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub target_weights: BTreeMap<String, f32>,
}

/// A dataset of a config, its path resolved.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedDataset {
    pub name: String,
    pub path: PathBuf,
    pub weight: f32,
    pub window_steps: usize,
    pub stride_steps: usize,
    /// Loss weight of each target channel on its windows (see [`DatasetSource::target_weights`]).
    pub target_weight: Vec<f32>,
    /// Targets taken from another network's outputs on these flights instead of their labels.
    pub teacher: Option<Teacher>,
    /// The config keys that name it (`data.dataset` or `data.extra_datasets[i]`) and set its window
    /// length, for errors.
    pub key: String,
    pub window_key: String,
}

/// Distillation: on a dataset's flights, chosen targets are a trained network's own outputs
/// (a network of the config's architecture), so that training on these flights keeps what
/// that network does on them for those channels while the others learn the labels.
#[derive(Debug, Clone, PartialEq)]
pub struct Teacher {
    /// The network's checkpoint.
    pub checkpoint: PathBuf,
    /// Per target channel: taken from the network.
    pub targets: Vec<bool>,
}

/// A channel the loader can produce.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    Column(Column),
    /// `wrap(ref_yaw_deg − yaw_deg)`.
    YawError,
    /// `yaw_rate_slow_dps`: the yaw change over the last wingbeat period, per second — the
    /// yaw rate without the wingbeat's oscillation, whose integral is the yaw. The period is
    /// the flight's wingbeat ([`datagen::wingbeat::period_rows`]); the first rows use what
    /// precedes them.
    YawRateSlow,
    /// `yaw_rate_steady_dps`: the per-step yaw rate (`yaw_rate_target_dps`) less its
    /// wingbeat harmonics, fitted over the [`STEADY_WINDOW_BEATS`] wingbeats around each step
    /// ([`datagen::wingbeat::without_harmonics`]): without the slow rate's one-wingbeat lag,
    /// and with an integral that follows the yaw's but for the harmonics' swing.
    YawRateSteady,
    /// `heading_rate_imu_dps`: the heading rate the IMU implies, as the onboard cascade
    /// computes it ([`snn_infer::heading`]) at the dataset's mounting and rate.
    HeadingRateImu,
    /// `yaw_rate_correction_dps`: what the kinematic yaw head ([`snn_infer::yaw::YawRateHead`])
    /// learns — the per-step yaw rate less the heading rate of the IMU's body rates at the
    /// labelled roll and pitch, without its wingbeat harmonics (as [`Channel::YawRateSteady`]),
    /// clamped to the head's bound.
    YawRateCorrection,
}

impl Channel {
    /// The channel called `name`, if any.
    pub fn from_name(name: &str) -> Option<Channel> {
        match name {
            "yaw_error_deg" => return Some(Channel::YawError),
            "yaw_rate_slow_dps" => return Some(Channel::YawRateSlow),
            "yaw_rate_steady_dps" => return Some(Channel::YawRateSteady),
            "heading_rate_imu_dps" => return Some(Channel::HeadingRateImu),
            "yaw_rate_correction_dps" => return Some(Channel::YawRateCorrection),
            _ => {}
        }
        Column::from_name(name).filter(|c| *c != Column::GapSteps).map(Channel::Column)
    }

    /// The channel's values over a flight, if the flight has what it needs; `onboard` is the
    /// stack the flight's labels were computed with (its mounting and rate).
    pub fn values(self, log: &FlightLog, onboard: &OnboardConfig) -> Option<Vec<f32>> {
        match self {
            Channel::Column(column) => log.get(column).map(<[f32]>::to_vec),
            Channel::YawError => {
                let (reference, yaw) = (log.get(Column::RefYaw)?, log.get(Column::Yaw)?);
                Some(reference.iter().zip(yaw).map(|(r, y)| snn_infer::angle::wrap_deg(r - y)).collect())
            }
            Channel::YawRateSlow => slow_yaw_rate(log),
            Channel::YawRateSteady => steady_yaw_rate(log),
            Channel::HeadingRateImu => {
                has_imu(log)?;
                let mut heading = KinematicHeading::new(onboard.mounting, onboard.sample_period_s());
                Some((0..log.len()).map(|k| heading.update(&log.imu(k))).collect())
            }
            Channel::YawRateCorrection => yaw_rate_correction(log, onboard),
        }
    }
}

/// `Some` when the flight has all six IMU columns.
fn has_imu(log: &FlightLog) -> Option<()> {
    for column in [Column::GyroX, Column::GyroY, Column::GyroZ, Column::AccX, Column::AccY, Column::AccZ] {
        log.get(column)?;
    }
    Some(())
}

/// See [`Channel::YawRateSlow`]; `None` without yaw or a wingbeat (the period comes from the
/// CPG phase, or from the IMU in logs without one: [`datagen::wingbeat`]).
pub fn slow_yaw_rate(log: &FlightLog) -> Option<Vec<f32>> {
    let yaw = log.get(Column::Yaw)?;
    let period = datagen::wingbeat::period_rows(log)?;
    let time_s = log.time_s();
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

/// Wingbeats over which [`Channel::YawRateSteady`] fits the harmonics.
pub const STEADY_WINDOW_BEATS: usize = 4;
/// Harmonics of the wingbeat it removes.
pub const STEADY_HARMONICS: usize = 3;

/// See [`Channel::YawRateSteady`]; `None` without a yaw rate or a wingbeat.
pub fn steady_yaw_rate(log: &FlightLog) -> Option<Vec<f32>> {
    let rate = log.get(Column::YawRateTarget)?;
    let period = datagen::wingbeat::period_rows(log)?;
    let phase = datagen::wingbeat::phase_rad(log)?;
    Some(datagen::wingbeat::without_harmonics(rate, &phase, STEADY_WINDOW_BEATS * period, STEADY_HARMONICS))
}

/// See [`Channel::YawRateCorrection`]; `None` without the IMU, the attitude, a yaw rate or a
/// wingbeat. The harmonics come off before the clamp, so that the bound cuts the slow
/// correction, not the wingbeat's swing in it.
pub fn yaw_rate_correction(log: &FlightLog, onboard: &OnboardConfig) -> Option<Vec<f32>> {
    has_imu(log)?;
    let (roll, pitch, rate) = (log.get(Column::Roll)?, log.get(Column::Pitch)?, log.get(Column::YawRateTarget)?);
    let period = datagen::wingbeat::period_rows(log)?;
    let phase = datagen::wingbeat::phase_rad(log)?;
    let residual: Vec<f32> = (0..log.len())
        .map(|k| rate[k] - heading_rate_at_dps(&onboard.mounting, log.imu(k).gyro_dps, roll[k], pitch[k]))
        .collect();
    let bound = MAX_YAW_RATE_CORRECTION_DPS;
    let slow = datagen::wingbeat::without_harmonics(&residual, &phase, STEADY_WINDOW_BEATS * period, STEADY_HARMONICS);
    Some(slow.into_iter().map(|c| c.clamp(-bound, bound)).collect())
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
    /// Loss weight of each target channel (the dataset's).
    pub target_weight: Vec<f32>,
    /// Flights of the split that give no window, and why.
    pub skipped: Vec<(String, Unused)>,
}

/// Why a flight gives no window.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Unused {
    /// It lacks this channel.
    Lacks(String),
    /// It has this many steps, fewer than a window.
    Short(usize),
}

impl std::fmt::Display for Unused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Unused::Lacks(channel) => write!(f, "lacks {channel}"),
            Unused::Short(steps) => write!(f, "{steps} steps, shorter than a window"),
        }
    }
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
                                "unknown channel {name:?}: expected a flight-log column (docs/formats/flight-log.md) or a derived channel (yaw_error_deg, yaw_rate_slow_dps, yaw_rate_steady_dps, yaw_rate_correction_dps, heading_rate_imu_dps)"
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

    /// The datasets the config names, resolved against `folder` and checked.
    pub fn resolve_datasets(&self, config_path: &Path, folder: &Path) -> Result<Vec<ResolvedDataset>> {
        let primary = DatasetSource {
            path: self.dataset.clone(),
            weight: 1.0,
            name: None,
            window_steps: None,
            stride_steps: None,
            target_weights: BTreeMap::new(),
        };
        let sources: Vec<(String, DatasetSource)> = std::iter::once(("data.dataset".to_owned(), primary))
            .chain(
                self.extra_datasets.iter().enumerate().map(|(i, d)| (format!("data.extra_datasets[{i}]"), d.clone())),
            )
            .collect();
        let mut resolved: Vec<ResolvedDataset> = Vec::with_capacity(sources.len());
        for (key, source) in sources {
            if !(source.weight.is_finite() && source.weight > 0.0) {
                return Err(Error::key(config_path, format!("{key}.weight"), "must be finite and > 0"));
            }
            let window_steps = source.window_steps.unwrap_or(self.window_steps);
            let window_key = if source.window_steps.is_some() {
                format!("{key}.window_steps")
            } else {
                "data.window_steps".to_owned()
            };
            let stride_steps = source.stride_steps.unwrap_or(self.stride_steps);
            for (value, what) in [(window_steps, "window_steps"), (stride_steps, "stride_steps")] {
                if value == 0 {
                    return Err(Error::key(config_path, format!("{key}.{what}"), "must be ≥ 1"));
                }
            }
            let name = source.name.clone().unwrap_or_else(|| {
                source.path.file_name().map_or_else(|| key.clone(), |n| n.to_string_lossy().into_owned())
            });
            if resolved.iter().any(|r| r.name == name) {
                return Err(Error::key(
                    config_path,
                    format!("{key}.name"),
                    format!("{name:?} names another dataset of this config; give each a distinct name"),
                ));
            }
            let target_weight = self
                .target_weight(&source.target_weights)
                .map_err(|(suffix, what)| Error::key(config_path, format!("{key}.{suffix}"), what))?;
            resolved.push(ResolvedDataset {
                name,
                path: folder.join(&source.path),
                weight: source.weight,
                window_steps,
                stride_steps,
                target_weight,
                teacher: None,
                key,
                window_key,
            });
        }
        Ok(resolved)
    }

    /// One loss weight per target channel from weights by channel name (the others 1), or the
    /// key at fault (`target_weights.<name>`) and what it must be.
    pub fn target_weight(&self, by_name: &BTreeMap<String, f32>) -> std::result::Result<Vec<f32>, (String, String)> {
        for (name, weight) in by_name {
            if !self.targets.contains(name) {
                let what = format!("names no channel of data.targets ({})", self.targets.join(", "));
                return Err((format!("target_weights.{name}"), what));
            }
            if !(weight.is_finite() && *weight >= 0.0) {
                return Err((format!("target_weights.{name}"), "must be finite and ≥ 0".to_owned()));
            }
        }
        let weight: Vec<f32> = self.targets.iter().map(|name| by_name.get(name).copied().unwrap_or(1.0)).collect();
        if weight.iter().all(|w| *w == 0.0) {
            let what = "leaves every target at weight 0: the dataset would teach nothing";
            return Err(("target_weights".to_owned(), what.to_owned()));
        }
        Ok(weight)
    }

    /// Loads one split of `dataset`.
    pub fn load(&self, config_path: &Path, dataset: &ResolvedDataset, split: Split) -> Result<WindowSet> {
        let (inputs, targets) = self.validate(config_path)?;
        let dataset_dir = &dataset.path;
        if !dataset_dir.join("manifest.toml").is_file() {
            return Err(Error::key(
                config_path,
                &dataset.key,
                format!(
                    "{} is not a datagen dataset (no manifest.toml); run `datagen generate` first",
                    dataset_dir.display()
                ),
            ));
        }
        let manifest = Manifest::load(dataset_dir)?;
        let onboard = manifest.stack.onboard();
        let mut set = WindowSet {
            sequences: Vec::new(),
            windows: Vec::new(),
            window_steps: dataset.window_steps,
            input_channels: inputs.len(),
            target_channels: targets.len(),
            target_weight: dataset.target_weight.clone(),
            skipped: Vec::new(),
        };
        for entry in manifest.flights.iter().filter(|f| f.split == split) {
            let log = FlightLog::read(&dataset_dir.join(&entry.file))?;
            let name = match &entry.recorded {
                Some(recorded) => format!("{} ({})", entry.file, recorded.source),
                None => entry.file.clone(),
            };
            match self.sequence(&log, &name, &inputs, &targets, &onboard) {
                Ok(sequence) if sequence.steps < set.window_steps => {
                    set.skipped.push((name, Unused::Short(sequence.steps)))
                }
                Ok(sequence) => set.add(sequence, dataset.stride_steps),
                Err(missing) => set.skipped.push((name, Unused::Lacks(missing))),
            }
        }
        Ok(set)
    }

    /// A flight's scaled channels, or the name of a channel it lacks (`onboard`: see
    /// [`Channel::values`]).
    pub fn sequence(
        &self,
        log: &FlightLog,
        name: &str,
        inputs: &[Channel],
        targets: &[Channel],
        onboard: &OnboardConfig,
    ) -> std::result::Result<Sequence, String> {
        let interleave =
            |channels: &[Channel], names: &[String], scale: &[f32]| -> std::result::Result<Vec<f32>, String> {
                let columns: Vec<Vec<f32>> = channels
                    .iter()
                    .zip(names)
                    .map(|(c, name)| c.values(log, onboard).ok_or_else(|| name.clone()))
                    .collect::<std::result::Result<_, _>>()?;
                let mut out = Vec::with_capacity(log.len() * channels.len());
                for k in 0..log.len() {
                    out.extend(columns.iter().zip(scale).map(|(column, c)| column[k] * c));
                }
                Ok(out)
            };
        Ok(Sequence {
            name: name.to_owned(),
            inputs: interleave(inputs, &self.inputs, &self.input_scale)?,
            targets: interleave(targets, &self.targets, &self.target_scale)?,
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

    /// The channel weights of its loss, `None` where all are 1.
    pub fn loss_weight(&self) -> Option<&[f32]> {
        Some(self.target_weight.as_slice()).filter(|w| w.iter().any(|w| *w != 1.0))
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
            target_weight: vec![1.0],
            skipped: Vec::new(),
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
        let stack: snn_infer::stack::StackConfig =
            datagen::config::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/stack.toml"), &[])
                .unwrap();
        let onboard = stack.onboard();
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
        let rate = Channel::from_name("yaw_rate_slow_dps").unwrap().values(&log, &onboard).unwrap();
        assert_eq!(rate[0], 0.0);
        for (k, r) in rate.iter().enumerate().skip(32) {
            assert!((r - 40.0).abs() < 1e-2, "row {k}: {r}");
        }
        log.remove(Column::CpgPhase);
        log.remove(Column::CpgAmplitude);
        // Without a phase the period comes from the gyro, which beats with the wings.
        let beat: Vec<f32> = (0..n).map(|k| 500.0 * phase(k).sin()).collect();
        for column in [Column::GyroX, Column::GyroY, Column::GyroZ] {
            log.set(column, beat.clone());
        }
        assert_eq!(Channel::YawRateSlow.values(&log, &onboard).unwrap(), rate);
        log.set(Column::GyroY, vec![0.0; n]);
        log.set(Column::GyroX, vec![0.0; n]);
        log.set(Column::GyroZ, vec![0.0; n]);
        assert!(slow_yaw_rate(&log).is_none());
    }

    #[test]
    fn steady_yaw_rate_cancels_the_wingbeat_without_trailing_it() {
        // Yaw turning at 40 °/s, then 80 °/s from row 300, through ±180°, with a 3° wingbeat
        // wobble at 3.125 Hz (32 rows): the steady rate steps with the turn rate, the slow one
        // a wingbeat later.
        let (n, dt) = (600, 0.01_f64);
        let mut log = FlightLog::new((0..n).map(|k| k as f64 * dt).collect());
        let phase = |k: usize| (std::f64::consts::TAU * 3.125 * k as f64 * dt) as f32;
        log.set(Column::GapSteps, vec![0.0; n]);
        log.set(Column::CpgPhase, (0..n).map(|k| snn_infer::angle::wrap_phase_rad(phase(k))).collect());
        log.set(Column::CpgAmplitude, vec![60.0; n]);
        let turned = |k: usize| if k < 300 { 0.4 * k as f32 } else { 120.0 + 0.8 * (k - 300) as f32 };
        log.set(
            Column::Yaw,
            (0..n).map(|k| snn_infer::angle::wrap_deg(150.0 + turned(k) + 3.0 * phase(k).sin())).collect(),
        );
        log.derive_yaw_rate_target(dt as f32);
        let stack: snn_infer::stack::StackConfig =
            datagen::config::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/stack.toml"), &[])
                .unwrap();
        let steady = Channel::from_name("yaw_rate_steady_dps").unwrap().values(&log, &stack.onboard()).unwrap();
        let slow = slow_yaw_rate(&log).unwrap();
        // Away from the first row (no predecessor: rate 0) and from the step, whose window
        // mixes both rates.
        for k in (130..230).chain(370..600) {
            let expected = if k < 300 { 40.0 } else { 80.0 };
            assert!((steady[k] - expected).abs() < 0.5, "row {k}: {}", steady[k]);
        }
        // Half a wingbeat after the step the steady rate has turned; the slow one is halfway.
        assert!(steady[316] > 70.0 && (slow[316] - 60.0).abs() < 3.0, "{} {}", steady[316], slow[316]);
        assert!(snn_infer::channel::Channel::from_name("yaw_rate_steady_dps").unwrap().is_yaw_rate());
    }

    #[test]
    fn the_yaw_rate_correction_is_what_the_kinematics_miss_without_the_wingbeat_and_bounded() {
        // Pitched 30° nose down (FC frame), turning about the vertical at 40 °/s with a ±30 °/s
        // wingbeat swing (3.125 Hz): body rates (−sin θ, 0, cos θ)·ψ̇. The labelled rate is the
        // turn plus `offset` plus a second harmonic: the correction is `offset`, clamped.
        let (n, dt) = (600, 0.01_f64);
        let stack: snn_infer::stack::StackConfig =
            datagen::config::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/stack.toml"), &[])
                .unwrap();
        let onboard = stack.onboard();
        let m = onboard.mounting;
        let phase = |k: usize| (std::f64::consts::TAU * 3.125 * k as f64 * dt) as f32;
        let turn = |k: usize| 40.0 + 30.0 * phase(k).sin();
        let theta = (-30.0_f32).to_radians();
        let mut log = FlightLog::new((0..n).map(|k| k as f64 * dt).collect());
        log.set(Column::GapSteps, vec![0.0; n]);
        log.set(Column::CpgPhase, (0..n).map(|k| snn_infer::angle::wrap_phase_rad(phase(k))).collect());
        log.set(Column::CpgAmplitude, vec![60.0; n]);
        let [roll, pitch, _] = m.body_euler_from_fc([0.0, -30.0, 0.0]);
        log.set(Column::Roll, vec![roll; n]);
        log.set(Column::Pitch, vec![pitch; n]);
        let gyro: Vec<[f32; 3]> =
            (0..n).map(|k| m.body_from_fc([-theta.sin() * turn(k), 0.0, theta.cos() * turn(k)])).collect();
        let acc = m.body_from_fc([-theta.sin(), 0.0, theta.cos()]);
        for (axis, (g, a)) in
            [(Column::GyroX, Column::AccX), (Column::GyroY, Column::AccY), (Column::GyroZ, Column::AccZ)]
                .into_iter()
                .enumerate()
        {
            log.set(g, gyro.iter().map(|v| v[axis]).collect());
            log.set(a, vec![acc[axis]; n]);
        }
        let beyond = 2.0 * MAX_YAW_RATE_CORRECTION_DPS;
        for (offset, expected) in [(3.0_f32, 3.0_f32), (-4.5, -4.5), (beyond, MAX_YAW_RATE_CORRECTION_DPS)] {
            log.set(Column::YawRateTarget, (0..n).map(|k| turn(k) + offset + 8.0 * (2.0 * phase(k)).cos()).collect());
            let correction = Channel::from_name("yaw_rate_correction_dps").unwrap().values(&log, &onboard).unwrap();
            for (k, c) in correction.iter().enumerate() {
                assert!((c - expected).abs() < 0.01, "offset {offset}, row {k}: {c}");
            }
        }
        log.remove(Column::Pitch);
        assert!(yaw_rate_correction(&log, &onboard).is_none());
    }
}
