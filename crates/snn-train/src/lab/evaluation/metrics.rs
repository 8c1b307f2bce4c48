//! What is scored and how: the signals of Table 1, their per-row errors against a log's
//! labels, and segment-level RMSEs collected over flights.

use datagen::log::{Column, FlightLog};
use serde::{Deserialize, Serialize};
use snn_infer::angle::wrap_deg;
use snn_infer::cascade::Decision;
use snn_infer::flight::Command;
use snn_infer::stack::StackConfig;

use super::EvaluationConfig;

/// Mean and standard deviation of segment figures (RMSEs, or mean errors), degrees (deg/s for
/// rates).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    pub mean: f64,
    pub std: f64,
    pub segments: usize,
}

impl Stat {
    /// `None` without segments.
    pub fn of(values: &[f64]) -> Option<Stat> {
        if values.is_empty() {
            return None;
        }
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let variance = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        Some(Stat { mean, std: variance.sqrt(), segments: values.len() })
    }
}

/// What one segment's errors are reduced to.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Measure {
    /// Root mean square: the segment-level RMSE of the paper's Table 1.
    #[default]
    Rmse,
    /// Signed mean (estimate − label): the part of the error that is a bias over the segment.
    MeanError,
}

impl Measure {
    /// A column header's unit part.
    pub fn header(self) -> &'static str {
        match self {
            Measure::Rmse => "RMSE (°)",
            Measure::MeanError => "mean error (°)",
        }
    }

    fn reduce(self, scored: &[f64]) -> f64 {
        let n = scored.len() as f64;
        match self {
            Measure::Rmse => (scored.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
            Measure::MeanError => scored.iter().sum::<f64>() / n,
        }
    }
}

/// `measure` of each segment of `segment_steps` rows of `errors` from row `start`;
/// non-finite entries are unscored, and a segment with fewer than half its rows scored is
/// dropped.
pub fn segment_measure(errors: &[f32], start: usize, segment_steps: usize, measure: Measure) -> Vec<f64> {
    let segment_steps = segment_steps.max(1);
    errors[start.min(errors.len())..]
        .chunks(segment_steps)
        .filter_map(|segment| {
            let scored: Vec<f64> = segment.iter().filter(|e| e.is_finite()).map(|e| f64::from(*e)).collect();
            (2 * scored.len() >= segment_steps).then(|| measure.reduce(&scored))
        })
        .collect()
}

/// What is scored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Signal {
    PitchRaw,
    PitchRls,
    Roll,
    /// The yaw integrated from the estimated yaw rate, both yaws relative to the flight's
    /// first row: a drift carries into every later segment.
    Yaw,
    /// The same yaw re-anchored to the label at each segment's first scored row: the drift
    /// within a segment only (the segment-level reading of the paper's Table 1).
    YawPerSegment,
    /// The flyer's own yaw (integrated yaw rate, or the baseline's Madgwick) against the
    /// true heading (simulated flights).
    YawAgainstHeading,
    PitchTracking,
    YawTracking,
    /// The true heading (simulated flights) against the yaw reference: where the robot
    /// actually pointed, whatever its own yaw estimate said.
    HeadingTracking,
    PitchOffset,
    YawOffset,
}

impl Signal {
    pub fn task(self) -> &'static str {
        match self {
            Signal::PitchRaw
            | Signal::PitchRls
            | Signal::Roll
            | Signal::Yaw
            | Signal::YawPerSegment
            | Signal::YawAgainstHeading => "Estimation",
            _ => "Control",
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            Signal::PitchRaw => "Pitch (raw)",
            Signal::PitchRls => "Pitch (RLS-filtered)",
            Signal::Roll => "Roll",
            Signal::Yaw => "Yaw (from yaw rate)",
            Signal::YawPerSegment => "Yaw (from yaw rate, re-anchored per segment)",
            Signal::YawAgainstHeading => "Yaw against the true heading",
            Signal::PitchTracking => "Pitch tracking",
            Signal::YawTracking => "Yaw tracking",
            Signal::HeadingTracking => "Heading tracking (true yaw)",
            Signal::PitchOffset => "Pitch offset",
            Signal::YawOffset => "Yaw offset",
        }
    }

    pub(super) const ESTIMATION: [Signal; 5] =
        [Signal::PitchRaw, Signal::PitchRls, Signal::Roll, Signal::Yaw, Signal::YawPerSegment];
}

