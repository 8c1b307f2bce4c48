//! The closed loop at 100 Hz: IMU → estimator → controller → CPG → simulator → IMU.
//!
//! Estimator and controller are the onboard traits (`snn_infer::flight`), so the baseline
//! stack flies here today and the learned networks plug in unchanged. The flight begins as
//! the firmware does: the gyro bias is estimated from stationary samples (not logged), the
//! logged part starts with the wings parked on the ground, then the robot takes off.

use std::collections::VecDeque;
use std::f32::consts::PI;

use rand::Rng;
use snn_infer::cpg::{Offsets, Strokes};
use snn_infer::flight::{Command, Controller, Estimator, ImuSample};
use snn_infer::gyro_bias::GyroBiasConfig;
use snn_infer::pwm::Pulses;
use snn_infer::stack::StackConfig;

use crate::imu::ImuConfig;
use crate::log::{Column, FlightLog};
use crate::scenario::Pilot;
use crate::simulator::{FlightVariation, Simulator, SimulatorConfig, WingInput};

/// Everything that defines one flight except the estimator, controller and pilot.
#[derive(Debug, Clone)]
pub struct FlightSetup<'a> {
    pub stack: &'a StackConfig,
    pub simulator: &'a SimulatorConfig,
    pub imu: &'a ImuConfig,
    pub gyro_bias: GyroBiasConfig,
    pub variation: FlightVariation,
    /// Flapping frequency at the start and the end of the flight (linear in between), Hz.
    pub frequency_hz: [f32; 2],
    /// Logged time on the ground with parked wings before take-off, s.
    pub parked_s: f32,
    /// Logged duration, s.
    pub duration_s: f32,
    /// Resting attitude on the ground, deg (body labels).
    pub resting_attitude_deg: [f32; 3],
}

/// Flies one flight; returns its log: IMU (bias-corrected, as the estimator saw it), the
/// references flown, the CPG state, the pulses applied and the ground truth.
pub fn fly(
    setup: &FlightSetup,
    estimator: &mut dyn Estimator,
    controller: &mut dyn Controller,
    pilot: &mut dyn Pilot,
    rng: &mut impl Rng,
) -> FlightLog {
    let stack = setup.stack;
    let dt = stack.sample_period_s();
    let steps = (setup.duration_s / dt).round() as usize;
    let mut sim = Simulator::new(setup.simulator, setup.variation, stack.mounting, dt, setup.resting_attitude_deg);
    let mut imu = setup.imu.init(rng);

    // Firmware start-up: bias from stationary samples (bounded, in case it never settles).
    let mut bias = setup.gyro_bias.init();
    for _ in 0..10 * setup.gyro_bias.startup_samples.max(1) {
        if bias.bias_dps().is_some() {
            break;
        }
        let reading = imu.read(&sim.motion(), 0.0, dt, rng);
        bias.correct(reading.gyro_dps);
    }
    let bias_dps = bias.bias_dps().unwrap_or([0.0; 3]);

    let mut cpg = stack.cpg();
    let mut pending: VecDeque<Command> = VecDeque::new();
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

    for k in 0..steps {
        let t = k as f32 * dt;
        let motion = sim.motion();
        let flying = t >= setup.parked_s;
        let amplitude = if flying { stack.cpg.amplitude_deg } else { 0.0 };
        let vibration = amplitude / setup.simulator.nominal_amplitude_deg;
        let reading = imu.read(&motion, vibration, dt, rng);
        let sample = ImuSample { gyro_dps: [0, 1, 2].map(|i| reading.gyro_dps[i] - bias_dps[i]), acc_g: reading.acc_g };
        let estimate = estimator.estimate(&sample);
        let pilot_step = pilot.step(dt, rng);
        let command = controller.command(&estimate, &sample, &pilot_step.references);

        let progress = if steps > 1 { k as f32 / (steps - 1) as f32 } else { 0.0 };
        let frequency = setup.frequency_hz[0] + (setup.frequency_hz[1] - setup.frequency_hz[0]) * progress;
        cpg.retune(frequency, amplitude, dt);
        let phase = cpg.phase_rad();

        let perturbed = match command {
            Command::Offsets(o) if flying => Command::Offsets(Offsets {
                pitch_deg: o.pitch_deg + pilot_step.offset_perturbation.pitch_deg,
                yaw_deg: o.yaw_deg + pilot_step.offset_perturbation.yaw_deg,
            }),
            other => other,
        };
        pending.push_back(perturbed);
        let applied = if pending.len() > pilot.command_delay_steps() {
            pending.pop_front().expect("non-empty")
        } else {
            Command::Offsets(Offsets::default())
        };
        let servos = &stack.servos;
        let (strokes, pulses): (Option<Strokes>, Pulses) = match applied {
            Command::Offsets(offsets) => {
                let strokes = cpg.step(offsets);
                (strokes, servos.pulses(strokes))
            }
            Command::Pulses(pulses) => {
                cpg.advance(1);
                let strokes = flying.then(|| Strokes {
                    left_deg: servos.left.stroke_deg(pulses.left_us),
                    right_deg: servos.right.stroke_deg(pulses.right_us),
                });
                (strokes, if flying { pulses } else { servos.pulses(None) })
            }
        };
        if let Some(kick) = pilot_step.kick_dps.filter(|_| sim.flying()) {
            sim.kick(kick);
        }
        sim.advance(
            WingInput { strokes, phase_rad: phase, phase_rate_rad_s: 2.0 * PI * frequency, amplitude_deg: amplitude },
            rng,
        );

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
    log
}
