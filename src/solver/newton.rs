//! Newton–Raphson with a line search, as an argmin `Solver`.

use super::assembly::HessianPattern;
use super::krylov;
use super::line_search::{self, Accepted};
use super::linear::{Parallelism, SparseCholesky};
use super::negative_curvature::{escape_length, SaddleCheck};
use super::{
    Criterion, HessianMode, HessianStrategy, IncrementalPotential, IterationRecord, Modification,
    SaddlePolicy, SolverSettings, StepStats,
};
use argmin::core::{
    ArgminError, Error, IterState, Problem, Solver, State, TerminationReason, TerminationStatus, KV,
};
use argmin::kv;
use nalgebra::DVector;
use std::time::Instant;

// Measured on the benchmark cloth, 2026-12-14 (the README keeps the current figures).
// Smallest relative regularisation `μ / max_i(H_ii/m_i)` tried after a failed unshifted
// factorisation (the first, before any climb has been recorded; afterwards a decade below
// the shift the last climb ended at: see `NewtonCache::climb_memory`). Small: the benchmark
// cloth at N = 64 needs 18.6 Newton iterations per step starting from 1e-4 and 13.9 from
// 1e-8 (buckling makes its minima nearly singular).
const MU_FIRST: f64 = 1e-8;
// Largest relative μ the `adaptive` strategy tries before projecting instead.
// 1e-4 left the N = 64 cloth projecting (and crawling) in buckled steps; 1e-2 gives 13.9
// iterations per step there, while 1e8–1e10 N/m chains still switch to projection.
const ADAPTIVE_MU_CAP: f64 = 1e-2;
// The pivot a modified Cholesky factorisation puts where one fails, relative to the largest
// diagonal entry of the inertia-scaled Hessian: the ladder's typical successful μ on the
// buckled benchmark cloth (1e-3…1e-2). Measured 2026-12-18, its / fact per step at 1e-3
// and 1e-2: bench 32 5.2/4.8 and 5.1/4.9, bench 64 9.4/7.5 and 9.3/7.4.
const MODIFIED_PIVOT: f64 = 1e-2;
// Largest `‖H d + ∇g‖∞ / ‖∇g‖∞` of a modified Cholesky direction: beyond it the matrix is
// too indefinite to modify (the ladder's `ADAPTIVE_MU_CAP`); 1 and 0.1 kept every stability
// verdict and gave the same counts on bench 32 and 64.
const MODIFIED_RESIDUAL_CAP: f64 = 1.0;
// Largest relative regularisation before falling back to the gradient direction.
const MU_LAST: f64 = 1e4;
// Largest stretch of a shifted Newton direction to the model's minimiser along it (used when
// there is no previous step to combine it with).
const MAX_STRETCH: f64 = 100.0;

/// Why a Newton solve stopped without converging (besides the iteration cap).
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum Failure {
    /// The energy or its gradient became non-finite.
    NonFinite(&'static str),
    /// The sparsity pattern could not be analysed.
    LinearSolver(String),
    /// No step along the direction was accepted.
    LineSearch(String),
    /// A barrier's step bound allowed no motion (its `α_max`).
    StepBound(f64),
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Failure::NonFinite(what) => write!(f, "{what}"),
            Failure::LinearSolver(why) => write!(f, "{why}"),
            Failure::LineSearch(why) => write!(f, "line search failed: {why}"),
            Failure::StepBound(alpha) => {
                write!(f, "the step bound allows no motion (α_max = {alpha:e})")
            }
        }
    }
}

/// What Newton keeps between steps: the Hessian pattern, its symbolic factorisation and the
/// buffers of the numeric one. Valid for as long as the energy terms' topology holds; a change
/// is detected during assembly and triggers a new analysis.
#[derive(Debug, Default)]
pub struct NewtonCache {
    pub(super) pattern: Option<HessianPattern>,
    pub(super) cholesky: Option<SparseCholesky>,
    pub(super) values: Vec<f64>,
    rhs: Vec<f64>,
    /// relative μ of the last regularised factorisation (0 if it needed none)
    pub(super) last_mu: f64,
    /// whether the last regularised solve had to climb above its starting μ
    climbed: bool,
    /// the relative μ at which the last climb from an unshifted attempt succeeded: the next
    /// such climb starts a decade below it instead of at [`MU_FIRST`]
    climb_memory: f64,
    /// whether the last direction came from a shifted matrix `H + μM`, μ > 0 (or a modified
    /// Cholesky factor that changed a pivot)
    pub(super) shifted: bool,
    /// the trust region's radius, preconditioner and forcing history
    pub(super) tr: super::trust_region::TrustRegion,
    /// the warm start's factorised constant Hessian
    warm: Option<super::warm_start::WarmStart>,
    /// Levenberg–Marquardt's damping
    pub(super) lm: super::levenberg::Damping,
    /// `progressive`: the true Hessian failed to factorise and no full step has been taken
    /// since
    exact_failed: bool,
    /// the elimination order of the current analysis (`None`: faer's AMD)
    order: Option<Vec<usize>>,
    /// a modification of this time step's exact Hessian was rejected — a modified Cholesky
    /// factor too modified to use ([`MODIFIED_RESIDUAL_CAP`]), or under
    /// [`Modification::Project`] any failed attempt: `adaptive`'s later directions in the step
    /// project at once, and `exact`'s climb the shift ladder
    modification_rejected: bool,
}

impl NewtonCache {
    /// An empty cache.
    pub fn new() -> Self {
        Self::default()
    }

    /// Runs the quasi-Newton warm start ([`SolverSettings::warm_start`] iterations at most)
    /// from `y`, factorising its constant Hessian for the weight `c h²` when needed.
    pub fn warm_start(
        &mut self,
        ip: &IncrementalPotential,
        y: DVector<f64>,
        weight: f64,
        settings: &SolverSettings,
        step_scale: f64,
        stats: &mut StepStats,
    ) -> DVector<f64> {
        if settings.warm_start == 0 {
            return y;
        }
        if !super::warm_start::WarmStart::prepare(&mut self.warm, ip, weight, settings, stats) {
            return y;
        }
        match self.warm.as_mut() {
            Some(w) => super::warm_start::lbfgs(w.cholesky(), ip, y, settings, step_scale, stats),
            None => y,
        }
    }

    /// Forgets what the strategies learned — the shift ladder's last μ and climb memory, the
    /// trust region, the damping, `progressive`'s failed exact Hessian — keeping the pattern,
    /// its analysis and the warm start's factor: a second attempt at a step
    /// ([`SolverSettings::fallback`]) starts as a simulation's first step does.
    pub(crate) fn restart(&mut self) {
        *self = NewtonCache {
            pattern: self.pattern.take(),
            cholesky: self.cholesky.take(),
            values: std::mem::take(&mut self.values),
            rhs: std::mem::take(&mut self.rhs),
            warm: self.warm.take(),
            order: self.order.take(),
            ..Default::default()
        };
    }

    /// `(n, nnz of the lower triangle of H, nnz of L)` once a Hessian has been factorised.
    pub fn sizes(&self) -> Option<(usize, usize, usize)> {
        match (&self.pattern, &self.cholesky) {
            (Some(p), Some(c)) => Some((p.n, p.nnz(), c.factor_nnz())),
            _ => None,
        }
    }

    /// The elimination order of the current symbolic analysis (`order[i]` the DOF eliminated
    /// `i`-th), `None` for faer's approximate minimum degree or before the first analysis:
    /// with [`SparseCholesky::analyse_ordered`] it reproduces the solver's factorisation of
    /// [`NewtonCache::hessian`].
    pub fn elimination_order(&self) -> Option<&[usize]> {
        self.order.as_deref()
    }

    /// The last assembled Hessian as `(col_ptr, row_idx, values)` of its lower triangle.
    pub fn hessian(&self) -> Option<(&[usize], &[usize], &[f64])> {
        self.pattern.as_ref().map(|p| {
            (
                p.col_ptr.as_slice(),
                p.row_idx.as_slice(),
                self.values.as_slice(),
            )
        })
    }

