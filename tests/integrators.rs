//! Every rule against closed forms, energy behaviour and fitted orders of accuracy.

mod common;

use nalgebra::{DMatrix, DVector};
use optistep::energy::{Energy, HessianMode, HessianTriplets, Spring};
use optistep::integrator::Method;
use optistep::solver::{LineSearchKind, SolverSettings, UnconvergedPolicy};
use optistep::System;

/// Zero-rest-length springs, no gravity: `E = ½ xᵀ K x` with `K` constant, so every rule is a
/// linear map with a closed form. A small triangle with one fixed node and unequal masses.
fn linear_problem() -> (System, Vec<Spring>) {
    let mut sys = System::new();
    sys.add_node([0.0, 0.0, 0.0], [0.0; 3], 1.0, true).unwrap();
    sys.add_node([1.0, 0.2, 0.0], [0.0, 0.5, -0.3], 2.0, false)
        .unwrap();
    sys.add_node([0.4, -0.9, 0.3], [0.2, 0.0, 0.1], 0.5, false)
        .unwrap();
    sys.add_node([-0.5, -0.4, 0.8], [-0.1, 0.3, 0.0], 1.5, false)
        .unwrap();
    let springs = vec![
        Spring::new(0, 1, 30.0, 0.0),
        Spring::new(1, 2, 20.0, 0.0),
        Spring::new(2, 3, 40.0, 0.0),
        Spring::new(0, 3, 25.0, 0.0),
        Spring::new(1, 3, 10.0, 0.0),
    ];
    (sys, springs)
}

/// `(K, M)` on the free DOFs.
fn stiffness_and_mass(
    sys: &System,
    springs: &[Spring],
) -> (DMatrix<f64>, DMatrix<f64>, Vec<usize>) {
    let e = common::energy(sys, springs, None);
    let n = sys.positions.len();
    let identity = HessianTriplets::identity_map(n);
    let mut h = vec![0.0; n * n];
    e.add_hessian(
        &sys.positions,
        HessianMode::Exact,
        &mut HessianTriplets::dense(&identity, &mut h),
    );
    let free: Vec<usize> = (0..n).filter(|k| !sys.fixed[k / 3]).collect();
    let k = DMatrix::from_fn(free.len(), free.len(), |i, j| h[free[i] * n + free[j]]);
    let m = DMatrix::from_fn(free.len(), free.len(), |i, j| {
        if i == j {
            sys.masses[free[i] / 3]
        } else {
            0.0
        }
    });
    (k, m, free)
}

/// The family rule for a linear force `f = −K x`, solved as one 2n×2n linear system.
fn family_closed_form(
    k: &DMatrix<f64>,
    m: &DMatrix<f64>,
    x0: &DVector<f64>,
    v0: &DVector<f64>,
    h: f64,
    (b, t, g): (f64, f64, f64),
) -> (DVector<f64>, DVector<f64>) {
    let n = x0.len();
    let mut a = DMatrix::zeros(2 * n, 2 * n);
    let mut rhs = DVector::zeros(2 * n);
    // x¹ − hβ v¹ = x⁰ + h(1−β) v⁰
    a.view_mut((0, 0), (n, n)).fill_with_identity();
    a.view_mut((0, n), (n, n))
        .copy_from(&(DMatrix::identity(n, n) * (-h * b)));
    rhs.rows_mut(0, n).copy_from(&(x0 + v0 * (h * (1.0 - b))));
    // hθγ K x¹ + M v¹ = M v⁰ − h(1−θ) K x⁰ − hθ(1−γ) K x⁰
    a.view_mut((n, 0), (n, n)).copy_from(&(k * (h * t * g)));
    a.view_mut((n, n), (n, n)).copy_from(m);
    rhs.rows_mut(n, n)
        .copy_from(&(m * v0 - k * x0 * (h * (1.0 - t) + h * t * (1.0 - g))));
    let s = a.lu().solve(&rhs).unwrap();
    (s.rows(0, n).into_owned(), s.rows(n, n).into_owned())
}

fn free_part(full: &[f64], free: &[usize]) -> DVector<f64> {
    DVector::from_iterator(free.len(), free.iter().map(|&k| full[k]))
}

fn tight() -> SolverSettings {
    SolverSettings {
        tolerance: 1e-10,
        ..Default::default()
    }
}

