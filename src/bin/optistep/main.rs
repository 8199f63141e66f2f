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

/// Overrides of scene settings, shared by the commands that load a scene.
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
    #[arg(long)]
    pub steps: Option<usize>,
    /// line search (none, backtracking, robust-armijo, more-thuente, hager-zhang)
    #[arg(long = "line-search")]
    pub line_search: Option<String>,
    /// Newton tolerance on ‖Δx‖∞/h, m/s
    #[arg(long, allow_negative_numbers = true)]
    pub tolerance: Option<f64>,
    /// Hessian strategy (projected, exact, adaptive)
    #[arg(long)]
    pub hessian: Option<String>,
    /// cloth resolution (vertices per side), for [cloth] scenes
    #[arg(long)]
    pub resolution: Option<usize>,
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
    let (origin, parsed) = if !path.exists() && scene::builtin(spec).is_some() {
        (
            format!("built-in scene `{spec}`"),
            Scene::parse(scene::builtin(spec).unwrap_or_default()),
        )
    } else {
        let bytes = std::fs::read(path).with_context(|| format!("cannot read {spec}"))?;
        (spec.to_string(), Scene::from_bytes(&bytes))
    };
    let mut scene = parsed.map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
    apply(&mut scene, overrides).map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
    Ok(scene)
}

fn apply(scene: &mut Scene, o: &Overrides) -> Result<(), scene::SceneError> {
    let bad = |field: &str, problem: String| scene::SceneError::Field {
        field: field.into(),
        problem,
    };
    if let Some(m) = &o.method {
        scene.method = scene::parse_method(m, None, None, None, "--method")?;
    }
    if let Some(dt) = o.dt {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(bad("--dt", format!("must be finite and > 0 s, got {dt}")));
        }
        scene.dt = dt;
    }
    if let Some(n) = o.steps {
        if n == 0 {
            return Err(bad("--steps", "must be > 0, got 0".into()));
        }
        scene.steps = n;
    }
    if let Some(l) = &o.line_search {
        scene.solver.line_search = scene::parse_line_search(l, "--line-search")?;
    }
    if let Some(t) = o.tolerance {
        if !(t.is_finite() && t > 0.0) {
            return Err(bad(
                "--tolerance",
                format!("must be finite and > 0 m/s, got {t}"),
            ));
        }
        scene.solver.tolerance = t;
    }
    if let Some(h) = &o.hessian {
        scene.solver.hessian =
            optistep::solver::HessianStrategy::from_name(h).ok_or_else(|| {
                bad(
                    "--hessian",
                    format!("unknown Hessian mode `{h}` (expected projected, exact or adaptive)"),
                )
            })?;
    }
    if let Some(r) = o.resolution {
        scene.set_resolution(r)?;
    }
    Ok(())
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
    for (name, text) in scene::BUILTIN {
        let s = Scene::parse(text)?;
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
