//! The guide's walk-through, `docs/train-on-your-robot.md`, run as written: its named TOML
//! blocks are written where they say, its shell lines run in order in a fresh folder holding
//! a copy of `configs/`, on three logs of a robot that is not AirPulse — flights of the
//! simulator (which flies the baseline stack) written in the page's one-timestamp layout,
//! with its units and a flipped axis. Long runs get small `--set` overrides (below); nothing
//! else of the page is changed. `datagen` runs in process (its CLI is in its library; this
//! file holds one test, so it owns the process's current folder), `snn-train` as the binary.

use std::path::{Path, PathBuf};
use std::process::Command;

use clap::Parser;
use datagen::log::{Column, FlightLog};
use datagen::testing::{PageStep, page_steps, program_arguments};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
}

const GUIDE: &str = "docs/train-on-your-robot.md";

/// Small settings for the page's long runs, by program and subcommand: the same steps on a
/// few minutes of data, a few batches and short evaluation flights.
fn speed_overrides(program: &str, args: &[String]) -> Vec<String> {
    let sets = |pairs: &[&str]| pairs.iter().flat_map(|p| ["--set".to_owned(), (*p).to_owned()]).collect();
    let training =
        ["epochs=1", "max_batches_per_epoch=2", "batch_size=4", "data.window_steps=400", "data.stride_steps=400"];
    match (program, args.first().map(String::as_str)) {
        ("datagen", Some("generate")) => {
            sets(&["flight_duration_s=30.0", "demonstration_minutes=1.0", "synthetic_minutes=1.5"])
        }
        ("datagen", Some("calibrate")) => vec!["--flights".to_owned(), "1".to_owned()],
        ("snn-train", Some("--config")) => sets(&training),
        ("snn-train", Some("pipeline")) => {
            let training: Vec<String> = training.iter().map(|t| format!("{t:?}")).collect();
            sets(&[
                "datagen_overrides=[\"flight_duration_s=30.0\", \"demonstration_minutes=1.0\", \"synthetic_minutes=1.5\"]",
                &format!("training_overrides=[{}]", training.join(", ")),
                "real_training.warm_start.epochs=1",
                "real_training.warm_start.fine_tune_epochs=1",
                "evaluation.flights=1",
                "evaluation.flight_s=15.0",
                "evaluation.hover_s=5.0",
                "evaluation.segment_s=5.0",
                "evaluation.sweep_hz=[2.0, 4.0]",
            ])
        }
        _ => Vec::new(),
    }
}

/// Runs `datagen` in process with `args`; `Err` is its error line.
fn datagen(args: &[String]) -> Result<(), String> {
    let cli = datagen::cli::Cli::try_parse_from(std::iter::once("datagen".to_owned()).chain(args.iter().cloned()))
        .map_err(|e| e.to_string())?;
    datagen::cli::run(cli).map_err(|e| e.to_string())
}

/// Copies the files of `from` (not its folders) into `to`.
fn copy_files(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let path = entry.unwrap().path();
        if path.is_file() {
            std::fs::copy(&path, to.join(path.file_name().unwrap())).unwrap();
        }
    }
}

/// The robot's logs: the simulator flies two pitch experiments and a yaw experiment with
/// AirPulse's stack, and each flight is written as the page's logger writes it — one row per
/// step, time in µs from an arbitrary start, rates in rad/s with z flipped, specific force in
/// m/s², the PID offset of the channel not flown 0.
fn write_robot_logs(sandbox: &Path) {
    let flown = sandbox.join("robot-flights");
    let args: Vec<String> = [
        "generate",
        "--config",
        "configs/datagen.toml",
        "--set",
        "flight_duration_s=30.0",
        "--set",
        "demonstration_minutes=1.5",
        "--set",
        "synthetic_minutes=0.0",
        "--out",
    ]
    .iter()
    .map(|a| (*a).to_owned())
    .chain([flown.display().to_string()])
    .collect();
    datagen(&args).unwrap();
    let manifest = datagen::dataset::Manifest::load(&flown).unwrap();
    let scenarios: Vec<&str> = manifest.flights.iter().map(|f| f.scenario.as_str()).collect();
    assert_eq!(scenarios, ["pitch_steps", "pitch_steps", "yaw_steps"], "the robot's three flights");
    let rad = std::f64::consts::PI / 180.0;
    let columns: [(&str, Option<Column>, f64); 15] = [
        ("gx", Some(Column::GyroX), rad),
        ("gy", Some(Column::GyroY), rad),
        ("gz", Some(Column::GyroZ), -rad),
        ("ax", Some(Column::AccX), 9.80665),
        ("ay", Some(Column::AccY), 9.80665),
        ("az", Some(Column::AccZ), 9.80665),
        ("roll", Some(Column::Roll), 1.0),
        ("pitch", Some(Column::Pitch), 1.0),
        ("yaw", Some(Column::Yaw), 1.0),
        ("ref_pitch", Some(Column::RefPitch), 1.0),
        ("u_pitch", Some(Column::OffsetPitch), 1.0),
        ("ref_yaw", Some(Column::RefYaw), 1.0),
        ("u_yaw", Some(Column::OffsetYaw), 1.0),
        ("servo_l", Some(Column::PwmLeft), 1.0),
        ("servo_r", Some(Column::PwmRight), 1.0),
    ];
    std::fs::create_dir_all(sandbox.join("my-logs")).unwrap();
    for (index, flight) in manifest.flights.iter().enumerate() {
        let log = FlightLog::read(&flown.join(&flight.file)).unwrap();
        let mut csv = String::from("time_us");
        for (name, _, _) in &columns {
            csv.push(',');
            csv.push_str(name);
        }
        csv.push('\n');
        for (k, t_s) in log.time_s().iter().enumerate() {
            csv.push_str(&format!("{}", 7_340_000_000_u64 + (t_s * 1e6).round() as u64));
            for (_, column, factor) in &columns {
                let value = column.and_then(|c| log.get(c)).map_or(0.0, |v| f64::from(v[k]) * factor);
                csv.push_str(&format!(",{value}"));
            }
            csv.push('\n');
        }
        std::fs::write(sandbox.join(format!("my-logs/flight{}.csv", index + 1)), csv).unwrap();
    }
}

