//! Our own numeric supernodal factorisation on faer's symbolic analysis, sequential or split
//! over the elimination tree between two threads.
//!
//! A supernode `s` owns a column-major panel of `w + m` rows and `w` columns (faer's
//! supernodal layout): its top `w × w` block and the `m` rows `R` below it. Eliminating it
//! factorises the panel and pushes its Schur update `L_R L_Rᵀ` (or `L_R D L_Rᵀ`) to the
//! ancestors that own `R`'s columns, so a supernode is final once every descendant has been
//! eliminated (right-looking between supernodes, blocked within a panel).
//!
//! **Two eliminations share that loop** ([`Elimination`]): Cholesky `A = L Lᵀ`, stored as
//! faer's `L Lᵀ` (so faer's `LltRef` solves with it) and stopping at the first pivot that is
//! not positive, exactly where faer's own factorisation would; and the modified `L D Lᵀ` of
//! `modified_ldlt` (Gill, Murray and Wright's rule), stored as faer's `L D Lᵀ`.
//!
//! **The split.** Disjoint subtrees of the supernodal elimination tree touch disjoint panels
//! and meet only in their common ancestors. [`Split`] chooses subtrees whose estimated work
//! (`w (w + m)²` per supernode) falls into two nearly equal halves — repeatedly replacing the
//! largest subtree by its children, its root moved to the *top*, and keeping the choice whose
//! `top + max(half)` is least — and the two halves are eliminated at once, one on a second
//! thread whose updates of top panels go to a scratch copy; the scratch is added in, and the
//! top is eliminated after, in order. The solves split the same way (forward: the halves, then
//! the top; backward: the top, then the halves). On one thread, or for a factor too small to
//! pay for a thread, the same three parts run one after the other in the same arithmetic, so
//! the factor and every solve are the same to the bit whatever the thread count; against a
//! plain supernode-by-supernode order only the summation order of the top entries differs.
//!
//! Measured 2026-12-23 (`optistep export-hessian --time`, the benchmark cloth's Hessian at
//! N = 81, 2.06M entries, median of 10): faer's `L Lᵀ` 26.7 ms, this one 21.4 ms on one
//! thread and 13.8 on two (15–21 in other runs: the machine's second core is shared), its
//! solve 3.1 and 1.5 ms against faer's 3.4; the split's top takes ~1.5 ms of it.
//!
//! **The kernels** (since 2026-12-23): within a panel and in the forward solve four columns
//! are subtracted in one pass ([`subtract_columns`]), the Schur update goes to its ancestor
//! by contiguous runs of rows, the backward solve's products with the rows below a panel run
//! four columns at a time in sixteen independent sums, each half of a split loads its own
//! panels from `A` (instead of one thread zeroing the whole factor first), and the loops are
//! compiled for AVX2 where the CPU has it (no FMA: the same arithmetic as the portable
//! build). Measured in one process, old and new kernels alternated call by call
//! (`export-hessian` at N = 81, medians of 20): the factorisation 0.75–0.96× the time on
//! two threads and 0.95–0.98× on one, the solve 0.90–1.0×; `optistep bench` at N = 81 in
//! four alternated rounds 0.89–0.92× the time per iteration.

use super::modified_ldlt::{modified_panel, PivotRule};
use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::reborrow::{Reborrow, ReborrowMut};
use faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky;
use faer::sparse::linalg::cholesky::{SymbolicCholesky, SymbolicCholeskyRaw};
use faer::{Accum, MatMut, MatRef, Par};
use std::borrow::Cow;
use std::sync::atomic::{AtomicBool, Ordering};

/// Columns eliminated one by one before the rest of a panel is updated by a product.
pub(crate) const BLOCK: usize = 32;

/// The factor size (stored entries) from which the two halves of a split run on two
/// threads: below it a thread costs more than it saves (measured 2026-12-23 with `optistep
/// export-hessian --time`: the benchmark cloth's factor at N = 32, 2.2e5 entries, took 1.6 ms
/// on two threads against 1.4 on one; at N = 40, 3.9e5, 2.9 against 5.2).
pub(crate) const PARALLEL_MIN_ENTRIES: usize = 300_000;

/// Which factorisation a panel's elimination computes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Elimination {
    /// `A = L Lᵀ`; fails at the first pivot that is not positive
    Cholesky,
    /// `L D Lᵀ = A + E` under Gill, Murray and Wright's rule (`modified_ldlt`)
    Modified(PivotRule),
}

/// Why a factorisation stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Breakdown {
    /// a Cholesky pivot was not positive: `A` is not (numerically) positive definite
    NotPositive,
    /// a non-finite pivot or column: the input held a non-finite value
    NonFinite,
}

/// Scratch of one thread's eliminations.
#[derive(Debug, Default)]
struct Workspace {
    /// `L_R D` of the supernode being pushed (the modified elimination)
    scaled: Vec<f64>,
    /// `L_R L_Rᵀ` or `L_R D L_Rᵀ` of the supernode being pushed
    update: Vec<f64>,
    /// a target supernode's local row of each row of `R`
    local: Vec<usize>,
    /// where the contiguous runs of `local` start (and, last, where they end)
    runs: Vec<usize>,
    /// `L D` of a panel's eliminated block (the modified elimination)
    block: Vec<f64>,
}

/// Two sets of disjoint subtrees of the supernodal tree, and the supernodes above them. A tree
/// not worth splitting is one half: every supernode in the first, the second and the top
/// empty.
#[derive(Debug, Default)]
struct Split {
    /// every supernode of each half's subtrees, in increasing order
    halves: [Vec<usize>; 2],
    /// the supernodes in no chosen subtree, in increasing order (descendants first)
    top: Vec<usize>,
    /// where each top supernode's panel starts in the second half's scratch (`usize::MAX`:
    /// not a top supernode)
    top_offset: Vec<usize>,
    /// the scratch's length
    top_len: usize,
}

/// A raw pointer handed to the second thread. Sound because the two halves write disjoint
/// panels (their own subtrees'), the second half writes top panels only into its scratch,
/// and nothing reads a top panel until both halves are done.
#[derive(Clone, Copy)]
struct Shared(*mut f64);
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}
impl Shared {
    fn get(self) -> *mut f64 {
        self.0
    }
}