#[test]
fn one_step_of_every_rule_equals_its_closed_linear_update() {
    let (sys, springs) = linear_problem();
    let (k, m, free) = stiffness_and_mass(&sys, &springs);
    let (x0, v0) = (
        free_part(&sys.positions, &free),
        free_part(&sys.velocities, &free),
    );
    let h = 0.05;
    let cases = [
        (Method::ForwardEuler, (0.0, 0.0, 1.0)),
        (Method::SymplecticEuler, (1.0, 0.0, 1.0)),
        (Method::BackwardEuler, (1.0, 1.0, 1.0)),
        (Method::Trapezoid, (0.5, 0.5, 1.0)),
        (Method::ImplicitMidpoint, (0.5, 1.0, 0.5)),
        (
            Method::Family {
                beta: 0.7,
                theta: 0.6,
                gamma: 0.8,
            },
            (0.7, 0.6, 0.8),
        ),
        (
            Method::Family {
                beta: 0.0,
                theta: 0.6,
                gamma: 0.8,
            },
            (0.0, 0.6, 0.8),
        ),
    ];
    for (method, params) in cases {
        let mut sim = common::simulation(&sys, &springs, None, method, h, tight());
        sim.step().unwrap();
        let (x1, v1) = family_closed_form(&k, &m, &x0, &v0, h, params);
        let xs = free_part(&sim.system().positions, &free);
        let vs = free_part(&sim.system().velocities, &free);
        assert!(
            (&xs - &x1).amax() < 1e-10,
            "{method:?}: x off by {:e}",
            (&xs - &x1).amax()
        );
        assert!(
            (&vs - &v1).amax() < 1e-10,
            "{method:?}: v off by {:e}",
            (&vs - &v1).amax()
        );
    }
}

#[test]
fn newmark_and_bdf2_match_their_closed_linear_updates() {
    let (sys, springs) = linear_problem();
    let (k, m, free) = stiffness_and_mass(&sys, &springs);
    let minv = m.clone().try_inverse().unwrap();
    let (x0, v0) = (
        free_part(&sys.positions, &free),
        free_part(&sys.velocities, &free),
    );
    let h = 0.05;
    for (beta, gamma) in [(0.25, 0.5), (0.3, 0.6)] {
        let mut sim = common::simulation(
            &sys,
            &springs,
            None,
            Method::Newmark { beta, gamma },
            h,
            tight(),
        );
        let (mut x, mut v) = (x0.clone(), v0.clone());
        let mut a = -(&minv * &k * &x);
        for _ in 0..2 {
            sim.step().unwrap();
            // (M + βh²K) a¹ = −K (x + h v + h²(½ − β) a)
            let pred = &x + &v * h + &a * (h * h * (0.5 - beta));
            let a1 = (&m + &k * (beta * h * h))
                .lu()
                .solve(&(-(&k * &pred)))
                .unwrap();
            let x1 = &pred + &a1 * (beta * h * h);
            let v1 = &v + (&a * (1.0 - gamma) + &a1 * gamma) * h;
            (x, v, a) = (x1, v1, a1);
            assert!((free_part(&sim.system().positions, &free) - &x).amax() < 1e-10);
            assert!((free_part(&sim.system().velocities, &free) - &v).amax() < 1e-10);
        }
    }
    // BDF2: a backward-Euler start, then (M + (2h/3)² K) x² = M [(4x¹ − x⁰)/3 + (2h/3)(4v¹ − v⁰)/3].
    let mut sim = common::simulation(&sys, &springs, None, Method::Bdf2, h, tight());
    sim.step().unwrap();
    let (x1, v1) = family_closed_form(&k, &m, &x0, &v0, h, (1.0, 1.0, 1.0));
    assert!((free_part(&sim.system().positions, &free) - &x1).amax() < 1e-10);
    sim.step().unwrap();
    let s = 2.0 * h / 3.0;
    let rhs = &m * ((&x1 * 4.0 - &x0) / 3.0 + (&v1 * 4.0 - &v0) * (s / 3.0));
    let x2 = (&m + &k * (s * s)).lu().solve(&rhs).unwrap();
    let v2 = (&x2 - (&x1 * 4.0 - &x0) / 3.0) / s;
    assert!((free_part(&sim.system().positions, &free) - &x2).amax() < 1e-10);
    assert!((free_part(&sim.system().velocities, &free) - &v2).amax() < 1e-10);
}

#[test]
fn energy_behaviour_over_a_thousand_steps() {
    let (sys, springs) = linear_problem();
    let h = 0.02;
    let e0 =
        common::simulation(&sys, &springs, None, Method::BackwardEuler, h, tight()).total_energy();
    for method in [Method::ImplicitMidpoint, Method::Trapezoid] {
        let mut sim = common::simulation(&sys, &springs, None, method, h, tight());
        let mut worst = 0.0f64;
        for _ in 0..1000 {
            sim.step().unwrap();
            worst = worst.max((sim.total_energy() - e0).abs() / e0);
        }
        // Newton converges to round-off on a quadratic: the drift is accumulated round-off.
        assert!(worst < 1e-9, "{method:?}: relative energy drift {worst:e}");
    }
    let mut sim = common::simulation(&sys, &springs, None, Method::BackwardEuler, h, tight());
    let mut prev = e0;
    for step in 0..1000 {
        sim.step().unwrap();
        let e = sim.total_energy();
        assert!(
            e < prev,
            "backward Euler energy rose at step {step}: {prev} -> {e}"
        );
        prev = e;
    }
    assert!(prev < 0.5 * e0);
    let mut sim = common::simulation(&sys, &springs, None, Method::ForwardEuler, h, tight());
    let mut prev = e0;
    for step in 0..1000 {
        sim.step().unwrap();
        let e = sim.total_energy();
        assert!(e > prev, "forward Euler energy fell at step {step}");
        prev = e;
    }
}

