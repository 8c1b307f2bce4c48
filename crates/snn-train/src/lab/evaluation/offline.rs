//! Offline replay: the exported cascades run open loop over recorded flights — held-out
//! synthetic ones (Table 1 offline) and real logs (estimation against their onboard
//! Madgwick).

use datagen::log::{Column, FlightLog};
use snn_infer::channel::Channel;
use snn_infer::stack::StackConfig;

use super::metrics::{Measure, Outputs, Scores, Segments, Signal};
use super::tables::{Instances, Table, TableRow, instance_signals};
use crate::deployment::Deployed;
use crate::error::Result;

/// The onboard cascade of `deployed` run over a recorded log (open loop: its pulses go
/// nowhere).
pub fn run_offline(deployed: &Deployed, log: &FlightLog) -> Result<Outputs> {
    let mut cascade = deployed.cascade()?;
    let decisions: Vec<_> = (0..log.len()).map(|k| cascade.step(&log.imu(k), &log.references(k)).decision).collect();
    Ok(Outputs::from_decisions(&decisions))
}

/// Table 1 offline: each instance over the held-out flights that fly its channel.
pub fn offline_table(
    kinds: &[(&str, Instances)],
    flights: &[(String, FlightLog)],
    stack: &StackConfig,
    segments: Segments,
) -> Result<Table> {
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
                let outputs = run_offline(deployed, log)?;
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
            segments.steps as f32 * stack.sample_period_s()
        ),
        columns: kinds.iter().map(|(name, _)| name.to_string()).collect(),
        measure: Measure::Rmse,
        rows,
    })
}

/// Estimation on real logs against their onboard Madgwick, per log, and the offsets where a
/// log has them (against its onboard PID; only a cascade whose controller drives that offset
/// is scored on it), each segment reduced to `measure`. Each log names its cascade per column
/// (`None`: an empty cell, e.g. no network of that column was held out from it).
pub fn real_log_table(
    columns: &[String],
    logs: &[(String, &FlightLog, Vec<Option<&Deployed>>)],
    stack: &StackConfig,
    segments: Segments,
    measure: Measure,
) -> Result<Table> {
    let all: Vec<Signal> = Signal::ESTIMATION.into_iter().chain([Signal::PitchOffset, Signal::YawOffset]).collect();
    let mut rows = Vec::new();
    for (name, log, cascades) in logs {
        let mut scores = Vec::new();
        for deployed in cascades {
            scores.push(match deployed {
                Some(deployed) => {
                    let mut s = Scores::of(measure);
                    s.score(&scored_signals(deployed)?, &run_offline(deployed, log)?, log, stack, segments);
                    Some(s)
                }
                None => None,
            });
        }
        for &signal in &all {
            let cells: Vec<_> = scores.iter().map(|s| s.as_ref().and_then(|s| s.stat(signal))).collect();
            if cells.iter().any(Option::is_some) {
                rows.push(TableRow::new(name, signal, cells.into_iter()));
            }
        }
    }
    let seconds = segments.steps as f32 * stack.sample_period_s();
    let (title, what) = match measure {
        Measure::Rmse => ("Real flight logs", format!("segment-level RMSE over {seconds} s segments, deg")),
        Measure::MeanError => (
            "Real flight logs: mean error",
            format!(
                "signed mean of estimate − onboard value over each {seconds} s segment, mean ± std over segments, deg: the part of the RMSE that is a bias"
            ),
        ),
    };
    Ok(Table {
        title: title.to_owned(),
        note: format!(
            "Exported cascades run by snn-infer over recorded logs: estimates against the onboard Madgwick filter, offsets against the onboard PID where the log has them ({what})."
        ),
        columns: columns.to_vec(),
        measure,
        rows,
    })
}

/// Estimation, and the offsets the cascade's controller drives.
fn scored_signals(deployed: &Deployed) -> Result<Vec<Signal>> {
    let artifact = deployed.artifact()?;
    let drives = |channel: Channel| artifact.controller().is_some_and(|c| c.output_channels().contains(&channel));
    let mut signals = Signal::ESTIMATION.to_vec();
    for (signal, channel) in [(Signal::PitchOffset, Channel::OffsetPitch), (Signal::YawOffset, Channel::OffsetYaw)] {
        if drives(channel) {
            signals.push(signal);
        }
    }
    Ok(signals)
}
