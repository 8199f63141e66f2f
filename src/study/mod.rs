//! Studies: how integrators and solver settings trade accuracy for time.
//!
//! All studies take a *builder* — a closure that makes a fresh [`Simulation`] for a method,
//! step and solver settings — so they work on any scene. Runs cover a fixed time span
//! `[0, T]`; positions are saved at `F` evenly spaced frame times, the last at `T`.
//!
//! - [`work_precision`]: error against wall time for methods × steps (DiffEqDevTools style:
//!   three error metrics, the minimum time over repeats after a warm-up, failed runs kept as
//!   NaN);
//! - [`order`]: error against `h` over halvings, and the fitted slope next to the theoretical
//!   order;
//! - [`line_search`]: every line search and Hessian mode on the same steps, with per-iteration
//!   residuals;
//! - [`tolerance`]: distance from the fully converged solution of the *same* rule as the Newton
//!   tolerance or iteration cap varies;
//! - [`stability`]: a suite of stiff and extreme scenes.
//!
//! The reference solution ([`Reference`]) is implicit midpoint at a small step, checked by
//! halving that step; its estimated error is reported next to it.

pub mod metrics;
pub mod report;
pub mod stability;

use crate::integrator::Method;
use crate::io::Num;
use crate::solver::{
    HessianStrategy, LineSearchKind, SolverSettings, StepStats, UnconvergedPolicy,
};
use crate::{Simulation, StepError};
use metrics::Errors;
use std::fmt;
use std::path::Path;
use std::time::Instant;

/// Makes a fresh simulation of the studied scene, or says why it cannot (`E`: the builder's
/// error, e.g. [`crate::scene::SceneError`]).
/// Shared between threads where a study runs points in parallel ([`parallel_map`]).
pub type Builder<'a, E> = dyn Fn(Method, f64, &SolverSettings) -> Result<Simulation, E> + Sync + 'a;

/// `f` of every item on up to `jobs` threads (1: this thread, in order), results in item
/// order. For points whose *time* is not measured: threads share the machine's cores, so
/// timed runs go one at a time.
///
/// ```
/// let squares = optistep::study::parallel_map(&[1, 2, 3, 4], 3, |x| x * x);
/// assert_eq!(squares, vec![1, 4, 9, 16]);
/// ```
pub fn parallel_map<T: Sync, R: Send>(
    items: &[T],
    jobs: usize,
    f: impl Fn(&T) -> R + Sync,
) -> Vec<R> {
    let jobs = jobs.clamp(1, items.len().max(1));
    if jobs == 1 {
        return items.iter().map(f).collect();
    }
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut results: Vec<(usize, R)> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..jobs)
            .map(|_| {
                scope.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let Some(item) = items.get(k) else { break };
                        done.push((k, f(item)));
                    }
                    done
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| match w.join() {
                Ok(done) => done,
                Err(panic) => std::panic::resume_unwind(panic),
            })
            .collect()
    });
    results.sort_by_key(|r| r.0);
    results.into_iter().map(|r| r.1).collect()
}

/// The name of this machine, for the `host` column of study tables: run times compare only
/// between rows of one host. From `SLURMD_NODENAME` or `HOSTNAME` if set, else the kernel's
/// host name, else `unknown`.
pub fn host_name() -> String {
    ["SLURMD_NODENAME", "HOSTNAME"]
        .iter()
        .find_map(|v| std::env::var(v).ok().filter(|h| !h.trim().is_empty()))
        .or_else(|| std::fs::read_to_string("/proc/sys/kernel/hostname").ok())
        .or_else(|| std::fs::read_to_string("/etc/hostname").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "unknown".into())
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum RunStatus {
    /// Every step completed.
    Ok,
    /// The steps do not fit the time span or the frames.
    Schedule(String),
    /// The simulation could not be built (the builder's message).
    Build(String),
    /// A step failed.
    Step(StepError),
}

impl RunStatus {
    /// Whether every step completed.
    pub fn is_ok(&self) -> bool {
        matches!(self, RunStatus::Ok)
    }
}

/// A study that could not produce its baseline.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum StudyError {
    /// The reference run failed.
    #[error("reference run failed: {0}")]
    Reference(RunStatus),
    /// The fully converged run of a tolerance study failed.
    #[error("the converged run failed: {0}")]
    ConvergedRun(RunStatus),
}

