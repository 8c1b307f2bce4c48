//! The real dataset: recorded logs imported, labelled by the replayed baseline, split by log.

mod common;

use std::path::Path;

use datagen::config;
use datagen::dataset::{Group, Manifest, Split};
use datagen::log::{Column, FlightLog};
use datagen::real::{RealSplit, build, recorded_logs};
use snn_infer::stack::StackConfig;

fn stack() -> StackConfig {
    config::load(&common::config("stack.toml"), &[]).unwrap()
}

fn rmse(a: &[f32], b: &[f32]) -> f64 {
    let skip = 100;
    let sum: f64 = a.iter().zip(b).skip(skip).map(|(x, y)| f64::from(x - y).powi(2)).sum();
    (sum / (a.len() - skip) as f64).sqrt()
}

#[test]
fn the_real_logs_become_a_dataset_split_by_log() {
    let Some(folder) = common::airpulse_dir("the_real_logs_become_a_dataset_split_by_log") else { return };
    let out = common::scratch("real-dataset").join("real");
    let mapping = common::config("airpulse.toml");
    let names: Vec<String> =
        recorded_logs(&folder).unwrap().iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(names.len(), 3);
    let split = RealSplit { validation: vec![names[1].clone()], test: vec![names[0].clone()], ..RealSplit::default() };
    let summary = build(&folder, &mapping, &stack(), &split, false, &out).unwrap();
    assert_eq!(summary.generation.flights, 3);
    assert!(summary.skipped.is_empty());

    let manifest = Manifest::load(&out).unwrap();
    assert!(manifest.config.is_none());
    let source = manifest.recorded.as_ref().unwrap();
    assert_eq!(source.logs.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>(), names);
    let splits: Vec<Split> = manifest.flights.iter().map(|f| f.split).collect();
    assert_eq!(splits, vec![Split::Test, Split::Validation, Split::Train]);
    for entry in &manifest.flights {
        assert_eq!(entry.group, Group::Real);
        let recorded = entry.recorded.as_ref().unwrap();
        let labels = FlightLog::read(&out.join(&entry.file)).unwrap();
        let onboard = FlightLog::read(&out.join(&recorded.onboard)).unwrap();
        assert_eq!(labels.len(), onboard.len());
        // The labels are the replayed stack, which reproduces the onboard filter.
        for column in [Column::Roll, Column::Pitch] {
            let e = rmse(labels.get(column).unwrap(), onboard.get(column).unwrap());
            assert!(e < 1.0, "{}: {} RMSE {e:.3}° against onboard", recorded.source, column.name());
        }
        assert_eq!(labels.get(Column::GyroY), onboard.get(Column::GyroY));
        // Every log, with or without a CPG phase, has a wingbeat the slow yaw rate can use.
        let period = datagen::wingbeat::period_rows(&labels).unwrap();
        assert!((20..=40).contains(&period), "{}: wingbeat of {period} rows", recorded.source);
        let (frequency, expected) = (entry.frequency_hz[0], 1.0 / (period as f32 * 0.01));
        assert!((frequency - expected).abs() < 1e-4);
        if recorded.source.contains("strokvel") {
            assert_eq!(entry.scenario, "stroke_velocity");
            // No offset CPG: the replay's free-running CPG is not kept as a label.
            assert!(labels.get(Column::CpgPhase).is_none() && labels.get(Column::PwmLeft).is_none());
        } else {
            assert!(labels.get(Column::CpgPhase).is_some());
        }
    }

    // Same inputs: nothing to redo. Other splits: refused, not overwritten.
    let again = build(&folder, &mapping, &stack(), &split, false, &out).unwrap();
    assert_eq!(again.generation.reused, 3);
    let error = build(&folder, &mapping, &stack(), &RealSplit::default(), false, &out).unwrap_err().to_string();
    assert!(error.contains("holds a dataset made from other logs, mapping, stack or splits"), "{error}");

    // A validation tail of 12 s: of the training logs (19.9 s and 79 s) only the one at
    // least twice as long is cut, into its first 67 s (training) and its last 12 s
    // (validation), each exactly the rows of the whole log's labels and onboard values.
    let tailed = out.with_file_name("real-tail");
    let tail = RealSplit { test: vec![names[0].clone()], validation_tail_s: 12.0, ..RealSplit::default() };
    let summary = build(&folder, &mapping, &stack(), &tail, false, &tailed).unwrap();
    let parts: Vec<(&str, Split)> = summary.flights.iter().map(|(log, _, split)| (log.as_str(), *split)).collect();
    let expected = [(0, Split::Test), (1, Split::Train), (2, Split::Train), (2, Split::Validation)];
    assert_eq!(parts, expected.map(|(i, split)| (names[i].as_str(), split)));
    let manifest = Manifest::load(&tailed).unwrap();
    for (whole, kind) in [("flights/0002.csv", "labels"), ("onboard/0002.csv", "onboard")] {
        let whole = FlightLog::read(&out.join(whole)).unwrap();
        let (head, last) = (&manifest.flights[2], &manifest.flights[3]);
        let file = |e: &datagen::dataset::FlightEntry| {
            if kind == "labels" { e.file.clone() } else { e.recorded.as_ref().unwrap().onboard.clone() }
        };
        let (head, last) =
            (FlightLog::read(&tailed.join(file(head))).unwrap(), FlightLog::read(&tailed.join(file(last))).unwrap());
        let cut = whole.len() - 1200;
        assert_eq!((head.len(), last.len()), (cut, 1200), "{kind}");
        assert_eq!(head.time_s(), &whole.time_s()[..cut]);
        assert_eq!(last.time_s(), &whole.time_s()[cut..]);
        for column in whole.columns() {
            assert_eq!(head.get(column), Some(&whole.get(column).unwrap()[..cut]), "{kind} {}", column.name());
            assert_eq!(last.get(column), Some(&whole.get(column).unwrap()[cut..]), "{kind} {}", column.name());
        }
    }
    let duration = |i: usize| manifest.flights[i].duration_s;
    let whole_s = Manifest::load(&out).unwrap().flights[2].duration_s;
    // 1200 rows at 100 Hz span 12 s and the gaps among them.
    assert!(duration(3) >= 12.0 && (duration(2) + duration(3) - whole_s).abs() < 0.02, "{manifest:?}");
    let negative = RealSplit { validation_tail_s: -1.0, ..RealSplit::default() };
    let error = build(&folder, &mapping, &stack(), &negative, false, &out.with_file_name("real-bad")).unwrap_err();
    assert!(error.to_string().contains("validation tail of -1 s: expected a finite length ≥ 0 s"), "{error}");
}

