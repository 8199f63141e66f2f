//! Unsigned distances between mesh primitives — point–triangle and edge–edge — as in IPC
//! (Li et al., SIGGRAPH 2020, §4): each pair is first classified by the features that realise
//! its distance (a vertex, an edge or the face of the triangle; the two lines, or an endpoint
//! against the other edge, or two endpoints), then the squared distance of that feature pair is
//! evaluated by one smooth formula, generic over [`Real`] so that the same code gives plain
//! values and, with [`Jet`](super::jet::Jet), exact gradients and Hessians:
//!
//! - point–point `‖p − q‖²`;
//! - point–line `‖(b − a) × (p − a)‖² / ‖b − a‖²`;
//! - point–plane `((p − t₀)·n)² / ‖n‖²`, `n = (t₁ − t₀) × (t₂ − t₀)`;
//! - line–line `((b₀ − a₀)·n)² / ‖n‖²`, `n = (a₁ − a₀) × (b₁ − b₀)`.
//!
//! The squared distance is continuous across the feature regions (and `C¹` away from their
//! seams), so the barrier on it is too. Nearly parallel edges, where the line–line formula is
//! singular, are classified by their endpoints, and the edge–edge energy is multiplied by IPC's
//! mollifier `m(c)` of `c = ‖(a₁ − a₀) × (b₁ − b₀)‖²`, which takes it smoothly to zero there
//! (the endpoints' point–triangle pairs carry that contact instead).

use super::jet::{Jet, Real, Vec3};

/// The features realising a point–triangle distance (indices into `[p, t₀, t₁, t₂]`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum PointTriangle {
    /// the point and vertex `k ∈ {1, 2, 3}`
    Vertex(usize),
    /// the point and the edge `(i, j)`
    Edge(usize, usize),
    /// the point and the plane of the face
    Face,
}

/// The features realising an edge–edge distance (indices into `[a₀, a₁, b₀, b₁]`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum EdgeEdge {
    /// the two lines
    Lines,
    /// endpoint `point` and the edge `(i, j)`
    PointEdge(usize, usize, usize),
    /// two endpoints
    Points(usize, usize),
}

type P = [f64; 3];