/// The RLS wingbeat mean of a pitch series, as the baseline filters the pitch it tracks
/// (the regressor phase runs on across logged gaps).
pub fn rls_pitch(stack: &StackConfig, pitch_deg: &[f32], gap_steps: &[u32]) -> Vec<f32> {
    let mut slow = stack.slow_attitude([0.0, pitch_deg.first().copied().unwrap_or(0.0), 0.0]);
    pitch_deg
        .iter()
        .zip(gap_steps)
        .map(|(p, gap)| {
            slow.advance(*gap);
            slow.update([0.0, *p, 0.0]).pitch_deg
        })
        .collect()
}

/// A network's (or the baseline's) estimates and commands over a flight, row by row.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Outputs {
    pub attitude_deg: Vec<[f32; 3]>,
    /// `None` where the cascade was in its failsafe.
    pub commands: Vec<Option<Command>>,
}

impl Outputs {
    /// The estimates and commands of a cascade's decisions.
    pub fn from_decisions(decisions: &[Decision]) -> Outputs {
        Outputs {
            attitude_deg: decisions.iter().map(|d| d.estimate.attitude_deg).collect(),
            commands: decisions.iter().map(|d| d.command).collect(),
        }
    }

    fn offset(&self, signal: Signal) -> Vec<f32> {
        self.commands
            .iter()
            .map(|c| match (c, signal) {
                (Some(Command::Offsets(o)), Signal::PitchOffset) => o.pitch_deg,
                (Some(Command::Offsets(o)), Signal::YawOffset) => o.yaw_deg,
                _ => f32::NAN,
            })
            .collect()
    }
}

/// Per-row error of `signal` for `outputs` against the labels of `log` (Madgwick
/// attitude, PID offsets, references), scored in `segments`; `None` when the log or the
/// outputs lack it.
pub fn errors(
    signal: Signal,
    outputs: &Outputs,
    log: &FlightLog,
    stack: &StackConfig,
    segments: Segments,
) -> Option<Vec<f32>> {
    let gaps = log.gap_steps();
    let column = |c: Column| log.get(c);
    let estimated = |axis: usize| outputs.attitude_deg.iter().map(|a| a[axis]).collect::<Vec<f32>>();
    let difference = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| x - y).collect::<Vec<f32>>();
    match signal {
        Signal::PitchRaw => Some(difference(&estimated(1), column(Column::Pitch)?)),
        Signal::Roll => Some(difference(&estimated(0), column(Column::Roll)?)),
        Signal::PitchRls => {
            Some(difference(&rls_pitch(stack, &estimated(1), &gaps), &rls_pitch(stack, column(Column::Pitch)?, &gaps)))
        }
        // Both yaws relative to the first row: the reconstructed yaw starts from 0.
        Signal::Yaw => relative_yaw(&estimated(2), column(Column::Yaw)?),
        Signal::YawPerSegment => Some(reanchored(&relative_yaw(&estimated(2), column(Column::Yaw)?)?, segments)),
        Signal::YawAgainstHeading => relative_yaw(&estimated(2), column(Column::TrueYaw)?),
        Signal::PitchOffset | Signal::YawOffset => {
            let wanted = if signal == Signal::PitchOffset { Column::OffsetPitch } else { Column::OffsetYaw };
            let offsets = outputs.offset(signal);
            offsets.iter().any(|o| o.is_finite()).then_some(())?;
            Some(difference(&offsets, column(wanted)?))
        }
        Signal::PitchTracking => {
            let slow = rls_pitch(stack, column(Column::Pitch)?, &gaps);
            Some(difference(&slow, column(Column::RefPitch)?))
        }
        Signal::YawTracking => {
            Some(column(Column::Yaw)?.iter().zip(column(Column::RefYaw)?).map(|(y, r)| wrap_deg(y - r)).collect())
        }
        Signal::HeadingTracking => {
            // The reference is in the frame of the flyer's yaw estimate, which starts where
            // the Madgwick yaw starts (both at rest before take-off): the true heading is
            // moved there by its own first row.
            let (truth, reference) = (column(Column::TrueYaw)?, column(Column::RefYaw)?);
            let start = *column(Column::Yaw)?.first()? - *truth.first()?;
            Some(truth.iter().zip(reference).map(|(t, r)| wrap_deg(t + start - r)).collect())
        }
    }
}

/// Yaw errors less, in each segment, the error at its first finite row (wrapped): each
/// segment's yaw as if it had started at the label's.
fn reanchored(errors: &[f32], segments: Segments) -> Vec<f32> {
    let start = segments.start.min(errors.len());
    let mut out = errors.to_vec();
    for segment in out[start..].chunks_mut(segments.steps.max(1)) {
        if let Some(anchor) = segment.iter().copied().find(|e| e.is_finite()) {
            segment.iter_mut().for_each(|e| *e = wrap_deg(*e - anchor));
        }
    }
    out
}

