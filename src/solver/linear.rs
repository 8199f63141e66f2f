//! The sparse Cholesky behind every Newton direction.
//!
//! The symbolic analysis (fill-reducing ordering, elimination tree, supernodes) depends only on
//! the sparsity pattern, so it is computed once per topology; each Newton iteration then runs
//! only the numeric factorisation into a reused buffer (faer's low-level API, no allocation)
//! and two triangular solves.
//!
//! A factorisation may also be computed in single precision ([`SparseCholesky::factorize_single`]):
//! half the memory traffic, which is what a supernodal factorisation and its solves are bound
//! by. Its solves carry a relative error of order `ε₃₂ κ(A)` (`ε₃₂ ≈ 6e-8`), which is free where
//! the factor only preconditions an iteration on the f64 matrix (the trust region's CG) and
//! wrong anywhere the solve is the answer.

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, SymbolicCholesky, SymbolicCholeskyRaw,
    SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};

use super::modified_ldlt::{gmw_bound, PivotRule};
use super::supernodal::{Elimination, Supernodal};

/// Threads of the f64 factorisations and solves (`supernodal`: the elimination tree split
/// into two halves that run at once) and of the Hessian's assembly (a sum of terms in two
/// parts, [`crate::energy::EnergySet`]); the result is the same for every choice, only the
/// time differs. faer's own kernels (the f32 preconditioner) stay sequential: its rayon
/// parallelism was slower than one thread on every size measured (README, *Speed*).
///
/// The default is every core (`Threads(0)`): on the benchmark cloth at N = 81 the step took
/// 472–515 ms on two threads against 592–638 on one and 639–663 with faer's factorisation,
/// in two alternated rounds (README, *Speed*); factors of fewer than 3e5 entries stay on one
/// thread.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Parallelism {
    /// One thread.
    Sequential,
    /// This many threads (0 = all cores, the default); the split uses at most two.
    Threads(usize),
}

impl Default for Parallelism {
    fn default() -> Self {
        Parallelism::Threads(0)
    }
}

impl Parallelism {
    /// From a thread count as scene files give it: 1 = sequential, 0 = all cores, `n` threads;
    /// a negative count is an error naming `setting`.
    pub fn from_threads(threads: i64, setting: &str) -> Result<Self, crate::ModelError> {
        match threads {
            1 => Ok(Parallelism::Sequential),
            t if t >= 0 => Ok(Parallelism::Threads(t as usize)),
            t => Err(crate::ModelError::Setting {
                setting: setting.into(),
                problem: format!("must be >= 0 (0 = all cores), got {t}"),
            }),
        }
    }

    /// The thread count: 1, `n`, or the machine's cores for `Threads(0)`.
    pub(crate) fn threads(self) -> usize {
        match self {
            Parallelism::Sequential => 1,
            Parallelism::Threads(0) => std::thread::available_parallelism().map_or(1, |n| n.get()),
            Parallelism::Threads(n) => n,
        }
    }
}

/// A symbolic Cholesky analysis plus the buffers its numeric factorisations reuse.
pub struct SparseCholesky {
    symbolic: SymbolicCholesky<usize>,
    factor: Vec<f64>,
    /// the single-precision factor and the matrix's values rounded to f32 (empty until the
    /// first single-precision factorisation)
    factor_single: Vec<f32>,
    values_single: Vec<f32>,
    /// the right-hand side of a single-precision solve
    rhs_single: Vec<f32>,
    buffer: MemBuffer,
    /// threads of our own supernodal factorisations and solves
    threads: usize,
    factored: Option<Precision>,
    /// `D` of a modified factorisation of `D A D` ([`SparseCholesky::factorize_modified`]),
    /// empty otherwise; solves apply it on both sides
    scaling: Vec<f64>,
    /// the scaled values `D A D` (scratch of [`SparseCholesky::factorize_modified`])
    values_scaled: Vec<f64>,
    /// the scatter map, tree split and scratch of our own supernodal factorisations
    supernodal: Supernodal,
}

