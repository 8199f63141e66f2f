//! The trust-region Newton direction: Steihaug–Toint CG on the exact Hessian, preconditioned
//! by a Cholesky factor that is reused for as long as it keeps the inner iterations cheap.
//!
//! At `y` with gradient `g`, the exact Hessian `H` is assembled (its products are all CG needs)
//! and the model `gᵀp + ½pᵀHp` minimised in `‖p‖_P ≤ Δ` ([`super::krylov::steihaug`]). The
//! preconditioner `P` is the Hessian with every element projected to PSD, `M/(c h²) + Σ ⌈∇²E_e⌉`,
//! which is positive definite by construction: its factorisation never fails, so no
//! factorisation is spent finding a shift. With `preconditioner = "exact"` each
//! refactorisation first tries `P = H` itself, unshifted: where `H` is positive definite (the
//! end of most steps) CG then converges in one iteration and the step is Newton's, and where
//! it is not the attempt stops at its first negative pivot and `P` is the projected Hessian.
//! `P` is refactorised only when CG with the current
//! factor — from an earlier iterate or an earlier time step — needs more than the refactor
//! budget of iterations; then the solve restarts with the fresh factor. Where `H` is
//! indefinite (compressed springs, buckled cloth) CG leaves along the first direction of
//! negative curvature, to the region's boundary.
//!
//! The radius is driven by the ratio `ρ` of the actual decrease of `g` to the model's, kept
//! across iterations and time steps: `ρ < ¼` shrinks it, `ρ > ¾` on the boundary doubles it,
//! and a line search along `p` that had to backtrack (a barrier's step bound, or a poor model)
//! shrinks it to the length it accepted. Both decreases in `ρ` carry an allowance for the
//! rounding of `g` (`10³ ε max(1, |g|)`), so that near a minimum, where they fall to it,
//! `ρ → 1` and the region can grow. The inner tolerance follows Eisenstat and Walker's
//! second choice, `η_k = 0.9 (‖g_k‖/‖g_{k−1}‖)²` safeguarded to `[η_min, ½]`, tightened to
//! `0.1` once the step residual is within a decade of the tolerance, so that a step the
//! convergence test accepts is an accurate Newton step.
//!
//! References: J. Nocedal and S. J. Wright, *Numerical Optimization*, ch. 4 and 7;
//! S. C. Eisenstat and H. F. Walker, SIAM J. Sci. Comput. 17, 1996.

use super::krylov::{self, Exit, Limits};
use super::newton::NewtonCache;
use super::{IncrementalPotential, Precision, Preconditioner, SolverSettings, StepStats};
use nalgebra::DVector;
use std::time::Instant;

/// Largest forcing term, and so the largest [`SolverSettings::inner_tolerance`] (its floor).
/// Measured on the benchmark cloth (2026-12-14): 0.5 cost a third more Newton iterations than
/// 0.1 for a few fewer inner ones; 0.01 saved no further iteration.
pub(crate) const ETA_MAX: f64 = 0.1;
/// Forcing term once the step residual is within a decade of the tolerance; a step counts as
/// a Newton step for the convergence test only when solved this accurately.
pub(crate) const ETA_NEAR: f64 = 0.1;
/// Inner iterations allowed with a fresh factor before the step is taken as it stands.
const FRESH_CAP: usize = 200;
/// A time step's first radius is at least this multiple of `(gᵀP⁻¹g)^{1/2}`.
const MIN_RADIUS: f64 = 2.0;
/// Round-off allowance added to both decreases in `ρ`, in units of `ε max(1, |g|)`.
const RHO_ALLOWANCE: f64 = 1e3;
/// Largest relative shift of a shifted preconditioner before the projected one is used.
const SHIFT_MAX: f64 = 1e2;

