//! A user-defined integration rule — the three-step backward differentiation formula, BDF3 —
//! plugged into the same minimiser, and its order of accuracy measured on the smooth chain.
//!
//!     cargo run --release --example custom_integrator
//!
//! BDF3 for `ẋ = v`, `M v̇ = f(x)` with constant step `h`:
//!
//!     x¹ − (18x⁰ − 9x⁻¹ + 2x⁻²)/11 = (6h/11) v¹,   v¹ − (18v⁰ − 9v⁻¹ + 2v⁻²)/11 = (6h/11) M⁻¹f(x¹).
//!
//! Eliminating `v¹`, `x¹` minimises the incremental potential with `c h² = (6h/11)²` and
//! `ŷ = s + (6h/11) w` (`s`, `w` the position and velocity histories above), and
//! `v¹ = (x¹ − s)/(6h/11)`: the rule supplies only these, as every built-in rule does. Its
//! first two steps are trapezoid steps (local error O(h³)), so the start does not spoil the
//! third order.

use optistep::integrator::{ForceFn, Integrator, Plan, StepInput};
use optistep::scene::{builtin, Scene};
use optistep::solver::SolverSettings;
use optistep::Simulation;

/// BDF3 with a trapezoid start.
#[derive(Default)]
struct Bdf3 {
    /// `(x, v)` of the last steps, newest last (at most three)
    history: Vec<(Vec<f64>, Vec<f64>)>,
    /// (xⁿ, vⁿ) of the step being taken, kept on commit
    staged: Option<(Vec<f64>, Vec<f64>)>,
    /// the plan in progress: `(s, v-weight)` for BDF3, or `None` for a trapezoid step
    bdf: Option<Vec<f64>>,
}

impl Integrator for Bdf3 {
    fn name(&self) -> String {
        "bdf3".into()
    }

    fn order(&self) -> u32 {
        3
    }

    fn is_explicit(&self) -> bool {
        false
    }

    fn plan(&mut self, input: &StepInput, force: &mut ForceFn) -> Plan {
        let (x, v, h) = (input.x, input.v, input.h);
        if self.history.len() < 2 {
            // Trapezoid: ŷ = x + h v + (h²/4) M⁻¹ f(x).
            let mut f = vec![0.0; x.len()];
            force(x, &mut f);
            self.bdf = None;
            let predictor = (0..x.len())
                .map(|k| x[k] + h * v[k] + 0.25 * h * h * f[k] * input.inverse_mass[k])
                .collect();
            return Plan::Implicit {
                weight: 0.25 * h * h,
                predictor,
                position_scale: 1.0,
            };
        }
        let (x1, v1) = &self.history[self.history.len() - 1];
        let (x2, v2) = &self.history[self.history.len() - 2];
        let combine = |a: &[f64], b: &[f64], c: &[f64]| -> Vec<f64> {
            (0..a.len())
                .map(|k| (18.0 * a[k] - 9.0 * b[k] + 2.0 * c[k]) / 11.0)
                .collect()
        };
        let s = combine(x, x1, x2);
        let w = combine(v, v1, v2);
        let tau = 6.0 * h / 11.0;
        let predictor = s.iter().zip(&w).map(|(s, w)| s + tau * w).collect();
        self.bdf = Some(s);
        Plan::Implicit {
            weight: tau * tau,
            predictor,
            position_scale: 1.0,
        }
    }

    fn rebuild(&mut self, input: &StepInput, y: &[f64], x_new: &mut [f64], v_new: &mut [f64]) {
        let h = input.h;
        x_new.copy_from_slice(y);
        match &self.bdf {
            Some(s) => {
                let tau = 6.0 * h / 11.0;
                for k in 0..y.len() {
                    v_new[k] = (y[k] - s[k]) / tau;
                }
            }
            None => {
                for k in 0..y.len() {
                    v_new[k] = 2.0 * (y[k] - input.x[k]) / h - input.v[k];
                }
            }
        }
        self.staged = Some((input.x.to_vec(), input.v.to_vec()));
    }

    /// History moves on only with an accepted step.
    fn commit(&mut self) {
        if let Some(s) = self.staged.take() {
            self.history.push(s);
            if self.history.len() > 2 {
                self.history.remove(0);
            }
        }
    }
}

/// Positions of the smooth chain after `t_end` with BDF3 at step `h`.
fn run(h: f64, t_end: f64) -> Result<Vec<f64>, Box<dyn std::error::Error>> {
    let scene = Scene::parse(builtin("smooth-chain").ok_or("no smooth-chain")?)?;
    let settings = SolverSettings {
        tolerance: 1e-12,
        ..scene.solver.clone()
    };
    let mut sim = Simulation::with_integrator(
        scene.system.clone(),
        scene.energy()?,
        Box::new(Bdf3::default()),
        h,
        settings,
    )?;
    for _ in 0..(t_end / h).round() as usize {
        sim.step()?;
    }
    Ok(sim.system().positions.clone())
}

/// The observed order from self-convergence: the distances between successive halvings fall
/// like `h^p`, so the least-squares slope of their logarithms against `log h` is `p`.
fn observed_order(hs: &[f64], t_end: f64) -> Result<f64, Box<dyn std::error::Error>> {
    let runs = hs
        .iter()
        .map(|&h| run(h, t_end))
        .collect::<Result<Vec<_>, _>>()?;
    let gaps: Vec<f64> = runs
        .windows(2)
        .map(|w| {
            w[0].iter()
                .zip(&w[1])
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        })
        .collect();
    optistep::study::metrics::fitted_slope(&hs[..gaps.len()], &gaps)
        .ok_or_else(|| "no slope".into())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // Below h = 0.01 s the rule is in its asymptotic range (successive gaps fall by 7.4, 7.7).
    let hs = [0.01, 0.005, 0.0025, 0.00125];
    let p = observed_order(&hs, 0.64)?;
    println!("BDF3 on the smooth chain: observed order {p:.2} (theory 3)");
    Ok(())
}

#[cfg(test)]
mod tests {
    /// The user's rule is what it claims: third order, through the library's own minimiser.
    #[test]
    fn bdf3_is_third_order() {
        // BDF2 would give 2 and a first-order start 2 as well: 0.15 tells them apart.
        let p = super::observed_order(&[0.01, 0.005, 0.0025, 0.00125], 0.64).unwrap();
        assert!((p - 3.0).abs() < 0.15, "observed order {p}");
    }
}
