//! Telling a minimiser from a saddle at a converged step, and leaving the saddle along a
//! direction of negative curvature.
//!
//! The step-size test certifies a stationary point of `g`; where the trust region's CG
//! converged with a preconditioner that is not a factor of the unshifted Hessian `H` (because
//! `H` failed to factorise at its last refactorisation), the point may be a saddle: a
//! compressed, unbuckled cloth whose buckling modes the gradient does not see (by symmetry),
//! so that CG — whose Krylov space grows from the gradient — converges before it meets their
//! curvature. [`NewtonCache::saddle_check`] then factorises `H` itself: if it is positive
//! definite the point is a minimiser and the factor serves as the next preconditioner; if not,
//! the smallest eigenvalue of the pencil `(H, P)`, `P` the (projected, positive definite)
//! preconditioner,
//!
//! ```text
//!     θ = min_v vᵀHv / vᵀPv,
//! ```
//!
//! is found by Lanczos on `P⁻¹H` in the `P` inner product ([`smallest_ritz_pair`]) from a fixed
//! pseudo-random start (the gradient's own Krylov space is the one that missed the mode), and
//! `v` — `vᵀHv = θ < 0`, `vᵀPv = 1`, signed so that `∇gᵀv ≤ 0` — is the direction the step
//! leaves along ([`escape_length`]). With `P ≈ H` away from the buckle the pencil's spectrum
//! clusters at 1 and the buckling modes stand apart below it, so a few tens of Lanczos steps
//! (one product with `H` and one solve with `P` each) resolve the most negative one.
//!
//! Reference: J. Nocedal and S. J. Wright, *Numerical Optimization*, §4.3 (the hard case) and
//! §7.1; J. J. Moré and D. C. Sorensen, *On the use of directions of negative curvature in a
//! modified Newton method*, Math. Programming 16, 1979.

use super::line_search::Start;
use super::newton::NewtonCache;
use super::{IncrementalPotential, StepStats};
use nalgebra::{DMatrix, DVector, SymmetricEigen};
use std::time::Instant;

/// Lanczos steps allowed in one saddle check.
pub(crate) const LANCZOS_STEPS: usize = 40;
/// Relative accuracy of the smallest Ritz value at which Lanczos stops: `|β_k s_k| ≤` this
/// `× |θ|` (the Ritz pair's residual bound).
const RITZ_TOLERANCE: f64 = 1e-2;
/// The curvature below which a direction counts as negative, relative to the preconditioner's
/// (`vᵀHv < −` this `× vᵀPv`): a rounding-level `θ` is no saddle to leave.
pub(crate) const NEGATIVE_CURVATURE_MIN: f64 = 1e-6;
/// A decrease of `g` along the escape direction is accepted when it is at least this fraction
/// of the curvature model's `½ α² |θ|`.
const ESCAPE_DECREASE: f64 = 0.25;
/// Doublings and halvings of the escape length allowed.
const ESCAPE_TRIALS: usize = 30;

/// What a saddle check found at a converged iterate.
pub(crate) enum SaddleCheck {
    /// `H` factorised: the point is a minimiser (the factor is `H`'s).
    Minimum,
    /// `H` did not factorise, and the pencil has a direction of negative curvature: `v`
    /// (`vᵀPv = 1`, `∇gᵀv ≤ 0`) with `vᵀHv = θ` (`θ` below −[`NEGATIVE_CURVATURE_MIN`]).
    Saddle { v: DVector<f64>, theta: f64 },
    /// `H` did not factorise but no negative curvature was resolved (a singular, not
    /// indefinite, `H`; or no preconditioner could be factorised): the test's verdict stands.
    Unresolved,
}

