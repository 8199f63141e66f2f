//! From a scene to its energy terms and a running simulation.

use super::error::{field, SceneError};
use super::{BendingModel, Scene};
use crate::energy::{
    Contact, Damping, DihedralBending, EnergySet, Gravity, Membrane, QuadraticBending, Springs,
    SurfaceCheck,
};
use crate::integrator::Method;
use crate::solver::SolverSettings;
use crate::Simulation;

impl Scene {
    /// The energy terms the scene uses (gravity only if non-zero, springs only if any).
    pub fn energy(&self) -> Result<EnergySet, SceneError> {
        let mut e = EnergySet::new();
        if !self.springs.is_empty() {
            e.push(Springs::new(
                self.springs.clone(),
                self.system.node_count(),
            )?);
        }
        let membrane = match self.membrane {
            Some(m) => Some(Membrane::new(
                &self.triangles,
                &self.rest_positions,
                m.youngs_modulus,
                m.poisson_ratio,
                m.thickness,
            )?),
            None => None,
        };
        if self.damping.any() {
            let mut damping = Damping::new(self.damping, &self.system.masses, &self.springs)?;
            if let Some(m) = &membrane {
                damping = damping.with_membrane(m);
            }
            e.push(damping);
        }
        match self.bending {
            Some(b) if b.model == BendingModel::Quadratic => e.push(QuadraticBending::new(
                &self.triangles,
                &self.rest_positions,
                b.stiffness,
            )?),
            Some(b) => e.push(DihedralBending::new(
                &self.triangles,
                &self.rest_positions,
                b.stiffness,
            )?),
            None => {}
        }
        if let Some(m) = membrane {
            e.push(m);
        }
        if self.gravity.iter().any(|g| g.abs() > 0.0) {
            e.push(Gravity::new(self.gravity, &self.system.masses));
        }
        if self.has_contact() {
            let free = self.system.free_nodes();
            let heaviest = free
                .iter()
                .map(|&i| self.system.masses[i])
                .fold(0.0, f64::max);
            let dhat = self.contact.distance;
            let kappa = Contact::stiffness_rule(heaviest, self.gravity, dhat);
            let mut contact = Contact::new(self.colliders.clone(), free, dhat, kappa)
                .with_stick_velocity(self.contact.stick_velocity)
                .with_masses(&self.system.masses);
            if !self.triangles.is_empty() {
                contact = contact.with_surface(
                    &self.triangles,
                    &self.rest_positions,
                    self.contact.self_contact,
                    self.contact.self_friction,
                );
            }
            e.push(contact);
        }
        Ok(e)
    }

    /// Whether the scene has contact: colliders, or a cloth in contact with itself.
    pub fn has_contact(&self) -> bool {
        !self.colliders.is_empty() || self.contact.self_contact
    }

    /// A checker of the cloth's surface for the smallest distance between non-adjacent
    /// primitives ([`SurfaceCheck::closest`]); `None` without a cloth.
    pub fn surface_check(&self) -> Option<SurfaceCheck> {
        (!self.triangles.is_empty())
            .then(|| SurfaceCheck::new(&self.triangles, &self.rest_positions))
    }

    /// The smallest gap of any free node at positions `x` (full) from any collider where it is
    /// at time `t` (s), m ([`Collider::gap`](crate::energy::Collider::gap): signed for planes and spheres, the distance to
    /// the surface for meshes); `None` without colliders.
    pub fn closest_collider_distance(&self, x: &[f64], t: f64) -> Option<f64> {
        if self.colliders.is_empty() {
            return None;
        }
        let fixed = &self.system.fixed;
        let closest = (0..fixed.len())
            .filter(|&i| !fixed[i])
            .flat_map(|i| {
                let p = nalgebra::Vector3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2]);
                self.colliders.iter().map(move |c| c.gap(&p, t))
            })
            .fold(f64::INFINITY, f64::min);
        Some(closest)
    }

    /// A fingerprint of everything that decides the scene's trajectory from a given start —
    /// nodes, every energy term and its parameters, colliders and their motion, contact and
    /// solver settings — but not its name, description, method, step or step count, which a
    /// study sets itself. Two scenes with the same fingerprint give the same reference
    /// solution.
    pub fn fingerprint(&self) -> u64 {
        let mut s = self.clone();
        s.name.clear();
        s.description.clear();
        s.mesh = None;
        (s.method, s.dt, s.steps) = (Method::BackwardEuler, 0.0, 0);
        crate::io::fnv1a(format!("{s:?}").as_bytes())
    }

    /// A simulation of the scene with another method, step and solver settings: the builder
    /// every study takes (`|m, h, s| scene.simulation_with(m, h, s)`).
    pub fn simulation_with(
        &self,
        method: Method,
        dt: f64,
        settings: &SolverSettings,
    ) -> Result<Simulation, SceneError> {
        let mut s = self.clone();
        (s.method, s.dt, s.solver) = (method, dt, settings.clone());
        s.simulation()
    }

    /// A simulation of the scene. Fails if the method needs a solve and every node is fixed,
    /// or if the scene has colliders and the method cannot keep its end positions outside them
    /// ([`Method::solves_for_end_positions`]).
    pub fn simulation(&self) -> Result<Simulation, SceneError> {
        if self.has_contact() && !self.method.solves_for_end_positions() {
            let why = if self.method.is_explicit() {
                "an explicit rule has no line search to keep vertices outside colliders"
            } else {
                "its end positions are extrapolated past the solved point, and can cross a collider"
            };
            let with = if self.colliders.is_empty() {
                "self-contact"
            } else {
                "colliders"
            };
            return Err(field(
                "integrator.method",
                format!(
                    "{} cannot be used with {with}: {why}; use backward-euler or bdf2",
                    self.method.name()
                ),
            ));
        }
        if !self.method.is_explicit() && self.system.free_dof_count() == 0 {
            return Err(field(
                "nodes",
                format!(
                    "every node is fixed, but {} needs a solve: free at least one node",
                    self.method.name()
                ),
            ));
        }
        Ok(Simulation::new(
            self.system.clone(),
            self.energy()?,
            self.method,
            self.dt,
            self.solver.clone(),
        )?)
    }
}
