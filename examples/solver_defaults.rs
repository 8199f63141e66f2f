//! Which solver settings should be the default (issue 10's rule): every variant on the scenes
//! users feel — the benchmark cloth at N = 32, 64, 81, `stiff-cloth-1000`, `cloth-sphere` and
//! `shell-sphere` at resolution 48, and a held-out drape (`tablecloth`) — with the scene's own
//! tolerance and the default cap of 100 iterations (a step that hits it fails the variant on
//! that scene), and the stability suite's verdicts under each variant. Per scene and variant:
//! Newton iterations, factorisations (failed ones included) and milliseconds per step, the
//! closest approach to a collider in units of d̂, the median over steps of `‖∇g‖∞` where each
//! step's last iteration began (a check that the variant converged rather than stopped: a
//! near-singular preconditioner once passed `cloth-sphere`'s step-size test at 0.66 N, the
//! default ending at 5e-6 N), and the total time. The default should be the
//! variant with the least total time among those that converge everywhere and keep every
//! stability verdict of the current default.
//!
//!     cargo run --release --example solver_defaults [-- VARIANT,… [SCENE,…]]
//!
//! `SKIP_STABILITY=1` in the environment leaves out the stability suite (for counting
//! iterations on a few scenes); `OWN_CAP=1` keeps each scene's own iteration cap
//! (`cloth-sphere` sets 200: some of its drop heights need more than 100 at step 12);
//! `LONG_STEPS=N` prints every step of more than N iterations to standard error with one letter
//! per iteration (`t` trust region, `b` cut by the collision bound, `1` full step, `h` α ≥ ½,
//! `q` shorter), which shows where a variant's long steps spend their iterations. Per step it
//! also reports triangular solves and inner (CG) iterations, where the trust region's cost
//! goes.
//!
//! Variants are `[solver]` settings written as `hessian[+key=value…]`, e.g.
//! `adaptive`, `projected`, `levenberg-marquardt`, `trust-region+preconditioner=shifted`,
//! `projected+filter=absolute`. Scenes are `bench-32`, `bench-64`, `bench-81`,
//! `stiff-cloth-1000`, `cloth-sphere-48`, `shell-sphere-48`, `tablecloth` (`bench-N`,
//! `cloth-sphere-N`, `shell-sphere-N` and `slack-sheet-N` at any resolution N), any other
//! built-in by name, a scene file (`path/to/scene.toml`, held out of the choice), and any of
//! them with every node raised by `dy` metres as `SCENE@dy`
//! (`cloth-sphere-48@-0.001`): a cloth dropped onto a sphere is chaotic, 1 mm of height moves
//! its iterations per step by 10–20 %, so compare variants over such an ensemble
//! (`cloth-sphere-48@-0.001,cloth-sphere-48,cloth-sphere-48@0.001`). Hours on two cores for
//! everything; name a subset to measure one question.

use optistep::integrator::Method;
use optistep::scene::{Scene, SolverKeys};
use optistep::solver::{IterationRecord, SolverSettings, StepStatus};
use optistep::study::stability;
use std::time::Instant;

#[path = "support/height.rs"]
mod height;

/// One letter per iteration of a step: `t` a trust-region direction, `b` a step the collision
/// bound (or `max_step`) cut short, else the accepted step length — `1` full, `h` ≥ ½, `q` less.
fn iteration_pattern(history: &[IterationRecord]) -> String {
    history
        .iter()
        .map(|r| match r {
            r if r.trust_region.is_some() => 't',
            r if r.step_bound < 1.0 => 'b',
            r if r.step_length >= 1.0 => '1',
            r if r.step_length >= 0.5 => 'h',
            _ => 'q',
        })
        .collect()
}

/// A scene of the comparison: a built-in, maybe at another resolution, and with `@dy` (metres)
/// every node raised by `dy` — the same scene from another height, for an ensemble.
fn scene(spec: &str) -> Result<Scene, Box<dyn std::error::Error>> {
    let (name, dy) = height::split(spec)?;
    let mut s = named_scene(name)?;
    height::raise(&mut s, dy);
    Ok(s)
}