/// A smooth nonlinear problem: a three-spring chain with rest lengths, swinging under gravity.
fn smooth_problem() -> (System, Vec<Spring>) {
    let (mut sys, springs) = common::chain(4, 40.0, 0.5, 0.15, 1.0);
    for (k, v) in sys.velocities.iter_mut().enumerate().skip(3) {
        *v = 0.2 * ((k as f64) * 0.7).sin();
    }
    (sys, springs)
}

#[test]
fn fitted_orders_of_accuracy() {
    let (sys, springs) = smooth_problem();
    let g = Some([0.0, -9.81, 0.0]);
    let t_end = 0.64;
    let reference = common::rk4_reference(&sys, &common::energy(&sys, &springs, g), t_end, 20_000);
    let hs = [0.02, 0.01, 0.005, 0.0025];
    let cases = [
        (Method::BackwardEuler, 1.0),
        (Method::Trapezoid, 2.0),
        (Method::ImplicitMidpoint, 2.0),
        (Method::Bdf2, 2.0),
        (
            Method::Newmark {
                beta: 0.25,
                gamma: 0.5,
            },
            2.0,
        ),
        (
            Method::Newmark {
                beta: 0.3,
                gamma: 0.6,
            },
            1.0,
        ),
        (Method::SymplecticEuler, 1.0),
    ];
    for (method, order) in cases {
        let errors: Vec<f64> = hs
            .iter()
            .map(|&h| {
                let settings = SolverSettings {
                    tolerance: 1e-9,
                    ..Default::default()
                };
                let mut sim = common::simulation(&sys, &springs, g, method, h, settings);
                let steps = (t_end / h).round() as usize;
                for _ in 0..steps {
                    let s = sim.step().unwrap();
                    assert!(s.newton_iterations < 15, "{method:?}: {s:?}");
                }
                common::max_diff(&sim.system().positions, &reference)
            })
            .collect();
        let slope = common::fitted_slope(&hs, &errors);
        assert!(
            (slope - order).abs() < 0.15,
            "{method:?}: slope {slope:.3} vs {order}, errors {errors:?}"
        );
    }
}

/// One Newton iteration with the full step is the seed's linearised backward Euler:
/// `(M − h² ∂f/∂x(x̂)) Δv = h f(x̂)`, `x̂ = x⁰ + h v⁰`, `v¹ = v⁰ + Δv`, `x¹ = x⁰ + h v¹`.
#[test]
fn one_iteration_without_line_search_is_linearised_backward_euler() {
    let (mut sys, springs) = common::chain(5, 200.0, 0.3, 0.2, 0.5);
    sys.velocities[4] = 1.0;
    let g = Some([0.0, -9.81, 0.0]);
    let h = 0.03;
    let settings = SolverSettings {
        max_iterations: 1,
        line_search: LineSearchKind::None,
        on_unconverged: UnconvergedPolicy::Accept,
        hessian: optistep::solver::HessianStrategy::Exact,
        ..Default::default()
    };
    let mut sim = common::simulation(&sys, &springs, g, Method::BackwardEuler, h, settings);
    let stats = sim.step().unwrap();
    assert_eq!(stats.newton_iterations, 1);

    let energy = common::energy(&sys, &springs, g);
    let n = sys.positions.len();
    let free: Vec<usize> = (0..n).filter(|k| !sys.fixed[k / 3]).collect();
    let xhat: Vec<f64> = (0..n)
        .map(|k| sys.positions[k] + h * sys.velocities[k])
        .collect();
    let mut grad = vec![0.0; n];
    energy.add_gradient(&xhat, &mut grad);
    let identity = HessianTriplets::identity_map(n);
    let mut hess = vec![0.0; n * n];
    energy.add_hessian(
        &xhat,
        HessianMode::Exact,
        &mut HessianTriplets::dense(&identity, &mut hess),
    );
    let nf = free.len();
    let a = DMatrix::from_fn(nf, nf, |i, j| {
        let m = if i == j { sys.masses[free[i] / 3] } else { 0.0 };
        m + h * h * hess[free[i] * n + free[j]]
    });
    let b = DVector::from_iterator(nf, free.iter().map(|&k| -h * grad[k]));
    let dv = a.lu().solve(&b).unwrap();
    for (i, &k) in free.iter().enumerate() {
        let v1 = sys.velocities[k] + dv[i];
        let x1 = sys.positions[k] + h * v1;
        assert!((sim.system().positions[k] - x1).abs() < 1e-12);
        assert!((sim.system().velocities[k] - v1).abs() < 1e-10);
    }
}

