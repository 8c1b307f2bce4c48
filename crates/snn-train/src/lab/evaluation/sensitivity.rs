//! How far an exported cascade's outputs move when its IMU samples move by less than the
//! sensor resolves: `snn-train sensitivity` and the report's sensitivity table.
//!
//! The cascade flies a recorded flight free-running twice, on the samples as recorded and on
//! a perturbed copy, and each output's RMS difference over the flight is its sensitivity:
//!
//! - **noise**: uniform noise of ±0.5 LSB of a 16-bit IMU ([`Channel::sensor_lsb`]) on each
//!   IMU channel at every step — the rounding a sensor of that resolution does — averaged over
//!   [`NOISE_DRAWS`] draws;
//! - **rounding**: every IMU channel rounded to the grid on which the estimator's scaled
//!   input `c_x · x` is a multiple of 2^-[`ROUNDING_FRAC_BITS`] (a fixed-point input format).
//!
//! Spiking networks also give the share of spike decisions (neuron × step) the two runs agree
//! on. A network that contracts forgets a perturbation; a chaotic one carries it on.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use snn_infer::channel::Channel;
use snn_infer::flight::{ImuSample, References};
use snn_infer::runtime::NetworkRuntime;

use crate::deployment::Deployed;
use crate::error::Result;

/// Noise draws averaged per figure.
pub const NOISE_DRAWS: u64 = 3;
/// Fractional bits of the scaled-input grid of the rounding perturbation.
pub const ROUNDING_FRAC_BITS: i32 = 11;
/// Half-width of the noise perturbation, LSBs.
pub const NOISE_LSB: f32 = 0.5;

/// One perturbation's effect on a cascade.
#[derive(Debug, Clone, PartialEq)]
pub struct Effect {
    /// `"±0.5 LSB noise"` or `"2^-11 rounding"`.
    pub perturbation: String,
    /// Per output (as [`Sensitivity::outputs`]), the RMS change over the flight, physical units.
    pub rms_change: Vec<f64>,
    /// Per network (estimator, controller), the share of spike decisions left unchanged;
    /// `None` for a ReLU network.
    pub spike_agreement: [Option<f64>; 2],
}

/// A cascade's sensitivity over one flight.
#[derive(Debug, Clone, PartialEq)]
pub struct Sensitivity {
    pub cascade: String,
    pub steps: usize,
    /// Output names with units: the estimator's roll, pitch and yaw rate, then the commands.
    pub outputs: Vec<String>,
    /// Noise, then rounding.
    pub effects: Vec<Effect>,
}

/// One free-running flight of a cascade: per step its outputs, and per network the neurons
/// that spiked (layer by layer, the layer's index offset by the neurons before it).
struct Run {
    outputs: Vec<Vec<f32>>,
    spikes: [Vec<Vec<u32>>; 2],
}

fn spiked(runtime: &dyn NetworkRuntime) -> Vec<u32> {
    let mut offset = 0u32;
    let mut all = Vec::new();
    for (layer, spec) in runtime.network().layers().iter().enumerate() {
        all.extend(runtime.spiked(layer).iter().map(|n| offset + u32::from(*n)));
        offset += spec.neurons as u32;
    }
    all
}

fn fly(deployed: &Deployed, samples: &[(ImuSample, References)]) -> Result<Run> {
    let mut cascade = deployed.cascade()?;
    let commands: Vec<Channel> = cascade.controller.runtime().network().output_channels().to_vec();
    let mut run = Run { outputs: Vec::with_capacity(samples.len()), spikes: [Vec::new(), Vec::new()] };
    for (imu, references) in samples {
        let decision = cascade.decide(imu, references);
        let [roll, pitch, _] = decision.estimate.attitude_deg;
        let mut row = vec![roll, pitch, cascade.estimator.yaw_rate_dps()];
        row.extend(commands.iter().map(|c| decision.command.and_then(|d| d.output(*c)).unwrap_or(f32::NAN)));
        run.outputs.push(row);
        run.spikes[0].push(spiked(cascade.estimator.runtime()));
        run.spikes[1].push(spiked(cascade.controller.runtime()));
    }
    Ok(run)
}

