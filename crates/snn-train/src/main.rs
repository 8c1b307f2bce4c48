//! `snn-train`: trains the configured network. A thin CLI over the `snn-train` crate.
//!
//! `snn-train --config configs/est.toml [--resume]`

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use snn_train::config::TrainConfig;
use snn_train::export::{ExportOptions, PruneAt};
use snn_train::train::{EpochMetrics, Progress, Which, train};

#[derive(Parser)]
#[command(
    name = "snn-train",
    version,
    about = "Train spiking (and ANN baseline) flight networks by BPTT",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    train: TrainArgs,
}

#[derive(clap::Args)]
struct TrainArgs {
    /// Training config (`snn-train --config configs/est.toml` trains it).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Continue the run in the config's `out` directory from its last checkpoint.
    #[arg(long)]
    resume: bool,
    /// Override a config value, e.g. `--set epochs=3`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
}

#[derive(clap::Subcommand)]
enum Command {
    /// Export trained networks to an snn-infer artifact, with a parity vector, and check every
    /// runtime against the trained model.
    Export {
        /// Training config of the estimator.
        #[arg(long)]
        estimator: PathBuf,
        /// Training config of the controller (a cascade); omit to export the estimator alone.
        #[arg(long)]
        controller: Option<PathBuf>,
        /// Which checkpoint of each run: `best` or `latest`.
        #[arg(long, default_value = "best")]
        checkpoint: String,
        /// Flight for the parity vector (default: the first suitable test flight).
        #[arg(long)]
        flight: Option<PathBuf>,
        /// Stack config: the onboard configuration written into the artifact (rate, mounting,
        /// gyro bias, CPG, servos, failsafe).
        #[arg(long, default_value = "configs/stack.toml")]
        stack: PathBuf,
        /// The artifact to write; the parity vector goes beside it (`.parity.csv`).
        #[arg(long)]
        out: PathBuf,
        /// Write the spiking networks in fixed point with weights of this width, for the
        /// integer runtimes (cores without an FPU); checked against the trained networks.
        #[arg(long, value_enum)]
        quantize: Option<snn_train::quantize::Width>,
        /// First remove the hidden neurons whose share of their layer's contribution on the
        /// training data is at most SHARE (0: only those that never fire; without SHARE 1e-4).
        #[arg(long, value_name = "SHARE", num_args = 0..=1)]
        prune: Option<Option<f32>>,
        /// Also write the checked networks as NIR graphs (HDF5): the estimator at PATH, a
        /// cascade's controller beside it as `<PATH stem>.controller.nir`.
        #[arg(long, value_name = "PATH")]
        nir: Option<PathBuf>,
    },
    /// Read a NIR graph (e.g. written by snnTorch's `export_to_nir` or by `export --nir`)
    /// into the starting checkpoint of the config's run, for `export`, `evaluate` and
    /// `--resume` fine-tuning. The config gives the channels, their scales and the layer
    /// sizes the graph must have.
    ImportNir {
        /// The NIR file.
        nir: PathBuf,
        /// Training config the network belongs to (its `out` directory receives the checkpoint).
        #[arg(long)]
        config: PathBuf,
        /// The step the graph's time constants are read at, s (default: the graph's `dt`
        /// metadata, else 0.01, the onboard 100 Hz; snnTorch writes for 1e-4).
        #[arg(long)]
        dt: Option<f64>,
    },
    /// Plot the spike-rate trade-off of training runs (e.g. one network at several
    /// `[sparsity]` targets): each run's best-epoch validation RMSE against its mean spike
    /// rate, as a PNG, and print the table.
    Tradeoff {
        /// The PNG to write.
        #[arg(long)]
        out: PathBuf,
        /// Run directories (each with its metrics.csv).
        #[arg(required = true)]
        runs: Vec<PathBuf>,
    },
    /// The whole job in one command: generate data → import real logs → train → export with
    /// parity checks → evaluate the exported cascades → report. Unchanged stages are skipped.
    Pipeline {
        /// Pipeline config.
        #[arg(long, default_value = "configs/pipeline-quick.toml")]
        config: PathBuf,
        /// Folder of recorded logs to import and evaluate on (e.g. ../shared/data/airpulse).
        #[arg(long)]
        real_logs: Option<PathBuf>,
        /// Override a config value, e.g. `--set evaluation.flights=4`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
        /// Run once per seed (`seed = N` for every network, in `<out>/seed-N/`) and write
        /// `<out>/seeds.md`: every figure per seed, their mean and range.
        #[arg(long, value_delimiter = ',', value_name = "N,N,…")]
        seeds: Vec<u64>,
    },
    /// Write the README's headline table and the results page (docs/results.md) from a
    /// pipeline report's figures, between their `<!-- headline:… -->` / `<!-- results:… -->`
    /// marks; `--check` writes nothing and fails where either differs.
    Results {
        /// A report's figures (`<run>/report/figures.csv`).
        #[arg(long, default_value = "runs/pipeline-quick/report/figures.csv")]
        figures: PathBuf,
        /// How the generated notes name the run.
        #[arg(long, default_value = "the quick start (configs/pipeline-quick.toml, seed 1)")]
        run: String,
        #[arg(long, default_value = "README.md")]
        readme: PathBuf,
        #[arg(long, default_value = "docs/results.md")]
        page: PathBuf,
        /// Compare only: fail where a document differs from what the figures give.
        #[arg(long)]
        check: bool,
    },
    /// How far an exported cascade's outputs move, free-running over a flight, under ±0.5 LSB
    /// IMU noise and under 2^-11 rounding of its scaled inputs, and the share of spike
    /// decisions kept.
    Sensitivity {
        /// Exported cascade (`snn-train export`).
        artifact: PathBuf,
        /// A parity flight (`.flight`) or a canonical flight log (CSV); default: the
        /// artifact's parity flight beside it.
        flight: Option<PathBuf>,
    },
    /// Score a trained network (`--config`: on a split of each of its datasets, and on LOGs),
    /// or an exported cascade (`--artifact`: through snn-infer, on LOGs, against their onboard
    /// Madgwick and PID).
    Evaluate {
        /// Training config of the network (its checkpoint is scored).
        #[arg(long, required_unless_present = "artifact", conflicts_with = "artifact")]
        config: Option<PathBuf>,
        /// Exported cascade (`snn-train export`) to score on LOGs.
        #[arg(long, requires = "logs")]
        artifact: Option<PathBuf>,
        /// Which checkpoint of the run: `best` or `latest`.
        #[arg(long, default_value = "best")]
        checkpoint: String,
        /// Dataset split to score.
        #[arg(long, default_value = "test")]
        split: String,
        /// Stack config (the RLS filter of the scored pitch), with `--artifact`.
        #[arg(long, default_value = "configs/stack.toml")]
        stack: PathBuf,
        /// Segment length of the segment-level RMSE, s, with `--artifact`.
        #[arg(long, default_value_t = 10.0)]
        segment_s: f32,
        /// Rows skipped at the start of each log (the networks' warm-up), s, with `--artifact`.
        #[arg(long, default_value_t = 1.0)]
        warmup_s: f32,
        /// Canonical flight logs (e.g. imported real logs, or a real dataset's `onboard/` files).
        logs: Vec<PathBuf>,
    },
}

