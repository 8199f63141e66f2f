//! Potential energies `E(x)` and the [`Energy`] trait that every term implements.
//!
//! A term provides its value, adds its gradient `∇E(x)` into a buffer, and adds its Hessian
//! `∇²E(x)` — exact or projected to positive semi-definite per element — as triplets into a
//! [`HessianTriplets`] sink. Energies work on the full flat position vector (fixed nodes
//! included); the sink drops what the solver does not need.
//!
//! The family:
//! - [`Springs`]: `E = Σ k/2 (ℓ − L)²` with an analytic PSD projection;
//! - [`Gravity`]: the linear potential `E = −Σ mᵢ g·xᵢ`;
//! - [`Membrane`]: St. Venant–Kirchhoff triangles (plane stress);
//! - [`DihedralBending`]: discrete-shell bending on the dihedral angle of each interior edge;
//! - [`QuadraticBending`]: the isometric bending model, constant Hessian;
//! - [`Damping`]: mass- and stiffness-proportional damping as a dissipation potential;
//! - [`Contact`]: IPC's log barrier against planes and spheres (static or moving), with a CCD
//!   step filter and lagged smoothed Coulomb friction;
//! - [`EnergySet`]: a sum of terms, itself an energy.
//!
//! Users add their own terms by implementing [`Energy`]; `optistep::derivative_check` verifies
//! a new term against finite differences.

mod bending;
mod carried;
mod contact;
mod damping;

mod gravity;
mod hinge;
mod membrane;
mod psd;
mod spring;
mod triplets;

pub use bending::{DihedralBending, QuadraticBending};
pub use contact::{
    Collider, Contact, ContactSettings, Crossing, MeshError, Shape, SurfaceCheck, TriangleMesh,
};
pub use damping::{Damping, DampingCoefficients};
pub use gravity::Gravity;
pub use membrane::{Membrane, MembraneMaterial};
pub use psd::{project_psd, ProjectPsd};
pub use spring::{Spring, Springs};
pub use triplets::HessianTriplets;

/// Every triangle must name existing, distinct nodes.
pub(crate) fn check_triangles(
    triangles: &[[usize; 3]],
    count: usize,
) -> Result<(), crate::error::ModelError> {
    use crate::error::ModelError;
    for (index, t) in triangles.iter().enumerate() {
        if let Some(&node) = t.iter().find(|&&v| v >= count) {
            return Err(ModelError::NoSuchNode {
                element: "triangle",
                index,
                node,
                count,
            });
        }
        if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
            return Err(ModelError::Parameter {
                element: "triangle",
                index,
                parameter: "nodes",
                requirement: "three distinct nodes",
                value: t[0] as f64,
            });
        }
    }
    Ok(())
}

/// Which Hessian an energy term assembles (per element: the solver's choice of Hessian, the
/// [`crate::solver::HessianStrategy`], decides which mode it asks for when).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum HessianMode {
    /// Each element's Hessian projected onto the positive semi-definite cone, negative
    /// eigenvalues clamped to zero (the default): the Newton direction is then always a descent
    /// direction.
    #[default]
    Projected,
    /// The true second derivative, possibly indefinite; the solver regularises on demand.
    Exact,
    /// Each element's eigenvalues replaced by their absolute values (Chen et al., SIGGRAPH
    /// 2024): positive semi-definite like the projection, but it keeps the curvature of
    /// compressed and buckling elements, with its sign turned, instead of dropping it.
    Absolute,
}

impl HessianMode {
    /// Every mode.
    pub const ALL: [HessianMode; 3] = [
        HessianMode::Projected,
        HessianMode::Exact,
        HessianMode::Absolute,
    ];

    /// The name used in scene files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            HessianMode::Projected => "projected",
            HessianMode::Exact => "exact",
            HessianMode::Absolute => "absolute",
        }
    }

    /// Parses `projected`, `exact` or `absolute`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }

    /// Whether the mode filters element eigenvalues (projected or absolute).
    pub fn filters(self) -> bool {
        self != HessianMode::Exact
    }
}

