//! `optistep`: run scenes, check derivatives, study integrators and solvers.

/// `println!` that returns an error instead of panicking when stdout is closed (`| head`).
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout(), $($arg)*)?;
    }};
}

mod bench;
mod check;
mod output;
mod render;
mod run;
mod shard;
mod study;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use optistep::scene::{self, Scene};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "optistep",
    version,
    about = "Implicit time integration as minimisation of an incremental potential"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Overrides of scene settings, shared by the commands that load a scene: every `[integrator]`
/// and `[solver]` key, and the cloth's resolution. Each is validated by the same code as the
/// scene file's key, and an error names the flag.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct Overrides {
    /// integration method (forward-euler, symplectic-euler, backward-euler, trapezoid,
    /// implicit-midpoint, bdf2, newmark, family)
    #[arg(long)]
    pub method: Option<String>,
    /// time step h, s
    #[arg(long, allow_negative_numbers = true)]
    pub dt: Option<f64>,
    /// number of steps
    #[arg(long, allow_negative_numbers = true)]
    pub steps: Option<i64>,
    /// β of newmark (0 < β ≤ ½) or family ([0, 1])
    #[arg(long, allow_negative_numbers = true)]
    pub beta: Option<f64>,
    /// θ of family ([0, 1])
    #[arg(long, allow_negative_numbers = true)]
    pub theta: Option<f64>,
    /// γ of newmark (½ ≤ γ ≤ 1) or family ([0, 1])
    #[arg(long, allow_negative_numbers = true)]
    pub gamma: Option<f64>,
    /// line search (none, backtracking, robust-armijo, more-thuente, hager-zhang)
    #[arg(long = "line-search")]
    pub line_search: Option<String>,
    /// Newton tolerance on ‖Δx‖∞/h, m/s
    #[arg(long, allow_negative_numbers = true)]
    pub tolerance: Option<f64>,
    /// relative gradient tolerance ‖∇g‖∞ ≤ t·‖∇g(y₀)‖∞
    #[arg(long = "gradient-tolerance", allow_negative_numbers = true)]
    pub gradient_tolerance: Option<f64>,
    /// Newton iteration cap per step
    #[arg(long = "max-iterations", allow_negative_numbers = true)]
    pub max_iterations: Option<i64>,
    /// Hessian strategy (adaptive, projected, exact, levenberg-marquardt, trust-region, progressive)
    #[arg(long)]
    pub hessian: Option<String>,
    /// what to do with an unconverged step (error, accept, fallback-then-accept)
    #[arg(long = "on-unconverged")]
    pub on_unconverged: Option<String>,
    /// cap on the first trial displacement of a line search, m
    #[arg(long = "max-step", allow_negative_numbers = true)]
    pub max_step: Option<f64>,
    /// Newton's starting point (predictor, predictor-with-gravity, previous)
    #[arg(long = "initial-guess")]
    pub initial_guess: Option<String>,
    /// factorisation, solve and Hessian-assembly threads (0 = all cores, the default; 1 =
    /// sequential; the work is split in two, so more than 2 add nothing; results do not change)
    #[arg(long, allow_negative_numbers = true)]
    pub threads: Option<i64>,
    /// trust-region: inner iterations with a reused factor before refactorising
    #[arg(long = "refactor-after", allow_negative_numbers = true)]
    pub refactor_after: Option<i64>,
    /// trust-region: the smallest forcing term of the inner solves, in (0, 0.1]
    #[arg(long = "inner-tolerance", allow_negative_numbers = true)]
    pub inner_tolerance: Option<f64>,
    /// element Hessian filter where a PSD one is needed (clamp, absolute)
    #[arg(long)]
    pub filter: Option<String>,
    /// L-BFGS warm-start iterations before Newton (0: none)
    #[arg(long = "warm-start", allow_negative_numbers = true)]
    pub warm_start: Option<i64>,
    /// chord steps reusing the factor of a full Newton step (0: none)
    #[arg(long = "reuse-factor", allow_negative_numbers = true)]
    pub reuse_factor: Option<i64>,
    /// adaptive: trust-region directions after this many iterations in a step (0: never)
    #[arg(long = "trust-region-after", allow_negative_numbers = true)]
    pub trust_region_after: Option<i64>,
    /// adaptive: weight in [0, 1] of the non-monotone Armijo average after a stalled trust
    /// region's hand-back (0: monotone)
    #[arg(long, allow_negative_numbers = true)]
    pub nonmonotone: Option<f64>,
    /// trust-region: the factorised preconditioner (projected, shifted, exact)
    #[arg(long)]
    pub preconditioner: Option<String>,
    /// trust-region: the preconditioner factorisation's arithmetic (double, single)
    #[arg(long = "preconditioner-precision")]
    pub preconditioner_precision: Option<String>,
    /// fill-reducing ordering (amd, nested-dissection)
    #[arg(long)]
    pub ordering: Option<String>,
    /// the springs' geometric stiffness: the tension at the iterate (primal) or carried across
    /// iterations (mixed)
    #[arg(long)]
    pub tension: Option<String>,
    /// adaptive, exact: how an indefinite Hessian is made positive definite (shift,
    /// modified-cholesky; project: adaptive only)
    #[arg(long)]
    pub modification: Option<String>,
    /// the strategy a step that does not converge is solved again with (progressive, any
    /// other strategy, none)
    #[arg(long)]
    pub fallback: Option<String>,
    /// trust-region steps that converge where the Hessian may be indefinite: tell a minimiser
    /// from a saddle and leave a saddle along negative curvature (escape), or end there (accept)
    #[arg(long)]
    pub saddles: Option<String>,
    /// cloth resolution (vertices per side), for [cloth] scenes
    #[arg(long)]
    pub resolution: Option<usize>,
}

