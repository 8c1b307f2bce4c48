//! Export: trained networks → artifact; the artifact's weights round-trip bit-exactly, and
//! every runtime replays the parity vector within tolerance with identical spike counts.

use std::path::{Path, PathBuf};

use snn_infer::artifact::{ArtifactBuf, MAX_IO};
use snn_infer::runtime::{DenseSnn, EventSnn, LifStorage, LifVecs, NetworkRuntime};
use snn_train::config::{Resolved, TrainConfig};
use snn_train::export::{ExportOptions, PARITY_STEPS, export, flight_path};
use snn_train::kernel::{Dims, InputKind, LifParams, lif_forward};
use snn_train::model::{HiddenLayer, Network};
use snn_train::train::{Progress, Which, load_weights, train};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

struct Quiet;
impl Progress for Quiet {
    fn epoch(&self, _: usize, _: usize, _: usize) {}
    fn batch(&self, _: usize, _: f64) {}
    fn epoch_done(&self, _: &snn_train::train::EpochMetrics, _: bool) {}
    fn note(&self, _: &str) {}
}

/// A small dataset of 30 s flights (long enough for a parity vector), once per test binary.
fn dataset() -> PathBuf {
    static ONCE: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    ONCE.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("snn-export-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let config = dir.join("data.toml");
        let base = repo().join("configs/datagen-quick.toml");
        let text = format!(
            "extends = {:?}\nflight_duration_s = 30.0\ndemonstration_minutes = 1.0\nsynthetic_minutes = 2.0\n",
            base.to_string_lossy()
        );
        std::fs::write(&config, text).unwrap();
        let resolved = datagen::dataset::DatasetConfig::load(&config).unwrap();
        datagen::dataset::generate(&config, &resolved, &dir.join("data"), &|_, _| {}).unwrap();
        dir.join("data")
    })
    .clone()
}

