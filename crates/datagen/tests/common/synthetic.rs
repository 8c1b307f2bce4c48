//! Synthetic AirPulse-format logs whose true rates and onboard values are known: the
//! baseline stack flies a pitch or a yaw experiment, and the log is written in the
//! AirPulse layout — packet groups stamped apart, the logger's int16/100 gyro wrap, values
//! rounded to 0.01, a start-up row and three lost IMU samples.

use std::f32::consts::PI;

use datagen::imu::logger_storage_dps;
use snn_infer::flight::{ImuSample, References};
use snn_infer::stack::{StackConfig, StackInput};

pub const ROWS: usize = 600;
pub const DROPPED: [usize; 3] = [300, 301, 302];
/// Rows with the wings parked at the start (the importer reads the servo centers there).
const PARKED_ROWS: usize = 40;

/// The columns of the control packet, in the order of [`Flight::control`].
pub const CONTROL: [&str; 9] =
    ["Target_pitch", "Pitch_offset", "LRS_pitch", "LRS_roll", "Roll_offset", "Target_roll", "Pitch_p", "pwm1", "pwm2"];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tracking {
    /// Pitch reference steps, the pitch PID's offset in `Pitch_offset`.
    Pitch,
    /// A yaw reference in `Target_roll`, the yaw PID's offset in `Roll_offset`.
    Yaw,
}

pub fn round2(v: f32) -> f32 {
    (v * 100.0).round() / 100.0
}

pub struct Flight {
    /// True body rates, deg/s, and specific force, g.
    pub gyro: Vec<[f32; 3]>,
    pub acc: Vec<[f32; 3]>,
    /// What the robot logged: FC-frame Euler angles (roll_6, pitch_6, yaw_6).
    pub fc_euler: Vec<[f32; 3]>,
    /// The control packet of each row, columns as [`CONTROL`].
    pub control: Vec<[f32; 9]>,
}

/// The stack (with its configured gains) flies `tracking`.
pub fn fly(stack: &StackConfig, tracking: Tracking) -> Flight {
    let mut baseline = stack.init([0.0, -20.0, 40.0]).unwrap();
    let (mut gyro, mut acc, mut fc_euler, mut control) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for k in 0..ROWS {
        let t = k as f32 * 0.01;
        let phase = 2.0 * PI * 3.25 * t;
        // Wingbeat pitch-rate swings of ±1200 °/s: wraps up to twice.
        let rates = [150.0 * (phase + 1.0).sin(), 1200.0 * phase.sin(), 80.0 * (0.3 * phase).cos()];
        let pitch = (-20.0 + 25.0 * phase.cos()).to_radians();
        let force = [-pitch.sin(), 0.05 * phase.sin(), pitch.cos()];
        let reference_pitch = if k < 250 { -30.0 } else { -12.0 };
        let reference_yaw = 40.0 + 30.0 * (2.0 * PI * 0.4 * t).sin();
        let references = match tracking {
            Tracking::Pitch => References { pitch_deg: Some(reference_pitch), yaw_deg: None },
            Tracking::Yaw => References { pitch_deg: None, yaw_deg: Some(reference_yaw) },
        };
        let cpg = baseline.cpg_mut();
        let cpg_phase = cpg.phase_rad();
        cpg.set_state(cpg_phase, if k < PARKED_ROWS { 0.0 } else { stack.cpg.amplitude_deg });
        let out = baseline.step(&StackInput { imu: ImuSample { gyro_dps: rates, acc_g: force }, references });
        gyro.push(rates);
        acc.push(force);
        fc_euler.push(stack.mounting.fc_euler_from_body(out.attitude_deg));
        let (slow, offsets, pulses) = (out.slow, out.offsets, out.pulses);
        control.push(match tracking {
            Tracking::Pitch => [
                reference_pitch,
                offsets.pitch_deg,
                slow.pitch_deg,
                slow.roll_deg,
                0.0,
                0.0,
                0.0,
                pulses.left_us,
                pulses.right_us,
            ],
            Tracking::Yaw => [
                -30.0,
                0.0,
                slow.pitch_deg,
                slow.roll_deg,
                offsets.yaw_deg,
                reference_yaw,
                0.0,
                pulses.left_us,
                pulses.right_us,
            ],
        });
    }
    Flight { gyro, acc, fc_euler, control }
}

/// The AirPulse logger's packets: IMU, attitude, control.
pub const PACKETS: [&[&str]; 3] = [&["wx", "wy", "wz", "ax", "ay", "az"], &["roll_6", "pitch_6", "yaw_6"], &CONTROL];

/// The logger's timestamp of sample `k`, ms.
pub fn stamp(k: usize) -> f64 {
    1_758_000_000_000.0_f64 + 10.0 * k as f64 + 0.3125
}

/// The values of sample `k`'s three [`PACKETS`] as the logger stores them: FC-frame rates
/// in its int16/100 wrap and everything rounded to 0.01.
pub fn packets(stack: &StackConfig, flight: &Flight, k: usize) -> [Vec<f32>; 3] {
    let fc_gyro = stack.mounting.fc_from_body(flight.gyro[k]).map(|v| logger_storage_dps(round2(v)));
    let fc_acc = stack.mounting.fc_from_body(flight.acc[k]).map(round2);
    [[fc_gyro, fc_acc].concat(), flight.fc_euler[k].map(round2).to_vec(), flight.control[k].map(round2).to_vec()]
}

/// Writes the flight in the AirPulse layout: IMU, attitude and control packets, the
/// attitude packet of each sample one CSV row late, one start-up row, the [`DROPPED`] IMU
/// samples lost.
pub fn write_recorded(stack: &StackConfig, flight: &Flight) -> String {
    let groups = PACKETS;
    let mut csv = String::new();
    let header: Vec<String> =
        groups.iter().flat_map(|g| g.iter()).flat_map(|n| [format!("{n}_x"), format!("{n}_y")]).collect();
    csv.push_str(&header.join(","));
    csv.push('\n');
    let imu_row = |k: usize| packets(stack, flight, k)[0].clone();
    let attitude_row = |k: usize| packets(stack, flight, k)[1].clone();
    let control_row = |k: usize| packets(stack, flight, k)[2].clone();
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
        push(control_k, control_k.map(control_row), CONTROL.len());
        csv.push_str(&cells.join(","));
        csv.push('\n');
    }
    csv
}

/// The recorded log with the header names of signals `a` and `b` exchanged: each column
/// then holds the other's values.
pub fn swap_columns(csv: &str, a: &str, b: &str) -> String {
    let (header, rows) = csv.split_once('\n').unwrap();
    let renamed: Vec<String> = header
        .split(',')
        .map(|name| {
            let (signal, suffix) = name.rsplit_once('_').unwrap();
            let signal = if signal == a {
                b
            } else if signal == b {
                a
            } else {
                signal
            };
            format!("{signal}_{suffix}")
        })
        .collect();
    format!("{}\n{rows}", renamed.join(","))
}

/// The recorded log with the `_y` values of signal `name` replaced by `value(row)`.
pub fn set_column(csv: &str, name: &str, value: impl Fn(usize) -> f32) -> String {
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    let index = header.split(',').position(|h| h == format!("{name}_y")).unwrap();
    let mut out = format!("{header}\n");
    for (row, line) in lines.enumerate() {
        let mut cells: Vec<String> = line.split(',').map(str::to_owned).collect();
        if !cells[index].is_empty() {
            cells[index] = format!("{}", value(row));
        }
        out.push_str(&cells.join(","));
        out.push('\n');
    }
    out
}
