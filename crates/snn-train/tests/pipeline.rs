//! The pipeline end to end on a tiny config (small networks, 2.5 min of data): every
//! stage's output exists and parses, a re-run skips everything, a changed input redoes
//! exactly the stages downstream of it. With the real logs
//! ([`datagen::testing::airpulse_dir`]) they are imported and evaluated too.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use snn_infer::artifact::NeuronKind;
use snn_train::deployment::Deployed;
use snn_train::lab::evaluation::closed_loop::{Flyer, entries, fly};
use snn_train::lab::pipeline::{LoadedPipeline, PipelineProgress};
use snn_train::lab::stage::{Outcome, StageRecord};
use snn_train::train::{EpochMetrics, Progress};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
}

fn quoted(path: &Path) -> String {
    format!("{:?}", path.to_string_lossy())
}

/// Tiny training configs beside the pipeline config, each extending the repository's.
fn write_configs(dir: &Path, real_logs: Option<&Path>) -> PathBuf {
    let configs = repo().join("configs");
    let networks = [
        ("estimator", "est", "[8, 8]", "[false, true]"),
        ("pitch_controller", "ctrl-pitch", "[8]", "[true]"),
        ("yaw_controller", "ctrl-yaw", "[8]", "[true]"),
        ("pwm_controller", "ctrl-pwm", "[8]", "[true]"),
        ("ann_estimator", "ann-est", "[8, 8]", "[false, true]"),
        ("ann_pitch_controller", "ann-ctrl-pitch", "[8]", "[true]"),
        ("ann_yaw_controller", "ann-ctrl-yaw", "[8]", "[true]"),
    ];
    let mut table = String::from("[networks]\n");
    for (key, name, hidden, recurrent) in networks {
        let file = dir.join(format!("{name}.toml"));
        let text = format!(
            "extends = {}\n[model]\nhidden = {hidden}\nrecurrent = {recurrent}\n",
            quoted(&configs.join(format!("{name}.toml")))
        );
        std::fs::write(&file, text).unwrap();
        table.push_str(&format!("{key} = {}\n", quoted(&file)));
    }
    let real = real_logs.map(|r| format!("real_logs = {}\n", quoted(r))).unwrap_or_default();
    let text = format!(
        "extends = {}\nout = \"run\"\n{real}\
         datagen_overrides = [\"flight_duration_s=30.0\", \"demonstration_minutes=1.0\", \"synthetic_minutes=1.5\"]\n\
         training_overrides = [\"epochs=2\", \"max_batches_per_epoch=2\", \"batch_size=4\", \"data.window_steps=400\", \"data.stride_steps=400\"]\n\
         {table}\n[real_training.warm_start]\nepochs = 2\nfine_tune_epochs = 1\n\n\
         [real_training.augment]\nvariants = 1\nseed = 3\ntilt_max_deg = 15.0\nfrequency_hz = [2.0, 4.5]\n\n[evaluation]\nflights = 1\nflight_s = 15.0\nhover_s = 5.0\nsegment_s = 5.0\nsweep_hz = [2.0, 4.0]\n",
        quoted(&configs.join("pipeline.toml"))
    );
    let path = dir.join("pipeline.toml");
    std::fs::write(&path, text).unwrap();
    path
}

struct Quiet;

impl Progress for Quiet {
    fn epoch(&self, _: usize, _: usize, _: usize) {}
    fn batch(&self, _: usize, _: f64) {}
    fn epoch_done(&self, _: &EpochMetrics, _: bool) {}
    fn note(&self, _: &str) {}
}

impl PipelineProgress for Quiet {
    fn stage(&self, _: &str, _: Outcome) {}
    fn flights(&self, _: usize, _: usize) {}
    fn training(&self) -> &dyn Progress {
        self
    }
}

fn outcomes(records: &[StageRecord]) -> Vec<(String, Outcome)> {
    records.iter().map(|r| (r.name.clone(), r.outcome)).collect()
}

/// Width and height from a PNG's signature and IHDR chunk.
fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{} is not a PNG", path.display());
    assert_eq!(&bytes[12..16], b"IHDR");
    let word = |at: usize| u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap());
    (word(16), word(20))
}

