//! The minimiser of the incremental potential: Newton–Raphson with a line search.
//!
//! Each iteration at `y_k`:
//! 1. assemble `∇g(y_k)` and the sparse Hessian `H_k = M/(c h²) + ∇²E(y_k)` over the free DOFs
//!    ([`assembly`]), projected per element, exact, or exact when it factorises
//!    ([`HessianStrategy`]);
//! 2. solve `H_k d = −∇g(y_k)` with a sparse Cholesky whose symbolic analysis is reused for as
//!    long as the topology holds ([`linear`]); if the factorisation fails, regularise
//!    `H_k + μ M` with `μ` growing ×10, and as a last resort use the mass-scaled gradient
//!    direction `d = −c h² M⁻¹ ∇g`; any `d` with `dᵀ∇g ≥ 0` is rejected;
//! 3. search along `d` ([`LineSearchKind`]), starting from the largest step the energy terms
//!    allow (barrier filters) and the optional displacement cap;
//! 4. stop when the Newton step, mapped onto `xⁿ⁺¹` and divided by `h`, satisfies
//!    `‖Δx‖∞ / h < tolerance` (m/s: the IPC criterion), or when the gradient has fallen to
//!    `gradient_tolerance · ‖∇g(y₀)‖∞` — [`Criterion`] says which fired — or at the iteration cap;
//!    a trust-region step the step test would end where `H` may be indefinite is first told
//!    from a saddle, and leaves one along negative curvature ([`SaddlePolicy`]).
//!
//! [`Newton`] implements argmin's `Solver` trait; [`StepStats`] counts everything it does.
//!
//! Reference: J. Nocedal and S. J. Wright, *Numerical Optimization*, 2nd ed., Springer 2006
//! (ch. 3 line searches, ch. 6 Newton with Hessian modification); M. Li et al., *Incremental
//! Potential Contact*, ACM TOG 39(4), 2020 (the step criterion).

pub mod assembly;
mod fidelity;
mod incremental_potential;
pub mod krylov;
mod levenberg;
mod line_search;
pub mod linear;
mod modified_ldlt;
mod negative_curvature;
mod newton;
pub mod ordering;
mod stats;
mod supernodal;
mod trust_region;
mod warm_start;

pub use crate::energy::HessianMode;

/// Which Hessian Newton factorises.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum HessianStrategy {
    /// Every element projected to PSD: always positive definite, but only linearly convergent
    /// while elements (compressed springs) are clamped.
    Projected,
    /// The true Hessian; when it is indefinite, modified by [`Modification`], never projected:
    /// the modified Cholesky factor until a step rejects one (it changed more than the
    /// equation it solves), then `H + μM` with μ growing ×10 for the rest of that step — or
    /// that shift throughout under `modification = "shift"`.
    Exact,
    /// The true Hessian when it factorises (after small shifts), the projected one when it does
    /// not (default). The README's speed section has the measured iterations of each.
    #[default]
    Adaptive,
    /// The true Hessian in a trust region: Steihaug–Toint conjugate gradients preconditioned by
    /// a Cholesky factor of the projected Hessian, refactorised only when the inner iterations
    /// exceed [`SolverSettings::refactor_after`]; negative curvature is followed, not shifted
    /// away.
    TrustRegion,
    /// The true Hessian plus `λ M/(c h²)`, `λ` driven by the ratio of actual to predicted
    /// decrease and kept across iterations and steps (Levenberg–Marquardt).
    Levenberg,
    /// The true Hessian when it factorises unshifted, the projected one when it does not —
    /// and, once the true one has failed, the projected one until a full step is accepted
    /// (progressively projected Newton): no shift ever damps a direction, no iteration pays
    /// for a factorisation that is known to fail, and near a minimum (where `∇²g` is positive
    /// definite) Newton is exact and converges quadratically.
    Progressive,
}

impl HessianStrategy {
    /// Every strategy.
    pub const ALL: [HessianStrategy; 6] = [
        HessianStrategy::Projected,
        HessianStrategy::Exact,
        HessianStrategy::Adaptive,
        HessianStrategy::TrustRegion,
        HessianStrategy::Levenberg,
        HessianStrategy::Progressive,
    ];