impl Overrides {
    /// `(flag, scene key)` of every override that was given.
    fn given(&self) -> Vec<(&'static str, &'static str)> {
        let o = self;
        [
            (o.method.is_some(), "--method", "integrator.method"),
            (o.dt.is_some(), "--dt", "integrator.dt"),
            (o.steps.is_some(), "--steps", "integrator.steps"),
            (o.beta.is_some(), "--beta", "integrator.beta"),
            (o.theta.is_some(), "--theta", "integrator.theta"),
            (o.gamma.is_some(), "--gamma", "integrator.gamma"),
            (
                o.line_search.is_some(),
                "--line-search",
                "solver.line_search",
            ),
            (o.tolerance.is_some(), "--tolerance", "solver.tolerance"),
            (
                o.gradient_tolerance.is_some(),
                "--gradient-tolerance",
                "solver.gradient_tolerance",
            ),
            (
                o.max_iterations.is_some(),
                "--max-iterations",
                "solver.max_iterations",
            ),
            (o.hessian.is_some(), "--hessian", "solver.hessian"),
            (
                o.on_unconverged.is_some(),
                "--on-unconverged",
                "solver.on_unconverged",
            ),
            (o.max_step.is_some(), "--max-step", "solver.max_step"),
            (
                o.initial_guess.is_some(),
                "--initial-guess",
                "solver.initial_guess",
            ),
            (o.threads.is_some(), "--threads", "solver.threads"),
            (
                o.refactor_after.is_some(),
                "--refactor-after",
                "solver.refactor_after",
            ),
            (
                o.inner_tolerance.is_some(),
                "--inner-tolerance",
                "solver.inner_tolerance",
            ),
            (o.filter.is_some(), "--filter", "solver.filter"),
            (o.warm_start.is_some(), "--warm-start", "solver.warm_start"),
            (
                o.reuse_factor.is_some(),
                "--reuse-factor",
                "solver.reuse_factor",
            ),
            (
                o.trust_region_after.is_some(),
                "--trust-region-after",
                "solver.trust_region_after",
            ),
            (
                o.nonmonotone.is_some(),
                "--nonmonotone",
                "solver.nonmonotone",
            ),
            (
                o.preconditioner.is_some(),
                "--preconditioner",
                "solver.preconditioner",
            ),
            (
                o.preconditioner_precision.is_some(),
                "--preconditioner-precision",
                "solver.preconditioner_precision",
            ),
            (o.ordering.is_some(), "--ordering", "solver.ordering"),
            (o.tension.is_some(), "--tension", "solver.tension"),
            (
                o.modification.is_some(),
                "--modification",
                "solver.modification",
            ),
            (o.fallback.is_some(), "--fallback", "solver.fallback"),
            (o.saddles.is_some(), "--saddles", "solver.saddles"),
        ]
        .into_iter()
        .filter(|(given, ..)| *given)
        .map(|(_, flag, key)| (flag, key))
        .collect()
    }
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene (default: the built-in `cloth`) and write its states, statistics and frames.
    Run(run::RunArgs),
    /// List the built-in scenes.
    Scenes,
    /// Time the benchmark cloth at several sizes: iterations, ms per step, stage shares, memory.
    Bench(bench::BenchArgs),
    /// Write the Hessian of the first Newton iteration in Matrix Market format.
    ExportHessian(bench::ExportArgs),
    /// Studies: work-precision, order, line-search, tolerance, stability.
    #[command(subcommand)]
    Study(study::Study),
    /// Compare every energy term's gradient and Hessian with finite differences.
    CheckDerivatives {
        /// scene file or built-in scene name
        scene: String,
        #[command(flatten)]
        overrides: Overrides,
    },
}

