//! `optistep study …`: the studies of `optistep::study` as commands writing CSV, SVG and PNG.

use crate::output::Num;
use crate::Overrides;
use anyhow::{bail, Context, Result};
use optistep::integrator::Method;
use optistep::io::write_csv;
use optistep::plot::{Figure, Legend, Panels, Series};
use optistep::scene::{Scene, SceneError};
use optistep::solver::{HessianStrategy, LineSearchKind, SolverSettings};
use optistep::study::{self, stability, Reference};
use optistep::Simulation;
use std::path::{Path, PathBuf};

use crate::shard::{self, Manifest, Shard, Table};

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
        /// run only shard i of n (1 <= i <= n) and write a partial table for `study merge`
        #[arg(long)]
        shard: Option<String>,
        /// cases run side by side (nothing in this study is timed)
        #[arg(long, default_value_t = 1)]
        jobs: usize,
    },
    /// Combine the partial tables of a sharded study (`--shard i/n`) into its CSV and figure.
    Merge {
        /// folders holding the shards' `*.shard-i-of-n.csv` files (or the files themselves)
        #[arg(required = true)]
        shards: Vec<PathBuf>,
        /// output directory (default: the first folder)
        #[arg(long)]
        out: Option<PathBuf>,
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
    /// run only shard i of n (1 <= i <= n) of `work-precision` or `order` and write a partial
    /// table for `study merge`
    #[arg(long)]
    shard: Option<String>,
    /// folder of reference solutions shared by shards and studies, keyed by what decides them
    /// (default: the output folder)
    #[arg(long = "reference-cache")]
    reference_cache: Option<PathBuf>,
    /// threads for what is not timed: the reference's two runs, and the points of `order`;
    /// the timed runs of `work-precision` always go one at a time
    #[arg(long, default_value_t = 1)]
    jobs: usize,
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

use optistep::study::report::{self, method_label};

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
    /// `--methods` as given (or the default): each item reads back with `Method::parse_spec`
    method_specs: String,
    dts: Vec<f64>,
    t_end: f64,
    out: PathBuf,
    shard: Option<Shard>,
    reference_cache: Option<PathBuf>,
    jobs: usize,
}

impl Setup {
    /// Every method × step, methods outermost: the points of a sweep, in the one-machine order.
    fn points(&self) -> Vec<(Method, f64)> {
        self.methods
            .iter()
            .flat_map(|&m| self.dts.iter().map(move |&h| (m, h)))
            .collect()
    }

    /// The manifest of a sweep of this setup: its key hashes the scene's fingerprint, the
    /// methods, steps and end time, and `settings` (what else decides the study's numbers);
    /// its meta holds the scene's name, the end time, the methods as given, and `meta`.
    fn manifest<const N: usize>(
        &self,
        study: &str,
        settings: &str,
        points: usize,
        meta: [(&str, String); N],
    ) -> Manifest {
        let key = format!(
            "{study} {:016x} {:?} {:?} {:e} {settings}",
            self.scene.fingerprint(),
            self.methods,
            self.dts,
            self.t_end
        );
        let common = [
            ("scene", self.scene.name.clone()),
            ("t_end", Num(self.t_end).to_string()),
            ("methods", self.method_specs.clone()),
        ];
        Manifest {
            study: study.into(),
            stem: study.replace('-', "_"),
            key: study_key(&key),
            points,
            meta: common
                .into_iter()
                .chain(meta)
                .map(|(k, v)| (k.to_string(), v))
                .collect(),
        }
    }
}

fn setup(c: &Common, kind: &str, default_methods: &str) -> Result<Setup> {
    let scene = crate::load_scene(&c.scene, &c.overrides)?;
    let method_specs = c.methods.as_deref().unwrap_or(default_methods).to_string();
    let methods = parse_methods(&method_specs)?;
    let shard = c.shard.as_deref().map(Shard::parse).transpose()?;
    if c.jobs == 0 {
        bail!("--jobs: must be >= 1, got 0");
    }
    if c.repeats == 0 {
        bail!("--repeats: must be >= 1, got 0");
    }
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
    for (k, h) in dts.iter().enumerate() {
        if dts[..k].contains(h) {
            bail!("--dts: h = {} s appears twice", Num(*h));
        }
    }
    let t_end = c.t_end.unwrap_or(scene.dt * scene.steps as f64);
    if !(t_end.is_finite() && t_end > 0.0) {
        bail!("--t-end: must be finite and > 0 s, got {}", Num(t_end));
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
        method_specs,
        dts,
        t_end,
        out,
        shard,
        reference_cache: c.reference_cache.clone(),
        jobs: c.jobs,
    })
}