    /// Scene-file name.
    pub fn name(self) -> &'static str {
        match self {
            HessianStrategy::Projected => "projected",
            HessianStrategy::Exact => "exact",
            HessianStrategy::Adaptive => "adaptive",
            HessianStrategy::TrustRegion => "trust-region",
            HessianStrategy::Levenberg => "levenberg-marquardt",
            HessianStrategy::Progressive => "progressive",
        }
    }

    /// Parses a scene-file name ([`HessianStrategy::name`]).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    /// [`HessianStrategy::from_name`], or an error naming `setting` and the choices.
    pub fn parse(name: &str, setting: &str) -> Result<Self, ModelError> {
        Self::from_name(name).ok_or_else(|| {
            let names = Self::ALL.map(Self::name);
            unknown_name(setting, "Hessian strategy", name, &names)
        })
    }

    /// A [`SolverSettings::fallback`]: `none` or a strategy's name, or an error naming
    /// `setting` and the choices.
    pub fn parse_fallback(name: &str, setting: &str) -> Result<Option<Self>, ModelError> {
        if name == "none" {
            return Ok(None);
        }
        Self::from_name(name).map(Some).ok_or_else(|| {
            let mut names = vec!["none"];
            names.extend(Self::ALL.map(Self::name));
            unknown_name(setting, "fallback strategy", name, &names)
        })
    }
}
pub use fidelity::{model_fidelity, IterationFidelity, TermFidelity};
pub use incremental_potential::IncrementalPotential;
pub use line_search::LineSearchKind;
pub use linear::{Parallelism, Precision};
pub use newton::{Failure, Newton, NewtonCache};
pub use stats::{Criterion, IterationRecord, StepStats, StepStatus, Timings};

use crate::error::{unknown_name, ModelError};
use crate::io::Num;

/// How the solver filters element Hessians when it asks for a positive semi-definite one
/// (the `projected` strategy, the `adaptive` fallback, the `trust-region` preconditioner).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Filter {
    /// Negative element eigenvalues clamped to zero ([`HessianMode::Projected`], default).
    #[default]
    Clamp,
    /// Element eigenvalues replaced by their absolute values ([`HessianMode::Absolute`]).
    Absolute,
}

impl Filter {
    /// Every filter.
    pub const ALL: [Filter; 2] = [Filter::Clamp, Filter::Absolute];

    /// The scene-file name: `clamp` or `absolute`.
    pub fn name(self) -> &'static str {
        match self {
            Filter::Clamp => "clamp",
            Filter::Absolute => "absolute",
        }
    }

    /// The per-term mode it asks for.
    pub fn mode(self) -> HessianMode {
        match self {
            Filter::Clamp => HessianMode::Projected,
            Filter::Absolute => HessianMode::Absolute,
        }
    }

    /// Parses a scene-file name, or an error naming `setting` and the choices.
    pub fn parse(name: &str, setting: &str) -> Result<Self, ModelError> {
        Self::ALL
            .into_iter()
            .find(|f| f.name() == name)
            .ok_or_else(|| unknown_name(setting, "filter", name, &Self::ALL.map(Self::name)))
    }
}

/// The matrix whose Cholesky factor preconditions the `trust-region` strategy's inner solves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Preconditioner {
    /// The Hessian with every element filtered to PSD (by [`SolverSettings::filter`]):
    /// positive definite by construction, so it never fails to factorise.
    Projected,
    /// The exact Hessian plus the smallest shift `μ max(Hᵢᵢ/mᵢ) M` (μ from a ladder ×10,
    /// starting a tenth below the last that worked) that factorises: closer to the Hessian,
    /// at the price of failed factorisations where it is indefinite.
    Shifted,
    /// The exact Hessian when it factorises unshifted — then `P = H`, CG converges in one
    /// iteration and the step is Newton's — the projected one (in
    /// [`SolverSettings::preconditioner_precision`]) when it does not: one attempt, in f64,
    /// per refactorisation. An attempt on an indefinite matrix stops at its first
    /// non-positive pivot, so it costs part of a factorisation; it is counted as one. The
    /// default since 2026-12-17: with the mixed tension, 3–6 % less total time than
    /// `projected` on issue 10's scenes in two alternating rounds, every verdict kept.
    #[default]
    Exact,
}

