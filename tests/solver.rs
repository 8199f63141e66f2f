//! The minimiser: quadratic convergence, line searches, factorisation reuse, stiff cases.

mod common;

use optistep::integrator::Method;
use optistep::solver::HessianStrategy;
use optistep::solver::{Criterion, LineSearchKind, SolverSettings};

#[test]
fn newton_converges_quadratically_near_the_solution() {
    // A stretched chain (no spring compressed, so projected = exact) far from equilibrium.
    let (mut sys, springs) = common::chain(6, 500.0, 0.2, 0.15, 0.2);
    for k in 3..sys.positions.len() {
        sys.positions[k] *= 1.3;
    }
    let settings = SolverSettings {
        tolerance: 1e-12,
        record_history: true,
        ..Default::default()
    };
    let mut sim = common::simulation(
        &sys,
        &springs,
        Some([0.0, -9.81, 0.0]),
        Method::BackwardEuler,
        0.1,
        settings,
    );
    let stats = sim.step().unwrap();
    let g: Vec<f64> = stats.history.iter().map(|r| r.gradient_norm).collect();
    assert!(g.len() >= 4, "too few iterations to see the rate: {g:?}");
    // Above the round-off floor, the observed order log(g_{k+1}/g_k) / log(g_k/g_{k−1}) ≥ 1.8
    // on the last resolved triple, and every full step was taken there.
    let floor = 1e-9 * g[0];
    let resolved: Vec<f64> = g.iter().copied().filter(|&v| v > floor).collect();
    let n = resolved.len();
    assert!(n >= 3, "{g:?}");
    let q = (resolved[n - 1] / resolved[n - 2]).ln() / (resolved[n - 2] / resolved[n - 3]).ln();
    assert!(q > 1.8, "observed order {q:.2}; gradient norms {g:?}");
    let last = &stats.history[stats.history.len() - 1];
    assert!((last.step_length - 1.0).abs() < 1e-15);
}

#[test]
fn every_line_search_reaches_the_same_minimiser() {
    let (sys, springs) = common::chain(6, 300.0, 0.2, 0.1, 0.2);
    let g = Some([0.0, -9.81, 0.0]);
    let h = 0.05;
    let tolerance = 1e-8;
    let mut results = Vec::new();
    for ls in LineSearchKind::ALL {
        for hessian in HessianStrategy::ALL {
            let settings = SolverSettings {
                line_search: ls,
                tolerance,
                hessian,
                ..Default::default()
            };
            let mut sim = common::simulation(&sys, &springs, g, Method::BackwardEuler, h, settings);
            let stats = sim.step().unwrap();
            assert_ne!(stats.criterion, Criterion::None);
            results.push((ls, hessian, sim.system().positions.clone()));
        }
    }
    // The minimiser is unique here; each result is within the step criterion of it:
    // ‖Δx‖∞ < tol·h per solve, so two results differ by at most a few of those.
    for (ls, hessian, x) in &results[1..] {
        let d = common::max_diff(x, &results[0].2);
        assert!(
            d < 4.0 * tolerance * h,
            "{ls:?}/{hessian:?} differs by {d:e}"
        );
    }
}

#[test]
fn symbolic_factorisation_happens_once_per_topology() {
    let (sys, springs) = common::chain(8, 200.0, 0.2, 0.1, 0.1);
    let mut sim = common::simulation(
        &sys,
        &springs,
        Some([0.0, -9.81, 0.0]),
        Method::ImplicitMidpoint,
        0.01,
        Default::default(),
    );
    let (mut symbolic, mut numeric) = (0, 0);
    for _ in 0..100 {
        let s = sim.step().unwrap();
        symbolic += s.symbolic_factorizations;
        numeric += s.numeric_factorizations;
    }
    assert_eq!(symbolic, 1);
    assert!(numeric >= 100);
}

#[test]
fn explicit_rules_never_assemble_a_hessian() {
    let (sys, springs) = common::chain(8, 200.0, 0.2, 0.1, 0.1);
    for method in [
        Method::ForwardEuler,
        Method::SymplecticEuler,
        Method::Family {
            beta: 0.0,
            theta: 0.5,
            gamma: 1.0,
        },
    ] {
        let mut sim = common::simulation(
            &sys,
            &springs,
            Some([0.0, -9.81, 0.0]),
            method,
            1e-3,
            Default::default(),
        );
        for _ in 0..20 {
            let s = sim.step().unwrap();
            assert!(!s.hessian_assembled);
            assert_eq!(
                s.numeric_factorizations + s.symbolic_factorizations + s.newton_iterations,
                0
            );
            assert_eq!(s.criterion, Criterion::Explicit);
        }
        assert!(sim.newton_cache().sizes().is_none());
    }
}

/// A chain of 1e8 N/m springs for steps of h = 0.05 s (k h²/m = 2.5e7), stretched and kicked
/// sideways.
fn stiff_chain(settings: SolverSettings) -> optistep::Simulation {
    let (mut sys, springs) = common::chain(6, 1e8, 0.2, 0.05, 0.1);
    for x in &mut sys.positions[3..] {
        *x *= 1.01;
    }
    sys.velocities[10] = 3.0;
    let g = Some([0.0, -9.81, 0.0]);
    common::simulation(&sys, &springs, g, Method::BackwardEuler, 0.05, settings)
}

#[test]
fn very_stiff_springs_with_a_large_step_dissipate_under_backward_euler() {
    let mut sim = stiff_chain(Default::default());
    let e0 = sim.total_energy();
    for step in 1..=40 {
        let s = sim.step().unwrap();
        let e = sim.total_energy();
        assert!(e.is_finite());
        assert!(
            e <= e0 + 1e-6 * e0.abs(),
            "step {step}: energy {e} above initial {e0}"
        );
        assert!(sim.system().positions.iter().all(|x| x.abs() < 10.0));
        assert_ne!(s.criterion, Criterion::None);
    }
}

/// The step criterion is in m/s: the reported `step_residual` is `‖Δx‖∞/h` of the Newton step
/// mapped onto `xⁿ⁺¹`. With one full Newton step from the predictor, that step is
/// `xⁿ⁺¹ − (xⁿ + h vⁿ)` for backward Euler and for implicit midpoint alike (whose unknown `y`
/// maps to `xⁿ⁺¹ = 2y − xⁿ`), so it can be recomputed outside the solver — at two steps, so a
/// residual in metres (or off by the position scale) cannot pass.
#[test]
fn step_residual_is_the_newton_step_in_metres_per_second() {
    let (mut sys, springs) = common::chain(5, 300.0, 0.2, 0.1, 0.2);
    for (k, v) in sys.velocities.iter_mut().enumerate().skip(3) {
        *v = 0.3 * ((k as f64) * 1.3).sin();
    }
    let settings = SolverSettings {
        max_iterations: 1,
        line_search: LineSearchKind::None,
        on_unconverged: optistep::solver::UnconvergedPolicy::Accept,
        tolerance: 1e-12,
        ..Default::default()
    };
    for method in [Method::BackwardEuler, Method::ImplicitMidpoint] {
        for h in [0.02, 0.01] {
            let mut sim = common::simulation(
                &sys,
                &springs,
                Some([0.0, -9.81, 0.0]),
                method,
                h,
                settings.clone(),
            );
            let stats = sim.step().unwrap();
            assert_eq!(stats.newton_iterations, 1);
            let x1 = &sim.system().positions;
            let step = (0..x1.len())
                .map(|k| (x1[k] - sys.positions[k] - h * sys.velocities[k]).abs())
                .fold(0.0, f64::max);
            assert!(step > 1e-6, "{method:?}: a real step ({step:e} m)");
            approx::assert_relative_eq!(stats.step_residual, step / h, max_relative = 1e-12);
        }
    }
}

/// Every strategy, on a convex step (a stretched chain: no spring compressed), lowers `g` at
/// every accepted iterate and reaches the same minimiser within the step criterion.
#[test]
fn every_strategy_descends_to_the_same_minimiser() {
    let (mut sys, springs) = common::chain(6, 500.0, 0.2, 0.15, 0.2);
    for k in 3..sys.positions.len() {
        sys.positions[k] *= 1.3;
    }
    let (h, tolerance) = (0.05, 1e-8);
    let mut results = Vec::new();
    for hessian in HessianStrategy::ALL {
        let settings = SolverSettings {
            hessian,
            tolerance,
            record_history: true,
            ..Default::default()
        };
        let mut sim = common::simulation(
            &sys,
            &springs,
            Some([0.0, -9.81, 0.0]),
            Method::BackwardEuler,
            h,
            settings,
        );
        let stats = sim.step().unwrap();
        assert_ne!(stats.criterion, Criterion::None, "{hessian:?}");
        // No ascent beyond round-off: robust Armijo accepts a change below 1e-12 |g| where the
        // gradient proves progress (the trust region's last step here: +3e-15 of 5 J).
        let energies: Vec<f64> = stats.history.iter().map(|r| r.energy).collect();
        assert!(
            energies
                .windows(2)
                .all(|w| w[1] - w[0] <= 1e-12 * w[0].abs()),
            "{hessian:?}: g rose: {energies:?}"
        );
        results.push((hessian, sim.system().positions.clone()));
    }
    for (hessian, x) in &results[1..] {
        let d = common::max_diff(x, &results[0].1);
        assert!(d < 4.0 * tolerance * h, "{hessian:?} differs by {d:e}");
    }
}

