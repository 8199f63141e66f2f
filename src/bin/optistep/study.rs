//! `optistep study …`: the studies of `optistep::study` as commands writing CSV, SVG and PNG.

use crate::output::Num;
use crate::Overrides;
use anyhow::{bail, Context, Result};
use optistep::integrator::Method;
use optistep::io::write_csv;
use optistep::plot::{Cell, Figure, Grid, Legend, Panels, Series};
use optistep::scene::{Scene, SceneError};
use optistep::solver::{HessianStrategy, LineSearchKind, SolverSettings};
use optistep::study::{self, stability, Reference};
use optistep::Simulation;
use std::path::{Path, PathBuf};

#[derive(clap::Subcommand)]
pub enum Study {
    /// Error against wall time for methods × steps.
    WorkPrecision(Common),
    /// Error against h over halvings, with fitted orders.
    Order(Common),
    /// Every line search and Hessian mode on the same steps.
    LineSearch(Common),
    /// Distance from the converged solution of the same rule as the tolerance or cap varies.
    Tolerance(Common),
    /// The built-in suite of stiff and extreme scenes.
    Stability {
        /// output directory
        #[arg(long, default_value = "out/stability")]
        out: PathBuf,
        /// methods (comma-separated; default all presets)
        #[arg(long)]
        methods: Option<String>,
    },
}

#[derive(clap::Args)]
pub struct Common {
    /// scene file or built-in scene name
    scene: String,
    /// methods, comma-separated (`newmark:β:γ`, `family:β:θ:γ` for parameters)
    #[arg(long)]
    methods: Option<String>,
    /// steps h, comma-separated, s (default: the scene's h and three halvings)
    #[arg(long)]
    dts: Option<String>,
    /// output directory (default out/<study>)
    #[arg(long)]
    out: Option<PathBuf>,
    /// end time T, s (default: the scene's duration)
    #[arg(long = "t-end")]
    t_end: Option<f64>,
    /// step of the implicit-midpoint reference, s (default: the smallest h / 8, / 16 for order)
    #[arg(long = "reference-dt")]
    reference_dt: Option<f64>,
    /// timed repeats after the warm-up
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    /// Newton steps studied by `line-search` (default min(scene steps, 20))
    #[arg(long = "study-steps")]
    study_steps: Option<usize>,
    /// line searches compared by `line-search`, comma-separated (default all)
    #[arg(long = "line-searches")]
    line_searches: Option<String>,
    /// Hessian strategies compared by `line-search`, comma-separated (default all)
    #[arg(long)]
    hessians: Option<String>,
    #[command(flatten)]
    overrides: Overrides,
}

pub fn parse_methods(list: &str) -> Result<Vec<Method>> {
    list.split(',')
        .map(|item| {
            Method::parse_spec(item, "--methods")
                .map_err(|e| anyhow::anyhow!("{}", SceneError::from(e)))
        })
        .collect()
}

/// A comma-separated list of names, each parsed by `parse`.
fn parse_list<T>(
    list: &str,
    flag: &str,
    parse: impl Fn(&str, &str) -> Result<T, optistep::ModelError>,
) -> Result<Vec<T>> {
    list.split(',')
        .map(|v| parse(v.trim(), flag).map_err(|e| anyhow::anyhow!("{e}")))
        .collect()
}

fn method_label(m: &Method) -> String {
    m.build().name()
}

fn builder(
    scene: &Scene,
) -> impl Fn(Method, f64, &SolverSettings) -> Result<Simulation, SceneError> + '_ {
    move |method, dt, settings| scene.simulation_with(method, dt, settings)
}

fn csv(path: &Path, header: &str, rows: &[Vec<String>]) -> Result<()> {
    let header: Vec<&str> = header.split(',').collect();
    write_csv(path, &header, rows)?;
    Ok(())
}

struct Setup {
    scene: Scene,
    methods: Vec<Method>,
    dts: Vec<f64>,
    t_end: f64,
    out: PathBuf,
}