/// A reproducible pseudo-random vector with entries in `[−1, 1)` (xorshift64*): the same
/// start, and so the same escape, on every run.
fn pseudo_random(n: usize) -> Vec<f64> {
    let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
    (0..n)
        .map(|_| {
            state ^= state >> 12;
            state ^= state << 25;
            state ^= state >> 27;
            let bits = state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11;
            bits as f64 / (1u64 << 52) as f64 - 1.0
        })
        .collect()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The smallest eigenvalue `θ` of the pencil `(H, P)` (`P` positive definite) and its vector
/// `v`, normalised to `vᵀPv = 1`, from at most `max_steps` steps of Lanczos on `P⁻¹H` in the
/// `P` inner product, started from `P⁻¹ start`. `hessian_times(v, out)` sets `out = Hv`,
/// `preconditioner_solve(r, out)` sets `out = P⁻¹r`. Each step costs one of each; the basis
/// is kept `P`-orthonormal by full reorthogonalisation, and with `uⱼ = P qⱼ` carried beside
/// each basis vector no product with `P` is needed. Stops once the smallest Ritz value is
/// negative and resolved to [`RITZ_TOLERANCE`], or the Krylov space is exhausted. Returns
/// `(θ, v, steps)`, or `None` if a solve was not finite.
pub(crate) fn smallest_ritz_pair(
    mut hessian_times: impl FnMut(&[f64], &mut [f64]),
    mut preconditioner_solve: impl FnMut(&[f64], &mut [f64]),
    start: &[f64],
    max_steps: usize,
) -> Option<(f64, Vec<f64>, usize)> {
    let n = start.len();
    let mut q = vec![0.0; n];
    preconditioner_solve(start, &mut q);
    let mut u = start.to_vec();
    let norm = dot(&q, &u).sqrt();
    if !norm.is_finite() || norm == 0.0 {
        return None;
    }
    q.iter_mut().for_each(|x| *x /= norm);
    u.iter_mut().for_each(|x| *x /= norm);
    let (mut qs, mut us) = (vec![q], vec![u]);
    let (mut alphas, mut betas) = (Vec::new(), Vec::<f64>::new());
    let mut hq = vec![0.0; n];
    let mut w = vec![0.0; n];
    let mut best = None;
    for k in 0..max_steps.min(n) {
        hessian_times(&qs[k], &mut hq);
        let alpha = dot(&qs[k], &hq);
        // P w = H qₖ − αₖ uₖ − βₖ₋₁ uₖ₋₁, then w = P⁻¹(P w).
        let mut pw = hq.clone();
        pw.iter_mut().zip(&us[k]).for_each(|(x, u)| *x -= alpha * u);
        if k > 0 {
            let beta = betas[k - 1];
            pw.iter_mut()
                .zip(&us[k - 1])
                .for_each(|(x, u)| *x -= beta * u);
        }
        preconditioner_solve(&pw, &mut w);
        // Full reorthogonalisation in the P inner product: ⟨qᵢ, w⟩_P = qᵢᵀ (P w).
        for (qi, ui) in qs.iter().zip(&us) {
            let c = dot(qi, &pw);
            w.iter_mut().zip(qi).for_each(|(x, q)| *x -= c * q);
            pw.iter_mut().zip(ui).for_each(|(x, u)| *x -= c * u);
        }
        alphas.push(alpha);
        let beta = dot(&w, &pw).max(0.0).sqrt();
        if !alpha.is_finite() || !beta.is_finite() {
            return None;
        }
        // The smallest Ritz pair of the tridiagonal Tₖ.
        let m = alphas.len();
        let t = DMatrix::from_fn(m, m, |i, j| {
            if i == j {
                alphas[i]
            } else if i + 1 == j {
                betas[i]
            } else if j + 1 == i {
                betas[j]
            } else {
                0.0
            }
        });
        let eig = SymmetricEigen::new(t);
        let (imin, &theta) = eig
            .eigenvalues
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))?;
        let s = eig.eigenvectors.column(imin).into_owned();
        let residual = (beta * s[m - 1]).abs();
        best = Some((theta, s));
        let exhausted = beta <= 1e-14 * alpha.abs().max(1.0);
        if exhausted || (theta < 0.0 && residual <= RITZ_TOLERANCE * theta.abs()) {
            break;
        }
        betas.push(beta);
        qs.push(w.iter().map(|x| x / beta).collect());
        us.push(pw.iter().map(|x| x / beta).collect());
    }
    let (theta, s) = best?;
    let mut v = vec![0.0; n];
    for (qi, &si) in qs.iter().zip(s.iter()) {
        v.iter_mut().zip(qi).for_each(|(x, q)| *x += si * q);
    }
    Some((theta, v, s.len()))
}

