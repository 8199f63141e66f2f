//! Log–log and linear line plots as SVG and PNG (feature `plot`).
//!
//! The font (DejaVu Sans) is compiled in, so plots look the same on every machine and nothing
//! is read from the system. Points that cannot be drawn — non-finite values, or non-positive
//! ones on a log axis, as failed runs produce — are skipped, never plotted as zero.

use plotters::coord::combinators::IntoLogRange;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Once;

/// One curve.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// legend entry
    pub name: String,
    /// `(x, y)` points, drawn in order
    pub points: Vec<(f64, f64)>,
    /// join the points with lines (otherwise markers only)
    pub lines: bool,
}

/// A figure: axes, labels with units, and curves.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// title
    pub title: String,
    /// x-axis label with unit
    pub x_label: String,
    /// y-axis label with unit
    pub y_label: String,
    /// logarithmic x axis
    pub log_x: bool,
    /// logarithmic y axis
    pub log_y: bool,
    /// curves
    pub series: Vec<Series>,
    /// corner of the legend
    pub legend: Legend,
}

/// Where the legend goes: put it where the curves are not.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Legend {
    /// upper right (default)
    #[default]
    UpperRight,
    /// lower right
    LowerRight,
    /// upper left
    UpperLeft,
    /// lower left
    LowerLeft,
}

/// A plot could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw {path}: {reason}")]
pub struct PlotError {
    path: PathBuf,
    reason: String,
}

static FONT: Once = Once::new();

/// Registers the embedded font with plotters (once per process).
pub fn register_font() {
    FONT.call_once(|| {
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

fn range(values: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite() && (!log || *v > 0.0)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return if log { (0.1, 10.0) } else { (0.0, 1.0) };
    }
    if log {
        if hi <= lo * 1.0001 {
            (lo / 2.0, hi * 2.0)
        } else {
            (lo / 1.3, hi * 1.3)
        }
    } else {
        let pad = if hi > lo {
            0.05 * (hi - lo)
        } else {
            lo.abs().max(1.0) * 0.1
        };
        (lo - pad, hi + pad)
    }
}

macro_rules! draw {
    ($root:expr, $fig:expr, $x:expr, $y:expr, $xr:expr, $yr:expr) => {{
        let fig: &Figure = $fig;
        let root = $root;
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let mut chart = ChartBuilder::on(&root)
            .caption(&fig.title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(70)
            .build_cartesian_2d($x, $y)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc(&fig.x_label)
            .y_desc(&fig.y_label)
            .x_label_formatter(&|v| format_tick(*v))
            .y_label_formatter(&|v| format_tick(*v))
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .draw()
            .map_err(|e| e.to_string())?;
        let ok = |(x, y): &(f64, f64)| {
            x.is_finite()
                && y.is_finite()
                && (!fig.log_x || *x > 0.0)
                && (!fig.log_y || *y > 0.0)
                && *x >= $xr.0
                && *x <= $xr.1
                && *y >= $yr.0
                && *y <= $yr.1
        };
        for (i, s) in fig.series.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            let pts: Vec<(f64, f64)> = s.points.iter().copied().filter(ok).collect();
            if s.lines {
                chart
                    .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
                    .map_err(|e| e.to_string())?
                    .label(s.name.clone())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                    });
                chart
                    .draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))
                    .map_err(|e| e.to_string())?;
            } else {
                chart
                    .draw_series(pts.iter().map(|&p| Circle::new(p, 4, color.filled())))
                    .map_err(|e| e.to_string())?
                    .label(s.name.clone())
                    .legend(move |(x, y)| Circle::new((x + 9, y), 4, color.filled()));
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .position(match fig.legend {
                Legend::UpperRight => SeriesLabelPosition::UpperRight,
                Legend::LowerRight => SeriesLabelPosition::LowerRight,
                Legend::UpperLeft => SeriesLabelPosition::UpperLeft,
                Legend::LowerLeft => SeriesLabelPosition::LowerLeft,
            })
            .draw()
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
        Ok::<(), String>(())
    }};
}

fn format_tick(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if (1e-2..1e4).contains(&a) {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{v:.0e}")
    }
}

fn render<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    fig: &Figure,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let xr = range(
        fig.series.iter().flat_map(|s| s.points.iter().map(|p| p.0)),
        fig.log_x,
    );
    let yr = range(
        fig.series.iter().flat_map(|s| s.points.iter().map(|p| p.1)),
        fig.log_y,
    );
    match (fig.log_x, fig.log_y) {
        (true, true) => draw!(
            root,
            fig,
            (xr.0..xr.1).log_scale(),
            (yr.0..yr.1).log_scale(),
            xr,
            yr
        ),
        (true, false) => draw!(root, fig, (xr.0..xr.1).log_scale(), yr.0..yr.1, xr, yr),
        (false, true) => draw!(root, fig, xr.0..xr.1, (yr.0..yr.1).log_scale(), xr, yr),
        (false, false) => draw!(root, fig, xr.0..xr.1, yr.0..yr.1, xr, yr),
    }
}

impl Figure {
    /// Writes `stem.svg` and `stem.png` (900×600).
    pub fn save(&self, stem: &Path) -> Result<(), PlotError> {
        register_font();
        let svg = stem.with_extension("svg");
        let png = stem.with_extension("png");
        let err = |path: &Path, reason: String| PlotError {
            path: path.to_path_buf(),
            reason,
        };
        render(SVGBackend::new(&svg, (900, 600)).into_drawing_area(), self)
            .map_err(|e| err(&svg, e))?;
        render(
            BitMapBackend::new(&png, (900, 600)).into_drawing_area(),
            self,
        )
        .map_err(|e| err(&png, e))?;
        Ok(())
    }
}
