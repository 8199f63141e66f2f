//! The sink that energy terms push Hessian entries into.

use crate::model::FIXED_DOF;
use nalgebra::Matrix3;

/// Where pushed entries go.
enum Sink<'a> {
    /// Record the free-DOF `(row, col)` of every kept entry.
    Pattern {
        rows: &'a mut Vec<u32>,
        cols: &'a mut Vec<u32>,
    },
    /// Add each kept entry into `values[slots[k]]`, `k` counting kept entries.
    Values {
        slots: &'a [u32],
        values: &'a mut [f64],
        cursor: usize,
    },
    /// Accumulate a dense symmetric matrix over all DOFs (for derivative checks).
    Dense { n: usize, matrix: &'a mut [f64] },
    /// Accumulate the quadratic form `vᵀHv` over all DOFs, without storing `H`.
    Quadratic { v: &'a [f64], sum: f64 },
}

/// Receives the Hessian entries of energy terms.
///
/// Terms push entries `(row, col, value)` of the full symmetric Hessian in full DOF indices.
/// Only the lower triangle (`row ≥ col`) is kept, and entries touching a fixed DOF are dropped
/// before the solver sees them. The same sink type records the sparsity pattern once
/// ([`HessianTriplets::pattern`]) and then writes values straight into the compressed matrix
/// ([`HessianTriplets::values`]), so the per-iteration path allocates nothing.
pub struct HessianTriplets<'a> {
    full_to_free: &'a [u32],
    sink: Sink<'a>,
    overflow: bool,
}

impl<'a> HessianTriplets<'a> {
    /// A sink that records the pattern of kept entries in free-DOF indices.
    pub fn pattern(
        full_to_free: &'a [u32],
        rows: &'a mut Vec<u32>,
        cols: &'a mut Vec<u32>,
    ) -> Self {
        Self {
            full_to_free,
            sink: Sink::Pattern { rows, cols },
            overflow: false,
        }
    }

    /// A sink that adds the `k`-th kept entry into `values[slots[k]]`.
    pub fn values(full_to_free: &'a [u32], slots: &'a [u32], values: &'a mut [f64]) -> Self {
        Self {
            full_to_free,
            sink: Sink::Values {
                slots,
                values,
                cursor: 0,
            },
            overflow: false,
        }
    }

    /// A sink that accumulates a dense, symmetric `n × n` matrix (row-major) over all DOFs,
    /// fixed ones included. `identity` must map every DOF to itself (use
    /// [`HessianTriplets::identity_map`]).
    pub fn dense(identity: &'a [u32], matrix: &'a mut [f64]) -> Self {
        let n = identity.len();
        assert_eq!(matrix.len(), n * n, "dense sink: matrix must be n × n");
        Self {
            full_to_free: identity,
            sink: Sink::Dense { n, matrix },
            overflow: false,
        }
    }

    /// A sink that accumulates the quadratic form `vᵀHv` of the pushed Hessian over all DOFs,
    /// fixed ones included (`identity` as for [`HessianTriplets::dense`]), read with
    /// [`HessianTriplets::quadratic_form`]. It stores no matrix, so it serves any size.
    ///
    /// ```
    /// use optistep::energy::HessianTriplets;
    /// // H = [[2, 1], [1, 3]] pushed as its lower triangle; v = (1, −1): vᵀHv = 2 − 2 + 3.
    /// let identity = HessianTriplets::identity_map(2);
    /// let v = [1.0, -1.0];
    /// let mut sink = HessianTriplets::quadratic(&identity, &v);
    /// sink.push(0, 0, 2.0);
    /// sink.push(1, 0, 1.0);
    /// sink.push(1, 1, 3.0);
    /// assert_eq!(sink.quadratic_form(), Some(3.0));
    /// ```
    pub fn quadratic(identity: &'a [u32], v: &'a [f64]) -> Self {
        assert_eq!(
            identity.len(),
            v.len(),
            "quadratic sink: v must have n entries"
        );
        Self {
            full_to_free: identity,
            sink: Sink::Quadratic { v, sum: 0.0 },
            overflow: false,
        }
    }

    /// `vᵀHv` accumulated by a [`HessianTriplets::quadratic`] sink; `None` for other sinks.
    pub fn quadratic_form(&self) -> Option<f64> {
        match &self.sink {
            Sink::Quadratic { sum, .. } => Some(*sum),
            _ => None,
        }
    }

    /// The map `k ↦ k` on `n` DOFs, for [`HessianTriplets::dense`].
    pub fn identity_map(n: usize) -> Vec<u32> {
        (0..n as u32).collect()
    }

