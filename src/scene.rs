//! Scene files (TOML): the schema, its validation, and the built-in scenes.
//!
//! Every error is one line naming the field and the problem (`nodes[3].mass: must be finite
//! and > 0 kg, got -1`), or the line and column of a syntax error. See README.md for the
//! schema; unknown keys are rejected, so a typo never silently falls back to a default.

use crate::cloth::{ClothSpec, Orientation, Pinning};
use crate::energy::{
    Collider, Contact, Damping, DihedralBending, EnergySet, Gravity, Membrane, QuadraticBending,
    Shape, Spring, Springs,
};
use crate::error::ModelError;
use crate::integrator::Method;
use crate::solver::{
    HessianStrategy, InitialGuess, LineSearchKind, Parallelism, SolverSettings, UnconvergedPolicy,
};
use crate::{Simulation, System};
use nalgebra::Vector3;
use serde::Deserialize;
use std::fmt;

/// A scene file could not be used.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum SceneError {
    /// Not valid UTF-8.
    Encoding {
        /// offset of the first bad byte
        byte: usize,
    },
    /// TOML syntax or type error.
    Syntax {
        /// 1-based line
        line: usize,
        /// 1-based column
        column: usize,
        /// the key at that place, if known (`integrator.dt`)
        field: Option<String>,
        /// what is wrong
        message: String,
    },
    /// A field with a bad value.
    Field {
        /// dotted path (`springs[2].stiffness`)
        field: String,
        /// what is wrong
        problem: String,
    },
}

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SceneError::Encoding { byte } => {
                write!(f, "not valid UTF-8 (first bad byte at offset {byte})")
            }
            SceneError::Syntax {
                line,
                column,
                field,
                message,
            } => {
                write!(f, "line {line}, column {column}: ")?;
                if let Some(field) = field {
                    write!(f, "{field}: ")?;
                }
                write!(f, "{message}")
            }
            SceneError::Field { field, problem } => write!(f, "{field}: {problem}"),
        }
    }
}

impl std::error::Error for SceneError {}

fn field(field: impl Into<String>, problem: impl Into<String>) -> SceneError {
    SceneError::Field {
        field: field.into(),
        problem: problem.into(),
    }
}