fn setup(c: &Common, kind: &str, default_methods: &str) -> Result<Setup> {
    let scene = crate::load_scene(&c.scene, &c.overrides)?;
    let methods = parse_methods(c.methods.as_deref().unwrap_or(default_methods))?;
    let dts: Vec<f64> = match &c.dts {
        Some(list) => list
            .split(',')
            .map(|v| {
                let h: f64 = v
                    .trim()
                    .parse()
                    .with_context(|| format!("--dts: `{v}` is not a number"))?;
                optistep::integrator::check_time_step(h).map_err(|e| {
                    anyhow::anyhow!("{}", SceneError::from(e).renamed("integrator.dt", "--dts"))
                })
            })
            .collect::<Result<_>>()?,
        None => study::defaults::dts(scene.dt),
    };
    let t_end = c.t_end.unwrap_or(scene.dt * scene.steps as f64);
    if !(t_end.is_finite() && t_end > 0.0) {
        bail!("--t-end: must be finite and > 0 s, got {t_end}");
    }
    for &dt in &dts {
        study::frame_schedule(t_end, dt, 1).map_err(|e| anyhow::anyhow!("--dts: {e}"))?;
    }
    let out = crate::ensure_dir(
        &c.out
            .clone()
            .unwrap_or_else(|| PathBuf::from("out").join(kind)),
    )?;
    Ok(Setup {
        scene,
        methods,
        dts,
        t_end,
        out,
    })
}

fn reference(s: &Setup, dt_ref: f64, frames: usize) -> Result<Reference> {
    let tolerance = s.scene.solver.tolerance.min(1e-9);
    let key = Reference::key(s.scene.fingerprint(), s.t_end, dt_ref, frames, tolerance);
    let path = s.out.join("reference.csv");
    if let Some(r) = Reference::load(&path, &key) {
        say!(
            "reference: cached {} (implicit midpoint, h = {} s, estimated error {:.2e} m)",
            path.display(),
            r.dt,
            r.estimated_error
        );
        return Ok(r);
    }
    say!("reference: implicit midpoint at h = {dt_ref} s, checked against 2h …");
    let build = builder(&s.scene);
    let r = Reference::compute(&build, s.t_end, dt_ref, frames, &s.scene.solver)?;
    r.save(&path, &key)?;
    say!(
        "reference: estimated error {:.2e} m (distance between h and 2h)",
        r.estimated_error
    );
    Ok(r)
}

pub fn run(study: Study) -> Result<()> {
    match study {
        Study::WorkPrecision(c) => work_precision(&c),
        Study::Order(c) => order(&c),
        Study::LineSearch(c) => line_search(&c),
        Study::Tolerance(c) => tolerance(&c),
        Study::Stability { out, methods } => stability(&out, methods.as_deref()),
    }
}

