//! Training for contraction: networks whose outputs stay put when their sensor inputs move by
//! a least significant bit.
//!
//! A spiking network is a threshold system: an input change far below the sensor's resolution
//! flips a spike, and through the recurrence the flip can grow into a different trajectory of
//! the whole state. `[contraction]` of a training config trains against it:
//!
//! - **Input noise**: each training window's IMU inputs get uniform noise of half-width
//!   `a · LSB` ([`snn_infer::channel::Channel::sensor_lsb`]), `a` drawn per window from
//!   `noise_lsb`, added in the scaled space (`c_x · LSB`); other inputs are left as they are.
//! - **Consistency**: the network runs on the clean and on the perturbed copy of every window
//!   (one forward over both, stacked on the batch); the task loss is the clean copy's, plus
//!   `consistency_weight · mean w_c (ŷ_clean − ŷ_perturbed)²` over the scored steps and output
//!   channels `c` (`w_c`: the loss's channel weights), in scaled units — the Jacobian penalty that noise training amounts to in
//!   expectation (Bishop, 1995), made explicit. At weight 0 the network trains on the
//!   perturbed copy alone (plain noise training, one forward).
//!
//! The noise of a batch is drawn from (seed, epoch, batch): a run and its resume see the same.

use burn::tensor::Tensor;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::dataset::DataConfig;

/// `[contraction]` of a training config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContractionConfig {
    /// `[low, high]`: the half-width of a window's input noise, in sensor LSBs, drawn uniformly
    /// per window.
    pub noise_lsb: [f32; 2],
    /// λ of the consistency term (0: train on the perturbed copy alone).
    #[serde(default)]
    pub consistency_weight: f32,
}

impl ContractionConfig {
    /// Checks the section against the config's inputs; the bad key and what it must be.
    pub fn validate(&self, data: &DataConfig) -> Result<(), (String, String)> {
        let [low, high] = self.noise_lsb;
        if !(low.is_finite() && high.is_finite() && 0.0 <= low && low <= high && high > 0.0) {
            return Err(("contraction.noise_lsb".into(), "[low, high] with 0 ≤ low ≤ high and high > 0".into()));
        }
        if !(self.consistency_weight.is_finite() && self.consistency_weight >= 0.0) {
            return Err(("contraction.consistency_weight".into(), "finite and ≥ 0".into()));
        }
        if scaled_lsb(data).iter().all(|lsb| *lsb == 0.0) {
            return Err((
                "contraction".into(),
                "absent: data.inputs has no IMU channel (gyro_*_dps, acc_*_g) for the noise to perturb".into(),
            ));
        }
        Ok(())
    }

    /// The noise of one batch, `[batch, steps, inputs]` row-major in the scaled space, for
    /// inputs of scaled resolution `lsb` ([`scaled_lsb`]).
    pub fn noise(&self, lsb: &[f32], batch: usize, steps: usize, seed: u64, epoch: usize, index: usize) -> Vec<f32> {
        let stream = ((epoch as u64) << 32 | index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let mut rng = StdRng::seed_from_u64(seed ^ 0x6e01_5e00_c047_7ac7 ^ stream);
        let [low, high] = self.noise_lsb;
        let mut noise = Vec::with_capacity(batch * steps * lsb.len());
        for _ in 0..batch {
            let half_width = if high > low { rng.random_range(low..=high) } else { low };
            for _ in 0..steps {
                noise.extend(
                    lsb.iter().map(|l| if *l == 0.0 { 0.0 } else { l * half_width * rng.random_range(-1.0..=1.0_f32) }),
                );
            }
        }
        noise
    }
}

/// Per input of `data`, the resolution of its sensor in the scaled space (`c_x · LSB`), or 0
/// for an input no sensor reads directly (a reference, an estimate, a derived channel).
pub fn scaled_lsb(data: &DataConfig) -> Vec<f32> {
    data.inputs
        .iter()
        .zip(&data.input_scale)
        .map(|(name, scale)| {
            snn_infer::channel::Channel::from_name(name)
                .and_then(|c| c.sensor_lsb())
                .map_or(0.0, |lsb| lsb * scale.abs())
        })
        .collect()
}

/// `mean w_c · (clean − perturbed)²` over the steps from `warmup_steps` on, `[batch, steps,
/// outputs]` each, with the loss's channel weights `w` (`None`: all 1): a channel the data
/// does not teach (weight 0) is not held still either.
pub fn consistency(
    clean: Tensor<3>,
    perturbed: Tensor<3>,
    warmup_steps: usize,
    channel_weight: Option<&[f32]>,
) -> Tensor<1> {
    let [_, steps, channels] = clean.dims();
    let skip = warmup_steps.min(steps.saturating_sub(1));
    let squares = (clean.narrow(1, skip, steps - skip) - perturbed.narrow(1, skip, steps - skip)).powi_scalar(2);
    match channel_weight {
        None => squares.mean(),
        Some(weight) => {
            let device = squares.device();
            let weight =
                Tensor::<3>::from_data(burn::tensor::TensorData::new(weight.to_vec(), [1, 1, channels]), &device);
            (squares * weight).mean()
        }
    }
}

#[cfg(test)]
mod tests {
    use burn::tensor::{Device, TensorData};

