//! Host cost of the onboard runtimes: an exported cascade flown over its parity flight on
//! this machine, nanoseconds per control step for each runtime, mean activity per layer,
//! flash (artifact) and neuron-state bytes. The same measurement as the emulated-core
//! firmware (`firmware/qemu`), with the wall clock in place of the instruction counter; the
//! runtime benchmark and the pipeline's report both use it.

use std::time::Instant;

use snn_infer::artifact::NeuronKind;
use snn_infer::cascade::{Cascade, NetworkController, NetworkEstimator};
use snn_infer::fixed::{FixedDenseSnn, FixedEventSnn};
use snn_infer::profile::{CascadeProfile, Clock, Flight, LEADING, profile_cascade};
use snn_infer::runtime::{AnnStorage, AnnVecs, DenseAnn, DenseSnn, EventSnn, LifStorage, LifVecs, NetworkRuntime};

use crate::deployment::Deployed;
use crate::error::{Error, Result};

/// Parity steps flown per repetition, as in the firmware.
pub const STEPS: usize = 1000;

/// Wall-clock nanoseconds since a start.
pub struct Nanoseconds(pub Instant);

impl Clock for Nanoseconds {
    fn now(&mut self) -> u64 {
        self.0.elapsed().as_nanos() as u64
    }
}

/// One runtime over the flight.
#[derive(Debug, Clone, PartialEq)]
pub struct RuntimeCost {
    pub runtime: &'static str,
    /// Fastest repetition (the least disturbed by the rest of the machine).
    pub ns_per_step: u64,
    /// Mean activity per layer (spike rate, or share of active ReLU units), estimator's
    /// layers then the controller's, percent.
    pub activity_percent: Vec<f32>,
    pub max_error_scaled: f32,
}

/// An exported cascade's onboard footprint and per-step cost.
#[derive(Debug, Clone, PartialEq)]
pub struct CascadeCost {
    pub name: String,
    pub spiking: bool,
    pub artifact_bytes: usize,
    pub hidden_neurons: [usize; 2],
    /// Neuron state of both networks, bytes (the RAM that grows with the network).
    pub state_bytes: usize,
    pub runtimes: Vec<RuntimeCost>,
}

/// The first `steps` rows of an exported cascade's parity flight (the `.flight` file export
/// writes beside it), for [`Flight`].
pub fn parity_rows(deployed: &Deployed, steps: usize) -> Result<Vec<f32>> {
    let artifact = deployed.artifact()?;
    let controller = artifact.controller().ok_or_else(|| Error::file(&deployed.path, "no controller"))?;
    let path = crate::export::flight_path(&deployed.path);
    let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
    let stride = LEADING + controller.inputs() + controller.outputs();
    let rows = Flight::rows_from_le_bytes(&bytes, controller.inputs(), controller.outputs()).ok_or_else(|| {
        Error::file(&path, format!("not whole rows of {stride} values for this artifact's controller"))
    })?;
    Ok(rows[..rows.len().min(steps * stride)].to_vec())
}

fn fastest<E: NetworkRuntime, C: NetworkRuntime>(
    mut fresh: impl FnMut() -> Cascade<NetworkEstimator<E>, NetworkController<C>>,
    flight: &Flight<'_>,
    repetitions: usize,
) -> CascadeProfile {
    let mut clock = Nanoseconds(Instant::now());
    (0..repetitions.max(1))
        .map(|_| profile_cascade(&mut fresh(), flight, &mut clock))
        .min_by_key(|p| p.ticks_per_step)
        .expect("at least one repetition")
}

fn runtime_cost(runtime: &'static str, p: &CascadeProfile) -> RuntimeCost {
    RuntimeCost {
        runtime,
        ns_per_step: p.ticks_per_step,
        activity_percent: [&p.estimator, &p.controller]
            .iter()
            .flat_map(|r| r.per_mille[..r.layers].iter().map(|&m| m as f32 / 10.0))
            .collect(),
        max_error_scaled: p.max_error_scaled,
    }
}

/// Flies the cascade over its parity flight with each runtime of its kind (event-driven
/// and dense SNN, or dense ANN), `repetitions` times each.
pub fn cascade_cost(deployed: &Deployed, repetitions: usize) -> Result<CascadeCost> {
    let rows = parity_rows(deployed, STEPS)?;
    let artifact = deployed.artifact()?;
    let (Some(estimator), Some(controller)) = (artifact.estimator(), artifact.controller()) else {
        return Err(Error::file(&deployed.path, "a cascade needs an estimator and a controller"));
    };
    let flight = Flight::new(&rows, controller.inputs(), controller.outputs())
        .ok_or_else(|| Error::file(&deployed.path, "parity rows of the wrong width"))?;
    let onboard = artifact.onboard();
    let (ne, nc) = (estimator.hidden_neurons(), controller.hidden_neurons());
    macro_rules! cascade {
        ($runtime:ident, $storage:ident) => {
            || {
                let e = NetworkEstimator::new($runtime::new(estimator, $storage::new(ne)).unwrap(), onboard);
                let c = NetworkController::new($runtime::new(controller, $storage::new(nc)).unwrap(), onboard);
                Cascade::new(e.unwrap(), c.unwrap(), onboard)
            }
        };
    }
    // `Deployed::load` built these runtimes once, so the closures above cannot fail.
    let (runtimes, state_bytes) = match estimator.kind {
        NeuronKind::Spiking => (
            vec![
                runtime_cost("event-driven SNN", &fastest(cascade!(EventSnn, LifVecs), &flight, repetitions)),
                runtime_cost("dense SNN", &fastest(cascade!(DenseSnn, LifVecs), &flight, repetitions)),
            ],
            LifVecs::<f32>::new(ne).state_bytes() + LifVecs::<f32>::new(nc).state_bytes(),
        ),
        NeuronKind::FixedSpiking => (
            vec![
                runtime_cost(
                    "fixed event-driven SNN",
                    &fastest(cascade!(FixedEventSnn, LifVecs), &flight, repetitions),
                ),
                runtime_cost("fixed dense SNN", &fastest(cascade!(FixedDenseSnn, LifVecs), &flight, repetitions)),
            ],
            LifVecs::<i32>::new(ne).state_bytes() + LifVecs::<i32>::new(nc).state_bytes(),
        ),
        NeuronKind::Relu => (
            vec![runtime_cost("dense ANN", &fastest(cascade!(DenseAnn, AnnVecs), &flight, repetitions))],
            AnnVecs::new(ne).state_bytes() + AnnVecs::new(nc).state_bytes(),
        ),
    };
    let spiking = estimator.kind.is_spiking();
    Ok(CascadeCost {
        name: deployed.name.clone(),
        spiking,
        artifact_bytes: deployed.bytes,
        hidden_neurons: [ne, nc],
        state_bytes,
        runtimes,
    })
}