/// A line above the bar, or on stderr when the bar is hidden (output not a terminal).
fn say(bar: &ProgressBar, line: String) {
    if bar.is_hidden() {
        eprintln!("{line}");
    } else {
        bar.println(line);
    }
}

struct Bar {
    bar: ProgressBar,
    targets: Vec<String>,
}

impl Progress for Bar {
    fn epoch(&self, epoch: usize, epochs: usize, batches: usize) {
        self.bar.reset();
        self.bar.set_length(batches as u64);
        self.bar.set_prefix(format!("epoch {epoch}/{epochs}"));
    }

    fn batch(&self, done: usize, running_loss: f64) {
        self.bar.set_position(done as u64);
        self.bar.set_message(format!("loss {running_loss:.5}"));
    }

    fn note(&self, line: &str) {
        say(&self.bar, line.to_owned());
    }

    fn epoch_done(&self, m: &EpochMetrics, best: bool) {
        // The pipeline's bar serves several networks and does not know their targets.
        let rmse: Vec<String> = m
            .validation_rmse
            .iter()
            .enumerate()
            .map(|(i, r)| match self.targets.get(i) {
                Some(t) => format!("{t} {r:.3}"),
                None => format!("{r:.3}"),
            })
            .collect();
        let rates: Vec<String> = m.validation_spike_rates.iter().map(|r| format!("{:.1}%", 100.0 * r)).collect();
        let spikes = if rates.is_empty() { String::new() } else { format!(", spikes {}", rates.join(" / ")) };
        say(
            &self.bar,
            format!(
                "epoch {:>3}: train loss {:.5}, validation loss {:.5}, RMSE {}{spikes} ({:.1} s){}",
                m.epoch,
                m.train_loss,
                m.validation_loss,
                rmse.join(", "),
                m.wall_s,
                if best { " — best" } else { "" }
            ),
        );
    }
}

