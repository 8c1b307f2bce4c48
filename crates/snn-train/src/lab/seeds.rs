//! One figure is not a finding when it moves with the seed: the pipeline's figures over
//! several seeds (`snn-train pipeline --seeds 1,2,3`), each seed's, their mean and range.
//!
//! Every report writes its figures as rows of `report/figures.csv` ([`figures`]): one per
//! table cell (the mean over segments), and the sensitivity table's. A multi-seed run runs the
//! pipeline once per seed, in `seed-N/` of its output folder with `seed = N` given to every
//! training config, and writes `seeds.md` ([`seeds_markdown`]) from their figure files: per
//! cell the seeds' values, their mean and their range (max − min), and for the real logs the
//! mean over the logs of each seed beside the logs' own rows.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::lab::evaluation::sensitivity::Sensitivity;
use crate::lab::evaluation::tables::Table;

/// The file of a report's figures.
pub const FIGURES: &str = "figures.csv";

/// One figure of a report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Figure {
    /// The table's title.
    pub table: String,
    /// Its row's instance (a real log, a cascade, …).
    pub instance: String,
    pub signal: String,
    pub column: String,
    pub value: f64,
}

/// The figures of a report's tables (each cell's mean) and of its sensitivity table.
pub fn figures(tables: &[&Table], sensitivity: &[Sensitivity]) -> Vec<Figure> {
    let mut rows = Vec::new();
    for table in tables {
        let title = format!("{} ({})", table.title, table.measure.header());
        for row in &table.rows {
            for (column, cell) in table.columns.iter().zip(&row.cells) {
                if let Some(stat) = cell {
                    rows.push(Figure {
                        table: title.clone(),
                        instance: row.group.clone(),
                        signal: row.signal.clone(),
                        column: column.clone(),
                        value: stat.mean,
                    });
                }
            }
        }
    }
    for result in sensitivity {
        for effect in &result.effects {
            let outputs = result.outputs.iter().zip(&effect.rms_change).map(|(o, v)| (o.clone(), *v));
            let kept = ["estimator", "controller"]
                .iter()
                .zip(effect.spike_agreement)
                .filter_map(|(network, a)| a.map(|a| (format!("spikes kept, {network} (%)"), 100.0 * a)));
            for (signal, value) in outputs.chain(kept) {
                rows.push(Figure {
                    table: "Sensitivity (RMS change)".to_owned(),
                    instance: result.cascade.clone(),
                    signal,
                    column: effect.perturbation.clone(),
                    value,
                });
            }
        }
    }
    rows
}

/// Writes figures as CSV, atomically.
pub fn write_figures(path: &Path, figures: &[Figure]) -> Result<()> {
    datagen::atomic::write_atomically(path, |out| {
        let mut writer = csv::Writer::from_writer(out);
        for figure in figures {
            writer.serialize(figure).map_err(|e| Error::file(path, e.to_string()))?;
        }
        writer.flush().map_err(|e| Error::io(path, e))
    })
}

/// Reads a figures file; a bad row is an error naming its line.
pub fn read_figures(path: &Path) -> Result<Vec<Figure>> {
    let mut reader = csv::Reader::from_path(path).map_err(|e| Error::file(path, e.to_string()))?;
    reader
        .deserialize()
        .map(|row: std::result::Result<Figure, csv::Error>| {
            row.map_err(|e| {
                let line = e.position().map_or(String::new(), |p| format!("line {}: ", p.line()));
                Error::file(path, format!("{line}not a figure row (table, instance, signal, column, value): {e}"))
            })
        })
        .collect()
}