/// Neurons in exactly one of two ascending lists.
fn differing(a: &[u32], b: &[u32]) -> usize {
    let (mut i, mut j, mut common) = (0, 0, 0);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => {
                common += 1;
                i += 1;
                j += 1;
            }
        }
    }
    a.len() + b.len() - 2 * common
}

/// Per output the RMS difference of two runs (NaN rows, where neither commanded, skipped),
/// and per network the share of spike decisions they agree on (`neurons`: per network).
fn compare(clean: &Run, moved: &Run, neurons: [Option<usize>; 2]) -> (Vec<f64>, [Option<f64>; 2]) {
    let width = clean.outputs.first().map_or(0, Vec::len);
    let (mut squares, mut counts) = (vec![0.0_f64; width], vec![0usize; width]);
    for (a, b) in clean.outputs.iter().zip(&moved.outputs) {
        for (k, (x, y)) in a.iter().zip(b).enumerate() {
            let d = f64::from(x - y);
            if d.is_finite() {
                squares[k] += d * d;
                counts[k] += 1;
            }
        }
    }
    let rms = squares.iter().zip(&counts).map(|(s, n)| (s / (*n).max(1) as f64).sqrt()).collect();
    let agreement = std::array::from_fn(|net| {
        neurons[net].map(|n| {
            let steps = clean.spikes[net].len();
            let differ: usize = clean.spikes[net].iter().zip(&moved.spikes[net]).map(|(a, b)| differing(a, b)).sum();
            1.0 - differ as f64 / (n * steps).max(1) as f64
        })
    });
    (rms, agreement)
}

/// The sensitivity of `deployed` over a flight's IMU samples and references.
pub fn sensitivity(deployed: &Deployed, samples: &[(ImuSample, References)]) -> Result<Sensitivity> {
    let artifact = deployed.artifact()?;
    let (Some(estimator), Some(controller)) = (artifact.estimator(), artifact.controller()) else {
        return Err(crate::error::Error::file(&deployed.path, "a cascade needs an estimator and a controller"));
    };
    let spiking = |n: &snn_infer::artifact::Network| n.kind.is_spiking().then(|| n.hidden_neurons());
    let neurons = [spiking(&estimator), spiking(&controller)];
    let unit = |c: Channel| if c.name().ends_with("_us") { "µs" } else { "°" };
    let mut outputs = vec!["roll (°)".to_owned(), "pitch (°)".to_owned(), "yaw rate (°/s)".to_owned()];
    outputs.extend(controller.output_channels().iter().map(|c| format!("{} ({})", c.name(), unit(*c))));
    // The grid of the rounding: per IMU channel, the estimator's input scale.
    let scale = |channel: Channel| {
        let channels = estimator.input_channels();
        channels.iter().position(|c| *c == channel).map(|i| estimator.input_scale[i])
    };
    let grid: Vec<Option<f32>> =
        Channel::IMU.iter().map(|c| scale(*c).map(|s| 2f32.powi(-ROUNDING_FRAC_BITS) / s.abs())).collect();
    let lsb: Vec<f32> = Channel::IMU.iter().map(|c| c.sensor_lsb().unwrap_or(0.0)).collect();

    let clean = fly(deployed, samples)?;
    let perturbed = |change: &mut dyn FnMut(usize, f32) -> f32| -> Vec<(ImuSample, References)> {
        samples
            .iter()
            .map(|(imu, references)| {
                let mut values =
                    [imu.gyro_dps[0], imu.gyro_dps[1], imu.gyro_dps[2], imu.acc_g[0], imu.acc_g[1], imu.acc_g[2]];
                for (k, v) in values.iter_mut().enumerate() {
                    *v = change(k, *v);
                }
                let [gx, gy, gz, ax, ay, az] = values;
                (ImuSample { gyro_dps: [gx, gy, gz], acc_g: [ax, ay, az] }, *references)
            })
            .collect()
    };
    let mut noise = Effect {
        perturbation: format!("±{NOISE_LSB} LSB noise"),
        rms_change: vec![0.0; outputs.len()],
        spike_agreement: neurons.map(|n| n.map(|_| 0.0)),
    };
    for draw in 0..NOISE_DRAWS {
        let mut rng = StdRng::seed_from_u64(0x5e_5171_7e00 + draw);
        let moved = fly(deployed, &perturbed(&mut |k, v| v + lsb[k] * NOISE_LSB * rng.random_range(-1.0..=1.0_f32)))?;
        let (rms, agreement) = compare(&clean, &moved, neurons);
        for (total, r) in noise.rms_change.iter_mut().zip(rms) {
            *total += r / NOISE_DRAWS as f64;
        }
        for (total, a) in noise.spike_agreement.iter_mut().zip(agreement) {
            if let (Some(total), Some(a)) = (total.as_mut(), a) {
                *total += a / NOISE_DRAWS as f64;
            }
        }
    }
    let rounded = fly(deployed, &perturbed(&mut |k, v| grid[k].map_or(v, |g| (v / g).round() * g)))?;
    let (rms_change, spike_agreement) = compare(&clean, &rounded, neurons);
    let rounding = Effect { perturbation: format!("2^-{ROUNDING_FRAC_BITS} rounding"), rms_change, spike_agreement };
    Ok(Sensitivity { cascade: deployed.name.clone(), steps: samples.len(), outputs, effects: vec![noise, rounding] })
}

