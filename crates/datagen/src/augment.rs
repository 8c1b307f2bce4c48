//! Exact-label augmentation of recorded flights.
//!
//! A real flight's labels are the baseline stack replayed over its IMU, a deterministic
//! function of the input: any transformation of a recorded IMU stream that a real robot could
//! produce comes with an exact label by replaying the stack over the transformed stream. A
//! [`Variant`] is one such transformation, applied in the order a robot would meet them:
//!
//! 1. time scaling of the wingbeat ([`time_scaled`]): the flight resampled so that it flaps at
//!    another frequency; rates scale by the factor, the accelerometer's motion part by its
//!    square, gravity (separated through the attitude) and angles are only resampled, and so
//!    is the CPG phase the RLS regressor reads;
//! 2. virtual re-mounting ([`remounted`]): the sensor mounted at another constant rotation,
//!    the same rotation applied to gyro and accelerometer, and to the logged attitude the
//!    replay starts and re-anchors from;
//! 3. sensor errors ([`with_sensor_errors`]): per-axis gain and bias of gyro and accelerometer,
//!    and uniform noise at the IMU's LSB.

use std::path::Path;

use glam::{Mat3, Quat, Vec3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use snn_infer::angle::{wrap_deg, wrap_phase_rad};
use snn_infer::channel::{ACC_LSB_G, GYRO_LSB_DPS};
use snn_infer::madgwick::{euler_deg_from_quaternion, quaternion_from_euler_deg};
use snn_infer::mounting::Mounting;

use crate::error::{Error, Result};
use crate::log::{Column, FlightLog};

/// How a real dataset's training flights are augmented (`[real_training.augment]` of a
/// pipeline, `datagen real --augment FILE`). Each range is drawn uniformly per variant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AugmentConfig {
    /// Variants of every training flight (besides the flight itself).
    pub variants: usize,
    /// Seed of the variants' draws (with the log's name: each log draws its own).
    pub seed: u64,
    /// Largest tilt of the virtual mount about a horizontal body axis of random direction,
    /// deg (0: none).
    #[serde(default)]
    pub tilt_max_deg: f32,
    /// Largest turn of the virtual mount about the body's yaw axis either way, deg (180: any
    /// heading; 0: none).
    #[serde(default)]
    pub heading_max_deg: f32,
    /// Largest gyro bias per axis either way, deg/s.
    #[serde(default)]
    pub gyro_bias_dps: f32,
    /// Largest accelerometer bias per axis either way, g.
    #[serde(default)]
    pub acc_bias_g: f32,
    /// Largest relative gain error per axis either way (gyro and accelerometer).
    #[serde(default)]
    pub gain_error: f32,
    /// Uniform noise of ± this many LSBs of a 16-bit IMU on every sample.
    #[serde(default)]
    pub noise_lsb: f32,
    /// Wingbeat frequencies the time scaling spans, Hz (none: the recorded frequency).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frequency_hz: Option<[f32; 2]>,
}

/// One augmented variant of a flight: the transformation's parameters, as the manifest
/// records them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variant {
    /// Wingbeat frequency over the recorded one (1: no time scaling).
    pub time_scale: f32,
    /// Tilt of the mount, deg, about the horizontal body axis at `tilt_axis_deg` from the
    /// roll axis towards the pitch axis.
    pub tilt_deg: f32,
    pub tilt_axis_deg: f32,
    /// Turn of the mount about the yaw axis, deg (after the tilt).
    pub heading_deg: f32,
    /// Gyro and accelerometer gains (per body axis) and biases (deg/s, g).
    pub gyro_gain: [f32; 3],
    pub gyro_bias_dps: [f32; 3],
    pub acc_gain: [f32; 3],
    pub acc_bias_g: [f32; 3],
    /// Noise amplitude, LSBs, and the seed of its draws.
    pub noise_lsb: f32,
    pub noise_seed: u64,
}

/// Reads an augmentation config, checked.
pub fn load(path: &Path) -> Result<AugmentConfig> {
    let config: AugmentConfig = crate::config::load(path, &[])?;
    match config.invalid() {
        Some(message) => Err(Error::file(path, message)),
        None => Ok(config),
    }
}

