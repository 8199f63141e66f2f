//! Wavefront OBJ surfaces, read by `tobj`: vertices in the order of the file's `v` lines,
//! polygons fanned into triangles, texture coordinates per triangle corner.
//!
//! Two things `tobj` does for rendering are undone here, because a simulation names vertices
//! by their place in the file (pinned lists, error messages) and must not cut a surface apart:
//! `o`/`g` statements no longer split the file into separately indexed models (every object is
//! one surface, vertices shared across groups stay shared), and vertices keep the file's order
//! (`tobj` numbers them in order of first use and drops unused ones).

use crate::energy::MeshError;

/// A triangulated surface as read from an OBJ file.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjSurface {
    /// vertex positions in the order of the file's `v` lines (vertex `k` is line `v` number
    /// `k + 1`: indices here are 0-based)
    pub vertices: Vec<[f64; 3]>,
    /// triangles, polygons fanned from their first corner
    pub triangles: Vec<[usize; 3]>,
    /// the texture coordinates `(u, v)` of each triangle's corners, if every face gives one
    /// for every corner (`None` if any face has none)
    pub uv: Option<Vec<[[f64; 2]; 3]>>,
}

impl ObjSurface {
    /// Reads an OBJ file's bytes; `name` (the file name) starts every error message.
    ///
    /// ```
    /// use optistep::obj::ObjSurface;
    /// let text = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n\
    ///             g left\nf 1/1 2/2 3/3 4/4\n";
    /// let s = ObjSurface::read("quad.obj", text.as_bytes()).unwrap();
    /// assert_eq!(s.triangles, vec![[0, 1, 2], [0, 2, 3]]);
    /// assert_eq!(s.uv.unwrap()[1], [[0.0, 0.0], [1.0, 1.0], [0.0, 1.0]]);
    /// let e = ObjSurface::read("bad.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 5\n").unwrap_err();
    /// assert_eq!(e.to_string(), "bad.obj: face 0 (line 4) refers to vertex 5, but the file has 3 vertices");
    /// ```
    pub fn read(name: &str, bytes: &[u8]) -> Result<Self, MeshError> {
        let file_error = |what: String| MeshError::File(name.into(), what);
        let text = std::str::from_utf8(bytes).map_err(|e| {
            file_error(format!(
                "not a text file (invalid UTF-8 at byte {})",
                e.valid_up_to()
            ))
        })?;
        // One pass over the statements tobj will read, for what it cannot tell us: how many
        // vertices the file has, which face refers to one it lacks, and whether every corner
        // has a texture coordinate (tobj silently repeats the previous one otherwise).
        let total = text
            .lines()
            .filter(|l| l.split_whitespace().next() == Some("v"))
            .count();
        let (mut vertices, mut faces, mut every_corner_has_uv) = (0usize, 0usize, true);
        let mut kept = String::with_capacity(text.len() + 16);
        for (line_number, line) in text.lines().enumerate() {
            let mut tokens = line.split_whitespace();
            match tokens.next() {
                Some("v") => vertices += 1,
                Some("o" | "g") => continue,
                Some("f") => {
                    for corner in tokens {
                        let mut parts = corner.split('/');
                        let v = parts.next().unwrap_or("");
                        let resolved = v.parse::<isize>().ok().and_then(|i| match i {
                            i if i > 0 => Some(i as usize),
                            i if i < 0 => (vertices as isize + i + 1)
                                .try_into()
                                .ok()
                                .filter(|&k: &usize| k > 0),
                            _ => None,
                        });
                        match resolved {
                            Some(k) if k <= total => {}
                            _ => {
                                return Err(file_error(format!(
                                    "face {faces} (line {}) refers to vertex {v}, but the file has {total} vertices",
                                    line_number + 1
                                )))
                            }
                        }
                        every_corner_has_uv &= parts.next().is_some_and(|t| !t.is_empty());
                    }
                    faces += 1;
                }
                _ => {}
            }
            kept.push_str(line);
            kept.push('\n');
        }
        if faces == 0 || vertices < 3 {
            return Err(MeshError::Empty(name.into()));
        }
        // A first face through every vertex in file order makes tobj number them so; its
        // fan of `vertices − 2` triangles is dropped below.
        let mut input = String::with_capacity(kept.len() + 8 * vertices);
        input.push('f');
        for k in 1..=vertices {
            input.push_str(&format!(" {k}"));
        }
        input.push('\n');
        input.push_str(&kept);
        let options = tobj::LoadOptions {
            triangulate: true,
            ignore_points: true,
            ignore_lines: true,
            ..Default::default()
        };
        let (models, _) = tobj::load_obj_buf(&mut input.as_bytes(), &options, |_| {
            Err(tobj::LoadError::OpenFileFailed)
        })
        .map_err(|e| file_error(format!("not a readable OBJ file ({e})")))?;
        let [model] = &models[..] else {
            return Err(file_error(format!(
                "read as {} surfaces, expected one",
                models.len()
            )));
        };
        let mesh = &model.mesh;
        let skip = 3 * (vertices - 2);
        if mesh.positions.len() != 3 * vertices || mesh.indices.len() < skip {
            return Err(file_error("not a readable OBJ file".into()));
        }
        let positions = mesh
            .positions
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        let triangles: Vec<[usize; 3]> = mesh.indices[skip..]
            .chunks_exact(3)
            .map(|t| [t[0] as usize, t[1] as usize, t[2] as usize])
            .collect();
        if triangles.is_empty() {
            return Err(MeshError::Empty(name.into()));
        }
        let uv =
            (every_corner_has_uv && mesh.texcoord_indices.len() == mesh.indices.len()).then(|| {
                let uv = |i: u32| {
                    let i = 2 * i as usize;
                    [mesh.texcoords[i], mesh.texcoords[i + 1]]
                };
                mesh.texcoord_indices[skip..]
                    .chunks_exact(3)
                    .map(|t| [uv(t[0]), uv(t[1]), uv(t[2])])
                    .collect()
            });
        Ok(Self {
            vertices: positions,
            triangles,
            uv,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Vertices keep the file's order even when faces use them in another, unused vertices
    /// stay, and groups share their vertices.
    #[test]
    #[allow(clippy::float_cmp)] // exact: read from the text as written
    fn vertices_keep_the_files_numbering_across_groups() {
        let text = "v 0 0 0\nv 1 0 0\nv 9 9 9\nv 1 1 0\nv 0 1 0\n\
                    o first\nf 4 5 1\ng second\nf -5 -4 -2\n";
        let s = ObjSurface::read("g.obj", text.as_bytes()).unwrap();
        assert_eq!(s.vertices.len(), 5);
        assert_eq!(s.vertices[2], [9.0, 9.0, 9.0]);
        assert_eq!(s.triangles, vec![[3, 4, 0], [0, 1, 3]]);
        assert_eq!(s.uv, None);
    }

    #[test]
    #[allow(clippy::float_cmp)] // exact: read from the text as written
    fn texture_coordinates_are_per_corner_and_all_or_nothing() {
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0 0\nvt 0.5 0\nvt 0 0.5\nvt 0.5 0.5\n";
        let s = ObjSurface::read(
            "a.obj",
            format!("{text}f 1/1 2/2 3/3\nf 2/2 4/4 3/3\n").as_bytes(),
        )
        .unwrap();
        assert_eq!(s.uv.unwrap()[1], [[0.5, 0.0], [0.5, 0.5], [0.0, 0.5]]);
        // One corner without a texture coordinate: none, rather than a borrowed one.
        let s = ObjSurface::read(
            "b.obj",
            format!("{text}f 1/1 2/2 3/3\nf 2/2 4 3/3\n").as_bytes(),
        )
        .unwrap();
        assert_eq!(s.uv, None);
    }

    #[test]
    fn bad_files_are_named() {
        let e = |t: &str| {
            ObjSurface::read("m.obj", t.as_bytes())
                .unwrap_err()
                .to_string()
        };
        assert_eq!(e("v 0 0 0\n"), "m.obj: has no triangles");
        assert_eq!(
            e("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -4\n"),
            "m.obj: face 0 (line 4) refers to vertex -4, but the file has 3 vertices"
        );
        assert_eq!(
            e("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n"),
            "m.obj: face 0 (line 4) refers to vertex 0, but the file has 3 vertices"
        );
        assert!(ObjSurface::read("m.obj", b"v 0 0 \xff\n")
            .unwrap_err()
            .to_string()
            .starts_with("m.obj: not a text file"));
    }
}
