//! Triangle meshes as colliders: their checks, the distance of a point from them, and the
//! winding number that tells a point inside a closed mesh from one outside.

use std::fmt;

/// A triangle mesh collider in its own frame: vertices (m) and triangles into them.
///
/// ```
/// use optistep::energy::TriangleMesh;
/// // A tetrahedron: closed, so its inside is defined.
/// let v = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
/// let t = vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];
/// let m = TriangleMesh::new("tet", v, t).unwrap();
/// assert!(m.is_closed());
/// assert!((m.winding_number(&[0.1, 0.1, 0.1]) - 1.0).abs() < 1e-12);
/// assert!(m.winding_number(&[1.0, 1.0, 1.0]).abs() < 1e-12);
/// assert!((m.distance(&[0.0, 0.0, -0.5]) - 0.5).abs() < 1e-12);
/// ```
#[derive(Clone, PartialEq)]
pub struct TriangleMesh {
    name: String,
    vertices: Vec<[f64; 3]>,
    triangles: Vec<[usize; 3]>,
    closed: bool,
}

impl fmt::Debug for TriangleMesh {
    /// Name, sizes and a hash of the contents: enough to tell two meshes apart (the scene's
    /// fingerprint reads it) without printing every vertex.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut bytes = Vec::with_capacity(24 * (self.vertices.len() + self.triangles.len()));
        for v in &self.vertices {
            for c in v {
                bytes.extend_from_slice(&c.to_bits().to_le_bytes());
            }
        }
        for t in &self.triangles {
            for &i in t {
                bytes.extend_from_slice(&(i as u64).to_le_bytes());
            }
        }
        let h = crate::io::fnv1a(&bytes);
        write!(
            f,
            "TriangleMesh({:?}, {} vertices, {} triangles, {h:016x})",
            self.name,
            self.vertices.len(),
            self.triangles.len()
        )
    }
}

/// What is wrong with a mesh (the caller names the field).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MeshError {
    /// no triangles at all
    #[error("{0}: has no triangles")]
    Empty(String),
    /// a vertex coordinate is NaN or infinite
    #[error("{0}: vertex {1} is not finite")]
    NonFinite(String, usize),
    /// a triangle refers to a vertex that does not exist
    #[error("{0}: triangle {1} refers to vertex {2}, but there are {3} vertices")]
    Index(String, usize, usize, usize),
    /// a triangle of (near) zero area
    #[error("{0}: triangle {1} is degenerate (area {2:e} m²)")]
    Degenerate(String, usize, f64),
    /// the file could not be read or parsed
    #[error("{0}: {1}")]
    File(String, String),
}

impl TriangleMesh {
    /// A checked mesh: at least one triangle, finite vertices, indices in range, and no
    /// triangle with an area below `1e-12` of the squared size of the mesh's bounding box.
    pub fn new(
        name: impl Into<String>,
        vertices: Vec<[f64; 3]>,
        triangles: Vec<[usize; 3]>,
    ) -> Result<Self, MeshError> {
        let name = name.into();
        if triangles.is_empty() {
            return Err(MeshError::Empty(name));
        }
        if let Some(i) = vertices
            .iter()
            .position(|v| v.iter().any(|c| !c.is_finite()))
        {
            return Err(MeshError::NonFinite(name, i));
        }
        let n = vertices.len();
        for (k, t) in triangles.iter().enumerate() {
            if let Some(&bad) = t.iter().find(|&&i| i >= n) {
                return Err(MeshError::Index(name, k, bad, n));
            }
        }
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for v in &vertices {
            for c in 0..3 {
                lo[c] = lo[c].min(v[c]);
                hi[c] = hi[c].max(v[c]);
            }
        }
        let size2: f64 = (0..3).map(|c| (hi[c] - lo[c]).powi(2)).sum();
        for (k, t) in triangles.iter().enumerate() {
            let area = triangle_area(&vertices[t[0]], &vertices[t[1]], &vertices[t[2]]);
            if area.is_nan() || area <= 1e-12 * size2 {
                return Err(MeshError::Degenerate(name, k, area));
            }
        }
        let closed = is_closed(&triangles);
        Ok(Self {
            name,
            vertices,
            triangles,
            closed,
        })
    }

    /// Where it came from (a file name), for messages.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Vertex positions, m.
    pub fn vertices(&self) -> &[[f64; 3]] {
        &self.vertices
    }

    /// Triangles, indices into [`TriangleMesh::vertices`].
    pub fn triangles(&self) -> &[[usize; 3]] {
        &self.triangles
    }

    /// Reads a Wavefront OBJ ([`ObjSurface`](crate::obj::ObjSurface): faces triangulated,
    /// every object one mesh, vertices in the file's order; texture coordinates, normals and
    /// materials ignored) from its bytes.
    #[cfg(feature = "scene")]
    pub fn from_obj(name: impl Into<String>, bytes: &[u8]) -> Result<Self, MeshError> {
        let name = name.into();
        let surface = crate::obj::ObjSurface::read(&name, bytes)?;
        Self::new(name, surface.vertices, surface.triangles)
    }

    /// Whether every edge is shared by exactly two triangles, with opposite orientations (a
    /// closed, consistently oriented surface, whose inside the winding number defines).
    pub fn is_closed(&self) -> bool {
        self.closed
    }