/// Where a thread's updates of top panels go.
#[derive(Clone, Copy)]
enum Sink<'a> {
    /// into the factor itself
    Direct,
    /// into the scratch, at `top_offset`
    Scratch(Shared, &'a [usize]),
}

/// The scatter map, the split and the scratch of factorisations on one symbolic analysis.
#[derive(Debug)]
pub(crate) struct Supernodal {
    /// for every stored entry of `A`'s lower triangle, its place in the factor's values
    /// (`usize::MAX`: an upper entry, ignored)
    scatter: Vec<usize>,
    /// the supernode of every (permuted) column
    supernode_of: Vec<usize>,
    /// the split of the tree in two halves and a top
    split: Split,
    /// the second half's updates of top panels
    top_scratch: Vec<f64>,
    /// `scatter` by the part of the split that loads it (`split_scatter`)
    part_scatter: [Vec<(usize, usize)>; 2],
    work: [Workspace; 2],
    /// the permuted right-hand side of a solve, and the second half's updates of its top rows
    permuted: Vec<f64>,
    second: Vec<f64>,
    /// the factor size from which the halves run on two threads ([`PARALLEL_MIN_ENTRIES`])
    parallel_min_entries: usize,
}

impl Default for Supernodal {
    fn default() -> Self {
        Supernodal {
            scatter: Vec::new(),
            supernode_of: Vec::new(),
            split: Split::default(),
            top_scratch: Vec::new(),
            part_scatter: Default::default(),
            work: Default::default(),
            permuted: Vec::new(),
            second: Vec::new(),
            parallel_min_entries: PARALLEL_MIN_ENTRIES,
        }
    }
}

impl Supernodal {
    /// Factorises the lower triangle `(col_ptr, row_idx, values)` of `A` into `factor`
    /// (faer's supernodal layout of `symbolic`) by `elimination`. Where the tree splits, the
    /// two halves run on two threads when `threads ≥ 2` and the factor is large enough to
    /// pay for a thread ([`PARALLEL_MIN_ENTRIES`]), and one after the other otherwise — in
    /// the same arithmetic either way, so the factor does not depend on `threads`. Returns
    /// how many pivots the modified elimination changed (0 for Cholesky). Panics if
    /// `symbolic` is not supernodal.
    pub(crate) fn factorize(
        &mut self,
        symbolic: &SymbolicCholesky<usize>,
        factor: &mut [f64],
        (col_ptr, row_idx, values): (&[usize], &[usize], &[f64]),
        elimination: Elimination,
        threads: usize,
    ) -> Result<usize, Breakdown> {
        let SymbolicCholeskyRaw::Supernodal(sn) = symbolic.raw() else {
            panic!("the supernodal factorisation needs a supernodal analysis");
        };
        self.analyse(sn);
        if self.scatter.len() != values.len() {
            self.build_scatter(symbolic, col_ptr, row_idx);
            self.split_scatter(sn);
        }
        let parallel = self.parallel(threads, factor.len());
        let failed = AtomicBool::new(false);
        let supernode_of = &self.supernode_of;
        let [w0, w1] = &mut self.work;
        let split = &self.split;
        assert_eq!(factor.len(), sn.col_ptr_for_val()[sn.n_supernodes()]);
        let top_scratch = &mut self.top_scratch;
        let [own_first, own_second] = &self.part_scatter;
        let base = Shared(factor.as_mut_ptr());
        let (first, second) = both(
            parallel,
            // SAFETY (both halves): see `Shared` — each half's own panels; the first half
            // writes the top panels, the second their scratch copy. Each half first sets its
            // panels to its entries of `A` (the first half the top's too).
            || unsafe {
                load_panels(sn, base, [&split.top, &split.halves[0]], own_first, values);
                eliminate_all(
                    sn,
                    &split.halves[0],
                    base,
                    Sink::Direct,
                    w0,
                    supernode_of,
                    elimination,
                    &failed,
                )
            },
            || unsafe {
                load_panels(sn, base, [&[], &split.halves[1]], own_second, values);
                top_scratch.clear();
                top_scratch.resize(split.top_len, 0.0);
                let scratch = Shared(top_scratch.as_mut_ptr());
                eliminate_all(
                    sn,
                    &split.halves[1],
                    base,
                    Sink::Scratch(scratch, &split.top_offset),
                    w1,
                    supernode_of,
                    elimination,
                    &failed,
                )
            },
        );
        let changed = first? + second?;
        let val_ptr = sn.col_ptr_for_val();
        for &t in &split.top {
            let len = val_ptr[t + 1] - val_ptr[t];
            let from = &self.top_scratch[split.top_offset[t]..][..len];
            for (v, &u) in factor[val_ptr[t]..][..len].iter_mut().zip(from) {
                *v += u;
            }
        }
        let base = Shared(factor.as_mut_ptr());
        // SAFETY: one thread, the whole factor.
        let top = unsafe {
            eliminate_all(
                sn,
                &split.top,
                base,
                Sink::Direct,
                w0,
                supernode_of,
                elimination,
                &failed,
            )
        };
        Ok(changed + top?)
    }

