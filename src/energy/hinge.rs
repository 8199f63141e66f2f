//! Hinges — pairs of triangles sharing an interior edge — and their dihedral angle with its
//! first and second derivatives.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use std::collections::HashMap;

/// 12 × 12: the four vertices of a hinge.
pub(crate) type Matrix12 = SMatrix<f64, 12, 12>;
/// The gradient of a hinge scalar.
pub(crate) type Vector12 = SVector<f64, 12>;

/// The interior edges of a triangle mesh as hinges `[x₀, x₁, x₂, x₃]`: the edge `x₀ → x₁` as
/// the first triangle traverses it, `x₂` that triangle's third vertex, `x₃` the other
/// triangle's. Edges on the boundary (one triangle) and non-manifold edges (three or more) are
/// left out, as are two triangles on the same three vertices. Sorted by edge, so the order does not depend on hashing.
pub(crate) fn hinges(triangles: &[[usize; 3]]) -> Vec<[usize; 4]> {
    // (min, max) vertex of an edge → each triangle's (from, to, opposite) on it
    type Sides = Vec<(usize, usize, usize)>;
    let mut edges: HashMap<(usize, usize), Sides> = HashMap::new();
    for t in triangles {
        for k in 0..3 {
            let (a, b, c) = (t[k], t[(k + 1) % 3], t[(k + 2) % 3]);
            edges
                .entry((a.min(b), a.max(b)))
                .or_default()
                .push((a, b, c));
        }
    }
    let mut found: Vec<_> = edges
        .into_iter()
        .filter(|(_, o)| o.len() == 2 && o[0].2 != o[1].2)
        .collect();
    found.sort_unstable();
    found
        .into_iter()
        .map(|(_, o)| {
            let ((a, b, c), (_, _, d)) = (o[0], o[1]);
            [a, b, c, d]
        })
        .collect()
}

fn point(x: &[f64], i: usize) -> Vector3<f64> {
    Vector3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2])
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    v.cross_matrix()
}

/// The signed dihedral angle of a hinge and, on request, its derivatives.
///
/// With `e = x₁ − x₀` and the triangle normals `N₁ = (x₁ − x₀) × (x₂ − x₀)`,
/// `N₂ = (x₀ − x₁) × (x₃ − x₁)` (both triangles oriented consistently with the edge),
///
/// $$ \theta = \operatorname{atan2}\big( (\hat n_1 \times \hat n_2)\cdot \hat e,\ \hat n_1 \cdot \hat n_2 \big) \in (-\pi, \pi], $$
///
/// zero when flat. `atan2` keeps full precision both near flat (where `acos` of the cosine
/// loses half the digits and its derivative blows up) and near folded (`θ → ±π`). The gradient
/// is Bridson et al.'s: with `q_k = N_k/‖N_k‖²`,
///
/// $$ \nabla_{x_2}\theta = -\ell q_1,\quad \nabla_{x_3}\theta = -\ell q_2,\quad
///    \nabla_{x_0}\theta = -(a_0 q_1 + b_0 q_2),\quad \nabla_{x_1}\theta = a_1 q_1 + b_1 q_2, $$
///
/// `a₀ = (x₂ − x₁)·ê`, `b₀ = (x₃ − x₁)·ê`, `a₁ = (x₂ − x₀)·ê`, `b₁ = (x₃ − x₀)·ê`. The Hessian
/// differentiates this once more: `∂q/∂N = (I − 2 n̂ n̂ᵀ)/‖N‖²` and each `∂N_k/∂x_j` is a
/// cross-product matrix, so every block is a sum of rank-one and skew-times-projector terms.
///
/// Returns `None` when the edge or either triangle is degenerate (zero length or area), where
/// the angle is undefined.
pub(crate) struct DihedralAngle {
    /// θ, rad
    pub angle: f64,
    /// ∇θ, 1/m
    pub gradient: Vector12,
    /// ∇²θ (symmetric), 1/m²; zero unless requested
    pub hessian: Matrix12,
}

/// The positions, edge, normals and angle of a hinge.
struct Geometry {
    x: [Vector3<f64>; 4],
    e: Vector3<f64>,
    len: f64,
    n1: Vector3<f64>,
    n2: Vector3<f64>,
    s1: f64,
    s2: f64,
    angle: f64,
}

impl Geometry {
    fn of(x: &[f64], nodes: &[usize; 4]) -> Option<Self> {
        let [x0, x1, x2, x3] = nodes.map(|n| point(x, n));
        let e = x1 - x0;
        let len = e.norm();
        let n1 = e.cross(&(x2 - x0));
        let n2 = (x0 - x1).cross(&(x3 - x1));
        let (s1, s2) = (n1.norm_squared(), n2.norm_squared());
        // Degenerate: relative to the hinge's own size, so it is scale-free.
        let scale = (x2 - x0).norm_squared().max((x3 - x0).norm_squared()) * len * len;
        if !(len > 0.0 && s1 > 1e-24 * scale && s2 > 1e-24 * scale) {
            return None;
        }
        let angle = n1.cross(&n2).dot(&e).atan2(n1.dot(&n2) * len);
        Some(Self {
            x: [x0, x1, x2, x3],
            e,
            len,
            n1,
            n2,
            s1,
            s2,
            angle,
        })
    }
}

impl DihedralAngle {
    /// The angle of hinge `nodes` at positions `x` (full) alone, without derivatives.
    pub fn angle(x: &[f64], nodes: &[usize; 4]) -> Option<f64> {
        Geometry::of(x, nodes).map(|g| g.angle)
    }