/// The arithmetic a factorisation is computed in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Precision {
    /// f64 (every direct Newton solve; default).
    #[default]
    Double,
    /// f32 (preconditioners only).
    Single,
}

impl Precision {
    /// Every precision.
    pub const ALL: [Precision; 2] = [Precision::Double, Precision::Single];

    /// The scene-file name: `double` or `single`.
    pub fn name(self) -> &'static str {
        match self {
            Precision::Double => "double",
            Precision::Single => "single",
        }
    }

    /// Parses a scene-file name, or an error naming `setting` and the choices.
    pub fn parse(name: &str, setting: &str) -> Result<Self, crate::ModelError> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == name)
            .ok_or_else(|| {
                crate::error::unknown_name(setting, "precision", name, &Self::ALL.map(Self::name))
            })
    }
}

impl std::fmt::Debug for SparseCholesky {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SparseCholesky")
            .field("n", &self.symbolic.nrows())
            .field("nnz(L)", &self.factor.len())
            .finish()
    }
}

impl SparseCholesky {
    /// Analyses the lower-triangular pattern `(col_ptr, row_idx)` of an `n × n` matrix with
    /// faer's approximate minimum degree ordering.
    pub fn analyse(
        n: usize,
        col_ptr: &[usize],
        row_idx: &[usize],
        parallelism: Parallelism,
    ) -> Result<Self, String> {
        Self::analyse_ordered(n, col_ptr, row_idx, parallelism, None)
    }

