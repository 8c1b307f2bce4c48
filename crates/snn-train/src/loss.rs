//! Training losses, in the scaled signal space.
//!
//! Estimator: elementwise Huber (δ = 1) averaged over steps ≥ `warmup_steps` (the
//! recurrent state starts from zero). Controllers: Huber over the whole window plus
//! `λ·(1 − ρ)`, with ρ the Pearson correlation over time of each (window, channel), averaged.
//! Either may add a spike-rate regulariser on the hidden layers ([`SparsityConfig`]), and a
//! term on the running integral of the error of chosen channels ([`IntegralLoss`]): the
//! cascade integrates the estimated yaw rate into the yaw, so a small bias there, which the
//! per-step loss barely sees, is a drift; and terms on the errors over sliding windows
//! ([`WindowedLoss`]): what the evaluation scores per segment — the yaw a rate error adds up to
//! over a window, and the bias of an attitude over one.

use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

/// `[loss]` of a training config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossConfig {
    /// Steps at the start of each window left out of the loss.
    pub warmup_steps: usize,
    pub huber_delta: f32,
    /// λ of the correlation term (0: Huber only).
    pub pearson_weight: f32,
    /// The running-integral term (off when absent; not written out then, so the run identity
    /// of a config without it is what it was before the section existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub integral: Option<IntegralLoss>,
    /// The sliding-window terms (off when absent; not written out then).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub windows: Option<WindowedLoss>,
}

/// `[loss.windows]`: errors over sliding windows of the scored steps. Per window length `L`
/// (of `length_s`) and channel `c`, with `W_c(t) = Σ_{t−L < τ ≤ t} e_c(τ)` the error summed over
/// the window ending at `t` (every `t` with a whole window):
/// `integral_weight_c · mean_t Huber(step_s · W_c(t))` — for a yaw rate, the yaw the error adds
/// up to over the window — plus `mean_weight_c · mean_t Huber(W_c(t) / L)` — the error's bias
/// over the window; each averaged over the lengths, in scaled units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WindowedLoss {
    /// Window lengths, s (each at most the scored part of a training window).
    pub length_s: Vec<f32>,
    /// The data's sample period, s.
    pub step_s: f32,
    /// One weight per target channel (0: its window integral not scored).
    #[serde(default)]
    pub integral_weight: Vec<f32>,
    /// One weight per target channel (0: its window mean not scored).
    #[serde(default)]
    pub mean_weight: Vec<f32>,
}

impl WindowedLoss {
    /// The window lengths in steps.
    pub fn length_steps(&self) -> Vec<usize> {
        self.length_s.iter().map(|l| (l / self.step_s).round() as usize).collect()
    }

    /// Checks the section against `targets` target channels and `scored_steps`, the fewest
    /// steps a training window scores; the bad key and what it must be.
    pub fn validate(&self, targets: usize, scored_steps: usize) -> Result<(), (String, String)> {
        if !(self.step_s.is_finite() && self.step_s > 0.0) {
            return Err(("loss.windows.step_s".into(), "finite and > 0 (the data's sample period, s)".into()));
        }
        let longest = scored_steps as f32 * self.step_s;
        if self.length_s.is_empty() {
            return Err(("loss.windows.length_s".into(), "at least one window length, s".into()));
        }
        for (i, (length, steps)) in self.length_s.iter().zip(self.length_steps()).enumerate() {
            if !(length.is_finite() && steps >= 1 && steps <= scored_steps) {
                return Err((
                    format!("loss.windows.length_s[{i}]"),
                    format!("at least a step and at most the scored part of a window ({longest} s), not {length}"),
                ));
            }
        }
        for (name, weights) in [("integral_weight", &self.integral_weight), ("mean_weight", &self.mean_weight)] {
            if !(weights.is_empty() || weights.len() == targets) || !weights.iter().all(|w| w.is_finite() && *w >= 0.0)
            {
                return Err((
                    format!("loss.windows.{name}"),
                    format!("empty, or one finite weight ≥ 0 per target channel ({targets})"),
                ));
            }
        }
        Ok(())
    }

