//! Every energy term, and the incremental potential itself, against finite differences.

mod common;

use approx::assert_relative_eq;
use nalgebra::DMatrix;
use nalgebra::Vector3;
use optistep::derivative_check::check_energy;
use optistep::energy::{
    Collider, Contact, Damping, DampingCoefficients, DihedralBending, Energy, EnergySet, Gravity,
    HessianMode, HessianTriplets, Membrane, QuadraticBending, Shape, Spring, Springs, StepContext,
};
use optistep::model::DofMap;
use optistep::solver::IncrementalPotential;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// The one tolerance of every term's check. Central differences with step δ = ε^{1/3} ≈ 6e-6 m
/// have truncation error `δ² E‴/6` and round-off `ε E/δ`, both ~1e-10 relative on O(1)
/// coordinates whose features (spring lengths, barrier gaps, friction's smoothing width) are
/// at least ~1e-2: 1e-6 leaves four orders of margin, yet a wrong factor or sign in any term
/// is off by O(1). The generators below keep every configuration at least that far from a
/// kink (a barrier gap ≥ 0.2 d̂ with d̂ = 0.1 m, slips ≥ 30 % away from friction's `C¹` seam).
const FD_TOLERANCE: f64 = 1e-6;

/// Random springs on `nodes` random nodes: rest lengths from 0 (zero-length springs) to twice
/// the current length (strongly compressed), plus one nearly collapsed spring.
fn random_springs(nodes: usize, seed: u64) -> (Springs, Vec<f64>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let x: Vec<f64> = (0..3 * nodes)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let mut springs = Vec::new();
    for i in 0..nodes {
        for j in (i + 1)..nodes {
            if rng.random_bool(0.5) {
                let len = ((0..3)
                    .map(|c| (x[3 * i + c] - x[3 * j + c]).powi(2))
                    .sum::<f64>())
                .sqrt();
                let rest = if rng.random_bool(0.2) {
                    0.0
                } else {
                    len * rng.random_range(0.3..2.0)
                };
                springs.push(Spring::new(i, j, rng.random_range(1.0..1e3), rest));
            }
        }
    }
    // Nearly coincident ends: ℓ = 0.02 with L = 1 (the FD step 6e-6 must stay well below ℓ:
    // truncation grows like kL/ℓ³).
    let mut x = x;
    for c in 0..3 {
        x[3 * (nodes - 1) + c] = x[3 * (nodes - 2) + c] + if c == 0 { 0.02 } else { 0.0 };
    }
    springs.push(Spring::new(nodes - 2, nodes - 1, 50.0, 1.0));
    (Springs::new(springs, nodes).unwrap(), x)
}

/// The one finite-difference check every term goes through.
fn assert_derivatives(energy: &dyn Energy, x: &[f64]) {
    let r = check_energy(energy, x).unwrap();
    assert!(
        r.gradient_error < FD_TOLERANCE,
        "{}: gradient error {:e}",
        energy.name(),
        r.gradient_error
    );
    assert!(
        r.hessian_error < FD_TOLERANCE,
        "{}: Hessian error {:e}",
        energy.name(),
        r.hessian_error
    );
    assert!(
        r.projected_min_eigenvalue >= -1e-10,
        "{}: projected Hessian has eigenvalue {:e} (relative)",
        energy.name(),
        r.projected_min_eigenvalue
    );
}

macro_rules! derivative_tests {
    ($($name:ident: $make:expr;)*) => {$(
        #[test]
        fn $name() {
            for seed in 0..5u64 {
                let (energy, x): (Box<dyn Energy>, Vec<f64>) = $make(seed);
                assert_derivatives(energy.as_ref(), &x);
            }
        }
    )*};
}

