//! The closed loop at 100 Hz: IMU → the onboard cascade → simulator → IMU.
//!
//! What flies is `snn_infer::cascade::Cascade` — input guard, estimator, controller and the
//! actuator that turns commands into servo pulses — the same code as firmware, over the
//! baseline stack or the learned networks alike. The harness adds only what the world
//! does: the pilot's command delay and offset perturbations (between the cascade's
//! decision and its actuation), the flapping frequency (the CPG's, retuned each step) and
//! take-off (amplitude zero, wings parked, before it). The flight begins as the firmware
//! does: the gyro bias is estimated from stationary samples (not logged), the logged part
//! starts with the wings parked on the ground, then the robot takes off.

use std::collections::VecDeque;
use std::f32::consts::PI;

use rand::Rng;
use snn_infer::cascade::{Cascade, Decision};
use snn_infer::cpg::Offsets;
use snn_infer::flight::{Command, Controller, Estimator, ImuSample};
use snn_infer::stack::StackConfig;

use crate::imu::ImuConfig;
use crate::log::{Column, FlightLog};
use crate::residual::ResidualInjection;
use crate::scenario::Pilot;
use crate::simulator::{FlightVariation, Simulator, SimulatorConfig, WingInput};

/// Everything that defines one flight except the estimator, controller and pilot.
#[derive(Debug, Clone)]
pub struct FlightSetup<'a> {
    pub stack: &'a StackConfig,
    pub simulator: &'a SimulatorConfig,
    pub imu: &'a ImuConfig,
    pub variation: FlightVariation,
    /// Flapping frequency at the start and the end of the flight (linear in between), Hz.
    pub frequency_hz: [f32; 2],
    /// Logged time on the ground with parked wings before take-off, s.
    pub parked_s: f32,
    /// Logged duration, s.
    pub duration_s: f32,
    /// Resting attitude on the ground, deg (body labels).
    pub resting_attitude_deg: [f32; 3],
    /// Recorded residuals added to the IMU while flapping; none: the IMU model alone.
    pub residual: Option<ResidualInjection<'a>>,
}

/// A flown flight.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightRecord {
    /// IMU (bias-corrected, as the cascade saw it), the references flown, the CPG state, the
    /// pulses applied and the ground truth.
    pub log: FlightLog,
    /// What the cascade estimated and commanded at each row.
    pub decisions: Vec<Decision>,
}

