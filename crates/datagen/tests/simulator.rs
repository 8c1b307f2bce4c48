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
use snn_infer::cpg::Offsets;
use snn_infer::stack::References;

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

fn setup<'a>(config: &'a datagen::dataset::ResolvedConfig, frequency_hz: f32, duration_s: f32) -> FlightSetup<'a> {
    FlightSetup {
        stack: &config.stack,
        simulator: &config.dataset.simulator,
        imu: &config.dataset.imu,
        gyro_bias: config.dataset.gyro_bias,
        variation: FlightVariation::default(),
        frequency_hz: [frequency_hz; 2],
        parked_s: 2.0,
        duration_s,
        resting_attitude_deg: [0.0, -20.0, 0.0],
    }
}

#[test]
fn undulation_follows_the_flapping_frequency() {
    let config = DatasetConfig::load(&common::config("datagen.toml")).unwrap();
    for frequency in [2.6_f32, 3.25, 3.9] {
        let mut stack = config.stack;
        stack.cpg.frequency_hz = frequency;
        let resolved = datagen::dataset::ResolvedConfig { dataset: config.dataset.clone(), stack };
        let mut pilot = StepPilot { before_deg: -20.0, after_deg: -20.0, step_at_s: 0.0, t_s: 0.0 };
        let mut estimator = stack.attitude_estimator([0.0; 3]);
        let mut controller = stack.baseline_controller([0.0; 3]);
        let mut rng = StdRng::seed_from_u64(5);
        let log = fly(&setup(&resolved, frequency, 30.0), &mut estimator, &mut controller, &mut pilot, &mut rng);
        let truth: Vec<f64> = log.get(Column::TruePitch).unwrap()[300..].iter().map(|v| f64::from(*v)).collect();
        let peak = spectral_peak_hz(&truth, 0.01, 1.5, 6.0);
        assert!((peak - f64::from(frequency)).abs() <= 0.01, "{frequency} Hz flight peaks at {peak} Hz");
    }
}

#[test]
fn baseline_tracks_a_pitch_step() {
    let config = DatasetConfig::load(&common::config("datagen.toml")).unwrap();
    let stack = config.stack;
    let mut pilot = StepPilot { before_deg: -30.0, after_deg: -10.0, step_at_s: 15.0, t_s: 0.0 };
    let mut estimator = stack.attitude_estimator([0.0; 3]);
    let mut controller = stack.baseline_controller([0.0; 3]);
    let mut rng = StdRng::seed_from_u64(11);
    let flown = fly(&setup(&config, 3.25, 30.0), &mut estimator, &mut controller, &mut pilot, &mut rng);
    let log = datagen::replay::replay_stack(&flown, &stack, datagen::replay::Start::Level).unwrap();
    let (reference, slow) = (log.get(Column::RefPitch).unwrap(), log.get(Column::PitchRls).unwrap());
    let rmse = |rows: std::ops::Range<usize>| {
        let n = rows.len() as f32;
        (rows.map(|k| (reference[k] - slow[k]).powi(2)).sum::<f32>() / n).sqrt()
    };
    // Settled before the step, settled again 3 s after it.
    let before = rmse(800..1500);
    let after = rmse(1800..3000);
    let transient = rmse(1500..1800);
    eprintln!(
        "pitch step -30° → -10°: RMSE settled before {before:.2}°, step transient {transient:.2}°, settled after {after:.2}°"
    );
    // The slow pitch still carries a few degrees of wingbeat residue and gusts.
    assert!(before < 4.0 && after < 4.0, "before {before}, after {after}");
    assert!(transient > after, "the step must show as a transient");
    let tail: f32 = slow[2500..3000].iter().sum::<f32>() / 500.0;
    assert!((tail + 10.0).abs() < 2.0, "slow pitch settles at {tail}");
}
