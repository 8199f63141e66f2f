//! Second-order forward-mode differentiation: a value with its gradient and Hessian in `N`
//! variables, carried through `+ − × ÷ √`.
//!
//! The contact distances (point–triangle, edge–edge, with the edge–edge mollifier) are rational
//! functions of up to twelve coordinates; written once over [`Real`], with a `Jet` their
//! gradients and Hessians are exact by construction, the chain rule applied by the arithmetic
//! itself: `(ab)'' = a''b + 2 a'b'ᵀ (symmetrised) + a b''`, `(1/a)'' = 2 a'a'ᵀ/a³ − a''/a²`,
//! `(√a)'' = a''/(2√a) − a'a'ᵀ/(4 a^{3/2})`. Each product costs `O(N²)`: cheap next to a sparse
//! factorisation, and only pairs within the barrier's range are differentiated.

use nalgebra::{SMatrix, SVector};
use std::ops::{Add, Div, Mul, Neg, Sub};

/// A value, its gradient and its (symmetric) Hessian.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Jet<const N: usize> {
    pub v: f64,
    pub g: SVector<f64, N>,
    pub h: SMatrix<f64, N, N>,
}

impl<const N: usize> Jet<N> {
    /// A constant.
    pub fn constant(v: f64) -> Self {
        Self {
            v,
            g: SVector::zeros(),
            h: SMatrix::zeros(),
        }
    }

    /// The `k`-th variable, at value `v`.
    pub fn variable(v: f64, k: usize) -> Self {
        let mut j = Self::constant(v);
        j.g[k] = 1.0;
        j
    }

    /// `f(self)` from `f`, `f'` and `f''` at the value.
    pub fn map(self, f: f64, df: f64, ddf: f64) -> Self {
        Self {
            v: f,
            g: self.g * df,
            h: self.h * df + self.g * self.g.transpose() * ddf,
        }
    }

    /// `√self` (for a positive value).
    pub fn sqrt(self) -> Self {
        let s = self.v.sqrt();
        self.map(s, 0.5 / s, -0.25 / (s * self.v))
    }
}

impl<const N: usize> Add for Jet<N> {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            v: self.v + o.v,
            g: self.g + o.g,
            h: self.h + o.h,
        }
    }
}

impl<const N: usize> Sub for Jet<N> {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Self {
            v: self.v - o.v,
            g: self.g - o.g,
            h: self.h - o.h,
        }
    }
}

impl<const N: usize> Neg for Jet<N> {
    type Output = Self;
    fn neg(self) -> Self {
        Self {
            v: -self.v,
            g: -self.g,
            h: -self.h,
        }
    }
}

impl<const N: usize> Mul for Jet<N> {
    type Output = Self;
    fn mul(self, o: Self) -> Self {
        // One pass over the entries: `a'' b + a b'' + a'b'ᵀ + b'a'ᵀ`.
        let h = SMatrix::from_fn(|i, j| {
            self.h[(i, j)] * o.v + o.h[(i, j)] * self.v + self.g[i] * o.g[j] + o.g[i] * self.g[j]
        });
        Self {
            v: self.v * o.v,
            g: self.g * o.v + o.g * self.v,
            h,
        }
    }
}

impl<const N: usize> Mul<f64> for Jet<N> {
    type Output = Self;
    fn mul(self, s: f64) -> Self {
        Self {
            v: self.v * s,
            g: self.g * s,
            h: self.h * s,
        }
    }
}

impl<const N: usize> Div for Jet<N> {
    type Output = Self;
    fn div(self, o: Self) -> Self {
        let inv = o.map(1.0 / o.v, -1.0 / (o.v * o.v), 2.0 / (o.v * o.v * o.v));
        self * inv
    }
}

/// The arithmetic the distance formulas need: `f64` for values alone, [`Jet`] for values with
/// derivatives — one formula, two uses.
pub(crate) trait Real:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Div<Output = Self>
{
    /// The value.
    fn value(&self) -> f64;
    /// `√self`.
    fn root(self) -> Self;
}

impl Real for f64 {
    fn value(&self) -> f64 {
        *self
    }
    fn root(self) -> Self {
        self.sqrt()
    }
}

impl<const N: usize> Real for Jet<N> {
    fn value(&self) -> f64 {
        self.v
    }
    fn root(self) -> Self {
        self.sqrt()
    }
}

/// A 3-vector of reals (or jets).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Vec3<T>(pub [T; 3]);

impl<const N: usize> Vec3<Jet<N>> {
    /// Point `k` of `points` (`N = 3 × points`), its coordinates the variables `3k..3k+3`.
    pub fn point(points: &[[f64; 3]], k: usize) -> Self {
        Vec3([0, 1, 2].map(|c| Jet::variable(points[k][c], 3 * k + c)))
    }
}

impl<T: Real> Vec3<T> {
    pub fn sub(&self, o: &Self) -> Self {
        Vec3([self.0[0] - o.0[0], self.0[1] - o.0[1], self.0[2] - o.0[2]])
    }

    pub fn dot(&self, o: &Self) -> T {
        self.0[0] * o.0[0] + self.0[1] * o.0[1] + self.0[2] * o.0[2]
    }

    pub fn cross(&self, o: &Self) -> Self {
        let (a, b) = (&self.0, &o.0);
        Vec3([
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ])
    }

    pub fn norm_squared(&self) -> T {
        self.dot(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `f(x, y) = √(x² + y²)·x/y`: the jet against hand-derived derivatives.
    #[test]
    fn products_quotients_and_roots() {
        let (x, y) = (0.7, -1.3);
        let (jx, jy) = (Jet::<2>::variable(x, 0), Jet::<2>::variable(y, 1));
        let f = (jx * jx + jy * jy).sqrt() * jx / jy;
        let r = (x * x + y * y).sqrt();
        assert!((f.v - r * x / y).abs() < 1e-15);
        // Central differences of the value for the gradient, of the gradient for the Hessian.
        let e = 1e-6;
        let val = |x: f64, y: f64| (x * x + y * y).sqrt() * x / y;
        let gx = (val(x + e, y) - val(x - e, y)) / (2.0 * e);
        let gy = (val(x, y + e) - val(x, y - e)) / (2.0 * e);
        assert!((f.g[0] - gx).abs() < 1e-8 && (f.g[1] - gy).abs() < 1e-8);
        let grad = |x: f64, y: f64| {
            let (a, b) = (Jet::<2>::variable(x, 0), Jet::<2>::variable(y, 1));
            ((a * a + b * b).sqrt() * a / b).g
        };
        let hx = (grad(x + e, y) - grad(x - e, y)) / (2.0 * e);
        let hy = (grad(x, y + e) - grad(x, y - e)) / (2.0 * e);
        assert!((f.h.column(0) - hx).amax() < 1e-7 && (f.h.column(1) - hy).amax() < 1e-7);
        assert!((f.h - f.h.transpose()).amax() < 1e-15);
    }
}
