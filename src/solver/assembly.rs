//! Assembly of the incremental potential's Hessian over the free DOFs.
//!
//! Connectivity apart from numbers: [`HessianPattern::build`] asks every energy term once for
//! the `(row, col)` sequence it pushes, compresses it into a lower-triangular CSC pattern (with
//! every diagonal entry present) and remembers, for the `k`-th pushed entry, its value slot.
//! Each Newton iteration then only zeroes the values and lets the terms add straight into their
//! slots.

use crate::energy::{Energy, HessianMode, HessianTriplets};

/// The `(row, column)` free-DOF indices of every entry `push` pushes, in push order, and the
/// marks a sum of terms recorded ([`HessianTriplets::mark`]).
fn pushed(
    full_to_free: &[u32],
    push: impl FnOnce(&mut HessianTriplets),
) -> (Vec<u32>, Vec<u32>, Vec<usize>) {
    let (mut rows, mut cols) = (Vec::new(), Vec::new());
    let mut sink = HessianTriplets::pattern(full_to_free, &mut rows, &mut cols);
    push(&mut sink);
    let marks = sink.take_marks();
    (rows, cols, marks)
}

/// A lower-triangular CSC pattern over the free DOFs and the slot of every pushed entry.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct HessianPattern {
    /// order of the matrix (number of free DOFs)
    pub n: usize,
    /// column pointers (length `n + 1`)
    pub col_ptr: Vec<usize>,
    /// row indices, sorted within each column
    pub row_idx: Vec<usize>,
    /// value slot of each entry pushed by the energy terms, in push order
    pub slots: Vec<u32>,
    /// value slot of each diagonal entry
    pub diagonal: Vec<u32>,
    /// entries pushed before each term of a sum began, and in all (empty if the pushes were
    /// not a marked sum): where [`HessianPattern::assemble`] may split the sum in two
    pub marks: Vec<usize>,
    /// threads an assembly may use (1 unless set: the values are the same either way)
    pub threads: usize,
}

impl HessianPattern {
    /// `max_i Hᵢᵢ / wᵢ` over the diagonal of `values` (on this pattern) and the weights `w` —
    /// with `w` the inertia, the scale the solver's shifts and pivots are relative to.
    pub fn max_relative_diagonal(&self, values: &[f64], weights: &[f64]) -> f64 {
        self.diagonal
            .iter()
            .zip(weights)
            .map(|(&s, &w)| values[s as usize] / w)
            .fold(0.0f64, f64::max)
    }

    /// Records the pattern of `energy`'s Hessian at `x` (full positions) on the free DOFs.
    pub fn build(energy: &dyn Energy, x: &[f64], full_to_free: &[u32], n: usize) -> Self {
        Self::build_with(full_to_free, n, |sink| {
            energy.add_hessian(x, HessianMode::Exact, sink)
        })
    }

    /// Records the pattern of whatever `push` pushes into the sink, on the free DOFs.
    pub fn build_with(
        full_to_free: &[u32],
        n: usize,
        push: impl FnOnce(&mut HessianTriplets),
    ) -> Self {
        let (rows, cols, marks) = pushed(full_to_free, push);
        Self::from_entries(&rows, &cols, marks, n)
    }

    /// The pattern of the entries `(rows[k], cols[k])`, pushed in that order.
    fn from_entries(rows: &[u32], cols: &[u32], marks: Vec<usize>, n: usize) -> Self {
        // Sort (col, row) keys of pushed entries plus the diagonal, then deduplicate.
        let mut keys: Vec<u64> = rows
            .iter()
            .zip(cols)
            .map(|(&r, &c)| ((c as u64) << 32) | r as u64)
            .chain((0..n as u64).map(|d| (d << 32) | d))
            .collect();
        keys.sort_unstable();
        keys.dedup();
        let mut col_ptr = vec![0usize; n + 1];
        let mut row_idx = Vec::with_capacity(keys.len());
        for &key in &keys {
            col_ptr[(key >> 32) as usize + 1] += 1;
            row_idx.push((key & 0xffff_ffff) as usize);
        }
        for j in 0..n {
            col_ptr[j + 1] += col_ptr[j];
        }
        let mut pattern = Self {
            n,
            col_ptr,
            row_idx,
            slots: Vec::new(),
            diagonal: Vec::new(),
            marks,
            threads: 1,
        };
        let diagonal: Vec<u32> = (0..n as u32).collect();
        // Every key is in the structure built from them, so neither lookup can fail; an empty
        // slot list would assemble nothing without a word.
        const BUILT: &str = "a pattern holds the entries it was built from";
        pattern.diagonal = pattern.slots_of(&diagonal, &diagonal).expect(BUILT);
        pattern.slots = pattern.slots_of(rows, cols).expect(BUILT);
        pattern
    }

