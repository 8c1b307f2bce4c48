//! The simulator and its closed loop against known answers.

mod common;

use datagen::calibration::spectral_peak_hz;
use datagen::dataset::DatasetConfig;
use datagen::harness::{FlightSetup, fly};
use datagen::imu::ImuConfig;
use datagen::log::Column;
use datagen::scenario::{Pilot, PilotStep};
use datagen::simulator::{FlightVariation, Simulator};
use rand::SeedableRng;
use rand::rngs::StdRng;
use snn_infer::artifact::{ArtifactBuf, LayerSpec, NetworkSpec, NeuronKind, build};
use snn_infer::cascade::{Cascade, NetworkController, NetworkEstimator};
use snn_infer::channel::Channel;
use snn_infer::cpg::Offsets;
use snn_infer::flight::{ImuSample, References};
use snn_infer::runtime::{EventSnn, LifVecs};
use snn_infer::stack::StackConfig;

fn silent_imu(config: &ImuConfig) -> ImuConfig {
    ImuConfig {
        gyro_noise_dps: 0.0,
        gyro_bias_dps: 0.0,
        gyro_bias_walk_dps_per_sqrt_s: 0.0,
        acc_noise_g: 0.0,
        vibration_gyro_dps: [0.0; 3],
        vibration_acc_g: [0.0; 3],
        ..*config
    }
}

#[test]
fn imu_at_rest_reads_gravity_and_no_rotation() {
    let config = DatasetConfig::load(&common::config("datagen.toml")).unwrap();
    let mut rng = StdRng::seed_from_u64(1);
    let mut imu = silent_imu(&config.dataset.imu).init(&mut rng);
    let level =
        Simulator::new(&config.dataset.simulator, FlightVariation::default(), config.stack.mounting, 0.01, [0.0; 3]);
    let reading = imu.read(&level.motion(), 0.0, 0.01, &mut rng);
    assert_eq!(reading.gyro_dps.map(f32::abs), [0.0; 3]);
    assert_eq!(reading.acc_g.map(f32::abs), [0.0, 0.0, 1.0]);

    // Nose 20° down: +sin 20° on x, cos 20° on z — and the onboard filter agrees.
    let tilted = Simulator::new(
        &config.dataset.simulator,
        FlightVariation::default(),
        config.stack.mounting,
        0.01,
        [0.0, -20.0, 0.0],
    );
    let reading = imu.read(&tilted.motion(), 0.0, 0.01, &mut rng);
    let s = 20.0_f32.to_radians().sin();
    assert!((reading.acc_g[0] - s).abs() < 1e-6 && reading.acc_g[1].abs() < 1e-6, "{:?}", reading.acc_g);
    let mut estimator = config.stack.attitude_estimator([0.0; 3]);
    let mut attitude = [0.0; 3];
    for _ in 0..500 {
        attitude = estimator.update(reading.gyro_dps, reading.acc_g);
    }
    // β = 0.8 is a large normalised-gradient step: the estimate dithers within ~0.5°.
    assert!((attitude[1] + 20.0).abs() < 0.6 && attitude[0].abs() < 0.6, "{attitude:?}");
}

/// Holds the pitch reference at `before_deg`, then steps it to `after_deg`.
struct StepPilot {
    before_deg: f32,
    after_deg: f32,
    step_at_s: f32,
    t_s: f32,
}

impl Pilot for StepPilot {
    fn step(&mut self, dt: f32, _rng: &mut dyn rand::RngCore) -> PilotStep {
        let pitch = if self.t_s < self.step_at_s { self.before_deg } else { self.after_deg };
        self.t_s += dt;
        PilotStep {
            references: References { pitch_deg: Some(pitch), yaw_deg: None },
            offset_perturbation: Offsets::default(),
            kick_dps: None,
        }
    }
}

fn baseline(stack: &StackConfig) -> Cascade<snn_infer::stack::AttitudeEstimator, snn_infer::stack::BaselineController> {
    Cascade::new(stack.attitude_estimator([0.0; 3]), stack.baseline_controller([0.0; 3]), &stack.onboard())
}

