//! Evaluation of exported cascades — the deployed artifact run by snn-infer's runtimes,
//! never the Burn model: offline over held-out flights and real logs, and closed loop in
//! the simulator against the baseline stack (pitch and yaw tracking, a hover's yaw drift,
//! flapping frequencies outside training).
//!
//! Errors are segment-level RMSE, as in the seed paper's Table 1: a flight's scored rows
//! (after a warm-up) are cut into segments of `segment_s`, and a cell is the mean and
//! standard deviation of the segments' RMSEs over all flights. Estimates are scored against
//! Madgwick (the log's, or the baseline replayed over the closed-loop IMU), offsets against
//! the baseline PID replayed over the same inputs, tracking against the references.

use std::path::Path;

use datagen::dataset::{FlightEntry, Group, ResolvedConfig, Split, flight_stack, fly_entry};
use datagen::log::{Column, FlightLog};
use datagen::replay::{Start, replay_stack};
use datagen::scenario::{Channels, ReferenceShape, ScenarioConfig};
use serde::{Deserialize, Serialize};
use snn_infer::angle::wrap_deg;
use snn_infer::flight::{Command, Controller, Estimate, Estimator, ImuSample};
use snn_infer::stack::{References, StackConfig};

use crate::deployment::Deployed;
use crate::error::{Error, Result};

/// `[evaluation]` of a pipeline config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluationConfig {
    /// Segment length of the segment-level RMSE, s.
    pub segment_s: f32,
    /// Rows skipped at the start of every flight (the networks' warm-up), s.
    pub warmup_s: f32,
    /// Closed-loop flights per reference profile and per sweep frequency.
    pub flights: usize,
    /// Duration of each closed-loop flight, s.
    pub flight_s: f32,
    /// Hover of the yaw-drift test, s (after take-off).
    pub hover_s: f32,
    /// Flapping frequencies of the generalisation sweep, Hz.
    pub sweep_hz: Vec<f32>,
    /// Seed of the closed-loop flights.
    pub seed: u64,
}

impl EvaluationConfig {
    /// Checks the values; errors name the key under `evaluation.`.
    pub fn validate(&self, path: &Path) -> Result<()> {
        let key =
            |k: &str, expected: &str| Err(Error::key(path, format!("evaluation.{k}"), format!("must be {expected}")));
        let positive = |v: f32| v.is_finite() && v > 0.0;
        if !positive(self.segment_s) {
            return key("segment_s", "finite and > 0");
        }
        if !(self.warmup_s.is_finite() && self.warmup_s >= 0.0) {
            return key("warmup_s", "finite and ≥ 0");
        }
        if self.flights == 0 {
            return key("flights", "≥ 1");
        }
        if !(positive(self.flight_s) && self.flight_s > self.warmup_s + self.segment_s) {
            return key("flight_s", "longer than warmup_s + segment_s");
        }
        if !(positive(self.hover_s) && self.hover_s > self.warmup_s) {
            return key("hover_s", "longer than warmup_s");
        }
        if self.sweep_hz.is_empty() || !self.sweep_hz.iter().all(|f| positive(*f)) {
            return key("sweep_hz", "a non-empty list of frequencies > 0");
        }
        Ok(())
    }
}

/// Mean and standard deviation of segment RMSEs, degrees (deg/s for rates).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    pub mean: f64,
    pub std: f64,
    pub segments: usize,
}

impl Stat {
    /// `None` without segments.
    pub fn of(values: &[f64]) -> Option<Stat> {
        if values.is_empty() {
            return None;
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let variance = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        Some(Stat { mean, std: variance.sqrt(), segments: values.len() })
    }
}

/// RMSE of each segment of `segment_steps` rows of `errors` from row `start`; non-finite
/// entries are unscored, and a segment with fewer than half its rows scored is dropped.
pub fn segment_rmse(errors: &[f32], start: usize, segment_steps: usize) -> Vec<f64> {
    let segment_steps = segment_steps.max(1);
    errors[start.min(errors.len())..]
        .chunks(segment_steps)
        .filter_map(|segment| {
            let scored: Vec<f64> = segment.iter().filter(|e| e.is_finite()).map(|e| f64::from(*e).powi(2)).collect();
            (2 * scored.len() >= segment_steps).then(|| (scored.iter().sum::<f64>() / scored.len() as f64).sqrt())
        })
        .collect()
}

/// What is scored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Signal {
    PitchRaw,
    PitchRls,
    Roll,
    Yaw,
    PitchTracking,
    YawTracking,
    PitchOffset,
    YawOffset,
}

