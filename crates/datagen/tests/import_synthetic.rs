//! The importer on a synthetic AirPulse-format log whose true rates are known: packet
//! groups stamped apart, the logger's int16/100 gyro wrap, a start-up row and a gap.

mod common;

use common::synthetic::{DROPPED, ROWS, Tracking, fly, round2, write_recorded};
use datagen::config;
use datagen::import::import;
use datagen::imu::logger_storage_dps;
use datagen::log::{Column, FlightLog};
use datagen::mapping::Mapping;
use snn_infer::stack::StackConfig;

#[test]
fn recovers_true_rates_joins_by_timestamp_and_marks_the_gap() {
    let stack_path = common::config("stack.toml");
    let stack: StackConfig = config::load(&stack_path, &[]).unwrap();
    let flight = fly(&stack, Tracking::Pitch);
    let dir = common::scratch("import-synthetic");
    let recorded = dir.join("A_offset_0.6_0.55_0.05_trial1.csv");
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