impl fmt::Display for RunStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RunStatus::Ok => write!(f, "ok"),
            RunStatus::Schedule(why) | RunStatus::Build(why) => write!(f, "{why}"),
            RunStatus::Step(e) => write!(f, "{e}"),
        }
    }
}

/// What a study runs unless told otherwise: one place for the command line and the Python
/// package, so the same call gives the same table.
pub mod defaults {
    /// The rules a work–precision study compares.
    pub const WORK_PRECISION_METHODS: &str =
        "backward-euler,bdf2,trapezoid,implicit-midpoint,newmark";
    /// The rules an order study fits.
    pub const ORDER_METHODS: &str =
        "backward-euler,trapezoid,implicit-midpoint,bdf2,newmark,newmark:0.3:0.6";

    /// The steps studied: the scene's `h`, `h/2`, `h/4`, `h/8`.
    pub fn dts(dt: f64) -> Vec<f64> {
        (0..4).map(|k| dt / f64::powi(2.0, k)).collect()
    }

    /// A work–precision study's reference step: the smallest studied step over 8.
    pub fn work_precision_reference_dt(dts: &[f64]) -> f64 {
        dts.iter().copied().fold(f64::INFINITY, f64::min) / 8.0
    }

    /// An order study's reference step: the smallest studied step over 16.
    pub fn order_reference_dt(dts: &[f64]) -> f64 {
        dts.iter().copied().fold(f64::INFINITY, f64::min) / 16.0
    }

    /// The frames (at most 10) a work–precision study compares at: every studied step and the
    /// reference's `h` and `2h` divide into them.
    pub fn work_precision_frames(t_end: f64, dts: &[f64], dt_ref: f64) -> usize {
        let mut all = dts.to_vec();
        all.extend([dt_ref, 2.0 * dt_ref]);
        super::common_frames(t_end, &all, 10)
    }

    /// The Newton tolerances a tolerance study sweeps, m/s: `1e-1 … 1e-9`.
    pub fn tolerances() -> Vec<f64> {
        (0..9).map(|k| 10f64.powi(-k - 1)).collect()
    }

    /// The iteration caps a tolerance study sweeps (no tolerance: exactly this many).
    pub const ITERATION_CAPS: [usize; 5] = [1, 2, 3, 5, 8];

    /// A tolerance study's end time: the scene's first 60 steps at most.
    pub fn tolerance_t_end(dt: f64, steps: usize) -> f64 {
        dt * steps.min(60) as f64
    }
}

/// Number of steps of size `dt` in `[0, t_end]` and the step stride between `frames` saved
/// frames; fails unless `t_end/dt` is (to 1e-9) a whole multiple of `frames`.
pub fn frame_schedule(t_end: f64, dt: f64, frames: usize) -> Result<(usize, usize), String> {
    let steps_f = t_end / dt;
    let steps = steps_f.round() as usize;
    if steps == 0 || (steps_f - steps as f64).abs() > 1e-9 * steps_f.max(1.0) {
        return Err(format!(
            "h = {} s does not divide T = {} s",
            Num(dt),
            Num(t_end)
        ));
    }
    if frames == 0 || steps % frames != 0 {
        return Err(format!(
            "{steps} steps of h = {} s cannot be split into {frames} frames",
            Num(dt)
        ));
    }
    Ok((steps, steps / frames))
}

/// The largest frame count `≤ max` that every step count divides into.
pub fn common_frames(t_end: f64, dts: &[f64], max: usize) -> usize {
    (1..=max.max(1))
        .rev()
        .find(|&f| dts.iter().all(|&dt| frame_schedule(t_end, dt, f).is_ok()))
        .unwrap_or(1)
}

/// One run over `[0, T]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Run {
    /// positions at each frame time
    pub frames: Vec<Vec<f64>>,
    /// wall time of the stepping alone, s
    pub seconds: f64,
    /// Newton iterations in all
    pub newton_iterations: usize,
    /// line-search energy evaluations in all
    pub ls_evaluations: usize,
    /// steps completed
    pub steps_completed: usize,
    /// how it ended
    pub status: RunStatus,
    /// per-step statistics
    pub stats: Vec<StepStats>,
}

impl Run {
    /// Whether every step completed.
    pub fn ok(&self) -> bool {
        self.status.is_ok()
    }
}

