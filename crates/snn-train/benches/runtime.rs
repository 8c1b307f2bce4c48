//! Host cost of the onboard runtimes: the exported cascades flown over their parity flights
//! on this machine, ns per control step for each runtime, mean spike rate per layer, and
//! the event-driven cost at spike rates of 0, 5, 10 and 20% (no input, then each network's
//! thresholds scaled — its weights divided — to bring it there). The same measurement as the Cortex-M7 firmware
//! (`firmware/qemu-m7`), with the wall clock in place of SysTick.
//!
//! `cargo bench -p snn-train --bench runtime [SNN_ARTIFACT [ANN_ARTIFACT]]`; defaults
//! `artifacts/snn-cascade.snn` and `artifacts/ann-cascade.snn` (skipped when absent), the
//! robot's CPG and servos from `configs/stack.toml`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use snn_infer::artifact::{Artifact, Network, NeuronKind};
use snn_infer::cascade::{Cascade, NetworkController, NetworkEstimator};
use snn_infer::profile::{
    CascadeProfile, Clock, Feed, Flight, NetworkProfile, flight_rows, profile_cascade, profile_network,
    threshold_factor_for_rate,
};
use snn_infer::runtime::{AnnVecs, DenseAnn, DenseSnn, EventSnn, LifVecs, NetworkRuntime};
use snn_infer::stack::StackConfig;

/// Parity steps flown per repetition, as in the firmware.
const STEPS: usize = 1000;
/// Repetitions; the fastest is reported (the least disturbed by the rest of the machine).
const REPETITIONS: usize = 20;

struct Nanoseconds(Instant);

impl Clock for Nanoseconds {
    fn now(&mut self) -> u64 {
        self.0.elapsed().as_nanos() as u64
    }
}

fn workspace() -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    root.canonicalize().unwrap_or(root)
}

struct Loaded {
    words: Vec<u32>,
    rows: Vec<f32>,
    bytes: usize,
}

fn load(path: &Path) -> Result<Loaded, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let words: Vec<u32> = bytes.chunks(4).map(|c| u32::from_le_bytes(c.try_into().unwrap_or([0; 4]))).collect();
    let artifact = Artifact::parse(bytemuck::cast_slice(&words)).map_err(|e| format!("{}: {e}", path.display()))?;
    let controller = artifact.controller().ok_or_else(|| format!("{}: no controller", path.display()))?;
    let parity = path.with_extension("parity.csv");
    let text = std::fs::read_to_string(&parity).map_err(|e| format!("{}: {e}", parity.display()))?;
    let rows = flight_rows(&text, controller.inputs(), controller.outputs(), STEPS)
        .map_err(|e| format!("{}: {e}", parity.display()))?;
    Ok(Loaded { words, rows, bytes: bytes.len() })
}

/// The fastest of [`REPETITIONS`] flights, each from a fresh cascade.
fn fastest<E: NetworkRuntime, C: NetworkRuntime>(
    mut fresh: impl FnMut() -> Cascade<NetworkEstimator<'static, E>, NetworkController<'static, C>>,
    flight: &Flight<'_>,
) -> CascadeProfile {
    let mut clock = Nanoseconds(Instant::now());
    (0..REPETITIONS)
        .map(|_| profile_cascade(&mut fresh(), flight, &mut clock))
        .min_by_key(|p| p.ticks_per_step)
        .expect("at least one repetition")
}

/// `activity`: what a layer's activity counts ("spike rates", or "active units" for ReLU).
fn report(name: &str, activity: &str, p: &CascadeProfile) {
    let rates: Vec<String> = [&p.estimator, &p.controller]
        .iter()
        .flat_map(|r| r.per_mille[..r.layers].iter().map(|&m| format!("{:.1}%", m as f32 / 10.0)))
        .collect();
    println!(
        "{name:<18} {:>7} ns/step  {activity} {}  max |error| {:.1e} (scaled)",
        p.ticks_per_step,
        rates.join(" "),
        p.max_error_scaled
    );
}

