//! St. Venant–Kirchhoff membrane on triangles.

use super::carried::Carried;
use super::{check_triangles, Energy, HessianMode, HessianTriplets};
use crate::error::ModelError;
use nalgebra::{Matrix2, Matrix3, SMatrix, Vector3};

type Matrix3x2 = SMatrix<f64, 3, 2>;
type Matrix6 = SMatrix<f64, 6, 6>;
pub(crate) type Matrix9 = SMatrix<f64, 9, 9>;
type Matrix6x9 = SMatrix<f64, 6, 9>;

/// One triangle: its vertices, the inverse of its rest edge matrix and its rest area.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Element {
    nodes: [usize; 3],
    dm_inv: Matrix2<f64>,
    area: f64,
}

/// The material of a [`Membrane`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MembraneMaterial {
    /// Young's modulus `Y`, Pa (finite, ≥ 0)
    pub youngs_modulus: f64,
    /// Poisson ratio `ν ∈ [0, ½)`
    pub poisson_ratio: f64,
    /// thickness `h`, m (finite, > 0)
    pub thickness: f64,
}

impl MembraneMaterial {
    /// Checks the ranges above; the error names the parameter (`membrane … youngs_modulus`).
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |parameter: &'static str, requirement: &'static str, value: f64| {
            Err(ModelError::Parameter {
                element: "membrane",
                index: 0,
                parameter,
                requirement,
                value,
            })
        };
        let (y, nu, t) = (self.youngs_modulus, self.poisson_ratio, self.thickness);
        if !(y.is_finite() && y >= 0.0) {
            return bad("youngs_modulus", "finite and >= 0 Pa", y);
        }
        if !(nu.is_finite() && (0.0..0.5).contains(&nu)) {
            return bad("poisson_ratio", "in [0, 0.5)", nu);
        }
        if !(t.is_finite() && t > 0.0) {
            return bad("thickness", "finite and > 0 m", t);
        }
        Ok(())
    }
}

/// A St. Venant–Kirchhoff membrane (plane stress) over triangles,
///
/// $$ E = \sum_t A_t\, h \left( \mu \operatorname{tr}(G^2) + \tfrac{\lambda}{2} \operatorname{tr}(G)^2 \right),
///    \quad G = \tfrac12 (F^\top F - I), \quad F = D_s D_m^{-1}, $$
///
/// with `D_s = [x_b − x_a, x_c − x_a]` (3×2), `D_m` the same edges of the rest triangle in its
/// own plane (2×2), rest area `A_t`, thickness `h`, `μ = Y/(2(1+ν))` and the plane-stress
/// `λ = Yν/(1−ν²)`. The gradient is `A h P D_mᵀ⁻¹` with `P = F (2μG + λ tr G I)`; the Hessian
/// is `A h Bᵀ (∂P/∂F) B` with `B = ∂F/∂x` constant, projected per element by eigen-clamping
/// the 9×9 block. Zero, with zero gradient, at the rest shape and under rigid motions of it.
///
/// Under the mixed formulation ([`crate::solver::Tension::Mixed`]) the Hessian's stress (or
/// geometric) part `δF S` uses a second Piola–Kirchhoff stress `S` carried per element across
/// Newton iterations instead of `S(x)`, moved along each accepted step `α dx` to its value
/// linearised in the Green strain,
///
/// $$ S \leftarrow (1 - \alpha)\, S + \alpha \left( 2\mu (G + \delta G) + \lambda \operatorname{tr}(G + \delta G)\, I \right),
///    \quad \delta G = \operatorname{sym}(F^\top \delta F), \quad \delta F = D_s(dx)\, D_m^{-1}, $$
///
/// the Schur complement of the Newton system in `(x, S)` (see [`super::Springs`] for the same
/// for a spring's tension): a step that turns a stiff triangle out of its plane counts the
/// stress its linearisation promised, not the spurious `O(‖dx‖²)` stretch of a straight step
/// along an arc times `Y h`. Its compression is floored at the primal stress's (see
/// `Membrane::floored`), so the mixed Hessian is no more indefinite than the primal one.
/// Energy and gradient are unchanged.
///
/// ```
/// use optistep::energy::{Energy, Membrane};
/// let rest = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
/// let m = Membrane::new(&[[0, 1, 2]], &rest, 1e4, 0.3, 1e-3).unwrap();
/// assert!(m.energy(&rest).abs() < 1e-12);
/// let stretched = [0.0, 0.0, 0.0, 1.1, 0.0, 0.0, 0.0, 1.0, 0.0];
/// assert!(m.energy(&stretched) > 0.0);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Membrane {
    elements: Vec<Element>,
    mu: f64,
    lambda: f64,
    thickness: f64,
    /// Stresses `S` (`S₀₀, S₀₁, S₁₁` per element, Pa) of the mixed formulation.
    stress: Carried,
}