/// Runs one simulation over `[0, t_end]` saving `frames` frames.
pub fn run<E: fmt::Display>(
    build: &Builder<E>,
    method: Method,
    dt: f64,
    settings: &SolverSettings,
    t_end: f64,
    frames: usize,
) -> Run {
    let mut out = Run {
        frames: Vec::new(),
        seconds: 0.0,
        newton_iterations: 0,
        ls_evaluations: 0,
        steps_completed: 0,
        status: RunStatus::Ok,
        stats: Vec::new(),
    };
    let (steps, every) = match frame_schedule(t_end, dt, frames) {
        Ok(s) => s,
        Err(e) => {
            out.status = RunStatus::Schedule(e);
            return out;
        }
    };
    let mut sim = match build(method, dt, settings) {
        Ok(s) => s,
        Err(e) => {
            out.status = RunStatus::Build(e.to_string());
            return out;
        }
    };
    let start = Instant::now();
    let mut frames_out = Vec::with_capacity(frames);
    for step in 1..=steps {
        match sim.step() {
            Ok(s) => {
                out.newton_iterations += s.newton_iterations;
                out.ls_evaluations += s.ls_evaluations;
                out.stats.push(s);
            }
            Err(e) => {
                out.status = RunStatus::Step(e);
                break;
            }
        }
        out.steps_completed = step;
        if step % every == 0 {
            frames_out.push(sim.system().positions.clone());
        }
    }
    out.seconds = start.elapsed().as_secs_f64();
    out.frames = frames_out;
    out
}

/// [`run`] after one warm-up, keeping the minimum wall time over `repeats` timed runs (one
/// timed run when the warm-up took longer than 2 s).
pub fn timed_run<E: fmt::Display>(
    build: &Builder<E>,
    method: Method,
    dt: f64,
    settings: &SolverSettings,
    t_end: f64,
    frames: usize,
    repeats: usize,
) -> Run {
    let warm = run(build, method, dt, settings, t_end, frames);
    if !warm.ok() {
        return warm;
    }
    let repeats = if warm.seconds > 2.0 {
        1
    } else {
        repeats.max(1)
    };
    let mut best = warm;
    let mut fastest = f64::INFINITY;
    for _ in 0..repeats {
        let r = run(build, method, dt, settings, t_end, frames);
        fastest = fastest.min(r.seconds);
        best = r;
    }
    best.seconds = fastest;
    best
}

/// A reference solution at the frame times.
#[derive(Clone, Debug, PartialEq)]
pub struct Reference {
    /// method used
    pub method: String,
    /// its step, s
    pub dt: f64,
    /// positions at each frame time
    pub frames: Vec<Vec<f64>>,
    /// largest node distance between the runs at `2 dt` and `dt`: an estimate of its error, m
    pub estimated_error: f64,
}

impl Reference {
    /// Implicit midpoint at `dt` (checked against `2 dt`) with a tight tolerance.
    pub fn compute<E: fmt::Display>(
        build: &Builder<E>,
        t_end: f64,
        dt: f64,
        frames: usize,
        settings: &SolverSettings,
    ) -> Result<Self, StudyError> {
        Self::compute_with_jobs(build, t_end, dt, frames, settings, 1)
    }

    /// [`Reference::compute`], the runs at `dt` and `2 dt` side by side when `jobs > 1` (the
    /// same numbers: nothing here is timed).
    pub fn compute_with_jobs<E: fmt::Display>(
        build: &Builder<E>,
        t_end: f64,
        dt: f64,
        frames: usize,
        settings: &SolverSettings,
        jobs: usize,
    ) -> Result<Self, StudyError> {
        let tight = SolverSettings {
            tolerance: settings.tolerance.min(1e-9),
            ..settings.clone()
        };
        let method = Method::ImplicitMidpoint;
        let runs = parallel_map(&[dt, 2.0 * dt], jobs, |&h| {
            run(build, method, h, &tight, t_end, frames)
        });
        let [fine, coarse]: [Run; 2] = runs
            .try_into()
            .unwrap_or_else(|_| unreachable!("two steps, two runs"));
        if !fine.ok() {
            return Err(StudyError::Reference(fine.status));
        }
        let estimated_error = if coarse.ok() {
            Errors::between(&coarse.frames, &fine.frames).linf
        } else {
            f64::NAN
        };
        Ok(Self {
            method: method.name().into(),
            dt,
            frames: fine.frames,
            estimated_error,
        })
    }

