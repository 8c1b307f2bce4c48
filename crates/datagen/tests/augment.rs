//! Exact-label augmentation: the replayed stack's labels of transformed flights, against
//! what the transformation must do to them.

mod common;

use datagen::augment::{Variant, remounted};
use datagen::config;
use datagen::log::{Column, FlightLog};
use datagen::real::label;
use snn_infer::stack::StackConfig;

fn stack() -> StackConfig {
    config::load(&common::config("stack.toml"), &[]).unwrap()
}

/// `seconds` of the robot at rest, level, heading 0.
fn at_rest(seconds: usize) -> FlightLog {
    let n = seconds * 100;
    let mut log = FlightLog::new((0..n).map(|k| k as f64 * 0.01).collect());
    log.set(Column::GapSteps, vec![0.0; n]);
    for column in Column::GYRO.into_iter().chain(Column::ATTITUDE).chain([Column::AccX, Column::AccY]) {
        log.set(column, vec![0.0; n]);
    }
    log.set(Column::AccZ, vec![1.0; n]);
    log
}

/// The stack's synthetic pitch experiment (wingbeat at 3.25 Hz, pitch swinging ±25°) as a
/// canonical log.
fn flapping(stack: &StackConfig) -> FlightLog {
    let flight = common::synthetic::fly(stack, common::synthetic::Tracking::Pitch);
    let n = flight.gyro.len();
    let mut log = FlightLog::new((0..n).map(|k| k as f64 * 0.01).collect());
    log.set(Column::GapSteps, vec![0.0; n]);
    let attitude: Vec<[f32; 3]> = flight.fc_euler.iter().map(|e| stack.mounting.body_euler_from_fc(*e)).collect();
    for (vectors, columns) in [(&flight.gyro, Column::GYRO), (&flight.acc, Column::ACC), (&attitude, Column::ATTITUDE)]
    {
        for (i, column) in columns.into_iter().enumerate() {
            log.set(column, vectors.iter().map(|v| v[i]).collect());
        }
    }
    log
}

#[test]
fn a_static_log_tilted_about_a_body_axis_replays_as_the_robot_at_rest_at_that_angle() {
    // At the robot's gain Madgwick's normalised gradient step (β·dt ≈ 0.46°) chatters about
    // the attitude at rest in a limit cycle whose phase a rounding moves; a low gain keeps
    // the chatter below what is checked.
    let mut stack = stack();
    stack.madgwick.beta = 0.02;
    let tilt_deg: f32 = 12.0;
    let (sin, cos) = tilt_deg.to_radians().sin_cos();
    // About the pitch axis (90° from the roll axis), then the roll axis: the same labels as a
    // log of the robot at rest at that pitch (roll), whose accelerometer sees gravity tilted.
    for (axis_deg, column, acc, other) in
        [(90.0, Column::Pitch, [-sin, 0.0, cos], Column::Roll), (0.0, Column::Roll, [0.0, sin, cos], Column::Pitch)]
    {
        let variant = Variant { tilt_deg, tilt_axis_deg: axis_deg, ..Variant::IDENTITY };
        let labels = label(&variant.apply(&at_rest(5), &stack.mounting, 0.01), &stack);
        let mut tilted = at_rest(5);
        for (i, c) in Column::ACC.into_iter().enumerate() {
            tilted.set(c, vec![acc[i]; tilted.len()]);
        }
        tilted.set(column, vec![tilt_deg; tilted.len()]);
        let expected = label(&tilted, &stack);
        for c in [column, other, Column::Yaw, Column::PitchRls, Column::RollRls] {
            // After the first second (the RLS fit's start-up, as the replay comparisons skip).
            let error = max_difference(&labels.get(c).unwrap()[100..], &expected.get(c).unwrap()[100..]);
            assert!(error < 0.05, "{}: {error}° from the robot tilted by {tilt_deg}°", c.name());
        }
        let (angles, rest) = (labels.get(column).unwrap(), labels.get(other).unwrap());
        assert!(angles.iter().all(|a| (a - tilt_deg).abs() < 0.05) && rest.iter().all(|r| r.abs() < 0.05));
    }
}

fn max_difference(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(a, b)| snn_infer::angle::wrap_deg(a - b).abs()).fold(0.0, f32::max)
}

#[test]
fn a_constant_gyro_z_bias_drifts_the_replayed_heading_at_the_bias() {
    let stack = stack();
    let bias_dps = 0.8;
    let variant = Variant { gyro_bias_dps: [0.0, 0.0, bias_dps], ..Variant::IDENTITY };
    let labels = label(&variant.apply(&at_rest(10), &stack.mounting, 0.01), &stack);
    let yaw = labels.get(Column::Yaw).unwrap();
    // The accelerometer cannot see the heading: it integrates the bias.
    let drift_deg = yaw[999] - yaw[0];
    assert!((drift_deg - bias_dps * 9.99).abs() < 0.05, "drift {drift_deg}°");
    assert!(labels.get(Column::Pitch).unwrap()[999].abs() < 0.05);
}

#[test]
fn a_rotation_applied_and_undone_leaves_the_labels_of_a_flapping_flight() {
    let stack = stack();
    let log = flapping(&stack);
    let mount = Variant { tilt_deg: 18.0, tilt_axis_deg: 200.0, heading_deg: -35.0, ..Variant::IDENTITY }.mount();
    let there = remounted(&log, mount, &stack.mounting);
    let back = remounted(&there, mount.inverse(), &stack.mounting);
    let (original, undone, turned) = (label(&log, &stack), label(&back, &stack), label(&there, &stack));
    for column in [Column::Roll, Column::Pitch, Column::Yaw, Column::PitchRls, Column::RollRls] {
        let (a, b) = (original.get(column).unwrap(), undone.get(column).unwrap());
        let error = max_difference(a, b);
        assert!(error < 0.01, "{}: {error}°", column.name());
        // And the rotation did something.
        let moved = a.iter().zip(turned.get(column).unwrap()).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
        assert!(moved > 1.0, "{}: {moved}°", column.name());
    }
}