impl From<ModelError> for SceneError {
    fn from(e: ModelError) -> Self {
        match e {
            ModelError::Mass { node, mass } => field(
                format!("nodes[{node}].mass"),
                format!("must be finite and > 0 kg, got {mass}"),
            ),
            ModelError::NonFinite { node, quantity } => {
                field(format!("nodes[{node}].{quantity}"), "must be finite")
            }
            ModelError::NoSuchNode {
                element,
                index,
                node,
                count,
            } => field(
                format!("{element}s[{index}].nodes"),
                format!("node {node} does not exist (the scene has {count} nodes)"),
            ),
            ModelError::RepeatedNode {
                element,
                index,
                node,
            } => field(
                format!("{element}s[{index}].nodes"),
                format!("uses node {node} twice"),
            ),
            ModelError::Parameter {
                element,
                index,
                parameter,
                requirement,
                value,
            } => field(
                format!("{element}s[{index}].{parameter}"),
                format!("must be {requirement}, got {value}"),
            ),
            ModelError::Setting { setting, problem } => field(setting, problem),
            other => field("scene", other.to_string()),
        }
    }
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawScene {
    name: Option<String>,
    description: Option<String>,
    gravity: Option<[f64; 3]>,
    integrator: Option<RawIntegrator>,
    solver: Option<RawSolver>,
    nodes: Option<Vec<RawNode>>,
    springs: Option<Vec<RawSpring>>,
    cloth: Option<RawCloth>,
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
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawIntegrator {
    method: Option<String>,
    dt: Option<f64>,
    steps: Option<i64>,
    beta: Option<f64>,
    theta: Option<f64>,
    gamma: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawSolver {
    line_search: Option<String>,
    tolerance: Option<f64>,
    gradient_tolerance: Option<f64>,
    max_iterations: Option<i64>,
    hessian: Option<String>,
    on_unconverged: Option<String>,
    max_step: Option<f64>,
    initial_guess: Option<String>,
    threads: Option<i64>,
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
}

/// A validated scene: the system, its springs, how to integrate it and how to solve each step.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// scene name
    pub name: String,
    /// one-line description
    pub description: String,
    /// gravity g, m/s²
    pub gravity: [f64; 3],
    /// integration rule
    pub method: Method,
    /// time step h, s
    pub dt: f64,
    /// number of steps
    pub steps: usize,
    /// solver settings
    pub solver: SolverSettings,
    /// nodes
    pub system: System,
    /// springs
    pub springs: Vec<Spring>,
    /// triangles of a generated cloth (empty for spring networks)
    pub triangles: Vec<[usize; 3]>,
    /// the rest shape of the cloth's membrane and hinges (full flat positions; empty for
    /// spring networks)
    pub rest_positions: Vec<f64>,
    /// the cloth generator, if the scene uses one
    pub cloth: Option<ClothSpec>,
    /// colliders
    pub colliders: Vec<Collider>,
    /// barrier activation distance d̂, m
    pub contact_distance: f64,
    /// friction's stick velocity ε_v, m/s: slower slips count as sticking
    pub stick_velocity: f64,
    /// St. Venant–Kirchhoff membrane on the cloth's triangles: (Young's modulus Pa, Poisson
    /// ratio, thickness m), rest shape the initial mesh
    pub membrane: Option<(f64, f64, f64)>,
    /// (mass-proportional α 1/s, stiffness-proportional β s) damping
    pub damping: (f64, f64),
    /// bending of the cloth's triangles by a hinge model, stiffness k_b in J (`None` when the
    /// cloth bends by springs or not at all)
    pub bending: Option<(BendingModel, f64)>,
}

/// How a cloth's triangles resist bending when the cloth has a bending stiffness.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BendingModel {
    /// discrete-shell dihedral-angle bending ([`DihedralBending`])
    Dihedral,
    /// the quadratic (isometric) model ([`QuadraticBending`]): constant Hessian
    Quadratic,
}

/// The built-in scenes: `(name, TOML source)`.
pub const BUILTIN: [(&str, &str); 9] = [
    ("cloth", include_str!("../scenes/cloth.toml")),
    ("chain", include_str!("../scenes/chain.toml")),
    ("smooth-chain", include_str!("../scenes/smooth-chain.toml")),
    ("cloth-ground", include_str!("../scenes/cloth-ground.toml")),
    ("cloth-sphere", include_str!("../scenes/cloth-sphere.toml")),
    ("shell-sphere", include_str!("../scenes/shell-sphere.toml")),
    ("stiff-cloth", include_str!("../scenes/stiff-cloth.toml")),
    (
        "stiff-cloth-springs",
        include_str!("../scenes/stiff-cloth-springs.toml"),
    ),
    ("bench-cloth", include_str!("../scenes/bench-cloth.toml")),
];

/// The TOML source of a built-in scene.
pub fn builtin(name: &str) -> Option<&'static str> {
    BUILTIN.iter().find(|(n, _)| *n == name).map(|(_, s)| *s)
}

fn finite_positive(name: &str, v: f64, unit: &str) -> Result<f64, SceneError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(field(
            name,
            format!("must be finite and > 0 {unit}, got {v}"),
        ))
    }
}

fn count(name: &str, v: i64) -> Result<usize, SceneError> {
    if v > 0 {
        usize::try_from(v).map_err(|_| field(name, format!("too large: {v}")))
    } else {
        Err(field(name, format!("must be > 0, got {v}")))
    }
}