/// A potential energy term.
///
/// `x` is the full flat position vector (`3 × nodes`, metres); all derivatives are with respect
/// to it. Contract for [`Energy::add_hessian`]: the sequence of `(row, col)` indices pushed into
/// the sink must depend only on the term's topology, never on `x` (push zeros rather than
/// skipping), so that the sparsity pattern and its symbolic factorisation can be reused.
///
/// ```
/// use optistep::energy::{Energy, HessianMode, HessianTriplets};
///
/// /// A quadratic well `E = κ/2 ‖x₀ − c‖²` on node 0.
/// struct Well { kappa: f64, centre: [f64; 3] }
///
/// impl Energy for Well {
///     fn name(&self) -> &str { "well" }
///     fn energy(&self, x: &[f64]) -> f64 {
///         (0..3).map(|c| 0.5 * self.kappa * (x[c] - self.centre[c]).powi(2)).sum()
///     }
///     fn add_gradient(&self, x: &[f64], grad: &mut [f64]) {
///         for c in 0..3 { grad[c] += self.kappa * (x[c] - self.centre[c]); }
///     }
///     fn add_hessian(&self, _x: &[f64], _mode: HessianMode, out: &mut HessianTriplets) {
///         for c in 0..3 { out.push(c, c, self.kappa); }
///     }
/// }
///
/// let well = Well { kappa: 2.0, centre: [1.0, 0.0, 0.0] };
/// let report = optistep::derivative_check::check_energy(&well, &[0.5, 0.2, -0.1]).unwrap();
/// assert!(report.gradient_error < 1e-6 && report.hessian_error < 1e-6);
/// ```
pub trait Energy: Send + Sync {
    /// A short name for reports (`springs`, `gravity`, …).
    fn name(&self) -> &str;

    /// The energy `E(x)`, J.
    fn energy(&self, x: &[f64]) -> f64;

    /// Adds `∇E(x)` (N) into `grad`, which has the length of `x`.
    fn add_gradient(&self, x: &[f64], grad: &mut [f64]);

    /// Adds the Hessian `∇²E(x)` (N/m), exact or per-element PSD-projected, into `out`.
    ///
    /// Push entries of the full symmetric matrix; the sink keeps the lower triangle, so pushing
    /// only `row ≥ col` entries (as [`HessianTriplets::push_block_pair`] does) is enough.
    fn add_hessian(&self, x: &[f64], mode: HessianMode, out: &mut HessianTriplets);

    /// Whether [`Energy::add_hessian`] adds anything; linear terms return `false`.
    fn has_hessian(&self) -> bool {
        true
    }

    /// Adds a constant, positive semi-definite stiffness that stands for the term's Hessian
    /// under any rigid motion — projective dynamics' `Σ w Sᵀ S` (Bouaziz et al. 2014): for a
    /// spring `k (e eᵀ) ⊗ I₃`, for a membrane triangle `A h (2μ + λ) Bᵀ B` — into `out`, with
    /// the same contract on the pattern as [`Energy::add_hessian`]. The quasi-Newton warm start
    /// factorises `M/(c h²) + Σ` of it once per simulation as its initial Hessian: unlike the
    /// Hessian at a state it is the same after a rotation, so large rotations of stiff cloth
    /// cost no refactorisation. Terms without one (the default) add nothing.
    fn add_rest_stiffness(&self, _out: &mut HessianTriplets) {}

    /// Largest fraction `α ∈ (0, 1]` of the displacement `dx` that keeps the term finite from
    /// `x` (barrier terms filter line-search steps through this). Default: 1.
    fn max_step_fraction(&self, _x: &[f64], _dx: &[f64]) -> f64 {
        1.0
    }

    /// Moves `x` (full positions, the step's start) where the term would be infinite there,
    /// e.g. where a prescribed collider has moved onto a vertex since the last step. Default:
    /// nothing to do.
    fn make_feasible(&self, _x: &mut [f64]) {}

    /// Whether the term is a dissipation potential (damping) rather than stored energy: it
    /// enters the step's minimisation but not the reported potential energy.
    fn is_dissipative(&self) -> bool {
        false
    }

