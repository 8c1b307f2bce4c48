//! Offline replay: the exported cascades run open loop over recorded flights — held-out
//! synthetic ones (Table 1 offline) and real logs (estimation against their onboard
//! Madgwick).

use datagen::log::{Column, FlightLog};
use snn_infer::stack::StackConfig;

use super::metrics::{Outputs, Scores, Segments, Signal};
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
    let mut rows = Vec::new();
    for (name, log) in logs {
        let mut scores = Vec::new();
        for (_, deployed) in estimators {
            let mut s = Scores::default();
            s.score(&Signal::ESTIMATION, &run_offline(deployed, log)?, log, stack, segments);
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
