//! Reduced-order flight simulator of the 26 g flapping-wing robot.
//!
//! The attitude is the sum of a *slow* part, the cycle-averaged response to the wing
//! strokes, and an *undulation* phase-locked to the wingbeat:
//!
//! - pitch and roll: second-order `θ̈ = ω²(trim + gain·o − θ) − 2ζω·θ̇ + d`, driven by the
//!   symmetric stroke offset (pitch) or, weakly, the differential one (roll);
//! - yaw: first-order rate `τ·ψ̈ = gain·o_ψ + drift − ψ̇`, driven by the differential offset;
//! - `d`: gust torques, an Ornstein–Uhlenbeck process per axis;
//! - undulation: a few harmonics of the CPG phase per axis (the body pitch swings ±35°),
//!   varying smoothly in amplitude and phase from beat to beat;
//! - jitter: broadband body motion not locked to the wingbeat (low-passed noise).
//!
//! The offsets the slow dynamics feel are the strokes minus the CPG's oscillation, so a
//! CPG-agnostic controller's pulses drive the same model (whatever they add to the rhythm
//! acts as offset). The
//! state advances at `integration_rate_hz` (≥ 1 kHz); the IMU model samples it at 100 Hz.
//! Angles are in body labels, like every log (see `snn_infer::mounting`): the simulated
//! attitude is the flight controller's, so the onboard Madgwick filter estimates exactly
//! these angles. Control effectiveness and flapping accelerations scale with the square of
//! the flapping frequency (forces ∝ f²); the undulation angles do not (inertial forces and
//! inertial response both ∝ f²).

use std::f32::consts::PI;

use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use snn_infer::angle::wrap_deg;
use snn_infer::cpg::Strokes;
use snn_infer::mounting::Mounting;

/// A second-order attitude channel.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisDynamics {
    pub natural_frequency_rad_s: f32,
    pub damping_ratio: f32,
    /// Equilibrium angle with zero offset, deg.
    pub trim_deg: f32,
    /// Equilibrium change per degree of driving offset.
    pub offset_gain: f32,
}

/// The yaw channel: offset → yaw rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct YawDynamics {
    /// Steady yaw rate per degree of differential offset, deg/s.
    pub offset_gain_dps_per_deg: f32,
    pub time_constant_s: f32,
}

/// `Σ aₕ·sin(h·φ + pₕ)`, h = 1, 2, …
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Harmonics {
    pub amplitudes: Vec<f32>,
    pub phases_deg: Vec<f32>,
}

impl Harmonics {
    /// Value and derivative with respect to φ.
    fn evaluate(&self, phase_rad: f32) -> (f32, f32) {
        let (mut value, mut slope) = (0.0, 0.0);
        for (h, (a, p)) in self.amplitudes.iter().zip(&self.phases_deg).enumerate() {
            let h = (h + 1) as f32;
            let (s, c) = (h * phase_rad + p.to_radians()).sin_cos();
            value += a * s;
            slope += a * h * c;
        }
        (value, slope)
    }

    /// Each amplitude scaled by `1 + amplitude·N(0, 1)` (at least 0), each phase shifted by
    /// `phase_deg·N(0, 1)`.
    fn randomised(&self, amplitude: f32, phase_deg: f32, rng: &mut impl Rng) -> Harmonics {
        let mut normal = || rng.sample::<f32, _>(StandardNormal);
        Harmonics {
            amplitudes: self.amplitudes.iter().map(|a| a * (1.0 + amplitude * normal()).max(0.0)).collect(),
            phases_deg: self.phases_deg.iter().map(|p| p + phase_deg * normal()).collect(),
        }
    }

    /// Every amplitude times `scale`, and the whole series delayed by `delay_deg` of the
    /// fundamental's phase (harmonic h shifted by `h·delay_deg`).
    fn scaled_and_delayed(&self, scale: f32, delay_deg: f32) -> Harmonics {
        Harmonics {
            amplitudes: self.amplitudes.iter().map(|a| a * scale).collect(),
            phases_deg: self.phases_deg.iter().enumerate().map(|(h, p)| p - (h + 1) as f32 * delay_deg).collect(),
        }
    }

