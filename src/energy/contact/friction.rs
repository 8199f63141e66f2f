//! Lagged, smoothed Coulomb friction as a dissipation potential (IPC's, Li et al. 2020).

use nalgebra::{Matrix2, Matrix3, SMatrix, Vector2, Vector3};

type Matrix3x2 = SMatrix<f64, 3, 2>;

/// IPC's `C¹` smoothing of the Coulomb law: the friction force is `μλ f₁(‖u‖)` against the
/// tangential slip `u` over the step, with
///
/// $$ f_1(y) = \begin{cases} 2y/\epsilon - y^2/\epsilon^2 & y < \epsilon \\ 1 & y \ge \epsilon \end{cases},
///    \qquad f_0(y) = \int_0^y f_1 + \epsilon/3 = \begin{cases} y^2/\epsilon - y^3/(3\epsilon^2) + \epsilon/3 & y < \epsilon \\ y & y \ge \epsilon \end{cases}, $$
///
/// `ε = ε_v h`: slips slower than `ε_v` are treated as (nearly) sticking, a static friction
/// that grows linearly with the slip. `f₀` is convex and `C²` except at `ε` (where it is `C¹`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Smoothing {
    /// ε = ε_v h, m
    pub epsilon: f64,
}

impl Smoothing {
    /// `f₀(y)`.
    pub fn f0(&self, y: f64) -> f64 {
        let e = self.epsilon;
        if y < e {
            y * y / e - y * y * y / (3.0 * e * e) + e / 3.0
        } else {
            y
        }
    }

    /// `f₁(y)/y`, finite at `y = 0`.
    pub fn f1_over_y(&self, y: f64) -> f64 {
        let e = self.epsilon;
        if y < e {
            2.0 / e - y / (e * e)
        } else {
            1.0 / y
        }
    }

    /// The Hessian of `f₀(‖u‖)` with respect to `u` (2×2, PSD):
    /// `(f₁/y) I + y (f₁/y)' û ûᵀ`.
    pub fn hessian(&self, u: &Vector2<f64>) -> Matrix2<f64> {
        let e = self.epsilon;
        let y = u.norm();
        if y < e {
            // (2/ε − y/ε²) I − u uᵀ/(ε² y): eigenvalues 2/ε − 2y/ε² (along û), 2/ε − y/ε²
            let mut h = Matrix2::identity() * (2.0 / e - y / (e * e));
            if y > 0.0 {
                h -= u * u.transpose() / (e * e * y);
            }
            h
        } else {
            (Matrix2::identity() - u * u.transpose() / (y * y)) / y
        }
    }
}

/// One (vertex, collider) pair in contact at the start of a step, with the quantities IPC
/// lags: the normal force `λ` (times the friction coefficient μ) and the tangent basis `T`
/// at the start, and the collider's own displacement over the step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct LaggedPair {
    /// index into the contact's vertex list
    pub slot: usize,
    /// μ λ, N
    pub mu_lambda: f64,
    /// orthonormal tangent basis at the start of the step (3×2)
    pub tangent: Matrix3x2,
    /// the vertex at the start of the step plus the collider's displacement over the step:
    /// the slip is `Tᵀ(x − origin)`
    pub origin: Vector3<f64>,
}

impl LaggedPair {
    /// A unit tangent basis of the plane with unit normal `n`.
    pub fn basis(n: &Vector3<f64>) -> Matrix3x2 {
        // Cross with the axis least aligned with n: well conditioned for every n.
        let axis = if n.x.abs() <= n.y.abs() && n.x.abs() <= n.z.abs() {
            Vector3::x()
        } else if n.y.abs() <= n.z.abs() {
            Vector3::y()
        } else {
            Vector3::z()
        };
        let t1 = n.cross(&axis).normalize();
        let t2 = n.cross(&t1);
        Matrix3x2::from_columns(&[t1, t2])
    }

    fn slip(&self, p: &Vector3<f64>) -> Vector2<f64> {
        self.tangent.transpose() * (p - self.origin)
    }

    /// `D = μλ f₀(‖u‖)`, J.
    pub fn energy(&self, p: &Vector3<f64>, s: &Smoothing) -> f64 {
        self.mu_lambda * s.f0(self.slip(p).norm())
    }

    /// `∇D = μλ (f₁/y) T u`, N.
    pub fn gradient(&self, p: &Vector3<f64>, s: &Smoothing) -> Vector3<f64> {
        let u = self.slip(p);
        self.tangent * u * (self.mu_lambda * s.f1_over_y(u.norm()))
    }

    /// `∇²D = μλ T ∇²_u f₀ Tᵀ` (PSD), N/m.
    pub fn hessian(&self, p: &Vector3<f64>, s: &Smoothing) -> Matrix3<f64> {
        let u = self.slip(p);
        self.tangent * s.hessian(&u) * self.tangent.transpose() * self.mu_lambda
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smoothing_is_continuous_and_consistent() {
        let s = Smoothing { epsilon: 1e-3 };
        let e = s.epsilon;
        // f0 and its derivative y·(f1/y) are continuous at ε
        assert!((s.f0(e * (1.0 - 1e-12)) - s.f0(e * (1.0 + 1e-12))).abs() < 1e-14);
        assert!((e * s.f1_over_y(e * (1.0 - 1e-12)) - 1.0).abs() < 1e-9);
        // f1/y is the derivative of f0 divided by y (central difference)
        for y in [1e-5, 4e-4, 9e-4, 2e-3] {
            let d = 1e-9;
            let fd = (s.f0(y + d) - s.f0(y - d)) / (2.0 * d);
            assert!((fd - y * s.f1_over_y(y)).abs() < 1e-6, "{y}");
        }
        let t = LaggedPair::basis(&Vector3::new(0.3, -0.8, 0.52).normalize());
        assert!((t.transpose() * t - Matrix2::identity()).amax() < 1e-15);
    }
}