    /// Solves `A x = b` in place (`rhs` holds `b`, then `x`) with the `L Lᵀ` factor `factor`
    /// of [`Supernodal::factorize`]: forward `L y = P b` by supernodes in order, each pushing
    /// `L_R y_s` to its ancestors' rows, then backward `Lᵀ z = y` in reverse, each gathering
    /// its ancestors' `z_R`, and `x = Pᵀ z`. With a split, the forward pass runs the two
    /// halves (the second half's pushes into top rows go to a scratch vector, added in before
    /// the top is solved), and the backward pass solves the top first, then the halves (which
    /// only read the top's rows and write their own) — on two threads as
    /// [`Supernodal::factorize`] decides, in the same arithmetic either way.
    pub(crate) fn solve_in_place(
        &mut self,
        symbolic: &SymbolicCholesky<usize>,
        factor: &[f64],
        rhs: &mut [f64],
        threads: usize,
    ) {
        let SymbolicCholeskyRaw::Supernodal(sn) = symbolic.raw() else {
            panic!("the supernodal solve needs a supernodal analysis");
        };
        self.analyse(sn);
        let n = rhs.len();
        let fwd = permutation(symbolic, false);
        let fwd = &fwd[..];
        self.permuted.clear();
        self.permuted.extend(fwd.iter().map(|&i| rhs[i]));
        let y = Shared(self.permuted.as_mut_ptr());
        let parallel = self.parallel(threads, factor.len());
        let supernode_of = &self.supernode_of;
        let [w0, w1] = &mut self.work;
        let split = &self.split;
        self.second.clear();
        self.second.resize(n, 0.0);
        let second = Shared(self.second.as_mut_ptr());
        let into_second = Some((second, &split.top_offset[..], &supernode_of[..]));
        both(
            parallel,
            // SAFETY: the first half's rows and the top rows.
            || unsafe {
                for &s in &split.halves[0] {
                    forward(sn, s, factor, y, None, &mut w0.update);
                }
            },
            // SAFETY: the second half's rows; its pushes into top rows go to `second`.
            || unsafe {
                for &s in &split.halves[1] {
                    forward(sn, s, factor, y, into_second, &mut w1.update);
                }
            },
        );
        if !split.top.is_empty() {
            for (v, &u) in self.permuted.iter_mut().zip(&self.second) {
                *v += u;
            }
        }
        for &s in &split.top {
            // SAFETY: one thread.
            unsafe { forward(sn, s, factor, y, None, &mut w0.update) };
        }
        for &s in split.top.iter().rev() {
            // SAFETY: one thread.
            unsafe { backward(sn, s, factor, y, &mut w0.update) };
        }
        both(
            parallel,
            // SAFETY (both halves): each reads its ancestors' final rows and writes
            // its own.
            || unsafe {
                for &s in split.halves[0].iter().rev() {
                    backward(sn, s, factor, y, &mut w0.update);
                }
            },
            || unsafe {
                for &s in split.halves[1].iter().rev() {
                    backward(sn, s, factor, y, &mut w1.update);
                }
            },
        );
        for (&i, &v) in fwd.iter().zip(&self.permuted) {
            rhs[i] = v;
        }
    }

    /// The supernode of every column and the split, from the symbolic analysis alone: once,
    /// before the first factorisation or solve (a solve may come first, with a factor of
    /// faer's; a `Supernodal` serves one analysis).
    fn analyse(&mut self, sn: &SymbolicSupernodalCholesky<usize>) {
        let n = sn.supernode_end().last().copied().unwrap_or(0);
        if self.supernode_of.len() == n {
            return;
        }
        let (begin, end) = (sn.supernode_begin(), sn.supernode_end());
        self.supernode_of.clear();
        self.supernode_of.resize(n, 0);
        for s in 0..sn.n_supernodes() {
            self.supernode_of[begin[s]..end[s]].fill(s);
        }
        self.split = Split::choose(sn, &self.supernode_of);
    }

    /// Whether the two halves run at once: two threads allowed, a second half, and a factor
    /// large enough to pay for a thread.
    fn parallel(&self, threads: usize, factor_len: usize) -> bool {
        threads >= 2 && !self.split.halves[1].is_empty() && factor_len >= self.parallel_min_entries
    }

    /// The entries of `A` in each part of the split, as `(index in values, factor position)`
    /// in the order of `values`: the first half's and the top's, and the second half's.
    fn split_scatter(&mut self, sn: &SymbolicSupernodalCholesky<usize>) {
        for part in &mut self.part_scatter {
            part.clear();
        }
        let val_ptr = sn.col_ptr_for_val();
        let mut second = vec![false; sn.n_supernodes()];
        for &s in &self.split.halves[1] {
            second[s] = true;
        }
        for (k, &at) in self.scatter.iter().enumerate() {
            if at != usize::MAX {
                let s = val_ptr.partition_point(|&p| p <= at) - 1;
                self.part_scatter[usize::from(second[s])].push((k, at));
            }
        }
    }

    /// The factor position of every stored entry of the pattern (after faer's permutation).
    fn build_scatter(
        &mut self,
        symbolic: &SymbolicCholesky<usize>,
        col_ptr: &[usize],
        row_idx: &[usize],
    ) {
        let SymbolicCholeskyRaw::Supernodal(sn) = symbolic.raw() else {
            unreachable!("checked by factorize");
        };
        let n = symbolic.nrows();
        let inverse = permutation(symbolic, true);
        let begin = sn.supernode_begin();
        let end = sn.supernode_end();
        self.scatter.clear();
        for col in 0..n {
            for &row in &row_idx[col_ptr[col]..col_ptr[col + 1]] {
                if row < col {
                    self.scatter.push(usize::MAX);
                    continue;
                }
                let (i, j) = (inverse[row], inverse[col]);
                let (lo, hi) = (i.max(j), i.min(j));
                let t = self.supernode_of[hi];
                let w = end[t] - begin[t];
                let pattern = sn.supernode(t).pattern();
                let local_row = if lo < end[t] {
                    lo - begin[t]
                } else {
                    w + pattern
                        .binary_search(&lo)
                        .expect("an entry of A outside its analysed pattern")
                };
                let at = sn.col_ptr_for_val()[t] + (hi - begin[t]) * (w + pattern.len());
                self.scatter.push(at + local_row);
            }
        }
    }
}

/// The analysis's fill-reducing permutation (`inverse`: original index → eliminated position;
/// else position → original index), the identity where there is none.
fn permutation(symbolic: &SymbolicCholesky<usize>, inverse: bool) -> Cow<'_, [usize]> {
    match symbolic.perm() {
        Some(p) => {
            let (forward, backward) = p.arrays();
            Cow::Borrowed(if inverse { backward } else { forward })
        }
        None => Cow::Owned((0..symbolic.nrows()).collect()),
    }
}

/// A split considered by [`Split::choose`].
struct Candidate {
    /// `top + max(half)`, in estimated work
    estimate: f64,
    /// the subtrees' roots
    pool: Vec<usize>,
    /// the supernodes above them
    top: Vec<usize>,
    /// the half of each root in `pool`
    side: Vec<usize>,
}

