//! The simulator against the real logs: the same statistics computed on both.
//!
//! Over the rows where the wings flap: per-channel standard deviations of gyro and
//! accelerometer; the body-pitch undulation seen by the onboard Madgwick filter (median
//! peak-to-peak per wingbeat, and its frequency, the spectral peak between 1.5 and 6 Hz);
//! and the offset-to-attitude response (slope of 1 s averages of the slow pitch against the
//! pitch offset, and of 0.5 s averages of the yaw rate 0.3 s later against the yaw offset);
//! the yaw rate the robot settles into when nothing controls its yaw (its drift); and the
//! IMU's spectral statistics (`crate::spectral`) over the contiguous runs of flapping rows,
//! with the undulation frequency as the wingbeat fundamental.

use crate::log::{Column, FlightLog};
use crate::spectral::{SpectralStatistics, contiguous_runs};

/// One flight's (or a set of flights') statistics; `None` where the flight lacks the
/// channels.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Statistics {
    pub gyro_std_dps: [f64; 3],
    pub acc_std_g: [f64; 3],
    pub undulation_peak_to_peak_deg: f64,
    pub undulation_frequency_hz: f64,
    pub pitch_offset_gain: Option<f64>,
    pub yaw_offset_gain_dps_per_deg: Option<f64>,
    /// Where the flight has no yaw reference (yaw free): the RMS over its 5 s windows of
    /// flapping rows of the window's mean yaw rate, deg/s — the drift the robot turns at,
    /// which the estimator must follow.
    pub yaw_free_rate_dps: Option<f64>,
    /// Tracking RMSE: slow pitch against its reference, yaw against its reference, deg.
    pub pitch_tracking_rmse_deg: Option<f64>,
    pub yaw_tracking_rmse_deg: Option<f64>,
    /// `None` without a contiguous run of flapping rows as long as one Welch segment.
    pub spectral: Option<SpectralStatistics>,
    pub flapping_rows: usize,
}

/// Rows where the wings beat: non-zero CPG amplitude, or else (logs without a CPG state)
/// rows inside a 31-row window where the left pulse varies by more than 50 µs.
pub fn flapping_rows(log: &FlightLog) -> Vec<usize> {
    if let Some(amplitude) = log.get(Column::CpgAmplitude) {
        return (0..log.len()).filter(|&k| amplitude[k] > 0.0).collect();
    }
    let Some(pulses) = log.get(Column::PwmLeft) else { return (0..log.len()).collect() };
    let half = 15;
    (0..log.len())
        .filter(|&k| {
            let window = &pulses[k.saturating_sub(half)..(k + half + 1).min(pulses.len())];
            let mean = window.iter().map(|v| f64::from(*v)).sum::<f64>() / window.len() as f64;
            let var = window.iter().map(|v| (f64::from(*v) - mean).powi(2)).sum::<f64>() / window.len() as f64;
            var.sqrt() > 50.0
        })
        .collect()
}

