//! Madgwick 6-axis orientation filter (gyroscope + accelerometer, no magnetometer).
//!
//! The update is the gradient-descent form of x-io Technologies' reference implementation
//! (`MadgwickAHRSupdateIMU`), which is what the robot runs: the quaternion `[w, x, y, z]`
//! rotates sensor-frame vectors into the earth frame, gyro rates are in rad/s, the
//! accelerometer is normalised (any unit), and the step is a fixed `1 / sample_rate_hz`.
//! Euler angles follow the ZYX (yaw–pitch–roll) convention, in degrees.

use crate::angle::DEG_PER_RAD;

/// Unit quaternion `[w, x, y, z]`.
pub type Quaternion = [f32; 4];

/// Filter gain.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize, serde::Serialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct MadgwickConfig {
    /// Gradient-descent gain β (rad/s). The robot flies with a high gain, ≈ 0.8.
    pub beta: f32,
}

impl MadgwickConfig {
    /// Builds the filter, starting from `attitude`; it integrates over a fixed step of
    /// `sample_period_s`.
    pub fn init(&self, attitude: Quaternion, sample_period_s: f32) -> Madgwick {
        Madgwick { q: attitude, beta: self.beta, sample_period_s }
    }
}

/// Why a sample was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleRejected {
    /// A gyro or accelerometer component is NaN or infinite; the attitude is unchanged.
    NonFinite,
}

/// The filter state: the attitude quaternion, the gain β and the fixed integration step.
/// Built by [`MadgwickConfig::init`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Madgwick {
    q: Quaternion,
    beta: f32,
    sample_period_s: f32,
}

impl Madgwick {
    /// Current attitude.
    pub fn quaternion(&self) -> Quaternion {
        self.q
    }

    /// Replaces the attitude (re-anchoring after a gap in the data, for instance).
    pub fn set_quaternion(&mut self, q: Quaternion) {
        self.q = q;
    }

    /// Current attitude as ZYX Euler angles `[roll, pitch, yaw]` in degrees.
    pub fn euler_deg(&self) -> [f32; 3] {
        euler_deg_from_quaternion(self.q)
    }

    /// One filter step. `gyro_rad_s` in rad/s, `acc` in any unit (it is normalised); an
    /// all-zero accelerometer reading skips the correction, as in the reference code.
    ///
    /// Returns [`SampleRejected::NonFinite`] (and leaves the attitude unchanged) for a NaN or
    /// infinite component.
    ///
    /// At rest on a level surface (no rotation, gravity along +z) the filter pulls a tilted
    /// start back to level (roll and pitch ≈ 0; the accelerometer does not see the yaw, which
    /// this filter has no magnetometer to correct):
    ///
    /// ```rust
    /// use snn_infer::madgwick::{quaternion_from_euler_deg, MadgwickConfig};
    ///
    /// let start = quaternion_from_euler_deg([10.0, -5.0, 0.0]);
    /// let mut filter = MadgwickConfig { beta: 0.1 }.init(start, 0.01);
    /// for _ in 0..500 {
    ///     // 5 s at 100 Hz: gyro still (rad/s), accelerometer level (g).
    ///     filter.update([0.0; 3], [0.0, 0.0, 1.0]).unwrap();
    /// }
    /// let [roll, pitch, _yaw] = filter.euler_deg();
    /// assert!(roll.abs() < 0.05 && pitch.abs() < 0.05, "roll {roll}, pitch {pitch} (deg)");
    /// assert!(filter.update([f32::NAN, 0.0, 0.0], [0.0, 0.0, 1.0]).is_err());
    /// ```
    pub fn update(&mut self, gyro_rad_s: [f32; 3], acc: [f32; 3]) -> Result<(), SampleRejected> {
        if !gyro_rad_s.iter().chain(acc.iter()).all(|v| v.is_finite()) {
            return Err(SampleRejected::NonFinite);
        }
        let [q0, q1, q2, q3] = self.q;
        let [gx, gy, gz] = gyro_rad_s;
        // Rate of change of the quaternion from the gyroscope.
        let mut q_dot = [
            0.5 * (-q1 * gx - q2 * gy - q3 * gz),
            0.5 * (q0 * gx + q2 * gz - q3 * gy),
            0.5 * (q0 * gy - q1 * gz + q3 * gx),
            0.5 * (q0 * gz + q1 * gy - q2 * gx),
        ];
        let [ax, ay, az] = acc;
        let acc_norm = libm::sqrtf(ax * ax + ay * ay + az * az);
        if acc_norm > 0.0 {
            let (ax, ay, az) = (ax / acc_norm, ay / acc_norm, az / acc_norm);
            let (two_q0, two_q1, two_q2, two_q3) = (2.0 * q0, 2.0 * q1, 2.0 * q2, 2.0 * q3);
            let (four_q0, four_q1, four_q2) = (4.0 * q0, 4.0 * q1, 4.0 * q2);
            let (eight_q1, eight_q2) = (8.0 * q1, 8.0 * q2);
            let (q0q0, q1q1, q2q2, q3q3) = (q0 * q0, q1 * q1, q2 * q2, q3 * q3);
            // Gradient of the objective that aligns measured and predicted gravity.
            let s = [
                four_q0 * q2q2 + two_q2 * ax + four_q0 * q1q1 - two_q1 * ay,
                four_q1 * q3q3 - two_q3 * ax + 4.0 * q0q0 * q1 - two_q0 * ay - four_q1
                    + eight_q1 * q1q1
                    + eight_q1 * q2q2
                    + four_q1 * az,
                4.0 * q0q0 * q2 + two_q0 * ax + four_q2 * q3q3 - two_q3 * ay - four_q2
                    + eight_q2 * q1q1
                    + eight_q2 * q2q2
                    + four_q2 * az,
                4.0 * q1q1 * q3 - two_q1 * ax + 4.0 * q2q2 * q3 - two_q2 * ay,
            ];
            let s_norm = libm::sqrtf(s.iter().map(|v| v * v).sum());
            // At the exact optimum the gradient vanishes; there is nothing to correct.
            if s_norm > 0.0 {
                for (qd, si) in q_dot.iter_mut().zip(s) {
                    *qd -= self.beta * si / s_norm;
                }
            }
        }
        let mut q = [q0, q1, q2, q3];
        for (qi, qd) in q.iter_mut().zip(q_dot) {
            *qi += qd * self.sample_period_s;
        }
        self.q = normalized(q);
        Ok(())
    }
}

