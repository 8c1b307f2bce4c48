//! The yaw-rate labels against the Madgwick yaw they integrate to, re-anchored per 10 s
//! segment (the segment-level statistic of the seed paper's Table 1): on the real logs
//! ([`datagen::testing::airpulse_dir`]), and on simulated test flights; and the kinematic yaw head's
//! label, through the head itself.

use std::path::PathBuf;

use datagen::dataset::{DatasetConfig, Split, generate_flight, plan};
use datagen::log::Column;
use datagen::log::FlightLog;
use snn_infer::angle::wrap_deg;
use snn_infer::stack::StackConfig;
use snn_infer::yaw::YawRateHead;
use snn_train::dataset::{slow_yaw_rate, steady_yaw_rate, yaw_rate_correction};
use snn_train::lab::evaluation::metrics::{self, Measure, Outputs, Segments, Signal};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Per 10 s segment (after the first second, as the evaluation scores): the RMSE of the yaw
/// integrated from the label, re-anchored to the Madgwick yaw at the segment's start — the
/// evaluation's own `Yaw (from yaw rate, re-anchored per segment)`.
fn segment_rms(log: &FlightLog, rate: &[f32], stack: &StackConfig) -> Vec<f64> {
    let t = log.time_s();
    let mut yaw = 0.0_f32;
    let attitude_deg = (0..log.len())
        .map(|k| {
            if k > 0 {
                yaw = wrap_deg(yaw + rate[k] * (t[k] - t[k - 1]) as f32);
            }
            [0.0, 0.0, yaw]
        })
        .collect();
    let outputs = Outputs { attitude_deg, commands: Vec::new() };
    let segments = Segments { start: 100, steps: 1000 };
    let errors = metrics::errors(Signal::YawPerSegment, &outputs, log, stack, segments).unwrap();
    metrics::segment_measure(&errors, segments.start, segments.steps, Measure::Rmse)
}

/// Mean over the flight's segments of each label's re-anchored RMSE (steady, slow): the floor
/// that a network trained on the label meets on the evaluation's re-anchored yaw.
fn floors(name: &str, labels: &FlightLog, stack: &StackConfig) -> (f64, f64) {
    let mean = |rate: Vec<f32>| {
        let rms = segment_rms(labels, &rate, stack);
        rms.iter().sum::<f64>() / rms.len() as f64
    };
    let (steady, slow) = (mean(steady_yaw_rate(labels).unwrap()), mean(slow_yaw_rate(labels).unwrap()));
    eprintln!("{name}: re-anchored yaw RMSE of the label's integral, steady {steady:.2}°, slow {slow:.2}°");
    (steady, slow)
}

#[test]
fn the_steady_yaw_rate_follows_the_yaw_closer_than_the_slow_one_on_the_real_logs() {
    let Some(folder) = datagen::testing::airpulse_dir(
        &repo(),
        "the_steady_yaw_rate_follows_the_yaw_closer_than_the_slow_one_on_the_real_logs",
    ) else {
        return;
    };
    let stack: StackConfig = datagen::config::load(&repo().join("configs/stack.toml"), &[]).unwrap();
    let mapping_path = repo().join("configs/airpulse.toml");
    let mapping = datagen::mapping::Mapping::load(&mapping_path).unwrap();
    let (mut steady, mut slow) = (Vec::new(), Vec::new());
    for log in datagen::real::recorded_logs(&folder).unwrap() {
        let (onboard, _) = datagen::import::import(&log, &mapping_path, &mapping, &stack, None).unwrap();
        let name = log.file_name().unwrap().to_string_lossy().into_owned();
        let (a, b) = floors(&name, &datagen::real::label(&onboard, &stack), &stack);
        // What is left is the Madgwick yaw's own swing within each wingbeat (10–15° peak to
        // peak on the robot), which no rate without the wingbeat integrates to: re-anchoring
        // at one row carries the swing there into the whole segment.
        assert!(a > 2.0, "{name}: {a}");
        steady.push(a);
        slow.push(b);
    }
    // On the mean of the logs (one log's segments start where the swing favours the slow one).
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(mean(&steady) < mean(&slow) - 1.0, "steady {steady:?} against slow {slow:?}");
}

