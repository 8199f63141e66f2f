//! A study's table and figure, made one way for every front end: the command line, a merge of
//! sharded runs (which has only the tables), and Python's `out=`. Rows become a [`Table`] of
//! the CSV's strings; the figure is drawn from the table alone, so a merged study draws what
//! one machine draws.

use super::{OrderRow, ToleranceRow, WorkPrecisionRow};
use crate::integrator::Method;
use crate::io::Num;
use std::path::Path;

/// What went wrong writing a study's outputs.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// the table lacks a column or holds something that is not what the column says
    #[error("{0}")]
    Table(String),
    /// a file could not be written
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// a figure could not be drawn or written
    #[cfg(feature = "plot")]
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
}

/// A study's table: header and rows, each field as its CSV writes it.
#[derive(Clone, Debug, PartialEq)]
pub struct Table {
    /// column names
    pub header: Vec<String>,
    /// rows, as many fields each as the header
    pub rows: Vec<Vec<String>>,
}

impl Table {
    /// An empty table with the comma-separated `header`.
    pub fn new(header: &str) -> Self {
        Self {
            header: header.split(',').map(str::to_string).collect(),
            rows: Vec::new(),
        }
    }

    /// The index of `column`.
    pub fn column(&self, column: &str) -> Result<usize, ReportError> {
        self.header
            .iter()
            .position(|h| h == column)
            .ok_or_else(|| ReportError::Table(format!("the table has no column `{column}`")))
    }

    /// Column `column` of every row, parsed as numbers (`NaN` and `inf` as written).
    pub fn numbers(&self, column: &str) -> Result<Vec<f64>, ReportError> {
        let c = self.column(column)?;
        self.rows
            .iter()
            .map(|r| {
                r[c].parse::<f64>().map_err(|_| {
                    ReportError::Table(format!("{column}: `{}` is not a number", r[c]))
                })
            })
            .collect()
    }

    /// Column `column` of every row, as written.
    pub fn strings(&self, column: &str) -> Result<Vec<&str>, ReportError> {
        let c = self.column(column)?;
        Ok(self.rows.iter().map(|r| r[c].as_str()).collect())
    }

    /// The distinct values of `column`, in order of appearance.
    pub fn distinct(&self, column: &str) -> Result<Vec<String>, ReportError> {
        let mut seen: Vec<String> = Vec::new();
        for v in self.strings(column)? {
            if !seen.iter().any(|s| s == v) {
                seen.push(v.to_string());
            }
        }
        Ok(seen)
    }

    /// Writes the table as CSV (atomically).
    pub fn write(&self, path: &Path) -> Result<(), ReportError> {
        let header: Vec<&str> = self.header.iter().map(String::as_str).collect();
        crate::io::write_csv(path, &header, &self.rows)?;
        Ok(())
    }
}

/// A method's name in tables and legends.
pub fn method_label(m: &Method) -> String {
    m.build().name()
}

/// The columns of `work_precision.csv`.
pub const WORK_PRECISION_COLUMNS: &str = "method,dt,tolerance,line_search,error_final,error_l2,error_linf,seconds,newton_iterations,ls_evaluations,status,host";

/// The columns of `order.csv`.
pub const ORDER_COLUMNS: &str = "method,dt,error_final,host";

/// The columns of `tolerance.csv`.
pub const TOLERANCE_COLUMNS: &str =
    "method,dt,tolerance,max_iterations,error_final,seconds,newton_iterations,status";

/// The work–precision table of `rows`, run on `host`.
pub fn work_precision_table(rows: &[WorkPrecisionRow], host: &str) -> Table {
    let mut t = Table::new(WORK_PRECISION_COLUMNS);
    for w in rows {
        t.rows.push(vec![
            method_label(&w.method),
            Num(w.dt).to_string(),
            Num(w.tolerance).to_string(),
            w.line_search.name().to_string(),
            Num(w.errors.final_time).to_string(),
            Num(w.errors.l2).to_string(),
            Num(w.errors.linf).to_string(),
            Num(w.seconds).to_string(),
            w.newton_iterations.to_string(),
            w.ls_evaluations.to_string(),
            w.status.to_string(),
            host.to_string(),
        ]);
    }
    t
}

/// The order table of `rows`, run on `host`.
pub fn order_table(rows: &[OrderRow], host: &str) -> Table {
    let mut t = Table::new(ORDER_COLUMNS);
    for o in rows {
        t.rows.push(vec![
            method_label(&o.method),
            Num(o.dt).to_string(),
            Num(o.error_final).to_string(),
            host.to_string(),
        ]);
    }
    t
}

/// The tolerance table of each method's rows at step `dt`.
pub fn tolerance_table(rows: &[(Method, ToleranceRow)], dt: f64) -> Table {
    let mut t = Table::new(TOLERANCE_COLUMNS);
    for (m, r) in rows {
        t.rows.push(vec![
            method_label(m),
            Num(dt).to_string(),
            r.tolerance.map_or(String::new(), |t| Num(t).to_string()),
            r.max_iterations.to_string(),
            Num(r.error_final).to_string(),
            Num(r.seconds).to_string(),
            r.newton_iterations.to_string(),
            r.status.to_string(),
        ]);
    }
    t
}