impl Signal {
    pub fn task(self) -> &'static str {
        match self {
            Signal::PitchRaw | Signal::PitchRls | Signal::Roll | Signal::Yaw => "Estimation",
            _ => "Control",
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            Signal::PitchRaw => "Pitch (raw)",
            Signal::PitchRls => "Pitch (RLS-filtered)",
            Signal::Roll => "Roll",
            Signal::Yaw => "Yaw (from yaw rate)",
            Signal::PitchTracking => "Pitch tracking",
            Signal::YawTracking => "Yaw tracking",
            Signal::PitchOffset => "Pitch offset",
            Signal::YawOffset => "Yaw offset",
        }
    }

    const ESTIMATION: [Signal; 4] = [Signal::PitchRaw, Signal::PitchRls, Signal::Roll, Signal::Yaw];
}

/// The RLS wingbeat mean of a pitch series, as the baseline filters the pitch it tracks
/// (the regressor phase runs on across logged gaps).
pub fn rls_pitch(stack: &StackConfig, pitch_deg: &[f32], gap_steps: &[u32]) -> Vec<f32> {
    let mut slow = stack.slow_attitude([0.0, pitch_deg.first().copied().unwrap_or(0.0), 0.0]);
    pitch_deg
        .iter()
        .zip(gap_steps)
        .map(|(p, gap)| {
            slow.advance(*gap);
            slow.update([0.0, *p, 0.0]).pitch_deg
        })
        .collect()
}

/// A network's (or the baseline's) estimates and commands over a flight, row by row.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Outputs {
    pub attitude_deg: Vec<[f32; 3]>,
    pub commands: Vec<Command>,
}

impl Outputs {
    fn offset(&self, signal: Signal) -> Vec<f32> {
        self.commands
            .iter()
            .map(|c| match (c, signal) {
                (Command::Offsets(o), Signal::PitchOffset) => o.pitch_deg,
                (Command::Offsets(o), Signal::YawOffset) => o.yaw_deg,
                _ => f32::NAN,
            })
            .collect()
    }
}

/// The onboard networks of `deployed` run over a recorded log, the controller fed the
/// estimator's outputs (the cascade, open loop).
pub fn run_offline(deployed: &Deployed, log: &FlightLog, sample_period_s: f32) -> Result<Outputs> {
    let (mut estimator, mut controller) = deployed.onboard(sample_period_s)?;
    let mut outputs = Outputs::default();
    for k in 0..log.len() {
        let sample = log.imu(k);
        let estimate = estimator.estimate(&sample);
        outputs.commands.push(controller.command(&estimate, &sample, &log.references(k)));
        outputs.attitude_deg.push(estimate.attitude_deg);
    }
    Ok(outputs)
}

