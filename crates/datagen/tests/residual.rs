//! Residual injection: what a flight's IMU gets from a residual library, the refusals, and the
//! residuals of the real logs (those need them, `datagen::testing::airpulse_dir`; skipped
//! loudly without them).

mod common;

use datagen::dataset::{self, DatasetConfig, Manifest, ResolvedConfig};
use datagen::log::{Column, FlightLog};
use datagen::mapping::Mapping;
use datagen::residual::{ResidualLibrary, segments};
use snn_infer::cascade::Cascade;

/// A short flight config with residuals on at `scale`.
fn config(scale: f32) -> ResolvedConfig {
    let overrides = [
        "flight_duration_s=6.0".to_owned(),
        "demonstration_minutes=0.2".to_owned(),
        "synthetic_minutes=0.2".to_owned(),
        format!("residual.scale={scale}"),
    ];
    DatasetConfig::load_with(&common::config("datagen.toml"), &overrides).unwrap()
}

fn baseline_flight(config: &ResolvedConfig) -> FlightLog {
    let entry = &dataset::plan(config)[0];
    let stack = dataset::flight_stack(config, entry);
    let mut cascade =
        Cascade::new(stack.attitude_estimator([0.0; 3]), stack.baseline_controller([0.0; 3]), &stack.onboard());
    dataset::fly_entry(config, entry, &mut cascade).log
}

#[test]
fn a_flight_adds_its_drawn_residual_while_flapping_only() {
    // A simulated flight of 8 s (its IMU noise and vibration are what the wingbeat model
    // leaves) stands for a recorded one: 6 s of flapping, one segment of 3 s, so the flight's
    // draw cannot but start at its first row.
    let overrides = ["flight_duration_s=8.0".to_owned()];
    let long = DatasetConfig::load_with(&common::config("datagen.toml"), &overrides).unwrap();
    let recorded = dataset::generate_flight(&long, &dataset::plan(&long)[0]);
    let segment = segments(&recorded, 300).remove(0);
    assert!(segment[0].iter().all(|v| *v != 0.0), "{:?}", segment[0]);
    let mut library = ResidualLibrary::default();
    assert_eq!(library.add("recorded.csv", "00", &recorded, 300), 1);
    let scale = 0.5;
    let plain = baseline_flight(&config(scale));
    let with = baseline_flight(&config(scale).with_residuals(library));
    let amplitude = with.get(Column::CpgAmplitude).unwrap();
    let first_flapping = amplitude.iter().position(|a| *a > 0.0).unwrap();
    assert!(first_flapping > 100, "the flight starts parked");
    // Parked, the two flights are the same flight.
    for column in Column::GYRO.iter().chain(&Column::ACC) {
        assert_eq!(plain.get(*column).unwrap()[..first_flapping], with.get(*column).unwrap()[..first_flapping]);
    }
    // The first flapping row carries the segment's first row at scale × stroke amplitude.
    let c = config(scale);
    let gain = scale * c.stack.cpg.amplitude_deg / c.dataset.simulator.nominal_amplitude_deg;
    for (a, column) in Column::GYRO.iter().chain(&Column::ACC).enumerate() {
        let added = with.get(*column).unwrap()[first_flapping] - plain.get(*column).unwrap()[first_flapping];
        let expected = gain * segment[0][a];
        assert!((added - expected).abs() <= 1e-3, "{column:?}: {added} vs {expected}");
    }
    // A different residual, a different flight (same seed): the residual reaches the flight.
    let gyro = |log: &FlightLog| log.get(Column::GyroX).unwrap().to_vec();
    assert_ne!(gyro(&plain), gyro(&with));
}

#[test]
fn residuals_on_without_recorded_ones_are_refused_and_nothing_is_written() {
    let out = common::scratch("residual-refused").join("data");
    let path = common::config("datagen.toml");
    let error = dataset::generate(&path, &config(1.0), &out, &|_, _| {}).unwrap_err().to_string();
    assert!(error.contains("residual.scale") && error.contains("datagen.toml"), "{error}");
    assert!(!out.exists());
    // Off, residual settings must still be valid values.
    let error = DatasetConfig::load_with(&path, &["residual.segment_s=0.0".to_owned()]).unwrap_err().to_string();
    assert!(error.contains("residual.segment_s") && error.contains("> 0"), "{error}");
    let error = DatasetConfig::load_with(&path, &["residual.scale=-1.0".to_owned()]).unwrap_err().to_string();
    assert!(error.contains("residual.scale"), "{error}");
}

#[test]
fn real_logs_give_residuals_and_the_dataset_names_them() {
    let Some(dir) = common::airpulse_dir("real_logs_give_residuals_and_the_dataset_names_them") else { return };
    let config = config(1.0);
    let mapping_path = common::config("airpulse.toml");
    let logs = datagen::real::recorded_logs(&dir).unwrap();
    let library = ResidualLibrary::from_recorded(
        &logs,
        &mapping_path,
        &Mapping::load(&mapping_path).unwrap(),
        &config.stack,
        &config.dataset.residual,
    )
    .unwrap();
    assert_eq!(library.sources.len(), logs.len());
    assert!(library.sources.iter().map(|s| s.segments).sum::<usize>() >= 10, "{:?}", library.sources);
    // The yaw-offset log alone: its longest flapping run (221 rows) holds no 2 s segment with
    // the model's two beats either side; refused naming the file.
    let short = dir.join("A_offset_0.15_0.0_0.0_trial5.csv");
    let mapping = Mapping::load(&mapping_path).unwrap();
    let error = ResidualLibrary::from_recorded(
        std::slice::from_ref(&short),
        &mapping_path,
        &mapping,
        &config.stack,
        &config.dataset.residual,
    )
    .unwrap_err()
    .to_string();
    assert!(error.contains("A_offset_0.15_0.0_0.0_trial5.csv") && error.contains("2 s"), "{error}");

    let out = common::scratch("residual-real").join("data");
    let path = common::config("datagen.toml");
    let resolved = config.with_residuals(library.clone());
    dataset::generate(&path, &resolved, &out, &|_, _| {}).unwrap();
    let manifest = Manifest::load(&out).unwrap();
    assert_eq!(manifest.residuals, library.sources);
    // Deterministic: the same config, seed and logs give the same flights.
    let again = out.with_file_name("again");
    dataset::generate(&path, &resolved, &again, &|_, _| {}).unwrap();
    for flight in &manifest.flights {
        let read = |dir: &std::path::Path| std::fs::read(dir.join(&flight.file)).unwrap();
        assert_eq!(read(&out), read(&again), "{}", flight.file);
    }
}