    /// Assembles `H(y)` into the cache, (re)building pattern and analysis when needed.
    pub(crate) fn assemble(
        &mut self,
        ip: &IncrementalPotential,
        y: &[f64],
        settings: &SolverSettings,
        stats: &mut StepStats,
    ) -> Result<(), String> {
        stats.hessian_assembled = true;
        let mode = match settings.hessian {
            HessianStrategy::Projected => settings.filter.mode(),
            HessianStrategy::Exact
            | HessianStrategy::Adaptive
            | HessianStrategy::TrustRegion
            | HessianStrategy::Levenberg
            | HessianStrategy::Progressive => HessianMode::Exact,
        };
        self.assemble_mode(ip, y, mode, settings, stats)
    }

    /// Assembles `H(y)` with every element Hessian filtered to positive semi-definite
    /// ([`SolverSettings::filter`]) in place of the exact one, counting a projection.
    pub(crate) fn assemble_projected(
        &mut self,
        ip: &IncrementalPotential,
        y: &[f64],
        settings: &SolverSettings,
        stats: &mut StepStats,
    ) -> Result<(), String> {
        stats.projections += 1;
        self.assemble_mode(ip, y, settings.filter.mode(), settings, stats)
    }

    /// Assembles `H(y)` with the element Hessians of `mode`, timing the assembly under
    /// `assembly` and a symbolic analysis, when the pattern is new, under `factorization`
    /// (each once: the stages of [`StepStats::timings`] never overlap).
    pub(crate) fn assemble_mode(
        &mut self,
        ip: &IncrementalPotential,
        y: &[f64],
        mode: HessianMode,
        settings: &SolverSettings,
        stats: &mut StepStats,
    ) -> Result<(), String> {
        let t = Instant::now();
        let analyse = self.assemble_values(ip, y, mode, settings.parallelism);
        stats.timings.assembly += t.elapsed();
        let Some(pattern) = analyse else {
            return Ok(());
        };
        let n = pattern.n;
        let t = Instant::now();
        let order = super::ordering::elimination_order(settings.ordering, ip, y, &pattern);
        let analysis = SparseCholesky::analyse_ordered(
            n,
            &pattern.col_ptr,
            &pattern.row_idx,
            settings.parallelism,
            order.as_deref(),
        );
        stats.timings.factorization += t.elapsed();
        self.cholesky = Some(analysis?);
        self.order = order;
        self.tr.factored = false;
        stats.symbolic_factorizations += 1;
        self.pattern = Some(pattern);
        Ok(())
    }

    /// Writes the values of `H(y)`; returns a new pattern when the old one no longer fits (the
    /// caller analyses it).
    /// `parallelism`: the threads a new pattern's assemblies may use
    /// ([`HessianPattern::threads`]; counted only then — counting the cores reads the cgroup
    /// files, ~50 µs, no cost for every assembly).
    fn assemble_values(
        &mut self,
        ip: &IncrementalPotential,
        y: &[f64],
        mode: HessianMode,
        parallelism: Parallelism,
    ) -> Option<HessianPattern> {
        let map = ip.dof_map();
        let energy = ip.energy();
        let n = ip.dim();
        let fresh = ip.with_full(y, |x| {
            let usable = self.pattern.as_ref().is_some_and(|p| p.n == n);
            usable
                && self.pattern.as_ref().is_some_and(|p| {
                    p.assemble(
                        energy,
                        x,
                        &map.full_to_free,
                        mode,
                        ip.inertia(),
                        &mut self.values,
                    )
                })
        });
        if fresh {
            return None;
        }
        // The terms push a new sequence; where it adds no coupling the structure, its order
        // and its analysis stay.
        let (mut pattern, new) = ip.with_full(y, |x| {
            HessianPattern::refit(self.pattern.as_ref(), energy, x, &map.full_to_free, n)
        });
        pattern.threads = parallelism.threads();
        ip.with_full(y, |x| {
            pattern.assemble(
                energy,
                x,
                &map.full_to_free,
                mode,
                ip.inertia(),
                &mut self.values,
            )
        });
        if !new {
            self.pattern = Some(pattern);
            return None;
        }
        Some(pattern)
    }

    /// Solves `(H + μM) d = −∇g` for the smallest μ on the ladder `0, μ₁, 10μ₁, …` (relative
    /// to `max_i H_ii/m_i`, restarting near the last μ that worked) that gives a
    /// positive definite matrix and a descent direction; `None` once μ would exceed `mu_cap`.
    /// `μ₁` is a decade below the shift at which the last climb from `μ = 0` succeeded
    /// ([`MU_FIRST`] before any), so a need that persists from one time step to the next costs
    /// two failed factorisations instead of one per decade from `MU_FIRST`; where the need has
    /// fallen by more than a decade since, the shift found is larger than the smallest that
    /// works, and each later climb starts a decade lower. The stored Hessian is left
    /// unregularised.
    ///
    /// Under [`Modification::ModifiedCholesky`] (and `mu_cap > 0`), the unshifted attempt and,
    /// if it fails, one modified factorisation instead ([`NewtonCache::modified_direction`]);
    /// under [`Modification::Project`], the unshifted attempt alone (its failure marks the
    /// step for projection).
    pub(crate) fn regularised_direction(
        &mut self,
        inertia: &[f64],
        grad: &DVector<f64>,
        mu_cap: f64,
        modification: Modification,
        stats: &mut StepStats,
    ) -> Option<DVector<f64>> {
        match modification {
            Modification::ModifiedCholesky if mu_cap > 0.0 => {
                return self.modified_direction(inertia, grad, stats);
            }
            Modification::Project if mu_cap > 0.0 => {
                let d = self.unshifted_direction(inertia, grad, stats);
                self.modification_rejected |= d.is_none();
                return d;
            }
            _ => {}
        }
        let (Some(pattern), Some(chol)) = (&self.pattern, &mut self.cholesky) else {
            return None;
        };
        let scale = pattern.max_relative_diagonal(&self.values, inertia);
        // Restart from the last μ that worked if it had to climb to get there (the matrix is
        // still that indefinite), from a tenth of it otherwise: on the benchmark cloth this cut
        // factorisations per iteration from 1.61 to 1.39 (N = 64) for 1.7 % more iterations.
        let mut mu = if self.last_mu > 0.0 {
            if self.climbed {
                self.last_mu
            } else {
                (self.last_mu / 10.0).max(MU_FIRST)
            }
        } else {
            0.0
        };
        let start = mu;
        let mut applied = 0.0;
        let mut found = None;
        while mu <= mu_cap {
            if (mu - applied).abs() > 0.0 {
                for (&s, &w) in pattern.diagonal.iter().zip(inertia) {
                    self.values[s as usize] += (mu - applied) * w * scale;
                }
                applied = mu;
                stats.regularizations += 1;
            }
            let t = Instant::now();
            stats.numeric_factorizations += 1;
            let ok = chol.factorize(&pattern.col_ptr, &pattern.row_idx, &self.values);
            stats.timings.factorization += t.elapsed();
            // The factor now holds (a shift of) the exact Hessian, not a preconditioner.
            self.tr.factored = false;
            if ok {
                let slope = solve_negated(chol, grad, &mut self.rhs, stats);
                if slope < 0.0 && slope.is_finite() {
                    if start == 0.0 && mu > 0.0 {
                        self.climb_memory = mu;
                    }
                    self.climbed = mu > start;
                    self.last_mu = mu;
                    self.shifted = mu > 0.0;
                    found = Some(DVector::from_column_slice(&self.rhs));
                    break;
                }
                stats.non_descent_directions += 1;
            }
            // After a failed unshifted attempt, a decade below where the last such climb
            // succeeded: a buckled cloth needs about the same shift at the same point of
            // each time step (iteration 2 of most buckled steps of the benchmark cloth needs
            // 1e-3…1e-2), and climbing there from 1e-8 spent six failed factorisations each
            // time. The decade below tracks a need that falls; ×10 still finds one that rises.
            mu = if mu == 0.0 {
                (self.climb_memory / 10.0).max(MU_FIRST)
            } else {
                mu * 10.0
            };
        }
        if applied > 0.0 {
            for (&s, &w) in pattern.diagonal.iter().zip(inertia) {
                self.values[s as usize] -= applied * w * scale;
            }
        }
        found
    }

