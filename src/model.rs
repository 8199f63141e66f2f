//! The mechanical system: nodes with positions, velocities, lumped masses and pins.
//!
//! Positions and velocities are stored flat, `x = (x₀, y₀, z₀, x₁, …) ∈ ℝ^{3n}`, so that energies,
//! solvers and file writers all index the same way: node `i` owns degrees of freedom
//! `3i, 3i+1, 3i+2`.
//!
//! Fixed (pinned) nodes keep their positions and have zero velocity. They take part in every
//! energy but are removed from the unknowns: [`DofMap`] numbers only the free degrees of freedom,
//! and no linear system ever sees a fixed one.

use crate::error::ModelError;
use nalgebra::Vector3;

/// Marker for a degree of freedom that is not an unknown (it belongs to a fixed node).
pub const FIXED_DOF: u32 = u32::MAX;

/// Nodes of a mechanical system.
///
/// ```
/// use optistep::System;
/// let mut sys = System::new();
/// let a = sys.add_node([0.0, 0.0, 0.0], [0.0; 3], 1.0, true).unwrap();
/// let b = sys.add_node([1.0, 0.0, 0.0], [0.0; 3], 2.0, false).unwrap();
/// assert_eq!((a, b), (0, 1));
/// assert_eq!(sys.free_dof_count(), 3);
/// ```
#[derive(Clone, Debug, Default, PartialEq)]
pub struct System {
    /// flat positions, m
    pub positions: Vec<f64>,
    /// flat velocities, m/s
    pub velocities: Vec<f64>,
    /// lumped mass of each node, kg (> 0)
    pub masses: Vec<f64>,
    /// whether each node is pinned in place
    pub fixed: Vec<bool>,
}

impl System {
    /// An empty system.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a node and returns its index. The mass must be finite and positive, and position and
    /// velocity finite. A fixed node's velocity is set to zero.
    pub fn add_node(
        &mut self,
        position: [f64; 3],
        velocity: [f64; 3],
        mass: f64,
        fixed: bool,
    ) -> Result<usize, ModelError> {
        let index = self.masses.len();
        if !(mass.is_finite() && mass > 0.0) {
            return Err(ModelError::Mass { node: index, mass });
        }
        if position.iter().any(|p| !p.is_finite()) {
            return Err(ModelError::NonFinite {
                node: index,
                quantity: "position",
            });
        }
        if velocity.iter().any(|p| !p.is_finite()) {
            return Err(ModelError::NonFinite {
                node: index,
                quantity: "velocity",
            });
        }
        self.positions.extend_from_slice(&position);
        if fixed {
            self.velocities.extend_from_slice(&[0.0; 3]);
        } else {
            self.velocities.extend_from_slice(&velocity);
        }
        self.masses.push(mass);
        self.fixed.push(fixed);
        Ok(index)
    }

    /// Number of nodes.
    pub fn node_count(&self) -> usize {
        self.masses.len()
    }

    /// Indices of the free (not fixed) nodes, ascending.
    pub fn free_nodes(&self) -> Vec<usize> {
        (0..self.node_count()).filter(|&i| !self.fixed[i]).collect()
    }

    /// Number of unknowns: three per free node.
    pub fn free_dof_count(&self) -> usize {
        3 * self.fixed.iter().filter(|f| !**f).count()
    }

    /// Position of node `i`.
    pub fn position(&self, i: usize) -> Vector3<f64> {
        Vector3::from_column_slice(&self.positions[3 * i..3 * i + 3])
    }

    /// Velocity of node `i`.
    pub fn velocity(&self, i: usize) -> Vector3<f64> {
        Vector3::from_column_slice(&self.velocities[3 * i..3 * i + 3])
    }

    /// Kinetic energy `½ vᵀ M v`, J.
    pub fn kinetic_energy(&self) -> f64 {
        self.masses
            .iter()
            .enumerate()
            .map(|(i, m)| 0.5 * m * self.velocity(i).norm_squared())
            .sum()
    }