    fn is_valid(&self) -> bool {
        self.amplitudes.len() == self.phases_deg.len()
            && self.amplitudes.iter().chain(&self.phases_deg).all(|v| v.is_finite())
            && self.amplitudes.iter().all(|a| *a >= 0.0)
    }
}

/// Wingbeat-locked body oscillation, deg, per body-labelled axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UndulationConfig {
    pub roll: Harmonics,
    pub pitch: Harmonics,
    pub yaw: Harmonics,
    /// Beat-to-beat amplitude variation (standard deviation, fraction of the amplitude).
    pub beat_variation: f32,
    /// Beat-to-beat phase variation relative to the CPG (standard deviation), rad.
    pub beat_phase_jitter_rad: f32,
}

/// Broadband body motion that is not locked to the wingbeat: per axis, noise through a
/// second-order low-pass (damping 0.7), so that the angle has standard deviation
/// `angle_deg` and the rate about `2π·frequency_hz·angle_deg`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JitterConfig {
    pub angle_deg: [f32; 3],
    pub frequency_hz: f32,
}

/// Flapping-induced specific force, g, per body axis (at the nominal frequency).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlappingAccelerationConfig {
    pub x: Harmonics,
    pub y: Harmonics,
    pub z: Harmonics,
}

/// Gust torques.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DisturbanceConfig {
    /// Stationary standard deviation of the angular acceleration, deg/s², roll/pitch/yaw.
    pub std_deg_s2: [f32; 3],
    pub correlation_time_s: f32,
}

/// Per-flight randomisation of the robot's wingbeat: each harmonic of the undulation and of
/// the flapping acceleration drawn once per flight around its configured value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomisationConfig {
    /// Relative standard deviation of each harmonic amplitude, fraction.
    pub harmonic_amplitude: f32,
    /// Standard deviation of each harmonic phase, deg.
    pub harmonic_phase_deg: f32,
    /// Servo delay, s: uniform range of the per-flight delay between the commanded strokes
    /// and the wings (and so the body) following them, rounded to control periods.
    pub servo_delay_s: [f32; 2],
    /// How strongly the wingbeat rocks the body in roll, which the robot's trims and wing
    /// asymmetries set: per flight, the roll undulation's amplitudes times a factor uniform in
    /// this range (default `[1, 1]`: as configured)…
    #[serde(default = "unit_range")]
    pub roll_undulation_scale: [f32; 2],
    /// …and the roll undulation delayed against the wingbeat by a phase uniform in ± this, deg
    /// of the fundamental (default 0). With the pitch swing, these set the rectified yaw rate
    /// the gyro's z axis reads without the heading turning (coning).
    #[serde(default)]
    pub roll_undulation_delay_deg: f32,
}

fn unit_range() -> [f32; 2] {
    [1.0, 1.0]
}

impl RandomisationConfig {
    /// This flight's servo delay in control periods.
    /// A fixed delay draws nothing (a flight's stream is the one it had without this draw).
    pub fn servo_delay_steps(&self, control_period_s: f32, rng: &mut impl Rng) -> usize {
        let [low, high] = self.servo_delay_s;
        let delay_s = if low == high { low } else { rng.random_range(low..=high) };
        (delay_s / control_period_s).round() as usize
    }
}

/// Everything the robot model is configured by.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulatorConfig {
    pub integration_rate_hz: f32,
    /// Flapping frequency the effectiveness and accelerations are calibrated at, Hz.
    pub nominal_frequency_hz: f32,
    /// Stroke amplitude the undulation is calibrated at, deg.
    pub nominal_amplitude_deg: f32,
    pub roll: AxisDynamics,
    pub pitch: AxisDynamics,
    pub yaw: YawDynamics,
    pub undulation: UndulationConfig,
    pub flapping_acceleration: FlappingAccelerationConfig,
    pub disturbance: DisturbanceConfig,
    pub jitter: JitterConfig,
    pub randomisation: RandomisationConfig,
}

