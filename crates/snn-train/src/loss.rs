//! Training losses, in the scaled signal space.
//!
//! Estimator: elementwise Huber (δ = 1) averaged over steps ≥ `warmup_steps` (the
//! recurrent state starts from zero). Controllers: Huber over the whole window plus
//! `λ·(1 − ρ)`, with ρ the Pearson correlation over time of each (window, channel), averaged.

use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

/// `[loss]` of a training config.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossConfig {
    /// Steps at the start of each window left out of the loss.
    pub warmup_steps: usize,
    pub huber_delta: f32,
    /// λ of the correlation term (0: Huber only).
    pub pearson_weight: f32,
}

/// Mean elementwise Huber loss of `error`.
pub fn huber<const D: usize>(error: Tensor<D>, delta: f32) -> Tensor<1> {
    let magnitude = error.abs();
    // 0.5·q² + δ·(|e| − q) with q = min(|e|, δ): quadratic inside ±δ, linear outside.
    let inside = magnitude.clone().clamp_max(delta);
    (inside.clone().powi_scalar(2).mul_scalar(0.5) + (magnitude - inside).mul_scalar(delta)).mean()
}

/// Mean over windows and channels of the Pearson correlation over time of `[batch, steps,
/// channels]` tensors.
pub fn pearson(prediction: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
    let centred = |x: Tensor<3>| x.clone() - x.mean_dim(1);
    let (p, t) = (centred(prediction), centred(target));
    let covariance = (p.clone() * t.clone()).sum_dim(1);
    let spread = (p.powi_scalar(2).sum_dim(1) * t.powi_scalar(2).sum_dim(1)).add_scalar(1e-8).sqrt();
    (covariance / spread).mean()
}

impl LossConfig {
    /// The training loss of a prediction against its target, `[batch, steps, channels]`.
    pub fn loss(&self, prediction: Tensor<3>, target: Tensor<3>) -> Tensor<1> {
        let steps = prediction.dims()[1];
        let skip = self.warmup_steps.min(steps.saturating_sub(1));
        let (p, t) = (prediction.narrow(1, skip, steps - skip), target.narrow(1, skip, steps - skip));
        let huber_term = huber(p.clone() - t.clone(), self.huber_delta);
        if self.pearson_weight == 0.0 {
            return huber_term;
        }
        huber_term + (pearson(p, t).neg() + 1.0).mul_scalar(self.pearson_weight)
    }
}

#[cfg(test)]
mod tests {
    use burn::tensor::{Device, Tensor, TensorData};

    use super::*;

    fn tensor(values: Vec<f32>, shape: [usize; 3]) -> Tensor<3> {
        Tensor::from_data(TensorData::new(values, shape), &Device::flex())
    }

    #[test]
    fn huber_hand_computed() {
        // Errors 0.5, −2, 1 with δ = 1: 0.125, 1.5, 0.5 → mean 0.708333.
        let e = tensor(vec![0.5, -2.0, 1.0], [1, 3, 1]);
        assert!((huber(e, 1.0).into_scalar::<f32>() - 0.708_333).abs() < 1e-6);
        // δ = 0.5: 0.125, 0.875, 0.375 → 0.458333.
        let e = tensor(vec![0.5, -2.0, 1.0], [1, 3, 1]);
        assert!((huber(e, 0.5).into_scalar::<f32>() - 0.458_333).abs() < 1e-6);
    }

    #[test]
    fn pearson_hand_computed() {
        // Window 0: perfectly correlated; window 1: anti-correlated → mean 0.
        let p = tensor(vec![1.0, 2.0, 3.0, 1.0, 2.0, 3.0], [2, 3, 1]);
        let t = tensor(vec![2.0, 4.0, 6.0, 3.0, 2.0, 1.0], [2, 3, 1]);
        assert!(pearson(p, t).into_scalar::<f32>().abs() < 1e-5);
        // [1, 2, 3, 4] against [1, 2, 3, 6]: 8 / √(5·14) = 0.956183.
        let p = tensor(vec![1.0, 2.0, 3.0, 4.0], [1, 4, 1]);
        let t = tensor(vec![1.0, 2.0, 3.0, 6.0], [1, 4, 1]);
        assert!((pearson(p, t).into_scalar::<f32>() - 0.956_183).abs() < 1e-5);
    }

    #[test]
    fn estimator_loss_skips_the_warm_up_and_controller_loss_adds_correlation() {
        // Errors 9, 9, 0.5, −0.5 over four steps; with two warm-up steps only 0.125, 0.125.
        let p = tensor(vec![9.0, 9.0, 0.5, -0.5], [1, 4, 1]);
        let t = tensor(vec![0.0; 4], [1, 4, 1]);
        let estimator = LossConfig { warmup_steps: 2, huber_delta: 1.0, pearson_weight: 0.0 };
        assert!((estimator.loss(p, t).into_scalar::<f32>() - 0.125).abs() < 1e-6);
        // Controller: prediction [1, 2, 3] vs target [3, 2, 1]: Huber (2, 0, 2 → 1.5, 0, 1.5)
        // mean 1, ρ = −1 → 1 + 0.5·(1 − (−1)) = 2.
        let controller = LossConfig { warmup_steps: 0, huber_delta: 1.0, pearson_weight: 0.5 };
        let p = tensor(vec![1.0, 2.0, 3.0], [1, 3, 1]);
        let t = tensor(vec![3.0, 2.0, 1.0], [1, 3, 1]);
        assert!((controller.loss(p, t).into_scalar::<f32>() - 2.0).abs() < 1e-5);
    }
}