pub(crate) fn sub(a: &P, b: &P) -> P {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: &P, b: &P) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: &P, b: &P) -> P {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Which features of the triangle `(t₀, t₁, t₂)` are closest to `p` (Ericson, *Real-Time
/// Collision Detection*, §5.1.5: the Voronoi regions of vertices, edges and face).
pub(crate) fn classify_point_triangle(p: &P, t0: &P, t1: &P, t2: &P) -> PointTriangle {
    let (ab, ac, ap) = (sub(t1, t0), sub(t2, t0), sub(p, t0));
    let (d1, d2) = (dot(&ab, &ap), dot(&ac, &ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return PointTriangle::Vertex(1);
    }
    let bp = sub(p, t1);
    let (d3, d4) = (dot(&ab, &bp), dot(&ac, &bp));
    if d3 >= 0.0 && d4 <= d3 {
        return PointTriangle::Vertex(2);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return PointTriangle::Edge(1, 2);
    }
    let cp = sub(p, t2);
    let (d5, d6) = (dot(&ab, &cp), dot(&ac, &cp));
    if d6 >= 0.0 && d5 <= d6 {
        return PointTriangle::Vertex(3);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return PointTriangle::Edge(1, 3);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return PointTriangle::Edge(2, 3);
    }
    PointTriangle::Face
}

/// Which features of the segments `(a₀, a₁)` and `(b₀, b₁)` are closest (Ericson §5.1.9: the
/// closest parameters `s`, `t`, clamped to `[0, 1]`). Nearly parallel segments (the line–line
/// formula's denominator below `1e-10` of its scale) are classified by their endpoints.
pub(crate) fn classify_edge_edge(a0: &P, a1: &P, b0: &P, b1: &P) -> EdgeEdge {
    let (s, t, parallel) = segment_parameters(a0, a1, b0, b1);
    let end = |u: f64| u <= 0.0 || u >= 1.0;
    let (ia, ib) = (if s >= 1.0 { 1 } else { 0 }, if t >= 1.0 { 3 } else { 2 });
    match (end(s), end(t)) {
        (false, false) if !parallel => EdgeEdge::Lines,
        (false, false) => EdgeEdge::PointEdge(ib, 0, 1),
        (true, false) => EdgeEdge::PointEdge(ia, 2, 3),
        (false, true) => EdgeEdge::PointEdge(ib, 0, 1),
        (true, true) => EdgeEdge::Points(ia, ib),
    }
}

/// The parameters `(s, t)` of the closest points `a₀ + s (a₁ − a₀)`, `b₀ + t (b₁ − b₀)` of
/// two segments (Ericson 5.1.9), and whether they are parallel (then `s` starts at 0).
pub(crate) fn segment_parameters(a0: &P, a1: &P, b0: &P, b1: &P) -> (f64, f64, bool) {
    let (d1, d2, r) = (sub(a1, a0), sub(b1, b0), sub(a0, b0));
    let (a, e, f) = (dot(&d1, &d1), dot(&d2, &d2), dot(&d2, &r));
    let (b, c) = (dot(&d1, &d2), dot(&d1, &r));
    let denom = a * e - b * b;
    let parallel = denom <= 1e-10 * a * e;
    let mut s = if parallel {
        0.0
    } else {
        ((b * f - c * e) / denom).clamp(0.0, 1.0)
    };
    let mut t = (b * s + f) / e;
    if t < 0.0 {
        t = 0.0;
        s = (-c / a).clamp(0.0, 1.0);
    } else if t > 1.0 {
        t = 1.0;
        s = ((b - c) / a).clamp(0.0, 1.0);
    }
    (s, t, parallel)
}

/// `‖p − q‖²`.
pub(crate) fn point_point<T: Real>(p: &Vec3<T>, q: &Vec3<T>) -> T {
    p.sub(q).norm_squared()
}

/// `‖(b − a) × (p − a)‖² / ‖b − a‖²`.
pub(crate) fn point_line<T: Real>(p: &Vec3<T>, a: &Vec3<T>, b: &Vec3<T>) -> T {
    let e = b.sub(a);
    e.cross(&p.sub(a)).norm_squared() / e.norm_squared()
}

/// `((p − t₀)·n)² / ‖n‖²`, `n = (t₁ − t₀) × (t₂ − t₀)`.
pub(crate) fn point_plane<T: Real>(p: &Vec3<T>, t0: &Vec3<T>, t1: &Vec3<T>, t2: &Vec3<T>) -> T {
    let n = t1.sub(t0).cross(&t2.sub(t0));
    let h = p.sub(t0).dot(&n);
    h * h / n.norm_squared()
}

/// `((b₀ − a₀)·n)² / ‖n‖²`, `n = (a₁ − a₀) × (b₁ − b₀)`.
pub(crate) fn line_line<T: Real>(a0: &Vec3<T>, a1: &Vec3<T>, b0: &Vec3<T>, b1: &Vec3<T>) -> T {
    let n = a1.sub(a0).cross(&b1.sub(b0));
    let h = b0.sub(a0).dot(&n);
    h * h / n.norm_squared()
}

/// `f = (w·n)² / ‖n‖²`, `n = u₁ × u₂` — the point–plane formula with `w = p − t₀`,
/// `uₖ = tₖ − t₀`, and the line–line one with `w = b₀ − a₀`, `u₁ = a₁ − a₀`, `u₂ = b₁ − b₀` —
/// with its gradient and Hessian in `y = (w, u₁, u₂)`, in closed form (a few outer products
/// instead of a dozen products of nine-variable jets).
///
/// With `h = w·n` (a triple product, so `∇h = (n, u₂ × w, w × u₁)` and `∇²h` has the blocks
/// `∂²h/∂w∂u₁ = [u₂]×ᵀ`, `∂²h/∂w∂u₂ = [u₁]×`, `∂²h/∂u₁∂u₂ = [w]×ᵀ`, `[v]×` the cross-product
/// matrix) and `q = ‖n‖² = ‖u₁‖²‖u₂‖² − (u₁·u₂)²`:
///
/// $$ \nabla f = \tfrac{2h}{q}\nabla h - \tfrac{h^2}{q^2}\nabla q, \qquad
///    \nabla^2 f = \tfrac{2}{q}\nabla h\nabla h^\top + \tfrac{2h}{q}\nabla^2 h
///    - \tfrac{2h}{q^2}(\nabla h\nabla q^\top + \nabla q\nabla h^\top)
///    + \tfrac{2h^2}{q^3}\nabla q\nabla q^\top - \tfrac{h^2}{q^2}\nabla^2 q. $$
pub(crate) fn plane_squared_jet(w: &P, u1: &P, u2: &P) -> Jet<9> {
    use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
    let (w, a, b) = (Vector3::from(*w), Vector3::from(*u1), Vector3::from(*u2));
    let n = a.cross(&b);
    let h = w.dot(&n);
    let (aa, bb, ab) = (a.dot(&a), b.dot(&b), a.dot(&b));
    let q = n.dot(&n);
    let mut gh = SVector::<f64, 9>::zeros();
    gh.fixed_rows_mut::<3>(0).copy_from(&n);
    gh.fixed_rows_mut::<3>(3).copy_from(&b.cross(&w));
    gh.fixed_rows_mut::<3>(6).copy_from(&w.cross(&a));
    let mut gq = SVector::<f64, 9>::zeros();
    gq.fixed_rows_mut::<3>(3)
        .copy_from(&((a * bb - b * ab) * 2.0));
    gq.fixed_rows_mut::<3>(6)
        .copy_from(&((b * aa - a * ab) * 2.0));
    // ∇²h: the off-diagonal blocks of the triple product.
    let mut hh = SMatrix::<f64, 9, 9>::zeros();
    let (wu1, wu2, u1u2) = (
        b.cross_matrix().transpose(),
        a.cross_matrix(),
        w.cross_matrix().transpose(),
    );
    for (i, j, m) in [(0, 3, wu1), (0, 6, wu2), (3, 6, u1u2)] {
        hh.fixed_view_mut::<3, 3>(i, j).copy_from(&m);
        hh.fixed_view_mut::<3, 3>(j, i).copy_from(&m.transpose());
    }
    // ∇²q: blocks in (u₁, u₂) only.
    let eye = Matrix3::<f64>::identity();
    let mut hq = SMatrix::<f64, 9, 9>::zeros();
    let qab = a * b.transpose() * 4.0 - b * a.transpose() * 2.0 - eye * (2.0 * ab);
    hq.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&(eye * (2.0 * bb) - b * b.transpose() * 2.0));
    hq.fixed_view_mut::<3, 3>(6, 6)
        .copy_from(&(eye * (2.0 * aa) - a * a.transpose() * 2.0));
    hq.fixed_view_mut::<3, 3>(3, 6).copy_from(&qab);
    hq.fixed_view_mut::<3, 3>(6, 3).copy_from(&qab.transpose());
    let (r, r2) = (h / q, h * h / (q * q));
    let g = gh * (2.0 * r) - gq * r2;
    let hess = SMatrix::<f64, 9, 9>::from_fn(|i, j| {
        (2.0 / q) * gh[i] * gh[j] + 2.0 * r * hh[(i, j)]
            - (2.0 * r / q) * (gh[i] * gq[j] + gq[i] * gh[j])
            + (2.0 * r2 / q) * gq[i] * gq[j]
            - r2 * hq[(i, j)]
    });
    Jet {
        v: h * r,
        g,
        h: hess,
    }
}

/// The squared point–triangle distance of `x = [p, t₀, t₁, t₂]` for the features `kind`.
pub(crate) fn point_triangle<T: Real>(x: &[Vec3<T>; 4], kind: PointTriangle) -> T {
    match kind {
        PointTriangle::Vertex(k) => point_point(&x[0], &x[k]),
        PointTriangle::Edge(i, j) => point_line(&x[0], &x[i], &x[j]),
        PointTriangle::Face => point_plane(&x[0], &x[1], &x[2], &x[3]),
    }
}

/// The squared edge–edge distance of `x = [a₀, a₁, b₀, b₁]` for the features `kind`.
pub(crate) fn edge_edge<T: Real>(x: &[Vec3<T>; 4], kind: EdgeEdge) -> T {
    match kind {
        EdgeEdge::Lines => line_line(&x[0], &x[1], &x[2], &x[3]),
        EdgeEdge::PointEdge(p, i, j) => point_line(&x[p], &x[i], &x[j]),
        EdgeEdge::Points(i, j) => point_point(&x[i], &x[j]),
    }
}

/// `c = ‖(a₁ − a₀) × (b₁ − b₀)‖²`, what the edge–edge mollifier acts on.
pub(crate) fn edge_cross_squared<T: Real>(x: &[Vec3<T>; 4]) -> T {
    x[1].sub(&x[0]).cross(&x[3].sub(&x[2])).norm_squared()
}

/// Squared distances of plain positions, classified on the spot.
pub(crate) fn point_triangle_squared(x: &[P; 4]) -> f64 {
    let kind = classify_point_triangle(&x[0], &x[1], &x[2], &x[3]);
    point_triangle(&x.map(Vec3), kind)
}

/// Squared edge–edge distance of plain positions, classified on the spot.
pub(crate) fn edge_edge_squared(x: &[P; 4]) -> f64 {
    let kind = classify_edge_edge(&x[0], &x[1], &x[2], &x[3]);
    edge_edge(&x.map(Vec3), kind)
}

/// The parameter `t ∈ [0, 1]` of the point of segment `(a, b)` closest to `c`.
pub(crate) fn segment_parameter(c: &P, a: &P, b: &P) -> f64 {
    let (ab, ac) = (sub(b, a), sub(c, a));
    let l = dot(&ab, &ab);
    if l > 0.0 {
        (dot(&ac, &ab) / l).clamp(0.0, 1.0)
    } else {
        0.0
    }
}

/// The squared distance from `c` to the segment `(a, b)`.
pub(crate) fn point_segment_squared(c: &P, a: &P, b: &P) -> f64 {
    let ab = sub(b, a);
    let t = segment_parameter(c, a, b);
    let q = [a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2]];
    let d = sub(c, &q);
    dot(&d, &d)
}

/// Whether the segment `(a, b)` crosses the triangle `(t₀, t₁, t₂)` (Möller–Trumbore on the
/// segment; touching counts).
pub(crate) fn segment_crosses_triangle(a: &P, b: &P, t0: &P, t1: &P, t2: &P) -> bool {
    let (e1, e2, dir) = (sub(t1, t0), sub(t2, t0), sub(b, a));
    let pv = cross(&dir, &e2);
    let det = dot(&e1, &pv);
    let scale = dot(&e1, &e1).max(dot(&e2, &e2)) * dot(&dir, &dir).sqrt();
    if det.abs() <= 1e-14 * scale {
        return false;
    }
    let inv = 1.0 / det;
    let tv = sub(a, t0);
    let u = dot(&tv, &pv) * inv;
    if !(0.0..=1.0).contains(&u) {
        return false;
    }
    let qv = cross(&tv, &e1);
    let v = dot(&dir, &qv) * inv;
    if v < 0.0 || u + v > 1.0 {
        return false;
    }
    let t = dot(&e2, &qv) * inv;
    (0.0..=1.0).contains(&t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    fn random_point(rng: &mut StdRng) -> P {
        [0, 1, 2].map(|_| rng.random_range(-1.0..1.0))
    }

    /// The classified formula against brute force: the minimum over a fine barycentric grid of
    /// the triangle (or a grid of segment parameters) is never below it, and comes within the
    /// grid's resolution of it.
    #[test]
    fn distances_match_brute_force() {
        let mut rng = StdRng::seed_from_u64(7);
        let steps = 300;
        for _ in 0..200 {
            let x = [0; 4].map(|_| random_point(&mut rng));
            let d = point_triangle_squared(&x).sqrt();
            let mut best = f64::INFINITY;
            for i in 0..=steps {
                for j in 0..=steps - i {
                    let (u, v) = (i as f64 / steps as f64, j as f64 / steps as f64);
                    let q = [0, 1, 2]
                        .map(|c| x[1][c] + u * (x[2][c] - x[1][c]) + v * (x[3][c] - x[1][c]));
                    best = best.min(dot(&sub(&x[0], &q), &sub(&x[0], &q)).sqrt());
                }
            }
            assert!(best >= d - 1e-12 && best - d < 1e-2, "pt {d} vs {best}");

            let d = edge_edge_squared(&x).sqrt();
            let mut best = f64::INFINITY;
            for i in 0..=steps {
                for j in 0..=steps {
                    let (s, t) = (i as f64 / steps as f64, j as f64 / steps as f64);
                    let p = [0, 1, 2].map(|c| x[0][c] + s * (x[1][c] - x[0][c]));
                    let q = [0, 1, 2].map(|c| x[2][c] + t * (x[3][c] - x[2][c]));
                    best = best.min(dot(&sub(&p, &q), &sub(&p, &q)).sqrt());
                }
            }
            assert!(best >= d - 1e-12 && best - d < 1e-2, "ee {d} vs {best}");
        }
    }

    #[test]
    fn parallel_edges_are_classified_by_endpoints() {
        let x = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.5, 0.1, 0.0],
            [1.5, 0.1, 0.0],
        ];
        let kind = classify_edge_edge(&x[0], &x[1], &x[2], &x[3]);
        assert_ne!(kind, EdgeEdge::Lines);
        assert!((edge_edge_squared(&x) - 0.01).abs() < 1e-15);
    }

    #[test]
    fn a_segment_through_a_triangle_crosses_it() {
        let t = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let (a, b) = ([0.2, 0.2, -1.0], [0.2, 0.2, 1.0]);
        assert!(segment_crosses_triangle(&a, &b, &t[0], &t[1], &t[2]));
        let (a, b) = ([0.8, 0.8, -1.0], [0.8, 0.8, 1.0]);
        assert!(!segment_crosses_triangle(&a, &b, &t[0], &t[1], &t[2]));
        let (a, b) = ([0.2, 0.2, 0.1], [0.2, 0.2, 1.0]);
        assert!(!segment_crosses_triangle(&a, &b, &t[0], &t[1], &t[2]));
    }
}