fn work_precision(c: &Common) -> Result<()> {
    let s = setup(c, "work-precision", study::defaults::WORK_PRECISION_METHODS)?;
    let dt_ref = c
        .reference_dt
        .unwrap_or_else(|| study::defaults::work_precision_reference_dt(&s.dts));
    let frames = study::defaults::work_precision_frames(s.t_end, &s.dts, dt_ref);
    let r = reference(&s, dt_ref, frames)?;
    let build = builder(&s.scene);
    let rows = study::work_precision(
        &build,
        &s.methods,
        &s.dts,
        &s.scene.solver,
        s.t_end,
        frames,
        &r,
        c.repeats,
    );
    say!(
        "{:<28} {:>10} {:>11} {:>11} {:>11} {:>10} {:>8}  status",
        "method",
        "dt (s)",
        "err final",
        "err l2",
        "err linf",
        "seconds",
        "newton"
    );
    let mut lines = Vec::new();
    for w in &rows {
        say!(
            "{:<28} {:>10.3e} {:>11.3e} {:>11.3e} {:>11.3e} {:>10.4} {:>8}  {}",
            method_label(&w.method),
            w.dt,
            w.errors.final_time,
            w.errors.l2,
            w.errors.linf,
            w.seconds,
            w.newton_iterations,
            w.status
        );
        lines.push(vec![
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
        ]);
    }
    csv(&s.out.join("work_precision.csv"), "method,dt,tolerance,line_search,error_final,error_l2,error_linf,seconds,newton_iterations,ls_evaluations,status", &lines)?;
    let series = s
        .methods
        .iter()
        .map(|m| {
            Series::line(
                method_label(m),
                rows.iter()
                    .filter(|w| w.method == *m)
                    .map(|w| (w.seconds, w.errors.final_time))
                    .collect(),
            )
        })
        .collect();
    Figure {
        title: format!("work-precision: {} to T = {} s", s.scene.name, s.t_end),
        x_label: "wall time of the stepping (s, this machine)".into(),
        y_label: "final-time position error (m)".into(),
        log_x: true,
        log_y: true,
        series,
        legend: Legend::Outside,
    }
    .save(&s.out.join("work_precision"))?;
    say!(
        "wrote {}/work_precision.{{csv,svg,png}} ({frames} frames for the l2/linf errors)",
        s.out.display()
    );
    Ok(())
}

fn order(c: &Common) -> Result<()> {
    let s = setup(c, "order", study::defaults::ORDER_METHODS)?;
    let dt_ref = c
        .reference_dt
        .unwrap_or_else(|| study::defaults::order_reference_dt(&s.dts));
    let r = reference(&s, dt_ref, 1)?;
    let build = builder(&s.scene);
    let (rows, fits) = study::order(&build, &s.methods, &s.dts, &s.scene.solver, s.t_end, &r);
    let lines: Vec<Vec<String>> = rows
        .iter()
        .map(|o| {
            vec![
                method_label(&o.method),
                Num(o.dt).to_string(),
                Num(o.error_final).to_string(),
            ]
        })
        .collect();
    csv(&s.out.join("order.csv"), "method,dt,error_final", &lines)?;
    say!("{:<28} {:>11} {:>8}", "method", "theoretical", "fitted");
    let mut fit_lines = Vec::new();
    for f in &fits {
        let fitted = f.fitted.map_or("NaN".to_string(), |v| format!("{v:.3}"));
        say!(
            "{:<28} {:>11} {:>8}",
            method_label(&f.method),
            f.theoretical,
            fitted
        );
        fit_lines.push(vec![
            method_label(&f.method),
            f.theoretical.to_string(),
            fitted,
        ]);
    }
    csv(
        &s.out.join("order_slopes.csv"),
        "method,theoretical_order,fitted_slope",
        &fit_lines,
    )?;
    let mut series: Vec<Series> = s
        .methods
        .iter()
        .zip(&fits)
        .map(|(m, f)| {
            let slope = f
                .fitted
                .map_or("no fit".into(), |v| format!("slope {v:.2}"));
            Series::line(
                format!("{} ({slope})", method_label(m)),
                rows.iter()
                    .filter(|o| o.method == *m)
                    .map(|o| (o.dt, o.error_final))
                    .collect(),
            )
        })
        .collect();
    // Reference slopes 1 and 2 through the median error at the largest step.
    let (h_max, h_min) = (
        s.dts.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        s.dts.iter().copied().fold(f64::INFINITY, f64::min),
    );
    let mut at_max: Vec<f64> = rows
        .iter()
        .filter(|o| o.dt == h_max && o.error_final.is_finite() && o.error_final > 0.0)
        .map(|o| o.error_final)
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
        title: format!("convergence order: {} at T = {} s", s.scene.name, s.t_end),
        x_label: "time step h (s)".into(),
        y_label: "final-time position error (m)".into(),
        log_x: true,
        log_y: true,
        series,
        legend: Legend::Outside,
    }
    .save(&s.out.join("order"))?;
    say!(
        "reference error estimate {:.2e} m; wrote {}/order.{{csv,svg,png}} and order_slopes.csv",
        r.estimated_error,
        s.out.display()
    );
    Ok(())
}