impl Split {
    /// The split whose estimated time `top + max(half)` is least, or the whole tree as one
    /// half if that is above 80 % of the sequential estimate (a tree without two large
    /// independent subtrees).
    fn choose(sn: &SymbolicSupernodalCholesky<usize>, supernode_of: &[usize]) -> Split {
        let n_s = sn.n_supernodes();
        let begin = sn.supernode_begin();
        let end = sn.supernode_end();
        let mut cost = vec![0.0; n_s];
        let mut subtree = vec![0.0; n_s];
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); n_s];
        let mut roots = Vec::new();
        for s in 0..n_s {
            let w = (end[s] - begin[s]) as f64;
            let pattern = sn.supernode(s).pattern();
            let rows = w + pattern.len() as f64;
            cost[s] = w * rows * rows;
            subtree[s] += cost[s];
            match pattern.first() {
                Some(&row) => {
                    let parent = supernode_of[row];
                    debug_assert!(parent > s, "a supernode's parent comes after it");
                    subtree[parent] += subtree[s];
                    children[parent].push(s);
                }
                None => roots.push(s),
            }
        }
        let total: f64 = roots.iter().map(|&r| subtree[r]).sum();
        let mut pool = roots;
        let mut top = Vec::new();
        let mut top_cost = 0.0;
        let mut best: Option<Candidate> = None;
        for _ in 0..1024 {
            pool.sort_by(|&a, &b| subtree[b].total_cmp(&subtree[a]));
            let mut halves = [0.0f64; 2];
            let mut side = Vec::with_capacity(pool.len());
            for &r in &pool {
                let h = usize::from(halves[1] < halves[0]);
                halves[h] += subtree[r];
                side.push(h);
            }
            let estimate = top_cost + halves[0].max(halves[1]);
            if best.as_ref().map_or(true, |b| estimate < b.estimate) {
                best = Some(Candidate {
                    estimate,
                    pool: pool.clone(),
                    top: top.clone(),
                    side,
                });
            }
            let Some(&largest) = pool.first() else { break };
            if children[largest].is_empty() {
                break;
            }
            pool.remove(0);
            top.push(largest);
            top_cost += cost[largest];
            pool.extend_from_slice(&children[largest]);
            if best.as_ref().is_some_and(|b| top_cost >= b.estimate) {
                break;
            }
        }
        let Candidate {
            pool,
            mut top,
            side,
            ..
        } = match best {
            Some(best) if best.estimate <= 0.8 * total => best,
            _ => {
                return Split {
                    halves: [(0..n_s).collect(), Vec::new()],
                    top_offset: vec![usize::MAX; n_s],
                    ..Split::default()
                }
            }
        };
        let mut halves = [Vec::new(), Vec::new()];
        let mut stack = Vec::new();
        for (&r, &h) in pool.iter().zip(&side) {
            stack.push(r);
            while let Some(s) = stack.pop() {
                halves[h].push(s);
                stack.extend_from_slice(&children[s]);
            }
        }
        for half in &mut halves {
            half.sort_unstable();
        }
        top.sort_unstable();
        let val_ptr = sn.col_ptr_for_val();
        let mut top_offset = vec![usize::MAX; n_s];
        let mut top_len = 0;
        for &t in &top {
            top_offset[t] = top_len;
            top_len += val_ptr[t + 1] - val_ptr[t];
        }
        Split {
            halves,
            top,
            top_offset,
            top_len,
        }
    }
}

/// Defines `unsafe fn $name` calling `$body` (an `#[inline(always)]` function of the same
/// arguments), compiled for AVX2 where the CPU has it: 256-bit loads and arithmetic, no FMA,
/// so the results are the portable build's to the bit.
macro_rules! with_avx2 {
    (
        $(#[$meta:meta])*
        unsafe fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? => $body:ident
    ) => {
        $(#[$meta])*
        #[allow(clippy::too_many_arguments)]
        unsafe fn $name($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                /// # Safety
                ///
                /// The CPU has AVX2, and the caller's contract.
                #[target_feature(enable = "avx2")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn avx2($($arg: $ty),*) $(-> $ret)? {
                    // SAFETY: the caller's contract.
                    unsafe { $body($($arg),*) }
                }
                // SAFETY: the CPU has AVX2; the caller's contract.
                return unsafe { avx2($($arg),*) };
            }
            // SAFETY: the caller's contract.
            unsafe { $body($($arg),*) }
        }
    };
}

/// Sets the panels of the supernodes of `lists` to zero and adds in `entries` of `values`
/// (`(index in values, factor position)`, every position in those panels).
///
/// # Safety
///
/// `base` points at the whole factor, and no other thread touches these panels meanwhile.
unsafe fn load_panels(
    sn: &SymbolicSupernodalCholesky<usize>,
    base: Shared,
    lists: [&[usize]; 2],
    entries: &[(usize, usize)],
    values: &[f64],
) {
    let val_ptr = sn.col_ptr_for_val();
    for list in lists {
        // consecutive supernodes' panels are one range of the factor
        let mut i = 0;
        while i < list.len() {
            let mut j = i + 1;
            while j < list.len() && list[j] == list[j - 1] + 1 {
                j += 1;
            }
            let (from, to) = (val_ptr[list[i]], val_ptr[list[j - 1] + 1]);
            // SAFETY: these panels lie in the factor and are this thread's.
            unsafe { std::slice::from_raw_parts_mut(base.get().add(from), to - from) }.fill(0.0);
            i = j;
        }
    }
    for &(k, at) in entries {
        // SAFETY: `at` lies in one of these panels.
        unsafe { *base.get().add(at) += values[k] };
    }
}

/// Runs `first` and `second`, at once on two threads when `parallel` (`second` on a scoped
/// thread), else one after the other.
fn both<A: Send, B: Send>(
    parallel: bool,
    first: impl FnOnce() -> A + Send,
    second: impl FnOnce() -> B + Send,
) -> (A, B) {
    if parallel {
        std::thread::scope(|scope| {
            let handle = scope.spawn(second);
            let a = first();
            (a, handle.join().expect("a factorisation thread panicked"))
        })
    } else {
        let a = first();
        (a, second())
    }
}

