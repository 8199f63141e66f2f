//! The two-step backward differentiation formula.

use super::{ForceFn, Integrator, Plan, StepInput};

/// BDF2 with constant step `h`:
///
/// $$ x^{n+1} - \tfrac{4}{3} x^n + \tfrac{1}{3} x^{n-1} = \tfrac{2h}{3} v^{n+1}, \qquad
///    v^{n+1} - \tfrac{4}{3} v^n + \tfrac{1}{3} v^{n-1} = \tfrac{2h}{3} M^{-1} f(x^{n+1}). $$
///
/// As a minimisation: `c h² = (2h/3)²`, `ŷ = (4xⁿ − xⁿ⁻¹)/3 + (2h/3)(4vⁿ − vⁿ⁻¹)/3`, and
/// `vⁿ⁺¹ = (xⁿ⁺¹ − (4xⁿ − xⁿ⁻¹)/3)/(2h/3)`. The first step (no history, or after `h` changed)
/// is backward Euler. Second order, L-stable.
///
/// ```
/// use optistep::integrator::{Bdf2, Integrator};
/// assert_eq!(Bdf2::new().order(), 2);
/// ```
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Bdf2 {
    /// (xⁿ⁻¹, vⁿ⁻¹, h of that step)
    previous: Option<(Vec<f64>, Vec<f64>, f64)>,
    /// the history the last rebuild staged, kept on commit
    staged: Option<(Vec<f64>, Vec<f64>, f64)>,
    /// whether the current plan is the backward-Euler start
    starting: bool,
}

impl Bdf2 {
    /// A BDF2 integrator with no history.
    pub fn new() -> Self {
        Self::default()
    }
}

impl Integrator for Bdf2 {
    fn name(&self) -> String {
        "bdf2".into()
    }

    fn order(&self) -> u32 {
        2
    }

    fn is_explicit(&self) -> bool {
        false
    }

    fn plan(&mut self, input: &StepInput, _force: &mut ForceFn) -> Plan {
        let h = input.h;
        match &self.previous {
            Some((xm, vm, hm)) if hm.to_bits() == h.to_bits() => {
                self.starting = false;
                let s = 2.0 * h / 3.0;
                let predictor = (0..input.x.len())
                    .map(|k| {
                        (4.0 * input.x[k] - xm[k]) / 3.0 + s * (4.0 * input.v[k] - vm[k]) / 3.0
                    })
                    .collect();
                Plan::Implicit {
                    weight: s * s,
                    predictor,
                    position_scale: 1.0,
                }
            }
            _ => {
                self.starting = true;
                let predictor = input
                    .x
                    .iter()
                    .zip(input.v)
                    .map(|(x, v)| x + h * v)
                    .collect();
                Plan::Implicit {
                    weight: h * h,
                    predictor,
                    position_scale: 1.0,
                }
            }
        }
    }

    fn rebuild(&mut self, input: &StepInput, y: &[f64], x_new: &mut [f64], v_new: &mut [f64]) {
        let h = input.h;
        x_new.copy_from_slice(y);
        match (&self.previous, self.starting) {
            (Some((xm, _, _)), false) => {
                let s = 2.0 * h / 3.0;
                for k in 0..y.len() {
                    v_new[k] = (y[k] - (4.0 * input.x[k] - xm[k]) / 3.0) / s;
                }
            }
            _ => {
                for k in 0..y.len() {
                    v_new[k] = (y[k] - input.x[k]) / h;
                }
            }
        }
        self.staged = Some((input.x.to_vec(), input.v.to_vec(), h));
    }

    fn commit(&mut self) {
        if let Some(s) = self.staged.take() {
            self.previous = Some(s);
        }
    }
}