/// Largest bound on `κ(P)` for which the projected preconditioner is factorised in f32 when
/// `preconditioner_precision = "single"`: its solves are then accurate to `κ ε₃₂ ≲ 0.06`
/// relative, plenty for a preconditioner. Above it (stiff membranes, a stiffened barrier: on
/// such matrices f32 pivots lose every digit and may still come out positive, a factor that
/// preconditions nothing) the factorisation is in f64.
const SINGLE_MAX_CONDITION: f64 = 1e6;

/// An upper bound on the condition number of the projected preconditioner `P` (lower triangle
/// `values` on `pattern`), whose element Hessians are all PSD on top of the inertia `w`:
/// `λ_max(P) ≤ maxᵢ Σⱼ |Pᵢⱼ|` (Gershgorin) and `λ_min(P) ≥ minᵢ wᵢ` (`P − diag(w)` is PSD).
fn condition_bound(
    pattern: &super::assembly::HessianPattern,
    values: &[f64],
    inertia: &[f64],
) -> f64 {
    let mut rows = vec![0.0f64; pattern.n];
    for j in 0..pattern.n {
        let column = pattern.col_ptr[j]..pattern.col_ptr[j + 1];
        for (&i, v) in pattern.row_idx[column.clone()].iter().zip(&values[column]) {
            rows[i] += v.abs();
            if i != j {
                rows[j] += v.abs();
            }
        }
    }
    let largest = rows.iter().copied().fold(0.0f64, f64::max);
    let smallest = inertia.iter().copied().fold(f64::INFINITY, f64::min);
    largest / smallest
}

/// What the trust region keeps between iterations and time steps.
#[derive(Clone, Debug, Default)]
pub(crate) struct TrustRegion {
    /// radius `Δ` in the preconditioner's norm (`None` before the first iteration)
    pub radius: Option<f64>,
    /// whether the factor holds the preconditioner (of some earlier iterate)
    pub factored: bool,
    /// `‖g‖` of the previous iteration of this step, and its forcing term
    pub previous: Option<(f64, f64)>,
    /// whether no iteration of this time step has run yet
    pub first: bool,
    /// values of the preconditioner's matrix
    pub projected: Vec<f64>,
    /// relative shift of the last shifted preconditioner (0: the exact Hessian factorised)
    pub mu: f64,
    /// inner iterations of the last solve
    pub last_inner: usize,
    /// whether the factor is of the unshifted exact Hessian `H` (of the iterate it was
    /// factorised at): then `H` was positive definite there
    pub of_hessian: bool,
}

/// A trust-region direction and what produced it.
pub(crate) struct Direction {
    /// the step `p`
    pub p: DVector<f64>,
    /// the inner solve's outcome
    pub step: krylov::Step,
}

impl NewtonCache {
    /// Forgets the per-step state (the forcing history) at the start of a time step; the
    /// radius and the factor carry over.
    pub(crate) fn begin_trust_region_step(&mut self) {
        self.tr.previous = None;
        self.tr.first = true;
    }

    /// Refactorises the preconditioner at `y`: the shifted exact Hessian
    /// (`preconditioner = "shifted"`), `H` itself where it factorises (`"exact"`), else the
    /// projected Hessian. `false` if even that fails (then the caller falls back to the
    /// shifted exact Hessian).
    fn refactor_preconditioner(
        &mut self,
        ip: &IncrementalPotential,
        y: &[f64],
        settings: &SolverSettings,
        stats: &mut StepStats,
    ) -> bool {
        let shifted = settings.preconditioner == Preconditioner::Shifted;
        let (Some(pattern), Some(chol)) = (&self.pattern, &mut self.cholesky) else {
            return false;
        };
        // The factor no longer holds a shifted exact Hessian of the adaptive strategy.
        self.last_mu = 0.0;
        self.shifted = false;
        if shifted {
            let inertia = ip.inertia();
            let scale = pattern.max_relative_diagonal(&self.values, inertia);
            // The last shift that worked, tried a tenth smaller; from zero up ×10 otherwise.
            let mut mu = if self.tr.mu >= 1e-7 {
                self.tr.mu / 10.0
            } else {
                0.0
            };
            while mu <= SHIFT_MAX {
                self.tr.projected.clone_from(&self.values);
                if mu > 0.0 {
                    for (&s, &w) in pattern.diagonal.iter().zip(inertia) {
                        self.tr.projected[s as usize] += mu * w * scale;
                    }
                }
                let t = Instant::now();
                stats.numeric_factorizations += 1;
                let ok = chol.factorize(&pattern.col_ptr, &pattern.row_idx, &self.tr.projected);
                stats.timings.factorization += t.elapsed();
                if ok {
                    self.tr.mu = mu;
                    self.tr.factored = true;
                    self.tr.of_hessian = mu == 0.0;
                    return true;
                }
                mu = if mu == 0.0 { 1e-8 } else { mu * 10.0 };
            }
        }
        if settings.preconditioner == Preconditioner::Exact && self.factor_hessian(stats) {
            return true;
        }
        self.factor_projected(ip, y, settings, stats)
    }