/// Per-row error of `signal` for `outputs` against the labels of `log` (Madgwick
/// attitude, PID offsets, references); `None` when the log or the outputs lack it.
pub fn errors(signal: Signal, outputs: &Outputs, log: &FlightLog, stack: &StackConfig) -> Option<Vec<f32>> {
    let gaps = log.gap_steps();
    let column = |c: Column| log.get(c);
    let estimated = |axis: usize| outputs.attitude_deg.iter().map(|a| a[axis]).collect::<Vec<f32>>();
    let difference = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| x - y).collect::<Vec<f32>>();
    match signal {
        Signal::PitchRaw => Some(difference(&estimated(1), column(Column::Pitch)?)),
        Signal::Roll => Some(difference(&estimated(0), column(Column::Roll)?)),
        Signal::PitchRls => {
            Some(difference(&rls_pitch(stack, &estimated(1), &gaps), &rls_pitch(stack, column(Column::Pitch)?, &gaps)))
        }
        Signal::Yaw => {
            // Both yaws relative to the first row: the reconstructed yaw starts from 0.
            let (estimate, reference) = (estimated(2), column(Column::Yaw)?);
            let (e0, r0) = (*estimate.first()?, *reference.first()?);
            Some(estimate.iter().zip(reference).map(|(e, r)| wrap_deg((e - e0) - (r - r0))).collect())
        }
        Signal::PitchOffset | Signal::YawOffset => {
            let wanted = if signal == Signal::PitchOffset { Column::OffsetPitch } else { Column::OffsetYaw };
            let offsets = outputs.offset(signal);
            offsets.iter().any(|o| o.is_finite()).then_some(())?;
            Some(difference(&offsets, column(wanted)?))
        }
        Signal::PitchTracking => {
            let slow = rls_pitch(stack, column(Column::Pitch)?, &gaps);
            Some(difference(&slow, column(Column::RefPitch)?))
        }
        Signal::YawTracking => {
            Some(column(Column::Yaw)?.iter().zip(column(Column::RefYaw)?).map(|(y, r)| wrap_deg(y - r)).collect())
        }
    }
}

/// Segment RMSEs collected per signal over several flights.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scores {
    segments: Vec<(Signal, Vec<f64>)>,
}

impl Scores {
    pub fn add(&mut self, signal: Signal, segment_rmses: Vec<f64>) {
        match self.segments.iter_mut().find(|(s, _)| *s == signal) {
            Some((_, all)) => all.extend(segment_rmses),
            None => self.segments.push((signal, segment_rmses)),
        }
    }

    /// Scores `signals` of one flight.
    pub fn score(
        &mut self,
        signals: &[Signal],
        outputs: &Outputs,
        log: &FlightLog,
        stack: &StackConfig,
        segments: Segments,
    ) {
        for &signal in signals {
            if let Some(errors) = errors(signal, outputs, log, stack) {
                self.add(signal, segment_rmse(&errors, segments.start, segments.steps));
            }
        }
    }

    pub fn stat(&self, signal: Signal) -> Option<Stat> {
        self.segments.iter().find(|(s, _)| *s == signal).and_then(|(_, v)| Stat::of(v))
    }
}

/// Where scoring starts and how long a segment is, in rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Segments {
    pub start: usize,
    pub steps: usize,
}

impl Segments {
    pub fn new(config: &EvaluationConfig, sample_period_s: f32) -> Segments {
        Segments {
            start: (config.warmup_s / sample_period_s).round() as usize,
            steps: (config.segment_s / sample_period_s).round() as usize,
        }
    }
}

/// One table of the report: rows of signals, a column per flyer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table {
    pub title: String,
    pub note: String,
    pub columns: Vec<String>,
    pub rows: Vec<TableRow>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TableRow {
    pub group: String,
    pub task: String,
    pub signal: String,
    pub cells: Vec<Option<Stat>>,
}

impl TableRow {
    fn new(group: &str, signal: Signal, cells: impl Iterator<Item = Option<Stat>>) -> TableRow {
        TableRow {
            group: group.to_owned(),
            task: signal.task().to_owned(),
            signal: signal.label().to_owned(),
            cells: cells.collect(),
        }
    }
}

/// The pitch-offset and yaw-offset instances of one kind of network.
#[derive(Debug, Clone, Copy)]
pub struct Instances<'a> {
    pub pitch: &'a Deployed,
    pub yaw: Option<&'a Deployed>,
}

fn instance_signals(yaw: bool) -> Vec<Signal> {
    let mut signals = Signal::ESTIMATION.to_vec();
    signals.push(if yaw { Signal::YawOffset } else { Signal::PitchOffset });
    signals
}

