//! `datagen replay`: the baseline stack over a log's IMU columns, compared with what the
//! robot computed onboard.
//!
//! Two comparisons per channel. *Chained*: the whole stack runs from the IMU alone (only the
//! logged CPG phase and amplitude are imposed), as it would onboard. *Stage*: each block is
//! fed the onboard values of its inputs (RLS ← logged attitude, PID ← logged RLS and yaw,
//! PWM ← logged offsets), which checks the block by itself. Rows of the first second (the
//! filters' state before the log began is unknown) and rows right after a gap (the attitude
//! is re-anchored to the logged one there) are not compared.

use snn_infer::angle::wrap_deg;
use snn_infer::cpg::Offsets;
use snn_infer::flight::ImuSample;
use snn_infer::flight::References;
use snn_infer::onboard::InvalidConfig;
use snn_infer::stack::{StackConfig, StackInput};

use crate::log::{Column, FlightLog};
use crate::metrics::{Agreement, agreement};

/// Rows skipped at the start of every comparison (1 s at 100 Hz).
pub const WARMUP_ROWS: usize = 100;

/// One compared channel.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelAgreement {
    pub column: Column,
    pub agreement: Agreement,
}

/// The replay's comparisons with the onboard values.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ReplayReport {
    pub chained: Vec<ChannelAgreement>,
    pub stages: Vec<ChannelAgreement>,
}

impl ReplayReport {
    /// The chained agreement of one channel.
    pub fn chained(&self, column: Column) -> Option<&Agreement> {
        self.chained.iter().find(|c| c.column == column).map(|c| &c.agreement)
    }

    /// The stage agreement of one channel.
    pub fn stage(&self, column: Column) -> Option<&Agreement> {
        self.stages.iter().find(|c| c.column == column).map(|c| &c.agreement)
    }
}

fn is_angle(column: Column) -> bool {
    matches!(column, Column::Yaw | Column::TrueYaw)
}

fn compare(replayed: &FlightLog, onboard: &FlightLog, column: Column, rows: &[usize]) -> Option<ChannelAgreement> {
    let (ours, theirs) = (replayed.get(column)?, onboard.get(column)?);
    let error = |a: f32, b: f32| {
        if is_angle(column) { wrap_deg(a - b) } else { a - b }
    };
    let agreement = agreement(ours, theirs, rows.iter().copied(), error)?;
    Some(ChannelAgreement { column, agreement })
}

/// Where the replayed attitude filter starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Start {
    /// From the first row's logged attitude when the log has one (real logs began mid-run).
    #[default]
    Logged,
    /// From level, as the firmware boots (how simulated flights were labelled).
    Level,
}

/// Runs the stack over `log`; returns the replayed log (see [`replay_stack`]) and its
/// comparisons with the onboard values the log holds.
pub fn replay(log: &FlightLog, stack: &StackConfig, start: Start) -> Result<(FlightLog, ReplayReport), InvalidConfig> {
    let replayed = replay_stack(log, stack, start)?;
    let report = compare_with_onboard(log, &replayed, stack);
    Ok((replayed, report))
}