    /// The value slot of every entry `(rows[k], cols[k])`, or `None` if one is not in the
    /// structure.
    fn slots_of(&self, rows: &[u32], cols: &[u32]) -> Option<Vec<u32>> {
        rows.iter()
            .zip(cols)
            .map(|(&r, &c)| {
                let column = self.col_ptr[c as usize]..self.col_ptr[c as usize + 1];
                self.row_idx[column.clone()]
                    .binary_search(&(r as usize))
                    .ok()
                    .map(|k| (column.start + k) as u32)
            })
            .collect()
    }

    /// The pattern of what `energy` pushes at `x` on `n` free DOFs, recorded once:
    /// `previous`'s structure with new slots where every entry falls in it, else a new
    /// structure. The flag says which (`true`: new).
    ///
    /// A term whose push sequence changed without new coupling — a contact pair entering the
    /// barrier's range between nodes that a membrane already couples, as every cloth–sphere
    /// pair does — then keeps the matrix's structure, and with it the elimination order and
    /// the symbolic factorisation: only the slots are found again, by a search per entry.
    pub fn refit(
        previous: Option<&Self>,
        energy: &dyn Energy,
        x: &[f64],
        full_to_free: &[u32],
        n: usize,
    ) -> (Self, bool) {
        let (rows, cols, marks) = pushed(full_to_free, |sink| {
            energy.add_hessian(x, HessianMode::Exact, sink)
        });
        let kept = previous.filter(|p| p.n == n).and_then(|p| {
            p.slots_of(&rows, &cols).map(|slots| Self {
                slots,
                marks: marks.clone(),
                ..p.clone()
            })
        });
        match kept {
            Some(p) => (p, false),
            None => (Self::from_entries(&rows, &cols, marks, n), true),
        }
    }

    /// `out = A v` for the symmetric matrix whose lower triangle `values` holds on this pattern.
    pub fn multiply(&self, values: &[f64], v: &[f64], out: &mut [f64]) {
        out.fill(0.0);
        for col in 0..self.n {
            let vc = v[col];
            let mut acc = 0.0;
            let entries = self.col_ptr[col]..self.col_ptr[col + 1];
            for (&row, &h) in self.row_idx[entries.clone()].iter().zip(&values[entries]) {
                out[row] += h * vc;
                if row != col {
                    acc += h * v[row];
                }
            }
            out[col] += acc;
        }
    }

