//! Dataset generation: determinism, splits, labels, interruption, bad configs.

mod common;

use std::collections::HashSet;
use std::path::Path;
use std::process::Command;

use datagen::dataset::{Group, Manifest, Split};
use datagen::log::{Column, FlightLog};

fn datagen(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_datagen")).current_dir(common::repo()).args(args).output().unwrap()
}

fn generate(config: &Path, out: &Path) {
    let output = datagen(&["generate", "--config", &config.to_string_lossy(), "--out", &out.to_string_lossy()]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut all = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap().flatten() {
            if entry.path().is_dir() {
                stack.push(entry.path());
            } else {
                let name = entry.path().strip_prefix(dir).unwrap().to_string_lossy().into_owned();
                all.push((name, std::fs::read(entry.path()).unwrap()));
            }
        }
    }
    all.sort();
    all
}

#[test]
fn same_config_and_seed_give_byte_identical_datasets() {
    let dir = common::scratch("determinism");
    let quick = common::config("datagen-quick.toml");
    generate(&quick, &dir.join("a"));
    generate(&quick, &dir.join("b"));
    let (a, b) = (files(&dir.join("a")), files(&dir.join("b")));
    assert_eq!(a.len(), 13, "12 flights and the manifest");
    assert!(a == b, "two runs differ");
    // Another seed gives other flights.
    let other = dir.join("other.toml");
    std::fs::write(&other, format!("extends = {:?}\nseed = 8\n", quick.to_string_lossy())).unwrap();
    generate(&other, &dir.join("c"));
    let c = files(&dir.join("c"));
    assert_ne!(a[0].1, c[0].1);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn splits_are_by_flight_and_labels_replay_exactly() {
    let dir = common::scratch("splits");
    generate(&common::config("datagen-quick.toml"), &dir);
    let manifest = Manifest::load(&dir).unwrap();
    assert_eq!(manifest.flights.len(), 12);
    assert!((manifest.minutes() - 2.0).abs() < 1e-6);
    let names: HashSet<&str> = manifest.flights.iter().map(|f| f.file.as_str()).collect();
    assert_eq!(names.len(), 12, "every flight its own file");
    let count = |s: Split| manifest.flights.iter().filter(|f| f.split == s).count();
    // 3 demonstrations (1 validation, 1 test by the "at least one" rule) and 9 synthetic
    // flights (round(0.9) = 1 each).
    assert_eq!((count(Split::Train), count(Split::Validation), count(Split::Test)), (8, 2, 2));
    for group in [Group::Demonstration, Group::Synthetic] {
        let splits: HashSet<Split> = manifest.flights.iter().filter(|f| f.group == group).map(|f| f.split).collect();
        assert_eq!(splits.len(), 3, "{group:?} flights in every split");
    }
    let scenarios: HashSet<&str> = manifest.flights.iter().map(|f| f.scenario.as_str()).collect();
    assert_eq!(scenarios.len(), 8, "every configured scenario flown: {scenarios:?}");

    for entry in &manifest.flights {
        let log = FlightLog::read(&dir.join(&entry.file)).unwrap();
        assert_eq!(log.len(), 1000);
        for column in [Column::Roll, Column::PitchRls, Column::OffsetPitch, Column::TruePitch, Column::CpgPhase] {
            assert!(log.get(column).is_some(), "{} lacks {}", entry.file, column.name());
        }
    }
    // `datagen replay` over a flight reproduces its labels exactly: one code path.
    let flight = dir.join(&manifest.flights[0].file);
    let output = datagen(&[
        "replay",
        &flight.to_string_lossy(),
        "--start-level",
        "--set",
        &format!("cpg.frequency_hz={}", manifest.flights[0].frequency_hz[0]),
    ]);
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    for line in
        stdout.lines().filter(|l| l.trim_start().starts_with(|c: char| c.is_ascii_lowercase()) && l.contains("_deg"))
    {
        let rmse: f64 = line.split_whitespace().nth(2).unwrap().parse().unwrap();
        assert_eq!(rmse, 0.0, "label not reproduced: {line}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_interrupted_run_leaves_whole_flights_and_finishes_on_rerun() {
    let dir = common::scratch("interrupted");
    let config = dir.join("big.toml");
    let quick = common::config("datagen-quick.toml");
    std::fs::write(&config, format!("extends = {:?}\nsynthetic_minutes = 60.0\n", quick.to_string_lossy())).unwrap();
    let out = dir.join("data");
    let mut child = Command::new(env!("CARGO_BIN_EXE_datagen"))
        .args(["generate", "--config", &config.to_string_lossy(), "--out", &out.to_string_lossy()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Kill it as soon as some flights exist.
    let flights = out.join("flights");
    let started = std::time::Instant::now();
    while started.elapsed().as_secs() < 20 {
        let n = std::fs::read_dir(&flights).map(|d| d.count()).unwrap_or(0);
        if n >= 20 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!out.join("manifest.toml").exists(), "the run finished before it was killed; make the test config bigger");
    let partial: Vec<_> = std::fs::read_dir(&flights).unwrap().flatten().map(|e| e.path()).collect();
    for path in partial.iter().filter(|p| !p.file_name().unwrap().to_string_lossy().starts_with('.')) {
        assert_eq!(FlightLog::read(path).unwrap().len(), 1000, "{} is not whole", path.display());
    }
    generate(&config, &out);
    generate(&config, &dir.join("uninterrupted"));
    assert!(files(&out) == files(&dir.join("uninterrupted")), "the resumed dataset differs");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_configs_are_refused_with_the_key_named() {
    let dir = common::scratch("bad-dataset");
    let quick = common::config("datagen-quick.toml");
    let cases = [
        ("speed = 3\n", "unknown field `speed`"),
        ("[frequency]\nnominal_hz = 0.0\n", "key `frequency.nominal_hz`: must be finite and > 0"),
        ("[imu]\ngyro_noise_dps = -1.0\n", "key `imu.gyro_noise_dps`: must be finite and ≥ 0"),
        ("scenarios = []\n", "key `scenarios`: must be a non-empty list"),
        ("[simulator]\nintegration_rate_hz = 100.0\n", "key `simulator.integration_rate_hz`: must be ≥ 1000"),
        ("[split]\ntrain = 0.9\n", "key `split`"),
        ("[imu]\nimpulse_probability = 1.5\n", "key `imu.impulse_probability`: must be in [0, 1]"),
        ("[imu]\nimpulse_acc_g = [0.1, -0.1, 0.0]\n", "key `imu.impulse_acc_g`: must be finite and ≥ 0"),
        ("[imu]\nflight_noise_variation = -0.2\n", "key `imu.flight_noise_variation`: must be finite and ≥ 0"),
        (
            "[simulator.randomisation]\nharmonic_amplitude = 0.1\nharmonic_phase_deg = -5.0\n",
            "key `simulator.randomisation.harmonic_phase_deg`: must be finite and ≥ 0",
        ),
    ];
    for (i, (extra, expected)) in cases.iter().enumerate() {
        let config = dir.join(format!("bad{i}.toml"));
        std::fs::write(&config, format!("extends = {:?}\n{extra}", quick.to_string_lossy())).unwrap();
        let out = dir.join(format!("out{i}"));
        let output = datagen(&["generate", "--config", &config.to_string_lossy(), "--out", &out.to_string_lossy()]);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success() && stderr.contains(expected), "{extra:?}: {stderr}");
        assert!(!out.exists(), "{extra:?} created the output directory");
    }
    // A directory that is not a dataset, and a dataset of another config.
    let foreign = dir.join("foreign");
    std::fs::create_dir_all(&foreign).unwrap();
    std::fs::write(foreign.join("notes.txt"), "mine").unwrap();
    let output = datagen(&["generate", "--config", &quick.to_string_lossy(), "--out", &foreign.to_string_lossy()]);
    assert!(String::from_utf8_lossy(&output.stderr).contains("exists and is not a dataset"));
    let dataset = dir.join("dataset");
    generate(&quick, &dataset);
    let other = dir.join("other.toml");
    std::fs::write(&other, format!("extends = {:?}\nseed = 99\n", quick.to_string_lossy())).unwrap();
    let output = datagen(&["generate", "--config", &other.to_string_lossy(), "--out", &dataset.to_string_lossy()]);
    assert!(String::from_utf8_lossy(&output.stderr).contains("another config or seed"));
    std::fs::remove_dir_all(&dir).unwrap();
}
