//! Recursive least squares estimate of the slow mean of an undulating attitude signal.
//!
//! Flapping makes the body pitch and roll swing tens of degrees within each wingbeat; the
//! pitch PID tracks their slow mean. The filter fits `y ≈ θ·x` with exponential forgetting,
//! where the regressor `x` is either just `[1]` (an exponentially weighted mean) or
//! `[1, sin φ, cos φ, sin 2φ, cos 2φ, …]` of the wingbeat phase φ, and reports `θ₀`, the
//! mean. On the AirPulse logs the one-harmonic form with forgetting 0.97 reproduces the
//! onboard `LRS_*` columns; the constant form is several times worse (docs/results.md, the replay).

/// Which regressor the filter fits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize, serde::Serialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum Regressor {
    /// `[1]`: exponentially weighted mean.
    Constant,
    /// `[1, sin φ, cos φ]`.
    Wingbeat,
    /// `[1, sin φ, cos φ, sin 2φ, cos 2φ]`.
    WingbeatTwoHarmonics,
}

/// Filter settings.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize, serde::Serialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct RlsConfig {
    /// Forgetting factor λ in (0, 1]; memory ≈ 1 / (1 − λ) samples.
    pub forgetting: f32,
    /// The regressor fitted: constant, or harmonics of the wingbeat phase.
    pub regressor: Regressor,
    /// Initial covariance `P₀ = p₀·I` (large: trust the first samples).
    pub initial_covariance: f32,
}

impl RlsConfig {
    /// Builds the filter with the mean starting at `initial_mean`.
    pub fn init(&self, initial_mean: f32) -> WingbeatMean {
        let p0 = self.initial_covariance;
        let lambda = self.forgetting;
        match self.regressor {
            Regressor::Constant => WingbeatMean::Constant(Rls::new(lambda, p0, initial_mean)),
            Regressor::Wingbeat => WingbeatMean::Wingbeat(Rls::new(lambda, p0, initial_mean)),
            Regressor::WingbeatTwoHarmonics => WingbeatMean::TwoHarmonics(Rls::new(lambda, p0, initial_mean)),
        }
    }
}

/// RLS over an `N`-dimensional regressor with a symmetric covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rls<const N: usize> {
    theta: [f32; N],
    covariance: [[f32; N]; N],
    forgetting: f32,
}

impl<const N: usize> Rls<N> {
    /// `theta₀ = [initial_mean, 0, …]`, `P₀ = p0·I`.
    pub fn new(forgetting: f32, p0: f32, initial_mean: f32) -> Self {
        let mut theta = [0.0; N];
        theta[0] = initial_mean;
        let mut covariance = [[0.0; N]; N];
        for (i, row) in covariance.iter_mut().enumerate() {
            row[i] = p0;
        }
        Rls { theta, covariance, forgetting }
    }

    /// Current parameters.
    pub fn theta(&self) -> [f32; N] {
        self.theta
    }

    /// One update with regressor `x` and observation `y`; returns the parameters.
    pub fn update(&mut self, x: [f32; N], y: f32) -> [f32; N] {
        let p = &mut self.covariance;
        let mut px = [0.0; N];
        for (pxi, row) in px.iter_mut().zip(p.iter()) {
            *pxi = row.iter().zip(x).map(|(a, b)| a * b).sum();
        }
        let denominator = self.forgetting + x.iter().zip(px).map(|(a, b)| a * b).sum::<f32>();
        let residual = y - self.theta.iter().zip(x).map(|(a, b)| a * b).sum::<f32>();
        for (theta_i, px_i) in self.theta.iter_mut().zip(px) {
            *theta_i += px_i / denominator * residual;
        }
        // P ← (P − P x xᵀ P / d) / λ, computed on one triangle and mirrored: the textbook
        // update loses symmetry in floating point and, with λ < 1, the asymmetric part
        // grows by 1/λ per step until the filter diverges (≈ 1000 steps at λ = 0.97).
        for i in 0..N {
            for j in i..N {
                let value = (p[i][j] - px[i] * px[j] / denominator) / self.forgetting;
                p[i][j] = value;
                p[j][i] = value;
            }
        }
        self.theta
    }
}