/// A 3×3-vertex patch (8 triangles) at a random rest shape, deformed randomly: stretched,
/// compressed, sheared and partly inverted.
fn random_membrane(seed: u64) -> (Membrane, Vec<f64>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let rest: Vec<f64> = (0..9)
        .flat_map(|v| [0.5 * (v % 3) as f64, 0.5 * (v / 3) as f64, 0.0])
        .map(|c| c + 0.05 * rng.random_range(-1.0..1.0))
        .collect();
    let m = Membrane::new(&patch_triangles(), &rest, 1e4, 0.3, 1e-3).unwrap();
    let x = rest
        .iter()
        .map(|c| 1.1 * c + 0.2 * rng.random_range(-1.0..1.0))
        .collect();
    (m, x)
}

/// The triangles of a 3×3-vertex patch, consistently oriented.
fn patch_triangles() -> Vec<[usize; 3]> {
    let mut tris = Vec::new();
    for j in 0..2 {
        for i in 0..2 {
            let (a, b, c, d) = (
                3 * j + i,
                3 * j + i + 1,
                3 * (j + 1) + i + 1,
                3 * (j + 1) + i,
            );
            tris.push([a, b, c]);
            tris.push([a, c, d]);
        }
    }
    tris
}

/// Discrete-shell bending on a 3×3 patch with a curved random rest shape (out-of-plane
/// bumps of 0.1 on a 0.5 grid), bent randomly by up to ~±60° per hinge.
fn random_shell(seed: u64) -> (DihedralBending, Vec<f64>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let rest: Vec<f64> = (0..9)
        .flat_map(|v| {
            [
                0.5 * (v % 3) as f64 + 0.05 * rng.random_range(-1.0..1.0),
                0.5 * (v / 3) as f64 + 0.05 * rng.random_range(-1.0..1.0),
                0.1 * rng.random_range(-1.0..1.0),
            ]
        })
        .collect();
    let b = DihedralBending::new(&patch_triangles(), &rest, 2e-2).unwrap();
    let x = rest
        .iter()
        .map(|c| c + 0.15 * rng.random_range(-1.0..1.0))
        .collect();
    (b, x)
}

/// One hinge on the edge (0,0,0)–(1,0,0) with its wings folded by `phi` about the edge and
/// twisted a little off-symmetric, flat at rest.
fn single_hinge(phi: f64) -> (DihedralBending, Vec<f64>) {
    let rest = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.4, 1.0, 0.0, 0.7, -0.8, 0.0];
    let b = DihedralBending::new(&[[0, 1, 2], [1, 0, 3]], &rest, 1.0).unwrap();
    let (s, c) = (phi / 2.0).sin_cos();
    let x = vec![
        0.0,
        0.0,
        0.0,
        1.0,
        0.0,
        0.0,
        0.4,
        c,
        s,
        0.7,
        -0.8 * c,
        0.8 * s,
    ];
    (b, x)
}

/// A step context at `x` with velocities `v` and step `h`.
fn step_at<'a>(x: &'a [f64], v: &'a [f64], h: f64) -> StepContext<'a> {
    StepContext { x, v, t: 0.0, h }
}

/// Damping with coefficients `(α, β)` on random springs and, if `membrane`, a membrane's strain
/// rate, lagged at a random start and evaluated at a displaced state.
fn random_damping(seed: u64, alpha: f64, beta: f64, membrane: bool) -> (Damping, Vec<f64>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let (springs, start) = random_springs(9, seed + 50);
    let masses: Vec<f64> = (0..9).map(|_| rng.random_range(0.1..2.0)).collect();
    let coefficients = DampingCoefficients {
        mass: alpha,
        stiffness: beta,
    };
    let mut d = Damping::new(coefficients, &masses, springs.springs()).unwrap();
    if membrane {
        let (m, _) = random_membrane(seed + 60);
        d = d.with_membrane(&m);
    }
    d.begin_step(&step_at(&start, &[0.0; 27], 0.01));
    let x = common::perturbed(&start, 0.05, seed + 70);
    (d, x)
}