/// A node midway between two fixed ones, on two compressed springs (rest 1.2 m, 1 m apart): the
/// straight configuration is a saddle of `g` whenever the springs' negative transverse
/// stiffness `2k(1 − L/ℓ)` outweighs the inertia. From just off it, the trust region follows
/// the negative curvature out to the buckled minimum at `|y| = √(1.2² − 1)`, where `g` is lower.
#[test]
fn the_trust_region_escapes_a_saddle_along_negative_curvature() {
    let mut sys = optistep::System::new();
    sys.add_node([-1.0, 0.0, 0.0], [0.0; 3], 1.0, true).unwrap();
    sys.add_node([0.0, 1e-4, 0.0], [0.0; 3], 0.01, false)
        .unwrap();
    sys.add_node([1.0, 0.0, 0.0], [0.0; 3], 1.0, true).unwrap();
    let springs = vec![
        optistep::energy::Spring::new(0, 1, 100.0, 1.2),
        optistep::energy::Spring::new(1, 2, 100.0, 1.2),
    ];
    // k(1 − L/ℓ)·2 = −40 N/m against an inertia of m/h² = 1 N/m: strongly indefinite.
    let settings = SolverSettings {
        hessian: HessianStrategy::TrustRegion,
        tolerance: 1e-10,
        max_iterations: 200,
        ..Default::default()
    };
    let mut sim = common::simulation(&sys, &springs, None, Method::BackwardEuler, 0.1, settings);
    let e0 = sim.potential_energy();
    let stats = sim.step().unwrap();
    assert_ne!(stats.criterion, Criterion::None);
    let y = sim.system().positions[4];
    // The step's minimiser balances inertia against the springs just short of the buckled
    // length; the saddle's neighbourhood (|y| ~ 1e-4) is left far behind.
    assert!(y.abs() > 0.5, "y = {y}");
    assert!(
        sim.potential_energy() < 0.1 * e0,
        "{} vs {e0}",
        sim.potential_energy()
    );
}

/// The same two compressed springs, but the free node starts exactly on the line and moves
/// along it: by symmetry the gradient has no transverse component, so CG's Krylov space never
/// sees the transverse negative curvature and the trust region converges to the straight,
/// axially balanced state — a saddle of `g`. Under `saddles = "accept"` the step ends there;
/// under the default `escape` the failed factorisation of `H` at that converged point sends a
/// Lanczos run after its negative curvature, and the step goes on to the buckled minimiser.
/// Checked against `g` written out here independently (`m/(2h²)‖y − ŷ‖² + Σ ½k(ℓ − L)²`): at
/// the escaped answer no perturbation lowers it, at the saddle a transverse one does.
#[test]
fn a_converged_saddle_is_left_along_negative_curvature() {
    use optistep::solver::SaddlePolicy;
    let (m, k, rest, h) = (0.01, 100.0, 1.2, 0.1);
    let v0 = 0.5;
    let mut sys = optistep::System::new();
    sys.add_node([-1.0, 0.0, 0.0], [0.0; 3], 1.0, true).unwrap();
    sys.add_node([0.0, 0.0, 0.0], [v0, 0.0, 0.0], m, false)
        .unwrap();
    sys.add_node([1.0, 0.0, 0.0], [0.0; 3], 1.0, true).unwrap();
    let springs = vec![
        optistep::energy::Spring::new(0, 1, k, rest),
        optistep::energy::Spring::new(1, 2, k, rest),
    ];
    let predictor = [h * v0, 0.0, 0.0];
    let g = |y: [f64; 3]| {
        let inertia: f64 = (0..3).map(|i| (y[i] - predictor[i]).powi(2)).sum::<f64>();
        let spring = |end: f64| {
            let l = ((y[0] - end).powi(2) + y[1] * y[1] + y[2] * y[2]).sqrt();
            0.5 * k * (l - rest).powi(2)
        };
        m / (2.0 * h * h) * inertia + spring(-1.0) + spring(1.0)
    };
    let solve = |saddles| {
        // Only the step-size test ends the step (the check guards it, not the relative
        // gradient test, which the one-node problem would also reach).
        let settings = SolverSettings {
            hessian: HessianStrategy::TrustRegion,
            tolerance: 1e-8,
            gradient_tolerance: 0.0,
            saddles,
            record_history: true,
            ..Default::default()
        };
        let mut sim =
            common::simulation(&sys, &springs, None, Method::BackwardEuler, 0.1, settings);
        let stats = sim.step().unwrap();
        assert_eq!(stats.criterion, Criterion::Step);
        let p = &sim.system().positions;
        ([p[3], p[4], p[5]], stats)
    };
    // Whether some perturbation of size ε (axial, transverse, diagonal) lowers g.
    let lowered = |y: [f64; 3]| {
        let eps = 1e-4;
        let directions = [
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [0.6, 0.8, 0.0],
            [0.0, 0.6, -0.8],
        ];
        directions.iter().any(|u| {
            [-1.0, 1.0].iter().any(|s| {
                let t = [0, 1, 2].map(|i| y[i] + s * eps * u[i]);
                g(t) < g(y) - 1e-12
            })
        })
    };
    let (saddle, kept) = solve(SaddlePolicy::Accept);
    assert_eq!(kept.negative_curvature_steps, 0);
    // On the line to the bit, and a saddle there: a transverse nudge lowers g.
    assert_eq!((saddle[1], saddle[2]), (0.0, 0.0));
    assert!(lowered(saddle), "{saddle:?} is a saddle");
    assert!(kept.history.iter().all(|r| r.negative_curvature.is_none()));
    let (minimum, escaped) = solve(SaddlePolicy::Escape);
    assert_eq!(escaped.negative_curvature_steps, 1);
    // The history marks the escape: one iteration, on transverse curvature of about
    // 2k(1 − L/ℓ) ≈ −40 N/m against the projected preconditioner's inertia of 1 N/m.
    let thetas: Vec<f64> = escaped
        .history
        .iter()
        .filter_map(|r| r.negative_curvature)
        .collect();
    assert_eq!(thetas.len(), 1);
    assert!(thetas[0] < -10.0, "θ = {}", thetas[0]);
    let transverse = minimum[1].hypot(minimum[2]);
    // The buckled minimiser: inertia (1 N/m) holds it a little short of √(1.2² − 1) = 0.66 m.
    assert!(transverse > 0.5 && transverse < 0.67, "{minimum:?}");
    assert!(!lowered(minimum), "{minimum:?} is a minimum");
    assert!(
        g(minimum) < g(saddle) - 1.0,
        "{} against {}",
        g(minimum),
        g(saddle)
    );
    // Its cost: the check's factorisation of H and of the projected Hessian, and the solves
    // of the Lanczos run.
    assert!(escaped.numeric_factorizations >= kept.numeric_factorizations + 2);
}

/// The Levenberg–Marquardt and trust-region strategies converge fast near the solution too: on
/// the stretched chain the gradient falls superlinearly over the last resolved iterations.
#[test]
fn damped_and_trust_region_newton_converge_superlinearly() {
    let (mut sys, springs) = common::chain(6, 500.0, 0.2, 0.15, 0.2);
    for k in 3..sys.positions.len() {
        sys.positions[k] *= 1.3;
    }
    for hessian in [
        HessianStrategy::Levenberg,
        HessianStrategy::TrustRegion,
        HessianStrategy::Progressive,
    ] {
        let settings = SolverSettings {
            hessian,
            tolerance: 1e-12,
            inner_tolerance: 1e-8,
            record_history: true,
            ..Default::default()
        };
        let mut sim = common::simulation(
            &sys,
            &springs,
            Some([0.0, -9.81, 0.0]),
            Method::BackwardEuler,
            0.1,
            settings,
        );
        let stats = sim.step().unwrap();
        let g: Vec<f64> = stats.history.iter().map(|r| r.gradient_norm).collect();
        let resolved: Vec<f64> = g.iter().copied().filter(|&v| v > 1e-9 * g[0]).collect();
        let n = resolved.len();
        assert!(n >= 3, "{hessian:?}: {g:?}");
        let q = (resolved[n - 1] / resolved[n - 2]).ln() / (resolved[n - 2] / resolved[n - 3]).ln();
        assert!(q > 1.5, "{hessian:?}: observed order {q:.2}; {g:?}");
    }
}

/// The benchmark cloth at resolution `n` for `steps` steps, its solver settings changed by
/// `configure` and the iteration history recorded: each step's statistics, the end positions.
fn bench_cloth_run(
    n: usize,
    steps: usize,
    configure: impl Fn(&mut SolverSettings),
) -> (Vec<optistep::solver::StepStats>, Vec<f64>) {
    use optistep::scene::{builtin, Scene};
    let mut scene = Scene::parse(builtin("bench-cloth").unwrap()).unwrap();
    scene.set_resolution(n).unwrap();
    configure(&mut scene.solver);
    scene.solver.record_history = true;
    let mut sim = scene.simulation().unwrap();
    let stats = (0..steps).map(|_| sim.step().unwrap()).collect();
    (stats, sim.system().positions.clone())
}

/// The sum of one count over steps.
fn total(
    stats: &[optistep::solver::StepStats],
    count: fn(&optistep::solver::StepStats) -> usize,
) -> usize {
    stats.iter().map(count).sum()
}

/// A step converged and `g` never rose over its accepted iterates (robust Armijo may accept a
/// change below round-off, 1e-12 |g|) — in the tail a stalled trust region handed back, never
/// above Zhang and Hager's average of the tail's values at the default `nonmonotone`
/// ([`below_the_tail_average`]; at η = 0, the default, that is the previous value).
fn assert_converged_descending(s: &optistep::solver::StepStats) {
    assert_ne!(s.criterion, Criterion::None, "step {}", s.step);
    let e: Vec<f64> = s.history.iter().map(|r| r.energy).collect();
    let tail = handed_back_tail(&s.history).unwrap_or(e.len());
    let rose = e[..tail]
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(
        rose <= 1e-12 * e[0].abs(),
        "g rose by {rose:e} in step {}",
        s.step
    );
    below_the_tail_average(&s.history, SolverSettings::default().nonmonotone);
}

