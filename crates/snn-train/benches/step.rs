//! Training-step cost: forward + backward + gradient clipping + Adam, on simulated flight
//! windows (configs/datagen.toml), for the paper's networks and a few variations.
//! `cargo bench -p snn-train --bench step` prints one line per configuration
//! (`-- FILTER`: only those whose "name T=steps" contains FILTER).

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Tensor, TensorData};
use datagen::dataset::{DatasetConfig, FlightEntry, Group, Split, generate_flight};
use snn_train::config::BackendKind;
use snn_train::contraction::ContractionConfig;
use snn_train::dataset::{Channel, DataConfig};
use snn_train::loss::{LossConfig, SparsityConfig};
use snn_train::model::{NetworkConfig, NeuronKind};
use snn_train::train::{batch_loss, batch_tensors};

/// Counts live heap bytes and their high-water mark, to report each step's peak memory.
struct Counting;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let pointer = unsafe { System.alloc(layout) };
        if !pointer.is_null() {
            let live = LIVE.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(live, Ordering::Relaxed);
        }
        pointer
    }

    unsafe fn dealloc(&self, pointer: *mut u8, layout: Layout) {
        unsafe { System.dealloc(pointer, layout) };
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

struct Case {
    name: String,
    neuron: NeuronKind,
    hidden: Vec<usize>,
    recurrent: Vec<bool>,
    data: DataConfig,
    steps: usize,
    backend: BackendKind,
    /// Initial threshold: higher ones give the sparse rates a regularised network trains to.
    threshold: f32,
    /// The spike-rate regulariser in the loss (the sparse networks train with one).
    sparsity: SparsityConfig,
    /// Input noise, and the consistency term's second copy of the batch.
    contraction: Option<ContractionConfig>,
}

fn data(inputs: &[&str], targets: &[&str], input_scale: &[f32], target_scale: &[f32]) -> DataConfig {
    DataConfig {
        dataset: "unused".into(),
        extra_datasets: Vec::new(),
        inputs: inputs.iter().map(|s| s.to_string()).collect(),
        targets: targets.iter().map(|s| s.to_string()).collect(),
        input_scale: input_scale.to_vec(),
        target_scale: target_scale.to_vec(),
        window_steps: 0,
        stride_steps: 1,
    }
}

fn main() {
    snn_train::keep_large_allocations();
    const BATCH: usize = 32;
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let config = DatasetConfig::load(&repo.join("configs/datagen.toml")).expect("default dataset config");
    let flights: Vec<_> = (0..BATCH as u64)
        .map(|seed| {
            let entry = FlightEntry {
                file: String::new(),
                group: Group::Synthetic,
                scenario: config.dataset.scenarios[seed as usize % config.dataset.scenarios.len()].name.clone(),
                split: Split::Train,
                duration_s: 30.0,
                frequency_hz: [3.25; 2],
                seed: seed + 1000,
                recorded: None,
            };
            generate_flight(&config, &entry)
        })
        .collect();
    let imu = ["gyro_x_dps", "gyro_y_dps", "gyro_z_dps", "acc_x_g", "acc_y_g", "acc_z_g"];
    let estimator = data(
        &imu,
        &["roll_deg", "pitch_deg", "yaw_rate_target_dps"],
        &[0.002, 0.002, 0.002, 0.5, 0.5, 0.5],
        &[0.0333, 0.0333, 0.01],
    );
    let controller = data(
        &["ref_pitch_deg", "roll_deg", "pitch_deg", "gyro_x_dps", "gyro_y_dps", "gyro_z_dps"],
        &["offset_pitch_deg"],
        &[0.0333, 0.0333, 0.0333, 0.002, 0.002, 0.002],
        &[0.1],
    );
    let mut cases = Vec::new();
    let estimator_case = |name: &str, neuron, hidden: usize, steps, backend| Case {
        name: name.to_owned(),
        neuron,
        hidden: vec![hidden, hidden],
        recurrent: vec![false, true],
        data: estimator.clone(),
        steps,
        backend,
        threshold: 1.0,
        sparsity: SparsityConfig::default(),
        contraction: None,
    };
    for steps in [500, 1000, 2500] {
        cases.push(estimator_case("SNN estimator 6→150→150r→3", NeuronKind::Spiking, 150, steps, BackendKind::Flex));
    }
    // The sparse rates of the regularised networks (≈ 10–12%, ≈ 5%), reached by raising the
    // thresholds: where the event-driven products take over from the dense ones (≤ 12%).
    for (threshold, rates) in [(3.5, "≈ 9%"), (5.0, "≈ 2–6%")] {
        let mut case = estimator_case(
            &format!("SNN estimator, {rates} spikes"),
            NeuronKind::Spiking,
            150,
            2500,
            BackendKind::Flex,
        );
        case.threshold = threshold;
        cases.push(case);
    }
    // As `est.toml` trains it: ≈ 9% spikes, the loss penalising the excess over 10%.
    let mut case =
        estimator_case("SNN est., ≈ 9%, est.toml sparsity", NeuronKind::Spiking, 150, 2500, BackendKind::Flex);
    case.threshold = 3.5;
    case.sparsity = SparsityConfig { l1_weight: Vec::new(), target_rate: vec![0.10], excess_weight: vec![2.0] };
    cases.push(case);
    // The quick start's windows with `[contraction]`: input noise alone (one forward), and
    // the consistency term (the clean and the perturbed copy in one forward of twice the batch).
    for (name, consistency_weight) in [("SNN est., input noise", 0.0), ("SNN est., noise + consistency", 1.0)] {
        let mut case = estimator_case(name, NeuronKind::Spiking, 150, 1000, BackendKind::Flex);
        case.contraction = Some(ContractionConfig { noise_lsb: [0.5, 4.0], consistency_weight });
        cases.push(case);
    }
    cases.push(estimator_case("SNN estimator (ndarray backend)", NeuronKind::Spiking, 150, 2500, BackendKind::Ndarray));
    cases.push(estimator_case("ANN estimator 6→150→150r→3", NeuronKind::Relu, 150, 2500, BackendKind::Flex));
    for hidden in [64, 256] {
        cases.push(estimator_case(
            &format!("SNN estimator 6→{hidden}→{hidden}r→3"),
            NeuronKind::Spiking,
            hidden,
            2500,
            BackendKind::Flex,
        ));
    }
    for (name, neuron) in
        [("SNN pitch controller 6→130r→1", NeuronKind::Spiking), ("ANN pitch controller 6→130r→1", NeuronKind::Relu)]
    {
        cases.push(Case {
            name: name.to_owned(),
            neuron,
            hidden: vec![130],
            recurrent: vec![true],
            data: controller.clone(),
            steps: 2500,
            backend: BackendKind::Flex,
            threshold: 1.0,
            sparsity: SparsityConfig::default(),
            contraction: None,
        });
    }

    println!(
        "{:<34} {:>5} {:>5} {:>10} {:>10} {:>12} {:>14}",
        "network", "B", "T", "step s", "min s", "peak heap MiB", "spike rates"
    );
    // `cargo bench -p snn-train --bench step -- FILTER` runs the cases whose "name T=steps"
    // contains FILTER (for profiling one case).
    let filter = std::env::args().skip(1).find(|a| !a.starts_with("--")).unwrap_or_default();
    for case in cases.into_iter().filter(|c| format!("{} T={}", c.name, c.steps).contains(&filter)) {
        let inputs: Vec<Channel> = case.data.inputs.iter().map(|n| Channel::from_name(n).unwrap()).collect();
        let targets: Vec<Channel> = case.data.targets.iter().map(|n| Channel::from_name(n).unwrap()).collect();
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for (i, flight) in flights.iter().enumerate() {
            let sequence = case
                .data
                .sequence(flight, &format!("{i}"), &inputs, &targets, &config.stack.onboard())
                .expect("simulated flights have every channel");
            let start = 300;
            x.extend_from_slice(&sequence.inputs[start * inputs.len()..(start + case.steps) * inputs.len()]);
            y.extend_from_slice(&sequence.targets[start * targets.len()..(start + case.steps) * targets.len()]);
        }
        let batch = snn_train::dataset::Batch { inputs: x, targets: y, batch: BATCH, steps: case.steps };
        let device = case.backend.device(true);
        let network = NetworkConfig {
            neuron: case.neuron,
            hidden: case.hidden.clone(),
            recurrent: case.recurrent.clone(),
            surrogate_slope: 30.0,
            leak_init: [2.0, 0.5],
            threshold_init: case.threshold,
        };
        let mut model = network.init(inputs.len(), targets.len(), 1, &device);
        let mut optim = AdamConfig::new().init();
        let loss =
            LossConfig { warmup_steps: 100, huber_delta: 1.0, pearson_weight: 0.0, integral: None, windows: None };
        let before = LIVE.load(Ordering::Relaxed);
        PEAK.store(before, Ordering::Relaxed);
        let mut times = Vec::new();
        let mut rates = Vec::new();
        for repetition in 0..4 {
            let (xt, yt) = batch_tensors(&batch, inputs.len(), targets.len(), &device);
            let started = Instant::now();
            let noise = case.contraction.as_ref().map(|contraction| {
                let lsb = snn_train::contraction::scaled_lsb(&case.data);
                let noise = contraction.noise(&lsb, BATCH, case.steps, 1, 0, repetition);
                (
                    contraction,
                    Tensor::<3>::from_data(TensorData::new(noise, [BATCH, case.steps, inputs.len()]), &device),
                )
            });
            let (value, forward) = batch_loss(&model, xt, yt, None, &loss, &case.sparsity, noise);
            let grads = GradientsParams::from_grads(value.backward(), &model);
            model = optim.step(1e-4, model, grads);
            let elapsed = started.elapsed().as_secs_f64();
            if repetition > 0 {
                times.push(elapsed);
            }
            rates = forward.hidden.into_iter().map(|h: Tensor<3>| h.mean().into_scalar::<f32>()).collect();
        }
        times.sort_by(f64::total_cmp);
        let rates = if case.neuron == NeuronKind::Spiking {
            rates.iter().map(|r| format!("{:.1}%", 100.0 * r)).collect::<Vec<_>>().join(" / ")
        } else {
            "—".to_owned()
        };
        println!(
            "{:<34} {:>5} {:>5} {:>10.3} {:>10.3} {:>14.0} {:>14}",
            case.name,
            BATCH,
            case.steps,
            times[times.len() / 2],
            times[0],
            (PEAK.load(Ordering::Relaxed) - before) as f64 / (1024.0 * 1024.0),
            rates
        );
    }
}