/// Runs `pipeline` once per seed, in `seed-N/` of its output folder with `seed = N` after
/// every training config's overrides, and writes `seeds.md` beside them; returns its path.
pub fn run_seeds(
    pipeline: &crate::lab::pipeline::LoadedPipeline,
    seeds: &[u64],
    progress: &dyn crate::lab::pipeline::PipelineProgress,
) -> Result<std::path::PathBuf> {
    if let Some(seed) = seeds.iter().enumerate().find_map(|(i, s)| seeds[..i].contains(s).then_some(s)) {
        return Err(Error::key(&pipeline.path, "--seeds", format!("names seed {seed} twice (its runs would collide)")));
    }
    let mut figures = Vec::with_capacity(seeds.len());
    for seed in seeds {
        let mut run = pipeline.clone();
        run.out = pipeline.out.join(format!("seed-{seed}"));
        run.config.training_overrides.push(format!("seed={seed}"));
        progress.training().note(&format!("seed {seed}: {}", run.out.display()));
        let summary = crate::lab::pipeline::run(&run, progress)?;
        figures.push(read_figures(&summary.report.with_file_name(FIGURES))?);
    }
    let path = pipeline.out.join("seeds.md");
    let text = seeds_markdown(seeds, &figures);
    datagen::atomic::write_atomically(&path, |w| w.write_all(text.as_bytes()).map_err(|e| Error::io(&path, e)))?;
    Ok(path)
}

/// The real-log table's title prefix: its rows get a per-seed mean over the logs.
const REAL_LOGS: &str = "Real flight logs (RMSE";
/// The instance of those means.
pub const MEAN_OF_LOGS: &str = "mean of the logs";

/// Adds, per (signal, column) of the real-log RMSE table, the mean over its logs.
fn with_log_means(mut figures: Vec<Figure>) -> Vec<Figure> {
    let mut means: Vec<(String, String, String, Vec<f64>)> = Vec::new();
    for f in figures.iter().filter(|f| f.table.starts_with(REAL_LOGS)) {
        match means.iter_mut().find(|(t, s, c, _)| *t == f.table && *s == f.signal && *c == f.column) {
            Some((_, _, _, values)) => values.push(f.value),
            None => means.push((f.table.clone(), f.signal.clone(), f.column.clone(), vec![f.value])),
        }
    }
    figures.extend(means.into_iter().map(|(table, signal, column, values)| Figure {
        table,
        instance: MEAN_OF_LOGS.to_owned(),
        signal,
        column,
        value: values.iter().sum::<f64>() / values.len() as f64,
    }));
    figures
}

/// One cell over the seeds: the values in seed order (`None` where a seed lacks it).
#[derive(Debug, Clone, PartialEq)]
pub struct OverSeeds {
    pub key: Figure,
    pub values: Vec<Option<f64>>,
}

impl OverSeeds {
    /// Mean and range (max − min) over the seeds that have it.
    pub fn mean_and_range(&self) -> Option<(f64, f64)> {
        let present: Vec<f64> = self.values.iter().flatten().copied().collect();
        if present.is_empty() {
            return None;
        }
        let mean = present.iter().sum::<f64>() / present.len() as f64;
        let (low, high) = present.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(*v), h.max(*v)));
        Some((mean, high - low))
    }
}

/// Every cell of the seeds' figures (the real logs' means over logs added), in the first
/// seed's order.
pub fn over_seeds(seeds: &[Vec<Figure>]) -> Vec<OverSeeds> {
    let seeds: Vec<Vec<Figure>> = seeds.iter().cloned().map(with_log_means).collect();
    let same = |a: &Figure, b: &Figure| {
        a.table == b.table && a.instance == b.instance && a.signal == b.signal && a.column == b.column
    };
    let mut cells: Vec<OverSeeds> = Vec::new();
    for figures in &seeds {
        for f in figures {
            if !cells.iter().any(|c| same(&c.key, f)) {
                let values = seeds.iter().map(|other| other.iter().find(|g| same(g, f)).map(|g| g.value)).collect();
                cells.push(OverSeeds { key: f.clone(), values });
            }
        }
    }
    cells
}