fn setup<'a>(config: &'a datagen::dataset::ResolvedConfig, frequency_hz: f32, duration_s: f32) -> FlightSetup<'a> {
    FlightSetup {
        stack: &config.stack,
        simulator: &config.dataset.simulator,
        imu: &config.dataset.imu,
        variation: FlightVariation::default(),
        frequency_hz: [frequency_hz; 2],
        parked_s: 2.0,
        duration_s,
        resting_attitude_deg: [0.0, -20.0, 0.0],
        residual: None,
    }
}

#[test]
fn undulation_follows_the_flapping_frequency() {
    let config = DatasetConfig::load(&common::config("datagen.toml")).unwrap();
    for frequency in [2.6_f32, 3.25, 3.9] {
        let mut stack = config.stack;
        stack.cpg.frequency_hz = frequency;
        let resolved = datagen::dataset::ResolvedConfig { stack, ..config.clone() };
        let mut pilot = StepPilot { before_deg: -20.0, after_deg: -20.0, step_at_s: 0.0, t_s: 0.0 };
        let mut rng = StdRng::seed_from_u64(5);
        let log = fly(&setup(&resolved, frequency, 30.0), &mut baseline(&stack), &mut pilot, &mut rng).log;
        let truth: Vec<f64> = log.get(Column::TruePitch).unwrap()[300..].iter().map(|v| f64::from(*v)).collect();
        let peak = spectral_peak_hz(&truth, 0.01, 1.5, 6.0);
        assert!((peak - f64::from(frequency)).abs() <= 0.01, "{frequency} Hz flight peaks at {peak} Hz");
    }
}

#[test]
fn baseline_tracks_a_pitch_step() {
    let config = DatasetConfig::load(&common::config("datagen.toml")).unwrap();
    let stack = config.stack;
    // Per-flight randomisation (harmonics, IMU levels) and gusts spread one flight's figures
    // (settled RMSE 3.0–9.1° over seeds 1–8): the medians over eight flights are checked.
    let mut figures: Vec<[f32; 4]> = (1..=8)
        .map(|seed| {
            let mut pilot = StepPilot { before_deg: -30.0, after_deg: -10.0, step_at_s: 15.0, t_s: 0.0 };
            let mut rng = StdRng::seed_from_u64(seed);
            let flown = fly(&setup(&config, 3.25, 30.0), &mut baseline(&stack), &mut pilot, &mut rng).log;
            let log = datagen::replay::replay_stack(&flown, &stack, datagen::replay::Start::Level).unwrap();
            let (reference, slow) = (log.get(Column::RefPitch).unwrap(), log.get(Column::PitchRls).unwrap());
            let rmse = |rows: std::ops::Range<usize>| {
                let n = rows.len() as f32;
                (rows.map(|k| (reference[k] - slow[k]).powi(2)).sum::<f32>() / n).sqrt()
            };
            // Settled before the step, the transient, settled again 3 s after it, the tail.
            let tail: f32 = slow[2500..3000].iter().sum::<f32>() / 500.0;
            [rmse(800..1500), rmse(1500..1800), rmse(1800..3000), tail]
        })
        .collect();
    let median = |i: usize, figures: &mut Vec<[f32; 4]>| {
        figures.sort_by(|a, b| a[i].total_cmp(&b[i]));
        0.5 * (figures[3][i] + figures[4][i])
    };
    let [before, transient, after, tail] = [0, 1, 2, 3].map(|i| median(i, &mut figures));
    eprintln!(
        "pitch step -30° → -10° (medians of 8 flights): RMSE settled before {before:.2}°, step transient {transient:.2}°, settled after {after:.2}°"
    );
    // The slow pitch still carries a few degrees of wingbeat residue and gusts.
    assert!(before < 4.0 && after < 4.0, "before {before}, after {after}");
    assert!(transient > after, "the step must show as a transient");
    assert!((tail + 10.0).abs() < 2.0, "slow pitch settles at {tail}");
}