/// Loads a scene from a file, or a built-in scene by name.
pub fn load_scene(spec: &str, overrides: &Overrides) -> Result<Scene> {
    let path = Path::new(spec);
    let builtin = if path.exists() {
        None
    } else {
        Scene::builtin(spec)
    };
    let (origin, parsed) = match builtin {
        Some(parsed) => (format!("built-in scene `{spec}`"), parsed),
        None => {
            let bytes = std::fs::read(path).with_context(|| format!("cannot read {spec}"))?;
            // Files the scene names are relative to its directory.
            let dir = path.parent().unwrap_or(Path::new("."));
            (spec.to_string(), Scene::from_bytes_in(&bytes, dir))
        }
    };
    let mut scene = parsed.map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
    apply(&mut scene, overrides).map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
    Ok(scene)
}

/// Sets the overrides on the scene and validates it again, by the same checks as the scene
/// file; an error about an overridden key names its flag.
fn apply(scene: &mut Scene, o: &Overrides) -> Result<(), scene::SceneError> {
    let names: Vec<(&str, &str)> = o
        .given()
        .into_iter()
        .map(|(flag, key)| (key, flag))
        .collect();
    let integrator = scene::IntegratorKeys {
        method: o.method.clone(),
        dt: o.dt,
        steps: o.steps,
        beta: o.beta,
        theta: o.theta,
        gamma: o.gamma,
    };
    let solver = scene::SolverKeys {
        line_search: o.line_search.clone(),
        tolerance: o.tolerance,
        gradient_tolerance: o.gradient_tolerance,
        max_iterations: o.max_iterations,
        hessian: o.hessian.clone(),
        on_unconverged: o.on_unconverged.clone(),
        max_step: o.max_step,
        initial_guess: o.initial_guess.clone(),
        threads: o.threads,
        refactor_after: o.refactor_after,
        inner_tolerance: o.inner_tolerance,
        filter: o.filter.clone(),
        warm_start: o.warm_start,
        reuse_factor: o.reuse_factor,
        trust_region_after: o.trust_region_after,
        nonmonotone: o.nonmonotone,
        preconditioner: o.preconditioner.clone(),
        preconditioner_precision: o.preconditioner_precision.clone(),
        ordering: o.ordering.clone(),
        tension: o.tension.clone(),
        modification: o.modification.clone(),
        fallback: o.fallback.clone(),
        saddles: o.saddles.clone(),
    };
    scene.apply_overrides(&integrator, &solver, o.resolution, &names)
}

/// Creates `dir` if needed.
pub fn ensure_dir(dir: &Path) -> Result<PathBuf> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create directory {}", dir.display()))?;
    Ok(dir.to_path_buf())
}

fn scenes() -> Result<()> {
    let width = scene::BUILTIN
        .iter()
        .map(|(n, _)| n.len())
        .max()
        .unwrap_or(4);
    say!("{:<width$}  description", "name");
    for (name, _) in scene::BUILTIN {
        let Some(s) = Scene::builtin(name) else {
            continue;
        };
        let s = s?;
        say!("{name:<width$}  {}", s.description);
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(
                e.kind(),
                ErrorKind::DisplayHelp
                    | ErrorKind::DisplayVersion
                    | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            ) {
                let _ = e.print();
                return ExitCode::SUCCESS;
            }
            // clap's first line is the message; the rest is usage, which --help gives.
            let text = e.to_string();
            eprintln!(
                "{} (see --help)",
                text.lines().next().unwrap_or("error: bad arguments")
            );
            return ExitCode::from(2);
        }
    };
    let result = match cli.command {
        Command::Run(args) => run::run(args),
        Command::Scenes => scenes(),
        Command::Study(s) => study::run(s),
        Command::Bench(b) => bench::bench(b),
        Command::ExportHessian(e) => bench::export_hessian(e),
        Command::CheckDerivatives { scene, overrides } => check::check(&scene, &overrides),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.downcast_ref::<run::Interrupted>().is_some() => {
            let code = e
                .downcast_ref::<run::Interrupted>()
                .map_or(1, run::Interrupted::exit_code);
            eprintln!("{e}");
            ExitCode::from(code)
        }
        Err(e)
            if e.chain().any(|c| {
                c.downcast_ref::<std::io::Error>()
                    .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            }) =>
        {
            // The reader went away (`optistep scenes | head`): nothing more to say.
            ExitCode::SUCCESS
        }
        Err(e) => {
            // One line: the whole context chain, joined.
            let msg: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            eprintln!("error: {}", msg.join(": "));
            ExitCode::FAILURE
        }
    }
}
