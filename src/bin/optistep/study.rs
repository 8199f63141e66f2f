//! `optistep study …`: the studies of `optistep::study` as commands writing CSV, SVG and PNG.

use crate::output::{AtomicFile, Num};
use crate::Overrides;
use anyhow::{bail, Context, Result};
use optistep::integrator::Method;
use optistep::plot::{Figure, Legend, Series};
use optistep::scene::{self, Scene};
use optistep::solver::SolverSettings;
use optistep::study::{self, stability, Reference};
use optistep::Simulation;
use std::io::Write;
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
    #[command(flatten)]
    overrides: Overrides,
}

pub fn parse_methods(list: &str) -> Result<Vec<Method>> {
    list.split(',')
        .map(|item| {
            let mut parts = item.trim().split(':');
            let name = parts.next().unwrap_or_default();
            let nums: Vec<f64> = parts
                .map(|p| {
                    p.parse::<f64>()
                        .with_context(|| format!("--methods: `{item}`: `{p}` is not a number"))
                })
                .collect::<Result<_>>()?;
            let (b, t, g) = match (name, nums.as_slice()) {
                (_, []) => (None, None, None),
                ("newmark", [b, g]) => (Some(*b), None, Some(*g)),
                ("family", [b, t, g]) => (Some(*b), Some(*t), Some(*g)),
                _ => bail!("--methods: `{item}`: parameters are newmark:β:γ or family:β:θ:γ"),
            };
            scene::parse_method(name, b, t, g, "--methods").map_err(|e| anyhow::anyhow!("{e}"))
        })
        .collect()
}

fn method_label(m: &Method) -> String {
    m.build().name()
}

fn builder(
    scene: &Scene,
) -> impl Fn(Method, f64, &SolverSettings) -> Result<Simulation, String> + '_ {
    move |method, dt, settings| scene.simulation_with(method, dt, settings)
}

fn csv(path: &Path, header: &str, rows: &[String]) -> Result<()> {
    let mut f = AtomicFile::create(path)?;
    writeln!(f.writer(), "{header}")?;
    for r in rows {
        writeln!(f.writer(), "{r}")?;
    }
    f.commit()
}

/// FNV-1a, for the reference cache key.
fn fnv(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

struct Setup {
    scene: Scene,
    methods: Vec<Method>,
    dts: Vec<f64>,
    t_end: f64,
    out: PathBuf,
}

impl Setup {
    /// For studies of one method: the first of `--methods` if given, else the scene's own.
    fn single_method(&self, c: &Common) -> Method {
        if c.methods.is_some() {
            self.methods[0]
        } else {
            self.scene.method
        }
    }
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
                if !(h.is_finite() && h > 0.0) {
                    bail!("--dts: must be finite and > 0 s, got {h}");
                }
                Ok(h)
            })
            .collect::<Result<_>>()?,
        None => (0..4).map(|k| scene.dt / f64::powi(2.0, k)).collect(),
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
    let key = format!(
        "{:016x}",
        fnv(&format!(
            "{:?}|{:?}|{:?}|{}|{}|{}|{}",
            s.scene.system,
            s.scene.springs,
            s.scene.gravity,
            s.t_end,
            dt_ref,
            frames,
            s.scene.solver.tolerance.min(1e-9)
        ))
    );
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
    let r = Reference::compute(&build, s.t_end, dt_ref, frames, &s.scene.solver)
        .map_err(|e| anyhow::anyhow!(e))?;
    r.save(&path, &key)
        .with_context(|| format!("cannot write {}", path.display()))?;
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
    let s = setup(
        c,
        "work-precision",
        "backward-euler,bdf2,trapezoid,implicit-midpoint,newmark",
    )?;
    let dt_min = s.dts.iter().copied().fold(f64::INFINITY, f64::min);
    let dt_ref = c.reference_dt.unwrap_or(dt_min / 8.0);
    let mut all = s.dts.clone();
    all.extend([dt_ref, 2.0 * dt_ref]);
    let frames = study::common_frames(s.t_end, &all, 10);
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
        lines.push(format!(
            "{},{},{},{},{},{},{},{},{},{},\"{}\"",
            method_label(&w.method).replace(',', ";"),
            Num(w.dt),
            Num(w.tolerance),
            w.line_search.name(),
            Num(w.errors.final_time),
            Num(w.errors.l2),
            Num(w.errors.linf),
            Num(w.seconds),
            w.newton_iterations,
            w.ls_evaluations,
            w.status.replace('"', "'")
        ));
    }
    csv(&s.out.join("work_precision.csv"), "method,dt,tolerance,line_search,error_final,error_l2,error_linf,seconds,newton_iterations,ls_evaluations,status", &lines)?;
    let series = s
        .methods
        .iter()
        .map(|m| Series {
            name: method_label(m),
            points: rows
                .iter()
                .filter(|w| w.method == *m)
                .map(|w| (w.seconds, w.errors.final_time))
                .collect(),
            lines: true,
        })
        .collect();
    Figure {
        title: format!("work-precision: {} to T = {} s", s.scene.name, s.t_end),
        x_label: "wall time of the stepping (s)".into(),
        y_label: "final-time position error (m)".into(),
        log_x: true,
        log_y: true,
        series,
        legend: Legend::UpperRight,
    }
    .save(&s.out.join("work_precision"))?;
    say!(
        "wrote {}/work_precision.{{csv,svg,png}} ({frames} frames for the l2/linf errors)",
        s.out.display()
    );
    Ok(())
}