/// Table 1 offline: each instance over the held-out flights that fly its channel.
pub fn offline_table(
    kinds: &[(&str, Instances)],
    flights: &[(String, FlightLog)],
    stack: &StackConfig,
    segments: Segments,
) -> Result<Table> {
    let dt = stack.sample_period_s();
    let mut rows = Vec::new();
    for (group, yaw) in [("Pitch-offset", false), ("Yaw-offset", true)] {
        let wanted = if yaw { Column::RefYaw } else { Column::RefPitch };
        let mut scores: Vec<Option<Scores>> = Vec::new();
        for (_, instances) in kinds {
            let Some(deployed) = (if yaw { instances.yaw } else { Some(instances.pitch) }) else {
                scores.push(None);
                continue;
            };
            let mut s = Scores::default();
            for (_, log) in flights.iter().filter(|(_, log)| log.get(wanted).is_some()) {
                let outputs = run_offline(deployed, log, dt)?;
                s.score(&instance_signals(yaw), &outputs, log, stack, segments);
            }
            scores.push(Some(s));
        }
        if scores.iter().all(Option::is_none) {
            continue;
        }
        for signal in instance_signals(yaw) {
            rows.push(TableRow::new(group, signal, scores.iter().map(|s| s.as_ref().and_then(|s| s.stat(signal)))));
        }
    }
    Ok(Table {
        title: "Offline replay on held-out flights".to_owned(),
        note: format!(
            "Segment-level RMSE (mean ± std over {} s segments, deg) of the exported cascades run by snn-infer over the test split: estimates against the flights' Madgwick labels, offsets against their PID labels (controller fed the estimator's outputs).",
            segments.steps as f32 * dt
        ),
        columns: kinds.iter().map(|(name, _)| name.to_string()).collect(),
        rows,
    })
}

/// Estimation on real logs against their onboard Madgwick, per log.
pub fn real_log_table(
    estimators: &[(&str, &Deployed)],
    logs: &[(String, FlightLog)],
    stack: &StackConfig,
    segments: Segments,
) -> Result<Table> {
    let dt = stack.sample_period_s();
    let mut rows = Vec::new();
    for (name, log) in logs {
        let mut scores = Vec::new();
        for (_, deployed) in estimators {
            let mut s = Scores::default();
            s.score(&Signal::ESTIMATION, &run_offline(deployed, log, dt)?, log, stack, segments);
            scores.push(s);
        }
        for signal in Signal::ESTIMATION {
            rows.push(TableRow::new(name, signal, scores.iter().map(|s| s.stat(signal))));
        }
    }
    Ok(Table {
        title: "Real flight logs".to_owned(),
        note: "Estimators of the exported cascades over the imported AirPulse logs, against the onboard Madgwick filter (segment-level RMSE, deg).".to_owned(),
        columns: estimators.iter().map(|(name, _)| name.to_string()).collect(),
        rows,
    })
}

/// Who flies a closed-loop flight.
#[derive(Debug, Clone, Copy)]
pub enum Flyer<'a> {
    /// Madgwick + RLS + PID.
    Baseline,
    /// An exported cascade.
    Network(&'a Deployed),
}

struct RecordingEstimator<'r> {
    inner: &'r mut dyn Estimator,
    attitude_deg: Vec<[f32; 3]>,
}

impl Estimator for RecordingEstimator<'_> {
    fn estimate(&mut self, imu: &ImuSample) -> Estimate {
        let estimate = self.inner.estimate(imu);
        self.attitude_deg.push(estimate.attitude_deg);
        estimate
    }
}

struct RecordingController<'r> {
    inner: &'r mut dyn Controller,
    commands: Vec<Command>,
}

impl Controller for RecordingController<'_> {
    fn command(&mut self, estimate: &Estimate, imu: &ImuSample, references: &References) -> Command {
        let command = self.inner.command(estimate, imu, references);
        self.commands.push(command);
        command
    }
}

