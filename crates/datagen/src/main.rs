//! `datagen`: flight logs for the spiking controllers. A thin CLI over the `datagen` crate.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use datagen::import::{ImportReport, import};
use datagen::log::FlightLog;
use datagen::mapping::Mapping;
use datagen::replay::{ChannelAgreement, ReplayReport, WARMUP_ROWS, replay};
use datagen::{Error, Result, config};
use snn_infer::stack::StackConfig;

#[derive(Parser)]
#[command(name = "datagen", version, about = "Flight logs: import recorded logs, replay the baseline flight stack")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Convert a recorded log into the canonical flight-log format.
    Import {
        /// The recorded log (CSV).
        recorded: PathBuf,
        /// Import mapping.
        #[arg(long, default_value = "configs/airpulse.toml")]
        mapping: PathBuf,
        /// Baseline stack config (used to undo the gyro wrap and recover the CPG phase).
        #[arg(long, default_value = "configs/stack.toml")]
        stack: PathBuf,
        /// Override a stack config value, e.g. `--set madgwick.beta=0.7`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
        /// Experiment of the mapping to use (default: detected from the log).
        #[arg(long)]
        experiment: Option<String>,
        /// Canonical log to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Run the baseline stack over a canonical log and compare with its onboard values.
    Replay {
        /// Canonical flight log.
        log: PathBuf,
        #[arg(long, default_value = "configs/stack.toml")]
        stack: PathBuf,
        /// Override a stack config value, e.g. `--set pitch_pid.ki=0.7`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
        /// Where to write the replayed log.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error}");
            ExitCode::FAILURE
        }
    }
}

fn load_stack(path: &Path, overrides: &[String]) -> Result<StackConfig> {
    let stack: StackConfig = config::load(path, overrides)?;
    stack.validate().map_err(|e| Error::key(path, e.key, format!("must be {}", e.expected)))?;
    Ok(stack)
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Import { recorded, mapping: mapping_path, stack, overrides, experiment, out } => {
            let stack = load_stack(&stack, &overrides)?;
            let mapping = Mapping::load(&mapping_path)?;
            let (log, report) = import(&recorded, &mapping_path, &mapping, &stack, experiment.as_deref())?;
            log.write(&out)?;
            print_import(&recorded, &out, &report);
        }
        Command::Replay { log, stack: stack_path, overrides, out } => {
            let stack = load_stack(&stack_path, &overrides)?;
            let flight = FlightLog::read(&log)?;
            let (replayed, report) = replay(&flight, &stack)
                .map_err(|e| Error::key(&stack_path, e.key, format!("must be {}", e.expected)))?;
            print_replay(&log, &report);
            if let Some(out) = out {
                replayed.write(&out)?;
                println!("replayed log written to {}", out.display());
            }
        }
    }
    Ok(())
}

fn print_import(recorded: &Path, out: &Path, r: &ImportReport) {
    println!("imported {} → {} ({} experiment)", recorded.display(), out.display(), r.experiment);
    println!(
        "  {} rows from {} IMU samples: {} duplicates dropped, {} without every mapped signal dropped",
        r.rows, r.imu_samples, r.duplicate_samples, r.incomplete_samples
    );
    println!("  {} gaps marked, {} missing 10 ms samples in all", r.gaps, r.missing_samples);
    if let Some(u) = &r.unwrap {
        println!(
            "  gyro wrap undone on {} samples (x {}, y {}, z {}); one-step attitude residual median {:.3}°, p99 {:.3}°",
            u.corrected_samples,
            u.corrected_per_axis[0],
            u.corrected_per_axis[1],
            u.corrected_per_axis[2],
            u.median_residual_deg,
            u.p99_residual_deg
        );
    }
    if let Some(c) = &r.cpg {
        println!(
            "  CPG fit over {} flapping rows: amplitude {:.2}°, centers {}/{} µs, trims {:+.2}/{:+.2}°; \
             pulses exact {:.1}%, within one step {:.1}%, RMSE {:.1} µs",
            c.flapping_rows,
            c.amplitude_deg,
            c.center_us[0],
            c.center_us[1],
            c.trim_deg[0],
            c.trim_deg[1],
            100.0 * c.exact_fraction,
            100.0 * c.within_one_step_fraction,
            c.pulse_rmse_us
        );
    }
}

fn print_replay(log: &Path, report: &ReplayReport) {
    println!("replay of {} (rows after the first {WARMUP_ROWS} and not right after a gap)", log.display());
    let table = |title: &str, channels: &[ChannelAgreement]| {
        println!("{title}");
        println!("  {:<22} {:>6} {:>9} {:>9} {:>7}", "channel", "rows", "RMSE", "max |e|", "corr");
        for c in channels {
            let a = &c.agreement;
            let corr = a.correlation.map_or_else(|| "—".to_owned(), |r| format!("{r:.4}"));
            println!("  {:<22} {:>6} {:>9.3} {:>9.3} {:>7}", c.column.name(), a.rows, a.rmse, a.max_abs_error, corr);
        }
    };
    table("chained (whole stack from the IMU):", &report.chained);
    table("stage (each block fed the logged inputs):", &report.stages);
}
