//! The importer on a synthetic AirPulse-format log whose true rates are known: packet
//! groups stamped apart, the logger's int16/100 gyro wrap, a start-up row and a gap.

mod common;

use common::synthetic::{DROPPED, PACKETS, ROWS, Tracking, fly, packets, round2, stamp, write_recorded};
use datagen::config;
use datagen::import::import;
use datagen::imu::logger_storage_dps;
use datagen::log::{Column, FlightLog};
use datagen::mapping::Mapping;
use datagen::validation::Verdict;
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

#[test]
fn one_timestamp_per_row_imports_as_the_same_signals_in_pairs() {
    let stack_path = common::config("stack.toml");
    let stack: StackConfig = config::load(&stack_path, &[]).unwrap();
    let flight = fly(&stack, Tracking::Pitch);
    let names: Vec<&str> = PACKETS.iter().flat_map(|p| p.iter().copied()).collect();
    // The same samples, every packet of a sample stamped alike, in both layouts.
    let (mut paired, mut single) = (String::new(), format!("time_ms,{}\n", names.join(",")));
    paired.push_str(&names.iter().map(|n| format!("{n}_x,{n}_y")).collect::<Vec<_>>().join(","));
    paired.push('\n');
    for k in 0..ROWS {
        let values: Vec<f32> = packets(&stack, &flight, k).concat();
        let t = stamp(k);
        paired.push_str(&values.iter().map(|v| format!("{t},{v}")).collect::<Vec<_>>().join(","));
        single.push_str(&format!("{t},{}", values.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",")));
        paired.push('\n');
        single.push('\n');
    }
    let dir = common::scratch("import-single-timestamp");
    let airpulse = std::fs::read_to_string(common::config("airpulse.toml")).unwrap();
    let mut imported = Vec::new();
    for (layout, csv, format) in [
        ("paired", paired, "format = \"paired_timestamps\""),
        ("single", single, "format = \"single_timestamp\"\ntimestamp_column = \"time_ms\""),
    ] {
        let folder = dir.join(layout);
        std::fs::create_dir_all(&folder).unwrap();
        let recorded = folder.join("A_offset_0.6_0.55_0.05_trial1.csv");
        std::fs::write(&recorded, csv).unwrap();
        let mapping_path = folder.join("mapping.toml");
        std::fs::write(&mapping_path, airpulse.replacen("format = \"paired_timestamps\"", format, 1)).unwrap();
        let mapping = Mapping::load(&mapping_path).unwrap();
        let (log, report) = import(&recorded, &mapping_path, &mapping, &stack, None).unwrap();
        assert_eq!(report.experiment, "pitch_offset", "{layout}");
        assert!(report.validation.fits(), "{layout}: {}", report.validation.summary());
        imported.push(log);
    }
    // The start-up row is skipped in both; every sample is there.
    assert_eq!(imported[0].len(), ROWS - 1);
    assert_eq!(imported[0], imported[1]);

    // A logger that does not record the RLS means: the pitch PID is checked against the RLS
    // replayed from the logged attitude, and agrees as well.
    let folder = dir.join("paired");
    let without_rls: String = std::fs::read_to_string(folder.join("mapping.toml"))
        .unwrap()
        .lines()
        .filter(|l| !l.contains("_rls_deg = "))
        .map(|l| format!("{l}\n"))
        .collect();
    let mapping_path = folder.join("without-rls.toml");
    std::fs::write(&mapping_path, without_rls).unwrap();
    let mapping = Mapping::load(&mapping_path).unwrap();
    let recorded = folder.join("A_offset_0.6_0.55_0.05_trial1.csv");
    let (log, report) = import(&recorded, &mapping_path, &mapping, &stack, None).unwrap();
    assert!(log.get(Column::PitchRls).is_none());
    let offset = report.validation.checks.iter().find(|c| c.column == Column::OffsetPitch).unwrap();
    assert_eq!(offset.verdict, Verdict::Agrees, "{}", report.validation.summary());
    assert!(offset.against.contains("the replayed pitch_rls_deg"), "{}", offset.against);
    std::fs::remove_dir_all(&dir).unwrap();
}