/// A closed-loop flight: the flown log labelled by the baseline replayed over its IMU (the
/// shadow Madgwick and PID), what the flyer estimated and commanded, and the pulses applied.
#[derive(Debug, Clone)]
pub struct Flown {
    pub labelled: FlightLog,
    pub outputs: Outputs,
    /// Applied pulses, µs, per row.
    pub pulses_us: [Vec<f32>; 2],
    /// Rows with the wings flapping.
    pub flying: Vec<bool>,
}

impl Flown {
    /// Flying rows at which a servo sits at a pulse limit.
    pub fn saturated_steps(&self, stack: &StackConfig) -> usize {
        let s = &stack.servos;
        let at_limit =
            |us: f32, servo: &snn_infer::pwm::ServoConfig| us <= servo.min_us + 0.5 || us >= servo.max_us - 0.5;
        (0..self.flying.len())
            .filter(|&k| {
                self.flying[k] && (at_limit(self.pulses_us[0][k], &s.left) || at_limit(self.pulses_us[1][k], &s.right))
            })
            .count()
    }
}

impl Flown {
    /// Wingbeats per second of the left servo's pulses over the flying rows: upward
    /// crossings of their mean, with a hysteresis of a quarter of their standard deviation
    /// so that jitter does not count. What a CPG-agnostic controller actually flaps at.
    pub fn flapping_hz(&self, sample_period_s: f32) -> Option<f32> {
        let pulses: Vec<f32> =
            self.pulses_us[0].iter().zip(&self.flying).filter(|(_, f)| **f).map(|(p, _)| *p).collect();
        if pulses.len() < 2 {
            return None;
        }
        let n = pulses.len() as f32;
        let mean = pulses.iter().sum::<f32>() / n;
        let std = (pulses.iter().map(|p| (p - mean).powi(2)).sum::<f32>() / n).sqrt();
        let band = 0.25 * std;
        let (mut below, mut beats) = (false, 0usize);
        for p in &pulses {
            if *p < mean - band {
                below = true;
            } else if *p > mean + band && below {
                below = false;
                beats += 1;
            }
        }
        Some(beats as f32 / (n * sample_period_s))
    }
}

/// Flies `entry` closed loop in the simulator.
pub fn fly(config: &ResolvedConfig, entry: &FlightEntry, flyer: Flyer) -> Result<Flown> {
    let stack = flight_stack(config, entry);
    let (mut estimator, mut controller): (Box<dyn Estimator + '_>, Box<dyn Controller + '_>) = match flyer {
        Flyer::Baseline => {
            (Box::new(stack.attitude_estimator([0.0; 3])), Box::new(stack.baseline_controller([0.0; 3])))
        }
        Flyer::Network(deployed) => deployed.onboard(stack.sample_period_s())?,
    };
    let mut estimator = RecordingEstimator { inner: estimator.as_mut(), attitude_deg: Vec::new() };
    let mut controller = RecordingController { inner: controller.as_mut(), commands: Vec::new() };
    let flown = fly_entry(config, entry, &mut estimator, &mut controller);
    let column = |c: Column| flown.get(c).expect("the harness logs it").to_vec();
    let pulses_us = [column(Column::PwmLeft), column(Column::PwmRight)];
    let flying = column(Column::CpgAmplitude).iter().map(|a| *a > 0.0).collect();
    let labelled = replay_stack(&flown, &stack, Start::Level)
        .map_err(|e| Error::key(Path::new("stack"), e.key, format!("must be {}", e.expected)))?;
    Ok(Flown {
        labelled,
        outputs: Outputs { attitude_deg: estimator.attitude_deg, commands: controller.commands },
        pulses_us,
        flying,
    })
}

/// The first demonstration scenario that flies exactly `channels`.
fn demonstration(config: &ResolvedConfig, channels: Channels) -> Result<&ScenarioConfig> {
    config.dataset.demonstrations.iter().find(|s| s.channels == channels).ok_or_else(|| {
        Error::file(
            Path::new("datagen config"),
            format!("closed-loop evaluation needs a demonstration scenario with channels = {channels:?}"),
        )
    })
}