impl AugmentConfig {
    /// What is wrong with the config, naming the key: `None` when it is valid.
    pub fn invalid(&self) -> Option<String> {
        let nonnegative = [
            ("tilt_max_deg", self.tilt_max_deg),
            ("heading_max_deg", self.heading_max_deg),
            ("gyro_bias_dps", self.gyro_bias_dps),
            ("acc_bias_g", self.acc_bias_g),
            ("gain_error", self.gain_error),
            ("noise_lsb", self.noise_lsb),
        ];
        if let Some((key, value)) = nonnegative.iter().find(|(_, v)| !(v.is_finite() && *v >= 0.0)) {
            return Some(format!("{key} = {value}: expected a finite value ≥ 0"));
        }
        if self.tilt_max_deg > 90.0 || self.heading_max_deg > 180.0 || self.gain_error >= 1.0 {
            return Some(format!(
                "tilt_max_deg = {}, heading_max_deg = {}, gain_error = {}: expected at most 90°, 180° and below 1",
                self.tilt_max_deg, self.heading_max_deg, self.gain_error
            ));
        }
        if let Some([low, high]) = self.frequency_hz
            && !(low.is_finite() && high.is_finite() && 0.0 < low && low <= high)
        {
            return Some(format!("frequency_hz = [{low}, {high}]: expected 0 < low ≤ high"));
        }
        None
    }

    /// The variants of the flight of log `source` that flaps at `frequency_hz` (none: no
    /// wingbeat, so no time scaling): drawn from the seed and the log's name, so each log's
    /// variants are the same whatever the other logs are.
    pub fn variants(&self, source: &str, frequency_hz: Option<f32>) -> Vec<Variant> {
        let digest = Sha256::digest(source.as_bytes());
        let name_seed = u64::from_le_bytes(digest[..8].try_into().expect("8 bytes"));
        let mut rng = StdRng::seed_from_u64(self.seed ^ name_seed);
        let symmetric = |rng: &mut StdRng, limit: f32| if limit > 0.0 { rng.random_range(-limit..=limit) } else { 0.0 };
        (0..self.variants)
            .map(|_| {
                let time_scale = match (self.frequency_hz, frequency_hz) {
                    (Some([low, high]), Some(f)) => rng.random_range(low..=high) / f,
                    _ => 1.0,
                };
                let tilt_deg = if self.tilt_max_deg > 0.0 { rng.random_range(0.0..=self.tilt_max_deg) } else { 0.0 };
                let tilt_axis_deg = rng.random_range(0.0..360.0);
                let heading_deg = symmetric(&mut rng, self.heading_max_deg);
                let axes = |rng: &mut StdRng, limit: f32, offset: f32| [0; 3].map(|_| offset + symmetric(rng, limit));
                let gyro_gain = axes(&mut rng, self.gain_error, 1.0);
                let gyro_bias_dps = axes(&mut rng, self.gyro_bias_dps, 0.0);
                let acc_gain = axes(&mut rng, self.gain_error, 1.0);
                let acc_bias_g = axes(&mut rng, self.acc_bias_g, 0.0);
                Variant {
                    time_scale,
                    tilt_deg,
                    tilt_axis_deg,
                    heading_deg,
                    gyro_gain,
                    gyro_bias_dps,
                    acc_gain,
                    acc_bias_g,
                    noise_lsb: self.noise_lsb,
                    // 63 bits: the manifest's TOML integers are i64.
                    noise_seed: rng.random::<u64>() >> 1,
                }
            })
            .collect()
    }
}

impl Variant {
    /// The identity: the flight as recorded.
    pub const IDENTITY: Variant = Variant {
        time_scale: 1.0,
        tilt_deg: 0.0,
        tilt_axis_deg: 0.0,
        heading_deg: 0.0,
        gyro_gain: [1.0; 3],
        gyro_bias_dps: [0.0; 3],
        acc_gain: [1.0; 3],
        acc_bias_g: [0.0; 3],
        noise_lsb: 0.0,
        noise_seed: 0,
    };

    /// The virtual mount's rotation in body axes (the virtual sensor's axes in the real
    /// one's): the tilt, then the heading turn.
    pub fn mount(&self) -> Quat {
        let axis_rad = self.tilt_axis_deg.to_radians();
        let axis = Vec3::new(axis_rad.cos(), axis_rad.sin(), 0.0);
        Quat::from_axis_angle(axis, self.tilt_deg.to_radians())
            * Quat::from_axis_angle(Vec3::Z, self.heading_deg.to_radians())
    }