/// Where the iterations a stalled trust region handed back begin: after the last trust-region
/// one (`None` if the step had none, or ended on one).
fn handed_back_tail(history: &[optistep::solver::IterationRecord]) -> Option<usize> {
    let last = history.iter().rposition(|r| r.trust_region.is_some())?;
    (last + 1 < history.len()).then_some(last + 1)
}

/// Every `g` of the handed-back tail lies below Zhang and Hager's average of the tail's
/// values before it, `C ← (η Q C + g) / (η Q + 1)`, `Q ← η Q + 1`, from `C = g` where the tail
/// began (1e-12 |g| of round-off allowed). Returns how many rose from their predecessor.
fn below_the_tail_average(history: &[optistep::solver::IterationRecord], eta: f64) -> usize {
    let Some(start) = handed_back_tail(history) else {
        return 0;
    };
    let (mut c, mut q) = (history[start - 1].energy, 1.0);
    let mut previous = c;
    let mut rises = 0;
    for r in &history[start..] {
        let g = r.energy;
        assert!(
            g <= c + 1e-12 * c.abs(),
            "g = {g} above the tail's average {c}"
        );
        rises += usize::from(g > previous);
        previous = g;
        let q1 = eta * q + 1.0;
        c = (eta * q * c + g) / q1;
        q = q1;
    }
    rises
}

/// `progressive` never shifts: on a buckling cloth (compressed springs, an indefinite true
/// Hessian) each iteration factorises either the true Hessian or the projected one, never
/// `H + μM`; once the true one fails it is not tried again until a full step near convergence,
/// so only those retries cost a second factorisation; `g` never rises, and the cloth stays
/// with `adaptive`'s.
#[test]
fn progressive_newton_never_shifts_and_retries_the_true_hessian_only_near_the_end() {
    let run = |hessian| bench_cloth_run(32, 30, |s| s.hessian = hessian);
    let (progressive, x) = run(HessianStrategy::Progressive);
    let (adaptive, x_adaptive) = run(HessianStrategy::Adaptive);
    assert_eq!(total(&progressive, |s| s.regularizations), 0);
    let projected = total(&progressive, |s| s.projections);
    assert!(
        projected > 0,
        "the cloth buckles: some iterations must project"
    );
    // Every factorisation is one iteration's, plus one per failed attempt at the true Hessian,
    // and such attempts follow only a full step within 100 tolerances (or a step's start).
    let (its, facts) = (
        total(&progressive, |s| s.newton_iterations),
        total(&progressive, |s| s.numeric_factorizations),
    );
    assert!(
        facts < its + projected,
        "{facts} factorisations for {its} iterations"
    );
    progressive
        .iter()
        .chain(&adaptive)
        .for_each(assert_converged_descending);
    // A buckling cloth may pick another of its nearly equal minima; over 30 steps the two
    // stay within a few millimetres.
    let d = common::max_diff(&x, &x_adaptive);
    assert!(d < 5e-3, "{d:e}");
}

/// Chord steps (`reuse_factor`): after a full Newton step up to N iterations solve with its
/// factor instead of assembling and factorising; every iteration either factorises or reuses,
/// `g` never rises, the steps end where plain Newton's end (within the criterion), and the
/// benchmark cloth pays fewer factorisations for them.
#[test]
fn chord_steps_reuse_the_factor_and_end_at_the_same_steps() {
    let tolerance = 1e-7;
    let run = |reuse| {
        bench_cloth_run(24, 8, |s| {
            s.tolerance = tolerance;
            s.reuse_factor = reuse;
            // adaptive's own iterations only (the trust region reuses its factor its own way)
            s.trust_region_after = Some(0);
        })
    };
    let (plain, x_plain) = run(0);
    let (chord, x_chord) = run(3);
    assert_eq!(total(&plain, |s| s.reused_factorizations), 0);
    assert!(total(&chord, |s| s.reused_factorizations) > 0);
    for s in &chord {
        assert_converged_descending(s);
        // An iteration factorises (once, or more while shifting) or reuses; none does neither.
        assert!(s.newton_iterations <= s.numeric_factorizations + s.reused_factorizations);
    }
    assert!(
        total(&chord, |s| s.numeric_factorizations) < total(&plain, |s| s.numeric_factorizations),
        "chord steps must save factorisations"
    );
    // Both converge each step to ‖Δx‖∞/h < 1e-7 m/s, i.e. within ~tolerance·h of the step's
    // minimiser: over 8 steps (h = 1/60 s) they agree to that (measured 1.4e-11 m).
    let d = common::max_diff(&x_plain, &x_chord);
    assert!(d < tolerance / 60.0, "{d:e}");
}

/// The warm start does cheap quasi-Newton iterations before Newton, counted apart from Newton's,
/// and the step still ends where Newton alone ends (within the criterion).
#[test]
fn the_warm_start_counts_apart_and_ends_at_the_same_step() {
    let mut scene =
        optistep::scene::Scene::parse(optistep::scene::builtin("bench-cloth").unwrap()).unwrap();
    scene.set_resolution(10).unwrap();
    let tolerance = scene.solver.tolerance;
    let run = |warm_start: usize| {
        let settings = SolverSettings {
            warm_start,
            tolerance: 1e-9,
            ..scene.solver.clone()
        };
        let mut sim = scene
            .simulation_with(scene.method, scene.dt, &settings)
            .unwrap();
        let (mut warm, mut newton) = (0, 0);
        for _ in 0..5 {
            let s = sim.step().unwrap();
            warm += s.warm_start_iterations;
            newton += s.newton_iterations;
        }
        (sim.system().positions.clone(), warm, newton)
    };
    let (plain, w0, n0) = run(0);
    let (warmed, w5, n5) = run(5);
    assert_eq!(w0, 0);
    assert!(w5 > 0 && n5 > 0, "warm {w5}, newton {n5}");
    assert!(
        n5 <= n0 + 5,
        "the warm start cost Newton iterations: {n5} vs {n0}"
    );
    assert!(common::max_diff(&plain, &warmed) < 1e-6 * tolerance.max(1.0));
}

/// Nested dissection is only another order of the same elimination: the same steps to
/// round-off, with a factor of its own size.
#[test]
fn nested_dissection_gives_the_same_steps() {
    let mut scene =
        optistep::scene::Scene::parse(optistep::scene::builtin("bench-cloth").unwrap()).unwrap();
    scene.set_resolution(16).unwrap();
    let run = |ordering| {
        let settings = SolverSettings {
            ordering,
            ..scene.solver.clone()
        };
        let mut sim = scene
            .simulation_with(scene.method, scene.dt, &settings)
            .unwrap();
        for _ in 0..3 {
            sim.step().unwrap();
        }
        let cache = sim.newton_cache();
        let nnz = cache.sizes().unwrap().2;
        // The order the cache reports reproduces its analysis (what `export-hessian` times).
        let (col_ptr, row_idx, _) = cache.hessian().unwrap();
        let again = optistep::solver::linear::SparseCholesky::analyse_ordered(
            col_ptr.len() - 1,
            col_ptr,
            row_idx,
            optistep::solver::linear::Parallelism::Sequential,
            cache.elimination_order(),
        )
        .unwrap();
        assert_eq!(again.factor_nnz(), nnz);
        let ordered = cache.elimination_order().is_some();
        (sim.system().positions.clone(), nnz, ordered)
    };
    use optistep::solver::ordering::Ordering;
    let (amd, nnz_amd, amd_ordered) = run(Ordering::Amd);
    let (nd, nnz_nd, nd_ordered) = run(Ordering::NestedDissection);
    assert!(!amd_ordered && nd_ordered);
    assert_ne!(nnz_amd, nnz_nd);
    assert!(
        common::max_diff(&amd, &nd) < 1e-9,
        "{:e}",
        common::max_diff(&amd, &nd)
    );
}

/// A term that fails from its `after`-th evaluation on (as a Python callback that raises):
/// NaN from `energy`, and `failure()` says why.
struct FailsAfter {
    after: usize,
    calls: std::sync::atomic::AtomicUsize,
}

impl optistep::energy::Energy for FailsAfter {
    fn name(&self) -> &str {
        "fails-after"
    }
    fn energy(&self, _x: &[f64]) -> f64 {
        let n = self.calls.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        if n >= self.after {
            f64::NAN
        } else {
            0.0
        }
    }
    fn add_gradient(&self, _x: &[f64], _grad: &mut [f64]) {}
    fn add_hessian(
        &self,
        _x: &[f64],
        _mode: optistep::energy::HessianMode,
        _out: &mut optistep::energy::HessianTriplets,
    ) {
    }
    fn failure(&self) -> Option<String> {
        (self.calls.load(std::sync::atomic::Ordering::SeqCst) > self.after)
            .then(|| "the callback raised".to_string())
    }
}

/// A failing term stops the step with its own message and leaves the state where it was —
/// its NaN is never taken for a step that was too long.
#[test]
fn a_failing_term_stops_the_step_with_its_message_and_the_state_intact() {
    for after in [0, 1, 3, 7] {
        let (sys, springs) = common::chain(4, 100.0, 0.5, 0.1, 0.2);
        let mut energy = common::energy(&sys, &springs, Some([0.0, -9.81, 0.0]));
        energy.push(FailsAfter {
            after,
            calls: Default::default(),
        });
        let mut sim = optistep::Simulation::new(
            sys,
            energy,
            Method::BackwardEuler,
            0.01,
            SolverSettings::default(),
        )
        .unwrap();
        let start = sim.system().positions.clone();
        let mut failed = None;
        for _ in 0..5 {
            let before = (sim.system().positions.clone(), sim.steps_taken());
            match sim.step() {
                Ok(_) => {}
                Err(e) => {
                    failed = Some((e, before));
                    break;
                }
            }
        }
        let (e, (x, taken)) = failed.expect("the term failed within five steps");
        assert!(
            matches!(&e, optistep::StepError::Energy { message, .. } if message == "the callback raised"),
            "after {after}: {e}"
        );
        assert_eq!(sim.steps_taken(), taken);
        assert_eq!(sim.system().positions, x);
        if after == 0 {
            assert_eq!(x, start);
        }
    }
}

