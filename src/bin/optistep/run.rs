//! `optistep run`: advance a scene and write what happened.
//!
//! With none of `--out`, `--states` and `--stats` the run goes to `out/<scene>/`. Rows of the
//! states and stats files are flushed as each step completes, so even a killed run leaves
//! readable partial files; on SIGINT or SIGTERM the step in progress is finished, every file is
//! completed up to it (summary status `interrupted`, preview included) and the command exits
//! with 130 or 143.

use crate::output::{self, OutputFile};
use crate::Overrides;
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

#[derive(clap::Args)]
pub struct RunArgs {
    /// scene file or built-in scene name (default: the built-in `cloth`)
    scene: Option<String>,
    /// output directory: OBJ frames, states.csv, stats.csv, summary.json and preview.png
    /// (default out/<scene> when neither --states nor --stats is given)
    #[arg(long)]
    out: Option<PathBuf>,
    /// write every node's state at every step to this CSV file (`-`: standard output)
    #[arg(long)]
    states: Option<PathBuf>,
    /// write one row of solver statistics per step to this CSV file (`-`: standard output)
    #[arg(long)]
    stats: Option<PathBuf>,
    /// write an OBJ frame every N steps (with --out; default: about 100 frames in all)
    #[arg(long = "frames-every")]
    frames_every: Option<usize>,
    /// no progress bar and no summary
    #[arg(long)]
    quiet: bool,
    /// with --out: also write an animated GIF of the frames (animation.gif)
    #[arg(long)]
    gif: bool,
    #[command(flatten)]
    overrides: Overrides,
}

/// The signal that asked the run to stop (0: none).
static SIGNAL: AtomicUsize = AtomicUsize::new(0);
/// Set by the first signal: a second one ends the process at once.
static ARMED: AtomicBool = AtomicBool::new(false);

/// SIGINT and SIGTERM stop the run after the step in progress; a second one kills it.
fn catch_signals() -> Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    use signal_hook::flag;
    for sig in [SIGINT, SIGTERM] {
        flag::register_conditional_default(sig, &ARMED).context("cannot install a handler")?;
        flag::register_usize(sig, &SIGNAL, sig as usize).context("cannot install a handler")?;
        flag::register(sig, &ARMED).context("cannot install a handler")?;
    }
    Ok(())
}

/// A run stopped by a signal, after writing everything up to the last completed step.
#[derive(Debug)]
pub struct Interrupted {
    pub signal: usize,
    pub steps: usize,
}

impl Interrupted {
    /// 128 + the signal number: 130 for SIGINT, 143 for SIGTERM.
    pub fn exit_code(&self) -> u8 {
        (128 + self.signal).min(255) as u8
    }
}

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let name = match self.signal as i32 {
            signal_hook::consts::SIGINT => "SIGINT",
            signal_hook::consts::SIGTERM => "SIGTERM",
            _ => "a signal",
        };
        write!(
            f,
            "interrupted by {name} after step {}; the files are complete up to it",
            self.steps
        )
    }
}

impl std::error::Error for Interrupted {}

