//! A quasi-Newton warm start for Newton: a few L-BFGS iterations on the incremental potential
//! with a constant initial Hessian, factorised once per simulation.
//!
//! The initial Hessian is `A = M/(c h²) + Σ_terms S_t`, each `S_t` a term's rest stiffness
//! ([`crate::energy::Energy::add_rest_stiffness`], projective dynamics' `Σ w SᵀS`). For springs
//! and as-rigid-as-possible energies a step `−A⁻¹∇g` *is* a projective-dynamics local–global
//! iteration (Bouaziz et al., SIGGRAPH 2014); with the L-BFGS update on top it is Liu, Bouaziz
//! and Kavan's quasi-Newton method (ACM TOG 36(4), 2017). `A` does not change under rotations,
//! so large rotations of stiff, nearly inextensible cloth — where Newton's linearisation mistakes
//! a rotation for a stretch and crawls — cost cheap solves with one factor instead of
//! factorisations. Each iteration is one gradient, one solve with that factor and a line search
//! on the true `g` (barriers' step bounds included), so every accepted point is feasible and
//! lower. Newton then converges from there; the step test is Newton's alone.

use super::assembly::HessianPattern;
use super::line_search::{self, Start};
use super::linear::SparseCholesky;
use super::{IncrementalPotential, LineSearchKind, SolverSettings, StepStats};
use nalgebra::DVector;
use std::collections::VecDeque;
use std::time::Instant;

/// Correction pairs kept.
const MEMORY: usize = 8;
/// The warm start hands over to Newton once its steps are below this multiple of the tolerance.
const HAND_OVER: f64 = 10.0;

/// The factorised initial Hessian.
pub(crate) struct WarmStart {
    pattern: HessianPattern,
    cholesky: SparseCholesky,
    values: Vec<f64>,
    /// `c h²` and DOF count it was factorised for
    weight: f64,
}

impl std::fmt::Debug for WarmStart {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WarmStart")
            .field("n", &self.pattern.n)
            .field("weight", &self.weight)
            .finish()
    }
}

impl WarmStart {
    /// Builds (or keeps) the factor of `M/(c h²) + Σ S_t` for `ip`; `None` if no term has a
    /// rest stiffness or the factorisation fails.
    pub(crate) fn prepare(
        slot: &mut Option<WarmStart>,
        ip: &IncrementalPotential,
        weight: f64,
        settings: &SolverSettings,
        stats: &mut StepStats,
    ) -> bool {
        let n = ip.dim();
        if let Some(w) = slot {
            if w.pattern.n == n && w.weight.to_bits() == weight.to_bits() {
                return true;
            }
        }
        *slot = None;
        let map = ip.dof_map();
        let energy = ip.energy();
        let t = Instant::now();
        let pattern = HessianPattern::build_with(&map.full_to_free, n, |sink| {
            energy.add_rest_stiffness(sink)
        });
        if pattern.nnz() == n {
            // Only the diagonal: no term has a rest stiffness.
            return false;
        }
        let mut values = Vec::new();
        pattern.assemble_with(&map.full_to_free, ip.inertia(), &mut values, |sink| {
            energy.add_rest_stiffness(sink)
        });
        stats.timings.assembly += t.elapsed();
        let t = Instant::now();
        let analysed =
            SparseCholesky::analyse(n, &pattern.col_ptr, &pattern.row_idx, settings.parallelism);
        stats.symbolic_factorizations += 1;
        let Ok(mut cholesky) = analysed else {
            stats.timings.factorization += t.elapsed();
            return false;
        };
        stats.numeric_factorizations += 1;
        let ok = cholesky.factorize(&pattern.col_ptr, &pattern.row_idx, &values);
        stats.timings.factorization += t.elapsed();
        if ok {
            *slot = Some(WarmStart {
                pattern,
                cholesky,
                values,
                weight,
            });
        }
        ok
    }

    /// The factor of the constant initial Hessian.
    pub(crate) fn cholesky(&mut self) -> &mut SparseCholesky {
        let _ = &self.values;
        &mut self.cholesky
    }
}

/// Up to `settings.warm_start` L-BFGS iterations from `y` with the initial Hessian whose
/// factor is `h0`; returns the last accepted point.
pub(crate) fn lbfgs(
    h0: &mut SparseCholesky,
    ip: &IncrementalPotential,
    y: DVector<f64>,
    settings: &SolverSettings,
    step_scale: f64,
    stats: &mut StepStats,
) -> DVector<f64> {
    {
        let n = y.len();
        let mut y = y;
        let t = Instant::now();
        let mut cost = ip.value(y.as_slice());
        let mut grad = DVector::zeros(n);
        ip.gradient_into(y.as_slice(), grad.as_mut_slice());
        stats.timings.assembly += t.elapsed();
        let mut pairs: VecDeque<(DVector<f64>, DVector<f64>, f64)> = VecDeque::new();
        for _ in 0..settings.warm_start {
            if !cost.is_finite() || grad.iter().any(|v| !v.is_finite()) {
                break;
            }
            // Two-loop recursion with H₀⁻¹ = A⁻¹.
            let mut q = grad.clone();
            let mut alphas = Vec::with_capacity(pairs.len());
            for (s, yv, rho) in pairs.iter().rev() {
                let a = rho * s.dot(&q);
                q.axpy(-a, yv, 1.0);
                alphas.push(a);
            }
            let t = Instant::now();
            h0.solve_in_place(q.as_mut_slice());
            stats.solves += 1;
            stats.timings.solve += t.elapsed();
            for ((s, yv, rho), a) in pairs.iter().zip(alphas.iter().rev()) {
                let b = rho * yv.dot(&q);
                q.axpy(a - b, s, 1.0);
            }
            let d = -q;
            if grad.dot(&d) >= 0.0 {
                break;
            }
            let t = Instant::now();
            let alpha_max = ip.max_step_fraction(y.as_slice(), d.as_slice()).min(1.0);
            if alpha_max.is_nan() || alpha_max <= 0.0 {
                stats.timings.line_search += t.elapsed();
                break;
            }
            let start = Start {
                y: &y,
                cost,
                reference: cost,
                grad: &grad,
                d: &d,
                alpha_max,
            };
            let mut scratch = StepStats::default();
            let accepted =
                line_search::search(LineSearchKind::RobustArmijo, ip, start, &mut scratch);
            stats.ls_evaluations += scratch.ls_evaluations;
            stats.ls_gradient_evaluations += scratch.ls_gradient_evaluations;
            stats.timings.line_search += t.elapsed();
            let Ok(a) = accepted else {
                break;
            };
            stats.warm_start_iterations += 1;
            let t = Instant::now();
            let mut g_new = DVector::zeros(n);
            ip.gradient_into(a.y.as_slice(), g_new.as_mut_slice());
            stats.timings.assembly += t.elapsed();
            let s = &a.y - &y;
            let yv = &g_new - &grad;
            let sy = s.dot(&yv);
            let moved = s.amax() * step_scale;
            if sy > 1e-12 * s.norm() * yv.norm() {
                if pairs.len() == MEMORY {
                    pairs.pop_front();
                }
                pairs.push_back((s, yv, 1.0 / sy));
            }
            y = a.y;
            cost = a.cost;
            grad = g_new;
            if moved < HAND_OVER * settings.tolerance {
                break;
            }
        }
        y
    }
}
