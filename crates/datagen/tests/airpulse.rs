//! The three real AirPulse logs import and replay, and the replay reproduces the onboard
//! stack. Needs the real logs (`datagen::testing::airpulse_dir`); skipped loudly without them.

mod common;

use datagen::config;
use datagen::import::{ImportReport, import};
use datagen::log::{Column, FlightLog};
use datagen::mapping::Mapping;
use datagen::replay::{ReplayReport, Start, replay};
use snn_infer::stack::StackConfig;

fn import_and_replay(test: &str, file: &str, overrides: &[&str]) -> Option<(FlightLog, ImportReport, ReplayReport)> {
    let dir = common::airpulse_dir(test)?;
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let stack: StackConfig = config::load(&common::config("stack.toml"), &overrides).unwrap();
    let mapping_path = common::config("airpulse.toml");
    let mapping = Mapping::load(&mapping_path).unwrap();
    let (log, import_report) = import(&dir.join(file), &mapping_path, &mapping, &stack, None).unwrap();
    let (_, replay_report) = replay(&log, &stack, Start::Logged).unwrap();
    Some((log, import_report, replay_report))
}

fn rmse(report: &ReplayReport, column: Column, chained: bool) -> f64 {
    let agreement = if chained { report.chained(column) } else { report.stage(column) };
    agreement.unwrap_or_else(|| panic!("{} not compared", column.name())).rmse
}

#[test]
fn pitch_offset_log_replays_within_targets() {
    let Some((log, import, replay)) =
        import_and_replay("pitch_offset_log_replays_within_targets", "A_offset_0.6_0.55_0.05_trial2.csv", &[])
    else {
        return;
    };
    assert_eq!(import.experiment, "pitch_offset");
    assert!(log.len() > 1900);
    let unwrap = import.unwrap.unwrap();
    assert!(unwrap.corrected_samples > 800, "{unwrap:?}");
    assert!(unwrap.median_residual_deg < 1.0, "{unwrap:?}");
    // Issue targets: Madgwick roll and pitch within 1°.
    assert!(rmse(&replay, Column::Roll, true) < 0.4);
    assert!(rmse(&replay, Column::Pitch, true) < 0.4);
    assert!(rmse(&replay, Column::Yaw, true) < 0.6);
    assert!(rmse(&replay, Column::PitchRls, true) < 0.7);
    assert!(rmse(&replay, Column::RollRls, true) < 0.5);
    // PID offset: 0.5° is the aim; derivative kicks at reference steps keep it at ≈ 0.6°.
    assert!(rmse(&replay, Column::OffsetPitch, false) < 0.7);
    assert!(rmse(&replay, Column::OffsetPitch, true) < 0.9);
    let cpg = import.cpg.unwrap();
    assert!(cpg.within_one_step_fraction > 0.9, "{cpg:?}");
    assert!((cpg.amplitude_deg - 64.4).abs() < 1.0, "{cpg:?}");
    assert!(rmse(&replay, Column::PwmLeft, false) < 20.0);
    assert!(rmse(&replay, Column::PwmRight, false) < 20.0);
}

#[test]
fn yaw_offset_log_replays_within_targets() {
    let Some((_, import, replay)) =
        import_and_replay("yaw_offset_log_replays_within_targets", "A_offset_0.15_0.0_0.0_trial5.csv", &[])
    else {
        return;
    };
    assert_eq!(import.experiment, "yaw_offset");
    assert!(rmse(&replay, Column::Roll, true) < 0.5);
    assert!(rmse(&replay, Column::Pitch, true) < 0.5);
    assert!(rmse(&replay, Column::OffsetYaw, false) < 0.02);
    assert!(rmse(&replay, Column::OffsetYaw, true) < 0.05);
    // No pitch channel in a yaw experiment.
    assert!(replay.chained(Column::OffsetPitch).is_none());
    // This flight's servos were calibrated differently: the fit finds the right center.
    assert_eq!(import.cpg.unwrap().center_us, [1400.0, 1640.0]);
}

#[test]
fn stroke_velocity_log_replays_with_its_gains() {
    let Some((log, import, replay)) = import_and_replay(
        "stroke_velocity_log_replays_with_its_gains",
        "A_strokvel_0.6_0.7_0.07_trial2.csv",
        &["pitch_pid.ki=0.7", "pitch_pid.kd=0.07"],
    ) else {
        return;
    };
    assert_eq!(import.experiment, "stroke_velocity");
    assert!(import.cpg.is_none() && log.get(Column::CpgPhase).is_none());
    assert!(rmse(&replay, Column::Roll, true) < 0.3);
    assert!(rmse(&replay, Column::Pitch, true) < 0.3);
    assert!(rmse(&replay, Column::OffsetPitch, false) < 0.5);
    // Pulses are not the offset CPG's here: not compared.
    assert!(replay.chained(Column::PwmLeft).is_none());
}