impl Preconditioner {
    /// Every preconditioner.
    pub const ALL: [Preconditioner; 3] = [
        Preconditioner::Projected,
        Preconditioner::Shifted,
        Preconditioner::Exact,
    ];

    /// The scene-file name: `projected`, `shifted` or `exact`.
    pub fn name(self) -> &'static str {
        match self {
            Preconditioner::Projected => "projected",
            Preconditioner::Shifted => "shifted",
            Preconditioner::Exact => "exact",
        }
    }

    /// Parses a scene-file name, or an error naming `setting` and the choices.
    pub fn parse(name: &str, setting: &str) -> Result<Self, ModelError> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == name)
            .ok_or_else(|| {
                unknown_name(setting, "preconditioner", name, &Self::ALL.map(Self::name))
            })
    }
}

/// Which element forces the geometric stiffness of springs and membranes uses (the
/// formulation of the Newton system).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Tension {
    /// The forces at the iterate, `k (ℓ(x) − L)` and `S(x)`: Newton's method on `g` itself.
    Primal,
    /// The mixed formulation: each spring's tension and each membrane triangle's stress is an
    /// unknown of its own, eliminated from the Newton system, so the geometric stiffness
    /// (`σ/ℓ (I − u uᵀ)` of a spring, `δF S` of a triangle) uses the force carried from the
    /// last iterate — moved to its linearised value (`k (ℓ − L + u·dx)`, `S(G + δG)`) along
    /// each accepted step — and, from the second step on, from the last step's converged
    /// force. `g`, its gradient, the line search and the converged step are the primal ones;
    /// near the solution the carried forces tend to the primal ones and the convergence is
    /// Newton's. Where a step turns stiff springs or triangles, the primal force counts the
    /// straight step's spurious stretch `O(‖dx‖²/ℓ)` times the stiffness; the carried one does
    /// not. Springs of a step still unconverged after 8 iterations (buckling, where bending a
    /// compressed spring out of line relieves it, as only the primal tension knows) take the
    /// primal tension for the rest; membranes keep their stress (on `stiff-cloth-1000` a
    /// switch to the primal stress after 8 or 16 iterations leaves steps unconverged). The
    /// default: by issue 10's rule the least total time on its scenes, every stability
    /// verdict kept, and the only formulation under which the defaults converge on
    /// `stiff-cloth-1000` (measured 2026-12-17; see the README).
    #[default]
    Mixed,
}

impl Tension {
    /// Both formulations.
    pub const ALL: [Tension; 2] = [Tension::Primal, Tension::Mixed];

    /// The scene-file name: `primal` or `mixed`.
    pub fn name(self) -> &'static str {
        match self {
            Tension::Primal => "primal",
            Tension::Mixed => "mixed",
        }
    }

    /// Parses a scene-file name, or an error naming `setting` and the choices.
    pub fn parse(name: &str, setting: &str) -> Result<Self, ModelError> {
        Self::ALL
            .into_iter()
            .find(|t| t.name() == name)
            .ok_or_else(|| unknown_name(setting, "tension", name, &Self::ALL.map(Self::name)))
    }
}

