//! The importer on a synthetic AirPulse-format log whose true rates are known: packet
//! groups stamped apart, the logger's int16/100 gyro wrap, a start-up row and a gap.

mod common;

use std::f32::consts::PI;

use datagen::config;
use datagen::import::import;
use datagen::imu::logger_storage_dps;
use datagen::log::{Column, FlightLog};
use datagen::mapping::Mapping;
use snn_infer::stack::StackConfig;

const ROWS: usize = 600;
const DROPPED: [usize; 3] = [300, 301, 302];

fn round2(v: f32) -> f32 {
    (v * 100.0).round() / 100.0
}

struct Flight {
    /// True body rates, deg/s, and specific force, g.
    gyro: Vec<[f32; 3]>,
    acc: Vec<[f32; 3]>,
    /// What the robot logged: FC-frame Euler angles (roll_6, pitch_6, yaw_6).
    fc_euler: Vec<[f32; 3]>,
}

fn fly(stack: &StackConfig) -> Flight {
    let mut estimator = stack.attitude_estimator([0.0, -20.0, 40.0]);
    let (mut gyro, mut acc, mut fc_euler) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..ROWS {
        let phase = 2.0 * PI * 3.25 * k as f32 * 0.01;
        // Wingbeat pitch-rate swings of ±1200 °/s: wraps up to twice.
        let rates = [150.0 * (phase + 1.0).sin(), 1200.0 * phase.sin(), 80.0 * (0.3 * phase).cos()];
        let pitch = (-20.0 + 25.0 * phase.cos()).to_radians();
        let force = [-pitch.sin(), 0.05 * phase.sin(), pitch.cos()];
        let attitude = estimator.update(rates, force);
        gyro.push(rates);
        acc.push(force);
        fc_euler.push(stack.mounting.fc_euler_from_body(attitude));
    }
    Flight { gyro, acc, fc_euler }
}

/// Writes the flight in the AirPulse layout: IMU, attitude and control packets, the
/// attitude packet of each sample one CSV row late, one start-up row, three IMU samples lost.
fn write_recorded(stack: &StackConfig, flight: &Flight) -> String {
    let groups: [&[&str]; 3] = [
        &["wx", "wy", "wz", "ax", "ay", "az"],
        &["roll_6", "pitch_6", "yaw_6"],
        &[
            "Target_pitch",
            "Pitch_offset",
            "LRS_pitch",
            "LRS_roll",
            "Roll_offset",
            "Target_roll",
            "Pitch_p",
            "pwm1",
            "pwm2",
        ],
    ];
    let mut csv = String::new();
    let header: Vec<String> =
        groups.iter().flat_map(|g| g.iter()).flat_map(|n| [format!("{n}_x"), format!("{n}_y")]).collect();
    csv.push_str(&header.join(","));
    csv.push('\n');
    let stamp = |k: usize| 1_758_000_000_000.0_f64 + 10.0 * k as f64 + 0.3125;
    let imu_row = |k: usize| -> Vec<f32> {
        let fc_gyro = stack.mounting.fc_from_body(flight.gyro[k]).map(|v| logger_storage_dps(round2(v)));
        let fc_acc = stack.mounting.fc_from_body(flight.acc[k]).map(round2);
        [fc_gyro, fc_acc].concat()
    };
    let attitude_row = |k: usize| flight.fc_euler[k].map(round2).to_vec();
    let control_row = |_k: usize| vec![-30.0, -5.0, -20.0, 1.0, 0.0, 0.0, 0.0, 1400.0, 1600.0];
    // Start-up row: garbage that must be skipped.
    let startup: Vec<String> = header.iter().map(|_| "7".to_owned()).collect();
    csv.push_str(&startup.join(","));
    csv.push('\n');
    for row in 0..=ROWS {
        let mut cells: Vec<String> = Vec::new();
        let mut push = |k: Option<usize>, values: Option<Vec<f32>>, width: usize| match (k, values) {
            (Some(k), Some(values)) => {
                for v in values {
                    cells.push(format!("{}", stamp(k)));
                    cells.push(format!("{v}"));
                }
            }
            _ => cells.extend(std::iter::repeat_n(String::new(), 2 * width)),
        };
        let imu_k = (row < ROWS && !DROPPED.contains(&row)).then_some(row);
        push(imu_k, imu_k.map(imu_row), 6);
        let attitude_k = row.checked_sub(1);
        push(attitude_k, attitude_k.map(attitude_row), 3);
        let control_k = (row < ROWS).then_some(row);
        push(control_k, control_k.map(control_row), 9);
        csv.push_str(&cells.join(","));
        csv.push('\n');
    }
    csv
}

#[test]
fn recovers_true_rates_joins_by_timestamp_and_marks_the_gap() {
    let stack_path = common::config("stack.toml");
    let stack: StackConfig = config::load(&stack_path, &[]).unwrap();
    let flight = fly(&stack);
    let dir = common::scratch("import-synthetic");
    let recorded = dir.join("recorded.csv");
    std::fs::write(&recorded, write_recorded(&stack, &flight)).unwrap();

    let mapping_path = common::config("airpulse.toml");
    let mapping = Mapping::load(&mapping_path).unwrap();
    let (log, report) = import(&recorded, &mapping_path, &mapping, &stack, None).unwrap();
    assert_eq!(report.experiment, "pitch_offset");
    // Sample 0 is the skipped start-up row's neighbour: rows 0..ROWS minus the three lost.
    assert_eq!(log.len(), ROWS - DROPPED.len());
    assert_eq!(report.gaps, 1);
    assert_eq!(report.missing_samples, 3);
    let gaps = log.gap_steps();
    assert_eq!(gaps.iter().filter(|g| **g > 0).count(), 1);
    let gap_row = gaps.iter().position(|g| *g == 3).unwrap();
    assert!((log.time_s()[gap_row] - 3.03).abs() < 1e-9, "gap before t = {}", log.time_s()[gap_row]);

    let wrapped_true = (0..ROWS)
        .filter(|k| !DROPPED.contains(k))
        .filter(|&k| flight.gyro[k].iter().any(|v| (logger_storage_dps(round2(*v)) - round2(*v)).abs() > 1.0))
        .count();
    let unwrap = report.unwrap.as_ref().unwrap();
    assert_eq!(unwrap.corrected_samples, wrapped_true);
    assert!(wrapped_true > 100, "the test flight must exercise the wrap ({wrapped_true})");

    let gyro = log.vectors(Column::GYRO).unwrap();
    let kept: Vec<usize> = (0..ROWS).filter(|k| !DROPPED.contains(k)).collect();
    for (row, &k) in kept.iter().enumerate() {
        for (axis, (got, truth)) in gyro[row].iter().zip(flight.gyro[k]).enumerate() {
            assert!((got - truth).abs() <= 0.006, "row {row} axis {axis}: {got} vs true {truth}");
        }
    }
    // Body-labelled attitude: roll = −pitch_6, pitch = roll_6.
    let roll = log.get(Column::Roll).unwrap();
    assert!((roll[10] + round2(flight.fc_euler[10][1])).abs() < 1e-6);

    // The canonical file reads back to the same log.
    let out = dir.join("canonical.csv");
    log.write(&out).unwrap();
    assert_eq!(FlightLog::read(&out).unwrap(), log);
    std::fs::remove_dir_all(&dir).unwrap();
}