    /// Solves `H d = −∇g` if `H` factorises, else `(H + E) d = −∇g` with a modified Cholesky
    /// factor of the inertia-scaled Hessian `S = W^{-1/2} H W^{-1/2}` (`W` = `inertia`, so each
    /// DOF's inertia is 1 in `S`): every pivot `≤ min(½, 10⁻³ δ s)` is replaced by `δ s`,
    /// `s = max Sᵢᵢ` and `δ` = [`MODIFIED_PIVOT`] — the pivot a shift of the ladder's typical
    /// `μ = 10⁻²` would add. At most two factorisations (the failed attempt stops at its
    /// first negative pivot) where the ladder climbs through one per decade; `shifted` says
    /// whether a pivot was changed. `None` without a pattern, if the modified factorisation
    /// meets a non-finite value ([`SparseCholesky::factorize_modified`]), if the direction
    /// does not descend (a non-finite solve included), or if the
    /// modification outweighs the equation ([`MODIFIED_RESIDUAL_CAP`]); `adaptive` then
    /// projects.
    pub(crate) fn modified_direction(
        &mut self,
        inertia: &[f64],
        grad: &DVector<f64>,
        stats: &mut StepStats,
    ) -> Option<DVector<f64>> {
        let (Some(pattern), Some(chol)) = (&self.pattern, &mut self.cholesky) else {
            return None;
        };
        self.tr.factored = false;
        self.last_mu = 0.0;
        self.climbed = false;
        self.shifted = false;
        let t = Instant::now();
        stats.numeric_factorizations += 1;
        let plain = chol.factorize(&pattern.col_ptr, &pattern.row_idx, &self.values);
        let ok = plain || {
            stats.numeric_factorizations += 1;
            let pivot = MODIFIED_PIVOT * pattern.max_relative_diagonal(&self.values, inertia);
            let floor = (1e-3 * pivot).min(0.5);
            let scaling: Vec<f64> = inertia.iter().map(|w| w.sqrt().recip()).collect();
            chol.factorize_modified(
                (&pattern.col_ptr, &pattern.row_idx, &self.values),
                &scaling,
                floor,
                pivot,
            )
        };
        stats.timings.factorization += t.elapsed();
        if !ok {
            return None;
        }
        let slope = solve_negated(chol, grad, &mut self.rhs, stats);
        if !(slope < 0.0 && slope.is_finite()) {
            stats.non_descent_directions += 1;
            return None;
        }
        let d = DVector::from_column_slice(&self.rhs);
        if !plain {
            // The modification shows as the residual `‖H d + ∇g‖∞ = ‖E d‖∞`.
            let relative = (self.hessian_times(&d)? + grad).amax() / grad.amax();
            // Larger than the equation it solves: too indefinite to modify, as beyond the
            // ladder's cap — `adaptive` projects instead. On the stability suite's crumpled
            // cloth and its BDF2 case with h = 1 s, the modified directions alone left the
            // solver at the cap (2026-12-18).
            if relative > MODIFIED_RESIDUAL_CAP {
                self.modification_rejected = true;
                return None;
            }
            // Far above round-off: a pivot was changed (one in `(0, floor]` can be changed
            // where `H` would factorise, but `H` failed here).
            if relative > 1e-8 {
                stats.regularizations += 1;
                self.shifted = true;
                self.last_mu = MODIFIED_PIVOT;
            }
        }
        Some(d)
    }

    /// `−F⁻¹∇g` with the factor `F` of the last factorisation, if there is one and the
    /// direction descends: a chord step of modified Newton, one solve.
    pub(crate) fn reuse_direction(
        &mut self,
        grad: &DVector<f64>,
        stats: &mut StepStats,
    ) -> Option<DVector<f64>> {
        let chol = self.cholesky.as_mut().filter(|c| c.is_factored())?;
        stats.reused_factorizations += 1;
        let slope = solve_negated(chol, grad, &mut self.rhs, stats);
        (slope < 0.0 && slope.is_finite()).then(|| DVector::from_column_slice(&self.rhs))
    }

    /// The estimate `d − P⁻¹(H d + ∇g)` of the exact Newton step `−H⁻¹∇g` from a direction
    /// `d` solved with the shifted factor `P = H + μM` (or a subspace step from it, or a
    /// Levenberg–Marquardt factor `H + λW`, or a modified Cholesky factor) and the
    /// stored unshifted `H`: one product and one solve. Its error is
    /// `P⁻¹(P − H)(d − d_N)`, second order in the shift and in `d`'s own error. `None`
    /// without a factor.
    pub(crate) fn shifted_newton_estimate(
        &mut self,
        grad: &DVector<f64>,
        d: &DVector<f64>,
        stats: &mut StepStats,
    ) -> Option<DVector<f64>> {
        let mut r = self.hessian_times(d)? + grad;
        let chol = self.cholesky.as_mut().filter(|c| c.is_factored())?;
        let t = Instant::now();
        chol.solve_in_place(r.as_mut_slice());
        stats.solves += 1;
        stats.timings.solve += t.elapsed();
        Some(d - r)
    }

    /// `H v` with the stored (unshifted) Hessian, `None` before the first assembly.
    fn hessian_times(&self, v: &DVector<f64>) -> Option<DVector<f64>> {
        let pattern = self.pattern.as_ref()?;
        let mut out = DVector::zeros(pattern.n);
        pattern.multiply(&self.values, v.as_slice(), out.as_mut_slice());
        Some(out)
    }

    /// Improves a direction `d` from a shifted solve `(H + μM) d = −∇g` by minimising the
    /// quadratic model `∇gᵀp + ½ pᵀHp` of the unshifted Hessian over `p ∈ span{d, s}`, `s` the
    /// previous iteration's step (or over `p = αd` without one). `None` (keep `d`) when the
    /// direction was not shifted (then `d` is the model's minimiser already), the model is not
    /// convex on the subspace, or its minimiser along `d` is `d` itself or shorter.
    ///
    /// Why: a shift damps the Newton step most along the flattest modes, which on nearly
    /// singular minima (buckled cloth) are exactly the ones left to converge; every iteration
    /// then takes a full but too-short step and converges linearly at rate `μ/(λ + μ)`. With
    /// `H + μM` as a preconditioner, the two-term recurrence is preconditioned conjugate
    /// gradients on the model, which resolves a few flat modes in a few iterations.
    pub(crate) fn subspace_direction(
        &self,
        grad: &DVector<f64>,
        d: &DVector<f64>,
        previous: Option<&DVector<f64>>,
    ) -> Option<DVector<f64>> {
        if !self.shifted {
            return None;
        }
        let hd = self.hessian_times(d)?;
        let (dhd, gd) = (d.dot(&hd), grad.dot(d));
        if let Some(s) = previous.filter(|s| s.len() == d.len()) {
            if let Some(hs) = self.hessian_times(s) {
                let (shs, dhs, gs) = (s.dot(&hs), d.dot(&hs), grad.dot(s));
                let det = dhd * shs - dhs * dhs;
                // Convex on the plane, and not degenerate (d and s not parallel).
                if dhd > 0.0 && det > 1e-12 * dhd * shs {
                    let a = (-gd * shs + gs * dhs) / det;
                    let b = (-gs * dhd + gd * dhs) / det;
                    let p = d * a + s * b;
                    if grad.dot(&p) < 0.0 && p.iter().all(|v| v.is_finite()) {
                        return Some(p);
                    }
                }
            }
        }
        let alpha = (-gd / dhd).min(MAX_STRETCH);
        (dhd > 0.0 && gd < 0.0 && alpha > 1.0).then(|| d * alpha)
    }

    /// `H d = −∇g` with `H` neither shifted nor modified (one factorisation): `None` where it
    /// does not factorise or its direction does not descend. The ladder of
    /// [`NewtonCache::regularised_direction`] stopped before its first rung.
    pub(crate) fn unshifted_direction(
        &mut self,
        inertia: &[f64],
        grad: &DVector<f64>,
        stats: &mut StepStats,
    ) -> Option<DVector<f64>> {
        self.last_mu = 0.0;
        self.regularised_direction(inertia, grad, 0.0, Modification::Shift, stats)
    }