/// A built-in scene, maybe at another resolution.
fn named_scene(name: &str) -> Result<Scene, Box<dyn std::error::Error>> {
    // `bench-N`, `cloth-sphere-N`, `shell-sphere-N`, `slack-sheet-N`: that scene at resolution N.
    let (base, resolution) = match name.rsplit_once('-') {
        Some((base @ ("bench" | "cloth-sphere" | "shell-sphere" | "slack-sheet"), r)) => (
            if base == "bench" { "bench-cloth" } else { base },
            Some(
                r.parse::<usize>()
                    .map_err(|e| format!("`{name}`: the resolution: {e}"))?,
            ),
        ),
        _ => (name, None),
    };
    let mut s = if base.ends_with(".toml") {
        // A scene file of your own: a new scene held out of the choice.
        let path = std::path::Path::new(base);
        let dir = path.parent().unwrap_or(std::path::Path::new("."));
        Scene::from_bytes_in(&std::fs::read(path)?, dir)?
    } else {
        Scene::builtin(base).ok_or(format!("no scene {base}"))??
    };
    if let Some(r) = resolution {
        s.set_resolution(r)?;
    }
    Ok(s)
}

/// `hessian+key=value+…` applied to `settings` through the scene-file keys.
fn variant(
    spec: &str,
    settings: &SolverSettings,
) -> Result<SolverSettings, Box<dyn std::error::Error>> {
    let mut parts = spec.split('+');
    let mut keys = SolverKeys {
        hessian: parts.next().map(str::to_string),
        ..Default::default()
    };
    for kv in parts {
        let (k, v) = kv
            .split_once('=')
            .ok_or(format!("`{kv}`: expected key=value"))?;
        match k {
            "filter" => keys.filter = Some(v.into()),
            "preconditioner" => keys.preconditioner = Some(v.into()),
            "preconditioner_precision" => keys.preconditioner_precision = Some(v.into()),
            "warm_start" => keys.warm_start = Some(v.parse()?),
            "initial_guess" => keys.initial_guess = Some(v.into()),
            "ordering" => keys.ordering = Some(v.into()),
            "tension" => keys.tension = Some(v.into()),
            "modification" => keys.modification = Some(v.into()),
            "fallback" => keys.fallback = Some(v.into()),
            "saddles" => keys.saddles = Some(v.into()),
            "refactor_after" => keys.refactor_after = Some(v.parse()?),
            "inner_tolerance" => keys.inner_tolerance = Some(v.parse()?),
            "reuse_factor" => keys.reuse_factor = Some(v.parse()?),
            "trust_region_after" => keys.trust_region_after = Some(v.parse()?),
            "nonmonotone" => keys.nonmonotone = Some(v.parse()?),
            "line_search" => keys.line_search = Some(v.into()),
            _ => return Err(format!("`{k}`: not a key this sweep sets").into()),
        }
    }
    let mut s = settings.clone();
    keys.apply(&mut s)?;
    s.validate()?;
    Ok(s)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let variants: Vec<String> = args
        .next()
        .unwrap_or_else(|| "adaptive,projected,levenberg-marquardt,trust-region".into())
        .split(',')
        .map(str::to_string)
        .collect();
    let scenes: Vec<String> = args
        .next()
        .unwrap_or_else(|| {
            "bench-32,bench-64,bench-81,stiff-cloth-1000,cloth-sphere-48,shell-sphere-48,tablecloth"
                .into()
        })
        .split(',')
        .map(str::to_string)
        .collect();
    println!(
        "{:<34} {:<23} {:>8} {:>8} {:>8} {:>8} {:>9} {:>10} {:>9} {:>9}  outcome",
        "variant",
        "scene",
        "its/step",
        "fact/st",
        "solv/st",
        "inner/st",
        "max its",
        "ms/step",
        "gap/d̂",
        "|∇g| end"
    );
    let long_steps: Option<usize> = match std::env::var("LONG_STEPS") {
        Ok(n) => Some(
            n.parse()
                .map_err(|e| format!("LONG_STEPS: not a count of iterations ({e})"))?,
        ),
        Err(_) => None,
    };
    for v in &variants {
        let mut total = 0.0;
        let mut failed = Vec::new();
        for name in &scenes {
            let mut s = scene(name)?;
            // The default cap for all; the scene's own tolerance.
            s.solver = variant(v, &s.solver)?;
            s.solver.record_history |= long_steps.is_some();
            if std::env::var_os("OWN_CAP").is_none() {
                s.solver.max_iterations = SolverSettings::default().max_iterations;
            }
            let mut sim = s.simulation()?;
            let (mut its, mut fact, mut worst) = (0usize, 0usize, 0usize);
            let (mut solves, mut inner) = (0usize, 0usize);
            let mut gap = f64::INFINITY;
            // `‖∇g‖∞` where each step's last iteration began: a variant that stops early on a
            // step-size test it fooled (a near-singular preconditioner did, 2026-12-21) shows
            // here as a median far above the default's.
            let mut last_gradient = Vec::new();
            let mut outcome = "converged".to_string();
            let start = Instant::now();
            let mut done = 0;
            for _ in 0..s.steps {
                match sim.step() {
                    Ok(st) => {
                        its += st.newton_iterations;
                        fact += st.numeric_factorizations;
                        solves += st.solves;
                        inner += st.inner_iterations;
                        worst = worst.max(st.newton_iterations);
                        if long_steps.is_some_and(|n| st.newton_iterations > n) {
                            eprintln!(
                                "{name} step {}: {} its, {} fact, {} stiffenings  {}",
                                st.step,
                                st.newton_iterations,
                                st.numeric_factorizations,
                                st.stiffenings,
                                iteration_pattern(&st.history)
                            );
                        }
                        last_gradient.push(st.gradient_residual);
                        if let StepStatus::Unconverged(why) = &st.status {
                            outcome = format!("step {} unconverged: {why}", st.step);
                        }
                    }
                    Err(e) => {
                        outcome = format!("failed: {e}");
                        break;
                    }
                }
                done += 1;
                if let Some(g) = s.closest_collider_distance(&sim.system().positions, sim.time()) {
                    gap = gap.min(g);
                }
            }
            let wall = start.elapsed().as_secs_f64();
            total += wall;
            if outcome != "converged" {
                failed.push(name.clone());
            }
            let n = done.max(1) as f64;
            last_gradient.sort_by(f64::total_cmp);
            let median_gradient = last_gradient
                .get(last_gradient.len() / 2)
                .copied()
                .unwrap_or(f64::NAN);
            println!(
                "{:<34} {:<23} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>9} {:>10.1} {:>9.2e} {:>9.2e}  {}",
                v,
                name,
                its as f64 / n,
                fact as f64 / n,
                solves as f64 / n,
                inner as f64 / n,
                worst,
                1e3 * wall / n,
                gap / s.contact.distance,
                median_gradient,
                outcome
            );
        }
        // The stability suite under this variant, its generous cap as in `study stability`.
        let settings = SolverSettings {
            max_iterations: 1000,
            ..variant(v, &SolverSettings::default())?
        };
        let mut verdicts = Vec::new();
        let skip_stability = std::env::var_os("SKIP_STABILITY").is_some();
        let suite = if skip_stability {
            Vec::new()
        } else {
            stability::suite()?
        };
        for case in suite {
            for m in [Method::BackwardEuler, Method::Bdf2] {
                let o = stability::run_case(&case, m, &settings);
                if o.verdict != stability::Verdict::Stable {
                    verdicts.push(format!("{} / {}: {}", case.name, m.name(), o.verdict));
                }
            }
        }
        let stability = if skip_stability {
            "skipped".to_string()
        } else {
            format!("not stable: {verdicts:?}")
        };
        println!(
            "{v}: total {total:.1} s over {} scenes; failed on {:?}; stability (BE, BDF2) {}\n",
            scenes.len(),
            failed,
            stability
        );
    }
    Ok(())
}