fn reference(s: &Setup, dt_ref: f64, frames: usize) -> Result<Reference> {
    let tolerance = s.scene.solver.tolerance.min(1e-9);
    let key = Reference::key(s.scene.fingerprint(), s.t_end, dt_ref, frames, tolerance);
    let path = match &s.reference_cache {
        Some(dir) => crate::ensure_dir(dir)?.join(format!(
            "reference-{:016x}.csv",
            optistep::io::fnv1a(key.as_bytes())
        )),
        None => s.out.join("reference.csv"),
    };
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
    let r = Reference::compute_with_jobs(&build, s.t_end, dt_ref, frames, &s.scene.solver, s.jobs)?;
    // Shards sharing a cache may finish together: the first to finish writes it (atomically);
    // the others find it there, computed from the same key, and leave it.
    if Reference::load(&path, &key).is_none() {
        r.save(&path, &key)?;
    }
    say!(
        "reference: estimated error {:.2e} m (distance between h and 2h)",
        r.estimated_error
    );
    Ok(r)
}

/// The points `0..points` this process runs: all of them, or its shard's.
fn mine(points: usize, shard: Option<Shard>) -> Vec<usize> {
    (0..points)
        .filter(|&k| shard.map_or(true, |s| s.takes(k)))
        .collect()
}

/// A study key: a hash of everything that decides its points and results, and of the program.
fn study_key(parts: &str) -> String {
    format!(
        "{:016x}",
        optistep::io::fnv1a(format!("{} {parts}", env!("CARGO_PKG_VERSION")).as_bytes())
    )
}

/// The table of a whole study goes to `finish`; a shard's rows to its partial table.
fn emit(
    out: &Path,
    manifest: &Manifest,
    shard: Option<Shard>,
    table: Table,
    runs: &[usize],
    finish: fn(&Path, &Manifest, &Table) -> Result<()>,
) -> Result<()> {
    match shard {
        None => finish(out, manifest, &table),
        Some(sh) => {
            let path = shard::write_partial(out, manifest, sh, &table, runs)?;
            say!(
                "shard {}/{}: {} of the study's {} points; wrote {} — when every shard is done: optistep study merge {}",
                sh.index + 1,
                sh.count,
                runs.len(),
                manifest.points,
                path.display(),
                out.display()
            );
            Ok(())
        }
    }
}

fn no_shards(c: &Common, study: &str, why: &str) -> Result<()> {
    if c.shard.is_some() {
        bail!("--shard: {study} {why}; run it on one machine");
    }
    if c.jobs > 1 {
        bail!("--jobs: {study} {why}, so its runs go one at a time");
    }
    Ok(())
}

pub fn run(study: Study) -> Result<()> {
    match study {
        Study::WorkPrecision(c) => work_precision(&c),
        Study::Order(c) => order(&c),
        Study::LineSearch(c) => line_search(&c),
        Study::Tolerance(c) => tolerance(&c),
        Study::Stability {
            out,
            methods,
            shard,
            jobs,
        } => stability(&out, methods.as_deref(), shard.as_deref(), jobs),
        Study::Merge { shards, out } => merge(&shards, out),
    }
}

fn work_precision(c: &Common) -> Result<()> {
    let s = setup(c, "work-precision", study::defaults::WORK_PRECISION_METHODS)?;
    let dt_ref = c
        .reference_dt
        .unwrap_or_else(|| study::defaults::work_precision_reference_dt(&s.dts));
    let frames = study::defaults::work_precision_frames(s.t_end, &s.dts, dt_ref);
    let points = s.points();
    let runs = mine(points.len(), s.shard);
    if s.jobs > 1 {
        say!("--jobs {}: the reference runs in parallel; the timed runs go one at a time, so their times compare", s.jobs);
    }
    let r = reference(&s, dt_ref, frames)?;
    let build = builder(&s.scene);
    let host = study::host_name();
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
    let mut rows = Vec::new();
    for &k in &runs {
        let (m, dt) = points[k];
        for w in study::work_precision(
            &build,
            &[m],
            &[dt],
            &s.scene.solver,
            s.t_end,
            frames,
            &r,
            c.repeats,
        ) {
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
            rows.push(w);
        }
    }
    let table = report::work_precision_table(&rows, &host);
    let manifest = s.manifest(
        "work-precision",
        &format!("{frames} {dt_ref:e} {}", c.repeats),
        points.len(),
        [("frames", frames.to_string())],
    );
    emit(
        &s.out,
        &manifest,
        s.shard,
        table,
        &runs,
        finish_work_precision,
    )
}