/// A small spiking layer whose neurons fire at different rates.
fn layer(fan_in: usize, neurons: usize, weight: f32) -> LayerSpec {
    let spread = |k: usize, j: usize| weight * (((k * 7 + j * 3) % 11) as f32 / 5.0 - 0.8);
    LayerSpec {
        neurons,
        input_by_source: (0..fan_in * neurons).map(|i| spread(i % neurons, i / neurons)).collect(),
        recurrent_by_source: Some((0..neurons * neurons).map(|i| 0.2 * spread(i % neurons, i / neurons)).collect()),
        current_leak: vec![0.8; neurons],
        voltage_leak: vec![0.9; neurons],
        threshold: (0..neurons).map(|k| 0.5 + 0.2 * k as f32).collect(),
    }
}

/// An estimator and a controller (CPG offsets, or direct pulses large enough to reach the
/// servo limits).
fn networks(pulses: bool) -> [NetworkSpec; 2] {
    let estimator = NetworkSpec {
        kind: NeuronKind::Spiking,
        input_channels: Channel::IMU.to_vec(),
        output_channels: vec![Channel::Roll, Channel::Pitch, Channel::YawRateSlow],
        input_scale: vec![0.002, 0.002, 0.002, 0.5, 0.5, 0.5],
        output_scale: vec![0.0333, 0.0333, 0.05],
        layers: vec![layer(6, 8, 1.0)],
        readout_by_source: (0..24).map(|k| 0.05 * (k as f32 - 12.0)).collect(),
    };
    let inputs = vec![Channel::RefPitch, Channel::Pitch, Channel::GyroY];
    let (outputs, output_scale, readout): (Vec<Channel>, Vec<f32>, Vec<f32>) = if pulses {
        // ±1 spike-weight of 2.5 over 0.001 µs⁻¹: pulses from 1400 ± 2500 µs, beyond the limits.
        let readout = (0..12).map(|k| if k % 2 == 0 { 0.5 } else { -0.4 }).collect();
        (vec![Channel::PwmLeft, Channel::PwmRight], vec![0.001, 0.001], readout)
    } else {
        (vec![Channel::OffsetPitch], vec![0.1], (0..6).map(|k| 0.1 * k as f32 - 0.2).collect())
    };
    let controller = NetworkSpec {
        kind: NeuronKind::Spiking,
        input_scale: vec![0.0333, 0.0333, 0.002],
        layers: vec![layer(inputs.len(), 6, 1.5)],
        input_channels: inputs,
        output_channels: outputs,
        output_scale,
        readout_by_source: readout,
    };
    [estimator, controller]
}

#[test]
fn the_harness_flies_the_onboard_cascade_step_for_step() {
    let config = DatasetConfig::load(&common::config("datagen.toml")).unwrap();
    let stack = config.stack;
    for pulses in [false, true] {
        let buffer = ArtifactBuf::new(&build(&stack.onboard(), &networks(pulses)));
        let artifact = buffer.parse().unwrap();
        let cascade = || {
            let (e, c) = (artifact.estimator().unwrap(), artifact.controller().unwrap());
            let estimator =
                NetworkEstimator::new(EventSnn::new(e, LifVecs::new(8)).unwrap(), artifact.onboard()).unwrap();
            let controller =
                NetworkController::new(EventSnn::new(c, LifVecs::new(6)).unwrap(), artifact.onboard()).unwrap();
            Cascade::new(estimator, controller, artifact.onboard())
        };
        let mut pilot = StepPilot { before_deg: -30.0, after_deg: -10.0, step_at_s: 6.0, t_s: 0.0 };
        let mut rng = StdRng::seed_from_u64(3);
        let record = fly(&setup(&config, 3.25, 12.0), &mut cascade(), &mut pilot, &mut rng);
        let log = &record.log;

        // By hand: the logged samples and references through a fresh cascade, the CPG's
        // amplitude as logged (parked before take-off).
        let column = |c: Column| log.get(c).unwrap();
        let (amplitude, left, right) =
            (column(Column::CpgAmplitude), column(Column::PwmLeft), column(Column::PwmRight));
        let mut by_hand = cascade();
        let mut at_limit = 0;
        for k in 0..log.len() {
            let value = |c: Column| column(c)[k];
            let imu = ImuSample {
                gyro_dps: [Column::GyroX, Column::GyroY, Column::GyroZ].map(value),
                acc_g: [Column::AccX, Column::AccY, Column::AccZ].map(value),
            };
            let references = References { pitch_deg: Some(value(Column::RefPitch)), yaw_deg: None };
            by_hand.actuator_mut().cpg_mut().retune(3.25, amplitude[k], 0.01);
            let out = by_hand.step(&imu, &references);
            let pulses_by_hand = out.actuation.pulses;
            assert_eq!((pulses_by_hand.left_us, pulses_by_hand.right_us), (left[k], right[k]), "step {k}");
            assert_eq!(out.decision, record.decisions[k], "step {k}");
            at_limit += usize::from([left[k], right[k]].iter().any(|p| *p == 500.0 || *p == 2500.0));
        }
        // The direct-pulse flight reaches the servo limits, so the clamp is on the compared path.
        assert_eq!(at_limit > 0, pulses, "{at_limit} steps at a servo limit");
    }
}

