//! The flapping-frequency generalisation sweep: pitch tracking with the robot's CPG and
//! RLS clock at frequencies outside training.

use datagen::dataset::ResolvedConfig;
use datagen::scenario::Channels;
use serde::{Deserialize, Serialize};

use super::EvaluationConfig;
use super::closed_loop::{ClosedLoop, closed_loop, demonstration, entries};
use super::metrics::{Segments, Signal};
use crate::deployment::Deployed;
use crate::error::Result;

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
