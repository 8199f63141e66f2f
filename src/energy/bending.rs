//! The quadratic (isometric) bending model: a constant Hessian, the cheap choice.

use super::{Energy, HessianMode, HessianTriplets};
use crate::error::ModelError;
use nalgebra::{Matrix3, Vector3};
use std::collections::HashMap;

/// Bergou et al.'s quadratic bending energy for surfaces that bend without stretching,
///
/// $$ E(x) = \frac{k_b}{2} \sum_{e\ \text{interior}} \frac{3}{A_0 + A_1}
///           \Big\lVert \sum_{j=0}^{3} w_j x_j \Big\rVert^2, $$
///
/// over the four vertices of the two triangles sharing edge `e = (x₀, x₁)` (opposite vertices
/// `x₂`, `x₃`), with the cotangent weights `w = (c₀₃ + c₀₄, c₀₁ + c₀₂, −c₀₁ − c₀₃, −c₀₂ − c₀₄)`
/// and areas `A₀`, `A₁` of the rest mesh. Exact for isometric deformations of a flat rest
/// shape; its Hessian `k_b Σ (3/(A₀+A₁)) w wᵀ ⊗ I` is constant and PSD, so both Hessian modes
/// coincide. (M. Bergou, M. Wardetzky, D. Harmon, D. Zorin, E. Grinspun, *A Quadratic Bending
/// Model for Inextensible Surfaces*, SGP 2006.)
#[derive(Clone, Debug, PartialEq)]
pub struct QuadraticBending {
    stencils: Vec<([usize; 4], [f64; 4])>,
}

fn cot(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.dot(b) / a.cross(b).norm().max(1e-300)
}

impl QuadraticBending {
    /// The bending energy of stiffness `k_b` (J) on the interior edges of `triangles` at the
    /// rest shape `rest` (full positions).
    pub fn new(triangles: &[[usize; 3]], rest: &[f64], stiffness: f64) -> Result<Self, ModelError> {
        if !(stiffness.is_finite() && stiffness >= 0.0) {
            return Err(ModelError::Parameter {
                element: "bending",
                index: 0,
                parameter: "stiffness",
                requirement: "finite and >= 0",
                value: stiffness,
            });
        }
        let p = |i: usize| Vector3::new(rest[3 * i], rest[3 * i + 1], rest[3 * i + 2]);
        let mut edges: HashMap<(usize, usize), Vec<usize>> = HashMap::new();
        for t in triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                edges
                    .entry((a.min(b), a.max(b)))
                    .or_default()
                    .push(t[(k + 2) % 3]);
            }
        }
        let mut keys: Vec<_> = edges.into_iter().filter(|(_, o)| o.len() == 2).collect();
        keys.sort_unstable(); // deterministic order: the Hessian pattern must not depend on hashing
        let stencils = keys
            .into_iter()
            .map(|((v0, v1), o)| {
                let (v2, v3) = (o[0], o[1]);
                let (x0, x1, x2, x3) = (p(v0), p(v1), p(v2), p(v3));
                let (e0, e1, e2, e3, e4) = (x1 - x0, x2 - x0, x3 - x0, x2 - x1, x3 - x1);
                let (c01, c02, c03, c04) =
                    (cot(&e0, &e1), cot(&e0, &e2), cot(&-e0, &e3), cot(&-e0, &e4));
                let (a0, a1) = (0.5 * e0.cross(&e1).norm(), 0.5 * e0.cross(&e2).norm());
                let s = (stiffness * 3.0 / (a0 + a1).max(1e-300)).sqrt();
                let w = [
                    s * (c03 + c04),
                    s * (c01 + c02),
                    -s * (c01 + c03),
                    -s * (c02 + c04),
                ];
                ([v0, v1, v2, v3], w)
            })
            .collect();
        Ok(Self { stencils })
    }

    fn curvature(x: &[f64], nodes: &[usize; 4], w: &[f64; 4]) -> Vector3<f64> {
        nodes
            .iter()
            .zip(w)
            .map(|(&n, &wj)| Vector3::new(x[3 * n], x[3 * n + 1], x[3 * n + 2]) * wj)
            .sum()
    }
}

impl Energy for QuadraticBending {
    fn name(&self) -> &str {
        "bending"
    }

    fn energy(&self, x: &[f64]) -> f64 {
        self.stencils
            .iter()
            .map(|(n, w)| 0.5 * Self::curvature(x, n, w).norm_squared())
            .sum()
    }

    fn add_gradient(&self, x: &[f64], grad: &mut [f64]) {
        for (n, w) in &self.stencils {
            let c = Self::curvature(x, n, w);
            for (&node, &wj) in n.iter().zip(w) {
                for k in 0..3 {
                    grad[3 * node + k] += wj * c[k];
                }
            }
        }
    }

    fn add_hessian(&self, _x: &[f64], _mode: HessianMode, out: &mut HessianTriplets) {
        for (n, w) in &self.stencils {
            for p in 0..4 {
                out.push_block(n[p], n[p], &(Matrix3::identity() * (w[p] * w[p])));
                for q in 0..p {
                    out.push_block_pair(n[p], n[q], &(Matrix3::identity() * (w[p] * w[q])));
                }
            }
        }
    }
}
