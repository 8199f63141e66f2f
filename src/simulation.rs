//! A system, its energy, an integrator and the solver, advanced one step at a time.

use crate::energy::{Energy, EnergySet, StepContext};
use crate::error::{ModelError, StepError};
use crate::integrator::{check_time_step, Integrator, Method, Plan, StepInput};
use crate::model::{DofMap, System};
use crate::solver::{
    Criterion, Failure, IncrementalPotential, InitialGuess, Newton, NewtonCache, SolverSettings,
    StepStats, StepStatus, UnconvergedPolicy,
};
use argmin::core::Executor;
use nalgebra::DVector;
use std::time::Instant;

/// A running simulation.
///
/// ```
/// use optistep::{energy::{EnergySet, Gravity, Spring, Springs}, integrator::Method, Simulation, System};
/// let mut system = System::new();
/// system.add_node([0.0, 0.0, 0.0], [0.0; 3], 1.0, true).unwrap();
/// system.add_node([0.0, -1.0, 0.0], [0.0; 3], 1.0, false).unwrap();
/// let mut energy = EnergySet::new();
/// energy.push(Springs::new(vec![Spring::new(0, 1, 100.0, 1.0)], 2).unwrap());
/// energy.push(Gravity::new([0.0, -9.81, 0.0], &system.masses));
/// let mut sim = Simulation::new(system, energy, Method::BackwardEuler, 0.01, Default::default()).unwrap();
/// for _ in 0..10 {
///     let stats = sim.step().unwrap();
///     assert!(stats.newton_iterations <= 10);
/// }
/// assert!((sim.time() - 0.1).abs() < 1e-12);
/// ```
pub struct Simulation {
    system: System,
    energy: EnergySet,
    integrator: Box<dyn Integrator>,
    settings: SolverSettings,
    dt: f64,
    dof_map: DofMap,
    dof_masses: Vec<f64>,
    inverse_mass: Vec<f64>,
    cache: NewtonCache,
    /// the last implicit step's `y* − ŷ` (free DOFs), for the extrapolated guess
    correction: Option<Vec<f64>>,
    /// whether the last step was converged by [`SolverSettings::fallback`] (which then goes
    /// first)
    fallback_first: bool,
    steps_taken: usize,
    time: f64,
}

impl std::fmt::Debug for Simulation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Simulation")
            .field("method", &self.integrator.name())
            .field("dt", &self.dt)
            .field("nodes", &self.system.node_count())
            .field("energy", &self.energy)
            .field("steps_taken", &self.steps_taken)
            .finish()
    }
}

impl Simulation {
    /// Validates the system, the step `dt` (s, finite and > 0) and the settings.
    pub fn new(
        system: System,
        energy: EnergySet,
        method: Method,
        dt: f64,
        settings: SolverSettings,
    ) -> Result<Self, ModelError> {
        Self::with_integrator(system, energy, method.build(), dt, settings)
    }

    /// A simulation with any [`Integrator`], a user's own rule included (see the
    /// `custom_integrator` example). Validates as [`Simulation::new`] does.
    pub fn with_integrator(
        system: System,
        energy: EnergySet,
        integrator: Box<dyn Integrator>,
        dt: f64,
        settings: SolverSettings,
    ) -> Result<Self, ModelError> {
        system.validate()?;
        settings.validate()?;
        check_time_step(dt)?;
        let dof_map = DofMap::new(&system.fixed);
        let dof_masses = system.dof_masses();
        let inverse_mass = dof_masses
            .iter()
            .zip(&dof_map.full_to_free)
            .map(|(m, &f)| {
                if f == crate::model::FIXED_DOF {
                    0.0
                } else {
                    1.0 / m
                }
            })
            .collect();
        Ok(Self {
            integrator,
            system,
            energy,
            settings,
            dt,
            dof_map,
            dof_masses,
            inverse_mass,
            cache: NewtonCache::new(),
            correction: None,
            fallback_first: false,
            steps_taken: 0,
            time: 0.0,
        })
    }

    /// The current state.
    pub fn system(&self) -> &System {
        &self.system
    }

