//! What the minimiser did in one step.

use std::time::Duration;

/// Which convergence criterion ended a step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Criterion {
    /// `‖Δx‖∞ / h < tolerance`
    Step,
    /// `‖∇g‖∞ ≤ gradient_tolerance · ‖∇g(y₀)‖∞`
    Gradient,
    /// explicit rule: nothing to converge
    #[default]
    Explicit,
    /// none: iteration cap or failure
    None,
}

impl Criterion {
    /// Name for files.
    pub fn name(self) -> &'static str {
        match self {
            Criterion::Step => "step",
            Criterion::Gradient => "gradient",
            Criterion::Explicit => "explicit",
            Criterion::None => "none",
        }
    }
}

/// Outcome of a step.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub enum StepStatus {
    /// Converged (or explicit).
    #[default]
    Converged,
    /// Not converged, accepted under the `accept` or `fallback-then-accept` policy; the reason.
    Unconverged(String),
}

impl StepStatus {
    /// `converged` or `unconverged`.
    pub fn name(&self) -> &'static str {
        match self {
            StepStatus::Converged => "converged",
            StepStatus::Unconverged(_) => "unconverged",
        }
    }
}

/// Wall time per stage.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Timings {
    /// gradient and Hessian assembly
    pub assembly: Duration,
    /// numeric (and, when needed, symbolic) factorisation
    pub factorization: Duration,
    /// triangular solves
    pub solve: Duration,
    /// line search
    pub line_search: Duration,
    /// finding and sweeping contact pairs (broad phase and CCD): a part of assembly and line
    /// search, not a stage of its own
    pub contact: Duration,
    /// the whole step
    pub total: Duration,
}

impl Timings {
    /// Every stage by the name files and Python give it (`assembly` → `assembly_ms`), in the
    /// order they are written.
    pub fn stages(&self) -> [(&'static str, Duration); 6] {
        [
            ("assembly", self.assembly),
            ("factorization", self.factorization),
            ("solve", self.solve),
            ("line_search", self.line_search),
            ("total", self.total),
            ("contact", self.contact),
        ]
    }
}

/// One Newton iteration, for convergence studies.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IterationRecord {
    /// `‖∇g(y_k)‖∞` at the start of the iteration, N
    pub gradient_norm: f64,
    /// `‖Δx‖∞ / h` of the Newton step, m/s
    pub step_residual: f64,
    /// accepted step length α
    pub step_length: f64,
    /// `g` after the line search, J
    pub energy: f64,
    /// seconds since the step began, at the end of this iteration
    pub elapsed: f64,
    /// numeric factorisations attempted in this iteration, failed ones included (0 for a
    /// chord step or a reused preconditioner)
    pub factorizations: usize,
    /// relative shift `μ / max_i(H_ii/m_i)` of the matrix the direction was solved with
    /// (the `adaptive` and `exact` strategies' ladder; 0 when unshifted)
    pub shift: f64,
    /// the longest step the line search could try, `min(1, α_CCD, max_step/‖d‖∞)`: below 1
    /// when a barrier's continuous collision check (or `max_step`) cut the step short, so an
    /// accepted `step_length` below it is the line search's backtracking
    pub step_bound: f64,
    /// inner (CG) iterations of this iteration's trust-region solve (0 for a factorised
    /// direction)
    pub inner_iterations: usize,
    /// how this iteration's trust-region solve ended and the radius it had, in the
    /// preconditioner's norm (`None` for a factorised direction; the radius is infinite for
    /// a simulation's first region, before any step has sized it): a run of boundary exits at
    /// a radius that halves and doubles is a step limited by how far its quadratic model holds
    pub trust_region: Option<(super::krylov::Exit, f64)>,
    /// `‖Δx‖∞ / h` of the preconditioned estimate of the exact Newton step, `d − P⁻¹(Hd + ∇g)`,
    /// where the direction passed the step-size test without being an exact Newton step (a
    /// trust-region, shifted or Levenberg–Marquardt direction): the step ends only if this
    /// passes too, so an iteration with `step_residual` below the tolerance and this above it
    /// was not its step's last (`None` where no estimate was needed)
    pub newton_estimate: Option<f64>,
    /// `θ = vᵀHv / vᵀPv` (`< 0`) of the direction of negative curvature along which this
    /// iteration left a converged saddle instead of ending the step
    /// ([`super::SaddlePolicy::Escape`]); its `step_residual` is that of the escape step.
    /// `None` for every other iteration
    pub negative_curvature: Option<f64>,
}

