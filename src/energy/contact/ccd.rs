//! Continuous collision detection by additive conservative advancement (after Li, Kaufman and
//! Jiang's additive CCD, *Codimensional Incremental Potential Contact*, SIGGRAPH 2021).
//!
//! Along linear trajectories `xₖ(t) = xₖ + t Δxₖ`, `t ∈ [0, t_max]`, the distance `d(t)` of a pair
//! of primitives can fall at most as fast as their relative motion allows: with the common
//! motion removed (`Δx̄ = mean Δxₖ`), `|d'(t)| ≤ l = max over one side ‖Δxₖ − Δx̄‖ + max over the
//! other`, because every point of a segment or triangle is a convex combination of its
//! vertices. So from any `t` the pair is certainly apart until `t + (d(t) − d_stop)/l`.
//! Advancing by 0.9 of that bound, re-measuring the exact distance each time, reaches the first
//! time the distance falls to `d_stop = s·d(0)` (`s = 0.1`: a step may close nine tenths of a
//! gap) or passes `t_max`. The answer is conservative by construction — it can stop early but
//! never passes a crossing — and finite whatever the trajectories, grazing and parallel ones
//! included: each advance closes at least a tenth of what is left, and a cap on advances
//! returns the time reached, which is still safe.

use super::distance::{edge_edge_squared, point_segment_squared, point_triangle_squared};

/// The fraction of a pair's gap a step may close.
pub(crate) const GAP_KEPT: f64 = 0.1;
/// Advances before the time reached so far is returned.
const MAX_ADVANCES: usize = 200;

type P = [f64; 3];

/// The primitive pairs whose trajectories CCD bounds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Kind {
    /// `[p, t₀, t₁, t₂]`
    PointTriangle,
    /// `[a₀, a₁, b₀, b₁]`
    EdgeEdge,
    /// `[a, b]` against a sphere's surface (its centre and radius)
    SegmentSphere { center: P, radius: f64 },
    /// `[t₀, t₁, t₂]` against a sphere's surface
    TriangleSphere { center: P, radius: f64 },
}

fn distance(kind: Kind, x: &[P; 4]) -> f64 {
    match kind {
        Kind::PointTriangle => point_triangle_squared(x).sqrt(),
        Kind::EdgeEdge => edge_edge_squared(x).sqrt(),
        Kind::SegmentSphere { center, radius } => {
            point_segment_squared(&center, &x[0], &x[1]).sqrt() - radius
        }
        Kind::TriangleSphere { center, radius } => {
            point_triangle_squared(&[center, x[0], x[1], x[2]]).sqrt() - radius
        }
    }
}

/// The number of vertices a kind moves, and where its two sides split.
fn sides(kind: Kind) -> (usize, usize) {
    match kind {
        Kind::PointTriangle => (4, 1),
        Kind::EdgeEdge => (4, 2),
        Kind::SegmentSphere { .. } => (2, 0),
        Kind::TriangleSphere { .. } => (3, 0),
    }
}

fn norm(a: &P) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// The pair's distance at `x` and the bound `l` on how fast it can fall per unit of `t` while
/// the pair moves by `dx`: the largest relative motion (common motion removed) on one side
/// plus that on the other. Over `t ∈ [0, 1]` the distance stays at least `d₀ − t l`.
pub(crate) fn gap_and_motion(kind: Kind, x: &[P; 4], dx: &[P; 4]) -> (f64, f64) {
    (distance(kind, x), motion_bound(kind, dx))
}

/// A lower bound on the pair's distance at `x` from the bounding spheres of its primitives
/// (centroid and farthest vertex): a few flops where the exact distance takes a hundred.
pub(crate) fn sphere_gap(kind: Kind, x: &[P; 4]) -> f64 {
    let ball = |ps: &[P]| -> (P, f64) {
        let n = ps.len() as f64;
        let c: P = [0, 1, 2].map(|k| ps.iter().map(|p| p[k]).sum::<f64>() / n);
        let r = ps
            .iter()
            .map(|p| norm(&[p[0] - c[0], p[1] - c[1], p[2] - c[2]]))
            .fold(0.0f64, f64::max);
        (c, r)
    };
    let apart = |(a, ra): (P, f64), (b, rb): (P, f64)| {
        norm(&[a[0] - b[0], a[1] - b[1], a[2] - b[2]]) - ra - rb
    };
    match kind {
        Kind::PointTriangle => apart((x[0], 0.0), ball(&x[1..4])),
        Kind::EdgeEdge => apart(ball(&x[0..2]), ball(&x[2..4])),
        Kind::SegmentSphere { center, radius } => apart(ball(&x[0..2]), (center, radius)),
        Kind::TriangleSphere { center, radius } => apart(ball(&x[0..3]), (center, radius)),
    }
}

pub(crate) fn motion_bound(kind: Kind, dx: &[P; 4]) -> f64 {
    let (n, split) = sides(kind);
    // Relative motion: remove the mean (a sphere side does not move: its mean is zero).
    let mean: P = if split == 0 {
        [0.0; 3]
    } else {
        [0, 1, 2].map(|c| dx[..n].iter().map(|d| d[c]).sum::<f64>() / n as f64)
    };
    let rel = |k: usize| {
        let d = &dx[k];
        norm(&[d[0] - mean[0], d[1] - mean[1], d[2] - mean[2]])
    };
    if split == 0 {
        (0..n).map(rel).fold(0.0, f64::max)
    } else {
        (0..split).map(rel).fold(0.0, f64::max) + (split..n).map(rel).fold(0.0, f64::max)
    }
}

