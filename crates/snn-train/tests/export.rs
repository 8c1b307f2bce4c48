//! Export: trained networks → artifact; the artifact's weights round-trip bit-exactly, and
//! every runtime replays the parity vector within tolerance with identical spike counts.

use std::path::{Path, PathBuf};

use snn_infer::artifact::ArtifactBuf;
use snn_train::config::{Resolved, TrainConfig};
use snn_train::export::{PARITY_STEPS, export, flight_path};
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

fn check(estimator: &Resolved, controller: &Resolved, out: &Path, spiking: bool) {
    let report = export(estimator, Some(controller), Which::Best, out, None, &stack()).unwrap();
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
}

#[test]
fn a_channel_without_an_onboard_source_is_refused() {
    let estimator = trained("est-quick.toml", "est-truth");
    let mut config = estimator.clone();
    config.config.data.targets[0] = "true_roll_deg".to_owned();
    let out = std::env::temp_dir().join(format!("snn-export-test-{}/bad.snn", std::process::id()));
    let error = export(&config, None, Which::Best, &out, None, &stack()).unwrap_err().to_string();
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
        let error = export(&estimator, Some(&config), Which::Best, &out, None, &stack()).unwrap_err().to_string();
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
    let good = export(&estimator, Some(&controller), Which::Best, &out, None, &stack()).unwrap();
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
    let report = export(&estimator, Some(&controller), Which::Best, &out, Some(&corrupted), &stack()).unwrap();
    let cascade = report.results.iter().find(|r| r.runtime == "onboard cascade").unwrap();
    assert!(!cascade.passes(), "{cascade:?}");
    assert!(!report.passes());
    assert!(!out.exists() && !report.parity.exists() && !flight_path(&out).exists());
}
