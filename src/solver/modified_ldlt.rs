//! A stable modified Cholesky factorisation `L D Lᵀ = A + E` on faer's supernodal structure.
//!
//! Gill, Murray and Wright's rule (*Practical Optimization*, 1981, §4.4.2.2): eliminating
//! column `j`, with `c_jj` its pivot and `θ_j = max_{i>j} |c_ij|` the largest entry below it
//! (both after the updates of the columns before), the pivot becomes
//!
//! ```text
//! d_j = max(d̃_j, θ_j² / β²),   d̃_j = c_jj if c_jj > floor, else pivot,
//! ```
//!
//! so that every entry of the factor obeys `|l_ij| √d_j ≤ β`: the elimination cannot grow,
//! whatever the inertia of `A`. `E = diag(d_j − c_jj)` is diagonal and non-negative (in the
//! permuted order). With `β² ≥ γ = maxᵢ |aᵢᵢ|` a positive definite `A` whose pivots all
//! exceed `floor` is not changed: its Schur complements obey `c_ij² ≤ c_ii c_jj ≤ γ c_jj`.
//! GMW's choice `β² = max(γ, ξ/√(n²−1), ε)` (`ξ` the largest off-diagonal `|aᵢⱼ|`) is
//! [`gmw_bound`].
//!
//! faer's dynamically regularised `L D Lᵀ` applies the `floor`/`pivot` replacement alone: it
//! bounds no entry of `L`, and on strongly indefinite matrices its elimination overflowed
//! (the benchmark cloth at N = 128 broke down 22 times in 12 steps). This module adds the
//! bound, computed over each column's full height in the supernode's panel, and stores the
//! factor in faer's supernodal `L D Lᵀ` layout (each supernode a column-major panel: `D` on
//! the diagonal of its top block, unit `L` below), so faer's `LdltRef` solves with it.
//!
//! The elimination between supernodes is `supernodal`'s (right-looking: each pushes
//! `L_R D L_Rᵀ` of its off-diagonal rows `R` to the ancestors that own them, sequentially or
//! split between two threads); this module gives the rule and the panel's elimination,
//! blocked: a block of columns is eliminated column by column over the panel's full height
//! (so `θ_j` is known before `d_j` is chosen), then the rest of the panel is updated by one
//! product.

use super::supernodal::{subtract_columns, Breakdown, BLOCK};
use faer::linalg::matmul::matmul;
use faer::reborrow::{Reborrow, ReborrowMut};
use faer::{Accum, MatMut, Par};

/// What the pivots of a modified factorisation obey.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct PivotRule {
    /// a pivot `≤ floor` is replaced by `pivot`
    pub floor: f64,
    /// the replacement of a pivot `≤ floor`
    pub pivot: f64,
    /// `β²`: every pivot is at least `θ_j²/β²`
    pub beta_squared: f64,
}

/// GMW's `β² = max(γ, ξ/√(n²−1), ε)` of the lower triangle `(col_ptr, row_idx, values)`.
pub(crate) fn gmw_bound(col_ptr: &[usize], row_idx: &[usize], values: &[f64]) -> f64 {
    let n = col_ptr.len() - 1;
    let (mut gamma, mut xi) = (0.0f64, 0.0f64);
    for col in 0..n {
        for k in col_ptr[col]..col_ptr[col + 1] {
            if row_idx[k] == col {
                gamma = gamma.max(values[k].abs());
            } else {
                xi = xi.max(values[k].abs());
            }
        }
    }
    let nf = n as f64;
    let off = if n > 1 {
        xi / (nf * nf - 1.0).sqrt()
    } else {
        0.0
    };
    gamma.max(off).max(f64::EPSILON)
}