with_avx2! {
    /// Eliminates the supernodes `list` in order ([`eliminate_in`], compiled for AVX2 where
    /// the CPU has it), stopping early once `failed` is set (by this thread or the other).
    /// Returns how many pivots the modified elimination changed.
    ///
    /// # Safety
    ///
    /// `base` points at the whole factor; every supernode of `list` has had all its
    /// descendants eliminated before it (or is eliminated after them, in `list`'s order), no
    /// other thread touches the panels of `list` or of their ancestors that `sink` sends
    /// directly, and a [`Sink::Scratch`] covers every ancestor the other thread also writes.
    unsafe fn eliminate_all(
        sn: &SymbolicSupernodalCholesky<usize>,
        list: &[usize],
        base: Shared,
        sink: Sink<'_>,
        work: &mut Workspace,
        supernode_of: &[usize],
        elimination: Elimination,
        failed: &AtomicBool,
    ) -> Result<usize, Breakdown> => eliminate_in
}

/// The body of [`eliminate_all`], inlined into each of its instruction-set variants.
///
/// # Safety
///
/// [`eliminate_all`]'s contract.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn eliminate_in(
    sn: &SymbolicSupernodalCholesky<usize>,
    list: &[usize],
    base: Shared,
    sink: Sink<'_>,
    work: &mut Workspace,
    supernode_of: &[usize],
    elimination: Elimination,
    failed: &AtomicBool,
) -> Result<usize, Breakdown> {
    let begin = sn.supernode_begin();
    let end = sn.supernode_end();
    let val_ptr = sn.col_ptr_for_val();
    let mut changed = 0;
    for &s in list {
        if failed.load(Ordering::Relaxed) {
            return Err(Breakdown::NotPositive);
        }
        let w = end[s] - begin[s];
        let pattern = sn.supernode(s).pattern();
        let m = pattern.len();
        let nrows = w + m;
        let par = Par::Seq;
        // SAFETY: the panel of `s` is this thread's alone (the caller's contract).
        let panel =
            unsafe { std::slice::from_raw_parts_mut(base.get().add(val_ptr[s]), nrows * w) };
        let result = match elimination {
            Elimination::Cholesky => cholesky_panel(panel, nrows, w, par).map(|()| 0),
            Elimination::Modified(rule) => {
                modified_panel(panel, nrows, w, rule, &mut work.block, par)
            }
        };
        match result {
            Ok(c) => changed += c,
            Err(e) => {
                failed.store(true, Ordering::Relaxed);
                return Err(e);
            }
        }
        if m == 0 {
            continue;
        }
        let panel = MatRef::from_column_major_slice(panel, nrows, w);
        let l_r = panel.subrows(w, m);
        work.update.resize(m * m, 0.0);
        let update = MatMut::from_column_major_slice_mut(&mut work.update, m, m);
        match elimination {
            Elimination::Cholesky => triangular::matmul(
                update,
                BlockStructure::TriangularLower,
                Accum::Replace,
                l_r,
                BlockStructure::Rectangular,
                l_r.transpose(),
                BlockStructure::Rectangular,
                1.0,
                par,
            ),
            Elimination::Modified(_) => {
                // U = L_R D L_Rᵀ
                work.scaled.resize(m * w, 0.0);
                let mut scaled = MatMut::from_column_major_slice_mut(&mut work.scaled, m, w);
                for j in 0..w {
                    let d = panel[(j, j)];
                    for p in 0..m {
                        scaled[(p, j)] = l_r[(p, j)] * d;
                    }
                }
                triangular::matmul(
                    update,
                    BlockStructure::TriangularLower,
                    Accum::Replace,
                    l_r,
                    BlockStructure::Rectangular,
                    scaled.rb().transpose(),
                    BlockStructure::Rectangular,
                    1.0,
                    par,
                );
            }
        }
        // Subtract U from the ancestors owning R's columns, one target supernode at a time.
        work.local.resize(m, 0);
        let mut q = 0;
        while q < m {
            let t = supernode_of[pattern[q]];
            let (bt, et) = (begin[t], end[t]);
            let t_pattern = sn.supernode(t).pattern();
            let t_rows = (et - bt) + t_pattern.len();
            let mut q_end = q;
            while q_end < m && pattern[q_end] < et {
                q_end += 1;
            }
            let mut at = 0;
            for (local, &g) in work.local[q..].iter_mut().zip(&pattern[q..]) {
                *local = if g < et {
                    g - bt
                } else {
                    while t_pattern[at] < g {
                        at += 1;
                    }
                    debug_assert_eq!(t_pattern[at], g, "R ⊄ rows of its ancestor");
                    (et - bt) + at
                };
            }
            // contiguous runs of `local` (3 DOFs a node at least), each one slice of `t`
            work.runs.clear();
            for i in q..m {
                if i == q || work.local[i] != work.local[i - 1] + 1 {
                    work.runs.push(i);
                }
            }
            work.runs.push(m);
            let target = match sink {
                Sink::Scratch(scratch, offset) if offset[t] != usize::MAX => {
                    // SAFETY: within the scratch, whose layout repeats the top panels'.
                    unsafe { scratch.get().add(offset[t]) }
                }
                // SAFETY: within the factor; `t` is written by this thread alone.
                _ => unsafe { base.get().add(val_ptr[t]) },
            };
            let mut r = 0;
            for (qq, &g) in pattern.iter().enumerate().take(q_end).skip(q) {
                while work.runs[r + 1] <= qq {
                    r += 1;
                }
                let column = (g - bt) * t_rows;
                let u = &work.update[qq * m..(qq + 1) * m];
                let mut start = qq;
                for &end in &work.runs[r + 1..] {
                    // SAFETY: rows `local[start..end]` of column `g` lie inside `t`'s panel
                    // of `t_rows × w_t`, which no other reference holds.
                    let into = unsafe {
                        std::slice::from_raw_parts_mut(
                            target.add(column + work.local[start]),
                            end - start,
                        )
                    };
                    for (x, &v) in into.iter_mut().zip(&u[start..end]) {
                        *x -= v;
                    }
                    start = end;
                }
            }
            q = q_end;
        }
    }
    Ok(changed)
}

with_avx2! {
    /// The forward step of supernode `s` ([`forward_in`], compiled for AVX2 where the CPU
    /// has it).
    ///
    /// # Safety
    ///
    /// [`forward_in`]'s contract.
    unsafe fn forward(
        sn: &SymbolicSupernodalCholesky<usize>,
        s: usize,
        factor: &[f64],
        y: Shared,
        second: Option<(Shared, &[usize], &[usize])>,
        tmp: &mut Vec<f64>,
    ) => forward_in
}