impl Membrane {
    /// A membrane on `triangles` with rest shape `rest` (full positions), Young's modulus `Y`
    /// (Pa), Poisson ratio `ν ∈ [0, ½)` and thickness `h` (m).
    pub fn new(
        triangles: &[[usize; 3]],
        rest: &[f64],
        youngs_modulus: f64,
        poisson: f64,
        thickness: f64,
    ) -> Result<Self, ModelError> {
        let n = rest.len() / 3;
        let p = |i: usize| Vector3::new(rest[3 * i], rest[3 * i + 1], rest[3 * i + 2]);
        check_triangles(triangles, n)?;
        let mut rest_edges = Vec::with_capacity(triangles.len());
        for t in triangles {
            // The rest edges in the triangle's own plane: u along the first edge.
            let (e1, e2) = (p(t[1]) - p(t[0]), p(t[2]) - p(t[0]));
            let normal = e1.cross(&e2);
            let (u, v) = (e1.normalize(), normal.cross(&e1).normalize());
            rest_edges.push(Matrix2::new(e1.dot(&u), e2.dot(&u), e1.dot(&v), e2.dot(&v)));
        }
        Self::from_rest_edges(triangles, &rest_edges, youngs_modulus, poisson, thickness)
    }

    /// A membrane whose rest shape is given by 2-D texture coordinates `uv[i]` (m) of each
    /// node rather than by a 3-D mesh: the material is relaxed where the positions are an
    /// isometric image of the UV layout and stretched where not (a pre-tensioned sheet has UVs
    /// smaller than its positions). UV orientation does not matter.
    ///
    /// ```
    /// use optistep::energy::{Energy, Membrane};
    /// let uv = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]];
    /// let m = Membrane::from_uv(&[[0, 1, 2]], &uv, 1e4, 0.0, 1e-3).unwrap();
    /// // Positions: the same triangle stood up in the x–z plane, rotated: no strain.
    /// assert!(m.energy(&[0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0]).abs() < 1e-12);
    /// ```
    pub fn from_uv(
        triangles: &[[usize; 3]],
        uv: &[[f64; 2]],
        youngs_modulus: f64,
        poisson: f64,
        thickness: f64,
    ) -> Result<Self, ModelError> {
        let n = uv.len();
        check_triangles(triangles, n)?;
        let mut rest_edges = Vec::with_capacity(triangles.len());
        for t in triangles {
            let [a, b, c] = t.map(|i| uv[i]);
            rest_edges.push(Matrix2::new(
                b[0] - a[0],
                c[0] - a[0],
                b[1] - a[1],
                c[1] - a[1],
            ));
        }
        Self::from_rest_edges(triangles, &rest_edges, youngs_modulus, poisson, thickness)
    }

