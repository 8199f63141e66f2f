//! The TOML schema (`Raw*`, read by serde with unknown keys refused) and its conversion into a
//! [`Scene`]: names become enums, tables become the library's types. Ranges are checked once,
//! by the types themselves, in [`Scene::validate`].

use super::error::{field, in_table, SceneError};
use super::{Bending, BendingModel, Scene};
use crate::cloth::{ClothSpec, Orientation, Pinning};
use crate::energy::{
    Collider, ContactSettings, DampingCoefficients, MembraneMaterial, Shape, Spring, Springs,
    TriangleMesh,
};
use crate::integrator::Method;
use crate::io::Num;
use crate::solver::{
    HessianStrategy, InitialGuess, LineSearchKind, Parallelism, SaddlePolicy, SolverSettings,
    UnconvergedPolicy,
};
use crate::System;
use nalgebra::Vector3;
use serde::Deserialize;

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawScene {
    name: Option<String>,
    description: Option<String>,
    gravity: Option<[f64; 3]>,
    integrator: Option<IntegratorKeys>,
    solver: Option<SolverKeys>,
    nodes: Option<Vec<RawNode>>,
    springs: Option<Vec<RawSpring>>,
    cloth: Option<RawCloth>,
    mesh: Option<super::mesh::RawMesh>,
    contact: Option<RawContact>,
    colliders: Option<Vec<RawCollider>>,
    damping: Option<RawDamping>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawDamping {
    mass: Option<f64>,
    stiffness: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawContact {
    distance: Option<f64>,
    stick_velocity: Option<f64>,
    self_contact: Option<bool>,
    self_friction: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCollider {
    kind: String,
    point: Option<[f64; 3]>,
    normal: Option<[f64; 3]>,
    center: Option<[f64; 3]>,
    radius: Option<f64>,
    friction: Option<f64>,
    velocity: Option<[f64; 3]>,
    path: Option<Vec<[f64; 4]>>,
    file: Option<String>,
}

/// Where the files a scene names (`colliders[i].file`) are read from.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Files<'a> {
    /// relative to this directory (the scene file's)
    Dir(&'a std::path::Path),
    /// the files shipped with the built-in scenes
    Builtin,
}

impl Files<'_> {
    pub(crate) fn read(&self, name: &str) -> Result<Vec<u8>, String> {
        match self {
            Files::Dir(dir) => {
                let path = dir.join(name);
                std::fs::read(&path).map_err(|e| format!("cannot read {}: {e}", path.display()))
            }
            Files::Builtin => super::builtin::FILES
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, b)| b.to_vec())
                .ok_or_else(|| {
                    let names: Vec<&str> = super::builtin::FILES.iter().map(|f| f.0).collect();
                    format!(
                        "no file {name} is shipped with the built-in scenes (they have: {})",
                        names.join(", ")
                    )
                }),
        }
    }
}

/// The `[integrator]` keys as written, each optional: from a scene file or the command line's
/// overrides, applied by the same code ([`IntegratorKeys::apply`]).
#[derive(Deserialize, Default, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct IntegratorKeys {
    /// `method`
    pub method: Option<String>,
    /// `dt`, s
    pub dt: Option<f64>,
    /// `steps`
    pub steps: Option<i64>,
    /// `beta` (newmark, family)
    pub beta: Option<f64>,
    /// `theta` (family)
    pub theta: Option<f64>,
    /// `gamma` (newmark, family)
    pub gamma: Option<f64>,
}