    /// [`NewtonCache::regularised_direction`] up to the largest μ (under
    /// [`Modification::ModifiedCholesky`], the shift ladder where the modified factor is
    /// rejected; under [`Modification::Project`], where the exact Hessian fails — a caller
    /// that can project does so before this), then the mass-scaled gradient direction
    /// `−c h² M⁻¹ ∇g`: always a descent direction.
    pub(crate) fn direction(
        &mut self,
        ip: &IncrementalPotential,
        grad: &DVector<f64>,
        modification: Modification,
        stats: &mut StepStats,
    ) -> DVector<f64> {
        if let Some(d) =
            self.regularised_direction(ip.inertia(), grad, MU_LAST, modification, stats)
        {
            return d;
        }
        if modification != Modification::Shift {
            // The modified factor was too modified to use (or broke down), or under `project`
            // the exact Hessian failed, and here no projection follows: climb the shift
            // ladder, from a decade below where its last climb ended, before the gradient.
            // Without it `exact` took inertia-scaled gradient steps wherever the modification
            // was rejected, and reached the cap at every step of the benchmark cloth at N = 64
            // (95.3 iterations per step, against 10.6 under `shift`; 2026-12-24).
            self.last_mu = (self.climb_memory / 10.0).max(MU_FIRST);
            self.climbed = true;
            let shifted =
                self.regularised_direction(ip.inertia(), grad, MU_LAST, Modification::Shift, stats);
            if let Some(d) = shifted {
                // The next such climb starts a decade below this one's shift.
                self.climb_memory = self.last_mu;
                return d;
            }
        }
        stats.gradient_fallbacks += 1;
        self.last_mu = MU_LAST;
        self.shifted = false;
        DVector::from_iterator(
            grad.len(),
            grad.iter().zip(ip.inertia()).map(|(g, w)| -g / w),
        )
    }
}

/// `rhs ← −F⁻¹∇g` with the factor `F` in `chol` (one solve, counted and timed); returns the
/// slope `rhsᵀ∇g`, negative for a descent direction.
fn solve_negated(
    chol: &mut SparseCholesky,
    grad: &DVector<f64>,
    rhs: &mut Vec<f64>,
    stats: &mut StepStats,
) -> f64 {
    let t = Instant::now();
    rhs.clear();
    rhs.extend(grad.iter().map(|g| -g));
    chol.solve_in_place(rhs);
    stats.solves += 1;
    stats.timings.solve += t.elapsed();
    rhs.iter().zip(grad.iter()).map(|(d, g)| d * g).sum()
}

/// A step handed over to the trust region after K iterations goes back to adaptive after
/// `STALL_FACTOR · K` trust-region iterations that did not halve the smallest `‖∇g‖∞` since the
/// hand-over. Measured 2026-12-17 (K = 4): 4 takes the 1e8 N/m chain's longest step from 93 to
/// 68 iterations (adaptive alone: 57), leaves the benchmark cloth at N = 64 as it was (10.3
/// its, 12.0 fact/step; N = 81 12.95 / 14.6 against 12.8 / 14.4) and `cloth-sphere` at 48²
/// near it (26.2 / 19.9 against 25.8 / 17.7); 2 handed back too soon there (27.0 / 29.8).
/// Re-measured under the mixed tension and the exact preconditioner (2026-12-17, after the
/// contact speed-ups; its / fact per step): 2 — `cloth-sphere` 27.5 / 29.8 (594 → 778 ms);
/// 3 — a step of the N = 64 cloth left unconverged; 8 — `cloth-sphere` 25.8 / 17.8 but the
/// longest N = 81 step 71 and `shell-sphere` 887 against 834 ms. 4 stays.
const STALL_FACTOR: usize = 4;

/// `progressive` tries the true Hessian again after a full step this close to converging (in
/// units of the tolerance).
const PROGRESSIVE_NEAR: f64 = 100.0;

/// `tension = "mixed"`: Newton iterations of a step that use the springs' carried tension; a
/// step still unconverged after them releases it ([`crate::energy::Energy::release_forces`])
/// and takes the primal tension's directions for the rest (membranes keep their stress). Such
/// a step is buckling, where a compressed spring bent out of line relieves its compression —
/// which the primal tension of the bent spring knows and the linearised one does not. Measured
/// 2026-12-17 on the benchmark cloth: carried throughout, step 30 at N = 81 reaches the cap of
/// 100 (the primal tension from the same state: 47 iterations); dropped after 4 iterations
/// it still does, after 8 it converges in 63, after 16 in 74.
const MIXED_ITERATIONS: usize = 8;

/// Saddles a step may leave along negative curvature before a converged iterate is taken as
/// it stands (each check costs a factorisation or two and a Lanczos run).
const MAX_ESCAPES: usize = 3;

/// Newton–Raphson with a line search on the incremental potential: see the
/// [module docs](crate::solver). Run it through argmin's `Executor`, or let
/// [`crate::Simulation`] do so.
pub struct Newton<'c> {
    cache: &'c mut NewtonCache,
    settings: SolverSettings,
    h: f64,
    position_scale: f64,
    /// statistics of this step so far
    pub stats: StepStats,
    gradient: Option<DVector<f64>>,
    initial_gradient_norm: f64,
    step_converged: bool,
    outcome: Option<Result<Criterion, Failure>>,
    start: Instant,
    /// the last accepted displacement `y_{k+1} − y_k`
    previous_step: Option<DVector<f64>>,
    /// whether the last iteration took a full step (its factor may serve the next one)
    full_step: bool,
    /// chord steps taken since the last factorisation
    reused: usize,
    /// `trust_region_after`: where this step stands in the hand-over
    handover: Handover,
    /// `K`, the iterations after which this step hands over to the trust region (0: never)
    handover_after: usize,
    /// the smallest `‖∇g‖∞` since the hand-over, and the iteration it was reached at
    handover_best: (f64, usize),
    /// `tension = "mixed"`: carried forces move along each accepted step
    carrying: bool,
    /// whether the terms were told to release their forces ([`MIXED_ITERATIONS`] reached)
    released: bool,
    /// the Armijo test's reference since a stalled trust region's hand-back
    /// ([`SolverSettings::nonmonotone`]); `None` before it, or when monotone
    tail_reference: Option<line_search::Nonmonotone>,
}

/// Where a step of `adaptive` with `trust_region_after` stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Handover {
    /// still taking adaptive directions
    Adaptive,
    /// taking trust-region directions
    TrustRegion,
    /// handed back to adaptive after a trust-region direction along which the line search
    /// found no decrease, or after the trust region stalled ([`STALL_FACTOR`]); adaptive for
    /// the rest of the step
    Back,
}

impl<'c> Newton<'c> {
    /// The subspace improvement `p` of the shifted direction `d`
    /// ([`NewtonCache::subspace_direction`]) unless its full feasible step (`min(1, CCD
    /// bound)`) fails to decrease `g` where `d`'s does; with the chosen direction's CCD bound.
    /// The improvement minimises the unshifted quadratic model, which on a stiff membrane
    /// turned by the step promises a decrease its stretch takes back: there `p` is 5–30× longer
    /// than `d` and `g(y + p)` above `g(y)` (measured on `stiff-cloth-1000`, step 1) while `d`
    /// decreases it. Where both decrease, `p` is kept even if `d`'s full step is lower: on the
    /// buckling spring cloth the line search along `p` goes further (taking the lower of the
    /// two there left a step of the benchmark cloth at N = 81 at the cap). One or two
    /// evaluations of `g` (counted as line-search evaluations), against a factorisation.
    fn guarded(
        &mut self,
        ip: &IncrementalPotential,
        y: &DVector<f64>,
        cost: f64,
        d: DVector<f64>,
        p: DVector<f64>,
    ) -> (DVector<f64>, f64) {
        let mut feasible = |v: &DVector<f64>| {
            let fraction = ip.max_step_fraction(y.as_slice(), v.as_slice());
            let alpha = fraction.min(1.0);
            self.stats.ls_evaluations += 1;
            let decreases = alpha > 0.0 && ip.value((y + v * alpha).as_slice()) < cost;
            (fraction, decreases)
        };
        let (fp, p_decreases) = feasible(&p);
        if p_decreases {
            return (p, fp);
        }
        let (fd, d_decreases) = feasible(&d);
        if d_decreases {
            (d, fd)
        } else {
            (p, fp)
        }
    }

    /// A Newton solve for one step of size `h` (s) whose unknown maps onto `xⁿ⁺¹` with factor
    /// `position_scale` (1/γ).
    pub fn new(
        cache: &'c mut NewtonCache,
        settings: &SolverSettings,
        h: f64,
        position_scale: f64,
    ) -> Self {
        cache.begin_trust_region_step();
        cache.modification_rejected = false;
        Self {
            cache,
            settings: settings.clone(),
            h,
            position_scale,
            stats: StepStats::default(),
            gradient: None,
            initial_gradient_norm: 0.0,
            step_converged: false,
            full_step: false,
            reused: 0,
            handover: Handover::Adaptive,
            handover_after: settings.handover_after(),
            handover_best: (f64::INFINITY, 0),
            carrying: settings.tension == super::Tension::Mixed,
            released: false,
            tail_reference: None,
            outcome: None,
            start: Instant::now(),
            previous_step: None,
        }
    }

