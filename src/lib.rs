//! # optistep
//!
//! Implicit time integration of mechanical systems as minimisation. Every implicit step —
//! backward Euler, trapezoid, implicit midpoint, BDF2, Newmark, the two-rule family — is the
//! minimiser of the incremental potential
//!
//! $$ g(y) = \frac{1}{2 c h^2} \lVert y - \hat y \rVert_M^2 + E(y), $$
//!
//! found by Newton–Raphson with a line search (an argmin `Solver`) over a sparse Cholesky
//! (faer) whose symbolic analysis is reused across iterations and steps.
//!
//! - [`model`]: nodes, masses, pins and the free-DOF numbering;
//! - [`energy`]: the [`energy::Energy`] trait and its terms (springs, membranes, bending,
//!   damping, gravity, contact with friction);
//! - [`integrator`]: the rules, each only `c`, `ŷ` and a rebuild;
//! - [`solver`]: the minimiser and its statistics;
//! - [`Simulation`]: all of it, one step at a time;
//! - [`cloth`]: a generated cloth: vertices, springs, triangles and its rest shape;
//! - [`surface`]: lumped masses, edges and hinge checks of any triangle mesh;
//! - `obj` (feature `scene`): Wavefront OBJ surfaces, vertices in the file's order;
//! - [`derivative_check`]: finite-difference checks for energy terms;
//! - `scene` (feature `scene`): TOML scene files and the built-in scenes;
//! - [`study`]: work–precision, order, line-search, tolerance and stability studies;
//! - `plot` (feature `plot`): SVG and PNG figures for them.
#![warn(missing_docs)]
#![deny(clippy::float_cmp)]

pub mod cloth;
pub mod derivative_check;
pub mod energy;
pub mod error;
pub mod integrator;
pub mod io;
pub mod model;
#[cfg(feature = "scene")]
pub mod obj;
#[cfg(feature = "plot")]
pub mod plot;
#[cfg(feature = "scene")]
pub mod scene;
mod simulation;
pub mod solver;
pub mod study;
pub mod surface;

pub use error::{ModelError, StepError};
pub use model::System;
pub use simulation::Simulation;
