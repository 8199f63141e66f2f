//! Contact with static (or prescribed-motion) colliders as a barrier in the incremental
//! potential, with the line search filtered so that no vertex ever crosses a collider.

mod broad;
mod ccd;
mod distance;
mod friction;
mod jet;
mod mesh;
mod obstacle;
mod pairs;

pub use obstacle::{MeshError, TriangleMesh};

use super::{Energy, HessianMode, HessianTriplets, StepContext};
use crate::error::ModelError;
use crate::io::Num;
use friction::{LaggedPair, Smoothing};
use mesh::{MeshContact, Surface};
use nalgebra::{Matrix3, Vector3};
use std::sync::Arc;
use std::time::Duration;

/// The contact settings of a scene: the barrier's range, friction's stick velocity, and
/// whether the cloth collides with itself.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactSettings {
    /// `d̂`, m: the barrier acts within this distance (default 1e-3)
    pub distance: f64,
    /// `ε_v`, m/s: friction treats slower slips as sticking (default 1e-3)
    pub stick_velocity: f64,
    /// point–triangle and edge–edge barriers between the cloth's own primitives (default off)
    pub self_contact: bool,
    /// Coulomb friction coefficient of self-contact, ≥ 0 (default 0)
    pub self_friction: f64,
}

impl Default for ContactSettings {
    fn default() -> Self {
        Self {
            distance: 1e-3,
            stick_velocity: 1e-3,
            self_contact: false,
            self_friction: 0.0,
        }
    }
}

impl ContactSettings {
    /// `distance` and `stick_velocity` finite and positive, `self_friction` finite and ≥ 0;
    /// the error names the key (`contact.distance`, …).
    pub fn validate(&self) -> Result<(), ModelError> {
        if !(self.self_friction.is_finite() && self.self_friction >= 0.0) {
            return Err(ModelError::Setting {
                setting: "contact.self_friction".into(),
                problem: format!("must be finite and >= 0, got {}", Num(self.self_friction)),
            });
        }
        for (setting, v, unit) in [
            ("contact.distance", self.distance, "m"),
            ("contact.stick_velocity", self.stick_velocity, "m/s"),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ModelError::Setting {
                    setting: setting.into(),
                    problem: format!("must be finite and > 0 {unit}, got {}", Num(v)),
                });
            }
        }
        Ok(())
    }
}

/// A collider: the half-space, ball or triangle mesh the cloth must stay out of.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// The plane through `point` with unit `normal` pointing to the allowed side.
    Plane {
        /// a point of the plane, m
        point: Vector3<f64>,
        /// unit normal towards the allowed side
        normal: Vector3<f64>,
    },
    /// A ball of `radius` around `center`; vertices stay outside.
    Sphere {
        /// centre, m
        center: Vector3<f64>,
        /// radius, m (> 0)
        radius: f64,
    },
    /// A triangle mesh (in the collider's frame, moved by its motion): cloth vertices stay
    /// off its faces, its vertices off the cloth's faces, and edges off edges.
    Mesh(Arc<TriangleMesh>),
}

/// A collider and its prescribed motion: at time `t` the shape is translated by
/// `velocity · t` plus the keyframed `path` displacement at `t`.
#[derive(Clone, Debug, PartialEq)]
pub struct Collider {
    /// its shape as declared
    pub shape: Shape,
    /// constant velocity of its prescribed motion, m/s (zero for a static collider)
    pub velocity: Vector3<f64>,
    /// keyframes `(tₖ, displacement at tₖ)` (s, m) with increasing times, linear in between
    /// and held before the first and after the last; empty for none
    pub path: Vec<(f64, Vector3<f64>)>,
    /// Coulomb friction coefficient μ ≥ 0 (zero: frictionless)
    pub friction: f64,
}

impl Collider {
    /// A static collider.
    pub fn fixed(shape: Shape) -> Self {
        Self {
            shape,
            velocity: Vector3::zeros(),
            friction: 0.0,
            path: Vec::new(),
        }
    }

    /// The translation of the shape at time `t` (s), m.
    ///
    /// ```
    /// use nalgebra::Vector3;
    /// use optistep::energy::{Collider, Shape};
    /// let mut c = Collider::fixed(Shape::Sphere { center: Vector3::zeros(), radius: 1.0 });
    /// c.path = vec![(0.0, Vector3::zeros()), (1.0, Vector3::new(0.0, 0.5, 0.0))];
    /// assert_eq!(c.offset(0.5), Vector3::new(0.0, 0.25, 0.0));
    /// assert_eq!(c.offset(2.0), Vector3::new(0.0, 0.5, 0.0));
    /// ```
    pub fn offset(&self, t: f64) -> Vector3<f64> {
        let keyed = match self.path.as_slice() {
            [] => Vector3::zeros(),
            [(t0, first), ..] if t <= *t0 => *first,
            [.., (tn, last)] if t >= *tn => *last,
            keys => {
                let k = keys.partition_point(|(tk, _)| *tk <= t);
                let ((ta, a), (tb, b)) = (keys[k - 1], keys[k]);
                a + (b - a) * ((t - ta) / (tb - ta))
            }
        };
        self.velocity * t + keyed
    }

