//! The README's headline table and the results page, generated from a pipeline report's
//! figures (`snn-train results`), so that no figure reaches the front door by hand and none
//! can go stale: `--check` fails where the committed text differs from what the figures give.
//!
//! Each document marks its generated part with `<!-- NAME:begin -->` and `<!-- NAME:end -->`
//! lines ([`HEADLINE_MARK`], [`RESULTS_MARK`]); everything outside the marks is left as it is.

use std::fmt::Write as _;
use std::path::Path;

use crate::error::{Error, Result};
use crate::lab::report::{AGAINST_BASELINE, FREQUENCY_SWEEP, HOVER};
use crate::lab::seeds::Figure;

/// The marks of the README's headline table and of the results page's figures.
pub const HEADLINE_MARK: &str = "headline";
pub const RESULTS_MARK: &str = "results";

const OFFLINE: &str = "Offline replay on held-out flights (RMSE (°))";
const REAL: &str = "Real flight logs (RMSE (°))";
const SENSITIVITY: &str = "Sensitivity (RMS change)";
const HELD_OUT_SNN: &str = "SNN (real + sim, log held out)";
const HELD_OUT_ANN: &str = "ANN (real + sim, log held out)";

/// Where a headline cell's figures are: a table, an instance (`None`: the real log that was
/// held out), the signals (joined with " / ") and the column.
struct Cell {
    table: &'static str,
    instance: Option<&'static str>,
    signals: &'static [&'static str],
    column: &'static str,
}

/// One headline row: what it is, the spiking cascade's cell, and the reference it compares with.
struct Row {
    result: &'static str,
    snn: Cell,
    reference: Option<(&'static str, Cell)>,
}

const fn cell(
    table: &'static str,
    instance: &'static str,
    signals: &'static [&'static str],
    column: &'static str,
) -> Cell {
    Cell { table, instance: Some(instance), signals, column }
}

const ESTIMATES: &[&str] = &["Pitch (RLS-filtered)", "Roll", "Yaw (from yaw rate, re-anchored per segment)"];

const HEADLINE: &[Row] = &[
    Row {
        result: "pitch-step tracking, closed loop (°)",
        snn: cell(AGAINST_BASELINE, "Pitch steps", &["Tracking"], "SNN"),
        reference: Some(("baseline PID", cell(AGAINST_BASELINE, "Pitch steps", &["Tracking"], "baseline PID"))),
    },
    Row {
        result: "yaw-step tracking, on the onboard Madgwick yaw (°)",
        snn: cell(AGAINST_BASELINE, "Yaw steps", &["Tracking"], "SNN"),
        reference: Some(("baseline PID", cell(AGAINST_BASELINE, "Yaw steps", &["Tracking"], "baseline PID"))),
    },
    Row {
        result: "yaw-step tracking, against the true heading (°)",
        snn: cell(AGAINST_BASELINE, "Yaw steps", &["True-heading tracking"], "SNN"),
        reference: Some((
            "baseline PID",
            cell(AGAINST_BASELINE, "Yaw steps", &["True-heading tracking"], "baseline PID"),
        )),
    },
    Row {
        result: "yaw estimate drift over a hover (°)",
        snn: cell(HOVER, "hover", &["Yaw estimate drift"], "SNN"),
        reference: Some(("baseline Madgwick", cell(HOVER, "hover", &["Yaw estimate drift"], "baseline PID"))),
    },
    Row {
        result: "pitch tracking at 4 Hz flapping (°)",
        snn: cell(FREQUENCY_SWEEP, "4.00 Hz", &["Pitch tracking"], "SNN CPG-aware"),
        reference: Some(("baseline PID", cell(FREQUENCY_SWEEP, "4.00 Hz", &["Pitch tracking"], "baseline PID"))),
    },
    Row {
        result: "simulated test flights: pitch (RLS) / roll / yaw re-anchored (°)",
        snn: cell(OFFLINE, "Pitch-offset", ESTIMATES, "SNN"),
        reference: Some(("ANN", cell(OFFLINE, "Pitch-offset", ESTIMATES, "ANN"))),
    },
    Row {
        result: "real log held out: pitch (RLS) / roll / yaw re-anchored (°)",
        snn: Cell { table: REAL, instance: None, signals: ESTIMATES, column: HELD_OUT_SNN },
        reference: Some(("ANN", Cell { table: REAL, instance: None, signals: ESTIMATES, column: HELD_OUT_ANN })),
    },
    Row {
        result: "sensitivity to ±0.5 LSB IMU noise: roll / pitch (°), yaw rate (°/s)",
        snn: cell(SENSITIVITY, "snn-pitch", &["roll (°)", "pitch (°)", "yaw rate (°/s)"], "±0.5 LSB noise"),
        reference: Some((
            "ANN",
            cell(SENSITIVITY, "ann-pitch", &["roll (°)", "pitch (°)", "yaw rate (°/s)"], "±0.5 LSB noise"),
        )),
    },
];

