//! Where a step's Newton iterations go: every iteration of the chosen steps of a scene, with
//! `‖∇g‖∞`, the step residual `‖Δx‖∞/h` (the convergence test), the accepted step length α,
//! the decrease of `g`, the numeric factorisations it spent (failed ones included), the
//! relative shift μ of the matrix its direction was solved with, the step bound (the longest α
//! the line search could try: below 1 when a barrier's collision check cut the step), and for
//! a trust-region direction its inner CG iterations, how the solve ended (`converged` inside
//! the region, on its `boundary`, along `negative-curvature`, `capped`) and the radius.
//!
//!     cargo run --release --example newton_trace -- [SCENE [RESOLUTION [STEPS [HESSIAN]]]]
//!
//! `SCENE` is a built-in name or a scene file (default `bench-cloth`), maybe with `@dy`: every
//! node raised by `dy` metres, as `solver_defaults` takes it (`cloth-sphere@0.0005`: the same
//! path as its `cloth-sphere-48@0.0005`), `RESOLUTION` its cloth resolution (default the
//! scene's), `STEPS` a comma-separated list of step numbers to trace
//! (default: the step with the most iterations) and `HESSIAN` a `[solver] hessian` value. One
//! line per step comes first: iterations, factorisations, milliseconds and `‖∇g‖∞` where the
//! step's last iteration began (a step that stopped far from stationary shows there).
//! `ACCEPT_UNCONVERGED=1` in the environment keeps going past a step that reaches the cap
//! (`on_unconverged = "accept"`), so that step can be traced. `MODEL_FIDELITY=1` adds, per
//! iteration, the trust-region ratio `ρ` of actual to predicted decrease and the energy term
//! whose actual change strayed furthest from its second-order model (its actual change and
//! model, J; [`optistep::solver::model_fidelity`]), and ends with those terms counted over the
//! iterations of every step where `ρ < ½`: which term's nonlinearity limits the steps.
//!
//! On the benchmark cloth at N = 64 without the default hand-over to the trust region (a copy
//! of `scenes/bench-cloth.toml` with `trust_region_after = 0`; step 30: 61 iterations) it shows
//! the two phases issue 10's notes describe: shifted iterations (μ = 1e-4…1e-2) while the
//! buckling cloth's Hessian is indefinite, most retrying a smaller μ once, then exact Newton (μ
//! at its 1e-8 floor) taking many short steps, some cut by the line search, before the
//! quadratic end game.

use optistep::scene::{Scene, SolverKeys};