    /// Checks the shape (finite, a positive radius, a unit normal), the friction coefficient
    /// (finite, ≥ 0) and the path (finite keyframes at increasing times); the error names the
    /// field (`radius`, `path[2]`, …) of collider `index`.
    ///
    /// ```
    /// use nalgebra::Vector3;
    /// use optistep::energy::{Collider, Shape};
    /// let c = Collider::fixed(Shape::Sphere { center: Vector3::zeros(), radius: -1.0 });
    /// assert_eq!(c.validate(3).unwrap_err().to_string(),
    ///            "colliders[3].radius: must be finite and > 0 m, got -1");
    /// ```
    pub fn validate(&self, index: usize) -> Result<(), ModelError> {
        let bad = |field: String, problem: String| {
            Err(ModelError::Setting {
                setting: format!("colliders[{index}].{field}"),
                problem,
            })
        };
        let finite = |v: &Vector3<f64>| v.iter().all(|c| c.is_finite());
        match &self.shape {
            &Shape::Plane { point, normal } => {
                if !finite(&point) {
                    return bad("point".into(), "must be finite".into());
                }
                if !finite(&normal) || (normal.norm() - 1.0).abs() > 1e-9 {
                    return bad("normal".into(), "must be a unit vector".into());
                }
            }
            &Shape::Sphere { center, radius } => {
                if !finite(&center) {
                    return bad("center".into(), "must be finite".into());
                }
                if !(radius.is_finite() && radius > 0.0) {
                    return bad(
                        "radius".into(),
                        format!("must be finite and > 0 m, got {}", Num(radius)),
                    );
                }
            }
            // Checked when it was made (TriangleMesh::new).
            Shape::Mesh(_) => {}
        }
        if !(self.friction.is_finite() && self.friction >= 0.0) {
            return bad(
                "friction".into(),
                format!("must be finite and >= 0, got {}", Num(self.friction)),
            );
        }
        if !finite(&self.velocity) {
            return bad("velocity".into(), "must be finite".into());
        }
        for (k, (t, d)) in self.path.iter().enumerate() {
            if !(t.is_finite() && finite(d)) {
                return bad(format!("path[{k}]"), "must be finite".into());
            }
            if let Some((previous, _)) = k.checked_sub(1).map(|j| self.path[j]) {
                if *t <= previous {
                    return bad(
                        format!("path[{k}]"),
                        format!(
                            "times must increase, got {} after {}",
                            Num(*t),
                            Num(previous)
                        ),
                    );
                }
            }
        }
        Ok(())
    }

    /// Signed distance of the point `x` from the collider where it is at time `t` (s), m:
    /// positive on the allowed side. For a mesh, the distance to its surface, negative inside
    /// a closed mesh (by the winding number; an open mesh has no inside).
    pub fn signed_distance(&self, x: &Vector3<f64>, t: f64) -> f64 {
        match &self.shape {
            Shape::Mesh(m) => {
                let p = x - self.offset(t);
                let p = [p[0], p[1], p[2]];
                let d = m.distance(&p);
                if m.is_closed() && m.winding_number(&p) > 0.5 {
                    -d
                } else {
                    d
                }
            }
            _ => self.distance(x, &self.offset(t)).0,
        }
    }

    /// The gap of `x` from the collider at time `t`, m: the signed distance for a plane or a
    /// sphere, the distance to the surface for a mesh (which the cloth never crosses, so it
    /// is outside whenever it started outside).
    pub fn gap(&self, x: &Vector3<f64>, t: f64) -> f64 {
        match &self.shape {
            Shape::Mesh(m) => {
                let p = x - self.offset(t);
                m.distance(&[p[0], p[1], p[2]])
            }
            _ => self.distance(x, &self.offset(t)).0,
        }
    }

    /// Signed distance of `x` with the collider moved by `offset`, its gradient and Hessian;
    /// a mesh is handled by the triangle pairs, and here is infinitely far.
    fn distance(
        &self,
        x: &Vector3<f64>,
        offset: &Vector3<f64>,
    ) -> (f64, Vector3<f64>, Matrix3<f64>) {
        match self.shape {
            Shape::Mesh(_) => (f64::INFINITY, Vector3::zeros(), Matrix3::zeros()),
            Shape::Plane { point, normal } => {
                (normal.dot(&(x - point - offset)), normal, Matrix3::zeros())
            }
            Shape::Sphere { center, radius } => {
                let r = x - center - offset;
                let rho = r.norm();
                if rho < 1e-300 {
                    return (-radius, Vector3::z(), Matrix3::zeros());
                }
                let u = r / rho;
                (
                    rho - radius,
                    u,
                    (Matrix3::identity() - u * u.transpose()) / rho,
                )
            }
        }
    }

    /// Largest `α ∈ [0, 1]` with `x + α dx` on the allowed side, or 1 if it never leaves it.
    fn time_of_impact(&self, x: &Vector3<f64>, dx: &Vector3<f64>, offset: &Vector3<f64>) -> f64 {
        match self.shape {
            Shape::Mesh(_) => 1.0,
            Shape::Plane { point, normal } => {
                let d0 = normal.dot(&(x - point - offset));
                let rate = normal.dot(dx);
                if rate < 0.0 {
                    (d0 / -rate).clamp(0.0, 1.0)
                } else {
                    1.0
                }
            }
            Shape::Sphere { center, radius } => {
                // |r + α dx|² = R²: a α² + 2 b α + c = 0, c > 0 outside
                let r = x - center - offset;
                let (a, b, c) = (
                    dx.norm_squared(),
                    r.dot(dx),
                    r.norm_squared() - radius * radius,
                );
                let disc = b * b - a * c;
                if a == 0.0 || b >= 0.0 || disc < 0.0 {
                    return 1.0;
                }
                // smaller root, in the cancellation-free form c / (−b + √disc)
                (c / (-b + disc.sqrt())).clamp(0.0, 1.0)
            }
        }
    }
}

