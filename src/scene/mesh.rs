//! `[mesh]`: a cloth from a triangle mesh in an OBJ file — its vertices placed and pinned, its
//! masses lumped from the rest shape's area, springs on its edges if asked for, the rest shape
//! from the file's positions or from its texture coordinates.

use super::error::{field, SceneError};
use super::schema::Files;
use crate::cloth::Cloth;
use crate::energy::{Spring, TriangleMesh};
use crate::io::Num;
use crate::obj::ObjSurface;
use crate::surface::{edges, lumped_masses, triangle_areas};
use crate::System;
use serde::Deserialize;

/// Mass per area when a `[mesh]` gives neither `mass` nor `area_density`, kg/m² (a medium
/// cotton).
pub const DEFAULT_AREA_DENSITY: f64 = 0.2;

/// The `[mesh]` table as written (its material keys are read with `[cloth]`'s code).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawMesh {
    pub file: String,
    pub scale: Option<f64>,
    pub origin: Option<[f64; 3]>,
    pub velocity: Option<[f64; 3]>,
    pub uv_scale: Option<f64>,
    pub mass: Option<f64>,
    pub area_density: Option<f64>,
    pub edge_stiffness: Option<f64>,
    pub pinned: Option<Vec<i64>>,
    pub pinned_box: Option<[[f64; 3]; 2]>,
    pub youngs_modulus: Option<f64>,
    pub poisson_ratio: Option<f64>,
    pub thickness: Option<f64>,
    pub bending_model: Option<String>,
    pub bending_stiffness: Option<f64>,
}

fn positive(key: &str, v: f64, unit: &str) -> Result<f64, SceneError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(field(
            format!("mesh.{key}"),
            format!("must be finite and > 0{unit}, got {}", Num(v)),
        ))
    }
}

impl RawMesh {
    /// The cloth this mesh describes; `hinges` says whether bending will need every interior
    /// edge to be a hinge (checked here, naming the file).
    pub(crate) fn to_cloth(&self, files: Files, hinges: bool) -> Result<Cloth, SceneError> {
        let name = self.file.as_str();
        let bytes = files.read(name).map_err(|e| field("mesh.file", e))?;
        let surface =
            ObjSurface::read(name, &bytes).map_err(|e| field("mesh.file", e.to_string()))?;
        let scale = positive("scale", self.scale.unwrap_or(1.0), "")?;
        let origin = self.origin.unwrap_or([0.0; 3]);
        let velocity = self.velocity.unwrap_or([0.0; 3]);
        for (key, v) in [("origin", origin), ("velocity", velocity)] {
            if v.iter().any(|c| !c.is_finite()) {
                return Err(field(format!("mesh.{key}"), "must be finite"));
            }
        }
        let vertices: Vec<[f64; 3]> = surface
            .vertices
            .iter()
            .map(|p| [0, 1, 2].map(|c| origin[c] + scale * p[c]))
            .collect();
        // Empty, non-finite, out of range, degenerate: the collider mesh's checks, same words.
        let mesh = TriangleMesh::new(name, vertices, surface.triangles.clone())
            .map_err(|e| field("mesh.file", e.to_string()))?;
        let (vertices, triangles) = (mesh.vertices(), mesh.triangles());
        let mut used = vec![false; vertices.len()];
        triangles.iter().flatten().for_each(|&v| used[v] = true);
        if let Some(v) = used.iter().position(|u| !u) {
            return Err(field(
                "mesh.file",
                format!("{name}: vertex {v} is on no triangle (it would have no mass)"),
            ));
        }
        if hinges {
            crate::surface::check_hinges(triangles).map_err(|d| {
                field(
                    "mesh.file",
                    format!("{name}: {d} (bending needs a consistently oriented manifold)"),
                )
            })?;
        }
        let rest: Vec<f64> = match self.uv_scale {
            None => vertices.iter().flatten().copied().collect(),
            Some(s) => self.uv_rest(name, &surface, positive("uv_scale", s, " m")?)?,
        };
        let areas = triangle_areas(triangles, &rest);
        if let Some((k, &a)) = areas
            .iter()
            .enumerate()
            .find(|(_, a)| a.is_nan() || **a <= 0.0)
        {
            return Err(field(
                "mesh.uv_scale",
                format!("{name}: triangle {k} has zero area in the texture layout (area {a:e} m²)"),
            ));
        }
        let density = match (self.mass, self.area_density) {
            (Some(_), Some(_)) => {
                return Err(field(
                    "mesh.area_density",
                    "give either mesh.mass (total, kg) or mesh.area_density (kg/m²), not both",
                ))
            }
            (Some(m), None) => positive("mass", m, " kg")? / areas.iter().sum::<f64>(),
            (None, Some(rho)) => positive("area_density", rho, " kg/m²")?,
            (None, None) => DEFAULT_AREA_DENSITY,
        };
        let masses = lumped_masses(triangles, &rest, density);
        let pinned = self.pinned_vertices(name, vertices)?;
        let mut system = System::new();
        for (i, p) in vertices.iter().enumerate() {
            system.add_node(*p, velocity, masses[i], pinned[i])?;
        }
        let k = self.edge_stiffness.unwrap_or(0.0);
        if !(k.is_finite() && k >= 0.0) {
            return Err(field(
                "mesh.edge_stiffness",
                format!("must be finite and >= 0 N/m, got {}", Num(k)),
            ));
        }
        let springs = if k > 0.0 {
            edges(triangles)
                .into_iter()
                .map(|[a, b]| {
                    let l = (0..3)
                        .map(|c| (rest[3 * a + c] - rest[3 * b + c]).powi(2))
                        .sum::<f64>()
                        .sqrt();
                    Spring::new(a, b, k, l)
                })
                .collect()
        } else {
            Vec::new()
        };
        Ok(Cloth {
            system,
            springs,
            // the mesh's own triangles, checked above (it keeps their order)
            triangles: surface.triangles,
            rest,
        })
    }