    /// Factorises the unshifted exact Hessian (the assembled `values`) as the preconditioner:
    /// `true` if it is positive definite (then `P = H`).
    pub(crate) fn factor_hessian(&mut self, stats: &mut StepStats) -> bool {
        let (Some(pattern), Some(chol)) = (&self.pattern, &mut self.cholesky) else {
            return false;
        };
        let t = Instant::now();
        stats.numeric_factorizations += 1;
        let ok = chol.factorize(&pattern.col_ptr, &pattern.row_idx, &self.values);
        stats.timings.factorization += t.elapsed();
        if ok {
            self.tr.factored = true;
            self.tr.of_hessian = true;
        }
        ok
    }

    /// Assembles the projected Hessian at `y` into the preconditioner's values and factorises
    /// it (in f32 where [`SINGLE_MAX_CONDITION`] allows). `false` if even that fails.
    pub(crate) fn factor_projected(
        &mut self,
        ip: &IncrementalPotential,
        y: &[f64],
        settings: &SolverSettings,
        stats: &mut StepStats,
    ) -> bool {
        let filter = settings.filter.mode();
        let (Some(pattern), Some(chol)) = (&self.pattern, &mut self.cholesky) else {
            return false;
        };
        self.last_mu = 0.0;
        self.shifted = false;
        self.tr.of_hessian = false;
        let t = Instant::now();
        let map = ip.dof_map();
        ip.with_full(y, |x| {
            pattern.assemble(
                ip.energy(),
                x,
                &map.full_to_free,
                filter,
                ip.inertia(),
                &mut self.tr.projected,
            )
        });
        stats.timings.assembly += t.elapsed();
        let t = Instant::now();
        // f32 only where it provably resolves the matrix.
        let single = settings.preconditioner_precision == Precision::Single
            && condition_bound(pattern, &self.tr.projected, ip.inertia()) <= SINGLE_MAX_CONDITION;
        stats.numeric_factorizations += 1;
        let mut ok =
            single && chol.factorize_single(&pattern.col_ptr, &pattern.row_idx, &self.tr.projected);
        if single && !ok {
            // Not expected below the bound; f64 does what f32 could not.
            stats.numeric_factorizations += 1;
        }
        if !ok {
            ok = chol.factorize(&pattern.col_ptr, &pattern.row_idx, &self.tr.projected);
        }
        stats.timings.factorization += t.elapsed();
        self.tr.factored = ok;
        ok
    }

