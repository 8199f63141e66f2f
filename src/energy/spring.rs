//! Zero-or-positive rest-length springs, `E = k/2 (ℓ − L)²`.

use super::carried::Carried;
use super::{Energy, HessianMode, HessianTriplets};
use crate::error::ModelError;
use nalgebra::{Matrix3, Vector3};

/// One spring between nodes `a` and `b`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spring {
    /// first node
    pub a: usize,
    /// second node
    pub b: usize,
    /// stiffness `k`, N/m (finite, ≥ 0)
    pub stiffness: f64,
    /// rest length `L`, m (finite, ≥ 0)
    pub rest_length: f64,
}

impl Spring {
    /// A spring between `a` and `b` with stiffness `k` (N/m) and rest length `L` (m).
    pub fn new(a: usize, b: usize, stiffness: f64, rest_length: f64) -> Self {
        Self {
            a,
            b,
            stiffness,
            rest_length,
        }
    }
}

/// Below this length a spring's direction is undefined; see [`Springs`].
const DEGENERATE_LENGTH: f64 = 1e-150;

/// A set of springs, `E(x) = Σ_s k_s/2 (ℓ_s − L_s)²` with `ℓ_s = ‖x_a − x_b‖`.
///
/// With `d = x_a − x_b`, `u = d/ℓ`:
///
/// $$ \nabla_{x_a} E = k (1 - L/\ell)\, d, \qquad
///    K = \nabla^2_{x_a x_a} E = k \left[ u u^\top + (1 - L/\ell)(I - u u^\top) \right], $$
///
/// and the element Hessian is `[[K, −K], [−K, K]]`. `K` has eigenvalue `k` along `u` and
/// `k (1 − L/ℓ)` twice across it, negative when the spring is compressed; the projected Hessian
/// clamps `1 − L/ℓ` at zero, which is exactly the PSD projection of the element block.
///
/// Under the mixed formulation ([`crate::solver::Tension::Mixed`]) the factor across the
/// spring is `σ/(kℓ)` instead, with a tension `σ` carried across Newton iterations and moved
/// along each accepted step `α dx` to its linearised value,
///
/// $$ \sigma \leftarrow (1 - \alpha)\,\sigma + \alpha\, k \left(\ell - L + u \cdot (dx_a - dx_b)\right), $$
///
/// the Schur complement of the Newton system in `(x, σ)`; energy and gradient are unchanged.
///
/// A spring whose ends coincide (`ℓ < 1e-150` m) has no direction: its gradient is `k d` if
/// `L = 0` (exact), and otherwise the one-sided derivative `−kL u` along a fixed unit vector `u`
/// of the spring (an element of the Clarke subdifferential, so a collapsed start can be left);
/// its Hessian block is `k I`. No NaN ever appears.
///
/// ```
/// use optistep::energy::{Energy, Springs, Spring};
/// let s = Springs::new(vec![Spring::new(0, 1, 10.0, 1.0)], 2).unwrap();
/// let x = [0.0, 0.0, 0.0, 1.5, 0.0, 0.0];
/// assert!((s.energy(&x) - 0.5 * 10.0 * 0.25).abs() < 1e-12);
/// ```
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Springs {
    springs: Vec<Spring>,
    /// Tensions `σ` (N) of the mixed formulation.
    tension: Carried,
}

impl Springs {
    /// Validates the springs against a system of `node_count` nodes: existing, distinct nodes,
    /// finite non-negative stiffness and rest length.
    pub fn new(springs: Vec<Spring>, node_count: usize) -> Result<Self, ModelError> {
        for (index, s) in springs.iter().enumerate() {
            for node in [s.a, s.b] {
                if node >= node_count {
                    return Err(ModelError::NoSuchNode {
                        element: "spring",
                        index,
                        node,
                        count: node_count,
                    });
                }
            }
            if s.a == s.b {
                return Err(ModelError::RepeatedNode {
                    element: "spring",
                    index,
                    node: s.a,
                });
            }
            for (parameter, value) in [("stiffness", s.stiffness), ("rest_length", s.rest_length)] {
                if !(value.is_finite() && value >= 0.0) {
                    return Err(ModelError::Parameter {
                        element: "spring",
                        index,
                        parameter,
                        requirement: "finite and >= 0",
                        value,
                    });
                }
            }
        }
        Ok(Self {
            springs,
            tension: Carried::default(),
        })
    }

    /// The springs.
    pub fn springs(&self) -> &[Spring] {
        &self.springs
    }

