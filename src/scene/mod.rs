//! Scene files (TOML) and the built-in scenes.
//!
//! Every error is one line naming the field and the problem (`nodes[3].mass: must be finite
//! and > 0 kg, got -1`), or the line and column of a syntax error. See README.md for the
//! schema; unknown keys are rejected, so a typo never silently falls back to a default.
//!
//! One job per file: [`SceneError`] and the locating of syntax errors (`error`), the serde
//! schema and its conversion (`schema`), the range checks, each delegated to the type it
//! concerns (`validate`), building the energy and the simulation (`build`), and the built-in
//! scenes (`builtin`).

mod build;
mod builtin;
mod error;
mod mesh;
mod schema;
mod validate;

pub use builtin::{builtin, BUILTIN};
pub use error::SceneError;
pub use mesh::DEFAULT_AREA_DENSITY;
pub use schema::{IntegratorKeys, SolverKeys};

use crate::cloth::ClothSpec;
use crate::energy::{Collider, ContactSettings, DampingCoefficients, MembraneMaterial, Spring};
use crate::integrator::Method;
use crate::solver::SolverSettings;
use crate::System;
use error::{field, locate};
use schema::Files;
use std::path::Path;

/// A validated scene: the system, its springs, how to integrate it and how to solve each step.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// scene name
    pub name: String,
    /// one-line description
    pub description: String,
    /// gravity g, m/s² (declared here once; the scene's energy gets the term)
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
    /// the OBJ file a `[mesh]` cloth was read from, as the scene names it (for messages: the
    /// fingerprint ignores it and hashes what was read)
    pub mesh: Option<String>,
    /// colliders
    pub colliders: Vec<Collider>,
    /// the barrier's range and friction's stick velocity
    pub contact: ContactSettings,
    /// St. Venant–Kirchhoff membrane on the cloth's triangles, rest shape the initial mesh
    pub membrane: Option<MembraneMaterial>,
    /// Rayleigh damping (both zero: none)
    pub damping: DampingCoefficients,
    /// bending of the cloth's triangles by a hinge model (`None` when the cloth bends by
    /// springs or not at all)
    pub bending: Option<Bending>,
}

/// Bending of a cloth's triangles by a hinge model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bending {
    /// which model
    pub model: BendingModel,
    /// bending stiffness `k_b`, J
    pub stiffness: f64,
}

/// How a cloth's triangles resist bending when the cloth has a bending stiffness.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BendingModel {
    /// discrete-shell dihedral-angle bending ([`crate::energy::DihedralBending`])
    Dihedral,
    /// the quadratic (isometric) model ([`crate::energy::QuadraticBending`]): constant Hessian
    Quadratic,
}

impl Scene {
    /// Parses and validates a scene from bytes (checking the encoding first); the files it
    /// names are read relative to the current directory.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, SceneError> {
        Self::from_bytes_in(bytes, Path::new("."))
    }

    /// Parses and validates a scene from bytes, reading the files it names (mesh colliders)
    /// relative to `dir` — the scene file's directory.
    pub fn from_bytes_in(bytes: &[u8], dir: &Path) -> Result<Self, SceneError> {
        let text = std::str::from_utf8(bytes).map_err(|e| SceneError::Encoding {
            byte: e.valid_up_to(),
        })?;
        Self::parse_with(text, Files::Dir(dir))
    }

    /// The built-in scene `name`, parsed, with the files shipped with it; `None` if there is
    /// no such scene.
    ///
    /// ```
    /// use optistep::scene::Scene;
    /// let s = Scene::builtin("drape").unwrap().unwrap();
    /// assert_eq!(s.colliders.len(), 2);
    /// ```
    pub fn builtin(name: &str) -> Option<Result<Self, SceneError>> {
        builtin(name).map(|text| Self::parse_with(text, Files::Builtin))
    }

    /// Parses and validates a scene; the files it names are read relative to the current
    /// directory.
    ///
    /// ```
    /// use optistep::scene::Scene;
    /// let s = Scene::parse(optistep::scene::builtin("chain").unwrap()).unwrap();
    /// assert_eq!(s.system.node_count(), 5);
    /// let e = Scene::parse("[integrator]\ndt = -1.0\n[[nodes]]\nposition = [0.0, 0.0, 0.0]\nmass = 1.0\n").unwrap_err();
    /// assert_eq!(e.to_string(), "integrator.dt: must be finite and > 0 s, got -1");
    /// ```
    pub fn parse(text: &str) -> Result<Self, SceneError> {
        Self::parse_with(text, Files::Dir(Path::new(".")))
    }

    fn parse_with(text: &str, files: Files) -> Result<Self, SceneError> {
        let raw: schema::RawScene = toml::from_str(text).map_err(|e| {
            let (line, column, field) = e.span().map_or((1, 1, None), |s| locate(text, s.start));
            SceneError::Syntax {
                line,
                column,
                field,
                message: e.message().trim().replace('\n', " "),
            }
        })?;
        let scene = raw.into_scene(files)?;
        scene.validate()?;
        Ok(scene)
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
        for (name, _) in BUILTIN {
            let s = Scene::builtin(name)
                .expect("listed")
                .unwrap_or_else(|e| panic!("{name}: {e}"));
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

    /// An unknown table is named where it stands, not after the table before it.
    #[test]
    fn an_unknown_table_is_named_by_its_own_header() {
        let e = Scene::parse(&format!(
            "[integrator]\ndt = 0.01\n[colider]\nkind = \"plane\"\n{NODE}"
        ))
        .unwrap_err();
        match e {
            SceneError::Syntax { line, field, .. } => {
                assert_eq!(line, 3);
                assert_eq!(field.as_deref(), Some("colider"));
            }
            other => panic!("{other:?}"),
        }
        // An unknown key inside a table is still named with its table.
        let e = Scene::parse(&format!("{NODE}[integrator]\nstep = 3\n")).unwrap_err();
        assert_eq!(e.field(), Some("integrator.step"), "{e}");
        // A misspelt array of tables, after another array's entries.
        let e = Scene::parse(&format!("{NODE}{NODE}[[spring]]\nnodes = [0, 1]\n")).unwrap_err();
        assert_eq!(e.field(), Some("spring"), "{e}");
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