/// A configuration value out of range: the key and what it must be.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InvalidValue {
    pub key: String,
    pub expected: &'static str,
}

fn require(ok: bool, key: &str, expected: &'static str) -> Result<(), InvalidValue> {
    if ok { Ok(()) } else { Err(InvalidValue { key: key.to_owned(), expected }) }
}

impl SimulatorConfig {
    /// Checks the values the model divides by or integrates with. Keys are relative to the
    /// `simulator` table.
    pub fn validate(&self) -> Result<(), InvalidValue> {
        let positive = |v: f32| v.is_finite() && v > 0.0;
        let non_negative = |v: f32| v.is_finite() && v >= 0.0;
        require(self.integration_rate_hz >= 1000.0, "integration_rate_hz", "≥ 1000")?;
        require(positive(self.nominal_frequency_hz), "nominal_frequency_hz", "finite and > 0")?;
        require(positive(self.nominal_amplitude_deg), "nominal_amplitude_deg", "finite and > 0")?;
        for (name, axis) in [("roll", &self.roll), ("pitch", &self.pitch)] {
            require(
                positive(axis.natural_frequency_rad_s),
                &format!("{name}.natural_frequency_rad_s"),
                "finite and > 0",
            )?;
            require(non_negative(axis.damping_ratio), &format!("{name}.damping_ratio"), "finite and ≥ 0")?;
            require(axis.trim_deg.is_finite(), &format!("{name}.trim_deg"), "finite")?;
            require(axis.offset_gain.is_finite(), &format!("{name}.offset_gain"), "finite")?;
        }
        require(self.yaw.offset_gain_dps_per_deg.is_finite(), "yaw.offset_gain_dps_per_deg", "finite")?;
        require(positive(self.yaw.time_constant_s), "yaw.time_constant_s", "finite and > 0")?;
        let u = &self.undulation;
        for (name, h) in [("roll", &u.roll), ("pitch", &u.pitch), ("yaw", &u.yaw)] {
            require(h.is_valid(), &format!("undulation.{name}"), "as many phases as amplitudes, amplitudes ≥ 0")?;
        }
        require(non_negative(u.beat_variation), "undulation.beat_variation", "finite and ≥ 0")?;
        require(non_negative(u.beat_phase_jitter_rad), "undulation.beat_phase_jitter_rad", "finite and ≥ 0")?;
        let j = &self.jitter;
        require(j.angle_deg.iter().all(|v| non_negative(*v)), "jitter.angle_deg", "finite and ≥ 0")?;
        require(positive(j.frequency_hz), "jitter.frequency_hz", "finite and > 0")?;
        let a = &self.flapping_acceleration;
        for (name, h) in [("x", &a.x), ("y", &a.y), ("z", &a.z)] {
            require(
                h.is_valid(),
                &format!("flapping_acceleration.{name}"),
                "as many phases as amplitudes, amplitudes ≥ 0",
            )?;
        }
        let r = &self.randomisation;
        require(non_negative(r.harmonic_amplitude), "randomisation.harmonic_amplitude", "finite and ≥ 0")?;
        require(non_negative(r.harmonic_phase_deg), "randomisation.harmonic_phase_deg", "finite and ≥ 0")?;
        let [low, high] = r.servo_delay_s;
        require(
            non_negative(low) && low <= high && high <= 0.2,
            "randomisation.servo_delay_s",
            "[low, high] with 0 ≤ low ≤ high ≤ 0.2",
        )?;
        let [low, high] = r.roll_undulation_scale;
        require(
            non_negative(low) && low <= high && high.is_finite(),
            "randomisation.roll_undulation_scale",
            "[low, high] with 0 ≤ low ≤ high",
        )?;
        require(
            non_negative(r.roll_undulation_delay_deg) && r.roll_undulation_delay_deg <= 180.0,
            "randomisation.roll_undulation_delay_deg",
            "finite and in [0, 180]",
        )?;
        let d = &self.disturbance;
        require(d.std_deg_s2.iter().all(|v| non_negative(*v)), "disturbance.std_deg_s2", "finite and ≥ 0")?;
        require(positive(d.correlation_time_s), "disturbance.correlation_time_s", "finite and > 0")
    }
}

