//! The pipeline's report: `report.md` (Markdown tables, printed on stdout too), its PNG
//! plots and its figures as CSV (`figures.csv`, [`crate::lab::seeds`]), in the run's `report/`
//! folder.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use datagen::atomic::write_atomically;
use datagen::log::{Column, FlightLog};
use snn_infer::angle::wrap_deg;

use crate::error::{Error, Result};
use crate::export::ExportReport;
use crate::lab::evaluation::closed_loop::{ClosedLoop, ClosedLoopEvaluation, ClosedLoopRun};
use crate::lab::evaluation::hover::HoverDrift;
use crate::lab::evaluation::metrics::{Outputs, Stat, rls_pitch};
use crate::lab::evaluation::sensitivity::Sensitivity;
use crate::lab::evaluation::sweep::SweepPoint;
use crate::lab::evaluation::tables::Table;
use crate::lab::onboard::CascadeCost;
use crate::lab::plot::{self, BarPanel, Panel, Series};
use crate::lab::stage::StageRecord;

/// A trained network's best epoch.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingResult {
    pub network: String,
    pub best: BestEpoch,
    /// The run's `metrics.csv` (its curves are drawn from it).
    pub metrics: PathBuf,
}

/// A held-out flight with cascades' outputs on it (for the plots).
#[derive(Debug, Clone)]
pub struct Example {
    pub flight: String,
    pub log: FlightLog,
    pub outputs: Vec<(String, Outputs)>,
}

/// Everything the report shows.
#[derive(Debug, Clone)]
pub struct Report {
    pub training: Vec<TrainingResult>,
    pub parity: Vec<(String, String)>,
    pub offline: Table,
    /// The real-log tables (RMSE, then mean error); none without real logs.
    pub real: Vec<Table>,
    pub closed_loop: ClosedLoopEvaluation,
    pub hover: Vec<HoverDrift>,
    pub sweep: Vec<SweepPoint>,
    pub costs: Vec<CascadeCost>,
    /// Every exported cascade's sensitivity over its parity flight.
    pub sensitivity: Vec<Sensitivity>,
    /// A held-out flight with the pitch-offset cascades' outputs on it.
    pub example: Option<Example>,
    pub dataset_minutes: f64,
}

/// The sensitivity table of cascades ([`crate::lab::evaluation::sensitivity`]): a row per
/// cascade and perturbation, the RMS change of each output, the share of spike decisions kept.
pub fn sensitivity_markdown(results: &[Sensitivity]) -> String {
    let mut text = String::from(
        "| Cascade | Perturbation | Roll (°) | Pitch (°) | Yaw rate (°/s) | Command | Spikes kept, estimator / controller |\n|---|---|---:|---:|---:|---|---:|\n",
    );
    let kept = |a: Option<f64>| a.map_or("—".to_owned(), |a| format!("{:.2}%", 100.0 * a));
    for result in results {
        for effect in &result.effects {
            let command: Vec<String> = result.outputs[3..]
                .iter()
                .zip(&effect.rms_change[3..])
                .map(|(name, change)| format!("{change:.3} {name}"))
                .collect();
            let _ = writeln!(
                text,
                "| {} | {} | {:.3} | {:.3} | {:.3} | {} | {} / {} |",
                result.cascade,
                effect.perturbation,
                effect.rms_change[0],
                effect.rms_change[1],
                effect.rms_change[2],
                command.join(", "),
                kept(effect.spike_agreement[0]),
                kept(effect.spike_agreement[1])
            );
        }
    }
    text
}