pub fn run(args: RunArgs) -> Result<()> {
    let spec = args.scene.clone().unwrap_or_else(|| "cloth".into());
    let scene = crate::load_scene(&spec, &args.overrides)?;
    let mut sim = scene
        .simulation()
        .map_err(|e| anyhow::anyhow!("{spec}: {e}"))?;
    if args.frames_every == Some(0) {
        anyhow::bail!("--frames-every: must be > 0");
    }
    let dash = |p: &Option<PathBuf>| p.as_ref().is_some_and(|p| p.as_os_str() == "-");
    if dash(&args.states) && dash(&args.stats) {
        anyhow::bail!("--states and --stats cannot both go to standard output (-)");
    }
    // Standard output carries a file: the human summary goes to stderr instead.
    let to_stdout = dash(&args.states) || dash(&args.stats);
    macro_rules! tell {
        ($($arg:tt)*) => {{
            if to_stdout {
                eprintln!($($arg)*);
            } else {
                say!($($arg)*);
            }
        }};
    }

    let out = match (&args.out, &args.states, &args.stats) {
        (Some(d), _, _) => Some(d.clone()),
        (None, None, None) => Some(PathBuf::from("out").join(&scene.name)),
        _ => None,
    };
    let out = out.as_deref().map(crate::ensure_dir).transpose()?;
    let frames = out
        .as_ref()
        .map(|d| crate::ensure_dir(&d.join("frames")))
        .transpose()?;
    let states_path = args
        .states
        .clone()
        .or_else(|| out.as_ref().map(|d| d.join("states.csv")));
    let stats_path = args
        .stats
        .clone()
        .or_else(|| out.as_ref().map(|d| d.join("stats.csv")));
    let mut states = states_path.as_deref().map(OutputFile::create).transpose()?;
    let mut stats = stats_path.as_deref().map(OutputFile::create).transpose()?;
    if let Some(f) = states.as_mut() {
        writeln!(f, "{}", output::STATES_HEADER)?;
        output::write_states(f, 0, 0.0, sim.system())?;
        f.flush_rows()?;
    }
    if let Some(f) = stats.as_mut() {
        writeln!(f, "{}", output::stats_header())?;
        f.flush_rows()?;
    }
    let lines: Vec<(usize, usize)> = scene.springs.iter().map(|s| (s.a, s.b)).collect();
    let every = args.frames_every.unwrap_or((scene.steps / 100).max(1));
    let mut shots: Vec<(f64, Vec<f64>)> = Vec::new();
    let mut frame = |step: usize, sim: &optistep::Simulation| -> Result<()> {
        if out.is_some() {
            shots.push((sim.time(), sim.system().positions.clone()));
        }
        if let Some(dir) = &frames {
            let comment = format!("{} step {step} t = {} s", scene.name, sim.time());
            output::write_obj(
                &dir.join(format!("frame_{step:06}.obj")),
                sim.system(),
                &scene.triangles,
                &lines,
                &comment,
            )?;
        }
        Ok(())
    };
    frame(0, &sim)?;

    let show = !args.quiet && std::io::stderr().is_terminal() && scene.steps > 1;
    let bar = if show {
        let b = ProgressBar::new(scene.steps as u64);
        b.set_style(
            ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} steps {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        b
    } else {
        ProgressBar::hidden()
    };

    if !scene.colliders.is_empty() && !scene.method.damps_stiff_modes() && !args.quiet {
        eprintln!(
            "warning: {} does not damp the barrier's stiff modes: with colliders it can gain energy (backward-euler or bdf2 are the robust choices)",
            scene.method.name()
        );
    }
    catch_signals()?;
    // Closest approach of any free vertex to any collider over the run, m.
    let contact = !scene.colliders.is_empty();
    let mut closest = f64::INFINITY;
    // Closest approach of two cloth primitives sharing no vertex, in a cloth scene with contact.
    let surface = scene.has_contact().then(|| scene.surface_check()).flatten();
    let mut closest_self = surface
        .as_ref()
        .map_or(f64::INFINITY, |c| c.closest(&sim.system().positions));
    let e0 = sim.total_energy();
    let start = Instant::now();
    let (mut newton, mut ls, mut numeric, mut symbolic, mut unconverged, mut fell_back) =
        (0usize, 0usize, 0usize, 0usize, 0usize, 0usize);
    let mut failure: Option<String> = None;
    let mut interrupted = None;
    for step in 1..=scene.steps {
        match sim.step() {
            Ok(s) => {
                if let Some(gap) =
                    scene.closest_collider_distance(&sim.system().positions, sim.time())
                {
                    closest = closest.min(gap);
                }
                if let Some(c) = &surface {
                    closest_self = closest_self.min(c.closest(&sim.system().positions));
                }
                newton += s.newton_iterations;
                ls += s.ls_evaluations;
                numeric += s.numeric_factorizations;
                symbolic += s.symbolic_factorizations;
                if s.fallbacks > 0 {
                    fell_back += 1;
                }
                // A step neither strategy converged (accepted under `fallback-then-accept`)
                // gets the warning below, whose reason names both.
                let converged = s.status == optistep::solver::StepStatus::Converged;
                if s.fallbacks > 0 && converged && !args.quiet {
                    let solver = sim.settings();
                    let by = sim.strategy();
                    let other = if by == solver.hessian {
                        solver.fallback.unwrap_or(by)
                    } else {
                        solver.hessian
                    };
                    bar.suspend(|| {
                        eprintln!(
                            "note: step {step}: `{}` did not converge; solved again from the \
                             step's start by `{}` ({} Newton iterations in all)",
                            other.name(),
                            by.name(),
                            s.newton_iterations
                        )
                    });
                }
                if let optistep::solver::StepStatus::Unconverged(reason) = &s.status {
                    unconverged += 1;
                    bar.suspend(|| {
                        eprintln!("warning: step {step}: accepted without convergence: {reason}")
                    });
                }
                if let Some(f) = stats.as_mut() {
                    output::write_stats(f, &s)?;
                    f.flush_rows()?;
                }
                if let Some(f) = states.as_mut() {
                    output::write_states(f, step, sim.time(), sim.system())?;
                    f.flush_rows()?;
                }
                if step % every == 0 || step == scene.steps {
                    frame(step, &sim)?;
                }
                bar.set_message(format!("{} Newton its", s.newton_iterations));
                bar.inc(1);
            }
            Err(e) => {
                let message = e.to_string();
                if let Some(f) = stats.as_mut() {
                    output::write_failure(f, step, step as f64 * scene.dt, &message)?;
                }
                failure = Some(message);
                break;
            }
        }
        let signal = SIGNAL.load(Ordering::SeqCst);
        if signal != 0 && step < scene.steps {
            // The last frame is the picture of what was computed.
            if step % every != 0 {
                frame(step, &sim)?;
            }
            interrupted = Some(Interrupted {
                signal,
                steps: step,
            });
            break;
        }
    }
    bar.finish_and_clear();
    let seconds = start.elapsed().as_secs_f64();
    if let Some(f) = states {
        f.commit()?;
    }
    if let Some(f) = stats {
        f.commit()?;
    }
    let e1 = sim.total_energy();
    // Relative to the larger magnitude: a cloth released flat starts at E = 0.
    let drift = (e1 - e0) / e0.abs().max(e1.abs()).max(f64::MIN_POSITIVE);
    let done = sim.steps_taken();
    let status = match (&failure, &interrupted) {
        (Some(_), _) => "failed",
        (None, Some(_)) => "interrupted",
        (None, None) => "ok",
    };
    if let Some(dir) = &out {
        if let Some((t, x)) = shots.last() {
            let cam = crate::render::Camera::framing(
                &shots.iter().map(|s| s.1.clone()).collect::<Vec<_>>(),
            );
            let caption = format!("{}  t = {t:.3} s", scene.name);
            let picture = crate::render::Picture {
                triangles: &scene.triangles,
                lines: &lines,
                colliders: &scene.colliders,
            };
            crate::render::png(&dir.join("preview.png"), &cam, x, &picture, *t, &caption)?;
            if args.gif {
                let delay = ((1000.0 * scene.dt * every as f64) as u32).clamp(20, 500);
                crate::render::gif(
                    &dir.join("animation.gif"),
                    &cam,
                    &shots,
                    &picture,
                    delay,
                    &scene.name,
                )?;
            }
        }
        let summary = serde_json::json!({
            "scene": scene.name,
            "method": sim.integrator().name(),
            "dt": scene.dt,
            "steps_requested": scene.steps,
            "steps_completed": done,
            "status": status,
            "message": failure.clone().or(interrupted.as_ref().map(|i| i.to_string())).unwrap_or_default(),
            "nodes": scene.system.node_count(),
            "free_dofs": scene.system.free_dof_count(),
            "line_search": scene.solver.line_search.name(),
            "hessian": scene.solver.hessian.name(),
            "tolerance": scene.solver.tolerance,
            "newton_iterations": newton,
            "newton_iterations_per_step": newton as f64 / done.max(1) as f64,
            "ls_evaluations": ls,
            "numeric_factorizations": numeric,
            "symbolic_factorizations": symbolic,
            "unconverged_steps": unconverged,
            "fallback_steps": fell_back,
            "wall_seconds": seconds,
            "energy_initial": e0,
            "energy_final": e1,
            "energy_drift": drift,
            "closest_collider_distance": contact.then_some(closest),
            "closest_self_distance": surface.is_some().then_some(closest_self),
            "self_contact": scene.contact.self_contact,
            "contact_distance": contact.then_some(scene.contact.distance),
        });
        let mut f = OutputFile::create(&dir.join("summary.json"))?;
        serde_json::to_writer_pretty(&mut f, &summary).context("cannot write summary.json")?;
        writeln!(f)?;
        f.commit()?;
    }
    if !args.quiet {
        tell!(
            "{}: {} steps of {} (h = {} s) in {:.3} s; {} Newton iterations ({:.1}/step), {} factorisations; energy {:.6e} -> {:.6e} J (change {:+.3e} of the larger)",
            scene.name,
            done,
            sim.integrator().name(),
            scene.dt,
            seconds,
            newton,
            newton as f64 / done.max(1) as f64,
            numeric,
            e0,
            e1,
            drift
        );
        if fell_back > 0 {
            tell!("fallback: {fell_back} of {done} steps solved again from their start (`fallbacks` in --stats)");
        }
        if contact {
            tell!(
                "closest approach to a collider: {closest:.3e} m (barrier range d̂ = {:e} m)",
                scene.contact.distance
            );
        }
        if surface.is_some() {
            let how = if scene.contact.self_contact {
                "self-contact on"
            } else {
                "self-contact off: the cloth may pass through itself"
            };
            tell!("closest approach of two non-adjacent cloth primitives: {closest_self:.3e} m ({how})");
        }
        if let Some(dir) = &out {
            tell!("wrote {}", dir.display());
        }
    }
    if let Some(i) = interrupted {
        return Err(anyhow::Error::new(i));
    }
    match failure {
        Some(m) => Err(anyhow::anyhow!("{spec}: {m}")),
        None => Ok(()),
    }
}