#[test]
fn simulated_imu_is_spiky_and_its_wingbeat_sits_on_the_fundamental() {
    // The default simulator has the calibration table's impulses (docs/design/simulator.md);
    // the same without them is the smooth one.
    let config = DatasetConfig::load(&common::config("datagen-quick.toml")).unwrap();
    assert_eq!(config.dataset.imu.impulse_probability, 0.01, "impulses are on by default");
    let smooth = {
        let mut c = config.clone();
        c.dataset.imu.impulse_probability = 0.0;
        c
    };
    let spectral = |config: &datagen::dataset::ResolvedConfig| {
        let entry = &datagen::dataset::demonstration_flights(config, 1)[0];
        let log = datagen::dataset::generate_flight(config, entry);
        datagen::calibration::statistics(&log, 0.01).unwrap().spectral.unwrap()
    };
    let (spiky, smooth) = (spectral(&config), spectral(&smooth));
    // Pitch rate: the fundamental carries most of the power (over 2/3; the real logs: 3/4).
    let gyro_y = spiky.band_power[1];
    assert!(gyro_y[0] > 2.0 * gyro_y[1..].iter().sum::<f64>(), "{gyro_y:?}");
    // Accelerometer x and y: heavy-tailed with impulses, near-Gaussian without.
    for axis in [3, 4] {
        assert!(spiky.excess_kurtosis[axis] > 1.0, "axis {axis}: {}", spiky.excess_kurtosis[axis]);
        assert!(smooth.excess_kurtosis[axis].abs() < 0.7, "axis {axis}: {}", smooth.excess_kurtosis[axis]);
    }
}

