//! Datasets: directories of flights with a manifest.
//!
//! `datagen generate` flies demonstration flights (the baseline tracking references, the
//! stand-in for real demonstrations) and synthetic flights (the seed paper's recipe:
//! low-frequency references, randomised offsets, sweeps, tracking delays, transient
//! recovery, saturation), each labelled by replaying the baseline stack over its IMU — the
//! same code path as `datagen replay`. Every flight has its own random stream derived from
//! the dataset seed and its index, so flights are generated in parallel and the same config
//! and seed give byte-identical files.
//!
//! Layout: `manifest.toml` (generator, seed, the resolved config, per-flight scenario,
//! duration, frequency and split) and `flights/NNNN.csv`. A run writes
//! `.in-progress.toml` first and the manifest last; every flight file is written atomically,
//! so an interrupted run leaves whole flights only and re-running the same command finishes
//! the job.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use snn_infer::cascade::Cascade;
use snn_infer::flight::{Controller, Estimator};
use snn_infer::stack::StackConfig;

use crate::atomic::write_atomically;
use crate::augment::AugmentConfig;
use crate::error::{Error, Result};
use crate::harness::{FlightRecord, FlightSetup, fly};
use crate::imu::ImuConfig;
use crate::log::FlightLog;
use crate::replay::{Start, replay_stack};
use crate::residual::{ResidualConfig, ResidualInjection, ResidualLibrary, ResidualSource};
use crate::scenario::{ScenarioConfig, ScenarioPilot};
use crate::simulator::{FlightVariation, InvalidValue, SimulatorConfig};

/// Version of the generator, recorded in every manifest.
pub const GENERATOR: &str = concat!("datagen ", env!("CARGO_PKG_VERSION"));
const MANIFEST: &str = "manifest.toml";
const IN_PROGRESS: &str = ".in-progress.toml";
/// Mixed into a flight's seed for its residual stream ("RESIDUAL").
const RESIDUAL_SEED: u64 = 0x5245_5349_4455_414c;

/// Train/validation/test shares of the flights.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SplitConfig {
    pub train: f32,
    pub validation: f32,
    pub test: f32,
}

/// Flapping frequency per flight.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrequencyConfig {
    /// Flights fly at `nominal_hz` plus a uniform draw in ±`spread_hz`.
    pub nominal_hz: f32,
    pub spread_hz: f32,
    /// When set, synthetic flights instead sweep linearly between two frequencies drawn in
    /// this range (the 2–4 Hz generalisation data).
    #[serde(default)]
    pub sweep_hz: Option<[f32; 2]>,
}

/// Per-flight robot variation: standard deviations of the draws.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VariationConfig {
    pub roll_trim_deg: f32,
    pub pitch_trim_deg: f32,
    pub yaw_drift_dps: f32,
    /// Resting pitch on the ground: uniform range, deg.
    pub resting_pitch_deg: [f32; 2],
}

/// A whole dataset config (`configs/datagen.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetConfig {
    pub seed: u64,
    /// Baseline stack config, relative to this file.
    pub stack: PathBuf,
    pub flight_duration_s: f32,
    /// Logged time with parked wings before take-off, s.
    pub parked_s: f32,
    pub demonstration_minutes: f32,
    pub synthetic_minutes: f32,
    pub split: SplitConfig,
    pub frequency: FrequencyConfig,
    pub variation: VariationConfig,
    pub simulator: SimulatorConfig,
    pub imu: ImuConfig,
    /// Recorded residuals added to the simulated IMU (`crate::residual`); off when absent.
    #[serde(default, skip_serializing_if = "ResidualConfig::is_default")]
    pub residual: ResidualConfig,
    pub demonstrations: Vec<ScenarioConfig>,
    pub scenarios: Vec<ScenarioConfig>,
}

/// A config with its stack, checked, and the recorded residuals its flights draw from.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedConfig {
    pub dataset: DatasetConfig,
    pub stack: StackConfig,
    /// Set by [`ResolvedConfig::with_residuals`]; flights fly without residuals while none.
    pub residuals: Option<Arc<ResidualLibrary>>,
}

impl ResolvedConfig {
    /// This config drawing its residuals from `library`.
    pub fn with_residuals(self, library: ResidualLibrary) -> ResolvedConfig {
        ResolvedConfig { residuals: Some(Arc::new(library)), ..self }
    }