    /// The energy terms.
    pub fn energy(&self) -> &EnergySet {
        &self.energy
    }

    /// The integrator.
    pub fn integrator(&self) -> &dyn Integrator {
        self.integrator.as_ref()
    }

    /// The solver settings.
    pub fn settings(&self) -> &SolverSettings {
        &self.settings
    }

    /// The Hessian strategy that goes first at the next step: [`SolverSettings::hessian`], or
    /// [`SolverSettings::fallback`] when that converged the last step (so, after a step whose
    /// [`StepStats::fallbacks`] is non-zero, the strategy that solved it).
    pub fn strategy(&self) -> crate::solver::HessianStrategy {
        match self.settings.fallback {
            Some(f) if self.fallback_first => f,
            _ => self.settings.hessian,
        }
    }

    /// The time step h, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Steps taken.
    pub fn steps_taken(&self) -> usize {
        self.steps_taken
    }

    /// The Newton cache (pattern and factorisation sizes, last Hessian).
    pub fn newton_cache(&self) -> &NewtonCache {
        &self.cache
    }

    /// Potential energy `E(x)` without dissipation potentials, J.
    pub fn potential_energy(&self) -> f64 {
        self.energy.potential(&self.system.positions)
    }

    /// Kinetic plus potential energy, J.
    pub fn total_energy(&self) -> f64 {
        self.system.kinetic_energy() + self.potential_energy()
    }