    /// Validates the material and builds the elements from each triangle's rest edge matrix
    /// `D_m` (2×2, columns the rest edges `b − a`, `c − a` in any orthonormal 2-D frame).
    fn from_rest_edges(
        triangles: &[[usize; 3]],
        rest_edges: &[Matrix2<f64>],
        youngs_modulus: f64,
        poisson: f64,
        thickness: f64,
    ) -> Result<Self, ModelError> {
        MembraneMaterial {
            youngs_modulus,
            poisson_ratio: poisson,
            thickness,
        }
        .validate()?;
        let mut elements = Vec::with_capacity(triangles.len());
        for (index, (t, dm)) in triangles.iter().zip(rest_edges).enumerate() {
            let area = 0.5 * dm.determinant().abs();
            let degenerate = ModelError::Parameter {
                element: "triangle",
                index,
                parameter: "area",
                requirement: "> 0 (a degenerate rest triangle)",
                value: area,
            };
            // Relative to the edge lengths, so the test is scale-free.
            if area.is_nan() || area <= 1e-12 * dm.norm_squared() {
                return Err(degenerate);
            }
            let dm_inv = dm.try_inverse().ok_or(degenerate)?;
            elements.push(Element {
                nodes: *t,
                dm_inv,
                area,
            });
        }
        let mu = youngs_modulus / (2.0 * (1.0 + poisson));
        let lambda = youngs_modulus * poisson / (1.0 - poisson * poisson);
        Ok(Self {
            elements,
            mu,
            lambda,
            thickness,
            stress: Carried::default(),
        })
    }

    /// The triangles, in element order.
    pub fn triangles(&self) -> impl Iterator<Item = &[usize; 3]> + '_ {
        self.elements.iter().map(|e| &e.nodes)
    }

    fn deformation(&self, e: &Element, x: &[f64]) -> Matrix3x2 {
        let p = |i: usize| Vector3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2]);
        let [a, b, c] = e.nodes;
        let ds = Matrix3x2::from_columns(&[p(b) - p(a), p(c) - p(a)]);
        ds * e.dm_inv
    }

    /// The Green strain `G = ½(FᵀF − I)` and the stress `S = 2μG + λ tr(G) I` at `F`.
    fn stress(&self, f: &Matrix3x2) -> (Matrix2<f64>, Matrix2<f64>) {
        let g = (f.transpose() * f - Matrix2::identity()) * 0.5;
        (g, self.constitutive(&g))
    }

    /// `2μG + λ tr(G) I`: the stress of a Green strain, or its change for a strain change.
    fn constitutive(&self, g: &Matrix2<f64>) -> Matrix2<f64> {
        g * (2.0 * self.mu) + Matrix2::identity() * (self.lambda * g.trace())
    }

    /// `δG = ½(δFᵀF + FᵀδF)`, the Green strain's change to first order in `δF`.
    fn strain_change(f: &Matrix3x2, df: &Matrix3x2) -> Matrix2<f64> {
        (df.transpose() * f + f.transpose() * df) * 0.5
    }

    /// A symmetric stress as the three values carried per element: `S₀₀, S₀₁, S₁₁`.
    fn packed(s: &Matrix2<f64>) -> [f64; 3] {
        [s[(0, 0)], s[(0, 1)], s[(1, 1)]]
    }

    /// A carried stress `S` with its compression floored at the primal stress's: each
    /// eigenvalue raised to at least `min(0, λ_min(S(x)))`. A step's linearisation promises the
    /// compression of a triangle it buckles, which the primal stress of the bent triangle does
    /// not have; compression deeper than the iterate's own makes the mixed Hessian indefinite
    /// where the primal one is not, and each shift that follows costs a factorisation
    /// (`tablecloth`, 2026-12-17: 9.2 against 8.1 factorisations per step unfloored, 8.0
    /// floored; `shell-sphere` 13.2, 12.4, primal 11.8). Tension is left alone: the spurious
    /// stretch the mixed form removes is tensile. Near the solution the carried stress is
    /// the primal one and the floor is inactive. `primal` is `S(x)`.
    fn floored(carried: Matrix2<f64>, primal: &Matrix2<f64>) -> Matrix2<f64> {
        let floor = primal.symmetric_eigenvalues().min().min(0.0);
        let eigen = carried.symmetric_eigen();
        if eigen.eigenvalues.min() >= floor {
            return carried;
        }
        let raised = eigen.eigenvalues.map(|l| l.max(floor));
        eigen.eigenvectors * Matrix2::from_diagonal(&raised) * eigen.eigenvectors.transpose()
    }

    /// The element Hessian `A h Bᵀ K B` at deformation `f`, with `B = ∂F/∂x` and `K` applying
    /// to each basis direction `δF`: `δP = F δS` (the strain part) plus `δF S` (the stress, or
    /// geometric, part), where `δS = 2μ δG + λ tr(δG) I`, `δG = ½(δFᵀF + FᵀδF)`. `s` is `S`:
    /// `S(F)` for the exact Hessian, a carried stress for the mixed form, zero for the strain
    /// part alone.
    fn element_hessian(&self, e: &Element, f: &Matrix3x2, s: &Matrix2<f64>) -> Matrix9 {
        let mut kf = Matrix6::zeros();
        for col in 0..6 {
            let mut df = Matrix3x2::zeros();
            df[(col % 3, col / 3)] = 1.0;
            let ds = self.constitutive(&Self::strain_change(f, &df));
            let dp = df * s + f * ds;
            for j in 0..2 {
                for i in 0..3 {
                    kf[(3 * j + i, col)] = dp[(i, j)];
                }
            }
        }
        let b = Self::dfdx(e);
        b.transpose() * kf * b * (e.area * self.thickness)
    }

    /// The strain-rate (Gauss–Newton) stiffness of each element at `x`: the 9×9 matrix
    /// `A h Bᵀ K B` of the quadratic form `A h ψ(S)`, `S = sym(Fᵀ δF)` the Green strain
    /// change to first order in a displacement `δx` (`δF = B δx`), `ψ(S) = μ tr S² + λ/2 (tr S)²`.
    /// PSD; it is the membrane's Hessian without the stress (geometric) term. Used for
    /// stiffness-proportional damping.
    pub(crate) fn strain_stiffness(&self, x: &[f64]) -> Vec<([usize; 3], Matrix9)> {
        self.elements
            .iter()
            .map(|e| {
                let k = self.element_hessian(e, &self.deformation(e, x), &Matrix2::zeros());
                (e.nodes, (k + k.transpose()) * 0.5)
            })
            .collect()
    }

    /// ∂F/∂x: 6 × 9, F vectorised by columns (entry (i, j) ↦ 3j + i).
    fn dfdx(e: &Element) -> Matrix6x9 {
        let mut b = Matrix6x9::zeros();
        for j in 0..2 {
            let (wb, wc) = (e.dm_inv[(0, j)], e.dm_inv[(1, j)]);
            for i in 0..3 {
                b[(3 * j + i, i)] = -(wb + wc);
                b[(3 * j + i, 3 + i)] = wb;
                b[(3 * j + i, 6 + i)] = wc;
            }
        }
        b
    }
}