/// The real log the run held out: the one with a held-out SNN figure.
fn held_out_log(figures: &[Figure]) -> Option<&str> {
    figures
        .iter()
        .find(|f| f.table == REAL && f.column == HELD_OUT_SNN && f.instance.ends_with(".csv"))
        .map(|f| f.instance.as_str())
}

/// A cell's figures, `a / b / c` at two decimals; an error names the first one missing.
fn render(cell: &Cell, figures: &[Figure], source: &Path) -> Result<String> {
    let instance = match cell.instance {
        Some(instance) => instance,
        None => held_out_log(figures).ok_or_else(|| {
            Error::file(
                source,
                format!(
                    "no figure of a held-out real log (column {HELD_OUT_SNN:?}): run the pipeline with --real-logs"
                ),
            )
        })?,
    };
    let values = cell
        .signals
        .iter()
        .map(|signal| {
            figures
                .iter()
                .find(|f| {
                    f.table == cell.table && f.instance == instance && f.signal == *signal && f.column == cell.column
                })
                .map(|f| format!("{:.2}", f.value))
                .ok_or_else(|| {
                    Error::file(
                        source,
                        format!(
                            "no figure of table {:?}, instance {instance:?}, signal {signal:?}, column {:?}",
                            cell.table, cell.column
                        ),
                    )
                })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(values.join(" / "))
}

/// The headline table of a report's figures (read from `source`, named in the table's note).
pub fn headline_markdown(figures: &[Figure], source: &Path, run: &str) -> Result<String> {
    let mut text = String::from("| result | SNN cascade | reference |\n|---|---:|---|\n");
    for row in HEADLINE {
        let reference = match &row.reference {
            Some((name, cell)) => format!("{name} {}", render(cell, figures, source)?),
            None => String::new(),
        };
        let _ = writeln!(text, "| {} | {} | {reference} |", row.result, render(&row.snn, figures, source)?);
    }
    let held_out = held_out_log(figures).unwrap_or("none");
    let _ = write!(
        text,
        "\nGenerated by `snn-train results` from {run}'s `report/figures.csv` (segment-level RMSE over 10 s segments, means over the flights; real log held out: {held_out})."
    );
    Ok(text)
}

/// Every figure of a report, a table per report table: rows by instance and signal, a column
/// per network or flyer, in the order the report wrote them.
pub fn results_markdown(figures: &[Figure], run: &str) -> String {
    let mut text = format!("Generated by `snn-train results` from {run}'s `report/figures.csv`.\n");
    let mut tables: Vec<&str> = Vec::new();
    for f in figures {
        if !tables.contains(&f.table.as_str()) {
            tables.push(&f.table);
        }
    }
    for table in tables {
        let rows: Vec<&Figure> = figures.iter().filter(|f| f.table == table).collect();
        let mut columns: Vec<&str> = Vec::new();
        let mut keys: Vec<(&str, &str)> = Vec::new();
        for f in &rows {
            if !columns.contains(&f.column.as_str()) {
                columns.push(&f.column);
            }
            if !keys.contains(&(f.instance.as_str(), f.signal.as_str())) {
                keys.push((&f.instance, &f.signal));
            }
        }
        let _ = write!(text, "\n### {table}\n\n| Instance | Signal | {} |\n|---|---|", columns.join(" | "));
        text.push_str(&"---:|".repeat(columns.len()));
        text.push('\n');
        for (instance, signal) in keys {
            let _ = write!(text, "| {instance} | {signal} |");
            for column in &columns {
                let value = rows.iter().find(|f| f.instance == instance && f.signal == signal && f.column == *column);
                let _ = write!(text, " {} |", value.map_or(String::new(), |f| format!("{:.2}", f.value)));
            }
            text.push('\n');
        }
    }
    text
}

/// `text` with the lines between its `<!-- MARK:begin -->` and `<!-- MARK:end -->` lines
/// replaced by `content`; an error (naming `path`) where the marks are missing or misplaced.
pub fn splice(text: &str, path: &Path, mark: &str, content: &str) -> Result<String> {
    let (begin, end) = (format!("<!-- {mark}:begin -->"), format!("<!-- {mark}:end -->"));
    let find = |wanted: &str| text.lines().position(|l| l.trim() == wanted);
    let (Some(first), Some(last)) = (find(&begin), find(&end)) else {
        return Err(Error::file(path, format!("needs a line {begin} and, after it, a line {end}")));
    };
    if last < first {
        return Err(Error::file(path, format!("{end} comes before {begin}")));
    }
    let lines: Vec<&str> = text.lines().collect();
    let mut out = lines[..=first].join("\n");
    out.push('\n');
    out.push_str(content.trim_end());
    out.push('\n');
    out.push_str(&lines[last..].join("\n"));
    if text.ends_with('\n') {
        out.push('\n');
    }
    Ok(out)
}

/// What [`update`] did to one document.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    Unchanged,
    Written,
    /// `--check`: the committed text differs; the first differing line (1-based) of the file.
    Differs {
        line: usize,
    },
}

/// Splices the headline table into `readme` and every figure into `page` from the figures at
/// `figures_path` (of the run `run`, as the notes name it); with `check`, writes nothing and
/// says where each document differs. Documents are written atomically.
pub fn update(figures_path: &Path, run: &str, readme: &Path, page: &Path, check: bool) -> Result<Vec<Outcome>> {
    let figures = crate::lab::seeds::read_figures(figures_path)?;
    let headline = headline_markdown(&figures, figures_path, run)?;
    let results = results_markdown(&figures, run);
    [(readme, HEADLINE_MARK, headline), (page, RESULTS_MARK, results)]
        .into_iter()
        .map(|(path, mark, content)| {
            let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
            let generated = splice(&text, path, mark, &content)?;
            if generated == text {
                return Ok(Outcome::Unchanged);
            }
            if check {
                let line = text
                    .lines()
                    .zip(generated.lines())
                    .position(|(a, b)| a != b)
                    .unwrap_or(text.lines().count().min(generated.lines().count()));
                return Ok(Outcome::Differs { line: line + 1 });
            }
            datagen::atomic::write_atomically(path, |w| {
                w.write_all(generated.as_bytes()).map_err(|e| Error::io(path, e))
            })?;
            Ok(Outcome::Written)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn figure(table: &str, instance: &str, signal: &str, column: &str, value: f64) -> Figure {
        Figure { table: table.into(), instance: instance.into(), signal: signal.into(), column: column.into(), value }
    }

    /// Every figure the headline reads, valued by its position (0.25 apart), plus one that it
    /// does not read.
    fn figures() -> Vec<Figure> {
        let mut all = Vec::new();
        for row in HEADLINE {
            for cell in std::iter::once(&row.snn).chain(row.reference.as_ref().map(|(_, c)| c)) {
                for signal in cell.signals {
                    let instance = cell.instance.unwrap_or("log_b.csv");
                    let value = 0.25 * all.len() as f64;
                    all.push(figure(cell.table, instance, signal, cell.column, value));
                }
            }
        }
        all.push(figure(REAL, "log_a.csv", "Roll", "SNN (sim)", 9.0));
        all
    }

    #[test]
    fn the_headline_renders_each_cell_from_its_figures_and_names_the_held_out_log() {
        let text = headline_markdown(&figures(), Path::new("f.csv"), "the quick start").unwrap();
        let lines: Vec<&str> = text.lines().collect();
        // Figures 0 and 1: pitch tracking of the SNN and of the PID.
        assert_eq!(lines[2], "| pitch-step tracking, closed loop (°) | 0.00 | baseline PID 0.25 |");
        // After five rows of one figure each and its reference, the offline estimates: the
        // SNN's figures 10, 11, 12, the ANN's 13, 14, 15; then the held-out log's.
        assert_eq!(
            lines[7],
            "| simulated test flights: pitch (RLS) / roll / yaw re-anchored (°) | 2.50 / 2.75 / 3.00 | ANN 3.25 / 3.50 / 3.75 |"
        );
        assert!(
            lines[8]
                .starts_with("| real log held out: pitch (RLS) / roll / yaw re-anchored (°) | 4.00 / 4.25 / 4.50 |")
        );
        assert!(text.ends_with("real log held out: log_b.csv)."), "{text}");
        // A missing figure is an error naming it and the file.
        let mut missing = figures();
        missing.retain(|f| f.signal != "True-heading tracking" || f.column != "SNN");
        let error = headline_markdown(&missing, Path::new("f.csv"), "run").unwrap_err().to_string();
        assert!(error.contains("f.csv") && error.contains("True-heading tracking"), "{error}");
    }

    #[test]
    fn the_results_page_pivots_each_table() {
        let figures = vec![
            figure("T (RMSE (°))", "a", "Roll", "SNN", 1.0),
            figure("T (RMSE (°))", "a", "Roll", "ANN", 2.0),
            figure("T (RMSE (°))", "b", "Pitch", "ANN", 3.0),
            figure("U", "c", "x", "y", 4.5),
        ];
        let text = results_markdown(&figures, "run");
        let expected = "\n### T (RMSE (°))\n\n| Instance | Signal | SNN | ANN |\n|---|---|---:|---:|\n| a | Roll | 1.00 | 2.00 |\n| b | Pitch |  | 3.00 |\n\n### U\n\n| Instance | Signal | y |\n|---|---|---:|\n| c | x | 4.50 |\n";
        assert!(text.ends_with(expected), "{text}");
    }

    #[test]
    fn splicing_replaces_only_between_the_marks() {
        let path = Path::new("README.md");
        let text = "# Title\n<!-- headline:begin -->\nold\nlines\n<!-- headline:end -->\nafter\n";
        let out = splice(text, path, HEADLINE_MARK, "new\n").unwrap();
        assert_eq!(out, "# Title\n<!-- headline:begin -->\nnew\n<!-- headline:end -->\nafter\n");
        // Splicing again changes nothing.
        assert_eq!(splice(&out, path, HEADLINE_MARK, "new").unwrap(), out);
        let error = splice("no marks\n", path, HEADLINE_MARK, "x").unwrap_err().to_string();
        assert!(error.contains("README.md") && error.contains("<!-- headline:begin -->"), "{error}");
        let reversed = "<!-- headline:end -->\n<!-- headline:begin -->\n";
        assert!(splice(reversed, path, HEADLINE_MARK, "x").unwrap_err().to_string().contains("comes before"));
    }

    #[test]
    fn check_reports_the_first_differing_line_and_writes_nothing() {
        let dir = std::env::temp_dir().join(format!("snn-train-results-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let csv = dir.join("figures.csv");
        crate::lab::seeds::write_figures(&csv, &figures()).unwrap();
        let (readme, page) = (dir.join("README.md"), dir.join("results.md"));
        std::fs::write(&readme, "intro\n<!-- headline:begin -->\nstale\n<!-- headline:end -->\n").unwrap();
        std::fs::write(&page, "# Results\n<!-- results:begin -->\n<!-- results:end -->\n").unwrap();
        let stale = std::fs::read_to_string(&readme).unwrap();
        let outcomes = update(&csv, "run", &readme, &page, true).unwrap();
        assert_eq!(outcomes, vec![Outcome::Differs { line: 3 }, Outcome::Differs { line: 3 }]);
        assert_eq!(std::fs::read_to_string(&readme).unwrap(), stale);
        assert_eq!(update(&csv, "run", &readme, &page, false).unwrap(), vec![Outcome::Written, Outcome::Written]);
        assert_eq!(update(&csv, "run", &readme, &page, true).unwrap(), vec![Outcome::Unchanged, Outcome::Unchanged]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