impl NewtonCache {
    /// Tells a minimiser from a saddle at a converged iterate `y` whose exact Hessian is
    /// assembled (`values`) and whose trust-region factor is not of it (see the module docs):
    /// one factorisation of `H`, and where it fails one of the projected Hessian and a Lanczos
    /// run. The factorisations count in `numeric_factorizations`, the solves in `solves`.
    pub(crate) fn saddle_check(
        &mut self,
        ip: &IncrementalPotential,
        y: &[f64],
        grad: &DVector<f64>,
        settings: &super::SolverSettings,
        stats: &mut StepStats,
    ) -> SaddleCheck {
        if self.factor_hessian(stats) {
            // The factor of H at the solution: the next step's preconditioner.
            return SaddleCheck::Minimum;
        }
        if !self.factor_projected(ip, y, settings, stats) {
            return SaddleCheck::Unresolved;
        }
        let (Some(pattern), Some(chol)) = (&self.pattern, &mut self.cholesky) else {
            return SaddleCheck::Unresolved;
        };
        let values = &self.values;
        let start = pseudo_random(grad.len());
        let t = Instant::now();
        let mut solves = 0usize;
        let found = smallest_ritz_pair(
            |v, out| pattern.multiply(values, v, out),
            |r, out| {
                out.copy_from_slice(r);
                chol.solve_in_place(out);
                solves += 1;
            },
            &start,
            LANCZOS_STEPS,
        );
        stats.solves += solves;
        stats.timings.solve += t.elapsed();
        match found {
            Some((theta, v, _)) if theta < -NEGATIVE_CURVATURE_MIN => {
                let mut v = DVector::from_vec(v);
                if grad.dot(&v) > 0.0 {
                    v.neg_mut();
                }
                SaddleCheck::Saddle { v, theta }
            }
            _ => SaddleCheck::Unresolved,
        }
    }
}