/// Flies one flight with `cascade`.
pub fn fly<E: Estimator, C: Controller>(
    setup: &FlightSetup,
    cascade: &mut Cascade<E, C>,
    pilot: &mut dyn Pilot,
    rng: &mut impl Rng,
) -> FlightRecord {
    let stack = setup.stack;
    let dt = stack.sample_period_s();
    let steps = (setup.duration_s / dt).round() as usize;
    // This flight's robot and sensor, drawn around the configured ones.
    let simulator = setup.simulator.randomised(rng);
    let mut sim = Simulator::new(&simulator, setup.variation, stack.mounting, dt, setup.resting_attitude_deg);
    let mut imu = setup.imu.randomised(rng).init(rng);
    let servo_delay = simulator.randomisation.servo_delay_steps(dt, rng);
    // Drawn from a stream of its own: the flight's own stream is the same with or without.
    let mut residual = setup.residual.map(|r| (r.library.stream(r.seed), r.scale));
    let mut servo: VecDeque<WingInput> = VecDeque::with_capacity(servo_delay + 1);

    // Firmware start-up: bias from stationary samples (bounded, in case it never settles).
    let mut bias = stack.gyro_bias.init();
    for _ in 0..10 * stack.gyro_bias.startup_samples.max(1) {
        if bias.bias_dps().is_some() {
            break;
        }
        let reading = imu.read(&sim.motion(), 0.0, dt, rng);
        bias.correct(reading.gyro_dps);
    }
    let bias_dps = bias.bias_dps().unwrap_or([0.0; 3]);

    let mut tracker = StrokeTracker::new(2.0 * PI * setup.frequency_hz[0], stack.cpg.amplitude_deg);
    let mut pending: VecDeque<Option<Command>> = VecDeque::new();
    let mut log_columns: Vec<(Column, Vec<f32>)> = [
        Column::GyroX,
        Column::GyroY,
        Column::GyroZ,
        Column::AccX,
        Column::AccY,
        Column::AccZ,
        Column::CpgPhase,
        Column::CpgAmplitude,
        Column::PwmLeft,
        Column::PwmRight,
        Column::TrueRoll,
        Column::TruePitch,
        Column::TrueYaw,
    ]
    .into_iter()
    .map(|c| (c, Vec::with_capacity(steps)))
    .collect();
    let (mut ref_pitch, mut ref_yaw) = (Vec::with_capacity(steps), Vec::with_capacity(steps));
    let (mut flies_pitch, mut flies_yaw) = (false, false);
    let mut decisions = Vec::with_capacity(steps);

    for k in 0..steps {
        let t = k as f32 * dt;
        let motion = sim.motion();
        let flying = t >= setup.parked_s;
        let amplitude = if flying { stack.cpg.amplitude_deg } else { 0.0 };
        let vibration = amplitude / setup.simulator.nominal_amplitude_deg;
        let mut reading = imu.read(&motion, vibration, dt, rng);
        if let Some((stream, scale)) = residual.as_mut().filter(|_| vibration > 0.0) {
            reading = imu.perturbed(reading, stream.next_row(), *scale * vibration);
        }
        let sample = ImuSample { gyro_dps: [0, 1, 2].map(|i| reading.gyro_dps[i] - bias_dps[i]), acc_g: reading.acc_g };
        let pilot_step = pilot.step(dt, rng);
        let decision = cascade.decide(&sample, &pilot_step.references);
        decisions.push(decision);

        let progress = if steps > 1 { k as f32 / (steps - 1) as f32 } else { 0.0 };
        let frequency = setup.frequency_hz[0] + (setup.frequency_hz[1] - setup.frequency_hz[0]) * progress;
        cascade.actuator_mut().cpg_mut().retune(frequency, amplitude, dt);

        let perturbed = match decision.command {
            Some(Command::Offsets(o)) if flying => Some(Command::Offsets(Offsets {
                pitch_deg: o.pitch_deg + pilot_step.offset_perturbation.pitch_deg,
                yaw_deg: o.yaw_deg + pilot_step.offset_perturbation.yaw_deg,
            })),
            other => other,
        };
        pending.push_back(perturbed);
        let applied = if pending.len() > pilot.command_delay_steps() {
            pending.pop_front().expect("non-empty")
        } else {
            Some(Command::Offsets(Offsets::default()))
        };
        let actuation = cascade.actuate(applied.as_ref());
        let (phase, strokes, pulses) = (actuation.cpg_phase_rad, actuation.strokes, actuation.pulses);
        // The body's wingbeat follows the wings: the CPG's rhythm for CPG offsets, the
        // strokes' own rhythm for direct pulses (a CPG-agnostic controller's).
        let wing = match (applied, strokes) {
            (Some(Command::Pulses(_)), Some(s)) => tracker.update(0.5 * (s.left_deg + s.right_deg), dt),
            _ => {
                tracker.follow(phase, 2.0 * PI * frequency, amplitude);
                (phase, 2.0 * PI * frequency, amplitude)
            }
        };
        if let Some(kick) = pilot_step.kick_dps.filter(|_| sim.flying()) {
            sim.kick(kick);
        }
        // The wings follow the command `servo_delay` steps late (parked until then).
        servo.push_back(WingInput { strokes, phase_rad: wing.0, phase_rate_rad_s: wing.1, amplitude_deg: wing.2 });
        let parked = WingInput { strokes: None, phase_rad: 0.0, phase_rate_rad_s: 0.0, amplitude_deg: 0.0 };
        let wings = if servo.len() > servo_delay { servo.pop_front().expect("non-empty") } else { parked };
        sim.advance(wings, rng);

        let row = [
            sample.gyro_dps[0],
            sample.gyro_dps[1],
            sample.gyro_dps[2],
            sample.acc_g[0],
            sample.acc_g[1],
            sample.acc_g[2],
            phase,
            amplitude,
            pulses.left_us,
            pulses.right_us,
            motion.attitude_deg[0],
            motion.attitude_deg[1],
            motion.attitude_deg[2],
        ];
        for ((_, column), value) in log_columns.iter_mut().zip(row) {
            column.push(value);
        }
        if let Some(r) = pilot_step.references.pitch_deg {
            ref_pitch.push(r);
            flies_pitch = true;
        }
        if let Some(r) = pilot_step.references.yaw_deg {
            ref_yaw.push(r);
            flies_yaw = true;
        }
    }

    let mut log = FlightLog::new((0..steps).map(|k| k as f64 / f64::from(stack.sample_rate_hz)).collect());
    log.set(Column::GapSteps, vec![0.0; steps]);
    for (column, values) in log_columns {
        log.set(column, values);
    }
    if flies_pitch {
        log.set(Column::RefPitch, ref_pitch);
    }
    if flies_yaw {
        log.set(Column::RefYaw, ref_yaw);
    }
    FlightRecord { log, decisions }
}

/// The wingbeat of directly commanded strokes, followed online: phase, rate and amplitude
/// of the symmetric stroke, as the CPG would report them (phase 0 at an upward crossing of
/// the stroke's mid-range). Rate and amplitude come from the last whole cycle; without a
/// crossing for 1 s the wings count as no longer flapping.
#[derive(Debug, Clone, Copy, PartialEq)]
struct StrokeTracker {
    phase_rad: f32,
    rate_rad_s: f32,
    amplitude_deg: f32,
    /// Extremes of the current cycle, and the mid-range of the last one.
    high_deg: f32,
    low_deg: f32,
    middle_deg: f32,
    previous_deg: Option<f32>,
    /// Since the last upward crossing, s (`None` before the first).
    since_crossing_s: Option<f32>,
    /// Gone below the mid-range since the last crossing (hysteresis against jitter).
    armed: bool,
}