    /// The key of a reference for a scene (its [`crate::scene::Scene::fingerprint`] or any
    /// other hash of what decides the trajectory), the time span, step, frames and tolerance.
    pub fn key(
        scene_fingerprint: u64,
        t_end: f64,
        dt: f64,
        frames: usize,
        tolerance: f64,
    ) -> String {
        format!("{scene_fingerprint:016x}-{t_end:e}-{dt:e}-{frames}-{tolerance:e}")
    }

    /// Writes the reference with a key line, so a later study can tell whether it still fits.
    pub fn save(&self, path: &Path, key: &str) -> std::io::Result<()> {
        use std::io::Write;
        let mut w = crate::io::OutputFile::create(path)?;
        writeln!(w, "# key={key}")?;
        writeln!(
            w,
            "# method={} dt={:e} estimated_error={:e}",
            self.method, self.dt, self.estimated_error
        )?;
        for f in &self.frames {
            let row: Vec<String> = f.iter().map(|v| format!("{v:e}")).collect();
            writeln!(w, "{}", row.join(","))?;
        }
        w.commit()
    }

    /// Loads a reference saved with the same key; `None` if absent, stale or unreadable.
    pub fn load(path: &Path, key: &str) -> Option<Self> {
        let text = std::fs::read_to_string(path).ok()?;
        let mut lines = text.lines();
        if lines.next()? != format!("# key={key}") {
            return None;
        }
        let meta = lines.next()?.strip_prefix("# ")?;
        let mut method = String::new();
        let (mut dt, mut estimated_error) = (f64::NAN, f64::NAN);
        for kv in meta.split_whitespace() {
            match kv.split_once('=')? {
                ("method", v) => method = v.into(),
                ("dt", v) => dt = v.parse().ok()?,
                ("estimated_error", v) => estimated_error = v.parse().ok()?,
                _ => {}
            }
        }
        let frames = lines
            .map(|l| {
                l.split(',')
                    .map(|v| v.parse::<f64>().ok())
                    .collect::<Option<Vec<f64>>>()
            })
            .collect::<Option<Vec<_>>>()?;
        Some(Self {
            method,
            dt,
            frames,
            estimated_error,
        })
    }
}

/// One row of the work–precision table.
#[derive(Clone, Debug, PartialEq)]
pub struct WorkPrecisionRow {
    /// method
    pub method: Method,
    /// step, s
    pub dt: f64,
    /// Newton tolerance, m/s
    pub tolerance: f64,
    /// line search
    pub line_search: LineSearchKind,
    /// errors against the reference (NaN for failed runs)
    pub errors: Errors,
    /// minimum stepping wall time, s
    pub seconds: f64,
    /// Newton iterations of one run
    pub newton_iterations: usize,
    /// line-search evaluations of one run
    pub ls_evaluations: usize,
    /// how the run ended
    pub status: RunStatus,
}

/// Every method × step against `reference`.
#[allow(clippy::too_many_arguments)]
pub fn work_precision<E: fmt::Display>(
    build: &Builder<E>,
    methods: &[Method],
    dts: &[f64],
    settings: &SolverSettings,
    t_end: f64,
    frames: usize,
    reference: &Reference,
    repeats: usize,
) -> Vec<WorkPrecisionRow> {
    let mut rows = Vec::new();
    for &method in methods {
        for &dt in dts {
            let r = timed_run(build, method, dt, settings, t_end, frames, repeats);
            let errors = if r.ok() {
                Errors::between(&r.frames, &reference.frames)
            } else {
                Errors::FAILED
            };
            rows.push(WorkPrecisionRow {
                method,
                dt,
                tolerance: settings.tolerance,
                line_search: settings.line_search,
                errors,
                seconds: if r.ok() { r.seconds } else { f64::NAN },
                newton_iterations: r.newton_iterations,
                ls_evaluations: r.ls_evaluations,
                status: r.status,
            });
        }
    }
    rows
}

/// One point of an order study.
#[derive(Clone, Debug, PartialEq)]
pub struct OrderRow {
    /// method
    pub method: Method,
    /// step, s
    pub dt: f64,
    /// final-time error, m (NaN if the run failed)
    pub error_final: f64,
}