    /// Analyses with the elimination order `order` (`order[i]` the index eliminated `i`-th;
    /// `None`: approximate minimum degree).
    pub fn analyse_ordered(
        n: usize,
        col_ptr: &[usize],
        row_idx: &[usize],
        parallelism: Parallelism,
        order: Option<&[usize]>,
    ) -> Result<Self, String> {
        let pattern = SymbolicSparseColMatRef::new_checked(n, n, col_ptr, None, row_idx);
        let inverse: Vec<usize> = match order {
            Some(o) => {
                let mut inv = vec![0; n];
                for (i, &k) in o.iter().enumerate() {
                    inv[k] = i;
                }
                inv
            }
            None => Vec::new(),
        };
        let ordering = match order {
            Some(o) => SymmetricOrdering::Custom(faer::perm::PermRef::new_checked(o, &inverse, n)),
            None => SymmetricOrdering::Amd,
        };
        let symbolic = factorize_symbolic_cholesky(
            pattern,
            Side::Lower,
            ordering,
            // Supernodal always: on the benchmark cloth faer's simplicial LLT was 2–10× slower
            // (N = 24: 6.1 vs 2.0 ms; N = 64: 135 vs 22 ms; N = 128: 1.07 s vs 0.11 s).
            CholeskySymbolicParams {
                supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
                ..Default::default()
            },
        )
        .map_err(|e| format!("symbolic analysis failed: {e:?}"))?;
        // faer's kernels run sequentially (see [`Parallelism`]).
        let par = Par::Seq;
        let req = StackReq::any_of(&[
            symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()),
            symbolic.solve_in_place_scratch::<f64>(1, par),
            symbolic.factorize_numeric_llt_scratch::<f32>(par, Default::default()),
            symbolic.solve_in_place_scratch::<f32>(1, par),
        ]);
        Ok(Self {
            factor: vec![0.0; symbolic.len_val()],
            factor_single: Vec::new(),
            values_single: Vec::new(),
            rhs_single: Vec::new(),
            buffer: MemBuffer::new(req),
            symbolic,
            threads: parallelism.threads(),
            factored: None,
            scaling: Vec::new(),
            values_scaled: Vec::new(),
            supernodal: Supernodal::default(),
        })
    }

    /// Whether the last factorisation succeeded (so solves are possible).
    pub fn is_factored(&self) -> bool {
        self.factored.is_some()
    }

    /// The precision of the last successful factorisation, `None` if the last one failed.
    pub fn precision(&self) -> Option<Precision> {
        self.factored
    }

    /// Number of stored entries of the factor `L`.
    pub fn factor_nnz(&self) -> usize {
        self.factor.len()
    }

    /// Factorises `A = L Lᵀ` for the lower triangle `values` on the analysed pattern, by our
    /// own supernodal elimination (`supernodal`; on two threads where the elimination tree
    /// splits and [`Parallelism`] allows). Returns `false` if `A` is not (numerically)
    /// positive definite, having stopped at the first pivot that is not positive.
    pub fn factorize(&mut self, col_ptr: &[usize], row_idx: &[usize], values: &[f64]) -> bool {
        if !self.is_supernodal() {
            return self.factorize_reference(col_ptr, row_idx, values);
        }
        self.scaling.clear();
        let ok = self
            .supernodal
            .factorize(
                &self.symbolic,
                &mut self.factor,
                (col_ptr, row_idx, values),
                Elimination::Cholesky,
                self.threads,
            )
            .is_ok();
        self.factored = ok.then_some(Precision::Double);
        ok
    }

    /// Whether faer's analysis is supernodal — always, but for a diagonal pattern (no
    /// elimination updates), which faer analyses simplicially; that one faer factorises.
    fn is_supernodal(&self) -> bool {
        matches!(self.symbolic.raw(), SymbolicCholeskyRaw::Supernodal(_))
    }

    /// [`SparseCholesky::factorize`] by faer's own numeric `L Lᵀ` (sequential), the reference
    /// `optistep export-hessian --time` compares against; the factor is the same to rounding.
    pub fn factorize_reference(
        &mut self,
        col_ptr: &[usize],
        row_idx: &[usize],
        values: &[f64],
    ) -> bool {
        self.scaling.clear();
        let ok = numeric_llt(
            &self.symbolic,
            &mut self.factor,
            (col_ptr, row_idx, values),
            Par::Seq,
            &mut self.buffer,
        );
        self.factored = ok.then_some(Precision::Double);
        ok
    }

    /// A modified Cholesky factorisation of the lower triangle `values` of `A`, scaled by the
    /// diagonal `D = diag(scaling)`: `L Δ Lᵀ = D A D + E` with Gill, Murray and Wright's rule
    /// on the supernodal structure of this analysis (`modified_ldlt`): every pivot `≤ floor`
    /// of the elimination becomes `pivot`, and every pivot is raised to at least `θ_j²/β²`
    /// (`θ_j` the largest entry below it, `β²` GMW's bound of `D A D`), so that
    /// `|l_ij| √Δ_j ≤ β` and the elimination cannot grow. `E` is diagonal and non-negative,
    /// and zero when `D A D` is positive definite with every pivot above `floor`. Later
    /// solves return `(A + D⁻¹ E D⁻¹)⁻¹ b = D (L Δ Lᵀ)⁻¹ D b`. `false` only for a non-finite
    /// value in `A`.
    ///
    /// Until 2026-12-21 this was faer's dynamically regularised `L D Lᵀ`, the replacement
    /// alone: it bounds no entry of `L`, and on strongly indefinite matrices it broke down
    /// (N = 64 benchmark cloth's Hessian with `1.05 W` off its diagonal: a non-finite solve at
    /// `pivot = 10⁻² max Sᵢᵢ`; in the solver at N = 128, 22 breakdowns in 12 steps, each an
    /// extra factorisation). Measured 2026-12-21, the bounded factor costs 1.0–1.4× faer's
    /// `L Lᵀ` of the same matrix (`optistep export-hessian --time` prints both).
    ///
    /// With `D = W^{-1/2}` for a positive diagonal `W`, a threshold in `D A D`'s units is
    /// relative to `W` at every DOF alike: the inertia `W = M/(c h²)` makes it a fraction of
    /// each node's own mass term.
    ///
    /// A diagonal pattern (analysed simplicially by faer) has no modified factorisation here:
    /// `false`, and the solver projects instead.
    pub fn factorize_modified(
        &mut self,
        (col_ptr, row_idx, values): (&[usize], &[usize], &[f64]),
        scaling: &[f64],
        floor: f64,
        pivot: f64,
    ) -> bool {
        if !self.is_supernodal() {
            self.factored = None;
            return false;
        }
        self.values_scaled.clear();
        self.values_scaled.extend_from_slice(values);
        for (col, &dc) in scaling.iter().enumerate() {
            for k in col_ptr[col]..col_ptr[col + 1] {
                self.values_scaled[k] *= scaling[row_idx[k]] * dc;
            }
        }
        let rule = PivotRule {
            floor,
            pivot,
            beta_squared: gmw_bound(col_ptr, row_idx, &self.values_scaled),
        };
        let ok = self
            .supernodal
            .factorize(
                &self.symbolic,
                &mut self.factor,
                (col_ptr, row_idx, &self.values_scaled),
                Elimination::Modified(rule),
                self.threads,
            )
            .is_ok();
        self.factored = ok.then_some(Precision::Double);
        self.scaling.clear();
        if ok {
            self.scaling.extend_from_slice(scaling);
        }
        ok
    }

    /// [`SparseCholesky::factorize`] in f32: `values` rounded to single precision, factorised
    /// in single precision. `false` if that matrix is not numerically positive definite in f32
    /// — which a positive definite `A` with `κ(A) ≳ 1/ε₃₂` can be; callers that need a factor
    /// then retry in f64.
    pub fn factorize_single(
        &mut self,
        col_ptr: &[usize],
        row_idx: &[usize],
        values: &[f64],
    ) -> bool {
        self.scaling.clear();
        self.values_single.clear();
        self.values_single.extend(values.iter().map(|&v| v as f32));
        if self.values_single.iter().any(|v| !v.is_finite()) {
            // A value beyond f32's range.
            self.factored = None;
            return false;
        }
        self.factor_single.resize(self.symbolic.len_val(), 0.0);
        let ok = numeric_llt(
            &self.symbolic,
            &mut self.factor_single,
            (col_ptr, row_idx, &self.values_single),
            Par::Seq,
            &mut self.buffer,
        );
        self.factored = ok.then_some(Precision::Single);
        ok
    }

    /// Solves `A x = b` in place with the last successful factorisation (in its precision;
    /// `rhs` rounded to f32 and the result widened back for a single-precision factor).
    pub fn solve_in_place(&mut self, rhs: &mut [f64]) {
        match self.factored {
            Some(Precision::Double) => {
                if !self.is_supernodal() {
                    triangular_solves(
                        &self.symbolic,
                        &self.factor,
                        rhs,
                        Par::Seq,
                        &mut self.buffer,
                    );
                } else if self.scaling.is_empty() {
                    self.supernodal
                        .solve_in_place(&self.symbolic, &self.factor, rhs, self.threads);
                } else {
                    for (r, d) in rhs.iter_mut().zip(&self.scaling) {
                        *r *= d;
                    }
                    let n = rhs.len();
                    faer::sparse::linalg::cholesky::LdltRef::new(&self.symbolic, &self.factor)
                        .solve_in_place_with_conj(
                            Conj::No,
                            MatMut::from_column_major_slice_mut(rhs, n, 1),
                            Par::Seq,
                            MemStack::new(&mut self.buffer),
                        );
                    for (r, d) in rhs.iter_mut().zip(&self.scaling) {
                        *r *= d;
                    }
                }
            }
            Some(Precision::Single) => {
                self.rhs_single.clear();
                self.rhs_single.extend(rhs.iter().map(|&v| v as f32));
                triangular_solves(
                    &self.symbolic,
                    &self.factor_single,
                    &mut self.rhs_single,
                    Par::Seq,
                    &mut self.buffer,
                );
                for (r, &s) in rhs.iter_mut().zip(&self.rhs_single) {
                    *r = f64::from(s);
                }
            }
            None => panic!("solve_in_place before a successful factorize"),
        }
    }
}

