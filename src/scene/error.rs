//! What can be wrong with a scene, said in one line that names the field.

use crate::error::ModelError;
use crate::io::Num;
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

impl SceneError {
    /// The field a [`SceneError::Field`] names.
    pub fn field(&self) -> Option<&str> {
        match self {
            SceneError::Field { field, .. } => Some(field),
            SceneError::Syntax { field, .. } => field.as_deref(),
            SceneError::Encoding { .. } => None,
        }
    }

    /// The same error naming `to` where it named the field `from` (the CLI names its flag,
    /// `--dt`, for the setting it overrode, `integrator.dt`).
    pub fn renamed(self, from: &str, to: &str) -> Self {
        match self {
            SceneError::Field { field, problem } if field == from => SceneError::Field {
                field: to.into(),
                problem,
            },
            other => other,
        }
    }
}

pub(crate) fn field(field: impl Into<String>, problem: impl Into<String>) -> SceneError {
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
                format!("must be finite and > 0 kg, got {}", Num(mass)),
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
                format!("must be {requirement}, got {}", Num(value)),
            ),
            ModelError::Setting { setting, problem } => field(setting, problem),
            other => field("scene", other.to_string()),
        }
    }
}

/// A material parameter of a term built from one table (`membrane`'s `youngs_modulus` is
/// `cloth.youngs_modulus`), named in that table.
pub(crate) fn in_table(e: ModelError, table: &str) -> SceneError {
    match e {
        ModelError::Parameter {
            parameter,
            requirement,
            value,
            ..
        } => field(
            format!("{table}.{parameter}"),
            format!("must be {requirement}, got {}", Num(value)),
        ),
        other => other.into(),
    }
}

/// 1-based (line, column) of a byte offset, and the dotted key written there: `table.key` on a
/// `key = value` line, the table itself (`colliders[1]`, or a misspelt `colider`) on a header.
pub(crate) fn locate(text: &str, offset: usize) -> (usize, usize, Option<String>) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |p| p + 1);
    let column = before[line_start..].chars().count() + 1;
    let line_text = text[line_start..].lines().next().unwrap_or("");
    // Tables by header, with an index for arrays of tables, up to and including this line.
    let mut table: Option<String> = None;
    let mut array_counts: std::collections::HashMap<String, usize> = Default::default();
    let mut header = |l: &str| -> Option<String> {
        let t = l.trim();
        if let Some(name) = t
            .strip_prefix("[[")
            .and_then(|r| r.split_once("]]"))
            .map(|(n, _)| n.trim().to_string())
        {
            let c = array_counts.entry(name.clone()).or_insert(0);
            let named = format!("{name}[{c}]");
            *c += 1;
            Some(named)
        } else {
            t.strip_prefix('[')
                .and_then(|r| r.split_once(']'))
                .map(|(n, _)| n.trim().to_string())
        }
    };
    for l in text[..line_start].lines() {
        if let Some(t) = header(l) {
            table = Some(t);
        }
    }
    if let Some(this) = header(line_text) {
        // The error is about the header itself: the key where it stands is the table's name.
        let name = this.split('[').next().unwrap_or_default().to_string();
        return (line, column, Some(name));
    }
    let key = line_text
        .split_once('=')
        .map(|(k, _)| k.trim().to_string())
        .filter(|k| !k.is_empty());
    let field = match (table, key) {
        (Some(t), Some(k)) => Some(format!("{t}.{k}")),
        (None, Some(k)) => Some(k),
        (Some(t), None) => Some(t),
        (None, None) => None,
    };
    (line, column, field)
}