/// The geometry of a cloth surface checked from outside the solver: the smallest distance of
/// any two primitives that share no vertex (reported per run as `closest_self_distance`), and
/// edges crossing triangles (a scene's start is refused with one).
///
/// ```
/// use optistep::energy::SurfaceCheck;
/// // Two unit triangles 3 mm apart, one above the other.
/// let triangles = [[0, 1, 2], [3, 4, 5]];
/// let x = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0,
///          0.2, 0.2, 3e-3, 1.2, 0.2, 3e-3, 0.2, 1.2, 3e-3];
/// let check = SurfaceCheck::new(&triangles, &x);
/// assert!((check.closest(&x) - 3e-3).abs() < 1e-12);
/// assert!(check.crossing(&x).is_none());
/// ```
#[derive(Clone, Debug)]
pub struct SurfaceCheck {
    mesh: MeshContact,
    reach: f64,
}

/// An edge through a triangle (node indices; a collider's vertices by their index in its mesh).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Crossing {
    /// a cloth edge through a cloth triangle it shares no vertex with
    Cloth {
        /// the edge's nodes
        edge: [usize; 2],
        /// the triangle's nodes
        triangle: [usize; 3],
    },
    /// a cloth edge through a triangle of mesh collider `collider`
    ClothEdge {
        /// the edge's nodes
        edge: [usize; 2],
        /// index of the collider
        collider: usize,
        /// the triangle's vertices in the collider's mesh
        triangle: [usize; 3],
    },
    /// an edge of mesh collider `collider` through a cloth triangle
    ColliderEdge {
        /// index of the collider
        collider: usize,
        /// the edge's vertices in the collider's mesh
        edge: [usize; 2],
        /// the triangle's nodes
        triangle: [usize; 3],
    },
}

impl std::fmt::Display for Crossing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Crossing::Cloth { edge, triangle } => write!(
                f,
                "cloth edge ({}, {}) crosses cloth triangle ({}, {}, {})",
                edge[0], edge[1], triangle[0], triangle[1], triangle[2]
            ),
            Crossing::ClothEdge {
                edge,
                collider,
                triangle,
            } => write!(
                f,
                "cloth edge ({}, {}) crosses triangle ({}, {}, {}) of colliders[{collider}]",
                edge[0], edge[1], triangle[0], triangle[1], triangle[2]
            ),
            Crossing::ColliderEdge {
                collider,
                edge,
                triangle,
            } => write!(
                f,
                "edge ({}, {}) of colliders[{collider}] crosses cloth triangle ({}, {}, {})",
                edge[0], edge[1], triangle[0], triangle[1], triangle[2]
            ),
        }
    }
}

impl SurfaceCheck {
    /// The check of the cloth surface `triangles` with rest positions `rest` (full, flat).
    pub fn new(triangles: &[[usize; 3]], rest: &[f64]) -> Self {
        let cloth = Surface::new(triangles, rest);
        let mean = cloth.edge_rest.iter().map(|l| l.sqrt()).sum::<f64>()
            / cloth.edge_rest.len().max(1) as f64;
        Self {
            mesh: MeshContact::new(rest.len() / 3, cloth, true, 0.0),
            reach: mean,
        }
    }

    /// Adds the mesh colliders among `colliders`, where they are at time `t` (s), to the
    /// crossings looked for.
    pub fn with_colliders(mut self, colliders: &[Collider], t: f64) -> Self {
        for (j, c) in colliders.iter().enumerate() {
            if let Shape::Mesh(m) = &c.shape {
                self.mesh.add_obstacle(j, m.vertices(), m.triangles());
            }
        }
        let offsets: Vec<Vector3<f64>> = colliders.iter().map(|c| c.offset(t)).collect();
        let still = vec![Vector3::zeros(); colliders.len()];
        self.mesh.place(&offsets, &still);
        self
    }

    /// The smallest distance between two primitives of the cloth (point–triangle, edge–edge)
    /// that share no vertex at `x` (full), m: exact among pairs within one mean edge length
    /// of each other (a cloth always has some), infinite with none.
    pub fn closest(&self, x: &[f64]) -> f64 {
        self.mesh.closest_within(x, self.reach, true)
    }

    /// The first edge crossing a triangle at `x`, if there is one.
    pub fn crossing(&self, x: &[f64]) -> Option<Crossing> {
        self.crossings(x).into_iter().next()
    }

    /// Every edge crossing a triangle at `x`.
    pub fn crossings(&self, x: &[f64]) -> Vec<Crossing> {
        self.mesh
            .intersections(x)
            .into_iter()
            .map(|(e, t)| self.crossing_of(e, t))
            .collect()
    }

