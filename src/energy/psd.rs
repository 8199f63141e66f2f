//! Projection of small dense element Hessians onto the positive semi-definite cone.

use nalgebra::{SMatrix, SymmetricEigen};

/// Symmetric matrices that can be projected onto the PSD cone: `Q max(Λ, 0) Qᵀ` from the
/// eigen-decomposition `m = Q Λ Qᵀ`, the nearest PSD matrix in the Frobenius norm.
pub trait ProjectPsd {
    /// Projects in place.
    fn project_psd(&mut self);
}

macro_rules! impl_project_psd {
    ($($n:literal),*) => {$(
        impl ProjectPsd for SMatrix<f64, $n, $n> {
            fn project_psd(&mut self) {
                let mut eig = SymmetricEigen::new(*self);
                if eig.eigenvalues.iter().all(|&l| l >= 0.0) {
                    return;
                }
                for l in eig.eigenvalues.iter_mut() {
                    *l = l.max(0.0);
                }
                *self = eig.recompose();
            }
        }
    )*};
}

impl_project_psd!(2, 3, 4, 6, 9, 12);

/// Projects a small symmetric matrix onto the PSD cone in place (see [`ProjectPsd`]).
///
/// ```
/// use nalgebra::Matrix2;
/// let mut m = Matrix2::new(1.0, 2.0, 2.0, 1.0); // eigenvalues 3 and −1
/// optistep::energy::project_psd(&mut m);
/// let e = m.symmetric_eigenvalues();
/// assert!(e.min() > -1e-12 && (e.max() - 3.0).abs() < 1e-12);
/// ```
pub fn project_psd<M: ProjectPsd>(m: &mut M) {
    m.project_psd();
}
