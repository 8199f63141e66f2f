//! Scenes and reference solvers shared by the integration tests.
#![allow(dead_code)]

use optistep::energy::{Energy, EnergySet, Gravity, Spring, Springs};
use optistep::integrator::Method;
use optistep::solver::SolverSettings;
use optistep::{Simulation, System};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// A chain of `n` nodes along −y from the origin, spacing `rest`, first node fixed, each node
/// displaced by `kick` sideways (x) times its index, with springs of stiffness `k`.
pub fn chain(n: usize, k: f64, rest: f64, kick: f64, mass: f64) -> (System, Vec<Spring>) {
    let mut sys = System::new();
    for i in 0..n {
        let p = [kick * i as f64, -(i as f64) * rest, 0.0];
        sys.add_node(p, [0.0; 3], mass, i == 0).unwrap();
    }
    let springs = (0..n - 1).map(|i| Spring::new(i, i + 1, k, rest)).collect();
    (sys, springs)
}

/// Energy set of springs (and gravity when `g` is given).
pub fn energy(sys: &System, springs: &[Spring], g: Option<[f64; 3]>) -> EnergySet {
    let mut e = EnergySet::new();
    e.push(Springs::new(springs.to_vec(), sys.node_count()).unwrap());
    if let Some(g) = g {
        e.push(Gravity::new(g, &sys.masses));
    }
    e
}

/// A simulation of the system with the given energy.
pub fn simulation(
    sys: &System,
    springs: &[Spring],
    g: Option<[f64; 3]>,
    method: Method,
    dt: f64,
    settings: SolverSettings,
) -> Simulation {
    Simulation::new(sys.clone(), energy(sys, springs, g), method, dt, settings).unwrap()
}

/// Random positions around `base` with amplitude `amp`.
pub fn perturbed(base: &[f64], amp: f64, seed: u64) -> Vec<f64> {
    let mut rng = StdRng::seed_from_u64(seed);
    base.iter()
        .map(|x| x + amp * rng.random_range(-1.0..1.0))
        .collect()
}

/// Classical RK4 on ẋ = v, v̇ = M⁻¹ f(x) with fixed nodes held still: an integrator independent
/// of everything under test, used as the reference solution.
pub fn rk4_reference(sys: &System, energy: &dyn Energy, t_end: f64, steps: usize) -> Vec<f64> {
    let h = t_end / steps as f64;
    let n = sys.positions.len();
    let inv_m: Vec<f64> = (0..n)
        .map(|k| {
            if sys.fixed[k / 3] {
                0.0
            } else {
                1.0 / sys.masses[k / 3]
            }
        })
        .collect();
    let accel = |x: &[f64]| {
        let mut g = vec![0.0; n];
        energy.add_gradient(x, &mut g);
        g.iter()
            .zip(&inv_m)
            .map(|(g, w)| -g * w)
            .collect::<Vec<f64>>()
    };
    let (mut x, mut v) = (sys.positions.clone(), sys.velocities.clone());
    let axpy = |a: &[f64], s: f64, b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(a, b)| a + s * b)
            .collect::<Vec<f64>>()
    };
    for _ in 0..steps {
        let k1x = v.clone();
        let k1v = accel(&x);
        let k2x = axpy(&v, h / 2.0, &k1v);
        let k2v = accel(&axpy(&x, h / 2.0, &k1x));
        let k3x = axpy(&v, h / 2.0, &k2v);
        let k3v = accel(&axpy(&x, h / 2.0, &k2x));
        let k4x = axpy(&v, h, &k3v);
        let k4v = accel(&axpy(&x, h, &k3x));
        for i in 0..n {
            x[i] += h / 6.0 * (k1x[i] + 2.0 * k2x[i] + 2.0 * k3x[i] + k4x[i]);
            v[i] += h / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]);
        }
    }
    x
}

/// Least-squares slope of log(err) against log(h).
pub fn fitted_slope(h: &[f64], err: &[f64]) -> f64 {
    let lx: Vec<f64> = h.iter().map(|v| v.ln()).collect();
    let ly: Vec<f64> = err.iter().map(|v| v.ln()).collect();
    let n = lx.len() as f64;
    let (mx, my) = (lx.iter().sum::<f64>() / n, ly.iter().sum::<f64>() / n);
    let sxy: f64 = lx.iter().zip(&ly).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = lx.iter().map(|x| (x - mx).powi(2)).sum();
    sxy / sxx
}

/// ‖a − b‖∞.
pub fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
}