with_avx2! {
    /// The backward step of supernode `s` ([`backward_in`], compiled for AVX2 where the CPU
    /// has it).
    ///
    /// # Safety
    ///
    /// [`backward_in`]'s contract.
    unsafe fn backward(
        sn: &SymbolicSupernodalCholesky<usize>,
        s: usize,
        factor: &[f64],
        y: Shared,
        tmp: &mut Vec<f64>,
    ) => backward_in
}

/// `top_j −= L_R[:, j]ᵀ z` for every column `j` of a panel (`nrows` rows, `top.len()`
/// columns, `L_R` its rows below the top block): four columns at a time, each in four
/// interleaved sums, so that sixteen independent sums hide the additions' latency.
#[inline(always)]
fn subtract_transposed(top: &mut [f64], panel: &[f64], nrows: usize, z: &[f64]) {
    let w = top.len();
    let below = |j: usize| &panel[j * nrows + w..(j + 1) * nrows];
    let dot4 = |x: &[f64], acc: &mut [f64; 4], zz: &[f64; 4]| {
        for k in 0..4 {
            acc[k] += x[k] * zz[k];
        }
    };
    let n4 = z.len() / 4 * 4;
    let sum = |a: [f64; 4]| (a[0] + a[1]) + (a[2] + a[3]);
    let mut j = 0;
    while j + 4 <= w {
        let (c0, c1, c2, c3) = (below(j), below(j + 1), below(j + 2), below(j + 3));
        let mut acc = [[0.0; 4]; 4];
        let mut i = 0;
        while i < n4 {
            let zz: &[f64; 4] = z[i..i + 4].try_into().expect("four entries");
            dot4(&c0[i..i + 4], &mut acc[0], zz);
            dot4(&c1[i..i + 4], &mut acc[1], zz);
            dot4(&c2[i..i + 4], &mut acc[2], zz);
            dot4(&c3[i..i + 4], &mut acc[3], zz);
            i += 4;
        }
        for (c, (t, a)) in [c0, c1, c2, c3]
            .iter()
            .zip(top[j..j + 4].iter_mut().zip(acc))
        {
            let tail: f64 = c[n4..].iter().zip(&z[n4..]).map(|(x, y)| x * y).sum();
            *t -= sum(a) + tail;
        }
        j += 4;
    }
    for (j, t) in top.iter_mut().enumerate().skip(j) {
        *t -= dot(below(j), z);
    }
}

/// The forward step of supernode `s`: `y_s ← L_ss⁻¹ y_s`, then `y_R −= L_R y_s` — into
/// `second` for the rows of top supernodes when given (the second half of a split).
///
/// # Safety
///
/// `y` points at the permuted right-hand side; no other thread touches `y_s` or the rows
/// this call writes.
#[inline(always)]
unsafe fn forward_in(
    sn: &SymbolicSupernodalCholesky<usize>,
    s: usize,
    factor: &[f64],
    y: Shared,
    second: Option<(Shared, &[usize], &[usize])>,
    tmp: &mut Vec<f64>,
) {
    let (b, w, pattern, panel) = panel_of(sn, s, factor);
    let nrows = w + pattern.len();
    tmp.clear();
    // SAFETY: `y_s` is this call's alone.
    let ys = unsafe { std::slice::from_raw_parts_mut(y.get().add(b), w) };
    tmp.extend_from_slice(ys);
    tmp.resize(nrows, 0.0);
    // four columns at a time: their triangle, then the rows below in one pass
    let mut j0 = 0;
    while j0 < w {
        let j1 = (j0 + 4).min(w);
        let mut v = [0.0; 4];
        for j in j0..j1 {
            let col = &panel[j * nrows..(j + 1) * nrows];
            let vj = tmp[j] / col[j];
            tmp[j] = vj;
            v[j - j0] = vj;
            for (t, &l) in tmp[j + 1..j1].iter_mut().zip(&col[j + 1..j1]) {
                *t -= l * vj;
            }
        }
        subtract_columns(&mut tmp[j1..], panel, nrows, j1, j0, &v[..j1 - j0]);
        j0 = j1;
    }
    ys.copy_from_slice(&tmp[..w]);
    for (&r, &u) in pattern.iter().zip(&tmp[w..]) {
        let into = match second {
            Some((scratch, offset, supernode_of)) if offset[supernode_of[r]] != usize::MAX => {
                scratch
            }
            _ => y,
        };
        // SAFETY: row `r` of an ancestor, written by this thread alone (or its scratch).
        unsafe { *into.get().add(r) += u };
    }
}

/// Supernode `s`'s first column, width, rows below its top block, and panel in `factor`.
fn panel_of<'a>(
    sn: &'a SymbolicSupernodalCholesky<usize>,
    s: usize,
    factor: &'a [f64],
) -> (usize, usize, &'a [usize], &'a [f64]) {
    let (b, e) = (sn.supernode_begin()[s], sn.supernode_end()[s]);
    let pattern = sn.supernode(s).pattern();
    let nrows = e - b + pattern.len();
    (
        b,
        e - b,
        pattern,
        &factor[sn.col_ptr_for_val()[s]..][..nrows * (e - b)],
    )
}

/// The backward step of supernode `s`: `z_s ← L_ssᵀ⁻¹ (y_s − L_Rᵀ z_R)`.
///
/// # Safety
///
/// `y` points at the permuted vector; the rows `R` (ancestors') are final and not written
/// while this runs, and no other thread touches `y_s`.
#[inline(always)]
unsafe fn backward_in(
    sn: &SymbolicSupernodalCholesky<usize>,
    s: usize,
    factor: &[f64],
    y: Shared,
    tmp: &mut Vec<f64>,
) {
    let (b, w, pattern, panel) = panel_of(sn, s, factor);
    let nrows = w + pattern.len();
    tmp.clear();
    // SAFETY: reads of final rows, the only writes to `y_s`.
    unsafe {
        tmp.extend_from_slice(std::slice::from_raw_parts(y.get().add(b), w));
        tmp.extend(pattern.iter().map(|&r| *y.get().add(r)));
    }
    let (top, below) = tmp.split_at_mut(w);
    subtract_transposed(top, panel, nrows, below);
    for j in (0..w).rev() {
        let col = &panel[j * nrows..j * nrows + w];
        let v = (top[j] - dot(&col[j + 1..], &top[j + 1..])) / col[j];
        top[j] = v;
    }
    // SAFETY: `y_s` is this call's alone.
    unsafe { std::slice::from_raw_parts_mut(y.get().add(b), w) }.copy_from_slice(&tmp[..w]);
}

