//! A rectangular cloth of mass-spring type, generated from a few numbers.
//!
//! `N × N` vertices with spacing `size/(N−1)`; vertex `(i, j)` has index `j N + i`. Springs:
//! structural `(i,j)–(i+1,j)`, `(i,j)–(i,j+1)`; shear, both diagonals of every quad; bending,
//! `(i,j)–(i+2,j)`, `(i,j)–(i,j+2)`. A family with zero stiffness is left out entirely. Rest
//! lengths are the initial distances, energy `k/2 (ℓ − L)²`.

use crate::energy::Spring;
use crate::error::ModelError;
use crate::io::Num;
use crate::model::System;

/// The sizes a cloth may have, in metres (`cloth.size`, `cloth.rest_size`): wide enough for
/// any physical sheet, narrow enough that squares of its grid spacing stay finite and normal.
pub const SIZE_RANGE: (f64, f64) = (1e-50, 1e50);

/// Largest resolution accepted (vertices per side): 1024² vertices is ~3M DOFs.
pub const MAX_RESOLUTION: usize = 1024;

/// How the cloth lies at the start.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Orientation {
    /// In the plane `y = origin.y`: `x` along `i`, `z` along `j` (the benchmark cloth).
    #[default]
    Horizontal,
    /// In the plane `z = origin.z`: `x` along `i`, `y = origin.y − j·spacing` (row 0 on top).
    Hanging,
}

/// Which vertices are pinned.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub enum Pinning {
    /// none
    None,
    /// `(0, 0)` and `(N−1, 0)`: the two corners of row 0 (the top corners when hanging)
    #[default]
    Corners,
    /// all four corners
    AllCorners,
    /// the whole of row 0
    Edge,
    /// rows 0 and `N−1`: two opposite edges
    Edges,
    /// these vertex indices
    Vertices(Vec<usize>),
}

/// Parameters of a generated cloth.
///
/// ```
/// use optistep::cloth::ClothSpec;
/// let cloth = ClothSpec { resolution: 4, ..Default::default() }.build().unwrap();
/// assert_eq!(cloth.system.node_count(), 16);
/// // 2·4·3 structural + 2·9 shear springs, no bending by default
/// assert_eq!(cloth.springs.len(), 24 + 18);
/// assert_eq!(cloth.triangles.len(), 18);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct ClothSpec {
    /// vertices per side, N ∈ [2, 1024] (default 16)
    pub resolution: usize,
    /// side length, m (default 1)
    pub size: f64,
    /// side length of the rest shape, m (default `None`: the initial mesh is at rest). Smaller
    /// than `size` pre-stretches every spring, membrane and hinge weight; larger leaves slack.
    pub rest_size: Option<f64>,
    /// total mass, kg, lumped equally over the vertices (default 1)
    pub mass: f64,
    /// structural spring stiffness, N/m (default 1000)
    pub structural: f64,
    /// shear spring stiffness, N/m (default 1000)
    pub shear: f64,
    /// bending spring stiffness, N/m (default 0)
    pub bending: f64,
    /// pinned vertices (default the two corners of row 0)
    pub pinned: Pinning,
    /// initial orientation (default horizontal)
    pub orientation: Orientation,
    /// position of vertex (0, 0), m (default the origin)
    pub origin: [f64; 3],
    /// initial angular velocity about the vertical axis through the cloth's centre, rad/s
    /// (default 0): every vertex starts with `v = ω ŷ × (x − c)`
    pub spin: f64,
}

impl Default for ClothSpec {
    fn default() -> Self {
        Self {
            resolution: 16,
            size: 1.0,
            rest_size: None,
            mass: 1.0,
            structural: 1000.0,
            shear: 1000.0,
            bending: 0.0,
            pinned: Pinning::Corners,
            orientation: Orientation::Horizontal,
            origin: [0.0; 3],
            spin: 0.0,
        }
    }
}

/// A generated cloth.
#[derive(Clone, Debug, PartialEq)]
pub struct Cloth {
    /// the vertices
    pub system: System,
    /// all springs
    pub springs: Vec<Spring>,
    /// two triangles per quad, counter-clockwise seen from +y (horizontal) or +z (hanging)
    pub triangles: Vec<[usize; 3]>,
    /// the rest shape (full flat positions): the initial mesh scaled about vertex (0, 0) by
    /// `rest_size/size`
    pub rest: Vec<f64>,
}