    /// The generalised winding number of the surface about `p` (Jacobson et al. 2013): the
    /// sum of the triangles' signed solid angles over 4π, by Van Oosterom and Strackee's
    /// formula. 1 inside and 0 outside a closed mesh with outward (counter-clockwise seen from
    /// outside) triangles.
    pub fn winding_number(&self, p: &[f64; 3]) -> f64 {
        let mut total = 0.0;
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| sub(&self.vertices[i], p));
            let (la, lb, lc) = (norm(&a), norm(&b), norm(&c));
            let det = dot(&a, &cross(&b, &c));
            let den = la * lb * lc + dot(&a, &b) * lc + dot(&b, &c) * la + dot(&c, &a) * lb;
            total += 2.0 * det.atan2(den);
        }
        total / (4.0 * std::f64::consts::PI)
    }

    /// The distance of `p` from the surface, m (brute force over the triangles, pruned by
    /// their boxes).
    pub fn distance(&self, p: &[f64; 3]) -> f64 {
        let mut best2 = f64::INFINITY;
        for t in &self.triangles {
            let [a, b, c] = t.map(|i| self.vertices[i]);
            // A lower bound from the triangle's box skips most triangles.
            let mut lower = 0.0;
            for k in 0..3 {
                let lo = a[k].min(b[k]).min(c[k]);
                let hi = a[k].max(b[k]).max(c[k]);
                let d = (lo - p[k]).max(p[k] - hi).max(0.0);
                lower += d * d;
            }
            if lower >= best2 {
                continue;
            }
            best2 = best2.min(super::distance::point_triangle_squared(&[*p, a, b, c]));
        }
        best2.sqrt()
    }
}

fn is_closed(triangles: &[[usize; 3]]) -> bool {
    let mut directed: Vec<(usize, usize)> = triangles
        .iter()
        .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])])
        .collect();
    directed.sort_unstable();
    if directed.windows(2).any(|w| w[0] == w[1]) {
        return false;
    }
    directed
        .iter()
        .all(|&(a, b)| directed.binary_search(&(b, a)).is_ok())
}

fn sub(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn norm(a: &[f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

fn triangle_area(a: &[f64; 3], b: &[f64; 3], c: &[f64; 3]) -> f64 {
    0.5 * norm(&cross(&sub(b, a), &sub(c, a)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An octahedron of radius 1 about the origin, outward triangles.
    fn octahedron() -> TriangleMesh {
        let v = vec![
            [1.0, 0.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, -1.0, 0.0],
            [0.0, 0.0, 1.0],
            [0.0, 0.0, -1.0],
        ];
        let t = vec![
            [0, 2, 4],
            [2, 1, 4],
            [1, 3, 4],
            [3, 0, 4],
            [2, 0, 5],
            [1, 2, 5],
            [3, 1, 5],
            [0, 3, 5],
        ];
        TriangleMesh::new("octahedron", v, t).unwrap()
    }

    #[test]
    fn winding_number_is_one_inside_and_zero_outside() {
        let m = octahedron();
        assert!(m.is_closed());
        for p in [[0.0, 0.0, 0.0], [0.3, 0.3, 0.3], [-0.1, 0.5, -0.2]] {
            approx::assert_abs_diff_eq!(m.winding_number(&p), 1.0, epsilon = 1e-12);
        }
        for p in [[0.5, 0.5, 0.5], [3.0, 0.0, 0.0], [0.0, -1.01, 0.0]] {
            approx::assert_abs_diff_eq!(m.winding_number(&p), 0.0, epsilon = 1e-12);
        }
        // The face x + y + z = 1 is 1/√3 from the origin.
        approx::assert_abs_diff_eq!(
            m.distance(&[0.0, 0.0, 0.0]),
            1.0 / 3f64.sqrt(),
            epsilon = 1e-15
        );
    }

    #[test]
    fn bad_meshes_are_named() {
        let v = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]];
        let e = TriangleMesh::new("flat.obj", v.clone(), vec![[0, 1, 2]]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "flat.obj: triangle 0 is degenerate (area 0e0 m²)"
        );
        let e = TriangleMesh::new("x.obj", v.clone(), vec![[0, 1, 7]]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "x.obj: triangle 0 refers to vertex 7, but there are 3 vertices"
        );
        assert_eq!(
            TriangleMesh::new("e.obj", v, vec![])
                .unwrap_err()
                .to_string(),
            "e.obj: has no triangles"
        );
        let m = octahedron();
        let open =
            TriangleMesh::new("open", m.vertices().to_vec(), m.triangles()[1..].to_vec()).unwrap();
        assert!(!open.is_closed());
    }

    #[cfg(feature = "scene")]
    #[test]
    fn obj_quads_are_triangulated() {
        let text = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n";
        let m = TriangleMesh::from_obj("q.obj", text.as_bytes()).unwrap();
        assert_eq!(m.triangles.len(), 2);
        assert_eq!(m.vertices.len(), 4);
        let e = TriangleMesh::from_obj("bad.obj", b"f 1 2 3\n").unwrap_err();
        assert!(e.to_string().starts_with("bad.obj: "), "{e}");
    }
}