/// `L Lᵀ x = b` in place (`rhs` holds `b`, then `x`) with the factor `factor`, in `T`'s
/// arithmetic.
fn triangular_solves<T: faer::traits::ComplexField>(
    symbolic: &SymbolicCholesky<usize>,
    factor: &[T],
    rhs: &mut [T],
    par: Par,
    buffer: &mut MemBuffer,
) {
    let n = rhs.len();
    faer::sparse::linalg::cholesky::LltRef::new(symbolic, factor).solve_in_place_with_conj(
        Conj::No,
        MatMut::from_column_major_slice_mut(rhs, n, 1),
        par,
        MemStack::new(buffer),
    );
}

/// The numeric LLᵀ of the lower triangle `(col_ptr, row_idx, values)` into `factor`, in `T`'s
/// arithmetic; `false` if a pivot is not positive.
fn numeric_llt<T: faer::traits::ComplexField>(
    symbolic: &SymbolicCholesky<usize>,
    factor: &mut [T],
    (col_ptr, row_idx, values): (&[usize], &[usize], &[T]),
    par: Par,
    buffer: &mut MemBuffer,
) -> bool {
    let n = symbolic.nrows();
    let pattern = SymbolicSparseColMatRef::new_checked(n, n, col_ptr, None, row_idx);
    let a = SparseColMatRef::new(pattern, values);
    symbolic
        .factorize_numeric_llt(
            factor,
            a,
            Side::Lower,
            Default::default(),
            par,
            MemStack::new(buffer),
            Default::default(),
        )
        .is_ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn solves_a_small_spd_system_and_detects_indefinite() {
        // A = [[4, 1, 0], [1, 3, 1], [0, 1, 2]], lower triangle by columns.
        let col_ptr = [0, 2, 4, 5];
        let row_idx = [0, 1, 1, 2, 2];
        let values = [4.0, 1.0, 3.0, 1.0, 2.0];
        let mut chol =
            SparseCholesky::analyse(3, &col_ptr, &row_idx, Parallelism::Sequential).unwrap();
        assert!(chol.factorize(&col_ptr, &row_idx, &values));
        let mut b = [1.0, 2.0, 3.0];
        chol.solve_in_place(&mut b);
        // A b = (1, 2, 3)
        let r = [
            4.0 * b[0] + b[1] - 1.0,
            b[0] + 3.0 * b[1] + b[2] - 2.0,
            b[1] + 2.0 * b[2] - 3.0,
        ];
        for r in r {
            assert_relative_eq!(r, 0.0, epsilon = 1e-14);
        }
        assert!(!chol.factorize(&col_ptr, &row_idx, &[4.0, 1.0, -3.0, 1.0, 2.0]));
    }

    /// A modified factorisation leaves a positive definite matrix alone (its solve is the
    /// plain one, the scaling undone), and changes an indefinite one only at the pivot that
    /// fails: for `A = diag(4, −2, 9)` scaled by `D = diag(½, 1, ⅓)`, `D A D = diag(1, −2, 1)`,
    /// the middle pivot becomes `p`, and the solve is `x₂ = D₂² b₂ / p`.
    #[test]
    #[allow(clippy::float_cmp)] // the same factorisation twice: bit for bit the same solve
    fn a_modified_factorisation_changes_only_the_failing_pivot() {
        let col_ptr = [0, 2, 4, 5];
        let row_idx = [0, 1, 1, 2, 2];
        let spd = [4.0, 1.0, 3.0, 1.0, 2.0];
        let scaling = [0.5, 1.0, 1.0 / 3.0];
        let mut chol =
            SparseCholesky::analyse(3, &col_ptr, &row_idx, Parallelism::Sequential).unwrap();
        assert!(chol.factorize(&col_ptr, &row_idx, &spd));
        let mut plain = [1.0, 2.0, 3.0];
        chol.solve_in_place(&mut plain);
        // Floor far below every pivot of D A D: nothing changes.
        assert!(chol.factorize_modified((&col_ptr, &row_idx, &spd), &scaling, 1e-3, 10.0));
        let mut modified = [1.0, 2.0, 3.0];
        chol.solve_in_place(&mut modified);
        for (m, p) in modified.iter().zip(plain) {
            assert_relative_eq!(*m, p, max_relative = 1e-12);
        }
        // diag(4, −2, 9): LLT fails; the modified factor replaces the −2 pivot by 5.
        let indefinite = [4.0, 0.0, -2.0, 0.0, 9.0];
        assert!(!chol.factorize(&col_ptr, &row_idx, &indefinite));
        let pivot = 5.0;
        assert!(chol.factorize_modified((&col_ptr, &row_idx, &indefinite), &scaling, 1e-3, pivot));
        let mut x = [1.0, 2.0, 3.0];
        chol.solve_in_place(&mut x);
        assert_relative_eq!(x[0], 1.0 / 4.0, max_relative = 1e-12);
        assert_relative_eq!(x[1], 2.0 / pivot, max_relative = 1e-12);
        assert_relative_eq!(x[2], 3.0 / 9.0, max_relative = 1e-12);
        // A plain factorisation afterwards solves without the scaling.
        assert!(chol.factorize(&col_ptr, &row_idx, &spd));
        let mut again = [1.0, 2.0, 3.0];
        chol.solve_in_place(&mut again);
        assert_eq!(again, plain);
    }

    /// The 1-D Laplacian `tridiag(−1, 2 + σ, −1)` of size `n`, lower triangle by columns.
    fn laplacian(n: usize, sigma: f64) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
        let (mut col_ptr, mut row_idx, mut values) = (vec![0], Vec::new(), Vec::new());
        for j in 0..n {
            row_idx.push(j);
            values.push(2.0 + sigma);
            if j + 1 < n {
                row_idx.push(j + 1);
                values.push(-1.0);
            }
            col_ptr.push(row_idx.len());
        }
        (col_ptr, row_idx, values)
    }

    #[test]
    fn a_single_precision_factor_solves_to_f32_accuracy() {
        // σ = 0.01: κ ≤ (4 + σ)/σ ≈ 400, so the f32 solve's relative error is at most of
        // order κ ε₃₂ ≈ 2.4e-5; the f64 one is at round-off.
        let n = 200;
        let (col_ptr, row_idx, values) = laplacian(n, 0.01);
        let mut chol =
            SparseCholesky::analyse(n, &col_ptr, &row_idx, Parallelism::Sequential).unwrap();
        let b: Vec<f64> = (0..n).map(|i| (0.1 * i as f64).sin()).collect();
        let solve = |chol: &mut SparseCholesky| {
            let mut x = b.clone();
            chol.solve_in_place(&mut x);
            x
        };
        assert!(chol.factorize(&col_ptr, &row_idx, &values));
        assert_eq!(chol.precision(), Some(Precision::Double));
        let exact = solve(&mut chol);
        assert!(chol.factorize_single(&col_ptr, &row_idx, &values));
        assert_eq!(chol.precision(), Some(Precision::Single));
        let single = solve(&mut chol);
        let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let diff: Vec<f64> = single.iter().zip(&exact).map(|(a, b)| a - b).collect();
        let relative = norm(&diff) / norm(&exact);
        assert!(relative < 400.0 * f64::from(f32::EPSILON), "{relative:e}");
        // Not an f64 solve in disguise.
        assert!(relative > 1e-12, "{relative:e}");
    }

    #[test]
    fn a_single_precision_factorisation_fails_where_f32_cannot_resolve_the_matrix() {
        // [[1, 1 − 1e-9], [1 − 1e-9, 1]] has eigenvalues 2 and 1e-9: positive definite in f64,
        // singular once 1 − 1e-9 rounds to 1 in f32.
        let (col_ptr, row_idx) = ([0, 2, 3], [0, 1, 1]);
        let values = [1.0, 1.0 - 1e-9, 1.0];
        let mut chol =
            SparseCholesky::analyse(2, &col_ptr, &row_idx, Parallelism::Sequential).unwrap();
        assert!(!chol.factorize_single(&col_ptr, &row_idx, &values));
        assert!(!chol.is_factored());
        assert!(chol.factorize(&col_ptr, &row_idx, &values));
        // A value beyond f32's range is a failure, not an infinite factor.
        assert!(!chol.factorize_single(&col_ptr, &row_idx, &[1e39, 0.0, 1.0]));
        assert_eq!(chol.precision(), None);
    }
}