/// `seeds.md`: per table of the reports, every cell over the seeds.
pub fn seeds_markdown(seeds: &[u64], figures: &[Vec<Figure>]) -> String {
    use std::fmt::Write as _;
    let cells = over_seeds(figures);
    let mut text = format!(
        "# The pipeline over {} seeds\n\nEvery figure of the seeds' reports (`seed-N/report/`): each seed's value, the mean over the seeds and their range (max − min). For the real logs, \"{MEAN_OF_LOGS}\" is each seed's mean over the logs.\n",
        seeds.len()
    );
    let mut tables: Vec<&str> = Vec::new();
    for c in &cells {
        if !tables.contains(&c.key.table.as_str()) {
            tables.push(&c.key.table);
        }
    }
    let seed_headers: String = seeds.iter().map(|s| format!(" seed {s} |")).collect();
    for table in tables {
        let _ = write!(
            text,
            "\n## {table}\n\n| Instance | Signal | Column |{seed_headers} mean | range |\n|---|---|---|{}---:|---:|\n",
            "---:|".repeat(seeds.len())
        );
        // The means over the logs first: they are what a decision reads.
        let (means, rest): (Vec<&OverSeeds>, Vec<&OverSeeds>) =
            cells.iter().filter(|c| c.key.table == table).partition(|c| c.key.instance == MEAN_OF_LOGS);
        for c in means.into_iter().chain(rest) {
            let values: String =
                c.values.iter().map(|v| v.map_or(" — |".to_owned(), |v| format!(" {v:.2} |"))).collect();
            let (mean, range) = c
                .mean_and_range()
                .map_or(("—".to_owned(), "—".to_owned()), |(m, r)| (format!("{m:.2}"), format!("{r:.2}")));
            let _ = writeln!(
                text,
                "| {} | {} | {} |{values} {mean} | {range} |",
                c.key.instance, c.key.signal, c.key.column
            );
        }
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    fn figure(table: &str, instance: &str, column: &str, value: f64) -> Figure {
        Figure {
            table: table.to_owned(),
            instance: instance.to_owned(),
            signal: "Roll".to_owned(),
            column: column.to_owned(),
            value,
        }
    }

    #[test]
    fn cells_over_seeds_by_hand() {
        let real = "Real flight logs (RMSE (°))";
        let seed = |a: f64, b: f64, extra: bool| {
            let mut f = vec![figure(real, "log-a", "SNN", a), figure(real, "log-b", "SNN", b)];
            if extra {
                f.push(figure("Offline", "Pitch-offset", "SNN", 1.0));
            }
            f
        };
        let cells = over_seeds(&[seed(4.0, 6.0, true), seed(5.0, 9.0, false), seed(3.0, 6.0, true)]);
        let find = |instance: &str| cells.iter().find(|c| c.key.instance == instance).unwrap();
        // Means over the logs 5, 7, 4.5: mean 5.5, range 2.5.
        let mean = find(MEAN_OF_LOGS);
        assert_eq!(mean.values, vec![Some(5.0), Some(7.0), Some(4.5)]);
        assert_eq!(mean.mean_and_range(), Some((5.5, 2.5)));
        assert_eq!(find("log-b").mean_and_range(), Some((7.0, 3.0)));
        // A cell one seed lacks: the others' mean, and the gap shown.
        let offline = find("Pitch-offset");
        assert_eq!(offline.values, vec![Some(1.0), None, Some(1.0)]);
        assert_eq!(offline.mean_and_range(), Some((1.0, 0.0)));
        let text = seeds_markdown(&[1, 2, 3], &[seed(4.0, 6.0, true), seed(5.0, 9.0, false), seed(3.0, 6.0, true)]);
        assert!(text.contains("| mean of the logs | Roll | SNN | 5.00 | 7.00 | 4.50 | 5.50 | 2.50 |"), "{text}");
        assert!(text.contains("| Pitch-offset | Roll | SNN | 1.00 | — | 1.00 | 1.00 | 0.00 |"), "{text}");
    }

    #[test]
    fn figures_round_trip_and_a_bad_row_names_its_line() {
        let dir = std::env::temp_dir().join(format!("figures-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(FIGURES);
        let written = vec![figure("T, with a comma", "a", "SNN", 1.25), figure("T", "b \"quoted\"", "ANN", -3.5)];
        write_figures(&path, &written).unwrap();
        assert_eq!(read_figures(&path).unwrap(), written);
        std::fs::write(&path, "table,instance,signal,column,value\nT,a,Roll,SNN,1.0\nT,b,Roll,SNN,many\n").unwrap();
        let error = read_figures(&path).unwrap_err().to_string();
        assert!(error.contains("figures.csv") && error.contains("line 3"), "{error}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