    use super::*;

    fn data(inputs: &[&str], scale: &[f32]) -> DataConfig {
        DataConfig {
            dataset: "d".into(),
            extra_datasets: Vec::new(),
            inputs: inputs.iter().map(|s| s.to_string()).collect(),
            targets: vec!["roll_deg".into()],
            input_scale: scale.to_vec(),
            target_scale: vec![1.0],
            window_steps: 10,
            stride_steps: 10,
        }
    }

    #[test]
    fn the_scaled_resolution_is_the_sensor_lsb_times_the_input_scale() {
        let d = data(&["gyro_x_dps", "acc_z_g", "ref_pitch_deg"], &[0.002, -0.5, 0.03]);
        let lsb = scaled_lsb(&d);
        // 1/16.4 °/s · 0.002 and 1/2048 g · 0.5; a reference has no sensor.
        assert!((lsb[0] - 0.002 / 16.4).abs() < 1e-12, "{}", lsb[0]);
        assert!((lsb[1] - 0.5 / 2048.0).abs() < 1e-12, "{}", lsb[1]);
        assert_eq!(lsb[2], 0.0);
    }

    #[test]
    fn the_noise_stays_within_its_window_half_width_and_is_reproducible() {
        let config = ContractionConfig { noise_lsb: [1.0, 3.0], consistency_weight: 0.0 };
        let lsb = [0.5, 0.0, 2.0];
        let (batch, steps) = (40, 200);
        let noise = config.noise(&lsb, batch, steps, 7, 2, 5);
        assert_eq!(noise.len(), batch * steps * 3);
        let mut widths = Vec::new();
        for b in 0..batch {
            let window = &noise[b * steps * 3..(b + 1) * steps * 3];
            // The channel without a sensor is untouched; the others within 3 LSB, and one
            // window's two channels share one half-width (their ratio to the LSB peaks alike).
            assert!(window.iter().skip(1).step_by(3).all(|v| *v == 0.0));
            let peak = |k: usize| window.iter().skip(k).step_by(3).map(|v| v.abs()).fold(0.0_f32, f32::max) / lsb[k];
            let (a, c) = (peak(0), peak(2));
            assert!(a <= 3.0 && c <= 3.0, "{a} {c}");
            assert!((a - c).abs() < 0.1 * a, "one half-width per window: {a} against {c}");
            widths.push(a);
        }
        // Half-widths spread over [1, 3]; each sample's mean over a window ~0 (uniform, symmetric).
        assert!(widths.iter().any(|w| *w < 1.6) && widths.iter().any(|w| *w > 2.4), "{widths:?}");
        let mean = noise.iter().step_by(3).sum::<f32>() / (batch * steps) as f32;
        assert!(mean.abs() < 0.02, "{mean}");
        assert_eq!(noise, config.noise(&lsb, batch, steps, 7, 2, 5));
        assert_ne!(noise, config.noise(&lsb, batch, steps, 7, 2, 6));
        assert_ne!(noise, config.noise(&lsb, batch, steps, 7, 3, 5));
    }

    #[test]
    fn consistency_hand_computed() {
        // Differences 9 (warm-up, skipped), 1, −2, 0 over two channels' last steps.
        let device = Device::flex();
        let clean = Tensor::<3>::from_data(TensorData::new(vec![9.0, 0.0, 1.0, 0.0, 0.0, 3.0], [1, 3, 2]), &device);
        let perturbed = Tensor::<3>::from_data(TensorData::new(vec![0.0, 0.0, 0.0, 2.0, 0.0, 3.0], [1, 3, 2]), &device);
        // Scored: (1, −2) and (0, 0) → (1 + 4) / 4.
        let value = consistency(clean.clone(), perturbed.clone(), 1, None).into_scalar::<f32>();
        assert!((value - 1.25).abs() < 1e-6, "{value}");
        // Channel weights 2 and 0: 2·1 / 4.
        let value = consistency(clean, perturbed, 1, Some(&[2.0, 0.0])).into_scalar::<f32>();
        assert!((value - 0.5).abs() < 1e-6, "{value}");
    }

    #[test]
    fn bad_settings_name_their_key() {
        let d = data(&["gyro_x_dps"], &[0.002]);
        let check = |noise_lsb, consistency_weight| {
            ContractionConfig { noise_lsb, consistency_weight }.validate(&d).map_err(|(key, _)| key)
        };
        assert_eq!(check([0.5, 4.0], 1.0), Ok(()));
        assert_eq!(check([2.0, 1.0], 1.0).unwrap_err(), "contraction.noise_lsb");
        assert_eq!(check([0.0, 0.0], 1.0).unwrap_err(), "contraction.noise_lsb");
        assert_eq!(check([-1.0, 1.0], 1.0).unwrap_err(), "contraction.noise_lsb");
        assert_eq!(check([0.5, 1.0], f32::NAN).unwrap_err(), "contraction.consistency_weight");
        let references = data(&["ref_pitch_deg"], &[0.03]);
        let config = ContractionConfig { noise_lsb: [0.5, 1.0], consistency_weight: 0.0 };
        assert_eq!(config.validate(&references).unwrap_err().0, "contraction");
    }
}