/// Contact of four nodes with a tilted plane and a sphere (d̂ = 0.1 m), each at a random gap in
/// [0.2, 0.9] d̂ from one of them, and a fifth beyond d̂; with `mu > 0` friction lagged at the
/// start, and slips well inside (static) or well beyond (kinetic) its smoothing width.
fn random_contact(seed: u64, mu: f64) -> (Contact, Vec<f64>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let normal = Vector3::new(0.2, 1.0, -0.1).normalize();
    let plane = Collider {
        friction: mu,
        ..Collider::fixed(Shape::Plane {
            point: Vector3::zeros(),
            normal,
        })
    };
    let center = Vector3::new(3.0, -1.0, 0.0);
    let sphere = Collider {
        friction: 1.5 * mu,
        ..Collider::fixed(Shape::Sphere {
            center,
            radius: 1.0,
        })
    };
    let dhat = 0.1;
    let mut start = Vec::new();
    let mut normals = Vec::new();
    for k in 0..4 {
        let gap = dhat * rng.random_range(0.2..0.9);
        let t = Vector3::new(
            rng.random_range(-1.0..1.0),
            0.0,
            rng.random_range(-1.0..1.0),
        );
        let (p, n) = if k % 2 == 0 {
            (t - normal * normal.dot(&t) + normal * gap, normal)
        } else {
            let dir = (Vector3::new(0.0, 1.0, 0.0) + t * 0.3).normalize();
            (center + dir * (1.0 + gap), dir)
        };
        start.extend_from_slice(p.as_slice());
        normals.push(n);
    }
    // Beyond d̂ of both: no force, but its (zero) block is pushed.
    start.extend_from_slice(&[-3.0, 1.5, 0.0]);
    normals.push(Vector3::y());
    let h = 0.01;
    let mut c =
        Contact::new(vec![plane, sphere], (0..5).collect(), dhat, 50.0).with_stick_velocity(10.0);
    c.begin_step(&step_at(&start, &[0.0; 15], h));
    let epsilon = 10.0 * h;
    let x: Vec<f64> = start
        .chunks(3)
        .zip(&normals)
        .enumerate()
        .flat_map(|(k, (p, n))| {
            // A slip of 0.2–0.6 ε (sticking) or 1.5–3 ε (sliding) in the tangent plane (away
            // from the collider on a sphere), and 2 % of d̂ along the normal.
            let slip = if k % 2 == 0 {
                rng.random_range(0.2..0.6)
            } else {
                rng.random_range(1.5..3.0)
            } * epsilon;
            let t1 = n.cross(&Vector3::z()).normalize();
            let t2 = n.cross(&t1);
            let (s, co) = rng.random_range(0.0..std::f64::consts::TAU).sin_cos();
            let q = Vector3::from_column_slice(p) + (t1 * co + t2 * s) * slip + n * 0.02 * dhat;
            [q.x, q.y, q.z]
        })
        .collect();
    (c, x)
}