    /// A fixed unit vector per spring, used when its ends coincide.
    fn escape_direction(s: &Spring) -> Vector3<f64> {
        let h = (s.a as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (s.b as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
        let c = |shift: u32| ((h >> shift) & 0xffff) as f64 / 65535.0 - 0.5;
        let v = Vector3::new(c(0), c(16), c(32)) + Vector3::new(0.3, 0.5, 0.7);
        v / v.norm()
    }

    #[inline]
    fn delta(x: &[f64], s: &Spring) -> Vector3<f64> {
        let (a, b) = (3 * s.a, 3 * s.b);
        Vector3::new(x[a] - x[b], x[a + 1] - x[b + 1], x[a + 2] - x[b + 2])
    }

    /// The 3×3 block `K` of one spring (see the type docs).
    #[inline]
    pub fn block(s: &Spring, d: &Vector3<f64>, mode: HessianMode) -> Matrix3<f64> {
        let l = d.norm();
        Self::block_with(s, d, l, 1.0 - s.rest_length / l, mode)
    }

    /// `K` for `d` of length `l` with `c` in place of `1 − L/ℓ` across the spring: `σ/(kℓ)`
    /// for a carried tension.
    #[inline]
    fn block_with(s: &Spring, d: &Vector3<f64>, l: f64, c: f64, mode: HessianMode) -> Matrix3<f64> {
        let k = s.stiffness;
        if l < DEGENERATE_LENGTH {
            return Matrix3::identity() * k;
        }
        let u = d / l;
        let uu = u * u.transpose();
        let c = match mode {
            HessianMode::Projected => c.max(0.0),
            HessianMode::Absolute => c.abs(),
            HessianMode::Exact => c,
        };
        (uu + (Matrix3::identity() - uu) * c) * k
    }

    /// The tension `k (ℓ − L)` at `x`, N.
    #[inline]
    fn tension_at(x: &[f64], s: &Spring) -> f64 {
        s.stiffness * (Self::delta(x, s).norm() - s.rest_length)
    }
}

impl Energy for Springs {
    fn name(&self) -> &str {
        "springs"
    }

    fn energy(&self, x: &[f64]) -> f64 {
        self.springs
            .iter()
            .map(|s| {
                let stretch = Self::delta(x, s).norm() - s.rest_length;
                0.5 * s.stiffness * stretch * stretch
            })
            .sum()
    }

    fn add_gradient(&self, x: &[f64], grad: &mut [f64]) {
        for s in &self.springs {
            let d = Self::delta(x, s);
            let l = d.norm();
            let g = if l >= DEGENERATE_LENGTH {
                d * (s.stiffness * (1.0 - s.rest_length / l))
            } else if s.rest_length == 0.0 {
                d * s.stiffness
            } else {
                // ℓ = 0 is a cone-shaped maximum of (ℓ − L)²: every unit u gives a one-sided
                // derivative −kL u, an element of the Clarke subdifferential. A fixed u per
                // spring lets Newton leave a collapsed start instead of stalling on symmetry.
                Self::escape_direction(s) * (-s.stiffness * s.rest_length)
            };
            for c in 0..3 {
                grad[3 * s.a + c] += g[c];
                grad[3 * s.b + c] -= g[c];
            }
        }
    }

    fn add_rest_stiffness(&self, out: &mut HessianTriplets) {
        for s in &self.springs {
            let k = Matrix3::identity() * s.stiffness;
            out.push_block(s.a, s.a, &k);
            out.push_block(s.b, s.b, &k);
            out.push_block_pair(s.a, s.b, &(-k));
        }
    }

    fn carry_forces(&self, on: bool) {
        self.tension.set(on);
    }

    fn release_forces(&self) {
        self.tension.set(false);
    }

    /// `σ ← (1 − α) σ + α k (ℓ − L + u·(dx_a − dx_b))`, the tension linearised along the step;
    /// the first call of a simulation seeds `σ = k (ℓ − L)` at `x` before moving it.
    fn advance_forces(&self, x: &[f64], dx: &[f64], alpha: f64) {
        let mut carried = self.tension.lock();
        if !carried.on {
            return;
        }
        if carried.values.len() != self.springs.len() {
            carried.values = self
                .springs
                .iter()
                .map(|s| Self::tension_at(x, s))
                .collect();
        }
        for (sigma, s) in carried.values.iter_mut().zip(&self.springs) {
            let d = Self::delta(x, s);
            let l = d.norm();
            let linearised = if l < DEGENERATE_LENGTH {
                // No direction to linearise along (the block is `k I` there anyway).
                Self::tension_at(x, s)
            } else {
                s.stiffness * (l - s.rest_length + d.dot(&Self::delta(dx, s)) / l)
            };
            *sigma = (1.0 - alpha) * *sigma + alpha * linearised;
        }
    }

    fn add_hessian(&self, x: &[f64], mode: HessianMode, out: &mut HessianTriplets) {
        let carried = self.tension.lock();
        let tensions = (carried.on && carried.values.len() == self.springs.len())
            .then_some(carried.values.as_slice());
        for (i, s) in self.springs.iter().enumerate() {
            let d = Self::delta(x, s);
            let k = match tensions {
                Some(sigma) if s.stiffness > 0.0 => {
                    let l = d.norm();
                    Self::block_with(s, &d, l, sigma[i] / (s.stiffness * l), mode)
                }
                _ => Self::block(s, &d, mode),
            };
            out.push_block(s.a, s.a, &k);
            out.push_block(s.b, s.b, &k);
            out.push_block_pair(s.a, s.b, &(-k));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// The exact Hessian at `x`, dense and row-major (lower triangle filled).
    fn hessian(s: &Springs, x: &[f64]) -> Vec<f64> {
        super::super::dense_exact_hessian(s, x)
    }

    /// The spring's node-0 block `k [u uᵀ + c (I − u uᵀ)]` at `x` against `h`, lower triangle.
    fn assert_block(h: &[f64], x: &[f64], k: f64, c: f64) {
        let d = Vector3::new(x[0] - x[3], x[1] - x[4], x[2] - x[5]);
        let u = d / d.norm();
        let expected = (u * u.transpose() + (Matrix3::identity() - u * u.transpose()) * c) * k;
        for i in 0..3 {
            for j in 0..=i {
                assert_relative_eq!(h[6 * i + j], expected[(i, j)], max_relative = 1e-12);
            }
        }
    }

    /// The mixed formulation's tension: primal until the first step, then the linearised one,
    /// blended by α, dropped when the formulation is switched off, never shared by a clone.
    #[test]
    fn the_carried_tension_is_the_linearised_one() {
        let (k, rest) = (100.0, 1.0);
        let s = Springs::new(vec![Spring::new(0, 1, k, rest)], 2).unwrap();
        let x = [0.0, 0.0, 0.0, 1.2, 0.0, 0.0];
        s.carry_forces(true);
        // Nothing carried yet: the primal Hessian, tension k (ℓ − L) = 20 N.
        assert_block(&hessian(&s, &x), &x, k, 1.0 - rest / 1.2);
        // Turn node 1 across the spring: to first order the length, so the tension, is kept,
        // where the primal tension of the turned spring counts the spurious stretch.
        let turn = [0.0, 0.0, 0.0, 0.0, 0.3, 0.0];
        s.advance_forces(&x, &turn, 1.0);
        let turned = [0.0, 0.0, 0.0, 1.2, 0.3, 0.0];
        let l = (1.2f64 * 1.2 + 0.3 * 0.3).sqrt();
        let h = hessian(&s, &turned);
        assert_block(&h, &turned, k, 20.0 / (k * l));
        // A clone carries nothing: the primal Hessian, stiffer across the turned spring,
        // k (1 − L/ℓ) = 19.2 N/m against σ/ℓ = 16.2 N/m.
        assert_block(&hessian(&s.clone(), &turned), &turned, k, 1.0 - rest / l);
        // Half a step along the spring, stretching it by 0.1 m: the tension moves half way to
        // k (ℓ − L + 0.1).
        let u = Vector3::new(1.2, 0.3, 0.0) / l;
        let stretch = [0.0, 0.0, 0.0, 0.1 * u.x, 0.1 * u.y, 0.0];
        s.advance_forces(&turned, &stretch, 0.5);
        let sigma = 0.5 * 20.0 + 0.5 * k * (l - rest + 0.1);
        let moved = [0.0, 0.0, 0.0, 1.2 + 0.05 * u.x, 0.3 + 0.05 * u.y, 0.0];
        let l_moved = l + 0.05;
        assert_block(&hessian(&s, &moved), &moved, k, sigma / (k * l_moved));
        // Switching the formulation off drops the tension.
        s.carry_forces(false);
        assert_block(&hessian(&s, &moved), &moved, k, 1.0 - rest / l_moved);
    }
}