    /// Refuses a config (read from `path`) that injects residuals without recorded ones to
    /// draw from.
    pub fn check_residuals(&self, path: &Path) -> Result<()> {
        let missing = self.residuals.as_ref().is_none_or(|l| l.is_empty());
        if self.dataset.residual.is_on() && missing {
            return Err(Error::key(
                path,
                "residual.scale",
                "> 0 needs recorded flights with flapping runs to cut residuals from (datagen generate --residuals DIR)",
            ));
        }
        Ok(())
    }
}

fn invalid(path: &Path, e: InvalidValue) -> Error {
    Error::key(path, e.key, format!("must be {}", e.expected))
}

impl DatasetConfig {
    /// Reads and checks a dataset config and the stack config it names.
    pub fn load(path: &Path) -> Result<ResolvedConfig> {
        Self::load_with(path, &[])
    }

    /// [`DatasetConfig::load`] after `overrides` (`dotted.key=toml-value`).
    pub fn load_with(path: &Path, overrides: &[String]) -> Result<ResolvedConfig> {
        let dataset: DatasetConfig = crate::config::load(path, overrides)?;
        dataset.validate(path)?;
        let stack_path = path.parent().unwrap_or(Path::new(".")).join(&dataset.stack);
        let stack: StackConfig = crate::config::load(&stack_path, &[])?;
        stack.validate().map_err(|e| Error::key(&stack_path, e.key, format!("must be {}", e.expected)))?;
        Ok(ResolvedConfig { dataset, stack, residuals: None })
    }

    fn validate(&self, path: &Path) -> Result<()> {
        let key = |k: &str, expected: &'static str| Error::key(path, k, format!("must be {expected}"));
        let positive = |v: f32| v.is_finite() && v > 0.0;
        let non_negative = |v: f32| v.is_finite() && v >= 0.0;
        if !positive(self.flight_duration_s) {
            return Err(key("flight_duration_s", "finite and > 0"));
        }
        if !(non_negative(self.parked_s) && self.parked_s < self.flight_duration_s) {
            return Err(key("parked_s", "≥ 0 and shorter than flight_duration_s"));
        }
        if !non_negative(self.demonstration_minutes) {
            return Err(key("demonstration_minutes", "finite and ≥ 0"));
        }
        if !non_negative(self.synthetic_minutes) {
            return Err(key("synthetic_minutes", "finite and ≥ 0"));
        }
        let s = &self.split;
        if ![s.train, s.validation, s.test].iter().all(|v| non_negative(*v))
            || (s.train + s.validation + s.test - 1.0).abs() > 1e-4
        {
            return Err(key("split", "three shares ≥ 0 that sum to 1"));
        }
        let f = &self.frequency;
        if !positive(f.nominal_hz) {
            return Err(key("frequency.nominal_hz", "finite and > 0"));
        }
        if !(non_negative(f.spread_hz) && f.spread_hz < f.nominal_hz) {
            return Err(key("frequency.spread_hz", "≥ 0 and below nominal_hz"));
        }
        if let Some([low, high]) = f.sweep_hz
            && !(positive(low) && low <= high && high.is_finite())
        {
            return Err(key("frequency.sweep_hz", "[low, high] with 0 < low ≤ high"));
        }
        let v = &self.variation;
        if ![v.roll_trim_deg, v.pitch_trim_deg, v.yaw_drift_dps].iter().all(|x| non_negative(*x)) {
            return Err(key("variation", "standard deviations finite and ≥ 0"));
        }
        if !(v.resting_pitch_deg.iter().all(|x| x.is_finite()) && v.resting_pitch_deg[0] <= v.resting_pitch_deg[1]) {
            return Err(key("variation.resting_pitch_deg", "[low, high] with low ≤ high"));
        }
        self.simulator
            .validate()
            .map_err(|e| invalid(path, InvalidValue { key: format!("simulator.{}", e.key), ..e }))?;
        self.imu.validate().map_err(|e| invalid(path, InvalidValue { key: format!("imu.{}", e.key), ..e }))?;
        self.residual
            .validate()
            .map_err(|e| invalid(path, InvalidValue { key: format!("residual.{}", e.key), ..e }))?;
        for (group, list, minutes) in [
            ("demonstrations", &self.demonstrations, self.demonstration_minutes),
            ("scenarios", &self.scenarios, self.synthetic_minutes),
        ] {
            if list.is_empty() && minutes > 0.0 {
                return Err(key(group, "a non-empty list of scenarios (or its minutes 0)"));
            }
            for (i, scenario) in list.iter().enumerate() {
                scenario.validate(&format!("{group}[{i}]")).map_err(|e| invalid(path, e))?;
            }
        }
        if self.demonstration_minutes + self.synthetic_minutes <= 0.0 {
            return Err(key("synthetic_minutes", "> 0 together with demonstration_minutes"));
        }
        Ok(())
    }
}