/// How an indefinite Hessian is modified into a positive definite one when the strategy
/// solves with the exact Hessian (`adaptive`, `exact`; Nocedal and Wright, *Numerical
/// Optimization*, §3.4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Modification {
    /// `H + μ max(Hᵢᵢ/mᵢ) M` with the smallest μ of a ×10 ladder that factorises, starting a
    /// decade below the last climb's: every DOF is damped alike, and each failed rung costs a
    /// factorisation attempt.
    Shift,
    /// Where `H` does not factorise, a modified Cholesky factorisation instead of the ladder:
    /// `S = W^{-1/2} H W^{-1/2}` (`W` the inertia `M/(c h²)`, so every DOF's inertia is 1)
    /// is factorised as `L D Lᵀ` by Gill, Murray and Wright's rule, every pivot
    /// `≤ min(½, 10⁻⁵ s)` replaced by `10⁻² s` (`s = max Sᵢᵢ`) and every pivot raised to
    /// bound `L`'s entries ([`linear::SparseCholesky::factorize_modified`]): `H` is changed
    /// only at the pivots that fail or would make the elimination grow, for one failed
    /// attempt and one modified factorisation. A modified factor that changed more than the
    /// equation it solves (`‖E d‖∞ > ‖∇g‖∞`) is rejected: `adaptive` then projects, and for
    /// the rest of the step projects at once (the projected Hessian alone, neither the exact
    /// one nor its attempt); `exact` climbs the ladder for the rest of the step. In
    /// `adaptive`, only until a stalled trust region hands a step back (then the ladder). The
    /// default since 2026-12-24: the least time over issue 10's seven scenes among the
    /// variants that keep every stability verdict (README *Choosing the default* has the
    /// figures).
    #[default]
    ModifiedCholesky,
    /// No modification of the exact Hessian at all (`adaptive` only): where `H` does not
    /// factorise, the projected Hessian at once — one failed attempt, then the projected
    /// assembly's factorisation, no shift and no modified factor — and for the rest of the
    /// step before the hand-over the projected Hessian alone. After a stalled trust region
    /// hands a step back, the shift ladder, as under `modified-cholesky`. Fewer
    /// factorisations per step than the default where buckling makes `H` indefinite, at the
    /// cost of a few iterations and of margin to the iteration cap on the hardest buckling
    /// steps (README *Choosing the default*). A fallback strategy other than `adaptive` takes
    /// the default modification in its place ([`SolverSettings::with_strategy`]).
    Project,
}

impl Modification {
    /// Every modification.
    pub const ALL: [Modification; 3] = [
        Modification::Shift,
        Modification::ModifiedCholesky,
        Modification::Project,
    ];

    /// The scene-file name: `shift`, `modified-cholesky` or `project`.
    pub fn name(self) -> &'static str {
        match self {
            Modification::Shift => "shift",
            Modification::ModifiedCholesky => "modified-cholesky",
            Modification::Project => "project",
        }
    }

    /// Parses a scene-file name, or an error naming `setting` and the choices.
    pub fn parse(name: &str, setting: &str) -> Result<Self, ModelError> {
        Self::ALL
            .into_iter()
            .find(|m| m.name() == name)
            .ok_or_else(|| unknown_name(setting, "modification", name, &Self::ALL.map(Self::name)))
    }

    /// Whether a solve with strategy `hessian` can take this modification: `project` only
    /// under `adaptive`, the others under any strategy (where one that never modifies ignores
    /// them).
    pub fn acts_under(self, hessian: HessianStrategy) -> bool {
        self != Modification::Project || hessian == HessianStrategy::Adaptive
    }
}

/// What to do with a step whose Newton iteration did not converge.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum UnconvergedPolicy {
    /// Solve the step again with [`SolverSettings::fallback`] (if one is set); if that does
    /// not converge either, stop the simulation with [`crate::StepError::NotConverged`]
    /// (default).
    #[default]
    Error,
    /// Keep the configured strategy's last iterate, warn, and mark the step in its statistics
    /// ([`StepStatus::Unconverged`]). No second attempt: the iterate a cap leaves is the
    /// answer (linearised backward Euler is one iteration, a tolerance study's capped rows
    /// and `optistep bench` report it).
    Accept,
    /// Solve the step again with [`SolverSettings::fallback`], as [`UnconvergedPolicy::Error`]
    /// does; if that does not converge either, keep the fallback's last iterate and mark the
    /// step, as [`UnconvergedPolicy::Accept`] does — a long run that must not stop still gets
    /// the rescue. The fallback's iterate, not the better of the two: the carried forces of
    /// the mixed formulation have moved along the fallback's path, and belong to its iterate.
    FallbackThenAccept,
}

