//! What a cloth made from any triangle mesh needs besides its energies: masses lumped from its
//! area, its edges, and a check that its hinges are defined.

use std::collections::BTreeMap;
use std::fmt;

/// The area of each triangle at positions `x` (full flat), m².
pub fn triangle_areas(triangles: &[[usize; 3]], x: &[f64]) -> Vec<f64> {
    let p = |i: usize| nalgebra::Vector3::new(x[3 * i], x[3 * i + 1], x[3 * i + 2]);
    triangles
        .iter()
        .map(|t| 0.5 * (p(t[1]) - p(t[0])).cross(&(p(t[2]) - p(t[0]))).norm())
        .collect()
}

/// Masses lumped by area: each vertex gets a third of the mass `ρ A_t` of every triangle it
/// belongs to, with areas measured at the rest shape `rest` (full flat positions of all `n`
/// vertices). The masses sum to `ρ Σ A_t`; a vertex on no triangle gets none.
///
/// ```
/// use optistep::surface::lumped_masses;
/// // A unit square of two triangles; the diagonal's ends carry both.
/// let rest = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 0.0];
/// let m = lumped_masses(&[[0, 1, 2], [0, 2, 3]], &rest, 0.3);
/// assert_eq!(m.len(), 4);
/// assert!((m[0] - 0.1).abs() < 1e-15 && (m[1] - 0.05).abs() < 1e-15);
/// ```
pub fn lumped_masses(triangles: &[[usize; 3]], rest: &[f64], density: f64) -> Vec<f64> {
    let mut m = vec![0.0; rest.len() / 3];
    for (t, a) in triangles.iter().zip(triangle_areas(triangles, rest)) {
        for &i in t {
            m[i] += density * a / 3.0;
        }
    }
    m
}

/// The edges of a triangle mesh, each once as `[min, max]`, sorted.
pub fn edges(triangles: &[[usize; 3]]) -> Vec<[usize; 2]> {
    let mut e: Vec<[usize; 2]> = triangles
        .iter()
        .flat_map(|t| [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])])
        .map(|(a, b)| [a.min(b), a.max(b)])
        .collect();
    e.sort_unstable();
    e.dedup();
    e
}

/// Why a mesh's hinges (two triangles on an edge) are not all defined.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum HingeDefect {
    /// an edge on three or more triangles
    NonManifold {
        /// the edge `[min, max]`
        edge: [usize; 2],
        /// the triangles on it
        triangles: Vec<usize>,
    },
    /// two triangles that run along their shared edge the same way: their normals disagree,
    /// so the angle between them is not the fold
    Inconsistent {
        /// the edge `[min, max]`
        edge: [usize; 2],
        /// the two triangles
        triangles: [usize; 2],
    },
}

impl fmt::Display for HingeDefect {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            HingeDefect::NonManifold { edge, triangles } => write!(
                f,
                "edge ({}, {}) is non-manifold: it is on {} triangles ({}), a hinge needs two",
                edge[0],
                edge[1],
                triangles.len(),
                triangles
                    .iter()
                    .map(|t| t.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            HingeDefect::Inconsistent { edge, triangles } => write!(
                f,
                "triangles {} and {} are oriented inconsistently across edge ({}, {}): reverse one",
                triangles[0], triangles[1], edge[0], edge[1]
            ),
        }
    }
}

/// Checks that every edge is on one or two triangles, and that two triangles on an edge run
/// along it in opposite directions (a consistently oriented manifold, where every interior
/// edge is a hinge with a signed fold angle). The first defect, by edge, is returned.
///
/// ```
/// use optistep::surface::{check_hinges, HingeDefect};
/// assert_eq!(check_hinges(&[[0, 1, 2], [0, 2, 3]]), Ok(()));
/// assert_eq!(
///     check_hinges(&[[0, 1, 2], [0, 3, 2]]),
///     Err(HingeDefect::Inconsistent { edge: [0, 2], triangles: [0, 1] })
/// );
/// ```
pub fn check_hinges(triangles: &[[usize; 3]]) -> Result<(), HingeDefect> {
    // edge → (triangle, runs from min to max)
    let mut on: BTreeMap<[usize; 2], Vec<(usize, bool)>> = BTreeMap::new();
    for (k, t) in triangles.iter().enumerate() {
        for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            on.entry([a.min(b), a.max(b)]).or_default().push((k, a < b));
        }
    }
    for (edge, sides) in on {
        match sides[..] {
            [_] => {}
            [(s, up), (t, up2)] => {
                if up == up2 {
                    return Err(HingeDefect::Inconsistent {
                        edge,
                        triangles: [s, t],
                    });
                }
            }
            _ => {
                return Err(HingeDefect::NonManifold {
                    edge,
                    triangles: sides.iter().map(|s| s.0).collect(),
                })
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fan_of_three_on_one_edge_is_non_manifold() {
        let t = [[0, 1, 2], [1, 0, 3], [0, 1, 4]];
        assert_eq!(
            check_hinges(&t),
            Err(HingeDefect::NonManifold {
                edge: [0, 1],
                triangles: vec![0, 1, 2]
            })
        );
        assert_eq!(edges(&t).len(), 7);
    }

    /// Lumped masses add up to ρ times the area for any mesh, not just a grid.
    #[test]
    fn lumped_masses_add_up_to_density_times_area() {
        // A skewed fan around vertex 0.
        let rest = [
            0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 1.0, 1.5, 0.0, -1.0, 0.7, 0.2, -0.5, -1.0, 0.4,
        ];
        let t = [[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]];
        let area: f64 = triangle_areas(&t, &rest).iter().sum();
        let m = lumped_masses(&t, &rest, 0.25);
        approx::assert_relative_eq!(m.iter().sum::<f64>(), 0.25 * area, max_relative = 1e-14);
        // The hub is on every triangle: a third of the whole.
        approx::assert_relative_eq!(m[0], 0.25 * area / 3.0, max_relative = 1e-14);
    }
}