/// A recorded log cut to its first `lines` lines.
fn truncated(from: &Path, to: &Path, lines: usize) {
    let text = std::fs::read_to_string(from).unwrap();
    let cut: Vec<&str> = text.lines().take(lines).collect();
    std::fs::write(to, cut.join("\n") + "\n").unwrap();
}

#[test]
fn unusable_logs_are_refused_or_listed() {
    let Some(folder) = common::airpulse_dir("unusable_logs_are_refused_or_listed") else { return };
    let scratch = common::scratch("real-unusable");
    let logs = scratch.join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let mapping = common::config("airpulse.toml");
    let stack = stack();

    let empty = build(&logs, &mapping, &stack, &RealSplit::default(), false, &scratch.join("a")).unwrap_err();
    assert!(empty.to_string().contains("holds no recorded logs (*.csv)"), "{empty}");

    let recorded = recorded_logs(&folder).unwrap();
    let good = recorded.iter().find(|p| p.to_string_lossy().contains("strokvel")).unwrap();
    let good_name = good.file_name().unwrap().to_string_lossy().into_owned();
    std::fs::copy(good, logs.join(&good_name)).unwrap();
    // The first 2 s of a log: the wings are still parked or just starting.
    let short_name = good_name.replace("trial2", "trial9");
    truncated(good, &logs.join(&short_name), 200);
    let error = build(&logs, &mapping, &stack, &RealSplit::default(), false, &scratch.join("b")).unwrap_err();
    let message = error.to_string();
    assert!(message.contains(&short_name) && message.contains("cannot be trained on"), "{message}");
    assert!(!scratch.join("b").join("manifest.toml").exists());

    let summary = build(&logs, &mapping, &stack, &RealSplit::default(), true, &scratch.join("c")).unwrap();
    assert_eq!(summary.generation.flights, 1);
    assert_eq!(summary.skipped.len(), 1);
    assert!(summary.skipped[0].log.ends_with(&short_name));

    let unknown = RealSplit { test: vec!["nope.csv".to_owned()], ..RealSplit::default() };
    let error = build(&logs, &mapping, &stack, &unknown, true, &scratch.join("d")).unwrap_err().to_string();
    assert!(error.contains("--test \"nope.csv\" is not one of its logs"), "{error}");
}