/// `count` evaluation flights of `scenario` at `frequency_hz`, seeded from `seed`.
pub fn entries(scenario: &str, count: usize, duration_s: f32, frequency_hz: f32, seed: u64) -> Vec<FlightEntry> {
    (0..count)
        .map(|i| FlightEntry {
            file: String::new(),
            group: Group::Demonstration,
            scenario: scenario.to_owned(),
            split: Split::Test,
            duration_s,
            frequency_hz: [frequency_hz; 2],
            // TOML integers are signed 64-bit.
            seed: (seed ^ (i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15)) >> 1,
        })
        .collect()
}

/// Tracking and saturation of a set of closed-loop flights of one flyer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClosedLoop {
    pub flyer: String,
    pub tracking: Option<Stat>,
    /// Flying steps with a servo at its limit, and all flying steps.
    pub saturated_steps: usize,
    pub flying_steps: usize,
    /// Mean wingbeat frequency of the pulses over the flights, Hz.
    pub flapping_hz: Option<f32>,
}

/// The closed-loop results of one instance (pitch or yaw) for the baseline and networks,
/// plus the first flight of each flyer (for the plots).
#[derive(Debug, Clone)]
pub struct ClosedLoopRun {
    pub results: Vec<ClosedLoop>,
    /// Table-1 scores of each network flyer (estimation, offset, tracking).
    pub scores: Vec<Scores>,
    pub first_flights: Vec<(String, Flown)>,
}

/// Flies `entries` with the baseline and with each network; scores tracking of `tracked`
/// and, for the networks, the instance's Table-1 signals against the shadow baseline.
pub fn closed_loop(
    config: &ResolvedConfig,
    entries: &[FlightEntry],
    networks: &[(&str, &Deployed)],
    tracked: Signal,
    instance: &[Signal],
    segments: Segments,
) -> Result<ClosedLoopRun> {
    let flyers: Vec<(&str, Flyer)> = std::iter::once(("baseline PID", Flyer::Baseline))
        .chain(networks.iter().map(|(name, d)| (*name, Flyer::Network(d))))
        .collect();
    let mut run = ClosedLoopRun { results: Vec::new(), scores: Vec::new(), first_flights: Vec::new() };
    for (name, flyer) in flyers {
        let mut scores = Scores::default();
        let (mut saturated, mut flying) = (0, 0);
        let mut frequencies = Vec::new();
        for (i, entry) in entries.iter().enumerate() {
            let flown = fly(config, entry, flyer)?;
            let stack = flight_stack(config, entry);
            scores.score(&[tracked], &flown.outputs, &flown.labelled, &stack, segments);
            if matches!(flyer, Flyer::Network(_)) {
                scores.score(instance, &flown.outputs, &flown.labelled, &stack, segments);
            }
            saturated += flown.saturated_steps(&stack);
            frequencies.extend(flown.flapping_hz(stack.sample_period_s()));
            flying += flown.flying.iter().filter(|f| **f).count();
            if i == 0 {
                run.first_flights.push((name.to_owned(), flown));
            }
        }
        run.results.push(ClosedLoop {
            flyer: name.to_owned(),
            tracking: scores.stat(tracked),
            saturated_steps: saturated,
            flying_steps: flying,
            flapping_hz: (!frequencies.is_empty()).then(|| frequencies.iter().sum::<f32>() / frequencies.len() as f32),
        });
        if matches!(flyer, Flyer::Network(_)) {
            run.scores.push(scores);
        }
    }
    Ok(run)
}

/// The pitch and yaw instances closed loop: Table 1 in the paper's free-flight setting and
/// the tracking/saturation comparison with the baseline.
#[derive(Debug, Clone)]
pub struct ClosedLoopEvaluation {
    pub table: Table,
    pub pitch: ClosedLoopRun,
    pub yaw: Option<ClosedLoopRun>,
}

