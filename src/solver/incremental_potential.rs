//! The incremental potential `g(y)` of one implicit step, as an argmin problem.

use crate::energy::Energy;
use crate::model::DofMap;
use argmin::core::{CostFunction, Error, Gradient};
use nalgebra::DVector;
use std::cell::{Cell, RefCell};

/// The function every implicit step minimises, over the free DOFs `y`:
///
/// $$ g(y) = \sum_{i \in \text{free}} \frac{m_i}{2 c h^2} (y_i - \hat y_i)^2 + E(x(y)), $$
///
/// where `x(y)` puts `y` into the free DOFs and keeps fixed DOFs at their values. Its gradient
/// is `M(y − ŷ)/(c h²) − f(x(y))` and its Hessian `M/(c h²) + ∇²E`.
///
/// A non-finite value is reported to line searches as `+∞`, so they shrink the step.
pub struct IncrementalPotential<'a> {
    energy: &'a dyn Energy,
    map: &'a DofMap,
    predictor: Vec<f64>,
    inertia: Vec<f64>,
    full: RefCell<Vec<f64>>,
    full_gradient: RefCell<Vec<f64>>,
    evaluations: Cell<usize>,
    gradient_evaluations: Cell<usize>,
    non_finite: Cell<usize>,
}

impl<'a> IncrementalPotential<'a> {
    /// `g` for the energy, the DOF map, full positions `base` (fixed DOFs taken from it), the
    /// full predictor ŷ, per-DOF masses and the weight `c h²`.
    pub fn new(
        energy: &'a dyn Energy,
        map: &'a DofMap,
        base: &[f64],
        predictor_full: &[f64],
        dof_masses: &[f64],
        weight: f64,
    ) -> Self {
        let n = map.free_len();
        let mut predictor = vec![0.0; n];
        map.gather(predictor_full, &mut predictor);
        let inertia = map
            .free_to_full
            .iter()
            .map(|&k| dof_masses[k as usize] / weight)
            .collect();
        Self {
            energy,
            map,
            predictor,
            inertia,
            full: RefCell::new(base.to_vec()),
            full_gradient: RefCell::new(vec![0.0; base.len()]),
            evaluations: Cell::new(0),
            gradient_evaluations: Cell::new(0),
            non_finite: Cell::new(0),
        }
    }

    /// Number of unknowns.
    pub fn dim(&self) -> usize {
        self.predictor.len()
    }

    /// ŷ on the free DOFs.
    pub fn predictor(&self) -> &[f64] {
        &self.predictor
    }

    /// The diagonal `m_i / (c h²)` on the free DOFs, kg/s².
    pub fn inertia(&self) -> &[f64] {
        &self.inertia
    }

    /// The energy terms.
    pub fn energy(&self) -> &'a dyn Energy {
        self.energy
    }

    /// The DOF map.
    pub fn dof_map(&self) -> &'a DofMap {
        self.map
    }

    /// Calls `f` with the full position vector `x(y)`.
    pub fn with_full<T>(&self, y: &[f64], f: impl FnOnce(&[f64]) -> T) -> T {
        let mut full = self.full.borrow_mut();
        self.map.scatter(y, &mut full);
        f(&full)
    }

    /// `g(y)`, J (may be non-finite).
    pub fn value(&self, y: &[f64]) -> f64 {
        self.evaluations.set(self.evaluations.get() + 1);
        let inertial: f64 = y
            .iter()
            .zip(&self.predictor)
            .zip(&self.inertia)
            .map(|((y, p), w)| 0.5 * w * (y - p) * (y - p))
            .sum();
        let g = inertial + self.with_full(y, |x| self.energy.energy(x));
        if !g.is_finite() {
            self.non_finite.set(self.non_finite.get() + 1);
        }
        g
    }

    /// `∇g(y)` into `out`, N.
    pub fn gradient_into(&self, y: &[f64], out: &mut [f64]) {
        self.gradient_evaluations
            .set(self.gradient_evaluations.get() + 1);
        let mut grad = self.full_gradient.borrow_mut();
        grad.fill(0.0);
        self.with_full(y, |x| self.energy.add_gradient(x, &mut grad));
        for (i, &k) in self.map.free_to_full.iter().enumerate() {
            out[i] = self.inertia[i] * (y[i] - self.predictor[i]) + grad[k as usize];
        }
        if out.iter().any(|v| !v.is_finite()) {
            self.non_finite.set(self.non_finite.get() + 1);
        }
    }

    /// Calls `f` with the full positions `x(y)` and the full displacement of the step `d`
    /// (free DOFs; zero on the fixed ones).
    pub fn with_full_step<T>(
        &self,
        y: &[f64],
        d: &[f64],
        f: impl FnOnce(&[f64], &[f64]) -> T,
    ) -> T {
        let mut dx = vec![0.0; self.full.borrow().len()];
        self.map.scatter(d, &mut dx);
        self.with_full(y, |x| f(x, &dx))
    }

    /// Largest fraction of the step `d` (free DOFs) from `y` that the energy terms allow.
    pub fn max_step_fraction(&self, y: &[f64], d: &[f64]) -> f64 {
        self.with_full_step(y, d, |x, dx| self.energy.max_step_fraction(x, dx))
    }

    /// The dense Hessian `M/(c h²) + ∇²E` on the free DOFs, for checks on small systems.
    pub fn dense_hessian(
        &self,
        y: &[f64],
        mode: crate::energy::HessianMode,
    ) -> nalgebra::DMatrix<f64> {
        let n_full = self.full.borrow().len();
        let identity = crate::energy::HessianTriplets::identity_map(n_full);
        let mut h = vec![0.0; n_full * n_full];
        self.with_full(y, |x| {
            let mut sink = crate::energy::HessianTriplets::dense(&identity, &mut h);
            self.energy.add_hessian(x, mode, &mut sink);
        });
        let free = &self.map.free_to_full;
        nalgebra::DMatrix::from_fn(free.len(), free.len(), |i, j| {
            let v = h[free[i] as usize * n_full + free[j] as usize];
            if i == j {
                v + self.inertia[i]
            } else {
                v
            }
        })
    }

    /// (energy evaluations, gradient evaluations, non-finite values seen) so far.
    pub fn counters(&self) -> (usize, usize, usize) {
        (
            self.evaluations.get(),
            self.gradient_evaluations.get(),
            self.non_finite.get(),
        )
    }
}

impl CostFunction for &IncrementalPotential<'_> {
    type Param = DVector<f64>;
    type Output = f64;

    fn cost(&self, y: &Self::Param) -> Result<f64, Error> {
        let g = self.value(y.as_slice());
        // A failed term stops the search rather than passing for an infinite cost.
        if let Some(why) = self.energy.failure() {
            return Err(Error::msg(why));
        }
        Ok(if g.is_finite() { g } else { f64::INFINITY })
    }
}

impl Gradient for &IncrementalPotential<'_> {
    type Param = DVector<f64>;
    type Gradient = DVector<f64>;

    fn gradient(&self, y: &Self::Param) -> Result<DVector<f64>, Error> {
        let mut g = DVector::zeros(y.len());
        self.gradient_into(y.as_slice(), g.as_mut_slice());
        if let Some(why) = self.energy.failure() {
            return Err(Error::msg(why));
        }
        Ok(g)
    }
}
