//! Undoing the logger's gyro wrap.
//!
//! The AirPulse logger stores gyro rates as int16/100, so a logged rate `w` stands for
//! `w + k·655.36` for some integer `k`, while the onboard filter saw the true rate (the
//! x-rate reaches ≈ 1250 °/s in wingbeats). Per sample we pick the `k` (per axis, within the
//! sensor's range) for which one Madgwick step from the replayed attitude lands closest to
//! the attitude the robot logged; the choice is clear-cut (the runner-up is typically
//! degrees worse). Across a gap the filter is re-anchored to the logged attitude and the
//! gap row takes, per axis, the candidate nearest to the next sample's rate.

use snn_infer::angle::wrap_deg;
use snn_infer::stack::StackConfig;

use crate::log::{Column, FlightLog};
use crate::mapping::GyroWrap;

/// What the unwrapping changed, and how well the chosen rates explain the logged attitude.
#[derive(Debug, Clone, PartialEq)]
pub struct UnwrapReport {
    /// Samples with at least one axis moved by a multiple of the wrap period.
    pub corrected_samples: usize,
    pub corrected_per_axis: [usize; 3],
    /// Median and 99th percentile over samples of the one-step attitude residual
    /// Σ|Δangle| (degrees) with the chosen rates.
    pub median_residual_deg: f32,
    pub p99_residual_deg: f32,
}

/// Replaces the log's gyro columns with unwrapped rates. The log must hold the onboard
/// attitude (the mapping checks that).
pub fn unwrap_gyro(log: &mut FlightLog, stack: &StackConfig, wrap: &GyroWrap) -> UnwrapReport {
    let attitude = log.vectors(Column::ATTITUDE).expect("mapping checked the attitude columns");
    let mut gyro = log.vectors(Column::GYRO).expect("gyro is required");
    let acc = log.vectors(Column::ACC).expect("accelerometer is required");
    let gaps = log.gap_steps();
    let period = wrap.period_dps as f32;
    let candidates = |value: f32| -> Vec<f32> {
        // Fewest turns first, so that ties keep the smaller correction.
        let max_turns = ((wrap.sensor_range_dps as f32 + value.abs()) / period).ceil() as i32;
        let mut turns: Vec<i32> = (-max_turns..=max_turns).collect();
        turns.sort_by_key(|k| k.abs());
        turns
            .into_iter()
            .map(|k| value + k as f32 * period)
            .filter(|v| f64::from(v.abs()) <= wrap.sensor_range_dps)
            .collect()
    };

    let mut estimator = stack.attitude_estimator(attitude[0]);
    let mut residuals = Vec::with_capacity(log.len());
    let mut gap_rows = Vec::new();
    for k in 1..log.len() {
        if gaps[k] > 0 {
            estimator.reanchor(attitude[k]);
            gap_rows.push(k);
            continue;
        }
        let per_axis = gyro[k].map(candidates);
        let mut best: Option<(f32, [f32; 3], snn_infer::stack::AttitudeEstimator)> = None;
        for &x in &per_axis[0] {
            for &y in &per_axis[1] {
                for &z in &per_axis[2] {
                    let mut trial = estimator;
                    let estimate = trial.update([x, y, z], acc[k]);
                    let residual: f32 = (0..3).map(|i| wrap_deg(estimate[i] - attitude[k][i]).abs()).sum();
                    if best.as_ref().is_none_or(|(r, _, _)| residual < *r) {
                        best = Some((residual, [x, y, z], trial));
                    }
                }
            }
        }
        let (residual, rates, next) = best.expect("the logged value itself is always a candidate");
        residuals.push(residual);
        gyro[k] = rates;
        estimator = next;
    }
    for &k in &gap_rows {
        let neighbour = if k + 1 < log.len() && gaps[k + 1] == 0 { gyro[k + 1] } else { gyro[k - 1] };
        for axis in 0..3 {
            let nearest = candidates(gyro[k][axis])
                .into_iter()
                .min_by(|a, b| (a - neighbour[axis]).abs().total_cmp(&(b - neighbour[axis]).abs()));
            gyro[k][axis] = nearest.unwrap_or(gyro[k][axis]);
        }
    }

    let original = log.vectors(Column::GYRO).expect("gyro is required");
    let mut corrected_per_axis = [0; 3];
    let mut corrected_samples = 0;
    for (before, after) in original.iter().zip(&gyro) {
        let moved: Vec<bool> = (0..3).map(|i| before[i] != after[i]).collect();
        for (count, m) in corrected_per_axis.iter_mut().zip(&moved) {
            *count += usize::from(*m);
        }
        corrected_samples += usize::from(moved.contains(&true));
    }
    for (i, column) in Column::GYRO.into_iter().enumerate() {
        log.set(column, gyro.iter().map(|g| g[i]).collect());
    }
    residuals.sort_by(f32::total_cmp);
    let quantile =
        |q: f32| residuals.get(((residuals.len() as f32 - 1.0) * q).round() as usize).copied().unwrap_or(0.0);
    UnwrapReport {
        corrected_samples,
        corrected_per_axis,
        median_residual_deg: quantile(0.5),
        p99_residual_deg: quantile(0.99),
    }
}