/// The baseline's view of a flight: the input's IMU, references, CPG state and ground
/// truth, with every stack output (attitude, yaw-rate target, slow means, offsets, pulses)
/// recomputed from the IMU. This is how flights get their labels.
pub fn replay_stack(log: &FlightLog, stack: &StackConfig, start: Start) -> Result<FlightLog, InvalidConfig> {
    let n = log.len();
    let gyro = log.vectors(Column::GYRO).expect("canonical logs have gyro");
    let acc = log.vectors(Column::ACC).expect("canonical logs have an accelerometer");
    let gaps = log.gap_steps();
    let onboard_attitude = log.vectors(Column::ATTITUDE);
    let (ref_pitch, ref_yaw) = (log.get(Column::RefPitch), log.get(Column::RefYaw));
    let references = |k: usize| References { pitch_deg: ref_pitch.map(|r| r[k]), yaw_deg: ref_yaw.map(|r| r[k]) };
    let cpg_state = log.get(Column::CpgPhase).zip(log.get(Column::CpgAmplitude));

    let initial_attitude = match (start, &onboard_attitude) {
        (Start::Logged, Some(attitude)) => attitude[0],
        _ => [0.0; 3],
    };
    let mut baseline = stack.init(initial_attitude)?;
    let mut outputs = Vec::with_capacity(n);
    for k in 0..n {
        if gaps[k] > 0 {
            baseline.skip(gaps[k]);
        }
        if let Some((phase, amplitude)) = cpg_state {
            baseline.cpg_mut().set_state(phase[k], amplitude[k]);
        }
        let imu = ImuSample { gyro_dps: gyro[k], acc_g: acc[k] };
        let mut output = baseline.step(&StackInput { imu, references: references(k) });
        if let (true, Some(attitude)) = (gaps[k] > 0, &onboard_attitude) {
            baseline.reanchor(attitude[k]);
            output.attitude_deg = attitude[k];
        }
        outputs.push(output);
    }

    let mut replayed = FlightLog::new(log.time_s().to_vec());
    let carried =
        [Column::GapSteps, Column::RefPitch, Column::RefYaw, Column::TrueRoll, Column::TruePitch, Column::TrueYaw];
    for column in Column::GYRO.into_iter().chain(Column::ACC).chain(carried) {
        if let Some(values) = log.get(column) {
            replayed.set(column, values.to_vec());
        }
    }
    let series = |f: &dyn Fn(&snn_infer::stack::StackOutput) -> f32| outputs.iter().map(f).collect::<Vec<f32>>();
    for (i, column) in Column::ATTITUDE.into_iter().enumerate() {
        replayed.set(column, series(&|o| o.attitude_deg[i]));
    }
    replayed.derive_yaw_rate_target(stack.sample_period_s());
    replayed.set(Column::PitchRls, series(&|o| o.slow.pitch_deg));
    replayed.set(Column::RollRls, series(&|o| o.slow.roll_deg));
    replayed.set(Column::OffsetPitch, series(&|o| o.offsets.pitch_deg));
    replayed.set(Column::OffsetYaw, series(&|o| o.offsets.yaw_deg));
    replayed.set(Column::CpgPhase, series(&|o| o.cpg_phase_rad));
    replayed.set(
        Column::CpgAmplitude,
        match cpg_state {
            Some((_, amplitude)) => amplitude.to_vec(),
            None => vec![stack.cpg.amplitude_deg; n],
        },
    );
    replayed.set(Column::PwmLeft, series(&|o| o.pulses.left_us));
    replayed.set(Column::PwmRight, series(&|o| o.pulses.right_us));
    Ok(replayed)
}

fn compare_with_onboard(log: &FlightLog, replayed: &FlightLog, stack: &StackConfig) -> ReplayReport {
    let compared = compared_rows(log);
    let flapping = flapping_rows(log, &compared);
    let mut report = ReplayReport::default();
    let chained_columns = [
        Column::Roll,
        Column::Pitch,
        Column::Yaw,
        Column::YawRateTarget,
        Column::PitchRls,
        Column::RollRls,
        Column::OffsetPitch,
        Column::OffsetYaw,
    ];
    report.chained.extend(chained_columns.iter().filter_map(|&c| compare(replayed, log, c, &compared)));
    report
        .chained
        .extend([Column::PwmLeft, Column::PwmRight].iter().filter_map(|&c| compare(replayed, log, c, &flapping)));

    let stages = replay_stages(log, stack);
    report.stages.extend(
        [Column::PitchRls, Column::RollRls, Column::OffsetPitch, Column::OffsetYaw]
            .iter()
            .filter_map(|&c| compare(&stages, log, c, &compared)),
    );
    report
        .stages
        .extend([Column::PwmLeft, Column::PwmRight].iter().filter_map(|&c| compare(&stages, log, c, &flapping)));
    report
}

/// The rows compared with the onboard values: after the first [`WARMUP_ROWS`], not right
/// after a gap.
pub(crate) fn compared_rows(log: &FlightLog) -> Vec<usize> {
    let gaps = log.gap_steps();
    (WARMUP_ROWS..log.len()).filter(|&k| gaps[k] == 0).collect()
}