    fn crossing_of(&self, e: [u32; 2], t: [u32; 3]) -> Crossing {
        let nodes = self.mesh.nodes;
        let node = |v: u32| v as usize;
        if (e[0] as usize) >= nodes {
            let (c, a) = self.mesh.obstacle_vertex(e[0]);
            let (_, b) = self.mesh.obstacle_vertex(e[1]);
            Crossing::ColliderEdge {
                collider: c,
                edge: [a, b],
                triangle: t.map(node),
            }
        } else if (t[0] as usize) >= nodes {
            let (c, _) = self.mesh.obstacle_vertex(t[0]);
            Crossing::ClothEdge {
                edge: e.map(node),
                collider: c,
                triangle: t.map(|v| self.mesh.obstacle_vertex(v).1),
            }
        } else {
            Crossing::Cloth {
                edge: e.map(node),
                triangle: t.map(node),
            }
        }
    }
}

/// `−b'(0.1 d̂)/(κ d̂) = 1.8 ln 10 + 8.1`: the barrier force a tenth of `d̂` from a collider.
const IMPACT_FORCE: f64 = 12.244653167389282;
/// A gap below this fraction of `d̂` at an accepted Newton iterate, and smaller than at the
/// iterate before, doubles `κ` there.
const STIFFEN_BELOW: f64 = 1e-2;
/// `κ` never exceeds this multiple of its initial value.
const KAPPA_GROWTH: f64 = 1e8;

/// An `f64` that a Newton solve updates through `&self` ([`Energy::stiffen`]): the barrier
/// stiffness `κ` and the closest gap it was last raised against, each kept in an atomic cell;
/// every read and write is of one `f64`.
#[derive(Debug, Default)]
struct Shared(std::sync::atomic::AtomicU64);

impl Shared {
    fn new(v: f64) -> Self {
        Self(std::sync::atomic::AtomicU64::new(v.to_bits()))
    }
    fn get(&self) -> f64 {
        f64::from_bits(self.0.load(std::sync::atomic::Ordering::Relaxed))
    }
    fn set(&self, v: f64) {
        self.0
            .store(v.to_bits(), std::sync::atomic::Ordering::Relaxed)
    }
}

impl Clone for Shared {
    fn clone(&self) -> Self {
        Self::new(self.get())
    }
}

impl PartialEq for Shared {
    fn eq(&self, other: &Self) -> bool {
        self.get().to_bits() == other.get().to_bits()
    }
}

/// IPC's smooth log barrier on the signed distance `d` to each collider,
///
/// $$ b(d) = -\kappa\,(d - \hat d)^2 \ln(d/\hat d) \quad (0 < d < \hat d), \qquad 0 \ (d \ge \hat d), $$
///
/// `+∞` for `d ≤ 0`. It is C² at `d̂`, convex on `(0, d̂)`, and grows without bound as `d → 0`,
/// so the minimiser never touches a collider. [`Energy::max_step_fraction`] returns the
/// largest fraction of a step that keeps every vertex outside every collider, times a safety
/// factor of 0.9 (an exact time of impact for planes and spheres), so the line search never
/// tries a penetrating point.
///
/// Stiffness rule: `κ = 0.1 m̄ max(|g|, 1 m/s²) / d̂` with `m̄` the largest free vertex mass,
/// which puts a vertex resting under gravity near `d ≈ 0.1 d̂`; doubled at the start of a step
/// whenever a vertex is closer than `1e-3 d̂`; and, with the vertex masses given
/// ([`Contact::with_masses`]), raised at the start of a step to `m a/(12.24 h d̂)` for every
/// vertex that can reach the barrier's range in the step approaching at speed `a`: the barrier
/// force at `0.1 d̂`, `12.24 κ d̂`, can then stop its momentum within the step, so an impact is
/// absorbed near `0.1 d̂` rather than deep inside the barrier (at most 1e6 times the initial
/// value in all).
///
/// Friction (colliders with `μ > 0`) is IPC's lagged smoothed Coulomb model, a dissipation
/// potential: at the start of each step every pair closer than `d̂` fixes its normal force
/// `λ = −b'(dⁿ)` and its tangent basis `T` at `xⁿ`, and the step adds
///
/// $$ D(x) = \mu \lambda f_0\big(\lVert T^\top (x - x^n - \Delta o) \rVert\big), $$
///
/// with `Δo` the collider's displacement over the step and `f₀` the smoothed slip norm of
/// smoothing (`friction` module) with `ε = ε_v h`: slips below `ε_v` (the stick velocity,
/// default 1e-3 m/s) behave as sticking, faster ones feel the full `μλ`. `D` is convex with a
/// PSD Hessian, so the step stays a minimisation; it is reported as dissipation, not potential
/// energy ([`Energy::dissipation`]). For rules whose unknown is not `xⁿ⁺¹` (implicit midpoint)
/// the slip is measured on the unknown, as for [`Damping`](super::Damping).
///
/// The Hessian pattern is one diagonal block per vertex, present whether or not it is in
/// contact, so the symbolic factorisation survives contact changes.
///
/// Triangle contact ([`Contact::with_surface`]) adds the same barrier on the unsigned distance
/// of primitive pairs: point–triangle and edge–edge pairs of the cloth with itself
/// (`self_contact`) and with mesh colliders, and the cloth's edges and faces against spheres;
/// edge–edge pairs are mollified near parallel (IPC's `ε×`), pairs sharing a vertex are never
/// formed, and CCD (additive conservative advancement) caps every line-search step so that no
/// pair closes more than nine tenths of its gap. Its pairs enter the load and in-Newton rules
/// for `κ` like a vertex and a collider; friction on them (`self_friction`, the mesh or
/// sphere collider's `μ`) is the same lagged law on the closest points' relative slip. Its
/// Hessian pattern is the union of every pair that has been within `d̂`, so it grows (and
/// costs a symbolic analysis) only when a new pair comes into range.
#[derive(Clone, Debug, PartialEq)]
pub struct Contact {
    colliders: Vec<Collider>,
    nodes: Vec<usize>,
    dhat: f64,
    kappa: Shared,
    kappa_initial: f64,
    /// the closest gap at the last accepted iterate (or the step's start): `κ` is raised only
    /// while the gap shrinks
    closest: Shared,
    offsets: Vec<Vector3<f64>>,
    previous_offsets: Vec<Vector3<f64>>,
    stick_velocity: f64,
    smoothing: Smoothing,
    /// mass of each vertex in `nodes` order (empty: no impact rule)
    masses: Vec<f64>,
    /// friction pairs of this step, sorted by vertex slot
    lagged: Vec<LaggedPair>,
    /// triangle pairs: self-contact, mesh colliders, the cloth's edges and faces on spheres
    mesh: Option<MeshContact>,
}