/// Fitted against theoretical order.
#[derive(Clone, Debug, PartialEq)]
pub struct OrderFit {
    /// method
    pub method: Method,
    /// theoretical order
    pub theoretical: u32,
    /// least-squares slope of log error against log h, if at least two runs succeeded
    pub fitted: Option<f64>,
}

/// Final-time error against `h` for each method, and the fitted slopes.
pub fn order<E: fmt::Display>(
    build: &Builder<E>,
    methods: &[Method],
    dts: &[f64],
    settings: &SolverSettings,
    t_end: f64,
    reference: &Reference,
) -> (Vec<OrderRow>, Vec<OrderFit>) {
    let mut rows = Vec::new();
    let mut fits = Vec::new();
    for &method in methods {
        let errors: Vec<f64> = dts
            .iter()
            .map(|&dt| {
                let r = run(build, method, dt, settings, t_end, 1);
                let e = if r.ok() {
                    Errors::between(&r.frames, &reference.frames[reference.frames.len() - 1..])
                        .final_time
                } else {
                    f64::NAN
                };
                rows.push(OrderRow {
                    method,
                    dt,
                    error_final: e,
                });
                e
            })
            .collect();
        fits.push(OrderFit {
            method,
            theoretical: method.build().order(),
            fitted: metrics::fitted_slope(dts, &errors),
        });
    }
    (rows, fits)
}

/// One line-search variant on the studied steps.
#[derive(Clone, Debug, PartialEq)]
pub struct LineSearchRun {
    /// method
    pub method: Method,
    /// line search
    pub line_search: LineSearchKind,
    /// Hessian strategy
    pub hessian: HessianStrategy,
    /// per-step statistics, with per-iteration history
    pub steps: Vec<StepStats>,
    /// how the run ended
    pub status: RunStatus,
}

/// Every line search × Hessian strategy given, for `steps` steps of `method` at `dt` (each
/// strategy alone: [`SolverSettings::fallback`] off). The settings only `adaptive` (and its
/// robust-armijo tail) acts on — [`SolverSettings::trust_region_after`],
/// [`SolverSettings::nonmonotone`] and `modification = "project"`
/// ([`SolverSettings::with_strategy`]) — apply to the rows where they can act and are dropped
/// from the others (the default in their place), which would otherwise be errors.
pub fn line_search<E: fmt::Display>(
    build: &Builder<E>,
    method: Method,
    dt: f64,
    steps: usize,
    settings: &SolverSettings,
    line_searches: &[LineSearchKind],
    hessians: &[HessianStrategy],
) -> Vec<LineSearchRun> {
    let mut out = Vec::new();
    for &hessian in hessians {
        for &ls in line_searches {
            let s = row_settings(settings, ls, hessian);
            let r = run(build, method, dt, &s, dt * steps as f64, 1);
            out.push(LineSearchRun {
                method,
                line_search: ls,
                hessian,
                steps: r.stats,
                status: r.status,
            });
        }
    }
    out
}

/// The settings of the line-search study's row `ls × hessian`: `settings` with that search
/// and strategy, the history recorded, no fallback, and the settings only `adaptive` acts on
/// kept where they act — `trust_region_after` and `modification = "project"` with `adaptive`,
/// `nonmonotone` where a trust region can hand a step back to `robust-armijo` — and dropped
/// elsewhere (the default in their place).
fn row_settings(
    settings: &SolverSettings,
    ls: LineSearchKind,
    hessian: HessianStrategy,
) -> SolverSettings {
    let adaptive = hessian == HessianStrategy::Adaptive;
    let s = SolverSettings {
        line_search: ls,
        record_history: true,
        // Each row is one strategy's work: no second attempt with another.
        fallback: None,
        trust_region_after: settings.trust_region_after.filter(|_| adaptive),
        ..settings.with_strategy(hessian)
    };
    SolverSettings {
        nonmonotone: match s.nonmonotone_inert() {
            None => s.nonmonotone,
            Some(_) => 0.0,
        },
        ..s
    }
}

/// One point of a tolerance study.
#[derive(Clone, Debug, PartialEq)]
pub struct ToleranceRow {
    /// Newton tolerance, m/s (`None`: never met, the iteration cap decides)
    pub tolerance: Option<f64>,
    /// iteration cap
    pub max_iterations: usize,
    /// final-time distance from the converged solution of the same rule, m
    pub error_final: f64,
    /// minimum stepping wall time, s
    pub seconds: f64,
    /// Newton iterations in all
    pub newton_iterations: usize,
    /// how the run ended
    pub status: RunStatus,
}