/// Flies the demonstration reference profiles (pitch steps, yaw steps) with the baseline
/// and every kind's instances.
pub fn closed_loop_evaluation(
    config: &ResolvedConfig,
    evaluation: &EvaluationConfig,
    kinds: &[(&str, Instances)],
    segments: Segments,
) -> Result<ClosedLoopEvaluation> {
    let nominal = config.dataset.frequency.nominal_hz;
    let mut table_rows = Vec::new();
    let mut runs = Vec::new();
    for (group, yaw) in [("Pitch-offset", false), ("Yaw-offset", true)] {
        let channels = if yaw { Channels::Yaw } else { Channels::Pitch };
        let networks: Vec<(&str, &Deployed)> = kinds
            .iter()
            .filter_map(|(name, i)| if yaw { i.yaw.map(|d| (*name, d)) } else { Some((*name, i.pitch)) })
            .collect();
        if networks.is_empty() {
            runs.push(None);
            continue;
        }
        let scenario = demonstration(config, channels)?;
        let flights =
            entries(&scenario.name, evaluation.flights, evaluation.flight_s, nominal, evaluation.seed + yaw as u64);
        let tracked = if yaw { Signal::YawTracking } else { Signal::PitchTracking };
        let signals = instance_signals(yaw);
        let run = closed_loop(config, &flights, &networks, tracked, &signals, segments)?;
        let order: Vec<Signal> = Signal::ESTIMATION.into_iter().chain([tracked, signals[4]]).collect();
        for signal in order {
            table_rows.push(TableRow::new(
                group,
                signal,
                kinds.iter().map(|(name, _)| {
                    networks.iter().position(|(n, _)| n == name).and_then(|i| run.scores[i].stat(signal))
                }),
            ));
        }
        runs.push(Some(run));
    }
    let mut runs = runs.into_iter();
    let pitch = runs.next().flatten().ok_or_else(|| Error::file(Path::new("pipeline"), "no pitch-offset cascade"))?;
    Ok(ClosedLoopEvaluation {
        table: Table {
            title: "Closed loop in the simulator (the paper's Table 1 setting)".to_owned(),
            note: format!(
                "The exported cascades fly the demonstration reference profiles ({} flights of {} s each) through snn-infer; estimates are scored against the baseline Madgwick replayed over the same IMU, offsets against the baseline PID replayed on the same inputs, tracking (RLS pitch / yaw of that Madgwick) against the reference. Segment-level RMSE, mean ± std, deg.",
                evaluation.flights, evaluation.flight_s
            ),
            columns: kinds.iter().map(|(name, _)| name.to_string()).collect(),
            rows: table_rows,
        },
        pitch,
        yaw: runs.next().flatten(),
    })
}

/// Yaw over hovers: how far the flyer's own yaw estimate drifted from the truth, and how far
/// the heading itself turned while the yaw loop held its reference — means over the hovers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HoverDrift {
    pub flyer: String,
    /// Mean |estimated − true| yaw change from take-off to the end, deg.
    pub estimate_drift_deg: f32,
    /// Mean |true heading change| from take-off to the end, deg.
    pub heading_change_deg: f32,
}

/// `flights` hovers at yaw reference 0 of `hover_s`, flown by the baseline and the yaw
/// instances.
pub fn hover(
    config: &ResolvedConfig,
    evaluation: &EvaluationConfig,
    networks: &[(&str, &Deployed)],
) -> Result<Vec<HoverDrift>> {
    let mut config = config.clone();
    let scenario = ScenarioConfig {
        name: "hover".to_owned(),
        weight: 1.0,
        channels: Channels::Yaw,
        references: ReferenceShape::Steps,
        pitch_range_deg: [0.0, 0.0],
        yaw_range_deg: [0.0, 0.0],
        reference_period_s: [1e6, 1e6],
        offset_noise_deg: 0.0,
        offset_noise_time_s: 1.0,
        command_delay_s: [0.0, 0.0],
        kick_dps: 0.0,
        kick_interval_s: [1.0, 1.0],
    };
    config.dataset.demonstrations.push(scenario);
    let parked_s = config.dataset.parked_s;
    let duration_s = parked_s + evaluation.hover_s;
    let hovers =
        entries("hover", evaluation.flights, duration_s, config.dataset.frequency.nominal_hz, evaluation.seed + 7);
    let takeoff = (parked_s / config.stack.sample_period_s()).round() as usize;
    // Unwrapped change of an angle from take-off to the end (a drift may pass ±180°).
    let change = |angle: &[f32]| angle[takeoff..].windows(2).map(|w| wrap_deg(w[1] - w[0])).sum::<f32>();
    let flyers =
        std::iter::once(("baseline PID", Flyer::Baseline)).chain(networks.iter().map(|(n, d)| (*n, Flyer::Network(d))));
    flyers
        .map(|(name, flyer)| {
            let (mut drift, mut heading) = (0.0, 0.0);
            for entry in &hovers {
                let flown = fly(&config, entry, flyer)?;
                let truth = change(flown.labelled.get(Column::TrueYaw).expect("simulated flights have ground truth"));
                let estimate: Vec<f32> = flown.outputs.attitude_deg.iter().map(|a| a[2]).collect();
                drift += (change(&estimate) - truth).abs();
                heading += truth.abs();
            }
            let n = hovers.len() as f32;
            Ok(HoverDrift { flyer: name.to_owned(), estimate_drift_deg: drift / n, heading_change_deg: heading / n })
        })
        .collect()
}