    /// The rest shape laid out flat from the texture coordinates, `uv_scale` metres per unit;
    /// every vertex must have one texture coordinate.
    fn uv_rest(
        &self,
        name: &str,
        surface: &ObjSurface,
        scale: f64,
    ) -> Result<Vec<f64>, SceneError> {
        let Some(corners) = &surface.uv else {
            return Err(field(
                "mesh.uv_scale",
                format!(
                    "{name}: needs a texture coordinate at every corner of every face (f v/vt …)"
                ),
            ));
        };
        let mut uv: Vec<Option<[f64; 2]>> = vec![None; surface.vertices.len()];
        for (k, (t, c)) in surface.triangles.iter().zip(corners).enumerate() {
            for (&v, &w) in t.iter().zip(c) {
                match uv[v] {
                    None => uv[v] = Some(w),
                    Some(u) if u.map(f64::to_bits) == w.map(f64::to_bits) => {}
                    Some(u) => {
                        return Err(field(
                            "mesh.uv_scale",
                            format!(
                                "{name}: vertex {v} has two texture coordinates ({}, {}) and ({}, {}, in triangle {k}): a seam; \
                                 split the vertex in the file or drop uv_scale to rest at the positions",
                                u[0], u[1], w[0], w[1]
                            ),
                        ))
                    }
                }
            }
        }
        Ok(uv
            .into_iter()
            .flat_map(|w| {
                let [u, v] = w.unwrap_or([0.0; 2]);
                [scale * u, scale * v, 0.0]
            })
            .collect())
    }

    /// Vertices named in `pinned` or inside `pinned_box`.
    fn pinned_vertices(&self, name: &str, x: &[[f64; 3]]) -> Result<Vec<bool>, SceneError> {
        let mut pinned = vec![false; x.len()];
        for &v in self.pinned.iter().flatten() {
            let i = usize::try_from(v)
                .ok()
                .filter(|&i| i < x.len())
                .ok_or_else(|| {
                    field(
                        "mesh.pinned",
                        format!(
                            "vertex {v} does not exist ({name} has {} vertices, 0-based)",
                            x.len()
                        ),
                    )
                })?;
            pinned[i] = true;
        }
        if let Some([lo, hi]) = self.pinned_box {
            if lo.iter().chain(&hi).any(|c| !c.is_finite()) || (0..3).any(|c| lo[c] > hi[c]) {
                return Err(field(
                    "mesh.pinned_box",
                    "must be [[xmin, ymin, zmin], [xmax, ymax, zmax]], finite, min <= max",
                ));
            }
            let mut any = false;
            for (i, p) in x.iter().enumerate() {
                if (0..3).all(|c| lo[c] <= p[c] && p[c] <= hi[c]) {
                    pinned[i] = true;
                    any = true;
                }
            }
            if !any {
                return Err(field(
                    "mesh.pinned_box",
                    format!("contains no vertex of {name} (after scale and origin)"),
                ));
            }
        }
        Ok(pinned)
    }
}