/// The per-iteration history accounts for the whole step: one record per Newton iteration, and
/// its factorisations (failed ones included) and inner iterations sum to the step's counts. On
/// the buckling cloth some iterations retry with a shift, and some steps run long enough to be
/// handed to the trust region: exactly those records carry its exit and radius and all of the
/// inner iterations. Nothing bounds a step here (no barrier, no `max_step`): every step bound
/// is 1 and no accepted length exceeds it.
#[test]
fn the_iteration_history_accounts_for_every_factorisation() {
    let (stats, _) = bench_cloth_run(32, 10, |_| {});
    for s in &stats {
        assert_eq!(s.history.len(), s.newton_iterations, "step {}", s.step);
        let recorded: usize = s.history.iter().map(|r| r.factorizations).sum();
        assert_eq!(recorded, s.numeric_factorizations, "step {}", s.step);
        let inner: usize = s.history.iter().map(|r| r.inner_iterations).sum();
        assert_eq!(inner, s.inner_iterations, "step {}", s.step);
        assert!(s.history.iter().all(|r| r.shift >= 0.0));
        for r in &s.history {
            assert_eq!(r.step_bound, 1.0, "step {}", s.step);
            assert!(r.step_length > 0.0 && r.step_length <= r.step_bound);
            assert_eq!(r.trust_region.is_some(), r.inner_iterations > 0);
            if let Some((_, radius)) = r.trust_region {
                // Infinite only before the simulation's first region is sized.
                assert!(radius > 0.0, "step {}", s.step);
            }
        }
    }
    let records = || stats.iter().flat_map(|s| &s.history);
    assert!(records().any(|r| r.factorizations > 1));
    assert!(records().any(|r| r.shift > 0.0));
    assert!(records().any(|r| r.trust_region.is_some()));
}

/// `trust_region_after = K`: `adaptive` hands a step over to the trust region after K
/// iterations. Steps that converge within K never run an inner iteration, longer ones do;
/// every step converges with `g` never rising; on the buckling cloth the longest step gets
/// shorter than `adaptive`'s alone (its shifted iterations wander, the trust region follows
/// negative curvature); and the cloth stays with `adaptive`'s within a few millimetres. Both
/// under the μ ladder (`modification = "shift"`), whose wandering the hand-over was made for:
/// with the default modified Cholesky `adaptive` alone takes 9 iterations at most here.
#[test]
fn a_long_adaptive_step_hands_over_to_the_trust_region() {
    use optistep::solver::Modification;
    let k = 4;
    // With the f64 preconditioner: the f32 one takes other wrinkles (its longest step is 29).
    let (hybrid, x) = bench_cloth_run(32, 30, |s| {
        s.trust_region_after = Some(k);
        s.preconditioner_precision = optistep::solver::Precision::Double;
        s.modification = Modification::Shift;
    });
    let (adaptive, x_adaptive) = bench_cloth_run(32, 30, |s| {
        s.trust_region_after = Some(0);
        s.modification = Modification::Shift;
    });
    for s in &hybrid {
        assert_converged_descending(s);
        if s.newton_iterations <= k {
            assert_eq!(s.inner_iterations, 0, "step {}", s.step);
        }
    }
    assert!(hybrid.iter().any(|s| s.inner_iterations > 0));
    assert_eq!(total(&adaptive, |s| s.inner_iterations), 0);
    let longest = |stats: &[optistep::solver::StepStats]| {
        stats.iter().map(|s| s.newton_iterations).max().unwrap()
    };
    eprintln!(
        "longest: hybrid {} adaptive {}",
        longest(&hybrid),
        longest(&adaptive)
    );
    assert!(
        2 * longest(&hybrid) <= longest(&adaptive),
        "longest step {} against adaptive's {}",
        longest(&hybrid),
        longest(&adaptive)
    );
    // Both converge every step, on a buckling cloth that may pick another of its nearly equal
    // minima: 5.8 mm apart after 30 steps (3.1 mm with `saddles = "accept"`, where the
    // hybrid's step 8 ends at a saddle instead of buckling there).
    let d = common::max_diff(&x, &x_adaptive);
    eprintln!("d {d:e}");
    assert!(d < 1e-2, "{d:e}");
}

/// `preconditioner_precision = "single"`: the trust region's preconditioner factorised in f32.
/// CG still runs on the f64 Hessian, so the steps converge to the same tolerance and the cloth
/// ends where the f64 preconditioner's run does, with about as many inner iterations (an f32
/// factor of a well-conditioned matrix preconditions as well as the f64 one). Where f32
/// cannot resolve the projected Hessian — a 1e10 N/m spring on a 1 g node, κ ≈ 1e9 ≫ 1/ε₃₂,
/// on which an f32 Cholesky loses every digit of the second pivot — the factorisation stays in
/// f64, and the run is the f64 run bit for bit.
#[test]
fn a_single_precision_preconditioner_gives_the_same_steps() {
    let tr = |p: optistep::solver::Precision| {
        move |s: &mut SolverSettings| {
            s.hessian = HessianStrategy::TrustRegion;
            s.preconditioner = optistep::solver::Preconditioner::Projected;
            s.preconditioner_precision = p;
        }
    };
    use optistep::solver::Precision::{Double, Single};
    // 8 steps at N = 24: the cloth falls and swings, before it buckles (between steps 8 and
    // 12, where runs that differ by round-off pick different wrinkles: `adaptive` and the
    // trust region end 1e-3 m apart by step 12).
    let (double, x_double) = bench_cloth_run(24, 8, tr(Double));
    let (single, x_single) = bench_cloth_run(24, 8, tr(Single));
    for s in &single {
        assert_converged_descending(s);
    }
    let d = common::max_diff(&x_single, &x_double);
    // Each step converges to ‖Δx‖∞ < 1e-5 m/s · h ≈ 1.7e-7 m; eight of them. (Measured:
    // 5e-15, Newton's last iterations make both runs exact to round-off.)
    assert!(d < 8.0 * 1.7e-7, "{d:e}");
    assert!(d > 0.0, "identical: the f32 factor was not used");
    let (inner_d, inner_s) = (
        total(&double, |s| s.inner_iterations),
        total(&single, |s| s.inner_iterations),
    );
    eprintln!("inner: double {inner_d} single {inner_s}");
    assert!(
        10 * inner_s <= 12 * inner_d,
        "inner iterations: single {inner_s} double {inner_d}"
    );

    let run = |p: optistep::solver::Precision| {
        let mut sys = optistep::System::new();
        sys.add_node([0.0; 3], [0.0; 3], 1.0, true).unwrap();
        sys.add_node([0.6, 0.8, 0.0], [0.3, -0.2, 0.1], 1e-3, false)
            .unwrap();
        let springs = vec![optistep::energy::Spring::new(0, 1, 1e10, 0.999)];
        let settings = SolverSettings {
            hessian: HessianStrategy::TrustRegion,
            preconditioner_precision: p,
            tolerance: 1e-6,
            ..Default::default()
        };
        let mut sim = common::simulation(
            &sys,
            &springs,
            Some([0.0, -9.81, 0.0]),
            Method::BackwardEuler,
            0.01,
            settings,
        );
        let stats: Vec<_> = (0..5).map(|_| sim.step().unwrap()).collect();
        (stats, sim.system().positions.clone())
    };
    let ((double, x_double), (single, x_single)) = (run(Double), run(Single));
    assert_eq!(x_single, x_double);
    assert_eq!(
        total(&single, |s| s.numeric_factorizations),
        total(&double, |s| s.numeric_factorizations)
    );
}