/// Self-contact of two 3×3-vertex patches (8 triangles each), the second `0.2–0.9 d̂` over
/// the first (d̂ = 0.1 m): aligned for the first two seeds — every edge parallel to one below
/// (the mollifier's range) and every vertex near a vertex or an edge — then shifted and tilted
/// at random; with `mu > 0` friction lagged at the start and the top patch slid.
fn random_self_contact(seed: u64, mu: f64) -> (Contact, Vec<f64>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let dhat = 0.1;
    let aligned = seed % 10 < 2;
    // Aligned: turned by 0.3–1° about z, so edges are nearly parallel (sin²θ ≈ 3e-5–3e-4,
    // inside the mollifier's ε× = 1e-3) but the FD step stays small against the line–line
    // distance's 1/sin θ scale; exactly parallel overlapping edges have no unique closest
    // points, and a central difference across them measures nothing.
    let turn: f64 = if aligned {
        rng.random_range(0.005..0.017)
    } else {
        0.0
    };
    let (sx, sy, tilt) = if aligned {
        (0.0, 0.0, 0.0)
    } else {
        (
            rng.random_range(-0.25..0.25),
            rng.random_range(-0.25..0.25),
            rng.random_range(-0.02..0.02),
        )
    };
    let gap = dhat * rng.random_range(0.3..0.6);
    let mut start: Vec<f64> = (0..9)
        .flat_map(|v| [0.5 * (v % 3) as f64, 0.5 * (v / 3) as f64, 0.0])
        .collect();
    for v in 0..9 {
        let (u, w) = (0.5 * (v % 3) as f64 - 0.5, 0.5 * (v / 3) as f64 - 0.5);
        let (x, y) = (
            0.5 + u * turn.cos() - w * turn.sin() + sx,
            0.5 + u * turn.sin() + w * turn.cos() + sy,
        );
        start.extend_from_slice(&[
            x,
            y,
            gap + tilt * (x - 0.5) + 0.02 * dhat * rng.random_range(-1.0..1.0),
        ]);
    }
    let mut tris = patch_triangles();
    tris.extend(patch_triangles().iter().map(|t| t.map(|v| v + 9)));
    let h = 0.01;
    let mut c = Contact::new(vec![], (0..18).collect(), dhat, 50.0)
        .with_stick_velocity(10.0)
        .with_surface(&tris, &start, true, mu);
    c.begin_step(&step_at(&start, &[0.0; 54], h));
    let slip = if seed % 2 == 0 { 0.3 } else { 2.0 } * 10.0 * h;
    let x = start
        .iter()
        .enumerate()
        .map(|(k, &p)| {
            let top = k >= 27;
            let d = match k % 3 {
                0 if top => slip,
                2 if top => 0.05 * dhat * rng.random_range(-1.0..1.0),
                _ => 0.01 * dhat * rng.random_range(-1.0..1.0),
            };
            p + d
        })
        .collect();
    (c, x)
}

derivative_tests! {
    self_contact_barrier_on_stacked_patches: |seed| {
        let (c, x) = random_self_contact(800 + seed, 0.0);
        assert!(c.energy(&x) > 0.0, "the patches are within d̂");
        (Box::new(c) as Box<dyn Energy>, x)
    };
    self_friction_sticking_and_sliding: |seed| {
        let (c, x) = random_self_contact(810 + seed, 0.4);
        assert!(c.dissipation(&x) > 0.0 && c.dissipation(&x) < c.energy(&x));
        (Box::new(c) as Box<dyn Energy>, x)
    };
    quadratic_bending_on_random_bends: |seed| {
        let mut rng = StdRng::seed_from_u64(500 + seed);
        let rest: Vec<f64> = (0..9)
            .flat_map(|v| [0.5 * (v % 3) as f64, 0.5 * (v / 3) as f64, 0.0])
            .collect();
        let q = QuadraticBending::new(&patch_triangles(), &rest, 2e-2).unwrap();
        let x = rest.iter().map(|c| c + 0.15 * rng.random_range(-1.0..1.0)).collect();
        (Box::new(q) as Box<dyn Energy>, x)
    };
    mass_proportional_damping: |seed| {
        let (d, x) = random_damping(600 + seed, 0.7, 0.0, false);
        (Box::new(d) as Box<dyn Energy>, x)
    };
    spring_stretch_rate_damping: |seed| {
        let (d, x) = random_damping(610 + seed, 0.0, 0.03, false);
        (Box::new(d) as Box<dyn Energy>, x)
    };
    membrane_strain_rate_damping: |seed| {
        let (d, x) = random_damping(620 + seed, 0.0, 0.03, true);
        (Box::new(d) as Box<dyn Energy>, x)
    };
    contact_barrier_on_planes_and_spheres: |seed| {
        let (c, x) = random_contact(700 + seed, 0.0);
        (Box::new(c) as Box<dyn Energy>, x)
    };
    friction_sticking_and_sliding: |seed| {
        let (c, x) = random_contact(710 + seed, 0.4);
        assert_eq!(c.friction_pairs(), 4, "every near node has a friction pair");
        // The friction part is dissipation, not stored energy.
        assert!(c.dissipation(&x) > 0.0 && c.dissipation(&x) < c.energy(&x));
        (Box::new(c) as Box<dyn Energy>, x)
    };
    dihedral_bending_on_curved_rest_shapes_and_random_bends: |seed| {
        let (b, x) = random_shell(400 + seed);
        (Box::new(b) as Box<dyn Energy>, x)
    };
    membrane_on_random_deformations: |seed| {
        let (m, x) = random_membrane(300 + seed);
        (Box::new(m) as Box<dyn Energy>, x)
    };
    springs_on_random_compressed_and_collapsed_states: |seed| {
        let (s, x) = random_springs(7, seed);
        (Box::new(s) as Box<dyn Energy>, x)
    };
    gravity: |seed| {
        let x = common::perturbed(&[0.0; 12], 1.0, seed);
        (Box::new(Gravity::new([0.3, -9.81, 0.1], &[1.0, 2.0, 0.5, 3.0])) as Box<dyn Energy>, x)
    };
    energy_set_of_springs_and_gravity: |seed| {
        let (s, x) = random_springs(6, seed + 100);
        let mut set = EnergySet::new();
        set.push(s);
        set.push(Gravity::new([0.0, -9.81, 0.0], &[1.0; 6]));
        (Box::new(set) as Box<dyn Energy>, x)
    };
}

