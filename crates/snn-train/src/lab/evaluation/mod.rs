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
//!
//! By concern: [`metrics`] (what is scored and how: segment RMSEs, errors against the
//! labels), [`tables`] (the report's Table-1 shape), [`offline`] (the cascades replayed
//! over recorded flights), [`closed_loop`] (flights in the simulator, baseline against the
//! cascades), [`hover`] (a hover's yaw drift), [`sweep`] (flapping frequencies outside
//! training) and [`sensitivity`] (how far the outputs move under perturbations below the
//! sensor's resolution).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

pub mod closed_loop;
pub mod hover;
pub mod metrics;
pub mod offline;
pub mod sensitivity;
pub mod sweep;
pub mod tables;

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