/// `preconditioner = "exact"`: each refactorisation of the trust region's preconditioner tries
/// the exact Hessian first; where it factorises, `P = H`, CG converges in one iteration and
/// the step is Newton's. On a zigzag chain whose springs are all compressed (rest lengths 1.3×
/// their lengths, so every spring's element Hessian has the negative transverse eigenvalue
/// `k (1 − L/l)` and the projected Hessian is not `H`) but whose inertia `M/h² = 1e4 N/m`
/// outweighs their `0.3 k = 900 N/m` (so `H` is positive definite), one iteration of the trust region
/// with the exact preconditioner takes one CG iteration and lands where one iteration of exact
/// Newton does, to round-off; with the projected preconditioner CG stops at its forcing term,
/// short of Newton's step.
#[test]
fn the_exact_preconditioner_makes_the_trust_region_step_newtons() {
    use optistep::solver::{Preconditioner, UnconvergedPolicy};
    let mut sys = optistep::System::new();
    let n = 8;
    for i in 0..n {
        let t = i as f64;
        let x = [0.1 * t, 0.04 * (i % 2) as f64, 0.01 * t * t];
        let v = [0.1 * (0.7 * t).sin(), -0.2, 0.1 * (1.3 * t).cos()];
        sys.add_node(x, v, 1.0, i == 0).unwrap();
    }
    let length = |a: usize, b: usize| {
        let (p, q) = (
            &sys.positions[3 * a..3 * a + 3],
            &sys.positions[3 * b..3 * b + 3],
        );
        (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>().sqrt()
    };
    let springs: Vec<_> = (0..n - 1)
        .map(|i| (i, i + 1))
        .chain((0..n - 2).map(|i| (i, i + 2)))
        .map(|(a, b)| optistep::energy::Spring::new(a, b, 3000.0, 1.3 * length(a, b)))
        .collect();
    let one_iteration = |hessian, preconditioner| {
        let settings = SolverSettings {
            hessian,
            preconditioner,
            max_iterations: 1,
            on_unconverged: UnconvergedPolicy::Accept,
            ..Default::default()
        };
        let mut sim = common::simulation(
            &sys,
            &springs,
            Some([0.0, -9.81, 0.0]),
            Method::BackwardEuler,
            0.01,
            settings,
        );
        let stats = sim.step().unwrap();
        assert_eq!(stats.newton_iterations, 1);
        (stats, sim.system().positions.clone())
    };
    let (exact, x_exact) = one_iteration(HessianStrategy::TrustRegion, Preconditioner::Exact);
    let (_, x_projected) = one_iteration(HessianStrategy::TrustRegion, Preconditioner::Projected);
    let (_, x_newton) = one_iteration(HessianStrategy::Exact, Preconditioner::Projected);
    assert_eq!(exact.inner_iterations, 1);
    let step = common::max_diff(&x_newton, &sys.positions);
    let (d_exact, d_projected) = (
        common::max_diff(&x_exact, &x_newton),
        common::max_diff(&x_projected, &x_newton),
    );
    eprintln!("step {step:e}: exact {d_exact:e} projected {d_projected:e} from Newton's");
    // Round-off of a solve on positions ~1 m.
    assert!(d_exact < 1e-12, "{d_exact:e}");
    assert!(d_projected > 1e-3 * step, "{d_projected:e} of {step:e}");
}

/// `trust_region_after = K`: a trust region that stalls — 4K iterations that do not halve the
/// smallest `‖∇g‖∞` since the hand-over — hands the step back to adaptive. On the 1e8 N/m chain
/// at h = 0.05 s (k h²/m = 2.5e7) the trust region's inexact steps crawl with `|∇g| ≈ 1e2`;
/// without the rule its longest step took 93 iterations (the exact preconditioner's reached
/// the cap), against 57 for adaptive alone. With it (measured: 68 and 67) the hybrid's longest
/// step stays within adaptive's plus the K iterations before the hand-over and the 4K of the
/// stall window.
#[test]
fn a_stalled_trust_region_hands_the_step_back() {
    let k = 4;
    let longest = |after: usize, preconditioner| {
        let mut sim = stiff_chain(SolverSettings {
            trust_region_after: Some(after),
            preconditioner,
            record_history: true,
            ..Default::default()
        });
        (0..40)
            .map(|_| {
                let s = sim.step().unwrap_or_else(|e| panic!("{e}"));
                assert_converged_descending(&s);
                s.newton_iterations
            })
            .max()
            .unwrap()
    };
    use optistep::solver::Preconditioner::{Exact, Projected};
    let adaptive = longest(0, Projected);
    for p in [Projected, Exact] {
        let hybrid = longest(k, p);
        eprintln!("longest step: hybrid ({p:?}) {hybrid}, adaptive {adaptive}");
        assert!(
            hybrid <= adaptive + k + 4 * k,
            "{p:?}: longest step {hybrid} against adaptive's {adaptive}"
        );
    }
}

/// `trust_region_after`: a trust-region direction along which the line search finds no
/// decrease (near convergence, where a loosely solved step's decrease is below round-off)
/// hands the rest of the step back to exact Newton instead of failing it. Cloth-sphere at 48²
/// under `trust_region_after = 4` with the f32 preconditioner failed so at step 11 on the
/// machine this was measured on (|∇g| 7e-5, slope −1e-10); every step converges now.
#[test]
fn the_hybrid_hands_a_stalled_step_back_to_newton() {
    use optistep::scene::{builtin, Scene};
    let mut scene = Scene::parse(builtin("cloth-sphere").unwrap()).unwrap();
    scene.set_resolution(48).unwrap();
    scene.solver.trust_region_after = Some(4);
    scene.solver.preconditioner = optistep::solver::Preconditioner::Projected;
    scene.solver.preconditioner_precision = optistep::solver::Precision::Single;
    scene.solver.max_iterations = 100;
    let mut sim = scene.simulation().unwrap();
    for step in 1..=11 {
        let s = sim.step().unwrap_or_else(|e| panic!("{e}"));
        assert_ne!(s.criterion, Criterion::None, "step {step}");
    }
}

/// `tension = "mixed"` on the 1e8 N/m chain (h = 0.05 s, released stretched, one node
/// kicked): the tension carried across iterations and steps keeps the straight Newton steps
/// from counting their spurious stretch `O(‖dx‖²/ℓ)` times k. Measured 2026-12-17: 136
/// iterations over the 40 steps (longest 6) against the primal 659 (longest 68). Same steps:
/// both converge every step with g descending and end within the tolerance's reach.
#[test]
fn the_mixed_tension_follows_stiff_springs_in_a_fraction_of_the_iterations() {
    use optistep::solver::Tension;
    let run = |tension| {
        let mut sim = stiff_chain(SolverSettings {
            tension,
            record_history: true,
            ..Default::default()
        });
        let its: Vec<usize> = (0..40)
            .map(|_| {
                let s = sim.step().unwrap_or_else(|e| panic!("{tension:?}: {e}"));
                assert_converged_descending(&s);
                s.newton_iterations
            })
            .collect();
        (its, sim.system().positions.clone())
    };
    let (primal, x_primal) = run(Tension::Primal);
    let (mixed, x_mixed) = run(Tension::Mixed);
    let total = |its: &[usize]| its.iter().sum::<usize>();
    eprintln!("iterations: primal {primal:?}, mixed {mixed:?}");
    assert!(
        3 * total(&mixed) <= total(&primal),
        "mixed {} against primal {} iterations",
        total(&mixed),
        total(&primal)
    );
    assert!(mixed.iter().all(|&n| n <= 10), "mixed: {mixed:?}");
    let gap = x_primal
        .iter()
        .zip(&x_mixed)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    eprintln!("largest position difference after 40 steps: {gap:e} m");
    assert!(gap < 1e-6, "{gap:e} m");
}

/// Counts what the solver asks of a term under the mixed formulation, on a quartic well
/// `E = Σ (xᵢ − 1)⁴` whose Newton iterations converge linearly far from it (ratio ⅔), so a
/// step from rest takes more than eight.
struct Probe {
    advances: std::sync::Arc<std::sync::atomic::AtomicUsize>,
    dropped: std::sync::Arc<std::sync::atomic::AtomicBool>,
    /// advances counted when the term was told to release its forces (`usize::MAX`: never)
    released_after: std::sync::Arc<std::sync::atomic::AtomicUsize>,
}

impl optistep::energy::Energy for Probe {
    fn name(&self) -> &str {
        "probe"
    }
    fn energy(&self, x: &[f64]) -> f64 {
        x.iter().map(|v| (v - 1.0).powi(4)).sum()
    }
    fn add_gradient(&self, x: &[f64], grad: &mut [f64]) {
        for (g, v) in grad.iter_mut().zip(x) {
            *g += 4.0 * (v - 1.0).powi(3);
        }
    }
    fn add_hessian(
        &self,
        x: &[f64],
        _mode: optistep::energy::HessianMode,
        out: &mut optistep::energy::HessianTriplets,
    ) {
        for (i, v) in x.iter().enumerate() {
            out.push(i, i, 12.0 * (v - 1.0).powi(2));
        }
    }
    fn carry_forces(&self, on: bool) {
        if !on {
            self.dropped
                .store(true, std::sync::atomic::Ordering::Relaxed);
        }
    }
    fn advance_forces(&self, _x: &[f64], _dx: &[f64], _alpha: f64) {
        self.advances
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    }
    fn release_forces(&self) {
        let n = self.advances.load(std::sync::atomic::Ordering::Relaxed);
        self.released_after
            .store(n, std::sync::atomic::Ordering::Relaxed);
    }
}

/// `tension = "mixed"`: the carried forces move along every accepted step; a step still
/// unconverged after eight iterations tells the terms once, at the eighth acceptance, to
/// release theirs (springs take primal directions for the rest, membranes keep their stress),
/// and the next step carries again. The primal formulation never advances them.
#[test]
fn a_long_mixed_step_releases_the_carried_forces_after_eight_iterations() {
    use optistep::solver::Tension;
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    use std::sync::Arc;
    for tension in Tension::ALL {
        let mut sys = optistep::System::new();
        sys.add_node([-20.0, 0.0, 0.0], [0.0; 3], 1e-3, false)
            .unwrap();
        let (advances, dropped, released_after) = (
            Arc::new(AtomicUsize::new(0)),
            Arc::new(AtomicBool::new(false)),
            Arc::new(AtomicUsize::new(usize::MAX)),
        );
        let mut energy = optistep::energy::EnergySet::new();
        energy.push(Probe {
            advances: advances.clone(),
            dropped: dropped.clone(),
            released_after: released_after.clone(),
        });
        let settings = SolverSettings {
            tension,
            trust_region_after: Some(0),
            ..Default::default()
        };
        let mut sim =
            optistep::Simulation::new(sys, energy, Method::BackwardEuler, 0.1, settings).unwrap();
        for step in 1..=2 {
            advances.store(0, Ordering::Relaxed);
            dropped.store(false, Ordering::Relaxed);
            released_after.store(usize::MAX, Ordering::Relaxed);
            let s = sim.step().unwrap_or_else(|e| panic!("{e}"));
            assert_ne!(s.criterion, Criterion::None);
            let (advanced, was_dropped, released) = (
                advances.load(Ordering::Relaxed),
                dropped.load(Ordering::Relaxed),
                released_after.load(Ordering::Relaxed),
            );
            eprintln!(
                "{tension:?} step {step}: {} iterations, {advanced} advances, dropped {was_dropped}",
                s.newton_iterations
            );
            match tension {
                // Primal: the simulation switches carrying off at every step's start.
                Tension::Primal => {
                    assert!(advanced == 0 && was_dropped && released == usize::MAX)
                }
                Tension::Mixed if s.newton_iterations > 8 => {
                    // Iterations 1–7 advance, the eighth's acceptance releases, and every
                    // accepted step advances what is still carried.
                    assert_eq!(released, 7, "step {step}");
                    assert_eq!(advanced, s.newton_iterations, "step {step}");
                    assert!(!was_dropped, "step {step}");
                }
                Tension::Mixed => {
                    assert_eq!(advanced, s.newton_iterations, "step {step}");
                    assert!(!was_dropped && released == usize::MAX, "step {step}");
                }
            }
        }
    }
}

/// The per-term model fidelity is recorded for every accepted iteration, every term named.
/// The inertia is quadratic, so an iteration's decrease of `g` falls short of its exact
/// second-order model's by the terms' summed gaps: on the benchmark cloth's converging steps
/// that shortfall is ≤ 5 % of the decrease (ρ ≥ 0.95; 2 % measured at iteration 2, 4e-4 at
/// iteration 3), and shrinks faster than the decrease as the steps shorten (a gap of higher
/// order). A model with a dropped ½ or a wrong curvature has a second-order gap and fails it.
#[test]
fn model_fidelity_is_recorded_and_holds_at_the_end_of_a_step() {
    let (stats, _) = bench_cloth_run(16, 6, |s| s.record_model_fidelity = true);
    for s in &stats {
        assert_eq!(s.model_fidelity.len(), s.history.len(), "step {}", s.step);
        let names: Vec<&str> = s.model_fidelity[0]
            .terms
            .iter()
            .map(|t| t.name.as_str())
            .collect();
        assert!(
            names.contains(&"springs") && names.contains(&"gravity"),
            "{names:?}"
        );
        assert_eq!(
            s.model_fidelity.last().unwrap().iteration,
            s.newton_iterations
        );
        // (decrease of g, shortfall) per iteration after the first, above g's round-off.
        let ratios: Vec<f64> = (1..s.history.len())
            .filter_map(|k| {
                let decrease = s.history[k - 1].energy - s.history[k].energy;
                let shortfall = s.model_fidelity[k].shortfall();
                (decrease > 1e-10 * s.history[k].energy.abs()).then_some(shortfall.abs() / decrease)
            })
            .collect();
        assert!(
            ratios.iter().all(|&r| r <= 0.05),
            "step {}: {ratios:?}",
            s.step
        );
        assert!(
            ratios.windows(2).all(|w| w[1] < 0.1 * w[0]),
            "step {}: {ratios:?}",
            s.step
        );
        // The first iteration's long step is where the springs' nonlinearity shows: from
        // step 2 on their model is off by 2–5 % (2026-12-21), a gap no exact model has.
        if s.step >= 2 {
            let springs = &s.model_fidelity[0].terms[0];
            assert_eq!(springs.name, "springs");
            assert!(
                springs.gap().abs() > 1e-3 * springs.actual.abs(),
                "step {}: {springs:?}",
                s.step
            );
        }
    }
}

/// Every value a setting accepts runs, and the first value past each numeric bound is refused
/// by name: a bound that validation and the solver disagree on shows here — an
/// `inner_tolerance` of 0.5 once passed validation (then `(0, 1)`) and panicked in the forcing
/// term's `clamp(0.5, 0.1)`. Three steps of the drape over a sphere (springs, bending,
/// barrier contact, friction) and of the membrane cloth under every strategy, with each
/// preconditioner, precision, modification and tension, and each value of the other
/// choices; each run must converge.
#[test]
fn every_accepted_setting_runs_and_the_first_refused_value_is_named() {
    use optistep::scene::{builtin, Scene};
    use optistep::solver::ordering::Ordering;
    use optistep::solver::{
        Filter, InitialGuess, Modification, Precision, Preconditioner, Tension,
    };
    let run = |name: &str, resolution: usize, configure: &dyn Fn(&mut SolverSettings)| {
        let mut scene = Scene::parse(builtin(name).unwrap()).unwrap();
        scene.set_resolution(resolution).unwrap();
        // Each setting alone, without a second attempt by the fallback (but with each
        // fallback as one of the settings).
        scene.solver.fallback = None;
        configure(&mut scene.solver);
        scene.solver.validate().unwrap();
        let mut sim = scene.simulation().unwrap();
        (0..3).try_for_each(|_| sim.step().map(|_| ()).map_err(|e| e.to_string()))
    };
    type Configure = Box<dyn Fn(&mut SolverSettings)>;
    type Edit = fn(&mut SolverSettings);
    let mut combinations: Vec<(String, Configure)> = Vec::new();
    for hessian in HessianStrategy::ALL {
        for preconditioner in Preconditioner::ALL {
            for precision in Precision::ALL {
                for modification in Modification::ALL {
                    // `project` is `adaptive`'s alone (an error elsewhere, checked below).
                    if !modification.acts_under(hessian) {
                        continue;
                    }
                    for tension in Tension::ALL {
                        combinations.push((
                            format!("{hessian:?} {preconditioner:?} {precision:?} {modification:?} {tension:?}"),
                            Box::new(move |s: &mut SolverSettings| {
                                s.hessian = hessian;
                                s.preconditioner = preconditioner;
                                s.preconditioner_precision = precision;
                                s.modification = modification;
                                s.tension = tension;
                            }),
                        ));
                    }
                }
            }
        }
    }
    for kind in LineSearchKind::ALL {
        combinations.push((format!("{kind:?}"), Box::new(move |s| s.line_search = kind)));
    }
    for filter in Filter::ALL {
        combinations.push((format!("{filter:?}"), Box::new(move |s| s.filter = filter)));
    }
    for ordering in Ordering::ALL {
        combinations.push((
            format!("{ordering:?}"),
            Box::new(move |s| s.ordering = ordering),
        ));
    }
    for fallback in HessianStrategy::ALL {
        combinations.push((
            format!("fallback {fallback:?}"),
            Box::new(move |s| s.fallback = Some(fallback)),
        ));
    }
    for guess in InitialGuess::ALL {
        combinations.push((
            format!("{guess:?}"),
            Box::new(move |s| s.initial_guess = guess),
        ));
    }
    // The ends of each numeric range (0.1 is the largest forcing term).
    let edges: [(&str, Edit); 9] = [
        ("inner_tolerance = 0.1", |s| {
            s.hessian = HessianStrategy::TrustRegion;
            s.inner_tolerance = 0.1;
        }),
        ("inner_tolerance = 1e-300", |s| {
            s.hessian = HessianStrategy::TrustRegion;
            s.inner_tolerance = 1e-300;
        }),
        ("refactor_after = 1", |s| {
            s.hessian = HessianStrategy::TrustRegion;
            s.refactor_after = 1;
        }),
        ("trust_region_after = 1", |s| s.trust_region_after = Some(1)),
        ("warm_start = 1", |s| s.warm_start = 1),
        ("reuse_factor = 1", |s| s.reuse_factor = 1),
        ("tolerance = 1e300", |s| s.tolerance = 1e300),
        ("gradient_tolerance = 0", |s| s.gradient_tolerance = 0.0),
        ("max_step = 1 m", |s| s.max_step = Some(1.0)),
    ];
    for (name, f) in edges {
        combinations.push((name.into(), Box::new(f)));
    }
    for (scene, resolution) in [("cloth-sphere", 6), ("stiff-cloth", 6)] {
        for (label, configure) in &combinations {
            if let Err(e) = run(scene, resolution, configure.as_ref()) {
                panic!("{scene}, {label}: {e}");
            }
        }
    }
    // Just past each bound: refused, naming the field.
    let refused: [(&str, Edit); 7] = [
        ("solver.inner_tolerance", |s| {
            s.inner_tolerance = 0.1 * (1.0 + f64::EPSILON)
        }),
        ("solver.modification", |s| {
            s.hessian = HessianStrategy::Exact;
            s.modification = Modification::Project;
        }),
        ("solver.inner_tolerance", |s| s.inner_tolerance = 0.0),
        ("solver.refactor_after", |s| s.refactor_after = 0),
        ("solver.max_iterations", |s| s.max_iterations = 0),
        ("solver.tolerance", |s| s.tolerance = 0.0),
        ("solver.max_step", |s| s.max_step = Some(0.0)),
    ];
    for (field, f) in refused {
        let mut s = SolverSettings::default();
        f(&mut s);
        let e = s.validate().expect_err(field).to_string();
        assert!(e.starts_with(field), "{field}: {e}");
    }
}

/// The step-size test is confirmed by the estimate of the exact Newton step: where a loosely
/// solved trust-region step (forcing term 0.1, a factor reused for up to 10 CG iterations)
/// passes the test while the estimate does not, the step goes on, and every step ends on an
/// iteration whose estimate passes as well. On the benchmark cloth at N = 16 the estimate
/// refuses one such step in 20 (2026-12-21); with the refusal ignored that step ends there.
#[test]
fn a_step_ends_only_where_the_newton_estimate_confirms_the_test() {
    let configure = |s: &mut SolverSettings| {
        s.hessian = HessianStrategy::TrustRegion;
        s.preconditioner = optistep::solver::Preconditioner::Exact;
        s.preconditioner_precision = optistep::solver::Precision::Double;
        s.inner_tolerance = 0.1;
    };
    let (stats, _) = bench_cloth_run(16, 20, configure);
    let scene = optistep::scene::builtin("bench-cloth").unwrap();
    let tol = optistep::scene::Scene::parse(scene)
        .unwrap()
        .solver
        .tolerance;
    let mut refused = 0;
    for s in &stats {
        assert_eq!(s.criterion, Criterion::Step, "step {}", s.step);
        let (last, earlier) = s.history.split_last().unwrap();
        assert!(last.step_residual < tol, "step {}: {last:?}", s.step);
        assert!(
            last.newton_estimate.map_or(true, |e| e < tol),
            "step {} ended on a refused test: {last:?}",
            s.step
        );
        let here = earlier
            .iter()
            .filter(|r| r.step_residual < tol && r.newton_estimate.is_some_and(|e| e >= tol))
            .count();
        assert_eq!(here, s.unconfirmed_convergence, "step {}", s.step);
        refused += here;
    }
    assert!(
        refused > 0,
        "no test was refused: the case no longer exercises the guard"
    );
}

/// `fallback`: a step the configured strategy does not converge is solved again from the same
/// start by the fallback, which then goes first. On `stiff-cloth-1000`, `exact` on the shift
/// ladder reaches the cap at step 1 (its shifted steps stall); with `fallback = "projected"`
/// that step is the cap's 100 iterations plus exactly the iterations of a run with `projected`
/// alone, ending where that run ends — the second attempt starts from the same predictor with
/// the carried stresses dropped, as the first step of a simulation does — and the next steps
/// go to `projected` first, so they are that run's steps iteration for iteration. Every
/// counter adds both attempts' work and the history keeps both, the failed attempt's first.
#[test]
fn a_failed_step_is_solved_again_by_the_fallback_which_then_goes_first() {
    use optistep::scene::{builtin, Scene};
    let run = |hessian, fallback, steps: usize| {
        let mut scene = Scene::parse(builtin("stiff-cloth-1000").unwrap()).unwrap();
        scene.solver.hessian = hessian;
        // `exact` on the ladder: under the modified Cholesky it converges step 1 in 49.
        scene.solver.modification = optistep::solver::Modification::Shift;
        scene.solver.fallback = fallback;
        scene.solver.record_history = true;
        let mut sim = scene.simulation().unwrap();
        let stats: Result<Vec<_>, _> = (0..steps).map(|_| sim.step()).collect();
        (stats, sim.system().positions.clone())
    };
    let (alone, _) = run(HessianStrategy::Exact, None, 1);
    assert!(
        matches!(
            alone,
            Err(optistep::StepError::NotConverged {
                step: 1,
                iterations: 100,
                ..
            })
        ),
        "{alone:?}"
    );
    let (projected, x_projected) = run(HessianStrategy::Projected, None, 3);
    let (both, x_both) = run(HessianStrategy::Exact, Some(HessianStrategy::Projected), 3);
    let (projected, both) = (projected.unwrap(), both.unwrap());
    let (p, b) = (&projected[0], &both[0]);
    assert_eq!((p.fallbacks, b.fallbacks), (0, 1));
    assert_eq!(b.newton_iterations, 100 + p.newton_iterations);
    assert_eq!(b.history.len(), b.newton_iterations);
    let path = |h: &[optistep::solver::IterationRecord]| -> Vec<(f64, f64, f64)> {
        h.iter()
            .map(|r| (r.gradient_norm, r.step_length, r.energy))
            .collect()
    };
    assert_eq!(path(&b.history[100..]), path(&p.history));
    assert!(b.numeric_factorizations >= 100 + p.numeric_factorizations);
    assert!(b.regularizations > 0 && p.regularizations == 0);
    for (p, b) in projected.iter().zip(&both).skip(1) {
        assert_eq!(b.fallbacks, 0, "step {}", b.step);
        assert_eq!(b.newton_iterations, p.newton_iterations, "step {}", b.step);
        assert_eq!(b.criterion, p.criterion);
    }
    for (a, b) in x_projected.iter().zip(&x_both) {
        approx::assert_relative_eq!(a, b, epsilon = 1e-12, max_relative = 1e-12);
    }
    // The key: `none` or a strategy, anything else refused by name.
    let key = |v: &str| {
        let mut s = SolverSettings::default();
        optistep::scene::SolverKeys {
            fallback: Some(v.into()),
            ..Default::default()
        }
        .apply(&mut s)
        .map(|()| s.fallback)
        .map_err(|e| e.to_string())
    };
    assert_eq!(key("none"), Ok(None));
    assert_eq!(key("projected"), Ok(Some(HessianStrategy::Projected)));
    let e = key("dense").unwrap_err();
    assert!(
        e.starts_with("solver.fallback: unknown fallback strategy `dense`"),
        "{e}"
    );
}

/// `on_unconverged = "fallback-then-accept"`: a step the configured strategy does not converge
/// is solved again by the fallback, as under `error` — the same step, to the bit; where neither
/// converges, the fallback's last iterate is kept and the step marked, as under `accept`, and
/// that iterate is the fallback's own capped run from the step's start. `accept` itself never
/// solves a step twice. (`exact` on the shift ladder fails `stiff-cloth-1000`'s step 1 and
/// `projected` converges it; neither does within five iterations.)
#[test]
fn fallback_then_accept_solves_again_and_keeps_the_fallbacks_iterate_where_neither_converges() {
    use optistep::scene::{builtin, Scene};
    use optistep::solver::{StepStatus, UnconvergedPolicy};
    use HessianStrategy::{Exact, Projected};
    use UnconvergedPolicy::{Accept, Error, FallbackThenAccept};
    let run = |hessian, policy, cap: usize| {
        let mut scene = Scene::parse(builtin("stiff-cloth-1000").unwrap()).unwrap();
        scene.solver.hessian = hessian;
        // `exact` on the ladder: under the modified Cholesky it converges step 1 in 49.
        scene.solver.modification = optistep::solver::Modification::Shift;
        scene.solver.fallback = Some(Projected);
        scene.solver.on_unconverged = policy;
        scene.solver.max_iterations = cap;
        let mut sim = scene.simulation().unwrap();
        let stats = sim.step().unwrap();
        (stats, sim.system().positions.clone())
    };
    let (rescued, x_rescued) = run(Exact, FallbackThenAccept, 100);
    let (stopping, x_stopping) = run(Exact, Error, 100);
    assert_eq!(rescued.status, StepStatus::Converged);
    assert_eq!(rescued.fallbacks, 1);
    assert_eq!(rescued.newton_iterations, stopping.newton_iterations);
    assert_eq!(x_rescued, x_stopping);

    let cap = 5;
    let (both, x_both) = run(Exact, FallbackThenAccept, cap);
    assert_eq!((both.fallbacks, both.newton_iterations), (1, 2 * cap));
    let StepStatus::Unconverged(reason) = &both.status else {
        panic!(
            "neither strategy converges in {cap} iterations: {:?}",
            both.status
        )
    };
    assert!(
        reason.ends_with("with `projected`, after `exact` did not converge either"),
        "{reason}"
    );
    let (alone, x_alone) = run(Projected, Accept, cap);
    assert_eq!((alone.fallbacks, alone.newton_iterations), (0, cap));
    assert!(matches!(alone.status, StepStatus::Unconverged(_)));
    assert_eq!(x_both, x_alone);
    let (kept, x_kept) = run(Exact, Accept, cap);
    assert_eq!((kept.fallbacks, kept.newton_iterations), (0, cap));
    assert!(matches!(kept.status, StepStatus::Unconverged(_)));
    assert_ne!(x_kept, x_both);
    assert_eq!(
        UnconvergedPolicy::parse("fallback-then-accept", "solver.on_unconverged"),
        Ok(FallbackThenAccept)
    );
    let e = UnconvergedPolicy::parse("ignore", "solver.on_unconverged").unwrap_err();
    assert_eq!(
        e.to_string(),
        "solver.on_unconverged: unknown policy `ignore` (expected one of: error, accept, \
         fallback-then-accept)"
    );
}

/// `exact` under the default modified Cholesky: where the modified factor is rejected (it
/// changed more than the equation it solves) no projection follows, so the direction comes
/// from the shift ladder, not the gradient. On `stiff-cloth-1000` step 1 converges within the
/// cap, without a gradient step and with at least one ladder iteration; taking the gradient
/// instead, `exact` reached the cap there.
#[test]
fn exact_climbs_the_ladder_where_the_modified_factor_is_rejected() {
    use optistep::scene::{builtin, Scene};
    use optistep::solver::Modification;
    let mut scene = Scene::parse(builtin("stiff-cloth-1000").unwrap()).unwrap();
    assert_eq!(scene.solver.modification, Modification::ModifiedCholesky);
    scene.solver.hessian = HessianStrategy::Exact;
    scene.solver.record_history = true;
    let mut sim = scene.simulation().unwrap();
    let s = sim.step().unwrap();
    assert_converged_descending(&s);
    assert_eq!(s.gradient_fallbacks, 0);
    assert!(s.newton_iterations < scene.solver.max_iterations);
    // A ladder's direction: shifted, after the failed attempt, the rejected modified factor
    // and at least one rung.
    assert!(
        s.history
            .iter()
            .any(|r| r.shift > 0.0 && r.factorizations >= 3),
        "no iteration climbed the ladder"
    );
}

/// `adaptive` under the default modified Cholesky: a step the trust region hands back takes
/// its directions from the shift ladder for the rest of it, not from the modified factor (with
/// the modified factor there `cloth-sphere` from 1 mm higher reached the cap; README,
/// *Choosing the default*). On `stiff-cloth-1000`, step 1 is handed over and back: some
/// iteration after its last trust-region one is solved on a rung of the ladder below the
/// modified pivot (a relative shift in `(0, 10⁻²)`, which a modified factor never records —
/// it records `0` or its pivot `10⁻²`), and no iteration before it is.
#[test]
fn a_step_handed_back_by_the_trust_region_climbs_the_shift_ladder() {
    use optistep::scene::{builtin, Scene};
    use optistep::solver::{IterationRecord, Modification};
    let mut scene = Scene::parse(builtin("stiff-cloth-1000").unwrap()).unwrap();
    assert_eq!(scene.solver.modification, Modification::ModifiedCholesky);
    scene.solver.record_history = true;
    let mut sim = scene.simulation().unwrap();
    let s = sim.step().unwrap();
    assert_converged_descending(&s);
    let last = s
        .history
        .iter()
        .rposition(|r| r.trust_region.is_some())
        .expect("step 1 is handed over to the trust region");
    // Strictly below the modified pivot, so that the ladder's own 1e-2 rung does not count.
    let rung = |r: &IterationRecord| r.shift > 0.0 && r.shift < 0.999e-2;
    let before = s.history[..=last].iter().filter(|r| rung(r)).count();
    let after = s.history[last + 1..].iter().filter(|r| rung(r)).count();
    eprintln!(
        "{} iterations, the last trust-region one {}; ladder rungs below 1e-2: {before} before, {after} after",
        s.newton_iterations,
        last + 1
    );
    assert_eq!(before, 0, "a ladder rung before the hand-back");
    assert!(
        after > 0,
        "no iteration after the hand-back climbed the ladder"
    );
}

/// A fallback strategy other than `adaptive` cannot take `modification = "project"`: it takes
/// the default modification instead ([`SolverSettings::with_strategy`]), as a row of `study
/// line-search` does. Checked where the modification shows: `stiff-cloth-1000`'s step 1, whose
/// Hessian is indefinite within its first five iterations. Under `fallback-then-accept` with a
/// cap of five, the `exact` fallback's iterate is `exact`'s own capped run under the modified
/// Cholesky, to the bit — and not its run on the shift ladder, the nearest reading of
/// "project" for `exact`.
#[test]
fn a_fallback_takes_the_default_modification_in_place_of_project() {
    use optistep::scene::{builtin, Scene};
    use optistep::solver::{Modification, StepStatus, UnconvergedPolicy};
    let run = |hessian, modification, policy| {
        let mut scene = Scene::parse(builtin("stiff-cloth-1000").unwrap()).unwrap();
        scene.solver.hessian = hessian;
        scene.solver.modification = modification;
        scene.solver.fallback = Some(HessianStrategy::Exact);
        scene.solver.on_unconverged = policy;
        scene.solver.max_iterations = 5;
        let mut sim = scene.simulation().unwrap();
        let stats = sim.step().unwrap();
        (stats, sim.system().positions.clone())
    };
    use UnconvergedPolicy::{Accept, FallbackThenAccept};
    let (both, x_both) = run(
        HessianStrategy::Adaptive,
        Modification::Project,
        FallbackThenAccept,
    );
    assert_eq!((both.fallbacks, both.newton_iterations), (1, 10));
    assert!(matches!(both.status, StepStatus::Unconverged(_)));
    let (_, x_modified) = run(
        HessianStrategy::Exact,
        Modification::ModifiedCholesky,
        Accept,
    );
    let apart = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0, f64::max)
    };
    assert!(
        x_both == x_modified,
        "the fallback is not exact's run under the modified Cholesky: max |Δx| {:.3e} m",
        apart(&x_both, &x_modified)
    );
    let (_, x_ladder) = run(HessianStrategy::Exact, Modification::Shift, Accept);
    assert!(
        apart(&x_ladder, &x_modified) > 1e-6,
        "the case does not tell the modifications apart"
    );

    let settings = SolverSettings {
        modification: Modification::Project,
        ..Default::default()
    };
    for hessian in HessianStrategy::ALL {
        let s = settings.with_strategy(hessian);
        let want = if hessian == HessianStrategy::Adaptive {
            Modification::Project
        } else {
            Modification::default()
        };
        assert_eq!((s.hessian, s.modification), (hessian, want));
        assert!(s.validate().is_ok(), "{hessian:?}");
    }
}

