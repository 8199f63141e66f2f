//! The studies: fitted orders, error metrics of failed runs, the reference cache, and the
//! stability suite's verdicts.

use optistep::integrator::Method;
use optistep::scene::{builtin, Scene};
use optistep::solver::SolverSettings;
use optistep::study::{self, stability, Reference};
use optistep::Simulation;

fn smooth() -> Scene {
    Scene::parse(builtin("smooth-chain").unwrap()).unwrap()
}

fn builder(
    scene: &Scene,
) -> impl Fn(Method, f64, &SolverSettings) -> Result<Simulation, String> + '_ {
    move |method, dt, settings| scene.simulation_with(method, dt, settings)
}

#[test]
fn order_study_fits_theoretical_orders() {
    let scene = smooth();
    let build = builder(&scene);
    let t_end = scene.dt * scene.steps as f64;
    let dts: Vec<f64> = (0..4).map(|k| scene.dt / 2f64.powi(k)).collect();
    let reference = Reference::compute(&build, t_end, dts[3] / 16.0, 1, &scene.solver).unwrap();
    // The reference must be far more accurate than the finest run it judges.
    assert!(
        reference.estimated_error < 1e-6,
        "{}",
        reference.estimated_error
    );
    let methods = [
        Method::BackwardEuler,
        Method::Trapezoid,
        Method::ImplicitMidpoint,
        Method::Bdf2,
        Method::Newmark {
            beta: 0.25,
            gamma: 0.5,
        },
        Method::Newmark {
            beta: 0.3,
            gamma: 0.6,
        },
    ];
    let (rows, fits) = study::order(&build, &methods, &dts, &scene.solver, t_end, &reference);
    assert_eq!(rows.len(), methods.len() * dts.len());
    for f in fits {
        let slope = f.fitted.unwrap();
        assert!(
            (slope - f.theoretical as f64).abs() < 0.15,
            "{:?}: {slope}",
            f.method
        );
    }
}

#[test]
fn failed_runs_stay_in_the_table_as_nan() {
    let scene = smooth();
    let build = builder(&scene);
    let t_end = 0.64;
    let frames = study::common_frames(t_end, &[0.02, 0.01], 10);
    let reference = Reference::compute(&build, t_end, 0.00125, frames, &scene.solver).unwrap();
    // A one-iteration cap with the error policy fails at step 1; the row keeps NaN errors.
    let strict = SolverSettings {
        max_iterations: 1,
        tolerance: 1e-12,
        ..scene.solver.clone()
    };
    let rows = study::work_precision(
        &build,
        &[Method::BackwardEuler],
        &[0.02, 0.01],
        &strict,
        t_end,
        frames,
        &reference,
        1,
    );
    assert_eq!(rows.len(), 2);
    for r in &rows {
        assert!(r.errors.final_time.is_nan() && r.errors.l2.is_nan() && r.errors.linf.is_nan());
        assert!(r.seconds.is_nan());
        assert!(r.status.contains("did not converge"), "{}", r.status);
    }
    // With the default settings the same runs succeed, and the errors are ordered.
    let rows = study::work_precision(
        &build,
        &[Method::BackwardEuler],
        &[0.02, 0.01],
        &scene.solver,
        t_end,
        frames,
        &reference,
        1,
    );
    assert!(rows.iter().all(|r| r.status == "ok"));
    assert!(rows[1].errors.final_time < rows[0].errors.final_time);
    assert!(
        rows[0].errors.l2 <= rows[0].errors.linf
            && rows[0].errors.final_time <= rows[0].errors.linf
    );
}

#[test]
fn reference_cache_round_trips_and_detects_a_stale_key() {
    let scene = smooth();
    let build = builder(&scene);
    let r = Reference::compute(&build, 0.16, 0.0025, 4, &scene.solver).unwrap();
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("reference-cache");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("reference.csv");
    r.save(&path, "abc").unwrap();
    let back = Reference::load(&path, "abc").unwrap();
    assert_eq!(back.frames.len(), 4);
    for (a, b) in back.frames.iter().zip(&r.frames) {
        assert!(a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()));
    }
    assert!(Reference::load(&path, "other").is_none());
}

#[test]
fn stability_suite_verdicts() {
    let settings = SolverSettings {
        max_iterations: 1000,
        ..Default::default()
    };
    for case in stability::suite() {
        let be = stability::run_case(&case, Method::BackwardEuler, &settings);
        assert_eq!(be.outcome, "stable", "{}: {}", case.name, be.detail);
        assert!(
            be.max_energy_ratio <= 1.0 + 1e-6,
            "{}: {}",
            case.name,
            be.max_energy_ratio
        );
        let lambda = stability::max_eigenvalue(&case, 200);
        let h_crit = 2.0 / lambda.sqrt();
        if case.dt > 1.5 * h_crit {
            let fe = stability::run_case(&case, Method::ForwardEuler, &settings);
            assert_eq!(fe.outcome, "blew up", "{}", case.name);
        }
    }
}