/// `work_precision.{csv,svg,png}` from the whole table.
fn finish_work_precision(out: &Path, m: &Manifest, table: &Table) -> Result<()> {
    report::work_precision_outputs(out, table, m.get("scene")?, m.get("t_end")?)?;
    say!(
        "wrote {}/work_precision.{{csv,svg,png}} ({} frames for the l2/linf errors)",
        out.display(),
        m.get("frames")?
    );
    let hosts = table.distinct("host")?;
    if hosts.len() > 1 {
        say!(
            "the rows come from {} hosts ({}): compare run times only within one host",
            hosts.len(),
            hosts.join(", ")
        );
    }
    Ok(())
}

fn order(c: &Common) -> Result<()> {
    let s = setup(c, "order", study::defaults::ORDER_METHODS)?;
    if s.dts.len() < 2 {
        bail!(
            "--dts: an order study fits a slope through at least two steps h, got {}",
            s.dts.len()
        );
    }
    let dt_ref = c
        .reference_dt
        .unwrap_or_else(|| study::defaults::order_reference_dt(&s.dts));
    let r = reference(&s, dt_ref, 1)?;
    let build = builder(&s.scene);
    let points = s.points();
    let runs = mine(points.len(), s.shard);
    // Errors only, no times: the points may run side by side.
    let rows = study::parallel_map(&runs, s.jobs, |&k| {
        let (m, dt) = points[k];
        study::order(&build, &[m], &[dt], &s.scene.solver, s.t_end, &r).0
    });
    let rows: Vec<_> = rows.into_iter().flatten().collect();
    let table = report::order_table(&rows, &study::host_name());
    let manifest = s.manifest(
        "order",
        &format!("{dt_ref:e}"),
        points.len(),
        [("reference_error", Num(r.estimated_error).to_string())],
    );
    emit(&s.out, &manifest, s.shard, table, &runs, finish_order)
}

/// `order.csv`, the fitted slopes (`order_slopes.csv`) and the figure from the whole table.
fn finish_order(out: &Path, m: &Manifest, table: &Table) -> Result<()> {
    let methods = parse_methods(m.get("methods")?)?;
    let fits = report::order_outputs(out, table, &methods, m.get("scene")?, m.get("t_end")?)?;
    say!("{:<28} {:>11} {:>8}", "method", "theoretical", "fitted");
    for f in &fits {
        let fitted = f.fitted.map_or("NaN".to_string(), |v| format!("{v:.3}"));
        say!("{:<28} {:>11} {:>8}", f.method, f.theoretical, fitted);
    }
    say!(
        "reference error estimate {:.2e} m; wrote {}/order.{{csv,svg,png}} and order_slopes.csv",
        m.get("reference_error")?.parse::<f64>().unwrap_or(f64::NAN),
        out.display()
    );
    Ok(())
}

fn line_search(c: &Common) -> Result<()> {
    no_shards(
        c,
        "line-search",
        "compares the run times of its variants with each other",
    )?;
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
    if steps == 0 {
        bail!("--study-steps: must be > 0, got 0");
    }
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
                            h.factorizations.to_string(),
                            Num(h.shift).to_string(),
                            Num(h.step_bound).to_string(),
                            h.inner_iterations.to_string(),
                            h.trust_region_exit().to_string(),
                            Num(h.trust_region_radius()).to_string(),
                            h.newton_estimate
                                .map_or(String::new(), |e| Num(e).to_string()),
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
    csv(&s.out.join("line_search.csv"), "method,line_search,hessian,step,iteration,gradient_norm,step_residual,step_length,energy,elapsed_s,factorizations,shift,step_bound,inner_iterations,trust_region_exit,radius,newton_estimate", &per_iter)?;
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
    no_shards(
        c,
        "tolerance",
        "compares each run's time with the converged run's",
    )?;
    if c.reference_cache.is_some() {
        bail!(
            "--reference-cache: tolerance measures against its own converged run, not a reference"
        );
    }
    let s = setup(c, "tolerance", "backward-euler")?;
    let methods = if c.methods.is_some() {
        s.methods.clone()
    } else {
        vec![s.scene.method]
    };
    let t_end = c
        .t_end
        .unwrap_or_else(|| study::defaults::tolerance_t_end(s.scene.dt, s.scene.steps));
    let tolerances = study::defaults::tolerances();
    let caps = study::defaults::ITERATION_CAPS;
    let build = builder(&s.scene);
    let mut all = Vec::new();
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
        for r in rows {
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
            all.push((method, r));
        }
    }
    let table = report::tolerance_table(&all, s.scene.dt);
    report::tolerance_outputs(&s.out, &table, &s.scene.name)?;
    say!("wrote {}/tolerance.{{csv,svg,png}}", s.out.display());
    Ok(())
}

/// The columns of `stability.csv`.
const STABILITY_COLUMNS: &str = "case,method,dt,steps,stable_dt_estimate,outcome,step,max_energy_ratio,newton_iterations,dt_above_estimate,detail,host";