impl SimulatorConfig {
    /// This flight's robot: every harmonic drawn per `randomisation`, then the roll
    /// undulation's scale and delay. What is not randomised draws nothing (a flight's stream
    /// is the one it had without it).
    pub fn randomised(&self, rng: &mut impl Rng) -> SimulatorConfig {
        let r = self.randomisation;
        let mut config = self.clone();
        if r.harmonic_amplitude != 0.0 || r.harmonic_phase_deg != 0.0 {
            let mut draw = |h: &Harmonics| h.randomised(r.harmonic_amplitude, r.harmonic_phase_deg, rng);
            let (u, f) = (&mut config.undulation, &mut config.flapping_acceleration);
            (u.roll, u.pitch, u.yaw) = (draw(&u.roll), draw(&u.pitch), draw(&u.yaw));
            (f.x, f.y, f.z) = (draw(&f.x), draw(&f.y), draw(&f.z));
        }
        let [low, high] = r.roll_undulation_scale;
        let scale = if low == high { low } else { rng.random_range(low..=high) };
        let delay = r.roll_undulation_delay_deg;
        let delay_deg = if delay == 0.0 { 0.0 } else { rng.random_range(-delay..=delay) };
        config.undulation.roll = config.undulation.roll.scaled_and_delayed(scale, delay_deg);
        config
    }
}

/// Per-flight variations of the robot, drawn by the scenario.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FlightVariation {
    /// Added to the roll and pitch trims, deg.
    pub roll_trim_deg: f32,
    pub pitch_trim_deg: f32,
    /// Constant yaw drift, deg/s.
    pub yaw_drift_dps: f32,
}

/// What the wings do during one control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WingInput {
    /// Stroke angles commanded for this step, deg (`None`: parked).
    pub strokes: Option<Strokes>,
    /// Wingbeat phase at the start of the step, rad, and its rate, rad/s.
    pub phase_rad: f32,
    pub phase_rate_rad_s: f32,
    /// Stroke amplitude, deg.
    pub amplitude_deg: f32,
}

/// The instantaneous motion the IMU senses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// Attitude, body labels, deg.
    pub attitude_deg: [f32; 3],
    /// Body angular rate, deg/s, body axes.
    pub rate_dps: [f32; 3],
    /// Specific force, g, body axes (without sensor noise).
    pub specific_force_g: [f32; 3],
}

/// The simulated robot.
#[derive(Debug, Clone)]
pub struct Simulator {
    config: SimulatorConfig,
    variation: FlightVariation,
    mounting: Mounting,
    control_period_s: f32,
    /// Slow roll, pitch (deg) and their rates (deg/s); yaw and yaw rate.
    slow: [f32; 3],
    slow_rate: [f32; 3],
    disturbance: [f32; 3],
    /// Jitter angles and rates, deg and deg/s.
    jitter: [f32; 3],
    jitter_rate: [f32; 3],
    /// Beat-to-beat undulation scale and phase shift at the start and end of the beat.
    beat_scale: [f32; 2],
    beat_phase: [f32; 2],
    flying: bool,
    wing: WingInput,
}