fn line_search(c: &Common) -> Result<()> {
    let s = setup(c, "line-search", "backward-euler")?;
    let methods = if c.methods.is_some() {
        s.methods.clone()
    } else {
        vec![s.scene.method]
    };
    let line_searches = match &c.line_searches {
        Some(l) => parse_list(l, "--line-searches", LineSearchKind::parse)?,
        None => LineSearchKind::ALL.to_vec(),
    };
    let hessians = match &c.hessians {
        Some(l) => parse_list(l, "--hessians", HessianStrategy::parse)?,
        None => HessianStrategy::ALL.to_vec(),
    };
    let steps = c.study_steps.unwrap_or(s.scene.steps.min(20));
    let build = builder(&s.scene);
    let (mut per_iter, mut per_step) = (Vec::new(), Vec::new());
    let several = methods.len() > 1;
    // One panel per Hessian strategy (per method, with several), a curve per line search.
    let (mut by_iter, mut by_time) = (Vec::new(), Vec::new());
    for &method in &methods {
        let runs = study::line_search(
            &build,
            method,
            s.scene.dt,
            steps,
            &s.scene.solver,
            &line_searches,
            &hessians,
        );
        say!(
            "{} × {steps} steps of {} at h = {} s",
            s.scene.name,
            method_label(&method),
            s.scene.dt
        );
        say!(
            "{:<26} {:>8} {:>9} {:>9} {:>10} {:>9}  status",
            "line search / Hessian",
            "newton",
            "its/step",
            "ls evals",
            "seconds",
            "ls fails"
        );
        for &hessian in &hessians {
            let (mut pi_series, mut pt_series) = (Vec::new(), Vec::new());
            for r in runs.iter().filter(|r| r.hessian == hessian) {
                let label = format!("{} / {}", r.line_search.name(), r.hessian.name());
                let (mut its, mut evals, mut fails, mut secs) = (0, 0, 0, 0.0);
                let (mut k, mut t0) = (0usize, 0.0f64);
                let (mut pi, mut pt) = (Vec::new(), Vec::new());
                for st in &r.steps {
                    its += st.newton_iterations;
                    evals += st.ls_evaluations;
                    fails += st.line_search_failures;
                    let secs_step = st.timings.total.as_secs_f64();
                    per_step.push(vec![
                        method_label(&method),
                        r.line_search.name().to_string(),
                        r.hessian.name().to_string(),
                        st.step.to_string(),
                        st.newton_iterations.to_string(),
                        st.numeric_factorizations.to_string(),
                        st.ls_evaluations.to_string(),
                        Num(secs_step).to_string(),
                        st.criterion.name().to_string(),
                        st.status.name().to_string(),
                    ]);
                    for (i, h) in st.history.iter().enumerate() {
                        k += 1;
                        per_iter.push(vec![
                            method_label(&method),
                            r.line_search.name().to_string(),
                            r.hessian.name().to_string(),
                            st.step.to_string(),
                            (i + 1).to_string(),
                            Num(h.gradient_norm).to_string(),
                            Num(h.step_residual).to_string(),
                            Num(h.step_length).to_string(),
                            Num(h.energy).to_string(),
                            Num(t0 + h.elapsed).to_string(),
                        ]);
                        pi.push((k as f64, h.step_residual));
                        pt.push((t0 + h.elapsed, h.step_residual));
                    }
                    t0 += secs_step;
                    secs += secs_step;
                }
                let n = r.steps.len().max(1);
                say!(
                    "{label:<26} {its:>8} {:>9.2} {evals:>9} {secs:>10.4} {fails:>9}  {}",
                    its as f64 / n as f64,
                    r.status
                );
                pi_series.push(Series::line(r.line_search.name(), pi));
                pt_series.push(Series::line(r.line_search.name(), pt));
            }
            let title = if several {
                format!("{} / {}", method_label(&method), hessian.name())
            } else {
                format!("Hessian: {}", hessian.name())
            };
            let panel = |x_label: &str, series| Figure {
                title: title.clone(),
                x_label: x_label.into(),
                y_label: "residual ‖Δx‖∞/h (m/s)".into(),
                log_x: false,
                log_y: true,
                series,
                legend: Legend::Outside,
            };
            by_iter.push(panel("Newton iteration (cumulative)", pi_series));
            by_time.push(panel("wall time (s, cumulative)", pt_series));
        }
    }
    csv(&s.out.join("line_search.csv"), "method,line_search,hessian,step,iteration,gradient_norm,step_residual,step_length,energy,elapsed_s", &per_iter)?;
    csv(
        &s.out.join("line_search_steps.csv"),
        "method,line_search,hessian,step,newton_iterations,factorizations,ls_evaluations,seconds,criterion,status",
        &per_step,
    )?;
    let columns = hessians.len().clamp(1, 3);
    for (panels, stem) in [
        (by_iter, "line_search_iterations"),
        (by_time, "line_search_time"),
    ] {
        Panels {
            title: format!("Newton residual: {} ({steps} steps)", s.scene.name),
            panels,
            columns,
        }
        .save(&s.out.join(stem))?;
    }
    say!("wrote {}/line_search.csv, line_search_steps.csv, line_search_iterations.{{svg,png}}, line_search_time.{{svg,png}}", s.out.display());
    Ok(())
}