#[test]
fn the_roll_undulation_is_scaled_and_delayed_per_flight() {
    let config = DatasetConfig::load(&common::config("datagen.toml")).unwrap().dataset.simulator;
    let (roll, pitch) = (&config.undulation.roll, &config.undulation.pitch);
    let mut fixed = config.clone();
    fixed.randomisation.harmonic_amplitude = 0.0;
    fixed.randomisation.harmonic_phase_deg = 0.0;
    // Nothing randomised: the same robot, and nothing drawn from the flight's stream.
    let mut rng = StdRng::seed_from_u64(3);
    assert_eq!(fixed.randomised(&mut rng), fixed);
    assert_eq!(rand::Rng::random::<u64>(&mut rng), rand::Rng::random::<u64>(&mut StdRng::seed_from_u64(3)));
    // A fixed scale: every roll amplitude halved, the phases and the other axes as they were.
    fixed.randomisation.roll_undulation_scale = [0.5, 0.5];
    let halved = fixed.randomised(&mut rng);
    assert_eq!(halved.undulation.roll.amplitudes, roll.amplitudes.iter().map(|a| a * 0.5).collect::<Vec<_>>());
    assert_eq!(&halved.undulation.roll.phases_deg, &roll.phases_deg);
    assert_eq!(&halved.undulation.pitch, pitch);
    // Drawn: the scale in its range, and harmonic h delayed by h times the fundamental's delay.
    fixed.randomisation.roll_undulation_scale = [0.0, 2.0];
    fixed.randomisation.roll_undulation_delay_deg = 30.0;
    let mut scales = Vec::new();
    for _ in 0..400 {
        let drawn = fixed.randomised(&mut rng).undulation.roll;
        let scale = drawn.amplitudes[0] / roll.amplitudes[0];
        assert!((0.0..=2.0).contains(&scale), "{scale}");
        for (h, a) in drawn.amplitudes.iter().enumerate() {
            assert!((a - roll.amplitudes[h] * scale).abs() < 1e-5);
        }
        let delay = roll.phases_deg[0] - drawn.phases_deg[0];
        assert!(delay.abs() <= 30.0 + 1e-4, "{delay}");
        assert!((roll.phases_deg[1] - drawn.phases_deg[1] - 2.0 * delay).abs() < 1e-3);
        scales.push(scale);
    }
    let mean = scales.iter().sum::<f32>() / scales.len() as f32;
    assert!((mean - 1.0).abs() < 0.1, "mean scale {mean}");
    // Out of range: refused naming the key.
    for (scale, delay, key) in [
        ([1.0, 0.5], 0.0, "randomisation.roll_undulation_scale"),
        ([-0.5, 1.0], 0.0, "randomisation.roll_undulation_scale"),
        ([1.0, 1.0], 200.0, "randomisation.roll_undulation_delay_deg"),
    ] {
        let mut bad = config.clone();
        bad.randomisation.roll_undulation_scale = scale;
        bad.randomisation.roll_undulation_delay_deg = delay;
        assert_eq!(bad.validate().unwrap_err().key, key);
    }
}

#[test]
fn the_gyro_reads_a_coning_yaw_rate_in_proportion_to_the_roll_undulation() {
    // The pitch swing (±35° at the wingbeat) with a roll undulation out of phase with it turns
    // the body about its z axis on average while the heading does not follow: the gyro's mean
    // z rate minus the true heading's rate, linear in the roll undulation's amplitude.
    let base = DatasetConfig::load(&common::config("datagen.toml")).unwrap();
    let coning_dps = |scale: f32| {
        let mut config = base.clone();
        let r = &mut config.dataset.simulator.randomisation;
        (r.harmonic_amplitude, r.harmonic_phase_deg, r.roll_undulation_scale) = (0.0, 0.0, [scale, scale]);
        let mut pilot = StepPilot { before_deg: -20.0, after_deg: -20.0, step_at_s: 0.0, t_s: 0.0 };
        let log =
            fly(&setup(&config, 3.25, 20.0), &mut baseline(&config.stack), &mut pilot, &mut StdRng::seed_from_u64(9))
                .log;
        let rows = 500..log.len();
        let gyro_z = log.get(Column::GyroZ).unwrap()[rows.clone()].iter().map(|v| f64::from(*v)).sum::<f64>()
            / rows.len() as f64;
        let heading = log.get(Column::TrueYaw).unwrap();
        let turned: f64 = (rows.start + 1..rows.end)
            .map(|k| f64::from(snn_infer::angle::wrap_deg(heading[k] - heading[k - 1])))
            .sum();
        gyro_z - turned / ((rows.len() - 1) as f64 * 0.01)
    };
    let (none, half, full) = (coning_dps(0.0), coning_dps(0.5), coning_dps(1.0));
    assert!(full.abs() > 8.0, "coning {full} °/s at the calibrated roll undulation");
    assert!(none.abs() < 0.3 * full.abs(), "{none} °/s without a roll undulation against {full}");
    assert!(((half - none) / (full - none) - 0.5).abs() < 0.05, "{none} / {half} / {full} °/s");
}