/// Every free node must start strictly outside every collider.
fn check_outside(system: &System, colliders: &[Collider], cloth: bool) -> Result<(), SceneError> {
    if colliders.is_empty() {
        return Ok(());
    }
    for (j, c) in colliders.iter().enumerate() {
        let inside = system
            .free_nodes()
            .into_iter()
            .map(|i| (i, c.signed_distance(&system.position(i), 0.0)))
            .find(|(_, d)| d.is_nan() || *d <= 0.0);
        if let Some((node, d)) = inside {
            let what = if cloth {
                format!("cloth vertex {node}")
            } else {
                format!("nodes[{node}]")
            };
            return Err(field(
                format!("colliders[{j}]"),
                format!("{what} starts inside or on the collider (signed distance {d:e} m)"),
            ));
        }
    }
    Ok(())
}

/// Parses a method name with its optional parameters.
pub fn parse_method(
    name: &str,
    beta: Option<f64>,
    theta: Option<f64>,
    gamma: Option<f64>,
    key: &str,
) -> Result<Method, SceneError> {
    let m = Method::from_name(name).ok_or_else(|| {
        field(
            key,
            format!(
                "unknown method `{name}` (expected one of: {})",
                Method::NAMES.join(", ")
            ),
        )
    })?;
    Ok(m.with_parameters(beta, theta, gamma)?)
}

/// Parses a line-search name.
pub fn parse_line_search(name: &str, key: &str) -> Result<LineSearchKind, SceneError> {
    LineSearchKind::from_name(name).ok_or_else(|| {
        let names: Vec<&str> = LineSearchKind::ALL.iter().map(|k| k.name()).collect();
        field(
            key,
            format!(
                "unknown line search `{name}` (expected one of: {})",
                names.join(", ")
            ),
        )
    })
}

/// 1-based (line, column) of a byte offset, and the dotted key written there.
fn locate(text: &str, offset: usize) -> (usize, usize, Option<String>) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |p| p + 1);
    let column = before[line_start..].chars().count() + 1;
    let line_text = text[line_start..].lines().next().unwrap_or("");
    let key = line_text
        .split_once('=')
        .map(|(k, _)| k.trim().to_string())
        .filter(|k| !k.is_empty() && !k.starts_with('['));
    // The table this line belongs to, with an index for arrays of tables.
    let mut table: Option<String> = None;
    let mut array_counts: std::collections::HashMap<String, usize> = Default::default();
    for l in text[..line_start].lines() {
        let t = l.trim();
        if let Some(name) = t
            .strip_prefix("[[")
            .and_then(|r| r.split_once("]]"))
            .map(|(n, _)| n.trim().to_string())
        {
            let c = array_counts.entry(name.clone()).or_insert(0);
            table = Some(format!("{name}[{c}]"));
            *c += 1;
        } else if let Some(name) = t
            .strip_prefix('[')
            .and_then(|r| r.split_once(']'))
            .map(|(n, _)| n.trim().to_string())
        {
            table = Some(name);
        }
    }
    let field = match (table, key) {
        (Some(t), Some(k)) => Some(format!("{t}.{k}")),
        (None, Some(k)) => Some(k),
        (Some(t), None) => Some(t),
        (None, None) => None,
    };
    (line, column, field)
}

