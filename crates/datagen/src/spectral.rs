//! Spectral statistics of the IMU over flapping rows, for calibration: Welch power spectra
//! over contiguous runs (logged gaps split them), power in bands around the wingbeat
//! harmonics and above them, beat-to-beat variability of the pitch rate, cross-axis
//! coherence at the fundamental, and the tails (excess kurtosis, 4σ outliers) of the
//! high-passed signals.

use std::ops::Range;

use realfft::RealFftPlanner;
use realfft::num_complex::Complex;

/// Welch segment length, samples (1.28 s at 100 Hz: 0.78 Hz resolution), Hann window, half
/// overlap. Short, because the real logs' gaps leave contiguous flapping runs of only
/// 100–200 samples in places (the yaw-offset log: 221, 106 and 115).
pub const SEGMENT: usize = 128;
/// Harmonic bands are `h·f₀ ± BAND_HALF_WIDTH·f₀`, h = 1..=HARMONICS, a partition of the
/// spectrum (at 3.25 Hz each band is ±2 bins wide, the Hann main lobe); the last band is
/// everything above `(HARMONICS + BAND_HALF_WIDTH)·f₀`.
pub const BAND_HALF_WIDTH: f64 = 0.5;
pub const HARMONICS: usize = 5;
/// High-pass: the signal minus its centred moving average over this many samples (70 ms at
/// 100 Hz: 8% of the 3.25 Hz fundamental is left, all of what lies above ~15 Hz).
pub const HIGH_PASS_WINDOW: usize = 7;
/// The IMU channels in order: gyro x, y, z (deg/s), acc x, y, z (g).
pub const CHANNELS: [&str; 6] = ["gyro x", "gyro y", "gyro z", "acc x", "acc y", "acc z"];
/// Channel pairs whose coherence at the fundamental is reported.
pub const COHERENCE_PAIRS: [(usize, usize); 3] = [(1, 3), (1, 5), (0, 2)];
/// The channel whose beats are timed: the pitch rate.
const BEAT_CHANNEL: usize = 1;

/// Maximal runs of consecutive log rows among `rows` (sorted): a run ends where a row is
/// skipped or the log marks missing samples before the next.
pub fn contiguous_runs(rows: &[usize], gap_steps: &[u32]) -> Vec<Range<usize>> {
    let mut runs: Vec<Range<usize>> = Vec::new();
    for &k in rows {
        match runs.last_mut() {
            Some(run) if run.end == k && gap_steps.get(k).is_none_or(|&g| g == 0) => run.end = k + 1,
            _ => runs.push(k..k + 1),
        }
    }
    runs
}

/// Welch spectra of several channels over the same segments: each segment's windowed
/// spectrum per channel, so auto and cross spectra can be formed.
pub struct Welch {
    /// Bin spacing, Hz.
    pub resolution_hz: f64,
    /// One-sided density scale: `2 / (fs · Σw²)`.
    scale: f64,
    /// `[segment][channel][bin]`.
    spectra: Vec<Vec<Vec<Complex<f64>>>>,
}