impl Simulator {
    /// A robot at rest on the ground at `attitude_deg` (body labels).
    pub fn new(
        config: &SimulatorConfig,
        variation: FlightVariation,
        mounting: Mounting,
        control_period_s: f32,
        attitude_deg: [f32; 3],
    ) -> Simulator {
        Simulator {
            config: config.clone(),
            variation,
            mounting,
            control_period_s,
            slow: attitude_deg,
            slow_rate: [0.0; 3],
            disturbance: [0.0; 3],
            jitter: [0.0; 3],
            jitter_rate: [0.0; 3],
            beat_scale: [1.0, 1.0],
            beat_phase: [0.0, 0.0],
            flying: false,
            wing: WingInput { strokes: None, phase_rad: 0.0, phase_rate_rad_s: 0.0, amplitude_deg: 0.0 },
        }
    }

    /// Ground truth and sensed motion now.
    pub fn motion(&self) -> Motion {
        let c = &self.config;
        let wing = &self.wing;
        let amplitude_scale = if self.flying { wing.amplitude_deg / c.nominal_amplitude_deg } else { 0.0 };
        // Undulation scale and phase vary linearly over the beat, from one beat's draw to
        // the next, so that the motion stays smooth.
        let beat_fraction = wing.phase_rad / (2.0 * PI);
        let beat_rate = wing.phase_rate_rad_s / (2.0 * PI);
        let lerp = |pair: [f32; 2]| pair[0] + (pair[1] - pair[0]) * beat_fraction;
        let scale = amplitude_scale * lerp(self.beat_scale);
        let scale_rate = amplitude_scale * (self.beat_scale[1] - self.beat_scale[0]) * beat_rate;
        let phase = wing.phase_rad + lerp(self.beat_phase);
        let phase_rate = wing.phase_rate_rad_s + (self.beat_phase[1] - self.beat_phase[0]) * beat_rate;
        let mut attitude = self.slow;
        let mut rates = self.slow_rate;
        for (axis, harmonics) in [&c.undulation.roll, &c.undulation.pitch, &c.undulation.yaw].into_iter().enumerate() {
            let (value, slope) = harmonics.evaluate(phase);
            attitude[axis] += scale * value + self.jitter[axis];
            rates[axis] += scale * slope * phase_rate + scale_rate * value + self.jitter_rate[axis];
        }
        attitude[2] = wrap_deg(attitude[2]);

        // Body rates of the flight-controller frame from its ZYX Euler angles and rates.
        let [fc_roll, fc_pitch, _] = self.mounting.fc_euler_from_body(attitude).map(f32::to_radians);
        let [roll_rate, pitch_rate, yaw_rate] = self.mounting.fc_euler_from_body(rates);
        let (sr, cr) = fc_roll.sin_cos();
        let (sp, cp) = fc_pitch.sin_cos();
        let fc_rates =
            [roll_rate - yaw_rate * sp, pitch_rate * cr + yaw_rate * cp * sr, -pitch_rate * sr + yaw_rate * cp * cr];
        let gravity_fc = [-sp, sr * cp, cr * cp];
        let mut specific_force = self.mounting.body_from_fc(gravity_fc);
        if self.flying {
            let frequency_scale = (wing.phase_rate_rad_s / (2.0 * PI * c.nominal_frequency_hz)).powi(2);
            let a = &c.flapping_acceleration;
            for (axis, harmonics) in [&a.x, &a.y, &a.z].into_iter().enumerate() {
                specific_force[axis] += amplitude_scale * frequency_scale * harmonics.evaluate(phase).0;
            }
        }
        Motion {
            attitude_deg: attitude,
            rate_dps: self.mounting.body_from_fc(fc_rates),
            specific_force_g: specific_force,
        }
    }