/// Which split a flight belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    Train,
    Validation,
    Test,
}

/// Where a flight comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Group {
    /// Simulated, the baseline tracking references (the stand-in for demonstrations).
    Demonstration,
    /// Simulated, the seed paper's synthetic recipe.
    Synthetic,
    /// Recorded on the robot ([`crate::real`]).
    Real,
}

/// A real flight's origin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordedFlight {
    /// The recorded log's file name.
    pub source: String,
    /// The imported log with the values the robot computed onboard, beside the labels (of an
    /// augmented flight: its transformed inputs).
    pub onboard: String,
    /// The exact-label variant of the recorded flight this is (none: the flight as recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub augmentation: Option<crate::augment::Variant>,
}

/// One flight of a dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlightEntry {
    pub file: String,
    pub group: Group,
    pub scenario: String,
    pub split: Split,
    pub duration_s: f32,
    /// Flapping frequency at start and end, Hz.
    pub frequency_hz: [f32; 2],
    pub seed: u64,
    /// Real flights only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recorded: Option<RecordedFlight>,
}

impl FlightEntry {
    /// The files of the flight, relative to the dataset.
    fn files(&self) -> impl Iterator<Item = &str> {
        std::iter::once(self.file.as_str()).chain(self.recorded.as_ref().map(|r| r.onboard.as_str()))
    }
}

/// What a real dataset was imported from (its manifest's `[recorded]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealSource {
    /// Folder of the recorded logs, as given.
    pub folder: PathBuf,
    /// The import mapping, as given, and the SHA-256 of its bytes.
    pub mapping: PathBuf,
    pub mapping_sha256: String,
    /// `(file name, SHA-256)` of every recorded log used.
    pub logs: Vec<(String, String)>,
    /// How the training flights were augmented (each variant's parameters are its flight's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub augment: Option<AugmentConfig>,
}

/// `manifest.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub generator: String,
    pub seed: u64,
    /// The config a generated dataset was flown from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub config: Option<DatasetConfig>,
    /// The recorded logs a real dataset was imported from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recorded: Option<RealSource>,
    /// The recorded logs a generated dataset's residuals were cut from.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub residuals: Vec<ResidualSource>,
    pub stack: StackConfig,
    pub flights: Vec<FlightEntry>,
}

impl Manifest {
    /// Reads a dataset's manifest.
    pub fn load(dataset: &Path) -> Result<Manifest> {
        crate::config::load(&dataset.join(MANIFEST), &[])
    }

    /// Minutes of flight in the dataset.
    pub fn minutes(&self) -> f64 {
        self.flights.iter().map(|f| f64::from(f.duration_s)).sum::<f64>() / 60.0
    }
}