#[test]
fn the_train_on_your_robot_walk_through_runs_as_written() {
    let sandbox = std::env::temp_dir().join(format!("snn-train-walkthrough-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&sandbox);
    copy_files(&repo().join("configs"), &sandbox.join("configs"));
    std::env::set_current_dir(&sandbox).unwrap();
    write_robot_logs(&sandbox);

    let page = std::fs::read_to_string(repo().join(GUIDE)).unwrap();
    let steps = page_steps(&page);
    let (mut files, mut commands) = (0, 0);
    for step in steps {
        match step {
            PageStep::File { line, path, text } => {
                assert!(path.starts_with("configs"), "{GUIDE}:{line}: a file outside configs/: {}", path.display());
                std::fs::write(sandbox.join(&path), text).unwrap();
                files += 1;
            }
            PageStep::Command { line, text, words } => {
                let words = words.unwrap_or_else(|| panic!("{GUIDE}:{line}: the shell cannot split {text:?}"));
                commands += 1;
                if let Some(mut args) = program_arguments(&words, "datagen") {
                    args.extend(speed_overrides("datagen", &args));
                    if let Err(e) = datagen(&args) {
                        panic!("{GUIDE}:{line}: datagen {}: {e}", args.join(" "));
                    }
                } else if let Some(mut args) = program_arguments(&words, "snn-train") {
                    args.extend(speed_overrides("snn-train", &args));
                    let output = Command::new(env!("CARGO_BIN_EXE_snn-train"))
                        .args(&args)
                        .current_dir(&sandbox)
                        .output()
                        .unwrap();
                    assert!(
                        output.status.success(),
                        "{GUIDE}:{line}: snn-train {}: {}\n{}",
                        args.join(" "),
                        String::from_utf8_lossy(&output.stderr),
                        String::from_utf8_lossy(&output.stdout)
                    );
                } else {
                    let output = Command::new("sh").args(["-c", &text]).current_dir(&sandbox).output().unwrap();
                    assert!(
                        output.status.success(),
                        "{GUIDE}:{line}: {text}: {}",
                        String::from_utf8_lossy(&output.stderr)
                    );
                }
            }
        }
    }
    assert_eq!((files, commands), (5, 12), "the page's named files and commands");

    // What the page says each step leaves behind.
    let imported = FlightLog::read(&sandbox.join("data/my-robot/flight1.csv")).unwrap();
    assert_eq!(imported.len(), 3000);
    assert!(imported.get(Column::CpgPhase).is_some(), "the CPG phase is recovered from the pulses");
    let real = datagen::dataset::Manifest::load(&sandbox.join("data/my-real")).unwrap();
    let test_flight = real.flights.iter().find(|f| f.split == datagen::dataset::Split::Test).unwrap();
    let recorded = test_flight.recorded.as_ref().unwrap();
    assert_eq!((recorded.source.as_str(), recorded.onboard.as_str()), ("flight3.csv", "onboard/0004.csv"));
    assert!(sandbox.join("runs/my-robot/report/report.md").is_file());
    assert!(sandbox.join("artifacts/my-pitch-int16.snn").is_file());
    std::env::set_current_dir(repo()).unwrap();
    std::fs::remove_dir_all(&sandbox).unwrap();
}