impl Contact {
    /// Contact of the given `nodes` (the free ones) with `colliders` within distance `dhat` (m).
    pub fn new(colliders: Vec<Collider>, nodes: Vec<usize>, dhat: f64, kappa: f64) -> Self {
        let offsets = colliders.iter().map(|c| c.offset(0.0)).collect::<Vec<_>>();
        Self {
            colliders,
            nodes,
            dhat,
            kappa: Shared::new(kappa),
            kappa_initial: kappa,
            closest: Shared::new(f64::INFINITY),
            previous_offsets: offsets.clone(),
            offsets,
            stick_velocity: 1e-3,
            smoothing: Smoothing { epsilon: 1e-5 },
            masses: Vec::new(),
            lagged: Vec::new(),
            mesh: None,
        }
        .with_triangles(None, false, 0.0)
    }

    /// Adds triangle contact for the cloth surface `triangles` (node indices) with rest
    /// positions `rest` (full, flat; its length fixes the node count): the cloth's edges and
    /// faces against sphere colliders, its vertices, edges and faces against mesh colliders,
    /// and, with `self_contact`, against each other with friction coefficient `self_friction`.
    ///
    /// ```
    /// use optistep::energy::{Collider, Contact, Energy, Shape};
    /// use nalgebra::Vector3;
    /// // Two triangles 1 mm apart, one above the other; the barrier acts within 2 mm.
    /// let triangles = [[0, 1, 2], [3, 4, 5]];
    /// let x = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0,
    ///          0.2, 0.2, 1e-3, 1.2, 0.2, 1e-3, 0.2, 1.2, 1e-3];
    /// let contact = Contact::new(vec![], (0..6).collect(), 2e-3, 1.0)
    ///     .with_surface(&triangles, &x, true, 0.0);
    /// assert!(contact.energy(&x) > 0.0);
    /// // Moving the upper triangle down by 2 mm would cross: the step is cut to keep a tenth
    /// // of the gap.
    /// let mut dx = [0.0; 18];
    /// for k in 3..6 { dx[3 * k + 2] = -2e-3; }
    /// let alpha = contact.max_step_fraction(&x, &dx);
    /// assert!(alpha > 0.0 && alpha <= 0.45);
    /// ```
    pub fn with_surface(
        self,
        triangles: &[[usize; 3]],
        rest: &[f64],
        self_contact: bool,
        self_friction: f64,
    ) -> Self {
        self.with_triangles(Some((triangles, rest)), self_contact, self_friction)
    }

    /// (Re)builds triangle contact: over the nodes of `surface`'s rest positions, or, without
    /// one, over the nodes up to the last in `nodes` (mesh colliders against vertices only).
    fn with_triangles(
        mut self,
        surface: Option<(&[[usize; 3]], &[f64])>,
        self_contact: bool,
        self_friction: f64,
    ) -> Self {
        let (triangles, rest, count) = match surface {
            Some((t, r)) => (t, r, r.len() / 3),
            None => (
                &[][..],
                &[][..],
                self.nodes.iter().max().map_or(0, |&m| m + 1),
            ),
        };
        let cloth = Surface::new(triangles, rest);
        let mut mesh = MeshContact::new(count, cloth, self_contact, self_friction);
        let has_faces = !triangles.is_empty();
        for (j, c) in self.colliders.iter().enumerate() {
            match &c.shape {
                Shape::Mesh(m) => mesh.add_obstacle(j, m.vertices(), m.triangles()),
                Shape::Sphere { center, radius } if has_faces => {
                    mesh.add_sphere(j, [center[0], center[1], center[2]], *radius);
                }
                _ => {}
            }
        }
        mesh.collider_friction = self.colliders.iter().map(|c| c.friction).collect();
        let motion: Vec<Vector3<f64>> = self.colliders.iter().map(|_| Vector3::zeros()).collect();
        mesh.place(&self.offsets, &motion);
        self.mesh = mesh.active().then_some(mesh);
        self
    }

    /// Whether the cloth's triangles are in contact with each other.
    pub fn self_contact(&self) -> bool {
        self.mesh.as_ref().is_some_and(|m| m.self_contact)
    }

    /// The smallest distance of any triangle pair in range at `x`, m (infinite without any).
    fn closest_pair(&self, x: &[f64]) -> f64 {
        self.mesh
            .as_ref()
            .map_or(f64::INFINITY, |m| m.closest(x, self.dhat))
    }

