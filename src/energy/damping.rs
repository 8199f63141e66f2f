//! Damping as a dissipation potential, so the step stays a minimisation.

use super::membrane::Matrix9;
use super::{Energy, HessianMode, HessianTriplets, Membrane, Spring, StepContext};
use crate::error::ModelError;
use crate::io::Num;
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
    coefficients: DampingCoefficients,
    masses: Vec<f64>,
    springs: Vec<Spring>,
    membrane: Option<Membrane>,
    /// the step in progress, set by [`Energy::begin_step`]
    step: Option<StepState>,
}

/// What damping lags at the start of a step.
#[derive(Clone, Debug, PartialEq)]
struct StepState {
    /// `xⁿ`
    start: Vec<f64>,
    /// `h`, s
    h: f64,
    /// each spring's unit direction at `xⁿ`
    directions: Vec<Vector3<f64>>,
    /// `β/h K_t` per triangle at `xⁿ`
    membrane_blocks: Vec<([usize; 3], Matrix9)>,
}

/// The two Rayleigh coefficients of [`Damping`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DampingCoefficients {
    /// mass-proportional `α`, 1/s (≥ 0)
    pub mass: f64,
    /// stiffness-proportional `β`, s (≥ 0)
    pub stiffness: f64,
}

impl DampingCoefficients {
    /// Both finite and non-negative; the error names `damping.mass` or `damping.stiffness`.
    pub fn validate(&self) -> Result<(), ModelError> {
        for (setting, v) in [
            ("damping.mass", self.mass),
            ("damping.stiffness", self.stiffness),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ModelError::Setting {
                    setting: setting.into(),
                    problem: format!("must be finite and >= 0, got {}", Num(v)),
                });
            }
        }
        Ok(())
    }

    /// Whether either coefficient is positive (otherwise the term is left out).
    pub fn any(&self) -> bool {
        self.mass > 0.0 || self.stiffness > 0.0
    }
}

impl Damping {
    /// Mass-proportional `α` (1/s) over nodes of `masses`, stiffness-proportional `β` (s) over
    /// `springs`. Validates the coefficients. The step's start `xⁿ` and `h` come from
    /// [`Energy::begin_step`]; before the first step the potential is zero.
    ///
    /// ```
    /// use optistep::energy::{Damping, DampingCoefficients, Energy, StepContext};
    /// let c = DampingCoefficients { mass: 2.0, stiffness: 0.0 };
    /// let mut d = Damping::new(c, &[0.5], &[]).unwrap();
    /// d.begin_step(&StepContext { x: &[0.0; 3], v: &[0.0; 3], t: 0.0, h: 0.1 });
    /// // α/(2h) m ‖x − xⁿ‖² = 2/0.2 · 0.5 · 0.01
    /// assert!((d.energy(&[0.1, 0.0, 0.0]) - 0.05).abs() < 1e-15);
    /// ```
    pub fn new(
        coefficients: DampingCoefficients,
        masses: &[f64],
        springs: &[Spring],
    ) -> Result<Self, ModelError> {
        coefficients.validate()?;
        Ok(Self {
            coefficients,
            masses: masses.to_vec(),
            springs: if coefficients.stiffness > 0.0 {
                springs.to_vec()
            } else {
                Vec::new()
            },
            membrane: None,
            step: None,
        })
    }

    /// Adds stiffness-proportional damping of `membrane`'s strain rate (with the same `β`).
    pub fn with_membrane(mut self, membrane: &Membrane) -> Self {
        if self.coefficients.stiffness > 0.0 {
            self.membrane = Some(membrane.clone());
        }
        self
    }
}

impl StepState {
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
        let Some(st) = &self.step else {
            return 0.0;
        };
        let (alpha, beta) = (self.coefficients.mass, self.coefficients.stiffness);
        let drag: f64 = self
            .masses
            .iter()
            .enumerate()
            .map(|(i, m)| {
                m * (0..3)
                    .map(|c| (x[3 * i + c] - st.start[3 * i + c]).powi(2))
                    .sum::<f64>()
            })
            .sum();
        let dash: f64 = self
            .springs
            .iter()
            .zip(&st.directions)
            .map(|(s, u)| s.stiffness * u.dot(&st.delta(x, s)).powi(2))
            .sum();
        let strain: f64 = st
            .membrane_blocks
            .iter()
            .map(|(nodes, k)| {
                let d = st.triangle_delta(x, nodes);
                d.dot(&(k * d))
            })
            .sum();
        0.5 / st.h * (alpha * drag + beta * dash) + 0.5 * strain
    }

    fn add_gradient(&self, x: &[f64], grad: &mut [f64]) {
        let Some(st) = &self.step else {
            return;
        };
        let (alpha, beta) = (self.coefficients.mass, self.coefficients.stiffness);
        for (i, m) in self.masses.iter().enumerate() {
            for c in 0..3 {
                grad[3 * i + c] += alpha * m * (x[3 * i + c] - st.start[3 * i + c]) / st.h;
            }
        }
        for (s, u) in self.springs.iter().zip(&st.directions) {
            let f = u * (beta * s.stiffness * u.dot(&st.delta(x, s)) / st.h);
            for c in 0..3 {
                grad[3 * s.a + c] += f[c];
                grad[3 * s.b + c] -= f[c];
            }
        }
        for (nodes, k) in &st.membrane_blocks {
            let f = k * st.triangle_delta(x, nodes);
            for (p, &n) in nodes.iter().enumerate() {
                for c in 0..3 {
                    grad[3 * n + c] += f[3 * p + c];
                }
            }
        }
    }

    fn add_hessian(&self, _x: &[f64], _mode: HessianMode, out: &mut HessianTriplets) {
        // The same entries before the first step (zeros): the pattern must not depend on it.
        let (alpha, beta) = (self.coefficients.mass, self.coefficients.stiffness);
        let (h, directions, blocks) = match &self.step {
            Some(st) => (st.h, Some(&st.directions), Some(&st.membrane_blocks)),
            None => (f64::INFINITY, None, None),
        };
        for (i, m) in self.masses.iter().enumerate() {
            out.push_block(i, i, &(Matrix3::identity() * (alpha * m / h)));
        }
        for (k, s) in self.springs.iter().enumerate() {
            let k = match directions {
                Some(d) => d[k] * d[k].transpose() * (beta * s.stiffness / h),
                None => Matrix3::zeros(),
            };
            out.push_block(s.a, s.a, &k);
            out.push_block(s.b, s.b, &k);
            out.push_block_pair(s.a, s.b, &(-k));
        }
        if let Some(m) = &self.membrane {
            for (t, nodes) in m.triangles().enumerate() {
                let k = blocks.map_or(Matrix9::zeros(), |b| b[t].1);
                for (p, &np) in nodes.iter().enumerate() {
                    for (q, &nq) in nodes.iter().enumerate() {
                        let block: Matrix3<f64> = k.fixed_view::<3, 3>(3 * p, 3 * q).into_owned();
                        out.push_block(np, nq, &block);
                    }
                }
            }
        }
    }

    fn is_dissipative(&self) -> bool {
        true
    }

    fn begin_step(&mut self, step: &StepContext) {
        let (x, h) = (step.x, step.h);
        let directions = self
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
        let membrane_blocks = match &self.membrane {
            Some(m) => {
                let scale = self.coefficients.stiffness / h;
                let mut blocks = m.strain_stiffness(x);
                for (_, k) in &mut blocks {
                    *k *= scale;
                }
                blocks
            }
            None => Vec::new(),
        };
        self.step = Some(StepState {
            start: x.to_vec(),
            h,
            directions,
            membrane_blocks,
        });
    }
}