impl IterationRecord {
    /// [`IterationRecord::trust_region`]'s exit as the tables write it
    /// ([`super::krylov::Exit::name`]), empty for a factorised direction.
    pub fn trust_region_exit(&self) -> &'static str {
        self.trust_region.map_or("", |(exit, _)| exit.name())
    }

    /// [`IterationRecord::trust_region`]'s radius as the tables write it, 0 for a factorised
    /// direction.
    pub fn trust_region_radius(&self) -> f64 {
        self.trust_region.map_or(0.0, |(_, radius)| radius)
    }
}

/// Everything counted during one step.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepStats {
    /// step number (1-based)
    pub step: usize,
    /// time at the end of the step, s
    pub time: f64,
    /// outcome
    pub status: StepStatus,
    /// criterion that fired
    pub criterion: Criterion,
    /// Newton directions computed
    pub newton_iterations: usize,
    /// energy evaluations inside line searches
    pub ls_evaluations: usize,
    /// gradient evaluations inside line searches
    pub ls_gradient_evaluations: usize,
    /// symbolic analyses (once per topology)
    pub symbolic_factorizations: usize,
    /// numeric factorisations attempted, failed and regularised retries included
    pub numeric_factorizations: usize,
    /// triangular solves with a factor (a pair each: `L` and `Lᵀ`)
    pub solves: usize,
    /// inner (conjugate-gradient) iterations, never counted as Newton iterations
    pub inner_iterations: usize,
    /// Newton iterations that reused the last factor (chord steps, [`SolverSettings::reuse_factor`](super::SolverSettings::reuse_factor))
    pub reused_factorizations: usize,
    /// quasi-Newton warm-start iterations before Newton, never counted as Newton iterations
    pub warm_start_iterations: usize,
    /// factorisations retried with `H + μM`
    pub regularizations: usize,
    /// iterations of the `adaptive` strategy that fell back to the projected Hessian
    pub projections: usize,
    /// directions that fell back to the gradient
    pub gradient_fallbacks: usize,
    /// directions rejected as not descending
    pub non_descent_directions: usize,
    /// trial points with non-finite energy or gradient (step shrunk)
    pub non_finite_trials: usize,
    /// line searches that failed (then retried with robust Armijo)
    pub line_search_failures: usize,
    /// Newton iterates at which a term stiffened (a barrier's `κ` doubled)
    pub stiffenings: usize,
    /// iterations whose direction passed the step-size test while the preconditioned estimate
    /// of the exact Newton step did not, so the step went on (inexact or shifted directions)
    pub unconfirmed_convergence: usize,
    /// attempts at the step that did not converge and were solved again from the same start
    /// with the other of [`SolverSettings::hessian`](super::SolverSettings::hessian) and
    /// [`SolverSettings::fallback`](super::SolverSettings::fallback) (every other counter
    /// includes their work)
    pub fallbacks: usize,
    /// iterations that left a converged iterate — a saddle of `g`, its Hessian indefinite —
    /// along a direction of negative curvature ([`SolverSettings::saddles`](super::SolverSettings::saddles))
    pub negative_curvature_steps: usize,
    /// whether a Hessian was assembled at all
    pub hessian_assembled: bool,
    /// final `‖Δx‖∞ / h`, m/s
    pub step_residual: f64,
    /// final `‖∇g‖∞`, N
    pub gradient_residual: f64,
    /// total energy (kinetic + potential) after the step, J
    pub energy: f64,
    /// per-stage wall time
    pub timings: Timings,
    /// per-iteration history (if requested)
    pub history: Vec<IterationRecord>,
    /// per-iteration, per-term model fidelity of the accepted steps (if requested:
    /// [`super::SolverSettings::record_model_fidelity`])
    pub model_fidelity: Vec<super::IterationFidelity>,
}