/// One method's fitted order, as `order_slopes.csv` has it.
#[derive(Clone, Debug, PartialEq)]
pub struct FittedOrder {
    /// method name
    pub method: String,
    /// theoretical order
    pub theoretical: u32,
    /// least-squares slope of log error against log h (`None` with fewer than two points)
    pub fitted: Option<f64>,
}

/// The slopes of `table` (an order table) for each of `methods`.
pub fn fitted_orders(table: &Table, methods: &[Method]) -> Result<Vec<FittedOrder>, ReportError> {
    let (labels, dts, errors) = (
        table.strings("method")?,
        table.numbers("dt")?,
        table.numbers("error_final")?,
    );
    Ok(methods
        .iter()
        .map(|m| {
            let label = method_label(m);
            let (h, e): (Vec<f64>, Vec<f64>) = (0..labels.len())
                .filter(|&k| labels[k] == label)
                .map(|k| (dts[k], errors[k]))
                .unzip();
            FittedOrder {
                fitted: super::metrics::fitted_slope(&h, &e),
                theoretical: m.build().order(),
                method: label,
            }
        })
        .collect())
}

#[cfg(feature = "plot")]
mod figures {
    use super::*;
    use crate::plot::{Cell, Figure, Grid, Legend, Series};
    use crate::study::stability::{self, Verdict};

    /// `work_precision.{csv,svg,png}` in `out`: a curve per method of final-time error against
    /// seconds — per method and host when the rows come from several hosts, whose run times
    /// do not compare, which the axis then says.
    pub fn work_precision_outputs(
        out: &Path,
        table: &Table,
        scene: &str,
        t_end: &str,
    ) -> Result<(), ReportError> {
        table.write(&out.join("work_precision.csv"))?;
        let hosts = table.distinct("host")?;
        let (methods, host_of) = (table.strings("method")?, table.strings("host")?);
        let (seconds, errors) = (table.numbers("seconds")?, table.numbers("error_final")?);
        let mut curves: Vec<(&str, &str)> = Vec::new();
        for (m, h) in methods.iter().zip(&host_of) {
            if !curves.contains(&(m, h)) {
                curves.push((m, h));
            }
        }
        let series = curves
            .iter()
            .map(|&(method, host)| {
                let label = if hosts.len() > 1 {
                    format!("{method} @ {host}")
                } else {
                    method.to_string()
                };
                Series::line(
                    label,
                    (0..table.rows.len())
                        .filter(|&k| methods[k] == method && host_of[k] == host)
                        .map(|k| (seconds[k], errors[k]))
                        .collect(),
                )
            })
            .collect();
        let x_label = match &hosts[..] {
            [one] => format!("wall time of the stepping (s, on {one})"),
            _ => format!(
                "wall time of the stepping (s; {} hosts: times compare only within one host)",
                hosts.len()
            ),
        };
        Figure {
            title: format!("work-precision: {scene} to T = {t_end} s"),
            x_label,
            y_label: "final-time position error (m)".into(),
            log_x: true,
            log_y: true,
            series,
            legend: Legend::Outside,
        }
        .save(&out.join("work_precision"))?;
        Ok(())
    }

    /// `order.csv`, `order_slopes.csv` and `order.{svg,png}` in `out`; returns the fits.
    pub fn order_outputs(
        out: &Path,
        table: &Table,
        methods: &[Method],
        scene: &str,
        t_end: &str,
    ) -> Result<Vec<FittedOrder>, ReportError> {
        table.write(&out.join("order.csv"))?;
        let fits = fitted_orders(table, methods)?;
        let mut slopes = Table::new("method,theoretical_order,fitted_slope");
        for f in &fits {
            slopes.rows.push(vec![
                f.method.clone(),
                f.theoretical.to_string(),
                f.fitted.map_or("NaN".to_string(), |v| format!("{v:.3}")),
            ]);
        }
        slopes.write(&out.join("order_slopes.csv"))?;
        let (labels, dts, errors) = (
            table.strings("method")?,
            table.numbers("dt")?,
            table.numbers("error_final")?,
        );
        let mut series: Vec<Series> = fits
            .iter()
            .map(|f| {
                let slope = f
                    .fitted
                    .map_or("no fit".into(), |v| format!("slope {v:.2}"));
                Series::line(
                    format!("{} ({slope})", f.method),
                    (0..labels.len())
                        .filter(|&k| labels[k] == f.method)
                        .map(|k| (dts[k], errors[k]))
                        .collect(),
                )
            })
            .collect();
        // Reference slopes 1 and 2 through the median error at the largest step.
        let (h_max, h_min) = (
            dts.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            dts.iter().copied().fold(f64::INFINITY, f64::min),
        );
        let mut at_max: Vec<f64> = (0..dts.len())
            // exact: h_max is one of these very values
            .filter(|&k| dts[k].to_bits() == h_max.to_bits())
            .filter(|&k| errors[k].is_finite() && errors[k] > 0.0)
            .map(|k| errors[k])
            .collect();
        at_max.sort_by(f64::total_cmp);
        if let Some(&e) = at_max.get(at_max.len() / 2) {
            for p in [1, 2] {
                series.push(Series::reference(
                    format!("reference slope {p}"),
                    vec![(h_max, e), (h_min, e * (h_min / h_max).powi(p))],
                ));
            }
        }
        Figure {
            title: format!("convergence order: {scene} at T = {t_end} s"),
            x_label: "time step h (s)".into(),
            y_label: "final-time position error (m)".into(),
            log_x: true,
            log_y: true,
            series,
            legend: Legend::Outside,
        }
        .save(&out.join("order"))?;
        Ok(fits)
    }

