//! Host cost of the onboard runtimes: the exported cascades flown over their parity flights
//! on this machine, ns per control step for each runtime, mean spike rate per layer, and
//! the event-driven cost at spike rates of 0, 5, 10 and 20% (no input, then each network's
//! thresholds scaled — its weights divided — to bring it there). The same measurement as the
//! emulated-core firmware (`firmware/qemu`), with the wall clock in place of the instruction
//! counter.
//!
//! `cargo bench -p snn-train --bench runtime [SNN_ARTIFACT [ANN_ARTIFACT]]`; defaults
//! `artifacts/snn-cascade.snn` and `artifacts/ann-cascade.snn` (skipped when absent); the
//! SNN artifact may be `f32` or fixed-point (`export --quantize`); the CPG, servos and
//! failsafe are the artifacts' own.

use std::path::{Path, PathBuf};
use std::time::Instant;

use snn_infer::artifact::{ArtifactBuf, Network, NeuronKind};
use snn_infer::fixed::FixedEventSnn;
use snn_infer::onboard::OnboardConfig;
use snn_infer::profile::{Feed, Flight, NetworkProfile, profile_network, threshold_factor_for_rate};
use snn_infer::runtime::{EventSnn, LifVecs, NetworkRuntime};
use snn_train::deployment::Deployed;
use snn_train::lab::onboard::{CascadeCost, Nanoseconds, STEPS, cascade_cost, parity_rows};

/// Repetitions; the fastest is reported (the least disturbed by the rest of the machine).
const REPETITIONS: usize = 20;

fn workspace() -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    root.canonicalize().unwrap_or(root)
}

fn report(cost: &CascadeCost) {
    let activity = if cost.spiking { "spike rates" } else { "active units" };
    for r in &cost.runtimes {
        let rates: Vec<String> = r.activity_percent.iter().map(|a| format!("{a:.1}%")).collect();
        println!(
            "{:<18} {:>7} ns/step  {activity} {}  max |error| {:.1e} (scaled)",
            r.runtime,
            r.ns_per_step,
            rates.join(" "),
            r.max_error_scaled
        );
    }
}

/// Parses a one-network artifact kept alive for the rest of the run.
fn leaked_network(bytes: Vec<u8>) -> Result<Network<'static>, String> {
    let buffer: &'static ArtifactBuf = Box::leak(Box::new(ArtifactBuf::new(&bytes)));
    let artifact = buffer.parse().map_err(|e| e.to_string())?;
    artifact.estimator().ok_or_else(|| "rescaled artifact without a network".to_string())
}

/// The fastest of a few runs of `network` alone over its recorded inputs.
fn fastest_network(network: Network<'_>, flight: &Flight<'_>, feed: Feed, input_gain: f32) -> NetworkProfile {
    let mut clock = Nanoseconds(Instant::now());
    let n = network.hidden_neurons();
    let mut runtime: Box<dyn NetworkRuntime + '_> = if network.kind == NeuronKind::FixedSpiking {
        Box::new(FixedEventSnn::new(network, LifVecs::new(n)).expect("sizes from the artifact"))
    } else {
        Box::new(EventSnn::new(network, LifVecs::new(n)).expect("sizes from the artifact"))
    };
    (0..REPETITIONS)
        .map(|_| profile_network(&mut runtime, flight, feed, input_gain, flight.steps(), &mut clock))
        .min_by_key(|p| p.ticks_per_step)
        .expect("at least one repetition")
}

fn rate_sweep(
    estimator: Network<'_>,
    controller: Network<'_>,
    onboard: &OnboardConfig,
    flight: &Flight<'_>,
) -> Result<(), String> {
    let kind = if estimator.kind == NeuronKind::FixedSpiking { "fixed " } else { "" };
    println!(
        "{kind}event-driven SNN across spike rates (thresholds scaled, i.e. weights divided, to reach each rate):"
    );
    for target in [0u32, 50, 100, 200] {
        let mut parts = Vec::new();
        for (network, feed) in [(estimator, Feed::Estimator), (controller, Feed::Controller)] {
            let profile = if target == 0 {
                (fastest_network(network, flight, feed, 0.0), 0.0)
            } else {
                let (factor, bytes) =
                    threshold_factor_for_rate(&network, onboard, flight, feed, target, flight.steps())
                        .map_err(|e| e.to_string())?;
                (fastest_network(leaked_network(bytes)?, flight, feed, 1.0), factor)
            };
            parts.push(profile);
        }
        let ((e, e_factor), (c, c_factor)) = (parts[0], parts[1]);
        let how =
            if target == 0 { "no input".to_string() } else { format!("threshold x{e_factor:.2} / x{c_factor:.2}") };
        println!(
            "  target {:>2}%: estimator {} + controller {} = {} ns/step (rates {:.1}% / {:.1}%, {how})",
            target / 10,
            e.ticks_per_step,
            c.ticks_per_step,
            e.ticks_per_step + c.ticks_per_step,
            e.rate_per_mille as f32 / 10.0,
            c.rate_per_mille as f32 / 10.0
        );
    }
    Ok(())
}

fn main() -> Result<(), String> {
    let arguments: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with("--")).collect();
    let path =
        |i: usize, default: &str| arguments.get(i).map(PathBuf::from).unwrap_or_else(|| workspace().join(default));
    for (index, default, spiking) in [(0, "artifacts/snn-cascade.snn", true), (1, "artifacts/ann-cascade.snn", false)] {
        let file = path(index, default);
        if !spiking && !file.exists() {
            println!("{}: absent, no ANN figures", file.display());
            continue;
        }
        let deployed = Deployed::load(if spiking { "SNN" } else { "ANN" }, &file).map_err(|e| e.to_string())?;
        if deployed.spiking() != spiking {
            return Err(format!("{}: expected {} networks", file.display(), if spiking { "spiking" } else { "ReLU" }));
        }
        let cost = cascade_cost(&deployed, REPETITIONS).map_err(|e| e.to_string())?;
        println!(
            "{}: {} B artifact, estimator {} + controller {} hidden neurons ({} B of neuron state), {STEPS} steps",
            file.display(),
            cost.artifact_bytes,
            cost.hidden_neurons[0],
            cost.hidden_neurons[1],
            cost.state_bytes
        );
        report(&cost);
        if spiking {
            let rows = parity_rows(&deployed, STEPS).map_err(|e| e.to_string())?;
            let artifact = deployed.artifact().map_err(|e| e.to_string())?;
            let (Some(estimator), Some(controller)) = (artifact.estimator(), artifact.controller()) else {
                return Err(format!("{}: a cascade needs an estimator and a controller", file.display()));
            };
            let flight = Flight::new(&rows, controller.inputs(), controller.outputs())
                .ok_or_else(|| format!("{}: parity rows of the wrong width", file.display()))?;
            rate_sweep(estimator, controller, artifact.onboard(), &flight)?;
        }
    }
    Ok(())
}
