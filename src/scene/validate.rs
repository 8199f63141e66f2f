//! The range checks of a scene, each done by the type it concerns, so a scene file and the
//! command line's overrides go through the same code.

use super::error::{field, in_table, SceneError};
use super::schema::{IntegratorKeys, SolverKeys};
use super::Scene;
use crate::energy::{Collider, Crossing, Shape, SurfaceCheck};
use crate::integrator::check_time_step;
use crate::System;

impl Scene {
    /// Checks every setting an override can change, and that the nodes start outside the
    /// colliders; the error names the scene-file key (`integrator.dt`, `solver.tolerance`,
    /// `colliders[1].radius`).
    pub fn validate(&self) -> Result<(), SceneError> {
        if self.gravity.iter().any(|g| !g.is_finite()) {
            return Err(field("gravity", "must be finite"));
        }
        self.method.with_parameters(None, None, None)?;
        check_time_step(self.dt)?;
        if self.steps == 0 {
            return Err(field("integrator.steps", "must be > 0, got 0"));
        }
        self.solver.validate()?;
        self.contact.validate()?;
        self.damping.validate()?;
        if let Some(m) = &self.membrane {
            m.validate().map_err(|e| in_table(e, "cloth"))?;
        }
        for (i, c) in self.colliders.iter().enumerate() {
            c.validate(i)?;
        }
        let what = |node: usize| match (&self.mesh, &self.cloth) {
            (Some(file), _) => format!("vertex {node} of {file}"),
            (None, Some(_)) => format!("cloth vertex {node}"),
            (None, None) => format!("nodes[{node}]"),
        };
        check_outside(&self.system, &self.colliders, what)?;
        self.check_surface()
    }

    /// Sets overrides of `[integrator]` and `[solver]` keys and the cloth's resolution, and
    /// validates the scene again by the same checks as its file. `names` pairs each given key
    /// (`integrator.dt`) with the name its caller knows it by (`--dt`, `dt=`): an error about
    /// an overridden key names that instead.
    pub fn apply_overrides(
        &mut self,
        integrator: &IntegratorKeys,
        solver: &SolverKeys,
        resolution: Option<usize>,
        names: &[(&str, &str)],
    ) -> Result<(), SceneError> {
        let rename = |e: SceneError| names.iter().fold(e, |e, (key, name)| e.renamed(key, name));
        integrator
            .apply(&mut self.method, &mut self.dt, &mut self.steps)
            .map_err(rename)?;
        solver.apply(&mut self.solver).map_err(rename)?;
        self.validate().map_err(rename)?;
        if let Some(r) = resolution {
            self.set_resolution(r).map_err(rename)?;
            self.validate()?;
        }
        Ok(())
    }

    /// With triangle contact, the cloth must start with no edge through a triangle — its own
    /// (with self-contact) or a mesh collider's — and no edge through a sphere collider.
    fn check_surface(&self) -> Result<(), SceneError> {
        if self.triangles.is_empty() || !self.has_contact() {
            return Ok(());
        }
        let x = &self.system.positions;
        let meshes = self
            .colliders
            .iter()
            .any(|c| matches!(c.shape, Shape::Mesh(_)));
        if self.contact.self_contact || meshes {
            let check = SurfaceCheck::new(&self.triangles, &self.rest_positions)
                .with_colliders(&self.colliders, 0.0);
            let crossing = check
                .crossings(x)
                .into_iter()
                .find(|c| self.contact.self_contact || !matches!(c, Crossing::Cloth { .. }));
            match crossing {
                Some(c @ Crossing::Cloth { .. }) => {
                    return Err(field(
                        "contact.self_contact",
                        format!("the cloth starts self-intersecting: {c}"),
                    ))
                }
                Some(
                    c @ (Crossing::ClothEdge { collider, .. }
                    | Crossing::ColliderEdge { collider, .. }),
                ) => {
                    return Err(field(
                        format!("colliders[{collider}]"),
                        format!("the cloth starts intersecting the mesh: {c}"),
                    ))
                }
                None => {}
            }
        }
        for (j, c) in self.colliders.iter().enumerate() {
            let Shape::Sphere { center, radius } = c.shape else {
                continue;
            };
            let center = center + c.offset(0.0);
            for t in &self.triangles {
                for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
                    let (pa, pb) = (self.system.position(a), self.system.position(b));
                    let d = pb - pa;
                    let s = ((center - pa).dot(&d) / d.norm_squared().max(1e-300)).clamp(0.0, 1.0);
                    if (pa + d * s - center).norm() <= radius {
                        return Err(field(
                            format!("colliders[{j}]"),
                            format!("cloth edge ({a}, {b}) starts through the sphere"),
                        ));
                    }
                }
            }
        }
        Ok(())
    }
}

/// Every free node must start strictly outside every collider.
fn check_outside(
    system: &System,
    colliders: &[Collider],
    what: impl Fn(usize) -> String,
) -> Result<(), SceneError> {
    for (j, c) in colliders.iter().enumerate() {
        let inside = system
            .free_nodes()
            .into_iter()
            .map(|i| (i, c.signed_distance(&system.position(i), 0.0)))
            .find(|(_, d)| d.is_nan() || *d <= 0.0);
        if let Some((node, d)) = inside {
            return Err(field(
                format!("colliders[{j}]"),
                format!(
                    "{} starts inside or on the collider (signed distance {d:e} m)",
                    what(node)
                ),
            ));
        }
    }
    Ok(())
}
