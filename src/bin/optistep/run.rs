//! `optistep run`: advance a scene and write what happened.

use crate::output::{self, AtomicFile};
use crate::Overrides;
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct RunArgs {
    /// scene file or built-in scene name (default: the built-in `cloth`)
    scene: Option<String>,
    /// output directory: OBJ frames, states.csv, stats.csv and summary.json
    #[arg(long)]
    out: Option<PathBuf>,
    /// write every node's state at every step to this CSV file
    #[arg(long)]
    states: Option<PathBuf>,
    /// write one row of solver statistics per step to this CSV file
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

pub fn run(args: RunArgs) -> Result<()> {
    let spec = args.scene.clone().unwrap_or_else(|| "cloth".into());
    let scene = crate::load_scene(&spec, &args.overrides)?;
    let mut sim = scene
        .simulation()
        .map_err(|e| anyhow::anyhow!("{spec}: {e}"))?;
    if args.frames_every == Some(0) {
        anyhow::bail!("--frames-every: must be > 0");
    }

    let out = args.out.as_deref().map(crate::ensure_dir).transpose()?;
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
    let mut states = states_path.as_deref().map(AtomicFile::create).transpose()?;
    let mut stats = stats_path.as_deref().map(AtomicFile::create).transpose()?;
    if let Some(f) = states.as_mut() {
        writeln!(f.writer(), "{}", output::STATES_HEADER)?;
        output::write_states(f.writer(), 0, 0.0, sim.system())?;
    }
    if let Some(f) = stats.as_mut() {
        writeln!(f.writer(), "{}", output::STATS_HEADER)?;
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
    // Closest approach of any free vertex to any collider over the run, m.
    let contact = !scene.colliders.is_empty();
    let mut closest = f64::INFINITY;
    let e0 = sim.total_energy();
    let start = Instant::now();
    let (mut newton, mut ls, mut numeric, mut symbolic, mut unconverged) =
        (0usize, 0usize, 0usize, 0usize, 0usize);
    let mut failure: Option<String> = None;
    for step in 1..=scene.steps {
        match sim.step() {
            Ok(s) => {
                if let Some(gap) =
                    scene.closest_collider_distance(&sim.system().positions, sim.time())
                {
                    closest = closest.min(gap);
                }
                newton += s.newton_iterations;
                ls += s.ls_evaluations;
                numeric += s.numeric_factorizations;
                symbolic += s.symbolic_factorizations;
                if let optistep::solver::StepStatus::Unconverged(reason) = &s.status {
                    unconverged += 1;
                    bar.suspend(|| {
                        eprintln!("warning: step {step}: accepted without convergence: {reason}")
                    });
                }
                if let Some(f) = stats.as_mut() {
                    output::write_stats(f.writer(), &s)?;
                }
                if let Some(f) = states.as_mut() {
                    output::write_states(f.writer(), step, sim.time(), sim.system())?;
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
                    output::write_failure(f.writer(), step, step as f64 * scene.dt, &message)?;
                }
                failure = Some(message);
                break;
            }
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
            "status": if failure.is_some() { "failed" } else { "ok" },
            "message": failure.clone().unwrap_or_default(),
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
            "wall_seconds": seconds,
            "energy_initial": e0,
            "energy_final": e1,
            "energy_drift": drift,
            "closest_collider_distance": contact.then_some(closest),
            "contact_distance": contact.then_some(scene.contact_distance),
        });
        let mut f = AtomicFile::create(&dir.join("summary.json"))?;
        serde_json::to_writer_pretty(f.writer(), &summary).context("cannot write summary.json")?;
        writeln!(f.writer())?;
        f.commit()?;
    }
    if !args.quiet {
        say!(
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
        if contact {
            say!(
                "closest approach to a collider: {closest:.3e} m (barrier range d̂ = {:e} m)",
                scene.contact_distance
            );
        }
        if let Some(dir) = &out {
            say!("wrote {}", dir.display());
        }
    }
    match failure {
        Some(m) => Err(anyhow::anyhow!("{spec}: {m}")),
        None => Ok(()),
    }
}