/// `modification = "project"`: `adaptive` never modifies the exact Hessian before the
/// hand-over. Where it fails to factorise the iteration takes the projected Hessian (the failed
/// attempt and the projected factorisation: two), and the step's later early iterations take
/// the projected one at once (one each); no early iteration is shifted or pays a modified
/// factor (three). Checked on the benchmark cloth at N = 32, whose buckling steps make `H`
/// indefinite: every step converges without the fallback, and both kinds of iteration occur.
#[test]
fn project_takes_the_projected_hessian_where_the_exact_one_fails() {
    use optistep::scene::{builtin, Scene};
    let mut scene = Scene::parse(builtin("bench-cloth").unwrap()).unwrap();
    scene.set_resolution(32).unwrap();
    scene.solver.modification = optistep::solver::Modification::Project;
    scene.solver.fallback = None;
    scene.solver.record_history = true;
    let k = scene.solver.handover_after();
    let mut sim = scene.simulation().unwrap();
    let (mut failed, mut at_once) = (0, 0);
    for _ in 0..60 {
        let s = sim.step().unwrap();
        assert_ne!(s.criterion, Criterion::None, "step {}", s.step);
        let early = &s.history[..s.history.len().min(k)];
        for r in early {
            assert_eq!(r.shift, 0.0, "step {}: a modified direction {r:?}", s.step);
            assert!(r.factorizations <= 2, "step {}: {r:?}", s.step);
        }
        if let Some(first) = early.iter().position(|r| r.factorizations == 2) {
            failed += 1;
            for r in &early[first + 1..] {
                assert_eq!(r.factorizations, 1, "step {}: {r:?}", s.step);
                at_once += 1;
            }
        }
    }
    assert!(
        failed > 0 && at_once > 0,
        "{failed} steps with a failed exact Hessian, {at_once} iterations projected at once: \
         the case no longer exercises the rule"
    );
}