    /// Advances one step of size `dt`.
    pub fn step(&mut self) -> Result<StepStats, StepError> {
        let start = Instant::now();
        let step = self.steps_taken + 1;
        let h = self.dt;
        self.energy.begin_step(&StepContext {
            x: &self.system.positions,
            v: &self.system.velocities,
            t: self.time,
            h,
        });
        self.energy
            .carry_forces(self.settings.tension == crate::solver::Tension::Mixed);
        let energy = &self.energy;
        let mut force = |x: &[f64], f: &mut [f64]| {
            f.fill(0.0);
            energy.add_gradient(x, f);
            for v in f.iter_mut() {
                *v = -*v;
            }
        };
        let x0 = self.system.positions.clone();
        let v0 = self.system.velocities.clone();
        let input = StepInput {
            x: &x0,
            v: &v0,
            h,
            inverse_mass: &self.inverse_mass,
        };
        let plan = self.integrator.plan(&input, &mut force);
        // The new correction (implicit plans), kept only if the step is accepted, like the
        // integrator's history.
        let mut correction = None;
        let mut stats = StepStats {
            step,
            ..Default::default()
        };
        let (mut x1, mut v1) = match plan {
            Plan::Explicit { x, v } => (x, v),
            Plan::Implicit {
                weight,
                predictor,
                position_scale,
            } => {
                if self.dof_map.free_len() == 0 {
                    return Err(StepError::NothingToSolve);
                }
                let ip = IncrementalPotential::new(
                    &self.energy,
                    &self.dof_map,
                    &x0,
                    &predictor,
                    &self.dof_masses,
                    weight,
                );
                let mut y0 = ip.predictor().to_vec();
                let guess = self.settings.initial_guess;
                let extrapolate = match (&self.correction, guess) {
                    (Some(c), InitialGuess::Extrapolated) if c.len() == y0.len() => Some(c),
                    _ => None,
                };
                if let Some(c) = extrapolate {
                    // The last step's correction to its predictor, carried over.
                    for (y, c) in y0.iter_mut().zip(c) {
                        *y += c;
                    }
                } else if guess == InitialGuess::Previous {
                    self.dof_map.gather(&x0, &mut y0);
                } else if let (
                    InitialGuess::PredictorWithGravity | InitialGuess::Extrapolated,
                    Some(g),
                ) = (guess, self.energy.gravity())
                {
                    for (i, &k) in self.dof_map.free_to_full.iter().enumerate() {
                        y0[i] += weight * g[k as usize % 3];
                    }
                }
                // Barrier terms need a feasible start. If the guess would cross a collider
                // (α < 1 from xⁿ towards it), start from xⁿ itself, as IPC does: a guess pulled
                // back to a sliver of the gap sits where the barrier is so stiff that the
                // Newton step, and with it the step criterion, is tiny before anything is solved.
                let mut feasible = x0.clone();
                self.energy.make_feasible(&mut feasible);
                let mut start = vec![0.0; y0.len()];
                self.dof_map.gather(&feasible, &mut start);
                let towards: Vec<f64> = y0.iter().zip(&start).map(|(g, s)| g - s).collect();
                if ip.max_step_fraction(&start, &towards) < 1.0 {
                    y0 = start;
                }
                // Terms that adapt to their load (the barrier's stiffness) see the gradient of
                // everything at the first iterate, inertia included.
                let ip = if self.energy.balances_load() {
                    let mut free = vec![0.0; y0.len()];
                    ip.gradient_into(&y0, &mut free);
                    let mut total = vec![0.0; x0.len()];
                    self.dof_map.scatter(&free, &mut total);
                    let mut x_start = x0.clone();
                    self.dof_map.scatter(&y0, &mut x_start);
                    drop(ip);
                    self.energy.balance_load(&x_start, &total);
                    IncrementalPotential::new(
                        &self.energy,
                        &self.dof_map,
                        &x0,
                        &predictor,
                        &self.dof_masses,
                        weight,
                    )
                } else {
                    ip
                };
                let mut warm = StepStats::default();
                let y0 = self.cache.warm_start(
                    &ip,
                    DVector::from_vec(y0),
                    weight,
                    &self.settings,
                    position_scale / h,
                    &mut warm,
                );
                // The configured strategy, then the fallback from the same start — or the
                // fallback first if it converged the last step. Not under `accept`: there the
                // iterate a cap leaves is the answer.
                let primary = self.settings.hessian;
                let fallback = self
                    .settings
                    .on_unconverged
                    .tries_fallback()
                    .then_some(self.settings.fallback)
                    .flatten()
                    .filter(|&f| f != primary);
                let attempts = match fallback {
                    Some(f) if self.fallback_first => vec![f, primary],
                    Some(f) => vec![primary, f],
                    None => vec![primary],
                };
                let mut earlier: Option<StepStats> = None;
                let mut k = 0;
                let (outcome, y, final_gradient) = loop {
                    let settings = self.settings.with_strategy(attempts[k]);
                    if earlier.is_some() {
                        // The failed attempt moved the carried forces along its own steps and
                        // taught the cache its shifts: the next one starts from the primal
                        // forces and a blank cache, as a simulation's first step does.
                        let mixed = settings.tension == crate::solver::Tension::Mixed;
                        self.energy.carry_forces(false);
                        self.energy.carry_forces(mixed);
                        self.cache.restart();
                    }
                    let mut newton = Newton::new(&mut self.cache, &settings, h, position_scale);
                    newton.stats = std::mem::take(&mut warm);
                    let result = Executor::new(&ip, newton)
                        .configure(|s| {
                            s.param(y0.clone())
                                .max_iters(settings.max_iterations as u64)
                        })
                        .ctrlc(false)
                        .timer(false)
                        .run()
                        .map_err(|e| match self.energy.failure() {
                            Some(message) => StepError::Energy { step, message },
                            None => StepError::Optimiser {
                                step,
                                reason: e.to_string(),
                            },
                        })?;
                    if let Some(message) = self.energy.failure() {
                        return Err(StepError::Energy { step, message });
                    }
                    let mut newton = result.solver;
                    let mut state = result.state;
                    stats = std::mem::take(&mut newton.stats);
                    stats.step = step;
                    if let Some(e) = earlier.take() {
                        stats.absorb(e);
                    }
                    let outcome = newton.outcome().cloned();
                    let y = state.take_param().ok_or_else(|| StepError::Optimiser {
                        step,
                        reason: "no final iterate".into(),
                    })?;
                    let converged = matches!(outcome, Some(Ok(_)));
                    let unsolvable = matches!(outcome, Some(Err(Failure::LinearSolver(_))));
                    if !converged && !unsolvable && k + 1 < attempts.len() {
                        stats.fallbacks += 1;
                        earlier = Some(std::mem::take(&mut stats));
                        k += 1;
                        continue;
                    }
                    if converged {
                        self.fallback_first = attempts[k] != primary;
                    }
                    let final_gradient = newton.take_gradient().unwrap_or_else(|| {
                        let mut g = DVector::zeros(y.len());
                        ip.gradient_into(y.as_slice(), g.as_mut_slice());
                        g
                    });
                    break (outcome, y, final_gradient);
                };
                stats.gradient_residual = final_gradient.amax();
                match outcome {
                    Some(Ok(criterion)) => stats.criterion = criterion,
                    Some(Err(Failure::LinearSolver(reason))) => {
                        return Err(StepError::LinearSolver { step, reason })
                    }
                    other => {
                        let mut reason = match other {
                            Some(Err(r)) => r.to_string(),
                            _ => {
                                format!("iteration cap of {} reached", self.settings.max_iterations)
                            }
                        };
                        if let [first, last] = attempts[..] {
                            reason = format!(
                                "{reason} with `{}`, after `{}` did not converge either",
                                last.name(),
                                first.name()
                            );
                        }
                        if y.iter().any(|v| !v.is_finite()) {
                            return Err(StepError::NonFinite {
                                step,
                                quantity: "position",
                            });
                        }
                        stats.criterion = Criterion::None;
                        match self.settings.on_unconverged {
                            UnconvergedPolicy::Error => {
                                return Err(StepError::NotConverged {
                                    step,
                                    iterations: stats.newton_iterations,
                                    reason,
                                    residual: stats.step_residual,
                                })
                            }
                            UnconvergedPolicy::Accept | UnconvergedPolicy::FallbackThenAccept => {
                                stats.status = StepStatus::Unconverged(reason);
                            }
                        }
                    }
                }
                correction = Some(y.iter().zip(ip.predictor()).map(|(y, p)| y - p).collect());
                let mut y_full = x0.clone();
                self.dof_map.scatter(y.as_slice(), &mut y_full);
                let mut x1 = vec![0.0; x0.len()];
                let mut v1 = vec![0.0; x0.len()];
                self.integrator.rebuild(&input, &y_full, &mut x1, &mut v1);
                (x1, v1)
            }
        };
        // Fixed nodes stay where they are.
        for (k, &f) in self.dof_map.full_to_free.iter().enumerate() {
            if f == crate::model::FIXED_DOF {
                x1[k] = x0[k];
                v1[k] = 0.0;
            }
        }
        // A term that failed anywhere in the step (its start, the solve, the rebuild) stops
        // it before the state moves.
        if let Some(message) = self.energy.failure() {
            return Err(StepError::Energy { step, message });
        }
        if x1.iter().any(|v| !v.is_finite()) {
            return Err(StepError::NonFinite {
                step,
                quantity: "position",
            });
        }
        if v1.iter().any(|v| !v.is_finite()) {
            return Err(StepError::NonFinite {
                step,
                quantity: "velocity",
            });
        }
        // The new state's energy, measured before the state moves: a term failing here (or
        // the energy going non-finite) leaves the step undone.
        let previous = (
            std::mem::replace(&mut self.system.positions, x1),
            std::mem::replace(&mut self.system.velocities, v1),
        );
        let energy = self.total_energy();
        let failed = match self.energy.failure() {
            Some(message) => Some(StepError::Energy { step, message }),
            None => (!energy.is_finite()).then_some(StepError::NonFinite {
                step,
                quantity: "energy",
            }),
        };
        if let Some(e) = failed {
            (self.system.positions, self.system.velocities) = previous;
            return Err(e);
        }
        self.integrator.commit();
        if correction.is_some() {
            self.correction = correction;
        }
        self.steps_taken = step;
        self.time = step as f64 * h;
        stats.time = self.time;
        stats.energy = energy;
        stats.timings.contact = self.energy.take_contact_time();
        stats.timings.total = start.elapsed();
        Ok(stats)
    }
}