    /// The trust-region direction at `y` (the exact Hessian already assembled), or `None` if
    /// no preconditioner could be factorised.
    pub(crate) fn trust_region_direction(
        &mut self,
        ip: &IncrementalPotential,
        y: &[f64],
        grad: &DVector<f64>,
        settings: &SolverSettings,
        near_convergence: bool,
        stats: &mut StepStats,
    ) -> Option<Direction> {
        let mut fresh = false;
        // Reuse the factor only while it keeps solves short: one that needed more than half
        // the budget last time will not do better now, and trying it first wastes the budget.
        if !self.tr.factored || 2 * self.tr.last_inner > settings.refactor_after {
            if !self.refactor_preconditioner(ip, y, settings, stats) {
                return None;
            }
            fresh = true;
        }
        let gnorm = grad.norm();
        let eta = match self.tr.previous {
            None => ETA_MAX,
            Some((g_prev, eta_prev)) => {
                let mut eta = 0.9 * (gnorm / g_prev).powi(2);
                // Safeguard: do not drop the forcing term faster than the residual can follow.
                if 0.9 * eta_prev * eta_prev > 0.1 {
                    eta = eta.max(0.9 * eta_prev * eta_prev);
                }
                eta.clamp(settings.inner_tolerance, ETA_MAX)
            }
        };
        let eta = if near_convergence {
            eta.min(ETA_NEAR)
        } else {
            eta
        };
        self.tr.previous = Some((gnorm, eta));
        loop {
            let budget = if fresh {
                FRESH_CAP.max(settings.refactor_after)
            } else {
                settings.refactor_after
            };
            let step = self.steihaug(grad, eta, budget, stats);
            self.tr.last_inner = step.iterations;
            if step.exit == Exit::Capped && !fresh {
                // The lagged factor no longer preconditions well: refactorise here, solve again.
                if !self.refactor_preconditioner(ip, y, settings, stats) {
                    return None;
                }
                fresh = true;
                continue;
            }
            if self.tr.radius.is_none() {
                // The first region: twice the first step (or its length on the boundary).
                let first = if step.exit == Exit::Converged {
                    2.0 * step.norm
                } else {
                    step.norm
                };
                self.tr.radius = Some(first.max(f64::MIN_POSITIVE));
            }
            let p = DVector::from_column_slice(&step.p);
            return Some(Direction { p, step });
        }
    }

    /// One Steihaug–Toint solve with the current factor and radius.
    fn steihaug(
        &mut self,
        grad: &DVector<f64>,
        forcing: f64,
        max_iterations: usize,
        stats: &mut StepStats,
    ) -> krylov::Step {
        let (Some(pattern), Some(chol)) = (&self.pattern, &mut self.cholesky) else {
            unreachable!("a trust-region solve follows an assembly and a factorisation");
        };
        let values = &self.values;
        let mut solves = 0usize;
        let mut solve_time = std::time::Duration::ZERO;
        let limits = Limits {
            // No radius yet: the first step is the (inexact) Newton step, or on negative
            // curvature twice the preconditioned gradient's length.
            radius: self.tr.radius.unwrap_or(f64::INFINITY),
            forcing,
            max_iterations,
            // A time step's first region admits the full step when H ≈ P, whatever radius
            // the previous step's last, tiny corrections left.
            min_radius: if self.tr.first { MIN_RADIUS } else { 0.0 },
        };
        let step = krylov::steihaug(
            |v: &[f64], out: &mut [f64]| pattern.multiply(values, v, out),
            |r: &[f64], out: &mut [f64]| {
                let t = Instant::now();
                out.copy_from_slice(r);
                chol.solve_in_place(out);
                solves += 1;
                solve_time += t.elapsed();
            },
            grad.as_slice(),
            limits,
        );
        stats.solves += solves;
        stats.inner_iterations += step.iterations;
        stats.timings.solve += solve_time;
        step
    }