/// The flight a sensitivity is measured over: the IMU samples and references of a `.flight`
/// file (an artifact's parity flight) for `deployed`'s controller, or of a flight-log CSV.
pub fn flight_samples(deployed: &Deployed, path: &std::path::Path) -> Result<Vec<(ImuSample, References)>> {
    if path.extension().is_some_and(|e| e == "flight") {
        let artifact = deployed.artifact()?;
        let controller =
            artifact.controller().ok_or_else(|| crate::error::Error::file(&deployed.path, "no controller"))?;
        let bytes = std::fs::read(path).map_err(|e| crate::error::Error::io(path, e))?;
        let (inputs, outputs) = (controller.inputs(), controller.outputs());
        let rows = snn_infer::profile::Flight::rows_from_le_bytes(&bytes, inputs, outputs).ok_or_else(|| {
            crate::error::Error::file(
                path,
                format!("is not a parity flight of this cascade (rows of 8 + {inputs} + {outputs} little-endian f32)"),
            )
        })?;
        let flight = snn_infer::profile::Flight::new(&rows, inputs, outputs).expect("checked by rows_from_le_bytes");
        return Ok((0..flight.steps()).map(|k| (flight.imu(k), flight.references(k))).collect());
    }
    let log = datagen::log::FlightLog::read(path)?;
    Ok((0..log.len()).map(|k| (log.imu(k), log.references(k))).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn differing_counts_the_symmetric_difference() {
        assert_eq!(differing(&[1, 3, 5, 9], &[3, 4, 9]), 3);
        assert_eq!(differing(&[], &[2, 7]), 2);
        assert_eq!(differing(&[0, 1], &[0, 1]), 0);
    }

    /// A ReLU cascade whose roll is `2·acc_z` (one always-active unit) and whose other outputs
    /// are 0, over a flight of dense accelerometer values, in a file.
    fn linear_cascade() -> (Deployed, Vec<(ImuSample, References)>) {
        use snn_infer::artifact::{LayerSpec, NetworkSpec, NeuronKind, build};
        let stack: snn_infer::stack::StackConfig = datagen::config::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/stack.toml"),
            &[],
        )
        .unwrap();
        let relu = |fan_in: usize, input_by_source: Vec<f32>| LayerSpec {
            neurons: 1,
            input_by_source: {
                assert_eq!(input_by_source.len(), fan_in);
                input_by_source
            },
            recurrent_by_source: None,
            current_leak: Vec::new(),
            voltage_leak: Vec::new(),
            threshold: Vec::new(),
        };
        let estimator = NetworkSpec {
            kind: NeuronKind::Relu,
            input_channels: Channel::IMU.to_vec(),
            output_channels: vec![Channel::Roll, Channel::Pitch, Channel::YawRateSlow],
            input_scale: vec![1.0; 6],
            output_scale: vec![1.0; 3],
            layers: vec![relu(6, vec![0.0, 0.0, 0.0, 0.0, 0.0, 1.0])],
            readout_by_source: vec![2.0, 0.0, 0.0],
        };
        let controller = NetworkSpec {
            kind: NeuronKind::Relu,
            input_channels: vec![Channel::RefPitch, Channel::Pitch, Channel::GyroY],
            output_channels: vec![Channel::OffsetPitch],
            input_scale: vec![1.0; 3],
            output_scale: vec![1.0],
            layers: vec![relu(3, vec![0.0; 3])],
            readout_by_source: vec![1.0],
        };
        let path = std::env::temp_dir().join(format!("sensitivity-{}.snn", std::process::id()));
        std::fs::write(&path, build(&stack.onboard(), &[estimator, controller])).unwrap();
        let deployed = Deployed::load("linear", &path).unwrap();
        std::fs::remove_file(&path).unwrap();
        let samples = (0..3000)
            .map(|k| {
                let t = k as f32 * 0.37;
                let imu = ImuSample {
                    gyro_dps: [50.0 * t.sin(), 20.0 * t.cos(), 5.0],
                    acc_g: [0.1, -0.2, 1.0 + 0.3 * t.sin()],
                };
                (imu, References { pitch_deg: Some(5.0), yaw_deg: None })
            })
            .collect();
        (deployed, samples)
    }

    #[test]
    fn a_linear_cascade_moves_by_its_gain_times_the_perturbation() {
        let (deployed, samples) = linear_cascade();
        let result = sensitivity(&deployed, &samples).unwrap();
        assert_eq!(result.outputs.len(), 4);
        // Uniform noise of ±0.5 LSB has an RMS of 0.5 LSB/√3; rounding to a grid of g an RMS
        // of g/√12; here the grid is 2^-11 g = 1 LSB of acc_z, so both are 2·(1/2048)/√12.
        let expected = 2.0 / 2048.0 / 12.0_f64.sqrt();
        for effect in &result.effects {
            let roll = effect.rms_change[0];
            assert!((roll - expected).abs() < 0.03 * expected, "{}: {roll} against {expected}", effect.perturbation);
            assert_eq!(&effect.rms_change[1..], &[0.0, 0.0, 0.0], "{}", effect.perturbation);
            assert_eq!(effect.spike_agreement, [None, None]);
        }
    }

    #[test]
    fn compare_hand_computed() {
        let run = |outputs: Vec<Vec<f32>>, spikes: Vec<Vec<u32>>| Run { outputs, spikes: [spikes, Vec::new()] };
        let clean = run(vec![vec![0.0, 1.0], vec![0.0, f32::NAN]], vec![vec![0, 2], vec![1]]);
        let moved = run(vec![vec![3.0, 1.0], vec![4.0, f32::NAN]], vec![vec![0], vec![1, 3]]);
        let (rms, agreement) = compare(&clean, &moved, [Some(4), None]);
        // √((9 + 16) / 2) and 0 (the NaN row skipped); 2 of 8 decisions differ.
        assert!((rms[0] - 12.5_f64.sqrt()).abs() < 1e-9 && rms[1] == 0.0, "{rms:?}");
        assert_eq!(agreement, [Some(0.75), None]);
    }
}
