//! Preconditioned conjugate gradients inside a trust region (Steihaug–Toint).
//!
//! Minimises the quadratic model `m(p) = gᵀp + ½ pᵀHp` over `‖p‖_P ≤ Δ` approximately, where
//! `P` is the preconditioner (applied only through `P⁻¹`, a sparse Cholesky solve) and
//! `‖p‖²_P = pᵀPp`. The iteration stops when the residual has fallen to `η ‖g‖_{P⁻¹}` (the
//! forcing term of inexact Newton), when a direction of non-positive curvature `dᵀHd ≤ 0` is met
//! (then the step follows it to the boundary: the direction a buckling or a saddle needs, found
//! without a factorisation of the indefinite `H`), or when the step reaches the boundary.
//!
//! The `P`-norms are updated by recurrences, so `P` itself is never applied: with `z = P⁻¹r`,
//! `‖d_k‖²_P = r_kᵀz_k + β²‖d_{k−1}‖²_P`, `p_kᵀPd_k = β(p_{k−1}ᵀPd_{k−1} + α‖d_{k−1}‖²_P)`
//! (A. R. Conn, N. I. M. Gould, Ph. L. Toint, *Trust-Region Methods*, SIAM 2000, §7.5;
//! T. Steihaug, SIAM J. Numer. Anal. 20, 1983). From `p₀ = 0` the iterates' `P`-norms grow
//! monotonically and the model decreases monotonically, so every exit is a descent step.

/// Why the iteration stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Exit {
    /// The residual met the forcing term inside the region.
    Converged,
    /// The step reached the trust-region boundary.
    Boundary,
    /// Non-positive curvature was met; the step follows it to the boundary.
    NegativeCurvature,
    /// The iteration cap was reached inside the region.
    Capped,
}

impl Exit {
    /// The name written in tables: `converged`, `boundary`, `negative-curvature`, `capped`.
    pub fn name(self) -> &'static str {
        match self {
            Exit::Converged => "converged",
            Exit::Boundary => "boundary",
            Exit::NegativeCurvature => "negative-curvature",
            Exit::Capped => "capped",
        }
    }
}

/// The outcome of [`steihaug`].
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// the step `p`
    pub p: Vec<f64>,
    /// the radius the solve used
    pub radius: f64,
    /// why it stopped
    pub exit: Exit,
    /// CG iterations (one `H` product and one `P⁻¹` solve each)
    pub iterations: usize,
    /// `‖p‖_P`
    pub norm: f64,
    /// `gᵀp`
    pub slope: f64,
    /// `pᵀHp`
    pub curvature: f64,
    /// the final relative residual `‖r‖_{P⁻¹} / ‖g‖_{P⁻¹}`
    pub relative_residual: f64,
    /// `P⁻¹r` at a [`Exit::Converged`] exit (empty at the others): with `P ≈ H` it
    /// approximates `H⁻¹r = p − p*`, how far `p` is from the model's minimiser `p*`
    pub preconditioned_residual: Vec<f64>,
}

impl Step {
    /// The model's value `m(p) = gᵀp + ½ pᵀHp` (negative: a decrease).
    pub fn model(&self) -> f64 {
        self.slope + 0.5 * self.curvature
    }

    /// At a [`Exit::Converged`] exit, `p − P⁻¹r`: the estimate of the model's minimiser
    /// `−H⁻¹g` that one more preconditioned Richardson step gives. Its error is
    /// `P⁻¹(P − H)(p − p*)`: small when `P ≈ H`, and large — so a step-size test on it
    /// fails — when `P` has a near-null mode CG's residual test was fooled by (a residual that
    /// has fallen in the `P⁻¹`-norm because its component along that mode has, while the rest
    /// of it has not). `None` at the other exits.
    pub fn newton_estimate(&self) -> Option<Vec<f64>> {
        (self.exit == Exit::Converged && self.preconditioned_residual.len() == self.p.len()).then(
            || {
                self.p
                    .iter()
                    .zip(&self.preconditioned_residual)
                    .map(|(p, z)| p - z)
                    .collect()
            },
        )
    }