fn normalized(q: Quaternion) -> Quaternion {
    let norm = libm::sqrtf(q.iter().map(|v| v * v).sum());
    q.map(|v| v / norm)
}

/// ZYX Euler angles `[roll, pitch, yaw]` (degrees) of a unit quaternion.
pub fn euler_deg_from_quaternion(q: Quaternion) -> [f32; 3] {
    let [q0, q1, q2, q3] = q;
    let roll = libm::atan2f(q0 * q1 + q2 * q3, 0.5 - q1 * q1 - q2 * q2);
    let sin_pitch = (-2.0 * (q1 * q3 - q0 * q2)).clamp(-1.0, 1.0);
    let pitch = libm::asinf(sin_pitch);
    let yaw = libm::atan2f(q1 * q2 + q0 * q3, 0.5 - q2 * q2 - q3 * q3);
    [roll * DEG_PER_RAD, pitch * DEG_PER_RAD, yaw * DEG_PER_RAD]
}

/// Unit quaternion of ZYX Euler angles `[roll, pitch, yaw]` in degrees.
pub fn quaternion_from_euler_deg(euler_deg: [f32; 3]) -> Quaternion {
    let [roll, pitch, yaw] = euler_deg.map(|a| 0.5 * a / DEG_PER_RAD);
    let (sr, cr) = (libm::sinf(roll), libm::cosf(roll));
    let (sp, cp) = (libm::sinf(pitch), libm::cosf(pitch));
    let (sy, cy) = (libm::sinf(yaw), libm::cosf(yaw));
    [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]
}

#[cfg(test)]
mod tests {
    use super::*;

    const IDENTITY: Quaternion = [1.0, 0.0, 0.0, 0.0];

    fn tilted_20_deg() -> [f32; 3] {
        let tilt = 20.0_f32.to_radians();
        [-9.81 * libm::sinf(tilt), 0.0, 9.81 * libm::cosf(tilt)]
    }

    #[test]
    fn one_update_matches_independent_implementation() {
        let config = MadgwickConfig { beta: 0.1 };
        let mut filter = config.init(IDENTITY, 0.01);
        filter.update([0.01, -0.02, 0.03], tilted_20_deg()).unwrap();
        let expected: [f64; 4] = [0.9999995825, 4.9999979125e-5, 8.9999962425e-4, 1.4999993738e-4];
        for (got, want) in filter.quaternion().iter().zip(expected) {
            assert!((f64::from(*got) - want).abs() < 1e-7 * want.abs().max(1e-3), "{got} vs {want}");
        }
    }

    #[test]
    fn pitch_converges_to_accelerometer_tilt() {
        // Stationary, tilted 20° nose-up: 2000 updates (20 s at β = 0.1) settle on +20.00°.
        let config = MadgwickConfig { beta: 0.1 };
        let mut filter = config.init(IDENTITY, 0.01);
        for _ in 0..2000 {
            filter.update([0.0; 3], tilted_20_deg()).unwrap();
        }
        let [roll, pitch, _] = filter.euler_deg();
        assert!((pitch - 20.0).abs() < 0.005, "pitch {pitch}");
        assert!(roll.abs() < 0.5, "roll {roll}");
    }

    #[test]
    fn euler_round_trip() {
        for euler in [[10.0, -20.0, 30.0], [-75.0, 5.0, -170.0], [0.0, 0.0, 0.0]] {
            let back = euler_deg_from_quaternion(quaternion_from_euler_deg(euler));
            for (a, b) in euler.iter().zip(back) {
                assert!((a - b).abs() < 1e-3, "{euler:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn non_finite_sample_leaves_attitude_unchanged() {
        let config = MadgwickConfig { beta: 0.8 };
        let mut filter = config.init(quaternion_from_euler_deg([5.0, 10.0, 15.0]), 0.01);
        let before = filter.quaternion();
        assert_eq!(filter.update([f32::NAN, 0.0, 0.0], [0.0, 0.0, 1.0]), Err(SampleRejected::NonFinite));
        assert_eq!(filter.update([0.0, 0.0, 0.0], [0.0, f32::INFINITY, 1.0]), Err(SampleRejected::NonFinite));
        assert_eq!(filter.quaternion(), before);
    }

    #[test]
    fn zero_accelerometer_integrates_gyro_only() {
        let config = MadgwickConfig { beta: 0.8 };
        let mut filter = config.init(IDENTITY, 0.01);
        // 90°/s about z for one second: yaw +90°.
        for _ in 0..100 {
            filter.update([0.0, 0.0, core::f32::consts::FRAC_PI_2], [0.0; 3]).unwrap();
        }
        assert!((filter.euler_deg()[2] - 90.0).abs() < 0.01);
    }
}
