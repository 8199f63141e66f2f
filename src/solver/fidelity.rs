//! How far a step's second-order model holds, term by term.
//!
//! Along a step `Δx` from `x`, each energy term's actual change `ΔE = E(x + Δx) − E(x)` is set
//! beside its second-order Taylor model `m = ∇E·Δx + ½ Δxᵀ ∇²E Δx` (the exact Hessian, as the
//! trust region's model uses). The inertia `‖Δy‖²_M / (2 c h²)` is quadratic and predicted
//! exactly, so the gap between a step's actual and predicted decrease of `g` — what drives the
//! trust region's ratio `ρ` and so its radius — is the sum of the terms' gaps `ΔE − m`. The
//! term with the largest gap is the one whose nonlinearity limits the step: on a draping
//! cloth, the springs' geometric stiffening of a buckled fold (the quartic `k u⁴ / 8ℓ²` of a
//! compressed spring's transverse displacement `u`, which no quadratic model has), or the
//! contact's barrier and friction.
//!
//! Recorded per accepted iteration when [`super::SolverSettings::record_model_fidelity`] is
//! set (one energy value, one gradient and one Hessian quadratic form per term: a diagnostic,
//! not for timed runs); `newton_trace` prints it.

use crate::energy::{Energy, HessianMode, HessianTriplets};

/// One energy term's actual change along a step and its second-order model's prediction.
#[derive(Clone, Debug, PartialEq)]
pub struct TermFidelity {
    /// the term's name ([`Energy::name`])
    pub name: String,
    /// `E(x + Δx) − E(x)`, J
    pub actual: f64,
    /// `∇E·Δx + ½ Δxᵀ ∇²E Δx` with the term's exact Hessian, J (its gradient term alone for a
    /// term without a Hessian)
    pub model: f64,
}

impl TermFidelity {
    /// `actual − model`: positive where the term rose more (or fell less) than its model said.
    pub fn gap(&self) -> f64 {
        self.actual - self.model
    }
}

/// The model fidelity of one accepted Newton iteration.
#[derive(Clone, Debug, PartialEq)]
pub struct IterationFidelity {
    /// the iteration (1-based, as [`super::StepStats::newton_iterations`] counts)
    pub iteration: usize,
    /// one entry per energy term, in the order of the scene's energy
    pub terms: Vec<TermFidelity>,
}

impl IterationFidelity {
    /// The terms' summed gaps: how much less `g` fell than its exact second-order model said
    /// (the inertia is predicted exactly), so the model's ratio of actual to predicted
    /// decrease is `ρ = decrease / (decrease + shortfall)`.
    pub fn shortfall(&self) -> f64 {
        self.terms.iter().map(TermFidelity::gap).sum()
    }

    /// The term with the largest `|gap|`, if any.
    pub fn worst(&self) -> Option<&TermFidelity> {
        self.terms
            .iter()
            .max_by(|a, b| a.gap().abs().total_cmp(&b.gap().abs()))
    }
}

/// Each term of `energy` (the parts of a sum, recursively) along the step `dx` from `x` (full
/// DOFs).
///
/// ```
/// use optistep::energy::{EnergySet, Spring, Springs};
/// use optistep::solver::model_fidelity;
/// // A spring of rest length 1 stretched to 1.5, stretched a further 0.1: E = ½k(ℓ − L)²
/// // changes by ½(0.6² − 0.5²) = 0.055 and its model (exact along the spring's axis) agrees.
/// let mut set = EnergySet::new();
/// set.push(Springs::new(vec![Spring::new(0, 1, 1.0, 1.0)], 2).unwrap());
/// let x = [0.0, 0.0, 0.0, 1.5, 0.0, 0.0];
/// let dx = [0.0, 0.0, 0.0, 0.1, 0.0, 0.0];
/// let f = model_fidelity(&set, &x, &dx);
/// assert_eq!(f.len(), 1);
/// assert!((f[0].actual - 0.055).abs() < 1e-12 && f[0].gap().abs() < 1e-12);
/// ```
pub fn model_fidelity(energy: &dyn Energy, x: &[f64], dx: &[f64]) -> Vec<TermFidelity> {
    let mut out = Vec::new();
    let moved: Vec<f64> = x.iter().zip(dx).map(|(a, b)| a + b).collect();
    let identity = HessianTriplets::identity_map(x.len());
    let mut gradient = vec![0.0; x.len()];
    collect(energy, x, dx, &moved, &identity, &mut gradient, &mut out);
    out
}

