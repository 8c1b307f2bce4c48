//! Flight scenarios: what the pilot asks for and how the flight is perturbed.
//!
//! Every scenario draws references for the channels it flies (steps, smooth random
//! references or slow sweeps within a range) and, optionally, perturbs the flight the way
//! the seed paper's synthetic data does: random offsets added to the baseline's command
//! (randomised offsets), a command delay (tracking delays), rate kicks (transient recovery);
//! wide reference ranges drive the PID into saturation. The baseline's labels come later,
//! from replaying the stack over the flight's IMU.

use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use snn_infer::cpg::Offsets;
use snn_infer::flight::References;

use crate::simulator::InvalidValue;

/// Which attitude channels the pilot controls; the others are left to drift.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Channels {
    Pitch,
    Yaw,
    Both,
}

impl Channels {
    pub fn pitch(self) -> bool {
        matches!(self, Channels::Pitch | Channels::Both)
    }
    pub fn yaw(self) -> bool {
        matches!(self, Channels::Yaw | Channels::Both)
    }
}

/// How references move.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReferenceShape {
    /// Piecewise constant, a new level every `reference_period_s`.
    Steps,
    /// Low-frequency random: a smoothed random walk with that correlation time.
    Smooth,
    /// A slow sinusoid across the range with that period.
    Sweep,
}

/// One scenario of a dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioConfig {
    pub name: String,
    /// Share of its group's minutes.
    pub weight: f32,
    pub channels: Channels,
    pub references: ReferenceShape,
    pub pitch_range_deg: [f32; 2],
    pub yaw_range_deg: [f32; 2],
    /// Step hold / smoothing correlation time / sweep period, drawn per segment, s.
    pub reference_period_s: [f32; 2],
    /// Random offsets added to the command: standard deviation (deg) and correlation time.
    #[serde(default)]
    pub offset_noise_deg: f32,
    #[serde(default = "default_noise_time")]
    pub offset_noise_time_s: f32,
    /// Command delay, drawn per flight, s.
    #[serde(default)]
    pub command_delay_s: [f32; 2],
    /// Rate kicks: size (deg/s, random direction) and interval, s. 0 disables.
    #[serde(default)]
    pub kick_dps: f32,
    #[serde(default = "default_kick_interval")]
    pub kick_interval_s: [f32; 2],
}

fn default_noise_time() -> f32 {
    1.0
}

fn default_kick_interval() -> [f32; 2] {
    [4.0, 8.0]
}

fn ordered(range: [f32; 2]) -> bool {
    range.iter().all(|v| v.is_finite()) && range[0] <= range[1]
}

impl ScenarioConfig {
    /// Checks the scenario; `key` is where it sits in the config (e.g. `scenarios[2]`).
    pub fn validate(&self, key: &str) -> Result<(), InvalidValue> {
        let bad = |field: &str, expected| Err(InvalidValue { key: format!("{key}.{field}"), expected });
        if !(self.weight.is_finite() && self.weight > 0.0) {
            return bad("weight", "finite and > 0");
        }
        if !ordered(self.pitch_range_deg) {
            return bad("pitch_range_deg", "[low, high] with low ≤ high");
        }
        if !ordered(self.yaw_range_deg) {
            return bad("yaw_range_deg", "[low, high] with low ≤ high");
        }
        if !(ordered(self.reference_period_s) && self.reference_period_s[0] > 0.0) {
            return bad("reference_period_s", "[low, high] with 0 < low ≤ high");
        }
        if !(self.offset_noise_deg.is_finite() && self.offset_noise_deg >= 0.0) {
            return bad("offset_noise_deg", "finite and ≥ 0");
        }
        if !(self.offset_noise_time_s.is_finite() && self.offset_noise_time_s > 0.0) {
            return bad("offset_noise_time_s", "finite and > 0");
        }
        if !(ordered(self.command_delay_s) && self.command_delay_s[0] >= 0.0) {
            return bad("command_delay_s", "[low, high] with 0 ≤ low ≤ high");
        }
        if !(self.kick_dps.is_finite() && self.kick_dps >= 0.0) {
            return bad("kick_dps", "finite and ≥ 0");
        }
        if !(ordered(self.kick_interval_s) && self.kick_interval_s[0] > 0.0) {
            return bad("kick_interval_s", "[low, high] with 0 < low ≤ high");
        }
        Ok(())
    }
}

fn uniform(rng: &mut impl Rng, range: [f32; 2]) -> f32 {
    if range[0] == range[1] { range[0] } else { rng.random_range(range[0]..=range[1]) }
}

/// One reference channel's generator.
#[derive(Debug, Clone)]
struct ReferenceTrack {
    range: [f32; 2],
    value: f32,
    /// Smooth: target of the current segment; sweep: phase.
    target: f32,
    remaining_s: f32,
    period_s: f32,
}