impl UnconvergedPolicy {
    /// Every policy, in the order the scene-file reference lists them.
    pub const ALL: [UnconvergedPolicy; 3] = [
        UnconvergedPolicy::Error,
        UnconvergedPolicy::Accept,
        UnconvergedPolicy::FallbackThenAccept,
    ];

    /// `error`, `accept` or `fallback-then-accept`.
    pub fn name(self) -> &'static str {
        match self {
            UnconvergedPolicy::Error => "error",
            UnconvergedPolicy::Accept => "accept",
            UnconvergedPolicy::FallbackThenAccept => "fallback-then-accept",
        }
    }

    /// Parses a policy's [`UnconvergedPolicy::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// [`UnconvergedPolicy::from_name`], or an error naming `setting` and the choices.
    pub fn parse(name: &str, setting: &str) -> Result<Self, ModelError> {
        Self::from_name(name)
            .ok_or_else(|| unknown_name(setting, "policy", name, &Self::ALL.map(Self::name)))
    }

    /// Whether a step this policy would not stop on is solved again by the fallback.
    pub fn tries_fallback(self) -> bool {
        self != UnconvergedPolicy::Accept
    }
}

/// What a converged step does where it may have stopped at a saddle of `g`.
///
/// The step-size test certifies a stationary point; a trust-region step whose CG converged
/// with a preconditioner that is not a factor of the unshifted Hessian `H` (it failed to
/// factorise) may have stopped at a saddle — a compressed cloth whose buckling modes the
/// gradient, by symmetry, does not see. Directions that are exact or shifted Newton solves
/// are not checked (their factorisation already says whether `H` is positive definite).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum SaddlePolicy {
    /// Factorise `H` at such a step: positive definite, the step ends (and the factor
    /// preconditions the next); indefinite, the most negative curvature of `(H, P)` is found
    /// by Lanczos and the step goes on from a point along it where `g` is lower (at most three
    /// times a step). Default.
    #[default]
    Escape,
    /// End the step at any point the test certifies, saddle or not.
    Accept,
}

impl SaddlePolicy {
    /// Every policy, in the order the scene-file reference lists them.
    pub const ALL: [SaddlePolicy; 2] = [SaddlePolicy::Escape, SaddlePolicy::Accept];

    /// `escape` or `accept`.
    pub fn name(self) -> &'static str {
        match self {
            SaddlePolicy::Escape => "escape",
            SaddlePolicy::Accept => "accept",
        }
    }

    /// Parses a policy's [`SaddlePolicy::name`], or an error naming `setting` and the choices.
    pub fn parse(name: &str, setting: &str) -> Result<Self, ModelError> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == name)
            .ok_or_else(|| unknown_name(setting, "policy", name, &Self::ALL.map(Self::name)))
    }
}

/// Where Newton starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum InitialGuess {
    /// `y₀ = ŷ`, the inertial predictor (default).
    #[default]
    Predictor,
    /// `y₀ = ŷ + c h² g` with `g` the gravity of the scene, if any (the benchmark cloth's guess
    /// `x + h v + h² g` for backward Euler).
    PredictorWithGravity,
    /// `y₀ = xⁿ`: no motion, often better for very stiff problems, where the inertial
    /// predictor compresses springs that the step must then undo.
    Previous,
    /// `y₀ = ŷ + (y*ₙ₋₁ − ŷₙ₋₁)`: the predictor plus the previous step's correction to its
    /// own predictor — for smooth motion the force's effect, `c h² M⁻¹ f`, lagged one step
    /// (the first step uses the predictor with gravity).
    Extrapolated,
}

impl InitialGuess {
    /// Every guess.
    pub const ALL: [InitialGuess; 4] = [
        InitialGuess::Predictor,
        InitialGuess::PredictorWithGravity,
        InitialGuess::Previous,
        InitialGuess::Extrapolated,
    ];