fn stability(out: &Path, methods: Option<&str>, shard: Option<&str>, jobs: usize) -> Result<()> {
    let specs = methods.unwrap_or(
        "forward-euler,symplectic-euler,backward-euler,trapezoid,implicit-midpoint,bdf2,newmark",
    );
    let methods = parse_methods(specs)?;
    let shard = shard.map(Shard::parse).transpose()?;
    if jobs == 0 {
        bail!("--jobs: must be >= 1, got 0");
    }
    let out = crate::ensure_dir(out)?;
    // A generous cap: nearly inextensible chains (1e10 N/m) need ~300 iterations in one step.
    let settings = SolverSettings {
        max_iterations: 1000,
        ..Default::default()
    };
    let cases = stability::suite()?;
    let points: Vec<(usize, Method)> = (0..cases.len())
        .flat_map(|c| methods.iter().map(move |&m| (c, m)))
        .collect();
    let runs = mine(points.len(), shard);
    // Verdicts, energies and iteration counts, no times: the points may run side by side.
    // The largest stable explicit step, once per case (every method's row shows it).
    let h_crit: Vec<f64> = study::parallel_map(&cases, jobs, |case| {
        let lambda = stability::max_eigenvalue(case, 200);
        if lambda > 0.0 {
            2.0 / lambda.sqrt()
        } else {
            f64::INFINITY
        }
    });
    let results = study::parallel_map(&runs, jobs, |&k| {
        let (c, m) = points[k];
        (h_crit[c], stability::run_case(&cases[c], m, &settings))
    });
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
    let host = study::host_name();
    let mut table = Table::new(STABILITY_COLUMNS);
    for (&k, (h_crit, o)) in runs.iter().zip(&results) {
        let (c, m) = points[k];
        let case = &cases[c];
        let outcome = match o.step {
            Some(step) => format!("{} at step {step}", o.verdict),
            None => o.verdict.to_string(),
        };
        say!(
            "{:<22} {:>9.1e} {:>11.3e} {:<18} {:<28} {:>12.4e} {:>8}",
            case.name,
            case.dt,
            h_crit,
            method_label(&m),
            outcome,
            o.max_energy_ratio,
            o.newton_iterations
        );
        table.rows.push(vec![
            case.name.clone(),
            method_label(&m),
            Num(case.dt).to_string(),
            case.steps.to_string(),
            Num(*h_crit).to_string(),
            o.verdict.name().to_string(),
            o.step.map_or(String::new(), |s| s.to_string()),
            Num(o.max_energy_ratio).to_string(),
            o.newton_iterations.to_string(),
            (case.dt > *h_crit).to_string(),
            o.detail.clone(),
            host.clone(),
        ]);
    }
    let manifest = Manifest {
        study: "stability".into(),
        stem: "stability".into(),
        key: study_key(&format!(
            "stability {:?} {} {:?}",
            methods,
            cases.len(),
            settings
        )),
        points: points.len(),
        meta: [("methods".to_string(), specs.to_string())].into(),
    };
    emit(&out, &manifest, shard, table, &runs, finish_stability)
}

/// `stability.{csv,svg,png}` from the whole table: a cell per case and method.
fn finish_stability(out: &Path, m: &Manifest, table: &Table) -> Result<()> {
    report::stability_outputs(out, table, &parse_methods(m.get("methods")?)?)?;
    say!("h_crit = 2/sqrt(lambda_max(M^-1 K)) at the initial state; wrote {}/stability.{{csv,svg,png}}", out.display());
    Ok(())
}

/// `study merge`: the shards' partial tables, checked and combined, through the same
/// finishing code as a one-machine run.
fn merge(shards: &[PathBuf], out: Option<PathBuf>) -> Result<()> {
    let (manifest, table) = shard::merge(shards)?;
    let first = &shards[0];
    let default = if first.is_file() {
        first.parent().map_or(PathBuf::from("."), Path::to_path_buf)
    } else {
        first.clone()
    };
    let out = crate::ensure_dir(&out.unwrap_or(default))?;
    let hosts = table.distinct("host")?;
    say!(
        "merged {} points of a {} study from {} host{} ({})",
        manifest.points,
        manifest.study,
        hosts.len(),
        if hosts.len() == 1 { "" } else { "s" },
        hosts.join(", ")
    );
    match manifest.study.as_str() {
        "work-precision" => finish_work_precision(&out, &manifest, &table),
        "order" => finish_order(&out, &manifest, &table),
        "stability" => finish_stability(&out, &manifest, &table),
        other => bail!("merge: `{other}` is not a study that shards"),
    }
}