/// `aᵀb` in four interleaved sums, so that the loop vectorises.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let (a4, a_rest) = a.split_at(a.len() / 4 * 4);
    let (b4, b_rest) = b.split_at(a4.len());
    for (x, y) in a4.chunks_exact(4).zip(b4.chunks_exact(4)) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    let tail: f64 = a_rest.iter().zip(b_rest).map(|(x, y)| x * y).sum();
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// `c ← c − Σₖ aₖ p_{first+k}[from..]`, the columns `p` of the column-major `left` (`nrows`
/// rows each) taken in the order of `k`: four at a time in one pass over `c`, in the same
/// arithmetic as one by one (each entry receives its products in order), with a quarter of
/// the loads and stores of `c`.
#[inline(always)]
pub(crate) fn subtract_columns(
    c: &mut [f64],
    left: &[f64],
    nrows: usize,
    from: usize,
    first: usize,
    a: &[f64],
) {
    let len = c.len();
    let column = |k: usize| &left[(first + k) * nrows + from..][..len];
    let mut quads = a.chunks_exact(4);
    let mut k = 0;
    for q in &mut quads {
        let (p0, p1, p2, p3) = (column(k), column(k + 1), column(k + 2), column(k + 3));
        let (a0, a1, a2, a3) = (q[0], q[1], q[2], q[3]);
        for ((((x, &l0), &l1), &l2), &l3) in c.iter_mut().zip(p0).zip(p1).zip(p2).zip(p3) {
            *x = *x - l0 * a0 - l1 * a1 - l2 * a2 - l3 * a3;
        }
        k += 4;
    }
    for &ak in quads.remainder() {
        for (x, &l) in c.iter_mut().zip(column(k)) {
            *x -= l * ak;
        }
        k += 1;
    }
}