#[test]
fn real_logs_validate_with_the_gains_their_names_carry() {
    use datagen::import::GainSource;
    use datagen::mapping::{PidChannel, PidGains};
    use datagen::validation::Verdict;

    let pitch = PidChannel::Pitch;
    for (file, experiment, pid, gains, compared) in [
        // Roll and pitch, then RLS, reference, offset and pulses where the experiment has them.
        ("A_offset_0.6_0.55_0.05_trial2.csv", "pitch_offset", pitch, [0.6, 0.55, 0.05], 8),
        ("A_offset_0.15_0.0_0.0_trial5.csv", "yaw_offset", PidChannel::Yaw, [0.15, 0.0, 0.0], 6),
        // Not the stack's pitch gains (ki 0.55, kd 0.05).
        ("A_strokvel_0.6_0.7_0.07_trial2.csv", "stroke_velocity", pitch, [0.6, 0.7, 0.07], 6),
    ] {
        let Some((_, report, _)) = import_and_replay("real_logs_validate_with_the_gains_their_names_carry", file, &[])
        else {
            return;
        };
        assert_eq!(report.experiment, experiment);
        let used = report.gains.unwrap();
        let [kp, ki, kd] = gains;
        assert_eq!((used.pid, used.gains, used.source), (pid, PidGains { kp, ki, kd }, GainSource::FileName));
        assert!(report.validation.fits(), "{file}: {}", report.validation.summary());
        assert_eq!(report.validation.agreeing(), compared, "{file}: {:?}", report.validation);
        for check in &report.validation.checks {
            if let Some(a) = &check.agreement {
                assert!(a.rows > 400 && a.correlation.unwrap() > 0.97, "{file}: {check}");
            }
        }
        if experiment == "stroke_velocity" {
            // `Pitch_offset` is non-zero too, but no offset CPG reproduces the pulses.
            let (rejected, validation) = &report.rejected[0];
            assert_eq!(rejected, "pitch_offset");
            let mismatched: Vec<Column> = validation.mismatches().map(|c| c.column).collect();
            assert_eq!(mismatched, [Column::PwmLeft, Column::PwmRight]);
            let pulses = report.validation.checks.iter().find(|c| c.column == Column::PwmLeft).unwrap();
            assert!(matches!(pulses.verdict, Verdict::NotChecked(_)));
        } else {
            assert!(report.rejected.is_empty());
        }
    }
}

/// Over 5 s segments of a log (its first 3 s left out): the mean of `rate_dps` minus the
/// mean heading rate of the onboard Madgwick (its yaw's change over the segment).
fn segment_heading_errors(log: &FlightLog, rate_dps: &[f32]) -> Vec<f64> {
    let (yaw, time_s) = (log.get(Column::Yaw).unwrap(), log.time_s());
    let mut errors = Vec::new();
    let mut start = 300;
    while start + 500 <= log.len() {
        let end = start + 500;
        let turned: f64 = (start + 1..end).map(|k| f64::from(snn_infer::angle::wrap_deg(yaw[k] - yaw[k - 1]))).sum();
        let heading_dps = turned / (time_s[end - 1] - time_s[start]);
        let mean_dps = rate_dps[start + 1..end].iter().map(|r| f64::from(*r)).sum::<f64>() / (end - start - 1) as f64;
        errors.push(mean_dps - heading_dps);
        start = end;
    }
    errors
}

/// The robot's gyro z misses its heading rate by 14–15 °/s on the two logs whose wingbeat
/// cones (the roll swing is ~10% of the pitch swing there, 2% on the yaw-offset log); the
/// kinematic heading rate of the IMU ([`snn_infer::heading`]) stays within a few °/s on all
/// three: its error is the accelerometer's tilt against Madgwick's, not coning.
#[test]
fn the_imu_heading_rate_follows_the_onboard_heading_where_the_gyro_does_not() {
    let test = "the_imu_heading_rate_follows_the_onboard_heading_where_the_gyro_does_not";
    for (file, cones) in [
        ("A_offset_0.6_0.55_0.05_trial2.csv", true),
        ("A_offset_0.15_0.0_0.0_trial5.csv", false),
        ("A_strokvel_0.6_0.7_0.07_trial2.csv", true),
    ] {
        let Some((log, _, _)) = import_and_replay(test, file, &[]) else {
            return;
        };
        let stack: StackConfig = config::load(&common::config("stack.toml"), &[]).unwrap();
        let onboard = stack.onboard();
        let mut heading = snn_infer::heading::KinematicHeading::new(onboard.mounting, onboard.sample_period_s());
        let kinematic: Vec<f32> = (0..log.len()).map(|k| heading.update(&log.imu(k))).collect();
        let mean_abs = |rate: &[f32]| {
            let errors = segment_heading_errors(&log, rate);
            errors.iter().map(|e| e.abs()).sum::<f64>() / errors.len() as f64
        };
        let (ours, gyro) = (mean_abs(&kinematic), mean_abs(log.get(Column::GyroZ).unwrap()));
        assert!(ours < 7.0, "{file}: kinematic heading rate off by {ours:.2} °/s per segment");
        if cones {
            assert!(gyro > 10.0 && ours < 0.5 * gyro, "{file}: kinematic {ours:.2} °/s, gyro z {gyro:.2} °/s");
        } else {
            assert!(gyro < 2.0 && ours < 2.0, "{file}: kinematic {ours:.2} °/s, gyro z {gyro:.2} °/s");
        }
    }
}
