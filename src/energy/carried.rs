//! Element forces carried across Newton iterations: the dual unknowns of the mixed formulation.
//!
//! For a term `E = Σₑ ψₑ(εₑ(x))` whose elements have a strain measure `εₑ` (a spring's length),
//! the Hessian is `Σₑ ψₑ'' ∇εₑ ∇εₑᵀ + ψₑ'(εₑ(x)) ∇²εₑ`. The mixed formulation makes the
//! element force `σₑ = ψₑ'` an unknown of its own, with `εₑ(x) = (ψₑ')⁻¹(σₑ)` as its equation;
//! eliminating `dσ` from the Newton system of `(x, σ)` leaves a system in `dx` alone with the
//! same matrix except that `σₑ` replaces `ψₑ'(εₑ(x))` in the geometric part, and with `−∇g(x)`
//! itself as its right-hand side. The potential, its gradient and the converged step are those
//! of the primal problem; only the Newton direction differs. The force moves with the step to
//! its linearised value, `σₑ ← (1 − α) σₑ + α (ψₑ' + ψₑ'' ∇εₑ·dx)`: for a stiff spring turned
//! by the step that is the tension the step's linearisation promised, where the primal
//! `k (ℓ(x) − L)` has the spurious stretch `O(‖dx‖²/ℓ)` of a straight step taken along an arc
//! multiplied by `k` (Macklin et al. 2020, *Primal/dual descent methods for dynamics*).

use std::sync::{Mutex, MutexGuard};

/// Per-element forces of one term and whether they are in use.
#[derive(Debug, Default)]
pub(crate) struct CarriedForces {
    /// Whether the Hessian uses the carried forces (the mixed formulation).
    pub on: bool,
    /// One force per element once seeded; empty until the first accepted Newton step of a
    /// mixed solve (whose direction therefore uses the primal forces).
    pub values: Vec<f64>,
}

/// [`CarriedForces`] behind a lock: energies are evaluated through `&self`, and the forces
/// change after each accepted iterate. A clone starts afresh, so two simulations built from one
/// term never share forces.
#[derive(Debug, Default)]
pub(crate) struct Carried(Mutex<CarriedForces>);

impl Carried {
    /// The forces, for reading or updating.
    pub(crate) fn lock(&self) -> MutexGuard<'_, CarriedForces> {
        // A panic while holding the lock leaves plain numbers behind: still usable.
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Switches the mixed formulation on (keeping the forces carried so far: the last step's
    /// converged forces start the next step) or off (dropping them).
    pub(crate) fn set(&self, on: bool) {
        let mut forces = self.lock();
        forces.on = on;
        if !on {
            forces.values.clear();
        }
    }
}

impl Clone for Carried {
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl PartialEq for Carried {
    /// Carried forces are solver state, not part of what a term is.
    fn eq(&self, _: &Self) -> bool {
        true
    }
}