    /// The rest of this step takes adaptive directions again.
    fn hand_back(&mut self) {
        self.handover = Handover::Back;
    }

    /// How this iteration's direction modifies an indefinite Hessian: the settings'
    /// [`Modification`], or the shift ladder for the rest of a step that a stalled trust region
    /// handed back or whose `exact` modified factor was rejected.
    fn modification(&self) -> Modification {
        // A step a stalled trust region handed back climbs the shift ladder: with the
        // modified factor there, `cloth-sphere` from 1 mm higher reached the cap at its step 22
        // (2026-12-18), and over seven drop heights it took 23.0 factorisations per step
        // against the ladder's 18.1, its longest step 122 iterations against 80 (2026-12-24);
        // before the hand-over the modified factor converges it. So does the rest of an
        // `exact` step once its modified factor was rejected: each later iteration would pay
        // the failed attempt and the modified one before climbing (`cloth-sphere` 104.5
        // factorisations per step against 31.4 iterations).
        let rejected =
            self.cache.modification_rejected && self.settings.hessian == HessianStrategy::Exact;
        if self.handover == Handover::Back || rejected {
            Modification::Shift
        } else {
            self.settings.modification
        }
    }

    /// The strategy of this iteration's direction: the configured one, or `trust-region` while
    /// a step of `adaptive` is handed over to it (the hand-over's one record is `handover`).
    fn strategy(&self) -> HessianStrategy {
        match self.handover {
            Handover::TrustRegion => HessianStrategy::TrustRegion,
            Handover::Adaptive | Handover::Back => self.settings.hessian,
        }
    }

    /// `Some(Ok(criterion))` once converged, `Some(Err(why))` after a failure.
    pub fn outcome(&self) -> Option<&Result<Criterion, Failure>> {
        self.outcome.as_ref()
    }

    /// The gradient at the current iterate, if known.
    pub fn take_gradient(&mut self) -> Option<DVector<f64>> {
        self.gradient.take()
    }

    /// A direction from a fresh assembly and factorisation by the configured strategy: the
    /// direction, the trust-region step it came from (if any), and whether it is a
    /// Levenberg–Marquardt step. `Err` says why a Hessian could not be assembled.
    fn fresh_direction(
        &mut self,
        ip: &IncrementalPotential,
        y: &[f64],
        grad: &DVector<f64>,
    ) -> Result<(DVector<f64>, Option<super::trust_region::Direction>, bool), String> {
        let strategy = self.strategy();
        let modification = self.modification();
        let (cache, settings, stats) = (&mut *self.cache, &self.settings, &mut self.stats);
        // Once a modified factor of this step was rejected (under `project`, once the exact
        // Hessian failed), `adaptive` projects at once for the rest of the step before the
        // hand-over: neither the exact Hessian's assembly nor its attempt, which almost always
        // fails again there (README *Choosing the default*: as many iterations to within a few
        // per cent, fewer factorisations on every scene).
        let project_at_once = strategy == HessianStrategy::Adaptive
            && modification != Modification::Shift
            && cache.modification_rejected;
        let progressive_projects =
            settings.hessian == HessianStrategy::Progressive && cache.exact_failed;
        let try_exact = !(progressive_projects || project_at_once);
        if try_exact {
            cache.assemble(ip, y, settings, stats)?;
        } else {
            cache.assemble_projected(ip, y, settings, stats)?;
        }
        let plain = |d| Ok((d, None, false));
        match strategy {
            // The projected Hessian is positive definite: its plain factorisation gives the
            // direction.
            HessianStrategy::Adaptive if project_at_once => {
                plain(cache.direction(ip, grad, modification, stats))
            }
            HessianStrategy::Adaptive => {
                let cap = ADAPTIVE_MU_CAP;
                match cache.regularised_direction(ip.inertia(), grad, cap, modification, stats) {
                    Some(d) => plain(d),
                    None => {
                        // Too indefinite for a small shift: this iteration uses the projected
                        // Hessian instead.
                        cache.assemble_projected(ip, y, settings, stats)?;
                        plain(cache.direction(ip, grad, modification, stats))
                    }
                }
            }
            HessianStrategy::Progressive => {
                let exact = if try_exact {
                    cache.unshifted_direction(ip.inertia(), grad, stats)
                } else {
                    None
                };
                if let Some(d) = exact {
                    return plain(d);
                }
                if try_exact {
                    cache.exact_failed = true;
                    cache.assemble_projected(ip, y, settings, stats)?;
                }
                cache.last_mu = 0.0;
                plain(cache.direction(ip, grad, modification, stats))
            }
            HessianStrategy::TrustRegion => {
                // Within a decade of the tolerance, solve accurately enough for the test.
                let previous = stats.step_residual;
                let near = previous > 0.0 && previous < 10.0 * settings.tolerance;
                match cache.trust_region_direction(ip, y, grad, settings, near, stats) {
                    Some(direction) => Ok((direction.p.clone(), Some(direction), false)),
                    None => plain(cache.direction(ip, grad, modification, stats)),
                }
            }
            HessianStrategy::Levenberg => match cache.levenberg_direction(ip, grad, stats) {
                Some(d) => Ok((d, None, true)),
                None => plain(cache.direction(ip, grad, modification, stats)),
            },
            _ => plain(cache.direction(ip, grad, modification, stats)),
        }
    }
}

type NewtonState = IterState<DVector<f64>, DVector<f64>, (), (), (), f64>;

fn inner<'p, 'a>(
    problem: &Problem<&'p IncrementalPotential<'a>>,
) -> Result<&'p IncrementalPotential<'a>, Error> {
    problem.problem.ok_or_else(|| {
        ArgminError::PotentialBug {
            text: "Newton: problem missing".into(),
        }
        .into()
    })
}

