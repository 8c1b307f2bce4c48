//! The wingbeat period of a flight, in rows: from the logged CPG phase when the log has one,
//! otherwise from the IMU (logs of other wing patterns, e.g. stroke-velocity modulation,
//! record no phase but their gyro still beats with the wings).

use crate::log::{Column, FlightLog};

/// Wingbeat frequencies searched in the IMU, Hz (the robot flaps at 2–4 Hz).
const IMU_SEARCH_HZ: [f64; 2] = [1.5, 6.0];
/// A lag's self-similarity counts as the wingbeat's from this fraction of the best one.
const PEAK_FRACTION: f64 = 0.9;

/// The wingbeat period in rows, or `None` when the log shows no wingbeat.
pub fn period_rows(log: &FlightLog) -> Option<usize> {
    match log.get(Column::CpgPhase) {
        Some(phase) => period_from_phase(log, phase).map(|p| (p.round() as usize).max(1)),
        None => period_from_imu(log).map(|(lag, _)| lag),
    }
}

/// The wingbeat period in rows, fractional: from the CPG phase, or the IMU's
/// self-similarity peak refined between rows (a parabola through the peak lag and its
/// neighbours) — for models that fold many beats onto one, where a whole-row period would
/// slip a fraction of a row per beat.
pub fn period_rows_fractional(log: &FlightLog) -> Option<f64> {
    match log.get(Column::CpgPhase) {
        Some(phase) => period_from_phase(log, phase),
        None => period_from_imu(log).map(|(_, refined)| refined),
    }
}

/// The wingbeat phase of every row, rad: the CPG phase when the log has one, otherwise a
/// phase running at the IMU's wingbeat frequency from the first row (its offset is
/// arbitrary: a fit of both a sine and a cosine does not need it). `None` without a wingbeat.
pub fn phase_rad(log: &FlightLog) -> Option<Vec<f32>> {
    if let Some(phase) = log.get(Column::CpgPhase) {
        return Some(phase.to_vec());
    }
    let period_s = period_rows_fractional(log)? * sample_period_s(log)?;
    let t0 = log.time_s().first().copied()?;
    let phase =
        |t: f64| snn_infer::angle::wrap_phase_rad((std::f64::consts::TAU * ((t - t0) / period_s).fract()) as f32);
    Some(log.time_s().iter().map(|&t| phase(t)).collect())
}

/// `values` less their wingbeat oscillation: at each row, a constant plus the first
/// `harmonics` harmonics of `phase_rad` fitted by least squares over the `window` rows
/// around it, and the fitted harmonics' value at the row subtracted. The window is centred
/// (the result trails nothing) and shifted inside the flight at its ends.
pub fn without_harmonics(values: &[f32], phase_rad: &[f32], window: usize, harmonics: usize) -> Vec<f32> {
    let n = values.len().min(phase_rad.len());
    let window = window.clamp(1, n.max(1));
    let terms = 1 + 2 * harmonics;
    // Per row: the regressors, 1 then each harmonic's cosine and sine.
    let regressors: Vec<Vec<f64>> = phase_rad[..n]
        .iter()
        .map(|&phase| {
            let mut row = vec![1.0];
            for h in 1..=harmonics {
                let (sin, cos) = (h as f64 * f64::from(phase)).sin_cos();
                row.extend([cos, sin]);
            }
            row
        })
        .collect();
    // The normal equations' window sums, slid row by row.
    let mut gram = vec![vec![0.0; terms]; terms];
    let mut moment = vec![0.0; terms];
    let add = |j: usize, sign: f64, gram: &mut [Vec<f64>], moment: &mut [f64]| {
        let x = &regressors[j];
        for a in 0..terms {
            moment[a] += sign * x[a] * f64::from(values[j]);
            for b in 0..terms {
                gram[a][b] += sign * x[a] * x[b];
            }
        }
    };
    for j in 0..window.min(n) {
        add(j, 1.0, &mut gram, &mut moment);
    }
    let mut start = 0;
    (0..n)
        .map(|k| {
            let wanted = k.saturating_sub(window / 2).min(n - window);
            while start < wanted {
                add(start, -1.0, &mut gram, &mut moment);
                add(start + window, 1.0, &mut gram, &mut moment);
                start += 1;
            }
            let x = &regressors[k];
            // A window without a wingbeat (parked wings: a constant phase) has nothing to fit.
            let oscillation = match solve(&gram, &moment) {
                Some(fit) => (1..terms).map(|a| fit[a] * x[a]).sum(),
                None => 0.0,
            };
            (f64::from(values[k]) - oscillation) as f32
        })
        .collect()
}