fn main() -> ExitCode {
    snn_train::keep_large_allocations();
    let cli = Cli::parse();
    let outcome = match cli.command {
        Some(Command::Pipeline { config, real_logs, overrides, seeds }) => {
            pipeline(&config, real_logs, overrides, &seeds)
        }
        Some(Command::Tradeoff { out, runs }) => {
            snn_train::lab::report::sparsity_tradeoff(&runs, &out).map(|table| println!("{table}"))
        }
        Some(Command::Evaluate { config, artifact, checkpoint, split, stack, segment_s, warmup_s, logs }) => {
            match (config, artifact) {
                (Some(config), _) => evaluate(&config, &checkpoint, &split, &logs),
                (None, Some(artifact)) => evaluate_artifact(&artifact, &stack, segment_s, warmup_s, &logs),
                (None, None) => unreachable!("clap requires --config or --artifact"),
            }
        }
        Some(Command::Sensitivity { artifact, flight }) => sensitivity(&artifact, flight),
        Some(Command::Results { figures, run, readme, page, check }) => results(&figures, &run, &readme, &page, check),
        Some(Command::ImportNir { nir, config, dt }) => import_nir(&nir, &config, dt),
        Some(Command::Export { estimator, controller, checkpoint, flight, stack, out, quantize, prune, nir }) => {
            let prune = prune.map(|share| PruneAt {
                threshold: share.unwrap_or(snn_train::prune::DEFAULT_CONTRIBUTION_THRESHOLD),
                set_in: (Path::new("snn-train"), "--prune"),
            });
            let options = ExportOptions { flight: flight.as_deref(), quantize, prune, nir: nir.as_deref() };
            export(&estimator, controller.as_deref(), &checkpoint, &stack, &out, options)
        }
        None => match &cli.train.config {
            Some(config) => run_training(config, cli.train.resume, &cli.train.overrides),
            None => Err(snn_train::error::Error::file(
                Path::new("snn-train"),
                "give --config <file> to train, or a subcommand (see --help)",
            )),
        },
    };
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error}");
            ExitCode::FAILURE
        }
    }
}

fn which(config: &Path, checkpoint: &str) -> snn_train::error::Result<Which> {
    match checkpoint {
        "best" => Ok(Which::Best),
        "latest" => Ok(Which::Latest),
        other => Err(snn_train::error::Error::file(
            config,
            format!("--checkpoint must be `best` or `latest`, not {other:?}"),
        )),
    }
}