    /// The terms for scored errors `[batch, steps, channels]`, channel weights applied.
    fn penalty(&self, error: &Tensor<3>, huber_delta: f32, channel_weight: Option<&[f32]>) -> Option<Tensor<1>> {
        let [batch, steps, channels] = error.dims();
        let device = error.device();
        let weighted = |weights: &[f32]| -> Option<Tensor<3>> {
            if weights.iter().all(|w| *w == 0.0) {
                return None;
            }
            let w: Vec<f32> = match channel_weight {
                Some(c) => weights.iter().zip(c).map(|(a, b)| a * b).collect(),
                None => weights.to_vec(),
            };
            Some(Tensor::<3>::from_data(burn::tensor::TensorData::new(w, [1, 1, channels]), &device))
        };
        let (integral, mean) = (weighted(&self.integral_weight), weighted(&self.mean_weight));
        if integral.is_none() && mean.is_none() {
            return None;
        }
        let running = error.clone().cumsum(1);
        let lengths = self.length_steps();
        let mut total: Option<Tensor<1>> = None;
        for &length in &lengths {
            let windows = steps + 1 - length;
            // W(t) = C(t) − C(t − L), with C(−1) = 0.
            let ahead = running.clone().narrow(1, length - 1, windows);
            let behind = if windows == 1 {
                Tensor::<3>::zeros([batch, 1, channels], &device)
            } else {
                Tensor::cat(
                    vec![Tensor::<3>::zeros([batch, 1, channels], &device), running.clone().narrow(1, 0, windows - 1)],
                    1,
                )
            };
            let sums = ahead - behind;
            let mut add = |scaled: Tensor<3>, weight: &Tensor<3>| {
                let term = (huber_elements(scaled, huber_delta).mean_dim(1).mean_dim(0) * weight.clone()).sum();
                total = Some(match total.take() {
                    Some(t) => t + term,
                    None => term,
                });
            };
            if let Some(w) = &integral {
                add(sums.clone().mul_scalar(self.step_s), w);
            }
            if let Some(w) = &mean {
                add(sums.div_scalar(length as f32), w);
            }
        }
        total.map(|t| t.div_scalar(lengths.len() as f32))
    }
}

/// `[loss.integral]`: `Σ_c weight_c · mean_{windows, t} Huber(I_c(t))`, with
/// `I_c(t) = step_s · Σ_{τ ≤ t} (ŷ_c(τ) − y_c(τ))` the running integral of channel `c`'s scaled
/// error from the first scored step — for a yaw rate, the yaw error the cascade would
/// accumulate, in scaled units (`c_y` per degree).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntegralLoss {
    /// One weight per target channel (0: not integrated).
    pub weight: Vec<f32>,
    /// The time step of the integral: the data's sample period, s.
    pub step_s: f32,
}

/// Elementwise Huber loss of `error`.
fn huber_elements<const D: usize>(error: Tensor<D>, delta: f32) -> Tensor<D> {
    let magnitude = error.abs();
    // 0.5·q² + δ·(|e| − q) with q = min(|e|, δ): quadratic inside ±δ, linear outside.
    let inside = magnitude.clone().clamp_max(delta);
    inside.clone().powi_scalar(2).mul_scalar(0.5) + (magnitude - inside).mul_scalar(delta)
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
        self.weighted_loss(prediction, target, None)
    }

    /// [`LossConfig::loss`] with the Huber and integral terms of each channel weighted by
    /// `channel_weight` (one per channel; `None`: all 1). The mean stays over every element,
    /// so a channel at 0 is left out and the others keep their scale.
    pub fn weighted_loss(&self, prediction: Tensor<3>, target: Tensor<3>, channel_weight: Option<&[f32]>) -> Tensor<1> {
        let steps = prediction.dims()[1];
        let skip = self.warmup_steps.min(steps.saturating_sub(1));
        let (p, t) = (prediction.narrow(1, skip, steps - skip), target.narrow(1, skip, steps - skip));
        let error = p.clone() - t.clone();
        let [batch, scored, channels] = error.dims();
        let per_channel = |weights: &[f32]| {
            Tensor::<3>::from_data(burn::tensor::TensorData::new(weights.to_vec(), [1, 1, channels]), &error.device())
        };
        let elements = huber_elements(error.clone(), self.huber_delta);
        let mut total = match channel_weight {
            Some(w) => (elements * per_channel(w)).mean(),
            None => elements.mean(),
        };
        if let Some(integral) = self.integral.as_ref().filter(|i| i.weight.iter().any(|w| *w > 0.0)) {
            let running = error.clone().cumsum(1).mul_scalar(integral.step_s);
            let sums = huber_elements(running, self.huber_delta).sum_dim(1).sum_dim(0);
            let weight: Vec<f32> = match channel_weight {
                Some(w) => integral.weight.iter().zip(w).map(|(a, b)| a * b).collect(),
                None => integral.weight.clone(),
            };
            total = total + (sums * per_channel(&weight)).sum().div_scalar((batch * scored) as f32);
        }
        if let Some(windows) = &self.windows
            && let Some(penalty) = windows.penalty(&error, self.huber_delta, channel_weight)
        {
            total = total + penalty;
        }
        if self.pearson_weight == 0.0 {
            return total;
        }
        total + (pearson(p, t).neg() + 1.0).mul_scalar(self.pearson_weight)
    }
}