#[test]
fn projected_spring_hessian_is_psd_on_many_compressed_states() {
    for seed in 0..50 {
        let (s, x) = random_springs(6, 1000 + seed);
        let r = check_energy(&s, &x).unwrap();
        assert!(
            r.projected_min_eigenvalue >= -1e-10,
            "seed {seed}: {:e}",
            r.projected_min_eigenvalue
        );
    }
}

#[test]
fn spring_with_coincident_ends_is_finite() {
    for rest in [0.0, 1.0] {
        let s = Springs::new(vec![Spring::new(0, 1, 10.0, rest)], 2).unwrap();
        let x = [0.3, 0.2, 0.1, 0.3, 0.2, 0.1];
        let mut g = [0.0; 6];
        s.add_gradient(&x, &mut g);
        let identity = HessianTriplets::identity_map(6);
        for mode in [HessianMode::Exact, HessianMode::Projected] {
            let mut h = vec![0.0; 36];
            s.add_hessian(&x, mode, &mut HessianTriplets::dense(&identity, &mut h));
            assert!(h.iter().all(|v| v.is_finite()));
        }
        assert!(g.iter().all(|v| v.is_finite()));
        assert_relative_eq!(s.energy(&x), 0.5 * 10.0 * rest * rest);
    }
}

/// The incremental potential: its gradient against its value and its assembled sparse Hessian
/// against its gradient, with a fixed node in the system.
#[test]
fn incremental_potential_matches_finite_differences() {
    for seed in 0..5u64 {
        let (springs, x) = random_springs(6, 200 + seed);
        let mut set = EnergySet::new();
        set.push(springs);
        set.push(Gravity::new([0.0, -9.81, 0.0], &[1.0; 6]));
        let fixed = [true, false, false, false, false, false];
        let map = DofMap::new(&fixed);
        let masses: Vec<f64> = (0..18).map(|k| 0.5 + (k / 3) as f64 * 0.1).collect();
        let predictor = common::perturbed(&x, 0.1, seed);
        for mode in [HessianMode::Exact, HessianMode::Projected] {
            let ip =
                IncrementalPotential::new(&set, &map, &x, &predictor, &masses, 0.01 * 0.01 * 0.25);
            let n = map.free_len();
            let y0: Vec<f64> = common::perturbed(ip.predictor(), 0.05, seed + 7);
            let f = |y: &Vec<f64>| -> Result<f64, anyhow::Error> { Ok(ip.value(y)) };
            let fd = finitediff::vec::central_diff(&f)(&y0).unwrap();
            let mut g = vec![0.0; n];
            ip.gradient_into(&y0, &mut g);
            let scale = g.iter().fold(1.0f64, |m, v| m.max(v.abs()));
            assert!(common::max_diff(&g, &fd) / scale < FD_TOLERANCE);

            let grad = |y: &Vec<f64>| -> Result<Vec<f64>, anyhow::Error> {
                let mut g = vec![0.0; n];
                ip.gradient_into(y, &mut g);
                Ok(g)
            };
            let h_fd = finitediff::vec::central_hessian(&grad)(&y0).unwrap();
            let h = ip.dense_hessian(&y0, HessianMode::Exact);
            let h_fd = DMatrix::from_fn(n, n, |i, j| h_fd[i][j]);
            assert!((&h - &h_fd).amax() / h.amax() < FD_TOLERANCE);
            if mode == HessianMode::Projected {
                let hp = ip.dense_hessian(&y0, mode);
                // M/(c h²) + PSD: every eigenvalue at least the smallest inertia weight.
                let min_w = ip.inertia().iter().copied().fold(f64::INFINITY, f64::min);
                let e = hp.symmetric_eigen().eigenvalues.min();
                assert!(e >= min_w * (1.0 - 1e-9), "λ_min {e} < {min_w}");
            }
        }
    }
}

