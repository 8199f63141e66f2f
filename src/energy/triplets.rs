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
    /// [`Sink::Values`] whose pattern also recorded where each term of a sum began
    /// ([`HessianTriplets::mark`]), so that a sum of terms may assemble in two parts at once.
    Marked {
        slots: &'a [u32],
        values: &'a mut [f64],
        marks: &'a [usize],
        threads: usize,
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
    /// the number of entries recorded at each [`HessianTriplets::mark`] (pattern sinks)
    marks: Vec<usize>,
}

/// A sum's terms split in two at a recorded mark ([`HessianTriplets::split`]): the first
/// `terms` go to the sink itself, the rest to [`Halves::second`], which adds into its own
/// buffer from the slot cursor at the mark on.
pub(crate) struct Halves<'a> {
    /// how many of the sum's terms the first half takes
    pub terms: usize,
    /// whether the halves should run at once (the sink was given two threads or more)
    pub parallel: bool,
    /// the sink of the remaining terms
    pub second: HessianTriplets<'a>,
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
            marks: Vec::new(),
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
            marks: Vec::new(),
        }
    }

    /// [`HessianTriplets::values`] on a pattern that recorded where each term of a sum began
    /// (`marks`, from [`HessianTriplets::take_marks`]): a sum large enough assembles its terms
    /// in two parts, at once when `threads ≥ 2` — the same values for every thread count.
    pub(crate) fn values_marked(
        full_to_free: &'a [u32],
        slots: &'a [u32],
        values: &'a mut [f64],
        marks: &'a [usize],
        threads: usize,
    ) -> Self {
        Self {
            full_to_free,
            sink: Sink::Marked {
                slots,
                values,
                marks,
                threads,
            },
            overflow: false,
            marks: Vec::new(),
        }
    }

    /// Records, in a pattern sink, how many entries have been pushed so far: a sum of terms
    /// marks the start of each term and the end of the last (other sinks ignore it).
    pub(crate) fn mark(&mut self) {
        if let Sink::Pattern { rows, .. } = &self.sink {
            self.marks.push(rows.len());
        }
    }

    /// The counts [`HessianTriplets::mark`] recorded, in order.
    pub(crate) fn take_marks(&mut self) -> Vec<usize> {
        std::mem::take(&mut self.marks)
    }

    /// Splits a marked sink's sum of `terms` terms in two at the mark that best halves its
    /// entries, the second half adding into `buffer` (zeroed, the values' length); the sink
    /// becomes a plain one for the first half, its slots ending at that mark (so that its own
    /// [`HessianTriplets::mismatched`] checks the first half's count). `None` — and the sink a plain one — where the
    /// marks are not those of `terms` terms or the sum is too small to be worth two parts.
    pub(crate) fn split<'b>(&mut self, terms: usize, buffer: &'b mut Vec<f64>) -> Option<Halves<'b>>
    where
        'a: 'b,
    {
        /// Sums with fewer entries assemble in one part: not tuned, but a thread's start (tens
        /// of µs) and the buffer's two passes should stay small beside the assembly's.
        const SPLIT_MIN_ENTRIES: usize = 20_000;
        let sink = self.take_sink();
        let Sink::Marked {
            slots,
            values,
            marks,
            threads,
        } = sink
        else {
            self.sink = sink;
            return None;
        };
        let halves = (marks.len() == terms + 1
            && terms >= 2
            && marks[0] == 0
            && marks[terms] == slots.len()
            && slots.len() >= SPLIT_MIN_ENTRIES)
            .then(|| {
                let total = slots.len();
                (1..terms)
                    .min_by_key(|&k| marks[k].abs_diff(total - marks[k]))
                    .unwrap_or(1)
            })
            .map(|at| {
                buffer.clear();
                buffer.resize(values.len(), 0.0);
                Halves {
                    terms: at,
                    parallel: threads >= 2,
                    second: HessianTriplets {
                        full_to_free: self.full_to_free,
                        sink: Sink::Values {
                            slots,
                            values: buffer,
                            cursor: marks[at],
                        },
                        overflow: false,
                        marks: Vec::new(),
                    },
                }
            });
        let end = halves.as_ref().map_or(slots.len(), |h| marks[h.terms]);
        self.sink = Sink::Values {
            slots: &slots[..end],
            values,
            cursor: 0,
        };
        halves
    }

    /// Adds the second half's values (`buffer`) in after both halves are done; `second_ok`:
    /// the second half's sink was not [`HessianTriplets::mismatched`]. The sink itself still
    /// checks the first half (its slots end at the mark), so it reports a mismatch if either
    /// half pushed other than its share of the recorded sequence.
    pub(crate) fn join(&mut self, second_ok: bool, buffer: &[f64]) {
        if let Sink::Values { values, .. } = &mut self.sink {
            for (v, &b) in values.iter_mut().zip(buffer) {
                *v += b;
            }
        }
        self.overflow |= !second_ok;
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
            marks: Vec::new(),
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
            marks: Vec::new(),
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
            Sink::Marked { .. } => {
                self.unmark();
                self.push(row, col, value);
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

    /// The sink, moved out for a caller that puts one back (an empty placeholder meanwhile).
    fn take_sink(&mut self) -> Sink<'a> {
        std::mem::replace(&mut self.sink, Sink::Quadratic { v: &[], sum: 0.0 })
    }

    /// A marked sink pushed into directly (not through a split sum) is a plain values sink.
    fn unmark(&mut self) {
        self.sink = match self.take_sink() {
            Sink::Marked { slots, values, .. } => Sink::Values {
                slots,
                values,
                cursor: 0,
            },
            other => other,
        };
    }

    /// Whether more entries were pushed than the recorded pattern holds (the topology changed).
    pub fn mismatched(&self) -> bool {
        match &self.sink {
            Sink::Values { slots, cursor, .. } => self.overflow || *cursor != slots.len(),
            Sink::Marked { slots, .. } => !slots.is_empty(),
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