impl<'p, 'a> Solver<&'p IncrementalPotential<'a>, NewtonState> for Newton<'_> {
    fn name(&self) -> &str {
        "Newton with line search"
    }

    fn init(
        &mut self,
        problem: &mut Problem<&'p IncrementalPotential<'a>>,
        state: NewtonState,
    ) -> Result<(NewtonState, Option<KV>), Error> {
        let ip = inner(problem)?;
        let y = state
            .get_param()
            .ok_or_else(|| ArgminError::NotInitialized {
                text: "Newton needs an initial guess".into(),
            })?;
        let t = Instant::now();
        let cost = ip.value(y.as_slice());
        let mut g = DVector::zeros(y.len());
        ip.gradient_into(y.as_slice(), g.as_mut_slice());
        self.stats.timings.assembly += t.elapsed();
        if !cost.is_finite() || g.iter().any(|v| !v.is_finite()) {
            self.outcome = Some(Err(Failure::NonFinite(
                "the energy or its gradient is non-finite at the initial guess",
            )));
        }
        self.initial_gradient_norm = g.amax();
        self.gradient = Some(g);
        Ok((state.cost(cost), None))
    }

    fn next_iter(
        &mut self,
        problem: &mut Problem<&'p IncrementalPotential<'a>>,
        mut state: NewtonState,
    ) -> Result<(NewtonState, Option<KV>), Error> {
        let ip = inner(problem)?;
        // A term that failed in the last iteration (or at the start) ends the solve.
        if let Some(why) = ip.energy().failure() {
            return Err(Error::msg(why));
        }
        let y = state
            .take_param()
            .ok_or_else(|| ArgminError::PotentialBug {
                text: "Newton: no parameter".into(),
            })?;
        let cost = state.get_cost();
        let factorizations_before = self.stats.numeric_factorizations;
        let inner_before = self.stats.inner_iterations;
        let t = Instant::now();
        let grad = match self.gradient.take() {
            Some(g) => g,
            None => {
                let mut g = DVector::zeros(y.len());
                ip.gradient_into(y.as_slice(), g.as_mut_slice());
                g
            }
        };
        self.stats.timings.assembly += t.elapsed();
        let gnorm = grad.amax();
        if !gnorm.is_finite() {
            self.outcome = Some(Err(Failure::NonFinite("the gradient became non-finite")));
            return Ok((state.param(y).cost(cost), None));
        }
        self.stats.gradient_residual = gnorm;
        if gnorm == 0.0 || gnorm <= self.settings.gradient_tolerance * self.initial_gradient_norm {
            self.outcome = Some(Ok(Criterion::Gradient));
            self.gradient = Some(grad);
            return Ok((state.param(y).cost(cost), None));
        }

        let progressive = self.settings.hessian == HessianStrategy::Progressive;
        // A chord step: the factor of the last full step, one solve, no assembly.
        let reusable = matches!(
            self.strategy(),
            HessianStrategy::Adaptive
                | HessianStrategy::Exact
                | HessianStrategy::Projected
                | HessianStrategy::Progressive
        );
        // Measured on the benchmark cloth (N = 64): requiring each chord step to shrink the
        // gradient, or to be far from converging, kept Newton's quadratic end game but lost
        // nearly all of the saving; unguarded, the line search alone keeps it safe.
        let chord = if reusable && self.full_step && self.reused < self.settings.reuse_factor {
            self.cache.reuse_direction(&grad, &mut self.stats)
        } else {
            None
        };
        let chord_used = chord.is_some();
        let (d, trust, levenberg) = match chord {
            Some(d) => {
                self.reused += 1;
                (d, None, false)
            }
            None => {
                self.reused = 0;
                let after = self.handover_after;
                if self.handover == Handover::TrustRegion {
                    // A stalled trust region goes back to adaptive: 4K iterations that did not
                    // halve the smallest |∇g| since the hand-over. On stiff springs (1e8 N/m,
                    // h = 0.05 s) its inexact steps crawl — |∇g| ≈ 1e2 for 90 iterations —
                    // where adaptive's exact, shifted ones converge (longest step 93 → 68).
                    let (best, at) = self.handover_best;
                    if gnorm < 0.5 * best {
                        self.handover_best = (gnorm, self.stats.newton_iterations);
                    } else if self.stats.newton_iterations >= at + STALL_FACTOR * after {
                        self.hand_back();
                    }
                }
                if self.handover == Handover::Adaptive
                    && after > 0
                    && self.stats.newton_iterations >= after
                {
                    self.handover = Handover::TrustRegion;
                    // A step this long is buckling or creeping into contact: the rest of it
                    // follows negative curvature inside a trust region instead of shifting.
                    // The region starts as the trust region's own steps do (no forcing
                    // history, the radius its last step left, no preconditioner factored:
                    // the factor holds a shifted Hessian).
                    self.handover_best = (gnorm, self.stats.newton_iterations);
                }
                match self.fresh_direction(ip, y.as_slice(), &grad) {
                    Ok(fresh) => fresh,
                    Err(reason) => {
                        self.outcome = Some(Err(Failure::LinearSolver(reason)));
                        return Ok((state.param(y).cost(cost), None));
                    }
                }
            }
        };
        self.stats.newton_iterations += 1;
        let improved = self
            .cache
            .subspace_direction(&grad, &d, self.previous_step.as_ref());
        let t = Instant::now();
        let (d, fraction) = match improved {
            Some(p) => self.guarded(ip, &y, cost, d, p),
            None => {
                let fraction = ip.max_step_fraction(y.as_slice(), d.as_slice());
                (d, fraction)
            }
        };
        self.stats.timings.line_search += t.elapsed();

        // `‖Δx‖∞ / h` of a step in the free DOFs' units: the convergence test's measure.
        let (scale, h) = (self.position_scale, self.h);
        let step_residual = |v: &DVector<f64>| v.amax() * scale / h;
        let dnorm = d.amax();
        let residual = step_residual(&d);
        self.stats.step_residual = residual;
        // A trust-region step is a Newton step only when CG converged inside the region to a
        // small residual; a step cut at the boundary or loosely solved is no test of
        // convergence.
        let newton_like = trust.as_ref().map_or(true, |t| {
            t.step.exit == krylov::Exit::Converged
                && t.step.relative_residual <= super::trust_region::ETA_NEAR
        });
        let mut estimate_residual = None;
        if residual < self.settings.tolerance && newton_like {
            // The test is of the exact Newton step; a direction solved inexactly (CG) or with
            // a shifted matrix passes only if the preconditioned estimate of that step,
            // `d − P⁻¹(Hd + ∇g)`, passes too. Without this a preconditioner with a near-null
            // mode on one node fooled it: CG "converged" in the `P⁻¹`-norm after one
            // iteration, moving that node by micrometres while `‖∇g‖∞` stayed 0.66 N
            // (`cloth-sphere`, 2026-12-21). On every built-in scene under the defaults the
            // estimate passed wherever the step did (its largest `‖P⁻¹r‖∞ / ‖d‖∞`: 0.46, on
            // `stiff-cloth-1000`), so it costs them nothing.
            let estimate = match trust.as_ref() {
                Some(t) => t.step.newton_estimate().map(DVector::from_vec),
                // A Levenberg–Marquardt direction is a shifted one too: `(H + λW) d = −∇g`.
                None if (self.cache.shifted || levenberg) && !chord_used => self
                    .cache
                    .shifted_newton_estimate(&grad, &d, &mut self.stats),
                None => None,
            };
            estimate_residual = estimate.map(|e| step_residual(&e));
            let confirmed = estimate_residual.map_or(true, |e| e < self.settings.tolerance);
            if confirmed {
                self.step_converged = true;
            } else {
                self.stats.unconfirmed_convergence += 1;
            }
        }

        // A converged trust-region step whose factor is not `H`'s may have stopped at a
        // saddle: `H` is factorised to tell, and where it is indefinite the step leaves along
        // its most negative curvature instead of ending (`negative_curvature`).
        let mut escape = None;
        // The history keeps the trust region's exit and radius of this iteration's CG solve,
        // whether or not its direction is replaced by an escape.
        let trust_record = trust.as_ref().map(|t| (t.step.exit, t.step.radius));
        if self.step_converged
            && trust.is_some()
            && !self.cache.tr.of_hessian
            && self.settings.saddles == SaddlePolicy::Escape
            && self.stats.negative_curvature_steps < MAX_ESCAPES
        {
            if let SaddleCheck::Saddle { v, theta } =
                self.cache
                    .saddle_check(ip, y.as_slice(), &grad, &self.settings, &mut self.stats)
            {
                let t = Instant::now();
                let bound = ip.max_step_fraction(y.as_slice(), v.as_slice());
                let cap = self
                    .settings
                    .max_step
                    .map_or(f64::INFINITY, |c| c / v.amax());
                let radius = self.cache.tr.radius.unwrap_or(1.0);
                let start = line_search::Start {
                    y: &y,
                    cost,
                    reference: cost,
                    grad: &grad,
                    d: &v,
                    alpha_max: bound.min(cap),
                };
                let found = escape_length(ip, start, theta, radius, &mut self.stats);
                self.stats.timings.line_search += t.elapsed();
                if let Some((alpha, c_new)) = found {
                    self.step_converged = false;
                    self.stats.negative_curvature_steps += 1;
                    self.cache.tr.radius = Some(radius.max(alpha));
                    escape = Some((v * alpha, c_new, theta));
                }
            }
        }
        // An escape replaces the direction by its step, already searched: `(g(y + d), θ)`.
        let (d, fraction, trust, dnorm, residual, escape) = match escape {
            Some((step, c_new, theta)) => {
                let residual = step_residual(&step);
                self.stats.step_residual = residual;
                let dnorm = step.amax();
                (step, 1.0, None, dnorm, residual, Some((c_new, theta)))
            }
            None => (d, fraction, trust, dnorm, residual, None),
        };

        let t = Instant::now();
        let mut alpha_max = fraction.min(1.0);
        if let Some(cap) = self.settings.max_step {
            if dnorm > 0.0 {
                alpha_max = alpha_max.min(cap / dnorm);
            }
        }
        if alpha_max.is_nan() || alpha_max <= 0.0 {
            self.stats.timings.line_search += t.elapsed();
            self.outcome = Some(Err(Failure::StepBound(alpha_max)));
            return Ok((state.param(y).cost(cost), None));
        }
        // The buckled tail a stalled trust region hands back alternates α = 1 and ½ along a
        // curved valley; with `nonmonotone > 0` its line search compares with Zhang and
        // Hager's average of the tail's `g` instead of the current one, so a full step slightly
        // up the valley's wall is taken.
        if self.handover == Handover::Back
            && self.settings.nonmonotone > 0.0
            && self.tail_reference.is_none()
        {
            self.tail_reference = Some(line_search::Nonmonotone::new(cost));
        }
        // The tail's directions are adaptive's (no trust region, escape or damping); only a
        // chord step, whose failure sends the next iteration to a fresh factor, keeps the
        // monotone test.
        let reference = match &self.tail_reference {
            Some(r) if !chord_used => r.value().max(cost),
            _ => cost,
        };
        let start = line_search::Start {
            y: &y,
            cost,
            reference,
            grad: &grad,
            d: &d,
            alpha_max,
        };
        let accepted = match escape {
            // The escape's own search accepted `y + d`.
            Some((c_new, _)) => Ok(Accepted {
                y: &y + &d,
                cost: c_new,
                gradient: None,
                alpha: 1.0,
            }),
            None => line_search::search(self.settings.line_search, ip, start, &mut self.stats),
        };
        self.stats.timings.line_search += t.elapsed();
        match accepted {
            Ok(Accepted {
                y: y_new,
                cost: c_new,
                gradient,
                alpha,
            }) => {
                if self.settings.record_history {
                    self.stats.history.push(IterationRecord {
                        gradient_norm: gnorm,
                        step_residual: residual,
                        step_length: alpha,
                        energy: c_new,
                        elapsed: self.start.elapsed().as_secs_f64(),
                        factorizations: self.stats.numeric_factorizations - factorizations_before,
                        shift: if self.cache.shifted {
                            self.cache.last_mu
                        } else {
                            0.0
                        },
                        step_bound: alpha_max,
                        inner_iterations: self.stats.inner_iterations - inner_before,
                        trust_region: trust_record,
                        newton_estimate: estimate_residual,
                        negative_curvature: escape.map(|(_, theta)| theta),
                    });
                }
                if self.settings.record_model_fidelity {
                    let step = &d * alpha;
                    let terms = ip.with_full_step(y.as_slice(), step.as_slice(), |x, dx| {
                        super::model_fidelity(ip.energy(), x, dx)
                    });
                    self.stats.model_fidelity.push(super::IterationFidelity {
                        iteration: self.stats.newton_iterations,
                        terms,
                    });
                }
                if levenberg {
                    // ρ at the accepted α, against the unshifted model.
                    if let Some(hd) = self.cache.hessian_times(&d) {
                        let model = alpha * grad.dot(&d) + 0.5 * alpha * alpha * d.dot(&hd);
                        let actual = cost - c_new;
                        let noise = 1e-10 * cost.abs();
                        if model.abs().max(actual.abs()) > noise {
                            let rho = if model < 0.0 { actual / -model } else { 0.0 };
                            self.cache.levenberg_update(rho, alpha);
                        }
                    }
                }
                if let Some(direction) = &trust {
                    self.cache
                        .update_radius(direction, alpha, cost - c_new, cost);
                }
                // A full step: the projected model was good enough to trust; try the true
                // Hessian again.
                if progressive
                    && alpha >= 1.0
                    && residual < PROGRESSIVE_NEAR * self.settings.tolerance
                {
                    self.cache.exact_failed = false;
                }
                if self.carrying
                    && !self.released
                    && self.stats.newton_iterations >= MIXED_ITERATIONS
                {
                    self.released = true;
                    ip.energy().release_forces();
                }
                if self.carrying {
                    ip.with_full_step(y.as_slice(), d.as_slice(), |x, dx| {
                        ip.energy().advance_forces(x, dx, alpha)
                    });
                }
                self.full_step = alpha >= 1.0;
                self.previous_step = Some(&y_new - &y);
                self.gradient = gradient;
                if let Some(r) = &mut self.tail_reference {
                    r.update(c_new, self.settings.nonmonotone);
                }
                // A term that stiffened at the new iterate changed g: its cost is recomputed
                // and the convergence test starts over on the new potential.
                let c_new = if ip.with_full(y_new.as_slice(), |x| ip.energy().stiffen(x)) {
                    // A stiffened term changed g: the average restarts from the new value.
                    self.tail_reference = None;
                    self.stats.stiffenings += 1;
                    self.step_converged = false;
                    self.gradient = None;
                    ip.value(y_new.as_slice())
                } else {
                    c_new
                };
                if self.step_converged {
                    self.outcome = Some(Ok(Criterion::Step));
                }
                let kv = kv!("residual" => residual; "alpha" => alpha; "gradient" => gnorm;);
                Ok((state.param(y_new).cost(c_new), Some(kv)))
            }
            Err(_) if self.handover == Handover::TrustRegion && !self.step_converged => {
                // No decrease along the trust region's direction: near convergence a loosely
                // solved step whose decrease is below round-off (cloth-sphere at N = 48, step 11:
                // |∇g| 7e-5, slope −1e-10). Exact Newton, whose direction the convergence test
                // can judge, finishes the step.
                self.hand_back();
                self.gradient = Some(grad);
                Ok((state.param(y).cost(cost), None))
            }
            Err(_) if chord_used && !self.step_converged => {
                // The old factor's direction failed: the next iteration factorises afresh.
                self.full_step = false;
                self.gradient = Some(grad);
                Ok((state.param(y).cost(cost), None))
            }
            Err(reason) => {
                if self.step_converged {
                    // The full step is below tolerance already: converged where we stand.
                    self.outcome = Some(Ok(Criterion::Step));
                } else {
                    self.outcome = Some(Err(Failure::LineSearch(reason)));
                }
                self.gradient = Some(grad);
                Ok((state.param(y).cost(cost), None))
            }
        }
    }

    fn terminate(&mut self, _state: &NewtonState) -> TerminationStatus {
        match &self.outcome {
            Some(Ok(_)) => TerminationStatus::Terminated(TerminationReason::SolverConverged),
            Some(Err(why)) => {
                TerminationStatus::Terminated(TerminationReason::SolverExit(why.to_string()))
            }
            None => TerminationStatus::NotTerminated,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    /// A cache holding the 3×3 symmetric matrix `A` (lower CSC) as its assembled Hessian,
    /// with its symbolic factorisation.
    fn cache_with(a: [[f64; 3]; 3]) -> NewtonCache {
        let (mut col_ptr, mut row_idx, mut values) = (vec![0], Vec::new(), Vec::new());
        for (col, _) in a.iter().enumerate() {
            for (row, a_row) in a.iter().enumerate().skip(col) {
                row_idx.push(row);
                values.push(a_row[col]);
            }
            col_ptr.push(row_idx.len());
        }
        // Each column's first entry is its diagonal one.
        let diagonal = col_ptr[..3].iter().map(|&k| k as u32).collect();
        let cholesky = SparseCholesky::analyse(3, &col_ptr, &row_idx, Default::default()).unwrap();
        NewtonCache {
            pattern: Some(HessianPattern {
                n: 3,
                col_ptr,
                row_idx,
                slots: Vec::new(),
                diagonal,
                marks: Vec::new(),
                threads: 1,
            }),
            values,
            cholesky: Some(cholesky),
            shifted: true,
            ..Default::default()
        }
    }

    /// A climb from an unshifted attempt starts a decade below where the last one succeeded.
    /// `A = diag(1, 1, −δ)` with unit inertia (so μ is relative to `max H_ii/m_i = 1`): the
    /// smallest decade that makes `A + μI` positive definite is the first above δ.
    #[test]
    fn a_climb_starts_a_decade_below_the_last_ones_shift() {
        let mut cache = cache_with([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]);
        let last = cache.pattern.as_ref().unwrap().diagonal[2] as usize;
        let climb = |cache: &mut NewtonCache, delta: f64| {
            cache.values[last] = -delta;
            // As after an unshifted iteration (the start of a time step).
            cache.last_mu = 0.0;
            let mut stats = StepStats::default();
            let d = cache.regularised_direction(
                &[1.0; 3],
                &DVector::from_element(3, 1.0),
                1.0,
                Modification::Shift,
                &mut stats,
            );
            assert!(d.is_some());
            (cache.last_mu, stats.numeric_factorizations)
        };
        // The first climb: μ = 0, then 1e-8, 1e-7, …, 1e-3 fail; 1e-2 works.
        let (mu, fact) = climb(&mut cache, 5e-3);
        assert_relative_eq!(mu, 1e-2, max_relative = 1e-12);
        assert_eq!(fact, 8);
        // The same need again: μ = 0 and 1e-3 fail, 1e-2 works.
        assert_eq!(climb(&mut cache, 5e-3), (mu, 3));
        // A need that rose: 0, 1e-3, 1e-2 fail, 1e-1 works.
        let (mu, fact) = climb(&mut cache, 5e-2);
        assert_relative_eq!(mu, 1e-1, max_relative = 1e-12);
        assert_eq!(fact, 4);
        // One that fell by two decades is overshot once (0 fails, 1e-2 works), then tracked.
        let (mu, fact) = climb(&mut cache, 5e-4);
        assert_relative_eq!(mu, 1e-2, max_relative = 1e-12);
        assert_eq!(fact, 2);
        let (mu, fact) = climb(&mut cache, 5e-4);
        assert_relative_eq!(mu, 1e-3, max_relative = 1e-12);
        assert_eq!(fact, 2);
        // The stored Hessian is left unshifted (to the round-off of adding and removing μ).
        let diagonal = &cache.pattern.as_ref().unwrap().diagonal;
        for (&s, expected) in diagonal.iter().zip([1.0, 1.0, -5e-4]) {
            assert_relative_eq!(cache.values[s as usize], expected, max_relative = 1e-12);
        }
    }

    /// A modified Cholesky direction is Newton's own where `H` factorises (one
    /// factorisation), and where it does not, a descent direction that differs from Newton's
    /// only along the failing pivot, for one failed attempt and one modified factorisation —
    /// where the ladder climbs a decade per attempt.
    #[test]
    fn a_modified_cholesky_direction_is_newtons_or_changes_the_failing_pivot() {
        const MODIFIED: Modification = Modification::ModifiedCholesky;
        let mut cache = cache_with([[4.0, 1.0, 0.0], [1.0, 3.0, 0.5], [0.0, 0.5, 2.0]]);
        let g = DVector::from_vec(vec![1.0, -2.0, 0.3]);
        let inertia = [0.5; 3];
        let mut stats = StepStats::default();
        let d = cache
            .regularised_direction(&inertia, &g, ADAPTIVE_MU_CAP, MODIFIED, &mut stats)
            .unwrap();
        assert_eq!(stats.numeric_factorizations, 1);
        assert!(!cache.shifted);
        let r = cache.hessian_times(&d).unwrap() + &g;
        assert!(
            r.amax() < 1e-14,
            "Newton's direction: H d = −g, residual {r}"
        );

        // diag(1, 1, −1) with inertia ½: the third pivot of S = 2A is −2, below the floor; it
        // becomes δ s = 1e-2 · 2 = 0.02, i.e. 0.01 in A's units. The modification E d shows
        // in the residual, 101 |g₂| against ‖g‖∞ = 2: within the cap for g₂ = 0.003.
        let mut cache = cache_with([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]);
        let mut stats = StepStats::default();
        let g = DVector::from_vec(vec![1.0, -2.0, 0.003]);
        let d = cache
            .regularised_direction(&inertia, &g, ADAPTIVE_MU_CAP, MODIFIED, &mut stats)
            .unwrap();
        assert_eq!(stats.numeric_factorizations, 2);
        assert!(cache.shifted);
        assert!(d.dot(&g) < 0.0);
        assert_relative_eq!(d[0], -g[0], max_relative = 1e-12);
        assert_relative_eq!(d[1], -g[1], max_relative = 1e-12);
        assert_relative_eq!(d[2], -g[2] / (MODIFIED_PIVOT * 1.0), max_relative = 1e-12);
        // With g₂ = 0.3 the modification outweighs the equation (residual 15 ‖g‖∞): no
        // direction, and `adaptive` projects instead.
        let steep = DVector::from_vec(vec![1.0, -2.0, 0.3]);
        assert!(cache
            .regularised_direction(&inertia, &steep, ADAPTIVE_MU_CAP, MODIFIED, &mut stats)
            .is_none());
        // The ladder climbs through failed attempts instead (on diag(1, 1, −½), so that a rung
        // is clear of the boundary).
        let last = cache.pattern.as_ref().unwrap().diagonal[2] as usize;
        cache.values[last] = -0.5;
        let mut stats = StepStats::default();
        assert!(cache
            .regularised_direction(&inertia, &g, MU_LAST, Modification::Shift, &mut stats)
            .is_some());
        // 0, 1e-8, …, 1e-1 fail (the shift μ max(Hᵢᵢ/mᵢ) mᵢ = μ must exceed ½); 1 works.
        assert_eq!(stats.numeric_factorizations, 10);
    }

    #[test]
    fn subspace_step_minimises_the_model_on_its_plane() {
        let a = [[4.0, 1.0, 0.0], [1.0, 3.0, 0.5], [0.0, 0.5, 0.01]];
        let cache = cache_with(a);
        let av = |v: &DVector<f64>| cache.hessian_times(v).unwrap();
        let g = DVector::from_vec(vec![1.0, -2.0, 0.3]);
        // The shifted direction (A + μI)⁻¹(−g) with μ = 1, damped most along the flat third axis.
        let shifted = nalgebra::Matrix3::new(5.0, 1.0, 0.0, 1.0, 4.0, 0.5, 0.0, 0.5, 1.01);
        let d = DVector::from_column_slice(
            (shifted.try_inverse().unwrap() * -nalgebra::Vector3::new(1.0, -2.0, 0.3)).as_slice(),
        );
        let s = DVector::from_vec(vec![0.1, 0.2, -0.7]);
        let p = cache.subspace_direction(&g, &d, Some(&s)).unwrap();
        // Stationary on span{d, s}: the model gradient g + A p is orthogonal to both.
        let r = &g + av(&p);
        assert!(r.dot(&d).abs() < 1e-12 && r.dot(&s).abs() < 1e-12, "{r}");
        // And it is a better model step than the shifted one.
        let model = |p: &DVector<f64>| g.dot(p) + 0.5 * p.dot(&av(p));
        assert!(model(&p) < model(&d));
        // Without a previous step: the exact line minimiser along d, α = −gᵀd / dᵀAd > 1.
        let q = cache.subspace_direction(&g, &d, None).unwrap();
        let alpha = -g.dot(&d) / d.dot(&av(&d));
        assert!(alpha > 1.0 && (&q - &d * alpha).amax() < 1e-14);
        // An unshifted direction is left alone.
        let plain = NewtonCache {
            shifted: false,
            ..cache_with(a)
        };
        assert_eq!(plain.subspace_direction(&g, &d, Some(&s)), None);
    }

    /// The estimate of the Newton step from a shifted direction is the identity
    /// `d − P⁻¹(Hd + g) = d_N + P⁻¹(P − H)(d − d_N)`, `P = H + μI`: its error is the shifted
    /// direction's, multiplied by `μ P⁻¹`.
    #[test]
    fn a_shifted_directions_newton_estimate_is_second_order_in_the_shift() {
        let a = [[4.0, 1.0, 0.0], [1.0, 3.0, 0.5], [0.0, 0.5, 0.2]];
        let mut cache = cache_with(a);
        let mu = 0.1;
        let pattern = cache.pattern.clone().unwrap();
        let mut shifted = cache.values.clone();
        for &k in &pattern.diagonal {
            shifted[k as usize] += mu;
        }
        let chol = cache.cholesky.as_mut().unwrap();
        assert!(chol.factorize(&pattern.col_ptr, &pattern.row_idx, &shifted));
        let h = nalgebra::Matrix3::from_fn(|i, j| a[i][j]);
        let p = h + nalgebra::Matrix3::identity() * mu;
        let g = nalgebra::Vector3::new(1.0, -2.0, 0.3);
        let newton = -h.try_inverse().unwrap() * g;
        let d = -p.try_inverse().unwrap() * g;
        let mut stats = StepStats::default();
        let estimate = cache
            .shifted_newton_estimate(
                &DVector::from_column_slice(g.as_slice()),
                &DVector::from_column_slice(d.as_slice()),
                &mut stats,
            )
            .unwrap();
        let expected = newton + p.try_inverse().unwrap() * (d - newton) * mu;
        for k in 0..3 {
            assert_relative_eq!(estimate[k], expected[k], max_relative = 1e-10);
        }
        // A real improvement here: the soft third mode is damped by the shift.
        let error = |v: &[f64]| (nalgebra::Vector3::from_column_slice(v) - newton).norm();
        assert!(error(estimate.as_slice()) < 0.5 * error(d.as_slice()));
        assert_eq!(stats.solves, 1);
    }
}