    /// `tolerance.{csv,svg,png}` in `out`: per method, a curve over the tolerances and one
    /// over the iteration caps (the rows without a tolerance).
    pub fn tolerance_outputs(out: &Path, table: &Table, scene: &str) -> Result<(), ReportError> {
        table.write(&out.join("tolerance.csv"))?;
        let methods = table.distinct("method")?;
        let (method, tolerance) = (table.strings("method")?, table.strings("tolerance")?);
        let (seconds, errors) = (table.numbers("seconds")?, table.numbers("error_final")?);
        let mut series = Vec::new();
        for m in &methods {
            let prefix = if methods.len() > 1 {
                format!("{m}: ")
            } else {
                String::new()
            };
            for (capped, name) in [
                (false, "tolerance 1e-1 … 1e-9 m/s"),
                (true, "iteration cap 1, 2, 3, 5, 8"),
            ] {
                series.push(Series::line(
                    format!("{prefix}{name}"),
                    (0..method.len())
                        .filter(|&k| method[k] == m && tolerance[k].is_empty() == capped)
                        .map(|k| (seconds[k], errors[k]))
                        .collect(),
                ));
            }
        }
        Figure {
            title: format!("solver error: {scene}"),
            x_label: "wall time of the stepping (s)".into(),
            y_label: "distance from the converged solution (m)".into(),
            log_x: true,
            log_y: true,
            series,
            legend: Legend::Outside,
        }
        .save(&out.join("tolerance"))?;
        Ok(())
    }

    /// `1.00`, `8.9`, `2.5e2`, `∞`: a ratio short enough for a cell.
    fn short(v: f64) -> String {
        if !v.is_finite() {
            "∞".into()
        } else if v < 100.0 {
            format!("{v:.2}")
        } else {
            format!("{v:.1e}")
        }
    }

    /// `stability.{csv,svg,png}` in `out`: a cell per case (rows, in order of appearance) and
    /// method (columns, `methods`' order), coloured by verdict.
    pub fn stability_outputs(
        out: &Path,
        table: &Table,
        methods: &[Method],
    ) -> Result<(), ReportError> {
        table.write(&out.join("stability.csv"))?;
        let columns: Vec<String> = methods.iter().map(method_label).collect();
        let (case, method, outcome, step) = (
            table.strings("case")?,
            table.strings("method")?,
            table.strings("outcome")?,
            table.strings("step")?,
        );
        let (dt, ratio) = (table.numbers("dt")?, table.numbers("max_energy_ratio")?);
        let cases = table.distinct("case")?;
        let mut rows = Vec::new();
        let mut cells = Vec::new();
        for name in &cases {
            let mut row = Vec::new();
            for label in &columns {
                let k = (0..case.len())
                    .find(|&k| case[k] == name && method[k] == label)
                    .ok_or_else(|| {
                        ReportError::Table(format!(
                            "stability: no row for case {name}, method {label}"
                        ))
                    })?;
                if row.is_empty() {
                    rows.push(format!("{name} (h = {:.0e} s)", dt[k]));
                }
                let mut text = format!("E/E0 {}", short(ratio[k]));
                if !step[k].is_empty() {
                    text.push_str(&format!("\nat step {}", step[k]));
                }
                row.push(Cell {
                    category: Verdict::ALL
                        .iter()
                        .position(|v| v.name() == outcome[k])
                        .unwrap_or(0),
                    text,
                });
            }
            cells.push(row);
        }
        let colours = [
            [166, 219, 160],
            [254, 224, 139],
            [244, 109, 67],
            [190, 190, 190],
        ];
        Grid {
            title: "stability suite: outcome and largest E(t)/E(0) per method and case".into(),
            rows,
            columns,
            cells,
            categories: Verdict::ALL
                .iter()
                .zip(colours)
                .map(|(v, c)| (v.name().to_string(), c))
                .collect(),
            note: format!(
                "no gravity, no damping: the exact energy is constant; energy grew: max E/E0 > {}, blew up: > {} or non-finite",
                stability::GREW,
                stability::BLOW_UP
            ),
        }
        .save(&out.join("stability"))?;
        Ok(())
    }
}

#[cfg(feature = "plot")]
pub use figures::{order_outputs, stability_outputs, tolerance_outputs, work_precision_outputs};