/// `adaptive` under the default modified Cholesky: once a step's modified direction has been
/// rejected, the step's later iterations before the hand-over project at once — no exact
/// Hessian, no attempt on it: one factorisation (the projected Hessian's, positive definite)
/// instead of the failed attempt and the projected one. Checked on `cloth-sphere` at 16²,
/// whose wrap steps reject it at almost every early iteration: every early iteration after a
/// rejection takes exactly one, and there are such iterations (what this saves at N = 48 is
/// measured in the README, *Choosing the default*).
#[test]
fn adaptive_projects_at_once_after_a_rejection_in_the_step() {
    use optistep::scene::{builtin, Scene};
    let mut scene = Scene::parse(builtin("cloth-sphere").unwrap()).unwrap();
    scene.set_resolution(16).unwrap();
    scene.solver.record_history = true;
    let k = scene.solver.handover_after();
    let mut sim = scene.simulation().unwrap();
    let mut projected = 0;
    for _ in 0..30 {
        let s = sim.step().unwrap();
        let early = &s.history[..s.history.len().min(k)];
        // A rejection: the failed attempt, the rejected modified factor, the projected one.
        if let Some(first) = early.iter().position(|r| r.factorizations == 3) {
            for r in &early[first + 1..] {
                assert_eq!(r.factorizations, 1, "step {}: {r:?}", s.step);
                projected += 1;
            }
        }
    }
    assert!(
        projected > 0,
        "no rejection was followed by an early iteration: the case no longer exercises it"
    );
}