/// The flights a config asks for, in order: demonstrations first, each group apportioned
/// to its scenarios by weight (largest remainder), then split within the group.
pub fn plan(config: &ResolvedConfig) -> Vec<FlightEntry> {
    let d = &config.dataset;
    let mut rng = StdRng::seed_from_u64(d.seed);
    let mut flights = Vec::new();
    for (group, list, minutes) in [
        (Group::Demonstration, &d.demonstrations, d.demonstration_minutes),
        (Group::Synthetic, &d.scenarios, d.synthetic_minutes),
    ] {
        let count = (f64::from(minutes) * 60.0 / f64::from(d.flight_duration_s)).round() as usize;
        let scenarios = list.iter().zip(apportion(count, list.iter().map(|s| s.weight).collect()));
        let names: Vec<&str> = scenarios.flat_map(|(s, n)| std::iter::repeat_n(s.name.as_str(), n)).collect();
        let splits = assign_splits(names.len(), &d.split, &mut rng);
        for (name, split) in names.into_iter().zip(splits) {
            let index = flights.len();
            // TOML integers are signed 64-bit.
            let seed = rng.random::<u64>() >> 1;
            let frequency_hz = match (group, d.frequency.sweep_hz) {
                (Group::Synthetic, Some(range)) => [0, 1].map(|_| rng.random_range(range[0]..=range[1])),
                _ => {
                    let f = d.frequency.nominal_hz + d.frequency.spread_hz * rng.random_range(-1.0..=1.0_f32);
                    [f, f]
                }
            };
            flights.push(FlightEntry {
                file: format!("flights/{index:04}.csv"),
                group,
                scenario: name.to_owned(),
                split,
                duration_s: d.flight_duration_s,
                frequency_hz,
                seed,
                recorded: None,
            });
        }
    }
    flights
}

/// Splits `count` by weights, largest remainder first (ties to the earlier entry).
fn apportion(count: usize, weights: Vec<f32>) -> Vec<usize> {
    let total: f32 = weights.iter().sum();
    let exact: Vec<f64> = weights.iter().map(|w| count as f64 * f64::from(*w) / f64::from(total)).collect();
    let mut shares: Vec<usize> = exact.iter().map(|e| e.floor() as usize).collect();
    let mut order: Vec<usize> = (0..weights.len()).collect();
    order.sort_by(|&a, &b| (exact[b] - exact[b].floor()).total_cmp(&(exact[a] - exact[a].floor())).then(a.cmp(&b)));
    let missing = count - shares.iter().sum::<usize>();
    for &i in order.iter().take(missing) {
        shares[i] += 1;
    }
    shares
}

/// `n` splits in the configured proportions, shuffled. A non-zero share gets at least one
/// flight when there are at least three, so that even a small dataset can be validated.
fn assign_splits(n: usize, split: &SplitConfig, rng: &mut impl Rng) -> Vec<Split> {
    let share = |fraction: f32| {
        let rounded = (n as f32 * fraction).round() as usize;
        if fraction > 0.0 && n >= 3 { rounded.max(1) } else { rounded }
    };
    let validation = share(split.validation).min(n);
    let test = share(split.test).min(n - validation);
    let mut splits: Vec<Split> = std::iter::repeat_n(Split::Validation, validation)
        .chain(std::iter::repeat_n(Split::Test, test))
        .chain(std::iter::repeat_n(Split::Train, n - validation - test))
        .collect();
    // Fisher–Yates with the dataset's stream.
    for i in (1..splits.len()).rev() {
        let j = rng.random_range(0..=i);
        splits.swap(i, j);
    }
    splits
}

/// `per_scenario` flights of each demonstration scenario (for `datagen calibrate`).
pub fn demonstration_flights(config: &ResolvedConfig, per_scenario: usize) -> Vec<FlightEntry> {
    let d = &config.dataset;
    let mut rng = StdRng::seed_from_u64(d.seed ^ 0xca11_b4a7e);
    let mut flights = Vec::new();
    for scenario in &d.demonstrations {
        for _ in 0..per_scenario {
            flights.push(FlightEntry {
                file: String::new(),
                group: Group::Demonstration,
                scenario: scenario.name.clone(),
                split: Split::Test,
                duration_s: d.flight_duration_s,
                frequency_hz: [d.frequency.nominal_hz; 2],
                seed: rng.random::<u64>() >> 1,
                recorded: None,
            });
        }
    }
    flights
}

/// The stack a planned flight flies: the robot's RLS clock and CPG run at the flight's
/// (starting) frequency.
pub fn flight_stack(config: &ResolvedConfig, entry: &FlightEntry) -> StackConfig {
    let mut stack = config.stack;
    stack.cpg.frequency_hz = entry.frequency_hz[0];
    stack
}