    /// The model's value at `αp`.
    pub fn model_at(&self, alpha: f64) -> f64 {
        alpha * self.slope + 0.5 * alpha * alpha * self.curvature
    }
}

/// What [`steihaug`] may do.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// trust-region radius `Δ` in the `P`-norm (infinite: no region; negative curvature then
    /// goes to twice the preconditioned gradient's length `2 (gᵀP⁻¹g)^{1/2}`)
    pub radius: f64,
    /// forcing term `η`: stop at `‖r‖_{P⁻¹} ≤ η ‖g‖_{P⁻¹}`
    pub forcing: f64,
    /// iteration cap
    pub max_iterations: usize,
    /// the radius is at least this multiple of the preconditioned gradient's length
    /// `(gᵀP⁻¹g)^{1/2}` (the length of the first step when `H = P`); 0 for none
    pub min_radius: f64,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The largest `τ ≥ 0` with `‖p + τ d‖_P = Δ`, from `‖p‖²_P`, `pᵀPd`, `‖d‖²_P`.
fn to_boundary(pp: f64, pd: f64, dd: f64, radius: f64) -> f64 {
    let c = pp - radius * radius;
    // c ≤ 0 (p inside): the positive root, in the cancellation-free form.
    let disc = (pd * pd - dd * c).max(0.0);
    if pd >= 0.0 {
        -c / (pd + disc.sqrt())
    } else {
        (-pd + disc.sqrt()) / dd
    }
}