impl Welch {
    /// Spectra of `channels` (whole-log signals) over segments of `segment` samples that lie
    /// inside `runs`, sampled every `dt` s.
    pub fn new(channels: &[&[f64]], runs: &[Range<usize>], dt: f64, segment: usize) -> Welch {
        let fft = RealFftPlanner::<f64>::new().plan_fft_forward(segment);
        let window: Vec<f64> =
            (0..segment).map(|k| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * k as f64 / segment as f64).cos()).collect();
        let window_power: f64 = window.iter().map(|w| w * w).sum();
        let mut spectra = Vec::new();
        let (mut input, mut output) = (fft.make_input_vec(), fft.make_output_vec());
        for run in runs {
            let mut start = run.start;
            while start + segment <= run.end {
                let segment_spectra = channels
                    .iter()
                    .map(|signal| {
                        let samples = &signal[start..start + segment];
                        let mean = samples.iter().sum::<f64>() / segment as f64;
                        for ((x, v), w) in input.iter_mut().zip(samples).zip(&window) {
                            *x = (v - mean) * w;
                        }
                        fft.process(&mut input, &mut output).expect("buffers sized by the plan");
                        output.clone()
                    })
                    .collect();
                spectra.push(segment_spectra);
                start += segment / 2;
            }
        }
        Welch { resolution_hz: 1.0 / (dt * segment as f64), scale: 2.0 * dt / window_power, spectra }
    }

    /// Segments averaged.
    pub fn segments(&self) -> usize {
        self.spectra.len()
    }

    /// One-sided cross-spectral density of channels `a` and `b`, unit²/Hz (`a == b`: the
    /// power spectral density, whose sum times the resolution is the variance).
    pub fn cross(&self, a: usize, b: usize) -> Vec<Complex<f64>> {
        let bins = self.spectra.first().map_or(0, |s| s[a].len());
        let mut sum = vec![Complex::new(0.0, 0.0); bins];
        for segment in &self.spectra {
            for (s, (x, y)) in sum.iter_mut().zip(segment[a].iter().zip(&segment[b])) {
                *s += x * y.conj();
            }
        }
        let n = self.segments().max(1) as f64;
        let last = bins.saturating_sub(1);
        sum.iter()
            .enumerate()
            // DC and Nyquist appear once in a one-sided spectrum.
            .map(|(k, s)| s * self.scale / n * if k == 0 || k == last { 0.5 } else { 1.0 })
            .collect()
    }

    /// Power of channel `channel` between `low` and `high` Hz (bins whose centre lies
    /// inside), unit².
    pub fn band_power(&self, channel: usize, low: f64, high: f64) -> f64 {
        self.cross(channel, channel)
            .iter()
            .enumerate()
            .filter(|(k, _)| (low..=high).contains(&(*k as f64 * self.resolution_hz)))
            .map(|(_, p)| p.re * self.resolution_hz)
            .sum()
    }

    /// Magnitude-squared coherence of `a` and `b` at the bin within `low..=high` Hz where
    /// `a` has the most power.
    pub fn coherence_at_peak(&self, a: usize, b: usize, low: f64, high: f64) -> f64 {
        let (paa, pbb, pab) = (self.cross(a, a), self.cross(b, b), self.cross(a, b));
        let peak = (0..paa.len())
            .filter(|k| (low..=high).contains(&(*k as f64 * self.resolution_hz)))
            .max_by(|i, j| paa[*i].re.total_cmp(&paa[*j].re));
        peak.map_or(0.0, |k| pab[k].norm_sqr() / (paa[k].re * pbb[k].re).max(f64::MIN_POSITIVE))
    }
}