impl IntegralLoss {
    /// Checks the term against `targets` target channels; the bad key (under `section`, e.g.
    /// `loss.integral`) and what it must be.
    pub fn validate(&self, targets: usize, section: &str) -> Result<(), (String, String)> {
        if self.weight.len() != targets || !self.weight.iter().all(|w| w.is_finite() && *w >= 0.0) {
            return Err((format!("{section}.weight"), format!("one finite weight ≥ 0 per target channel ({targets})")));
        }
        if !(self.step_s.is_finite() && self.step_s > 0.0) {
            return Err((format!("{section}.step_s"), "finite and > 0 (the data's sample period, s)".to_owned()));
        }
        Ok(())
    }
}

/// `[sparsity]`: spike-rate regularisation of a spiking network's hidden layers, added to the
/// training loss. Per layer `l`, with `r_l` the layer's mean spike rate over the batch (spikes
/// per neuron-step): `l1_weight·r_l + excess_weight·max(0, r_l − target_rate)²` — snnTorch's
/// `l1_rate_sparsity` (the L1 penalty on spike counts, here normalised to a rate) and a penalty on
/// the excess over a target rate, as Spyx's `sparsity_reg`. Each list holds one value per hidden
/// layer, or one for every layer, or nothing (the term off). The spikes are the fused layers'
/// outputs, so the gradient reaches the weights through the arctan surrogate.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SparsityConfig {
    #[serde(default)]
    pub l1_weight: Vec<f32>,
    /// Spikes per neuron-step, in [0, 1].
    #[serde(default)]
    pub target_rate: Vec<f32>,
    #[serde(default)]
    pub excess_weight: Vec<f32>,
}

/// A `[sparsity]` key and what it must be.
#[derive(Debug, Clone, PartialEq)]
pub struct InvalidSparsity {
    pub key: String,
    pub expected: String,
}