/// The parity table of one export (fixed-point rows with their agreement with the trained
/// network).
pub fn parity_markdown(report: &ExportReport) -> String {
    let format = match report.quantized {
        Some(width) => format!("fixed point, {} weights ({} bytes at f32)", width.name(), report.f32_artifact_bytes),
        None => "f32".to_owned(),
    };
    let mut text = format!(
        "{} bytes, {format}; parity vector of {} steps of {}\n\n| Runtime | Network | Max abs error (scaled) | Steps with spike-count mismatches | Spike agreement: one step / free-running | RMS error: one step / free-running (physical) |\n|---|---|---:|---:|---:|---:|\n",
        report.artifact_bytes,
        report.results.first().map_or(0, |r| r.steps),
        report.flight
    );
    for r in &report.results {
        let (agreement, physical) = r.quantized.map_or_else(
            || ("exact".to_owned(), "—".to_owned()),
            |q| {
                let free = q.free_running;
                match q.one_step {
                    Some(one) => (
                        format!(
                            "{:.2}% (≥ {}%) / {:.2}%",
                            100.0 * one.spike_agreement,
                            100.0 * crate::export::SPIKE_AGREEMENT,
                            100.0 * free.spike_agreement
                        ),
                        format!("{:.3} (≤ {}) / {:.3}", one.rms_error, q.tolerance, free.rms_error),
                    ),
                    None => (format!("— / {:.2}%", 100.0 * free.spike_agreement), format!("— / {:.3}", free.rms_error)),
                }
            },
        );
        let _ = writeln!(
            text,
            "| {} | {} | {:.2e} | {} | {agreement} | {physical} |",
            r.runtime,
            r.network,
            r.max_error_scaled,
            r.spike_mismatch_steps.map_or_else(|| "n/a".to_owned(), |n| n.to_string())
        );
    }
    if let Some(pruning) = &report.pruning {
        let _ = write!(
            text,
            "\nPruned at a contribution share of {} ({} bytes at f32 unpruned, {} pruned): parity above is \
             against the pruned networks.\n\n| Network | Neurons per layer, unpruned → pruned | Pruned vs unpruned \
             output, max / RMS (physical) |\n|---|---|---:|\n",
            pruning.threshold, pruning.unpruned_artifact_bytes, report.f32_artifact_bytes
        );
        for n in &pruning.networks {
            let layers: Vec<String> =
                n.neurons_before.iter().zip(&n.neurons_after).map(|(b, a)| format!("{b} → {a}")).collect();
            let _ = writeln!(
                text,
                "| {} | {} | {:.3} / {:.4} |",
                n.network,
                layers.join(", "),
                n.max_difference,
                n.rms_difference
            );
        }
    }
    text
}

/// The epoch of a run with the lowest validation loss.
#[derive(Debug, Clone, PartialEq)]
pub struct BestEpoch {
    pub epoch: usize,
    /// `(target, RMSE)` in physical units.
    pub validation_rmse: Vec<(String, f64)>,
    /// Mean spike rate of each hidden layer over the validation windows (spikes per
    /// neuron-step); empty for a ReLU network.
    pub spike_rates: Vec<f64>,
}

