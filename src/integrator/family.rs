//! The two-rule family `(β, θ, γ)` and its named presets.

use super::{acceleration, ForceFn, Integrator, Plan, StepInput};

/// One rule for positions, one for velocities:
///
/// $$ x^{n+1} = x^n + h\big((1-\beta) v^n + \beta v^{n+1}\big), \qquad
///    M (v^{n+1} - v^n) = h\big((1-\theta) f(x^n) + \theta f(x^n + \gamma (x^{n+1} - x^n))\big). $$
///
/// With `β, θ, γ > 0` the unknown `y = xⁿ + γ(xⁿ⁺¹ − xⁿ)` minimises the incremental potential
/// with `c = γβθ` and `ŷ = xⁿ + γ h vⁿ + γβ(1−θ) h² M⁻¹ f(xⁿ)`; then
/// `xⁿ⁺¹ = xⁿ + (y − xⁿ)/γ` and `vⁿ⁺¹ = ((xⁿ⁺¹ − xⁿ)/h − (1−β) vⁿ)/β`.
/// With `β = 0`, `θ = 0` or `γ = 0` nothing is implicit and the step is two explicit updates.
///
/// It is second-order accurate exactly when `β = ½` and `θγ = ½` (trapezoid, implicit
/// midpoint), first-order otherwise.
///
/// ```
/// use optistep::integrator::{Integrator, TwoRuleFamily};
/// assert_eq!(TwoRuleFamily::trapezoid().order(), 2);
/// assert!(TwoRuleFamily::symplectic_euler().is_explicit());
/// assert!(!TwoRuleFamily::new(0.7, 0.6, 0.9).is_explicit());
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct TwoRuleFamily {
    beta: f64,
    theta: f64,
    gamma: f64,
    name: &'static str,
    scratch: Vec<f64>,
}

impl TwoRuleFamily {
    /// The family member `(β, θ, γ)`, each in `[0, 1]`.
    pub fn new(beta: f64, theta: f64, gamma: f64) -> Self {
        Self {
            beta,
            theta,
            gamma,
            name: "family",
            scratch: Vec::new(),
        }
    }

    fn preset(beta: f64, theta: f64, gamma: f64, name: &'static str) -> Self {
        Self {
            name,
            ..Self::new(beta, theta, gamma)
        }
    }

    /// `(0, 0, ·)`: positions and velocities from the old state.
    pub fn forward_euler() -> Self {
        Self::preset(0.0, 0.0, 1.0, "forward-euler")
    }

    /// `(1, 0, ·)`: velocity first, then position with the new velocity.
    pub fn symplectic_euler() -> Self {
        Self::preset(1.0, 0.0, 1.0, "symplectic-euler")
    }

    /// `(1, 1, 1)`.
    pub fn backward_euler() -> Self {
        Self::preset(1.0, 1.0, 1.0, "backward-euler")
    }

    /// `(½, ½, 1)`.
    pub fn trapezoid() -> Self {
        Self::preset(0.5, 0.5, 1.0, "trapezoid")
    }

    /// `(½, 1, ½)`.
    pub fn implicit_midpoint() -> Self {
        Self::preset(0.5, 1.0, 0.5, "implicit-midpoint")
    }

    /// `(β, θ, γ)`.
    pub fn parameters(&self) -> (f64, f64, f64) {
        (self.beta, self.theta, self.gamma)
    }
}

impl Integrator for TwoRuleFamily {
    fn name(&self) -> String {
        if self.name == "family" {
            format!(
                "family(beta={}, theta={}, gamma={})",
                self.beta, self.theta, self.gamma
            )
        } else {
            self.name.to_string()
        }
    }

    fn order(&self) -> u32 {
        let second =
            (self.beta - 0.5).abs() < 1e-14 && (self.theta * self.gamma - 0.5).abs() < 1e-14;
        if second {
            2
        } else {
            1
        }
    }

    fn is_explicit(&self) -> bool {
        self.beta == 0.0 || self.theta == 0.0 || self.gamma == 0.0
    }

    fn plan(&mut self, input: &StepInput, force: &mut ForceFn) -> Plan {
        let StepInput {
            x,
            v,
            h,
            inverse_mass,
        } = *input;
        let (beta, theta, gamma) = (self.beta, self.theta, self.gamma);
        let needs_old_force = theta < 1.0 || self.is_explicit();
        let a0 = &mut self.scratch;
        if needs_old_force {
            acceleration(x, inverse_mass, force, a0);
        }
        if theta == 0.0 || gamma == 0.0 {
            // Forces at xⁿ only: v first, then x.
            let v1: Vec<f64> = v.iter().zip(a0.iter()).map(|(v, a)| v + h * a).collect();
            let x1 = (0..x.len())
                .map(|k| x[k] + h * ((1.0 - beta) * v[k] + beta * v1[k]))
                .collect();
            return Plan::Explicit { x: x1, v: v1 };
        }
        if beta == 0.0 {
            // Positions from vⁿ only; the force at the γ-point is then known explicitly.
            let x1: Vec<f64> = x.iter().zip(v).map(|(x, v)| x + h * v).collect();
            let xg: Vec<f64> = x
                .iter()
                .zip(&x1)
                .map(|(x0, x1)| x0 + gamma * (x1 - x0))
                .collect();
            let mut ag = Vec::new();
            acceleration(&xg, inverse_mass, force, &mut ag);
            let v1 = (0..x.len())
                .map(|k| v[k] + h * ((1.0 - theta) * a0[k] + theta * ag[k]))
                .collect();
            return Plan::Explicit { x: x1, v: v1 };
        }
        let c = gamma * beta * theta;
        let predictor = (0..x.len())
            .map(|k| {
                let old_force = if needs_old_force {
                    gamma * beta * (1.0 - theta) * h * h * a0[k]
                } else {
                    0.0
                };
                x[k] + gamma * h * v[k] + old_force
            })
            .collect();
        Plan::Implicit {
            weight: c * h * h,
            predictor,
            position_scale: 1.0 / gamma,
        }
    }

    fn rebuild(&mut self, input: &StepInput, y: &[f64], x_new: &mut [f64], v_new: &mut [f64]) {
        let (beta, gamma, h) = (self.beta, self.gamma, input.h);
        for k in 0..y.len() {
            let x0 = input.x[k];
            x_new[k] = x0 + (y[k] - x0) / gamma;
            v_new[k] = ((x_new[k] - x0) / h - (1.0 - beta) * input.v[k]) / beta;
        }
    }
}
