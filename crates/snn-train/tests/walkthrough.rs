//! The guide's walk-through, `docs/train-on-your-robot.md`, run as written ([`docs::Reader`]):
//! on three logs of a robot that is not AirPulse — flights of the simulator (which flies the
//! baseline stack) written in the page's one-timestamp layout, with its units and a flipped
//! axis.

#[path = "common/docs.rs"]
mod docs;

use std::path::Path;

use datagen::log::{Column, FlightLog};
use docs::{Reader, datagen};

const GUIDE: &str = "docs/train-on-your-robot.md";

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
    let mut reader = Reader::new(std::env::temp_dir().join(format!("snn-train-walkthrough-{}", std::process::id())));
    let sandbox = reader.sandbox.clone();
    write_robot_logs(&sandbox);
    let run = reader.run_page(GUIDE, &[]);
    assert_eq!((run.files, run.ran.len()), (5, 12), "the page's named files and commands");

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
    std::env::set_current_dir(docs::repo()).unwrap();
    std::fs::remove_dir_all(&sandbox).unwrap();
}
