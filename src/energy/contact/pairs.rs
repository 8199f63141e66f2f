//! Barrier energies of primitive pairs — point–triangle, edge–edge (mollified), and a cloth
//! edge or triangle against a sphere — with exact gradients and Hessians.
//!
//! A pair at unsigned distance `d` (its features found by `distance`) carries the barrier
//! `b(d)` of the collider contact, the same function and the same `κ`; an edge–edge pair
//! carries `m(c) b(d)` with IPC's mollifier
//!
//! $$ m(c) = \begin{cases} -c^2/\epsilon_\times^2 + 2c/\epsilon_\times & c < \epsilon_\times \\
//!    1 & c \ge \epsilon_\times \end{cases}, \qquad c = \lVert (a_1 - a_0)\times(b_1 - b_0) \rVert^2, $$
//!
//! `ε× = 1e-3 ‖ā₁ − ā₀‖² ‖b̄₁ − b̄₀‖²` from the rest lengths, which takes the energy of nearly
//! parallel edges smoothly to zero so that it stays `C¹` where the line–line formula is
//! singular. Derivatives come from [`Jet`] arithmetic on the distance formulas — between mesh
//! primitives the two plane formulas (point–plane, line–line) in closed form,
//! [`distance::plane_squared_jet`] — so they are exact within a feature region.

use super::distance::{
    self, classify_edge_edge, classify_point_triangle, edge_cross_squared, EdgeEdge, PointTriangle,
};
use super::jet::{Jet, Real, Vec3};

type P = [f64; 3];

/// The IPC log barrier `b(d) = −κ (d − d̂)² ln(d/d̂)` and its first two derivatives in `d`
/// (zero beyond `d̂`, infinite at and below zero).
pub(crate) fn barrier(d: f64, dhat: f64, kappa: f64) -> (f64, f64, f64) {
    if d >= dhat {
        return (0.0, 0.0, 0.0);
    }
    if d <= 0.0 {
        return (f64::INFINITY, 0.0, 0.0);
    }
    let (s, l) = (d - dhat, (d / dhat).ln());
    let b = -kappa * s * s * l;
    let db = -kappa * (2.0 * s * l + s * s / d);
    let ddb = -kappa * (2.0 * l + 4.0 * s / d - s * s / (d * d));
    (b, db, ddb)
}

/// IPC's edge–edge mollifier `m(c)` with its derivatives in `c`.
fn mollifier(c: f64, eps: f64) -> (f64, f64, f64) {
    if c >= eps {
        return (1.0, 0.0, 0.0);
    }
    let r = c / eps;
    (r * (2.0 - r), (2.0 - 2.0 * r) / eps, -2.0 / (eps * eps))
}

/// The kind of a pair and the data its energy needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Kind {
    /// `[p, t₀, t₁, t₂]`
    PointTriangle,
    /// `[a₀, a₁, b₀, b₁]`, with `ε×`
    EdgeEdge { eps: f64 },
    /// `[a, b]` against a sphere
    EdgeSphere { center: P, radius: f64 },
    /// `[t₀, t₁, t₂]` against a sphere
    FaceSphere { center: P, radius: f64 },
}

impl Kind {
    /// How many vertices the pair moves.
    pub fn vertices(self) -> usize {
        match self {
            Kind::PointTriangle | Kind::EdgeEdge { .. } => 4,
            Kind::EdgeSphere { .. } => 2,
            Kind::FaceSphere { .. } => 3,
        }
    }
}

/// The unsigned distance of the pair at `x` (its first [`Kind::vertices`] entries used).
pub(crate) fn distance(kind: Kind, x: &[P; 4]) -> f64 {
    match kind {
        Kind::PointTriangle => distance::point_triangle_squared(x).sqrt(),
        Kind::EdgeEdge { .. } => distance::edge_edge_squared(x).sqrt(),
        Kind::EdgeSphere { center, radius } => {
            distance::point_segment_squared(&center, &x[0], &x[1]).sqrt() - radius
        }
        Kind::FaceSphere { center, radius } => {
            distance::point_triangle_squared(&[center, x[0], x[1], x[2]]).sqrt() - radius
        }
    }
}

