//! `snn-train`: trains the configured network. A thin CLI over the `snn-train` crate.
//!
//! `snn-train --config configs/est.toml [--resume]`

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use snn_train::config::TrainConfig;
use snn_train::train::{EpochMetrics, Progress, train};

#[derive(Parser)]
#[command(name = "snn-train", version, about = "Train spiking (and ANN baseline) flight networks by BPTT")]
struct Cli {
    /// Training config.
    #[arg(long)]
    config: PathBuf,
    /// Continue the run in the config's `out` directory from its last checkpoint.
    #[arg(long)]
    resume: bool,
    /// Override a config value, e.g. `--set epochs=3`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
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

    fn epoch_done(&self, m: &EpochMetrics, best: bool) {
        let rmse: Vec<String> =
            self.targets.iter().zip(&m.validation_rmse).map(|(t, r)| format!("{t} {r:.3}")).collect();
        self.bar.println(format!(
            "epoch {:>3}: train loss {:.5}, validation loss {:.5}, RMSE {} ({:.1} s){}",
            m.epoch,
            m.train_loss,
            m.validation_loss,
            rmse.join(", "),
            m.wall_s,
            if best { " — best" } else { "" }
        ));
    }
}

fn main() -> ExitCode {
    snn_train::keep_large_allocations();
    let cli = Cli::parse();
    let outcome = TrainConfig::load(&cli.config, &cli.overrides).and_then(|resolved| {
        let bar = ProgressBar::new(0).with_style(
            ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} batches {msg} ({eta} left)")
                .expect("valid template")
                .progress_chars("=> "),
        );
        let progress = Bar { bar, targets: resolved.config.data.targets.clone() };
        let summary = train(&resolved, cli.resume, &progress)?;
        progress.bar.finish_and_clear();
        println!("{}: best epoch {} → {}", resolved.config.name, summary.best_epoch, summary.run_dir.display());
        Ok(())
    });
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error}");
            ExitCode::FAILURE
        }
    }
}