impl Energy for Membrane {
    fn name(&self) -> &str {
        "membrane"
    }

    fn energy(&self, x: &[f64]) -> f64 {
        self.elements
            .iter()
            .map(|e| {
                let (g, _) = self.stress(&self.deformation(e, x));
                e.area
                    * self.thickness
                    * (self.mu * (g * g).trace() + 0.5 * self.lambda * g.trace().powi(2))
            })
            .sum()
    }

    fn add_gradient(&self, x: &[f64], grad: &mut [f64]) {
        for e in &self.elements {
            let f = self.deformation(e, x);
            let (_, s) = self.stress(&f);
            let gbc = (f * s) * e.dm_inv.transpose() * (e.area * self.thickness);
            let [a, b, c] = e.nodes;
            for i in 0..3 {
                grad[3 * b + i] += gbc[(i, 0)];
                grad[3 * c + i] += gbc[(i, 1)];
                grad[3 * a + i] -= gbc[(i, 0)] + gbc[(i, 1)];
            }
        }
    }

    fn add_rest_stiffness(&self, out: &mut HessianTriplets) {
        let w = self.thickness * (2.0 * self.mu + self.lambda);
        for e in &self.elements {
            let b = Self::dfdx(e);
            let k = b.transpose() * b * (w * e.area);
            for (p, &np) in e.nodes.iter().enumerate() {
                for (q, &nq) in e.nodes.iter().enumerate() {
                    let block: Matrix3<f64> = k.fixed_view::<3, 3>(3 * p, 3 * q).into_owned();
                    out.push_block(np, nq, &block);
                }
            }
        }
    }

    fn carry_forces(&self, on: bool) {
        self.stress.set(on);
    }