    /// Adds `value` at `(row, col)` (full DOF indices). Upper-triangle entries are ignored.
    #[inline]
    pub fn push(&mut self, row: usize, col: usize, value: f64) {
        if row < col {
            return;
        }
        let (fr, fc) = (self.full_to_free[row], self.full_to_free[col]);
        if fr == FIXED_DOF || fc == FIXED_DOF {
            return;
        }
        match &mut self.sink {
            Sink::Pattern { rows, cols } => {
                rows.push(fr);
                cols.push(fc);
            }
            Sink::Values {
                slots,
                values,
                cursor,
            } => {
                match slots.get(*cursor) {
                    Some(&s) => values[s as usize] += value,
                    None => self.overflow = true,
                }
                *cursor += 1;
            }
            Sink::Dense { n, matrix } => {
                let (r, c) = (fr as usize, fc as usize);
                matrix[r * *n + c] += value;
                if r != c {
                    matrix[c * *n + r] += value;
                }
            }
            Sink::Quadratic { v, sum } => {
                let (r, c) = (fr as usize, fc as usize);
                // A lower entry stands for itself and its mirror above the diagonal.
                let weight = if r == c { 1.0 } else { 2.0 };
                *sum += weight * value * v[r] * v[c];
            }
        }
    }

    /// Adds the 3×3 block `k` at node rows `a`, node columns `b` (lower part kept).
    #[inline]
    pub fn push_block(&mut self, a: usize, b: usize, k: &Matrix3<f64>) {
        // The solver's path: a block between free nodes goes straight to its slots — nine
        // entries off the diagonal, the six of the lower triangle on it — in the order
        // `push` would take them (column-major: `k.as_slice()`'s).
        if a >= b {
            if let Sink::Values {
                slots,
                values,
                cursor,
            } = &mut self.sink
            {
                let free = |n: usize| self.full_to_free[3 * n..3 * n + 3].iter();
                if free(a).chain(free(b)).all(|&f| f != FIXED_DOF) {
                    const LOWER: [usize; 6] = [0, 1, 2, 4, 5, 8];
                    let entries: &[usize] = if a > b {
                        &[0, 1, 2, 3, 4, 5, 6, 7, 8]
                    } else {
                        &LOWER
                    };
                    if let Some(to) = slots.get(*cursor..*cursor + entries.len()) {
                        let k = k.as_slice();
                        for (s, &e) in to.iter().zip(entries) {
                            values[*s as usize] += k[e];
                        }
                        *cursor += entries.len();
                        return;
                    }
                }
            }
        }
        for j in 0..3 {
            for i in 0..3 {
                self.push(3 * a + i, 3 * b + j, k[(i, j)]);
            }
        }
    }

    /// Adds `k` at block `(a, b)` and `kᵀ` at block `(b, a)` for `a ≠ b`, pushing only the
    /// lower copy.
    #[inline]
    pub fn push_block_pair(&mut self, a: usize, b: usize, k: &Matrix3<f64>) {
        if a > b {
            self.push_block(a, b, k);
        } else {
            self.push_block(b, a, &k.transpose());
        }
    }

    /// Whether more entries were pushed than the recorded pattern holds (the topology changed).
    pub fn mismatched(&self) -> bool {
        match &self.sink {
            Sink::Values { slots, cursor, .. } => self.overflow || *cursor != slots.len(),
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `push_block`'s direct path writes the entries `push` would, in the same slots: a
    /// diagonal block (its lower triangle), an off-diagonal one, and one touching a pinned
    /// DOF (the entry-by-entry path), with an unsymmetric block so that a transposed or
    /// upper entry shows.
    #[test]
    fn a_block_goes_where_its_entries_would() {
        let fixed = FIXED_DOF;
        // nodes 0 and 1 free, node 2's second DOF pinned
        let full_to_free: Vec<u32> = vec![0, 1, 2, 3, 4, 5, 6, fixed, 7];
        let k = Matrix3::new(1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0);
        let blocks = [(0, 0), (1, 0), (1, 1), (2, 0), (2, 2)];
        let (mut rows, mut cols) = (Vec::new(), Vec::new());
        let mut pattern = HessianTriplets::pattern(&full_to_free, &mut rows, &mut cols);
        for &(a, b) in &blocks {
            pattern.push_block(a, b, &k);
        }
        let slots: Vec<u32> = (0..rows.len() as u32).collect();
        let mut by_block = vec![0.0; slots.len()];
        let mut by_entry = vec![0.0; slots.len()];
        let mut sink = HessianTriplets::values(&full_to_free, &slots, &mut by_block);
        for &(a, b) in &blocks {
            sink.push_block(a, b, &k);
        }
        assert!(!sink.mismatched());
        let mut sink = HessianTriplets::values(&full_to_free, &slots, &mut by_entry);
        for &(a, b) in &blocks {
            for j in 0..3 {
                for i in 0..3 {
                    sink.push(3 * a + i, 3 * b + j, k[(i, j)]);
                }
            }
        }
        assert!(!sink.mismatched());
        assert_eq!(by_block, by_entry);
        // the diagonal block keeps k's lower triangle, the off-diagonal all nine
        assert_eq!(&by_block[..6], &[1.0, 4.0, 7.0, 5.0, 8.0, 9.0]);
        assert_eq!(&by_block[6..15], k.as_slice());
    }
}