/// Parses a one-network artifact kept alive for the rest of the run.
fn leaked_network(bytes: Vec<u8>) -> Result<Network<'static>, String> {
    let words: &'static [u32] =
        Box::leak(bytes.chunks(4).map(|c| u32::from_le_bytes(c.try_into().unwrap_or([0; 4]))).collect());
    let artifact = Artifact::parse(bytemuck::cast_slice(words)).map_err(|e| e.to_string())?;
    artifact.estimator().ok_or_else(|| "rescaled artifact without a network".to_string())
}

/// The fastest of a few runs of `network` alone over its recorded inputs.
fn fastest_network(network: Network<'static>, flight: &Flight<'_>, feed: Feed, input_gain: f32) -> NetworkProfile {
    let mut clock = Nanoseconds(Instant::now());
    let mut runtime = EventSnn::new(network, LifVecs::new(network.hidden_neurons())).expect("sizes from the artifact");
    (0..REPETITIONS)
        .map(|_| profile_network(&mut runtime, &network, flight, feed, input_gain, flight.steps(), &mut clock))
        .min_by_key(|p| p.ticks_per_step)
        .expect("at least one repetition")
}

fn rate_sweep(estimator: Network<'static>, controller: Network<'static>, flight: &Flight<'_>) -> Result<(), String> {
    println!("event-driven SNN across spike rates (thresholds scaled, i.e. weights divided, to reach each rate):");
    for target in [0u32, 50, 100, 200] {
        let mut parts = Vec::new();
        for (network, feed) in [(estimator, Feed::Estimator), (controller, Feed::Controller)] {
            let profile = if target == 0 {
                (fastest_network(network, flight, feed, 0.0), 0.0)
            } else {
                let (factor, bytes) = threshold_factor_for_rate(&network, flight, feed, target, flight.steps())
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
    let stack: StackConfig =
        datagen::config::load(&workspace().join("configs/stack.toml"), &[]).map_err(|e| e.to_string())?;
    let dt = stack.sample_period_s();
    for (index, default, kind) in
        [(0, "artifacts/snn-cascade.snn", NeuronKind::Spiking), (1, "artifacts/ann-cascade.snn", NeuronKind::Relu)]
    {
        let file = path(index, default);
        if kind == NeuronKind::Relu && !file.exists() {
            println!("{}: absent, no ANN figures", file.display());
            continue;
        }
        // The networks borrow the artifact for the rest of the run, as firmware borrows flash.
        let loaded: &'static Loaded = Box::leak(Box::new(load(&file)?));
        let artifact = Artifact::parse(bytemuck::cast_slice(&loaded.words)).map_err(|e| e.to_string())?;
        let (Some(estimator), Some(controller)) = (artifact.estimator(), artifact.controller()) else {
            return Err(format!("{}: a cascade needs an estimator and a controller", file.display()));
        };
        if estimator.kind != kind || controller.kind != kind {
            return Err(format!("{}: expected {kind:?} networks", file.display()));
        }
        let flight = Flight::new(&loaded.rows, controller.inputs(), controller.outputs())
            .ok_or_else(|| format!("{}: parity rows of the wrong width", file.display()))?;
        println!(
            "{}: {} B artifact, estimator {} + controller {} hidden neurons, {} steps",
            file.display(),
            loaded.bytes,
            estimator.hidden_neurons(),
            controller.hidden_neurons(),
            flight.steps()
        );
        let (ne, nc) = (estimator.hidden_neurons(), controller.hidden_neurons());
        macro_rules! cascade {
            ($runtime:ident, $storage:ident) => {
                || {
                    let e = NetworkEstimator::new(estimator, $runtime::new(estimator, $storage::new(ne)).unwrap(), dt);
                    let c = NetworkController::new(controller, $runtime::new(controller, $storage::new(nc)).unwrap());
                    Cascade::new(e.unwrap(), c.unwrap(), stack.cpg(), stack.servos)
                }
            };
        }
        match kind {
            NeuronKind::Spiking => {
                report("event-driven SNN", "spike rates", &fastest(cascade!(EventSnn, LifVecs), &flight));
                report("dense SNN", "spike rates", &fastest(cascade!(DenseSnn, LifVecs), &flight));
                rate_sweep(estimator, controller, &flight)?;
            }
            NeuronKind::Relu => report("dense ANN", "active units", &fastest(cascade!(DenseAnn, AnnVecs), &flight)),
        }
    }
    Ok(())
}