    /// The scene-file name.
    pub fn name(self) -> &'static str {
        match self {
            InitialGuess::Predictor => "predictor",
            InitialGuess::PredictorWithGravity => "predictor-with-gravity",
            InitialGuess::Previous => "previous",
            InitialGuess::Extrapolated => "extrapolated",
        }
    }

    /// Parses a scene-file name, or an error naming `setting` and the choices.
    pub fn parse(name: &str, setting: &str) -> Result<Self, ModelError> {
        Self::ALL
            .into_iter()
            .find(|g| g.name() == name)
            .ok_or_else(|| unknown_name(setting, "initial guess", name, &Self::ALL.map(Self::name)))
    }
}

/// Solver settings. Public fields, documented with defaults and units.
///
/// ```
/// use optistep::solver::{SolverSettings, LineSearchKind};
/// let s = SolverSettings { line_search: LineSearchKind::MoreThuente, ..Default::default() };
/// assert!(s.validate().is_ok());
/// assert!(SolverSettings { tolerance: -1.0, ..s }.validate().is_err());
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct SolverSettings {
    /// line search (default `robust-armijo`)
    pub line_search: LineSearchKind,
    /// step criterion `‖Δx‖∞ / h < tolerance`, m/s (default 1e-6)
    pub tolerance: f64,
    /// gradient criterion `‖∇g‖∞ ≤ gradient_tolerance · ‖∇g(y₀)‖∞`, relative (default 1e-12)
    pub gradient_tolerance: f64,
    /// Newton iteration cap per step (default 100)
    pub max_iterations: usize,
    /// Hessian strategy (default adaptive)
    pub hessian: HessianStrategy,
    /// policy for a step that does not converge (default error)
    pub on_unconverged: UnconvergedPolicy,
    /// cap on the first trial displacement `‖α d‖∞`, m (default none)
    pub max_step: Option<f64>,
    /// keep the per-iteration history in [`StepStats::history`] (default false)
    pub record_history: bool,
    /// record each accepted iteration's per-term model fidelity in
    /// [`StepStats::model_fidelity`] ([`model_fidelity`]; default false: it costs a gradient
    /// and a Hessian quadratic form per term and iteration)
    pub record_model_fidelity: bool,
    /// threads of the factorisations and solves (default every core; the result does not
    /// depend on it)
    pub parallelism: Parallelism,
    /// Newton's starting point (default the predictor)
    pub initial_guess: InitialGuess,
    /// `trust-region`: inner iterations with a reused factor before it is refactorised
    /// (default 10)
    pub refactor_after: usize,
    /// `trust-region`: the smallest forcing term of the inner solves, relative, in
    /// `(0, 0.1]` — 0.1 is the largest forcing term (default 1e-3)
    pub inner_tolerance: f64,
    /// how element Hessians are made positive semi-definite when the strategy asks for it
    /// (default clamp)
    pub filter: Filter,
    /// L-BFGS iterations with the terms' constant rest stiffness before Newton (0: none)
    pub warm_start: usize,
    /// After a full Newton step, up to this many further iterations reuse its factor (chord
    /// steps: `d = −F⁻¹∇g`, one solve each instead of an assembly and a factorisation; 0: none)
    pub reuse_factor: usize,
    /// `trust-region`: the matrix factorised as preconditioner (default exact)
    pub preconditioner: Preconditioner,
    /// `trust-region` (and `adaptive`'s hand-over to it): the arithmetic of the projected
    /// preconditioner's factorisation (default single). `single` halves the memory traffic of
    /// the factorisation and of the one solve per CG iteration; CG still runs on the f64
    /// Hessian, so only the preconditioner is rounded. Only where a cheap bound proves f32
    /// resolves the matrix (`κ ≤ 1e6`); f64 otherwise, and always for `shifted`.
    pub preconditioner_precision: Precision,
    /// `adaptive`: after this many Newton iterations in one step, the rest of the step takes
    /// `trust-region` directions (its preconditioner and budgets apply). `None`: the default,
    /// [`TRUST_REGION_AFTER`]; `Some(0)`: never. Only `adaptive` hands over: `Some(k > 0)`
    /// with another strategy is an error.
    pub trust_region_after: Option<usize>,
    /// `adaptive`: after a stalled trust region hands a step back to line-search Newton, the
    /// Armijo test compares with Zhang and Hager's average of the `g` values since, weighted
    /// by this `η ∈ [0, 1]` (default 0: the monotone test; `robust-armijo` only). The tail of
    /// a buckling step without contact follows a curved valley whose full Newton steps end
    /// slightly up its wall, where the monotone test halves every second one and `η = 0.85`
    /// takes them; where contact shapes the tail the steps it takes uphill are followed by many
    /// short ones (the README's *Choosing the default*), so it is not the default. A weight
    /// `> 0` where it cannot act — another strategy, `trust_region_after = 0`, another line
    /// search — is an error.
    pub nonmonotone: f64,
    /// fill-reducing ordering of the factorisations (default approximate minimum degree)
    pub ordering: ordering::Ordering,
    /// the tension in the springs' geometric stiffness (default mixed)
    pub tension: Tension,
    /// `adaptive`, `exact`: how an indefinite Hessian is made positive definite (default
    /// modified-cholesky; `project`, `adaptive` only, is an error with another strategy, and a
    /// [`SolverSettings::fallback`] other than `adaptive` takes the default in its place)
    pub modification: Modification,
    /// The strategy a step is solved again with, from the same start and with its carried
    /// forces dropped, when [`SolverSettings::hessian`] does not converge it (iteration cap,
    /// failed line search) under [`UnconvergedPolicy::Error`] and
    /// [`UnconvergedPolicy::FallbackThenAccept`]; the one that converged a step goes first at
    /// the next. `None`, the configured strategy itself, or the `accept` policy (where the
    /// iterate the cap leaves is the answer): no second attempt. Default
    /// [`HessianStrategy::Progressive`]: membranes stiffer than `stiff-cloth-1000`, where
    /// `adaptive`'s shifted steps stall at the first step, converge with it.
    pub fallback: Option<HessianStrategy>,
    /// What a converged trust-region step does where its Hessian may be indefinite (its
    /// preconditioner is not a factor of `H`): [`SaddlePolicy::Escape`] (default) tells a
    /// minimiser from a saddle and leaves a saddle along negative curvature.
    pub saddles: SaddlePolicy,
}

