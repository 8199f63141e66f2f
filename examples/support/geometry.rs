//! Independent checks of the contact guarantee, shared by `tests/self_contact.rs` and the
//! `contact_guarantees` example: brute force over every pair of primitives, with closest-point
//! routines (Ericson, *Real-Time Collision Detection*, 5.1.5 and 5.1.9) and a swept test by the
//! roots of the coplanarity cubic — none of it the code that prevents crossings.
#![allow(dead_code)]
// Brute force over index ranges reads closest to the definitions it checks.
#![allow(clippy::needless_range_loop, clippy::type_complexity)]

pub type P = [f64; 3];

fn sub(a: &P, b: &P) -> P {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn add(a: &P, b: &P) -> P {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn scale(a: &P, s: f64) -> P {
    [a[0] * s, a[1] * s, a[2] * s]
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
fn norm(a: &P) -> f64 {
    dot(a, a).sqrt()
}
fn lerp(a: &P, b: &P, t: f64) -> P {
    add(a, &scale(&sub(b, a), t))
}

/// The point of triangle `abc` closest to `p` (Ericson 5.1.5, by Voronoi regions).
pub fn closest_on_triangle(p: &P, a: &P, b: &P, c: &P) -> P {
    let (ab, ac, ap) = (sub(b, a), sub(c, a), sub(p, a));
    let (d1, d2) = (dot(&ab, &ap), dot(&ac, &ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = sub(p, b);
    let (d3, d4) = (dot(&ab, &bp), dot(&ac, &bp));
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return add(a, &scale(&ab, d1 / (d1 - d3)));
    }
    let cp = sub(p, c);
    let (d5, d6) = (dot(&ab, &cp), dot(&ac, &cp));
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return add(a, &scale(&ac, d2 / (d2 - d6)));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return add(b, &scale(&sub(c, b), w));
    }
    let den = 1.0 / (va + vb + vc);
    let (v, w) = (vb * den, vc * den);
    add(a, &add(&scale(&ab, v), &scale(&ac, w)))
}

/// Distance of `p` from triangle `abc`.
pub fn point_triangle(p: &P, a: &P, b: &P, c: &P) -> f64 {
    norm(&sub(p, &closest_on_triangle(p, a, b, c)))
}

/// Distance between segments `p1q1` and `p2q2` (Ericson 5.1.9).
pub fn segment_segment(p1: &P, q1: &P, p2: &P, q2: &P) -> f64 {
    let (d1, d2, r) = (sub(q1, p1), sub(q2, p2), sub(p1, p2));
    let (a, e, f) = (dot(&d1, &d1), dot(&d2, &d2), dot(&d2, &r));
    let (s, t);
    if a <= 1e-300 && e <= 1e-300 {
        return norm(&r);
    }
    if a <= 1e-300 {
        s = 0.0;
        t = (f / e).clamp(0.0, 1.0);
    } else {
        let c = dot(&d1, &r);
        if e <= 1e-300 {
            t = 0.0;
            s = (-c / a).clamp(0.0, 1.0);
        } else {
            let b = dot(&d1, &d2);
            let den = a * e - b * b;
            let s0 = if den > 0.0 {
                ((b * f - c * e) / den).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let t0 = (b * s0 + f) / e;
            if t0 < 0.0 {
                t = 0.0;
                s = (-c / a).clamp(0.0, 1.0);
            } else if t0 > 1.0 {
                t = 1.0;
                s = ((b - c) / a).clamp(0.0, 1.0);
            } else {
                t = t0;
                s = s0;
            }
        }
    }
    norm(&sub(&add(p1, &scale(&d1, s)), &add(p2, &scale(&d2, t))))
}

/// Whether segment `pq` passes through the closed triangle `abc` (signed volumes). Where the
/// segment lies in the triangle's plane to round-off (a flat cloth's neighbouring
/// primitives), the signs are noise and the distance decides: they meet if it is zero to
/// round-off.
pub fn segment_through_triangle(p: &P, q: &P, a: &P, b: &P, c: &P) -> bool {
    let vol = |u: &P, v: &P, w: &P, x: &P| dot(&sub(v, u), &cross(&sub(w, u), &sub(x, u)));
    let (sp, sq) = (vol(a, b, c, p), vol(a, b, c, q));
    let size = [
        norm(&sub(q, p)),
        norm(&sub(b, a)),
        norm(&sub(c, b)),
        norm(&sub(a, c)),
    ]
    .into_iter()
    .fold(0.0f64, f64::max);
    let flat = 1e-10 * size.powi(3);
    if sp.abs() <= flat && sq.abs() <= flat {
        let d = point_triangle(p, a, b, c)
            .min(point_triangle(q, a, b, c))
            .min(segment_segment(p, q, a, b))
            .min(segment_segment(p, q, b, c))
            .min(segment_segment(p, q, c, a));
        return d <= 1e-12 * size;
    }
    if sp * sq > 0.0 {
        return false;
    }
    // The line pq meets the triangle's inside: the three edge volumes agree in sign.
    let (s1, s2, s3) = (vol(p, q, a, b), vol(p, q, b, c), vol(p, q, c, a));
    (s1 >= 0.0 && s2 >= 0.0 && s3 >= 0.0) || (s1 <= 0.0 && s2 <= 0.0 && s3 <= 0.0)
}

/// The surfaces of a check: the cloth (its triangles over `x`) and fixed obstacle meshes.
pub struct Surfaces {
    pub triangles: Vec<[usize; 3]>,
    pub edges: Vec<[usize; 2]>,
    /// obstacle meshes: vertices (where they are), triangles and edges
    pub obstacles: Vec<(Vec<P>, Vec<[usize; 3]>, Vec<[usize; 2]>)>,
}

impl Surfaces {
    pub fn new(triangles: &[[usize; 3]]) -> Self {
        let mut edges: Vec<[usize; 2]> = triangles
            .iter()
            .flat_map(|t| [[t[0], t[1]], [t[1], t[2]], [t[2], t[0]]])
            .map(|[a, b]| [a.min(b), a.max(b)])
            .collect();
        edges.sort_unstable();
        edges.dedup();
        Self {
            triangles: triangles.to_vec(),
            edges,
            obstacles: Vec::new(),
        }
    }

    /// Adds a fixed obstacle mesh.
    pub fn add_obstacle(&mut self, vertices: Vec<P>, triangles: Vec<[usize; 3]>) {
        let edges = Self::obstacle_edges(&triangles);
        self.obstacles.push((vertices, triangles, edges));
    }

    fn obstacle_edges(t: &[[usize; 3]]) -> Vec<[usize; 2]> {
        let mut e: Vec<[usize; 2]> = t
            .iter()
            .flat_map(|t| [[t[0], t[1]], [t[1], t[2]], [t[2], t[0]]])
            .map(|[a, b]| [a.min(b), a.max(b)])
            .collect();
        e.sort_unstable();
        e.dedup();
        e
    }

    /// Every edge through a triangle at `x`: cloth edges through cloth triangles they share
    /// no vertex with and through obstacle triangles, obstacle edges through cloth triangles
    /// (pairs whose boxes do not overlap cannot cross and are skipped).
    pub fn crossings(&self, x: &[f64]) -> Vec<String> {
        let p = |i: usize| [x[3 * i], x[3 * i + 1], x[3 * i + 2]];
        let bound = |pts: &[P]| {
            let mut lo = [f64::INFINITY; 3];
            let mut hi = [f64::NEG_INFINITY; 3];
            for q in pts {
                for c in 0..3 {
                    lo[c] = lo[c].min(q[c]);
                    hi[c] = hi[c].max(q[c]);
                }
            }
            (lo, hi)
        };
        let overlap = |a: &(P, P), b: &(P, P)| (0..3).all(|c| a.0[c] <= b.1[c] && b.0[c] <= a.1[c]);
        let tri_box: Vec<(P, P)> = self
            .triangles
            .iter()
            .map(|t| bound(&[p(t[0]), p(t[1]), p(t[2])]))
            .collect();
        let mut found = Vec::new();
        for e in &self.edges {
            let (a, b) = (p(e[0]), p(e[1]));
            let eb = bound(&[a, b]);
            for (t, tb) in self.triangles.iter().zip(&tri_box) {
                if t.contains(&e[0]) || t.contains(&e[1]) || !overlap(&eb, tb) {
                    continue;
                }
                if segment_through_triangle(&a, &b, &p(t[0]), &p(t[1]), &p(t[2])) {
                    found.push(format!("cloth edge {e:?} through cloth triangle {t:?}"));
                }
            }
            for (k, (v, tris, _)) in self.obstacles.iter().enumerate() {
                for t in tris {
                    let (ta, tb, tc) = (v[t[0]], v[t[1]], v[t[2]]);
                    if overlap(&eb, &bound(&[ta, tb, tc]))
                        && segment_through_triangle(&a, &b, &ta, &tb, &tc)
                    {
                        found.push(format!(
                            "cloth edge {e:?} through obstacle {k} triangle {t:?}"
                        ));
                    }
                }
            }
        }
        for (k, (v, _, edges)) in self.obstacles.iter().enumerate() {
            for e in edges {
                let eb = bound(&[v[e[0]], v[e[1]]]);
                for (t, tb) in self.triangles.iter().zip(&tri_box) {
                    if overlap(&eb, tb)
                        && segment_through_triangle(
                            &v[e[0]],
                            &v[e[1]],
                            &p(t[0]),
                            &p(t[1]),
                            &p(t[2]),
                        )
                    {
                        found.push(format!(
                            "obstacle {k} edge {e:?} through cloth triangle {t:?}"
                        ));
                    }
                }
            }
        }
        found
    }

    /// The smallest distance between primitives sharing no vertex at `x`: cloth point–triangle
    /// and edge–edge pairs, cloth against obstacles both ways (pairs whose boxes are farther
    /// apart than the best so far are skipped: their distance cannot be smaller).
    pub fn closest(&self, x: &[f64]) -> f64 {
        let p = |i: usize| [x[3 * i], x[3 * i + 1], x[3 * i + 2]];
        let n = x.len() / 3;
        let bound = |pts: &[P]| {
            let mut lo = [f64::INFINITY; 3];
            let mut hi = [f64::NEG_INFINITY; 3];
            for q in pts {
                for c in 0..3 {
                    lo[c] = lo[c].min(q[c]);
                    hi[c] = hi[c].max(q[c]);
                }
            }
            (lo, hi)
        };
        let gap = |a: &(P, P), b: &(P, P)| {
            let mut g = 0.0f64;
            for c in 0..3 {
                let d = (a.0[c] - b.1[c]).max(b.0[c] - a.1[c]).max(0.0);
                g += d * d;
            }
            g.sqrt()
        };
        let mut best = f64::INFINITY;
        let vbox: Vec<(P, P)> = (0..n).map(|i| bound(&[p(i)])).collect();
        let tris: Vec<([P; 3], (P, P))> = self
            .triangles
            .iter()
            .map(|t| {
                let c = [p(t[0]), p(t[1]), p(t[2])];
                (c, bound(&c))
            })
            .collect();
        let edges: Vec<([P; 2], (P, P))> = self
            .edges
            .iter()
            .map(|e| {
                let c = [p(e[0]), p(e[1])];
                (c, bound(&c))
            })
            .collect();
        for (t, (c, b)) in self.triangles.iter().zip(&tris) {
            for i in 0..n {
                if !t.contains(&i) && gap(b, &vbox[i]) < best {
                    best = best.min(point_triangle(&p(i), &c[0], &c[1], &c[2]));
                }
            }
        }
        for (i, (e, (c, b))) in self.edges.iter().zip(&edges).enumerate() {
            for (f, (d, fb)) in self.edges[i + 1..].iter().zip(&edges[i + 1..]) {
                if f.contains(&e[0]) || f.contains(&e[1]) || gap(b, fb) >= best {
                    continue;
                }
                best = best.min(segment_segment(&c[0], &c[1], &d[0], &d[1]));
            }
        }
        for (v, otris, oedges) in &self.obstacles {
            for (c, b) in &tris {
                for q in v {
                    if gap(b, &bound(&[*q])) < best {
                        best = best.min(point_triangle(q, &c[0], &c[1], &c[2]));
                    }
                }
            }
            for t in otris {
                let (a, bb, cc) = (v[t[0]], v[t[1]], v[t[2]]);
                let ob = bound(&[a, bb, cc]);
                for i in 0..n {
                    if gap(&ob, &vbox[i]) < best {
                        best = best.min(point_triangle(&p(i), &a, &bb, &cc));
                    }
                }
            }
            for f in oedges {
                let ob = bound(&[v[f[0]], v[f[1]]]);
                for (c, b) in &edges {
                    if gap(b, &ob) < best {
                        best = best.min(segment_segment(&c[0], &c[1], &v[f[0]], &v[f[1]]));
                    }
                }
            }
        }
        best
    }

    /// Pairs that pass through each other while `x0` moves linearly to `x1` (obstacles fixed):
    /// a point through a triangle or an edge through an edge, found where the signed volume of
    /// the pair's four points — a cubic in time — changes sign, and checked there.
    pub fn swept_crossings(&self, x0: &[f64], x1: &[f64]) -> Vec<String> {
        let at = |i: usize, t: f64| {
            lerp(
                &[x0[3 * i], x0[3 * i + 1], x0[3 * i + 2]],
                &[x1[3 * i], x1[3 * i + 1], x1[3 * i + 2]],
                t,
            )
        };
        let fixed = |q: P| move |_t: f64| q;
        let n = x0.len() / 3;
        let sweep_box = |ids: &[usize]| {
            let mut lo = [f64::INFINITY; 3];
            let mut hi = [f64::NEG_INFINITY; 3];
            for &i in ids {
                for t in [0.0, 1.0] {
                    let q = at(i, t);
                    for c in 0..3 {
                        lo[c] = lo[c].min(q[c]);
                        hi[c] = hi[c].max(q[c]);
                    }
                }
            }
            (lo, hi)
        };
        let overlap = |a: &(P, P), b: &(P, P)| (0..3).all(|c| a.0[c] <= b.1[c] && b.0[c] <= a.1[c]);
        let static_box = |pts: &[P]| {
            let mut lo = [f64::INFINITY; 3];
            let mut hi = [f64::NEG_INFINITY; 3];
            for q in pts {
                for c in 0..3 {
                    lo[c] = lo[c].min(q[c]);
                    hi[c] = hi[c].max(q[c]);
                }
            }
            (lo, hi)
        };
        let mut found = Vec::new();
        let tri_boxes: Vec<(P, P)> = self.triangles.iter().map(|t| sweep_box(t)).collect();
        for (t, tb) in self.triangles.iter().zip(&tri_boxes) {
            for i in 0..n {
                if t.contains(&i) || !overlap(tb, &sweep_box(&[i])) {
                    continue;
                }
                if point_passes_triangle(&|s| at(i, s), &|s| at(t[0], s), &|s| at(t[1], s), &|s| {
                    at(t[2], s)
                }) {
                    found.push(format!("vertex {i} passes through cloth triangle {t:?}"));
                }
            }
        }
        for (k, (v, tris, _)) in self.obstacles.iter().enumerate() {
            for t in tris {
                let ob = static_box(&[v[t[0]], v[t[1]], v[t[2]]]);
                for i in 0..n {
                    if !overlap(&ob, &sweep_box(&[i])) {
                        continue;
                    }
                    if point_passes_triangle(
                        &|s| at(i, s),
                        &fixed(v[t[0]]),
                        &fixed(v[t[1]]),
                        &fixed(v[t[2]]),
                    ) {
                        found.push(format!(
                            "vertex {i} passes through obstacle {k} triangle {t:?}"
                        ));
                    }
                }
            }
            for (t, tb) in self.triangles.iter().zip(&tri_boxes) {
                for (j, q) in v.iter().enumerate() {
                    if !overlap(tb, &static_box(&[*q])) {
                        continue;
                    }
                    if point_passes_triangle(&fixed(*q), &|s| at(t[0], s), &|s| at(t[1], s), &|s| {
                        at(t[2], s)
                    }) {
                        found.push(format!(
                            "obstacle {k} vertex {j} passes through cloth triangle {t:?}"
                        ));
                    }
                }
            }
        }
        let edge_boxes: Vec<(P, P)> = self.edges.iter().map(|e| sweep_box(e)).collect();
        for (i, (e, eb)) in self.edges.iter().zip(&edge_boxes).enumerate() {
            for (f, fb) in self.edges[i + 1..].iter().zip(&edge_boxes[i + 1..]) {
                if f.contains(&e[0]) || f.contains(&e[1]) || !overlap(eb, fb) {
                    continue;
                }
                if edges_pass(&|s| at(e[0], s), &|s| at(e[1], s), &|s| at(f[0], s), &|s| {
                    at(f[1], s)
                }) {
                    found.push(format!("cloth edge {e:?} passes through cloth edge {f:?}"));
                }
            }
            for (k, (v, _, oedges)) in self.obstacles.iter().enumerate() {
                for f in oedges {
                    if !overlap(eb, &static_box(&[v[f[0]], v[f[1]]])) {
                        continue;
                    }
                    if edges_pass(
                        &|s| at(e[0], s),
                        &|s| at(e[1], s),
                        &fixed(v[f[0]]),
                        &fixed(v[f[1]]),
                    ) {
                        found.push(format!(
                            "cloth edge {e:?} passes through obstacle {k} edge {f:?}"
                        ));
                    }
                }
            }
        }
        found
    }
}

type Path<'a> = &'a dyn Fn(f64) -> P;

/// The times in [0, 1] where the signed volume of the four moving points changes sign.
fn coplanar_times(a: Path, b: Path, c: Path, d: Path) -> Vec<f64> {
    let vol = |t: f64| {
        let (a, b, c, d) = (a(t), b(t), c(t), d(t));
        dot(&sub(&b, &a), &cross(&sub(&c, &a), &sub(&d, &a)))
    };
    // The volume is a cubic in t: its coefficients from four samples, then the monotone
    // pieces between the derivative's roots, each bisected where it changes sign.
    let f: [f64; 4] = [0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0].map(vol);
    let c0 = f[0];
    let c1 = (-11.0 * f[0] + 18.0 * f[1] - 9.0 * f[2] + 2.0 * f[3]) / 2.0;
    let c2 = (18.0 * f[0] - 45.0 * f[1] + 36.0 * f[2] - 9.0 * f[3]) / 2.0;
    let c3 = (-9.0 * f[0] + 27.0 * f[1] - 27.0 * f[2] + 9.0 * f[3]) / 2.0;
    let _ = c0;
    let mut cuts = vec![0.0, 1.0];
    // roots of 3 c3 t² + 2 c2 t + c1
    let (qa, qb, qc) = (3.0 * c3, 2.0 * c2, c1);
    if qa.abs() > 1e-300 {
        let disc = qb * qb - 4.0 * qa * qc;
        if disc >= 0.0 {
            for r in [
                (-qb - disc.sqrt()) / (2.0 * qa),
                (-qb + disc.sqrt()) / (2.0 * qa),
            ] {
                if r > 0.0 && r < 1.0 {
                    cuts.push(r);
                }
            }
        }
    } else if qb.abs() > 1e-300 {
        let r = -qc / qb;
        if r > 0.0 && r < 1.0 {
            cuts.push(r);
        }
    }
    cuts.sort_by(f64::total_cmp);
    let mut roots = Vec::new();
    for w in cuts.windows(2) {
        let (mut lo, mut hi) = (w[0], w[1]);
        let (vlo, vhi) = (vol(lo), vol(hi));
        if vlo == 0.0 {
            roots.push(lo);
            continue;
        }
        if vlo * vhi > 0.0 {
            continue;
        }
        for _ in 0..80 {
            let mid = 0.5 * (lo + hi);
            if vol(mid) * vlo > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        roots.push(0.5 * (lo + hi));
    }
    roots
}

/// Whether the moving point passes through the moving triangle (coplanar inside it).
fn point_passes_triangle(p: Path, a: Path, b: Path, c: Path) -> bool {
    coplanar_times(p, a, b, c).into_iter().any(|t| {
        let (q, a, b, c) = (p(t), a(t), b(t), c(t));
        let size = norm(&sub(&b, &a)).max(norm(&sub(&c, &a)));
        point_triangle(&q, &a, &b, &c) <= 1e-12 * size
    })
}

/// Whether the moving edges pass through each other (coplanar and meeting).
fn edges_pass(a0: Path, a1: Path, b0: Path, b1: Path) -> bool {
    coplanar_times(a0, a1, b0, b1).into_iter().any(|t| {
        let (p, q, r, s) = (a0(t), a1(t), b0(t), b1(t));
        let size = norm(&sub(&q, &p)).max(norm(&sub(&s, &r)));
        segment_segment(&p, &q, &r, &s) <= 1e-12 * size
    })
}