impl ClothSpec {
    /// Checks every field; the error names it (`cloth.size`, …).
    pub fn validate(&self) -> Result<(), ModelError> {
        let n = self.resolution;
        let setting = |setting: &str, problem: String| ModelError::Setting {
            setting: setting.into(),
            problem,
        };
        if !(2..=MAX_RESOLUTION).contains(&n) {
            return Err(setting(
                "cloth.resolution",
                format!("must be in [2, {MAX_RESOLUTION}], got {n}"),
            ));
        }
        let rest_size = self.rest_size.unwrap_or(self.size);
        for (name, v) in [
            ("cloth.size", self.size),
            ("cloth.rest_size", rest_size),
            ("cloth.mass", self.mass),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(setting(
                    name,
                    format!("must be finite and > 0, got {}", Num(v)),
                ));
            }
        }
        // The rest lengths, areas and the membrane's rest-shape inverse take squares and
        // quotients of the grid spacing; past these ends they overflow (1e300: infinite rest
        // lengths) or vanish (1e-300: NaN areas) and the error would name a derived field.
        for (name, v) in [("cloth.size", self.size), ("cloth.rest_size", rest_size)] {
            if !(SIZE_RANGE.0..=SIZE_RANGE.1).contains(&v) {
                return Err(setting(
                    name,
                    format!(
                        "must be in [{}, {}] m, got {}",
                        Num(SIZE_RANGE.0),
                        Num(SIZE_RANGE.1),
                        Num(v)
                    ),
                ));
            }
        }
        for (name, v) in [
            ("cloth.structural_stiffness", self.structural),
            ("cloth.shear_stiffness", self.shear),
            ("cloth.bending_stiffness", self.bending),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(setting(
                    name,
                    format!("must be finite and >= 0 N/m, got {}", Num(v)),
                ));
            }
        }
        if self.origin.iter().any(|v| !v.is_finite()) {
            return Err(setting("cloth.origin", "must be finite".into()));
        }
        if !self.spin.is_finite() {
            return Err(setting("cloth.spin", "must be finite".into()));
        }
        if let Pinning::Vertices(list) = &self.pinned {
            if let Some(v) = list.iter().find(|&&v| v >= n * n) {
                return Err(setting(
                    "cloth.pinned",
                    format!(
                        "vertex {v} does not exist (the cloth has {} vertices)",
                        n * n
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Validates and generates the cloth.
    pub fn build(&self) -> Result<Cloth, ModelError> {
        self.validate()?;
        let n = self.resolution;
        let rest_size = self.rest_size.unwrap_or(self.size);
        let index = |i: usize, j: usize| j * n + i;
        let mut pinned = vec![false; n * n];
        match &self.pinned {
            Pinning::None => {}
            Pinning::Corners => {
                pinned[index(0, 0)] = true;
                pinned[index(n - 1, 0)] = true;
            }
            Pinning::AllCorners => {
                for (i, j) in [(0, 0), (n - 1, 0), (0, n - 1), (n - 1, n - 1)] {
                    pinned[index(i, j)] = true;
                }
            }
            Pinning::Edge => (0..n).for_each(|i| pinned[index(i, 0)] = true),
            Pinning::Edges => (0..n).for_each(|i| {
                pinned[index(i, 0)] = true;
                pinned[index(i, n - 1)] = true;
            }),
            Pinning::Vertices(list) => list.iter().for_each(|&v| pinned[v] = true),
        }
        let spacing = self.size / (n - 1) as f64;
        let vertex_mass = self.mass / (n * n) as f64;
        let mut system = System::new();
        let o = self.origin;
        let half = self.size / 2.0;
        let center = match self.orientation {
            Orientation::Horizontal => [o[0] + half, o[1], o[2] + half],
            Orientation::Hanging => [o[0] + half, o[1] - half, o[2]],
        };
        for j in 0..n {
            for i in 0..n {
                let (a, b) = (i as f64 * spacing, j as f64 * spacing);
                let p = match self.orientation {
                    Orientation::Horizontal => [o[0] + a, o[1], o[2] + b],
                    Orientation::Hanging => [o[0] + a, o[1] - b, o[2]],
                };
                // ω ŷ × r = ω (r_z, 0, −r_x)
                let (rx, rz) = (p[0] - center[0], p[2] - center[2]);
                // (No spin gives +0, not the −0 of −0·r_x: states print as before.)
                let v = if self.spin == 0.0 {
                    [0.0; 3]
                } else {
                    [self.spin * rz, 0.0, -self.spin * rx]
                };
                system.add_node(p, v, vertex_mass, pinned[index(i, j)])?;
            }
        }
        let scale = rest_size / self.size;
        let rest: Vec<f64> = system
            .positions
            .iter()
            .enumerate()
            .map(|(k, &x)| o[k % 3] + scale * (x - o[k % 3]))
            .collect();
        let mut springs = Vec::new();
        let mut add = |a: usize, b: usize, k: f64| {
            if k > 0.0 {
                let length = (0..3)
                    .map(|c| (rest[3 * a + c] - rest[3 * b + c]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                springs.push(Spring::new(a, b, k, length));
            }
        };
        for j in 0..n {
            for i in 0..n {
                if i + 1 < n {
                    add(index(i, j), index(i + 1, j), self.structural);
                }
                if j + 1 < n {
                    add(index(i, j), index(i, j + 1), self.structural);
                }
                if i + 1 < n && j + 1 < n {
                    add(index(i, j), index(i + 1, j + 1), self.shear);
                    add(index(i + 1, j), index(i, j + 1), self.shear);
                }
                if i + 2 < n {
                    add(index(i, j), index(i + 2, j), self.bending);
                }
                if j + 2 < n {
                    add(index(i, j), index(i, j + 2), self.bending);
                }
            }
        }
        let mut triangles = Vec::with_capacity(2 * (n - 1) * (n - 1));
        for j in 0..n - 1 {
            for i in 0..n - 1 {
                let (a, b, c, d) = (
                    index(i, j),
                    index(i + 1, j),
                    index(i + 1, j + 1),
                    index(i, j + 1),
                );
                // (c − a) × (b − a) points along +y (horizontal) or +z (hanging)
                triangles.push([a, c, b]);
                triangles.push([a, d, c]);
            }
        }
        Ok(Cloth {
            system,
            springs,
            triangles,
            rest,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn benchmark_cloth_layout() {
        let c = ClothSpec {
            resolution: 3,
            ..Default::default()
        }
        .build()
        .unwrap();
        // vertex (i, j) = j N + i at (i dx, 0, j dx)
        let p = c.system.position(5); // (2, 1)
        assert!((p - nalgebra::Vector3::new(1.0, 0.0, 0.5)).norm() < 1e-15);
        assert!(c.system.fixed[0] && c.system.fixed[2] && !c.system.fixed[6]);
        assert!((c.system.masses.iter().sum::<f64>() - 1.0).abs() < 1e-14);
        let d = 0.5f64.hypot(0.5);
        assert!(c.springs.iter().any(|s| (s.rest_length - d).abs() < 1e-15));
    }

    /// `edges` pins the two opposite edges `z = 0` and `z = size` (rows 0 and `N − 1`), every
    /// vertex of them and nothing else.
    #[test]
    fn opposite_edges_pin_rows_zero_and_last() {
        let n = 4;
        let c = ClothSpec {
            resolution: n,
            pinned: Pinning::Edges,
            ..Default::default()
        }
        .build()
        .unwrap();
        for (v, &fixed) in c.system.fixed.iter().enumerate() {
            let z = c.system.position(v).z;
            let on_an_edge = z.abs() < 1e-12 || (z - 1.0).abs() < 1e-12;
            assert_eq!(fixed, on_an_edge, "vertex {v} at z = {z}");
        }
        assert_eq!(c.system.fixed.iter().filter(|f| **f).count(), 2 * n);
    }

    #[test]
    fn bad_specs_are_rejected() {
        for spec in [
            ClothSpec {
                resolution: 1,
                ..Default::default()
            },
            ClothSpec {
                size: 0.0,
                ..Default::default()
            },
            ClothSpec {
                mass: f64::NAN,
                ..Default::default()
            },
            ClothSpec {
                shear: -1.0,
                ..Default::default()
            },
            ClothSpec {
                pinned: Pinning::Vertices(vec![10_000]),
                ..Default::default()
            },
        ] {
            assert!(spec.build().is_err(), "{spec:?}");
        }
    }
}
