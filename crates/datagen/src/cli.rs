//! The `datagen` command line: flight logs for the spiking controllers, thin over this crate.
//! The binary parses and runs it; tests run it in process ([`Cli`], [`run`]).

use std::path::{Path, PathBuf};

use crate::calibration::{self, Statistics, pooled, statistics};
use crate::dataset::{self, DatasetConfig};
use crate::import::{GainSource, ImportOptions, ImportReport, import, import_with};
use crate::log::FlightLog;
use crate::mapping::Mapping;
use crate::replay::{ChannelAgreement, ReplayReport, Start, WARMUP_ROWS, replay};
use crate::residual::ResidualLibrary;
use crate::validation::{Validation, Verdict};
use crate::{Error, Result, config};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use snn_infer::stack::StackConfig;

/// The command line.
#[derive(Parser)]
#[command(name = "datagen", version, about = "Flight logs: import recorded logs, replay the baseline flight stack")]
pub struct Cli {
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
        /// Experiment of the mapping to use (default: chosen by agreement with the replay).
        #[arg(long)]
        experiment: Option<String>,
        /// Write the log even when mapped columns disagree with the replayed stack (they
        /// are printed as warnings).
        #[arg(long)]
        accept_mismatch: bool,
        /// Canonical log to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Fly and label a dataset of demonstration and synthetic flights.
    Generate {
        /// Dataset config.
        #[arg(long, default_value = "configs/datagen.toml")]
        config: PathBuf,
        /// Override a dataset config value, e.g. `--set residual.scale=1.0`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
        /// Recorded logs (files, or folders of `*.csv`) to cut the residuals of
        /// `[residual]` from.
        #[arg(long, value_name = "LOG_OR_DIR", num_args = 1..)]
        residuals: Vec<PathBuf>,
        /// Import mapping of the residuals' logs.
        #[arg(long, default_value = "configs/airpulse.toml")]
        mapping: PathBuf,
        /// Dataset directory (created; an interrupted run in it is finished).
        #[arg(long)]
        out: PathBuf,
    },
    /// Build the real dataset: every recorded log of a folder imported and labelled by the
    /// baseline stack replayed over its IMU, one flight per log, split by log.
    Real {
        /// Folder of recorded logs (`*.csv`).
        #[arg(long)]
        logs: PathBuf,
        /// Import mapping.
        #[arg(long, default_value = "configs/airpulse.toml")]
        mapping: PathBuf,
        /// Baseline stack config (import and labels).
        #[arg(long, default_value = "configs/stack.toml")]
        stack: PathBuf,
        /// A log (file name) for the validation split; repeatable.
        #[arg(long)]
        validation: Vec<String>,
        /// A log (file name) for the test split, never trained on; repeatable.
        #[arg(long)]
        test: Vec<String>,
        /// The last this many seconds of every training log at least twice as long become a
        /// validation flight of their own (0: none).
        #[arg(long, default_value_t = 0.0)]
        validation_tail_s: f32,
        /// Exact-label variants of every training flight: a TOML file of the keys of
        /// `crate::augment::AugmentConfig` (variants, seed, tilt_max_deg, heading_max_deg,
        /// gyro_bias_dps, acc_bias_g, gain_error, noise_lsb, frequency_hz).
        #[arg(long)]
        augment: Option<PathBuf>,
        /// Leave out logs that cannot be trained on (listed) instead of failing.
        #[arg(long)]
        skip_unusable: bool,
        /// Dataset directory (created).
        #[arg(long)]
        out: PathBuf,
    },
    /// Compare the simulator with the real logs: the same statistics on both, side by side.
    Calibrate {
        /// Dataset config (its simulator and demonstration scenarios are flown; with
        /// `[residual]` on, the residuals are cut from the calibration logs only).
        #[arg(long, default_value = "configs/datagen.toml")]
        config: PathBuf,
        /// Override a dataset config value, e.g. `--set residual.scale=1.0`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
        /// Folder of recorded logs to compare with.
        #[arg(long, default_value = "../shared/data/airpulse")]
        real: PathBuf,
        /// Import mapping of the recorded logs.
        #[arg(long, default_value = "configs/airpulse.toml")]
        mapping: PathBuf,
        /// Simulated flights per demonstration scenario (16: with 4 the tracking RMSEs move
        /// by ±15% from one random stream to another).
        #[arg(long, default_value_t = 16)]
        flights: usize,
        /// Logs (file names or stems) the simulator was calibrated on; the others are
        /// reported as held out (default: every log counts as a calibration log).
        #[arg(long = "calibrate-on", value_name = "LOG", num_args = 1..)]
        calibrate_on: Vec<String>,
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
        /// Start the attitude filter level (as simulated flights were labelled) instead of
        /// at the first row's logged attitude.
        #[arg(long)]
        start_level: bool,
        /// Where to write the replayed log.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

fn load_stack(path: &Path, overrides: &[String]) -> Result<StackConfig> {
    let stack: StackConfig = config::load(path, overrides)?;
    stack.validate().map_err(|e| Error::key(path, e.key, format!("must be {}", e.expected)))?;
    Ok(stack)
}

/// Runs a parsed command line; what it reports goes to stdout, progress to stderr.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Import { recorded, mapping: mapping_path, stack, overrides, experiment, accept_mismatch, out } => {
            let stack = load_stack(&stack, &overrides)?;
            let mapping = Mapping::load(&mapping_path)?;
            let options = ImportOptions { experiment: experiment.as_deref(), accept_mismatch };
            let (log, report) = import_with(&recorded, &mapping_path, &mapping, &stack, options)?;
            log.write(&out)?;
            print_import(&recorded, &out, &report);
        }
        Command::Generate { config, overrides, residuals, mapping, out } => {
            let mut resolved = DatasetConfig::load_with(&config, &overrides)?;
            if resolved.dataset.residual.is_on() {
                let mut logs = Vec::new();
                for path in &residuals {
                    if path.is_dir() {
                        logs.extend(crate::real::recorded_logs(path)?);
                    } else {
                        logs.push(path.clone());
                    }
                }
                let library = ResidualLibrary::from_recorded(
                    &logs,
                    &mapping,
                    &Mapping::load(&mapping)?,
                    &resolved.stack,
                    &resolved.dataset.residual,
                )?;
                for source in &library.sources {
                    println!("residuals: {} segments from {}", source.segments, source.log);
                }
                resolved = resolved.with_residuals(library);
            } else if !residuals.is_empty() {
                return Err(Error::key(&config, "residual.scale", "must be > 0 for --residuals to be used"));
            }
            let bar = ProgressBar::new(dataset::plan(&resolved).len() as u64).with_style(
                ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} flights ({eta} left)")
                    .expect("valid template")
                    .progress_chars("=> "),
            );
            bar.set_prefix("generating");
            let summary = dataset::generate(&config, &resolved, &out, &|done, _| bar.set_position(done as u64))?;
            bar.finish_and_clear();
            println!(
                "{}: {} flights, {:.1} min of flight ({} reused from an interrupted run) in {:.2} s: {:.0}× real time",
                out.display(),
                summary.flights,
                summary.minutes,
                summary.reused,
                summary.wall_s,
                summary.real_time_factor()
            );
        }
        Command::Real { logs, mapping, stack, validation, test, validation_tail_s, augment, skip_unusable, out } => {
            let stack = load_stack(&stack, &[])?;
            let augment = augment.as_deref().map(crate::augment::load).transpose()?;
            let split = crate::real::RealSplit { validation, test, validation_tail_s, augment };
            let summary = crate::real::build(&logs, &mapping, &stack, &split, skip_unusable, &out)?;
            for unusable in &summary.skipped {
                eprintln!("skipped {}: {}", unusable.log.display(), unusable.reason);
            }
            for (log, experiment, split) in &summary.flights {
                println!("  {log}: {experiment} experiment, {split:?} split");
            }
            let g = &summary.generation;
            println!(
                "{}: {} real flights, {:.1} min of flight ({} reused from an interrupted run)",
                out.display(),
                g.flights,
                g.minutes,
                g.reused
            );
        }
        Command::Calibrate { config, overrides, real, mapping: mapping_path, flights, calibrate_on } => {
            let mut resolved = DatasetConfig::load_with(&config, &overrides)?;
            let mapping = Mapping::load(&mapping_path)?;
            let dt = f64::from(resolved.stack.sample_period_s());
            let recorded = crate::real::recorded_logs(&real)?;
            let stem = |p: &Path| p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            let named = |p: &Path, name: &str| stem(p) == name || p.file_name().is_some_and(|f| f == name);
            if let Some(unknown) = calibrate_on.iter().find(|n| !recorded.iter().any(|p| named(p, n))) {
                return Err(Error::file(&real, format!("--calibrate-on {unknown}: no such .csv log here")));
            }
            let is_calibration = |p: &Path| calibrate_on.is_empty() || calibrate_on.iter().any(|n| named(p, n));
            let mut columns: Vec<RealLog> = Vec::new();
            for path in &recorded {
                let (log, _) = import(path, &mapping_path, &mapping, &resolved.stack, None)?;
                let stats =
                    statistics(&log, dt).ok_or_else(|| Error::file(path, "too few flapping rows to compare"))?;
                columns.push(RealLog { name: stem(path), calibration: is_calibration(path), stats });
            }
            if resolved.dataset.residual.is_on() {
                let on: Vec<PathBuf> = recorded.iter().filter(|p| is_calibration(p)).cloned().collect();
                let residual = resolved.dataset.residual;
                let library = ResidualLibrary::from_recorded(&on, &mapping_path, &mapping, &resolved.stack, &residual)?;
                resolved = resolved.with_residuals(library);
            }
            let simulated: Vec<Statistics> = dataset::demonstration_flights(&resolved, flights)
                .iter()
                .filter_map(|entry| statistics(&dataset::generate_flight(&resolved, entry), dt))
                .collect();
            let sim_pooled = pooled(&simulated);
            print_calibration(&columns, &sim_pooled, simulated.len());
        }
        Command::Replay { log, stack: stack_path, overrides, start_level, out } => {
            let stack = load_stack(&stack_path, &overrides)?;
            let flight = FlightLog::read(&log)?;
            let (replayed, report) = replay(&flight, &stack, if start_level { Start::Level } else { Start::Logged })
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

/// A recorded log's statistics and whether the simulator was calibrated on it.
struct RealLog {
    name: String,
    calibration: bool,
    stats: Statistics,
}

fn print_calibration(real: &[RealLog], simulated: &Statistics, flights: usize) {
    let cell = |v: Option<f64>| v.map_or_else(|| "—".to_owned(), |v| format!("{v:.4}"));
    let pool = |calibration: bool| {
        let set: Vec<Statistics> =
            real.iter().filter(|l| l.calibration == calibration).map(|l| l.stats.clone()).collect();
        (!set.is_empty()).then(|| pooled(&set))
    };
    let (calibration_pooled, held_out_pooled) = (pool(true), pool(false));
    let role = |l: &RealLog| if l.calibration { "calibration" } else { "held out" };
    let names: Vec<String> = real.iter().map(|l| format!("{} ({})", l.name, role(l))).collect();
    println!(
        "| statistic | {} | logs agree (each within 20% of their mean) | calibration logs (pooled) | held-out logs (pooled) | simulated ({flights} flights) | sim / calibration | sim / held-out |",
        names.join(" | ")
    );
    println!("|---|{}---|---|---|---|---|---|", "---|".repeat(names.len()));
    let per_log: Vec<_> = real.iter().map(|l| calibration::rows(&l.stats)).collect();
    let pooled_rows = |p: &Option<Statistics>| p.as_ref().map(calibration::rows);
    let (calibration_rows, held_out_rows) = (pooled_rows(&calibration_pooled), pooled_rows(&held_out_pooled));
    let value = |rows: &Option<Vec<(String, Option<f64>)>>, i: usize| rows.as_ref().and_then(|r| r[i].1);
    // sim / real, and whether it is within 20%.
    let ratio = |r: Option<f64>, s: Option<f64>| match (r, s) {
        (Some(r), Some(s)) if r.abs() > 1e-12 => Some((s / r, (s / r - 1.0).abs() <= 0.2)),
        _ => None,
    };
    let ratio_cell = |q: Option<(f64, bool)>| {
        q.map_or_else(|| "—".to_owned(), |(q, ok)| format!("{q:.2} {}", if ok { "✓" } else { "✗" }))
    };
    // Counted over every statistic, and over those on which the real logs agree.
    let (mut within, mut within_agreed) = ([(0, 0); 2], [(0, 0); 2]);
    for (i, (name, s)) in calibration::rows(simulated).into_iter().enumerate() {
        let logs: Vec<String> = per_log.iter().map(|rows| cell(rows[i].1)).collect();
        let values: Vec<f64> = per_log.iter().filter_map(|rows| rows[i].1).collect();
        let agree = calibration::logs_agree(&values, 0.2);
        let (c, h) = (value(&calibration_rows, i), value(&held_out_rows, i));
        let (qc, qh) = (ratio(c, s), ratio(h, s));
        let add = |(n, all): (usize, usize), ok: bool| (n + usize::from(ok), all + 1);
        for (k, q) in [qc, qh].into_iter().enumerate() {
            let Some((_, ok)) = q else { continue };
            within[k] = add(within[k], ok);
            if agree == Some(true) {
                within_agreed[k] = add(within_agreed[k], ok);
            }
        }
        let agree = match agree {
            Some(true) => "✓",
            Some(false) => "✗",
            None => "—",
        };
        println!(
            "| {name} | {} | {agree} | {} | {} | {} | {} | {} |",
            logs.join(" | "),
            cell(c),
            cell(h),
            cell(s),
            ratio_cell(qc),
            ratio_cell(qh)
        );
    }
    type Get = fn(&Statistics) -> Option<f64>;
    let tracking: [(&str, Get); 2] = [
        ("pitch tracking RMSE (slow pitch vs reference), deg", |s| s.pitch_tracking_rmse_deg),
        ("yaw tracking RMSE, deg", |s| s.yaw_tracking_rmse_deg),
    ];
    for (name, get) in tracking {
        let (c, h) = (calibration_pooled.as_ref().and_then(get), held_out_pooled.as_ref().and_then(get));
        println!(
            "| {name} | {} | · | {} | {} | {} | (not calibrated) | |",
            vec!["·"; names.len()].join(" | "),
            cell(c),
            cell(h),
            cell(get(simulated))
        );
    }
    println!();
    for ((set, (ok, all)), (ok_agreed, agreed)) in ["calibration", "held-out"].iter().zip(within).zip(within_agreed) {
        if all > 0 {
            println!(
                "within 20% of the {set} logs: {ok} of {all} statistics; {ok_agreed} of the {agreed} on which the logs agree"
            );
        }
    }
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
    if let Some(g) = &r.gains {
        let source = match g.source {
            GainSource::Stack => "the stack config",
            GainSource::Mapping => "the mapping's experiment",
            GainSource::FileName => "the file name",
        };
        println!("  {} gains kp {} ki {} kd {} (from {source})", g.pid.name(), g.gains.kp, g.gains.ki, g.gains.kd);
    }
    for (experiment, validation) in &r.rejected {
        println!("  not the {experiment} experiment: {}", validation.summary());
    }
    print_validation(&r.validation);
}

fn print_validation(validation: &Validation) {
    println!("  validation against the stage replay (rows after the first {WARMUP_ROWS}, not right after a gap):");
    println!(
        "    {:<18} {:<14} {:>6} {:>9} {:>7} {:>9}  verdict",
        "column", "recorded", "rows", "RMSE", "corr", "expected"
    );
    for c in &validation.checks {
        let (rows, rmse, corr) = c.agreement.as_ref().map_or_else(
            || ("—".to_owned(), "—".to_owned(), "—".to_owned()),
            |a| {
                (
                    a.rows.to_string(),
                    format!("{:.3}", a.rmse),
                    a.correlation.map_or_else(|| "—".to_owned(), |r| format!("{r:.4}")),
                )
            },
        );
        let verdict = match &c.verdict {
            Verdict::Agrees => format!("agrees ({})", c.against),
            Verdict::Mismatch { .. } => "MISMATCH".to_owned(),
            Verdict::NotChecked(why) => format!("not checked: {why}"),
        };
        println!(
            "    {:<18} {:<14} {rows:>6} {rmse:>9} {corr:>7} {:>9}  {verdict}",
            c.column.name(),
            c.recorded,
            format!("≤ {}", c.expected_rmse)
        );
    }
    for c in validation.mismatches() {
        println!("warning: {c}");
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

#[cfg(test)]
mod tests {
    /// Fewer commands than the guide holds (a page per subcommand) means the extraction broke.
    const MIN_DOCUMENTED: usize = 10;

    /// Every `datagen` command the README and the guide show parses: a renamed or removed flag
    /// breaks this test, not a user following the documentation.
    #[test]
    fn every_documented_command_parses() {
        let workspace = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let (found, refused) = crate::testing::refused_commands::<super::Cli>(&workspace, "datagen");
        assert!(found >= MIN_DOCUMENTED, "only {found} documented commands found");
        assert!(refused.is_empty(), "documented commands that do not parse:\n{}", refused.join("\n"));
    }
}