#[test]
fn augmented_variants_come_from_the_training_flights_only_and_are_recorded() {
    let Some(folder) = common::airpulse_dir("augmented_variants_come_from_the_training_flights_only_and_are_recorded")
    else {
        return;
    };
    let out = common::scratch("real-augmented");
    let mapping = common::config("airpulse.toml");
    let names: Vec<String> =
        recorded_logs(&folder).unwrap().iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
    let augment = datagen::augment::AugmentConfig {
        variants: 2,
        seed: 5,
        tilt_max_deg: 20.0,
        heading_max_deg: 10.0,
        gyro_bias_dps: 0.5,
        acc_bias_g: 0.01,
        gain_error: 0.02,
        noise_lsb: 1.0,
        frequency_hz: Some([2.0, 4.5]),
    };
    // The second log validates in full; the third's last 12 s validate, its head trains.
    let split = RealSplit {
        validation: vec![names[1].clone()],
        test: vec![names[0].clone()],
        validation_tail_s: 12.0,
        augment: Some(augment.clone()),
    };
    let summary = build(&folder, &mapping, &stack(), &split, false, &out.join("a")).unwrap();
    let manifest = Manifest::load(&out.join("a")).unwrap();
    assert_eq!(manifest.recorded.as_ref().unwrap().augment.as_ref(), Some(&augment));
    // Test, validation, the training head and its 2 variants, the validation tail.
    assert_eq!(summary.generation.flights, 6);
    let variants: Vec<_> =
        manifest.flights.iter().filter(|f| f.recorded.as_ref().unwrap().augmentation.is_some()).collect();
    assert_eq!(variants.len(), 2);
    let head = manifest
        .flights
        .iter()
        .find(|f| f.split == Split::Train && f.recorded.as_ref().unwrap().augmentation.is_none())
        .unwrap();
    for entry in variants {
        let recorded = entry.recorded.as_ref().unwrap();
        let variant = recorded.augmentation.unwrap();
        assert_eq!((recorded.source.as_str(), entry.split), (names[2].as_str(), Split::Train));
        // Its wingbeat is the drawn one: the time scaling's frequency, found again in the labels.
        let labels = FlightLog::read(&out.join("a").join(&entry.file)).unwrap();
        let inputs = FlightLog::read(&out.join("a").join(&recorded.onboard)).unwrap();
        assert_eq!(labels.len(), inputs.len());
        let frequency_hz = entry.frequency_hz[0];
        assert!((2.0..=4.5).contains(&frequency_hz), "{entry:?}");
        assert!((frequency_hz - head.frequency_hz[0] * variant.time_scale).abs() < 1e-4);
        let found_hz = 1.0 / (datagen::wingbeat::period_rows_fractional(&labels).unwrap() as f32 * 0.01);
        assert!((found_hz / frequency_hz - 1.0).abs() < 0.05, "{found_hz} Hz for {frequency_hz} Hz");
        assert!((entry.duration_s * variant.time_scale / head.duration_s - 1.0).abs() < 0.02, "{entry:?}");
    }
    // The same config draws the same flights.
    build(&folder, &mapping, &stack(), &split, false, &out.join("b")).unwrap();
    for entry in &manifest.flights {
        let read = |d: &str| std::fs::read(out.join(d).join(&entry.file)).unwrap();
        assert!(read("a") == read("b"), "{} differs", entry.file);
    }
    let bad = RealSplit { augment: Some(datagen::augment::AugmentConfig { tilt_max_deg: -1.0, ..augment }), ..split };
    let error = build(&folder, &mapping, &stack(), &bad, false, &out.join("c")).unwrap_err().to_string();
    assert!(error.contains("augmentation: tilt_max_deg = -1: expected a finite value ≥ 0"), "{error}");
}