/// A run's `metrics.csv`: its header and a row of numbers per epoch (each as long as the
/// header), with the columns `epoch` and `val_loss` at least.
fn read_metrics(metrics: &Path) -> Result<(Vec<String>, Vec<Vec<f64>>)> {
    let text = std::fs::read_to_string(metrics).map_err(|e| Error::io(metrics, e))?;
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap_or_default().split(',').map(str::to_owned).collect();
    if !["epoch", "val_loss"].iter().all(|c| header.iter().any(|h| h == c)) {
        return Err(Error::file(metrics, "expected the columns epoch and val_loss"));
    }
    let rows = lines
        .enumerate()
        .map(|(i, line)| {
            let values: Vec<f64> = line
                .split(',')
                .map(|v| v.parse::<f64>())
                .collect::<std::result::Result<_, _>>()
                .map_err(|_| Error::line(metrics, i as u64 + 2, None, "expected numbers"))?;
            if values.len() != header.len() {
                return Err(Error::line(metrics, i as u64 + 2, None, format!("expected {} values", header.len())));
            }
            Ok(values)
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((header, rows))
}

/// The best epoch of a run's `metrics.csv`.
pub fn best_epoch(metrics: &Path) -> Result<BestEpoch> {
    let (header, rows) = read_metrics(metrics)?;
    let column = |name: &str| header.iter().position(|h| h == name);
    let (Some(epoch_column), Some(loss_column)) = (column("epoch"), column("val_loss")) else {
        return Err(Error::file(metrics, "expected the columns epoch and val_loss"));
    };
    // The best of the last phase: a fine-tune's loss has terms the first phase's has not.
    let phase_column = column("phase");
    let mut best: Option<(f64, Vec<f64>)> = None;
    for values in rows {
        let phase = |values: &[f64]| phase_column.map_or(1.0, |c| values[c]);
        let later_phase = best.as_ref().is_some_and(|(_, b)| phase(&values) > phase(b));
        if later_phase
            || best.as_ref().is_none_or(|(loss, b)| phase(&values) == phase(b) && values[loss_column] < *loss)
        {
            best = Some((values[loss_column], values));
        }
    }
    let (_, values) = best.ok_or_else(|| Error::file(metrics, "no epochs recorded"))?;
    let validation_rmse = header
        .iter()
        .zip(&values)
        .filter_map(|(h, v)| h.strip_prefix("val_rmse_").map(|name| (name.to_owned(), *v)))
        .collect();
    let spike_rates =
        header.iter().zip(&values).filter(|(h, _)| h.starts_with("val_spike_rate_layer")).map(|(_, v)| *v).collect();
    Ok(BestEpoch { epoch: values[epoch_column] as usize, validation_rmse, spike_rates })
}

/// The unit of a target channel, from its name's suffix.
fn unit_of(target: &str) -> &'static str {
    if target.ends_with("_dps") {
        "°/s"
    } else if target.ends_with("_us") {
        "µs"
    } else {
        "°"
    }
}

/// A run's training curves as a PNG at `out`, from its `metrics.csv`: the training and
/// validation loss, the validation RMSE of each target (over all validation data), and the
/// spike rate of each hidden layer, by epoch (a fine-tune's epochs after the first phase's).
pub fn training_curves(metrics: &Path, out: &Path) -> Result<()> {
    let (header, rows) = read_metrics(metrics)?;
    let points = |column: usize, scale: f64| -> Vec<(f32, f32)> {
        rows.iter().enumerate().map(|(i, r)| ((i + 1) as f32, (scale * r[column]) as f32)).collect()
    };
    let find = |name: &str| header.iter().position(|h| h == name);
    let losses = [("training loss", "train_loss"), ("validation loss", "val_loss")]
        .iter()
        .filter_map(|(label, name)| find(name).map(|c| series(label, points(c, 1.0), *name == "train_loss")))
        .collect();
    let mut panels = vec![Panel { title: "Loss".into(), y_label: "loss".into(), series: losses }];
    for (c, name) in header.iter().enumerate() {
        if let Some(target) = name.strip_prefix("val_rmse_").filter(|t| !t.contains('@')) {
            let title = format!("Validation RMSE, {target}");
            let y_label = unit_of(target).into();
            panels.push(Panel { title, y_label, series: vec![series(target, points(c, 1.0), false)] });
        }
    }
    let spikes: Vec<Series> = header
        .iter()
        .enumerate()
        .filter_map(|(c, name)| {
            let layer = name.strip_prefix("val_spike_rate_layer")?;
            Some(series(&format!("hidden layer {layer}"), points(c, 100.0), false))
        })
        .collect();
    if !spikes.is_empty() {
        panels.push(Panel {
            title: "Validation spike rate".into(),
            y_label: "% of neuron-steps".into(),
            series: spikes,
        });
    }
    plot::lines(out, "epoch", &panels)
}

/// The spike-rate trade-off of training runs (e.g. one network at several `[sparsity]`
/// targets): a PNG at `out` with, per target channel, each run's best-epoch validation RMSE
/// against its mean spike rate over the hidden layers, and the same as a Markdown table.
pub fn sparsity_tradeoff(runs: &[PathBuf], out: &Path) -> Result<String> {
    let mut text = "| Run | Best epoch | Spikes per hidden layer | Validation RMSE |\n|---|---:|---|---|\n".to_owned();
    let mut panels: Vec<Panel> = Vec::new();
    for run in runs {
        let best = best_epoch(&run.join("metrics.csv"))?;
        if best.spike_rates.is_empty() {
            return Err(Error::file(&run.join("metrics.csv"), "has no spike rates: not a spiking network's run"));
        }
        let rate = 100.0 * best.spike_rates.iter().sum::<f64>() / best.spike_rates.len() as f64;
        let name = run.file_name().map_or_else(|| run.display().to_string(), |n| n.to_string_lossy().into_owned());
        let spikes: Vec<String> = best.spike_rates.iter().map(|r| format!("{:.1}%", 100.0 * r)).collect();
        let rmse: Vec<String> = best.validation_rmse.iter().map(|(t, v)| format!("{t} {v:.3}")).collect();
        let _ = writeln!(text, "| {name} | {} | {} | {} |", best.epoch, spikes.join(" / "), rmse.join(", "));
        // Over all validation data (not per dataset: `target@dataset`).
        for (target, value) in best.validation_rmse.into_iter().filter(|(t, _)| !t.contains('@')) {
            let title = format!("{target}: validation RMSE against the mean spike rate");
            let panel = match panels.iter_mut().find(|p| p.title == title) {
                Some(panel) => panel,
                None => {
                    let series = Series { label: target.clone(), points: Vec::new(), dashed: false, markers: true };
                    panels.push(Panel { title, y_label: format!("RMSE ({})", unit_of(&target)), series: vec![series] });
                    panels.last_mut().expect("just pushed")
                }
            };
            panel.series[0].points.push((rate as f32, value as f32));
        }
    }
    for panel in &mut panels {
        panel.series[0].points.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    super::plot::lines(out, "mean spike rate over the hidden layers (%)", &panels)?;
    Ok(text)
}

fn cell(stat: Option<Stat>) -> String {
    stat.map_or("—".to_owned(), |s| format!("{:.2} ± {:.2}", s.mean, s.std))
}

/// A Table-1 style table.
pub fn table_markdown(table: &Table) -> String {
    let mut text = format!("### {}\n\n{}\n\n| Instance | Task | Signal |", table.title, table.note);
    for column in &table.columns {
        let _ = write!(text, " {column} {} |", table.measure.header());
    }
    text.push_str("\n|---|---|---|");
    text.push_str(&"---:|".repeat(table.columns.len()));
    text.push('\n');
    for row in &table.rows {
        let _ = write!(text, "| {} | {} | {} |", row.group, row.task, row.signal);
        for c in &row.cells {
            let _ = write!(text, " {} |", cell(*c));
        }
        text.push('\n');
    }
    text
}

fn saturation(r: &ClosedLoop) -> String {
    let share = 100.0 * r.saturated_steps as f64 / r.flying_steps.max(1) as f64;
    format!("{} ({share:.1}%)", r.saturated_steps)
}

/// The tracking table of a run; with a heading column where the flights fly a yaw reference.
fn tracking_markdown(title: &str, run: &ClosedLoopRun) -> String {
    let heading = run.results.iter().any(|r| r.heading_tracking.is_some());
    let mut text = format!("#### {title}\n\n| Flyer | Tracking RMSE (°) |");
    text.push_str(if heading {
        " True-heading tracking RMSE (°) | Own yaw against the true heading (°) |"
    } else {
        ""
    });
    text.push_str(" Steps with a servo at its limit |\n|---|---:|");
    text.push_str(if heading { "---:|---:|" } else { "" });
    text.push_str("---:|\n");
    for r in &run.results {
        let _ = write!(text, "| {} | {} |", r.flyer, cell(r.tracking));
        if heading {
            let _ = write!(text, " {} | {} |", cell(r.heading_tracking), cell(r.yaw_against_heading));
        }
        let _ = writeln!(text, " {} |", saturation(r));
    }
    text
}

/// Titles of the figures of the tables the report writes without a [`Table`]: the closed loop
/// against the baseline, the hover and the frequency sweep.
pub const AGAINST_BASELINE: &str = "Closed loop against the baseline (RMSE (°))";
pub const HOVER: &str = "Yaw drift over a hover (°)";
pub const FREQUENCY_SWEEP: &str = "Flapping-frequency generalisation: pitch tracking (RMSE (°))";

/// The figures of the closed loop against the baseline (per run: each flyer's tracking and,
/// with a yaw reference, its true-heading tracking), the hover drift and the frequency sweep,
/// as [`crate::lab::seeds::figures`] gives the tables'.
fn flown_figures(report: &Report) -> Vec<crate::lab::seeds::Figure> {
    let figure = |table: &str, instance: &str, signal: &str, column: &str, value: f64| crate::lab::seeds::Figure {
        table: table.to_owned(),
        instance: instance.to_owned(),
        signal: signal.to_owned(),
        column: column.to_owned(),
        value,
    };
    let mut rows = Vec::new();
    let runs = [("Pitch steps", Some(&report.closed_loop.pitch)), ("Yaw steps", report.closed_loop.yaw.as_ref())];
    for (instance, run) in runs.into_iter().filter_map(|(i, r)| r.map(|r| (i, r))) {
        for r in &run.results {
            let cells = [("Tracking", r.tracking), ("True-heading tracking", r.heading_tracking)];
            for (signal, stat) in cells.into_iter().filter_map(|(s, v)| v.map(|v| (s, v))) {
                rows.push(figure(AGAINST_BASELINE, instance, signal, &r.flyer, stat.mean));
            }
        }
    }
    for h in &report.hover {
        rows.push(figure(HOVER, "hover", "Yaw estimate drift", &h.flyer, f64::from(h.estimate_drift_deg)));
        rows.push(figure(HOVER, "hover", "True heading change", &h.flyer, f64::from(h.heading_change_deg)));
    }
    for point in &report.sweep {
        for r in &point.results {
            if let Some(t) = r.tracking {
                let instance = format!("{:.2} Hz", point.frequency_hz);
                rows.push(figure(FREQUENCY_SWEEP, &instance, "Pitch tracking", &r.flyer, t.mean));
            }
        }
    }
    rows
}

/// The whole report as Markdown; `plots` lists the plot files drawn beside it.
pub fn markdown(report: &Report, stages: &[StageRecord], plots: &[&str]) -> String {
    let mut text = String::from("# Pipeline report\n\n");
    let _ = writeln!(
        text,
        "Everything below was computed from the exported artifacts run by `snn-infer` (not from the Burn models), on a dataset of {:.1} min of flight.\n",
        report.dataset_minutes
    );
    text.push_str("## Stages\n\n| Stage | This run | Wall time (s) |\n|---|---|---:|\n");
    for s in stages {
        let _ = writeln!(text, "| {} | {} | {:.1} |", s.name, s.outcome.describe(), s.wall_s);
    }
    text.push_str("\n## Training\n\nValidation RMSE at the best epoch (physical units: deg, deg/s, µs).\n\n| Network | Best epoch | Validation RMSE |\n|---|---:|---|\n");
    for t in &report.training {
        let values: Vec<String> = t.best.validation_rmse.iter().map(|(t, v)| format!("{t} {v:.3}")).collect();
        let _ = writeln!(text, "| {} | {} | {} |", t.network, t.best.epoch, values.join(", "));
    }
    let curves: Vec<String> =
        report.training.iter().map(|t| format!("[{}]({})", t.network, curves_file(&t.network))).collect();
    let _ =
        writeln!(text, "\nTraining curves (loss, validation RMSE and spike rates by epoch): {}.", curves.join(" · "));
    text.push_str("\n## Export parity\n\nEvery runtime replays the parity vector the trained model wrote (tolerance 1e-4, scaled units).\n");
    for (name, parity) in &report.parity {
        let _ = write!(text, "\n**{name}**: {parity}");
    }
    text.push_str("\n## Estimation and control (segment-level RMSE)\n\n");
    text.push_str(&table_markdown(&report.offline));
    for real in &report.real {
        text.push('\n');
        text.push_str(&table_markdown(real));
    }
    text.push('\n');
    text.push_str(&table_markdown(&report.closed_loop.table));
    text.push_str("\n## Closed loop against the baseline\n\nThe same reference profiles and disturbances flown by the baseline PID and by the exported cascades; tracking of the Madgwick estimate (RLS pitch, yaw) against the reference — the onboard estimate the paper's robot scores itself by, so the baseline, which flies on it, is scored without its estimation error — and, for yaw, of the true heading, which scores every flyer's estimate and control alike (neither has a heading reference: both yaws drift).\n\n");
    text.push_str(&tracking_markdown("Pitch steps (pitch-offset instances)", &report.closed_loop.pitch));
    if let Some(yaw) = &report.closed_loop.yaw {
        text.push('\n');
        text.push_str(&tracking_markdown("Yaw steps (yaw-offset instances)", yaw));
    }
    if !report.hover.is_empty() {
        text.push_str("\n#### Yaw drift over a hover\n\nYaw reference held at 0 after take-off, means over the hovers (as many as closed-loop flights); the estimate drift is how far the flyer's own yaw (Madgwick without magnetometer, or integrated yaw rate) moved from the true heading, the heading change how far the robot actually turned.\n\n| Flyer | Yaw estimate drift (°) | True heading change (°) |\n|---|---:|---:|\n");
        for h in &report.hover {
            let _ = writeln!(text, "| {} | {:.2} | {:.2} |", h.flyer, h.estimate_drift_deg, h.heading_change_deg);
        }
    }
    text.push_str("\n## Flapping-frequency generalisation\n\nPitch tracking RMSE (°) of the pitch-step profile with the robot's CPG and RLS clock at each flapping frequency (the networks were trained around the nominal one); in brackets the wingbeat frequency the servos actually flapped at (a CPG-agnostic controller makes its own rhythm) and the steps with a servo at its limit.\n\n| Frequency (Hz) |");
    if let Some(first) = report.sweep.first() {
        for r in &first.results {
            let _ = write!(text, " {} |", r.flyer);
        }
        text.push_str("\n|---:|");
        text.push_str(&"---:|".repeat(first.results.len()));
        text.push('\n');
    }
    for point in &report.sweep {
        let _ = write!(text, "| {:.2} |", point.frequency_hz);
        for r in &point.results {
            let flapped = r.flapping_hz.map_or("—".to_owned(), |f| format!("{f:.2} Hz"));
            let _ = write!(text, " {} [{flapped}, {}] |", cell(r.tracking), saturation(r));
        }
        text.push('\n');
    }
    if !report.sensitivity.is_empty() {
        let steps = report.sensitivity[0].steps;
        let _ = write!(
            text,
            "\n## Sensitivity to the sensor's resolution\n\nEach exported cascade flies its parity flight ({steps} steps) free-running through snn-infer twice: on the IMU samples as recorded, and with every IMU channel perturbed — uniform noise of ±0.5 LSB of a 16-bit IMU (gyro 1/16.4 °/s, accelerometer 1/2048 g; mean of 3 draws), or rounded to the grid on which the estimator's scaled input is a multiple of 2^-11. Cells are the RMS change of each output over the flight, and the share of spike decisions (neuron × step) the two runs agree on (`snn-train sensitivity ARTIFACT` prints one cascade's).\n\n"
        );
        text.push_str(&sensitivity_markdown(&report.sensitivity));
    }
    text.push_str("\n## Onboard cost (this host)\n\nEach runtime flies the cascade over its parity flight (fastest of 5 runs of 1000 steps). Flash is the artifact; neuron state is the RAM that grows with the networks (the emulated-core firmware, `firmware/qemu`, reports instructions per step on a Cortex-M7 and an RV32IMC and its whole RAM).\n\n| Cascade | Runtime | ns/step | Activity per layer (%) | Flash (B) | Neuron state (B) | Max abs error (scaled) |\n|---|---|---:|---|---:|---:|---:|\n");
    for c in &report.costs {
        for r in &c.runtimes {
            let activity: Vec<String> = r.activity_percent.iter().map(|a| format!("{a:.1}")).collect();
            let _ = writeln!(
                text,
                "| {} | {} | {} | {} | {} | {} | {:.1e} |",
                c.name,
                r.runtime,
                r.ns_per_step,
                activity.join(" / "),
                c.artifact_bytes,
                c.state_bytes,
                r.max_error_scaled
            );
        }
    }
    text.push_str("\n## Plots\n\n");
    for (file, what) in PLOTS.iter().filter(|(file, _)| plots.contains(file)) {
        let _ = writeln!(text, "- [{file}]({file}): {what}");
    }
    text
}

/// The report's file of a network's training curves.
fn curves_file(network: &str) -> String {
    format!("training-{network}.png")
}

const PLOTS: [(&str, &str); 6] = [
    ("estimates.png", "estimators against Madgwick on a held-out flight"),
    ("offsets.png", "learned pitch offsets against the PID labels on that flight"),
    ("tracking-pitch.png", "closed-loop pitch tracking, baseline and cascades"),
    ("tracking-yaw.png", "closed-loop yaw tracking, baseline and cascades"),
    ("sweep.png", "pitch tracking across flapping frequencies"),
    ("cost.png", "per-step cost, flash and neuron-state bytes of the pitch-offset cascades"),
];

fn time_series(log: &FlightLog, values: &[f32], dt: f32) -> Vec<(f32, f32)> {
    values.iter().enumerate().take(log.len()).map(|(k, v)| (k as f32 * dt, *v)).collect()
}

fn series(label: &str, points: Vec<(f32, f32)>, dashed: bool) -> Series {
    Series { label: label.to_owned(), points, dashed, markers: false }
}

/// Writes `report.md` and the plots into `dir`.
pub fn write(
    dir: &Path,
    report: &Report,
    stages: &[StageRecord],
    dt: f32,
    stack: &snn_infer::stack::StackConfig,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    for t in &report.training {
        training_curves(&t.metrics, &dir.join(curves_file(&t.network)))?;
    }
    if let Some(example) = &report.example {
        let (name, log, outputs) = (&example.flight, &example.log, &example.outputs);
        let labels = |c: Column| log.get(c).map(|v| v.to_vec()).unwrap_or_default();
        // Yaw unwrapped and from 0, so that a turn past ±180° stays a line.
        let relative = |v: Vec<f32>| {
            let mut previous = v.first().copied().unwrap_or(0.0);
            let mut total = 0.0;
            v.iter()
                .map(|y| {
                    total += wrap_deg(y - previous);
                    previous = *y;
                    total
                })
                .collect::<Vec<f32>>()
        };
        let mut panels = Vec::new();
        for (axis, title, column) in
            [(1, "Pitch", Column::Pitch), (0, "Roll", Column::Roll), (2, "Yaw (from yaw rate)", Column::Yaw)]
        {
            let truth = if axis == 2 { relative(labels(column)) } else { labels(column) };
            let mut s = vec![series("Madgwick", time_series(log, &truth, dt), false)];
            for (flyer, o) in outputs {
                let values: Vec<f32> = o.attitude_deg.iter().map(|a| a[axis]).collect();
                let values = if axis == 2 { relative(values) } else { values };
                s.push(series(flyer, time_series(log, &values, dt), false));
            }
            panels.push(Panel { title: format!("{title}, {name}"), y_label: "deg".into(), series: s });
        }
        plot::lines(&dir.join("estimates.png"), "time (s)", &panels)?;
        let mut s = vec![series("PID label", time_series(log, &labels(Column::OffsetPitch), dt), true)];
        for (flyer, o) in outputs {
            let values: Vec<f32> = o
                .commands
                .iter()
                .map(|c| c.and_then(|c| c.output(snn_infer::channel::Channel::OffsetPitch)).unwrap_or(f32::NAN))
                .collect();
            s.push(series(flyer, time_series(log, &values, dt), false));
        }
        let panel = Panel { title: format!("Pitch offset, {name}"), y_label: "deg".into(), series: s };
        plot::lines(&dir.join("offsets.png"), "time (s)", &[panel])?;
    }
    for (file, run, yaw) in [
        ("tracking-pitch.png", Some(&report.closed_loop.pitch), false),
        ("tracking-yaw.png", report.closed_loop.yaw.as_ref(), true),
    ] {
        let Some(run) = run else { continue };
        let mut s = Vec::new();
        for (i, (flyer, flown)) in run.first_flights.iter().enumerate() {
            let log = &flown.labelled;
            let column = |c: Column| log.get(c).map(|v| v.to_vec()).unwrap_or_default();
            if i == 0 {
                let reference = column(if yaw { Column::RefYaw } else { Column::RefPitch });
                s.push(series("reference", time_series(log, &reference, dt), true));
            }
            let tracked =
                if yaw { column(Column::Yaw) } else { rls_pitch(stack, &column(Column::Pitch), &log.gap_steps()) };
            s.push(series(flyer, time_series(log, &tracked, dt), false));
        }
        let title = if yaw { "Closed-loop yaw (Madgwick)" } else { "Closed-loop pitch (RLS of Madgwick)" };
        plot::lines(&dir.join(file), "time (s)", &[Panel { title: title.into(), y_label: "deg".into(), series: s }])?;
    }
    let flyers: Vec<String> =
        report.sweep.first().map(|p| p.results.iter().map(|r| r.flyer.clone()).collect()).unwrap_or_default();
    let sweep: Vec<Series> = flyers
        .iter()
        .enumerate()
        .map(|(i, flyer)| {
            let points = report
                .sweep
                .iter()
                .map(|p| (p.frequency_hz, p.results[i].tracking.map_or(f32::NAN, |t| t.mean as f32)))
                .collect();
            series(flyer, points, false)
        })
        .collect();
    plot::lines(
        &dir.join("sweep.png"),
        "flapping frequency (Hz)",
        &[Panel {
            title: "Pitch tracking RMSE across flapping frequencies".into(),
            y_label: "deg".into(),
            series: sweep,
        }],
    )?;
    // The pitch-offset cascades (f32, fixed-point) stand for their kind (the others differ
    // only in the controller's outputs); the table has them all.
    let pitch_cascades: Vec<_> = report.costs.iter().filter(|c| c.name.contains("-pitch")).collect();
    let per_step = pitch_cascades
        .iter()
        .flat_map(|c| c.runtimes.iter().map(|r| (format!("{}: {}", c.name, r.runtime), r.ns_per_step as f64)))
        .collect();
    plot::bars(
        &dir.join("cost.png"),
        &[
            BarPanel { title: "Per control step (host)".into(), y_label: "ns".into(), bars: per_step },
            BarPanel {
                title: "Flash (artifact)".into(),
                y_label: "bytes".into(),
                bars: pitch_cascades.iter().map(|c| (c.name.clone(), c.artifact_bytes as f64)).collect(),
            },
            BarPanel {
                title: "Neuron state (RAM)".into(),
                y_label: "bytes".into(),
                bars: pitch_cascades.iter().map(|c| (c.name.clone(), c.state_bytes as f64)).collect(),
            },
        ],
    )?;
    let drawn: Vec<&str> = PLOTS.iter().map(|(file, _)| *file).filter(|file| dir.join(file).is_file()).collect();
    let text = markdown(report, stages, &drawn);
    let tables: Vec<&Table> =
        std::iter::once(&report.offline).chain(&report.real).chain([&report.closed_loop.table]).collect();
    let mut figures = crate::lab::seeds::figures(&tables, &report.sensitivity);
    figures.extend(flown_figures(report));
    crate::lab::seeds::write_figures(&dir.join(crate::lab::seeds::FIGURES), &figures)?;
    let path = dir.join("report.md");
    write_atomically(&path, |w| w.write_all(text.as_bytes()).map_err(|e| Error::io(&path, e)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn training_curves_draw_a_panel_per_figure_and_refuse_a_bad_row() {
        let dir = std::env::temp_dir().join(format!("snn-train-curves-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let metrics = dir.join("metrics.csv");
        std::fs::write(
            &metrics,
            "epoch,phase,train_loss,val_loss,val_rmse_roll_deg,val_rmse_pitch_deg@real,val_spike_rate_layer0,wall_s\n\
             1,1,0.5,0.6,4.0,5.0,0.2,1.0\n2,1,0.4,0.5,3.5,4.5,0.15,1.0\n1,2,0.45,0.4,3.0,4.0,0.1,1.0\n",
        )
        .unwrap();
        let out = dir.join("curves.png");
        training_curves(&metrics, &out).unwrap();
        // Loss, the roll RMSE (the per-dataset pitch is not drawn), the spike rate: three
        // panels of 300 px.
        let bytes = std::fs::read(&out).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let word = |at: usize| u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap());
        assert_eq!((word(16), word(20)), (1000, 900));
        // The best epoch is the last phase's best.
        assert_eq!(best_epoch(&metrics).unwrap().epoch, 1);
        std::fs::write(&metrics, "epoch,val_loss\n1,0.5\n2,oops\n").unwrap();
        let error = training_curves(&metrics, &out).unwrap_err().to_string();
        assert!(error.contains("metrics.csv:3") && error.contains("expected numbers"), "{error}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