/// The solution of the symmetric system `a x = b` (Gaussian elimination with partial
/// pivoting), or `None` when `a` is singular to working precision. One small system per row
/// (7 × 7 at 3 harmonics): not worth a linear-algebra crate in the build.
fn solve(a: &[Vec<f64>], b: &[f64]) -> Option<Vec<f64>> {
    let n = b.len();
    let mut m: Vec<Vec<f64>> = a.iter().zip(b).map(|(row, &y)| row.iter().copied().chain([y]).collect()).collect();
    let scale = a.iter().map(|row| row.iter().fold(0.0_f64, |s, v| s.max(v.abs()))).fold(0.0, f64::max);
    for col in 0..n {
        let pivot = (col..n).max_by(|&i, &j| m[i][col].abs().total_cmp(&m[j][col].abs()))?;
        if m[pivot][col].abs() <= 1e-9 * scale {
            return None;
        }
        m.swap(col, pivot);
        let (upper, lower) = m.split_at_mut(col + 1);
        let pivot_row = &upper[col];
        for row in lower {
            let factor = row[col] / pivot_row[col];
            for (value, pivot_value) in row[col..].iter_mut().zip(&pivot_row[col..]) {
                *value -= factor * pivot_value;
            }
        }
    }
    let mut x = vec![0.0; n];
    for row in (0..n).rev() {
        let tail: f64 = (row + 1..n).map(|c| m[row][c] * x[c]).sum();
        x[row] = (m[row][n] - tail) / m[row][row];
    }
    Some(x)
}

/// `2π` over the mean CPG phase advance per row while flapping (contiguous rows only).
fn period_from_phase(log: &FlightLog, phase: &[f32]) -> Option<f64> {
    let amplitude = log.get(Column::CpgAmplitude);
    let gaps = log.gap_steps();
    let (mut advance, mut rows) = (0.0_f64, 0usize);
    for k in 1..log.len() {
        if gaps[k] == 0 && amplitude.is_none_or(|a| a[k] > 0.0 && a[k - 1] > 0.0) {
            advance += f64::from(snn_infer::angle::wrap_phase_rad(phase[k] - phase[k - 1]));
            rows += 1;
        }
    }
    let advance = advance / rows.max(1) as f64;
    (rows > 0 && advance > 0.0).then(|| std::f64::consts::TAU / advance)
}

/// The lag, within the wingbeat band, at which the three gyro axes together are most
/// self-similar: the peak of their summed autocorrelation over contiguous rows; and that
/// peak refined between rows.
fn period_from_imu(log: &FlightLog) -> Option<(usize, f64)> {
    let sample_period_s = sample_period_s(log)?;
    let shortest = (1.0 / (IMU_SEARCH_HZ[1] * sample_period_s)).floor().max(2.0) as usize;
    let longest = (1.0 / (IMU_SEARCH_HZ[0] * sample_period_s)).ceil() as usize;
    let gaps = log.gap_steps();
    let axes: Vec<Vec<f64>> = Column::GYRO
        .iter()
        .map(|&c| {
            let values = log.get(c)?;
            let mean = values.iter().map(|v| f64::from(*v)).sum::<f64>() / values.len().max(1) as f64;
            Some(values.iter().map(|v| f64::from(*v) - mean).collect())
        })
        .collect::<Option<_>>()?;
    // `run[k]`: contiguous rows before row k (a lag fits when it is at most that).
    let mut run = vec![0usize; log.len()];
    for k in 1..log.len() {
        run[k] = if gaps[k] == 0 { run[k - 1] + 1 } else { 0 };
    }
    let correlation = |lag: usize| -> f64 {
        let (mut sum, mut pairs) = (0.0, 0usize);
        for k in lag..log.len() {
            if run[k] >= lag {
                sum += axes.iter().map(|a| a[k] * a[k - lag]).sum::<f64>();
                pairs += 1;
            }
        }
        if pairs == 0 { f64::NEG_INFINITY } else { sum / pairs as f64 }
    };
    // A periodic signal is as self-similar at two periods as at one: take the shortest lag
    // whose peak comes close to the best.
    let correlations: Vec<f64> = (shortest - 1..=longest + 1).map(correlation).collect();
    let best = correlations[1..correlations.len() - 1].iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if best <= 0.0 {
        return None;
    }
    (1..correlations.len() - 1)
        .find(|&i| {
            let c = correlations[i];
            c >= PEAK_FRACTION * best && c >= correlations[i - 1] && c >= correlations[i + 1]
        })
        .map(|i| {
            let (before, peak, after) = (correlations[i - 1], correlations[i], correlations[i + 1]);
            let curvature = before - 2.0 * peak + after;
            let shift = if curvature < 0.0 { (0.5 * (before - after) / curvature).clamp(-0.5, 0.5) } else { 0.0 };
            (shortest - 1 + i, (shortest - 1 + i) as f64 + shift)
        })
}