    /// The part of [`Energy::energy`] that is a dissipation potential rather than stored
    /// energy (all of it for a dissipative term, the friction part of contact), J.
    fn dissipation(&self, x: &[f64]) -> f64 {
        if self.is_dissipative() {
            self.energy(x)
        } else {
            0.0
        }
    }

    /// Called once at the start of every time step, for terms with quantities lagged at `xⁿ`
    /// (friction, damping directions, adaptive barrier stiffness) or a prescribed motion
    /// (colliders at `tⁿ + h`). The simulation owns the clock and the step; terms read them
    /// from here rather than keeping copies.
    fn begin_step(&mut self, _step: &StepContext) {}

    /// Whether [`Energy::balance_load`] does anything (the others are spared the gradient it
    /// needs). Default: no.
    fn balances_load(&self) -> bool {
        false
    }

    /// Adjusts the term to the load it will carry in this step: `rest` is the gradient of the
    /// rest of the incremental potential — inertia and every other term — at the step's first
    /// iterate `x` (full DOFs). Contact raises its barrier stiffness so that each vertex in
    /// range carries its share a tenth of `d̂` from the collider. Default: nothing.
    fn balance_load(&mut self, _x: &[f64], _rest: &[f64]) {}

    /// Called after every accepted Newton iterate `x`; a term may stiffen itself there (contact
    /// doubles `κ` when a gap has fallen below a hundredth of `d̂`). Returns whether its energy
    /// changed, which restarts the convergence test on the new potential. Default: never.
    fn stiffen(&self, _x: &[f64]) -> bool {
        false
    }

    /// The mixed formulation (`[solver] tension = "mixed"`): whether the term's Hessian takes
    /// its geometric part from element forces carried across Newton iterations (and from step
    /// to step) instead of the forces at `x`; [`Springs`] (tensions) and [`Membrane`] (stresses)
    /// have it.
    /// The simulation calls this at the start of every step; `false` drops what was carried.
    /// The energy and its gradient never depend on it. Default: no mixed form, nothing to do.
    fn carry_forces(&self, _on: bool) {}

    /// Called once in a step still unconverged after a few mixed iterations (see
    /// `MIXED_ITERATIONS` in the solver): a term whose carried forces mislead a buckling step
    /// drops them for the rest of it, taking the primal forces' directions. [`Springs`] do: a
    /// compressed spring bent out of line is relieved, which only its primal tension knows. A
    /// [`Membrane`] keeps its stress: a stiff membrane's primal stress along a turning step is
    /// the spurious stretch the mixed form exists to avoid, in its compressed triangles too.
    /// A membrane that buckles with weak bending (the `slack-sheet` scene) would gain from a
    /// release; no rule yet tells the two apart (the README's *Held-out buckling without
    /// contact*). Default: nothing.
    fn release_forces(&self) {}

    /// After each accepted Newton iterate `x + α dx` (full DOFs, `x` the previous iterate):
    /// carried forces move to their values linearised along `dx`. Called only under the
    /// mixed formulation. Default: nothing.
    fn advance_forces(&self, _x: &[f64], _dx: &[f64], _alpha: f64) {}

    /// Why the term's last evaluation failed, if it did: a term that calls out to other code (a
    /// Python callback) cannot return an error from [`Energy::energy`], so it returns NaN and
    /// reports here; the step then stops with this message instead of taking NaN for a step
    /// that was too long. Cleared by the term at [`Energy::begin_step`]. Default: never fails.
    fn failure(&self) -> Option<String> {
        None
    }

    /// The terms this one is a sum of, for per-term reports such as
    /// [`crate::solver::model_fidelity`]; empty (the default) for a single term.
    fn parts(&self) -> &[Box<dyn Energy>] {
        &[]
    }

    /// Wall time the term spent finding and sweeping contact pairs (broad phase and CCD) since
    /// the last call; the step reports it as `contact_ms`, a part of assembly and line search.
    /// Default: none.
    fn take_contact_time(&self) -> std::time::Duration {
        std::time::Duration::ZERO
    }