/// Newmark(¼, ½) is the trapezoid rule: two independent code paths, one trajectory.
#[test]
fn newmark_quarter_half_is_the_trapezoid_rule() {
    let (sys, springs) = smooth_problem();
    let g = Some([0.0, -9.81, 0.0]);
    let mut a = common::simulation(&sys, &springs, g, Method::Trapezoid, 0.01, tight());
    let mut b = common::simulation(
        &sys,
        &springs,
        g,
        Method::Newmark {
            beta: 0.25,
            gamma: 0.5,
        },
        0.01,
        tight(),
    );
    for _ in 0..50 {
        a.step().unwrap();
        b.step().unwrap();
    }
    assert!(common::max_diff(&a.system().positions, &b.system().positions) < 1e-9);
    assert!(common::max_diff(&a.system().velocities, &b.system().velocities) < 1e-7);
}

/// A term with no energy that fails once, at its `at`-th evaluation (counting from 1), as a
/// Python callback raising once would; the failure is cleared when the next step begins.
/// `calls` is shared with the test.
struct FailsOnce {
    at: usize,
    calls: std::sync::Arc<std::sync::atomic::AtomicUsize>,
    failed: std::sync::atomic::AtomicBool,
}

impl Energy for FailsOnce {
    fn name(&self) -> &str {
        "fails-once"
    }
    fn energy(&self, _x: &[f64]) -> f64 {
        let n = 1 + self.calls.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        if n == self.at {
            self.failed.store(true, std::sync::atomic::Ordering::SeqCst);
            f64::NAN
        } else {
            0.0
        }
    }
    fn add_gradient(&self, _x: &[f64], _grad: &mut [f64]) {}
    fn add_hessian(&self, _x: &[f64], _mode: HessianMode, _out: &mut HessianTriplets) {}
    fn begin_step(&mut self, _step: &optistep::energy::StepContext) {
        self.failed
            .store(false, std::sync::atomic::Ordering::SeqCst);
    }
    fn failure(&self) -> Option<String> {
        self.failed
            .load(std::sync::atomic::Ordering::SeqCst)
            .then(|| "raised once".to_string())
    }
}

/// A step that fails after its solve — here at the energy of the new state, the last thing a
/// step evaluates — leaves everything as it was: retried, the run goes on exactly as one that
/// never failed. BDF2 keeps its history, and the extrapolated guess its correction, only once
/// a step is accepted (before the commit hook, BDF2's history moved on with the failed step).
#[test]
fn a_step_failing_after_its_rebuild_leaves_the_rules_history_alone() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Arc;
    let (sys, springs) = common::chain(5, 300.0, 0.2, 0.1, 0.1);
    let settings = SolverSettings {
        initial_guess: optistep::solver::InitialGuess::Extrapolated,
        ..Default::default()
    };
    for method in [Method::Bdf2, Method::BackwardEuler] {
        // Six steps; the term fails at its `fail_at`-th evaluation. Returns the end state, the
        // failures, and the evaluations counted at the end of each accepted step.
        let run = |fail_at: usize| {
            let calls = Arc::new(AtomicUsize::new(0));
            let mut energy = common::energy(&sys, &springs, Some([0.0, -9.81, 0.0]));
            energy.push(FailsOnce {
                at: fail_at,
                calls: calls.clone(),
                failed: Default::default(),
            });
            let mut sim =
                optistep::Simulation::new(sys.clone(), energy, method, 0.02, settings.clone())
                    .unwrap();
            let (mut failures, mut counts) = (0, Vec::new());
            while sim.steps_taken() < 6 {
                match sim.step() {
                    Ok(_) => counts.push(calls.load(Ordering::SeqCst)),
                    Err(optistep::StepError::Energy { .. }) => failures += 1,
                    Err(e) => panic!("{e}"),
                }
            }
            (sim.system().positions.clone(), failures, counts)
        };
        let (clean, none, counts) = run(usize::MAX);
        assert_eq!(none, 0);
        // The last evaluation of step 3 is the energy of its new state, after the rebuild.
        let (retried, failures, _) = run(counts[2]);
        assert_eq!(failures, 1, "{method:?}: step 3 must have failed once");
        assert_eq!(retried, clean, "{method:?}");
    }
}