impl StepStats {
    /// Every counter of the step by its field name, in the order `stats.csv` and Python's
    /// statistics list them: the one list both are written from.
    pub fn counts(&self) -> [(&'static str, usize); 19] {
        [
            ("newton_iterations", self.newton_iterations),
            ("ls_evaluations", self.ls_evaluations),
            ("ls_gradient_evaluations", self.ls_gradient_evaluations),
            ("symbolic_factorizations", self.symbolic_factorizations),
            ("numeric_factorizations", self.numeric_factorizations),
            ("solves", self.solves),
            ("inner_iterations", self.inner_iterations),
            ("reused_factorizations", self.reused_factorizations),
            ("warm_start_iterations", self.warm_start_iterations),
            ("regularizations", self.regularizations),
            ("projections", self.projections),
            ("gradient_fallbacks", self.gradient_fallbacks),
            ("non_descent_directions", self.non_descent_directions),
            ("non_finite_trials", self.non_finite_trials),
            ("line_search_failures", self.line_search_failures),
            ("stiffenings", self.stiffenings),
            ("unconfirmed_convergence", self.unconfirmed_convergence),
            ("fallbacks", self.fallbacks),
            ("negative_curvature_steps", self.negative_curvature_steps),
        ]
    }

    /// Adds the work of an earlier attempt at the same step: its counters, its stage
    /// timings (not `total`, which the step measures as a whole) and its history, which
    /// goes first.
    pub fn absorb(&mut self, earlier: StepStats) {
        let (mine, theirs) = (self.counts(), earlier.counts());
        // Field by field in `counts`' order: one more counter there fails to compile here.
        let [newton_iterations, ls_evaluations, ls_gradient_evaluations, symbolic_factorizations, numeric_factorizations, solves, inner_iterations, reused_factorizations, warm_start_iterations, regularizations, projections, gradient_fallbacks, non_descent_directions, non_finite_trials, line_search_failures, stiffenings, unconfirmed_convergence, fallbacks, negative_curvature_steps] =
            std::array::from_fn(|i| mine[i].1 + theirs[i].1);
        *self = StepStats {
            newton_iterations,
            ls_evaluations,
            ls_gradient_evaluations,
            symbolic_factorizations,
            numeric_factorizations,
            solves,
            inner_iterations,
            reused_factorizations,
            warm_start_iterations,
            regularizations,
            projections,
            gradient_fallbacks,
            non_descent_directions,
            non_finite_trials,
            line_search_failures,
            stiffenings,
            unconfirmed_convergence,
            fallbacks,
            negative_curvature_steps,
            hessian_assembled: self.hessian_assembled || earlier.hessian_assembled,
            timings: Timings {
                assembly: self.timings.assembly + earlier.timings.assembly,
                factorization: self.timings.factorization + earlier.timings.factorization,
                solve: self.timings.solve + earlier.timings.solve,
                line_search: self.timings.line_search + earlier.timings.line_search,
                contact: self.timings.contact + earlier.timings.contact,
                total: self.timings.total,
            },
            history: [earlier.history, std::mem::take(&mut self.history)].concat(),
            model_fidelity: [
                earlier.model_fidelity,
                std::mem::take(&mut self.model_fidelity),
            ]
            .concat(),
            ..std::mem::take(self)
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `absorb` adds every counter into its own field: with counter `i` of `counts` set to
    /// `i + 1` in both attempts, each comes out as `2 (i + 1)` (a sum written to the wrong
    /// field, or a field `counts` lists twice, fails), the step and total time stay the later
    /// attempt's, stage times add, and the earlier attempt's history goes first.
    #[test]
    fn absorbing_an_earlier_attempt_adds_each_counter_to_itself() {
        let record = |energy| IterationRecord {
            gradient_norm: 1.0,
            step_residual: 1.0,
            step_length: 1.0,
            energy,
            elapsed: 0.0,
            factorizations: 1,
            shift: 0.0,
            step_bound: 1.0,
            inner_iterations: 0,
            trust_region: None,
            newton_estimate: None,
            negative_curvature: None,
        };
        let mut s = StepStats {
            step: 7,
            newton_iterations: 1,
            ls_evaluations: 2,
            ls_gradient_evaluations: 3,
            symbolic_factorizations: 4,
            numeric_factorizations: 5,
            solves: 6,
            inner_iterations: 7,
            reused_factorizations: 8,
            warm_start_iterations: 9,
            regularizations: 10,
            projections: 11,
            gradient_fallbacks: 12,
            non_descent_directions: 13,
            non_finite_trials: 14,
            line_search_failures: 15,
            stiffenings: 16,
            unconfirmed_convergence: 17,
            fallbacks: 18,
            negative_curvature_steps: 19,
            ..Default::default()
        };
        assert!(s.counts().iter().enumerate().all(|(i, &(_, c))| c == i + 1));
        s.timings.assembly = Duration::from_millis(3);
        s.timings.total = Duration::from_millis(10);
        let mut earlier = s.clone();
        earlier.step = 1;
        earlier.timings.total = Duration::from_millis(99);
        earlier.history = vec![record(1.0)];
        s.history = vec![record(2.0)];
        s.absorb(earlier);
        assert!(s
            .counts()
            .iter()
            .enumerate()
            .all(|(i, &(_, c))| c == 2 * (i + 1)));
        assert_eq!(s.step, 7);
        assert_eq!(s.timings.assembly, Duration::from_millis(6));
        assert_eq!(s.timings.total, Duration::from_millis(10));
        let energies: Vec<f64> = s.history.iter().map(|r| r.energy).collect();
        assert_eq!(energies, [1.0, 2.0]);
    }
}