    /// The uniform acceleration this term applies to every node, if it is gravity-like
    /// (`E = −Σ mᵢ g·xᵢ`), m/s². The `predictor-with-gravity` initial guess reads the scene's
    /// gravity from here, so it is declared once, as an energy term.
    fn gravity(&self) -> Option<[f64; 3]> {
        None
    }
}

/// The state and the clock at the start of a time step, as [`Energy::begin_step`] sees them.
#[derive(Clone, Copy, Debug)]
pub struct StepContext<'a> {
    /// positions `xⁿ` (full), m
    pub x: &'a [f64],
    /// velocities `vⁿ` (full), m/s
    pub v: &'a [f64],
    /// time `tⁿ` at the start of the step, s
    pub t: f64,
    /// step `h`, s (the step ends at `tⁿ + h`)
    pub h: f64,
}

/// A sum of energy terms, itself an [`Energy`].
///
/// ```
/// use optistep::energy::{Energy, EnergySet, Gravity, Springs, Spring};
/// let mut set = EnergySet::new();
/// set.push(Gravity::new([0.0, -9.81, 0.0], &[1.0, 1.0]));
/// set.push(Springs::new(vec![Spring::new(0, 1, 100.0, 1.0)], 2).unwrap());
/// let x = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0];
/// assert!((set.energy(&x) - 0.0).abs() < 1e-12);
/// ```
#[derive(Default)]
pub struct EnergySet {
    terms: Vec<Box<dyn Energy>>,
}

impl EnergySet {
    /// An empty sum.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a term.
    pub fn push<E: Energy + 'static>(&mut self, term: E) {
        self.terms.push(Box::new(term));
    }

    /// Adds a boxed term.
    pub fn push_boxed(&mut self, term: Box<dyn Energy>) {
        self.terms.push(term);
    }

    /// The terms, for per-term reports.
    pub fn terms(&self) -> &[Box<dyn Energy>] {
        &self.terms
    }

    /// The stored potential energy at `x`: every term without its dissipation potential, J.
    pub fn potential(&self, x: &[f64]) -> f64 {
        self.terms
            .iter()
            .map(|t| {
                if t.is_dissipative() {
                    0.0
                } else {
                    t.energy(x) - t.dissipation(x)
                }
            })
            .sum()
    }

    /// Number of terms.
    pub fn len(&self) -> usize {
        self.terms.len()
    }

    /// Whether there are no terms.
    pub fn is_empty(&self) -> bool {
        self.terms.is_empty()
    }
}

impl std::fmt::Debug for EnergySet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list()
            .entries(self.terms.iter().map(|t| t.name()))
            .finish()
    }
}

impl Energy for EnergySet {
    fn name(&self) -> &str {
        "sum"
    }

    fn energy(&self, x: &[f64]) -> f64 {
        self.terms.iter().map(|t| t.energy(x)).sum()
    }

    fn add_gradient(&self, x: &[f64], grad: &mut [f64]) {
        for t in &self.terms {
            t.add_gradient(x, grad);
        }
    }

    /// The terms in order; a pattern sink records where each begins
    /// (`HessianTriplets::mark`), so that on a marked values sink a sum large enough
    /// assembles in two parts — the terms up to the mark that best halves the entries, and the
    /// rest into a buffer added in afterwards — at once on two threads where the sink allows:
    /// assembly is otherwise a one-thread stage between two-thread factorisations, and on the
    /// contact scenes half of a step. The values are the same for one thread and two (the same
    /// split, the same sums in the same order).
    ///
    /// The spawned thread takes the first part and the calling thread the second, where the
    /// contact terms come (scenes list them last), so that their per-pair buffers and caches
    /// stay on the thread that also runs the line search.
    fn add_hessian(&self, x: &[f64], mode: HessianMode, out: &mut HessianTriplets) {
        let terms: Vec<&dyn Energy> = self
            .terms
            .iter()
            .filter(|t| t.has_hessian())
            .map(|t| t.as_ref())
            .collect();
        let mut buffer = Vec::new();
        if let Some(mut halves) = out.split(terms.len(), &mut buffer) {
            let (first, second) = terms.split_at(halves.terms);
            let sink = &mut halves.second;
            let mut run_second = move || {
                for t in second {
                    t.add_hessian(x, mode, sink);
                }
            };
            if halves.parallel {
                std::thread::scope(|scope| {
                    let out = &mut *out;
                    let handle = scope.spawn(move || {
                        for t in first {
                            t.add_hessian(x, mode, out);
                        }
                    });
                    run_second();
                    if let Err(panic) = handle.join() {
                        std::panic::resume_unwind(panic);
                    }
                });
            } else {
                for t in first {
                    t.add_hessian(x, mode, out);
                }
                run_second();
            }
            let second_ok = !halves.second.mismatched();
            drop(halves);
            out.join(second_ok, &buffer);
            return;
        }
        for t in terms {
            out.mark();
            t.add_hessian(x, mode, out);
        }
        out.mark();
    }