fn export(
    estimator: &Path,
    controller: Option<&Path>,
    checkpoint: &str,
    stack: &Path,
    out: &Path,
    options: ExportOptions,
) -> snn_train::error::Result<()> {
    if let Some(at) = options.prune {
        snn_train::prune::check_threshold(at.threshold).map_err(|expected| {
            snn_train::error::Error::key(at.set_in.0, at.set_in.1, format!("must be {expected}"))
        })?;
    }
    let which = which(estimator, checkpoint)?;
    let estimator = TrainConfig::load(estimator, &[])?;
    let controller = controller.map(|c| TrainConfig::load(c, &[])).transpose()?;
    let stack_config: snn_infer::stack::StackConfig = datagen::config::load(stack, &[])?;
    let report = snn_train::export::export(&estimator, controller.as_ref(), which, out, &stack_config, options)?;
    println!(
        "{}, its parity vector {} and flight {}",
        report.artifact.display(),
        report.parity.display(),
        snn_train::export::flight_path(&report.artifact).display(),
    );
    println!("{}", snn_train::lab::report::parity_markdown(&report));
    for nir in &report.nir {
        println!("NIR graph {}", nir.display());
    }
    if report.passes() {
        println!(
            "parity: every f32 runtime within {:e} of the trained model{}",
            snn_train::export::PARITY_TOLERANCE,
            if options.quantize.is_some() { ", every fixed-point one within its tolerance" } else { "" }
        );
        Ok(())
    } else {
        Err(snn_train::error::Error::file(
            &report.artifact,
            "parity check failed (table above): a runtime does not compute what the trained model computes; \
             nothing was written",
        ))
    }
}

fn import_nir(nir: &Path, config: &Path, dt: Option<f64>) -> snn_train::error::Result<()> {
    use snn_train::error::Error;
    let resolved = TrainConfig::load(config, &[])?;
    let graph = snn_train::nir::Graph::read(nir)?;
    let dt_s = match (dt, graph.metadata.dt_s) {
        (Some(dt), Some(file)) if dt != file => {
            return Err(Error::file(nir, format!("was written for dt = {file} s (metadata `dt`), not --dt {dt}")));
        }
        (Some(dt), _) if !(dt.is_finite() && dt > 0.0) => {
            return Err(Error::file(Path::new("snn-train"), format!("--dt must be a step > 0 s, not {dt}")));
        }
        (Some(dt), _) => dt,
        (None, file) => file.unwrap_or(snn_train::nir::DEFAULT_DT_S),
    };
    let chain = graph.chain(nir, dt_s)?;
    let device = resolved.config.backend.device(false);
    let imported = snn_train::nir::into_network(nir, &graph, chain, &resolved, &device)?;
    snn_train::train::save_initial(&resolved, &imported.network)?;
    let (exact, leaks) = imported.exact_leaks;
    println!(
        "{} → {}: {} hidden layer(s) {:?} at dt = {dt_s} s; {exact} of {leaks} leaks exact in f32{}",
        nir.display(),
        snn_train::train::checkpoint_path(&resolved.run_dir, Which::Best).display(),
        resolved.config.model.hidden.len(),
        resolved.config.model.hidden,
        if imported.folded_gain > 0.0 {
            format!("; input gains up to 1 ± {:.3e} folded into the weights", imported.folded_gain)
        } else {
            String::new()
        }
    );
    Ok(())
}

fn evaluate(config: &Path, checkpoint: &str, split: &str, logs: &[PathBuf]) -> snn_train::error::Result<()> {
    use datagen::dataset::Split;
    use snn_train::error::Error;
    let which = which(config, checkpoint)?;
    let resolved = TrainConfig::load(config, &[])?;
    let path = snn_train::train::checkpoint_path(&resolved.run_dir, which);
    let split = match split {
        "train" => Split::Train,
        "validation" => Split::Validation,
        "test" => Split::Test,
        other => return Err(Error::file(config, format!("--split must be train, validation or test, not {other:?}"))),
    };
    let device = resolved.config.backend.device(false);
    let model = snn_train::train::load_weights(&path, &resolved, &device)?;
    let targets = &resolved.config.data.targets;
    let row =
        |rmse: &[f64]| targets.iter().zip(rmse).map(|(t, r)| format!("{t} {r:.3}")).collect::<Vec<_>>().join(", ");
    println!("{} ({})", resolved.config.name, path.display());
    for dataset in &resolved.datasets {
        let set = resolved.config.data.load(&resolved.path, dataset, split)?;
        for (flight, reason) in &set.skipped {
            println!("  {}: {flight} not scored: {reason}", dataset.name);
        }
        if set.windows.is_empty() {
            println!("  {}: no {split:?} window", dataset.name);
            continue;
        }
        let scored = snn_train::train::evaluate(&resolved, &model, &set, &device);
        println!("  {}, {:?} split, {} windows: loss {:.5}", dataset.name, split, set.windows.len(), scored.loss);
        println!("    RMSE: {}", row(&scored.rmse));
    }
    let flights: Vec<(String, datagen::log::FlightLog)> = logs
        .iter()
        .map(|p| Ok((p.display().to_string(), datagen::log::FlightLog::read(p)?)))
        .collect::<snn_train::error::Result<_>>()?;
    for (name, result) in snn_train::train::evaluate_flights(&resolved, &model, &flights, &device)? {
        match result {
            Ok(rmse) => println!("  {name}: RMSE {}", row(&rmse)),
            Err(missing) => println!("  {name}: not scored: lacks {missing}, which the network needs"),
        }
    }
    Ok(())
}

