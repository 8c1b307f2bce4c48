//! PNG plots of the report (plotters, bitmap backend, DejaVu Sans bundled by the `dejavu`
//! crate so that no system font is needed). Every file is drawn to a temporary name and
//! renamed into place.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

use crate::error::{Error, Result};

/// A line of a panel: `(x, y)` points; non-finite y values break the line.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f32, f32)>,
    pub dashed: bool,
    /// A dot at every point (a few measured points rather than a signal).
    pub markers: bool,
}

/// One chart of a stacked figure.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    pub title: String,
    pub y_label: String,
    pub series: Vec<Series>,
}

/// Bars of one chart: `(name, value)`.
#[derive(Debug, Clone, PartialEq)]
pub struct BarPanel {
    pub title: String,
    pub y_label: String,
    pub bars: Vec<(String, f64)>,
}

const FONT: &str = "sans-serif";
const COLOURS: [RGBColor; 6] = [
    RGBColor(0, 0, 0),
    RGBColor(214, 39, 40),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
];

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bundled font is valid; a failure would only leave text undrawn.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
    });
}

/// Draws to a temporary file next to `path`, then renames it into place.
fn atomically(path: &Path, draw: impl FnOnce(&Path) -> std::result::Result<(), String>) -> Result<()> {
    register_font();
    let temporary = path.with_extension("partial.png");
    draw(&temporary).map_err(|e| Error::file(path, format!("cannot draw the plot: {e}")))?;
    std::fs::rename(&temporary, path).map_err(|e| Error::io(path, e))
}

fn range(values: impl Iterator<Item = f32>) -> std::ops::Range<f32> {
    let (mut low, mut high) = (f32::INFINITY, f32::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        low = low.min(v);
        high = high.max(v);
    }
    if !low.is_finite() {
        return 0.0..1.0;
    }
    let margin = ((high - low) * 0.05).max(1e-3);
    (low - margin)..(high + margin)
}

/// Stacked line charts sharing the x axis.
pub fn lines(path: &Path, x_label: &str, panels: &[Panel]) -> Result<()> {
    atomically(path, |file| {
        let height = 300 * panels.len().max(1) as u32;
        let root = BitMapBackend::new(file, (1000, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        for (area, panel) in root.split_evenly((panels.len().max(1), 1)).iter().zip(panels) {
            let points = || panel.series.iter().flat_map(|s| s.points.iter());
            let x = range(points().map(|p| p.0));
            let y = range(points().map(|p| p.1));
            let mut chart = ChartBuilder::on(area)
                .caption(&panel.title, (FONT, 18))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(60)
                .build_cartesian_2d(x, y)
                .map_err(|e| e.to_string())?;
            chart
                .configure_mesh()
                .x_desc(x_label)
                .y_desc(&panel.y_label)
                .label_style((FONT, 12))
                .draw()
                .map_err(|e| e.to_string())?;
            for (i, series) in panel.series.iter().enumerate() {
                let colour = COLOURS[i % COLOURS.len()];
                let style = colour.stroke_width(if series.dashed { 1 } else { 2 });
                // Non-finite values split the line into runs.
                let runs = series.points.split(|p| !p.1.is_finite()).filter(|run| !run.is_empty());
                let mut labelled = false;
                for run in runs {
                    if series.markers {
                        chart
                            .draw_series(run.iter().map(|p| Circle::new(*p, 4, colour.filled())))
                            .map_err(|e| e.to_string())?;
                    }
                    let drawn = if series.dashed {
                        chart.draw_series(DashedLineSeries::new(run.iter().copied(), 6, 4, style))
                    } else {
                        chart.draw_series(LineSeries::new(run.iter().copied(), style))
                    }
                    .map_err(|e| e.to_string())?;
                    if !labelled {
                        drawn
                            .label(&series.label)
                            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
                        labelled = true;
                    }
                }
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .label_font((FONT, 12))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(|e| e.to_string())?;
        }
        root.present().map_err(|e| e.to_string())
    })
}

/// Side-by-side bar charts.
pub fn bars(path: &Path, panels: &[BarPanel]) -> Result<()> {
    atomically(path, |file| {
        let width = 500 * panels.len().max(1) as u32;
        let root = BitMapBackend::new(file, (width, 420)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        for (area, panel) in root.split_evenly((1, panels.len().max(1))).iter().zip(panels) {
            let top = panel.bars.iter().map(|b| b.1).fold(0.0_f64, f64::max).max(1e-9) * 1.15;
            let n = panel.bars.len();
            let names: Vec<String> = panel.bars.iter().map(|b| b.0.clone()).collect();
            let mut chart = ChartBuilder::on(area)
                .caption(&panel.title, (FONT, 18))
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(70)
                .build_cartesian_2d((0..n).into_segmented(), 0.0..top)
                .map_err(|e| e.to_string())?;
            chart
                .configure_mesh()
                .disable_x_mesh()
                .y_desc(&panel.y_label)
                .x_labels(n)
                .x_label_formatter(&|v| match v {
                    SegmentValue::CenterOf(i) => names.get(*i).cloned().unwrap_or_default(),
                    _ => String::new(),
                })
                .label_style((FONT, 12))
                .draw()
                .map_err(|e| e.to_string())?;
            chart
                .draw_series(panel.bars.iter().enumerate().map(|(i, (_, value))| {
                    let colour = COLOURS[(i + 1) % COLOURS.len()];
                    let mut bar = Rectangle::new(
                        [(SegmentValue::Exact(i), 0.0), (SegmentValue::Exact(i + 1), *value)],
                        colour.mix(0.8).filled(),
                    );
                    bar.set_margin(0, 0, 12, 12);
                    bar
                }))
                .map_err(|e| e.to_string())?;
        }
        root.present().map_err(|e| e.to_string())
    })
}
