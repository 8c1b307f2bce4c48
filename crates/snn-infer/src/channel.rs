//! The signals a network reads or writes, by the code an artifact stores and the
//! flight-log column (or derived channel) name a training config uses.

/// One least significant bit of a 16-bit MEMS gyroscope at ±2000 °/s full scale, °/s.
pub const GYRO_LSB_DPS: f32 = 1.0 / 16.4;
/// One least significant bit of a 16-bit MEMS accelerometer at ±16 g full scale, g.
pub const ACC_LSB_G: f32 = 1.0 / 2048.0;

/// Signals a network reads or writes, by code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Channel {
    /// Gyro rate about body x (roll axis), deg/s.
    GyroX = 1,
    /// Gyro rate about body y (pitch axis), deg/s.
    GyroY = 2,
    /// Gyro rate about body z (yaw axis), deg/s.
    GyroZ = 3,
    /// Specific force along body x, g.
    AccX = 4,
    /// Specific force along body y, g.
    AccY = 5,
    /// Specific force along body z, g.
    AccZ = 6,
    /// Roll angle (body label), deg.
    Roll = 7,
    /// Pitch angle (body label), deg.
    Pitch = 8,
    /// Yaw angle (body label), deg.
    Yaw = 9,
    /// The per-step yaw rate: backward difference of the yaw over one step, wrapped, deg/s.
    YawRate = 10,
    /// Pitch reference, deg.
    RefPitch = 11,
    /// Yaw reference, deg.
    RefYaw = 12,
    /// `wrap(reference yaw − yaw)`.
    YawError = 13,
    /// Symmetric CPG offset (pitch control), deg.
    OffsetPitch = 14,
    /// Differential CPG offset (yaw control), deg.
    OffsetYaw = 15,
    /// Left servo pulse width, µs.
    PwmLeft = 16,
    /// Right servo pulse width, µs.
    PwmRight = 17,
    /// The yaw rate without the wingbeat's oscillation (yaw change over the last wingbeat).
    YawRateSlow = 18,
    /// The heading rate the IMU implies through the Euler-rate kinematics
    /// ([`crate::heading`]).
    HeadingRateImu = 19,
    /// The per-step yaw rate less its wingbeat harmonics: no lag, and an integral that
    /// follows the yaw's.
    YawRateSteady = 20,
    /// The yaw rate less the heading rate the Euler kinematics give at the estimator's own
    /// roll and pitch, bounded: the output of the kinematic yaw head ([`crate::yaw::YawRateHead`]).
    YawRateCorrection = 21,
}

impl Channel {
    /// The six IMU channels, gyro then accelerometer, x y z.
    pub const IMU: [Channel; 6] =
        [Channel::GyroX, Channel::GyroY, Channel::GyroZ, Channel::AccX, Channel::AccY, Channel::AccZ];

    /// Every channel, in code order.
    pub const ALL: [Channel; 21] = [
        Channel::GyroX,
        Channel::GyroY,
        Channel::GyroZ,
        Channel::AccX,
        Channel::AccY,
        Channel::AccZ,
        Channel::Roll,
        Channel::Pitch,
        Channel::Yaw,
        Channel::YawRate,
        Channel::RefPitch,
        Channel::RefYaw,
        Channel::YawError,
        Channel::OffsetPitch,
        Channel::OffsetYaw,
        Channel::PwmLeft,
        Channel::PwmRight,
        Channel::YawRateSlow,
        Channel::HeadingRateImu,
        Channel::YawRateSteady,
        Channel::YawRateCorrection,
    ];

    /// The channel of a code.
    pub fn from_code(code: u32) -> Option<Channel> {
        Channel::ALL.iter().copied().find(|c| *c as u32 == code)
    }

    /// The flight-log column (or derived channel) name it stands for.
    pub fn name(self) -> &'static str {
        match self {
            Channel::GyroX => "gyro_x_dps",
            Channel::GyroY => "gyro_y_dps",
            Channel::GyroZ => "gyro_z_dps",
            Channel::AccX => "acc_x_g",
            Channel::AccY => "acc_y_g",
            Channel::AccZ => "acc_z_g",
            Channel::Roll => "roll_deg",
            Channel::Pitch => "pitch_deg",
            Channel::Yaw => "yaw_deg",
            Channel::YawRate => "yaw_rate_target_dps",
            Channel::RefPitch => "ref_pitch_deg",
            Channel::RefYaw => "ref_yaw_deg",
            Channel::YawError => "yaw_error_deg",
            Channel::OffsetPitch => "offset_pitch_deg",
            Channel::OffsetYaw => "offset_yaw_deg",
            Channel::PwmLeft => "pwm_left_us",
            Channel::PwmRight => "pwm_right_us",
            Channel::YawRateSlow => "yaw_rate_slow_dps",
            Channel::HeadingRateImu => "heading_rate_imu_dps",
            Channel::YawRateSteady => "yaw_rate_steady_dps",
            Channel::YawRateCorrection => "yaw_rate_correction_dps",
        }
    }

    /// The resolution of the sensor behind an IMU channel, in the channel's unit (`None` for
    /// every other channel): the scale of the perturbations a network must be robust to.
    pub fn sensor_lsb(self) -> Option<f32> {
        match self {
            Channel::GyroX | Channel::GyroY | Channel::GyroZ => Some(GYRO_LSB_DPS),
            Channel::AccX | Channel::AccY | Channel::AccZ => Some(ACC_LSB_G),
            _ => None,
        }
    }

    /// A yaw rate (the cascade integrates it into the yaw).
    pub fn is_yaw_rate(self) -> bool {
        matches!(self, Channel::YawRate | Channel::YawRateSlow | Channel::YawRateSteady)
    }

    /// The channel of a name.
    pub fn from_name(name: &str) -> Option<Channel> {
        Channel::ALL.iter().copied().find(|c| c.name() == name)
    }
}