    fn has_hessian(&self) -> bool {
        self.terms.iter().any(|t| t.has_hessian())
    }

    fn add_rest_stiffness(&self, out: &mut HessianTriplets) {
        for t in &self.terms {
            t.add_rest_stiffness(out);
        }
    }

    fn dissipation(&self, x: &[f64]) -> f64 {
        self.terms.iter().map(|t| t.dissipation(x)).sum()
    }

    fn max_step_fraction(&self, x: &[f64], dx: &[f64]) -> f64 {
        self.terms
            .iter()
            .map(|t| t.max_step_fraction(x, dx))
            .fold(1.0, f64::min)
    }

    fn make_feasible(&self, x: &mut [f64]) {
        for t in &self.terms {
            t.make_feasible(x);
        }
    }

    fn begin_step(&mut self, step: &StepContext) {
        for t in &mut self.terms {
            t.begin_step(step);
        }
    }

    fn gravity(&self) -> Option<[f64; 3]> {
        self.terms.iter().find_map(|t| t.gravity())
    }

    fn balances_load(&self) -> bool {
        self.terms.iter().any(|t| t.balances_load())
    }

    /// Each term that balances its load gets `total` (the gradient of everything) minus its own
    /// gradient.
    fn balance_load(&mut self, x: &[f64], total: &[f64]) {
        for t in self.terms.iter_mut().filter(|t| t.balances_load()) {
            let mut own = vec![0.0; x.len()];
            t.add_gradient(x, &mut own);
            let rest: Vec<f64> = total.iter().zip(&own).map(|(a, b)| a - b).collect();
            t.balance_load(x, &rest);
        }
    }

    fn stiffen(&self, x: &[f64]) -> bool {
        // Every term gets the chance (no short-circuit).
        let mut changed = false;
        for t in &self.terms {
            changed |= t.stiffen(x);
        }
        changed
    }

    fn parts(&self) -> &[Box<dyn Energy>] {
        &self.terms
    }

    fn take_contact_time(&self) -> std::time::Duration {
        self.terms.iter().map(|t| t.take_contact_time()).sum()
    }

    fn carry_forces(&self, on: bool) {
        for t in &self.terms {
            t.carry_forces(on);
        }
    }

    fn release_forces(&self) {
        for t in &self.terms {
            t.release_forces();
        }
    }

    fn advance_forces(&self, x: &[f64], dx: &[f64], alpha: f64) {
        for t in &self.terms {
            t.advance_forces(x, dx, alpha);
        }
    }

    fn failure(&self) -> Option<String> {
        self.terms.iter().find_map(|t| t.failure())
    }
}

/// The exact Hessian of `term` at `x`, dense and row-major (lower triangle filled), for the
/// terms' unit tests.
#[cfg(test)]
pub(crate) fn dense_exact_hessian(term: &dyn Energy, x: &[f64]) -> Vec<f64> {
    let identity = HessianTriplets::identity_map(x.len());
    let mut h = vec![0.0; x.len() * x.len()];
    term.add_hessian(
        x,
        HessianMode::Exact,
        &mut HessianTriplets::dense(&identity, &mut h),
    );
    h
}