/// The length `α` to leave a saddle by along `v = start.d` (`vᵀHv = θ < 0`, `vᵀPv = 1`):
/// starting from `alpha0` (the trust region's radius, `v`'s unit being the region's norm),
/// doubled while `g` keeps falling and halved until it falls by at least [`ESCAPE_DECREASE`]
/// of the curvature model `½ α² |θ|` (plus the slope's `α ∇gᵀv`), never beyond
/// `start.alpha_max` (the step bound). Returns `α` and `g(y + αv)`, or `None` if no such decrease is found: the
/// test's verdict then stands. Each trial is one evaluation of `g`, counted as a line-search
/// evaluation.
pub(crate) fn escape_length(
    ip: &IncrementalPotential,
    start: Start,
    theta: f64,
    alpha0: f64,
    stats: &mut StepStats,
) -> Option<(f64, f64)> {
    let Start {
        y,
        cost,
        grad,
        d: v,
        reference: _,
        alpha_max,
    } = start;
    let slope = grad.dot(v);
    let mut value = |alpha: f64| {
        stats.ls_evaluations += 1;
        let g = ip.value((y + v * alpha).as_slice());
        if g.is_finite() {
            g
        } else {
            f64::INFINITY
        }
    };
    let sufficient = |alpha: f64, g: f64| {
        g < cost && cost - g >= -ESCAPE_DECREASE * (alpha * slope + 0.5 * alpha * alpha * theta)
    };
    let mut alpha = alpha0.min(alpha_max);
    if !(alpha > 0.0 && alpha.is_finite()) {
        return None;
    }
    let mut g = value(alpha);
    if sufficient(alpha, g) {
        for _ in 0..ESCAPE_TRIALS {
            let longer = 2.0 * alpha;
            if longer > alpha_max {
                break;
            }
            let g_longer = value(longer);
            if g_longer >= g {
                break;
            }
            (alpha, g) = (longer, g_longer);
        }
        return Some((alpha, g));
    }
    for _ in 0..ESCAPE_TRIALS {
        alpha *= 0.5;
        g = value(alpha);
        if sufficient(alpha, g) {
            return Some((alpha, g));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// On a pencil with a known spectrum — `H = P^{1/2} Q diag(θ) Qᵀ P^{1/2}` for a dense SPD
    /// `P` — the smallest Ritz pair is `θ_min` and its vector satisfies `vᵀPv = 1` and
    /// `Hv = θ Pv`; the eigenvalues stand as a buckled cloth's do, one negative well below
    /// the cluster at 1.
    #[test]
    fn lanczos_finds_the_pencils_most_negative_eigenpair() {
        let n = 30;
        let r = pseudo_random(n * n);
        let a = DMatrix::from_fn(n, n, |i, j| r[i * n + j]);
        let p = &a * a.transpose() + DMatrix::identity(n, n) * n as f64;
        let l = p.clone().cholesky().unwrap().l();
        let q = a.clone().qr().q();
        let thetas = DVector::from_fn(n, |i, _| match i {
            0 => -0.3,
            1 => -0.01,
            _ => 1.0 + 0.05 * i as f64,
        });
        let h = &l * &q * DMatrix::from_diagonal(&thetas) * q.transpose() * l.transpose();
        let p_chol = p.clone().cholesky().unwrap();
        let start = pseudo_random(n);
        let (theta, v, steps) = smallest_ritz_pair(
            |x, out| out.copy_from_slice((&h * DVector::from_column_slice(x)).as_slice()),
            |b, out| out.copy_from_slice(p_chol.solve(&DVector::from_column_slice(b)).as_slice()),
            &start,
            LANCZOS_STEPS,
        )
        .unwrap();
        assert!(steps < n, "stopped on its tolerance: {steps} steps");
        assert_relative_eq!(theta, -0.3, max_relative = 1e-3);
        let v = DVector::from_vec(v);
        assert_relative_eq!(v.dot(&(&p * &v)), 1.0, epsilon = 1e-10);
        assert_relative_eq!(v.dot(&(&h * &v)), theta, epsilon = 1e-10);
        // The eigen-residual relative to ‖Pv‖, within the Ritz tolerance.
        let residual = (&h * &v - (&p * &v) * theta).norm() / (&p * &v).norm();
        assert!(residual < 1e-2, "{residual}");
    }

    /// A positive definite pencil: the smallest Ritz value is positive (no false saddle).
    #[test]
    fn lanczos_on_a_positive_definite_pencil_finds_no_negative_curvature() {
        let n = 20;
        let h = DMatrix::from_fn(n, n, |i, j| match i.abs_diff(j) {
            0 => 2.0,
            1 => -1.0,
            _ => 0.0,
        });
        let (theta, _, _) = smallest_ritz_pair(
            |x, out| out.copy_from_slice((&h * DVector::from_column_slice(x)).as_slice()),
            |b, out| out.copy_from_slice(b),
            &pseudo_random(n),
            n,
        )
        .unwrap();
        // λ_min of the 1-D Laplacian: 2 − 2 cos(π / (n + 1)).
        let exact = 2.0 - 2.0 * (std::f64::consts::PI / (n as f64 + 1.0)).cos();
        assert_relative_eq!(theta, exact, max_relative = 1e-6);
    }
}