/// `nonmonotone`: the benchmark cloth's buckling step at N = 64 (step 30) is handed back by its
/// stalled trust region to line-search Newton, whose steps follow a curved valley. In that tail
/// every accepted `g` stays below Zhang and Hager's average of the tail's values (recomputed
/// here from the history), some rise from their predecessor (the relaxed test is used), the
/// step takes fewer iterations than under the monotone test, and both end at the same minimiser.
#[test]
fn the_nonmonotone_tail_stays_below_its_average_and_ends_at_the_same_minimiser() {
    let run = |eta: f64| {
        let mut scene =
            optistep::scene::Scene::parse(optistep::scene::builtin("bench-cloth").unwrap())
                .unwrap();
        scene.set_resolution(64).unwrap();
        scene.solver.nonmonotone = eta;
        scene.solver.record_history = true;
        let mut sim = scene.simulation().unwrap();
        for _ in 1..30 {
            sim.step().unwrap();
        }
        let before = sim.system().positions.clone();
        let stats = sim.step().unwrap();
        assert_ne!(stats.criterion, Criterion::None, "η = {eta}: converged");
        (before, stats, sim.system().positions.clone())
    };
    let (start, relaxed, x) = run(0.85);
    let (start_monotone, monotone, x_monotone) = run(0.0);
    assert_eq!(
        start, start_monotone,
        "the steps before 30 take no tail, so both runs reach it from the same state"
    );
    let tail = handed_back_tail(&relaxed.history).expect("a handed-back tail");
    let length = relaxed.history.len() - tail;
    assert!(length >= 10, "a tail of {length} iterations");
    let rises = below_the_tail_average(&relaxed.history, 0.85);
    assert!(
        rises > 0,
        "no iterate of the tail rose: the monotone test in effect"
    );
    assert!(
        relaxed.newton_iterations < monotone.newton_iterations,
        "{} iterations against the monotone {}",
        relaxed.newton_iterations,
        monotone.newton_iterations
    );
    // Both stop once the Newton step is below tolerance · h = 1e-5 m/s · 1/60 s ≈ 1.7e-7 m: the
    // two answers agree within a few such steps (measured: 5e-9 m).
    let d = common::max_diff(&x, &x_monotone);
    assert!(d < 1e-6, "the minimisers differ by {d:e} m");
}