    /// Number of stored (lower-triangle) entries.
    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }

    /// Writes `∇²E(x)` restricted to the free DOFs plus `diag(inertia)` into `values`.
    /// Returns `false` if the terms pushed a different number of entries than the pattern was
    /// built with (the topology changed), in which case `values` is meaningless.
    pub fn assemble(
        &self,
        energy: &dyn Energy,
        x: &[f64],
        full_to_free: &[u32],
        mode: HessianMode,
        inertia: &[f64],
        values: &mut Vec<f64>,
    ) -> bool {
        self.assemble_with(full_to_free, inertia, values, |sink| {
            energy.add_hessian(x, mode, sink)
        })
    }

    /// Writes what `push` pushes (in the order the pattern was built with) plus
    /// `diag(inertia)` into `values`; `false` on a mismatch.
    pub fn assemble_with(
        &self,
        full_to_free: &[u32],
        inertia: &[f64],
        values: &mut Vec<f64>,
        push: impl FnOnce(&mut HessianTriplets),
    ) -> bool {
        values.clear();
        values.resize(self.nnz(), 0.0);
        let ok = {
            let mut sink = if self.marks.is_empty() {
                HessianTriplets::values(full_to_free, &self.slots, values)
            } else {
                HessianTriplets::values_marked(
                    full_to_free,
                    &self.slots,
                    values,
                    &self.marks,
                    self.threads,
                )
            };
            push(&mut sink);
            !sink.mismatched()
        };
        for (&slot, &w) in self.diagonal.iter().zip(inertia) {
            values[slot as usize] += w;
        }
        ok
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::{EnergySet, Spring, Springs};
    use crate::model::DofMap;

    #[test]
    fn pattern_of_a_chain_with_a_pinned_end() {
        // 0 (fixed) — 1 — 2
        let springs = Springs::new(
            vec![Spring::new(0, 1, 1.0, 1.0), Spring::new(1, 2, 1.0, 1.0)],
            3,
        )
        .unwrap();
        let map = DofMap::new(&[true, false, false]);
        let x = [0.0, 0.0, 0.0, 1.0, 0.1, 0.0, 2.0, 0.0, 0.3];
        let p = HessianPattern::build(&springs, &x, &map.full_to_free, 6);
        // two full 3×3 lower-triangle diagonal blocks (6 each) and one full off-diagonal (9)
        assert_eq!(p.nnz(), 6 + 6 + 9);
        let mut values = Vec::new();
        assert!(p.assemble(
            &springs,
            &x,
            &map.full_to_free,
            HessianMode::Exact,
            &[0.0; 6],
            &mut values
        ));
        // The diagonal of node 1 gets both springs' blocks.
        let d0 = values[p.diagonal[0] as usize];
        let k1 = Springs::block(
            &springs.springs()[0],
            &nalgebra::Vector3::new(-1.0, -0.1, 0.0),
            HessianMode::Exact,
        );
        let k2 = Springs::block(
            &springs.springs()[1],
            &nalgebra::Vector3::new(-1.0, 0.1, -0.3),
            HessianMode::Exact,
        );
        approx::assert_relative_eq!(d0, k1[(0, 0)] + k2[(0, 0)], epsilon = 1e-14);
    }

    /// A new push sequence that couples nothing new keeps the structure and finds its slots:
    /// the values assembled through them equal a fresh build's, entry for entry. One that
    /// couples two DOFs the structure does not gets a new structure, a fresh build's (red if
    /// `refit` accepted an entry outside the structure, or found a wrong slot).
    #[test]
    fn a_reordered_push_keeps_the_structure_and_a_new_coupling_does_not() {
        let x = [0.0, 0.0, 0.0, 1.0, 0.1, 0.0, 2.0, 0.0, 0.3, 2.5, 0.7, 0.1];
        let map = DofMap::new(&[false; 4]);
        let chain = |pairs: &[(usize, usize)]| {
            Springs::new(
                pairs
                    .iter()
                    .map(|&(a, b)| Spring::new(a, b, 1.0 + a as f64, 1.5))
                    .collect(),
                4,
            )
            .unwrap()
        };
        let built =
            HessianPattern::build(&chain(&[(0, 1), (1, 2), (2, 3)]), &x, &map.full_to_free, 12);
        // The same springs pushed in another order, and one spring fewer: no new coupling.
        for pairs in [&[(2, 3), (0, 1), (1, 2)][..], &[(1, 2), (0, 1)][..]] {
            let springs = chain(pairs);
            let mut values = Vec::new();
            let (reslotted, new) =
                HessianPattern::refit(Some(&built), &springs, &x, &map.full_to_free, 12);
            assert!(!new);
            assert_eq!(
                (&reslotted.col_ptr, &reslotted.row_idx),
                (&built.col_ptr, &built.row_idx)
            );
            assert!(reslotted.assemble(
                &springs,
                &x,
                &map.full_to_free,
                HessianMode::Exact,
                &[1.0; 12],
                &mut values
            ));
            // A fresh build of these springs on their own (smaller) structure, compared entry
            // by entry at each of its (row, column) positions.
            let fresh = HessianPattern::build(&springs, &x, &map.full_to_free, 12);
            let mut expected = Vec::new();
            assert!(fresh.assemble(
                &springs,
                &x,
                &map.full_to_free,
                HessianMode::Exact,
                &[1.0; 12],
                &mut expected
            ));
            for c in 0..12 {
                let entries = built.col_ptr[c]..built.col_ptr[c + 1];
                for (&r, &value) in built.row_idx[entries.clone()].iter().zip(&values[entries]) {
                    let column = fresh.col_ptr[c]..fresh.col_ptr[c + 1];
                    let want = fresh.row_idx[column.clone()]
                        .binary_search(&r)
                        .map_or(0.0, |j| expected[column.start + j]);
                    approx::assert_relative_eq!(value, want, epsilon = 1e-14);
                }
            }
        }
        // 0–3 are not coupled by the chain: a new structure, the one a fresh build gives.
        let coupled = chain(&[(0, 1), (0, 3)]);
        let (refitted, new) =
            HessianPattern::refit(Some(&built), &coupled, &x, &map.full_to_free, 12);
        assert!(new);
        assert_eq!(
            refitted,
            HessianPattern::build(&coupled, &x, &map.full_to_free, 12)
        );
    }

    /// A ring of `nodes` nodes with springs to the next and the one after (`2 × nodes`
    /// springs, 21 entries each), as two terms of a sum split after `first` springs; `extra`
    /// adds one spring (0–5, a coupling not yet in the ring) to the second term.
    fn two_terms(nodes: usize, first: usize, extra: bool) -> EnergySet {
        let mut springs: Vec<Spring> = (0..nodes)
            .flat_map(|i| [(i, (i + 1) % nodes), (i, (i + 2) % nodes)])
            .enumerate()
            .map(|(k, (a, b))| Spring::new(a, b, 10.0 + (k % 7) as f64, 0.9))
            .collect();
        if extra {
            springs.push(Spring::new(0, 5, 3.0, 1.0));
        }
        let (a, b) = springs.split_at(first);
        let mut set = EnergySet::new();
        set.push(Springs::new(a.to_vec(), nodes).unwrap());
        set.push(Springs::new(b.to_vec(), nodes).unwrap());
        set
    }

    fn assemble(
        pattern: &HessianPattern,
        energy: &dyn Energy,
        x: &[f64],
        map: &DofMap,
    ) -> Option<Vec<f64>> {
        let mut values = Vec::new();
        let inertia = vec![1.0; pattern.n];
        pattern
            .assemble(
                energy,
                x,
                &map.full_to_free,
                HessianMode::Exact,
                &inertia,
                &mut values,
            )
            .then_some(values)
    }

    /// The sum assembled in two halves (at once on two threads, or one after the other)
    /// equals the terms' sum pushed one entry after another (the marks ignored) to rounding,
    /// and the two thread counts agree to the bit; a half that pushes other than its share of
    /// the recorded entries is a mismatch. Red if the second half's buffer is not added in, if
    /// it starts at the wrong mark, or if the join ignores the second half's count (the first
    /// half's is the sink's own check).
    #[test]
    fn a_sum_assembled_in_two_halves_is_the_sum() {
        let nodes = 600;
        let set = two_terms(nodes, 500, false);
        let map = DofMap::new(&vec![false; nodes]);
        let x: Vec<f64> = (0..3 * nodes)
            .map(|k| (k as f64 * 0.37).sin() + (k / 3) as f64)
            .collect();
        let mut pattern = HessianPattern::build(&set, &x, &map.full_to_free, 3 * nodes);
        assert_eq!(pattern.marks, vec![0, 500 * 21, 2 * nodes * 21]);
        assert!(pattern.slots.len() >= 20_000, "large enough to split");
        let plain = HessianPattern {
            marks: Vec::new(),
            ..pattern.clone()
        };
        let reference = assemble(&plain, &set, &x, &map).unwrap();
        let mut by_threads = Vec::new();
        for threads in [1, 2] {
            pattern.threads = threads;
            let values = assemble(&pattern, &set, &x, &map).unwrap();
            for (v, r) in values.iter().zip(&reference) {
                approx::assert_relative_eq!(*v, *r, epsilon = 1e-12, max_relative = 1e-14);
            }
            by_threads.push(values);
        }
        assert_eq!(by_threads[0], by_threads[1]);
        // One spring moved from the second term to the first: the same entries in all, but
        // the first half runs past its mark.
        assert!(assemble(&pattern, &two_terms(nodes, 501, false), &x, &map).is_none());
        assert!(assemble(&pattern, &two_terms(nodes, 499, false), &x, &map).is_none());
        // One spring more in the second term.
        assert!(assemble(&pattern, &two_terms(nodes, 500, true), &x, &map).is_none());
    }
}