    /// Per-DOF masses (each node's mass repeated three times): the diagonal of `M`.
    pub fn dof_masses(&self) -> Vec<f64> {
        self.masses.iter().flat_map(|&m| [m, m, m]).collect()
    }

    /// Checks the invariants that [`System::add_node`] enforces, for systems built by hand.
    pub fn validate(&self) -> Result<(), ModelError> {
        let n = self.masses.len();
        if self.positions.len() != 3 * n || self.velocities.len() != 3 * n || self.fixed.len() != n
        {
            return Err(ModelError::Inconsistent);
        }
        for (i, &m) in self.masses.iter().enumerate() {
            if !(m.is_finite() && m > 0.0) {
                return Err(ModelError::Mass { node: i, mass: m });
            }
        }
        for (k, (&p, &v)) in self.positions.iter().zip(&self.velocities).enumerate() {
            let quantity = if !p.is_finite() {
                "position"
            } else if !v.is_finite() {
                "velocity"
            } else {
                continue;
            };
            return Err(ModelError::NonFinite {
                node: k / 3,
                quantity,
            });
        }
        Ok(())
    }
}

/// Numbering of the free degrees of freedom.
///
/// `full_to_free[k]` is the unknown's index of full DOF `k`, or [`FIXED_DOF`]. Free DOFs keep
/// their relative order, so the map is monotone: lower triangles stay lower triangles.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DofMap {
    /// full DOF → free index or [`FIXED_DOF`]
    pub full_to_free: Vec<u32>,
    /// free index → full DOF
    pub free_to_full: Vec<u32>,
}

impl DofMap {
    /// Numbers the free DOFs of `fixed` nodes.
    pub fn new(fixed: &[bool]) -> Self {
        let mut full_to_free = Vec::with_capacity(3 * fixed.len());
        let mut free_to_full = Vec::new();
        for (i, &f) in fixed.iter().enumerate() {
            for c in 0..3 {
                if f {
                    full_to_free.push(FIXED_DOF);
                } else {
                    full_to_free.push(free_to_full.len() as u32);
                    free_to_full.push((3 * i + c) as u32);
                }
            }
        }
        Self {
            full_to_free,
            free_to_full,
        }
    }

    /// Number of unknowns.
    pub fn free_len(&self) -> usize {
        self.free_to_full.len()
    }

    /// Copies the free entries of a full vector.
    pub fn gather(&self, full: &[f64], free: &mut [f64]) {
        for (f, &k) in free.iter_mut().zip(&self.free_to_full) {
            *f = full[k as usize];
        }
    }

    /// Writes free entries into a full vector, leaving fixed entries alone.
    pub fn scatter(&self, free: &[f64], full: &mut [f64]) {
        for (f, &k) in free.iter().zip(&self.free_to_full) {
            full[k as usize] = *f;
        }
    }
}

#[cfg(test)]
#[allow(clippy::float_cmp)] // exact copies
mod tests {
    use super::*;

    #[test]
    fn dof_map_skips_fixed_nodes() {
        let map = DofMap::new(&[false, true, false]);
        assert_eq!(map.free_len(), 6);
        assert_eq!(map.full_to_free[3], FIXED_DOF);
        assert_eq!(map.full_to_free[6], 3);
        let full = [0., 1., 2., 3., 4., 5., 6., 7., 8.];
        let mut free = [0.0; 6];
        map.gather(&full, &mut free);
        assert_eq!(free, [0., 1., 2., 6., 7., 8.]);
    }

    #[test]
    fn bad_nodes_are_rejected() {
        let mut s = System::new();
        assert!(s.add_node([0.0; 3], [0.0; 3], 0.0, false).is_err());
        assert!(s
            .add_node([f64::NAN, 0.0, 0.0], [0.0; 3], 1.0, false)
            .is_err());
        assert!(s
            .add_node([0.0; 3], [0.0; 3], f64::INFINITY, false)
            .is_err());
        assert_eq!(s.node_count(), 0);
    }
}