#[path = "support/height.rs"]
mod height;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let spec = args.next().unwrap_or_else(|| "bench-cloth".into());
    let (name, dy) = height::split(&spec)?;
    let resolution = args.next().map(|r| r.parse::<usize>()).transpose()?;
    let wanted = args
        .next()
        .map(|s| {
            s.split(',')
                .map(str::parse)
                .collect::<Result<Vec<usize>, _>>()
        })
        .transpose()?;
    let hessian = args.next();

    let mut scene = match Scene::builtin(name) {
        Some(s) => s?,
        None => {
            let path = std::path::Path::new(name);
            let dir = path.parent().unwrap_or(std::path::Path::new("."));
            Scene::from_bytes_in(&std::fs::read(path)?, dir)?
        }
    };
    if let Some(r) = resolution {
        scene.set_resolution(r)?;
    }
    height::raise(&mut scene, dy);
    if let Some(h) = hessian {
        SolverKeys {
            hessian: Some(h),
            ..Default::default()
        }
        .apply(&mut scene.solver)?;
    }
    scene.solver.record_history = true;
    let fidelity = std::env::var_os("MODEL_FIDELITY").is_some();
    scene.solver.record_model_fidelity = fidelity;
    if std::env::var_os("ACCEPT_UNCONVERGED").is_some() {
        scene.solver.on_unconverged = optistep::solver::UnconvergedPolicy::Accept;
    }
    let mut sim = scene.simulation()?;
    let mut steps = Vec::with_capacity(scene.steps);
    println!(
        "{:>5} {:>5} {:>7} {:>9} {:>10}",
        "step", "its", "factor", "ms", "|grad g|"
    );
    for _ in 0..scene.steps {
        let s = sim.step()?;
        println!(
            "{:>5} {:>5} {:>7} {:>9.1} {:>10.3e}",
            s.step,
            s.newton_iterations,
            s.numeric_factorizations,
            1e3 * s.timings.total.as_secs_f64(),
            s.gradient_residual
        );
        steps.push(s);
    }
    let wanted = wanted.unwrap_or_else(|| {
        steps
            .iter()
            .max_by_key(|s| s.newton_iterations)
            .map(|s| vec![s.step])
            .unwrap_or_default()
    });
    for s in steps.iter().filter(|s| wanted.contains(&s.step)) {
        println!(
            "\nstep {}: {} iterations, {} factorisations, {}",
            s.step,
            s.newton_iterations,
            s.numeric_factorizations,
            s.status.name()
        );
        print!(
            "{:>4} {:>10} {:>10} {:>9} {:>10} {:>6} {:>8} {:>9} {:>6} {:>18} {:>9}",
            "it",
            "|grad g|",
            "residual",
            "alpha",
            "decrease",
            "fact",
            "mu",
            "bound",
            "inner",
            "exit",
            "radius"
        );
        if fidelity {
            print!(
                "{:>6} {:>10} {:>10} {:>10}",
                "rho", "worst", "actual", "model"
            );
        }
        println!();
        let mut before = f64::NAN;
        for (k, r) in s.history.iter().enumerate() {
            // The history holds `g` after each iteration; the first decrease is unknown.
            let decrease = if before.is_nan() {
                "-".to_string()
            } else {
                format!("{:.3e}", before - r.energy)
            };
            let (exit, radius) = match r.trust_region {
                // The converged trust-region step was a saddle, left along negative curvature.
                Some((_, radius)) if r.negative_curvature.is_some() => {
                    ("saddle-escape", format!("{radius:.3e}"))
                }
                Some((exit, radius)) => (exit.name(), format!("{radius:.3e}")),
                None => ("-", "-".to_string()),
            };
            print!(
                "{:>4} {:>10.3e} {:>10.3e} {:>9.3e} {:>10} {:>6} {:>8.1e} {:>9.3e} {:>6} {:>18} {:>9}",
                k + 1,
                r.gradient_norm,
                r.step_residual,
                r.step_length,
                decrease,
                r.factorizations,
                r.shift,
                r.step_bound,
                r.inner_iterations,
                exit,
                radius
            );
            if let Some(f) = s.model_fidelity.get(k).filter(|_| fidelity) {
                let decrease = before - r.energy;
                let rho = decrease / (decrease + f.shortfall());
                if let Some(w) = f.worst() {
                    print!(
                        " {:>6.3} {:>10} {:>10.3e} {:>10.3e}",
                        rho, w.name, w.actual, w.model
                    );
                }
            }
            println!();
            before = r.energy;
        }
    }
    if fidelity {
        worst_terms(&steps);
    }
    Ok(())
}

/// Over every step: the iterations whose model held poorly (`ρ < ½`), counted by the term
/// with the largest gap between its actual change and its second-order model, and each term's
/// share of the summed `|gap|` there.
fn worst_terms(steps: &[optistep::solver::StepStats]) {
    let mut count: Vec<(String, usize, f64)> = Vec::new();
    let mut poor = 0;
    for s in steps {
        for (k, f) in s.model_fidelity.iter().enumerate().skip(1) {
            let (Some(r), Some(prev)) = (s.history.get(k), s.history.get(k - 1)) else {
                continue;
            };
            let decrease = prev.energy - r.energy;
            if decrease >= 0.5 * (decrease + f.shortfall()) {
                continue;
            }
            poor += 1;
            for t in &f.terms {
                let index = match count.iter().position(|(n, _, _)| *n == t.name) {
                    Some(i) => i,
                    None => {
                        count.push((t.name.clone(), 0, 0.0));
                        count.len() - 1
                    }
                };
                count[index].2 += t.gap().abs();
            }
            if let Some(w) = f.worst() {
                if let Some(c) = count.iter_mut().find(|(n, _, _)| *n == w.name) {
                    c.1 += 1;
                }
            }
        }
    }
    let total: f64 = count.iter().map(|c| c.2).sum();
    println!("\niterations with rho < 0.5 (all steps, the first of each step unknown): {poor}");
    println!("{:>12} {:>8} {:>10}", "term", "worst in", "gap share");
    for (name, n, g) in &count {
        println!(
            "{name:>12} {n:>8} {:>9.1}%",
            100.0 * g / total.max(f64::MIN_POSITIVE)
        );
    }
}
