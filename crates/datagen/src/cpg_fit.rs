//! Recovering the CPG phase (and calibrating the servo mapping) from logged pulses.
//!
//! An offset-CPG log records each servo's pulse `center + us_per_deg·n`, with
//! `n = round(A·sin φ + o + trim)` whole degrees, but not the phase φ. The CPG advances φ
//! by `2π·f·dt` per step with occasional one-tick slips, so we track it: each segment of
//! flapping starts from the phase that best explains its first rows, then every step
//! chooses the advance (a normal tick, a slip of half, one or no tick) and a small
//! correction that best explain the next few rows. Amplitude and trims are refitted by
//! least squares on the tracked phase, and the two alternate a few times. Parked rows (both
//! servos at their centers, the most frequent pulse) have amplitude 0.

use std::collections::HashMap;
use std::f32::consts::PI;

use snn_infer::angle::wrap_phase_rad;
use snn_infer::stack::StackConfig;

use crate::log::{Column, FlightLog};

/// The fitted calibration and how well it reproduces the logged pulses.
#[derive(Debug, Clone, PartialEq)]
pub struct CpgFit {
    pub amplitude_deg: f32,
    /// Parked pulses, µs, left and right.
    pub center_us: [f32; 2],
    pub trim_deg: [f32; 2],
    pub flapping_rows: usize,
    /// Share of flapping rows where both predicted pulses equal the logged ones exactly,
    /// and where both are within one stroke step.
    pub exact_fraction: f32,
    pub within_one_step_fraction: f32,
    pub pulse_rmse_us: f32,
}

const LOOKAHEAD_ROWS: usize = 6;
const FIT_ROUNDS: usize = 3;

struct Observations {
    /// Stroke steps of each wing (pulse offset from center / µs per step), degrees.
    steps: [Vec<f32>; 2],
    /// Offsets of each wing, degrees.
    offsets: [Vec<f32>; 2],
    flapping: Vec<bool>,
    /// Phase advance to each row (one tick, more across gaps).
    advance: Vec<f32>,
    resolution_deg: f32,
}

impl Observations {
    fn predicted(&self, wing: usize, k: usize, phase: f32, amplitude: f32, trim: f32) -> f32 {
        let angle = amplitude * phase.sin() + self.offsets[wing][k] + trim;
        if self.resolution_deg > 0.0 { (angle / self.resolution_deg).round() * self.resolution_deg } else { angle }
    }

    /// Mismatch of the next rows if row `k` is at `phase`.
    fn cost(&self, k: usize, phase: f32, amplitude: f32, trims: [f32; 2]) -> f32 {
        let mut cost = 0.0;
        let mut phase = phase;
        for i in k..(k + LOOKAHEAD_ROWS).min(self.flapping.len()) {
            if i > k {
                phase += self.advance[i];
            }
            if !self.flapping[i] {
                break;
            }
            for (wing, &trim) in trims.iter().enumerate() {
                cost += (self.predicted(wing, i, phase, amplitude, trim) - self.steps[wing][i]).abs();
            }
        }
        cost
    }

    fn track(&self, amplitude: f32, trims: [f32; 2]) -> Vec<f32> {
        let n = self.flapping.len();
        let mut phase = Vec::with_capacity(n);
        let mut current = 0.0_f32;
        for k in 0..n {
            if k > 0 {
                current += self.advance[k];
            }
            if self.flapping[k] {
                let segment_start = k == 0 || !self.flapping[k - 1];
                if segment_start {
                    current = (0..720)
                        .map(|i| i as f32 * PI / 360.0)
                        .min_by(|a, b| {
                            self.cost(k, *a, amplitude, trims).total_cmp(&self.cost(k, *b, amplitude, trims))
                        })
                        .unwrap_or(0.0);
                } else {
                    let tick = self.advance[k];
                    let base = current - tick;
                    let mut best = (f32::INFINITY, current);
                    for (ticks, penalty) in [(1.0, 0.0), (0.5, 0.5), (1.5, 0.5), (0.0, 0.5), (2.0, 0.5)] {
                        for correction in [-0.03, -0.02, -0.01, 0.0, 0.01, 0.02, 0.03] {
                            let candidate = base + ticks * tick + correction;
                            let cost =
                                self.cost(k, candidate, amplitude, trims) + penalty + 20.0 * f32::abs(correction);
                            if cost < best.0 {
                                best = (cost, candidate);
                            }
                        }
                    }
                    current = best.1;
                }
            }
            current = wrap_phase_rad(current);
            phase.push(current);
        }
        phase
    }