/// Flies and labels one planned flight with the baseline stack.
pub fn generate_flight(config: &ResolvedConfig, entry: &FlightEntry) -> FlightLog {
    let stack = flight_stack(config, entry);
    let mut cascade =
        Cascade::new(stack.attitude_estimator([0.0; 3]), stack.baseline_controller([0.0; 3]), &stack.onboard());
    let flown = fly_entry(config, entry, &mut cascade).log;
    replay_stack(&flown, &stack, Start::Level).expect("the stack config was validated")
}

/// Flies one planned flight with an onboard cascade (the baseline's estimator and
/// controller, or a network cascade): the unlabelled log and the cascade's decisions. The flight's random stream — robot
/// variation, references, noise — does not depend on who flies it, so the same entry flown
/// by two controllers meets the same pilot and the same disturbances.
pub fn fly_entry<E: Estimator, C: Controller>(
    config: &ResolvedConfig,
    entry: &FlightEntry,
    cascade: &mut Cascade<E, C>,
) -> FlightRecord {
    let d = &config.dataset;
    let scenario = [&d.demonstrations, &d.scenarios]
        .into_iter()
        .flatten()
        .find(|s| s.name == entry.scenario)
        .expect("planned flights name configured scenarios");
    let mut rng = StdRng::seed_from_u64(entry.seed);
    let mut normal = |std: f32| std * rng.sample::<f32, _>(StandardNormal);
    let variation = FlightVariation {
        roll_trim_deg: normal(d.variation.roll_trim_deg),
        pitch_trim_deg: normal(d.variation.pitch_trim_deg),
        yaw_drift_dps: normal(d.variation.yaw_drift_dps),
    };
    let resting_pitch = rng.random_range(d.variation.resting_pitch_deg[0]..=d.variation.resting_pitch_deg[1]);
    let stack = flight_stack(config, entry);
    let setup = FlightSetup {
        stack: &stack,
        simulator: &d.simulator,
        imu: &d.imu,
        variation,
        frequency_hz: entry.frequency_hz,
        parked_s: d.parked_s,
        duration_s: entry.duration_s,
        resting_attitude_deg: [0.0, resting_pitch, rng.random_range(-180.0..180.0)],
        residual: config.residuals.as_deref().filter(|_| d.residual.is_on()).map(|library| ResidualInjection {
            library,
            scale: d.residual.scale,
            seed: entry.seed ^ RESIDUAL_SEED,
        }),
    };
    let mut pilot = ScenarioPilot::new(scenario, stack.sample_period_s(), &mut rng);
    fly(&setup, cascade, &mut pilot, &mut rng)
}

/// What a generation run did.
#[derive(Debug, Clone, PartialEq)]
pub struct GenerationSummary {
    pub flights: usize,
    /// Flights already present from an interrupted run.
    pub reused: usize,
    pub minutes: f64,
    pub wall_s: f64,
}

impl GenerationSummary {
    /// Simulated time per wall-clock time.
    pub fn real_time_factor(&self) -> f64 {
        self.minutes * 60.0 / self.wall_s.max(1e-9)
    }
}