/// Trains one epoch of a quick config on the 30 s dataset.
fn trained(config: &str, name: &str) -> Resolved {
    let dir = std::env::temp_dir().join(format!("snn-export-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("train.toml");
    let text = format!(
        "extends = {:?}\nout = {:?}\nepochs = 1\n[data]\ndataset = {:?}\n",
        repo().join("configs").join(config).to_string_lossy(),
        dir.join("run").to_string_lossy(),
        dataset().to_string_lossy()
    );
    std::fs::write(&path, text).unwrap();
    let resolved = TrainConfig::load(&path, &[]).unwrap();
    train(&resolved, false, &Quiet).unwrap();
    resolved
}

fn stack() -> snn_infer::stack::StackConfig {
    datagen::config::load(&repo().join("configs/stack.toml"), &[]).unwrap()
}

/// The cascade of `estimator` and `controller` exported to `out`.
fn export_cascade(
    estimator: &Resolved,
    controller: &Resolved,
    out: &Path,
    options: ExportOptions,
) -> snn_train::error::Result<snn_train::export::ExportReport> {
    export(estimator, Some(controller), Which::Best, out, &stack(), options)
}

fn check(estimator: &Resolved, controller: &Resolved, out: &Path, spiking: bool) {
    let report = export_cascade(estimator, controller, out, ExportOptions::default()).unwrap();
    for r in &report.results {
        assert!(
            r.passes(),
            "{} {}: max error {:e}, {:?} spike-count mismatches",
            r.runtime,
            r.network,
            r.max_error_scaled,
            r.spike_mismatch_steps
        );
        assert!(r.steps >= PARITY_STEPS);
        // Spike counts are compared on every row of a spiking cascade, the end to end one
        // included; an ANN has none to compare.
        assert_eq!(r.spike_mismatch_steps.is_some(), spiking, "{} {}", r.runtime, r.network);
    }
    assert_eq!(report.results.iter().filter(|r| r.runtime == "onboard cascade").count(), 1);

    // Weights round-trip bit-exactly: the artifact's input weights are the model's, by source.
    let buffer = ArtifactBuf::new(&std::fs::read(out).unwrap());
    let artifact = buffer.parse().unwrap();
    // The artifact carries the stack's onboard configuration.
    assert_eq!(*artifact.onboard(), stack().onboard());
    let model = load_weights(
        &snn_train::train::checkpoint_path(&estimator.run_dir, Which::Best),
        estimator,
        &estimator.config.backend.device(false),
    )
    .unwrap();
    let (name, weights) = &model.parameters()[0];
    assert!(name.ends_with("input_weight"), "{name}");
    let layer = artifact.estimator().unwrap().layers()[0];
    let (n, fan_in) = (layer.neurons, layer.fan_in);
    for k in 0..n {
        for j in 0..fan_in {
            assert_eq!(layer.input_by_source[j * n + k].to_bits(), weights[k * fan_in + j].to_bits());
        }
    }
    // The parity vector: a header and one row per step, spiking activity recorded.
    let parity = std::fs::read_to_string(&report.parity).unwrap();
    assert!(parity.lines().next().unwrap().starts_with("step,ref_pitch_deg,ref_yaw_deg,est_in_gyro_x_dps"));
    assert_eq!(parity.lines().count(), report.results[0].steps + 1);
    // The parity flight: the same steps as rows for firmware.
    let controller_network = artifact.controller().unwrap();
    let stride = 8 + controller_network.inputs() + controller_network.outputs();
    let flight = std::fs::read(flight_path(out)).unwrap();
    assert_eq!(flight.len(), 4 * stride * report.results[0].steps);
    if spiking {
        let controller_model = load_weights(
            &snn_train::train::checkpoint_path(&controller.run_dir, Which::Best),
            controller,
            &controller.config.backend.device(false),
        )
        .unwrap();
        states_match_the_training_kernel(&model, artifact.estimator().unwrap());
        states_match_the_training_kernel(&controller_model, controller_network);
    }
}

fn host<const D: usize>(t: burn::tensor::Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap()
}

/// After every step, both SNN runtimes hold the very current and voltage the training
/// kernel computes, bit for bit, on every neuron — so no spike of a voltage one rounding
/// from threshold can fall differently onboard.
fn states_match_the_training_kernel(model: &Network, network: snn_infer::artifact::Network<'_>) {
    let (steps, inputs) = (3000, network.inputs());
    // Wingbeat-rate sines and slow swings on every input, of the size of their scale.
    let physical: Vec<f32> = (0..steps * inputs)
        .map(|k| {
            let (t, c) = ((k / inputs) as f32 * 0.01, (k % inputs) as f32);
            let size = 1.0 / network.input_scale[k % inputs];
            size * (0.8 * (std::f32::consts::TAU * (11.0 + c) * t).sin() + 0.6 * (0.7 * t + c).sin())
        })
        .collect();
    let mut layer_input: Vec<f32> =
        physical.iter().enumerate().map(|(k, x)| x * network.input_scale[k % inputs]).collect();
    let mut input_kind = InputKind::Dense;
    let mut kernel = Vec::new(); // per layer: (trace, current leak, neurons)
    for layer in &model.layers {
        let HiddenLayer::Spiking(layer) = layer else { panic!("a spiking network") };
        let [neurons, fan_in] = layer.input_weight.val().dims();
        let (a_i, a_v, theta) = layer.constants();
        let (weight, a_i, a_v, theta) = (host(layer.input_weight.val()), host(a_i), host(a_v), host(theta));
        let recurrent = layer.recurrent_weight.as_ref().map(|r| host(r.val()));
        let params = LifParams {
            input_weight: &weight,
            input_kind,
            current_leak: &a_i,
            voltage_leak: &a_v,
            threshold: &theta,
            recurrent: recurrent.as_deref(),
            surrogate_slope: model.surrogate_slope,
        };
        let trace = lif_forward(Dims { batch: 1, steps, inputs: fan_in, neurons }, &layer_input, &params);
        layer_input = trace.spikes.clone();
        input_kind = InputKind::Spikes;
        kernel.push((trace, a_i, neurons));
    }
    let hidden = network.hidden_neurons();
    let mut dense = DenseSnn::new(network, LifVecs::new(hidden)).unwrap();
    let mut event = EventSnn::new(network, LifVecs::new(hidden)).unwrap();
    let (mut output, mut spikes) = ([0.0_f32; MAX_IO], 0);
    for t in 0..steps {
        let mut x = [0.0_f32; MAX_IO];
        x[..inputs].copy_from_slice(&physical[t * inputs..(t + 1) * inputs]);
        dense.step(&x, &mut output);
        event.step(&x, &mut output);
        for (name, (current, voltage)) in
            [("dense", dense.storage().state()), ("event-driven", event.storage().state())]
        {
            let mut base = 0;
            for (l, (trace, a_i, n)) in kernel.iter().enumerate() {
                for k in 0..*n {
                    let at = t * n + k;
                    let spiked = trace.spikes[at] > 0.0;
                    spikes += usize::from(spiked);
                    // The runtime keeps the current leaked and the voltage reset.
                    let want_current = a_i[k] * trace.current[at];
                    let want_voltage = if spiked { 0.0 } else { trace.voltage[at] };
                    assert_eq!(
                        (current[base + k].to_bits(), voltage[base + k].to_bits()),
                        (want_current.to_bits(), want_voltage.to_bits()),
                        "{name} runtime, step {t}, layer {l}, neuron {k}"
                    );
                }
                base += n;
            }
        }
    }
    assert!(spikes > steps, "the check needs a network that spikes ({spikes} spikes)");
}

#[test]
fn spiking_cascade_exports_and_every_runtime_matches() {
    let estimator = trained("est-quick.toml", "est");
    let controller = trained("ctrl-pitch-quick.toml", "ctrl");
    let out = std::env::temp_dir().join(format!("snn-export-test-{}/spiking.snn", std::process::id()));
    check(&estimator, &controller, &out, true);
}

#[test]
fn ann_cascade_exports_and_matches() {
    let estimator = trained("ann-est-quick.toml", "ann-est");
    let controller = trained("ann-ctrl-pitch-quick.toml", "ann-ctrl");
    let out = std::env::temp_dir().join(format!("snn-export-test-{}/ann.snn", std::process::id()));
    check(&estimator, &controller, &out, false);
    // The ANN runtime is f32 only: quantising it is refused, naming the config, and the
    // checked f32 artifact already there stays.
    let quantized = out.with_file_name("ann-int16.snn");
    let error = export_cascade(
        &estimator,
        &controller,
        &quantized,
        ExportOptions { quantize: Some(snn_train::quantize::Width::Int16), ..ExportOptions::default() },
    )
    .unwrap_err()
    .to_string();
    assert!(error.contains("cannot be quantised to int16: network: only spiking networks are quantised"), "{error}");
    assert!(error.contains(&estimator.path.display().to_string()), "{error}");
    assert!(!quantized.exists() && out.exists());
}

#[test]
fn a_channel_without_an_onboard_source_is_refused() {
    let estimator = trained("est-quick.toml", "est-truth");
    let mut config = estimator.clone();
    config.config.data.targets[0] = "true_roll_deg".to_owned();
    let out = std::env::temp_dir().join(format!("snn-export-test-{}/bad.snn", std::process::id()));
    let error = export(&config, None, Which::Best, &out, &stack(), ExportOptions::default()).unwrap_err().to_string();
    assert!(error.contains("key `data.targets[0]`: \"true_roll_deg\" cannot be wired onboard"), "{error}");
    assert!(!out.exists());
}

#[test]
fn a_controller_input_the_cascade_does_not_produce_is_refused() {
    let estimator = trained("est-quick.toml", "est-unfed");
    let controller = trained("ctrl-pitch-quick.toml", "ctrl-unfed");
    for (index, channel) in [(1, "yaw_rate_target_dps"), (2, "offset_pitch_deg"), (0, "pwm_left_us")] {
        let mut config = controller.clone();
        config.config.data.inputs[index] = channel.to_owned();
        let out = std::env::temp_dir().join(format!("snn-export-test-{}/unfed.snn", std::process::id()));
        let error = export(&estimator, Some(&config), Which::Best, &out, &stack(), ExportOptions::default())
            .unwrap_err()
            .to_string();
        let expected = format!("key `data.inputs[{index}]`: \"{channel}\" is not produced by the onboard cascade");
        assert!(error.contains(&expected), "{error}");
        assert!(!out.exists());
    }
}

#[test]
fn a_failed_parity_check_writes_nothing_and_removes_a_stale_artifact() {
    let estimator = trained("est-quick.toml", "est-stale");
    let controller = trained("ctrl-pitch-quick.toml", "ctrl-stale");
    let out = std::env::temp_dir().join(format!("snn-export-test-{}/stale.snn", std::process::id()));
    let good = export_cascade(&estimator, &controller, &out, ExportOptions::default()).unwrap();
    assert!(good.passes() && out.exists() && good.parity.exists() && flight_path(&out).exists());
    // A parity flight with one gyro reading beyond full scale: the trained model takes it,
    // the onboard cascade's guard holds the last good sample instead, so they disagree.
    let manifest = datagen::dataset::Manifest::load(&dataset()).unwrap();
    let entry = manifest.flights.iter().find(|f| f.split == datagen::dataset::Split::Test).unwrap();
    let mut log = datagen::log::FlightLog::read(&dataset().join(&entry.file)).unwrap();
    let mut gyro = log.get(datagen::log::Column::GyroY).unwrap().to_vec();
    gyro[1000] = 1e6;
    log.set(datagen::log::Column::GyroY, gyro);
    let corrupted = out.with_file_name("corrupted-flight.csv");
    log.write(&corrupted).unwrap();
    let report = export_cascade(
        &estimator,
        &controller,
        &out,
        ExportOptions { flight: Some(&corrupted), ..ExportOptions::default() },
    )
    .unwrap();
    let cascade = report.results.iter().find(|r| r.runtime == "onboard cascade").unwrap();
    assert!(!cascade.passes(), "{cascade:?}");
    assert!(!report.passes());
    assert!(!out.exists() && !report.parity.exists() && !flight_path(&out).exists());
}

#[test]
fn quantised_cascades_follow_the_trained_one_and_their_flight_is_what_the_fixed_cascade_computes() {
    use snn_infer::artifact::NeuronKind;
    use snn_train::quantize::Width;
    let estimator = trained("est-quick.toml", "est-fixed");
    let controller = trained("ctrl-pitch-quick.toml", "ctrl-fixed");
    let dir = std::env::temp_dir().join(format!("snn-export-test-{}", std::process::id()));
    let f32_report = export_cascade(&estimator, &controller, &dir.join("f32.snn"), ExportOptions::default()).unwrap();
    for width in [Width::Int16, Width::Int8] {
        let out = dir.join(format!("{}.snn", width.name()));
        let report = export_cascade(
            &estimator,
            &controller,
            &out,
            ExportOptions { quantize: Some(width), ..ExportOptions::default() },
        )
        .unwrap();
        // The f32 export is checked first, exactly; then the fixed-point runtimes, closely.
        let (exact, close): (Vec<_>, Vec<_>) = report.results.iter().partition(|r| r.quantized.is_none());
        assert_eq!(exact.len(), 5);
        assert!(exact.iter().all(|r| r.passes()), "{exact:?}");
        let names: Vec<(&str, &str)> = close.iter().map(|r| (r.runtime, r.network)).collect();
        assert_eq!(
            names,
            [
                ("fixed dense SNN", "estimator"),
                ("fixed event-driven SNN", "estimator"),
                ("fixed dense SNN", "controller"),
                ("fixed event-driven SNN", "controller"),
                ("onboard cascade", "end to end"),
            ]
        );
        // Dense and event-driven fixed-point runtimes agree bit for bit.
        assert_eq!(close[0].quantized, close[1].quantized);
        assert_eq!(close[2].quantized, close[3].quantized);
        assert_eq!(report.f32_artifact_bytes, f32_report.artifact_bytes);
        // The networks are checked one step at a time from the trained state; the cascade
        // end to end free-running only (reported).
        let one_step = close[1].quantized.unwrap().one_step.unwrap();
        assert!(close[4].quantized.unwrap().one_step.is_none() && close[4].passes());
        if width == Width::Int16 {
            assert!(report.passes(), "{close:?}");
            assert!(one_step.spike_agreement >= 0.99 && one_step.rms_error <= 0.5, "{one_step:?}");
        }
        if !report.passes() {
            assert!(!out.exists() && !flight_path(&out).exists());
            continue;
        }
        // i16 weights take half the f32 bytes, i8 a quarter, plus what does not shrink (the
        // onboard section, scales, leaks, thresholds: much of these small test networks).
        let ratio = report.artifact_bytes as f64 / report.f32_artifact_bytes as f64;
        let expected = if width == Width::Int16 { 0.5 } else { 0.25 };
        assert!(ratio > expected && ratio < expected + 0.1, "{width:?}: {ratio}");
        let deployed = snn_train::deployment::Deployed::load("fixed", &out).unwrap();
        let artifact = deployed.artifact().unwrap();
        assert_eq!(artifact.estimator().unwrap().kind, NeuronKind::FixedSpiking);
        assert_eq!(artifact.controller().unwrap().kind, NeuronKind::FixedSpiking);
        // The parity flight's outputs are the host's fixed-point cascade's, which a target
        // must reproduce exactly: both fixed runtimes fly it with no difference.
        let cost = snn_train::lab::onboard::cascade_cost(&deployed, 1).unwrap();
        assert_eq!(cost.runtimes.len(), 2);
        for runtime in &cost.runtimes {
            assert_eq!(runtime.max_error_scaled, 0.0, "{}", runtime.runtime);
        }
    }
}

#[test]
fn a_pruned_export_is_exact_against_the_pruned_networks_and_refuses_to_empty_a_layer() {
    use snn_train::export::PruneAt;
    let estimator = trained("est-quick.toml", "est-pruned");
    let controller = trained("ctrl-pitch-quick.toml", "ctrl-pruned");
    let dir = std::env::temp_dir().join(format!("snn-export-test-{}", std::process::id()));
    let set_in = (Path::new("pipeline.toml"), "export.prune_threshold");
    let pruned = |threshold: f32, quantize, name: &str| {
        let options =
            ExportOptions { prune: Some(PruneAt { threshold, set_in }), quantize, ..ExportOptions::default() };
        export_cascade(&estimator, &controller, &dir.join(name), options)
    };
    let unpruned =
        export_cascade(&estimator, &controller, &dir.join("unpruned.snn"), ExportOptions::default()).unwrap();
    let report = pruned(0.01, None, "pruned.snn").unwrap();
    // Every runtime computes the pruned networks exactly.
    assert!(report.passes(), "{:?}", report.results);
    assert_eq!(report.results.len(), unpruned.results.len());
    let pruning = report.pruning.as_ref().unwrap();
    assert_eq!(pruning.unpruned_artifact_bytes, unpruned.artifact_bytes);
    let names: Vec<&str> = pruning.networks.iter().map(|n| n.network).collect();
    assert_eq!(names, ["estimator", "controller"]);
    let (before, after): (usize, usize) = pruning
        .networks
        .iter()
        .map(|n| (n.neurons_before.iter().sum::<usize>(), n.neurons_after.iter().sum::<usize>()))
        .fold((0, 0), |(b, a), (nb, na)| (b + nb, a + na));
    assert_eq!(before, 32 + 32 + 32);
    assert!(after < before, "{:?}", pruning.networks);
    assert!(report.artifact_bytes < unpruned.artifact_bytes);
    // The artifact holds the pruned layer sizes.
    let bytes = std::fs::read(dir.join("pruned.snn")).unwrap();
    let buffer = ArtifactBuf::new(&bytes);
    let artifact = buffer.parse().unwrap();
    let sizes: Vec<usize> = artifact.estimator().unwrap().layers().iter().map(|l| l.neurons).collect();
    assert_eq!(sizes, pruning.networks[0].neurons_after);
    assert!(pruning.networks.iter().all(|n| n.rms_difference.is_finite() && n.max_difference >= n.rms_difference));
    // Pruned and quantised: the fixed-point networks are the pruned ones.
    let fixed = pruned(0.01, Some(snn_train::quantize::Width::Int16), "pruned-int16.snn").unwrap();
    assert!(fixed.passes(), "{:?}", fixed.results);
    assert_eq!(fixed.f32_artifact_bytes, report.artifact_bytes);
    // A share no neuron reaches empties a layer: refused, naming where it was set.
    let error = pruned(0.9999, None, "empty.snn").unwrap_err().to_string();
    assert!(error.starts_with("pipeline.toml: key `export.prune_threshold`: 0.9999 on the estimator"), "{error}");
    assert!(error.contains("removes every neuron of hidden layer"), "{error}");
    assert!(!dir.join("empty.snn").exists());
    // The CLI refuses a share outside [0, 1) before any work, naming the flag.
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_snn-train"))
        .args(["export", "--estimator", "est.toml", "--out", "x.snn", "--prune", "1.5"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(stderr.contains("snn-train: key `--prune`: must be a contribution share in [0, 1)"), "{stderr}");
}