fn collect(
    energy: &dyn Energy,
    x: &[f64],
    dx: &[f64],
    moved: &[f64],
    identity: &[u32],
    gradient: &mut [f64],
    out: &mut Vec<TermFidelity>,
) {
    let parts = energy.parts();
    if !parts.is_empty() {
        for part in parts {
            collect(part.as_ref(), x, dx, moved, identity, gradient, out);
        }
        return;
    }
    gradient.fill(0.0);
    energy.add_gradient(x, gradient);
    let slope: f64 = gradient.iter().zip(dx).map(|(g, d)| g * d).sum();
    let mut sink = HessianTriplets::quadratic(identity, dx);
    energy.add_hessian(x, HessianMode::Exact, &mut sink);
    let curvature = sink.quadratic_form().unwrap_or(0.0);
    out.push(TermFidelity {
        name: energy.name().to_string(),
        actual: energy.energy(moved) - energy.energy(x),
        model: slope + 0.5 * curvature,
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::{EnergySet, Gravity, Spring, Springs};
    use approx::assert_relative_eq;

    fn springs() -> Springs {
        Springs::new(vec![Spring::new(0, 1, 100.0, 1.0)], 2).unwrap()
    }

    /// A spring of rest length 1 along x, compressed to 0.9, its end moved sideways by `u`:
    /// `ℓ = √(0.81 + u²)`, and the model's gap is the quartic the quadratic model lacks.
    fn sideways(u: f64) -> Vec<TermFidelity> {
        let mut set = EnergySet::new();
        set.push(springs());
        set.push(Gravity::new([0.0, -9.81, 0.0], &[2.0, 3.0]));
        let x = [0.0, 0.0, 0.0, 0.9, 0.0, 0.0];
        let dx = [0.0, 0.0, 0.0, 0.0, u, 0.0];
        model_fidelity(&set, &x, &dx)
    }

    #[test]
    fn a_compressed_springs_sideways_step_has_the_quartic_gap() {
        let u = 0.05;
        let f = sideways(u);
        assert_eq!(f.len(), 2);
        let (spring, gravity) = (&f[0], &f[1]);
        // E(u) = ½k(√(0.81 + u²) − 1)²; its Taylor model at u = 0 is ½ E''(0) u² with
        // E''(0) = k(ℓ₀ − L)/ℓ₀ (the geometric stiffness of the compression, negative).
        let k = 100.0;
        let actual = 0.5 * k * ((0.81f64 + u * u).sqrt() - 1.0).powi(2) - 0.5 * k * 0.01;
        let model = 0.5 * k * (0.9 - 1.0) / 0.9 * u * u;
        assert_relative_eq!(spring.actual, actual, max_relative = 1e-9);
        assert_relative_eq!(spring.model, model, max_relative = 1e-9);
        // The compressed spring softens sideways (a buckling direction), the model predicts a
        // decrease, and the true energy falls by less: a positive gap.
        assert!(spring.model < 0.0 && spring.gap() > 0.0);
        // Gravity is linear: predicted exactly (the node of mass 3 moved up by u).
        assert_relative_eq!(gravity.actual, 3.0 * 9.81 * u, max_relative = 1e-12);
        assert!(gravity.gap().abs() < 1e-12);
    }

    /// The spring's gap is fourth order in the step: halving `u` divides it by 16. A model
    /// with a dropped ½ or a wrong curvature has a second-order gap and divides it by 4.
    #[test]
    fn the_gap_of_a_smooth_term_is_of_fourth_order_here() {
        let (a, b) = (sideways(0.02)[0].gap(), sideways(0.01)[0].gap());
        assert_relative_eq!(a / b, 16.0, max_relative = 1e-2);
    }

    /// A sum's parts are reported one by one, a nested sum flattened, and the worst is the
    /// spring's.
    #[test]
    fn nested_sums_report_each_term_and_the_worst_is_found() {
        let mut inner = EnergySet::new();
        inner.push(springs());
        let mut set = EnergySet::new();
        set.push(inner);
        set.push(Gravity::new([0.0, -9.81, 0.0], &[2.0, 3.0]));
        let x = [0.0, 0.0, 0.0, 0.9, 0.0, 0.0];
        let dx = [0.0, 0.0, 0.0, 0.0, 0.1, 0.0];
        let terms = model_fidelity(&set, &x, &dx);
        assert_eq!(terms.len(), 2);
        let it = IterationFidelity {
            iteration: 1,
            terms,
        };
        assert_eq!(it.worst().map(|t| t.name.as_str()), Some("springs"));
        // Gravity is linear, so the shortfall is the spring's gap alone.
        assert!(it.terms[0].gap() > 0.0);
        assert_relative_eq!(it.shortfall(), it.terms[0].gap(), max_relative = 1e-12);
    }
}