/// The generalisation sweep: pitch tracking at each flapping frequency.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepPoint {
    pub frequency_hz: f32,
    pub results: Vec<ClosedLoop>,
}

/// CPG-aware vs CPG-agnostic (and the baseline) flying the pitch demonstration profile at
/// each frequency of the sweep, the robot's CPG and RLS clock at that frequency.
pub fn frequency_sweep(
    config: &ResolvedConfig,
    evaluation: &EvaluationConfig,
    networks: &[(&str, &Deployed)],
    segments: Segments,
) -> Result<Vec<SweepPoint>> {
    let scenario = demonstration(config, Channels::Pitch)?;
    evaluation
        .sweep_hz
        .iter()
        .map(|&f| {
            let flights = entries(&scenario.name, evaluation.flights, evaluation.flight_s, f, evaluation.seed + 11);
            let run = closed_loop(config, &flights, networks, Signal::PitchTracking, &[], segments)?;
            Ok(SweepPoint { frequency_hz: f, results: run.results })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_rmse_by_hand() {
        // From row 1 in threes: [3, 4, NaN] → √12.5 (two of three scored), [NaN, NaN, 1] →
        // one of three, dropped; [2, 2] → 2.
        let errors = [9.0, 3.0, 4.0, f32::NAN, f32::NAN, f32::NAN, 1.0, 2.0, 2.0];
        let rmse = segment_rmse(&errors, 1, 3);
        assert_eq!(rmse.len(), 2);
        assert!((rmse[0] - 12.5_f64.sqrt()).abs() < 1e-12);
        assert!((rmse[1] - 2.0).abs() < 1e-12);
        let stat = Stat::of(&[1.0, 3.0]).unwrap();
        assert_eq!((stat.mean, stat.std, stat.segments), (2.0, 1.0, 2));
        assert!(Stat::of(&[]).is_none());
    }

    #[test]
    fn flapping_frequency_of_jittery_pulses() {
        // 3 Hz strokes with ±10 µs jitter for 10 s at 100 Hz, after 1 s parked.
        let dt = 0.01;
        let (mut left, mut flying) = (Vec::new(), Vec::new());
        for k in 0..1100 {
            let t = k as f32 * dt;
            let jitter = if k % 2 == 0 { 10.0 } else { -10.0 };
            left.push(if t < 1.0 {
                1500.0
            } else {
                1500.0 + 300.0 * (2.0 * std::f32::consts::PI * 3.0 * t).sin() + jitter
            });
            flying.push(t >= 1.0);
        }
        let flown = Flown {
            labelled: FlightLog::new(Vec::new()),
            outputs: Outputs::default(),
            pulses_us: [left.clone(), left],
            flying,
        };
        let hz = flown.flapping_hz(dt).unwrap();
        assert!((hz - 3.0).abs() < 0.11, "{hz}");
    }
}