    /// Sets the stick velocity `ε_v` (m/s) of friction's smoothing (default 1e-3 m/s).
    pub fn with_stick_velocity(mut self, stick_velocity: f64) -> Self {
        self.stick_velocity = stick_velocity;
        self
    }

    /// Enables the impact rule with the vertex masses `masses` (indexed by node, kg; a node
    /// past the end counts as massless, i.e. is left out of the rule).
    pub fn with_masses(mut self, masses: &[f64]) -> Self {
        self.masses = self
            .nodes
            .iter()
            .map(|&i| masses.get(i).copied().unwrap_or(0.0))
            .collect();
        self
    }

    /// The friction potential of this step at `x` (full positions), J.
    fn friction(&self, x: &[f64]) -> f64 {
        self.lagged
            .iter()
            .map(|f| f.energy(&Self::point(x, self.nodes[f.slot]), &self.smoothing))
            .sum()
    }

    /// Number of pairs with friction in the current step.
    pub fn friction_pairs(&self) -> usize {
        self.lagged.len() + self.mesh.as_ref().map_or(0, |m| m.lagged.len())
    }

    /// The stiffness rule above for the heaviest free vertex and gravity `g`.
    pub fn stiffness_rule(max_mass: f64, gravity: [f64; 3], dhat: f64) -> f64 {
        let g = Vector3::from(gravity).norm().max(1.0);
        0.1 * max_mass * g / dhat
    }

    /// Current barrier stiffness κ, J/m².
    pub fn stiffness(&self) -> f64 {
        self.kappa.get()
    }

    /// The largest `κ` the rules may reach.
    fn kappa_max(&self) -> f64 {
        KAPPA_GROWTH * self.kappa_initial
    }

    /// Raises `κ` to at least `k` (never above the cap).
    fn raise(&self, k: f64) {
        let capped = k.min(self.kappa_max());
        if capped > self.kappa.get() {
            self.kappa.set(capped);
        }
    }

    /// The barrier's activation distance d̂, m.
    pub fn activation_distance(&self) -> f64 {
        self.dhat
    }

    /// Signed distance of each (node, collider) pair at positions `x` (full), m.
    pub fn distances<'a>(&'a self, x: &'a [f64]) -> impl Iterator<Item = f64> + 'a {
        self.nodes.iter().flat_map(move |&i| {
            let p = Vector3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2]);
            self.colliders
                .iter()
                .zip(&self.offsets)
                .map(move |(c, o)| c.distance(&p, o).0)
        })
    }

    fn barrier(&self, d: f64) -> (f64, f64, f64) {
        let (k, dh) = (self.kappa.get(), self.dhat);
        if d >= dh {
            return (0.0, 0.0, 0.0);
        }
        if d <= 0.0 {
            return (f64::INFINITY, 0.0, 0.0);
        }
        let (s, l) = (d - dh, (d / dh).ln());
        let b = -k * s * s * l;
        let db = -k * (2.0 * s * l + s * s / d);
        let ddb = -k * (2.0 * l + 4.0 * s / d - s * s / (d * d));
        (b, db, ddb)
    }

    fn point(x: &[f64], i: usize) -> Vector3<f64> {
        Vector3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2])
    }
}

impl Energy for Contact {
    fn name(&self) -> &str {
        "contact"
    }

    fn energy(&self, x: &[f64]) -> f64 {
        let mut e = 0.0;
        for &i in &self.nodes {
            let p = Self::point(x, i);
            for (c, o) in self.colliders.iter().zip(&self.offsets) {
                e += self.barrier(c.distance(&p, o).0).0;
            }
        }
        if let Some(m) = &self.mesh {
            e += m.energy(x, self.dhat, self.kappa.get()) + m.friction(x, &self.smoothing);
        }
        e + self.friction(x)
    }

    fn dissipation(&self, x: &[f64]) -> f64 {
        self.friction(x)
            + self
                .mesh
                .as_ref()
                .map_or(0.0, |m| m.friction(x, &self.smoothing))
    }

    fn add_gradient(&self, x: &[f64], grad: &mut [f64]) {
        for &i in &self.nodes {
            let p = Self::point(x, i);
            for (c, o) in self.colliders.iter().zip(&self.offsets) {
                let (d, n, _) = c.distance(&p, o);
                let (_, db, _) = self.barrier(d);
                for k in 0..3 {
                    grad[3 * i + k] += db * n[k];
                }
            }
        }
        for f in &self.lagged {
            let i = self.nodes[f.slot];
            let g = f.gradient(&Self::point(x, i), &self.smoothing);
            for k in 0..3 {
                grad[3 * i + k] += g[k];
            }
        }
        if let Some(m) = &self.mesh {
            m.add_gradient(x, grad, self.dhat, self.kappa.get());
            m.add_friction_gradient(x, &self.smoothing, grad);
        }
    }