    /// `S ← (1 − α) S + α S_lin`, the stress linearised in the Green strain along `dx`; the
    /// first call of a simulation seeds `S = S(x)` before moving it.
    fn advance_forces(&self, x: &[f64], dx: &[f64], alpha: f64) {
        let mut carried = self.stress.lock();
        if !carried.on {
            return;
        }
        if carried.values.len() != 3 * self.elements.len() {
            carried.values = self
                .elements
                .iter()
                .flat_map(|e| Self::packed(&self.stress(&self.deformation(e, x)).1))
                .collect();
        }
        for (sigma, e) in carried.values.chunks_exact_mut(3).zip(&self.elements) {
            let f = self.deformation(e, x);
            let g = self.stress(&f).0 + Self::strain_change(&f, &self.deformation(e, dx));
            for (value, linearised) in sigma.iter_mut().zip(Self::packed(&self.constitutive(&g))) {
                *value = (1.0 - alpha) * *value + alpha * linearised;
            }
        }
    }

    fn add_hessian(&self, x: &[f64], mode: HessianMode, out: &mut HessianTriplets) {
        let carried = self.stress.lock();
        let stresses = (carried.on && carried.values.len() == 3 * self.elements.len())
            .then_some(carried.values.as_slice());
        for (i, e) in self.elements.iter().enumerate() {
            let f = self.deformation(e, x);
            let primal = self.stress(&f).1;
            let s = match stresses {
                Some(s) => {
                    let s = &s[3 * i..3 * i + 3];
                    Self::floored(Matrix2::new(s[0], s[1], s[1], s[2]), &primal)
                }
                None => primal,
            };
            let mut h = self.element_hessian(e, &f, &s);
            if mode.filters() {
                h = (h + h.transpose()) * 0.5;
                super::psd::filter_translation_free(&mut h, mode);
            }
            for (p, &np) in e.nodes.iter().enumerate() {
                for (q, &nq) in e.nodes.iter().enumerate() {
                    let block: Matrix3<f64> = h.fixed_view::<3, 3>(3 * p, 3 * q).into_owned();
                    out.push_block(np, nq, &block);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// The exact Hessian at `x`, dense and row-major (lower triangle filled).
    fn hessian(m: &Membrane, x: &[f64]) -> Vec<f64> {
        super::super::dense_exact_hessian(m, x)
    }

    /// The one element's strain part `A h Bᵀ (F δS) B` at `x`, row-major.
    fn strain_part(m: &Membrane, x: &[f64]) -> Vec<f64> {
        let k = m.strain_stiffness(x)[0].1;
        (0..81).map(|i| k[(i / 9, i % 9)]).collect()
    }

    /// The stress (geometric) part of the Hessian at `x`, `H(x) − strain part(x)`: linear in the
    /// stress `S(x)` and independent of `x` otherwise, so a combination of these is the
    /// geometric part of the same combination of stresses.
    fn stress_part(m: &Membrane, x: &[f64]) -> Vec<f64> {
        let (h, k) = (hessian(m, x), strain_part(m, x));
        h.iter().zip(&k).map(|(a, b)| a - b).collect()
    }

    fn assert_lower(actual: &[f64], expected: &[f64]) {
        let scale = expected.iter().fold(0.0f64, |s, v| s.max(v.abs()));
        for i in 0..9 {
            for j in 0..=i {
                assert_relative_eq!(
                    actual[9 * i + j],
                    expected[9 * i + j],
                    epsilon = 1e-11 * scale
                );
            }
        }
    }

    fn add(a: &[f64], b: &[f64], s: f64) -> Vec<f64> {
        a.iter().zip(b).map(|(x, y)| x + s * y).collect()
    }

    /// The mixed formulation's stress: primal until the first step, then the one linearised in
    /// the Green strain, blended by α, dropped when the formulation is switched off, kept by a
    /// release (membranes keep theirs), never shared by a clone. The Green strain is quadratic
    /// along a line, so `S(x) + (S(x + dx) − S(x − dx))/2` is the linearised stress exactly;
    /// through the geometric part's linearity in `S` that is the expected Hessian. (Every stress
    /// here is tensile, so the floor on compression is inactive.)
    #[test]
    fn the_carried_stress_is_the_one_linearised_in_the_green_strain() {
        let rest = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        let m = Membrane::new(&[[0, 1, 2]], &rest, 1e4, 0.3, 1e-3).unwrap();
        // Stretched both ways and sheared: all three stress components, tensile (so the floor
        // on compression, tested below, stays out of the way).
        let x = [0.0, 0.0, 0.0, 1.2, 0.1, 0.0, 0.15, 1.1, 0.05];
        m.carry_forces(true);
        assert_lower(&hessian(&m, &x), &hessian(&m.clone(), &x));
        // A step turning the triangle out of its plane and stretching it.
        let dx = [0.0, 0.0, 0.0, 0.05, -0.1, 0.3, -0.1, 0.2, 0.25];
        m.advance_forces(&x, &dx, 1.0);
        let (plus, minus) = (add(&x, &dx, 1.0), add(&x, &dx, -1.0));
        let linearised = add(
            &stress_part(&m.clone(), &x),
            &add(
                &stress_part(&m.clone(), &plus),
                &stress_part(&m.clone(), &minus),
                -1.0,
            ),
            0.5,
        );
        assert_lower(
            &hessian(&m, &plus),
            &add(&strain_part(&m, &plus), &linearised, 1.0),
        );
        // The primal stress of the turned triangle differs: the straight step's stretch.
        let primal = stress_part(&m.clone(), &plus);
        let gap = primal
            .iter()
            .zip(&linearised)
            .fold(0.0f64, |s, (a, b)| s.max((a - b).abs()));
        assert!(gap > 1e-3 * primal.iter().fold(0.0f64, |s, v| s.max(v.abs())));
        // Half a step onwards: half way from the carried stress to the linearised one there.
        let dy = [0.0, 0.0, 0.0, -0.02, 0.05, -0.1, 0.03, 0.0, 0.1];
        m.advance_forces(&plus, &dy, 0.5);
        let there = add(
            &stress_part(&m.clone(), &plus),
            &add(
                &stress_part(&m.clone(), &add(&plus, &dy, 1.0)),
                &stress_part(&m.clone(), &add(&plus, &dy, -1.0)),
                -1.0,
            ),
            0.5,
        );
        let moved = add(&plus, &dy, 0.5);
        let blended = add(&linearised, &add(&there, &linearised, -1.0), 0.5);
        assert_lower(
            &hessian(&m, &moved),
            &add(&strain_part(&m, &moved), &blended, 1.0),
        );
        // A release keeps a membrane's stress; switching the formulation off drops it.
        m.release_forces();
        assert_lower(
            &hessian(&m, &moved),
            &add(&strain_part(&m, &moved), &blended, 1.0),
        );
        m.carry_forces(false);
        assert_lower(&hessian(&m, &moved), &hessian(&m.clone(), &moved));
    }

    /// A carried compression deeper than the primal stress's is floored at it: an isotropic
    /// shrink by 10 % linearises to the compression of a 10 % strain, deeper than the primal
    /// 9.5 % Green strain of the shrunk triangle, so the mixed Hessian there is the exact one;
    /// at a stretched shape (primal tension) the same carried compression is floored at zero,
    /// leaving the strain part alone.
    #[test]
    fn a_carried_compression_is_no_deeper_than_the_primal_one() {
        let rest = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        let m = Membrane::new(&[[0, 1, 2]], &rest, 1e4, 0.3, 1e-3).unwrap();
        m.carry_forces(true);
        let shrink: Vec<f64> = rest.iter().map(|v| -0.1 * v).collect();
        m.advance_forces(&rest, &shrink, 1.0);
        let shrunk = add(&rest, &shrink, 1.0);
        assert_lower(&hessian(&m, &shrunk), &hessian(&m.clone(), &shrunk));
        let stretched: Vec<f64> = rest.iter().map(|v| 1.1 * v).collect();
        assert_lower(&hessian(&m, &stretched), &strain_part(&m, &stretched));
        // Unfloored, the carried compression would soften the shrunk triangle below the
        // exact Hessian: the test above can tell the two apart.
        let exact = hessian(&m.clone(), &shrunk);
        let strain = strain_part(&m, &shrunk);
        assert!((0..81).any(|i| (exact[i] - strain[i]).abs() > 1e-6 * strain[i].abs().max(1.0)));
    }
}