/// Eliminates the `nrows × w` column-major panel of one supernode in place under `rule`
/// (its top `w × w` block becomes `D` and unit `L`, the rows below `L`), returning how many
/// pivots were changed. `block` is scratch.
#[inline(always)]
pub(crate) fn modified_panel(
    panel: &mut [f64],
    nrows: usize,
    w: usize,
    rule: PivotRule,
    block: &mut Vec<f64>,
    par: Par,
) -> Result<usize, Breakdown> {
    let mut changed = 0;
    let mut j0 = 0;
    while j0 < w {
        let j1 = (j0 + BLOCK).min(w);
        for j in j0..j1 {
            let (left, right) = panel.split_at_mut(j * nrows);
            let col = &mut right[..nrows];
            let mut a = [0.0; BLOCK];
            for (a, k) in a.iter_mut().zip(j0..j) {
                *a = left[k * nrows + j] * left[k * nrows + k];
            }
            subtract_columns(&mut col[j..], left, nrows, j, j0, &a[..j - j0]);
            let c = col[j];
            let theta = col[j + 1..].iter().fold(0.0f64, |t, v| t.max(v.abs()));
            if !c.is_finite() || !theta.is_finite() {
                return Err(Breakdown::NonFinite);
            }
            let d = (if c > rule.floor { c } else { rule.pivot })
                .max(theta * theta / rule.beta_squared);
            if d.to_bits() != c.to_bits() {
                // the pivot was replaced or raised (an exact test: a kept pivot is `c` itself)
                changed += 1;
            }
            col[j] = d;
            let inv = d.recip();
            for v in &mut col[j + 1..] {
                *v *= inv;
            }
        }
        if j1 < w {
            // P[j1.., j1..] −= L[j1.., j0..j1] D L[j1..w, j0..j1]ᵀ
            let mut whole = MatMut::from_column_major_slice_mut(panel, nrows, w);
            let (done, mut rest) = whole.rb_mut().split_at_col_mut(j1);
            let l_block = done.rb().submatrix(j1, j0, nrows - j1, j1 - j0);
            block.resize((w - j1) * (j1 - j0), 0.0);
            let mut scaled = MatMut::from_column_major_slice_mut(block, w - j1, j1 - j0);
            for k in 0..j1 - j0 {
                let d = done[(j0 + k, j0 + k)];
                for i in 0..w - j1 {
                    scaled[(i, k)] = l_block[(i, k)] * d;
                }
            }
            matmul(
                rest.rb_mut().subrows_mut(j1, nrows - j1),
                Accum::Add,
                l_block,
                scaled.rb().transpose(),
                -1.0,
                par,
            );
        }
        j0 = j1;
    }
    // faer's layout: the top block's strict upper triangle is zero.
    for j in 1..w {
        panel[j * nrows..j * nrows + j].fill(0.0);
    }
    Ok(changed)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::solver::supernodal::{Elimination, Supernodal};
    use approx::assert_relative_eq;
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::sparse::linalg::cholesky::{
        factorize_symbolic_cholesky, CholeskySymbolicParams, LdltRef, LltRef, SymbolicCholesky,
        SymbolicCholeskyRaw, SymmetricOrdering,
    };
    use faer::sparse::linalg::SupernodalThreshold;
    use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
    use faer::{Conj, Side};

    /// A lower triangle by columns.
    pub(crate) struct Lower {
        pub(crate) col_ptr: Vec<usize>,
        pub(crate) row_idx: Vec<usize>,
        pub(crate) values: Vec<f64>,
    }

    impl Lower {
        fn n(&self) -> usize {
            self.col_ptr.len() - 1
        }

        /// `A x` of the symmetric matrix.
        pub(crate) fn times(&self, x: &[f64]) -> Vec<f64> {
            let mut y = vec![0.0; x.len()];
            for c in 0..self.n() {
                for k in self.col_ptr[c]..self.col_ptr[c + 1] {
                    let (r, v) = (self.row_idx[k], self.values[k]);
                    y[r] += v * x[c];
                    if r != c {
                        y[c] += v * x[r];
                    }
                }
            }
            y
        }
    }

    /// `(L₂ ⊗ B) − σ I`: the 5-point Laplacian of a `side × side` grid coupled with
    /// `B = [[2, 1, 0], [1, 2, 1], [0, 1, 2]]` at each node (three DOFs per node, like the
    /// cloth's), its diagonal perturbed so no two pivots tie. `σ = 0`: positive definite;
    /// `σ` beyond the smallest eigenvalue: indefinite.
    pub(crate) fn grid(side: usize, sigma: f64) -> Lower {
        let b = [[2.0, 1.0, 0.0], [1.0, 2.0, 1.0], [0.0, 1.0, 2.0]];
        let node = |x: usize, y: usize| x + side * y;
        let n = 3 * side * side;
        let mut columns: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
        for y in 0..side {
            for x in 0..side {
                let i = node(x, y);
                let mut neighbours = Vec::new();
                if x + 1 < side {
                    neighbours.push(node(x + 1, y));
                }
                if y + 1 < side {
                    neighbours.push(node(x, y + 1));
                }
                #[allow(clippy::needless_range_loop)] // a and c index B and the DOFs alike
                for a in 0..3 {
                    for c in 0..3 {
                        if b[a][c] == 0.0 {
                            continue;
                        }
                        let (row, col) = (3 * i + a, 3 * i + c);
                        if row >= col {
                            let shift = if row == col {
                                -sigma + 1e-3 * ((row * 7919) % 101) as f64
                            } else {
                                0.0
                            };
                            columns[col].push((row, 4.0 * b[a][c] + shift));
                        }
                    }
                    for &j in &neighbours {
                        for c in 0..3 {
                            if b[a][c] != 0.0 {
                                // lower triangle: row 3j + c > 3i + a since j > i
                                columns[3 * i + a].push((3 * j + c, -b[a][c]));
                            }
                        }
                    }
                }
            }
        }
        let (mut col_ptr, mut row_idx, mut values) = (vec![0], Vec::new(), Vec::new());
        for mut col in columns {
            col.sort_by_key(|&(r, _)| r);
            for (r, v) in col {
                row_idx.push(r);
                values.push(v);
            }
            col_ptr.push(row_idx.len());
        }
        Lower {
            col_ptr,
            row_idx,
            values,
        }
    }

    pub(crate) fn analyse(a: &Lower) -> SymbolicCholesky<usize> {
        let n = a.n();
        let pattern = SymbolicSparseColMatRef::new_checked(n, n, &a.col_ptr, None, &a.row_idx);
        factorize_symbolic_cholesky(
            pattern,
            Side::Lower,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams {
                supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
                ..Default::default()
            },
        )
        .unwrap()
    }

    /// faer's own supernodal `L Lᵀ` of `a`, the reference.
    pub(crate) fn faer_llt(symbolic: &SymbolicCholesky<usize>, a: &Lower) -> Option<Vec<f64>> {
        let n = a.col_ptr.len() - 1;
        let pattern = SymbolicSparseColMatRef::new_checked(n, n, &a.col_ptr, None, &a.row_idx);
        let mut factor = vec![0.0; symbolic.len_val()];
        let mut buffer = MemBuffer::new(
            symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
        );
        let ok = symbolic
            .factorize_numeric_llt(
                &mut factor,
                SparseColMatRef::new(pattern, &a.values),
                Side::Lower,
                Default::default(),
                Par::Seq,
                MemStack::new(&mut buffer),
                Default::default(),
            )
            .is_ok();
        ok.then_some(factor)
    }

    fn solve(symbolic: &SymbolicCholesky<usize>, factor: &[f64], b: &[f64]) -> Vec<f64> {
        let mut x = b.to_vec();
        let n = x.len();
        let mut buffer = MemBuffer::new(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        LdltRef::new(symbolic, factor).solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(&mut x, n, 1),
            Par::Seq,
            MemStack::new(&mut buffer),
        );
        x
    }

    fn rhs(n: usize, phase: f64) -> Vec<f64> {
        (0..n)
            .map(|i| (0.37 * i as f64 + phase).sin() + 0.5)
            .collect()
    }

    fn modified_factor(a: &Lower, rule: PivotRule) -> (SymbolicCholesky<usize>, Vec<f64>, usize) {
        let symbolic = analyse(a);
        let mut factor = vec![0.0; symbolic.len_val()];
        let changed = Supernodal::default()
            .factorize(
                &symbolic,
                &mut factor,
                (&a.col_ptr, &a.row_idx, &a.values),
                Elimination::Modified(rule),
                1,
            )
            .unwrap();
        (symbolic, factor, changed)
    }

    /// The grid is large enough for supernodes wider than [`BLOCK`] (its top separator) and
    /// for many pushes to ancestors: a positive definite matrix is factorised unchanged, and
    /// its solve is faer's `L Lᵀ` one.
    #[test]
    fn a_positive_definite_matrix_is_factorised_unchanged() {
        let a = grid(24, 0.0);
        let rule = PivotRule {
            floor: 1e-10,
            pivot: 1.0,
            beta_squared: gmw_bound(&a.col_ptr, &a.row_idx, &a.values),
        };
        let (symbolic, factor, changed) = modified_factor(&a, rule);
        let SymbolicCholeskyRaw::Supernodal(sn) = symbolic.raw() else {
            unreachable!()
        };
        let widest = (0..sn.n_supernodes())
            .map(|s| sn.supernode_end()[s] - sn.supernode_begin()[s])
            .max()
            .unwrap();
        assert!(widest > BLOCK, "widest supernode {widest}");
        assert_eq!(changed, 0);
        let b = rhs(a.n(), 0.0);
        let x = solve(&symbolic, &factor, &b);
        let llt = faer_llt(&symbolic, &a).expect("the grid is positive definite");
        let reference = LltRef::new(&symbolic, &llt);
        let mut y = b.clone();
        let mut buffer = MemBuffer::new(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        reference.solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(&mut y, a.n(), 1),
            Par::Seq,
            MemStack::new(&mut buffer),
        );
        for (xi, yi) in x.iter().zip(&y) {
            assert_relative_eq!(*xi, *yi, max_relative = 1e-10, epsilon = 1e-12);
        }
        let r = a.times(&x);
        for (ri, bi) in r.iter().zip(&b) {
            assert_relative_eq!(*ri, *bi, epsilon = 1e-10);
        }
    }

    /// On a strongly indefinite matrix the factor is `A + E` with `E` diagonal and
    /// non-negative: `b − A x = E x` for every right-hand side, so `Eᵢᵢ = (b − A x)ᵢ / xᵢ`
    /// agrees between two of them, and every entry obeys GMW's bound `|l_ij| √d_j ≤ β`.
    #[test]
    fn an_indefinite_matrix_gets_a_bounded_diagonal_modification() {
        let a = grid(24, 6.0);
        let beta_squared = gmw_bound(&a.col_ptr, &a.row_idx, &a.values);
        let rule = PivotRule {
            floor: 1e-3,
            pivot: 0.1,
            beta_squared,
        };
        let (symbolic, factor, changed) = modified_factor(&a, rule);
        assert!(
            changed > a.n() / 10,
            "{changed} of {} pivots changed",
            a.n()
        );
        let modification = |phase: f64| {
            let b = rhs(a.n(), phase);
            let x = solve(&symbolic, &factor, &b);
            let ax = a.times(&x);
            (0..a.n())
                .map(|i| (x[i], (b[i] - ax[i]) / x[i]))
                .collect::<Vec<_>>()
        };
        let (e1, e2) = (modification(0.0), modification(1.3));
        let mut compared = 0;
        for ((x1, d1), (x2, d2)) in e1.into_iter().zip(e2) {
            // Where x is not tiny the ratio is accurate.
            if x1.abs() > 1e-6 && x2.abs() > 1e-6 {
                compared += 1;
                assert_relative_eq!(d1, d2, epsilon = 1e-6, max_relative = 1e-6);
                assert!(d1 > -1e-8, "E_ii = {d1}");
            }
        }
        assert!(compared > a.n() / 2);
        let SymbolicCholeskyRaw::Supernodal(sn) = symbolic.raw() else {
            unreachable!()
        };
        let beta = beta_squared.sqrt();
        for s in 0..sn.n_supernodes() {
            let w = sn.supernode_end()[s] - sn.supernode_begin()[s];
            let rows = w + sn.supernode(s).pattern().len();
            let panel = &factor[sn.col_ptr_for_val()[s]..][..rows * w];
            for j in 0..w {
                let d = panel[j * rows + j];
                assert!(d > 0.0);
                for i in j + 1..rows {
                    let l = panel[j * rows + i];
                    assert!(
                        l.abs() * d.sqrt() <= beta * (1.0 + 1e-12),
                        "{l} √{d} > {beta}"
                    );
                }
            }
        }
    }

    /// `[[ε, 1], [1, ε]]` blocks: pivots `ε` above the floor, which alone would give
    /// `l = 1/ε`; the bound raises them to `1/β²` instead.
    #[test]
    fn a_small_pivot_above_the_floor_is_raised_by_the_bound() {
        let eps = 1e-8;
        let blocks = 50;
        let (mut col_ptr, mut row_idx, mut values) = (vec![0], Vec::new(), Vec::new());
        for k in 0..blocks {
            row_idx.extend([2 * k, 2 * k + 1]);
            values.extend([eps, 1.0]);
            col_ptr.push(row_idx.len());
            row_idx.push(2 * k + 1);
            values.push(eps);
            col_ptr.push(row_idx.len());
        }
        let a = Lower {
            col_ptr,
            row_idx,
            values,
        };
        let beta_squared = gmw_bound(&a.col_ptr, &a.row_idx, &a.values);
        // γ = ε, ξ/√(n² − 1) ≈ 1/100: β² = ξ/√(n²−1)
        assert_relative_eq!(beta_squared, 1.0 / ((100.0f64).powi(2) - 1.0).sqrt());
        let rule = PivotRule {
            floor: 1e-12,
            pivot: 1.0,
            beta_squared,
        };
        let (symbolic, factor, changed) = modified_factor(&a, rule);
        assert!(changed >= blocks, "{changed}");
        let b = rhs(a.n(), 0.0);
        let x = solve(&symbolic, &factor, &b);
        // Each block's first pivot is 1/β², the second ε − β² (below the floor: 1).
        assert!(x.iter().all(|v| v.is_finite() && v.abs() < 10.0), "{x:?}");
    }
}