/// Generates (or finishes) the dataset of `config` in `out`. `progress` is called after each
/// flight with the number done so far.
pub fn generate(
    config_path: &Path,
    config: &ResolvedConfig,
    out: &Path,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<GenerationSummary> {
    config.check_residuals(config_path)?;
    let manifest = Manifest {
        generator: GENERATOR.to_owned(),
        seed: config.dataset.seed,
        config: Some(config.dataset.clone()),
        recorded: None,
        residuals: match &config.residuals {
            Some(library) if config.dataset.residual.is_on() => library.sources.clone(),
            _ => Vec::new(),
        },
        stack: config.stack,
        flights: plan(config),
    };
    let what = format!("another config or seed than {}", config_path.display());
    write_dataset(&manifest, out, &what, progress, &|entry| {
        generate_flight(config, entry).write(&out.join(&entry.file))
    })
}

/// Writes (or finishes) the dataset of `manifest` in `out`: `write` writes a flight's files,
/// in parallel; files an interrupted run left whole are reused. `what` says in errors what
/// another dataset in `out` was made from.
pub(crate) fn write_dataset(
    manifest: &Manifest,
    out: &Path,
    what: &str,
    progress: &(dyn Fn(usize, usize) + Sync),
    write: &(dyn Fn(&FlightEntry) -> Result<()> + Sync),
) -> Result<GenerationSummary> {
    let started = std::time::Instant::now();
    let text =
        toml::to_string(manifest).map_err(|e| Error::file(out, format!("cannot serialise the manifest: {e}")))?;
    let header = toml::to_string(&Manifest { flights: Vec::new(), ..manifest.clone() })
        .map_err(|e| Error::file(out, format!("cannot serialise the manifest: {e}")))?;
    prepare_directory(what, out, &text, &header)?;
    write_atomically(&out.join(IN_PROGRESS), |w| w.write_all(header.as_bytes()).map_err(|e| Error::io(out, e)))?;
    let mut folders: Vec<PathBuf> = manifest
        .flights
        .iter()
        .flat_map(|f| f.files())
        .filter_map(|f| out.join(f).parent().map(Path::to_path_buf))
        .collect();
    folders.sort();
    folders.dedup();
    for folder in &folders {
        std::fs::create_dir_all(folder).map_err(|e| Error::io(folder, e))?;
        // A killed run can leave the temporary file of the flight it was writing.
        for entry in std::fs::read_dir(folder).map_err(|e| Error::io(folder, e))?.flatten() {
            if entry.file_name().to_string_lossy().contains(".tmp-") {
                std::fs::remove_file(entry.path()).map_err(|e| Error::io(&entry.path(), e))?;
            }
        }
    }

    let done = std::sync::atomic::AtomicUsize::new(0);
    let total = manifest.flights.len();
    let reused: Vec<bool> = manifest
        .flights
        .par_iter()
        .map(|entry| {
            let existed = entry.files().all(|f| out.join(f).exists());
            if !existed {
                write(entry)?;
            }
            progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1, total);
            Ok(existed)
        })
        .collect::<Result<_>>()?;
    write_atomically(&out.join(MANIFEST), |w| w.write_all(text.as_bytes()).map_err(|e| Error::io(out, e)))?;
    std::fs::remove_file(out.join(IN_PROGRESS)).map_err(|e| Error::io(&out.join(IN_PROGRESS), e))?;
    Ok(GenerationSummary {
        flights: total,
        reused: reused.iter().filter(|r| **r).count(),
        minutes: manifest.minutes(),
        wall_s: started.elapsed().as_secs_f64(),
    })
}

/// Refuses a directory that is not this dataset (complete or interrupted).
fn prepare_directory(what: &str, out: &Path, manifest: &str, header: &str) -> Result<()> {
    if !out.exists() {
        return std::fs::create_dir_all(out).map_err(|e| Error::io(out, e));
    }
    if !out.is_dir() {
        return Err(Error::file(out, "exists and is not a directory"));
    }
    let existing = |name: &str| std::fs::read_to_string(out.join(name)).ok();
    if let Some(previous) = existing(MANIFEST) {
        return if previous == manifest {
            Ok(())
        } else {
            Err(Error::file(out, format!("holds a dataset made from {what}; choose another --out")))
        };
    }
    if let Some(previous) = existing(IN_PROGRESS) {
        return if previous == header {
            Ok(())
        } else {
            Err(Error::file(out, format!("holds an interrupted run made from {what}; choose another --out")))
        };
    }
    let empty = std::fs::read_dir(out).map_err(|e| Error::io(out, e))?.next().is_none();
    if empty {
        Ok(())
    } else {
        Err(Error::file(out, "exists and is not a dataset (no manifest.toml); choose another --out"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn apportion_by_largest_remainder() {
        assert_eq!(apportion(10, vec![1.0, 1.0, 1.0]), vec![4, 3, 3]);
        assert_eq!(apportion(150, vec![0.3, 0.2, 0.5]), vec![45, 30, 75]);
        assert_eq!(apportion(1, vec![0.2, 0.8]), vec![0, 1]);
        assert_eq!(apportion(0, vec![1.0]), vec![0]);
    }

    #[test]
    fn split_shares() {
        let split = SplitConfig { train: 0.8, validation: 0.1, test: 0.1 };
        let mut rng = StdRng::seed_from_u64(3);
        let splits = assign_splits(30, &split, &mut rng);
        let count = |s| splits.iter().filter(|x| **x == s).count();
        assert_eq!((count(Split::Train), count(Split::Validation), count(Split::Test)), (24, 3, 3));
    }
}