    /// The input log a robot flying `log`'s flight would have recorded under this variant
    /// (IMU, references, CPG state and the logged attitude; no onboard outputs: they would
    /// have been other). `log`'s attitude columns separate gravity for the time scaling: give
    /// it the replayed attitude.
    pub fn apply(&self, log: &FlightLog, mounting: &Mounting, sample_period_s: f32) -> FlightLog {
        let inputs = inputs_of(log);
        let scaled = if self.time_scale == 1.0 {
            inputs
        } else {
            time_scaled(&inputs, self.time_scale, mounting, sample_period_s)
        };
        let remounted = remounted(&scaled, self.mount(), mounting);
        with_sensor_errors(&remounted, self)
    }
}

/// The columns a recorded flight's replay reads.
const INPUTS: [Column; 14] = [
    Column::GapSteps,
    Column::GyroX,
    Column::GyroY,
    Column::GyroZ,
    Column::AccX,
    Column::AccY,
    Column::AccZ,
    Column::Roll,
    Column::Pitch,
    Column::Yaw,
    Column::RefPitch,
    Column::RefYaw,
    Column::CpgPhase,
    Column::CpgAmplitude,
];

fn inputs_of(log: &FlightLog) -> FlightLog {
    let mut inputs = FlightLog::new(log.time_s().to_vec());
    for column in INPUTS {
        if let Some(values) = log.get(column) {
            inputs.set(column, values.to_vec());
        }
    }
    inputs
}

fn vec3(v: [f32; 3]) -> Vec3 {
    Vec3::from_array(v)
}

/// The FC-frame orientation (earth from FC) of body-labelled Euler angles, as the stack's
/// filter holds it.
fn fc_orientation(mounting: &Mounting, attitude_deg: [f32; 3]) -> Quat {
    let [w, x, y, z] = quaternion_from_euler_deg(mounting.fc_euler_from_body(attitude_deg));
    Quat::from_xyzw(x, y, z, w)
}

fn body_attitude(mounting: &Mounting, fc: Quat) -> [f32; 3] {
    mounting.body_euler_from_fc(euler_deg_from_quaternion([fc.w, fc.x, fc.y, fc.z]))
}

/// Body-frame rotation `rotation` seen in the FC frame.
fn in_fc_frame(mounting: &Mounting, rotation: Quat) -> Quat {
    let column = |e: [f32; 3]| vec3(mounting.fc_from_body((rotation * vec3(mounting.body_from_fc(e))).to_array()));
    Quat::from_mat3(&Mat3::from_cols(column([1.0, 0.0, 0.0]), column([0.0, 1.0, 0.0]), column([0.0, 0.0, 1.0])))
}

/// `log` as a sensor mounted rotated by `mount` (body axes) would have recorded it: every
/// IMU vector `v` becomes `mount⁻¹ v`, and the logged attitude is the rotated sensor's.
pub fn remounted(log: &FlightLog, mount: Quat, mounting: &Mounting) -> FlightLog {
    let mut out = log.clone();
    let inverse = mount.inverse();
    for columns in [Column::GYRO, Column::ACC] {
        if let Some(vectors) = log.vectors(columns) {
            let rotated: Vec<[f32; 3]> = vectors.iter().map(|v| (inverse * vec3(*v)).to_array()).collect();
            set_vectors(&mut out, columns, &rotated);
        }
    }
    if let Some(attitude) = log.vectors(Column::ATTITUDE) {
        let mount_fc = in_fc_frame(mounting, mount);
        let rotated: Vec<[f32; 3]> =
            attitude.iter().map(|a| body_attitude(mounting, fc_orientation(mounting, *a) * mount_fc)).collect();
        set_vectors(&mut out, Column::ATTITUDE, &rotated);
    }
    out
}

fn set_vectors(log: &mut FlightLog, columns: [Column; 3], vectors: &[[f32; 3]]) {
    for (i, column) in columns.into_iter().enumerate() {
        log.set(column, vectors.iter().map(|v| v[i]).collect());
    }
}

/// `log` with the variant's gains, biases and noise on its IMU columns.
pub fn with_sensor_errors(log: &FlightLog, variant: &Variant) -> FlightLog {
    let mut out = log.clone();
    let mut rng = StdRng::seed_from_u64(variant.noise_seed);
    let errors = [
        (Column::GYRO, variant.gyro_gain, variant.gyro_bias_dps, GYRO_LSB_DPS),
        (Column::ACC, variant.acc_gain, variant.acc_bias_g, ACC_LSB_G),
    ];
    for (columns, gain, bias, lsb) in errors {
        for (i, column) in columns.into_iter().enumerate() {
            let Some(values) = log.get(column) else { continue };
            let noise = variant.noise_lsb * lsb;
            let erred = values
                .iter()
                .map(|v| {
                    let n = if noise > 0.0 { rng.random_range(-noise..=noise) } else { 0.0 };
                    gain[i] * v + bias[i] + n
                })
                .collect();
            out.set(column, erred);
        }
    }
    out
}