/// The slow-mean filter in one of its regressor forms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WingbeatMean {
    /// [`Regressor::Constant`]: `[1]`.
    Constant(Rls<1>),
    /// [`Regressor::Wingbeat`]: `[1, sin φ, cos φ]`.
    Wingbeat(Rls<3>),
    /// [`Regressor::WingbeatTwoHarmonics`]: `[1, sin φ, cos φ, sin 2φ, cos 2φ]`.
    TwoHarmonics(Rls<5>),
}

impl WingbeatMean {
    /// Feeds one sample taken at wingbeat phase `phase_rad`; returns the updated mean.
    pub fn update(&mut self, value: f32, phase_rad: f32) -> f32 {
        let (s1, c1) = (libm::sinf(phase_rad), libm::cosf(phase_rad));
        match self {
            WingbeatMean::Constant(rls) => rls.update([1.0], value)[0],
            WingbeatMean::Wingbeat(rls) => rls.update([1.0, s1, c1], value)[0],
            WingbeatMean::TwoHarmonics(rls) => {
                let (s2, c2) = (2.0 * s1 * c1, c1 * c1 - s1 * s1);
                rls.update([1.0, s1, c1, s2, c2], value)[0]
            }
        }
    }

    /// Current mean estimate.
    pub fn mean(&self) -> f32 {
        match self {
            WingbeatMean::Constant(rls) => rls.theta()[0],
            WingbeatMean::Wingbeat(rls) => rls.theta()[0],
            WingbeatMean::TwoHarmonics(rls) => rls.theta()[0],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f32::consts::PI;

    /// Mean 12° with a 25° wingbeat swing at 3.25 Hz, sampled at 100 Hz.
    fn undulating(k: usize) -> (f32, f32) {
        let phase = 2.0 * PI * 3.25 * k as f32 * 0.01;
        (12.0 + 25.0 * libm::sinf(phase + 0.7), phase)
    }

    fn run(regressor: Regressor, steps: usize) -> (f32, f32) {
        let config = RlsConfig { forgetting: 0.97, regressor, initial_covariance: 1000.0 };
        let mut filter = config.init(0.0);
        let mut worst_late_error = 0.0_f32;
        for k in 0..steps {
            let (value, phase) = undulating(k);
            let mean = filter.update(value, phase);
            if k > steps - 200 {
                worst_late_error = worst_late_error.max((mean - 12.0).abs());
            }
        }
        (filter.mean(), worst_late_error)
    }

    #[test]
    fn wingbeat_regressor_recovers_the_mean_exactly() {
        // Long enough that the unsymmetrised update would already have diverged.
        let (mean, worst) = run(Regressor::Wingbeat, 5000);
        assert!((mean - 12.0).abs() < 1e-3, "mean {mean}");
        assert!(worst < 1e-3, "worst {worst}");
        let (_, worst2) = run(Regressor::WingbeatTwoHarmonics, 5000);
        assert!(worst2 < 1e-3, "two harmonics worst {worst2}");
    }

    #[test]
    fn constant_regressor_keeps_a_wingbeat_ripple() {
        // An exponential mean with memory ≈ 33 samples ≈ one wingbeat cannot cancel it.
        let (_, worst) = run(Regressor::Constant, 5000);
        assert!(worst > 1.0 && worst < 10.0, "worst {worst}");
    }

    #[test]
    fn constant_regressor_is_an_exponential_average() {
        // With λ = 1 and a large P₀ the constant RLS is the running mean.
        let mut rls = Rls::<1>::new(1.0, 1e4, 0.0);
        for (k, y) in [3.0, 5.0, 10.0].into_iter().enumerate() {
            let mean = rls.update([1.0], y)[0];
            let want = [3.0, 4.0, 6.0][k];
            assert!((mean - want).abs() < 1e-3, "{mean} vs {want}");
        }
    }
}