fn order(c: &Common) -> Result<()> {
    let s = setup(
        c,
        "order",
        "backward-euler,trapezoid,implicit-midpoint,bdf2,newmark,newmark:0.3:0.6",
    )?;
    let dt_min = s.dts.iter().copied().fold(f64::INFINITY, f64::min);
    let r = reference(&s, c.reference_dt.unwrap_or(dt_min / 16.0), 1)?;
    let build = builder(&s.scene);
    let (rows, fits) = study::order(&build, &s.methods, &s.dts, &s.scene.solver, s.t_end, &r);
    let lines: Vec<String> = rows
        .iter()
        .map(|o| {
            format!(
                "{},{},{}",
                method_label(&o.method).replace(',', ";"),
                Num(o.dt),
                Num(o.error_final)
            )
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
        fit_lines.push(format!(
            "{},{},{}",
            method_label(&f.method).replace(',', ";"),
            f.theoretical,
            fitted
        ));
    }
    csv(
        &s.out.join("order_slopes.csv"),
        "method,theoretical_order,fitted_slope",
        &fit_lines,
    )?;
    let series = s
        .methods
        .iter()
        .map(|m| Series {
            name: method_label(m),
            points: rows
                .iter()
                .filter(|o| o.method == *m)
                .map(|o| (o.dt, o.error_final))
                .collect(),
            lines: true,
        })
        .collect();
    Figure {
        title: format!("convergence order: {} at T = {} s", s.scene.name, s.t_end),
        x_label: "time step h (s)".into(),
        y_label: "final-time position error (m)".into(),
        log_x: true,
        log_y: true,
        series,
        legend: Legend::LowerRight,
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
    let method = s.single_method(c);
    let steps = c.study_steps.unwrap_or(s.scene.steps.min(20));
    let build = builder(&s.scene);
    let runs = study::line_search(&build, method, s.scene.dt, steps, &s.scene.solver);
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
    let (mut per_iter, mut per_step) = (Vec::new(), Vec::new());
    let (mut by_iter, mut by_time) = (Vec::new(), Vec::new());
    for r in &runs {
        let label = format!("{} / {}", r.line_search.name(), r.hessian.name());
        let (mut its, mut evals, mut fails, mut secs) = (0, 0, 0, 0.0);
        let (mut k, mut t0) = (0usize, 0.0f64);
        let (mut pi, mut pt) = (Vec::new(), Vec::new());
        for st in &r.steps {
            its += st.newton_iterations;
            evals += st.ls_evaluations;
            fails += st.line_search_failures;
            let secs_step = st.timings.total.as_secs_f64();
            per_step.push(format!(
                "{},{},{},{},{},{},{},{}",
                r.line_search.name(),
                r.hessian.name(),
                st.step,
                st.newton_iterations,
                st.ls_evaluations,
                Num(secs_step),
                st.criterion.name(),
                st.status.name()
            ));
            for (i, h) in st.history.iter().enumerate() {
                k += 1;
                per_iter.push(format!(
                    "{},{},{},{},{},{},{},{},{}",
                    r.line_search.name(),
                    r.hessian.name(),
                    st.step,
                    i + 1,
                    Num(h.gradient_norm),
                    Num(h.step_residual),
                    Num(h.step_length),
                    Num(h.energy),
                    Num(t0 + h.elapsed)
                ));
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
        by_iter.push(Series {
            name: label.clone(),
            points: pi,
            lines: true,
        });
        by_time.push(Series {
            name: label,
            points: pt,
            lines: true,
        });
    }
    csv(&s.out.join("line_search.csv"), "line_search,hessian,step,iteration,gradient_norm,step_residual,step_length,energy,elapsed_s", &per_iter)?;
    csv(
        &s.out.join("line_search_steps.csv"),
        "line_search,hessian,step,newton_iterations,ls_evaluations,seconds,criterion,status",
        &per_step,
    )?;
    let fig = |x_label: &str, series: Vec<Series>, log_x: bool| Figure {
        title: format!("Newton residual: {} ({steps} steps)", s.scene.name),
        x_label: x_label.into(),
        y_label: "residual ‖Δx‖∞/h (m/s)".into(),
        log_x,
        log_y: true,
        series,
        legend: Legend::UpperRight,
    };
    fig(
        "Newton iteration (cumulative over the steps)",
        by_iter,
        false,
    )
    .save(&s.out.join("line_search_iterations"))?;
    fig("wall time (s, cumulative over the steps)", by_time, false)
        .save(&s.out.join("line_search_time"))?;
    say!("wrote {}/line_search.csv, line_search_steps.csv, line_search_iterations.{{svg,png}}, line_search_time.{{svg,png}}", s.out.display());
    Ok(())
}

fn tolerance(c: &Common) -> Result<()> {
    let s = setup(c, "tolerance", "backward-euler")?;
    let method = s.single_method(c);
    let t_end = c.t_end.unwrap_or(s.scene.dt * s.scene.steps.min(60) as f64);
    let tolerances: Vec<f64> = (0..9).map(|k| 10f64.powi(-k - 1)).collect();
    let caps = [1, 2, 3, 5, 8];
    let build = builder(&s.scene);
    let (rows, converged_seconds) = study::tolerance(
        &build,
        method,
        s.scene.dt,
        &s.scene.solver,
        t_end,
        &tolerances,
        &caps,
        c.repeats,
    )
    .map_err(|e| anyhow::anyhow!(e))?;
    say!("{} with {} at h = {} s to T = {t_end} s; converged run (1e-11 m/s) took {converged_seconds:.4} s", s.scene.name, method_label(&method), s.scene.dt);
    say!(
        "{:>12} {:>8} {:>12} {:>10} {:>8}  status",
        "tolerance",
        "max its",
        "error (m)",
        "seconds",
        "newton"
    );
    let mut lines = Vec::new();
    for r in &rows {
        let tol = if r.tolerance < 1e-200 {
            "never".to_string()
        } else {
            format!("{:.0e}", r.tolerance)
        };
        say!(
            "{tol:>12} {:>8} {:>12.3e} {:>10.4} {:>8}  {}",
            r.max_iterations,
            r.error_final,
            r.seconds,
            r.newton_iterations,
            r.status
        );
        lines.push(format!(
            "{},{},{},{},{},{},{},\"{}\"",
            method_label(&method).replace(',', ";"),
            Num(s.scene.dt),
            Num(r.tolerance),
            r.max_iterations,
            Num(r.error_final),
            Num(r.seconds),
            r.newton_iterations,
            r.status.replace('"', "'")
        ));
    }
    csv(
        &s.out.join("tolerance.csv"),
        "method,dt,tolerance,max_iterations,error_final,seconds,newton_iterations,status",
        &lines,
    )?;
    let n = tolerances.len();
    Figure {
        title: format!("solver error: {} ({})", s.scene.name, method_label(&method)),
        x_label: "wall time of the stepping (s)".into(),
        y_label: "distance from the converged solution (m)".into(),
        log_x: true,
        log_y: true,
        series: vec![
            Series {
                name: "tolerance 1e-1 … 1e-9 m/s".into(),
                points: rows[..n]
                    .iter()
                    .map(|r| (r.seconds, r.error_final))
                    .collect(),
                lines: true,
            },
            Series {
                name: "iteration cap 1, 2, 3, 5, 8".into(),
                points: rows[n..]
                    .iter()
                    .map(|r| (r.seconds, r.error_final))
                    .collect(),
                lines: true,
            },
        ],
        legend: Legend::UpperRight,
    }
    .save(&s.out.join("tolerance"))?;
    say!("wrote {}/tolerance.{{csv,svg,png}}", s.out.display());
    Ok(())
}

fn stability(out: &Path, methods: Option<&str>) -> Result<()> {
    let methods = parse_methods(methods.unwrap_or(
        "forward-euler,symplectic-euler,backward-euler,trapezoid,implicit-midpoint,bdf2,newmark",
    ))?;
    let out = crate::ensure_dir(out)?;
    // A generous cap: nearly inextensible chains (1e10 N/m) need ~300 iterations in one step.
    let settings = SolverSettings {
        max_iterations: 1000,
        ..Default::default()
    };
    let cases = stability::suite();
    let mut lines = Vec::new();
    let mut series: Vec<Series> = methods
        .iter()
        .map(|m| Series {
            name: method_label(m),
            points: Vec::new(),
            lines: false,
        })
        .collect();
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
    for (ci, case) in cases.iter().enumerate() {
        let lambda = stability::max_eigenvalue(case, 200);
        let h_crit = if lambda > 0.0 {
            2.0 / lambda.sqrt()
        } else {
            f64::INFINITY
        };
        for (mi, m) in methods.iter().enumerate() {
            let o = stability::run_case(case, *m, &settings);
            let outcome = match o.step {
                Some(step) => format!("{} at step {step}", o.outcome),
                None => o.outcome.to_string(),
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
            lines.push(format!(
                "\"{}\",{},{},{},{},{},{},{},{},{},\"{}\"",
                case.name,
                method_label(m).replace(',', ";"),
                Num(case.dt),
                case.steps,
                Num(h_crit),
                o.outcome,
                o.step.map_or(String::new(), |s| s.to_string()),
                Num(o.max_energy_ratio),
                o.newton_iterations,
                case.dt > h_crit,
                o.detail.replace('"', "'")
            ));
            let y = if o.max_energy_ratio.is_finite() {
                o.max_energy_ratio
            } else {
                1e30
            };
            series[mi].points.push((
                ci as f64 + 1.0 + 0.06 * (mi as f64 - methods.len() as f64 / 2.0),
                y,
            ));
        }
    }
    csv(
        &out.join("stability.csv"),
        "case,method,dt,steps,stable_dt_estimate,outcome,step,max_energy_ratio,newton_iterations,dt_above_estimate,detail",
        &lines,
    )?;
    Figure {
        title: "stability suite: largest E(t)/E(0) (blow-ups drawn at 1e30)".into(),
        x_label: format!("case (1–{}, see stability.csv)", cases.len()),
        y_label: "max E(t)/E(0)".into(),
        log_x: false,
        log_y: true,
        series,
        legend: Legend::UpperLeft,
    }
    .save(&out.join("stability"))?;
    say!("h_crit = 2/sqrt(lambda_max(M^-1 K)) at the initial state; wrote {}/stability.{{csv,svg,png}}", out.display());
    Ok(())
}