impl Default for SolverSettings {
    fn default() -> Self {
        Self {
            line_search: LineSearchKind::RobustArmijo,
            tolerance: 1e-6,
            gradient_tolerance: 1e-12,
            max_iterations: 100,
            hessian: HessianStrategy::Adaptive,
            on_unconverged: UnconvergedPolicy::Error,
            max_step: None,
            record_history: false,
            record_model_fidelity: false,
            parallelism: Parallelism::default(),
            initial_guess: InitialGuess::Predictor,
            refactor_after: 10,
            inner_tolerance: 1e-3,
            filter: Filter::Clamp,
            warm_start: 0,
            reuse_factor: 0,
            trust_region_after: None,
            nonmonotone: 0.0,
            preconditioner: Preconditioner::Exact,
            preconditioner_precision: Precision::Single,
            ordering: ordering::Ordering::Amd,
            tension: Tension::Mixed,
            modification: Modification::ModifiedCholesky,
            fallback: Some(HessianStrategy::Progressive),
            saddles: SaddlePolicy::Escape,
        }
    }
}

/// `adaptive`'s default hand-over to the trust region, in Newton iterations per step. Chosen by
/// issue 10's rule (least total time over the benchmark cloth at N = 32, 64, 81 and both
/// spheres at 48², every stability verdict kept), measured 2026-12-16: 2 and 3 hit the cap at
/// N = 64, 6 took more factorisations than 4 (12.8 against 12.0 per step at N = 64).
pub const TRUST_REGION_AFTER: usize = 4;

impl SolverSettings {
    /// Newton iterations after which a step hands over to the trust region (0: never): the
    /// setting or its default for `adaptive`, 0 for every other strategy.
    pub fn handover_after(&self) -> usize {
        match self.hessian {
            HessianStrategy::Adaptive => self.trust_region_after.unwrap_or(TRUST_REGION_AFTER),
            _ => 0,
        }
    }