/// Steihaug–Toint CG for `min gᵀp + ½pᵀHp, ‖p‖_P ≤ Δ`. `hessian(v, out)` writes `Hv`,
/// `precondition(r, out)` writes `P⁻¹r`.
///
/// ```
/// use optistep::solver::krylov::{steihaug, Exit, Limits};
/// // H = diag(2, 1): the model's minimiser −H⁻¹g = (−1, −2), inside a radius of 10.
/// let h = |v: &[f64], out: &mut [f64]| { out[0] = 2.0 * v[0]; out[1] = v[1]; };
/// let identity = |r: &[f64], out: &mut [f64]| out.copy_from_slice(r);
/// let limits = Limits { radius: 10.0, forcing: 1e-12, max_iterations: 10, min_radius: 0.0 };
/// let s = steihaug(h, identity, &[2.0, 2.0], limits);
/// assert_eq!(s.exit, Exit::Converged);
/// assert!((s.p[0] + 1.0).abs() < 1e-12 && (s.p[1] + 2.0).abs() < 1e-12);
/// ```
pub fn steihaug(
    mut hessian: impl FnMut(&[f64], &mut [f64]),
    mut precondition: impl FnMut(&[f64], &mut [f64]),
    g: &[f64],
    limits: Limits,
) -> Step {
    let n = g.len();
    let mut p = vec![0.0; n];
    let mut r = g.to_vec();
    let mut z = vec![0.0; n];
    precondition(&r, &mut z);
    let mut d: Vec<f64> = z.iter().map(|v| -v).collect();
    let mut hd = vec![0.0; n];
    let mut rz = dot(&r, &z);
    let rz0 = rz;
    let (mut pp, mut pd, mut dd): (f64, f64, f64) = (0.0, 0.0, rz);
    let (mut slope, mut curvature) = (0.0, 0.0);
    let mut iterations = 0;
    let limits = Limits {
        radius: limits.radius.max(limits.min_radius * rz0.max(0.0).sqrt()),
        ..limits
    };
    let radius_used = limits.radius;
    let finish = |p: Vec<f64>, exit, iterations, pp: f64, slope, curvature, rz: f64| Step {
        p,
        radius: radius_used,
        exit,
        iterations,
        norm: pp.max(0.0).sqrt(),
        slope,
        curvature,
        relative_residual: if rz0 > 0.0 {
            (rz.max(0.0) / rz0).sqrt()
        } else {
            0.0
        },
        preconditioned_residual: Vec::new(),
    };
    if rz0 <= 0.0 || !rz0.is_finite() {
        let mut step = finish(p, Exit::Converged, 0, 0.0, 0.0, 0.0, rz);
        step.preconditioned_residual = z;
        return step;
    }
    let target = limits.forcing * limits.forcing * rz0;
    while iterations < limits.max_iterations {
        iterations += 1;
        hessian(&d, &mut hd);
        let dhd = dot(&d, &hd);
        let gd = dot(g, &d);
        // p's own Hessian term: pᵀHd (for the model along the boundary step).
        let phd = dot(&p, &hd);
        if dhd <= 0.0 || !dhd.is_finite() {
            // Without a region (an infinite radius), go twice the preconditioned gradient's
            // length, or twice as far as the step has come.
            let radius = if limits.radius.is_finite() {
                limits.radius
            } else {
                2.0 * rz0.sqrt().max(pp.max(0.0).sqrt())
            };
            let tau = to_boundary(pp, pd, dd, radius);
            for (pi, di) in p.iter_mut().zip(&d) {
                *pi += tau * di;
            }
            slope += tau * gd;
            curvature += 2.0 * tau * phd + tau * tau * dhd;
            let pp_new = pp + 2.0 * tau * pd + tau * tau * dd;
            return finish(
                p,
                Exit::NegativeCurvature,
                iterations,
                pp_new,
                slope,
                curvature,
                rz,
            );
        }
        let alpha = rz / dhd;
        let pp_next = pp + 2.0 * alpha * pd + alpha * alpha * dd;
        if pp_next >= limits.radius * limits.radius {
            let tau = to_boundary(pp, pd, dd, limits.radius);
            for (pi, di) in p.iter_mut().zip(&d) {
                *pi += tau * di;
            }
            slope += tau * gd;
            curvature += 2.0 * tau * phd + tau * tau * dhd;
            let pp_new = pp + 2.0 * tau * pd + tau * tau * dd;
            return finish(p, Exit::Boundary, iterations, pp_new, slope, curvature, rz);
        }
        for (pi, di) in p.iter_mut().zip(&d) {
            *pi += alpha * di;
        }
        slope += alpha * gd;
        curvature += 2.0 * alpha * phd + alpha * alpha * dhd;
        pp = pp_next;
        for (ri, hi) in r.iter_mut().zip(&hd) {
            *ri += alpha * hi;
        }
        precondition(&r, &mut z);
        let rz_next = dot(&r, &z);
        if rz_next <= target {
            let mut step = finish(
                p,
                Exit::Converged,
                iterations,
                pp,
                slope,
                curvature,
                rz_next,
            );
            step.preconditioned_residual = z;
            return step;
        }
        let beta = rz_next / rz;
        rz = rz_next;
        pd = beta * (pd + alpha * dd);
        dd = rz + beta * beta * dd;
        for (di, zi) in d.iter_mut().zip(&z) {
            *di = -zi + beta * *di;
        }
    }
    finish(p, Exit::Capped, iterations, pp, slope, curvature, rz)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    /// A dense symmetric matrix as closures.
    fn apply(a: &DMatrix<f64>) -> impl Fn(&[f64], &mut [f64]) + '_ {
        move |v, out| {
            let y = a * DVector::from_column_slice(v);
            out.copy_from_slice(y.as_slice());
        }
    }

    #[test]
    fn solves_a_positive_definite_model_with_a_preconditioner() {
        // A = Q diag(1..6) Qᵀ-ish: a fixed SPD 6×6; preconditioner its diagonal.
        let b = DMatrix::from_fn(6, 6, |i, j| ((i * 5 + j * 3) % 7) as f64 - 3.0);
        let a = &b * b.transpose() + DMatrix::identity(6, 6);
        let g: Vec<f64> = (0..6).map(|i| (i as f64 * 0.7).sin()).collect();
        let diag: Vec<f64> = (0..6).map(|i| a[(i, i)]).collect();
        let precondition = |r: &[f64], out: &mut [f64]| {
            for k in 0..6 {
                out[k] = r[k] / diag[k];
            }
        };
        let limits = Limits {
            radius: 1e6,
            forcing: 1e-12,
            max_iterations: 50,
            min_radius: 0.0,
        };
        let s = steihaug(apply(&a), precondition, &g, limits);
        assert_eq!(s.exit, Exit::Converged);
        let newton = a
            .clone()
            .lu()
            .solve(&-DVector::from_vec(g.clone()))
            .unwrap();
        assert!((DVector::from_vec(s.p.clone()) - &newton).amax() < 1e-9);
        // The tracked P-norm, slope and curvature are those of p (P = diag).
        let pv = DVector::from_vec(s.p.clone());
        let pp: f64 = (0..6).map(|k| diag[k] * pv[k] * pv[k]).sum();
        assert!((s.norm - pp.sqrt()).abs() < 1e-9 * pp.sqrt());
        assert!((s.curvature - pv.dot(&(&a * &pv))).abs() < 1e-9 * s.curvature.abs());
        assert!((s.slope - pv.dot(&DVector::from_vec(g))).abs() < 1e-12);
    }

    #[test]
    fn stops_on_the_boundary_and_follows_negative_curvature() {
        // A saddle: H = diag(1, −1), g = (1, 0.1). CG meets the negative direction and goes
        // to the boundary along it, with a model decrease.
        let a = DMatrix::from_diagonal(&DVector::from_vec(vec![1.0, -1.0]));
        let identity = |r: &[f64], out: &mut [f64]| out.copy_from_slice(r);
        let g = [1.0, 0.1];
        let limits = Limits {
            radius: 2.0,
            forcing: 1e-10,
            max_iterations: 10,
            min_radius: 0.0,
        };
        let s = steihaug(apply(&a), identity, &g, limits);
        assert!(matches!(s.exit, Exit::NegativeCurvature | Exit::Boundary));
        assert!((s.norm - 2.0).abs() < 1e-12);
        let norm = (s.p[0] * s.p[0] + s.p[1] * s.p[1]).sqrt();
        assert!((norm - 2.0).abs() < 1e-12);
        assert!(s.model() < 0.0 && s.slope < 0.0);
        // The model value it reports is the model at p.
        let pv = DVector::from_vec(s.p.clone());
        let m = pv.dot(&DVector::from_vec(g.to_vec())) + 0.5 * pv.dot(&(&a * &pv));
        assert!((s.model() - m).abs() < 1e-12);
        // A small radius: the first direction is cut at the boundary.
        let small = Limits {
            radius: 0.1,
            ..limits
        };
        let s = steihaug(apply(&a), identity, &g, small);
        assert_eq!(s.exit, Exit::Boundary);
        assert!((s.norm - 0.1).abs() < 1e-12);
    }

    #[test]
    fn a_loose_forcing_term_stops_early() {
        let b = DMatrix::from_fn(8, 8, |i, j| ((i * 3 + j * 7) % 11) as f64 - 5.0);
        let a = &b * b.transpose() + DMatrix::identity(8, 8) * 0.1;
        let identity = |r: &[f64], out: &mut [f64]| out.copy_from_slice(r);
        let g = vec![1.0; 8];
        let loose = Limits {
            radius: 1e9,
            forcing: 0.5,
            max_iterations: 100,
            min_radius: 0.0,
        };
        let tight = Limits {
            forcing: 1e-10,
            ..loose
        };
        let (l, t) = (
            steihaug(apply(&a), identity, &g, loose),
            steihaug(apply(&a), identity, &g, tight),
        );
        assert_eq!(l.exit, Exit::Converged);
        assert!(l.iterations < t.iterations);
        assert!(l.relative_residual <= 0.5);
        assert!(t.relative_residual <= 1e-10);
    }

    /// The estimate `p − P⁻¹r` is the model's minimiser to second order: with `P = H + δE`
    /// its error is `P⁻¹(P − H)` times `p`'s.
    #[test]
    fn the_newton_estimate_is_second_order_in_the_preconditioners_error() {
        let b = DMatrix::from_fn(6, 6, |i, j| ((i * 5 + j * 3) % 7) as f64 - 3.0);
        let a = &b * b.transpose() + DMatrix::identity(6, 6);
        let e = DMatrix::from_fn(6, 6, |i, j| if i == j { 1.0 + i as f64 } else { 0.0 });
        let p_inv = (&a + &e * 0.05).try_inverse().unwrap();
        let precondition = |r: &[f64], out: &mut [f64]| {
            out.copy_from_slice((&p_inv * DVector::from_column_slice(r)).as_slice());
        };
        let g: Vec<f64> = (0..6).map(|i| (i as f64 * 0.7).cos()).collect();
        let newton = -a.clone().try_inverse().unwrap() * DVector::from_column_slice(&g);
        let limits = Limits {
            radius: 1e6,
            forcing: 0.1,
            max_iterations: 20,
            min_radius: 0.0,
        };
        let s = steihaug(apply(&a), precondition, &g, limits);
        assert_eq!(s.exit, Exit::Converged);
        let p = DVector::from_column_slice(&s.p);
        let estimate = DVector::from_vec(s.newton_estimate().unwrap());
        let (error, estimate_error) = ((&p - &newton).norm(), (&estimate - &newton).norm());
        assert!(
            error > 1e-6,
            "CG solved too well to test anything: {error:e}"
        );
        // ‖P⁻¹(P − H)‖ ≤ 0.05 · 6 / 1 = 0.3 here.
        assert!(
            estimate_error <= 0.3 * error,
            "{estimate_error:e} vs {error:e}"
        );
        // Only a converged exit has one.
        let short = Limits {
            radius: 1e-3,
            ..limits
        };
        let b = steihaug(apply(&a), precondition, &g, short);
        assert_eq!((b.exit, b.newton_estimate()), (Exit::Boundary, None));
    }

    /// A preconditioner with a near-null mode on one DOF fools the residual test: the first
    /// iteration removes the residual along that mode, which dominated its `P⁻¹`-norm, so CG
    /// reports convergence after moving that DOF alone, by a hundredth of the Newton step.
    /// The Newton estimate is not fooled: it is nowhere near that short step.
    #[test]
    fn a_near_null_preconditioner_fools_the_residual_test_but_not_the_newton_estimate() {
        let n = 50;
        // H = I, so the Newton step is −g; P⁻¹ = diag(10¹², 1, …).
        let hessian = |v: &[f64], out: &mut [f64]| out.copy_from_slice(v);
        let precondition = |r: &[f64], out: &mut [f64]| {
            out.copy_from_slice(r);
            out[0] *= 1e12;
        };
        let mut g = vec![1.0; n];
        g[0] = 1e-2;
        let limits = Limits {
            radius: f64::INFINITY,
            forcing: 1e-3,
            max_iterations: 100,
            min_radius: 0.0,
        };
        let s = steihaug(hessian, precondition, &g, limits);
        assert_eq!((s.exit, s.iterations), (Exit::Converged, 1));
        assert!(s.relative_residual < 1e-3);
        // The step: the first DOF's Newton component, nothing else (the Newton step is 1).
        let longest = s.p.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!((longest - 1e-2).abs() < 1e-6, "{longest:e}");
        // The estimate: at least the Newton step's length everywhere but the first DOF.
        let estimate = s.newton_estimate().unwrap();
        assert!(
            estimate[1..].iter().all(|v| (v + 1.0).abs() < 1e-6),
            "{:?}",
            &estimate[..3]
        );
    }
}