#[test]
fn tiny_pipeline_end_to_end_then_skips_and_redoes_what_changed() {
    let dir = std::env::temp_dir().join(format!("snn-train-test-pipeline-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let real = datagen::testing::airpulse_dir(&repo(), "the real-log stages of tiny_pipeline_end_to_end");
    let config = write_configs(&dir, real.as_deref());

    // The CLI, as the README runs it: the tables end up on stdout.
    let output =
        Command::new(env!("CARGO_BIN_EXE_snn-train")).args(["pipeline", "--config"]).arg(&config).output().unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "pipeline failed: {}\n{stdout}", String::from_utf8_lossy(&output.stderr));
    assert!(stdout.contains("## Estimation and control"), "{stdout}");

    let run = dir.join("run");
    // Dataset and parity flight.
    let manifest = datagen::dataset::Manifest::load(&run.join("data")).unwrap();
    assert_eq!(manifest.flights.len(), 5);
    for flight in &manifest.flights {
        datagen::log::FlightLog::read(&run.join("data").join(&flight.file)).unwrap();
    }
    assert!(datagen::log::FlightLog::read(&run.join("parity-flight.csv")).unwrap().len() >= 2500);
    // Real logs, when given.
    if let Some(real) = &real {
        let count = std::fs::read_dir(real)
            .unwrap()
            .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "csv"))
            .count();
        let imported: Vec<_> = std::fs::read_dir(run.join("real")).unwrap().map(|e| e.unwrap().path()).collect();
        assert_eq!(imported.len(), count);
        for log in imported {
            assert!(!datagen::log::FlightLog::read(&log).unwrap().is_empty());
        }
        // Leave-one-log-out (pipeline.toml: every log): per fold a real dataset holding that
        // log out for test, estimators trained on both datasets, cascades exported; and
        // (pipeline.toml's `all_logs`) the same on every log, none held out, its cascades
        // beside the simulation-only ones.
        let logs = datagen::real::recorded_logs(real).unwrap();
        let names: Vec<String> = logs.iter().map(|l| l.file_name().unwrap().to_string_lossy().into_owned()).collect();
        for held_out_log in names.iter().map(Some).chain([None]) {
            let fold = match held_out_log {
                Some(name) => run.join("folds").join(Path::new(name).file_stem().unwrap()),
                None => run.join("all-logs"),
            };
            let name = held_out_log.cloned().unwrap_or_else(|| "all logs".to_owned());
            let manifest = datagen::dataset::Manifest::load(&fold.join("real")).unwrap();
            let split = |split: datagen::dataset::Split| -> Vec<String> {
                manifest
                    .flights
                    .iter()
                    .filter(|f| f.split == split)
                    .map(|f| f.recorded.as_ref().unwrap().source.clone())
                    .collect()
            };
            let held_out = split(datagen::dataset::Split::Test);
            assert_eq!(held_out, held_out_log.into_iter().cloned().collect::<Vec<_>>(), "{name}");
            assert!(manifest.flights.iter().all(|f| f.group == datagen::dataset::Group::Real));
            // The fold's synthetic flights (pipeline.toml's `real_training.synthetic`, found from
            // this folder) carry the residuals of the other logs, never its own.
            let synthetic = datagen::dataset::Manifest::load(&fold.join("synthetic")).unwrap();
            let sources: Vec<&str> = synthetic.residuals.iter().map(|s| s.log.as_str()).collect();
            let others: Vec<&String> = names.iter().filter(|l| Some(*l) != held_out_log).collect();
            assert_eq!(sources, others, "{name}");
            // Of the training logs only the stroke-velocity one is long enough (≥ 2 × 12 s) for
            // pipeline.toml's validation tail: its last 12 s validate, on real flight.
            let tails = split(datagen::dataset::Split::Validation);
            let expected: Vec<String> =
                others.iter().filter(|l| l.contains("strokvel")).map(|l| l.to_string()).collect();
            assert_eq!(tails, expected, "{name}");
            // One augmented variant (the test config's `[real_training.augment]`) of each
            // training flight, from the fold's training logs only: never of the held-out log.
            let variants: Vec<String> = manifest
                .flights
                .iter()
                .filter(|f| f.recorded.as_ref().unwrap().augmentation.is_some())
                .inspect(|f| assert_eq!(f.split, datagen::dataset::Split::Train, "{name}"))
                .map(|f| f.recorded.as_ref().unwrap().source.clone())
                .collect();
            assert_eq!(variants, others.iter().map(|l| l.to_string()).collect::<Vec<_>>(), "{name}");
            for network in ["est", "ann-est"] {
                let metrics = std::fs::read_to_string(fold.join("train").join(network).join("metrics.csv")).unwrap();
                let header = metrics.lines().next().unwrap();
                assert!(header.contains("val_loss@synthetic"), "{name} {network}");
                assert_eq!(header.contains("val_loss@real"), !expected.is_empty(), "{name} {network}: {header}");
                // The warm start's 2 + 1 epochs, from the simulation-only network's best weights,
                // of the readout only (pipeline.toml's `readout_only`): the hidden layers are the
                // simulation-only network's, bit for bit, and the readout trained — but for the
                // yaw rate, at weight 0 on real and synthetic flights (pipeline.toml), whose
                // row stays the simulation-only network's too.
                assert_eq!(metrics.lines().count(), 1 + 3, "{name} {network}");
                let resolved = snn_train::config::TrainConfig::load(&dir.join(format!("{network}.toml")), &[]).unwrap();
                let device = resolved.config.backend.device(false);
                let weights =
                    |path: &Path| snn_train::train::load_weights(path, &resolved, &device).unwrap().parameters();
                let fold_weights = weights(&fold.join("train").join(network).join("best.bin"));
                let base_weights = weights(&run.join("train").join(network).join("best.bin"));
                let kept = [false, false, true];
                common::assert_only_the_readout_moved(
                    &fold_weights,
                    &base_weights,
                    &kept,
                    &format!("{name} {network}"),
                );
            }
            let cascades: &[&str] = match held_out_log {
                Some(_) => &["snn-pitch", "ann-pitch"],
                None => &["snn-pitch-real", "snn-yaw-real", "ann-pitch-real", "ann-yaw-real"],
            };
            for cascade in cascades {
                let dir = if held_out_log.is_some() { fold.clone() } else { run.join("artifacts") };
                Deployed::load(cascade, &dir.join(format!("{cascade}.snn"))).unwrap();
                let summary = std::fs::read_to_string(dir.join(format!("{cascade}.export.txt"))).unwrap();
                assert!(summary.contains("onboard cascade"), "{cascade}: {summary}");
            }
        }
    }
    // Trained networks: checkpoints and metrics of both epochs.
    for name in ["est", "ctrl-pitch", "ctrl-yaw", "ctrl-pwm", "ann-est", "ann-ctrl-pitch", "ann-ctrl-yaw"] {
        let train = run.join("train").join(name);
        assert!(train.join("best.bin").is_file() && train.join("checkpoint.bin").is_file(), "{name}");
        let best = snn_train::lab::report::best_epoch(&train.join("metrics.csv")).unwrap();
        let rmse = &best.validation_rmse;
        // The estimators' best is of their fine-tune phase (est.toml: 10 epochs after the 2).
        let epochs = if name.ends_with("est") { 3..=12 } else { 1..=2 };
        assert!(epochs.contains(&best.epoch) && !rmse.is_empty() && rmse.iter().all(|(_, v)| v.is_finite()), "{name}");
    }
    // Artifacts: they parse, hold a cascade of 8-neuron layers, and their parity vectors
    // feed the onboard profiler.
    for name in ["snn-pitch", "snn-yaw", "snn-pwm", "ann-pitch", "ann-yaw"] {
        let deployed = Deployed::load(name, &run.join("artifacts").join(format!("{name}.snn"))).unwrap();
        assert_eq!(deployed.spiking(), name.starts_with("snn"));
        let artifact = deployed.artifact().unwrap();
        // pipeline.toml prunes: the parity table says to what.
        let summary = std::fs::read_to_string(run.join("artifacts").join(format!("{name}.export.txt"))).unwrap();
        assert!(summary.contains("Pruned at a contribution share of 0.0001"), "{summary}");
        let (estimator, controller) =
            (artifact.estimator().unwrap().hidden_neurons(), artifact.controller().unwrap().hidden_neurons());
        assert!((2..=16).contains(&estimator) && (1..=8).contains(&controller), "{estimator}, {controller}");
        assert!(summary.contains(&format!("| estimator | 8 → {}", artifact.estimator().unwrap().layers()[0].neurons)));
        assert!(snn_train::lab::onboard::parity_rows(&deployed, 1000).unwrap().len() > 1000);
        assert!(summary.contains("onboard cascade"), "{summary}");
        // The spiking ones also as NIR graphs of the networks checked (pruned); an ANN has none.
        let graphs = snn_train::export::nir_paths(&run.join("artifacts").join(format!("{name}.nir")), 2);
        for (graph, hidden) in graphs.iter().zip([estimator, controller]) {
            assert_eq!(graph.exists(), name.starts_with("snn"), "{}", graph.display());
            if graph.exists() {
                let graph = snn_train::nir::Graph::read(graph).unwrap();
                let chain = graph.chain(Path::new("nir"), 0.01).unwrap();
                assert_eq!(chain.layers.iter().map(|l| l.threshold.len()).sum::<usize>(), hidden);
            }
        }
    }
    // The fixed-point cascades: exported where they follow the trained ones closely enough
    // (their parity table says which), else reported and not deployed.
    // The cascade to fly on a core without an FPU, retrained on every real log, is one of them.
    let fixed_point: &[&str] = match &real {
        Some(_) => &["snn-pitch-int16", "snn-yaw-int16", "snn-pitch-int8", "snn-pitch-real-int16"],
        None => &["snn-pitch-int16", "snn-yaw-int16", "snn-pitch-int8"],
    };
    for name in fixed_point {
        let summary = std::fs::read_to_string(run.join("artifacts").join(format!("{name}.export.txt"))).unwrap();
        assert!(summary.contains("fixed event-driven SNN"), "{summary}");
        let path = run.join("artifacts").join(format!("{name}.snn"));
        assert_eq!(path.exists(), !summary.contains("Not deployed"), "{name}");
        if path.exists() {
            let deployed = Deployed::load(name, &path).unwrap();
            assert_eq!(deployed.artifact().unwrap().estimator().unwrap().kind, NeuronKind::FixedSpiking);
        }
    }
    // The baseline and a cascade flying the same planned flight meet the same pilot: the same
    // references, the same robot at take-off.
    let dataset = datagen::dataset::DatasetConfig::load(&repo().join("configs/datagen.toml")).unwrap();
    let entry = &entries("pitch_steps", 1, 10.0, 3.25, 5)[0];
    let snn = Deployed::load("snn-pitch", &run.join("artifacts/snn-pitch.snn")).unwrap();
    let baseline = fly(&dataset, entry, Flyer::Baseline).unwrap();
    let network = fly(&dataset, entry, Flyer::Network(&snn)).unwrap();
    use datagen::log::Column;
    assert_eq!(baseline.labelled.get(Column::RefPitch), network.labelled.get(Column::RefPitch));
    assert_eq!(baseline.labelled.get(Column::TrueYaw).unwrap()[0], network.labelled.get(Column::TrueYaw).unwrap()[0]);
    assert_ne!(baseline.pulses_us, network.pulses_us);

    // The report: every table, and every plot a real PNG.
    let report = std::fs::read_to_string(run.join("report/report.md")).unwrap();
    for title in [
        "## Stages",
        "## Training",
        "## Export parity",
        "### Offline replay on held-out flights",
        "### Closed loop in the simulator",
        "#### Pitch steps",
        "#### Yaw steps",
        "#### Yaw drift over a hover",
        "## Flapping-frequency generalisation",
        "| 2.00 |",
        "| 4.00 |",
        "## Onboard cost",
        "## Sensitivity to the sensor's resolution",
        "| snn-pitch | ±0.5 LSB noise |",
        "| ann-pitch | 2^-11 rounding |",
    ] {
        assert!(report.contains(title), "report lacks {title:?}:\n{report}");
    }
    assert_eq!(report.contains("### Real flight logs"), real.is_some());
    assert_eq!(report.contains("### Real flight logs: mean error"), real.is_some());
    assert_eq!(report.contains("SNN (real + sim, log held out)"), real.is_some());
    // The cascades retrained on every log: scored everywhere, apart on the real logs.
    assert_eq!(report.contains("| SNN real + sim |"), real.is_some());
    assert_eq!(report.contains("SNN real + sim (all logs, this one trained on)"), real.is_some());
    assert_eq!(report.contains("**snn-yaw-real**"), real.is_some());
    assert_eq!(report.contains("**snn-pitch-real-int16**"), real.is_some());
    for plot in ["estimates", "offsets", "tracking-pitch", "tracking-yaw", "sweep", "cost"] {
        let (width, height) = png_size(&run.join(format!("report/{plot}.png")));
        assert!(width >= 800 && height >= 300, "{plot}: {width}×{height}");
    }
    // Each trained network's curves, linked from the report: loss, a panel per target, and
    // for a spiking network its spike rates.
    let curves: Vec<&str> = report.match_indices("(training-").map(|(at, _)| &report[at + 1..]).collect();
    assert!(curves.len() >= 4, "{report}");
    for link in curves {
        let file = &link[..link.find(')').unwrap()];
        let (width, height) = png_size(&run.join("report").join(file));
        let panels = if file.contains("ann-") { 2 } else { 3 };
        assert!(width == 1000 && height >= panels * 300, "{file}: {width}×{height}");
    }

    // The README's headline and the results page from the report's figures, as CI checks the
    // quick start's: written once, then up to date (copies of the repository's documents).
    if real.is_some() {
        let (readme, page) = (dir.join("README.md"), dir.join("results.md"));
        std::fs::copy(repo().join("README.md"), &readme).unwrap();
        std::fs::copy(repo().join("docs/results.md"), &page).unwrap();
        let results = |check: bool| {
            let mut command = Command::new(env!("CARGO_BIN_EXE_snn-train"));
            command.args(["results", "--figures"]).arg(run.join("report/figures.csv"));
            command.arg("--readme").arg(&readme).arg("--page").arg(&page);
            if check {
                command.arg("--check");
            }
            command.output().unwrap()
        };
        let stale = results(true);
        assert!(!stale.status.success(), "the committed headline is not the tiny run's");
        assert!(String::from_utf8_lossy(&stale.stderr).contains("README.md: line"), "{stale:?}");
        let written = results(false);
        assert!(written.status.success(), "{}", String::from_utf8_lossy(&written.stderr));
        assert!(results(true).status.success());
        let headline = std::fs::read_to_string(&readme).unwrap();
        assert!(headline.contains("| pitch-step tracking, closed loop (°) |"), "{headline}");
    }

    // An exported cascade scored on a canonical log through snn-infer, as `evaluate --artifact`
    // runs it: estimation against the log's Madgwick, the pitch offset the controller drives,
    // not the yaw offset it does not.
    let evaluate = |log: &Path| {
        Command::new(env!("CARGO_BIN_EXE_snn-train"))
            .current_dir(repo())
            .args(["evaluate", "--artifact"])
            .arg(run.join("artifacts/snn-pitch.snn"))
            .arg(log)
            .output()
            .unwrap()
    };
    let output = evaluate(&run.join("parity-flight.csv"));
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    for row in [
        "| Estimation | Roll |",
        "| Estimation | Pitch (RLS-filtered) |",
        "| Estimation | Yaw (from yaw rate, re-anchored per segment) |",
        "| Control | Pitch offset |",
    ] {
        assert!(stdout.contains(row), "{row} missing:\n{stdout}");
    }
    assert!(!stdout.contains("| Yaw offset |"), "{stdout}");
    // Both measures: the RMSE table, then the mean error (bias) one.
    let rmse = stdout.find("| snn-pitch RMSE (°) |").expect("an RMSE table");
    let bias = stdout.find("| snn-pitch mean error (°) |").expect("a mean-error table");
    assert!(rmse < bias, "{stdout}");
    let output = evaluate(Path::new("/nonexistent/log.csv"));
    assert!(!output.status.success());
    assert!(String::from_utf8_lossy(&output.stderr).contains("/nonexistent/log.csv"));

    // `sensitivity` of an exported cascade over its parity flight (the default) and over a
    // canonical log; a file that is neither is refused by name.
    let sensitivity = |flight: Option<&Path>| {
        let mut command = Command::new(env!("CARGO_BIN_EXE_snn-train"));
        command.current_dir(repo()).arg("sensitivity").arg(run.join("artifacts/snn-pitch.snn"));
        command.args(flight).output().unwrap()
    };
    for flight in [None, Some(run.join("parity-flight.csv"))] {
        let output = sensitivity(flight.as_deref());
        let stdout = String::from_utf8_lossy(&output.stdout);
        assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
        for row in ["| snn-pitch | ±0.5 LSB noise |", "| snn-pitch | 2^-11 rounding |", "offset_pitch_deg (°)"] {
            assert!(stdout.contains(row), "{row} missing:\n{stdout}");
        }
    }
    let output = sensitivity(Some(&run.join("artifacts/snn-pitch.snn")));
    assert!(!output.status.success());
    assert!(
        String::from_utf8_lossy(&output.stderr).contains("snn-pitch.snn"),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );

    // Unchanged: everything is skipped.
    let loaded = LoadedPipeline::load(&config, &[]).unwrap();
    let again = snn_train::lab::pipeline::run(&loaded, &Quiet).unwrap();
    assert!(again.stages.iter().all(|s| s.outcome == Outcome::Skipped), "{:?}", outcomes(&again.stages));
    assert_eq!(again.tables, report);

    // A stage interrupted after it started (no `.done`) is resumed with the same inputs,
    // and what depends on it stays valid.
    std::fs::remove_file(run.join("stages/train-est.done")).unwrap();
    let resumed = snn_train::lab::pipeline::run(&loaded, &Quiet).unwrap();
    let touched: Vec<(String, Outcome)> =
        outcomes(&resumed.stages).into_iter().filter(|(_, o)| *o != Outcome::Skipped).collect();
    assert_eq!(touched, [("train-est".to_owned(), Outcome::Resumed)]);

    // A changed evaluation redoes the report only; a changed controller config its training,
    // its exports and the report.
    let loaded = LoadedPipeline::load(&config, &["evaluation.flight_s=16.0".into()]).unwrap();
    let changed = snn_train::lab::pipeline::run(&loaded, &Quiet).unwrap();
    let ran: Vec<String> =
        changed.stages.iter().filter(|s| s.outcome != Outcome::Skipped).map(|s| s.name.clone()).collect();
    assert_eq!(ran, ["report"]);
    let pitch = dir.join("ctrl-pitch.toml");
    let text = std::fs::read_to_string(&pitch).unwrap();
    std::fs::write(&pitch, format!("{text}[optimizer]\nlearning_rate = 2e-3\n")).unwrap();
    let changed = snn_train::lab::pipeline::run(&LoadedPipeline::load(&config, &[]).unwrap(), &Quiet).unwrap();
    let ran: Vec<String> =
        changed.stages.iter().filter(|s| s.outcome != Outcome::Skipped).map(|s| s.name.clone()).collect();
    let mut expected: Vec<String> =
        ["train-ctrl-pitch", "export-snn-pitch", "export-snn-pitch-int16", "export-snn-pitch-int8"]
            .map(String::from)
            .into();
    if let Some(real) = &real {
        // The folds and the all-logs cascade fly the same pitch controller.
        for log in datagen::real::recorded_logs(real).unwrap() {
            expected.push(format!("fold-{}-export-snn-pitch", log.file_stem().unwrap().to_string_lossy()));
        }
        expected.extend(["export-snn-pitch-real", "export-snn-pitch-real-int16"].map(String::from));
    }
    expected.push("report".to_owned());
    assert_eq!(ran, expected);

    // Another synthetic config for the folds (another file; then the same file, its residual
    // scale changed) redoes each fold's synthetic flights, its two estimators and their
    // exports, the same for the all-logs retraining, and the report; nothing else.
    if let Some(real) = &real {
        let mut expected: Vec<String> = Vec::new();
        for log in datagen::real::recorded_logs(real).unwrap() {
            let stem = log.file_stem().unwrap().to_string_lossy().into_owned();
            for stage in ["synthetic", "train-est", "export-snn-pitch", "train-ann-est", "export-ann-pitch"] {
                expected.push(format!("fold-{stem}-{stage}"));
            }
        }
        expected.extend(
            [
                "all-logs-synthetic",
                "all-logs-train-est",
                "export-snn-pitch-real",
                "export-snn-yaw-real",
                "export-snn-pitch-real-int16",
                "all-logs-train-ann-est",
                "export-ann-pitch-real",
                "export-ann-yaw-real",
            ]
            .map(String::from),
        );
        expected.push("report".to_owned());
        let scaled = dir.join("datagen-scaled.toml");
        let overrides = [format!("real_training.synthetic = {}", quoted(&scaled))];
        let base = quoted(&repo().join("configs/datagen-residual.toml"));
        for scale in [0.5, 0.7] {
            std::fs::write(&scaled, format!("extends = {base}\n[residual]\nscale = {scale}\n")).unwrap();
            let loaded = LoadedPipeline::load(&config, &overrides).unwrap();
            let changed = snn_train::lab::pipeline::run(&loaded, &Quiet).unwrap();
            let ran: Vec<String> =
                changed.stages.iter().filter(|s| s.outcome != Outcome::Skipped).map(|s| s.name.clone()).collect();
            assert_eq!(ran, expected, "scale {scale}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_pipeline_configs_are_refused_naming_the_key() {
    let dir = std::env::temp_dir().join(format!("snn-train-test-pipeline-bad-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let config = write_configs(&dir, None);
    let refused = |overrides: &[&str], key: &str| {
        let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        let error = LoadedPipeline::load(&config, &overrides).unwrap_err().to_string();
        assert!(error.contains(key), "{overrides:?}: {error}");
    };
    refused(&["evaluation.segment_s=0.0"], "evaluation.segment_s");
    refused(&["evaluation.sweep_hz=[]"], "evaluation.sweep_hz");
    refused(&["evaluation.flights=0"], "evaluation.flights");
    refused(&["real_logs=\"/nonexistent/airpulse\""], "real_logs");
    refused(&["networks.unknown=\"x.toml\""], "unknown");
    refused(&["real_training.weight=0.0"], "real_training.weight");
    refused(&["real_training.window_steps=0"], "real_training.window_steps");
    refused(&["real_training.synthetic=\"/nonexistent/datagen.toml\""], "real_training.synthetic");
    refused(&["real_training.validation_tail_s=-1.0"], "real_training.validation_tail_s");
    refused(&["real_training.warm_start.epochs=0"], "key `real_training.warm_start.epochs`: must be ≥ 1");
    refused(
        &["real_training.augment.frequency_hz=[4.5, 2.0]"],
        "key `real_training.augment`: frequency_hz = [4.5, 2]: expected 0 < low ≤ high",
    );
    refused(&["real_training.augment.tilt_deg=5.0"], "tilt_deg");
    refused(&["real_training.warm_start.learning_rate_scale=0.0"], "real_training.warm_start.learning_rate_scale");
    refused(
        &["real_training.target_weights.yaw_deg=0.0"],
        "key `real_training.target_weights.yaw_deg`: names no target of the estimators",
    );
    refused(
        &["real_training.teacher_targets=[\"yaw_rate_slow_dps\", \"yaw_deg\"]"],
        "key `real_training.teacher_targets[1]`: names no target of the estimators",
    );
    refused(
        &["real_training.synthetic_target_weights.yaw_deg=0.0"],
        "key `real_training.synthetic_target_weights.yaw_deg`: names no target of the estimators",
    );
    refused(
        &["real_training.synthetic_target_weights.roll_deg=-1.0"],
        "key `real_training.synthetic_target_weights.roll_deg`: must be finite and ≥ 0",
    );
    refused(
        &["real_training.target_weights.pitch_deg=-1.0"],
        "key `real_training.target_weights.pitch_deg`: must be finite and ≥ 0",
    );
    refused(
        &[
            "real_training.target_weights={ roll_deg = 0.0, pitch_deg = 0.0, yaw_rate_slow_dps = 0.0, yaw_rate_target_dps = 0.0 }",
        ],
        "key `real_training.target_weights`: leaves every target at weight 0",
    );
    // A tail shorter than a real window (1000 rows, 10 s) is refused before any work.
    let overrides = vec!["real_training.validation_tail_s=5.0".to_owned()];
    let loaded = LoadedPipeline::load(&config, &overrides).unwrap();
    let error = snn_train::lab::pipeline::run(&loaded, &Quiet).unwrap_err().to_string();
    assert!(error.contains("real_training.validation_tail_s") && error.contains("at least a window: 10 s"), "{error}");
    assert!(!dir.join("run").join("data").exists());
    refused(&["export.prune_threshold=1.5"], "key `export.prune_threshold`: must be a contribution share in [0, 1)");
    refused(&["export.prune_threshold=-0.1"], "export.prune_threshold");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_sparsity_tradeoff_plots_each_runs_best_epoch() {
    let dir = std::env::temp_dir().join(format!("snn-train-test-tradeoff-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let header = "epoch,phase,train_loss,val_loss,val_rmse_roll_deg,val_rmse_yaw_rate_slow_dps,val_spike_rate_layer0,val_spike_rate_layer1,wall_s";
    let runs = [
        // Best: epoch 2 (lowest validation loss), 20% and 10% spikes → 15% mean.
        ("est-0.10", "1,1,0.5,0.4,5.0,12.0,0.3,0.2,1.0\n2,1,0.3,0.2,4.0,10.0,0.2,0.1,1.0\n"),
        // A fine-tune phase: its best counts, though its loss is higher than phase one's.
        ("est-off", "1,1,0.2,0.1,3.0,9.0,0.4,0.4,1.0\n2,2,0.3,0.3,2.5,8.0,0.4,0.3,1.0\n"),
    ];
    let mut dirs = Vec::new();
    for (name, rows) in runs {
        let run = dir.join(name);
        std::fs::create_dir_all(&run).unwrap();
        std::fs::write(run.join("metrics.csv"), format!("{header}\n{rows}")).unwrap();
        dirs.push(run);
    }
    let png = dir.join("tradeoff.png");
    let table = snn_train::lab::report::sparsity_tradeoff(&dirs, &png).unwrap();
    assert!(table.contains("| est-0.10 | 2 | 20.0% / 10.0% | roll_deg 4.000, yaw_rate_slow_dps 10.000 |"), "{table}");
    assert!(table.contains("| est-off | 2 | 40.0% / 30.0% | roll_deg 2.500, yaw_rate_slow_dps 8.000 |"), "{table}");
    // One panel per target channel, stacked.
    assert_eq!(png_size(&png), (1000, 600));
    // A ReLU run has no spike rates to plot.
    let relu = dir.join("ann");
    std::fs::create_dir_all(&relu).unwrap();
    std::fs::write(relu.join("metrics.csv"), "epoch,train_loss,val_loss,val_rmse_roll_deg,wall_s\n1,0.1,0.1,3.0,1.0\n")
        .unwrap();
    let error = snn_train::lab::report::sparsity_tradeoff(&[relu], &dir.join("relu.png")).unwrap_err().to_string();
    assert!(error.contains("has no spike rates"), "{error}");
    assert!(!dir.join("relu.png").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_pipeline_over_two_seeds_reports_each_seed_and_their_spread() {
    let dir = std::env::temp_dir().join(format!("snn-train-test-seeds-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let config = write_configs(&dir, None);
    let pipeline = |seeds: &str| {
        Command::new(env!("CARGO_BIN_EXE_snn-train"))
            .args(["pipeline", "--seeds", seeds, "--config"])
            .arg(&config)
            .output()
            .unwrap()
    };
    let output = pipeline("1,2");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{}\n{stdout}", String::from_utf8_lossy(&output.stderr));
    let seeds = std::fs::read_to_string(dir.join("run/seeds.md")).unwrap();
    assert!(stdout.contains(&seeds), "seeds.md is printed");
    assert!(seeds.contains("| Instance | Signal | Column | seed 1 | seed 2 | mean | range |"), "{seeds}");
    assert!(seeds.contains("## Offline replay on held-out flights (RMSE (°))"), "{seeds}");
    assert!(seeds.contains("## Sensitivity (RMS change)"), "{seeds}");
    // Each seed's run is a whole pipeline of its own, trained at its seed: their figures differ.
    for seed in ["seed-1", "seed-2"] {
        let figures = snn_train::lab::seeds::read_figures(&dir.join("run").join(seed).join("report/figures.csv"));
        assert!(!figures.unwrap().is_empty(), "{seed}");
    }
    let spread = seeds
        .lines()
        .filter(|l| l.starts_with("| Pitch-offset | Roll | SNN |"))
        .map(|l| l.trim_end_matches(" |").rsplit(" | ").next().unwrap().parse::<f64>().unwrap())
        .next()
        .expect("the offline SNN roll row");
    assert!(spread > 0.0, "two seeds gave the same SNN:\n{seeds}");
    // A seed named twice is refused before anything runs.
    let output = pipeline("3,3");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success() && stderr.contains("--seeds") && stderr.contains("seed 3 twice"), "{stderr}");
    assert!(!dir.join("run/seed-3").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}
