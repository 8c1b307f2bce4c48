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
    fn no_wingbeat_no_period() {
        let mut log = beating(3.125, 1000);
        for c in Column::GYRO {
            log.set(c, vec![0.0; 1000]);
        }
        assert_eq!(period_rows(&log), None);
    }
}