/// The pair's energy at `x` (the value alone).
pub(crate) fn energy(kind: Kind, x: &[P; 4], dhat: f64, kappa: f64) -> f64 {
    let d = distance(kind, x);
    let (b, _, _) = barrier(d, dhat, kappa);
    match kind {
        Kind::EdgeEdge { eps } if b > 0.0 && b.is_finite() => {
            let v = x.map(Vec3);
            b * mollifier(edge_cross_squared(&v), eps).0
        }
        _ => b,
    }
}

/// A point of a distance formula: one of the pair's points, or the sphere's centre.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Arg {
    Point(usize),
    Centre,
}

/// The squared-distance formula of the features realising a pair's distance.
#[derive(Clone, Copy, Debug)]
enum Formula {
    PointPoint([Arg; 2]),
    PointLine([Arg; 3]),
    PointPlane([Arg; 4]),
    LineLine([Arg; 4]),
}

impl Formula {
    fn args(&self) -> &[Arg] {
        match self {
            Formula::PointPoint(a) => a,
            Formula::PointLine(a) => a,
            Formula::PointPlane(a) | Formula::LineLine(a) => a,
        }
    }

    /// The pair's points the formula moves, in order of first use, and how many.
    fn live(&self) -> ([usize; 4], usize) {
        let (mut live, mut n) = ([0; 4], 0);
        for a in self.args() {
            if let Arg::Point(k) = *a {
                if !live[..n].contains(&k) {
                    live[n] = k;
                    n += 1;
                }
            }
        }
        (live, n)
    }

    /// The point the formula's differences are taken from, where every argument is a point of
    /// the pair (`None` against a sphere, whose centre does not move): the second argument —
    /// `a` of a point–line, `q` of a point–point, the point the formula subtracts — so the
    /// differences it forms are the same numbers either way. (The plane formulas between mesh
    /// primitives take the closed form instead.)
    fn base(&self) -> Option<usize> {
        let args = self.args();
        if args.contains(&Arg::Centre) {
            return None;
        }
        match args {
            [_, Arg::Point(k), ..] => Some(*k),
            _ => None,
        }
    }

    /// The squared distance as a jet in the `N = 3 × vars` coordinates of the points `vars`,
    /// each taken relative to `base` where there is one (the formula is invariant under a
    /// common translation, so it sees `base` at the origin, a constant).
    fn squared<const N: usize>(
        &self,
        x: &[P; 4],
        centre: &P,
        vars: &[usize],
        base: Option<usize>,
    ) -> Jet<N> {
        let origin = base.map_or([0.0; 3], |b| x[b]);
        let point = |a: Arg| -> Vec3<Jet<N>> {
            match a {
                Arg::Point(k) if Some(k) == base => Vec3([Jet::constant(0.0); 3]),
                Arg::Point(k) => {
                    let slot = vars.iter().position(|&l| l == k).unwrap_or(0);
                    // Filled in place: built through `[T; 3]::map` the three jets were copied
                    // twice each, a visible share of a contact assembly.
                    let mut p = Vec3([Jet::constant(0.0); 3]);
                    for (c, j) in p.0.iter_mut().enumerate() {
                        j.v = x[k][c] - origin[c];
                        j.g[3 * slot + c] = 1.0;
                    }
                    p
                }
                Arg::Centre => Vec3([
                    Jet::constant(centre[0]),
                    Jet::constant(centre[1]),
                    Jet::constant(centre[2]),
                ]),
            }
        };
        match *self {
            Formula::PointPoint([p, q]) => distance::point_point(&point(p), &point(q)),
            Formula::PointLine([p, a, b]) => distance::point_line(&point(p), &point(a), &point(b)),
            Formula::PointPlane([p, a, b, c]) => {
                distance::point_plane(&point(p), &point(a), &point(b), &point(c))
            }
            Formula::LineLine([a0, a1, b0, b1]) => {
                distance::line_line(&point(a0), &point(a1), &point(b0), &point(b1))
            }
        }
    }
}