    /// Applies `input` for one control period.
    pub fn advance(&mut self, input: WingInput, rng: &mut impl Rng) {
        let c = &self.config;
        self.wing = input;
        if input.strokes.is_some() && !self.flying {
            self.flying = true;
        }
        if !self.flying {
            return;
        }
        // The offsets are what the strokes add to the CPG's oscillation (for CPG-aware
        // commands exactly the commanded offsets; for direct pulses, whatever deviates).
        let (pitch_offset, yaw_offset) = match input.strokes {
            Some(strokes) => {
                let oscillation = input.amplitude_deg * input.phase_rad.sin();
                let (left, right) = (strokes.left_deg - oscillation, strokes.right_deg - oscillation);
                (0.5 * (left + right), 0.5 * (left - right))
            }
            None => (0.0, 0.0),
        };

        let frequency_scale = (input.phase_rate_rad_s / (2.0 * PI * c.nominal_frequency_hz)).powi(2);
        let d = &c.disturbance;
        let decay = (-self.control_period_s / d.correlation_time_s).exp();
        for (axis, value) in self.disturbance.iter_mut().enumerate() {
            let shock: f32 = rng.sample(StandardNormal);
            *value = *value * decay + d.std_deg_s2[axis] * (1.0 - decay * decay).sqrt() * shock;
        }
        // Jitter: held white noise of variance σ²·4ζ/(ωT) approximates the white drive
        // that gives the low-pass output standard deviation σ.
        let w_jitter = 2.0 * PI * c.jitter.frequency_hz;
        let drive_gain = (4.0 * 0.7 / (w_jitter * self.control_period_s)).sqrt();
        let jitter_drive = c.jitter.angle_deg.map(|a| a * drive_gain * rng.sample::<f32, _>(StandardNormal));
        let substeps = (c.integration_rate_hz * self.control_period_s).round().max(1.0) as usize;
        let dt = self.control_period_s / substeps as f32;
        let roll_target =
            c.roll.trim_deg + self.variation.roll_trim_deg + frequency_scale * c.roll.offset_gain * yaw_offset;
        let pitch_target =
            c.pitch.trim_deg + self.variation.pitch_trim_deg + frequency_scale * c.pitch.offset_gain * pitch_offset;
        let yaw_rate_target =
            frequency_scale * c.yaw.offset_gain_dps_per_deg * yaw_offset + self.variation.yaw_drift_dps;
        for _ in 0..substeps {
            for (axis, (dynamics, target)) in [(&c.roll, roll_target), (&c.pitch, pitch_target)].into_iter().enumerate()
            {
                let w = dynamics.natural_frequency_rad_s;
                let acceleration = w * w * (target - self.slow[axis])
                    - 2.0 * dynamics.damping_ratio * w * self.slow_rate[axis]
                    + self.disturbance[axis];
                self.slow_rate[axis] += acceleration * dt;
                self.slow[axis] += self.slow_rate[axis] * dt;
            }
            let yaw_acceleration = (yaw_rate_target - self.slow_rate[2]) / c.yaw.time_constant_s + self.disturbance[2];
            self.slow_rate[2] += yaw_acceleration * dt;
            self.slow[2] = wrap_deg(self.slow[2] + self.slow_rate[2] * dt);
            for ((angle, rate), drive) in self.jitter.iter_mut().zip(&mut self.jitter_rate).zip(jitter_drive) {
                *rate += (w_jitter * w_jitter * (drive - *angle) - 1.4 * w_jitter * *rate) * dt;
                *angle += *rate * dt;
            }
        }
        // The wingbeat phase moves on; a completed beat draws the next beat's scale.
        let next_phase = input.phase_rad + input.phase_rate_rad_s * self.control_period_s;
        self.wing.phase_rad = snn_infer::angle::wrap_phase_rad(next_phase);
        if next_phase >= 2.0 * PI {
            let (draw, shift): (f32, f32) = (rng.sample(StandardNormal), rng.sample(StandardNormal));
            self.beat_scale = [self.beat_scale[1], (1.0 + c.undulation.beat_variation * draw).max(0.0)];
            self.beat_phase = [self.beat_phase[1], c.undulation.beat_phase_jitter_rad * shift];
        }
    }

    /// Kicks the slow body rates (a collision or gust), deg/s.
    pub fn kick(&mut self, rate_dps: [f32; 3]) {
        for (rate, kick) in self.slow_rate.iter_mut().zip(rate_dps) {
            *rate += kick;
        }
    }

    /// In the air yet?
    pub fn flying(&self) -> bool {
        self.flying
    }
}