    /// The angle of hinge `nodes` at positions `x` (full), with its Hessian if `hessian`.
    pub fn of(x: &[f64], nodes: &[usize; 4], hessian: bool) -> Option<Self> {
        let Geometry {
            x: [x0, x1, x2, x3],
            e,
            len,
            n1,
            n2,
            s1,
            s2,
            angle,
        } = Geometry::of(x, nodes)?;
        let eh = e / len;
        let (q1, q2) = (n1 / s1, n2 / s2);
        let a0 = (x2 - x1).dot(&eh);
        let b0 = (x3 - x1).dot(&eh);
        let a1 = (x2 - x0).dot(&eh);
        let b1 = (x3 - x0).dot(&eh);
        // Coefficients c[i][k] of ∇_{x_i}θ = Σ_k c[i][k] q_k.
        let c = [[-a0, -b0], [a1, b1], [-len, 0.0], [0.0, -len]];
        let mut gradient = Vector12::zeros();
        for (i, ci) in c.iter().enumerate() {
            let g = q1 * ci[0] + q2 * ci[1];
            gradient.fixed_rows_mut::<3>(3 * i).copy_from(&g);
        }
        let mut out = Self {
            angle,
            gradient,
            hessian: Matrix12::zeros(),
        };
        if !hessian {
            return Some(out);
        }

        // ∂q_k/∂x_j = P_k ∂N_k/∂x_j with P_k = ∂q_k/∂N_k = (I − 2 n̂ n̂ᵀ)/‖N_k‖² and each
        // ∂N_k/∂x_j a cross-product matrix (zero where triangle k does not hold x_j).
        let p1 = (Matrix3::identity() - n1 * n1.transpose() * (2.0 / s1)) / s1;
        let p2 = (Matrix3::identity() - n2 * n2.transpose() * (2.0 / s2)) / s2;
        let zero = Matrix3::zeros();
        let dq = [
            [
                p1 * skew(&(x2 - x1)),
                -(p1 * skew(&(x2 - x0))),
                p1 * skew(&e),
                zero,
            ],
            [
                -(p2 * skew(&(x3 - x1))),
                p2 * skew(&(x3 - x0)),
                zero,
                -(p2 * skew(&e)),
            ],
        ];
        // Gradients (4 blocks of 3) of the scalar coefficients c[i][k].
        let pe = (Matrix3::identity() - eh * eh.transpose()) / len;
        let along_edge = |p: usize, r: usize, d: Vector3<f64>, sign: f64| {
            // sign · ∇ of (x_p − x_r)·ê, with d = x_p − x_r
            let mut g = [Vector3::zeros(); 4];
            g[p] += eh * sign;
            g[r] -= eh * sign;
            let t = pe * d * sign;
            g[1] += t;
            g[0] -= t;
            g
        };
        let none = [Vector3::zeros(); 4];
        let minus_grad_len = [eh, -eh, Vector3::zeros(), Vector3::zeros()];
        let grad_c = [
            [
                along_edge(2, 1, x2 - x1, -1.0),
                along_edge(3, 1, x3 - x1, -1.0),
            ],
            [
                along_edge(2, 0, x2 - x0, 1.0),
                along_edge(3, 0, x3 - x0, 1.0),
            ],
            [minus_grad_len, none],
            [none, minus_grad_len],
        ];
        // ∂(∇_{x_i}θ)/∂x_j = Σ_k q_k (∇_{x_j} c[i][k])ᵀ + c[i][k] ∂q_k/∂x_j: the lower blocks,
        // mirrored (the Hessian is symmetric; this halves the work).
        let mut h = Matrix12::zeros();
        for i in 0..4 {
            for j in 0..=i {
                let mut block = q1 * grad_c[i][0][j].transpose() + q2 * grad_c[i][1][j].transpose();
                for (k, dqk) in dq.iter().enumerate() {
                    if c[i][k] != 0.0 {
                        block += dqk[j] * c[i][k];
                    }
                }
                if i == j {
                    block = (block + block.transpose()) * 0.5;
                }
                h.fixed_view_mut::<3, 3>(3 * i, 3 * j).copy_from(&block);
                if i != j {
                    h.fixed_view_mut::<3, 3>(3 * j, 3 * i)
                        .copy_from(&block.transpose());
                }
            }
        }
        out.hessian = h;
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interior_edges_of_a_quad_strip() {
        // Two quads, four triangles: interior edges are the two diagonals and the middle edge.
        let tris = [[0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4]];
        let h = hinges(&tris);
        assert_eq!(h.len(), 3);
        for [a, b, c, d] in h {
            let mut all = [a, b, c, d];
            all.sort_unstable();
            assert!(all.windows(2).all(|w| w[0] != w[1]));
        }
    }

    #[test]
    fn angle_of_a_folded_hinge() {
        // Edge along x, wings at ±y folded up by φ about the edge.
        for phi in [0.0, 1e-9, 0.3, 1.5, 3.0, std::f64::consts::PI - 1e-6] {
            let (s, c) = (phi / 2.0).sin_cos();
            let x = [
                0.0, 0.0, 0.0, //
                1.0, 0.0, 0.0, //
                0.4, c, s, //
                0.6, -c, s,
            ];
            let a = DihedralAngle::of(&x, &[0, 1, 2, 3], false).unwrap();
            assert!((a.angle.abs() - phi).abs() < 1e-12, "{phi}: {}", a.angle);
        }
    }
}