impl StrokeTracker {
    fn new(rate_rad_s: f32, amplitude_deg: f32) -> Self {
        StrokeTracker {
            phase_rad: 0.0,
            rate_rad_s,
            amplitude_deg,
            high_deg: f32::NEG_INFINITY,
            low_deg: f32::INFINITY,
            middle_deg: 0.0,
            previous_deg: None,
            since_crossing_s: None,
            armed: false,
        }
    }

    /// Takes the CPG's state while the CPG makes the rhythm.
    fn follow(&mut self, phase_rad: f32, rate_rad_s: f32, amplitude_deg: f32) {
        *self = StrokeTracker { phase_rad, rate_rad_s, amplitude_deg, ..StrokeTracker::new(rate_rad_s, amplitude_deg) };
    }

    /// One commanded symmetric stroke, deg; returns `(phase, rate, amplitude)` for the step.
    fn update(&mut self, stroke_deg: f32, dt: f32) -> (f32, f32, f32) {
        self.high_deg = self.high_deg.max(stroke_deg);
        self.low_deg = self.low_deg.min(stroke_deg);
        let band = 0.25 * self.amplitude_deg;
        if stroke_deg < self.middle_deg - band {
            self.armed = true;
        }
        let mut advanced = false;
        if let Some(previous) = self.previous_deg
            && self.armed
            && previous < self.middle_deg
            && stroke_deg >= self.middle_deg
        {
            // Crossed between the samples: interpolate when.
            let after_s = dt * (stroke_deg - self.middle_deg) / (stroke_deg - previous).max(1e-6);
            if let Some(since) = self.since_crossing_s {
                let period_s = since + dt - after_s;
                if period_s > 0.1 && period_s < 2.0 {
                    self.rate_rad_s = 2.0 * std::f32::consts::PI / period_s;
                }
                self.amplitude_deg = 0.5 * (self.high_deg - self.low_deg);
                self.middle_deg = 0.5 * (self.high_deg + self.low_deg);
            }
            self.since_crossing_s = Some(after_s);
            self.phase_rad = self.rate_rad_s * after_s;
            (self.high_deg, self.low_deg, self.armed) = (stroke_deg, stroke_deg, false);
            advanced = true;
        }
        if !advanced {
            if let Some(since) = self.since_crossing_s.as_mut() {
                *since += dt;
                if *since > 1.0 {
                    self.amplitude_deg = 0.0;
                }
            }
            if self.previous_deg.is_some() {
                self.phase_rad = snn_infer::angle::wrap_phase_rad(self.phase_rad + self.rate_rad_s * dt);
            }
        }
        // The mid-range before the first whole cycle: the first stroke seen.
        if self.previous_deg.is_none() {
            self.middle_deg = stroke_deg;
        }
        self.previous_deg = Some(stroke_deg);
        (self.phase_rad, self.rate_rad_s, self.amplitude_deg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stroke_tracker_locks_onto_another_rhythm() {
        // Strokes of a 2.5 Hz, 50° wingbeat with a 4° mean; the tracker starts at 3.25 Hz, 64°.
        let (dt, rate) = (0.01_f32, 2.0 * PI * 2.5);
        let mut tracker = StrokeTracker::new(2.0 * PI * 3.25, 64.0);
        let mut worst_late_phase_error = 0.0_f32;
        for k in 0..400 {
            let true_phase = snn_infer::angle::wrap_phase_rad(rate * k as f32 * dt + 1.0);
            let (phase, rate_rad_s, amplitude) = tracker.update(4.0 + 50.0 * true_phase.sin(), dt);
            if k >= 200 {
                let error = snn_infer::angle::wrap_deg((phase - true_phase).to_degrees()).abs();
                worst_late_phase_error = worst_late_phase_error.max(error);
                assert!((rate_rad_s / rate - 1.0).abs() < 0.03, "rate {rate_rad_s} at step {k}");
                assert!((amplitude - 50.0).abs() < 2.5, "amplitude {amplitude} at step {k}");
            }
        }
        assert!(worst_late_phase_error < 10.0, "phase error {worst_late_phase_error}°");
    }

    #[test]
    fn stroke_tracker_sees_wings_stop() {
        let mut tracker = StrokeTracker::new(2.0 * PI * 3.25, 64.0);
        for k in 0..100 {
            tracker.update(60.0 * (2.0 * PI * 3.25 * k as f32 * 0.01).sin(), 0.01);
        }
        let mut last = (0.0, 0.0, 1.0);
        for _ in 0..150 {
            last = tracker.update(5.0, 0.01);
        }
        assert_eq!(last.2, 0.0);
    }
}