impl ReferenceTrack {
    fn new(range: [f32; 2], rng: &mut impl Rng) -> ReferenceTrack {
        let value = uniform(rng, range);
        ReferenceTrack { range, value, target: value, remaining_s: 0.0, period_s: 1.0 }
    }

    fn step(&mut self, shape: ReferenceShape, periods: [f32; 2], dt: f32, rng: &mut impl Rng) -> f32 {
        match shape {
            ReferenceShape::Steps => {
                if self.remaining_s <= 0.0 {
                    self.value = uniform(rng, self.range).round();
                    self.remaining_s = uniform(rng, periods);
                }
            }
            ReferenceShape::Smooth => {
                if self.remaining_s <= 0.0 {
                    self.target = uniform(rng, self.range);
                    self.period_s = uniform(rng, periods);
                    self.remaining_s = self.period_s;
                }
                // First-order approach to a new random target each period.
                self.value += (self.target - self.value) * dt / self.period_s;
            }
            ReferenceShape::Sweep => {
                if self.remaining_s <= 0.0 {
                    self.period_s = uniform(rng, periods);
                    self.remaining_s = self.period_s;
                }
                self.target += 2.0 * std::f32::consts::PI * dt / self.period_s;
                let middle = 0.5 * (self.range[0] + self.range[1]);
                let half = 0.5 * (self.range[1] - self.range[0]);
                self.value = middle + half * self.target.sin();
            }
        }
        self.remaining_s -= dt;
        self.value
    }
}

/// What the pilot does in one control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PilotStep {
    pub references: References,
    /// Added to the controller's offsets before they reach the CPG.
    pub offset_perturbation: Offsets,
    /// A rate kick to apply now, deg/s.
    pub kick_dps: Option<[f32; 3]>,
}

/// Whoever flies the robot: references and perturbations, step by step.
pub trait Pilot {
    /// The inputs for the next step of `dt` seconds.
    fn step(&mut self, dt: f32, rng: &mut dyn rand::RngCore) -> PilotStep;
    /// Control steps between a command and its effect (a tracking delay).
    fn command_delay_steps(&self) -> usize {
        0
    }
}

/// A configured scenario in flight.
#[derive(Debug, Clone)]
pub struct ScenarioPilot {
    config: ScenarioConfig,
    pitch: ReferenceTrack,
    yaw: ReferenceTrack,
    noise: [f32; 2],
    next_kick_s: f32,
    command_delay_steps: usize,
}

impl ScenarioPilot {
    pub fn new(config: &ScenarioConfig, sample_period_s: f32, rng: &mut impl Rng) -> ScenarioPilot {
        let delay_s = uniform(rng, config.command_delay_s);
        ScenarioPilot {
            pitch: ReferenceTrack::new(config.pitch_range_deg, rng),
            yaw: ReferenceTrack::new(config.yaw_range_deg, rng),
            noise: [0.0; 2],
            next_kick_s: uniform(rng, config.kick_interval_s),
            command_delay_steps: (delay_s / sample_period_s).round() as usize,
            config: config.clone(),
        }
    }
}

impl Pilot for ScenarioPilot {
    fn command_delay_steps(&self) -> usize {
        self.command_delay_steps
    }

    fn step(&mut self, dt: f32, mut rng: &mut dyn rand::RngCore) -> PilotStep {
        let rng = &mut rng;
        let c = &self.config;
        let pitch = self.pitch.step(c.references, c.reference_period_s, dt, rng);
        let yaw = self.yaw.step(c.references, c.reference_period_s, dt, rng);
        let references = References {
            pitch_deg: c.channels.pitch().then_some(pitch),
            yaw_deg: c.channels.yaw().then_some(snn_infer::angle::wrap_deg(yaw)),
        };
        let decay = (-dt / c.offset_noise_time_s).exp();
        for value in &mut self.noise {
            let shock: f32 = rng.sample(StandardNormal);
            *value = *value * decay + c.offset_noise_deg * (1.0 - decay * decay).sqrt() * shock;
        }
        let offset_perturbation = Offsets {
            pitch_deg: if c.channels.pitch() { self.noise[0] } else { 0.0 },
            yaw_deg: if c.channels.yaw() { self.noise[1] } else { 0.0 },
        };
        let mut kick_dps = None;
        if c.kick_dps > 0.0 {
            self.next_kick_s -= dt;
            if self.next_kick_s <= 0.0 {
                self.next_kick_s = uniform(rng, c.kick_interval_s);
                kick_dps = Some([0; 3].map(|_| c.kick_dps * rng.sample::<f32, _>(StandardNormal)));
            }
        }
        PilotStep { references, offset_perturbation, kick_dps }
    }
}