/// `estimate − reference` of two yaws, each relative to its first row, wrapped.
fn relative_yaw(estimate: &[f32], reference: &[f32]) -> Option<Vec<f32>> {
    let (e0, r0) = (*estimate.first()?, *reference.first()?);
    Some(estimate.iter().zip(reference).map(|(e, r)| wrap_deg((e - e0) - (r - r0))).collect())
}

/// Segment figures (RMSEs unless made [`Scores::of`] another measure) collected per signal
/// over several flights.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scores {
    measure: Measure,
    segments: Vec<(Signal, Vec<f64>)>,
}

impl Scores {
    pub fn of(measure: Measure) -> Scores {
        Scores { measure, segments: Vec::new() }
    }

    pub fn add(&mut self, signal: Signal, segment_values: Vec<f64>) {
        match self.segments.iter_mut().find(|(s, _)| *s == signal) {
            Some((_, all)) => all.extend(segment_values),
            None => self.segments.push((signal, segment_values)),
        }
    }

    /// Scores `signals` of one flight.
    pub fn score(
        &mut self,
        signals: &[Signal],
        outputs: &Outputs,
        log: &FlightLog,
        stack: &StackConfig,
        segments: Segments,
    ) {
        for &signal in signals {
            if let Some(errors) = errors(signal, outputs, log, stack, segments) {
                self.add(signal, segment_measure(&errors, segments.start, segments.steps, self.measure));
            }
        }
    }

    pub fn stat(&self, signal: Signal) -> Option<Stat> {
        self.segments.iter().find(|(s, _)| *s == signal).and_then(|(_, v)| Stat::of(v))
    }
}

/// Where scoring starts and how long a segment is, in rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Segments {
    pub start: usize,
    pub steps: usize,
}