/// The formula of the features that realise the pair's distance at `x`.
fn formula(kind: Kind, x: &[P; 4]) -> Formula {
    use Arg::{Centre, Point};
    match kind {
        Kind::PointTriangle => match classify_point_triangle(&x[0], &x[1], &x[2], &x[3]) {
            PointTriangle::Vertex(k) => Formula::PointPoint([Point(0), Point(k)]),
            PointTriangle::Edge(i, j) => Formula::PointLine([Point(0), Point(i), Point(j)]),
            PointTriangle::Face => Formula::PointPlane([Point(0), Point(1), Point(2), Point(3)]),
        },
        Kind::EdgeEdge { .. } => match classify_edge_edge(&x[0], &x[1], &x[2], &x[3]) {
            EdgeEdge::Lines => Formula::LineLine([Point(0), Point(1), Point(2), Point(3)]),
            EdgeEdge::PointEdge(p, i, j) => Formula::PointLine([Point(p), Point(i), Point(j)]),
            EdgeEdge::Points(i, j) => Formula::PointPoint([Point(i), Point(j)]),
        },
        // The closest point of the segment to the centre: an endpoint or the interior.
        Kind::EdgeSphere { center, .. } => match distance::segment_parameter(&center, &x[0], &x[1])
        {
            t if t <= 0.0 => Formula::PointPoint([Centre, Point(0)]),
            t if t >= 1.0 => Formula::PointPoint([Centre, Point(1)]),
            _ => Formula::PointLine([Centre, Point(0), Point(1)]),
        },
        Kind::FaceSphere { center, .. } => {
            match classify_point_triangle(&center, &x[0], &x[1], &x[2]) {
                PointTriangle::Vertex(k) => Formula::PointPoint([Centre, Point(k - 1)]),
                PointTriangle::Edge(i, j) => {
                    Formula::PointLine([Centre, Point(i - 1), Point(j - 1)])
                }
                PointTriangle::Face => Formula::PointPlane([Centre, Point(0), Point(1), Point(2)]),
            }
        }
    }
}

/// The barrier `b(√d² − r)` of the squared distance `d2`, spread onto the pair's twelve
/// coordinates; `None` where it vanishes or is not finite.
///
/// The jet's variables come in threes, block `k` the difference `x_p − x_m` of the pair's
/// points `blocks[k] = (p, m)` (`None` for a fixed point: the origin or a sphere's centre).
/// That map is linear, so the chain rule has no second-order term: each coordinate of the
/// jet enters `p`'s with its sign and `m`'s with the opposite one, in the gradient and on both
/// sides of the Hessian.
fn barrier_jet<const N: usize>(
    d2: Jet<N>,
    blocks: &[(Option<usize>, Option<usize>)],
    radius: f64,
    dhat: f64,
    kappa: f64,
) -> Option<Jet<12>> {
    if d2.value() <= 0.0 {
        return None;
    }
    let d = d2.root() - Jet::constant(radius);
    let (b, db, ddb) = barrier(d.v, dhat, kappa);
    if b == 0.0 || !b.is_finite() {
        return None;
    }
    let e = d.map(b, db, ddb);
    // The pair coordinates of the jet's coordinate `i`, with their signs.
    let images: [[Option<(usize, f64)>; 2]; N] = std::array::from_fn(|i| {
        let (p, m) = blocks[i / 3];
        [
            p.map(|p| (3 * p + i % 3, 1.0)),
            m.map(|m| (3 * m + i % 3, -1.0)),
        ]
    });
    let mut out = Jet::<12>::constant(e.v);
    for (i, from) in images.iter().enumerate() {
        for &(a, sa) in from.iter().flatten() {
            out.g[a] += sa * e.g[i];
            for (j, to) in images.iter().enumerate() {
                for &(b, sb) in to.iter().flatten() {
                    out.h[(a, b)] += sa * sb * e.h[(i, j)];
                }
            }
        }
    }
    Some(out)
}