/// `log` resampled so that its motion runs `scale` times as fast, at the same sample rate:
/// row `j` is the original at sample `j · scale` (linear interpolation; angles and the CPG
/// phase across their wrap; references held from the nearest sample). Rates scale by
/// `scale`; the accelerometer's motion part — what is left after gravity, taken through the
/// logged attitude — by `scale²`. A new row that falls in one of the log's gaps is dropped
/// and counted in the next row's `gap_steps`.
pub fn time_scaled(log: &FlightLog, scale: f32, mounting: &Mounting, sample_period_s: f32) -> FlightLog {
    // Each row's index on the uniform sample grid (gaps counted), and the row at each index.
    let gaps = log.gap_steps();
    let mut grid_rows: Vec<Option<usize>> = Vec::with_capacity(log.len());
    for (k, &gap) in gaps.iter().enumerate() {
        if k > 0 {
            grid_rows.extend(std::iter::repeat_n(None, gap as usize));
        }
        grid_rows.push(Some(k));
    }
    let last = grid_rows.len().saturating_sub(1);
    let scale = f64::from(scale);
    // (lower row, upper row, weight of the upper) of each kept new row, and its gap.
    let mut samples: Vec<(usize, usize, f32)> = Vec::new();
    let mut new_gaps: Vec<f32> = Vec::new();
    let mut skipped = 0u32;
    for j in 0.. {
        let u = j as f64 * scale;
        if u > last as f64 + 1e-9 {
            break;
        }
        let lower = (u.floor() as usize).min(last);
        let weight = (u - lower as f64) as f32;
        let upper = if weight > 1e-6 { grid_rows.get(lower + 1).copied().flatten() } else { grid_rows[lower] };
        match (grid_rows[lower], upper) {
            (Some(a), Some(b)) => {
                samples.push((a, b, if a == b { 0.0 } else { weight }));
                new_gaps.push(if samples.len() == 1 { 0.0 } else { skipped as f32 });
                skipped = 0;
            }
            _ => skipped += 1,
        }
    }
    let t0 = log.time_s().first().copied().unwrap_or(0.0);
    let dt = f64::from(sample_period_s);
    // Row times on the grid of the new rows, gaps included.
    let mut time_s = Vec::with_capacity(samples.len());
    let mut grid = 0.0_f64;
    for (i, gap) in new_gaps.iter().enumerate() {
        if i > 0 {
            grid += 1.0 + f64::from(*gap);
        }
        time_s.push(t0 + grid * dt);
    }
    let linear = |v: &[f32]| -> Vec<f32> { samples.iter().map(|&(a, b, w)| v[a] + w * (v[b] - v[a])).collect() };
    let nearest =
        |v: &[f32]| -> Vec<f32> { samples.iter().map(|&(a, b, w)| if w < 0.5 { v[a] } else { v[b] }).collect() };
    // Across the wrap: `difference` maps a difference into one turn centred on 0.
    let wrapped = |v: &[f32], difference: fn(f32) -> f32, wrap: fn(f32) -> f32| -> Vec<f32> {
        samples.iter().map(|&(a, b, w)| wrap(v[a] + w * difference(v[b] - v[a]))).collect()
    };

    let mut out = FlightLog::new(time_s);
    out.set(Column::GapSteps, new_gaps);
    let rate = scale as f32;
    for column in Column::GYRO {
        if let Some(v) = log.get(column) {
            out.set(column, linear(v).into_iter().map(|x| rate * x).collect());
        }
    }
    if let (Some(acc), Some(attitude)) = (log.vectors(Column::ACC), log.vectors(Column::ATTITUDE)) {
        let gravity: Vec<[f32; 3]> = attitude
            .iter()
            .map(|a| {
                let fc_gravity = fc_orientation(mounting, *a).inverse() * Vec3::Z;
                mounting.body_from_fc(fc_gravity.to_array())
            })
            .collect();
        for (i, column) in Column::ACC.into_iter().enumerate() {
            let g: Vec<f32> = gravity.iter().map(|v| v[i]).collect();
            let motion: Vec<f32> = acc.iter().zip(&g).map(|(a, g)| a[i] - g).collect();
            let values = linear(&motion).into_iter().zip(linear(&g)).map(|(m, g)| rate * rate * m + g).collect();
            out.set(column, values);
        }
    }
    for column in [Column::Roll, Column::Pitch, Column::Yaw] {
        if let Some(v) = log.get(column) {
            out.set(column, wrapped(v, wrap_deg, wrap_deg));
        }
    }
    if let Some(phase) = log.get(Column::CpgPhase) {
        let centred = |d: f32| wrap_deg(d.to_degrees()).to_radians();
        out.set(Column::CpgPhase, wrapped(phase, centred, wrap_phase_rad));
    }
    if let Some(amplitude) = log.get(Column::CpgAmplitude) {
        out.set(Column::CpgAmplitude, linear(amplitude));
    }
    for column in [Column::RefPitch, Column::RefYaw] {
        if let Some(v) = log.get(column) {
            out.set(column, nearest(v));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f32 = 0.01;
    const TAU: f32 = std::f32::consts::TAU;

    /// A level flight of `seconds` flapping at `hz`: sinusoidal rates, a sinusoidal motion
    /// part on top of gravity, the CPG phase running with it.
    fn flapping(seconds: f32, hz: f32) -> FlightLog {
        let n = (seconds / DT).round() as usize;
        let t: Vec<f32> = (0..n).map(|k| k as f32 * DT).collect();
        let mut log = FlightLog::new(t.iter().map(|&t| f64::from(t)).collect());
        let wave = |amplitude: f32, lag: f32| -> Vec<f32> {
            t.iter().map(|&t| amplitude * (TAU * hz * t + lag).sin()).collect()
        };
        log.set(Column::GapSteps, vec![0.0; n]);
        log.set(Column::GyroX, wave(20.0, 0.0));
        log.set(Column::GyroY, wave(60.0, 1.0));
        log.set(Column::GyroZ, wave(5.0, 2.0));
        log.set(Column::AccX, wave(0.5, 0.5));
        log.set(Column::AccY, vec![0.0; n]);
        log.set(Column::AccZ, wave(0.2, 0.0).into_iter().map(|a| 1.0 + a).collect());
        for column in Column::ATTITUDE {
            log.set(column, vec![0.0; n]);
        }
        log.set(Column::CpgPhase, t.iter().map(|&t| wrap_phase_rad(TAU * hz * t)).collect());
        log.set(Column::CpgAmplitude, vec![40.0; n]);
        log
    }

    fn max_error(a: &[f32], b: &[f32], rows: std::ops::Range<usize>) -> f32 {
        rows.map(|k| (a[k] - b[k]).abs()).fold(0.0, f32::max)
    }

    #[test]
    fn time_scaling_scales_rates_by_the_factor_and_the_motion_by_its_square() {
        let (hz, k) = (3.0, 1.25);
        let log = flapping(4.0, hz);
        let scaled = time_scaled(&log, k, &Mounting::IDENTITY, DT);
        // Rows j at original samples j·k, up to the last: floor(399 / 1.25) + 1.
        assert_eq!(scaled.len(), 320);
        assert!((scaled.time_s()[10] - 0.1).abs() < 1e-6);
        let t = |j: usize| j as f32 * DT;
        for j in [0, 7, 101, 319] {
            // Interpolation between samples costs at most (ω·dt)²/8 of the amplitude.
            let expected_gyro_y = k * 60.0 * (TAU * hz * k * t(j) + 1.0).sin();
            assert!((scaled.get(Column::GyroY).unwrap()[j] - expected_gyro_y).abs() < 0.6, "row {j}");
            // Level: gravity is +1 g on z and stays; the motion part scales by k².
            let expected_acc_x = k * k * 0.5 * (TAU * hz * k * t(j) + 0.5).sin();
            assert!((scaled.get(Column::AccX).unwrap()[j] - expected_acc_x).abs() < 0.006, "row {j}");
            let expected_acc_z = 1.0 + k * k * 0.2 * (TAU * hz * k * t(j)).sin();
            assert!((scaled.get(Column::AccZ).unwrap()[j] - expected_acc_z).abs() < 0.003, "row {j}");
            let phase = scaled.get(Column::CpgPhase).unwrap()[j];
            assert!(wrap_deg((phase - TAU * hz * k * t(j)).to_degrees()).abs() < 0.01, "row {j}");
        }
        // The wingbeat now beats k times as fast.
        let period = crate::wingbeat::period_rows_fractional(&scaled).unwrap();
        assert!((period - 100.0 / (3.0 * 1.25)).abs() < 0.05, "{period}");
    }

    #[test]
    fn a_log_time_scaled_by_k_and_back_is_the_original_within_interpolation_error() {
        let log = flapping(6.0, 3.0);
        let k = 1.3;
        let back = time_scaled(&time_scaled(&log, k, &Mounting::IDENTITY, DT), 1.0 / k, &Mounting::IDENTITY, DT);
        // The original's last samples past the scaled log's last row (under k of them) are lost.
        assert!(log.len() - back.len() <= 2, "{} rows of {}", back.len(), log.len());
        let rows = 0..back.len().min(log.len()) - 1;
        // Twice linear interpolation of a 3.9 Hz wave at 100 Hz: ≲ 2 × (ω·dt)²/8 ≈ 1.5%.
        for (column, amplitude) in [(Column::GyroX, 20.0), (Column::GyroY, 60.0), (Column::AccX, 0.5)] {
            let error = max_error(back.get(column).unwrap(), log.get(column).unwrap(), rows.clone());
            assert!(error < 0.02 * amplitude, "{}: {error}", column.name());
        }
        let error = rows
            .map(|k| {
                wrap_deg((back.get(Column::CpgPhase).unwrap()[k] - log.get(Column::CpgPhase).unwrap()[k]).to_degrees())
                    .abs()
            })
            .fold(0.0, f32::max);
        assert!(error < 0.01, "phase {error}°");
    }

    #[test]
    fn time_scaling_drops_the_rows_that_fall_in_a_gap_and_counts_them() {
        // Samples 0, 1, 2, then 2 missing, then 5, 6, 7.
        let mut log = FlightLog::new([0.0, 0.01, 0.02, 0.05, 0.06, 0.07].to_vec());
        log.set(Column::GapSteps, vec![0.0, 0.0, 0.0, 2.0, 0.0, 0.0]);
        log.set(Column::GyroX, vec![0.0, 1.0, 2.0, 5.0, 6.0, 7.0]);
        let same = time_scaled(&log, 1.0, &Mounting::IDENTITY, DT);
        assert_eq!(same.get(Column::GapSteps).unwrap(), &[0.0, 0.0, 0.0, 2.0, 0.0, 0.0]);
        assert_eq!(same.get(Column::GyroX), log.get(Column::GyroX));
        // Twice as fast: samples 0, 2, (4 missing), 6 — at twice the rate.
        let fast = time_scaled(&log, 2.0, &Mounting::IDENTITY, DT);
        assert_eq!(fast.get(Column::GapSteps).unwrap(), &[0.0, 0.0, 1.0]);
        assert_eq!(fast.get(Column::GyroX).unwrap(), &[0.0, 4.0, 12.0]);
        let times: Vec<f64> = fast.time_s().iter().map(|t| (t * 100.0).round()).collect();
        assert_eq!(times, [0.0, 1.0, 3.0]);
        // Half as fast: 0, 0.5, …, 2, then 2.5 … 4.5 in the gap (2.5 needs sample 3), 5 …
        let slow = time_scaled(&log, 0.5, &Mounting::IDENTITY, DT);
        assert_eq!(slow.get(Column::GyroX).unwrap(), &[0.0, 0.25, 0.5, 0.75, 1.0, 2.5, 2.75, 3.0, 3.25, 3.5]);
        assert_eq!(slow.get(Column::GapSteps).unwrap(), &[0.0, 0.0, 0.0, 0.0, 0.0, 5.0, 0.0, 0.0, 0.0, 0.0]);
    }

    #[test]
    fn a_remounting_undone_is_the_identity_and_rotates_gyro_and_accelerometer_alike() {
        let mut log = flapping(1.0, 3.0);
        for (column, angle_deg) in Column::ATTITUDE.into_iter().zip([5.0, -10.0, 30.0]) {
            log.set(column, vec![angle_deg; log.len()]);
        }
        let mounting = Mounting::new(["+y", "-x", "+z"].map(|a| a.try_into().unwrap())).unwrap();
        let mount = Variant { tilt_deg: 15.0, tilt_axis_deg: 40.0, heading_deg: 70.0, ..Variant::IDENTITY }.mount();
        let there = remounted(&log, mount, &mounting);
        let back = remounted(&there, mount.inverse(), &mounting);
        for column in Column::GYRO.into_iter().chain(Column::ACC).chain(Column::ATTITUDE) {
            let error = max_error(back.get(column).unwrap(), log.get(column).unwrap(), 0..log.len());
            assert!(error < 1e-3, "{}: {error}", column.name());
        }
        // A rotation keeps lengths; the same one turns both vectors.
        let (g, a) = (log.vectors(Column::GYRO).unwrap(), log.vectors(Column::ACC).unwrap());
        let (g2, a2) = (there.vectors(Column::GYRO).unwrap(), there.vectors(Column::ACC).unwrap());
        for k in [3, 50] {
            assert!((vec3(g2[k]).length() - vec3(g[k]).length()).abs() < 1e-3);
            assert!((vec3(g2[k]).dot(vec3(a2[k])) - vec3(g[k]).dot(vec3(a[k]))).abs() < 1e-3);
        }
    }

    #[test]
    fn sensor_errors_are_gain_times_value_plus_bias_plus_noise_within_its_bound() {
        let log = flapping(1.0, 3.0);
        let variant = Variant {
            gyro_gain: [1.1, 0.9, 1.0],
            gyro_bias_dps: [0.5, 0.0, -2.0],
            acc_gain: [1.0, 1.0, 0.95],
            acc_bias_g: [0.0, 0.01, 0.0],
            noise_lsb: 0.5,
            noise_seed: 3,
            ..Variant::IDENTITY
        };
        let erred = with_sensor_errors(&log, &variant);
        let (x, y) = (log.get(Column::GyroZ).unwrap()[7], erred.get(Column::GyroZ).unwrap()[7]);
        assert!((y - (x - 2.0)).abs() <= 0.5 * GYRO_LSB_DPS + 1e-6);
        let (x, y) = (log.get(Column::GyroX).unwrap()[7], erred.get(Column::GyroX).unwrap()[7]);
        assert!((y - (1.1 * x + 0.5)).abs() <= 0.5 * GYRO_LSB_DPS + 1e-6);
        let (x, y) = (log.get(Column::AccZ).unwrap()[7], erred.get(Column::AccZ).unwrap()[7]);
        assert!((y - 0.95 * x).abs() <= 0.5 * ACC_LSB_G + 1e-6);
        // Noise is there, and the same seed draws it again.
        assert_ne!(erred.get(Column::AccY).unwrap()[7], 0.01);
        assert_eq!(with_sensor_errors(&log, &variant).get(Column::AccY), erred.get(Column::AccY));
    }

    #[test]
    fn variants_are_drawn_per_log_within_their_ranges_and_again_the_same() {
        let config = AugmentConfig {
            variants: 20,
            seed: 7,
            tilt_max_deg: 20.0,
            heading_max_deg: 30.0,
            gyro_bias_dps: 1.0,
            acc_bias_g: 0.02,
            gain_error: 0.05,
            noise_lsb: 1.0,
            frequency_hz: Some([2.0, 4.5]),
        };
        let variants = config.variants("a.csv", Some(3.0));
        assert_eq!(variants.len(), 20);
        assert_eq!(variants, config.variants("a.csv", Some(3.0)));
        assert_ne!(variants, config.variants("b.csv", Some(3.0)));
        for v in &variants {
            assert!((2.0..=4.5).contains(&(v.time_scale * 3.0)), "{v:?}");
            assert!((0.0..=20.0).contains(&v.tilt_deg) && v.heading_deg.abs() <= 30.0);
            assert!(v.gyro_bias_dps.iter().all(|b| b.abs() <= 1.0) && v.acc_bias_g.iter().all(|b| b.abs() <= 0.02));
            assert!(v.gyro_gain.iter().chain(&v.acc_gain).all(|g| (g - 1.0).abs() <= 0.05));
        }
        // No wingbeat: no time scaling.
        assert!(config.variants("a.csv", None).iter().all(|v| v.time_scale == 1.0));
        let bad = AugmentConfig { gain_error: -0.1, ..config.clone() };
        assert!(bad.invalid().unwrap().contains("gain_error"));
        let bad = AugmentConfig { frequency_hz: Some([4.0, 2.0]), ..config };
        assert!(bad.invalid().unwrap().contains("frequency_hz"));
    }
}
