//! The heading rate the IMU implies through the Euler-rate kinematics: an input an estimator
//! network may read (`heading_rate_imu_dps`) instead of learning the kinematics itself.
//!
//! A flapping robot's gyro z is not its heading rate. The wingbeat swings the body in pitch
//! while it rolls back and forth, and the product of the two has a mean (coning): on the
//! robot the gyro's z rate differs from the onboard Madgwick's heading rate by −14 to +1 °/s
//! from one flight to the next, and body-axis rates mix into the heading through the mean
//! tilt (the robot flies 13–35° nose down). The heading rate of the onboard Euler
//! convention (ZYX in the flight-controller frame, as [`crate::madgwick`]) is
//! `ψ̇ = (q·sin φ + r·cos φ) / cos θ`, which needs the attitude within the wingbeat. This
//! filter keeps one from the IMU alone, complementary: the low-passed accelerometer's tilt
//! (the slow part; a hovering robot's mean specific force is gravity's) plus the high-passed
//! integral of the Euler angle rates (the swing within the wingbeat), with one time
//! constant, [`TIME_CONSTANT_S`], for both, so that the two parts add to the whole.

use crate::flight::ImuSample;
use crate::mounting::Mounting;

/// Time constant of the complementary split, s: a few wingbeats (the robot's is ~0.1 s), so
/// the swing within a beat comes from the gyro and a gyro bias adds at most `bias × τ` to
/// the attitude.
pub const TIME_CONSTANT_S: f32 = 0.25;

/// Largest pitch the kinematics use (°): the Euler rates are singular at ±90°.
const MAX_TILT_DEG: f32 = 80.0;

/// The filter: the low-passed accelerometer tilt plus the high-passed Euler-rate swing (see
/// the module docs), and the heading rate of its last sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KinematicHeading {
    mounting: Mounting,
    sample_period_s: f32,
    /// Low-passed specific force, flight-controller frame, g; `None` before the first sample.
    acc_g: Option<[f32; 3]>,
    /// High-passed integral of the roll and pitch Euler rates (flight-controller frame), rad.
    swing_rad: [f32; 2],
    heading_rate_dps: f32,
}

impl KinematicHeading {
    /// A filter for an IMU mounted as `mounting`, sampled every `sample_period_s`; it has no
    /// attitude until its first sample.
    pub fn new(mounting: Mounting, sample_period_s: f32) -> Self {
        KinematicHeading { mounting, sample_period_s, acc_g: None, swing_rad: [0.0; 2], heading_rate_dps: 0.0 }
    }

    /// Takes one IMU sample (body axes); returns the heading rate, deg/s.
    pub fn update(&mut self, imu: &ImuSample) -> f32 {
        let gyro = self.mounting.fc_from_body(imu.gyro_dps);
        let acc = self.mounting.fc_from_body(imu.acc_g);
        let blend = self.sample_period_s / (TIME_CONSTANT_S + self.sample_period_s);
        let acc_g = match self.acc_g {
            Some(previous) => core::array::from_fn(|i| previous[i] + blend * (acc[i] - previous[i])),
            None => acc,
        };
        self.acc_g = Some(acc_g);
        let [ax, ay, az] = acc_g;
        let roll = libm::atan2f(ay, az) + self.swing_rad[0];
        let pitch = libm::atan2f(-ax, libm::sqrtf(ay * ay + az * az)) + self.swing_rad[1];
        let [roll_rate, pitch_rate, heading_rate] = euler_rates(gyro.map(f32::to_radians), roll, pitch);
        let keep = 1.0 - blend;
        self.swing_rad[0] = keep * (self.swing_rad[0] + roll_rate * self.sample_period_s);
        self.swing_rad[1] = keep * (self.swing_rad[1] + pitch_rate * self.sample_period_s);
        self.heading_rate_dps = heading_rate.to_degrees();
        self.heading_rate_dps
    }

    /// The last heading rate, deg/s.
    pub fn heading_rate_dps(&self) -> f32 {
        self.heading_rate_dps
    }

    /// Forgets the attitude (the next sample starts it again).
    pub fn reset(&mut self) {
        *self = KinematicHeading::new(self.mounting, self.sample_period_s);
    }
}