fn tolerance(c: &Common) -> Result<()> {
    let s = setup(c, "tolerance", "backward-euler")?;
    let methods = if c.methods.is_some() {
        s.methods.clone()
    } else {
        vec![s.scene.method]
    };
    let t_end = c.t_end.unwrap_or(s.scene.dt * s.scene.steps.min(60) as f64);
    let tolerances: Vec<f64> = (0..9).map(|k| 10f64.powi(-k - 1)).collect();
    let caps = [1, 2, 3, 5, 8];
    let build = builder(&s.scene);
    let mut lines = Vec::new();
    let mut series = Vec::new();
    for &method in &methods {
        let (rows, converged_seconds) = study::tolerance(
            &build,
            method,
            s.scene.dt,
            &s.scene.solver,
            t_end,
            &tolerances,
            &caps,
            c.repeats,
        )?;
        say!("{} with {} at h = {} s to T = {t_end} s; converged run (1e-11 m/s) took {converged_seconds:.4} s", s.scene.name, method_label(&method), s.scene.dt);
        say!(
            "{:>12} {:>8} {:>12} {:>10} {:>8}  status",
            "tolerance",
            "max its",
            "error (m)",
            "seconds",
            "newton"
        );
        for r in &rows {
            let tol = r
                .tolerance
                .map_or("never".to_string(), |t| format!("{t:.0e}"));
            say!(
                "{tol:>12} {:>8} {:>12.3e} {:>10.4} {:>8}  {}",
                r.max_iterations,
                r.error_final,
                r.seconds,
                r.newton_iterations,
                r.status
            );
            lines.push(vec![
                method_label(&method),
                Num(s.scene.dt).to_string(),
                r.tolerance.map_or(String::new(), |t| Num(t).to_string()),
                r.max_iterations.to_string(),
                Num(r.error_final).to_string(),
                Num(r.seconds).to_string(),
                r.newton_iterations.to_string(),
                r.status.to_string(),
            ]);
        }
        let n = tolerances.len();
        let prefix = if methods.len() > 1 {
            format!("{}: ", method_label(&method))
        } else {
            String::new()
        };
        series.push(Series::line(
            format!("{prefix}tolerance 1e-1 … 1e-9 m/s"),
            rows[..n]
                .iter()
                .map(|r| (r.seconds, r.error_final))
                .collect(),
        ));
        series.push(Series::line(
            format!("{prefix}iteration cap 1, 2, 3, 5, 8"),
            rows[n..]
                .iter()
                .map(|r| (r.seconds, r.error_final))
                .collect(),
        ));
    }
    csv(
        &s.out.join("tolerance.csv"),
        "method,dt,tolerance,max_iterations,error_final,seconds,newton_iterations,status",
        &lines,
    )?;
    Figure {
        title: format!("solver error: {}", s.scene.name),
        x_label: "wall time of the stepping (s)".into(),
        y_label: "distance from the converged solution (m)".into(),
        log_x: true,
        log_y: true,
        series,
        legend: Legend::Outside,
    }
    .save(&s.out.join("tolerance"))?;
    say!("wrote {}/tolerance.{{csv,svg,png}}", s.out.display());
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

fn stability(out: &Path, methods: Option<&str>) -> Result<()> {
    use stability::Verdict;
    let methods = parse_methods(methods.unwrap_or(
        "forward-euler,symplectic-euler,backward-euler,trapezoid,implicit-midpoint,bdf2,newmark",
    ))?;
    let out = crate::ensure_dir(out)?;
    // A generous cap: nearly inextensible chains (1e10 N/m) need ~300 iterations in one step.
    let settings = SolverSettings {
        max_iterations: 1000,
        ..Default::default()
    };
    let cases = stability::suite()?;
    let mut lines = Vec::new();
    let mut cells = Vec::new();
    say!(
        "{:<22} {:>9} {:>11} {:<18} {:<28} {:>12} {:>8}",
        "case",
        "h (s)",
        "h_crit (s)",
        "method",
        "outcome",
        "max E/E0",
        "newton"
    );
    for case in &cases {
        let lambda = stability::max_eigenvalue(case, 200);
        let h_crit = if lambda > 0.0 {
            2.0 / lambda.sqrt()
        } else {
            f64::INFINITY
        };
        let mut row = Vec::new();
        for m in &methods {
            let o = stability::run_case(case, *m, &settings);
            let outcome = match o.step {
                Some(step) => format!("{} at step {step}", o.verdict),
                None => o.verdict.to_string(),
            };
            say!(
                "{:<22} {:>9.1e} {:>11.3e} {:<18} {:<28} {:>12.4e} {:>8}",
                case.name,
                case.dt,
                h_crit,
                method_label(m),
                outcome,
                o.max_energy_ratio,
                o.newton_iterations
            );
            lines.push(vec![
                case.name.clone(),
                method_label(m),
                Num(case.dt).to_string(),
                case.steps.to_string(),
                Num(h_crit).to_string(),
                o.verdict.name().to_string(),
                o.step.map_or(String::new(), |s| s.to_string()),
                Num(o.max_energy_ratio).to_string(),
                o.newton_iterations.to_string(),
                (case.dt > h_crit).to_string(),
                o.detail.clone(),
            ]);
            let mut text = format!("E/E0 {}", short(o.max_energy_ratio));
            if let Some(step) = o.step {
                text.push_str(&format!("\nat step {step}"));
            }
            row.push(Cell {
                category: Verdict::ALL
                    .iter()
                    .position(|v| *v == o.verdict)
                    .unwrap_or(0),
                text,
            });
        }
        cells.push(row);
    }
    csv(
        &out.join("stability.csv"),
        "case,method,dt,steps,stable_dt_estimate,outcome,step,max_energy_ratio,newton_iterations,dt_above_estimate,detail",
        &lines,
    )?;
    let colours = [
        [166, 219, 160],
        [254, 224, 139],
        [244, 109, 67],
        [190, 190, 190],
    ];
    Grid {
        title: "stability suite: outcome and largest E(t)/E(0) per method and case".into(),
        rows: cases
            .iter()
            .map(|c| format!("{} (h = {:.0e} s)", c.name, c.dt))
            .collect(),
        columns: methods.iter().map(method_label).collect(),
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
    say!("h_crit = 2/sqrt(lambda_max(M^-1 K)) at the initial state; wrote {}/stability.{{csv,svg,png}}", out.display());
    Ok(())
}
