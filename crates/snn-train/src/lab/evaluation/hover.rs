//! A hover's yaw drift: the baseline and the yaw-offset cascades holding yaw reference 0,
//! the drift of their own yaw estimate against the truth and of the heading itself.

use datagen::dataset::ResolvedConfig;
use datagen::log::Column;
use datagen::scenario::{Channels, ReferenceShape, ScenarioConfig};
use serde::{Deserialize, Serialize};
use snn_infer::angle::wrap_deg;

use super::EvaluationConfig;
use super::closed_loop::{Flyer, entries, fly};
use crate::deployment::Deployed;
use crate::error::Result;

/// Yaw over hovers: how far the flyer's own yaw estimate drifted from the truth, and how far
/// the heading itself turned while the yaw loop held its reference — means over the hovers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HoverDrift {
    pub flyer: String,
    /// Mean |estimated − true| yaw change from take-off to the end, deg.
    pub estimate_drift_deg: f32,
    /// Mean |true heading change| from take-off to the end, deg.
    pub heading_change_deg: f32,
}

/// `flights` hovers at yaw reference 0 of `hover_s`, flown by the baseline and the yaw
/// instances.
pub fn hover(
    config: &ResolvedConfig,
    evaluation: &EvaluationConfig,
    networks: &[(&str, &Deployed)],
) -> Result<Vec<HoverDrift>> {
    let mut config = config.clone();
    let scenario = ScenarioConfig {
        name: "hover".to_owned(),
        weight: 1.0,
        channels: Channels::Yaw,
        references: ReferenceShape::Steps,
        pitch_range_deg: [0.0, 0.0],
        yaw_range_deg: [0.0, 0.0],
        reference_period_s: [1e6, 1e6],
        offset_noise_deg: 0.0,
        offset_noise_time_s: 1.0,
        command_delay_s: [0.0, 0.0],
        kick_dps: 0.0,
        kick_interval_s: [1.0, 1.0],
    };
    config.dataset.demonstrations.push(scenario);
    let parked_s = config.dataset.parked_s;
    let duration_s = parked_s + evaluation.hover_s;
    let hovers =
        entries("hover", evaluation.flights, duration_s, config.dataset.frequency.nominal_hz, evaluation.seed + 7);
    let takeoff = (parked_s / config.stack.sample_period_s()).round() as usize;
    // Unwrapped change of an angle from take-off to the end (a drift may pass ±180°).
    let change = |angle: &[f32]| angle[takeoff..].windows(2).map(|w| wrap_deg(w[1] - w[0])).sum::<f32>();
    let flyers =
        std::iter::once(("baseline PID", Flyer::Baseline)).chain(networks.iter().map(|(n, d)| (*n, Flyer::Network(d))));
    flyers
        .map(|(name, flyer)| {
            let (mut drift, mut heading) = (0.0, 0.0);
            for entry in &hovers {
                let flown = fly(&config, entry, flyer)?;
                let truth = change(flown.labelled.get(Column::TrueYaw).expect("simulated flights have ground truth"));
                let estimate: Vec<f32> = flown.outputs.attitude_deg.iter().map(|a| a[2]).collect();
                drift += (change(&estimate) - truth).abs();
                heading += truth.abs();
            }
            let n = hovers.len() as f32;
            Ok(HoverDrift { flyer: name.to_owned(), estimate_drift_deg: drift / n, heading_change_deg: heading / n })
        })
        .collect()
}