/// Solver error against time for one rule: each tolerance (with the settings' cap) and each
/// iteration cap (with a tolerance that never fires), unconverged steps accepted, against the
/// same rule converged to `1e-11` m/s.
#[allow(clippy::too_many_arguments)]
pub fn tolerance<E: fmt::Display>(
    build: &Builder<E>,
    method: Method,
    dt: f64,
    settings: &SolverSettings,
    t_end: f64,
    tolerances: &[f64],
    caps: &[usize],
    repeats: usize,
) -> Result<(Vec<ToleranceRow>, f64), StudyError> {
    let converged = SolverSettings {
        tolerance: 1e-11,
        max_iterations: settings.max_iterations.max(200),
        ..settings.clone()
    };
    let reference = run(build, method, dt, &converged, t_end, 1);
    if !reference.ok() {
        return Err(StudyError::ConvergedRun(reference.status));
    }
    let mut rows = Vec::new();
    let cases = tolerances
        .iter()
        .map(|&t| (Some(t), settings.max_iterations))
        .chain(caps.iter().map(|&c| (None, c)));
    for (tol, cap) in cases {
        let s = SolverSettings {
            // Without a tolerance the cap decides: the smallest positive step criterion.
            tolerance: tol.unwrap_or(f64::MIN_POSITIVE),
            gradient_tolerance: 0.0,
            max_iterations: cap,
            on_unconverged: UnconvergedPolicy::Accept,
            ..settings.clone()
        };
        let r = timed_run(build, method, dt, &s, t_end, 1, repeats);
        let e = if r.ok() {
            Errors::between(&r.frames, &reference.frames).final_time
        } else {
            f64::NAN
        };
        rows.push(ToleranceRow {
            tolerance: tol,
            max_iterations: cap,
            error_final: e,
            seconds: if r.ok() { r.seconds } else { f64::NAN },
            newton_iterations: r.newton_iterations,
            status: r.status,
        });
    }
    Ok((rows, reference.seconds))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::Modification;

    #[test]
    fn frame_schedules() {
        assert_eq!(frame_schedule(1.0, 0.01, 10), Ok((100, 10)));
        assert!(frame_schedule(1.0, 0.03, 10).is_err());
        assert!(frame_schedule(1.0, 0.01, 7).is_err());
        assert_eq!(common_frames(1.0, &[0.01, 0.005, 0.0025], 10), 10);
        assert_eq!(common_frames(0.3, &[0.1, 0.05], 10), 3);
    }

    /// A row keeps `trust_region_after`, `nonmonotone` and `modification = "project"` exactly
    /// where they act, and every row's settings pass the check the simulation makes.
    #[test]
    fn study_rows_keep_adaptive_settings_where_they_act() {
        let settings = SolverSettings {
            trust_region_after: Some(6),
            nonmonotone: 0.85,
            modification: Modification::Project,
            ..Default::default()
        };
        for &ls in &LineSearchKind::ALL {
            for &hessian in &HessianStrategy::ALL {
                let s = row_settings(&settings, ls, hessian);
                assert!(s.validate().is_ok(), "{ls:?} × {hessian:?}");
                let adaptive = hessian == HessianStrategy::Adaptive;
                assert_eq!(s.trust_region_after, adaptive.then_some(6));
                let want = if adaptive {
                    Modification::Project
                } else {
                    Modification::default()
                };
                assert_eq!(s.modification, want);
                let tail = adaptive && ls == LineSearchKind::RobustArmijo;
                // Copied or zeroed, never computed: the bits say which.
                let want: f64 = if tail { 0.85 } else { 0.0 };
                assert_eq!(s.nonmonotone.to_bits(), want.to_bits());
                assert!(s.record_history && s.fallback.is_none());
            }
        }
        // No hand-over, no tail to act in.
        let off = SolverSettings {
            trust_region_after: Some(0),
            ..settings
        };
        let s = row_settings(
            &off,
            LineSearchKind::RobustArmijo,
            HessianStrategy::Adaptive,
        );
        assert_eq!(s.trust_region_after, Some(0));
        assert_eq!(s.nonmonotone.to_bits(), 0.0f64.to_bits());
        assert!(s.validate().is_ok());
    }
}