fn results(figures: &Path, run: &str, readme: &Path, page: &Path, check: bool) -> snn_train::error::Result<()> {
    use snn_train::lab::results::Outcome;
    let outcomes = snn_train::lab::results::update(figures, run, readme, page, check)?;
    let mut stale = Vec::new();
    for (path, outcome) in [readme, page].into_iter().zip(outcomes) {
        match outcome {
            Outcome::Unchanged => println!("{}: up to date with {}", path.display(), figures.display()),
            Outcome::Written => println!("{}: written from {}", path.display(), figures.display()),
            Outcome::Differs { line } => stale.push(format!("{}: line {line}", path.display())),
        }
    }
    if stale.is_empty() {
        return Ok(());
    }
    Err(snn_train::error::Error::file(
        figures,
        format!(
            "the generated figures differ from {} (run `snn-train results --figures {}` and commit)",
            stale.join(", "),
            figures.display()
        ),
    ))
}

fn sensitivity(artifact: &Path, flight: Option<PathBuf>) -> snn_train::error::Result<()> {
    use snn_train::lab::evaluation::sensitivity;
    let name = artifact.file_stem().map_or_else(|| "cascade".to_owned(), |s| s.to_string_lossy().into_owned());
    let deployed = snn_train::deployment::Deployed::load(&name, artifact)?;
    let flight = flight.unwrap_or_else(|| snn_train::export::flight_path(artifact));
    let samples = sensitivity::flight_samples(&deployed, &flight)?;
    let result = sensitivity::sensitivity(&deployed, &samples)?;
    println!("{} over {} ({} steps)\n", artifact.display(), flight.display(), result.steps);
    print!("{}", snn_train::lab::report::sensitivity_markdown(std::slice::from_ref(&result)));
    Ok(())
}

fn evaluate_artifact(
    artifact: &Path,
    stack: &Path,
    segment_s: f32,
    warmup_s: f32,
    logs: &[PathBuf],
) -> snn_train::error::Result<()> {
    use snn_train::error::Error;
    use snn_train::lab::evaluation::metrics::{Measure, Segments};
    let stack_config: snn_infer::stack::StackConfig = datagen::config::load(stack, &[])?;
    let dt = stack_config.sample_period_s();
    if !(segment_s.is_finite() && segment_s >= dt && warmup_s.is_finite() && warmup_s >= 0.0) {
        return Err(Error::file(artifact, "--segment-s must be at least one step and --warmup-s ≥ 0"));
    }
    let segments = Segments { start: (warmup_s / dt).round() as usize, steps: (segment_s / dt).round() as usize };
    let name = artifact.file_stem().map_or_else(|| "cascade".to_owned(), |s| s.to_string_lossy().into_owned());
    let deployed = snn_train::deployment::Deployed::load(&name, artifact)?;
    let flights: Vec<(String, datagen::log::FlightLog)> = logs
        .iter()
        .map(|p| Ok((p.display().to_string(), datagen::log::FlightLog::read(p)?)))
        .collect::<snn_train::error::Result<_>>()?;
    let scored: Vec<_> = flights.iter().map(|(n, log)| (n.clone(), log, vec![Some(&deployed)])).collect();
    for measure in [Measure::Rmse, Measure::MeanError] {
        let table = snn_train::lab::evaluation::offline::real_log_table(
            std::slice::from_ref(&name),
            &scored,
            &stack_config,
            segments,
            measure,
        )?;
        println!("{}", snn_train::lab::report::table_markdown(&table));
    }
    Ok(())
}