/// The largest `t ≤ t_max` up to which the pair `x` moving by `dx` certainly stays apart, and
/// at which its distance is still at least [`GAP_KEPT`] of its distance now. `0` if the pair
/// touches already.
pub(crate) fn time_of_impact(kind: Kind, x: &[P; 4], dx: &[P; 4], t_max: f64) -> f64 {
    let (n, _) = sides(kind);
    let d0 = distance(kind, x);
    if d0.is_nan() || d0 <= 0.0 {
        return 0.0;
    }
    let bound = motion_bound(kind, dx);
    if bound <= 0.0 {
        return t_max;
    }
    let stop = GAP_KEPT * d0;
    let (mut t, mut d) = (0.0, d0);
    for _ in 0..MAX_ADVANCES {
        let advance = 0.9 * (d - stop) / bound;
        if t + advance >= t_max {
            return t_max;
        }
        t += advance;
        let xt = [0, 1, 2, 3].map(|k| {
            if k < n {
                [0, 1, 2].map(|c| x[k][c] + t * dx[k][c])
            } else {
                x[k]
            }
        });
        d = distance(kind, &xt);
        // Within 1 % of the stop distance (or below it, by round-off): the time is reached.
        if d <= stop * 1.01 {
            return t;
        }
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::StdRng;
    use rand::{Rng, SeedableRng};

    fn at(x: &[P; 4], dx: &[P; 4], t: f64) -> [P; 4] {
        [0, 1, 2, 3].map(|k| [0, 1, 2].map(|c| x[k][c] + t * dx[k][c]))
    }

    /// Random trajectories, many of them crossing: sampled at 2000 times up to the answer, the
    /// pair never touches (the answer never passes a crossing); and the distance at the
    /// answer keeps at least the promised fraction of the gap.
    #[test]
    fn never_passes_a_crossing_of_random_trajectories() {
        let mut rng = StdRng::seed_from_u64(11);
        let mut stopped = 0;
        for case in 0..400 {
            let x: [P; 4] = [0; 4].map(|_| [0, 1, 2].map(|_| rng.random_range(-1.0..1.0)));
            // Half the cases aim one side through the other.
            let dx: [P; 4] = if case % 2 == 0 {
                [0; 4].map(|_| [0, 1, 2].map(|_| rng.random_range(-3.0..3.0)))
            } else {
                let target = [0, 1, 2].map(|c| (x[1][c] + x[2][c] + x[3][c]) / 3.0);
                let mut d = [[0.0; 3]; 4];
                d[0] = [0, 1, 2].map(|c| 2.0 * (target[c] - x[0][c]));
                d
            };
            for kind in [Kind::PointTriangle, Kind::EdgeEdge] {
                let t = time_of_impact(kind, &x, &dx, 1.0);
                assert!(t > 0.0 && t <= 1.0);
                if t < 1.0 {
                    stopped += 1;
                }
                let d0 = distance(kind, &x);
                for k in 0..=2000 {
                    let s = t * k as f64 / 2000.0;
                    let d = distance(kind, &at(&x, &dx, s));
                    assert!(d > 0.0, "case {case} {kind:?}: touches at {s} (answer {t})");
                }
                assert!(distance(kind, &at(&x, &dx, t)) >= GAP_KEPT * d0 * (1.0 - 1e-9));
            }
        }
        assert!(stopped > 200, "the crossing cases must stop: {stopped}");
    }

    /// A point aimed straight through a triangle's middle at t = 0.5, one grazing along its
    /// plane, and two parallel edges sliding onto each other: each stopped before contact.
    #[test]
    fn head_on_grazing_and_parallel_motions() {
        let tri = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let x = [[0.25, 0.25, 0.5], tri[0], tri[1], tri[2]];
        let dx = [[0.0, 0.0, -1.0], [0.0; 3], [0.0; 3], [0.0; 3]];
        let t = time_of_impact(Kind::PointTriangle, &x, &dx, 1.0);
        assert!(t < 0.5 && t > 0.4, "{t}");
        // Grazing: 1e-4 above the plane, moving along it across the whole triangle.
        let x = [[-0.5, 0.25, 1e-4], tri[0], tri[1], tri[2]];
        let dx = [[1.0, 0.0, -1.2e-4], [0.0; 3], [0.0; 3], [0.0; 3]];
        let t = time_of_impact(Kind::PointTriangle, &x, &dx, 1.0);
        let crossing = 1e-4 / 1.2e-4;
        assert!(t < crossing, "{t} vs {crossing}");
        // Parallel edges 1e-3 apart closing at 1e-2 per unit time.
        let x = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.5, 1e-3, 0.0],
            [1.5, 1e-3, 0.0],
        ];
        let dx = [[0.0; 3], [0.0; 3], [0.0, -1e-2, 0.0], [0.0, -1e-2, 0.0]];
        let t = time_of_impact(Kind::EdgeEdge, &x, &dx, 1.0);
        assert!(t < 0.1 && t > 0.05, "{t}");
        // A segment falling onto a sphere of radius 1 at the origin from 0.1 above it.
        let kind = Kind::SegmentSphere {
            center: [0.0; 3],
            radius: 1.0,
        };
        let x = [[-0.3, 1.1, 0.0], [0.3, 1.1, 0.0], [0.0; 3], [0.0; 3]];
        let dx = [[0.0, -1.0, 0.0], [0.0, -1.0, 0.0], [0.0; 3], [0.0; 3]];
        let t = time_of_impact(kind, &x, &dx, 1.0);
        let crossing = 1.1 - 1.0; // the segment's middle reaches the surface first
        assert!(t < crossing && t > 0.05, "{t}");
    }
}
