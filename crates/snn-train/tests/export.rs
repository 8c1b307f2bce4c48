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
    trained_with(config, name, "")
}

/// Trains one epoch of `config` on the 30 s dataset, with `extra` TOML appended to its `[data]`
/// table (keys of it first, then any other tables).
fn trained_with(config: &str, name: &str, extra: &str) -> Resolved {
    let dir = std::env::temp_dir().join(format!("snn-export-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("train.toml");
    let text = format!(
        "extends = {:?}\nout = {:?}\nepochs = 1\n[data]\ndataset = {:?}\n{extra}\n",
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
fn an_estimator_reading_the_imu_heading_rate_exports_and_reads_what_it_trained_on() {
    let estimator = trained_with(
        "est-quick.toml",
        "est-heading",
        "inputs = [\"gyro_x_dps\", \"gyro_y_dps\", \"gyro_z_dps\", \"acc_x_g\", \"acc_y_g\", \"acc_z_g\", \"heading_rate_imu_dps\"]\n\
         input_scale = [0.002, 0.002, 0.002, 0.5, 0.5, 0.5, 0.01]",
    );
    let controller = trained("ctrl-pitch-quick.toml", "ctrl-heading");
    let out = std::env::temp_dir().join(format!("snn-export-test-{}/heading.snn", std::process::id()));
    // Every runtime and the onboard cascade, whose estimator filters the IMU itself, match the
    // trained network spike for spike.
    check(&estimator, &controller, &out, true);
    // And the exporter's reference inputs are the channel the network was trained on: the
    // dataset loader's, over the same flight.
    let report = export_cascade(&estimator, &controller, &out, ExportOptions::default()).unwrap();
    let parity = std::fs::read_to_string(&report.parity).unwrap();
    let mut lines = parity.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let column = header.iter().position(|h| *h == "est_in_heading_rate_imu_dps").unwrap();
    let exported: Vec<f32> = lines.map(|l| l.split(',').nth(column).unwrap().parse().unwrap()).collect();
    let manifest = datagen::dataset::Manifest::load(&dataset()).unwrap();
    let entry = manifest.flights.iter().find(|f| f.split == datagen::dataset::Split::Test).unwrap();
    let log = datagen::log::FlightLog::read(&dataset().join(&entry.file)).unwrap();
    let trained_on = snn_train::dataset::Channel::HeadingRateImu.values(&log, &stack().onboard()).unwrap();
    assert_eq!(exported.len(), report.results[0].steps);
    assert_eq!(exported, trained_on[..exported.len()]);
    // A heading rate, not a copy of the gyro: over the flight it turns as the labelled yaw
    // does, where the gyro's z reads the wingbeat's coning besides.
    let yaw = log.get(datagen::log::Column::Yaw).unwrap();
    let turned_deg: f64 = (1..log.len()).map(|k| f64::from(snn_infer::angle::wrap_deg(yaw[k] - yaw[k - 1]))).sum();
    let heading_dps = turned_deg / (log.time_s()[log.len() - 1] - log.time_s()[0]);
    let mean = |v: &[f32]| v[1..].iter().map(|x| f64::from(*x)).sum::<f64>() / (v.len() - 1) as f64;
    let gyro_z = log.get(datagen::log::Column::GyroZ).unwrap();
    let (ours, gyro) = ((mean(&trained_on) - heading_dps).abs(), (mean(gyro_z) - heading_dps).abs());
    assert!(gyro > 5.0 && ours < 0.5 * gyro, "mean error {ours:.2} °/s, the gyro's {gyro:.2} °/s");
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

/// The error of exporting the quick estimator (trained as `name`) after `edit` changes its
/// config; the export writes nothing.
fn refused_export(name: &str, edit: impl FnOnce(&mut Resolved)) -> String {
    let mut config = trained("est-quick.toml", name);
    edit(&mut config);
    let out = std::env::temp_dir().join(format!("snn-export-test-{}/{name}.snn", std::process::id()));
    let error = export(&config, None, Which::Best, &out, &stack(), ExportOptions::default()).unwrap_err().to_string();
    assert!(!out.exists());
    error
}

#[test]
fn a_channel_without_an_onboard_source_is_refused() {
    let error = refused_export("est-truth", |c| c.config.data.targets[0] = "true_roll_deg".to_owned());
    assert!(error.contains("key `data.targets[0]`: \"true_roll_deg\" cannot be wired onboard"), "{error}");
}

#[test]
fn more_inputs_than_an_onboard_network_reads_are_refused() {
    let error = refused_export("est-wide", |c| {
        c.config.data.inputs = vec!["gyro_x_dps".to_owned(); snn_infer::artifact::MAX_IO + 1];
    });
    assert!(error.contains("key `data.inputs`: 17 channels: an onboard network reads at most 16"), "{error}");
}

#[test]
fn a_checkpoint_of_another_network_is_refused_naming_both_shapes() {
    let error = refused_export("est-reshaped", |c| {
        c.config.data.inputs.push("heading_rate_imu_dps".to_owned());
        c.config.data.input_scale.push(0.01);
    });
    assert!(
        error.contains("a checkpoint of a spiking network 6 → [32, 32] (recurrent [false, true]) → 3, but")
            && error.contains("describes a spiking network 7 → [32, 32] (recurrent [false, true]) → 3"),
        "{error}"
    );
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
    let args = ["export", "--estimator", "est.toml", "--out", "x.snn", "--prune", "1.5"];
    let (ok, _, stderr) = snn_train(&args.map(std::ffi::OsStr::new));
    assert!(!ok);
    assert!(stderr.contains("snn-train: key `--prune`: must be a contribution share in [0, 1)"), "{stderr}");
}

// ---- NIR: export --nir, import-nir, and the reference clients ----

/// The Python with `nir`, `norse` and `snntorch` (`scripts/nir-clients.sh` makes one), or
/// `None` when `NIR_PYTHON` is not set — said past the test harness's capture, so that a
/// skipped check shows even when `test` passes.
fn nir_python(test: &str) -> Option<PathBuf> {
    let python = std::env::var_os("NIR_PYTHON").map(PathBuf::from);
    if python.is_none() {
        datagen::testing::skipped(test, "NIR_PYTHON is not set: the snnTorch and Norse checks did not run");
    }
    python
}

fn run_python(python: &Path, script: &str, args: &[&std::ffi::OsStr]) -> String {
    let output = std::process::Command::new(python)
        .args(["-W", "ignore"])
        .arg(repo().join("tests/nir").join(script))
        .args(args)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
    assert!(output.status.success(), "{script}: {stdout}\n{}", String::from_utf8_lossy(&output.stderr));
    eprintln!("{stdout}");
    stdout
}

/// `snn-train` with `args`: success, stdout and stderr.
fn snn_train(args: &[&std::ffi::OsStr]) -> (bool, String, String) {
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_snn-train")).args(args).output().unwrap();
    let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    (output.status.success(), text(&output.stdout), text(&output.stderr))
}

/// A config of `config`'s run with its own `out` (where an import lands).
fn sibling(config: &Resolved, name: &str) -> Resolved {
    let path = config.path.with_file_name(format!("{name}.toml"));
    let out = config.path.with_file_name(name);
    let _ = std::fs::remove_dir_all(&out);
    std::fs::write(&path, format!("extends = {:?}\nout = {:?}\n", config.path, out)).unwrap();
    TrainConfig::load(&path, &[]).unwrap()
}

/// The paper-size cascade (estimator 6 → 150 → 150 ↺ → 3, pitch controller 130 ↺), one
/// epoch trained, exported with its NIR graphs; once per test binary.
fn paper_size_export() -> &'static (Resolved, Resolved, snn_train::export::ExportReport) {
    static ONCE: std::sync::OnceLock<(Resolved, Resolved, snn_train::export::ExportReport)> =
        std::sync::OnceLock::new();
    ONCE.get_or_init(|| {
        let estimator = trained_with("est.toml", "nir-est", "[fine_tune]\nepochs = 0");
        let controller = trained("ctrl-pitch.toml", "nir-ctrl");
        assert_eq!(
            (&estimator.config.model.hidden[..], &controller.config.model.hidden[..]),
            (&[150, 150][..], &[130][..])
        );
        let out = estimator.path.with_file_name("cascade.snn");
        let nir = out.with_extension("nir");
        let options = ExportOptions { nir: Some(&nir), ..ExportOptions::default() };
        let report = export_cascade(&estimator, &controller, &out, options).unwrap();
        assert!(report.passes(), "{:?}", report.results);
        assert_eq!(report.nir, snn_train::export::nir_paths(&nir, 2));
        (estimator, controller, report)
    })
}

#[test]
fn nir_export_import_export_gives_the_same_artifact_bit_for_bit() {
    let (estimator, controller, first) = paper_size_export();
    let imported: Vec<Resolved> = [estimator, controller]
        .iter()
        .zip(&first.nir)
        .zip(["nir-est-imported", "nir-ctrl-imported"])
        .map(|((config, graph), name)| {
            let copy = sibling(config, name);
            let (ok, stdout, stderr) =
                snn_train(&["import-nir".as_ref(), graph.as_os_str(), "--config".as_ref(), copy.path.as_os_str()]);
            assert!(ok, "{stderr}");
            // Every leak parameter found exactly, and no gain to fold (ours are 1).
            let leaks = 2 * config.config.model.hidden.iter().sum::<usize>();
            assert!(stdout.contains(&format!("{leaks} of {leaks} leaks exact in f32")), "{stdout}");
            assert!(!stdout.contains("folded"), "{stdout}");
            copy
        })
        .collect();
    let out = first.artifact.with_file_name("reimported.snn");
    let nir = out.with_extension("nir");
    let options = ExportOptions { nir: Some(&nir), ..ExportOptions::default() };
    let second = export_cascade(&imported[0], &imported[1], &out, options).unwrap();
    assert!(second.passes());
    assert_eq!(std::fs::read(&out).unwrap(), std::fs::read(&first.artifact).unwrap(), "artifacts differ");
    for (a, b) in first.nir.iter().zip(&second.nir) {
        assert_eq!(std::fs::read(a).unwrap(), std::fs::read(b).unwrap(), "{} and {} differ", a.display(), b.display());
    }
    // The graph says what it is: NIR's nodes, recurrence as a loop, our units as metadata.
    let graph = snn_train::nir::Graph::read(&first.nir[0]).unwrap();
    let names: Vec<&str> = graph.nodes.keys().map(String::as_str).collect();
    assert_eq!(
        names,
        ["input", "layer0_input", "layer0_lif", "layer1_input", "layer1_lif", "layer1_recurrent", "output", "readout"]
    );
    assert!(graph.edges.contains(&("layer1_lif".into(), "layer1_recurrent".into())));
    assert!(graph.edges.contains(&("layer1_recurrent".into(), "layer1_lif".into())));
    assert_eq!(graph.metadata.dt_s, Some(0.01));
    assert_eq!(graph.metadata.input_scale, estimator.config.data.input_scale);
    assert_eq!(graph.metadata.output_channels, estimator.config.data.targets);
    // An ANN has no NIR form: refused, naming the key, before anything is written.
    let ann = trained("ann-est-quick.toml", "nir-ann");
    let ann_nir = out.with_file_name("ann.nir");
    let options = ExportOptions { nir: Some(&ann_nir), ..ExportOptions::default() };
    let error = export(&ann, None, Which::Best, &out.with_file_name("ann.snn"), &stack(), options).unwrap_err();
    assert!(error.to_string().contains("key `model.neuron`: NIR has no ReLU unit"), "{error}");
    assert!(!ann_nir.exists());
}

#[test]
fn norse_runs_our_nir_export_as_snn_infer_does() {
    let Some(python) = nir_python("norse_runs_our_nir_export_as_snn_infer_does") else { return };
    let (_, _, report) = paper_size_export();
    for (graph, prefix) in report.nir.iter().zip(["est", "ctrl"]) {
        let stdout =
            run_python(&python, "norse_parity.py", &[graph.as_os_str(), report.parity.as_os_str(), prefix.as_ref()]);
        assert!(stdout.contains("identical on"), "{stdout}");
    }
}

/// A numeric parameter of a NIR node: key, shape, values.
type Parameter<'a> = (&'a str, Vec<u64>, Vec<f64>);
/// A NIR node: name, type, parameters.
type NodeSpec<'a> = (&'a str, &'a str, Vec<Parameter<'a>>);

/// A nested NIR graph: name, nodes, edges.
type Nested<'a> = (&'a str, Vec<NodeSpec<'a>>, Vec<(&'a str, &'a str)>);

/// A NIR file of `nodes`, `nested` graphs among them, and `edges`.
fn write_nir(path: &Path, nodes: &[NodeSpec], nested: &[Nested], edges: &[(&str, &str)]) {
    let mut file = hdf5_pure::FileBuilder::new();
    let mut root = file.create_group("node");
    fill_graph(&mut root, nodes, nested, edges);
    file.add_group(root.finish());
    file.write(path).unwrap();
}

fn fill_graph(group: &mut hdf5_pure::GroupBuilder, nodes: &[NodeSpec], nested: &[Nested], edges: &[(&str, &str)]) {
    group.create_dataset("type").with_vlen_strings(&["NIRGraph"]).with_shape(&[]);
    let flat: Vec<&str> = edges.iter().flat_map(|(a, b)| [*a, *b]).collect();
    group.create_dataset("edges").with_vlen_strings(&flat).with_shape(&[edges.len() as u64, 2]);
    let mut children = group.create_group("nodes");
    for (name, kind, parameters) in nodes {
        let mut node = children.create_group(name);
        node.create_dataset("type").with_vlen_strings(&[kind]).with_shape(&[]);
        for (key, shape, values) in parameters {
            node.create_dataset(key).with_f64_data(values).with_shape(shape);
        }
        children.add_group(node.finish());
    }
    for (name, inner_nodes, inner_edges) in nested {
        let mut node = children.create_group(name);
        fill_graph(&mut node, inner_nodes, &[], inner_edges);
        children.add_group(node.finish());
    }
    group.add_group(children.finish());
}

#[test]
fn bad_nir_files_are_refused_in_one_line_naming_the_file_and_the_node() {
    let dir = std::env::temp_dir().join(format!("snn-export-test-nir-bad-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("small.toml");
    let run = dir.join("run");
    std::fs::write(
        &config,
        format!(
            "extends = {:?}\nout = {:?}\n[data]\ndataset = {:?}\n[model]\nhidden = [4]\nrecurrent = [false]\n",
            repo().join("configs/est-quick.toml"),
            run,
            dataset()
        ),
    )
    .unwrap();
    // A valid 6 → CubaLIF(4) → 3 graph, then one fault at a time.
    let lif = |tau_syn: f64| {
        vec![
            ("tau_syn", vec![4], vec![tau_syn, 0.05, 0.05, 0.05]),
            ("tau_mem", vec![4], vec![0.04; 4]),
            ("r", vec![4], vec![4.0; 4]),
            ("v_leak", vec![4], vec![0.0; 4]),
            ("v_threshold", vec![4], vec![1.0; 4]),
            ("w_in", vec![4], vec![5.0, 5.0, 5.0, 5.0]),
        ]
    };
    let linear = |rows: u64, cols: u64| vec![("weight", vec![rows, cols], vec![0.1; (rows * cols) as usize])];
    let io = |n: f64| vec![("shape", vec![1], vec![n])];
    let good = || {
        vec![
            ("input", "Input", io(6.0)),
            ("w", "Linear", linear(4, 6)),
            ("lif", "CubaLIF", lif(0.05)),
            ("ro", "Linear", linear(3, 4)),
            ("output", "Output", io(3.0)),
        ]
    };
    let chain = [("input", "w"), ("w", "lif"), ("lif", "ro"), ("ro", "output")];
    let import = |file: &Path, extra: &[&str]| {
        let mut args: Vec<&std::ffi::OsStr> = vec!["import-nir".as_ref(), file.as_os_str(), "--config".as_ref()];
        args.push(config.as_os_str());
        args.extend(extra.iter().map(std::ffi::OsStr::new));
        snn_train(&args)
    };
    let refused = |file: &Path, extra: &[&str], expected: &str| {
        let (ok, _, stderr) = import(file, extra);
        assert!(!ok, "{} was accepted", file.display());
        assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
        assert!(stderr.contains(&file.display().to_string()) || stderr.contains("small.toml"), "{stderr}");
        assert!(stderr.contains(expected), "expected {expected:?}, got {stderr}");
        assert!(!run.join("best.bin").exists() && !run.join("checkpoint.bin").exists(), "{stderr}");
    };

    let text = dir.join("text.nir");
    std::fs::write(&text, "not a graph\n").unwrap();
    refused(&text, &[], "not an HDF5 file (so not NIR)");
    let plain = dir.join("plain.h5");
    let mut file = hdf5_pure::FileBuilder::new();
    file.create_dataset("x").with_f64_data(&[1.0]);
    file.write(&plain).unwrap();
    refused(&plain, &[], "an HDF5 file but not NIR: it has no `node` group");

    let variant = |name: &str, nodes: Vec<NodeSpec>, edges: &[(&str, &str)]| {
        let path = dir.join(format!("{name}.nir"));
        write_nir(&path, &nodes, &[], edges);
        path
    };
    let mut unknown = good();
    unknown[2].1 = "Conv2d";
    refused(&variant("unknown", unknown, &chain), &[], "node `lif`: type `Conv2d` cannot run on snn-infer");
    let mut shape = good();
    shape[1].2 = linear(4, 5);
    refused(&variant("shape", shape, &chain), &[], "node `w`: weight is [4, 5] but its input has 6 values");
    let mut missing = good();
    missing[2].2.retain(|(key, _, _)| *key != "tau_mem");
    refused(&variant("missing", missing, &chain), &[], "node `lif`: missing parameter `tau_mem`");
    let mut nan = good();
    nan[2].2 = lif(f64::NAN);
    refused(&variant("nan", nan, &chain), &[], "node `lif`: `tau_syn`[0] = NaN is not finite");
    let branch = variant("branch", good(), &[&chain[..], &[("w", "ro")]].concat());
    refused(&branch, &[], "node `w`: branches to");
    let dangling = variant("dangling", good(), &[&chain[..], &[("lif", "nowhere")]].concat());
    refused(&dangling, &[], "edge `lif` → `nowhere`: there is no node `nowhere`");
    let mut biased = good();
    biased[1] = ("w", "Affine", [linear(4, 6), vec![("bias", vec![4], vec![0.0, 0.5, 0.0, 0.0])]].concat());
    refused(&variant("bias", biased, &chain), &[], "node `w`: bias[1] = 0.5 ≠ 0");
    // A graph of another shape than the config's network, and a step the time constants
    // cannot have been written for.
    let good_path = variant("good", good(), &chain);
    let wide = dir.join("wide.toml");
    std::fs::write(&wide, std::fs::read_to_string(&config).unwrap().replace("hidden = [4]", "hidden = [5]")).unwrap();
    let (ok, _, stderr) =
        snn_train(&["import-nir".as_ref(), good_path.as_os_str(), "--config".as_ref(), wide.as_os_str()]);
    assert!(!ok && stderr.contains("wide.toml: key `model.hidden`: is [5], the graph's layers are [4]"), "{stderr}");
    refused(&good_path, &["--dt", "0.1"], "node `lif`: tau_syn[0] = 5e-2 s is not longer than dt = 1e-1 s");

    // The valid one imports: leaks 1 − dt/τ, gains w_in·r·dt²/(τ_syn·τ_mem) = 5·4·0.01²/(0.05·0.04) = 1.
    let (ok, stdout, stderr) = import(&good_path, &[]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("8 of 8 leaks exact in f32") && !stdout.contains("folded"), "{stdout}");
    let resolved = TrainConfig::load(&config, &[]).unwrap();
    let model = load_weights(&run.join("best.bin"), &resolved, &resolved.config.backend.device(false)).unwrap();
    let HiddenLayer::Spiking(layer) = &model.layers[0] else { panic!("spiking") };
    let (a_i, a_v, theta) = layer.constants();
    assert_eq!(host(a_i), [0.8_f32; 4]);
    assert_eq!(host(a_v), [0.75_f32; 4]);
    assert_eq!(host(theta), [1.0_f32; 4]);
    // A leak of exactly 1 (a sigmoid saturated in f32: no decay) has no finite NIR time
    // constant: the export refuses it, naming the neuron, instead of writing τ = ∞.
    let mut saturated = model.clone();
    let HiddenLayer::Spiking(layer) = &mut saturated.layers[0] else { panic!("spiking") };
    let mut logits = host(layer.voltage_leak.val());
    logits[2] = 40.0;
    let device = resolved.config.backend.device(false);
    layer.voltage_leak = burn::module::Param::from_tensor(burn::tensor::Tensor::from_data(
        burn::tensor::TensorData::new(logits, [4]),
        &device,
    ));
    let error = snn_train::nir::Graph::of_network(&resolved, &saturated, 0.01).unwrap_err().to_string();
    assert!(error.contains("layer 0, neuron 2: its voltage leak is 1, which has no NIR time constant"), "{error}");
    assert!(snn_train::nir::Graph::of_network(&resolved, &model, 0.01).is_ok());
    // Gains other than 1 are folded into the incoming weights: w_in doubled doubles them.
    let gained_run = dir.join("gained-run");
    let gained_config = dir.join("gained.toml");
    std::fs::write(
        &gained_config,
        std::fs::read_to_string(&config).unwrap().replace(&format!("{run:?}"), &format!("{gained_run:?}")),
    )
    .unwrap();
    let mut gained = good();
    for (key, _, values) in &mut gained[2].2 {
        if *key == "w_in" {
            values[1] = 10.0;
        }
    }
    let gained_path = variant("gained", gained, &chain);
    let (ok, stdout, stderr) =
        snn_train(&["import-nir".as_ref(), gained_path.as_os_str(), "--config".as_ref(), gained_config.as_os_str()]);
    assert!(ok && stdout.contains("input gains up to 1 ± 1.000e0 folded into the weights"), "{stdout}{stderr}");
    let gained = load_weights(&gained_run.join("best.bin"), &resolved, &resolved.config.backend.device(false)).unwrap();
    let HiddenLayer::Spiking(layer) = &gained.layers[0] else { panic!("spiking") };
    let weights = host(layer.input_weight.val());
    assert!(weights[..6].iter().chain(&weights[12..]).all(|&w| w == 0.1_f32), "{weights:?}");
    assert!(weights[6..12].iter().all(|&w| w == 0.2_f32), "neuron 1's row doubled: {weights:?}");

    // A second import would overwrite the run: refused.
    let (ok, _, stderr) = import(&good_path, &[]);
    assert!(
        !ok && stderr.contains("checkpoint.bin: exists: point the config's `out` at another directory"),
        "{stderr}"
    );
    // Training resumes from the imported network (fine-tuning it): all the config's epochs.
    let (ok, _, stderr) = snn_train(&["--config".as_ref(), config.as_os_str(), "--resume".as_ref()]);
    assert!(ok, "{stderr}");
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let epochs = resolved.config.epochs + resolved.config.fine_tune.as_ref().map_or(0, |f| f.epochs);
    assert_eq!(metrics.lines().count(), 1 + epochs, "{metrics}");

    // A recurrent layer as snnTorch's older exporter nests it: a subgraph input → lif ⇄ w_rec,
    // lif → output, flattened on import into the loop.
    let recurrent_config = dir.join("recurrent.toml");
    let recurrent_run = dir.join("recurrent-run");
    std::fs::write(
        &recurrent_config,
        std::fs::read_to_string(&config)
            .unwrap()
            .replace("recurrent = [false]", "recurrent = [true]")
            .replace(&format!("{run:?}"), &format!("{recurrent_run:?}")),
    )
    .unwrap();
    let mut outer = good();
    let inner_lif = outer.remove(2);
    let w_rec = ("w_rec", "Linear", vec![("weight", vec![4, 4], (0..16).map(|k| k as f64 / 16.0).collect())]);
    let sub: Nested = (
        "rnn",
        vec![("input", "Input", io(4.0)), inner_lif, w_rec, ("output", "Output", io(4.0))],
        vec![("input", "lif"), ("lif", "w_rec"), ("w_rec", "lif"), ("lif", "output")],
    );
    let nested = dir.join("nested.nir");
    write_nir(&nested, &outer, &[sub], &[("input", "w"), ("w", "rnn"), ("rnn", "ro"), ("ro", "output")]);
    let (ok, _, stderr) =
        snn_train(&["import-nir".as_ref(), nested.as_os_str(), "--config".as_ref(), recurrent_config.as_os_str()]);
    assert!(ok, "{stderr}");
    let resolved = TrainConfig::load(&recurrent_config, &[]).unwrap();
    let model =
        load_weights(&recurrent_run.join("best.bin"), &resolved, &resolved.config.backend.device(false)).unwrap();
    let HiddenLayer::Spiking(layer) = &model.layers[0] else { panic!("spiking") };
    let recurrent = host(layer.recurrent_weight.as_ref().expect("the loop became the recurrent projection").val());
    assert_eq!(recurrent, (0..16).map(|k| k as f32 / 16.0).collect::<Vec<_>>());
}

#[test]
fn a_network_written_by_snntorch_imports_exports_and_matches_snntorch() {
    let Some(python) = nir_python("a_network_written_by_snntorch_imports_exports_and_matches_snntorch") else { return };
    let dir = std::env::temp_dir().join(format!("snn-export-test-snntorch-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    run_python(&python, "snntorch_export.py", &[dir.as_os_str()]);
    // The estimator's channels in the network's own units (snnTorch has no scales).
    let config = dir.join("snntorch.toml");
    std::fs::write(
        &config,
        format!(
            "extends = {:?}\nout = {:?}\n[data]\ndataset = {:?}\ninput_scale = [1, 1, 1, 1, 1, 1]\n\
             target_scale = [1, 1, 1]\n[model]\nhidden = [24, 24]\nrecurrent = [false, false]\n",
            repo().join("configs/est-quick.toml"),
            dir.join("run"),
            dataset()
        ),
    )
    .unwrap();
    let graph = dir.join("snntorch.nir");
    // snnTorch writes its time constants for dt = 1e-4 s: read at 0.01 they are refused.
    let (ok, _, stderr) =
        snn_train(&["import-nir".as_ref(), graph.as_os_str(), "--config".as_ref(), config.as_os_str()]);
    assert!(!ok && stderr.contains("was the file written for another dt (--dt)?"), "{stderr}");
    let (ok, stdout, stderr) = snn_train(&[
        "import-nir".as_ref(),
        graph.as_os_str(),
        "--config".as_ref(),
        config.as_os_str(),
        "--dt".as_ref(),
        "1e-4".as_ref(),
    ]);
    assert!(ok, "{stderr}");
    eprintln!("{stdout}");

    // snnTorch's run, per step: inputs, outputs, spike count per layer.
    let reference = std::fs::read_to_string(dir.join("reference.csv")).unwrap();
    let rows: Vec<Vec<f32>> =
        reference.lines().skip(1).map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    let steps = rows.len();
    let inputs: Vec<f32> = rows.iter().flat_map(|r| r[..6].to_vec()).collect();

    // The imported network in Burn, and its snn-infer artifact (exported with its parity check).
    let resolved = TrainConfig::load(&config, &[]).unwrap();
    let device = resolved.config.backend.device(false);
    let model = load_weights(&resolved.run_dir.join("best.bin"), &resolved, &device).unwrap();
    let x = burn::tensor::Tensor::<3>::from_data(burn::tensor::TensorData::new(inputs.clone(), [1, steps, 6]), &device);
    let forward = model.forward_with(x, snn_train::model::Loop::Fused);
    let burn_outputs = host(forward.output);
    let burn_spikes: Vec<Vec<f32>> = forward.hidden.into_iter().map(host).collect();
    let out = dir.join("snntorch.snn");
    let report = export(&resolved, None, Which::Best, &out, &stack(), ExportOptions::default()).unwrap();
    assert!(report.passes(), "{:?}", report.results);
    let buffer = ArtifactBuf::new(&std::fs::read(&out).unwrap());
    let artifact = buffer.parse().unwrap();
    let network = artifact.estimator().unwrap();
    let mut event = EventSnn::new(network, LifVecs::new(network.hidden_neurons())).unwrap();

    let (mut agreeing, mut worst_burn, mut worst_infer) = (0, 0.0_f32, 0.0_f32);
    let mut output = [0.0_f32; MAX_IO];
    for (t, row) in rows.iter().enumerate() {
        let mut x = [0.0_f32; MAX_IO];
        x[..6].copy_from_slice(&row[..6]);
        event.step(&x, &mut output);
        let counts: Vec<f32> = burn_spikes.iter().map(|s| s[t * 24..(t + 1) * 24].iter().sum::<f32>()).collect();
        agreeing += usize::from(counts == row[9..11]);
        for o in 0..3 {
            worst_burn = worst_burn.max((burn_outputs[t * 3 + o] - row[6 + o]).abs());
            worst_infer = worst_infer.max((output[o] - row[6 + o]).abs());
        }
    }
    let spikes: f32 = rows.iter().map(|r| r[9] + r[10]).sum();
    eprintln!(
        "snnTorch → NIR → snn-train → snn-infer over {steps} steps ({spikes} spikes): per-layer spike counts \
         identical on {agreeing} steps; max |Δ output| Burn {worst_burn:e}, snn-infer {worst_infer:e}"
    );
    assert!(spikes > steps as f32, "the check needs a network that spikes");
    assert!(agreeing as f64 >= 0.99 * steps as f64, "{agreeing} of {steps} steps agree");
    assert!(worst_burn <= 1e-3 && worst_infer <= 1e-3, "{worst_burn} {worst_infer}");
}
