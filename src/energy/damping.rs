//! Damping as a dissipation potential, so the step stays a minimisation.

use super::membrane::Matrix9;
use super::{Energy, HessianMode, HessianTriplets, Membrane, Spring};
use nalgebra::{Matrix3, SVector, Vector3};

/// Rayleigh-type damping written as a potential in the step's unknown,
///
/// $$ D(x) = \frac{\alpha}{2h} \sum_i m_i \lVert x_i - x_i^n \rVert^2
///         + \frac{\beta}{2h} \sum_s k_s \big( u_s^\top (\Delta x_a - \Delta x_b) \big)^2, $$
///
/// with `Δx = x − xⁿ`, `xⁿ` the positions at the start of the step and `u_s` the unit direction
/// of spring `s` there: mass-proportional drag `α` (1/s) and stiffness-proportional damping `β`
/// (s) of each spring's stretch rate. With a membrane ([`Damping::with_membrane`]) `β` also
/// damps its strain rate: each triangle adds `β/(2h) Δxᵀ K_t Δx` with `K_t` its strain
/// stiffness at `xⁿ` (the StVK Hessian without the stress term,
/// `A h Bᵀ ∂²ψ/∂S² B` for `S = sym(Fⁿᵀ ΔF)`), so a rigid motion is never damped. The
/// gradient `α M Δx/h + …` is the damping force at the velocity `Δx/h`; the Hessian is
/// constant within a step and PSD. For rules whose unknown is
/// `y = xⁿ + γ(xⁿ⁺¹ − xⁿ)` (implicit midpoint: γ = ½) the force acts on `y`, i.e. with
/// coefficients scaled by γ. Explicit rules evaluate forces at `xⁿ`, where this force is zero:
/// they are undamped.
#[derive(Clone, Debug, PartialEq)]
pub struct Damping {
    alpha: f64,
    beta: f64,
    masses: Vec<f64>,
    springs: Vec<Spring>,
    start: Vec<f64>,
    directions: Vec<Vector3<f64>>,
    membrane: Option<Membrane>,
    /// β/h K_t per triangle, at the start of the step
    membrane_blocks: Vec<([usize; 3], Matrix9)>,
    h: f64,
}

impl Damping {
    /// Mass-proportional `alpha` (1/s) over nodes of `masses`, stiffness-proportional `beta` (s)
    /// over `springs`; `start` are the positions the first step starts from.
    pub fn new(
        alpha: f64,
        beta: f64,
        masses: &[f64],
        springs: &[Spring],
        start: &[f64],
        h: f64,
    ) -> Self {
        let mut d = Self {
            alpha,
            beta,
            masses: masses.to_vec(),
            springs: if beta > 0.0 {
                springs.to_vec()
            } else {
                Vec::new()
            },
            start: Vec::new(),
            directions: Vec::new(),
            membrane: None,
            membrane_blocks: Vec::new(),
            h,
        };
        d.begin_step(start, &[], h);
        d
    }

    /// Adds stiffness-proportional damping of `membrane`'s strain rate (with the same `β`).
    pub fn with_membrane(mut self, membrane: &Membrane) -> Self {
        if self.beta > 0.0 {
            self.membrane = Some(membrane.clone());
            let (start, h) = (self.start.clone(), self.h);
            self.begin_step(&start, &[], h);
        }
        self
    }

    fn triangle_delta(&self, x: &[f64], nodes: &[usize; 3]) -> SVector<f64, 9> {
        SVector::from_fn(|k, _| {
            let i = 3 * nodes[k / 3] + k % 3;
            x[i] - self.start[i]
        })
    }

    fn delta(&self, x: &[f64], s: &Spring) -> Vector3<f64> {
        let (a, b) = (3 * s.a, 3 * s.b);
        Vector3::from_fn(|c, _| (x[a + c] - self.start[a + c]) - (x[b + c] - self.start[b + c]))
    }
}

impl Energy for Damping {
    fn name(&self) -> &str {
        "damping"
    }

    fn energy(&self, x: &[f64]) -> f64 {
        let drag: f64 = self
            .masses
            .iter()
            .enumerate()
            .map(|(i, m)| {
                m * (0..3)
                    .map(|c| (x[3 * i + c] - self.start[3 * i + c]).powi(2))
                    .sum::<f64>()
            })
            .sum();
        let dash: f64 = self
            .springs
            .iter()
            .zip(&self.directions)
            .map(|(s, u)| s.stiffness * u.dot(&self.delta(x, s)).powi(2))
            .sum();
        let strain: f64 = self
            .membrane_blocks
            .iter()
            .map(|(nodes, k)| {
                let d = self.triangle_delta(x, nodes);
                d.dot(&(k * d))
            })
            .sum();
        0.5 / self.h * (self.alpha * drag + self.beta * dash) + 0.5 * strain
    }

    fn add_gradient(&self, x: &[f64], grad: &mut [f64]) {
        for (i, m) in self.masses.iter().enumerate() {
            for c in 0..3 {
                grad[3 * i + c] += self.alpha * m * (x[3 * i + c] - self.start[3 * i + c]) / self.h;
            }
        }
        for (s, u) in self.springs.iter().zip(&self.directions) {
            let f = u * (self.beta * s.stiffness * u.dot(&self.delta(x, s)) / self.h);
            for c in 0..3 {
                grad[3 * s.a + c] += f[c];
                grad[3 * s.b + c] -= f[c];
            }
        }
        for (nodes, k) in &self.membrane_blocks {
            let f = k * self.triangle_delta(x, nodes);
            for (p, &n) in nodes.iter().enumerate() {
                for c in 0..3 {
                    grad[3 * n + c] += f[3 * p + c];
                }
            }
        }
    }

    fn add_hessian(&self, _x: &[f64], _mode: HessianMode, out: &mut HessianTriplets) {
        for (i, m) in self.masses.iter().enumerate() {
            out.push_block(i, i, &(Matrix3::identity() * (self.alpha * m / self.h)));
        }
        for (s, u) in self.springs.iter().zip(&self.directions) {
            let k = u * u.transpose() * (self.beta * s.stiffness / self.h);
            out.push_block(s.a, s.a, &k);
            out.push_block(s.b, s.b, &k);
            out.push_block_pair(s.a, s.b, &(-k));
        }
        for (nodes, k) in &self.membrane_blocks {
            for (p, &np) in nodes.iter().enumerate() {
                for (q, &nq) in nodes.iter().enumerate() {
                    let block: Matrix3<f64> = k.fixed_view::<3, 3>(3 * p, 3 * q).into_owned();
                    out.push_block(np, nq, &block);
                }
            }
        }
    }

    fn is_dissipative(&self) -> bool {
        true
    }

    fn begin_step(&mut self, x: &[f64], _v: &[f64], h: f64) {
        self.start = x.to_vec();
        self.h = h;
        self.directions = self
            .springs
            .iter()
            .map(|s| {
                let d = Vector3::from_fn(|c, _| x[3 * s.a + c] - x[3 * s.b + c]);
                let l = d.norm();
                if l > 1e-150 {
                    d / l
                } else {
                    Vector3::zeros()
                }
            })
            .collect();
        self.membrane_blocks = match &self.membrane {
            Some(m) => {
                let scale = self.beta / h;
                let mut blocks = m.strain_stiffness(x);
                for (_, k) in &mut blocks {
                    *k *= scale;
                }
                blocks
            }
            None => Vec::new(),
        };
    }
}
