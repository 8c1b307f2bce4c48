//! Training runs: determinism, resume after `kill -9`, divergence, bad configs.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use snn_train::config::TrainConfig;
use snn_train::train::{checkpoint_paths, load_weights};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("snn-train-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A quick dataset generated once per test binary into its own folder.
fn quick_dataset() -> PathBuf {
    static ONCE: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    ONCE.get_or_init(|| {
        let out = std::env::temp_dir().join(format!("snn-train-test-data-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let config_path = repo().join("configs/datagen-quick.toml");
        let config = datagen::dataset::DatasetConfig::load(&config_path).unwrap();
        datagen::dataset::generate(&config_path, &config, &out, &|_, _| {}).unwrap();
        out
    })
    .clone()
}

/// A config extending the estimator's quick variant, writing to `dir`.
fn config(dir: &Path, extra: &str) -> PathBuf {
    let path = dir.join("train.toml");
    let text = format!(
        "extends = {:?}\nout = {:?}\n{extra}\n[data]\ndataset = {:?}\n",
        repo().join("configs/est-quick.toml").to_string_lossy(),
        dir.join("run").to_string_lossy(),
        quick_dataset().to_string_lossy()
    );
    std::fs::write(&path, text).unwrap();
    path
}

fn snn_train(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_snn-train")).current_dir(repo()).args(args).output().unwrap()
}

fn weights(config_path: &Path, checkpoint: &Path) -> Vec<(String, Vec<u32>)> {
    let resolved = TrainConfig::load(config_path, &[]).unwrap();
    let model = load_weights(checkpoint, &resolved, &resolved.config.backend.device(false)).unwrap();
    model
        .parameters()
        .into_iter()
        .map(|(name, values)| (name, values.into_iter().map(f32::to_bits).collect()))
        .collect()
}

#[test]
fn same_config_and_seed_give_bit_identical_weights() {
    let (a, b) = (scratch("det-a"), scratch("det-b"));
    let (ca, cb) = (config(&a, ""), config(&b, ""));
    for c in [&ca, &cb] {
        let output = snn_train(&["--config", &c.to_string_lossy()]);
        assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    }
    let (wa, wb) =
        (weights(&ca, &checkpoint_paths(&a.join("run")).0), weights(&cb, &checkpoint_paths(&b.join("run")).0));
    assert!(wa.len() >= 7, "every parameter tensor: {:?}", wa.iter().map(|(n, _)| n).collect::<Vec<_>>());
    assert!(wa == wb, "two runs of one config differ");
    // metrics.csv: a header and one row per epoch (two, then est-quick's one of fine-tuning)
    // with finite values.
    let metrics = std::fs::read_to_string(a.join("run/metrics.csv")).unwrap();
    let lines: Vec<&str> = metrics.lines().collect();
    assert_eq!(lines.len(), 4, "{metrics}");
    assert!(lines[0].starts_with("epoch,phase,train_loss,val_loss,val_rmse_roll_deg"));
    assert!(lines[3].starts_with("3,2,") && lines[2].starts_with("2,1,"), "{metrics}");
    assert!(lines[1..].iter().all(|l| l.split(',').skip(1).all(|v| v.parse::<f64>().is_ok_and(f64::is_finite))));
    // Another seed, other weights.
    let c = scratch("det-c");
    let cc = config(&c, "seed = 2");
    assert!(snn_train(&["--config", &cc.to_string_lossy()]).status.success());
    assert!(weights(&cc, &checkpoint_paths(&c.join("run")).0) != wa);
}

#[test]
fn contraction_training_resumes_to_the_same_weights_and_moves_them() {
    // Its noise comes from (seed, epoch, batch): one epoch, then a resume for the rest, gives
    // the weights of the whole run; and the weights are not those of a run without it.
    let extra = "[contraction]\nnoise_lsb = [0.5, 4.0]\nconsistency_weight = 1.0";
    let (whole, staged, plain) =
        (scratch("contraction-whole"), scratch("contraction-staged"), scratch("contraction-off"));
    let (whole_path, staged_path, plain_path) = (config(&whole, extra), config(&staged, extra), config(&plain, ""));
    for path in [&whole_path, &plain_path] {
        let output = snn_train(&["--config", &path.to_string_lossy()]);
        assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    }
    let staged_text = staged_path.to_string_lossy();
    let first = snn_train(&["--config", &staged_text, "--set", "epochs=1", "--set", "fine_tune.epochs=0"]);
    assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
    let rest = snn_train(&["--config", &staged_text, "--resume"]);
    assert!(rest.status.success(), "{}", String::from_utf8_lossy(&rest.stderr));
    let trained = |path: &Path, dir: &Path| weights(path, &checkpoint_paths(&dir.join("run")).0);
    assert!(trained(&staged_path, &staged) == trained(&whole_path, &whole), "resumed: weights differ");
    assert!(trained(&plain_path, &plain) != trained(&whole_path, &whole), "the contraction terms changed nothing");
}

#[test]
fn readout_only_training_leaves_the_hidden_layers_as_they_started() {
    let dir = scratch("readout-only");
    // est-quick: two epochs, then one of fine-tuning from the best (a reload of the weights).
    let path = config(&dir, "readout_only = true");
    let output = snn_train(&["--config", &path.to_string_lossy()]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let resolved = TrainConfig::load(&path, &[]).unwrap();
    let c = &resolved.config;
    let start = c.model.init(c.data.inputs.len(), c.data.targets.len(), c.seed, &c.backend.device(false));
    let bits = |values: Vec<f32>| values.into_iter().map(f32::to_bits).collect::<Vec<u32>>();
    let start: Vec<(String, Vec<u32>)> = start.parameters().into_iter().map(|(n, v)| (n, bits(v))).collect();
    let trained = weights(&path, &checkpoint_paths(&dir.join("run")).0);
    common::assert_only_the_readout_moved(&trained, &start, &[false; 3], "readout_only");
}

#[test]
fn a_killed_run_resumes_to_the_same_weights() {
    let dir = scratch("resume");
    let extra = "epochs = 6\nbatch_size = 2";
    let path = config(&dir, extra);
    let metrics = dir.join("run/metrics.csv");
    let mut child = Command::new(env!("CARGO_BIN_EXE_snn-train"))
        .current_dir(repo())
        .args(["--config", &path.to_string_lossy()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while started.elapsed().as_secs() < 60 {
        let epochs = std::fs::read_to_string(&metrics).map(|m| m.lines().count().saturating_sub(1)).unwrap_or(0);
        if epochs >= 1 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let done = std::fs::read_to_string(&metrics).unwrap().lines().count() - 1;
    assert!(done < 7, "the run finished before it was killed; give it more work");
    let output = snn_train(&["--config", &path.to_string_lossy(), "--resume"]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    // Six epochs and est-quick's one of fine-tuning.
    assert_eq!(std::fs::read_to_string(&metrics).unwrap().lines().count(), 8);

    let whole = scratch("resume-whole");
    let whole_path = config(&whole, extra);
    assert!(snn_train(&["--config", &whole_path.to_string_lossy()]).status.success());
    assert!(
        weights(&path, &checkpoint_paths(&dir.join("run")).0)
            == weights(&whole_path, &checkpoint_paths(&whole.join("run")).0),
        "resumed after epoch {done}: weights differ from an uninterrupted run"
    );
    // Without --resume an existing run is not overwritten.
    let output = snn_train(&["--config", &path.to_string_lossy()]);
    assert!(!output.status.success() && String::from_utf8_lossy(&output.stderr).contains("pass --resume"));
}

#[test]
fn a_fine_tune_phase_goes_on_from_the_best_epoch_and_resumes_across_the_phases() {
    let fine_tune = |epochs: usize| {
        format!(
            "epochs = 2\n[fine_tune]\nepochs = {epochs}\nlearning_rate = 1e-4\n\
             [fine_tune.integral]\nweight = [0.0, 0.0, 0.3]\nstep_s = 0.01"
        )
    };
    let whole = scratch("fine-tune-whole");
    let whole_path = config(&whole, &fine_tune(2));
    let output = snn_train(&["--config", &whole_path.to_string_lossy()]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let metrics = std::fs::read_to_string(whole.join("run/metrics.csv")).unwrap();
    assert_eq!(metrics.lines().count(), 5, "{metrics}");
    // The best is the second phase's (its loss has the integral term).
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains("best epoch 3") || stdout.contains("best epoch 4"), "{stdout}");
    // The first phase alone, then the second added on a resume: the same weights.
    let staged = scratch("fine-tune-staged");
    let staged_path = config(&staged, &fine_tune(0));
    assert!(snn_train(&["--config", &staged_path.to_string_lossy()]).status.success());
    let first = weights(&staged_path, &checkpoint_paths(&staged.join("run")).0);
    let output = snn_train(&["--config", &staged_path.to_string_lossy(), "--resume", "--set", "fine_tune.epochs=2"]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let (staged_weights, whole_weights) = (
        weights(&staged_path, &checkpoint_paths(&staged.join("run")).0),
        weights(&whole_path, &checkpoint_paths(&whole.join("run")).0),
    );
    assert!(staged_weights == whole_weights, "resumed across the phases: weights differ");
    assert!(staged_weights != first);
    // Once the second phase has begun, the first cannot grow.
    let output = snn_train(&["--config", &staged_path.to_string_lossy(), "--resume", "--set", "epochs=3"]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success() && stderr.contains("key `epochs`: must stay 2"), "{stderr}");
}

#[test]
fn the_fine_tune_starts_from_the_first_phases_best_epoch_not_its_last() {
    let dir = scratch("fine-tune-best");
    // A learning rate high enough that the first phase's last epoch is not its best; a second
    // phase too slow to move any weight, so that it ends where it started.
    let path = config(
        &dir,
        "epochs = 4\n[optimizer]\nlearning_rate = 6e-2\n[fine_tune]\nepochs = 0\nlearning_rate = 1e-20\n\
         [fine_tune.integral]\nweight = [0.0, 0.0, 0.3]\nstep_s = 0.01",
    );
    assert!(snn_train(&["--config", &path.to_string_lossy()]).status.success());
    let (last, best) = checkpoint_paths(&dir.join("run"));
    let best_epoch = snn_train::lab::report::best_epoch(&dir.join("run/metrics.csv")).unwrap().epoch;
    assert!(best_epoch < 4, "the first phase's best is its last epoch: raise its learning rate for this test");
    let (last_weights, best_weights) = (weights(&path, &last), weights(&path, &best));
    assert!(last_weights != best_weights);
    let output = snn_train(&["--config", &path.to_string_lossy(), "--resume", "--set", "fine_tune.epochs=1"]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    assert!(weights(&path, &last) == best_weights, "the fine-tune did not start from epoch {best_epoch}'s weights");
}

#[test]
fn divergence_stops_the_run_and_keeps_the_last_good_checkpoint() {
    let dir = scratch("diverge");
    let path = config(&dir, "epochs = 1\n[fine_tune]\nepochs = 0");
    assert!(snn_train(&["--config", &path.to_string_lossy()]).status.success());
    let checkpoint = checkpoint_paths(&dir.join("run")).0;
    let good = weights(&path, &checkpoint);
    let output = snn_train(&[
        "--config",
        &path.to_string_lossy(),
        "--resume",
        "--set",
        "epochs=3",
        "--set",
        "optimizer.learning_rate=1e6",
        "--set",
        "divergence_factor=1.5",
    ]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "a learning rate of 1e6 must diverge");
    assert!(stderr.contains("training diverged in epoch 2") && stderr.contains("after epoch 1) is kept"), "{stderr}");
    assert_eq!(weights(&path, &checkpoint), good, "the checkpoint changed");
}

#[test]
fn bad_configs_are_refused_before_training() {
    let dir = scratch("bad");
    let cases = [
        ("speed = 3", "unknown field `speed`"),
        (
            "[data]\ninputs = [\"gyro_x_dps\", \"gyro_q_dps\", \"gyro_z_dps\", \"acc_x_g\", \"acc_y_g\", \"acc_z_g\"]",
            "key `data.inputs[1]`: unknown channel \"gyro_q_dps\"",
        ),
        ("[data]\ninput_scale = [1.0, 2.0]", "key `data.input_scale`: has 2 values but data.inputs names 6 channels"),
        (
            "[data]\nwindow_steps = 5000",
            "key `data.window_steps`: = 5000 steps is longer than every training flight of ",
        ),
        ("[model]\nrecurrent = [true]", "key `model.recurrent`"),
        ("epochs = 0", "key `epochs`: must be ≥ 1"),
        (
            "[sparsity]\ntarget_rate = [1.5]\nexcess_weight = [1.0]",
            "key `sparsity.target_rate[0]`: must be in [0, 1] (spikes per neuron-step), not 1.5",
        ),
        ("[sparsity]\nl1_weight = [-0.001]", "key `sparsity.l1_weight[0]`: must be finite and ≥ 0"),
        (
            "[loss.integral]\nweight = [1.0]\nstep_s = 0.01",
            "key `loss.integral.weight`: must be one finite weight ≥ 0 per target channel (3)",
        ),
        (
            "[fine_tune]\nepochs = 1\nlearning_rate = 1e-4\n[fine_tune.integral]\nweight = [0.0, 0.0, 1.0]\nstep_s = -1.0",
            "key `fine_tune.integral.step_s`: must be finite and > 0",
        ),
        (
            "[contraction]\nnoise_lsb = [4.0, 0.5]",
            "key `contraction.noise_lsb`: must be [low, high] with 0 ≤ low ≤ high and high > 0",
        ),
        ("[contraction]\nnoise_lsb = [0.5, 4.0]\nconsistency_weight = -1.0", "key `contraction.consistency_weight`"),
        (
            "[loss.windows]\nlength_s = [60.0]\nstep_s = 0.01\nmean_weight = [1.0, 1.0, 0.0]",
            "key `loss.windows.length_s[0]`: must be at least a step and at most the scored part of a window",
        ),
        (
            "[fine_tune]\nepochs = 1\nlearning_rate = 0.0\n[fine_tune.integral]\nweight = [0.0, 0.0, 1.0]\nstep_s = 0.01",
            "key `fine_tune.learning_rate`: must be finite and > 0",
        ),
    ];
    for (i, (extra, expected)) in cases.iter().enumerate() {
        let case = dir.join(format!("case{i}"));
        std::fs::create_dir_all(&case).unwrap();
        let path = config(&case, "");
        // The extra lines go after the generated ones (TOML merges the [data] tables).
        let text = std::fs::read_to_string(&path)
            .unwrap()
            .replace("[data]\n", &format!("{}\n[data]\n", if extra.starts_with('[') { "" } else { extra }));
        let text = if extra.starts_with("[data]") {
            text + &extra.replacen("[data]\n", "", 1) + "\n"
        } else if extra.starts_with('[') {
            text + extra + "\n"
        } else {
            text
        };
        std::fs::write(&path, text).unwrap();
        let output = snn_train(&["--config", &path.to_string_lossy()]);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success() && stderr.contains(expected), "{extra:?}: {stderr}");
        assert!(!case.join("run").exists(), "{extra:?}: a run directory was created");
    }
    let missing = dir.join("missing");
    std::fs::create_dir_all(&missing).unwrap();
    let path = missing.join("train.toml");
    std::fs::write(
        &path,
        format!(
            "extends = {:?}\n[data]\ndataset = \"/nonexistent/data\"\n",
            repo().join("configs/est-quick.toml").to_string_lossy()
        ),
    )
    .unwrap();
    let stderr = String::from_utf8_lossy(&snn_train(&["--config", &path.to_string_lossy()]).stderr).into_owned();
    assert!(stderr.contains("key `data.dataset`: /nonexistent/data is not a datagen dataset"), "{stderr}");
}

/// A config of the estimator's quick variant with `extra` datasets (a TOML array), writing to `dir`.
fn config_with_extra(dir: &Path, extra: &str) -> PathBuf {
    let path = config(dir, "");
    let text = std::fs::read_to_string(&path).unwrap() + &format!("extra_datasets = {extra}\n");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn several_datasets_are_sampled_by_weight_and_validated_each() {
    let dir = scratch("datasets");
    let data = quick_dataset().to_string_lossy().into_owned();
    let path = config_with_extra(
        &dir,
        &format!(
            "[{{ path = {data:?}, weight = 0.5, name = \"copy\", window_steps = 300, stride_steps = 300 }}, \
             {{ path = {data:?}, weight = 0.5, name = \"no-yaw\", target_weights = {{ yaw_rate_slow_dps = 0.0 }} }}]"
        ),
    );
    let output = snn_train(&["--config", &path.to_string_lossy(), "--set", "epochs=1"]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let metrics = std::fs::read_to_string(dir.join("run/metrics.csv")).unwrap();
    let mut lines = metrics.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let values: Vec<f64> = lines.next().unwrap().split(',').map(|v| v.parse().unwrap()).collect();
    let at = |name: &str| values[header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no {name}"))];
    let primary = quick_dataset().file_name().unwrap().to_string_lossy().into_owned();
    for target in ["roll_deg", "pitch_deg", "yaw_rate_slow_dps"] {
        assert!(at(&format!("val_rmse_{target}@{primary}")).is_finite());
        assert!(at(&format!("val_rmse_{target}@copy")).is_finite());
    }
    // The validation loss is the sampling-weighted mean of the datasets' losses.
    let combined = (at(&format!("val_loss@{primary}")) + 0.5 * at("val_loss@copy") + 0.5 * at("val_loss@no-yaw")) / 2.0;
    assert!((at("val_loss") - combined).abs() <= 1e-9 * combined.abs(), "{} vs {combined}", at("val_loss"));
    // Shorter windows over the same flights score differently: the two are not one figure.
    assert_ne!(at(&format!("val_loss@{primary}")), at("val_loss@copy"));
    // The same windows with the yaw rate out of the loss: the same errors, a smaller loss.
    for target in ["roll_deg", "pitch_deg", "yaw_rate_slow_dps"] {
        assert_eq!(at(&format!("val_rmse_{target}@{primary}")), at(&format!("val_rmse_{target}@no-yaw")));
    }
    assert!(at("val_loss@no-yaw") < at(&format!("val_loss@{primary}")));
}

#[test]
fn bad_dataset_lists_are_refused_naming_the_key() {
    let dir = scratch("bad-datasets");
    let data = quick_dataset().to_string_lossy().into_owned();
    let primary = quick_dataset().file_name().unwrap().to_string_lossy().into_owned();
    let cases = [
        (
            format!("[{{ path = {data:?}, weight = 0.0, name = \"b\" }}]"),
            "key `data.extra_datasets[0].weight`: must be finite and > 0".to_owned(),
        ),
        (
            format!("[{{ path = {data:?}, weight = -2.0, name = \"b\" }}]"),
            "key `data.extra_datasets[0].weight`".to_owned(),
        ),
        (
            format!("[{{ path = {data:?}, weight = 2.0 }}]"),
            format!("key `data.extra_datasets[0].name`: \"{primary}\" names another dataset"),
        ),
        (
            format!("[{{ path = {data:?}, weight = 1.0, name = \"b\", window_steps = 50 }}]"),
            "key `loss.warmup_steps`: must be shorter than the windows of data.extra_datasets[0]".to_owned(),
        ),
        (
            format!("[{{ path = {data:?}, weight = 1.0, name = \"b\", target_weights = {{ yaw_deg = 0.0 }} }}]"),
            "key `data.extra_datasets[0].target_weights.yaw_deg`: names no channel of data.targets".to_owned(),
        ),
        (
            format!("[{{ path = {data:?}, weight = 1.0, name = \"b\", target_weights = {{ roll_deg = -1.0 }} }}]"),
            "key `data.extra_datasets[0].target_weights.roll_deg`: must be finite and ≥ 0".to_owned(),
        ),
        (
            format!(
                "[{{ path = {data:?}, weight = 1.0, name = \"b\", target_weights = {{ roll_deg = 0.0, pitch_deg = 0.0, yaw_rate_slow_dps = 0.0 }} }}]"
            ),
            "key `data.extra_datasets[0].target_weights`: leaves every target at weight 0".to_owned(),
        ),
        (
            "[{ path = \"/nonexistent/real\", weight = 1.0 }]".to_owned(),
            "key `data.extra_datasets[0]`: /nonexistent/real is not a datagen dataset".to_owned(),
        ),
    ];
    for (i, (extra, expected)) in cases.iter().enumerate() {
        let case = dir.join(format!("case{i}"));
        std::fs::create_dir_all(&case).unwrap();
        let path = config_with_extra(&case, extra);
        let stderr = String::from_utf8_lossy(&snn_train(&["--config", &path.to_string_lossy()]).stderr).into_owned();
        assert!(stderr.contains(expected.as_str()), "{extra}: {stderr}");
        assert!(!case.join("run").exists(), "{extra}: a run directory was created");
    }
}

/// The last epoch's validation spike rate of each hidden layer, from `metrics.csv`.
fn last_spike_rates(run: &Path) -> Vec<f64> {
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let mut lines = metrics.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let last: Vec<f64> = lines.last().unwrap().split(',').map(|v| v.parse().unwrap()).collect();
    header.iter().zip(&last).filter(|(h, _)| h.starts_with("val_spike_rate_layer")).map(|(_, v)| *v).collect()
}

#[test]
fn the_spike_rate_regulariser_brings_the_rates_down() {
    let (plain, sparse) = (scratch("sparsity-off"), scratch("sparsity-on"));
    // The quick estimator regularises towards 10% by default: off for one run, 2% for the other.
    let with_sparsity = |dir: &Path, lists: &str| {
        let path = config(dir, "");
        let text = std::fs::read_to_string(&path).unwrap() + "[sparsity]\n" + lists;
        std::fs::write(&path, text).unwrap();
        path
    };
    let plain_config = with_sparsity(&plain, "target_rate = []\nexcess_weight = []\n");
    let sparse_config = with_sparsity(&sparse, "target_rate = [0.02]\nexcess_weight = [20.0]\n");
    for c in [&plain_config, &sparse_config] {
        let output = snn_train(&[
            "--config",
            &c.to_string_lossy(),
            "--set",
            "epochs=10",
            "--set",
            "optimizer.learning_rate=0.005",
        ]);
        assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    }
    let (without, with) = (last_spike_rates(&plain.join("run")), last_spike_rates(&sparse.join("run")));
    assert_eq!((without.len(), with.len()), (2, 2), "one rate per hidden layer");
    for (layer, (w, s)) in without.iter().zip(&with).enumerate() {
        assert!(*w > 0.05, "layer {layer}: the unregularised network must spike ({w})");
        assert!(*s < 0.7 * w, "layer {layer}: {s} with the regulariser against {w} without");
    }
}

#[test]
fn corrupt_checkpoints_are_refused_naming_the_file_never_a_panic() {
    let dir = scratch("corrupt-checkpoint");
    let path = config(&dir, "epochs = 1\nmax_batches_per_epoch = 1");
    let output = snn_train(&["--config", &path.to_string_lossy()]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let (latest, _) = checkpoint_paths(&dir.join("run"));
    let good = std::fs::read(&latest).unwrap();
    let resolved = TrainConfig::load(&path, &[]).unwrap();
    let device = resolved.config.backend.device(false);
    // The blocks: magic (8 bytes), then (length u64 LE, bytes) × 3 — run state, model, optimiser.
    let magic = 8;
    let length_at = |block: usize| {
        let mut offset = magic;
        for _ in 0..block {
            offset += 8 + u64::from_le_bytes(good[offset..offset + 8].try_into().unwrap()) as usize;
        }
        offset
    };
    let mut cases: Vec<(&str, Vec<u8>, &str)> = Vec::new();
    let mut huge = good.clone();
    huge[magic..magic + 8].copy_from_slice(&u64::MAX.to_le_bytes());
    cases.push(("a length of u64::MAX", huge, "truncated"));
    cases.push(("cut in the model", good[..length_at(1) + 20].to_vec(), "truncated"));
    // The run state's config replaced by text that is no config: the shape guard cannot
    // run, so Burn is not reached.
    let state_text = std::str::from_utf8(&good[magic + 8..length_at(1)]).unwrap();
    let mut state: toml::Table = toml::from_str(state_text).unwrap();
    state.insert("config".to_owned(), toml::Value::String("not a config".to_owned()));
    let state = toml::to_string(&state).unwrap();
    let mut unreadable = good[..magic].to_vec();
    unreadable.extend((state.len() as u64).to_le_bytes());
    unreadable.extend(state.as_bytes());
    unreadable.extend(&good[length_at(1)..]);
    cases.push(("an unreadable network config", unreadable, "network config"));
    // The model record's bytes scrambled: Burn's own decoder refuses them, or its loader
    // would panic — either way a named error.
    let mut scrambled = good.clone();
    let model_at = length_at(1) + 8;
    for byte in &mut scrambled[model_at + 16..model_at + 200] {
        *byte = byte.wrapping_mul(31).wrapping_add(7);
    }
    cases.push(("a scrambled model record", scrambled, ""));
    for (what, bytes, expected) in cases {
        let broken = dir.join("broken.bin");
        std::fs::write(&broken, bytes).unwrap();
        let error = match load_weights(&broken, &resolved, &device) {
            Ok(_) => panic!("{what}: loaded"),
            Err(e) => e.to_string(),
        };
        assert!(error.contains("broken.bin") && error.contains(expected), "{what}: {error}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