/// The pair's energy with its gradient and Hessian in the twelve coordinates of `x` (the
/// entries of unused vertices zero), or `None` beyond `d̂`.
///
/// Differentiated in the coordinates of the points the distance's features move only, and
/// between two mesh primitives relative to one of them (the distance does not change under a
/// common translation) — a vertex against a sphere in 3, a point against an edge in 6 — then
/// spread onto the twelve: a jet's products cost the square of its dimension. The plane
/// formulas between mesh primitives (a point against a face, two lines) are differentiated in
/// closed form in the three differences they are made of; a face against a sphere keeps its
/// jet of nine.
pub(crate) fn derivatives(kind: Kind, x: &[P; 4], dhat: f64, kappa: f64) -> Option<Jet<12>> {
    // Most candidates are out of range: the plain distance decides before any jet is formed.
    let d = distance(kind, x);
    if d.is_nan() || d >= dhat {
        return None;
    }
    let (centre, radius) = match kind {
        Kind::EdgeSphere { center, radius } | Kind::FaceSphere { center, radius } => {
            (center, radius)
        }
        _ => ([0.0; 3], 0.0),
    };
    let f = formula(kind, x);
    let value = |a: Arg| match a {
        Arg::Point(k) => x[k],
        Arg::Centre => centre,
    };
    let moving = |a: Arg| match a {
        Arg::Point(k) => Some(k),
        Arg::Centre => None,
    };
    // The plane formulas between mesh primitives in closed form, in (w, u₁, u₂). Against a
    // sphere the jets stay (there `w` reaches the centre, many edge lengths away): with the
    // closed form, drops of `cloth-sphere` from several heights took much longer steps
    // (README, *The plane formulas in closed form*).
    let plane = match f {
        Formula::PointPlane([p @ Arg::Point(_), t0, t1, t2]) => Some([(p, t0), (t1, t0), (t2, t0)]),
        Formula::LineLine([a0, a1, b0, b1]) => Some([(b0, a0), (a1, a0), (b1, b0)]),
        _ => None,
    };
    let e = if let Some(y) = plane {
        let [w, u1, u2] = y.map(|(p, m)| distance::sub(&value(p), &value(m)));
        let blocks = y.map(|(p, m)| (moving(p), moving(m)));
        barrier_jet(
            distance::plane_squared_jet(&w, &u1, &u2),
            &blocks,
            radius,
            dhat,
            kappa,
        )
    } else {
        let (live, n) = f.live();
        let base = f.base();
        // The variables: the live points but the base (three for a face against a sphere).
        let mut blocks = [(None, None); 3];
        let mut vars = [0; 4];
        let mut m = 0;
        for &k in &live[..n] {
            if Some(k) != base {
                vars[m] = k;
                blocks[m] = (Some(k), base);
                m += 1;
            }
        }
        let (vars, blocks) = (&vars[..m], &blocks[..m]);
        match m {
            1 => barrier_jet(
                f.squared::<3>(x, &centre, vars, base),
                blocks,
                radius,
                dhat,
                kappa,
            ),
            2 => barrier_jet(
                f.squared::<6>(x, &centre, vars, base),
                blocks,
                radius,
                dhat,
                kappa,
            ),
            _ => barrier_jet(
                f.squared::<9>(x, &centre, vars, base),
                blocks,
                radius,
                dhat,
                kappa,
            ),
        }
    }?;
    match kind {
        Kind::EdgeEdge { eps } => {
            // The mollifier is 1 unless the edges are nearly parallel; then it moves all four.
            if edge_cross_squared(&x.map(Vec3)) >= eps {
                return Some(e);
            }
            let c = edge_cross_squared(&[0, 1, 2, 3].map(|k| Vec3::point(x, k)));
            let (m, dm, ddm) = mollifier(c.v, eps);
            Some(e * c.map(m, dm, ddm))
        }
        _ => Some(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    /// The pair's gradient against central differences of its energy, and its Hessian
    /// against central differences of that gradient (step 1e-7 on gaps of ≥ 1e-3).
    fn check(kind: Kind, x: &[P; 4], dhat: f64, tolerance: f64) {
        let Some(j) = derivatives(kind, x, dhat, 1.0) else {
            panic!("{kind:?}: no derivatives at {x:?}");
        };
        assert!((j.v - energy(kind, x, dhat, 1.0)).abs() <= 1e-12 * j.v.abs().max(1e-300));
        let h = 1e-7;
        let n = 3 * kind.vertices();
        let shifted = |k: usize, s: f64| {
            let mut y = *x;
            y[k / 3][k % 3] += s;
            y
        };
        let gscale = j.g.amax().max(1e-12);
        let hscale = j.h.amax().max(1e-12);
        for k in 0..n {
            let fd = (energy(kind, &shifted(k, h), dhat, 1.0)
                - energy(kind, &shifted(k, -h), dhat, 1.0))
                / (2.0 * h);
            assert!(
                (fd - j.g[k]).abs() < tolerance * gscale,
                "{kind:?} gradient {k}: {} vs {fd}",
                j.g[k]
            );
            let (gp, gm) = (
                derivatives(kind, &shifted(k, h), dhat, 1.0).map(|j| j.g),
                derivatives(kind, &shifted(k, -h), dhat, 1.0).map(|j| j.g),
            );
            let (gp, gm) = (gp.unwrap(), gm.unwrap());
            for r in 0..n {
                let fd = (gp[r] - gm[r]) / (2.0 * h);
                assert!(
                    (fd - j.h[(r, k)]).abs() < tolerance * hscale,
                    "{kind:?} Hessian ({r}, {k}): {} vs {fd}",
                    j.h[(r, k)]
                );
            }
        }
        assert!((j.h - j.h.transpose()).amax() <= 1e-12 * hscale);
    }

    fn near(rng: &mut StdRng, around: P, spread: f64) -> P {
        [0, 1, 2].map(|c| around[c] + rng.random_range(-spread..spread))
    }

    /// Random pairs within d̂ of each other: a point over a triangle (over its face, near an
    /// edge, near a vertex) and two edges (crossing, nearly parallel within the mollifier's
    /// range, and endpoint against edge).
    #[test]
    fn pair_derivatives_match_finite_differences() {
        let mut rng = StdRng::seed_from_u64(3);
        let dhat = 0.1;
        let tri = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        for _ in 0..20 {
            let t = tri.map(|p| near(&mut rng, p, 0.05));
            let z = rng.random_range(0.01..0.08);
            // over the face, near edge (1,2), near vertex 2
            for p in [
                [0.3, 0.3, z],
                [0.5, -0.3 * z, z],
                [1.0 + 0.4 * z, 0.4 * z, 0.6 * z],
            ] {
                let x = [p, t[0], t[1], t[2]];
                if distance(Kind::PointTriangle, &x) < 0.9 * dhat {
                    check(Kind::PointTriangle, &x, dhat, 1e-5);
                }
            }
            // two crossing edges z apart, and two nearly parallel ones (c < ε×)
            let a = [
                near(&mut rng, [0.0, 0.5, 0.0], 0.05),
                near(&mut rng, [1.0, 0.5, 0.0], 0.05),
            ];
            let b = [[0.5, 0.0, z], [0.5, 1.0, z + 0.01]];
            let eps = 1e-3;
            check(
                Kind::EdgeEdge { eps },
                &[a[0], a[1], b[0], b[1]],
                dhat,
                1e-5,
            );
            let tilt = rng.random_range(0.005..0.02);
            let b = [[0.2, 0.5, z], [1.2, 0.5 + tilt, z]];
            let x = [a[0], a[1], b[0], b[1]];
            let c = edge_cross_squared(&x.map(Vec3));
            if c < eps && distance(Kind::EdgeEdge { eps }, &x) < 0.9 * dhat {
                check(Kind::EdgeEdge { eps }, &x, dhat, 1e-5);
            }
        }
        // A segment and a triangle over a sphere of radius 1 at the origin.
        let kind = Kind::EdgeSphere {
            center: [0.0; 3],
            radius: 1.0,
        };
        check(
            kind,
            &[[-0.2, 1.03, 0.1], [0.3, 1.02, -0.1], [0.0; 3], [0.0; 3]],
            dhat,
            1e-5,
        );
        let kind = Kind::FaceSphere {
            center: [0.0; 3],
            radius: 1.0,
        };
        let x = [
            [-0.2, 1.04, -0.2],
            [0.3, 1.03, -0.1],
            [0.0, 1.05, 0.3],
            [0.0; 3],
        ];
        check(kind, &x, dhat, 1e-5);
    }

    /// Each pair differentiated in its features' coordinates only (relative to a base point
    /// between mesh primitives), spread onto the twelve, against the same formula
    /// differentiated in all twelve absolute coordinates: equal to round-off in every
    /// feature region of every kind (point–triangle: face, edge, vertex; edge–edge: lines,
    /// endpoint–edge, endpoints; segment and triangle against a sphere: interior, edge,
    /// vertex). Red if a coordinate lands in the wrong slot or a live point is missed.
    #[test]
    fn features_differentiated_alone_agree_with_all_twelve_coordinates() {
        let mut rng = StdRng::seed_from_u64(11);
        let (dhat, kappa) = (0.1, 1.0);
        let mut regions = std::collections::HashSet::new();
        let all = [0, 1, 2, 3];
        for _ in 0..400 {
            let tri = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
                .map(|p| near(&mut rng, p, 0.05));
            let z = rng.random_range(0.01..0.08);
            let p = [rng.random_range(-0.1..1.1), rng.random_range(-0.1..1.1), z];
            let centre = [p[0], p[1], -1.0];
            let cases = [
                (Kind::PointTriangle, [p, tri[0], tri[1], tri[2]]),
                (
                    Kind::EdgeEdge { eps: 1e-6 },
                    [
                        near(&mut rng, [-0.2, 0.5, 0.0], 0.3),
                        near(&mut rng, [0.8, 0.5, 0.0], 0.3),
                        near(&mut rng, [0.3, 0.0, z], 0.3),
                        near(&mut rng, [0.3, 1.0, z], 0.3),
                    ],
                ),
                // endpoints nearest each other: edges pointing away from a common corner
                (
                    Kind::EdgeEdge { eps: 1e-6 },
                    [
                        near(&mut rng, [0.0; 3], 0.05),
                        near(&mut rng, [1.0, 0.0, 0.0], 0.01),
                        near(&mut rng, [1.03, 0.02, 0.01], 0.01),
                        near(&mut rng, [1.6, 0.8, 0.5], 0.05),
                    ],
                ),
                (
                    Kind::EdgeSphere {
                        center: centre,
                        radius: 1.0 - z,
                    },
                    [tri[0], tri[1], [0.0; 3], [0.0; 3]],
                ),
                (
                    Kind::FaceSphere {
                        center: centre,
                        radius: 1.0 - z,
                    },
                    [tri[0], tri[1], tri[2], [0.0; 3]],
                ),
            ];
            for (kind, x) in cases {
                let Some(j) = derivatives(kind, &x, dhat, kappa) else {
                    continue;
                };
                let f = formula(kind, &x);
                regions.insert(
                    format!("{kind:?}")
                        .split(' ')
                        .next()
                        .map(String::from)
                        .unwrap_or_default()
                        + &format!("{:?}", f.live().1),
                );
                let (c, r) = match kind {
                    Kind::EdgeSphere { center, radius } | Kind::FaceSphere { center, radius } => {
                        (center, radius)
                    }
                    _ => ([0.0; 3], 0.0),
                };
                let mut full = barrier_jet(
                    f.squared::<12>(&x, &c, &all, None),
                    &all.map(|k| (Some(k), None)),
                    r,
                    dhat,
                    kappa,
                )
                .unwrap();
                if let Kind::EdgeEdge { eps } = kind {
                    let cross = edge_cross_squared(&all.map(|k| Vec3::point(&x, k)));
                    let (m, dm, ddm) = mollifier(cross.v, eps);
                    full = full * cross.map(m, dm, ddm);
                }
                let scale = full.h.amax().max(full.g.amax()).max(1e-300);
                assert!((j.v - full.v).abs() <= 1e-12 * full.v.abs(), "{kind:?}");
                assert!((j.g - full.g).amax() <= 1e-12 * scale, "{kind:?} gradient");
                assert!((j.h - full.h).amax() <= 1e-12 * scale, "{kind:?} Hessian");
            }
        }
        // Every kind met with one, two, three (and for the point and edges, four) live points.
        for region in [
            "PointTriangle2",
            "PointTriangle3",
            "PointTriangle4",
            "EdgeEdge2",
            "EdgeEdge3",
            "EdgeEdge4",
            "EdgeSphere1",
            "EdgeSphere2",
            "FaceSphere1",
            "FaceSphere2",
            "FaceSphere3",
        ] {
            assert!(regions.contains(region), "{region} not met: {regions:?}");
        }
    }

    /// The mollified edge–edge energy goes to zero as the edges turn parallel, and is
    /// continuous across `c = ε×`.
    #[test]
    fn the_mollifier_vanishes_for_parallel_edges() {
        let eps = 1e-3;
        let x = |tilt: f64| {
            [
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.2, 0.0, 0.05],
                [1.2, tilt, 0.05],
            ]
        };
        let kind = Kind::EdgeEdge { eps };
        assert!(energy(kind, &x(0.0), 0.1, 1.0).abs() < 1e-15);
        let plain = energy(
            Kind::PointTriangle,
            &[[0.0, 0.0, 0.05], [0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            0.1,
            1.0,
        );
        assert!(plain > 0.0);
        // c = tilt² for unit-length edges: just below and above ε×.
        let (below, above) = (eps.sqrt() * (1.0 - 1e-7), eps.sqrt() * (1.0 + 1e-7));
        let (eb, ea) = (
            energy(kind, &x(below), 0.1, 1.0),
            energy(kind, &x(above), 0.1, 1.0),
        );
        assert!((eb - ea).abs() < 1e-6 * ea, "{eb} vs {ea}");
    }
}