/// Per-beat peak-to-peak amplitude and period (s) of `signal` over `runs`: beats run from one
/// upward crossing of the run's mean (linearly interpolated, re-armed only once the signal
/// has gone half a standard deviation below the mean) to the next in the same run.
pub fn beats(signal: &[f64], runs: &[Range<usize>], dt: f64) -> Vec<(f64, f64)> {
    let mut beats = Vec::new();
    for run in runs {
        let samples = &signal[run.clone()];
        let n = samples.len() as f64;
        let mean = samples.iter().sum::<f64>() / n;
        let hysteresis = 0.5 * (samples.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        let (mut armed, mut last): (bool, Option<(f64, usize)>) = (false, None);
        for k in 1..samples.len() {
            let (before, now) = (samples[k - 1] - mean, samples[k] - mean);
            if now < -hysteresis {
                armed = true;
            }
            if armed && before < 0.0 && now >= 0.0 {
                armed = false;
                let crossing = (k - 1) as f64 + before / (before - now);
                if let Some((previous, start)) = last {
                    let beat = &samples[start..k];
                    let peak_to_peak =
                        beat.iter().copied().fold(f64::MIN, f64::max) - beat.iter().copied().fold(f64::MAX, f64::min);
                    beats.push((peak_to_peak, (crossing - previous) * dt));
                }
                last = Some((crossing, k));
            }
        }
    }
    beats
}

/// Standard deviation over mean.
pub fn relative_std(values: &[f64]) -> f64 {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    if mean.abs() > 0.0 { var.sqrt() / mean.abs() } else { 0.0 }
}

/// The signal minus its centred moving average over `HIGH_PASS_WINDOW` samples, at the rows
/// of `runs` whose whole window lies in the run.
pub fn high_pass(signal: &[f64], runs: &[Range<usize>]) -> Vec<f64> {
    let half = HIGH_PASS_WINDOW / 2;
    runs.iter()
        .filter(|run| run.len() >= HIGH_PASS_WINDOW)
        .flat_map(|run| {
            (run.start + half..run.end - half).map(move |k| {
                let window = &signal[k - half..=k + half];
                signal[k] - window.iter().sum::<f64>() / HIGH_PASS_WINDOW as f64
            })
        })
        .collect()
}

/// Excess kurtosis (0 for a Gaussian, 3 for a Laplace distribution) and the fraction of
/// samples more than 4 standard deviations from the mean.
pub fn tails(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    let m2 = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    let m4 = values.iter().map(|v| (v - mean).powi(4)).sum::<f64>() / n;
    if m2 <= 0.0 {
        return (0.0, 0.0);
    }
    let outliers = values.iter().filter(|v| (*v - mean).abs() > 4.0 * m2.sqrt()).count();
    (m4 / (m2 * m2) - 3.0, outliers as f64 / n)
}

/// The spectral statistics of one flight (or the mean over flights).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SpectralStatistics {
    /// Per channel (`CHANNELS`): power in the bands around harmonics 1..=5 and above the
    /// 5th, unit².
    pub band_power: [[f64; HARMONICS + 1]; 6],
    /// Relative standard deviations of the pitch rate's per-beat peak-to-peak and period.
    pub beat_amplitude_variation: f64,
    pub beat_period_variation: f64,
    /// Magnitude-squared coherence at the fundamental of `COHERENCE_PAIRS`.
    pub coherence: [f64; COHERENCE_PAIRS.len()],
    /// Of the high-passed channels: excess kurtosis and fraction beyond 4σ.
    pub excess_kurtosis: [f64; 6],
    pub outlier_fraction: [f64; 6],
}

impl SpectralStatistics {
    /// Statistics of `channels` (whole-log signals in `CHANNELS` order) over `runs`, with
    /// wingbeat fundamental `fundamental_hz`; `None` without a run long enough for one
    /// Welch segment.
    pub fn new(
        channels: &[&[f64]; 6],
        runs: &[Range<usize>],
        dt: f64,
        fundamental_hz: f64,
    ) -> Option<SpectralStatistics> {
        let welch = Welch::new(channels, runs, dt, SEGMENT);
        if welch.segments() == 0 {
            return None;
        }
        let (f0, w) = (fundamental_hz, BAND_HALF_WIDTH * fundamental_hz);
        let nyquist = 0.5 / dt;
        let band_power = [0, 1, 2, 3, 4, 5].map(|c| {
            let mut bands = [0.0; HARMONICS + 1];
            for (h, band) in bands.iter_mut().enumerate() {
                let centre = (h + 1) as f64 * f0;
                *band = if h < HARMONICS {
                    welch.band_power(c, centre - w, centre + w)
                } else {
                    welch.band_power(c, HARMONICS as f64 * f0 + w, nyquist)
                };
            }
            bands
        });
        let beats = beats(channels[BEAT_CHANNEL], runs, dt);
        let (amplitudes, periods): (Vec<f64>, Vec<f64>) = beats.into_iter().unzip();
        let tails = [0, 1, 2, 3, 4, 5].map(|c| tails(&high_pass(channels[c], runs)));
        Some(SpectralStatistics {
            band_power,
            beat_amplitude_variation: relative_std(&amplitudes),
            beat_period_variation: relative_std(&periods),
            coherence: COHERENCE_PAIRS.map(|(a, b)| welch.coherence_at_peak(a, b, f0 - w, f0 + w)),
            excess_kurtosis: tails.map(|t| t.0),
            outlier_fraction: tails.map(|t| t.1),
        })
    }