impl Scene {
    /// Parses and validates a scene from bytes (checking the encoding first).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, SceneError> {
        let text = std::str::from_utf8(bytes).map_err(|e| SceneError::Encoding {
            byte: e.valid_up_to(),
        })?;
        Self::parse(text)
    }

    /// Parses and validates a scene.
    ///
    /// ```
    /// use optistep::scene::Scene;
    /// let s = Scene::parse(optistep::scene::builtin("chain").unwrap()).unwrap();
    /// assert_eq!(s.system.node_count(), 5);
    /// let e = Scene::parse("[integrator]\ndt = -1.0\n[[nodes]]\nposition = [0.0, 0.0, 0.0]\nmass = 1.0\n").unwrap_err();
    /// assert_eq!(e.to_string(), "integrator.dt: must be finite and > 0 s, got -1");
    /// ```
    pub fn parse(text: &str) -> Result<Self, SceneError> {
        let raw: RawScene = toml::from_str(text).map_err(|e| {
            let (line, column, field) = e.span().map_or((1, 1, None), |s| locate(text, s.start));
            SceneError::Syntax {
                line,
                column,
                field,
                message: e.message().trim().replace('\n', " "),
            }
        })?;
        let gravity = raw.gravity.unwrap_or([0.0, -9.81, 0.0]);
        if gravity.iter().any(|g| !g.is_finite()) {
            return Err(field("gravity", "must be finite"));
        }
        let integ = raw.integrator.unwrap_or_default();
        let method = parse_method(
            integ.method.as_deref().unwrap_or("backward-euler"),
            integ.beta,
            integ.theta,
            integ.gamma,
            "integrator.method",
        )?;
        let dt = finite_positive("integrator.dt", integ.dt.unwrap_or(0.01), "s")?;
        let steps = count("integrator.steps", integ.steps.unwrap_or(100))?;
        let solver = Self::solver(raw.solver.unwrap_or_default())?;

        let mut membrane = None;
        let mut bending = None;
        let (system, springs, triangles, rest_positions, cloth) = match (raw.cloth, raw.nodes) {
            (Some(_), Some(_)) => {
                return Err(field(
                    "cloth",
                    "a scene has either [cloth] or [[nodes]], not both",
                ))
            }
            (None, None) => {
                return Err(field(
                    "nodes",
                    "the scene has no nodes (add [[nodes]] or a [cloth] table)",
                ))
            }
            (Some(c), None) => {
                if raw.springs.is_some() {
                    return Err(field(
                        "springs",
                        "[[springs]] need [[nodes]]; a [cloth] makes its own springs",
                    ));
                }
                if let Some(y) = c.youngs_modulus.filter(|y| *y != 0.0) {
                    let params = (
                        y,
                        c.poisson_ratio.unwrap_or(0.3),
                        c.thickness.unwrap_or(1e-3),
                    );
                    // Validate now, naming the fields.
                    Membrane::new(&[], &[], params.0, params.1, params.2).map_err(|e| match e {
                        ModelError::Parameter {
                            parameter,
                            requirement,
                            value,
                            ..
                        } => field(
                            format!("cloth.{parameter}"),
                            format!("must be {requirement}, got {value}"),
                        ),
                        other => other.into(),
                    })?;
                    membrane = Some(params);
                }
                let model = c.bending_model.clone();
                let mut spec = Self::cloth(c)?;
                match model.as_deref() {
                    None | Some("springs") => {}
                    Some(m @ ("dihedral" | "quadratic")) => {
                        let model = if m == "dihedral" {
                            BendingModel::Dihedral
                        } else {
                            BendingModel::Quadratic
                        };
                        if spec.bending > 0.0 {
                            bending = Some((model, spec.bending));
                        }
                        spec.bending = 0.0;
                    }
                    Some(m) => {
                        return Err(field(
                            "cloth.bending_model",
                            format!(
                            "unknown bending model `{m}` (expected springs, dihedral or quadratic)"
                        ),
                        ))
                    }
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
            (None, Some(nodes)) => {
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
                for (i, s) in raw.springs.unwrap_or_default().iter().enumerate() {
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
        let raw_contact = raw.contact.unwrap_or_default();
        let contact_distance = finite_positive(
            "contact.distance",
            raw_contact.distance.unwrap_or(1e-3),
            "m",
        )?;
        let stick_velocity = finite_positive(
            "contact.stick_velocity",
            raw_contact.stick_velocity.unwrap_or(1e-3),
            "m/s",
        )?;
        let colliders = raw
            .colliders
            .unwrap_or_default()
            .into_iter()
            .enumerate()
            .map(|(i, c)| Self::collider(i, c))
            .collect::<Result<Vec<_>, _>>()?;
        check_outside(&system, &colliders, cloth.is_some())?;
        let raw_damping = raw.damping.unwrap_or_default();
        let mut damping = (0.0, 0.0);
        for (name, v, slot) in [
            ("damping.mass", raw_damping.mass, &mut damping.0),
            ("damping.stiffness", raw_damping.stiffness, &mut damping.1),
        ] {
            if let Some(v) = v {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(field(name, format!("must be finite and >= 0, got {v}")));
                }
                *slot = v;
            }
        }
        Ok(Scene {
            bending,
            damping,
            membrane,
            colliders,
            contact_distance,
            stick_velocity,
            name: raw.name.unwrap_or_else(|| "scene".into()),
            description: raw.description.unwrap_or_default(),
            gravity,
            method,
            dt,
            steps,
            solver,
            system,
            springs,
            triangles,
            rest_positions,
            cloth,
        })
    }

    fn collider(i: usize, c: RawCollider) -> Result<Collider, SceneError> {
        let key = |f: &str| format!("colliders[{i}].{f}");
        let vector = |f: &str, v: Option<[f64; 3]>| -> Result<Vector3<f64>, SceneError> {
            let v = v.ok_or_else(|| field(key(f), format!("required for a {}", c.kind)))?;
            if v.iter().any(|x| !x.is_finite()) {
                return Err(field(key(f), "must be finite"));
            }
            Ok(Vector3::from(v))
        };
        let shape = match c.kind.as_str() {
            "plane" => {
                let normal = vector("normal", c.normal)?;
                let len = normal.norm();
                if len.is_nan() || len < 1e-12 {
                    return Err(field(key("normal"), "must be a non-zero vector"));
                }
                Shape::Plane {
                    point: vector("point", c.point)?,
                    normal: normal / len,
                }
            }
            "sphere" => Shape::Sphere {
                center: vector("center", c.center)?,
                radius: finite_positive(
                    &key("radius"),
                    c.radius
                        .ok_or_else(|| field(key("radius"), "required for a sphere"))?,
                    "m",
                )?,
            },
            k => {
                return Err(field(
                    key("kind"),
                    format!("unknown collider `{k}` (expected plane or sphere)"),
                ))
            }
        };
        let friction = c.friction.unwrap_or(0.0);
        if !(friction.is_finite() && friction >= 0.0) {
            return Err(field(
                key("friction"),
                format!("must be finite and >= 0, got {friction}"),
            ));
        }
        let velocity = match c.velocity {
            Some(v) => vector("velocity", Some(v))?,
            None => Vector3::zeros(),
        };
        let mut path = Vec::new();
        if let Some(keys) = c.path {
            if c.velocity.is_some() {
                return Err(field(key("path"), "give either velocity or path, not both"));
            }
            if keys.is_empty() {
                return Err(field(
                    key("path"),
                    "needs at least one [t, dx, dy, dz] keyframe",
                ));
            }
            for (k, [t, dx, dy, dz]) in keys.into_iter().enumerate() {
                if ![t, dx, dy, dz].iter().all(|v| v.is_finite()) {
                    return Err(field(format!("{}[{k}]", key("path")), "must be finite"));
                }
                if let Some(&(previous, _)) = path.last() {
                    if t <= previous {
                        return Err(field(
                            format!("{}[{k}]", key("path")),
                            format!("times must increase, got {t} after {previous}"),
                        ));
                    }
                }
                path.push((t, Vector3::new(dx, dy, dz)));
            }
        }
        Ok(Collider {
            shape,
            velocity,
            friction,
            path,
        })
    }

    fn solver(raw: RawSolver) -> Result<SolverSettings, SceneError> {
        let mut s = SolverSettings::default();
        if let Some(name) = raw.line_search {
            s.line_search = parse_line_search(&name, "solver.line_search")?;
        }
        if let Some(t) = raw.tolerance {
            s.tolerance = finite_positive("solver.tolerance", t, "m/s")?;
        }
        if let Some(t) = raw.gradient_tolerance {
            if !(t.is_finite() && t >= 0.0) {
                return Err(field(
                    "solver.gradient_tolerance",
                    format!("must be finite and >= 0, got {t}"),
                ));
            }
            s.gradient_tolerance = t;
        }
        if let Some(m) = raw.max_iterations {
            s.max_iterations = count("solver.max_iterations", m)?;
        }
        if let Some(h) = raw.hessian {
            s.hessian = HessianStrategy::from_name(&h).ok_or_else(|| {
                field(
                    "solver.hessian",
                    format!("unknown Hessian mode `{h}` (expected projected, exact or adaptive)"),
                )
            })?;
        }
        if let Some(p) = raw.on_unconverged {
            s.on_unconverged = UnconvergedPolicy::from_name(&p).ok_or_else(|| {
                field(
                    "solver.on_unconverged",
                    format!("unknown policy `{p}` (expected error or accept)"),
                )
            })?;
        }
        if let Some(m) = raw.max_step {
            s.max_step = Some(finite_positive("solver.max_step", m, "m")?);
        }
        if let Some(g) = raw.initial_guess {
            s.initial_guess = match g.as_str() {
                "predictor" => InitialGuess::Predictor,
                "predictor-with-gravity" => InitialGuess::PredictorWithGravity,
                "previous" => InitialGuess::Previous,
                _ => {
                    return Err(field(
                        "solver.initial_guess",
                        format!("unknown initial guess `{g}` (expected predictor, predictor-with-gravity or previous)"),
                    ))
                }
            };
        }
        if let Some(t) = raw.threads {
            s.parallelism = match t {
                1 => Parallelism::Sequential,
                t if t >= 0 => Parallelism::Threads(t as usize),
                t => {
                    return Err(field(
                        "solver.threads",
                        format!("must be >= 0 (0 = all cores), got {t}"),
                    ))
                }
            };
        }
        Ok(s)
    }

    fn cloth(c: RawCloth) -> Result<ClothSpec, SceneError> {
        let d = ClothSpec::default();
        let resolution = usize::try_from(c.resolution).map_err(|_| {
            field(
                "cloth.resolution",
                format!(
                    "must be in [2, {}], got {}",
                    crate::cloth::MAX_RESOLUTION,
                    c.resolution
                ),
            )
        })?;
        let pinned = match c.pinned {
            None => d.pinned,
            Some(RawPins::Named(n)) => match n.as_str() {
                "none" => Pinning::None,
                "corners" => Pinning::Corners,
                "all-corners" => Pinning::AllCorners,
                "edge" => Pinning::Edge,
                _ => {
                    return Err(field(
                        "cloth.pinned",
                        format!("unknown pinning `{n}` (expected none, corners, all-corners, edge or a list of vertex indices)"),
                    ))
                }
            },
            Some(RawPins::List(list)) => Pinning::Vertices(
                list.iter()
                    .map(|&v| usize::try_from(v).map_err(|_| field("cloth.pinned", format!("vertex {v} does not exist"))))
                    .collect::<Result<_, _>>()?,
            ),
        };
        let orientation = match c.orientation.as_deref() {
            None | Some("horizontal") => Orientation::Horizontal,
            Some("hanging") => Orientation::Hanging,
            Some(o) => {
                return Err(field(
                    "cloth.orientation",
                    format!("unknown orientation `{o}` (expected horizontal or hanging)"),
                ))
            }
        };
        let size = c.size.unwrap_or(d.size);
        let mass =
            match (c.mass, c.area_density) {
                (Some(_), Some(_)) => return Err(field(
                    "cloth.area_density",
                    "give either cloth.mass (total, kg) or cloth.area_density (kg/m²), not both",
                )),
                (Some(m), None) => m,
                (None, Some(rho)) => {
                    let rest = c.rest_size.unwrap_or(size);
                    finite_positive("cloth.area_density", rho, "kg/m²")? * rest * rest
                }
                (None, None) => d.mass,
            };
        Ok(ClothSpec {
            resolution,
            size,
            rest_size: c.rest_size,
            mass,
            structural: c.structural_stiffness.unwrap_or(d.structural),
            shear: c.shear_stiffness.unwrap_or(d.shear),
            bending: c.bending_stiffness.unwrap_or(d.bending),
            pinned,
            orientation,
            origin: c.origin.unwrap_or(d.origin),
        })
    }

    /// Regenerates a cloth scene at another resolution.
    pub fn set_resolution(&mut self, resolution: usize) -> Result<(), SceneError> {
        let Some(spec) = self.cloth.as_mut() else {
            return Err(field("--resolution", "applies only to [cloth] scenes"));
        };
        spec.resolution = resolution;
        let cloth = spec.build()?;
        self.system = cloth.system;
        self.springs = cloth.springs;
        self.triangles = cloth.triangles;
        self.rest_positions = cloth.rest;
        Ok(())
    }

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
            Some((y, nu, t)) => Some(Membrane::new(
                &self.triangles,
                &self.rest_positions,
                y,
                nu,
                t,
            )?),
            None => None,
        };
        if self.damping.0 > 0.0 || self.damping.1 > 0.0 {
            let mut damping = Damping::new(
                self.damping.0,
                self.damping.1,
                &self.system.masses,
                &self.springs,
                &self.system.positions,
                self.dt,
            );
            if let Some(m) = &membrane {
                damping = damping.with_membrane(m);
            }
            e.push(damping);
        }
        match self.bending {
            Some((BendingModel::Quadratic, kb)) => e.push(QuadraticBending::new(
                &self.triangles,
                &self.rest_positions,
                kb,
            )?),
            Some((BendingModel::Dihedral, kb)) => e.push(DihedralBending::new(
                &self.triangles,
                &self.rest_positions,
                kb,
            )?),
            None => {}
        }
        if let Some(m) = membrane {
            e.push(m);
        }
        if self.gravity.iter().any(|g| g.abs() > 0.0) {
            e.push(Gravity::new(self.gravity, &self.system.masses));
        }
        if !self.colliders.is_empty() {
            let free = self.system.free_nodes();
            let heaviest = free
                .iter()
                .map(|&i| self.system.masses[i])
                .fold(0.0, f64::max);
            let kappa = Contact::stiffness_rule(heaviest, self.gravity, self.contact_distance);
            e.push(
                Contact::new(self.colliders.clone(), free, self.contact_distance, kappa)
                    .with_stick_velocity(self.stick_velocity)
                    .with_masses(&self.system.masses),
            );
        }
        Ok(e)
    }

    /// The smallest signed distance of any free node at positions `x` (full) from any collider
    /// where it is at time `t` (s), m; `None` without colliders.
    pub fn closest_collider_distance(&self, x: &[f64], t: f64) -> Option<f64> {
        if self.colliders.is_empty() {
            return None;
        }
        let fixed = &self.system.fixed;
        let closest = (0..fixed.len())
            .filter(|&i| !fixed[i])
            .flat_map(|i| {
                let p = nalgebra::Vector3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2]);
                self.colliders.iter().map(move |c| c.signed_distance(&p, t))
            })
            .fold(f64::INFINITY, f64::min);
        Some(closest)
    }

    /// A simulation of the scene with another method, step and solver settings: the builder
    /// every study takes (`|m, h, s| scene.simulation_with(m, h, s)`).
    pub fn simulation_with(
        &self,
        method: Method,
        dt: f64,
        settings: &SolverSettings,
    ) -> Result<Simulation, String> {
        let mut s = self.clone();
        (s.method, s.dt, s.solver) = (method, dt, settings.clone());
        s.simulation().map_err(|e| e.to_string())
    }

    /// A simulation of the scene. Fails if the method needs a solve and every node is fixed,
    /// or if the scene has colliders and the method cannot keep its end positions outside them
    /// ([`Method::solves_for_end_positions`]).
    pub fn simulation(&self) -> Result<Simulation, SceneError> {
        if !self.colliders.is_empty() && !self.method.solves_for_end_positions() {
            let why = if self.method.is_explicit() {
                "an explicit rule has no line search to keep vertices outside colliders"
            } else {
                "its end positions are extrapolated past the solved point, and can cross a collider"
            };
            return Err(field(
                "integrator.method",
                format!(
                    "{} cannot be used with colliders: {why}; use backward-euler or bdf2",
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
        )?
        .with_gravity(self.gravity))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        Scene::parse(text).unwrap_err().to_string()
    }

    const NODE: &str = "[[nodes]]\nposition = [0.0, 0.0, 0.0]\nmass = 1.0\n";

    #[test]
    fn builtins_parse() {
        for (name, text) in BUILTIN {
            let s = Scene::parse(text).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(s.name, name);
            s.simulation().unwrap();
        }
    }

    #[test]
    fn errors_name_the_field() {
        assert_eq!(
            err(&format!("[integrator]\nmethod = \"rk4\"\n{NODE}"))
                .split(" (")
                .next()
                .unwrap(),
            "integrator.method: unknown method `rk4`"
        );
        assert!(err(&format!("[solver]\nline_search = \"wolfe\"\n{NODE}"))
            .starts_with("solver.line_search: unknown line search `wolfe`"));
        assert_eq!(
            err(&format!("[integrator]\nsteps = 0\n{NODE}")),
            "integrator.steps: must be > 0, got 0"
        );
        assert_eq!(
            err(&format!("[integrator]\ndt = nan\n{NODE}")),
            "integrator.dt: must be finite and > 0 s, got NaN"
        );
        assert_eq!(
            err("[[nodes]]\nposition = [0.0, 0.0, 0.0]\nmass = -2.0\n"),
            "nodes[0].mass: must be finite and > 0 kg, got -2"
        );
        let two = format!("{NODE}{NODE}");
        assert_eq!(
            err(&format!(
                "{two}[[springs]]\nnodes = [0, 5]\nstiffness = 1.0\n"
            )),
            "springs[0].nodes: node 5 does not exist (the scene has 2 nodes)"
        );
        assert_eq!(
            err(&format!(
                "{two}[[springs]]\nnodes = [1, 1]\nstiffness = 1.0\n"
            )),
            "springs[0].nodes: uses node 1 twice"
        );
        assert_eq!(
            err(&format!(
                "{two}[[springs]]\nnodes = [0, 1]\nstiffness = nan\n"
            )),
            "springs[0].stiffness: must be finite and >= 0, got NaN"
        );
        assert_eq!(
            err(&format!(
                "{two}[[springs]]\nnodes = [0, 1]\nstiffness = -3.0\n"
            )),
            "springs[0].stiffness: must be finite and >= 0, got -3"
        );
    }

    #[test]
    fn syntax_errors_give_line_and_field() {
        let e = Scene::parse(&format!("{NODE}[integrator]\ndt = \"fast\"\n")).unwrap_err();
        match e {
            SceneError::Syntax { line, field, .. } => {
                assert_eq!(line, 5);
                assert_eq!(field.as_deref(), Some("integrator.dt"));
            }
            other => panic!("{other:?}"),
        }
        let e = Scene::parse("gravity = [0.0, \n").unwrap_err();
        assert!(matches!(e, SceneError::Syntax { .. }), "{e:?}");
        assert!(err(&format!("{NODE}[solver]\ntolerence = 1e-3\n"))
            .contains("unknown field `tolerence`"));
        assert!(!err("[[nodes]]\nposition = [0.0, 0.0, 0.0]\n").contains('\n'));
    }

    #[test]
    fn every_node_fixed_needs_no_solve_only_for_explicit_rules() {
        let text = "[[nodes]]\nposition = [0.0, 0.0, 0.0]\nmass = 1.0\nfixed = true\n";
        let s = Scene::parse(text).unwrap();
        assert!(s
            .simulation()
            .unwrap_err()
            .to_string()
            .starts_with("nodes: every node is fixed"));
        let s = Scene::parse(&format!("[integrator]\nmethod = \"forward-euler\"\n{text}")).unwrap();
        assert!(s.simulation().is_ok());
    }

    #[test]
    fn invalid_utf8_is_reported() {
        assert_eq!(
            Scene::from_bytes(b"name = \"\xff\"").unwrap_err(),
            SceneError::Encoding { byte: 8 }
        );
    }
}