fn std(values: impl Iterator<Item = f64> + Clone) -> f64 {
    let n = values.clone().count().max(1) as f64;
    let mean = values.clone().sum::<f64>() / n;
    (values.map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt()
}

/// Power of `signal` (sampled every `dt`) at `frequency_hz`.
fn power(signal: &[f64], dt: f64, frequency_hz: f64) -> f64 {
    let (mut re, mut im) = (0.0, 0.0);
    for (k, v) in signal.iter().enumerate() {
        let angle = 2.0 * std::f64::consts::PI * frequency_hz * k as f64 * dt;
        re += v * angle.cos();
        im += v * angle.sin();
    }
    re * re + im * im
}

/// Frequency of the largest spectral peak in `[low, high]` Hz (0.005 Hz grid).
pub fn spectral_peak_hz(signal: &[f64], dt: f64, low: f64, high: f64) -> f64 {
    let mean = signal.iter().sum::<f64>() / signal.len().max(1) as f64;
    let centred: Vec<f64> = signal.iter().map(|v| v - mean).collect();
    let steps = ((high - low) / 0.005).round() as usize;
    (0..=steps)
        .map(|i| low + i as f64 * 0.005)
        .max_by(|a, b| power(&centred, dt, *a).total_cmp(&power(&centred, dt, *b)))
        .unwrap_or(low)
}

fn moving_average(values: &[f64], window: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(values.len().saturating_sub(window) + 1);
    let mut sum: f64 = values.iter().take(window).sum();
    if values.len() >= window {
        out.push(sum / window as f64);
    }
    for k in window..values.len() {
        sum += values[k] - values[k - window];
        out.push(sum / window as f64);
    }
    out
}

/// Least-squares slope of `y` against `x`.
fn slope(x: &[f64], y: &[f64]) -> Option<f64> {
    let n = x.len().min(y.len());
    if n < 10 {
        return None;
    }
    let (mx, my) = (x[..n].iter().sum::<f64>() / n as f64, y[..n].iter().sum::<f64>() / n as f64);
    let sxx: f64 = x[..n].iter().map(|v| (v - mx).powi(2)).sum();
    let sxy: f64 = x[..n].iter().zip(&y[..n]).map(|(a, b)| (a - mx) * (b - my)).sum();
    (sxx > 1e-9).then(|| sxy / sxx)
}

/// Statistics of one flight; `None` if it never flaps or lacks the Madgwick pitch.
pub fn statistics(log: &FlightLog, sample_period_s: f64) -> Option<Statistics> {
    let rows = flapping_rows(log);
    let pitch = log.get(Column::Pitch)?;
    if rows.len() < 200 {
        return None;
    }
    let column = |c: Column| log.get(c).map(|v| rows.iter().map(|&k| f64::from(v[k])).collect::<Vec<f64>>());
    let mut stats = Statistics { flapping_rows: rows.len(), ..Statistics::default() };
    for (axis, c) in Column::GYRO.into_iter().enumerate() {
        stats.gyro_std_dps[axis] = std(column(c)?.into_iter());
    }
    for (axis, c) in Column::ACC.into_iter().enumerate() {
        stats.acc_std_g[axis] = std(column(c)?.into_iter());
    }
    let pitch_rows: Vec<f64> = rows.iter().map(|&k| f64::from(pitch[k])).collect();
    stats.undulation_frequency_hz = spectral_peak_hz(&pitch_rows, sample_period_s, 1.5, 6.0);
    let imu: Vec<Vec<f64>> = Column::GYRO
        .into_iter()
        .chain(Column::ACC)
        .map(|c| log.get(c).map(|v| v.iter().map(|x| f64::from(*x)).collect()))
        .collect::<Option<_>>()?;
    let channels: [&[f64]; 6] = [0, 1, 2, 3, 4, 5].map(|c| imu[c].as_slice());
    let runs = contiguous_runs(&rows, &log.gap_steps());
    stats.spectral = SpectralStatistics::new(&channels, &runs, sample_period_s, stats.undulation_frequency_hz);
    // One wingbeat per window: between CPG phase wraps when the log has the phase.
    let beats: Vec<Vec<f64>> = match log.get(Column::CpgPhase) {
        Some(phase) => {
            let mut beats = vec![Vec::new()];
            for (i, &k) in rows.iter().enumerate() {
                if i > 0 && (phase[k] < phase[rows[i - 1]] || k != rows[i - 1] + 1) {
                    beats.push(Vec::new());
                }
                beats.last_mut().expect("non-empty").push(f64::from(pitch[k]));
            }
            beats
        }
        None => {
            let length = (1.0 / (stats.undulation_frequency_hz * sample_period_s)).round().max(2.0) as usize;
            pitch_rows.chunks(length).map(<[f64]>::to_vec).collect()
        }
    };
    let mut peak_to_peak: Vec<f64> = beats
        .iter()
        .filter(|b| b.len() >= 20)
        .map(|b| b.iter().copied().fold(f64::MIN, f64::max) - b.iter().copied().fold(f64::MAX, f64::min))
        .collect();
    peak_to_peak.sort_by(f64::total_cmp);
    stats.undulation_peak_to_peak_deg = peak_to_peak.get(peak_to_peak.len() / 2).copied().unwrap_or(0.0);

    let second = (1.0 / sample_period_s).round() as usize;
    // Offsets move the attitude through the offset CPG only: logs without its phase (e.g.
    // stroke-velocity modulation) have no offset response to compare.
    let offset_cpg = log.get(Column::CpgPhase).is_some();
    if let (Some(slow), Some(offset)) = (column(Column::PitchRls), column(Column::OffsetPitch))
        && log.get(Column::RefPitch).is_some()
        && offset_cpg
    {
        stats.pitch_offset_gain = slope(&moving_average(&offset, second), &moving_average(&slow, second));
    }
    if let (Some(rate), Some(offset)) = (column(Column::YawRateTarget), column(Column::OffsetYaw))
        && log.get(Column::RefYaw).is_some()
        && offset_cpg
    {
        let (window, lag) = (second / 2, (0.3 / sample_period_s).round() as usize);
        let rate: Vec<f64> = rate.iter().skip(lag).copied().collect();
        stats.yaw_offset_gain_dps_per_deg = slope(&moving_average(&offset, window), &moving_average(&rate, window));
    }
    let rmse = |errors: Vec<f64>| (errors.iter().map(|e| e * e).sum::<f64>() / errors.len().max(1) as f64).sqrt();
    if let (Some(rate), None) = (log.get(Column::YawRateTarget), log.get(Column::RefYaw)) {
        let window = 5 * second;
        let means: Vec<f64> = contiguous_runs(&rows, &log.gap_steps())
            .into_iter()
            .flat_map(|run| {
                (run.start..run.end.saturating_sub(window - 1)).step_by(window).map(move |start| start..start + window)
            })
            .map(|w| rate[w].iter().map(|v| f64::from(*v)).sum::<f64>() / window as f64)
            .collect();
        stats.yaw_free_rate_dps = (!means.is_empty()).then(|| rmse(means));
    }
    if let (Some(reference), Some(slow)) = (log.get(Column::RefPitch), log.get(Column::PitchRls)) {
        stats.pitch_tracking_rmse_deg = Some(rmse(rows.iter().map(|&k| f64::from(reference[k] - slow[k])).collect()));
    }
    if let (Some(reference), Some(yaw)) = (log.get(Column::RefYaw), log.get(Column::Yaw)) {
        let error = |k: usize| f64::from(snn_infer::angle::wrap_deg(reference[k] - yaw[k]));
        stats.yaw_tracking_rmse_deg = Some(rmse(rows.iter().map(|&k| error(k)).collect()));
    }
    Some(stats)
}

/// Mean of several flights' statistics, each flight counting once (the optional ones over
/// the flights that have them).
pub fn pooled(all: &[Statistics]) -> Statistics {
    let n = all.len().max(1) as f64;
    let weighted = |f: &dyn Fn(&Statistics) -> f64| all.iter().map(f).sum::<f64>() / n;
    let mean_of = |f: &dyn Fn(&Statistics) -> Option<f64>| {
        let values: Vec<f64> = all.iter().filter_map(f).collect();
        (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
    };
    Statistics {
        gyro_std_dps: [0, 1, 2].map(|i| weighted(&|s| s.gyro_std_dps[i])),
        acc_std_g: [0, 1, 2].map(|i| weighted(&|s| s.acc_std_g[i])),
        undulation_peak_to_peak_deg: weighted(&|s| s.undulation_peak_to_peak_deg),
        undulation_frequency_hz: weighted(&|s| s.undulation_frequency_hz),
        pitch_offset_gain: mean_of(&|s| s.pitch_offset_gain),
        yaw_offset_gain_dps_per_deg: mean_of(&|s| s.yaw_offset_gain_dps_per_deg),
        yaw_free_rate_dps: mean_of(&|s| s.yaw_free_rate_dps),
        pitch_tracking_rmse_deg: mean_of(&|s| s.pitch_tracking_rmse_deg),
        yaw_tracking_rmse_deg: mean_of(&|s| s.yaw_tracking_rmse_deg),
        spectral: SpectralStatistics::pooled(&all.iter().filter_map(|s| s.spectral.as_ref()).collect::<Vec<_>>()),
        flapping_rows: all.iter().map(|s| s.flapping_rows).sum(),
    }
}

/// Names and values of the calibrated statistics, in table order (the spectral ones after
/// the others, absent where the flight has none).
pub fn rows(stats: &Statistics) -> Vec<(String, Option<f64>)> {
    let spectral = stats.spectral.clone().unwrap_or_default().rows();
    let present = stats.spectral.is_some();
    let mut rows: Vec<(String, Option<f64>)> = vec![
        ("gyro x std, deg/s", Some(stats.gyro_std_dps[0])),
        ("gyro y std, deg/s", Some(stats.gyro_std_dps[1])),
        ("gyro z std, deg/s", Some(stats.gyro_std_dps[2])),
        ("acc x std, g", Some(stats.acc_std_g[0])),
        ("acc y std, g", Some(stats.acc_std_g[1])),
        ("acc z std, g", Some(stats.acc_std_g[2])),
        ("pitch undulation p-p, deg", Some(stats.undulation_peak_to_peak_deg)),
        ("pitch undulation frequency, Hz", Some(stats.undulation_frequency_hz)),
        ("pitch per deg of pitch offset", stats.pitch_offset_gain),
        ("yaw rate per deg of yaw offset, deg/s", stats.yaw_offset_gain_dps_per_deg),
        ("yaw-free yaw rate, RMS of 5 s means, deg/s", stats.yaw_free_rate_dps),
    ]
    .into_iter()
    .map(|(name, value)| (name.to_owned(), value))
    .collect();
    rows.extend(spectral.into_iter().map(|(name, value)| (name, present.then_some(value))));
    rows
}

/// Whether every one of several logs' values of a statistic lies within `tolerance`
/// (a fraction) of their mean: where they do not, no single robot model can be within that
/// tolerance of every log. `None` with fewer than two values or a mean of 0.
pub fn logs_agree(values: &[f64], tolerance: f64) -> Option<bool> {
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    (values.len() >= 2 && mean.abs() > 1e-12).then(|| values.iter().all(|v| (v / mean - 1.0).abs() <= tolerance))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logs_agree_within_a_fraction_of_their_mean() {
        // Mean 10: 8.5 and 11.5 are 15% off, 7 is 30% off.
        assert_eq!(logs_agree(&[8.5, 10.0, 11.5], 0.2), Some(true));
        assert_eq!(logs_agree(&[7.0, 10.0, 13.0], 0.2), Some(false));
        assert_eq!(logs_agree(&[7.0, 10.0, 13.0], 0.35), Some(true));
        // Of opposite signs around 0, and alone: no verdict.
        assert_eq!(logs_agree(&[-1.0, 1.0], 0.2), None);
        assert_eq!(logs_agree(&[5.0], 0.2), None);
    }

    #[test]
    fn spectral_peak_finds_a_sinusoid() {
        let signal: Vec<f64> =
            (0..2000).map(|k| 30.0 * (2.0 * std::f64::consts::PI * 3.25 * k as f64 * 0.01).sin()).collect();
        assert!((spectral_peak_hz(&signal, 0.01, 1.5, 6.0) - 3.25).abs() < 0.006);
    }

    #[test]
    fn yaw_free_rate_is_the_rms_of_window_means() {
        // 20 s flapping at 100 Hz: 10 s turning at +30 deg/s, then 10 s at -40 deg/s. Four
        // 5 s windows of backward differences: 29.94 (row 0 has no predecessor: rate 0), 30,
        // -39.86 (row 1000 still steps +30 deg/s from row 999), -40.
        let n = 2000;
        let mut log = FlightLog::new((0..n).map(|k| k as f64 * 0.01).collect());
        let yaw: Vec<f32> = (0..n)
            .map(|k| {
                let t = k as f32 * 0.01;
                snn_infer::angle::wrap_deg(if k < 1000 { 30.0 * t } else { 300.0 - 40.0 * (t - 10.0) })
            })
            .collect();
        let wingbeat: Vec<f32> =
            (0..n).map(|k| 30.0 * (k as f32 * 0.01 * 3.25 * std::f32::consts::TAU).sin()).collect();
        for c in Column::GYRO.into_iter().chain(Column::ACC) {
            log.set(c, wingbeat.clone());
        }
        log.set(Column::Pitch, wingbeat.clone());
        log.set(Column::Yaw, yaw);
        log.set(Column::CpgAmplitude, vec![60.0; n]);
        log.derive_yaw_rate_target(0.01);
        let rate = statistics(&log, 0.01).unwrap().yaw_free_rate_dps.unwrap();
        let expected = ((29.94_f64.powi(2) + 30.0_f64.powi(2) + 39.86_f64.powi(2) + 40.0_f64.powi(2)) / 4.0).sqrt();
        assert!((rate - expected).abs() < 2e-3, "{rate} against {expected}");
        // A yaw reference means something controls the yaw: no drift to read.
        log.set(Column::RefYaw, vec![0.0; n]);
        assert_eq!(statistics(&log, 0.01).unwrap().yaw_free_rate_dps, None);
    }

    #[test]
    fn slope_and_moving_average() {
        let x: Vec<f64> = (0..50).map(f64::from).collect();
        let y: Vec<f64> = x.iter().map(|v| 2.5 * v - 3.0).collect();
        assert!((slope(&x, &y).unwrap() - 2.5).abs() < 1e-12);
        assert_eq!(moving_average(&[1.0, 2.0, 3.0, 4.0], 2), vec![1.5, 2.5, 3.5]);
    }
}