/// The rows of `compared` where pulses mean something: while flapping, with the CPG phase
/// the robot had (none without one).
pub(crate) fn flapping_rows(log: &FlightLog, compared: &[usize]) -> Vec<usize> {
    match log.get(Column::CpgPhase).zip(log.get(Column::CpgAmplitude)) {
        Some((_, amplitude)) => compared.iter().copied().filter(|&k| amplitude[k] > 0.0).collect(),
        None => Vec::new(),
    }
}

/// Each block fed the logged values of its inputs, with the onboard timing (the control
/// half works on the previous row's attitude and references).
pub(crate) fn replay_stages(log: &FlightLog, stack: &StackConfig) -> FlightLog {
    let n = log.len();
    let gaps = log.gap_steps();
    let mut stages = FlightLog::new(log.time_s().to_vec());
    let previous = |k: usize| k.saturating_sub(1);

    // Madgwick's only input is the IMU: its stage is the chained replay's attitude, started
    // from the first logged attitude and re-anchored to it after gaps as onboard (a real log
    // begins mid-run); a loaded stack config is valid, so the replay runs.
    if let Ok(replayed) = replay_stack(log, stack, Start::Logged) {
        for column in Column::ATTITUDE {
            stages.set(column, replayed.get(column).expect("the replay sets the attitude").to_vec());
        }
    }
    if let Some(attitude) = log.vectors(Column::ATTITUDE) {
        let mut slow = stack.slow_attitude(attitude[0]);
        let (mut pitch, mut roll) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for k in 0..n {
            if gaps[k] > 0 {
                slow.advance(gaps[k]);
            }
            let means = slow.update(attitude[previous(k)]);
            pitch.push(means.pitch_deg);
            roll.push(means.roll_deg);
        }
        stages.set(Column::PitchRls, pitch);
        stages.set(Column::RollRls, roll);
    }

    // The pitch PID is fed the logged RLS mean, else (a logger that does not record it) the
    // RLS replayed from the logged attitude above.
    let pitch_mean = log.get(Column::PitchRls).or(stages.get(Column::PitchRls)).map(<[f32]>::to_vec);
    let pitch_inputs = log.get(Column::RefPitch).zip(pitch_mean.as_deref());
    let yaw_inputs = log.get(Column::RefYaw).zip(log.get(Column::Yaw));
    if pitch_inputs.is_some() || yaw_inputs.is_some() {
        let mut pid = stack.offset_pid();
        let (mut pitch, mut yaw) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for k in 0..n {
            let references = References {
                pitch_deg: pitch_inputs.map(|(r, _)| r[previous(k)]),
                yaw_deg: yaw_inputs.map(|(r, _)| r[previous(k)]),
            };
            let pitch_mean = pitch_inputs.map_or(0.0, |(_, m)| m[k]);
            let yaw_now = yaw_inputs.map_or(0.0, |(_, y)| y[previous(k)]);
            let offsets = pid.update(references, pitch_mean, yaw_now);
            pitch.push(offsets.pitch_deg);
            yaw.push(offsets.yaw_deg);
        }
        if pitch_inputs.is_some() {
            stages.set(Column::OffsetPitch, pitch);
        }
        if yaw_inputs.is_some() {
            stages.set(Column::OffsetYaw, yaw);
        }
    }

    if let Some((phase, amplitude)) = log.get(Column::CpgPhase).zip(log.get(Column::CpgAmplitude)) {
        let zeros = vec![0.0; n];
        let pitch = log.get(Column::OffsetPitch).unwrap_or(&zeros);
        let yaw = log.get(Column::OffsetYaw).unwrap_or(&zeros);
        let mut cpg = stack.cpg();
        let (mut left, mut right) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for k in 0..n {
            cpg.set_state(phase[k], amplitude[k]);
            let pulses = stack.servos.pulses(cpg.strokes(Offsets { pitch_deg: pitch[k], yaw_deg: yaw[k] }));
            left.push(pulses.left_us);
            right.push(pulses.right_us);
        }
        stages.set(Column::PwmLeft, left);
        stages.set(Column::PwmRight, right);
    }
    stages
}
