//! Closed loop in the simulator: the baseline stack and the exported cascades flying the
//! same planned flights, each flight labelled by the baseline replayed over its IMU, scored
//! for tracking, saturation and wingbeat frequency — and Table 1 in that setting.

use std::path::Path;

use datagen::dataset::{FlightEntry, Group, ResolvedConfig, Split, flight_stack, fly_entry};
use datagen::log::{Column, FlightLog};
use datagen::replay::{Start, replay_stack};
use datagen::scenario::{Channels, ScenarioConfig};
use serde::{Deserialize, Serialize};
use snn_infer::cascade::Cascade;
use snn_infer::stack::StackConfig;

use super::EvaluationConfig;
use super::metrics::{Measure, Outputs, Scores, Segments, Signal, Stat};
use super::tables::{Instances, Table, TableRow, instance_signals};
use crate::deployment::Deployed;
use crate::error::{Error, Result};

/// Who flies a closed-loop flight.
#[derive(Debug, Clone, Copy)]
pub enum Flyer<'a> {
    /// Madgwick + RLS + PID.
    Baseline,
    /// An exported cascade.
    Network(&'a Deployed),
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
    let record = match flyer {
        Flyer::Baseline => {
            let (estimator, controller) = (stack.attitude_estimator([0.0; 3]), stack.baseline_controller([0.0; 3]));
            fly_entry(config, entry, &mut Cascade::new(estimator, controller, &stack.onboard()))
        }
        Flyer::Network(deployed) => fly_entry(config, entry, &mut deployed.cascade()?),
    };
    let flown = &record.log;
    let column = |c: Column| flown.get(c).expect("the harness logs it").to_vec();
    let pulses_us = [column(Column::PwmLeft), column(Column::PwmRight)];
    let flying = column(Column::CpgAmplitude).iter().map(|a| *a > 0.0).collect();
    let labelled = replay_stack(flown, &stack, Start::Level)
        .map_err(|e| Error::key(Path::new("stack"), e.key, format!("must be {}", e.expected)))?;
    Ok(Flown { labelled, outputs: Outputs::from_decisions(&record.decisions), pulses_us, flying })
}

/// The first demonstration scenario that flies exactly `channels`.
pub(super) fn demonstration(config: &ResolvedConfig, channels: Channels) -> Result<&ScenarioConfig> {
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
            recorded: None,
        })
        .collect()
}

/// Tracking and saturation of a set of closed-loop flights of one flyer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClosedLoop {
    pub flyer: String,
    /// Tracking of the flyer's shadow Madgwick estimate (what the paper's robot can score).
    pub tracking: Option<Stat>,
    /// Tracking of the true heading against the yaw reference (`None` where the flights
    /// have no yaw reference).
    pub heading_tracking: Option<Stat>,
    /// The flyer's own yaw against the true heading (simulated flights).
    pub yaw_against_heading: Option<Stat>,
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
            let heading = [tracked, Signal::HeadingTracking, Signal::YawAgainstHeading];
            scores.score(&heading, &flown.outputs, &flown.labelled, &stack, segments);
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
            heading_tracking: scores.stat(Signal::HeadingTracking),
            yaw_against_heading: scores.stat(Signal::YawAgainstHeading),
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
        let offset = *signals.last().expect("instance signals end with the offset");
        let order: Vec<Signal> = Signal::ESTIMATION.into_iter().chain([tracked, offset]).collect();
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
            measure: Measure::Rmse,
            rows: table_rows,
        },
        pitch,
        yaw: runs.next().flatten(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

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