impl SparsityConfig {
    fn lists(&self) -> [(&'static str, &[f32]); 3] {
        [("l1_weight", &self.l1_weight), ("target_rate", &self.target_rate), ("excess_weight", &self.excess_weight)]
    }

    /// Whether the section is absent (every list empty).
    pub fn is_unset(&self) -> bool {
        self.lists().iter().all(|(_, values)| values.is_empty())
    }

    /// Whether any term is on.
    pub fn is_active(&self) -> bool {
        self.l1_weight.iter().chain(&self.excess_weight).any(|w| *w > 0.0)
    }

    /// Checks the lists against a network of `layers` hidden layers (`spiking`: of LIF neurons).
    pub fn validate(&self, layers: usize, spiking: bool) -> Result<(), InvalidSparsity> {
        let bad = |name: &str, index: Option<usize>, expected: String| {
            let key = index.map_or(format!("sparsity.{name}"), |i| format!("sparsity.{name}[{i}]"));
            Err(InvalidSparsity { key, expected })
        };
        for (name, values) in self.lists() {
            if !(values.len() <= 1 || values.len() == layers) {
                return bad(name, None, format!("one value, or one per hidden layer ({layers})"));
            }
            for (i, v) in values.iter().enumerate() {
                let ok = v.is_finite() && *v >= 0.0 && (name != "target_rate" || *v <= 1.0);
                if !ok {
                    let range =
                        if name == "target_rate" { "in [0, 1] (spikes per neuron-step)" } else { "finite and ≥ 0" };
                    return bad(name, Some(i), format!("{range}, not {v}"));
                }
            }
        }
        if self.excess_weight.iter().any(|w| *w > 0.0) && self.target_rate.is_empty() {
            return bad("target_rate", None, "given with excess_weight (the rate whose excess it penalises)".into());
        }
        if self.is_active() && !spiking {
            return bad("l1_weight", None, "absent for a ReLU network (spike-rate regularisation needs spikes)".into());
        }
        Ok(())
    }

    fn at(values: &[f32], layer: usize) -> f32 {
        match values {
            [] => 0.0,
            [all] => *all,
            per_layer => per_layer[layer],
        }
    }

    /// The penalty of a forward's hidden spike trains (`[batch, steps, neurons]` each), or
    /// `None` when every term is off.
    pub fn penalty(&self, hidden: &[Tensor<3>]) -> Option<Tensor<1>> {
        if !self.is_active() {
            return None;
        }
        hidden.iter().enumerate().fold(None, |total, (l, spikes)| {
            let rate = crate::fused::spike_rate(spikes.clone());
            let mut term = rate.clone().mul_scalar(Self::at(&self.l1_weight, l));
            let excess_weight = Self::at(&self.excess_weight, l);
            if excess_weight > 0.0 {
                let excess = rate.sub_scalar(Self::at(&self.target_rate, l)).clamp_min(0.0);
                term = term + excess.powi_scalar(2).mul_scalar(excess_weight);
            }
            Some(match total {
                Some(total) => total + term,
                None => term,
            })
        })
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
        assert!((huber_elements(e, 1.0).mean().into_scalar::<f32>() - 0.708_333).abs() < 1e-6);
        // δ = 0.5: 0.125, 0.875, 0.375 → 0.458333.
        let e = tensor(vec![0.5, -2.0, 1.0], [1, 3, 1]);
        assert!((huber_elements(e, 0.5).mean().into_scalar::<f32>() - 0.458_333).abs() < 1e-6);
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
        let estimator =
            LossConfig { warmup_steps: 2, huber_delta: 1.0, pearson_weight: 0.0, integral: None, windows: None };
        assert!((estimator.loss(p, t).into_scalar::<f32>() - 0.125).abs() < 1e-6);
        // Controller: prediction [1, 2, 3] vs target [3, 2, 1]: Huber (2, 0, 2 → 1.5, 0, 1.5)
        // mean 1, ρ = −1 → 1 + 0.5·(1 − (−1)) = 2.
        let controller =
            LossConfig { warmup_steps: 0, huber_delta: 1.0, pearson_weight: 0.5, integral: None, windows: None };
        let p = tensor(vec![1.0, 2.0, 3.0], [1, 3, 1]);
        let t = tensor(vec![3.0, 2.0, 1.0], [1, 3, 1]);
        assert!((controller.loss(p, t).into_scalar::<f32>() - 2.0).abs() < 1e-5);
    }

    #[test]
    fn integral_term_hand_computed() {
        // Channel 0 errors 0.5, 0.5, −1.5 (after one warm-up step), channel 1 errors 2, 0, 0.
        let p = tensor(vec![9.0, 9.0, 0.5, 2.0, 0.5, 0.0, -1.5, 0.0], [1, 4, 2]);
        let t = tensor(vec![0.0; 8], [1, 4, 2]);
        let integral = IntegralLoss { weight: vec![2.0, 0.0], step_s: 2.0 };
        let config = LossConfig {
            warmup_steps: 1,
            huber_delta: 1.0,
            pearson_weight: 0.0,
            integral: Some(integral),
            windows: None,
        };
        // Per step: Huber of 0.5, 2, 0.5, 0, 1.5, 0 → 0.125, 1.5, 0.125, 0, 1, 0: mean 2.75 / 6.
        // Channel 0's running integral 2·(0.5, 1, −0.5) = 1, 2, −1 → Huber 0.5, 1.5, 0.5,
        // over 3 steps: 2.5 / 3, weighted 2.
        let expected = 2.75 / 6.0 + 2.0 * 2.5 / 3.0;
        let loss = config.loss(p.clone(), t.clone()).into_scalar::<f32>();
        assert!((loss - expected).abs() < 1e-5, "{loss} against {expected}");
        // Channel weights 0.5 and 0: channel 0's Huber 0.125 + 0.125 + 1 halved, over the same
        // 6 elements, and its integral term halved; channel 1 gone.
        let weighted = config.weighted_loss(p.clone(), t.clone(), Some(&[0.5, 0.0])).into_scalar::<f32>();
        let expected = 0.5 * 1.25 / 6.0 + 0.5 * 2.0 * 2.5 / 3.0;
        assert!((weighted - expected).abs() < 1e-5, "{weighted} against {expected}");
        assert_eq!(config.weighted_loss(p.clone(), t.clone(), Some(&[1.0, 1.0])).into_scalar::<f32>(), loss);
        let integral = config.integral.unwrap();
        assert_eq!(integral.validate(2, "loss.integral"), Ok(()));
        assert_eq!(integral.validate(3, "loss.integral").unwrap_err().0, "loss.integral.weight");
        let bad_step = IntegralLoss { weight: vec![1.0], step_s: 0.0 };
        assert_eq!(bad_step.validate(1, "fine_tune.integral").unwrap_err().0, "fine_tune.integral.step_s");
        let negative = IntegralLoss { weight: vec![-1.0], step_s: 0.01 };
        assert_eq!(negative.validate(1, "loss.integral").unwrap_err().0, "loss.integral.weight");
    }

    #[test]
    fn windowed_terms_hand_computed() {
        // One channel's errors after one warm-up step: 1, 2, −1, 3. Windows of two steps
        // (0.2 s at 0.1 s a step): sums 3, 1, 2; integrals 0.3, 0.1, 0.2; means 1.5, 0.5, 1.
        let p = tensor(vec![9.0, 1.0, 2.0, -1.0, 3.0], [1, 5, 1]);
        let t = tensor(vec![0.0; 5], [1, 5, 1]);
        let windows = |integral_weight: Vec<f32>, mean_weight: Vec<f32>, length_s: Vec<f32>| WindowedLoss {
            length_s,
            step_s: 0.1,
            integral_weight,
            mean_weight,
        };
        let config = |windows: Option<WindowedLoss>| LossConfig {
            warmup_steps: 1,
            huber_delta: 1.0,
            pearson_weight: 0.0,
            integral: None,
            windows,
        };
        // Per step: Huber 0.5, 1.5, 0.5, 2.5 → mean 1.25.
        let base = config(None).loss(p.clone(), t.clone()).into_scalar::<f32>();
        assert!((base - 1.25).abs() < 1e-6, "{base}");
        let huber = |e: f32| if e.abs() <= 1.0 { 0.5 * e * e } else { e.abs() - 0.5 };
        let integrals = (huber(0.3) + huber(0.1) + huber(0.2)) / 3.0;
        let means = (huber(1.5) + huber(0.5) + huber(1.0)) / 3.0;
        let with = |w: WindowedLoss| config(Some(w)).loss(p.clone(), t.clone()).into_scalar::<f32>() - base;
        assert!((with(windows(vec![2.0], vec![], vec![0.2])) - 2.0 * integrals).abs() < 1e-6);
        assert!((with(windows(vec![], vec![3.0], vec![0.2])) - 3.0 * means).abs() < 1e-6);
        // A window of the whole four steps (sum 5, mean 1.25) beside it: the two averaged.
        let whole = huber(1.25);
        let both = with(windows(vec![], vec![1.0], vec![0.2, 0.4]));
        assert!((both - (means + whole) / 2.0).abs() < 1e-6, "{both}");
        // Channel weights scale the terms; a channel at 0 leaves them.
        let weighted = config(Some(windows(vec![2.0], vec![], vec![0.2])));
        let at = |w: f32| weighted.weighted_loss(p.clone(), t.clone(), Some(&[w])).into_scalar::<f32>();
        assert!((at(0.5) - 0.5 * (base + 2.0 * integrals)).abs() < 1e-6);
        assert_eq!(at(0.0), 0.0);
        // Validation: against the targets and the scored steps.
        let check = |w: WindowedLoss, scored: usize| w.validate(1, scored).map_err(|(k, _)| k);
        assert_eq!(check(windows(vec![1.0], vec![], vec![0.2]), 4), Ok(()));
        assert_eq!(check(windows(vec![1.0], vec![], vec![0.5]), 4).unwrap_err(), "loss.windows.length_s[0]");
        assert_eq!(check(windows(vec![1.0], vec![], vec![0.01]), 4).unwrap_err(), "loss.windows.length_s[0]");
        assert_eq!(check(windows(vec![1.0, 1.0], vec![], vec![0.2]), 4).unwrap_err(), "loss.windows.integral_weight");
        assert_eq!(check(windows(vec![], vec![-1.0], vec![0.2]), 4).unwrap_err(), "loss.windows.mean_weight");
        assert_eq!(check(windows(vec![], vec![], vec![]), 4).unwrap_err(), "loss.windows.length_s");
    }

    #[test]
    fn sparsity_penalty_hand_computed() {
        // Layer 0: 3 spikes of 8 → rate 0.375; layer 1: 1 of 4 → 0.25.
        let l0 = tensor(vec![1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0], [1, 4, 2]);
        let l1 = tensor(vec![0.0, 1.0, 0.0, 0.0], [1, 4, 1]);
        // L1 0.1 on both; excess over 0.25 weighted 2 on layer 0 only (layer 1 is at it):
        // 0.1·0.375 + 2·0.125² + 0.1·0.25 = 0.0375 + 0.03125 + 0.025 = 0.09375.
        let config = SparsityConfig { l1_weight: vec![0.1], target_rate: vec![0.25], excess_weight: vec![2.0, 0.0] };
        let penalty = config.penalty(&[l0.clone(), l1.clone()]).unwrap().into_scalar::<f32>();
        assert!((penalty - 0.09375).abs() < 1e-6, "{penalty}");
        // Below its target a layer costs only its L1 term.
        let below = SparsityConfig { l1_weight: vec![0.0], target_rate: vec![0.5], excess_weight: vec![3.0] };
        assert_eq!(below.penalty(&[l0.clone(), l1.clone()]).unwrap().into_scalar::<f32>(), 0.0);
        assert!(SparsityConfig::default().penalty(&[l0, l1]).is_none());
    }

    #[test]
    fn bad_sparsity_settings_are_refused_with_the_key() {
        let check = |config: SparsityConfig, spiking: bool| config.validate(2, spiking).unwrap_err().key;
        let with = |l1: Vec<f32>, target: Vec<f32>, excess: Vec<f32>| SparsityConfig {
            l1_weight: l1,
            target_rate: target,
            excess_weight: excess,
        };
        assert_eq!(check(with(vec![-1e-4], vec![], vec![]), true), "sparsity.l1_weight[0]");
        assert_eq!(check(with(vec![], vec![0.1, 1.5], vec![1.0]), true), "sparsity.target_rate[1]");
        assert_eq!(check(with(vec![], vec![-0.1], vec![1.0]), true), "sparsity.target_rate[0]");
        assert_eq!(check(with(vec![], vec![0.1], vec![f32::NAN]), true), "sparsity.excess_weight[0]");
        assert_eq!(check(with(vec![1e-4; 3], vec![], vec![]), true), "sparsity.l1_weight");
        assert_eq!(check(with(vec![], vec![], vec![1.0]), true), "sparsity.target_rate");
        assert_eq!(check(with(vec![1e-4], vec![], vec![]), false), "sparsity.l1_weight");
        assert!(with(vec![1e-4, 0.0], vec![0.1], vec![1.0]).validate(2, true).is_ok());
        assert!(SparsityConfig::default().validate(2, false).is_ok());
    }
}