/// The heading rate at a known attitude, deg/s: the Euler kinematics of the IMU's body rates
/// (`gyro_dps`, body axes) at the roll and pitch an estimator outputs (body convention, deg) —
/// the kinematic yaw head's term ([`crate::yaw::YawRateHead`]). Unlike [`KinematicHeading`],
/// it keeps no state: the attitude within the wingbeat is the estimator's.
pub fn heading_rate_at_dps(mounting: &Mounting, gyro_dps: [f32; 3], roll_deg: f32, pitch_deg: f32) -> f32 {
    let [roll, pitch, _] = mounting.fc_euler_from_body([roll_deg, pitch_deg, 0.0]).map(f32::to_radians);
    let gyro = mounting.fc_from_body(gyro_dps).map(f32::to_radians);
    euler_rates(gyro, roll, pitch)[2].to_degrees()
}

/// The Euler angle rates (roll, pitch, heading; rad/s) of body rates `[p, q, r]` (rad/s) at
/// `roll` and `pitch` (rad), flight-controller frame, ZYX; the pitch is clamped short of the
/// singularity ([`MAX_TILT_DEG`]).
fn euler_rates([p, q, r]: [f32; 3], roll: f32, pitch: f32) -> [f32; 3] {
    let max_tilt = MAX_TILT_DEG.to_radians();
    let pitch = pitch.clamp(-max_tilt, max_tilt);
    let (sin_roll, cos_roll) = (libm::sinf(roll), libm::cosf(roll));
    // About the heading's axis, and the Euler rates of roll and pitch it implies.
    let vertical = q * sin_roll + r * cos_roll;
    [p + vertical * libm::tanf(pitch), q * cos_roll - r * sin_roll, vertical / libm::cosf(pitch)]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::madgwick::{euler_deg_from_quaternion, quaternion_from_euler_deg};
    use crate::mounting::SignedAxis;

    fn airpulse() -> Mounting {
        Mounting::new(["-y", "+x", "+z"].map(|a| SignedAxis::try_from(a).unwrap())).unwrap()
    }

    /// Rotates `v` (world) into the body of `q` (body-to-world quaternion).
    fn world_to_body(q: [f32; 4], v: [f32; 3]) -> [f32; 3] {
        let [w, x, y, z] = q;
        // Rotation matrix of q, transposed.
        let r = [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
        ];
        core::array::from_fn(|i| r[0][i] * v[0] + r[1][i] * v[1] + r[2][i] * v[2])
    }

    #[test]
    fn level_and_still_reads_the_yaw_gyro() {
        let mut h = KinematicHeading::new(Mounting::IDENTITY, 0.01);
        for _ in 0..200 {
            h.update(&ImuSample { gyro_dps: [0.0, 0.0, 30.0], acc_g: [0.0, 0.0, 1.0] });
        }
        assert!((h.heading_rate_dps() - 30.0).abs() < 1e-3, "{}", h.heading_rate_dps());
    }

    #[test]
    fn a_steady_tilt_divides_by_its_cosine() {
        // Pitched 30° nose down in the FC frame, turning about the world vertical at 40 °/s:
        // body rates (−sin θ·ψ̇, 0, cos θ·ψ̇) with θ the pitch; the heading rate is ψ̇.
        let theta = (-30.0_f32).to_radians();
        let imu = ImuSample {
            gyro_dps: [-libm::sinf(theta) * 40.0, 0.0, libm::cosf(theta) * 40.0],
            acc_g: [-libm::sinf(theta), 0.0, libm::cosf(theta)],
        };
        let mut h = KinematicHeading::new(Mounting::IDENTITY, 0.01);
        for _ in 0..300 {
            h.update(&imu);
        }
        assert!((h.heading_rate_dps() - 40.0).abs() < 0.05, "{}", h.heading_rate_dps());
        // The gyro's z alone reads cos 30° of it.
        assert!((imu.gyro_dps[2] - 34.64).abs() < 0.01);
    }

    /// A wingbeat-like motion integrated exactly: Euler angles (FC frame) roll ±8° and pitch
    /// ±25° around −30° at 10 Hz, a quarter period apart (coning), heading not turning. The
    /// IMU's gyro is the body rate of the Euler path, its accelerometer gravity in the body.
    /// The gyro's z then has a mean, the heading rate does not.
    fn coning_flight(mounting: Mounting, steps: usize) -> (f32, f32) {
        let dt = 0.01_f32;
        let mut h = KinematicHeading::new(mounting, dt);
        let f = 10.0 * core::f32::consts::TAU;
        let euler = |t: f32| {
            let roll = 8.0 * libm::sinf(f * t);
            let pitch = -30.0 + 25.0 * libm::cosf(f * t);
            [roll, pitch, 0.0]
        };
        let (mut gyro_z, mut heading) = (0.0, 0.0);
        for k in 0..steps {
            let t = k as f32 * dt;
            // Body rate from the Euler angles' rates (FC frame, ZYX).
            let ([roll, pitch, _], h_s) = (euler(t), 1e-4);
            let (a, b) = (euler(t - h_s), euler(t + h_s));
            let rate = |i: usize| (b[i] - a[i]).to_radians() / (2.0 * h_s);
            let (roll_r, pitch_r) = (roll.to_radians(), pitch.to_radians());
            let p = rate(0) - libm::sinf(pitch_r) * rate(2);
            let q = libm::cosf(roll_r) * rate(1) + libm::sinf(roll_r) * libm::cosf(pitch_r) * rate(2);
            let r = -libm::sinf(roll_r) * rate(1) + libm::cosf(roll_r) * libm::cosf(pitch_r) * rate(2);
            let fc_gyro = [p, q, r].map(f32::to_degrees);
            let fc_acc = world_to_body(quaternion_from_euler_deg([roll, pitch, 0.0]), [0.0, 0.0, 1.0]);
            let imu = ImuSample { gyro_dps: mounting.body_from_fc(fc_gyro), acc_g: mounting.body_from_fc(fc_acc) };
            let rate_dps = h.update(&imu);
            if k >= 100 {
                gyro_z += fc_gyro[2];
                heading += rate_dps;
            }
        }
        let n = (steps - 100) as f32;
        (gyro_z / n, heading / n)
    }

    #[test]
    fn coning_reads_in_the_gyro_but_not_in_the_heading() {
        let (gyro_z, heading) = coning_flight(Mounting::IDENTITY, 1100);
        // r = −sin φ·θ̇: its mean, small-angle, is ½·A_φ·A_θ·ω = ½·0.1396·0.4363·62.83 rad/s
        // = 109.7 °/s.
        assert!((gyro_z - 109.7).abs() < 1.0, "gyro z mean {gyro_z} °/s");
        assert!(heading.abs() < 0.03 * gyro_z, "heading rate {heading} °/s against gyro z {gyro_z} °/s");
        // The same motion through the robot's mounting reads the same heading rate.
        let (gyro_z_airpulse, heading_airpulse) = coning_flight(airpulse(), 1100);
        assert!((gyro_z_airpulse - gyro_z).abs() < 1e-3);
        assert!((heading_airpulse - heading).abs() < 1e-3);
    }

    #[test]
    fn at_a_known_attitude_the_heading_rate_is_the_euler_kinematics() {
        // Rolled 20° and pitched −30° (FC frame), turning at 40 °/s about the world vertical
        // with no roll or pitch rate: body rates (−sin θ, sin φ·cos θ, cos φ·cos θ)·ψ̇.
        let (phi, theta) = (20.0_f32.to_radians(), (-30.0_f32).to_radians());
        let fc_gyro = [-libm::sinf(theta), libm::sinf(phi) * libm::cosf(theta), libm::cosf(phi) * libm::cosf(theta)]
            .map(|x| 40.0 * x);
        let rate = heading_rate_at_dps(&Mounting::IDENTITY, fc_gyro, 20.0, -30.0);
        assert!((rate - 40.0).abs() < 1e-3, "{rate}");
        // Through the robot's mounting: the same motion in body axes and body-convention angles.
        let m = airpulse();
        let [roll, pitch, _] = m.body_euler_from_fc([20.0, -30.0, 0.0]);
        let rate = heading_rate_at_dps(&m, m.body_from_fc(fc_gyro), roll, pitch);
        assert!((rate - 40.0).abs() < 1e-3, "{rate}");
        // A pure roll rate does not turn the heading at any attitude.
        assert!(heading_rate_at_dps(&Mounting::IDENTITY, [50.0, 0.0, 0.0], 20.0, -30.0).abs() < 1e-4);
    }

    #[test]
    fn the_euler_convention_is_madgwicks() {
        // The quaternion helpers this test's flight is built with round-trip the Euler angles.
        let e = euler_deg_from_quaternion(quaternion_from_euler_deg([8.0, -30.0, 0.0]));
        assert!((e[0] - 8.0).abs() < 1e-3 && (e[1] + 30.0).abs() < 1e-3 && e[2].abs() < 1e-3, "{e:?}");
    }

    #[test]
    fn reset_restarts_from_the_next_sample() {
        let mut h = KinematicHeading::new(Mounting::IDENTITY, 0.01);
        let tilted = ImuSample { gyro_dps: [0.0, 0.0, 10.0], acc_g: [-0.5, 0.0, 0.866] };
        h.update(&tilted);
        h.reset();
        let level = ImuSample { gyro_dps: [0.0, 0.0, 10.0], acc_g: [0.0, 0.0, 1.0] };
        assert!((h.update(&level) - 10.0).abs() < 1e-4);
    }
}