/// The logging period: the median time per elapsed sample over the rows.
fn sample_period_s(log: &FlightLog) -> Option<f64> {
    let (time_s, gaps) = (log.time_s(), log.gap_steps());
    let mut periods: Vec<f64> =
        (1..log.len()).map(|k| (time_s[k] - time_s[k - 1]) / f64::from(gaps[k] + 1)).filter(|p| *p > 0.0).collect();
    if periods.is_empty() {
        return None;
    }
    periods.sort_by(f64::total_cmp);
    Some(periods[periods.len() / 2])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A log at 100 Hz whose gyro beats at `frequency_hz`, with a 5-row gap at row 100.
    fn beating(frequency_hz: f64, rows: usize) -> FlightLog {
        let dt = 0.01;
        let t: Vec<f64> = (0..rows).map(|k| (k + if k >= 100 { 5 } else { 0 }) as f64 * dt).collect();
        let wave = |k: usize, harmonic: f64| (std::f64::consts::TAU * harmonic * frequency_hz * t[k]).sin() as f32;
        let mut log = FlightLog::new(t.clone());
        let mut gaps = vec![0.0; rows];
        gaps[100] = 5.0;
        log.set(Column::GapSteps, gaps);
        log.set(Column::GyroX, (0..rows).map(|k| 30.0 * wave(k, 1.0)).collect());
        log.set(Column::GyroY, (0..rows).map(|k| 600.0 * wave(k, 1.0) + 150.0 * wave(k, 2.0) + 20.0).collect());
        log.set(Column::GyroZ, (0..rows).map(|k| 80.0 * wave(k, 3.0)).collect());
        for c in Column::ACC {
            log.set(c, vec![0.0; rows]);
        }
        log
    }

    #[test]
    fn the_imu_gives_the_wingbeat_period() {
        // 3.125 Hz → 32 rows; 2.5 Hz → 40 rows; the second and third harmonics do not fool it.
        assert_eq!(period_rows(&beating(3.125, 1000)), Some(32));
        assert_eq!(period_rows(&beating(2.5, 1000)), Some(40));
        // A pure sine is as self-similar at 64 rows as at 32: the period is the shorter.
        let mut pure = beating(3.125, 1000);
        let sine = pure.get(Column::GyroX).unwrap().to_vec();
        for c in Column::GYRO {
            pure.set(c, sine.clone());
        }
        assert_eq!(period_rows(&pure), Some(32));
    }

    #[test]
    fn the_cpg_phase_wins_over_the_imu() {
        let mut log = beating(3.125, 1000);
        let phase: Vec<f32> = log
            .time_s()
            .iter()
            .map(|t| snn_infer::angle::wrap_phase_rad((std::f64::consts::TAU * 4.0 * t) as f32))
            .collect();
        log.set(Column::CpgPhase, phase);
        assert_eq!(period_rows(&log), Some(25));
        assert!((period_rows_fractional(&log).unwrap() - 25.0).abs() < 1e-3);
    }

    #[test]
    fn the_fractional_period_lies_between_rows() {
        // 3.25 Hz at 100 Hz: 30.77 rows (the whole-row search says 31).
        let log = beating(3.25, 3000);
        assert_eq!(period_rows(&log), Some(31));
        let period = period_rows_fractional(&log).unwrap();
        assert!((period - 100.0 / 3.25).abs() < 0.05, "{period}");
    }

    #[test]
    fn removing_the_harmonics_leaves_the_slow_part() {
        // A mean that ramps 2 per second plus three harmonics of a 3.2 Hz beat, and its phase:
        // a label trailing by half a wingbeat would be 0.3 off.
        let (rows, dt, hz) = (3000, 0.01, 3.2);
        let phase: Vec<f32> = (0..rows)
            .map(|k| snn_infer::angle::wrap_phase_rad((std::f64::consts::TAU * hz * k as f64 * dt) as f32))
            .collect();
        let slow = |k: usize| 5.0 + 2.0 * k as f64 * dt;
        let values: Vec<f32> = (0..rows)
            .map(|k| {
                let p = f64::from(phase[k]);
                (slow(k) + 40.0 * (p + 0.3).sin() + 15.0 * (2.0 * p).cos() + 6.0 * (3.0 * p - 1.0).sin()) as f32
            })
            .collect();
        // A window of 4 beats: 125 rows (4 × 31.25).
        let cleaned = without_harmonics(&values, &phase, 125, 3);
        for k in [0, 62, 1000, 2999] {
            // (A ramp is not quite orthogonal to the harmonics over 3.9 beats: 0.06 leaks.)
            assert!((f64::from(cleaned[k]) - slow(k)).abs() < 0.1, "row {k}: {} for {}", cleaned[k], slow(k));
        }
        // Two harmonics leave the third.
        let partly = without_harmonics(&values, &phase, 125, 2);
        let left = (0..rows).map(|k| (f64::from(partly[k]) - slow(k)).abs()).fold(0.0, f64::max);
        assert!((left - 6.0).abs() < 0.3, "{left}");
    }

    #[test]
    fn the_phase_of_a_log_without_a_cpg_runs_at_the_imus_wingbeat() {
        let log = beating(3.25, 3000);
        let phase = phase_rad(&log).unwrap();
        // 3.25 Hz: 0.2042 rad per 10 ms row, also across the 5-row gap at row 100.
        let step = |k: usize| snn_infer::angle::wrap_phase_rad(phase[k] - phase[k - 1]);
        assert!((step(50) - 0.2042).abs() < 0.001 && (step(100) - 6.0 * 0.2042).abs() < 0.006, "{}", step(100));
    }

    #[test]
    fn no_wingbeat_no_period() {
        let mut log = beating(3.125, 1000);
        for c in Column::GYRO {
            log.set(c, vec![0.0; 1000]);
        }
        assert_eq!(period_rows(&log), None);
    }
}