    /// Least-squares amplitude and trims for a phase track.
    fn fit(&self, phase: &[f32]) -> Option<(f32, [f32; 2])> {
        // Unknowns [A, trim_L, trim_R]; rows [sin φ, 1, 0] (left) and [sin φ, 0, 1] (right).
        let mut normal = [[0.0_f64; 3]; 3];
        let mut rhs = [0.0_f64; 3];
        for k in (0..phase.len()).filter(|&k| self.flapping[k]) {
            let s = f64::from(phase[k].sin());
            for wing in 0..2 {
                let row = [s, f64::from(u8::from(wing == 0)), f64::from(u8::from(wing == 1))];
                let target = f64::from(self.steps[wing][k] - self.offsets[wing][k]);
                for i in 0..3 {
                    rhs[i] += row[i] * target;
                    for j in 0..3 {
                        normal[i][j] += row[i] * row[j];
                    }
                }
            }
        }
        let solution = solve3(normal, rhs)?;
        Some((solution[0] as f32, [solution[1] as f32, solution[2] as f32]))
    }
}

fn solve3(a: [[f64; 3]; 3], b: [f64; 3]) -> Option<[f64; 3]> {
    let det = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(a);
    if d.abs() < 1e-9 {
        return None;
    }
    let mut x = [0.0; 3];
    for (i, xi) in x.iter_mut().enumerate() {
        let mut m = a;
        for r in 0..3 {
            m[r][i] = b[r];
        }
        *xi = det(m) / d;
    }
    Some(x)
}

fn mode(values: &[f32]) -> f32 {
    let mut counts: HashMap<u32, usize> = HashMap::new();
    for v in values {
        *counts.entry(v.to_bits()).or_default() += 1;
    }
    counts
        .into_iter()
        .max_by_key(|&(bits, count)| (count, std::cmp::Reverse(bits)))
        .map_or(0.0, |(bits, _)| f32::from_bits(bits))
}

/// Adds `cpg_phase_rad` and `cpg_amplitude_deg` to an offset-CPG log with pulse columns;
/// `None` if it has no pulses or never flaps.
pub fn fit_cpg(log: &mut FlightLog, stack: &StackConfig) -> Option<CpgFit> {
    let pulses = [log.get(Column::PwmLeft)?.to_vec(), log.get(Column::PwmRight)?.to_vec()];
    let zeros = vec![0.0; log.len()];
    let pitch = log.get(Column::OffsetPitch).unwrap_or(&zeros);
    let yaw = log.get(Column::OffsetYaw).unwrap_or(&zeros);
    let servos = [stack.servos.left, stack.servos.right];
    let center_us = [mode(&pulses[0]), mode(&pulses[1])];
    let tick = 2.0 * PI * stack.cpg.frequency_hz * stack.sample_period_s();
    let gaps = log.gap_steps();
    let observations = Observations {
        steps: [0, 1].map(|w| pulses[w].iter().map(|p| (p - center_us[w]) / servos[w].us_per_deg).collect()),
        offsets: [
            pitch.iter().zip(yaw).map(|(p, y)| p + y).collect(),
            pitch.iter().zip(yaw).map(|(p, y)| p - y).collect(),
        ],
        flapping: (0..log.len()).map(|k| pulses[0][k] != center_us[0] || pulses[1][k] != center_us[1]).collect(),
        advance: gaps.iter().map(|&g| tick * (g + 1) as f32).collect(),
        resolution_deg: servos[0].stroke_step_deg,
    };
    let flapping_rows = observations.flapping.iter().filter(|f| **f).count();
    if flapping_rows == 0 {
        return None;
    }
    let mut amplitude = stack.cpg.amplitude_deg;
    let mut trims = [servos[0].trim_deg, servos[1].trim_deg];
    let mut phase = observations.track(amplitude, trims);
    for _ in 0..FIT_ROUNDS {
        if let Some((a, t)) = observations.fit(&phase) {
            (amplitude, trims) = (a, t);
        }
        phase = observations.track(amplitude, trims);
    }

    let (mut exact, mut within_one, mut squared) = (0usize, 0usize, 0.0_f64);
    let step = observations.resolution_deg.max(1.0);
    for k in (0..log.len()).filter(|&k| observations.flapping[k]) {
        let errors =
            [0, 1].map(|w| observations.predicted(w, k, phase[k], amplitude, trims[w]) - observations.steps[w][k]);
        exact += usize::from(errors.iter().all(|e| *e == 0.0));
        within_one += usize::from(errors.iter().all(|e| e.abs() <= step));
        for (w, e) in errors.iter().enumerate() {
            squared += f64::from(e * servos[w].us_per_deg).powi(2);
        }
    }
    let rows = flapping_rows as f32;
    log.set(Column::CpgPhase, phase);
    log.set(Column::CpgAmplitude, observations.flapping.iter().map(|&f| if f { amplitude } else { 0.0 }).collect());
    Some(CpgFit {
        amplitude_deg: amplitude,
        center_us,
        trim_deg: trims,
        flapping_rows,
        exact_fraction: exact as f32 / rows,
        within_one_step_fraction: within_one as f32 / rows,
        pulse_rmse_us: (squared / (2.0 * f64::from(rows))).sqrt() as f32,
    })
}