/// Progress of a pipeline run: a line per stage, a bar for flights and training.
struct PipelineBar {
    flights: ProgressBar,
    training: Bar,
}

impl snn_train::lab::pipeline::PipelineProgress for PipelineBar {
    fn stage(&self, name: &str, outcome: snn_train::lab::stage::Outcome) {
        say(&self.training.bar, format!("[{name}] {}", outcome.describe()));
    }

    fn flights(&self, done: usize, total: usize) {
        self.flights.set_length(total as u64);
        self.flights.set_position(done as u64);
        if done == total {
            self.flights.finish_and_clear();
        }
    }

    fn training(&self) -> &dyn Progress {
        &self.training
    }
}

fn pipeline(
    config: &Path,
    real_logs: Option<PathBuf>,
    mut overrides: Vec<String>,
    seeds: &[u64],
) -> snn_train::error::Result<()> {
    if let Some(folder) = real_logs {
        // Relative to where the command runs, not to the config.
        let folder = std::path::absolute(&folder).map_err(|e| snn_train::error::Error::io(&folder, e))?;
        overrides.push(format!("real_logs={}", toml::Value::String(folder.to_string_lossy().into_owned())));
    }
    let loaded = snn_train::lab::pipeline::LoadedPipeline::load(config, &overrides)?;
    let progress = PipelineBar {
        flights: ProgressBar::new(0).with_style(
            ProgressStyle::with_template("dataset [{bar:40}] {pos}/{len} flights ({eta} left)")
                .expect("valid template")
                .progress_chars("=> "),
        ),
        training: Bar { bar: training_bar(), targets: Vec::new() },
    };
    if !seeds.is_empty() {
        let path = snn_train::lab::seeds::run_seeds(&loaded, seeds, &progress)?;
        progress.training.bar.finish_and_clear();
        println!("{}", std::fs::read_to_string(&path).map_err(|e| snn_train::error::Error::io(&path, e))?);
        println!("seeds: {}", path.display());
        return Ok(());
    }
    let summary = snn_train::lab::pipeline::run(&loaded, &progress)?;
    progress.training.bar.finish_and_clear();
    println!("{}", summary.tables);
    println!("report: {}", summary.report.display());
    Ok(())
}

fn training_bar() -> ProgressBar {
    ProgressBar::new(0).with_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} batches {msg} ({eta} left)")
            .expect("valid template")
            .progress_chars("=> "),
    )
}

fn run_training(config: &Path, resume: bool, overrides: &[String]) -> snn_train::error::Result<()> {
    TrainConfig::load(config, overrides).and_then(|resolved| {
        let progress = Bar { bar: training_bar(), targets: resolved.config.data.targets.clone() };
        let summary = train(&resolved, resume, &progress)?;
        progress.bar.finish_and_clear();
        let curves = summary.run_dir.join("curves.png");
        snn_train::lab::report::training_curves(&summary.run_dir.join("metrics.csv"), &curves)?;
        println!(
            "{}: best epoch {} → {} (curves: {})",
            resolved.config.name,
            summary.best_epoch,
            summary.run_dir.display(),
            curves.display()
        );
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    /// Fewer commands than the guide holds (a page per subcommand) means the extraction broke.
    const MIN_DOCUMENTED: usize = 15;

    /// Every `snn-train` command the README and the guide show parses: a renamed or removed flag
    /// breaks this test, not a user following the documentation.
    #[test]
    fn every_documented_command_parses() {
        let workspace = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let (found, refused) = datagen::testing::refused_commands::<super::Cli>(&workspace, "snn-train");
        assert!(found >= MIN_DOCUMENTED, "only {found} documented commands found");
        assert!(refused.is_empty(), "documented commands that do not parse:\n{}", refused.join("\n"));
    }
}