#[test]
fn the_steady_yaw_rate_follows_the_yaw_closer_than_the_slow_one_on_simulated_flights() {
    let overrides = ["flight_duration_s=30.0".to_owned()];
    let config = DatasetConfig::load_with(&repo().join("configs/datagen.toml"), &overrides).unwrap();
    let flights: Vec<_> = plan(&config).into_iter().filter(|e| e.split == Split::Test).take(4).collect();
    assert!(!flights.is_empty());
    for entry in &flights {
        let (steady, slow) =
            floors(&format!("simulated {}", entry.file), &generate_flight(&config, entry), &config.stack);
        assert!(steady < slow, "{}: steady {steady:.2}° against slow {slow:.2}°", entry.file);
    }
}

/// Per flight: the mean re-anchored RMSE of the yaw integrated from the kinematic head at the
/// labelled attitude, without a correction and with the correction label — the head's floor —
/// and the correction label's mean, °/s.
fn kinematic_floors(name: &str, labels: &FlightLog, stack: &StackConfig) -> (f64, f64, f64) {
    let onboard = stack.onboard();
    let (roll, pitch) = (labels.get(Column::Roll).unwrap(), labels.get(Column::Pitch).unwrap());
    let correction = yaw_rate_correction(labels, &onboard).unwrap();
    let head = YawRateHead::of(&[snn_infer::channel::Channel::YawRateCorrection]);
    let rate = |with: bool| -> Vec<f32> {
        (0..labels.len())
            .map(|k| {
                let outputs = [if with { correction[k] } else { 0.0 }];
                head.yaw_rate_dps(&outputs, roll[k], pitch[k], labels.imu(k).gyro_dps, &onboard.mounting)
            })
            .collect()
    };
    let mean = |v: Vec<f64>| v.iter().sum::<f64>() / v.len() as f64;
    let bare = mean(segment_rms(labels, &rate(false), stack));
    let corrected = mean(segment_rms(labels, &rate(true), stack));
    let offset = f64::from(correction.iter().sum::<f32>()) / correction.len() as f64;
    eprintln!(
        "{name}: re-anchored yaw RMSE of the kinematic head at the labelled attitude, bare {bare:.2}°, with the correction label {corrected:.2}°; correction mean {offset:+.2} °/s"
    );
    (bare, corrected, offset)
}

#[test]
fn the_kinematic_head_with_its_label_follows_the_yaw_on_the_real_logs() {
    let Some(folder) =
        datagen::testing::airpulse_dir(&repo(), "the_kinematic_head_with_its_label_follows_the_yaw_on_the_real_logs")
    else {
        return;
    };
    let stack: StackConfig = datagen::config::load(&repo().join("configs/stack.toml"), &[]).unwrap();
    let mapping_path = repo().join("configs/airpulse.toml");
    let mapping = datagen::mapping::Mapping::load(&mapping_path).unwrap();
    for log in datagen::real::recorded_logs(&folder).unwrap() {
        let (onboard, _) = datagen::import::import(&log, &mapping_path, &mapping, &stack, None).unwrap();
        let name = log.file_name().unwrap().to_string_lossy().into_owned();
        let (bare, corrected, offset) = kinematic_floors(&name, &datagen::real::label(&onboard, &stack), &stack);
        // The Euler kinematics at Madgwick's own attitude miss its heading by a few degrees per
        // segment (its accelerometer correction turns the Euler yaw too, when pitched); the
        // label restores it, swing and all, and has almost no mean of its own.
        assert!(corrected < 2.5 && corrected < 0.6 * bare, "{name}: {corrected} against {bare}");
        assert!(offset.abs() < 0.6, "{name}: {offset}");
    }
}

#[test]
fn the_kinematic_head_with_its_label_follows_the_yaw_on_simulated_flights() {
    let overrides = ["flight_duration_s=30.0".to_owned()];
    let config = DatasetConfig::load_with(&repo().join("configs/datagen.toml"), &overrides).unwrap();
    let flights: Vec<_> = plan(&config).into_iter().filter(|e| e.split == Split::Test).take(4).collect();
    for entry in &flights {
        let name = format!("simulated {}", entry.file);
        let (bare, corrected, _) = kinematic_floors(&name, &generate_flight(&config, entry), &config.stack);
        assert!(corrected < 2.5 && corrected <= bare, "{name}: {corrected} against {bare}");
    }
}