/// The `[solver]` keys as written, each optional: from a scene file or the command line's
/// overrides, applied by the same code ([`SolverKeys::apply`]).
#[derive(Deserialize, Default, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SolverKeys {
    /// `line_search`
    pub line_search: Option<String>,
    /// `tolerance`, m/s
    pub tolerance: Option<f64>,
    /// `gradient_tolerance`
    pub gradient_tolerance: Option<f64>,
    /// `max_iterations`
    pub max_iterations: Option<i64>,
    /// `hessian`
    pub hessian: Option<String>,
    /// `on_unconverged`
    pub on_unconverged: Option<String>,
    /// `max_step`, m
    pub max_step: Option<f64>,
    /// `initial_guess`
    pub initial_guess: Option<String>,
    /// `threads`
    pub threads: Option<i64>,
    /// `refactor_after` (trust-region)
    pub refactor_after: Option<i64>,
    /// `inner_tolerance` (trust-region)
    pub inner_tolerance: Option<f64>,
    /// `filter`
    pub filter: Option<String>,
    /// `warm_start`
    pub warm_start: Option<i64>,
    /// `reuse_factor`
    pub reuse_factor: Option<i64>,
    /// `trust_region_after` (adaptive)
    pub trust_region_after: Option<i64>,
    /// `nonmonotone` (adaptive)
    pub nonmonotone: Option<f64>,
    /// `preconditioner` (trust-region)
    pub preconditioner: Option<String>,
    /// `preconditioner_precision` (trust-region)
    pub preconditioner_precision: Option<String>,
    /// `ordering`
    pub ordering: Option<String>,
    /// `tension`
    pub tension: Option<String>,
    /// `modification`
    pub modification: Option<String>,
    /// `fallback`
    pub fallback: Option<String>,
    /// `saddles`
    pub saddles: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawNode {
    position: [f64; 3],
    velocity: Option<[f64; 3]>,
    mass: f64,
    fixed: Option<bool>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSpring {
    nodes: [i64; 2],
    stiffness: f64,
    rest_length: Option<f64>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum RawPins {
    Named(String),
    List(Vec<i64>),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCloth {
    resolution: i64,
    size: Option<f64>,
    mass: Option<f64>,
    structural_stiffness: Option<f64>,
    shear_stiffness: Option<f64>,
    bending_stiffness: Option<f64>,
    pinned: Option<RawPins>,
    orientation: Option<String>,
    origin: Option<[f64; 3]>,
    youngs_modulus: Option<f64>,
    bending_model: Option<String>,
    rest_size: Option<f64>,
    area_density: Option<f64>,
    poisson_ratio: Option<f64>,
    thickness: Option<f64>,
    spin: Option<f64>,
}

/// `[cloth]`'s and `[mesh]`'s membrane keys: a membrane if `youngs_modulus` is non-zero.
fn membrane_material(
    table: &str,
    youngs_modulus: Option<f64>,
    poisson_ratio: Option<f64>,
    thickness: Option<f64>,
) -> Result<Option<MembraneMaterial>, SceneError> {
    let Some(y) = youngs_modulus.filter(|y| *y != 0.0) else {
        return Ok(None);
    };
    let material = MembraneMaterial {
        youngs_modulus: y,
        poisson_ratio: poisson_ratio.unwrap_or(0.3),
        thickness: thickness.unwrap_or(1e-3),
    };
    material.validate().map_err(|e| in_table(e, table))?;
    Ok(Some(material))
}

/// `bending_model`: a hinge model, or `None` for bending springs (which only `[cloth]`'s grid
/// has, and are its default).
fn hinge_model(
    table: &str,
    name: Option<&str>,
    springs: bool,
) -> Result<Option<BendingModel>, SceneError> {
    let key = format!("{table}.bending_model");
    match name {
        Some("dihedral") => Ok(Some(BendingModel::Dihedral)),
        Some("quadratic") => Ok(Some(BendingModel::Quadratic)),
        None | Some("springs") if springs => Ok(None),
        None => Ok(None),
        Some(m) => {
            let known: &[&str] = if springs {
                &["springs", "dihedral", "quadratic"]
            } else {
                &["dihedral", "quadratic"]
            };
            Err(crate::error::unknown_name(&key, "bending model", m, known).into())
        }
    }
}

/// A count the schema holds as an integer: negative values cannot be one.
fn count(name: &str, v: i64) -> Result<usize, SceneError> {
    usize::try_from(v).map_err(|_| field(name, format!("must be > 0, got {v}")))
}

/// A count where 0 means "none" (`warm_start`, `reuse_factor`, …).
fn non_negative(name: &str, v: i64) -> Result<usize, SceneError> {
    usize::try_from(v).map_err(|_| field(name, format!("must be >= 0, got {v}")))
}

impl RawScene {
    /// The scene this file describes, its names resolved; not yet range-checked.
    pub(crate) fn into_scene(self, files: Files) -> Result<Scene, SceneError> {
        let (mut method, mut dt, mut steps) = (Method::BackwardEuler, 0.01, 100);
        self.integrator
            .unwrap_or_default()
            .apply(&mut method, &mut dt, &mut steps)?;
        let mut solver = SolverSettings::default();
        self.solver.unwrap_or_default().apply(&mut solver)?;

        let mut membrane = None;
        let mut bending = None;
        let mut mesh_file = None;
        let tables = [
            ("[cloth]", self.cloth.is_some()),
            ("[mesh]", self.mesh.is_some()),
            ("[[nodes]]", self.nodes.is_some()),
        ];
        let given: Vec<&str> = tables.iter().filter(|t| t.1).map(|t| t.0).collect();
        if given.len() > 1 {
            let key = if self.mesh.is_some() { "mesh" } else { "cloth" };
            return Err(field(
                key,
                format!(
                    "a scene has one of [cloth], [mesh] or [[nodes]], not {}",
                    given.join(" and ")
                ),
            ));
        }
        if self.springs.is_some() && self.nodes.is_none() && !given.is_empty() {
            return Err(field(
                "springs",
                format!(
                    "[[springs]] need [[nodes]]; a {} makes its own springs",
                    given[0]
                ),
            ));
        }
        let (system, springs, triangles, rest_positions, cloth) = match (
            self.cloth, self.mesh, self.nodes,
        ) {
            (None, None, None) => {
                return Err(field(
                    "nodes",
                    "the scene has no nodes (add [[nodes]], a [cloth] or a [mesh] table)",
                ))
            }
            (Some(c), _, _) => {
                membrane =
                    membrane_material("cloth", c.youngs_modulus, c.poisson_ratio, c.thickness)?;
                let model = hinge_model("cloth", c.bending_model.as_deref(), true)?;
                let mut spec = c.into_spec()?;
                spec.validate()?;
                if let Some(model) = model {
                    if spec.bending > 0.0 {
                        bending = Some(Bending {
                            model,
                            stiffness: spec.bending,
                        });
                    }
                    spec.bending = 0.0;
                }
                let cloth = spec.build()?;
                (
                    cloth.system,
                    cloth.springs,
                    cloth.triangles,
                    cloth.rest,
                    Some(spec),
                )
            }
            (None, Some(m), _) => {
                membrane =
                    membrane_material("mesh", m.youngs_modulus, m.poisson_ratio, m.thickness)?;
                let model = hinge_model("mesh", m.bending_model.as_deref(), false)?
                    .unwrap_or(BendingModel::Dihedral);
                let k = m.bending_stiffness.unwrap_or(0.0);
                if !(k.is_finite() && k >= 0.0) {
                    return Err(field(
                        "mesh.bending_stiffness",
                        format!("must be finite and >= 0 J, got {}", Num(k)),
                    ));
                }
                if k > 0.0 {
                    bending = Some(Bending {
                        model,
                        stiffness: k,
                    });
                }
                if membrane.is_none() && m.edge_stiffness.unwrap_or(0.0) == 0.0 {
                    return Err(field(
                        "mesh",
                        "nothing resists stretching: give youngs_modulus (a membrane) or edge_stiffness (springs on the edges)",
                    ));
                }
                let cloth = m.to_cloth(files, bending.is_some())?;
                mesh_file = Some(m.file.clone());
                (
                    cloth.system,
                    cloth.springs,
                    cloth.triangles,
                    cloth.rest,
                    None,
                )
            }
            (None, None, Some(nodes)) => {
                let mut system = System::new();
                for n in &nodes {
                    system.add_node(
                        n.position,
                        n.velocity.unwrap_or([0.0; 3]),
                        n.mass,
                        n.fixed.unwrap_or(false),
                    )?;
                }
                let count = system.node_count();
                let mut springs = Vec::new();
                for (i, s) in self.springs.unwrap_or_default().iter().enumerate() {
                    let mut ends = [0usize; 2];
                    for (e, &node) in ends.iter_mut().zip(&s.nodes) {
                        *e = usize::try_from(node)
                            .ok()
                            .filter(|&n| n < count)
                            .ok_or_else(|| {
                                field(
                                    format!("springs[{i}].nodes"),
                                    format!(
                                        "node {node} does not exist (the scene has {count} nodes)"
                                    ),
                                )
                            })?;
                    }
                    let rest = match s.rest_length {
                        Some(r) => r,
                        None => (system.position(ends[0]) - system.position(ends[1])).norm(),
                    };
                    springs.push(Spring::new(ends[0], ends[1], s.stiffness, rest));
                }
                // Validates nodes, distinctness, stiffness and rest length, naming the spring.
                Springs::new(springs.clone(), count)?;
                (system, springs, Vec::new(), Vec::new(), None)
            }
        };
        let raw_contact = self.contact.unwrap_or_default();
        let defaults = ContactSettings::default();
        let contact = ContactSettings {
            distance: raw_contact.distance.unwrap_or(defaults.distance),
            stick_velocity: raw_contact
                .stick_velocity
                .unwrap_or(defaults.stick_velocity),
            self_contact: raw_contact.self_contact.unwrap_or(defaults.self_contact),
            self_friction: raw_contact.self_friction.unwrap_or(defaults.self_friction),
        };
        let colliders = self
            .colliders
            .unwrap_or_default()
            .into_iter()
            .enumerate()
            .map(|(i, c)| c.into_collider(i, files))
            .collect::<Result<Vec<_>, _>>()?;
        let raw_damping = self.damping.unwrap_or_default();
        let damping = DampingCoefficients {
            mass: raw_damping.mass.unwrap_or(0.0),
            stiffness: raw_damping.stiffness.unwrap_or(0.0),
        };
        Ok(Scene {
            name: self.name.unwrap_or_else(|| "scene".into()),
            description: self.description.unwrap_or_default(),
            gravity: self.gravity.unwrap_or([0.0, -9.81, 0.0]),
            method,
            dt,
            steps,
            solver,
            system,
            springs,
            triangles,
            rest_positions,
            cloth,
            mesh: mesh_file,
            colliders,
            contact,
            membrane,
            damping,
            bending,
        })
    }
}

impl IntegratorKeys {
    /// Sets the given keys: names become a [`Method`] (its parameters validated), `steps` a
    /// count. Ranges are checked by [`Scene::validate`].
    pub fn apply(
        &self,
        method: &mut Method,
        dt: &mut f64,
        steps: &mut usize,
    ) -> Result<(), SceneError> {
        if let Some(m) = &self.method {
            *method = Method::parse(m, "integrator.method")?;
        }
        *method = method.with_parameters(self.beta, self.theta, self.gamma)?;
        if let Some(h) = self.dt {
            *dt = h;
        }
        if let Some(n) = self.steps {
            *steps = count("integrator.steps", n)?;
        }
        Ok(())
    }
}

impl SolverKeys {
    /// Sets the given keys on `s`: names become enums, counts integers. Ranges are checked by
    /// [`SolverSettings::validate`].
    pub fn apply(&self, s: &mut SolverSettings) -> Result<(), SceneError> {
        if let Some(name) = &self.line_search {
            s.line_search = LineSearchKind::parse(name, "solver.line_search")?;
        }
        if let Some(t) = self.tolerance {
            s.tolerance = t;
        }
        if let Some(t) = self.gradient_tolerance {
            s.gradient_tolerance = t;
        }
        if let Some(m) = self.max_iterations {
            s.max_iterations = count("solver.max_iterations", m)?;
        }
        if let Some(h) = &self.hessian {
            s.hessian = HessianStrategy::parse(h, "solver.hessian")?;
        }
        if let Some(p) = &self.on_unconverged {
            s.on_unconverged = UnconvergedPolicy::parse(p, "solver.on_unconverged")?;
        }
        if let Some(m) = self.max_step {
            s.max_step = Some(m);
        }
        if let Some(g) = &self.initial_guess {
            s.initial_guess = InitialGuess::parse(g, "solver.initial_guess")?;
        }
        if let Some(t) = self.threads {
            s.parallelism = Parallelism::from_threads(t, "solver.threads")?;
        }
        if let Some(n) = self.refactor_after {
            s.refactor_after = count("solver.refactor_after", n)?;
        }
        if let Some(t) = self.inner_tolerance {
            s.inner_tolerance = t;
        }
        if let Some(n) = self.trust_region_after {
            s.trust_region_after = Some(non_negative("solver.trust_region_after", n)?);
        }
        if let Some(eta) = self.nonmonotone {
            s.nonmonotone = eta;
        }
        if let Some(n) = self.reuse_factor {
            s.reuse_factor = non_negative("solver.reuse_factor", n)?;
        }
        if let Some(n) = self.warm_start {
            s.warm_start = non_negative("solver.warm_start", n)?;
        }
        if let Some(p) = &self.preconditioner {
            s.preconditioner = crate::solver::Preconditioner::parse(p, "solver.preconditioner")?;
        }
        if let Some(p) = &self.preconditioner_precision {
            s.preconditioner_precision =
                crate::solver::Precision::parse(p, "solver.preconditioner_precision")?;
        }
        if let Some(o) = &self.ordering {
            s.ordering = crate::solver::ordering::Ordering::parse(o, "solver.ordering")?;
        }
        if let Some(p) = &self.saddles {
            s.saddles = SaddlePolicy::parse(p, "solver.saddles")?;
        }
        if let Some(f) = &self.fallback {
            s.fallback = HessianStrategy::parse_fallback(f, "solver.fallback")?;
        }
        if let Some(m) = &self.modification {
            s.modification = crate::solver::Modification::parse(m, "solver.modification")?;
        }
        if let Some(t) = &self.tension {
            s.tension = crate::solver::Tension::parse(t, "solver.tension")?;
        }
        if let Some(f) = &self.filter {
            s.filter = crate::solver::Filter::parse(f, "solver.filter")?;
        }
        Ok(())
    }
}

impl RawCloth {
    fn into_spec(self) -> Result<ClothSpec, SceneError> {
        let d = ClothSpec::default();
        let resolution = usize::try_from(self.resolution).map_err(|_| {
            field(
                "cloth.resolution",
                format!(
                    "must be in [2, {}], got {}",
                    crate::cloth::MAX_RESOLUTION,
                    self.resolution
                ),
            )
        })?;
        let pinned = match self.pinned {
            None => d.pinned,
            Some(RawPins::Named(n)) => match n.as_str() {
                "none" => Pinning::None,
                "corners" => Pinning::Corners,
                "all-corners" => Pinning::AllCorners,
                "edge" => Pinning::Edge,
                "edges" => Pinning::Edges,
                _ => {
                    return Err(crate::error::unknown_name(
                        "cloth.pinned",
                        "pinning",
                        &n,
                        &[
                            "none",
                            "corners",
                            "all-corners",
                            "edge",
                            "edges",
                            "a list of vertex indices",
                        ],
                    )
                    .into())
                }
            },
            Some(RawPins::List(list)) => Pinning::Vertices(
                list.iter()
                    .map(|&v| {
                        usize::try_from(v).map_err(|_| {
                            field("cloth.pinned", format!("vertex {v} does not exist"))
                        })
                    })
                    .collect::<Result<_, _>>()?,
            ),
        };
        let orientation = match self.orientation.as_deref() {
            None | Some("horizontal") => Orientation::Horizontal,
            Some("hanging") => Orientation::Hanging,
            Some(o) => {
                return Err(crate::error::unknown_name(
                    "cloth.orientation",
                    "orientation",
                    o,
                    &["horizontal", "hanging"],
                )
                .into())
            }
        };
        let size = self.size.unwrap_or(d.size);
        let mass =
            match (self.mass, self.area_density) {
                (Some(_), Some(_)) => return Err(field(
                    "cloth.area_density",
                    "give either cloth.mass (total, kg) or cloth.area_density (kg/m²), not both",
                )),
                (Some(m), None) => m,
                (None, Some(rho)) => {
                    if !(rho.is_finite() && rho > 0.0) {
                        return Err(field(
                            "cloth.area_density",
                            format!("must be finite and > 0 kg/m², got {}", Num(rho)),
                        ));
                    }
                    let rest = self.rest_size.unwrap_or(size);
                    rho * rest * rest
                }
                (None, None) => d.mass,
            };
        Ok(ClothSpec {
            resolution,
            size,
            rest_size: self.rest_size,
            mass,
            structural: self.structural_stiffness.unwrap_or(d.structural),
            shear: self.shear_stiffness.unwrap_or(d.shear),
            bending: self.bending_stiffness.unwrap_or(d.bending),
            pinned,
            orientation,
            origin: self.origin.unwrap_or(d.origin),
            spin: self.spin.unwrap_or(d.spin),
        })
    }
}

impl RawCollider {
    fn into_collider(self, i: usize, files: Files) -> Result<Collider, SceneError> {
        let key = |f: &str| format!("colliders[{i}].{f}");
        let kind = self.kind.as_str();
        let required = |f: &str, v: Option<[f64; 3]>| -> Result<Vector3<f64>, SceneError> {
            v.map(Vector3::from)
                .ok_or_else(|| field(key(f), format!("required for a {kind}")))
        };
        let shape = match kind {
            "plane" => {
                let normal = required("normal", self.normal)?;
                let len = normal.norm();
                if len.is_nan() || len < 1e-12 {
                    return Err(field(key("normal"), "must be a non-zero vector"));
                }
                Shape::Plane {
                    point: required("point", self.point)?,
                    normal: normal / len,
                }
            }
            "sphere" => Shape::Sphere {
                center: required("center", self.center)?,
                radius: self
                    .radius
                    .ok_or_else(|| field(key("radius"), "required for a sphere"))?,
            },
            "mesh" => {
                let name = self
                    .file
                    .as_deref()
                    .ok_or_else(|| field(key("file"), "required for a mesh (an OBJ file)"))?;
                let bytes = files.read(name).map_err(|e| field(key("file"), e))?;
                let mesh = TriangleMesh::from_obj(name, &bytes)
                    .map_err(|e| field(key("file"), e.to_string()))?;
                Shape::Mesh(std::sync::Arc::new(mesh))
            }
            k => {
                return Err(crate::error::unknown_name(
                    &key("kind"),
                    "collider",
                    k,
                    &["plane", "sphere", "mesh"],
                )
                .into())
            }
        };
        // A key that belongs to another kind is a mistake, not something to ignore.
        let foreign = match kind {
            "plane" => [
                ("center", self.center.is_some()),
                ("radius", self.radius.is_some()),
                ("file", self.file.is_some()),
            ],
            "sphere" => [
                ("point", self.point.is_some()),
                ("normal", self.normal.is_some()),
                ("file", self.file.is_some()),
            ],
            _ => [
                ("point", self.point.is_some()),
                ("normal", self.normal.is_some()),
                ("center", self.center.is_some() || self.radius.is_some()),
            ],
        };
        if let Some((k, _)) = foreign.iter().find(|f| f.1) {
            return Err(field(key(k), format!("does not apply to a {kind}")));
        }
        let mut path = Vec::new();
        if let Some(keys) = self.path {
            if self.velocity.is_some() {
                return Err(field(key("path"), "give either velocity or path, not both"));
            }
            if keys.is_empty() {
                return Err(field(
                    key("path"),
                    "needs at least one [t, dx, dy, dz] keyframe",
                ));
            }
            path = keys
                .into_iter()
                .map(|[t, dx, dy, dz]| (t, Vector3::new(dx, dy, dz)))
                .collect();
        }
        Ok(Collider {
            shape,
            velocity: self.velocity.map_or(Vector3::zeros(), Vector3::from),
            friction: self.friction.unwrap_or(0.0),
            path,
        })
    }
}