/// Eliminates the `nrows × w` column-major panel of one supernode in place as `L Lᵀ` (its top
/// block becomes lower triangular `L`, the rows below `L`); fails at the first pivot that is
/// not positive.
#[inline(always)]
fn cholesky_panel(panel: &mut [f64], nrows: usize, w: usize, par: Par) -> Result<(), Breakdown> {
    let mut j0 = 0;
    while j0 < w {
        let j1 = (j0 + BLOCK).min(w);
        for j in j0..j1 {
            let (left, right) = panel.split_at_mut(j * nrows);
            let col = &mut right[..nrows];
            let mut a = [0.0; BLOCK];
            for (a, k) in a.iter_mut().zip(j0..j) {
                *a = left[k * nrows + j];
            }
            subtract_columns(&mut col[j..], left, nrows, j, j0, &a[..j - j0]);
            let c = col[j];
            if c.is_nan() {
                return Err(Breakdown::NonFinite);
            }
            if c <= 0.0 {
                return Err(Breakdown::NotPositive);
            }
            let l = c.sqrt();
            col[j] = l;
            let inv = l.recip();
            for v in &mut col[j + 1..] {
                *v *= inv;
            }
        }
        if j1 < w {
            // P[j1.., j1..w] −= L[j1.., j0..j1] L[j1..w, j0..j1]ᵀ
            let mut whole = MatMut::from_column_major_slice_mut(panel, nrows, w);
            let (done, mut rest) = whole.rb_mut().split_at_col_mut(j1);
            let l_block = done.rb().submatrix(j1, j0, nrows - j1, j1 - j0);
            let l_top = done.rb().submatrix(j1, j0, w - j1, j1 - j0);
            matmul(
                rest.rb_mut().subrows_mut(j1, nrows - j1),
                Accum::Add,
                l_block,
                l_top.transpose(),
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
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::modified_ldlt::tests::{analyse, faer_llt, grid, Lower};

    fn ours(
        engine: &mut Supernodal,
        symbolic: &SymbolicCholesky<usize>,
        a: &Lower,
        elimination: Elimination,
        threads: usize,
    ) -> Result<Vec<f64>, Breakdown> {
        let mut factor = vec![f64::NAN; symbolic.len_val()];
        engine
            .factorize(
                symbolic,
                &mut factor,
                (&a.col_ptr, &a.row_idx, &a.values),
                elimination,
                threads,
            )
            .map(|_| factor)
    }

    fn max_relative_difference(a: &[f64], b: &[f64]) -> f64 {
        let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        a.iter()
            .zip(b)
            .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
            / scale
    }

    /// The grid (a 2-D mesh, three DOFs per node, like the cloth's Hessian) has a tree that
    /// splits into two halves and a top, every supernode in exactly one; the factor on one
    /// thread and on two is the same to the bit (the same arithmetic in the same order), and
    /// it is faer's to rounding (the split sums two halves' updates of a top entry in another
    /// order); so are the solves.
    #[test]
    fn the_cholesky_factor_is_faers_on_one_thread_and_two() {
        let a = grid(30, 0.0);
        let symbolic = analyse(&a);
        let reference = faer_llt(&symbolic, &a).expect("the grid is positive definite");
        let mut engine = Supernodal {
            parallel_min_entries: 0,
            ..Supernodal::default()
        };
        let one = ours(&mut engine, &symbolic, &a, Elimination::Cholesky, 1).unwrap();
        let two = ours(&mut engine, &symbolic, &a, Elimination::Cholesky, 2).unwrap();
        let chosen = &engine.split;
        assert!(!chosen.halves[0].is_empty() && !chosen.halves[1].is_empty());
        assert!(!chosen.top.is_empty());
        let SymbolicCholeskyRaw::Supernodal(sn) = symbolic.raw() else {
            unreachable!()
        };
        let mut every: Vec<usize> = chosen.halves.concat();
        every.extend(&chosen.top);
        every.sort_unstable();
        assert_eq!(every, (0..sn.n_supernodes()).collect::<Vec<_>>());
        assert!(one
            .iter()
            .zip(&two)
            .all(|(x, y)| x.to_bits() == y.to_bits()));
        // Compare the lower triangles: faer leaves the top blocks' strict upper triangles as
        // they were (we zero them), and its solves never read them.
        let lower = |f: &[f64]| -> Vec<f64> {
            let mut out = Vec::new();
            for s in 0..sn.n_supernodes() {
                let w = sn.supernode_end()[s] - sn.supernode_begin()[s];
                let nrows = w + sn.supernode(s).pattern().len();
                let panel = &f[sn.col_ptr_for_val()[s]..][..nrows * w];
                for j in 0..w {
                    out.extend_from_slice(&panel[j * nrows + j..(j + 1) * nrows]);
                }
            }
            out
        };
        let d = max_relative_difference(&lower(&one), &lower(&reference));
        assert!(d < 1e-13, "{d:e}");
        // A x = b solved with our factor and solves, one thread and two, against A x itself.
        let n = a.col_ptr.len() - 1;
        let b: Vec<f64> = (0..n).map(|i| (0.37 * i as f64).sin() + 0.5).collect();
        let mut solutions = Vec::new();
        for threads in [1, 2] {
            let mut x = b.clone();
            engine.solve_in_place(&symbolic, &two, &mut x, threads);
            let residual = a
                .times(&x)
                .iter()
                .zip(&b)
                .fold(0.0f64, |m, (ax, b)| m.max((ax - b).abs()));
            assert!(
                residual < 1e-12,
                "{threads} thread(s): residual {residual:e}"
            );
            solutions.push(x);
        }
        assert!(solutions[0]
            .iter()
            .zip(&solutions[1])
            .all(|(x, y)| x.to_bits() == y.to_bits()));
        // A solve may come before any factorisation of ours (`export-hessian`'s reference
        // solves with faer's factor): it analyses the tree itself.
        let mut fresh = Supernodal::default();
        let mut x = b.clone();
        fresh.solve_in_place(&symbolic, &reference, &mut x, 2);
        let d = max_relative_difference(&x, &solutions[0]);
        assert!(d < 1e-12, "{d:e}");
    }

    /// A tree without two large independent subtrees (a 2 × 2 grid of nodes) is not split:
    /// it is one half, every supernode in order, and factor and solve are still faer's to
    /// rounding on one thread and two.
    #[test]
    fn a_tree_not_worth_splitting_is_one_half() {
        let a = grid(2, 0.0);
        let symbolic = analyse(&a);
        let reference = faer_llt(&symbolic, &a).expect("the grid is positive definite");
        let mut engine = Supernodal {
            parallel_min_entries: 0,
            ..Supernodal::default()
        };
        let factor = ours(&mut engine, &symbolic, &a, Elimination::Cholesky, 2).unwrap();
        let SymbolicCholeskyRaw::Supernodal(sn) = symbolic.raw() else {
            unreachable!()
        };
        assert_eq!(
            engine.split.halves[0],
            (0..sn.n_supernodes()).collect::<Vec<_>>()
        );
        assert!(engine.split.halves[1].is_empty() && engine.split.top.is_empty());
        assert!(!engine.parallel(2, factor.len()));
        let n = a.col_ptr.len() - 1;
        let b: Vec<f64> = (0..n).map(|i| (0.37 * i as f64).sin() + 0.5).collect();
        let (mut x, mut r) = (b.clone(), b.clone());
        engine.solve_in_place(&symbolic, &factor, &mut x, 2);
        let mut buffer =
            faer::dyn_stack::MemBuffer::new(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        faer::sparse::linalg::cholesky::LltRef::new(&symbolic, &reference)
            .solve_in_place_with_conj(
                faer::Conj::No,
                MatMut::from_column_major_slice_mut(&mut r, n, 1),
                Par::Seq,
                faer::dyn_stack::MemStack::new(&mut buffer),
            );
        let d = max_relative_difference(&x, &r);
        assert!(d < 1e-13, "{d:e}");
    }

    /// Past its smallest eigenvalue the shifted grid is indefinite: both eliminations stop,
    /// as faer's does; and a non-finite entry is told apart.
    #[test]
    fn an_indefinite_or_non_finite_matrix_breaks_down() {
        let a = grid(30, 1.0);
        let symbolic = analyse(&a);
        assert!(
            faer_llt(&symbolic, &a).is_none(),
            "the shifted grid is indefinite"
        );
        let mut engine = Supernodal {
            parallel_min_entries: 0,
            ..Supernodal::default()
        };
        for threads in [1, 2] {
            let r = ours(&mut engine, &symbolic, &a, Elimination::Cholesky, threads);
            assert_eq!(r.err(), Some(Breakdown::NotPositive), "{threads} thread(s)");
        }
        let mut b = grid(30, 0.0);
        b.values[7] = f64::NAN;
        let r = ours(&mut engine, &analyse(&b), &b, Elimination::Cholesky, 1);
        assert_eq!(r.err(), Some(Breakdown::NonFinite));
    }

    /// The modified elimination on two threads is the one on one thread: the same pivots
    /// changed, the same factor to the bit.
    #[test]
    fn the_modified_factor_is_the_same_split() {
        let a = grid(30, 1.0);
        let symbolic = analyse(&a);
        let rule = PivotRule {
            floor: 1e-3,
            pivot: 1.0,
            beta_squared: crate::solver::modified_ldlt::gmw_bound(
                &a.col_ptr, &a.row_idx, &a.values,
            ),
        };
        let mut engine = Supernodal {
            parallel_min_entries: 0,
            ..Supernodal::default()
        };
        let mut one = vec![0.0; symbolic.len_val()];
        let mut two = vec![0.0; symbolic.len_val()];
        let input = (&a.col_ptr[..], &a.row_idx[..], &a.values[..]);
        let c1 = engine
            .factorize(&symbolic, &mut one, input, Elimination::Modified(rule), 1)
            .unwrap();
        let c2 = engine
            .factorize(&symbolic, &mut two, input, Elimination::Modified(rule), 2)
            .unwrap();
        assert!(!engine.split.halves[1].is_empty());
        assert!(c1 > 0, "the indefinite grid has pivots to change");
        assert_eq!(c1, c2);
        assert!(one
            .iter()
            .zip(&two)
            .all(|(x, y)| x.to_bits() == y.to_bits()));
    }
}