impl Segments {
    pub fn new(config: &EvaluationConfig, sample_period_s: f32) -> Segments {
        Segments {
            start: (config.warmup_s / sample_period_s).round() as usize,
            steps: (config.segment_s / sample_period_s).round() as usize,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stack() -> StackConfig {
        datagen::config::load(
            &std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../configs/stack.toml"),
            &[],
        )
        .unwrap()
    }

    #[test]
    fn segment_measures_by_hand() {
        // From row 1 in threes: [3, 4, NaN] → RMSE √12.5, mean 3.5 (two of three scored);
        // [NaN, NaN, 1] → one of three, dropped; [2, −2] → RMSE 2, mean 0.
        let errors = [9.0, 3.0, 4.0, f32::NAN, f32::NAN, f32::NAN, 1.0, 2.0, -2.0];
        let rmse = segment_measure(&errors, 1, 3, Measure::Rmse);
        assert_eq!(rmse.len(), 2);
        assert!((rmse[0] - 12.5_f64.sqrt()).abs() < 1e-12);
        assert!((rmse[1] - 2.0).abs() < 1e-12);
        assert_eq!(segment_measure(&errors, 1, 3, Measure::MeanError), vec![3.5, 0.0]);
        let stat = Stat::of(&[1.0, 3.0]).unwrap();
        assert_eq!((stat.mean, stat.std, stat.segments), (2.0, 1.0, 2));
        assert!(Stat::of(&[]).is_none());
    }

    #[test]
    fn scores_of_a_bias() {
        let stack = stack();
        // A roll estimate 2° above the label on every row, but for −4° on every fourth:
        // per segment of four, mean error (2 + 2 + 2 − 4) / 4 = 0.5, RMSE √((4·3 + 16) / 4) = √7.
        let mut log = FlightLog::new((0..8).map(|k| f64::from(k) * 0.01).collect());
        log.set(Column::GapSteps, vec![0.0; 8]);
        log.set(Column::Roll, vec![10.0; 8]);
        let roll = |k: usize| if k % 4 == 3 { 6.0 } else { 12.0 };
        let outputs = Outputs { attitude_deg: (0..8).map(|k| [roll(k), 0.0, 0.0]).collect(), commands: vec![] };
        let segments = Segments { start: 0, steps: 4 };
        let mut bias = Scores::of(Measure::MeanError);
        let mut rmse = Scores::default();
        for scores in [&mut bias, &mut rmse] {
            scores.score(&[Signal::Roll], &outputs, &log, &stack, segments);
        }
        let bias = bias.stat(Signal::Roll).unwrap();
        assert_eq!((bias.mean, bias.std, bias.segments), (0.5, 0.0, 2));
        assert!((rmse.stat(Signal::Roll).unwrap().mean - 7.0_f64.sqrt()).abs() < 1e-6);
        assert!(rmse.stat(Signal::PitchRaw).is_none());
    }

    #[test]
    fn heading_signals_by_hand() {
        let stack = stack();
        // The true heading starts at 170° (the estimates at 0°), turns to −170° (+20°, across
        // the wrap) and on to −150°; the Madgwick yaw reads 0, 10, 30; the reference 0, 15, 40;
        // the flyer's own yaw 0, 25, 35.
        let mut log = FlightLog::new(vec![0.0, 0.01, 0.02]);
        log.set(Column::GapSteps, vec![0.0; 3]);
        log.set(Column::TrueYaw, vec![170.0, -170.0, -150.0]);
        log.set(Column::Yaw, vec![0.0, 10.0, 30.0]);
        log.set(Column::RefYaw, vec![0.0, 15.0, 40.0]);
        let outputs = Outputs { attitude_deg: vec![[0.0; 3], [0.0, 0.0, 25.0], [0.0, 0.0, 35.0]], commands: vec![] };
        let close = |signal: Signal, want: [f32; 3]| {
            let got = errors(signal, &outputs, &log, &stack, Segments { start: 0, steps: 3 }).unwrap();
            assert!(got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-4), "{signal:?}: {got:?} against {want:?}");
        };
        // The heading in the estimates' frame is 0, 20, 40: against the reference 0, 5, 0.
        close(Signal::HeadingTracking, [0.0, 5.0, 0.0]);
        // The Madgwick yaw against the reference: 0, −5, −10.
        close(Signal::YawTracking, [0.0, -5.0, -10.0]);
        // The flyer's own yaw against the heading 0, 20, 40: 0, 5, −5; against Madgwick 0, 15, 5.
        close(Signal::YawAgainstHeading, [0.0, 5.0, -5.0]);
        close(Signal::Yaw, [0.0, 15.0, 5.0]);
        // A real log has no true heading.
        log.remove(Column::TrueYaw);
        let whole = Segments { start: 0, steps: 3 };
        assert!(errors(Signal::HeadingTracking, &outputs, &log, &stack, whole).is_none());
        assert!(errors(Signal::YawAgainstHeading, &outputs, &log, &stack, whole).is_none());
    }

    #[test]
    fn yaw_re_anchored_per_segment_by_hand() {
        let stack = stack();
        // The estimate drifts +2° a row against a Madgwick yaw of 0; from row 1 in segments of
        // three, with row 5 unscored: from the first row 2, 4, 6 | 8, NaN, 12 | 14;
        // re-anchored 0, 2, 4 | 0, NaN, 4 | 0.
        let mut log = FlightLog::new((0..8).map(|k| f64::from(k) * 0.01).collect());
        log.set(Column::GapSteps, vec![0.0; 8]);
        log.set(Column::Yaw, vec![0.0; 8]);
        let yaw = |k: usize| if k == 5 { f32::NAN } else { 2.0 * k as f32 };
        let outputs = Outputs { attitude_deg: (0..8).map(|k| [0.0, 0.0, yaw(k)]).collect(), commands: vec![] };
        let segments = Segments { start: 1, steps: 3 };
        let got = errors(Signal::YawPerSegment, &outputs, &log, &stack, segments).unwrap();
        let want = [0.0, 0.0, 2.0, 4.0, 0.0, f32::NAN, 4.0, 0.0];
        assert!(got.iter().zip(want).all(|(g, w)| g == &w || (g.is_nan() && w.is_nan())), "{got:?}");
        // The drift's RMSE from the first row grows with the flight; re-anchored it does not.
        let mut scores = Scores::default();
        scores.score(&[Signal::Yaw, Signal::YawPerSegment], &outputs, &log, &stack, segments);
        let (from_start, anchored) = (scores.stat(Signal::Yaw).unwrap(), scores.stat(Signal::YawPerSegment).unwrap());
        // Segments √((0 + 4 + 16) / 3) and √((0 + 16) / 2); the last (one row of three) dropped.
        let expected = ((20.0_f64 / 3.0).sqrt() + 8.0_f64.sqrt()) / 2.0;
        assert!((anchored.mean - expected).abs() < 1e-5 && anchored.segments == 2, "{anchored:?}");
        assert!(from_start.mean > 2.0 * anchored.mean, "{from_start:?}");
    }
}