    fn add_hessian(&self, x: &[f64], mode: HessianMode, out: &mut HessianTriplets) {
        let mut lagged = self.lagged.iter().peekable();
        for (slot, &i) in self.nodes.iter().enumerate() {
            let p = Self::point(x, i);
            let mut block = Matrix3::zeros();
            for (c, o) in self.colliders.iter().zip(&self.offsets) {
                let (d, n, dn) = c.distance(&p, o);
                let (_, db, ddb) = self.barrier(d);
                block += n * n.transpose() * ddb;
                // b' ≤ 0 and ∇²d ⪰ 0 for a sphere: that part is negative semi-definite, so
                // the projection drops it (b'' ≥ 0 on (0, d̂) keeps the rest PSD) and the
                // absolute value turns its sign.
                match mode {
                    HessianMode::Exact => block += dn * db,
                    HessianMode::Absolute => block -= dn * db,
                    HessianMode::Projected => {}
                }
            }
            while let Some(f) = lagged.next_if(|f| f.slot == slot) {
                block += f.hessian(&p, &self.smoothing);
            }
            out.push_block(i, i, &block);
        }
        if let Some(m) = &self.mesh {
            m.add_hessian(
                x,
                Some(mode),
                self.dhat,
                self.kappa.get(),
                &self.smoothing,
                out,
            );
        }
    }

    fn max_step_fraction(&self, x: &[f64], dx: &[f64]) -> f64 {
        let mut alpha = 1.0f64;
        for &i in &self.nodes {
            let (p, v) = (Self::point(x, i), Self::point(dx, i));
            for (c, o) in self.colliders.iter().zip(&self.offsets) {
                let toi = c.time_of_impact(&p, &v, o);
                if toi < 1.0 {
                    alpha = alpha.min(0.9 * toi);
                }
            }
        }
        if let Some(m) = &self.mesh {
            alpha = alpha.min(m.max_step_fraction(x, dx, self.dhat));
        }
        alpha
    }

    /// A collider that moved by more than half the gap towards a vertex during this step's
    /// prescribed motion carries the vertex along its normal, to half the old gap (at most
    /// `d̂/2`): the step then starts feasible. Static colliders never move a vertex.
    fn make_feasible(&self, x: &mut [f64]) {
        for &i in &self.nodes {
            for ((c, o), po) in self
                .colliders
                .iter()
                .zip(&self.offsets)
                .zip(&self.previous_offsets)
            {
                let p = Self::point(x, i);
                let (d_new, n, _) = c.distance(&p, o);
                let (d_old, _, _) = c.distance(&p, po);
                let target = 0.5 * d_old.min(self.dhat);
                if d_old > 0.0 && d_new < target {
                    for k in 0..3 {
                        x[3 * i + k] += (target - d_new) * n[k];
                    }
                }
            }
        }
        if let Some(m) = &self.mesh {
            m.make_feasible(x, self.dhat);
        }
    }

    fn balances_load(&self) -> bool {
        true
    }

    /// Load rule: every vertex within `d̂` whose other forces press it onto a collider with
    /// normal load `L` gets a barrier that carries `L` a tenth of `d̂` away,
    /// `κ ≥ L/(12.24 d̂)` — the static load of a cloth stretched over a sphere, many times the
    /// vertex's weight, as well as the inertia of one landing.
    fn balance_load(&mut self, x: &[f64], rest: &[f64]) {
        let mut needed = 0.0f64;
        for &i in &self.nodes {
            let (p, g) = (Self::point(x, i), Self::point(rest, i));
            for (c, o) in self.colliders.iter().zip(&self.offsets) {
                let (d, n, _) = c.distance(&p, o);
                if d > 0.0 && d < self.dhat {
                    // −∇ of the rest is its force; pressing in is along −n.
                    needed = needed.max(g.dot(&n) / (IMPACT_FORCE * self.dhat));
                }
            }
        }
        if let Some(m) = &self.mesh {
            needed = needed.max(m.largest_load(x, rest, self.dhat) / (IMPACT_FORCE * self.dhat));
        }
        self.raise(needed);
    }

    /// A vertex closer than 1e-2 d̂ at an accepted iterate means the barrier is too weak for
    /// its load: `κ` doubles there, and Newton goes on with the stiffer barrier.
    fn stiffen(&self, x: &[f64]) -> bool {
        let closest = self
            .distances(x)
            .fold(f64::INFINITY, f64::min)
            .min(self.closest_pair(x));
        let k = self.kappa.get();
        // IPC's rule: only a gap that is still closing. Doubling at every iterate below the
        // threshold ran away when the solver took short steps out of it (18 doublings in one
        // step of cloth-sphere at N = 48 under `trust_region_after`).
        let closing = closest < self.closest.get();
        self.closest.set(closest);
        if closest > 0.0 && closest < STIFFEN_BELOW * self.dhat && closing && k < self.kappa_max() {
            self.raise(2.0 * k);
            return true;
        }
        false
    }

    /// The triangle pairs' broad phase and CCD.
    fn take_contact_time(&self) -> Duration {
        self.mesh.as_ref().map_or(Duration::ZERO, |m| m.take_time())
    }