    /// Mean over flights, each counting once.
    pub fn pooled(all: &[&SpectralStatistics]) -> Option<SpectralStatistics> {
        if all.is_empty() {
            return None;
        }
        let n = all.len() as f64;
        let mean = |f: &dyn Fn(&SpectralStatistics) -> f64| all.iter().map(|s| f(s)).sum::<f64>() / n;
        let per_channel =
            |f: &dyn Fn(&SpectralStatistics, usize) -> f64| [0, 1, 2, 3, 4, 5].map(|c| mean(&|s| f(s, c)));
        Some(SpectralStatistics {
            band_power: [0, 1, 2, 3, 4, 5].map(|c| [0, 1, 2, 3, 4, 5].map(|b| mean(&|s| s.band_power[c][b]))),
            beat_amplitude_variation: mean(&|s| s.beat_amplitude_variation),
            beat_period_variation: mean(&|s| s.beat_period_variation),
            coherence: [0, 1, 2].map(|i| mean(&|s| s.coherence[i])),
            excess_kurtosis: per_channel(&|s, c| s.excess_kurtosis[c]),
            outlier_fraction: per_channel(&|s, c| s.outlier_fraction[c]),
        })
    }

    /// Names and values, in table order.
    pub fn rows(&self) -> Vec<(String, f64)> {
        let mut rows = Vec::new();
        for (c, name) in CHANNELS.iter().enumerate() {
            let unit = if c < 3 { "(deg/s)²" } else { "g²" };
            for (h, power) in self.band_power[c].iter().enumerate() {
                let band =
                    if h < HARMONICS { format!("harmonic {}", h + 1) } else { format!("above harmonic {HARMONICS}") };
                rows.push((format!("{name} power, {band}, {unit}"), *power));
            }
        }
        rows.push(("pitch-rate beat amplitude variation (std/mean)".to_owned(), self.beat_amplitude_variation));
        rows.push(("pitch-rate beat period variation (std/mean)".to_owned(), self.beat_period_variation));
        for ((a, b), coherence) in COHERENCE_PAIRS.iter().zip(self.coherence) {
            rows.push((format!("coherence {} – {} at the fundamental", CHANNELS[*a], CHANNELS[*b]), coherence));
        }
        for (c, name) in CHANNELS.iter().enumerate() {
            rows.push((format!("{name} high-passed excess kurtosis"), self.excess_kurtosis[c]));
        }
        for (c, name) in CHANNELS.iter().enumerate() {
            rows.push((format!("{name} high-passed fraction beyond 4σ"), self.outlier_fraction[c]));
        }
        rows
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::rngs::StdRng;
    use rand_distr::{Distribution, Normal, StandardNormal};

    const DT: f64 = 0.01;
    const TAU: f64 = 2.0 * std::f64::consts::PI;

    fn sine(n: usize, terms: &[(f64, f64)]) -> Vec<f64> {
        (0..n).map(|k| terms.iter().map(|(a, f)| a * (TAU * f * k as f64 * DT).sin()).sum()).collect()
    }

    #[test]
    fn runs_split_at_skipped_rows_and_gaps() {
        let gaps = [0, 0, 0, 0, 2, 0, 0, 0];
        assert_eq!(contiguous_runs(&[0, 1, 2, 3, 4, 5, 7], &gaps), vec![0..4, 4..6, 7..8]);
    }

    #[test]
    fn band_power_of_known_harmonics() {
        // Off-bin fundamental 3.3 Hz with harmonics of known power a²/2 (0.01 allows the
        // Hann leakage of the 900 (deg/s)² fundamental).
        let f0 = 3.3;
        let terms = [(30.0, f0), (6.0, 2.0 * f0), (3.0, 3.0 * f0), (2.0, 4.0 * f0), (1.0, 5.0 * f0), (0.5, 40.0)];
        let signal = sine(6000, &terms);
        let runs = [0..3000, 3000..6000];
        let channels = [&signal[..]; 6];
        let stats = SpectralStatistics::new(&channels, &runs, DT, f0).unwrap();
        for (h, expected) in terms.iter().map(|(a, _)| a * a / 2.0).enumerate() {
            let got = stats.band_power[1][h];
            assert!((got - expected).abs() <= 0.02 * expected + 0.01, "band {h}: {got} vs {expected}");
        }
        // Identical channels are fully coherent; the total power is the variance.
        assert!(stats.coherence.iter().all(|c| (c - 1.0).abs() < 1e-9));
        let welch = Welch::new(&[&signal], &runs, DT, SEGMENT);
        let total = welch.band_power(0, 0.0, 50.0);
        let variance = terms.iter().map(|(a, _)| a * a / 2.0).sum::<f64>();
        assert!((total - variance).abs() < 0.01 * variance, "{total} vs {variance}");
    }

    #[test]
    fn coherence_of_independent_and_related_noise() {
        let mut rng = StdRng::seed_from_u64(5);
        let mut noise = || (0..20_000).map(|_| StandardNormal.sample(&mut rng)).collect::<Vec<f64>>();
        let (x, y) = (noise(), noise());
        let related: Vec<f64> = x.iter().zip(&y).map(|(a, b)| 2.0 * a + b).collect();
        let welch = Welch::new(&[&x, &y, &related], std::slice::from_ref(&(0..20_000)), DT, SEGMENT);
        // Independent: the bias 1/segments; x and 2x + y: 4/5.
        assert!(welch.coherence_at_peak(0, 1, 3.0, 3.5) < 0.05);
        assert!((welch.coherence_at_peak(0, 2, 3.0, 3.5) - 0.8).abs() < 0.1);
    }

    #[test]
    fn beats_time_a_known_rhythm() {
        // Periods alternating 0.3 s and 0.34 s, amplitudes alternating 100 and 140.
        let mut signal = Vec::new();
        for beat in 0..40 {
            let (period, amplitude) = if beat % 2 == 0 { (30, 100.0) } else { (34, 140.0) };
            signal.extend((0..period).map(|k| amplitude * (TAU * k as f64 / period as f64).sin()));
        }
        let found = beats(&signal, std::slice::from_ref(&(0..signal.len())), DT);
        assert_eq!(found.len(), 38);
        let (amplitudes, periods): (Vec<f64>, Vec<f64>) = found.into_iter().unzip();
        // std/mean of a two-valued series: |a − b| / (a + b).
        assert!((relative_std(&periods) - 4.0 / 64.0).abs() < 0.005, "{}", relative_std(&periods));
        assert!((relative_std(&amplitudes) - 80.0 / 480.0).abs() < 0.02, "{}", relative_std(&amplitudes));
    }

    #[test]
    fn tails_of_gaussian_and_laplace_samples() {
        let mut rng = StdRng::seed_from_u64(11);
        let normal = Normal::new(0.0, 3.0).unwrap();
        let gaussian: Vec<f64> = (0..200_000).map(|_| normal.sample(&mut rng)).collect();
        // Laplace as the difference of two exponentials.
        let laplace: Vec<f64> = (0..200_000)
            .map(|_| {
                let (u, v): (f64, f64) = (rand::Rng::random(&mut rng), rand::Rng::random(&mut rng));
                (1.0 - u).ln() - (1.0 - v).ln()
            })
            .collect();
        let (kurtosis, outliers) = tails(&gaussian);
        assert!(kurtosis.abs() < 0.05 && outliers < 3e-4, "{kurtosis} {outliers}");
        // Laplace: excess kurtosis 3, P(|x| > 4σ) = exp(−4√2) = 0.0035.
        let (kurtosis, outliers) = tails(&laplace);
        assert!((kurtosis - 3.0).abs() < 0.3 && (outliers - 0.0035).abs() < 0.0007, "{kurtosis} {outliers}");
    }

    #[test]
    fn high_pass_removes_the_wingbeat() {
        let slow = sine(2000, &[(100.0, 3.25)]);
        let fast = sine(2000, &[(1.0, 30.0)]);
        let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        let runs = [0..1000, 1000..2000];
        assert_eq!(high_pass(&slow, &runs).len(), 2000 - 2 * (HIGH_PASS_WINDOW - 1));
        assert!(rms(&high_pass(&slow, &runs)) < 0.1 * rms(&slow));
        assert!(rms(&high_pass(&fast, &runs)) > 0.9 * rms(&fast));
    }
}
