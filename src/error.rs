//! Typed errors, one enum per layer.

use crate::io::Num;
use thiserror::Error;

/// Errors in building a system or an energy term.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ModelError {
    /// A node mass that is not finite and positive.
    #[error("node {node}: mass must be finite and > 0 kg, got {}", Num(*.mass))]
    Mass {
        /// node index
        node: usize,
        /// offending value
        mass: f64,
    },
    /// A non-finite coordinate.
    #[error("node {node}: {quantity} is not finite")]
    NonFinite {
        /// node index
        node: usize,
        /// which quantity
        quantity: &'static str,
    },
    /// Array lengths disagree.
    #[error("positions, velocities, masses and fixed flags have inconsistent lengths")]
    Inconsistent,
    /// An element references a node that does not exist.
    #[error("{element} {index}: node {node} does not exist (the system has {count} nodes)")]
    NoSuchNode {
        /// element kind (`spring`, …)
        element: &'static str,
        /// element index
        index: usize,
        /// offending node
        node: usize,
        /// number of nodes
        count: usize,
    },
    /// An element uses the same node twice.
    #[error("{element} {index}: uses node {node} twice")]
    RepeatedNode {
        /// element kind
        element: &'static str,
        /// element index
        index: usize,
        /// repeated node
        node: usize,
    },
    /// An invalid element parameter.
    #[error("{element} {index}: {parameter} must be {requirement}, got {}", Num(*.value))]
    Parameter {
        /// element kind
        element: &'static str,
        /// element index
        index: usize,
        /// parameter name
        parameter: &'static str,
        /// what it must be
        requirement: &'static str,
        /// offending value
        value: f64,
    },
    /// An invalid setting, named by its scene-file key (`integrator.dt`, `solver.tolerance`,
    /// `colliders[2].radius`).
    #[error("{setting}: {problem}")]
    Setting {
        /// setting name
        setting: String,
        /// what is wrong
        problem: String,
    },
}

/// Why a time step failed.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum StepError {
    /// The state or an energy became non-finite.
    #[error("step {step}: {quantity} became non-finite")]
    NonFinite {
        /// step number (1-based: the step being computed)
        step: usize,
        /// which quantity
        quantity: &'static str,
    },
    /// Newton did not converge and the policy is `error`.
    #[error("step {step}: Newton did not converge in {iterations} iterations ({reason}); residual ‖Δx‖∞/h = {residual:.3e} m/s")]
    NotConverged {
        /// step number
        step: usize,
        /// iterations performed
        iterations: usize,
        /// why it stopped
        reason: String,
        /// last step residual
        residual: f64,
    },
    /// The step needs a solve but every node is fixed.
    #[error("every node is fixed: nothing to solve for")]
    NothingToSolve,
    /// Sparse factorisation could not be set up.
    #[error("step {step}: linear solver failed: {reason}")]
    LinearSolver {
        /// step number
        step: usize,
        /// why
        reason: String,
    },
    /// An internal argmin error.
    #[error("step {step}: optimiser error: {reason}")]
    Optimiser {
        /// step number
        step: usize,
        /// argmin's message
        reason: String,
    },
    /// An energy term failed to evaluate ([`crate::energy::Energy::failure`]).
    #[error("step {step}: {message}")]
    Energy {
        /// step number
        step: usize,
        /// the term's message
        message: String,
    },
}

/// The error for a name that is not one of `expected`: ``{setting}: unknown {what} `{name}`
/// (expected one of: …)``.
pub(crate) fn unknown_name(setting: &str, what: &str, name: &str, expected: &[&str]) -> ModelError {
    ModelError::Setting {
        setting: setting.into(),
        problem: format!(
            "unknown {what} `{name}` (expected one of: {})",
            expected.join(", ")
        ),
    }
}