    /// These settings for a solve with `hessian` in place of [`SolverSettings::hessian`] (a
    /// [`SolverSettings::fallback`] attempt, a row of `study line-search`): the strategy set,
    /// and [`Modification::Project`], which only `adaptive` can take, replaced by the default
    /// modification for any other strategy.
    pub fn with_strategy(&self, hessian: HessianStrategy) -> SolverSettings {
        SolverSettings {
            hessian,
            modification: if self.modification.acts_under(hessian) {
                self.modification
            } else {
                Modification::default()
            },
            ..self.clone()
        }
    }

    /// Why [`SolverSettings::nonmonotone`] cannot act under these settings (the setting that
    /// rules out a robust-armijo tail handed back by `adaptive`'s trust region), or `None`
    /// where it can.
    pub(crate) fn nonmonotone_inert(&self) -> Option<String> {
        if self.hessian != HessianStrategy::Adaptive {
            Some(format!("hessian = \"{}\"", self.hessian.name()))
        } else if self.handover_after() == 0 {
            Some("trust_region_after = 0 (no trust region to hand a step back)".into())
        } else if self.line_search != LineSearchKind::RobustArmijo {
            Some(format!("line_search = \"{}\"", self.line_search.name()))
        } else {
            None
        }
    }

    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |setting: &str, problem: String| {
            Err(ModelError::Setting {
                setting: setting.into(),
                problem,
            })
        };
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return bad(
                "solver.tolerance",
                format!("must be finite and > 0 m/s, got {}", Num(self.tolerance)),
            );
        }
        if !(self.gradient_tolerance.is_finite() && self.gradient_tolerance >= 0.0) {
            return bad(
                "solver.gradient_tolerance",
                format!(
                    "must be finite and >= 0, got {}",
                    Num(self.gradient_tolerance)
                ),
            );
        }
        if self.max_iterations == 0 {
            return bad("solver.max_iterations", "must be > 0, got 0".into());
        }
        if self.refactor_after == 0 {
            return bad("solver.refactor_after", "must be > 0, got 0".into());
        }
        // The floor of the forcing term, which never exceeds `ETA_MAX`: a larger floor would
        // make the forcing term's range empty.
        if !(self.inner_tolerance.is_finite()
            && self.inner_tolerance > 0.0
            && self.inner_tolerance <= trust_region::ETA_MAX)
        {
            return bad(
                "solver.inner_tolerance",
                format!(
                    "must be in (0, {}] (the largest forcing term), got {}",
                    Num(trust_region::ETA_MAX),
                    Num(self.inner_tolerance)
                ),
            );
        }
        if self.trust_region_after.is_some_and(|k| k > 0)
            && self.hessian != HessianStrategy::Adaptive
        {
            return bad(
                "solver.trust_region_after",
                format!(
                    "hands `adaptive` over to the trust region; it does nothing with hessian = \"{}\"",
                    self.hessian.name()
                ),
            );
        }
        if !(0.0..=1.0).contains(&self.nonmonotone) {
            return bad(
                "solver.nonmonotone",
                format!(
                    "the weight of the non-monotone average must be in [0, 1], got {}",
                    Num(self.nonmonotone)
                ),
            );
        }
        // Like `nonmonotone`: a choice that could never act as named is an error.
        if !self.modification.acts_under(self.hessian) {
            return bad(
                "solver.modification",
                format!(
                    "\"project\" takes the projected Hessian where `adaptive` would modify the exact one; hessian = \"{}\" cannot (use \"shift\" or \"modified-cholesky\")",
                    self.hessian.name()
                ),
            );
        }
        // Like `trust_region_after`: a weight that could never act is an error, not a no-op.
        if self.nonmonotone > 0.0 {
            if let Some(why) = self.nonmonotone_inert() {
                return bad(
                    "solver.nonmonotone",
                    format!(
                        "acts in the robust-armijo tail `adaptive`'s stalled trust region hands back; it does nothing with {why}"
                    ),
                );
            }
        }
        if let Some(m) = self.max_step {
            if !(m.is_finite() && m > 0.0) {
                return bad(
                    "solver.max_step",
                    format!("must be finite and > 0 m, got {}", Num(m)),
                );
            }
        }
        Ok(())
    }
}