    fn begin_step(&mut self, step: &StepContext) {
        let (x, v, h) = (step.x, step.v, step.h);
        // The colliders where they are at tⁿ and where the step ends, at tⁿ + h.
        for ((o, po), c) in self
            .offsets
            .iter_mut()
            .zip(&mut self.previous_offsets)
            .zip(&self.colliders)
        {
            *po = c.offset(step.t);
            *o = c.offset(step.t + step.h);
        }
        // Triangle pairs are measured, and their friction lagged, with the colliders where
        // they were at tⁿ.
        let motion: Vec<Vector3<f64>> = self
            .offsets
            .iter()
            .zip(&self.previous_offsets)
            .map(|(o, po)| o - po)
            .collect();
        if let Some(m) = &mut self.mesh {
            m.place(&self.previous_offsets, &motion);
        }
        let closest = self
            .distances(x)
            .fold(f64::INFINITY, f64::min)
            .min(self.closest_pair(x));
        if closest < 1e-3 * self.dhat {
            self.raise(2.0 * self.kappa.get());
        }
        self.closest.set(closest);
        // Impact rule: a vertex that can reach the barrier's range this step, approaching at
        // speed a, is stopped within the step by the force at 0.1 d̂: 12.24 κ d̂ ≥ m a/h.
        if !self.masses.is_empty() && v.len() == x.len() {
            for (slot, &i) in self.nodes.iter().enumerate() {
                let (p, vel) = (Self::point(x, i), Self::point(v, i));
                for (c, (o, po)) in self
                    .colliders
                    .iter()
                    .zip(self.offsets.iter().zip(&self.previous_offsets))
                {
                    let (d, n, _) = c.distance(&p, po);
                    let approach = -(vel - (o - po) / h).dot(&n);
                    if approach > 0.0 && d - approach * h < self.dhat {
                        let needed = self.masses[slot] * approach / (h * IMPACT_FORCE * self.dhat);
                        self.raise(needed);
                    }
                }
            }
        }
        // Friction: lag each close pair's normal force and tangent basis at xⁿ, with the
        // colliders where they were at tⁿ.
        self.smoothing = Smoothing {
            epsilon: self.stick_velocity * h,
        };
        self.lagged.clear();
        for (slot, &i) in self.nodes.iter().enumerate() {
            let p = Self::point(x, i);
            for ((c, o), po) in self
                .colliders
                .iter()
                .zip(&self.offsets)
                .zip(&self.previous_offsets)
            {
                if c.friction <= 0.0 {
                    continue;
                }
                let (d, n, _) = c.distance(&p, po);
                let (_, db, _) = self.barrier(d);
                if d > 0.0 && db < 0.0 {
                    self.lagged.push(LaggedPair {
                        slot,
                        mu_lambda: -c.friction * db,
                        tangent: LaggedPair::basis(&n),
                        origin: p + (o - po),
                    });
                }
            }
        }
        let kappa = self.kappa.get();
        if let Some(m) = &mut self.mesh {
            m.lag_friction(x, self.dhat, kappa);
            m.place(&self.offsets, &motion);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn time_of_impact_with_planes_and_spheres() {
        let plane = Collider::fixed(Shape::Plane {
            point: Vector3::zeros(),
            normal: Vector3::new(0.0, 1.0, 0.0),
        });
        let sphere = Collider::fixed(Shape::Sphere {
            center: Vector3::new(0.0, -2.0, 0.0),
            radius: 1.5,
        });
        let c = Contact::new(vec![plane, sphere], vec![0, 1], 0.1, 10.0);
        // node 0 near the plane, node 1 near both (derivatives: tests/derivatives.rs)
        let x = [0.3, 0.04, -0.2, 0.0, 0.07, 0.1];
        // Moving node 0 down by 0.1 hits the plane at α = 0.4.
        let dx = [0.0, -0.1, 0.0, 0.0, 0.0, 0.0];
        assert!((c.max_step_fraction(&x, &dx) - 0.9 * 0.4).abs() < 1e-12);
        // Node 1 straight down towards the sphere top at y = −0.5: it meets the plane first.
        let dx = [0.0, 0.0, 0.0, 0.0, -1.0, 0.0];
        assert!((c.max_step_fraction(&x, &dx) - 0.9 * 0.07).abs() < 1e-12);
        assert!(c.energy(&[0.0, -0.01, 0.0, 0.0, 1.0, 0.0]).is_infinite());
    }

    /// `κ` doubles at an iterate whose gap is below 1e-2 d̂ and still closing; an iterate that
    /// moves out (however close it still is) leaves `κ` alone, and the cap holds.
    #[test]
    fn kappa_doubles_only_while_a_close_gap_shrinks() {
        let plane = Collider::fixed(Shape::Plane {
            point: Vector3::zeros(),
            normal: Vector3::new(0.0, 1.0, 0.0),
        });
        let dhat = 1e-3;
        let mut c = Contact::new(vec![plane], vec![0], dhat, 1.0);
        let at = |gap: f64| [0.0, gap * dhat, 0.0];
        c.begin_step(&StepContext {
            x: &at(0.5),
            v: &[0.0; 3],
            t: 0.0,
            h: 0.01,
        });
        assert_relative_eq!(c.kappa.get(), 1.0);
        // Far inside d̂ but above 1e-2 d̂: no change.
        assert!(!c.stiffen(&at(0.05)));
        // Below the threshold and closer than before: doubled, twice.
        assert!(c.stiffen(&at(5e-3)));
        assert!(c.stiffen(&at(4e-3)));
        assert_relative_eq!(c.kappa.get(), 4.0);
        // Moving out, still below the threshold: kept.
        assert!(!c.stiffen(&at(6e-3)));
        assert!(!c.stiffen(&at(8e-3)));
        assert_relative_eq!(c.kappa.get(), 4.0);
        // Closing again from where it last was.
        assert!(c.stiffen(&at(7e-3)));
        assert_relative_eq!(c.kappa.get(), 8.0);
        // Never past KAPPA_GROWTH × the initial value.
        for k in 0..100 {
            c.stiffen(&at(6e-3 * 0.9f64.powi(k)));
        }
        assert_relative_eq!(c.kappa.get(), KAPPA_GROWTH);
    }
}