#[test]
fn membrane_vanishes_at_rest_and_is_invariant_under_rigid_motions() {
    let (m, x) = random_membrane(7);
    // The rest shape: rebuild it from the same seed's rest positions.
    let mut rng = StdRng::seed_from_u64(7);
    let rest: Vec<f64> = (0..9)
        .flat_map(|v| [0.5 * (v % 3) as f64, 0.5 * (v / 3) as f64, 0.0])
        .map(|c| c + 0.05 * rng.random_range(-1.0..1.0))
        .collect();
    assert!(m.energy(&rest).abs() < 1e-15);
    let mut g = vec![0.0; 27];
    m.add_gradient(&rest, &mut g);
    assert!(g.iter().all(|v| v.abs() < 1e-12), "{g:?}");
    // Rotate (about an oblique axis) and translate a stretched state: same energy.
    let rot = nalgebra::Rotation3::from_axis_angle(
        &nalgebra::Unit::new_normalize(nalgebra::Vector3::new(1.0, 2.0, -0.5)),
        0.7,
    );
    let moved: Vec<f64> = x
        .chunks(3)
        .flat_map(|p| {
            let q = rot * nalgebra::Vector3::new(p[0], p[1], p[2])
                + nalgebra::Vector3::new(0.3, -1.0, 2.0);
            [q.x, q.y, q.z]
        })
        .collect();
    let (e0, e1) = (m.energy(&x), m.energy(&moved));
    assert!(e0 > 1e-3);
    assert_relative_eq!(e0, e1, max_relative = 1e-12);
}

/// Near flat (where an `acos` formulation has an infinite derivative) and near folded (the
/// wings almost on top of each other), the dihedral term's derivatives stay exact.
#[test]
fn dihedral_bending_is_exact_near_flat_and_near_folded() {
    use std::f64::consts::PI;
    for phi in [1e-9, -1e-7, 1e-3, 1.0, -2.0, PI - 1e-2, -(PI - 1e-3)] {
        let (b, x) = single_hinge(phi);
        let theta = b.angles(&x).next().unwrap();
        assert_relative_eq!(theta.abs(), phi.abs(), max_relative = 1e-9);
        // E = ½ k_b 3ℓ̄²/(Ā₁+Ā₂) θ², Ā₁ + Ā₂ = (1 + 0.8)/2.
        assert_relative_eq!(
            b.energy(&x),
            0.5 * 3.0 / 0.9 * phi * phi,
            max_relative = 1e-9
        );
        assert_derivatives(&b, &x);
    }
}