    /// Updates the radius from the accepted step length `alpha` along `p` and the actual
    /// decrease `actual` of `g`.
    pub(crate) fn update_radius(&mut self, d: &Direction, alpha: f64, actual: f64, cost: f64) {
        self.tr.first = false;
        let radius = d.step.radius;
        if !radius.is_finite() {
            return;
        }
        let predicted = -d.step.model_at(alpha);
        // ρ with a round-off allowance on both decreases (as Manopt's trust regions): near a
        // minimum both fall to the rounding of `g` itself, where their ratio says nothing and
        // `ρ → 1` lets the region grow again. Skipping such updates instead (a relative 1e-10
        // threshold) left the benchmark cloth at N = 81 taking 45 boundary steps of a radius
        // 4e-6 in one step, each decreasing `g` by 1e-12 of its 5 J.
        let delta = RHO_ALLOWANCE * f64::EPSILON * cost.abs().max(1.0);
        let rho = if predicted + delta > 0.0 {
            (actual + delta) / (predicted + delta)
        } else {
            0.0
        };
        let length = alpha * d.step.norm;
        let on_boundary = matches!(d.step.exit, Exit::Boundary | Exit::NegativeCurvature);
        let next = if alpha < 1.0 {
            length.max(1e-3 * radius)
        } else if rho < 0.25 {
            0.25 * length
        } else if rho > 0.75 && on_boundary {
            2.0 * radius
        } else if on_boundary {
            radius
        } else {
            // An interior Newton step: let the region grow past it.
            radius.max(2.0 * length)
        };
        if next.is_finite() && next > 0.0 {
            self.tr.radius = Some(next);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// A cache whose region has radius `radius`, and a full step to its boundary whose model
    /// predicts the decrease `predicted`.
    fn boundary_step(radius: f64, predicted: f64) -> (NewtonCache, Direction) {
        let mut cache = NewtonCache::new();
        cache.tr.radius = Some(radius);
        // m(p) = gᵀp + ½pᵀHp = −predicted with pᵀHp = predicted.
        let step = krylov::Step {
            p: vec![radius],
            radius,
            exit: Exit::Boundary,
            iterations: 1,
            norm: radius,
            slope: -1.5 * predicted,
            curvature: predicted,
            relative_residual: 0.5,
            preconditioned_residual: Vec::new(),
        };
        let p = DVector::from_column_slice(&step.p);
        (cache, Direction { p, step })
    }

    #[test]
    fn a_boundary_step_that_the_model_predicted_doubles_the_radius() {
        let (mut cache, d) = boundary_step(1e-3, 1e-4);
        cache.update_radius(&d, 1.0, 0.9e-4, 5.0);
        assert_relative_eq!(cache.tr.radius.unwrap(), 2e-3, max_relative = 1e-15);
    }

    #[test]
    fn a_poorly_predicted_step_shrinks_the_radius() {
        let (mut cache, d) = boundary_step(1e-3, 1e-4);
        cache.update_radius(&d, 1.0, 1e-5, 5.0);
        assert_relative_eq!(cache.tr.radius.unwrap(), 0.25e-3, max_relative = 1e-15);
    }

    /// Near a minimum the decreases fall to the rounding of `g`: a boundary step whose model
    /// and actual decrease are both 1e-12 of `|g| = 5` must still let the region grow, or the
    /// iteration crawls along a tiny radius (the benchmark cloth at N = 81 took 45 such steps
    /// of radius 4e-6 in one time step). Red with the old rule, which skipped the update when
    /// both decreases were below 1e-10 |g|, although the actual one is 80 % of the model's.
    #[test]
    fn decreases_at_the_rounding_of_g_let_the_region_grow() {
        let (mut cache, d) = boundary_step(4e-6, 5e-12);
        cache.update_radius(&d, 1.0, 4e-12, 5.0);
        assert_relative_eq!(cache.tr.radius.unwrap(), 8e-6, max_relative = 1e-15);
    }

    /// The allowance scales with `|g|`: the same decreases on a potential of 1e-3 J are far
    /// above its rounding, and a model that promised ten times the actual decrease shrinks the
    /// region.
    #[test]
    fn the_round_off_allowance_scales_with_g() {
        let (mut cache, d) = boundary_step(4e-6, 5e-12);
        cache.update_radius(&d, 1.0, 5e-13, 1e-3);
        assert_relative_eq!(cache.tr.radius.unwrap(), 1e-6, max_relative = 1e-12);
    }
}
